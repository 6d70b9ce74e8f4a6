"""Free-form Coons surfaces through n >= 2 boundary curves (paper section 4). Pure numpy, no MRML.

Construction:
- Each boundary curve C_k (as the user sees it: Slicer's interpolated polyline) is parameterized by
  normalized arc length u in [0, 1]. Curves drawn in opposite directions are common; by default each
  curve is reversed where that brings its ends closer to the previous curve's ends.
- The two other boundaries are natural C2 cubic splines S0 and S1 through the first and through the
  last points of the n curves. Both use one common chord-length parameter t (mm): t_0 = 0 and
  t_{k+1} - t_k = mean over u of |C_{k+1}(u) - C_k(u)|, the average distance between neighbouring
  curves. The index parameter v in [0, n-1] (v = k on curve k) maps piecewise linearly onto t.
- Patch k, between C_k and C_{k+1}, is the bilinearly blended Coons patch (paper eq. 4) in the local
  parameter s = (t - t_k) / (t_{k+1} - t_k), with the cubic Hermite blending functions
  f0(x) = 2x^3 - 3x^2 + 1 and f1(x) = -2x^3 + 3x^2 (eq. 5).

Why one common t for both side splines: on a shared curve the v-derivative of the surface is
S0'(t) f0(u) + S1'(t) f1(u) (eq. 6). It is continuous across the curve when S0 and S1 are C1 in
the same parameter on both sides of it, which the two splines in t are. In the index v the
derivative would jump by the ratio of the two patches' lengths: a matter of parameter speed, not of
shape. Derivatives below are taken with respect to t.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, validatedPolylineAndLengths
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.compute.Threads import forRowBlocks

# The mesh grid, the fold check and the iso-curves' polynomials through SurfaceKernels where numba is
# installed (Backend's switch too): the same fold counts and polynomials, the same grid points to round-off.
USE_COMPILED = True


def _compiledKernels():
    """SurfaceKernels, or None for the numpy path (numba unavailable or disabled, USE_COMPILED off)."""
    return Backend.surfaceKernels() if USE_COMPILED else None


def hermiteBlend0(x):
    return 2.0 * x**3 - 3.0 * x**2 + 1.0


def hermiteBlend1(x):
    return -2.0 * x**3 + 3.0 * x**2


def hermiteBlend0Derivative(x):
    return 6.0 * x**2 - 6.0 * x


def hermiteBlend1Derivative(x):
    return -6.0 * x**2 + 6.0 * x


# Blending functions (f0, f1, f0', f1'). "hermite" is the paper's choice (eq. 5): f' = 0 at both
# ends, which makes neighbouring patches join with C1 continuity (eq. 6), but it reproduces only
# affine patches (a plane from straight coplanar edges), not bilinear ones. "linear" reproduces
# bilinear patches (a hyperbolic paraboloid from its four edges) but joins patches only with C0.
BLENDINGS = {
    "hermite": (hermiteBlend0, hermiteBlend1, hermiteBlend0Derivative, hermiteBlend1Derivative),
    "linear": (lambda x: 1.0 - x, lambda x: x + 0.0 * x, lambda x: -1.0 + 0.0 * x, lambda x: 1.0 + 0.0 * x),
}
# The same f0 and f1 as coefficients of 1, x, x^2, x^3 (IsoCurves evaluates the patches as polynomials).
BLENDING_POLYNOMIALS = {
    "hermite": (np.array([1.0, 0.0, -3.0, 2.0]), np.array([0.0, 0.0, 3.0, -2.0])),
    "linear": (np.array([1.0, -1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])),
}


class NaturalCubicSpline:
    """C2 interpolating cubic spline of 3D points with natural end conditions (no scipy needed)."""

    def __init__(self, knots: np.ndarray, values: np.ndarray, systems: int = 1):
        """systems: the columns of values are that many splines' side by side, each solved as its own system
        (sharingKnots)."""
        self.knots = np.asarray(knots, dtype=float)
        self.values = np.asarray(values, dtype=float)
        count = len(self.knots)
        intervals = np.diff(self.knots)
        if np.any(intervals <= 0):
            raise CurvedSectionsError("spline knots must increase")
        # Second derivatives M at the knots: natural ends (M = 0), tridiagonal system inside.
        self.secondDerivatives = np.zeros_like(self.values)
        if count > 2:
            matrix = np.zeros((count - 2, count - 2))
            rightSide = np.zeros((count - 2, self.values.shape[1]))
            for row in range(count - 2):
                h0, h1 = intervals[row], intervals[row + 1]
                matrix[row, row] = 2.0 * (h0 + h1)
                if row > 0:
                    matrix[row, row - 1] = h0
                if row < count - 3:
                    matrix[row, row + 1] = h1
                rightSide[row] = 6.0 * ((self.values[row + 2] - self.values[row + 1]) / h1
                                        - (self.values[row + 1] - self.values[row]) / h0)
            if systems == 1:
                self.secondDerivatives[1:-1] = np.linalg.solve(matrix, rightSide)
            else:  # one batched call: each system solved as a call of its own solves it (the same LAPACK solve)
                solved = np.linalg.solve(np.stack([matrix] * systems), np.stack(np.split(rightSide, systems, axis=1)))
                self.secondDerivatives[1:-1] = np.concatenate(list(solved), axis=1)

    @classmethod
    def sharingKnots(cls, knots: np.ndarray, valuesList: list) -> list["NaturalCubicSpline"]:
        """[NaturalCubicSpline(knots, values) for values in valuesList] ((n, d) each, the same d), bit for bit, made
        together: the matrix built once, the right sides in one pass, the systems in one batched solve."""
        valuesList = [np.asarray(values, dtype=float) for values in valuesList]
        joined = cls(knots, np.concatenate(valuesList, axis=1), systems=len(valuesList))
        width = valuesList[0].shape[1]
        splines = []
        for index, values in enumerate(valuesList):
            spline = cls.__new__(cls)
            spline.knots, spline.values = joined.knots, values
            columns = slice(index * width, (index + 1) * width)
            spline.secondDerivatives = np.ascontiguousarray(joined.secondDerivatives[:, columns])
            splines.append(spline)
        return splines

    def __call__(self, t, derivative: int = 0, interval=None) -> np.ndarray:
        """Value (or first derivative) at t; interval forces the polynomial piece (one-sided limits)."""
        t = np.asarray(t, dtype=float)
        if interval is None:
            index = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.knots) - 2)
            t0, t1 = self.knots[index][..., None], self.knots[index + 1][..., None]
            y0, y1 = self.values[index], self.values[index + 1]
            m0, m1 = self.secondDerivatives[index], self.secondDerivatives[index + 1]
        else:  # one piece for all t: scalars broadcast, no gathers
            t0, t1 = self.knots[interval], self.knots[interval + 1]
            y0, y1 = self.values[interval], self.values[interval + 1]
            m0, m1 = self.secondDerivatives[interval], self.secondDerivatives[interval + 1]
        h = t1 - t0
        a = (t1 - t[..., None]) / h
        b = 1.0 - a
        if derivative == 0:
            return a * y0 + b * y1 + ((a**3 - a) * m0 + (b**3 - b) * m1) * (h * h / 6.0)
        if derivative == 1:
            return (y1 - y0) / h + (-(3 * a * a - 1) * m0 + (3 * b * b - 1) * m1) * (h / 6.0)
        raise ValueError("derivative must be 0 or 1")

    @classmethod
    def joined(cls, splines) -> "NaturalCubicSpline":
        """Splines of the same knots as one, their coordinates side by side: each value as the spline of its own
        gives it (the same arithmetic on each coordinate), for several evaluated in one call."""
        if any(not np.array_equal(spline.knots, splines[0].knots) for spline in splines):
            raise ValueError("joined splines need the same knots")
        joined = cls.__new__(cls)
        joined.knots = splines[0].knots
        joined.values = np.concatenate([spline.values for spline in splines], axis=1)
        joined.secondDerivatives = np.concatenate([spline.secondDerivatives for spline in splines], axis=1)
        return joined

    def pieceCoefficients(self) -> np.ndarray:
        """(intervals, 4, 3): piece k is sum_p c[k, p] s^p in its local s = (t - knots[k]) / (knots[k+1] - knots[k])."""
        h2 = (np.diff(self.knots) ** 2 / 6.0)[:, None]
        y0, y1 = self.values[:-1], self.values[1:]
        m0, m1 = self.secondDerivatives[:-1], self.secondDerivatives[1:]
        # a = 1 - s, b = s: a y0 + b y1 + ((a^3 - a) m0 + (b^3 - b) m1) h^2 / 6
        return np.stack((y0, y1 - y0 - h2 * (2.0 * m0 + m1), 3.0 * h2 * m0, h2 * (m1 - m0)), axis=1)

    def arcLengthMm(self, t0: float, t1: float, samples: int = 64) -> float:
        return float(cumulativeArcLengthMm(self(np.linspace(t0, t1, samples)))[-1])


class BoundaryCurve:
    """A polyline parameterized by normalized arc length u in [0, 1]."""

    def __init__(self, points: np.ndarray, name: str, validated: bool = False):
        """validated: points are another BoundaryCurve's, reversed (checked, no repeated points)."""
        if validated:
            points = np.array(points, order="C")  # a copy (made read-only below)
            lengths = cumulativeArcLengthMm(points)
        else:
            points, lengths = validatedPolylineAndLengths(points, name)
            keep = np.concatenate(([True], np.diff(lengths) > 0))
            points, lengths = points[keep], lengths[keep]
        self.points = points
        self.lengthMm = float(lengths[-1])
        self.normalizedArcLength = lengths / self.lengthMm
        self.name = name
        # A curve is never changed (a BoundaryCurveCache gives it to later surfaces): its arrays (its own copies) are
        # read-only, its reversal and samples made once
        points.setflags(write=False)
        self.normalizedArcLength.setflags(write=False)
        self._reversed = None
        self._samplesByCount = {}

    def reversed(self) -> "BoundaryCurve":
        if self._reversed is None:
            self._reversed = BoundaryCurve(self.points[::-1], self.name, validated=True)
        return self._reversed

    def measureSamples(self, count: int) -> np.ndarray:
        """(count, 3): the curve at np.linspace(0, 1, count), made once (the caller leaves it unchanged)."""
        samples = self._samplesByCount.get(count)
        if samples is None:
            samples = self._samplesByCount[count] = self(np.linspace(0.0, 1.0, count))
            samples.setflags(write=False)
        return samples

    def __call__(self, u) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        return np.stack([np.interp(u, self.normalizedArcLength, self.points[:, axis]) for axis in range(3)], axis=-1)

    @property
    def start(self):
        return self.points[0]

    @property
    def end(self):
        return self.points[-1]


