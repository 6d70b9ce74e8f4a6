"""Sampling a volume array at arbitrary voxel coordinates. numpy (and VTK for cubic), no MRML.

Conventions:
- The array is indexed [k, j, i] (slice, row, column), as Slicer's arrayFromVolume returns it;
  points are given as continuous (i, j, k) voxel coordinates where integers are voxel CENTRES.
- A point is inside the volume when every coordinate lies in [-0.5, n - 0.5], the footprint of
  the voxels as Slicer draws them. Inside that footprint, neighbours past the border repeat the
  border voxel. Points outside get the fill value and a False in the returned mask.
- The array is read in place through integer gathers: no float copy of the volume is made, so
  memory-mapped arrays work and only voxels near the points are touched.
- All three modes interpolate: at a voxel centre they return that voxel's value exactly.
  "cubic" is Keys' cubic convolution (a = -0.5, the Catmull-Rom kernel), which is local (4 x 4 x 4
  voxels) and needs no B-spline prefilter of the whole volume.

sampleArray computes this in chunks on a few threads (in the calling thread alone where that runs beside
others: onSideThread), with float32 arithmetic where the voxel type fits in float32 (see "Fast path"
below); sampleArrayReference is the same definition written plainly in float64, which the fast path is
tested against. sampleRuledGrid samples a ruled surface's grid
without materializing its points, sampleArrayWorld world points given the world-to-voxel matrix (the
compiled kernels map them themselves, as applyHomogeneous rounds). Cubic sampling of 8 and 16 bit
integer volumes goes through vtkImageReslice (see "Cubic interpolation through VTK"). Where numba is
installed, nearest and linear sampling run compiled kernels (Backend) that compute the numpy
path's arithmetic exactly.
"""

from __future__ import annotations

import threading

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.compute.Threads import forRowBlocks, onSideThread, runChunks, setThreadCount, threadCount  # noqa: F401
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Request import INTERPOLATION_MODES  # one description of the choices


def validateInterpolation(interpolation: str) -> str:
    if interpolation not in INTERPOLATION_MODES:
        raise CurvedSectionsError(
            f"interpolation must be one of {', '.join(INTERPOLATION_MODES)}; got {interpolation!r}")
    return interpolation


