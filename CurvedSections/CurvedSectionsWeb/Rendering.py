"""How the page's views render and stream their frames: once per change, one view at a time, each sent at once.

trame-slicer streams each view through trame-rca's image scheduler: a change renders the view and sends a quick
(quality 50) JPEG, then, once nothing has changed for five frame periods (0.17 s focused, 0.5 s not), renders it
again for a quality 90 one. In software rendering (a server has no GPU) every render is dear, and it runs on the
event loop the next mouse event waits for: a window/level drag, which changes every view, rendered each view twice
per step whenever the mouse paused. The views out of the mouse's focus stream at 10 frames a second: a change
waited up to 100 ms for their next frame period. And one change asks every view for a frame at once: trame-rca
rendered them all in one turn of the event loop and sent the pictures after the last, so that each view waited for
all five renders, and the next mouse event too.

Here (renderOnlyWhenAsked) a view renders only when something asked for a frame (a change, a resize); the still
frame comes once nothing asked for STILL_AFTER_SECONDS (never within a drag) and renders again, as trame-rca's did
(it shows what changed without asking). The views render in one lane (RenderLane): one frame at a time, encoded
and sent before the next view renders, the view under the mouse first, the still frames last; the event loop takes
the next mouse event between frames, and a request waits for no frame period. A frame's picture is sent (wslink
has written it) before the next view renders: otherwise it went out after that render. A view may render a
change's frame more cheaply (renderInteractively: the 3D view's translucent planes without order independent
transparency, at a lower resolution); its still frame renders in full.

A lower resolution (renderScale below 1): the window renders at that fraction of its size, its DPI scaled alike
(text keeps its size in the picture), and the picture goes out at that size: the page scales it up to the view
(the browser decodes a quarter of the pixels, and interpolates them). In software rendering the 3D view's cost
is mostly its pixels (its translucent slice planes fill it): at half size its raster work drops to a third.
Control point spheres, whose size Slicer derives from the view's millimetres per pixel, look twice as large in
those frames; the still frame is the full one.

The page's readouts (the W/L text, the value under the mouse) go out after the pictures of the change that moved
them (RenderLane.afterChangesSent): their page update in the browser (layout, paint) delayed those pictures.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time

# The frame rate of every view, focused or not (trame-slicer: target_fps, blur_fps); in the lane a change waits for
# no frame period (the rate counts only where the lane is not used).
FRAMES_PER_SECOND = 60.0
# A view's picture is sent again at a better quality (rendered again) once nothing changed for this long: never
# within a drag, whose steps each render a view once.
STILL_AFTER_SECONDS = 0.3
# Turns of the event loop a frame leaves its picture's push and send before the next view renders, at most: the
# push task takes the picture, wslink schedules its sending, then a task of its own writes it. With 3 turns the
# picture often went out only after the next view's render (tens of ms in software, the 3D view's 40 to 100).
SEND_TURNS = 20
# The wall clock of this many last frames of each view is kept (the status reports them: the browser test's figures).
RECENT_FRAMES = 200
# A page readout given to afterChangesSent waits for the views' pictures this long at most (a fast drag keeps them
# coming): the readouts follow a drag at least this often.
READOUT_WAIT_SECONDS = 0.25


class _BufferedWindow:
    """trame-rca's window of one view (RcaWindow), rendering only when a frame was asked for since the last one;
    a frame asked for nothing sends the last picture again."""

    def __init__(self, window):
        self._window = window
        self.renderRequested = True
        self._last = None
        self.setInteractive = None  # setInteractive(bool): the view's cheaper rendering for a change's frame
        self.renderScale = 1.0  # the fraction of the window's size the next frames render at (module doc)
        self.ignoringRequests = False  # while the window is resized for a frame at renderScale

    def __getattr__(self, name):
        return getattr(self._window, name)

    @property
    def img_cols_rows(self):
        if self.renderRequested or self._last is None:
            self.renderRequested = False
            # renders, then reads the buffer
            self._last = self._scaledFrame() if self.renderScale < 1.0 else self._window.img_cols_rows
        return self._last

    def _resize(self, window, size, dpi) -> None:
        """The window's size and DPI, the frames its resize event asks for dropped: the view shows the same."""
        self.ignoringRequests = True
        try:
            window.SetSize(*size)
            window.SetDPI(dpi)
        finally:
            self.ignoringRequests = False

    def _scaledFrame(self):
        """The frame rendered at renderScale of the window's size, sent at that size: the page shows a picture at
        its view's width, scaling a smaller one up (an img at width 100 %), and the view's mouse events carry the
        page's sizes, not the picture's. Returns what trame-rca's img_cols_rows does."""
        window = self._window._vtk_render_window
        size, dpi = tuple(window.GetSize()), window.GetDPI()
        self._resize(window, (max(1, round(size[0] * self.renderScale)), max(1, round(size[1] * self.renderScale))),
                     max(1, round(dpi * self.renderScale)))
        try:
            return self._window.img_cols_rows
        finally:
            self._resize(window, size, dpi)


