"""Step 5 where it is not the usual case: the iso-curves that some plane cuts several times (their heights
n . S do not increase along t, where the surface folds with respect to the planes). These are searched column
by column away from the reference curve: where a plane cuts an iso-curve several times, the cut closest to the
previous transversal curve's is kept (paper footnote 1), or, for the first plane (or where the previous one has
ended), the one closest to the neighbouring iso-curve's cut.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.geometry.flattening.CutSearch import CutSearch, guardedNewton


def snappedLevels(heights, levels):
    """levels, those within round-off of an iso-curve's end heights set to them: planes through the boundary
    curves' ends must not miss them."""
    tolerance = 1e-9 * max(1.0, float(np.abs(heights).max()))
    nearEnds = np.where(np.abs(levels - heights[0]) <= tolerance, heights[0], levels)
    return np.where(np.abs(nearEnds - heights[-1]) <= tolerance, heights[-1], nearEnds)


def interpolatedCuts(heights, tGrid, levels):
    """t of the cuts of an iso-curve whose heights on tGrid increase: one a plane, interpolated (NaN outside)."""
    return np.interp(snappedLevels(heights, levels), heights, tGrid, left=np.nan, right=np.nan)


def cutsOnFoldedColumn(heights, tGrid, levels, gridPoints, anchors):
    """t of the cuts of one iso-curve with each plane (planes in order), interpolated between the points of
    tGrid; among several crossings, the cut closest to the previous plane's, or to the neighbouring iso-curve's
    cut anchors[j] where there is none. gridPoints: the iso-curve's points on tGrid (B, 3)."""
    levels = snappedLevels(heights, levels)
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
    once = counts == 1
    result = np.full(len(levels), np.nan)
    result[once] = candidates[starts[:-1][once]]
    candidatePoints = pointsAt(candidates)
    chosenPoints = np.full((len(levels), 3), np.nan)
    chosenPoints[once] = candidatePoints[starts[:-1][once]]
    anchorPoints = pointsAt(anchors)
    for j in np.flatnonzero(counts > 1):  # planes in order: the choice looks at the cut of plane j - 1
        first, end = starts[j], starts[j + 1]
        anchor = chosenPoints[j - 1] if j > 0 and np.isfinite(result[j - 1]) else anchorPoints[j]
        choice = first if not np.all(np.isfinite(anchor)) else \
            first + int(np.argmin(np.linalg.norm(candidatePoints[first:end] - anchor, axis=-1)))
        result[j], chosenPoints[j] = candidates[choice], candidatePoints[choice]
    return result


def cutsWithFoldedColumns(search: CutSearch, curves, cuts, increasing, levels, referenceColumn, tolerance):
    """cuts (J, A: t, NaN where none) with those of the folded iso-curves (not increasing) found, column by
    column away from the reference curve, then refined by guardedNewton; a transversal curve that ended stays
    ended. The other columns' cuts are already refined; where a folded column needs its neighbour's cuts as
    anchors, it gets them unrefined (interpolated on tGrid). Returns (cuts, patches)."""
    tGrid = search.tGrid
    columnCount = cuts.shape[1]

    def unrefined(a):
        if a == referenceColumn or not increasing[a]:
            return cuts[:, a]
        return np.where(np.isfinite(cuts[:, a]), interpolatedCuts(search.heightsOnGrid([a])[0], tGrid, levels),
                        np.nan)

    for direction in (1, -1):
        a = referenceColumn + direction
        while 0 <= a < columnCount:
            ended = ~np.isfinite(cuts[:, a - direction])
            if not increasing[a]:
                cuts[:, a] = cutsOnFoldedColumn(search.heightsOnGrid([a])[0], tGrid, levels,
                                                curves.evaluate(a, tGrid), unrefined(a - direction))
            cuts[ended, a] = np.nan
            a += direction
    patches = search.patchOf(np.where(np.isfinite(cuts), cuts, 0.0))
    rows, columns = np.nonzero(np.isfinite(cuts) & ~increasing[None, :])
    if len(rows):
        cuts[rows, columns], patches[rows, columns] = _refinedOnTheirIntervals(search, cuts[rows, columns], rows,
                                                                               columns, levels, tolerance)
    return cuts, patches


def _refinedOnTheirIntervals(search: CutSearch, t, rows, columns, levels, tolerance: float):
    """(guardedNewton's cuts, their patches): the cuts t of planes rows and iso-curves columns, each kept in its
    interval of tGrid and evaluated on that interval's patch."""
    tGrid, level = search.tGrid, levels[rows]
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    patch = search.intervalPatch[interval]
    unique, which = np.unique(columns, return_inverse=True)
    gridHeights = search.heightsOnGrid(unique)
    lowSign = np.sign(gridHeights[which, interval] - level)
    bracketed = lowSign * np.sign(gridHeights[which, interval + 1] - level) < 0
    refined = guardedNewton(lambda indices, at: search.heightAndSlope(columns[indices], patch[indices], at),
                            t, level, low, high, lowSign, bracketed, tolerance, 40)
    return refined, patch
