"""Headless logic: from MRML input nodes to MRML output nodes. Works on a plain vtkMRMLScene.

All computing happens before any output node is touched, and input nodes are only read, so a
failure leaves the scene as it was.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time

import numpy as np

from . import MrmlAdapters as mrml
from .Curves import cumulativeArcLengthMm, validatedPolyline
from .Errors import CurvedSectionsError
from .RuledSurface import RuledSurfaceGrid, checkPixelCount, ruledSurfaceGrid
from .Sampling import applyHomogeneous, sampleArray, validateInterpolation

# Largest flattened image computed, in pixels (e.g. 4096 x 4096). The surface, the mapping
# (3 doubles a pixel) and the image of a request this size take about 0.8 GB together.
MAX_OUTPUT_PIXELS = 4096 * 4096

PARAMETERS_ATTRIBUTE = "CurvedSections.Parameters"


@dataclasses.dataclass
class RuledSectionParameters:
    rotationDeg: float = 0.0
    halfWidthMm: float = 40.0
    stepMm: float = 1.0
    interpolation: str = "linear"  # nearest | linear | cubic

    def validate(self) -> None:
        for name in ("rotationDeg", "halfWidthMm", "stepMm"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value):
                raise CurvedSectionsError(f"{name} must be a finite number, got {value!r}")
        if self.stepMm <= 0:
            raise CurvedSectionsError(f"step must be > 0 mm, got {self.stepMm}")
        if self.halfWidthMm <= 0:
            raise CurvedSectionsError(f"half-width must be > 0 mm, got {self.halfWidthMm}")
        validateInterpolation(self.interpolation)


@dataclasses.dataclass
class SectionOutputs:
    surfaceModelNode: object = None
    flattenedVolumeNode: object = None
    mappingVolumeNode: object = None


@dataclasses.dataclass
class RuledSectionResult:
    outputs: SectionOutputs
    grid: RuledSurfaceGrid
    image: np.ndarray  # (rows, columns): rows along the ruling, columns along the directrix
    insideMask: np.ndarray  # (rows, columns): True where the pixel is on the surface and inside the volume
    curveLengthMm: float
    interpolation: str
    parameters: RuledSectionParameters
    window: float
    level: float
    seconds: float

    @property
    def mapping_RAS(self) -> np.ndarray:
        """(rows, columns, 3): the world RAS point each flattened pixel was sampled from (NaN off the surface)."""
        return self.grid.points_RAS

    def summary(self) -> dict:
        rows, columns = self.image.shape
        return {
            "sectionType": "ruled",
            "parameters": dataclasses.asdict(self.parameters),
            "interpolationUsed": self.interpolation,
            "curveLengthMm": self.curveLengthMm,
            "flattenedLengthMm": self.grid.flattenedLengthMm,
            "imageSize": [columns, rows],
            "spacingMm": [self.grid.stepMm, self.grid.stepMm],
            "firstRowOffsetMm": self.grid.firstRowOffsetMm,
            "directrixRowRange": [float(self.grid.directrixRows.min()), float(self.grid.directrixRows.max())],
            "ruling_RAS": self.grid.ruling_RAS.tolist(),
            "pcaAxes_RAS": {"a": self.grid.frame.axisA_RAS.tolist(), "b": self.grid.frame.axisB_RAS.tolist(),
                            "c": self.grid.frame.axisC_RAS.tolist()},
            "pcaEigenvaluesMm2": self.grid.frame.eigenvaluesMm2.tolist(),
            "planeNormalIsDegenerate": self.grid.frame.planeNormalIsDegenerate,
            "pixelsOffSurface": int((~self.grid.onSurface).sum()),
            "pixelsOutsideVolume": int((self.grid.onSurface & ~self.insideMask).sum()),
            "seconds": self.seconds,
        }


class CurvedSectionsLogic:
    """Computes curved sections of volume nodes in the given scene."""

    def __init__(self, scene):
        if scene is None:
            raise CurvedSectionsError("no MRML scene given")
        self.scene = scene

    def computeRuledSection(self, volumeNode, curveNode, parameters: RuledSectionParameters | None = None,
                            outputs: SectionOutputs | None = None) -> RuledSectionResult:
        """Ruled section along curveNode through volumeNode; updates or creates the output nodes."""
        startTime = time.perf_counter()
        parameters = dataclasses.replace(parameters) if parameters else RuledSectionParameters()
        parameters.validate()
        outputs = dataclasses.replace(outputs) if outputs else SectionOutputs()
        volumeArray = mrml.scalarVolumeArray(volumeNode)
        self._checkOutputsAreNotInputs(outputs, volumeNode, curveNode)
        curveName = f"curve {mrml.nodeName(curveNode)}"
        curvePoints = validatedPolyline(mrml.curvePoints_World(curveNode), curveName)
        curveLengthMm = float(cumulativeArcLengthMm(curvePoints)[-1])
        # Bounds known before anything is resampled; the exact size is checked before allocating.
        checkPixelCount(2 * int(parameters.halfWidthMm / parameters.stepMm + 1e-9) + 1, 1, MAX_OUTPUT_PIXELS)
        if curveLengthMm / parameters.stepMm > MAX_OUTPUT_PIXELS:
            raise CurvedSectionsError(f"{curveName} is {curveLengthMm:.1f} mm long: sampling it every "
                                      f"{parameters.stepMm} mm would take over {MAX_OUTPUT_PIXELS:,} samples")

        grid = ruledSurfaceGrid(curvePoints, parameters.stepMm, parameters.halfWidthMm,
                                parameters.rotationDeg, curveName, maxPixels=MAX_OUTPUT_PIXELS)
        labelmap = mrml.isLabelmap(volumeNode)
        interpolation = "nearest" if labelmap else parameters.interpolation
        image, inside = sampleArray(
            volumeArray, applyHomogeneous(mrml.worldToIjkMatrix(volumeNode), grid.points_RAS),
            interpolation, mrml.fillValue(volumeNode), outputDtype=None if labelmap else np.float32)
        window, level = mrml.windowLevel(volumeNode, volumeArray)
        result = RuledSectionResult(outputs, grid, image, inside, curveLengthMm, interpolation, parameters,
                                    window, level, 0.0)
        self._writeOutputs(result, volumeNode, curveNode)
        result.seconds = time.perf_counter() - startTime
        logging.info("Ruled section of %s along %s: %d x %d pixels in %.3f s", mrml.nodeName(volumeNode),
                     mrml.nodeName(curveNode), image.shape[1], image.shape[0], result.seconds)
        return result

    @staticmethod
    def _checkOutputsAreNotInputs(outputs: SectionOutputs, *inputNodes) -> None:
        for field in dataclasses.fields(outputs):
            node = getattr(outputs, field.name)
            if node is not None and any(node is inputNode for inputNode in inputNodes):
                raise CurvedSectionsError(f"output {field.name} is the input node {mrml.nodeName(node)}; "
                                          "inputs are never overwritten")

    def _writeOutputs(self, result: RuledSectionResult, volumeNode, curveNode) -> None:
        """Creates missing output nodes and fills all of them; removes the new ones on failure."""
        outputs = result.outputs
        labelmap = mrml.isLabelmap(volumeNode)
        baseName = mrml.nodeName(curveNode)
        created = []

        def ensure(fieldName: str, className: str, suffix: str):
            if getattr(outputs, fieldName) is None:
                node = mrml.addNode(self.scene, className, f"{baseName} {suffix}")
                created.append(node)
                setattr(outputs, fieldName, node)
            return getattr(outputs, fieldName)

        try:
            flattenedClass = "vtkMRMLLabelMapVolumeNode" if labelmap else "vtkMRMLScalarVolumeNode"
            flattened = ensure("flattenedVolumeNode", flattenedClass, "flattened")
            mapping = ensure("mappingVolumeNode", "vtkMRMLVectorVolumeNode", "mapping")
            surface = ensure("surfaceModelNode", "vtkMRMLModelNode", "surface")
            ijkToRas = mrml.flattenedIjkToRas(result.grid.stepMm, result.grid.firstRowOffsetMm)
            mrml.updateVolumeNode(flattened, result.image[np.newaxis], ijkToRas)
            mrml.updateVolumeNode(mapping, result.mapping_RAS[np.newaxis], ijkToRas)
            mapping.SetHideFromEditors(True)  # an internal companion of the flattened volume
            flattened.SetNodeReferenceID(mrml.MAPPING_REFERENCE_ROLE, mapping.GetID())
            flattened.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(dataclasses.asdict(result.parameters)))
            colorNodeId = None
            if labelmap:
                mrml.setLabelDisplay(flattened, volumeNode)
                colorNodeId = volumeNode.GetDisplayNode().GetColorNodeID() if volumeNode.GetDisplayNode() else None
            else:
                mrml.setGreyDisplay(flattened, result.window, result.level)
            mrml.updateSurfaceModelNode(surface, result.grid.surfacePointsClamped_RAS(), result.grid.onSurface,
                                        result.image, result.window, result.level, colorNodeId)
        except Exception:
            for node in created:
                self.scene.RemoveNode(node)
            raise
