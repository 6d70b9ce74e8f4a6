"""Slicer scene bundles (.mrb): a section's inputs and outputs with a CurvedSections parameter node.

A bundle is a zip of a .mrml scene and its data files, as Slicer's File > Save writes it; MRML's
vtkMRMLScene.WriteToMRB and ReadFromMRB write and read it. The parameter node is the module's: a
vtkMRMLScriptedModuleNode with the attribute ModuleName=CurvedSections and the singleton tag Slicer's
module logic looks for, holding the parameters the way slicer.parameterNodeWrapper serializes them
(numbers with str(), booleans True/False, enums by name, nodes as references under the parameter's
name, lists of nodes as name_len and name_0, name_1, ...), under the field names of
CurvedSectionsParameterNode; the few the module has no field for (EXTRA_PARAMETERS) under their own.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile

import slicer
import vtk

from CurvedSectionsLib.Errors import CurvedSectionsError

MODULE_NAME = "CurvedSections"

# Output nodes of a section under the parameter names of CurvedSectionsParameterNode. The mapping volume
# is reached from the flattened volume (its CurvedSectionsMapping reference), as in the module.
_OUTPUT_PARAMETERS = {
    "surfaceModelNode": "outputSurfaceModel",
    "flattenedVolumeNode": "outputFlattenedVolume",
    "gridOverlayVolumeNode": "outputGridOverlay",
    "distortionVolumeNode": "outputDistortionMap",
}
# Section parameters that CurvedSectionsParameterNode has no field for: written under their own names.
EXTRA_PARAMETERS = ("planeNormal_RAS", "bandMm", "includeCurvesModel")


def serializedParameter(value) -> str:
    """A parameter value as slicer.parameterNodeWrapper writes it (vectors as comma-separated numbers)."""
    if isinstance(value, bool):
        return "True" if value else "False"
    if value is None:
        return ""
    if isinstance(value, (list, tuple)):
        return ",".join(str(float(item)) for item in value)
    return str(value)


def _setNodeParameter(parameterNode, name: str, node) -> None:
    """As the wrapper's NodeSerializer: an empty parameter and a reference under the same name."""
    parameterNode.SetParameter(name, "")
    parameterNode.SetNodeReferenceID(name, node.GetID() if node is not None else None)


def _setNodeListParameter(parameterNode, name: str, nodes) -> None:
    """As the wrapper's ListSerializer of nodes: name_len, then name_0, name_1, ..."""
    parameterNode.SetParameter(f"{name}_len", str(len(nodes)))
    for index, node in enumerate(nodes):
        _setNodeParameter(parameterNode, f"{name}_{index}", node)


def _addPlaneNode(scene, normal_RAS, curveNodes):
    """A markups plane with the given normal, through the middle of the curves' control points."""
    import numpy as np

    from CurvedSectionsLib.mrml import MrmlAdapters as mrml

    points = np.concatenate([mrml.controlPoints_World(node) for node in curveNodes])
    planeNode = mrml.addNode(scene, "vtkMRMLMarkupsPlaneNode", "CurvedSections plane orientation")
    planeNode.SetCenterWorld(*points.mean(axis=0))
    planeNode.SetNormalWorld(*(np.asarray(normal_RAS, dtype=float) / np.linalg.norm(normal_RAS)))
    planeNode.CreateDefaultDisplayNodes()
    return planeNode


def addParameterNode(scene, result, volumeNode, curveNodes):
    """The module's parameter node for a computed section (ruled or free-form); returns it."""
    parameterNode = slicer.vtkMRMLScriptedModuleNode()
    parameterNode.SetName(MODULE_NAME)
    parameterNode.SetSingletonTag(MODULE_NAME)
    parameterNode.SetAttribute("ModuleName", MODULE_NAME)
    parameterNode = scene.AddNode(parameterNode)  # a singleton already in the scene is updated instead
    curveNodes = list(curveNodes)
    parameters = dataclasses.asdict(result.parameters)
    _setNodeParameter(parameterNode, "inputVolume", volumeNode)
    parameterNode.SetParameter("sectionType", result.sectionType)  # enums: their name
    if result.sectionType == "ruled":
        _setNodeParameter(parameterNode, "inputCurve", curveNodes[0])
    else:
        _setNodeListParameter(parameterNode, "inputCurves", curveNodes)
        normal = parameters.get("planeNormal_RAS")
        if normal is None:
            parameterNode.SetParameter("planeOrientation", "automatic")
        else:
            parameterNode.SetParameter("planeOrientation", "planeNode")
            _setNodeParameter(parameterNode, "planeNode", _addPlaneNode(scene, normal, curveNodes))
    for name, value in parameters.items():
        parameterNode.SetParameter(name, serializedParameter(value))
    for field, name in _OUTPUT_PARAMETERS.items():
        node = getattr(result.outputs, field, None)
        if node is not None:
            _setNodeParameter(parameterNode, name, node)
    return parameterNode


@contextlib.contextmanager
def _silentVtkOutputWindow():
    """MRML's zip archiver reports every file it adds through VTK's output window (on stdout)."""
    window = vtk.vtkOutputWindow.GetInstance()
    mode = window.GetDisplayMode()
    window.SetDisplayModeToNever()
    try:
        yield
    finally:
        window.SetDisplayMode(mode)


def writeSceneBundle(scene, path: str) -> None:
    """Writes every node of the scene that is saved with it, and its data, into the bundle path (.mrb).

    MRML writes the data into a temporary folder beside path and zips it. Afterwards the scene's storage
    nodes no longer name the files they were read from: write bundles of scenes made for the purpose.
    """
    path = os.path.abspath(os.fspath(path))  # MRML's archiver needs an absolute path
    if not path.lower().endswith(".mrb"):
        raise CurvedSectionsError(f"a scene bundle's name must end with .mrb: {path}")
    with _silentVtkOutputWindow():
        written = scene.WriteToMRB(path)
    if not written or not os.path.isfile(path):
        raise CurvedSectionsError(f"cannot write scene bundle {path}")


def readSceneBundle(scene, path: str) -> None:
    """Reads a scene bundle (.mrb) into scene, as Slicer does (added to what the scene holds)."""
    path = os.path.abspath(os.fspath(path))
    if not os.path.isfile(path):
        raise CurvedSectionsError(f"scene bundle not found: {path}")
    with tempfile.TemporaryDirectory(prefix="curved-sections-mrb-") as cacheFolder:
        # ReadFromMRB unpacks into the cache folder of the scene's data I/O manager.
        cacheManager = slicer.vtkCacheManager()
        cacheManager.SetRemoteCacheDirectory(cacheFolder)
        ioManager = slicer.vtkDataIOManager()
        ioManager.SetCacheManager(cacheManager)
        previousIoManager, previousCacheManager = scene.GetDataIOManager(), scene.GetCacheManager()
        scene.SetDataIOManager(ioManager)
        scene.SetCacheManager(cacheManager)
        try:
            with _silentVtkOutputWindow():
                read = scene.ReadFromMRB(path)
        finally:
            scene.SetDataIOManager(previousIoManager)
            scene.SetCacheManager(previousCacheManager)
    if not read:
        raise CurvedSectionsError(f"cannot read scene bundle {path}")
