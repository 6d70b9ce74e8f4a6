"""The web app's parts that need no browser: the controller (curves, parameters, live recomputation) on real MRML,
the curve list's undo, saving, the probe, the overlays' letters, uploads, and the `curved-sections web` command.

The page in a real browser is Testing/test_Web.py.
"""

from __future__ import annotations

import importlib.util
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import slicer

from CurvedSectionsLib.cli import Cli
from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsWeb.Controller import (INTERACTIVE_FREEFORM_STEP_MM, SectionController, WebParameters,
                                              parseParameter)

REPO = Path(__file__).resolve().parents[1]


class ImmediateSchedule:
    """A scheduler for the controller that runs nothing until run() (the test decides when time passes)."""

    def __init__(self):
        self.pending = []

    def __call__(self, delaySeconds, callback):
        handle = _Handle(callback)
        self.pending.append(handle)
        return handle

    def run(self):
        pending, self.pending = self.pending, []
        for handle in pending:
            if not handle.cancelled:
                handle.callback()


class _Handle:
    def __init__(self, callback):
        self.callback, self.cancelled = callback, False

    def cancel(self):
        self.cancelled = True


@pytest.fixture
def a_controller(a_scene, a_phantom_volume_node):
    schedule = ImmediateSchedule()
    controller = SectionController(a_scene, a_phantom_volume_node, schedule=schedule)
    controller.schedule = schedule
    return controller


def axialCurve(heightMm, shift=(0.0, 0.0)):
    points = [[32, 44], [15, 25], [-20, -30], [-40, -45]]
    return [[r + shift[0], a + shift[1], heightMm] for r, a in points]


def test_the_controller_says_what_to_do_before_there_is_a_curve(a_controller):
    a_controller.update()
    assert a_controller.message.level == "warning"
    assert "New curve" in a_controller.message.text
    assert a_controller.status()["section"] is None


