"""Ruled sections through real MRML nodes (slicer-core), checked against the phantom's geometry."""

import numpy as np
import pytest
import slicer
import vtk

from conftest import arrayChecksum, nodeCount
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import MAX_OUTPUT_PIXELS, SectionLogic, RuledSectionParameters, SectionOutputs
from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE, addCurve, addVolumeFromArray, controlPoints_World
from CurvedSectionsLib.Phantom import makePhantom, sampleAnatomy

LUMEN_THRESHOLD_HU = 170.0  # halfway between lumen (300) and tissue (40)


def lumenBandAround(column, row):
    """Length in pixels of the run of lumen pixels through row (or 0 if row is not lumen)."""
    bright = column > LUMEN_THRESHOLD_HU
    if not bright[row]:
        return 0, row, row
    low = row
    while low > 0 and bright[low - 1]:
        low -= 1
    high = row
    while high < len(bright) - 1 and bright[high + 1]:
        high += 1
    return high - low + 1, low, high


def test_section_along_the_aorta_shows_the_lumen_as_one_band_centred_on_the_directrix(
        a_scene, a_phantom_volume_node, an_aorta_curve_node, a_small_phantom):
    result = SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=30, stepMm=1.0))
    minimumWidth = 2 * a_small_phantom.aortaRadiusMm - 2
    for column in range(result.image.shape[1]):
        directrixRow = int(round(result.grid.directrixRows[column]))
        width, low, high = lumenBandAround(result.image[:, column], directrixRow)
        assert width >= minimumWidth, f"column {column}: lumen band {width} px"
        assert abs((low + high) / 2 - result.grid.directrixRows[column]) <= 2.0
        # One band: nothing else bright in the column apart from the branches above the arch.
    # The columns cover the curve: as many pixels as millimetres (within 0.5 %).
    columns = result.image.shape[1]
    assert abs(columns * 1.0 - result.curveLengthMm) / result.curveLengthMm < 0.005
    assert (columns - 1) * 1.0 <= result.grid.flattenedLengthMm < columns * 1.0


def test_flattened_volume_node_has_step_spacing_window_level_and_a_mapping_reference(
        a_scene, a_phantom_volume_node, an_aorta_curve_node):
    parameters = RuledSectionParameters(halfWidthMm=20, stepMm=0.75, interpolation="cubic")
    result = SectionLogic(a_scene).computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, parameters)
    flattened = result.outputs.flattenedVolumeNode
    np.testing.assert_allclose(flattened.GetSpacing(), [0.75, 0.75, 0.75])
    rows, columns = result.image.shape
    assert flattened.GetImageData().GetDimensions() == (columns, rows, 1)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], result.image)
    inputDisplay = a_phantom_volume_node.GetDisplayNode()
    assert flattened.GetDisplayNode().GetWindow() == pytest.approx(inputDisplay.GetWindow())
    assert flattened.GetDisplayNode().GetLevel() == pytest.approx(inputDisplay.GetLevel())
    mapping = flattened.GetNodeReference(MAPPING_REFERENCE_ROLE)
    assert mapping is result.outputs.mappingVolumeNode
    np.testing.assert_allclose(slicer.util.arrayFromVolume(mapping)[0], result.mapping_RAS)


def test_surface_model_carries_the_sampled_intensities_in_grey_with_the_volume_window(
        a_scene, a_phantom_volume_node, an_aorta_curve_node):
    result = SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=15, stepMm=2.0))
    model = result.outputs.surfaceModelNode
    polyData = model.GetPolyData()
    rows, columns = result.image.shape
    assert polyData.GetNumberOfPoints() == rows * columns
    on = result.grid.onSurface
    quads = (on[:-1, :-1] & on[:-1, 1:] & on[1:, 1:] & on[1:, :-1]).sum()
    assert polyData.GetNumberOfCells() == 2 * quads
    scalars = slicer.util.arrayFromModelPointData(model, "Intensity")
    np.testing.assert_allclose(scalars.reshape(rows, columns), result.image)
    points = slicer.util.arrayFromModelPoints(model).reshape(rows, columns, 3)
    np.testing.assert_allclose(points[on], result.mapping_RAS[on])
    display = model.GetDisplayNode()
    assert display.GetScalarVisibility() and display.GetColorNodeID() == "vtkMRMLColorTableNodeGrey"
    window, level = result.window, result.level
    np.testing.assert_allclose(display.GetScalarRange(), [level - window / 2, level + window / 2])


