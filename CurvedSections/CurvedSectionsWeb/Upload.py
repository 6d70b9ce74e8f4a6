"""Volumes and segmentations uploaded from the page: NRRD, NIfTI, MHA (any file the command line reads) or a
zipped DICOM folder as the volume; a label map or a .seg.nrrd as the segmentation shown over the slice views.

MRML and files only (no trame): the page's upload buttons (trame-slicer's LoadVolumeButton) hand the uploaded
files, written to a temporary folder, to readVolumeUpload / readSegmentationUpload.
"""

from __future__ import annotations

import os
import tempfile
import zipfile

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files import FileIO, Inputs

VOLUME_SUFFIXES = (".nrrd", ".nhdr", ".nii", ".nii.gz", ".mha", ".mhd", ".nrrd.gz", ".mha.gz", ".mhd.gz")
SEGMENTATION_SUFFIXES = (".seg.nrrd",) + VOLUME_SUFFIXES


def _baseName(path: str) -> str:
    name = os.path.basename(path)
    for suffix in sorted(SEGMENTATION_SUFFIXES + (".zip",), key=len, reverse=True):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)] or name
    return name


def _largestDicomFolder(root: str) -> str:
    """The folder under root with the most files (a DICOM folder, zipped with or without its parent folders)."""
    best, count = None, 0
    for folder, _, files in os.walk(root):
        if len(files) > count:
            best, count = folder, len(files)
    if best is None:
        raise CurvedSectionsError("the zip holds no files")
    return best


def _unzip(path: str, destination: str) -> None:
    try:
        with zipfile.ZipFile(path) as archive:
            for member in archive.namelist():  # nothing written outside the destination
                target = os.path.realpath(os.path.join(destination, member))
                if not target.startswith(os.path.realpath(destination) + os.sep):
                    raise CurvedSectionsError(f"the zip {os.path.basename(path)} names a file outside it: {member}")
            archive.extractall(destination)
    except zipfile.BadZipFile:
        raise CurvedSectionsError(f"{os.path.basename(path)} is not a zip file") from None


def _onlyFile(paths, what: str, suffixes) -> str:
    paths = [path for path in paths if not os.path.basename(path).startswith(".")]
    if len(paths) == 1 and (paths[0].lower().endswith(suffixes + (".zip",))):
        return paths[0]
    names = ", ".join(os.path.basename(path) for path in paths) or "nothing"
    raise CurvedSectionsError(f"a {what} is one file ({', '.join(suffixes)}) or a zipped DICOM folder; got {names}")


def readVolumeUpload(scene, paths):
    """A volume node from the uploaded files: one volume file, or one zip of a DICOM folder."""
    path = _onlyFile(paths, "volume", VOLUME_SUFFIXES)
    if not path.lower().endswith(".zip"):
        node = Inputs.readVolume(scene, path)
        node.SetName(_baseName(path))
        return node
    with tempfile.TemporaryDirectory(prefix="curved-sections-upload-") as folder:
        _unzip(path, folder)
        node = Inputs.readDicomSeries(scene, _largestDicomFolder(folder))
    node.SetName(_baseName(path))
    return node


def readSegmentationUpload(scene, paths):
    """A label map volume node from an uploaded label map or .seg.nrrd (its one layer of labels)."""
    path = _onlyFile(paths, "segmentation", SEGMENTATION_SUFFIXES)
    if path.lower().endswith(".zip"):
        raise CurvedSectionsError("a segmentation is a label map file or a .seg.nrrd, not a zip")
    node = FileIO.readVolume(scene, path, labelmap=True)
    node.SetName(_baseName(path))
    node.CreateDefaultDisplayNodes()
    return node
