"""What the Slicer module's widget needs besides the section logic, with MRML nodes only: no qt and no
slicer.app, so that it runs (and is tested) without the Slicer application.

- the layout of the module (slice views, 3D view, one slice view for the flattened image) and its
  registration with a layout node;
- the library's parameters and outputs from the module's parameter node;
- the plane orientation of a free-form flattening from a markups plane or a slice view;
- clicks in the flattened view: display position -> flattened frame -> pixel -> patient point, and back;
- readings of markups placed on the flattened view (3D points, image and surface lengths);
- display helpers: curves as tubes, nodes hidden from or shown only in the flattened view (views added later
  show the hidden nodes too: NewViewFollower), the distortion overlay (one measure of a free-form section's
  distortion map, coloured, over the flattened image);
- when an auto-update recomputes: AutoUpdatePolicy, from CurvedSectionsLib.AutoUpdate (shared with the web page).
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np
import slicer
import vtk

from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.geometry.Distortion import (DISTORTION_COMPONENTS, OVERLAY_OPACITY, OVERLAY_RANGES, OVERLAY_THRESHOLD, overlayColourTable,
                         overlayValues)
from CurvedSectionsLib.AutoUpdate import (  # noqa: F401 (the widget's names of them)
    AUTO_UPDATE_DELAY_MS, AUTO_UPDATE_MAX_WAIT_MS, DRAG_UPDATE_DELAY_MS, SLOW_UPDATE_SECONDS, AutoUpdatePolicy)
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib import Request
from CurvedSectionsLib.Logic import FreeformSectionParameters, RuledSectionParameters, SectionOutputs
from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE, nodeName, nodesByClass

# The slice view that shows the flattened image. It is in its own view group, so that Slicer's own
# crosshair jumps (which move the views of one group together) never move it with the patient views.
FLATTENED_VIEW_NAME = "CurvedSectionsFlattened"
FLATTENED_VIEW_GROUP = 1
PATIENT_VIEW_GROUP = 0
PATIENT_SLICE_VIEW_NAMES = ("Red", "Yellow", "Green")
# First layout id tried; ids held by other layouts are skipped (see registerLayout).
LAYOUT_ID = 5601

# Mouse press and release at most this far apart (display pixels) make a click, not a drag.
CLICK_TOLERANCE_PIXELS = 3

# The distortion overlay: "none" or one of Distortion.DISTORTION_COMPONENTS, shown as the flattened view's
# foreground (the grid overlay stays its label layer), found from the distortion node by this reference.
DISTORTION_OVERLAY_CHOICES = ("none",) + DISTORTION_COMPONENTS
DISTORTION_OVERLAY_REFERENCE_ROLE = "CurvedSectionsDistortionOverlay"
DISTORTION_OVERLAY_MEASURE_ATTRIBUTE = "CurvedSections.DistortionMeasure"
_DISTORTION_OVERLAY_SOURCE_ATTRIBUTE = "CurvedSections.DistortionSource"  # the measure and the map's MTime
# Its colour table (Distortion.OVERLAY_COLOUR_STOPS), made once per scene.
DISTORTION_OVERLAY_COLOR_TAG = "CurvedSectionsDistortion"
DISTORTION_OVERLAY_OPACITY = OVERLAY_OPACITY

# On a display node hidden in some views by hideInView: the IDs of those views (space-separated). Its view list
# then means "every view but these", and NewViewFollower adds the views created later to it.
HIDDEN_IN_VIEWS_ATTRIBUTE = "CurvedSections.HiddenInViews"
VIEW_NODE_CLASSES = ("vtkMRMLSliceNode", "vtkMRMLViewNode")

# Parameter node fields whose change recomputes the section (the others are display settings).
COMPUTE_PARAMETER_NAMES = (
    "inputVolume", "sectionType", "inputCurve", "inputCurves", "stepMm", "interpolation", "slabMode",
    "slabThicknessMm", "slabSampleCount", "rotationDeg", "halfWidthMm", "referenceU", "planeOrientation",
    "planeNode", "planeSliceViewName", "orientCurves", "gridSpacingMm",
)


def plainValue(value):
    """A parameter value as the library takes it: enums by value, nodes by ID, lists as tuples."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, slicer.vtkMRMLNode):
        return value.GetID()
    if isinstance(value, (list, tuple)) or type(value).__name__ == "ObservedList":
        return tuple(plainValue(item) for item in value)
    return value