class RenderLane:
    """The views' frames, one at a time: the view under the mouse (focusedTag) first, the others in turn, the still
    frames (a view's picture sent again at a better quality) last, unless their view changed meanwhile."""

    def __init__(self):
        self.focusedTag = None
        self._busy = False
        self._dispatching = False
        self._waiting: list = []  # (order, tag, still, scheduler, future)
        self._order = 0
        self._current = None  # the frame being rendered and sent: (order, tag, still, scheduler, future)
        self.schedulers: list = []  # every view's image scheduler in the lane
        self._readouts: dict = {}  # key -> the latest page update waiting for the pictures (afterChangesSent)
        self._readoutHandles: list = []
        self.sentEpochSeconds = collections.defaultdict(lambda: collections.deque(maxlen=RECENT_FRAMES))
        self.frameCounts = collections.defaultdict(lambda: {"change": 0, "still": 0})  # frames sent, by kind
        # each view's last frames of a change: (wall clock sent, wall clock its render began, render ms, encode ms,
        # JPEG bytes, columns, rows): a frame shows the changes made before its render began
        self.frameCosts = collections.defaultdict(lambda: collections.deque(maxlen=RECENT_FRAMES))

    def _priority(self, waiting) -> tuple:
        order, tag, still, scheduler, _ = waiting
        changed = scheduler._request_event.is_set()
        return (2 if still and not changed else 0 if tag == self.focusedTag else 1), order

    async def acquire(self, tag: str, scheduler, still: bool = False) -> None:
        """Waits for the lane. The views a change woke all ask in one turn of the event loop: the lane is handed
        over in the next one, to the first of them in order."""
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        self._order += 1
        self._waiting.append((self._order, tag, still, scheduler, future))
        if not self._busy and not self._dispatching:
            self._dispatching = True
            loop.call_soon(self._handOver)
        try:
            await future
        except asyncio.CancelledError:
            if future.done() and not future.cancelled():
                self.release()
            else:
                self._waiting = [waiting for waiting in self._waiting if waiting[-1] is not future]
            raise

    def release(self) -> None:
        self._busy = False
        self._current = None
        self._handOver()
        if self._readouts and self.changesSent():
            asyncio.get_running_loop().call_soon(self._writeReadouts)

    def _handOver(self) -> None:
        self._dispatching = False
        self._waiting = [waiting for waiting in self._waiting if not waiting[-1].done()]
        if self._busy or not self._waiting:
            return
        first = min(self._waiting, key=self._priority)
        self._waiting.remove(first)
        self._busy = True
        self._current = first
        first[-1].set_result(None)

    # --- Page readouts after the pictures ------------------------------------------------

    @staticmethod
    def _isStill(waiting) -> bool:
        return waiting[2] and not waiting[3]._request_event.is_set()

    def changesSent(self) -> bool:
        """Every picture of a change asked for so far is sent (still frames may still come)."""
        if self._current is not None and not self._isStill(self._current):
            return False
        if any(not self._isStill(waiting) for waiting in self._waiting):
            return False
        return not any(scheduler._request_event.is_set() for scheduler in self.schedulers)

    def afterChangesSent(self, key: str, write) -> None:
        """Calls write once the views' pictures of the changes made so far are sent, or READOUT_WAIT_SECONDS
        from now at the latest; a later write of the same key replaces it. A readout of the page (the W/L text,
        the value under the mouse) goes out after the pictures a drag step changed, not before them: in the
        browser its page update (layout, paint) delayed them by 20 to 40 ms. Without a running event loop (a test
        driving the app directly) write is called at once."""
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            write()
            return
        first = not self._readouts
        self._readouts[key] = write
        if first:  # the views a change wakes ask for their frames after this turn of the event loop
            self._readoutHandles = [loop.call_soon(self._writeReadoutsIfSent),
                                    loop.call_later(READOUT_WAIT_SECONDS, self._writeReadouts)]

    def _writeReadoutsIfSent(self) -> None:
        if self.changesSent():
            self._writeReadouts()

    def _writeReadouts(self) -> None:
        for handle in self._readoutHandles:
            handle.cancel()
        self._readoutHandles = []
        readouts, self._readouts = self._readouts, {}
        for key, write in readouts.items():
            try:
                write()
            except Exception:  # a readout never breaks the frames
                logging.exception("CurvedSections web: the page readout %s failed", key)


