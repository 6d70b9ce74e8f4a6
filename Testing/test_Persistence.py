"""Scene round trip with slicer-core: inputs, a parameter node and outputs saved, loaded into a new
scene, and the section recomputed from what was loaded gives the same outputs."""

import json

import numpy as np
import pytest
import slicer

from conftest import nodeCount
from CurvedSectionsLib.cli.Demo import saveScene
from CurvedSectionsLib.Logic import (DISTORTION_REFERENCE_ROLE, GRID_REFERENCE_ROLE, PARAMETERS_ATTRIBUTE,
                                     SectionOutputs)
from CurvedSectionsLib.mrml.MrmlAdapters import (MAPPING_REFERENCE_ROLE, addCurve, addVolumeFromArray, createScene,
                                                 ijkToRasMatrix, nodesByClass)
from sectionKinds import assertSectionInvariants, boundaryCurves, computeSection

MODULE_NAME = "CurvedSections"
OUTPUT_ROLES = {"outputFlattenedVolume": "flattenedVolumeNode", "outputSurfaceModel": "surfaceModelNode"}
FREEFORM_OUTPUT_ROLES = {"outputGridOverlay": "gridOverlayVolumeNode", "outputDistortionMap": "distortionVolumeNode"}
TOLERANCE = {"nearest": 0.0, "linear": 1e-6}  # identical bits for nearest
# Parameters of each kind besides the step and the interpolation (free-form: its curves make its width).
SECTION_PARAMETERS = {"ruled": {"rotationDeg": 17.3, "halfWidthMm": 20.0},
                      "freeform": {"referenceU": 0.37, "bandMm": 6.5, "gridSpacingMm": 7.5}}


def addParameterNode(scene, kind, volume, curves, parameters, outputs):
    """A parameter node as the module's parameterNodeWrapper keeps it: values as text, nodes as references
    (a list of nodes as name_len and name_0, name_1, ...)."""
    node = scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode", MODULE_NAME)
    node.SetAttribute("ModuleName", MODULE_NAME)
    node.SetParameter("sectionType", kind)
    for name, value in parameters.items():
        node.SetParameter(name, repr(value) if isinstance(value, float) else str(value))
    node.SetNodeReferenceID("inputVolume", volume.GetID())
    if kind == "ruled":
        node.SetNodeReferenceID("inputCurve", curves[0].GetID())
    else:
        node.SetParameter("inputCurves_len", str(len(curves)))
        for index, curve in enumerate(curves):
            node.SetNodeReferenceID(f"inputCurves_{index}", curve.GetID())
    for role, field in {**OUTPUT_ROLES, **(FREEFORM_OUTPUT_ROLES if kind == "freeform" else {})}.items():
        node.SetNodeReferenceID(role, getattr(outputs, field).GetID())
    return node


def inputCurves(parameterNode):
    if parameterNode.GetParameter("sectionType") == "ruled":
        return [parameterNode.GetNodeReference("inputCurve")]
    return [parameterNode.GetNodeReference(f"inputCurves_{index}")
            for index in range(int(parameterNode.GetParameter("inputCurves_len")))]


def loadScene(path):
    scene = createScene()
    scene.SetURL(str(path))
    messages = slicer.vtkMRMLMessageCollection()
    assert scene.Connect(messages) == 1, [messages.GetNthMessageText(i) for i in range(messages.GetNumberOfMessages())]
    return scene


def moduleParameterNode(scene):
    found = [node for node in nodesByClass(scene, "vtkMRMLScriptedModuleNode")
             if node.GetAttribute("ModuleName") == MODULE_NAME]
    assert len(found) == 1
    return found[0]


def controlPoints(curve):
    return np.array([curve.GetNthControlPointPosition(i) for i in range(curve.GetNumberOfControlPoints())])