class BoundaryCurveCache:
    """The BoundaryCurves of recent polylines, by their names and their points' bytes: while a control point is
    dragged, one curve of a free-form section changes, and the others' validation, arc lengths, reversals and
    measuring samples are reused from the last surface (the same arrays: the same surface, bit for bit). Keeps at
    least MINIMUM_SIZE curves, and twice as many as the last surface had; the least recently used go first. Curves
    of more than MAXIMUM_POINTS points are made anew each time (not kept: a few megabytes each)."""

    MINIMUM_SIZE = 16
    MAXIMUM_POINTS = 1 << 16

    def __init__(self):
        self._curves = {}  # key -> BoundaryCurve, the most recently used last

    def curves(self, curves_RAS: list, curveNames: list[str]) -> list[BoundaryCurve]:
        result = []
        for points, name in zip(curves_RAS, curveNames):
            points = np.asarray(points, dtype=float)
            key = (name, points.shape, points.tobytes())
            curve = self._curves.pop(key, None)
            if curve is None:
                curve = BoundaryCurve(points, name)  # its points a copy, never the caller's array
            if len(points) <= self.MAXIMUM_POINTS:
                self._curves[key] = curve
            result.append(curve)
        while len(self._curves) > max(self.MINIMUM_SIZE, 2 * len(result)):
            self._curves.pop(next(iter(self._curves)))
        return result


