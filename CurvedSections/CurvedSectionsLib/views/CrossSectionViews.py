"""What the Slicer module shows of cross-sections along a curve and of rotational series, with MRML nodes only (no
qt, no slicer.app: tested on slicer-core's MRML).

- The table of the planes: a vtkMRMLTableNode with the columns of cross-sections.csv (CrossSectionOutputs gives
  their names and values; centre and tangent in LPS as in the file), one vtkMRMLPlotSeriesNode per lumen measure
  against arcLengthMm, and their vtkMRMLPlotChartNode: the lumen profile.
- The current plane: a vtkMRMLMarkupsPlaneNode at plane k of the straightened volume, read from the volume's mapping
  (the RAS point of every voxel), so that it also works on a scene loaded again; the slice view that shows the
  straightened volume goes to slice k.
- The layout of cross-sections: the 3D view, the straightened volume across (view X) and along the curve (view L),
  and a plot view of the profile.
- Rotational series: one volume node (a ruled section per slice, the rotations in an attribute, the mapping of every
  rotation under the mapping role) and the flattened view stepped through its slices; a point of view F maps to the
  patient through the mapping of the rotation shown (sectionPointToPatient), and back (patientPointToSectionWorld).

The nodes are found again from the straightened volume by node references; new ones are removed if anything fails,
and nodes of other roles are never reused.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import slicer
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.CrossSectionLogic import CrossSectionOutputs
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files.CrossSectionOutputs import crossSectionColumns
from CurvedSectionsLib.files.ProfilePlot import SERIES as PROFILE_SERIES
from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib.geometry.CrossSections import voxelToPoint
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.views.WidgetSupport import (FlattenedPick, _sliceView, flattenedPointToPatient,
                                                   patientPointToFlattenedWorld, registerLayoutDescription,
                                                   showInFlattenedView)

TABLE_REFERENCE_ROLE = "CurvedSectionsCrossSectionTable"
CHART_REFERENCE_ROLE = "CurvedSectionsLumenProfile"
PLANE_REFERENCE_ROLE = "CurvedSectionsCurrentPlane"
# On the nodes made here: what they are to the straightened volume (their role), so that a node is reused only in it.
VIEW_ROLE_ATTRIBUTE = "CurvedSections.CrossSectionRole"
ROTATIONS_ATTRIBUTE = "CurvedSections.RotationsDeg"
X_COLUMN = "arcLengthMm"

CROSS_SECTION_VIEW_NAME = "CurvedSectionsStraightened"  # across: one cross-section, scrolled along the curve
ALONG_VIEW_NAME = "CurvedSectionsStraightenedAlong"  # along: the straightened vessel, its start at the top
PLOT_VIEW_NAME = "CurvedSectionsProfile"
STRAIGHTENED_VIEW_GROUP = 2
CROSS_SECTION_LAYOUT_ID = 5611


@dataclasses.dataclass
class CrossSectionViewNodes:
    tableNode: object = None
    chartNode: object = None
    planeNode: object = None
    seriesNodes: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class CurrentPlane:
    index: int
    arcLengthMm: float
    center_RAS: np.ndarray
    normal_RAS: np.ndarray  # the curve's tangent
    axisU_RAS: np.ndarray  # the plane's columns i
    straightenedPoint_RAS: np.ndarray  # the plane's centre in the straightened volume's own frame (the slice shown)


# --- The table, the profile and the plane ----------------------------------------------------------------

def crossSectionViewNodes(straightenedVolumeNode) -> CrossSectionViewNodes:
    """The table, chart, series and plane node of a straightened volume (None where there is none yet)."""
    get = straightenedVolumeNode.GetNodeReference
    chart = get(CHART_REFERENCE_ROLE)
    series = [chart.GetNthPlotSeriesNode(n) for n in range(chart.GetNumberOfPlotSeriesNodes())] if chart else []
    return CrossSectionViewNodes(get(TABLE_REFERENCE_ROLE), chart, get(PLANE_REFERENCE_ROLE),
                                 [node for node in series if node is not None])


def _ownNode(node, role: str, className: str):
    if node is None:
        return None
    if not node.IsA(className) or node.GetAttribute(VIEW_ROLE_ATTRIBUTE) != role:
        raise CurvedSectionsError(f"{mrml.nodeName(node)} is not the {role} of these cross-sections; "
                                  "it is never overwritten")
    return node


def _vtkTable(columns: dict) -> vtk.vtkTable:
    table = vtk.vtkTable()
    for name, values in columns.items():
        array = (numpy_support.numpy_to_vtk(np.asarray(values, dtype=np.int32), deep=True, array_type=vtk.VTK_INT)
                 if name == "index" else numpy_support.numpy_to_vtk(np.asarray(values, dtype=float), deep=True))
        array.SetName(name)
        table.AddColumn(array)
    return table


def updateCrossSectionViewNodes(scene, result, straightenedVolumeNode, baseName: str) -> CrossSectionViewNodes:
    """Makes or updates the table, the lumen profile (with lumen measures) and the current-plane node of a
    cross-sections result whose straightened volume is straightenedVolumeNode; returns them. Nodes of the volume's
    references are updated, the others made; without lumen measures the profile's nodes go. The current plane is
    put at plane 0."""
    columns = crossSectionColumns(result)  # everything computed before a node is touched
    existing = crossSectionViewNodes(straightenedVolumeNode)
    table = _ownNode(existing.tableNode, "table", "vtkMRMLTableNode")
    chart = _ownNode(existing.chartNode, "profile", "vtkMRMLPlotChartNode")
    plane = _ownNode(existing.planeNode, "current plane", "vtkMRMLMarkupsPlaneNode")
    oldSeries = [_ownNode(node, "profile series", "vtkMRMLPlotSeriesNode") for node in existing.seriesNodes]
    created = []

    def make(className: str, role: str, suffix: str):
        node = mrml.addNode(scene, className, f"{baseName} {suffix}")
        node.SetAttribute(VIEW_ROLE_ATTRIBUTE, role)
        created.append(node)
        return node

    try:
        table = table or make("vtkMRMLTableNode", "table", "cross-sections table")
        table.SetAndObserveTable(_vtkTable(columns))
        for name in columns:
            if name.endswith("Mm"):
                table.SetColumnUnitLabel(name, "mm")
            elif name.endswith("Mm2"):
                table.SetColumnUnitLabel(name, "mm2")
        series = []
        if result.lumen is not None:
            chart = chart or make("vtkMRMLPlotChartNode", "profile", "lumen profile")
            byName = {node.GetYColumnName(): node for node in oldSeries}
            for column, label, colour, _ in PROFILE_SERIES:
                node = byName.pop(column, None) or make("vtkMRMLPlotSeriesNode", "profile series", label)
                node.SetAndObserveTableNodeID(table.GetID())
                node.SetXColumnName(X_COLUMN)
                node.SetYColumnName(column)
                node.SetPlotType(slicer.vtkMRMLPlotSeriesNode.PlotTypeScatter)
                node.SetMarkerStyle(slicer.vtkMRMLPlotSeriesNode.MarkerStyleCircle)
                node.SetMarkerSize(5)
                node.SetColor(*(value / 255.0 for value in colour))
                series.append(node)
            chart.RemoveAllPlotSeriesNodeIDs()
            for node in series:
                chart.AddAndObservePlotSeriesNodeID(node.GetID())
            chart.SetTitle(f"Lumen profile along {baseName}")
            chart.SetXAxisTitle("arc length (mm)")
            chart.SetYAxisTitle("area (mm2), diameters (mm)")
        if plane is None:
            plane = make("vtkMRMLMarkupsPlaneNode", "current plane", "current plane")
            plane.CreateDefaultDisplayNodes()
            if plane.GetDisplayNode() is not None:
                plane.GetDisplayNode().SetHandlesInteractive(False)  # it follows the chosen plane, not the mouse
        plane.SetLocked(True)
        plane.SetSizeWorld(result.parameters.sizeMm, result.parameters.sizeMm)
        straightenedVolumeNode.SetNodeReferenceID(TABLE_REFERENCE_ROLE, table.GetID())
        straightenedVolumeNode.SetNodeReferenceID(PLANE_REFERENCE_ROLE, plane.GetID())
        straightenedVolumeNode.SetNodeReferenceID(CHART_REFERENCE_ROLE, chart.GetID() if series else None)
    except Exception:
        for node in created:
            scene.RemoveNode(node)
        raise
    leftOver = list(byName.values()) if result.lumen is not None else oldSeries
    for node in leftOver + ([chart] if chart is not None and not series else []):
        scene.RemoveNode(node)
    nodes = CrossSectionViewNodes(table, chart if series else None, plane, series)
    setCurrentPlane(straightenedVolumeNode, 0)
    return nodes


def computeCrossSectionsWithViews(logic, volumeNode, curveNode, parameters, segmentationNode=None,
                                  straightenedVolumeNode=None, progress=None, segmentId=None):
    """CrossSectionLogic.computeCrossSections into straightenedVolumeNode (None: new nodes) and its table, profile and
    current plane (updateCrossSectionViewNodes); returns (result, view nodes). A failure removes the nodes it made."""
    mappingNode = (straightenedVolumeNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE)
                   if straightenedVolumeNode is not None else None)
    outputs = CrossSectionOutputs(straightenedVolumeNode, mappingNode)
    result = logic.computeCrossSections(volumeNode, curveNode, parameters, segmentationNode, outputs, progress,
                                        segmentId=segmentId)
    try:
        nodes = updateCrossSectionViewNodes(logic.scene, result, result.outputs.straightenedVolumeNode,
                                            mrml.nodeName(curveNode))
    except Exception:
        for made, given in ((result.outputs.straightenedVolumeNode, straightenedVolumeNode),
                            (result.outputs.mappingVolumeNode, mappingNode)):
            if made is not None and made is not given:
                displays = [made.GetNthDisplayNode(index) for index in range(made.GetNumberOfDisplayNodes())]
                for node in [display for display in displays if display is not None] + [made]:
                    logic.scene.RemoveNode(node)
        raise
    return result, nodes


def planeCount(straightenedVolumeNode) -> int:
    imageData = straightenedVolumeNode.GetImageData() if straightenedVolumeNode is not None else None
    return imageData.GetDimensions()[2] if imageData is not None else 0


def currentPlane(straightenedVolumeNode, index: int) -> CurrentPlane:
    """Plane index of a straightened volume: its centre, normal and first axis in the patient (from the mapping
    volume: the contract voxel -> 3D point), its arc length (the table's, else index x spacing), and its centre in
    the volume's own frame."""
    count = planeCount(straightenedVolumeNode)
    mappingNode = straightenedVolumeNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE)
    if mappingNode is None or mappingNode.GetImageData() is None or count == 0:
        raise CurvedSectionsError(f"{mrml.nodeName(straightenedVolumeNode)} has no mapping to the patient")
    if not isinstance(index, (int, np.integer)) or not 0 <= index < count:
        raise CurvedSectionsError(f"plane {index!r} is not one of the {count} planes (0 to {count - 1})")
    mapping = slicer.util.arrayFromVolume(mappingNode)  # (planes, rows, columns, 3) RAS
    rows, columns = mapping.shape[1:3]
    centreVoxel = np.array([0.5 * (columns - 1), 0.5 * (rows - 1), float(index)])
    center = voxelToPoint(mapping, centreVoxel)
    axisU = mapping[index, 0, -1] - mapping[index, 0, 0]
    axisV = mapping[index, -1, 0] - mapping[index, 0, 0]
    if columns < 2 or rows < 2 or not np.isfinite(center).all():
        raise CurvedSectionsError(f"{mrml.nodeName(straightenedVolumeNode)}: planes of one pixel have no frame")
    axisU, axisV = axisU / np.linalg.norm(axisU), axisV / np.linalg.norm(axisV)
    normal = np.cross(axisU, axisV)
    normal /= np.linalg.norm(normal)
    ijkToRas = mrml.ijkToRasMatrix(straightenedVolumeNode)
    straightened = (ijkToRas @ np.append(centreVoxel, 1.0))[:3]
    arcLength = float(index) * float(np.linalg.norm(ijkToRas[:3, 2]))
    table = straightenedVolumeNode.GetNodeReference(TABLE_REFERENCE_ROLE)
    arcColumn = table.GetTable().GetColumnByName(X_COLUMN) if table is not None and table.GetTable() else None
    if arcColumn is not None and index < arcColumn.GetNumberOfTuples():
        arcLength = float(arcColumn.GetValue(index))
    return CurrentPlane(int(index), arcLength, center, normal, axisU, straightened)


