"""The one auto-update policy of the Slicer module and the web page (AutoUpdate.AutoUpdatePolicy), with an injected
clock: when a change (re)starts the timer, when it rides along, and previews while a point is dragged."""

import math

from CurvedSectionsLib import AutoUpdate
from CurvedSectionsLib.AutoUpdate import AutoUpdatePolicy
from CurvedSectionsLib.views import WidgetSupport



def test_every_change_restarts_the_timer_while_sections_are_fast():
    policy = AutoUpdatePolicy()
    assert policy.delayMs == 150
    policy.finished(0.05)
    policy.dragStarted("curve")
    assert policy.inputChanged() and policy.pending
    policy.started()
    assert not policy.pending


def test_a_long_burst_of_changes_is_computed_meanwhile_as_a_dragged_slider_needs():
    """A debounce for short bursts (a value typed), a throttle once a burst has lasted maxWaitMs (a slider held
    and moved): the running timer is then left to fire, and the next burst starts after the section."""
    now = [0.0]
    policy = AutoUpdatePolicy(delayMs=150, maxWaitMs=300, clock=lambda: now[0])
    policy.finished(0.04)
    restarts = []
    for step in range(20):  # a change every 20 ms for 0.4 s
        now[0] = 0.02 * step
        restarts.append(policy.inputChanged(timerActive=step > 0))
    assert all(restarts[:15]) and not any(restarts[15:])  # restarted until 0.3 s into the burst, then left running
    policy.started()
    policy.finished(0.04)
    now[0] = 0.5
    assert policy.inputChanged(timerActive=False)  # the next change starts a new burst
    now[0] = 0.6
    assert policy.inputChanged(timerActive=True)  # 0.1 s into it: restarted again
    # slow sections keep waiting for the end of the burst
    policy.started()
    policy.finished(2.0)
    for step in range(20):
        now[0] = 1.0 + 0.02 * step
        assert policy.inputChanged(timerActive=step > 0)


def test_slow_sections_wait_for_the_end_of_the_drag():
    policy = AutoUpdatePolicy(slowSeconds=0.5)
    policy.finished(2.0)
    policy.dragStarted("curve A")
    policy.dragStarted("curve B")
    assert not policy.inputChanged() and policy.pending
    assert not policy.dragEnded("curve A")  # curve B is still dragged
    assert policy.dragEnded("curve B")
    assert policy.inputChanged()  # no drag: at once


def test_while_a_point_is_dragged_a_running_timer_keeps_running_and_sections_are_previews():
    """A throttle, not a debounce, while dragging: the section follows the mouse at most delayMs behind it."""
    policy = AutoUpdatePolicy()
    policy.finished(0.05)
    assert not policy.preview and policy.inputChanged(timerActive=True)  # no drag: every change restarts it
    assert policy.timerDelayMs == 150
    policy.dragStarted("curve")
    assert policy.preview and policy.timerDelayMs == 50
    assert policy.inputChanged(timerActive=False)  # the first change of the drag starts the timer
    assert not policy.inputChanged(timerActive=True) and policy.pending  # the next ones leave it running
    policy.started(preview=policy.preview)
    policy.finished(0.05)
    assert policy.previewShown and not policy.pending
    assert policy.dragEnded("curve")  # no change since, but the outputs hold a preview: the full section follows
    assert not policy.preview
    policy.started(preview=policy.preview)
    assert not policy.previewShown
    policy.dragStarted("curve")
    assert not policy.dragEnded("curve")  # nothing changed, no preview shown: nothing to compute


def test_a_drag_without_changes_computes_nothing_and_cancel_drops_a_pending_update():
    policy = AutoUpdatePolicy()
    policy.dragStarted(1)
    assert not policy.dragEnded(1)
    policy.inputChanged()
    policy.cancel()
    assert not policy.pending


def test_the_module_and_the_web_page_share_the_policy():
    assert WidgetSupport.AutoUpdatePolicy is AutoUpdate.AutoUpdatePolicy  # the widget's name of it
    source = (AutoUpdate.__file__.rsplit("CurvedSectionsLib", 1)[0] + "CurvedSectionsWeb/Controller.py")
    with open(source, encoding="utf-8") as file:
        text = file.read()
    assert "from CurvedSectionsLib.AutoUpdate import AutoUpdatePolicy" in text and "call_later" in text


def test_with_no_wait_every_burst_follows_the_timer_the_first_change_starts_it_later_ones_ride_along():
    """The web page's settings (maxWaitMs 0, slowSeconds inf): a throttle, never a debounce, and a drag is always
    followed, however long the last section took."""
    now = [0.0]
    policy = AutoUpdatePolicy(delayMs=30, dragDelayMs=30, maxWaitMs=0, slowSeconds=math.inf, clock=lambda: now[0])
    assert policy.inputChanged(timerActive=False)  # the first change starts the timer
    for step in range(1, 5):
        now[0] = 0.005 * step
        assert not policy.inputChanged(timerActive=True)  # the next ones ride along
    policy.started()
    policy.finished(3.0)  # a slow section
    policy.dragStarted("curve")
    assert policy.inputChanged(timerActive=False) and policy.timerDelayMs == 30  # followed all the same
    assert not policy.inputChanged(timerActive=True)
    policy.started(preview=True)
    assert policy.dragEnded("curve")  # the full section follows the preview
