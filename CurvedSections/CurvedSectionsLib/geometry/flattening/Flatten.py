"""User-driven flattening of free-form surfaces (paper section 4, "Algorithm Description", and its
Appendix after Bennis et al. 1991): the public entry, flattenSurface, and what is made from its result.
Pure numpy (numba kernels where installed), no MRML.

A Coons surface is not developable. Instead of spreading the distortion everywhere, the user picks
where it must be small and along which orientation distances are kept exactly:
1. the reference curve C_u0 = {u = u0}, sampled at points M_j along its arc length (ReferenceCurve);
2. a plane orientation: the normal n of a family of parallel planes (given, or the main axis of C_u0 here;
   Orientation.flattenOriented chooses among candidates by coverage) (ReferenceCurve);
3. C_u0 is flattened keeping the distances between consecutive M_j and the turning angle in the
   tangent plane at each M_j (its discrete geodesic curvature): C'_u0, turned so that it runs along x
   (ReferenceCurve, Lines);
4. each image column c has its own plane of the family: the one through the point of C_u0 that is where
   C'_u0 reaches the column's x (the same fraction of the way from M_j to M_j+1), column 0's through M_0 (Lines);
5. each column's plane cuts every iso-curve C_u of the surface; the cut points, ordered by u, form its
   transversal curve C_h (where a plane cuts a C_u twice, the cut closest to the previous transversal
   curve is kept; where it misses one, C_h ends there) (CutSearch, PlaneCuts, FoldedCuts, CutPoints);
6. C_h of column 0 becomes a straight line through M'_0 at the angle it makes with C_u0 at M_0, and every
   C_h a straight line parallel to it (the column) through its point on C'_u0, keeping the distances
   between consecutive cut points (CutPoints);
7. along each column, a pixel's 3D point is interpolated between the cut points around its y, and the
   image samples the volume there (Raster).
Lengths are exact along the lines and along C'_u0 (to the sampled polylines). The image is turned so
that the lines are its columns (axis j) and C'_u0 runs across it (axis i).

Sampling: M_j and the u-samples are `samplesPerPixel` times denser than the pixels, so that the
polylines' lengths stay within about 1e-5 of the surface's continuous arc lengths. Across the lines there
is one a column: every column is the image of an exact plane cut.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.RuledSurface import checkPixelCount
from CurvedSectionsLib.geometry.flattening.CutPoints import cutPoints
from CurvedSectionsLib.geometry.flattening.CutSearch import uSamples
from CurvedSectionsLib.geometry.flattening.Lines import (
    LineOrigins, checkLinesCrossReference, lineOrigins, turnedToTheLines,
)
from CurvedSectionsLib.geometry.flattening.PlaneCuts import searchCuts
from CurvedSectionsLib.geometry.flattening.Raster import raster
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import (
    ReferenceCurve, checkPlanesCutAcross, crossAngleRad, flattenReferenceCurve, planeNormal, referenceCurve,
)

GRID_LINE_LABEL = 1
REFERENCE_CURVE_LABEL = 2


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


def _checkedSampling(stepMm, samplesPerPixel, lineSamplesPerPixel) -> int:
    """lineSamplesPerPixel (samplesPerPixel where None), once the three are checked."""
    if not stepMm > 0:
        raise CurvedSectionsError(f"step must be > 0 mm, got {stepMm}")
    lineSamplesPerPixel = samplesPerPixel if lineSamplesPerPixel is None else lineSamplesPerPixel
    for name, value in (("samplesPerPixel", samplesPerPixel), ("lineSamplesPerPixel", lineSamplesPerPixel)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise CurvedSectionsError(f"{name} must be a whole number >= 1, got {value!r}")
    return lineSamplesPerPixel


def flattenSurface(surface, u0: float = 0.5, normal_RAS=None, stepMm: float = 1.0, samplesPerPixel: int = 4,
                   maxPixels: int | None = None, lineSamplesPerPixel: int | None = None) -> FlattenedSurface:
    """Steps 1 to 7 of the algorithm (module notes); raises CurvedSectionsError where it cannot.

    samplesPerPixel: M_j a pixel along C_u0; lineSamplesPerPixel (samplesPerPixel when None): iso-curves cut a
    pixel along the lines, the cost of the flattening about proportional to it (1 for a preview while a point
    is dragged: on smooth surfaces pixels within about 1e-2 of a pixel of those at 4)."""
    lineSamplesPerPixel = _checkedSampling(stepMm, samplesPerPixel, lineSamplesPerPixel)
    spacingMm = stepMm / samplesPerPixel
    reference = referenceCurve(surface, u0, spacingMm)  # step 1
    normal = planeNormal(reference, normal_RAS)  # step 2
    checkPlanesCutAcross(reference, normal, spacingMm)
    longest = max(curve.lengthMm for curve in surface.curves)
    u, referenceColumn = uSamples(reference.u0, int(np.ceil(longest / (stepMm / lineSamplesPerPixel))) + 1)
    reference2D, turning = flattenReferenceCurve(reference)  # step 3
    crossAngle = crossAngleRad(reference, normal)
    reference2D, rowsAlongIncreasingU = turnedToTheLines(reference2D, crossAngle)
    checkLinesCrossReference(reference2D, spacingMm)
    lines = lineOrigins(reference, reference2D, normal, stepMm)  # step 4
    if maxPixels is not None:  # the samples below take some 100 bytes each: refused before they are allocated
        checkPixelCount(len(u), len(lines.t), maxPixels * lineSamplesPerPixel,
                        f"flattening's sampling ({lineSamplesPerPixel} samples a pixel along the lines)", "samples",
                        "use a larger step")
    curves = surface.isoCurves(u)
    # step 5: searched from a grid along t at the planes' spacing, a pixel: Newton's steps take each cut onto its plane
    search, sigma, valid = searchCuts(surface, lines, normal, u, referenceColumn, stepMm, curves)
    cut_RAS, lineY, ends = cutPoints(curves, search, sigma, valid, lines, referenceColumn, lines.points2D[:, 1],
                                     rowsAlongIncreasingU)  # steps 5 and 6
    mapping, covered, originY = raster(lineY, cut_RAS, stepMm, maxPixels, ends)  # step 7
    return FlattenedSurface(normal, reference, lines, u, referenceColumn, cut_RAS, lines.points2D[:, 0], lineY,
                            reference2D, turning, crossAngle, rowsAlongIncreasingU, mapping, covered,
                            float(stepMm), float(lines.points2D[0, 0]), originY)


def distanceToReferenceMm(flattened: FlattenedSurface) -> np.ndarray:
    """(rows, columns): distance along the lines from each pixel to C'_u0."""
    rows, columns = flattened.shape
    x = flattened.originXMm + np.arange(columns) * flattened.stepMm
    referenceY = np.interp(x, flattened.reference2D[:, 0], flattened.reference2D[:, 1])
    y = flattened.originYMm + np.arange(rows) * flattened.stepMm
    return np.abs(y[:, None] - referenceY[None, :])


def gridOverlay(flattened: FlattenedSurface, spacingMm: float = 10.0) -> np.ndarray:
    """Label image: the lines C'_h every spacingMm along C_u0 (label 1) and C'_u0 itself (label 2)."""
    rows, columns = flattened.shape
    labels = np.zeros((rows, columns), dtype=np.uint8)
    step = flattened.stepMm
    markColumns = _markColumns(flattened, spacingMm)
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


def _markColumns(flattened: FlattenedSurface, spacingMm: float) -> np.ndarray:
    """The image columns of the marks every spacingMm of arc length along C_u0: those of the M_j nearest them."""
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
    markColumns = np.rint((flattened.reference2D[nearest, 0] - flattened.originXMm) / flattened.stepMm)
    markColumns = markColumns.astype(np.int64)
    return markColumns[(markColumns >= 0) & (markColumns < flattened.shape[1])]
