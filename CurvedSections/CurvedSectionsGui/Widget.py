"""The module panel: qt wiring, timers, dialogs and views. What it does with MRML nodes is in
CurvedSectionsLib.views.WidgetSupport (tested without Slicer); sections are computed by the module logic."""

import contextlib
import logging
import time
import traceback
from typing import Optional

import qt
import vtk

import slicer
from slicer.i18n import tr as _
from slicer.ScriptedLoadableModule import ScriptedLoadableModuleWidget
from slicer.util import VTKObservationMixin

from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.Errors import CurvedSectionsError, SectionCancelled

from .ModuleLogic import CurvedSectionsLogic
from .Parameters import CurvedSectionsParameterNode, PlaneOrientation, SectionType, SlabMode

# Computations that took longer than this show a progress dialog (with a Cancel button) the next time.
LONG_COMPUTATION_SECONDS = 1.0
# At most this many points of a point list are listed in the measurement panel.
LISTED_POINTS = 20


class CurvedSectionsWidget(ScriptedLoadableModuleWidget, VTKObservationMixin):
    """The module panel. The module file subclasses it under the same name (for its Reload), where Slicer
    looks the class up; ScriptedLoadableModuleWidget takes the module name from the class name."""

    def __init__(self, parent=None) -> None:
        ScriptedLoadableModuleWidget.__init__(self, parent)
        VTKObservationMixin.__init__(self)  # needed for parameter node observation
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None
        self._observedInputs = []  # nodes whose changes recompute the section
        self._observedMeasurement = None
        self._flattenedViewInteractor = None
        self._pressPosition = None
        self._cursorMarkerNode = None
        self._settingCrosshair = False
        self._computing = False
        self._lastComputeKey = None
        self._lastPlaneNormal = None
        self._lastImageShape = None
        self._lastLayersKey = None
        self._layoutShown = False
        self.autoUpdatePolicy = WidgetSupport.AutoUpdatePolicy()
        self.computationCount = 0  # sections computed by this widget (the self-test counts them)

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)

        uiWidget = slicer.util.loadUI(self.resourcePath("UI/CurvedSections.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        # The .ui connects mrmlSceneChanged(vtkMRMLScene*) to setMRMLScene of every MRML widget.
        uiWidget.setMRMLScene(slicer.mrmlScene)

        self.logic = CurvedSectionsLogic()

        self._autoUpdateTimer = self._singleShotTimer(self.autoUpdatePolicy.delayMs, self.onAutoUpdateTimeout)
        self._crosshairTimer = self._singleShotTimer(100, self._updateCursorFromCrosshair)
        self._measurementTimer = self._singleShotTimer(50, self.updateMeasurement)

        for placeWidget in (self.ui.curvePlaceWidget, self.ui.measurementPlaceWidget):
            placeWidget.placeMultipleMarkups = slicer.qSlicerMarkupsPlaceWidget.ForcePlaceMultipleMarkups
            placeWidget.buttonsVisible = False
            placeWidget.placeButton().show()
            placeWidget.deleteButton().show()

        self.ui.applyButton.connect("clicked(bool)", self.onApplyButton)
        self.ui.inputCurveSelector.connect("currentNodeChanged(vtkMRMLNode*)", self._updatePlaceWidget)
        self.ui.newRuledCurveButton.connect("clicked(bool)", self.onNewCurve)
        self.ui.newFreeformCurveButton.connect("clicked(bool)", self.onNewCurve)
        self.ui.addFreeformCurveButton.connect("clicked(bool)", self.onAddFreeformCurve)
        self.ui.removeFreeformCurveButton.connect("clicked(bool)", self.onRemoveFreeformCurve)
        self.ui.moveFreeformCurveUpButton.connect("clicked(bool)", self.onMoveFreeformCurveUp)
        self.ui.moveFreeformCurveDownButton.connect("clicked(bool)", self.onMoveFreeformCurveDown)
        self.ui.freeformCurvesListWidget.connect("currentRowChanged(int)", self._updatePlaceWidget)
        self.ui.showLayoutButton.connect("clicked(bool)", self.showLayout)
        self.ui.fitFlattenedViewButton.connect("clicked(bool)", self.fitFlattenedView)
        self.ui.measurementMarkupsSelector.connect("currentNodeChanged(vtkMRMLNode*)", self.onMeasurementMarkupsChanged)
        self.ui.mapMeasurementToPatientButton.connect("clicked(bool)", self.onMapMeasurementToPatient)

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.connect("layoutChanged(int)", self.onLayoutChanged)

        self.initializeParameterNode()
        self._installFlattenedViewObservers()

    @staticmethod
    def _singleShotTimer(intervalMs, callback):
        timer = qt.QTimer()
        timer.setSingleShot(True)
        timer.setInterval(intervalMs)
        timer.connect("timeout()", callback)
        return timer

    def cleanup(self) -> None:
        for timer in (self._autoUpdateTimer, self._crosshairTimer, self._measurementTimer):
            timer.stop()
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.disconnect("layoutChanged(int)", self.onLayoutChanged)
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()
        self._installFlattenedViewObservers()

    def exit(self) -> None:
        # Auto-update and the view synchronization follow the module panel: nothing recomputes while
        # another module is shown.
        self._autoUpdateTimer.stop()
        self.autoUpdatePolicy.cancel()
        self._observeInputs([])
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)

    def onSceneStartClose(self, caller, event) -> None:
        self.setParameterNode(None)
        self._observeMeasurement(None)
        self._cursorMarkerNode = None
        self._lastImageShape = None
        self._lastLayersKey = None  # node IDs are handed out again in the next scene

    def onSceneEndClose(self, caller, event) -> None:
        if self.parent.isEntered:
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())
        # Preselect inputs to save the user a few clicks.
        p = self._parameterNode
        if not p.inputVolume:
            p.inputVolume = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLScalarVolumeNode")
        if not p.inputCurve and p.sectionType == SectionType.ruled:
            p.inputCurve = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLMarkupsCurveNode")

    def setParameterNode(self, inputParameterNode: Optional[CurvedSectionsParameterNode]) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            # Each bound widget of the .ui carries a "SlicerParameterName" dynamic property.
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
            # Outputs loaded with a scene are taken as up to date: nothing recomputes until an input changes.
            self._lastComputeKey = WidgetSupport.computeKey(self._parameterNode)
            self._lastPlaneNormal = self._currentPlaneNormal()
        self._onParameterNodeModified()

    # --- Parameter changes -----------------------------------------------------------------

    def _onParameterNodeModified(self, caller=None, event=None) -> None:
        self._updateGuiFromParameterNode()
        p = self._parameterNode
        if p is None:
            self._observeInputs([])
            return
        self._observeInputs(self._inputNodes())
        for curve in self._sectionCurves():
            WidgetSupport.showCurveAsTube(curve, p.tubeDiameterMm)
        if not p.autoUpdate:
            self._autoUpdateTimer.stop()
            self.autoUpdatePolicy.cancel()
        if WidgetSupport.computeKey(p) != self._lastComputeKey:
            self._inputChanged()
        self._updateFlattenedViewLayers()

    def _updateGuiFromParameterNode(self) -> None:
        p = self._parameterNode
        freeform = bool(p and p.sectionType == SectionType.freeform)
        for widget in (self.ui.ruledCurveFrame, self.ui.ruledParametersFrame):
            widget.visible = not freeform
        for widget in (self.ui.freeformCurvesFrame, self.ui.freeformParametersFrame, self.ui.freeformOutputsFrame,
                       self.ui.showGridOverlayCheckBox, self.ui.distortionOverlayLabel,
                       self.ui.distortionOverlayComboBox):
            widget.visible = freeform
        if p is not None:
            self.ui.planeNodeSelector.enabled = p.planeOrientation == PlaneOrientation.planeNode
            self.ui.planeSliceViewComboBox.enabled = p.planeOrientation == PlaneOrientation.sliceView
            slab = p.slabMode != SlabMode.none
            self.ui.slabThicknessSliderWidget.enabled = slab
            self.ui.slabSampleCountSpinBox.enabled = slab
        self._refreshFreeformCurveList()
        self._updatePlaceWidget()
        self._updateButtons()

    def _updateButtons(self) -> None:
        """Apply is enabled when the section can be computed; its tooltip says what is missing otherwise."""
        reason = self._missingInputReason()
        self.ui.applyButton.enabled = reason is None
        self.ui.applyButton.toolTip = reason or _("Compute the section (the outputs are updated in place)")
        p = self._parameterNode
        flattened = p.outputFlattenedVolume if p else None
        self.ui.mapMeasurementToPatientButton.enabled = bool(flattened and self.ui.measurementMarkupsSelector.currentNode())

    def _sectionCurves(self) -> list:
        p = self._parameterNode
        if p is None:
            return []
        if p.sectionType == SectionType.freeform:
            return WidgetSupport.presentCurves(p.inputCurves)
        return [p.inputCurve] if p.inputCurve else []

    def _inputNodes(self) -> list:
        p = self._parameterNode
        nodes = self._sectionCurves()
        if p.sectionType == SectionType.freeform and p.planeOrientation == PlaneOrientation.planeNode and p.planeNode:
            nodes.append(p.planeNode)
        if p.sectionType == SectionType.freeform and p.planeOrientation == PlaneOrientation.sliceView:
            sliceNode = WidgetSupport.sliceNodeByName(slicer.mrmlScene, p.planeSliceViewName)
            if sliceNode is not None:
                nodes.append(sliceNode)
        return nodes

    def _missingInputReason(self) -> Optional[str]:
        """Why the section cannot be computed yet, or None."""
        p = self._parameterNode
        if p is None:
            return _("The module has no parameter node.")
        if p.inputVolume is None:
            return _("Select an input volume.")
        curves = self._sectionCurves()
        if p.sectionType == SectionType.ruled and not curves:
            return _("Select a curve, or click New curve and place its points.")
        if p.sectionType == SectionType.freeform:
            if len(curves) < 2:
                return _("Add at least two curves to the list, in order.")
            if p.planeOrientation == PlaneOrientation.planeNode and p.planeNode is None:
                return _("Select a markups plane for the plane orientation.")
        for curve in curves:
            if curve.GetNumberOfDefinedControlPoints() < 2:
                return _("Curve {name} needs at least two control points.").format(name=curve.GetName())
        return None

    # --- Curves ----------------------------------------------------------------------------

    def _refreshFreeformCurveList(self) -> None:
        listWidget = self.ui.freeformCurvesListWidget
        curves = WidgetSupport.presentCurves(self._parameterNode.inputCurves) if self._parameterNode else []
        names = [f"{index + 1}. {curve.GetName()}" for index, curve in enumerate(curves)]
        current = [listWidget.item(row).text() for row in range(listWidget.count)]
        if names == current:
            return
        row = listWidget.currentRow
        wasBlocked = listWidget.blockSignals(True)
        listWidget.clear()
        for name, curve in zip(names, curves):
            item = qt.QListWidgetItem(name)
            item.setData(qt.Qt.UserRole, curve.GetID())
            listWidget.addItem(item)
        listWidget.setCurrentRow(min(max(row, 0), len(curves) - 1) if curves else -1)
        listWidget.blockSignals(wasBlocked)

    def _freeformCurves(self) -> list:
        return WidgetSupport.presentCurves(self._parameterNode.inputCurves)

    def _activeCurve(self):
        """The curve the place widget adds points to: the ruled curve, or the selected one of the list."""
        p = self._parameterNode
        if p is None:
            return None
        if p.sectionType == SectionType.ruled:
            return p.inputCurve
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        return curves[row] if 0 <= row < len(curves) else None

    def _updatePlaceWidget(self, *unused) -> None:
        curve = self._activeCurve()
        if self.ui.curvePlaceWidget.currentNode() != curve:
            self.ui.curvePlaceWidget.setCurrentNode(curve)
        self.ui.curvePlaceWidget.enabled = curve is not None
        row, count = self.ui.freeformCurvesListWidget.currentRow, self.ui.freeformCurvesListWidget.count
        self.ui.removeFreeformCurveButton.enabled = 0 <= row < count
        self.ui.moveFreeformCurveUpButton.enabled = 0 < row < count
        self.ui.moveFreeformCurveDownButton.enabled = 0 <= row < count - 1

    def setFreeformCurves(self, curves, selectedRow=None) -> None:
        """Stores the ordered curves in the parameter node (the list widget follows)."""
        self._parameterNode.inputCurves = list(curves)
        if selectedRow is not None:
            self.ui.freeformCurvesListWidget.setCurrentRow(selectedRow)

    def onAddFreeformCurve(self) -> None:
        curve = self.ui.freeformCurveToAddSelector.currentNode()
        curves = self._freeformCurves()
        if curve is None or curve in curves:
            return
        self.setFreeformCurves(curves + [curve], len(curves))

    def onRemoveFreeformCurve(self) -> None:
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        if 0 <= row < len(curves):
            del curves[row]
            self.setFreeformCurves(curves, min(row, len(curves) - 1))

    def onMoveFreeformCurveUp(self) -> None:
        self.onMoveFreeformCurve(-1)

    def onMoveFreeformCurveDown(self) -> None:
        self.onMoveFreeformCurve(+1)

    def onMoveFreeformCurve(self, offset: int) -> None:
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        target = row + offset
        if 0 <= row < len(curves) and 0 <= target < len(curves):
            curves[row], curves[target] = curves[target], curves[row]
            self.setFreeformCurves(curves, target)

    def onNewCurve(self) -> None:
        """A new curve, made the ruled curve or appended to the free-form list, and point placement started."""
        p = self._parameterNode
        freeform = p.sectionType == SectionType.freeform
        baseName = _("Boundary curve") if freeform else _("Section curve")
        curve = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", slicer.mrmlScene.GenerateUniqueName(baseName))
        curve.CreateDefaultDisplayNodes()
        WidgetSupport.showCurveAsTube(curve, p.tubeDiameterMm)
        self._hideInFlattenedView([curve])
        if freeform:
            curves = self._freeformCurves()
            self.setFreeformCurves(curves + [curve], len(curves))
        else:
            p.inputCurve = curve
        self._updatePlaceWidget()
        self.ui.curvePlaceWidget.setPlaceModeEnabled(True)

    # --- Auto-update -----------------------------------------------------------------------

    def _observeInputs(self, nodes) -> None:
        """Observes the curves (and the plane or slice view giving the orientation) of the section."""
        if [node.GetID() for node in nodes] == [node.GetID() for node in self._observedInputs if node.GetScene()]:
            return
        self.removeObservers(self._onInputModified)
        self.removeObservers(self._onOrientationModified)
        self.removeObservers(self._onDragStarted)
        self.removeObservers(self._onDragEnded)
        for node in nodes:
            if node.IsA("vtkMRMLMarkupsCurveNode"):
                for event in (slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointAddedEvent,
                              slicer.vtkMRMLMarkupsNode.PointRemovedEvent,
                              slicer.vtkMRMLTransformableNode.TransformModifiedEvent):
                    self.addObserver(node, event, self._onInputModified)
                self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent, self._onDragStarted)
                self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent, self._onDragEnded)
            else:  # a plane or a slice node: only a changed normal matters
                self.addObserver(node, vtk.vtkCommand.ModifiedEvent, self._onOrientationModified)
                if node.IsA("vtkMRMLMarkupsNode"):
                    self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointModifiedEvent, self._onOrientationModified)
                    self.addObserver(node, slicer.vtkMRMLTransformableNode.TransformModifiedEvent,
                                     self._onOrientationModified)
        self._observedInputs = list(nodes)

    def _onInputModified(self, caller, event) -> None:
        self._updateButtons()  # a curve may just have got (or lost) its second point
        self._inputChanged()

    def _onOrientationModified(self, caller, event) -> None:
        if self._currentPlaneNormal() != self._lastPlaneNormal:
            self._inputChanged()

    def _onDragStarted(self, caller, event) -> None:
        self.autoUpdatePolicy.dragStarted(caller.GetID())

    def _onDragEnded(self, caller, event) -> None:
        if self.autoUpdatePolicy.dragEnded(caller.GetID()) and self._canAutoUpdate():
            self._startAutoUpdateTimer()

    def _currentPlaneNormal(self):
        p = self._parameterNode
        if p is None or p.sectionType != SectionType.freeform:
            return None
        try:
            normal = WidgetSupport.planeNormal_RAS(p, slicer.mrmlScene)
        except CurvedSectionsError:
            return None
        return tuple(round(value, 9) for value in normal) if normal is not None else None

    def _startAutoUpdateTimer(self) -> None:
        """(Re)starts the auto-update timer at the policy's interval (shorter while a point is dragged)."""
        self._autoUpdateTimer.setInterval(self.autoUpdatePolicy.timerDelayMs)
        self._autoUpdateTimer.start()

    def _canAutoUpdate(self) -> bool:
        """Auto-update recomputes existing outputs: after the first Apply, with the panel shown."""
        p = self._parameterNode
        return bool(p and p.autoUpdate and p.outputFlattenedVolume is not None and self.parent.isEntered)

    def _inputChanged(self) -> None:
        """An input changed: (re)start the coalescing timer, or wait for the end of a drag."""
        if not self._canAutoUpdate():
            return
        if self.autoUpdatePolicy.inputChanged(timerActive=self._autoUpdateTimer.isActive()):
            self._startAutoUpdateTimer()

    def onAutoUpdateTimeout(self) -> None:
        if not self._canAutoUpdate():
            self.autoUpdatePolicy.cancel()
            return
        if self._computing:
            self._startAutoUpdateTimer()
            return
        reason = self._missingInputReason()
        if reason:  # e.g. a curve whose points are being placed: no error, just what is missing
            self.autoUpdatePolicy.cancel()
            self._showStatus(reason)
            return
        self.computeSection(interactive=True)

    # --- Computing -------------------------------------------------------------------------

    def onApplyButton(self) -> None:
        if self.computeSection(interactive=False) and not self._layoutShown:
            self.showLayout()

    def computeSection(self, interactive: bool = False) -> bool:
        """Computes the section from the parameter node; errors go to the panel, never only to the console.

        interactive: an auto-update (no dialogs; a progress dialog only after a long computation).
        A computation expected to be long shows a progress dialog whose Cancel button stops it between two
        stages, the scene as it was (the status label then says so; it is not an error).
        """
        if self._computing:  # the progress dialog lets Qt process events while computing
            return False
        p = self._parameterNode
        reason = self._missingInputReason()
        if reason:
            self._showStatus(reason, error=True)
            return False
        self._autoUpdateTimer.stop()
        freeform = p.sectionType == SectionType.freeform
        preview = interactive and freeform and self.autoUpdatePolicy.preview  # the full section at the drag's end
        self.autoUpdatePolicy.started(preview=preview)
        self._lastComputeKey = WidgetSupport.computeKey(p)
        self._lastPlaneNormal = self._currentPlaneNormal()
        expectLong = self.autoUpdatePolicy.lastSeconds > LONG_COMPUTATION_SECONDS or (freeform and not interactive)
        message = (_("Computing the free-form section through {count} curves...").format(count=len(self._sectionCurves()))
                   if freeform else _("Computing the ruled section..."))
        progressDialog = None
        progressCallback = None
        cancelled = False
        startTime = time.perf_counter()
        self._computing = True
        try:
            if expectLong:
                progressDialog = slicer.util.createProgressDialog(windowTitle=_("Curved Sections"), labelText=message,
                                                                  maximum=100)
                progressDialog.setCancelButtonText(_("Cancel"))
                progressDialog.setWindowModality(qt.Qt.WindowModal)  # the panel waits; the dialog takes the click
                progressCallback = self._progressCallback(progressDialog, message)
                slicer.app.processEvents()
            else:
                slicer.util.showStatusMessage(message, 2000)
            # No wait cursor over the Cancel button of the dialog.
            with contextlib.nullcontext() if progressDialog is not None else slicer.util.WaitCursor():
                result = self.logic.computeSection(p, progressCallback, preview=preview)
        except SectionCancelled:
            cancelled = True
            self._autoUpdateTimer.stop()
            self.autoUpdatePolicy.cancel()
            self._showStatus(_("Cancelled: the outputs still show the last section computed."))
            return False
        except CurvedSectionsError as error:
            self._showStatus(_("Cannot compute the section: {message}").format(message=error), error=True)
            return False
        except Exception as error:
            logging.exception("Curved section failed")
            text = _("Failed to compute the section: {message}").format(message=error)
            self._showStatus(text, error=True)
            if not interactive:
                slicer.util.errorDisplay(text, detailedText=traceback.format_exc())
            return False
        finally:
            self._computing = False
            seconds = time.perf_counter() - startTime
            # A cancelled computation would have taken longer: the next one shows the dialog again.
            self.autoUpdatePolicy.finished(max(seconds, self.autoUpdatePolicy.lastSeconds) if cancelled else seconds)
            if progressDialog is not None:
                progressDialog.close()
        self.computationCount += 1
        self._showResult(result)
        self._showStatus(self._resultSummary(result))
        if self.autoUpdatePolicy.pending:  # changed while computing
            self._startAutoUpdateTimer()
        return True

    @staticmethod
    def _progressCallback(progressDialog, message: str):
        """progress(fraction, stage) for the logic: moves the dialog on, lets Qt draw it and take a click on
        Cancel, and raises SectionCancelled after one."""

        def progress(fraction: float, stage: str) -> None:
            progressDialog.labelText = f"{message}\n{stage}"
            progressDialog.value = int(round(100 * fraction))
            slicer.app.processEvents()
            if progressDialog.wasCanceled:
                raise SectionCancelled(stage)

        return progress

    @staticmethod
    def _resultSummary(result) -> str:
        summary = result.summary()
        columns, rows = summary["imageSize"]
        step = summary["spacingMm"][0]
        if summary["sectionType"] == "freeform":
            text = _("Free-form section through {count} curves: {columns} x {rows} pixels of {step:g} mm, "
                     "surface {area:.0f} mm², {seconds:.2f} s.").format(
                count=summary["curveCount"], columns=columns, rows=rows, step=step, area=summary["surfaceAreaMm2"],
                seconds=result.seconds)
            angular = ((summary["distortion"] or {}).get("angularDistortion") or {}).get("band")  # None in a preview
            if angular:
                text += " " + _("Angular distortion near the reference curve: mean {mean:.3f}, max {max:.3f}.").format(
                    mean=angular["mean"], max=angular["max"])
            if result.parameters.preview:
                text += " " + _("(A preview while a point is dragged: the full section follows when it is released.)")
            for warning in summary["warnings"]:
                text += "\n" + _("Warning: {warning}").format(warning=warning)
            return text
        return _("Ruled section: {columns} x {rows} pixels of {step:g} mm, curve {length:.1f} mm, {seconds:.2f} s.").format(
            columns=columns, rows=rows, step=step, length=summary["curveLengthMm"], seconds=result.seconds)

    def _showStatus(self, text: str, error: bool = False) -> None:
        """One readable message in the panel (red for errors); errors are logged too."""
        if error:
            logging.error(text)
        self.ui.statusLabel.text = text
        self.ui.statusLabel.styleSheet = "color: #c0392b" if error else ""

    # --- Views -----------------------------------------------------------------------------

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
        self._installFlattenedViewObservers()
        p = self._parameterNode
        if p is not None and p.outputFlattenedVolume is not None:
            self._updateFlattenedViewLayers(fit=True)
            self._hideInFlattenedView(self._sectionCurves() + [p.outputSurfaceModel])
            threeDWidget = layoutManager.threeDWidget(0)
            if threeDWidget is not None:
                threeDWidget.threeDView().resetFocalPoint()

    def onLayoutChanged(self, layoutId) -> None:
        self._installFlattenedViewObservers()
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
        self._installFlattenedViewObservers()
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
        if fit:
            self.fitFlattenedView()

    def fitFlattenedView(self) -> None:
        sliceWidget = self._flattenedSliceWidget()
        if sliceWidget is not None:
            sliceWidget.sliceLogic().FitSliceToAll()

    def _hideInFlattenedView(self, nodes) -> None:
        """Patient-space nodes would be drawn at meaningless places on the flattened image."""
        sliceNode = self._flattenedSliceNode()
        if sliceNode is None:
            return
        for node in nodes:
            if node is not None:
                WidgetSupport.hideInView(node, sliceNode.GetID())

    # --- Flattened view <-> patient --------------------------------------------------------

    def _installFlattenedViewObservers(self) -> None:
        """Observes clicks in view F and the crosshair (its widget exists once the layout has shown it)."""
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        if crosshairNode is not None and not self.hasObserver(crosshairNode, vtk.vtkCommand.ModifiedEvent,
                                                              self._onCrosshairModified):
            self.addObserver(crosshairNode, vtk.vtkCommand.ModifiedEvent, self._onCrosshairModified)
        sliceWidget = self._flattenedSliceWidget()
        interactor = sliceWidget.sliceView().interactor() if sliceWidget is not None else None
        if interactor == self._flattenedViewInteractor:
            return
        self.removeObservers(self._onFlattenedViewPress)
        self.removeObservers(self._onFlattenedViewRelease)
        if interactor is not None:
            # Before the view's own interactor style (priority 0), which may abort the event.
            self.addObserver(interactor, vtk.vtkCommand.LeftButtonPressEvent, self._onFlattenedViewPress, priority=1.0)
            self.addObserver(interactor, vtk.vtkCommand.LeftButtonReleaseEvent, self._onFlattenedViewRelease,
                             priority=1.0)
        self._flattenedViewInteractor = interactor

    def _onFlattenedViewPress(self, interactor, event) -> None:
        self._pressPosition = interactor.GetEventPosition()

    def _onFlattenedViewRelease(self, interactor, event) -> None:
        press, self._pressPosition = self._pressPosition, None
        x, y = interactor.GetEventPosition()
        if press is None or max(abs(x - press[0]), abs(y - press[1])) > WidgetSupport.CLICK_TOLERANCE_PIXELS:
            return  # a drag: window/level or pan
        interactionNode = slicer.app.applicationLogic().GetInteractionNode()
        if interactionNode is not None and interactionNode.GetCurrentInteractionMode() != interactionNode.ViewTransform:
            return  # a click that places a markups point
        sliceNode = self._flattenedSliceNode()
        if sliceNode is not None:
            self.jumpToFlattenedPoint(WidgetSupport.displayToWorld(sliceNode, x, y))

    def jumpToFlattenedPoint(self, point_World):
        """Moves the crosshair and the patient slice views to the 3D point of a point of view F (given in
        the flattened volume's frame); returns that 3D point, or None off the section."""
        p = self._parameterNode
        flattened = p.outputFlattenedVolume if p else None
        if flattened is None:
            return None
        try:
            pick = WidgetSupport.flattenedPointToPatient(flattened, point_World)
        except CurvedSectionsError as error:
            self._showStatus(str(error), error=True)
            return None
        i, j = pick.pixel_IJ
        if pick.point_RAS is None:
            self.ui.cursorLabel.text = _("Pixel ({i:.1f}, {j:.1f}) is not on the section.").format(i=i, j=j)
            return None
        x, y, z = (float(value) for value in pick.point_RAS)
        self._setCursorMarker(point_World)
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        self._settingCrosshair = True
        try:
            if crosshairNode is not None:
                crosshairNode.SetCrosshairRAS(x, y, z)
            slicer.modules.markups.logic().JumpSlicesToLocation(x, y, z, True, WidgetSupport.PATIENT_VIEW_GROUP)
        finally:
            self._settingCrosshair = False
        self.ui.cursorLabel.text = _("Pixel ({i:.1f}, {j:.1f}) is at R {x:.1f}, A {y:.1f}, S {z:.1f} mm.").format(
            i=i, j=j, x=x, y=y, z=z)
        return pick.point_RAS

    def _onCrosshairModified(self, crosshairNode, event) -> None:
        if not self._settingCrosshair:
            self._crosshairTimer.start()

    def _updateCursorFromCrosshair(self) -> None:
        """Shift + move in view F jumps the patient views; elsewhere the crosshair is marked on view F."""
        p = self._parameterNode
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        flattenedSlice = self._flattenedSliceNode()
        if p is None or p.outputFlattenedVolume is None or crosshairNode is None or flattenedSlice is None:
            return
        point = crosshairNode.GetCrosshairRAS()
        cursorSliceNode = crosshairNode.GetCursorPositionXYZ([0.0, 0.0, 0.0])
        if cursorSliceNode is not None and cursorSliceNode.GetID() == flattenedSlice.GetID():
            self.jumpToFlattenedPoint(point)  # the crosshair was set in view F: its point is in the flattened frame
            return
        flattenedPoint = WidgetSupport.patientPointToFlattenedWorld(
            p.outputFlattenedVolume, point, WidgetSupport.crosshairTolerance(p.outputFlattenedVolume))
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

    # --- Measuring on the flattened view ---------------------------------------------------

    def onMeasurementMarkupsChanged(self, markupsNode) -> None:
        if markupsNode is not None and markupsNode in self._sectionCurves():
            self._showStatus(_("{name} is an input of the section; measure with a markups placed on view F.").format(
                name=markupsNode.GetName()), error=True)
            self.ui.measurementMarkupsSelector.setCurrentNode(None)
            return
        self.ui.measurementPlaceWidget.setCurrentNode(markupsNode)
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
        try:
            reading = WidgetSupport.readMarkupsOnFlattened(flattened, markupsNode)
        except CurvedSectionsError as error:
            self.ui.measurementResultLabel.text = str(error)
            return
        self.ui.measurementResultLabel.text = self._measurementText(reading)

    @staticmethod
    def _measurementText(reading) -> str:
        if reading["kind"] == "incomplete":
            return _("Place a second point on view F.")
        if reading["kind"] == "length":
            text = _("Length in the image: {image:.2f} mm. Along the surface: {surface:.2f} mm ({difference:+.2%}).").format(
                image=reading["imageLengthMm"], surface=reading["surfaceLengthMm"], difference=reading["relativeDifference"])
            if not reading["alongPreservedOrientation"]:
                text += " " + _("A free-form flattening keeps lengths only along the image columns: the surface "
                                "length is the true one.")
            return text
        lines = []
        for point in reading["points"][:LISTED_POINTS]:
            i, j = point.pixel_IJ
            if point.point_RAS is None:
                lines.append(_("{label}: pixel ({i:.1f}, {j:.1f}) is not on the section").format(label=point.label, i=i, j=j))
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
        try:
            patientNode = Measurement.mapMarkupsToPatient(slicer.mrmlScene, p.outputFlattenedVolume, markupsNode)
        except CurvedSectionsError as error:
            self._showStatus(_("Cannot map {name} to the patient: {message}").format(
                name=markupsNode.GetName(), message=error), error=True)
            return
        self._hideInFlattenedView([patientNode])
        self._showStatus(_("Created {name} in the patient.").format(name=patientNode.GetName()))
