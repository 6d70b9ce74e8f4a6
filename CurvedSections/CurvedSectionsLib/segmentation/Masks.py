"""Segmentation masks from files: NRRD, NIfTI (any image SimpleITK reads) and Slicer's ``.seg.nrrd``.

A label is chosen by its number (the voxel value) or, where the file names its labels, by name. Slicer's
``.seg.nrrd`` names its segments in header keys ``Segment<N>_Name``, ``Segment<N>_LabelValue`` and
``Segment<N>_Layer`` (segments that overlap are stored in several layers, which SimpleITK reads as the
components of a vector image). Plain label images name no labels: their labels are their non-zero values.

The mask of the chosen label is kept with the file's geometry (its IJK-to-RAS matrix, RAS as MRML uses; files
are LPS), so that it can lie on another grid than the volume it is used with.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import re

import numpy as np
import SimpleITK as sitk

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files import FileIO

_SEGMENT_KEY = re.compile(r"^Segment(\d+)_(Name|LabelValue|Layer|ID)$")
LPS_TO_RAS = np.array([-1.0, -1.0, 1.0])


@dataclasses.dataclass
class Segment:
    """A label of a segmentation file: its value, its layer (component) and its name (None where unnamed)."""
    labelValue: int
    layer: int = 0
    name: str | None = None

    def description(self) -> str:
        return f"segment {self.name!r} (label {self.labelValue})" if self.name else f"label {self.labelValue}"


@dataclasses.dataclass
class LabelMask:
    """The voxels of one label: array_KJI (bool, [k, j, i]) on the grid ijkToRas (4x4, RAS)."""
    array_KJI: np.ndarray
    ijkToRas: np.ndarray
    segment: Segment
    path: str

    @property
    def description(self) -> str:
        return f"segmentation {self.path} {self.segment.description()}"

    @property
    def spacingMm(self) -> np.ndarray:
        """Voxel size along i, j, k in mm."""
        return np.linalg.norm(self.ijkToRas[:3, :3], axis=0)


def parseSegmentationSpec(spec: str) -> tuple[str, str | None]:
    """(file, label or None) of FILE[:LABEL]; a file name that itself holds ':' is taken whole when it exists."""
    spec = os.fspath(spec).strip()
    if os.path.exists(spec) or ":" not in spec:
        return spec, None
    path, label = spec.rsplit(":", 1)
    if not path:
        raise CurvedSectionsError(f"segmentation {spec!r}: no file before the label (FILE:LABEL)")
    return path, (label.strip() or None)


def _segmentsFromHeader(reader: sitk.ImageFileReader) -> list[Segment]:
    fields = {}
    for key in reader.GetMetaDataKeys():
        match = _SEGMENT_KEY.match(key)
        if match:
            fields.setdefault(int(match.group(1)), {})[match.group(2)] = reader.GetMetaData(key).strip()
    segments = []
    for index in sorted(fields):
        values = fields[index]
        try:
            labelValue = int(values.get("LabelValue", "1"))
            layer = int(values.get("Layer", "0"))
        except ValueError:
            raise CurvedSectionsError(f"segment {index} has a label value or layer that is not a number "
                                      f"({values.get('LabelValue')!r}, {values.get('Layer')!r})") from None
        segments.append(Segment(labelValue, layer, values.get("Name") or values.get("ID") or f"Segment_{index}"))
    return segments


def readSegmentationFile(path: str) -> tuple[np.ndarray, np.ndarray, list[Segment]]:
    """(labels [layer, k, j, i] (integers), IJK-to-RAS matrix, the named segments (empty for plain files))."""
    image, layers, ijkToRas, segments = _readSegmentationImage(path)
    return layers.copy(), ijkToRas, segments  # a copy: the view's memory goes with the image


def _readSegmentationImage(path: str) -> tuple:
    """(image, labels [layer, k, j, i], IJK-to-RAS matrix, the named segments): the labels a view of the image's
    memory (not copied: 0.1 s for a 512^3 mask), valid while the image is kept."""
    FileIO._requireFile(path, "segmentation")
    reader = sitk.ImageFileReader()
    reader.SetFileName(path)
    failure = image = None
    with FileIO._capturedNativeStderr() as nativeOutput:
        try:
            reader.ReadImageInformation()
            if reader.GetDimension() != 3:
                raise CurvedSectionsError(f"segmentation {path} has {reader.GetDimension()} dimensions; a 3D "
                                          "mask is needed")
            if path.lower().endswith((".nii", ".nii.gz")):
                FileIO._checkNiftiIsComplete(path, reader)
            image = reader.Execute()
        except RuntimeError as error:
            failure = error
    if failure is not None:
        native = f" ({nativeOutput.text})" if nativeOutput.text else ""
        raise CurvedSectionsError(f"cannot read segmentation {path}: {FileIO._itkErrorDetail(failure)}{native}") \
            from None
    try:
        segments = _segmentsFromHeader(reader)
    except CurvedSectionsError as error:
        raise CurvedSectionsError(f"segmentation {path}: {error}") from None
    array = sitk.GetArrayViewFromImage(image)  # [k, j, i] or [k, j, i, layer]
    array = array[np.newaxis] if array.ndim == 3 else np.moveaxis(array, -1, 0)
    if np.issubdtype(array.dtype, np.floating):
        finite = np.isfinite(array)
        if not finite.all() or not np.array_equal(array, np.rint(array)):
            raise CurvedSectionsError(f"segmentation {path} is not a label image: it holds non-integer values "
                                      "(a probability map? threshold it first)")
        array = array.astype(np.int64)
    return image, array, FileIO.ijkToRasFromItk(image), segments


def _labelsPresent(layers: np.ndarray) -> list[tuple[int, int]]:
    """(layer, value) of the non-zero values of each layer (within the box of its non-zero voxels; counted, not
    sorted, for 8- and 16-bit labels)."""
    present = []
    for layer, values in enumerate(layers):
        if not values.any():
            continue
        low, high = boundingBox_KJI(values)
        values = values[low[0]:high[0] + 1, low[1]:high[1] + 1, low[2]:high[2] + 1]
        if values.dtype in (np.uint8, np.uint16):
            found = np.flatnonzero(np.bincount(values.reshape(-1)))
        else:
            found = np.unique(values)
        present += [(layer, int(value)) for value in found if value != 0]
    return present


def _chooseSegment(path: str, layers: np.ndarray, segments: list[Segment], label: str | int | None) -> Segment:
    if segments:
        available = ", ".join(segment.description() for segment in segments)
        if label is None:
            if len(segments) == 1:
                return segments[0]
            raise CurvedSectionsError(f"segmentation {path} holds {len(segments)} segments ({available}); "
                                      "choose one (--label NAME, or FILE:LABEL)")
        text = str(label).strip()
        byName = [segment for segment in segments if segment.name and segment.name.lower() == text.lower()]
        if byName:
            return byName[0]
        if re.fullmatch(r"[+-]?\d+", text):
            byValue = [segment for segment in segments if segment.labelValue == int(text)]
            if len(byValue) == 1:
                return byValue[0]
            if len(byValue) > 1:
                raise CurvedSectionsError(f"segmentation {path}: label {text} is used by several segments "
                                          f"({', '.join(s.description() for s in byValue)}); choose one by name")
        raise CurvedSectionsError(f"segmentation {path} has no segment {text!r} (its segments: {available})")
    present = _labelsPresent(layers)
    if not present:
        raise CurvedSectionsError(f"segmentation {path} is empty: it holds no labelled (non-zero) voxel")
    values = sorted({value for _, value in present})
    if label is None:
        if len(values) == 1:
            return Segment(values[0])
        raise CurvedSectionsError(f"segmentation {path} holds {len(values)} labels "
                                  f"({', '.join(map(str, values))}); choose one (--label N, or FILE:N)")
    text = str(label).strip()
    if not re.fullmatch(r"[+-]?\d+", text):
        raise CurvedSectionsError(f"segmentation {path} names no labels (only .seg.nrrd files do); give the label "
                                  f"as a number ({', '.join(map(str, values))}), not {text!r}")
    if int(text) not in values:
        raise CurvedSectionsError(f"segmentation {path} has no label {text} (its labels: "
                                  f"{', '.join(map(str, values))})")
    return Segment(int(text))


def readLabelMask(path: str, label: str | int | None = None) -> LabelMask:
    """The mask of one label of a segmentation file (see the module's docstring); refuses an empty one."""
    path = os.fspath(path)
    image, layers, ijkToRas, segments = _readSegmentationImage(path)  # layers: a view, valid while image is
    segment = _chooseSegment(path, layers, segments, label)
    if not 0 <= segment.layer < len(layers):
        raise CurvedSectionsError(f"segmentation {path}: segment {segment.description()} is in layer "
                                  f"{segment.layer}, but the file has {len(layers)}")
    values = layers[segment.layer]
    # The label is compared within the box of the layer's labelled voxels only; the rest of the (zeroed, so
    # untouched) mask stays unwritten: a 512^3 mask in a tenth of the time of a whole comparison.
    array = np.zeros(values.shape, dtype=bool)
    if values.any():
        low, high = boundingBox_KJI(values)
        box = tuple(slice(first, last + 1) for first, last in zip(low, high))
        array[box] = values[box] == segment.labelValue
    del image, layers, values
    mask = LabelMask(array, ijkToRas, segment, path)
    count = int(np.count_nonzero(array))
    if not count:
        raise CurvedSectionsError(f"{mask.description} is empty: it holds no voxel")
    logging.info("%s: %d voxels", mask.description, count)
    return mask


# --- Where the mask is -----------------------------------------------------------------------

def boundingBox_KJI(array_KJI: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, last) voxel index [k, j, i] of the non-zero voxels (the array must hold one). Two passes over the
    array, each along its memory order (a 512^3 mask in a tenth of a second)."""
    slices = array_KJI.reshape(array_KJI.shape[0], -1).any(axis=1)
    columns = array_KJI.any(axis=0)  # [j, i]
    low, high = [], []
    for occupied in (np.flatnonzero(slices), np.flatnonzero(columns.any(axis=1)), np.flatnonzero(columns.any(axis=0))):
        low.append(occupied[0])
        high.append(occupied[-1])
    return np.array(low), np.array(high)


def maskCorners_RAS(mask: LabelMask) -> np.ndarray:
    """The 8 corners (RAS) of the box of voxels that holds the mask, voxel edges included."""
    low, high = boundingBox_KJI(mask.array_KJI)
    corners_IJK = np.array([[i, j, k, 1.0] for i in (low[2] - 0.5, high[2] + 0.5)
                            for j in (low[1] - 0.5, high[1] + 0.5) for k in (low[0] - 0.5, high[0] + 0.5)])
    return (corners_IJK @ mask.ijkToRas.T)[:, :3]


def _boundsText_LPS(points_RAS: np.ndarray) -> str:
    points = points_RAS * LPS_TO_RAS
    low, high = points.min(axis=0), points.max(axis=0)
    return " x ".join(f"[{a:.0f}, {b:.0f}]" for a, b in zip(low, high))


def checkMaskOverlapsVolume(mask: LabelMask, volumeIjkToRas: np.ndarray, volumeDimensions_IJK, volumeName: str) \
        -> None:
    """Refuses a mask none of whose voxels lies in the volume; a mask on another grid is fine."""
    corners_RAS = maskCorners_RAS(mask)
    corners_IJK = (np.c_[corners_RAS, np.ones(8)] @ np.linalg.inv(volumeIjkToRas).T)[:, :3]
    dimensions = np.asarray(volumeDimensions_IJK, dtype=float)
    low, high = corners_IJK.min(axis=0), corners_IJK.max(axis=0)
    if np.all(high >= -0.5) and np.all(low <= dimensions - 0.5):
        return
    volumeCorners_IJK = np.array([[i, j, k, 1.0] for i in (-0.5, dimensions[0] - 0.5)
                                  for j in (-0.5, dimensions[1] - 0.5) for k in (-0.5, dimensions[2] - 0.5)])
    volumeCorners_RAS = (volumeCorners_IJK @ volumeIjkToRas.T)[:, :3]
    raise CurvedSectionsError(f"{mask.description} does not overlap the volume {volumeName}: the mask spans "
                              f"{_boundsText_LPS(corners_RAS)} mm, the volume {_boundsText_LPS(volumeCorners_RAS)} mm "
                              "(LPS); is it the segmentation of this image?")


def voxelCount(mask: LabelMask) -> int:
    return int(np.count_nonzero(mask.array_KJI))


def maskVolumeMl(mask: LabelMask) -> float:
    return voxelCount(mask) * float(math.prod(mask.spacingMm)) / 1000.0
