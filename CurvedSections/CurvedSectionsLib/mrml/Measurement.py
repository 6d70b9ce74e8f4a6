"""Measuring on flattened images with MRML nodes: markups drawn on a flattened volume mapped to the
patient, true lengths along the surface, patient points back to pixels, and a grid transform export.

Every function takes the flattened volume node (output of a ruled or free-form section): its mapping
volume travels with it as the node reference MAPPING_REFERENCE_ROLE, so measuring works the same on a
scene saved and loaded again.
"""

from __future__ import annotations

import numpy as np
import slicer
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.geometry import CrossSections, Mapping
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.Errors import CurvedSectionsError

# A line drawn on a free-form flattening runs along the distance-preserving lines within this angle.
ALONG_LINES_TOLERANCE_DEG = 1.0
# The section type of straightened volumes (cross-sections along a curve): a mapping of several slices
STACK_SECTION_TYPE = "cross-sections"


def isStraightenedVolume(volumeNode) -> bool:
    """Whether a section volume is a stack of planes (cross-sections, the straightened volume): its mapping has a
    3D point for every voxel of every slice, continuous positions map by trilinear interpolation."""
    return volumeNode is not None and volumeNode.GetAttribute(mrml.SECTION_TYPE_ATTRIBUTE) == STACK_SECTION_TYPE


def mappingStack(sectionVolumeNode) -> np.ndarray:
    """(slices, rows, columns, 3) world RAS point of every voxel of a section volume (one slice for flattened ones)."""
    if sectionVolumeNode is None:
        raise CurvedSectionsError("no flattened volume given")
    mappingNode = sectionVolumeNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE)
    if mappingNode is None or mappingNode.GetImageData() is None:
        raise CurvedSectionsError(f"{mrml.nodeName(sectionVolumeNode)} is not a flattened section: it has no "
                                  "mapping to the patient")
    return slicer.util.arrayFromVolume(mappingNode).astype(float)


def voxelsToPatient(straightenedVolumeNode, voxels_IJK) -> np.ndarray:
    """World RAS points (N, 3) of continuous voxel positions (N, 3) of a straightened volume (NaN outside it)."""
    return CrossSections.voxelToPoint(mappingStack(straightenedVolumeNode),
                                      np.asarray(voxels_IJK, dtype=float).reshape(-1, 3))


def flattenedMapping(flattenedVolumeNode) -> np.ndarray:
    """(rows, columns, 3) world RAS point of every pixel of a flattened volume node."""
    if flattenedVolumeNode is None:
        raise CurvedSectionsError("no flattened volume given")
    if isStraightenedVolume(flattenedVolumeNode):  # its first plane alone would be taken for the whole
        raise CurvedSectionsError(f"{mrml.nodeName(flattenedVolumeNode)} is a straightened volume (cross-sections), "
                                  "not a flattened image: use voxelsToPatient, mapMarkupsToPatient or "
                                  "exportGridTransform")
    mappingNode = flattenedVolumeNode.GetNodeReference(mrml.MAPPING_REFERENCE_ROLE)
    if mappingNode is None or mappingNode.GetImageData() is None:
        raise CurvedSectionsError(f"{mrml.nodeName(flattenedVolumeNode)} is not a flattened section: it has no "
                                  "mapping to the patient")
    mapping = slicer.util.arrayFromVolume(mappingNode)
    if len(mapping) != 1:  # a rotational series: its first rotation alone would be taken for every one
        raise CurvedSectionsError(f"{mrml.nodeName(flattenedVolumeNode)} holds {len(mapping)} sections (a rotational "
                                  "series), not one flattened image: map a point of one rotation with "
                                  "CrossSectionViews.sectionPointToPatient")
    return mapping[0].astype(float)


def _stepMm(flattenedVolumeNode) -> float:
    return float(flattenedVolumeNode.GetSpacing()[0])


def worldToPixels(flattenedVolumeNode, points_World: np.ndarray) -> np.ndarray:
    """(i, j) of points given in the flattened volume's own frame (where markups placed on it lie)."""
    ijk = mrml.worldToIjkPoints(flattenedVolumeNode, np.asarray(points_World, dtype=float).reshape(-1, 3))
    return ijk[:, :2]


def pixelsToFlattenedWorld(flattenedVolumeNode, pixels_IJ: np.ndarray) -> np.ndarray:
    pixels_IJ = np.asarray(pixels_IJ, dtype=float).reshape(-1, 2)
    ijk = np.column_stack((pixels_IJ, np.zeros(len(pixels_IJ))))
    return ijk @ mrml.ijkToRasMatrix(flattenedVolumeNode)[:3, :3].T + mrml.ijkToRasMatrix(flattenedVolumeNode)[:3, 3]


