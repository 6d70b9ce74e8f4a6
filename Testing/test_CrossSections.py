"""Cross-sections along a curve: the planes and their frame, lumen measures on tubes of known radius, the
straightened volume back to the patient, and the rotational series of ruled sections."""

import numpy as np
import pytest
import slicer
import vtk

from CurvedSectionsLib.CrossSectionLogic import CROSS_SECTIONS_TYPE, CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry import CrossSections, Lumen
from CurvedSectionsLib.geometry.RuledSurface import directrixFrame, rulingVector
from CurvedSectionsLib.Logic import RuledSectionParameters
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addNode, addVolumeFromArray, createScene, ijkToRasMatrix

VOXEL_MM = 0.5
TUBE_RADIUS_MM = 5.0
HELIX_RADIUS_MM, HELIX_PITCH_MM = 15.0, 30.0


def helixPoints(turns=1.0, samples=4001):
    t = np.linspace(0.0, 2 * np.pi * turns, samples)
    c = HELIX_PITCH_MM / (2 * np.pi)
    return np.column_stack((HELIX_RADIUS_MM * np.cos(t), HELIX_RADIUS_MM * np.sin(t), c * t))


def distanceToHelix(points):
    """Distance from points (N, 3) to the infinite helix, by Newton steps on the parameter from the angle."""
    a, c = HELIX_RADIUS_MM, HELIX_PITCH_MM / (2 * np.pi)
    x, y, z = points.T
    angle = np.arctan2(y, x)
    t = angle + 2 * np.pi * np.round((z / c - angle) / (2 * np.pi))
    for _ in range(8):  # minimize |P - H(t)|^2: derivative g, second derivative h
        g = a * x * np.sin(t) - a * y * np.cos(t) - c * (z - c * t)
        h = a * x * np.cos(t) + a * y * np.sin(t) + c * c
        t = t - g / np.where(np.abs(h) > 1e-9, h, 1e-9)
    gap = points - np.column_stack((a * np.cos(t), a * np.sin(t), c * t))
    return np.linalg.norm(gap, axis=1)


def distanceToPolyline(points, polyline):
    """Distance from each point (N, 3) to a polyline (M, 3)."""
    starts, along = polyline[:-1], np.diff(polyline, axis=0)
    gaps = points[:, None, :] - starts[None]
    t = np.clip(np.sum(gaps * along, axis=-1) / np.maximum(np.sum(along * along, axis=-1), 1e-300), 0, 1)
    return np.min(np.linalg.norm(gaps - t[..., None] * along, axis=-1), axis=1)


def tubeArrays(distanceOf, lowMm, highMm):
    """A CT-like tube (400 inside, 0 outside, a one-voxel partial-volume ramp at TUBE_RADIUS_MM) and its mask."""
    shape = (np.ceil((np.asarray(highMm) - lowMm) / VOXEL_MM).astype(int) + 1)[::-1]
    k, j, i = np.indices(shape)
    points = np.stack((i, j, k), axis=-1).reshape(-1, 3) * VOXEL_MM + lowMm
    distance = distanceOf(points).reshape(shape)
    intensity = (400 * np.clip(0.5 + (TUBE_RADIUS_MM - distance) / VOXEL_MM, 0, 1)).astype(np.int16)
    ijkToRas = np.diag([VOXEL_MM, VOXEL_MM, VOXEL_MM, 1.0])
    ijkToRas[:3, 3] = lowMm
    return intensity, (distance <= TUBE_RADIUS_MM).astype(np.uint8) * 2, ijkToRas


@pytest.fixture(scope="module")
def helix_tube():
    points = helixPoints()
    low, high = points.min(axis=0) - 9, points.max(axis=0) + 9
    return (points,) + tubeArrays(distanceToHelix, low, high)


OBLIQUE = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
OBLIQUE_START = np.array([-12.0, -20.0, -26.0])