def test_a_curve_with_points_gives_a_ruled_section_through_the_library(a_controller, a_small_phantom):
    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    status = a_controller.status()
    assert status["message"]["level"] == "success"
    expected = headlessRuled(a_small_phantom, {"controlPoints_RAS": axialCurve(11.0)})
    assert status["section"]["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    assert status["section"]["upToDate"]
    assert status["section"]["surfaceModel"]["numberOfPoints"] > 0


def test_too_few_points_and_a_single_free_form_curve_give_messages(a_controller):
    curve = a_controller.addCurve([[15, 25, 11]])
    a_controller.schedule.run()
    assert a_controller.message.level == "warning" and "at least 2 control points" in a_controller.message.text
    curve.AddControlPoint(-20, -30, 11)
    a_controller.schedule.run()
    assert a_controller.message.level == "success"
    a_controller.setParameters(sectionType="freeform")
    a_controller.schedule.run()
    assert "at least 2 curves" in a_controller.message.text
    assert a_controller.status()["section"] is None  # no free-form output yet: the page shows the message


def test_a_curve_outside_the_volume_gives_a_message_not_a_blank_image(a_controller):
    a_controller.addCurve([[500, 500, 500], [520, 510, 500], [540, 500, 500]])
    a_controller.schedule.run()
    assert a_controller.message.level == "warning"
    assert "entirely outside the volume" in a_controller.message.text


def test_changes_are_coalesced_into_one_update(a_controller):
    curve = a_controller.addCurve(axialCurve(11.0))
    for step in range(5):
        curve.SetNthControlPointPosition(1, 15 + step, 25, 11)
    assert len(a_controller.schedule.pending) == 1
    a_controller.schedule.run()
    assert a_controller.computeCount == 1
    assert a_controller.status()["curves"][0]["controlPoints_RAS"][1] == [19.0, 25.0, 11.0]


def test_a_bad_parameter_is_refused_with_a_message_and_the_last_good_value_kept(a_controller):
    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    a_controller.setParameters(halfWidthMm="wide")
    assert a_controller.message.level == "error"
    assert a_controller.message.text == "Half-width must be a number from 0.001 to 100000 mm; got 'wide'"
    assert a_controller.parameters.halfWidthMm == 40.0
    a_controller.schedule.run()
    assert a_controller.computeCount == 1 and a_controller.message.level == "error"
    a_controller.setParameters(halfWidthMm="40")  # back to a good value: the message goes with the update
    a_controller.schedule.run()
    assert a_controller.message.level == "success"
    computed = a_controller.computeCount
    for bad in (0, -1, "nan", "inf", 1e300):  # out of Request's range: refused by the page, named by its label
        a_controller.setParameters(stepMm=bad)
        assert a_controller.message.level == "error", bad
        assert a_controller.message.text.startswith("Step must be a number from 0.001 to 1000 mm, got "), bad
        assert "stepMm" not in a_controller.message.text and len(a_controller.message.text) < 80
        assert a_controller.parameters.stepMm == 1.0
        a_controller.schedule.run()  # the page is told (from the event loop); nothing is computed
        assert a_controller.computeCount == computed and a_controller.message.level == "error"
    assert a_controller.status()["section"]["upToDate"]  # the last good section stays


@pytest.mark.parametrize("name, value, expected", [
    ("stepMm", "0.5", 0.5), ("rotationDeg", 30, 30.0), ("planeNormal_RAS", "0, 0, 1", (0.0, 0.0, 1.0)),
    ("sectionType", "freeform", "freeform"), ("planeOrientation", "A", "A")])
def test_page_values_are_parsed(name, value, expected):
    assert parseParameter(name, value) == expected


@pytest.mark.parametrize("name, value", [("stepMm", ""), ("sectionType", "planar"), ("planeNormal_RAS", "0,0"),
                                         ("planeNormal_RAS", "0 0 0"), ("referenceU", "nan")])
def test_bad_page_values_are_refused(name, value):
    with pytest.raises(CurvedSectionsError):
        parseParameter(name, value)


def test_plane_orientations_become_library_plane_normals():
    parameters = WebParameters(planeOrientation="S")
    assert parameters.freeformParameters().planeNormal_RAS == (0.0, 0.0, 1.0)
    parameters.planeOrientation, parameters.planeNormal_RAS = "custom", (1.0, 1.0, 0.0)
    assert parameters.freeformParameters().planeNormal_RAS == (1.0, 1.0, 0.0)
    assert WebParameters().freeformParameters().planeNormal_RAS is None


def test_free_form_sections_follow_the_curve_order_and_deletions(a_controller, a_small_phantom):
    first = a_controller.addCurve(axialCurve(11.0))
    second = a_controller.addCurve(axialCurve(27.0))
    third = a_controller.addCurve(axialCurve(19.0, (1.0, -1.0)))
    a_controller.setParameters(sectionType="freeform")
    a_controller.moveCurve(third.GetID(), -1)
    a_controller.schedule.run()
    assert [c["id"] for c in a_controller.status()["curves"]] == [first.GetID(), third.GetID(), second.GetID()]
    assert a_controller.message.level == "success", a_controller.message.text
    expected = headlessFreeform(a_small_phantom, [{"controlPoints_RAS": axialCurve(z, shift), "name": f"c{z}"}
                                                  for z, shift in ((11.0, (0, 0)), (19.0, (1.0, -1.0)),
                                                                   (27.0, (0, 0)))])
    assert a_controller.status()["section"]["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    a_controller.deleteCurve(third.GetID())
    a_controller.schedule.run()
    assert len(a_controller.status()["curves"]) == 2 and a_controller.status()["section"]["upToDate"]
    assert a_controller.activeCurveNode is second  # the next one down the list
    assert a_controller.scene.GetNodeByID(third.GetID()) is None


def test_dragging_previews_free_form_sections_at_a_coarser_step_then_computes_the_full_one(a_controller):
    a_controller.addCurve(axialCurve(11.0))
    second = a_controller.addCurve(axialCurve(27.0))
    a_controller.setParameters(sectionType="freeform")
    a_controller.schedule.run()
    fullSize = a_controller.status()["section"]["imageSize"]
    second.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent)
    second.SetNthControlPointPosition(1, 17, 25, 27)
    a_controller.schedule.run()
    status = a_controller.status()
    assert status["dragging"] and status["section"]["preview"] and not status["section"]["upToDate"]
    assert status["section"]["summary"]["spacingMm"] == [INTERACTIVE_FREEFORM_STEP_MM] * 2
    assert status["section"]["imageSize"][1] < fullSize[1]
    assert a_controller._results["freeform"].parameters.preview  # the library's preview flattening too
    second.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent)
    a_controller.schedule.run()
    status = a_controller.status()
    assert not status["dragging"] and status["section"]["upToDate"]
    assert status["section"]["summary"]["spacingMm"] == [1.0, 1.0]
    assert not a_controller._results["freeform"].parameters.preview
    assert a_controller._results["freeform"].distortion is not None  # the full section's map
    # with the page's distortion overlay shown, the previews carry the distortion map too
    a_controller.distortionOverlayShown = True
    second.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent)
    second.SetNthControlPointPosition(1, 17, 26, 27)
    a_controller.schedule.run()
    preview = a_controller._results["freeform"]
    assert preview.parameters.preview and preview.parameters.previewDistortion
    assert preview.distortion is not None and preview.distortion.shape[:2] == preview.image.shape
    assert preview.distortionSummary is None
    second.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent)
    a_controller.schedule.run()


