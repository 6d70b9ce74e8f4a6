"""Tests of the synthetic phantom: voxel values against the known analytic geometry."""

import math

import numpy as np
import pytest

from CurvedSectionsLib import Phantom as phantomModule
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Phantom import makePhantom, sampleAnatomy


@pytest.fixture(scope="module")
def phantom():
    return makePhantom(spacingMm=2.0)


def _obliqueDirection():
    """Rotation by 30 degrees about the oblique axis (1, 2, 3) (Rodrigues formula)."""
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    angle = math.radians(30.0)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


@pytest.fixture(scope="module")
def obliquePhantom():
    return makePhantom(spacingMm=(1.5, 2.0, 2.5), directionMatrix=_obliqueDirection())


def _nearestVoxels(phantom, points_RAS):
    """Indices (k, j, i) of the voxels nearest to the points, and their centres in RAS."""
    homogeneous = np.column_stack([points_RAS, np.ones(len(points_RAS))])
    ijk = np.rint((homogeneous @ np.linalg.inv(phantom.ijkToRas).T)[:, :3]).astype(int)
    centers_RAS = phantom.origin_RAS + (ijk * phantom.spacingMm) @ phantom.directionMatrix.T
    return ijk[:, ::-1], centers_RAS


def _valuesAt(phantom, kji):
    return phantom.array_KJI[kji[:, 0], kji[:, 1], kji[:, 2]].astype(float)


def _distanceToPolyline(polyline_RAS, points_RAS, chunkSize=256):
    """Exact distance from each point to the polyline (its segments), brute force in chunks."""
    points_RAS = np.atleast_2d(np.asarray(points_RAS, dtype=float))
    starts = polyline_RAS[:-1]
    steps = np.diff(polyline_RAS, axis=0)
    stepLengths2 = np.sum(steps**2, axis=1)
    distances = []
    for chunk in np.array_split(points_RAS, max(1, math.ceil(len(points_RAS) / chunkSize))):
        offsets = chunk[:, None, :] - starts[None]
        t = np.clip(np.sum(offsets * steps, axis=2) / stepLengths2, 0.0, 1.0)
        distances.append(np.linalg.norm(offsets - t[..., None] * steps, axis=2).min(axis=1))
    return np.concatenate(distances)