@pytest.fixture(scope="module")
def oblique_tube():
    points = OBLIQUE_START + np.outer(np.linspace(0, 60, 2), OBLIQUE)

    def distance(p):
        along = (p - OBLIQUE_START) @ OBLIQUE
        return np.linalg.norm(p - OBLIQUE_START - np.outer(along, OBLIQUE), axis=1)
    return (points,) + tubeArrays(distance, points.min(axis=0) - 9, points.max(axis=0) + 9)


def sceneWith(tube, controlEvery=40):
    points, intensity, mask, ijkToRas = tube
    scene = createScene()
    volume = addVolumeFromArray(scene, intensity, ijkToRas, "tube")
    labels = addVolumeFromArray(scene, mask, ijkToRas, "lumen", labelmap=True)
    curve = addCurve(scene, points[::controlEvery] if len(points) > 2 else points, "centreline")
    return scene, volume, labels, curve


# --- Frames -------------------------------------------------------------------------------------------

def test_planes_are_perpendicular_to_the_helix_without_twist_and_start_along_the_ruling():
    points = helixPoints()
    frames = CrossSections.planeFrames(points, 1.0, rulingVector(directrixFrame(points, 1.0), 0.0))
    assert frames.count == int(np.floor(frames.curveLengthMm)) + 1
    # The tangent of a helix is known: (-a sin t, a cos t, c) / |.|, t from the arc length.
    a, c = HELIX_RADIUS_MM, HELIX_PITCH_MM / (2 * np.pi)
    t = frames.arcLengthsMm / np.hypot(a, c)
    tangents = np.column_stack((-a * np.sin(t), a * np.cos(t), np.full_like(t, c))) / np.hypot(a, c)
    np.testing.assert_allclose(frames.tangents, tangents, atol=2e-4)
    for axes in (frames.axesU, frames.axesV):
        np.testing.assert_allclose(np.sum(axes * frames.tangents, axis=1), 0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1, atol=1e-12)
    # Rotation-minimizing: the first axis turns toward the tangent only, never about it (the Frenet frame turns by
    # the torsion, c / (a^2 + c^2) = 0.019 rad/mm here).
    turnAboutTangent = np.sum(np.diff(frames.axesU, axis=0) * 0.5 * (frames.axesV[1:] + frames.axesV[:-1]), axis=1)
    assert np.max(np.abs(turnAboutTangent)) < 1e-5
    # The first axis is the ruled section's ruling made perpendicular to the curve.
    ruling = rulingVector(directrixFrame(points, 1.0), 0.0)
    expected = ruling - (ruling @ frames.tangents[0]) * frames.tangents[0]
    np.testing.assert_allclose(frames.axesU[0], expected / np.linalg.norm(expected), atol=1e-12)


