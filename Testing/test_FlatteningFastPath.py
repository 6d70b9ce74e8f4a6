"""The vectorized free-form paths against the implementations they replaced, kept as references.

IsoCurves (the surface as polynomials along its iso-curves) against CoonsSurface.evaluate; the cut search
(transversalCuts) against transversalCutsReference, the column-by-column search with its Newton steps on
CoonsSurface.evaluate; the cut points, the distances along the lines and the raster of flattenSurface
against the same steps done the first way (_rasterReference); the finite differences of the distortion
map and the fold check against their first (np.roll, np.cross) versions, bit for bit. On random surfaces:
smooth ones, folded ones whose planes cut iso-curves several times, lines in either direction, both
blendings, several reference curves and plane normals. Each comparison of the flattening runs twice: on the
compiled kernels (CompiledFlatteningKernels, skipped where numba is unavailable) and on the numpy path; and
the two paths' flattenings are compared with each other, bit for bit.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib import CompiledSampling, Flattening, Sampling
from CurvedSectionsLib.CoonsSurface import (
    BLENDING_POLYNOMIALS, BLENDINGS, CoonsSurface, NaturalCubicSpline, foldWarnings,
)
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Flattening import (
    _rasterReference, flattenSurface, planeNormal, referenceCurve, transversalCuts, transversalCutsReference,
)
from CurvedSectionsLib.Mapping import mappingDerivatives
from test_FreeformFastPaths import turnedQuadCountsReference  # the fold check as first written

SEEDS = range(12)


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request, monkeypatch):
    """Flattening on its numpy path, then on its compiled kernels (skipped where numba is unavailable)."""
    if request.param and CompiledSampling.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {CompiledSampling.unavailableReason()}")
    monkeypatch.setattr(Flattening, "USE_COMPILED", request.param)
    return request.param


def randomSurface(seed: int, folded: bool = False, blending: str = "hermite", mirrored: bool = False) -> CoonsSurface:
    """2 to 5 curves stacked along z, each a random wave with its own point count; folded: the curves'
    heights also rise and fall along them, so that planes z = const cut some iso-curves several times;
    mirrored: x reversed (the flattened lines then run the other way along the image's rows)."""
    rng = np.random.default_rng(seed)
    curves = []
    for k in range(int(rng.integers(2, 6))):
        count = int(rng.integers(8, 60))
        s = np.linspace(0.0, 1.0, count)
        length = rng.uniform(20.0, 60.0)
        wave = rng.uniform(-8.0, 8.0) * np.sin(np.pi * s * rng.uniform(0.5, 2.5) + rng.uniform(0, np.pi))
        z = 15.0 * k + rng.uniform(-3.0, 3.0) + (rng.uniform(-12.0, 12.0) * np.sin(2 * np.pi * s) if folded else 0.0)
        curve = np.column_stack([(-1 if mirrored else 1) * (length * s + rng.normal(0, 0.2, count)), wave + 4.0 * k,
                                 z + rng.normal(0, 0.2, count)])
        curves.append(curve if rng.random() < 0.7 else curve[::-1])
    return CoonsSurface(curves, blending=blending)


def flatteningOrSkip(surface, **arguments):
    try:
        return flattenSurface(surface, **arguments)
    except CurvedSectionsError as error:  # a refusal is fine here: both paths share the checks that refuse
        pytest.skip(f"refused: {error}")


def flatteningCases():
    """(seed, folded, blending, mirrored, u0, plane normal) of the random flattenings compared."""
    for seed in SEEDS:
        yield pytest.param(seed, False, "hermite", False, 0.5, None, id=f"smooth-{seed}")
    for seed, u0 in enumerate((0.35, 0.0, 0.65, 0.35, 0.0, 0.8)):
        yield pytest.param(seed, True, "hermite", seed >= 3, u0, [0.0, 0.0, 1.0], id=f"folded-{seed}")
    for seed in range(3):
        yield pytest.param(seed, False, "linear", False, 0.8, None, id=f"linear-{seed}")
    for seed in range(4):
        yield pytest.param(seed, False, "hermite", True, 0.6, None, id=f"mirrored-{seed}")
    for seed in range(3):
        yield pytest.param(seed, False, "hermite", False, 0.2, [0.3, -0.2, -1.0], id=f"tilted-{seed}")


# --- The surface as polynomials ------------------------------------------------------------

def test_blending_polynomials_are_the_blending_functions():
    x = np.linspace(0.0, 1.0, 101)
    for name, (f0, f1, _, _) in BLENDINGS.items():
        p0, p1 = BLENDING_POLYNOMIALS[name]
        np.testing.assert_allclose(np.polynomial.polynomial.polyval(x, p0), f0(x), atol=1e-15)
        np.testing.assert_allclose(np.polynomial.polynomial.polyval(x, p1), f1(x), atol=1e-15)


def test_spline_pieces_are_the_spline():
    rng = np.random.default_rng(1)
    knots = np.concatenate(([0.0], np.cumsum(rng.uniform(0.5, 20.0, 6))))
    spline = NaturalCubicSpline(knots, rng.normal(size=(7, 3)) * 30)
    pieces = spline.pieceCoefficients()
    for k in range(6):
        s = np.linspace(0.0, 1.0, 17)
        t = knots[k] + s * (knots[k + 1] - knots[k])
        value = sum(pieces[k, p] * s[:, None] ** p for p in range(4))
        np.testing.assert_allclose(value, spline(t, interval=k), atol=1e-11)


@pytest.mark.parametrize("blending", ["hermite", "linear"])
@pytest.mark.parametrize("seed", range(6))
def test_iso_curves_evaluate_the_surface_as_coons_surface_evaluate_does(seed, blending):
    surface = randomSurface(seed, folded=seed % 2 == 1, blending=blending)
    rng = np.random.default_rng(seed + 100)
    u = np.concatenate(([0.0, 1.0], rng.uniform(0.0, 1.0, 40)))
    t = np.concatenate((surface.knotsMm, rng.uniform(0.0, surface.knotsMm[-1], 60)))  # shared curves included
    curves = surface.isoCurves(u)
    columns = np.arange(len(u))[:, None]
    np.testing.assert_allclose(curves.evaluate(columns, t[None, :]), surface.evaluate(u[:, None], t[None, :]),
                               atol=1e-10)
    np.testing.assert_allclose(curves.derivativeT(columns, t[None, :]), surface.derivativeT(u[:, None], t[None, :]),
                               atol=1e-10)
    np.testing.assert_allclose(curves.grid(t), surface.evaluate(u[None, :], t[:, None]), atol=1e-10)
    grid = surface.sampleGrid(1.0)
    np.testing.assert_allclose(grid.points_RAS, surface.evaluate(grid.u[None, :], surface.tFromV(grid.v)[:, None]),
                               atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_the_reference_curve_is_on_the_surface_with_its_normals(seed):
    surface = randomSurface(seed)
    for u0 in (0.0, 0.3, 1.0):
        reference = referenceCurve(surface, u0, 0.25)
        np.testing.assert_allclose(reference.points_RAS, surface.evaluate(u0, reference.t), atol=1e-10)
        np.testing.assert_allclose(reference.normals_RAS, surface.normals(u0, reference.t), atol=1e-8)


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
    mapping, covered, originY = _rasterReference(lineY, cut_RAS, flattened.stepMm, None)
    assert (flattened.lineX[0], originY) == (flattened.originXMm, flattened.originYMm)
    np.testing.assert_array_equal(flattened.covered, covered)
    np.testing.assert_allclose(flattened.mapping_RAS[covered], mapping[covered], atol=1e-8)
    assert np.isnan(flattened.mapping_RAS[~covered]).all()


def test_the_folded_cases_go_through_the_column_by_column_choice(compiled, monkeypatch):
    calls = []
    original = Flattening._cutsOnFoldedColumn

    def counted(*arguments):
        calls.append(1)
        return original(*arguments)
    monkeypatch.setattr(Flattening, "_cutsOnFoldedColumn", counted)
    flattenSurface(randomSurface(1, folded=True), u0=0.0, normal_RAS=[0, 0, 1], stepMm=1.0)
    assert len(calls) > 10


@pytest.mark.parametrize("seed", range(3))
def test_cuts_that_newton_steps_do_not_settle_get_the_guarded_steps_as_before(compiled, monkeypatch, seed):
    """With a tolerance round-off seldom lets the heights reach, most cuts continue through _guardedNewton."""
    monkeypatch.setattr(Flattening, "_cutTolerance", lambda levels: 1e-15)
    guarded = []
    original = Flattening._refineFrom
    monkeypatch.setattr(Flattening, "_refineFrom", lambda *arguments: guarded.append(len(arguments[-2]))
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
def test_the_raster_is_that_of_the_first_implementation_on_lines_either_way_round(compiled, seed):
    """Same lines into both rasters, with y decreasing along u (as flattenSurface mostly makes them) and
    increasing, on lines that end before others (NaN ends)."""
    flattened = flatteningOrSkip(randomSurface(seed, folded=True), u0=0.5, normal_RAS=[0, 0, 1], stepMm=0.5)
    column = flattened.referenceColumn
    directions = set()
    for lineY, cut_RAS in ((flattened.lineY, flattened.cut_RAS), (-flattened.lineY, flattened.cut_RAS),
                           (flattened.lineY[:, ::-1], flattened.cut_RAS[:, ::-1])):
        directions.add(bool(np.nanmean(np.diff(lineY, axis=1)) > 0))
        fast = Flattening._raster(lineY, cut_RAS, 0.5, None)
        reference = _rasterReference(lineY, cut_RAS, 0.5, None)
        np.testing.assert_array_equal(fast[1], reference[1])
        assert fast[1].sum() > 100
        np.testing.assert_allclose(fast[0], reference[0], atol=1e-9, equal_nan=True)
        assert fast[2] == reference[2]
    assert directions == {True, False}
    assert np.isnan(flattened.lineY[:, column + 1:]).any() or np.isnan(flattened.lineY[:, :column]).any()


def test_one_thread_and_several_give_the_same_flattening(compiled, monkeypatch):
    surface = randomSurface(3)
    monkeypatch.setattr(Flattening, "_THREADED_POINTS", 0)
    monkeypatch.setattr(Flattening, "_BLOCK_POINTS", 1 << 12)  # many blocks
    previous = Sampling.threadCount()
    try:
        Sampling.setThreadCount(1)
        single = flattenSurface(surface, u0=0.4, stepMm=0.5)
        Sampling.setThreadCount(3)
        threaded = flattenSurface(surface, u0=0.4, stepMm=0.5)
    finally:
        Sampling.setThreadCount(previous)
    for name in ("cut_RAS", "lineY", "mapping_RAS", "covered"):
        np.testing.assert_array_equal(getattr(single, name), getattr(threaded, name))


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_the_compiled_kernels_give_the_numpy_paths_flattening_bit_for_bit(monkeypatch, seed, folded, blending,
                                                                          mirrored, u0, normal):
    if CompiledSampling.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {CompiledSampling.unavailableReason()}")
    surface = randomSurface(seed, folded, blending, mirrored)
    flattenings, calls = [], []
    for compiled in (False, True):
        monkeypatch.setattr(Flattening, "USE_COMPILED", compiled)
        flattenings.append(flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8))
    kernels = CompiledSampling.flatteningKernels()
    for name in ("increasingColumnCuts", "cutPointsRows", "rasterColumns"):  # the compiled path did run them
        original = getattr(kernels, name)
        monkeypatch.setattr(kernels, name, lambda *arguments, original=original, name=name:
                            calls.append(name) or original(*arguments))
    flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8)
    assert {"cutPointsRows", "rasterColumns"} <= set(calls)
    assert "increasingColumnCuts" in calls or folded
    numpyPath, compiledPath = flattenings
    for name in ("cut_RAS", "lineY", "mapping_RAS", "covered", "lineX", "reference2D"):
        np.testing.assert_array_equal(getattr(compiledPath, name), getattr(numpyPath, name), err_msg=name)
    assert (compiledPath.originXMm, compiledPath.originYMm) == (numpyPath.originXMm, numpyPath.originYMm)


def test_the_numpy_path_runs_where_the_compiled_kernels_are_off(monkeypatch):
    monkeypatch.setattr(Flattening, "USE_COMPILED", False)
    assert Flattening._compiledKernels() is None
    code = ("from CurvedSectionsLib import CompiledSampling, Flattening; "
            "print(Flattening._compiledKernels(), CompiledSampling.flatteningKernels())")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                               env={**os.environ, "CURVED_SECTIONS_COMPILED": "0"})
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.split() == ["None", "None"]


