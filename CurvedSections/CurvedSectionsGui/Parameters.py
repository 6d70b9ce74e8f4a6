"""The module's parameter node (slicer.parameterNodeWrapper) and the choices of its enum parameters.

The names, defaults, choices and ranges are those of CurvedSectionsLib.Request (the one description of a section
request; the sliders may offer a narrower range): Testing/test_Request.py reads this file and checks them.
"""

import enum
from typing import Annotated

from slicer import (
    vtkMRMLLabelMapVolumeNode,
    vtkMRMLMarkupsCurveNode,
    vtkMRMLMarkupsPlaneNode,
    vtkMRMLModelNode,
    vtkMRMLScalarVolumeNode,
    vtkMRMLSegmentationNode,
    vtkMRMLVectorVolumeNode,
)
from slicer.i18n import tr as _
from slicer.parameterNodeWrapper import Choice, WithinRange, parameterNodeWrapper

# Parameters the widget code keeps in step with a widget (parameterNodeWrapper has no connector for a
# list of nodes): parameter name -> widget name.
PARAMETERS_BOUND_IN_CODE = {"inputCurves": "freeformCurvesListWidget", "lumenSegmentation": "lumenSegmentSelector",
                            "lumenSegmentId": "lumenSegmentSelector"}


#
# Choices
#


class SectionType(enum.Enum):
    ruled = "ruled"
    freeform = "freeform"

    def label(self):
        return {SectionType.ruled: _("Ruled: along one curve"),
                SectionType.freeform: _("Free-form: through several curves")}[self]


class SlabMode(enum.Enum):
    none = "none"
    max = "max"
    min = "min"
    mean = "mean"

    def label(self):
        return {SlabMode.none: _("None (thin section)"), SlabMode.max: _("Maximum (MIP)"),
                SlabMode.min: _("Minimum (MinIP)"), SlabMode.mean: _("Mean")}[self]


class PlaneOrientation(enum.Enum):
    automatic = "automatic"
    planeNode = "planeNode"
    sliceView = "sliceView"

    def label(self):
        return {PlaneOrientation.automatic: _("Automatic (across the reference curve)"),
                PlaneOrientation.planeNode: _("Normal of a markups plane"),
                PlaneOrientation.sliceView: _("Normal of a slice view")}[self]


class DistortionOverlay(enum.Enum):
    """The values of WidgetSupport.DISTORTION_OVERLAY_CHOICES: none or a measure of the distortion map."""

    none = "none"
    angularDistortion = "angularDistortion"
    areaRatio = "areaRatio"
    lengthRatioAcrossLines = "lengthRatioAcrossLines"

    def label(self):
        return {DistortionOverlay.none: _("None"),
                DistortionOverlay.angularDistortion: _("Angular distortion \u03c31/\u03c32 (blue 1, red 1.5)"),
                DistortionOverlay.areaRatio: _("Area ratio (blue 0.5, red 1.5)"),
                DistortionOverlay.lengthRatioAcrossLines: _("Length ratio across the lines (blue 0.5, red 1.5)")}[self]


class LumenSource(enum.Enum):
    """Where the cross-sections' lumen measures come from (CrossSectionParameters): none, a segment of a
    segmentation, or the region at or above an intensity threshold."""

    none = "none"
    segment = "segment"
    threshold = "threshold"

    def label(self):
        return {LumenSource.none: _("None (no lumen measures)"), LumenSource.segment: _("Segment of a segmentation"),
                LumenSource.threshold: _("Intensity threshold")}[self]


#
# CurvedSectionsParameterNode
#