def test_a_straight_curve_keeps_one_frame_and_the_planes_cover_it_at_their_centres():
    points = OBLIQUE_START + np.outer([0.0, 40.0], OBLIQUE)
    frames = CrossSections.planeFrames(points, 2.0, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(frames.axesU, np.repeat(frames.axesU[:1], frames.count, axis=0), atol=1e-12)
    np.testing.assert_allclose(frames.tangents, np.repeat([OBLIQUE], frames.count, axis=0), atol=1e-12)
    grid = CrossSections.planeGridPoints(frames, 7, 0.5)
    np.testing.assert_allclose(grid[:, 3, 3], OBLIQUE_START + np.outer(np.arange(21) * 2.0, OBLIQUE), atol=1e-12)
    np.testing.assert_allclose(grid[:, 3, 4] - grid[:, 3, 3], 0.5 * frames.axesU, atol=1e-12)
    np.testing.assert_allclose(grid[:, 4, 3] - grid[:, 3, 3], 0.5 * frames.axesV, atol=1e-12)
    assert CrossSections.planePixelCount(60, 1) == 61 and CrossSections.planePixelCount(3, 0.5) == 7


def test_lumen_measures_of_an_ellipse_and_their_order():
    j, i = np.mgrid[0:81, 0:81]
    field = 1.0 - np.hypot((i - 40) / 24.0, (j - 40) / 12.0)  # semi-axes 24 and 12 pixels
    measures = Lumen.lumenMeasures(field[None], 0.0, 0.5)
    assert measures.areaMm2[0] == pytest.approx(np.pi * 12 * 6, rel=5e-3)
    assert measures.minDiameterMm[0] == pytest.approx(12.0, abs=0.05)
    assert measures.maxDiameterMm[0] == pytest.approx(24.0, abs=0.05)
    assert measures.minDiameterMm[0] <= measures.equivalentDiameterMm[0] <= measures.maxDiameterMm[0]
    # Only the region at the centre counts: a second blob beside it changes nothing; no region gives NaN.
    twoBlobs = np.maximum(field, 1.0 - np.hypot(i - 74, j - 74) / 5.0)
    again = Lumen.lumenMeasures(np.stack((twoBlobs, -np.ones_like(field))), 0.0, 0.5)
    assert again.areaMm2[0] == pytest.approx(measures.areaMm2[0], rel=1e-12)
    assert np.isnan(again.areaMm2[1]) and not again.regions[1].any()


# --- Tubes of known radius -------------------------------------------------------------------------------

@pytest.mark.parametrize("tubeName", ["oblique_tube", "helix_tube"])
def test_lumen_areas_of_tubes_of_known_radius_are_within_one_percent(request, tubeName):
    tube = request.getfixturevalue(tubeName)
    scene, volume, labels, curve = sceneWith(tube)
    logic = CrossSectionLogic(scene)
    parameters = CrossSectionParameters(sizeMm=24, stepMm=0.5, spacingMm=2.0, lumenThresholdHu=200)
    result = logic.computeCrossSections(volume, curve, parameters)
    lumen = result.lumen
    assert np.isfinite(lumen.areaMm2).all() and not lumen.touchesBorder.any()
    np.testing.assert_allclose(lumen.areaMm2, np.pi * TUBE_RADIUS_MM ** 2, rtol=0.01)
    assert np.all(lumen.minDiameterMm <= lumen.equivalentDiameterMm)
    assert np.all(lumen.equivalentDiameterMm <= lumen.maxDiameterMm)
    np.testing.assert_allclose(lumen.minDiameterMm, 2 * TUBE_RADIUS_MM, rtol=0.02)
    np.testing.assert_allclose(lumen.maxDiameterMm, 2 * TUBE_RADIUS_MM, rtol=0.02)
    # The same tube's label map (segment 2): the mask is a voxel staircase of the tube, its areas about pi r^2.
    fromLabels = logic.computeCrossSections(volume, curve, CrossSectionParameters(
        sizeMm=24, stepMm=0.5, spacingMm=2.0, segmentationLabel=2), segmentationNode=labels)
    assert np.median(fromLabels.lumen.areaMm2) == pytest.approx(np.pi * TUBE_RADIUS_MM ** 2, rel=0.01)
    np.testing.assert_allclose(fromLabels.lumen.areaMm2, np.pi * TUBE_RADIUS_MM ** 2, rtol=0.03)
    assert np.all(fromLabels.lumen.minDiameterMm <= fromLabels.lumen.equivalentDiameterMm)
    assert np.all(fromLabels.lumen.equivalentDiameterMm <= fromLabels.lumen.maxDiameterMm)


def test_the_curve_is_at_the_centre_of_every_plane_and_the_stack_is_the_straightened_volume(helix_tube):
    scene, volume, _, curve = sceneWith(helix_tube)
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, CrossSectionParameters(sizeMm=20, stepMm=0.5))
    planes, rows, columns = result.image.shape
    assert rows == columns == 41 and planes == result.frames.count
    np.testing.assert_allclose(np.diff(result.frames.arcLengthsMm), 0.5)  # the default spacing is the step
    centre = result.mapping_RAS[:, 20, 20]
    np.testing.assert_allclose(centre, result.frames.centers, atol=1e-9)
    # On the curve: on Slicer's polyline of the curve (its spline through the helix's points, within 0.01 mm of it)
    assert np.max(distanceToPolyline(centre, np.array(curve.GetCurvePointsWorld().GetData(), float))) < 1e-6
    assert np.max(distanceToHelix(centre)) < 0.01
    # The tube is bright at the centre of every plane, and the planes' pixels are stepMm apart in 3D.
    assert np.all(result.image[:, 20, 20] > 390)
    np.testing.assert_allclose(np.linalg.norm(np.diff(result.mapping_RAS, axis=2), axis=-1), 0.5, atol=1e-9)
    # The straightened volume node: axial slices are the planes, k along the curve, the mapping referenced.
    node = result.outputs.straightenedVolumeNode
    assert node.GetAttribute("CurvedSections.SectionType") == CROSS_SECTIONS_TYPE
    np.testing.assert_allclose(node.GetSpacing(), [0.5, 0.5, 0.5])
    np.testing.assert_allclose(ijkToRasMatrix(node) @ [20, 20, 10, 1], [0, 0, -5.0, 1])
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(node), result.image)


