"""A line measured on the flattened image: its length in the image and along the surface (the module's tool).

"Measure a line" (trigger cs_measureLine) puts the flattened view in Slicer's place mode for a markups line (the
ruler trame-slicer's markups menu places, vtkMRMLMarkupsLineNode), shown in the flattened view only: two clicks
place its ends, and a drag of an end moves it. The library reads it (WidgetSupport.readMarkupsOnFlattened, the
Slicer module's MeasurementPanel reads the same): the length in the image, mm, and along the surface, mm, the
image's pixels followed back to 3D through the section's mapping. A ruled flattening keeps every length; a
free-form one keeps lengths only along its kept orientation (the image columns, and the u0 row): a line across
them says so.

State written (trame): cs_line = {placing, text, note, imageLengthMm, surfaceLengthMm, ...} or None.
"""

from __future__ import annotations

import logging

import numpy as np
import slicer

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsWeb import WindowLevel

LINE_NODE_NAME = "Flattened image line"
LINE_COLOR = (1.0, 0.85, 0.2)
FREEFORM_NOTE = ("free-form image: the image length holds only along the kept orientation (the image columns, the "
                 "kept planes); the length along the surface is the true one")


def measurementText(reading: dict) -> tuple[str, str]:
    """(text, note) of the library's reading of the line (WidgetSupport.readMarkupsOnFlattened)."""
    if reading.get("kind") != "length":
        return "click the line's second end on the flattened image", ""
    text = (f"in the image {reading['imageLengthMm']:.1f} mm, along the surface {reading['surfaceLengthMm']:.1f} mm "
            f"({100.0 * reading['relativeDifference']:+.1f}%)")
    return text, "" if reading["alongPreservedOrientation"] else FREEFORM_NOTE


