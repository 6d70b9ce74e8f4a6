"""The numba kernels of nearest, trilinear and Keys cubic sampling (sampling/CompiledPlan; loaded by
compute.Backend only where numba is installed and the kernels are on).

Module-level functions, so that numba caches their machine code on disk (cache=True) and a new process
loads it instead of compiling again.

Sampling a CT is bound by memory latency, not by arithmetic: most taps miss the caches. So each kernel
works in blocks of points, without the numpy path's per-call overhead: first the cells and fractions of a
block, each cell's taps prefetched as soon as the cell is known (the processor keeps many misses in flight),
then the taps gathered and lerped in one loop (storeBlock). The kernels first worked in three passes (the cells,
then a loop of the block's gathers alone, then one of its lerps): twice as fast as one loop doing everything per
point without a prefetch, but 1.6 times as slow as the prefetch and the single loop (sampleGrid, a 512 x 511
ruled grid of a 512^3 int16 volume on one thread: trilinear 10.5 against 6.0 ms, nearest 5.2 against 3.5 ms).
With the misses in flight that way, the time is mostly arithmetic (the 263,000 points of a flattened free-form
image on one thread: about 24 ns a point, 18 of them with every tap in the first-level cache).

Arguments: flat, the volume's 1D view; geometry, int64 [ni, nj, nk, strideI, strideJ, strideK, tapI, tapJ,
tapK] (a tap step is 0 on an axis of one voxel); workspace buffers of one block: cells (uint64), positions
(uint64: where each point of the block goes), fractions (3, block) of the computation type, so that storing into
them casts as the numpy path does, and taps, an array of the computation type whose type alone is used
(the taps' casts; nearest sampling uses cells and positions).

sampleWorldPoints takes world points and the world-to-voxel matrix instead of voxel coordinates, and maps
each point itself (affineCoordinate): a (rows, columns, 3) array of voxel coordinates costs more to make than the
sampling itself.
"""

import math

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def prefetch(typingContext, array, index):
    """Asks the processor to bring the cache line of array[index] in (llvm.prefetch: a read, to be kept in every
    cache level); no effect on results. index counts elements from the array's first one (of a C-contiguous 2D
    array too: its flat index)."""
    if not isinstance(array, types.Array) or not isinstance(index, types.Integer):
        return None
    signature = types.void(array, index)

    def codegen(context, builder, signature, arguments):
        arrayType, indexType = signature.args
        data = context.make_array(arrayType)(context, builder, arguments[0])
        offset = context.cast(builder, arguments[1], indexType, types.intp)
        pointer = builder.bitcast(builder.gep(data.data, [offset]), ir.IntType(8).as_pointer())
        int32 = ir.IntType(32)
        function = builder.module.declare_intrinsic(
            "llvm.prefetch", [pointer.type], ir.FunctionType(ir.VoidType(), [pointer.type, int32, int32, int32]))
        builder.call(function, [pointer, int32(0), int32(3), int32(1)])
        return context.get_dummy_value()
    return signature, codegen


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
    slot = numba.uint64(slot)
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
    cells[numba.uint64(slot)] = indexK * strides[2] + indexJ * strides[1] + indexI * strides[0]