# --- Back to the patient -------------------------------------------------------------------------------

def test_voxels_markups_and_the_grid_transform_of_a_straightened_volume_map_back_to_the_patient(helix_tube):
    scene, volume, _, curve = sceneWith(helix_tube)
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, CrossSectionParameters(
        sizeMm=10, stepMm=0.5, spacingMm=1.0))
    node = result.outputs.straightenedVolumeNode
    assert Measurement.isStraightenedVolume(node)
    # A voxel between centres lands between their 3D points (trilinear), exactly on a voxel centre.
    np.testing.assert_allclose(Measurement.voxelsToPatient(node, [[3, 4, 5]])[0], result.mapping_RAS[5, 4, 3])
    between = Measurement.voxelsToPatient(node, [[3.5, 4, 5.25]])[0]
    expected = 0.75 * 0.5 * (result.mapping_RAS[5, 4, 3] + result.mapping_RAS[5, 4, 4]) \
        + 0.25 * 0.5 * (result.mapping_RAS[6, 4, 3] + result.mapping_RAS[6, 4, 4])
    np.testing.assert_allclose(between, expected, atol=1e-12)
    # Points placed on the straightened volume (in its own frame) map to the points of their voxels.
    ijkToRas = ijkToRasMatrix(node)
    voxels = np.array([[10, 10, 0], [10, 10, 30], [2, 17, 45], [0, 0, 60]], float)
    pointList = addNode(scene, "vtkMRMLMarkupsFiducialNode", "placed")
    for voxel in voxels:
        pointList.AddControlPoint(vtk.vtkVector3d(*(ijkToRas @ [*voxel, 1])[:3]))
    mapped = Measurement.mapMarkupsToPatient(scene, node, pointList)
    mappedPoints = np.array([mapped.GetNthControlPointPositionWorld(index) for index in range(len(voxels))])
    np.testing.assert_allclose(mappedPoints, result.mapping_RAS[voxels[:, 2].astype(int), voxels[:, 1].astype(int),
                                                                voxels[:, 0].astype(int)], atol=1e-9)
    # A line down the centre of the stack becomes a curve along the helix.
    line = addNode(scene, "vtkMRMLMarkupsLineNode", "along")
    for voxel in ([10, 10, 0], [10, 10, 60]):
        line.AddControlPoint(vtk.vtkVector3d(*(ijkToRas @ [*voxel, 1])[:3]))
    alongCurve = Measurement.mapMarkupsToPatient(scene, node, line)
    curvePoints = np.array(alongCurve.GetCurvePointsWorld().GetData(), float)
    assert np.max(distanceToPolyline(curvePoints, np.array(curve.GetCurvePointsWorld().GetData(), float))) < 0.02
    # 60 mm along the helix (61 planes 1 mm apart), not the straight chord between its ends (34 mm)
    assert np.sum(np.linalg.norm(np.diff(curvePoints, axis=0), axis=1)) == pytest.approx(60.0, abs=0.05)
    assert np.linalg.norm(curvePoints[-1] - curvePoints[0]) < 40
    # The grid transform takes each voxel's position in the straightened frame to its 3D point.
    transformNode = Measurement.exportGridTransform(scene, node)
    transform = transformNode.GetTransformToParent()
    for voxel in ([0, 0, 0], [20, 3, 17], [11, 19, 60], [4.5, 7.25, 33.5]):
        moved = transform.TransformPoint(*(ijkToRas @ [*voxel, 1])[:3])
        np.testing.assert_allclose(moved, Measurement.voxelsToPatient(node, [voxel])[0], atol=1e-6)
    assert transformNode.GetAttribute("CurvedSections.InverseAmbiguous") == "false"


