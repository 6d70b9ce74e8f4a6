"""Polylines: arc length and resampling. Pure numpy, no MRML.

A curve arrives here as the dense polyline that Slicer interpolates from the control points
(what the user sees). Resampling is piecewise linear along that polyline, so lengths measured on
the resampled curve agree with Slicer's own curve length.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError


def cumulativeArcLengthMm(points: np.ndarray) -> np.ndarray:
    """Arc length from the first point to each point of a polyline (N, 3) -> (N,)."""
    segmentLengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(segmentLengths)))


def validatedPolyline(points, curveName: str = "curve") -> np.ndarray:
    """The polyline as a float (N, 3) array; raises when it cannot define a curve."""
    return validatedPolylineAndLengths(points, curveName)[0]


def validatedPolylineAndLengths(points, curveName: str = "curve") -> tuple[np.ndarray, np.ndarray]:
    """validatedPolyline(points), and its cumulativeArcLengthMm (computed once for both)."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CurvedSectionsError(f"{curveName}: expected an array of 3D points, got shape {points.shape}")
    if len(points) < 2:
        raise CurvedSectionsError(f"{curveName}: needs at least 2 points, has {len(points)}")
    if not np.all(np.isfinite(points)):
        raise CurvedSectionsError(f"{curveName}: has non-finite (NaN or infinite) coordinates")
    lengths = cumulativeArcLengthMm(points)
    if lengths[-1] <= 1e-9 * max(1.0, np.abs(points).max()):
        raise CurvedSectionsError(f"{curveName}: all points coincide, the curve has zero length")
    return points, lengths


def resampleByArcLengthMm(points, stepMm: float, curveName: str = "curve") -> tuple[np.ndarray, np.ndarray]:
    """Samples every stepMm of arc length, starting at the first point.

    Returns (samples (N, 3), arcLengthsMm (N,)) with arcLengthsMm[i] = i * stepMm exactly. The last
    sample lies within stepMm of the curve's end (the remainder is not stretched, so that the
    spacing stays exactly stepMm and a flattened image keeps true millimetres).
    """
    if not stepMm > 0:
        raise CurvedSectionsError(f"step must be > 0 mm, got {stepMm}")
    points = validatedPolyline(points, curveName)
    lengths = cumulativeArcLengthMm(points)
    keep = np.concatenate(([True], np.diff(lengths) > 0))  # np.interp needs increasing abscissae
    points, lengths = points[keep], lengths[keep]
    count = int(np.floor(lengths[-1] / stepMm + 1e-9)) + 1
    arcLengthsMm = np.arange(count) * float(stepMm)
    samples = np.column_stack([np.interp(arcLengthsMm, lengths, points[:, axis]) for axis in range(3)])
    return samples, arcLengthsMm


# Control points closer than this (relative to the coordinates' magnitude, at least 1 mm) are the same point.
COINCIDENT_RELATIVE_TOLERANCE = 1e-9


def mergeCoincidentPoints(points) -> tuple[np.ndarray, int]:
    """(points without the consecutive repeats of a point, how many were dropped), as Slicer's curve display
    shows them: a spline through a point given twice doubles back on itself (its tangent there is undefined).

    Points count as coincident within COINCIDENT_RELATIVE_TOLERANCE of the largest coordinate (at least 1 mm).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) < 2:
        return points, 0
    scale = max(1.0, float(np.abs(points).max())) if np.all(np.isfinite(points)) else 1.0
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate(([True], ~(steps <= COINCIDENT_RELATIVE_TOLERANCE * scale)))
    return points[keep], int(len(points) - keep.sum())


def thinnedPoints(points, maxPoints: int) -> tuple[np.ndarray, float, float]:
    """(at most maxPoints points along the polyline through points, equally spaced in arc length, first and last
    kept; their spacing in mm; the largest distance of a given point from the polyline through the kept ones).

    Points that are already few enough are returned as they are (spacing and distance 0). Centrelines exported by
    other tools may have a point every few micrometres: a curve through the thinned points is the same curve, and
    MRML adds control points one at a time (each addition costs time proportional to the points already there).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) <= maxPoints:
        return points, 0.0, 0.0
    lengths = cumulativeArcLengthMm(points)
    arcLengthsMm = np.linspace(0.0, lengths[-1], maxPoints)
    thinned = np.column_stack([np.interp(arcLengthsMm, lengths, points[:, axis]) for axis in range(3)])
    # Each given point's distance from the thinned polyline's segment over its own arc length (an upper bound).
    segment = np.clip(np.searchsorted(arcLengthsMm, lengths, side="right") - 1, 0, maxPoints - 2)
    start, end = thinned[segment], thinned[segment + 1]
    direction = end - start
    squared = np.einsum("ij,ij->i", direction, direction)
    t = np.clip(np.einsum("ij,ij->i", points - start, direction) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    distances = np.linalg.norm(points - (start + t[:, np.newaxis] * direction), axis=1)
    return thinned, float(arcLengthsMm[1]), float(distances.max())
