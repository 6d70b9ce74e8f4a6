"""Every kind of input the command line takes, and the checks that the inputs agree with each other.

Volumes: any file SimpleITK reads (through FileIO.readVolume), a DICOM series folder (SimpleITK's
ImageSeriesReader; the largest series, or the one named by its Series Instance UID), and gzip-compressed
files of formats that are not compressed by themselves (``.nrrd.gz``, ``.mha.gz``; NRRD's own gzip
encoding and ``.nii.gz`` are read directly).

Curves: Slicer markups JSON (``.mrk.json``, through FileIO.readCurve), Slicer's legacy fiducial CSV
(``.fcsv``, whose ``# CoordinateSystem`` header comment says LPS or RAS; RAS where it says nothing, as
Slicer wrote them before version 4.11) and plain CSV point lists (``.csv``, ``.txt``: x, y, z rows, an
optional header line). Points of CSV and .fcsv files become the control points of a new curve node.

Coordinate systems: a file that states its own and a ``coordinateSystem`` asked for that differs
contradict each other, and are refused; a file that states none takes the one asked for (CSV: LPS by
default, like every other file of the project).
"""

from __future__ import annotations

import csv
import gzip
import json
import logging
import math
import os
import re
import shutil
import tempfile
import zlib

import numpy as np
import SimpleITK as sitk

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.Errors import CurvedSectionsError

COORDINATE_SYSTEMS = ("LPS", "RAS")
CURVE_FORMATS = (".mrk.json", ".json", ".fcsv", ".csv", ".txt")
DICOM_SERIES_ATTRIBUTE = "CurvedSections.DicomSeriesInstanceUID"

_LPS_TO_RAS = np.array([-1.0, -1.0, 1.0])


# --- Volumes -------------------------------------------------------------------------------

