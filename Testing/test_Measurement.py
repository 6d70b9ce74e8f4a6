"""Measuring on flattened images: pixels back to 3D and back, true lengths, slabs, colour and label volumes."""

import numpy as np
import pytest
import slicer
import vtk

from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.geometry.Mapping import pixelToPoint, pointToPixel
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addNode, addVolumeFromArray, nodesByClass
from CurvedSectionsLib.Phantom import sampleAnatomy
from sectionKinds import SECTION_KINDS, boundaryCurves, computeSection
from test_FreeformSectionLogic import acrossLumenCurves


@pytest.fixture
def a_ruled_section(a_scene, a_phantom_volume_node, an_aorta_curve_node):
    return SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=25, stepMm=1.0))


@pytest.fixture
def a_freeform_section(a_scene, a_phantom_volume_node, a_small_phantom):
    return SectionLogic(a_scene).computeFreeformSection(
        a_phantom_volume_node, acrossLumenCurves(a_scene, a_small_phantom), FreeformSectionParameters(stepMm=1.0))


def markupsOnFlattened(scene, flattenedNode, pixels_IJ, className="vtkMRMLMarkupsLineNode"):
    """A markups node whose control points sit on the given pixels of the flattened volume."""
    node = addNode(scene, className, "drawn")
    for point in Measurement.pixelsToFlattenedWorld(flattenedNode, pixels_IJ):
        node.AddControlPoint(vtk.vtkVector3d(*point))
    return node


def coveredPixels(covered, count, rng, margin=2):
    rows, columns = covered.shape
    picks = []
    while len(picks) < count:
        i, j = rng.uniform(margin, columns - 1 - margin), rng.uniform(margin, rows - 1 - margin)
        if covered[int(np.floor(j)):int(np.floor(j)) + 2, int(np.floor(i)):int(np.floor(i)) + 2].all():
            picks.append((i, j))
    return np.array(picks)


@pytest.mark.parametrize("sectionFixture", ["a_ruled_section", "a_freeform_section"])
def test_pixel_to_patient_to_pixel_round_trip_is_below_0_05_pixel(request, sectionFixture):
    result = request.getfixturevalue(sectionFixture)
    flattened = result.outputs.flattenedVolumeNode
    mapping = Measurement.flattenedMapping(flattened)
    covered = np.all(np.isfinite(mapping), axis=-1)
    pixels = coveredPixels(covered, 60, np.random.default_rng(2))
    points = pixelToPoint(mapping, pixels)
    for pixel, point in zip(pixels, points):
        found = Measurement.patientPointToFlattened(flattened, point, toleranceMm=0.01)
        assert np.hypot(found["i"] - pixel[0], found["j"] - pixel[1]) < 0.05
        assert found["distanceMm"] < 1e-6


