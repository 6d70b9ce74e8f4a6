"""The page's cross-sections, rotational series and curve from segmentation without a browser (CrossSectionView,
SegmentationCurveAction) on real MRML, against a straight tilted tube of known radius. The page in a browser is
Testing/test_WebCrossSections.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml.MrmlAdapters import addVolumeFromArray, createScene
from CurvedSectionsWeb.Controller import SectionController
from CurvedSectionsWeb.CrossSectionView import CrossSectionBrowser, RotationPlayer, planePicture, wrappedRotationDeg
from CurvedSectionsWeb.SegmentationCurveAction import SegmentationCurveAction, labelItems
from test_WebController import ImmediateSchedule  # Testing/ is on the path (pytest's rootdir)

TUBE_RADIUS_MM = 6.0
TUBE_CENTRE_RAS = np.array([3.0, -2.0, 0.0])  # the axis passes here
TUBE_DIRECTION_RAS = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
TUBE_HU, BACKGROUND_HU = 400.0, 0.0
TUBE_THRESHOLD_HU = 0.5 * (TUBE_HU + BACKGROUND_HU)
MARKER_OFFSET_MM, MARKER_RADIUS_MM = 12.0, 3.0
BACKGROUND_HU_PER_MM = 3.0


def tubeArrays(spacingMm: float = 1.0, size=(40, 40, 70)):
    """(volume HU [k, j, i], label map, ijkToRas): a straight tube along TUBE_DIRECTION_RAS through TUBE_CENTRE_RAS,
    its wall a linear ramp one voxel wide centred on TUBE_RADIUS_MM (the threshold halfway is the radius), and its
    voxels within the radius as label 1; a ball of MARKER_RADIUS_MM beside it (in the volume only), 20 mm up the
    axis; a background of BACKGROUND_HU_PER_MM across the axis."""
    columns, rows, slices = size
    origin = TUBE_CENTRE_RAS - spacingMm * (np.array([columns, rows, slices]) - 1) / 2.0
    ijkToRas = np.diag([spacingMm, spacingMm, spacingMm, 1.0])
    ijkToRas[:3, 3] = origin
    k, j, i = np.meshgrid(np.arange(slices), np.arange(rows), np.arange(columns), indexing="ij")
    points = origin + spacingMm * np.stack([i, j, k], axis=-1)
    offsets = points - TUBE_CENTRE_RAS
    along = offsets @ TUBE_DIRECTION_RAS
    distance = np.linalg.norm(offsets - along[..., None] * TUBE_DIRECTION_RAS, axis=-1)
    ramp = np.clip(0.5 - (distance - TUBE_RADIUS_MM) / spacingMm, 0.0, 1.0)
    # a bright ball beside the tube, not in the label map: ruled sections at different rotations differ
    ball = np.linalg.norm(offsets - (20.0 * TUBE_DIRECTION_RAS + [MARKER_OFFSET_MM, 0.0, 0.0]), axis=-1)
    ramp = np.maximum(ramp, np.clip(0.5 - (ball - MARKER_RADIUS_MM) / spacingMm, 0.0, 1.0))
    # and the background brighter to one side: the tube's sections at different rotations differ in grey
    side = np.cross(TUBE_DIRECTION_RAS, [0.0, 1.0, 0.0])
    background = BACKGROUND_HU + BACKGROUND_HU_PER_MM * (offsets @ (side / np.linalg.norm(side)))
    volume = (background + (TUBE_HU - background) * ramp).astype(np.int16)
    labels = (distance <= TUBE_RADIUS_MM).astype(np.uint8)
    return volume, labels, ijkToRas


def distancesToTubeAxis(points_RAS) -> np.ndarray:
    offsets = np.asarray(points_RAS, float) - TUBE_CENTRE_RAS
    along = offsets @ TUBE_DIRECTION_RAS
    return np.linalg.norm(offsets - along[:, None] * TUBE_DIRECTION_RAS, axis=1)


@pytest.fixture(scope="module")
def tube():
    return tubeArrays()


@pytest.fixture
def tube_controller(tube):
    scene = createScene()
    volume, labels, ijkToRas = tube
    volumeNode = addVolumeFromArray(scene, volume, ijkToRas, "Tube")
    labelmapNode = addVolumeFromArray(scene, labels, ijkToRas, "tube-labels", labelmap=True)
    schedule = ImmediateSchedule()
    controller = SectionController(scene, volumeNode, schedule=schedule)
    controller.schedule = schedule
    controller.labelmapNode = labelmapNode
    return controller


def axisPoints(fromMm: float, toMm: float, count: int = 4) -> np.ndarray:
    return TUBE_CENTRE_RAS + np.linspace(fromMm, toMm, count)[:, None] * TUBE_DIRECTION_RAS


def test_the_curve_from_a_tube_segmentation_lies_on_its_axis_and_undo_removes_it(tube_controller):
    controller = tube_controller
    action = SegmentationCurveAction(controller)
    assert labelItems(controller.labelmapNode) == [{"title": "label 1", "value": 1}]
    node = action.createCurve(controller.labelmapNode, 1)
    assert controller.curveNodes == [node] and controller.activeCurveNode is node
    assert node.GetName() == "tube-labels-1-centerline"
    points = np.array([node.GetNthControlPointPositionWorld(k) for k in range(node.GetNumberOfControlPoints())])
    assert len(points) >= 2
    assert distancesToTubeAxis(points).max() < 0.5
    # it spans the tube: the volume is 70 mm tall, the tube's ends cut by its top and bottom faces
    assert np.ptp(points @ TUBE_DIRECTION_RAS) > 50.0
    controller.schedule.run()
    assert controller.status()["section"]["type"] == "ruled"  # an ordinary curve: the section follows it
    action.undoCreate()
    assert controller.curveNodes == [] and controller.scene.GetNodeByID(node.GetID()) is None
    assert not action.canUndo()
    restored = controller.undoDeleteCurve()  # the deletion's undo brings it back
    assert restored.GetNumberOfControlPoints() == len(points)
    with pytest.raises(CurvedSectionsError, match="no voxel"):
        action.createCurve(controller.labelmapNode, 7)
    with pytest.raises(CurvedSectionsError, match="no segmentation"):
        action.createCurve(None)


@pytest.mark.parametrize("source", ["segmentation", "threshold"])
def test_the_cross_section_of_a_tube_measures_its_area_and_diameters(tube_controller, source):
    controller = tube_controller
    controller.addCurve(axisPoints(-25.0, 25.0))
    browser = CrossSectionBrowser(controller)
    browser.segmentationNode = controller.labelmapNode
    browser.settingsChanged(lumenSource=source, thresholdHu=TUBE_THRESHOLD_HU, segmentationLabel=1, pixelMm=0.5,
                            sizeMm=40.0)
    assert browser.needsRefresh() and browser.refresh() and browser.error is None
    assert not browser.needsRefresh() and not browser.refresh()  # nothing changed: not computed again
    assert browser.result.pixels == 81
    assert browser.curveLengthMm == pytest.approx(50.0, abs=0.1)
    browser.setArcLength(20.0)
    assert browser.arcLengthMm == pytest.approx(20.0)
    status = browser.status()
    assert status["planeIndex"] == 10  # planes every 2 mm from the curve's start
    assert distancesToTubeAxis([status["planeCenter_RAS"]])[0] < 1e-6
    assert abs(np.dot(status["planeNormal_RAS"], TUBE_DIRECTION_RAS)) == pytest.approx(1.0, abs=1e-6)
    measures = status["measures"]
    area = np.pi * TUBE_RADIUS_MM ** 2
    tolerance = 0.02 if source == "threshold" else 0.05  # the label map's voxels make its outline ragged
    assert measures["lumenAreaMm2"] == pytest.approx(area, rel=tolerance)
    assert measures["equivalentDiameterMm"] == pytest.approx(2 * TUBE_RADIUS_MM, rel=tolerance)
    assert measures["minDiameterMm"] <= measures["equivalentDiameterMm"] <= measures["maxDiameterMm"]
    assert measures["maxDiameterMm"] == pytest.approx(2 * TUBE_RADIUS_MM, rel=2 * tolerance)
    # the profile: every plane of the tube's straight run measures the same area
    profile = np.array(status["profile"]["lumenAreaMm2"], float)
    assert len(profile) == status["planeCount"] == int(browser.curveLengthMm // 2.0 + 1e-9) + 1
    assert np.nanmax(np.abs(profile - area)) < 2 * tolerance * area
    svg = browser.profileSvg()
    assert svg.startswith("<svg") and svg.count("<polyline") == 4 and 'class="cs-profile-plane"' in svg
    # a click on the plot's middle: the plane halfway along the curve
    browser.setArcLengthFraction(0.5 * (38 + 300 - 34) / 300)  # 25 mm: the plane at 24 mm (the first nearest)
    assert browser.arcLengthMm == 24.0 and browser.planeIndex() == 12
    browser.setArcLength(999.0)  # beyond the curve: its last plane
    assert browser.arcLengthMm == browser.lastPlaneMm == 2.0 * (status["planeCount"] - 1)
    assert browser.planePictureUrl().startswith("data:image/png;base64,")


def test_the_plane_picture_is_grey_at_the_window_with_the_lumen_outlined():
    image = np.zeros((9, 9))
    image[2:7, 2:7] = 400.0
    region = image > 200
    picture = planePicture(image, region, 400.0, 200.0)
    assert picture.shape == (9, 9, 3)
    assert tuple(picture[8 - 4, 4]) == (255, 255, 255)  # inside, not on the outline; rows upside down
    assert tuple(picture[8 - 2, 4]) == (255, 213, 79)  # the outline
    assert tuple(picture[0, 0]) == (0, 0, 0)


def test_cross_sections_without_a_curve_or_segmentation_say_why(tube_controller):
    browser = CrossSectionBrowser(tube_controller)
    browser.refresh()
    assert "at least 2 points" in browser.error and browser.status()["measures"] is None
    tube_controller.addCurve(axisPoints(-20.0, 20.0))
    browser.settingsChanged(lumenSource="segmentation")
    browser.refresh()
    assert "no segmentation loaded" in browser.error
    with pytest.raises(CurvedSectionsError, match="number > 0"):
        browser.settingsChanged(sizeMm="-3")


def test_the_rotational_series_steps_through_180_degrees_and_gives_the_users_rotation_back(tube_controller):
    controller = tube_controller
    controller.addCurve(axisPoints(-20.0, 20.0))
    controller.schedule.run()
    userRotation = [30.0]
    frames = []
    schedule = ImmediateSchedule()

    def onFrame(player):
        result = controller.currentResult()
        frames.append((player.angleDeg, result.parameters.rotationDeg if result else None, controller.computeCount))
    player = RotationPlayer(controller, lambda: userRotation[0], schedule, onFrame=onFrame)
    player.start(4, 0.1)
    for _ in range(5):
        schedule.run()  # the event loop calls the next frame
    assert [angle for angle, _, _ in frames] == [30.0, 75.0, 120.0, 165.0, 30.0, 75.0]
    assert [used for _, used, _ in frames] == [angle for angle, _, _ in frames]  # each frame computed at its angle
    assert len({count for _, _, count in frames}) == len(frames)
    userRotation[0] = 150.0  # the user moves the rotation while it plays: the series starts there
    schedule.run()
    assert frames[-1][0] == wrappedRotationDeg(150.0 + 90.0) == -120.0
    player.stop()
    assert not player.playing and all(handle.cancelled for handle in schedule.pending)
    controller.schedule.run()
    assert controller.currentResult().parameters.rotationDeg == 150.0
    player.start(4, 0.1)  # switching to free-form while it plays stops it, and says so
    controller.parameters.sectionType = "freeform"
    told = len(frames)
    schedule.run()
    assert not player.playing and len(frames) == told + 1 and controller.parameters.rotationDeg == 150.0
    with pytest.raises(CurvedSectionsError, match="Ruled"):
        player.start(4)
    controller.parameters.sectionType = "ruled"
    with pytest.raises(CurvedSectionsError, match="from 2 to"):
        player.start(1)