def setCurrentPlane(straightenedVolumeNode, index: int, sliceNode=None) -> CurrentPlane:
    """Moves the current-plane node to plane index (its centre on the curve, its normal the tangent, its first axis
    the image's columns) and, with a slice node showing the straightened volume, that view to slice index."""
    plane = currentPlane(straightenedVolumeNode, index)
    planeNode = straightenedVolumeNode.GetNodeReference(PLANE_REFERENCE_ROLE)
    if planeNode is not None:
        wasModifying = planeNode.StartModify()
        axisV = np.cross(plane.normal_RAS, plane.axisU_RAS)
        planeNode.SetAxesWorld(plane.axisU_RAS.tolist(), axisV.tolist(), plane.normal_RAS.tolist())
        planeNode.SetCenterWorld(plane.center_RAS.tolist())
        planeNode.SetAttribute("CurvedSections.PlaneIndex", str(plane.index))
        planeNode.EndModify(wasModifying)
    if sliceNode is not None:
        sliceNode.JumpSliceByOffsetting(*plane.straightenedPoint_RAS.tolist())
    return plane


def planeIndexOfSlice(straightenedVolumeNode, sliceNode) -> int | None:
    """The plane a slice view shows of a straightened volume (scrolled in view X): the nearest slice k to the slice
    view's plane, or None where the view does not show its planes (turned) or is beyond them."""
    count = planeCount(straightenedVolumeNode)
    if count == 0:
        return None
    sliceToRas = mrml.matrixToNumpy(sliceNode.GetSliceToRAS())
    rasToIjk = np.linalg.inv(mrml.ijkToRasMatrix(straightenedVolumeNode))
    normal_IJK = rasToIjk[:3, :3] @ sliceToRas[:3, 2]
    if np.linalg.norm(normal_IJK[:2]) > 1e-6 * np.linalg.norm(normal_IJK):
        return None
    k = (rasToIjk @ np.append(sliceToRas[:3, 3], 1.0))[2]
    index = int(round(k))
    return index if 0 <= index < count and abs(k - index) <= 0.5 + 1e-9 else None


