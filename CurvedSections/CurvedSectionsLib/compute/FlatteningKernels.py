"""The numba kernels of the flattening's fast paths (geometry/flattening; imported only where numba is installed,
through Backend.flatteningKernels; the flattening keeps its numpy path otherwise).

Module-level functions, so that numba caches their machine code on disk (cache=True). Each does the numpy
path's steps, one iso-curve, plane or image column at a time instead of one array pass at a time: the results
equal the numpy path's to round-off (Testing/test_FlatteningFastPath.py runs every comparison with and without
them, to its stated tolerances). No fused multiply-add (fastmath off). error_model="numpy": a division by zero
gives inf or NaN as numpy's does (under np.errstate(divide="ignore")), not an exception.

- increasingColumnCuts: PlaneCuts.cutsOfIncreasingColumns for a range of iso-curves, a few at a time: their
  heights n . S on the search grid, whether they increase, np.interp's start of every cut, its Newton steps on
  its patch, the ends' snapping (columnCuts and its steps); the few cuts these steps do not settle are flagged
  for guardedNewton (numpy, as there).
- cutPointsRows: CutPoints.cutPoints for a range of planes: the cut points, the chords, the distances along the
  lines from C_u0 and the lines' y from them, the points beyond an ended line set to NaN, each line's ends
  (Raster.rasterShape's extremes).
- rasterColumns: Raster.raster for a range of image columns, each along its own line.
- centeredPoints: the reference curve's points minus their mean, for the plane normal's PCA
  (ReferenceCurve.mainAxis).
"""

import math

import numba
import numpy as np

_OPTIONS = dict(nogil=True, cache=True, error_model="numpy")
# The steps a kernel calls for every iso-curve are inlined into it: a call passes each array by its reference
# count, which cost the small flattenings' search a quarter of its time.
_STEP_OPTIONS = dict(_OPTIONS, inline="always")

# Iso-curves increasingColumnCuts takes at a time: their starts and cuts (chunk, J) stay in the processor's caches.
CUT_CHUNK = 16


@numba.njit(**_OPTIONS)
def searchLeft(values, key):
    """np.searchsorted(values, key, side="left") on non-decreasing values: the count of values < key."""
    low, high = 0, len(values)
    while low < high:
        middle = (low + high) >> 1
        if values[middle] < key:
            low = middle + 1
        else:
            high = middle
    return low


@numba.njit(**_OPTIONS)
def searchRight(values, key):
    """np.searchsorted(values, key, side="right") on non-decreasing values: the count of values <= key."""
    low, high = 0, len(values)
    while low < high:
        middle = (low + high) >> 1
        if values[middle] <= key:
            low = middle + 1
        else:
            high = middle
    return low


@numba.njit(**_OPTIONS)
def gridPieceEnds(gridPatch):
    """The ends of the runs of the search grid on one patch (CutSearch.gridPieces)."""
    gridCount = len(gridPatch)
    pieceCount = 1
    for b in range(gridCount - 1):
        if gridPatch[b + 1] != gridPatch[b]:
            pieceCount += 1
    pieceEnds = np.empty(pieceCount, np.int64)
    piece = 0
    for b in range(gridCount - 1):
        if gridPatch[b + 1] != gridPatch[b]:
            pieceEnds[piece] = b + 1
            piece += 1
    pieceEnds[pieceCount - 1] = gridCount
    return pieceEnds


@numba.njit(**_STEP_OPTIONS)
def gridHeights(heightCoefficients, a, gridPatch, gridS, pieceEnds, heights):
    """heights[b] = n . S(u[a], tGrid[b]), patch by patch (CutSearch.heightsOnGrid); whether they increase."""
    begin = 0
    for piece in range(len(pieceEnds)):
        end = pieceEnds[piece]
        k = numba.uint64(gridPatch[begin])
        c0, c1 = heightCoefficients[a, k, 0], heightCoefficients[a, k, 1]
        c2, c3 = heightCoefficients[a, k, 2], heightCoefficients[a, k, 3]
        for b in range(numba.uint64(begin), numba.uint64(end)):
            s = gridS[b]
            heights[b] = ((c3 * s + c2) * s + c1) * s + c0
        begin = end
    falls = 0  # every comparison made, no early exit, so that it vectorizes
    for b in range(len(heights) - 1):
        falls += np.uint8(not heights[b + 1] > heights[b])
    return falls == 0


