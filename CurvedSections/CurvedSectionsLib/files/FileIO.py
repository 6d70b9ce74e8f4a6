"""Files in and out: volumes through SimpleITK (LPS on disk, RAS in MRML), markups JSON, models.

Images on disk follow ITK: physical points in LPS. MRML works in RAS. The conversion is a flip of
the first two axes, applied once here and nowhere else.
"""

from __future__ import annotations

import contextlib
import gzip
import json
import logging
import math
import os
import re
import sys
import tempfile
import zlib

import numpy as np
import slicer
import SimpleITK as sitk
from vtkmodules import vtkCommonDataModel, vtkIOImage
from vtkmodules.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Curves import mergeCoincidentPoints, thinnedPoints
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray
from CurvedSectionsLib.mrml.VoxelTypes import VECTOR_COMPONENTS

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def _requireFile(path: str, what: str) -> None:
    if not os.path.exists(path):
        raise CurvedSectionsError(f"{what} file not found: {path}")
    if os.path.isdir(path):
        raise CurvedSectionsError(f"{what} file {path} is a folder")
    if not os.access(path, os.R_OK):
        raise CurvedSectionsError(f"{what} file is not readable: {path}")
    if os.path.getsize(path) == 0:
        raise CurvedSectionsError(f"{what} file {path} is empty")


class _NativeOutput:
    text = ""


@contextlib.contextmanager
def _capturedNativeStderr():
    """Collects what native libraries (ITK, MetaIO) print on the process's stderr meanwhile.

    Their messages then go into the caller's own error message or the log instead of stray lines.
    Where stderr has no file descriptor (some GUI applications) nothing is captured.
    """
    output = _NativeOutput()
    try:
        sys.stderr.flush()
        savedFd = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield output
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield output
        finally:
            os.dup2(savedFd, 2)
            os.close(savedFd)
            sink.seek(0)
            output.text = " ".join(sink.read().decode(errors="replace").split())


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


