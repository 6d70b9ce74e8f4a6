"""The flattening's cut search, cut points and raster, on both paths: the cut search (PlaneCuts.transversalCuts)
against transversalCutsReference (Testing/reference/flatteningReference.py), the column-by-column search with its
Newton steps on CoonsSurface.evaluate; the cut points and the distances along the lines against the same steps
done the first way; the raster against what its lines give; the compiled kernels (FlatteningKernels, skipped
where numba is unavailable) against the numpy path, in blocks and threads of any size. Each comparison runs on
both paths (the fixture compiled), to the tolerances of flatteningCases.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from CurvedSectionsLib.compute import Backend, Threads
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.geometry.flattening import Blocks, Compiled, Flatten, FoldedCuts, Lines, PlaneCuts
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.geometry.flattening.PlaneCuts import searchCuts, transversalCuts
from CurvedSectionsLib.geometry.flattening.Raster import END_TOLERANCE_MM, raster, rasterShape
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import tangentialAngle, unit
from flatteningCases import (  # noqa: F401 (compiled: a fixture)
    assertClose, assertCoveredAlike, compiled, extentOf, flatteningCases, flatteningOrSkip, lineEnds, numpyRaster,
    randomSurface,
)
from reference.flatteningReference import transversalCutsReference


# --- Cuts, cut points, lines and raster against the first implementation ------------------

@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_cuts_are_those_of_the_column_by_column_search(compiled, seed, folded, blending, mirrored, u0, normal):
    surface = randomSurface(seed, folded, blending, mirrored)
    flattened = flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=1.0)
    spacing = flattened.stepMm / 4
    arguments = (surface, flattened.reference, flattened.planeNormal_RAS, flattened.u, flattened.referenceColumn,
                 spacing)
    fast, reference = transversalCuts(*arguments), transversalCutsReference(*arguments)
    np.testing.assert_array_equal(np.isfinite(fast), np.isfinite(reference))
    assert np.isfinite(fast).sum() > fast.shape[0]
    np.testing.assert_allclose(fast[np.isfinite(fast)], reference[np.isfinite(reference)], atol=1e-8)
    heights = surface.evaluate(np.broadcast_to(flattened.u, fast.shape)[np.isfinite(fast)], fast[np.isfinite(fast)]) \
        @ flattened.planeNormal_RAS
    levels = np.broadcast_to((flattened.reference.points_RAS @ flattened.planeNormal_RAS)[:, None], fast.shape)
    np.testing.assert_allclose(heights, levels[np.isfinite(fast)], atol=1e-9)


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_cut_points_lines_and_raster_are_those_of_the_first_implementation(compiled, seed, folded, blending,
                                                                          mirrored, u0, normal):
    surface = randomSurface(seed, folded, blending, mirrored)
    flattened = flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8)
    cuts = transversalCutsReference(surface, flattened.lines, flattened.planeNormal_RAS, flattened.u,
                                    flattened.referenceColumn, flattened.stepMm)
    valid = np.isfinite(cuts)
    cut_RAS = np.full(cuts.shape + (3,), np.nan)
    cut_RAS[valid] = surface.evaluate(np.broadcast_to(flattened.u[None, :], cuts.shape)[valid], cuts[valid])
    np.testing.assert_array_equal(np.isfinite(flattened.cut_RAS), np.isfinite(cut_RAS))
    np.testing.assert_allclose(flattened.cut_RAS[valid], cut_RAS[valid], atol=1e-8)
    # The lines as flattenSurface first made them, from these cut points.
    column = flattened.referenceColumn
    segment = np.linalg.norm(np.diff(cut_RAS, axis=1), axis=-1)
    above = np.concatenate((np.zeros((len(cuts), 1)), np.cumsum(segment[:, column:], axis=1)), axis=1)
    below = -np.cumsum(segment[:, :column][:, ::-1], axis=1)[:, ::-1]
    lineY = flattened.lines.points2D[:, 1:2] + np.concatenate((below, above), axis=1) * (
        1.0 if flattened.rowsAlongIncreasingU else -1.0)
    np.testing.assert_array_equal(np.isfinite(flattened.lineY), np.isfinite(lineY))
    np.testing.assert_allclose(flattened.lineY[valid], lineY[valid], atol=1e-8)
    mapping, covered, originY = numpyRaster(lineY, cut_RAS, flattened.stepMm)
    assert (flattened.lineX[0], originY) == (flattened.originXMm, flattened.originYMm)
    ys = originY + np.arange(len(covered)) * flattened.stepMm
    assertCoveredAlike(flattened.covered, covered, lineY, ys, marginMm=1e-8)
    both = flattened.covered & covered
    np.testing.assert_allclose(flattened.mapping_RAS[both], mapping[both], atol=1e-8)
    assert np.isnan(flattened.mapping_RAS[~flattened.covered]).all()


def test_the_folded_cases_go_through_the_column_by_column_choice(compiled, monkeypatch):
    calls = []
    original = FoldedCuts.cutsOnFoldedColumn

    def counted(*arguments):
        calls.append(1)
        return original(*arguments)
    monkeypatch.setattr(FoldedCuts, "cutsOnFoldedColumn", counted)
    flattenSurface(randomSurface(1, folded=True), u0=0.0, normal_RAS=[0, 0, 1], stepMm=1.0)
    assert len(calls) > 10


@pytest.mark.parametrize("seed", range(3))
def test_cuts_that_newton_steps_do_not_settle_get_the_guarded_steps_as_before(compiled, monkeypatch, seed):
    """With a tolerance round-off seldom lets the heights reach, most cuts continue through guardedNewton."""
    monkeypatch.setattr(PlaneCuts, "cutTolerance", lambda levels: 1e-15)
    guarded = []
    original = PlaneCuts.refineFrom
    monkeypatch.setattr(PlaneCuts, "refineFrom", lambda *arguments: guarded.append(len(arguments[-2]))
                        or original(*arguments))
    surface = randomSurface(seed)
    flattened = flatteningOrSkip(surface, u0=0.5, stepMm=2.0)
    arguments = (surface, flattened.lines, flattened.planeNormal_RAS, flattened.u, flattened.referenceColumn,
                 flattened.stepMm)
    fast, reference = transversalCuts(*arguments), transversalCutsReference(*arguments)
    assert sum(guarded) > 100
    np.testing.assert_array_equal(np.isfinite(fast), np.isfinite(reference))
    np.testing.assert_allclose(fast[np.isfinite(fast)], reference[np.isfinite(reference)], atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_the_raster_puts_each_pixel_on_its_line_within_its_extent_either_way_round(compiled, seed):
    """The lines of a flattening with y decreasing along u (as flattenSurface mostly makes them) and increasing,
    on lines that end before others (NaN ends): a pixel is covered where its y lies within its line's, and its
    point then lies on its column's plane (between two cut points on it)."""
    flattened = flatteningOrSkip(randomSurface(seed, folded=True), u0=0.5, normal_RAS=[0, 0, 1], stepMm=0.5)
    column = flattened.referenceColumn
    levels = flattened.lines.points_RAS @ flattened.planeNormal_RAS
    directions = set()
    for lineY, cut_RAS in ((flattened.lineY, flattened.cut_RAS), (-flattened.lineY, flattened.cut_RAS),
                           (flattened.lineY[:, ::-1], flattened.cut_RAS[:, ::-1])):
        directions.add(bool(np.nanmean(np.diff(lineY, axis=1)) > 0))
        mapping, covered, originY = raster(lineY, cut_RAS, 0.5, None)
        ys = originY + np.arange(len(covered)) * 0.5
        lowest, highest = lineEnds(lineY)
        with np.errstate(invalid="ignore"):
            inside = (ys[:, None] >= lowest - END_TOLERANCE_MM) & (ys[:, None] <= highest + END_TOLERANCE_MM)
        assertCoveredAlike(covered, inside, lineY, ys)
        assert covered.sum() > 100 and originY <= np.nanmin(lineY) < originY + 0.5
        assertClose((mapping @ flattened.planeNormal_RAS)[covered], np.broadcast_to(levels, covered.shape)[covered],
                    extentOf(cut_RAS))
        assert np.isnan(mapping[~covered]).all()
    assert directions == {True, False}
    assert np.isnan(flattened.lineY[:, column + 1:]).any() or np.isnan(flattened.lineY[:, :column]).any()


