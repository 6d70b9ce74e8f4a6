"""Adapters between MRML nodes and the numpy geometry. Every function takes its scene or nodes.

Nothing here reads slicer.mrmlScene or slicer.app, so it runs on a plain vtkMRMLScene from
slicer-core as well as inside the Slicer application.
"""

from __future__ import annotations

import logging
import sys
import threading

import numpy as np
import slicer
# The VTK modules used, not `import vtk`: that loads every VTK module, 0.9 s of each command's start.
from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkCommonMath, vtkCommonTransforms
from vtkmodules.util import numpy_support

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml import VoxelTypes
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous

MAPPING_REFERENCE_ROLE = "CurvedSectionsMapping"
SECTION_TYPE_ATTRIBUTE = "CurvedSections.SectionType"  # on flattened volumes: ruled | freeform
GREY_COLOR_NODE_ID = "vtkMRMLColorTableNodeGrey"
SURFACE_SCALARS_NAME = "Intensity"
IMAGE_SCALARS_NAME = "ImageScalars"  # the name vtkImageData.AllocateScalars (updateVolumeNode) gives the voxels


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
    # vtk_to_numpy(...).astype(float) in one copy from the array's buffer (float32 points, usually): a third of its time
    return np.array(points.GetData(), dtype=float).reshape(-1, 3)


def controlPoints_World(curveNode) -> np.ndarray:
    return np.array([curveNode.GetNthControlPointPositionWorld(index)
                     for index in range(curveNode.GetNumberOfControlPoints())], dtype=float).reshape(-1, 3)


# --- Volumes -------------------------------------------------------------------------------

def matrixToNumpy(vtkMatrix) -> np.ndarray:
    return np.array(vtkMatrix.GetData(), dtype=float).reshape(4, 4)  # its 16 elements row by row, in one call


def numpyToMatrix(array: np.ndarray) -> vtkCommonMath.vtkMatrix4x4:
    matrix = vtkCommonMath.vtkMatrix4x4()
    matrix.DeepCopy(np.asarray(array, dtype=float).reshape(16).tolist())  # row by row, in one call
    return matrix


# The VTK array type of each numpy dtype that VTK arrays can share (numpy_support's; filled as they come)
_VTK_ARRAY_TYPES = {}


def sharedVtkArray(array: np.ndarray):
    """numpy_support.numpy_to_vtk(array, deep=False) of a C-contiguous 1D or 2D array of a native numeric type, in a
    tenth of its time (40 us, mostly spent finding the VTK type): a VTK array of the same type and components using
    array's memory, which it keeps a reference to. Other arrays go through numpy_to_vtk itself."""
    vtkType = _VTK_ARRAY_TYPES.get(array.dtype) if isinstance(array, np.ndarray) else None
    if vtkType is None or array.ndim not in (1, 2) or not array.flags.c_contiguous:
        if isinstance(array, np.ndarray) and array.dtype.kind in "iuf" and array.dtype.isnative:
            _VTK_ARRAY_TYPES.setdefault(array.dtype, numpy_support.get_vtk_array_type(array.dtype))
        return numpy_support.numpy_to_vtk(array, deep=False)
    vtkArray = vtkCommonCore.vtkDataArray.CreateDataArray(vtkType)
    vtkArray.SetNumberOfComponents(array.shape[1] if array.ndim == 2 else 1)
    vtkArray.SetVoidArray(array.reshape(-1), array.size, 1)  # 1: VTK never frees the memory
    vtkArray._numpy_reference = array  # as numpy_to_vtk keeps it
    return vtkArray


