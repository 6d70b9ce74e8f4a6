"""How much of the surface a flattening shows (its coverage), and which part it leaves out.

Coverage = the surface area the covered pixels stand for / the surface's area. A pixel stands for the area of
its footprint on the surface: |dP/dx x dP/dy| step^2, P the pixel's 3D point (the mapping), its derivatives
finite differences over the neighbouring covered pixels (central where both are covered, one-sided at an edge).
Not the count of covered pixels x step^2: the flattening keeps lengths along its lines and along C'_u0, not
across the lines away from C_u0, where neighbouring planes' cuts lie closer or further apart than a pixel
(the tilted planes of a poor orientation cross a strip of the surface at a slant: few pixels, much area each,
or the reverse). Where a pixel has no covered neighbour across the lines, its width is taken as one step (exact
on C'_u0).

What is left out is found on a coarse (u, t) grid of the surface: on each iso-curve u, the part between the
cuts of the first and last planes that reach it is covered; the rest lies toward the first or last boundary
curve (t start, t end), and an iso-curve no plane reaches lies toward the u = 0 or u = 1 end of the boundary
curves. Each is given by patch (between which boundary curves) as a fraction of the surface's area.
numpy, the pixels' areas compiled where numba is installed and on (compute.Backend); no MRML.
"""

from __future__ import annotations

import logging

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.compute.Threads import forRowBlocks

LOW_COVERAGE = 0.90  # below it, a warning
LEFT_OUT_REPORTED = 0.005  # parts leaving out less than this fraction of the surface are not listed


def _crossNorm(a, b) -> np.ndarray:
    """|a x b| over the last axis (np.cross's arithmetic, without its copies and moves of axes)."""
    x = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    y = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    z = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return np.sqrt(x * x + y * y + z * z)


def _norm(a) -> np.ndarray:
    """|a| over the last axis (np.linalg.norm's sum of squares, in its order)."""
    return np.sqrt(a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1] + a[..., 2] * a[..., 2])


def _differences(mapping: np.ndarray, axis: int) -> np.ndarray:
    """(rows, columns, 3): dP along axis a pixel, central where both neighbours are covered, one-sided where one
    is; NaN where neither (mapping NaN where uncovered). Whole-array passes on views of the steps between
    neighbours (no masked gathers and scatters: they took most of a refined section's coverage time)."""
    along = np.moveaxis(mapping, axis, 0)  # views: the differences along the first axis
    result = np.empty(along.shape)
    if along.shape[0] < 2:
        result[...] = np.nan
        return np.moveaxis(result, 0, axis)
    step = along[1:] - along[:-1]
    result[0], result[-1] = step[0], step[-1]  # one-sided (NaN where the step is)
    forward, backward = step[1:], step[:-1]  # of the pixels between
    hasForward = np.isfinite(forward[..., :1])
    central = forward + backward
    central *= 0.5
    np.copyto(result[1:-1], np.where(hasForward, forward, backward))
    np.copyto(result[1:-1], central, where=hasForward & np.isfinite(backward[..., :1]))
    return np.moveaxis(result, 0, axis)