def linesOnAGrid(rng, columns: int, samples: int) -> np.ndarray:
    """lineY of lines whose samples are on a grid of 1/4 mm, several at the same y at places, every other line
    falling, with NaN ends of any length; line 0 has no finite sample, line 1 a single one."""
    lineY = 0.25 * np.cumsum(rng.integers(0, 4, (columns, samples)), axis=1) - 0.25 * rng.integers(0, 40, (columns, 1))
    lineY[1::2] *= -1.0
    for column in range(columns):
        lineY[column, :rng.integers(0, samples // 3)] = np.nan
        lineY[column, samples - rng.integers(0, samples // 3):] = np.nan
    lineY[0] = np.nan
    lineY[1, 1:] = np.nan
    return lineY


def linesGoingBack(rng, columns: int, samples: int) -> np.ndarray:
    """lineY of lines with 1 to 4 samples inside each mm (k, k + 1), those inside one of them in reverse order
    (the line goes back there); every other line falling, NaN at the end. On pixels 1 mm apart at whole mm, no
    pixel falls where a line goes back: np.interp and the first version's walk take the same samples."""
    lineY = np.full((columns, samples), np.nan)
    for column in range(columns):
        inside = [np.sort(rng.uniform(0.05, 0.95, rng.integers(1, 5))) for _ in range(samples // 4)]
        back = rng.choice([k for k, fractions in enumerate(inside) if len(fractions) > 1])
        inside[back] = inside[back][::-1]
        y = np.concatenate([k + fractions for k, fractions in enumerate(inside)])[:samples]
        lineY[column, :len(y)] = -y if column % 2 else y
    return lineY


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("lines, stepMm", [("grid", 0.5), ("grid", 0.05), ("grid", 4.0), ("back", 1.0)])
def test_the_raster_on_both_paths_and_in_blocks_of_any_width_interpolates_the_lines(monkeypatch, seed, lines, stepMm):
    """Both paths (the compiled rasterColumns in blocks of columns of several widths) on lines made for their
    edges: lines rising and falling, samples at the same y, samples at pixel centres, many samples a pixel or
    pixels a sample, NaN ends, fewer than 2 finite samples, lines going back. The cut points are an affine
    function of (y, column), so that each covered pixel's point is known: that function at the pixel."""
    rng = np.random.default_rng(seed)
    lineY = linesOnAGrid(rng, 37, 80) if lines == "grid" else linesGoingBack(rng, 37, 80)
    matrix, offset = rng.normal(0.0, 3.0, (3, 2)), rng.normal(0.0, 10.0, 3)
    column = np.broadcast_to(np.arange(37.0)[:, None], lineY.shape)
    cut_RAS = np.stack((lineY, column), axis=-1) @ matrix.T + offset
    mapping, covered, originY = numpyRaster(lineY, cut_RAS, stepMm)
    ys = originY + np.arange(len(covered)) * stepMm
    lowest, highest = lineEnds(lineY)
    with np.errstate(invalid="ignore"):
        inside = (ys[:, None] >= lowest - END_TOLERANCE_MM) & (ys[:, None] <= highest + END_TOLERANCE_MM)
    assert originY <= np.nanmin(lineY) < originY + stepMm and inside.sum() > 100
    expected = np.stack(np.broadcast_arrays(ys[:, None], np.arange(37.0)[None, :]), axis=-1) @ matrix.T + offset
    scale = extentOf(cut_RAS)
    assertCoveredAlike(covered, inside, lineY, ys, "numpy path")
    assertClose(mapping[covered], expected[covered], scale, "numpy path")
    assert np.isnan(mapping[~covered]).all()
    kernels = Backend.flatteningKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    for widths in ([37], [1, 2, 5, 29], [16, 16, 5]):
        compiledMapping, compiledCovered = np.empty_like(mapping), np.empty_like(covered)
        for start, stop in zip(np.cumsum([0, *widths[:-1]]), np.cumsum(widths)):
            kernels.rasterColumns(lineY, cut_RAS, ys, int(start), int(stop), compiledMapping, compiledCovered)
        assertCoveredAlike(compiledCovered, inside, lineY, ys, f"compiled in blocks {widths}")
        assertClose(compiledMapping[compiledCovered], expected[compiledCovered], scale, f"compiled in blocks {widths}")
        assert np.isnan(compiledMapping[~compiledCovered]).all()


def test_one_thread_and_several_give_the_same_flattening(compiled, monkeypatch):
    surface = randomSurface(3)
    monkeypatch.setattr(Blocks, "THREADED_POINTS", 0)
    monkeypatch.setattr(Blocks, "BLOCK_POINTS", 1 << 12)  # many blocks
    previous = Threads.threadCount()
    try:
        Threads.setThreadCount(1)
        single = flattenSurface(surface, u0=0.4, stepMm=0.5)
        Threads.setThreadCount(3)
        threaded = flattenSurface(surface, u0=0.4, stepMm=0.5)
    finally:
        Threads.setThreadCount(previous)
    for name in ("cut_RAS", "lineY", "mapping_RAS", "covered"):
        np.testing.assert_array_equal(getattr(single, name), getattr(threaded, name))


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_the_compiled_kernels_give_the_numpy_paths_flattening_to_round_off(monkeypatch, seed, folded, blending,
                                                                          mirrored, u0, normal):
    """The two paths' flattenings: the same lines, cut points where the same planes cut the same iso-curves (the
    decisions made on the same heights), points and lengths to ROUND_OFF, the same pixels covered but at the
    lines' ends (assertCoveredAlike)."""
    if Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    surface = randomSurface(seed, folded, blending, mirrored)
    flattenings, calls = [], []
    for compiled in (False, True):
        monkeypatch.setattr(Compiled, "USE_COMPILED", compiled)
        flattenings.append(flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8))
    kernels = Backend.flatteningKernels()
    for name in ("increasingColumnCuts", "cutPointsRows", "rasterColumns"):  # the compiled path did run them
        original = getattr(kernels, name)
        monkeypatch.setattr(kernels, name, lambda *arguments, original=original, name=name:
                            calls.append(name) or original(*arguments))
    flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8)
    assert {"cutPointsRows", "rasterColumns"} <= set(calls)
    assert "increasingColumnCuts" in calls or folded
    numpyPath, compiledPath = flattenings
    extent = extentOf(numpyPath.cut_RAS)
    for name in ("cut_RAS", "lineY", "lineX", "reference2D"):
        assertClose(getattr(compiledPath, name), getattr(numpyPath, name), extent, name)
    assertClose(compiledPath.turningAnglesRad, numpyPath.turningAnglesRad, 1.0, "turningAnglesRad")
    assertClose([compiledPath.originXMm, compiledPath.originYMm], [numpyPath.originXMm, numpyPath.originYMm], extent)
    assert compiledPath.shape == numpyPath.shape
    ys = numpyPath.originYMm + np.arange(numpyPath.shape[0]) * numpyPath.stepMm
    assertCoveredAlike(compiledPath.covered, numpyPath.covered, numpyPath.lineY, ys, "covered")
    both = compiledPath.covered & numpyPath.covered
    assertClose(compiledPath.mapping_RAS[both], numpyPath.mapping_RAS[both], extent, "mapping_RAS")


def edgeSurfaces():
    """Surfaces whose cut search meets its edges: every iso-curve starts and ends on a plane (curves in the
    planes z = 0, 12, 24, 36 exactly: the planes through C_u0's ends snapped onto them), iso-curves no plane cuts
    (curves rising along z by 60 mm: those beyond C_u0's heights), folded iso-curves between increasing ones."""
    s = np.linspace(0.0, 1.0, 30)
    ends = [np.column_stack([40.0 * s, 3.0 * np.sin(np.pi * s * (1 + k)) + 4.0 * k, np.full(30, 12.0 * k)])
            for k in range(4)]
    rising = [np.column_stack([40.0 * s, 2.0 * np.sin(3 * s) + 3.0 * k, 12.0 * k + 60.0 * s]) for k in range(4)]
    yield pytest.param(CoonsSurface(ends), 0.5, [0.0, 0.0, 1.0], id="ends-on-planes")
    yield pytest.param(CoonsSurface(rising), 0.0, [0.0, 0.0, 1.0], id="uncut-iso-curves")
    yield pytest.param(randomSurface(1, folded=True), 0.0, [0.0, 0.0, 1.0], id="folded")
    yield pytest.param(randomSurface(5), 0.5, None, id="smooth")


@pytest.mark.parametrize("surface, u0, normal", edgeSurfaces())
def test_the_compiled_cut_search_in_chunks_and_blocks_of_any_size_is_the_numpy_paths(monkeypatch, surface, u0,
                                                                                     normal):
    kernels = Backend.flatteningKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    flattened = flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.7)
    arguments = (surface, flattened.lines, flattened.planeNormal_RAS, flattened.u, flattened.referenceColumn,
                 flattened.stepMm, surface.isoCurves(flattened.u))
    monkeypatch.setattr(Compiled, "USE_COMPILED", False)
    _, sigma, valid = searchCuts(*arguments)
    monkeypatch.setattr(Compiled, "USE_COMPILED", True)
    monkeypatch.setattr(Blocks, "THREADED_POINTS", 0)
    previous = Threads.threadCount()
    try:
        for chunk, perThread, threads in ((1, 1, 1), (3, 5, 2), (16, 2, 3), (1000, 1, 2)):
            monkeypatch.setattr(kernels, "CUT_CHUNK", chunk)
            monkeypatch.setattr(Blocks, "SEARCH_BLOCKS_PER_THREAD", perThread)
            Threads.setThreadCount(threads)
            _, compiledSigma, compiledValid = searchCuts(*arguments)
            np.testing.assert_array_equal(compiledValid, valid)  # decided on the same heights
            assertClose(compiledSigma[valid], sigma[valid], surface.curveCount)  # sigma = patch + s in [0, K]
    finally:
        Threads.setThreadCount(previous)


def test_the_cut_search_edges_are_met():
    """edgeSurfaces' cases do reach the edges they are named after."""
    cases = {case.id: case.values for case in edgeSurfaces()}
    for name, (surface, u0, normal) in cases.items():
        flattened = flattenSurface(surface, u0=u0, normal_RAS=normal, stepMm=0.7)
        curves = surface.isoCurves(flattened.u)
        search, sigma, valid = searchCuts(surface, flattened.lines, flattened.planeNormal_RAS, flattened.u,
                                          flattened.referenceColumn, flattened.stepMm, curves)
        if name == "ends-on-planes":  # the first plane cuts every iso-curve at its start, snapped onto it
            assert valid[0].all() and (sigma[0] == 0.0).all()
        elif name == "uncut-iso-curves":
            assert (~valid.any(axis=0)).sum() > 100


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_the_compiled_cut_points_ends_give_the_raster_shape_of_nanmin_and_nanmax(monkeypatch, seed, folded, blending,
                                                                                mirrored, u0, normal):
    if Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    monkeypatch.setattr(Compiled, "USE_COMPILED", True)
    results = []
    original = Flatten.cutPoints
    monkeypatch.setattr(Flatten, "cutPoints", lambda *arguments: results.append(original(*arguments)) or results[-1])
    flattened = flatteningOrSkip(randomSurface(seed, folded, blending, mirrored), u0=u0, normal_RAS=normal, stepMm=0.8)
    _, distances, ends = results[-1]
    known = ~np.isnan(flattened.lineY)
    np.testing.assert_array_equal(ends[:, 0], np.argmax(known, axis=1))
    np.testing.assert_array_equal(ends[:, 1], known.shape[1] - 1 - np.argmax(known[:, ::-1], axis=1))
    for stepMm in (flattened.stepMm, 0.37, 1.3):
        assert rasterShape(flattened.lineY, stepMm, None, ends) == rasterShape(flattened.lineY, stepMm, None)


def test_the_numpy_path_runs_where_the_compiled_kernels_are_off(monkeypatch):
    monkeypatch.setattr(Compiled, "USE_COMPILED", False)
    assert Compiled.flatteningKernels() is None and Compiled.isoCurveKernels() is None
    code = ("from CurvedSectionsLib.compute import Backend; "
            "from CurvedSectionsLib.geometry.flattening import Compiled; "
            "print(Compiled.flatteningKernels(), Backend.flatteningKernels())")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                               env={**os.environ, "CURVED_SECTIONS_COMPILED": "0"})
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.split() == ["None", "None"]


# --- The flattening's small steps ----------------------------------------------------------------

def awkwardVectors(rng, count: int) -> np.ndarray:
    """(count, 3, 3) random vectors, some with zeros of either sign and coordinates equal by rounding."""
    vectors = rng.normal(size=(count, 3, 3))
    vectors[1::4][rng.random((len(vectors[1::4]), 3, 3)) < 0.4] = 0.0
    negative = vectors[2::4]
    negative[rng.random(negative.shape) < 0.4] = -0.0
    vectors[3::4] = np.round(vectors[3::4], 1)
    return vectors


def test_tangential_angles_are_the_angles_of_known_turns():
    """tangentialAngle of vectors turned by known angles about a normal, tilted out of its plane by any amount."""
    rng = np.random.default_rng(7)
    for first, second, normal in awkwardVectors(rng, 400):
        normal = unit(normal) if np.linalg.norm(normal) > 0.1 else np.array([0.0, 0.0, 1.0])
        along = unit(np.cross(normal, first)) if np.linalg.norm(np.cross(normal, first)) > 0.1 else \
            unit(np.cross(normal, [1.0, 2.0, 3.0]))
        across = np.cross(normal, along)
        angle = rng.uniform(-np.pi * 0.999, np.pi * 0.999)
        tilt, otherTilt = rng.normal(0.0, 3.0, 2)
        start = 2.0 * along + tilt * normal
        turned = 0.5 * (np.cos(angle) * along + np.sin(angle) * across) + otherTilt * normal
        np.testing.assert_allclose(tangentialAngle(start, turned, normal), angle, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_the_line_check_refuses_where_the_unit_chords_sine_is_small(seed):
    """checkLinesCrossReference refuses at the first chord whose angle to the lines has a sine below
    MINIMUM_LINE_SINE: at unit(np.diff(...))[:, 0] < MINIMUM_LINE_SINE."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        angles = rng.uniform(-0.2, 0.2, 40) + rng.choice([0.0, np.pi / 2 - 0.1, np.pi / 2 - 0.0999], 40,
                                                          p=[0.96, 0.02, 0.02])
        steps = np.column_stack((np.cos(angles), np.sin(angles))) * rng.uniform(1e-3, 1e3)
        points2D = np.concatenate(([[0.0, 0.0]], np.cumsum(steps, axis=0)))
        bad = np.flatnonzero(unit(np.diff(points2D, axis=0))[:, 0] < Lines.MINIMUM_LINE_SINE)
        if len(bad):
            with pytest.raises(CurvedSectionsError, match=f"at M_{bad[0]} "):
                Lines.checkLinesCrossReference(points2D, 1.0)
        else:
            Lines.checkLinesCrossReference(points2D, 1.0)


def test_the_compiled_centered_points_are_numpys():
    kernels = Backend.flatteningKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    rng = np.random.default_rng(3)
    for count in (1, 2, 3, 7, 100, 2077, 50_001):
        points = rng.normal(size=(count, 3)) * 80.0 + rng.normal(size=3) * 500.0
        if count == 7:
            points[:, 1] = -0.0
        centered = np.empty(points.shape)
        kernels.centeredPoints(points, centered)
        assertClose(centered, points - points.mean(axis=0), extentOf(points))


def test_the_blocks_run_once_each_on_the_calling_thread_and_the_pools(monkeypatch):
    import threading
    import time

    monkeypatch.setattr(Blocks, "THREADED_POINTS", 0)
    previous = Threads.threadCount()
    try:
        Threads.setThreadCount(3)
        done, lock = [], threading.Lock()

        def work(block):
            time.sleep(0.002)
            with lock:
                done.append((block, threading.current_thread()))
        Blocks.runBlocks(work, list(range(40)), 1)
        assert sorted(block for block, _ in done) == list(range(40))
        threads = {thread for _, thread in done}
        assert threading.current_thread() in threads and 1 < len(threads) <= 3

        def failing(block):
            if block == 5:
                raise ValueError("block 5")
        with pytest.raises(ValueError, match="block 5"):
            Blocks.runBlocks(failing, list(range(40)), 1)
        Threads.setThreadCount(1)
        done.clear()
        Blocks.runBlocks(work, list(range(5)), 1)
        assert [block for block, _ in done] == list(range(5))
        assert {thread for _, thread in done} == {threading.current_thread()}
    finally:
        Threads.setThreadCount(previous)


@pytest.mark.parametrize("seed, folded", [(1, False), (2, True), (4, False), (8, True)])
def test_the_lines_y_are_the_distances_from_the_line_starts_either_way(monkeypatch, seed, folded):
    """cutPoints' lineY on both paths and in both directions (flattenings made here all have their rows along
    decreasing u): the line starts plus or minus the distances along the transversal curves' polylines, NaN
    beyond a missing cut; the cut points those of the flattening."""
    surface = randomSurface(seed, folded)
    flattening = flatteningOrSkip(surface, u0=0.4, stepMm=0.7)
    curves = surface.isoCurves(flattening.u)
    search, sigma, valid = searchCuts(surface, flattening.lines, flattening.planeNormal_RAS, flattening.u,
                                      flattening.referenceColumn, 0.7, curves)
    starts = flattening.lines.points2D[:, 1]
    column = flattening.referenceColumn
    chords = np.linalg.norm(np.diff(flattening.cut_RAS, axis=1), axis=-1)
    distances = np.concatenate((-np.cumsum(chords[:, :column][:, ::-1], axis=1)[:, ::-1], np.zeros((len(starts), 1)),
                                np.cumsum(chords[:, column:], axis=1)), axis=1)
    assert not flattening.rowsAlongIncreasingU and (np.isnan(distances).any() or folded)
    extent = extentOf(flattening.cut_RAS)
    for along in (True, False):
        expected = starts[:, None] + distances if along else starts[:, None] - distances
        for compiled in (False, True):
            if compiled and Backend.flatteningKernels() is None:
                continue
            monkeypatch.setattr(Compiled, "USE_COMPILED", compiled)
            cut_RAS, lineY, ends = Flatten.cutPoints(curves, search, sigma.copy(), valid.copy(), flattening.lines,
                                                     column, starts, along)
            assertClose(lineY, expected, extent, f"compiled {compiled}, along increasing u {along}")
            assertClose(cut_RAS, flattening.cut_RAS, extent)
