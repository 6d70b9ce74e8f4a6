"""Planes perpendicular to a curve, in a rotation-minimizing frame: the straightened volume's geometry.
Pure numpy, no MRML.

- **Samples**: the curve (Slicer's dense polyline) every spacingMm of arc length from its first point; the
  tangent at each sample is the chord between the points tangentHalfChordMm before and after it along the curve
  (exact on circles and helices, whose chords through symmetric points are parallel to the tangent).
- **Frame**: rotation-minimizing, by the double reflection method (W. Wang, B. Juttler, D. Zheng, Y. Liu,
  *Computation of rotation minimizing frames*, ACM Transactions on Graphics 27(1), 2008): the first axis r0
  at the first sample is reflected in the bisector plane of each chord, then in the plane that takes the
  reflected tangent onto the next tangent. The frame does not twist about the tangent (its angular velocity
  has no tangential component), so a straight tube stays put from plane to plane and a helix does not spin.
- **Plane grid**: plane k is centred on sample k, its pixel (i, j) at
  centre + (i - c) * step * u_k + (j - c) * step * v_k with c = (n - 1) / 2, u_k the frame's first axis and
  v_k = t_k x u_k (so (u, v, t) is right-handed): the curve is on the centre pixel of every plane.
- **Voxels back to 3D**: a straightened volume's mapping (the 3D point of every voxel centre), and trilinear
  interpolation between voxel centres for continuous (i, j, k) positions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from CurvedSectionsLib.compute.Threads import forRowBlocks
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Curves import validatedPolylineAndLengths

# Largest straightened volume, in voxels: the mapping (3 doubles a voxel) and the image take about 0.9 GB.
MAX_CROSS_SECTION_VOXELS = 32 * 1024 * 1024
# Half the chord that gives a sample's tangent, mm (at most half the spacing)
TANGENT_HALF_CHORD_MM = 0.5


@dataclasses.dataclass(frozen=True)
class PlaneFrames:
    """Planes perpendicular to a curve: one row per plane, vectors in the curve's frame (RAS)."""

    arcLengthsMm: np.ndarray  # (planes,)
    centers: np.ndarray  # (planes, 3): the curve's points
    tangents: np.ndarray  # (planes, 3): unit tangents, the planes' normals
    axesU: np.ndarray  # (planes, 3): first in-plane axis, image columns i
    axesV: np.ndarray  # (planes, 3): second in-plane axis t x u, image rows j
    curveLengthMm: float
    spacingMm: float

    @property
    def count(self) -> int:
        return len(self.arcLengthsMm)


def _pointsAtArcLengths(points: np.ndarray, lengths: np.ndarray, arcLengthsMm: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(arcLengthsMm, lengths, points[:, axis]) for axis in range(3)])


def curveSamples(curvePoints, spacingMm: float, curveName: str = "curve"):
    """(arcLengthsMm, points, unit tangents, curve length) of the curve every spacingMm from its first point."""
    if not (isinstance(spacingMm, (int, float)) and np.isfinite(spacingMm) and spacingMm > 0):
        raise CurvedSectionsError(f"spacing must be > 0 mm, got {spacingMm!r}")
    points, lengths = validatedPolylineAndLengths(curvePoints, curveName)
    keep = np.concatenate(([True], np.diff(lengths) > 0))
    points, lengths = points[keep], lengths[keep]
    curveLengthMm = float(lengths[-1])
    count = int(np.floor(curveLengthMm / spacingMm + 1e-9)) + 1
    arcLengthsMm = np.arange(count) * float(spacingMm)
    h = min(TANGENT_HALF_CHORD_MM, 0.5 * spacingMm, 0.25 * curveLengthMm)
    at = lambda offsetMm: _pointsAtArcLengths(points, lengths, np.clip(arcLengthsMm + offsetMm, 0.0, curveLengthMm))
    tangents = at(h) - at(-h)
    # Within h of an end, the one-sided second-order difference (-3 P(s) + 4 P(s + h) - P(s + 2 h)) / 2h
    start, end = arcLengthsMm - h < -1e-12, arcLengthsMm + h > curveLengthMm + 1e-12
    if start.any() or end.any():
        here, forward, backward = at(0.0), 4.0 * at(h) - at(2.0 * h), 4.0 * at(-h) - at(-2.0 * h)
        tangents[start] = (forward - 3.0 * here)[start]
        tangents[end] = (3.0 * here - backward)[end]
    norms = np.linalg.norm(tangents, axis=1)
    if np.any(norms <= 1e-12):
        raise CurvedSectionsError(f"{curveName}: the tangent is undefined at {int(np.sum(norms <= 1e-12))} samples")
    return arcLengthsMm, _pointsAtArcLengths(points, lengths, arcLengthsMm), tangents / norms[:, None], curveLengthMm