def orientCurves(curves: list[BoundaryCurve]) -> tuple[list[BoundaryCurve], list[bool]]:
    """Reverses each curve whose ends lie closer to the previous curve's ends the other way round."""
    def distance(a, b):  # np.linalg.norm(a - b) of 3-vectors (its sqrt(x.dot(x))) without its checks
        difference = a - b
        return math.sqrt(difference.dot(difference))

    oriented, reversedFlags = [curves[0]], [False]
    for curve in curves[1:]:
        previous = oriented[-1]
        straight = distance(curve.start, previous.start) + distance(curve.end, previous.end)
        crossed = distance(curve.end, previous.start) + distance(curve.start, previous.end)
        flip = crossed < straight
        oriented.append(curve.reversed() if flip else curve)
        reversedFlags.append(bool(flip))
    return oriented, reversedFlags


@dataclasses.dataclass(frozen=True)
class CoonsGrid:
    """The surface sampled on a (v rows, u columns) grid of about stepMm spacing."""

    points_RAS: np.ndarray  # (rows, columns, 3)
    u: np.ndarray  # (columns,) in [0, 1]
    v: np.ndarray  # (rows,) index parameter in [0, n-1]
    curveRows: np.ndarray  # (n,): the row of each boundary curve (v = k)
    stepMm: float

    @property
    def shape(self):
        return self.points_RAS.shape[:2]


def hornerCubicPoints(coefficients, s):
    """sum_p coefficients[..., p, :] s^p, p = 0..3: coefficients (..., 4, 3) and s (...); points (..., 3)."""
    s = np.asarray(s)
    shape = np.broadcast_shapes(coefficients.shape[:-2], s.shape)
    points = np.empty(shape + (3,), dtype=np.result_type(coefficients, s))
    coefficients = coefficients.reshape((1,) * (len(shape) + 2 - coefficients.ndim) + coefficients.shape)
    _horner(*(_coordinatePlanes(coefficients[..., power, :]) for power in range(4)), s, _coordinatePlanes(points))
    return points


def _coordinatePlanes(points):
    """The (3, ...) view of points (..., 3): numpy's inner loops then run along the points, not along x, y, z."""
    return points.transpose((points.ndim - 1, *range(points.ndim - 1)))


def _localShape(columns, patch, s) -> tuple:
    """The shape of the points at (columns, patch, s), broadcast together (usually that of patch and s)."""
    shape = np.shape(patch)
    if np.ndim(columns) or np.shape(s) != shape:
        shape = np.broadcast_shapes(np.shape(columns), shape, np.shape(s))
    return shape


def _horner(c0, c1, c2, c3, s, out):
    """out = ((c3 s + c2) s + c1) s + c0 on planes of coordinates (3, ...), in place on a contiguous temporary."""
    work = np.multiply(c3, s, out=np.empty(out.shape, out.dtype))
    work += c2
    work *= s
    work += c1
    work *= s
    return np.add(work, c0, out=out)


def _hornerDerivative(c1, c2, c3, s, lengthsMm, out):
    """out = ((3 c3 s + 2 c2) s + c1) / lengthsMm, on planes as _horner."""
    work = np.multiply(c3, 3.0, out=np.empty(out.shape, out.dtype))
    work *= s
    work += np.multiply(c2, 2.0, out=np.empty(out.shape, out.dtype))
    work *= s
    work += c1
    return np.divide(work, lengthsMm, out=out)