def planeIndexOfSelection(pointIds, count: int) -> int | None:
    """The plane of a click on the profile: a plot point's id is its table row, which is its plane."""
    ids = [int(value) for value in pointIds if 0 <= int(value) < count]
    return ids[0] if ids else None


def showStraightenedVolume(acrossSliceNode, straightenedVolumeNode, alongSliceNode=None, index: int = 0) -> None:
    """The straightened volume in the cross-section view (axial in its frame: one plane, upright) at plane index, and
    along the curve in the other view (coronal in its frame: the curve from the top down)."""
    showInFlattenedView(acrossSliceNode, straightenedVolumeNode)
    if alongSliceNode is not None:
        compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(alongSliceNode)
        if compositeNode is not None and compositeNode.GetBackgroundVolumeID() != straightenedVolumeNode.GetID():
            compositeNode.SetBackgroundVolumeID(straightenedVolumeNode.GetID())
        alongSliceNode.SetOrientation("Coronal")
        centre = currentPlane(straightenedVolumeNode, 0).straightenedPoint_RAS
        alongSliceNode.JumpSliceByOffsetting(*centre.tolist())
    setCurrentPlane(straightenedVolumeNode, index, acrossSliceNode)


def showProfileInPlotView(plotViewNode, chartNode) -> None:
    """The lumen profile in a plot view, kept there (not replaced by the application's active chart); a click on a
    point selects it (pan mode: a click selects, a drag pans)."""
    plotViewNode.SetDoPropagatePlotChartSelection(False)
    plotViewNode.SetPlotChartNodeID(chartNode.GetID() if chartNode is not None else None)