def test_any_straight_line_on_a_ruled_flattening_has_its_true_length_on_the_surface(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    covered = a_ruled_section.grid.onSurface
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        ends = coveredPixels(covered, 2, rng)
        if np.linalg.norm(ends[1] - ends[0]) < 10:
            continue
        line = markupsOnFlattened(a_scene, flattened, ends)
        try:
            measured = Measurement.measureOnFlattened(flattened, line)
        except CurvedSectionsError:
            continue  # the straight segment crosses pixels off the surface strip
        assert measured["surfaceLengthMm"] == pytest.approx(measured["imageLengthMm"], rel=5e-3)
        assert measured["alongPreservedOrientation"]
        checked += 1
    assert checked > 20


def test_lines_along_the_kept_orientation_of_a_free_form_flattening_keep_their_length(a_scene, a_freeform_section):
    flattened = a_freeform_section.outputs.flattenedVolumeNode
    covered = a_freeform_section.flattening.covered
    rows, columns = covered.shape
    for column in (5, columns // 2, columns - 6):
        coveredRows = np.flatnonzero(covered[:, column])
        ends = np.array([[column, coveredRows[1]], [column, coveredRows[-2]]], float)
        measured = Measurement.measureOnFlattened(flattened, markupsOnFlattened(a_scene, flattened, ends))
        assert measured["alongPreservedOrientation"]
        assert measured["surfaceLengthMm"] == pytest.approx(measured["imageLengthMm"], rel=5e-3)
    oblique = np.array([[3, rows * 0.3], [columns - 4, rows * 0.6]])
    measured = Measurement.measureOnFlattened(flattened, markupsOnFlattened(a_scene, flattened, oblique))
    assert not measured["alongPreservedOrientation"]


def test_a_curve_drawn_along_the_lumen_on_the_flattened_image_maps_inside_the_3d_lumen(
        a_scene, a_ruled_section, a_small_phantom):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    columns = np.arange(5, a_ruled_section.image.shape[1] - 5, 20)
    pixels = np.column_stack((columns, a_ruled_section.grid.directrixRows[columns]))
    drawn = markupsOnFlattened(a_scene, flattened, pixels, "vtkMRMLMarkupsCurveNode")
    inPatient = Measurement.mapMarkupsToPatient(a_scene, flattened, drawn)
    assert inPatient.IsA("vtkMRMLMarkupsCurveNode") and inPatient.GetNumberOfControlPoints() > 100
    points = slicer.util.arrayFromMarkupsControlPoints(inPatient)
    assert np.all(sampleAnatomy(points) > 200)  # inside the lumen (300 HU) at every point
    # The path follows the surface: its length is the drawn curve's image length.
    measured = Measurement.measureOnFlattened(flattened, drawn)
    length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    assert length == pytest.approx(measured["surfaceLengthMm"], rel=1e-2)


def test_point_markups_map_to_their_pixels_3d_points(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    pixels = np.array([[10.0, 20.0], [100.5, 30.25]])
    drawn = markupsOnFlattened(a_scene, flattened, pixels, "vtkMRMLMarkupsFiducialNode")
    mapped = slicer.util.arrayFromMarkupsControlPoints(Measurement.mapMarkupsToPatient(a_scene, flattened, drawn))
    np.testing.assert_allclose(mapped, pixelToPoint(a_ruled_section.mapping_RAS, pixels), atol=1e-6)


def test_grid_transform_export_moves_flattened_points_to_the_patient(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    transformNode = Measurement.exportGridTransform(a_scene, flattened)
    toPatient = transformNode.GetTransformToParent()
    pixels = np.array([[12.0, 20.0], [150.25, 33.5], [300.0, 10.0]])
    for pixel, expected in zip(pixels, pixelToPoint(a_ruled_section.mapping_RAS, pixels)):
        moved = toPatient.TransformPoint(Measurement.pixelsToFlattenedWorld(flattened, [pixel])[0])
        np.testing.assert_allclose(moved, expected, atol=1e-3)
    assert transformNode.GetAttribute("CurvedSections.InverseAmbiguous") in ("true", "false")


def test_measurement_rejects_bad_input_with_clear_messages(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    with pytest.raises(CurvedSectionsError, match="not on this surface"):
        Measurement.patientPointToFlattened(flattened, [500.0, 500.0, 500.0])
    onePoint = markupsOnFlattened(a_scene, flattened, [[10.0, 10.0]])
    with pytest.raises(CurvedSectionsError, match="at least 2 points"):
        Measurement.measureOnFlattened(flattened, onePoint)
    plain = addVolumeFromArray(a_scene, np.zeros((2, 2, 2), np.int16), np.eye(4))
    with pytest.raises(CurvedSectionsError, match="not a flattened section"):
        Measurement.flattenedMapping(plain)


def wireVolume(scene, offsetMm):
    """Uniform 100 HU with a bright 1 mm wire along x, offsetMm above the plane z = 0."""
    array = np.full((41, 41, 61), 100, np.int16)  # z, y, x at 0.5 mm
    ijkToRas = np.diag([0.5, 0.5, 0.5, 1.0])
    ijkToRas[:3, 3] = [-15.0, -10.0, -10.0]
    wireK = int(round((offsetMm + 10.0) / 0.5))
    array[wireK - 1:wireK + 2, 19:22, :] = 1000
    return addVolumeFromArray(scene, array, ijkToRas, "wire")


@pytest.mark.parametrize("mode, thicknessMm, expectWire", [("max", 8.0, True), ("max", 0.0, False),
                                                           ("none", 8.0, False)])
def test_a_thin_wire_3_mm_off_the_surface_shows_in_a_max_slab_of_8_mm_only(a_scene, mode, thicknessMm, expectWire):
    volume = wireVolume(a_scene, 3.0)
    curve = addCurve(a_scene, [[-12.0, 0.0, 0.0], [12.0, 0.0, 0.0]])  # in the plane z = 0: the ruling is +S?
    curve.SetCurveTypeToLinear()
    result = SectionLogic(a_scene).computeRuledSection(volume, curve, RuledSectionParameters(
        halfWidthMm=6, stepMm=0.5, rotationDeg=90.0, slabMode=mode, slabThicknessMm=thicknessMm, slabSampleCount=17))
    # Rotated 90 degrees the ruling lies in the plane z = 0 (along y): the surface normal is along z.
    assert abs(result.grid.ruling_RAS[2]) < 1e-9
    assert (result.image.max() > 500) == expectWire


def test_mean_slab_of_a_uniform_region_equals_its_value(a_scene):
    volume = wireVolume(a_scene, 8.0)  # wire far from the slab
    curve = addCurve(a_scene, [[-12.0, 0.0, 0.0], [12.0, 0.0, 0.0]])
    result = SectionLogic(a_scene).computeRuledSection(volume, curve, RuledSectionParameters(
        halfWidthMm=5, stepMm=0.5, rotationDeg=90.0, slabMode="mean", slabThicknessMm=4.0))
    np.testing.assert_allclose(result.image[result.insideMask], 100.0, atol=1e-3)


@pytest.mark.parametrize("overrides, message", [
    ({"slabThicknessMm": -1.0, "slabMode": "max"}, "Slab thickness must be a number from 0 to 1000 mm, got -1"),
    ({"slabSampleCount": 0, "slabMode": "max"}, "Slab samples must be an integer from 1 to 255, got 0"),
    ({"slabMode": "median"}, "Slab mode must be one of none, max, min, mean")])
def test_bad_slab_parameters_are_refused(a_scene, a_phantom_volume_node, an_aorta_curve_node, overrides, message):
    with pytest.raises(CurvedSectionsError, match=message):
        SectionLogic(a_scene).computeRuledSection(a_phantom_volume_node, an_aorta_curve_node,
                                                         RuledSectionParameters(**overrides))


def aColourVolumeSection(scene):
    """(volume, result): an RGB volume (red 5 i, green 7 j, blue 77) and a ruled section along i through it."""
    k, j, i = np.meshgrid(np.arange(20), np.arange(30), np.arange(40), indexing="ij")
    rgb = np.stack([(i * 5) % 256, (j * 7) % 256, np.full_like(i, 77)], axis=-1).astype(np.uint8)
    volume = scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", "colour")
    slicer.util.updateVolumeFromArray(volume, rgb)
    curve = addCurve(scene, [[5.0, 10.0, 10.0], [30.0, 10.0, 10.0]])
    curve.SetCurveTypeToLinear()
    return volume, SectionLogic(scene).computeRuledSection(volume, curve, RuledSectionParameters(
        halfWidthMm=4, stepMm=1.0, interpolation="nearest"))


def test_colour_volume_channels_are_each_sampled_at_their_own_values(a_scene):
    _, result = aColourVolumeSection(a_scene)
    assert result.outputs.flattenedVolumeNode.IsA("vtkMRMLVectorVolumeNode")
    assert result.image.shape[-1] == 3 and result.image.dtype == np.uint8
    row = int(round(result.grid.directrixRows[0]))
    x = np.arange(5, 5 + result.image.shape[1])
    np.testing.assert_array_equal(result.image[row, :, 0], (x * 5) % 256)
    np.testing.assert_array_equal(result.image[row, :, 1], 70)
    np.testing.assert_array_equal(result.image[row, :, 2], 77)


def test_a_section_of_a_colour_volume_is_written_with_its_colours_and_its_size(a_scene, tmp_path):
    """The report and preview.png of a colour volume's section: (rows, columns, 3) images have their size in the
    summary (the module's status line and report.json) and their own colours in the picture."""
    import vtk
    from vtk.util import numpy_support

    from CurvedSectionsLib.files.Outputs import writeSectionFolder

    volume, result = aColourVolumeSection(a_scene)
    rows, columns = result.image.shape[:2]
    assert result.summary()["imageSize"] == [columns, rows]
    report = writeSectionFolder(str(tmp_path), result)
    assert report["imageSize"] == [columns, rows]
    reader = vtk.vtkPNGReader()
    reader.SetFileName(str(tmp_path / "preview.png"))
    reader.Update()
    picture = reader.GetOutput()
    assert picture.GetDimensions()[:2] == (columns, rows) and picture.GetNumberOfScalarComponents() == 3
    pixels = numpy_support.vtk_to_numpy(picture.GetPointData().GetScalars()).reshape(rows, columns, 3)
    np.testing.assert_array_equal(pixels, result.image)
    import SimpleITK as sitk

    flattened = sitk.ReadImage(str(tmp_path / "flattened.nrrd"))
    assert flattened.GetNumberOfComponentsPerPixel() == 3 and flattened.GetSize() == (columns, rows, 1)
    np.testing.assert_array_equal(sitk.GetArrayFromImage(flattened)[0], result.image)
    # a free-form section of it too, with its distortion overlay over the colours
    curves = [addCurve(a_scene, [[5.0, 10.0 + offset, 6.0], [20.0, 12.0 + offset, 6.0], [30.0, 10.0 + offset, 6.0]])
              for offset in (0.0, 8.0, 16.0)]
    freeform = SectionLogic(a_scene).computeFreeformSection(volume, curves, FreeformSectionParameters(
        stepMm=1.0, interpolation="nearest"))
    rows, columns = freeform.image.shape[:2]
    assert freeform.image.shape == (rows, columns, 3)
    assert writeSectionFolder(str(tmp_path / "freeform"), freeform)["imageSize"] == [columns, rows]
    reader.SetFileName(str(tmp_path / "freeform" / "distortion-overlay.png"))
    reader.Update()
    assert reader.GetOutput().GetDimensions()[:2] == (columns, rows)
    assert reader.GetOutput().GetNumberOfScalarComponents() == 3


def test_sections_of_a_colour_volume_update_their_own_outputs_again(a_scene):
    """Auto-update passes the outputs of the last section back: a colour section's flattened image is a vector
    volume, which the output check must take for a colour input (and still refuse for a scalar one)."""
    k, j, i = np.meshgrid(np.arange(20), np.arange(30), np.arange(40), indexing="ij")
    rgb = np.stack([(i * 5) % 256, (j * 7) % 256, np.full_like(i, 77)], axis=-1).astype(np.uint8)
    volume = a_scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", "colour")
    slicer.util.updateVolumeFromArray(volume, rgb)
    logic = SectionLogic(a_scene)
    curve = addCurve(a_scene, [[5.0, 10.0, 10.0], [30.0, 10.0, 10.0]])
    ruled = logic.computeRuledSection(volume, curve, RuledSectionParameters(halfWidthMm=4, stepMm=1.0))
    again = logic.computeRuledSection(volume, curve, RuledSectionParameters(halfWidthMm=5, stepMm=1.0),
                                      ruled.outputs)
    assert again.outputs.flattenedVolumeNode is ruled.outputs.flattenedVolumeNode
    assert slicer.util.arrayFromVolume(again.outputs.flattenedVolumeNode).shape[-1] == 3
    curves = [addCurve(a_scene, [[5.0, y, 6.0], [20.0, y, 8.0], [35.0, y, 6.0]]) for y in (5.0, 15.0, 25.0)]
    freeform = logic.computeFreeformSection(volume, curves, FreeformSectionParameters(stepMm=1.0))
    freeformAgain = logic.computeFreeformSection(volume, curves, FreeformSectionParameters(stepMm=1.0, referenceU=0.4),
                                                 freeform.outputs)
    assert freeformAgain.outputs.flattenedVolumeNode is freeform.outputs.flattenedVolumeNode
    assert freeformAgain.image.shape[-1] == 3 and freeformAgain.image.dtype == np.uint8
    scalar = a_scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode", "scalar")
    slicer.util.updateVolumeFromArray(scalar, rgb[..., 0].copy())
    with pytest.raises(CurvedSectionsError, match="flattenedVolumeNode is a vtkMRMLVectorVolumeNode"):
        logic.computeRuledSection(scalar, curve, RuledSectionParameters(halfWidthMm=4, stepMm=1.0), ruled.outputs)


def test_a_segmentation_is_sampled_as_its_label_map_with_values_and_colours_kept(a_scene, a_small_phantom,
                                                                                an_aorta_curve_node):
    labels = np.where(a_small_phantom.array_KJI > 170, 1, 0).astype(np.uint8)
    labelNode = addVolumeFromArray(a_scene, labels, a_small_phantom.ijkToRas, "lumen", labelmap=True)
    segmentation = a_scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "segmentation")
    assert slicer.vtkSlicerSegmentationsModuleLogic.ImportLabelmapToSegmentationNode(labelNode, segmentation)
    volumesBefore = len(nodesByClass(a_scene, "vtkMRMLVolumeNode"))
    result = SectionLogic(a_scene).computeRuledSection(segmentation, an_aorta_curve_node,
                                                              RuledSectionParameters(halfWidthMm=20))
    flattened = result.outputs.flattenedVolumeNode
    assert flattened.IsA("vtkMRMLLabelMapVolumeNode") and set(np.unique(result.image)) <= {0, 1}
    rows = np.rint(result.grid.directrixRows).astype(int)
    assert np.mean(result.image[rows, np.arange(result.image.shape[1])] == 1) > 0.95
    assert flattened.GetDisplayNode().GetColorNodeID()
    # Only the two output volumes were added (flattened and mapping): the temporary label map is gone.
    assert len(nodesByClass(a_scene, "vtkMRMLVolumeNode")) == volumesBefore + 2
    assert not a_scene.GetFirstNodeByName("segmentation labels")


def test_measuring_still_works_after_the_scene_is_saved_and_loaded_again(a_scene, a_ruled_section, tmp_path):
    from CurvedSectionsLib.cli.Demo import saveScene
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene

    flattened = a_ruled_section.outputs.flattenedVolumeNode
    pixels = np.array([[20.0, 10.0], [120.0, 40.0]])
    before = Measurement.measureOnFlattened(flattened, markupsOnFlattened(a_scene, flattened, pixels))
    scenePath = saveScene(a_scene, str(tmp_path), "measure.mrml")
    loaded = createScene()
    loaded.SetURL(scenePath)
    assert loaded.Import()
    reloaded = loaded.GetFirstNodeByName(flattened.GetName())
    assert reloaded.GetAttribute("CurvedSections.SectionType") == "ruled"
    np.testing.assert_allclose(Measurement.flattenedMapping(reloaded), a_ruled_section.mapping_RAS, atol=1e-9,
                               equal_nan=True)
    after = Measurement.measureOnFlattened(reloaded, markupsOnFlattened(loaded, reloaded, pixels))
    assert after["surfaceLengthMm"] == pytest.approx(before["surfaceLengthMm"], rel=1e-9)


def test_a_point_on_a_folded_surface_is_reported_as_ambiguous_not_mapped_to_one_pixel():
    # Columns 0..49 run along +x, columns 50..99 fold back over them: x = 99 - i.
    columns, rows = 100, 20
    i = np.arange(columns)
    x = np.where(i < 50, i, 99 - i).astype(float)
    mapping = np.stack(np.broadcast_arrays(x[None, :], np.arange(rows, dtype=float)[:, None], 0.0), axis=-1)
    with pytest.raises(CurvedSectionsError, match="ambiguous"):
        pointToPixel(mapping, [10.0, 5.0, 0.0], toleranceMm=0.5)
    # Where the sheet is single (near the fold line it is not), the pixel is found.
    single = np.stack(np.broadcast_arrays(i[None, :].astype(float), np.arange(rows, dtype=float)[:, None], 0.0),
                      axis=-1)
    foundI, foundJ, distance = pointToPixel(single, [10.25, 5.5, 0.1], toleranceMm=0.5)
    assert (foundI, foundJ) == pytest.approx((10.25, 5.5), abs=1e-6) and distance == pytest.approx(0.1)


@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_repeated_sections_of_a_segmentation_keep_one_colour_table_with_the_segments_colours(kind, a_scene,
                                                                                             a_small_phantom,
                                                                                             an_aorta_curve_node):
    labels = np.where(a_small_phantom.array_KJI > 170, 1, 0).astype(np.uint8)
    labelNode = addVolumeFromArray(a_scene, labels, a_small_phantom.ijkToRas, "lumen", labelmap=True)
    segmentation = a_scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "segmentation")
    assert slicer.vtkSlicerSegmentationsModuleLogic.ImportLabelmapToSegmentationNode(labelNode, segmentation)
    segment = segmentation.GetSegmentation().GetNthSegment(0)
    curves = boundaryCurves(kind, a_scene, [an_aorta_curve_node], 20.0)

    def labelColour(result):
        colour = [0.0] * 4
        assert result.outputs.flattenedVolumeNode.GetDisplayNode().GetColorNode().GetColor(1, colour)
        return colour[:3]

    result = computeSection(kind, a_scene, segmentation, curves, halfWidthMm=20.0)
    count, colourTables = a_scene.GetNumberOfNodes(), len(nodesByClass(a_scene, "vtkMRMLColorTableNode"))
    np.testing.assert_allclose(labelColour(result), segment.GetColor(), atol=1 / 255)
    segment.SetColor(0.1, 0.8, 0.3)
    for _ in range(3):
        result = computeSection(kind, a_scene, segmentation, curves, halfWidthMm=20.0, outputs=result.outputs)
    assert a_scene.GetNumberOfNodes() == count
    assert len(nodesByClass(a_scene, "vtkMRMLColorTableNode")) == colourTables
    np.testing.assert_allclose(labelColour(result), [0.1, 0.8, 0.3], atol=1 / 255)  # 8-bit colours
    surfaceDisplay = result.outputs.surfaceModelNode.GetDisplayNode()
    assert surfaceDisplay.GetColorNodeID() == result.outputs.flattenedVolumeNode.GetDisplayNode().GetColorNodeID()