@numba.njit(**_STEP_OPTIONS)
def interpolatedStarts(heights, sigmaGrid, levels, slopes, starts):
    """starts = np.interp(levels, heights, sigmaGrid) on increasing heights, the grid interval walked from plane
    to plane (levels non-decreasing); slopes: a buffer of the grid's size."""
    gridCount = len(heights)
    for b in range(gridCount - 1):
        slopes[b] = (sigmaGrid[b + 1] - sigmaGrid[b]) / (heights[b + 1] - heights[b])
    first, last = heights[0], heights[gridCount - 1]
    node = 0
    for j in range(len(levels)):
        level = levels[j]
        if level != level:
            start = level
        elif level < first:
            start = sigmaGrid[0]
        elif level > last:
            start = sigmaGrid[gridCount - 1]
        else:
            while node < gridCount - 1 and heights[numba.uint64(node + 1)] <= level:
                node += 1
            while node > 0 and heights[numba.uint64(node)] > level:
                node -= 1
            low, high = numba.uint64(node), numba.uint64(node + 1)
            if node == gridCount - 1 or heights[low] == level:
                start = sigmaGrid[low]
            else:
                start = slopes[low] * (level - heights[low]) + sigmaGrid[low]
                if start != start:  # np.interp's other direction
                    start = slopes[low] * (level - heights[high]) + sigmaGrid[high]
                    if start != start and sigmaGrid[low] == sigmaGrid[high]:
                        start = sigmaGrid[low]
        starts[j] = start


@numba.njit(**_STEP_OPTIONS)
def newtonStepOnPatches(heightCoefficients, a, levels, cutFirst, cutEnd, tolerance, starts, patches, k0s, k1s, k2s,
                        k3s, stepped, rejects):
    """One Newton step of the cuts of planes [cutFirst, cutEnd) on their start's patch (PlaneCuts'
    _newtonStepOnPatch): stepped = patch + s stepped (s where already on its plane), rejects where the step
    neither lands on its plane nor stays within the patch; the patches' coefficients kept in k0s..k3s. Returns
    the count of rejected steps."""
    patchCount = heightCoefficients.shape[1]
    for j in range(cutFirst, cutEnd):
        patch = min(int(starts[j]), patchCount - 1)
        patches[j] = patch
        k = numba.uint64(patch)
        k0s[j], k1s[j] = heightCoefficients[a, k, 0], heightCoefficients[a, k, 1]
        k2s[j], k3s[j] = heightCoefficients[a, k, 2], heightCoefficients[a, k, 3]
    rejectedCount = 0
    for j in range(cutFirst, cutEnd):
        level = levels[j]
        c0, c1, c2, c3 = k0s[j], k1s[j], k2s[j], k3s[j]
        s = starts[j] - patches[j]
        residual = ((c3 * s + c2) * s + c1) * s + c0 - level
        step = s - residual / ((3.0 * c3 * s + 2.0 * c2) * s + c1)
        converged = abs(residual) < tolerance
        settled = (abs(((c3 * step + c2) * step + c1) * step + c0 - level) < tolerance) & (abs(step - 0.5) <= 0.5)
        rejected = not (converged | settled)
        rejects[j] = rejected
        rejectedCount += rejected
        stepped[j] = patches[j] + (s if converged else step)
    return rejectedCount


