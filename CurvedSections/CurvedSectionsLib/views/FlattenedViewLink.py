"""The link between the flattened view F and the patient views, with MRML and VTK only (no qt, no slicer.app),
so that it runs (and is tested) without the Slicer application.

- A click in F (a press and a release at most CLICK_TOLERANCE_PIXELS apart, in view-transform mode, not a
  click placing a markups point) is reported as the point of the flattened volume's frame under the mouse.
- A move of the crosshair that the module did not make itself is reported with the frame its point is in.
  Shift + move in a slice view puts the crosshair at the mouse's world point in that view's frame
  (vtkMRMLSliceIntersectionWidget::ProcessSetCrosshair), just after the view's interactor style set the
  cursor to that very view and point (vtkMRMLSliceViewInteractorStyle: SetCursorPositionXYZ on a mouse move).
  The frame is decided when the crosshair changes, from where the change came: from F when the crosshair
  is at F's cursor point (to within CROSSHAIR_MATCH_MM); from the patient's frame otherwise (another view,
  the 3D view, a script). Where the mouse is later, when the front end gets to it, does not matter. Set in a
  view of another frame (the straightened volume's views X and L), it is not reported.

The front end starts the link when its panel is shown and stops it when the panel is hidden: while another
module is shown, clicks in F no longer move the patient views.
"""

from __future__ import annotations

import contextlib

import numpy as np
import vtk

from CurvedSectionsLib.views.WidgetSupport import CLICK_TOLERANCE_PIXELS, displayToWorld

# The crosshair is taken as set in F when it is this close (mm) to the cursor point in F: both are the
# view's XY-to-RAS of the same display position.
CROSSHAIR_MATCH_MM = 1e-3
# Before the view's own interactor style (priority 0), which may abort the event.
INTERACTOR_OBSERVER_PRIORITY = 1.0


def crosshairSetInView(crosshairNode, sliceNode, toleranceMm: float = CROSSHAIR_MATCH_MM) -> bool:
    """Whether the crosshair's point is the cursor point of this slice view (the crosshair was set there)."""
    if crosshairNode is None or sliceNode is None:
        return False
    cursorSliceNode = crosshairNode.GetCursorPositionXYZ([0.0, 0.0, 0.0])
    if cursorSliceNode is None or cursorSliceNode.GetID() != sliceNode.GetID():
        return False
    cursor_RAS = [0.0, 0.0, 0.0]
    if not crosshairNode.GetCursorPositionRAS(cursor_RAS):
        return False
    return bool(np.linalg.norm(np.subtract(cursor_RAS, crosshairNode.GetCrosshairRAS())) <= toleranceMm)


class FlattenedViewLink:
    """Observes clicks in view F and the crosshair between start() and stop().

    onClick(point_World): a click in F, at that point of F (the flattened volume's frame).
    onCrosshairMoved(point, inFlattenedFrame): the crosshair moved to point, set in F (inFlattenedFrame: the
        point is in the flattened volume's frame) or elsewhere (a patient point).
    """

    def __init__(self, onClick, onCrosshairMoved):
        self._onClick = onClick
        self._onCrosshairMoved = onCrosshairMoved
        self._crosshairNode = None
        self._crosshairTag = None
        self._interactor = None
        self._interactorTags = []
        self._interactionNode = None
        self._sliceNode = None
        self._otherFrameSliceNodes = []
        self._pressPosition = None
        self._ownChanges = 0
        self._lastCrosshair_RAS = None
        self.active = False

    def start(self, crosshairNode, sliceNode=None, interactor=None, interactionNode=None,
              otherFrameSliceNodes=()) -> None:
        """Observes the crosshair, and the interactor of F (None while F is not shown). Called again when F's
        view appears or changes (a layout change): observes the new ones, once. otherFrameSliceNodes: slice views
        in a frame that is neither F's nor the patient's (views X and L of the straightened volume): the crosshair
        set there is not reported (its point is no patient point)."""
        self.active = True
        self._sliceNode = sliceNode
        self._otherFrameSliceNodes = [node for node in otherFrameSliceNodes if node is not None]
        self._interactionNode = interactionNode
        if crosshairNode is not self._crosshairNode:
            self._removeCrosshairObserver()
            if crosshairNode is not None:
                self._crosshairTag = crosshairNode.AddObserver(vtk.vtkCommand.ModifiedEvent, self._onCrosshairModified)
                self._lastCrosshair_RAS = tuple(crosshairNode.GetCrosshairRAS())
            self._crosshairNode = crosshairNode
        if interactor is not self._interactor:
            self._removeInteractorObservers()
            if interactor is not None:
                self._interactorTags = [
                    interactor.AddObserver(event, callback, INTERACTOR_OBSERVER_PRIORITY)
                    for event, callback in ((vtk.vtkCommand.LeftButtonPressEvent, self._onPress),
                                            (vtk.vtkCommand.LeftButtonReleaseEvent, self._onRelease))]
            self._interactor = interactor

    def stop(self) -> None:
        """Removes every observer start() added: nothing is reported until the next start()."""
        self.active = False
        self._removeCrosshairObserver()
        self._removeInteractorObservers()
        self._sliceNode = None
        self._otherFrameSliceNodes = []
        self._interactionNode = None

    @property
    def observing(self) -> bool:
        return self._crosshairTag is not None or bool(self._interactorTags)

    @contextlib.contextmanager
    def movingCrosshair(self):
        """The module moves the crosshair itself (a click in F jumps it to the 3D point): not reported."""
        self._ownChanges += 1
        try:
            yield
        finally:
            self._ownChanges -= 1
            if self._crosshairNode is not None:
                self._lastCrosshair_RAS = tuple(self._crosshairNode.GetCrosshairRAS())

    def _removeCrosshairObserver(self) -> None:
        if self._crosshairNode is not None and self._crosshairTag is not None:
            self._crosshairNode.RemoveObserver(self._crosshairTag)
        self._crosshairNode, self._crosshairTag = None, None

    def _removeInteractorObservers(self) -> None:
        if self._interactor is not None:
            for tag in self._interactorTags:
                self._interactor.RemoveObserver(tag)
        self._interactor, self._interactorTags = None, []
        self._pressPosition = None

    def _onCrosshairModified(self, crosshairNode, event) -> None:
        point = tuple(crosshairNode.GetCrosshairRAS())
        if self._ownChanges or point == self._lastCrosshair_RAS:
            return  # the module's own jump, or another property of the crosshair (its mode, its thickness)
        self._lastCrosshair_RAS = point
        if any(crosshairSetInView(crosshairNode, node) for node in self._otherFrameSliceNodes):
            return  # set in view X or L: a point of the straightened volume's own frame
        self._onCrosshairMoved(np.array(point), crosshairSetInView(crosshairNode, self._sliceNode))

    def _onPress(self, interactor, event) -> None:
        self._pressPosition = interactor.GetEventPosition()

    def _onRelease(self, interactor, event) -> None:
        press, self._pressPosition = self._pressPosition, None
        x, y = interactor.GetEventPosition()
        if press is None or max(abs(x - press[0]), abs(y - press[1])) > CLICK_TOLERANCE_PIXELS:
            return  # a drag: window/level or pan
        interactionNode = self._interactionNode
        if interactionNode is not None and interactionNode.GetCurrentInteractionMode() != interactionNode.ViewTransform:
            return  # a click that places a markups point
        if self._sliceNode is not None:
            self._onClick(displayToWorld(self._sliceNode, x, y))
