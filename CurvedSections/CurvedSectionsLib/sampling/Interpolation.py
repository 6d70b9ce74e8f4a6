"""Interpolating a volume array at voxel coordinates, chunk by chunk, in numpy: the sampling plan and the chunk
kernels of the nearest, linear and cubic modes. No MRML.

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

How the chunks compute it:
- points are processed in chunks of CHUNK_POINTS, with per-thread buffers reused from chunk to
  chunk (no temporaries: every numpy call writes into a buffer with out=), so the work stays in
  the processor's cache and the chunks run on several threads (numpy releases the GIL);
- the volume is read through one flat view of its own memory with np.take (mode="clip", so an
  index can never leave the array), a view shifted by each kernel tap's constant offset;
- weights and sums are float32 where the voxel type fits in float32 (8 and 16 bit integers,
  float32 volumes) and the output is float32 or a small integer, float64 otherwise;
- a chunk whose points all lie well inside the volume skips clamping and the inside test; other
  chunks clamp coordinates so that every kernel tap is a valid index. For linear interpolation
  clamping the coordinate to [0, n - 1] is the same as repeating the border voxel; for cubic the
  taps themselves are clamped.
Results agree with a float64 evaluation of the same definition (Testing/reference/SamplingReference.py) to
float32 rounding (about 1e-7 of the value range). Buffers: about 8 MB per sampling thread, kept for the next call.
Where the compiled kernels are on, a plan's compiled (CompiledPlan) samples instead of these chunks.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Request import INTERPOLATION_MODES  # one description of the choices
from CurvedSectionsLib.sampling.CompiledPlan import CompiledPlan


def validateInterpolation(interpolation: str) -> str:
    if interpolation not in INTERPOLATION_MODES:
        raise CurvedSectionsError(
            f"interpolation must be one of {', '.join(INTERPOLATION_MODES)}; got {interpolation!r}")
    return interpolation


def applyHomogeneous(matrix4x4: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies a 4x4 affine matrix to points (..., 3)."""
    matrix4x4 = np.asarray(matrix4x4)
    return points @ matrix4x4[:3, :3].T + matrix4x4[:3, 3]


def insideMask(points_IJK: np.ndarray, shape_KJI) -> np.ndarray:
    """True where a point lies within the voxels' footprint [-0.5, n - 0.5] on every axis."""
    limits = np.array(shape_KJI[::-1], dtype=float) - 0.5  # (ni, nj, nk) - 0.5
    with np.errstate(invalid="ignore"):
        return np.all((points_IJK >= -0.5) & (points_IJK <= limits), axis=-1)


# Points a chunk (and a tile of the compiled kernels' grids).
CHUNK_POINTS = 32768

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


class ChunkWorkspace:
    """Per-thread buffers of CHUNK_POINTS elements, by name and type."""

    def __init__(self):
        self.buffers = {}

    def get(self, name: str, dtype, count: int) -> np.ndarray:
        key = (name, np.dtype(dtype))
        buffer = self.buffers.get(key)
        if buffer is None or len(buffer) < count:
            buffer = self.buffers[key] = np.empty(max(count, CHUNK_POINTS), dtype)
        return buffer[:count]


def chunkWorkspace() -> ChunkWorkspace:
    workspace = getattr(_workspaces, "workspace", None)
    if workspace is None:
        workspace = _workspaces.workspace = ChunkWorkspace()
    return workspace


class SamplingPlan:
    """What every chunk of one sampling call shares: the volume's flat view, types, kernel offsets, and the
    compiled kernels bound to them (compiled: a CompiledPlan, or None for the numpy chunks)."""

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
        self.compiled = CompiledPlan.make(self)

    def isInterior(self, coordinates, bounds=None) -> bool:
        """Whether every point of a chunk is far enough inside to skip clamping. bounds, when given, are
        (lowest, highest) coordinate per axis already known to enclose the chunk's (conservatively)."""
        low, high = self.interiorMargins
        if bounds is None:
            bounds = [(c.min(), c.max()) for c in coordinates]
        return all(bool(lowest >= low) and bool(highest < size - high)
                   for (lowest, highest), size in zip(bounds, self.sizes))

    def writeResult(self, workspace: ChunkWorkspace, result: np.ndarray, values: np.ndarray) -> None:
        """Stores a chunk's interpolated values (computeDtype) in values (outputDtype): integers rounded and
        clipped to their range."""
        if self.outputIsInteger and self.outputDtype != np.bool_:
            info = np.iinfo(self.outputDtype)
            np.rint(result, out=result)
            np.clip(result, info.min, info.max, out=result)
        np.copyto(values, result, casting="unsafe")


def insideAlongAxis(coordinate, size, inside, scratch) -> None:
    """inside &= (-0.5 <= coordinate <= size - 0.5); NaN is outside."""
    np.greater_equal(coordinate, -0.5, out=scratch)
    inside &= scratch
    np.less_equal(coordinate, size - 0.5, out=scratch)
    inside &= scratch


def _fillOutside(plan: SamplingPlan, workspace: ChunkWorkspace, values, inside) -> None:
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


def _nearestChunk(plan: SamplingPlan, workspace: ChunkWorkspace, coordinates, values, inside, bounds=None) -> None:
    count = len(values)
    border = not plan.isInterior(coordinates, bounds)
    inside.fill(True)
    scratch = workspace.get("scratch", bool, count)
    index = workspace.get("index", np.float64, count)
    for axis in (2, 1, 0):
        coordinate, size = coordinates[axis], plan.sizes[axis]
        if border:
            insideAlongAxis(coordinate, size, inside, scratch)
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


def _linearChunk(plan: SamplingPlan, workspace: ChunkWorkspace, coordinates, values, inside, bounds=None) -> None:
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
            insideAlongAxis(coordinate, size, inside, scratch)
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


def _cubicChunk(plan: SamplingPlan, workspace: ChunkWorkspace, coordinates, values, inside, bounds=None) -> None:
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
            insideAlongAxis(coordinate, size, inside, scratchBool)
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


def samplingPlan(array_KJI: np.ndarray, interpolation: str, fillValue: float, outputDtype) -> SamplingPlan | None:
    """The plan of sampling array_KJI (3D) in the given mode; None for an empty array (no point is inside it).

    Arrays whose memory no flat view with positive strides covers (negative or zero strides: a reversed or
    broadcast view) are sampled from a C-contiguous copy.
    """
    validateInterpolation(interpolation)
    if array_KJI.ndim != 3:
        raise CurvedSectionsError(f"expected a 3D scalar array, got {array_KJI.ndim} dimensions")
    if array_KJI.dtype.kind not in "biuf":
        raise CurvedSectionsError(f"cannot sample a volume of type {array_KJI.dtype}: a real scalar type is needed")
    if array_KJI.size == 0:
        return None
    flatView = _flatView(array_KJI)
    if flatView is None:
        logging.debug("CurvedSections: sampling a copy of a volume with strides %s", array_KJI.strides)
        array_KJI = np.ascontiguousarray(array_KJI)
        flatView = _flatView(array_KJI)
    return SamplingPlan(array_KJI, flatView, interpolation, fillValue, outputDtype)


def outsideEverywhere(outShape, fillValue: float, outputDtype, arrayDtype) -> tuple[np.ndarray, np.ndarray]:
    """(values, inside) of points none of which is inside the volume: the fill value, False."""
    dtype = np.dtype(arrayDtype if outputDtype is None else outputDtype)
    return np.full(outShape, fillValue, dtype=dtype), np.zeros(outShape, bool)