def test_the_controller_schedules_through_the_modules_auto_update_policy(a_controller):
    from CurvedSectionsLib.AutoUpdate import AutoUpdatePolicy

    policy = a_controller.autoUpdatePolicy
    assert isinstance(policy, AutoUpdatePolicy) and policy.delayMs == 30 and policy.maxWaitMs == 0
    curve = a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    policy.finished(5.0)  # as if the last section had been slow: the page follows a drag all the same
    curve.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent)
    curve.SetNthControlPointPosition(1, 16, 25, 11)
    curve.SetNthControlPointPosition(1, 17, 25, 11)
    assert policy.dragging and policy.pending and len(a_controller.schedule.pending) == 1
    a_controller.schedule.run()
    assert a_controller.computeCount == 2 and not policy.pending
    curve.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent)
    assert not a_controller.schedule.pending  # a ruled section is no preview: nothing to redo at the drag's end
    assert a_controller.status()["section"]["upToDate"]


def addPatientSliceNodes(scene):
    slicer.vtkMRMLSliceNode.AddDefaultSliceOrientationPresets(scene, True)
    nodes = {}
    for name, orientation, group in (("Red", "Axial", 0), ("Green", "Coronal", 0), ("Yellow", "Sagittal", 0),
                                     ("Flattened", "Axial", 1)):
        node = scene.CreateNodeByClass("vtkMRMLSliceNode")
        node.SetName(name)
        node.SetLayoutName(name)
        node.SetSingletonTag(name)
        node.SetViewGroup(group)
        scene.AddNode(node)
        node.SetOrientation(orientation)
        nodes[name] = node
    return nodes


def planeDistanceMm(sliceNode, point):
    matrix = sliceNode.GetSliceToRAS()
    origin = np.array([matrix.GetElement(row, 3) for row in range(3)])
    normal = np.array([matrix.GetElement(row, 2) for row in range(3)])
    return abs(float(normal @ (np.asarray(point) - origin)))


def test_a_flattened_pixel_moves_the_patient_slice_views_to_its_3d_point(a_controller, a_scene):
    sliceNodes = addPatientSliceNodes(a_scene)
    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    mapping = a_controller.currentResult().mapping_RAS
    point = a_controller.jumpToFlattenedPixel(30.0, 56.0)
    np.testing.assert_allclose(point, Mapping.pixelToPoint(mapping, np.array([30.0, 56.0])), atol=1e-9)
    for name in ("Red", "Green", "Yellow"):
        assert planeDistanceMm(sliceNodes[name], point) < 1e-6, name
    assert planeDistanceMm(sliceNodes["Flattened"], [0, 0, 0]) < 1e-6  # its own group: left where it was
    assert "slice views show it" in a_controller.message.text
    with pytest.raises(CurvedSectionsError, match="off the surface"):
        a_controller.jumpToFlattenedPixel(-5.0, 56.0)


