"""The flattened view F in the module panel (a mixin of CurvedSectionsWidget: it uses the panel's ui,
parameter node and helpers): the module's layout, the flattened image and its overlays in F, and the link
between F and the patient views.

The link (CurvedSectionsLib.views.FlattenedViewLink, tested without Slicer) observes clicks in F and the
crosshair while the panel is shown only: _startFlattenedViewLink on enter() (and when F's view appears),
_stopFlattenedViewLink on exit(). A click in F jumps the patient views to its 3D point; the crosshair moved
elsewhere is marked on F, the crosshair set in F (Shift + move) jumps the patient views too: the link decides
which when the crosshair changes, from where the change came. While F plays the rotational series, a point of F
maps through the mapping of the rotation shown (CrossSectionViews.sectionPointToPatient), not the flattened
section's.
"""

import vtk

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.views import CrossSectionViews, WidgetSupport

from .Parameters import SectionType

# The crosshair is followed on F this long after it last moved (ms).
CROSSHAIR_FOLLOW_DELAY_MS = 100


class FlattenedViewMixin:
    """The layout, view F's layers and the link between F and the patient views."""

    def showLayout(self) -> None:
        """The module's layout: slice views, 3D view and the flattened view F."""
        layoutManager = slicer.app.layoutManager()
        if layoutManager is None:
            return
        layoutId = self.logic.registerLayout()
        if layoutManager.layout != layoutId:
            layoutManager.setLayout(layoutId)
            slicer.app.processEvents()  # the new views get their size before they are fitted
        self._layoutShown = True
        self._startFlattenedViewLink()
        p = self._parameterNode
        if p is not None and p.outputFlattenedVolume is not None:
            self._updateFlattenedViewLayers(fit=True)
            self._hideInFlattenedView(self._sectionCurves() + [p.outputSurfaceModel])
            threeDWidget = layoutManager.threeDWidget(0)
            if threeDWidget is not None:
                threeDWidget.threeDView().resetFocalPoint()

    def onLayoutChanged(self, layoutId) -> None:
        self._startFlattenedViewLink()
        if self._flattenedSliceNode() is not None:
            self._updateFlattenedViewLayers(fit=True)

    def _flattenedSliceWidget(self):
        layoutManager = slicer.app.layoutManager()
        return layoutManager.sliceWidget(WidgetSupport.FLATTENED_VIEW_NAME) if layoutManager else None

    def _flattenedSliceNode(self):
        return WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)

    def _showResult(self, result) -> None:
        p = self._parameterNode
        WidgetSupport.showVolumeInEmptyViews(slicer.mrmlScene, p.inputVolume)
        self._hideInFlattenedView(self._sectionCurves() + [result.outputs.surfaceModelNode])
        shape = result.image.shape
        self._updateFlattenedViewLayers(fit=shape != self._lastImageShape, force=True)
        self._lastImageShape = shape
        self._startFlattenedViewLink()
        self._measurementTimer.start()

    def _updateFlattenedViewLayers(self, fit: bool = False, force: bool = False) -> None:
        """The flattened image in view F, with the grid overlay of a free-form section as its label layer and
        its distortion overlay as its foreground (only when they changed, unless forced, as after each section:
        turning the view resets it to the image's plane, and the distortion overlay is made anew from the map)."""
        p = self._parameterNode
        sliceNode = self._flattenedSliceNode()
        if p is None or sliceNode is None or p.outputFlattenedVolume is None:
            return
        overlay = None
        freeform = p.sectionType == SectionType.freeform
        if freeform and p.showGridOverlay:
            overlay = p.outputGridOverlay
        measure = WidgetSupport.plainValue(p.distortionOverlay) if freeform else "none"
        key = (sliceNode.GetID(), p.outputFlattenedVolume.GetID(), overlay.GetID() if overlay else None, measure)
        if key == self._lastLayersKey and not (force or fit):
            return
        self._lastLayersKey = key
        distortionOverlay = WidgetSupport.updateDistortionOverlay(slicer.mrmlScene, p.outputDistortionMap, measure)
        WidgetSupport.showInFlattenedView(sliceNode, p.outputFlattenedVolume, overlay,
                                          foregroundVolumeNode=distortionOverlay)
        self._measurementTimer.start()  # F may have shown the rotational series: the measurement is read again
        if fit:
            self.fitFlattenedView()

    def fitFlattenedView(self) -> None:
        sliceWidget = self._flattenedSliceWidget()
        if sliceWidget is not None:
            sliceWidget.sliceLogic().FitSliceToAll()
            # FitSliceToAll also moves the view to the volume's centre (vtkMRMLSliceLogic::FitSliceToVolumes, Slicer
            # 5.10): for a rotational series played in F, its middle rotation; back to the slider's.
            if CrossSectionViews.isRotationSeries(self._sectionShownInViewF()):
                self.onRotationChanged(self.crossSectionsUi.rotationSliderWidget.value)

    def _hideInFlattenedView(self, nodes) -> None:
        """Patient-space nodes would be drawn at meaningless places on the flattened image."""
        sliceNode = self._flattenedSliceNode()
        if sliceNode is None:
            return
        for node in nodes:
            if node is not None:
                WidgetSupport.hideInView(node, sliceNode.GetID())

    # --- Flattened view <-> patient --------------------------------------------------------

    def _crosshairNode(self):
        return slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")

    def _startFlattenedViewLink(self) -> None:
        """Observes clicks in view F and the crosshair while the panel is shown (F's widget exists once the
        layout has shown it; called again then, the link observes the new view once)."""
        if not self._isShown():
            return
        sliceWidget = self._flattenedSliceWidget()
        interactor = sliceWidget.sliceView().interactor() if sliceWidget is not None else None
        straightenedViews = [WidgetSupport.sliceNodeByName(slicer.mrmlScene, name) for name in
                             (CrossSectionViews.CROSS_SECTION_VIEW_NAME, CrossSectionViews.ALONG_VIEW_NAME)]
        self._flattenedViewLink.start(self._crosshairNode(), self._flattenedSliceNode(), interactor,
                                      slicer.app.applicationLogic().GetInteractionNode(), straightenedViews)

    def _stopFlattenedViewLink(self) -> None:
        """No click in F moves the patient views, and no crosshair move is followed, until the next start."""
        self._flattenedViewLink.stop()
        self._crosshairTimer.stop()
        self._pendingCrosshair = None

    def _onFlattenedViewClick(self, point_World) -> None:
        self.jumpToFlattenedPoint(point_World)

    def _sectionShownInViewF(self):
        """The section volume view F shows: the rotational series while it is played there, else the flattened
        volume (None without either). Its mapping is the one a point of F goes through."""
        p = self._parameterNode
        if p is None:
            return None
        return CrossSectionViews.sectionShownInView(self._flattenedSliceNode(), p.outputFlattenedVolume,
                                                    p.outputRotationSeries)

    def jumpToFlattenedPoint(self, point_World):
        """Moves the crosshair and the patient slice views to the 3D point of a point of view F (given in
        the frame of the section volume F shows: the flattened volume, or the rotation of the series shown);
        returns that 3D point, or None off the section."""
        section = self._sectionShownInViewF()
        if section is None:
            return None
        try:
            pick = CrossSectionViews.sectionPointToPatient(section, point_World)
        except CurvedSectionsError as error:
            self._showStatus(str(error), error=True)
            return None
        i, j = pick.pixel_IJ
        if pick.point_RAS is None:
            self.ui.cursorLabel.text = _("Pixel ({i:.1f}, {j:.1f}) is not on the section.").format(i=i, j=j)
            return None
        x, y, z = (float(value) for value in pick.point_RAS)
        self._setCursorMarker(point_World)
        crosshairNode = self._crosshairNode()
        with self._flattenedViewLink.movingCrosshair():  # a patient point: not taken for one of view F
            if crosshairNode is not None:
                crosshairNode.SetCrosshairRAS(x, y, z)
            slicer.modules.markups.logic().JumpSlicesToLocation(x, y, z, True, WidgetSupport.PATIENT_VIEW_GROUP)
        text = _("Pixel ({i:.1f}, {j:.1f}) is at R {x:.1f}, A {y:.1f}, S {z:.1f} mm.").format(i=i, j=j, x=x, y=y, z=z)
        if CrossSectionViews.isRotationSeries(section):
            rotation = CrossSectionViews.rotationsDeg(section)[CrossSectionViews.rotationIndexAt(section, point_World)]
            text += " " + _("(rotation {angle:.1f} degrees)").format(angle=rotation)
        self.ui.cursorLabel.text = text
        return pick.point_RAS

    def _onCrosshairMoved(self, point, inFlattenedFrame: bool) -> None:
        """The crosshair moved (the link says in which frame its point is): followed a moment later."""
        self._pendingCrosshair = (point, inFlattenedFrame)
        self._crosshairTimer.start()

    def _updateCursorFromCrosshair(self) -> None:
        """The crosshair set in view F (Shift + move) jumps the patient views; set elsewhere, it is marked on F."""
        pending, self._pendingCrosshair = self._pendingCrosshair, None
        sliceNode = self._flattenedSliceNode()
        section = self._sectionShownInViewF()
        if pending is None or section is None or sliceNode is None:
            return
        point, inFlattenedFrame = pending
        if inFlattenedFrame:
            self.jumpToFlattenedPoint(point)  # its point is in the frame of the section F shows
            return
        flattenedPoint = CrossSectionViews.patientPointToSectionWorld(
            section, point, WidgetSupport.crosshairTolerance(section), sliceNode)
        self._setCursorMarker(flattenedPoint)

    def _setCursorMarker(self, point_World) -> None:
        """A marker on view F (only there, not saved with the scene); hidden when point_World is None."""
        flattenedSlice = self._flattenedSliceNode()
        if flattenedSlice is None:
            return
        marker = self._cursorMarkerNode
        if marker is None or marker.GetScene() is None:
            marker = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "CurvedSections cursor")
            marker.SetSaveWithScene(False)
            marker.SetHideFromEditors(True)
            marker.SetLocked(True)
            marker.CreateDefaultDisplayNodes()
            displayNode = marker.GetDisplayNode()
            displayNode.SetSaveWithScene(False)
            displayNode.SetGlyphTypeFromString("CrossDot2D")
            displayNode.SetGlyphScale(4.0)
            displayNode.SetSelectedColor(1.0, 0.85, 0.1)
            displayNode.SetPointLabelsVisibility(False)
            self._cursorMarkerNode = marker
        WidgetSupport.showOnlyInView(marker, flattenedSlice.GetID())
        if point_World is None:
            marker.GetDisplayNode().SetVisibility(False)
            return
        if marker.GetNumberOfControlPoints() == 0:
            marker.AddControlPoint(vtk.vtkVector3d(*point_World))
        else:
            marker.SetNthControlPointPosition(0, *point_World)
        marker.GetDisplayNode().SetVisibility(True)