class IsoCurves:
    """The iso-curves C_u (u fixed) of a Coons surface, each a piecewise cubic polynomial in t.

    In patch k, S(u[a], t) = sum_p coefficients[a, k, p] s^p with the patch's local s = (t - knotsMm[k]) /
    lengthsMm[k] in [0, 1]: the boundary curves enter at fixed u as constants, the blending functions and the
    side splines are cubic in s. The same points as CoonsSurface.evaluate to round-off (about 1e-13 mm), at a
    fraction of its cost where many points share their u (the flattening's transversal cuts, the mesh grid).
    """

    def __init__(self, u: np.ndarray, knotsMm: np.ndarray, coefficients: np.ndarray):
        self.u = u  # (A,)
        self.knotsMm = knotsMm  # (K + 1,)
        self.lengthsMm = np.diff(knotsMm)  # (K,)
        self.coefficients = coefficients  # (A, K, 4, 3)
        self.innerKnotsMm = np.ascontiguousarray(knotsMm[1:-1])  # (K - 1,): the shared curves

    @property
    def patchCount(self) -> int:
        return len(self.lengthsMm)

    def patchAndLocal(self, t):
        """(patch, s) of parameters t, as CoonsSurface.evaluate picks the patch (the one above at a shared
        curve, the last one at the end)."""
        t = np.asarray(t, dtype=float)
        # the shared curves at or below t: np.clip(np.searchsorted(knotsMm, t, "right") - 1, 0, K - 1), NaN last
        patch = np.searchsorted(self.innerKnotsMm, t, side="right")
        return patch, (t - self.knotsMm[patch]) / self.lengthsMm[patch]

    def heightCoefficients(self, normal) -> np.ndarray:
        """(A, K, 4): the polynomials of the height n . S along each iso-curve."""
        normal = np.asarray(normal, dtype=float)
        c = self.coefficients
        return c[..., 0] * normal[0] + c[..., 1] * normal[1] + c[..., 2] * normal[2]

    def evaluate(self, columns, t) -> np.ndarray:
        """Points S(u[columns], t) (..., 3), columns and t broadcast."""
        columns, t = self._broadcast(columns, t)
        patch, s = self.patchAndLocal(t)
        return self.evaluateLocal(columns, patch, s)

    def evaluateLocal(self, columns, patch, s) -> np.ndarray:
        return self._localPoints(columns, patch, s, False)

    def derivativeT(self, columns, t) -> np.ndarray:
        """dS/dt (..., 3) at (u[columns], t), of the patch evaluate picks."""
        columns, t = self._broadcast(columns, t)
        patch, s = self.patchAndLocal(t)
        return self.derivativeLocal(columns, patch, s)

    def derivativeLocal(self, columns, patch, s) -> np.ndarray:
        """derivativeT at the patches and local s of patchAndLocal."""
        return self._localPoints(columns, patch, s, True)

    def _localPoints(self, columns, patch, s, derivative: bool) -> np.ndarray:
        points = np.empty(_localShape(columns, patch, s) + (3,))
        self.localPlanes(columns, patch, s, derivative, out=_coordinatePlanes(points))
        return points

    def localPlanes(self, columns, patch, s, derivative: bool = False, out=None) -> np.ndarray:
        """evaluateLocal (derivativeLocal) as planes of coordinates (3, ...): x, y and z each contiguous (in out,
        where given), the arithmetic of hornerCubicPoints (of derivativeT) on them."""
        s = np.asarray(s)
        shape = _localShape(columns, patch, s)
        if np.ndim(columns) == 0:  # one iso-curve: its (4, 3, K) table made contiguous, gathered by patch
            planes = np.take(np.ascontiguousarray(self.coefficients[columns].transpose(1, 2, 0)), patch, axis=2)
            planes = planes.reshape((4, 3) + (1,) * (len(shape) - np.ndim(patch)) + np.shape(patch))
        else:  # whole patches gathered (..., 4, 3), their planes strided
            gathered = np.take(self.coefficients.reshape(-1, 4, 3), np.asarray(columns) * self.patchCount + patch,
                               axis=0)
            gathered = gathered.reshape((1,) * (len(shape) + 2 - gathered.ndim) + gathered.shape)
            planes = [_coordinatePlanes(gathered[..., power, :]) for power in range(4)]
        if out is None:
            out = np.empty((3,) + shape)
        if derivative:
            return _hornerDerivative(planes[1], planes[2], planes[3], s, self.lengthsMm[patch], out)
        return _horner(planes[0], planes[1], planes[2], planes[3], s, out)

    @staticmethod
    def _broadcast(columns, t):
        columns, t = np.asarray(columns), np.asarray(t, dtype=float)
        return (columns, t) if columns.ndim == 0 else np.broadcast_arrays(columns, t)  # a scalar column broadcasts

    def grid(self, t) -> np.ndarray:
        """(len(t), A, 3): every iso-curve at every t, one matrix product per patch."""
        t = np.asarray(t, dtype=float)
        patch, s = self.patchAndLocal(t)
        columns = len(self.u)
        result = np.empty((len(t), columns, 3))
        for k in np.unique(patch):
            rows = np.flatnonzero(patch == k)
            coefficients = np.ascontiguousarray(self.coefficients[:, k].transpose(1, 0, 2)).reshape(4, columns * 3)
            # einsum on contiguous operands, not matmul: BLAS threads on such thin products are slow on a busy
            # machine, and einsum over the strided (A, 4, 3) view is slower still
            result[rows] = np.einsum("rp,pc->rc", s[rows, None] ** np.arange(4), coefficients).reshape(
                len(rows), columns, 3)
        return result