def test_the_library_and_the_command_line_work_without_trame():
    """Every library module imports with trame blocked, and a section runs through the CLI."""
    blocker = (
        "import importlib.abc, pkgutil, sys\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('trame', 'trame_slicer', 'trame_server', 'trame_client', 'wslink'):\n"
        "            raise ImportError(f'blocked: {name}')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import CurvedSectionsLib\n"
        "for module in pkgutil.walk_packages(CurvedSectionsLib.__path__, 'CurvedSectionsLib.'):\n"
        "    __import__(module.name)\n"
        "import CurvedSectionsWeb.Controller\n"  # the controller is MRML only, too
        "from CurvedSectionsLib.cli.Cli import main\n"
        "sys.exit(main(['web']))\n")
    run = subprocess.run([sys.executable, "-c", blocker], capture_output=True, text=True, timeout=120,
                         stdin=subprocess.DEVNULL)
    assert run.returncode == Cli.EXIT_BAD_INPUT, run.stderr
    assert "optional extra 'web'" in run.stderr and "Traceback" not in run.stderr
    moduleDir = REPO / "CurvedSections"
    moduleFiles = [moduleDir / "CurvedSections.py", *sorted((moduleDir / "CurvedSectionsGui").glob("*.py"))]
    for path in moduleFiles:  # the Slicer module: its file and its user interface package
        moduleText = path.read_text(encoding="utf-8")
        assert "CurvedSectionsWeb" not in moduleText and "trame" not in moduleText, path.name


def headlessRuled(phantom, curveStatus):
    scene = createScene()
    volume = addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "Phantom")
    curve = addCurve(scene, np.array(curveStatus["controlPoints_RAS"]))
    return SectionLogic(scene).computeRuledSection(volume, curve, RuledSectionParameters())


def headlessFreeform(phantom, curveStatuses):
    scene = createScene()
    volume = addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "Phantom")
    curves = [addCurve(scene, np.array(curve["controlPoints_RAS"]), curve.get("name", "curve"))
              for curve in curveStatuses]
    return SectionLogic(scene).computeFreeformSection(volume, curves, FreeformSectionParameters())


def test_messages_use_the_page_labels_not_internal_names(a_controller):
    a_controller.addCurve(axialCurve(11.0))
    a_controller.addCurve(axialCurve(27.0))
    a_controller.setParameters(sectionType="freeform", stepMm=0)  # refused by the page (Request's range)
    a_controller.schedule.run()
    assert a_controller.message.level == "error"
    assert a_controller.message.text.startswith("Step must be") and "stepMm" not in a_controller.message.text
    a_controller.setParameters(sectionType="planar")
    assert a_controller.message.text.lower().startswith("section type must be one of")


def test_a_bad_value_in_a_hidden_field_blocks_nothing(a_controller):
    a_controller.addCurve(axialCurve(11.0))
    a_controller.addCurve(axialCurve(27.0))
    values = dict(sectionType="freeform", planeOrientation="custom", planeNormal_RAS="abc", halfWidthMm="wide")
    a_controller.setParameters(**values)  # the half-width is not shown for free-form: only the normal counts
    assert a_controller.message.level == "error" and "plane normal" in a_controller.message.text
    assert "half-width" not in a_controller.message.text
    a_controller.setParameters(**{**values, "planeOrientation": "auto"})
    a_controller.schedule.run()
    assert a_controller.message.level == "success", a_controller.message.text
    # "auto", the page's former word, is read as "automatic" (Request.PLANE_ORIENTATION_ALIASES)
    assert a_controller.parameters.planeOrientation == "automatic" and a_controller.status()["section"]["upToDate"]


def test_saved_curve_files_are_named_after_the_curves(a_controller):
    from CurvedSectionsWeb.Saving import curveFileNames

    assert curveFileNames(["Curve 2", "Curve 1", "curve 2", "", "Aorta (true lumen)"]) == [
        "curve-2.mrk.json", "curve-1.mrk.json", "curve-2-2.mrk.json", "curve.mrk.json", "aorta-true-lumen.mrk.json"]
    a_controller.addCurve(axialCurve(11.0))
    second = a_controller.addCurve(axialCurve(19.0))
    a_controller.schedule.run()
    assert a_controller.activeCurveNode is second
    _, data = a_controller.outputsZip()
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        names = {Path(entry).name for entry in archive.namelist()}
        report = json.loads(archive.read("curved-section/report.json"))
    assert "curve-2.mrk.json" in names and "curve-1.mrk.json" not in names
    assert report["inputs"]["curves"] == [{"name": "Curve 2", "file": "curve-2.mrk.json"}]


