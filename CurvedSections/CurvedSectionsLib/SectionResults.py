"""The results of the headless logic: the output nodes of a section, and what a ruled or free-form section
computed (its image, mapping, surface, parameters), with the summary that report.json, the module's status line
and the web page show."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.geometry.CoonsSurface import CoonsGrid, CoonsSurface, gridAreaMm2
from CurvedSectionsLib.geometry.Distortion import distortionSummary
from CurvedSectionsLib.geometry.flattening.Flatten import FlattenedSurface
from CurvedSectionsLib.geometry.RuledSurface import RuledSurfaceGrid
from CurvedSectionsLib.Request import FreeformSectionParameters, RuledSectionParameters


@dataclasses.dataclass
class SectionOutputs:
    surfaceModelNode: object = None
    flattenedVolumeNode: object = None
    mappingVolumeNode: object = None
    gridOverlayVolumeNode: object = None  # free-form: label map of the lines C'_h and the reference curve
    distortionVolumeNode: object = None  # free-form: area ratio, angular distortion, length ratio across lines
    curvesModelNode: object = None  # free-form: boundary and side curves


@dataclasses.dataclass
class RuledSectionResult:
    sectionType = "ruled"  # a class attribute, not a field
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

    @property
    def imageIjkToRas(self) -> np.ndarray:
        return mrml.flattenedIjkToRas(self.grid.stepMm, self.grid.firstRowOffsetMm)

    def summary(self) -> dict:
        rows, columns = self.image.shape[:2]  # (rows, columns, 3) for a colour volume
        return {
            "sectionType": self.sectionType,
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


@dataclasses.dataclass
class FreeformSectionResult:
    sectionType = "freeform"  # a class attribute, not a field
    outputs: SectionOutputs
    surface: CoonsSurface
    grid: CoonsGrid  # the (v, u) grid of the 3D mesh
    texture: np.ndarray  # (grid rows, grid columns): the volume sampled at the mesh points
    flattening: FlattenedSurface
    image: np.ndarray  # (rows, columns): the flattened image
    insideMask: np.ndarray  # (rows, columns): True where a quad covers the pixel and its point is in the volume
    distortion: np.ndarray | None  # (rows, columns, 3): DISTORTION_COMPONENTS; None in a preview (unless
    # parameters.previewDistortion)
    distortionSummary: dict | None  # None in a preview
    gridLabels: np.ndarray  # (rows, columns) uint8: 1 lines C'_h, 2 reference curve C'_u0
    interpolation: str
    parameters: FreeformSectionParameters
    window: float
    level: float
    warnings: list
    surfaceReused: bool  # the surface came from the cache: only the flattening was recomputed
    seconds: float
    coverage: float = float("nan")  # the surface area the covered pixels stand for / the surface's (Coverage)
    leftOut: list = dataclasses.field(default_factory=list)  # Coverage.leftOut: which patches, which side
    planeNormalChoice: str = ""  # which normal was used and why (Orientation)

    @property
    def mapping_RAS(self) -> np.ndarray:
        """(rows, columns, 3): the world RAS point of each flattened pixel (NaN where no quad covers it)."""
        return self.flattening.mapping_RAS

    @property
    def imageIjkToRas(self) -> np.ndarray:
        return mrml.flattenedIjkToRas(self.flattening.stepMm, self.flattening.originYMm)

    def summary(self) -> dict:
        gridRows, gridColumns = self.grid.shape
        rows, columns = self.image.shape[:2]  # (rows, columns, 3) for a colour volume
        flattening = self.flattening
        return {
            "sectionType": self.sectionType,
            "parameters": dataclasses.asdict(self.parameters),
            "interpolationUsed": self.interpolation,
            "curveCount": self.surface.curveCount,
            "curves": [{"name": curve.name, "lengthMm": curve.lengthMm, "reversed": flipped}
                       for curve, flipped in zip(self.surface.curves, self.surface.reversedFlags)],
            "distancesBetweenCurvesMm": np.diff(self.surface.knotsMm).tolist(),
            "surfaceAreaMm2": gridAreaMm2(self.grid.points_RAS),
            "gridSize": [gridColumns, gridRows],
            "curveRows": self.grid.curveRows.tolist(),
            "imageSize": [columns, rows],
            "spacingMm": [flattening.stepMm, flattening.stepMm],
            "planeNormal_RAS": flattening.planeNormal_RAS.tolist(),
            "planeNormalChoice": self.planeNormalChoice,
            "coverage": self.coverage,
            "leftOut": self.leftOut,
            "referenceCurveLengthMm": float(np.linalg.norm(np.diff(flattening.reference.points_RAS, axis=0),
                                                           axis=1).sum()),
            "rowsAlongIncreasingU": flattening.rowsAlongIncreasingU,
            "pixelsUncovered": int((~flattening.covered).sum()),
            "pixelsOutsideVolume": int((flattening.covered & ~self.insideMask).sum()),
            "distortion": self.distortionSummary,
            "warnings": list(self.warnings),
            "surfaceReused": self.surfaceReused,
            "seconds": self.seconds,
        }
