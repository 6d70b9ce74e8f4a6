"""Compiled kernels for Sampling's nearest and linear modes, where numba is installed (optional).

The numpy fast path of Sampling spends about 40 ns a pixel on two cores for trilinear sampling: eight
gathers and some twenty array passes a point, each a numpy call. These kernels compute the very same
arithmetic in compiled loops over blocks of points (SamplingKernels): the same float64
coordinates, the same clamping and floors, the same float32 (or float64) casts and lerps in the same
order, with no fused multiply-add (numba's default, fastmath off). Their results equal the numpy path's
bit for bit, which the tests check on every path. They run on Sampling's own thread pool (nogil: one
kernel call per tile), not on numba's threading layer, so that several Python threads may sample at once.

numba is not part of Slicer: without it (or with the environment variable CURVED_SECTIONS_COMPILED=0,
or Sampling.USE_COMPILED = False) Sampling keeps its numpy path. numba is imported on the first
sampling call, not at import time, and each kernel is compiled on its first use for each array type
(about a second) and cached on disk next to this file or in numba's user cache.

The same loader gives Flattening its compiled kernels (flatteningKernels(): FlatteningKernels, under
the same switch, and Flattening.USE_COMPILED), and Distortion its own (distortionKernels():
DistortionKernels, and Distortion.USE_COMPILED), and CoonsSurface its mesh grid and fold check
(surfaceKernels(): SurfaceKernels, and CoonsSurface.USE_COMPILED).

Given world points and the world-to-voxel matrix (Sampling.sampleArrayWorld), the kernels map the points
themselves, rounding as Sampling.applyHomogeneous does here: numpy's matrix product runs BLAS, whose
kernels sum x m0 + y m1 + z m2 with fused multiply-adds on processors that have them and round every
product on others. Which of the two (or neither, then the points are mapped by applyHomogeneous as before)
is found once a process by comparing both with applyHomogeneous (affineRounding).

Only what is exact is compiled: linear sampling whose output type is the computation type (float32
for voxel types that float32 holds, float64 otherwise), and nearest sampling whose cast to the output
type is exact. Other requests (integer outputs of linear sampling, cubic sampling) stay on the other
paths.
"""

from __future__ import annotations

import importlib
import logging
import os

import numpy as np

_kernels = None
_unavailableReason = None
_UNKNOWN = object()
_affineRounding = _UNKNOWN


def _load():
    """Imports numba and compiles nothing yet; returns the kernel table or None."""
    global _kernels, _unavailableReason
    if _kernels is not None or _unavailableReason is not None:
        return _kernels
    if os.environ.get("CURVED_SECTIONS_COMPILED", "1").strip().lower() in ("0", "false", "no", "off"):
        _unavailableReason = "disabled by CURVED_SECTIONS_COMPILED"
        return None
    try:
        from CurvedSectionsLib.compute import SamplingKernels as kernels
    except ImportError as error:
        _unavailableReason = f"numba cannot be imported ({error})"
        logging.debug("CurvedSections: %s; sampling uses numpy", _unavailableReason)
        return None
    except Exception as error:  # an installed numba that does not work here (e.g. a numpy it does not support)
        _unavailableReason = f"numba does not load ({type(error).__name__}: {error})"
        logging.warning("CurvedSections: %s; sampling uses numpy", _unavailableReason)
        return None
    _kernels = kernels
    return _kernels


_companionKernels = {}  # module name: the module, once imported


def _companion(moduleName: str, what: str):
    """The kernel module moduleName of this package, imported once, or None where the compiled kernels are
    unavailable (the same numba import and CURVED_SECTIONS_COMPILED switch as sampling's) or it cannot be
    imported (then what, e.g. "the flattening", uses numpy)."""
    if moduleName not in _companionKernels:
        if _load() is None:
            return None
        try:
            _companionKernels[moduleName] = importlib.import_module(f".{moduleName}", __package__)
        except ImportError as error:
            logging.debug("CurvedSections: %s cannot be imported (%s); %s uses numpy", moduleName, error, what)
            return None
    return _companionKernels[moduleName]


def flatteningKernels():
    """FlatteningKernels (Flattening's compiled cut search, cut points and raster), or None."""
    return _companion("FlatteningKernels", "the flattening")


def distortionKernels():
    """DistortionKernels (Distortion's compiled map and summary values), or None."""
    return _companion("DistortionKernels", "the distortion map")


def surfaceKernels():
    """SurfaceKernels (CoonsSurface's mesh grid and fold check, the ruled grid and mesh), or None."""
    return _companion("SurfaceKernels", "the surface mesh")


