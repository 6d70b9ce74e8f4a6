"""The module widget's MRML-only support (CurvedSectionsLib.views.WidgetSupport), on real MRML from slicer-core.

The widget itself needs the Slicer application; what it computes with nodes is here: the layout and its
views, the library's parameters and outputs from a parameter node, the click chain from the flattened
view to the patient, readings of markups placed on the flattened view, display helpers, and when an
auto-update recomputes.
"""

import enum
import types

import numpy as np
import pytest
import slicer
import vtk

from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.geometry.Distortion import DISTORTION_COMPONENTS, OVERLAY_UNCOVERED
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE, addCurve, addNode, ijkToRasMatrix, nodesByClass
from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS


class SectionType(enum.Enum):  # as in the module (the module itself needs Slicer)
    ruled = "ruled"
    freeform = "freeform"


class SlabMode(enum.Enum):
    none = "none"
    max = "max"
    min = "min"
    mean = "mean"


class PlaneOrientation(enum.Enum):
    automatic = "automatic"
    planeNode = "planeNode"
    sliceView = "sliceView"


class DistortionOverlay(enum.Enum):
    none = "none"
    angularDistortion = "angularDistortion"


def aParameterNode(scene, **values):
    """A stand-in for the module's parameterNodeWrapper: the same fields, on a real scripted module node."""
    fields = dict(inputVolume=None, sectionType=SectionType.ruled, inputCurve=None, inputCurves=[], stepMm=1.0,
                  interpolation="linear", slabMode=SlabMode.none, slabThicknessMm=5.0, slabSampleCount=9,
                  rotationDeg=0.0, halfWidthMm=20.0, referenceU=0.5, planeOrientation=PlaneOrientation.automatic,
                  planeNode=None, planeSliceViewName="Red", orientCurves=True, gridSpacingMm=10.0, autoUpdate=True,
                  tubeDiameterMm=2.0, showGridOverlay=True, distortionOverlay=DistortionOverlay.none,
                  outputSurfaceModel=None, outputFlattenedVolume=None,
                  outputGridOverlay=None, outputDistortionMap=None)
    fields.update(values)
    return types.SimpleNamespace(parameterNode=scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode"), **fields)


def aLayoutScene():
    scene = slicer.vtkMRMLScene()
    layoutLogic = slicer.vtkMRMLLayoutLogic()
    layoutLogic.SetMRMLScene(scene)
    return scene, layoutLogic


@pytest.fixture
def a_ruled_section(a_scene, a_phantom_volume_node, an_aorta_curve_node):
    return SectionLogic(a_scene).computeRuledSection(
        a_phantom_volume_node, an_aorta_curve_node, RuledSectionParameters(halfWidthMm=20, stepMm=1.0))


@pytest.fixture
def a_flattened_view(a_scene):
    """A slice view node and its composite node named like the module's flattened view."""
    sliceNode = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName(WidgetSupport.FLATTENED_VIEW_NAME)
    compositeNode = a_scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode")
    compositeNode.SetLayoutName(WidgetSupport.FLATTENED_VIEW_NAME)
    sliceNode.SetDimensions(640, 360, 1)
    return sliceNode


# --- Layout --------------------------------------------------------------------------------


def test_the_layout_shows_the_3d_view_the_patient_slice_views_and_the_flattened_view_in_its_own_group():
    scene, layoutLogic = aLayoutScene()
    layoutNode = layoutLogic.GetLayoutNode()
    layoutId = WidgetSupport.registerLayout(layoutNode)
    layoutNode.SetViewArrangement(layoutId)
    views = {node.GetLayoutName(): node for node in nodesByClass(scene, "vtkMRMLAbstractViewNode")}
    assert {"1", "Red", "Yellow", "Green", WidgetSupport.FLATTENED_VIEW_NAME} <= set(views)
    assert views["1"].IsA("vtkMRMLViewNode")
    flattened = views[WidgetSupport.FLATTENED_VIEW_NAME]
    assert flattened.IsA("vtkMRMLSliceNode")
    assert flattened.GetViewGroup() == WidgetSupport.FLATTENED_VIEW_GROUP
    assert {views[name].GetViewGroup() for name in ("Red", "Yellow", "Green")} == {WidgetSupport.PATIENT_VIEW_GROUP}
    assert flattened.GetLayoutLabel() == "F"


def test_registering_the_layout_again_keeps_its_id_and_skips_ids_of_other_layouts():
    scene, layoutLogic = aLayoutScene()
    layoutNode = layoutLogic.GetLayoutNode()
    other = '<layout type="horizontal"><item><view class="vtkMRMLViewNode" singletontag="1"/></item></layout>'
    assert layoutNode.AddLayoutDescription(WidgetSupport.LAYOUT_ID, other)
    layoutId = WidgetSupport.registerLayout(layoutNode)
    assert layoutId == WidgetSupport.LAYOUT_ID + 1
    assert layoutNode.GetLayoutDescription(WidgetSupport.LAYOUT_ID) == other
    assert WidgetSupport.registerLayout(layoutNode) == layoutId


def test_an_earlier_version_of_the_layout_is_updated_in_place():
    scene, layoutLogic = aLayoutScene()
    layoutNode = layoutLogic.GetLayoutNode()
    older = WidgetSupport.layoutDescription().replace('splitSize="400"', 'splitSize="200"')
    layoutNode.AddLayoutDescription(WidgetSupport.LAYOUT_ID, older)
    assert WidgetSupport.registerLayout(layoutNode) == WidgetSupport.LAYOUT_ID
    assert layoutNode.GetLayoutDescription(WidgetSupport.LAYOUT_ID) == WidgetSupport.layoutDescription()


# --- Parameters and outputs ----------------------------------------------------------------


def test_ruled_parameters_are_the_parameter_node_values(a_scene):
    p = aParameterNode(a_scene, rotationDeg=30.0, halfWidthMm=12.5, stepMm=0.5, interpolation="cubic",
                       slabMode=SlabMode.max, slabThicknessMm=4.0, slabSampleCount=5)
    assert WidgetSupport.ruledSectionParameters(p) == RuledSectionParameters(
        rotationDeg=30.0, halfWidthMm=12.5, stepMm=0.5, interpolation="cubic", slabMode="max", slabThicknessMm=4.0,
        slabSampleCount=5)


def test_the_parameters_and_curves_follow_the_section_type_of_the_parameter_node(a_scene, an_aorta_curve_node):
    p = aParameterNode(a_scene, stepMm=0.5, halfWidthMm=12.5, gridSpacingMm=5.0, inputCurve=an_aorta_curve_node)
    assert WidgetSupport.sectionParameters(p) == RuledSectionParameters(halfWidthMm=12.5, stepMm=0.5,
                                                                         slabThicknessMm=5.0)
    assert WidgetSupport.sectionCurves(p) == [an_aorta_curve_node]
    p.sectionType = SectionType.freeform
    parameters = WidgetSupport.sectionParameters(p, a_scene, preview=True)
    assert type(parameters).__name__ == "FreeformSectionParameters" and parameters.preview
    assert parameters.stepMm == 0.5 and parameters.gridSpacingMm == 5.0 and parameters.planeNormal_RAS is None
    assert WidgetSupport.sectionCurves(p) == list(p.inputCurves)


def test_the_plane_normal_comes_from_the_markups_plane_or_the_slice_view_or_is_automatic(a_scene):
    p = aParameterNode(a_scene, sectionType=SectionType.freeform, referenceU=0.3, gridSpacingMm=5.0)
    parameters = WidgetSupport.freeformSectionParameters(p, a_scene)
    assert parameters.planeNormal_RAS is None and parameters.referenceU == 0.3 and parameters.gridSpacingMm == 5.0

    plane = a_scene.AddNewNodeByClass("vtkMRMLMarkupsPlaneNode")
    plane.SetCenter(1.0, 2.0, 3.0)
    plane.SetNormal(0.0, 0.6, 0.8)
    p.planeOrientation, p.planeNode = PlaneOrientation.planeNode, plane
    np.testing.assert_allclose(WidgetSupport.freeformSectionParameters(p, a_scene).planeNormal_RAS, (0, 0.6, 0.8),
                               atol=1e-9)

    sliceNode = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetName("Yellow")
    sliceNode.SetLayoutName("Yellow")
    sliceToRas = vtk.vtkMatrix4x4()
    sliceToRas.DeepCopy((0, 0, 1, 5,  -1, 0, 0, 6,  0, 1, 0, 7,  0, 0, 0, 1))  # sagittal: normal along R
    sliceNode.GetSliceToRAS().DeepCopy(sliceToRas)
    sliceNode.UpdateMatrices()
    p.planeOrientation, p.planeSliceViewName = PlaneOrientation.sliceView, "Yellow"
    np.testing.assert_allclose(WidgetSupport.freeformSectionParameters(p, a_scene).planeNormal_RAS, (1, 0, 0))


def test_a_missing_plane_or_slice_view_is_a_readable_error(a_scene):
    p = aParameterNode(a_scene, planeOrientation=PlaneOrientation.planeNode)
    with pytest.raises(CurvedSectionsError, match="select a markups plane"):
        WidgetSupport.freeformSectionParameters(p, a_scene)
    p.planeNode = a_scene.AddNewNodeByClass("vtkMRMLMarkupsPlaneNode", "Unplaced")
    with pytest.raises(CurvedSectionsError, match="Unplaced is not placed"):
        WidgetSupport.freeformSectionParameters(p, a_scene)
    p.planeOrientation, p.planeSliceViewName = PlaneOrientation.sliceView, "Green"
    with pytest.raises(CurvedSectionsError, match="no slice view Green"):
        WidgetSupport.freeformSectionParameters(p, a_scene)


def test_outputs_stored_in_the_parameter_node_are_reused_by_the_next_computation(
        a_scene, a_phantom_volume_node, an_aorta_curve_node):
    p = aParameterNode(a_scene, inputVolume=a_phantom_volume_node, inputCurve=an_aorta_curve_node)
    logic = SectionLogic(a_scene)
    first = logic.computeRuledSection(p.inputVolume, p.inputCurve, WidgetSupport.ruledSectionParameters(p),
                                      WidgetSupport.sectionOutputs(p))
    WidgetSupport.storeOutputs(p, first.outputs)
    nodes = a_scene.GetNumberOfNodes()
    outputs = WidgetSupport.sectionOutputs(p)
    assert outputs.mappingVolumeNode is first.outputs.flattenedVolumeNode.GetNodeReference(MAPPING_REFERENCE_ROLE)
    p.rotationDeg = 20.0
    again = logic.computeRuledSection(p.inputVolume, p.inputCurve, WidgetSupport.ruledSectionParameters(p), outputs)
    WidgetSupport.storeOutputs(p, again.outputs)
    assert a_scene.GetNumberOfNodes() == nodes
    for name in ("surfaceModelNode", "flattenedVolumeNode", "mappingVolumeNode"):
        assert getattr(again.outputs, name) is getattr(first.outputs, name)
    assert p.outputGridOverlay is None and p.outputDistortionMap is None  # a ruled section has none


def test_free_form_outputs_include_the_grid_overlay_and_the_distortion_map(a_scene, a_phantom_volume_node,
                                                                           a_small_phantom):
    curves = [addCurve(a_scene, points, name) for name, points in
              zip(("arch", "lower", "upper"), aortaTreeBoundaryCurves_RAS(a_small_phantom))]
    p = aParameterNode(a_scene, inputVolume=a_phantom_volume_node, sectionType=SectionType.freeform,
                       inputCurves=curves, stepMm=1.0)
    result = SectionLogic(a_scene).computeFreeformSection(
        p.inputVolume, WidgetSupport.presentCurves(p.inputCurves), WidgetSupport.freeformSectionParameters(p, a_scene),
        WidgetSupport.sectionOutputs(p))
    WidgetSupport.storeOutputs(p, result.outputs)
    assert p.outputGridOverlay.IsA("vtkMRMLLabelMapVolumeNode")
    assert p.outputDistortionMap.IsA("vtkMRMLVectorVolumeNode")
    assert WidgetSupport.sectionOutputs(p).gridOverlayVolumeNode is p.outputGridOverlay


@pytest.fixture
def a_freeform_section(a_scene, a_phantom_volume_node, a_small_phantom):
    """(parameter node, logic, result): the aorta tree's free-form section through the parameter node."""
    curves = [addCurve(a_scene, points, name) for name, points in
              zip(("arch", "lower", "upper"), aortaTreeBoundaryCurves_RAS(a_small_phantom))]
    p = aParameterNode(a_scene, inputVolume=a_phantom_volume_node, sectionType=SectionType.freeform,
                       inputCurves=curves, stepMm=1.0)
    logic = SectionLogic(a_scene)
    result = logic.computeFreeformSection(p.inputVolume, WidgetSupport.presentCurves(p.inputCurves),
                                          WidgetSupport.freeformSectionParameters(p, a_scene))
    WidgetSupport.storeOutputs(p, result.outputs)
    return p, logic, result


def test_the_distortion_overlay_is_one_measure_of_the_map_transparent_off_the_surface(a_scene, a_freeform_section):
    p, _, result = a_freeform_section
    distortionNode = p.outputDistortionMap
    overlay = WidgetSupport.updateDistortionOverlay(a_scene, distortionNode, "angularDistortion")
    values = slicer.util.arrayFromVolume(overlay)[0]
    angular = result.distortion[..., DISTORTION_COMPONENTS.index("angularDistortion")]
    assert values.shape == result.image.shape and values.dtype == np.float32
    finite = np.isfinite(angular)
    assert finite.sum() > 0.5 * finite.size and not finite.all()  # the tree's section has pixels off the surface
    np.testing.assert_array_equal(values[finite], angular[finite].astype(np.float32))
    assert np.all(values[~finite] == OVERLAY_UNCOVERED)
    assert np.all(angular[finite] >= 1.0)  # sigma1 / sigma2
    np.testing.assert_array_equal(ijkToRasMatrix(overlay), ijkToRasMatrix(distortionNode))
    # coloured from blue at 1 to red at 1.5; off the surface below the threshold, so transparent
    display = overlay.GetDisplayNode()
    colours = WidgetSupport.distortionColorNode(a_scene)
    assert display.GetColorNodeID() == colours.GetID()
    lookup = colours.GetLookupTable()
    for value, rgb in ((1.0, (0, 0, 1)), (1.25, (0, 1, 0)), (1.5, (1, 0, 0))):  # through the window to the table
        index = (value - (display.GetLevel() - display.GetWindow() / 2)) / display.GetWindow() * 255
        np.testing.assert_allclose(lookup.GetTableValue(int(round(index)))[:3], rgb, atol=0.01)
    assert (display.GetWindow(), display.GetLevel()) == (0.5, 1.25)
    assert display.GetApplyThreshold() and display.GetLowerThreshold() > OVERLAY_UNCOVERED
    assert display.GetLowerThreshold() < float(np.nanmin(result.distortion))  # every measure shows on the surface
    assert overlay.GetAttribute(WidgetSupport.DISTORTION_OVERLAY_MEASURE_ATTRIBUTE) == "angularDistortion"


def test_the_distortion_overlay_node_is_made_once_and_follows_the_measure_and_new_sections(
        a_scene, a_freeform_section):
    p, logic, _ = a_freeform_section
    volumes = a_scene.GetNumberOfNodesByClass("vtkMRMLScalarVolumeNode")
    overlay = WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "angularDistortion")
    assert a_scene.GetNumberOfNodesByClass("vtkMRMLScalarVolumeNode") == volumes + 1
    colourTables = a_scene.GetNumberOfNodesByClass("vtkMRMLColorTableNode")
    assert p.outputDistortionMap.GetNodeReference(WidgetSupport.DISTORTION_OVERLAY_REFERENCE_ROLE) is overlay
    assert WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "areaRatio") is overlay
    version = overlay.GetImageData().GetMTime()
    assert WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "areaRatio") is overlay
    assert overlay.GetImageData().GetMTime() == version  # the same map and measure: nothing redone
    area = slicer.util.arrayFromVolume(p.outputDistortionMap)[0][..., DISTORTION_COMPONENTS.index("areaRatio")]
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(overlay)[0][np.isfinite(area)], area[np.isfinite(area)])
    assert (overlay.GetDisplayNode().GetWindow(), overlay.GetDisplayNode().GetLevel()) == (1.0, 1.0)  # 0.5 to 1.5
    # a new section with another step: the same node, the new map's shape
    p.stepMm = 2.0
    result = logic.computeFreeformSection(p.inputVolume, WidgetSupport.presentCurves(p.inputCurves),
                                          WidgetSupport.freeformSectionParameters(p, a_scene),
                                          WidgetSupport.sectionOutputs(p))
    assert WidgetSupport.updateDistortionOverlay(a_scene, result.outputs.distortionVolumeNode, "areaRatio") is overlay
    assert slicer.util.arrayFromVolume(overlay)[0].shape == result.image.shape
    assert a_scene.GetNumberOfNodesByClass("vtkMRMLScalarVolumeNode") == volumes + 1
    # none, or no map yet: no overlay (and no node made); an unknown measure is named
    assert WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "none") is None
    assert WidgetSupport.updateDistortionOverlay(a_scene, None, "areaRatio") is None
    empty = addNode(a_scene, "vtkMRMLVectorVolumeNode", "no map yet")
    assert WidgetSupport.updateDistortionOverlay(a_scene, empty, "areaRatio") is None
    with pytest.raises(CurvedSectionsError, match="shear"):
        WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "shear")
    assert a_scene.GetNumberOfNodesByClass("vtkMRMLScalarVolumeNode") == volumes + 2  # the overlay, the empty map
    assert a_scene.GetNumberOfNodesByClass("vtkMRMLColorTableNode") == colourTables  # one colour table, once


