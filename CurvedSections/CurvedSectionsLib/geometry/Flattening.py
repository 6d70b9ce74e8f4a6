"""User-driven flattening of free-form surfaces (paper section 4, "Algorithm Description", and its
Appendix after Bennis et al. 1991). Pure numpy, no MRML.

A Coons surface is not developable. Instead of spreading the distortion everywhere, the user picks
where it must be small and along which orientation distances are kept exactly:
1. the reference curve C_u0 = {u = u0}, sampled at points M_j along its arc length;
2. a plane orientation: the normal n of a family of parallel planes (given, or orthogonal to the main
   axis of C_u0);
3. C_u0 is flattened keeping the distances between consecutive M_j and the turning angle in the
   tangent plane at each M_j (its discrete geodesic curvature): C'_u0, turned so that it runs along x;
4. each image column c has its own plane of the family: the one through the point of C_u0 that is where
   C'_u0 reaches the column's x (the same fraction of the way from M_j to M_j+1), column 0's through M_0;
5. each column's plane cuts every iso-curve C_u of the surface; the cut points, ordered by u, form its
   transversal curve C_h (where a plane cuts a C_u twice, the cut closest to the previous transversal
   curve is kept; where it misses one, C_h ends there);
6. C_h of column 0 becomes a straight line through M'_0 at the angle it makes with C_u0 at M_0, and every
   C_h a straight line parallel to it (the column) through its point on C'_u0, keeping the distances
   between consecutive cut points;
7. along each column, a pixel's 3D point is interpolated between the cut points around its y, and the
   image samples the volume there.
Lengths are exact along the lines and along C'_u0 (to the sampled polylines). The image is turned so
that the lines are its columns (axis j) and C'_u0 runs across it (axis i).

Sampling: M_j and the u-samples are `samplesPerPixel` times denser than the pixels, so that the
polylines' lengths stay within about 1e-5 of the surface's continuous arc lengths. Across the lines there
is one a column: every column is the image of an exact plane cut. (The first implementation cut the planes
through every M_j, 4 a pixel, and blended the two lines around each column: four times the cuts, for pixels
3e-5 mm from these on issue 8's benchmark surface, a few thousandths of a pixel on random surfaces, up to
8 % of one where they fold, where a blend of two lines was furthest from the plane cut between them.)

Computation: some 4 cut points a pixel, all in whole-array numpy. The surface is evaluated as
polynomials along its iso-curves (CoonsSurface.IsoCurves: in each patch a cubic in t with fixed
coefficients per u). Where a plane family cuts an iso-curve once (its heights n . S increase along t,
the usual case) the cuts of all planes and curves are found together (_cutsOfIncreasingColumns); the
curves some plane cuts several times are searched one by one, as before. Cut points, distances along
the lines and the raster work on blocks of rows or columns that stay in the processor's caches, on the
sampling threads where that pays. The first, column-by-column implementations are kept as the references
the fast paths are tested against (transversalCutsReference, _rasterReference): results agree to about
1e-11 mm. Where numba is installed the cut search of increasing iso-curves, the cut points and the raster run
compiled kernels instead (FlatteningKernels, loaded by Backend.flatteningKernels): the same
arithmetic in the same order, results equal to the numpy path's bit for bit; USE_COMPILED = False or
CURVED_SECTIONS_COMPILED=0 keeps the numpy path.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.RuledSurface import checkPixelCount, pcaFrame
from CurvedSectionsLib.compute.Threads import threadCount

MINIMUM_LINE_SINE = 0.1  # refuse where the lines come closer than this to tangent to C'_u0

# The cut search, cut points and raster through FlatteningKernels where numba is installed (same results).
USE_COMPILED = True


def _compiledKernels():
    """FlatteningKernels, or None for the numpy path (numba unavailable or disabled, USE_COMPILED off)."""
    return Backend.flatteningKernels() if USE_COMPILED else None


@dataclasses.dataclass(frozen=True)
class ReferenceCurve:
    u0: float
    t: np.ndarray  # (J,) surface parameter t of each M_j
    points_RAS: np.ndarray  # (J, 3): the M_j
    normals_RAS: np.ndarray  # (J, 3): unit surface normals at the M_j
    # the iso-curves u0, u0 - deltaU and u0 + deltaU (_isoCurvesAround), made once for every step that needs them
    curves: object = dataclasses.field(default=None, repr=False, compare=False)


@dataclasses.dataclass(frozen=True)
class LineOrigins:
    """Where the line of each image column crosses C_u0: in 3D on C_u0 (parameter t), and in the plane on C'_u0."""

    t: np.ndarray  # (C,)
    points_RAS: np.ndarray  # (C, 3): on C_u0
    points2D: np.ndarray  # (C, 2): on C'_u0, x = the column's x exactly


@dataclasses.dataclass(frozen=True)
class FlattenedSurface:
    """The flattening and its raster. Image coordinates (x across the lines, y along them) in mm."""

    planeNormal_RAS: np.ndarray
    reference: ReferenceCurve  # the M_j, samplesPerPixel a pixel along C_u0
    lines: LineOrigins  # (C,): where the line of each image column crosses C_u0 and C'_u0
    u: np.ndarray  # (A,) u-samples of the transversal curves; u[referenceColumn] == u0
    referenceColumn: int
    cut_RAS: np.ndarray  # (C, A, 3): the transversal curve of each column's plane, NaN where it has ended
    lineX: np.ndarray  # (C,): x of each flattened line C'_h (of image column c: originXMm + c * stepMm)
    lineY: np.ndarray  # (C, A): y of each cut point on its line, NaN where missing
    reference2D: np.ndarray  # (J, 2): the flattened reference curve C'_u0, the M'_j
    turningAnglesRad: np.ndarray  # (J - 2,): at the interior M_j, kept from 3D
    crossAngleRad: float  # angle between C_h,0 and C_u0 at M_0, kept from 3D
    rowsAlongIncreasingU: bool
    mapping_RAS: np.ndarray  # (rows, columns, 3): each pixel's 3D point, NaN where no quad covers it
    covered: np.ndarray  # (rows, columns)
    stepMm: float
    originXMm: float  # x of column 0
    originYMm: float  # y of row 0

    @property
    def shape(self):
        return self.covered.shape


def _unit(vector):
    return vector / np.linalg.norm(vector, axis=-1, keepdims=True)


def _tangentialAngle(first, second, normal):
    """Signed angle from first to second, both projected on the plane of normal (about normal)."""
    first = first - np.sum(first * normal, axis=-1, keepdims=True) * normal
    second = second - np.sum(second * normal, axis=-1, keepdims=True) * normal
    return np.arctan2(np.sum(normal * np.cross(first, second), axis=-1), np.sum(first * second, axis=-1))


def _tangentialAngleOfVectors(first, second, normal) -> float:
    """_tangentialAngle of three 3-vectors, on Python floats: its roundings (np.sum's from +0.0, np.cross's products
    and differences), without numpy's calls on 3 numbers; np.arctan2 on the two floats, as it runs on 0-d arrays."""
    (f0, f1, f2), (g0, g1, g2), (n0, n1, n2) = (np.asarray(vector, dtype=float).tolist()
                                                for vector in (first, second, normal))
    along = ((f0 * n0 + 0.0) + f1 * n1) + f2 * n2
    f0, f1, f2 = f0 - along * n0, f1 - along * n1, f2 - along * n2
    along = ((g0 * n0 + 0.0) + g1 * n1) + g2 * n2
    g0, g1, g2 = g0 - along * n0, g1 - along * n1, g2 - along * n2
    cross = (f1 * g2 - f2 * g1, f2 * g0 - f0 * g2, f0 * g1 - f1 * g0)
    return float(np.arctan2(((n0 * cross[0] + 0.0) + n1 * cross[1]) + n2 * cross[2],
                            ((f0 * g0 + 0.0) + f1 * g1) + f2 * g2))


def referenceCurve(surface, u0: float, spacingMm: float) -> ReferenceCurve:
    """The iso-curve u = u0 across all patches, sampled every spacingMm of its arc length."""
    if not (isinstance(u0, (int, float)) and 0.0 <= u0 <= 1.0):
        raise CurvedSectionsError(f"the reference curve position u0 must lie in [0, 1], got {u0!r}")
    tMax = surface.knotsMm[-1]
    curve = _isoCurvesAround(surface, u0)  # 0: the same points as surface.evaluate(u0, t), to round-off, faster
    lengthEstimate = _arcLengthsMm(curve, np.linspace(0.0, tMax, 257))[-1]
    # M_j every spacingMm of the length of a polyline 4 times denser: the curve's arc length to (k h)^2 / 24
    # relative (k its curvature, h a quarter of the spacing), 1.6e-6 at 10 mm radius and a 1 mm step
    denseCount = int(min(max(np.ceil(lengthEstimate / (spacingMm / 4.0)), 256), 200_000)) + 1
    tDense = np.linspace(0.0, tMax, denseCount)
    arc = _arcLengthsMm(curve, tDense)
    count = int(np.floor(arc[-1] / spacingMm + 1e-9)) + 1
    if count < 3:
        raise CurvedSectionsError(f"the reference curve u0 = {u0} is only {arc[-1]:.2f} mm long: "
                                  "too short to flatten")
    t = np.interp(np.arange(count) * spacingMm, arc, tDense)
    kernels = _compiledIsoCurveKernels()
    if kernels is not None:  # the numpy path's operations below, point by point
        points, normals = np.empty((count, 3)), np.empty((count, 3))
        low, high = _neighboursInU(u0)
        kernels.isoCurveNormals(curve.coefficients, curve.innerKnotsMm, curve.knotsMm, curve.lengthsMm, t,
                                high - low, points, normals)
    else:
        patch, s = curve.patchAndLocal(t)  # one patch lookup for the points and the normals
        normals = _isoCurveNormals(curve, u0, t, (patch, s))
        points = curve.evaluateLocal(0, patch, s)
    finite = np.isfinite(normals)
    _refuseWhere(~(finite[:, 0] & finite[:, 1] & finite[:, 2]), lambda j: (
        f"the surface has no tangent plane at M_{j} ({j * spacingMm:.1f} mm along the reference curve u0 = {u0}): "
        "it is degenerate there (its curves meet or run along each other)"))
    return ReferenceCurve(float(u0), t, points, normals, curve)


