"""Coons surfaces against known geometry (pure numpy, no MRML)."""

import numpy as np
import pytest

from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface, NaturalCubicSpline, foldWarnings, gridAreaMm2
from CurvedSectionsLib.Errors import CurvedSectionsError


def arc(center, radius, angles, height):
    return np.column_stack([center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles),
                            np.full_like(angles, height)])


def wavyCurves(count=4):
    """Curves at increasing heights, different shapes and sample counts."""
    curves = []
    for k in range(count):
        x = np.linspace(-30, 30, 40 + 7 * k)
        curves.append(np.column_stack([x, 8 * np.sin(x / 12 + k) + 3 * k, np.full_like(x, 25.0 * k + 2 * k * k)]))
    return curves


def test_natural_cubic_spline_interpolates_is_c2_and_has_zero_curvature_at_its_ends():
    knots = np.array([0.0, 1.0, 3.0, 3.5, 6.0])
    values = np.random.default_rng(0).normal(size=(5, 3))
    spline = NaturalCubicSpline(knots, values)
    np.testing.assert_allclose(spline(knots), values, atol=1e-12)
    for index in range(1, 4):
        left = spline(knots[index], 1, interval=index - 1)
        right = spline(knots[index], 1, interval=index)
        np.testing.assert_allclose(left, right, atol=1e-10)
    epsilon = 1e-4
    secondAtStart = (spline(2 * epsilon) - 2 * spline(epsilon) + spline(0.0)) / epsilon**2
    np.testing.assert_allclose(secondAtStart, 0.0, atol=1e-3)


def test_surface_passes_through_every_boundary_curve_and_the_sides_through_all_curve_ends():
    curves = wavyCurves()
    surface = CoonsSurface(curves)
    grid = surface.sampleGrid(1.0)
    for k, curve in enumerate(surface.curves):
        row = grid.points_RAS[grid.curveRows[k]]
        np.testing.assert_allclose(row, curve(grid.u), atol=1e-6)
        # The u-samples of the input polyline itself lie on row v = k (to the grid's linear interpolation).
        inputPoints = curves[k]
        uOfInput = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(inputPoints, axis=0), axis=1))))
        uOfInput /= uOfInput[-1]
        np.testing.assert_allclose(surface.evaluate(uOfInput, surface.knotsMm[k]), inputPoints, atol=1e-6)
    np.testing.assert_allclose(surface.side0(surface.knotsMm), [c[0] for c in curves], atol=1e-9)
    np.testing.assert_allclose(surface.side1(surface.knotsMm), [c[-1] for c in curves], atol=1e-9)


def test_four_straight_coplanar_boundaries_give_that_plane_exactly():
    corners = np.array([[0, 0, 0], [40, 0, 0], [0, 30, 0], [40, 30, 0]], float)
    rotation, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))
    corners = corners @ rotation.T + [5, -3, 12]
    bottom = np.linspace(corners[0], corners[1], 11)
    top = np.linspace(corners[2], corners[3], 7)
    grid = CoonsSurface([bottom, top]).sampleGrid(1.0)
    normal = rotation[:, 2]
    np.testing.assert_allclose((grid.points_RAS - corners[0]) @ normal, 0.0, atol=1e-9)
    # And it is the bilinear rectangle: the point at (u, v) is the affine combination of the corners.
    u, s = np.meshgrid(grid.u, grid.v, indexing="xy")
    expected = ((1 - u) * (1 - s))[..., None] * corners[0] + (u * (1 - s))[..., None] * corners[1] + \
        ((1 - u) * s)[..., None] * corners[2] + (u * s)[..., None] * corners[3]
    np.testing.assert_allclose(grid.points_RAS, expected, atol=1e-9)
    assert gridAreaMm2(grid.points_RAS) == pytest.approx(40 * 30, rel=1e-9)


def saddle(x, y):
    return np.stack(np.broadcast_arrays(x, y, x * y / 20.0), axis=-1)


