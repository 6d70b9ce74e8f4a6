"""Steps of the flattening as first written: the cut search column by column on CoonsSurface.evaluate, the grid
overlay mark by mark. The references the library's vectorized and compiled paths
(CurvedSectionsLib.geometry.flattening) are tested against; only the tests use them (test_FlatteningFastPath.py,
test_Flattening.py).
"""

import numpy as np

from CurvedSectionsLib.geometry.flattening.CutSearch import cutTolerance, guardedNewton, searchGrid
from CurvedSectionsLib.geometry.flattening.Flatten import GRID_LINE_LABEL, REFERENCE_CURVE_LABEL
from CurvedSectionsLib.geometry.flattening.FoldedCuts import snappedLevels


def cutsOnColumnReference(heights, tGrid, levels, select):
    """t of the crossings of one iso-curve C_u with each plane level, planes in order;
    select(j, candidates, chosenSoFar) chooses among several crossings."""
    levels = snappedLevels(heights, levels)
    if np.all(np.diff(heights) > 0):  # the common case: one crossing per plane, found by interpolation
        return np.interp(levels, heights, tGrid, left=np.nan, right=np.nan)
    result = np.full(len(levels), np.nan)
    offsets = heights[:, None] - levels[None, :]  # (B, J)
    crossing = (offsets[:-1] <= 0) & (offsets[1:] > 0) | (offsets[:-1] >= 0) & (offsets[1:] < 0)
    counts = crossing.sum(axis=0)
    for j in np.flatnonzero(counts > 0):  # planes in order: select may look at the cut of plane j - 1
        brackets = np.flatnonzero(crossing[:, j])
        fraction = offsets[brackets, j] / (offsets[brackets, j] - offsets[brackets + 1, j])
        candidates = tGrid[brackets] + fraction * (tGrid[brackets + 1] - tGrid[brackets])
        result[j] = candidates[0] if len(candidates) == 1 else candidates[select(j, candidates, result)]
    return result


def transversalCutsReference(surface, reference, normal, u, referenceColumn, tSpacingMm: float):
    """PlaneCuts.transversalCuts, iso-curve by iso-curve on CoonsSurface.evaluate."""
    tGrid = searchGrid(surface.knotsMm, tSpacingMm)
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
            column = cutsOnColumnReference(heights[:, a], tGrid, levels, nearestTo(a, neighbour))
            column[~np.isfinite(cuts[:, neighbour])] = np.nan  # a curve that ended stays ended
            cuts[:, a] = column
            a += direction
    return refineCutsReference(surface, u, cuts, levels, normal, tGrid, heights)


def refineCutsReference(surface, u, cuts, levels, normal, tGrid, heights, iterations: int = 40):
    """guardedNewton on n . S(u, t) = level (CoonsSurface.evaluate), each cut kept in the interval of tGrid where
    its crossing was found, so that every cut point lies on its plane."""
    valid = np.isfinite(cuts)
    rows, columns = np.nonzero(valid)
    t, uAll, level = cuts[valid], u[columns], levels[rows]
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    lowSign = np.sign(heights[interval, columns] - level)
    bracketed = lowSign * np.sign(heights[interval + 1, columns] - level) < 0

    def heightAndSlope(indices, at):
        return (surface.evaluate(uAll[indices], at) @ normal, surface.derivativeT(uAll[indices], at) @ normal)
    refined = cuts.copy()
    refined[valid] = guardedNewton(heightAndSlope, t, level, low, high, lowSign, bracketed, cutTolerance(levels),
                                   iterations)
    return refined


def gridOverlayReference(flattened, spacingMm: float = 10.0) -> np.ndarray:
    """Flatten.gridOverlay as first written, mark by mark."""
    rows, columns = flattened.shape
    labels = np.zeros((rows, columns), dtype=np.uint8)
    step = flattened.stepMm
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(flattened.reference.points_RAS, axis=0),
                                                             axis=1))))
    for mark in np.arange(0.0, arc[-1] + 1e-9, spacingMm):
        j = int(np.argmin(np.abs(arc - mark)))
        column = int(round((flattened.reference2D[j, 0] - flattened.originXMm) / step))
        if not 0 <= column < columns:
            continue
        extent = flattened.lineY[column][np.isfinite(flattened.lineY[column])]
        low = int(np.ceil((extent.min() - flattened.originYMm) / step - 1e-9))
        high = int(np.floor((extent.max() - flattened.originYMm) / step + 1e-9))
        labels[max(low, 0):min(high, rows - 1) + 1, column] = GRID_LINE_LABEL
    dense = flattened.reference2D
    columnsOnCurve = np.rint((dense[:, 0] - flattened.originXMm) / step).astype(int)
    rowsOnCurve = np.rint((dense[:, 1] - flattened.originYMm) / step).astype(int)
    keep = (columnsOnCurve >= 0) & (columnsOnCurve < columns) & (rowsOnCurve >= 0) & (rowsOnCurve < rows)
    labels[rowsOnCurve[keep], columnsOnCurve[keep]] = REFERENCE_CURVE_LABEL
    return labels
