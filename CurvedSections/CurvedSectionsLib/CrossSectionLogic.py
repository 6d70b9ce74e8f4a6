"""Headless logic of cross-sections along a curve (the straightened volume) and of rotational series of ruled
sections. Works on a plain vtkMRMLScene, as SectionLogic does, and follows its rules: all computing happens before
an output node is touched, inputs are only read, a failure leaves the scene as it was.

- computeCrossSections: planes perpendicular to the curve every spacingMm (default the step: the stack is then
  the straightened volume), sizeMm square with stepMm pixels, in a rotation-minimizing frame whose first axis
  starts as the ruled section's ruling (geometry/CrossSections.py); with a segmentation or a lumen threshold, the
  lumen area and diameters of the region at each plane's centre (geometry/Lumen.py). Output nodes: the straightened
  volume (section type "cross-sections") with its mapping (the RAS point of every voxel) under the mapping role, so
  that Measurement maps its voxels and markups back to the patient and exports its grid transform.
- computeRotationSeries: N ruled sections with rotations spread over 180 degrees, one per slice of one volume, with
  the mapping of each (the RAS point of every pixel of every rotation).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time

import numpy as np
import slicer
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry import CrossSections
from CurvedSectionsLib.geometry.Curves import validatedPolyline
from CurvedSectionsLib.geometry.Lumen import LumenMeasures, lumenMeasures
from CurvedSectionsLib.geometry.RuledSurface import directrixFrame, rulingVector
from CurvedSectionsLib.Logic import (PARAMETERS_ATTRIBUTE, SECTION_TYPE_ATTRIBUTE, RuledSectionParameters, SectionLogic,
                                     SectionOutputs, _refuseSectionsEntirelyOutside, _report, _reportDone)
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.sampling.Sampling import sampleArrayWorld, sampleArray, validateInterpolation

CROSS_SECTIONS_TYPE = "cross-sections"
# The threshold on a segmentation's indicator sampled linearly: where marching cubes puts the mask's surface
SEGMENTATION_THRESHOLD = 0.5
MAX_ROTATIONS = 360
# Pixels of a rotational series, all rotations: with its mapping (three float32 a pixel) about 16 bytes a pixel.
MAX_ROTATION_SERIES_PIXELS = 32 * 1024 * 1024


@dataclasses.dataclass
class CrossSectionParameters:
    spacingMm: float | None = None  # between planes along the curve; None: the step (the straightened volume)
    sizeMm: float = 60.0  # each plane's extent: pixel centres up to sizeMm / 2 from the curve
    stepMm: float = 1.0  # pixel size in the planes
    interpolation: str = "linear"  # nearest | linear | cubic
    lumenThresholdHu: float | None = None  # lumen: the region at or above this intensity (not with a segmentation)
    segmentationLabel: int | None = None  # lumen of a segmentation: this label (None: every non-zero label)

    @property
    def planeSpacingMm(self) -> float:
        return float(self.stepMm if self.spacingMm is None else self.spacingMm)

    def validate(self) -> None:
        for name in ("sizeMm", "stepMm") + (("spacingMm",) if self.spacingMm is not None else ()):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise CurvedSectionsError(f"{name} must be a number > 0, got {value!r}")
        if self.lumenThresholdHu is not None and not (isinstance(self.lumenThresholdHu, (int, float))
                                                      and np.isfinite(self.lumenThresholdHu)):
            raise CurvedSectionsError(f"the lumen threshold must be a finite number, got {self.lumenThresholdHu!r}")
        if self.segmentationLabel is not None and not (isinstance(self.segmentationLabel, (int, np.integer))
                                                       and self.segmentationLabel > 0):
            raise CurvedSectionsError(f"the segmentation label must be an integer > 0, got {self.segmentationLabel!r}")
        validateInterpolation(self.interpolation)


@dataclasses.dataclass
class CrossSectionOutputs:
    straightenedVolumeNode: object = None
    mappingVolumeNode: object = None


@dataclasses.dataclass
class CrossSectionResult:
    sectionType = CROSS_SECTIONS_TYPE  # a class attribute, not a field
    outputs: CrossSectionOutputs
    frames: CrossSections.PlaneFrames
    image: np.ndarray  # (planes, rows j, columns i)
    mapping_RAS: np.ndarray  # (planes, rows, columns, 3): the world RAS point of every voxel
    insideMask: np.ndarray  # (planes, rows, columns): the voxel's point is inside the volume
    lumen: LumenMeasures | None
    lumenSource: dict | None  # {"segmentation": name, "label": L} or {"thresholdHu": T}
    ruling_RAS: np.ndarray  # the ruled section's ruling, the frame's first axis at the start made perpendicular
    interpolation: str
    parameters: CrossSectionParameters
    window: float
    level: float
    seconds: float

    @property
    def pixels(self) -> int:
        return self.image.shape[1]

    @property
    def imageIjkToRas(self) -> np.ndarray:
        return CrossSections.straightenedIjkToRas(self.parameters.stepMm, self.frames.spacingMm, self.pixels)

    def lumenSummary(self) -> dict | None:
        """Smallest, largest and median lumen area, and where along the curve (arc length) they are."""
        if self.lumen is None:
            return None
        area = self.lumen.areaMm2
        measured = np.flatnonzero(np.isfinite(area))
        summary = {"source": self.lumenSource, "planesMeasured": int(len(measured)),
                   "planesWithoutLumen": int(len(area) - len(measured)),
                   "planesWhereLumenTouchesTheBorder": int(self.lumen.touchesBorder.sum())}
        if len(measured):
            smallest, largest = measured[np.argmin(area[measured])], measured[np.argmax(area[measured])]
            summary.update(
                minAreaMm2=float(area[smallest]), minAreaArcLengthMm=float(self.frames.arcLengthsMm[smallest]),
                minAreaPlane=int(smallest), maxAreaMm2=float(area[largest]),
                maxAreaArcLengthMm=float(self.frames.arcLengthsMm[largest]), maxAreaPlane=int(largest),
                medianAreaMm2=float(np.median(area[measured])))
        return summary

    def summary(self) -> dict:
        planes, rows, columns = self.image.shape[:3]
        return {
            "sectionType": self.sectionType,
            "parameters": dataclasses.asdict(self.parameters),
            "interpolationUsed": self.interpolation,
            "curveLengthMm": self.frames.curveLengthMm,
            "planeCount": planes,
            "imageSize": [columns, rows, planes],
            "spacingMm": [self.parameters.stepMm, self.parameters.stepMm, self.frames.spacingMm],
            "ruling_RAS": self.ruling_RAS.tolist(),
            "firstAxisAtStart_RAS": self.frames.axesU[0].tolist(),
            "frame": "rotation-minimizing (double reflection); columns i along the first axis u, rows j along "
                     "v = tangent x u, slices k along the curve; the curve on the centre pixel",
            "voxelsOutsideVolume": int((~self.insideMask).sum()),
            "lumen": self.lumenSummary(),
            "seconds": self.seconds,
        }


@dataclasses.dataclass
class RotationSeries:
    """N ruled sections at rotations spread over 180 degrees, one per slice, on one canvas (computeRotationSeries)."""

    image: np.ndarray  # (rotations, rows, columns)
    insideMask: np.ndarray  # (rotations, rows, columns): on the section and inside the volume
    rotationsDeg: np.ndarray
    stepMm: float
    firstRowOffsetMm: float  # coordinate along each ruling of the canvas's row 0, from the curve's first point
    window: float
    level: float
    # (rotations, rows, columns, 3) float32: the world RAS point each pixel of each rotation was sampled from (NaN
    # off that rotation's section), the contract of every flattened image: each pixel maps back to its 3D point.
    mapping_RAS: np.ndarray | None = None

    @property
    def imageIjkToRas(self) -> np.ndarray:
        return mrml.flattenedIjkToRas(self.stepMm, self.firstRowOffsetMm)


def rotationSeriesDeg(firstDeg: float, count: int) -> np.ndarray:
    """The rotations of a rotational series of count sections: firstDeg + 180 k / count, k = 0 .. count - 1."""
    return firstDeg + 180.0 * np.arange(count) / count


class CrossSectionLogic(SectionLogic):
    """SectionLogic with cross-sections along a curve and rotational series of ruled sections."""

    def computeCrossSections(self, volumeNode, curveNode, parameters: CrossSectionParameters | None = None,
                             segmentationNode=None, outputs: CrossSectionOutputs | None = None,
                             progress=None, segmentId: str | None = None) -> CrossSectionResult:
        """Planes perpendicular to curveNode through volumeNode (see the module notes); updates or creates the output
        nodes. segmentationNode: a label map volume whose segmentationLabel (or non-zero labels) is the lumen, or a
        vtkMRMLSegmentationNode whose segment segmentId is (read as a binary labelmap; nothing added to the scene)."""
        startTime = time.perf_counter()
        parameters = dataclasses.replace(parameters) if parameters else CrossSectionParameters()
        parameters.validate()
        if segmentationNode is not None and parameters.lumenThresholdHu is not None:
            raise CurvedSectionsError("give either a segmentation or a lumen threshold, not both")
        outputs = dataclasses.replace(outputs) if outputs else CrossSectionOutputs()
        volumeArray = mrml.scalarVolumeArray(volumeNode)
        if volumeArray.ndim != 3:
            raise CurvedSectionsError(f"cross-sections need a scalar volume; {mrml.nodeName(volumeNode)} is a colour "
                                      "volume")
        self._checkOutputsAreNotInputs(outputs, volumeNode, curveNode, segmentationNode)
        curveName = f"curve {mrml.nodeName(curveNode)}"
        curvePoints = validatedPolyline(mrml.curvePoints_World(curveNode), curveName)
        _report(progress, 0.0, "Computing the planes")
        ruling = rulingVector(directrixFrame(curvePoints, parameters.stepMm, curveName), 0.0)
        frames = CrossSections.planeFrames(curvePoints, parameters.planeSpacingMm, ruling, curveName)
        pixels = CrossSections.planePixelCount(parameters.sizeMm, parameters.stepMm)
        CrossSections.checkVoxelCount(frames.count, pixels)
        points_RAS = CrossSections.planeGridPoints(frames, pixels, parameters.stepMm)
        _report(progress, 0.2, "Sampling the volume")
        image, inside, interpolation = self._sampleVolume(volumeNode, volumeArray, points_RAS,
                                                          parameters.interpolation)
        _refuseSectionsEntirelyOutside(inside, volumeNode, [curveName])
        lumen = lumenSource = None
        if segmentationNode is not None or parameters.lumenThresholdHu is not None:
            _report(progress, 0.6, "Measuring the lumen")
            if segmentationNode is not None and segmentationNode.IsA("vtkMRMLSegmentationNode"):
                field = self._segmentIndicator(segmentationNode, segmentId, points_RAS)
                threshold = SEGMENTATION_THRESHOLD
                lumenSource = {"segmentation": mrml.nodeName(segmentationNode), "segment": segmentId}
            elif segmentationNode is not None:
                field = self._segmentationIndicator(segmentationNode, parameters.segmentationLabel, points_RAS)
                threshold = SEGMENTATION_THRESHOLD
                lumenSource = {"segmentation": mrml.nodeName(segmentationNode), "label": parameters.segmentationLabel}
            else:
                field = np.where(inside, image, -np.inf)
                threshold = float(parameters.lumenThresholdHu)
                lumenSource = {"thresholdHu": threshold}
            lumen = lumenMeasures(field, threshold, parameters.stepMm)
        window, level = mrml.windowLevel(volumeNode, volumeArray)
        result = CrossSectionResult(outputs, frames, image, points_RAS, inside, lumen, lumenSource, ruling,
                                    interpolation, parameters, window, level, 0.0)
        _report(progress, 0.9, "Writing the output nodes")
        self._writeCrossSectionOutputs(result, volumeNode, curveNode)
        result.seconds = time.perf_counter() - startTime
        _reportDone(progress)
        logging.info("Cross-sections of %s along %s: %d planes of %d x %d pixels in %.3f s", mrml.nodeName(volumeNode),
                     mrml.nodeName(curveNode), frames.count, pixels, pixels, result.seconds)
        return result

    @staticmethod
    def _segmentationIndicator(segmentationNode, label, points_RAS) -> np.ndarray:
        """The segment's indicator (1 in it, 0 outside) sampled linearly at the points, in the label map's geometry."""
        labels = mrml.scalarVolumeArray(segmentationNode)
        if labels.ndim != 3:
            raise CurvedSectionsError(f"segmentation {mrml.nodeName(segmentationNode)} must be a label map")
        indicator = (labels == label) if label is not None else (labels != 0)
        if not indicator.any():
            what = f"label {label}" if label is not None else "any label"
            raise CurvedSectionsError(f"segmentation {mrml.nodeName(segmentationNode)} holds no voxel of {what}")
        indicator = indicator.view(np.uint8)
        transformNode = segmentationNode.GetParentTransformNode()
        if transformNode is None or transformNode.IsTransformToWorldLinear():
            values, _ = sampleArrayWorld(indicator, points_RAS, mrml.worldToIjkMatrix(segmentationNode), "linear", 0.0)
        else:
            values, _ = sampleArray(indicator, mrml.worldToIjkPoints(segmentationNode, points_RAS), "linear", 0.0)
        return values

    @staticmethod
    def _segmentIndicator(segmentationNode, segmentId, points_RAS) -> np.ndarray:
        """The indicator of one segment of a segmentation node sampled linearly at the points: its binary labelmap
        (vtkSlicerSegmentationsModuleLogic.GetSegmentBinaryLabelmapRepresentation, the parent transform applied),
        where a shared labelmap layer holds the segment's voxels under its label value."""
        segmentation = segmentationNode.GetSegmentation()
        segment = segmentation.GetSegment(segmentId) if segmentId else None
        if segment is None:
            raise CurvedSectionsError(f"segmentation {mrml.nodeName(segmentationNode)} has no segment {segmentId!r}")
        image = slicer.vtkOrientedImageData()
        if not slicer.vtkSlicerSegmentationsModuleLogic.GetSegmentBinaryLabelmapRepresentation(
                segmentationNode, segmentId, image, True) or image.GetPointData().GetScalars() is None:
            raise CurvedSectionsError(f"segment {segment.GetName()} of {mrml.nodeName(segmentationNode)} has no "
                                      "binary labelmap")
        dimensions = image.GetDimensions()
        labels = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(dimensions[::-1])
        indicator = labels == segment.GetLabelValue()
        if not indicator.any():
            raise CurvedSectionsError(f"segment {segment.GetName()} of {mrml.nodeName(segmentationNode)} is empty")
        imageToWorld = vtk.vtkMatrix4x4()
        image.GetImageToWorldMatrix(imageToWorld)
        extent = image.GetExtent()  # voxel (0, 0, 0) of the array is the extent's first corner
        ijkToRas = mrml.matrixToNumpy(imageToWorld) @ np.array(
            [[1, 0, 0, extent[0]], [0, 1, 0, extent[2]], [0, 0, 1, extent[4]], [0, 0, 0, 1]], dtype=float)
        values, _ = sampleArrayWorld(np.ascontiguousarray(indicator.view(np.uint8)), points_RAS,
                                     np.linalg.inv(ijkToRas), "linear", 0.0)
        return values

    def _writeCrossSectionOutputs(self, result: CrossSectionResult, volumeNode, curveNode) -> None:
        with self._outputNodes(result.outputs, mrml.nodeName(curveNode)) as ensure:
            straightened = ensure("straightenedVolumeNode", mrml.outputVolumeClass(volumeNode), "cross-sections")
            mapping = ensure("mappingVolumeNode", "vtkMRMLVectorVolumeNode", "cross-sections mapping")
            ijkToRas = result.imageIjkToRas
            mrml.updateVolumeNodeSharingArray(straightened, result.image, ijkToRas)
            mrml.updateVolumeNodeSharingArray(mapping, result.mapping_RAS, ijkToRas)
            mapping.SetHideFromEditors(True)
            straightened.SetNodeReferenceID(mrml.MAPPING_REFERENCE_ROLE, mapping.GetID())
            straightened.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(dataclasses.asdict(result.parameters)))
            straightened.SetAttribute(SECTION_TYPE_ATTRIBUTE, result.sectionType)
            self._showLikeInput(straightened, volumeNode, result.window, result.level)

    def computeRotationSeries(self, volumeNode, curveNode, parameters: RuledSectionParameters | None = None,
                              count: int = 12, progress=None) -> RotationSeries:
        """count ruled sections with rotations parameters.rotationDeg + 180 k / count, k = 0 .. count - 1, one per
        slice, all the same size: each section's rows placed so that the curve's first point is on the same row
        (row 0 is firstRowOffsetMm along each ruling), its columns from column 0; pixels off a section or outside
        the volume get the volume's minimum. The scene is left as it was. progress(fraction, stage): called before
        each section (it may raise SectionCancelled)."""
        if not isinstance(count, (int, np.integer)) or not 1 <= count <= MAX_ROTATIONS:
            raise CurvedSectionsError(f"the number of rotations must be an integer from 1 to {MAX_ROTATIONS}, "
                                      f"got {count!r}")
        parameters = dataclasses.replace(parameters) if parameters else RuledSectionParameters()
        rotationsDeg = rotationSeriesDeg(parameters.rotationDeg, count)
        outputs = SectionOutputs()
        sections = []
        try:
            for index, rotationDeg in enumerate(rotationsDeg):
                _report(progress, index / count, f"Rotation {rotationDeg:g} degrees ({index + 1} of {count})")
                result = self.computeRuledSection(volumeNode, curveNode,
                                                  dataclasses.replace(parameters, rotationDeg=float(rotationDeg)),
                                                  outputs)
                outputs = result.outputs
                firstRow = int(round(result.grid.firstRowOffsetMm / result.grid.stepMm))
                sections.append((result.image, result.insideMask, firstRow,
                                 np.array(result.mapping_RAS, dtype=np.float32)))  # a copy: the cache may reuse it
        finally:
            for field in dataclasses.fields(outputs):
                node = getattr(outputs, field.name)
                if node is not None and node.GetScene() is self.scene:
                    displayNodes = [node.GetNthDisplayNode(index) for index in range(node.GetNumberOfDisplayNodes())]
                    for display in [node] + [display for display in displayNodes if display is not None]:
                        self.scene.RemoveNode(display)
        top = max(-firstRow for _, _, firstRow, _ in sections)  # canvas rows below the curve's first point
        rows = top + max(image.shape[0] + firstRow for image, _, firstRow, _ in sections)
        columns = max(image.shape[1] for image, _, _, _ in sections)
        if count * rows * columns > MAX_ROTATION_SERIES_PIXELS:
            raise CurvedSectionsError(f"the rotational series would be {count} x {columns} x {rows} pixels, over the "
                                      f"limit of {MAX_ROTATION_SERIES_PIXELS:,}; use fewer rotations or a larger step")
        first = sections[0][0]
        canvas = np.full((count, rows, columns), mrml.fillValue(volumeNode), dtype=first.dtype)
        insideMask = np.zeros((count, rows, columns), bool)
        mapping = np.full((count, rows, columns, 3), np.nan, dtype=np.float32)
        for index, (image, inside, firstRow, points) in enumerate(sections):
            start = top + firstRow
            canvas[index, start:start + image.shape[0], :image.shape[1]] = image
            insideMask[index, start:start + image.shape[0], :image.shape[1]] = inside
            mapping[index, start:start + image.shape[0], :image.shape[1]] = points
        window, level = mrml.windowLevel(volumeNode)
        stepMm = float(parameters.stepMm)
        _reportDone(progress)
        return RotationSeries(canvas, insideMask, rotationsDeg, stepMm, -top * stepMm, window, level, mapping)