def _itkErrorDetail(error: RuntimeError) -> str:
    """The informative part of a SimpleITK exception (its last ITK or NRRD message, without addresses)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    if any("Unable to determine ImageIO reader" in line for line in lines):
        return "not in a volume format SimpleITK reads, or damaged"
    details = [line for line in lines[1:] if not line.startswith("Reason:")] or lines[-1:]
    detail = re.sub(r"^(ITK |itk::|sitk::)?ERROR:\s*(\w+\(0x[0-9a-fA-F]+\):\s*)?", "", details[-1])
    return re.sub(r"^\[nrrd\]\s*\w+:\s*", "", detail)


def _gzipUncompressedSize(path: str) -> int:
    """Bytes a gzip file decompresses to; raises CurvedSectionsError where the stream is cut short."""
    size = 0
    try:
        with gzip.open(path, "rb") as file:
            while chunk := file.read(1 << 22):
                size += len(chunk)
    except (EOFError, OSError, zlib.error) as error:
        raise CurvedSectionsError(f"volume file {path} is truncated or damaged: {error}") from None
    return size


def _checkNiftiIsComplete(path: str, reader: sitk.ImageFileReader) -> None:
    """ITK reads a NIfTI file that is cut short without a word (the missing voxels come out as 0)."""
    try:
        axes = range(1, int(reader.GetMetaData("dim[0]")) + 1)
        dimensions = [int(reader.GetMetaData(f"dim[{axis}]")) for axis in axes]
        expectedBytes = int(float(reader.GetMetaData("vox_offset"))) + math.prod(dimensions) * int(
            reader.GetMetaData("bitpix")) // 8
    except (RuntimeError, ValueError):
        return  # a header without these fields: ITK has checked what it could
    if path.lower().endswith(".gz"):
        with open(path, "rb") as file:
            file.seek(-4, os.SEEK_END)
            sizeModulo = int.from_bytes(file.read(4), "little")  # gzip's trailer: the size modulo 2**32
        actualBytes = expectedBytes if sizeModulo == expectedBytes % 2 ** 32 else _gzipUncompressedSize(path)
    else:
        actualBytes = os.path.getsize(path)
    if actualBytes < expectedBytes:
        raise CurvedSectionsError(f"volume file {path} is truncated: it holds {actualBytes:,} bytes of the "
                                  f"{expectedBytes:,} its header announces")




def checkScalar3dImage(what: str, dimension: int, components: int, labelmap: bool = False) -> None:
    """Refuses images that are not 3D with one value per voxel (or 3 or 4: RGB, RGBA), naming what was read."""
    if dimension != 3:
        raise CurvedSectionsError(f"{what} has {dimension} dimensions; a 3D volume is needed")
    if components != 1 and (labelmap or components not in VECTOR_COMPONENTS):
        raise CurvedSectionsError(f"{what} has {components} components per pixel; "
                                  + ("a label map has one" if labelmap else
                                     "scalar volumes and 3- or 4-component (RGB, RGBA) vector volumes are supported"))


# Coordinates read from files beyond this (1 km) are refused: no image is that large, and products and
# differences of such numbers overflow (and messages would show 300-digit numbers).
MAX_COORDINATE_MM = 1e6


def mmText(value: float) -> str:
    """A length for messages: whole millimetres, or 3 significant digits for huge ones (never -0, never 300 digits)."""
    if not (math.isfinite(value) and abs(value) < 1e6):
        return f"{value:.3g}"
    text = f"{value:.0f}"
    return "0" if text == "-0" else text


def checkVolumeGeometry(what: str, origin, spacing, direction, size) -> None:
    """Refuses a volume whose header gives a geometry no image has: non-finite or non-positive spacing, a direction
    matrix whose axes are not independent (ITK says only "Bad direction"), corners beyond MAX_COORDINATE_MM."""
    origin, spacing = np.array(origin, dtype=float), np.array(spacing, dtype=float)
    direction = np.array(direction, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(spacing)) or np.any(spacing <= 0):
        raise CurvedSectionsError(f"{what} has voxel spacing {' x '.join(f'{value:.6g}' for value in spacing)} mm; "
                                  "spacings must be finite and above 0")
    if not np.all(np.isfinite(direction)) or abs(np.linalg.det(direction)) < 1e-6:
        rows = "; ".join(" ".join(f"{value:.6g}" for value in row) for row in direction)
        raise CurvedSectionsError(f"{what} has a degenerate direction matrix ({rows}): its axes are not independent "
                                  "(its header's space directions are wrong)")
    corners = np.array([[i, j, k] for i in (0, size[0] - 1) for j in (0, size[1] - 1) for k in (0, size[2] - 1)])
    with np.errstate(over="ignore", invalid="ignore"):
        points = origin + (corners * spacing) @ direction.T
    if not np.all(np.isfinite(points)) or np.abs(points).max() > MAX_COORDINATE_MM:
        raise CurvedSectionsError(f"{what} lies beyond {MAX_COORDINATE_MM:,.0f} mm from the origin (origin "
                                  f"{', '.join(mmText(value) for value in origin)} mm, spacing "
                                  f"{' x '.join(f'{value:.3g}' for value in spacing)} mm): is its header in millimetres?")


def readVolume(scene, path: str, name: str | None = None, labelmap: bool = False):
    """Reads any file SimpleITK reads into a new scalar (or label map) volume node."""
    _requireFile(path, "volume")
    reader = sitk.ImageFileReader()
    reader.SetFileName(path)
    failure = image = None
    with _capturedNativeStderr() as nativeOutput:
        try:
            reader.ReadImageInformation()
            checkScalar3dImage(f"volume {path}", reader.GetDimension(), reader.GetNumberOfComponents(), labelmap)
            checkVolumeGeometry(f"volume {path}", reader.GetOrigin(), reader.GetSpacing(), reader.GetDirection(),
                                reader.GetSize())
            if path.lower().endswith((".nii", ".nii.gz")):
                _checkNiftiIsComplete(path, reader)
            image = reader.Execute()
        except RuntimeError as error:
            failure = error
    if failure is not None:
        native = f" ({nativeOutput.text})" if nativeOutput.text else ""
        raise CurvedSectionsError(f"cannot read volume {path}: {_itkErrorDetail(failure)}{native}") from None
    if nativeOutput.text:
        logging.warning("reading volume %s: %s", path, nativeOutput.text)
    array = sitk.GetArrayViewFromImage(image)
    name = name or os.path.basename(path).split(".")[0]
    return addVolumeFromArray(scene, array, ijkToRasFromItk(image), name, labelmap)


def writeImage(path: str, array_KJI: np.ndarray, ijkToRas: np.ndarray, isVector: bool = False) -> None:
    """Writes an image in LPS, as ITK does (NRRD, NIfTI, ... chosen by the extension)."""
    sitk.WriteImage(itkImageFromArray(array_KJI, ijkToRas, isVector), path, useCompression=True)


# --- Curves --------------------------------------------------------------------------------

_CURVE_TYPES = {"Curve": "vtkMRMLMarkupsCurveNode", "ClosedCurve": "vtkMRMLMarkupsClosedCurveNode"}
_COORDINATE_SYSTEMS = ("LPS", "RAS")
_POSITIONLESS_STATUSES = ("undefined", "missing")  # control points placed later: their position is not used


def _isNumber(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _checkCurveItem(item: dict, path: str) -> None:
    """Checks the markups item that is read. Slicer's reader takes a wrong schema silently: a missing or
    short position becomes (0, 0, 0), an unknown coordinate system RAS, other units millimetres."""
    where = f"curve file {path}"
    system = item.get("coordinateSystem", "LPS")
    if system not in _COORDINATE_SYSTEMS:
        raise CurvedSectionsError(f"{where}: coordinateSystem is {system!r}; expected LPS or RAS")
    units = item.get("coordinateUnits", "mm")
    if units != "mm" and not (isinstance(units, list) and units and all(unit == "mm" for unit in units)):
        raise CurvedSectionsError(f"{where}: coordinateUnits is {units!r}; only mm is supported")
    controlPoints = item.get("controlPoints")
    if not isinstance(controlPoints, list):
        raise CurvedSectionsError(f"{where}: the curve has no controlPoints list")
    for number, point in enumerate(controlPoints, start=1):
        if not isinstance(point, dict):
            raise CurvedSectionsError(f"{where}: control point {number} is not an object")
        if point.get("positionStatus", "defined") in _POSITIONLESS_STATUSES:
            continue
        position = point.get("position")
        if not isinstance(position, list) or len(position) != 3 or not all(map(_isNumber, position)):
            raise CurvedSectionsError(f"{where}: control point {number} has position {json.dumps(position)}; "
                                      "expected 3 numbers")
        if not all(math.isfinite(value) for value in position):
            raise CurvedSectionsError(f"{where}: control point {number} has non-finite coordinates "
                                      f"{json.dumps(position)}")
        if max(abs(value) for value in position) > MAX_COORDINATE_MM:
            raise CurvedSectionsError(f"{where}: control point {number} at ({', '.join(map(mmText, position))}) lies "
                                      f"beyond {MAX_COORDINATE_MM:,.0f} mm from the origin: are its coordinates in "
                                      "millimetres?")


# Control points a curve read from a file keeps at most: more are thinned (thinnedPoints), with a warning.
MAX_CURVE_CONTROL_POINTS = 2000


def curveControlPoints(points: np.ndarray, what: str) -> np.ndarray:
    """The control points a curve read from a file gets: consecutive repeats of a point merged and dense point
    lists thinned to MAX_CURVE_CONTROL_POINTS (mergeCoincidentPoints, thinnedPoints), each with a warning."""
    given = len(points)
    points, merged = mergeCoincidentPoints(points)
    if given >= 2 and len(points) < 2:
        raise CurvedSectionsError(f"{what}: all points coincide (its {given} control points are one position), "
                                  "the curve has zero length")
    if merged:
        logging.warning("%s repeats %d control point%s in a row; the repeats are merged (a curve through a point "
                        "given twice doubles back on itself)", what, merged, "s" if merged != 1 else "")
    count = len(points)
    points, spacingMm, deviationMm = thinnedPoints(points, MAX_CURVE_CONTROL_POINTS)
    if len(points) < count:
        logging.warning("%s has %d control points; the curve is resampled to %d points %.3g mm apart (it moves by "
                        "at most %.2g mm)", what, count, len(points), spacingMm, deviationMm)
    return points


def _readJson(path: str, what: str):
    """A JSON file's content (a byte-order mark is allowed, as in CSV files)."""
    try:
        with open(path, encoding="utf-8-sig") as file:
            return json.load(file)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CurvedSectionsError(f"{path} is not a {what}: {error}") from None


