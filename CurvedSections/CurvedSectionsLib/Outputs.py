"""Writing a computed section to a folder: the files contract of the command line.

DIR receives flattened.nrrd, mapping.nrrd, mask.nrrd, surface.vtk, preview.png and report.json.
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

from . import __version__
from . import FileIO
from .Errors import CurvedSectionsError
from .MrmlAdapters import flattenedIjkToRas

SECTION_FILES = ("flattened.nrrd", "mapping.nrrd", "mask.nrrd", "surface.vtk", "preview.png", "report.json")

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


def prepareOutputFolder(outDir: str, fileNames=SECTION_FILES, overwrite: bool = False) -> None:
    """Creates outDir; refuses to replace existing outputs unless overwrite is set."""
    try:
        os.makedirs(outDir, exist_ok=True)
    except OSError as error:
        raise CurvedSectionsError(f"cannot create output folder {outDir}: {error.strerror}") from None
    if not os.access(outDir, os.W_OK):
        raise CurvedSectionsError(f"output folder {outDir} is not writable")
    existing = [name for name in fileNames if os.path.exists(os.path.join(outDir, name))]
    if existing and not overwrite:
        raise CurvedSectionsError(f"output folder {outDir} already holds {', '.join(existing)}; "
                                  "use --overwrite to replace them or choose another folder")


def sectionReport(result, extra: dict | None = None) -> dict:
    """report.json content: the result summary with vectors in LPS, as files are."""
    report = result.summary()
    report["ruling_LPS"] = (np.array(report.pop("ruling_RAS")) * RAS_TO_LPS + 0.0).tolist()
    report["pcaAxes_LPS"] = {key: (np.array(value) * RAS_TO_LPS + 0.0).tolist()
                             for key, value in report.pop("pcaAxes_RAS").items()}
    report["coordinateSystem"] = "LPS"
    report["softwareVersions"] = softwareVersions()
    report.update(extra or {})
    return report


def writeSectionFolder(outDir: str, result, extra: dict | None = None, overwrite: bool = False) -> dict:
    """Writes the files of one section into outDir; returns the report."""
    prepareOutputFolder(outDir, SECTION_FILES, overwrite)
    temporaryDir = tempfile.mkdtemp(prefix=".curved-sections-", dir=outDir)
    try:
        ijkToRas = flattenedIjkToRas(result.grid.stepMm, result.grid.firstRowOffsetMm)
        path = lambda name: os.path.join(temporaryDir, name)  # noqa: E731
        FileIO.writeImage(path("flattened.nrrd"), result.image[np.newaxis], ijkToRas)
        mapping_LPS = result.mapping_RAS * RAS_TO_LPS
        FileIO.writeImage(path("mapping.nrrd"), mapping_LPS[np.newaxis], ijkToRas, isVector=True)
        FileIO.writeImage(path("mask.nrrd"), result.insideMask[np.newaxis].astype(np.uint8), ijkToRas)
        FileIO.writeModel(path("surface.vtk"), result.outputs.surfaceModelNode)
        FileIO.writePreviewPng(path("preview.png"), result.image, result.window, result.level)
        report = sectionReport(result, extra)
        with open(path("report.json"), "w", encoding="utf-8") as file:
            json.dump(report, file, indent=2)
        for name in SECTION_FILES:
            os.replace(path(name), os.path.join(outDir, name))
    finally:
        shutil.rmtree(temporaryDir, ignore_errors=True)
    return report
