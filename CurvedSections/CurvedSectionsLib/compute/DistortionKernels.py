"""The numba kernels of Distortion's fast paths (imported only where numba is installed, through
Backend.distortionKernels; Distortion keeps its numpy path otherwise).

Module-level functions, so that numba caches their machine code on disk (cache=True). They compute the numpy
path's formulas a row at a time instead of an array pass at a time; Testing/test_DistortionFastPath.py compares
both with a plain reference to 1e-9 relative. error_model="numpy": a division by zero gives inf or NaN as
numpy's does, not an exception.

- distortionRows: Distortion.distortionMaps for a range of image rows: Mapping.centralDifferences of the
  mapping's coordinates along both image axes, the first fundamental form (e, f, g), its singular values and
  the three measures, NaN off the covered pixels. Each divided difference is computed once (the forward one of
  a row is the backward one of the next), and the loops run on one row's coordinates copied into (3, columns)
  buffers, so that LLVM vectorizes them: seven divisions and four square roots a pixel are most of the time.
  Measured: without the measures' square roots and division the kernel still takes 70 % of its time (the six
  divisions by stepMm, the loads of the interleaved coordinates); filling the differences while loading the rows
  gained nothing.
- summaryValues: the values Distortion.distortionSummary reduces: each measure's finite values in row-major
  order (numpy's boolean indexing order, so that numpy's pairwise mean of them is the same sum), those of the
  pixels within the band, and their maxima; one pass over the maps, three measures, about 10 cycles a pixel.
  Measured slower: a version that summed the values instead of writing them (not numpy's sum then), one that
  also kept the values above a sampled threshold for the percentile; and two threads on halves of the rows
  were no faster on 2 cores.
- pixelAreaRows and gridQuadAreaRows: the coverage's areas (flattening.Coverage.pixelAreasMm2, each covered
  pixel's footprint on the surface, and CoonsMesh.gridAreaMm2, the mesh's area), their numpy paths' operations in
  their order: the same bits, in one pass instead of some twenty array passes and masked copies (together 60 to
  120 ms of CPU of a 513 x 513 refined section on the numpy paths, about 2 ms compiled).
"""

import math

import numba
import numpy as np

_OPTIONS = dict(nogil=True, cache=True, error_model="numpy")