def _hasByteOrderMark(path: str) -> bool:
    with open(path, "rb") as file:
        return file.read(3) == b"\xef\xbb\xbf"


def _definedPositions(item: dict) -> np.ndarray:
    positions = [point["position"] for point in item["controlPoints"]
                 if point.get("positionStatus", "defined") not in _POSITIONLESS_STATUSES]
    return np.array(positions, dtype=float).reshape(-1, 3)


def readCurve(scene, path: str):
    """Reads the first curve of a Slicer markups JSON file, honouring its coordinateSystem.

    Through Slicer's reader, unless the points need curveControlPoints's changes (repeats, too many) or the file
    starts with a byte-order mark: then the curve is made from the points read here.
    """
    _requireFile(path, "curve")
    try:
        content = _readJson(path, "markups JSON file")
    except CurvedSectionsError as error:
        raise CurvedSectionsError(f"curve file {error}") from None
    markups = content.get("markups") if isinstance(content, dict) else None
    if not isinstance(markups, list) or not markups:
        raise CurvedSectionsError(f"curve file {path} holds no markups")
    types = [item.get("type") for item in markups if isinstance(item, dict)]
    if not any(markupsType in _CURVE_TYPES for markupsType in types):
        raise CurvedSectionsError(f"curve file {path} holds no curve (markups types: {', '.join(map(str, types))})")
    if not isinstance(markups[0], dict) or markups[0].get("type") not in _CURVE_TYPES:
        raise CurvedSectionsError(f"curve file {path}: the first markups item is not a curve")
    _checkCurveItem(markups[0], path)
    if len(markups) > 1:
        logging.warning("curve file %s holds %d markups (%s); only the first, a %s, is read", path, len(markups),
                        ", ".join(map(str, types)), markups[0]["type"])
    positions = _definedPositions(markups[0])
    if (_hasByteOrderMark(path) or len(positions) > MAX_CURVE_CONTROL_POINTS
            or mergeCoincidentPoints(positions)[1]):
        if markups[0].get("coordinateSystem", "LPS") == "LPS":
            positions = positions * np.array([-1.0, -1.0, 1.0])
        name = markups[0].get("name") or os.path.basename(path).split(".")[0] or "curve"
        return addCurve(scene, curveControlPoints(positions, f"curve file {path}"), str(name),
                        _CURVE_TYPES[markups[0]["type"]])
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