@parameterNodeWrapper
class CurvedSectionsParameterNode:
    """The module's state, saved with the scene.

    inputVolume - the volume that is cut.
    sectionType - ruled (one curve) or free-form (several curves).
    inputCurve - ruled: the curve the surface follows.
    inputCurves - free-form: the boundary curves, in order.
    stepMm - pixel size of the flattened image and sampling step on the surface, in mm.
    interpolation - how the volume is sampled.
    slabMode, slabThicknessMm, slabSampleCount - a thick section: maximum, minimum or mean of that many
        samples across that thickness along the surface normal.
    rotationDeg - ruled: rotation of the (parallel) rulings about the curve's main axis, in degrees.
    halfWidthMm - ruled: extent of the surface along the rulings on either side of the curve, in mm.
    referenceU - free-form: position u0 (0 to 1 along the curves) of the reference curve.
    planeOrientation, planeNode, planeSliceViewName - free-form: the orientation of the planes along which
        distances are kept: automatic, the normal of a markups plane, or the normal of a slice view.
    orientCurves - free-form: reverse curves drawn the other way round.
    gridSpacingMm - free-form: spacing of the lines of the grid overlay.
    autoUpdate - recompute a moment after an input or parameter changes (after the first Apply).
    tubeDiameterMm - diameter of the input curves drawn as tubes.
    showGridOverlay - free-form: show the grid overlay on the flattened view.
    distortionOverlay - free-form: a measure of the distortion map shown in colour over the flattened view (or
        none); while it is shown, the previews computed during a drag update the distortion map too.
    outputSurfaceModel, outputFlattenedVolume, outputGridOverlay, outputDistortionMap - the outputs, created
        by the first Apply and updated in place after.
    crossSectionSpacingMm, crossSectionSizeMm, crossSectionStepMm - cross-sections along inputCurve
        (`curved-sections cross-sections` --spacing, --size, --step; a spacing of 0 is the step: the straightened
        volume).
    lumenSource, lumenSegmentation, lumenSegmentId, lumenThresholdHu - the cross-sections' lumen measures.
    rotationCount - ruled: sections of the rotational series (`ruled --rotations N`), over 180 degrees.
    outputStraightenedVolume, outputRotationSeries - the cross-sections' and the rotational series' volumes.
    """

    inputVolume: vtkMRMLScalarVolumeNode
    sectionType: SectionType = SectionType.ruled
    inputCurve: vtkMRMLMarkupsCurveNode
    inputCurves: list[vtkMRMLMarkupsCurveNode]
    stepMm: Annotated[float, WithinRange(0.05, 20.0)] = 1.0
    interpolation: Annotated[str, Choice(["nearest", "linear", "cubic"])] = "linear"
    slabMode: SlabMode = SlabMode.none
    slabThicknessMm: Annotated[float, WithinRange(0.0, 100.0)] = 5.0
    slabSampleCount: Annotated[int, WithinRange(1, 99)] = 9
    rotationDeg: Annotated[float, WithinRange(-180.0, 180.0)] = 0.0
    halfWidthMm: Annotated[float, WithinRange(0.1, 500.0)] = 40.0
    referenceU: Annotated[float, WithinRange(0.0, 1.0)] = 0.5
    planeOrientation: PlaneOrientation = PlaneOrientation.automatic
    planeNode: vtkMRMLMarkupsPlaneNode
    planeSliceViewName: Annotated[str, Choice(["Red", "Yellow", "Green"])] = "Red"
    orientCurves: bool = True
    gridSpacingMm: Annotated[float, WithinRange(1.0, 100.0)] = 10.0
    autoUpdate: bool = True
    tubeDiameterMm: Annotated[float, WithinRange(0.1, 20.0)] = 2.0
    showGridOverlay: bool = True
    distortionOverlay: DistortionOverlay = DistortionOverlay.none
    outputSurfaceModel: vtkMRMLModelNode
    outputFlattenedVolume: vtkMRMLScalarVolumeNode
    outputGridOverlay: vtkMRMLLabelMapVolumeNode
    outputDistortionMap: vtkMRMLVectorVolumeNode
    crossSectionSpacingMm: Annotated[float, WithinRange(0.0, 50.0)] = 0.0
    crossSectionSizeMm: Annotated[float, WithinRange(1.0, 500.0)] = 60.0
    crossSectionStepMm: Annotated[float, WithinRange(0.05, 20.0)] = 1.0
    lumenSource: LumenSource = LumenSource.none
    lumenSegmentation: vtkMRMLSegmentationNode
    lumenSegmentId: str = ""
    lumenThresholdHu: Annotated[float, WithinRange(-1024.0, 3071.0)] = 200.0
    rotationCount: Annotated[int, WithinRange(2, 360)] = 12
    outputStraightenedVolume: vtkMRMLScalarVolumeNode
    outputRotationSeries: vtkMRMLScalarVolumeNode
