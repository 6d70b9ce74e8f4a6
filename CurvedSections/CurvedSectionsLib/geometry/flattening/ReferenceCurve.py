"""Steps 1 to 3 of the flattening (paper section 4 and its Appendix after Bennis et al. 1991):

1. the reference curve C_u0 = {u = u0}, sampled at points M_j every spacingMm of its arc length, with the
   surface's unit normals there;
2. the planes' orientation: the normal n of the family of parallel planes (given, or the main axis of C_u0),
   each plane cutting the surface across C_u0;
3. C_u0 flattened, keeping the chords M_j M_j+1 and the turning angle in the tangent plane at each M_j (its
   discrete geodesic curvature): C'_u0 in the plane, M'_0 at the origin, M'_0 M'_1 along +x.
Where numba is installed, the points, lengths, normals and turning angles run SurfaceKernels' iso-curve kernels
(Compiled.isoCurveKernels); the numpy path computes the same quantities with np.cross and np.linalg.norm.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame
from CurvedSectionsLib.geometry.flattening import Compiled

NORMAL_DELTA_U = 1e-4  # the finite differences in u of the normals on C_u0, as CoonsSurface.normals'


@dataclasses.dataclass(frozen=True)
class ReferenceCurve:
    u0: float
    t: np.ndarray  # (J,) surface parameter t of each M_j
    points_RAS: np.ndarray  # (J, 3): the M_j
    normals_RAS: np.ndarray  # (J, 3): unit surface normals at the M_j
    # the iso-curves u0, u0 - deltaU and u0 + deltaU (isoCurvesAround), made once for every step that needs them
    curves: object = dataclasses.field(default=None, repr=False, compare=False)


def unit(vector):
    return vector / np.linalg.norm(vector, axis=-1, keepdims=True)


def tangentialAngle(first, second, normal):
    """Signed angle from first to second, both projected on the plane of normal (about normal)."""
    first = first - np.sum(first * normal, axis=-1, keepdims=True) * normal
    second = second - np.sum(second * normal, axis=-1, keepdims=True) * normal
    return np.arctan2(np.sum(normal * np.cross(first, second), axis=-1), np.sum(first * second, axis=-1))


def refuseWhere(bad: np.ndarray, describe) -> None:
    """Raises at the first bad reference point, with describe(j) and the advice the checks share."""
    indices = np.flatnonzero(bad)
    if len(indices):
        raise CurvedSectionsError(f"{describe(int(indices[0]))}. Choose another plane orientation or reference "
                                  "curve position")


def neighboursInU(u0: float) -> tuple[float, float]:
    return min(max(u0 - NORMAL_DELTA_U, 0.0), 1.0), min(max(u0 + NORMAL_DELTA_U, 0.0), 1.0)


def isoCurvesAround(surface, u0: float):
    """surface.isoCurves([u0, u0 - NORMAL_DELTA_U, u0 + NORMAL_DELTA_U]), those within [0, 1]."""
    return surface.isoCurves([u0, *neighboursInU(u0)])


def referenceCurve(surface, u0: float, spacingMm: float) -> ReferenceCurve:
    """The iso-curve u = u0 across all patches, sampled every spacingMm of its arc length."""
    if not (isinstance(u0, (int, float)) and 0.0 <= u0 <= 1.0):
        raise CurvedSectionsError(f"the reference curve position u0 must lie in [0, 1], got {u0!r}")
    tMax = surface.knotsMm[-1]
    curves = isoCurvesAround(surface, u0)  # 0: the same points as surface.evaluate(u0, t), to round-off, faster
    lengthEstimate = arcLengthsMm(curves, np.linspace(0.0, tMax, 257))[-1]
    # M_j every spacingMm of the length of a polyline 4 times denser: the curve's arc length to (k h)^2 / 24
    # relative (k its curvature, h a quarter of the spacing), 1.6e-6 at 10 mm radius and a 1 mm step
    denseCount = int(min(max(np.ceil(lengthEstimate / (spacingMm / 4.0)), 256), 200_000)) + 1
    tDense = np.linspace(0.0, tMax, denseCount)
    arc = arcLengthsMm(curves, tDense)
    count = int(np.floor(arc[-1] / spacingMm + 1e-9)) + 1
    if count < 3:
        raise CurvedSectionsError(f"the reference curve u0 = {u0} is only {arc[-1]:.2f} mm long: "
                                  "too short to flatten")
    t = np.interp(np.arange(count) * spacingMm, arc, tDense)
    points, normals = pointsAndNormals(curves, u0, t)
    finite = np.isfinite(normals)
    refuseWhere(~(finite[:, 0] & finite[:, 1] & finite[:, 2]), lambda j: (
        f"the surface has no tangent plane at M_{j} ({j * spacingMm:.1f} mm along the reference curve u0 = {u0}): "
        "it is degenerate there (its curves meet or run along each other)"))
    return ReferenceCurve(float(u0), t, points, normals, curves)


def arcLengthsMm(curves, t) -> np.ndarray:
    """The arc length of iso-curve 0's polyline through its points at t, from t[0] to each."""
    kernels = Compiled.isoCurveKernels()
    if kernels is None:
        return cumulativeArcLengthMm(curves.evaluate(0, t))
    lengths = np.empty(len(t))
    kernels.isoCurveArcLengths(curves.coefficients, 0, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm, t,
                               lengths)
    return lengths


