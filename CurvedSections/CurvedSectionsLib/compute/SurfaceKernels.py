"""The numba kernels of CoonsSurface's mesh grid and fold check (imported only where numba is installed, through
Backend.surfaceKernels; CoonsSurface keeps its numpy path otherwise).

Module-level functions, so that numba caches their machine code on disk (cache=True). error_model="numpy": a
division by zero gives inf or NaN as numpy's does, not an exception.

- gridRows: the points of a range of mesh rows from the iso-curves' polynomials (IsoCurves.coefficients, laid
  out by gridPlanes as a row of points holds them), by Horner's rule; IsoCurves.grid sums the same powers of s
  with einsum: the same points to round-off (about 1e-13 mm), in one pass instead of a product and a copy per
  patch.
- turnedQuadCounts: the fold check's count of the quads of a range of rows of one patch that face over 90
  degrees away from a neighbour in the patch, the same counts as the numpy path's (below); each quad's normal
  computed once, on rolling rows, instead of some twenty array passes. Of its time (about 7 ns a quad on this
  2 GHz machine), the normals take half (reading the interleaved points costs as much as their arithmetic), the
  two sign tests a quad the rest.
- isoCurveCoefficients: CoonsSurface.isoCurves' polynomials from the curves' points at u, in one pass (the
  numpy path's broadcast sums in their order).
- isoCurvePoints, isoCurveArcLengths, isoCurveNormals, isoCurveAlongNormal, isoCurveLevelCrossings,
  tangentialTurns: the flattening's steps along the reference curve C_u0 on its iso-curves
  (Flattening.referenceCurve, _checkPlanesCutAcross, lineOrigins and its guarded Newton steps,
  transversalTangent, flattenReferenceCurve), point by point instead of some hundred array passes on a few
  thousand points; under Backend's switch. These and isoCurveCoefficients compute their numpy paths'
  operations in the same order: the same bits (Testing/test_FlatteningFastPath.py compares both paths with the
  first versions).

Whether two quads face away from each other is the sign of the dot product of their unit normals, which the
numpy path computes as n / |n| (three divisions and a square root a quad). The sign of the plain dot product
d = n . m is the same wherever |d| > 1e-12 |n| |m|: rounding moves the unit normals' dot product by less than
about 12 units of the last place (2.7e-15) of |n| |m| (each term by a few, and the terms' magnitudes sum to at
most |n| |m|), and d by less than 3. Only the rare pairs closer to perpendicular than that (and the NaN or zero
normals of degenerate quads) are decided by the numpy path's own operations (exactFaceAway), so the counts
equal the numpy path's exactly. The normals of a row and the signs of its pairs are computed in loops without
branches, on vectors, which count the unsure pairs: only a row's pairs with some are gone over again. The square
roots and divisions the unit normals take were half of the kernel's time.

The ruled section's grid and surface mesh (RuledSurface.ruledSurfaceGrid, RuledSurfaceGrid.surfacePointsClamped_RAS,
MrmlAdapters.gridPolyData) have kernels here too: ruledGridRows, clampedRulingRows, validQuadCount and
validQuadTriangles: the same masks and cells as the numpy paths, the same points to round-off (tested to 1e-9);
with a rotated ruling, the numpy path's masked copies, repeats and boolean indexing took 8 ms of an 18 ms update.
"""

import math

import numba
import numpy as np

_OPTIONS = dict(nogil=True, cache=True, error_model="numpy")


@numba.njit(**_OPTIONS)
def gridPlanes(coefficients):
    """gridRows' planes (K, 4, A * 3) from the iso-curves' coefficients (A, K, 4, 3) (numpy's transposed copy
    took five times as long)."""
    columns, patches = coefficients.shape[0], coefficients.shape[1]
    planes = np.empty((patches, 4, columns * 3))
    for column in range(columns):
        for patch in range(patches):
            for power in range(4):
                for axis in range(3):
                    planes[patch, power, 3 * column + axis] = coefficients[column, patch, power, axis]
    return planes


