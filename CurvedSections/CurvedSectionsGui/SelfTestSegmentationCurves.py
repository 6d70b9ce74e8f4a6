"""The self-test's case of the Curve from segmentation section (a mixin of CurvedSectionsTest, whose helpers it
uses): a curve from a tube segment on its axis, a section along it, and Undo."""

import numpy as np

import slicer


class SegmentationCurvesSelfTestMixin:
    """Test cases of CurvedSectionsTest (SelfTest.py runs them)."""

    def test_CurveFromSegmentationAndUndo(self):
        self.delayDisplay("Widget: a curve from a segment, a section along it, and Undo")
        from CurvedSectionsLib.segmentation import SegmentationCurves
        if not SegmentationCurves.centerlineAvailable():  # scikit-image: not bundled with Slicer
            return self.delayDisplay("Curve from segmentation skipped: it needs scikit-image")
        widget, p, aorta = self._ruledWidget()
        mask = np.pad(np.ones((50, 10, 10), bool), ((5, 5), (15, 15), (15, 15)))  # a tube along S, at x = y = 19.5
        segmentation = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLSegmentationNode", "Vessels")
        widget.selectSegmentForCurve(segmentation, SegmentationCurves.addSegmentFromMask(segmentation, mask, np.eye(4)))
        widget._segmentationCurveWidgets.create.click()
        curve, created = p.inputCurve, widget._segmentationCurveUndo[0]
        self.assertLess(np.abs(slicer.util.arrayFromMarkupsControlPoints(curve)[:, :2] - 19.5).max(), 0.5)
        widget.ui.applyButton.click()  # a section along it, as along any curve
        self.assertTrue(p.outputFlattenedVolume is not None and curve.GetName() == "Segment-centerline")
        widget._segmentationCurveWidgets.undo.click()  # removes the curve, not the outputs; the aorta is back
        self.assertEqual((p.inputCurve, [n for n in created if slicer.mrmlScene.IsNodePresent(n)]), (aorta, []))