def test_edges_of_a_hyperbolic_paraboloid_give_the_hyperbolic_paraboloid_with_linear_blending():
    xs = np.linspace(-20, 20, 9)
    grid = CoonsSurface([saddle(xs, -15.0), saddle(xs, 15.0)], blending="linear").sampleGrid(0.5)
    points = grid.points_RAS
    np.testing.assert_allclose(points[..., 2], points[..., 0] * points[..., 1] / 20.0, atol=1e-9)
    np.testing.assert_allclose(points[0, :, 0], np.linspace(-20, 20, points.shape[1]), atol=1e-9)


def test_hermite_blended_patch_on_saddle_edges_follows_its_closed_form():
    """With the paper's cubic blending, z/15 = a G(b) + b G(a) - G(a) G(b), G(c) = (3c - c^3) / 2,
    for a = x / 20 and b = y / 15: the saddle on its edges and midlines, flatter in between."""
    xs = np.linspace(-20, 20, 9)
    points = CoonsSurface([saddle(xs, -15.0), saddle(xs, 15.0)]).sampleGrid(0.5).points_RAS
    a, b = points[..., 0] / 20.0, points[..., 1] / 15.0
    def G(c):
        return (3 * c - c**3) / 2
    np.testing.assert_allclose(points[..., 2], 15 * (a * G(b) + b * G(a) - G(a) * G(b)), atol=1e-9)
    assert np.abs(points[..., 2] - points[..., 0] * points[..., 1] / 20.0).max() > 0.5


def test_neighbouring_patches_join_with_c1_continuity_along_their_shared_curve():
    surface = CoonsSurface(wavyCurves(5))
    u = np.linspace(0, 1, 41)
    for k in range(1, surface.curveCount - 1):
        t = surface.knotsMm[k]
        below = surface.derivativeT(u, t, patch=k - 1)
        above = surface.derivativeT(u, t, patch=k)
        scale = np.linalg.norm(below, axis=-1, keepdims=True)
        np.testing.assert_allclose(below / scale, above / scale, atol=1e-6)
        # The analytic derivative matches one-sided finite differences of the surface itself.
        h = 1e-4
        forward = (-3 * surface.evaluate(u, t, patch=k) + 4 * surface.evaluate(u, t + h, patch=k)
                   - surface.evaluate(u, t + 2 * h, patch=k)) / (2 * h)
        backward = (3 * surface.evaluate(u, t, patch=k - 1) - 4 * surface.evaluate(u, t - h, patch=k - 1)
                    + surface.evaluate(u, t - 2 * h, patch=k - 1)) / (2 * h)
        np.testing.assert_allclose(forward / scale, backward / scale, atol=1e-6)
        np.testing.assert_allclose(forward / scale, above / scale, atol=1e-6)


def test_reversed_input_curves_give_the_same_surface_as_correctly_oriented_ones():
    curves = wavyCurves()
    flipped = [curve[::-1] if k % 2 else curve for k, curve in enumerate(curves)]
    surface, flippedSurface = CoonsSurface(curves), CoonsSurface(flipped)
    assert flippedSurface.reversedFlags == [False, True, False, True]
    np.testing.assert_allclose(flippedSurface.sampleGrid(1.0).points_RAS, surface.sampleGrid(1.0).points_RAS,
                               atol=1e-9)
    # Without orientation, the flipped input makes a twisted (different) surface.
    unoriented = CoonsSurface(flipped, orient=False)
    assert unoriented.reversedFlags == [False] * 4
    twisted, straight = unoriented.sampleGrid(1.0).points_RAS, surface.sampleGrid(1.0).points_RAS
    assert twisted.shape != straight.shape or not np.allclose(twisted, straight)


