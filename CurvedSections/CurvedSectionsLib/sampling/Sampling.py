"""Sampling a volume array: the sampling layer's public functions, gathered from its modules. numpy (and VTK for
cubic), compiled kernels where numba is installed (compute.Backend), no MRML.

- sampleArray: at arbitrary voxel coordinates (PointSampling);
- sampleArrayWorld: at world points, given the world-to-voxel matrix (PointSampling);
- sampleRuledGrid: a ruled surface's grid without materializing its points (RuledGridSampling);
- the conventions (footprint, border, modes) and the numpy chunks: Interpolation; cubic through VTK: VtkCubic;
  the compiled kernels bound to a volume: CompiledPlan.
"""

from CurvedSectionsLib.compute.Threads import setThreadCount, threadCount
from CurvedSectionsLib.sampling.Interpolation import (INTERPOLATION_MODES, applyHomogeneous, insideMask,
                                                     samplingPlan, validateInterpolation)
from CurvedSectionsLib.sampling.PointSampling import sampleArray, sampleArrayWorld
from CurvedSectionsLib.sampling.RuledGridSampling import sampleRuledGrid

__all__ = ["INTERPOLATION_MODES", "applyHomogeneous", "insideMask", "sampleArray", "sampleArrayWorld",
           "sampleRuledGrid", "samplingPlan", "setThreadCount", "threadCount", "validateInterpolation"]
