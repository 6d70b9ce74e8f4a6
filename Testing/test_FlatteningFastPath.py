"""The vectorized free-form paths against the implementations they replaced, kept as references.

IsoCurves (the surface as polynomials along its iso-curves) against CoonsSurface.evaluate; the cut search
(transversalCuts) against transversalCutsReference, the column-by-column search with its Newton steps on
CoonsSurface.evaluate; the cut points, the distances along the lines and the raster of flattenSurface
against the same steps done the first way (_rasterReference); the finite differences of the distortion
map and the fold check against their first (np.roll, np.cross) versions, bit for bit. On random surfaces:
smooth ones, folded ones whose planes cut iso-curves several times, lines in either direction, both
blendings, several reference curves and plane normals. Each comparison of the flattening runs twice: on the
compiled kernels (FlatteningKernels, skipped where numba is unavailable) and on the numpy path; and
the two paths' flattenings are compared with each other, bit for bit.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry import CoonsSurface as coonsModule, Flattening
from CurvedSectionsLib.sampling import Sampling
from CurvedSectionsLib.geometry.CoonsSurface import (
    BLENDING_POLYNOMIALS, BLENDINGS, CoonsSurface, NaturalCubicSpline, foldWarnings, hornerCubicPoints,
)
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Flattening import (
    _rasterReference, flattenReferenceCurve, flattenSurface, lineOrigins, planeNormal, referenceCurve,
    transversalCuts, transversalCutsReference, transversalTangent,
)
from CurvedSectionsLib.geometry.Mapping import mappingDerivatives
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame
from test_FreeformFastPaths import turnedQuadCountsReference  # the fold check as first written

SEEDS = range(12)


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request, monkeypatch):
    """Flattening on its numpy path, then on its compiled kernels (skipped where numba is unavailable)."""
    if request.param and Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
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


# --- The iso-curves and the reference curve's steps against their first versions, bit for bit ------

def isoCurveCoefficientsFirstVersion(surface, u):
    """CoonsSurface.isoCurves' polynomials as first written (broadcasts over (A, K, 4, 3))."""
    u = np.asarray(u, dtype=float).reshape(-1)
    blend0, blend1 = BLENDING_POLYNOMIALS[surface.blending]
    f0u, f1u = surface._f0(u)[:, None, None], surface._f1(u)[:, None, None]
    starts = np.array([curve.start for curve in surface.curves])
    ends = np.array([curve.end for curve in surface.curves])
    boundary = np.stack([curve(u) for curve in surface.curves], axis=1) - f0u * starts - f1u * ends
    return (blend0[:, None] * boundary[:, :-1, None, :] + blend1[:, None] * boundary[:, 1:, None, :]
            + f0u[..., None] * surface.side0.pieceCoefficients() + f1u[..., None] * surface.side1.pieceCoefficients())


def isoCurvePointsFirstVersion(curves, columns, t, derivative=False):
    """IsoCurves.evaluate (derivativeT) as first written: the patches' coefficients gathered, Horner on (..., 3)."""
    columns, t = np.broadcast_arrays(np.asarray(columns), np.asarray(t, dtype=float))
    patch = np.clip(np.searchsorted(curves.knotsMm, t, side="right") - 1, 0, curves.patchCount - 1)
    s = np.asarray((t - curves.knotsMm[patch]) / curves.lengthsMm[patch])[..., None]
    c = curves.coefficients[columns, patch]
    if derivative:
        return ((3.0 * c[..., 3, :] * s + 2.0 * c[..., 2, :]) * s + c[..., 1, :]) / curves.lengthsMm[patch][..., None]
    return ((c[..., 3, :] * s + c[..., 2, :]) * s + c[..., 1, :]) * s + c[..., 0, :]


