"""The fast sampling paths (numpy, and the compiled kernels where numba is installed) against the plain
float64 reference, and the caches of the ruled update."""

import numpy as np
import pytest
import slicer

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml import MrmlAdapters
from CurvedSectionsLib.sampling import Interpolation, Sampling, VtkCubic
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addVolumeFromArray, gridPolyData
from CurvedSectionsLib.geometry.RuledSurface import RuledSurfaceCache, ruledSurfaceGrid
from CurvedSectionsLib.sampling.Sampling import (INTERPOLATION_MODES, sampleArray, sampleRuledGrid, setThreadCount,
                                                 threadCount)
from reference.SamplingReference import sampleArrayReference


@pytest.fixture(params=[(1, False), (2, False), (1, True), (2, True)],
                ids=["1 thread numpy", "2 threads numpy", "1 thread compiled", "2 threads compiled"])
def threads(request, monkeypatch):
    """Thread count, with the numpy path or the compiled kernels (nearest and linear, where numba is installed)."""
    count, compiled = request.param
    if compiled and not Backend.available():
        pytest.skip(f"compiled sampling unavailable: {Backend.unavailableReason()}")
    previous = threadCount()
    setThreadCount(count)
    with Backend.compiledKernels(compiled):
        yield count
    setThreadCount(previous)


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of 1000 points, so that small tests cross many chunk (and thread) boundaries."""
    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", 1000)


def randomVolume(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    low, high = (0, 255) if dtype == np.uint8 else (-1000, 2000)
    return rng.integers(low, high, size=shape).astype(dtype)


def awkwardPoints(shape_KJI, count, seed=1):
    """Random points around and inside the volume, with NaN, voxel centres and exact footprint edges."""
    rng = np.random.default_rng(seed)
    size_IJK = np.array(shape_KJI[::-1], float)
    points = rng.uniform(-1.5, size_IJK + 0.5, size=(count, 3))
    points[::97] = np.nan
    points[1::13] = np.round(points[1::13])
    points[2::17, 0] = -0.5
    points[3::19, 1] = size_IJK[1] - 0.5
    return points


def assertMatchesReference(values, inside, reference, referenceInside, mode):
    assert values.dtype == reference.dtype and values.shape == reference.shape
    np.testing.assert_array_equal(inside, referenceInside)
    if mode == "nearest" or not np.issubdtype(values.dtype, np.floating):
        tolerance = 0 if mode == "nearest" else 1  # rounding of a float32 sum may differ by one unit
        np.testing.assert_allclose(values.astype(float), reference.astype(float), rtol=0, atol=tolerance)
    else:
        # numpy in float32: rounding, about 1e-7 of the range; cubic through VTK (16-bit integer volumes):
        # positions resolved to 1/65536 voxel, a few 1e-5 of the range where the values vary fastest.
        valueRange = float(np.ptp(reference[referenceInside])) if referenceInside.any() else 1.0
        relative = 1e-4 if mode == "cubic" else 1e-5
        np.testing.assert_allclose(values, reference, rtol=0, atol=relative * max(valueRange, 1.0))


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.float32, np.float64, np.int32])
@pytest.mark.parametrize("shape", [(7, 9, 11), (1, 5, 6), (3, 2, 4)])
def test_fast_path_equals_the_reference_on_random_volumes_and_awkward_points(threads, small_chunks, mode, dtype,
                                                                              shape):
    array = randomVolume(shape, dtype)
    points = awkwardPoints(shape, 5000)
    fill = 0 if dtype == np.uint8 else -5000
    for outputDtype in (np.float32, None, np.float64):
        values, inside = sampleArray(array, points, mode, fill, outputDtype)
        assertMatchesReference(values, inside, *sampleArrayReference(array, points, mode, fill, outputDtype), mode)


@pytest.mark.parametrize("useVtk", [True, False], ids=["VTK", "numpy"])
@pytest.mark.parametrize("dtype", [np.int16, np.uint8])
def test_cubic_through_vtk_and_through_numpy_both_match_the_reference(monkeypatch, compiledSwitch, small_chunks,
                                                                      useVtk, dtype):
    """With the compiled kernels off (which sample cubic themselves: test_CompiledSampling)."""
    compiledSwitch(False)
    monkeypatch.setattr(VtkCubic, "USE_VTK_CUBIC", useVtk)
    monkeypatch.setattr(VtkCubic, "VTK_CUBIC_MINIMUM_POINTS", 0)
    array = randomVolume((9, 10, 12), dtype)
    points = awkwardPoints(array.shape, 20000)
    values, inside = sampleArray(array, points, "cubic", 7)
    assertMatchesReference(values, inside, *sampleArrayReference(array, points, "cubic", 7), "cubic")
    origins = np.column_stack([np.linspace(-1, 12, 300), np.linspace(2, 8, 300), np.full(300, -0.6)])
    values, inside = sampleRuledGrid(array, origins, [0.02, 0.01, 0.5], 21, "cubic", 7)
    assertMatchesReference(values, inside, *sampleArrayReference(array, ruledPoints(origins, [0.02, 0.01, 0.5], 21),
                                                                 "cubic", 7), "cubic")


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_integer_output_is_rounded_and_clipped_like_the_reference(mode):
    array = randomVolume((6, 7, 8), np.int16) * 20  # values beyond the int8 range
    points = awkwardPoints(array.shape, 3000)
    values, inside = sampleArray(array, points, mode, 0, np.int8)
    assertMatchesReference(values, inside, *sampleArrayReference(array, points, mode, 0, np.int8), mode)
    if mode != "nearest":  # nearest casts as astype does; the interpolating modes clip to the type's range
        assert values.min() == -128 and values.max() == 127


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_a_large_smooth_int16_volume_matches_the_reference_to_float32_rounding(threads, mode):
    k, j, i = np.meshgrid(*(np.arange(n, dtype=float) for n in (40, 50, 60)), indexing="ij")
    array = (1000 * np.sin(i / 7) * np.cos(j / 5) + 3 * k).astype(np.int16)
    points = np.random.default_rng(2).uniform(-1, [61, 51, 41], size=(200_000, 3))
    values, inside = sampleArray(array, points, mode, -3000)
    assertMatchesReference(values, inside, *sampleArrayReference(array, points, mode, -3000), mode)


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_every_mode_returns_the_voxels_exactly_at_voxel_centres(threads, mode):
    array = randomVolume((8, 9, 10), np.int16)
    k, j, i = np.meshgrid(*[np.arange(n) for n in array.shape], indexing="ij")
    values, inside = sampleArray(array, np.stack([i, j, k], axis=-1).astype(float), mode)
    assert inside.all()
    np.testing.assert_array_equal(values, array)


def test_arrays_that_are_not_c_contiguous_are_read_in_place_or_from_a_copy():
    array = randomVolume((9, 10, 11), np.int16)
    points = awkwardPoints(array.shape, 2000)
    for view in (np.asfortranarray(array), randomVolume((9, 10, 22), np.int16)[:, :, ::2], array[::-1]):
        for mode in INTERPOLATION_MODES:
            assertMatchesReference(*sampleArray(view, points, mode, -1), *sampleArrayReference(view, points, mode, -1),
                                   mode)


def ruledPoints(origins, rowStep, rows):
    return origins[np.newaxis] + np.arange(rows)[:, np.newaxis, np.newaxis] * rowStep


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
@pytest.mark.parametrize("columns", [37, 2500])  # whole rows per chunk, or pieces of one row per chunk
def test_ruled_grid_sampling_equals_sampling_its_points(threads, small_chunks, mode, columns):
    array = randomVolume((20, 30, 40), np.int16)
    rng = np.random.default_rng(4)
    origins = np.column_stack([np.linspace(-2, 41, columns), 15 + 14 * np.sin(np.linspace(0, 6, columns)),
                               rng.uniform(-1, 3, columns)])
    rowStep = np.array([0.05, -0.1, 0.9])
    rows = 25
    valid = rng.random((rows, columns)) > 0.1
    values, inside = sampleRuledGrid(array, origins, rowStep, rows, mode, -7, valid=valid)
    expected, expectedInside = sampleArrayReference(array, ruledPoints(origins, rowStep, rows), mode, -7)
    expectedInside &= valid
    expected[~valid] = -7
    assertMatchesReference(values, inside, expected, expectedInside, mode)


def test_ruled_grid_sampling_reproduces_a_linear_field_and_cubic_a_quadratic_one():
    k, j, i = np.meshgrid(np.arange(12.0), np.arange(13.0), np.arange(14.0), indexing="ij")
    # Every point far enough inside for the cubic kernel's 4 x 4 x 4 taps.
    origins = np.column_stack([np.linspace(1, 10.9, 50), np.full(50, 3.3), np.linspace(1.2, 2, 50)])
    rowStep = np.array([0.01, 0.7, 0.8])
    points = ruledPoints(origins, rowStep, 10)
    x, y, z = np.moveaxis(points, -1, 0)
    values, inside = sampleRuledGrid(2 * i - 3 * j + 0.5 * k + 7, origins, rowStep, 10, "linear",
                                     outputDtype=np.float64)
    assert inside.all()
    np.testing.assert_allclose(values, 2 * x - 3 * y + 0.5 * z + 7, atol=1e-9)
    values, _ = sampleRuledGrid(0.3 * i * i - 0.2 * j * k + k, origins, rowStep, 10, "cubic", outputDtype=np.float64)
    np.testing.assert_allclose(values, 0.3 * x * x - 0.2 * y * z + z, atol=1e-9)


def test_ruled_grid_sampling_reads_a_read_only_memory_mapped_volume_in_place(tmp_path):
    path = tmp_path / "volume.npy"
    array = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8, shape=(30, 40, 50))
    array[:] = np.arange(50, dtype=np.uint8)  # value = i
    array.flush()
    del array
    readOnly = np.load(path, mmap_mode="r")
    origins = np.column_stack([np.linspace(1, 47.5, 80), np.full(80, 20.0), np.full(80, 1.5)])
    for mode in INTERPOLATION_MODES:
        values, inside = sampleRuledGrid(readOnly, origins, [0, 0.25, 0.3], 60, mode)
        assert inside.all()
        expected = np.floor(origins[:, 0] + 0.5) if mode == "nearest" else origins[:, 0]
        np.testing.assert_allclose(values, np.broadcast_to(expected, values.shape), atol=1e-4)
    values, _ = sampleArray(readOnly, np.array([[12.25, 3, 4], [49.0, 39, 29]]), "linear")
    np.testing.assert_allclose(values, [12.25, 49.0], atol=1e-4)


def test_ruled_surface_cache_reuses_the_frame_for_a_new_rotation_and_everything_for_a_new_width():
    t = np.linspace(0, 4 * np.pi, 300)
    curve = np.column_stack([30 * np.cos(t), 30 * np.sin(t), 4 * t])
    cache = RuledSurfaceCache()
    for halfWidthMm, rotationDeg in ((10, 0), (20, 0), (20, 30), (15, 30)):
        grid = cache.grid(curve, 1.0, halfWidthMm, rotationDeg)
        expected = ruledSurfaceGrid(curve, 1.0, halfWidthMm, rotationDeg)
        np.testing.assert_array_equal(grid.onSurface, expected.onSurface)
        np.testing.assert_array_equal(grid.points_RAS, expected.points_RAS)
        np.testing.assert_array_equal(grid.directrixRows, expected.directrixRows)
    assert cache.misses == {"frame": 1, "unrolled": 2} and cache.hits == {"frame": 3, "unrolled": 2}
    moved = curve.copy()
    moved[100, 2] += 1.0
    cache.grid(moved, 1.0, 15, 30)
    assert cache.misses == {"frame": 2, "unrolled": 3}


def test_grid_mesh_reuses_the_cells_of_a_full_grid_and_masks_quads_off_the_surface():
    rows, columns = 6, 9
    points = np.random.default_rng(0).random((rows, columns, 3))
    scalars = np.arange(rows * columns, dtype=np.float32).reshape(rows, columns)
    full = gridPolyData(points, np.ones((rows, columns), bool), scalars)
    moved = points + 1
    again = gridPolyData(moved, np.ones((rows, columns), bool), scalars, copy=False)
    assert full.GetPolys() is again.GetPolys() and full.GetNumberOfCells() == 2 * (rows - 1) * (columns - 1)
    valid = np.ones((rows, columns), bool)
    valid[0, :4] = valid[5, 6:] = valid[2, 2] = False
    masked = gridPolyData(points, valid, scalars)
    index = np.arange(rows * columns).reshape(rows, columns)
    quadValid = (valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, 1:] & valid[1:, :-1]).ravel()
    a, b, c, d = (corner.ravel()[quadValid] for corner in (index[:-1, :-1], index[:-1, 1:], index[1:, 1:],
                                                             index[1:, :-1]))
    expected = np.column_stack([a, b, c, a, c, d]).reshape(-1, 3)
    cells = MrmlAdapters.numpy_support.vtk_to_numpy(masked.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    np.testing.assert_array_equal(cells, expected)
    # copy=False: the mesh uses the given arrays' memory; by default it has its own copy.
    assert np.shares_memory(MrmlAdapters.numpy_support.vtk_to_numpy(again.GetPoints().GetData()), moved)
    assert not np.shares_memory(MrmlAdapters.numpy_support.vtk_to_numpy(full.GetPoints().GetData()), points)


def test_interactive_updates_reuse_the_cache_and_keep_earlier_results_intact(a_scene, a_phantom_volume_node,
                                                                            an_aorta_curve_node):
    logic = SectionLogic(a_scene)
    first = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node,
                                      RuledSectionParameters(halfWidthMm=20, stepMm=2.0))
    firstImage, firstMapping = first.image.copy(), first.mapping_RAS.copy()
    results = [first]
    for halfWidthMm, rotationDeg in ((25, 0), (25, 40), (20, 0)):
        results.append(logic.computeRuledSection(
            a_phantom_volume_node, an_aorta_curve_node,
            RuledSectionParameters(halfWidthMm=halfWidthMm, stepMm=2.0, rotationDeg=rotationDeg), first.outputs))
    cache = logic._ruledSurfaceCache()
    assert cache.misses == {"frame": 1, "unrolled": 2} and cache.hits == {"frame": 3, "unrolled": 2}
    # Each result keeps its own arrays; the nodes show the last one.
    np.testing.assert_array_equal(first.image, firstImage)
    np.testing.assert_array_equal(first.mapping_RAS, firstMapping, strict=True)
    np.testing.assert_array_equal(results[-1].image, firstImage)
    last = results[-1]
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(last.outputs.flattenedVolumeNode)[0], last.image)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(last.outputs.mappingVolumeNode)[0], last.mapping_RAS)
    # The ruled sampler gives what sampling the grid's points gives.
    expected, expectedInside = sampleArrayReference(
        slicer.util.arrayFromVolume(a_phantom_volume_node),
        Sampling.applyHomogeneous(MrmlAdapters.worldToIjkMatrix(a_phantom_volume_node), last.mapping_RAS), "linear",
        MrmlAdapters.fillValue(a_phantom_volume_node))
    np.testing.assert_array_equal(last.insideMask, expectedInside)
    np.testing.assert_allclose(last.image, expected, atol=1e-2)


def test_label_maps_keep_their_type_through_the_ruled_sampler(a_scene, a_small_phantom, an_aorta_curve_node):
    labels = (a_small_phantom.array_KJI > 170).astype(np.int16) * 300
    node = addVolumeFromArray(a_scene, labels, a_small_phantom.ijkToRas, "labels", labelmap=True)
    result = SectionLogic(a_scene).computeRuledSection(node, an_aorta_curve_node,
                                                               RuledSectionParameters(halfWidthMm=10))
    assert result.image.dtype == np.int16 and set(np.unique(result.image)) <= {0, 300}
    assert slicer.util.arrayFromVolume(result.outputs.flattenedVolumeNode).dtype == np.int16


def test_the_benchmark_runs_and_prints_its_tables():
    """`make bench` runs tools/benchmark.py; its --quick mode (tiny volumes) keeps it from rotting."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "tools" / "benchmark.py"
    completed = subprocess.run([sys.executable, str(script), "--quick"], capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    for heading in ("Ruled section update", "FULL UPDATE", "scipy map_coordinates", "vtkProbeFilter",
                    "Memory-mapped", "ru_maxrss", "Issues 8's and 21's targets", "full update <= 10 ms median",
                    "free-form refined section", "faster than vtkImageProbeFilter"):
        assert heading in completed.stdout
    # vmtk's curved MPR beside our cubic update where a Python with vmtk is found, a line saying so where not
    assert "Cubic per output pixel" in completed.stdout or "vmtk: skipped" in completed.stdout