@numba.njit(**_OPTIONS)
def gridRows(planes, patches, local, firstRow, endRow, points):
    """points[r, j] = sum_p planes[patches[r], p, j] local[r]^p (Horner) for r in firstRow..endRow; planes
    (K, 4, A * 3): the iso-curves' polynomials (IsoCurves.coefficients (A, K, 4, 3)) of each patch and power,
    x, y, z of the A iso-curves in turn, as points (R, A * 3) holds them: one contiguous, vectorized loop a row
    (reading the coefficients (A, K, 4, 3) in place, a gather of 4 values a coordinate, took twice as long)."""
    width = points.shape[1]
    for row in range(firstRow, endRow):
        patch = patches[row]
        s = local[row]
        c0, c1, c2, c3 = planes[patch, 0], planes[patch, 1], planes[patch, 2], planes[patch, 3]
        out = points[row]
        for index in range(width):
            out[index] = ((c3[index] * s + c2[index]) * s + c1[index]) * s + c0[index]


@numba.njit(**_OPTIONS)
def isoCurveCoefficients(curvePoints, f0u, f1u, starts, ends, blend0, blend1, side0, side1, boundary, coefficients):
    """CoonsSurface.isoCurves' polynomials, its numpy path's operations in their order: D_k = (C_k(u) - f0u C_k(0))
    - f1u C_k(1) and coefficients[a, k, p] = ((blend0[p] D_k + blend1[p] D_k+1) + f0u side0[k, p]) + f1u
    side1[k, p]; curvePoints (A, n * 3) the C_k(u[a]), starts and ends (n * 3,), boundary (n * 3,) a buffer,
    coefficients (A, K, 4, 3)."""
    columns, patches = coefficients.shape[0], coefficients.shape[1]
    rows = coefficients.reshape(columns, patches * 12)
    pieces0, pieces1 = side0.ravel(), side1.ravel()
    for column in range(columns):
        weight0, weight1 = f0u[column], f1u[column]
        for index in range(boundary.shape[0]):
            boundary[index] = (curvePoints[column, index] - weight0 * starts[index]) - weight1 * ends[index]
        row = rows[column]
        for patch in range(patches):
            for power in range(4):
                low, high = blend0[power], blend1[power]
                for axis in range(3):
                    index = 12 * patch + 3 * power + axis
                    row[index] = (((boundary[3 * patch + axis] * low + boundary[3 * patch + 3 + axis] * high)
                                   + weight0 * pieces0[index]) + weight1 * pieces1[index])


@numba.njit(**_OPTIONS)
def isoCurvePatch(innerKnotsMm, t):
    """IsoCurves.patchAndLocal's patch: np.searchsorted(innerKnotsMm, t, side="right") (NaN after every knot)."""
    if math.isnan(t):
        return innerKnotsMm.shape[0]
    patch = 0
    while patch < innerKnotsMm.shape[0] and innerKnotsMm[patch] <= t:
        patch += 1
    return patch


@numba.njit(**_OPTIONS)
def isoCurveCoordinate(coefficients, column, patch, s, axis):
    """One coordinate of IsoCurves.evaluateLocal: ((c3 s + c2) s + c1) s + c0."""
    return (((coefficients[column, patch, 3, axis] * s + coefficients[column, patch, 2, axis]) * s
             + coefficients[column, patch, 1, axis]) * s + coefficients[column, patch, 0, axis])


@numba.njit(**_OPTIONS)
def isoCurvePoints(coefficients, column, innerKnotsMm, knotsMm, lengthsMm, t, points):
    """points[i] = IsoCurves.evaluate(column, t[i])."""
    for index in range(t.shape[0]):
        patch = isoCurvePatch(innerKnotsMm, t[index])
        s = (t[index] - knotsMm[patch]) / lengthsMm[patch]
        for axis in range(3):
            points[index, axis] = isoCurveCoordinate(coefficients, column, patch, s, axis)


@numba.njit(**_OPTIONS)
def isoCurveArcLengths(coefficients, column, innerKnotsMm, knotsMm, lengthsMm, t, arcLengths):
    """arcLengths[i]: the length of the polyline of iso-curve column's points at t[0..i] (the flattening's iso-curve arc lengths:
    chords sqrt((dx dx + dy dy) + dz dz), summed in order from 0)."""
    x0 = y0 = z0 = 0.0
    for index in range(t.shape[0]):
        patch = isoCurvePatch(innerKnotsMm, t[index])
        s = (t[index] - knotsMm[patch]) / lengthsMm[patch]
        x = isoCurveCoordinate(coefficients, column, patch, s, 0)
        y = isoCurveCoordinate(coefficients, column, patch, s, 1)
        z = isoCurveCoordinate(coefficients, column, patch, s, 2)
        if index == 0:
            arcLengths[0] = 0.0
        else:
            dx, dy, dz = x - x0, y - y0, z - z0
            arcLengths[index] = arcLengths[index - 1] + math.sqrt((dx * dx + dy * dy) + dz * dz)
        x0, y0, z0 = x, y, z