def _compiledIsoCurveKernels():
    """SurfaceKernels for the reference curve's points, lengths and normals (the iso-curves' kernels), or
    None for the numpy path; under this module's switch (USE_COMPILED), as the flattening's other kernels."""
    return Backend.surfaceKernels() if USE_COMPILED else None


def _arcLengthsMm(curve, t) -> np.ndarray:
    """cumulativeArcLengthMm(curve.evaluate(0, t)) on planes of coordinates (np.linalg.norm's sum of squares, in
    its order); compiled where numba is installed (the same operations, point by point)."""
    kernels = _compiledIsoCurveKernels()
    if kernels is not None:
        lengths = np.empty(len(t))
        kernels.isoCurveArcLengths(curve.coefficients, 0, curve.innerKnotsMm, curve.knotsMm, curve.lengthsMm, t,
                                   lengths)
        return lengths
    x, y, z = curve.localPlanes(0, *curve.patchAndLocal(t))
    chords = np.subtract(x[1:], x[:-1])
    chords *= chords
    difference = np.subtract(y[1:], y[:-1])
    difference *= difference
    chords += difference
    np.subtract(z[1:], z[:-1], out=difference)
    difference *= difference
    chords += difference
    np.sqrt(chords, out=chords)
    lengths = np.empty(len(t))
    lengths[0] = 0.0
    np.cumsum(chords, out=lengths[1:])
    return lengths


NORMAL_DELTA_U = 1e-4  # the finite differences in u of the normals on C_u0, as CoonsSurface.normals'


def _neighboursInU(u0: float) -> tuple[float, float]:
    return min(max(u0 - NORMAL_DELTA_U, 0.0), 1.0), min(max(u0 + NORMAL_DELTA_U, 0.0), 1.0)


def _isoCurvesAround(surface, u0: float):
    """surface.isoCurves([u0, u0 - NORMAL_DELTA_U, u0 + NORMAL_DELTA_U]), those within [0, 1]."""
    return surface.isoCurves([u0, *_neighboursInU(u0)])


def _isoCurveNormals(curves, u0: float, t, local=None) -> np.ndarray:
    """surface.normals(u0, t) (the same finite differences) on the iso-curves u0 and u0 -/+ NORMAL_DELTA_U,
    curves = _isoCurvesAround(surface, u0); local: curves.patchAndLocal(t), if already found. On planes of
    coordinates, with np.cross's and np.linalg.norm's operations in their order."""
    low, high = _neighboursInU(u0)
    patch, s = curves.patchAndLocal(t) if local is None else local
    a = curves.localPlanes(2, patch, s)
    a -= curves.localPlanes(1, patch, s)
    a /= high - low  # dS/du
    b = curves.localPlanes(0, patch, s, derivative=True)
    cross, product = np.empty_like(a), np.empty_like(a[0])
    for axis, (first, second) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(a[first], b[second], out=cross[axis])
        np.multiply(a[second], b[first], out=product)
        cross[axis] -= product
    squares = np.multiply(cross, cross, out=b)
    length = np.add(squares[0], squares[1], out=product)
    length += squares[2]
    np.sqrt(length, out=length)
    normals = np.empty(length.shape + (3,))
    with np.errstate(invalid="ignore", divide="ignore"):
        np.divide(cross, length, out=normals.transpose((normals.ndim - 1, *range(normals.ndim - 1))))
    return normals


def planeNormal(reference: ReferenceCurve, normal_RAS=None) -> np.ndarray:
    """The planes' unit normal, pointing along the reference curve: given, or its main PCA axis."""
    if normal_RAS is None:
        normal = _mainAxis(reference.points_RAS)
    else:
        normal = np.asarray(normal_RAS, dtype=float).reshape(-1)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)):
            raise CurvedSectionsError(f"the plane normal must be 3 finite numbers, got {normal_RAS!r}")
        length = np.linalg.norm(normal)
        if length < 1e-9:
            raise CurvedSectionsError("the plane normal has zero length")
        normal = normal / length
    if normal @ (reference.points_RAS[-1] - reference.points_RAS[0]) < 0:
        normal = -normal
    return normal


def _mainAxis(points_RAS) -> np.ndarray:
    """pcaFrame(points_RAS).axisA_RAS without the rest of the frame: its operations, in its order (pcaFrame itself
    where the curve is closed and its first chord decides); the centered points through a compiled kernel where
    numba is installed (the same operations)."""
    points_RAS = np.asarray(points_RAS, dtype=float)
    kernels = _compiledKernels()
    if kernels is not None and points_RAS.ndim == 2 and points_RAS.shape[1] == 3 and len(points_RAS):
        centered = np.empty(points_RAS.shape)  # the same operations in one pass (the mean's sum row by row)
        kernels.centeredPoints(np.ascontiguousarray(points_RAS), centered)
    else:
        centered = points_RAS - points_RAS.mean(axis=0)
    eigenvalues, eigenvectors = np.linalg.eigh(centered.T @ centered / max(len(points_RAS) - 1, 1))
    axis = eigenvectors[:, ::-1][:, 0]
    along = (points_RAS[-1] - points_RAS[0]) @ axis
    if along < 0:
        return -axis
    if abs(along) < 1e-9 * np.sqrt(max(np.clip(eigenvalues[::-1], 0.0, None)[0], 1e-300)):
        return pcaFrame(points_RAS).axisA_RAS
    return axis


def _checkPlanesCutAcross(reference: ReferenceCurve, normal, spacingMm: float) -> None:
    """Each plane must cut the surface across the reference curve: n . dS/dt > 0 at every M_j."""
    # np.sum(normal * _unit(dS/dt), axis=-1), on planes of coordinates (np.linalg.norm's and np.sum's operations,
    # the sum from +0.0); compiled where numba is installed (the same operations, point by point)
    curves, kernels = reference.curves, _compiledIsoCurveKernels()
    if kernels is not None:
        along = np.empty(len(reference.t))
        kernels.isoCurveAlongNormal(curves.coefficients, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm,
                                    reference.t, np.ascontiguousarray(normal, dtype=float), along)
    else:
        derivative = curves.localPlanes(0, *curves.patchAndLocal(reference.t), derivative=True)
        squares = np.multiply(derivative, derivative)
        length = np.add(squares[0], squares[1])
        length += squares[2]
        np.sqrt(length, out=length)
        derivative /= length
        along = np.multiply(derivative[0], normal[0], out=squares[0])
        along += 0.0
        along += np.multiply(derivative[1], normal[1], out=squares[1])
        along += np.multiply(derivative[2], normal[2], out=squares[2])
    _refuseWhere(along <= 1e-6, lambda j: (
        f"the planes do not cut the surface across the reference curve at M_{j} ({j * spacingMm:.1f} mm "
        f"along it; {int((along <= 1e-6).sum())} of {len(along)} points): the plane normal is nearly "
        "orthogonal to the reference curve there"))


def _refuseWhere(bad: np.ndarray, describe) -> None:
    """Raises at the first bad reference point, with describe(j) and the advice both checks share."""
    indices = np.flatnonzero(bad)
    if len(indices):
        raise CurvedSectionsError(f"{describe(int(indices[0]))}. Choose another plane orientation or reference "
                                  "curve position")


def _uSamples(u0: float, count: int):
    """count samples of [0, 1] that include u0 exactly; returns (u, index of u0)."""
    low = max(1, int(round(u0 * (count - 1))))
    high = max(1, count - 1 - low)
    below = np.linspace(0.0, u0, low + 1) if u0 > 0 else np.array([0.0])
    above = np.linspace(u0, 1.0, high + 1)[1:] if u0 < 1 else np.array([])
    u = np.concatenate((below, above))
    return u, len(below) - 1