def worldToIjkMatrix(volumeNode) -> np.ndarray:
    """4x4 from world RAS to the volume's continuous (i, j, k), including a linear parent transform."""
    rasToIjk = vtkCommonMath.vtkMatrix4x4()
    volumeNode.GetRASToIJKMatrix(rasToIjk)
    worldToLocal = np.eye(4)
    transformNode = volumeNode.GetParentTransformNode()
    if transformNode is not None:
        if not transformNode.IsTransformToWorldLinear():
            raise CurvedSectionsError(
                f"volume {nodeName(volumeNode)} is under the non-linear transform {nodeName(transformNode)}, "
                "which no matrix represents: use worldToIjkPoints")
        fromWorld = vtkCommonMath.vtkMatrix4x4()
        transformNode.GetMatrixTransformFromWorld(fromWorld)
        worldToLocal = matrixToNumpy(fromWorld)
    return matrixToNumpy(rasToIjk) @ worldToLocal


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
    rasToIjk = vtkCommonMath.vtkMatrix4x4()
    volumeNode.GetRASToIJKMatrix(rasToIjk)
    return applyHomogeneous(matrixToNumpy(rasToIjk), transformPointsFromWorld(transformNode, points_RAS))


# Points passed to a VTK transform at a time: bounds the temporary vtkPoints (2 x 24 bytes a point).
_TRANSFORM_CHUNK_POINTS = 1 << 20


def transformPointsFromWorld(transformNode, points_RAS: np.ndarray) -> np.ndarray:
    """World RAS points (..., 3) mapped into the local frame of nodes under transformNode (NaN kept)."""
    points_RAS = np.asarray(points_RAS, dtype=float)
    fromWorld = vtkCommonTransforms.vtkGeneralTransform()
    transformNode.GetTransformFromWorld(fromWorld)
    flat = points_RAS.reshape(-1, 3)
    local = np.full(flat.shape, np.nan)
    finite = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    for start in range(0, len(finite), _TRANSFORM_CHUNK_POINTS):
        indices = finite[start:start + _TRANSFORM_CHUNK_POINTS]
        inputPoints = vtkCommonCore.vtkPoints()
        inputPoints.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(flat[indices]), deep=True))
        outputPoints = vtkCommonCore.vtkPoints()
        outputPoints.SetDataTypeToDouble()
        fromWorld.TransformPoints(inputPoints, outputPoints)
        if outputPoints.GetNumberOfPoints() != len(indices):
            raise CurvedSectionsError(f"transform {nodeName(transformNode)} could not map the sample points "
                                      "into the volume")
        local[indices] = numpy_support.vtk_to_numpy(outputPoints.GetData())
    return local.reshape(points_RAS.shape)


def ijkToRasMatrix(volumeNode) -> np.ndarray:
    matrix = vtkCommonMath.vtkMatrix4x4()
    volumeNode.GetIJKToRASMatrix(matrix)
    return matrixToNumpy(matrix)


def isLabelmap(volumeNode) -> bool:
    return volumeNode.IsA("vtkMRMLLabelMapVolumeNode")


def isColorVolume(volumeNode) -> bool:
    return volumeNode.IsA("vtkMRMLVectorVolumeNode") and volumeNode.GetImageData() is not None and \
        volumeNode.GetImageData().GetNumberOfScalarComponents() in (3, 4)


def outputVolumeClass(volumeNode) -> str:
    """The class of a flattened image of this volume: label map, colour (vector) or scalar volume."""
    if isLabelmap(volumeNode):
        return "vtkMRMLLabelMapVolumeNode"
    return "vtkMRMLVectorVolumeNode" if isColorVolume(volumeNode) else "vtkMRMLScalarVolumeNode"


def scalarVolumeArray(volumeNode) -> np.ndarray:
    """The volume's voxels as a [k, j, i] view of its image data (no copy)."""
    if volumeNode is None:
        raise CurvedSectionsError("no volume given")
    if not volumeNode.IsA("vtkMRMLScalarVolumeNode"):
        raise CurvedSectionsError(f"{nodeName(volumeNode)} is a {volumeNode.GetClassName()}, not a scalar volume")
    imageData = volumeNode.GetImageData()
    if imageData is None or imageData.GetNumberOfPoints() == 0:
        raise CurvedSectionsError(f"volume {nodeName(volumeNode)} has no image data")
    components = imageData.GetNumberOfScalarComponents()
    if components != 1 and not (volumeNode.IsA("vtkMRMLVectorVolumeNode") and components in (3, 4)):
        raise CurvedSectionsError(
            f"volume {nodeName(volumeNode)} has {components} components; scalar volumes, label maps and colour "
            "(RGB or RGBA vector) volumes are supported")
    return slicer.util.arrayFromVolume(volumeNode)  # [k, j, i] or [k, j, i, component] for colour