def test_undo_puts_the_deleted_curve_back_in_its_place(a_controller):
    first = a_controller.addCurve(axialCurve(11.0))
    second = a_controller.addCurve(axialCurve(19.0))
    third = a_controller.addCurve(axialCurve(27.0))
    second.GetDisplayNode().SetSelectedColor(0.1, 0.2, 0.3)
    a_controller.selectCurve(second.GetID())
    a_controller.deleteCurve(second.GetID())
    assert a_controller.status()["deletedCurveName"] == "Curve 2"
    restored = a_controller.undoDeleteCurve()
    assert [node.GetName() for node in a_controller.curveNodes] == ["Curve 1", "Curve 2", "Curve 3"]
    assert a_controller.curveNodes[1] is restored and a_controller.activeCurveNode is restored
    np.testing.assert_allclose([restored.GetNthControlPointPositionWorld(k) for k in range(4)], axialCurve(19.0))
    np.testing.assert_allclose(restored.GetDisplayNode().GetSelectedColor(), (0.1, 0.2, 0.3))
    assert a_controller.status()["deletedCurveName"] is None
    assert a_controller.addCurve().GetName() == "Curve 4"  # the names go on from where they were
    with pytest.raises(CurvedSectionsError, match="no deleted curve"):
        a_controller.undoDeleteCurve()
    assert first in a_controller.curveNodes and third in a_controller.curveNodes


def test_orientation_letters_and_slice_positions_follow_the_slice_planes(a_scene):
    from CurvedSectionsWeb.Overlays import directionLetters, sliceOverlay

    assert directionLetters([1, 0, 0]) == "R" and directionLetters([0, -1, 0]) == "P"
    assert directionLetters([0.8, 0.0, -0.6]) == "RI" and directionLetters([0.95, 0.2, 0.0]) == "R"
    nodes = addPatientSliceNodes(a_scene)
    nodes["Red"].SetSliceOffset(12.5)
    assert sliceOverlay(nodes["Red"]) | {"offsetMm": None} == {
        "left": "R", "right": "L", "top": "A", "bottom": "P", "position": "S 12.5 mm", "offsetMm": None}
    nodes["Yellow"].SetSliceOffset(-7.0)
    yellow = sliceOverlay(nodes["Yellow"])
    originR = nodes["Yellow"].GetSliceToRAS().GetElement(0, 3)  # the plane's R (the offset is along its normal)
    assert abs(abs(originR) - 7.0) < 1e-9
    assert (yellow["top"], yellow["bottom"], yellow["position"]) == ("S", "I", f"R {originR:.1f} mm")


