"""Volume sampling: voxel centres, borders, fill values, modes (pure numpy)."""

import numpy as np
import pytest

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.sampling.Sampling import INTERPOLATION_MODES, sampleArray


@pytest.fixture
def a_random_array():
    return np.random.default_rng(3).integers(-1000, 2000, size=(7, 9, 11)).astype(np.int16)


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_sampling_exactly_at_voxel_centres_returns_the_voxel_values(a_random_array, mode):
    k, j, i = np.meshgrid(*[np.arange(n) for n in a_random_array.shape], indexing="ij")
    points = np.stack([i, j, k], axis=-1).astype(float)
    values, inside = sampleArray(a_random_array, points, mode, fillValue=-5000)
    assert inside.all()
    np.testing.assert_allclose(values, a_random_array, atol=1e-3)


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_points_outside_the_voxel_footprint_get_the_fill_value_and_are_masked(a_random_array, mode):
    nk, nj, ni = a_random_array.shape
    points = np.array([[-0.51, 0, 0], [ni - 0.49, 0, 0], [0, nj, 0], [0, 0, -1], [np.nan, 0, 0],
                       [-0.49, 0, 0], [ni - 0.51, nj - 0.51, nk - 0.51]])
    values, inside = sampleArray(a_random_array, points, mode, fillValue=-5000)
    np.testing.assert_array_equal(inside, [False] * 5 + [True] * 2)
    np.testing.assert_array_equal(values[:5], -5000)
    if mode == "cubic":
        return  # the cubic kernel also reaches the second voxel there
    # Inside the footprint but past the last centre, the border voxel repeats.
    assert values[5] == pytest.approx(a_random_array[0, 0, 0], abs=1e-3)
    assert values[6] == pytest.approx(a_random_array[-1, -1, -1], abs=1e-3)


def test_linear_sampling_reproduces_a_linear_field_and_cubic_a_cubic_one_inside():
    k, j, i = np.meshgrid(np.arange(8.0), np.arange(9.0), np.arange(10.0), indexing="ij")
    linearField = 2.0 * i - 3.0 * j + 0.5 * k + 7
    points = np.random.default_rng(0).uniform([1, 1, 1], [8, 7, 6], size=(500, 3))
    values, _ = sampleArray(linearField, points, "linear", outputDtype=np.float64)
    np.testing.assert_allclose(values, 2 * points[:, 0] - 3 * points[:, 1] + 0.5 * points[:, 2] + 7, atol=1e-9)
    # Keys' kernel reproduces polynomials up to degree 2 exactly.
    quadratic = 0.3 * i * i - 0.2 * j * k + k
    values, _ = sampleArray(quadratic, points, "cubic", outputDtype=np.float64)
    x, y, z = points.T
    np.testing.assert_allclose(values, 0.3 * x * x - 0.2 * y * z + z, atol=1e-9)


def test_nearest_sampling_of_a_label_map_keeps_its_type_and_values():
    labels = np.zeros((4, 4, 4), np.uint8)
    labels[2:, :, :] = 7
    values, _ = sampleArray(labels, np.array([[1.2, 1.7, 1.4], [1.0, 1.0, 1.6]]), "nearest", outputDtype=None)
    assert values.dtype == np.uint8
    np.testing.assert_array_equal(values, [0, 7])


def test_sampling_reads_a_memory_mapped_array_in_place(tmp_path):
    path = tmp_path / "volume.raw"
    array = np.lib.format.open_memmap(path, mode="w+", dtype=np.int16, shape=(20, 30, 40))
    array[:] = np.arange(40, dtype=np.int16)  # value = i
    array.flush()
    readOnly = np.load(path, mmap_mode="r")
    values, _ = sampleArray(readOnly, np.array([[12.25, 3, 4], [39.0, 29, 19]]), "linear")
    np.testing.assert_allclose(values, [12.25, 39.0], atol=1e-4)


def test_unknown_interpolation_is_refused_with_the_valid_choices():
    with pytest.raises(CurvedSectionsError, match="nearest, linear, cubic"):
        sampleArray(np.zeros((2, 2, 2)), np.zeros((1, 3)), "spline")
