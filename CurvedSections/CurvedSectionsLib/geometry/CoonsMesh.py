"""What is measured on a Coons surface's grid: its area and its folds (touching curves, neighbouring quads facing
opposite ways). numpy, the fold count compiled where numba is installed and on (SurfaceKernels, compute.Backend).
No MRML."""

from __future__ import annotations

import threading

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.compute.Threads import forRowBlocks


def gridAreaMm2(points: np.ndarray) -> float:
    """Area of the triangulated grid (two triangles per quad). Compiled where numba is installed and on
    (DistortionKernels.gridQuadAreaRows: the same quad areas, summed by numpy alike)."""
    kernels = Backend.distortionKernels()
    if kernels is not None and points.ndim == 3 and points.shape[0] > 1 and points.shape[1] > 1:
        points = np.ascontiguousarray(points, dtype=float)
        areas = np.empty((points.shape[0] - 1, points.shape[1] - 1))
        forRowBlocks(lambda first, end: kernels.gridQuadAreaRows(points, first, end, areas), *areas.shape)
        return float(areas.sum())
    a, b = points[:-1, :-1], points[:-1, 1:]
    c, d = points[1:, 1:], points[1:, :-1]
    return float(0.5 * (np.linalg.norm(np.cross(b - a, c - a), axis=-1)
                        + np.linalg.norm(np.cross(c - a, d - a), axis=-1)).sum())


def foldWarnings(surface, grid) -> list[str]:
    """Signs that a CoonsSurface folds over itself on its CoonsGrid: touching curves, or neighbouring quads facing
    opposite ways.

    Neighbours, not the patch's mean normal: a surface that bends round (along an aortic arch and on down)
    faces every way without folding, its normals turning a little from one quad to the next.
    """
    warnings = []
    for k, gap in enumerate(surface.minimumGapsMm):
        if gap < 0.5 * grid.stepMm:
            warnings.append(f"{surface.curves[k].name} and {surface.curves[k + 1].name} cross or touch "
                            f"(closest {gap:.2f} mm): the surface folds there")
    for k, count in enumerate(turnedQuadCounts(grid.points_RAS, grid.curveRows)):
        if count:
            quads = (grid.curveRows[k + 1] - grid.curveRows[k]) * (grid.shape[1] - 1)
            warnings.append(f"the patch between {surface.curves[k].name} and {surface.curves[k + 1].name} folds "
                            f"over itself ({count} of {quads} quads face away from a neighbour)")
    return warnings


def turnedQuadCounts(points_RAS: np.ndarray, curveRows: np.ndarray) -> list[int]:
    """Per patch (its quads between rows curveRows[k] and curveRows[k + 1] of the grid points_RAS), the number of
    quads over 90 degrees from a neighbour in the patch (before or after in their row, above or below): the dot
    product of their unit normals (P[r, c+1] - P[r, c]) x (P[r+1, c] - P[r, c]) is negative (never for the NaN
    normal of a degenerate quad). Compiled where numba is installed and on (SurfaceKernels: the same counts; the
    kernels decide pairs within 1e-12 of perpendicular as the numpy path's unit normals do)."""
    points_RAS = np.ascontiguousarray(points_RAS, dtype=float)
    kernels = Backend.surfaceKernels()
    if kernels is None or points_RAS.shape[1] < 2:
        return _turnedQuadCountsNumpy(points_RAS, curveRows)
    rows, columns = points_RAS.shape[:2]
    curveRows = [int(row) for row in curveRows]
    counts = [0] * (len(curveRows) - 1)

    def work(first, end):  # quad rows first..end, in one or more patches
        for k in range(len(counts)):
            patchFirst, patchEnd = curveRows[k], curveRows[k + 1]
            if max(first, patchFirst) < min(end, patchEnd):
                count = kernels.turnedQuadCounts(points_RAS, patchFirst, patchEnd, max(first, patchFirst),
                                                 min(end, patchEnd))
                with lock:
                    counts[k] += count

    lock = threading.Lock()
    # On the logic's mesh thread, forRowBlocks runs the blocks there (Threads.onSideThread): handed to the sampling
    # threads' pool, they waited behind the flattening's blocks and took 20 to 40 % more CPU time in all (513 x 513).
    forRowBlocks(work, rows - 1, columns - 1)
    return counts


def _turnedQuadCountsNumpy(points_RAS: np.ndarray, curveRows: np.ndarray) -> list[int]:
    """turnedQuadCounts in numpy, patch by patch: the quads' unit normals, the signs of their neighbours' dot
    products."""
    counts = []
    for k in range(len(curveRows) - 1):
        first, end = int(curveRows[k]), int(curveRows[k + 1])
        patch = points_RAS[first:end + 1]
        normals = np.cross(patch[:-1, 1:] - patch[:-1, :-1], patch[1:, :-1] - patch[:-1, :-1])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            normals /= np.linalg.norm(normals, axis=-1, keepdims=True)  # NaN for degenerate quads: never opposite
            acrossU = np.sum(normals[:, 1:] * normals[:, :-1], axis=-1) < 0
            acrossV = np.sum(normals[1:] * normals[:-1], axis=-1) < 0
        turned = np.zeros(normals.shape[:2], dtype=bool)  # quads over 90 degrees from a neighbour
        turned[:, 1:] |= acrossU
        turned[:, :-1] |= acrossU
        turned[1:] |= acrossV
        turned[:-1] |= acrossV
        counts.append(int(turned.sum()))
    return counts
