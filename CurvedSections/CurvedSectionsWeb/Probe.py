"""Values under the mouse: the volume's value (with its unit) at a slice view's pixel, and on the flattened view
also the pixel's 3D point, in LPS and RAS. MRML only (no trame): the page calls these on mouse moves and clicks.

The value on a patient slice view is the volume's voxel under the pixel (nearest voxel, as Slicer's data probe
reads it); on the flattened view it is the flattened image's pixel (the volume sampled on the surface), and the
3D point is the library's mapping of that pixel (WidgetSupport.flattenedPointToPatient).
"""

from __future__ import annotations

import numpy as np
import slicer

from CurvedSectionsLib.files.Outputs import RAS_TO_LPS
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.views import WidgetSupport

# Without units recorded on the volume, a signed volume reaching this low is taken as CT, in HU (air -1000).
CT_AIR_BELOW_HU = -500.0


def valueUnit(volumeNode) -> str:
    """The unit of the volume's values: its voxel value units where recorded (DICOM), HU for what looks like CT
    (signed values down to air), else none."""
    units = volumeNode.GetVoxelValueUnits() if hasattr(volumeNode, "GetVoxelValueUnits") else None
    if units is not None and (units.GetCodeValue() or units.GetCodeMeaning()):
        meaning = units.GetCodeMeaning() or units.GetCodeValue()
        return "HU" if "hounsfield" in meaning.lower() or meaning in ("[hnsf'U]", "HU") else meaning
    imageData = volumeNode.GetImageData()
    if imageData is None or imageData.GetNumberOfScalarComponents() != 1:
        return ""
    return "HU" if imageData.GetScalarRange()[0] <= CT_AIR_BELOW_HU else ""


def voxelValue(volumeNode, point_RAS) -> float | None:
    """The volume's value at the voxel nearest to point_RAS; None outside the volume."""
    rasToIjk = np.linalg.inv(mrml.ijkToRasMatrix(volumeNode))
    ijk = np.rint(rasToIjk @ np.append(np.asarray(point_RAS, dtype=float), 1.0))[:3].astype(int)
    imageData = volumeNode.GetImageData()
    dimensions = imageData.GetDimensions()
    if np.any(ijk < 0) or np.any(ijk >= np.array(dimensions)):
        return None
    return float(imageData.GetScalarComponentAsDouble(int(ijk[0]), int(ijk[1]), int(ijk[2]), 0))


def _lps(point_RAS) -> list:
    return [float(v) + 0.0 for v in np.asarray(point_RAS, dtype=float) * RAS_TO_LPS]


def formatValue(value: float | None, unit: str) -> str:
    if value is None:
        return "outside the volume"
    text = f"{value:.0f}" if float(value).is_integer() or abs(value) >= 100 else f"{value:.3g}"
    return f"{text} {unit}".strip()


def probeSliceView(sliceNode, volumeNode, x: float, y: float, unit: str) -> dict:
    """What a patient slice view shows at display position (x, y): RAS/LPS point, value, text."""
    point = WidgetSupport.displayToWorld(sliceNode, x, y)
    value = voxelValue(volumeNode, point)
    return {"point_RAS": [float(v) for v in point], "point_LPS": _lps(point), "value": value, "unit": unit,
            "text": f"{formatValue(value, unit)} at R {point[0]:.1f}, A {point[1]:.1f}, S {point[2]:.1f} mm"}


def probeFlattenedView(sliceNode, flattenedNode, x: float, y: float, unit: str) -> dict | None:
    """What the flattened view shows at display position (x, y): the pixel, its value, its 3D point in LPS
    and RAS; None off the image."""
    if flattenedNode is None or flattenedNode.GetImageData() is None:
        return None
    pick = WidgetSupport.flattenedPointToPatient(flattenedNode, WidgetSupport.displayToWorld(sliceNode, x, y))
    i, j = (int(round(value)) for value in pick.pixel_IJ)
    columns, rows = flattenedNode.GetImageData().GetDimensions()[:2]
    if not (0 <= i < columns and 0 <= j < rows):
        return None
    value = float(slicer.util.arrayFromVolume(flattenedNode)[0, j, i])
    probe = {"pixel_IJ": [i, j], "value": value if np.isfinite(value) else None, "unit": unit,
             "point_RAS": None, "point_LPS": None}
    text = f"{formatValue(probe['value'], unit)} at pixel ({i}, {j})"
    if pick.point_RAS is None:
        probe["text"] = f"{text}, off the surface"
        return probe
    point = np.asarray(pick.point_RAS, dtype=float)
    probe["point_RAS"], probe["point_LPS"] = [float(v) for v in point], _lps(point)
    lps = probe["point_LPS"]
    probe["text"] = (f"{text}; LPS {lps[0]:.1f}, {lps[1]:.1f}, {lps[2]:.1f} mm; "
                     f"RAS {point[0]:.1f}, {point[1]:.1f}, {point[2]:.1f} mm")
    return probe
