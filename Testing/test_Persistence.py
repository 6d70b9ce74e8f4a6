"""Scene round trip with slicer-core: inputs, a parameter node and outputs saved, loaded into a new
scene, and the section recomputed from what was loaded gives the same outputs."""

import json

import numpy as np
import pytest
import slicer

from conftest import nodeCount
from CurvedSectionsLib.Demo import saveScene
from CurvedSectionsLib.Logic import PARAMETERS_ATTRIBUTE, SectionOutputs
from CurvedSectionsLib.MrmlAdapters import (MAPPING_REFERENCE_ROLE, addCurve, addVolumeFromArray, createScene,
                                            ijkToRasMatrix)
from sectionKinds import computeSection

MODULE_NAME = "CurvedSections"
OUTPUT_ROLES = {"outputFlattenedVolume": "flattenedVolumeNode", "outputSurfaceModel": "surfaceModelNode"}
TOLERANCE = {"nearest": 0.0, "linear": 1e-6}  # identical bits for nearest


def addParameterNode(scene, volume, curve, parameters, outputs):
    """A parameter node as the module's parameterNodeWrapper keeps it: values as text, nodes as references."""
    node = scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode", MODULE_NAME)
    node.SetAttribute("ModuleName", MODULE_NAME)
    for name, value in parameters.items():
        node.SetParameter(name, repr(value) if isinstance(value, float) else str(value))
    node.SetNodeReferenceID("inputVolume", volume.GetID())
    node.SetNodeReferenceID("inputCurve", curve.GetID())
    for role, field in OUTPUT_ROLES.items():
        node.SetNodeReferenceID(role, getattr(outputs, field).GetID())
    return node


def loadScene(path):
    scene = createScene()
    scene.SetURL(str(path))
    messages = slicer.vtkMRMLMessageCollection()
    assert scene.Connect(messages) == 1, [messages.GetNthMessageText(i) for i in range(messages.GetNumberOfMessages())]
    return scene


def moduleParameterNode(scene):
    nodes = scene.GetNodesByClass("vtkMRMLScriptedModuleNode")
    found = [nodes.GetItemAsObject(i) for i in range(nodes.GetNumberOfItems())
             if nodes.GetItemAsObject(i).GetAttribute("ModuleName") == MODULE_NAME]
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
    parameters = {"rotationDeg": 17.3, "halfWidthMm": 20.0, "stepMm": 1.3, "interpolation": interpolation}
    original = computeSection(section_kind, scene, volume, [curve], **parameters)
    addParameterNode(scene, volume, curve, parameters, original.outputs)
    path = saveScene(scene, str(tmp_path), "scene.mrml")

    loaded = loadScene(path)
    parameterNode = moduleParameterNode(loaded)
    loadedVolume = parameterNode.GetNodeReference("inputVolume")
    loadedCurve = parameterNode.GetNodeReference("inputCurve")
    flattened = parameterNode.GetNodeReference("outputFlattenedVolume")
    surface = parameterNode.GetNodeReference("outputSurfaceModel")
    mapping = flattened.GetNodeReference(MAPPING_REFERENCE_ROLE)
    assert None not in (loadedVolume, loadedCurve, flattened, surface, mapping)
    assert mapping.GetName() == original.outputs.mappingVolumeNode.GetName()

    # Inputs and outputs come back bit for bit (the curve's control points to the last bit).
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(loadedVolume), a_small_phantom.array_KJI)
    np.testing.assert_array_equal(ijkToRasMatrix(loadedVolume), ijkToRasMatrix(volume))
    # Slicer writes markups coordinates with 16 significant digits: the last bit may change.
    np.testing.assert_allclose(controlPoints(loadedCurve), controlPoints(curve), rtol=4e-16, atol=0)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], original.image)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(mapping)[0], original.mapping_RAS)  # NaN as NaN
    np.testing.assert_array_equal(ijkToRasMatrix(flattened), ijkToRasMatrix(original.outputs.flattenedVolumeNode))
    np.testing.assert_array_equal(slicer.util.arrayFromModelPointData(surface, "Intensity"),
                                  original.image.reshape(-1))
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
    recomputed = computeSection(section_kind, loaded, loadedVolume, [loadedCurve], **loadedParameters,
                                outputs=SectionOutputs(flattenedVolumeNode=flattened, mappingVolumeNode=mapping,
                                                       surfaceModelNode=surface))
    assert nodeCount(loaded) == count
    assert recomputed.outputs.flattenedVolumeNode is flattened and recomputed.outputs.mappingVolumeNode is mapping
    assert recomputed.image.shape == original.image.shape
    if interpolation == "nearest":
        np.testing.assert_array_equal(recomputed.image, original.image)
    else:
        np.testing.assert_allclose(recomputed.image, original.image, rtol=0, atol=TOLERANCE[interpolation])
    np.testing.assert_array_equal(recomputed.mapping_RAS, original.mapping_RAS)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], recomputed.image)
    assert flattened.GetAttribute(PARAMETERS_ATTRIBUTE) == savedParameters