def crossSectionLayoutDescription() -> str:
    """The 3D view and the straightened volume across and along the curve on top, the lumen profile below."""
    across = _sliceView(CROSS_SECTION_VIEW_NAME, "X", "#3D85C6", "Axial", STRAIGHTENED_VIEW_GROUP)
    along = _sliceView(ALONG_VIEW_NAME, "L", "#76A5AF", "Coronal", STRAIGHTENED_VIEW_GROUP)
    plot = (f'<view class="vtkMRMLPlotViewNode" singletontag="{PLOT_VIEW_NAME}">'
            '<property name="viewlabel" action="default">P</property></view>')
    return ('<layout type="vertical" split="true">'
            '<item splitSize="600"><layout type="horizontal" split="true">'
            '<item splitSize="500"><view class="vtkMRMLViewNode" singletontag="1">'
            '<property name="viewlabel" action="default">1</property></view></item>'
            f'<item splitSize="300">{across}</item><item splitSize="200">{along}</item>'
            f'</layout></item><item splitSize="300">{plot}</item></layout>')


def registerCrossSectionLayout(layoutNode, firstLayoutId: int = CROSS_SECTION_LAYOUT_ID) -> int:
    """Registers the cross-sections layout with a vtkMRMLLayoutNode (an id holding another layout is skipped, one
    holding an earlier version of this one updated); returns its id."""
    return registerLayoutDescription(layoutNode, crossSectionLayoutDescription(), PLOT_VIEW_NAME, firstLayoutId,
                                     "the cross-sections layout")