@dataclasses.dataclass(frozen=True)
class _IsoCurveTables:
    """CoonsSurface.isoCurves' inputs that do not depend on u."""

    coordinates: list  # (normalized arc length, contiguous x, y or z) of each curve's polyline, curve by curve
    starts: np.ndarray  # (n * 3,): C_k(0), curve by curve
    ends: np.ndarray  # (n * 3,): C_k(1)
    blendings: tuple  # the coefficients of f0 and f1 (BLENDING_POLYNOMIALS)
    sides: tuple  # (K, 4, 3): the pieces of side0 and side1 (NaturalCubicSpline.pieceCoefficients)
    repeatedColumns: np.ndarray  # (n * 12,): the column of (A, n * 3) for D_k's axis, for each power
    repeatedBlendings: tuple  # (K * 12,): the blendings' coefficient of each power, for each patch and axis
    flatSides: tuple  # (K * 12,): sides, raveled


class CoonsSurface:
    """n - 1 Coons patches through n boundary curves, joined with C1 continuity."""

    # Samples of u used to measure distances between curves (for the knots and the row counts).
    _MEASURE_SAMPLES = 101

    def __init__(self, curves_RAS: list, curveNames: list[str] | None = None, orient: bool = True,
                 blending: str = "hermite", curveCache: BoundaryCurveCache | None = None):
        """curveCache: where the curves are taken from and kept, reused where unchanged (see BoundaryCurveCache)."""
        if blending not in BLENDINGS:
            raise CurvedSectionsError(f"blending must be one of {', '.join(BLENDINGS)}; got {blending!r}")
        self.blending = blending
        self._f0, self._f1, self._d0, self._d1 = BLENDINGS[blending]
        if len(curves_RAS) < 2:
            raise CurvedSectionsError(f"a free-form surface needs at least 2 boundary curves, got {len(curves_RAS)}")
        curveNames = curveNames or [f"curve {index + 1}" for index in range(len(curves_RAS))]
        if curveCache is not None:
            curves = curveCache.curves(curves_RAS, curveNames)
        else:
            curves = [BoundaryCurve(points, name) for points, name in zip(curves_RAS, curveNames)]
        self.curves, self.reversedFlags = orientCurves(curves) if orient else (curves, [False] * len(curves))
        samples = np.stack([curve.measureSamples(self._MEASURE_SAMPLES) for curve in self.curves])
        self._measureSamples = samples  # (n, _MEASURE_SAMPLES, 3)
        gaps = np.linalg.norm(np.diff(samples, axis=0), axis=-1)  # (n - 1, samples)
        self._maximumGapsMm = gaps.max(axis=1)  # for _rowsPerPatch
        meanGaps = gaps.mean(axis=1)
        for index, gap in enumerate(meanGaps):
            if gap <= 1e-9:
                raise CurvedSectionsError(f"{self.curves[index].name} and {self.curves[index + 1].name} coincide: "
                                          "there is no surface between them")
        self.knotsMm = np.concatenate(([0.0], np.cumsum(meanGaps)))
        self.minimumGapsMm = gaps.min(axis=1)
        # NaturalCubicSpline(self.knotsMm, samples[:, 0]) and (..., samples[:, -1]), made together
        self.side0, self.side1 = NaturalCubicSpline.sharingKnots(self.knotsMm, [samples[:, 0], samples[:, -1]])

    @property
    def curveCount(self) -> int:
        return len(self.curves)

    def tFromV(self, v):
        return np.interp(v, np.arange(self.curveCount), self.knotsMm)

    def _patchAndLocal(self, t, patch=None):
        t = np.asarray(t, dtype=float)
        if patch is None:
            patch = np.clip(np.searchsorted(self.knotsMm, t, side="right") - 1, 0, self.curveCount - 2)
        else:
            patch = np.full(t.shape, patch, dtype=int)
        t0, t1 = self.knotsMm[patch], self.knotsMm[patch + 1]
        return patch, (t - t0) / (t1 - t0), t1 - t0

    def evaluate(self, u, t, patch=None) -> np.ndarray:
        """Surface points at (u, t), u in [0, 1] and t in [0, knotsMm[-1]] (broadcast); (..., 3)."""
        return self._perPatch(self._patchPoints, u, t, patch)

    def _perPatch(self, function, u, t, patch):
        """function(k, u, s, t, patchLength) on the points of each patch k, gathered into (..., 3)."""
        u, t = np.broadcast_arrays(np.asarray(u, float), np.asarray(t, float))
        patchIndex, s, length = self._patchAndLocal(t, patch)
        result = np.empty(u.shape + (3,))
        for k in np.unique(patchIndex):
            select = patchIndex == k
            result[select] = function(int(k), u[select], s[select], t[select], length[select])
        return result

    def _patchPoints(self, k: int, u, s, t, length=None) -> np.ndarray:
        lower, upper = self.curves[k], self.curves[k + 1]
        f0u, f1u = self._f0(u)[:, None], self._f1(u)[:, None]
        f0s, f1s = self._f0(s)[:, None], self._f1(s)[:, None]
        side0, side1 = self.side0(t, interval=k), self.side1(t, interval=k)
        corners = (f0u * (lower.start * f0s + upper.start * f1s) + f1u * (lower.end * f0s + upper.end * f1s))
        return lower(u) * f0s + upper(u) * f1s + side0 * f0u + side1 * f1u - corners

    def derivativeT(self, u, t, patch=None) -> np.ndarray:
        """dP/dt (analytic); at a shared curve, the given patch gives the one-sided derivative."""
        return self._perPatch(self._patchDerivativeT, u, t, patch)

    def _patchDerivativeT(self, k: int, u, s, t, length) -> np.ndarray:
        lower, upper = self.curves[k], self.curves[k + 1]
        f0u, f1u = self._f0(u)[:, None], self._f1(u)[:, None]
        d0s, d1s = (self._d0(s) / length)[:, None], (self._d1(s) / length)[:, None]
        corners = f0u * (lower.start * d0s + upper.start * d1s) + f1u * (lower.end * d0s + upper.end * d1s)
        return (lower(u) * d0s + upper(u) * d1s + self.side0(t, 1, interval=k) * f0u
                + self.side1(t, 1, interval=k) * f1u - corners)

    def isoCurves(self, u) -> IsoCurves:
        """The iso-curves at the given u (A,) as polynomials (IsoCurves), for evaluating many t on them."""
        u = np.asarray(u, dtype=float).reshape(-1)
        tables = self._isoCurveTables()
        f0u, f1u = self._f0(u), self._f1(u)
        # S = f0(s) D_k + f1(s) D_k+1 + f0(u) side0(s) + f1(u) side1(s), D_k = C_k(u) - f0(u) C_k(0) - f1(u) C_k(1)
        clipped = np.clip(u, 0.0, 1.0)  # the curves' points at u, as BoundaryCurve gives them
        boundary = np.empty((len(u), 3 * self.curveCount))  # (A, n * 3): x, y, z of each C_k(u), then D_k
        for column, (arcLength, coordinate) in enumerate(tables.coordinates):
            boundary[:, column] = np.interp(clipped, arcLength, coordinate)
        kernels = _compiledKernels()
        if kernels is not None:  # the same operations, in one pass
            coefficients = np.empty((len(u), self.curveCount - 1, 4, 3))
            kernels.isoCurveCoefficients(boundary, f0u, f1u, tables.starts, tables.ends, *tables.blendings,
                                         *tables.sides, np.empty(boundary.shape[1]), coefficients)
            return IsoCurves(u, self.knotsMm, coefficients)
        boundary -= f0u[:, None] * tables.starts
        boundary -= f1u[:, None] * tables.ends
        # (A, K * 12) rows of whole patches, numpy's inner loops along them (not along x, y, z): D_k and D_k+1
        # repeated for the 4 powers of s, times the blendings' coefficients of that power; in place, as large
        # temporaries cost more than their arithmetic (fresh pages)
        coefficients = np.take(boundary, tables.repeatedColumns[:-12], axis=1)
        coefficients *= tables.repeatedBlendings[0]
        term = np.take(boundary, tables.repeatedColumns[12:], axis=1)
        term *= tables.repeatedBlendings[1]
        coefficients += term
        coefficients += np.multiply(f0u[:, None], tables.flatSides[0], out=term)
        coefficients += np.multiply(f1u[:, None], tables.flatSides[1], out=term)
        return IsoCurves(u, self.knotsMm, coefficients.reshape(len(u), self.curveCount - 1, 4, 3))

    def _isoCurveTables(self) -> _IsoCurveTables:
        """What isoCurves takes from the curves and the side splines whatever u: made once a surface."""
        key = (self.curves, self.side0, self.side1, self.blending)
        cached = getattr(self, "_isoCurveCache", None)
        if cached is not None and all(a is b for a, b in zip(cached[0], key)):
            return cached[1]
        blend0, blend1 = BLENDING_POLYNOMIALS[self.blending]
        sides = tuple(np.ascontiguousarray(side.pieceCoefficients()) for side in (self.side0, self.side1))  # (K, 4, 3)
        patches = self.curveCount - 1
        curveColumns = (3 * np.arange(self.curveCount)[:, None, None] + np.arange(3)[None, None, :]
                        + np.zeros((1, 4, 1), dtype=int))  # (n, 4, 3): the column of D_k's axis for each power
        tables = _IsoCurveTables(
            coordinates=[(curve.normalizedArcLength, np.ascontiguousarray(curve.points[:, axis]))
                         for curve in self.curves for axis in range(3)],
            starts=np.concatenate([curve.start for curve in self.curves]),
            ends=np.concatenate([curve.end for curve in self.curves]),
            blendings=(blend0, blend1), sides=sides,
            repeatedColumns=curveColumns.ravel(),
            repeatedBlendings=tuple(np.tile(np.repeat(blend, 3), patches) for blend in (blend0, blend1)),
            flatSides=tuple(side.ravel() for side in sides))
        self._isoCurveCache = (key, tables)
        return tables

    def normals(self, u, t, deltaU: float = 1e-4) -> np.ndarray:
        """Unit surface normals dP/du x dP/dt (dP/du by central differences, one-sided at u = 0, 1);
        NaN where the surface is degenerate (no tangent plane: where curves meet, for instance)."""
        u, t = np.broadcast_arrays(np.asarray(u, float), np.asarray(t, float))
        low, high = np.clip(u - deltaU, 0.0, 1.0), np.clip(u + deltaU, 0.0, 1.0)
        derivativeU = (self.evaluate(high, t) - self.evaluate(low, t)) / (high - low)[..., None]
        normal = np.cross(derivativeU, self.derivativeT(u, t))
        with np.errstate(invalid="ignore", divide="ignore"):
            return normal / np.linalg.norm(normal, axis=-1, keepdims=True)

    def gridLayout(self, stepMm: float, maxPixels: int | None = None) -> tuple[int, list[int]]:
        """(columns, rows of each patch) of sampleGrid(stepMm); refuses a grid of more than maxPixels points."""
        from CurvedSectionsLib.geometry.RuledSurface import checkPixelCount

        if not stepMm > 0:
            raise CurvedSectionsError(f"step must be > 0 mm, got {stepMm}")
        columns = int(np.ceil(max(curve.lengthMm for curve in self.curves) / stepMm)) + 1
        rowsPerPatch = self._rowsPerPatch(stepMm)
        if maxPixels is not None:
            checkPixelCount(sum(rowsPerPatch) + 1, columns, maxPixels, "surface mesh", "points", "use a larger step")
        return columns, rowsPerPatch

    def sampleGrid(self, stepMm: float, maxPixels: int | None = None, layout=None) -> CoonsGrid:
        """The surface on a grid: u every ~stepMm along the longest curve, v every ~stepMm across. layout: its
        gridLayout(stepMm), when already made (and checked)."""
        columns, rowsPerPatch = self.gridLayout(stepMm, maxPixels) if layout is None else layout
        u = np.linspace(0.0, 1.0, columns)
        v = np.concatenate([k + np.arange(count) / count for k, count in enumerate(rowsPerPatch)]
                           + [[self.curveCount - 1.0]])
        curveRows = np.concatenate(([0], np.cumsum(rowsPerPatch)))
        points = _gridPoints(self.isoCurves(u), self.tFromV(v))  # evaluate(u[None, :], t[:, None]), to round-off
        return CoonsGrid(points, u, v, curveRows, float(stepMm))

    def _rowsPerPatch(self, stepMm: float) -> list[int]:
        """Mesh rows of each patch: its widest extent across (the largest distance between its curves, or the
        length of a side) over stepMm. The same sums as measuring each patch on its own (the distances between
        the curves at _MEASURE_SAMPLES values of u, each side as 64 chords), the curves and the side splines
        evaluated once for all patches: _rowsPerPatchReference's values, bit for bit, in fewer numpy calls (the
        gaps from __init__, one linspace for all patches, both sides in one evaluation)."""
        t = np.linspace(self.knotsMm[:-1], self.knotsMm[1:], 64, axis=1)  # (K, 64)
        sides = NaturalCubicSpline.joined((self.side0, self.side1))(t)  # (K, 64, 6): side0's x, y, z, side1's
        sidesMm = np.cumsum(np.linalg.norm(np.diff(sides, axis=1).reshape(*t.shape[:1], 63, 2, 3), axis=-1),
                            axis=1)[:, -1]  # (K, 2)
        return [max(1, int(np.ceil(max(gap, side0, side1) / stepMm)))
                for gap, (side0, side1) in zip(self._maximumGapsMm, sidesMm.tolist())]

    def _rowsPerPatchReference(self, stepMm: float) -> list[int]:
        """_rowsPerPatch as first written (the tests compare them)."""
        gapsMm = np.linalg.norm(np.diff(self._measureSamples, axis=0), axis=-1).max(axis=1)
        t = np.stack([np.linspace(self.knotsMm[k], self.knotsMm[k + 1], 64) for k in range(self.curveCount - 1)])
        sidesMm = [np.cumsum(np.linalg.norm(np.diff(side(t), axis=1), axis=-1), axis=1)[:, -1]
                   for side in (self.side0, self.side1)]
        return [max(1, int(np.ceil(max(gap, side0, side1) / stepMm)))
                for gap, side0, side1 in zip(gapsMm, *sidesMm)]