def available() -> bool:
    """Whether the compiled kernels can be used (imports numba on the first call)."""
    return _load() is not None


def unavailableReason() -> str | None:
    _load()
    return _unavailableReason


def affineRounding():
    """The kernels' fused flag that reproduces Sampling.applyHomogeneous bit for bit on C-contiguous (..., M, 3)
    float64 points (M >= 2) and a C-contiguous float64 matrix: True where numpy's matrix product fuses its
    multiply-adds, False where it rounds each product, None where neither matches or the kernels are unavailable.

    Found once, on random oblique matrices and points of many counts (BLAS kernels differ at the edges of their
    blocks and between one-thread and threaded sizes); a single point (M = 1) takes numpy's matrix-vector path,
    which is left out.
    """
    global _affineRounding
    if _affineRounding is not _UNKNOWN:
        return _affineRounding
    kernels = _load()
    if kernels is None:
        return None
    from CurvedSectionsLib.sampling.Sampling import applyHomogeneous

    rng = np.random.default_rng(20240608)
    candidates = [True, False]
    for count in (*range(2, 20), 31, 64, 100, 257, 1000, 4099, 70001):
        matrix = np.eye(4)
        matrix[:3] = rng.normal(size=(3, 4)) * [1.0, 1.0, 1.0, 100.0]
        points = rng.uniform(-500.0, 500.0, size=(count, 3))
        expected = applyHomogeneous(matrix, points)
        mapped = np.empty_like(points)
        for fused in list(candidates):
            kernels.affinePoints(points, np.ascontiguousarray(matrix[:3]), fused, mapped)
            if not np.array_equal(mapped, expected):
                candidates.remove(fused)
    _affineRounding = candidates[0] if len(candidates) == 1 else None
    if _affineRounding is None:
        logging.debug("CurvedSections: the compiled kernels cannot round world points as numpy's matrix product "
                      "does here; they are given voxel coordinates")
    return _affineRounding


def _exactCast(fromDtype: np.dtype, toDtype: np.dtype) -> bool:
    return fromDtype == toDtype or (toDtype.kind == "f" and np.can_cast(fromDtype, toDtype, casting="safe"))


BLOCK_POINTS = 256  # points per block of the kernels (their buffers: about 15 kB, in the first-level cache)


class CompiledPlan:
    """The compiled kernels bound to one sampling plan's volume, or None from make() where they do not apply."""

    def __init__(self, kernels, plan):
        self.flat = np.asarray(plan.flat)  # a plain ndarray view (numba does not take np.memmap)
        sizes, strides, taps = plan.sizes, plan.strides, plan.tapSteps
        self.geometry = np.array([*sizes, *strides, *taps], dtype=np.int64)
        self.fill = plan.fill
        self.linear = plan.interpolation == "linear"
        self.kernel = kernels.sampleGrid
        self.worldKernel = kernels.sampleWorldPoints
        # Buffers of one block: cells, positions, fractions (only used by linear sampling), and taps, whose type
        # alone the kernels use (they gather and lerp each point's taps in registers: SamplingKernels).
        # Unsigned indices: numba adds no wrap-around of negative indices to their loads and stores (10 % faster).
        self.bufferSpecs = ((BLOCK_POINTS, np.uint64), (BLOCK_POINTS, np.uint64),
                            ((3, BLOCK_POINTS) if self.linear else (3, 1), plan.computeDtype),
                            ((1, 1), plan.computeDtype))

    @classmethod
    def make(cls, plan):
        if plan.interpolation == "linear":
            applies = plan.outputDtype == plan.computeDtype
        elif plan.interpolation == "nearest":
            applies = plan.outputDtype != np.bool_ and _exactCast(plan.arrayDtype, plan.outputDtype)
        else:
            applies = False
        if (not applies or not plan.arrayDtype.isnative or plan.arrayDtype.kind not in "biuf"
                or plan.arrayDtype == np.float16):  # numba has no float16 arrays
            return None
        kernels = _load()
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

    def sampleWorldTile(self, points_World, matrix, fused, columns, tile, stripColumns, values, inside):
        """values[n], inside[n] at the world points points_World[n] (N, 3) of a tile (first and end row, first and
        end column) of a (rows, columns) grid, mapped by matrix (3, 4) to voxel coordinates, walked in strips of
        stripColumns columns (SamplingKernels.sampleWorldPoints)."""
        self.worldKernel(self.flat, self.geometry, self.linear, points_World, matrix, fused, columns, *tile,
                         stripColumns, values, inside, self.fill, *self._workspace())


_NO_STEP = np.zeros(3)
_NO_MASK = np.ones((1, 1), dtype=bool)  # sampleGrid's valid where nothing is masked (never read)