def applyHomogeneous(matrix4x4: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies a 4x4 affine matrix to points (..., 3).

    The translation is added one coordinate at a time: the same sums as adding the (3,) vector, without
    numpy's slow inner loops of length 3 (half the time of the whole call on large arrays).
    """
    result = np.matmul(points, matrix4x4[:3, :3].T)
    translation = matrix4x4[:3, 3]
    if result.ndim < 2 or np.result_type(result, translation) != result.dtype:
        return result + translation
    for axis in range(3):
        result[..., axis] += translation[axis]
    return result


def insideMask(points_IJK: np.ndarray, shape_KJI) -> np.ndarray:
    """True where a point lies within the voxels' footprint [-0.5, n - 0.5] on every axis."""
    limits = np.array(shape_KJI[::-1], dtype=float) - 0.5  # (ni, nj, nk) - 0.5
    with np.errstate(invalid="ignore"):
        return np.all((points_IJK >= -0.5) & (points_IJK <= limits), axis=-1)


def _keysWeights(fraction: np.ndarray) -> list[np.ndarray]:
    """Cubic convolution weights (a = -0.5) for the neighbours at offsets -1, 0, 1, 2."""
    t = fraction
    t2 = t * t
    t3 = t2 * t
    return [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]


def _neighbourIndicesAndWeights(coordinates: np.ndarray, size: int, interpolation: str):
    """Per axis: a list of (clamped index array, weight array or None) for the kernel taps."""
    if interpolation == "nearest":
        return [(np.clip(np.floor(coordinates + 0.5).astype(np.intp), 0, size - 1), None)]
    base = np.floor(coordinates)
    fraction = coordinates - base
    base = base.astype(np.intp)
    if interpolation == "linear":
        taps = [(0, 1.0 - fraction), (1, fraction)]
    else:
        taps = list(zip((-1, 0, 1, 2), _keysWeights(fraction)))
    return [(np.clip(base + offset, 0, size - 1), weight) for offset, weight in taps]


def sampleArrayReference(array_KJI: np.ndarray, points_IJK: np.ndarray, interpolation: str = "linear",
                         fillValue: float = 0.0, outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray written plainly, in float64 (the reference the fast path is tested against).

    Also the fallback for arrays whose memory layout the fast path does not handle (negative or
    zero strides).
    """
    validateInterpolation(interpolation)
    if array_KJI.ndim != 3:
        raise CurvedSectionsError(f"expected a 3D scalar array, got {array_KJI.ndim} dimensions")
    points_IJK = np.asarray(points_IJK, dtype=float)
    outShape = points_IJK.shape[:-1]
    flatPoints = points_IJK.reshape(-1, 3)
    inside = insideMask(flatPoints, array_KJI.shape)
    dtype = array_KJI.dtype if outputDtype is None else np.dtype(outputDtype)
    values = np.full(len(flatPoints), fillValue, dtype=dtype)
    if inside.any():
        insidePoints = flatPoints[inside]
        perAxis = [
            _neighbourIndicesAndWeights(insidePoints[:, axis], array_KJI.shape[2 - axis], interpolation)
            for axis in range(3)
        ]
        values[inside] = _weightedGather(array_KJI, perAxis, dtype)
    return values.reshape(outShape), inside.reshape(outShape)


def _weightedGather(array_KJI: np.ndarray, perAxis, dtype) -> np.ndarray:
    tapsI, tapsJ, tapsK = perAxis
    if tapsI[0][1] is None:  # nearest: a single tap per axis
        return array_KJI[tapsK[0][0], tapsJ[0][0], tapsI[0][0]].astype(dtype, copy=False)
    accumulator = np.zeros(len(tapsI[0][0]), dtype=np.float64)
    for indexK, weightK in tapsK:
        for indexJ, weightJ in tapsJ:
            weightKJ = weightK * weightJ
            for indexI, weightI in tapsI:
                accumulator += (weightKJ * weightI) * array_KJI[indexK, indexJ, indexI]
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        accumulator = np.clip(np.rint(accumulator), info.min, info.max)
    return accumulator.astype(dtype)


# --- Fast path -------------------------------------------------------------------------------
#
# The same semantics as sampleArrayReference, computed differently:
# - points are processed in chunks of CHUNK_POINTS, with per-thread buffers reused from chunk to
#   chunk (no temporaries: every numpy call writes into a buffer with out=), so the work stays in
#   the processor's cache and the chunks run on several threads (numpy releases the GIL);
# - the volume is read through one flat view of its own memory with np.take (mode="clip", so an
#   index can never leave the array), a view shifted by each kernel tap's constant offset;
# - weights and sums are float32 where the voxel type fits in float32 (8 and 16 bit integers,
#   float32 volumes) and the output is float32 or a small integer, float64 otherwise;
# - a chunk whose points all lie well inside the volume skips clamping and the inside test; other
#   chunks clamp coordinates so that every kernel tap is a valid index. For linear interpolation
#   clamping the coordinate to [0, n - 1] is the same as repeating the border voxel; for cubic the
#   taps themselves are clamped, as in the reference.
# Results agree with the reference to float32 rounding (about 1e-7 of the value range); cubic
# sampling of large grids of 8 and 16 bit volumes goes through VTK instead (see further below).
# Buffers: about 8 MB per sampling thread, kept for the next call.

CHUNK_POINTS = 32768
# sampleArrayWorld splits its points into this many tiles a thread (of at least CHUNK_POINTS points each).
TILES_PER_THREAD = 2
# sampleArrayWorld walks a grid whose columns run closer in memory than its rows in strips this many columns wide.
STRIP_COLUMNS = 16

# Nearest and linear sampling through Backend's kernels where numba is installed (same results).
USE_COMPILED = True

# Voxel types whose values float32 holds exactly.
_FLOAT32_EXACT_DTYPES = frozenset(np.dtype(name) for name in ("bool", "int8", "uint8", "int16", "uint16", "float32"))

_workspaces = threading.local()


def _flatView(array_KJI: np.ndarray):
    """(1D view of the array's memory, element strides (k, j, i)), or None where no such view exists."""
    if array_KJI.flags.c_contiguous:
        _, nj, ni = array_KJI.shape
        return array_KJI.reshape(-1), (nj * ni, ni, 1)
    itemSize = array_KJI.itemsize
    if any(stride <= 0 or stride % itemSize for stride in array_KJI.strides):
        return None
    strides = tuple(stride // itemSize for stride in array_KJI.strides)
    span = sum((size - 1) * stride for size, stride in zip(array_KJI.shape, strides)) + 1
    return np.lib.stride_tricks.as_strided(array_KJI, shape=(span,), strides=(itemSize,), writeable=False), strides


class _Workspace:
    """Per-thread buffers of CHUNK_POINTS elements, by name and type."""

    def __init__(self):
        self.buffers = {}

    def get(self, name: str, dtype, count: int) -> np.ndarray:
        key = (name, np.dtype(dtype))
        buffer = self.buffers.get(key)
        if buffer is None or len(buffer) < count:
            buffer = self.buffers[key] = np.empty(max(count, CHUNK_POINTS), dtype)
        return buffer[:count]


def _workspace() -> _Workspace:
    workspace = getattr(_workspaces, "workspace", None)
    if workspace is None:
        workspace = _workspaces.workspace = _Workspace()
    return workspace


class _SamplingPlan:
    """What every chunk of one sampling call shares: the volume's flat view, types, kernel offsets."""

    def __init__(self, array_KJI: np.ndarray, flatView, interpolation: str, fillValue: float, outputDtype):
        self.flat, (strideK, strideJ, strideI) = flatView
        nk, nj, ni = array_KJI.shape
        self.sizes = (ni, nj, nk)  # per axis of the points: i, j, k
        self.strides = (strideI, strideJ, strideK)
        self.interpolation = interpolation
        self.arrayDtype = array_KJI.dtype
        self.outputDtype = array_KJI.dtype if outputDtype is None else np.dtype(outputDtype)
        self.outputIsInteger = not np.issubdtype(self.outputDtype, np.inexact)
        smallInteger = self.outputIsInteger and self.outputDtype.itemsize <= 2
        float32Output = self.outputDtype == np.float32 or smallInteger or self.outputDtype == np.bool_
        self.computeDtype = np.dtype(np.float32 if array_KJI.dtype in _FLOAT32_EXACT_DTYPES and float32Output
                                     else np.float64)
        self.fill = np.full(1, fillValue, dtype=self.outputDtype)[0]  # cast as np.full casts it
        # Kernel taps: offsets of the shifted views, per axis the step to the next tap (0 on an axis of
        # one voxel, whose taps all repeat it).
        self.tapSteps = tuple(stride if size > 1 else 0 for size, stride in zip(self.sizes, self.strides))
        stepI, stepJ, stepK = self.tapSteps
        taps = {"nearest": 1, "linear": 2, "cubic": 4}[interpolation]
        self.offsets = [[[a * stepK + b * stepJ + c * stepI for c in range(taps)] for b in range(taps)]
                        for a in range(taps)]
        self.views = {offset: self.flat[offset:] for plane in self.offsets for row in plane for offset in row}
        # Chunks whose every point satisfies low <= coordinate < size - high need no clamping.
        self.interiorMargins = {"nearest": (-0.5, 0.5), "linear": (0.0, 1.0), "cubic": (1.0, 2.0)}[interpolation]
        self.kernel = {"nearest": _nearestChunk, "linear": _linearChunk, "cubic": _cubicChunk}[interpolation]

    def isInterior(self, coordinates, bounds=None) -> bool:
        """Whether every point of a chunk is far enough inside to skip clamping. bounds, when given, are
        (lowest, highest) coordinate per axis already known to enclose the chunk's (conservatively)."""
        low, high = self.interiorMargins
        if bounds is None:
            bounds = [(c.min(), c.max()) for c in coordinates]
        return all(bool(lowest >= low) and bool(highest < size - high)
                   for (lowest, highest), size in zip(bounds, self.sizes))

    def writeResult(self, workspace: _Workspace, result: np.ndarray, values: np.ndarray) -> None:
        """Stores a chunk's interpolated values (computeDtype) in values (outputDtype), as the reference
        does: integers rounded and clipped to their range."""
        if self.outputIsInteger and self.outputDtype != np.bool_:
            info = np.iinfo(self.outputDtype)
            np.rint(result, out=result)
            np.clip(result, info.min, info.max, out=result)
        np.copyto(values, result, casting="unsafe")


def _insideAlongAxis(coordinate, size, inside, scratch) -> None:
    """inside &= (-0.5 <= coordinate <= size - 0.5); NaN is outside."""
    np.greater_equal(coordinate, -0.5, out=scratch)
    inside &= scratch
    np.less_equal(coordinate, size - 0.5, out=scratch)
    inside &= scratch


def _fillOutside(plan: _SamplingPlan, workspace: _Workspace, values, inside) -> None:
    outside = workspace.get("outside", bool, len(inside))
    np.logical_not(inside, out=outside)
    if outside.any():
        np.copyto(values, plan.fill, where=outside, casting="unsafe")


def _accumulateIndex(index, floor, stride, first: bool) -> None:
    if first:
        np.multiply(floor, stride, out=index)
    else:
        if stride != 1:
            np.multiply(floor, stride, out=floor)
        index += floor


def _nearestChunk(plan: _SamplingPlan, workspace: _Workspace, coordinates, values, inside, bounds=None) -> None:
    count = len(values)
    border = not plan.isInterior(coordinates, bounds)
    inside.fill(True)
    scratch = workspace.get("scratch", bool, count)
    index = workspace.get("index", np.float64, count)
    for axis in (2, 1, 0):
        coordinate, size = coordinates[axis], plan.sizes[axis]
        if border:
            _insideAlongAxis(coordinate, size, inside, scratch)
        np.add(coordinate, 0.5, out=coordinate)
        np.floor(coordinate, out=coordinate)
        if border:  # fmax/fmin also turn NaN into a valid index (the point is masked anyway)
            np.fmax(coordinate, 0.0, out=coordinate)
            np.fmin(coordinate, size - 1.0, out=coordinate)
        _accumulateIndex(index, coordinate, plan.strides[axis], axis == 2)
    base = workspace.get("base", np.intp, count)
    np.copyto(base, index, casting="unsafe")
    if values.dtype == plan.arrayDtype:
        np.take(plan.flat, base, out=values, mode="clip")
    else:
        tap = workspace.get("tap0", plan.arrayDtype, count)
        np.take(plan.flat, base, out=tap, mode="clip")
        np.copyto(values, tap, casting="unsafe")
    if border:
        _fillOutside(plan, workspace, values, inside)


def _lerp(low, high, fraction, out, dtype) -> np.ndarray:
    """out = low + fraction * (high - low), computed in dtype (exactly low where fraction is 0)."""
    np.subtract(high, low, out=out, dtype=dtype)
    np.multiply(out, fraction, out=out)
    np.add(out, low, out=out, dtype=dtype)
    return out


def _linearChunk(plan: _SamplingPlan, workspace: _Workspace, coordinates, values, inside, bounds=None) -> None:
    count = len(values)
    computeDtype = plan.computeDtype
    border = not plan.isInterior(coordinates, bounds)
    inside.fill(True)
    scratch = workspace.get("scratch", bool, count)
    index = workspace.get("index", np.float64, count)
    floor = workspace.get("floor", np.float64, count)
    fractions = [None, None, None]
    for axis in (2, 1, 0):
        coordinate, size = coordinates[axis], plan.sizes[axis]
        if border:
            # Clamping to [0, n - 1] repeats the border voxel out to the footprint's edge.
            _insideAlongAxis(coordinate, size, inside, scratch)
            np.fmax(coordinate, 0.0, out=coordinate)
            np.fmin(coordinate, size - 1.0, out=coordinate)
        np.floor(coordinate, out=floor)
        if border:  # at n - 1 itself: the last cell with fraction 1, so that the upper tap exists
            np.minimum(floor, max(size - 2, 0), out=floor)
        fractions[axis] = workspace.get(f"fraction{axis}", computeDtype, count)
        np.subtract(coordinate, floor, out=fractions[axis], casting="same_kind")
        _accumulateIndex(index, floor, plan.strides[axis], axis == 2)
    base = workspace.get("base", np.intp, count)
    np.copyto(base, index, casting="unsafe")

    low = workspace.get("tap0", plan.arrayDtype, count)
    high = workspace.get("tap1", plan.arrayDtype, count)
    views, offsets = plan.views, plan.offsets
    fractionI, fractionJ, fractionK = fractions
    planes = []
    for a in range(2):
        rows = []
        for b in range(2):
            np.take(views[offsets[a][b][0]], base, out=low, mode="clip")
            np.take(views[offsets[a][b][1]], base, out=high, mode="clip")
            rows.append(_lerp(low, high, fractionI, workspace.get(f"row{a}{b}", computeDtype, count), computeDtype))
        planes.append(_lerp(rows[0], rows[1], fractionJ, workspace.get(f"plane{a}", computeDtype, count),
                            computeDtype))
    if values.dtype == computeDtype:
        _lerp(planes[0], planes[1], fractionK, values, computeDtype)
    else:
        total = _lerp(planes[0], planes[1], fractionK, workspace.get("total", computeDtype, count), computeDtype)
        plan.writeResult(workspace, total, values)
    if border:
        _fillOutside(plan, workspace, values, inside)


def _keysWeightsInto(fraction, weights, scratch) -> None:
    """The four Keys (a = -0.5) weights of fraction, written into weights[0..3] (w1 = 1 - the others,
    so that the weights are (0, 1, 0, 0) exactly at a voxel centre)."""
    w0, w1, w2, w3 = weights
    np.multiply(fraction, -0.5, out=w0)  # w0 = ((-t / 2 + 1) t - 1 / 2) t
    w0 += 1.0
    w0 *= fraction
    w0 -= 0.5
    w0 *= fraction
    np.multiply(fraction, -1.5, out=w2)  # w2 = ((-3 t / 2 + 2) t + 1 / 2) t
    w2 += 2.0
    w2 *= fraction
    w2 += 0.5
    w2 *= fraction
    np.subtract(fraction, 1.0, out=w3)  # w3 = (t - 1) t^2 / 2
    w3 *= fraction
    w3 *= fraction
    w3 *= 0.5
    np.add(w0, w2, out=scratch)
    scratch += w3
    np.subtract(1.0, scratch, out=w1)


def _cubicChunk(plan: _SamplingPlan, workspace: _Workspace, coordinates, values, inside, bounds=None) -> None:
    count = len(values)
    computeDtype = plan.computeDtype
    border = not plan.isInterior(coordinates, bounds)
    inside.fill(True)
    scratchBool = workspace.get("scratch", bool, count)
    scratch = workspace.get("scratchValue", computeDtype, count)
    index = workspace.get("index", np.float64, count)
    floor = workspace.get("floor", np.float64, count)
    weights = [None, None, None]
    tapIndices = [None, None, None]  # border chunks: per axis, the clamped index (times stride) of each tap
    for axis in (2, 1, 0):
        coordinate, size, stride = coordinates[axis], plan.sizes[axis], plan.strides[axis]
        if border:
            _insideAlongAxis(coordinate, size, inside, scratchBool)
            np.fmax(coordinate, -1.0, out=coordinate)  # leaves inside points as they are; NaN -> -1
            np.fmin(coordinate, float(size), out=coordinate)
        np.floor(coordinate, out=floor)
        fraction = workspace.get(f"fraction{axis}", computeDtype, count)
        np.subtract(coordinate, floor, out=fraction, casting="same_kind")
        weights[axis] = [workspace.get(f"weight{axis}{tap}", computeDtype, count) for tap in range(4)]
        _keysWeightsInto(fraction, weights[axis], scratch)
        if border:
            tapIndices[axis] = []
            for tap in range(4):
                tapIndex = workspace.get(f"tapIndex{axis}{tap}", np.float64, count)
                np.add(floor, tap - 1.0, out=tapIndex)
                np.clip(tapIndex, 0.0, size - 1.0, out=tapIndex)
                np.multiply(tapIndex, stride, out=tapIndex)
                tapIndices[axis].append(tapIndex)
        else:
            floor -= 1.0  # the first tap
            _accumulateIndex(index, floor, stride, axis == 2)
    base = workspace.get("base", np.intp, count)
    if not border:
        np.copyto(base, index, casting="unsafe")

    tap = workspace.get("tap0", plan.arrayDtype, count)
    term = workspace.get("term", computeDtype, count)
    rowSum = workspace.get("rowSum", computeDtype, count)
    planeSum = workspace.get("planeSum", computeDtype, count)
    total = values if values.dtype == computeDtype else workspace.get("total", computeDtype, count)
    weightsI, weightsJ, weightsK = weights
    for a in range(4):
        for b in range(4):
            if border:
                np.add(tapIndices[2][a], tapIndices[1][b], out=index)
            for c in range(4):
                if border:
                    np.add(index, tapIndices[0][c], out=floor)
                    np.copyto(base, floor, casting="unsafe")
                    np.take(plan.flat, base, out=tap, mode="clip")
                else:
                    np.take(plan.views[plan.offsets[a][b][c]], base, out=tap, mode="clip")
                if c == 0:
                    np.multiply(tap, weightsI[0], out=rowSum, dtype=computeDtype)
                else:
                    np.multiply(tap, weightsI[c], out=term, dtype=computeDtype)
                    rowSum += term
            if b == 0:
                np.multiply(rowSum, weightsJ[0], out=planeSum)
            else:
                rowSum *= weightsJ[b]
                planeSum += rowSum
        if a == 0:
            np.multiply(planeSum, weightsK[0], out=total)
        else:
            planeSum *= weightsK[a]
            total += planeSum
    if total is not values:
        plan.writeResult(workspace, total, values)
    if border:
        _fillOutside(plan, workspace, values, inside)



# --- Cubic interpolation through VTK -----------------------------------------------------------
#
# Keys' kernel has 64 taps: in numpy, 64 gathers a point. vtkImageReslice computes the same kernel
# (a = -0.5, taps clamped at the border) in C++ on VTK's threads, 2 to 3 times faster, reading the
# volume in place (memory-mapped arrays too). It is used for integer volumes of up to 16 bits
# sampled into float32 (CTs, MRs): the inside mask and the fill value are applied here from the
# points themselves, so that they are exactly those of the reference; VTK resolves positions to
# 1/65536 of a voxel (its fixed-point floor): a difference from the reference of a few 1e-5 of the
# value range at most (where values vary fastest), none at voxel centres. Set USE_VTK_CUBIC to False
# to use numpy only.

USE_VTK_CUBIC = True
_VTK_CUBIC_MINIMUM_POINTS = 16384  # below, setting VTK up costs more than it saves
_VTK_CUBIC_DTYPES = frozenset(np.dtype(name) for name in ("int8", "uint8", "int16", "uint16"))
_FAR_OUTSIDE = -1.0e6  # stands for NaN points in VTK's displacement grid (they are outside anyway)


def _useVtkCubic(plan: _SamplingPlan, array_KJI: np.ndarray, pointCount: int) -> bool:
    return (USE_VTK_CUBIC and plan.interpolation == "cubic" and pointCount >= _VTK_CUBIC_MINIMUM_POINTS
            and plan.outputDtype == np.float32
            and array_KJI.dtype in _VTK_CUBIC_DTYPES and array_KJI.dtype.isnative and array_KJI.flags.c_contiguous)


def _vtkCubic(plan: _SamplingPlan, array_KJI: np.ndarray, shape, coordinatePlane) -> tuple[np.ndarray, np.ndarray]:
    """Cubic sampling of a (rows, columns) grid of points through vtkImageReslice and a displacement
    grid (vtkGridTransform) that sends output pixel (c, r) to its point; coordinatePlane(axis) gives
    the grid's coordinates along one axis, (rows, columns). Returns (values, inside)."""
    import vtk
    from vtk.util import numpy_support

    rows, columns = shape
    inside = np.ones((rows, columns), bool)
    scratch = np.empty((rows, columns), bool)
    displacement = np.empty((rows, columns, 3))
    gridPositions = (np.arange(columns, dtype=float), np.arange(rows, dtype=float)[:, np.newaxis], 0.0)
    for axis, size in enumerate(plan.sizes):
        coordinate = coordinatePlane(axis)
        _insideAlongAxis(coordinate, size, inside, scratch)
        if not np.isfinite(coordinate).all():  # NaN and far points: finite points outside, within VTK's range
            coordinate = np.nan_to_num(coordinate, nan=_FAR_OUTSIDE)
        if not inside.all():  # only points outside change
            coordinate = np.clip(coordinate, _FAR_OUTSIDE, -_FAR_OUTSIDE)
        np.subtract(coordinate, gridPositions[axis], out=displacement[..., axis])
    grid = vtk.vtkImageData()
    grid.SetDimensions(columns, rows, 1)
    grid.GetPointData().SetScalars(numpy_support.numpy_to_vtk(displacement.reshape(-1, 3), deep=False))
    transform = vtk.vtkGridTransform()
    transform.SetDisplacementGridData(grid)
    transform.SetInterpolationModeToLinear()  # exact at the grid's own nodes, which are the output pixels
    image = vtk.vtkImageData()  # the volume's memory, origin 0 and spacing 1: (i, j, k) coordinates
    image.SetDimensions(array_KJI.shape[::-1])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array_KJI.reshape(-1), deep=False))
    reslice = vtk.vtkImageReslice()
    reslice.SetInputData(image)
    reslice.SetResliceTransform(transform)
    reslice.SetOutputExtent(0, columns - 1, 0, rows - 1, 0, 0)
    reslice.SetOutputOrigin(0.0, 0.0, 0.0)
    reslice.SetOutputSpacing(1.0, 1.0, 1.0)
    reslice.SetOutputScalarType(vtk.VTK_FLOAT)
    reslice.SetInterpolationModeToCubic()
    # VTK interpolates a little past the footprint, so that every point inside ours gets a value.
    reslice.SetBorder(True)
    reslice.SetBorderThickness(0.5 + 1e-6)
    reslice.SetBackgroundLevel(float(plan.fill))
    reslice.SetNumberOfThreads(1 if onSideThread() else threadCount())
    reslice.Update()
    values = numpy_support.vtk_to_numpy(reslice.GetOutput().GetPointData().GetScalars()).reshape(rows, columns)
    values = np.array(values, dtype=np.float32)  # our own memory, not the filter's
    np.logical_not(inside, out=scratch)
    np.copyto(values, plan.fill, where=scratch)
    return values, inside


def _prepare(array_KJI: np.ndarray, interpolation: str, fillValue: float, outputDtype):
    """A sampling plan, or None where the array's layout needs the reference implementation."""
    validateInterpolation(interpolation)
    if array_KJI.ndim != 3:
        raise CurvedSectionsError(f"expected a 3D scalar array, got {array_KJI.ndim} dimensions")
    if array_KJI.size == 0 or array_KJI.dtype.kind not in "biuf":
        return None
    flatView = _flatView(array_KJI)
    if flatView is None:
        return None
    plan = _SamplingPlan(array_KJI, flatView, interpolation, fillValue, outputDtype)
    plan.compiled = Backend.CompiledPlan.make(plan) if USE_COMPILED else None
    return plan


def sampleArray(array_KJI: np.ndarray, points_IJK: np.ndarray, interpolation: str = "linear",
                fillValue: float = 0.0, outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """Samples array_KJI at points_IJK (..., 3).

    Returns (values with shape points_IJK.shape[:-1], inside mask of the same shape). Values of
    points outside the volume are fillValue. With outputDtype None the array's own type is kept
    (meant for nearest sampling of label maps).
    """
    plan = _prepare(array_KJI, interpolation, fillValue, outputDtype)
    if plan is None:
        return sampleArrayReference(array_KJI, points_IJK, interpolation, fillValue, outputDtype)
    return _sampleArrayWithPlan(plan, array_KJI, points_IJK)


def _sampleArrayWithPlan(plan: _SamplingPlan, array_KJI: np.ndarray, points_IJK: np.ndarray):
    points_IJK = np.asarray(points_IJK, dtype=float)
    if points_IJK.shape[-1:] != (3,):
        raise CurvedSectionsError(f"expected points of shape (..., 3), got {points_IJK.shape}")
    outShape = points_IJK.shape[:-1]
    flatPoints = points_IJK.reshape(-1, 3)
    if _useVtkCubic(plan, array_KJI, len(flatPoints)):
        width = min(len(flatPoints), 1024)  # a 2D output, which VTK splits between its threads
        height = -(-len(flatPoints) // width)
        grid = np.full((height * width, 3), _FAR_OUTSIDE)
        grid[:len(flatPoints)] = flatPoints
        grid = grid.reshape(height, width, 3)
        values, inside = _vtkCubic(plan, array_KJI, (height, width), lambda axis: grid[..., axis])
        return (values.reshape(-1)[:len(flatPoints)].reshape(outShape),
                inside.reshape(-1)[:len(flatPoints)].reshape(outShape))
    values = np.empty(len(flatPoints), plan.outputDtype)
    inside = np.empty(len(flatPoints), bool)

    def work(start):
        stop = min(start + CHUNK_POINTS, len(flatPoints))
        if plan.compiled is not None:
            plan.compiled.samplePoints(flatPoints, start, stop, values, inside)
            return
        workspace = _workspace()
        coordinates = [workspace.get(f"coordinate{axis}", np.float64, stop - start) for axis in range(3)]
        for axis in range(3):
            np.copyto(coordinates[axis], flatPoints[start:stop, axis])
        plan.kernel(plan, workspace, coordinates, values[start:stop], inside[start:stop])

    runChunks(work, range(0, len(flatPoints), CHUNK_POINTS))
    return values.reshape(outShape), inside.reshape(outShape)


def sampleArrayWorld(array_KJI: np.ndarray, points_World: np.ndarray, worldToIjk: np.ndarray,
                     interpolation: str = "linear", fillValue: float = 0.0,
                     outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray(array_KJI, applyHomogeneous(worldToIjk, points_World), ...): the same values and inside mask,
    bit for bit, for world points (..., 3) and the 4x4 affine matrix from world to voxel (i, j, k) coordinates.

    Where the compiled kernels apply, they map each point themselves, rounding as applyHomogeneous does
    (Backend.affineRounding), so that no array of voxel coordinates is made (for the 263,000 points of
    a free-form section that took as long as the sampling), and they walk a (rows, columns) grid of points along
    its rows or in narrow strips of columns, whichever keeps neighbouring points closer in the volume's memory.
    """
    matrix = np.ascontiguousarray(worldToIjk, dtype=float)
    points_World = np.asarray(points_World, dtype=float)
    plan = _prepare(array_KJI, interpolation, fillValue, outputDtype)
    if plan is None:
        return sampleArrayReference(array_KJI, applyHomogeneous(matrix, points_World), interpolation, fillValue,
                                    outputDtype)
    fused = Backend.affineRounding() if plan.compiled is not None else None
    # applyHomogeneous's matrix product takes BLAS's matrix-matrix path (the rounding affineRounding found) for
    # C-contiguous points, at least 2 a row; other layouts are rounded otherwise by numpy: mapped by it here.
    if (fused is None or points_World.ndim < 2 or points_World.shape[-1] != 3 or points_World.shape[-2] < 2
            or not points_World.flags.c_contiguous or matrix.shape != (4, 4)):
        return _sampleArrayWithPlan(plan, array_KJI, applyHomogeneous(matrix, points_World))
    outShape = points_World.shape[:-1]
    columns = outShape[-1]
    rows = int(np.prod(outShape[:-1]))
    flatPoints = points_World.reshape(-1, 3)
    # Few tiles of equal size: two a thread (of at least CHUNK_POINTS points), not one every CHUNK_POINTS points.
    # The kernel walks a tile in blocks of its own, so larger tiles cost nothing, while each tile handed to a thread
    # costs a hand-over, and tiles of unequal sizes left one thread working alone at the end (263,000 points: 11
    # tiles, the last a third of the others; 10 to 15 % slower).
    threads = 1 if onSideThread() else threadCount()  # a side thread samples alone, in one tile
    tileCount = 1 if threads == 1 else max(1, min(TILES_PER_THREAD * threads, rows * columns // CHUNK_POINTS))
    if _walkInStrips(flatPoints.reshape(rows, columns, 3), matrix, plan.strides):
        # tiles of whole strips of columns, each walked in strips of STRIP_COLUMNS columns, row by row
        tiles = _evenTiles(-(-columns // STRIP_COLUMNS), tileCount, lambda first, end: (
            0, rows, first * STRIP_COLUMNS, min(end * STRIP_COLUMNS, columns)))
        stripColumns = STRIP_COLUMNS
    elif columns <= CHUNK_POINTS:  # tiles of whole rows, walked row by row
        tiles = _evenTiles(rows, tileCount, lambda first, end: (first, end, 0, columns))
        stripColumns = columns
    else:  # tiles of pieces of one row
        tiles = [(row, row + 1, column, min(column + CHUNK_POINTS, columns))
                 for row in range(rows) for column in range(0, columns, CHUNK_POINTS)]
        stripColumns = CHUNK_POINTS
    values = np.empty(rows * columns, plan.outputDtype)
    inside = np.empty(rows * columns, bool)
    matrix3x4 = np.ascontiguousarray(matrix[:3])
    runChunks(lambda tile: plan.compiled.sampleWorldTile(flatPoints, matrix3x4, fused, columns, tile, stripColumns,
                                                          values, inside), tiles)
    return values.reshape(outShape), inside.reshape(outShape)


def _evenTiles(count: int, tileCount: int, tile) -> list:
    """tile(first, end) for at most tileCount ranges of sizes differing by at most one, covering range(count)."""
    tileCount = max(1, min(tileCount, count))
    edges = [count * index // tileCount for index in range(tileCount + 1)]
    return [tile(first, end) for first, end in zip(edges[:-1], edges[1:]) if end > first]


def _walkInStrips(points_World: np.ndarray, worldToIjk: np.ndarray, strides_IJK) -> bool:
    """Whether to walk a (rows, columns, 3) grid of points in narrow strips of columns rather than row by row:
    where its neighbouring points lie closer in the volume's memory down its columns than along its rows (the
    median over a sparse sample of points and their neighbours, in elements; NaN points left out). The rows of a
    flattened free-form image cross the slices: row by row, its sampling took 1.8 times as long."""
    rows, columns = points_World.shape[:2]
    if rows < 2 or columns < 2 * STRIP_COLUMNS:
        return False
    sampleRows = (np.arange(8) * (rows - 2) // 7)[:, np.newaxis]  # 8 x 8 points (some repeated on small grids)
    sampleColumns = np.arange(8) * (columns - 2) // 7
    start = points_World[sampleRows, sampleColumns]
    weights = np.abs(np.asarray(strides_IJK, dtype=float))
    with np.errstate(invalid="ignore"):  # NaN and infinite points
        along, down = [(np.abs((points_World[sampleRows + rowStep, sampleColumns + columnStep] - start)
                               @ worldToIjk[:3, :3].T) @ weights).ravel() for rowStep, columnStep in ((0, 1), (1, 0))]
    finite = np.isfinite(along) & np.isfinite(down)
    if not finite.any():
        return False
    along, down = np.sort(along[finite]), np.sort(down[finite])  # their medians, near enough
    return bool(down[len(down) // 2] < along[len(along) // 2])


def sampleRuledGrid(array_KJI: np.ndarray, columnOrigins_IJK: np.ndarray, rowStep_IJK: np.ndarray, rowCount: int,
                    interpolation: str = "linear", fillValue: float = 0.0, outputDtype=np.float32,
                    valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray at the grid points_IJK[r, c] = columnOrigins_IJK[c] + r * rowStep_IJK, without
    making that (rows, columns, 3) array: the grid of a ruled surface, whose rows are translates of
    its directrix.

    Returns (values, inside), both (rowCount, columns). Where valid (rows, columns) is False, the
    pixel gets the fill value and is not inside (pixels off the surface); the compiled kernels do not
    sample such pixels at all (the other paths sample them, then mask them: the same results).
    """
    columnOrigins_IJK = np.asarray(columnOrigins_IJK, dtype=float).reshape(-1, 3)
    rowStep_IJK = np.asarray(rowStep_IJK, dtype=float).reshape(3)
    rowCount = int(rowCount)
    plan = _prepare(array_KJI, interpolation, fillValue, outputDtype)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.all():
            valid = None
    # Only the compiled kernels skip invalid pixels; C-contiguous so that they index it as a plain 2D array.
    compiledValid = (np.ascontiguousarray(valid) if valid is not None and plan is not None
                     and plan.compiled is not None and valid.shape == (rowCount, len(columnOrigins_IJK)) else None)
    if plan is None:
        points = columnOrigins_IJK[np.newaxis] + np.arange(rowCount)[:, np.newaxis, np.newaxis] * rowStep_IJK
        values, inside = sampleArrayReference(array_KJI, points, interpolation, fillValue, outputDtype)
    elif _useVtkCubic(plan, array_KJI, rowCount * len(columnOrigins_IJK)):
        rows = np.arange(rowCount, dtype=float)[:, np.newaxis]
        values, inside = _vtkCubic(plan, array_KJI, (rowCount, len(columnOrigins_IJK)),
                                   lambda axis: columnOrigins_IJK[:, axis] + rows * rowStep_IJK[axis])
    else:
        columns = len(columnOrigins_IJK)
        values = np.empty((rowCount, columns), plan.outputDtype)
        inside = np.empty((rowCount, columns), bool)
        originsByAxis = np.ascontiguousarray(columnOrigins_IJK.T)  # (3, columns)
        rowTerms = np.arange(rowCount)[:, np.newaxis] * rowStep_IJK  # (rows, 3)
        # Bounds of a tile without looking at its points: rounding is monotonic, so the sum of the lowest
        # origin and the lowest row term is at most every computed coordinate (NaN: never interior).
        originBounds = [(np.min(originsByAxis[axis]), np.max(originsByAxis[axis])) for axis in range(3)]
        # Tiles of whole rows (or pieces of one row when a row is longer than a chunk): contiguous in
        # the output, so each tile writes straight into values and inside.
        if columns <= CHUNK_POINTS:
            rowsPerTile = max(1, CHUNK_POINTS // max(columns, 1))
            tiles = [(row, min(row + rowsPerTile, rowCount), 0, columns) for row in range(0, rowCount, rowsPerTile)]
        else:
            tiles = [(row, row + 1, column, min(column + CHUNK_POINTS, columns))
                     for row in range(rowCount) for column in range(0, columns, CHUNK_POINTS)]

        def work(tile):
            firstRow, endRow, firstColumn, endColumn = tile
            if plan.compiled is not None:
                plan.compiled.sampleGrid(columnOrigins_IJK, rowStep_IJK, firstRow, endRow, firstColumn, endColumn,
                                         values, inside, compiledValid)
                return
            shape = (endRow - firstRow, endColumn - firstColumn)
            workspace = _workspace()
            coordinates = []
            for axis in range(3):
                coordinate = workspace.get(f"coordinate{axis}", np.float64, shape[0] * shape[1])
                np.add(originsByAxis[axis, firstColumn:endColumn], rowTerms[firstRow:endRow, axis:axis + 1],
                       out=coordinate.reshape(shape))
                coordinates.append(coordinate)
            bounds = None
            if firstColumn == 0 and endColumn == columns:
                bounds = []
                for axis, (lowest, highest) in enumerate(originBounds):
                    first, last = rowTerms[firstRow, axis], rowTerms[endRow - 1, axis]
                    bounds.append((lowest + min(first, last), highest + max(first, last)))
            plan.kernel(plan, workspace, coordinates, values[firstRow:endRow, firstColumn:endColumn].reshape(-1),
                        inside[firstRow:endRow, firstColumn:endColumn].reshape(-1), bounds)

        if rowCount and columns:
            runChunks(work, tiles)
    if valid is not None and (compiledValid is None or not rowCount or not len(columnOrigins_IJK)):
        inside &= valid
        np.copyto(values, np.full(1, fillValue, values.dtype)[0], where=~valid, casting="unsafe")
    return values, inside