def readVolume(scene, path: str, labelmap: bool = False, seriesUid: str | None = None):
    """A volume node from a file or a DICOM series folder (see the module's description)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return readDicomSeries(scene, path, labelmap=labelmap, seriesUid=seriesUid)
    if seriesUid:
        raise CurvedSectionsError(f"a series UID ({seriesUid}) is only for DICOM folders; volume {path} is not a folder")
    lower = path.lower()
    if lower.endswith(".gz") and not lower.endswith(".nii.gz") and os.path.isfile(path):
        return _readGzipCompressedVolume(scene, path, labelmap)
    return FileIO.readVolume(scene, path, labelmap=labelmap)


def _readGzipCompressedVolume(scene, path: str, labelmap: bool):
    """A whole-file gzip of a volume file (e.g. .nrrd.gz), which ITK does not read by itself."""
    FileIO._requireFile(path, "volume")
    innerName = os.path.basename(path)[:-len(".gz")]
    with tempfile.TemporaryDirectory(prefix="curved-sections-") as folder:
        innerPath = os.path.join(folder, innerName)
        try:
            with gzip.open(path, "rb") as source, open(innerPath, "wb") as target:
                shutil.copyfileobj(source, target, 1 << 22)
        except (EOFError, OSError, zlib.error) as error:
            raise CurvedSectionsError(f"volume file {path} is not a complete gzip file: {error}") from None
        try:
            return FileIO.readVolume(scene, innerPath, name=innerName.split(".")[0], labelmap=labelmap)
        except CurvedSectionsError as error:
            raise CurvedSectionsError(str(error).replace(innerPath, path)) from None


def dicomSeries(folder: str) -> list[tuple[str, tuple[str, ...]]]:
    """(Series Instance UID, file names sorted along the slices) of every DICOM series in folder."""
    with FileIO._capturedNativeStderr():
        uids = sitk.ImageSeriesReader.GetGDCMSeriesIDs(folder)
        return [(uid, tuple(sitk.ImageSeriesReader.GetGDCMSeriesFileNames(folder, uid))) for uid in uids]


def readDicomSeries(scene, folder: str, labelmap: bool = False, seriesUid: str | None = None):
    """The largest DICOM series in folder (or the one with Series Instance UID seriesUid) as a volume node.

    The node gets the attribute CurvedSections.DicomSeriesInstanceUID. Sub-folders are not searched.
    """
    if not os.access(folder, os.R_OK | os.X_OK):
        raise CurvedSectionsError(f"volume folder is not readable: {folder}")
    series = dicomSeries(folder)
    if not series:
        raise CurvedSectionsError(f"volume folder {folder} holds no DICOM series (a folder is read as a DICOM series)")
    if seriesUid:
        chosen = [item for item in series if item[0] == seriesUid]
        if not chosen:
            available = ", ".join(f"{uid} ({len(files)} files)" for uid, files in series)
            raise CurvedSectionsError(f"volume folder {folder} holds no DICOM series {seriesUid}; it holds {available}")
        uid, fileNames = chosen[0]
    else:
        uid, fileNames = max(series, key=lambda item: len(item[1]))  # the first of the largest
        if len(series) > 1:
            others = ", ".join(f"{otherUid} ({len(files)} files)" for otherUid, files in series if otherUid != uid)
            logging.warning("DICOM folder %s holds %d series; reading the largest, %s (%d files), not %s (choose "
                            "one with --series-uid)", folder, len(series), uid, len(fileNames), others)
    reader = sitk.ImageSeriesReader()
    reader.SetFileNames(list(fileNames))
    reader.MetaDataDictionaryArrayUpdateOn()  # each slice's position, for _checkSliceSpacing
    failure = image = None
    with FileIO._capturedNativeStderr() as nativeOutput:
        try:
            image = reader.Execute()
        except RuntimeError as error:
            failure = error
    if failure is not None:
        raise CurvedSectionsError(f"cannot read DICOM series {uid} in {folder}: "
                                  f"{FileIO._itkErrorDetail(failure)}") from None
    _checkSliceSpacing(reader, fileNames, f"DICOM series {uid} in {folder}")
    if nativeOutput.text:
        logging.warning("reading DICOM series %s in %s: %s", uid, folder, nativeOutput.text)
    FileIO.checkScalar3dImage(f"DICOM series {uid} in {folder}", image.GetDimension(),
                              image.GetNumberOfComponentsPerPixel(), labelmap)
    FileIO.checkVolumeGeometry(f"DICOM series {uid} in {folder}", image.GetOrigin(), image.GetSpacing(),
                               image.GetDirection(), image.GetSize())
    name = os.path.basename(os.path.normpath(folder)) or "dicom"
    volumeNode = mrml.addVolumeFromArray(scene, sitk.GetArrayViewFromImage(image), FileIO.ijkToRasFromItk(image),
                                         name, labelmap)
    volumeNode.SetAttribute(DICOM_SERIES_ATTRIBUTE, uid)
    return volumeNode


# Slices of a series further apart than the others by this fraction (and 0.01 mm) are a gap: ITK would average the
# spacing, and every position past the gap would be wrong.
SLICE_GAP_TOLERANCE = 0.1


def _checkSliceSpacing(reader: sitk.ImageSeriesReader, fileNames, what: str) -> None:
    """Refuses a series whose slices are not equally spaced (missing slices), naming the gap."""
    try:
        positions = np.array([[float(value) for value in reader.GetMetaData(index, "0020|0032").split("\\")]
                              for index in range(len(fileNames))])
        orientation = [float(value) for value in reader.GetMetaData(0, "0020|0037").split("\\")]
    except (RuntimeError, ValueError, IndexError):
        return  # no positions (not every series has them): ITK has placed the slices as it could
    if len(positions) < 3 or positions.shape[1] != 3 or len(orientation) != 6:
        return
    normal = np.cross(orientation[:3], orientation[3:])
    distances = positions @ normal
    gaps = np.abs(np.diff(distances))
    typical = float(np.median(gaps))
    worst = int(np.argmax(np.abs(gaps - typical)))
    if abs(gaps[worst] - typical) > SLICE_GAP_TOLERANCE * typical + 0.01:
        missing = f"; about {round(gaps[worst] / typical) - 1} slices are missing" if gaps[worst] > typical > 0 else ""
        raise CurvedSectionsError(
            f"{what} is not equally spaced: slices {worst + 1} and {worst + 2} ({os.path.basename(fileNames[worst])}, "
            f"{os.path.basename(fileNames[worst + 1])}) are {gaps[worst]:.3g} mm apart, the others {typical:.3g} mm"
            f"{missing}; its geometry would be wrong")


# --- Curves --------------------------------------------------------------------------------

def _checkCoordinateSystem(coordinateSystem: str | None) -> None:
    if coordinateSystem is not None and coordinateSystem not in COORDINATE_SYSTEMS:
        raise CurvedSectionsError(f"curve coordinates must be LPS or RAS, got {coordinateSystem!r}")


def _contradiction(path: str, stated: str, asked: str) -> CurvedSectionsError:
    return CurvedSectionsError(f"curve file {path} states coordinate system {stated}, but {asked} is asked for "
                               "(--curve-coordinates); leave the option out for files that state their own")


def readCurve(scene, path: str, coordinateSystem: str | None = None):
    """A curve node from a markups JSON, .fcsv or CSV file.

    coordinateSystem (LPS or RAS) is what the caller was told the coordinates are in, None if nothing was
    said: files that state their own must agree with it.
    """
    path = os.fspath(path)
    _checkCoordinateSystem(coordinateSystem)
    lower = path.lower()
    if lower.endswith(".json"):
        return _readMarkupsCurve(scene, path, coordinateSystem)
    if lower.endswith(".fcsv"):
        points, system = readFcsvPoints(path, coordinateSystem)
    elif lower.endswith((".csv", ".txt")):
        points, system = readCsvPoints(path, coordinateSystem)
    else:
        FileIO._requireFile(path, "curve")
        raise CurvedSectionsError(f"curve file {path} is in an unsupported format; expected a markups JSON "
                                  "(.mrk.json), a Slicer fiducial CSV (.fcsv) or a CSV of x,y,z rows (.csv)")
    points_RAS = points * _LPS_TO_RAS if system == "LPS" else points
    name = os.path.basename(path).split(".")[0] or "curve"
    return mrml.addCurve(scene, FileIO.curveControlPoints(points_RAS, f"curve file {path}"), name)


def _readMarkupsCurve(scene, path: str, coordinateSystem: str | None):
    curveNode = FileIO.readCurve(scene, path)  # checks the file and reads it as its coordinateSystem says
    if coordinateSystem is None:
        return curveNode
    with open(path, encoding="utf-8-sig") as file:
        stated = json.load(file)["markups"][0].get("coordinateSystem")
    if stated is not None and stated != coordinateSystem:
        scene.RemoveNode(curveNode.GetStorageNode())
        scene.RemoveNode(curveNode)
        raise _contradiction(path, stated, coordinateSystem)
    if stated is None and coordinateSystem == "RAS":  # Slicer read it as LPS, its default
        for index in range(curveNode.GetNumberOfControlPoints()):
            x, y, z = curveNode.GetNthControlPointPosition(index)
            curveNode.SetNthControlPointPosition(index, -x, -y, z)
    return curveNode


def _readTextLines(path: str) -> list[str]:
    FileIO._requireFile(path, "curve")
    try:
        with open(path, encoding="utf-8-sig", newline="") as file:
            return file.read().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise CurvedSectionsError(f"curve file {path} is not a text file: {error}") from None


def _parsePoint(fields: list[str], columns: tuple[int, int, int], path: str, lineNumber: int) -> list[float]:
    if len(fields) <= max(columns):
        raise CurvedSectionsError(f"curve file {path}, line {lineNumber}: {len(fields)} fields; "
                                  f"x, y, z are expected in columns {', '.join(str(c + 1) for c in columns)}")
    try:
        point = [float(fields[column]) for column in columns]
    except ValueError:
        raise CurvedSectionsError(f"curve file {path}, line {lineNumber}: "
                                  f"{', '.join(fields[column].strip() for column in columns)} are not 3 numbers") from None
    if not all(math.isfinite(value) for value in point):
        raise CurvedSectionsError(f"curve file {path}, line {lineNumber}: non-finite coordinates {point}")
    if max(abs(value) for value in point) > FileIO.MAX_COORDINATE_MM:
        raise CurvedSectionsError(f"curve file {path}, line {lineNumber}: the point "
                                  f"({', '.join(map(FileIO.mmText, point))}) lies beyond "
                                  f"{FileIO.MAX_COORDINATE_MM:,.0f} mm from the origin: are its coordinates in "
                                  "millimetres?")
    return point


def _enoughPoints(points: list, path: str) -> np.ndarray:
    if len(points) < 2:
        raise CurvedSectionsError(f"curve file {path} holds {len(points)} point{'s' if len(points) != 1 else ''}; "
                                  "a curve needs at least 2")
    return np.array(points, dtype=float)


_FCSV_SYSTEMS = {"RAS": "RAS", "0": "RAS", "LPS": "LPS", "1": "LPS"}


def readFcsvPoints(path: str, coordinateSystem: str | None = None) -> tuple[np.ndarray, str]:
    """(points (n, 3), their coordinate system) of a Slicer fiducial CSV, in the file's order.

    The header comment `# CoordinateSystem = LPS|RAS` (or the older codes 1|0) is honoured; without it the
    points are RAS (Slicer before 4.11), or coordinateSystem where one is given. `# columns =` names the
    x, y, z columns (default: 2 to 4, after the id).
    """
    _checkCoordinateSystem(coordinateSystem)
    stated = None
    columns = (1, 2, 3)
    points = []
    for lineNumber, line in enumerate(_readTextLines(path), start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            match = re.match(r"#\s*(\w+)\s*=\s*(.*)$", text)
            if match and match.group(1).lower() == "coordinatesystem":
                value = match.group(2).strip().upper()
                if value not in _FCSV_SYSTEMS:
                    raise CurvedSectionsError(f"curve file {path}: CoordinateSystem is {match.group(2).strip()!r}; "
                                              "expected LPS or RAS")
                stated = _FCSV_SYSTEMS[value]
            elif match and match.group(1).lower() == "columns":
                names = [name.strip().lower() for name in match.group(2).split(",")]
                if not {"x", "y", "z"} <= set(names):
                    raise CurvedSectionsError(f"curve file {path}: its columns ({match.group(2).strip()}) "
                                              "have no x, y and z")
                columns = (names.index("x"), names.index("y"), names.index("z"))
            continue
        fields = next(csv.reader([line]))
        points.append(_parsePoint(fields, columns, path, lineNumber))
    if stated is not None and coordinateSystem is not None and stated != coordinateSystem:
        raise _contradiction(path, stated, coordinateSystem)
    if not points:
        raise CurvedSectionsError(f"curve file {path} holds no points (a Slicer fiducial CSV with one point a line)")
    return _enoughPoints(points, path), stated or coordinateSystem or "RAS"


_HEADER_SYSTEMS = {("l", "p", "s"): "LPS", ("r", "a", "s"): "RAS"}


def readCsvPoints(path: str, coordinateSystem: str | None = None) -> tuple[np.ndarray, str]:
    """(points (n, 3), their coordinate system) of a CSV point list: x, y, z rows, in order.

    Fields are separated by commas, semicolons, tabs or spaces; lines starting with # are comments. A first
    line that is not numbers is a header: columns named x, y, z are taken (else the first three), and a
    header L,P,S or R,A,S states the coordinate system. Coordinates are LPS unless said otherwise.
    """
    _checkCoordinateSystem(coordinateSystem)
    lines = [(number, line) for number, line in enumerate(_readTextLines(path), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise CurvedSectionsError(f"curve file {path} holds no points (a CSV of x,y,z rows)")
    first = lines[0][1]
    delimiter = next((candidate for candidate in (",", ";", "\t") if candidate in first), None)

    def split(line: str) -> list[str]:
        return next(csv.reader([line], delimiter=delimiter)) if delimiter else line.split()

    columns, stated = (0, 1, 2), None
    header = [field.strip().lower() for field in split(first)]
    try:
        [float(value) for value in header[:3]]
    except ValueError:
        lines = lines[1:]
        if {"x", "y", "z"} <= set(header):
            columns = (header.index("x"), header.index("y"), header.index("z"))
        elif tuple(header[:3]) in _HEADER_SYSTEMS:
            stated = _HEADER_SYSTEMS[tuple(header[:3])]
    if stated is not None and coordinateSystem is not None and stated != coordinateSystem:
        raise _contradiction(path, stated, coordinateSystem)
    points = [_parsePoint(split(line), columns, path, number) for number, line in lines]
    return _enoughPoints(points, path), stated or coordinateSystem or "LPS"


# --- Checks across inputs --------------------------------------------------------------------

def _boundsText(points_LPS: np.ndarray) -> str:
    low, high = points_LPS.min(axis=0), points_LPS.max(axis=0)
    return " x ".join(f"[{FileIO.mmText(a)}, {FileIO.mmText(b)}]" for a, b in zip(low, high))


def checkCurvesMeetVolume(volumeNode, curveNodes, curveNames=None) -> None:
    """Refuses a curve none of whose points lies inside the volume: it is almost always a curve drawn on
    another image or read in the wrong coordinate system, and would give an empty section."""
    imageData = volumeNode.GetImageData() if volumeNode is not None else None
    if imageData is None:
        return
    dimensions = np.array(imageData.GetDimensions(), dtype=float)
    for index, curveNode in enumerate(curveNodes):
        points_RAS = mrml.curvePoints_World(curveNode)
        points_IJK = mrml.worldToIjkPoints(volumeNode, points_RAS)
        inside = np.all((points_IJK >= -0.5) & (points_IJK <= dimensions - 0.5), axis=-1)
        if inside.any():
            continue
        corners_IJK = np.array([[i, j, k] for i in (-0.5, dimensions[0] - 0.5) for j in (-0.5, dimensions[1] - 0.5)
                                for k in (-0.5, dimensions[2] - 0.5)])
        ijkToRas = mrml.ijkToRasMatrix(volumeNode)
        corners_RAS = corners_IJK @ ijkToRas[:3, :3].T + ijkToRas[:3, 3]
        name = curveNames[index] if curveNames else f"curve {mrml.nodeName(curveNode)}"
        raise CurvedSectionsError(
            f"{name} lies entirely outside the volume: the curve spans {_boundsText(points_RAS * _LPS_TO_RAS)} mm, "
            f"the volume {_boundsText(corners_RAS * _LPS_TO_RAS)} mm (LPS); is it in the right coordinate system?")
