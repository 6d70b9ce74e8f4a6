"""The compiled sampling kernels (numba) give the numpy path's results, to the tolerance stated in
reference/SamplingReference.py (float32 sums: 1e-6 of the value range, float64: 1e-9; nearest: equal), on every
layout they take."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.sampling import Interpolation, PointSampling, Sampling
from CurvedSectionsLib.sampling.CompiledPlan import BLOCK_POINTS, CompiledPlan
from reference.SamplingReference import ambiguousPoints, assertSamplesAgree, sampleArrayReference

LIBRARY_PARENT = Path(__file__).resolve().parents[1] / "CurvedSections"

pytestmark = pytest.mark.skipif(not Backend.available(),
                                reason=f"compiled sampling unavailable: {Backend.unavailableReason()}")


def bothPaths(monkeypatch, call):
    """(compiled result, numpy result) of call(), asserting that the compiled kernels were used."""
    used = []
    original = CompiledPlan.make

    def spy(plan):
        compiled = original(plan)
        used.append(compiled is not None)
        return compiled

    monkeypatch.setattr(CompiledPlan, "make", spy)
    with Backend.compiledKernels(True):
        compiled = call()
    assert used and all(used), "the compiled kernels were not used"
    with Backend.compiledKernels(False):
        return compiled, call()


def assertAgree(first, second, array, mode, ambiguous=None):
    """Pairs (values, inside) of two calls agree (reference.SamplingReference.assertSamplesAgree)."""
    for index in range(0, len(first), 2):
        assertSamplesAgree(first[index:index + 2], second[index:index + 2], array, mode, ambiguous)


def randomArray(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    if dtype == np.bool_:
        return rng.random(shape) > 0.5
    low, high = (0, 255) if np.dtype(dtype).kind == "u" else (-1000, 2000)
    return (rng.random(shape) * (high - low) + low).astype(dtype)


def awkwardPoints(shape_KJI, count, seed=1):
    rng = np.random.default_rng(seed)
    size_IJK = np.array(shape_KJI[::-1], float)
    points = rng.uniform(-1.5, size_IJK + 0.5, size=(count, 3))
    points[::97] = np.nan
    points[5::101] = np.inf
    points[1::13] = np.round(points[1::13])
    points[2::17, 0] = -0.5
    points[3::19, 1] = size_IJK[1] - 0.5
    points[4::23, 2] = size_IJK[2] - 1.0  # the last voxel centre: the last cell with fraction 1
    return points


# (array type, output type) pairs the compiled kernels take, per mode.
LINEAR_CASES = [(np.int16, np.float32), (np.uint8, np.float32), (np.uint16, np.float32), (np.bool_, np.float32),
                (np.float32, np.float32), (np.float32, None), (np.float64, np.float64), (np.int32, np.float64),
                (np.int16, np.float64)]
NEAREST_CASES = LINEAR_CASES + [(np.int16, None), (np.uint8, None), (np.int32, None), (np.int64, None)]
CUBIC_CASES = [(np.int16, np.float32), (np.uint8, np.float32), (np.float32, np.float32), (np.float64, np.float64),
               (np.int32, np.float64)]


@pytest.mark.parametrize("mode,dtype,outputDtype", [("linear", *case) for case in LINEAR_CASES]
                         + [("nearest", *case) for case in NEAREST_CASES] + [("cubic", *case) for case in CUBIC_CASES])
@pytest.mark.parametrize("shape", [(7, 9, 11), (1, 5, 6), (4, 1, 1), (2, 2, 2)])
def test_compiled_kernels_agree_with_the_numpy_path(monkeypatch, mode, dtype, outputDtype, shape):
    array = randomArray(shape, dtype)
    points = awkwardPoints(shape, 3000)
    rng = np.random.default_rng(2)
    origins = rng.uniform(-1.0, np.array(shape[::-1], float), size=(37, 3))
    step = rng.normal(size=3) * 0.4
    fill = 0 if np.dtype(dtype).kind in "ub" else -7
    compiled, plain = bothPaths(monkeypatch, lambda: (
        *Sampling.sampleArray(array, points, mode, fill, outputDtype),
        *Sampling.sampleRuledGrid(array, origins, step, 29, mode, fill, outputDtype)))
    assertAgree(compiled, plain, array, mode)
    values, inside = compiled[:2]
    assert not inside[::97].any() and not inside[5::101].any()  # NaN and infinite points are outside
    assert (values[~inside] == np.asarray(fill).astype(values.dtype)).all()


def test_compiled_kernels_read_strided_read_only_and_memory_mapped_volumes_in_place(monkeypatch, tmp_path):
    base = randomArray((12, 14, 16), np.int16)
    mapped = np.lib.format.open_memmap(tmp_path / "volume.npy", mode="w+", dtype=np.int16, shape=base.shape)
    mapped[:] = base
    mapped.flush()
    readOnly = np.load(tmp_path / "volume.npy", mmap_mode="r")
    strided = base[::2, :, 1:]  # positive strides, not contiguous
    points = awkwardPoints(strided.shape, 2000)
    for array in (readOnly, strided, np.swapaxes(base, 0, 2)):
        for mode in ("nearest", "linear"):
            compiled, plain = bothPaths(monkeypatch, lambda: Sampling.sampleArray(array, points, mode, 0.0))
            assertAgree(compiled, plain, array, mode)
            reference = sampleArrayReference(np.array(array), points, mode, 0.0)
            np.testing.assert_array_equal(compiled[1], reference[1])
            np.testing.assert_allclose(compiled[0], reference[0], rtol=0, atol=1e-3)


def test_large_ruled_grids_split_into_tiles_on_threads_agree_with_the_numpy_path(monkeypatch):
    array = randomArray((40, 60, 70), np.int16)
    rng = np.random.default_rng(3)
    origins = np.column_stack([np.linspace(-3, 72, 700), 30 + 25 * np.sin(np.linspace(0, 4, 700)),
                               rng.uniform(0, 2, 700)])
    step = np.array([0.01, -0.02, 0.45])
    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", 512)  # rows longer than a chunk: tiles of pieces of rows
    previous = Threads.threadCount()
    Threads.setThreadCount(2)
    try:
        compiled, plain = bothPaths(monkeypatch, lambda: Sampling.sampleRuledGrid(array, origins, step, 90))
    finally:
        Threads.setThreadCount(previous)
    assertAgree(compiled, plain, array, "linear")
    assert compiled[1].any() and not compiled[1].all()  # both inside and outside pixels were sampled


@pytest.mark.parametrize("mode,dtype,outputDtype", [("linear", np.int16, np.float32),
                                                    ("linear", np.float64, np.float64),
                                                    ("nearest", np.int16, None), ("nearest", np.uint8, np.float32)])
def test_ruled_grids_in_pieces_of_rows_about_the_block_size_masked_or_not_agree_with_the_numpy_path(
        monkeypatch, mode, dtype, outputDtype):
    """sampleGrid cuts each row of a tile into pieces of about equal widths of at most a block
    (CompiledPlan.BLOCK_POINTS, 256), prefetches their taps and gathers and lerps in one loop, and compiles the
    masked and unmasked blocks apart: grid widths about one and two blocks, tiles of pieces of rows (rows longer
    than a chunk), with and without a mask, on one thread and two; against the numpy path and the reference."""
    array = randomArray((20, 23, 29), dtype)
    rng = np.random.default_rng(11)
    chunkPoints = Interpolation.CHUNK_POINTS
    assert BLOCK_POINTS == 256
    previous = Threads.threadCount()
    try:
        for threads in (1, 2):
            Threads.setThreadCount(threads)
            for rows, columns, chunk in ((3, 1, None), (2, 2, None), (5, 255, None), (4, 256, None), (6, 257, None),
                                         (3, 511, None), (2, 512, None), (3, 513, None), (7, 700, 300),
                                         (5, 1100, 600)):
                if chunk is not None:  # tiles of pieces of rows: firstColumn > 0
                    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", chunk)
                origins = np.column_stack([np.linspace(-2, 30, columns), 11 + 9 * np.sin(np.linspace(0, 5, columns)),
                                           rng.uniform(-1, 3, columns)])
                origins[::41] = np.nan
                origins[1::53, 2] = 19.0  # the last slice's centre: the last cell, fraction 1
                step = np.array([0.03, -0.05, 0.9])
                valid = rng.random((rows, columns)) > 0.3
                for mask in (None, valid):
                    compiled, plain = bothPaths(monkeypatch, lambda: Sampling.sampleRuledGrid(
                        array, origins, step, rows, mode, -3.0, outputDtype, valid=mask))
                    assertAgree(compiled, plain, array, mode)
                    points = origins[np.newaxis] + np.arange(rows)[:, np.newaxis, np.newaxis] * step
                    reference = sampleArrayReference(array, points, mode, -3.0, compiled[0].dtype)
                    expectedInside = reference[1] if mask is None else reference[1] & mask
                    np.testing.assert_array_equal(compiled[1], expectedInside)
                    np.testing.assert_allclose(compiled[0][expectedInside], reference[0][expectedInside], rtol=0,
                                               atol=2e-3)
                    assert (compiled[0][~expectedInside] == np.asarray(-3.0).astype(compiled[0].dtype)).all()
                    if rows * columns > 50:
                        assert compiled[1].any() and not compiled[1].all()
                monkeypatch.setattr(Interpolation, "CHUNK_POINTS", chunkPoints)
    finally:
        Threads.setThreadCount(previous)


@pytest.mark.parametrize("dtype,outputDtype", CUBIC_CASES)
def test_compiled_cubic_sampling_is_keys_cubic_rounded_once(dtype, outputDtype):
    """The compiled cubic kernel (issue 21) against the plain float64 Keys reference: within 1e-9 of the value range
    before its one rounding to the output type (float32: half a unit of its last place more), on points inside,
    on the border (clamped taps) and outside, volumes of one voxel across, and a ruled grid of every row."""
    for shape in ((7, 9, 11), (1, 5, 6), (4, 1, 1), (2, 2, 2)):
        array = randomArray(shape, dtype)
        points = awkwardPoints(shape, 3000)
        assert Sampling.samplingPlan(array, "cubic", -7.0, outputDtype).compiled is not None
        values, inside = Sampling.sampleArray(array, points, "cubic", -7.0, outputDtype)
        expected, expectedInside = sampleArrayReference(array, points, "cubic", -7.0, np.float64)
        np.testing.assert_array_equal(inside, expectedInside)
        assert (values[~inside] == -7.0).all()
        valueRange = max(1.0, float(np.ptp(array.astype(float))))
        relative = 2.0 ** -24 if values.dtype == np.float32 else 0.0
        np.testing.assert_allclose(values[inside], expected[inside], rtol=relative, atol=1e-9 * valueRange)
    origins = np.column_stack([np.linspace(-1, 11, 300), np.linspace(1, 8, 300), np.full(300, -0.4)])
    values, inside = Sampling.sampleRuledGrid(array, origins, [0.02, 0.01, 0.35], 9, "cubic", 0.0, outputDtype)
    points = origins[np.newaxis] + np.arange(9)[:, np.newaxis, np.newaxis] * np.array([0.02, 0.01, 0.35])
    expected, expectedInside = sampleArrayReference(array, points, "cubic", 0.0, np.float64)
    np.testing.assert_array_equal(inside, expectedInside)
    np.testing.assert_allclose(values[inside], expected[inside], rtol=relative, atol=1e-9 * valueRange)


def test_several_python_threads_may_sample_at_once_with_the_compiled_kernels():
    array = randomArray((30, 40, 50), np.float32)
    pointSets = [awkwardPoints(array.shape, 40000, seed=seed) for seed in range(4)]
    expected = [Sampling.sampleArray(array, points, "linear") for points in pointSets]
    results = [None] * len(pointSets)

    def run(index):
        for _ in range(5):
            results[index] = Sampling.sampleArray(array, pointSets[index], "linear")

    workers = [threading.Thread(target=run, args=(index,)) for index in range(len(pointSets))]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    for result, reference in zip(results, expected):
        for first, second in zip(result, reference):
            np.testing.assert_array_equal(first, second)  # the same path: the same values


def test_the_environment_variable_turns_the_compiled_kernels_off():
    code = ("from CurvedSectionsLib.compute import Backend; from CurvedSectionsLib.sampling import Sampling; "
            "import numpy as np; "
            "plan = Sampling.samplingPlan(np.zeros((2, 2, 2), np.int16), 'linear', 0.0, np.float32); "
            "print(Backend.available(), plan.compiled, Backend.unavailableReason())")
    environment = dict(os.environ, CURVED_SECTIONS_COMPILED="0",
                       PYTHONPATH=os.pathsep.join([str(LIBRARY_PARENT), os.environ.get("PYTHONPATH", "")]))
    output = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True,
                            check=True).stdout
    assert output.strip() == "False None disabled by CURVED_SECTIONS_COMPILED"


def test_the_switch_turns_the_compiled_kernels_off_and_on_again():
    int16 = np.zeros((3, 3, 3), np.int16)
    with Backend.compiledKernels(False):
        assert Sampling.samplingPlan(int16, "linear", 0.0, np.float32).compiled is None
        assert Backend.kernels("SamplingKernels") is None and not Backend.compiledEnabled()
        with Backend.compiledKernels(True):
            assert Sampling.samplingPlan(int16, "linear", 0.0, np.float32).compiled is not None
        assert Backend.surfaceKernels() is None
    assert Backend.compiledEnabled() and Backend.kernels("SurfaceKernels") is Backend.surfaceKernels() is not None
    Backend.setCompiled(False)
    try:
        assert Backend.distortionKernels() is None and Backend.flatteningKernels() is None
    finally:
        Backend.setCompiled(None)
    assert Backend.flatteningKernels() is not None
    with pytest.raises(ValueError, match="unknown kernel module 'Nothing'"):
        Backend.kernels("Nothing")


def test_requests_the_kernels_do_not_compute_stay_on_the_other_paths():
    int16 = np.zeros((3, 3, 3), np.int16)
    assert Sampling.samplingPlan(int16, "linear", 0.0, np.float32).compiled is not None
    assert Sampling.samplingPlan(int16, "linear", 0.0, None).compiled is None  # integer output: rounded in numpy
    assert Sampling.samplingPlan(int16, "cubic", 0.0, None).compiled is None  # integer output: rounded in numpy
    assert Sampling.samplingPlan(np.zeros((3, 3, 3)), "nearest", 0.0, np.float32).compiled is None  # inexact cast
    assert Sampling.samplingPlan(int16.astype(">i2"), "nearest", 0.0, None).compiled is None  # byte-swapped
    half = np.arange(27, dtype=np.float16).reshape(3, 3, 3)  # numba has no float16 arrays: numpy samples it
    assert Sampling.samplingPlan(half, "linear", 0.0, np.float64).compiled is None
    values, inside = Sampling.sampleArray(half, np.array([[1.0, 1.0, 1.5]]), "linear", 0.0, np.float64)
    assert inside.all() and values[0] == pytest.approx(17.5)


# --- World points (sampleArrayWorld): blocks of whole strip rows, pieces of long rows, side threads --------------

def worldPoints(rows, columns, shape_KJI, acrossSlices, seed):
    """(rows, columns, 3) world points over and around a volume, under the oblique world-to-voxel matrix returned
    with them: the grid's rows along i and j (or along k, acrossSlices: then walked in strips of columns), NaN rows
    and points, infinite points, voxel centres and points on the footprint's border."""
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = rotation * rng.uniform(0.4, 1.6, size=3)
    ijkToRas[:3, 3] = rng.uniform(-60.0, 60.0, size=3)
    size = np.array(shape_KJI[::-1], float)
    along = np.linspace(-0.1, 1.1, columns)[np.newaxis, :, np.newaxis]
    down = np.linspace(-0.1, 1.1, rows)[:, np.newaxis, np.newaxis]
    first, second = ([0.0, 0.0, 1.0], [0.7, 0.7, 0.0]) if acrossSlices else ([0.7, 0.7, 0.0], [0.0, 0.0, 1.0])
    points_IJK = size * (0.05 + 0.9 * along * first + 0.8 * down * second) + rng.normal(0, 0.2, (rows, columns, 3))
    points_IJK[::5, ::3] = np.round(points_IJK[::5, ::3])
    points_IJK[1::7, :, 1] = -0.5
    points = Sampling.applyHomogeneous(ijkToRas, points_IJK)
    if rows > 3:
        points[2] = np.nan
    points[::11, ::4] = np.nan
    points[4::13, 1::17] = np.inf
    return points, np.linalg.inv(ijkToRas)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # infinite points mapped by numpy