def _gridPoints(curves: IsoCurves, t: np.ndarray) -> np.ndarray:
    """curves.grid(t) (len(t), A, 3); compiled, Horner's rule (the same points to round-off, about 1e-13 mm), on
    the sampling threads (in the calling thread alone on a side thread such as the logic's mesh thread:
    Threads.forRowBlocks)."""
    kernels = _compiledKernels()
    if kernels is None:
        return curves.grid(t)
    patches, local = curves.patchAndLocal(t)
    patches = np.ascontiguousarray(patches, dtype=np.int64)
    local = np.ascontiguousarray(local, dtype=float)
    # (K, 4, A * 3): each patch's and power's coefficients, x, y, z of the iso-curves in turn, as a row of points
    planes = kernels.gridPlanes(np.ascontiguousarray(curves.coefficients, dtype=float))
    columns = curves.coefficients.shape[0]
    points = np.empty((len(local), columns, 3))
    flatRows = points.reshape(len(local), columns * 3)
    forRowBlocks(lambda first, end: kernels.gridRows(planes, patches, local, first, end, flatRows), len(local),
                 columns)
    return points


def gridAreaMm2(points: np.ndarray) -> float:
    """Area of the triangulated grid (two triangles per quad)."""
    a, b = points[:-1, :-1], points[:-1, 1:]
    c, d = points[1:, 1:], points[1:, :-1]
    return float(0.5 * (np.linalg.norm(np.cross(b - a, c - a), axis=-1)
                        + np.linalg.norm(np.cross(c - a, d - a), axis=-1)).sum())


