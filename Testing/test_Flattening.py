"""User-driven flattening of Coons surfaces, against known geometry (pure numpy)."""

import numpy as np
import pytest

from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Distortion import distortionMaps, distortionSummary
from CurvedSectionsLib.geometry.flattening.Flatten import (
    distanceToReferenceMm, flattenSurface, gridOverlay, GRID_LINE_LABEL, REFERENCE_CURVE_LABEL,
)
from CurvedSectionsLib.geometry.flattening.PlaneCuts import transversalCuts
from reference.flatteningReference import gridOverlayReference

RADIUS_MM = 40.0


def arc(radius, angles, height):
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full_like(angles, height)])


@pytest.fixture(scope="module")
def a_half_cylinder():
    """Circular arcs on one cylinder: a developable Coons surface (a half cylinder, 70 mm high)."""
    angles = np.linspace(0, np.pi, 600)
    return CoonsSurface([arc(RADIUS_MM, angles, z) for z in (0.0, 30.0, 70.0)])


@pytest.fixture(scope="module")
def a_flattened_half_cylinder(a_half_cylinder):
    return flattenSurface(a_half_cylinder, u0=0.5, stepMm=1.0)


@pytest.fixture(scope="module")
def a_sphere_cap():
    """Meridian-like arcs on a sphere of radius 50: doubly curved, not developable."""
    radius = 50.0
    curves = []
    for latitude in np.deg2rad([-25, -8, 8, 25]):
        longitude = np.linspace(np.deg2rad(-40), np.deg2rad(40), 200)
        curves.append(np.column_stack([radius * np.cos(latitude) * np.cos(longitude),
                                       radius * np.cos(latitude) * np.sin(longitude),
                                       np.full_like(longitude, radius * np.sin(latitude))]))
    return CoonsSurface(curves)


def lineDirections2D(flattened):
    """Unit directions of every flattened transversal line, from its own points."""
    directions = []
    for j in range(len(flattened.lineX)):
        valid = np.isfinite(flattened.lineY[j])
        first, last = np.flatnonzero(valid)[[0, -1]]
        vector = np.array([0.0, flattened.lineY[j, last] - flattened.lineY[j, first]])
        directions.append(vector / np.linalg.norm(vector))
    return np.array(directions)


def test_distances_along_every_flattened_line_and_along_the_reference_curve_equal_the_3d_distances(
        a_flattened_half_cylinder):
    flattened = a_flattened_half_cylinder
    distances3d = np.linalg.norm(np.diff(flattened.cut_RAS, axis=1), axis=-1)
    distances2d = np.abs(np.diff(flattened.lineY, axis=1))
    valid = np.isfinite(distances3d)
    assert valid.sum() > 10000
    np.testing.assert_allclose(distances2d[valid], distances3d[valid], rtol=1e-6)
    reference3d = np.linalg.norm(np.diff(flattened.reference.points_RAS, axis=0), axis=1)
    reference2d = np.linalg.norm(np.diff(flattened.reference2D, axis=0), axis=1)
    np.testing.assert_allclose(reference2d, reference3d, rtol=1e-6)


def test_cut_points_lie_on_their_planes(a_flattened_half_cylinder):
    flattened = a_flattened_half_cylinder
    heights = flattened.cut_RAS @ flattened.planeNormal_RAS
    levels = flattened.lines.points_RAS @ flattened.planeNormal_RAS
    offsets = heights - levels[:, None]
    np.testing.assert_allclose(offsets[np.isfinite(offsets)], 0.0, atol=1e-8)


