"""The page's views render once per change, in one lane (CurvedSectionsWeb/Rendering.py), on the app built in this
process (trame-slicer's views and trame-rca's streams, no browser): the renders each view makes for a
window/level step and for a slice view's step (a wheel step), counted on their render windows."""

from __future__ import annotations

import asyncio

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
