"""The link between view F and the patient views (CurvedSectionsLib.views.FlattenedViewLink) on real MRML
and a real VTK interactor: clicks in F, the crosshair's frame decided from where its change came, and
nothing observed between stop() and start() (the module panel hidden)."""

import numpy as np
import pytest
import slicer
import vtk

from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.views.FlattenedViewLink import FlattenedViewLink, crosshairSetInView


class Recorder:
    def __init__(self):
        self.clicks = []
        self.crosshairMoves = []

    def onClick(self, point_World):
        self.clicks.append(np.asarray(point_World, dtype=float))

    def onCrosshairMoved(self, point, inFlattenedFrame):
        self.crosshairMoves.append((np.asarray(point, dtype=float), inFlattenedFrame))


def aSliceView(scene, name):
    sliceNode = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName(name)
    sliceNode.SetDimensions(640, 360, 1)
    sliceNode.SetFieldOfView(320.0, 180.0, 1.0)
    sliceNode.UpdateMatrices()
    return sliceNode


@pytest.fixture
def views(a_scene):
    """(scene, crosshair node, view F, view Red, F's interactor, interaction node, recorder, started link)."""
    crosshairNode = a_scene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
    if crosshairNode is None:
        crosshairNode = slicer.vtkMRMLCrosshairNode()
        crosshairNode.SetSingletonTag("default")
        a_scene.AddNode(crosshairNode)
    flattened = aSliceView(a_scene, WidgetSupport.FLATTENED_VIEW_NAME)
    red = aSliceView(a_scene, "Red")
    red.SetOrientationToSagittal()
    interactor = vtk.vtkGenericRenderWindowInteractor()
    interactor.SetInteractorStyle(None)  # F's own style is Slicer's; only the link observes it here
    interactionNode = a_scene.GetFirstNodeByClass("vtkMRMLInteractionNode")
    interactionNode.SetCurrentInteractionMode(interactionNode.ViewTransform)
    recorder = Recorder()
    link = FlattenedViewLink(recorder.onClick, recorder.onCrosshairMoved)
    link.start(crosshairNode, flattened, interactor, interactionNode)
    yield a_scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link
    link.stop()


def click(interactor, x, y, releaseAt=None):
    interactor.SetEventPosition(x, y)
    interactor.InvokeEvent(vtk.vtkCommand.LeftButtonPressEvent)
    interactor.SetEventPosition(*(releaseAt or (x, y)))
    interactor.InvokeEvent(vtk.vtkCommand.LeftButtonReleaseEvent)


def shiftMoveIn(crosshairNode, sliceNode, x, y):
    """What Slicer does on Shift + mouse move in a slice view: the interactor style sets the cursor to the
    view and display position, then the slice intersection widget puts the crosshair at its world point."""
    crosshairNode.SetCursorPositionXYZ([float(x), float(y), 0.0], sliceNode)
    crosshairNode.SetCrosshairRAS(*WidgetSupport.displayToWorld(sliceNode, x, y))


