"""The flattening's compiled-or-numpy switch: the numba kernels where numba is installed and USE_COMPILED is
on, the numpy path otherwise (USE_COMPILED = False or CURVED_SECTIONS_COMPILED=0). Both paths compute the same
flattening to round-off (Testing/test_FlatteningFastPath.py compares them to stated tolerances).
"""

from __future__ import annotations

from CurvedSectionsLib.compute import Backend

# The cut search, cut points and raster (FlatteningKernels), and the reference curve's points, lengths and
# normals (SurfaceKernels' iso-curve kernels), compiled where numba is installed.
USE_COMPILED = True


def flatteningKernels():
    """FlatteningKernels, or None for the numpy path (numba unavailable or disabled, USE_COMPILED off)."""
    return Backend.flatteningKernels() if USE_COMPILED else None


def isoCurveKernels():
    """SurfaceKernels (the iso-curves' kernels: the reference curve's points, lengths, normals and level
    crossings), or None for the numpy path; under the same switch."""
    return Backend.surfaceKernels() if USE_COMPILED else None
