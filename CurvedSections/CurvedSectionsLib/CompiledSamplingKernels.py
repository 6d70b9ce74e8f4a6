"""The numba kernels of CompiledSampling (imported only where numba is installed; see CompiledSampling).

Module-level functions, so that numba caches their machine code on disk (cache=True) and a new process
loads it instead of compiling again.

Sampling a CT is bound by memory latency, not by arithmetic: most taps miss the caches. So each kernel
works in blocks of points, in three passes like the numpy path, but without its per-call overhead: the
cells and fractions of a block, then the taps of the whole block in one loop that does nothing but load
(the processor keeps many misses in flight), then the lerps. Twice as fast as one loop doing all three
per point.

Arguments: flat, the volume's 1D view; geometry, int64 [ni, nj, nk, strideI, strideJ, strideK, tapI, tapJ,
tapK] (a tap step is 0 on an axis of one voxel); workspace buffers of one block: cells (int64), positions
(int64: where each point of the block goes), fractions (3, block) and taps (8, block) of the computation type,
so that storing into them casts exactly as the numpy path does (nearest sampling uses cells and positions).
"""

import math

import numba


@numba.njit(nogil=True, cache=True, inline="always")
def outsideFootprint(limits, x, y, z):
    """Not inside [-0.5, n - 0.5] on every axis (NaN is outside); limits: the n - 0.5 of each axis."""
    return not (-0.5 <= x <= limits[0] and -0.5 <= y <= limits[1] and -0.5 <= z <= limits[2])


@numba.njit(nogil=True, cache=True, inline="always")
def unpacked(geometry):
    """The geometry as local scalars (loaded once a call: the compiler cannot tell that the output arrays do
    not overlap the geometry array, and would load it again for every point): (footprint limits, sizes,
    strides, taps), each a tuple (i, j, k)."""
    return ((geometry[0] - 0.5, geometry[1] - 0.5, geometry[2] - 0.5), (geometry[0], geometry[1], geometry[2]),
            (geometry[3], geometry[4], geometry[5]), (geometry[6], geometry[7], geometry[8]))


@numba.njit(nogil=True, cache=True, inline="always")
def linearCell(sizes, strides, x, y, z, cells, fractions, slot):
    """Stores the cell (its lowest voxel's index) and the fractions of an inside point."""
    ni, nj, nk = sizes
    x = min(max(x, 0.0), ni - 1.0)  # clamping repeats the border voxel out to the footprint's edge
    y = min(max(y, 0.0), nj - 1.0)
    z = min(max(z, 0.0), nk - 1.0)
    floorI = min(math.floor(x), max(ni - 2, 0))  # at n - 1: the last cell, fraction 1
    floorJ = min(math.floor(y), max(nj - 2, 0))
    floorK = min(math.floor(z), max(nk - 2, 0))
    fractions[0, slot] = x - floorI
    fractions[1, slot] = y - floorJ
    fractions[2, slot] = z - floorK
    cells[slot] = floorK * strides[2] + floorJ * strides[1] + floorI * strides[0]


@numba.njit(nogil=True, cache=True, inline="always")
def nearestCell(sizes, strides, x, y, z, cells, slot):
    indexI = min(max(math.floor(x + 0.5), 0), sizes[0] - 1)
    indexJ = min(max(math.floor(y + 0.5), 0), sizes[1] - 1)
    indexK = min(max(math.floor(z + 0.5), 0), sizes[2] - 1)
    cells[slot] = indexK * strides[2] + indexJ * strides[1] + indexI * strides[0]


@numba.njit(nogil=True, cache=True, inline="always")
def linearBlock(flat, tapSteps, count, cells, fractions, taps):
    """Gathers the 8 taps of each of count cells, then stores the trilinear value in taps[0] (the lerps
    along i, j then k, in the numpy path's order)."""
    tapI, tapJ, tapK = tapSteps
    for slot in range(count):
        base = cells[slot]
        taps[0, slot] = flat[base]
        taps[1, slot] = flat[base + tapI]
        taps[2, slot] = flat[base + tapJ]
        taps[3, slot] = flat[base + tapJ + tapI]
        taps[4, slot] = flat[base + tapK]
        taps[5, slot] = flat[base + tapK + tapI]
        taps[6, slot] = flat[base + tapK + tapJ]
        taps[7, slot] = flat[base + tapK + tapJ + tapI]
    for slot in range(count):
        fractionI = fractions[0, slot]
        row00 = (taps[1, slot] - taps[0, slot]) * fractionI + taps[0, slot]
        row01 = (taps[3, slot] - taps[2, slot]) * fractionI + taps[2, slot]
        row10 = (taps[5, slot] - taps[4, slot]) * fractionI + taps[4, slot]
        row11 = (taps[7, slot] - taps[6, slot]) * fractionI + taps[6, slot]
        plane0 = (row01 - row00) * fractions[1, slot] + row00
        plane1 = (row11 - row10) * fractions[1, slot] + row10
        taps[0, slot] = (plane1 - plane0) * fractions[2, slot] + plane0


@numba.njit(nogil=True, cache=True)
def sampleGrid(flat, geometry, linear, origins, step, firstRow, endRow, firstColumn, endColumn, values, inside, fill,
               cells, positions, fractions, taps):
    """values[r, c], inside[r, c] at origins[c] + r * step for r, c in the given ranges: trilinear where
    linear, else nearest. Arbitrary points are the grid of one row with origins = points and step 0 (adding
    0.0 changes no coordinate)."""
    block = len(cells)
    limits, sizes, strides, tapSteps = unpacked(geometry)
    for row in range(firstRow, endRow):
        for start in range(firstColumn, endColumn, block):
            count = 0
            for column in range(start, min(start + block, endColumn)):
                x = origins[column, 0] + row * step[0]
                y = origins[column, 1] + row * step[1]
                z = origins[column, 2] + row * step[2]
                if outsideFootprint(limits, x, y, z):
                    inside[row, column] = False
                    values[row, column] = fill
                    continue
                inside[row, column] = True
                if linear:
                    linearCell(sizes, strides, x, y, z, cells, fractions, count)
                else:
                    nearestCell(sizes, strides, x, y, z, cells, count)
                positions[count] = column
                count += 1
            if linear:
                linearBlock(flat, tapSteps, count, cells, fractions, taps)
                for slot in range(count):
                    values[row, positions[slot]] = taps[0, slot]
            else:
                for slot in range(count):
                    values[row, positions[slot]] = flat[cells[slot]]
