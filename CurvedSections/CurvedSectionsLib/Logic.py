"""Headless logic: from MRML input nodes to MRML output nodes. Works on a plain vtkMRMLScene.

All computing happens before any output node is touched, and input nodes are only read, so a
failure leaves the scene as it was. So does a cancel: computeRuledSection and computeFreeformSection take
an optional progress callback, called as progress(fraction, message) with increasing fractions from 0 to 1
between the stages (surface, flattening, sampling, each sample across a slab, output nodes); raising
SectionCancelled from it stops the computation before the scene is touched. The last call,
progress(1.0, "Done"), comes after the output nodes were written: a SectionCancelled raised from it is
ignored, the section being complete.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.mrml import VoxelTypes
from CurvedSectionsLib.geometry.CoonsSurface import (
    BoundaryCurveCache, CoonsSurface, foldWarnings, gridAreaMm2, orientCurves,
)
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, resampleByArcLengthMm, validatedPolyline
from CurvedSectionsLib.geometry.Distortion import distortionMaps, distortionSummary
from CurvedSectionsLib.geometry.flattening.Flatten import distanceToReferenceMm, gridOverlay
from CurvedSectionsLib.geometry.flattening import Coverage
from CurvedSectionsLib.geometry.flattening.Orientation import flattenRemembered
from CurvedSectionsLib.Errors import CurvedSectionsError, SectionCancelled
from CurvedSectionsLib.geometry.Mapping import surfaceNormals
from CurvedSectionsLib.geometry.RuledSurface import (
    RuledSurfaceCache, RuledSurfaceGrid, checkPixelCount, pcaFrame, ruledGridShape, rulingVector,
)
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous, sampleArray, sampleArrayWorld, sampleRuledGrid
# The parameter classes and the choices live in Request (one description of a request); imported from here too.
from CurvedSectionsLib.Request import (SLAB_MODES, FreeformSectionParameters, RuledSectionParameters,  # noqa: F401
                                       sectionType as _sectionType)
# The results and the output nodes (their writing is the mixin OutputNodesMixin); imported from here too.
from CurvedSectionsLib.SectionResults import FreeformSectionResult, RuledSectionResult, SectionOutputs  # noqa: F401
from CurvedSectionsLib.OutputNodes import (  # noqa: F401
    DISTORTION_REFERENCE_ROLE, GRID_REFERENCE_ROLE, PARAMETERS_ATTRIBUTE, SECTION_TYPE_ATTRIBUTE,
    SEGMENTATION_COLOURS_ATTRIBUTE, OutputNodesMixin)

# Largest flattened image computed, in pixels (e.g. 4096 x 4096). The surface, the mapping
# (3 doubles a pixel) and the image of a request this size take about 0.8 GB together.
MAX_OUTPUT_PIXELS = 4096 * 4096
# Largest free-form section, in points of its mesh and pixels of its flattened image (e.g. 724 x 724). Its
# flattening cuts 4 iso-curves a pixel along one line a column (README, Performance).
MAX_FREEFORM_PIXELS = 1 << 19
# FreeformSectionParameters.preview: iso-curves cut a pixel along the flattening's lines (4 otherwise), and the
# 3D mesh's spacing in pixels (a quarter of the points; the flattened image keeps its pixel size)
PREVIEW_LINE_SAMPLES_PER_PIXEL = 1
PREVIEW_MESH_STEP_FACTOR = 2


def _report(progress, fraction: float, message: str) -> None:
    """One call of a progress callback (see the module notes); it may raise SectionCancelled."""
    if progress is not None:
        progress(fraction, message)


def _reportDone(progress) -> None:
    """The last call, after the output nodes were written: too late to cancel, the section is complete."""
    if progress is None:
        return
    try:
        progress(1.0, "Done")
    except SectionCancelled:
        logging.debug("Cancel after the section was complete: ignored")


def _slabProgress(progress, first: float, last: float, message: str):
    """betweenSamples for _sampleVolume: reports each sample across a slab between first and last."""
    if progress is None:
        return None
    return lambda done, total: progress(first + (last - first) * done / total,
                                        f"{message}: {done} of {total} samples across the slab")


def _refuseSectionsEntirelyOutside(inside: np.ndarray, volumeNode, curveNames) -> None:
    """Refuses a section none of whose pixels samples the volume: its curves were almost always drawn on
    another image or read in the wrong coordinate system, and an empty image would hide that."""
    if not inside.any():
        raise CurvedSectionsError(
            f"the section lies entirely outside the volume {mrml.nodeName(volumeNode)}: no pixel of it samples the "
            f"volume; place {', '.join(curveNames)} on the volume (are they in its coordinate system?)")


# Largest memory the samples across a slab may take (they are kept until reduced to one value a pixel)
MAX_SLAB_BYTES = 2 << 30


def _checkSlabMemory(pixelCount: int, sampleCount: int, bytesPerSample: int) -> None:
    """Refuses a slab whose samples would need more than MAX_SLAB_BYTES, before any is taken: each sample's values
    and inside mask, kept, then stacked (twice)."""
    needed = 2 * pixelCount * sampleCount * (bytesPerSample + 1)
    if needed > MAX_SLAB_BYTES:
        most = max(1, MAX_SLAB_BYTES // (2 * max(pixelCount, 1) * (bytesPerSample + 1)))
        raise CurvedSectionsError(
            f"a slab of {sampleCount:,} samples across {pixelCount:,} pixels would need {needed / 2 ** 30:,.1f} GB of "
            f"memory, over the limit of {MAX_SLAB_BYTES / 2 ** 30:.0f} GB: take at most {most:,} samples (slab sample "
            "count) or a coarser step")


def _needsGeneralSampling(parameters, volumeArray) -> bool:
    slab = parameters.slabMode != "none" and parameters.slabThicknessMm > 0
    return slab or volumeArray.ndim == 4


_meshThread = None
_meshThreadLock = threading.Lock()


def _meshExecutor() -> ThreadPoolExecutor:
    """The thread that computes a free-form section's mesh and texture beside its flattening (one is enough:
    each stage already spreads its blocks over the sampling threads where that pays)."""
    global _meshThread
    with _meshThreadLock:
        if _meshThread is None:
            _meshThread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="CurvedSectionsMesh")
        return _meshThread


# Directrix samples above which a ruled request is first sized on a coarser sampling (see below).
_COARSE_SIZING_SAMPLES = 1 << 16


def _refuseRuledGridsFarOverTheLimit(curvePoints_RAS: np.ndarray, curveLengthMm: float,
                                     parameters: RuledSectionParameters) -> None:
    """Refuses a long directrix whose image would be far over MAX_OUTPUT_PIXELS, before it is sampled.

    The exact size is only known once the directrix has been sampled every stepMm for its PCA frame,
    and for a long curve that sampling alone takes up to a gigabyte. The frame of a coarser sampling
    gives the size to a fraction of a percent, in milliseconds; the exact check follows as before.
    """
    if curveLengthMm / parameters.stepMm <= _COARSE_SIZING_SAMPLES:
        return
    samples, _ = resampleByArcLengthMm(curvePoints_RAS, curveLengthMm / _COARSE_SIZING_SAMPLES)
    ruling = rulingVector(pcaFrame(samples), parameters.rotationDeg)
    heightsMm = (curvePoints_RAS - curvePoints_RAS[0]) @ ruling
    flattenedLengthMm = float(np.linalg.norm(np.diff(curvePoints_RAS - np.outer(heightsMm, ruling), axis=0),
                                             axis=1).sum())
    rows, columns, _ = ruledGridShape(flattenedLengthMm, heightsMm.min(), heightsMm.max(), parameters.halfWidthMm,
                                      parameters.stepMm)
    if rows * columns > 1.05 * MAX_OUTPUT_PIXELS:
        checkPixelCount(rows, columns, MAX_OUTPUT_PIXELS)


def _twistWarnings(surface: CoonsSurface, parameters, summary: dict | None) -> list[str]:
    """With orientCurves off, the curves that run the other way from the one before them (orientCurves would have
    reversed them): the surface between them is twisted, its flattening distorted."""
    if parameters.orientCurves:
        return []
    flags = orientCurves(surface.curves)[1]
    names = [curve.name for curve, flipped in zip(surface.curves, flags) if flipped]
    if not names:
        return []
    angular = ((summary or {}).get("angularDistortion") or {}).get("overall") or {}
    measured = f" (angular distortion up to {angular['max']:.3g})" if angular.get("max") is not None else ""
    return [f"{', '.join(names)} {'runs' if len(names) == 1 else 'run'} the other way from the curve before: kept so "
            f"(curves not oriented), the surface is twisted{measured}; let the curves be oriented, or draw them the "
            "same way"]


class SectionLogic(OutputNodesMixin):
    """The headless logic: computes curved sections of volume nodes in the given scene (the Slicer module's
    CurvedSectionsLogic, in CurvedSectionsGui.ModuleLogic, wraps it for the application)."""

    def __init__(self, scene):
        if scene is None:
            raise CurvedSectionsError("no MRML scene given")
        self.scene = scene
        self._nonFiniteWarned = set()  # (volume node, its voxels' time) said to hold NaN or infinite voxels

    def _warnAboutNonFiniteVoxels(self, volumeNode) -> None:
        """Says once per volume state that it holds NaN or infinite voxels: pixels sampling them are NaN or
        infinite (shown black or clipped in previews); pixels off the surface or outside the volume get the smallest
        finite value (mrml.fillValue)."""
        count = VoxelTypes.nonFiniteVoxelCount(volumeNode)
        key = (volumeNode.GetID(), volumeNode.GetImageData().GetMTime())
        if count and key not in self._nonFiniteWarned:
            self._nonFiniteWarned.add(key)
            total = volumeNode.GetImageData().GetNumberOfPoints()
            logging.warning("volume %s has %s non-finite voxels (NaN or infinite) of %s: pixels that sample them are "
                            "not finite either; pixels outside the volume get its smallest finite value, %g",
                            mrml.nodeName(volumeNode), f"{count:,}", f"{total:,}", mrml.fillValue(volumeNode))

    def computeSection(self, sectionTypeName: str, volumeNode, curveNodes, parameters=None,
                       outputs: SectionOutputs | None = None, progress=None):
        """The section of the given type (Request.SECTION_TYPES) through the curves: the one dispatch on the section
        type, that the module, the web page and the command line use. curveNodes: a list (a ruled section takes
        its only curve); parameters: that type's parameters class, or None for its defaults."""
        kind = _sectionType(sectionTypeName)
        curveNodes = list(curveNodes or [])  # the compute methods say what is missing (too few curves, ...)
        if kind.singleCurve and len(curveNodes) > 1:
            raise CurvedSectionsError(f"a {kind.name} section takes one curve, got {len(curveNodes)}")
        if parameters is not None and not isinstance(parameters, kind.parametersClass):
            raise CurvedSectionsError(f"a {kind.name} section takes {kind.parametersClass.__name__}, "
                                      f"not {type(parameters).__name__}")
        curves = (curveNodes[0] if curveNodes else None) if kind.singleCurve else curveNodes
        return getattr(self, kind.computeMethod)(volumeNode, curves, parameters, outputs, progress)

    def computeRuledSection(self, volumeNode, curveNode, parameters: RuledSectionParameters | None = None,
                            outputs: SectionOutputs | None = None, progress=None) -> RuledSectionResult:
        """Ruled section along curveNode through volumeNode; updates or creates the output nodes.

        progress: None, or a callback progress(fraction, message) that may raise SectionCancelled (see the
        module notes).
        """
        if volumeNode is not None and volumeNode.IsA("vtkMRMLSegmentationNode"):
            with self._segmentationAsLabelmap(volumeNode, outputs) as (labelmapNode, keepOneColourTable):
                return keepOneColourTable(self.computeRuledSection(labelmapNode, curveNode, parameters, outputs,
                                                                   progress))
        startTime = time.perf_counter()
        parameters = dataclasses.replace(parameters) if parameters else RuledSectionParameters()
        parameters.validate()
        outputs = dataclasses.replace(outputs) if outputs else SectionOutputs()
        volumeArray = mrml.scalarVolumeArray(volumeNode)
        self._checkOutputsAreNotInputs(outputs, volumeNode, curveNode)
        self._warnAboutNonFiniteVoxels(volumeNode)
        curveName = f"curve {mrml.nodeName(curveNode)}"
        curvePoints = validatedPolyline(mrml.curvePoints_World(curveNode), curveName)
        curveLengthMm = float(cumulativeArcLengthMm(curvePoints)[-1])
        # Bounds known before anything is resampled; the exact size is checked before allocating.
        checkPixelCount(2 * int(parameters.halfWidthMm / parameters.stepMm + 1e-9) + 1, 1, MAX_OUTPUT_PIXELS)
        if curveLengthMm / parameters.stepMm > MAX_OUTPUT_PIXELS:
            raise CurvedSectionsError(f"{curveName} is {curveLengthMm:.1f} mm long: sampling it every "
                                      f"{parameters.stepMm} mm would take over {MAX_OUTPUT_PIXELS:,} samples")
        _refuseRuledGridsFarOverTheLimit(curvePoints, curveLengthMm, parameters)

        _report(progress, 0.0, "Computing the ruled surface")
        # Only the stages whose inputs changed are recomputed (e.g. not the PCA frame for a new width).
        grid = self._ruledSurfaceCache().grid(curvePoints, parameters.stepMm, parameters.halfWidthMm,
                                              parameters.rotationDeg, curveName, maxPixels=MAX_OUTPUT_PIXELS)
        _report(progress, 0.2, "Sampling the volume")
        if _needsGeneralSampling(parameters, volumeArray):  # slabs and colour volumes
            image, inside, interpolation = self._sampleVolume(
                volumeNode, volumeArray, grid.points_RAS, parameters.interpolation, parameters,
                betweenSamples=_slabProgress(progress, 0.2, 0.9, "Sampling the volume"))
        else:
            image, inside, interpolation = self._sampleRuledGrid(volumeNode, volumeArray, grid,
                                                                 parameters.interpolation)
        _refuseSectionsEntirelyOutside(inside, volumeNode, [curveName])
        window, level = mrml.windowLevel(volumeNode, volumeArray)
        result = RuledSectionResult(outputs, grid, image, inside, curveLengthMm, interpolation, parameters,
                                    window, level, 0.0)
        _report(progress, 0.9, "Writing the output nodes")  # the last point at which a cancel changes nothing
        self._writeOutputs(result, volumeNode, curveNode)
        result.seconds = time.perf_counter() - startTime
        _reportDone(progress)
        logging.info("Ruled section of %s along %s: %d x %d pixels in %.3f s", mrml.nodeName(volumeNode),
                     mrml.nodeName(curveNode), image.shape[1], image.shape[0], result.seconds)
        return result

    def computeFreeformSection(self, volumeNode, curveNodes, parameters: FreeformSectionParameters | None = None,
                               outputs: SectionOutputs | None = None, progress=None) -> FreeformSectionResult:
        """Coons surface through the curves (in the order given), textured with the volume, and its
        flattening that keeps distances along the planes and along the reference curve.

        progress: None, or a callback progress(fraction, message) that may raise SectionCancelled (see the
        module notes).
        """
        if volumeNode is not None and volumeNode.IsA("vtkMRMLSegmentationNode"):
            with self._segmentationAsLabelmap(volumeNode, outputs) as (labelmapNode, keepOneColourTable):
                return keepOneColourTable(self.computeFreeformSection(labelmapNode, curveNodes, parameters, outputs,
                                                                      progress))
        startTime = time.perf_counter()
        parameters = dataclasses.replace(parameters) if parameters else FreeformSectionParameters()
        parameters.validate()
        outputs = dataclasses.replace(outputs) if outputs else SectionOutputs()
        volumeArray = mrml.scalarVolumeArray(volumeNode)
        curveNodes = list(curveNodes or [])
        if len(curveNodes) < 2:
            raise CurvedSectionsError(f"a free-form surface needs at least 2 boundary curves, got {len(curveNodes)}")
        self._checkOutputsAreNotInputs(outputs, volumeNode, *curveNodes)
        self._warnAboutNonFiniteVoxels(volumeNode)
        _report(progress, 0.0, "Computing the free-form surface")
        (surface, mesh), reused = self._freeformSurface(volumeNode, volumeArray, curveNodes, parameters, progress)
        _report(progress, 0.1, "Flattening: plane cuts and raster")
        try:
            curvesKey = tuple(mrml.nodeName(node) if node.GetID() is None else node.GetID() for node in curveNodes)
            flattening, choiceText = flattenRemembered(  # the automatic orientation remembered per curve set
                self.__dict__.setdefault("_orientationChoices", {}), curvesKey, surface, parameters, reused,
                maxPixels=MAX_FREEFORM_PIXELS,
                lineSamplesPerPixel=PREVIEW_LINE_SAMPLES_PER_PIXEL if parameters.preview else None)
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):  # an interrupt stays one: the mesh's error may follow from it
                with contextlib.suppress(Exception):
                    mesh()  # no thread left
                raise
            mesh()  # the mesh's own error first (as when it was computed before the flattening), and no thread left
            raise
        grid, texture, interpolation, warnings = mesh()
        coverage, leftOut, warnings = Coverage.reported(flattening, surface, gridAreaMm2(grid.points_RAS), warnings,
                                                        parameters.preview)
        _report(progress, 0.8, "Sampling the volume")
        image, inside, _ = self._sampleVolume(volumeNode, volumeArray, flattening.mapping_RAS, interpolation,
                                              parameters, _slabProgress(progress, 0.8, 0.85, "Sampling the volume"))
        _refuseSectionsEntirelyOutside(inside, volumeNode, [f"curve {mrml.nodeName(node)}" for node in curveNodes])
        distortion = summary = None  # a preview leaves them to the full section that follows it
        if not parameters.preview or parameters.previewDistortion:
            _report(progress, 0.85, "Distortion map")
            distortion = distortionMaps(flattening.mapping_RAS, flattening.covered, flattening.stepMm)
        if not parameters.preview:
            summary = distortionSummary(distortion, distanceToReferenceMm(flattening), parameters.bandMm)
        warnings = list(warnings) + _twistWarnings(surface, parameters, summary)
        window, level = mrml.windowLevel(volumeNode, volumeArray)
        result = FreeformSectionResult(outputs, surface, grid, texture, flattening, image, inside, distortion,
                                       summary, gridOverlay(flattening, parameters.gridSpacingMm), interpolation,
                                       parameters, window, level, warnings, reused, 0.0, coverage, leftOut,
                                       choiceText)
        _report(progress, 0.95, "Writing the output nodes")  # the last point at which a cancel changes nothing
        self._writeFreeformOutputs(result, volumeNode, mrml.nodeName(curveNodes[0]))
        result.seconds = time.perf_counter() - startTime
        _reportDone(progress)
        return result

    def _freeformSurface(self, volumeNode, volumeArray, curveNodes, parameters, progress=None):
        """((surface, mesh), reused): the Coons surface, and mesh() giving its mesh grid, texture, interpolation
        used and fold warnings; reused while curves, volume and sampling are unchanged (changing only u0, the
        plane orientation, the band or the grid recomputes the flattening alone). Without a progress callback
        (which may need the calling thread) and with a sampling that needs no MRML, the mesh is computed on a
        second thread meanwhile, beside the flattening: mesh() waits for it (call it also where the flattening
        fails). Cached once complete (by mesh()), so a cancel leaves the cache as it was. A new surface takes the
        boundary curves that did not change (all but the dragged one) from _boundaryCurveCache: the same surface."""
        curvePoints = [mrml.curvePoints_World(node) for node in curveNodes]
        meshStepMm = parameters.stepMm * (PREVIEW_MESH_STEP_FACTOR if parameters.preview else 1)
        transformNode = volumeNode.GetParentTransformNode()
        if transformNode is None or transformNode.IsTransformToWorldLinear():  # the whole map: three points would
            geometry = tuple(mrml.worldToIjkMatrix(volumeNode).ravel())  # leave a plane's worth of maps unnoticed
        else:
            geometry = tuple(mrml.worldToIjkPoints(volumeNode, np.eye(3)).ravel())
        key = (tuple(points.tobytes() for points in curvePoints), meshStepMm, parameters.orientCurves,
               parameters.interpolation, parameters.slabMode, parameters.slabThicknessMm, parameters.slabSampleCount,
               volumeNode.GetID(), volumeNode.GetImageData().GetMTime(),
               geometry,  # the volume's geometry and transforms
               # a non-linear transform can change away from the three points above
               transformNode.GetTransformToWorldMTime() if transformNode else 0)
        cached = getattr(self, "_surfaceCache", None)
        if cached is not None and cached[0] == key:
            surface, *meshParts = cached[1]
            return (surface, lambda: tuple(meshParts)), True
        names = [f"curve {mrml.nodeName(node)}" for node in curveNodes]
        surface = CoonsSurface(curvePoints, names, orient=parameters.orientCurves,
                               curveCache=self._boundaryCurveCache())
        sampler, samplerReadsMrml = self._volumeSampler(volumeNode, volumeArray, parameters.interpolation, parameters)
        layout = surface.gridLayout(meshStepMm, MAX_FREEFORM_PIXELS)  # a mesh too large refused before anything else

        def meshParts():
            grid = surface.sampleGrid(meshStepMm, layout=layout)
            _report(progress, 0.05, "Sampling the volume on the surface")
            texture, _, interpolation = sampler(grid.points_RAS,
                                                _slabProgress(progress, 0.05, 0.1, "Sampling the surface"))
            return grid, texture, interpolation, foldWarnings(surface, grid)
        if progress is None and not samplerReadsMrml:
            waitForParts = _meshExecutor().submit(meshParts).result
        else:  # here, before the flattening, the progress reported in order
            parts = meshParts()
            waitForParts = lambda: parts  # noqa: E731
        done = []

        def mesh():
            if not done:
                done.append(waitForParts())
                for warning in done[0][3] if not parameters.preview else ():  # not at every step of a drag
                    logging.warning("Free-form section: %s", warning)
                self._surfaceCache = (key, (surface, *done[0]))
            return done[0]
        return (surface, mesh), False


    @staticmethod
    def _sampleVolume(volumeNode, volumeArray, points_RAS, interpolation: str, parameters=None,
                      betweenSamples=None):
        """(values, inside mask, interpolation used) of the volume at world points; NaN points are outside.

        Colour (vector) volumes give one value per component, in the volume's own type. With a slab in
        the parameters, values are the max, min or mean of slabSampleCount samples along the surface
        normal over slabThicknessMm, centred on the surface (points_RAS must then be a grid), and
        betweenSamples(done, total), when given, is called after each sample but the last.
        """
        return SectionLogic._volumeSampler(volumeNode, volumeArray, interpolation, parameters)[0](
            points_RAS, betweenSamples)

    @staticmethod
    def _volumeSampler(volumeNode, volumeArray, interpolation: str, parameters=None):
        """(sampler, readsMrml): sampler(points_RAS, betweenSamples=None) is _sampleVolume with the volume node's
        properties read now; readsMrml: it still reads the node (its non-linear transform maps the points),
        False where it computes on arrays alone (and may run on another thread)."""
        labelmap = mrml.isLabelmap(volumeNode)
        interpolation = "nearest" if labelmap else interpolation
        vector = volumeArray.ndim == 4
        dtype = volumeArray.dtype if (labelmap or vector) else np.float32
        fill = mrml.fillValue(volumeNode)
        offsetsMm = [0.0]
        if parameters is not None and parameters.slabMode != "none" and parameters.slabThicknessMm > 0:
            offsetsMm = np.linspace(-0.5, 0.5, parameters.slabSampleCount) * parameters.slabThicknessMm
        # Under no transform or linear ones, the sampler maps the world points to voxels itself (sampleArrayWorld:
        # the same coordinates as worldToIjkPoints, without making them); a non-linear transform maps them first.
        transformNode = volumeNode.GetParentTransformNode()
        worldToIjk = (mrml.worldToIjkMatrix(volumeNode)
                      if transformNode is None or transformNode.IsTransformToWorldLinear() else None)

        def sample(array, points):
            if worldToIjk is not None:
                return sampleArrayWorld(array, points, worldToIjk, interpolation, fill, outputDtype=dtype)
            return sampleArray(array, points, interpolation, fill, outputDtype=dtype)

        def sampler(points_RAS, betweenSamples=None):
            if len(offsetsMm) > 1:
                components = volumeArray.shape[-1] if vector else 1
                _checkSlabMemory(int(np.prod(points_RAS.shape[:-1])), len(offsetsMm),
                                 np.dtype(dtype).itemsize * components)
                normals = np.nan_to_num(surfaceNormals(points_RAS))
            samples, insides = [], []
            for index, offset in enumerate(offsetsMm):
                if index and betweenSamples is not None:
                    betweenSamples(index, len(offsetsMm))
                shifted = points_RAS if offset == 0.0 else points_RAS + offset * normals
                points = shifted if worldToIjk is not None else mrml.worldToIjkPoints(volumeNode, shifted)
                if vector:
                    perComponent = [sample(volumeArray[..., c], points) for c in range(volumeArray.shape[-1])]
                    values, inside = np.stack([v for v, _ in perComponent], axis=-1), perComponent[0][1]
                else:
                    values, inside = sample(volumeArray, points)
                samples.append(values)
                insides.append(inside)
            if len(samples) == 1:
                return samples[0], insides[0], interpolation
            stack = np.stack(samples)
            inside = np.any(insides, axis=0)
            reduce = {"max": np.max, "min": np.min, "mean": np.mean}[parameters.slabMode]
            return reduce(stack, axis=0).astype(dtype), inside, interpolation
        return sampler, worldToIjk is None


    def _boundaryCurveCache(self) -> BoundaryCurveCache:
        """The boundary curves of recent free-form sections, reused for the curves a drag leaves unchanged."""
        cache = getattr(self, "_curveCache", None)
        if cache is None:
            cache = self._curveCache = BoundaryCurveCache()
        return cache

    def _ruledSurfaceCache(self) -> RuledSurfaceCache:
        """The PCA frames and unrolled directrices of the last few ruled sections (see RuledSurfaceCache)."""
        cache = getattr(self, "_ruledCache", None)
        if cache is None:
            cache = self._ruledCache = RuledSurfaceCache()
        return cache

    @classmethod
    def _sampleRuledGrid(cls, volumeNode, volumeArray, grid: RuledSurfaceGrid, interpolation: str):
        """_sampleVolume for a ruled grid: under no transform or a linear one, every row of the grid is the
        first row translated, and the sampler generates the points in voxel coordinates itself."""
        transformNode = volumeNode.GetParentTransformNode()
        if transformNode is not None and not transformNode.IsTransformToWorldLinear():
            return cls._sampleVolume(volumeNode, volumeArray, grid.points_RAS, interpolation)
        labelmap = mrml.isLabelmap(volumeNode)
        interpolation = "nearest" if labelmap else interpolation
        worldToIjk = mrml.worldToIjkMatrix(volumeNode)
        columnOrigins_RAS, rowStep_RAS = grid.rowTranslates_RAS()
        values, inside = sampleRuledGrid(
            volumeArray, applyHomogeneous(worldToIjk, columnOrigins_RAS), worldToIjk[:3, :3] @ rowStep_RAS,
            grid.shape[0], interpolation, mrml.fillValue(volumeNode), outputDtype=None if labelmap else np.float32,
            valid=grid.onSurface)
        return values, inside, interpolation

