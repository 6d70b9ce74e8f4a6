"""Steps 5 and 6 of the flattening: the cut points of each column's plane, ordered by u, form its transversal
curve C_h (which ends at its first missing cut away from C_u0); C_h becomes a straight line of the image (its
column), keeping the distances between consecutive cut points, through the line's point on C'_u0.

Where numba is installed, FlatteningKernels.cutPointsRows computes the points, the distances and the lines' y
plane by plane (and each line's first and last sample, which spare Raster a pass over the lines).
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.geometry.flattening import Blocks, Compiled


def cutPoints(curves, search, sigma, valid, reference, referenceColumn: int, lineStartsY,
              rowsAlongIncreasingU: bool = True):
    """The transversal curves' points and their y along the lines, from the cuts as PlaneCuts.searchCuts gives
    them (reference: the planes' points on C_u0, J of them; lineStartsY (J,): the y of the lines there).

    Returns (cut_RAS (J, A, 3): S(u[a], t of the cut) on the patch the search found, NaN where a curve has
    ended (at its first missing cut away from C_u0), the points of reference themselves on C_u0; lineY (J, A):
    lineStartsY[j] plus, or minus where not rowsAlongIncreasingU, the signed arc length along each transversal
    curve's polyline from C_u0 toward increasing u, NaN where it has ended; ends (J, 2): the first and last
    sample of each line not NaN, from the compiled kernel, None on the numpy path).
    """
    kernels = Compiled.flatteningKernels()
    if kernels is not None:
        return _compiledCutPoints(kernels, curves, sigma, valid, reference, referenceColumn, lineStartsY,
                                  rowsAlongIncreasingU)
    planes, columnCount = sigma.shape
    cut_RAS = np.empty((planes, columnCount, 3))
    distances = np.empty((planes, columnCount))
    for rows in Blocks.blocks(planes, 8 * columnCount):  # bound by memory traffic: a second thread does not help
        cut_RAS[rows], distances[rows] = _pointsAndDistances(curves, search, sigma[rows], valid[rows],
                                                             reference.points_RAS[rows], referenceColumn)
    lineStartsY = np.asarray(lineStartsY, dtype=float)[:, None]
    lineY = lineStartsY + distances if rowsAlongIncreasingU else lineStartsY - distances
    return cut_RAS, lineY, None


def _pointsAndDistances(curves, search, sigma, valid, referencePoints_RAS, referenceColumn: int):
    """(cut points (R, A, 3), distances along their transversal curves from C_u0 (R, A)) of R planes."""
    patch, s = search.patchAndLocal(np.where(valid, sigma, 0.0))
    points = curves.evaluateLocal(np.arange(sigma.shape[1])[None, :], patch, s)
    missing = ~valid
    if missing.any():
        points[missing] = np.nan  # no point where there is no cut
    points[:, referenceColumn] = referencePoints_RAS
    steps = np.diff(points, axis=1)
    chords = np.sqrt(np.einsum("rak,rak->ra", steps, steps))  # np.linalg.norm(steps, axis=-1), 3 times faster
    distances = np.empty(sigma.shape)
    distances[:, referenceColumn] = 0.0
    distances[:, referenceColumn + 1:] = np.cumsum(chords[:, referenceColumn:], axis=1)
    distances[:, :referenceColumn] = -np.cumsum(chords[:, :referenceColumn][:, ::-1], axis=1)[:, ::-1]
    ended = np.isnan(distances)
    if ended.any():
        points[ended] = np.nan  # beyond a missing cut, away from C_u0: the curve has ended
    return points, distances


def _compiledCutPoints(kernels, curves, sigma, valid, reference, referenceColumn: int, lineStartsY,
                       rowsAlongIncreasingU: bool):
    """cutPoints through FlatteningKernels.cutPointsRows, a few blocks of planes a thread."""
    planes, columnCount = sigma.shape
    cut_RAS = np.empty((planes, columnCount, 3))
    lineY = np.empty((planes, columnCount))
    ends = np.empty((planes, 2), dtype=np.int64)
    arguments = (np.ascontiguousarray(curves.coefficients, dtype=float), np.ascontiguousarray(sigma),
                 np.ascontiguousarray(valid), np.ascontiguousarray(reference.points_RAS, dtype=float),
                 referenceColumn, np.ascontiguousarray(lineStartsY, dtype=float), not rowsAlongIncreasingU)

    def compiledBlock(rows):
        kernels.cutPointsRows(*arguments, rows.start, rows.stop, cut_RAS, lineY, np.empty(max(columnCount - 1, 1)),
                              ends)
    Blocks.runBlocks(compiledBlock, Blocks.threadBlocks(planes, Blocks.SEARCH_BLOCKS_PER_THREAD),
                     planes * columnCount)
    return cut_RAS, lineY, ends