def computeKey(parameterNode) -> tuple:
    """The values that determine the section: a change of any of them recomputes it."""
    return tuple((name, plainValue(getattr(parameterNode, name))) for name in COMPUTE_PARAMETER_NAMES)


def presentCurves(curveNodes) -> list:
    """The curves of a list that are still in a scene (references to removed nodes read as None)."""
    return [node for node in (curveNodes or []) if node is not None and node.GetScene() is not None]


# --- Layout --------------------------------------------------------------------------------

def _sliceView(tag: str, label: str, color: str, orientation: str, group: int) -> str:
    return (f'<view class="vtkMRMLSliceNode" singletontag="{tag}">'
            f'<property name="orientation" action="default">{orientation}</property>'
            f'<property name="viewlabel" action="default">{label}</property>'
            f'<property name="viewcolor" action="default">{color}</property>'
            f'<property name="viewgroup" action="default">{group}</property>'
            '</view>')


def layoutDescription(flattenedViewName: str = FLATTENED_VIEW_NAME) -> str:
    """3D view and the three patient slice views on top, the flattened image across the bottom (it is
    usually much wider than high: the length of the curve by twice the half-width)."""
    patientViews = "".join(
        f"<item>{_sliceView(tag, label, color, orientation, PATIENT_VIEW_GROUP)}</item>"
        for tag, label, color, orientation in (("Red", "R", "#F34A33", "Axial"),
                                               ("Yellow", "Y", "#EDD54C", "Sagittal"),
                                               ("Green", "G", "#6EB04B", "Coronal")))
    return ('<layout type="vertical" split="true">'
            '<item splitSize="600"><layout type="horizontal" split="true">'
            '<item splitSize="600"><view class="vtkMRMLViewNode" singletontag="1">'
            '<property name="viewlabel" action="default">1</property></view></item>'
            f'<item splitSize="300"><layout type="vertical">{patientViews}</layout></item>'
            '</layout></item>'
            f'<item splitSize="400">{_sliceView(flattenedViewName, "F", "#8E7CC3", "Axial", FLATTENED_VIEW_GROUP)}'
            '</item></layout>')


def registerLayout(layoutNode, description: str | None = None, firstLayoutId: int = LAYOUT_ID) -> int:
    """Registers the module's layout with a vtkMRMLLayoutNode; returns its id.

    An id already holding another layout is skipped, one holding an earlier version of this layout
    (it shows the flattened view) is updated.
    """
    return registerLayoutDescription(layoutNode, description or layoutDescription(), FLATTENED_VIEW_NAME,
                                     firstLayoutId, "the Curved Sections layout")


def registerLayoutDescription(layoutNode, description: str, viewName: str, firstLayoutId: int, what: str) -> int:
    """Registers a layout with a vtkMRMLLayoutNode from firstLayoutId on; returns its id. The layout is known by
    the singleton view viewName that it shows: an id holding a layout without it is skipped, one holding an earlier
    version of this layout is updated."""
    layoutId = firstLayoutId
    while layoutNode.IsLayoutDescription(layoutId):
        existing = layoutNode.GetLayoutDescription(layoutId) or ""
        if f'singletontag="{viewName}"' in existing:
            if existing != description:
                layoutNode.SetLayoutDescription(layoutId, description)
            return layoutId
        layoutId += 1
    if not layoutNode.AddLayoutDescription(layoutId, description):
        raise CurvedSectionsError(f"could not register {what} (id {layoutId})")
    return layoutId


