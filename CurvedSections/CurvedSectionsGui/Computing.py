"""Computing the section in the module panel (a mixin of CurvedSectionsWidget: it uses the panel's ui,
parameter node and helpers): the inputs observed for auto-update, the auto-update timer, Apply, the progress
dialog with its Cancel button (Busy: shown during any computation over 0.5 s), and the messages of the status
label. No input event is lost: a change made or an Apply clicked during a computation computes once more after it,
also when it failed."""

import logging
import time
import traceback

import qt
import vtk

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.Errors import CurvedSectionsError, SectionCancelled
from CurvedSectionsLib.views import SectionInputs, WidgetSupport

from .Busy import BUSY_SECONDS, BusyIndicator
from .Parameters import SectionType

# Computations that took longer than this show a progress dialog (with a Cancel button) from the start the next
# time; the others show it once they have lasted as long (Busy).
LONG_COMPUTATION_SECONDS = BUSY_SECONDS


class ComputingMixin:
    """Auto-update (the inputs observed, the coalescing timer that WidgetSupport.AutoUpdatePolicy drives) and
    the computation with its progress dialog and messages."""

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
        return bool(p and p.autoUpdate and p.outputFlattenedVolume is not None and self._isShown())

    def _inputSignature(self):
        """What the section would be computed from now (parameter values and input nodes' states), or None."""
        p = self._parameterNode
        if p is None:
            return None
        return SectionInputs.inputSignature(WidgetSupport.computeKey(p), [p.inputVolume] + self._inputNodes())

    def _updateIfInputsChanged(self) -> None:
        """Edits made while the panel was hidden (control points moved in the Markups module, whose events
        it no longer observed) recompute when it is shown again, as they would have with it shown."""
        if self._lastInputSignature is not None and self._inputSignature() != self._lastInputSignature:
            self._inputChanged()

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
        if self._computing:  # Qt handles events between the stages of a computation shown as busy
            if not interactive:  # an Apply meanwhile: computed after this one
                self._queueAfterComputing(self.onApplyButton)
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
        self._lastInputSignature = self._inputSignature()
        expectLong = self.autoUpdatePolicy.lastSeconds > LONG_COMPUTATION_SECONDS or (freeform and not interactive)
        message = (_("Computing the free-form section through {count} curves...").format(count=len(self._sectionCurves()))
                   if freeform else _("Computing the ruled section..."))
        cancelled = False
        startTime = time.perf_counter()
        self._computing = True
        try:
            with BusyIndicator(message, expectLong, self._progressCallback) as busy:
                result = self.logic.computeSection(p, busy.progress, preview=preview)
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
            self._computeWhatCameMeanwhile(cancelled)
        self.computationCount += 1
        self._showResult(result)
        self._showStatus(self._resultSummary(result))
        return True

    def _queueAfterComputing(self, action) -> None:
        """A click (Apply, Compute) during a computation: action() runs when it ends, once."""
        if action not in self._queuedActions:
            self._queuedActions.append(action)

    def _computeWhatCameMeanwhile(self, cancelled: bool) -> None:
        """After a computation (also one that failed): the clicks queued meanwhile run, and a change made meanwhile
        (auto-update's pending change) recomputes; Cancel drops the changes but not a click queued after it."""
        queued, self._queuedActions = self._queuedActions, []
        for action in queued:
            qt.QTimer.singleShot(0, action)
        if self.onApplyButton not in queued and self.autoUpdatePolicy.pending and not cancelled \
                and self._canAutoUpdate():
            self._startAutoUpdateTimer()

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
                     "surface {area:.0f} mm², coverage {coverage:.0%}, {seconds:.2f} s.").format(
                count=summary["curveCount"], columns=columns, rows=rows, step=step, area=summary["surfaceAreaMm2"],
                coverage=summary["coverage"], seconds=result.seconds)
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