def pointsAndNormals(curves, u0: float, t) -> tuple[np.ndarray, np.ndarray]:
    """Iso-curve 0's points at t and the surface's unit normals there, surface.normals(u0, t)'s finite differences
    in u on the iso-curves u0 -/+ NORMAL_DELTA_U (curves = isoCurvesAround(surface, u0)); NaN where degenerate."""
    low, high = neighboursInU(u0)
    kernels = Compiled.isoCurveKernels()
    if kernels is not None:
        points, normals = np.empty((len(t), 3)), np.empty((len(t), 3))
        kernels.isoCurveNormals(curves.coefficients, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm, t,
                                high - low, points, normals)
        return points, normals
    alongU = (curves.evaluate(2, t) - curves.evaluate(1, t)) / (high - low)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = unit(np.cross(alongU, curves.derivativeT(0, t)))
    return curves.evaluate(0, t), normals


def planeNormal(reference: ReferenceCurve, normal_RAS=None) -> np.ndarray:
    """The planes' unit normal, pointing along the reference curve: given, or its main PCA axis."""
    if normal_RAS is None:
        normal = mainAxis(reference.points_RAS)
    else:
        normal = np.asarray(normal_RAS, dtype=float).reshape(-1)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)):
            raise CurvedSectionsError(f"the plane normal must be 3 finite numbers, got {normal_RAS!r}")
        length = np.linalg.norm(normal)
        if length < 1e-9:
            raise CurvedSectionsError("the plane normal has zero length")
        normal = normal / length
    if normal @ (reference.points_RAS[-1] - reference.points_RAS[0]) < 0:
        normal = -normal
    return normal


def mainAxis(points_RAS) -> np.ndarray:
    """pcaFrame(points_RAS).axisA_RAS, oriented from the first point to the last, without the rest of the frame
    (pcaFrame itself where the curve is closed and its first chord decides the sign)."""
    points_RAS = np.asarray(points_RAS, dtype=float)
    kernels = Compiled.flatteningKernels()
    if kernels is not None and points_RAS.ndim == 2 and points_RAS.shape[1] == 3 and len(points_RAS):
        centered = np.empty(points_RAS.shape)  # points_RAS - their mean, in one pass
        kernels.centeredPoints(np.ascontiguousarray(points_RAS), centered)
    else:
        centered = points_RAS - points_RAS.mean(axis=0)
    eigenvalues, eigenvectors = np.linalg.eigh(centered.T @ centered / max(len(points_RAS) - 1, 1))
    axis = eigenvectors[:, -1]
    along = (points_RAS[-1] - points_RAS[0]) @ axis
    if along < 0:
        return -axis
    if abs(along) < 1e-9 * np.sqrt(max(eigenvalues[-1], 1e-300)):
        return pcaFrame(points_RAS).axisA_RAS
    return axis


