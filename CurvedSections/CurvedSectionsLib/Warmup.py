"""The kernels' warm-up: compiles every kernel signature the library uses before the first section needs it.

numba compiles a kernel on its first call for each set of argument types, a second or more each: on a fresh
installation the first ruled section took 3.4 s and the first free-form section 18.5 s. The warm-up computes tiny
sections of a coarse phantom (16 mm voxels, a few milliseconds each once compiled): ruled, free-form (full and
drag preview, with and without the distortion map) and cross-sections, in every interpolation mode, thin and as
a slab, for every volume type of VOLUME_TYPES, and label maps of LABELMAP_TYPES. Each kernel signature is compiled
once and its machine code cached on disk (compute/Backend: the cache folder), so that later processes load it in
milliseconds.

- tools/setupEnvironment.sh (make venv, make demo) runs it once after installing: `curved-sections warmup`, or
  `python -m CurvedSectionsLib.Warmup`. Without numba it says so and does nothing.
- The Slicer module and the web page call warmUpInBackground() when they start: the same sections in a thread of
  their own, while the user's sections take the numpy paths (Backend.warmUpInBackground); with the cache filled
  by the set-up this loads the machine code in about a second.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.Logic import FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS, makePhantom
from CurvedSectionsLib.Request import INTERPOLATION_MODES

# The volume types commonly met: CT (int16), 8 and 16 bit images, float32 and float64 (filtered or resampled
# images); label maps (sampled nearest into their own type). Others (int32, ...) compile on their first use.
VOLUME_TYPES = ("int16", "uint8", "uint16", "float32", "float64")
LABELMAP_TYPES = ("uint8", "int16")
PHANTOM_SPACING_MM = 16.0
STEP_MM = 4.0
SLAB = dict(slabMode="max", slabThicknessMm=8.0, slabSampleCount=3)
# The same cells and buffers as the demo's and the module's sections, a thousandth of their pixels.
_RULED = RuledSectionParameters(halfWidthMm=12.0, stepMm=STEP_MM)
_FREEFORM = FreeformSectionParameters(stepMm=STEP_MM, gridSpacingMm=16.0, includeCurvesModel=True)


class _Phantom:
    """The coarse phantom and its curves, made once per warm-up."""

    def __init__(self):
        phantom = makePhantom(spacingMm=PHANTOM_SPACING_MM, marginMm=STEP_MM)
        self.array_KJI, self.ijkToRas = phantom.array_KJI, phantom.ijkToRas
        self.aorta_RAS = phantom.aortaControlPoints_RAS
        self.tree_RAS = aortaTreeBoundaryCurves_RAS(phantom)


def _noProgress(fraction, message):
    """A progress callback: with one, the logic computes every stage in the calling thread (the warm-up's own)."""


def _sections(logic, volumeNode, aorta, tree, interpolation: str, labelmap: bool) -> int:
    """The sections of one volume in one interpolation mode; their count."""
    ruled = RuledSectionParameters(**{**_RULED.__dict__, "interpolation": interpolation})
    freeform = FreeformSectionParameters(**{**_FREEFORM.__dict__, "interpolation": interpolation})
    variants = [(ruled, aorta), (freeform, tree)]
    if not labelmap:  # label maps: no slab, and the module shows no distortion map of them
        variants += [(RuledSectionParameters(**{**ruled.__dict__, **SLAB}), aorta),
                     (FreeformSectionParameters(**{**freeform.__dict__, **SLAB}), tree),
                     (FreeformSectionParameters(**{**freeform.__dict__, "preview": True}), tree),
                     (FreeformSectionParameters(**{**freeform.__dict__, "preview": True, "previewDistortion": True}),
                      tree)]
    for parameters, curves in variants:
        if isinstance(parameters, RuledSectionParameters):
            logic.computeRuledSection(volumeNode, curves, parameters, progress=_noProgress)
        else:
            logic.computeFreeformSection(volumeNode, curves, parameters, progress=_noProgress)
    crossSections = CrossSectionParameters(sizeMm=24.0, stepMm=STEP_MM, interpolation=interpolation)
    logic.computeCrossSections(volumeNode, aorta, crossSections, progress=_noProgress)
    return len(variants) + 1


def warmUp(volumeTypes=VOLUME_TYPES, labelmapTypes=LABELMAP_TYPES, interpolations=INTERPOLATION_MODES) -> dict:
    """Computes the tiny sections (see the module notes) with the compiled kernels (where they are on; without them
    it does nothing). Returns {"seconds", "sections", "kernels": compiledSignatures(), "compiled": signatures
    compiled here, "loaded": signatures loaded from the cache, "cacheDir", "unavailable": why the kernels are off,
    or None}."""
    startTime = time.perf_counter()
    report = {"sections": 0, "cacheDir": None, "unavailable": None}
    if not Backend.compiledEnabled():
        report["unavailable"] = Backend.unavailableReason() or "turned off (Backend.setCompiled)"
        return {**report, "seconds": 0.0, "kernels": {}, "compiled": 0, "loaded": 0}
    report["cacheDir"] = Backend.cacheDir()
    phantom = _Phantom()
    scene = createScene()
    logic = CrossSectionLogic(scene)
    aorta = addCurve(scene, phantom.aorta_RAS, "Aorta")
    tree = [addCurve(scene, points, f"tree {index}") for index, points in enumerate(phantom.tree_RAS)]
    volumes = [(np.dtype(name), False) for name in volumeTypes] + [(np.dtype(name), True) for name in labelmapTypes]
    for dtype, labelmap in volumes:
        array = phantom.array_KJI
        if labelmap:
            array = (array > 100).astype(dtype)  # labels 0 and 1
        elif dtype.kind == "u":
            array = np.clip(array.astype(np.int32) + 1024, 0, np.iinfo(dtype).max).astype(dtype)
        else:
            array = array.astype(dtype)
        volumeNode = addVolumeFromArray(scene, array, phantom.ijkToRas, f"{dtype.name} volume", labelmap=labelmap)
        for interpolation in ("nearest",) if labelmap else interpolations:
            report["sections"] += _sections(logic, volumeNode, aorta, tree, interpolation, labelmap)
    scene.Clear(True)
    kernels = compiledSignatures()
    counts = [dispatcherCounts(dispatcher) for module in Backend.KERNEL_MODULES
              for dispatcher in kernelDispatchers(module).values()]
    return {**report, "seconds": time.perf_counter() - startTime, "kernels": kernels,
            "compiled": sum(misses for _, misses in counts), "loaded": sum(hits for hits, _ in counts)}


def kernelDispatchers(moduleName: str) -> dict:
    """{name: numba dispatcher} of a kernel module's kernels that are compiled on their own (not the helpers that
    numba inlines into them), where the module loads ({} otherwise)."""
    with Backend.compiledKernels(True):
        module = Backend.kernels(moduleName)
    if module is None:
        return {}
    return {name: value for name, value in vars(module).items()
            if hasattr(value, "signatures") and hasattr(value, "stats") and getattr(value, "__module__", None)
            == module.__name__ and value.targetoptions.get("inline", "never") != "always"}


def dispatcherCounts(dispatcher) -> tuple:
    """(signatures loaded from the cache, signatures compiled) of a numba dispatcher in this process."""
    stats = dispatcher.stats
    return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())