def test_a_click_in_the_flattened_view_reports_its_point_and_a_drag_or_a_placement_does_not(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    click(interactor, 100, 50)
    assert len(recorder.clicks) == 1
    np.testing.assert_allclose(recorder.clicks[0], WidgetSupport.displayToWorld(flattened, 100, 50))
    click(interactor, 100, 50, releaseAt=(100 + WidgetSupport.CLICK_TOLERANCE_PIXELS + 1, 50))  # a drag
    interactionNode.SetCurrentInteractionMode(interactionNode.Place)
    click(interactor, 100, 50)  # places a markups point
    assert len(recorder.clicks) == 1


def test_after_stop_clicks_and_crosshair_moves_are_not_observed_and_start_restores_them(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    link.stop()
    assert not link.observing and not link.active
    assert not interactor.HasObserver(vtk.vtkCommand.LeftButtonPressEvent)
    assert not interactor.HasObserver(vtk.vtkCommand.LeftButtonReleaseEvent)
    click(interactor, 100, 50)
    shiftMoveIn(crosshairNode, red, 200, 100)
    assert recorder.clicks == [] and recorder.crosshairMoves == []
    link.start(crosshairNode, flattened, interactor, interactionNode)
    link.start(crosshairNode, flattened, interactor, interactionNode)  # again (a layout change): observed once
    click(interactor, 100, 50)
    shiftMoveIn(crosshairNode, red, 210, 100)
    assert len(recorder.clicks) == 1 and len(recorder.crosshairMoves) == 1


def test_the_crosshair_set_in_the_flattened_view_stays_in_its_frame_wherever_the_mouse_goes_after(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    shiftMoveIn(crosshairNode, flattened, 300, 120)
    # The mouse moves on to the Red view before the front end gets to the change.
    crosshairNode.SetCursorPositionXYZ([20.0, 30.0, 0.0], red)
    assert len(recorder.crosshairMoves) == 1
    point, inFlattenedFrame = recorder.crosshairMoves[0]
    assert inFlattenedFrame
    np.testing.assert_allclose(point, WidgetSupport.displayToWorld(flattened, 300, 120))


def test_the_crosshair_set_elsewhere_is_a_patient_point_even_with_the_mouse_over_the_flattened_view(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    shiftMoveIn(crosshairNode, red, 200, 100)  # in a patient view
    crosshairNode.SetCursorPositionXYZ([50.0, 60.0, 0.0], flattened)  # the mouse over F
    crosshairNode.SetCrosshairRAS(12.0, -30.0, 45.0)  # a script, or a jump from the Markups module
    crosshairNode.SetCursorPositionRAS([1.0, 2.0, 3.0])  # the 3D view: no slice view
    crosshairNode.SetCrosshairRAS(1.0, 2.0, 3.0)
    assert [inFlattened for _point, inFlattened in recorder.crosshairMoves] == [False, False, False]
    np.testing.assert_allclose(recorder.crosshairMoves[1][0], [12.0, -30.0, 45.0])


def test_the_module_moving_the_crosshair_itself_is_not_reported(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    with link.movingCrosshair():
        crosshairNode.SetCrosshairRAS(5.0, 6.0, 7.0)
    crosshairNode.SetCrosshairThickness(crosshairNode.Thick)  # not a move
    assert recorder.crosshairMoves == []
    crosshairNode.SetCrosshairRAS(5.0, 6.0, 8.0)
    assert len(recorder.crosshairMoves) == 1


def test_crosshair_set_in_view_needs_that_view_and_its_cursor_point(views):
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    shiftMoveIn(crosshairNode, flattened, 10, 20)
    assert crosshairSetInView(crosshairNode, flattened)
    assert not crosshairSetInView(crosshairNode, red)
    assert not crosshairSetInView(crosshairNode, None)
    crosshairNode.SetCursorPositionInvalid()
    assert not crosshairSetInView(crosshairNode, flattened)


def test_the_crosshair_set_in_a_view_of_the_straightened_volume_is_not_taken_for_a_patient_point(views):
    """Views X and L show the straightened volume in its own frame: Shift + move there is no patient point."""
    scene, crosshairNode, flattened, red, interactor, interactionNode, recorder, link = views
    across = aSliceView(scene, "CurvedSectionsStraightened")
    link.start(crosshairNode, flattened, interactor, interactionNode, [across, None])
    shiftMoveIn(crosshairNode, across, 200, 100)
    assert recorder.crosshairMoves == []
    shiftMoveIn(crosshairNode, red, 200, 100)  # a patient view: reported, a patient point
    assert len(recorder.crosshairMoves) == 1 and not recorder.crosshairMoves[0][1]
    np.testing.assert_allclose(recorder.crosshairMoves[0][0], WidgetSupport.displayToWorld(red, 200, 100))
    link.stop()
    link.start(crosshairNode, flattened, interactor, interactionNode)  # without them: reported as before
    shiftMoveIn(crosshairNode, across, 220, 100)
    assert len(recorder.crosshairMoves) == 2
