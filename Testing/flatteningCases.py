"""The random surfaces and flattenings the flattening's tests share (test_FlatteningFastPath.py,
test_FlatteningCuts.py, test_Flattening.py), the fixture that runs a test on both paths, and the comparisons to
round-off.

Tolerances of the flattening's comparisons (the compiled kernels and the numpy path do the same steps, not the
same roundings): lengths and points agree to ROUND_OFF = 1e-9 relative to the surface's extent (the largest
coordinate, at least 1 mm: 1e-7 mm on the 100 mm surfaces here), parameters t to 1e-9 relative to tMax, angles
to 1e-9 rad. Discrete decisions (whether a pixel is inside its line, whether a plane cuts an iso-curve) must
be the same but where their decision value lies within that tolerance of the threshold, where round-off can
tip them either way (assertCoveredAlike).
"""

import numpy as np
import pytest

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.geometry.flattening import Compiled
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.geometry.flattening.Raster import END_TOLERANCE_MM, raster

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
