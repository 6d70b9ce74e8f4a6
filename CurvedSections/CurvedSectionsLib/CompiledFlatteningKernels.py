"""The numba kernels of Flattening's free-form fast paths (imported only where numba is installed, through
CompiledSampling.flatteningKernels; Flattening keeps its numpy path otherwise).

Module-level functions, so that numba caches their machine code on disk (cache=True). Each computes the
numpy fast path's arithmetic in the same order (no fused multiply-add: fastmath off), one iso-curve, plane or
image column at a time instead of one array pass at a time: the results equal the numpy path's bit for bit
(Testing/test_FlatteningFastPath.py runs every comparison with and without them). error_model="numpy": a
division by zero gives inf or NaN as numpy's does (under np.errstate(divide="ignore")), not an exception.

- increasingColumnCuts: _cutsOfIncreasingColumns for a range of iso-curves: their heights n . S on the search
  grid, whether they increase, np.interp's start of every cut, its Newton steps on its patch, the ends'
  snapping; the few cuts these steps do not settle are flagged for _guardedNewton (numpy, as before).
- cutPointsRows: cutPoints for a range of planes: the cut points, the chords, the distances along the lines
  from C_u0, the points beyond an ended line set to NaN.
- rasterColumns: _raster for a range of image columns, each along its own line.
"""

import math

import numba
import numpy as np

_OPTIONS = dict(nogil=True, cache=True, error_model="numpy")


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
def increasingColumnCuts(heightCoefficients, gridPatch, gridS, sigmaGrid, levels, tolerance, firstColumn, endColumn,
                         referenceColumn, heights, starts, sigma, valid, guarded, increasing):
    """Cuts of the iso-curves a in [firstColumn, endColumn) except referenceColumn, into sigma (J, A) as
    patch + s, valid (J, A) and guarded (J, A) (the cuts _guardedNewton must still refine: sigma holds their
    np.interp start there); increasing[a] = False and valid[:, a] = False where the heights on the search grid
    do not increase (searched afterwards, column by column). heightCoefficients (A, K, 4), levels
    non-decreasing (J,); heights (B,) and starts (endColumn - firstColumn, J) are buffers. Returns the count of
    cuts flagged in guarded.

    Two loops: iso-curve by iso-curve, the np.interp starts of all planes (the interval walk's branches are
    hard to predict: apart from it, the steps of consecutive cuts overlap in the processor); then plane by
    plane, their Newton steps, so that the writes into the (J, A) arrays run along their rows (each write of
    a column would reach another page: three times slower). One function without helpers: numba's inlined
    helpers returning tuples made such loops several times slower."""
    gridCount = len(gridS)
    planes = len(levels)
    patchCount = heightCoefficients.shape[1]
    count = endColumn - firstColumn
    isActive, snapping = np.zeros(count, np.bool_), np.zeros(count, np.bool_)
    lowPlanes, highPlanes = np.zeros(count, np.int64), np.zeros(count, np.int64)
    firsts, lasts, nearEndsOf = np.zeros(count), np.zeros(count), np.zeros(count)
    for index in range(count):
        a = firstColumn + index
        if a == referenceColumn:
            continue
        rising = True  # _CutSearch.heightsOnGrid, and whether the heights increase
        for b in range(gridCount):
            k = gridPatch[b]
            s = gridS[b]
            heights[b] = ((heightCoefficients[a, k, 3] * s + heightCoefficients[a, k, 2]) * s
                          + heightCoefficients[a, k, 1]) * s + heightCoefficients[a, k, 0]
            if b > 0 and not heights[b] > heights[b - 1]:
                rising = False
        if not rising:
            increasing[a] = False
            for j in range(planes):
                valid[j, a] = False
            continue
        first, last = heights[0], heights[gridCount - 1]
        nearEnds = 1e-9 * max(1.0, max(abs(first), abs(last)))
        lowPlane = searchLeft(levels, first - nearEnds)
        highPlane = searchRight(levels, last + nearEnds)
        isActive[index] = True
        lowPlanes[index], highPlanes[index] = lowPlane, highPlane
        firsts[index], lasts[index], nearEndsOf[index] = first, last, nearEnds
        snapping[index] = lowPlane < highPlane and (abs(levels[min(lowPlane, planes - 1)] - first) <= nearEnds
                                                    or abs(levels[max(highPlane - 1, 0)] - last) <= nearEnds)
        node = 0  # np.interp(levels, heights, sigmaGrid), in its arithmetic, the interval walked from plane to plane
        for j in range(planes):
            level = levels[j]
            if level != level:
                start = level
            elif level < first:
                start = sigmaGrid[0]
            elif level > last:
                start = sigmaGrid[gridCount - 1]
            else:
                while node < gridCount - 1 and heights[node + 1] <= level:
                    node += 1
                while node > 0 and heights[node] > level:
                    node -= 1
                if node == gridCount - 1 or heights[node] == level:
                    start = sigmaGrid[node]
                else:
                    slope = (sigmaGrid[node + 1] - sigmaGrid[node]) / (heights[node + 1] - heights[node])
                    start = slope * (level - heights[node]) + sigmaGrid[node]
                    if start != start:  # np.interp's other direction
                        start = slope * (level - heights[node + 1]) + sigmaGrid[node + 1]
                        if start != start and sigmaGrid[node] == sigmaGrid[node + 1]:
                            start = sigmaGrid[node]
            starts[index, j] = start
    guardedCount = 0
    for j in range(planes):
        level = levels[j]
        for index in range(count):
            if not isActive[index]:
                continue
            a = firstColumn + index
            start = starts[index, j]
            inside = lowPlanes[index] <= j < highPlanes[index]
            valid[j, a] = inside
            if not inside:
                sigma[j, a] = start
                continue
            # One Newton step on the start's patch
            patch = min(int(start), patchCount - 1)
            s = start - patch
            c0, c1 = heightCoefficients[a, patch, 0], heightCoefficients[a, patch, 1]
            c2, c3 = heightCoefficients[a, patch, 2], heightCoefficients[a, patch, 3]
            residual = ((c3 * s + c2) * s + c1) * s + c0 - level
            stepped = s - residual / ((3.0 * c3 * s + 2.0 * c2) * s + c1)
            converged = abs(residual) < tolerance
            rejected = not (converged or (abs(((c3 * stepped + c2) * stepped + c1) * stepped + c0 - level) < tolerance
                                          and abs(stepped - 0.5) <= 0.5))
            if converged:
                stepped = s
            stepped = patch + stepped
            if snapping[index]:  # the planes snapped onto the curve's ends, at t = 0 and tMax exactly
                first, last, nearEnds = firsts[index], lasts[index], nearEndsOf[index]
                onFirst = abs(level - first) <= nearEnds
                onLast = abs((first if onFirst else level) - last) <= nearEnds
                if onFirst:
                    stepped = 0.0
                if onLast:
                    stepped = float(patchCount)
                if onFirst or onLast:
                    rejected = False
            if rejected:  # two more Newton steps where one was not enough
                part = stepped - patch
                for _ in range(2):
                    part = part - (((c3 * part + c2) * part + c1) * part + c0 - level) \
                        / ((3.0 * c3 * part + 2.0 * c2) * part + c1)
                    if abs(((c3 * part + c2) * part + c1) * part + c0 - level) < tolerance \
                            and abs(part - 0.5) <= 0.5:
                        stepped = patch + part
                        rejected = False
                        break
            if rejected:
                guarded[j, a] = True
                guardedCount += 1
                sigma[j, a] = start
            else:
                sigma[j, a] = stepped
    return guardedCount