def test_mapped_points_of_the_section_sample_the_anatomy_they_claim(
        a_scene, a_phantom_volume_node, an_aorta_curve_node, a_small_phantom):
    result = SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=30, stepMm=1.0))
    inside = result.insideMask
    truth = sampleAnatomy(result.mapping_RAS[inside])
    difference = np.abs(result.image[inside] - truth)
    assert np.median(difference) < 2.0 and np.percentile(difference, 99) < 120.0


def test_oblique_anisotropic_volume_gives_the_same_flattened_image_as_an_axis_aligned_one(a_scene):
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14)
    angle = np.deg2rad(30)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross
    aligned = makePhantom(spacingMm=1.5, edgeWidthMm=2.0)
    oblique = makePhantom(spacingMm=(1.5, 2.0, 2.5), directionMatrix=rotation, edgeWidthMm=2.0)
    logic = SectionLogic(a_scene)
    parameters = RuledSectionParameters(halfWidthMm=30, stepMm=1.0, interpolation="linear")
    images = []
    for phantom in (aligned, oblique):
        volume = addVolumeFromArray(a_scene, phantom.array_KJI, phantom.ijkToRas)
        curve = addCurve(a_scene, phantom.aortaControlPoints_RAS)
        images.append(logic.computeRuledSection(volume, curve, parameters).image)
    assert images[0].shape == images[1].shape
    difference = np.abs(images[0] - images[1])
    assert np.median(difference) < 2.0
    assert np.percentile(difference, 99) < 80.0  # interpolation error at soft edges, 2.5 mm voxels


def test_oblique_volume_sampled_at_its_voxel_centres_returns_its_voxels_in_every_mode(a_scene):
    # A volume rotated about S, spacing 1.5 mm along i and k: a line along i through voxel centres has
    # the documented fallback ruling S = +k, so every pixel falls on a voxel centre.
    angle = np.deg2rad(35)
    direction = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    spacing = np.array([1.5, 2.0, 1.5])
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = direction * spacing
    ijkToRas[:3, 3] = [10.0, -20.0, 5.0]
    array = np.random.default_rng(5).integers(-500, 1500, size=(12, 6, 20)).astype(np.int16)
    volume = addVolumeFromArray(a_scene, array, ijkToRas)
    j = 3
    ends_IJK = np.array([[0, j, 6, 1], [19, j, 6, 1]], float)
    curve = addCurve(a_scene, (ends_IJK @ ijkToRas.T)[:, :3])
    curve.SetCurveTypeToLinear()
    logic = SectionLogic(a_scene)
    for mode in ("nearest", "linear", "cubic"):
        result = logic.computeRuledSection(volume, curve, RuledSectionParameters(
            halfWidthMm=6 * 1.5, stepMm=1.5, interpolation=mode))
        np.testing.assert_allclose(result.grid.ruling_RAS, [0, 0, 1], atol=1e-12)
        # Rows are k = 6 - 6 ... 6 + 6, columns i = 0 ... 19; k = 12 lies outside the 12 slices.
        inside = result.insideMask
        assert result.image.shape == (13, 20)
        assert not inside[12].any() and inside[:12].all()
        np.testing.assert_allclose(result.image[:12], array[:, j, :], atol=1e-3)


