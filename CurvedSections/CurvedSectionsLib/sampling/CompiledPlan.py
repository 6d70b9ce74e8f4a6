"""The compiled sampling kernels (compute/SamplingKernels, through Backend) bound to one sampling plan's volume.

The kernels compute nearest and trilinear sampling as the numpy chunks (Interpolation) define it: the same
clamping, floors, computation type (float32 for voxel types that float32 holds, float64 otherwise) and lerps,
in compiled loops over blocks of points, on the sampling threads (nogil: one kernel call per tile). Their values
agree with the numpy path's to the computation type's rounding (Testing/test_CompiledSampling.py).

Only requests whose output the kernels store without a further rounding step are compiled: linear and cubic
sampling whose output type is the computation type, and nearest sampling whose cast to the output type is exact.
Others (integer outputs of linear and cubic sampling) stay on the numpy chunks (or VTK, VtkCubic). Cubic sampling
(Keys, SamplingKernels.sampleGridCubic) sums in float64 and rounds once to the output type; cubic world points are
mapped by numpy, then sampled as points.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.compute import Backend

BLOCK_POINTS = 256  # points per block of the kernels (their buffers: about 15 kB, in the first-level cache)

_NO_STEP = np.zeros(3)
_NO_MASK = np.ones((1, 1), dtype=bool)  # sampleGrid's valid where nothing is masked (never read)


def _exactCast(fromDtype: np.dtype, toDtype: np.dtype) -> bool:
    return fromDtype == toDtype or (toDtype.kind == "f" and np.can_cast(fromDtype, toDtype, casting="safe"))


def compiledApplies(plan) -> bool:
    """Whether the kernels compute this plan's request (whatever Backend's switch)."""
    if plan.interpolation in ("linear", "cubic"):
        applies = plan.outputDtype == plan.computeDtype
    elif plan.interpolation == "nearest":
        applies = plan.outputDtype != np.bool_ and _exactCast(plan.arrayDtype, plan.outputDtype)
    else:
        applies = False
    return (applies and plan.arrayDtype.isnative and plan.arrayDtype.kind in "biuf"
            and plan.arrayDtype != np.float16)  # numba has no float16 arrays


class CompiledPlan:
    """The kernels bound to one sampling plan's volume; make() gives None where they do not apply or are off."""

    def __init__(self, kernels, plan):
        self.flat = np.asarray(plan.flat)  # a plain ndarray view (numba does not take np.memmap)
        sizes, strides, taps = plan.sizes, plan.strides, plan.tapSteps
        self.geometry = np.array([*sizes, *strides, *taps], dtype=np.int64)
        self.fill = plan.fill
        self.linear = plan.interpolation == "linear"
        cubic = plan.interpolation == "cubic"
        self.kernel = kernels.sampleGridCubic if cubic else kernels.sampleGrid
        # cubic world points: mapped by numpy, then sampled as points (samplePoints)
        self.worldKernel = None if cubic else kernels.sampleWorldPoints
        # Buffers of one block: cells, positions, fractions (only used by linear sampling), and taps, whose type
        # alone the kernels use (they gather and lerp each point's taps in registers: SamplingKernels).
        # Unsigned indices: numba adds no wrap-around of negative indices to their loads and stores (10 % faster).
        self.bufferSpecs = ((BLOCK_POINTS, np.uint64), (BLOCK_POINTS, np.uint64),
                            ((3, BLOCK_POINTS) if self.linear else (3, 1), plan.computeDtype),
                            ((1, 1), plan.computeDtype))

    @classmethod
    def make(cls, plan):
        if not compiledApplies(plan):
            return None
        kernels = Backend.samplingKernels()
        return None if kernels is None else cls(kernels, plan)

    def _workspace(self) -> tuple:
        """Buffers of one block, new for each call (calls may run on several threads at once)."""
        return tuple(np.empty(shape, dtype) for shape, dtype in self.bufferSpecs)

    def sampleGrid(self, origins_IJK, rowStep_IJK, firstRow, endRow, firstColumn, endColumn, values, inside,
                   valid=None):
        """values[r, c], inside[r, c] at origins_IJK[c] + r * rowStep_IJK for r, c in the given ranges; where valid
        (rows, columns) bool is given, only where it is True: elsewhere the fill value, not inside."""
        self.kernel(self.flat, self.geometry, self.linear, origins_IJK, rowStep_IJK, firstRow, endRow, firstColumn,
                    endColumn, valid is not None, _NO_MASK if valid is None else valid, values, inside, self.fill,
                    *self._workspace())

    def samplePoints(self, points_IJK, start, stop, values, inside):
        """values[n], inside[n] at points_IJK[n] (N, 3) for n in range(start, stop): one grid row."""
        self.kernel(self.flat, self.geometry, self.linear, points_IJK, _NO_STEP, 0, 1, start, stop, False, _NO_MASK,
                    values.reshape(1, -1), inside.reshape(1, -1), self.fill, *self._workspace())

    def sampleWorldTile(self, points_World, matrix, columns, tile, stripColumns, values, inside):
        """values[n], inside[n] at the world points points_World[n] (N, 3) of a tile (first and end row, first and
        end column) of a (rows, columns) grid, mapped by matrix (3, 4) to voxel coordinates, walked in strips of
        stripColumns columns (SamplingKernels.sampleWorldPoints)."""
        self.worldKernel(self.flat, self.geometry, self.linear, points_World, matrix, columns, *tile,
                         stripColumns, values, inside, self.fill, *self._workspace())