def sliceNodeByName(scene, viewName: str):
    node = scene.GetNodeByID(f"vtkMRMLSliceNode{viewName}")
    if node is None:
        for candidate in nodesByClass(scene, "vtkMRMLSliceNode"):
            if candidate.GetLayoutName() == viewName:
                return candidate
    return node


def viewNodeIds(scene, excluded=()) -> list:
    """IDs of every slice and 3D view node of the scene but the excluded ones."""
    excluded = set(excluded)
    return [node.GetID() for className in VIEW_NODE_CLASSES for node in nodesByClass(scene, className)
            if node.GetID() not in excluded]


def _displayNodes(displayableNode):
    if displayableNode is None:
        return []
    if displayableNode.GetDisplayNode() is None:
        displayableNode.CreateDefaultDisplayNodes()
    return [displayableNode.GetNthDisplayNode(index) for index in range(displayableNode.GetNumberOfDisplayNodes())
            if displayableNode.GetNthDisplayNode(index) is not None]


def hiddenViews(displayNode) -> set:
    """The views hideInView hid a display node in (its view list then means every other view)."""
    return set((displayNode.GetAttribute(HIDDEN_IN_VIEWS_ATTRIBUTE) or "").split())


def hideInView(displayableNode, viewNodeId: str) -> None:
    """Shows a node in every view but one (patient-space nodes in the flattened view would lie on the
    flattened image at meaningless places).

    MRML has no "every view but": a display node shows in all views (an empty list) or in those it lists.
    A node shown in all views gets the list of every other view of the scene, and HIDDEN_IN_VIEWS_ATTRIBUTE
    names the hidden ones, so that NewViewFollower adds the views created later. A node already shown in
    chosen views only loses that view.
    """
    scene = displayableNode.GetScene() if displayableNode is not None else None
    for displayNode in _displayNodes(displayableNode):
        shown = list(displayNode.GetViewNodeIDs())
        hidden = hiddenViews(displayNode)
        if not shown or hidden:  # all views, or all views but those already hidden
            hidden.add(viewNodeId)
            others = viewNodeIds(scene, excluded=hidden)
            if not others:
                continue  # no other view yet: an empty list would mean all views, this one included
            displayNode.SetAttribute(HIDDEN_IN_VIEWS_ATTRIBUTE, " ".join(sorted(hidden)))
            if others != shown:
                displayNode.SetViewNodeIDs(others)
        elif viewNodeId in shown:
            displayNode.SetViewNodeIDs([view for view in shown if view != viewNodeId])


def showOnlyInView(displayableNode, viewNodeId: str) -> None:
    """Markups placed on the flattened image live in its frame: they are shown there only (and not in the
    views created later)."""
    for displayNode in _displayNodes(displayableNode):
        if displayNode.GetAttribute(HIDDEN_IN_VIEWS_ATTRIBUTE) is not None:
            displayNode.RemoveAttribute(HIDDEN_IN_VIEWS_ATTRIBUTE)
        if list(displayNode.GetViewNodeIDs()) != [viewNodeId]:
            displayNode.SetViewNodeIDs([viewNodeId])


def showInNewView(scene, viewNode) -> None:
    """A view added to the scene shows the nodes that hideInView hid in other views only."""
    if viewNode is None or not any(viewNode.IsA(className) for className in VIEW_NODE_CLASSES):
        return
    viewId = viewNode.GetID()
    for displayNode in nodesByClass(scene, "vtkMRMLDisplayNode"):
        hidden = hiddenViews(displayNode)
        shown = list(displayNode.GetViewNodeIDs())
        if hidden and shown and viewId not in hidden and viewId not in shown:
            displayNode.AddViewNodeID(viewId)