def test_each_image_column_is_the_line_of_its_own_plane_through_c_u0(a_sphere_cap):
    """Column c's plane passes through the point of C_u0 at the place of x = originX + c * step along C'_u0:
    the same fraction of the way from M_j to M_j+1 in 3D as in the plane, so that the arc length along C_u0
    to it equals the length along C'_u0 to x."""
    flattened = flattenSurface(a_sphere_cap, u0=0.3, stepMm=1.0)
    lines, reference, normal = flattened.lines, flattened.reference, flattened.planeNormal_RAS
    columns = flattened.shape[1]
    assert len(lines.t) == columns == len(flattened.lineX) == len(flattened.cut_RAS)
    np.testing.assert_array_equal(flattened.lineX, flattened.originXMm + np.arange(columns) * flattened.stepMm)
    np.testing.assert_array_equal(lines.points2D[:, 0], flattened.lineX)
    np.testing.assert_allclose(lines.points2D[:, 1], np.interp(flattened.lineX, flattened.reference2D[:, 0],
                                                               flattened.reference2D[:, 1]), atol=1e-9)
    np.testing.assert_allclose(lines.points_RAS, a_sphere_cap.evaluate(0.3, lines.t), atol=1e-9)
    np.testing.assert_array_equal(lines.points_RAS[0], reference.points_RAS[0])
    j = np.clip(np.searchsorted(reference.t, lines.t, side="right") - 1, 0, len(reference.t) - 2)
    levels = reference.points_RAS @ normal
    fraction = (lines.points_RAS @ normal - levels[j]) / (levels[j + 1] - levels[j])
    assert np.all((fraction >= -1e-9) & (fraction <= 1 + 1e-9))
    chords = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(reference.points_RAS, axis=0), axis=1))))
    along3D = chords[j] + np.linalg.norm(lines.points_RAS - reference.points_RAS[j], axis=1)
    chords2D = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(flattened.reference2D, axis=0), axis=1))))
    along2D = chords2D[j] + np.linalg.norm(lines.points2D - flattened.reference2D[j], axis=1)
    assert along3D[-1] > 40.0
    np.testing.assert_allclose(along2D, along3D, atol=1e-4)
    # the cut points of the reference column are the line origins, and its pixels lie on C'_u0's y
    np.testing.assert_array_equal(flattened.cut_RAS[:, flattened.referenceColumn], lines.points_RAS)
    np.testing.assert_allclose(flattened.lineY[:, flattened.referenceColumn], lines.points2D[:, 1], atol=1e-9)


def test_turning_angles_and_the_cross_angle_at_m0_are_kept(a_sphere_cap):
    flattened = flattenSurface(a_sphere_cap, u0=0.3, stepMm=1.0)
    points, normals = flattened.reference.points_RAS, flattened.reference.normals_RAS
    before, after = points[1:-1] - points[:-2], points[2:] - points[1:-1]
    n = normals[1:-1]
    before -= np.sum(before * n, axis=1, keepdims=True) * n
    after -= np.sum(after * n, axis=1, keepdims=True) * n
    angles3d = np.arctan2(np.sum(n * np.cross(before, after), axis=1), np.sum(before * after, axis=1))
    segments = np.diff(flattened.reference2D, axis=0)
    headings = np.arctan2(segments[:, 1], segments[:, 0])
    angles2d = np.angle(np.exp(1j * np.diff(headings)))
    assert np.abs(angles3d).max() > 1e-3  # the reference curve does turn on the sphere
    np.testing.assert_allclose(angles2d, angles3d, atol=1e-6)
    # At M_0: the angle from C_u0 to C_h,0 (toward increasing u) in 3D and in the plane.
    # C_h,0 leaves M_0 toward increasing u in the plane and in the tangent plane: along n x N.
    column = flattened.referenceColumn
    towardU = np.cross(flattened.planeNormal_RAS, normals[0])
    if towardU @ (flattened.cut_RAS[0, column + 1] - flattened.cut_RAS[0, column]) < 0:
        towardU = -towardU
    first = points[1] - points[0]
    normal = normals[0]
    first3d, toward3d = first - (first @ normal) * normal, towardU - (towardU @ normal) * normal
    angle3d = np.arctan2(normal @ np.cross(first3d, toward3d), first3d @ toward3d)
    lineDirection = np.array([0.0, 1.0 if flattened.rowsAlongIncreasingU else -1.0])
    firstSegment = segments[0]
    angle2d = np.arctan2(firstSegment[0] * lineDirection[1] - firstSegment[1] * lineDirection[0],
                         firstSegment @ lineDirection)
    assert angle2d == pytest.approx(angle3d, abs=1e-9)


