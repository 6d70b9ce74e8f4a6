"""Sampling a ruled surface's grid, whose rows are translates of its directrix, without making its points.
No MRML."""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.compute.Threads import runChunks
from CurvedSectionsLib.sampling import Interpolation
from CurvedSectionsLib.sampling.Interpolation import SamplingPlan, chunkWorkspace, outsideEverywhere, samplingPlan
from CurvedSectionsLib.sampling.VtkCubic import useVtkCubic, vtkCubic


def sampleRuledGrid(array_KJI: np.ndarray, columnOrigins_IJK: np.ndarray, rowStep_IJK: np.ndarray, rowCount: int,
                    interpolation: str = "linear", fillValue: float = 0.0, outputDtype=np.float32,
                    valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray at the grid points_IJK[r, c] = columnOrigins_IJK[c] + r * rowStep_IJK, without
    making that (rows, columns, 3) array: the grid of a ruled surface, whose rows are translates of
    its directrix.

    Returns (values, inside), both (rowCount, columns). Where valid (rows, columns) is False, the
    pixel gets the fill value and is not inside (pixels off the surface); the compiled kernels do not
    sample such pixels at all (the other paths sample them, then mask them: the same results).
    """
    columnOrigins_IJK = np.asarray(columnOrigins_IJK, dtype=float).reshape(-1, 3)
    rowStep_IJK = np.asarray(rowStep_IJK, dtype=float).reshape(3)
    rowCount = int(rowCount)
    columns = len(columnOrigins_IJK)
    plan = samplingPlan(array_KJI, interpolation, fillValue, outputDtype)
    if plan is None:
        return outsideEverywhere((rowCount, columns), fillValue, outputDtype, array_KJI.dtype)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.all():
            valid = None
    # Only the compiled kernels skip invalid pixels; C-contiguous so that they index it as a plain 2D array.
    compiledValid = (np.ascontiguousarray(valid) if valid is not None and plan.compiled is not None
                     and valid.shape == (rowCount, columns) else None)
    if useVtkCubic(plan, array_KJI, rowCount * columns):
        rows = np.arange(rowCount, dtype=float)[:, np.newaxis]
        values, inside = vtkCubic(plan, array_KJI, (rowCount, columns),
                                  lambda axis: columnOrigins_IJK[:, axis] + rows * rowStep_IJK[axis])
    else:
        values = np.empty((rowCount, columns), plan.outputDtype)
        inside = np.empty((rowCount, columns), bool)
        if rowCount and columns:
            _sampleGridTiles(plan, columnOrigins_IJK, rowStep_IJK, rowCount, compiledValid, values, inside)
    if valid is not None and (compiledValid is None or not rowCount or not columns):
        inside &= valid
        np.copyto(values, np.full(1, fillValue, values.dtype)[0], where=~valid, casting="unsafe")
    return values, inside


def _gridTiles(rowCount: int, columns: int) -> list:
    """Tiles of whole rows (or pieces of one row when a row is longer than a chunk): contiguous in the output,
    so each tile writes straight into values and inside."""
    chunkPoints = Interpolation.CHUNK_POINTS
    if columns <= chunkPoints:
        rowsPerTile = max(1, chunkPoints // max(columns, 1))
        return [(row, min(row + rowsPerTile, rowCount), 0, columns) for row in range(0, rowCount, rowsPerTile)]
    return [(row, row + 1, column, min(column + chunkPoints, columns))
            for row in range(rowCount) for column in range(0, columns, chunkPoints)]


def _sampleGridTiles(plan: SamplingPlan, columnOrigins_IJK, rowStep_IJK, rowCount, compiledValid, values, inside):
    """values and inside (rows, columns) of the grid, tile by tile on the sampling threads."""
    columns = len(columnOrigins_IJK)
    originsByAxis = np.ascontiguousarray(columnOrigins_IJK.T)  # (3, columns)
    rowTerms = np.arange(rowCount)[:, np.newaxis] * rowStep_IJK  # (rows, 3)
    # Bounds of a tile without looking at its points: rounding is monotonic, so the sum of the lowest
    # origin and the lowest row term is at most every computed coordinate (NaN: never interior).
    originBounds = [(np.min(originsByAxis[axis]), np.max(originsByAxis[axis])) for axis in range(3)]

    def work(tile):
        firstRow, endRow, firstColumn, endColumn = tile
        if plan.compiled is not None:
            plan.compiled.sampleGrid(columnOrigins_IJK, rowStep_IJK, firstRow, endRow, firstColumn, endColumn,
                                     values, inside, compiledValid)
            return
        shape = (endRow - firstRow, endColumn - firstColumn)
        workspace = chunkWorkspace()
        coordinates = []
        for axis in range(3):
            coordinate = workspace.get(f"coordinate{axis}", np.float64, shape[0] * shape[1])
            np.add(originsByAxis[axis, firstColumn:endColumn], rowTerms[firstRow:endRow, axis:axis + 1],
                   out=coordinate.reshape(shape))
            coordinates.append(coordinate)
        bounds = None
        if firstColumn == 0 and endColumn == columns:
            bounds = []
            for axis, (lowest, highest) in enumerate(originBounds):
                first, last = rowTerms[firstRow, axis], rowTerms[endRow - 1, axis]
                bounds.append((lowest + min(first, last), highest + max(first, last)))
        plan.kernel(plan, workspace, coordinates, values[firstRow:endRow, firstColumn:endColumn].reshape(-1),
                    inside[firstRow:endRow, firstColumn:endColumn].reshape(-1), bounds)

    runChunks(work, _gridTiles(rowCount, columns))
