"""The vectorized free-form paths against the implementations they replaced, kept as references.

IsoCurves (the surface as polynomials along its iso-curves) against CoonsSurface.evaluate; the flattening's
reference curve and lines against their first versions (to round-off: flatteningCases.ROUND_OFF); the finite
differences of the distortion map and the fold check against their first (np.roll, np.cross) versions, bit for
bit. On random surfaces: smooth ones, folded ones whose planes cut iso-curves several times, lines in either
direction, both blendings, several reference curves and plane normals (flatteningCases). The flattening's cut
search, cut points and raster: test_FlatteningCuts.py.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry import CoonsSurface as coonsModule
from CurvedSectionsLib.sampling import Sampling
from CurvedSectionsLib.geometry.CoonsSurface import (
    BLENDING_POLYNOMIALS, BLENDINGS, CoonsSurface, NaturalCubicSpline, foldWarnings, hornerCubicPoints,
)
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.flattening.CutSearch import CutSearch, cutTolerance, guardedNewton
from CurvedSectionsLib.geometry.flattening.Lines import lineOrigins
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import (
    crossAngleRad, flattenReferenceCurve, neighboursInU, planeNormal, referenceCurve, tangentialAngle,
    transversalTangent, unit,
)
from CurvedSectionsLib.geometry.Mapping import mappingDerivatives
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame
from flatteningCases import (  # noqa: F401 (compiled: a fixture)
    assertClose, compiled, extentOf, flatteningCases, flatteningOrSkip, randomSurface,
)
from test_FreeformFastPaths import turnedQuadCountsReference  # the fold check as first written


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
    low, high = neighboursInU(u0)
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
    turning = tangentialAngle(chords[:-1], chords[1:], reference.normals_RAS[1:-1])
    headings = np.concatenate(([0.0], np.cumsum(turning)))
    steps = np.linalg.norm(chords, axis=1)[:, None] * np.column_stack((np.cos(headings), np.sin(headings)))
    return np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0))), turning


def firstVersionHeights(curves, normal):
    """The heights n . S and slopes along iso-curve 0 as lineOrigins first took them (CutSearch, its patchOf)."""
    search = CutSearch(curves, normal, np.array([0.0, 1.0]))
    return lambda indices, at: search.heightAndSlope(np.zeros(len(at), dtype=np.int64), search.patchOf(at), at)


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
    t = guardedNewton(firstVersionHeights(reference.curves, normal), (1 - weight) * low + weight * high,
                      level, low, high, lowSign, bracketed, cutTolerance(levels), 40)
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
def test_the_reference_curve_and_the_lines_are_the_first_versions(compiled, compiledSwitch, seed, folded,
                                                                  blending, mirrored, u0, normal):
    """referenceCurve, planeNormal, flattenReferenceCurve, transversalTangent, crossAngleRad and lineOrigins
    (on numpy or compiled point by point) against their first versions (np.cross, np.linalg.norm on (J, 3)
    points, pcaFrame), to round-off."""
    compiledSwitch(compiled)
    surface = randomSurface(seed, folded, blending, mirrored)
    flattened = flatteningOrSkip(surface, u0=u0, normal_RAS=normal, stepMm=0.8)
    reference = flattened.reference
    tMax, extent = surface.knotsMm[-1], extentOf(reference.points_RAS)
    for actual, expected, scale in zip((reference.t, reference.points_RAS, reference.normals_RAS),
                                       referenceCurveFirstVersion(surface, u0, 0.2), (tMax, extent, 1.0)):
        assertClose(actual, expected, scale)
    frameAxis = pcaFrame(reference.points_RAS).axisA_RAS
    assertClose(planeNormal(reference),
                frameAxis * (1 if frameAxis @ (reference.points_RAS[-1] - reference.points_RAS[0]) >= 0 else -1))
    points2D, turning = flattenReferenceCurve(reference)
    expectedPoints2D, expectedTurning = flattenReferenceCurveFirstVersion(reference)
    assertClose(points2D, expectedPoints2D, extent)
    assertClose(turning, expectedTurning)
    normal = flattened.planeNormal_RAS
    tangent = unit(np.cross(normal, reference.normals_RAS[0]))
    towardU = np.subtract(*isoCurvePointsFirstVersion(reference.curves, [2, 1], reference.t[0]))
    assertClose(transversalTangent(reference, normal), tangent if tangent @ towardU >= 0 else -tangent)
    assertClose(crossAngleRad(reference, normal), tangentialAngle(reference.points_RAS[1] - reference.points_RAS[0],
                                                                  transversalTangent(reference, normal),
                                                                  reference.normals_RAS[0]))
    lines = lineOrigins(reference, flattened.reference2D, normal, 0.8)
    for actual, expected, scale in zip((lines.t, lines.points_RAS, lines.points2D),
                                       lineOriginsFirstVersion(reference, flattened.reference2D, normal, 0.8),
                                       (tMax, extent, extent)):
        assertClose(actual, expected, scale)


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_plane_check_and_level_crossings_are_the_first_versions(seed):
    """The kernels of checkPlanesCutAcross (n . dS/dt / |dS/dt| on C_u0) and of lineOrigins' guarded Newton
    steps against np.sum(n * unit(derivativeT)) and guardedNewton on the first heights, to round-off: steps from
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
    assertClose(along, np.sum(normal * unit(isoCurvePointsFirstVersion(curves, 0, t, True)), axis=-1))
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
        guardedNewton(heightAndSlope, expected[0], level, expected[1], expected[2], lowSign, bracketed, 1e-10,
                      iterations)
        actual = [start.copy(), low.copy(), high.copy()]
        kernels.isoCurveLevelCrossings(heights, curves.innerKnotsMm, curves.knotsMm[:-1], 1.0 / curves.lengthsMm,
                                       level, actual[1], actual[2], lowSign, bracketed, 1e-10, iterations, actual[0])
        for name, a, b in zip(("t", "low", "high"), actual, expected):
            assertClose(a, b, tMax, f"{name} after {iterations}")


def test_a_reference_curve_without_tangent_planes_is_refused_on_both_paths(compiled):
    """Two straight curves along one line: a surface with no tangent plane, its normals 0 / 0 on both paths."""
    line = np.column_stack([np.linspace(0.0, 10.0, 11), np.zeros(11), np.zeros(11)])
    surface = CoonsSurface([line, line + [5.0, 0.0, 0.0]])
    with pytest.raises(CurvedSectionsError, match=r"no tangent plane at M_0 \(0.0 mm along the reference curve"):
        referenceCurve(surface, 0.5, 0.25)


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
                    "FULL UPDATE", "u0 changed (surface reused)", "descending aorta", "aorta tree",
                    "Issues 8's and 21's targets", "update while a point is dragged", "CPU time by stage",
                    "the refined section once the point is released"):
        assert heading in completed.stdout