def test_grid_spacing_follows_the_step_on_the_surface():
    surface = CoonsSurface([arc((0, 0), 40, np.linspace(0, np.pi, 200), z) for z in (0, 30, 70)])
    grid = surface.sampleGrid(2.0)
    along = np.linalg.norm(np.diff(grid.points_RAS, axis=1), axis=-1)
    across = np.linalg.norm(np.diff(grid.points_RAS, axis=0), axis=-1)
    assert along.max() <= 2.0 + 1e-9 and across.max() <= 2.0 + 1e-9
    assert along.max() > 1.9 and across.max() > 1.7
    # A half-cylinder of radius 40 and height 70.
    assert gridAreaMm2(grid.points_RAS) == pytest.approx(np.pi * 40 * 70, rel=2e-3)


def test_crossing_curves_are_reported_as_a_folded_surface_not_an_error():
    x = np.linspace(-20, 20, 30)
    first = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    second = np.column_stack([x, np.zeros_like(x), x])  # crosses the first at x = 0
    surface = CoonsSurface([first, second])
    warnings = foldWarnings(surface, surface.sampleGrid(1.0))
    assert warnings and "cross or touch" in warnings[0]
    assert not foldWarnings(CoonsSurface(wavyCurves()), CoonsSurface(wavyCurves()).sampleGrid(1.0))


def test_a_band_bending_round_three_quarters_of_a_circle_is_not_reported_as_folded():
    # Like an aorta's arch and descending part: its normals face every way round, turning gradually.
    angles = np.linspace(0.0, 1.5 * np.pi, 60)
    curves = [arc((0.0, 0.0), 30.0, angles, height) for height in (-10.0, 0.0, 10.0)]
    surface = CoonsSurface(curves)
    assert foldWarnings(surface, surface.sampleGrid(1.0)) == []


def test_a_patch_twisted_through_itself_is_reported_as_folded_though_its_curves_stay_apart():
    # The second curve drawn backwards and kept so: every iso-curve across passes through (20, 0, 5).
    x = np.linspace(0.0, 40.0, 30)
    first = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    second = np.column_stack([x[::-1], np.zeros_like(x), np.full_like(x, 10.0)])
    surface = CoonsSurface([first, second], ["first", "second"], orient=False)
    assert surface.minimumGapsMm[0] == pytest.approx(10.0)  # 10 mm apart at x = 20, no closer
    warnings = foldWarnings(surface, surface.sampleGrid(1.0))
    assert len(warnings) == 1 and "the patch between first and second folds over itself" in warnings[0]


def test_bad_boundary_curves_are_refused_with_the_curve_named():
    good = wavyCurves(2)
    with pytest.raises(CurvedSectionsError, match="at least 2 boundary curves"):
        CoonsSurface(good[:1])
    with pytest.raises(CurvedSectionsError, match="lower: needs at least 2 points"):
        CoonsSurface([good[0][:1], good[1]], ["lower", "upper"])
    with pytest.raises(CurvedSectionsError, match="upper: all points coincide"):
        CoonsSurface([good[0], np.ones((4, 3))], ["lower", "upper"])
    with pytest.raises(CurvedSectionsError, match="lower and upper coincide"):
        CoonsSurface([good[0], good[0]], ["lower", "upper"])


def _assertSameSurface(surface, reference):
    """Bit for bit: the curves, their orientation, the knots, the side splines and a mesh grid."""
    assert surface.reversedFlags == reference.reversedFlags
    for curve, referenceCurve in zip(surface.curves, reference.curves):
        assert curve.name == referenceCurve.name and curve.lengthMm == referenceCurve.lengthMm
        assert np.array_equal(curve.points, referenceCurve.points)
        assert np.array_equal(curve.normalizedArcLength, referenceCurve.normalizedArcLength)
    assert np.array_equal(surface.knotsMm, reference.knotsMm)
    assert np.array_equal(surface.minimumGapsMm, reference.minimumGapsMm)
    for side, referenceSide in ((surface.side0, reference.side0), (surface.side1, reference.side1)):
        assert np.array_equal(side.secondDerivatives, referenceSide.secondDerivatives)
    assert surface.gridLayout(0.7) == reference.gridLayout(0.7)
    assert np.array_equal(surface.sampleGrid(1.3).points_RAS, reference.sampleGrid(1.3).points_RAS)