def previewPixels(image_JI: np.ndarray, window: float, level: float) -> np.ndarray:
    """The 8-bit grey picture (rows, columns) of a flattened image through its window and level; the image's own
    colours (rows, columns, 3) for one of an RGB volume (uint8), as Slicer shows it."""
    image = np.asarray(image_JI)
    if image.ndim == 3 and image.dtype == np.uint8:
        return image[..., :3]
    low = level - window / 2.0
    grey = np.clip((np.asarray(image_JI, dtype=float) - low) / max(window, 1e-12) * 255.0, 0, 255)
    grey[np.isnan(grey)] = 0.0  # pixels sampling NaN voxels: black (±inf ones are clipped)
    return np.rint(grey).astype(np.uint8)


def writePreviewPng(path: str, image_JI: np.ndarray, window: float, level: float) -> None:
    """previewPixels of a flattened image as a PNG; row j = 0 at the bottom, as in the slice view."""
    writePng(path, previewPixels(image_JI, window, level))


def writePng(path: str, pixels_JI: np.ndarray) -> None:
    """A uint8 picture (rows, columns) grey or (rows, columns, 3) RGB; row j = 0 at the bottom, as in the
    slice view."""
    pixels = np.ascontiguousarray(pixels_JI, dtype=np.uint8)
    vtkImage = vtkCommonDataModel.vtkImageData()
    vtkImage.SetDimensions(pixels.shape[1], pixels.shape[0], 1)
    components = pixels.shape[2] if pixels.ndim == 3 else 1
    vtkImage.GetPointData().SetScalars(numpy_support.numpy_to_vtk(pixels.reshape(-1, components), deep=True))
    writer = vtkIOImage.vtkPNGWriter()
    writer.SetFileName(path)
    writer.SetInputData(vtkImage)
    writer.Write()
    if writer.GetErrorCode():
        raise CurvedSectionsError(f"cannot write picture {path}")