@numba.njit(**_OPTIONS)
def isoCurveAcross(coefficients, patch, s, deltaU, axis):
    """(S_2 - S_1) / deltaU, one coordinate: the finite difference across the iso-curves 1 and 2."""
    return (isoCurveCoordinate(coefficients, 2, patch, s, axis)
            - isoCurveCoordinate(coefficients, 1, patch, s, axis)) / deltaU


@numba.njit(**_OPTIONS)
def isoCurveAlong(coefficients, patch, s, length, axis):
    """dS_0/dt, one coordinate, as IsoCurves.derivativeLocal: (((c3 3) s + c2 2) s + c1) / length."""
    return (((coefficients[0, patch, 3, axis] * 3.0) * s + coefficients[0, patch, 2, axis] * 2.0) * s
            + coefficients[0, patch, 1, axis]) / length


@numba.njit(**_OPTIONS)
def isoCurveNormals(coefficients, innerKnotsMm, knotsMm, lengthsMm, t, deltaU, points, normals):
    """points[i] = iso-curve 0 at t[i] and normals[i] = the flattening's iso-curve normals there: (S_2 - S_1) / deltaU
    x dS_0/dt (np.cross's products and differences), divided by its length (NaN where it is 0)."""
    for index in range(t.shape[0]):
        patch = isoCurvePatch(innerKnotsMm, t[index])
        length = lengthsMm[patch]
        s = (t[index] - knotsMm[patch]) / length
        for axis in range(3):
            points[index, axis] = isoCurveCoordinate(coefficients, 0, patch, s, axis)
        a0 = isoCurveAcross(coefficients, patch, s, deltaU, 0)
        a1 = isoCurveAcross(coefficients, patch, s, deltaU, 1)
        a2 = isoCurveAcross(coefficients, patch, s, deltaU, 2)
        b0 = isoCurveAlong(coefficients, patch, s, length, 0)
        b1 = isoCurveAlong(coefficients, patch, s, length, 1)
        b2 = isoCurveAlong(coefficients, patch, s, length, 2)
        n0 = a1 * b2 - a2 * b1
        n1 = a2 * b0 - a0 * b2
        n2 = a0 * b1 - a1 * b0
        norm = math.sqrt((n0 * n0 + n1 * n1) + n2 * n2)
        normals[index, 0] = n0 / norm
        normals[index, 1] = n1 / norm
        normals[index, 2] = n2 / norm


@numba.njit(**_OPTIONS)
def isoCurveAlongNormal(coefficients, innerKnotsMm, knotsMm, lengthsMm, t, normal, along):
    """along[i] = normal . dS_0/dt / |dS_0/dt| at t[i], as the flattening's plane check computes it (the sum
    from +0.0, as np.sum's)."""
    for index in range(t.shape[0]):
        patch = isoCurvePatch(innerKnotsMm, t[index])
        length = lengthsMm[patch]
        s = (t[index] - knotsMm[patch]) / length
        d0 = isoCurveAlong(coefficients, patch, s, length, 0)
        d1 = isoCurveAlong(coefficients, patch, s, length, 1)
        d2 = isoCurveAlong(coefficients, patch, s, length, 2)
        norm = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        along[index] = (((d0 / norm) * normal[0] + 0.0) + (d1 / norm) * normal[1]) + (d2 / norm) * normal[2]


@numba.njit(**_OPTIONS)
def isoCurveLevelCrossings(heights, innerKnotsMm, knotsMm, inverseLengthsMm, level, low, high, lowSign, bracketed,
                           tolerance, iterations, t):
    """CutSearch.guardedNewton on the height n . S(u0, t) = level[i] of one iso-curve (heights (K, 4): its
    polynomials, IsoCurves.heightCoefficients; _CutSearch.heightAndSlope's arithmetic), point by point, in place
    on t, low and high: the same steps, each point until it converges."""
    for index in range(t.shape[0]):
        for _ in range(iterations):
            at = t[index]
            patch = isoCurvePatch(innerKnotsMm, at)
            inverse = inverseLengthsMm[patch]
            s = (at - knotsMm[patch]) * inverse
            c0, c1, c2, c3 = heights[patch, 0], heights[patch, 1], heights[patch, 2], heights[patch, 3]
            residual = (((c3 * s + c2) * s + c1) * s + c0) - level[index]
            if not abs(residual) >= tolerance:  # converged (or NaN): no step
                break
            slope = ((3.0 * c3 * s + 2.0 * c2) * s + c1) * inverse
            sign = 1.0 if residual > 0.0 else (-1.0 if residual < 0.0 else 0.0)
            onLowSide = sign == lowSign[index]
            guarded = bracketed[index]
            if guarded and onLowSide:
                low[index] = at
            if guarded and not onLowSide:
                high[index] = at
            newton = at - residual / slope
            lo, hi = low[index], high[index]
            finite = math.isfinite(newton)
            if guarded and (not finite or newton <= lo or newton >= hi):
                t[index] = 0.5 * (lo + hi)
            elif finite:  # np.clip(newton, lo, hi): np.minimum(np.maximum(newton, lo), hi), NaN kept
                clipped = newton if newton >= lo else lo
                t[index] = clipped if clipped <= hi or math.isnan(clipped) else hi