@numba.njit(nogil=True, cache=True)
def sampleGrid(flat, geometry, linear, origins, step, firstRow, endRow, firstColumn, endColumn, masked, valid, values,
               inside, fill, cells, positions, fractions, taps):
    """values[r, c], inside[r, c] at origins[c] + r * step for r, c in the given ranges: trilinear where
    linear, else nearest. Arbitrary points are the grid of one row with origins = points and step 0 (adding
    0.0 changes no coordinate). masked: only where valid[r, c] (a ruled grid's onSurface), the others the fill
    value and not inside, their taps never loaded (with a rotated ruling, the pixels beyond the surface's
    half-width); valid is not read otherwise.

    Each row is cut into pieces of about equal widths of at most a block (gridBlock), its row term row * step
    computed once (the same product the sum origins[c] + row * step takes). Against blocks of the full size and a
    last shorter one, whose gathers, then lerps ran in loops of their own: 30 to 40 % less time for the ruled
    section's 512 x 511 grid, trilinear or nearest (bit for bit the same values)."""
    block = len(cells)
    limits, sizes, strides, tapSteps = unpacked(geometry)
    width = endColumn - firstColumn
    pieceColumns = -(-width // -(-width // block)) if width > 0 else 1  # a row in pieces of about equal widths
    for row in range(firstRow, endRow):
        rowTerms = (row * step[0], row * step[1], row * step[2])
        for pieceStart in range(firstColumn, endColumn, pieceColumns):
            pieceEnd = min(pieceStart + pieceColumns, endColumn)
            # the same block compiled apart with and without the mask (as worldBlock with its prefetch)
            if masked:
                gridBlock(flat, limits, sizes, strides, tapSteps, linear, origins, rowTerms, row, pieceStart,
                          pieceEnd, True, valid, values, inside, fill, cells, positions, fractions, taps)
            else:
                gridBlock(flat, limits, sizes, strides, tapSteps, linear, origins, rowTerms, row, pieceStart,
                          pieceEnd, False, valid, values, inside, fill, cells, positions, fractions, taps)


@numba.njit(nogil=True, cache=True, inline="always")
def gridBlock(flat, limits, sizes, strides, tapSteps, linear, origins, rowTerms, row, firstColumn, endColumn,
              masked, valid, values, inside, fill, cells, positions, fractions, taps):
    """One block of sampleGrid: columns firstColumn..endColumn of a row (rowTerms: row * step), their cells (the
    taps' cache lines prefetched), then their values (storeBlock, on the row of values)."""
    termX, termY, termZ = rowTerms
    count = 0
    for column in range(firstColumn, endColumn):
        x = origins[column, 0] + termX
        y = origins[column, 1] + termY
        z = origins[column, 2] + termZ
        if (masked and not valid[row, column]) or outsideFootprint(limits, x, y, z):
            inside[row, column] = False
            values[row, column] = fill
            continue
        inside[row, column] = True
        count = queuedCell(flat, sizes, strides, tapSteps, linear, x, y, z, cells, fractions, positions, column, count)
    storeBlock(flat, tapSteps, linear, count, cells, fractions, taps, positions, values[row])


@numba.njit(nogil=True, cache=True, inline="always")
def unpackedMatrix(matrix):
    """The rows of a (3, 4) affine matrix as local scalars (see unpacked), each (m0, m1, m2, translation)."""
    return ((matrix[0, 0], matrix[0, 1], matrix[0, 2], matrix[0, 3]),
            (matrix[1, 0], matrix[1, 1], matrix[1, 2], matrix[1, 3]),
            (matrix[2, 0], matrix[2, 1], matrix[2, 2], matrix[2, 3]))


@numba.njit(nogil=True, cache=True, inline="always")
def affineCoordinate(row, x, y, z):
    """One coordinate of an affine map: x m0 + y m1 + z m2 + translation."""
    m0, m1, m2, translation = row
    return ((x * m0 + y * m1) + z * m2) + translation


@numba.njit(nogil=True, cache=True, inline="always")
def prefetchCell(flat, tapSteps, linear, base):
    """Starts loading the cache lines of a cell's taps (the i neighbours mostly share their line) while the
    cells of the rest of the block are computed: more misses in flight than the gather loop alone keeps."""
    prefetch(flat, base)
    if linear:
        tapJ, tapK = numba.uint64(tapSteps[1]), numba.uint64(tapSteps[2])
        prefetch(flat, base + tapJ)
        prefetch(flat, base + tapK)
        prefetch(flat, base + tapK + tapJ)


@numba.njit(nogil=True, cache=True, inline="always")
def queuedCell(flat, sizes, strides, tapSteps, linear, x, y, z, cells, fractions, positions, position, count):
    """A point inside the footprint queued in a block's slot count: its cell (and fractions), its taps prefetched,
    the output position it goes to; returns the next slot."""
    if linear:
        linearCell(sizes, strides, x, y, z, cells, fractions, count)
    else:
        nearestCell(sizes, strides, x, y, z, cells, count)
    prefetchCell(flat, tapSteps, linear, cells[numba.uint64(count)])
    positions[numba.uint64(count)] = position
    return count + 1


@numba.njit(nogil=True, cache=True, inline="always")
def storeBlock(flat, tapSteps, linear, count, cells, fractions, taps, positions, values):
    """The values of a block's count points, stored at their positions in values (1D).

    Linear: each point's 8 taps gathered and lerped in one loop, as the numpy path computes them (each tap cast to
    the computation type, taps' type; the lerps along i, then j, then k, in its order), without storing the taps:
    their cache lines were prefetched while the block's cells were computed (prefetchCell), so that the gathers
    need no loop of their own to keep misses in flight (and the lerps no pass over stored taps)."""
    if linear:
        tapI, tapJ, tapK = numba.uint64(tapSteps[0]), numba.uint64(tapSteps[1]), numba.uint64(tapSteps[2])
        computeType = taps.dtype.type
        for index in range(count):
            slot = numba.uint64(index)
            base = cells[slot]
            tap0 = computeType(flat[base])
            tap1 = computeType(flat[base + tapI])
            tap2 = computeType(flat[base + tapJ])
            tap3 = computeType(flat[base + tapJ + tapI])
            tap4 = computeType(flat[base + tapK])
            tap5 = computeType(flat[base + tapK + tapI])
            tap6 = computeType(flat[base + tapK + tapJ])
            tap7 = computeType(flat[base + tapK + tapJ + tapI])
            fractionI = fractions[0, slot]
            row00 = (tap1 - tap0) * fractionI + tap0
            row01 = (tap3 - tap2) * fractionI + tap2
            row10 = (tap5 - tap4) * fractionI + tap4
            row11 = (tap7 - tap6) * fractionI + tap6
            plane0 = (row01 - row00) * fractions[1, slot] + row00
            plane1 = (row11 - row10) * fractions[1, slot] + row10
            values[positions[slot]] = (plane1 - plane0) * fractions[2, slot] + plane0
    else:
        for index in range(count):
            slot = numba.uint64(index)
            values[positions[slot]] = flat[cells[slot]]


@numba.njit(nogil=True, cache=True, inline="always")
def worldBlock(flat, limits, sizes, strides, tapSteps, linear, points, matrixRows, columns, endRow, piece,
               prefetchRows, values, inside, fill, cells, positions, fractions, taps):
    """One block of sampleWorldPoints: the points of rows firstRow..endRow, columns first..end (piece), their cells
    (the taps' cache lines prefetched, and where prefetchRows the points two rows ahead), then their values."""
    rowX, rowY, rowZ = matrixRows
    firstRow, blockEndRow, firstColumn, endColumn = piece
    count = 0
    for row in range(firstRow, blockEndRow):
        for column in range(firstColumn, endColumn):
            n = numba.uint64(row * columns + column)
            if prefetchRows and row + 2 < endRow:
                prefetch(points, (n + numba.uint64(2 * columns)) * numba.uint64(3))
            worldX, worldY, worldZ = points[n, 0], points[n, 1], points[n, 2]
            x = affineCoordinate(rowX, worldX, worldY, worldZ)
            y = affineCoordinate(rowY, worldX, worldY, worldZ)
            z = affineCoordinate(rowZ, worldX, worldY, worldZ)
            if outsideFootprint(limits, x, y, z):
                inside[n] = False
                values[n] = fill
                continue
            inside[n] = True
            count = queuedCell(flat, sizes, strides, tapSteps, linear, x, y, z, cells, fractions, positions, n, count)
    storeBlock(flat, tapSteps, linear, count, cells, fractions, taps, positions, values)


@numba.njit(nogil=True, cache=True)
def sampleWorldPoints(flat, geometry, linear, points, matrix, columns, firstRow, endRow, firstColumn,
                      endColumn, stripColumns, values, inside, fill, cells, positions, fractions, taps):
    """values[n], inside[n] (1D) at the world points points[n] (N, 3) mapped to voxel coordinates by matrix
    (3, 4) as affineCoordinate does, for the points n = row * columns + column of a tile of a (rows, columns)
    grid (firstRow..endRow, firstColumn..endColumn), trilinear where linear, else nearest.

    The tile is walked in strips of stripColumns columns, each strip row by row (one strip: row by row): where
    the grid's rows cross the volume's slices, its columns run within them, and a strip a few columns wide keeps
    each of its columns' cache lines for the next row (walking whole columns instead would touch a line of the
    points, values and mask per point). A block is a group of whole rows of a strip (or one of a row's pieces of
    about equal widths), so that the loop computing its cells holds no test for a full block (fewer registers
    spilled), and in a strip narrower than the grid the points two rows ahead are prefetched (a row of a strip is
    a few cache lines of points, the next row a whole grid row further on). With storeBlock's single loop, against
    blocks of 256 points across the rows and loops of the gathers, then of the lerps: 8 to 14 % less time for a
    flattened free-form image, 10 % for its full mesh's texture, 3 % for a preview's (one thread, the same values
    bit for bit).
    """
    block = len(cells)
    limits, sizes, strides, tapSteps = unpacked(geometry)
    rowX, rowY, rowZ = unpackedMatrix(matrix)
    for stripStart in range(firstColumn, endColumn, stripColumns):
        stripEnd = min(stripStart + stripColumns, endColumn)
        width = stripEnd - stripStart
        rowsPerBlock = max(1, block // width)
        pieceColumns = -(-width // -(-width // block))  # rows wider than a block: in pieces of equal widths
        prefetchRows = width < columns
        for blockRow in range(firstRow, endRow, rowsPerBlock):
            blockEndRow = min(blockRow + rowsPerBlock, endRow)
            for pieceStart in range(stripStart, stripEnd, pieceColumns):
                pieceEnd = min(pieceStart + pieceColumns, stripEnd)
                # the same block, compiled apart with and without the points' prefetch (not taken, its test alone
                # still cost row walks 3 %)
                if prefetchRows:
                    worldBlock(flat, limits, sizes, strides, tapSteps, linear, points, (rowX, rowY, rowZ),
                               columns, endRow, (blockRow, blockEndRow, pieceStart, pieceEnd), True, values, inside,
                               fill, cells, positions, fractions, taps)
                else:
                    worldBlock(flat, limits, sizes, strides, tapSteps, linear, points, (rowX, rowY, rowZ),
                               columns, endRow, (blockRow, blockEndRow, pieceStart, pieceEnd), False, values, inside,
                               fill, cells, positions, fractions, taps)


# --- Keys cubic sampling of a grid (issue 21) ------------------------------------------------------------------
#
# Keys' cubic convolution (a = -0.5) as the numpy chunks define it (sampling/Interpolation): the taps floor - 1 to
# floor + 2 on each axis, clamped to the volume (the border voxel repeats), the weights of the fraction, w1 = 1 - the
# others. Computed in float64 and stored once in the output type: the float64 value rounded once (the numpy chunks
# sum in float32 where the voxel type fits). Point by point, each point's 64 taps read in place: the 16 rows of 4
# taps along i mostly share a cache line, and neighbouring points of a grid row share most of their lines: the
# kernel is bound by its arithmetic (a prefetch of the taps a few points ahead made it 15 % slower), whose
# multiply-adds it lets LLVM fuse (fastmath "contract": 5 % faster, each sum rounded once instead of twice).


@numba.njit(nogil=True, cache=True, inline="always")
def keysWeights(t):
    """The four Keys (a = -0.5) weights of the fraction t (1 at the voxel itself where t = 0)."""
    w0 = ((-0.5 * t + 1.0) * t - 0.5) * t
    w2 = ((-1.5 * t + 2.0) * t + 0.5) * t
    w3 = (t - 1.0) * t * t * 0.5
    return w0, 1.0 - (w0 + w2 + w3), w2, w3


@numba.njit(nogil=True, cache=True, inline="always")
def cubicOffsets(x, size, stride):
    """The element offsets of the four taps along one axis of a coordinate inside the footprint (clamped to the
    volume), and the fraction."""
    floor = math.floor(x)
    base = numba.int64(floor) - 1
    last = size - 1
    return ((min(max(base, 0), last) * stride, min(max(base + 1, 0), last) * stride,
             min(max(base + 2, 0), last) * stride, min(max(base + 3, 0), last) * stride), x - floor)


@numba.njit(nogil=True, cache=True, inline="always")
def cubicRow(flat, base, offsets, weights):
    """The weighted sum of the four taps along i from base."""
    i0, i1, i2, i3 = offsets
    w0, w1, w2, w3 = weights
    return (w0 * flat[numba.uint64(base + i0)] + w1 * flat[numba.uint64(base + i1)]
            + w2 * flat[numba.uint64(base + i2)] + w3 * flat[numba.uint64(base + i3)])


@numba.njit(nogil=True, cache=True, inline="always")
def cubicPlane(flat, base, offsetsJ, weightsJ, offsetsI, weightsI):
    """The weighted sum of the four rows along j of one slice (base: the slice's offset)."""
    j0, j1, j2, j3 = offsetsJ
    w0, w1, w2, w3 = weightsJ
    return (w0 * cubicRow(flat, base + j0, offsetsI, weightsI) + w1 * cubicRow(flat, base + j1, offsetsI, weightsI)
            + w2 * cubicRow(flat, base + j2, offsetsI, weightsI) + w3 * cubicRow(flat, base + j3, offsetsI, weightsI))


@numba.njit(nogil=True, cache=True, inline="always")
def interiorOffsets(floor, stride):
    """cubicOffsets' taps where all four lie inside the volume (no clamping): floor - 1 to floor + 2."""
    base = (numba.int64(floor) - 1) * stride
    return base, base + stride, base + 2 * stride, base + 3 * stride


@numba.njit(nogil=True, cache=True, inline="always")
def cubicValue(flat, sizes, strides, x, y, z):
    """Keys' cubic interpolation at an inside point (i, j, k) = (x, y, z), in float64. Where the 4 x 4 x 4 taps all
    lie inside the volume (all but the points within two voxels of its faces), their offsets without the clamps:
    the same taps and sums, 10 % less time."""
    floorI, floorJ, floorK = math.floor(x), math.floor(y), math.floor(z)
    if (1.0 <= floorI <= sizes[0] - 3.0 and 1.0 <= floorJ <= sizes[1] - 3.0 and 1.0 <= floorK <= sizes[2] - 3.0):
        offsetsI, offsetsJ = interiorOffsets(floorI, strides[0]), interiorOffsets(floorJ, strides[1])
        k0, k1, k2, k3 = interiorOffsets(floorK, strides[2])
        weightsI, weightsJ = keysWeights(x - floorI), keysWeights(y - floorJ)
        w0, w1, w2, w3 = keysWeights(z - floorK)
        return (w0 * cubicPlane(flat, k0, offsetsJ, weightsJ, offsetsI, weightsI)
                + w1 * cubicPlane(flat, k1, offsetsJ, weightsJ, offsetsI, weightsI)
                + w2 * cubicPlane(flat, k2, offsetsJ, weightsJ, offsetsI, weightsI)
                + w3 * cubicPlane(flat, k3, offsetsJ, weightsJ, offsetsI, weightsI))
    offsetsI, fractionI = cubicOffsets(x, sizes[0], strides[0])
    offsetsJ, fractionJ = cubicOffsets(y, sizes[1], strides[1])
    offsetsK, fractionK = cubicOffsets(z, sizes[2], strides[2])
    weightsI, weightsJ = keysWeights(fractionI), keysWeights(fractionJ)
    k0, k1, k2, k3 = offsetsK
    w0, w1, w2, w3 = keysWeights(fractionK)
    return (w0 * cubicPlane(flat, k0, offsetsJ, weightsJ, offsetsI, weightsI)
            + w1 * cubicPlane(flat, k1, offsetsJ, weightsJ, offsetsI, weightsI)
            + w2 * cubicPlane(flat, k2, offsetsJ, weightsJ, offsetsI, weightsI)
            + w3 * cubicPlane(flat, k3, offsetsJ, weightsJ, offsetsI, weightsI))


@numba.njit(nogil=True, cache=True, fastmath={"contract"})
def sampleGridCubic(flat, geometry, linear, origins, step, firstRow, endRow, firstColumn, endColumn, masked, valid,
                    values, inside, fill, cells, positions, fractions, taps):
    """sampleGrid's values and inside mask with Keys' cubic interpolation (the same arguments; linear and the
    block buffers unused): values[r, c], inside[r, c] at origins[c] + r * step; where masked, only where
    valid[r, c], the others the fill value and not inside."""
    limits, sizes, strides, tapSteps = unpacked(geometry)
    for row in range(firstRow, endRow):
        termX, termY, termZ = row * step[0], row * step[1], row * step[2]
        for column in range(firstColumn, endColumn):
            x = origins[column, 0] + termX
            y = origins[column, 1] + termY
            z = origins[column, 2] + termZ
            if (masked and not valid[row, column]) or outsideFootprint(limits, x, y, z):
                inside[row, column] = False
                values[row, column] = fill
                continue
            inside[row, column] = True
            values[row, column] = cubicValue(flat, sizes, strides, x, y, z)
