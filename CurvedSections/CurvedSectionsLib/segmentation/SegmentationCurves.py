"""Curves from the segments of Slicer segmentation nodes (the module's "Curve from segmentation"), and from label
arrays (what the web page holds): the centerline of the segment as markups curve nodes, with the inscribed
radius at each control point as the curve's "Radius" measurement, as `curved-sections centerline` writes it.

The segment is taken as a binary labelmap in world RAS (the segmentation's parent transform applied): its own
labelmap where that is its source representation, else converted from its closed surface on a copy (the input
segmentation gains no representation), and resampled onto the reference volume's grid where one is given. A
closed surface is converted on the segmentation's reference geometry where it has one (a segmentation made in
Slicer has its source volume's); without one, on a grid of its own, isotropic, of SURFACE_GRID_VOXELS at most
around the surface: Slicer's default grid for it is very fine (0.06 mm for an 8 mm tube, 16 million voxels, and
40 s for the centerline).
Nothing is added to the scene until the centerline is found, and a failure after that removes what was added:
the scene is left as it was. Every function takes its scene or nodes (no slicer.mrmlScene).
"""

from __future__ import annotations

import importlib.util
import logging

import numpy as np
import slicer
from vtkmodules import vtkCommonDataModel, vtkCommonMath, vtkCommonTransforms
from vtkmodules.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.segmentation import CenterlineCurves
from CurvedSectionsLib.segmentation.Centerline import computeCenterline

# The conversion rules Slicer's Segmentations module registers (vtkSlicerSegmentationsModuleLogic::RegisterNodes);
# a headless scene has none, so a segment stored as a closed surface could not become a labelmap.
CONVERSION_RULES = ("vtkBinaryLabelmapToClosedSurfaceConversionRule", "vtkClosedSurfaceToBinaryLabelmapConversionRule")
# The voxels, at most, of the grid a closed surface without a reference geometry is converted on (module doc): an
# aorta's surface (120 x 160 x 450 mm) at 1.3 mm, an 8 mm tube 50 mm long at 0.1 mm (8 s for its centerline).
SURFACE_GRID_VOXELS = 4_000_000
# Voxels of margin around the surface on that grid.
SURFACE_GRID_MARGIN_VOXELS = 2


def ensureConversionRules() -> None:
    """Registers the labelmap <-> closed surface conversion rules where they are not (headless); never twice."""
    factory = slicer.vtkSegmentationConverterFactory.GetInstance()
    registered = {rule.GetClassName() for rule in factory.GetConverterRules()}
    for className in CONVERSION_RULES:
        if className not in registered and hasattr(slicer, className):
            factory.RegisterConverterRule(getattr(slicer, className)())


def segmentNames(segmentationNode) -> list:
    segmentation = segmentationNode.GetSegmentation()
    return [segmentation.GetNthSegment(index).GetName() for index in range(segmentation.GetNumberOfSegments())]


def findSegmentId(segmentationNode, segment: str) -> str:
    """The ID of a segment given by its ID or its name (IDs first)."""
    if segmentationNode is None or not segmentationNode.IsA("vtkMRMLSegmentationNode"):
        what = segmentationNode.GetClassName() if segmentationNode is not None else "nothing"
        raise CurvedSectionsError(f"a segmentation node is needed, not {what}")
    segmentation = segmentationNode.GetSegmentation()
    name = mrml.nodeName(segmentationNode)
    if segmentation.GetNumberOfSegments() == 0:
        raise CurvedSectionsError(f"segmentation {name} has no segments")
    if segment and segmentation.GetSegment(segment) is not None:
        return segment
    byName = segmentation.GetSegmentIdBySegmentName(segment or "")
    if byName:
        return byName
    raise CurvedSectionsError(f"segmentation {name} has no segment {segment!r} (its segments: "
                              f"{', '.join(repr(n) for n in segmentNames(segmentationNode))})")