def pixelAreasMm2(mapping: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """(rows, columns): each covered pixel's area on the surface, |dP/dx x dP/dy| step^2; 0 where uncovered.
    Compiled where numba is installed and on (DistortionKernels.pixelAreaRows: the same bits)."""
    kernels = Backend.distortionKernels()
    if kernels is not None and mapping.ndim == 3 and mapping.shape[-1] == 3:
        mapping = np.ascontiguousarray(mapping, dtype=float)
        covered = np.ascontiguousarray(covered, dtype=bool)
        areas = np.empty(covered.shape)
        forRowBlocks(lambda first, end: kernels.pixelAreaRows(mapping, covered, float(stepMm), first, end, areas),
                     *covered.shape)
        return areas
    alongX, alongY = _differences(mapping, 1), _differences(mapping, 0)
    area = _crossNorm(alongX, alongY)
    noX, noY = ~np.isfinite(alongX[..., 0]), ~np.isfinite(alongY[..., 0])
    np.copyto(area, _norm(alongY) * stepMm, where=noX & ~noY)  # finite where noY is False
    np.copyto(area, _norm(alongX) * stepMm, where=noY & ~noX)
    area[noX & noY] = stepMm * stepMm
    area[~covered] = 0.0
    return area


def coveredAreaMm2(flattened) -> float:
    return float(pixelAreasMm2(flattened.mapping_RAS, flattened.covered, flattened.stepMm).sum())


def surfaceAreaMm2(surface, uCount: int = 33, tCount: int = 65) -> float:
    """The surface's area on a (u, t) grid of uCount x tCount points (every patch boundary on it)."""
    points, _ = _parameterGrid(surface, np.linspace(0.0, 1.0, uCount), tCount)
    return float(_cellAreas(points).sum())


def coverage(flattened, surfaceArea: float) -> float:
    return coveredAreaMm2(flattened) / surfaceArea if surfaceArea > 0 else 0.0


def _parameterGrid(surface, u, tCount: int):
    """(points (U, T, 3), t (T,)): the surface on iso-curves u at tCount t spread over the patches, with the knots."""
    knots = surface.knotsMm
    t = np.unique(np.concatenate((np.linspace(0.0, knots[-1], tCount), knots)))
    curves = surface.isoCurves(u)
    return curves.evaluate(np.arange(len(u))[:, None], t[None, :]), t


def _cellAreas(points: np.ndarray) -> np.ndarray:
    a, b, c, d = points[:-1, :-1], points[:-1, 1:], points[1:, 1:], points[1:, :-1]
    return 0.5 * (_crossNorm(b - a, c - a) + _crossNorm(c - a, d - a))


def _coveredT(flattened, rows, points, t) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) t covered on each iso-curve flattened.u[rows] (NaN where no plane reaches it): the t of the
    grid points nearest the cuts of the first and last planes that reach it (all rows at once)."""
    low, high = np.full(len(rows), np.nan), np.full(len(rows), np.nan)
    cuts = flattened.cut_RAS[:, rows]  # (planes, rows, 3)
    reached = np.isfinite(cuts[..., 0])
    some = np.flatnonzero(reached.any(axis=0))
    if not len(some):
        return low, high
    first = np.argmax(reached[:, some], axis=0)
    last = len(reached) - 1 - np.argmax(reached[::-1, some], axis=0)
    ends = np.stack((cuts[first, some], cuts[last, some]), axis=1)  # (rows reached, 2, 3)
    nearest = np.argmin(np.linalg.norm(points[some][:, None, :, :] - ends[:, :, None, :], axis=-1), axis=2)
    low[some], high[some] = t[nearest.min(axis=1)], t[nearest.max(axis=1)]
    return low, high


# Long: one pass over the grid's cells, each sorted into its patch and side; split, it would pass them around.
def leftOut(flattened, surface, rowCount: int = 33, tCount: int = 129) -> list[dict]:
    """The parts of the surface the flattening leaves out, largest first: [{"between": [curve, curve],
    "side": "toward u=0" | "toward u=1" | "toward t start" | "toward t end", "fraction": of the surface's
    area}], those over LEFT_OUT_REPORTED."""
    rows = np.unique(np.rint(np.linspace(0, len(flattened.u) - 1, rowCount)).astype(int))
    u = flattened.u[rows]
    points, t = _parameterGrid(surface, u, tCount)
    low, high = _coveredT(flattened, rows, points, t)
    areas = _cellAreas(points)  # (rows - 1, T - 1)
    total = areas.sum()
    if total <= 0:
        return []
    u0 = flattened.u[flattened.referenceColumn]
    # a cell is covered where both its rows cover its middle t
    middleT = 0.5 * (t[:-1] + t[1:])
    cellLow = np.fmax(low[:-1], low[1:])[:, None]
    cellHigh = np.fmin(high[:-1], high[1:])[:, None]
    reached = np.isfinite(cellLow) & np.isfinite(cellHigh)
    middleU = (0.5 * (u[:-1] + u[1:]))[:, None]
    side = np.full(areas.shape, -1)
    side = np.where(~reached & (middleU < u0), 0, side)
    side = np.where(~reached & (middleU >= u0), 1, side)
    side = np.where(reached & (middleT[None, :] < cellLow), 2, side)
    side = np.where(reached & (middleT[None, :] > cellHigh), 3, side)
    patch = np.clip(np.searchsorted(surface.knotsMm, middleT, side="right") - 1, 0, surface.curveCount - 2)
    names = ("toward u=0", "toward u=1", "toward t start", "toward t end")
    parts = []
    for k in range(surface.curveCount - 1):
        for code, name in enumerate(names):
            fraction = float(areas[(side == code) & (patch[None, :] == k)].sum() / total)
            if fraction > LEFT_OUT_REPORTED:
                parts.append({"between": [surface.curves[k].name, surface.curves[k + 1].name], "side": name,
                              "fraction": fraction})
    return sorted(parts, key=lambda part: -part["fraction"])


def describeLeftOut(parts: list[dict], limit: int = 3) -> str:
    """'34% between curve A and curve B toward u=1, ...' (the largest limit parts)."""
    return ", ".join(f"{100 * part['fraction']:.0f}% between {part['between'][0]} and {part['between'][1]} "
                     f"{part['side']}" for part in parts[:limit])


def coverageWarning(value: float, parts: list[dict]) -> str | None:
    if value >= LOW_COVERAGE:
        return None
    text = f"the flattened image shows only {100 * value:.0f}% of the surface's area"
    if parts:
        text += f" (left out: {describeLeftOut(parts)})"
    return text + "; choose another plane orientation or reference curve position"


def reported(flattened, surface, surfaceArea: float, warnings: list, preview: bool = False):
    """(coverage, left-out parts, warnings and the low-coverage one, logged unless a preview): what a section's
    result reports. A preview leaves the left-out parts (3 to 10 ms) to the full section."""
    value = coverage(flattened, surfaceArea)
    parts = [] if preview else leftOut(flattened, surface)
    warning = coverageWarning(value, parts)
    if warning is None:
        return value, parts, warnings
    if not preview:  # not at every step of a drag
        logging.warning("Free-form section: %s", warning)
    return value, parts, [*warnings, warning]