def test_all_flattened_lines_are_parallel_and_pass_through_their_reference_points(a_sphere_cap):
    flattened = flattenSurface(a_sphere_cap, u0=0.5, stepMm=1.0)
    directions = lineDirections2D(flattened)
    angles = np.arctan2(directions[:, 0], np.abs(directions[:, 1]))
    assert np.abs(angles).max() < 1e-9
    column = flattened.referenceColumn
    np.testing.assert_allclose(flattened.lineX, flattened.lines.points2D[:, 0], atol=1e-12)
    np.testing.assert_allclose(flattened.lineY[:, column], flattened.lines.points2D[:, 1], atol=1e-9)


def test_a_developable_cylinder_flattens_isometrically_with_distortion_one(a_flattened_half_cylinder):
    flattened = a_flattened_half_cylinder
    rows, columns = flattened.shape
    assert rows == pytest.approx(np.pi * RADIUS_MM, abs=2) and columns == 71
    mapping, covered = flattened.mapping_RAS, flattened.covered
    rng = np.random.default_rng(4)
    pairs = 0
    for _ in range(400):
        (j1, i1), (j2, i2) = rng.integers([0, 0], [rows, columns], size=(2, 2))
        if not (covered[j1, i1] and covered[j2, i2]) or (j1, i1) == (j2, i2):
            continue
        imageDistance = np.hypot(j2 - j1, i2 - i1)
        # On the cylinder, the surface distance is the unrolled one: arc along the section, height along z.
        a, b = mapping[j1, i1], mapping[j2, i2]
        arcMm = RADIUS_MM * abs(np.arctan2(a[1], a[0]) - np.arctan2(b[1], b[0]))
        assert np.hypot(arcMm, a[2] - b[2]) == pytest.approx(imageDistance, rel=5e-3)
        pairs += 1
    assert pairs > 300
    maps = distortionMaps(mapping, covered, flattened.stepMm)
    finite = np.isfinite(maps)
    assert finite.any(axis=-1).sum() >= covered.sum() * 0.95
    np.testing.assert_allclose(maps[finite], 1.0, atol=1e-3)


def test_lengths_match_the_continuous_arc_length_of_the_surface_to_1e_5(a_flattened_half_cylinder):
    flattened = a_flattened_half_cylinder
    # A full transversal line is half a circle of radius 40; the reference curve is 70 mm high.
    lengths = np.nanmax(flattened.lineY, axis=1) - np.nanmin(flattened.lineY, axis=1)
    full = lengths[np.all(np.isfinite(flattened.lineY), axis=1)]
    assert len(full) == flattened.shape[1] == 71
    np.testing.assert_allclose(full, np.pi * RADIUS_MM, rtol=1e-5)
    referenceLength = np.linalg.norm(np.diff(flattened.reference2D, axis=0), axis=1).sum()
    assert referenceLength == pytest.approx(70.0 - 70.0 % flattened.stepMm * 0.25, rel=1e-5)


def test_a_sphere_cap_is_distorted_away_from_the_reference_curve_and_not_on_it(a_sphere_cap):
    flattened = flattenSurface(a_sphere_cap, u0=0.5, stepMm=0.5)
    maps = distortionMaps(flattened.mapping_RAS, flattened.covered, flattened.stepMm)
    distance = distanceToReferenceMm(flattened)
    angular = maps[..., 1]
    onCurve = np.isfinite(angular) & (distance < 0.3)  # the pixels the reference curve passes through
    far = np.isfinite(angular) & (distance > 20.0)
    assert onCurve.sum() >= flattened.shape[1] * 0.5
    np.testing.assert_allclose(maps[onCurve], 1.0, atol=1e-3)
    assert np.nanmean(angular[far]) > 1.05
    summary = distortionSummary(maps, distance, bandMm=5.0)
    for name in ("areaRatio", "angularDistortion"):
        assert summary[name]["band"]["max"] < summary[name]["overall"]["max"]
    assert summary["angularDistortion"]["band"]["mean"] < summary["angularDistortion"]["overall"]["mean"]