def fillValue(volumeNode) -> float:
    """The value given to pixels outside the volume: the volume's smallest finite value (0 where it has none)."""
    low = float(volumeNode.GetImageData().GetScalarRange()[0])
    if np.isfinite(low):
        return low
    array = slicer.util.arrayFromVolume(volumeNode)  # -inf voxels (VTK's range skips NaN, not infinities)
    finite = array[np.isfinite(array)]
    return float(finite.min()) if finite.size else 0.0


def windowLevel(volumeNode, array_KJI: np.ndarray | None = None) -> tuple[float, float]:
    """The volume's display window/level, or one computed from its intensities where it has none."""
    displayNode = volumeNode.GetDisplayNode()
    if displayNode is not None and displayNode.IsA("vtkMRMLScalarVolumeDisplayNode") and displayNode.GetWindow() > 0:
        return float(displayNode.GetWindow()), float(displayNode.GetLevel())
    return automaticWindowLevel(slicer.util.arrayFromVolume(volumeNode) if array_KJI is None else array_KJI)


def automaticWindowLevel(array: np.ndarray) -> tuple[float, float]:
    """Window/level spanning the 0.5th to 99.5th percentiles of a subsample of the finite values."""
    flat = array.reshape(-1)
    sample = flat[::max(1, flat.size // 200_000)]
    if np.issubdtype(sample.dtype, np.floating):
        sample = sample[np.isfinite(sample)]  # NaN voxels (some pipelines write them) would make both NaN
    if sample.size == 0:
        return 1.0, 0.0
    low, high = np.percentile(sample, [0.5, 99.5])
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


def nodesByClass(scene, className: str) -> list:
    """The nodes of a class (and its subclasses) in a scene, in scene order.

    vtkMRMLScene.GetNodesByClass returns a new collection that the caller must delete ("You are responsible
    for deleting the returned collection", vtkMRMLScene.h): Python's reference alone would leave it alive, so
    it is released here, as slicer.util.getNodesByClass does. Every caller in the module goes through this.
    """
    collection = scene.GetNodesByClass(className)
    if collection is None:
        return []
    collection.UnRegister(None)  # the reference GetNodesByClass gave the caller; Python keeps its own
    return [collection.GetItemAsObject(index) for index in range(collection.GetNumberOfItems())]


def addNode(scene, className: str, name: str):
    node = scene.AddNewNodeByClass(className, scene.GenerateUniqueName(name))
    if node is None:
        raise CurvedSectionsError(f"could not create a {className} node")
    return node


def updateVolumeNode(volumeNode, array_KJI: np.ndarray, ijkToRas: np.ndarray) -> None:
    """Sets voxels and geometry of an output volume node (replacing its image data in place)."""
    slicer.util.updateVolumeFromArray(volumeNode, np.ascontiguousarray(array_KJI))
    volumeNode.SetIJKToRASMatrix(numpyToMatrix(ijkToRas))


def updateVolumeNodeSharingArray(volumeNode, array_KJI: np.ndarray, ijkToRas: np.ndarray) -> None:
    """updateVolumeNode without the copy: the node's image data uses the memory of array_KJI
    ((k, j, i) or (k, j, i, components), C-contiguous), which the caller leaves unchanged afterwards.

    The VTK array keeps a reference to the numpy array, so either may outlive the other. Arrays VTK
    cannot share (not contiguous, 64-bit integers, booleans) are copied as updateVolumeNode does.
    """
    array = np.asarray(array_KJI)
    if (not array.flags.c_contiguous or array.ndim not in (3, 4) or array.dtype.kind not in "iuf"
            or array.dtype.itemsize > 4 and array.dtype.kind != "f" or not array.dtype.isnative):
        updateVolumeNode(volumeNode, array, ijkToRas)
        return
    components = array.shape[3] if array.ndim == 4 else 1
    scalars = sharedVtkArray(array.reshape(-1, components) if components > 1 else array.reshape(-1))
    scalars.SetName(IMAGE_SCALARS_NAME)
    imageData = volumeNode.GetImageData()
    if imageData is None:
        imageData = vtkCommonDataModel.vtkImageData()
        volumeNode.SetAndObserveImageData(imageData)
    imageData.SetDimensions(array.shape[2], array.shape[1], array.shape[0])
    imageData.GetPointData().SetScalars(scalars)
    volumeNode.SetIJKToRASMatrix(numpyToMatrix(ijkToRas))
    # The notifications of slicer.util.updateVolumeFromArray.
    volumeNode.StorableModified()
    volumeNode.Modified()
    volumeNode.InvokeEvent(slicer.vtkMRMLVolumeNode.ImageDataModifiedEvent, volumeNode)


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


# Triangles of whole grids by shape, built once and shared by every mesh of that shape (a few shapes:
# an interactive update keeps its shape).
_GRID_TRIANGLES_CACHE_SIZE = 2
_gridTrianglesCache = {}
# Triangles of partly valid grids (a rotated ruling's), by shape and valid mask: (mask, cells) entries, the most
# recently used last. An update that leaves the mask as it was (a new volume, interpolation, window) reuses them.
_MASKED_TRIANGLES_CACHE_SIZE = 2
_maskedTrianglesCache = []
_trianglesCacheLock = threading.Lock()  # gridCells may be called from several threads
# 0, 3, 6, ... (int32): the offsets of every triangle cell array made here are prefixes of it (grown as needed).
_triangleOffsetsArray = np.zeros(1, np.int32)
# Memory of the meshes' own arrays (a rotated ruling's clamped points and masked cells), reused once nothing refers
# to it: a new array of a few megabytes costs more in first touches of its pages (about 2 us each here) than the
# writing itself. Only buffers up to MESH_BUFFER_MAX_BYTES are kept, at most _MESH_BUFFER_COUNT of them.
_MESH_BUFFER_COUNT = 6
MESH_BUFFER_MAX_BYTES = 1 << 25
_meshBuffers = []
_meshBufferLock = threading.Lock()
_probe = [np.empty(1, np.uint8)]
_FREE_BUFFER_REFERENCES = sys.getrefcount(_probe[0])  # of a buffer only _meshBuffers holds (the list's, the call's)
del _probe

def meshBuffer(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array for a mesh's own data (its points or cells, shared with VTK arrays).

    Its memory is that of an earlier one where nothing refers to that anymore (the meshes that used it are gone:
    only this pool holds it), else new. Never memory that a mesh, result or caller still uses.
    """
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes > MESH_BUFFER_MAX_BYTES or nbytes == 0:
        return np.empty(shape, dtype)
    with _meshBufferLock:
        free = [index for index in range(len(_meshBuffers))
                if sys.getrefcount(_meshBuffers[index]) <= _FREE_BUFFER_REFERENCES]
        fitting = [index for index in free if _meshBuffers[index].nbytes >= nbytes]
        if fitting:
            buffer = _meshBuffers[min(fitting, key=lambda index: _meshBuffers[index].nbytes)]
        else:
            if len(_meshBuffers) >= _MESH_BUFFER_COUNT:
                if not free:
                    return np.empty(shape, dtype)
                _meshBuffers.pop(free[0])
            buffer = np.empty(nbytes, np.uint8)
            _meshBuffers.append(buffer)
        return buffer[:nbytes].view(dtype).reshape(shape)  # the view refers to the buffer while it is used


def clearTriangleCaches() -> None:
    """Forgets the cells kept for grids of recent shapes and masks (gridCells makes them anew)."""
    with _trianglesCacheLock:
        _gridTrianglesCache.clear()
        _maskedTrianglesCache.clear()


def _triangleOffsets(triangles: int) -> np.ndarray:
    """(triangles + 1,) int32 0, 3, 6, ...: a read-only prefix of one array shared by every mesh (no new array of
    offsets per mesh; a quarter larger than needed when a mesh needs more, the former ones kept by the meshes
    using them)."""
    global _triangleOffsetsArray
    if len(_triangleOffsetsArray) <= triangles:
        offsets = np.arange(0, 3 * max(triangles, int(1.25 * len(_triangleOffsetsArray))) + 1, 3, dtype=np.int32)
        offsets.setflags(write=False)
        _triangleOffsetsArray = offsets
    return _triangleOffsetsArray[:triangles + 1]


def _triangleCells(connectivity: np.ndarray) -> vtkCommonDataModel.vtkCellArray:
    """A vtkCellArray of triangles sharing the memory of connectivity ((triangles x 3) int32 values)."""
    connectivity = connectivity.reshape(-1)
    offsets = _triangleOffsets(connectivity.size // 3)
    cells = vtkCommonDataModel.vtkCellArray()
    if not cells.SetData(sharedVtkArray(offsets), sharedVtkArray(connectivity)):
        raise CurvedSectionsError("could not build the surface mesh cells")
    return cells


def _gridTriangles(rows: int, columns: int) -> tuple[np.ndarray, vtkCommonDataModel.vtkCellArray]:
    """(connectivity (quads, 6), cells of all quads) of a full grid: two triangles per quad (a, b, c),
    (a, c, d) with a = (j, i), b = (j, i + 1), c = (j + 1, i + 1), d = (j + 1, i), quads row by row."""
    key = (rows, columns)
    entry = _gridTrianglesCache.pop(key, None)
    if entry is None:
        if rows * columns >= 2 ** 31:
            raise CurvedSectionsError(f"a {columns} x {rows} grid is too large for a mesh")
        index = np.arange(rows * columns, dtype=np.int32).reshape(rows, columns)[:-1, :-1]
        connectivity = np.empty((max(rows - 1, 0), max(columns - 1, 0), 6), np.int32)
        for corner, offset in enumerate((0, 1, columns + 1, 0, columns + 1, columns)):
            np.add(index, offset, out=connectivity[..., corner])
        connectivity = connectivity.reshape(-1, 6)
        connectivity.setflags(write=False)
        entry = (connectivity, _triangleCells(connectivity))
        while len(_gridTrianglesCache) >= _GRID_TRIANGLES_CACHE_SIZE:
            _gridTrianglesCache.pop(next(iter(_gridTrianglesCache)))
    _gridTrianglesCache[key] = entry
    return entry


def _maskedTriangleConnectivity(valid: np.ndarray) -> np.ndarray:
    """(quads, 6) int32: the triangles of the quads of a (rows, columns) grid whose four corners are valid, row by
    row: the rows of _gridTriangles's connectivity that the quad mask selects (connectivity[quadValid], which took
    4.6 ms for 508 x 539 pixels; the compiled kernels make them in 0.7 ms, the numpy path in 1.2)."""
    rows, columns = valid.shape
    kernels = Backend.surfaceKernels()  # the same cells, compiled where numba is installed and on
    if kernels is not None and rows > 1 and columns > 1:
        validBytes = np.ascontiguousarray(valid).view(np.uint8)  # 0 or 1, as the kernels want them
        # Room for every quad (memory of former meshes: no page is touched but those written), then the prefix.
        connectivity = meshBuffer(((rows - 1) * (columns - 1), 6), np.int32)
        return connectivity[:kernels.validQuadTriangles(validBytes, connectivity)]
    quadValid = (valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, 1:] & valid[1:, :-1]).ravel()
    # The full grid's quads as 24-byte records: numpy selects whole records four times as fast as (quads, 6) rows.
    records = _gridTriangles(rows, columns)[0].view(np.dtype((np.void, 6 * 4))).reshape(-1)
    return records[quadValid].view(np.int32).reshape(-1, 6)


def _maskedGridCells(valid: np.ndarray) -> vtkCommonDataModel.vtkCellArray:
    """The cells of the valid quads of a grid (_maskedTriangleConnectivity), reused while the mask stays the same."""
    for index, (mask, cells) in enumerate(_maskedTrianglesCache):
        if mask.shape == valid.shape and np.array_equal(mask, valid):
            _maskedTrianglesCache.append(_maskedTrianglesCache.pop(index))
            return cells
    connectivity = _maskedTriangleConnectivity(valid)
    connectivity.setflags(write=False)
    cells = _triangleCells(connectivity)
    while len(_maskedTrianglesCache) >= _MASKED_TRIANGLES_CACHE_SIZE:
        _maskedTrianglesCache.pop(0)
    _maskedTrianglesCache.append((np.array(valid, dtype=bool), cells))
    return cells


def gridCells(valid: np.ndarray) -> vtkCommonDataModel.vtkCellArray:
    """The triangles of gridPolyData's mesh of a (rows, columns) grid: two per quad whose four corners are valid.

    Shared between meshes, never changed: the full grid's by shape, a partly valid grid's while its mask stays the
    same. May be called from another thread (the caches are locked).
    """
    valid = np.asarray(valid, dtype=bool)
    rows, columns = valid.shape
    with _trianglesCacheLock:  # the masked cells of a grid need no full grid's (a new shape: 2 ms more)
        return _gridTriangles(rows, columns)[1] if valid.all() else _maskedGridCells(valid)


def gridPolyData(points_RAS: np.ndarray, valid: np.ndarray, scalars: np.ndarray, copy: bool = True) -> vtkCommonDataModel.vtkPolyData:
    """A triangle mesh of a (rows, columns, 3) grid of points: two triangles per quad of valid points.

    With copy False the mesh's points and scalars use the memory of points_RAS and scalars where
    their types allow (the caller then leaves them unchanged).
    """
    rows, columns = points_RAS.shape[:2]
    cells = gridCells(valid)
    vtkPoints = vtkCommonCore.vtkPoints()
    flatPoints = np.ascontiguousarray(points_RAS.reshape(-1, 3), dtype=np.float64)
    vtkPoints.SetData(numpy_support.numpy_to_vtk(flatPoints, deep=True) if copy else sharedVtkArray(flatPoints))
    polyData = vtkCommonDataModel.vtkPolyData()
    polyData.SetPoints(vtkPoints)
    polyData.SetPolys(cells)
    rows, columns = points_RAS.shape[:2]
    if scalars.ndim == 3:  # colour: one unsigned char per component, shown as is
        flatScalars = np.ascontiguousarray(np.clip(scalars, 0, 255).reshape(rows * columns, -1), dtype=np.uint8)
    else:
        flatScalars = np.ascontiguousarray(scalars.reshape(-1), dtype=np.float32)
    deep = copy or scalars.ndim == 3
    scalarArray = numpy_support.numpy_to_vtk(flatScalars, deep=True) if deep else sharedVtkArray(flatScalars)
    scalarArray.SetName(SURFACE_SCALARS_NAME)
    polyData.GetPointData().SetScalars(scalarArray)
    return polyData


def updatePolylinesModelNode(modelNode, polylines_RAS: list) -> None:
    """A model made of polylines (e.g. boundary and side curves), each an (N, 3) array."""
    points = np.concatenate(polylines_RAS)
    lines = vtkCommonDataModel.vtkCellArray()
    start = 0
    for polyline in polylines_RAS:
        lines.InsertNextCell(len(polyline))
        for index in range(start, start + len(polyline)):
            lines.InsertCellPoint(index)
        start += len(polyline)
    vtkPoints = vtkCommonCore.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64), deep=True))
    polyData = vtkCommonDataModel.vtkPolyData()
    polyData.SetPoints(vtkPoints)
    polyData.SetLines(lines)
    modelNode.SetAndObservePolyData(polyData)
    if modelNode.GetDisplayNode() is None:
        modelNode.CreateDefaultDisplayNodes()
    modelNode.GetDisplayNode().SetColor(1.0, 0.35, 0.1)
    modelNode.GetDisplayNode().SetLineWidth(3)


def updateSurfaceModelNode(modelNode, points_RAS: np.ndarray, valid: np.ndarray, scalars: np.ndarray,
                           window: float, level: float, colorNodeId: str | None = None, copy: bool = True) -> None:
    """Mesh with the sampled intensities as point scalars, shown in grey with the volume's W/L.

    copy False: the mesh uses the memory of points_RAS and scalars (see gridPolyData).
    """
    modelNode.SetAndObservePolyData(gridPolyData(points_RAS, valid, scalars, copy=copy))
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
    if scalars.ndim == 3:
        displayNode.SetScalarRangeFlag(slicer.vtkMRMLDisplayNode.UseDirectMapping)
        return
    displayNode.SetScalarRangeFlag(slicer.vtkMRMLDisplayNode.UseManualScalarRange)
    displayNode.SetScalarRange(level - window / 2.0, level + window / 2.0)


# --- Inputs made from arrays (phantoms, tests, the self-test) ------------------------------

def addVolumeFromArray(scene, array_KJI: np.ndarray, ijkToRas: np.ndarray, name: str = "volume",
                       labelmap: bool = False):
    """A new scalar (or label map) volume node holding array_KJI with the given geometry; a (k, j, i, 3 or 4)
    array makes a vector (colour) volume node. Voxel types VTK cannot hold are converted (vtkCompatibleArray)."""
    array_KJI = VoxelTypes.vtkCompatibleArray(array_KJI, f"volume {name}")
    vector = array_KJI.ndim == 4
    if vector and (labelmap or array_KJI.shape[3] not in VoxelTypes.VECTOR_COMPONENTS):
        raise CurvedSectionsError(
            f"volume {name} has {array_KJI.shape[3]} components per voxel; "
            + ("a label map has one" if labelmap else "scalar volumes and 3- or 4-component (RGB, RGBA) vector "
                                                      "volumes are supported"))
    className = ("vtkMRMLVectorVolumeNode" if vector else
                 "vtkMRMLLabelMapVolumeNode" if labelmap else "vtkMRMLScalarVolumeNode")
    volumeNode = addNode(scene, className, name)
    updateVolumeNode(volumeNode, array_KJI, ijkToRas)
    volumeNode.CreateDefaultDisplayNodes()
    if not labelmap and not vector:
        setGreyDisplay(volumeNode, *automaticWindowLevel(array_KJI))
    return volumeNode


def addCurve(scene, points_RAS: np.ndarray, name: str = "curve", className: str = "vtkMRMLMarkupsCurveNode"):
    """A new markups curve node through the given control points (RAS)."""
    curveNode = addNode(scene, className, name)
    setControlPoints(curveNode, points_RAS)
    curveNode.CreateDefaultDisplayNodes()
    return curveNode


def setControlPoints(curveNode, points_World: np.ndarray) -> None:
    """Sets the curve's control points to points_World (N, 3), in one call (one update of the curve).

    MRML still adds the points one by one inside that call, each in time growing with the points already there
    (8,000 points take 4 s, 100,000 ten minutes): callers thin dense point lists first (FileIO.curveControlPoints).
    """
    points = np.ascontiguousarray(np.asarray(points_World, dtype=float).reshape(-1, 3))
    vtkPoints = vtkCommonCore.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(points, deep=True))
    curveNode.SetControlPointPositionsWorld(vtkPoints)