def test_planes_wider_than_the_radius_of_curvature_make_the_inverse_ambiguous():
    scene = createScene()
    volume = addVolumeFromArray(scene, np.zeros((40, 40, 40), np.int16), np.eye(4), "empty")
    angles = np.linspace(0, np.pi, 30)
    curve = addCurve(scene, np.column_stack((20 + 8 * np.cos(angles), 20 + 8 * np.sin(angles), np.full(30, 20.0))))
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, CrossSectionParameters(sizeMm=30))
    assert CrossSections.foldedVoxelFraction(result.mapping_RAS) > 0.05
    transformNode = Measurement.exportGridTransform(scene, result.outputs.straightenedVolumeNode)
    assert transformNode.GetAttribute("CurvedSections.InverseAmbiguous") == "true"


def test_bad_requests_are_refused_before_any_node_is_made(oblique_tube):
    scene, volume, labels, curve = sceneWith(oblique_tube)
    logic = CrossSectionLogic(scene)
    count = scene.GetNumberOfNodes()
    for parameters, segmentation, message in (
            (CrossSectionParameters(stepMm=0), None, "stepMm must be"),
            (CrossSectionParameters(spacingMm=-1), None, "spacingMm must be"),
            (CrossSectionParameters(lumenThresholdHu=100), labels, "either a segmentation or a lumen threshold"),
            (CrossSectionParameters(segmentationLabel=7), labels, "holds no voxel of label 7"),
            (CrossSectionParameters(sizeMm=1000, stepMm=0.1), None, "over the limit")):
        with pytest.raises(CurvedSectionsError, match=message):
            logic.computeCrossSections(volume, curve, parameters, segmentationNode=segmentation)
    assert scene.GetNumberOfNodes() == count


# --- Rotational series -----------------------------------------------------------------------------------

def test_a_rotation_series_holds_each_ruled_section_on_one_canvas_with_the_curve_start_on_one_row(helix_tube):
    scene, volume, _, curve = sceneWith(helix_tube)
    logic = CrossSectionLogic(scene)
    count = scene.GetNumberOfNodes()
    parameters = RuledSectionParameters(rotationDeg=10.0, halfWidthMm=8.0, stepMm=1.0)
    series = logic.computeRotationSeries(volume, curve, parameters, 4)
    assert scene.GetNumberOfNodes() == count  # the sections' nodes are gone again
    np.testing.assert_allclose(series.rotationsDeg, [10, 55, 100, 145])
    assert series.image.shape[0] == 4
    topRow = int(round(-series.firstRowOffsetMm / series.stepMm))
    for index, rotationDeg in enumerate(series.rotationsDeg):
        section = logic.computeRuledSection(volume, curve, RuledSectionParameters(
            rotationDeg=float(rotationDeg), halfWidthMm=8.0, stepMm=1.0))
        firstRow = int(round(section.grid.firstRowOffsetMm / section.grid.stepMm))
        rows, columns = section.image.shape
        start = topRow + firstRow
        np.testing.assert_array_equal(series.image[index, start:start + rows, :columns], section.image)
        np.testing.assert_array_equal(series.insideMask[index, start:start + rows, :columns], section.insideMask)
        assert not series.insideMask[index, :start].any() and not series.insideMask[index, start + rows:].any()
        # Each pixel of each rotation maps back to its 3D point: that section's own mapping, NaN off it.
        np.testing.assert_allclose(series.mapping_RAS[index, start:start + rows, :columns], section.mapping_RAS,
                                   atol=1e-4, equal_nan=True)
        assert np.isnan(series.mapping_RAS[index, :start]).all()
        assert np.isnan(series.mapping_RAS[index, :, columns:]).all()
    with pytest.raises(CurvedSectionsError, match="number of rotations"):
        logic.computeRotationSeries(volume, curve, parameters, 0)


