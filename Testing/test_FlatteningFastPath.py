"""The vectorized free-form paths against the implementations they replaced, kept as references.

IsoCurves (the surface as polynomials along its iso-curves) against CoonsSurface.evaluate; the cut search
(PlaneCuts.transversalCuts) against transversalCutsReference (Testing/reference/flatteningReference.py), the
column-by-column search with its Newton steps on CoonsSurface.evaluate; the cut points, the distances along the
lines and the raster of flattenSurface against the same steps done the first way; the finite differences of the
distortion map and the fold check against their first (np.roll, np.cross) versions, bit for bit. On random
surfaces: smooth ones, folded ones whose planes cut iso-curves several times, lines in either direction, both
blendings, several reference curves and plane normals. Each comparison of the flattening runs twice: on the
compiled kernels (FlatteningKernels, skipped where numba is unavailable) and on the numpy path; and the two
paths' flattenings are compared with each other.

Tolerances of the flattening's comparisons (the compiled kernels and the numpy path do the same steps, not the
same roundings): lengths and points agree to ROUND_OFF = 1e-9 relative to the surface's extent (the largest
coordinate, at least 1 mm: 1e-7 mm on the 100 mm surfaces here), parameters t to 1e-9 relative to tMax, angles
to 1e-9 rad. Discrete decisions (whether a pixel is inside its line, whether a plane cuts an iso-curve) must
be the same but where their decision value lies within that tolerance of the threshold, where round-off can
tip them either way (assertCoveredAlike).
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry import CoonsSurface as coonsModule
from CurvedSectionsLib.geometry.flattening import Blocks, Compiled, Flatten, FoldedCuts, Lines, PlaneCuts
from CurvedSectionsLib.sampling import Sampling
from CurvedSectionsLib.geometry.CoonsSurface import (
    BLENDING_POLYNOMIALS, BLENDINGS, CoonsSurface, NaturalCubicSpline, foldWarnings, hornerCubicPoints,
)
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.flattening.CutSearch import CutSearch, cutTolerance, guardedNewton
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.geometry.flattening.Lines import lineOrigins
from CurvedSectionsLib.geometry.flattening.PlaneCuts import searchCuts, transversalCuts
from CurvedSectionsLib.geometry.flattening.Raster import END_TOLERANCE_MM, raster, rasterShape
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import (
    crossAngleRad, flattenReferenceCurve, neighboursInU, planeNormal, referenceCurve, tangentialAngle,
    transversalTangent, unit,
)
from CurvedSectionsLib.geometry.Mapping import mappingDerivatives
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame
from reference.flatteningReference import transversalCutsReference
from test_FreeformFastPaths import turnedQuadCountsReference  # the fold check as first written

SEEDS = range(12)
ROUND_OFF = 1e-9  # relative (module notes)


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request, monkeypatch):
    """Flattening on its numpy path, then on its compiled kernels (skipped where numba is unavailable)."""
    if request.param and Backend.flatteningKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    monkeypatch.setattr(Compiled, "USE_COMPILED", request.param)
    return request.param


def assertClose(actual, expected, scale=1.0, name=""):
    """Equal to ROUND_OFF relative to scale (at least 1), NaN where the other is NaN."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, name
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=ROUND_OFF * max(1.0, float(scale)), equal_nan=True,
                               err_msg=name)


def extentOf(points):
    """The largest finite |coordinate| of points: the scale of their round-off."""
    return float(np.max(np.abs(np.asarray(points)[np.isfinite(points)]), initial=1.0))


def assertCoveredAlike(covered, expected, lineY, ys, name="", marginMm=None):
    """covered equals expected but at pixels whose y lies within marginMm (ROUND_OFF relative to the lines'
    extent by default) of the threshold that decides them: their line's end, END_TOLERANCE_MM beyond its first
    or last sample."""
    covered, expected = np.asarray(covered), np.asarray(expected)
    assert covered.shape == expected.shape, name
    rows, columns = np.nonzero(covered != expected)
    if not len(rows):
        return
    lowest, highest = lineEnds(lineY)
    lowest, highest = lowest[columns], highest[columns]
    y = ys[rows]
    margin = ROUND_OFF * extentOf(lineY) if marginMm is None else marginMm
    atAnEnd = (np.abs(y - (lowest - END_TOLERANCE_MM)) <= margin) | (np.abs(y - (highest + END_TOLERANCE_MM)) <= margin)
    assert atAnEnd.all(), f"{name}: {int((~atAnEnd).sum())} pixels decided otherwise away from their line's ends"


def lineEnds(lineY):
    """(lower, higher) y of each line's first and last finite sample, NaN where it has fewer than 2."""
    known = np.isfinite(lineY)
    first, last = np.argmax(known, axis=1), lineY.shape[1] - 1 - np.argmax(known[:, ::-1], axis=1)
    ends = np.where(known.sum(axis=1)[:, None] >= 2, np.take_along_axis(lineY, np.column_stack((first, last)), 1),
                    np.nan)
    return ends.min(axis=1), ends.max(axis=1)


def numpyRaster(lineY, cut_RAS, stepMm):
    """Raster.raster on its numpy path (np.interp along each line), whatever the switch."""
    previous, Compiled.USE_COMPILED = Compiled.USE_COMPILED, False
    try:
        return raster(lineY, cut_RAS, stepMm, None)
    finally:
        Compiled.USE_COMPILED = previous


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
def test_iso_curves_and_their_points_are_the_first_versions_bit_for_bit(monkeypatch, compiled, seed, blending):
    """isoCurves (the compiled sums and the numpy path's rows of whole patches) and evaluate, derivativeT,
    patchAndLocal (on planes of coordinates, one iso-curve's table or whole patches gathered) as first written,
    on columns and t of every shape they take, t at the shared curves and outside [0, tMax] included."""
    if compiled and Backend.surfaceKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    monkeypatch.setattr(coonsModule, "USE_COMPILED", compiled)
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
def test_the_reference_curve_and_the_lines_are_the_first_versions(compiled, monkeypatch, seed, folded, blending,
                                                                  mirrored, u0, normal):
    """referenceCurve, planeNormal, flattenReferenceCurve, transversalTangent, crossAngleRad and lineOrigins
    (on numpy or compiled point by point) against their first versions (np.cross, np.linalg.norm on (J, 3)
    points, pcaFrame), to round-off."""
    monkeypatch.setattr(coonsModule, "USE_COMPILED", compiled)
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
