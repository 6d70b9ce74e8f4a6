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

import json
import shutil
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib import Phantom
from CurvedSectionsLib.geometry.Distortion import DISTORTION_COMPONENTS
from CurvedSectionsLib.mrml.MrmlAdapters import addVolumeFromArray, createScene
import webViewerChecks
from webServing import REPO, runBrowserScript, skipWithoutBrowser, webServer
from test_WebController import headlessFreeform, headlessRuled  # Testing/ is on the path (pytest's rootdir)

ARTIFACTS_DIR = REPO / "Testing" / "artifacts" / "web"
BROWSER_RUN_SECONDS = 170
# The phantom aorta's centres on the axial view's default slice (S 11 mm): ascending (15, 25), descending
# (-20, -30); the curves of e2e.js cross both.
TISSUE_HU, LUMEN_HU = Phantom.tissueHu, Phantom.lumenHu


# ---------------------------------------------------------------------------------------------
# The page in a real browser


UPLOAD_OFFSET_HU = 100


def writeUploads(folder: Path):
    """The files the browser test uploads: the phantom 100 HU brighter (NRRD) and its lumen as a label map."""
    from CurvedSectionsLib.files import FileIO

    phantom = Phantom.makePhantom(spacingMm=2.0)
    volumePath, labelsPath = folder / "uploaded-ct.nrrd", folder / "lumen-labels.nrrd"
    FileIO.writeImage(str(volumePath), (phantom.array_KJI + UPLOAD_OFFSET_HU).astype(np.int16), phantom.ijkToRas)
    FileIO.writeImage(str(labelsPath), (phantom.array_KJI >= LUMEN_HU - 50).astype(np.uint8), phantom.ijkToRas)
    return volumePath, labelsPath


@pytest.fixture(scope="module")
def browser_run():
    """Starts the server (phantom, free port), runs e2e.js against it; yields the run's record."""
    skipWithoutBrowser()
    shutil.rmtree(ARTIFACTS_DIR, ignore_errors=True)
    ARTIFACTS_DIR.mkdir(parents=True)
    started = time.monotonic()
    with webServer([], ARTIFACTS_DIR / "server-stderr.log") as url:
        serverSeconds = time.monotonic() - started
        uploads = writeUploads(ARTIFACTS_DIR)
        record = runBrowserScript("e2e.js", url, ARTIFACTS_DIR, "e2e-result.json", BROWSER_RUN_SECONDS,
                                  ["--upload-volume", str(uploads[0]), "--upload-segmentation", str(uploads[1])])
        record["serverStartSeconds"] = serverSeconds
        record["totalSeconds"] = time.monotonic() - started
        steps = {step["name"]: step for step in record["steps"]}
        sys.stdout.write(f"\nbrowser run: server up in {serverSeconds:.1f} s, e2e {record['seconds']:.1f} s; "
                         + ", ".join(f"{name} {step['seconds']:.1f} s" for name, step in steps.items()) + "\n")
        yield {"record": record, "steps": steps}


@pytest.fixture(scope="module")
def phantom():
    return Phantom.makePhantom(spacingMm=2.0)  # what the server loads without --volume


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
    assert onSurface.sum() > 100 and offSurface.sum() > 0, (onSurface.sum(), offSurface.sum())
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


def test_the_browser_run_stays_under_three_minutes(browser_run):
    assert browser_run["record"]["totalSeconds"] < 180


def test_a_wrong_custom_normal_then_automatic_clears_the_error_and_updates_again(browser_run):
    step = browser_run["steps"]["plane-normal-error"]
    assert step["refused"]["level"] == "error" and "plane normal" in step["refused"]["text"]
    assert step["refusedShown"]["text"] == step["refused"]["text"]
    assert step["cleared"]["level"] == "success" and step["clearedShown"]["level"] == "success"
    assert step["parameters"]["planeOrientation"] == "automatic"  # the page's former "auto" is read as automatic


