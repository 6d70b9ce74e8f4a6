"""The section's inputs as a front end finds them in the scene, with MRML nodes only (no qt, no slicer.app).

- Which nodes may be preselected as inputs. The module's own nodes never are: outputs carry the module's
  attributes ("CurvedSections." names: the flattened volume, the distortion map and its overlay, markups
  marked by markAsModuleNode such as measurements placed on view F and their patient copies) or are
  referenced under the module's roles ("CurvedSections" names: the mapping, the grid overlay) or by the
  module's parameter node as outputs; markups shown in view F only live in the flattened frame. Closed
  curves are no section curves, label maps no volume to cut. vtkMRMLScene.GetFirstNodeByClass would take
  any of them (it includes subclasses and knows nothing of roles).
- A signature of what a section is computed from: its parameter values and the state of its input nodes
  (the curves' control points in world coordinates, a plane's or slice view's geometry, the volume's voxels
  and geometry). A panel shown again compares it with the one of its last section: edits made while it
  was hidden (points moved in the Markups module) recompute then.
"""

from __future__ import annotations

import numpy as np
import vtk

from CurvedSectionsLib.mrml.MrmlAdapters import nodesByClass
from CurvedSectionsLib.views.WidgetSupport import FLATTENED_VIEW_NAME, sliceNodeByName

MODULE_ATTRIBUTE_PREFIX = "CurvedSections."
MODULE_ROLE_PREFIX = "CurvedSections"
MODULE_NAME = "CurvedSections"
# Marks a node the module made that carries no other attribute of the module: its role, e.g. a measurement.
ROLE_ATTRIBUTE = "CurvedSections.Role"
MEASUREMENT_ROLE = "measurement"
PATIENT_MEASUREMENT_ROLE = "patientMeasurement"
# Classes preselected as the volume to cut (exactly: not label maps, tensors or other subclasses).
PRESELECTED_VOLUME_CLASSES = ("vtkMRMLScalarVolumeNode", "vtkMRMLVectorVolumeNode")
# Control point positions are compared to this many decimals (mm) in a signature.
SIGNATURE_DECIMALS = 6


def markAsModuleNode(node, role: str) -> None:
    """Marks a node the module made or uses in the flattened frame, so that it is never preselected."""
    if node is not None and node.GetAttribute(ROLE_ATTRIBUTE) != role:
        node.SetAttribute(ROLE_ATTRIBUTE, role)


def hasModuleAttribute(node) -> bool:
    return any(name.startswith(MODULE_ATTRIBUTE_PREFIX) for name in (node.GetAttributeNames() or ()))


def moduleNodeIds(scene) -> set:
    """IDs of the nodes the module made or references as its own: those with its attributes, those referenced
    under its roles, and the outputs its parameter nodes reference."""
    ids = set()
    for node in nodesByClass(scene, "vtkMRMLNode"):
        if hasModuleAttribute(node):
            ids.add(node.GetID())
        moduleParameterNode = node.IsA("vtkMRMLScriptedModuleNode") and node.GetAttribute("ModuleName") == MODULE_NAME
        for role in _referenceRoles(node):
            if role.startswith(MODULE_ROLE_PREFIX) or (moduleParameterNode and role.startswith("output")):
                ids.update(node.GetNthNodeReferenceID(role, index)
                           for index in range(node.GetNumberOfNodeReferences(role)))
    ids.discard(None)
    return ids


def _referenceRoles(node) -> list:
    roles = []
    node.GetNodeReferenceRoles(roles)
    return roles


def _shownOnlyIn(node, viewNodeId) -> bool:
    displayNodes = [node.GetNthDisplayNode(index) for index in range(node.GetNumberOfDisplayNodes())]
    displayNodes = [displayNode for displayNode in displayNodes if displayNode is not None]
    return bool(displayNodes) and all(list(displayNode.GetViewNodeIDs()) == [viewNodeId]
                                      for displayNode in displayNodes)


def preselectableVolumes(scene) -> list:
    """The volumes a front end may preselect as the volume to cut, in scene order."""
    excluded = moduleNodeIds(scene)
    return [node for node in nodesByClass(scene, "vtkMRMLScalarVolumeNode")
            if node.GetClassName() in PRESELECTED_VOLUME_CLASSES and node.GetID() not in excluded]


def preselectableCurves(scene) -> list:
    """The curves a front end may preselect as a section curve, in scene order: open curves that are not the
    module's own and not shown in view F only (markups placed on F are in the flattened frame)."""
    excluded = moduleNodeIds(scene)
    flattenedView = sliceNodeByName(scene, FLATTENED_VIEW_NAME)
    flattenedViewId = flattenedView.GetID() if flattenedView is not None else None
    return [node for node in nodesByClass(scene, "vtkMRMLMarkupsCurveNode")
            if not node.IsA("vtkMRMLMarkupsClosedCurveNode") and node.GetID() not in excluded
            and not (flattenedViewId and _shownOnlyIn(node, flattenedViewId))]


def preselectedVolume(scene):
    """The first volume preselectableVolumes gives, or None."""
    volumes = preselectableVolumes(scene)
    return volumes[0] if volumes else None


def preselectedCurve(scene):
    """The first curve preselectableCurves gives, or None."""
    curves = preselectableCurves(scene)
    return curves[0] if curves else None


# --- What a section is computed from -------------------------------------------------------


def _matrixTuple(matrix, columns=range(4)) -> tuple:
    return tuple(round(float(matrix.GetElement(row, column)), SIGNATURE_DECIMALS)
                 for row in range(4) for column in columns)


def _transformState(node) -> tuple:
    transform = node.GetParentTransformNode() if hasattr(node, "GetParentTransformNode") else None
    return (transform.GetID(), transform.GetMTime()) if transform is not None else ()


def nodeState(node) -> tuple:
    """What a section takes from an input node: a curve's defined control points in world coordinates, the
    normal of a markups plane or of a slice view (a free-form flattening takes nothing else from them: moving
    the plane or scrolling the view changes no section), a volume's voxels (their modification time), geometry
    and parent transform. Display settings are not part of it."""
    if node is None:
        return (None,)
    if node.IsA("vtkMRMLMarkupsNode") and not node.IsA("vtkMRMLMarkupsPlaneNode"):
        points = [tuple(np.round(node.GetNthControlPointPositionWorld(index), SIGNATURE_DECIMALS))
                  for index in range(node.GetNumberOfControlPoints()) if node.GetNthControlPointPositionStatus(index)
                  == node.PositionDefined]
        return (node.GetID(), tuple(points))
    if node.IsA("vtkMRMLMarkupsPlaneNode"):
        normal = [0.0, 0.0, 0.0]
        node.GetNormalWorld(normal)
        return (node.GetID(), node.GetIsPlaneValid(), tuple(np.round(normal, SIGNATURE_DECIMALS)))
    if node.IsA("vtkMRMLSliceNode"):
        return (node.GetID(), _matrixTuple(node.GetSliceToRAS(), columns=[2]))
    if node.IsA("vtkMRMLVolumeNode"):
        ijkToRas = vtk.vtkMatrix4x4()
        node.GetIJKToRASMatrix(ijkToRas)
        imageData = node.GetImageData()
        return (node.GetID(), imageData.GetMTime() if imageData is not None else None, _matrixTuple(ijkToRas),
                _transformState(node))
    return (node.GetID(), node.GetMTime())


def inputSignature(parameterKey, inputNodes) -> tuple:
    """The signature of a section: its parameter values (a front end's compute key) and its input nodes'
    states. Two equal signatures give the same section."""
    return (parameterKey, tuple(nodeState(node) for node in inputNodes))