def foldWarnings(surface: CoonsSurface, grid: CoonsGrid) -> list[str]:
    """Signs that the surface folds over itself: touching curves, or neighbouring quads facing opposite ways.

    Neighbours, not the patch's mean normal: a surface that bends round (along an aortic arch and on down)
    faces every way without folding, its normals turning a little from one quad to the next.
    """
    warnings = []
    for k, gap in enumerate(surface.minimumGapsMm):
        if gap < 0.5 * grid.stepMm:
            warnings.append(f"{surface.curves[k].name} and {surface.curves[k + 1].name} cross or touch "
                            f"(closest {gap:.2f} mm): the surface folds there")
    for k, count in enumerate(turnedQuadCounts(grid.points_RAS, grid.curveRows)):
        if count:
            quads = (grid.curveRows[k + 1] - grid.curveRows[k]) * (grid.shape[1] - 1)
            warnings.append(f"the patch between {surface.curves[k].name} and {surface.curves[k + 1].name} folds "
                            f"over itself ({count} of {quads} quads face away from a neighbour)")
    return warnings


def turnedQuadCounts(points_RAS: np.ndarray, curveRows: np.ndarray) -> list[int]:
    """Per patch (its quads between rows curveRows[k] and curveRows[k + 1] of the grid points_RAS), the number of
    quads over 90 degrees from a neighbour in the patch (before or after in their row, above or below): the dot
    product of their unit normals (P[r, c+1] - P[r, c]) x (P[r+1, c] - P[r, c]) is negative (never for the NaN
    normal of a degenerate quad). Compiled where numba is installed: the same operations, the same counts."""
    points_RAS = np.ascontiguousarray(points_RAS, dtype=float)
    kernels = _compiledKernels()
    if kernels is None or points_RAS.shape[1] < 2:
        return _turnedQuadCountsNumpy(points_RAS, curveRows)
    rows, columns = points_RAS.shape[:2]
    curveRows = [int(row) for row in curveRows]
    counts = [0] * (len(curveRows) - 1)

    def work(first, end):  # quad rows first..end, in one or more patches
        for k in range(len(counts)):
            patchFirst, patchEnd = curveRows[k], curveRows[k + 1]
            if max(first, patchFirst) < min(end, patchEnd):
                count = kernels.turnedQuadCounts(points_RAS, patchFirst, patchEnd, max(first, patchFirst),
                                                 min(end, patchEnd))
                with lock:
                    counts[k] += count

    lock = threading.Lock()
    # On the logic's mesh thread, forRowBlocks runs the blocks there (Threads.onSideThread): handed to Sampling's
    # pool, they waited behind the flattening's blocks and took 20 to 40 % more CPU time in all (513 x 513).
    forRowBlocks(work, rows - 1, columns - 1)
    return counts


