"""Curve from segmentation, in the page: the centerline of one label of the label map the page loaded (Upload.py),
as an ordinary curve of the page's list (Curves.py: editable, deletable, undoable). MRML and numpy only (no trame).

The centerline is the library's (segmentation/Centerline.py, as `curved-sections centerline` computes it), its
control points as CenterlineCurves.addCenterlineCurve spaces them (the largest spacing whose spline stays within
SPLINE_TOLERANCE_MM of the centerline). Undoing the creation deletes the curve through the list's deletion, whose
own undo brings it back.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.segmentation.Centerline import computeCenterline
from CurvedSectionsLib.segmentation.CenterlineCurves import SEGMENTATION_SOURCE_ATTRIBUTE, addCenterlineCurve


def labelsOf(labelmapNode) -> list[int]:
    """The non-zero labels of the label map, in increasing order."""
    if labelmapNode is None:
        return []
    values = np.unique(mrml.scalarVolumeArray(labelmapNode))
    return [int(value) for value in values if value != 0]


def labelItems(labelmapNode) -> list[dict]:
    """The page's choices of segment: each label, and every label together."""
    labels = labelsOf(labelmapNode)
    items = [{"title": f"label {label}", "value": label} for label in labels]
    if len(labels) > 1:
        items.append({"title": "every label", "value": 0})
    return items


class SegmentationCurveAction:
    """Creates curves of the controller's list from a label map; remembers the last one made, for its undo."""

    def __init__(self, controller):
        self.controller = controller
        self.createdCurveId: str | None = None
        self.createdCurveName: str | None = None
        self.lastResult = None  # the library's CenterlineResult of the last curve made

    def createCurve(self, labelmapNode, label: int | None = None):
        """A new curve (the active one) along the centerline of label (None or 0: every non-zero label)."""
        if labelmapNode is None:
            raise CurvedSectionsError("no segmentation loaded: open one first (the layers button)")
        labels = mrml.scalarVolumeArray(labelmapNode)
        if labels.ndim != 3:
            raise CurvedSectionsError(f"segmentation {mrml.nodeName(labelmapNode)} must be a label map")
        label = int(label) if label not in (None, "", 0, "0") else None
        mask = (labels == label) if label is not None else (labels != 0)
        what = f"label {label}" if label is not None else "every label"
        description = f"segmentation {mrml.nodeName(labelmapNode)} {what}"
        if not mask.any():
            raise CurvedSectionsError(f"{description} holds no voxel")
        result = computeCenterline(mask, mrml.ijkToRasMatrix(labelmapNode), name=description)
        name = f"{mrml.nodeName(labelmapNode)}{'' if label is None else f'-{label}'}-centerline"
        scene = self.controller.scene
        spaced, _ = addCenterlineCurve(scene, result.main, "spacing " + name)  # its spacing of the control points
        try:
            points = np.array([spaced.GetNthControlPointPositionWorld(k)
                               for k in range(spaced.GetNumberOfControlPoints())])
        finally:
            scene.RemoveNode(spaced)
        curveNode = self.controller.addCurve(points, name)
        curveNode.SetName(name)  # the scene made it unique against the temporary node's
        curveNode.SetAttribute(SEGMENTATION_SOURCE_ATTRIBUTE, f"{mrml.nodeName(labelmapNode)}"
                                                              f"{'' if label is None else f':{label}'}")
        self.createdCurveId, self.createdCurveName = curveNode.GetID(), curveNode.GetName()
        self.lastResult = result
        return curveNode

    def canUndo(self) -> bool:
        """The last curve made is still in the list."""
        if self.createdCurveId is None:
            return False
        if not any(node.GetID() == self.createdCurveId for node in self.controller.curveNodes):
            self.createdCurveId = self.createdCurveName = None
            return False
        return True

    def undoCreate(self) -> None:
        """Removes the curve made last (the list's Undo of a deletion puts it back)."""
        if not self.canUndo():
            raise CurvedSectionsError("there is no curve from the segmentation to undo")
        curveId, self.createdCurveId, self.createdCurveName = self.createdCurveId, None, None
        self.controller.deleteCurve(curveId)