def _referenceImage(volumeNode):
    """An empty oriented image on the volume's grid, in world RAS (a linear parent transform applied)."""
    imageData = volumeNode.GetImageData()
    if imageData is None:
        raise CurvedSectionsError(f"the reference volume {mrml.nodeName(volumeNode)} has no image data")
    ijkToWorld = mrml.ijkToRasMatrix(volumeNode)
    transformNode = volumeNode.GetParentTransformNode()
    if transformNode is not None:
        if not transformNode.IsTransformToWorldLinear():
            raise CurvedSectionsError(f"the reference volume {mrml.nodeName(volumeNode)} is under a non-linear "
                                      "transform: harden it first")
        toWorld = vtkCommonMath.vtkMatrix4x4()
        transformNode.GetMatrixTransformToWorld(toWorld)
        ijkToWorld = mrml.matrixToNumpy(toWorld) @ ijkToWorld
    reference = slicer.vtkOrientedImageData()
    reference.SetExtent(imageData.GetExtent())
    reference.SetImageToWorldMatrix(mrml.numpyToMatrix(ijkToWorld))
    return reference


def segmentMask(segmentationNode, segmentId: str, referenceVolumeNode=None) -> tuple[np.ndarray, np.ndarray]:
    """(mask [k, j, i] bool, IJK-to-world RAS 4x4) of one segment (see the module docstring); the input
    segmentation is not modified."""
    segmentId = findSegmentId(segmentationNode, segmentId)
    segment = segmentationNode.GetSegmentation().GetSegment(segmentId)
    description = f"segment {segment.GetName()!r} of segmentation {mrml.nodeName(segmentationNode)}"
    ensureConversionRules()
    labelmap = slicer.vtkOrientedImageData()
    converted = _onAGridOfItsOwn(segmentationNode, segmentId)  # (node, its scene): the scene keeps the copy alive
    if not slicer.vtkSlicerSegmentationsModuleLogic.GetSegmentBinaryLabelmapRepresentation(
            converted[0] if converted else segmentationNode, segmentId, labelmap, True):
        raise CurvedSectionsError(f"{description} cannot be converted to a binary labelmap")
    if converted:
        segment = converted[0].GetSegmentation().GetSegment(segmentId)  # its label value in the copy
    if referenceVolumeNode is not None:
        resampled = slicer.vtkOrientedImageData()
        if not slicer.vtkOrientedImageDataResample.ResampleOrientedImageToReferenceOrientedImage(
                labelmap, _referenceImage(referenceVolumeNode), resampled, False, False):
            raise CurvedSectionsError(f"{description} cannot be resampled onto the grid of the reference volume "
                                      f"{mrml.nodeName(referenceVolumeNode)}")
        labelmap = resampled
    scalars = labelmap.GetPointData().GetScalars()
    extent = labelmap.GetExtent()
    if scalars is None or extent[1] < extent[0] or extent[3] < extent[2] or extent[5] < extent[4]:
        raise CurvedSectionsError(f"{description} is empty: it holds no voxel" + (
            f" within the reference volume {mrml.nodeName(referenceVolumeNode)}" if referenceVolumeNode else ""))
    dimensions = labelmap.GetDimensions()
    # A labelmap shared by the segments of one layer holds each one's label value.
    mask_KJI = numpy_support.vtk_to_numpy(scalars).reshape(dimensions[::-1]) == segment.GetLabelValue()
    imageToWorld = vtkCommonMath.vtkMatrix4x4()
    labelmap.GetImageToWorldMatrix(imageToWorld)
    ijkToRas = mrml.matrixToNumpy(imageToWorld)
    ijkToRas[:3, 3] += ijkToRas[:3, :3] @ np.array(extent[::2], dtype=float)  # index 0 is the extent's first voxel
    if not mask_KJI.any():
        raise CurvedSectionsError(f"{description} is empty: it holds no voxel" + (
            f" within the reference volume {mrml.nodeName(referenceVolumeNode)}" if referenceVolumeNode else ""))
    return mask_KJI, ijkToRas