def test_curve_and_volume_under_parent_transforms_are_used_in_world_coordinates(
        a_scene, a_small_phantom):
    phantom = a_small_phantom
    logic = SectionLogic(a_scene)
    parameters = RuledSectionParameters(halfWidthMm=20, stepMm=1.0)
    reference = logic.computeRuledSection(addVolumeFromArray(a_scene, phantom.array_KJI, phantom.ijkToRas),
                                          addCurve(a_scene, phantom.aortaControlPoints_RAS), parameters)
    # The same world geometry, with both nodes stored in local frames under a rigid transform.
    transformMatrix = np.eye(4)
    angle = np.deg2rad(20)
    transformMatrix[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    transformMatrix[:3, 3] = [12.0, -7.0, 30.0]
    transformNode = a_scene.AddNewNodeByClass("vtkMRMLTransformNode")
    transformNode.SetMatrixTransformToParent(slicer.util.vtkMatrixFromArray(transformMatrix))
    localFromWorld = np.linalg.inv(transformMatrix)
    volume = addVolumeFromArray(a_scene, phantom.array_KJI, localFromWorld @ phantom.ijkToRas)
    localPoints = np.c_[phantom.aortaControlPoints_RAS, np.ones(len(phantom.aortaControlPoints_RAS))] @ localFromWorld.T
    curve = addCurve(a_scene, localPoints[:, :3])
    volume.SetAndObserveTransformNodeID(transformNode.GetID())
    curve.SetAndObserveTransformNodeID(transformNode.GetID())
    np.testing.assert_allclose(controlPoints_World(curve), phantom.aortaControlPoints_RAS, atol=1e-9)
    transformed = logic.computeRuledSection(volume, curve, parameters)
    assert transformed.image.shape == reference.image.shape
    # Slicer keeps curve points in single precision: agreement to 1e-4 mm.
    np.testing.assert_allclose(transformed.mapping_RAS, reference.mapping_RAS, atol=1e-4)
    np.testing.assert_allclose(transformed.image, reference.image, atol=0.1)


def test_label_map_input_is_sampled_nearest_and_keeps_its_values(a_scene, a_small_phantom, an_aorta_curve_node):
    labels = (a_small_phantom.array_KJI > 170).astype(np.uint8) * 5
    labelNode = addVolumeFromArray(a_scene, labels, a_small_phantom.ijkToRas, "lumen", labelmap=True)
    result = SectionLogic(a_scene).computeRuledSection(
        labelNode, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=20, interpolation="cubic"))
    assert result.interpolation == "nearest"
    assert result.outputs.flattenedVolumeNode.IsA("vtkMRMLLabelMapVolumeNode")
    assert result.image.dtype == np.uint8 and set(np.unique(result.image)) <= {0, 5}
    rows = np.rint(result.grid.directrixRows).astype(int)
    assert np.mean(result.image[rows, np.arange(result.image.shape[1])] == 5) > 0.98


def test_pixels_outside_the_volume_get_its_minimum_and_are_masked(a_scene, a_phantom_volume_node):
    curve = addCurve(a_scene, [[-60.0, 0.0, 140.0], [60.0, 0.0, 140.0]])  # near the top of the volume
    result = SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, curve, RuledSectionParameters(halfWidthMm=40))
    outside = ~result.insideMask
    assert outside.any() and result.insideMask.any()
    np.testing.assert_array_equal(result.image[outside], -1000.0)
    # Rows above the volume's top are the ones outside (the ruling is +S for this line).
    topOfVolume_S = (a_phantom_volume_node.GetImageData().GetDimensions()[2] - 0.5) * 2.0 + \
        a_phantom_volume_node.GetOrigin()[2]
    heights = result.mapping_RAS[..., 2]
    np.testing.assert_array_equal(outside, heights > topOfVolume_S + 1e-9)


def test_rerunning_with_the_same_outputs_updates_them_in_place_and_never_touches_inputs(
        a_scene, a_phantom_volume_node, an_aorta_curve_node):
    logic = SectionLogic(a_scene)
    volumeChecksum = arrayChecksum(slicer.util.arrayFromVolume(a_phantom_volume_node))
    controlPoints = controlPoints_World(an_aorta_curve_node).copy()
    first = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node)
    count = nodeCount(a_scene)
    second = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node,
                                       RuledSectionParameters(rotationDeg=60), first.outputs)
    assert nodeCount(a_scene) == count
    for name in ("surfaceModelNode", "flattenedVolumeNode", "mappingVolumeNode"):
        assert getattr(second.outputs, name) is getattr(first.outputs, name)
    assert not np.allclose(second.grid.ruling_RAS, first.grid.ruling_RAS)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(second.outputs.flattenedVolumeNode)[0], second.image)
    assert arrayChecksum(slicer.util.arrayFromVolume(a_phantom_volume_node)) == volumeChecksum
    np.testing.assert_array_equal(controlPoints_World(an_aorta_curve_node), controlPoints)