def _turnedQuadCountsNumpy(points_RAS: np.ndarray, curveRows: np.ndarray) -> list[int]:
    """turnedQuadCounts in numpy, patch by patch: np.cross, np.linalg.norm and the dot products of
    np.sum(..., axis=-1) in their order (Testing/test_FlatteningFastPath's foldWarningsReference), on contiguous
    planes of coordinates (numpy's length-3 inner loops and strided passes are slow)."""
    def dot(first, second):
        return first[0] * second[0] + first[1] * second[1] + first[2] * second[2]

    counts = []
    for k in range(len(curveRows) - 1):
        first, end = int(curveRows[k]), int(curveRows[k + 1])
        coordinates = [np.ascontiguousarray(points_RAS[first:end + 1, :, axis]) for axis in range(3)]
        a = [coordinate[:-1, 1:] - coordinate[:-1, :-1] for coordinate in coordinates]
        b = [coordinate[1:, :-1] - coordinate[:-1, :-1] for coordinate in coordinates]
        normals = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        length = np.sqrt(normals[0] * normals[0] + normals[1] * normals[1] + normals[2] * normals[2])
        with np.errstate(invalid="ignore", divide="ignore"):
            for component in normals:
                component /= length  # NaN for degenerate quads: never opposite
        turned = np.zeros(length.shape, dtype=bool)  # quads over 90 degrees from a neighbour
        acrossU = dot([n[:, 1:] for n in normals], [n[:, :-1] for n in normals]) < 0
        acrossV = dot([n[1:] for n in normals], [n[:-1] for n in normals]) < 0
        turned[:, 1:] |= acrossU
        turned[:, :-1] |= acrossU
        turned[1:] |= acrossV
        turned[:-1] |= acrossV
        counts.append(int(turned.sum()))
    return counts
