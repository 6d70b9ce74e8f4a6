"""Lumen measures on cross-sections: the region at the plane's centre, its area and diameters. Pure numpy.

A cross-section's lumen is given as a field sampled on the plane's pixels and a threshold: the CT's intensities
and a threshold in HU, or a segmentation's indicator (1 in the segment, 0 outside, sampled with linear
interpolation) and 0.5, its boundary where marching cubes would put the mask's surface.

- **Region**: the pixels at or above the threshold 4-connected to the centre pixel (where the curve is); where the
  centre pixel is below, to the pixels at or above it among its 8 neighbours. No such pixel: no lumen (NaN).
- **Contour**: marching squares on the field, with the pixels outside the region pushed below the threshold (other
  vessels and the plane's border close it off), each crossing interpolated linearly along the pixel edges. The
  contour is a set of segments, each oriented with the region on its left (by the field's gradient), so that
  Green's theorem gives the area and centroid without linking them into loops (holes count negatively).
- **Measures**, all of this one polygon, so that they keep their order exactly:
  area A; equivalent diameter 2 sqrt(A / pi); maximum diameter, the largest distance between two contour points
  (isodiametric inequality: A <= pi D^2 / 4, so it is at least the equivalent diameter); minimum diameter, that of
  the largest circle inside the contour (found at a pixel centre, then refined within the circle about it: its
  area is at most A, so it is at most the equivalent diameter). For an ellipse these are its minor and major axes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

LUMEN_COLUMNS = ("lumenAreaMm2", "minDiameterMm", "maxDiameterMm", "equivalentDiameterMm")


@dataclasses.dataclass(frozen=True)
class LumenMeasures:
    """One value per plane (NaN where the plane has no lumen at its centre)."""

    areaMm2: np.ndarray
    minDiameterMm: np.ndarray
    maxDiameterMm: np.ndarray
    equivalentDiameterMm: np.ndarray
    touchesBorder: np.ndarray  # bool: the region reaches the plane's edge (its area is cut there)
    regions: np.ndarray  # (planes, rows, columns) bool: the region of each plane

    def columns(self) -> dict:
        return dict(zip(LUMEN_COLUMNS, (self.areaMm2, self.minDiameterMm, self.maxDiameterMm,
                                        self.equivalentDiameterMm)))


def centreRegions(inside: np.ndarray) -> np.ndarray:
    """(planes, rows, columns) bool: the pixels of inside 4-connected to each plane's centre pixel (or, where that is
    outside, to its inside 8 neighbours). All planes grow at once; planes that stopped growing drop out."""
    planes, rows, columns = inside.shape
    centreJ, centreI = rows // 2, columns // 2
    regions = np.zeros_like(inside, dtype=bool)
    regions[:, centreJ, centreI] = inside[:, centreJ, centreI]
    missing = ~inside[:, centreJ, centreI]
    window = (slice(max(centreJ - 1, 0), centreJ + 2), slice(max(centreI - 1, 0), centreI + 2))
    regions[missing, window[0], window[1]] = inside[missing, window[0], window[1]]
    active = np.flatnonzero(regions.any(axis=(1, 2)))
    while len(active):
        region, allowed = regions[active], inside[active]
        grown = region.copy()
        grown[:, 1:] |= region[:, :-1]
        grown[:, :-1] |= region[:, 1:]
        grown[:, :, 1:] |= region[:, :, :-1]
        grown[:, :, :-1] |= region[:, :, 1:]
        grown &= allowed
        changed = np.any(grown != region, axis=(1, 2))
        regions[active] = grown
        active = active[changed]
    return regions


def contourSegments(field: np.ndarray, region: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends), each (segments, 2) as (x = i, y = j) pixel coordinates: the marching squares contour of the
    region (see the module notes), each segment with the region on its left."""
    rows, columns = field.shape
    finite = np.where(np.isfinite(field), field, -np.inf)
    span = float(np.nanmax(np.abs(finite[np.isfinite(finite)]))) if np.isfinite(finite).any() else 1.0
    below = threshold - max(1e-6 * max(span, abs(threshold)), 1e-9)
    padded = np.full((rows + 2, columns + 2), below, dtype=float)
    padded[1:-1, 1:-1] = np.where(region, field, np.minimum(np.nan_to_num(finite, neginf=below), below))
    f00, f10, f11, f01 = padded[:-1, :-1], padded[:-1, 1:], padded[1:, 1:], padded[1:, :-1]  # p0..p3 counterclockwise
    in00, in10, in11, in01 = f00 >= threshold, f10 >= threshold, f11 >= threshold, f01 >= threshold
    crossings = np.stack([in00 != in10, in10 != in11, in11 != in01, in01 != in00], axis=-1)
    cellJ, cellI = np.nonzero(crossings.any(axis=-1))
    if not len(cellJ):
        return np.zeros((0, 2)), np.zeros((0, 2))
    a, b, c, d = (corner[cellJ, cellI] for corner in (f00, f10, f11, f01))
    x, y = cellI.astype(float) - 1.0, cellJ.astype(float) - 1.0  # padded cell (i, j) starts at pixel (i - 1, j - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1, t2, t3 = ((threshold - a) / (b - a), (threshold - b) / (c - b), (threshold - c) / (d - c),
                          (threshold - d) / (a - d))
    edgePoints = np.stack([np.column_stack((x + t0, y)), np.column_stack((x + 1.0, y + t1)),
                           np.column_stack((x + 1.0 - t2, y + 1.0)), np.column_stack((x, y + 1.0 - t3))], axis=1)
    flags = crossings[cellJ, cellI]
    saddle = flags.all(axis=1)
    single = ~saddle
    order = np.argsort(~flags[single], axis=1, kind="stable")[:, :2]  # the two crossed edges
    rowsSingle = np.flatnonzero(single)
    firstEdges, secondEdges = [order[:, 0]], [order[:, 1]]
    cells = [rowsSingle]
    if saddle.any():
        rowsSaddle = np.flatnonzero(saddle)
        centreInside = (a + b + c + d)[rowsSaddle] * 0.25 >= threshold
        pairA = (a[rowsSaddle] >= threshold) == centreInside  # segments cut off p1 and p3; otherwise p0 and p2
        for first, second in (((0, 3), (1, 0)), ((2, 1), (3, 2))):
            cells.append(rowsSaddle)
            firstEdges.append(np.where(pairA, first[0], first[1]))
            secondEdges.append(np.where(pairA, second[0], second[1]))
    cells, firstEdges, secondEdges = np.concatenate(cells), np.concatenate(firstEdges), np.concatenate(secondEdges)
    starts, ends = edgePoints[cells, firstEdges], edgePoints[cells, secondEdges]
    # Orientation: the bilinear field's gradient at the segment's middle points to the region: on the left.
    u = np.clip(0.5 * (starts[:, 0] + ends[:, 0]) - x[cells], 0.0, 1.0)
    v = np.clip(0.5 * (starts[:, 1] + ends[:, 1]) - y[cells], 0.0, 1.0)
    ca, cb, cc, cd = a[cells], b[cells], c[cells], d[cells]
    gradientX = (cb - ca) * (1 - v) + (cc - cd) * v
    gradientY = (cd - ca) * (1 - u) + (cc - cb) * u
    direction = ends - starts
    flip = direction[:, 0] * gradientY - direction[:, 1] * gradientX < 0
    starts[flip], ends[flip] = ends[flip].copy(), starts[flip].copy()
    keep = np.any(direction != 0, axis=1)
    return starts[keep], ends[keep]


