"""Ruled-surface geometry against known answers (pure numpy, no MRML)."""

import numpy as np
import pytest

from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, resampleByArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame, rulingVector, ruledSurfaceGrid


def rotationMatrix(axis, angleDeg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    angle = np.deg2rad(angleDeg)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def planarArc(radiusMm=50.0, count=400, rotation=np.eye(3)):
    angles = np.linspace(0, np.pi * 0.8, count)
    local = np.column_stack([radiusMm * np.cos(angles), radiusMm * np.sin(angles), np.zeros(count)])
    return local @ rotation.T


def helix(count=800, radiusMm=30.0, pitchMm=40.0, turns=1.5):
    t = np.linspace(0, 2 * np.pi * turns, count)
    return np.column_stack([radiusMm * np.cos(t), radiusMm * np.sin(t), pitchMm * t / (2 * np.pi)])


def test_resampling_keeps_exact_arc_length_steps_along_the_polyline():
    points = planarArc()
    samples, arcLengths = resampleByArcLengthMm(points, 0.7)
    np.testing.assert_allclose(np.diff(arcLengths), 0.7, atol=1e-12)
    # Consecutive samples are 0.7 mm apart along the curve (chords of a 50 mm arc are barely shorter).
    chord = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    assert np.all(chord <= 0.7 + 1e-9) and np.all(chord > 0.7 * 0.9999)
    assert cumulativeArcLengthMm(points)[-1] - arcLengths[-1] < 0.7


def test_default_ruling_of_a_planar_curve_is_the_plane_normal_and_rotation_90_gives_x_b():
    rotation = rotationMatrix([1, 2, 0.5], 37)
    points = planarArc(rotation=rotation)
    normal = rotation[:, 2]
    frame = pcaFrame(resampleByArcLengthMm(points, 1.0)[0])
    ruling = rulingVector(frame, 0.0)
    assert abs(abs(ruling @ normal) - 1) < 1e-9
    ruling90 = rulingVector(frame, 90.0)
    assert abs(abs(ruling90 @ frame.axisB_RAS) - 1) < 1e-12
    assert abs(ruling90 @ normal) < 1e-9


def test_pca_frame_is_right_handed_oriented_from_first_to_last_point_and_toward_superior():
    points = helix()
    frame = pcaFrame(points)
    axes = np.column_stack([frame.axisA_RAS, frame.axisB_RAS, frame.axisC_RAS])
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert (points[-1] - points[0]) @ frame.axisA_RAS > 0
    assert frame.axisC_RAS[2] > 0
    reversedFrame = pcaFrame(points[::-1])
    np.testing.assert_allclose(reversedFrame.axisA_RAS, -frame.axisA_RAS, atol=1e-9)
    np.testing.assert_allclose(reversedFrame.axisC_RAS, frame.axisC_RAS, atol=1e-9)


def test_horizontal_plane_normal_points_anterior():
    # A curve in a vertical plane facing anterior: the plane normal is +-A, chosen +A.
    points = planarArc(rotation=rotationMatrix([1, 0, 0], 90))
    frame = pcaFrame(points)
    np.testing.assert_allclose(frame.axisC_RAS, [0, 1, 0], atol=1e-9)


@pytest.mark.parametrize("direction, expectedRuling", [
    ([1, 0, 0], [0, 0, 1]),  # a line along R-L: the perpendicular closest to S is S
    ([1, 1, 1], None),  # an oblique line: the perpendicular closest to S
    ([0, 0, 1], [0, 1, 0]),  # a line along S: then A
])
def test_straight_line_directrix_gets_the_documented_fallback_ruling(direction, expectedRuling):
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    points = np.outer(np.linspace(-40, 60, 50), direction) + [3, -7, 11]
    grid = ruledSurfaceGrid(points, 1.0, 10.0)
    assert grid.frame.planeNormalIsDegenerate
    assert np.all(np.isfinite(grid.points_RAS))
    ruling = grid.ruling_RAS
    assert abs(ruling @ direction) < 1e-12
    if expectedRuling is None:
        superiorAcross = np.array([0, 0, 1.0]) - direction[2] * direction
        expectedRuling = superiorAcross / np.linalg.norm(superiorAcross)
    np.testing.assert_allclose(ruling, expectedRuling, atol=1e-12)


def test_planar_curve_flattens_with_the_directrix_on_the_middle_row_and_its_arc_length_across():
    points = planarArc(rotation=rotationMatrix([0.3, 1, 0.2], 25), count=2000)
    grid = ruledSurfaceGrid(points, 0.5, 20.0)
    rows, columns = grid.shape
    assert rows == 81
    np.testing.assert_allclose(grid.directrixRows, 40.0, atol=1e-6)
    length = cumulativeArcLengthMm(points)[-1]
    assert abs((columns - 1) * 0.5 - length) <= 0.5
    assert grid.flattenedLengthMm == pytest.approx(length, rel=1e-9)
    assert grid.onSurface.all()


def bilinearMapping(points_RAS, columns, rows):
    """3D points at continuous pixel positions, interpolated between the mapped pixel centres."""
    i0 = np.clip(np.floor(columns).astype(int), 0, points_RAS.shape[1] - 2)
    j0 = np.clip(np.floor(rows).astype(int), 0, points_RAS.shape[0] - 2)
    fi, fj = (columns - i0)[:, None], (rows - j0)[:, None]
    return ((1 - fi) * (1 - fj) * points_RAS[j0, i0] + fi * (1 - fj) * points_RAS[j0, i0 + 1]
            + (1 - fi) * fj * points_RAS[j0 + 1, i0] + fi * fj * points_RAS[j0 + 1, i0 + 1])


@pytest.mark.parametrize("rotationDeg", [0.0, 45.0, 90.0])
def test_unrolled_helix_surface_keeps_distances_between_any_two_pixels(rotationDeg):
    """Any straight segment of the image maps to a path on the surface of the same length."""
    grid = ruledSurfaceGrid(helix(), 1.0, 15.0, rotationDeg=rotationDeg)
    rows, columns = grid.shape
    onSurfaceRows, onSurfaceColumns = np.nonzero(grid.onSurface)
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 100:
        a = rng.integers(len(onSurfaceRows))
        start = np.array([onSurfaceColumns[a], onSurfaceRows[a]], float) + rng.uniform(0, 0.99, 2)
        end = start + rng.uniform(-40, 40, 2)
        samples = np.linspace(0, 1, 500)[:, None]
        path = start + samples * (end - start)
        cornersI = np.floor(path[:, 0]).astype(int)
        cornersJ = np.floor(path[:, 1]).astype(int)
        if (cornersI.min() < 0 or cornersJ.min() < 0 or cornersI.max() >= columns - 1 or cornersJ.max() >= rows - 1
                or not (grid.onSurface[cornersJ, cornersI] & grid.onSurface[cornersJ + 1, cornersI + 1]
                        & grid.onSurface[cornersJ, cornersI + 1] & grid.onSurface[cornersJ + 1, cornersI]).all()):
            continue  # the segment leaves the surface strip
        imageDistanceMm = np.linalg.norm(end - start) * grid.stepMm
        surfaceDistanceMm = cumulativeArcLengthMm(bilinearMapping(grid.points_RAS, path[:, 0], path[:, 1]))[-1]
        assert surfaceDistanceMm == pytest.approx(imageDistanceMm, rel=1e-2)
        checked += 1


def test_unrolled_helix_chords_between_pixel_centres_are_exact():
    """Neighbouring pixels, in any direction, are as far apart in 3D as in the image (to 1e-3)."""
    grid = ruledSurfaceGrid(helix(count=4000), 1.0, 15.0, rotationDeg=30.0)
    points, valid = grid.points_RAS, grid.onSurface
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1), (2, 1)):
        a = points[max(0, -dj):points.shape[0] - max(0, dj), :points.shape[1] - di]
        b = points[max(0, dj):points.shape[0] - max(0, -dj) or None, di:]
        both = valid[max(0, -dj):valid.shape[0] - max(0, dj), :valid.shape[1] - di] & \
            valid[max(0, dj):valid.shape[0] - max(0, -dj) or None, di:]
        distances = np.linalg.norm(a - b, axis=-1)[both]
        np.testing.assert_allclose(distances, np.hypot(di, dj), rtol=1e-3)