class NewViewFollower:
    """Observes a scene while it lives: each slice or 3D view added to it (a layout with more views, another
    scene's views) shows the nodes hidden in some views only (hideInView)."""

    def __init__(self, scene):
        self.scene = scene
        self._tag = scene.AddObserver(slicer.vtkMRMLScene.NodeAddedEvent, self._onNodeAdded)

    @vtk.calldata_type(vtk.VTK_OBJECT)
    def _onNodeAdded(self, scene, event, node) -> None:
        showInNewView(scene, node)

    def stop(self) -> None:
        if self._tag is not None:
            self.scene.RemoveObserver(self._tag)
            self._tag = None


def showCurveAsTube(curveNode, diameterMm: float) -> None:
    """The curve drawn as a tube of the given diameter in 3D (and as such in the slice views)."""
    for displayNode in _displayNodes(curveNode):
        if not displayNode.IsA("vtkMRMLMarkupsDisplayNode"):
            continue
        if displayNode.GetCurveLineSizeMode() != slicer.vtkMRMLMarkupsDisplayNode.UseLineDiameter:
            displayNode.SetCurveLineSizeMode(slicer.vtkMRMLMarkupsDisplayNode.UseLineDiameter)
        if displayNode.GetLineDiameter() != diameterMm:
            displayNode.SetLineDiameter(float(diameterMm))


def showInFlattenedView(sliceNode, flattenedVolumeNode, labelVolumeNode=None, labelOpacity: float = 0.6,
                        foregroundVolumeNode=None, foregroundOpacity: float = DISTORTION_OVERLAY_OPACITY) -> None:
    """The flattened image as the background of the flattened view, the grid overlay (or nothing) as its
    label layer, the distortion overlay (or nothing) as its foreground, the view turned into the image's
    plane. Fitting needs the slice logic (the caller)."""
    compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(sliceNode)
    if compositeNode is None:
        raise CurvedSectionsError(f"slice view {sliceNode.GetLayoutName()} has no composite node")
    flattenedId = flattenedVolumeNode.GetID() if flattenedVolumeNode is not None else None
    labelId = labelVolumeNode.GetID() if labelVolumeNode is not None else None
    foregroundId = foregroundVolumeNode.GetID() if foregroundVolumeNode is not None else None
    if compositeNode.GetBackgroundVolumeID() != flattenedId:
        compositeNode.SetBackgroundVolumeID(flattenedId)
    if compositeNode.GetForegroundVolumeID() != foregroundId:
        compositeNode.SetForegroundVolumeID(foregroundId)
    if foregroundId is not None and compositeNode.GetForegroundOpacity() != foregroundOpacity:
        compositeNode.SetForegroundOpacity(foregroundOpacity)
    if compositeNode.GetLabelVolumeID() != labelId:
        compositeNode.SetLabelVolumeID(labelId)
    if labelId is not None:
        compositeNode.SetLabelOpacity(labelOpacity)
    if flattenedVolumeNode is not None:
        sliceNode.RotateToVolumePlane(flattenedVolumeNode)