# --- The real aorta ----------------------------------------------------------------------------------------

def independentLumenAreasMm2(mask_KJI, rasToIjk, centers, tangents, halfSizeMm=40.0, stepMm=0.25):
    """The same mask's lumen area in planes through the same centres and normals, computed apart from the library:
    scipy.ndimage.map_coordinates resampling (linear) at a finer step, thresholded at 0.5, and the 4-connected part of
    the mask holding the plane's centre (scipy.ndimage.label), counted."""
    from scipy import ndimage

    offsets = np.arange(-halfSizeMm, halfSizeMm + 1e-9, stepMm)
    field = mask_KJI.astype(np.float32)
    areas = []
    for centre, tangent in zip(centers, tangents):
        helper = np.eye(3)[np.argmin(np.abs(tangent))]
        first = np.cross(tangent, helper)
        first /= np.linalg.norm(first)
        second = np.cross(tangent, first)
        points = centre + offsets[:, None, None] * first + offsets[None, :, None] * second
        ijk = points @ rasToIjk[:3, :3].T + rasToIjk[:3, 3]
        values = ndimage.map_coordinates(field, [ijk[..., 2], ijk[..., 1], ijk[..., 0]], order=1, cval=0.0)
        labels, _ = ndimage.label(values >= 0.5)
        middle = len(offsets) // 2
        label = labels[middle, middle]
        areas.append(np.sum(labels == label) * stepMm * stepMm if label else np.nan)
    return np.array(areas)


def test_lumen_areas_along_the_real_aorta_agree_with_an_independent_computation(real_data_dir):
    from test_RealData import aortaCentroidPath_IJK

    from CurvedSectionsLib.files import FileIO
    from CurvedSectionsLib.sampling.Sampling import applyHomogeneous

    scene = createScene()
    ct = FileIO.readVolume(scene, str(real_data_dir / "ct_cropped.nii.gz"), "CT")
    aorta = FileIO.readVolume(scene, str(real_data_dir / "aorta.nii.gz"), "aorta", labelmap=True)
    mask = slicer.util.arrayFromVolume(aorta) > 0
    curve = addCurve(scene, applyHomogeneous(ijkToRasMatrix(aorta), aortaCentroidPath_IJK(mask)), "AortaCentroids")
    result = CrossSectionLogic(scene).computeCrossSections(ct, curve, CrossSectionParameters(
        sizeMm=80, stepMm=1.0, spacingMm=4.0), segmentationNode=aorta)
    assert result.frames.curveLengthMm > 250
    mine = result.lumen.areaMm2
    rasToIjk = np.linalg.inv(ijkToRasMatrix(aorta))
    theirs = independentLumenAreasMm2(mask, rasToIjk, result.frames.centers, result.frames.tangents)
    both = np.isfinite(mine) & np.isfinite(theirs)
    assert both.mean() > 0.8
    relative = np.abs(mine[both] / theirs[both] - 1.0)
    assert np.median(relative) < 0.10  # the bound; measured: 0.1 % median, 1 % at most
    assert np.percentile(relative, 95) < 0.03
    assert np.all(result.lumen.minDiameterMm[both] <= result.lumen.equivalentDiameterMm[both])
    assert np.all(result.lumen.equivalentDiameterMm[both] <= result.lumen.maxDiameterMm[both])
    # An aorta: equivalent diameters of 15 to 45 mm; the CT is bright (contrast) at the planes' centres in the lumen.
    assert 15 < np.median(result.lumen.equivalentDiameterMm[both]) < 45
    assert np.median(result.image[both, 40, 40]) > 150


def test_flattened_image_measures_refuse_a_straightened_volume(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    node = CrossSectionLogic(scene).computeCrossSections(volume, curve, CrossSectionParameters(sizeMm=6)).outputs \
        .straightenedVolumeNode
    with pytest.raises(CurvedSectionsError, match="straightened volume"):
        Measurement.patientPointToFlattened(node, OBLIQUE_START)