def _onAGridOfItsOwn(segmentationNode, segmentId: str):
    """A copy of the segment in a scene of its own, under the segmentation's transform to world, to be converted
    on a grid of SURFACE_GRID_VOXELS (module doc): (node, scene); None where Slicer's conversion applies as it is
    (the segment has a labelmap, or the segmentation a reference geometry)."""
    converter = slicer.vtkSegmentationConverter
    segmentation = segmentationNode.GetSegmentation()
    surface = segmentation.GetSegment(segmentId).GetRepresentation(
        converter.GetSegmentationClosedSurfaceRepresentationName())
    if (segmentation.ContainsRepresentation(converter.GetSegmentationBinaryLabelmapRepresentationName())
            or segmentation.GetConversionParameter(converter.GetReferenceImageGeometryParameterName())
            or surface is None or surface.GetNumberOfPoints() == 0):
        return None
    bounds = np.array(surface.GetBounds(), dtype=float).reshape(3, 2)
    sizeMm = np.maximum(bounds[:, 1] - bounds[:, 0], 1e-3)
    spacingMm = max(float(np.cbrt(np.prod(sizeMm) / SURFACE_GRID_VOXELS)), 1e-3)
    voxels = lambda spacing: np.ceil(sizeMm / spacing).astype(int) + 2 * SURFACE_GRID_MARGIN_VOXELS  # noqa: E731
    while np.prod(voxels(spacingMm).astype(float)) > SURFACE_GRID_VOXELS:  # the margins count too
        spacingMm *= 1.02
    grid = slicer.vtkOrientedImageData()
    grid.SetSpacing(spacingMm, spacingMm, spacingMm)
    grid.SetOrigin(*(bounds[:, 0] - SURFACE_GRID_MARGIN_VOXELS * spacingMm))
    counts = voxels(spacingMm) - 1  # the extent's last index
    grid.SetExtent(0, int(counts[0]), 0, int(counts[1]), 0, int(counts[2]))
    scene = mrml.createScene()
    copy = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", segmentationNode.GetName())
    copy.SetSourceRepresentationToClosedSurface()
    surfaceCopy = vtkCommonDataModel.vtkPolyData()
    surfaceCopy.DeepCopy(surface)
    segment = segmentation.GetSegment(segmentId)
    if copy.AddSegmentFromClosedSurfaceRepresentation(surfaceCopy, segment.GetName(), segment.GetColor(),
                                                      segmentId) != segmentId:
        return None
    copy.GetSegmentation().SetConversionParameter(converter.GetReferenceImageGeometryParameterName(),
                                                  converter.SerializeImageGeometry(grid))
    parent = segmentationNode.GetParentTransformNode()
    if parent is not None:
        toWorld = vtkCommonTransforms.vtkGeneralTransform()
        slicer.vtkMRMLTransformNode.GetTransformBetweenNodes(parent, None, toWorld)
        transform = scene.AddNewNodeByClass("vtkMRMLTransformNode", parent.GetName())
        transform.SetAndObserveTransformToParent(toWorld)
        copy.SetAndObserveTransformNodeID(transform.GetID())
    return copy, scene


def centerlineAvailable() -> bool:
    """Whether the centerline can be computed here: it needs scikit-image (Slicer does not bundle it)."""
    return importlib.util.find_spec("skimage") is not None


def addSegmentFromMask(segmentationNode, mask_KJI: np.ndarray, ijkToRas: np.ndarray, name: str = "Segment",
                       color=(0.9, 0.3, 0.3)) -> str:
    """Adds a mask [k, j, i] on the grid ijkToRas (RAS) to a segmentation node as a binary labelmap segment;
    returns its ID (a label array's label shown as a segment, e.g. by the web page or a test)."""
    mask_KJI = np.asarray(mask_KJI)
    if mask_KJI.ndim != 3:
        raise CurvedSectionsError(f"a 3D mask is needed, got {mask_KJI.ndim} dimensions")
    image = slicer.vtkOrientedImageData()
    image.SetDimensions(*mask_KJI.shape[::-1])
    image.AllocateScalars(3, 1)  # VTK_UNSIGNED_CHAR
    values = numpy_support.numpy_to_vtk(np.ascontiguousarray(mask_KJI != 0, dtype=np.uint8).reshape(-1), deep=True)
    image.GetPointData().GetScalars().DeepCopy(values)
    image.SetImageToWorldMatrix(mrml.numpyToMatrix(np.asarray(ijkToRas, dtype=float)))
    return segmentationNode.AddSegmentFromBinaryLabelmapRepresentation(image, name, list(color))


def _removeNodes(scene, nodes) -> None:
    """Removes nodes and their display and storage nodes."""
    for node in nodes:
        if node is None or scene.GetNodeByID(node.GetID()) is None:
            continue
        helpers = [node.GetNthDisplayNode(index) for index in range(node.GetNumberOfDisplayNodes())]
        helpers.append(node.GetStorageNode())
        scene.RemoveNode(node)
        for helper in helpers:
            if helper is not None and scene.GetNodeByID(helper.GetID()) is not None:
                scene.RemoveNode(helper)


def _uniqueName(scene, name: str) -> str:
    """The name, or the scene's next unique one where a node has it already."""
    return name if scene.GetFirstNodeByName(name) is None else scene.GenerateUniqueName(name)