@numba.njit(**_OPTIONS)
def cutPointsRows(coefficients, sigma, valid, referencePoints, referenceColumn, firstRow, endRow, cut, distances,
                  chords):
    """cutPoints for the planes j in [firstRow, endRow): cut (J, A, 3) and distances (J, A); coefficients
    (A, K, 4, 3), referencePoints (J, 3), chords a buffer (A - 1,)."""
    columnCount = sigma.shape[1]
    patchCount = coefficients.shape[1]
    nan = math.nan
    for j in range(firstRow, endRow):
        for a in range(columnCount):
            if a == referenceColumn:
                for axis in range(3):
                    cut[j, a, axis] = referencePoints[j, axis]
            elif not valid[j, a]:
                for axis in range(3):
                    cut[j, a, axis] = nan
            else:
                patch = min(int(sigma[j, a]), patchCount - 1)
                s = sigma[j, a] - patch
                for axis in range(3):
                    cut[j, a, axis] = ((s * coefficients[a, patch, 3, axis] + coefficients[a, patch, 2, axis]) * s
                                       + coefficients[a, patch, 1, axis]) * s + coefficients[a, patch, 0, axis]
        for a in range(columnCount - 1):  # np.linalg.norm's sum of squares, in its order
            difference = cut[j, a + 1, 0] - cut[j, a, 0]
            chord = difference * difference
            difference = cut[j, a + 1, 1] - cut[j, a, 1]
            chord += difference * difference
            difference = cut[j, a + 1, 2] - cut[j, a, 2]
            chord += difference * difference
            chords[a] = math.sqrt(chord)
        distances[j, referenceColumn] = 0.0
        total = 0.0
        for a in range(referenceColumn + 1, columnCount):
            total += chords[a - 1]
            distances[j, a] = total
        total = 0.0
        for a in range(referenceColumn - 1, -1, -1):
            total += chords[a]
            distances[j, a] = -total
        for a in range(columnCount):  # beyond a missing cut, away from C_u0
            if distances[j, a] != distances[j, a]:
                for axis in range(3):
                    cut[j, a, axis] = nan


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
    """_raster for the image columns c in [firstColumn, endColumn), each along its line c: every pixel of these
    columns of mapping (rows, columns, 3) and covered (rows, columns), NaN and False off the line (the arrays
    are made empty: filling them first would write them twice); lineY (C, S), points (C, S, 3) the cut points.
    Where y * sign never decreases along the line (as on a flattening's lines), the rows are taken in its
    order and each row's interval is found from a guess carried from row to row, the branches of its check
    then predictable; elsewhere the rows go down the image and the walk is the first version's."""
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
