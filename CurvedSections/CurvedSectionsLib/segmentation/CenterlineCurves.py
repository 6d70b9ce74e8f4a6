"""Centerlines as Slicer markups curves: control points along the centerline, the inscribed radius at each as
the curve's "Radius" measurement (as SlicerVMTK's Extract Centerline names it), and curves from segmentation
files for the section commands.

The control points are evenly spaced along the centerline, at most pointSpacingMm apart, from its start to its
end. By default the spacing is the largest of DEFAULT_SPACINGS_MM for which the curve Slicer interpolates through
them (its default spline, evaluated by a real curve node) stays within SPLINE_TOLERANCE_MM of the centerline.
"""

from __future__ import annotations

import logging
import os
import tempfile

import numpy as np
import slicer
from vtkmodules import vtkCommonCore, vtkCommonDataModel
from scipy import spatial

from CurvedSectionsLib import Request
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, resampleByArcLengthMm
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.segmentation import Masks
from CurvedSectionsLib.segmentation.Centerline import CenterlineBranch, computeCenterline

RADIUS_MEASUREMENT = "Radius"
DEFAULT_SPACINGS_MM = (10.0, 8.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.5, 1.0, 0.5)
SPLINE_TOLERANCE_MM = 0.4  # within the 0.5 mm the README promises
SEGMENTATION_SOURCE_ATTRIBUTE = "CurvedSections.CurveFromSegmentation"  # on the curve node: FILE[:LABEL]


def controlPointsAlong(branch: CenterlineBranch, pointSpacingMm: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3) RAS, radii (n,)) evenly spaced along the centerline, at most pointSpacingMm apart, ends kept."""
    if not pointSpacingMm > 0:
        raise CurvedSectionsError(f"the point spacing must be > 0 mm, got {pointSpacingMm}")
    lengths = cumulativeArcLengthMm(branch.points_RAS)
    intervals = max(int(np.ceil(lengths[-1] / pointSpacingMm - 1e-9)), 1)
    samples = np.linspace(0.0, lengths[-1], intervals + 1)
    points = np.column_stack([np.interp(samples, lengths, branch.points_RAS[:, axis]) for axis in range(3)])
    return points, np.interp(samples, lengths, branch.radiiMm)


def splineDeviationMm(curveNode, branch: CenterlineBranch) -> float:
    """The largest distance between the curve Slicer interpolates and the centerline, both ways."""
    dense = resampleByArcLengthMm(branch.points_RAS, 0.05)[0]
    dense = np.vstack([dense, branch.points_RAS[-1:]])
    spline = mrml.curvePoints_World(curveNode)
    splineDense = resampleByArcLengthMm(spline, 0.05)[0]
    return max(float(spatial.cKDTree(dense).query(splineDense)[0].max()),
               float(spatial.cKDTree(splineDense).query(dense)[0].max()))


def _setControlPoints(curveNode, points_RAS: np.ndarray) -> None:
    wasModifying = curveNode.StartModify()
    curveNode.RemoveAllControlPoints()
    for point in points_RAS:
        curveNode.AddControlPoint(vtkCommonDataModel.vtkVector3d(*point))
    curveNode.EndModify(wasModifying)


def _setRadiusMeasurement(curveNode, radiiMm: np.ndarray) -> None:
    measurement = curveNode.GetMeasurement(RADIUS_MEASUREMENT)
    if measurement is None:
        measurement = slicer.vtkMRMLStaticMeasurement()
        measurement.SetName(RADIUS_MEASUREMENT)
        measurement.SetUnits("mm")
        measurement.SetPrintFormat("%5.2f %s")
        measurement.SetDescription("inscribed radius of the segmentation at each control point")
        curveNode.AddMeasurement(measurement)
        measurement = curveNode.GetMeasurement(RADIUS_MEASUREMENT)
    values = vtkCommonCore.vtkDoubleArray()
    values.SetName(RADIUS_MEASUREMENT)
    for radius in radiiMm:
        values.InsertNextValue(float(radius))
    measurement.SetControlPointValues(values)
    measurement.SetEnabled(True)


def addCenterlineCurve(scene, branch: CenterlineBranch, name: str = "centerline",
                       pointSpacingMm: float | None = None):
    """A new markups curve node along the centerline, with its Radius measurement; returns (node, spacing used)."""
    curveNode = mrml.addCurve(scene, np.empty((0, 3)), name)
    spacings = (pointSpacingMm,) if pointSpacingMm is not None else DEFAULT_SPACINGS_MM
    for spacing in spacings:
        points, radii = controlPointsAlong(branch, spacing)
        _setControlPoints(curveNode, points)
        if pointSpacingMm is not None or splineDeviationMm(curveNode, branch) <= SPLINE_TOLERANCE_MM:
            break
    _setRadiusMeasurement(curveNode, radii)
    logging.info("%s: %d control points every %.2f mm (at most %g)", name, len(points),
                 cumulativeArcLengthMm(points)[-1] / max(len(points) - 1, 1), spacing)
    return curveNode, spacing


# --- Curves from segmentation files (the section commands) ------------------------------------------

def parsePoint(text: str | None, option: str, coordinateSystem: str = "LPS"):
    """An X,Y,Z option value as an RAS point (the value in coordinateSystem), or None."""
    if text is None:
        return None
    point = np.array(Request.parseTriple(text, option))
    return point * Masks.LPS_TO_RAS if coordinateSystem == "LPS" else point


def centerlineOfSegmentation(path: str, label=None, start_RAS=None, end_RAS=None, branches: bool = False):
    """(LabelMask, CenterlineResult) of one label of a segmentation file."""
    mask = Masks.readLabelMask(path, label)
    result = computeCenterline(mask.array_KJI, mask.ijkToRas, start_RAS, end_RAS, branches=branches,
                               name=mask.description)
    return mask, result


def curveFromSegmentation(scene, spec: str, volumeNode=None):
    """A curve node along the centerline of FILE[:LABEL] (endpoints: the ends of the mask's longest path; the
    default point spacing). The mask must overlap volumeNode where one is given (another grid is fine)."""
    path, label = Masks.parseSegmentationSpec(spec)
    mask = Masks.readLabelMask(path, label)
    if volumeNode is not None and volumeNode.GetImageData() is not None:
        Masks.checkMaskOverlapsVolume(mask, mrml.ijkToRasMatrix(volumeNode), volumeNode.GetImageData().GetDimensions(),
                                      mrml.nodeName(volumeNode))
    result = computeCenterline(mask.array_KJI, mask.ijkToRas, name=mask.description)
    name = (mask.segment.name or os.path.basename(path).split(".")[0] or "segmentation") + "-centerline"
    curveNode, _ = addCenterlineCurve(scene, result.main, name)
    curveNode.SetAttribute(SEGMENTATION_SOURCE_ATTRIBUTE, spec)
    return curveNode, result


def writeCenterlineCurve(path: str, curveNode, overwrite: bool = False) -> None:
    """Writes the curve (LPS) through a temporary file in the same folder: never half a file, never silently over
    an existing one."""
    if os.path.exists(path) and not overwrite:
        raise CurvedSectionsError(f"{path} already exists; use --overwrite to replace it")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CurvedSectionsError(f"cannot write {path}: the folder {folder} does not exist")
    descriptor, temporaryPath = tempfile.mkstemp(prefix=".curved-sections-", suffix=".mrk.json", dir=folder)
    os.close(descriptor)
    try:
        FileIO.writeCurve(temporaryPath, curveNode, "LPS")
        os.replace(temporaryPath, path)
    finally:
        if os.path.exists(temporaryPath):
            os.remove(temporaryPath)