def test_the_flattened_view_shows_the_distortion_overlay_as_its_foreground_and_clears_it(
        a_scene, a_freeform_section, a_flattened_view):
    p, _, _ = a_freeform_section
    overlay = WidgetSupport.updateDistortionOverlay(a_scene, p.outputDistortionMap, "angularDistortion")
    WidgetSupport.showInFlattenedView(a_flattened_view, p.outputFlattenedVolume, p.outputGridOverlay,
                                      foregroundVolumeNode=overlay)
    compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(a_flattened_view)
    assert compositeNode.GetBackgroundVolumeID() == p.outputFlattenedVolume.GetID()
    assert compositeNode.GetLabelVolumeID() == p.outputGridOverlay.GetID()
    assert compositeNode.GetForegroundVolumeID() == overlay.GetID()
    assert compositeNode.GetForegroundOpacity() == WidgetSupport.DISTORTION_OVERLAY_OPACITY
    WidgetSupport.showInFlattenedView(a_flattened_view, p.outputFlattenedVolume, p.outputGridOverlay)
    assert compositeNode.GetForegroundVolumeID() is None


def test_previews_update_the_distortion_map_while_the_overlay_is_shown(a_scene, a_freeform_section):
    p, logic, full = a_freeform_section
    assert not WidgetSupport.freeformSectionParameters(p, a_scene, preview=True).previewDistortion
    p.distortionOverlay = DistortionOverlay.angularDistortion
    assert not WidgetSupport.freeformSectionParameters(p, a_scene).previewDistortion  # a full section has it anyway
    parameters = WidgetSupport.freeformSectionParameters(p, a_scene, preview=True)
    assert parameters.preview and parameters.previewDistortion
    curves = WidgetSupport.presentCurves(p.inputCurves)
    curves[0].SetNthControlPointPosition(0, *(np.array(curves[0].GetNthControlPointPosition(0)) + [0.0, 0.0, 3.0]))
    preview = logic.computeFreeformSection(p.inputVolume, curves, parameters, WidgetSupport.sectionOutputs(p))
    assert preview.distortionSummary is None  # the summary waits for the full section
    assert preview.outputs.distortionVolumeNode is p.outputDistortionMap
    stored = slicer.util.arrayFromVolume(p.outputDistortionMap)[0]
    assert stored.shape[:2] == preview.image.shape  # the moved curve's map, not the last full section's
    np.testing.assert_array_equal(stored, preview.distortion.astype(np.float32))
    assert not np.array_equal(preview.distortion.shape, full.distortion.shape) or not np.allclose(
        preview.distortion, full.distortion, equal_nan=True)
    # the same map as the full section of the moved curve, to the preview's 1 cut a pixel along the lines
    fullAgain = logic.computeFreeformSection(p.inputVolume, curves, WidgetSupport.freeformSectionParameters(p, a_scene),
                                             WidgetSupport.sectionOutputs(p))
    assert fullAgain.image.shape == preview.image.shape
    both = np.isfinite(fullAgain.distortion) & np.isfinite(preview.distortion)
    assert both.mean() > 0.5
    np.testing.assert_allclose(preview.distortion[both], fullAgain.distortion[both], rtol=0.02)