@numba.njit(**_STEP_OPTIONS)
def settleTheRest(levels, cutFirst, cutEnd, tolerance, snapping, first, last, nearEnds, patchCount, starts,
                  patches, k0s, k1s, k2s, k3s, stepped, rejects, guarded, a):
    """The cuts newtonStepOnPatches did not settle, and the planes snapped onto the iso-curve's ends (at t = 0
    and tMax exactly, where snapping): two more Newton steps on their patch, then those still unsettled flagged
    in guarded[:, a] for guardedNewton, stepped set back to their start. Returns the count flagged."""
    guardedCount = 0
    for j in range(cutFirst, cutEnd):
        level = levels[j]
        rejected = rejects[j]
        if snapping:
            onFirst = abs(level - first) <= nearEnds
            onLast = abs((first if onFirst else level) - last) <= nearEnds
            if onFirst:
                stepped[j] = 0.0
            if onLast:
                stepped[j] = float(patchCount)
            if onFirst or onLast:
                rejected = False
        if rejected:
            patch = int(patches[j])
            c0, c1, c2, c3 = k0s[j], k1s[j], k2s[j], k3s[j]
            part = stepped[j] - patch
            for _ in range(2):
                part = part - (((c3 * part + c2) * part + c1) * part + c0 - level) \
                    / ((3.0 * c3 * part + 2.0 * c2) * part + c1)
                if abs(((c3 * part + c2) * part + c1) * part + c0 - level) < tolerance and abs(part - 0.5) <= 0.5:
                    stepped[j] = patch + part
                    rejected = False
                    break
        if rejected:
            guarded[j, a] = True
            guardedCount += 1
            stepped[j] = starts[j]
    return guardedCount


@numba.njit(**_STEP_OPTIONS)
def columnCuts(heightCoefficients, a, heights, sigmaGrid, levels, tolerance, buffers, cuts, guarded):
    """The cuts of increasing iso-curve a (its heights on the grid) into cuts (J,) as patch + s, its start
    outside [lowPlane, highPlane), the planes that cut it; returns (lowPlane, highPlane, the count flagged in
    guarded). buffers: (slopes, patches, stepped, k0s, k1s, k2s, k3s, rejects as 0 or 1)."""
    slopes, patches, stepped, k0s, k1s, k2s, k3s, rejects = buffers
    planes = len(levels)
    first, last = heights[0], heights[len(heights) - 1]
    nearEnds = 1e-9 * max(1.0, max(abs(first), abs(last)))
    lowPlane = searchLeft(levels, first - nearEnds)
    highPlane = searchRight(levels, last + nearEnds)
    snapping = lowPlane < highPlane and (abs(levels[min(lowPlane, planes - 1)] - first) <= nearEnds
                                         or abs(levels[max(highPlane - 1, 0)] - last) <= nearEnds)
    interpolatedStarts(heights, sigmaGrid, levels, slopes, cuts)
    cutFirst, cutEnd = numba.uint64(lowPlane), numba.uint64(highPlane)
    rejectedCount = newtonStepOnPatches(heightCoefficients, a, levels, cutFirst, cutEnd, tolerance, cuts, patches,
                                        k0s, k1s, k2s, k3s, stepped, rejects)
    guardedCount = 0
    if snapping or rejectedCount:
        guardedCount = settleTheRest(levels, cutFirst, cutEnd, tolerance, snapping, first, last, nearEnds,
                                     heightCoefficients.shape[1], cuts, patches, k0s, k1s, k2s, k3s, stepped,
                                     rejects, guarded, a)
    for j in range(cutFirst, cutEnd):
        cuts[j] = stepped[j]
    return lowPlane, highPlane, guardedCount


@numba.njit(**_STEP_OPTIONS)
def writeChunk(found, lowPlanes, highPlanes, written, allWritten, chunkStart, count, referenceColumn, sigma, valid):
    """A chunk's cuts found (chunk, J) into sigma (J, A) and valid (J, A), along their rows: valid where the plane
    cuts the iso-curve, sigma where the iso-curve was searched (increasing, not the reference column)."""
    for j in range(found.shape[1]):
        row = numba.uint64(j)
        if allWritten:
            for index in range(count):
                a = numba.uint64(chunkStart + index)
                sigma[row, a] = found[index, j]
                valid[row, a] = lowPlanes[index] <= j < highPlanes[index]
        else:
            for index in range(count):
                a = numba.uint64(chunkStart + index)
                if chunkStart + index != referenceColumn:
                    valid[row, a] = lowPlanes[index] <= j < highPlanes[index]
                if written[index]:
                    sigma[row, a] = found[index, j]