# --- Rotational series -------------------------------------------------------------------------------------

def updateRotationSeriesNode(scene, series, volumeNode=None, baseName: str = "curve"):
    """A scalar volume node of a rotational series (CrossSectionLogic.computeRotationSeries): one ruled section per
    slice in the flattened frame, the rotations in ROTATIONS_ATTRIBUTE, and its mapping (the RAS point of every pixel
    of every rotation) as a vector volume under the mapping role; volumeNode (a rotational series made here) and its
    mapping are updated, else new nodes made (and removed again if anything fails)."""
    if volumeNode is not None and (not volumeNode.IsA("vtkMRMLScalarVolumeNode") or volumeNode.IsA(
            "vtkMRMLLabelMapVolumeNode") or volumeNode.GetAttribute(ROTATIONS_ATTRIBUTE) is None):
        raise CurvedSectionsError(f"{mrml.nodeName(volumeNode)} is not a rotational series; it is never overwritten")
    if series.mapping_RAS is None or series.mapping_RAS.shape != series.image.shape + (3,):
        raise CurvedSectionsError("the rotational series has no mapping to the patient")
    rotations = json.dumps([float(value) for value in series.rotationsDeg])
    mappingNode = volumeNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE) if volumeNode is not None else None
    if mappingNode is not None and not mappingNode.IsA("vtkMRMLVectorVolumeNode"):
        mappingNode = None  # not one made here: a new one
    created = []
    try:
        node = volumeNode
        if node is None:
            node = mrml.addNode(scene, "vtkMRMLScalarVolumeNode", f"{baseName} rotations")
            created.append(node)
        if mappingNode is None:
            mappingNode = mrml.addNode(scene, "vtkMRMLVectorVolumeNode", f"{baseName} rotations mapping")
            created.append(mappingNode)
        mappingNode.SetHideFromEditors(True)
        mrml.updateVolumeNodeSharingArray(mappingNode, np.ascontiguousarray(series.mapping_RAS), series.imageIjkToRas)
        node.SetAttribute(ROTATIONS_ATTRIBUTE, rotations)
        mrml.updateVolumeNodeSharingArray(node, np.ascontiguousarray(series.image), series.imageIjkToRas)
        mrml.setGreyDisplay(node, series.window, series.level)
        node.SetNodeReferenceID(mrml.MAPPING_REFERENCE_ROLE, mappingNode.GetID())
    except Exception:
        for made in created:
            displays = [made.GetNthDisplayNode(index) for index in range(made.GetNumberOfDisplayNodes())]
            for display in [display for display in displays if display is not None] + [made]:
                scene.RemoveNode(display)
        raise
    return node


def rotationsDeg(rotationSeriesNode) -> list:
    text = rotationSeriesNode.GetAttribute(ROTATIONS_ATTRIBUTE) if rotationSeriesNode is not None else None
    if not text:
        raise CurvedSectionsError(f"{mrml.nodeName(rotationSeriesNode)} is not a rotational series")
    return [float(value) for value in json.loads(text)]


def showRotation(sliceNode, rotationSeriesNode, index: int) -> float:
    """Shows slice index (taken modulo the number of rotations: playing wraps around) of a rotational series in a
    slice view (the flattened view); returns its rotation in degrees."""
    rotations = rotationsDeg(rotationSeriesNode)
    index = int(index) % len(rotations)
    compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(sliceNode)
    if compositeNode is not None and compositeNode.GetBackgroundVolumeID() != rotationSeriesNode.GetID():
        showInFlattenedView(sliceNode, rotationSeriesNode)
    dimensions = rotationSeriesNode.GetImageData().GetDimensions()
    voxel = np.array([0.5 * (dimensions[0] - 1), 0.5 * (dimensions[1] - 1), float(index), 1.0])
    point = (mrml.ijkToRasMatrix(rotationSeriesNode) @ voxel)[:3]
    sliceNode.JumpSliceByOffsetting(*point.tolist())
    return rotations[index]


