"""Writing a computed section to a folder: the files contract of the command line.

DIR receives flattened.nrrd, mapping.nrrd, mask.nrrd, surface.vtk, preview.png and report.json (and for
free-form sections grid.nrrd, distortion.nrrd and distortion-overlay.png; for ruled --rotations N
rotations.nrrd and rotations-mapping.nrrd, written by CrossSectionOutputs).
Everything is written into a temporary folder inside DIR first and moved in place at the end, so
an interrupted run leaves no half-written file under a final name; existing outputs are only
replaced when the caller says so.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import tempfile

import numpy as np

from CurvedSectionsLib import __version__
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.geometry.Distortion import overlayPicture
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Request import IMAGE_FORMATS, SECTION_TYPES  # one description of the choices

SECTION_FILES = ("flattened.nrrd", "mapping.nrrd", "mask.nrrd", "surface.vtk", "preview.png", "report.json")
# ruled --rotations N: the series (one ruled section per slice) and its mapping (the LPS point of every pixel), NRRD
# in either image format (NIfTI readers would read the mapping's NaN as 0)
ROTATION_SERIES_FILES = ("rotations.nrrd", "rotations-mapping.nrrd")

RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])


def softwareVersions() -> dict:
    import SimpleITK
    import vtk

    versions = {
        "curvedSections": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "vtk": vtk.vtkVersion.GetVTKVersion(),
        "SimpleITK": SimpleITK.Version_VersionString(),
    }
    try:
        from importlib.metadata import version

        versions["slicerCore"] = version("slicer-core")
    except Exception:  # inside the Slicer application there is no slicer-core distribution
        pass
    return versions


def _inputAt(path: str, inputs) -> str | None:
    """The input (a path among inputs) that the file at path is, if any (the same file under any name or link)."""
    if not os.path.exists(path):
        return None
    for inputPath in inputs:
        try:
            if os.path.exists(inputPath) and os.path.samefile(inputPath, path):
                return inputPath
        except OSError:
            continue
    return None


def prepareOutputFolder(outDir: str, fileNames=SECTION_FILES, overwrite: bool = False, inputs=()) -> list:
    """Creates outDir; refuses to replace existing outputs unless overwrite is set; returns the stale files.

    For a section folder (fileNames among sectionFileNames'), the outputs of any former run count (a ruled
    section's, a free-form one's, in either image format, scene.mrb): those this run does not write are stale,
    and writeSectionFolder removes them with overwrite, so that the folder holds one run's files. A file that
    is one of inputs (paths) is never replaced nor removed: the folder is refused.
    """
    try:
        os.makedirs(outDir, exist_ok=True)
    except OSError as error:
        raise CurvedSectionsError(f"cannot create output folder {outDir}: {error.strerror}") from None
    if not os.access(outDir, os.W_OK):
        raise CurvedSectionsError(f"output folder {outDir} is not writable")
    names = list(fileNames)
    if set(names) <= set(ALL_SECTION_FILES):
        names += [name for name in ALL_SECTION_FILES if name not in names]
    existing = [name for name in names if os.path.lexists(os.path.join(outDir, name))]
    for name in existing:
        inputPath = _inputAt(os.path.join(outDir, name), inputs)
        if inputPath is not None:
            raise CurvedSectionsError(f"output folder {outDir} holds the input {inputPath} as {name}, an output's "
                                      "name; inputs are never replaced: choose another output folder")
    if existing and not overwrite:
        raise CurvedSectionsError(f"output folder {outDir} already holds {', '.join(existing)}; "
                                  "use --overwrite to replace them or choose another folder")
    return [name for name in existing if name not in fileNames]


def _toLps(value):
    """A RAS vector, or a dict of them, in LPS."""
    if isinstance(value, dict):
        return {key: _toLps(item) for key, item in value.items()}
    return (np.array(value) * RAS_TO_LPS + 0.0).tolist()


def sectionReport(result, extra: dict | None = None) -> dict:
    """report.json content: the result summary with vectors in LPS, as files are."""
    report = {}
    for key, value in result.summary().items():
        if key.endswith("_RAS"):
            report[key[:-len("_RAS")] + "_LPS"] = _toLps(value)
        else:
            report[key] = value
    report["coordinateSystem"] = "LPS"
    report["softwareVersions"] = softwareVersions()
    report.update(extra or {})
    return report


def _writeFolder(outDir: str, writers: dict, overwrite: bool, inputs=()) -> None:
    """Calls each writer(path) on a temporary name inside outDir, then moves all files in place (report.json,
    the last of writers, last) and removes the stale files of a former run (prepareOutputFolder)."""
    stale = prepareOutputFolder(outDir, tuple(writers), overwrite, inputs)
    temporaryDir = tempfile.mkdtemp(prefix=".curved-sections-", dir=outDir)
    try:
        for name, writer in writers.items():
            writer(os.path.join(temporaryDir, name))
        last = list(writers)[-1]
        if os.path.exists(os.path.join(outDir, last)):
            os.remove(os.path.join(outDir, last))  # a folder holding report.json holds one run's files, complete
        for name in writers:
            if name != last:
                os.replace(os.path.join(temporaryDir, name), os.path.join(outDir, name))
        for name in stale:
            path = os.path.join(outDir, name)
            shutil.rmtree(path) if os.path.isdir(path) and not os.path.islink(path) else os.remove(path)
        os.replace(os.path.join(temporaryDir, last), os.path.join(outDir, last))
    finally:
        shutil.rmtree(temporaryDir, ignore_errors=True)


def _writeJson(content: dict):
    def write(path: str) -> None:
        with open(path, "w", encoding="utf-8") as file:
            json.dump(content, file, indent=2)
    return write


def writeSectionFolder(outDir: str, result, extra: dict | None = None, overwrite: bool = False,
                       imageFormat: str = "nrrd", extraWriters: dict | None = None, inputs=()) -> dict:
    """Writes the files of a ruled or free-form section into outDir; returns the report.

    Both: SECTION_FILES. Free-form sections add grid.nrrd (label map: 1 the lines C'_h, 2 the reference
    curve), distortion.nrrd (3 components: area ratio, angular distortion, length ratio across lines) and
    distortion-overlay.png (preview.png with the angular distortion over it in colour, as the module's
    distortion overlay shows it: Distortion.overlayPicture).
    imageFormat "nii.gz" writes the images as NIfTI instead (flattened.nii.gz, ...). extraWriters
    ({file name: writer(path)}, e.g. scene.mrb) are written with them; report.json is moved in place last,
    so a folder that holds it holds every file. With overwrite, the files of a former run that this one does not
    write go (prepareOutputFolder); a folder where one of inputs (paths) has an output's name is refused.
    """
    if imageFormat not in IMAGE_FORMATS:
        raise CurvedSectionsError(f"image format must be one of {', '.join(IMAGE_FORMATS)}; got {imageFormat!r}")
    if getattr(result.parameters, "preview", False):
        raise CurvedSectionsError("this free-form section is a preview (computed while a point was dragged, without "
                                  "its distortion map): compute the full section to write it")
    ijkToRas = result.imageIjkToRas
    report = sectionReport(result, extra)
    writers = {
        "flattened.nrrd": lambda path: FileIO.writeImage(path, result.image[np.newaxis], ijkToRas,
                                                         isVector=result.image.ndim == 3),  # a colour volume's RGB
        "mapping.nrrd": lambda path: FileIO.writeImage(path, (result.mapping_RAS * RAS_TO_LPS)[np.newaxis],
                                                       ijkToRas, isVector=True),
        "mask.nrrd": lambda path: FileIO.writeImage(path, result.insideMask[np.newaxis].astype(np.uint8), ijkToRas),
        "surface.vtk": lambda path: FileIO.writeModel(path, result.outputs.surfaceModelNode),
        "preview.png": lambda path: FileIO.writePreviewPng(path, result.image, result.window, result.level),
        "report.json": _writeJson(report),
    }
    if hasattr(result, "flattening"):
        writers["grid.nrrd"] = lambda path: FileIO.writeImage(path, result.gridLabels[np.newaxis], ijkToRas)
        writers["distortion.nrrd"] = lambda path: FileIO.writeImage(
            path, result.distortion[np.newaxis].astype(np.float32), ijkToRas, isVector=True)
        writers["distortion-overlay.png"] = lambda path: FileIO.writePng(path, overlayPicture(
            FileIO.previewPixels(result.image, result.window, result.level), result.distortion, OVERLAY_PNG_MEASURE))
    writers = {_imageFileName(name, imageFormat): writer for name, writer in writers.items()}
    writers.update(extraWriters or {})
    writers["report.json"] = writers.pop("report.json")
    _writeFolder(outDir, writers, overwrite, inputs)
    return report


FREEFORM_FILES = SECTION_FILES + ("grid.nrrd", "distortion.nrrd", "distortion-overlay.png")
OVERLAY_PNG_MEASURE = "angularDistortion"  # distortion-overlay.png: the preview with this measure's overlay
SCENE_FILE = "scene.mrb"


def _imageFileName(name: str, imageFormat: str) -> str:
    return name[:-len(".nrrd")] + "." + imageFormat if name.endswith(".nrrd") else name


def sectionFileNames(sectionType: str = "ruled", imageFormat: str = "nrrd", scene: bool = False,
                     rotations: bool = False) -> tuple:
    """The files writeSectionFolder writes for a section type, image format, with or without scene.mrb and (ruled)
    with or without a rotational series (ROTATION_SERIES_FILES, its extraWriters)."""
    names = FREEFORM_FILES if sectionType == "freeform" else SECTION_FILES
    names = tuple(_imageFileName(name, imageFormat) for name in names)
    series = ROTATION_SERIES_FILES if rotations and sectionType == "ruled" else ()
    return names + series + ((SCENE_FILE,) if scene else ())


# Every file a section folder may hold: those of either section type, in either image format, with scene.mrb and
# a rotational series.
ALL_SECTION_FILES = tuple(dict.fromkeys(name for sectionType in SECTION_TYPES for imageFormat in IMAGE_FORMATS
                                        for name in sectionFileNames(sectionType, imageFormat, True, True)))