def _cutsOnColumn(heights, tGrid, levels, select):
    """t of the crossings of one iso-curve C_u with each plane level, planes in order;
    select(j, candidates, chosenSoFar) chooses among several crossings."""
    # Planes through the boundary curves' ends must not miss them by round-off.
    tolerance = 1e-9 * max(1.0, float(np.abs(heights).max()))
    nearEnds = np.where(np.abs(levels - heights[0]) <= tolerance, heights[0], levels)
    levels = np.where(np.abs(nearEnds - heights[-1]) <= tolerance, heights[-1], nearEnds)
    if np.all(np.diff(heights) > 0):  # the common case: one crossing per plane, found by interpolation
        return np.interp(levels, heights, tGrid, left=np.nan, right=np.nan)
    result = np.full(len(levels), np.nan)
    offsets = heights[:, None] - levels[None, :]  # (B, J)
    crossing = (offsets[:-1] <= 0) & (offsets[1:] > 0) | (offsets[:-1] >= 0) & (offsets[1:] < 0)
    counts = crossing.sum(axis=0)
    once = np.flatnonzero(counts == 1)  # the planes that cut the curve once, all at once
    brackets = np.argmax(crossing[:, once], axis=0)
    fraction = offsets[brackets, once] / (offsets[brackets, once] - offsets[brackets + 1, once])
    result[once] = tGrid[brackets] + fraction * (tGrid[brackets + 1] - tGrid[brackets])
    for j in np.flatnonzero(counts > 1):  # planes in order: select may look at the cut of plane j - 1
        brackets = np.flatnonzero(crossing[:, j])
        fraction = offsets[brackets, j] / (offsets[brackets, j] - offsets[brackets + 1, j])
        candidates = tGrid[brackets] + fraction * (tGrid[brackets + 1] - tGrid[brackets])
        result[j] = candidates[select(j, candidates, result)]
    return result


def _cutsOnFoldedColumn(heights, tGrid, levels, gridPoints, anchors):
    """_cutsOnColumn with transversalCutsReference's choice among several crossings (the cut closest to the
    previous plane's, or to the neighbouring iso-curve's cut anchors[j] where there is none), the points of
    every candidate interpolated at once. gridPoints: the iso-curve's points on tGrid (B, 3)."""
    tolerance = 1e-9 * max(1.0, float(np.abs(heights).max()))
    nearEnds = np.where(np.abs(levels - heights[0]) <= tolerance, heights[0], levels)
    levels = np.where(np.abs(nearEnds - heights[-1]) <= tolerance, heights[-1], nearEnds)
    if np.all(np.diff(heights) > 0):
        return np.interp(levels, heights, tGrid, left=np.nan, right=np.nan)
    offsets = heights[:, None] - levels[None, :]  # (B, J)
    crossing = (offsets[:-1] <= 0) & (offsets[1:] > 0) | (offsets[:-1] >= 0) & (offsets[1:] < 0)
    planes, brackets = np.nonzero(crossing.T)  # by plane, then along t
    fraction = offsets[brackets, planes] / (offsets[brackets, planes] - offsets[brackets + 1, planes])
    candidates = tGrid[brackets] + fraction * (tGrid[brackets + 1] - tGrid[brackets])

    def pointsAt(t):
        return np.stack([np.interp(t, tGrid, gridPoints[:, axis]) for axis in range(3)], axis=-1)
    starts = np.searchsorted(planes, np.arange(len(levels) + 1))
    counts = np.diff(starts)
    result = np.full(len(levels), np.nan)
    result[counts == 1] = candidates[starts[:-1][counts == 1]]
    candidatePoints = pointsAt(candidates)
    chosenPoints = np.full((len(levels), 3), np.nan)
    chosenPoints[counts == 1] = candidatePoints[starts[:-1][counts == 1]]
    anchorPoints = pointsAt(anchors)
    for j in np.flatnonzero(counts > 1):  # planes in order: the choice looks at the cut of plane j - 1
        first, end = starts[j], starts[j + 1]
        anchor = chosenPoints[j - 1] if j > 0 and np.isfinite(result[j - 1]) else anchorPoints[j]
        choice = first if not np.all(np.isfinite(anchor)) else \
            first + int(np.argmin(np.linalg.norm(candidatePoints[first:end] - anchor, axis=-1)))
        result[j], chosenPoints[j] = candidates[choice], candidatePoints[choice]
    return result


def _searchGrid(knotsMm: np.ndarray, tSpacingMm: float) -> np.ndarray:
    """The t at which the cuts are searched: every tSpacingMm, and every patch boundary (knotsMm)."""
    tMax = knotsMm[-1]
    return np.unique(np.concatenate((np.linspace(0.0, tMax, int(np.ceil(tMax / tSpacingMm)) + 1), knotsMm)))


# Cut points handled at a time by the vectorized search, cut points and raster: arrays of a few hundred
# kilobytes stay in the processor's caches, where numpy runs several times faster than from memory.
_BLOCK_POINTS = 1 << 17


