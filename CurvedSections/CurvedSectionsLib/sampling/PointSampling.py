"""Sampling a volume array at arbitrary points: voxel coordinates (sampleArray) or world points with the
world-to-voxel matrix (sampleArrayWorld). No MRML.

Both run the compiled kernels where they apply and are on (CompiledPlan, Backend), else the numpy chunks
(Interpolation), in chunks on the sampling threads (in the calling thread alone on a side thread:
Threads.onSideThread); cubic sampling of 8 and 16 bit volumes goes through VTK (VtkCubic).
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.compute.Threads import onSideThread, runChunks, threadCount
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.sampling import Interpolation
from CurvedSectionsLib.sampling.Interpolation import (SamplingPlan, applyHomogeneous, chunkWorkspace,
                                                     outsideEverywhere, samplingPlan)
from CurvedSectionsLib.sampling.VtkCubic import FAR_OUTSIDE, useVtkCubic, vtkCubic

# sampleArrayWorld splits its points into this many tiles a thread (of at least CHUNK_POINTS points each).
TILES_PER_THREAD = 2
# sampleArrayWorld walks a grid whose columns run closer in memory than its rows in strips this many columns wide.
STRIP_COLUMNS = 16


def sampleArray(array_KJI: np.ndarray, points_IJK: np.ndarray, interpolation: str = "linear",
                fillValue: float = 0.0, outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """Samples array_KJI at points_IJK (..., 3).

    Returns (values with shape points_IJK.shape[:-1], inside mask of the same shape). Values of
    points outside the volume are fillValue. With outputDtype None the array's own type is kept
    (meant for nearest sampling of label maps).
    """
    plan = samplingPlan(array_KJI, interpolation, fillValue, outputDtype)
    points_IJK = np.asarray(points_IJK, dtype=float)
    if points_IJK.shape[-1:] != (3,):
        raise CurvedSectionsError(f"expected points of shape (..., 3), got {points_IJK.shape}")
    if plan is None:
        return outsideEverywhere(points_IJK.shape[:-1], fillValue, outputDtype, array_KJI.dtype)
    return sampleWithPlan(plan, array_KJI, points_IJK)


def sampleWithPlan(plan: SamplingPlan, array_KJI: np.ndarray, points_IJK: np.ndarray):
    """sampleArray with its plan made: points_IJK a float array (..., 3)."""
    outShape = points_IJK.shape[:-1]
    flatPoints = points_IJK.reshape(-1, 3)
    if useVtkCubic(plan, array_KJI, len(flatPoints)):
        width = min(len(flatPoints), 1024)  # a 2D output, which VTK splits between its threads
        height = -(-len(flatPoints) // width)
        grid = np.full((height * width, 3), FAR_OUTSIDE)
        grid[:len(flatPoints)] = flatPoints
        grid = grid.reshape(height, width, 3)
        values, inside = vtkCubic(plan, array_KJI, (height, width), lambda axis: grid[..., axis])
        return (values.reshape(-1)[:len(flatPoints)].reshape(outShape),
                inside.reshape(-1)[:len(flatPoints)].reshape(outShape))
    values = np.empty(len(flatPoints), plan.outputDtype)
    inside = np.empty(len(flatPoints), bool)
    chunkPoints = Interpolation.CHUNK_POINTS
    if plan.compiled is not None:
        flatPoints = np.ascontiguousarray(flatPoints)

    def work(start):
        stop = min(start + chunkPoints, len(flatPoints))
        if plan.compiled is not None:
            plan.compiled.samplePoints(flatPoints, start, stop, values, inside)
            return
        workspace = chunkWorkspace()
        coordinates = [workspace.get(f"coordinate{axis}", np.float64, stop - start) for axis in range(3)]
        for axis in range(3):
            np.copyto(coordinates[axis], flatPoints[start:stop, axis])
        plan.kernel(plan, workspace, coordinates, values[start:stop], inside[start:stop])

    runChunks(work, range(0, len(flatPoints), chunkPoints))
    return values.reshape(outShape), inside.reshape(outShape)


def sampleArrayWorld(array_KJI: np.ndarray, points_World: np.ndarray, worldToIjk: np.ndarray,
                     interpolation: str = "linear", fillValue: float = 0.0,
                     outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray(array_KJI, applyHomogeneous(worldToIjk, points_World), ...) for world points (..., 3) and the
    4x4 affine matrix from world to voxel (i, j, k) coordinates.

    Where the compiled kernels apply, they map each point themselves, so that no array of voxel coordinates is
    made (for the 263,000 points of a free-form section that took as long as the sampling), and they walk a
    (rows, columns) grid of points along its rows or in narrow strips of columns, whichever keeps neighbouring
    points closer in the volume's memory.
    """
    matrix = np.asarray(worldToIjk, dtype=float)
    if matrix.shape != (4, 4):
        raise CurvedSectionsError(f"expected a 4x4 world-to-voxel matrix, got {matrix.shape}")
    points_World = np.asarray(points_World, dtype=float)
    if points_World.shape[-1:] != (3,):
        raise CurvedSectionsError(f"expected points of shape (..., 3), got {points_World.shape}")
    plan = samplingPlan(array_KJI, interpolation, fillValue, outputDtype)
    outShape = points_World.shape[:-1]
    if plan is None:
        return outsideEverywhere(outShape, fillValue, outputDtype, array_KJI.dtype)
    if plan.compiled is None or plan.compiled.worldKernel is None or not points_World.size:
        with np.errstate(invalid="ignore"):  # infinite points
            return sampleWithPlan(plan, array_KJI, applyHomogeneous(matrix, points_World))
    columns = outShape[-1] if outShape else 1
    rows = points_World.size // 3 // columns
    flatPoints = np.ascontiguousarray(points_World.reshape(-1, 3))
    tiles, stripColumns = _worldTiles(flatPoints.reshape(rows, columns, 3), matrix, plan.strides)
    values = np.empty(rows * columns, plan.outputDtype)
    inside = np.empty(rows * columns, bool)
    matrix3x4 = np.ascontiguousarray(matrix[:3])
    runChunks(lambda tile: plan.compiled.sampleWorldTile(flatPoints, matrix3x4, columns, tile, stripColumns,
                                                          values, inside), tiles)
    return values.reshape(outShape), inside.reshape(outShape)


