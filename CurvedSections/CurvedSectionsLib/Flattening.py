"""User-driven flattening of free-form surfaces (paper section 4, "Algorithm Description", and its
Appendix after Bennis et al. 1991). Pure numpy, no MRML.

A Coons surface is not developable. Instead of spreading the distortion everywhere, the user picks
where it must be small and along which orientation distances are kept exactly:
1. the reference curve C_u0 = {u = u0}, sampled at points M_j along its arc length;
2. a plane orientation: the normal n of a family of parallel planes (given, or orthogonal to the main
   axis of C_u0);
3. the plane through each M_j cuts every iso-curve C_u of the surface; the cut points, ordered by u,
   form the transversal curve C_h,j (where a plane cuts a C_u twice, the cut closest to the previous
   transversal curve is kept; where it misses one, C_h,j ends there);
4. C_u0 is flattened keeping the distances between consecutive M_j and the turning angle in the
   tangent plane at each M_j (its discrete geodesic curvature);
5. C_h,0 becomes a straight line through M'_0 at the angle C_h,0 makes with C_u0 at M_0;
6. every C_h,j becomes a straight line parallel to it through M'_j, keeping the distances between
   consecutive cut points;
7. the image samples the volume at the 3D points of the quads between consecutive lines.
Lengths are exact along the lines and along C'_u0 (to the sampled polylines). The image is turned so
that the lines are its columns (axis j) and C'_u0 runs across it (axis i).

Sampling: M_j and the u-samples are `samplesPerPixel` times denser than the pixels, so that the
polylines' lengths stay within about 1e-5 of the surface's continuous arc lengths.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .Curves import cumulativeArcLengthMm
from .Errors import CurvedSectionsError
from .Mapping import mappingDerivatives
from .RuledSurface import checkPixelCount, pcaFrame

MINIMUM_LINE_SINE = 0.1  # refuse where the lines come closer than this to tangent to C'_u0


@dataclasses.dataclass(frozen=True)
class ReferenceCurve:
    u0: float
    t: np.ndarray  # (J,) surface parameter t of each M_j
    points_RAS: np.ndarray  # (J, 3): the M_j
    normals_RAS: np.ndarray  # (J, 3): unit surface normals at the M_j


@dataclasses.dataclass(frozen=True)
class FlattenedSurface:
    """The flattening and its raster. Image coordinates (x across the lines, y along them) in mm."""

    planeNormal_RAS: np.ndarray
    reference: ReferenceCurve
    u: np.ndarray  # (A,) u-samples of the transversal curves; u[referenceColumn] == u0
    referenceColumn: int
    cut_RAS: np.ndarray  # (J, A, 3): the transversal curves' points, NaN where a curve has ended
    lineX: np.ndarray  # (J,): x of each flattened line C'_h,j
    lineY: np.ndarray  # (J, A): y of each cut point on its line, NaN where missing
    reference2D: np.ndarray  # (J, 2): the flattened reference curve C'_u0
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


def referenceCurve(surface, u0: float, spacingMm: float) -> ReferenceCurve:
    """The iso-curve u = u0 across all patches, sampled every spacingMm of its arc length."""
    if not (isinstance(u0, (int, float)) and 0.0 <= u0 <= 1.0):
        raise CurvedSectionsError(f"the reference curve position u0 must lie in [0, 1], got {u0!r}")
    tMax = surface.knotsMm[-1]
    coarse = surface.evaluate(u0, np.linspace(0.0, tMax, 257))
    lengthEstimate = cumulativeArcLengthMm(coarse)[-1]
    denseCount = int(np.clip(np.ceil(lengthEstimate / (spacingMm / 16.0)), 256, 200_000)) + 1
    tDense = np.linspace(0.0, tMax, denseCount)
    arc = cumulativeArcLengthMm(surface.evaluate(u0, tDense))
    count = int(np.floor(arc[-1] / spacingMm + 1e-9)) + 1
    if count < 3:
        raise CurvedSectionsError(f"the reference curve u0 = {u0} is only {arc[-1]:.2f} mm long: "
                                  "too short to flatten")
    t = np.interp(np.arange(count) * spacingMm, arc, tDense)
    normals = surface.normals(u0, t)
    _refuseWhere(~np.all(np.isfinite(normals), axis=1), lambda j: (
        f"the surface has no tangent plane at M_{j} ({j * spacingMm:.1f} mm along the reference curve u0 = {u0}): "
        "it is degenerate there (its curves meet or run along each other)"))
    return ReferenceCurve(float(u0), t, surface.evaluate(u0, t), normals)


def planeNormal(reference: ReferenceCurve, normal_RAS=None) -> np.ndarray:
    """The planes' unit normal, pointing along the reference curve: given, or its main PCA axis."""
    if normal_RAS is None:
        normal = pcaFrame(reference.points_RAS).axisA_RAS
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