def test_a_curve_cache_gives_the_same_surfaces_while_one_curve_is_dragged_and_reuses_the_others():
    from CurvedSectionsLib.geometry.CoonsSurface import BoundaryCurveCache

    curves = wavyCurves(5)
    curves[1], curves[3] = curves[1][::-1].copy(), curves[3][::-1].copy()  # drawn the other way round: reversed
    names = [f"c{index}" for index in range(5)]
    cache = BoundaryCurveCache()
    previous = None
    for step in range(6):
        dragged = [curve.copy() for curve in curves]
        dragged[step % 5][len(dragged[step % 5]) // 2] += [0.0, 0.3, -0.2 * (step + 1)]  # one point moved
        copies = [curve.copy() for curve in dragged]
        surface = CoonsSurface(dragged, names, curveCache=cache)
        _assertSameSurface(surface, CoonsSurface(copies, names))
        assert all(np.array_equal(curve, copy) for curve, copy in zip(dragged, copies))  # inputs unchanged
        assert surface.reversedFlags == [False, True, False, True, False]
        if previous is not None:  # the same curve objects (and reversals) where the points did not change
            changed = {step % 5, (step - 1) % 5}
            for index in range(5):
                assert (surface.curves[index] is previous.curves[index]) == (index not in changed)
        previous = surface
        for curve in dragged:  # the cache keeps copies: a caller changing its arrays afterwards changes nothing
            curve += 100.0
        again = CoonsSurface(copies, names, curveCache=cache)
        assert all(curve is cached for curve, cached in zip(again.curves, surface.curves))
        _assertSameSurface(again, CoonsSurface(copies, names))
    unoriented = CoonsSurface(curves, names, orient=False, curveCache=cache)
    _assertSameSurface(unoriented, CoonsSurface(curves, names, orient=False))


def test_a_curve_cache_refuses_bad_curves_as_the_surface_does_and_keeps_a_bounded_number():
    from CurvedSectionsLib.geometry.CoonsSurface import BoundaryCurveCache

    good = wavyCurves(2)
    cache = BoundaryCurveCache()
    with pytest.raises(CurvedSectionsError, match="lower: needs at least 2 points"):
        CoonsSurface([good[0][:1], good[1]], ["lower", "upper"], curveCache=cache)
    with pytest.raises(CurvedSectionsError, match="upper: all points coincide"):
        CoonsSurface([good[0], np.ones((4, 3))], ["lower", "upper"], curveCache=cache)
    with pytest.raises(CurvedSectionsError, match="upper: has non-finite"):
        CoonsSurface([good[0], np.full((4, 3), np.nan)], ["lower", "upper"], curveCache=cache)
    with pytest.raises(CurvedSectionsError, match="lower and upper coincide"):
        CoonsSurface([good[0], good[0]], ["lower", "upper"], curveCache=cache)
    # the same points under another name are another curve (the name is in the messages)
    surface = CoonsSurface([good[0], good[1]], ["first", "second"], curveCache=cache)
    assert [curve.name for curve in surface.curves] == ["first", "second"]
    for offset in range(3 * BoundaryCurveCache.MINIMUM_SIZE):
        CoonsSurface([good[0] + offset, good[1] + offset], curveCache=cache)
    assert len(cache) == BoundaryCurveCache.MINIMUM_SIZE


def measuredRowsPerPatch(surface, stepMm):
    """Each patch's rows measured on its own: its widest extent across (the largest distance between its curves at
    MEASURE_SAMPLES values of u, or the length of a side as 64 chords) over stepMm."""
    u = np.linspace(0.0, 1.0, CoonsSurface.MEASURE_SAMPLES)
    rows = []
    for k in range(surface.curveCount - 1):
        t = np.linspace(surface.knotsMm[k], surface.knotsMm[k + 1], 64)
        widest = max(np.linalg.norm(surface.curves[k + 1](u) - surface.curves[k](u), axis=-1).max(),
                     *(np.linalg.norm(np.diff(side(t), axis=0), axis=-1).sum() for side in (surface.side0,
                                                                                          surface.side1)))
        rows.append(max(1, int(np.ceil(widest / stepMm))))
    return rows


def test_rows_per_patch_are_each_patchs_widest_extent_and_joined_side_splines_are_each_side():
    rng = np.random.default_rng(11)
    for trial in range(60):
        count = int(rng.integers(2, 8))
        base = np.cumsum(rng.normal(size=(int(rng.integers(3, 40)), 3)) * rng.uniform(0.1, 30), axis=0)
        curves = [base + rng.normal(size=3) * 40 * (k + 1) + rng.normal(size=base.shape) * rng.uniform(0, 5)
                  for k in range(count)]
        surface = CoonsSurface(curves)
        for stepMm in (0.1, 0.37, 1.0, 4.0):
            assert surface.gridLayout(stepMm)[1] == measuredRowsPerPatch(surface, stepMm)
        t = np.concatenate([rng.uniform(0.0, surface.knotsMm[-1], 50), surface.knotsMm])
        joined = NaturalCubicSpline.joined((surface.side0, surface.side1))
        for derivative in (0, 1):
            values = joined(t, derivative)
            assert np.array_equal(values[:, :3], surface.side0(t, derivative))
            assert np.array_equal(values[:, 3:], surface.side1(t, derivative))
    with pytest.raises(ValueError, match="same knots"):
        NaturalCubicSpline.joined((NaturalCubicSpline([0.0, 1.0], np.zeros((2, 3))),
                                   NaturalCubicSpline([0.0, 2.0], np.zeros((2, 3)))))


def test_splines_made_together_are_those_made_one_by_one_bit_for_bit():
    rng = np.random.default_rng(12)
    for trial in range(300):
        count = int(rng.integers(2, 14))
        knots = np.concatenate(([0.0], np.cumsum(rng.uniform(0.01, 50.0, count - 1))))
        valuesList = [rng.normal(size=(count, 3)) * 30 for _ in range(int(rng.integers(1, 4)))]
        together = NaturalCubicSpline.sharingKnots(knots, valuesList)
        for spline, values in zip(together, valuesList):
            alone = NaturalCubicSpline(knots, values)
            assert np.array_equal(spline.secondDerivatives, alone.secondDerivatives)
            assert np.array_equal(spline.values, alone.values) and np.array_equal(spline.knots, alone.knots)
            t = rng.uniform(-1.0, knots[-1] + 1.0, 20)
            assert np.array_equal(spline(t), alone(t)) and np.array_equal(spline(t, 1), alone(t, 1))
    surface = CoonsSurface(wavyCurves(5))
    for side, column in ((surface.side0, 0), (surface.side1, -1)):
        u = np.linspace(0.0, 1.0, CoonsSurface.MEASURE_SAMPLES)
        ends = np.stack([curve(u)[column] for curve in surface.curves])
        alone = NaturalCubicSpline(surface.knotsMm, ends)
        assert np.array_equal(side.secondDerivatives, alone.secondDerivatives)
        assert np.array_equal(side.pieceCoefficients(), alone.pieceCoefficients())
    with pytest.raises(CurvedSectionsError, match="knots must increase"):
        NaturalCubicSpline.sharingKnots([0.0, 1.0, 1.0], [np.zeros((3, 3)), np.ones((3, 3))])


def test_boundary_curves_are_read_only_copies_of_the_points_given():
    curves = wavyCurves(3)
    curves[1] = curves[1][::-1].copy()
    given = [curve.copy() for curve in curves]
    surface = CoonsSurface(curves)
    assert surface.reversedFlags == [False, True, False]
    for curve, points in zip(surface.curves, curves):
        assert not np.shares_memory(curve.points, points)
        for array in (curve.points, curve.normalizedArcLength, curve.measureSamples(11)):
            with pytest.raises(ValueError, match="read-only"):
                array[0] = 0.0
    assert all(np.array_equal(curve, points) for curve, points in zip(curves, given))
    assert all(curve.flags.writeable for curve in curves)  # the caller's arrays stay as they were