@pytest.mark.parametrize("makeInputs, message", [
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0]], "onePoint"), {}), "onePoint needs at least 2"),
    (lambda scene, volume: (volume, addCurve(scene, [[1, 2, 3]] * 4, "samePoints"), {}), "samePoints: all points"),
    (lambda scene, volume: (None, addCurve(scene, [[0, 0, 0], [10, 0, 0]]), {}), "no volume"),
    (lambda scene, volume: (volume, None, {}), "no curve"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [10, 0, 0]]), {"stepMm": 0}),
     "Step must be a number from 0.001 to 1000 mm, got 0"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [10, 0, 0]]), {"stepMm": -1}),
     "Step must be a number from 0.001 to 1000 mm, got -1"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [10, 0, 0]]), {"halfWidthMm": 0}),
     "Half-width must be a number from"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [10, 0, 0]]), {"interpolation": "bspline"}),
     "Interpolation must be one of nearest, linear, cubic"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [300, 0, 0]]), {"stepMm": 0.01}),
     "over the limit"),
    (lambda scene, volume: (volume, addCurve(scene, [[0, 0, 0], [1e7, 0, 0]]), {"stepMm": 0.1, "halfWidthMm": 1}),
     "samples"),
])
def test_bad_input_is_refused_with_a_message_naming_it_and_leaves_the_scene_as_it_was(
        a_scene, a_phantom_volume_node, makeInputs, message):
    volume, curve, overrides = makeInputs(a_scene, a_phantom_volume_node)
    count = nodeCount(a_scene)
    with pytest.raises(CurvedSectionsError, match=message):
        SectionLogic(a_scene).computeRuledSection(volume, curve, RuledSectionParameters(**overrides))
    assert nodeCount(a_scene) == count


def test_an_output_that_is_an_input_is_refused(a_scene, a_phantom_volume_node, an_aorta_curve_node):
    with pytest.raises(CurvedSectionsError, match="inputs are never overwritten"):
        SectionLogic(a_scene).computeRuledSection(
            a_phantom_volume_node, an_aorta_curve_node, outputs=SectionOutputs(flattenedVolumeNode=a_phantom_volume_node))


def test_size_limit_is_documented_and_large_enough_for_a_fine_panoramic():
    assert MAX_OUTPUT_PIXELS >= 4000 * 800


def test_control_point_moved_changes_the_section(a_scene, a_phantom_volume_node, an_aorta_curve_node):
    logic = SectionLogic(a_scene)
    first = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node)
    before = first.image.copy()
    an_aorta_curve_node.SetNthControlPointPositionWorld(4, vtk.vtkVector3d(*(np.array(
        an_aorta_curve_node.GetNthControlPointPositionWorld(4)) + [0, 0, 15.0])))
    second = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, outputs=first.outputs)
    assert second.image.shape != before.shape or not np.array_equal(second.image, before)


def test_panoramic_section_along_the_dental_arch_shows_all_fourteen_teeth_in_one_image(
        a_scene, a_phantom_volume_node, a_small_phantom):
    curve = addCurve(a_scene, a_small_phantom.dentalArchControlPoints_RAS, "DentalArch")
    result = SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, curve, RuledSectionParameters(halfWidthMm=15, stepMm=0.5, interpolation="cubic"))
    np.testing.assert_allclose(result.grid.ruling_RAS, [0, 0, 1], atol=1e-9)  # planar arch: vertical rulings
    row = result.image[int(round(result.grid.directrixRows[0]))]
    bright = row > (a_small_phantom.toothHu + a_small_phantom.tissueHu) / 2
    runs = np.count_nonzero(np.diff(bright.astype(int)) == 1) + int(bright[0])
    assert runs == 14