def perpendicularAxis(tangent: np.ndarray, preferred: np.ndarray) -> np.ndarray:
    """preferred made orthogonal to tangent (unit); where it is along the tangent, the perpendicular closest to
    patient S, else A, else R (RAS)."""
    for candidate in (preferred, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        candidate = np.asarray(candidate, dtype=float)
        projected = candidate - (candidate @ tangent) * tangent
        norm = np.linalg.norm(projected)
        if norm > 1e-6 * max(1.0, np.linalg.norm(candidate)):
            return projected / norm
    raise AssertionError("unreachable: S, A and R cannot all be along one tangent")


def rotationMinimizingAxes(points: np.ndarray, tangents: np.ndarray, firstAxis: np.ndarray) -> np.ndarray:
    """The first axis r_k of a rotation-minimizing frame along the points (double reflection, Wang et al. 2008).

    points, tangents: (N, 3), unit tangents; firstAxis: r_0, orthogonal to tangents[0]. Returns (N, 3) unit vectors,
    each orthogonal to its tangent (re-orthogonalized against round-off). The recurrence is sequential: it runs on
    Python floats (a tenth of the time of numpy's calls on 3-vectors).
    """
    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def reflect(vector, normal, scale):  # vector - scale * (normal . vector) * normal
        factor = scale * dot(normal, vector)
        return (vector[0] - factor * normal[0], vector[1] - factor * normal[1], vector[2] - factor * normal[2])

    pointList, tangentList = np.asarray(points, float).tolist(), np.asarray(tangents, float).tolist()
    axis = tuple(float(value) for value in firstAxis)
    axes = [axis]
    for index in range(len(pointList) - 1):
        here, there = pointList[index], pointList[index + 1]
        tangent, nextTangent = tangentList[index], tangentList[index + 1]
        chord = (there[0] - here[0], there[1] - here[1], there[2] - here[2])
        c1 = dot(chord, chord)
        if c1 > 1e-24:  # reflection 1, in the bisector plane of the chord
            axisL, tangentL = reflect(axis, chord, 2.0 / c1), reflect(tangent, chord, 2.0 / c1)
        else:
            axisL, tangentL = axis, tangent
        second = (nextTangent[0] - tangentL[0], nextTangent[1] - tangentL[1], nextTangent[2] - tangentL[2])
        c2 = dot(second, second)
        axis = reflect(axisL, second, 2.0 / c2) if c2 > 1e-24 else axisL  # reflection 2
        axis = reflect(axis, nextTangent, 1.0)
        norm = dot(axis, axis) ** 0.5
        axis = (axis[0] / norm, axis[1] / norm, axis[2] / norm)
        axes.append(axis)
    return np.array(axes, dtype=float).reshape(len(pointList), 3)


def planeFrames(curvePoints, spacingMm: float, firstAxisHint, curveName: str = "curve") -> PlaneFrames:
    """Planes every spacingMm along the curve, their first axis starting as firstAxisHint made perpendicular to the
    first tangent (the ruled section's ruling, for the logic) and carried along without twist."""
    arcLengthsMm, centers, tangents, curveLengthMm = curveSamples(curvePoints, spacingMm, curveName)
    firstAxis = perpendicularAxis(tangents[0], np.asarray(firstAxisHint, dtype=float))
    axesU = rotationMinimizingAxes(centers, tangents, firstAxis)
    axesV = np.cross(tangents, axesU)
    return PlaneFrames(arcLengthsMm, centers, tangents, axesU, axesV, curveLengthMm, float(spacingMm))


def planePixelCount(sizeMm: float, stepMm: float) -> int:
    """Pixels along each side of a plane sizeMm wide: odd, so that the curve is on the centre pixel; the outer pixel
    centres lie within sizeMm / 2 of the curve."""
    for name, value in (("size", sizeMm), ("step", stepMm)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise CurvedSectionsError(f"{name} must be > 0 mm, got {value!r}")
    return 2 * int(np.floor(0.5 * sizeMm / stepMm + 1e-9)) + 1


def checkVoxelCount(planes: int, pixels: int, maxVoxels: int = MAX_CROSS_SECTION_VOXELS) -> None:
    voxels = planes * pixels * pixels
    if voxels > maxVoxels:
        raise CurvedSectionsError(
            f"the cross-sections would be {planes} planes of {pixels} x {pixels} = {voxels:,} voxels, over the limit "
            f"of {maxVoxels:,}; use a larger spacing or step, or a smaller size")


def planeOffsetsMm(pixels: int, stepMm: float) -> np.ndarray:
    """In-plane coordinate of each pixel index from the plane's centre, mm."""
    return (np.arange(pixels) - 0.5 * (pixels - 1)) * float(stepMm)


def planeGridPoints(frames: PlaneFrames, pixels: int, stepMm: float, out: np.ndarray | None = None) -> np.ndarray:
    """(planes, rows j, columns i, 3): the point of every pixel centre, centre + a_i u + a_j v. One component at a time
    (three passes over (planes, rows, columns), no 4D temporaries; the fastest numpy layout tried), blocks of planes
    on the sampling threads."""
    offsets = planeOffsetsMm(pixels, stepMm)
    points = np.empty((frames.count, pixels, pixels, 3)) if out is None else out

    def fill(first, end):
        for axis in range(3):
            np.add((frames.axesU[first:end, axis, None] * offsets)[:, None, :],
                   (frames.axesV[first:end, axis, None] * offsets + frames.centers[first:end, axis, None])[:, :, None],
                   out=points[first:end, ..., axis])
    forRowBlocks(fill, frames.count, pixels * pixels)
    return points


def straightenedIjkToRas(stepMm: float, spacingMm: float, pixels: int) -> np.ndarray:
    """Geometry of a straightened volume in its own frame (it is not placed in the patient).

    Columns i toward patient left (-R), rows j toward anterior (+A), planes k toward inferior (-S), in mm: the
    axial slice view shows one cross-section upright and scrolls along the curve, the coronal and sagittal views show
    the straightened vessel from its start at the top. The curve is the line R = A = 0, at S = -arc length.
    """
    centre = 0.5 * (pixels - 1) * float(stepMm)
    matrix = np.eye(4)
    matrix[:3, :3] = np.diag([-float(stepMm), float(stepMm), -float(spacingMm)])
    matrix[:3, 3] = [centre, -centre, 0.0]
    return matrix


def voxelToPoint(mapping: np.ndarray, voxels_IJK) -> np.ndarray:
    """3D points (..., 3) of continuous voxel positions (..., 3) = (i, j, k) of a straightened volume whose mapping is
    (planes, rows, columns, 3): trilinear between voxel centres; NaN outside the voxel centres' box."""
    voxels = np.asarray(voxels_IJK, dtype=float)
    sizes = np.array([mapping.shape[2], mapping.shape[1], mapping.shape[0]])
    inside = np.all((voxels >= -1e-9) & (voxels <= sizes - 1 + 1e-9), axis=-1)
    safe = np.where(inside[..., None], voxels, 0.0)
    low = np.clip(np.floor(safe).astype(int), 0, np.maximum(sizes - 2, 0))
    fraction = np.clip(safe - low, 0.0, 1.0)
    high = np.minimum(low + 1, sizes - 1)
    result = np.zeros(voxels.shape[:-1] + (3,))
    for corner in range(8):
        pick = [(corner >> axis) & 1 for axis in range(3)]
        index = [np.where(pick[axis], high[..., axis], low[..., axis]) for axis in range(3)]
        weight = np.prod([fraction[..., axis] if pick[axis] else 1.0 - fraction[..., axis] for axis in range(3)],
                         axis=0)
        result += weight[..., None] * mapping[index[2], index[1], index[0]]
    result[~inside] = np.nan
    return result


def denseVoxelPath(voxels_IJK, samplesPerVoxel: int = 10) -> np.ndarray:
    """The straight segments between consecutive voxel positions (N, 3), sampled samplesPerVoxel per voxel."""
    voxels = np.asarray(voxels_IJK, dtype=float).reshape(-1, 3)
    pieces = [voxels[:1]]
    for start, end in zip(voxels[:-1], voxels[1:]):
        count = max(1, int(np.ceil(np.linalg.norm(end - start) * samplesPerVoxel)))
        pieces.append(start + (np.arange(1, count + 1)[:, None] / count) * (end - start))
    return np.concatenate(pieces)


def foldedVoxelFraction(mapping: np.ndarray) -> float:
    """Fraction of a straightened volume's voxels where the map from voxels to 3D turns over (the Jacobian's
    determinant not positive): where the planes reach farther from the curve than its radius of curvature,
    neighbouring planes cross, a 3D point belongs to several voxels and the inverse map is ambiguous."""
    if min(mapping.shape[:3]) < 2:
        return 0.0
    alongK, alongJ, alongI = (np.gradient(mapping, axis=axis) for axis in range(3))
    determinant = np.einsum("...i,...i->...", np.cross(alongI, alongJ), alongK)
    finite = np.isfinite(determinant)
    return float(np.mean(determinant[finite] <= 0)) if finite.any() else 0.0
