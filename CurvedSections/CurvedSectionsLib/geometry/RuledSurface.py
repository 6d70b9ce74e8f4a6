"""Ruled surfaces with a constant ruling vector (paper section 3). numpy (the grid's rows through compiled
kernels where numba is installed and they are on: SurfaceKernels, through compute.Backend), no MRML.

sigma(t, v) = alpha(t) + v * p, where the directrix alpha is the user's curve and p is found by
principal component analysis of the directrix samples (paper eq. 2) and may be rotated (eq. 3).

The PCA frame is made deterministic (eigenvectors have no sign of their own):
- x_a, the main axis (largest eigenvalue), points from the curve's first point toward its last;
- x_c, the normal of the best-fit plane (smallest eigenvalue), points toward patient superior (+S);
  where x_c is horizontal, toward anterior (+A); where it is along R-L, toward right (+R);
- x_b = x_c x x_a, so that (x_a, x_b, x_c) is right-handed.
Where x_c is not unique (a straight line, or a curve whose two smaller spreads are equal) the
plane normal is ill defined; we then take, among the candidate directions, the one closest to
patient S (or A when the curve runs along S), so the result never depends on round-off.

The ruling for rotationDeg = theta is p = cos(theta) x_c - sin(theta) x_b: 0 gives the default
x_c, 90 degrees gives -x_b. (The paper writes eq. 3 from x_b; we start from x_c so that 0 means
the PCA default.)

Flattening (why the image is not simply "arc length across, offset down"): the surface is a
general cylinder, and it unrolls isometrically with the arc length of the directrix's projection
on the plane orthogonal to p as one coordinate and the position along p as the other. Only where
p is orthogonal to the curve (a planar curve with the default ruling) does that reduce to the
curve's own arc length with the directrix on one row. Laying the image out by the curve's arc
length whatever p would shear it wherever the curve has a component along p, and a ruler on it
would lie. See ruledSurfaceGrid.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, resampleByArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.compute.Threads import forRowBlocks

SUPERIOR_RAS = np.array([0.0, 0.0, 1.0])
ANTERIOR_RAS = np.array([0.0, 1.0, 0.0])
RIGHT_RAS = np.array([1.0, 0.0, 0.0])

# Eigenvalues closer than this (relative to the largest) count as equal.
_EIGENVALUE_TOLERANCE = 1e-9

@dataclasses.dataclass(frozen=True)
class PcaFrame:
    """Principal axes of a point set (all unit vectors in RAS) and their variances in mm^2."""

    center_RAS: np.ndarray
    axisA_RAS: np.ndarray
    axisB_RAS: np.ndarray
    axisC_RAS: np.ndarray
    eigenvaluesMm2: np.ndarray  # (a, b, c), decreasing
    planeNormalIsDegenerate: bool


@dataclasses.dataclass(frozen=True)
class RuledSurfaceGrid:
    """A ruled surface unrolled onto a pixel grid (see ruledSurfaceGrid for the layout).

    points_RAS[j, i] is the 3D point of pixel (i, j), NaN where the pixel is off the surface.
    """

    points_RAS: np.ndarray  # (rows, columns, 3)
    onSurface: np.ndarray  # (rows, columns) bool
    directrix_RAS: np.ndarray  # (columns, 3): the directrix point of each column
    directrixRows: np.ndarray  # (columns,): continuous row index of the directrix in each column
    columnArcLengthsMm: np.ndarray  # (columns,): arc length along the directrix itself at each column
    flattenedLengthMm: float  # unrolled length of the directrix (its length seen across the rulings)
    ruling_RAS: np.ndarray
    frame: PcaFrame
    stepMm: float
    halfWidthMm: float
    firstRowOffsetMm: float  # coordinate along the ruling of row 0, relative to the first curve point
    columnOrigins_RAS: np.ndarray | None = None  # (columns, 3): the (possibly off-surface) point of row 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.points_RAS.shape[:2]

    def surfacePointsClamped_RAS(self, out: np.ndarray | None = None) -> np.ndarray:
        """Like points_RAS, but off-surface pixels moved to the nearest surface edge (no NaN).

        Where every pixel is on the surface this is points_RAS itself (not a copy). out, when given, is a
        C-contiguous (rows, columns, 3) float64 array to write them into (then returned) where they are not.
        """
        if self.onSurface.all():
            return self.points_RAS
        kernels = Backend.surfaceKernels()
        if kernels is not None:  # in one pass (numpy's temporaries took 3 ms)
            rowCount, columnCount = self.shape
            clamped = np.empty((rowCount, columnCount, 3)) if out is None else out
            directrixRows = np.ascontiguousarray(self.directrixRows, dtype=float)
            directrix = np.ascontiguousarray(self.directrix_RAS, dtype=float)
            ruling = np.ascontiguousarray(self.ruling_RAS, dtype=float)
            forRowBlocks(lambda first, end: kernels.clampedRulingRows(
                directrixRows, directrix, ruling, float(self.stepMm), float(self.halfWidthMm), first, end, clamped),
                rowCount, columnCount)
            return clamped
        rows = np.arange(self.shape[0])[:, np.newaxis]
        offsetsMm = np.clip((rows - self.directrixRows[np.newaxis, :]) * self.stepMm, -self.halfWidthMm,
                            self.halfWidthMm)
        # directrix + offset * ruling on rows as flat (columns * 3) vectors: contiguous passes (numpy's broadcast
        # over (rows, columns, 3), an inner loop of 3, took eight times as long)
        rowCount, columnCount = self.shape
        clamped = np.repeat(offsetsMm, 3, axis=1)
        clamped *= np.tile(self.ruling_RAS, columnCount)
        result = (np.empty((rowCount, columnCount, 3)) if out is None else out).reshape(rowCount, columnCount * 3)
        np.add(clamped, self.directrix_RAS.reshape(-1), out=result)
        return result.reshape(rowCount, columnCount, 3)

    def rowTranslates_RAS(self) -> tuple[np.ndarray, np.ndarray]:
        """(columnOrigins (columns, 3), rowStep (3,)): the on-surface point of pixel (i, j) is
        columnOrigins[i] + j * rowStep. Every row is the first one moved along the ruling, which lets
        the sampler (Sampling.sampleRuledGrid) generate the points instead of reading them."""
        columnOrigins = self.columnOrigins_RAS
        if columnOrigins is None:
            columnOrigins = self.directrix_RAS - np.outer(self.directrixRows * self.stepMm, self.ruling_RAS)
        return columnOrigins, self.stepMm * self.ruling_RAS


@dataclasses.dataclass(frozen=True)
class UnrolledDirectrix:
    """The parts of a ruled grid that do not depend on its width (see unrollDirectrix).

    Its arrays are read-only: a RuledSurfaceCache shares them between grids.
    """

    frame: PcaFrame
    ruling_RAS: np.ndarray
    rotationDeg: float
    stepMm: float
    flattenedLengthMm: float
    minHeightMm: float  # the directrix's lowest and highest coordinate along the ruling
    maxHeightMm: float
    columnDirectrix_RAS: np.ndarray  # (columns, 3)
    columnHeightsMm: np.ndarray  # (columns,): coordinate along the ruling of the directrix in each column
    columnArcLengthsMm: np.ndarray  # (columns,)


def _orientTowardPreferred(vector: np.ndarray, preferences=(SUPERIOR_RAS, ANTERIOR_RAS, RIGHT_RAS)) -> np.ndarray:
    """Flips vector so that it points toward the first preferred direction it is not orthogonal to."""
    for preferred in preferences:
        dot = float(vector @ preferred)
        if abs(dot) > 1e-6:
            return vector if dot > 0 else -vector
    return vector


def _perpendicularClosestTo(axis: np.ndarray, targets=(SUPERIOR_RAS, ANTERIOR_RAS)) -> np.ndarray:
    """The unit vector orthogonal to axis closest to the first target that is not along axis."""
    for target in targets:
        projection = target - (target @ axis) * axis
        norm = np.linalg.norm(projection)
        if norm > 1e-6:
            return projection / norm
    raise AssertionError("unreachable: S and A cannot both be parallel to one axis")


def pcaFrame(points_RAS: np.ndarray) -> PcaFrame:
    """Deterministic PCA frame of a point set (see the module notes for the sign conventions)."""
    points_RAS = np.asarray(points_RAS, dtype=float)
    center = points_RAS.mean(axis=0)
    centered = points_RAS - center
    covariance = centered.T @ centered / max(len(points_RAS) - 1, 1)  # paper eq. 2
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)  # increasing order
    eigenvalues = np.clip(eigenvalues[::-1], 0.0, None)
    eigenvectors = eigenvectors[:, ::-1]
    largest = max(eigenvalues[0], 1e-300)

    axisA = eigenvectors[:, 0]
    if (points_RAS[-1] - points_RAS[0]) @ axisA < 0:
        axisA = -axisA
    elif abs((points_RAS[-1] - points_RAS[0]) @ axisA) < 1e-9 * np.sqrt(largest):
        # A closed curve: first and last points coincide; fall back to the first chord direction.
        axisA = _orientTowardPreferred(axisA, (points_RAS[min(1, len(points_RAS) - 1)] - points_RAS[0],
                                               SUPERIOR_RAS, ANTERIOR_RAS, RIGHT_RAS))

    degenerate = (eigenvalues[1] - eigenvalues[2]) <= _EIGENVALUE_TOLERANCE * largest
    if degenerate:
        # The plane normal is any direction orthogonal to x_a: choose the one closest to S (or A).
        axisC = _perpendicularClosestTo(axisA)
    else:
        axisC = eigenvectors[:, 2]
    axisC = axisC - (axisC @ axisA) * axisA
    axisC = _orientTowardPreferred(axisC / np.linalg.norm(axisC))
    axisB = np.cross(axisC, axisA)
    return PcaFrame(center, axisA, axisB, axisC, eigenvalues, bool(degenerate))


def rulingVector(frame: PcaFrame, rotationDeg: float = 0.0) -> np.ndarray:
    """p = cos(theta) x_c - sin(theta) x_b (unit vector, RAS)."""
    theta = np.deg2rad(rotationDeg)
    return np.cos(theta) * frame.axisC_RAS - np.sin(theta) * frame.axisB_RAS


def _unrolledDirectrix(curvePoints_RAS: np.ndarray, ruling: np.ndarray):
    """Splits the directrix into its part across the ruling and its height along it.

    alpha(t) = beta(t) + h(t) p with beta orthogonal to p. The surface alpha(t) + v p is then
    beta(t) + (v + h(t)) p: unrolled, beta's arc length u and w = v + h are isometric coordinates.
    Segments along p itself have no length across the ruling (u stalls there) and are dropped:
    their ruling lines are all one line.
    """
    heightsMm = (curvePoints_RAS - curvePoints_RAS[0]) @ ruling
    across = curvePoints_RAS - np.outer(heightsMm, ruling)
    segmentLengths = np.linalg.norm(np.diff(across, axis=0), axis=1)
    keep = np.concatenate(([True], segmentLengths > 1e-12))
    unrolledMm = np.concatenate(([0.0], np.cumsum(segmentLengths)))[keep]
    arcLengthsMm = cumulativeArcLengthMm(curvePoints_RAS)[keep]
    return curvePoints_RAS[keep], heightsMm[keep], unrolledMm, arcLengthsMm


def ruledGridShape(flattenedLengthMm: float, minHeightMm: float, maxHeightMm: float, halfWidthMm: float,
                   stepMm: float) -> tuple[int, int, int]:
    """(rows, columns, first row index) of the unrolled grid, computable before allocating it."""
    columns = int(np.floor(flattenedLengthMm / stepMm + 1e-9)) + 1
    halfRows = int(np.floor(halfWidthMm / stepMm + 1e-9))
    firstRow = int(np.floor(minHeightMm / stepMm + 1e-6)) - halfRows
    lastRow = int(np.ceil(maxHeightMm / stepMm - 1e-6)) + halfRows
    return lastRow - firstRow + 1, columns, firstRow


def checkPixelCount(rows: int, columns: int, maxPixels: int, what: str = "flattened image", unit: str = "pixels",
                    advice: str = "use a larger step or a smaller width") -> None:
    """Refuses an image (or a grid of what) over maxPixels, saying how large it would be (before it is allocated)."""
    if rows * columns > maxPixels:
        raise CurvedSectionsError(
            f"the {what} would be {columns} x {rows} = {rows * columns:,} {unit}, over the limit of "
            f"{maxPixels:,} {unit}; {advice}")


def ruledSurfaceGrid(curvePoints_RAS: np.ndarray, stepMm: float, halfWidthMm: float,
                     rotationDeg: float = 0.0, curveName: str = "curve",
                     maxPixels: int | None = None, unrolled: UnrolledDirectrix | None = None) -> RuledSurfaceGrid:
    """The ruled surface along a curve, unrolled exactly (an isometry) onto a grid of stepMm pixels.

    Columns i run along the unrolled directrix: u = i * stepMm is the arc length of the directrix
    seen across the rulings (its projection on the plane orthogonal to p). Rows j run along the
    ruling: w = firstRowOffsetMm + j * stepMm is the coordinate along p, measured from the curve's
    first point. Pixel (i, j) is on the surface where |w - h(u)| <= halfWidthMm, h being the
    directrix's own coordinate along p.

    Where the ruling is orthogonal to the curve (a planar curve with the default ruling), u is the
    curve's arc length and the directrix is the middle row: columns along the curve by arc length,
    rows from -halfWidth to +halfWidth. Where it is not, the directrix runs up and down the image
    and the image is exactly as long as the surface is wide across its rulings; an image laid out
    by the curve's own arc length would shear, and distances on it would be wrong.

    unrolled, when given, is this curve's unrollDirectrix(...) for the same step and rotation (what
    RuledSurfaceCache reuses); it is computed otherwise.
    """
    if not halfWidthMm > 0:
        raise CurvedSectionsError(f"half-width must be > 0 mm, got {halfWidthMm}")
    if unrolled is None:
        unrolled = unrollDirectrix(curvePoints_RAS, directrixFrame(curvePoints_RAS, stepMm, curveName), stepMm,
                                   rotationDeg, curveName)
    rows, columns, firstRow = ruledGridShape(unrolled.flattenedLengthMm, unrolled.minHeightMm, unrolled.maxHeightMm,
                                             halfWidthMm, stepMm)
    if maxPixels is not None:
        checkPixelCount(rows, columns, maxPixels)

    columnHeightsMm = unrolled.columnHeightsMm
    rowOffsetsMm = (firstRow + np.arange(rows)) * float(stepMm)
    widthLimitMm = halfWidthMm + 1e-9 * max(1.0, halfWidthMm)
    # Every row is row 0 moved along the ruling: point = origin of the column + row * step * ruling.
    ruling = unrolled.ruling_RAS
    columnOrigins = _readOnly(unrolled.columnDirectrix_RAS
                              + np.outer(firstRow * float(stepMm) - columnHeightsMm, ruling))
    rowStep = float(stepMm) * ruling
    # numpy path: rows as flat (columns * 3) vectors, row j = origins + j * rowStep repeated per column, in
    # contiguous passes (numpy's broadcast over (rows, columns, 3), an inner loop of 3, took eight times as long)
    rowStepTiled = np.tile(rowStep, columns)
    originsFlat = columnOrigins.reshape(-1)
    onSurface = np.empty((rows, columns), bool)
    gridPoints = np.empty((rows, columns, 3))
    kernels = Backend.surfaceKernels()

    def fillRows(firstRow, endRow):
        if kernels is not None:  # the same mask and points in one pass, NaN written with them
            kernels.ruledGridRows(rowOffsetsMm, columnHeightsMm, widthLimitMm, rowStep, columnOrigins, firstRow,
                                  endRow, onSurface, gridPoints)
            return
        offsetsMm = rowOffsetsMm[firstRow:endRow, np.newaxis] - columnHeightsMm[np.newaxis, :]  # v of each pixel
        blockOnSurface = np.less_equal(np.abs(offsetsMm), widthLimitMm, out=onSurface[firstRow:endRow])
        block = gridPoints[firstRow:endRow].reshape(endRow - firstRow, columns * 3)
        np.multiply(np.arange(firstRow, endRow, dtype=float)[:, np.newaxis], rowStepTiled, out=block)
        np.add(block, originsFlat, out=block)
        if not blockOnSurface.all():
            np.copyto(gridPoints[firstRow:endRow], np.nan, where=~blockOnSurface[..., np.newaxis])

    forRowBlocks(fillRows, rows, columns)  # large grids on the sampling threads
    return RuledSurfaceGrid(
        points_RAS=gridPoints, onSurface=onSurface, directrix_RAS=unrolled.columnDirectrix_RAS,
        directrixRows=columnHeightsMm / stepMm - firstRow, columnArcLengthsMm=unrolled.columnArcLengthsMm,
        flattenedLengthMm=unrolled.flattenedLengthMm, ruling_RAS=unrolled.ruling_RAS, frame=unrolled.frame,
        stepMm=float(stepMm), halfWidthMm=float(halfWidthMm), firstRowOffsetMm=firstRow * float(stepMm),
        columnOrigins_RAS=columnOrigins)


def directrixFrame(curvePoints_RAS: np.ndarray, stepMm: float, curveName: str = "curve") -> PcaFrame:
    """First stage of ruledSurfaceGrid: the PCA frame of the directrix sampled every stepMm (paper eq. 2)."""
    directrixSamples, _ = resampleByArcLengthMm(curvePoints_RAS, stepMm, curveName)
    return pcaFrame(directrixSamples)


def _readOnly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def unrollDirectrix(curvePoints_RAS: np.ndarray, frame: PcaFrame, stepMm: float, rotationDeg: float = 0.0,
                    curveName: str = "curve") -> UnrolledDirectrix:
    """Second stage of ruledSurfaceGrid: the ruling and the directrix point of every column."""
    ruling = rulingVector(frame, rotationDeg)
    points, heightsMm, unrolledMm, arcLengthsMm = _unrolledDirectrix(np.asarray(curvePoints_RAS, float), ruling)
    flattenedLengthMm = float(unrolledMm[-1])
    if flattenedLengthMm <= 0:
        raise CurvedSectionsError(f"{curveName} runs along the ruling vector: the surface has no width across "
                                  "its rulings; rotate the ruling")
    columns = int(np.floor(flattenedLengthMm / stepMm + 1e-9)) + 1  # as ruledGridShape counts them
    columnUnrolledMm = np.arange(columns) * float(stepMm)
    directrix = np.column_stack([np.interp(columnUnrolledMm, unrolledMm, points[:, axis]) for axis in range(3)])
    return UnrolledDirectrix(
        frame=frame, ruling_RAS=_readOnly(ruling), rotationDeg=float(rotationDeg), stepMm=float(stepMm),
        flattenedLengthMm=flattenedLengthMm, minHeightMm=float(heightsMm.min()), maxHeightMm=float(heightsMm.max()),
        columnDirectrix_RAS=_readOnly(directrix),
        columnHeightsMm=_readOnly(np.interp(columnUnrolledMm, unrolledMm, heightsMm)),
        columnArcLengthsMm=_readOnly(np.interp(columnUnrolledMm, unrolledMm, arcLengthsMm)))


class RuledSurfaceCache:
    """Reuses the stages of ruledSurfaceGrid that a parameter change leaves as they were.

    The PCA frame depends on the curve and the step; the unrolled directrix also on the rotation;
    only the grid itself on the half-width. Changing the rotation therefore reuses the frame, and
    changing the width reuses both. Keys hold the curve's points exactly (their bytes), so any moved
    point is a new curve. At most `size` entries are kept per stage, the least recently used
    dropped first.
    """

    def __init__(self, size: int = 4):
        self.size = size
        self._frames = {}
        self._unrolled = {}
        self.hits = {"frame": 0, "unrolled": 0}
        self.misses = {"frame": 0, "unrolled": 0}

    def clear(self) -> None:
        self._frames.clear()
        self._unrolled.clear()

    def _lookup(self, store: dict, stage: str, key, compute):
        if key in store:
            self.hits[stage] += 1
            value = store.pop(key)
        else:
            self.misses[stage] += 1
            value = compute()
            while len(store) >= self.size:
                store.pop(next(iter(store)))
        store[key] = value  # most recently used last
        return value

    def grid(self, curvePoints_RAS: np.ndarray, stepMm: float, halfWidthMm: float, rotationDeg: float = 0.0,
             curveName: str = "curve", maxPixels: int | None = None) -> RuledSurfaceGrid:
        """ruledSurfaceGrid(...), computing only the stages whose inputs changed."""
        if not halfWidthMm > 0:
            raise CurvedSectionsError(f"half-width must be > 0 mm, got {halfWidthMm}")
        points = np.ascontiguousarray(curvePoints_RAS, dtype=float)
        curveKey = (points.shape, points.tobytes(), float(stepMm))
        frame = self._lookup(self._frames, "frame", curveKey,
                             lambda: directrixFrame(points, stepMm, curveName))
        unrolled = self._lookup(self._unrolled, "unrolled", curveKey + (float(rotationDeg),),
                                lambda: unrollDirectrix(points, frame, stepMm, rotationDeg, curveName))
        return ruledSurfaceGrid(points, stepMm, halfWidthMm, rotationDeg, curveName, maxPixels, unrolled=unrolled)