@pytest.mark.parametrize("interpolation", TOLERANCE)
def test_a_saved_scene_loads_into_a_new_scene_and_recomputes_identical_outputs(
        interpolation, section_kind, a_small_phantom, tmp_path):
    scene = createScene()
    ijkToRas = a_small_phantom.ijkToRas.copy()
    ijkToRas[:3, 3] += [0.123456789, -0.987654321, 0.5]  # origins and points that decimal text cannot hold
    volume = addVolumeFromArray(scene, a_small_phantom.array_KJI, ijkToRas, "Phantom")
    curve = addCurve(scene, a_small_phantom.aortaControlPoints_RAS + np.pi / 10, "Aorta")
    curves = boundaryCurves(section_kind, scene, [curve], halfWidthMm=20.0, rotationDeg=17.3)
    parameters = {**SECTION_PARAMETERS[section_kind], "stepMm": 1.3, "interpolation": interpolation}
    original = computeSection(section_kind, scene, volume, curves, **parameters)
    addParameterNode(scene, section_kind, volume, curves, parameters, original.outputs)
    path = saveScene(scene, str(tmp_path), "scene.mrml")

    loaded = loadScene(path)
    parameterNode = moduleParameterNode(loaded)
    loadedVolume = parameterNode.GetNodeReference("inputVolume")
    loadedCurves = inputCurves(parameterNode)
    flattened = parameterNode.GetNodeReference("outputFlattenedVolume")
    surface = parameterNode.GetNodeReference("outputSurfaceModel")
    mapping = flattened.GetNodeReference(MAPPING_REFERENCE_ROLE)
    assert None not in (loadedVolume, *loadedCurves, flattened, surface, mapping) and len(loadedCurves) == len(curves)
    assert mapping.GetName() == original.outputs.mappingVolumeNode.GetName()
    freeformOutputs = {}  # free-form: the grid overlay and the distortion map, referenced from the flattened volume
    if section_kind == "freeform":
        freeformOutputs = {field: parameterNode.GetNodeReference(role) for role, field in FREEFORM_OUTPUT_ROLES.items()}
        assert freeformOutputs["gridOverlayVolumeNode"] is flattened.GetNodeReference(GRID_REFERENCE_ROLE)
        assert freeformOutputs["distortionVolumeNode"] is flattened.GetNodeReference(DISTORTION_REFERENCE_ROLE)
        assert freeformOutputs["gridOverlayVolumeNode"].IsA("vtkMRMLLabelMapVolumeNode")

    # Inputs and outputs come back bit for bit (the curve's control points to the last bit).
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(loadedVolume), a_small_phantom.array_KJI)
    np.testing.assert_array_equal(ijkToRasMatrix(loadedVolume), ijkToRasMatrix(volume))
    # Slicer writes markups coordinates with 16 significant digits: the last bit may change.
    for loadedCurve, curve in zip(loadedCurves, curves):
        np.testing.assert_allclose(controlPoints(loadedCurve), controlPoints(curve), rtol=4e-16, atol=0)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], original.image)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(mapping)[0], original.mapping_RAS)  # NaN as NaN
    # Slicer's volume reader inverts the geometry matrix twice: an origin such as -186 x 1.3 mm may come back
    # a few units in the last place off (the recomputation below sets it again).
    np.testing.assert_allclose(ijkToRasMatrix(flattened), ijkToRasMatrix(original.outputs.flattenedVolumeNode),
                               rtol=0, atol=1e-12)
    texture = original.image if section_kind == "ruled" else original.texture  # free-form: the mesh's own samples
    np.testing.assert_array_equal(slicer.util.arrayFromModelPointData(surface, "Intensity"), texture.reshape(-1))
    if section_kind == "freeform":
        np.testing.assert_array_equal(slicer.util.arrayFromVolume(freeformOutputs["gridOverlayVolumeNode"])[0],
                                      original.gridLabels)
        np.testing.assert_array_equal(slicer.util.arrayFromVolume(freeformOutputs["distortionVolumeNode"])[0],
                                      original.distortion.astype(np.float32))  # NaN off the surface
    np.testing.assert_allclose(slicer.util.arrayFromModelPoints(surface),
                               slicer.util.arrayFromModelPoints(original.outputs.surfaceModelNode), atol=1e-4)
    savedParameters = original.outputs.flattenedVolumeNode.GetAttribute(PARAMETERS_ATTRIBUTE)
    assert flattened.GetAttribute(PARAMETERS_ATTRIBUTE) == savedParameters
    assert parameters.items() <= json.loads(savedParameters).items()

    # Recomputed from the loaded parameter node into the loaded outputs: the same section, no new node.
    loadedParameters = {name: parameterNode.GetParameter(name) for name in parameters}
    loadedParameters = {name: value if name == "interpolation" else float(value)
                        for name, value in loadedParameters.items()}
    assert loadedParameters == parameters
    count = nodeCount(loaded)
    recomputed = computeSection(section_kind, loaded, loadedVolume, loadedCurves, **loadedParameters,
                                outputs=SectionOutputs(flattenedVolumeNode=flattened, mappingVolumeNode=mapping,
                                                       surfaceModelNode=surface, **freeformOutputs))
    assert nodeCount(loaded) == count
    assertSectionInvariants(recomputed, loadedVolume)
    assert recomputed.outputs.flattenedVolumeNode is flattened and recomputed.outputs.mappingVolumeNode is mapping
    assert recomputed.image.shape == original.image.shape
    if interpolation == "nearest":
        np.testing.assert_array_equal(recomputed.image, original.image)
    else:
        np.testing.assert_allclose(recomputed.image, original.image, rtol=0, atol=TOLERANCE[interpolation])
    np.testing.assert_array_equal(recomputed.mapping_RAS, original.mapping_RAS)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], recomputed.image)
    np.testing.assert_array_equal(ijkToRasMatrix(flattened), ijkToRasMatrix(original.outputs.flattenedVolumeNode))
    assert flattened.GetAttribute(PARAMETERS_ATTRIBUTE) == savedParameters
    if section_kind == "freeform":
        # The grid and the distortion depend on the curves alone: identical bits whatever the interpolation.
        np.testing.assert_array_equal(recomputed.gridLabels, original.gridLabels)
        np.testing.assert_array_equal(recomputed.distortion, original.distortion)
        np.testing.assert_allclose(recomputed.texture, original.texture, rtol=0, atol=TOLERANCE[interpolation])
        for field, node in freeformOutputs.items():
            assert getattr(recomputed.outputs, field) is node
        np.testing.assert_array_equal(slicer.util.arrayFromVolume(freeformOutputs["gridOverlayVolumeNode"])[0],
                                      recomputed.gridLabels)
        np.testing.assert_array_equal(slicer.util.arrayFromVolume(freeformOutputs["distortionVolumeNode"])[0],
                                      recomputed.distortion.astype(np.float32))
