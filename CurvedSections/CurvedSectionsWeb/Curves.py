"""The curve list of the web controller (SectionController's part): curves added, selected, reordered, deleted
(and the last deletion undone), and points placed by clicking on the slice views.

A mixin: SectionController holds the state it uses (scene, curveNodes, activeCurveNode, requestUpdate, ...).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import slicer

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.views import WidgetSupport

# Colours of the curves, in the order they are made (RGB 0..1).
CURVE_COLORS = ((1.0, 0.55, 0.0), (0.15, 0.8, 1.0), (1.0, 0.3, 0.65), (0.55, 1.0, 0.2), (1.0, 0.9, 0.2),
                (0.7, 0.5, 1.0))
CURVE_TUBE_DIAMETER_MM = 1.5


@dataclasses.dataclass
class DeletedCurve:
    """What undoing a deletion puts back: the curve as it was, at its place in the list."""
    name: str
    index: int
    points_RAS: np.ndarray
    color: tuple
    wasActive: bool


class CurveListMixin:
    """The curve list and point placement of SectionController."""

    # --- Curves --------------------------------------------------------------------------

    def addCurve(self, points_RAS=None, name: str | None = None):
        """A new, empty (or given) boundary curve at the end of the list; it becomes the active one."""
        self._curveCount += 1
        curveNode = mrml.addNode(self.scene, "vtkMRMLMarkupsCurveNode", name or f"Curve {self._curveCount}")
        if points_RAS is not None:
            for point in np.asarray(points_RAS, dtype=float).reshape(-1, 3):
                curveNode.AddControlPoint(*point)
        curveNode.CreateDefaultDisplayNodes()
        color = CURVE_COLORS[(self._curveCount - 1) % len(CURVE_COLORS)]
        displayNode = curveNode.GetDisplayNode()
        displayNode.SetSelectedColor(*color)
        displayNode.SetColor(*color)
        WidgetSupport.showCurveAsTube(curveNode, CURVE_TUBE_DIAMETER_MM)
        self._restrictToPatientViews(curveNode)
        events = (slicer.vtkMRMLMarkupsNode.PointAddedEvent, slicer.vtkMRMLMarkupsNode.PointRemovedEvent,
                  slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointPositionDefinedEvent,
                  slicer.vtkMRMLMarkupsNode.PointPositionUndefinedEvent)
        self._observations[curveNode.GetID()] = [curveNode.AddObserver(event, self._onCurveChanged)
                                                 for event in events] + [
            curveNode.AddObserver(slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent, self._onDragStarted),
            curveNode.AddObserver(slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent, self._onDragEnded)]
        self.curveNodes.append(curveNode)
        self.activeCurveNode = curveNode
        self.requestUpdate()
        return curveNode

    def curveNode(self, curveId: str):
        for node in self.curveNodes:
            if node.GetID() == curveId:
                return node
        raise CurvedSectionsError(f"no curve {curveId!r} in the list")

    def selectCurve(self, curveId: str) -> None:
        node = self.curveNode(curveId)
        if node is self.activeCurveNode:
            return
        placing = self.isPlacing()
        self.activeCurveNode = node
        if placing:
            self.startPlacing()
        self.requestUpdate()  # a ruled section follows the active curve

    def deleteCurve(self, curveId: str) -> None:
        """Removes the curve from the list and the scene; undoDeleteCurve() puts the last one deleted back."""
        node = self.curveNode(curveId)
        defined = [k for k in range(node.GetNumberOfControlPoints())
                   if node.GetNthControlPointPositionStatus(k) == slicer.vtkMRMLMarkupsNode.PositionDefined]
        self.deletedCurve = DeletedCurve(node.GetName(), self.curveNodes.index(node),
                                         np.array([node.GetNthControlPointPositionWorld(k) for k in defined]),
                                         tuple(node.GetDisplayNode().GetSelectedColor()) if node.GetDisplayNode()
                                         else CURVE_COLORS[0], node is self.activeCurveNode)
        if node is self.activeCurveNode and self.isPlacing():
            self.stopPlacing()
        for tag in self._observations.pop(curveId, []):
            node.RemoveObserver(tag)
        self.autoUpdatePolicy.dragEnded(curveId)
        index = self.curveNodes.index(node)
        self.curveNodes.remove(node)
        if node is self.activeCurveNode:
            self.activeCurveNode = self.curveNodes[min(index, len(self.curveNodes) - 1)] if self.curveNodes else None
        self.scene.RemoveNode(node)
        self.requestUpdate()

    def undoDeleteCurve(self):
        """The last deleted curve back at its place in the list, with its name, points and colour; returns it."""
        deleted = getattr(self, "deletedCurve", None)
        if deleted is None:
            raise CurvedSectionsError("there is no deleted curve to restore")
        self.deletedCurve = None
        active = self.activeCurveNode
        self._curveCount -= 1  # addCurve counts it again: the next new curve's name stays as it was
        node = self.addCurve(deleted.points_RAS if len(deleted.points_RAS) else None, deleted.name)
        node.SetName(deleted.name)  # the scene made the name unique against the one it had seen
        node.GetDisplayNode().SetSelectedColor(*deleted.color)
        node.GetDisplayNode().SetColor(*deleted.color)
        self.curveNodes.insert(deleted.index, self.curveNodes.pop())
        self.activeCurveNode = node if deleted.wasActive or active is None else active
        self.requestUpdate()
        return node

    def moveCurve(self, curveId: str, offset: int) -> None:
        """Moves a curve up (offset -1) or down (+1) the list: the order of a free-form surface's curves."""
        node = self.curveNode(curveId)
        index = self.curveNodes.index(node)
        target = min(max(index + int(offset), 0), len(self.curveNodes) - 1)
        if target == index:
            return
        self.curveNodes.insert(target, self.curveNodes.pop(index))
        self.requestUpdate()

    def _onCurveChanged(self, caller, event) -> None:
        self.requestUpdate()

    def _onDragStarted(self, caller, event) -> None:
        self.autoUpdatePolicy.dragStarted(caller.GetID())

    def _onDragEnded(self, caller, event) -> None:
        if self.autoUpdatePolicy.dragEnded(caller.GetID()):
            self._startTimer()  # at full quality

    @property
    def dragging(self) -> bool:
        return self.autoUpdatePolicy.dragging

    # --- Placing points ------------------------------------------------------------------

    def _interactionNode(self):
        return self.scene.GetNodeByID("vtkMRMLInteractionNodeSingleton")

    def startPlacing(self, curveId: str | None = None) -> None:
        """Clicks on the slice views add control points to the active (or given) curve until stopPlacing."""
        if curveId is not None:
            self.activeCurveNode = self.curveNode(curveId)
        if self.activeCurveNode is None:
            self.addCurve()
        selectionNode = self.scene.GetNodeByID("vtkMRMLSelectionNodeSingleton")
        interactionNode = self._interactionNode()
        if selectionNode is None or interactionNode is None:
            raise CurvedSectionsError("the scene has no selection or interaction node: cannot place points")
        selectionNode.SetReferenceActivePlaceNodeClassName("vtkMRMLMarkupsCurveNode")
        selectionNode.SetActivePlaceNodeID(self.activeCurveNode.GetID())
        interactionNode.SetPlaceModePersistence(1)
        interactionNode.SetCurrentInteractionMode(slicer.vtkMRMLInteractionNode.Place)
        self._notify()

    def stopPlacing(self) -> None:
        interactionNode = self._interactionNode()
        if interactionNode is not None:
            # a left drag sets the window/level (Slicer's widget); control points are still dragged
            interactionNode.SetCurrentInteractionMode(slicer.vtkMRMLInteractionNode.AdjustWindowLevel)
        self._notify()

    def isPlacing(self) -> bool:
        interactionNode = self._interactionNode()
        return interactionNode is not None and \
            interactionNode.GetCurrentInteractionMode() == slicer.vtkMRMLInteractionNode.Place
