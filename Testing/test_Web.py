"""The web app (CurvedSectionsWeb): its controller headless, and the page end to end in a real browser.

The browser tests start `curved-sections web` on 127.0.0.1 and a free port, and run Testing/web/e2e.js
(playwright-core driving Debian's chromium), which clicks control points onto the axial slice view,
switches to free-form, adds curves, clicks on the flattened image, reorders, drags a point, enters a bad
value and downloads the outputs. What the server's scene then holds (GET /curved-sections/status) is
checked against the library computing the same sections headless, and the flattened view's screenshots
against the phantom's analytic anatomy. Screenshots and the run's record stay in Testing/artifacts/web/.
They are skipped, saying what is missing, without chromium, node, playwright-core or trame-slicer
(.ci/run installs all four).
"""

from __future__ import annotations

import importlib.util
import io
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import slicer

from CurvedSectionsLib.cli import Cli
from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib import Phantom
from CurvedSectionsLib.geometry.Distortion import DISTORTION_COMPONENTS
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsWeb.Controller import (INTERACTIVE_FREEFORM_STEP_MM, SectionController, WebParameters,
                                              parseParameter)

REPO = Path(__file__).resolve().parents[1]
WEB_TEST_DIR = REPO / "Testing" / "web"
ARTIFACTS_DIR = REPO / "Testing" / "artifacts" / "web"
CHROMIUM = os.environ.get("CURVED_SECTIONS_CHROMIUM", "/usr/bin/chromium")
SERVER_START_SECONDS = 90
BROWSER_RUN_SECONDS = 110
# The phantom aorta's centres on the axial view's default slice (S 11 mm): ascending (15, 25), descending
# (-20, -30); the curves of e2e.js cross both.
TISSUE_HU, LUMEN_HU = Phantom.tissueHu, Phantom.lumenHu


# ---------------------------------------------------------------------------------------------
# The controller, headless: no trame, no browser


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


# ---------------------------------------------------------------------------------------------
# The page in a real browser


def missingBrowserPrerequisites() -> list[str]:
    missing = []
    if importlib.util.find_spec("trame_slicer") is None:
        missing.append("trame-slicer (make web-install)")
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        missing.append(f"chromium at {CHROMIUM} (apt-get install chromium)")
    if shutil.which("node") is None:
        missing.append("node")
    if not (WEB_TEST_DIR / "node_modules" / "playwright-core" / "package.json").exists():
        missing.append("playwright-core (npm ci in Testing/web)")
    return missing


def _readLines(stream, lines: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        lines.put(line)
    stream.close()


@pytest.fixture(scope="module")
def browser_run():
    """Starts the server (phantom, free port), runs e2e.js against it; yields the run's record."""
    missing = missingBrowserPrerequisites()
    if missing:
        pytest.skip("browser tests need " + ", ".join(missing) + "; .ci/run installs them")
    shutil.rmtree(ARTIFACTS_DIR, ignore_errors=True)
    ARTIFACTS_DIR.mkdir(parents=True)
    started = time.monotonic()
    serverLog = open(ARTIFACTS_DIR / "server-stderr.log", "w", encoding="utf-8")
    server = subprocess.Popen([sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "web", "--port", "0",
                               "--host", "127.0.0.1"], cwd=REPO, stdout=subprocess.PIPE, stderr=serverLog,
                              stdin=subprocess.DEVNULL, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_readLines, args=(server.stdout, lines), daemon=True).start()
    try:
        url = None
        deadline = time.monotonic() + SERVER_START_SECONDS
        while url is None and time.monotonic() < deadline and server.poll() is None:
            try:
                match = re.search(r"CurvedSections web: (http://\S+/)", lines.get(timeout=0.5))
                url = match.group(1) if match else None
            except queue.Empty:
                pass
        if url is None:
            serverLog.flush()
            pytest.fail(f"the web server did not announce its address within {SERVER_START_SECONDS} s: "
                        f"{(ARTIFACTS_DIR / 'server-stderr.log').read_text()[-2000:]}")
        serverSeconds = time.monotonic() - started
        run = subprocess.run(["node", str(WEB_TEST_DIR / "e2e.js"), "--url", url, "--artifacts", str(ARTIFACTS_DIR),
                              "--chromium", CHROMIUM, "--timeout-ms", str(1000 * (BROWSER_RUN_SECONDS - 10))],
                             cwd=WEB_TEST_DIR, capture_output=True, text=True, timeout=BROWSER_RUN_SECONDS,
                             stdin=subprocess.DEVNULL)
        (ARTIFACTS_DIR / "e2e-stdout.log").write_text(run.stdout + run.stderr, encoding="utf-8")
        resultPath = ARTIFACTS_DIR / "e2e-result.json"
        if not resultPath.exists():
            pytest.fail(f"e2e.js wrote no result (exit {run.returncode}): {run.stderr[-2000:]}")
        record = json.loads(resultPath.read_text(encoding="utf-8"))
        if not record.get("ok"):
            pytest.fail(f"the browser run failed: {record.get('error')} (screenshots in {ARTIFACTS_DIR})")
        record["serverStartSeconds"] = serverSeconds
        record["totalSeconds"] = time.monotonic() - started
        steps = {step["name"]: step for step in record["steps"]}
        sys.stdout.write(f"\nbrowser run: server up in {serverSeconds:.1f} s, e2e {record['seconds']:.1f} s; "
                         + ", ".join(f"{name} {step['seconds']:.1f} s" for name, step in steps.items()) + "\n")
        yield {"record": record, "steps": steps}
    finally:
        server.terminate()
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=15)
        serverLog.close()


