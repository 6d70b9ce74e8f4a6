"""Adapters between MRML nodes and the numpy geometry. Every function takes its scene or nodes.

Nothing here reads slicer.mrmlScene or slicer.app, so it runs on a plain vtkMRMLScene from
slicer-core as well as inside the Slicer application.
"""

from __future__ import annotations

import logging

import numpy as np
import slicer
import vtk
from vtk.util import numpy_support

from .Errors import CurvedSectionsError
from .Sampling import applyHomogeneous

MAPPING_REFERENCE_ROLE = "CurvedSectionsMapping"
GREY_COLOR_NODE_ID = "vtkMRMLColorTableNodeGrey"
SURFACE_SCALARS_NAME = "Intensity"


def createScene() -> slicer.vtkMRMLScene:
    """A headless scene with the singleton and colour nodes that Slicer's application would add."""
    scene = slicer.vtkMRMLScene()
    applicationLogic = slicer.vtkMRMLApplicationLogic()
    applicationLogic.SetMRMLScene(scene)
    colorLogic = slicer.vtkMRMLColorLogic()
    colorLogic.SetMRMLScene(scene)
    # The logics are only needed while they add their nodes. Detached, they leave the nodes in place;
    # kept with the scene, they would hold it (logic -> scene -> logic) and no scene would ever be freed.
    colorLogic.SetMRMLScene(None)
    applicationLogic.SetMRMLScene(None)
    # In Slicer the Markups module registers its storage nodes; headless, we do.
    for className in ("vtkMRMLMarkupsJsonStorageNode", "vtkMRMLMarkupsPlaneJsonStorageNode",
                      "vtkMRMLMarkupsROIJsonStorageNode"):
        if scene.CreateNodeByClass(className) is None and hasattr(slicer, className):
            scene.RegisterNodeClass(getattr(slicer, className)())
    return scene


def nodeName(node) -> str:
    return node.GetName() if node is not None and node.GetName() else "(unnamed)"


# --- Curves --------------------------------------------------------------------------------

def curvePoints_World(curveNode) -> np.ndarray:
    """The curve as Slicer interpolates it (what the user sees), in world RAS, transforms applied."""
    if curveNode is None:
        raise CurvedSectionsError("no curve given")
    if not curveNode.IsA("vtkMRMLMarkupsCurveNode"):
        raise CurvedSectionsError(f"{nodeName(curveNode)} is a {curveNode.GetClassName()}, not a markups curve")
    defined = curveNode.GetNumberOfDefinedControlPoints()
    if defined < 2:
        raise CurvedSectionsError(f"curve {nodeName(curveNode)} needs at least 2 control points, has {defined}")
    points = curveNode.GetCurvePointsWorld()
    if points is None or points.GetNumberOfPoints() < 2:
        raise CurvedSectionsError(f"curve {nodeName(curveNode)} has no interpolated points")
    return numpy_support.vtk_to_numpy(points.GetData()).astype(float)


def controlPoints_World(curveNode) -> np.ndarray:
    return np.array([curveNode.GetNthControlPointPositionWorld(index)
                     for index in range(curveNode.GetNumberOfControlPoints())], dtype=float).reshape(-1, 3)


# --- Volumes -------------------------------------------------------------------------------

def _matrixToNumpy(vtkMatrix) -> np.ndarray:
    return np.array([[vtkMatrix.GetElement(row, column) for column in range(4)] for row in range(4)])


def _numpyToMatrix(array: np.ndarray) -> vtk.vtkMatrix4x4:
    matrix = vtk.vtkMatrix4x4()
    for row in range(4):
        for column in range(4):
            matrix.SetElement(row, column, float(array[row, column]))
    return matrix


def worldToIjkMatrix(volumeNode) -> np.ndarray:
    """4x4 from world RAS to the volume's continuous (i, j, k), including a linear parent transform."""
    rasToIjk = vtk.vtkMatrix4x4()
    volumeNode.GetRASToIJKMatrix(rasToIjk)
    worldToLocal = np.eye(4)
    transformNode = volumeNode.GetParentTransformNode()
    if transformNode is not None:
        if not transformNode.IsTransformToWorldLinear():
            raise CurvedSectionsError(
                f"volume {nodeName(volumeNode)} is under the non-linear transform {nodeName(transformNode)}, "
                "which no matrix represents: use worldToIjkPoints")
        fromWorld = vtk.vtkMatrix4x4()
        transformNode.GetMatrixTransformFromWorld(fromWorld)
        worldToLocal = _matrixToNumpy(fromWorld)
    return _matrixToNumpy(rasToIjk) @ worldToLocal


