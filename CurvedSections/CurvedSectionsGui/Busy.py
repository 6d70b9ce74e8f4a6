"""The module shows that it is busy during any computation over BUSY_SECONDS (issue 21), and loses no input event.

- A computation expected to take longer (the last one did) shows a progress dialog with a Cancel button from its
  start; any other shows the wait cursor and a status message at once, and opens the dialog at its first progress
  report after BUSY_SECONDS, if it gets that far.
- While the dialog is shown, Qt handles the events between two stages of the computation (the dialog is not modal):
  a control point dragged, a slider moved or Apply clicked meanwhile is taken, not swallowed by a modal dialog, and
  the panel computes once more when the computation ends (ComputingMixin: the auto-update's pending change, a
  queued Apply). Before the dialog opens, events wait in Qt's queue and are handled right after the computation.
"""

import time

import qt

import slicer
from slicer.i18n import tr as _

BUSY_SECONDS = 0.5


class BusyIndicator:
    """with BusyIndicator(message, expectLong, callbackFactory) as busy: compute(progress=busy.progress).

    callbackFactory(progressDialog, message) gives the progress(fraction, stage) that moves the dialog on, lets Qt
    handle events and raises SectionCancelled after a click on Cancel (ComputingMixin._progressCallback)."""

    def __init__(self, message: str, expectLong: bool, callbackFactory, busySeconds: float = BUSY_SECONDS,
                 clock=time.perf_counter) -> None:
        self.message = message
        self.expectLong = expectLong
        self._callbackFactory = callbackFactory
        self.busySeconds = busySeconds
        self._clock = clock
        self._startTime = None
        self._callback = None
        self._cursorSet = False
        self.dialog = None

    def __enter__(self):
        self._startTime = self._clock()
        if self.expectLong:
            self._openDialog()
        else:
            qt.QApplication.setOverrideCursor(qt.Qt.WaitCursor)
            self._cursorSet = True
            slicer.util.showStatusMessage(self.message, 2000)
        return self

    def _openDialog(self) -> None:
        if self._cursorSet:  # no wait cursor over the Cancel button
            qt.QApplication.restoreOverrideCursor()
            self._cursorSet = False
        dialog = slicer.util.createProgressDialog(windowTitle=_("Curved Sections"), labelText=self.message, maximum=100)
        dialog.setCancelButtonText(_("Cancel"))
        # Not modal: a click on the panel or a view meanwhile is handled (and computed after), not swallowed.
        dialog.setWindowModality(qt.Qt.NonModal)
        dialog.show()
        self.dialog = dialog
        self._callback = self._callbackFactory(dialog, self.message)
        slicer.app.processEvents()

    @property
    def elapsedSeconds(self) -> float:
        return self._clock() - self._startTime if self._startTime is not None else 0.0

    def progress(self, fraction: float, stage: str) -> None:
        """The logic's progress callback: opens the dialog once the computation has lasted busySeconds."""
        if self.dialog is None and self.elapsedSeconds >= self.busySeconds:
            self._openDialog()
        if self._callback is not None:
            self._callback(fraction, stage)

    def __exit__(self, *exception) -> bool:
        if self._cursorSet:
            qt.QApplication.restoreOverrideCursor()
            self._cursorSet = False
        if self.dialog is not None:
            self.dialog.close()
            # Its parent is the main window (slicer.util.createProgressDialog): deleted, not one more hidden child
            # of it after each computation.
            self.dialog.deleteLater()
        return False