@numba.njit(**_OPTIONS)
def tangentialTurns(points, normals, numerators, denominators, chordLengths):
    """Flattening.flattenReferenceCurve's terms: of the chords c_j = M_j+1 - M_j, their lengths and, for each
    interior M_j, the arctangent's arguments N . (a x b) and a . b of the chords before and after it projected on
    its tangent plane (a = c - (c . N) N); the dot products summed from +0.0 as np.sum's."""
    for index in range(points.shape[0] - 1):
        c0 = points[index + 1, 0] - points[index, 0]
        c1 = points[index + 1, 1] - points[index, 1]
        c2 = points[index + 1, 2] - points[index, 2]
        chordLengths[index] = math.sqrt(((c0 * c0 + 0.0) + c1 * c1) + c2 * c2)
    for index in range(points.shape[0] - 2):
        n0, n1, n2 = normals[index + 1, 0], normals[index + 1, 1], normals[index + 1, 2]
        f0 = points[index + 1, 0] - points[index, 0]
        f1 = points[index + 1, 1] - points[index, 1]
        f2 = points[index + 1, 2] - points[index, 2]
        g0 = points[index + 2, 0] - points[index + 1, 0]
        g1 = points[index + 2, 1] - points[index + 1, 1]
        g2 = points[index + 2, 2] - points[index + 1, 2]
        along = ((f0 * n0 + 0.0) + f1 * n1) + f2 * n2
        f0, f1, f2 = f0 - along * n0, f1 - along * n1, f2 - along * n2
        along = ((g0 * n0 + 0.0) + g1 * n1) + g2 * n2
        g0, g1, g2 = g0 - along * n0, g1 - along * n1, g2 - along * n2
        cross0 = f1 * g2 - f2 * g1
        cross1 = f2 * g0 - f0 * g2
        cross2 = f0 * g1 - f1 * g0
        numerators[index] = ((n0 * cross0 + 0.0) + n1 * cross1) + n2 * cross2
        denominators[index] = ((f0 * g0 + 0.0) + f1 * g1) + f2 * g2

@numba.njit(**_OPTIONS)
def quadNormals(points, row, normals):
    """normals[0:3, c]: the normal (P[r, c+1] - P[r, c]) x (P[r+1, c] - P[r, c]) of each quad of row r as
    foldWarnings computes it, normals[3, c] its squared length; read from points (rows, columns, 3) in place
    (measured as fast as copying each row into contiguous planes first, as the first version did)."""
    top, bottom = points[row], points[row + 1]
    normals0, normals1, normals2, squaredLengths = normals[0], normals[1], normals[2], normals[3]
    for column in range(normals.shape[1]):
        a0 = top[column + 1, 0] - top[column, 0]
        a1 = top[column + 1, 1] - top[column, 1]
        a2 = top[column + 1, 2] - top[column, 2]
        b0 = bottom[column, 0] - top[column, 0]
        b1 = bottom[column, 1] - top[column, 1]
        b2 = bottom[column, 2] - top[column, 2]
        n0 = a1 * b2 - a2 * b1
        n1 = a2 * b0 - a0 * b2
        n2 = a0 * b1 - a1 * b0
        normals0[column] = n0
        normals1[column] = n1
        normals2[column] = n2
        squaredLengths[column] = n0 * n0 + n1 * n1 + n2 * n2