@numba.njit(**_OPTIONS)
def increasingColumnCuts(heightCoefficients, gridPatch, gridS, sigmaGrid, levels, tolerance, firstColumn, endColumn,
                         referenceColumn, sigma, valid, guarded, increasing, chunk):
    """Cuts of the iso-curves a in [firstColumn, endColumn) except referenceColumn, into sigma (J, A) as
    patch + s, valid (J, A) and guarded (J, A) (the cuts guardedNewton must still refine: sigma holds their
    np.interp start there); increasing[a] = False and valid[:, a] = False where the heights on the search grid
    do not increase (searched afterwards, column by column; sigma[:, a] left as it was). heightCoefficients
    (A, K, 4), levels non-decreasing (J,). Returns the count of cuts flagged in guarded.

    chunk iso-curves at a time, each in passes over its planes (columnCuts): its heights on the grid, the
    np.interp starts, one Newton step of every plane, then the few cuts that need more (the ends' snapping, two
    more steps, the guarded ones); the chunk's results then go into the (J, A) arrays row by row (writeChunk).
    Indices are cast to unsigned (numba.uint64) where they are not plain counts from 0: numba tests signed ones
    for negative values, which kept every loop here scalar."""
    gridCount, planes = len(gridS), len(levels)
    pieceEnds = gridPieceEnds(gridPatch)
    heights = np.empty(gridCount)
    buffers = (np.empty(gridCount), np.empty(planes), np.empty(planes), np.empty(planes), np.empty(planes),
               np.empty(planes), np.empty(planes), np.empty(planes, np.bool_))
    found = np.empty((chunk, planes))  # each iso-curve's starts, then its cuts
    lowPlanes, highPlanes = np.zeros(chunk, np.int64), np.zeros(chunk, np.int64)
    written = np.zeros(chunk, np.bool_)
    guardedCount = 0
    for chunkStart in range(firstColumn, endColumn, chunk):
        count = min(chunk, endColumn - chunkStart)
        allWritten = True
        for index in range(count):
            a = numba.uint64(chunkStart + index)
            lowPlanes[index], highPlanes[index] = 0, 0  # no plane: valid False
            written[index] = False
            if chunkStart + index == referenceColumn:
                allWritten = False
            elif not gridHeights(heightCoefficients, a, gridPatch, gridS, pieceEnds, heights):
                increasing[a] = False
                allWritten = False
            else:
                written[index] = True
                lowPlanes[index], highPlanes[index], flagged = columnCuts(heightCoefficients, a, heights, sigmaGrid,
                                                                          levels, tolerance, buffers, found[index],
                                                                          guarded)
                guardedCount += flagged
        writeChunk(found, lowPlanes, highPlanes, written, allWritten, chunkStart, count, referenceColumn, sigma, valid)
    return guardedCount


