"""Measuring on the flattened view F in the module panel (a mixin of CurvedSectionsWidget: it uses the panel's
ui, parameter node and helpers): markups placed on F read as 3D points or as image and surface lengths, and
are mapped to the patient."""

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import SectionInputs, WidgetSupport

# At most this many points of a point list are listed in the measurement panel.
LISTED_POINTS = 20


class MeasurementPanelMixin:
    """The measurement markups selector, its reading and Map to patient."""

    def onMeasurementMarkupsChanged(self, markupsNode) -> None:
        if markupsNode is not None and markupsNode in self._sectionCurves():
            self._showStatus(_("{name} is an input of the section; measure with a markups placed on view F.").format(
                name=markupsNode.GetName()), error=True)
            self.ui.measurementMarkupsSelector.setCurrentNode(None)
            return
        self.ui.measurementPlaceWidget.setCurrentNode(markupsNode)
        # It lives in the flattened frame: never preselected as a section curve.
        SectionInputs.markAsModuleNode(markupsNode, SectionInputs.MEASUREMENT_ROLE)
        flattenedSlice = self._flattenedSliceNode()
        if markupsNode is not None and flattenedSlice is not None:
            WidgetSupport.showOnlyInView(markupsNode, flattenedSlice.GetID())
        self._observeMeasurement(markupsNode)
        self._updateGuiFromParameterNode()
        self.updateMeasurement()

    def _observeMeasurement(self, markupsNode) -> None:
        self.removeObservers(self._onMeasurementModified)
        for event in (slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointAddedEvent,
                      slicer.vtkMRMLMarkupsNode.PointRemovedEvent, slicer.vtkMRMLMarkupsNode.PointPositionDefinedEvent):
            if markupsNode is not None:
                self.addObserver(markupsNode, event, self._onMeasurementModified)
        self._observedMeasurement = markupsNode

    def _onMeasurementModified(self, caller, event) -> None:
        self._measurementTimer.start()

    def updateMeasurement(self) -> None:
        """3D coordinates of points, or image and surface lengths of a line or curve, placed on view F."""
        p = self._parameterNode
        markupsNode = self.ui.measurementMarkupsSelector.currentNode()
        flattened = p.outputFlattenedVolume if p else None
        if markupsNode is None or flattened is None:
            self.ui.measurementResultLabel.text = ""
            return
        if self._sectionShownInViewF() is not flattened:
            self.ui.measurementResultLabel.text = self._rotationsShownText()
            return
        try:
            reading = WidgetSupport.readMarkupsOnFlattened(flattened, markupsNode)
        except CurvedSectionsError as error:
            self.ui.measurementResultLabel.text = str(error)
            return
        self.ui.measurementResultLabel.text = self._measurementText(reading)

    @staticmethod
    def _rotationsShownText() -> str:
        """Measurements read the flattened section: not one of the rotations view F plays meanwhile."""
        return _("View F shows the rotational series: measurements are made on the flattened section. Click Show "
                 "layout to show it in view F again.")

    @staticmethod
    def _measurementText(reading) -> str:
        if reading["kind"] == "incomplete":
            return _("Place a second point on view F.")
        if reading["kind"] == "length":
            text = _("Length in the image: {image:.2f} mm. Along the surface: {surface:.2f} mm ({difference:+.2%}).")
            text = text.format(image=reading["imageLengthMm"], surface=reading["surfaceLengthMm"],
                               difference=reading["relativeDifference"])
            if not reading["alongPreservedOrientation"]:
                text += " " + _("A free-form flattening keeps lengths only along the image columns: the surface "
                                "length is the true one.")
            return text
        lines = []
        for point in reading["points"][:LISTED_POINTS]:
            i, j = point.pixel_IJ
            if point.point_RAS is None:
                lines.append(_("{label}: pixel ({i:.1f}, {j:.1f}) is not on the section").format(
                    label=point.label, i=i, j=j))
            else:
                x, y, z = point.point_RAS
                lines.append(_("{label}: R {x:.1f}, A {y:.1f}, S {z:.1f} mm").format(label=point.label, x=x, y=y, z=z))
        if len(reading["points"]) > LISTED_POINTS:
            lines.append(_("... and {count} more").format(count=len(reading["points"]) - LISTED_POINTS))
        return "\n".join(lines) or _("Place points on view F.")

    def onMapMeasurementToPatient(self) -> None:
        """A copy of the measurement markups in the patient (curves follow the surface)."""
        p = self._parameterNode
        markupsNode = self.ui.measurementMarkupsSelector.currentNode()
        if p is None or p.outputFlattenedVolume is None or markupsNode is None:
            return
        if self._sectionShownInViewF() is not p.outputFlattenedVolume:
            self._showStatus(self._rotationsShownText(), error=True)
            return
        try:
            patientNode = Measurement.mapMarkupsToPatient(slicer.mrmlScene, p.outputFlattenedVolume, markupsNode)
        except CurvedSectionsError as error:
            self._showStatus(_("Cannot map {name} to the patient: {message}").format(
                name=markupsNode.GetName(), message=error), error=True)
            return
        SectionInputs.markAsModuleNode(patientNode, SectionInputs.PATIENT_MEASUREMENT_ROLE)
        self._hideInFlattenedView([patientNode])
        self._showStatus(_("Created {name} in the patient.").format(name=patientNode.GetName()))