@pytest.fixture(scope="module")
def phantom():
    return Phantom.makePhantom(spacingMm=2.0)  # what the server loads without --volume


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


def readPng(path: Path) -> np.ndarray:
    import vtk
    from vtk.util import numpy_support

    reader = vtk.vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    columns, rows, _ = image.GetDimensions()
    pixels = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(rows, columns, -1)
    return pixels[::-1, :, :3].astype(float)  # VTK's row 0 is the bottom one


def screenPositionsOfPixels(status, pixels_IJ):
    """(column, row) in the flattened view's screenshot of flattened pixels (i, j), through the volume's
    geometry and the view's XYToRAS, as the server reported them."""
    view = status["views"]["Flattened"]
    ijkToRas = np.array(status["section"]["flattenedVolume"]["ijkToRas"])
    xyToRas = np.array(view["xyToRas"])
    positions = np.column_stack((pixels_IJ, np.zeros(len(pixels_IJ)), np.ones(len(pixels_IJ)))) @ ijkToRas.T
    xy, *_ = np.linalg.lstsq(xyToRas[:3, :2], (positions[:, :3] - xyToRas[:3, 3]).T, rcond=None)
    height = view["dimensions"][1]
    return np.column_stack((xy[0], height - 1 - xy[1]))


def checkLumenOnScreenshot(screenshot: Path, status, expected, phantom):
    """The lumen pixels of the flattened image (by the phantom's analytic anatomy at each pixel's 3D point)
    are bright on the screenshot where they must be, the tissue around them darker."""
    from scipy import ndimage

    mapping = expected.mapping_RAS
    valid = np.all(np.isfinite(mapping), axis=-1) & expected.insideMask
    hu = np.full(mapping.shape[:2], np.nan)
    hu[valid] = Phantom.sampleAnatomy(mapping[valid], phantom.edgeWidthMm)
    lumen = ndimage.binary_erosion(np.nan_to_num(hu) > LUMEN_HU - 20, iterations=2)
    tissue = ndimage.binary_erosion(np.abs(np.nan_to_num(hu, nan=1e9) - TISSUE_HU) < 20, iterations=2)
    assert lumen.sum() > 100 and tissue.sum() > 100, "the section should cross the lumen and the tissue around it"
    picture = readPng(screenshot).mean(axis=-1)
    low = expected.level - expected.window / 2.0
    grey = {name: float(np.clip((value - low) / expected.window, 0, 1) * 255.0)
            for name, value in (("lumen", LUMEN_HU), ("tissue", TISSUE_HU))}
    shown = {}
    for name, mask in (("lumen", lumen), ("tissue", tissue)):
        rows, columns = np.nonzero(mask)
        screen = np.rint(screenPositionsOfPixels(status, np.column_stack((columns, rows)))).astype(int)
        inside = ((screen[:, 0] >= 0) & (screen[:, 0] < picture.shape[1]) & (screen[:, 1] >= 0)
                  & (screen[:, 1] < picture.shape[0]))
        assert inside.mean() > 0.99, f"the {name} pixels should all be on the flattened view"
        shown[name] = picture[screen[inside, 1], screen[inside, 0]]
    middle = 0.5 * (grey["lumen"] + grey["tissue"])
    assert abs(np.median(shown["lumen"]) - grey["lumen"]) < 12, (np.median(shown["lumen"]), grey)
    assert abs(np.median(shown["tissue"]) - grey["tissue"]) < 12, (np.median(shown["tissue"]), grey)
    assert np.mean(shown["lumen"] > middle) > 0.95
    assert np.mean(shown["tissue"] < middle) > 0.95
    return {name: float(np.median(values)) for name, values in shown.items()}