def compiledSignatures() -> dict:
    """{kernel module: {kernel: signatures compiled or loaded in this process}}."""
    return {module: {name: len(dispatcher.signatures) for name, dispatcher in kernelDispatchers(module).items()}
            for module in Backend.KERNEL_MODULES}


def warmUpInBackground(cacheDir: str | None = None, onDone=None):
    """The warm-up in a background thread (Backend.warmUpInBackground: the numpy paths serve meanwhile); cacheDir:
    the kernels' cache folder (Backend.setCacheDir; the Slicer module gives one in Slicer's cache folder). Returns
    the thread, or None where the kernels are off or unavailable."""
    if cacheDir is not None:
        Backend.setCacheDir(cacheDir)
    return Backend.warmUpInBackground(warmUp, onDone)


def describe(report: dict) -> str:
    """One line about a warm-up's report."""
    if report["unavailable"]:
        return f"compiled kernels not warmed up: {report['unavailable']}; the numpy paths are used"
    signatures = sum(sum(kernels.values()) for kernels in report["kernels"].values())
    return (f"compiled kernels warmed up: {report['sections']} tiny sections, {signatures} kernel signatures "
            f"({report['compiled']} compiled, {report['loaded']} loaded from the cache) in {report['seconds']:.1f} s; "
            f"cache: {report['cacheDir'] or 'numba default'}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m CurvedSectionsLib.Warmup", description=__doc__.split("\n")[0])
    parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    sys.stdout.write(describe(warmUp()) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
