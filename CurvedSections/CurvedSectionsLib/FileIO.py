"""Files in and out: volumes through SimpleITK (LPS on disk, RAS in MRML), markups JSON, models.

Images on disk follow ITK: physical points in LPS. MRML works in RAS. The conversion is a flip of
the first two axes, applied once here and nowhere else.
"""

from __future__ import annotations

import json
import os

import numpy as np
import slicer
import SimpleITK as sitk
import vtk
from vtk.util import numpy_support

from .Errors import CurvedSectionsError
from .MrmlAdapters import addVolumeFromArray

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def _requireFile(path: str, what: str) -> None:
    if not os.path.exists(path):
        raise CurvedSectionsError(f"{what} file not found: {path}")
    if not os.access(path, os.R_OK):
        raise CurvedSectionsError(f"{what} file is not readable: {path}")


# --- Volumes -------------------------------------------------------------------------------

def ijkToRasFromItk(image: sitk.Image) -> np.ndarray:
    direction_LPS = np.array(image.GetDirection(), dtype=float).reshape(3, 3)
    spacing = np.array(image.GetSpacing(), dtype=float)
    matrix = np.eye(4)
    matrix[:3, :3] = LPS_TO_RAS @ direction_LPS @ np.diag(spacing)
    matrix[:3, 3] = LPS_TO_RAS @ np.array(image.GetOrigin(), dtype=float)
    return matrix


def itkImageFromArray(array_KJI: np.ndarray, ijkToRas: np.ndarray, isVector: bool = False) -> sitk.Image:
    """A SimpleITK image (LPS geometry) from a [k, j, i(, component)] array and its IJK-to-RAS matrix."""
    image = sitk.GetImageFromArray(array_KJI, isVector=isVector)
    axes = ijkToRas[:3, :3]
    spacing = np.linalg.norm(axes, axis=0)
    image.SetSpacing(spacing.tolist())
    image.SetDirection((LPS_TO_RAS @ axes / spacing).reshape(-1).tolist())
    image.SetOrigin((LPS_TO_RAS @ ijkToRas[:3, 3]).tolist())
    return image


def readVolume(scene, path: str, name: str | None = None, labelmap: bool = False):
    """Reads any file SimpleITK reads into a new scalar (or label map) volume node."""
    _requireFile(path, "volume")
    try:
        image = sitk.ReadImage(path)
    except RuntimeError as error:
        raise CurvedSectionsError(f"cannot read volume {path}: {str(error).strip().splitlines()[-1]}") from None
    if image.GetDimension() != 3:
        raise CurvedSectionsError(f"volume {path} has {image.GetDimension()} dimensions; a 3D volume is needed")
    if image.GetNumberOfComponentsPerPixel() != 1:
        raise CurvedSectionsError(f"volume {path} has {image.GetNumberOfComponentsPerPixel()} components per "
                                  "pixel; only scalar volumes are supported yet")
    array = sitk.GetArrayViewFromImage(image)
    name = name or os.path.basename(path).split(".")[0]
    return addVolumeFromArray(scene, array, ijkToRasFromItk(image), name, labelmap)


def writeImage(path: str, array_KJI: np.ndarray, ijkToRas: np.ndarray, isVector: bool = False) -> None:
    """Writes an image in LPS, as ITK does (NRRD, NIfTI, ... chosen by the extension)."""
    sitk.WriteImage(itkImageFromArray(array_KJI, ijkToRas, isVector), path, useCompression=True)


# --- Curves --------------------------------------------------------------------------------

_CURVE_TYPES = {"Curve": "vtkMRMLMarkupsCurveNode", "ClosedCurve": "vtkMRMLMarkupsClosedCurveNode"}


def readCurve(scene, path: str):
    """Reads the first curve of a Slicer markups JSON file, honouring its coordinateSystem."""
    _requireFile(path, "curve")
    try:
        with open(path, encoding="utf-8") as file:
            content = json.load(file)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CurvedSectionsError(f"curve file {path} is not a markups JSON file: {error}") from None
    markups = content.get("markups") if isinstance(content, dict) else None
    if not isinstance(markups, list) or not markups:
        raise CurvedSectionsError(f"curve file {path} holds no markups")
    types = [item.get("type") for item in markups if isinstance(item, dict)]
    if not any(markupsType in _CURVE_TYPES for markupsType in types):
        raise CurvedSectionsError(f"curve file {path} holds no curve (markups types: {', '.join(map(str, types))})")
    storageNode = slicer.vtkMRMLMarkupsJsonStorageNode()
    scene.AddNode(storageNode)
    curveNode = storageNode.AddNewMarkupsNodeFromFile(path)
    if curveNode is None or not curveNode.IsA("vtkMRMLMarkupsCurveNode"):
        if curveNode is not None:
            scene.RemoveNode(curveNode)
        scene.RemoveNode(storageNode)
        raise CurvedSectionsError(f"curve file {path}: the first markups item is not a curve")
    return curveNode


def writeCurve(path: str, curveNode, coordinateSystem: str = "LPS") -> None:
    storageNode = slicer.vtkMRMLMarkupsJsonStorageNode()
    curveNode.GetScene().AddNode(storageNode)
    storageNode.SetCoordinateSystem(getattr(slicer.vtkMRMLStorageNode, f"CoordinateSystem{coordinateSystem}"))
    storageNode.SetFileName(path)
    if not storageNode.WriteData(curveNode):
        raise CurvedSectionsError(f"cannot write curve file {path}")
    curveNode.GetScene().RemoveNode(storageNode)


# --- Models and pictures -------------------------------------------------------------------

def writeModel(path: str, modelNode) -> None:
    """Writes a model in LPS (Slicer's default for files), with its point scalars."""
    storageNode = slicer.vtkMRMLModelStorageNode()
    modelNode.GetScene().AddNode(storageNode)
    storageNode.SetCoordinateSystem(slicer.vtkMRMLStorageNode.CoordinateSystemLPS)
    storageNode.SetFileName(path)
    ok = storageNode.WriteData(modelNode)
    modelNode.GetScene().RemoveNode(storageNode)
    if not ok:
        raise CurvedSectionsError(f"cannot write model file {path}")


def writePreviewPng(path: str, image_JI: np.ndarray, window: float, level: float) -> None:
    """An 8-bit grey picture of a flattened image; row j = 0 at the bottom, as in the slice view."""
    low = level - window / 2.0
    grey = np.clip((np.asarray(image_JI, dtype=float) - low) / max(window, 1e-12) * 255.0, 0, 255)
    grey = np.ascontiguousarray(np.rint(grey).astype(np.uint8))
    vtkImage = vtk.vtkImageData()
    vtkImage.SetDimensions(grey.shape[1], grey.shape[0], 1)
    vtkImage.GetPointData().SetScalars(numpy_support.numpy_to_vtk(grey.reshape(-1), deep=True))
    writer = vtk.vtkPNGWriter()
    writer.SetFileName(path)
    writer.SetInputData(vtkImage)
    writer.Write()
    if writer.GetErrorCode():
        raise CurvedSectionsError(f"cannot write picture {path}")
