"""Checks of the browser run's viewer steps (Testing/web/viewerSteps.js), called by test_Web.py: the latency of a
window/level drag (a benchmark: it prints figures) and the line measured on the flattened image."""

from __future__ import annotations

import sys

import numpy as np

from CurvedSectionsLib.geometry import Mapping

VIEWS = ("Red", "Green", "Yellow", "ThreeD", "Flattened")


def windowLevelLatencyFigures(step) -> dict:
    """Median ms from a mouse move of the drag to each view's image with the new window/level, to all views', and
    to the server's window/level; each view's median render ms, encode ms, bytes, columns and rows (costs)."""
    steady = step["steady"]
    perView = {tag: float(np.median([move["views"][tag] for move in steady if move["views"][tag] is not None]))
               for tag in VIEWS}
    complete = [max(move["views"].values()) for move in steady if None not in move["views"].values()]
    sent = {tag: float(np.median([move["sentAfterChangeMs"][tag] for move in steady
                                  if move["sentAfterChangeMs"][tag] is not None] or [np.nan])) for tag in VIEWS}
    costs = {tag: np.median(np.array(step["frameCosts"][tag], float)[:, 2:], axis=0) for tag in VIEWS
             if step.get("frameCosts", {}).get(tag)}
    return {"costs": costs, "perView": perView, "allViews": float(np.median(complete)) if complete else None,
            "sent": sent,
            "server": float(np.median([move["serverMs"] for move in steady if move["serverMs"] is not None])),
            "fastSettled": step["fastSettled"]}


def checkWindowLevelLatency(step) -> None:
    figures = windowLevelLatencyFigures(step)
    perView = ", ".join(f"{tag} {value:.0f}" for tag, value in figures["perView"].items())
    sent = ", ".join(f"{tag} {value:.0f}" for tag, value in figures["sent"].items())
    sys.stdout.write(
        f"\nwindow/level drag latency (mouse move to the view's image with the new W/L in the page, median of "
        f"{len(step['steady'])} moves 150 ms apart), ms: {perView}; all views {figures['allViews']:.0f}; to the "
        f"server's W/L {figures['server']:.0f}; from the server's W/L to its sending each view's frame: {sent}. "
        f"A {step['fastMoves']}-move drag at 60 moves/s ({step['changesDuringFast']} W/L steps taken): last move to "
        f"each view's image, ms: {step['fastSettled']}. Renders per view {step['rendered']} for "
        f"{step['changesDuringDrag']} W/L steps (frames of a change {step['changeFrames']}, still frames "
        f"{step['stillFrames']}). Each view's frame of a change during the drag (median): "
        + ", ".join(f"{tag} render {cost[0]:.0f} ms, encode {cost[1]:.0f} ms, {cost[2] / 1000:.0f} kB, "
                    f"{cost[3]:.0f}x{cost[4]:.0f}" for tag, cost in figures["costs"].items()) + "\n")
    # every move of the drag reaches the server and every view (speed targets: the figures above, make bench)
    assert all(move["serverMs"] is not None for move in step["steady"]), step["steady"]
    assert all(value is not None for move in step["steady"] for value in move["views"].values()), step["steady"]
    assert all(value is not None for value in step["fastSettled"].values()), step["fastSettled"]
    # each view renders once per window/level step at most: a frame of a change per step (still frames, rendered again,
    # come where the drag pauses for Rendering.STILL_AFTER_SECONDS, the server's too when it lags), and the fast
    # drag's steps were coalesced, not queued: fewer steps than moves
    for tag in VIEWS:
        assert 1 <= step["changeFrames"][tag] <= step["changesDuringDrag"] + 1, (tag, step)
        assert step["rendered"][tag] <= step["changeFrames"][tag] + step["stillFrames"][tag], (tag, step)
    assert step["changesDuringFast"] <= step["fastMoves"]


def checkLineMeasurement(step, phantom, headlessRuled) -> None:
    """A line along a ruling of the ruled image and one across it: the same length in the image and along the
    surface (a ruled flattening keeps lengths); along the ruling, the 3D distance between its ends (the library
    computing the section headless) and a straight line along S (the rulings of an axial curve at 0°)."""
    assert step["sectionType"] == "ruled" and step["rotationDeg"] == 0
    along, across = step["alongRuling"], step["across"]
    for line in (along, across):
        reading = line["reading"]
        pixels = np.array(reading["pixels_IJ"])
        spacing = line["status"]["section"]["flattenedVolume"]["spacingMm"][0]
        assert np.allclose(pixels, line["ends"], atol=1.0), (pixels, line["ends"])  # the clicks hit their pixels
        np.testing.assert_allclose(reading["imageLengthMm"], np.linalg.norm(pixels[1] - pixels[0]) * spacing,
                                   rtol=1e-6)
        assert abs(reading["surfaceLengthMm"] - reading["imageLengthMm"]) < 0.01 * reading["imageLengthMm"], reading
        assert reading["alongPreservedOrientation"] and line["note"] is None
        assert f"in the image {reading['imageLengthMm']:.1f} mm" in line["shown"]
        assert f"along the surface {reading['surfaceLengthMm']:.1f} mm" in line["shown"]
        assert line["interactionModes"]["flattened"] == 5  # placing done: a left drag sets the W/L again
    status = along["status"]
    active = next(curve for curve in status["curves"] if curve["id"] == status["activeCurveId"])
    expected = headlessRuled(phantom, active)
    assert list(expected.image.shape[::-1]) == status["section"]["imageSize"]
    ends_RAS = Mapping.pixelToPoint(expected.mapping_RAS, np.array(along["reading"]["pixels_IJ"]))
    chord = ends_RAS[1] - ends_RAS[0]
    np.testing.assert_allclose(along["reading"]["points_RAS"], ends_RAS, atol=1e-3)
    assert abs(np.linalg.norm(chord) - along["reading"]["surfaceLengthMm"]) < 0.05, (chord, along["reading"])
    assert abs(abs(chord[2]) - np.linalg.norm(chord)) < 1e-3 * np.linalg.norm(chord)  # a ruling: straight along S
    # across the rulings: the path on the surface is never shorter than the 3D distance of its ends
    ends_RAS = Mapping.pixelToPoint(expected.mapping_RAS, np.array(across["reading"]["pixels_IJ"]))
    np.testing.assert_allclose(across["reading"]["points_RAS"], ends_RAS, atol=1e-3)
    assert across["reading"]["surfaceLengthMm"] >= np.linalg.norm(ends_RAS[1] - ends_RAS[0]) - 1e-6
    assert step["clearedModes"]["flattened"] == 5