def _markupsPixels(flattenedVolumeNode, markupsNode) -> np.ndarray:
    """The drawn geometry in pixels: control points of a point list, Slicer's curve points otherwise."""
    if markupsNode is None:
        raise CurvedSectionsError("no markups given")
    if markupsNode.IsA("vtkMRMLMarkupsCurveNode") or markupsNode.IsA("vtkMRMLMarkupsLineNode"):
        points = markupsNode.GetCurvePointsWorld()
        if points is None or points.GetNumberOfPoints() < 2:
            raise CurvedSectionsError(f"{mrml.nodeName(markupsNode)} needs at least 2 points to be measured")
        world = numpy_support.vtk_to_numpy(points.GetData()).astype(float)
    else:
        world = mrml.controlPoints_World(markupsNode)
        if not len(world):
            raise CurvedSectionsError(f"{mrml.nodeName(markupsNode)} has no control points")
    return worldToPixels(flattenedVolumeNode, world)


def mapMarkupsToPatient(scene, flattenedVolumeNode, markupsNode, name: str | None = None):
    """A new markups node in patient space for markups placed on a flattened volume.

    Points map to their 3D points. Lines and curves become curves whose points follow the surface under
    the drawn geometry (every 1/10 pixel), not straight 3D chords between the mapped control points.
    """
    if isStraightenedVolume(flattenedVolumeNode):
        return _mapStackMarkupsToPatient(scene, flattenedVolumeNode, markupsNode, name)
    mapping = flattenedMapping(flattenedVolumeNode)
    pixels = _markupsPixels(flattenedVolumeNode, markupsNode)
    if _isPath(markupsNode):
        return _patientMarkups(scene, markupsNode, name, Mapping.pathOnSurface(mapping, pixels))
    return _patientMarkups(scene, markupsNode, name, Mapping.pixelToPoint(mapping, pixels),
                           "lies on a pixel with no 3D point (off the surface)")


def _isPath(markupsNode) -> bool:
    return markupsNode.IsA("vtkMRMLMarkupsCurveNode") or markupsNode.IsA("vtkMRMLMarkupsLineNode")


