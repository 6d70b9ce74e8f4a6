"""Step 5 of the flattening: the cut of each column's plane with every iso-curve C_u of the surface.

Where a plane family cuts an iso-curve once (its heights n . S increase along t, the usual case), the cuts of
all planes and curves are found together: np.interp on the heights at the search grid gives each cut's start,
Newton steps on its patch take it onto its plane (one, up to three where the iso-curve bends sharply), and the
few cuts these do not settle within their patch get guardedNewton's steps, from the interval of the grid where
the interpolation found them. The iso-curves some plane cuts several times are searched one by one
(FoldedCuts). Where numba is installed, the increasing iso-curves run FlatteningKernels.increasingColumnCuts
(the same steps, a few iso-curves at a time), on the flattening's threads.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.geometry.flattening import Blocks, Compiled
from CurvedSectionsLib.geometry.flattening.CutSearch import CutSearch, cutTolerance, refineFrom, searchGrid
from CurvedSectionsLib.geometry.flattening.FoldedCuts import cutsWithFoldedColumns


def transversalCuts(surface, reference, normal, u, referenceColumn, tSpacingMm: float, isoCurves=None):
    """t of the cut of plane j (through the point reference.points_RAS[j]) with iso-curve u[a], (J, A), NaN where
    the transversal curve has ended (beyond its first missing cut away from the reference column).
    isoCurves: surface.isoCurves(u), if already made."""
    curves = isoCurves if isoCurves is not None else surface.isoCurves(u)
    search, sigma, valid = searchCuts(surface, reference, normal, u, referenceColumn, tSpacingMm, curves)
    # a curve that ended stays ended, away from the reference curve
    valid[:, referenceColumn:] = np.logical_and.accumulate(valid[:, referenceColumn:], axis=1)
    valid[:, :referenceColumn + 1] = np.logical_and.accumulate(valid[:, referenceColumn::-1], axis=1)[:, ::-1]
    return np.where(valid, search.tOf(sigma), np.nan)


def searchCuts(surface, reference, normal, u, referenceColumn, tSpacingMm, curves):
    """(the search, cuts as sigma = patch + s (J, A), valid (J, A)): the cuts of the planes through the points
    reference.points_RAS (J) with the iso-curves u; where every iso-curve is cut once, the cuts beyond an ended
    transversal curve may be left valid (cutPoints ends the curve there)."""
    search = CutSearch(curves, normal, searchGrid(surface.knotsMm, tSpacingMm))
    levels = reference.points_RAS @ normal
    tolerance = cutTolerance(levels)
    planes, columnCount = len(levels), len(u)
    # Not filled: the search writes every column but those of folded iso-curves, whose cuts are made below.
    sigma = np.empty((planes, columnCount))
    valid = np.empty((planes, columnCount), dtype=bool)
    referencePatch, referenceS = curves.patchAndLocal(reference.t)
    sigma[:, referenceColumn] = referencePatch + referenceS
    valid[:, referenceColumn] = True
    increasing = np.ones(columnCount, dtype=bool)
    kernels = Compiled.flatteningKernels()
    # The compiled kernel finds which planes cut a curve by bisection: on levels in order (they are where the
    # planes cut across C_u0), as np.searchsorted does.
    if kernels is not None and bool(np.all(levels[1:] >= levels[:-1])):
        work = _compiledSearchBlock(kernels, search, levels, tolerance, referenceColumn, sigma, valid, increasing)
        blocks = Blocks.threadBlocks(columnCount, Blocks.SEARCH_BLOCKS_PER_THREAD)
    else:
        work = _numpySearchBlock(search, levels, tolerance, referenceColumn, sigma, valid, increasing)
        blocks = Blocks.blocks(columnCount, planes + len(search.tGrid))
    Blocks.runBlocks(work, blocks, columnCount * planes)
    if not increasing.all():
        cuts = np.where(valid, search.tOf(np.where(valid, sigma, 0.0)), np.nan)
        cuts[:, referenceColumn] = reference.t
        cuts, patches = cutsWithFoldedColumns(search, curves, cuts, increasing, levels, referenceColumn, tolerance)
        valid = np.isfinite(cuts)
        sigma = np.where(valid, search.sigmaOf(np.where(valid, cuts, 0.0), patches), 0.0)
        sigma[:, referenceColumn] = referencePatch + referenceS
    return search, sigma, valid


def _numpySearchBlock(search: CutSearch, levels, tolerance: float, referenceColumn: int, sigma, valid, increasing):
    """The work on a block of iso-curves (a slice of columns) of searchCuts' numpy path: the cuts of those
    whose heights increase, the others marked for FoldedCuts."""
    columnCount = sigma.shape[1]

    def searchBlock(block):
        columns = np.arange(columnCount)[block]
        columns = columns[columns != referenceColumn]
        heights = search.heightsOnGrid(columns)
        rising = np.all(heights[:, 1:] > heights[:, :-1], axis=1)
        increasing[columns[~rising]] = False
        valid[:, columns[~rising]] = False  # searched afterwards, column by column
        columns, heights = columns[rising], heights[rising]
        if len(columns):
            found, inside = cutsOfIncreasingColumns(search, columns, heights, levels, tolerance)
            sigma[:, columns], valid[:, columns] = found.T, inside.T
    return searchBlock


def _compiledSearchBlock(kernels, search: CutSearch, levels, tolerance: float, referenceColumn: int, sigma, valid,
                         increasing):
    """The work on a block of iso-curves of searchCuts through the compiled kernel (cutsOfIncreasingColumns'
    steps, the cuts its Newton steps do not settle refined by refineFrom, as there)."""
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
            t = refineFrom(search, columns, search.heightsOnGrid(unique), rows, levels[planes],
                           search.tOf(sigma[planes, columns]), tolerance)
            sigma[planes, columns] = search.sigmaOf(t, search.patchOf(t))
    return searchBlock


def cutsOfIncreasingColumns(search: CutSearch, columns, heights, levels, tolerance: float):
    """Cuts (n, J) of iso-curves columns (n) whose heights on tGrid increase (heights (n, B)), as sigma = patch
    + s, and where the planes cut them (n, J). Outside a curve's heights sigma is that of its nearer end."""
    lowPlane, highPlane, nearEnds = _planesCutting(heights, levels)
    starts = np.empty((len(columns), len(levels)))
    for row in range(len(columns)):  # np.interp in sigma, linear in t between the points of tGrid
        starts[row] = np.interp(levels, heights[row], search.sigmaGrid)
    patch, s = search.patchAndLocal(starts)
    coefficients = search.coefficientsAt(columns[:, None], patch)
    stepped, rejected = _newtonStepOnPatch(coefficients, s, levels, tolerance)
    stepped += patch
    plane = np.arange(len(levels))
    inside = (plane >= lowPlane[:, None]) & (plane < highPlane[:, None])
    np.copyto(stepped, starts, where=~inside)
    rejected &= inside
    _snapOntoEnds(stepped, rejected, heights, levels, lowPlane, highPlane, nearEnds, search.patchCount)
    again = _twoMoreNewtonSteps(stepped, patch, coefficients, levels, np.flatnonzero(rejected), tolerance)
    if len(again):  # the rest with guardedNewton's guards, from the interpolated starts
        rows = again // len(levels)
        t = refineFrom(search, columns[rows], heights, rows, levels[again % len(levels)],
                       search.tOf(starts.ravel()[again]), tolerance)
        stepped.ravel()[again] = search.sigmaOf(t, search.patchOf(t))
    return stepped, inside