def updateDistortionOverlay(scene, distortionVolumeNode, measure: str):
    """The distortion overlay of a free-form section's distortion node, updated from its map: a scalar volume of
    one measure (DISTORTION_OVERLAY_CHOICES), coloured from blue at the low end of its Distortion.OVERLAY_RANGES
    range to red at the high end (beyond it, the end colours), transparent off the surface (a threshold), with
    the map's geometry. Made once per distortion node and found from it after (a node reference), and left as
    it is while the map and the measure are (the front ends call this at every refresh of the view); None for
    "none" or where there is no map yet."""
    if measure not in DISTORTION_OVERLAY_CHOICES:
        raise CurvedSectionsError(
            f"unknown distortion overlay {measure!r}: one of {', '.join(DISTORTION_OVERLAY_CHOICES)}")
    imageData = distortionVolumeNode.GetImageData() if distortionVolumeNode is not None else None
    if measure == "none" or imageData is None or imageData.GetPointData().GetScalars() is None:
        return None
    overlay = distortionVolumeNode.GetNodeReference(DISTORTION_OVERLAY_REFERENCE_ROLE)
    source = f"{measure} {imageData.GetMTime()}"  # the map's version: unchanged, the overlay is left as it is
    if overlay is not None and overlay.GetAttribute(_DISTORTION_OVERLAY_SOURCE_ATTRIBUTE) == source:
        return overlay
    # the components checked before any node is made
    values = overlayValues(slicer.util.arrayFromVolume(distortionVolumeNode)[0], measure)
    if overlay is None:
        overlay = mrml.addNode(scene, "vtkMRMLScalarVolumeNode", f"{nodeName(distortionVolumeNode)} overlay")
        distortionVolumeNode.SetNodeReferenceID(DISTORTION_OVERLAY_REFERENCE_ROLE, overlay.GetID())
    mrml.updateVolumeNodeSharingArray(overlay, values[np.newaxis], mrml.ijkToRasMatrix(distortionVolumeNode))
    overlay.SetAttribute(DISTORTION_OVERLAY_MEASURE_ATTRIBUTE, measure)
    overlay.SetAttribute(_DISTORTION_OVERLAY_SOURCE_ATTRIBUTE, source)
    if overlay.GetDisplayNode() is None:
        overlay.CreateDefaultDisplayNodes()
    display = overlay.GetDisplayNode()
    low, high = OVERLAY_RANGES[measure]
    with slicer.util.NodeModify(display):
        display.AutoWindowLevelOff()
        display.SetWindowLevel(high - low, (high + low) / 2)
        display.AutoThresholdOff()
        display.SetApplyThreshold(1)
        display.SetThreshold(OVERLAY_THRESHOLD, float(np.finfo(np.float32).max))
        display.SetAndObserveColorNodeID(distortionColorNode(scene).GetID())
    return overlay


def distortionColorNode(scene):
    """The distortion overlay's colour table (Distortion.overlayColourTable), the scene's singleton of tag
    DISTORTION_OVERLAY_COLOR_TAG: added the first time."""
    node = scene.GetSingletonNode(DISTORTION_OVERLAY_COLOR_TAG, "vtkMRMLColorTableNode")
    if node is not None:
        return node
    node = scene.CreateNodeByClass("vtkMRMLColorTableNode")
    node.SetSingletonTag(DISTORTION_OVERLAY_COLOR_TAG)
    node.SetName("CurvedSections distortion")
    node.SetTypeToUser()
    table = overlayColourTable()
    node.SetNumberOfColors(len(table))
    for index, colour in enumerate(table):
        node.SetColor(index, *colour, 1.0)
    node.GetLookupTable().SetRange(0, len(table) - 1)
    scene.AddNode(node)
    node.UnRegister(None)  # CreateNodeByClass's reference: the scene keeps the node
    return node


def showVolumeInEmptyViews(scene, volumeNode, viewNames=PATIENT_SLICE_VIEW_NAMES) -> None:
    """The input volume as the background of the patient slice views that show nothing yet."""
    for viewName in viewNames:
        sliceNode = sliceNodeByName(scene, viewName)
        compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(sliceNode) if sliceNode else None
        if compositeNode is not None and not compositeNode.GetBackgroundVolumeID() and volumeNode is not None:
            compositeNode.SetBackgroundVolumeID(volumeNode.GetID())


# --- Parameters ----------------------------------------------------------------------------

def _requestValues(parameterNode) -> dict:
    """{library field: value} of the parameter node's fields that Request describes (enums by value)."""
    return {spec.name: plainValue(getattr(parameterNode, spec.parameterNodeField)) for spec in Request.PARAMETERS
            if spec.parameterNodeField is not None}


def sectionParameters(parameterNode, scene=None, preview: bool = False):
    """The library's parameters of the parameter node's section type (Request.SECTION_TYPES); preview: while a
    control point is dragged (with the distortion map where the distortion overlay is shown)."""
    parametersClass = Request.sectionType(plainValue(parameterNode.sectionType)).parametersClass
    return _parametersOf(parameterNode, parametersClass, scene, preview)


