"""The numba kernels of CompiledSampling (imported only where numba is installed; see CompiledSampling).

Module-level functions, so that numba caches their machine code on disk (cache=True) and a new process
loads it instead of compiling again.
"""

import math

import numba

# geometry: int64 [ni, nj, nk, strideI, strideJ, strideK, tapI, tapJ, tapK] (taps: 0 on an axis of
# one voxel). cast: a 1-element array of the computation type; storing into it casts as numpy does.


@numba.njit(nogil=True, cache=True, inline="always")
def lerpAlongI(flat, offset, tapI, fraction, cast):
    cast[0] = flat[offset]
    low = cast[0]
    cast[0] = flat[offset + tapI]
    return (cast[0] - low) * fraction + low


@numba.njit(nogil=True, cache=True, inline="always")
def linearAt(flat, geometry, x, y, z, cast):
    ni, nj, nk = geometry[0], geometry[1], geometry[2]
    if not (x >= -0.5 and x <= ni - 0.5 and y >= -0.5 and y <= nj - 0.5 and z >= -0.5 and z <= nk - 0.5):
        return False, cast[0]
    x = min(max(x, 0.0), ni - 1.0)
    y = min(max(y, 0.0), nj - 1.0)
    z = min(max(z, 0.0), nk - 1.0)
    floorI = min(math.floor(x), max(ni - 2, 0))
    floorJ = min(math.floor(y), max(nj - 2, 0))
    floorK = min(math.floor(z), max(nk - 2, 0))
    cast[0] = x - floorI
    fractionI = cast[0]
    cast[0] = y - floorJ
    fractionJ = cast[0]
    cast[0] = z - floorK
    fractionK = cast[0]
    base = floorK * geometry[5] + floorJ * geometry[4] + floorI * geometry[3]
    tapI, tapJ, tapK = geometry[6], geometry[7], geometry[8]
    # Lerps along i, j, then k, in the numpy path's order.
    row00 = lerpAlongI(flat, base, tapI, fractionI, cast)
    row01 = lerpAlongI(flat, base + tapJ, tapI, fractionI, cast)
    row10 = lerpAlongI(flat, base + tapK, tapI, fractionI, cast)
    row11 = lerpAlongI(flat, base + tapK + tapJ, tapI, fractionI, cast)
    plane0 = (row01 - row00) * fractionJ + row00
    plane1 = (row11 - row10) * fractionJ + row10
    return True, (plane1 - plane0) * fractionK + plane0


@numba.njit(nogil=True, cache=True, inline="always")
def nearestAt(flat, geometry, x, y, z):
    ni, nj, nk = geometry[0], geometry[1], geometry[2]
    if not (x >= -0.5 and x <= ni - 0.5 and y >= -0.5 and y <= nj - 0.5 and z >= -0.5 and z <= nk - 0.5):
        return False, flat[0]
    indexI = min(max(math.floor(x + 0.5), 0.0), ni - 1.0)
    indexJ = min(max(math.floor(y + 0.5), 0.0), nj - 1.0)
    indexK = min(max(math.floor(z + 0.5), 0.0), nk - 1.0)
    return True, flat[int(indexK) * geometry[5] + int(indexJ) * geometry[4] + int(indexI) * geometry[3]]


@numba.njit(nogil=True, cache=True)
def linearGrid(flat, geometry, origins, step, firstRow, endRow, firstColumn, endColumn, values, inside,
               fill, cast):
    for row in range(firstRow, endRow):
        for column in range(firstColumn, endColumn):
            isInside, value = linearAt(flat, geometry, origins[column, 0] + row * step[0],
                                       origins[column, 1] + row * step[1], origins[column, 2] + row * step[2],
                                       cast)
            inside[row, column] = isInside
            values[row, column] = value if isInside else fill


@numba.njit(nogil=True, cache=True)
def nearestGrid(flat, geometry, origins, step, firstRow, endRow, firstColumn, endColumn, values, inside, fill):
    for row in range(firstRow, endRow):
        for column in range(firstColumn, endColumn):
            isInside, value = nearestAt(flat, geometry, origins[column, 0] + row * step[0],
                                        origins[column, 1] + row * step[1], origins[column, 2] + row * step[2])
            inside[row, column] = isInside
            if isInside:
                values[row, column] = value
            else:
                values[row, column] = fill


@numba.njit(nogil=True, cache=True)
def linearPoints(flat, geometry, points, start, stop, values, inside, fill, cast):
    for index in range(start, stop):
        isInside, value = linearAt(flat, geometry, points[index, 0], points[index, 1], points[index, 2], cast)
        inside[index] = isInside
        values[index] = value if isInside else fill


@numba.njit(nogil=True, cache=True)
def nearestPoints(flat, geometry, points, start, stop, values, inside, fill):
    for index in range(start, stop):
        isInside, value = nearestAt(flat, geometry, points[index, 0], points[index, 1], points[index, 2])
        inside[index] = isInside
        if isInside:
            values[index] = value
        else:
            values[index] = fill