def _checkPlanesCutAcross(surface, reference: ReferenceCurve, normal, spacingMm: float) -> None:
    """Each plane must cut the surface across the reference curve: n . dS/dt > 0 at every M_j."""
    along = np.sum(normal * _unit(surface.derivativeT(reference.u0, reference.t)), axis=-1)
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
    for j in np.flatnonzero(counts):  # planes in order: select may look at the cut of plane j - 1
        brackets = np.flatnonzero(crossing[:, j])
        fraction = offsets[brackets, j] / (offsets[brackets, j] - offsets[brackets + 1, j])
        candidates = tGrid[brackets] + fraction * (tGrid[brackets + 1] - tGrid[brackets])
        result[j] = candidates[select(j, candidates, result) if len(candidates) > 1 else 0]
    return result


def transversalCuts(surface, reference: ReferenceCurve, normal, u, referenceColumn, tSpacingMm: float):
    """t of the cut of plane j with iso-curve u[a], (J, A), NaN where the transversal curve has ended."""
    tMax = surface.knotsMm[-1]
    tGrid = np.unique(np.concatenate((np.linspace(0.0, tMax, int(np.ceil(tMax / tSpacingMm)) + 1),
                                      surface.knotsMm)))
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
    return _refineCuts(surface, u, cuts, levels, normal, tGrid, heights)


def _refineCuts(surface, u, cuts, levels, normal, tGrid, heights, iterations: int = 40):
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
    tolerance = 1e-10 + 64 * np.finfo(float).eps * float(np.abs(levels).max(initial=0.0))
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    lowSign = np.sign(heights[interval, columns] - level)
    bracketed = lowSign * np.sign(heights[interval + 1, columns] - level) < 0
    active = np.arange(len(t))
    for _ in range(iterations):
        residual = surface.evaluate(uAll[active], t[active]) @ normal - level[active]
        unconverged = np.abs(residual) >= tolerance
        active, residual = active[unconverged], residual[unconverged]
        if not len(active):
            break
        at = t[active]
        onLowSide = np.sign(residual) == lowSign[active]  # the crossing lies between t and the high end
        guarded = bracketed[active]
        low[active] = np.where(guarded & onLowSide, at, low[active])
        high[active] = np.where(guarded & ~onLowSide, at, high[active])
        slope = surface.derivativeT(uAll[active], at) @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = at - residual / slope
        lo, hi = low[active], high[active]
        outside = ~np.isfinite(newton) | (newton <= lo) | (newton >= hi)
        t[active] = np.where(guarded & outside, 0.5 * (lo + hi),
                             np.where(np.isfinite(newton), np.clip(newton, lo, hi), at))
    refined = cuts.copy()
    refined[valid] = t
    return refined


def transversalTangent(surface, reference: ReferenceCurve, normal, deltaU: float = 1e-4) -> np.ndarray:
    """Unit tangent of C_h,0 at M_0, toward increasing u."""
    tangent = _unit(np.cross(normal, reference.normals_RAS[0]))
    u0, t0 = reference.u0, reference.t[0]
    low, high = max(u0 - deltaU, 0.0), min(u0 + deltaU, 1.0)
    towardU = surface.evaluate(high, t0) - surface.evaluate(low, t0)
    return tangent if tangent @ towardU >= 0 else -tangent


def flattenReferenceCurve(reference: ReferenceCurve) -> tuple[np.ndarray, np.ndarray]:
    """C'_u0 in the plane (Appendix): chords kept, turning angles in the tangent planes kept.

    Returns (points (J, 2) with M'_0 at the origin and M'_0 M'_1 along +x, turning angles (J - 2,)).
    """
    points = reference.points_RAS
    chords = np.diff(points, axis=0)
    turning = _tangentialAngle(chords[:-1], chords[1:], reference.normals_RAS[1:-1])
    headings = np.concatenate(([0.0], np.cumsum(turning)))
    lengths = np.linalg.norm(chords, axis=1)
    steps = lengths[:, None] * np.column_stack((np.cos(headings), np.sin(headings)))
    return np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0))), turning