def worldToIjkPoints(volumeNode, points_RAS: np.ndarray) -> np.ndarray:
    """Continuous (i, j, k) of world RAS points (..., 3) in the volume, through its parent transforms.

    No transform or linear ones: one 4x4 matrix. A non-linear one (grid, B-spline, thin-plate, or a
    chain holding one): every point is mapped into the volume's local frame with the transform from
    world (its inverse where the transform is stored toward the parent), as Slicer's slice views
    resample it. NaN points (off the surface) stay NaN and are not passed to the transform.
    """
    points_RAS = np.asarray(points_RAS, dtype=float)
    transformNode = volumeNode.GetParentTransformNode()
    if transformNode is None or transformNode.IsTransformToWorldLinear():
        return applyHomogeneous(worldToIjkMatrix(volumeNode), points_RAS)
    rasToIjk = vtk.vtkMatrix4x4()
    volumeNode.GetRASToIJKMatrix(rasToIjk)
    return applyHomogeneous(_matrixToNumpy(rasToIjk), transformPointsFromWorld(transformNode, points_RAS))


# Points passed to a VTK transform at a time: bounds the temporary vtkPoints (2 x 24 bytes a point).
_TRANSFORM_CHUNK_POINTS = 1 << 20


def transformPointsFromWorld(transformNode, points_RAS: np.ndarray) -> np.ndarray:
    """World RAS points (..., 3) mapped into the local frame of nodes under transformNode (NaN kept)."""
    points_RAS = np.asarray(points_RAS, dtype=float)
    fromWorld = vtk.vtkGeneralTransform()
    transformNode.GetTransformFromWorld(fromWorld)
    flat = points_RAS.reshape(-1, 3)
    local = np.full(flat.shape, np.nan)
    finite = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    for start in range(0, len(finite), _TRANSFORM_CHUNK_POINTS):
        indices = finite[start:start + _TRANSFORM_CHUNK_POINTS]
        inputPoints = vtk.vtkPoints()
        inputPoints.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(flat[indices]), deep=True))
        outputPoints = vtk.vtkPoints()
        outputPoints.SetDataTypeToDouble()
        fromWorld.TransformPoints(inputPoints, outputPoints)
        if outputPoints.GetNumberOfPoints() != len(indices):
            raise CurvedSectionsError(f"transform {nodeName(transformNode)} could not map the sample points "
                                      "into the volume")
        local[indices] = numpy_support.vtk_to_numpy(outputPoints.GetData())
    return local.reshape(points_RAS.shape)


def ijkToRasMatrix(volumeNode) -> np.ndarray:
    matrix = vtk.vtkMatrix4x4()
    volumeNode.GetIJKToRASMatrix(matrix)
    return _matrixToNumpy(matrix)


def isLabelmap(volumeNode) -> bool:
    return volumeNode.IsA("vtkMRMLLabelMapVolumeNode")


def scalarVolumeArray(volumeNode) -> np.ndarray:
    """The volume's voxels as a [k, j, i] view of its image data (no copy)."""
    if volumeNode is None:
        raise CurvedSectionsError("no volume given")
    if not volumeNode.IsA("vtkMRMLScalarVolumeNode"):
        raise CurvedSectionsError(f"{nodeName(volumeNode)} is a {volumeNode.GetClassName()}, not a scalar volume")
    imageData = volumeNode.GetImageData()
    if imageData is None or imageData.GetNumberOfPoints() == 0:
        raise CurvedSectionsError(f"volume {nodeName(volumeNode)} has no image data")
    if imageData.GetNumberOfScalarComponents() != 1:
        raise CurvedSectionsError(
            f"volume {nodeName(volumeNode)} has {imageData.GetNumberOfScalarComponents()} components; "
            "only scalar volumes are supported yet")
    return slicer.util.arrayFromVolume(volumeNode)


def fillValue(volumeNode) -> float:
    """The value given to pixels outside the volume: the volume's minimum."""
    return float(volumeNode.GetImageData().GetScalarRange()[0])