class LineMeasurement:
    """The flattened view's line and its reading (cs_line)."""

    def __init__(self, app):
        self.app = app
        self.lineNode = None
        self._tags = []
        app.state.cs_line = None
        app.server.trigger("cs_measureLine")(self.startPlacing)
        app.server.trigger("cs_clearLine")(self.clear)
        app.controller.listeners.append(lambda _controller: self.update())
        interaction = self._interactionNode()
        interaction.AddObserver(slicer.vtkMRMLInteractionNode.InteractionModeChangedEvent, self._onModeChanged)

    def _interactionNode(self):
        return self.app.flattenedView.get_view_node().GetInteractionNode()

    def placing(self) -> bool:
        return self._interactionNode().GetCurrentInteractionMode() == slicer.vtkMRMLInteractionNode.Place

    def _line(self):
        scene = self.app.slicerApp.scene
        if self.lineNode is None or scene.GetNodeByID(self.lineNode.GetID()) is None:
            self.lineNode = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", LINE_NODE_NAME)
            self.lineNode.CreateDefaultDisplayNodes()
            display = self.lineNode.GetDisplayNode()
            display.SetViewNodeIDs([self.app.flattenedView.get_view_node_id()])  # the flattened view only
            display.SetSelectedColor(*LINE_COLOR)
            display.SetPropertiesLabelVisibility(False)  # the page says both lengths
            display.SetPointLabelsVisibility(False)
            events = (slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointAddedEvent,
                      slicer.vtkMRMLMarkupsNode.PointRemovedEvent, slicer.vtkMRMLMarkupsNode.PointPositionDefinedEvent)
            self._tags = [self.lineNode.AddObserver(event, lambda *_: self.update()) for event in events]
        return self.lineNode

    def startPlacing(self) -> None:
        """The next two clicks on the flattened view place a new line's ends."""
        if not self.app.state.cs_hasFlattened:
            self._write({"placing": False, "text": "", "note": "", "error": "there is no flattened image yet"})
            return
        line = self._line()
        line.RemoveAllControlPoints()
        selectionNode = self.app.slicerApp.scene.GetNodeByID("vtkMRMLSelectionNodeSingleton")
        selectionNode.SetReferenceActivePlaceNodeClassName("vtkMRMLMarkupsLineNode")
        selectionNode.SetActivePlaceNodeID(line.GetID())
        interaction = self._interactionNode()
        interaction.SetPlaceModePersistence(0)
        interaction.SetCurrentInteractionMode(slicer.vtkMRMLInteractionNode.Place)
        self.update()

    def clear(self) -> None:
        if self.placing():
            self._interactionNode().SetCurrentInteractionMode(slicer.vtkMRMLInteractionNode.ViewTransform)
        if self.lineNode is not None:
            self.lineNode.RemoveAllControlPoints()
        self._write(None)

    def _onModeChanged(self, *_) -> None:
        # placing ends after the second end (Slicer's widget): a left drag sets the window/level again
        WindowLevel.adjustWindowLevelOnLeftDrag(self._interactionNode())
        self.update()

    def reading(self) -> dict | None:
        """What the line measures now (None without a line): the library's reading, its ends, the text."""
        line = self.lineNode
        if line is None or (line.GetNumberOfControlPoints() == 0 and not self.placing()):
            return None
        status = {"placing": self.placing(), "text": "click the line's two ends on the flattened image", "note": "",
                  "numberOfPoints": int(line.GetNumberOfDefinedControlPoints())}
        flattened = self.app.controller.currentOutputs().flattenedVolumeNode
        if flattened is None or flattened.GetImageData() is None or line.GetNumberOfDefinedControlPoints() == 0:
            return status
        try:
            reading = WidgetSupport.readMarkupsOnFlattened(flattened, line)
            ends = np.array([line.GetNthControlPointPositionWorld(k) for k in range(line.GetNumberOfControlPoints())
                             if line.GetNthControlPointPositionStatus(k) == slicer.vtkMRMLMarkupsNode.PositionDefined])
            pixels = Measurement.worldToPixels(flattened, ends)
            points = Mapping.pixelToPoint(Measurement.flattenedMapping(flattened), pixels)
        except CurvedSectionsError as error:
            return {**status, "text": str(error)}
        status["pixels_IJ"] = pixels.tolist()
        status["points_RAS"] = [point.tolist() if np.all(np.isfinite(point)) else None for point in points]
        if reading["kind"] == "length":
            status.update({key: reading[key] for key in ("imageLengthMm", "surfaceLengthMm", "relativeDifference",
                                                         "alongPreservedOrientation", "sectionType")})
        status["text"], status["note"] = measurementText(reading)
        return status

    def update(self) -> None:
        try:
            self._write(self.reading())
        except Exception:  # the measurement never breaks the page
            logging.exception("CurvedSections web: measuring the line failed")

    def _write(self, value) -> None:
        if self.app.state.cs_line != value:
            with self.app.state:
                self.app.state.cs_line = value

    @staticmethod
    def buildViewNote() -> None:
        """The line's reading among the flattened view's notes (Page: its foot)."""
        from trame.widgets import html

        html.Div("line: {{ cs_line.text }}", v_if="cs_line && cs_line.surfaceLengthMm", id="cs-line-view-note")

    def buildUi(self) -> None:
        """The panel's measurement block (inside the panel's layout)."""
        from trame.widgets import html
        from trame.widgets import vuetify3 as v3

        with html.Div(classes="d-flex align-center ga-2 mt-1"):
            html.Div("Measure", classes="text-subtitle-2")
            v3.VBtn("Line on the flattened image", id="cs-measure-line", size="x-small", variant="tonal",
                    prepend_icon="mdi-ruler", disabled=("!cs_hasFlattened",), click="trigger('cs_measureLine')")
            v3.VBtn(icon="mdi-close", id="cs-clear-line", size="x-small", variant="text", v_if="cs_line",
                    click="trigger('cs_clearLine')")
        html.Div("{{ cs_line.text || cs_line.error }}", v_if="cs_line", id="cs-line-measurement",
                 classes="text-caption")
        html.Div("{{ cs_line.note }}", v_if="cs_line && cs_line.note", id="cs-line-note",
                 classes="text-caption text-warning")