def test_the_page_opens_with_every_view_streaming_and_a_message(browser_run):
    step = browser_run["steps"]["open"]
    for tag, box in step["boxes"].items():
        assert box["src"], f"{tag} shows no image"
        if tag in step["status"]["views"] and "dimensions" in step["status"]["views"][tag]:
            assert step["status"]["views"][tag]["renderWindowSize"] == [round(box["width"]), round(box["height"])]
    assert "New curve" in step["message"]["text"]
    assert "New curve" in step["emptyFlattenedText"]  # the empty flattened view says why it is empty
    assert all(step["status"]["views"][tag]["visibleIn3d"] for tag in ("Red", "Green", "Yellow"))
    assert not step["status"]["views"]["Flattened"]["visibleIn3d"]
    assert browser_run["record"]["consoleErrors"] == []


def test_points_clicked_on_the_axial_view_give_the_ruled_section_the_library_computes(browser_run, phantom):
    step = browser_run["steps"]["ruled"]
    status = step["status"]
    heightMm = step["heightMm"]
    [curve] = status["curves"]
    assert curve["numberOfControlPoints"] == 4
    clicked = np.array([[32, 44], [15, 25], [-20, -30], [-40, -45]], float)
    placed = np.array(curve["controlPoints_RAS"])
    np.testing.assert_allclose(placed[:, 2], heightMm, atol=1e-6)  # on the axial view's plane
    np.testing.assert_allclose(placed[:, :2], clicked, atol=1.0)  # where the clicks were (a pixel is 0.4 mm)
    assert "at least 2 control points" in step["messages"][0]["page"]["text"]  # after the first click
    expected = headlessRuled(phantom, curve)
    section = status["section"]
    assert section["type"] == "ruled" and section["upToDate"]
    assert section["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    assert section["flattenedVolume"]["dimensions"] == [expected.image.shape[1], expected.image.shape[0], 1]
    assert section["surfaceModel"]["numberOfPoints"] == expected.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints()
    assert section["mappingVolume"] is not None
    assert abs(section["summary"]["curveLengthMm"] - expected.curveLengthMm) < 1e-6
    assert step["message"]["level"] == "success"


def test_the_ruled_flattened_view_shows_the_lumen_where_the_phantom_has_it(browser_run, phantom):
    step = browser_run["steps"]["ruled"]
    expected = headlessRuled(phantom, step["status"]["curves"][0])
    greys = checkLumenOnScreenshot(ARTIFACTS_DIR / "02-ruled-flattened.png", step["status"], expected, phantom)
    assert greys["lumen"] > greys["tissue"] + 10


def test_a_click_on_the_flattened_image_moves_the_slice_views_to_its_3d_point(browser_run, phantom):
    step = browser_run["steps"]["pick-ruled"]
    status = step["status"]
    ruled = browser_run["steps"]["ruled"]
    expected = headlessRuled(phantom, ruled["status"]["curves"][0])
    point = np.array(status["pickedPoint_RAS"])
    # The click lands within a screen pixel (about 0.5 mm here) of the pixel aimed at.
    aimedAt = Mapping.pixelToPoint(expected.mapping_RAS, np.array(step["pixel"]))
    assert np.linalg.norm(point - aimedAt) < 1.5
    # The aimed row lies 16 mm up the ruling (+S for this axial curve) from the curve.
    assert abs(point[2] - (ruled["heightMm"] + 16.0)) < 1.0
    for tag in ("Red", "Green", "Yellow"):
        view = status["views"][tag]
        distance = abs(np.dot(view["planeNormal_RAS"], point - np.array(view["planeOrigin_RAS"])))
        assert distance < 1e-3, f"the {tag} view does not pass through the picked point"
    assert "slice views show it" in step["message"]["text"]
    flattenedView = status["views"]["Flattened"]  # in its own view group: still on the image's plane
    assert abs(np.dot(flattenedView["planeNormal_RAS"], flattenedView["planeOrigin_RAS"])) < 1e-6


def test_free_form_with_a_single_curve_says_so_in_the_page(browser_run):
    step = browser_run["steps"]["freeform-one-curve"]
    assert step["status"]["section"] is None
    assert "at least 2 curves" in step["message"]["text"] and step["message"]["level"] == "warning"
    assert "at least 2 curves" in step["emptyFlattenedText"]


def test_a_second_curve_is_placed_on_the_slice_the_flattened_click_moved_to(browser_run, phantom):
    picked = browser_run["steps"]["pick-ruled"]["status"]["pickedPoint_RAS"]
    step = browser_run["steps"]["freeform-two-curves"]
    assert abs(step["heightMm"] - picked[2]) < 1e-3
    second = step["status"]["curves"][1]
    np.testing.assert_allclose(np.array(second["controlPoints_RAS"])[:, 2], picked[2], atol=1e-3)
    expected = headlessFreeform(phantom, step["status"]["curves"])
    assert step["status"]["section"]["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    pick = browser_run["steps"]["pick-freeform"]
    aimedAt = Mapping.pixelToPoint(expected.mapping_RAS, np.array(pick["pixel"]))
    assert np.linalg.norm(np.array(pick["status"]["pickedPoint_RAS"]) - aimedAt) < 1.5
    third = browser_run["steps"]["freeform-three-curves"]
    assert abs(third["heightMm"] - pick["status"]["pickedPoint_RAS"][2]) < 1e-3


def test_three_reordered_curves_give_the_free_form_section_the_library_computes(browser_run, phantom):
    step = browser_run["steps"]["reorder"]
    status = step["status"]
    assert [curve["name"] for curve in status["curves"]] == ["Curve 1", "Curve 3", "Curve 2"]
    assert step["curveNames"] == ["Curve 1", "Curve 3", "Curve 2"]  # the page's list too
    expected = headlessFreeform(phantom, status["curves"])
    section = status["section"]
    assert section["type"] == "freeform" and section["upToDate"]
    assert section["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    assert section["flattenedVolume"]["dimensions"] == [expected.image.shape[1], expected.image.shape[0], 1]
    assert section["surfaceModel"]["numberOfPoints"] == expected.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints()
    assert section["summary"]["curveCount"] == 3
    assert abs(section["summary"]["surfaceAreaMm2"] - expected.summary()["surfaceAreaMm2"]) < 1e-6


def test_the_free_form_flattened_view_shows_the_lumen_where_the_phantom_has_it(browser_run, phantom):
    step = browser_run["steps"]["reorder"]
    expected = headlessFreeform(phantom, step["status"]["curves"])
    greys = checkLumenOnScreenshot(ARTIFACTS_DIR / "05-freeform-flattened.png", step["status"], expected, phantom)
    assert greys["lumen"] > greys["tissue"] + 10


def test_dragging_a_point_updates_the_section_within_a_fraction_of_a_second(browser_run, phantom):
    step = browser_run["steps"]["drag"]
    moves = step["moves"]
    latencies = sorted(move["imageMs"] for move in moves)
    sys.stdout.write(f"\ndrag: moved point to new flattened image in the page, ms: {latencies}; server compute s: "
                     f"{[round(move['lastComputeSeconds'], 3) for move in moves]}\n")
    assert all(move["preview"] for move in moves)  # a 2 mm preview while the mouse is down
    # A fraction of a second on an idle machine (about 0.3 s here); the bound leaves room for shared cores.
    assert latencies[len(latencies) // 2] < 1500
    status = step["status"]
    moved = next(curve for curve in status["curves"] if curve["name"] == "Curve 3")["controlPoints_RAS"][1]
    assert np.linalg.norm(np.array(moved) - np.array(step["pointBefore"])) > 2.0
    assert status["section"]["upToDate"] and not status["section"]["preview"]
    final = browser_run["record"]["finalStatus"]
    expected = headlessFreeform(phantom, final["curves"])
    assert final["section"]["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]


def test_the_distortion_overlay_colours_the_surface_and_leaves_the_rest_grey(browser_run, phantom):
    """The page's distortion overlay: the angular distortion as the flattened view's foreground, half opaque, from
    blue (none) to red; off the surface the image shows through unchanged; "none" takes it away again."""
    from scipy import ndimage

    step = browser_run["steps"]["distortion"]
    status = step["status"]
    view = status["views"]["Flattened"]
    assert view["foregroundVolumeId"] and view["backgroundVolumeId"] == status["section"]["flattenedVolume"]["id"]
    assert step["cleared"]["views"]["Flattened"]["foregroundVolumeId"] is None
    expected = headlessFreeform(phantom, status["curves"])
    assert status["section"]["imageSize"] == [expected.image.shape[1], expected.image.shape[0]]
    angular = expected.distortion[..., DISTORTION_COMPONENTS.index("angularDistortion")]
    onSurface = ndimage.binary_erosion(np.isfinite(angular), iterations=2)
    offSurface = ~ndimage.binary_dilation(np.isfinite(angular), iterations=2)  # the image's ragged ends
    assert onSurface.sum() > 100 and offSurface.sum() > 3, (onSurface.sum(), offSurface.sum())
    picture = readPng(ARTIFACTS_DIR / "07-freeform-distortion-flattened.png")

    def colours(mask):
        rows, columns = np.nonzero(mask)
        screen = np.rint(screenPositionsOfPixels(status, np.column_stack((columns, rows)))).astype(int)
        inside = ((screen[:, 0] >= 0) & (screen[:, 0] < picture.shape[1]) & (screen[:, 1] >= 0)
                  & (screen[:, 1] < picture.shape[0]))
        assert inside.mean() > 0.99
        return picture[screen[inside, 1], screen[inside, 0]], angular[rows[inside], columns[inside]]
    surface, values = colours(onSurface)
    saturation = surface.max(axis=-1) - surface.min(axis=-1)
    assert np.mean(saturation > 80) > 0.95, np.percentile(saturation, [5, 50])  # half a full colour over the grey
    low = values < 1.1  # blue to cyan: blue the strongest channel
    assert low.sum() > 50 and np.mean(surface[low].argmax(axis=-1) == 2) > 0.9
    rest, _ = colours(offSurface)
    assert np.mean(rest.max(axis=-1) - rest.min(axis=-1) < 20) > 0.95  # grey: the flattened image alone


def test_a_bad_step_shows_a_message_in_the_page(browser_run):
    step = browser_run["steps"]["bad-step"]
    assert step["status"]["message"]["level"] == "error"  # refused by the page's check (Request's range)
    assert step["message"]["text"] == "Step must be a number from 0.001 to 1000 mm, got 0"
    assert step["message"]["text"] == step["status"]["message"]["text"]
    assert step["restoredMessage"]["level"] == "success"


def test_save_downloads_the_outputs_of_the_section_shown(browser_run):
    step = browser_run["steps"]["save"]
    assert step["suggestedFilename"] == "curved-section-freeform.zip"
    with zipfile.ZipFile(step["file"]) as archive:
        names = {Path(entry).name for entry in archive.namelist()}
        report = json.loads(archive.read("curved-section/report.json"))
    assert {"flattened.nrrd", "mapping.nrrd", "mask.nrrd", "surface.vtk", "preview.png", "report.json", "grid.nrrd",
            "distortion.nrrd", "curve-1.mrk.json", "curve-2.mrk.json", "curve-3.mrk.json"} <= names
    final = browser_run["record"]["finalStatus"]
    assert report["imageSize"] == final["section"]["imageSize"] and report["curveCount"] == 3
    assert [curve["name"] for curve in report["inputs"]["curves"]] == [curve["name"] for curve in final["curves"]]


def test_the_browser_run_stays_under_two_minutes(browser_run):
    assert browser_run["record"]["totalSeconds"] < 120
