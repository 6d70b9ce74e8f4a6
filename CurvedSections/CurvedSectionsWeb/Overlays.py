"""What the page writes over its views: orientation letters and the slice position on the patient slice views,
the value under the mouse and at a click (Probe), and the scale bars (Slicer's ruler, in true mm).

State written (trame): cs_overlays[tag] = {left, right, top, bottom, position} for Red/Green/Yellow;
cs_probe = {view, text, ...} under the mouse; cs_clickProbe the same at the last click (press and release
without moving).
"""

from __future__ import annotations

import logging

import numpy as np
from slicer import vtkMRMLAbstractViewNode
from vtkmodules.vtkCommonCore import vtkCommand

from CurvedSectionsWeb import Probe

# Letters of the patient directions +R, +A, +S and their opposites.
_LETTERS = (("R", "L"), ("A", "P"), ("S", "I"))
# A second letter joins the first where the direction leans this much (cosine) toward a second axis.
OBLIQUE_COSINE = 0.3
CLICK_TOLERANCE_PIXELS = 3
OBSERVER_PRIORITY = 100.0


def directionLetters(direction) -> str:
    """The patient direction of a unit vector (RAS) as letters: the main axis first, an oblique second one."""
    direction = np.asarray(direction, dtype=float)
    order = np.argsort(-np.abs(direction))
    letters = ""
    for axis in order[:2]:
        if axis == order[0] or abs(direction[axis]) >= OBLIQUE_COSINE:
            letters += _LETTERS[axis][0 if direction[axis] > 0 else 1]
    return letters


def sliceOverlay(sliceNode) -> dict:
    """Orientation letters at the view's edges and its position along its normal, mm."""
    matrix = sliceNode.GetSliceToRAS()
    column = lambda index: np.array([matrix.GetElement(row, index) for row in range(3)])  # noqa: E731
    right, up, normal = (value / max(np.linalg.norm(value), 1e-12) for value in (column(0), column(1), column(2)))
    origin = column(3)
    axis = int(np.argmax(np.abs(normal)))
    name = _LETTERS[axis][0]
    offset = float(origin @ normal) * (1.0 if normal[axis] > 0 else -1.0)
    return {"left": directionLetters(-right), "right": directionLetters(right), "top": directionLetters(up),
            "bottom": directionLetters(-up), "position": f"{name} {offset:.1f} mm", "offsetMm": offset}


def showRuler(view) -> None:
    """Slicer's ruler (a scale bar in mm, vtkMRMLRulerDisplayableManager) at the bottom of the view."""
    viewNode = view.get_view_node()
    viewNode.SetRulerType(vtkMRMLAbstractViewNode.RulerTypeThin)
    viewNode.SetRulerColor(vtkMRMLAbstractViewNode.RulerColorWhite)


class ViewOverlays:
    """Keeps cs_overlays, cs_probe and cs_clickProbe up to date for the app's views."""

    def __init__(self, app):
        self.app = app
        self.unit = Probe.valueUnit(app.volumeNode)
        self._pressed: dict = {}
        self._lastOverlays = None
        for tag, view in app.sliceViews.items():
            view.get_view_node().AddObserver(vtkCommand.ModifiedEvent, lambda *_: self.updateSliceOverlays())
            self._observeMouse(tag, view)
        self._observeMouse("Flattened", app.flattenedView)
        for view in list(app.sliceViews.values()) + [app.flattenedView]:
            showRuler(view)
        app.state.cs_probe = None
        app.state.cs_clickProbe = None
        self.updateSliceOverlays()

    def updateSliceOverlays(self) -> None:
        overlays = {tag: sliceOverlay(view.get_view_node()) for tag, view in self.app.sliceViews.items()}
        if overlays != self._lastOverlays:
            self._lastOverlays = overlays
            with self.app.state:
                self.app.state.cs_overlays = overlays

    def _observeMouse(self, tag: str, view) -> None:
        # Before Slicer's interactor style (which stops the events its widgets take): these only read them.
        interactor = view.interactor()
        interactor.AddObserver(vtkCommand.MouseMoveEvent, lambda caller, _: self._onMove(tag, view, caller),
                               OBSERVER_PRIORITY)
        interactor.AddObserver(vtkCommand.LeftButtonPressEvent,
                               lambda caller, _: self._pressed.__setitem__(tag, caller.GetEventPosition()),
                               OBSERVER_PRIORITY)
        interactor.AddObserver(vtkCommand.LeftButtonReleaseEvent, lambda caller, _: self._onRelease(tag, view, caller),
                               OBSERVER_PRIORITY)

    def probe(self, tag: str, view, x: float, y: float) -> dict | None:
        if tag == "Flattened":
            flattened = self.app.controller.currentOutputs().flattenedVolumeNode
            if not self.app.state.cs_hasFlattened:
                return None
            probe = Probe.probeFlattenedView(view.get_view_node(), flattened, x, y, self.unit)
        else:
            probe = Probe.probeSliceView(view.get_view_node(), self.app.volumeNode, x, y, self.unit)
        if probe is not None:
            probe["view"] = tag
            probe["display"] = [float(x), float(y)]
        return probe

    def _onMove(self, tag: str, view, interactor) -> None:
        # after the pictures a move changed (a window/level drag): the readout's page update would delay them
        position = interactor.GetEventPosition()
        self.app.renderLane.afterChangesSent("probe", lambda: self._writeProbe(tag, view, position))

    def _writeProbe(self, tag: str, view, position) -> None:
        try:
            probe = self.probe(tag, view, *position)
        except Exception:  # the probe never breaks the view's interaction
            logging.exception("CurvedSections web: probing %s failed", tag)
            return
        with self.app.state:
            self.app.state.cs_probe = probe

    def _onRelease(self, tag: str, view, interactor) -> None:
        pressed = self._pressed.pop(tag, None)
        x, y = interactor.GetEventPosition()
        if pressed is None or max(abs(x - pressed[0]), abs(y - pressed[1])) > CLICK_TOLERANCE_PIXELS:
            return
        try:
            probe = self.probe(tag, view, x, y)
        except Exception:
            logging.exception("CurvedSections web: probing %s failed", tag)
            return
        with self.app.state:
            self.app.state.cs_clickProbe = probe