def test_a_plane_cutting_an_iso_curve_twice_keeps_the_cut_nearest_the_previous_transversal_curve():
    # Curve ends rise and fall along u = 1 (z = 0, 25, 12, 35): planes z = const cut that side up to 3 times;
    # along u = 0 they rise steadily, so the reference curve u0 = 0 is cut once by each plane.
    x = np.linspace(0, 40, 41)
    curves = []
    for lowZ, highZ, y in ((0, 0, 0), (10, 25, 10), (20, 12, 20), (30, 35, 30)):
        curves.append(np.column_stack([x, np.full_like(x, y), lowZ + (highZ - lowZ) * x / 40]))
    surface = CoonsSurface(curves)
    flattened = flattenSurface(surface, u0=0.0, normal_RAS=[0, 0, 1], stepMm=1.0)
    cuts = transversalCuts(surface, flattened.reference, flattened.planeNormal_RAS, flattened.u,
                           flattened.referenceColumn, 0.05)
    lastColumn = len(flattened.u) - 1
    tDense = np.linspace(0, surface.knotsMm[-1], 20001)
    heights = surface.evaluate(1.0, tDense)[:, 2]
    multiple = 0
    for j in range(1, len(cuts)):
        level = flattened.reference.points_RAS[j, 2]
        crossings = np.flatnonzero(np.diff(np.sign(heights - level)) != 0)
        if len(crossings) < 2 or not np.isfinite(cuts[j, lastColumn]) or not np.isfinite(cuts[j - 1, lastColumn]):
            continue
        candidates = surface.evaluate(1.0, tDense[crossings])
        previous = surface.evaluate(1.0, cuts[j - 1, lastColumn])
        chosen = surface.evaluate(1.0, cuts[j, lastColumn])
        nearest = candidates[np.argmin(np.linalg.norm(candidates - previous, axis=1))]
        assert np.linalg.norm(chosen - nearest) < 0.5
        multiple += 1
    assert multiple > 5