@numba.njit(**_OPTIONS)
def exactFaceAway(first, firstColumn, second, secondColumn):
    """The numpy path's test: the dot product of the unit normals n / |n| (|n| = sqrt(n0 n0 + n1 n1 + n2 n2)) is
    negative; never for a NaN normal (degenerate quads: 0 / 0)."""
    firstLength = math.sqrt(first[3, firstColumn])
    secondLength = math.sqrt(second[3, secondColumn])
    return ((first[0, firstColumn] / firstLength) * (second[0, secondColumn] / secondLength)
            + (first[1, firstColumn] / firstLength) * (second[1, secondColumn] / secondLength)
            + (first[2, firstColumn] / firstLength) * (second[2, secondColumn] / secondLength)) < 0


@numba.njit(**_OPTIONS)
def _unsure(dot, scale):
    """Whether the sign of the plain dot product may differ from the numpy path's (module notes): NaN, infinite,
    zero and extremely small normals (scale = |n|^2 |m|^2), and pairs closer to perpendicular than 1e-12."""
    return not ((scale > 1e-250) & (dot * dot > 1e-24 * scale))


@numba.njit(**_OPTIONS)
def faceAwaySigns(first, firstOffset, second, count, away):
    """away[c] for c < count: whether the quads first[:, c + firstOffset] and second[:, c] face away from each
    other (their normals' plain dot product is negative); returns how many of these signs may differ from the
    numpy path's (_unsure). Without branches, so that the loop runs on vectors."""
    unsure = 0
    for column in range(count):
        other = column + firstOffset
        dot = (first[0, other] * second[0, column] + first[1, other] * second[1, column]
               + first[2, other] * second[2, column])
        away[column] = dot < 0
        unsure += _unsure(dot, first[3, other] * second[3, column])
    return unsure


@numba.njit(**_OPTIONS)
def faceAway(first, firstOffset, second, count, away):
    """away[c] for c < count: the quads first[:, c + firstOffset] and second[:, c] face away from each other,
    as the numpy path finds: the unsure pairs (rare) decided again by its operations."""
    if faceAwaySigns(first, firstOffset, second, count, away):
        for column in range(count):
            other = column + firstOffset
            dot = (first[0, other] * second[0, column] + first[1, other] * second[1, column]
                   + first[2, other] * second[2, column])
            if _unsure(dot, first[3, other] * second[3, column]):
                away[column] = exactFaceAway(first, other, second, column)


@numba.njit(**_OPTIONS)
def rightAndBelowSigns(current, following, right, below):
    """faceAwaySigns of a row's pairs in one pass (about 8% faster than two, each normal of the row read once):
    right[c + 1] for the quads c and c + 1 of current (c < quads - 1), below[c] for the quads c of current and
    following; returns how many of these signs are unsure."""
    quads = current.shape[1]
    unsure = 0
    for column in range(quads - 1):
        n0, n1, n2, nn = current[0, column], current[1, column], current[2, column], current[3, column]
        dotRight = (current[0, column + 1] * n0 + current[1, column + 1] * n1 + current[2, column + 1] * n2)
        dotBelow = (following[0, column] * n0 + following[1, column] * n1 + following[2, column] * n2)
        right[column + 1] = dotRight < 0
        below[column] = dotBelow < 0
        unsure += _unsure(dotRight, current[3, column + 1] * nn) + _unsure(dotBelow, following[3, column] * nn)
    unsure += faceAwaySigns(following, quads - 1, current[:, quads - 1:], 1, below[quads - 1:])
    return unsure


@numba.njit(**_OPTIONS)
def turnedQuadCounts(points, patchFirst, patchEnd, firstRow, endRow):
    """The number of quads in rows firstRow..endRow (within the patch's quad rows patchFirst..patchEnd) facing
    away from a neighbour in the patch: the one before and after in their row, above and below in the patch.
    points (rows, columns, 3), columns >= 2. Each quad's normals computed once, on rolling rows; the flags as
    bytes: right[c + 1] for quads c and c + 1 of the row (right[0] and right[quads] stay 0)."""
    quads = points.shape[1] - 1
    current, following = np.empty((4, quads)), np.empty((4, quads))
    above, below = np.zeros(quads, np.uint8), np.zeros(quads, np.uint8)
    right = np.zeros(quads + 1, np.uint8)
    quadNormals(points, firstRow, current)
    if firstRow > patchFirst:  # the row above, in the patch: the first row's quads may face away from it
        quadNormals(points, firstRow - 1, following)
        faceAway(current, 0, following, quads, above)
    count = 0
    for row in range(firstRow, endRow):
        if row + 1 < patchEnd:
            quadNormals(points, row + 1, following)
            if rightAndBelowSigns(current, following, right, below):  # some unsure: both again, one by one
                faceAway(current, 1, current, quads - 1, right[1:])
                faceAway(following, 0, current, quads, below)
        else:
            faceAway(current, 1, current, quads - 1, right[1:])
            below[:] = 0
        for column in range(quads):
            count += above[column] | right[column] | right[column + 1] | below[column]
        above, below = below, above  # the next row's quads above
        current, following = following, current
    return count