def checkPlanesCutAcross(reference: ReferenceCurve, normal, spacingMm: float) -> None:
    """Each plane must cut the surface across the reference curve: n . dS/dt / |dS/dt| > 1e-6 at every M_j."""
    curves, kernels = reference.curves, Compiled.isoCurveKernels()
    if kernels is not None:
        along = np.empty(len(reference.t))
        kernels.isoCurveAlongNormal(curves.coefficients, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm,
                                    reference.t, np.ascontiguousarray(normal, dtype=float), along)
    else:
        along = unit(curves.derivativeT(0, reference.t)) @ normal
    refuseWhere(along <= 1e-6, lambda j: (
        f"the planes do not cut the surface across the reference curve at M_{j} ({j * spacingMm:.1f} mm "
        f"along it; {int((along <= 1e-6).sum())} of {len(along)} points): the plane normal is nearly "
        "orthogonal to the reference curve there"))


def flattenReferenceCurve(reference: ReferenceCurve) -> tuple[np.ndarray, np.ndarray]:
    """C'_u0 in the plane (Appendix): chords kept, turning angles in the tangent planes kept.

    Returns (points (J, 2) with M'_0 at the origin and M'_0 M'_1 along +x, turning angles (J - 2,)).
    """
    points = reference.points_RAS
    kernels = Compiled.isoCurveKernels()
    if kernels is not None:
        numerators, denominators = np.empty(len(points) - 2), np.empty(len(points) - 2)
        lengths = np.empty(len(points) - 1)
        kernels.tangentialTurns(np.ascontiguousarray(points, dtype=float),
                                np.ascontiguousarray(reference.normals_RAS, dtype=float), numerators, denominators,
                                lengths)
        turning = np.arctan2(numerators, denominators)
    else:
        chords = np.diff(points, axis=0)
        turning = tangentialAngle(chords[:-1], chords[1:], reference.normals_RAS[1:-1])
        lengths = np.linalg.norm(chords, axis=1)
    headings = np.empty(len(lengths))
    headings[0] = 0.0
    np.cumsum(turning, out=headings[1:])
    points2D = np.empty((len(lengths) + 1, 2))
    points2D[0] = 0.0
    np.cumsum(lengths * np.cos(headings), out=points2D[1:, 0])
    np.cumsum(lengths * np.sin(headings), out=points2D[1:, 1])
    return points2D, turning


# The cross angle and the tangent of C_h,0 are made of single 3-vectors: on Python floats, which cost a few
# microseconds where each numpy call on 3 numbers costs some 10 to 40.

def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple:
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def transversalTangent(reference: ReferenceCurve, normal) -> np.ndarray:
    """Unit tangent of C_h,0 at M_0 (it lies in the plane and in the tangent plane: n x N_0), toward increasing u."""
    tangent = np.array(_cross(np.asarray(normal, dtype=float).tolist(), reference.normals_RAS[0].tolist()))
    tangent /= math.sqrt(_dot(tangent, tangent))
    curves, kernels = reference.curves, Compiled.isoCurveKernels()
    if kernels is not None:
        ends = np.empty((2, 3))
        for row, column in enumerate((1, 2)):
            kernels.isoCurvePoints(curves.coefficients, column, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm,
                                   reference.t[:1], ends[row:row + 1])
        towardU = ends[1] - ends[0]
    else:
        towardU = curves.evaluate(2, reference.t[0]) - curves.evaluate(1, reference.t[0])
    return tangent if tangent @ towardU >= 0 else -tangent


def crossAngleRad(reference: ReferenceCurve, normal) -> float:
    """The angle at M_0 from C_u0 (its first chord, as C'_u0 is made of chords) to C_h,0, about N_0: tangentialAngle
    of these 3-vectors."""
    first = (reference.points_RAS[1] - reference.points_RAS[0]).tolist()
    second, normal0 = transversalTangent(reference, normal).tolist(), reference.normals_RAS[0].tolist()
    first = [value - _dot(first, normal0) * n for value, n in zip(first, normal0)]
    second = [value - _dot(second, normal0) * n for value, n in zip(second, normal0)]
    return math.atan2(_dot(normal0, _cross(first, second)), _dot(first, second))