def test_window_level_follows_a_left_drag_presets_and_auto_on_every_view(browser_run, phantom):
    from trame_slicer.core import VolumeWindowLevel

    from CurvedSectionsWeb.WindowLevel import PRESETS

    step = browser_run["steps"]["window-level"]
    before, dragged = step["before"], step["dragged"]
    # Slicer's widget: the window grows by the scalar range over the view's smaller side per pixel right,
    # the level by as much per pixel up (the drag went 40 px right, 20 px up).
    latencies = {tag: sorted(move["latency"][tag] for move in step["moves"] if move["latency"][tag] is not None)
                 for tag in ("Red", "Flattened", "ThreeD", "Green")}
    sys.stdout.write(f"\nwindow/level drag: mouse move to the view's image with the new W/L in the page, ms: "
                     f"{latencies}; to the server's W/L set, ms: "
                     f"{[round(move['serverMs']) for move in step['moves']]}\n")
    low, high = before["scalarRange"]
    gain = (high - low) / min(step["redWindowSize"])
    assert abs(dragged["window"] - (before["window"] + 40 * gain)) < 2 * gain, (before, dragged)
    assert abs(dragged["level"] - (before["level"] + 20 * gain)) < 2 * gain, (before, dragged)
    presets = [preset["windowLevel"] for preset in step["presets"].values()]
    for windowLevel in (dragged, step["auto"], step["fromFlattened"], *presets):
        for flattened in windowLevel["flattened"].values():  # the flattened images
            np.testing.assert_allclose(flattened, [windowLevel["window"], windowLevel["level"]], atol=1e-6)
        for scalarRange in windowLevel["surfaceScalarRange"].values():  # the surfaces' texture in 3D
            np.testing.assert_allclose(scalarRange, [windowLevel["level"] - windowLevel["window"] / 2,
                                                     windowLevel["level"] + windowLevel["window"] / 2], atol=1e-6)
    for key, (_, window, level) in PRESETS.items():
        shown = step["presets"][key]
        assert (shown["windowLevel"]["window"], shown["windowLevel"]["level"]) == (window, level)
        assert shown["text"] == f"W {window:.0f} / L {level:.0f} HU"
    scene = createScene()
    volume = addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "Phantom")
    autoLow, autoHigh = VolumeWindowLevel.get_volume_auto_min_max_range(volume)
    assert abs(step["auto"]["window"] - (autoHigh - autoLow)) < 1e-6
    assert abs(step["auto"]["level"] - (autoHigh + autoLow) / 2) < 1e-6
    # the drag on the flattened view: 30 px right, the gain of that view's size and the flattened image's range
    flattenedLow, flattenedHigh = step["auto"]["flattenedScalarRange"]["freeform"]
    flattenedGain = (flattenedHigh - flattenedLow) / min(step["flattenedWindowSize"])
    # (the first 10 px move of the three may only start the drag: Slicer's click-and-drag)
    moves = (step["fromFlattened"]["window"] - step["auto"]["window"]) / (10 * flattenedGain)
    assert round(moves) in (2, 3) and abs(moves - round(moves)) < 0.3, moves
    assert abs(step["fromFlattened"]["level"] - step["auto"]["level"]) < 2 * flattenedGain  # no move up or down
    assert all(len(values) == len(step["moves"]) for values in latencies.values()), latencies
    # about 100 ms on an idle machine; the bound leaves room for shared cores (speed targets: tools/)
    assert latencies["Red"][len(latencies["Red"]) // 2] < 1000


def test_values_under_the_mouse_and_at_a_click_with_their_unit_and_3d_point(browser_run, phantom):
    step = browser_run["steps"]["probe"]
    lumen = np.array(step["lumen"], float)
    ijk = np.rint(np.linalg.inv(phantom.ijkToRas) @ np.append(step["onRed"]["point_RAS"], 1.0))[:3].astype(int)
    expected = float(phantom.array_KJI[ijk[2], ijk[1], ijk[0]])
    assert np.linalg.norm(np.array(step["onRed"]["point_RAS"]) - lumen) < 1.0
    assert step["onRed"]["value"] == expected and abs(expected - LUMEN_HU) < 60
    assert step["redText"].startswith(f"{expected:.0f} HU at R ")
    assert step["clicked"]["value"] == expected and f"{expected:.0f} HU" in step["clickText"]
    flattened = step["onFlattened"]
    status = step["status"]
    expectedSection = headlessFreeform(phantom, status["curves"])
    i, j = step["pixel"]
    assert flattened["pixel_IJ"] == [i, j]
    assert abs(flattened["value"] - float(expectedSection.image[j, i])) < 1e-3
    aimedAt = Mapping.pixelToPoint(expectedSection.mapping_RAS, np.array([i, j], float))
    assert np.linalg.norm(np.array(flattened["point_RAS"]) - aimedAt) < 1.5
    np.testing.assert_allclose(flattened["point_LPS"], np.array(flattened["point_RAS"]) * [-1, -1, 1], atol=1e-9)
    lps = flattened["point_LPS"]
    assert f"LPS {lps[0]:.1f}, {lps[1]:.1f}, {lps[2]:.1f} mm" in step["flattenedText"]
    assert "HU at pixel" in step["flattenedText"] and "RAS " in step["flattenedText"]


def test_slice_views_show_orientation_letters_their_position_and_a_ruler(browser_run):
    step = browser_run["steps"]["overlays"]
    status, shown = step["status"], step["shown"]
    # Slicer's radiological convention: the patient's right on the left of the axial and coronal views
    assert shown["Red"] | {"position": None} == {"left": "R", "right": "L", "top": "A", "bottom": "P", "position": None}
    assert (shown["Green"]["left"], shown["Green"]["top"], shown["Green"]["bottom"]) == ("R", "S", "I")
    assert (shown["Yellow"]["top"], shown["Yellow"]["bottom"]) == ("S", "I")
    assert {shown["Yellow"]["left"], shown["Yellow"]["right"]} == {"A", "P"}
    for tag, axis in (("Red", "S"), ("Green", "A"), ("Yellow", "R")):
        view = status["views"][tag]
        normal = np.array(view["planeNormal_RAS"])
        offset = float(np.dot(normal, view["planeOrigin_RAS"])) * np.sign(normal[np.argmax(np.abs(normal))])
        assert shown[tag]["position"] == f"{axis} {offset:.1f} mm"
    assert all(rulerType == 1 for rulerType in status["windowLevel"]["rulerTypes"].values())


def test_the_flattened_view_title_leaves_the_image_clear_and_the_free_form_ruler_says_where_it_holds(browser_run):
    step = browser_run["steps"]["overlays"]
    status = step["status"]
    columns, rows = status["section"]["flattenedVolume"]["dimensions"][:2]
    corners = np.array([[i, j] for i in (-0.5, columns - 0.5) for j in (-0.5, rows - 0.5)])
    screen = screenPositionsOfPixels(status, corners)
    titleBottom = step["titleBox"]["y"] + step["titleBox"]["height"] - step["flattenedBox"]["y"]
    assert screen[:, 1].min() > titleBottom, (screen, step["titleBox"])
    assert "true mm along the columns" in step["notes"]["cs-ruler-note"]
    assert step["notes"]["cs-ruler-note-ruled"] is None
    from CurvedSectionsLib.geometry.Distortion import OVERLAY_RANGES

    assert step["notes"]["cs-grid-label"] == "grid: a line every 10 mm along the u0 curve, and the u0 curve"
    low, high = OVERLAY_RANGES["angularDistortion"]
    assert (step["notes"]["cs-legend-low"], step["notes"]["cs-legend-high"]) == (f"{low:g}", f"{high:g}")
    assert "angular distortion" in step["notes"]["cs-distortion-legend"]


def test_a_deleted_curve_comes_back_with_undo(browser_run):
    step = browser_run["steps"]["undo-delete"]
    assert [c["name"] for c in step["deleted"]] == ["Curve 1", "Curve 2"]
    assert "Curve 3 deleted" in step["deletedText"]
    assert [c["name"] for c in step["restored"]] == [c["name"] for c in step["before"]]
    for before, restored in zip(step["before"], step["restored"]):
        np.testing.assert_allclose(restored["controlPoints_RAS"], before["controlPoints_RAS"], atol=1e-9)
        assert restored["color"] == before["color"]
    assert step["restoredSection"]


def test_a_long_computation_shows_the_busy_indicator_and_keeps_the_clicks(browser_run):
    step = browser_run["steps"]["busy"]
    sys.stdout.write(f"\nbusy: a 0.063 mm cubic free-form section with a 10 mm MIP slab computed in "
                     f"{step['lastComputeSeconds']:.2f} s\n")
    assert step["lastComputeSeconds"] > 0.5  # long enough for the indicator
    assert step["seen"] and step["busyGone"]
    assert step["windowAfter"] == 1000  # the Bone preset clicked while the server computed


def test_the_rotation_slider_shows_its_value_and_home_goes_back_to_no_rotation(browser_run):
    step = browser_run["steps"]["rotation"]
    assert step["turned"] == 3 and step["turnedLabel"] == "Rotation 3°"
    assert step["home"] == 0 and step["homeLabel"] == "Rotation 0°"


def test_the_page_fits_1366_by_768_with_the_save_button_in_sight(browser_run):
    step = browser_run["steps"]["layout-1366"]
    save = step["save"]
    assert save is not None and save["y"] >= 0 and save["y"] + save["height"] <= 768 and step["saveEnabled"]
    assert step["scrollHeight"] <= 768
    for tag, box in step["boxes"].items():
        assert box["width"] > 150 and box["height"] > 150 and box["x"] + box["width"] <= 1366 + 1, (tag, box)
        assert box["y"] + box["height"] <= 768 + 1, (tag, box)


def test_a_wheel_step_renders_only_the_views_it_changes(browser_run):
    step = browser_run["steps"]["wheel"]
    sys.stdout.write(f"\nwheel: 5 steps on the axial view settle in {step['settledMs']} ms; "
                     f"renders {step['rendered']}; "
                     f"images {step['imagesPerView']}\n")
    assert step["after"] != step["before"]
    # The axial view renders, and the 3D view, which shows the axial plane (it moves there); the other slice views
    # and the flattened view never (they rendered at every step, then once each: their second, still frame).
    assert step["rendered"]["Red"] >= 1 and step["rendered"]["ThreeD"] >= 1
    assert all(step["rendered"][tag] == 0 for tag in ("Green", "Yellow", "Flattened")), step["rendered"]


def test_window_level_drag_latency_to_every_view(browser_run):
    webViewerChecks.checkWindowLevelLatency(browser_run["steps"]["window-level-latency"])


def test_a_line_on_the_ruled_image_measures_its_length_in_the_image_along_the_surface_and_in_3d(browser_run, phantom):
    webViewerChecks.checkLineMeasurement(browser_run["steps"]["measure-line"], phantom, headlessRuled)


def test_a_volume_and_a_segmentation_uploaded_from_the_page_replace_the_volume_and_show(browser_run, phantom):
    step = browser_run["steps"]["upload"]
    loaded = step["loaded"]
    assert loaded["volume"]["name"] == "uploaded-ct" and loaded["volume"]["dimensions"] == step["before"]["dimensions"]
    assert "volume: uploaded-ct" in step["volumeText"] and "segmentation: lumen-labels" in step["volumeText"]
    assert all(view["backgroundVolumeId"] == loaded["volume"]["id"] for tag, view in loaded["views"].items()
               if tag in ("Red", "Green", "Yellow"))
    assert loaded["section"]["upToDate"]  # the section recomputed on the new volume
    ijk = np.rint(np.linalg.inv(phantom.ijkToRas) @ np.append(step["probe"]["point_RAS"], 1.0))[:3].astype(int)
    assert step["probe"]["value"] == float(phantom.array_KJI[ijk[2], ijk[1], ijk[0]]) + UPLOAD_OFFSET_HU
    segmented = step["segmented"]
    assert all(segmented["views"][tag]["foregroundVolumeId"] for tag in ("Red", "Green", "Yellow"))
    # the lumen is coloured on the axial view, the tissue around it grey
    picture = readPng(ARTIFACTS_DIR / "14-upload-segmentation-Red.png")
    view = segmented["views"]["Red"]
    xyToRas = np.array(view["xyToRas"])
    height = view["dimensions"][1]

    def screen(point):
        xy, *_ = np.linalg.lstsq(xyToRas[:3, :2], np.asarray(point) - xyToRas[:3, 3], rcond=None)
        return int(round(xy[0])), int(round(height - 1 - xy[1]))
    # 8.5 mm from the lumen's centre (radius 12 mm) and 8 mm from the curve drawn through it; tissue 15 mm right
    lumenColumn, lumenRow = screen([step["lumen"][0] + 6.0, step["lumen"][1] - 6.0, step["lumen"][2]])
    tissueColumn, tissueRow = screen([step["lumen"][0] + 15.0, step["lumen"][1], step["lumen"][2]])
    saturation = lambda pixel: float(pixel.max() - pixel.min())  # noqa: E731
    # the label map's colour for label 1 over the lumen
    assert saturation(picture[lumenRow, lumenColumn]) > 30, picture[lumenRow, lumenColumn]
    assert saturation(picture[tissueRow, tissueColumn]) < 10, picture[tissueRow, tissueColumn]




def test_a_second_tab_is_read_only_until_it_takes_control(browser_run):
    step = browser_run["steps"]["second-tab"]
    assert step["firstVeiled"] == 0  # the first tab controls the session
    assert step["curvesAfterClick"] == step["curvesBefore"]  # the second tab's click changed nothing
    assert step["secondVeiledAfterTaking"] == 0  # after Take control: the second tab controls, the first is veiled
    assert step["firstVeiledAtEnd"] == 0 and step["ownerAtEnd"]  # the second closed: the first controls again
