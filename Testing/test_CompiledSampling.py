"""The compiled sampling kernels (numba) give the numpy path's results bit for bit, on every layout they take."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib import CompiledSampling, Sampling

LIBRARY_PARENT = Path(__file__).resolve().parents[1] / "CurvedSections"

pytestmark = pytest.mark.skipif(not CompiledSampling.available(),
                                reason=f"compiled sampling unavailable: {CompiledSampling.unavailableReason()}")


def bothPaths(monkeypatch, call):
    """(compiled result, numpy result) of call(), asserting that the compiled kernels were used."""
    monkeypatch.setattr(Sampling, "USE_COMPILED", True)
    used = []
    original = CompiledSampling.CompiledPlan.make

    def spy(plan):
        compiled = original(plan)
        used.append(compiled is not None)
        return compiled

    monkeypatch.setattr(CompiledSampling.CompiledPlan, "make", spy)
    compiled = call()
    assert used and all(used), "the compiled kernels were not used"
    monkeypatch.setattr(Sampling, "USE_COMPILED", False)
    return compiled, call()


def assertIdentical(first, second):
    for a, b in zip(first, second):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)  # NaN equal to NaN; otherwise bit for bit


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


@pytest.mark.parametrize("mode,dtype,outputDtype", [("linear", *case) for case in LINEAR_CASES]
                         + [("nearest", *case) for case in NEAREST_CASES])
@pytest.mark.parametrize("shape", [(7, 9, 11), (1, 5, 6), (4, 1, 1), (2, 2, 2)])
def test_compiled_kernels_equal_the_numpy_path_bit_for_bit(monkeypatch, mode, dtype, outputDtype, shape):
    array = randomArray(shape, dtype)
    points = awkwardPoints(shape, 3000)
    rng = np.random.default_rng(2)
    origins = rng.uniform(-1.0, np.array(shape[::-1], float), size=(37, 3))
    step = rng.normal(size=3) * 0.4
    fill = 0 if np.dtype(dtype).kind in "ub" else -7
    compiled, plain = bothPaths(monkeypatch, lambda: (
        *Sampling.sampleArray(array, points, mode, fill, outputDtype),
        *Sampling.sampleRuledGrid(array, origins, step, 29, mode, fill, outputDtype)))
    assertIdentical(compiled, plain)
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
            assertIdentical(compiled, plain)
            reference = Sampling.sampleArrayReference(np.array(array), points, mode, 0.0)
            np.testing.assert_array_equal(compiled[1], reference[1])
            np.testing.assert_allclose(compiled[0], reference[0], rtol=0, atol=1e-3)


def test_large_ruled_grids_split_into_tiles_on_threads_equal_the_numpy_path(monkeypatch):
    array = randomArray((40, 60, 70), np.int16)
    rng = np.random.default_rng(3)
    origins = np.column_stack([np.linspace(-3, 72, 700), 30 + 25 * np.sin(np.linspace(0, 4, 700)),
                               rng.uniform(0, 2, 700)])
    step = np.array([0.01, -0.02, 0.45])
    monkeypatch.setattr(Sampling, "CHUNK_POINTS", 512)  # rows longer than a chunk: tiles of pieces of rows
    previous = Sampling.threadCount()
    Sampling.setThreadCount(2)
    try:
        compiled, plain = bothPaths(monkeypatch, lambda: Sampling.sampleRuledGrid(array, origins, step, 90))
    finally:
        Sampling.setThreadCount(previous)
    assertIdentical(compiled, plain)
    assert compiled[1].any() and not compiled[1].all()  # both inside and outside pixels were sampled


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
        assertIdentical(result, reference)


def test_the_environment_variable_turns_the_compiled_kernels_off():
    code = ("from CurvedSectionsLib import CompiledSampling, Sampling; import numpy as np; "
            "plan = Sampling._prepare(np.zeros((2, 2, 2), np.int16), 'linear', 0.0, np.float32); "
            "print(CompiledSampling.available(), plan.compiled, CompiledSampling.unavailableReason())")
    environment = dict(os.environ, CURVED_SECTIONS_COMPILED="0",
                       PYTHONPATH=os.pathsep.join([str(LIBRARY_PARENT), os.environ.get("PYTHONPATH", "")]))
    output = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True,
                            check=True).stdout
    assert output.strip() == "False None disabled by CURVED_SECTIONS_COMPILED"


def test_requests_the_kernels_cannot_compute_exactly_stay_on_the_other_paths():
    int16 = np.zeros((3, 3, 3), np.int16)
    assert Sampling._prepare(int16, "linear", 0.0, np.float32).compiled is not None
    assert Sampling._prepare(int16, "linear", 0.0, None).compiled is None  # integer output: rounded in numpy
    assert Sampling._prepare(int16, "cubic", 0.0, np.float32).compiled is None
    assert Sampling._prepare(np.zeros((3, 3, 3)), "nearest", 0.0, np.float32).compiled is None  # inexact cast
    assert Sampling._prepare(int16.astype(">i2"), "nearest", 0.0, None).compiled is None  # byte-swapped
    half = np.arange(27, dtype=np.float16).reshape(3, 3, 3)  # numba has no float16 arrays: numpy samples it
    assert Sampling._prepare(half, "linear", 0.0, np.float64).compiled is None
    values, inside = Sampling.sampleArray(half, np.array([[1.0, 1.0, 1.5]]), "linear", 0.0, np.float64)
    assert inside.all() and values[0] == pytest.approx(17.5)