def windowLevel(volumeNode, array_KJI: np.ndarray | None = None) -> tuple[float, float]:
    """The volume's display window/level, or one computed from its intensities where it has none."""
    displayNode = volumeNode.GetDisplayNode()
    if displayNode is not None and displayNode.IsA("vtkMRMLScalarVolumeDisplayNode") and displayNode.GetWindow() > 0:
        return float(displayNode.GetWindow()), float(displayNode.GetLevel())
    return automaticWindowLevel(slicer.util.arrayFromVolume(volumeNode) if array_KJI is None else array_KJI)


def automaticWindowLevel(array: np.ndarray) -> tuple[float, float]:
    """Window/level spanning the 0.5th to 99.5th percentiles of a subsample of the values."""
    flat = array.reshape(-1)
    stride = max(1, flat.size // 200_000)
    low, high = np.percentile(flat[::stride], [0.5, 99.5])
    window = float(high - low) if high > low else 1.0
    return window, float(low + high) / 2.0


# --- Output nodes --------------------------------------------------------------------------

def flattenedIjkToRas(stepMm: float, firstRowOffsetMm: float) -> np.ndarray:
    """Geometry of a flattened image in its own frame (it is not placed in the patient).

    Column i runs toward patient left (-R) and row j toward anterior (+A), so the axial (red) slice
    view shows the image upright: the directrix from screen left to right, the ruling's positive
    side up. RAS -x reads the unrolled length along the curve and RAS y the coordinate along the
    ruling from the curve's first point, both in mm.
    """
    matrix = np.eye(4)
    matrix[:3, :3] = np.diag([-stepMm, stepMm, -stepMm])
    matrix[:3, 3] = [0.0, firstRowOffsetMm, 0.0]
    return matrix


def addNode(scene, className: str, name: str):
    node = scene.AddNewNodeByClass(className, scene.GenerateUniqueName(name))
    if node is None:
        raise CurvedSectionsError(f"could not create a {className} node")
    return node


def updateVolumeNode(volumeNode, array_KJI: np.ndarray, ijkToRas: np.ndarray) -> None:
    """Sets voxels and geometry of an output volume node (replacing its image data in place)."""
    slicer.util.updateVolumeFromArray(volumeNode, np.ascontiguousarray(array_KJI))
    volumeNode.SetIJKToRASMatrix(_numpyToMatrix(ijkToRas))


def setGreyDisplay(volumeNode, window: float, level: float) -> None:
    displayNode = volumeNode.GetDisplayNode()
    if displayNode is None:
        volumeNode.CreateDefaultDisplayNodes()
        displayNode = volumeNode.GetDisplayNode()
    if displayNode.IsA("vtkMRMLScalarVolumeDisplayNode"):
        displayNode.AutoWindowLevelOff()
        displayNode.SetWindowLevel(window, level)
    if volumeNode.GetScene().GetNodeByID(GREY_COLOR_NODE_ID) is not None:
        displayNode.SetAndObserveColorNodeID(GREY_COLOR_NODE_ID)


def setLabelDisplay(volumeNode, sourceVolumeNode) -> None:
    if volumeNode.GetDisplayNode() is None:
        volumeNode.CreateDefaultDisplayNodes()
    sourceDisplay = sourceVolumeNode.GetDisplayNode()
    if sourceDisplay is not None and sourceDisplay.GetColorNodeID():
        volumeNode.GetDisplayNode().SetAndObserveColorNodeID(sourceDisplay.GetColorNodeID())


def gridPolyData(points_RAS: np.ndarray, valid: np.ndarray, scalars: np.ndarray) -> vtk.vtkPolyData:
    """A triangle mesh of a (rows, columns, 3) grid of points: two triangles per quad of valid points."""
    rows, columns = points_RAS.shape[:2]
    index = np.arange(rows * columns, dtype=np.int64).reshape(rows, columns)
    quadValid = (valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, 1:] & valid[1:, :-1]).ravel()
    a, b = index[:-1, :-1].ravel()[quadValid], index[:-1, 1:].ravel()[quadValid]
    c, d = index[1:, 1:].ravel()[quadValid], index[1:, :-1].ravel()[quadValid]
    connectivity = np.column_stack([a, b, c, a, c, d]).reshape(-1)
    offsets = np.arange(0, connectivity.size + 1, 3, dtype=np.int64)

    cells = vtk.vtkCellArray()
    cells.SetData(numpy_support.numpy_to_vtkIdTypeArray(offsets, deep=True),
                  numpy_support.numpy_to_vtkIdTypeArray(connectivity, deep=True))
    vtkPoints = vtk.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(points_RAS.reshape(-1, 3).astype(np.float64), deep=True))
    polyData = vtk.vtkPolyData()
    polyData.SetPoints(vtkPoints)
    polyData.SetPolys(cells)
    scalarArray = numpy_support.numpy_to_vtk(np.ascontiguousarray(scalars.reshape(-1), dtype=np.float32), deep=True)
    scalarArray.SetName(SURFACE_SCALARS_NAME)
    polyData.GetPointData().SetScalars(scalarArray)
    return polyData