def _worldTiles(points_World: np.ndarray, worldToIjk: np.ndarray, strides_IJK) -> tuple[list, int]:
    """(tiles (first row, end row, first column, end column), strip width) of a (rows, columns, 3) grid.

    Few tiles of equal size: two a thread (of at least CHUNK_POINTS points), not one every CHUNK_POINTS points.
    The kernel walks a tile in blocks of its own, so larger tiles cost nothing, while each tile handed to a thread
    costs a hand-over, and tiles of unequal sizes left one thread working alone at the end (263,000 points: 11
    tiles, the last a third of the others; 10 to 15 % slower).
    """
    rows, columns = points_World.shape[:2]
    chunkPoints = Interpolation.CHUNK_POINTS
    threads = 1 if onSideThread() else threadCount()  # a side thread samples alone, in one tile
    tileCount = 1 if threads == 1 else max(1, min(TILES_PER_THREAD * threads, rows * columns // chunkPoints))
    if walkInStrips(points_World, worldToIjk, strides_IJK):
        # tiles of whole strips of columns, each walked in strips of STRIP_COLUMNS columns, row by row
        tiles = evenTiles(-(-columns // STRIP_COLUMNS), tileCount, lambda first, end: (
            0, rows, first * STRIP_COLUMNS, min(end * STRIP_COLUMNS, columns)))
        return tiles, STRIP_COLUMNS
    if columns <= chunkPoints:  # tiles of whole rows, walked row by row
        return evenTiles(rows, tileCount, lambda first, end: (first, end, 0, columns)), columns
    # tiles of pieces of one row
    return [(row, row + 1, column, min(column + chunkPoints, columns))
            for row in range(rows) for column in range(0, columns, chunkPoints)], chunkPoints


def evenTiles(count: int, tileCount: int, tile) -> list:
    """tile(first, end) for at most tileCount ranges of sizes differing by at most one, covering range(count)."""
    tileCount = max(1, min(tileCount, count))
    edges = [count * index // tileCount for index in range(tileCount + 1)]
    return [tile(first, end) for first, end in zip(edges[:-1], edges[1:]) if end > first]


def walkInStrips(points_World: np.ndarray, worldToIjk: np.ndarray, strides_IJK) -> bool:
    """Whether to walk a (rows, columns, 3) grid of points in narrow strips of columns rather than row by row:
    where its neighbouring points lie closer in the volume's memory down its columns than along its rows (the
    median over a sparse sample of points and their neighbours, in elements; NaN points left out). The rows of a
    flattened free-form image cross the slices: row by row, its sampling took 1.8 times as long."""
    rows, columns = points_World.shape[:2]
    if rows < 2 or columns < 2 * STRIP_COLUMNS:
        return False
    sampleRows = (np.arange(8) * (rows - 2) // 7)[:, np.newaxis]  # 8 x 8 points (some repeated on small grids)
    sampleColumns = np.arange(8) * (columns - 2) // 7
    start = points_World[sampleRows, sampleColumns]
    weights = np.abs(np.asarray(strides_IJK, dtype=float))
    with np.errstate(invalid="ignore"):  # NaN and infinite points
        along, down = [(np.abs((points_World[sampleRows + rowStep, sampleColumns + columnStep] - start)
                               @ worldToIjk[:3, :3].T) @ weights).ravel() for rowStep, columnStep in ((0, 1), (1, 0))]
    finite = np.isfinite(along) & np.isfinite(down)
    if not finite.any():
        return False
    along, down = np.sort(along[finite]), np.sort(down[finite])  # their medians, near enough
    return bool(down[len(down) // 2] < along[len(along) // 2])