def referenceCurveFirstVersion(surface, u0, spacingMm):
    """(t, points, normals) of referenceCurve as first written (np.cross, np.linalg.norm on (J, 3) points)."""
    low, high = Flattening._neighboursInU(u0)
    curves = surface.isoCurves([u0, low, high])
    tMax = surface.knotsMm[-1]
    lengthEstimate = cumulativeArcLengthMm(isoCurvePointsFirstVersion(curves, 0, np.linspace(0.0, tMax, 257)))[-1]
    denseCount = int(np.clip(np.ceil(lengthEstimate / (spacingMm / 4.0)), 256, 200_000)) + 1
    tDense = np.linspace(0.0, tMax, denseCount)
    arc = cumulativeArcLengthMm(isoCurvePointsFirstVersion(curves, 0, tDense))
    t = np.interp(np.arange(int(np.floor(arc[-1] / spacingMm + 1e-9)) + 1) * spacingMm, arc, tDense)
    derivativeU = (isoCurvePointsFirstVersion(curves, 2, t) - isoCurvePointsFirstVersion(curves, 1, t)) / (high - low)
    normal = np.cross(derivativeU, isoCurvePointsFirstVersion(curves, 0, t, derivative=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        return t, isoCurvePointsFirstVersion(curves, 0, t), normal / np.linalg.norm(normal, axis=-1, keepdims=True)


def flattenReferenceCurveFirstVersion(reference):
    chords = np.diff(reference.points_RAS, axis=0)
    turning = Flattening._tangentialAngle(chords[:-1], chords[1:], reference.normals_RAS[1:-1])
    headings = np.concatenate(([0.0], np.cumsum(turning)))
    steps = np.linalg.norm(chords, axis=1)[:, None] * np.column_stack((np.cos(headings), np.sin(headings)))
    return np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0))), turning


def firstVersionHeights(curves, normal):
    """The heights n . S and slopes along iso-curve 0 as lineOrigins first took them (_CutSearch, _patchOf)."""
    search = Flattening._CutSearch(curves, normal, np.array([0.0, 1.0]))
    return lambda indices, at: search.heightAndSlope(np.zeros(len(at), dtype=np.int64), Flattening._patchOf(search, at),
                                                     at)


def lineOriginsFirstVersion(reference, reference2D, normal, stepMm):
    lineX = reference2D[:, 0]
    x = lineX[0] + np.arange(int(np.floor((lineX[-1] - lineX[0]) / stepMm + 1e-9)) + 1) * stepMm
    j = np.clip(np.searchsorted(lineX, x, side="right") - 1, 0, len(lineX) - 2)
    weight = (x - lineX[j]) / (lineX[j + 1] - lineX[j])
    levels = reference.points_RAS @ normal
    level = (1 - weight) * levels[j] + weight * levels[j + 1]
    low, high = reference.t[j].copy(), reference.t[j + 1].copy()
    lowSign = np.sign(levels[j] - level)
    bracketed = lowSign * np.sign(levels[j + 1] - level) < 0
    t = Flattening._guardedNewton(firstVersionHeights(reference.curves, normal), (1 - weight) * low + weight * high,
                                  level, low, high, lowSign, bracketed, Flattening._cutTolerance(levels), 40)
    t[weight == 0] = reference.t[j[weight == 0]]
    y = (1 - weight) * reference2D[j, 1] + weight * reference2D[j + 1, 1]
    return t, isoCurvePointsFirstVersion(reference.curves, 0, t), np.column_stack((x, y))