def _parametersOf(parameterNode, parametersClass, scene=None, preview: bool = False):
    p = parameterNode
    fields = {field.name for field in dataclasses.fields(parametersClass)}
    values = _requestValues(p)
    if "planeNormal_RAS" in fields:
        values["planeNormal_RAS"] = planeNormal_RAS(p, scene)
    if "preview" in fields:
        values["preview"] = bool(preview)
        values["previewDistortion"] = bool(preview) and plainValue(p.distortionOverlay) != "none"
    return parametersClass(**{name: value for name, value in values.items() if name in fields})


def sectionCurves(parameterNode) -> list:
    """The curves of the parameter node's section type: its one curve, or its list of curves still in a scene."""
    p = parameterNode
    if Request.sectionType(plainValue(p.sectionType)).singleCurve:
        return [p.inputCurve] if p.inputCurve is not None else []
    return presentCurves(p.inputCurves)


def ruledSectionParameters(parameterNode) -> RuledSectionParameters:
    return _parametersOf(parameterNode, RuledSectionParameters)


def planeNormal_RAS(parameterNode, scene):
    """The normal of the planes along which a free-form flattening keeps distances: None (automatic), the
    normal of a markups plane, or the normal of a slice view (its slice-to-RAS z axis), in world RAS."""
    orientation = plainValue(parameterNode.planeOrientation)
    if orientation == "automatic":  # Request.PLANE_ORIENTATIONS (the module offers MODULE_PLANE_ORIENTATIONS)
        return None
    if orientation == "planeNode":
        planeNode = parameterNode.planeNode
        if planeNode is None:
            raise CurvedSectionsError("select a markups plane for the plane orientation")
        if not planeNode.GetIsPlaneValid():
            raise CurvedSectionsError(f"plane {nodeName(planeNode)} is not placed yet")
        normal = [0.0, 0.0, 0.0]
        planeNode.GetNormalWorld(normal)
        return tuple(float(value) for value in normal)
    if orientation == "sliceView":
        sliceNode = sliceNodeByName(scene, parameterNode.planeSliceViewName)
        if sliceNode is None:
            raise CurvedSectionsError(f"there is no slice view {parameterNode.planeSliceViewName}")
        sliceToRas = sliceNode.GetSliceToRAS()
        return tuple(float(sliceToRas.GetElement(row, 2)) for row in range(3))
    raise CurvedSectionsError(f"unknown plane orientation {orientation!r}")


def freeformSectionParameters(parameterNode, scene, preview: bool = False) -> FreeformSectionParameters:
    """The library's free-form parameters from the parameter node (see sectionParameters)."""
    return _parametersOf(parameterNode, FreeformSectionParameters, scene, preview)


def sectionOutputs(parameterNode) -> SectionOutputs:
    """The output nodes of the last computation (None where there is none yet), the mapping volume
    found through the flattened volume's reference: the library updates given nodes in place."""
    p = parameterNode
    flattened = p.outputFlattenedVolume
    mapping = flattened.GetNodeReference(MAPPING_REFERENCE_ROLE) if flattened is not None else None
    return SectionOutputs(surfaceModelNode=p.outputSurfaceModel, flattenedVolumeNode=flattened,
                          mappingVolumeNode=mapping, gridOverlayVolumeNode=p.outputGridOverlay,
                          distortionVolumeNode=p.outputDistortionMap)


def storeOutputs(parameterNode, outputs: SectionOutputs) -> None:
    """Keeps the output nodes in the parameter node, so that the next computation reuses them."""
    p = parameterNode
    with slicer.util.NodeModify(p.parameterNode):
        p.outputSurfaceModel = outputs.surfaceModelNode
        p.outputFlattenedVolume = outputs.flattenedVolumeNode
        if outputs.gridOverlayVolumeNode is not None:
            p.outputGridOverlay = outputs.gridOverlayVolumeNode
        if outputs.distortionVolumeNode is not None:
            p.outputDistortionMap = outputs.distortionVolumeNode


# --- Between the flattened view and the patient --------------------------------------------

