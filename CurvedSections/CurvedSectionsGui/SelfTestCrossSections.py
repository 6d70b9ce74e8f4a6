"""The self-test's cases of the Cross-sections section and of the busy indication (a mixin of CurvedSectionsTest,
whose helpers they use): cross-sections of the phantom's aorta in the panel, a click on the profile, the rotational
series played in view F, the progress dialog of a computation that turns out long, and the clicks made during a
computation."""

import qt
import vtk

import slicer

from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.views import CrossSectionViews, WidgetSupport

from .Busy import BusyIndicator
from .Parameters import LumenSource


class CrossSectionsSelfTestMixin:
    """Test cases of CurvedSectionsTest (SelfTest.py runs them)."""

    def _crossSectionsWidget(self):
        widget, p, curveNode = self._ruledWidget()
        p.crossSectionSizeMm, p.crossSectionStepMm, p.crossSectionSpacingMm = 40.0, 1.0, 2.0
        p.lumenSource, p.lumenThresholdHu = LumenSource.threshold, 150.0
        return widget, p, curveNode

    def test_CrossSectionsOfTheAortaShowTheStraightenedVolumeThePlaneAndTheProfile(self):
        self.delayDisplay("Widget: cross-sections of the aorta")
        import numpy as np

        widget, p, curveNode = self._crossSectionsWidget()
        widget.crossSectionsUi.computeCrossSectionsButton.click()
        straightened = p.outputStraightenedVolume
        self.assertIsNotNone(straightened, widget.crossSectionsUi.crossSectionsStatusLabel.text)
        nodes = CrossSectionViews.crossSectionViewNodes(straightened)
        table = nodes.tableNode.GetTable()
        column = table.GetColumnByName("lumenAreaMm2")
        areas = np.array([column.GetValue(row) for row in range(table.GetNumberOfRows())])
        # The phantom's aorta is a tube of radius aortaRadiusMm: pi r^2 in every plane (the threshold halfway between
        # the lumen and the background), more only where a branch leaves it.
        radius = self._getPhantom().aortaRadiusMm
        self.assertFalse(np.isnan(areas).any())
        self.assertAlmostEqual(float(np.median(areas)) / (np.pi * radius ** 2), 1.0, delta=0.05)
        self.assertGreater(float(areas.min()) / (np.pi * radius ** 2), 0.95)
        self.assertEqual(nodes.chartNode.GetNumberOfPlotSeriesNodes(), 4)
        layoutManager = slicer.app.layoutManager()
        across = layoutManager.sliceWidget(CrossSectionViews.CROSS_SECTION_VIEW_NAME)
        self.assertIsNotNone(across)
        self.assertEqual(across.sliceLogic().GetSliceCompositeNode().GetBackgroundVolumeID(), straightened.GetID())
        plotViewNode = layoutManager.plotWidget(0).mrmlPlotViewNode()
        self.assertEqual(plotViewNode.GetPlotChartNodeID(), nodes.chartNode.GetID())
        # The slider moves the plane in 3D and view X; a selected point of the profile does too.
        widget.crossSectionsUi.planeSliderWidget.value = 5
        center = np.zeros(3)
        nodes.planeNode.GetCenterWorld(center)
        np.testing.assert_allclose(center, CrossSectionViews.currentPlane(straightened, 5).center_RAS, atol=1e-6)
        # Plane 5 (2 mm apart) is on the curve 10 mm from its start, across it.
        curve = slicer.util.arrayFromMarkupsCurvePoints(curveNode)
        arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))))
        onCurve = np.array([np.interp(10.0, arc, curve[:, axis]) for axis in range(3)])
        self.assertLess(float(np.linalg.norm(center - onCurve)), 0.1)
        tangent = (np.array([np.interp(10.5, arc, curve[:, axis]) for axis in range(3)])
                   - np.array([np.interp(9.5, arc, curve[:, axis]) for axis in range(3)]))
        normal = np.zeros(3)
        nodes.planeNode.GetNormalWorld(normal)
        self.assertGreater(abs(float(np.dot(normal, tangent / np.linalg.norm(tangent)))), 0.99)
        self.assertIn("10.0 mm", widget.crossSectionsUi.planeLabel.text)
        self.assertAlmostEqual(across.mrmlSliceNode().GetSliceToRAS().GetElement(2, 3), -5 * 2.0, places=6)
        ids = vtk.vtkStringArray()  # what qMRMLPlotView's dataSelected gives for a click on point 9 of a series
        ids.InsertNextValue(nodes.seriesNodes[0].GetID())
        points = vtk.vtkIdTypeArray()
        points.InsertNextValue(9)
        selection = vtk.vtkCollection()
        selection.AddItem(points)
        widget.onProfilePointSelected(ids, selection)
        self.assertEqual(int(widget.crossSectionsUi.planeSliderWidget.value), 9)
        nodes.planeNode.GetCenterWorld(center)
        np.testing.assert_allclose(center, CrossSectionViews.currentPlane(straightened, 9).center_RAS, atol=1e-6)
        # View X scrolled to plane 7: the slider and the plane in 3D follow.
        across.mrmlSliceNode().JumpSliceByOffsetting(0.0, 0.0, -7 * 2.0)
        self.assertEqual(int(widget.crossSectionsUi.planeSliderWidget.value), 7)
        nodes.planeNode.GetCenterWorld(center)
        np.testing.assert_allclose(center, CrossSectionViews.currentPlane(straightened, 7).center_RAS, atol=1e-6)
        # The panel left and shown again: view X is not followed meanwhile, and is again after (issue 23).
        slider = widget.crossSectionsUi.planeSliderWidget
        slicer.util.selectModule("Data")
        across.mrmlSliceNode().JumpSliceByOffsetting(0.0, 0.0, -3 * 2.0)
        self.assertEqual(int(slider.value), 7)
        slicer.util.selectModule("CurvedSections")
        self.assertEqual(int(slider.value), 3)  # where view X was scrolled meanwhile
        across.mrmlSliceNode().JumpSliceByOffsetting(0.0, 0.0, -4 * 2.0)
        self.assertEqual(int(slider.value), 4)
        nodes.planeNode.GetCenterWorld(center)
        np.testing.assert_allclose(center, CrossSectionViews.currentPlane(straightened, 4).center_RAS, atol=1e-6)
        # Computed again: the same nodes.
        count = slicer.mrmlScene.GetNumberOfNodes()
        widget.crossSectionsUi.computeCrossSectionsButton.click()
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), count)
        self.assertIs(p.outputStraightenedVolume, straightened)
        self.delayDisplay("Test passed")

    def test_TheRotationalSeriesPlaysInViewF(self):
        self.delayDisplay("Widget: the rotational series")
        import dataclasses

        import numpy as np
        widget, p, _curveNode = self._crossSectionsWidget()
        widget.ui.applyButton.click()  # the module's layout, with view F
        p.rotationCount = 4
        widget.crossSectionsUi.computeRotationsButton.click()
        series = p.outputRotationSeries
        self.assertEqual(CrossSectionViews.rotationsDeg(series), [0.0, 45.0, 90.0, 135.0])
        flattenedSlice = widget._flattenedSliceNode()
        # Fitted (FitSliceToAll centres the view on the series) and still at the slider's rotation 0.
        self.assertAlmostEqual(flattenedSlice.GetSliceToRAS().GetElement(2, 3), 0.0, delta=0.1 * p.stepMm)
        widget.crossSectionsUi.playRotationsButton.checked = True
        self.assertTrue(self._waitFor(lambda: int(widget.crossSectionsUi.rotationSliderWidget.value) == 2, 5.0))
        self.assertEqual(slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(flattenedSlice).GetBackgroundVolumeID(),
                         series.GetID())
        self.assertAlmostEqual(flattenedSlice.GetSliceToRAS().GetElement(2, 3), -2 * p.stepMm, delta=0.6 * p.stepMm)
        widget.crossSectionsUi.playRotationsButton.checked = False
        value = widget.crossSectionsUi.rotationSliderWidget.value
        slicer.app.processEvents()
        self.assertFalse(widget._playTimer.isActive())
        self.assertEqual(widget.crossSectionsUi.rotationSliderWidget.value, value)
        self.assertIn("90.0", widget.crossSectionsUi.rotationLabel.text)
        # A click in F now maps through rotation 2's own section (90 degrees): the point a ruled section computed on
        # its own at 90 degrees has there, 10 mm along the ruling; the flattened section (0 degrees) is off it there or
        # elsewhere.
        reference = widget.logic.sectionLogic().computeRuledSection(
            p.inputVolume, p.inputCurve, dataclasses.replace(WidgetSupport.ruledSectionParameters(p), rotationDeg=90.0))
        referenceNode = reference.outputs.flattenedVolumeNode
        column = reference.image.shape[1] // 2
        row = int(round(reference.grid.directrixRows[column])) + 10
        x, y, _z = (mrml.ijkToRasMatrix(referenceNode) @ np.array([column, row, 0.0, 1.0]))[:3]
        clicked = np.array([x, y, flattenedSlice.GetSliceToRAS().GetElement(2, 3)])  # on rotation 2's slice
        expected = WidgetSupport.flattenedPointToPatient(referenceNode, (x, y, 0.0)).point_RAS
        self.assertIsNotNone(expected)
        np.testing.assert_allclose(widget.jumpToFlattenedPoint(clicked), expected, atol=1e-3)
        np.testing.assert_allclose(slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode").GetCrosshairRAS(),
                                   expected, atol=1e-3)
        self.assertIn("rotation 90.0 degrees", widget.ui.cursorLabel.text)
        onFlattened = WidgetSupport.flattenedPointToPatient(p.outputFlattenedVolume, clicked).point_RAS
        self.assertTrue(onFlattened is None or np.linalg.norm(onFlattened - expected) > 5.0)
        self.delayDisplay("Test passed")

    def test_AComputationThatTurnsOutLongShowsTheProgressDialog(self):
        self.delayDisplay("Busy: the dialog from 0.5 s")
        clock = [0.0]
        made = []

        def factory(dialog, message):
            made.append(dialog)
            return lambda fraction, stage: None

        with BusyIndicator("Computing", False, factory, clock=lambda: clock[0]) as busy:
            busy.progress(0.1, "first")
            self.assertIsNone(busy.dialog)  # 0 s: the wait cursor only
            self.assertIsNotNone(qt.QApplication.overrideCursor())
            clock[0] = 0.6
            busy.progress(0.5, "second")
            self.assertIsNotNone(busy.dialog)  # past 0.5 s: the dialog, with its Cancel button
            self.assertTrue(busy.dialog.visible)
            self.assertEqual(len(made), 1)
        self.assertFalse(busy.dialog.visible)
        self.delayDisplay("Test passed")

    def test_ChangesAndClicksDuringAComputationAreComputedAfterIt(self):
        self.delayDisplay("Widget: nothing is lost during a computation")
        widget, p, curveNode = self._ruledWidget(autoUpdate=True)
        widget.ui.applyButton.click()
        count = widget.computationCount
        original = widget._progressCallback

        def meddling(progressDialog, message):
            callback = original(progressDialog, message)

            def progress(fraction, stage):
                if fraction == 0.0:
                    p.rotationDeg = p.rotationDeg + 15.0  # a change meanwhile
                    widget.ui.applyButton.click()  # and a click: queued, not dropped
                callback(fraction, stage)

            return progress

        widget._progressCallback = meddling
        widget.autoUpdatePolicy.lastSeconds = 10.0  # the next one shows the dialog (and handles events)
        try:
            widget.ui.applyButton.click()
        finally:
            del widget._progressCallback
        self.assertEqual(widget.computationCount, count + 1)
        self.assertTrue(self._waitFor(lambda: widget.computationCount >= count + 2, 10.0))
        self.assertEqual(widget._lastComputeKey, WidgetSupport.computeKey(p))  # the change was computed
        self.delayDisplay("Test passed")