@numba.njit(**_OPTIONS)
def ruledGridRows(rowOffsetsMm, columnHeightsMm, widthLimitMm, rowStep, origins, firstRow, endRow, onSurface, points):
    """Rows firstRow..endRow of a ruled grid (RuledSurface.ruledSurfaceGrid): onSurface[r, c] = |rowOffsetsMm[r] -
    columnHeightsMm[c]| <= widthLimitMm, points[r, c] = r * rowStep + origins[c] there (product, then sum), NaN
    elsewhere; origins (columns, 3), points (rows, columns, 3)."""
    columns = origins.shape[0]
    stepX, stepY, stepZ = rowStep[0], rowStep[1], rowStep[2]
    for row in range(firstRow, endRow):
        rowIndex = float(row)
        rowOffsetMm = rowOffsetsMm[row]
        termX, termY, termZ = rowIndex * stepX, rowIndex * stepY, rowIndex * stepZ
        for column in range(columns):
            on = abs(rowOffsetMm - columnHeightsMm[column]) <= widthLimitMm
            onSurface[row, column] = on
            if on:
                points[row, column, 0] = termX + origins[column, 0]
                points[row, column, 1] = termY + origins[column, 1]
                points[row, column, 2] = termZ + origins[column, 2]
            else:
                points[row, column, 0] = math.nan
                points[row, column, 1] = math.nan
                points[row, column, 2] = math.nan


@numba.njit(**_OPTIONS)
def clampedRulingRows(directrixRows, directrix, ruling, stepMm, halfWidthMm, firstRow, endRow, points):
    """Rows firstRow..endRow of RuledSurfaceGrid.surfacePointsClamped_RAS: the offset along the ruling
    (r - directrixRows[c]) * stepMm, clipped to +-halfWidthMm (np.clip: the larger of it and the low bound, then
    the smaller of that and the high one), times the ruling plus the directrix point of the column."""
    columns = directrix.shape[0]
    rulingX, rulingY, rulingZ = ruling[0], ruling[1], ruling[2]
    low, high = -halfWidthMm, halfWidthMm
    for row in range(firstRow, endRow):
        rowIndex = float(row)
        for column in range(columns):
            offsetMm = (rowIndex - directrixRows[column]) * stepMm
            if offsetMm < low:
                offsetMm = low
            if offsetMm > high:
                offsetMm = high
            points[row, column, 0] = offsetMm * rulingX + directrix[column, 0]
            points[row, column, 1] = offsetMm * rulingY + directrix[column, 1]
            points[row, column, 2] = offsetMm * rulingZ + directrix[column, 2]


@numba.njit(**_OPTIONS)
def validQuadCount(valid):
    """The quads of a (rows, columns) grid whose four corners are valid; valid as uint8 (0 or 1: the bool mask's
    bytes), whose ands and sums run on vectors (bools do not)."""
    count = 0
    for row in range(valid.shape[0] - 1):
        top = valid[row]
        bottom = valid[row + 1]
        rowCount = 0
        for column in range(valid.shape[1] - 1):
            rowCount += top[column] & top[column + 1] & bottom[column + 1] & bottom[column]
        count += rowCount
    return count


@numba.njit(**_OPTIONS)
def validQuadTriangles(valid, connectivity):
    """The two triangles (a, b, c), (a, c, d) of each quad whose corners are all valid, row by row
    (MrmlAdapters._gridTriangles's corners and order); valid as uint8, connectivity (at least validQuadCount(valid),
    6); returns their number. One thread: the loop writes as fast as memory takes it (two gained nothing here)."""
    columns = valid.shape[1]
    slot = 0
    for row in range(valid.shape[0] - 1):
        top = valid[row]
        bottom = valid[row + 1]
        for column in range(columns - 1):
            if top[column] & top[column + 1] & bottom[column + 1] & bottom[column]:
                a = row * columns + column
                connectivity[slot, 0] = a
                connectivity[slot, 1] = a + 1
                connectivity[slot, 2] = a + columns + 1
                connectivity[slot, 3] = a
                connectivity[slot, 4] = a + columns + 1
                connectivity[slot, 5] = a + columns
                slot += 1
    return slot