def test_grid_overlay_marks_lines_every_10_mm_and_the_reference_curve(a_flattened_half_cylinder):
    flattened = a_flattened_half_cylinder
    labels = gridOverlay(flattened, spacingMm=10.0)
    lineColumns = np.flatnonzero((labels == GRID_LINE_LABEL).sum(axis=0) > flattened.shape[0] // 2)
    np.testing.assert_array_equal(lineColumns, np.arange(0, 71, 10))
    assert (labels == REFERENCE_CURVE_LABEL).sum(axis=0).min() >= 1  # the reference crosses every column


GRID_SPACINGS_MM = (10.0, 3.7, 1.0, 0.35)


@pytest.mark.parametrize("seed, folded, u0, stepMm", [(0, False, 0.5, 0.8), (1, False, 0.2, 0.5), (2, False, 0.9, 1.0),
                                                      (3, False, 0.0, 0.7), (4, False, 1.0, 0.6),
                                                      (0, True, 0.35, 0.8), (1, True, 0.65, 0.5), (2, True, 0.0, 0.9)])
def test_grid_overlay_gives_the_labels_of_the_mark_by_mark_version(seed, folded, u0, stepMm):
    """Random surfaces (folded: lines that end early), several u0, steps and grid spacings."""
    from flatteningCases import randomSurface
    try:
        flattened = flattenSurface(randomSurface(seed, folded, mirrored=seed % 2 == 1), u0=u0,
                                   normal_RAS=[0.0, 0.0, 1.0] if folded else None, stepMm=stepMm)
    except CurvedSectionsError as error:
        pytest.skip(f"refused: {error}")
    for spacingMm in GRID_SPACINGS_MM:
        np.testing.assert_array_equal(gridOverlay(flattened, spacingMm), gridOverlayReference(flattened, spacingMm),
                                      err_msg=f"spacing {spacingMm}")


@pytest.mark.parametrize("surfaceName", ["a_half_cylinder", "a_sphere_cap"])
def test_grid_overlay_gives_the_mark_by_mark_labels_with_repeated_and_shifted_reference_points(request, surfaceName):
    """Ties between M_j at the same distance from a mark (repeated points), marks on M_j exactly, columns that
    go out of the image (x shifted), lines cut short."""
    import dataclasses
    flattened = flattenSurface(request.getfixturevalue(surfaceName), u0=0.4, stepMm=0.5)
    points = flattened.reference.points_RAS.copy()
    points[5::7] = points[4::7][:len(points[5::7])]  # a repeated M_j every 7
    repeated = dataclasses.replace(flattened, reference=dataclasses.replace(flattened.reference, points_RAS=points))
    lineY = flattened.lineY.copy()
    lineY[::3, :flattened.referenceColumn // 2] = np.nan
    lineY[1::4, -flattened.referenceColumn // 3:] = np.nan
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
    variants = [repeated, dataclasses.replace(repeated, originXMm=flattened.originXMm + 7.3),
                dataclasses.replace(repeated, originXMm=flattened.originXMm - 5.1, lineY=lineY),
                dataclasses.replace(flattened, lineY=lineY, originYMm=flattened.originYMm + 2.2)]
    for number, variant in enumerate(variants):
        for spacingMm in GRID_SPACINGS_MM + (float(arc[12]), float(arc[5] + arc[6]) / 2, float(arc[-1]) / 3):
            np.testing.assert_array_equal(gridOverlay(variant, spacingMm), gridOverlayReference(variant, spacingMm),
                                          err_msg=f"variant {number}, spacing {spacingMm}")


@pytest.mark.parametrize("surfaceName", ["a_half_cylinder", "a_sphere_cap"])
def test_one_sample_a_pixel_along_the_lines_keeps_the_invariants_within_a_hundredth_of_a_pixel(request, surfaceName):
    """The preview's sampling: the same image geometry, the invariants of the lines, and pixels within 1e-2 of a
    pixel of those at 4 samples a pixel on these smooth surfaces."""
    from sectionKinds import assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve

    surface = request.getfixturevalue(surfaceName)
    full = flattenSurface(surface, u0=0.4, stepMm=1.0)
    preview = flattenSurface(surface, u0=0.4, stepMm=1.0, lineSamplesPerPixel=1)
    assert preview.cut_RAS.shape[1] < full.cut_RAS.shape[1] / 3.5  # a quarter of the iso-curves
    assert preview.shape == full.shape and (preview.originXMm, preview.originYMm) == (full.originXMm, full.originYMm)
    assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve(preview, 1e-6)
    both = preview.covered & full.covered
    assert both.sum() >= 0.99 * full.covered.sum()
    offsets = np.linalg.norm(preview.mapping_RAS[both] - full.mapping_RAS[both], axis=-1)
    assert 0 < offsets.max() < 1e-2 * full.stepMm


@pytest.mark.parametrize("arguments, message", [
    ({"normal_RAS": [0, 0, 0]}, "zero length"),
    ({"u0": 1.5}, "must lie in \\[0, 1\\]"),
    ({"u0": -0.1}, "must lie in \\[0, 1\\]"),
    ({"normal_RAS": [0, 1, 0]}, "do not cut the surface across"),
    ({"normal_RAS": [np.sin(np.deg2rad(85)), 0, np.cos(np.deg2rad(85))]}, "close to tangent to the reference curve"),
    ({"samplesPerPixel": 0}, "samplesPerPixel must be a whole number >= 1"),
    ({"lineSamplesPerPixel": 2.5}, "lineSamplesPerPixel must be a whole number >= 1"),
])
def test_bad_flattening_requests_are_refused_with_a_message_that_says_where(a_half_cylinder, arguments, message):
    with pytest.raises(CurvedSectionsError, match=message):
        flattenSurface(a_half_cylinder, **{"u0": 0.5, "stepMm": 1.0, **arguments})


def test_a_plane_normal_parallel_to_a_flat_surface_everywhere_is_refused():
    x = np.linspace(0, 30, 31)
    flat = CoonsSurface([np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]),
                         np.column_stack([x, np.full_like(x, 20.0), np.zeros_like(x)])])
    with pytest.raises(CurvedSectionsError, match="do not cut the surface across"):
        flattenSurface(flat, normal_RAS=[0, 0, 1])
