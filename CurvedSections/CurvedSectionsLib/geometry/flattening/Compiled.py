"""The flattening's kernels: the numba kernels where numba is installed and the compiled kernels are on
(compute.Backend, the one switch: Backend.setCompiled, CURVED_SECTIONS_COMPILED=0), the numpy path otherwise.
Both paths compute the same flattening to round-off (Testing/test_FlatteningCuts.py and
test_FlatteningFastPath.py compare them to stated tolerances).
"""

from __future__ import annotations

from CurvedSectionsLib.compute import Backend


def flatteningKernels():
    """FlatteningKernels (the cut search, cut points and raster), or None for the numpy path."""
    return Backend.flatteningKernels()


def isoCurveKernels():
    """SurfaceKernels (the iso-curves' kernels: the reference curve's points, lengths, normals and level
    crossings), or None for the numpy path."""
    return Backend.surfaceKernels()
