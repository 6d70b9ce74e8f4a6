"""Synthetic CT-like phantom with analytic geometry, for tests and demos.

The anatomy is defined analytically in RAS millimetres (+x Right, +y Anterior, +z Superior),
independently of any voxel grid:

- body: elliptical cylinder along z of soft tissue (tissueHu) in air (airHu);
- aorta: tube of radius aortaRadiusMm (lumenHu) along a C1, non-planar centerline made of an
    ascending segment, a half-circle arch, a descending segment, a gentle bend toward the midline
    and a final descending segment;
- three branches (brachiocephalic, left carotid, left subclavian-like) leaving the top of the arch;
- a column of cylindrical vertebra-like blocks (boneHu) posterior to the aorta;
- a U-shaped dental arch of 14 ellipsoid teeth (toothHu) in an axial plane above the rest.

Every boundary is blended over edgeWidthMm with a tanh profile of a signed distance, so that
differently sampled grids can be compared with small interpolation error; edgeWidthMm=0 gives
hard edges. sampleAnatomy() evaluates the anatomy at arbitrary points and is the ground truth;
makePhantom() evaluates it at the voxel centres of a (possibly oblique, anisotropic) grid that
contains the whole anatomy.

Pure numpy: no vtk, slicer or qt here.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError

# Hounsfield values of the materials.
airHu = -1000.0
tissueHu = 40.0
lumenHu = 300.0
boneHu = 700.0
toothHu = 1500.0

# ---------------------------------------------------------------------------------------------
# Geometry constants (RAS millimetres)
# ---------------------------------------------------------------------------------------------

aortaRadiusMm = 12.0
ascendingStart_RAS = np.array([15.0, 25.0, -60.0])
ascendingEnd_RAS = np.array([15.0, 25.0, 40.0])
descendingStart_RAS = np.array([-20.0, -30.0, 40.0])
# A single arc joined C1 to two straight lines is always planar, so the descending aorta gets a
# second bend (toward the midline, in a coronal plane) to make the centerline truly 3D.
bendStart_RAS = np.array([-20.0, -30.0, -30.0])
bendRadiusMm = 60.0
bendAngleRad = math.radians(15.0)
descendingEndZMm = -110.0

archCenter_RAS = 0.5 * (ascendingEnd_RAS + descendingStart_RAS)
archRadiusMm = 0.5 * float(np.linalg.norm(descendingStart_RAS - ascendingEnd_RAS))

branchNames = ("brachiocephalic", "leftCarotid", "leftSubclavian")
branchArchAnglesRad = tuple(math.radians(a) for a in (60.0, 90.0, 120.0))  # 0 = ascending end
branchDirections_RAS = (
    np.array([0.30, 0.10, 1.0]),  # up, toward the right and slightly anterior
    np.array([-0.05, 0.0, 1.0]),  # nearly straight up
    np.array([-0.35, -0.05, 1.0]),  # up, toward the left and slightly posterior
)
branchRadiiMm = (5.0, 4.0, 4.0)
branchLengthMm = 45.0

vertebraCenter_RA = np.array([0.0, -65.0])  # x, y of the column axis
vertebraRadiusMm = 16.0
vertebraHeightMm = 20.0
vertebraGapMm = 6.0
vertebraFirstCenterZMm = -110.0
vertebraCount = 7  # centres at -110, -84, ..., 46, so the column spans z = -120 .. 56

# Dental arch: y = dentalArchApexYMm - x^2 / dentalArchCurvatureMm for |x| <= dentalArchHalfWidthMm.
dentalArchZMm = 135.0
dentalArchApexYMm = 60.0
dentalArchCurvatureMm = 36.0
dentalArchHalfWidthMm = 36.0
toothCount = 14
# Along the arch, across it (buccal-lingual) and vertical: centres are 8.2 mm apart along the arch,
# so neighbouring teeth leave a 2.6 mm gap that a panoramic section shows.
toothSemiAxesMm = np.array([2.8, 4.5, 9.0])

bodyCenter_RA = np.array([0.0, -10.0])
bodySemiAxesMm = np.array([65.0, 85.0])  # x, y
bodyZRangeMm = (-135.0, 155.0)

# Blending profile tails are negligible (< 1e-6 of the contrast) beyond this many edge widths.
_edgePaddingWidths = 8.0
_chunkPointCount = 1 << 19
_densePointSpacingMm = 0.4


# ---------------------------------------------------------------------------------------------
# Curve pieces: exact distance, arc-length parametrization, bounds
# ---------------------------------------------------------------------------------------------


class _Segment:
    """Straight piece from start to end."""

    def __init__(self, start_RAS, end_RAS):
        self.start = np.asarray(start_RAS, dtype=float)
        self.end = np.asarray(end_RAS, dtype=float)
        self.length = float(np.linalg.norm(self.end - self.start))
        self.direction = (self.end - self.start) / self.length

    def pointsAt(self, arcLengthsMm):
        return self.start + np.asarray(arcLengthsMm, dtype=float)[:, None] * self.direction

    def distance(self, points_RAS):
        offsets = points_RAS - self.start
        t = np.clip(offsets @ self.direction, 0.0, self.length)
        return np.linalg.norm(offsets - t[:, None] * self.direction, axis=1)

    def bounds(self):
        return np.minimum(self.start, self.end), np.maximum(self.start, self.end)


class _Arc:
    """Circle arc center + radius * (cos(a) u + sin(a) v), a in [0, sweep]; u, v orthonormal."""

    def __init__(self, center_RAS, radiusMm, u_RAS, v_RAS, sweepRad):
        self.center = np.asarray(center_RAS, dtype=float)
        self.radius = float(radiusMm)
        self.u = np.asarray(u_RAS, dtype=float)
        self.v = np.asarray(v_RAS, dtype=float)
        self.normal = np.cross(self.u, self.v)
        self.sweep = float(sweepRad)
        self.length = self.radius * self.sweep
        self.start, self.end = self.pointsAt(np.array([0.0, self.length]))

    def pointsAt(self, arcLengthsMm):
        angles = np.asarray(arcLengthsMm, dtype=float) / self.radius
        return self.center + self.radius * (np.cos(angles)[:, None] * self.u + np.sin(angles)[:, None] * self.v)

    def distance(self, points_RAS):
        offsets = points_RAS - self.center
        a = offsets @ self.u
        b = offsets @ self.v
        h = offsets @ self.normal
        # The nearest point of the full circle lies at the projected angle; if that angle is outside
        # the arc, distance to circle points grows with angular distance, so the nearest is an end.
        angles = np.mod(np.arctan2(b, a), 2.0 * np.pi)
        onArc = angles <= self.sweep
        toCircle = np.hypot(np.hypot(a, b) - self.radius, h)
        toStart = np.linalg.norm(points_RAS - self.start, axis=1)
        toEnds = np.minimum(toStart, np.linalg.norm(points_RAS - self.end, axis=1))
        return np.where(onArc, toCircle, toEnds)

    def bounds(self):
        samples = self.pointsAt(np.linspace(0.0, self.length, 129))
        slackMm = self.radius * (1.0 - math.cos(0.5 * self.sweep / 128)) + 1e-6
        return samples.min(axis=0) - slackMm, samples.max(axis=0) + slackMm


def _aortaPieces():
    """Ascending segment, arch, descending segment, bend, final descending segment (C1 joins)."""
    ascending = _Segment(ascendingStart_RAS, ascendingEnd_RAS)
    archU = (ascendingEnd_RAS - archCenter_RAS) / archRadiusMm
    # Starting along +z at the ascending end and sweeping pi through the top keeps both joins C1.
    arch = _Arc(archCenter_RAS, archRadiusMm, archU, np.array([0.0, 0.0, 1.0]), math.pi)
    descending = _Segment(descendingStart_RAS, bendStart_RAS)
    towardMidline = np.array([1.0, 0.0, 0.0])
    bendCenter_RAS = bendStart_RAS + bendRadiusMm * towardMidline
    bend = _Arc(bendCenter_RAS, bendRadiusMm, -towardMidline, np.array([0.0, 0.0, -1.0]), bendAngleRad)
    finalDirection = np.array([math.sin(bendAngleRad), 0.0, -math.cos(bendAngleRad)])
    finalLengthMm = (bend.end[2] - descendingEndZMm) / math.cos(bendAngleRad)
    final = _Segment(bend.end, bend.end + finalLengthMm * finalDirection)
    return [ascending, arch, descending, bend, final]


def _branchSegments(arch):
    segments = []
    for angleRad, direction in zip(branchArchAnglesRad, branchDirections_RAS):
        start = arch.pointsAt(np.array([angleRad * arch.radius]))[0]
        segments.append(_Segment(start, start + branchLengthMm * direction / np.linalg.norm(direction)))
    return segments


def _densePolyline(pieces, spacingMm=_densePointSpacingMm):
    """Concatenated samples of the pieces, at most spacingMm apart, joints not duplicated."""
    parts = []
    for index, piece in enumerate(pieces):
        count = max(1, math.ceil(piece.length / spacingMm))
        points = piece.pointsAt(np.linspace(0.0, piece.length, count + 1))
        parts.append(points if index == 0 else points[1:])
    return np.concatenate(parts)


def _pointsAtArcLength(pieces, arcLengthsMm):
    starts = np.concatenate([[0.0], np.cumsum([p.length for p in pieces])])
    points = []
    for s in np.asarray(arcLengthsMm, dtype=float):
        index = int(np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(pieces) - 1))
        points.append(pieces[index].pointsAt(np.array([s - starts[index]]))[0])
    return np.array(points)


# ---------------------------------------------------------------------------------------------
# Dental arch and spine curves
# ---------------------------------------------------------------------------------------------


def _dentalArchPoints(x):
    x = np.asarray(x, dtype=float)
    y = dentalArchApexYMm - x**2 / dentalArchCurvatureMm
    return np.stack([x, y, np.full_like(x, dentalArchZMm)], axis=-1)


def _dentalArchArcLength(x):
    """Analytic arc length of the parabola from its apex (x=0) to x, signed."""
    k = 2.0 / dentalArchCurvatureMm
    x = np.asarray(x, dtype=float)
    return 0.5 * x * np.sqrt(1.0 + (k * x) ** 2) + np.arcsinh(k * x) / (2.0 * k)


def _dentalArchPointsAtArcLength(arcLengthsMm):
    """Points at arc lengths measured from the x = -halfWidth end; exact on the parabola."""
    xTable = np.linspace(-dentalArchHalfWidthMm, dentalArchHalfWidthMm, 20001)
    sTable = _dentalArchArcLength(xTable) - _dentalArchArcLength(-dentalArchHalfWidthMm)
    return _dentalArchPoints(np.interp(arcLengthsMm, sTable, xTable))


def _dentalArchLengthMm():
    return float(2.0 * _dentalArchArcLength(dentalArchHalfWidthMm))


def _toothCenters():
    return _dentalArchPointsAtArcLength(np.linspace(0.0, _dentalArchLengthMm(), toothCount))


def _vertebraCentersZ():
    return vertebraFirstCenterZMm + (vertebraHeightMm + vertebraGapMm) * np.arange(vertebraCount)


# ---------------------------------------------------------------------------------------------
# Signed distances of the objects (negative inside)
# ---------------------------------------------------------------------------------------------


def _combineRadialAxial(radialMm, axialMm):
    """Exact signed distance of a finite extrusion from its radial and axial signed distances."""
    inside = np.minimum(np.maximum(radialMm, axialMm), 0.0)
    return inside + np.hypot(np.maximum(radialMm, 0.0), np.maximum(axialMm, 0.0))


def _ellipseLikeSignedDistance(offsets, semiAxes):
    """Signed-distance-like function of an axis-aligned ellipse (2D) or ellipsoid (3D).

    |p/r| (|p/r| - 1) / |p/r^2| is a smooth, cheap first-order approximation: exact for circles
    and spheres, accurate near the surface, which is all the tanh blending needs.
    """
    k0 = np.linalg.norm(offsets / semiAxes, axis=1)
    k1 = np.linalg.norm(offsets / semiAxes**2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        distance = k0 * (k0 - 1.0) / k1
    return np.where(k1 > 0.0, distance, -float(np.min(semiAxes)))


def _bodySignedDistance(points_RAS):
    radial = _ellipseLikeSignedDistance(points_RAS[:, :2] - bodyCenter_RA, bodySemiAxesMm)
    zMid = 0.5 * (bodyZRangeMm[0] + bodyZRangeMm[1])
    axial = np.abs(points_RAS[:, 2] - zMid) - 0.5 * (bodyZRangeMm[1] - bodyZRangeMm[0])
    return _combineRadialAxial(radial, axial)


def _spineSignedDistance(points_RAS):
    # Identical blocks stacked along z: the block with the nearest centre is the nearest block.
    periodMm = vertebraHeightMm + vertebraGapMm
    index = np.clip(np.rint((points_RAS[:, 2] - vertebraFirstCenterZMm) / periodMm), 0, vertebraCount - 1)
    centerZ = vertebraFirstCenterZMm + periodMm * index
    radial = np.linalg.norm(points_RAS[:, :2] - vertebraCenter_RA, axis=1) - vertebraRadiusMm
    axial = np.abs(points_RAS[:, 2] - centerZ) - 0.5 * vertebraHeightMm
    return _combineRadialAxial(radial, axial)


def _insideBounds(points_RAS, lower, upper):
    return np.all((points_RAS >= lower) & (points_RAS <= upper), axis=1)


def _unionSignedDistance(points_RAS, primitives, paddingMm):
    """Min of the primitives' signed distances, each evaluated only within its padded bounds.

    primitives: list of (lower, upper, signedDistanceFunction). Points outside every padded box
    get +inf, which the blending maps to "outside".
    """
    distance = np.full(len(points_RAS), np.inf)
    for lower, upper, signedDistance in primitives:
        mask = _insideBounds(points_RAS, lower - paddingMm, upper + paddingMm)
        if np.any(mask):
            distance[mask] = np.minimum(distance[mask], signedDistance(points_RAS[mask]))
    return distance


def _tubePrimitive(piece, radiusMm):
    lower, upper = piece.bounds()
    return lower - radiusMm, upper + radiusMm, lambda p: piece.distance(p) - radiusMm


def _toothPrimitive(center_RAS):
    """An ellipsoid whose first axis follows the dental arch at its centre."""
    tangent = np.array([1.0, -2.0 * center_RAS[0] / dentalArchCurvatureMm, 0.0])  # d/dx of the parabola
    tangent /= np.linalg.norm(tangent)
    axes = np.column_stack([tangent, np.cross([0.0, 0.0, 1.0], tangent), [0.0, 0.0, 1.0]])

    def signedDistance(points_RAS):
        return _ellipseLikeSignedDistance((points_RAS - center_RAS) @ axes, toothSemiAxesMm)

    reach = np.array([toothSemiAxesMm[1], toothSemiAxesMm[1], toothSemiAxesMm[2]])
    return center_RAS - reach, center_RAS + reach, signedDistance


def _boundsOf(primitives):
    lower = np.min([p[0] for p in primitives], axis=0)
    upper = np.max([p[1] for p in primitives], axis=0)
    return lower, upper


class _Anatomy:
    """The objects, in painting order (later objects are drawn over earlier ones)."""

    def __init__(self):
        self.aortaPieces = _aortaPieces()
        self.branchSegments = _branchSegments(self.aortaPieces[1])
        vessels = [_tubePrimitive(p, aortaRadiusMm) for p in self.aortaPieces]
        vessels += [_tubePrimitive(s, r) for s, r in zip(self.branchSegments, branchRadiiMm)]
        self.toothCenters = _toothCenters()
        teeth = [_toothPrimitive(c) for c in self.toothCenters]
        centersZ = _vertebraCentersZ()
        spineLower = np.array([*(vertebraCenter_RA - vertebraRadiusMm), centersZ[0] - 0.5 * vertebraHeightMm])
        spineUpper = np.array([*(vertebraCenter_RA + vertebraRadiusMm), centersZ[-1] + 0.5 * vertebraHeightMm])
        bodyLower = np.array([*(bodyCenter_RA - bodySemiAxesMm), bodyZRangeMm[0]])
        bodyUpper = np.array([*(bodyCenter_RA + bodySemiAxesMm), bodyZRangeMm[1]])
        # Each layer: (hu, lower, upper, list of primitives whose union is the object).
        self.layers = [
            (tissueHu, bodyLower, bodyUpper, [(bodyLower, bodyUpper, _bodySignedDistance)]),
            (boneHu, spineLower, spineUpper, [(spineLower, spineUpper, _spineSignedDistance)]),
            (lumenHu, *_boundsOf(vessels), vessels),
            (toothHu, *_boundsOf(teeth), teeth),
        ]
        self.bounds = (bodyLower, bodyUpper)


_anatomy = _Anatomy()


def _insideFraction(signedDistanceMm, edgeWidthMm):
    if edgeWidthMm == 0.0:
        return (signedDistanceMm <= 0.0).astype(float)
    return 0.5 * (1.0 - np.tanh(signedDistanceMm / edgeWidthMm))


def _sampleChunk(points_RAS, edgeWidthMm):
    values = np.full(len(points_RAS), airHu)
    paddingMm = _edgePaddingWidths * edgeWidthMm
    for hu, lower, upper, primitives in _anatomy.layers:
        mask = _insideBounds(points_RAS, lower - paddingMm, upper + paddingMm)
        if not np.any(mask):
            continue
        inside = points_RAS[mask]
        fraction = _insideFraction(_unionSignedDistance(inside, primitives, paddingMm), edgeWidthMm)
        values[mask] += (hu - values[mask]) * fraction
    return values


def _checkEdgeWidth(edgeWidthMm):
    edgeWidthMm = float(edgeWidthMm)
    if not edgeWidthMm >= 0.0:
        raise CurvedSectionsError(f"edgeWidthMm must be >= 0, got {edgeWidthMm}")
    return edgeWidthMm


def sampleAnatomy(points_RAS, edgeWidthMm: float = 1.0) -> np.ndarray:
    """Analytic phantom values (HU, float64, no noise) at points_RAS of shape (..., 3).

    Returns an array of shape points_RAS.shape[:-1]. This is the ground truth that makePhantom
    samples at its voxel centres.
    """
    edgeWidthMm = _checkEdgeWidth(edgeWidthMm)
    points_RAS = np.asarray(points_RAS, dtype=float)
    if points_RAS.ndim < 1 or points_RAS.shape[-1] != 3:
        raise CurvedSectionsError(f"points_RAS must have shape (..., 3), got {points_RAS.shape}")
    flatPoints = points_RAS.reshape(-1, 3)
    values = np.empty(len(flatPoints))
    for start in range(0, len(flatPoints), _chunkPointCount):
        stop = start + _chunkPointCount
        values[start:stop] = _sampleChunk(flatPoints[start:stop], edgeWidthMm)
    return values.reshape(points_RAS.shape[:-1])


# ---------------------------------------------------------------------------------------------
# Voxel grid
# ---------------------------------------------------------------------------------------------


@dataclass
class Phantom:
    """A sampled phantom and the analytic geometry it was made from (RAS millimetres)."""

    array_KJI: np.ndarray
    origin_RAS: np.ndarray
    spacingMm: np.ndarray
    directionMatrix: np.ndarray
    ijkToRas: np.ndarray
    aortaCenterline_RAS: np.ndarray
    aortaLengthMm: float
    aortaRadiusMm: float
    aortaControlPoints_RAS: np.ndarray
    branchCenterlines_RAS: list
    branchRadiiMm: list
    spineCurve_RAS: np.ndarray
    dentalArchCurve_RAS: np.ndarray
    dentalArchControlPoints_RAS: np.ndarray
    toothCenters_RAS: np.ndarray
    vertebraCenters_RAS: np.ndarray
    anatomyBounds_RAS: np.ndarray  # (2, 3): lower and upper corner of the anatomy (the body)
    edgeWidthMm: float = 1.0
    noiseHu: float = 0.0
    seed: int = 0
    lumenHu: float = lumenHu
    tissueHu: float = tissueHu
    airHu: float = airHu
    boneHu: float = boneHu
    toothHu: float = toothHu
    branchNames: tuple = field(default=branchNames)

    @property
    def dimensionsIJK(self) -> tuple:
        """(ni, nj, nk), the VTK/Slicer image dimensions."""
        return tuple(int(n) for n in self.array_KJI.shape[::-1])

    @property
    def rasToIjk(self) -> np.ndarray:
        return np.linalg.inv(self.ijkToRas)


# Largest phantom built: 1 mm voxels give 9 million voxels, 0.5 mm 71 million (int16, 2 bytes each).
MAX_PHANTOM_VOXELS = 128 * 1024 * 1024


def _spacingVector(spacingMm):
    spacing = np.broadcast_to(np.asarray(spacingMm, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(spacing) & (spacing > 0.0)):
        raise CurvedSectionsError(f"spacingMm must be positive and finite, got {spacingMm}")
    return spacing


def phantomGridDimensions(spacingMm: float | Sequence[float] = 1.0, directionMatrix=None,
                          marginMm: float = 10.0) -> tuple:
    """(ni, nj, nk) of the grid makePhantom would sample; refuses one over MAX_PHANTOM_VOXELS."""
    spacing = _spacingVector(spacingMm)
    if not math.isfinite(float(marginMm)) or not float(marginMm) >= 0.0:
        raise CurvedSectionsError(f"marginMm must be >= 0, got {marginMm}")
    lower, upper = _anatomy.bounds
    _, dimensions = _gridCovering(lower - marginMm, upper + marginMm, spacing, _directionMatrix(directionMatrix))
    dimensions = tuple(int(n) for n in dimensions)
    voxels = math.prod(dimensions)
    if voxels > MAX_PHANTOM_VOXELS:
        raise CurvedSectionsError(
            f"a phantom on {spacingMm} mm voxels would be {' x '.join(map(str, dimensions))} = {voxels:,} voxels "
            f"({voxels * 2 / 1e9:.1f} GB), over the limit of {MAX_PHANTOM_VOXELS:,}; use larger voxels")
    return dimensions


def _directionMatrix(directionMatrix):
    if directionMatrix is None:
        return np.eye(3)
    direction = np.asarray(directionMatrix, dtype=float)
    if direction.shape != (3, 3) or not np.allclose(direction.T @ direction, np.eye(3), atol=1e-6):
        raise CurvedSectionsError("directionMatrix must be a 3x3 orthonormal matrix (columns = i, j, k axes in RAS)")
    return direction


def _gridCovering(lower_RAS, upper_RAS, spacing, direction):
    """Origin and (ni, nj, nk) of the grid with these axes whose voxel centres span the box."""
    corners = np.array([np.where(bits, upper_RAS, lower_RAS) for bits in np.ndindex(2, 2, 2)])
    # Coordinates along the grid axes (direction is orthonormal, so its transpose is its inverse).
    alongAxes = corners @ direction
    low = alongAxes.min(axis=0)
    high = alongAxes.max(axis=0)
    dimensions = np.ceil((high - low) / spacing - 1e-9).astype(int) + 1
    return direction @ low, dimensions


def _makeIjkToRas(origin_RAS, spacing, direction):
    matrix = np.eye(4)
    matrix[:3, :3] = direction * spacing  # scales column a by spacing[a]
    matrix[:3, 3] = origin_RAS
    return matrix


def _sampleGrid(origin_RAS, spacing, direction, dimensions, edgeWidthMm, noiseHu, seed):
    ni, nj, nk = (int(n) for n in dimensions)
    array = np.empty((nk, nj, ni), dtype=np.int16)
    axes = direction * spacing
    inPlane = origin_RAS + (np.arange(nj)[:, None, None] * axes[:, 1] + np.arange(ni)[None, :, None] * axes[:, 0])
    rng = np.random.default_rng(seed)
    slicesPerChunk = max(1, _chunkPointCount // (ni * nj))
    for kStart in range(0, nk, slicesPerChunk):
        kIndices = np.arange(kStart, min(nk, kStart + slicesPerChunk))
        points = inPlane[None] + kIndices[:, None, None, None] * axes[:, 2]
        values = sampleAnatomy(points, edgeWidthMm)
        if noiseHu > 0.0:
            values += rng.normal(0.0, noiseHu, values.shape)
        array[kIndices] = np.clip(np.rint(values), -32768, 32767).astype(np.int16)
    return array


def makePhantom(
    spacingMm: float | Sequence[float] = 1.0,
    directionMatrix=None,
    edgeWidthMm: float = 1.0,
    noiseHu: float = 0.0,
    seed: int = 0,
    marginMm: float = 10.0,
) -> Phantom:
    """Sample the analytic anatomy on a grid that contains it plus marginMm on every side.

    spacingMm: scalar or (i, j, k) spacing. directionMatrix: 3x3 orthonormal, columns are the unit
    i, j, k axes in RAS (default identity). Voxel (k, j, i) of array_KJI holds the anatomy at
    origin_RAS + directionMatrix @ (spacingMm * (i, j, k)), rounded to int16, plus optional
    Gaussian noise of standard deviation noiseHu drawn from numpy's default_rng(seed).
    """
    spacing = _spacingVector(spacingMm)
    direction = _directionMatrix(directionMatrix)
    edgeWidthMm = _checkEdgeWidth(edgeWidthMm)
    if not float(noiseHu) >= 0.0 or not float(marginMm) >= 0.0:
        raise CurvedSectionsError(f"noiseHu and marginMm must be >= 0, got {noiseHu}, {marginMm}")
    phantomGridDimensions(spacing, direction, marginMm)  # refuses a grid too large, before allocating it
    lower, upper = _anatomy.bounds
    origin, dimensions = _gridCovering(lower - marginMm, upper + marginMm, spacing, direction)
    logging.debug("Phantom grid: dimensions %s, spacing %s mm", tuple(dimensions), tuple(spacing))
    array = _sampleGrid(origin, spacing, direction, dimensions, edgeWidthMm, float(noiseHu), seed)

    pieces = _anatomy.aortaPieces
    aortaLengthMm = float(sum(p.length for p in pieces))
    dentalArchLengthMm = _dentalArchLengthMm()
    dentalArchPointCount = math.ceil(dentalArchLengthMm / _densePointSpacingMm) + 1
    centersZ = _vertebraCentersZ()
    vertebraCenters = np.column_stack([np.tile(vertebraCenter_RA, (len(centersZ), 1)), centersZ])
    return Phantom(
        array_KJI=array,
        origin_RAS=origin,
        spacingMm=spacing,
        directionMatrix=direction,
        ijkToRas=_makeIjkToRas(origin, spacing, direction),
        aortaCenterline_RAS=_densePolyline(pieces),
        aortaLengthMm=aortaLengthMm,
        aortaRadiusMm=aortaRadiusMm,
        aortaControlPoints_RAS=_pointsAtArcLength(pieces, np.linspace(0.0, aortaLengthMm, 10)),
        branchCenterlines_RAS=[_densePolyline([s]) for s in _anatomy.branchSegments],
        branchRadiiMm=list(branchRadiiMm),
        spineCurve_RAS=_densePolyline([_Segment(vertebraCenters[0], vertebraCenters[-1])]),
        dentalArchCurve_RAS=_dentalArchPointsAtArcLength(np.linspace(0.0, dentalArchLengthMm, dentalArchPointCount)),
        dentalArchControlPoints_RAS=_dentalArchPoints(np.linspace(-dentalArchHalfWidthMm, dentalArchHalfWidthMm, 7)),
        toothCenters_RAS=_anatomy.toothCenters.copy(),
        vertebraCenters_RAS=vertebraCenters,
        anatomyBounds_RAS=np.array([lower, upper]),
        edgeWidthMm=edgeWidthMm,
        noiseHu=float(noiseHu),
        seed=seed,
    )


def aortaTreeBoundaryCurves_RAS(phantom: Phantom, heightsMm=(88.0, 100.0), overhangMm: float = 12.0) -> list:
    """Boundary curves for a free-form section through the arch and its three branches (the paper's
    figure 8): one along the arch, then one per height across the three branches, from the
    brachiocephalic side to the subclavian side, reaching overhangMm beyond the outer branches."""
    centreline = phantom.aortaCenterline_RAS
    top = int(np.argmax(centreline[:, 2]))
    curves = [centreline[top - 90:top + 91:15]]  # the arch, ascending side to descending side
    for height in heightsMm:
        centres = np.array([branch[np.argmin(np.abs(branch[:, 2] - height))]
                            for branch in phantom.branchCenterlines_RAS])
        outward = (centres[0] - centres[-1]) / np.linalg.norm(centres[0] - centres[-1])
        curves.append(np.vstack([centres[0] + overhangMm * outward, centres, centres[-1] - overhangMm * outward]))
    return curves
