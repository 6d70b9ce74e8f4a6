"""Sampling a volume array at arbitrary voxel coordinates. Pure numpy, no MRML.

Conventions:
- The array is indexed [k, j, i] (slice, row, column), as Slicer's arrayFromVolume returns it;
  points are given as continuous (i, j, k) voxel coordinates where integers are voxel CENTRES.
- A point is inside the volume when every coordinate lies in [-0.5, n - 0.5], the footprint of
  the voxels as Slicer draws them. Inside that footprint, neighbours past the border repeat the
  border voxel. Points outside get the fill value and a False in the returned mask.
- The array is read in place through integer gathers: no float copy of the volume is made, so
  memory-mapped arrays work and only voxels near the points are touched.
- All three modes interpolate: at a voxel centre they return that voxel's value exactly.
  "cubic" is Keys' cubic convolution (a = -0.5, the Catmull-Rom kernel), which is local (4 x 4 x 4
  voxels) and needs no B-spline prefilter of the whole volume.
"""

from __future__ import annotations

import numpy as np

from .Errors import CurvedSectionsError

INTERPOLATION_MODES = ("nearest", "linear", "cubic")


def validateInterpolation(interpolation: str) -> str:
    if interpolation not in INTERPOLATION_MODES:
        raise CurvedSectionsError(
            f"interpolation must be one of {', '.join(INTERPOLATION_MODES)}; got {interpolation!r}")
    return interpolation


def applyHomogeneous(matrix4x4: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies a 4x4 affine matrix to points (..., 3)."""
    return points @ matrix4x4[:3, :3].T + matrix4x4[:3, 3]


def insideMask(points_IJK: np.ndarray, shape_KJI) -> np.ndarray:
    """True where a point lies within the voxels' footprint [-0.5, n - 0.5] on every axis."""
    limits = np.array(shape_KJI[::-1], dtype=float) - 0.5  # (ni, nj, nk) - 0.5
    with np.errstate(invalid="ignore"):
        return np.all((points_IJK >= -0.5) & (points_IJK <= limits), axis=-1)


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


def sampleArray(array_KJI: np.ndarray, points_IJK: np.ndarray, interpolation: str = "linear",
                fillValue: float = 0.0, outputDtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """Samples array_KJI at points_IJK (..., 3).

    Returns (values with shape points_IJK.shape[:-1], inside mask of the same shape). Values of
    points outside the volume are fillValue. With outputDtype None the array's own type is kept
    (meant for nearest sampling of label maps).
    """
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
