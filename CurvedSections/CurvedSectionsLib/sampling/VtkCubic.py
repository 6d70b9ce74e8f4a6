"""Cubic sampling through VTK: vtkImageReslice computes Keys' kernel (a = -0.5, taps clamped at the border), the
same interpolation as the numpy chunks (Interpolation), in C++ on VTK's threads, 2 to 3 times faster, reading the
volume in place (memory-mapped arrays too).

Where the compiled kernels are off or unavailable, it is used for integer volumes of up to 16 bits sampled into
float32 (CTs, MRs) on grids of at least
VTK_CUBIC_MINIMUM_POINTS points: the inside mask and the fill value are applied here from the points themselves,
so that they are exactly those of the numpy path; VTK resolves positions to 1/65536 of a voxel (its fixed-point
floor): a difference from a float64 evaluation of a few 1e-5 of the value range at most (where values vary
fastest), none at voxel centres. Set USE_VTK_CUBIC to False to use numpy only.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.compute.Threads import onSideThread, threadCount
from CurvedSectionsLib.sampling.Interpolation import SamplingPlan, insideAlongAxis

USE_VTK_CUBIC = True
VTK_CUBIC_MINIMUM_POINTS = 16384  # below, setting VTK up costs more than it saves
_VTK_CUBIC_DTYPES = frozenset(np.dtype(name) for name in ("int8", "uint8", "int16", "uint16"))
FAR_OUTSIDE = -1.0e6  # stands for NaN points in VTK's displacement grid (they are outside anyway)


def useVtkCubic(plan: SamplingPlan, array_KJI: np.ndarray, pointCount: int) -> bool:
    """Whether a cubic request of pointCount points goes through VTK (where the compiled kernels do not take it)."""
    return (USE_VTK_CUBIC and plan.interpolation == "cubic" and plan.compiled is None
            and pointCount >= VTK_CUBIC_MINIMUM_POINTS
            and plan.outputDtype == np.float32
            and array_KJI.dtype in _VTK_CUBIC_DTYPES and array_KJI.dtype.isnative and array_KJI.flags.c_contiguous)


def vtkCubic(plan: SamplingPlan, array_KJI: np.ndarray, shape, coordinatePlane) -> tuple[np.ndarray, np.ndarray]:
    """Cubic sampling of a (rows, columns) grid of points through vtkImageReslice and a displacement
    grid (vtkGridTransform) that sends output pixel (c, r) to its point; coordinatePlane(axis) gives
    the grid's coordinates along one axis, (rows, columns). Returns (values, inside)."""
    import vtk
    from vtk.util import numpy_support

    rows, columns = shape
    inside = np.ones((rows, columns), bool)
    scratch = np.empty((rows, columns), bool)
    displacement = np.empty((rows, columns, 3))
    gridPositions = (np.arange(columns, dtype=float), np.arange(rows, dtype=float)[:, np.newaxis], 0.0)
    for axis, size in enumerate(plan.sizes):
        coordinate = coordinatePlane(axis)
        insideAlongAxis(coordinate, size, inside, scratch)
        if not np.isfinite(coordinate).all():  # NaN and far points: finite points outside, within VTK's range
            coordinate = np.nan_to_num(coordinate, nan=FAR_OUTSIDE)
        if not inside.all():  # only points outside change
            coordinate = np.clip(coordinate, FAR_OUTSIDE, -FAR_OUTSIDE)
        np.subtract(coordinate, gridPositions[axis], out=displacement[..., axis])
    grid = vtk.vtkImageData()
    grid.SetDimensions(columns, rows, 1)
    grid.GetPointData().SetScalars(numpy_support.numpy_to_vtk(displacement.reshape(-1, 3), deep=False))
    transform = vtk.vtkGridTransform()
    transform.SetDisplacementGridData(grid)
    transform.SetInterpolationModeToLinear()  # exact at the grid's own nodes, which are the output pixels
    image = vtk.vtkImageData()  # the volume's memory, origin 0 and spacing 1: (i, j, k) coordinates
    image.SetDimensions(array_KJI.shape[::-1])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array_KJI.reshape(-1), deep=False))
    reslice = vtk.vtkImageReslice()
    reslice.SetInputData(image)
    reslice.SetResliceTransform(transform)
    reslice.SetOutputExtent(0, columns - 1, 0, rows - 1, 0, 0)
    reslice.SetOutputOrigin(0.0, 0.0, 0.0)
    reslice.SetOutputSpacing(1.0, 1.0, 1.0)
    reslice.SetOutputScalarType(vtk.VTK_FLOAT)
    reslice.SetInterpolationModeToCubic()
    # VTK interpolates a little past the footprint, so that every point inside ours gets a value.
    reslice.SetBorder(True)
    reslice.SetBorderThickness(0.5 + 1e-6)
    reslice.SetBackgroundLevel(float(plan.fill))
    reslice.SetNumberOfThreads(1 if onSideThread() else threadCount())
    reslice.Update()
    values = numpy_support.vtk_to_numpy(reslice.GetOutput().GetPointData().GetScalars()).reshape(rows, columns)
    values = np.array(values, dtype=np.float32)  # our own memory, not the filter's
    np.logical_not(inside, out=scratch)
    np.copyto(values, plan.fill, where=scratch)
    return values, inside