def test_the_compute_key_changes_with_section_inputs_and_not_with_display_settings(a_scene, an_aorta_curve_node):
    p = aParameterNode(a_scene, inputCurve=an_aorta_curve_node)
    key = WidgetSupport.computeKey(p)
    p.tubeDiameterMm, p.showGridOverlay, p.autoUpdate = 5.0, False, False
    assert WidgetSupport.computeKey(p) == key
    p.inputCurves = [an_aorta_curve_node]
    assert WidgetSupport.computeKey(p) != key
    assert dict(WidgetSupport.computeKey(p))["inputCurves"] == (an_aorta_curve_node.GetID(),)
    assert dict(WidgetSupport.computeKey(p))["sectionType"] == "ruled"


def test_removed_curves_drop_out_of_the_list(a_scene, an_aorta_curve_node):
    other = addCurve(a_scene, [[0, 0, 0], [10, 0, 0]], "other")
    a_scene.RemoveNode(other)
    assert WidgetSupport.presentCurves([an_aorta_curve_node, None, other]) == [an_aorta_curve_node]


# --- Between the flattened view and the patient --------------------------------------------


def test_a_click_on_a_pixel_of_the_flattened_view_gives_the_3d_point_that_pixel_was_sampled_from(
        a_ruled_section, a_flattened_view):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    WidgetSupport.showInFlattenedView(a_flattened_view, flattened)
    a_flattened_view.SetFieldOfView(400.0, 225.0, 1.0)
    a_flattened_view.UpdateMatrices()
    mapping = a_ruled_section.mapping_RAS
    rows, columns = mapping.shape[:2]
    checked = 0
    for i, j in [(columns // 4, rows // 2), (columns // 2, rows // 2 + 3), (3 * columns // 4, rows // 2 - 2)]:
        if not np.all(np.isfinite(mapping[j, i])):
            continue
        world = Measurement.pixelsToFlattenedWorld(flattened, [[i, j]])[0]
        x, y = WidgetSupport.worldToDisplay(a_flattened_view, world)
        pick = WidgetSupport.flattenedPointToPatient(flattened, WidgetSupport.displayToWorld(a_flattened_view, x, y))
        np.testing.assert_allclose(pick.pixel_IJ, (i, j), atol=1e-6)
        np.testing.assert_allclose(pick.point_RAS, mapping[j, i], atol=1e-6)
        checked += 1
    assert checked >= 2


def test_a_click_off_the_section_gives_no_3d_point(a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    rows, columns = a_ruled_section.mapping_RAS.shape[:2]
    outside = Measurement.pixelsToFlattenedWorld(flattened, [[columns + 10.0, rows / 2]])[0]
    pick = WidgetSupport.flattenedPointToPatient(flattened, outside)
    assert pick.point_RAS is None and pick.pixel_IJ[0] == pytest.approx(columns + 10.0)


def test_the_flattened_view_is_turned_to_the_image_and_shows_the_grid_as_its_label_layer(
        a_scene, a_ruled_section, a_flattened_view):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    overlay = addNode(a_scene, "vtkMRMLLabelMapVolumeNode", "grid")
    WidgetSupport.showInFlattenedView(a_flattened_view, flattened, overlay)
    compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(a_flattened_view)
    assert compositeNode.GetBackgroundVolumeID() == flattened.GetID()
    assert compositeNode.GetLabelVolumeID() == overlay.GetID()
    normal = [a_flattened_view.GetSliceToRAS().GetElement(row, 2) for row in range(3)]
    np.testing.assert_allclose(np.abs(normal), [0, 0, 1], atol=1e-9)  # the image's k axis
    WidgetSupport.showInFlattenedView(a_flattened_view, flattened, None)
    assert compositeNode.GetLabelVolumeID() is None


def test_a_patient_point_on_the_section_is_found_on_the_flattened_view_and_a_far_one_is_not(a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    mapping = a_ruled_section.mapping_RAS
    rows, columns = mapping.shape[:2]
    i, j = columns // 3, rows // 2
    found = WidgetSupport.patientPointToFlattenedWorld(flattened, mapping[j, i], toleranceMm=0.5)
    np.testing.assert_allclose(found, Measurement.pixelsToFlattenedWorld(flattened, [[i, j]])[0], atol=1e-3)
    assert WidgetSupport.patientPointToFlattenedWorld(flattened, mapping[j, i] + [500, 0, 0], 2.0) is None
    assert WidgetSupport.crosshairTolerance(flattened) == 2.0


def test_points_placed_on_the_flattened_view_read_as_their_3d_points(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    mapping = a_ruled_section.mapping_RAS
    rows, columns = mapping.shape[:2]
    pixels = [(columns // 4 + 0.5, rows // 2), (columns + 5.0, rows // 2)]  # between two pixels, then off the image
    points = addNode(a_scene, "vtkMRMLMarkupsFiducialNode", "F")
    for world in Measurement.pixelsToFlattenedWorld(flattened, pixels):
        points.AddControlPoint(vtk.vtkVector3d(*world))
    points.AddControlPoint(vtk.vtkVector3d(0, 0, 0))
    points.UnsetNthControlPointPosition(2)  # a point whose position is not defined (yet)
    reading = WidgetSupport.readMarkupsOnFlattened(flattened, points)
    assert reading["kind"] == "points" and len(reading["points"]) == 2
    first, second = reading["points"]
    np.testing.assert_allclose(first.pixel_IJ, pixels[0], atol=1e-9)
    i0, j0 = int(pixels[0][0]), int(pixels[0][1])
    np.testing.assert_allclose(first.point_RAS, 0.5 * (mapping[j0, i0] + mapping[j0, i0 + 1]), atol=1e-9)
    assert second.point_RAS is None and first.label == points.GetNthControlPointLabel(0)


def test_a_line_on_the_flattened_view_reads_as_its_image_and_surface_lengths(a_scene, a_ruled_section):
    flattened = a_ruled_section.outputs.flattenedVolumeNode
    rows, columns = a_ruled_section.mapping_RAS.shape[:2]
    line = addNode(a_scene, "vtkMRMLMarkupsLineNode", "L")
    ends = Measurement.pixelsToFlattenedWorld(flattened, [[columns * 0.2, rows / 2], [columns * 0.6, rows / 2]])
    line.AddControlPoint(vtk.vtkVector3d(*ends[0]))
    assert WidgetSupport.readMarkupsOnFlattened(flattened, line) == {"kind": "incomplete"}
    line.AddControlPoint(vtk.vtkVector3d(*ends[1]))
    reading = WidgetSupport.readMarkupsOnFlattened(flattened, line)
    assert reading["kind"] == "length"
    assert reading["imageLengthMm"] == pytest.approx(Measurement.measureOnFlattened(flattened, line)["imageLengthMm"])
    assert reading["surfaceLengthMm"] == pytest.approx(reading["imageLengthMm"], rel=5e-3)  # a ruled isometry


# --- Display helpers -----------------------------------------------------------------------


def test_curves_are_shown_as_tubes_of_the_given_diameter(an_aorta_curve_node):
    WidgetSupport.showCurveAsTube(an_aorta_curve_node, 3.5)
    displayNode = an_aorta_curve_node.GetDisplayNode()
    assert displayNode.GetCurveLineSizeMode() == slicer.vtkMRMLMarkupsDisplayNode.UseLineDiameter
    assert displayNode.GetLineDiameter() == 3.5


def test_patient_nodes_are_hidden_in_the_flattened_view_and_flattened_markups_shown_there_only(
        a_scene, an_aorta_curve_node, a_flattened_view):
    red = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
    threeD = a_scene.AddNewNodeByClass("vtkMRMLViewNode")
    WidgetSupport.hideInView(an_aorta_curve_node, a_flattened_view.GetID())
    assert set(an_aorta_curve_node.GetDisplayNode().GetViewNodeIDs()) == {red.GetID(), threeD.GetID()}
    WidgetSupport.hideInView(an_aorta_curve_node, a_flattened_view.GetID())  # again: unchanged
    assert set(an_aorta_curve_node.GetDisplayNode().GetViewNodeIDs()) == {red.GetID(), threeD.GetID()}
    drawn = addNode(a_scene, "vtkMRMLMarkupsLineNode", "drawn")
    WidgetSupport.showOnlyInView(drawn, a_flattened_view.GetID())
    assert drawn.GetDisplayNode().GetViewNodeIDs() == (a_flattened_view.GetID(),)


def test_a_view_added_later_shows_the_nodes_hidden_in_the_flattened_view_only(
        a_scene, an_aorta_curve_node, a_flattened_view):
    red = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
    follower = WidgetSupport.NewViewFollower(a_scene)
    try:
        WidgetSupport.hideInView(an_aorta_curve_node, a_flattened_view.GetID())
        surface = addNode(a_scene, "vtkMRMLModelNode", "surface")
        surface.CreateDefaultDisplayNodes()
        WidgetSupport.hideInView(surface, a_flattened_view.GetID())
        drawn = addNode(a_scene, "vtkMRMLMarkupsLineNode", "drawn")
        WidgetSupport.showOnlyInView(drawn, a_flattened_view.GetID())
        chosen = addNode(a_scene, "vtkMRMLMarkupsCurveNode", "shown in red only")
        chosen.CreateDefaultDisplayNodes()
        chosen.GetDisplayNode().SetViewNodeIDs([red.GetID()])
        WidgetSupport.hideInView(chosen, a_flattened_view.GetID())
        # A layout with more views: a 3D view and a slice view created after the node was hidden.
        threeD = a_scene.AddNewNodeByClass("vtkMRMLViewNode")
        compare = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
        for node in (an_aorta_curve_node, surface):
            assert set(node.GetDisplayNode().GetViewNodeIDs()) == {red.GetID(), threeD.GetID(), compare.GetID()}
        assert drawn.GetDisplayNode().GetViewNodeIDs() == (a_flattened_view.GetID(),)  # F only, still
        assert chosen.GetDisplayNode().GetViewNodeIDs() == (red.GetID(),)  # the user's choice, kept
        # Hidden in a second view: neither is shown there, and later views still show it.
        WidgetSupport.hideInView(an_aorta_curve_node, compare.GetID())
        later = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
        assert set(an_aorta_curve_node.GetDisplayNode().GetViewNodeIDs()) == {red.GetID(), threeD.GetID(),
                                                                              later.GetID()}
    finally:
        follower.stop()
    afterStop = a_scene.AddNewNodeByClass("vtkMRMLViewNode")
    assert afterStop.GetID() not in an_aorta_curve_node.GetDisplayNode().GetViewNodeIDs()


def test_the_views_hidden_in_are_saved_with_the_display_node(a_scene, an_aorta_curve_node, a_flattened_view):
    a_scene.AddNewNodeByClass("vtkMRMLViewNode")
    WidgetSupport.hideInView(an_aorta_curve_node, a_flattened_view.GetID())
    displayNode = an_aorta_curve_node.GetDisplayNode()
    assert WidgetSupport.hiddenViews(displayNode) == {a_flattened_view.GetID()}
    # In a scene loaded later, a view added then shows it too (the attribute travels with the scene).
    WidgetSupport.showInNewView(a_scene, a_scene.AddNewNodeByClass("vtkMRMLSliceNode"))
    assert len(displayNode.GetViewNodeIDs()) == 2


class CollectionRecordingScene(slicer.vtkMRMLScene):
    """A real scene that keeps the collections GetNodesByClass hands out, to check who releases them."""

    def __init__(self):
        super().__init__()
        self.collections = []

    def GetNodesByClass(self, className):
        collection = super().GetNodesByClass(className)
        self.collections.append(collection)
        return collection


def test_the_collections_of_nodes_by_class_are_released(a_small_phantom):
    scene = CollectionRecordingScene()
    flattened = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    flattened.SetLayoutName("NotNamedById")
    scene.AddNewNodeByClass("vtkMRMLViewNode")
    curve = addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "Aorta")
    assert nodesByClass(scene, "vtkMRMLSliceNode") == [flattened]
    assert WidgetSupport.sliceNodeByName(scene, "NotNamedById") is flattened
    assert len(WidgetSupport.viewNodeIds(scene)) == 2
    WidgetSupport.hideInView(curve, flattened.GetID())
    WidgetSupport.showInNewView(scene, scene.AddNewNodeByClass("vtkMRMLViewNode"))
    assert len(scene.collections) >= 6
    # Only the test's own reference is left: the collection goes with it (not leaked, as it was).
    assert [collection.GetReferenceCount() for collection in scene.collections] == [1] * len(scene.collections)


def test_the_input_volume_fills_only_patient_views_that_show_nothing(a_scene, a_phantom_volume_node):
    composites = {}
    for name in ("Red", "Yellow"):
        sliceNode = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
        sliceNode.SetLayoutName(name)
        composites[name] = a_scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode")
        composites[name].SetLayoutName(name)
    other = addNode(a_scene, "vtkMRMLScalarVolumeNode", "other")
    composites["Yellow"].SetBackgroundVolumeID(other.GetID())
    WidgetSupport.showVolumeInEmptyViews(a_scene, a_phantom_volume_node)
    assert composites["Red"].GetBackgroundVolumeID() == a_phantom_volume_node.GetID()
    assert composites["Yellow"].GetBackgroundVolumeID() == other.GetID()