def flattenSurface(surface, u0: float = 0.5, normal_RAS=None, stepMm: float = 1.0, samplesPerPixel: int = 4,
                   maxPixels: int | None = None) -> FlattenedSurface:
    """Steps 1 to 7 of the algorithm (module notes); raises CurvedSectionsError where it cannot."""
    if not stepMm > 0:
        raise CurvedSectionsError(f"step must be > 0 mm, got {stepMm}")
    spacingMm = stepMm / samplesPerPixel
    reference = referenceCurve(surface, u0, spacingMm)
    normal = planeNormal(reference, normal_RAS)
    _checkPlanesCutAcross(surface, reference, normal, spacingMm)

    longest = max(curve.lengthMm for curve in surface.curves)
    u, referenceColumn = _uSamples(reference.u0, int(np.ceil(longest / spacingMm)) + 1)
    if maxPixels is not None:  # the samples below take some 300 bytes each: refused before they are allocated
        checkPixelCount(len(u), len(reference.t), maxPixels * samplesPerPixel ** 2,
                        f"flattening's sampling ({samplesPerPixel} x {samplesPerPixel} a pixel)", "samples",
                        "use a larger step")
    cuts = transversalCuts(surface, reference, normal, u, referenceColumn, spacingMm)
    cut_RAS = np.full(cuts.shape + (3,), np.nan)
    valid = np.isfinite(cuts)
    cut_RAS[valid] = surface.evaluate(np.broadcast_to(u[None, :], cuts.shape)[valid], cuts[valid])

    reference2D, turning = flattenReferenceCurve(reference)
    # The angle at M_0 from C_u0 (its first chord, as C'_u0 is made of chords) to C_h,0, whose tangent
    # lies in both the plane and the tangent plane (n x N), oriented toward increasing u.
    crossAngle = float(_tangentialAngle(reference.points_RAS[1] - reference.points_RAS[0],
                                        transversalTangent(surface, reference, normal), reference.normals_RAS[0]))
    # Turn the plane so that the lines run along +y and C'_u0 goes toward +x.
    rowsAlongIncreasingU = np.sin(crossAngle) > 0
    lineAngle = crossAngle if rowsAlongIncreasingU else crossAngle + np.pi
    rotation = np.array([[np.sin(lineAngle), -np.cos(lineAngle)], [np.cos(lineAngle), np.sin(lineAngle)]])
    reference2D = reference2D @ rotation.T
    _checkLinesCrossReference(reference2D, spacingMm)

    segment = np.linalg.norm(np.diff(cut_RAS, axis=1), axis=-1)  # (J, A - 1)
    above = np.concatenate((np.zeros((len(cuts), 1)), np.cumsum(segment[:, referenceColumn:], axis=1)), axis=1)
    below = -np.cumsum(segment[:, :referenceColumn][:, ::-1], axis=1)[:, ::-1]
    positions = np.concatenate((below, above), axis=1) * (1.0 if rowsAlongIncreasingU else -1.0)
    lineY = reference2D[:, 1:2] + positions
    mapping, covered, originX, originY = _raster(reference2D[:, 0], lineY, cut_RAS, stepMm, maxPixels)
    return FlattenedSurface(normal, reference, u, referenceColumn, cut_RAS, reference2D[:, 0], lineY, reference2D,
                            turning, crossAngle, bool(rowsAlongIncreasingU), mapping, covered, float(stepMm),
                            originX, originY)


def _checkLinesCrossReference(reference2D, spacingMm: float) -> None:
    """The lines (along y) must stay well away from tangent to C'_u0, or they would overlap."""
    directions = _unit(np.diff(reference2D, axis=0))
    sine = directions[:, 0]  # sin of the angle between a segment of C'_u0 and the lines (+y)
    _refuseWhere(sine < MINIMUM_LINE_SINE, lambda j: (
        f"the flattened transversal lines come close to tangent to the reference curve at M_{j} "
        f"({j * spacingMm:.1f} mm along it, |sin| = {abs(sine[j]):.3f} < {MINIMUM_LINE_SINE}): they would overlap"))


def _raster(lineX, lineY, cut_RAS, stepMm: float, maxPixels: int | None):
    """3D point of every pixel centre, interpolated in the quads between consecutive lines."""
    columns = int(np.floor((lineX[-1] - lineX[0]) / stepMm + 1e-9)) + 1
    originY = np.floor(np.nanmin(lineY) / stepMm + 1e-9) * stepMm  # a line ending a hair below a row starts there
    rows = int(np.floor((np.nanmax(lineY) - originY) / stepMm + 1e-9)) + 1
    if maxPixels is not None:
        checkPixelCount(rows, columns, maxPixels, advice="use a larger step")
    mapping = np.full((rows, columns, 3), np.nan)
    covered = np.zeros((rows, columns), dtype=bool)
    ys = originY + np.arange(rows) * stepMm
    for column in range(columns):
        x = lineX[0] + column * stepMm
        j = int(np.clip(np.searchsorted(lineX, x, side="right") - 1, 0, len(lineX) - 2))
        weight = (x - lineX[j]) / (lineX[j + 1] - lineX[j])
        both = np.isfinite(lineY[j]) & np.isfinite(lineY[j + 1])
        if both.sum() < 2:
            continue
        y = (1 - weight) * lineY[j, both] + weight * lineY[j + 1, both]
        points = (1 - weight) * cut_RAS[j, both] + weight * cut_RAS[j + 1, both]
        if y[0] > y[-1]:
            y, points = y[::-1], points[::-1]
        inside = (ys >= y[0] - 1e-9) & (ys <= y[-1] + 1e-9)
        covered[inside, column] = True
        for axis in range(3):
            mapping[inside, column, axis] = np.interp(ys[inside], y, points[:, axis])
    return mapping, covered, float(lineX[0]), float(originY)


