"""The section's inputs as the front ends find them in the scene (CurvedSectionsLib.views.SectionInputs), on
real MRML with the library's real outputs: what may be preselected, and what a section was computed from."""

import numpy as np
import pytest
import slicer
import vtk

from CurvedSectionsLib.Logic import FreeformSectionParameters, RuledSectionParameters, SectionLogic
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addNode, addVolumeFromArray
from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS
from CurvedSectionsLib.views import SectionInputs, WidgetSupport


@pytest.fixture
def a_scene_with_the_module_outputs_first(a_scene, a_small_phantom):
    """Everything the module makes is added before the volume and curve to preselect: a ruled and a
    free-form section (flattened volumes, mapping, grid overlay, distortion map and its overlay), a
    measurement line and curve placed on view F and the patient copy of one, a closed curve; then the
    section's first volume and curve are removed, and the new ones loaded."""
    scene = a_scene
    flattenedView = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    flattenedView.SetLayoutName(WidgetSupport.FLATTENED_VIEW_NAME)
    firstVolume = addVolumeFromArray(scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas, "first")
    firstCurve = addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "first curve")
    logic = SectionLogic(scene)
    ruled = logic.computeRuledSection(firstVolume, firstCurve, RuledSectionParameters(halfWidthMm=15, stepMm=2.0))
    curves = [addCurve(scene, points, name) for name, points in
              zip(("arch", "lower", "upper"), aortaTreeBoundaryCurves_RAS(a_small_phantom))]
    freeform = logic.computeFreeformSection(firstVolume, curves, FreeformSectionParameters(stepMm=2.0))
    WidgetSupport.updateDistortionOverlay(scene, freeform.outputs.distortionVolumeNode, "angularDistortion")
    flattened = ruled.outputs.flattenedVolumeNode
    rows, columns = slicer.util.arrayFromVolume(flattened).shape[1:]
    onF = []
    for className in ("vtkMRMLMarkupsCurveNode", "vtkMRMLMarkupsLineNode"):
        node = addNode(scene, className, "on F")
        for world in Measurement.pixelsToFlattenedWorld(flattened, [[columns * 0.2, rows // 2],
                                                                    [columns * 0.4, rows // 2]]):
            node.AddControlPoint(vtk.vtkVector3d(*world))
        WidgetSupport.showOnlyInView(node, flattenedView.GetID())
        onF.append(node)
    SectionInputs.markAsModuleNode(onF[1], SectionInputs.MEASUREMENT_ROLE)
    patientCopy = Measurement.mapMarkupsToPatient(scene, flattened, onF[0])
    SectionInputs.markAsModuleNode(patientCopy, SectionInputs.PATIENT_MEASUREMENT_ROLE)
    addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "closed", "vtkMRMLMarkupsClosedCurveNode")
    for node in [firstVolume, firstCurve] + curves:
        scene.RemoveNode(node)
    labelmap = addNode(scene, "vtkMRMLLabelMapVolumeNode", "segmentation")
    volume = addVolumeFromArray(scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas, "CT")
    curve = addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "centreline")
    return scene, volume, curve, labelmap, [ruled, freeform]


def test_preselection_skips_the_module_outputs_closed_curves_and_markups_on_the_flattened_view(
        a_scene_with_the_module_outputs_first):
    scene, volume, curve, labelmap, sections = a_scene_with_the_module_outputs_first
    # GetFirstNodeByClass would take an output: the first flattened volume, the measurement curve on F.
    assert scene.GetFirstNodeByClass("vtkMRMLScalarVolumeNode") is sections[0].outputs.flattenedVolumeNode
    assert scene.GetFirstNodeByClass("vtkMRMLMarkupsCurveNode") is not curve
    assert SectionInputs.preselectedVolume(scene) is volume
    assert SectionInputs.preselectedCurve(scene) is curve
    assert SectionInputs.preselectableVolumes(scene) == [volume]
    assert SectionInputs.preselectableCurves(scene) == [curve]


def test_every_output_of_a_section_is_a_module_node(a_scene_with_the_module_outputs_first):
    scene, volume, curve, labelmap, (ruled, freeform) = a_scene_with_the_module_outputs_first
    ids = SectionInputs.moduleNodeIds(scene)
    outputs = [ruled.outputs.flattenedVolumeNode, ruled.outputs.mappingVolumeNode,
               freeform.outputs.flattenedVolumeNode, freeform.outputs.mappingVolumeNode,
               freeform.outputs.gridOverlayVolumeNode, freeform.outputs.distortionVolumeNode,
               freeform.outputs.distortionVolumeNode.GetNodeReference(WidgetSupport.DISTORTION_OVERLAY_REFERENCE_ROLE)]
    assert all(node is not None and node.GetID() in ids for node in outputs)
    assert not {volume.GetID(), curve.GetID(), labelmap.GetID()} & ids


def test_outputs_referenced_by_the_module_parameter_node_are_module_nodes(a_scene, a_phantom_volume_node):
    model = addNode(a_scene, "vtkMRMLModelNode", "surface")
    parameterNode = a_scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode")
    parameterNode.SetAttribute("ModuleName", SectionInputs.MODULE_NAME)
    parameterNode.SetNodeReferenceID("outputFlattenedVolume", a_phantom_volume_node.GetID())
    parameterNode.SetNodeReferenceID("outputSurfaceModel", model.GetID())
    assert {a_phantom_volume_node.GetID(), model.GetID()} <= SectionInputs.moduleNodeIds(a_scene)
    assert SectionInputs.preselectedVolume(a_scene) is None
    other = a_scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode")  # another module's: its references are not ours
    other.SetAttribute("ModuleName", "Other")
    second = addNode(a_scene, "vtkMRMLScalarVolumeNode", "second")
    other.SetNodeReferenceID("outputVolume", second.GetID())
    assert SectionInputs.preselectedVolume(a_scene) is second


def test_nothing_to_preselect_in_an_empty_scene(a_scene):
    assert SectionInputs.preselectedVolume(a_scene) is None and SectionInputs.preselectedCurve(a_scene) is None


# --- What a section is computed from -------------------------------------------------------


def test_the_signature_changes_with_a_moved_point_a_normal_a_transform_or_new_voxels_not_with_the_display(
        a_scene, a_phantom_volume_node, an_aorta_curve_node):
    plane = a_scene.AddNewNodeByClass("vtkMRMLMarkupsPlaneNode")
    plane.SetOrigin(0.0, 0.0, 0.0)
    plane.SetNormal(0.0, 0.0, 1.0)
    sliceNode = a_scene.AddNewNodeByClass("vtkMRMLSliceNode")
    nodes = [a_phantom_volume_node, an_aorta_curve_node, plane, sliceNode]
    key = (("stepMm", 1.0),)

    def signature():
        return SectionInputs.inputSignature(key, nodes)

    first = signature()
    assert signature() == first
    an_aorta_curve_node.CreateDefaultDisplayNodes()
    an_aorta_curve_node.GetDisplayNode().SetSelectedColor(0.1, 0.9, 0.2)
    a_phantom_volume_node.CreateDefaultDisplayNodes()
    a_phantom_volume_node.GetDisplayNode().SetWindow(123.0)
    assert signature() == first  # display settings are no input
    assert SectionInputs.inputSignature((("stepMm", 2.0),), nodes) != first

    position = np.array(an_aorta_curve_node.GetNthControlPointPosition(2))
    an_aorta_curve_node.SetNthControlPointPosition(2, *(position + [0.0, 3.0, 0.0]))
    moved = signature()
    assert moved != first
    an_aorta_curve_node.SetNthControlPointPosition(2, *position)
    assert signature() == first  # back where it was: the same section

    transform = a_scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")
    matrix = vtk.vtkMatrix4x4()
    matrix.SetElement(0, 3, 5.0)
    transform.SetMatrixTransformToParent(matrix)
    an_aorta_curve_node.SetAndObserveTransformNodeID(transform.GetID())
    assert signature() != first
    an_aorta_curve_node.SetAndObserveTransformNodeID(None)
    assert signature() == first

    plane.SetNormal(0.0, 1.0, 0.0)
    assert signature() != first
    plane.SetNormal(0.0, 0.0, 1.0)
    plane.SetOrigin(10.0, 20.0, 30.0)  # a free-form flattening takes the plane's normal only
    sliceNode.SetSliceOffset(25.0)  # and the slice view's normal: scrolling it changes nothing
    assert signature() == first
    sliceNode.SetOrientationToSagittal()
    assert signature() != first
    sliceNode.SetOrientationToAxial()
    assert signature() == first
    beforeVoxels = signature()
    array = slicer.util.arrayFromVolume(a_phantom_volume_node)
    array[0, 0, 0] += 100
    slicer.util.arrayFromVolumeModified(a_phantom_volume_node)
    assert signature() != beforeVoxels


def test_an_undefined_control_point_leaves_the_signature_and_a_removed_node_changes_it(a_scene, an_aorta_curve_node):
    first = SectionInputs.inputSignature((), [an_aorta_curve_node])
    an_aorta_curve_node.AddControlPoint(vtk.vtkVector3d(1.0, 2.0, 3.0))
    assert SectionInputs.inputSignature((), [an_aorta_curve_node]) != first
    an_aorta_curve_node.UnsetNthControlPointPosition(an_aorta_curve_node.GetNumberOfControlPoints() - 1)
    assert SectionInputs.inputSignature((), [an_aorta_curve_node]) == first  # not placed: not an input
    assert SectionInputs.inputSignature((), [None]) != first