def _blocks(count: int, perItem: int):
    """Slices of range(count) holding about _BLOCK_POINTS points each (perItem points per item)."""
    size = max(1, _BLOCK_POINTS // max(1, perItem))
    return [slice(start, min(start + size, count)) for start in range(0, count, size)]


_executor = None
_executorLock = threading.Lock()


# Points below which the blocks are computed in the calling thread: threads cost more than they save.
_THREADED_POINTS = 1 << 16


def _runBlocks(work, blocks, points: int) -> None:
    """work(block) for every block: on Threads.threadCount() threads (numpy and the kernels release the GIL)
    where there are several blocks and points, in the calling thread otherwise. The calling thread is one of
    them: it and threadCount() - 1 threads of the pool take the blocks in turn, each the next one left when it
    is free (a future a thread, not a block: a future's hand-over costs some 0.03 to 0.1 ms of CPU)."""
    global _executor
    threads = min(threadCount(), len(blocks)) if points >= _THREADED_POINTS else 1
    if threads <= 1:
        for block in blocks:
            work(block)
        return
    with _executorLock:
        if _executor is None or _executor._max_workers != threadCount():
            if _executor is not None:  # the thread count changed: the idle threads of the old pool end
                _executor.shutdown(wait=False)
            _executor = ThreadPoolExecutor(max_workers=threadCount(), thread_name_prefix="CurvedSectionsFlattening")
        executor = _executor
    remaining, lock = iter(blocks), threading.Lock()
    failed = []  # after an error, the threads take no more blocks

    def takeBlocks():
        while not failed:
            with lock:
                block = next(remaining, None)
            if block is None:
                return
            try:
                work(block)
            except BaseException:
                failed.append(True)
                raise
    futures = [executor.submit(takeBlocks) for _ in range(threads - 1)]
    try:
        takeBlocks()
    finally:  # every block done (or abandoned) before returning, the first error raised
        for future in futures:
            future.result()


# Blocks of iso-curves a thread of the compiled cut search (and of planes, of the compiled cut points): fewer calls,
# the load still shared when a thread lags.
_SEARCH_BLOCKS_PER_THREAD = 2
# Blocks of image columns a thread of the compiled raster.
_RASTER_BLOCKS_PER_THREAD = 2


def _cutTolerance(levels) -> float:
    """|n . S - level| below which a cut lies on its plane."""
    return 1e-10 + 64 * np.finfo(float).eps * float(np.abs(levels).max(initial=0.0))


class _CutSearch:
    """Heights n . S of the iso-curves as polynomials (IsoCurves), evaluated on the search grid tGrid and at
    any (column, patch, t); tables flattened for np.take, index column * K + patch."""

    def __init__(self, curves, normal, tGrid):
        self.tGrid = tGrid
        self.patchCount = curves.patchCount
        heights = curves.heightCoefficients(normal)  # (A, K, 4)
        self.heightCoefficients = heights
        self.knotsMm, self.inverseLengths = curves.knotsMm[:-1], 1.0 / curves.lengthsMm
        gridPatch, gridS = curves.patchAndLocal(tGrid)
        self.gridPatch = gridPatch
        self.intervalPatch = gridPatch[:-1]  # each interval [tGrid[b], tGrid[b + 1]] lies in one patch
        self.gridS = gridS
        self.sigmaGrid = gridPatch + gridS  # sigma = patch + s, continuous and piecewise linear in t

    # The numpy path's tables, made where first used (the compiled search needs them only for its rare guarded
    # cuts and folded iso-curves); threads that make them at once make the same ones.
    @functools.cached_property
    def flatHeights(self):
        return [np.ascontiguousarray(self.heightCoefficients[..., p]).ravel() for p in range(4)]

    @functools.cached_property
    def gridPieces(self):
        gridPatch = self.gridPatch
        return [(int(k), slice(int(np.searchsorted(gridPatch, k, side="left")),
                               int(np.searchsorted(gridPatch, k, side="right"))))
                for k in np.unique(gridPatch)]  # tGrid is sorted: each patch's t are a slice

    def patchAndLocal(self, sigma):
        """(patch, s) of cuts given as sigma = patch + s (finite)."""
        patch = np.minimum(sigma.astype(np.int16), self.patchCount - 1)
        return patch, sigma - patch

    def sigmaOf(self, t, patch):
        return patch + (t - self.knotsMm[patch]) * self.inverseLengths[patch]

    def tOf(self, sigma):
        patch, s = self.patchAndLocal(sigma)
        return self.knotsMm[patch] + s / self.inverseLengths[patch]

    def heightsOnGrid(self, columns) -> np.ndarray:
        """(len(columns), B): n . S(u[a], tGrid[b])."""
        heights = np.empty((len(columns), len(self.tGrid)))
        for k, gridIndices in self.gridPieces:
            c0, c1, c2, c3 = (self.heightCoefficients[columns, k, power][:, None] for power in range(4))
            s = self.gridS[gridIndices]
            heights[:, gridIndices] = ((c3 * s + c2) * s + c1) * s + c0
        return heights

    def heightAndSlope(self, columns, patch, t, slope: bool = True):
        """n . S and n . dS/dt at (u[columns], t) on the given patches (flat arrays)."""
        flat = columns * self.patchCount + patch
        s = (t - self.knotsMm[patch]) * self.inverseLengths[patch]
        c0, c1, c2, c3 = (np.take(table, flat) for table in self.flatHeights)
        height = ((c3 * s + c2) * s + c1) * s + c0
        if not slope:
            return height
        return height, ((3.0 * c3 * s + 2.0 * c2) * s + c1) * self.inverseLengths[patch]


def _guardedNewton(heightAndSlope, t, level, low, high, lowSign, bracketed, tolerance: float, iterations: int):
    """Safeguarded Newton steps on height(t) = level, in place on flat arrays (see _refineCutsReference):
    a step that would leave the part of [low, high] still known to hold the crossing is a bisection where
    the heights at its ends bracket the level; converged points drop out of the iterations."""
    active = np.arange(len(t))
    for _ in range(iterations):
        height, slope = heightAndSlope(active, t[active])
        residual = height - level[active]
        unconverged = np.abs(residual) >= tolerance
        active, residual, slope = active[unconverged], residual[unconverged], slope[unconverged]
        if not len(active):
            break
        at = t[active]
        onLowSide = np.sign(residual) == lowSign[active]
        guarded = bracketed[active]
        low[active] = np.where(guarded & onLowSide, at, low[active])
        high[active] = np.where(guarded & ~onLowSide, at, high[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = at - residual / slope
        lo, hi = low[active], high[active]
        outside = ~np.isfinite(newton) | (newton <= lo) | (newton >= hi)
        t[active] = np.where(guarded & outside, 0.5 * (lo + hi),
                             np.where(np.isfinite(newton), np.clip(newton, lo, hi), at))
    return t


def _cutsOfIncreasingColumns(search: _CutSearch, columns, heights, levels, tolerance: float):
    """Cuts (n, J) of iso-curves whose heights on tGrid increase (heights (n, B)), as sigma = patch + s,
    and where the planes cut them (n, J): what _cutsOnColumn's interpolation and _refineCutsReference give,
    for these columns at once. Outside a curve's heights sigma is that of its nearer end.

    Each plane cuts such a curve once: np.interp gives the cut to start from, as before (in sigma, which is
    linear in t between the points of tGrid), and Newton steps on the cut's patch (one, up to three where
    the iso-curve bends sharply) take it onto its plane; cuts they do not settle within their patch get
    _guardedNewton's, from where the column-by-column search started them."""
    planes, columnCount = len(levels), len(columns)
    first, last = heights[:, 0], heights[:, -1]
    # The planes that cut each curve, [lowPlane, highPlane): as _cutsOnColumn, planes within nearEnds of its
    # ends cut it there (at t = 0 and tMax exactly).
    nearEnds = 1e-9 * np.maximum(1.0, np.maximum(np.abs(first), np.abs(last)))
    lowPlane = np.searchsorted(levels, first - nearEnds, side="left")
    highPlane = np.searchsorted(levels, last + nearEnds, side="right")
    sigma = np.empty((columnCount, planes))
    for column in range(columnCount):
        sigma[column] = np.interp(levels, heights[column], search.sigmaGrid)
    patch, s = search.patchAndLocal(sigma)
    flat = columns[:, None] * search.patchCount + patch
    c0, c1, c2, c3 = (np.take(table, flat) for table in search.flatHeights)
    residual = ((c3 * s + c2) * s + c1) * s + c0 - levels
    with np.errstate(divide="ignore", invalid="ignore"):
        stepped = s - residual / ((3.0 * c3 * s + 2.0 * c2) * s + c1)  # Newton's step, on this patch
    converged = np.abs(residual) < tolerance  # no step then, as in _guardedNewton
    rejected = ~(converged | (np.abs(((c3 * stepped + c2) * stepped + c1) * stepped + c0 - levels) < tolerance)
                 & (np.abs(stepped - 0.5) <= 0.5))
    stepped[converged] = s[converged]
    np.add(patch, stepped, out=stepped)
    plane = np.arange(planes)
    inside = (plane >= lowPlane[:, None]) & (plane < highPlane[:, None])
    np.copyto(stepped, sigma, where=~inside)
    rejected &= inside
    # the planes snapped onto the curves' ends (in _cutsOnColumn's order), at t = 0 and tMax exactly
    for column in np.flatnonzero((lowPlane < highPlane) & ((np.abs(levels[np.minimum(lowPlane, planes - 1)] - first)
                                                            <= nearEnds)
                                                           | (np.abs(levels[np.maximum(highPlane - 1, 0)] - last)
                                                              <= nearEnds))):
        snapped = slice(lowPlane[column], highPlane[column])
        onFirst = np.abs(levels[snapped] - first[column]) <= nearEnds[column]
        onLast = np.abs(np.where(onFirst, first[column], levels[snapped]) - last[column]) <= nearEnds[column]
        stepped[column, snapped][onFirst] = 0.0
        stepped[column, snapped][onLast] = float(search.patchCount)
        rejected[column, snapped][onFirst | onLast] = False
    again = np.flatnonzero(rejected)
    if len(again):  # two more Newton steps where one was not enough (strongly curved iso-curves)
        part, coefficients = stepped.ravel()[again] - patch.ravel()[again], [c.ravel()[again] for c in (c0, c1, c2, c3)]
        level = levels[again % planes]
        for _ in range(2):
            k0, k1, k2, k3 = coefficients
            with np.errstate(divide="ignore", invalid="ignore"):
                part = part - (((k3 * part + k2) * part + k1) * part + k0 - level) \
                    / ((3.0 * k3 * part + 2.0 * k2) * part + k1)
            done = (np.abs(((k3 * part + k2) * part + k1) * part + k0 - level) < tolerance) \
                & (np.abs(part - 0.5) <= 0.5)
            stepped.ravel()[again[done]] = patch.ravel()[again[done]] + part[done]
            again, part, level = again[~done], part[~done], level[~done]
            coefficients = [c[~done] for c in coefficients]
            if not len(again):
                break
    if len(again):  # the rest with _guardedNewton's guards, from where the column-by-column search started
        start = search.tOf(sigma.ravel()[again])
        rows = again // planes
        t = _refineFrom(search, columns[rows], heights, rows, levels[again % planes], start, tolerance)
        stepped.ravel()[again] = search.sigmaOf(t, _patchOf(search, t))
    return stepped, inside


def _patchOf(search: _CutSearch, t) -> np.ndarray:
    return np.clip(np.searchsorted(search.knotsMm, t, side="right") - 1, 0, search.patchCount - 1).astype(np.int16)


def _refineFrom(search: _CutSearch, columns, heights, heightRows, level, t, tolerance: float):
    """_guardedNewton from the interpolated cuts t of increasing columns (heights[heightRows] on tGrid),
    as _refineCutsReference does; each cut evaluated on the patch of its interval of tGrid."""
    tGrid = search.tGrid
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    lowSign = np.sign(heights[heightRows, interval] - level)
    bracketed = lowSign * np.sign(heights[heightRows, interval + 1] - level) < 0
    patch = search.intervalPatch[interval]
    return _guardedNewton(lambda indices, at: search.heightAndSlope(columns[indices], patch[indices], at),
                          t.copy(), level, low, high, lowSign, bracketed, tolerance, 40)


def transversalCuts(surface, reference: ReferenceCurve, normal, u, referenceColumn, tSpacingMm: float,
                    isoCurves=None):
    """t of the cut of plane j with iso-curve u[a], (J, A), NaN where the transversal curve has ended.

    The cuts of transversalCutsReference (to its convergence tolerance), found for all iso-curves at once
    where each plane cuts the curve once (its heights increase along t), and curve by curve as there
    otherwise. isoCurves: surface.isoCurves(u), if already made."""
    curves = isoCurves if isoCurves is not None else surface.isoCurves(u)
    search, sigma, valid = _searchCuts(surface, reference, normal, u, referenceColumn, tSpacingMm, curves)
    # a curve that ended stays ended, away from the reference curve
    valid[:, referenceColumn:] = np.logical_and.accumulate(valid[:, referenceColumn:], axis=1)
    valid[:, :referenceColumn + 1] = np.logical_and.accumulate(valid[:, referenceColumn::-1], axis=1)[:, ::-1]
    return np.where(valid, search.tOf(sigma), np.nan)


def _searchCuts(surface, reference, normal, u, referenceColumn, tSpacingMm, curves):
    """(the search, cuts as sigma = patch + s (J, A), valid (J, A)): where every iso-curve is cut once the
    cuts beyond an ended transversal curve may be left valid (cutPoints ends the curve there)."""
    tGrid = _searchGrid(surface.knotsMm, tSpacingMm)
    search = _CutSearch(curves, normal, tGrid)
    levels = reference.points_RAS @ normal
    tolerance = _cutTolerance(levels)
    planes, columnCount = len(levels), len(u)
    # Not filled: the search writes every column but those of non-increasing iso-curves, whose cuts are made anew below.
    sigma = np.empty((planes, columnCount))
    valid = np.empty((planes, columnCount), dtype=bool)
    referencePatch, referenceS = curves.patchAndLocal(reference.t)
    sigma[:, referenceColumn] = referencePatch + referenceS
    valid[:, referenceColumn] = True
    increasing = np.ones(columnCount, dtype=bool)
    kernels = _compiledKernels()
    # The compiled kernel finds which planes cut a curve by bisection: on levels in order (they are where the
    # planes cut across C_u0), as np.searchsorted does.
    if kernels is not None and bool(np.all(levels[1:] >= levels[:-1])):
        searchBlock = _compiledSearchBlock(kernels, search, levels, tolerance, referenceColumn, sigma, valid,
                                           increasing)
    else:
        searchBlock = None

    def numpySearchBlock(block):
        columns = np.arange(columnCount)[block]
        columns = columns[columns != referenceColumn]
        heights = search.heightsOnGrid(columns)
        rising = np.all(heights[:, 1:] > heights[:, :-1], axis=1)
        increasing[columns[~rising]] = False
        valid[:, columns[~rising]] = False  # searched afterwards, column by column
        if not rising.all():
            columns, heights = columns[rising], heights[rising]
        elif len(columns) == block.stop - block.start:  # the usual case: a slice of consecutive columns
            columns = slice(columns[0], columns[-1] + 1)
        if heights.size:
            found, inside = _cutsOfIncreasingColumns(search, np.arange(columnCount)[columns], heights, levels,
                                                     tolerance)
            sigma[:, columns], valid[:, columns] = found.T, inside.T
    if searchBlock is None:
        blocks = _blocks(columnCount, planes + len(tGrid))
    else:  # the kernel keeps its working set small itself: blocks only for the threads to share
        size = max(1, -(-columnCount // (_SEARCH_BLOCKS_PER_THREAD * threadCount())))
        blocks = [slice(start, min(start + size, columnCount)) for start in range(0, columnCount, size)]
    _runBlocks(searchBlock or numpySearchBlock, blocks, columnCount * planes)
    if not increasing.all():
        cuts = np.where(valid, search.tOf(np.where(valid, sigma, 0.0)), np.nan)
        cuts[:, referenceColumn] = reference.t
        cuts, patches = _cutsWithFoldedColumns(search, curves, cuts, increasing, levels, referenceColumn, tolerance)
        valid = np.isfinite(cuts)
        sigma = np.where(valid, search.sigmaOf(np.where(valid, cuts, 0.0), patches), 0.0)
        sigma[:, referenceColumn] = referencePatch + referenceS
    return search, sigma, valid


def _compiledSearchBlock(kernels, search: _CutSearch, levels, tolerance: float, referenceColumn: int, sigma, valid,
                         increasing):
    """searchBlock of _searchCuts through the compiled kernel (_cutsOfIncreasingColumns' arithmetic, the cuts
    its Newton steps do not settle refined by _refineFrom, as there)."""
    guarded = np.zeros(sigma.shape, dtype=bool)
    gridPatch = np.ascontiguousarray(search.gridPatch, dtype=np.int64)
    gridS, sigmaGrid = np.ascontiguousarray(search.gridS), np.ascontiguousarray(search.sigmaGrid)
    coefficients = np.ascontiguousarray(search.heightCoefficients)
    levels = np.ascontiguousarray(levels, dtype=float)

    def searchBlock(block):
        if kernels.increasingColumnCuts(coefficients, gridPatch, gridS, sigmaGrid, levels, tolerance, block.start,
                                        block.stop, referenceColumn, sigma, valid, guarded, increasing,
                                        kernels.CUT_CHUNK):
            planes, columns = np.nonzero(guarded[:, block])
            columns += block.start
            unique, rows = np.unique(columns, return_inverse=True)
            t = _refineFrom(search, columns, search.heightsOnGrid(unique), rows, levels[planes],
                            search.tOf(sigma[planes, columns]), tolerance)
            sigma[planes, columns] = search.sigmaOf(t, _patchOf(search, t))
    return searchBlock


def _cutsWithFoldedColumns(search, curves, cuts, increasing, levels, referenceColumn, tolerance):
    """The iso-curves some plane cuts twice (or whose heights do not increase along t), column by column
    away from the reference curve, as transversalCutsReference: the cut closest to the previous transversal
    curve (paper footnote 1). The other columns' cuts (t, NaN where none) are already refined; where a
    folded column needs its neighbour's cuts, it gets them unrefined, as the column-by-column search had
    them. Returns (cuts, patches)."""
    tGrid = search.tGrid
    columnCount = cuts.shape[1]

    def rawColumn(a):  # the column's cuts before refinement, as the column-by-column search kept them
        if a == referenceColumn or not increasing[a]:
            return cuts[:, a]
        raw = _cutsOnColumn(search.heightsOnGrid([a])[0], tGrid, levels, None)
        return np.where(np.isfinite(cuts[:, a]), raw, np.nan)

    for direction in (1, -1):
        a = referenceColumn + direction
        while 0 <= a < columnCount:
            neighbour = a - direction
            ended = ~np.isfinite(cuts[:, neighbour])
            if increasing[a]:
                cuts[ended, a] = np.nan
            else:
                column = _cutsOnFoldedColumn(search.heightsOnGrid([a])[0], tGrid, levels, curves.evaluate(a, tGrid),
                                             rawColumn(neighbour))
                column[ended] = np.nan
                cuts[:, a] = column
            a += direction
    patches = _patchOf(search, np.where(np.isfinite(cuts), cuts, 0.0))
    # Refinement of the folded columns' cuts (_refineCutsReference)
    rows, columns = np.nonzero(np.isfinite(cuts) & ~increasing[None, :])
    if len(rows):
        t, level = cuts[rows, columns], levels[rows]
        interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
        low, high = tGrid[interval], tGrid[interval + 1]
        patch = search.intervalPatch[interval]
        unique, which = np.unique(columns, return_inverse=True)
        gridHeights = search.heightsOnGrid(unique)
        lowHeight, highHeight = gridHeights[which, interval], gridHeights[which, interval + 1]
        lowSign = np.sign(lowHeight - level)
        bracketed = lowSign * np.sign(highHeight - level) < 0
        cuts[rows, columns] = _guardedNewton(lambda indices, at: search.heightAndSlope(columns[indices],
                                                                                        patch[indices], at),
                                             t, level, low, high, lowSign, bracketed, tolerance, 40)
        patches[rows, columns] = patch
    return cuts, patches


def transversalCutsReference(surface, reference: ReferenceCurve, normal, u, referenceColumn, tSpacingMm: float):
    """transversalCuts as it was first written, iso-curve by iso-curve on CoonsSurface.evaluate: kept as the
    reference the faster search is tested against."""
    tGrid = _searchGrid(surface.knotsMm, tSpacingMm)
    heights = surface.evaluate(u[None, :], tGrid[:, None]) @ normal  # (B, A)
    levels = reference.points_RAS @ normal
    cuts = np.full((len(levels), len(u)), np.nan)
    cuts[:, referenceColumn] = reference.t

    def nearestTo(a, neighbour):
        columnPoints = []  # the iso-curve's points on tGrid, computed once, only if a choice is needed

        def pointsAt(t):
            if not columnPoints:
                columnPoints.append(surface.evaluate(u[a], tGrid))
            return np.stack([np.interp(t, tGrid, columnPoints[0][:, axis]) for axis in range(3)], axis=-1)

        def select(j, candidates, chosenSoFar):
            # Paper footnote 1: the cut closest to the previous transversal curve; for the first
            # plane (or where the previous one has ended) the one closest to the neighbouring cut.
            anchor = chosenSoFar[j - 1] if j > 0 and np.isfinite(chosenSoFar[j - 1]) else cuts[j, neighbour]
            if not np.isfinite(anchor):
                return 0
            return int(np.argmin(np.linalg.norm(pointsAt(candidates) - pointsAt(anchor), axis=-1)))
        return select

    for direction in (1, -1):
        a = referenceColumn + direction
        while 0 <= a < len(u):
            neighbour = a - direction
            column = _cutsOnColumn(heights[:, a], tGrid, levels, nearestTo(a, neighbour))
            column[~np.isfinite(cuts[:, neighbour])] = np.nan  # a curve that ended stays ended
            cuts[:, a] = column
            a += direction
    return _refineCutsReference(surface, u, cuts, levels, normal, tGrid, heights)


def _refineCutsReference(surface, u, cuts, levels, normal, tGrid, heights, iterations: int = 40):
    """Safeguarded Newton steps on n . S(u, t) = level, so that every cut point lies on its plane.

    Each cut stays in the interval of tGrid where its crossing was found; where the plane's heights at its
    ends (heights, (B, A)) lie on either side of the level, a step that would leave the part of it still
    known to hold the crossing is a bisection instead. Unguarded, a step can reach another sheet's
    crossing where the surface folds (not the one chosen), or stall where the plane is almost tangent to
    the iso-curve, as at the end of a transversal curve. Converged cuts drop out of the iterations.
    """
    valid = np.isfinite(cuts)
    rows, columns = np.nonzero(valid)
    t, uAll, level = cuts[valid], u[columns], levels[rows]
    tolerance = _cutTolerance(levels)
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    lowSign = np.sign(heights[interval, columns] - level)
    bracketed = lowSign * np.sign(heights[interval + 1, columns] - level) < 0

    def heightAndSlope(indices, at):
        return (surface.evaluate(uAll[indices], at) @ normal, surface.derivativeT(uAll[indices], at) @ normal)
    refined = cuts.copy()
    refined[valid] = _guardedNewton(heightAndSlope, t, level, low, high, lowSign, bracketed, tolerance, iterations)
    return refined


def transversalTangent(reference: ReferenceCurve, normal) -> np.ndarray:
    """Unit tangent of C_h,0 at M_0, toward increasing u."""
    # _unit(np.cross(normal, N_0)) on Python floats (the same roundings; numpy's calls cost more on 3 numbers)
    (a0, a1, a2), (b0, b1, b2) = np.asarray(normal, dtype=float).tolist(), reference.normals_RAS[0].tolist()
    cross = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
    tangent = np.array(cross) / np.sqrt((cross[0] * cross[0] + cross[1] * cross[1]) + cross[2] * cross[2])
    curves, kernels = reference.curves, _compiledIsoCurveKernels()
    if kernels is not None:
        ends = np.empty((2, 3))
        for row, column in enumerate((1, 2)):
            kernels.isoCurvePoints(curves.coefficients, column, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm,
                                   reference.t[:1], ends[row:row + 1])
        towardU = ends[1] - ends[0]
    else:
        patch, s = curves.patchAndLocal(reference.t[0])
        towardU = curves.evaluateLocal(2, patch, s) - curves.evaluateLocal(1, patch, s)
    return tangent if tangent @ towardU >= 0 else -tangent


def flattenReferenceCurve(reference: ReferenceCurve) -> tuple[np.ndarray, np.ndarray]:
    """C'_u0 in the plane (Appendix): chords kept, turning angles in the tangent planes kept.

    Returns (points (J, 2) with M'_0 at the origin and M'_0 M'_1 along +x, turning angles (J - 2,)).
    """
    # The chords, _tangentialAngle and the lengths (np.linalg.norm) on contiguous planes of coordinates, with
    # np.sum's (from +0.0), np.cross's and np.linalg.norm's operations in their order; compiled where numba is
    # installed (the same operations, point by point)
    points = reference.points_RAS
    kernels = _compiledIsoCurveKernels()
    if kernels is not None:
        numerators, denominators = np.empty(len(points) - 2), np.empty(len(points) - 2)
        lengths = np.empty(len(points) - 1)
        kernels.tangentialTurns(np.ascontiguousarray(points, dtype=float),
                                np.ascontiguousarray(reference.normals_RAS, dtype=float), numerators, denominators,
                                lengths)
        turning = np.arctan2(numerators, denominators)
    else:
        chords = [np.subtract(coordinate[1:], coordinate[:-1]) for coordinate in np.ascontiguousarray(points.T)]
        normal = np.ascontiguousarray(reference.normals_RAS[1:-1].T)

        def dot(first, second):  # np.sum(first * second, axis=-1): from +0.0 (the sign of a zero sum), in order
            total = np.multiply(first[0], second[0])
            total += 0.0
            total += np.multiply(first[1], second[1])
            total += np.multiply(first[2], second[2])
            return total

        def tangential(vector):  # vector - (vector . N) N
            along = dot(vector, normal)
            return [component - along * n for component, n in zip(vector, normal)]
        first, second = tangential([chord[:-1] for chord in chords]), tangential([chord[1:] for chord in chords])
        cross = [first[1] * second[2] - first[2] * second[1], first[2] * second[0] - first[0] * second[2],
                 first[0] * second[1] - first[1] * second[0]]
        turning = np.arctan2(dot(normal, cross), dot(first, second))
        lengths = np.sqrt(dot(chords, chords))
    headings = np.empty(len(lengths))
    headings[0] = 0.0
    np.cumsum(turning, out=headings[1:])
    points2D = np.empty((len(headings) + 1, 2))
    points2D[0] = 0.0
    np.cumsum(lengths * np.cos(headings), out=points2D[1:, 0])
    np.cumsum(lengths * np.sin(headings), out=points2D[1:, 1])
    return points2D, turning


def cutPoints(curves, search, sigma, valid, reference: ReferenceCurve, referenceColumn: int, lineStartsY,
              rowsAlongIncreasingU: bool = True):
    """The transversal curves' points and their y along the lines, from the cuts as _searchCuts gives them.

    Returns (cut_RAS (J, A, 3): S(u[a], t of the cut) on the patch the search found, NaN where a curve has
    ended (at its first missing cut away from C_u0), the M_j themselves on C_u0; lineY (J, A): lineStartsY[j]
    (the y of M'_j) plus, or minus where not rowsAlongIncreasingU, the signed arc length along each transversal
    curve's polyline from M_j toward increasing u, NaN where it has ended; ends (J, 2): the first and last sample
    of each line not NaN, from the compiled kernel, None on the numpy path).
    """
    planes, columnCount = sigma.shape
    cut_RAS = np.empty((planes, columnCount, 3))
    distances = np.empty((planes, columnCount))
    kernels = _compiledKernels()
    if kernels is not None:  # the same arithmetic compiled, plane by plane, lineY in place of the distances
        ends = np.empty((planes, 2), dtype=np.int64)
        arguments = (np.ascontiguousarray(curves.coefficients, dtype=float), np.ascontiguousarray(sigma),
                     np.ascontiguousarray(valid), np.ascontiguousarray(reference.points_RAS, dtype=float),
                     referenceColumn, np.ascontiguousarray(lineStartsY, dtype=float),
                     not rowsAlongIncreasingU)

        lineY = distances

        def compiledBlock(rows):
            kernels.cutPointsRows(*arguments, rows.start, rows.stop, cut_RAS, lineY, np.empty(max(columnCount - 1, 1)),
                                  ends)
        # a few blocks a thread (the kernel takes the planes one by one, in the caches or not): fewer calls and
        # allocations, the load still shared where a thread lags
        size = max(1, -(-planes // (_SEARCH_BLOCKS_PER_THREAD * threadCount())))
        _runBlocks(compiledBlock, [slice(start, min(start + size, planes)) for start in range(0, planes, size)],
                   planes * columnCount)
        return cut_RAS, lineY, ends
    tables = [[np.ascontiguousarray(curves.coefficients[:, :, power, axis]).ravel() for power in range(4)]
              for axis in range(3)]
    columnIndex = np.arange(columnCount) * curves.patchCount

    def pointsBlock(rows):
        patch, s = search.patchAndLocal(sigma[rows])
        missing = ~valid[rows]
        s[missing] = np.nan  # no point where there is no cut
        # Most iso-curves keep one patch across a few planes: their coefficients are gathered once.
        lowest = patch.min(axis=0)
        mixed = np.flatnonzero(patch.max(axis=0) != lowest)
        flat, mixedFlat = columnIndex + lowest, columnIndex[mixed] + patch[:, mixed]
        coordinates = []
        for axis in range(3):
            c0, c1, c2, c3 = (np.take(table, flat) for table in tables[axis])
            coordinate = np.multiply(s, c3)  # ((c3 s + c2) s + c1) s + c0, in place
            coordinate += c2
            coordinate *= s
            coordinate += c1
            coordinate *= s
            coordinate += c0
            if len(mixed):
                c0, c1, c2, c3 = (np.take(table, mixedFlat) for table in tables[axis])
                part = s[:, mixed]
                coordinate[:, mixed] = ((c3 * part + c2) * part + c1) * part + c0
            coordinate[:, referenceColumn] = reference.points_RAS[rows, axis]
            coordinates.append(coordinate)
        # np.linalg.norm's sum of squares, in its order
        chords = np.subtract(coordinates[0][:, 1:], coordinates[0][:, :-1])
        chords *= chords
        difference = np.empty_like(chords)
        for coordinate in coordinates[1:]:
            np.subtract(coordinate[:, 1:], coordinate[:, :-1], out=difference)
            difference *= difference
            chords += difference
        np.sqrt(chords, out=chords)
        block = distances[rows]
        block[:, referenceColumn] = 0.0
        np.cumsum(chords[:, referenceColumn:], axis=1, out=block[:, referenceColumn + 1:])
        if referenceColumn:
            np.negative(np.cumsum(chords[:, :referenceColumn][:, ::-1], axis=1)[:, ::-1],
                        out=block[:, :referenceColumn])
        ended = np.isnan(block)  # beyond a missing cut, away from C_u0
        endedPoints = np.count_nonzero(ended) != np.count_nonzero(missing)
        for axis, coordinate in enumerate(coordinates):
            if endedPoints:
                coordinate[ended] = np.nan
            cut_RAS[rows, :, axis] = coordinate
    for rows in _blocks(planes, 8 * columnCount):  # bound by memory traffic: a second thread does not help
        pointsBlock(rows)
    lineStartsY = np.asarray(lineStartsY, dtype=float)[:, None]
    if rowsAlongIncreasingU:
        lineY = np.add(lineStartsY, distances, out=distances)
    else:
        lineY = np.subtract(lineStartsY, distances, out=distances)
    return cut_RAS, lineY, None


def flattenSurface(surface, u0: float = 0.5, normal_RAS=None, stepMm: float = 1.0, samplesPerPixel: int = 4,
                   maxPixels: int | None = None, lineSamplesPerPixel: int | None = None) -> FlattenedSurface:
    """Steps 1 to 7 of the algorithm (module notes); raises CurvedSectionsError where it cannot.

    samplesPerPixel: M_j a pixel along C_u0; lineSamplesPerPixel (samplesPerPixel when None): iso-curves cut a
    pixel along the lines, the cost of the flattening about proportional to it (1 for a preview while a point
    is dragged: on smooth surfaces pixels within about 1e-2 of a pixel of those at 4)."""
    if not stepMm > 0:
        raise CurvedSectionsError(f"step must be > 0 mm, got {stepMm}")
    lineSamplesPerPixel = samplesPerPixel if lineSamplesPerPixel is None else lineSamplesPerPixel
    for name, value in (("samplesPerPixel", samplesPerPixel), ("lineSamplesPerPixel", lineSamplesPerPixel)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise CurvedSectionsError(f"{name} must be a whole number >= 1, got {value!r}")
    spacingMm = stepMm / samplesPerPixel
    reference = referenceCurve(surface, u0, spacingMm)
    normal = planeNormal(reference, normal_RAS)
    _checkPlanesCutAcross(reference, normal, spacingMm)

    longest = max(curve.lengthMm for curve in surface.curves)
    lineSpacingMm = stepMm / lineSamplesPerPixel
    u, referenceColumn = _uSamples(reference.u0, int(np.ceil(longest / lineSpacingMm)) + 1)
    reference2D, turning = flattenReferenceCurve(reference)
    # The angle at M_0 from C_u0 (its first chord, as C'_u0 is made of chords) to C_h,0, whose tangent
    # lies in both the plane and the tangent plane (n x N), oriented toward increasing u.
    crossAngle = _tangentialAngleOfVectors(reference.points_RAS[1] - reference.points_RAS[0],
                                           transversalTangent(reference, normal), reference.normals_RAS[0])
    # Turn the plane so that the lines run along +y and C'_u0 goes toward +x.
    rowsAlongIncreasingU = np.sin(crossAngle) > 0
    lineAngle = crossAngle if rowsAlongIncreasingU else crossAngle + np.pi
    rotation = np.array([[np.sin(lineAngle), -np.cos(lineAngle)], [np.cos(lineAngle), np.sin(lineAngle)]])
    reference2D = reference2D @ rotation.T
    _checkLinesCrossReference(reference2D, spacingMm)

    lines = lineOrigins(reference, reference2D, normal, stepMm)
    if maxPixels is not None:  # the samples below take some 100 bytes each: refused before they are allocated
        checkPixelCount(len(u), len(lines.t), maxPixels * lineSamplesPerPixel,
                        f"flattening's sampling ({lineSamplesPerPixel} samples a pixel along the lines)", "samples",
                        "use a larger step")
    curves = surface.isoCurves(u)
    # searched from a grid along t at the planes' spacing, a pixel: Newton's steps take each cut onto its plane
    search, sigma, valid = _searchCuts(surface, lines, normal, u, referenceColumn, stepMm, curves)
    lineOrigin2D = lines.points2D
    cut_RAS, lineY, ends = cutPoints(curves, search, sigma, valid, lines, referenceColumn, lineOrigin2D[:, 1],
                                     rowsAlongIncreasingU)
    mapping, covered, originY = _raster(lineY, cut_RAS, stepMm, maxPixels, ends)
    return FlattenedSurface(normal, reference, lines, u, referenceColumn, cut_RAS, lineOrigin2D[:, 0], lineY,
                            reference2D, turning, crossAngle, bool(rowsAlongIncreasingU), mapping, covered,
                            float(stepMm), float(lineOrigin2D[0, 0]), originY)


def lineOrigins(reference: ReferenceCurve, reference2D, normal, stepMm: float) -> LineOrigins:
    """One line per image column, every stepMm in x along C'_u0 (the flattened reference curve, reference2D,
    turned so that x increases along it): its point on C'_u0 where the polyline of the M'_j reaches that x,
    and its plane, the plane of the family through the point of C_u0 in the same place between M_j and
    M_j+1 (its level n . M interpolated as the point is, the point found on C_u0 by guarded Newton steps
    between t_j and t_j+1). Column 0 is the plane through M_0 itself."""
    lineX = reference2D[:, 0]
    columns = int(np.floor((lineX[-1] - lineX[0]) / stepMm + 1e-9)) + 1
    x = lineX[0] + np.arange(columns) * stepMm
    j = np.minimum(np.maximum(np.searchsorted(lineX, x, side="right") - 1, 0), len(lineX) - 2)
    weight = (x - lineX[j]) / (lineX[j + 1] - lineX[j])
    rest = 1 - weight
    levels = reference.points_RAS @ normal
    lowLevel, highLevel = levels[j], levels[j + 1]
    level = rest * lowLevel + weight * highLevel
    curve = reference.curves  # its iso-curve 0: C_u0
    low, high = reference.t[j], reference.t[j + 1]
    lowSign = np.sign(lowLevel - level)
    bracketed = lowSign * np.sign(highLevel - level) < 0
    start = rest * low + weight * high
    # n . S and n . dS/dt on C_u0: _CutSearch.heightAndSlope's arithmetic (on _patchOf's patches), its tables
    # for this iso-curve alone
    heights = curve.heightCoefficients(normal)[0]  # (K, 4)
    knots, inverseLengths = curve.knotsMm[:-1], 1.0 / curve.lengthsMm
    kernels = _compiledIsoCurveKernels()
    if kernels is not None:  # _guardedNewton's steps point by point
        t = start
        kernels.isoCurveLevelCrossings(np.ascontiguousarray(heights), curve.innerKnotsMm, knots, inverseLengths,
                                       level, low, high, lowSign, bracketed, _cutTolerance(levels), 40, t)
    else:
        tables = [np.ascontiguousarray(power) for power in heights.T]  # (K,) each

        def heightAndSlope(indices, at):
            patch = np.searchsorted(curve.innerKnotsMm, at, side="right")
            s = (at - knots[patch]) * inverseLengths[patch]
            c0, c1, c2, c3 = (table[patch] for table in tables)
            return ((c3 * s + c2) * s + c1) * s + c0, ((3.0 * c3 * s + 2.0 * c2) * s + c1) * inverseLengths[patch]
        t = _guardedNewton(heightAndSlope, start, level, low, high, lowSign, bracketed, _cutTolerance(levels), 40)
    t[weight == 0] = reference.t[j[weight == 0]]  # on an M_j exactly (column 0 at least)
    if kernels is not None:
        points_RAS = np.empty((columns, 3))
        kernels.isoCurvePoints(curve.coefficients, 0, curve.innerKnotsMm, curve.knotsMm, curve.lengthsMm, t,
                               points_RAS)
    else:
        points_RAS = curve.evaluate(0, t)
    y = rest * reference2D[j, 1] + weight * reference2D[j + 1, 1]
    return LineOrigins(t, points_RAS, np.column_stack((x, y)))


def _checkLinesCrossReference(reference2D, spacingMm: float) -> None:
    """The lines (along y) must stay well away from tangent to C'_u0, or they would overlap."""
    # sin of the angle between a segment of C'_u0 and the lines (+y): _unit(np.diff(reference2D, axis=0))[:, 0], its
    # length's sum of squares (two, the first at least +0.0) written out, without np.linalg.norm's reduction of pairs
    x, y = reference2D[:, 0], reference2D[:, 1]
    along, across = np.subtract(x[1:], x[:-1]), np.subtract(y[1:], y[:-1])
    length = np.multiply(along, along)
    length += np.multiply(across, across, out=across)
    sine = np.divide(along, np.sqrt(length, out=length), out=along)
    _refuseWhere(sine < MINIMUM_LINE_SINE, lambda j: (
        f"the flattened transversal lines come close to tangent to the reference curve at M_{j} "
        f"({j * spacingMm:.1f} mm along it, |sin| = {abs(sine[j]):.3f} < {MINIMUM_LINE_SINE}): they would overlap"))


def _rasterShape(lineY, stepMm: float, maxPixels: int | None, ends=None):
    """(rows, columns, y of row 0) of the raster. ends (C, 2), where given: each line's first and last sample not
    NaN (cutPoints' compiled kernel); its y are monotonic between them (distances summed from C_u0, rounding
    monotonic too), so its extremes are at these ends: np.nanmin and np.nanmax of lineY without reading it all."""
    columns = len(lineY)
    if ends is None:
        lowest, highest = np.nanmin(lineY), np.nanmax(lineY)
    else:
        extremes = np.take_along_axis(lineY, ends, axis=1)
        lowest, highest = np.nanmin(extremes), np.nanmax(extremes)
    originY = np.floor(lowest / stepMm + 1e-9) * stepMm  # a line ending a hair below a row starts there
    rows = int(np.floor((highest - originY) / stepMm + 1e-9)) + 1
    if maxPixels is not None:
        checkPixelCount(rows, columns, maxPixels, advice="use a larger step")
    return rows, columns, float(originY)


def _raster(lineY, cut_RAS, stepMm: float, maxPixels: int | None, ends=None):
    """3D point of every pixel centre: column c is the line c, and along it the pixels inside the line take
    the piecewise linear interpolation (np.interp's) of its cut points at their y. Returns (mapping, covered,
    y of row 0). The columns are done together, laid end to end (_rasterReference does them one by one).
    ends: cutPoints' (see _rasterShape), or None."""
    rows, columns, originY = _rasterShape(lineY, stepMm, maxPixels, ends)
    ys = originY + np.arange(rows) * stepMm
    samples = lineY.shape[1]
    kernels = _compiledKernels()
    if kernels is not None:  # the same arithmetic compiled, column by column (the kernel writes every pixel)
        mapping = np.empty((rows, columns, 3))
        covered = np.empty((rows, columns), dtype=bool)
        arguments = (np.ascontiguousarray(lineY, dtype=float), np.ascontiguousarray(cut_RAS, dtype=float), ys)

        def compiledBlock(block):
            kernels.rasterColumns(*arguments, block.start, block.stop, mapping, covered)
        # A few blocks of columns a thread, not _blocks' small ones: the kernel takes the columns one by one, in
        # the caches or not, and each block costs a call; several, so that a thread that lags has less left.
        size = max(1, -(-columns // (_RASTER_BLOCKS_PER_THREAD * threadCount())))
        _runBlocks(compiledBlock, [slice(start, min(start + size, columns)) for start in range(0, columns, size)],
                   columns * samples)
        return mapping, covered, originY
    mapping = np.full((rows, columns, 3), np.nan)
    covered = np.zeros((rows, columns), dtype=bool)
    sampleIndex = np.arange(samples)
    points_RAS = np.ascontiguousarray(cut_RAS).reshape(-1, 3)

    def rasterBlock(block):
        column = np.arange(columns)[block]
        y = lineY[block]
        finite = np.isfinite(y)
        local = np.arange(len(column))
        first = np.argmax(finite, axis=1)  # each line's samples are consecutive, around C_u0
        last = samples - 1 - np.argmax(finite[:, ::-1], axis=1)
        usable = finite.sum(axis=1) >= 2
        # y along each line's samples, made increasing (np.interp on the line reversed where y decreases),
        # held at its ends beyond them
        sign = np.where(y[local, first] > y[local, last], -1.0, 1.0)
        rising = y * sign[:, None]
        lowEnd, highEnd = rising[local, first], rising[local, last]
        rising = np.where(sampleIndex < first[:, None], lowEnd[:, None],
                          np.where(sampleIndex > last[:, None], highEnd[:, None], rising))
        yMin, yMax = sign * np.where(sign > 0, lowEnd, highEnd), sign * np.where(sign > 0, highEnd, lowEnd)
        low = np.searchsorted(ys, yMin - 1e-9, side="left")  # the rows inside the line
        high = np.searchsorted(ys, yMax + 1e-9, side="right")
        rowCounts = np.where(usable, np.maximum(high - low, 0), 0)
        owner = np.repeat(local, rowCounts)
        if not len(owner):
            return
        row = np.arange(len(owner)) - np.repeat(np.cumsum(rowCounts) - rowCounts, rowCounts) + np.repeat(low, rowCounts)
        query = ys[row]
        key = query * sign[owner]
        # The sample interval of each query: one np.interp over the lines laid end to end, checked exactly.
        shift = 2.0 * float(np.abs(rising).max() + np.abs(ys).max()) + 1.0
        position = np.interp(key + shift * owner, (rising + shift * local[:, None]).ravel(),
                             np.arange(rising.size, dtype=float))
        lowest, highest = first[owner], last[owner] - 1
        node = np.clip(position.astype(np.int64) - owner * samples, lowest, highest)
        flatRising = rising.ravel()
        base = owner * samples
        for _ in range(samples):
            back = (key < flatRising[base + node]) & (node > lowest)
            ahead = (key >= flatRising[base + node + 1]) & (node < highest)
            if not (back.any() or ahead.any()):
                break
            node += ahead.astype(np.int64) - back.astype(np.int64)
        flipped = sign[owner] < 0
        lowNode, highNode = np.where(flipped, node + 1, node), np.where(flipped, node, node + 1)
        flatY = y.ravel()
        lowY, highY = flatY[base + lowNode], flatY[base + highNode]
        lineStart = column[owner] * samples  # np.take on the flat cut points: faster than 2D fancy indexing
        lowPoint = np.take(points_RAS, lineStart + lowNode, axis=0)
        highPoint = np.take(points_RAS, lineStart + highNode, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            points = (highPoint - lowPoint) / (highY - lowY)[:, None] * (query - lowY)[:, None] + lowPoint
        atLow = (query < yMin[owner]) | (query == lowY)  # np.interp's ends: the first and last points
        points[atLow] = lowPoint[atLow]
        atHigh = query >= yMax[owner]
        points[atHigh] = highPoint[atHigh]
        mapping[row, column[owner]] = points
        covered[row, column[owner]] = True
    _runBlocks(rasterBlock, _blocks(columns, 4 * samples), columns * samples)
    return mapping, covered, originY


def _rasterReference(lineY, cut_RAS, stepMm: float, maxPixels: int | None):
    """_raster as it was first written, column by column: kept as the reference it is tested against."""
    rows, columns, originY = _rasterShape(lineY, stepMm, maxPixels)
    mapping = np.full((rows, columns, 3), np.nan)
    covered = np.zeros((rows, columns), dtype=bool)
    ys = originY + np.arange(rows) * stepMm
    for column in range(columns):
        valid = np.isfinite(lineY[column])
        if valid.sum() < 2:
            continue
        y, points = lineY[column, valid], cut_RAS[column, valid]
        if y[0] > y[-1]:
            y, points = y[::-1], points[::-1]
        inside = (ys >= y[0] - 1e-9) & (ys <= y[-1] + 1e-9)
        covered[inside, column] = True
        for axis in range(3):
            mapping[inside, column, axis] = np.interp(ys[inside], y, points[:, axis])
    return mapping, covered, float(originY)


# --- Distance to the reference curve, grid overlay ------------------------------------------------

def distanceToReferenceMm(flattened: FlattenedSurface) -> np.ndarray:
    """(rows, columns): distance along the lines from each pixel to C'_u0."""
    rows, columns = flattened.shape
    x = flattened.originXMm + np.arange(columns) * flattened.stepMm
    referenceY = np.interp(x, flattened.reference2D[:, 0], flattened.reference2D[:, 1])
    y = flattened.originYMm + np.arange(rows) * flattened.stepMm
    return np.abs(y[:, None] - referenceY[None, :])


GRID_LINE_LABEL = 1
REFERENCE_CURVE_LABEL = 2


def gridOverlay(flattened: FlattenedSurface, spacingMm: float = 10.0) -> np.ndarray:
    """Label image: the lines C'_h every spacingMm along C_u0 (label 1) and C'_u0 itself (label 2)."""
    rows, columns = flattened.shape
    labels = np.zeros((rows, columns), dtype=np.uint8)
    step = flattened.stepMm
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(flattened.reference.points_RAS, axis=0),
                                                             axis=1))))
    marks = np.arange(0.0, arc[-1] + 1e-9, spacingMm)
    # np.argmin(np.abs(arc - mark)) of every mark: arc does not decrease, so the nearest M_j is the last below the
    # mark or the first at or above it, the earlier where they tie; a run of equal distances before it (rounding,
    # repeated M_j) is left to np.argmin itself
    above = np.searchsorted(arc, marks, side="left")
    below = np.maximum(above - 1, 0)
    above = np.minimum(above, len(arc) - 1)
    belowDistance, aboveDistance = np.abs(arc[below] - marks), np.abs(arc[above] - marks)
    nearest = np.where(belowDistance <= aboveDistance, below, above)
    distance = np.minimum(belowDistance, aboveDistance)
    before = np.maximum(nearest - 1, 0)
    for m in np.flatnonzero((nearest > 0) & (np.abs(arc[before] - marks) == distance)):
        nearest[m] = np.argmin(np.abs(arc - marks[m]))
    markColumns = np.rint((flattened.reference2D[nearest, 0] - flattened.originXMm) / step).astype(np.int64)
    markColumns = markColumns[(markColumns >= 0) & (markColumns < columns)]
    if len(markColumns):
        lineY = flattened.lineY[markColumns]
        finite = np.isfinite(lineY)
        low = np.ceil((np.where(finite, lineY, np.inf).min(axis=1) - flattened.originYMm) / step - 1e-9)
        high = np.floor((np.where(finite, lineY, -np.inf).max(axis=1) - flattened.originYMm) / step + 1e-9)
        row = np.arange(rows)[:, None]
        labels[:, markColumns] = np.where((row >= low) & (row <= high), GRID_LINE_LABEL, 0)  # a column's marks alike
    dense = flattened.reference2D
    columnsOnCurve = np.rint((dense[:, 0] - flattened.originXMm) / step).astype(int)
    rowsOnCurve = np.rint((dense[:, 1] - flattened.originYMm) / step).astype(int)
    keep = (columnsOnCurve >= 0) & (columnsOnCurve < columns) & (rowsOnCurve >= 0) & (rowsOnCurve < rows)
    labels[rowsOnCurve[keep], columnsOnCurve[keep]] = REFERENCE_CURVE_LABEL
    return labels
