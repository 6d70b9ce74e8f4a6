"""How the page's views render and stream their frames: once per change, never again for the same picture.

trame-slicer streams each view through trame-rca's image scheduler: a change renders the view and sends a quick
(quality 50) JPEG, then, once nothing has changed for five frame periods, renders the view again to send it at
quality 90. In software rendering (a server has no GPU) that second render costs as much as the first, on the
event loop the next mouse event waits for: a window/level drag, which changes every view, rendered each view twice
per step. Here the second frame re-encodes the picture the view already has (its render window's buffer), and a
view renders only when something asked for it (a change, a resize).

The views out of the mouse's focus stream at trame-slicer's "blur" rate (10 frames a second): a change waited up
to 100 ms for their next frame period. They stream at the focused rate here (FRAMES_PER_SECOND both), which costs
nothing when nothing changes: the scheduler renders only on request.
"""

from __future__ import annotations

import logging

# The frame rate of every view, focused or not (trame-slicer: target_fps, blur_fps). A change waits at most one
# frame period for the view's next frame.
FRAMES_PER_SECOND = 60.0


class _BufferedWindow:
    """trame-rca's window of one view (RcaWindow), rendering only when a frame was asked for since the last one;
    the other frames read the picture the render window holds."""

    def __init__(self, window):
        self._window = window
        self.renderRequested = True
        self._last = None

    def __getattr__(self, name):
        return getattr(self._window, name)

    @property
    def img_cols_rows(self):
        if self.renderRequested or self._last is None:
            self.renderRequested = False
            self._last = self._window.img_cols_rows  # renders, then reads the buffer
        return self._last


def renderOnlyWhenAsked(view) -> bool:
    """The view's stream renders once per change (see the module's doc); False where the view does not stream
    through trame-rca's image scheduler (another trame-slicer version): it then renders as it did."""
    strategy = getattr(view, "_scheduled_render", None)
    scheduler = getattr(strategy, "_scheduler", None)
    window = getattr(scheduler, "_rca", None)
    if window is None or not hasattr(scheduler, "schedule_render") or not hasattr(window, "img_cols_rows"):
        logging.info("CurvedSections web: the %s view's frames are not buffered (no trame-rca image scheduler)",
                     view.get_singleton_tag())
        return False
    buffered = window if isinstance(window, _BufferedWindow) else _BufferedWindow(window)
    scheduler._rca = buffered
    schedule = type(scheduler).schedule_render.__get__(scheduler)

    def scheduleRender(*args):
        buffered.renderRequested = True
        schedule(*args)
    scheduler.schedule_render = scheduleRender
    return True