def _patientMarkups(scene, markupsNode, name: str | None, points, offWhere: str | None = None):
    """The patient copy of markupsNode: a linear curve through a line's or curve's dense path points (every half
    pixel or voxel), else the same markups at the control points' 3D points (offWhere: what a point with none
    does)."""
    name = name or f"{mrml.nodeName(markupsNode)} in patient"
    if _isPath(markupsNode):
        className = "vtkMRMLMarkupsClosedCurveNode" if markupsNode.IsA("vtkMRMLMarkupsClosedCurveNode") \
            else "vtkMRMLMarkupsCurveNode"
        output = mrml.addCurve(scene, points[::Mapping.PATH_SAMPLES_PER_PIXEL // 2 or 1], name, className)
        output.SetCurveTypeToLinear()
        return output
    missing = np.flatnonzero(~np.all(np.isfinite(points), axis=1))
    if len(missing):
        raise CurvedSectionsError(f"control point {int(missing[0]) + 1} of {mrml.nodeName(markupsNode)} {offWhere}")
    output = mrml.addNode(scene, markupsNode.GetClassName(), name)
    for index, point in enumerate(points):
        output.AddControlPoint(vtk.vtkVector3d(*point), markupsNode.GetNthControlPointLabel(index))
    output.CreateDefaultDisplayNodes()
    return output


def _mapStackMarkupsToPatient(scene, straightenedVolumeNode, markupsNode, name: str | None):
    """mapMarkupsToPatient for a straightened volume: its voxel positions (i, j, k) mapped by trilinear interpolation;
    lines and curves followed every 1/10 voxel."""
    mapping = mappingStack(straightenedVolumeNode)
    _markupsPixels(straightenedVolumeNode, markupsNode)  # the same checks of the markups as on flattened images
    isPath = _isPath(markupsNode)
    world = (np.array(markupsNode.GetCurvePointsWorld().GetData(), dtype=float).reshape(-1, 3) if isPath
             else mrml.controlPoints_World(markupsNode))
    voxels = mrml.worldToIjkPoints(straightenedVolumeNode, world)
    if isPath:
        path = CrossSections.denseVoxelPath(voxels, Mapping.PATH_SAMPLES_PER_PIXEL)
        points = CrossSections.voxelToPoint(mapping, path)
        if not np.all(np.isfinite(points)):
            raise CurvedSectionsError(f"{mrml.nodeName(markupsNode)} leaves the straightened volume")
        return _patientMarkups(scene, markupsNode, name, points)
    return _patientMarkups(scene, markupsNode, name, CrossSections.voxelToPoint(mapping, voxels),
                           "lies outside the straightened volume")


def measureOnFlattened(flattenedVolumeNode, markupsNode) -> dict:
    """Length of a line or curve drawn on a flattened image: in the image, and along the surface in 3D."""
    if not (markupsNode is not None and (markupsNode.IsA("vtkMRMLMarkupsCurveNode")
                                         or markupsNode.IsA("vtkMRMLMarkupsLineNode"))):
        raise CurvedSectionsError("only a markups line or curve can be measured")
    if markupsNode.GetNumberOfDefinedControlPoints() < 2:
        raise CurvedSectionsError(f"{mrml.nodeName(markupsNode)} needs at least 2 points to be measured")
    mapping = flattenedMapping(flattenedVolumeNode)
    pixels = _markupsPixels(flattenedVolumeNode, markupsNode)
    imageLength = Mapping.imageLengthMm(pixels, _stepMm(flattenedVolumeNode))
    surfaceLength = Mapping.surfaceLengthMm(mapping, pixels)
    sectionType = flattenedVolumeNode.GetAttribute(mrml.SECTION_TYPE_ATTRIBUTE) or "ruled"
    segments = np.diff(pixels, axis=0)
    segments = segments[np.linalg.norm(segments, axis=1) > 1e-9]
    anglesFromLinesDeg = np.degrees(np.arctan2(np.abs(segments[:, 0]), np.abs(segments[:, 1])))
    return {
        "imageLengthMm": imageLength,
        "surfaceLengthMm": surfaceLength,
        "relativeDifference": (surfaceLength - imageLength) / imageLength if imageLength > 0 else 0.0,
        "sectionType": sectionType,
        # Ruled flattenings are isometries: every direction keeps its length. Free-form ones keep lengths
        # along their lines (the image columns, axis j).
        "alongPreservedOrientation": bool(sectionType == "ruled"
                                          or np.all(anglesFromLinesDeg <= ALONG_LINES_TOLERANCE_DEG)),
    }


def patientPointToFlattened(flattenedVolumeNode, point_RAS, toleranceMm: float = 1.0) -> dict:
    """Where a patient point is on the flattened image: (i, j), its position in the flattened volume's
    frame, and its distance off the surface; raises "not on this surface" beyond toleranceMm."""
    i, j, distanceMm = Mapping.pointToPixel(flattenedMapping(flattenedVolumeNode), point_RAS, toleranceMm)
    return {"i": i, "j": j, "distanceMm": distanceMm,
            "flattened_RAS": pixelsToFlattenedWorld(flattenedVolumeNode, [[i, j]])[0]}


def exportGridTransform(scene, flattenedVolumeNode, name: str | None = None):
    """A grid transform node that moves points from the flattened volume's frame to the patient.

    Put nodes drawn on the flattened image under it (or harden it on them) to see them in the patient.
    Pixels off the surface get no displacement. Where the surface folds, a patient point belongs to
    several pixels: the transform's inverse is then ambiguous, and the node says so in its attribute
    CurvedSections.InverseAmbiguous.
    """
    ijkToRas = mrml.ijkToRasMatrix(flattenedVolumeNode)
    spacing = np.linalg.norm(ijkToRas[:3, :3], axis=0)
    direction = ijkToRas[:3, :3] / spacing
    if isStraightenedVolume(flattenedVolumeNode):  # a displacement for every voxel of the stack
        mapping = mappingStack(flattenedVolumeNode)
        slices, rows, columns = mapping.shape[:3]
        voxels = np.stack(np.meshgrid(np.arange(columns), np.arange(rows), np.arange(slices)), axis=-1)
        positions = voxels.transpose(2, 0, 1, 3) @ ijkToRas[:3, :3].T + ijkToRas[:3, 3]
        field = np.ascontiguousarray(np.nan_to_num(mapping - positions, nan=0.0))
        origin = ijkToRas[:3, 3]
    else:
        mapping = flattenedMapping(flattenedVolumeNode)
        rows, columns = mapping.shape[:2]
        pixels = np.stack(np.meshgrid(np.arange(columns), np.arange(rows)), axis=-1).reshape(-1, 2)
        positions = pixelsToFlattenedWorld(flattenedVolumeNode, pixels).reshape(rows, columns, 3)
        displacement = np.nan_to_num(mapping - positions, nan=0.0)
        # Three identical slices (k = -1, 0, 1) so that points a little off the image plane move too.
        field = np.ascontiguousarray(np.repeat(displacement[np.newaxis], 3, axis=0))
        origin = ijkToRas[:3, 3] - direction[:, 2] * spacing[2]
        slices = 3
    image = vtk.vtkImageData()
    image.SetDimensions(columns, rows, slices)
    image.SetOrigin(origin)
    image.SetSpacing(spacing)
    vectors = numpy_support.numpy_to_vtk(field.reshape(-1, 3), deep=True, array_type=vtk.VTK_DOUBLE)
    image.GetPointData().SetScalars(vectors)
    gridTransform = slicer.vtkOrientedGridTransform()
    gridTransform.SetDisplacementGridData(image)
    directionMatrix = vtk.vtkMatrix4x4()
    for row in range(3):
        for column in range(3):
            directionMatrix.SetElement(row, column, direction[row, column])
    gridTransform.SetGridDirectionMatrix(directionMatrix)
    gridTransform.SetInterpolationModeToLinear()
    transformNode = mrml.addNode(scene, "vtkMRMLGridTransformNode",
                                 name or f"{mrml.nodeName(flattenedVolumeNode)} to patient")
    transformNode.SetAndObserveTransformToParent(gridTransform)
    folded = Mapping.foldedFraction(mapping) if mapping.ndim == 3 else CrossSections.foldedVoxelFraction(mapping)
    transformNode.SetAttribute("CurvedSections.InverseAmbiguous", "true" if folded > 0 else "false")
    return transformNode