def _perpendicularOffsets(polyline_RAS, distanceMm):
    """Points at distanceMm from each polyline vertex, perpendicular to the local tangent, both sides."""
    tangents = np.gradient(polyline_RAS, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    archNormal = np.cross(phantomModule.ascendingEnd_RAS - phantomModule.archCenter_RAS, [0.0, 0.0, 1.0])
    sideways = archNormal - (tangents @ archNormal)[:, None] * tangents
    sideways /= np.linalg.norm(sideways, axis=1, keepdims=True)
    return np.concatenate([polyline_RAS + distanceMm * sideways, polyline_RAS - distanceMm * sideways])


def _farFromOtherObjects(phantom, points_RAS, clearanceMm=4.0):
    branches = zip(phantom.branchCenterlines_RAS, phantom.branchRadiiMm)
    farFromBranches = np.all([_distanceToPolyline(c, points_RAS) > r + clearanceMm for c, r in branches], axis=0)
    farFromSpine = np.hypot(points_RAS[:, 0], points_RAS[:, 1] + 65.0) > 16.0 + clearanceMm
    return farFromBranches & farFromSpine


def test_voxels_on_the_aorta_centerline_read_the_lumen_value(phantom):
    kji, centers_RAS = _nearestVoxels(phantom, phantom.aortaCenterline_RAS)
    assert _distanceToPolyline(phantom.aortaCenterline_RAS, centers_RAS).max() <= math.sqrt(3.0) + 0.01
    np.testing.assert_allclose(_valuesAt(phantom, kji), phantom.lumenHu, atol=2.0)


def test_voxels_four_mm_outside_the_aorta_wall_read_tissue(phantom):
    offsets_RAS = _perpendicularOffsets(phantom.aortaCenterline_RAS, phantom.aortaRadiusMm + 5.0)
    kji, centers_RAS = _nearestVoxels(phantom, offsets_RAS)
    distances = _distanceToPolyline(phantom.aortaCenterline_RAS, centers_RAS)
    selected = (distances >= phantom.aortaRadiusMm + 4.0) & _farFromOtherObjects(phantom, centers_RAS)
    assert selected.sum() > 0.8 * len(selected)
    np.testing.assert_allclose(_valuesAt(phantom, kji[selected]), phantom.tissueHu, atol=2.0)


def test_analytic_values_four_mm_outside_the_aorta_wall_are_tissue(phantom):
    points_RAS = _perpendicularOffsets(phantom.aortaCenterline_RAS, phantom.aortaRadiusMm + 4.0)
    distances = _distanceToPolyline(phantom.aortaCenterline_RAS, points_RAS)
    selected = (distances >= phantom.aortaRadiusMm + 3.99) & _farFromOtherObjects(phantom, points_RAS)
    assert selected.sum() > 0.8 * len(selected)
    np.testing.assert_allclose(sampleAnatomy(points_RAS[selected]), phantom.tissueHu, atol=0.5)


def test_aorta_length_equals_the_centerline_polyline_length(phantom):
    polylineLengthMm = np.linalg.norm(np.diff(phantom.aortaCenterline_RAS, axis=0), axis=1).sum()
    assert polylineLengthMm == pytest.approx(phantom.aortaLengthMm, rel=1e-3)
    # Straight parts 100 + 70 + final, the arch a half circle, the bend 15 degrees of radius 60.
    finalMm = (110.0 - 30.0 - 60.0 * math.sin(math.radians(15.0))) / math.cos(math.radians(15.0))
    expectedMm = 100.0 + math.pi * math.sqrt(35.0**2 + 55.0**2) / 2.0 + 70.0 + 60.0 * math.radians(15.0) + finalMm
    assert phantom.aortaLengthMm == pytest.approx(expectedMm, rel=1e-9)


def test_aorta_centerline_points_are_at_most_half_a_millimetre_apart(phantom):
    steps = np.linalg.norm(np.diff(phantom.aortaCenterline_RAS, axis=0), axis=1)
    assert steps.max() <= 0.5
    assert steps.min() > 0.1


def test_aorta_centerline_runs_from_the_ascending_start_over_the_arch_to_the_descending_end(phantom):
    centerline = phantom.aortaCenterline_RAS
    np.testing.assert_allclose(centerline[0], [15.0, 25.0, -60.0], atol=1e-9)
    np.testing.assert_allclose(centerline[-1, 1:], [-30.0, -110.0], atol=1e-9)
    assert centerline[:, 2].max() == pytest.approx(40.0 + math.sqrt(35.0**2 + 55.0**2) / 2.0, abs=0.01)
    assert _distanceToPolyline(centerline, [[15.0, 25.0, 40.0], [-20.0, -30.0, 40.0]]).max() < 1e-9


def test_aorta_centerline_is_not_planar(phantom):
    centered = phantom.aortaCenterline_RAS - phantom.aortaCenterline_RAS.mean(axis=0)
    normal = np.linalg.svd(centered, full_matrices=False)[2][-1]
    assert np.abs(centered @ normal).max() > 5.0


def test_aorta_centerline_is_smooth_at_the_joints(phantom):
    tangents = np.diff(phantom.aortaCenterline_RAS, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    turnRad = np.arccos(np.clip(np.sum(tangents[1:] * tangents[:-1], axis=1), -1.0, 1.0))
    # 0.4 mm steps on the arch of radius 32.6 mm turn by about 0.012 rad; a kink would be far larger.
    assert turnRad.max() < 0.02


def test_aorta_control_points_lie_on_the_centerline_from_start_to_end(phantom):
    controlPoints = phantom.aortaControlPoints_RAS
    assert 8 <= len(controlPoints) <= 12
    assert _distanceToPolyline(phantom.aortaCenterline_RAS, controlPoints).max() < 0.01
    np.testing.assert_allclose(controlPoints[0], phantom.aortaCenterline_RAS[0], atol=1e-9)
    np.testing.assert_allclose(controlPoints[-1], phantom.aortaCenterline_RAS[-1], atol=1e-9)


def test_each_branch_starts_on_the_arch_centerline_and_its_lumen_is_bright(phantom):
    assert phantom.branchRadiiMm == [5.0, 4.0, 4.0]
    for centerline, radiusMm in zip(phantom.branchCenterlines_RAS, phantom.branchRadiiMm):
        assert _distanceToPolyline(phantom.aortaCenterline_RAS, centerline[:1])[0] < 0.01
        assert centerline[0, 2] > 60.0
        assert np.linalg.norm(np.diff(centerline, axis=0), axis=1).sum() == pytest.approx(45.0)
        assert np.all(np.diff(centerline[:, 2]) > 0.0)
        np.testing.assert_allclose(sampleAnatomy(centerline), phantom.lumenHu, atol=0.5)
        outsideAorta = _distanceToPolyline(phantom.aortaCenterline_RAS, centerline) > phantom.aortaRadiusMm + 2.0
        kji, _ = _nearestVoxels(phantom, centerline[outsideAorta])
        # 2 mm voxels are up to 1.7 mm off the branch axis, i.e. 2.3 mm inside a 4 mm lumen.
        assert _valuesAt(phantom, kji).min() > phantom.lumenHu - 5.0
        direction = centerline[-1] - centerline[0]
        sideways = np.cross(direction, [0.0, 0.0, 1.0])
        beside = centerline + (radiusMm + 4.0) * sideways / np.linalg.norm(sideways)
        clear = _distanceToPolyline(phantom.aortaCenterline_RAS, beside) >= phantom.aortaRadiusMm + 4.0
        assert clear.sum() > 40
        np.testing.assert_allclose(sampleAnatomy(beside[clear]), phantom.tissueHu, atol=0.5)


def test_tooth_centres_read_the_tooth_value(phantom):
    assert phantom.toothCenters_RAS.shape == (14, 3)
    np.testing.assert_allclose(sampleAnatomy(phantom.toothCenters_RAS), phantom.toothHu, atol=10.0)  # 2.8 mm semi-axis, 1 mm soft edge
    kji, _ = _nearestVoxels(phantom, phantom.toothCenters_RAS)
    assert _valuesAt(phantom, kji).min() > phantom.toothHu - 150.0  # nearest 2 mm voxel may be 1.7 mm off centre
    aboveTeeth = phantom.toothCenters_RAS + [0.0, 0.0, 9.0 + 4.0]
    np.testing.assert_allclose(sampleAnatomy(aboveTeeth), phantom.tissueHu, atol=0.5)


def test_dental_arch_curve_is_a_planar_u_through_the_tooth_centres(phantom):
    for points in (phantom.dentalArchCurve_RAS, phantom.dentalArchControlPoints_RAS, phantom.toothCenters_RAS):
        np.testing.assert_allclose(points[:, 2], 135.0, atol=1e-12)
        np.testing.assert_allclose(points[:, 1], 60.0 - points[:, 0] ** 2 / 36.0, atol=1e-9)
    assert len(phantom.dentalArchControlPoints_RAS) == 7
    assert np.linalg.norm(np.diff(phantom.dentalArchCurve_RAS, axis=0), axis=1).max() <= 0.5
    np.testing.assert_allclose(phantom.dentalArchCurve_RAS[[0, -1], 0], [-36.0, 36.0], atol=1e-9)
    assert _distanceToPolyline(phantom.dentalArchCurve_RAS, phantom.toothCenters_RAS).max() < 0.25


def test_vertebrae_are_bone_with_tissue_gaps_along_the_spine_curve(phantom):
    centers = phantom.vertebraCenters_RAS
    np.testing.assert_allclose(centers[:, 2], -110.0 + 26.0 * np.arange(7))
    np.testing.assert_allclose(sampleAnatomy(centers), phantom.boneHu, atol=0.5)
    gapCenters = centers[:-1] + [0.0, 0.0, 13.0]
    np.testing.assert_allclose(sampleAnatomy(gapCenters), phantom.tissueHu, atol=3.0)
    assert _distanceToPolyline(phantom.spineCurve_RAS, centers).max() < 1e-9
    np.testing.assert_allclose(phantom.spineCurve_RAS[:, :2], [[0.0, -65.0]] * len(phantom.spineCurve_RAS))


def test_air_surrounds_the_body_and_the_body_is_tissue(phantom):
    assert phantom.array_KJI.dtype == np.int16
    assert phantom.array_KJI[0, 0, 0] == phantom.airHu
    assert phantom.array_KJI[-1, -1, -1] == phantom.airHu
    insideBody_RAS = [[40.0, 50.0, 0.0], [0.0, -90.0, 0.0], [0.0, 0.0, 150.0]]
    np.testing.assert_allclose(sampleAnatomy(insideBody_RAS), phantom.tissueHu, atol=0.5)


def test_hard_edges_give_only_the_material_values():
    rng = np.random.default_rng(1)
    points_RAS = rng.uniform([-40.0, -90.0, -130.0], [40.0, 70.0, 150.0], size=(20000, 3))
    values = sampleAnatomy(points_RAS, edgeWidthMm=0.0)
    assert set(np.unique(values)) <= {-1000.0, 40.0, 300.0, 700.0, 1500.0}


def test_ijk_to_ras_maps_the_first_voxel_to_the_origin_and_steps_along_the_scaled_axes(obliquePhantom):
    matrix = obliquePhantom.ijkToRas
    np.testing.assert_allclose(matrix @ [0, 0, 0, 1], [*obliquePhantom.origin_RAS, 1.0])
    np.testing.assert_allclose(matrix[:3, :3], obliquePhantom.directionMatrix @ np.diag([1.5, 2.0, 2.5]), atol=1e-12)
    np.testing.assert_allclose(matrix[3], [0, 0, 0, 1])
    np.testing.assert_allclose(obliquePhantom.spacingMm, [1.5, 2.0, 2.5])
    np.testing.assert_allclose(obliquePhantom.directionMatrix, _obliqueDirection(), atol=1e-12)
    ijk = np.array([3, 5, 7])
    expected_RAS = obliquePhantom.origin_RAS + obliquePhantom.directionMatrix @ (obliquePhantom.spacingMm * ijk)
    np.testing.assert_allclose((matrix @ [*ijk, 1])[:3], expected_RAS, atol=1e-9)
    assert obliquePhantom.dimensionsIJK == obliquePhantom.array_KJI.shape[::-1]


def test_oblique_anisotropic_grid_holds_the_anatomy_at_its_voxel_centres(obliquePhantom):
    phantom = obliquePhantom
    shapeKJI = np.array(phantom.array_KJI.shape)
    rng = np.random.default_rng(7)
    randomKJI = rng.integers(0, shapeKJI, size=(20000, 3))
    # Voxels on the aorta wall, where values change fastest, catch axis-order and offset mistakes.
    wallKJI, _ = _nearestVoxels(phantom, _perpendicularOffsets(phantom.aortaCenterline_RAS, phantom.aortaRadiusMm))
    kji = np.concatenate([randomKJI, wallKJI])
    centers_RAS = phantom.origin_RAS + (kji[:, ::-1] * phantom.spacingMm) @ phantom.directionMatrix.T
    expected = sampleAnatomy(centers_RAS)
    actual = _valuesAt(phantom, kji)
    np.testing.assert_allclose(actual, expected, atol=0.5 + 1e-6)
    wallValues = actual[len(randomKJI):]
    assert wallValues.min() < phantom.tissueHu + 50.0 and wallValues.max() > phantom.lumenHu - 50.0


def test_oblique_grid_contains_the_aorta_centerline_and_the_whole_anatomy(obliquePhantom):
    phantom = obliquePhantom
    lower, upper = phantom.anatomyBounds_RAS
    corners_RAS = np.array([np.where(bits, upper, lower) for bits in np.ndindex(2, 2, 2)])
    for points_RAS in (phantom.aortaCenterline_RAS, corners_RAS):
        homogeneous = np.column_stack([points_RAS, np.ones(len(points_RAS))])
        ijk = (homogeneous @ phantom.rasToIjk.T)[:, :3]
        assert np.all(ijk >= -1e-9)
        assert np.all(ijk <= np.array(phantom.dimensionsIJK) - 1 + 1e-9)


def test_anisotropic_axis_aligned_grid_has_kji_shape_covering_the_anatomy_and_margin():
    phantom = makePhantom(spacingMm=(2.0, 3.0, 4.0), marginMm=10.0)
    nk, nj, ni = phantom.array_KJI.shape
    lower, upper = phantom.anatomyBounds_RAS
    np.testing.assert_allclose(phantom.origin_RAS, lower - 10.0)
    extentMm = np.array([ni - 1, nj - 1, nk - 1]) * [2.0, 3.0, 4.0]
    assert np.all(extentMm >= upper - lower + 20.0)
    assert np.all(extentMm < upper - lower + 20.0 + [2.0, 3.0, 4.0])


def test_noise_is_reproducible_with_the_same_seed():
    first = makePhantom(spacingMm=5.0, noiseHu=10.0, seed=3)
    second = makePhantom(spacingMm=5.0, noiseHu=10.0, seed=3)
    other = makePhantom(spacingMm=5.0, noiseHu=10.0, seed=4)
    clean = makePhantom(spacingMm=5.0)
    np.testing.assert_array_equal(first.array_KJI, second.array_KJI)
    assert np.any(first.array_KJI != other.array_KJI)
    noise = first.array_KJI.astype(float) - clean.array_KJI
    assert np.std(noise) == pytest.approx(10.0, rel=0.05)


@pytest.mark.parametrize(
    "arguments",
    [
        {"spacingMm": 0.0},
        {"spacingMm": (1.0, -1.0, 1.0)},
        {"directionMatrix": np.diag([1.0, 2.0, 1.0])},
        {"edgeWidthMm": -1.0},
        {"noiseHu": -1.0},
    ],
)
def test_invalid_arguments_raise_a_curved_sections_error(arguments):
    with pytest.raises(CurvedSectionsError):
        makePhantom(**arguments)
