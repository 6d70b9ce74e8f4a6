"""The boundary curves of a Coons surface and its side splines: arc-length parameterized polylines, their cache,
their orientation, natural cubic splines. Pure numpy, no MRML."""

from __future__ import annotations

import math

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, validatedPolylineAndLengths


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

    def __len__(self) -> int:
        """The number of curves kept."""
        return len(self._curves)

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
