"""When a changed input recomputes a section: the one auto-update policy of the Slicer module and the web page.

The front end owns the timer (the module a single-shot QTimer, the web page its event loop's call_later) and
asks the policy at each change whether to (re)start it; the policy keeps the clock (injectable, for the tests).
Standard library only.
"""

from __future__ import annotations

import time

# Auto-update: a burst of changes (a dragged control point, a slider) is computed once, this long after
# the last change; while a point is dragged, sections that took longer than SLOW_UPDATE_SECONDS wait
# for the drag to end.
AUTO_UPDATE_DELAY_MS = 150
# A burst longer than this (a slider being dragged, a spin box held down) is computed meanwhile as well: once it
# has lasted this long, a change leaves a running timer running, so sections follow at most about this plus
# AUTO_UPDATE_DELAY_MS behind (sections that took longer than SLOW_UPDATE_SECONDS still wait for the burst's end).
AUTO_UPDATE_MAX_WAIT_MS = 150
# While a point is dragged, the section follows the mouse at most this long behind it (plus its computing).
DRAG_UPDATE_DELAY_MS = 50
SLOW_UPDATE_SECONDS = 0.5


class AutoUpdatePolicy:
    """Decides when a changed input recomputes the section; the front end owns the timer.

    Every change (re)starts the single-shot timer, so a burst of changes is computed once, delayMs after the
    last; a burst that goes on for longer than maxWaitMs (a slider being dragged) leaves the timer running from
    then on, so that the section follows it meanwhile (fast sections only; maxWaitMs 0, as the web page has it,
    makes every burst follow at the pace of the timer: the first change starts it, later ones ride along).
    While a control point is dragged, a change leaves a running timer running instead, so that the section
    follows the mouse, at most dragDelayMs behind it (a restart at every mouse move would wait for the mouse to
    stop), and the free-form sections computed then are previews (FreeformSectionParameters.preview); the full
    section follows when the drag ends. A section that took longer than slowSeconds last time is only computed
    when the drag ends.
    """

    def __init__(self, delayMs: int = AUTO_UPDATE_DELAY_MS, slowSeconds: float = SLOW_UPDATE_SECONDS,
                 dragDelayMs: int = DRAG_UPDATE_DELAY_MS, maxWaitMs: int = AUTO_UPDATE_MAX_WAIT_MS,
                 clock=time.monotonic):
        self.delayMs = delayMs
        self.maxWaitMs = maxWaitMs
        self._clock = clock
        self._burstStarted = None  # the clock's time of the first change not yet computed
        self.dragDelayMs = dragDelayMs
        self.slowSeconds = slowSeconds
        self.lastSeconds = 0.0
        self.pending = False
        self.previewShown = False  # the outputs hold a preview: the drag's end recomputes them
        self._dragged = set()

    @property
    def dragging(self) -> bool:
        return bool(self._dragged)

    @property
    def timerDelayMs(self) -> int:
        """The timer's interval for a start now: dragDelayMs while a point is dragged, delayMs otherwise."""
        return self.dragDelayMs if self.dragging else self.delayMs

    @property
    def preview(self) -> bool:
        """Whether a section computed now is a preview: while a control point is dragged."""
        return self.dragging

    def inputChanged(self, timerActive: bool = False) -> bool:
        """An input changed: True to (re)start the timer now; False to leave it as it is (while a point is
        dragged, or once a burst of changes has lasted maxWaitMs, a running timer keeps running) or to wait for
        the drag to end (slow sections)."""
        now = self._clock()
        if not self.pending or self._burstStarted is None:
            self._burstStarted = now
        self.pending = True
        if self.dragging and (timerActive or self.lastSeconds > self.slowSeconds):
            return False
        if (timerActive and not self.dragging and self.lastSeconds <= self.slowSeconds
                and (now - self._burstStarted) * 1000 >= self.maxWaitMs):
            return False  # a long burst: the running timer fires, the section follows it
        return True

    def dragStarted(self, key) -> None:
        self._dragged.add(key)

    def dragEnded(self, key) -> bool:
        """A drag ended: True to start the timer (a change is waiting, or the outputs hold a preview, and no
        other drag goes on)."""
        self._dragged.discard(key)
        return (self.pending or self.previewShown) and not self.dragging

    def started(self, preview: bool = False) -> None:
        self.pending = False
        self._burstStarted = None
        self.previewShown = preview

    def finished(self, seconds: float) -> None:
        self.lastSeconds = float(seconds)

    def cancel(self) -> None:
        self.pending = False
        self._burstStarted = None