def test_the_probe_reads_the_voxel_and_the_flattened_pixel_with_its_3d_point(a_controller, a_scene,
                                                                            a_phantom_volume_node):
    from CurvedSectionsWeb import Probe

    assert Probe.valueUnit(a_phantom_volume_node) == "HU"
    sliceNodes = addPatientSliceNodes(a_scene)
    sliceNodes["Red"].SetDimensions(200, 200, 1)
    sliceNodes["Red"].SetSliceOffset(11.0)
    xyToRas = np.array([[sliceNodes["Red"].GetXYToRAS().GetElement(r, c) for c in range(4)] for r in range(4)])
    x, y = np.linalg.lstsq(xyToRas[:3, :2], np.array([15.0, 25.0, 11.0]) - xyToRas[:3, 3], rcond=None)[0]
    probe = Probe.probeSliceView(sliceNodes["Red"], a_phantom_volume_node, x, y, "HU")
    np.testing.assert_allclose(probe["point_RAS"], [15.0, 25.0, 11.0], atol=1e-6)
    array = slicer.util.arrayFromVolume(a_phantom_volume_node)
    rasToIjk = np.linalg.inv(mrml.ijkToRasMatrix(a_phantom_volume_node))
    i, j, k = np.rint(rasToIjk @ [15.0, 25.0, 11.0, 1.0])[:3].astype(int)
    assert probe["value"] == float(array[k, j, i]) and probe["text"].startswith(f"{array[k, j, i]:.0f} HU at R 15.0")
    assert Probe.voxelValue(a_phantom_volume_node, [900.0, 0.0, 0.0]) is None
    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    flattened = a_controller.currentOutputs().flattenedVolumeNode
    sliceNodes["Flattened"].SetDimensions(300, 300, 1)
    result = a_controller.currentResult()
    target = mrml.ijkToRasMatrix(flattened) @ [30.0, 56.0, 0.0, 1.0]
    assert np.allclose(mrml.ijkToRasMatrix(flattened)[2, :2], 0.0)  # the flattened frame's image is axial
    sliceNodes["Flattened"].SetSliceOffset(float(target[2]))
    position = WidgetSupport.worldToDisplay(sliceNodes["Flattened"], target[:3])
    probe = Probe.probeFlattenedView(sliceNodes["Flattened"], flattened, *position, "HU")
    assert probe["pixel_IJ"] == [30, 56] and probe["value"] == pytest.approx(float(result.image[56, 30]))
    np.testing.assert_allclose(probe["point_RAS"], Mapping.pixelToPoint(result.mapping_RAS, np.array([30.0, 56.0])),
                               atol=1e-6)
    np.testing.assert_allclose(probe["point_LPS"], np.array(probe["point_RAS"]) * [-1, -1, 1])


def test_uploads_read_volume_files_zipped_dicom_folders_and_label_maps(a_scene, a_small_phantom, tmp_path):
    from test_InputFormats import writeDicomSeries

    from CurvedSectionsLib.files import FileIO
    from CurvedSectionsWeb import Upload

    array = a_small_phantom.array_KJI
    folder = tmp_path / "dicom" / "series"
    folder.mkdir(parents=True)
    writeDicomSeries(str(folder), array, a_small_phantom.ijkToRas, "1.2.826.0.1.3680043.2.1125.1")
    zipPath = tmp_path / "ct.zip"
    with zipfile.ZipFile(zipPath, "w") as archive:
        for path in sorted(folder.iterdir()):
            archive.write(path, f"study/series/{path.name}")
    node = Upload.readVolumeUpload(a_scene, [str(zipPath)])
    assert node.GetName() == "ct" and node.GetImageData().GetDimensions() == tuple(reversed(array.shape))
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(node), array)
    niftiPath = tmp_path / "ct.nii.gz"
    FileIO.writeImage(str(niftiPath), array, a_small_phantom.ijkToRas)
    assert Upload.readVolumeUpload(a_scene, [str(niftiPath)]).GetName() == "ct"
    labelsPath = tmp_path / "lumen.seg.nrrd"
    FileIO.writeImage(str(labelsPath), (array > 100).astype(np.uint8), a_small_phantom.ijkToRas)
    labels = Upload.readSegmentationUpload(a_scene, [str(labelsPath)])
    assert labels.IsA("vtkMRMLLabelMapVolumeNode") and labels.GetName() == "lumen"
    with pytest.raises(CurvedSectionsError, match="one file"):
        Upload.readVolumeUpload(a_scene, [str(niftiPath), str(labelsPath)])
    with pytest.raises(CurvedSectionsError, match="not a zip"):
        (tmp_path / "bad.zip").write_bytes(b"not a zip")
        Upload.readVolumeUpload(a_scene, [str(tmp_path / "bad.zip")])



def test_the_outputs_zip_holds_what_the_command_line_writes_and_the_curves(a_controller):
    with pytest.raises(CurvedSectionsError, match="no section"):
        a_controller.outputsZip()
    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    name, data = a_controller.outputsZip()
    assert name == "curved-section-ruled.zip"
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        names = {Path(entry).name for entry in archive.namelist()}
        report = json.loads(archive.read("curved-section/report.json"))
    assert {"flattened.nrrd", "mapping.nrrd", "mask.nrrd", "surface.vtk", "preview.png", "report.json",
            "curve-1.mrk.json"} <= names
    assert report["imageSize"] == a_controller.status()["section"]["imageSize"]
    assert report["inputs"]["curves"][0]["name"] == "Curve 1"