async def _renderInLane(scheduler, lane: RenderLane, tag: str) -> None:
    """trame-rca's RcaImageRenderScheduler._render, each frame in the lane and sent before the lane goes on: the
    quick frame of a change, then the still one once nothing asked for a frame for STILL_AFTER_SECONDS."""
    interactive, still = scheduler._interactive_quality, scheduler._still_quality
    while not scheduler._is_closing:
        await scheduler._request_event.wait()
        if scheduler._is_closing:
            break
        stillFrame = False
        while not scheduler._is_closing:
            await lane.acquire(tag, scheduler, stillFrame)
            try:
                stillFrame = stillFrame and not scheduler._request_event.is_set()
                if not stillFrame:  # a change's frame: what asked for one until now is in it
                    scheduler._request_event.clear()
                    started = time.monotonic()
                else:  # rendered again: it shows what changed without asking (trame-rca's still frames did)
                    scheduler._rca.renderRequested = True
                if scheduler._rca.setInteractive is not None:
                    scheduler._rca.setInteractive(not stillFrame)
                cost = await _sendFrame(scheduler, still if stillFrame else interactive)
                if not stillFrame:
                    lane.frameCosts[tag].append((time.time(),) + cost)
                lane.sentEpochSeconds[tag].append(time.time())
                lane.frameCounts[tag]["still" if stillFrame else "change"] += 1
            finally:
                lane.release()
            if stillFrame or interactive == still:
                await asyncio.sleep(max(0.0, scheduler._target_period_s - (time.monotonic() - started)))
                break
            stillFrame = await _nothingAskedFor(scheduler)


async def _nothingAskedFor(scheduler) -> bool:
    """Nothing asked for a frame for STILL_AFTER_SECONDS (a request ends the wait at once: trame-rca's
    _wait_for_still looked at the requests once a frame period, and cleared them first, losing one made while the
    frame was sent)."""
    try:
        await asyncio.wait_for(scheduler._request_event.wait(), STILL_AFTER_SECONDS)
    except asyncio.TimeoutError:
        return True
    return False


async def _sendFrame(scheduler, quality: int) -> tuple:
    """trame-rca's _render_frame, awaiting the picture's encoding, then the push task's sending it; returns what
    it cost: (wall clock its render began, render ms, encode ms, bytes, columns, rows)."""
    startedEpoch, started = time.time(), time.perf_counter()
    pixels, columns, rows = scheduler._rca.img_cols_rows  # renders only when asked (_BufferedWindow)
    rendered = time.perf_counter()
    future = asyncio.get_running_loop().run_in_executor(scheduler._encode_pool, scheduler._rca_encoder.encode,
                                                        pixels, columns, rows, quality)
    scheduler._push_queue.put_nowait(future)
    await asyncio.wait([future])
    encoded = time.perf_counter()
    await _untilSent(scheduler)
    size = len(future.result()[0]) if not future.exception() else 0
    return startedEpoch, 1000.0 * (rendered - started), 1000.0 * (encoded - rendered), size, columns, rows


async def _untilSent(scheduler) -> None:
    """Until the connection has written what it was sending (wslink's network monitor counts the messages being
    sent; the picture's push counted in it before the frame's task resumes), SEND_TURNS turns at most."""
    streamer = getattr(getattr(scheduler._push_callback, "__self__", None), "streamer", None)
    monitor = getattr(getattr(streamer, "coreServer", None), "network_monitor", None)
    for turn in range(SEND_TURNS):
        await asyncio.sleep(0)
        if monitor is not None and turn >= 1 and monitor.pending <= 0:
            return


def renderInteractively(view, setInteractive, renderScale=None) -> bool:
    """setInteractive(True) before each frame of a change of the view, (False) before its still frame: a cheaper
    rendering while a drag goes on (the still frame shows the full one); a change's frame renders at renderScale()
    of the view's size (module doc; None: in full). False where the view is not buffered."""
    window = getattr(getattr(getattr(view, "_scheduled_render", None), "_scheduler", None), "_rca", None)
    if not isinstance(window, _BufferedWindow):
        return False

    def setInteractiveAndScale(interactive: bool) -> None:
        window.renderScale = float(renderScale()) if interactive and renderScale is not None else 1.0
        setInteractive(interactive)
    window.setInteractive = setInteractiveAndScale
    return True


def renderOnlyWhenAsked(view, lane: RenderLane | None = None) -> bool:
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
    if lane is not None and scheduler not in lane.schedulers:
        lane.schedulers.append(scheduler)
    schedule = type(scheduler).schedule_render.__get__(scheduler)

    def scheduleRender(*args):
        if buffered.ignoringRequests:
            return
        buffered.renderRequested = True
        schedule(*args)
    scheduler.schedule_render = scheduleRender
    if lane is not None and hasattr(scheduler, "_render_task") and hasattr(scheduler, "_wait_for_still"):
        from trame.app import asynchronous

        tag = view.get_singleton_tag()
        scheduler._render_task.cancel()
        scheduler._render_task = asynchronous.create_task(_renderInLane(scheduler, lane, tag))
        for event in ("MouseMoveEvent", "LeftButtonPressEvent", "MouseWheelForwardEvent", "MouseWheelBackwardEvent"):
            view.interactor().AddObserver(event, lambda *_: setattr(lane, "focusedTag", tag), 200.0)
    return True