# --- Distortion map and fold check against their first versions ----------------------------

def mappingDerivativesReference(mapping, stepMm=1.0):
    """Mapping.mappingDerivatives as first written (np.roll)."""
    def derivative(axis):
        forward = (np.roll(mapping, -1, axis=axis) - mapping) / stepMm
        backward = (mapping - np.roll(mapping, 1, axis=axis)) / stepMm
        index = [slice(None)] * mapping.ndim
        index[axis] = slice(-1, None)
        forward[tuple(index)] = np.nan
        index[axis] = slice(0, 1)
        backward[tuple(index)] = np.nan
        central = 0.5 * (forward + backward)
        return np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward))
    return derivative(0), derivative(1)


@pytest.mark.parametrize("shape", [(60, 70, 3), (1, 6, 3), (5, 1, 3), (2, 2, 3), (1, 1, 3), (9, 4)])
def test_mapping_derivatives_are_those_of_the_first_version_bit_for_bit(shape):
    rng = np.random.default_rng(len(shape) + shape[0])
    mapping = rng.normal(size=shape) * 40
    mapping[rng.random(shape[:2]) < 0.2] = np.nan
    for stepMm in (1.0, 0.3):
        for fast, reference in zip(mappingDerivatives(mapping, stepMm), mappingDerivativesReference(mapping, stepMm)):
            np.testing.assert_array_equal(fast, reference)


