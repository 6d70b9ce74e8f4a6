"""The page's tools in a real browser (CurvedSectionsWeb/CrossSectionPanel.py): curve from segmentation,
cross-sections with the lumen profile, the rotational series. The server shows a straight tilted tube of known
radius (test_WebCrossSectionsController.tubeArrays); Testing/web/e2eCrossSections.js drives the page, and what
the server then holds (GET /curved-sections/status) and shows (screenshots, in Testing/artifacts/web-cross-sections)
is checked against the tube. Skipped as test_Web.py is, without chromium, node, playwright-core or trame-slicer.
"""

from __future__ import annotations

import re
import shutil
import sys

import numpy as np
import pytest

from test_Web import readPng
from webServing import REPO, runBrowserScript, skipWithoutBrowser, webServer
from test_WebCrossSectionsController import TUBE_DIRECTION_RAS, TUBE_RADIUS_MM, distancesToTubeAxis, tubeArrays

ARTIFACTS_DIR = REPO / "Testing" / "artifacts" / "web-cross-sections"
BROWSER_RUN_SECONDS = 90


@pytest.fixture(scope="module")
def tools_run():
    """The tube served, e2eCrossSections.js run against it; yields its steps by name."""
    skipWithoutBrowser()
    from CurvedSectionsLib.files import FileIO

    shutil.rmtree(ARTIFACTS_DIR, ignore_errors=True)
    ARTIFACTS_DIR.mkdir(parents=True)
    volume, labels, ijkToRas = tubeArrays()
    volumePath, labelsPath = ARTIFACTS_DIR / "tube.nrrd", ARTIFACTS_DIR / "tube-labels.nrrd"
    FileIO.writeImage(str(volumePath), volume, ijkToRas)
    FileIO.writeImage(str(labelsPath), labels, ijkToRas)
    with webServer(["--volume", str(volumePath)], ARTIFACTS_DIR / "server-stderr.log") as url:
        record = runBrowserScript("e2eCrossSections.js", url, ARTIFACTS_DIR, "e2e-cross-sections-result.json",
                                  BROWSER_RUN_SECONDS, ["--segmentation", str(labelsPath)])
        sys.stdout.write(f"\ntools browser run: {record['seconds']:.1f} s\n")
        yield {step["name"]: step for step in record["steps"]} | {"record": record}


def test_the_curve_from_the_uploaded_tube_segmentation_lies_on_its_axis_and_its_creation_undoes(tools_run):
    step = tools_run["curve-from-segmentation"]
    curve = step["created"]["curves"][0]
    points = np.array(curve["controlPoints_RAS"])
    assert curve["name"] == "tube-labels-1-centerline" and "tube-labels-1-centerline created" in step["createdText"]
    assert distancesToTubeAxis(points).max() < 0.5
    assert np.ptp(points @ TUBE_DIRECTION_RAS) > 50.0
    assert step["created"]["section"]["type"] == "ruled" and step["created"]["section"]["upToDate"]
    assert step["message"]["level"] == "success" and "control points along the centerline" in step["message"]["text"]
    assert step["undone"] == 0  # Undo removed it ...
    assert step["redone"]["curves"][0]["controlPoints_RAS"] == curve["controlPoints_RAS"]  # ... and it came back
    assert tools_run["record"]["consoleErrors"] == []