def updatePolylinesModelNode(modelNode, polylines_RAS: list) -> None:
    """A model made of polylines (e.g. boundary and side curves), each an (N, 3) array."""
    points = np.concatenate(polylines_RAS)
    lines = vtk.vtkCellArray()
    start = 0
    for polyline in polylines_RAS:
        lines.InsertNextCell(len(polyline))
        for index in range(start, start + len(polyline)):
            lines.InsertCellPoint(index)
        start += len(polyline)
    vtkPoints = vtk.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64), deep=True))
    polyData = vtk.vtkPolyData()
    polyData.SetPoints(vtkPoints)
    polyData.SetLines(lines)
    modelNode.SetAndObservePolyData(polyData)
    if modelNode.GetDisplayNode() is None:
        modelNode.CreateDefaultDisplayNodes()
    modelNode.GetDisplayNode().SetColor(1.0, 0.35, 0.1)
    modelNode.GetDisplayNode().SetLineWidth(3)


def updateSurfaceModelNode(modelNode, points_RAS: np.ndarray, valid: np.ndarray, scalars: np.ndarray,
                           window: float, level: float, colorNodeId: str | None = None) -> None:
    """Mesh with the sampled intensities as point scalars, shown in grey with the volume's W/L."""
    modelNode.SetAndObservePolyData(gridPolyData(points_RAS, valid, scalars))
    displayNode = modelNode.GetDisplayNode()
    if displayNode is None:
        modelNode.CreateDefaultDisplayNodes()
        displayNode = modelNode.GetDisplayNode()
    displayNode.SetActiveScalarName(SURFACE_SCALARS_NAME)
    displayNode.SetScalarVisibility(True)
    displayNode.SetBackfaceCulling(False)  # the section is seen from both sides
    colorNodeId = colorNodeId or GREY_COLOR_NODE_ID
    if modelNode.GetScene().GetNodeByID(colorNodeId) is not None:
        displayNode.SetAndObserveColorNodeID(colorNodeId)
    else:
        logging.debug("colour node %s not in the scene; the surface keeps its default colours", colorNodeId)
    displayNode.SetScalarRangeFlag(slicer.vtkMRMLDisplayNode.UseManualScalarRange)
    displayNode.SetScalarRange(level - window / 2.0, level + window / 2.0)


# --- Inputs made from arrays (phantoms, tests, the self-test) ------------------------------

def addVolumeFromArray(scene, array_KJI: np.ndarray, ijkToRas: np.ndarray, name: str = "volume",
                       labelmap: bool = False):
    """A new scalar (or label map) volume node holding array_KJI with the given geometry."""
    volumeNode = addNode(scene, "vtkMRMLLabelMapVolumeNode" if labelmap else "vtkMRMLScalarVolumeNode", name)
    updateVolumeNode(volumeNode, array_KJI, ijkToRas)
    volumeNode.CreateDefaultDisplayNodes()
    if not labelmap:
        setGreyDisplay(volumeNode, *automaticWindowLevel(array_KJI))
    return volumeNode


def addCurve(scene, points_RAS: np.ndarray, name: str = "curve", className: str = "vtkMRMLMarkupsCurveNode"):
    """A new markups curve node through the given control points (RAS)."""
    curveNode = addNode(scene, className, name)
    for point in np.asarray(points_RAS, dtype=float):
        curveNode.AddControlPoint(vtk.vtkVector3d(*point))
    curveNode.CreateDefaultDisplayNodes()
    return curveNode
