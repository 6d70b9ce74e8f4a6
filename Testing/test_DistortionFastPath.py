"""The fast paths of the distortion map and summary against the implementations they replaced, kept as
references (Distortion.distortionMapsReference, distortionSummaryReference).

Each comparison runs on the compiled kernels (DistortionKernels, skipped where numba is unavailable)
and on the numpy path: on random mappings (smooth and rough, with NaN pixels, NaN or infinite coordinates,
uncovered pixels, images of 1 and 2 rows or columns, float32) and on real flattened Coons surfaces. The maps
must be equal bit for bit (NaN where the reference has NaN), the summaries equal number for number; the
95th percentile equal to np.percentile's on random values, ties, small counts and values that defeat its
sample.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry import Distortion
from CurvedSectionsLib.sampling import Sampling
from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Distortion import (
    distortionMaps, distortionMapsReference, distortionSummary, distortionSummaryReference, percentileOfFinite,
)
from CurvedSectionsLib.geometry.flattening.Flatten import distanceToReferenceMm, flattenSurface
from CurvedSectionsLib.geometry.Mapping import centralDifferences, mappingDerivatives

SHAPES = [(60, 70), (1, 6), (6, 1), (1, 1), (2, 2), (2, 9), (9, 2), (3, 3), (37, 130), (130, 3), (0, 5), (5, 0)]


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request, monkeypatch):
    """Distortion on its numpy path, then on its compiled kernels (skipped where numba is unavailable)."""
    if request.param and Backend.distortionKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    monkeypatch.setattr(Distortion, "USE_COMPILED", request.param)
    return request.param


@pytest.fixture
def kernelCalls(compiled, monkeypatch):
    """Names of the compiled kernels called (empty on the numpy path, which must call none)."""
    calls = []
    kernels = Backend.distortionKernels()
    if kernels is not None:
        for name in ("distortionRows", "summaryValues"):
            original = getattr(kernels, name)
            monkeypatch.setattr(kernels, name, lambda *arguments, original=original, name=name:
                                calls.append(name) or original(*arguments))
    return calls


def randomMapping(seed: int, shape, rough: bool = False, dtype=np.float64):
    """(rows, columns, 3) points of a random smooth surface (rough: noise of the size of the steps), with NaN
    pixels, a few NaN or infinite single coordinates, and covered = finite pixels with some flipped."""
    rng = np.random.default_rng(seed)
    rows, columns = shape
    j, i = np.meshgrid(np.arange(rows, dtype=float), np.arange(columns, dtype=float), indexing="ij")
    mapping = np.stack([i * rng.uniform(0.2, 1.5) + 3.0 * np.sin(j * rng.uniform(0.01, 0.3)),
                        j * rng.uniform(0.2, 1.5) + 2.0 * np.cos(i * rng.uniform(0.01, 0.3)),
                        10.0 * np.sin(i * rng.uniform(0.01, 0.2) + j * rng.uniform(0.01, 0.2))], axis=-1)
    mapping += rng.normal(0.0, 0.5 if rough else 1e-3, mapping.shape)
    mapping[rng.random(shape) < 0.15] = np.nan
    if rows > 4 and columns > 4:
        mapping[rng.integers(rows), :] = np.nan  # a whole row and a whole column off the surface
        mapping[:, rng.integers(columns)] = np.nan
    single = rng.random(mapping.shape) < 0.01  # a coordinate alone NaN or infinite
    mapping[single] = rng.choice([np.nan, np.inf, -np.inf], size=int(single.sum()))
    if mapping.size and rng.random() < 0.5:
        mapping[tuple(rng.integers(shape)) + (0,)] = 1e300  # differences that overflow to infinity
    covered = np.all(np.isfinite(mapping), axis=-1)
    covered ^= rng.random(shape) < 0.05
    return mapping.astype(dtype), covered


def assertMapsEqual(fast, reference):
    assert fast.dtype == reference.dtype and fast.shape == reference.shape
    np.testing.assert_array_equal(fast, reference)  # NaN where the reference has NaN, the rest bit for bit


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("shape", SHAPES)
def test_distortion_maps_are_those_of_the_first_version_bit_for_bit(compiled, kernelCalls, seed, shape):
    mapping, covered = randomMapping(seed, shape, rough=seed % 2 == 1)
    with np.errstate(over="ignore", invalid="ignore"):
        for stepMm in (1.0, 0.4, 0.3):
            assertMapsEqual(distortionMaps(mapping, covered, stepMm), distortionMapsReference(mapping, covered, stepMm))
    assert ("distortionRows" in kernelCalls) == (compiled and mapping.size > 0)


@pytest.mark.parametrize("shape", [(40, 30), (1, 5), (2, 2)])
def test_float32_and_odd_inputs_give_the_first_versions_maps(compiled, shape):
    mapping, covered = randomMapping(7, shape)
    with np.errstate(over="ignore", invalid="ignore"):
        for stepMm in (0.4, np.float64(0.4), np.float32(0.4)):  # float32 mapping: float32 or float64 maps
            assertMapsEqual(distortionMaps(mapping.astype(np.float32), covered, stepMm),
                            distortionMapsReference(mapping.astype(np.float32), covered, stepMm))
        transposed = np.ascontiguousarray(mapping.transpose(1, 0, 2)).transpose(1, 0, 2)  # not C-contiguous
        assertMapsEqual(distortionMaps(transposed, covered, 0.4), distortionMapsReference(mapping, covered, 0.4))
        assertMapsEqual(distortionMaps(mapping, covered.astype(np.uint8) == 1, 0.4),
                        distortionMapsReference(mapping, covered, 0.4))


def test_several_threads_and_blocks_give_the_same_maps_and_summaries(compiled, monkeypatch):
    mapping, covered = randomMapping(3, (97, 53))
    with np.errstate(over="ignore", invalid="ignore"):
        reference = distortionMapsReference(mapping, covered, 0.5)
    distance = np.random.default_rng(3).uniform(0.0, 20.0, covered.shape)
    summary = distortionSummaryReference(reference, distance, 6.0)
    monkeypatch.setattr(Distortion, "_THREADED_PIXELS", 1)
    previous = Threads.threadCount()
    try:
        for threads in (1, 2, 3):
            Threads.setThreadCount(threads)
            for blockPixels in (1, 53, 500, 1 << 20):  # numpy path: rows one by one up to the whole image
                monkeypatch.setattr(Distortion, "BLOCK_PIXELS", blockPixels)
                monkeypatch.setattr(Distortion, "_THREADED_BLOCK_PIXELS", blockPixels)  # compiled path: blocks
                with np.errstate(over="ignore", invalid="ignore"):
                    assertMapsEqual(distortionMaps(mapping, covered, 0.5), reference)
            assert distortionSummary(reference, distance, 6.0) == summary  # values of 1 to 3 blocks of rows
        Threads.setThreadCount(1)  # called on Sampling's only thread: computed there, not queued behind itself
        computed = Threads.pool().submit(distortionMaps, mapping, covered, 0.5).result(timeout=120)
        assertMapsEqual(computed, reference)
    finally:
        Threads.setThreadCount(previous)


def coonsSurfaces():
    """A half cylinder (developable), a sphere cap and a twisted, widening tube of half circles."""
    angles = np.linspace(0, np.pi, 300)
    cylinder = CoonsSurface([np.column_stack([40 * np.cos(angles), 40 * np.sin(angles), np.full_like(angles, z)])
                             for z in (0.0, 30.0, 70.0)])
    longitude = np.linspace(np.deg2rad(-40), np.deg2rad(40), 200)
    cap = CoonsSurface([np.column_stack([50 * np.cos(latitude) * np.cos(longitude),
                                         50 * np.cos(latitude) * np.sin(longitude),
                                         np.full_like(longitude, 50 * np.sin(latitude))])
                        for latitude in np.deg2rad([-25, -8, 8, 25])])
    tube = []
    for index, fraction in enumerate(np.linspace(0.0, 1.0, 5)):
        radius = 30.0 * (1.0 + 0.08 * np.sin(2 * np.pi * fraction))
        turned = np.linspace(0.0, np.pi, 40) + 0.1 * np.sin(np.pi * fraction)
        curve = np.column_stack([10 * np.sin(np.pi * fraction) + radius * np.cos(turned), radius * np.sin(turned),
                                 np.full_like(turned, 100.0 * fraction)])
        tube.append(curve if index % 2 == 0 else curve[::-1])
    return {"cylinder": cylinder, "cap": cap, "tube": CoonsSurface(tube)}


@pytest.fixture(scope="module")
def flattenedSurfaces():
    surfaces = coonsSurfaces()
    return {(name, u0, stepMm): flattenSurface(surface, u0=u0, stepMm=stepMm)
            for name, surface in surfaces.items() for u0, stepMm in ((0.5, 1.0), (0.2, 0.7))}


def test_real_flattened_mappings_give_the_first_versions_maps_and_summaries(compiled, kernelCalls,
                                                                            flattenedSurfaces):
    assert not all(flattened.covered.all() for flattened in flattenedSurfaces.values())
    for flattened in flattenedSurfaces.values():
        mapping, covered = flattened.mapping_RAS, flattened.covered
        assert covered.any()
        maps = distortionMaps(mapping, covered, flattened.stepMm)
        assertMapsEqual(maps, distortionMapsReference(mapping, covered, flattened.stepMm))
        distance = distanceToReferenceMm(flattened)
        for bandMm in (0.0, 2.5, 10.0, 1e9, -1.0):  # -1: an empty band
            assert distortionSummary(maps, distance, bandMm) == distortionSummaryReference(maps, distance, bandMm)
        for rows, columns in ((slice(0, 1), slice(None)), (slice(None), slice(3, 5)), (slice(4, 6), slice(2, 3))):
            part = np.ascontiguousarray(mapping[rows, columns])  # tiny images cut from real ones
            partCovered = np.ascontiguousarray(covered[rows, columns])
            assertMapsEqual(distortionMaps(part, partCovered, flattened.stepMm),
                            distortionMapsReference(part, partCovered, flattened.stepMm))
    assert ({"distortionRows", "summaryValues"} <= set(kernelCalls)) == compiled


def test_the_logic_summary_keeps_its_layout(flattenedSurfaces):
    flattened = flattenedSurfaces["cap", 0.5, 1.0]
    maps = distortionMaps(flattened.mapping_RAS, flattened.covered, flattened.stepMm)
    summary = distortionSummary(maps, distanceToReferenceMm(flattened), -1.0)
    assert list(summary) == [*Distortion.DISTORTION_COMPONENTS, "bandMm"] and summary["bandMm"] == -1.0
    for name in Distortion.DISTORTION_COMPONENTS:
        assert list(summary[name]) == ["band", "overall"] and summary[name]["band"] is None
        assert list(summary[name]["overall"]) == ["mean", "p95", "max"]
        assert all(type(value) is float for value in summary[name]["overall"].values())


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("shape", SHAPES)
def test_distortion_summaries_are_those_of_the_first_version(compiled, kernelCalls, seed, shape):
    rng = np.random.default_rng(seed)
    mapping, covered = randomMapping(seed, shape, rough=True)
    with np.errstate(over="ignore", invalid="ignore"):
        maps = distortionMapsReference(mapping, covered, 0.5)
    if seed % 3 == 2:
        maps = np.round(maps, 1)  # ties
    distance = rng.uniform(0.0, 20.0, shape)
    distance[rng.random(shape) < 0.05] = np.nan
    for bandMm in (-1.0, 0.0, 5.0, 10.0, 30.0):
        assert distortionSummary(maps, distance, bandMm) == distortionSummaryReference(maps, distance, bandMm)
    if compiled and maps.size:
        assert "summaryValues" in kernelCalls
    for oddMaps, oddDistance in ((maps.astype(np.float32), distance),  # the numpy path for these
                                 (maps, np.broadcast_to(distance[:, :1], shape)),
                                 (np.concatenate([maps, maps[..., :1]], axis=-1), distance)):
        assert distortionSummary(oddMaps, oddDistance, 10.0) == distortionSummaryReference(oddMaps, oddDistance, 10.0)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_95th_percentile_is_numpys(dtype):
    rng = np.random.default_rng(11)
    cases = [rng.normal(size=count) for count in (*range(1, 40), 100, 4095, 4096, 4097, 10000, 250000)]
    cases += [rng.integers(0, 5, size=20000).astype(float),  # many ties, around the ranks too
              np.full(9000, 2.5), np.arange(30000.0), np.arange(30000.0)[::-1].copy(),
              np.tile(np.r_[np.zeros(15), 1.0], 2000), np.tile(np.r_[1.0, np.zeros(15)], 2000),
              np.tile(np.r_[1.0, np.zeros(31)], 1000),  # half the sample the largest value, 3 % of all values
              np.exp(rng.normal(0, 10, 50000))]
    for values in cases:
        values = values.astype(dtype)
        for percent in (95, 50, 99.9, 0, 100):
            result = percentileOfFinite(values, percent)
            expected = np.percentile(values, percent)
            assert result == expected and type(result) is type(expected), (values.size, percent)


def test_the_sample_threshold_falls_back_to_all_values_when_it_is_too_high(monkeypatch):
    values = np.tile(np.r_[1.0, np.zeros(31)], 1000)  # half the sample is ones: its threshold, above the rank
    partitioned = []
    original = Distortion._adjacentOrderStatistics
    monkeypatch.setattr(Distortion, "_adjacentOrderStatistics",
                        lambda candidates, rank: partitioned.append(candidates.size) or original(candidates, rank))
    assert percentileOfFinite(values, 95) == np.percentile(values, 95)
    assert partitioned == [values.size]
    partitioned.clear()
    smooth = np.random.default_rng(2).random(100000)
    assert percentileOfFinite(smooth, 95) == np.percentile(smooth, 95)
    assert partitioned and partitioned[0] < smooth.size * 0.1  # the usual case: a few percent of the values


@pytest.mark.parametrize("shape", [(3, 40, 50), (3, 1, 7), (3, 7, 1), (3, 2, 2), (1, 5, 2), (4, 3, 6)])
def test_contiguous_central_differences_are_mapping_central_differences(shape):
    rng = np.random.default_rng(sum(shape))
    array = rng.normal(size=shape) * 30
    array[rng.random(shape) < 0.2] = np.nan
    array[rng.random(shape) < 0.02] = np.inf
    with np.errstate(over="ignore", invalid="ignore"):
        for dtype in (np.float64, np.float32):
            for axis in (1, 2):
                for stepMm in (1.0, 0.4):
                    typed = array.astype(dtype)
                    fast = Distortion._contiguousCentralDifferences(typed, axis, stepMm)
                    reference = centralDifferences(typed, axis, stepMm)
                    assert fast.dtype == reference.dtype
                    np.testing.assert_array_equal(fast, reference)


def test_mapping_derivatives_are_the_central_differences_of_both_axes():
    mapping, _ = randomMapping(5, (20, 30))
    with np.errstate(over="ignore", invalid="ignore"):
        alongJ, alongI = mappingDerivatives(mapping, 0.4)
        np.testing.assert_array_equal(alongJ, centralDifferences(mapping, 0, 0.4))
        np.testing.assert_array_equal(alongI, centralDifferences(mapping, 1, 0.4))


def test_the_numpy_path_runs_where_the_compiled_kernels_are_off(monkeypatch):
    monkeypatch.setattr(Distortion, "USE_COMPILED", False)
    assert Distortion._compiledKernels() is None
    code = ("import numpy as np; from CurvedSectionsLib.compute import Backend; from CurvedSectionsLib.geometry import Distortion; "
            "maps = Distortion.distortionMaps(np.zeros((3, 4, 3)), np.ones((3, 4), bool), 1.0); "
            "print(Distortion._compiledKernels(), Backend.distortionKernels(), maps.shape)")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                               env={**os.environ, "CURVED_SECTIONS_COMPILED": "0"})
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.split() == ["None", "None", "(3,", "4,", "3)"]


# --- The distortion overlay's colours (the module's view F, the web page and distortion-overlay.png) ----------

def test_the_overlay_colours_run_from_blue_through_green_to_red():
    table = Distortion.overlayColourTable()
    assert table.shape == (Distortion.OVERLAY_COLOURS, 3) and table.min() >= 0 and table.max() <= 1
    np.testing.assert_allclose(table[0], [0, 0, 1])
    np.testing.assert_allclose(table[-1], [1, 0, 0])
    np.testing.assert_allclose(table[len(table) // 2], [0.008, 1, 0], atol=0.01)  # green at the middle
    assert np.all(np.abs(np.diff(table, axis=0)) <= 4.0 / (len(table) - 1) + 1e-12)  # no jumps


def test_the_overlay_picture_blends_the_measure_over_the_image_and_leaves_the_rest_alone():
    maps = np.full((3, 4, 3), np.nan)
    angular = Distortion.DISTORTION_COMPONENTS.index("angularDistortion")
    maps[0, :, angular] = [1.0, 1.25, 1.5, 3.0]  # low end, middle, high end, beyond it
    maps[1, :2, angular] = 0.9  # below the range: its low colour
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    picture = Distortion.overlayPicture(grey, maps)
    assert picture.shape == (3, 4, 3) and picture.dtype == np.uint8

    def expected(g, colour):
        return np.rint(0.5 * g + 0.5 * 255 * np.array(colour))
    for column, colour in enumerate(([0, 0, 1], [0.008, 1, 0], [1, 0, 0], [1, 0, 0])):
        np.testing.assert_allclose(picture[0, column], expected(grey[0, column], colour), atol=1.5)
    np.testing.assert_allclose(picture[1, 0], expected(grey[1, 0], [0, 0, 1]), atol=1.5)
    assert np.all(picture[1, 2:] == grey[1, 2:, np.newaxis]) and np.all(picture[2] == grey[2, :, np.newaxis])
    # an RGB picture keeps its colours off the surface; another measure takes its own range
    rgb = np.stack([grey, grey // 2, 255 - grey], axis=-1)
    maps[2, 0, Distortion.DISTORTION_COMPONENTS.index("areaRatio")] = 0.5
    area = Distortion.overlayPicture(rgb, maps, "areaRatio")
    np.testing.assert_allclose(area[2, 0], np.rint(0.5 * rgb[2, 0] + 0.5 * 255 * np.array([0, 0, 1])), atol=1.5)
    assert np.all(area[0] == rgb[0])
    with pytest.raises(CurvedSectionsError, match=r"distortion map's size \(3, 4\)"):
        Distortion.overlayPicture(grey[:2], maps)
    with pytest.raises(CurvedSectionsError, match="unknown distortion measure 'shear'"):
        Distortion.overlayPicture(grey, maps, "shear")
