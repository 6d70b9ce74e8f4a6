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

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.compute.Threads import forRowBlocks
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.CoonsCurves import (BoundaryCurve, BoundaryCurveCache, NaturalCubicSpline,  # noqa: F401
                                                     orientCurves)
from CurvedSectionsLib.geometry.CoonsMesh import foldWarnings, gridAreaMm2, turnedQuadCounts  # noqa: F401
from CurvedSectionsLib.geometry.IsoCurves import IsoCurves, hornerCubicPoints  # noqa: F401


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
    "linear": (lambda x: 1.0 - x, lambda x: np.array(x, dtype=float), lambda x: np.full(np.shape(x), -1.0),
               lambda x: np.ones(np.shape(x))),
}
# The same f0 and f1 as coefficients of 1, x, x^2, x^3 (IsoCurves evaluates the patches as polynomials).
BLENDING_POLYNOMIALS = {
    "hermite": (np.array([1.0, 0.0, -3.0, 2.0]), np.array([0.0, 0.0, 3.0, -2.0])),
    "linear": (np.array([1.0, -1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])),
}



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


@dataclasses.dataclass(frozen=True)
class _IsoCurveTables:
    """CoonsSurface.isoCurves' inputs that do not depend on u."""

    coordinates: list  # (normalized arc length, contiguous x, y or z) of each curve's polyline, curve by curve
    starts: np.ndarray  # (n * 3,): C_k(0), curve by curve
    ends: np.ndarray  # (n * 3,): C_k(1)
    blendings: tuple  # the coefficients of f0 and f1 (BLENDING_POLYNOMIALS)
    sides: tuple  # (K, 4, 3): the pieces of side0 and side1 (NaturalCubicSpline.pieceCoefficients)


class CoonsSurface:
    """n - 1 Coons patches through n boundary curves, joined with C1 continuity."""

    # Samples of u used to measure distances between curves (for the knots and the row counts).
    MEASURE_SAMPLES = 101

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
        samples = np.stack([curve.measureSamples(self.MEASURE_SAMPLES) for curve in self.curves])
        gaps = np.linalg.norm(np.diff(samples, axis=0), axis=-1)  # (n - 1, MEASURE_SAMPLES)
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
        kernels = Backend.surfaceKernels()
        if kernels is not None:  # in one pass
            coefficients = np.empty((len(u), self.curveCount - 1, 4, 3))
            kernels.isoCurveCoefficients(boundary, f0u, f1u, tables.starts, tables.ends, *tables.blendings,
                                         *tables.sides, np.empty(boundary.shape[1]), coefficients)
            return IsoCurves(u, self.knotsMm, coefficients)
        blend0, blend1 = tables.blendings
        f0u, f1u = f0u[:, None, None], f1u[:, None, None]
        shape = (len(u), self.curveCount, 3)
        d = boundary.reshape(shape) - f0u * tables.starts.reshape(shape[1:]) - f1u * tables.ends.reshape(shape[1:])
        coefficients = (blend0[:, None] * d[:, :-1, None, :] + blend1[:, None] * d[:, 1:, None, :]
                        + f0u[..., None] * tables.sides[0] + f1u[..., None] * tables.sides[1])
        return IsoCurves(u, self.knotsMm, coefficients)

    def _isoCurveTables(self) -> _IsoCurveTables:
        """What isoCurves takes from the curves and the side splines whatever u: made once a surface."""
        key = (self.curves, self.side0, self.side1, self.blending)
        cached = getattr(self, "_isoCurveCache", None)
        if cached is not None and all(a is b for a, b in zip(cached[0], key)):
            return cached[1]
        blend0, blend1 = BLENDING_POLYNOMIALS[self.blending]
        sides = tuple(np.ascontiguousarray(side.pieceCoefficients()) for side in (self.side0, self.side1))  # (K, 4, 3)
        tables = _IsoCurveTables(
            coordinates=[(curve.normalizedArcLength, np.ascontiguousarray(curve.points[:, axis]))
                         for curve in self.curves for axis in range(3)],
            starts=np.concatenate([curve.start for curve in self.curves]),
            ends=np.concatenate([curve.end for curve in self.curves]),
            blendings=(blend0, blend1), sides=sides)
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
        the curves at MEASURE_SAMPLES values of u, each side as 64 chords), the curves and the side splines
        evaluated once for all patches (the gaps from __init__, one linspace for all patches, both sides in one
        evaluation)."""
        t = np.linspace(self.knotsMm[:-1], self.knotsMm[1:], 64, axis=1)  # (K, 64)
        sides = NaturalCubicSpline.joined((self.side0, self.side1))(t)  # (K, 64, 6): side0's x, y, z, side1's
        sidesMm = np.cumsum(np.linalg.norm(np.diff(sides, axis=1).reshape(*t.shape[:1], 63, 2, 3), axis=-1),
                            axis=1)[:, -1]  # (K, 2)
        return [max(1, int(np.ceil(max(gap, side0, side1) / stepMm)))
                for gap, (side0, side1) in zip(self._maximumGapsMm, sidesMm.tolist())]


def _gridPoints(curves: IsoCurves, t: np.ndarray) -> np.ndarray:
    """curves.grid(t) (len(t), A, 3); compiled where the kernels are on: Horner's rule (the same points to
    round-off, about 1e-13 mm), on the sampling threads (in the calling thread alone on a side thread such as the
    logic's mesh thread:
    Threads.forRowBlocks)."""
    kernels = Backend.surfaceKernels()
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