# --- Distortion, grid overlay -----------------------------------------------------------------

DISTORTION_COMPONENTS = ("areaRatio", "angularDistortion", "lengthRatioAcrossLines")


def distortionMaps(mapping_RAS: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """(rows, columns, 3): area ratio, angular distortion (sigma1 / sigma2) and length ratio across the
    lines (|dP/dx|) of the map from the image to the surface, by finite differences; NaN uncovered."""
    along, across = mappingDerivatives(mapping_RAS, stepMm)  # along the lines (rows, y), across them (x)
    e = np.sum(across * across, axis=-1)
    f = np.sum(across * along, axis=-1)
    g = np.sum(along * along, axis=-1)
    root = np.sqrt(np.maximum(((e - g) / 2) ** 2 + f * f, 0.0))
    sigma1 = np.sqrt(np.maximum((e + g) / 2 + root, 0.0))
    sigma2 = np.sqrt(np.maximum((e + g) / 2 - root, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        maps = np.stack((sigma1 * sigma2, sigma1 / sigma2, np.sqrt(e)), axis=-1)
    maps[~covered] = np.nan
    return maps


def distanceToReferenceMm(flattened: FlattenedSurface) -> np.ndarray:
    """(rows, columns): distance along the lines from each pixel to C'_u0."""
    rows, columns = flattened.shape
    x = flattened.originXMm + np.arange(columns) * flattened.stepMm
    referenceY = np.interp(x, flattened.reference2D[:, 0], flattened.reference2D[:, 1])
    y = flattened.originYMm + np.arange(rows) * flattened.stepMm
    return np.abs(y[:, None] - referenceY[None, :])


def distortionSummary(maps: np.ndarray, distanceMm: np.ndarray, bandMm: float) -> dict:
    """Mean, 95th percentile and max of each distortion measure inside the band and overall."""
    summary = {}
    for index, name in enumerate(DISTORTION_COMPONENTS):
        values = maps[..., index]
        finite = np.isfinite(values)
        for region, select in (("band", finite & (distanceMm <= bandMm)), ("overall", finite)):
            selected = values[select]
            summary.setdefault(name, {})[region] = (
                {"mean": float(selected.mean()), "p95": float(np.percentile(selected, 95)),
                 "max": float(selected.max())} if selected.size else None)
    summary["bandMm"] = float(bandMm)
    return summary


GRID_LINE_LABEL = 1
REFERENCE_CURVE_LABEL = 2


def gridOverlay(flattened: FlattenedSurface, spacingMm: float = 10.0) -> np.ndarray:
    """Label image: the lines C'_h every spacingMm along C_u0 (label 1) and C'_u0 itself (label 2)."""
    rows, columns = flattened.shape
    labels = np.zeros((rows, columns), dtype=np.uint8)
    step = flattened.stepMm
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(flattened.reference.points_RAS, axis=0),
                                                             axis=1))))
    for mark in np.arange(0.0, arc[-1] + 1e-9, spacingMm):
        j = int(np.argmin(np.abs(arc - mark)))
        column = int(round((flattened.lineX[j] - flattened.originXMm) / step))
        if not 0 <= column < columns:
            continue
        extent = flattened.lineY[j][np.isfinite(flattened.lineY[j])]
        low = int(np.ceil((extent.min() - flattened.originYMm) / step - 1e-9))
        high = int(np.floor((extent.max() - flattened.originYMm) / step + 1e-9))
        labels[max(low, 0):min(high, rows - 1) + 1, column] = GRID_LINE_LABEL
    dense = flattened.reference2D
    columnsOnCurve = np.rint((dense[:, 0] - flattened.originXMm) / step).astype(int)
    rowsOnCurve = np.rint((dense[:, 1] - flattened.originYMm) / step).astype(int)
    keep = (columnsOnCurve >= 0) & (columnsOnCurve < columns) & (rowsOnCurve >= 0) & (rowsOnCurve < rows)
    labels[rowsOnCurve[keep], columnsOnCurve[keep]] = REFERENCE_CURVE_LABEL
    return labels