@pytest.mark.parametrize("seed", range(10))
def test_fold_warnings_count_the_quads_the_first_version_counted(seed):
    rng = np.random.default_rng(seed)
    curves = [np.cumsum(rng.normal(size=(int(rng.integers(5, 30)), 3)) * 5, axis=0)
              for _ in range(int(rng.integers(2, 5)))]
    try:
        surface = CoonsSurface(curves)
    except CurvedSectionsError:
        pytest.skip("coinciding curves")
    grid = surface.sampleGrid(1.0)
    folds = [warning for warning in foldWarnings(surface, grid) if "folds over itself" in warning]
    expected = [count for count in turnedQuadCountsReference(grid.points_RAS, grid.curveRows) if count]
    assert [int(warning.split("(")[1].split()[0]) for warning in folds] == expected


# --- The benchmark ----------------------------------------------------------------------------

def test_the_free_form_benchmark_runs_and_prints_its_tables():
    """tools/benchmarkFreeform.py --quick (a smoke run, part of `make bench`) keeps working."""
    script = Path(__file__).resolve().parents[1] / "tools" / "benchmarkFreeform.py"
    completed = subprocess.run([sys.executable, str(script), "--quick", "--repeats", "1"], capture_output=True,
                               text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    for heading in ("Free-form section update, stages", "flattening: plane cuts", "flattening: raster",
                    "FULL UPDATE", "u0 changed (surface reused)", "descending aorta", "aorta tree"):
        assert heading in completed.stdout