def _pointSegmentDistances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(points,) distance from each point to the nearest segment."""
    startX, startY = starts[:, 0], starts[:, 1]
    alongX, alongY = ends[:, 0] - startX, ends[:, 1] - startY
    inverseLengthSquared = 1.0 / np.maximum(alongX * alongX + alongY * alongY, 1e-300)
    best = np.empty(len(points))
    for first in range(0, len(points), 256):  # blocks of points x all segments
        gapX = points[first:first + 256, 0, None] - startX
        gapY = points[first:first + 256, 1, None] - startY
        t = np.clip((gapX * alongX + gapY * alongY) * inverseLengthSquared, 0.0, 1.0)
        gapX -= t * alongX
        gapY -= t * alongY
        best[first:first + 256] = np.sqrt(np.min(gapX * gapX + gapY * gapY, axis=1))
    return best


def _deepestPixels(region: np.ndarray) -> np.ndarray:
    """The region's pixels deepest inside it by repeated 4-neighbour erosion (city-block depth at least 0.7 of the
    deepest, less one): the candidates for the centre of the largest inscribed circle (the Euclidean distance is
    between 1 / sqrt(2) and 1 times the city-block depth; any candidate keeps the measures exact, only the search
    is narrowed)."""
    depth = np.zeros(region.shape, np.int32)
    current = np.pad(region, 1)
    level = 0
    while current.any():
        level += 1
        depth += current[1:-1, 1:-1]
        eroded = current.copy()
        eroded[1:-1, 1:-1] &= current[:-2, 1:-1] & current[2:, 1:-1] & current[1:-1, :-2] & current[1:-1, 2:]
        eroded[0], eroded[-1], eroded[:, 0], eroded[:, -1] = False, False, False, False
        current = eroded
    return depth >= max(1, int(0.7 * depth.max()) - 1)


def _largestInscribedDiameter(region: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> float:
    """Diameter (pixels) of the largest circle inside the contour found at a region pixel centre, then refined at
    points closer to that centre than its radius (still inside the contour)."""
    regionJ, regionI = np.nonzero(_deepestPixels(region))
    candidates = np.column_stack((regionI, regionJ)).astype(float)
    distances = _pointSegmentDistances(candidates, starts, ends)
    best = int(np.argmax(distances))
    centre, radius = candidates[best], float(distances[best])
    anchorCentre, anchorRadius = centre.copy(), radius
    for stepPixels in (0.25, 0.0625, 0.015625):
        offsets = np.stack(np.meshgrid(np.arange(-4, 5), np.arange(-4, 5)), axis=-1).reshape(-1, 2) * stepPixels
        points = centre + offsets
        points = points[np.linalg.norm(points - anchorCentre, axis=1) < anchorRadius]  # inside the first circle
        if not len(points):
            break
        distances = _pointSegmentDistances(points, starts, ends)
        best = int(np.argmax(distances))
        if distances[best] > radius:
            centre, radius = points[best], float(distances[best])
    return 2.0 * radius


def polygonMeasures(starts: np.ndarray, ends: np.ndarray, region: np.ndarray) -> tuple[float, float, float]:
    """(area, min diameter, max diameter) in pixels of the oriented contour segments of a region."""
    if not len(starts):
        return np.nan, np.nan, np.nan
    area = 0.5 * float(np.sum(starts[:, 0] * ends[:, 1] - ends[:, 0] * starts[:, 1]))
    if area <= 0:
        return np.nan, np.nan, np.nan
    vertices = np.unique(np.round(starts, 9), axis=0)
    maxDiameter = 0.0
    for first in range(0, len(vertices), 1024):
        gaps = vertices[first:first + 1024, None, :] - vertices[None]
        maxDiameter = max(maxDiameter, float(np.sqrt(np.max(np.sum(gaps * gaps, axis=-1)))))
    return area, _largestInscribedDiameter(region, starts, ends), maxDiameter


def lumenMeasures(fields: np.ndarray, threshold: float, stepMm: float) -> LumenMeasures:
    """LumenMeasures of a stack of planes (planes, rows, columns): the region at each plane's centre whose field is
    at or above threshold (see the module notes), in mm."""
    fields = np.asarray(fields, dtype=float)
    regions = centreRegions(np.nan_to_num(fields, nan=-np.inf) >= threshold)
    planes = len(fields)
    values = np.full((planes, 3), np.nan)
    touches = np.zeros(planes, bool)
    for plane in np.flatnonzero(regions.any(axis=(1, 2))):
        region = regions[plane]
        touches[plane] = bool(region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any())
        starts, ends = contourSegments(fields[plane], region, threshold)
        values[plane] = polygonMeasures(starts, ends, region)
    area = values[:, 0] * stepMm * stepMm
    return LumenMeasures(areaMm2=area, minDiameterMm=values[:, 1] * stepMm, maxDiameterMm=values[:, 2] * stepMm,
                         equivalentDiameterMm=2.0 * np.sqrt(area / np.pi), touchesBorder=touches, regions=regions)