def test_the_cross_section_shows_the_tubes_lumen_area_and_moves_by_slider_and_plot(tools_run):
    step = tools_run["cross-sections"]
    slid = step["slid"]["tools"]["crossSections"]
    area = np.pi * TUBE_RADIUS_MM ** 2
    assert slid["measures"]["lumenAreaMm2"] == pytest.approx(area, rel=0.05)
    shown = float(re.search(r"area ([\d.]+) mm²", step["measuresText"]).group(1))
    assert shown == pytest.approx(slid["measures"]["lumenAreaMm2"], abs=0.06)  # the page shows the server's number
    assert "equivalent Ø" in step["measuresText"] and "Position 10.0 mm" in step["sliderLabel"]
    assert "plane 6 of" in step["infoText"]  # planes every 2 mm: 10 mm is the sixth
    assert distancesToTubeAxis([slid["planeCenter_RAS"]])[0] < 0.5
    assert abs(np.dot(slid["planeNormal_RAS"], TUBE_DIRECTION_RAS)) > 0.99
    assert slid["planeShownIn3d"]
    # by a threshold halfway between the tube and the background: the ramp's middle is the radius
    thresholded = step["thresholded"]["tools"]["crossSections"]
    assert thresholded["arcLengthMm"] == 10.0
    assert thresholded["measures"]["lumenAreaMm2"] == pytest.approx(area, rel=0.02)
    assert f"area {thresholded['measures']['lumenAreaMm2']:.1f} mm²" in step["thresholdMeasuresText"]
    # the click at 3/4 of the plot's width: the arc length the plot's axis puts there
    clicked = step["clicked"]["tools"]["crossSections"]
    fraction = (0.75 * 300 - 38) / (300 - 38 - 34)
    assert clicked["arcLengthMm"] == pytest.approx(fraction * clicked["curveLengthMm"], abs=1.01)  # nearest plane
    assert clicked["arcLengthMm"] % 2.0 == pytest.approx(0.0, abs=1e-9)
    profile = np.array(clicked["profile"]["lumenAreaMm2"], float)
    assert np.nanmedian(profile) == pytest.approx(area, rel=0.05)
    # the plane's picture: the bright tube in the middle, outlined, dark around
    picture = readPng(ARTIFACTS_DIR / "xs-02-plane.png")
    rows, columns = picture.shape[:2]
    assert picture[rows // 2, columns // 2].mean() > 200 and picture[5, 5].mean() < 30
    outline = (picture[..., 0] > 200) & (picture[..., 2] < 120)
    assert outline.sum() > 50
    plot = readPng(ARTIFACTS_DIR / "xs-03-profile.png")
    rows = plot.shape[0]
    blue = (plot[..., 2] > 180) & (plot[..., 0] < 140)  # the area, in the upper panel
    assert blue[: rows // 2].sum() > 50 and blue[rows // 2:].sum() == 0
    red = (plot[..., 0] > 180) & (plot[..., 2] < 140)  # the diameters (the max drawn last), in the lower one
    assert red[rows // 2:].sum() > 50 and red[: rows // 2].sum() == 0


def test_the_rotational_series_plays_changing_angles_and_keeps_the_page_responsive(tools_run):
    step = tools_run["rotations"]
    angles = [entry["angleDeg"] for entry in step["seen"]]
    assert len(angles) >= 4 and len(set(angles)) == len(angles)
    assert set(angles) <= {30.0 * k for k in range(6)}  # 6 rotations over 180° from the user's 0°
    # the page says the angle shown (a frame behind the server at most), and it changes
    shownAngles = [float(match.group(1)) for entry in step["seen"]
                   for match in [re.search(r"rotation (-?[\d.]+)° \(\d of 6\)", entry["text"])] if match]
    assert len(set(shownAngles)) >= 2 and set(shownAngles) <= {30.0 * k for k in range(6)}, step["seen"]
    assert any(re.search(r"rotation [\d.]+° \(\d of 6\)", entry["textOnView"]) for entry in step["seen"])
    assert step["shots"][1]["angleDeg"] != step["shots"][0]["angleAfterDeg"]
    first, second = (readPng(ARTIFACTS_DIR / shot["name"]) for shot in step["shots"])
    assert first.std() > 10 and second.std() > 10
    assert np.abs(first - second).mean() > 0.5  # the flattened view changed with the rotation
    assert step["inputWhilePlaying"]["tools"]["rotation"]["playing"]
    stopped = step["stopped"]
    assert not stopped["tools"]["rotation"]["playing"] and stopped["parameters"]["rotationDeg"] == 0.0
