"""Writing cross-sections along a curve to a folder, and a ruled section's rotational series: the files contract of
`curved-sections cross-sections` and of `ruled --rotations N`, under the rules of Outputs (a temporary folder moved
in place, nothing replaced without overwrite, nothing left on failure).

DIR receives cross-sections.nrrd (one plane per slice, spacing along the curve in k), cross-sections.csv (one row a
plane), mapping.nrrd (the LPS point of every voxel), report.json, and with lumen measures lumen-profile.png.
ruled --rotations N adds rotations.nrrd (one rotation per slice) and rotations-mapping.nrrd (the LPS point of every
pixel of every rotation, NaN off its section) to the ruled section's files.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.files.Outputs import RAS_TO_LPS, ROTATION_SERIES_FILES, _writeFolder, _writeJson, sectionReport
from CurvedSectionsLib.geometry.Lumen import LUMEN_COLUMNS

CROSS_SECTION_FILES = ("cross-sections.nrrd", "cross-sections.csv", "mapping.nrrd", "report.json")
PROFILE_FILE = "lumen-profile.png"
ROTATIONS_FILE, ROTATIONS_MAPPING_FILE = ROTATION_SERIES_FILES  # rotations.nrrd, rotations-mapping.nrrd
CSV_COLUMNS = ("index", "arcLengthMm", "centerL", "centerP", "centerS", "tangentL", "tangentP", "tangentS")


def crossSectionFileNames(withLumen: bool) -> tuple:
    """The files writeCrossSectionFolder writes, with or without lumen measures (lumen-profile.png)."""
    return CROSS_SECTION_FILES[:2] + ((PROFILE_FILE,) if withLumen else ()) + CROSS_SECTION_FILES[2:]


def _number(value: float) -> str:
    return "" if not math.isfinite(value) else f"{value:.6g}"


def crossSectionColumnNames(withLumen: bool) -> tuple:
    """The columns of cross-sections.csv (and of the module's table node), in order."""
    return CSV_COLUMNS + (LUMEN_COLUMNS if withLumen else ())


def crossSectionColumns(result) -> dict:
    """{column: values (planes,)} of cross-sections.csv: index, arc length, centre and tangent in LPS, and the
    lumen measures (NaN where a plane has no lumen). The one source of the CSV's rows and of the table node."""
    frames = result.frames
    centers, tangents = frames.centers * RAS_TO_LPS, frames.tangents * RAS_TO_LPS
    columns = {"index": np.arange(frames.count), "arcLengthMm": np.asarray(frames.arcLengthsMm, dtype=float)}
    columns.update({f"center{axis}": centers[:, n] for n, axis in enumerate("LPS")})
    columns.update({f"tangent{axis}": tangents[:, n] for n, axis in enumerate("LPS")})
    if result.lumen is not None:
        columns.update({name: np.asarray(values, dtype=float) for name, values in result.lumen.columns().items()})
    return columns


def crossSectionRows(result) -> list[dict]:
    """The rows of cross-sections.csv (crossSectionColumns as text)."""
    columns = crossSectionColumns(result)
    return [{name: (int(values[index]) if name == "index" else _number(float(values[index])))
             for name, values in columns.items()} for index in range(result.frames.count)]


def writeCrossSectionCsv(path: str, result) -> None:
    columns = crossSectionColumnNames(result.lumen is not None)
    with open(path, "w", encoding="utf-8", newline="") as file:
        writer = csv.DictWriter(file, columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(crossSectionRows(result))


def writeProfilePng(path: str, result, volumeName: str, curveName: str) -> None:
    from CurvedSectionsLib.files.ProfilePlot import profilePicture

    if result.lumen is None:
        raise CurvedSectionsError("no lumen measures to plot: give a segmentation or a lumen threshold")
    FileIO.writePng(path, profilePicture(result.frames.arcLengthsMm, result.lumen.columns(),
                                         f"Lumen profile of {volumeName} along {curveName}"))


def writeCrossSectionFolder(outDir: str, result, extra: dict | None = None, overwrite: bool = False,
                            volumeName: str = "volume", curveName: str = "curve") -> dict:
    """Writes the files of cross-sections along a curve into outDir (see the module notes); returns the report."""
    ijkToRas = result.imageIjkToRas
    report = sectionReport(result, extra)
    writers = {
        "cross-sections.nrrd": lambda path: FileIO.writeImage(path, result.image, ijkToRas),
        "cross-sections.csv": lambda path: writeCrossSectionCsv(path, result),
        "mapping.nrrd": lambda path: FileIO.writeImage(path, result.mapping_RAS * RAS_TO_LPS, ijkToRas, isVector=True),
    }
    if result.lumen is not None:
        writers[PROFILE_FILE] = lambda path: writeProfilePng(path, result, volumeName, curveName)
    writers["report.json"] = _writeJson(report)  # last: a folder that holds it holds every file
    _writeFolder(outDir, writers, overwrite)
    return report


def rotationsWriter(series):
    """A writer(path) of rotations.nrrd: one ruled section per slice (Outputs' extraWriters)."""
    return lambda path: FileIO.writeImage(path, series.image, series.imageIjkToRas)


def rotationsMappingWriter(series):
    """A writer(path) of rotations-mapping.nrrd: 3 components per pixel, the LPS point of each pixel of each rotation
    (NaN off that rotation's section, as mapping.nrrd off the surface), slice k rotation k, rotations.nrrd's grid."""
    if series.mapping_RAS is None:
        raise CurvedSectionsError("this rotational series has no mapping: compute it again")
    lps = np.asarray(RAS_TO_LPS, dtype=series.mapping_RAS.dtype)
    return lambda path: FileIO.writeImage(path, series.mapping_RAS * lps, series.imageIjkToRas, isVector=True)


def rotationsReport(series) -> dict:
    """report.json's rotationSeries: its files, the rotation of each slice, the canvas's size and first row."""
    rotations, rows, columns = series.image.shape
    return {"file": ROTATIONS_FILE, "mappingFile": ROTATIONS_MAPPING_FILE,
            "rotationsDeg": [float(value) for value in series.rotationsDeg],
            "imageSize": [columns, rows, rotations], "firstRowOffsetMm": series.firstRowOffsetMm}