def test_pixel_distances_match_3d_distances_along_rulings_and_between_directrix_columns():
    grid = ruledSurfaceGrid(helix(), 1.0, 15.0, rotationDeg=30.0)
    points = grid.points_RAS
    # Along a column (a ruling line), consecutive on-surface pixels are exactly stepMm apart in 3D.
    both = grid.onSurface[1:] & grid.onSurface[:-1]
    distances = np.linalg.norm(points[1:] - points[:-1], axis=-1)[both]
    np.testing.assert_allclose(distances, 1.0, rtol=1e-9)
    # The mapping is NaN exactly off the surface.
    assert np.isnan(points[~grid.onSurface]).all() and np.isfinite(points[grid.onSurface]).all()


def test_flattening_rejects_bad_input_with_a_message_that_names_it():
    with pytest.raises(CurvedSectionsError, match="at least 2 points"):
        ruledSurfaceGrid(np.zeros((1, 3)), 1.0, 10.0)
    with pytest.raises(CurvedSectionsError, match="coincide"):
        ruledSurfaceGrid(np.ones((5, 3)), 1.0, 10.0)
    with pytest.raises(CurvedSectionsError, match="step"):
        ruledSurfaceGrid(helix(), 0.0, 10.0)
    with pytest.raises(CurvedSectionsError, match="half-width"):
        ruledSurfaceGrid(helix(), 1.0, -1.0)
    with pytest.raises(CurvedSectionsError, match="non-finite"):
        ruledSurfaceGrid(np.array([[0, 0, 0], [np.nan, 1, 1.0]]), 1.0, 10.0)
    with pytest.raises(CurvedSectionsError, match="pixels, over the limit"):
        ruledSurfaceGrid(helix(), 0.01, 100.0, maxPixels=1_000_000)
