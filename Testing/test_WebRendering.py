"""The page's views render once per change, in one lane (CurvedSectionsWeb/Rendering.py), on the app built in this
process (trame-slicer's views and trame-rca's streams, no browser): the renders each view makes for a
window/level step and for a slice view's step (a wheel step), counted on their render windows."""

from __future__ import annotations

import asyncio
import time

import pytest

pytest.importorskip("trame_slicer")

SETTLE_SECONDS = 1.0  # longer than a still frame's wait (Rendering.STILL_AFTER_SECONDS)
FRAME_SECONDS = 0.2  # time for every view's frame, shorter than the still frame's wait


def _runApp(body):
    from trame.app import get_server

    from CurvedSectionsWeb.App import CurvedSectionsWebApp
    from CurvedSectionsWeb.Server import _quietVtk, volumeLoader

    _quietVtk()

    async def main():
        app = CurvedSectionsWebApp(volumeLoader(None), server=get_server("rendering-test", client_type="vue3"))
        curve = app.controller.addCurve()
        for r, a in [[32, 44], [15, 25], [-20, -30], [-40, -45]]:
            curve.AddControlPoint(r, a, 11.0)
        app.controller.update()
        await asyncio.sleep(SETTLE_SECONDS)
        return await body(app)
    return asyncio.run(main())


async def _rendersOf(app, change, seconds=FRAME_SECONDS):
    before = dict(app.renderCounts)
    change()
    await asyncio.sleep(seconds)
    return {tag: app.renderCounts[tag] - before[tag] for tag in before}


def test_a_window_level_step_renders_each_view_once_the_view_under_the_mouse_first_then_a_still_frame():
    from CurvedSectionsWeb import Rendering

    async def body(app):
        app.renderLane.focusedTag = "Flattened"
        window, level = app.windowLevelLink.windowLevel()
        sentBefore = {tag: len(sent) for tag, sent in app.renderLane.sentEpochSeconds.items()}
        step = await _rendersOf(app, lambda: app.windowLevelLink.setWindowLevel(window + 50.0, level))
        firstSent = {tag: app.renderLane.sentEpochSeconds[tag][sentBefore.get(tag, 0)] for tag in step}
        still = await _rendersOf(app, lambda: None, SETTLE_SECONDS)
        steps = await _rendersOf(app, lambda: [app.windowLevelLink.setWindowLevel(window + 50.0 + k, level)
                                               for k in range(1, 6)])
        return step, firstSent, still, steps

    step, firstSent, still, steps = _runApp(body)
    assert step == {tag: 1 for tag in step}, step  # every view shows the W/L, each rendered once
    assert min(firstSent, key=firstSent.get) == "Flattened"  # the view under the mouse first
    assert still == {tag: 1 for tag in still}, still  # the still frame: once, after STILL_AFTER_SECONDS
    assert Rendering.STILL_AFTER_SECONDS < SETTLE_SECONDS
    assert steps == {tag: 1 for tag in steps}, steps  # five steps at once: one render each (coalesced)


def test_a_slice_view_step_renders_that_view_and_the_3d_view_only():
    async def body(app):
        sliceNode = app.sliceViews["Red"].get_view_node()
        offset = sliceNode.GetSliceOffset()
        return await _rendersOf(app, lambda: sliceNode.SetSliceOffset(offset + 2.0))

    rendered = _runApp(body)
    # the 3D view shows the axial plane, which moved; the other views show nothing that moved
    assert rendered == {"Red": 1, "ThreeD": 1, "Green": 0, "Yellow": 0, "Flattened": 0}, rendered


def _threeDFrames(app):
    """The 3D view's renders, as (width, height, dpi) of its window when each began."""
    from vtkmodules.vtkCommonCore import vtkCommand

    window = app.threeDView.render_window()
    frames = []
    window.AddObserver(vtkCommand.StartEvent, lambda *_: frames.append((*window.GetSize(), window.GetDPI())))
    return window, frames


def test_the_3d_view_renders_a_window_level_step_at_half_size_and_in_full_once_it_is_still():
    import numpy as np

    from CurvedSectionsWeb import App

    async def body(app):
        window, frames = _threeDFrames(app)
        size, dpi = tuple(window.GetSize()), window.GetDPI()
        buffered = app.threeDView._scheduled_render._scheduler._rca
        w, level = app.windowLevelLink.windowLevel()
        step = await _rendersOf(app, lambda: app.windowLevelLink.setWindowLevel(w + 50.0, level))
        changeFrame = buffered._last[0].copy()
        stepFrames = list(frames)
        await asyncio.sleep(SETTLE_SECONDS)
        stillFrame = buffered._last[0].copy()
        frames.clear()
        camera = app.threeDView.renderer().GetActiveCamera()
        turned = await _rendersOf(app, lambda: (camera.Azimuth(2.0), app.threeDView.schedule_render()))
        return size, dpi, tuple(window.GetSize()), window.GetDPI(), step, stepFrames, changeFrame, stillFrame, \
            turned, list(frames)

    size, dpi, sizeAfter, dpiAfter, step, stepFrames, changeFrame, stillFrame, turned, turnedFrames = _runApp(body)
    scale = App.THREED_CHANGE_RENDER_SCALE
    assert scale == 0.5
    # the step's frame: one render at the scaled size and DPI (its resize asked for no other frame), then the still
    # frame in full; the window is left as it was
    assert step["ThreeD"] == 1
    assert stepFrames == [(round(size[0] * scale), round(size[1] * scale), round(dpi * scale))], stepFrames
    assert (sizeAfter, dpiAfter) == (size, dpi)
    # the step's picture is the half-size one (the page scales it up), and shows what the full frame shows at
    # half its pixels (the same framing: a transposed or shifted picture differs by tens of grey levels on average)
    assert changeFrame.shape == (round(size[1] * scale), round(size[0] * scale), 3)
    assert stillFrame.shape == (size[1], size[0], 3)
    difference = np.abs(changeFrame.astype(float) - stillFrame[::2, ::2].astype(float)).mean()
    assert difference < 6.0, difference
    # a change other than the window/level (the camera turned) renders in full
    assert turned["ThreeD"] == 1 and turnedFrames[0] == (*size, dpi), turnedFrames


