"""The sampling conventions (CurvedSectionsLib.sampling.Interpolation) written plainly, in float64: the reference
the library's numpy chunks, VTK cubic path and compiled kernels are tested against (to float32 rounding)."""

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.sampling.Interpolation import insideMask, validateInterpolation


def _keysWeights(fraction: np.ndarray) -> list[np.ndarray]:
    """Cubic convolution weights (a = -0.5) for the neighbours at offsets -1, 0, 1, 2."""
    t = fraction
    t2 = t * t
    t3 = t2 * t
    return [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]


def _neighbourIndicesAndWeights(coordinates: np.ndarray, size: int, interpolation: str):
    """Per axis: a list of (clamped index array, weight array or None) for the kernel taps."""
    if interpolation == "nearest":
        return [(np.clip(np.floor(coordinates + 0.5).astype(np.intp), 0, size - 1), None)]
    base = np.floor(coordinates)
    fraction = coordinates - base
    base = base.astype(np.intp)
    if interpolation == "linear":
        taps = [(0, 1.0 - fraction), (1, fraction)]
    else:
        taps = list(zip((-1, 0, 1, 2), _keysWeights(fraction)))
    return [(np.clip(base + offset, 0, size - 1), weight) for offset, weight in taps]


def sampleArrayReference(array_KJI: np.ndarray, points_IJK: np.ndarray, interpolation: str = "linear",
                         fillValue: float = 0.0, outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """sampleArray written plainly, in float64."""
    validateInterpolation(interpolation)
    if array_KJI.ndim != 3:
        raise CurvedSectionsError(f"expected a 3D scalar array, got {array_KJI.ndim} dimensions")
    points_IJK = np.asarray(points_IJK, dtype=float)
    outShape = points_IJK.shape[:-1]
    flatPoints = points_IJK.reshape(-1, 3)
    inside = insideMask(flatPoints, array_KJI.shape)
    dtype = array_KJI.dtype if outputDtype is None else np.dtype(outputDtype)
    values = np.full(len(flatPoints), fillValue, dtype=dtype)
    if inside.any():
        insidePoints = flatPoints[inside]
        perAxis = [
            _neighbourIndicesAndWeights(insidePoints[:, axis], array_KJI.shape[2 - axis], interpolation)
            for axis in range(3)
        ]
        values[inside] = _weightedGather(array_KJI, perAxis, dtype)
    return values.reshape(outShape), inside.reshape(outShape)


def _weightedGather(array_KJI: np.ndarray, perAxis, dtype) -> np.ndarray:
    tapsI, tapsJ, tapsK = perAxis
    if tapsI[0][1] is None:  # nearest: a single tap per axis
        return array_KJI[tapsK[0][0], tapsJ[0][0], tapsI[0][0]].astype(dtype, copy=False)
    accumulator = np.zeros(len(tapsI[0][0]), dtype=np.float64)
    for indexK, weightK in tapsK:
        for indexJ, weightJ in tapsJ:
            weightKJ = weightK * weightJ
            for indexI, weightI in tapsI:
                accumulator += (weightKJ * weightI) * array_KJI[indexK, indexJ, indexI]
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        accumulator = np.clip(np.rint(accumulator), info.min, info.max)
    return accumulator.astype(dtype)


# --- The tolerance to which two sampling paths agree --------------------------------------------------------
#
# The paths compute the same interpolation with their own rounding: values agree to RELATIVE_TOLERANCE of the
# volume's value range (float32 sums: a few units of float32's last place; float64 sums: about 1e-9), nearest
# sampling exactly. Where two paths map world points to voxel coordinates themselves (the compiled world kernel,
# numpy's matrix product), the coordinates differ by round-off (about 1e-13 voxel): points within EDGE_VOXELS of
# the footprint's edge may be inside on one path and outside on the other, and nearest sampling may take the other
# voxel of a point within EDGE_VOXELS of a half-integer coordinate; those points are left out of the comparison.

RELATIVE_TOLERANCE = {np.dtype(np.float32): 1e-6, np.dtype(np.float64): 1e-9}
EDGE_VOXELS = 1e-9


def ambiguousPoints(points_IJK, shape_KJI, interpolation: str) -> np.ndarray:
    """Where round-off of the voxel coordinates may change the inside mask (or nearest's voxel)."""
    points_IJK = np.asarray(points_IJK, dtype=float)
    limits = np.array(shape_KJI[::-1], dtype=float) - 0.5
    with np.errstate(invalid="ignore"):
        near = (np.abs(points_IJK + 0.5) < EDGE_VOXELS) | (np.abs(points_IJK - limits) < EDGE_VOXELS)
        if interpolation == "nearest":
            near |= np.abs(points_IJK - np.floor(points_IJK) - 0.5) < EDGE_VOXELS
    return near.any(axis=-1)


def assertSamplesAgree(first, second, array_KJI, interpolation: str, ambiguous=None) -> None:
    """(values, inside) of two sampling paths agree: the same types and shapes, the same inside mask and, inside,
    values within the stated tolerance of the value range (nearest: equal), the same fill value outside; points
    where ambiguous (ambiguousPoints) is True left out."""
    (values, inside), (otherValues, otherInside) = first, second
    assert values.dtype == otherValues.dtype and values.shape == otherValues.shape == inside.shape
    keep = np.ones(inside.shape, bool) if ambiguous is None else ~np.asarray(ambiguous).reshape(inside.shape)
    np.testing.assert_array_equal(inside[keep], otherInside[keep])
    both = keep & inside & otherInside
    outside = keep & ~inside & ~otherInside
    np.testing.assert_array_equal(values[outside], otherValues[outside])
    if interpolation == "nearest" or values.dtype.kind not in "f":
        np.testing.assert_array_equal(values[both], otherValues[both])
        return
    valueRange = float(np.ptp(np.asarray(array_KJI, dtype=float))) if np.size(array_KJI) else 1.0
    tolerance = RELATIVE_TOLERANCE[values.dtype] * max(valueRange, 1.0)
    np.testing.assert_allclose(values[both], otherValues[both], rtol=0, atol=tolerance)
