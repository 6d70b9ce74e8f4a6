"""What the search for the plane cuts (step 5) is made of: the heights n . S of the iso-curves as polynomials
along t, the grid of t the cuts are searched on, and the safeguarded Newton steps that take a cut onto its plane.

The surface is evaluated as polynomials along its iso-curves (CoonsSurface.IsoCurves: in each patch a cubic in
t with fixed coefficients per u), so that the height of plane j's cut with iso-curve a is a cubic in the
patch's local s: cuts are written sigma = patch + s, continuous and piecewise linear in t.
"""

from __future__ import annotations

import functools

import numpy as np


def uSamples(u0: float, count: int):
    """count samples of [0, 1] that include u0 exactly; returns (u, index of u0)."""
    low = max(1, int(round(u0 * (count - 1))))
    high = max(1, count - 1 - low)
    below = np.linspace(0.0, u0, low + 1) if u0 > 0 else np.array([0.0])
    above = np.linspace(u0, 1.0, high + 1)[1:] if u0 < 1 else np.array([])
    u = np.concatenate((below, above))
    return u, len(below) - 1


def searchGrid(knotsMm: np.ndarray, tSpacingMm: float) -> np.ndarray:
    """The t at which the cuts are searched: every tSpacingMm, and every patch boundary (knotsMm)."""
    tMax = knotsMm[-1]
    return np.unique(np.concatenate((np.linspace(0.0, tMax, int(np.ceil(tMax / tSpacingMm)) + 1), knotsMm)))


def cutTolerance(levels) -> float:
    """|n . S - level| below which a cut lies on its plane."""
    return 1e-10 + 64 * np.finfo(float).eps * float(np.abs(levels).max(initial=0.0))


class CutSearch:
    """Heights n . S of the iso-curves as polynomials (IsoCurves), evaluated on the search grid tGrid and at
    any (column, patch, t); tables flattened for np.take, index column * K + patch."""

    def __init__(self, curves, normal, tGrid):
        self.tGrid = tGrid
        self.patchCount = curves.patchCount
        self.heightCoefficients = curves.heightCoefficients(normal)  # (A, K, 4)
        self.knotsMm, self.inverseLengths = curves.knotsMm[:-1], 1.0 / curves.lengthsMm
        gridPatch, gridS = curves.patchAndLocal(tGrid)
        self.gridPatch = gridPatch
        self.intervalPatch = gridPatch[:-1]  # each interval [tGrid[b], tGrid[b + 1]] lies in one patch
        self.gridS = gridS
        self.sigmaGrid = gridPatch + gridS

    # Made where first used (the compiled search needs them only for its rare guarded cuts and folded
    # iso-curves); threads that make them at once make the same ones.
    @functools.cached_property
    def flatHeights(self):
        return [np.ascontiguousarray(self.heightCoefficients[..., p]).ravel() for p in range(4)]

    @functools.cached_property
    def gridPieces(self):
        gridPatch = self.gridPatch
        return [(int(k), slice(int(np.searchsorted(gridPatch, k, side="left")),
                               int(np.searchsorted(gridPatch, k, side="right"))))
                for k in np.unique(gridPatch)]  # tGrid is sorted: each patch's t are a slice

    def patchAndLocal(self, sigma):
        """(patch, s) of cuts given as sigma = patch + s (finite)."""
        patch = np.minimum(sigma.astype(np.int16), self.patchCount - 1)
        return patch, sigma - patch

    def sigmaOf(self, t, patch):
        return patch + (t - self.knotsMm[patch]) * self.inverseLengths[patch]

    def tOf(self, sigma):
        patch, s = self.patchAndLocal(sigma)
        return self.knotsMm[patch] + s / self.inverseLengths[patch]

    def patchOf(self, t) -> np.ndarray:
        return np.clip(np.searchsorted(self.knotsMm, t, side="right") - 1, 0, self.patchCount - 1).astype(np.int16)

    def heightsOnGrid(self, columns) -> np.ndarray:
        """(len(columns), B): n . S(u[a], tGrid[b])."""
        heights = np.empty((len(columns), len(self.tGrid)))
        for k, gridIndices in self.gridPieces:
            c0, c1, c2, c3 = (self.heightCoefficients[columns, k, power][:, None] for power in range(4))
            s = self.gridS[gridIndices]
            heights[:, gridIndices] = ((c3 * s + c2) * s + c1) * s + c0
        return heights

    def coefficientsAt(self, columns, patch):
        """The height polynomials' coefficients (c0, c1, c2, c3) of iso-curves columns on patches patch."""
        flat = columns * self.patchCount + patch
        return [np.take(table, flat) for table in self.flatHeights]

    def heightAndSlope(self, columns, patch, t, slope: bool = True):
        """n . S and n . dS/dt at (u[columns], t) on the given patches (flat arrays)."""
        s = (t - self.knotsMm[patch]) * self.inverseLengths[patch]
        c0, c1, c2, c3 = self.coefficientsAt(columns, patch)
        height = ((c3 * s + c2) * s + c1) * s + c0
        if not slope:
            return height
        return height, ((3.0 * c3 * s + 2.0 * c2) * s + c1) * self.inverseLengths[patch]


def guardedNewton(heightAndSlope, t, level, low, high, lowSign, bracketed, tolerance: float, iterations: int):
    """Safeguarded Newton steps on height(t) = level, in place on flat arrays: each cut stays in [low, high],
    the interval of tGrid where its crossing was found; where the heights at its ends bracket the level
    (bracketed), a step that would leave the part of it still known to hold the crossing is a bisection instead.
    Unguarded, a step can reach another sheet's crossing where the surface folds (not the one chosen), or stall
    where the plane is almost tangent to the iso-curve, as at the end of a transversal curve. Converged points
    drop out of the iterations."""
    active = np.arange(len(t))
    for _ in range(iterations):
        height, slope = heightAndSlope(active, t[active])
        residual = height - level[active]
        unconverged = np.abs(residual) >= tolerance
        active, residual, slope = active[unconverged], residual[unconverged], slope[unconverged]
        if not len(active):
            break
        at = t[active]
        onLowSide = np.sign(residual) == lowSign[active]
        guarded = bracketed[active]
        low[active] = np.where(guarded & onLowSide, at, low[active])
        high[active] = np.where(guarded & ~onLowSide, at, high[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = at - residual / slope
        lo, hi = low[active], high[active]
        outside = ~np.isfinite(newton) | (newton <= lo) | (newton >= hi)
        t[active] = np.where(guarded & outside, 0.5 * (lo + hi),
                             np.where(np.isfinite(newton), np.clip(newton, lo, hi), at))
    return t


def refineFrom(search: CutSearch, columns, heights, heightRows, level, t, tolerance: float):
    """guardedNewton from cuts t of iso-curves columns (heights[heightRows]: their heights on tGrid), each in
    its interval of tGrid and evaluated on that interval's patch."""
    tGrid = search.tGrid
    interval = np.clip(np.searchsorted(tGrid, t, side="right") - 1, 0, len(tGrid) - 2)
    low, high = tGrid[interval], tGrid[interval + 1]
    lowSign = np.sign(heights[heightRows, interval] - level)
    bracketed = lowSign * np.sign(heights[heightRows, interval + 1] - level) < 0
    patch = search.intervalPatch[interval]
    return guardedNewton(lambda indices, at: search.heightAndSlope(columns[indices], patch[indices], at),
                         t.copy(), level, low, high, lowSign, bracketed, tolerance, 40)