def isRotationSeries(volumeNode) -> bool:
    return volumeNode is not None and bool(volumeNode.GetAttribute(ROTATIONS_ATTRIBUTE))


def rotationIndexAt(rotationSeriesNode, point_World) -> int:
    """The rotation (slice k) a point of the series' frame lies in: the slice view showing rotation k cuts the
    series' frame at slice k, so a click or the crosshair there is at k (rounded to the nearest slice, clamped)."""
    count = len(rotationsDeg(rotationSeriesNode))
    k = mrml.worldToIjkPoints(rotationSeriesNode, np.asarray(point_World, dtype=float).reshape(1, 3))[0, 2]
    return int(min(max(int(round(k)), 0), count - 1))


def rotationMapping(rotationSeriesNode, index: int) -> np.ndarray:
    """(rows, columns, 3) world RAS point of every pixel of rotation index of a series (NaN off its section)."""
    mappingNode = rotationSeriesNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE)
    if mappingNode is None or mappingNode.GetImageData() is None:
        raise CurvedSectionsError(f"{mrml.nodeName(rotationSeriesNode)} has no mapping to the patient; compute the "
                                  "rotations again")
    mapping = slicer.util.arrayFromVolume(mappingNode)
    if mapping.ndim != 4 or mapping.shape[0] != len(rotationsDeg(rotationSeriesNode)) or not 0 <= index < len(mapping):
        raise CurvedSectionsError(f"the mapping of {mrml.nodeName(rotationSeriesNode)} does not match its rotations")
    return mapping[index].astype(float)


def sectionShownInView(sliceNode, flattenedVolumeNode, rotationSeriesNode=None):
    """The section volume whose image a slice view (view F) shows: the rotational series while it is the view's
    background (played there), else the flattened volume."""
    compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(sliceNode) if sliceNode is not None else None
    if (rotationSeriesNode is not None and compositeNode is not None
            and compositeNode.GetBackgroundVolumeID() == rotationSeriesNode.GetID()):
        return rotationSeriesNode
    return flattenedVolumeNode


def sectionPointToPatient(sectionVolumeNode, point_World) -> FlattenedPick:
    """The patient point of a point of view F (in its section volume's frame): through the mapping of the rotation
    it lies in for a rotational series (rotationIndexAt), else through the flattened volume's mapping."""
    if not isRotationSeries(sectionVolumeNode):
        return flattenedPointToPatient(sectionVolumeNode, point_World)
    index = rotationIndexAt(sectionVolumeNode, point_World)
    ijk = mrml.worldToIjkPoints(sectionVolumeNode, np.asarray(point_World, dtype=float).reshape(1, 3))[0]
    point = Mapping.pixelToPoint(rotationMapping(sectionVolumeNode, index), ijk[:2])
    onSection = bool(np.all(np.isfinite(point)))
    return FlattenedPick((float(ijk[0]), float(ijk[1])), point if onSection else None)


def patientPointToSectionWorld(sectionVolumeNode, point_RAS, toleranceMm: float, sliceNode=None):
    """Where a patient point is in view F (its section volume's frame), or None farther than toleranceMm from the
    section: for a rotational series, on the rotation the slice view shows (rotation 0 without one)."""
    if not isRotationSeries(sectionVolumeNode):
        return patientPointToFlattenedWorld(sectionVolumeNode, point_RAS, toleranceMm)
    index = 0
    if sliceNode is not None:
        index = rotationIndexAt(sectionVolumeNode, mrml.matrixToNumpy(sliceNode.GetSliceToRAS())[:3, 3])
    try:
        i, j, _distanceMm = Mapping.pointToPixel(rotationMapping(sectionVolumeNode, index), point_RAS, toleranceMm)
    except CurvedSectionsError:
        return None
    return (mrml.ijkToRasMatrix(sectionVolumeNode) @ np.array([i, j, float(index), 1.0]))[:3]
