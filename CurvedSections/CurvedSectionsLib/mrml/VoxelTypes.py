"""Voxel types: what VTK arrays (and the samplers) hold without a loss, and the volumes' non-finite voxels.

numpy and vtk only; MrmlAdapters uses these for every volume it makes.
"""

from __future__ import annotations

import logging

import numpy as np
from vtkmodules import vtkCommonCore
from vtkmodules.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError

VECTOR_COMPONENTS = (3, 4)  # vector volumes taken: RGB and RGBA (colour), or any 3- or 4-component image


def nonFiniteVoxelCount(volumeNode) -> int:
    """How many voxels of a volume are NaN or infinite (0 for integer volumes); remembered for its voxels' state
    (a scan takes 0.1 s a 100 million voxels), so sections recomputed while the volume is unchanged pay nothing."""
    imageData = volumeNode.GetImageData()
    scalars = imageData.GetPointData().GetScalars() if imageData is not None else None
    if scalars is None or scalars.GetDataType() not in (vtkCommonCore.VTK_FLOAT, vtkCommonCore.VTK_DOUBLE):
        return 0
    key = (scalars.GetMTime(), imageData.GetMTime(), scalars.GetNumberOfValues())
    cached = getattr(scalars, "_curvedSectionsNonFinite", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    count = int(np.count_nonzero(~np.isfinite(numpy_support.vtk_to_numpy(scalars))))
    scalars._curvedSectionsNonFinite = (key, count)
    return count


def vtkCompatibleArray(array_KJI: np.ndarray, what: str = "volume") -> np.ndarray:
    """array_KJI in a voxel type that VTK and the samplers take without a loss (the array itself where it is one).

    64-bit integers (numpy's default, what SimpleITK gives for int64 and uint64 files) become the smallest of
    int8 ... int32, uint8 ... uint32 that holds their range (the same values), else float64 (exact up to 2**53,
    with a warning); booleans become uint8, non-native byte orders native ones.
    """
    array = np.asarray(array_KJI)
    if array.dtype == bool:
        return array.astype(np.uint8)
    if array.dtype.kind not in "iuf" or (array.dtype.kind == "f" and array.dtype.itemsize not in (4, 8)):
        if array.dtype.kind == "f":
            return array.astype(np.float32 if array.dtype.itemsize < 4 else np.float64)
        raise CurvedSectionsError(f"{what} has voxels of type {array.dtype}; numbers are needed")
    if not array.dtype.isnative:
        array = array.astype(array.dtype.newbyteorder("="))
    if array.dtype.kind in "iu" and array.dtype.itemsize == 8:
        low, high = (int(array.min()), int(array.max())) if array.size else (0, 0)
        for candidate in (np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32):
            if np.iinfo(candidate).min <= low and high <= np.iinfo(candidate).max:
                return array.astype(candidate)
        if max(abs(low), abs(high)) > 2 ** 53:
            logging.warning("%s has 64-bit integer voxels beyond 2**53 (%d to %d): they are read as float64, "
                            "to the nearest representable value", what, low, high)
        return array.astype(np.float64)
    return array