def displayToWorld(sliceNode, x: float, y: float) -> np.ndarray:
    """The world point under display position (x, y) of a slice view (the view's XY-to-RAS)."""
    return np.array(sliceNode.GetXYToRAS().MultiplyPoint((float(x), float(y), 0.0, 1.0))[:3])


def worldToDisplay(sliceNode, point_World) -> np.ndarray:
    """Display position (x, y) of a world point in a slice view (the inverse of displayToWorld)."""
    rasToXy = vtk.vtkMatrix4x4()
    vtk.vtkMatrix4x4.Invert(sliceNode.GetXYToRAS(), rasToXy)
    return np.array(rasToXy.MultiplyPoint((*map(float, point_World), 1.0))[:2])


@dataclasses.dataclass
class FlattenedPick:
    """A point of the flattened view: its continuous pixel (i, j) and its 3D point (None off the section)."""
    pixel_IJ: tuple
    point_RAS: np.ndarray | None


def flattenedPointToPatient(flattenedVolumeNode, point_World) -> FlattenedPick:
    """The patient point of a point given in the flattened volume's frame (where the flattened view and
    markups placed on it are), by bilinear interpolation of the mapping between pixel centres."""
    pixel = Measurement.worldToPixels(flattenedVolumeNode, np.asarray(point_World, dtype=float))[0]
    point = Mapping.pixelToPoint(Measurement.flattenedMapping(flattenedVolumeNode), pixel)
    onSection = bool(np.all(np.isfinite(point)))
    return FlattenedPick((float(pixel[0]), float(pixel[1])), point if onSection else None)


def patientPointToFlattenedWorld(flattenedVolumeNode, point_RAS, toleranceMm: float):
    """Where a patient point is in the flattened view (its frame), or None if it is farther than
    toleranceMm from the section."""
    try:
        return np.asarray(Measurement.patientPointToFlattened(flattenedVolumeNode, point_RAS, toleranceMm)
                          ["flattened_RAS"], dtype=float)
    except CurvedSectionsError:
        return None


def crosshairTolerance(flattenedVolumeNode) -> float:
    """How far off the section a crosshair position may be and still be shown on the flattened view."""
    return max(2.0 * float(flattenedVolumeNode.GetSpacing()[0]), 2.0)


# --- Markups placed on the flattened view --------------------------------------------------

@dataclasses.dataclass
class PointReading:
    label: str
    pixel_IJ: tuple
    point_RAS: np.ndarray | None  # None: the point is off the section


def readMarkupsOnFlattened(flattenedVolumeNode, markupsNode) -> dict:
    """What a markups node placed on the flattened view means in the patient.

    {"kind": "points", "points": [PointReading]} for a point list (defined points only, in order);
    {"kind": "length", ...measureOnFlattened...} for a line or curve with at least 2 points;
    {"kind": "incomplete"} for a line or curve still being placed.
    """
    if markupsNode.IsA("vtkMRMLMarkupsCurveNode") or markupsNode.IsA("vtkMRMLMarkupsLineNode"):
        if markupsNode.GetNumberOfDefinedControlPoints() < 2:
            return {"kind": "incomplete"}
        return {"kind": "length", **Measurement.measureOnFlattened(flattenedVolumeNode, markupsNode)}
    mapping = Measurement.flattenedMapping(flattenedVolumeNode)
    readings = []
    for index in range(markupsNode.GetNumberOfControlPoints()):
        if markupsNode.GetNthControlPointPositionStatus(index) != slicer.vtkMRMLMarkupsNode.PositionDefined:
            continue
        pixel = Measurement.worldToPixels(flattenedVolumeNode, markupsNode.GetNthControlPointPositionWorld(index))[0]
        point = Mapping.pixelToPoint(mapping, pixel)
        readings.append(PointReading(markupsNode.GetNthControlPointLabel(index), (float(pixel[0]), float(pixel[1])),
                                     point if np.all(np.isfinite(point)) else None))
    return {"kind": "points", "points": readings}