def test_the_page_readouts_follow_the_pictures_and_the_slider_waits_for_the_drag_to_pause():
    from CurvedSectionsWeb import Rendering, WindowLevel

    async def body(app):
        controls = app.windowLevelControls
        written = {"text": [], "slider": []}
        writeText, writeSlider = controls._writeText, controls._writeSlider
        controls._writeText = lambda *a: (written["text"].append(time.time()), writeText(*a))
        controls._writeSlider = lambda *a: (written["slider"].append(time.time()), writeSlider(*a))
        w, level = app.windowLevelLink.windowLevel()
        sentBefore = {tag: len(sent) for tag, sent in app.renderLane.sentEpochSeconds.items()}
        changedAt = time.time()
        await _rendersOf(app, lambda: app.windowLevelLink.setWindowLevel(w + 50.0, level))
        firstSent = {tag: app.renderLane.sentEpochSeconds[tag][sentBefore.get(tag, 0)] for tag in sentBefore}
        afterFirst = {key: list(times) for key, times in written.items()}
        secondAt = time.time()
        await _rendersOf(app, lambda: app.windowLevelLink.setWindowLevel(w + 80.0, level))
        afterSecond = {key: list(times) for key, times in written.items()}
        await asyncio.sleep(SETTLE_SECONDS)
        return changedAt, firstSent, afterFirst, secondAt, afterSecond, dict(written), app.state.cs_wlText, \
            list(controls.typedState.data.value), app.windowLevelLink.windowLevel()

    changedAt, firstSent, afterFirst, secondAt, afterSecond, written, text, sliderValue, (window, level) = \
        _runApp(body)
    # the text: written once every view's picture of the step was sent, and within the readout's longest wait
    assert len(afterFirst["text"]) == 1
    assert afterFirst["text"][0] >= max(firstSent.values())
    assert afterFirst["text"][0] - changedAt < Rendering.READOUT_WAIT_SECONDS + FRAME_SECONDS
    # the slider: at once after a pause, later (SLIDER_SETTLE_SECONDS) for a change that follows within it
    assert len(afterFirst["slider"]) == 1 and afterFirst["slider"][0] - changedAt < FRAME_SECONDS
    assert len(afterSecond["text"]) == 2 and len(afterSecond["slider"]) == 1
    assert len(written["slider"]) == 2 and written["slider"][1] - secondAt >= WindowLevel.SLIDER_SETTLE_SECONDS
    # both end on the last W/L
    assert text.startswith(f"W {window:.0f} / L {level:.0f}")
    assert sliderValue == [level - window / 2.0, level + window / 2.0]


def test_a_readout_waits_for_a_view_that_keeps_asking_for_frames_at_most_its_longest_wait():
    from CurvedSectionsWeb import Rendering

    class Scheduler:  # a view whose frame is always asked for (a fast drag)
        _request_event = asyncio.Event()

    lane = Rendering.RenderLane()
    written = []
    lane.afterChangesSent("now", lambda: written.append("without a loop"))  # a test driving the app: at once
    assert written == ["without a loop"]

    async def main():
        Scheduler._request_event.set()
        lane.schedulers.append(Scheduler)
        started = time.monotonic()
        lane.afterChangesSent("probe", lambda: written.append(("first", time.monotonic() - started)))
        lane.afterChangesSent("probe", lambda: written.append(("latest", time.monotonic() - started)))
        await asyncio.sleep(Rendering.READOUT_WAIT_SECONDS / 2)
        pending = list(written)
        await asyncio.sleep(Rendering.READOUT_WAIT_SECONDS)
        Scheduler._request_event.clear()
        lane.afterChangesSent("text", lambda: written.append(("idle", time.monotonic() - started)))
        await asyncio.sleep(0.01)
        return pending
    pending = asyncio.run(main())
    assert pending == ["without a loop"]  # the view still asks: the readout waits
    (_, latest), (_, idle) = written[1], written[2]
    assert written[1][0] == "latest" and written[2][0] == "idle" and len(written) == 3  # the latest of a key only
    assert Rendering.READOUT_WAIT_SECONDS <= latest < Rendering.READOUT_WAIT_SECONDS + 0.1
    assert idle < 1.5 * Rendering.READOUT_WAIT_SECONDS + 0.05  # nothing asked for a frame: at the next turn