def assertSameBits(actual, expected, name=""):
    """Equal bit for bit, the signs of zeros and NaN included."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape and actual.dtype == expected.dtype, name
    assert np.array_equal(actual, expected, equal_nan=True), name
    assert np.array_equal(np.signbit(actual), np.signbit(expected)), name


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("blending", ["hermite", "linear"])
@pytest.mark.parametrize("seed", range(6))
def test_iso_curves_and_their_points_are_the_first_versions_bit_for_bit(compiledSwitch, compiled, seed, blending):
    """isoCurves (the compiled sums and the numpy path's rows of whole patches) and evaluate, derivativeT,
    patchAndLocal (on planes of coordinates, one iso-curve's table or whole patches gathered) as first written,
    on columns and t of every shape they take, t at the shared curves and outside [0, tMax] included."""
    if compiled and Backend.surfaceKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    compiledSwitch(compiled)
    surface = randomSurface(seed, folded=seed % 2 == 1, blending=blending)
    rng = np.random.default_rng(seed + 200)
    u = np.concatenate(([0.0, 1.0, -0.25, 1.5, 0.5, 0.5], rng.uniform(0.0, 1.0, 40)))
    curves = surface.isoCurves(u)
    assertSameBits(curves.coefficients, isoCurveCoefficientsFirstVersion(surface, u))
    assert curves.coefficients.flags.c_contiguous
    assertSameBits(surface.isoCurves(u[:1]).coefficients, isoCurveCoefficientsFirstVersion(surface, u[:1]))
    tMax = surface.knotsMm[-1]
    t = np.concatenate((surface.knotsMm, [-1.0, tMax + 2.0, np.nan], rng.uniform(0.0, tMax, 50)))
    patch, s = curves.patchAndLocal(t)
    first = np.clip(np.searchsorted(curves.knotsMm, t, side="right") - 1, 0, curves.patchCount - 1)
    assertSameBits(patch, first)
    assertSameBits(s, (t - curves.knotsMm[first]) / curves.lengthsMm[first])
    columns = np.arange(len(u))
    for arguments in ((3, t), (-1, t), (3, t[7]), (columns[:, None], t[None, :]), (columns, t[:len(u)]),
                      ([1, 2], t[7]), (columns[:5, None, None], t[:54].reshape(3, 18)[None])):
        for derivative in (False, True):
            method = curves.derivativeT if derivative else curves.evaluate
            assertSameBits(method(*arguments), isoCurvePointsFirstVersion(curves, *arguments, derivative),
                           f"{arguments[0]!r} derivative={derivative}")
    gathered = curves.coefficients[columns[:, None], patch[None, :]]  # (A, T, 4, 3)
    for coefficients, local in ((gathered, s[None, :]), (gathered[:, 0], s[3]), (gathered[0, 0], s), (gathered, s)):
        expected = np.asarray(local)[..., None]
        expected = (((coefficients[..., 3, :] * expected + coefficients[..., 2, :]) * expected
                     + coefficients[..., 1, :]) * expected + coefficients[..., 0, :])
        assertSameBits(hornerCubicPoints(coefficients, local), expected)


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_the_reference_curve_and_the_lines_are_the_first_versions_bit_for_bit(compiled, compiledSwitch, seed, folded,
                                                                             blending, mirrored, u0, normal):
    """referenceCurve, planeNormal, flattenReferenceCurve, transversalTangent and lineOrigins (on planes of
    coordinates, or compiled point by point) against their first versions: the same bits."""
    compiledSwitch(compiled)
    surface = randomSurface(seed, folded, blending, mirrored)
    flattened = flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8)
    reference = flattened.reference
    for actual, expected in zip((reference.t, reference.points_RAS, reference.normals_RAS),
                                referenceCurveFirstVersion(surface, u0, 0.2)):
        assertSameBits(actual, expected)
    assertSameBits(planeNormal(reference), pcaFrame(reference.points_RAS).axisA_RAS * (
        1 if pcaFrame(reference.points_RAS).axisA_RAS @ (reference.points_RAS[-1] - reference.points_RAS[0]) >= 0
        else -1))
    for actual, expected in zip(flattenReferenceCurve(reference), flattenReferenceCurveFirstVersion(reference)):
        assertSameBits(actual, expected)
    normal = flattened.planeNormal_RAS
    tangent = Flattening._unit(np.cross(normal, reference.normals_RAS[0]))
    towardU = np.subtract(*isoCurvePointsFirstVersion(reference.curves, [2, 1], reference.t[0]))
    assertSameBits(transversalTangent(reference, normal), tangent if tangent @ towardU >= 0 else -tangent)
    lines = lineOrigins(reference, flattened.reference2D, normal, 0.8)
    for actual, expected in zip((lines.t, lines.points_RAS, lines.points2D),
                                lineOriginsFirstVersion(reference, flattened.reference2D, normal, 0.8)):
        assertSameBits(actual, expected)


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_plane_check_and_level_crossings_are_the_first_versions(seed):
    """The kernels of _checkPlanesCutAcross (n . dS/dt / |dS/dt| on C_u0) and of lineOrigins' guarded Newton
    steps against np.sum(n * _unit(derivativeT)) and _guardedNewton on the first heights, bit for bit: steps from
    anywhere in brackets of any width, levels the curve does not reach, NaN levels, few and many iterations."""
    kernels = Backend.surfaceKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    rng = np.random.default_rng(seed)
    surface = randomSurface(seed, folded=True)
    curves = surface.isoCurves([0.4, 0.3, 0.5])
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    tMax = surface.knotsMm[-1]
    t = np.concatenate((surface.knotsMm, rng.uniform(0.0, tMax, 300)))
    along = np.empty(len(t))
    kernels.isoCurveAlongNormal(curves.coefficients, curves.innerKnotsMm, curves.knotsMm, curves.lengthsMm, t,
                                normal, along)
    assertSameBits(along, np.sum(normal * Flattening._unit(isoCurvePointsFirstVersion(curves, 0, t, True)), axis=-1))
    heightAndSlope = firstVersionHeights(curves, normal)
    count = 400
    low = rng.uniform(0.0, tMax, count)
    high = np.minimum(low + rng.uniform(0.0, tMax / 2, count), tMax)
    start = low + rng.uniform(0.0, 1.0, count) * (high - low)
    inside = low + rng.uniform(0.0, 1.0, count) * (high - low)  # most levels reached inside the bracket
    level = heightAndSlope(None, np.where(rng.random(count) < 0.7, inside, rng.uniform(0.0, tMax, count)))[0]
    level += rng.normal(0.0, 1.0, count) * (rng.random(count) < 0.2)
    level[:5] = np.nan
    lowSign = np.sign(heightAndSlope(None, low)[0] - level)
    bracketed = lowSign * np.sign(heightAndSlope(None, high)[0] - level) < 0
    assert bracketed.sum() > count // 4 and (~bracketed).sum() > count // 10
    heights = np.ascontiguousarray(curves.heightCoefficients(normal)[0])
    for iterations in (1, 3, 40):
        expected = [start.copy(), low.copy(), high.copy()]
        Flattening._guardedNewton(heightAndSlope, expected[0], level, expected[1], expected[2], lowSign, bracketed,
                                  1e-10, iterations)
        actual = [start.copy(), low.copy(), high.copy()]
        kernels.isoCurveLevelCrossings(heights, curves.innerKnotsMm, curves.knotsMm[:-1], 1.0 / curves.lengthsMm,
                                       level, actual[1], actual[2], lowSign, bracketed, 1e-10, iterations, actual[0])
        for name, a, b in zip(("t", "low", "high"), actual, expected):
            assertSameBits(a, b, f"{name} after {iterations}")


def test_a_reference_curve_without_tangent_planes_is_refused_on_both_paths(compiled):
    """Two straight curves along one line: a surface with no tangent plane, its normals 0 / 0 on both paths."""
    line = np.column_stack([np.linspace(0.0, 10.0, 11), np.zeros(11), np.zeros(11)])
    surface = CoonsSurface([line, line + [5.0, 0.0, 0.0]])
    with pytest.raises(CurvedSectionsError, match=r"no tangent plane at M_0 \(0.0 mm along the reference curve"):
        referenceCurve(surface, 0.5, 0.25)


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
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast")  # the numpy path on a line of NaN only
def test_the_compiled_raster_in_blocks_of_any_width_is_the_numpy_paths(monkeypatch, seed, lines, stepMm):
    """rasterColumns on lines made for its edges, in blocks of columns of several widths, against the numpy
    path bit for bit, and its pixels against _rasterReference's: lines rising and falling, samples at the same
    y, samples at pixel centres, many samples a pixel or pixels a sample, NaN ends, fewer than 2 finite
    samples. Lines going back, which the kernel takes the first version's way: bit for bit against
    _rasterReference too. (On the grid, np.interp on a falling line reversed takes a pixel at a sample from the
    sample, where the fast paths interpolate to it, and the last of samples at the same y, not the first.)"""
    kernels = Backend.flatteningKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    rng = np.random.default_rng(seed)
    lineY = linesOnAGrid(rng, 37, 80) if lines == "grid" else linesGoingBack(rng, 37, 80)
    cut_RAS = rng.normal(0.0, 10.0, lineY.shape + (3,))
    reference, covered, originY = _rasterReference(lineY, cut_RAS, stepMm, None)
    monkeypatch.setattr(Flattening, "USE_COMPILED", False)
    numpyPath = Flattening._raster(lineY, cut_RAS, stepMm, None)
    np.testing.assert_array_equal(numpyPath[1], covered)
    assert numpyPath[2] == originY and covered.sum() > 100
    ys = originY + np.arange(len(covered)) * stepMm
    for widths in ([37], [1, 2, 5, 29], [16, 16, 5]):
        mapping, compiledCovered = np.empty_like(reference), np.empty_like(covered)
        for start, stop in zip(np.cumsum([0, *widths[:-1]]), np.cumsum(widths)):
            kernels.rasterColumns(lineY, cut_RAS, ys, int(start), int(stop), mapping, compiledCovered)
        np.testing.assert_array_equal(compiledCovered, covered)
        assert np.array_equal(mapping, numpyPath[0], equal_nan=True)
        assert lines == "grid" or np.array_equal(mapping, reference, equal_nan=True)


def test_one_thread_and_several_give_the_same_flattening(compiled, monkeypatch):
    surface = randomSurface(3)
    monkeypatch.setattr(Flattening, "_THREADED_POINTS", 0)
    monkeypatch.setattr(Flattening, "_BLOCK_POINTS", 1 << 12)  # many blocks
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
def test_the_compiled_kernels_give_the_numpy_paths_flattening_bit_for_bit(monkeypatch, seed, folded, blending,
                                                                          mirrored, u0, normal):
    if Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    surface = randomSurface(seed, folded, blending, mirrored)
    flattenings, calls = [], []
    for compiled in (False, True):
        monkeypatch.setattr(Flattening, "USE_COMPILED", compiled)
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
    for name in ("cut_RAS", "lineY", "mapping_RAS", "covered", "lineX", "reference2D"):
        np.testing.assert_array_equal(getattr(compiledPath, name), getattr(numpyPath, name), err_msg=name)
    assert (compiledPath.originXMm, compiledPath.originYMm) == (numpyPath.originXMm, numpyPath.originYMm)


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
    monkeypatch.setattr(Flattening, "USE_COMPILED", False)
    _, sigma, valid = Flattening._searchCuts(*arguments)
    monkeypatch.setattr(Flattening, "USE_COMPILED", True)
    monkeypatch.setattr(Flattening, "_THREADED_POINTS", 0)
    previous = Threads.threadCount()
    try:
        for chunk, perThread, threads in ((1, 1, 1), (3, 5, 2), (16, 2, 3), (1000, 1, 2)):
            monkeypatch.setattr(kernels, "CUT_CHUNK", chunk)
            monkeypatch.setattr(Flattening, "_SEARCH_BLOCKS_PER_THREAD", perThread)
            Threads.setThreadCount(threads)
            _, compiledSigma, compiledValid = Flattening._searchCuts(*arguments)
            np.testing.assert_array_equal(compiledValid, valid)
            np.testing.assert_array_equal(compiledSigma[valid], sigma[valid])
    finally:
        Threads.setThreadCount(previous)


def test_the_cut_search_edges_are_met():
    """edgeSurfaces' cases do reach the edges they are named after."""
    cases = {case.id: case.values for case in edgeSurfaces()}
    for name, (surface, u0, normal) in cases.items():
        flattened = flattenSurface(surface, u0=u0, normal_RAS=normal, stepMm=0.7)
        curves = surface.isoCurves(flattened.u)
        search, sigma, valid = Flattening._searchCuts(surface, flattened.lines, flattened.planeNormal_RAS,
                                                      flattened.u, flattened.referenceColumn, flattened.stepMm, curves)
        if name == "ends-on-planes":  # the first plane cuts every iso-curve at its start, snapped onto it
            assert valid[0].all() and (sigma[0] == 0.0).all()
        elif name == "uncut-iso-curves":
            assert (~valid.any(axis=0)).sum() > 100


@pytest.mark.parametrize("seed, folded, blending, mirrored, u0, normal", flatteningCases())
def test_the_compiled_cut_points_ends_give_the_raster_shape_of_nanmin_and_nanmax(monkeypatch, seed, folded, blending,
                                                                                mirrored, u0, normal):
    if Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    monkeypatch.setattr(Flattening, "USE_COMPILED", True)
    results = []
    original = Flattening.cutPoints
    monkeypatch.setattr(Flattening, "cutPoints", lambda *arguments: results.append(original(*arguments)) or results[-1])
    flattened = flatteningOrSkip(randomSurface(seed, folded, blending, mirrored), u0=u0, normal_RAS=normal, stepMm=0.8)
    _, distances, ends = results[-1]
    known = ~np.isnan(flattened.lineY)
    np.testing.assert_array_equal(ends[:, 0], np.argmax(known, axis=1))
    np.testing.assert_array_equal(ends[:, 1], known.shape[1] - 1 - np.argmax(known[:, ::-1], axis=1))
    for stepMm in (flattened.stepMm, 0.37, 1.3):
        assert (Flattening._rasterShape(flattened.lineY, stepMm, None, ends)
                == Flattening._rasterShape(flattened.lineY, stepMm, None))


def test_the_numpy_path_runs_where_the_compiled_kernels_are_off(monkeypatch):
    monkeypatch.setattr(Flattening, "USE_COMPILED", False)
    assert Flattening._compiledKernels() is None
    code = ("from CurvedSectionsLib.compute import Backend; from CurvedSectionsLib.geometry import Flattening; "
            "print(Flattening._compiledKernels(), Backend.flatteningKernels())")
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


# --- The flattening's small steps, fused or on Python floats --------------------------------------

def awkwardVectors(rng, count: int) -> np.ndarray:
    """(count, 3, 3) random vectors, some with zeros of either sign and coordinates equal by rounding."""
    vectors = rng.normal(size=(count, 3, 3))
    vectors[1::4][rng.random((len(vectors[1::4]), 3, 3)) < 0.4] = 0.0
    negative = vectors[2::4]
    negative[rng.random(negative.shape) < 0.4] = -0.0
    vectors[3::4] = np.round(vectors[3::4], 1)
    return vectors


def test_the_cross_angle_on_python_floats_is_tangential_angles_bit_for_bit():
    for first, second, normal in awkwardVectors(np.random.default_rng(7), 4000):
        assertSameBits(Flattening._tangentialAngleOfVectors(first, second, normal),
                       Flattening._tangentialAngle(first, second, normal))


@pytest.mark.parametrize("seed", range(4))
def test_the_line_check_refuses_where_the_unit_chords_sine_is_small(seed):
    """_checkLinesCrossReference's sine written out: the first bad chord of _unit(np.diff(...))[:, 0]."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        angles = rng.uniform(-0.2, 0.2, 40) + rng.choice([0.0, np.pi / 2 - 0.1, np.pi / 2 - 0.0999], 40,
                                                          p=[0.96, 0.02, 0.02])
        steps = np.column_stack((np.cos(angles), np.sin(angles))) * rng.uniform(1e-3, 1e3)
        points2D = np.concatenate(([[0.0, 0.0]], np.cumsum(steps, axis=0)))
        bad = np.flatnonzero(Flattening._unit(np.diff(points2D, axis=0))[:, 0] < Flattening.MINIMUM_LINE_SINE)
        if len(bad):
            with pytest.raises(CurvedSectionsError, match=f"at M_{bad[0]} "):
                Flattening._checkLinesCrossReference(points2D, 1.0)
        else:
            Flattening._checkLinesCrossReference(points2D, 1.0)


def test_the_compiled_centered_points_are_numpys_bit_for_bit():
    kernels = Backend.flatteningKernels()
    if kernels is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    rng = np.random.default_rng(3)
    for count in (1, 2, 3, 7, 100, 2077, 50_001):
        points = rng.normal(size=(count, 3)) * 80.0 + rng.normal(size=3) * 500.0
        if count == 7:
            points[:, 1] = -0.0  # the sum from +0.0, as numpy's
        centered = np.empty(points.shape)
        kernels.centeredPoints(points, centered)
        assertSameBits(centered, points - points.mean(axis=0))


def test_the_blocks_run_once_each_on_the_calling_thread_and_the_pools(monkeypatch):
    import threading
    import time

    monkeypatch.setattr(Flattening, "_THREADED_POINTS", 0)
    previous = Threads.threadCount()
    try:
        Threads.setThreadCount(3)
        done, lock = [], threading.Lock()

        def work(block):
            time.sleep(0.002)
            with lock:
                done.append((block, threading.current_thread()))
        Flattening._runBlocks(work, list(range(40)), 1)
        assert sorted(block for block, _ in done) == list(range(40))
        threads = {thread for _, thread in done}
        assert threading.current_thread() in threads and 1 < len(threads) <= 3

        def failing(block):
            if block == 5:
                raise ValueError("block 5")
        with pytest.raises(ValueError, match="block 5"):
            Flattening._runBlocks(failing, list(range(40)), 1)
        Threads.setThreadCount(1)
        done.clear()
        Flattening._runBlocks(work, list(range(5)), 1)
        assert [block for block, _ in done] == list(range(5))
        assert {thread for _, thread in done} == {threading.current_thread()}
    finally:
        Threads.setThreadCount(previous)


@pytest.mark.parametrize("seed, folded", [(1, False), (2, True), (4, False), (8, True)])
def test_the_lines_y_are_the_distances_from_the_line_starts_either_way(monkeypatch, seed, folded):
    """cutPoints' lineY on both paths and in both directions (flattenings made here all have their rows along
    decreasing u): the line starts plus or minus the distances of the numpy path, NaN signs included."""
    surface = randomSurface(seed, folded)
    flattening = flatteningOrSkip(surface, u0=0.4, stepMm=0.7)
    curves = surface.isoCurves(flattening.u)
    search, sigma, valid = Flattening._searchCuts(surface, flattening.lines, flattening.planeNormal_RAS,
                                                  flattening.u, flattening.referenceColumn, 0.7, curves)
    starts = flattening.lines.points2D[:, 1]
    monkeypatch.setattr(Flattening, "USE_COMPILED", False)
    _, distances, _ = Flattening.cutPoints(curves, search, sigma, valid, flattening.lines, flattening.referenceColumn,
                                           np.zeros(len(starts)))  # 0 + d: d, but for the sign of a zero
    assert np.isnan(distances).any() or folded
    for along in (True, False):
        expected = np.add(starts[:, None], distances) if along else np.subtract(starts[:, None], distances)
        for compiled in (False, True):
            if compiled and Backend.flatteningKernels() is None:
                continue
            monkeypatch.setattr(Flattening, "USE_COMPILED", compiled)
            cut_RAS, lineY, ends = Flattening.cutPoints(curves, search, sigma.copy(), valid.copy(), flattening.lines,
                                                        flattening.referenceColumn, starts, along)
            assertSameBits(lineY, expected, f"compiled {compiled}, along increasing u {along}")
            assertSameBits(cut_RAS, flattening.cut_RAS)


# --- The benchmark ----------------------------------------------------------------------------

def test_the_free_form_benchmark_runs_and_prints_its_tables():
    """tools/benchmarkFreeform.py --quick (a smoke run, part of `make bench`) keeps working."""
    script = Path(__file__).resolve().parents[1] / "tools" / "benchmarkFreeform.py"
    completed = subprocess.run([sys.executable, str(script), "--quick", "--repeats", "1"], capture_output=True,
                               text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    for heading in ("Free-form section update, stages", "flattening: plane cuts", "flattening: raster",
                    "FULL UPDATE", "u0 changed (surface reused)", "descending aorta", "aorta tree",
                    "Issue 8's targets", "update while a point is dragged"):
        assert heading in completed.stdout
