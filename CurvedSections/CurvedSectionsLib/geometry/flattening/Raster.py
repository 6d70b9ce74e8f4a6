"""Step 7 of the flattening: the 3D point of every pixel centre. Image column c is the line c; along it, the
pixels inside the line take the piecewise linear interpolation of its cut points at their y (np.interp's).

Where numba is installed, FlatteningKernels.rasterColumns does the columns, a few blocks of them a thread.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.geometry.RuledSurface import checkPixelCount
from CurvedSectionsLib.geometry.flattening import Blocks, Compiled

# A pixel centre within this of a line's end (in mm) is inside the line: a line ending a hair below a row covers it.
END_TOLERANCE_MM = 1e-9


def rasterShape(lineY, stepMm: float, maxPixels: int | None, ends=None):
    """(rows, columns, y of row 0) of the raster. ends (C, 2), where given: each line's first and last sample not
    NaN (CutPoints' compiled kernel); its y are monotonic between them (distances summed from C_u0), so its
    extremes are at these ends: np.nanmin and np.nanmax of lineY without reading it all."""
    columns = len(lineY)
    if ends is None:
        lowest, highest = np.nanmin(lineY), np.nanmax(lineY)
    else:
        extremes = np.take_along_axis(lineY, ends, axis=1)
        lowest, highest = np.nanmin(extremes), np.nanmax(extremes)
    originY = np.floor(lowest / stepMm + 1e-9) * stepMm  # a line ending a hair below a row starts there
    rows = int(np.floor((highest - originY) / stepMm + 1e-9)) + 1
    if maxPixels is not None:
        checkPixelCount(rows, columns, maxPixels, advice="use a larger step")
    return rows, columns, float(originY)


def raster(lineY, cut_RAS, stepMm: float, maxPixels: int | None, ends=None):
    """(mapping (rows, columns, 3): each pixel's 3D point, NaN off the lines; covered (rows, columns); y of row 0)
    from the lines' y (C, A) and their cut points (C, A, 3). ends: CutPoints' (see rasterShape), or None."""
    rows, columns, originY = rasterShape(lineY, stepMm, maxPixels, ends)
    ys = originY + np.arange(rows) * stepMm
    kernels = Compiled.flatteningKernels()
    if kernels is not None:
        mapping, covered = _compiledRaster(kernels, lineY, cut_RAS, ys)
        return mapping, covered, originY
    mapping = np.full((rows, columns, 3), np.nan)
    covered = np.zeros((rows, columns), dtype=bool)
    for column in range(columns):
        known = np.isfinite(lineY[column])
        if known.sum() < 2:
            continue
        y, points = lineY[column, known], cut_RAS[column, known]
        if y[0] > y[-1]:
            y, points = y[::-1], points[::-1]
        inside = (ys >= y[0] - END_TOLERANCE_MM) & (ys <= y[-1] + END_TOLERANCE_MM)
        covered[inside, column] = True
        for axis in range(3):
            mapping[inside, column, axis] = np.interp(ys[inside], y, points[:, axis])
    return mapping, covered, originY


def _compiledRaster(kernels, lineY, cut_RAS, ys):
    """raster's pixels through FlatteningKernels.rasterColumns (which writes every pixel of its columns)."""
    columns = len(lineY)
    mapping = np.empty((len(ys), columns, 3))
    covered = np.empty((len(ys), columns), dtype=bool)
    arguments = (np.ascontiguousarray(lineY, dtype=float), np.ascontiguousarray(cut_RAS, dtype=float), ys)

    def compiledBlock(block):
        kernels.rasterColumns(*arguments, block.start, block.stop, mapping, covered)
    Blocks.runBlocks(compiledBlock, Blocks.threadBlocks(columns, Blocks.RASTER_BLOCKS_PER_THREAD),
                     columns * lineY.shape[1])
    return mapping, covered