# Long: one function, because its loops share rolling row buffers that numba keeps in registers and vectorizes;
# split into calls, they were not.
@numba.njit(**_OPTIONS)
def distortionRows(mapping, covered, stepMm, firstRow, endRow, maps):
    """maps[r] (columns, 3) for r in [firstRow, endRow): area ratio, angular distortion and length ratio across
    the lines of mapping (rows, columns, 3) float64, NaN where covered (rows, columns) is False.

    Where a difference is one-sided (the first and last rows and columns), both of its sides are that one
    difference d: (d + d) * 0.5 is d, or not finite when d is (then d is taken) or when d + d overflows (then
    d is taken too), so one branch-free formula covers every pixel."""
    rows, columns = mapping.shape[0], mapping.shape[1]
    if columns == 0 or endRow <= firstRow:
        return
    inf, nan = np.inf, np.nan
    current, following = np.empty((3, columns)), np.empty((3, columns))
    forward, backward = np.empty((3, columns)), np.empty((3, columns))
    steps = np.empty((3, columns + 1))  # steps[k, c + 1]: the difference from column c to c + 1, both ends doubled
    measures = np.empty((3, columns))
    for c in range(columns):
        for k in range(3):
            following[k, c] = mapping[firstRow, c, k]
    if firstRow > 0:
        for c in range(columns):
            for k in range(3):
                current[k, c] = mapping[firstRow - 1, c, k]
        for k in range(3):
            for c in range(columns):
                forward[k, c] = (following[k, c] - current[k, c]) / stepMm
    for r in range(firstRow, endRow):
        forward, backward = backward, forward  # the previous row's forward differences: this row's backward ones
        current, following = following, current  # this row's coordinates; following is filled below where read
        if r < rows - 1:
            for c in range(columns):
                for k in range(3):
                    following[k, c] = mapping[r + 1, c, k]
            for k in range(3):
                for c in range(columns):
                    forward[k, c] = (following[k, c] - current[k, c]) / stepMm
            if r == 0:
                for k in range(3):
                    for c in range(columns):
                        backward[k, c] = forward[k, c]
        elif r > 0:
            for k in range(3):
                for c in range(columns):
                    forward[k, c] = backward[k, c]
        else:  # a single row: no difference along the lines
            for k in range(3):
                for c in range(columns):
                    forward[k, c] = nan
                    backward[k, c] = nan
        for k in range(3):
            if columns == 1:
                steps[k, 0] = steps[k, 1] = nan
            else:
                for c in range(columns - 1):
                    steps[k, c + 1] = (current[k, c + 1] - current[k, c]) / stepMm
                steps[k, 0] = steps[k, 1]
                steps[k, columns] = steps[k, columns - 1]
        for c in range(columns):
            # Mapping.centralDifferences: (forward + backward) * 0.5 where finite, else the forward difference
            # where finite, else the backward one
            after, before = steps[0, c + 1], steps[0, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            a0 = central if abs(central) < inf else other
            after, before = steps[1, c + 1], steps[1, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            a1 = central if abs(central) < inf else other
            after, before = steps[2, c + 1], steps[2, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            a2 = central if abs(central) < inf else other
            after, before = forward[0, c], backward[0, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            b0 = central if abs(central) < inf else other
            after, before = forward[1, c], backward[1, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            b1 = central if abs(central) < inf else other
            after, before = forward[2, c], backward[2, c]
            central, other = (after + before) * 0.5, after if abs(after) < inf else before
            b2 = central if abs(central) < inf else other
            # Distortion's formulas in their order; np.maximum(x, 0.0) keeps NaN
            e = a0 * a0 + a1 * a1 + a2 * a2
            f = a0 * b0 + a1 * b1 + a2 * b2
            g = b0 * b0 + b1 * b1 + b2 * b2
            half = (e - g) / 2
            square = half * half + f * f
            root = math.sqrt(0.0 if square < 0.0 else square)
            larger = (e + g) / 2 + root
            smaller = (e + g) / 2 - root
            sigma1 = math.sqrt(0.0 if larger < 0.0 else larger)
            sigma2 = math.sqrt(0.0 if smaller < 0.0 else smaller)
            measures[0, c] = sigma1 * sigma2
            measures[1, c] = sigma1 / sigma2
            measures[2, c] = math.sqrt(e)
        out, keep = maps[r], covered[r]
        for c in range(columns):  # selects, not branches: about 5% faster
            out[c, 0] = measures[0, c] if keep[c] else nan
            out[c, 1] = measures[1, c] if keep[c] else nan
            out[c, 2] = measures[2, c] if keep[c] else nan


@numba.njit(**_OPTIONS)
def summaryValues(maps, inBand, firstRow, endRow, overall, overallStart, band, bandStart, counts, maxima):
    """For each measure k of maps (rows, columns, 3), over the rows [firstRow, endRow): its finite values into
    overall[k, overallStart:overallStart + counts[1, k]] and those of the pixels where inBand (rows, columns)
    into band[k, bandStart:bandStart + counts[0, k]], in row-major order; maxima[0, k] and maxima[1, k] their
    maxima (-inf where there are none). The buffers must hold every pixel of these rows (overall) and every
    one of them within the band (band) from their starts."""
    columns = maps.shape[1]
    inf = np.inf
    count0 = count1 = count2 = overallStart
    inBand0 = inBand1 = inBand2 = bandStart
    max0 = max1 = max2 = -inf
    bandMax0 = bandMax1 = bandMax2 = -inf
    for r in range(firstRow, endRow):
        for c in range(columns):
            value0, value1, value2 = maps[r, c, 0], maps[r, c, 1], maps[r, c, 2]
            finite0, finite1, finite2 = abs(value0) < inf, abs(value1) < inf, abs(value2) < inf
            # written whether finite or not, kept by counting it: no branch on the values
            overall[0, count0] = value0
            overall[1, count1] = value1
            overall[2, count2] = value2
            count0 += 1 if finite0 else 0
            count1 += 1 if finite1 else 0
            count2 += 1 if finite2 else 0
            max0 = max(max0, value0 if finite0 else -inf)
            max1 = max(max1, value1 if finite1 else -inf)
            max2 = max(max2, value2 if finite2 else -inf)
            if inBand[r, c]:
                band[0, inBand0] = value0
                band[1, inBand1] = value1
                band[2, inBand2] = value2
                inBand0 += 1 if finite0 else 0
                inBand1 += 1 if finite1 else 0
                inBand2 += 1 if finite2 else 0
                bandMax0 = max(bandMax0, value0 if finite0 else -inf)
                bandMax1 = max(bandMax1, value1 if finite1 else -inf)
                bandMax2 = max(bandMax2, value2 if finite2 else -inf)
    counts[0, 0], counts[0, 1], counts[0, 2] = inBand0 - bandStart, inBand1 - bandStart, inBand2 - bandStart
    counts[1, 0], counts[1, 1], counts[1, 2] = count0 - overallStart, count1 - overallStart, count2 - overallStart
    maxima[0, 0], maxima[0, 1], maxima[0, 2] = bandMax0, bandMax1, bandMax2
    maxima[1, 0], maxima[1, 1], maxima[1, 2] = max0, max1, max2


@numba.njit(inline="always", **_OPTIONS)
def _difference(mapping, r, c, rBefore, cBefore, rAfter, cAfter, hasAfter, hasBefore):
    """Coverage._differences at pixel (r, c) between its neighbours before and after it (indices clamped at the
    edges; hasAfter, hasBefore: whether they exist): (d0, d1, d2, whether there is one). Central where both steps
    have a finite first coordinate, else the one that has."""
    inf = np.inf
    a0 = mapping[rAfter, cAfter, 0] - mapping[r, c, 0]
    a1 = mapping[rAfter, cAfter, 1] - mapping[r, c, 1]
    a2 = mapping[rAfter, cAfter, 2] - mapping[r, c, 2]
    b0 = mapping[r, c, 0] - mapping[rBefore, cBefore, 0]
    b1 = mapping[r, c, 1] - mapping[rBefore, cBefore, 1]
    b2 = mapping[r, c, 2] - mapping[rBefore, cBefore, 2]
    hasA, hasB = hasAfter and abs(a0) < inf, hasBefore and abs(b0) < inf
    both = hasA and hasB
    return ((a0 + b0) * 0.5 if both else (a0 if hasA else b0), (a1 + b1) * 0.5 if both else (a1 if hasA else b1),
            (a2 + b2) * 0.5 if both else (a2 if hasA else b2), hasA or hasB)


@numba.njit(**_OPTIONS)
def pixelAreaRows(mapping, covered, stepMm, firstRow, endRow, areas):
    """areas[r] for r in [firstRow, endRow): Coverage.pixelAreasMm2 of mapping (rows, columns, 3) float64, its
    operations in their order (the same bits): |dP/dx x dP/dy|, or one difference's length times stepMm where the
    other is NaN, stepMm^2 where both are; 0 where covered is False. The neighbours' indices are clamped at the
    edges (a step of 0 there, not used), so that the loop has no branch but the selects."""
    rows, columns = mapping.shape[0], mapping.shape[1]
    for r in range(firstRow, endRow):
        up, down = max(r - 1, 0), min(r + 1, rows - 1)
        for c in range(columns):
            left, right = max(c - 1, 0), min(c + 1, columns - 1)
            x0, x1, x2, hasX = _difference(mapping, r, c, r, left, r, right, c < columns - 1, c > 0)
            y0, y1, y2, hasY = _difference(mapping, r, c, up, c, down, c, r < rows - 1, r > 0)
            p = x1 * y2 - x2 * y1
            q = x2 * y0 - x0 * y2
            t = x0 * y1 - x1 * y0
            area = math.sqrt(p * p + q * q + t * t)
            area = area if hasY else math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) * stepMm
            area = area if hasX else (math.sqrt(y0 * y0 + y1 * y1 + y2 * y2) * stepMm if hasY else stepMm * stepMm)
            areas[r, c] = area if covered[r, c] else 0.0


@numba.njit(**_OPTIONS)
def _crossNorm(a, b, c):
    """|(b - a) x (c - a)| of three points' coordinates, numpy's cross product and norm in their order."""
    u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    v0, v1, v2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    x = u1 * v2 - u2 * v1
    y = u2 * v0 - u0 * v2
    z = u0 * v1 - u1 * v0
    return math.sqrt(x * x + y * y + z * z)


@numba.njit(**_OPTIONS)
def gridQuadAreaRows(points, firstRow, endRow, areas):
    """areas[r, c] for quad rows r in [firstRow, endRow): CoonsMesh.gridAreaMm2's two triangles of the quad
    P[r, c], P[r, c + 1], P[r + 1, c + 1], P[r + 1, c], in its operations' order (the same bits)."""
    columns = points.shape[1]
    for r in range(firstRow, endRow):
        for c in range(columns - 1):
            a, b, c1, d = points[r, c], points[r, c + 1], points[r + 1, c + 1], points[r + 1, c]
            areas[r, c] = 0.5 * (_crossNorm(a, b, c1) + _crossNorm(a, c1, d))