@pytest.mark.parametrize("mode,dtype,outputDtype", [("linear", np.int16, np.float32), ("linear", np.uint8, np.float32),
                                                    ("linear", np.float32, np.float32),
                                                    ("linear", np.int32, np.float64), ("nearest", np.int16, None),
                                                    ("nearest", np.int16, np.float32)])
def test_world_points_in_blocks_of_strip_rows_and_pieces_of_long_rows_agree_with_the_numpy_path(
        monkeypatch, mode, dtype, outputDtype):
    """The world kernel groups whole rows of a strip into a block, cuts rows wider than a block into pieces of
    about equal widths and prefetches the points two rows ahead in strips: grids of widths about the block's
    (CompiledPlan.BLOCK_POINTS, 256) and strips (rows across the slices) narrower than the grid, on one
    thread and two. The kernel maps the points itself: points within round-off of the footprint's edge (or,
    nearest, of a half-integer coordinate) are left out of the comparison."""
    array = randomArray((12, 17, 23), dtype)
    walks = set()
    previous = Threads.threadCount()
    try:
        for threads in (1, 2):
            Threads.setThreadCount(threads)
            for rows, columns, acrossSlices in ((3, 1, False), (2, 2, False), (37, 255, False), (9, 256, False),
                                                (7, 257, False), (3, 513, False), (2, 1100, False),
                                                (41, 40, True), (300, 37, True), (5, 700, True), (1, 90, True)):
                points, worldToIjk = worldPoints(rows, columns, array.shape, acrossSlices, seed=rows + columns)
                strides = Sampling.samplingPlan(array, mode, 0.0, outputDtype).strides
                walks.add(PointSampling.walkInStrips(points, worldToIjk, strides))

                def sample():
                    return Sampling.sampleArrayWorld(array, points, worldToIjk, mode, -5.0, outputDtype)
                compiled, plain = bothPaths(monkeypatch, sample)
                with np.errstate(invalid="ignore"):  # infinite points
                    voxelPoints = Sampling.applyHomogeneous(worldToIjk, points)
                ambiguous = ambiguousPoints(voxelPoints, array.shape, mode)
                assertAgree(compiled, plain, array, mode, ambiguous)
                assertAgree(compiled, Sampling.sampleArray(array, voxelPoints, mode, -5.0, outputDtype), array, mode,
                            ambiguous)
                if mode == "linear":  # and the reference, to the computation type's rounding
                    reference = sampleArrayReference(array, voxelPoints, mode, -5.0, outputDtype)
                    compiled = [part[~ambiguous] for part in compiled]
                    reference = [part[~ambiguous] for part in reference]
                    np.testing.assert_array_equal(compiled[1], reference[1])
                    np.testing.assert_allclose(compiled[0], reference[0], rtol=0, atol=2e-3)
                if rows * columns > 50:
                    assert compiled[1].any() and not compiled[1].all()
    finally:
        Threads.setThreadCount(previous)
    assert walks == {True, False}  # both walks: row by row, and in strips of columns