@numba.njit(**_OPTIONS)
def cutPointsRows(coefficients, sigma, valid, referencePoints, referenceColumn, lineStartsY, subtract, firstRow,
                  endRow, cut, lineY, chords, ends):
    """CutPoints.cutPoints for the planes j in [firstRow, endRow): cut (J, A, 3), lineY (J, A) and ends (J, 2),
    each line's first and last sample not NaN; coefficients (A, K, 4, 3), referencePoints (J, 3), chords a buffer
    (A - 1,). The coefficients read through one flat index; the sums from C_u0 toward both ends side by side
    (two independent chains of additions); the NaN beyond an ended line from its end only. lineY: the distances
    d along the lines from C_u0, then each row made y in a pass of its own, lineStartsY[j] + d or, where
    subtract, lineStartsY[j] - d."""
    columnCount = sigma.shape[1]
    patchCount = coefficients.shape[1]
    table = coefficients.reshape(-1)
    nan = math.nan
    forwardCount, backwardCount = columnCount - 1 - referenceColumn, referenceColumn
    common = min(forwardCount, backwardCount)
    for j in range(firstRow, endRow):
        for a in range(columnCount):
            if valid[j, a]:
                at = sigma[j, a]
                patch = min(int(at), patchCount - 1)
                s = at - patch
                k = (a * patchCount + patch) * 12  # coefficients[a, patch, power, axis] at k + 3 * power + axis
                cut[j, a, 0] = ((s * table[k + 9] + table[k + 6]) * s + table[k + 3]) * s + table[k]
                cut[j, a, 1] = ((s * table[k + 10] + table[k + 7]) * s + table[k + 4]) * s + table[k + 1]
                cut[j, a, 2] = ((s * table[k + 11] + table[k + 8]) * s + table[k + 5]) * s + table[k + 2]
            else:
                cut[j, a, 0] = cut[j, a, 1] = cut[j, a, 2] = nan
        for axis in range(3):
            cut[j, referenceColumn, axis] = referencePoints[j, axis]
        for a in range(columnCount - 1):  # np.linalg.norm's sum of squares, in its order
            difference = cut[j, a + 1, 0] - cut[j, a, 0]
            chord = difference * difference
            difference = cut[j, a + 1, 1] - cut[j, a, 1]
            chord += difference * difference
            difference = cut[j, a + 1, 2] - cut[j, a, 2]
            chord += difference * difference
            chords[a] = math.sqrt(chord)
        lineY[j, referenceColumn] = 0.0
        forward = backward = 0.0
        for n in range(common):
            forward += chords[referenceColumn + n]
            lineY[j, referenceColumn + 1 + n] = forward
            backward += chords[referenceColumn - 1 - n]
            lineY[j, referenceColumn - 1 - n] = -backward
        for n in range(common, forwardCount):
            forward += chords[referenceColumn + n]
            lineY[j, referenceColumn + 1 + n] = forward
        for n in range(common, backwardCount):
            backward += chords[referenceColumn - 1 - n]
            lineY[j, referenceColumn - 1 - n] = -backward
        # beyond a missing cut, away from C_u0: a NaN sum stays NaN to the line's end
        low, high = 0, columnCount - 1
        if backward != backward:
            while lineY[j, low] != lineY[j, low]:
                cut[j, low, 0] = cut[j, low, 1] = cut[j, low, 2] = nan
                low += 1
        if forward != forward:
            while lineY[j, high] != lineY[j, high]:
                cut[j, high, 0] = cut[j, high, 1] = cut[j, high, 2] = nan
                high -= 1
        ends[j, 0] = low
        ends[j, 1] = high
        start, row = lineStartsY[j], lineY[j]
        if subtract:
            for a in range(columnCount):
                row[a] = start - row[a]
        else:
            for a in range(columnCount):
                row[a] = start + row[a]


@numba.njit(**_OPTIONS)
def finiteEnds(y):
    """(first, last): the first and the last finite sample of y, last <= first where fewer than 2 are."""
    first, last = 0, len(y) - 1
    while first <= last and not math.isfinite(y[first]):
        first += 1
    while last > first and not math.isfinite(y[last]):
        last -= 1
    return first, last


@numba.njit(**_OPTIONS)
def risesBetween(y, first, last, sign):
    """Whether y * sign is non-decreasing (and not NaN) from first to last: every comparison made, no early
    exit, so that it vectorizes."""
    rising = 0
    for n in range(first, last):
        rising += y[n + 1] * sign >= y[n] * sign
    return rising == last - first


