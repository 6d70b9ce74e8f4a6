"""Step 4 of the flattening: one line, and one plane of the family, per image column.

C'_u0 is turned so that the lines (the flattened transversal curves, all parallel to that of M_0) run along +y
and C'_u0 toward +x. Each image column c has its own plane: the one through the point of C_u0 that is where
C'_u0 reaches the column's x (the same fraction of the way from M_j to M_j+1), column 0's through M_0.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from CurvedSectionsLib.geometry.flattening import Compiled
from CurvedSectionsLib.geometry.flattening.CutSearch import cutTolerance, guardedNewton
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import ReferenceCurve, refuseWhere

MINIMUM_LINE_SINE = 0.1  # refuse where the lines come closer than this to tangent to C'_u0


@dataclasses.dataclass(frozen=True)
class LineOrigins:
    """Where the line of each image column crosses C_u0: in 3D on C_u0 (parameter t), and in the plane on C'_u0."""

    t: np.ndarray  # (C,)
    points_RAS: np.ndarray  # (C, 3): on C_u0
    points2D: np.ndarray  # (C, 2): on C'_u0, x = the column's x exactly


def turnedToTheLines(reference2D, crossAngle: float) -> tuple[np.ndarray, bool]:
    """C'_u0 turned so that the lines, at crossAngle from its first chord, run along +y and C'_u0 goes toward
    +x; returns (the turned C'_u0, whether y increases along the lines with u)."""
    rowsAlongIncreasingU = bool(np.sin(crossAngle) > 0)
    lineAngle = crossAngle if rowsAlongIncreasingU else crossAngle + np.pi
    rotation = np.array([[np.sin(lineAngle), -np.cos(lineAngle)], [np.cos(lineAngle), np.sin(lineAngle)]])
    return reference2D @ rotation.T, rowsAlongIncreasingU


def checkLinesCrossReference(reference2D, spacingMm: float) -> None:
    """The lines (along y) must stay well away from tangent to C'_u0, or they would overlap."""
    along, across = np.diff(reference2D[:, 0]), np.diff(reference2D[:, 1])
    sine = along / np.hypot(along, across)  # of the angle between a chord of C'_u0 and the lines
    refuseWhere(sine < MINIMUM_LINE_SINE, lambda j: (
        f"the flattened transversal lines come close to tangent to the reference curve at M_{j} "
        f"({j * spacingMm:.1f} mm along it, |sin| = {abs(sine[j]):.3f} < {MINIMUM_LINE_SINE}): they would overlap"))


def lineOrigins(reference: ReferenceCurve, reference2D, normal, stepMm: float) -> LineOrigins:
    """One line per image column, every stepMm in x along C'_u0 (the flattened reference curve, reference2D,
    turned so that x increases along it): its point on C'_u0 where the polyline of the M'_j reaches that x,
    and its plane, the plane of the family through the point of C_u0 in the same place between M_j and
    M_j+1 (its level n . M interpolated as the point is, the point found on C_u0 by guarded Newton steps
    between t_j and t_j+1). Column 0 is the plane through M_0 itself."""
    lineX = reference2D[:, 0]
    columns = int(np.floor((lineX[-1] - lineX[0]) / stepMm + 1e-9)) + 1
    x = lineX[0] + np.arange(columns) * stepMm
    j = np.minimum(np.maximum(np.searchsorted(lineX, x, side="right") - 1, 0), len(lineX) - 2)
    weight = (x - lineX[j]) / (lineX[j + 1] - lineX[j])
    levels = reference.points_RAS @ normal
    level = (1 - weight) * levels[j] + weight * levels[j + 1]
    t = _levelCrossings(reference, normal, j, weight, level, cutTolerance(levels))
    t[weight == 0] = reference.t[j[weight == 0]]  # on an M_j exactly (column 0 at least)
    y = (1 - weight) * reference2D[j, 1] + weight * reference2D[j + 1, 1]
    curve, kernels = reference.curves, Compiled.isoCurveKernels()
    if kernels is not None:
        points_RAS = np.empty((columns, 3))
        kernels.isoCurvePoints(curve.coefficients, 0, curve.innerKnotsMm, curve.knotsMm, curve.lengthsMm, t,
                               points_RAS)
    else:
        points_RAS = curve.evaluate(0, t)
    return LineOrigins(t, points_RAS, np.column_stack((x, y)))


def _levelCrossings(reference: ReferenceCurve, normal, j, weight, level, tolerance: float) -> np.ndarray:
    """t on C_u0 (between t_j and t_j+1, from weight of the way) where n . S(u0, t) = level: guarded Newton steps
    on the height polynomials of iso-curve 0, each at its t's patch."""
    curve = reference.curves  # its iso-curve 0: C_u0
    levels = reference.points_RAS @ normal
    low, high = reference.t[j], reference.t[j + 1]
    lowSign = np.sign(levels[j] - level)
    bracketed = lowSign * np.sign(levels[j + 1] - level) < 0
    start = (1 - weight) * low + weight * high
    heights = curve.heightCoefficients(normal)[0]  # (K, 4)
    knots, inverseLengths = curve.knotsMm[:-1], 1.0 / curve.lengthsMm
    kernels = Compiled.isoCurveKernels()
    if kernels is not None:  # guardedNewton's steps point by point
        kernels.isoCurveLevelCrossings(np.ascontiguousarray(heights), curve.innerKnotsMm, knots, inverseLengths,
                                       level, low, high, lowSign, bracketed, tolerance, 40, start)
        return start

    def heightAndSlope(indices, at):
        patch = np.searchsorted(curve.innerKnotsMm, at, side="right")
        s = (at - knots[patch]) * inverseLengths[patch]
        c0, c1, c2, c3 = heights[patch].T
        return ((c3 * s + c2) * s + c1) * s + c0, ((3.0 * c3 * s + 2.0 * c2) * s + c1) * inverseLengths[patch]
    return guardedNewton(heightAndSlope, start, level, low, high, lowSign, bracketed, tolerance, 40)