def test_a_side_thread_samples_in_itself_and_the_same_values_as_the_sampling_threads(monkeypatch):
    """On the logic's mesh thread (and the sampling threads themselves) sampling and forRowBlocks hand nothing to
    the sampling threads; elsewhere, large enough requests are split among them. The values are the same."""
    array = randomArray((30, 40, 50), np.int16)
    points, worldToIjk = worldPoints(300, 260, array.shape, False, seed=4)
    with np.errstate(invalid="ignore"):  # infinite points
        voxelPoints = Sampling.applyHomogeneous(worldToIjk, points)
    ruledOrigins = voxelPoints[5]
    tileThreads = []
    original = CompiledPlan.sampleWorldTile
    monkeypatch.setattr(CompiledPlan, "sampleWorldTile", lambda self, *args: (
        tileThreads.append(threading.current_thread().name), original(self, *args))[1])

    def everything():
        blockThreads = []
        Threads.forRowBlocks(lambda first, end: blockThreads.append(threading.current_thread().name), 600, 600)
        return (Sampling.sampleArrayWorld(array, points, worldToIjk), Sampling.sampleArray(array, voxelPoints),
                Sampling.sampleRuledGrid(array, ruledOrigins, [0.01, 0.02, 0.1], 300),
                Sampling.sampleArray(array, voxelPoints[:100], "cubic")), blockThreads

    previous = Threads.threadCount()
    Threads.setThreadCount(2)
    try:
        expected, blockThreads = everything()
        # several tiles, on the sampling threads (which of the two takes each is the scheduler's choice)
        assert len(tileThreads) > 1 and all(name.startswith("CurvedSectionsSampling") for name in tileThreads)
        assert len(blockThreads) > 1 and all(name.startswith("CurvedSectionsSampling") for name in blockThreads)
        for name in ("CurvedSectionsMesh_0", "CurvedSectionsSampling_side"):
            tileThreads.clear()
            result = {}
            side = threading.Thread(target=lambda: result.update(zip(("values", "blocks"), everything())), name=name)
            assert not Threads.onSideThread()
            side.start()
            side.join()
            assert tileThreads == [name]  # one tile, in the side thread itself
            assert result["blocks"] and set(result["blocks"]) == {name}
            for first, second in zip(result["values"], expected):  # the same path: the same values
                for a, b in zip(first, second):
                    np.testing.assert_array_equal(a, b)
    finally:
        Threads.setThreadCount(previous)