def _checkSpacing(pointSpacingMm) -> None:
    if pointSpacingMm is not None and not pointSpacingMm > 0:
        raise CurvedSectionsError(f"the point spacing must be > 0 mm, got {pointSpacingMm:g}")


def addCenterlineCurves(scene, result, name: str, pointSpacingMm=None, source: str | None = None) -> list:
    """Curve nodes of a CenterlineResult (the main path named name, the branches name-branch1, ...); all or none:
    a failure removes those already added."""
    _checkSpacing(pointSpacingMm)
    added = []
    try:
        for index, branch in enumerate(result.branches):
            baseName = name if index == 0 else f"{name}-branch{index}"
            curveNode, _ = CenterlineCurves.addCenterlineCurve(scene, branch, _uniqueName(scene, baseName),
                                                               pointSpacingMm)
            added.append(curveNode)
            if source:
                curveNode.SetAttribute(CenterlineCurves.SEGMENTATION_SOURCE_ATTRIBUTE, source)
    except BaseException:
        _removeNodes(scene, added)
        raise
    return added


def curvesFromMask(scene, mask_KJI: np.ndarray, ijkToRas: np.ndarray, name: str, fromPoint_RAS=None, toPoint_RAS=None,
                   pointSpacingMm=None, branches: bool = False, warnings: list | None = None,
                   source: str | None = None) -> list:
    """Curve nodes along the centerline of a binary mask [k, j, i] on the grid ijkToRas (RAS), added to the scene
    (the main path first, then the side branches with branches=True). Warnings (pieces, cavities, loops) are
    logged and appended to warnings where a list is given."""
    _checkSpacing(pointSpacingMm)
    result = computeCenterline(mask_KJI, ijkToRas, fromPoint_RAS, toPoint_RAS, branches=branches, name=name)
    for warning in result.warnings:
        logging.warning("%s", warning)
    if warnings is not None:
        warnings.extend(result.warnings)
    return addCenterlineCurves(scene, result, f"{name}-centerline", pointSpacingMm, source)


def curvesFromLabelArray(scene, labels_KJI: np.ndarray, ijkToRas: np.ndarray, label: int, name: str | None = None,
                         **options) -> list:
    """curvesFromMask of the voxels of one label value of a label array [k, j, i] (a labelmap volume's array, or
    a .seg.nrrd layer); name: the segment's name (default "label N")."""
    labels_KJI = np.asarray(labels_KJI)
    if labels_KJI.ndim != 3:
        raise CurvedSectionsError(f"a 3D label array is needed, got {labels_KJI.ndim} dimensions")
    mask = labels_KJI == label
    name = name or f"label {label}"
    if not mask.any():
        present = np.unique(labels_KJI[labels_KJI != 0])[:20]
        raise CurvedSectionsError(f"{name} is empty: no voxel has label {label} (labels present: "
                                  f"{', '.join(str(int(value)) for value in present) or 'none'})")
    return curvesFromMask(scene, mask, ijkToRas, name, **options)


def curveFromSegment(segmentationNode, segmentId: str, referenceVolumeNode=None, fromPoint_RAS=None,
                     toPoint_RAS=None, pointSpacingMm=None, branches: bool = False, name: str | None = None,
                     warnings: list | None = None) -> list:
    """Markups curve nodes along the centerline of a segment (given by ID or name), added to the segmentation
    node's scene: [main path, branch 1, ...] (one curve unless branches). Named "<name>-centerline" (name: the
    segment's by default), each with the inscribed radius as its "Radius" measurement. Points in world RAS."""
    scene = segmentationNode.GetScene() if segmentationNode is not None else None
    segmentId = findSegmentId(segmentationNode, segmentId)
    if scene is None:
        raise CurvedSectionsError(f"segmentation {mrml.nodeName(segmentationNode)} is in no scene")
    _checkSpacing(pointSpacingMm)
    segmentName = segmentationNode.GetSegmentation().GetSegment(segmentId).GetName()
    mask_KJI, ijkToRas = segmentMask(segmentationNode, segmentId, referenceVolumeNode)
    return curvesFromMask(scene, mask_KJI, ijkToRas, name or segmentName, fromPoint_RAS, toPoint_RAS,
                          pointSpacingMm, branches, warnings,
                          source=f"{mrml.nodeName(segmentationNode)}:{segmentName}")