def test_the_web_command_says_what_to_install_when_the_extra_is_missing(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "trame_slicer", None)  # import trame_slicer raises ImportError
    assert Cli.main(["web", "--port", "0"]) == Cli.EXIT_BAD_INPUT
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1
    assert "optional extra 'web'" in error and "make web" in error


def test_the_web_command_takes_volume_port_and_host():
    arguments = Cli.buildParser().parse_args(["web", "--volume", "ct.nrrd", "--port", "0", "--host", "0.0.0.0"])
    assert (arguments.volume, arguments.port, arguments.host) == ("ct.nrrd", 0, "0.0.0.0")
    defaults = Cli.buildParser().parse_args(["web"])
    assert (defaults.volume, defaults.port, defaults.host) == (None, 8080, "127.0.0.1")


@pytest.mark.parametrize("content, message", [(None, "volume file not found"),
                                              (b"not a volume", "not in a volume format")])
def test_the_web_command_refuses_a_bad_volume_in_one_line(tmp_path, content, message):
    if importlib.util.find_spec("trame_slicer") is None:
        pytest.skip("needs the web extra (make web-install)")
    path = tmp_path / "volume.nrrd"
    if content is not None:
        path.write_bytes(content)
    run = subprocess.run([sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "web", "--volume", str(path), "--port", "0"],
                         capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, cwd=REPO)
    assert run.returncode == Cli.EXIT_BAD_INPUT
    lines = [line for line in run.stderr.splitlines() if line.startswith("curved-sections:")]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in run.stderr
    assert "CurvedSections web:" not in run.stdout  # no server was started



def _lineOnFlattened(scene, flattenedNode, pixels_IJ):
    """A markups line placed on the flattened image at pixels (i, j), as the page's clicks place it."""
    line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "line")
    for i, j in pixels_IJ:
        line.AddControlPoint(*(mrml.ijkToRasMatrix(flattenedNode) @ [i, j, 0.0, 1.0])[:3])
    return line


def test_the_page_line_reads_both_lengths_and_says_where_a_free_form_image_keeps_them(a_controller, a_scene):
    pytest.importorskip("trame_slicer")
    from CurvedSectionsWeb.LineMeasurement import FREEFORM_NOTE, measurementText

    a_controller.addCurve(axialCurve(11.0))
    a_controller.schedule.run()
    ruled = a_controller.currentOutputs().flattenedVolumeNode
    columns, rows = ruled.GetImageData().GetDimensions()[:2]
    across = _lineOnFlattened(a_scene, ruled, [[0.2 * columns, 0.3 * rows], [0.8 * columns, 0.7 * rows]])
    reading = WidgetSupport.readMarkupsOnFlattened(ruled, across)
    text, note = measurementText(reading)
    assert abs(reading["surfaceLengthMm"] - reading["imageLengthMm"]) < 0.01 * reading["imageLengthMm"]
    assert text.startswith(f"in the image {reading['imageLengthMm']:.1f} mm, along the surface "
                           f"{reading['surfaceLengthMm']:.1f} mm") and note == ""
    a_controller.addCurve(axialCurve(27.0))
    a_controller.setParameters(sectionType="freeform")
    a_controller.schedule.run()
    freeform = a_controller.currentOutputs().flattenedVolumeNode
    columns, rows = freeform.GetImageData().GetDimensions()[:2]
    column = _lineOnFlattened(a_scene, freeform, [[columns // 2, 0.2 * rows], [columns // 2, 0.8 * rows]])
    assert measurementText(WidgetSupport.readMarkupsOnFlattened(freeform, column))[1] == ""  # along the kept planes
    across = _lineOnFlattened(a_scene, freeform, [[0.2 * columns, 0.5 * rows], [0.8 * columns, 0.5 * rows]])
    reading = WidgetSupport.readMarkupsOnFlattened(freeform, across)
    assert not reading["alongPreservedOrientation"] and measurementText(reading)[1] == FREEFORM_NOTE
    incomplete = a_scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "one end")
    assert measurementText(WidgetSupport.readMarkupsOnFlattened(freeform, incomplete))[0].startswith("click")