@numba.njit(**_OPTIONS)
def rasterColumns(lineY, points, ys, firstColumn, endColumn, mapping, covered):
    """Raster.raster for the image columns c in [firstColumn, endColumn), each along its line c: every pixel of these
    columns of mapping (rows, columns, 3) and covered (rows, columns), NaN and False off the line (the arrays
    are made empty: filling them first would write them twice); lineY (C, S), points (C, S, 3) the cut points.
    Where y * sign never decreases along the line (as on a flattening's lines), the rows are taken in its
    order and each row's interval is found from a guess carried from row to row, the branches of its check
    then predictable; elsewhere the rows go down the image and the interval is walked from the previous row's.
    A pixel is inside its line within 1e-9 mm of the line's ends (Raster.END_TOLERANCE_MM)."""
    rows = len(ys)
    nan = math.nan
    rowStep = abs(ys[1] - ys[0]) if rows > 1 else 1.0
    for c in range(firstColumn, endColumn):
        y = lineY[c]
        first, last = finiteEnds(y)
        low, high = 0, 0
        sign, yMin, yMax = 1.0, 0.0, 0.0
        if last > first:  # at least 2 finite samples, the samples between them finite or not
            sign = -1.0 if y[first] > y[last] else 1.0
            lowEnd, highEnd = y[first] * sign, y[last] * sign
            yMin = sign * (lowEnd if sign > 0 else highEnd)
            yMax = sign * (highEnd if sign > 0 else lowEnd)
            low = searchLeft(ys, yMin - 1e-9)  # the rows inside the line
            high = max(searchRight(ys, yMax + 1e-9), low)
        for row in range(low):
            mapping[row, c, 0] = mapping[row, c, 1] = mapping[row, c, 2] = nan
            covered[row, c] = False
        for row in range(high, rows):
            mapping[row, c, 0] = mapping[row, c, 1] = mapping[row, c, 2] = nan
            covered[row, c] = False
        if high == low:
            continue
        flipped = sign < 0
        rising = risesBetween(y, first, last, sign)
        node = first
        lastBelow = first - 1  # the last sample whose y * sign <= the row's: first - 1 for none
        guess, rate = first - 1.0, 0.0  # lastBelow's guess, as a fractional sample, and its change a row
        for step in range(high - low):
            row = high - 1 - step if flipped and rising else low + step
            query = ys[row]
            key = query * sign
            if rising:
                # The same interval as the walk: on increasing y * sign, it is the only one that stops the walk.
                guess += rate
                if not guess >= first - 1.0:
                    guess = first - 1.0
                elif guess > last:
                    guess = float(last)
                guessed = lastBelow = int(guess)
                while lastBelow < last and y[lastBelow + 1] * sign <= key:
                    lastBelow += 1
                while lastBelow >= first and y[lastBelow] * sign > key:
                    lastBelow -= 1
                node = min(max(lastBelow, first), last - 1)
                if lastBelow != guessed or step == 0:  # the guess again, from the spacing of the samples here
                    lowKey = y[node] * sign
                    spacing = y[node + 1] * sign - lowKey
                    if spacing > 0:
                        rate = rowStep / spacing
                        guess = node + (key - lowKey) / spacing
            else:
                # the interval [node, node + 1] of y (made increasing) that holds the query, held at the ends
                while node < last - 1 and key >= y[node + 1] * sign:
                    node += 1
                while node > first and key < y[node] * sign:
                    node -= 1
            lowNode, highNode = (node + 1, node) if flipped else (node, node + 1)
            lowY, highY = y[lowNode], y[highNode]
            atLow = query < yMin or query == lowY
            atHigh = query >= yMax
            for axis in range(3):
                lowPoint = points[c, lowNode, axis]
                highPoint = points[c, highNode, axis]
                if atHigh:
                    mapping[row, c, axis] = highPoint
                elif atLow:
                    mapping[row, c, axis] = lowPoint
                else:
                    mapping[row, c, axis] = (highPoint - lowPoint) / (highY - lowY) * (query - lowY) + lowPoint
            covered[row, c] = True


@numba.njit(**_OPTIONS)
def centeredPoints(points, centered):
    """ReferenceCurve.mainAxis's centered = points - points.mean(axis=0), points (J, 3), in one pass: into
    centered (J, 3)."""
    count = points.shape[0]
    mean = np.zeros(3)
    for index in range(count):
        for axis in range(3):
            mean[axis] += points[index, axis]
    for axis in range(3):
        mean[axis] /= count
    for index in range(count):
        for axis in range(3):
            centered[index, axis] = points[index, axis] - mean[axis]