def _planesCutting(heights, levels):
    """The planes that cut each increasing iso-curve, [lowPlane, highPlane), and nearEnds: planes within it of
    a curve's end heights cut it there (at t = 0 and tMax exactly)."""
    first, last = heights[:, 0], heights[:, -1]
    nearEnds = 1e-9 * np.maximum(1.0, np.maximum(np.abs(first), np.abs(last)))
    lowPlane = np.searchsorted(levels, first - nearEnds, side="left")
    highPlane = np.searchsorted(levels, last + nearEnds, side="right")
    return lowPlane, highPlane, nearEnds


def _horner(coefficients, s):
    c0, c1, c2, c3 = coefficients
    return ((c3 * s + c2) * s + c1) * s + c0


def _slope(coefficients, s):
    _, c1, c2, c3 = coefficients
    return (3.0 * c3 * s + 2.0 * c2) * s + c1


def _newtonStepOnPatch(coefficients, s, levels, tolerance: float):
    """One Newton step from s on each start's patch: (s stepped, or kept where already on its plane; whether the
    step was rejected: it neither lands on its plane nor stays within the patch)."""
    residual = _horner(coefficients, s) - levels
    with np.errstate(divide="ignore", invalid="ignore"):
        stepped = s - residual / _slope(coefficients, s)
    converged = np.abs(residual) < tolerance  # no step then, as in guardedNewton
    settled = (np.abs(_horner(coefficients, stepped) - levels) < tolerance) & (np.abs(stepped - 0.5) <= 0.5)
    stepped[converged] = s[converged]
    return stepped, ~(converged | settled)


def _snapOntoEnds(stepped, rejected, heights, levels, lowPlane, highPlane, nearEnds, patchCount: int) -> None:
    """In place: the planes within nearEnds of an iso-curve's end heights cut it at t = 0 and tMax exactly."""
    first, last = heights[:, 0], heights[:, -1]
    planes = len(levels)
    nearFirst = np.abs(levels[np.minimum(lowPlane, planes - 1)] - first) <= nearEnds
    nearLast = np.abs(levels[np.maximum(highPlane - 1, 0)] - last) <= nearEnds
    for column in np.flatnonzero((lowPlane < highPlane) & (nearFirst | nearLast)):
        cut = slice(lowPlane[column], highPlane[column])
        onFirst = np.abs(levels[cut] - first[column]) <= nearEnds[column]
        onLast = np.abs(np.where(onFirst, first[column], levels[cut]) - last[column]) <= nearEnds[column]
        stepped[column, cut][onFirst] = 0.0
        stepped[column, cut][onLast] = float(patchCount)
        rejected[column, cut][onFirst | onLast] = False


def _twoMoreNewtonSteps(stepped, patch, coefficients, levels, again, tolerance: float):
    """In place: two more Newton steps on their patch for the flat indices again of the cuts one step did not
    settle (strongly curved iso-curves); returns the flat indices of those still not settled."""
    part = stepped.ravel()[again] - patch.ravel()[again]
    coefficients = [c.ravel()[again] for c in coefficients]
    level = levels[again % len(levels)]
    for _ in range(2):
        if not len(again):
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            part = part - (_horner(coefficients, part) - level) / _slope(coefficients, part)
        done = (np.abs(_horner(coefficients, part) - level) < tolerance) & (np.abs(part - 0.5) <= 0.5)
        stepped.ravel()[again[done]] = patch.ravel()[again[done]] + part[done]
        again, part, level = again[~done], part[~done], level[~done]
        coefficients = [c[~done] for c in coefficients]
    return again
