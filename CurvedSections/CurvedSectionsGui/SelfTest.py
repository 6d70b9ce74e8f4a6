"""The Slicer self-test: runs the logic and drives the widget on the library's phantom (no network access).

Registered with slicer_add_python_unittest(SCRIPT CurvedSections.py) through the module file, which
imports CurvedSectionsTest (unittest finds the TestCase classes of that module), and run by the module's
Reload and Test button (ScriptedLoadableModule.runTest looks CurvedSectionsTest up there too).
"""

import time

import vtk

import slicer
from slicer.ScriptedLoadableModule import ScriptedLoadableModuleTest

from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.Errors import CurvedSectionsError

from .ModuleLogic import CurvedSectionsLogic
from .Parameters import SectionType
from .Computing import LONG_COMPUTATION_SECONDS
from .SelfTestCrossSections import CrossSectionsSelfTestMixin
from .SelfTestSegmentationCurves import SegmentationCurvesSelfTestMixin


#
# CurvedSectionsTest
#


class CurvedSectionsTest(ScriptedLoadableModuleTest, CrossSectionsSelfTestMixin, SegmentationCurvesSelfTestMixin):
    """Runs the logic and drives the widget on the library's synthetic phantom (no network access)."""

    _phantomCache = None  # built once, it takes a few seconds

    def setUp(self):
        slicer.mrmlScene.Clear()

    def runTest(self):
        for test in (self.test_PanoramicOfThePlanarDentalArchHasTheExpectedSize,
                     self.test_SectionAlongTheAortaIsBrightOnTheCurve,
                     self.test_MovingAControlPointChangesTheSection,
                     self.test_BadInputRaisesAReadableError,
                     self.test_WidgetAppliesAndReusesItsOutputs,
                     self.test_WidgetAutoUpdatesOnceAfterABurstOfPointMoves,
                     self.test_WidgetComputesAFreeformSectionThroughThreeOrderedCurves,
                     self.test_DraggingAPointShowsFreeformPreviewsThenTheFullSection,
                     self.test_ClickInTheFlattenedViewJumpsTheSliceViewsToIts3DPoint,
                     self.test_MarkupsPlacedOnTheFlattenedViewAreMeasured,
                     self.test_WidgetShowsErrorsInThePanel,
                     self.test_CancelInTheProgressDialogLeavesTheSceneAsItWas,
                     self.test_WidgetMadeWithoutAParentIsSetUp,
                     self.test_LeavingTheModuleStopsViewFAndComingBackRecomputesEditsMadeMeanwhile,
                     self.test_ViewsOfAnotherLayoutShowTheCurveHiddenInViewF,
                     self.test_PreselectionSkipsTheModulesOwnNodes,
                     self.test_CrossSectionsOfTheAortaShowTheStraightenedVolumeThePlaneAndTheProfile,
                     self.test_TheRotationalSeriesPlaysInViewF,
                     self.test_AComputationThatTurnsOutLongShowsTheProgressDialog,
                     self.test_ChangesAndClicksDuringAComputationAreComputedAfterIt,
                     self.test_CurveFromSegmentationAndUndo):
            self.setUp()
            test()

    # --- Helpers ---------------------------------------------------------------------------

    @staticmethod
    def _getPhantom():
        from CurvedSectionsLib.Phantom import makePhantom

        if CurvedSectionsTest._phantomCache is None:
            CurvedSectionsTest._phantomCache = makePhantom()
        return CurvedSectionsTest._phantomCache

    def _phantomScene(self, curveName):
        phantom = self._getPhantom()
        volumeNode = slicer.util.addVolumeFromArray(phantom.array_KJI, ijkToRAS=phantom.ijkToRas,
                                                    name="CurvedSectionsPhantom")
        points = phantom.aortaControlPoints_RAS if curveName == "Aorta" else phantom.dentalArchControlPoints_RAS
        curveNode = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", curveName)
        slicer.util.updateMarkupsControlPointsFromArray(curveNode, points)
        return volumeNode, curveNode

    def _aortaTreeScene(self):
        """The phantom and the demo's three free-form curves across the aortic arch and its branches."""
        from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS

        volumeNode, _unused = self._phantomScene("Aorta")
        curves = []
        for name, points in zip(("arch", "branches lower", "branches upper"),
                                aortaTreeBoundaryCurves_RAS(self._getPhantom())):
            curve = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", name)
            slicer.util.updateMarkupsControlPointsFromArray(curve, points)
            curves.append(curve)
        return volumeNode, curves

    def _widget(self):
        slicer.util.selectModule("CurvedSections")
        widget = slicer.modules.curvedsections.widgetRepresentation().self()
        widget.initializeParameterNode()
        return widget

    def _ruledWidget(self, autoUpdate=False):
        volumeNode, curveNode = self._phantomScene("Aorta")
        widget = self._widget()
        p = widget._parameterNode
        p.inputVolume, p.sectionType, p.inputCurve = volumeNode, SectionType.ruled, curveNode
        p.stepMm, p.halfWidthMm, p.autoUpdate = 1.0, 30.0, autoUpdate
        return widget, p, curveNode

    @staticmethod
    def _waitFor(condition, timeoutSeconds=20.0):
        deadline = time.time() + timeoutSeconds
        while time.time() < deadline:
            slicer.app.processEvents()
            if condition():
                return True
            time.sleep(0.01)
        return False

    @staticmethod
    def _flattenedArray(p):
        return slicer.util.arrayFromVolume(p.outputFlattenedVolume).copy()

    def _assertNodeHoldsTheImage(self, result):
        import numpy as np

        array = slicer.util.arrayFromVolume(result.outputs.flattenedVolumeNode)
        self.assertEqual(array.shape, (1,) + result.image.shape)  # one slice, rows x columns
        np.testing.assert_allclose(array[0], result.image)
        self.assertGreater(result.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints(), 0)

    # --- Logic -----------------------------------------------------------------------------

    def test_PanoramicOfThePlanarDentalArchHasTheExpectedSize(self):
        self.delayDisplay("Panoramic section of the dental arch")
        import numpy as np

        volumeNode, curveNode = self._phantomScene("DentalArch")
        halfWidthMm, stepMm = 20.0, 0.5
        result = CurvedSectionsLogic().process(volumeNode, curveNode, halfWidthMm=halfWidthMm, stepMm=stepMm)
        self._assertNodeHoldsTheImage(result)
        # A planar curve with the default ruling: rows run from -halfWidth to +halfWidth (odd count,
        # the curve on the middle row), columns every step of arc length along the curve.
        rows, columns = result.image.shape
        self.assertEqual(rows, 2 * int(halfWidthMm // stepMm) + 1)
        self.assertAlmostEqual(columns, curveNode.GetCurveLengthWorld() // stepMm + 1, delta=1)
        np.testing.assert_allclose(result.grid.directrixRows, rows // 2, atol=1e-6)
        self.assertEqual(result.outputs.flattenedVolumeNode.GetSpacing()[:2], (stepMm, stepMm))
        self.delayDisplay("Test passed")

    def test_SectionAlongTheAortaIsBrightOnTheCurve(self):
        self.delayDisplay("Section along the phantom aorta")
        import numpy as np

        volumeNode, curveNode = self._phantomScene("Aorta")
        halfWidthMm, stepMm = 40.0, 1.0
        result = CurvedSectionsLogic().process(volumeNode, curveNode, halfWidthMm=halfWidthMm, stepMm=stepMm)
        self._assertNodeHoldsTheImage(result)
        rows, columns = result.image.shape
        # The curve is not planar: it runs up and down the image, which is therefore taller than
        # 2 * halfWidth and no longer than the curve.
        self.assertGreaterEqual(rows, 2 * int(halfWidthMm // stepMm) + 1)
        self.assertLessEqual(columns, curveNode.GetCurveLengthWorld() // stepMm + 2)
        curveRows = np.rint(result.grid.directrixRows).astype(int)
        self.assertEqual(curveRows.shape, (columns,))
        onCurve = result.image[curveRows, np.arange(columns)]
        # Contrast-filled lumen is 300 HU, surrounding tissue 40 HU.
        self.assertGreater(np.count_nonzero(onCurve > 200) / columns, 0.8)
        self.delayDisplay("Test passed")

    def test_MovingAControlPointChangesTheSection(self):
        self.delayDisplay("Moving a control point and recomputing")
        import numpy as np

        volumeNode, curveNode = self._phantomScene("Aorta")
        logic = CurvedSectionsLogic()
        first = logic.process(volumeNode, curveNode)
        before = first.image.copy()

        index = curveNode.GetNumberOfControlPoints() // 2
        position = np.array(curveNode.GetNthControlPointPosition(index))
        curveNode.SetNthControlPointPosition(index, *(position + [0.0, 25.0, 0.0]))
        again = logic.process(volumeNode, curveNode, outputSurfaceModel=first.outputs.surfaceModelNode,
                              outputFlattenedVolume=first.outputs.flattenedVolumeNode)

        self._assertNodeHoldsTheImage(again)
        for name in ("surfaceModelNode", "flattenedVolumeNode", "mappingVolumeNode"):
            self.assertEqual(getattr(again.outputs, name).GetID(), getattr(first.outputs, name).GetID(),
                             f"{name} was not reused")
        self.assertTrue(before.shape != again.image.shape or not np.array_equal(before, again.image))
        self.delayDisplay("Test passed")

    def test_BadInputRaisesAReadableError(self):
        volumeNode, curveNode = self._phantomScene("Aorta")
        curveNode.RemoveAllControlPoints()
        curveNode.AddControlPoint(0.0, 0.0, 0.0)
        nodesBefore = slicer.mrmlScene.GetNumberOfNodes()
        with self.assertRaises(CurvedSectionsError) as context:
            CurvedSectionsLogic().process(volumeNode, curveNode, showResult=False)
        self.assertIn("control point", str(context.exception))
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), nodesBefore)
        self.delayDisplay("Test passed")

    # --- Widget ----------------------------------------------------------------------------

    def test_WidgetAppliesAndReusesItsOutputs(self):
        self.delayDisplay("Widget: Apply, then Apply again with another rotation")
        import numpy as np

        widget, p, curveNode = self._ruledWidget()
        self.assertTrue(widget.ui.applyButton.enabled)
        widget.ui.applyButton.click()
        self.assertIsNotNone(p.outputFlattenedVolume, widget.ui.statusLabel.text)
        self.assertIsNotNone(p.outputSurfaceModel)
        first = self._flattenedArray(p)
        ids = (p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID())
        nodes = slicer.mrmlScene.GetNumberOfNodes()
        # The layout shows the flattened image in view F, curves as tubes.
        self.assertEqual(slicer.app.layoutManager().layout, widget.logic.registerLayout())
        flattenedSlice = WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)
        compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(flattenedSlice)
        self.assertEqual(compositeNode.GetBackgroundVolumeID(), p.outputFlattenedVolume.GetID())
        self.assertEqual(curveNode.GetDisplayNode().GetCurveLineSizeMode(), slicer.vtkMRMLMarkupsDisplayNode.UseLineDiameter)
        self.assertNotIn(flattenedSlice.GetID(), curveNode.GetDisplayNode().GetViewNodeIDs())

        p.rotationDeg = 30.0
        self.assertEqual(widget.ui.rotationSliderWidget.value, 30.0)  # the .ui is bound to the parameter node
        widget.ui.applyButton.click()
        self.assertEqual((p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID()), ids)
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), nodes)
        again = self._flattenedArray(p)
        self.assertTrue(first.shape != again.shape or not np.array_equal(first, again))
        self.delayDisplay("Test passed")

    def test_WidgetAutoUpdatesOnceAfterABurstOfPointMoves(self):
        self.delayDisplay("Widget: auto-update after moving a control point")
        import numpy as np

        widget, p, curveNode = self._ruledWidget(autoUpdate=True)
        widget.ui.applyButton.click()
        before = self._flattenedArray(p)
        ids = (p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID())
        count = widget.computationCount
        index = curveNode.GetNumberOfControlPoints() // 2
        position = np.array(curveNode.GetNthControlPointPosition(index))
        for step in range(1, 6):  # five moves in a burst, as while dragging
            curveNode.SetNthControlPointPosition(index, *(position + [0.0, 5.0 * step, 0.0]))
        self.assertEqual(widget.computationCount, count, "recomputed before the coalescing delay")
        self.assertTrue(self._waitFor(lambda: widget.computationCount > count), "no auto-update")
        slicer.app.processEvents()
        time.sleep(2 * WidgetSupport.AUTO_UPDATE_DELAY_MS / 1000)
        slicer.app.processEvents()
        self.assertEqual(widget.computationCount, count + 1, "the burst was not coalesced into one update")
        self.assertEqual((p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID()), ids)
        after = self._flattenedArray(p)
        self.assertTrue(before.shape != after.shape or not np.array_equal(before, after))

        # A parameter change auto-updates too; with auto-update off nothing recomputes.
        count = widget.computationCount
        p.halfWidthMm = 20.0
        self.assertTrue(self._waitFor(lambda: widget.computationCount > count), "no auto-update for a parameter")
        p.autoUpdate = False
        count = widget.computationCount
        curveNode.SetNthControlPointPosition(index, *position)
        time.sleep(2 * WidgetSupport.AUTO_UPDATE_DELAY_MS / 1000)
        slicer.app.processEvents()
        self.assertEqual(widget.computationCount, count)
        self.delayDisplay("Test passed")

    def test_WidgetComputesAFreeformSectionThroughThreeOrderedCurves(self):
        self.delayDisplay("Widget: free-form section through three curves")
        volumeNode, curves = self._aortaTreeScene()
        arch, lower, upper = curves
        widget = self._widget()
        p = widget._parameterNode
        p.inputVolume, p.sectionType, p.stepMm, p.autoUpdate = volumeNode, SectionType.freeform, 1.0, False
        self.assertFalse(widget.ui.applyButton.enabled)  # no curves yet
        for curve in (upper, arch, lower):  # added out of order, then reordered with the buttons
            widget.ui.freeformCurveToAddSelector.setCurrentNode(curve)
            widget.ui.addFreeformCurveButton.click()
        self.assertEqual(list(p.inputCurves), [upper, arch, lower])
        self.assertEqual(widget.ui.freeformCurvesListWidget.count, 3)
        widget.ui.freeformCurvesListWidget.setCurrentRow(1)
        widget.ui.moveFreeformCurveUpButton.click()  # arch, upper, lower
        widget.ui.freeformCurvesListWidget.setCurrentRow(2)
        widget.ui.moveFreeformCurveUpButton.click()  # arch, lower, upper
        self.assertEqual(list(p.inputCurves), [arch, lower, upper])
        self.assertEqual(widget.ui.curvePlaceWidget.currentNode(), lower)  # the selected curve

        widget.ui.applyButton.click()
        self.assertIsNotNone(p.outputFlattenedVolume, widget.ui.statusLabel.text)
        self.assertIn("3", widget.ui.statusLabel.text)
        self.assertEqual(p.outputFlattenedVolume.GetAttribute("CurvedSections.SectionType"), "freeform")
        self.assertIsNotNone(p.outputGridOverlay)
        self.assertIsNotNone(p.outputDistortionMap)
        self.assertEqual(slicer.util.arrayFromVolume(p.outputGridOverlay).shape,
                         slicer.util.arrayFromVolume(p.outputFlattenedVolume).shape)
        flattenedSlice = WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)
        self.assertEqual(slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(flattenedSlice).GetLabelVolumeID(),
                         p.outputGridOverlay.GetID())
        # The distortion overlay: the angular distortion in colour as view F's foreground, gone again with "none"
        compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(flattenedSlice)
        self.assertIsNone(compositeNode.GetForegroundVolumeID())
        widget.ui.distortionOverlayComboBox.setCurrentIndex(1)
        self.assertEqual(p.distortionOverlay.value, "angularDistortion")
        overlay = p.outputDistortionMap.GetNodeReference(WidgetSupport.DISTORTION_OVERLAY_REFERENCE_ROLE)
        self.assertIsNotNone(overlay)
        self.assertEqual(compositeNode.GetForegroundVolumeID(), overlay.GetID())
        self.assertEqual(slicer.util.arrayFromVolume(overlay).shape,
                         slicer.util.arrayFromVolume(p.outputFlattenedVolume).shape)
        widget.ui.distortionOverlayComboBox.setCurrentIndex(0)
        self.assertIsNone(compositeNode.GetForegroundVolumeID())

        widget.ui.freeformCurvesListWidget.setCurrentRow(2)
        widget.ui.removeFreeformCurveButton.click()
        self.assertEqual(list(p.inputCurves), [arch, lower])
        widget.ui.freeformCurvesListWidget.setCurrentRow(1)
        widget.ui.removeFreeformCurveButton.click()
        self.assertFalse(widget.ui.applyButton.enabled)  # one curve is not enough
        self.delayDisplay("Test passed")

    def test_DraggingAPointShowsFreeformPreviewsThenTheFullSection(self):
        self.delayDisplay("Widget: free-form previews while a control point is dragged")
        import json

        import numpy as np
        from CurvedSectionsLib.Logic import PARAMETERS_ATTRIBUTE

        volumeNode, curves = self._aortaTreeScene()
        widget = self._widget()
        p = widget._parameterNode
        p.inputVolume, p.sectionType, p.stepMm, p.autoUpdate = volumeNode, SectionType.freeform, 1.0, True
        for curve in curves:
            widget.ui.freeformCurveToAddSelector.setCurrentNode(curve)
            widget.ui.addFreeformCurveButton.click()
        widget.ui.applyButton.click()

        def preview():
            return json.loads(p.outputFlattenedVolume.GetAttribute(PARAMETERS_ATTRIBUTE))["preview"]
        self.assertFalse(preview())
        dragged = curves[1]
        position = np.array(dragged.GetNthControlPointPosition(1))
        count = widget.computationCount
        dragged.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent)
        for step in range(1, 4):
            dragged.SetNthControlPointPosition(1, *(position + [0.0, 0.0, 0.5 * step]))
            slicer.app.processEvents()
        self.assertTrue(self._waitFor(lambda: widget.computationCount > count), "no update while dragging")
        self.assertTrue(preview(), "the update while dragging was not a preview")
        self.assertIn("preview", widget.ui.statusLabel.text)
        count = widget.computationCount
        dragged.InvokeEvent(slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent)
        self.assertTrue(self._waitFor(lambda: widget.computationCount > count), "no full section after the drag")
        self.assertFalse(preview())
        self.delayDisplay("Test passed")

    def test_ClickInTheFlattenedViewJumpsTheSliceViewsToIts3DPoint(self):
        self.delayDisplay("Widget: click in the flattened view")
        import numpy as np

        widget, p, _unused = self._ruledWidget()
        widget.ui.applyButton.click()
        slicer.app.processEvents()
        flattened = p.outputFlattenedVolume
        sliceWidget = slicer.app.layoutManager().sliceWidget(WidgetSupport.FLATTENED_VIEW_NAME)
        self.assertIsNotNone(sliceWidget)
        sliceNode = sliceWidget.mrmlSliceNode()
        mapping = Measurement.flattenedMapping(flattened)
        rows, columns = mapping.shape[:2]
        self.assertTrue(np.all(np.isfinite(mapping[rows // 2, columns // 3])))  # the pixel clicked is on the surface
        x, y = self._clickInFlattenedView(flattened)
        clicked_RAS = WidgetSupport.displayToWorld(sliceNode, x, y)
        expected = WidgetSupport.flattenedPointToPatient(flattened, clicked_RAS).point_RAS
        self.assertIsNotNone(expected)

        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        np.testing.assert_allclose(crosshairNode.GetCrosshairRAS(), expected, atol=1e-3)
        for name in WidgetSupport.PATIENT_SLICE_VIEW_NAMES:  # each patient view passes through the point
            sliceToRas = WidgetSupport.sliceNodeByName(slicer.mrmlScene, name).GetSliceToRAS()
            normal = np.array([sliceToRas.GetElement(row, 2) for row in range(3)])
            origin = np.array([sliceToRas.GetElement(row, 3) for row in range(3)])
            self.assertAlmostEqual(float(normal @ (expected - origin)), 0.0, delta=1.0)
        self.assertIn("R ", widget.ui.cursorLabel.text)
        self.delayDisplay("Test passed")

    def test_MarkupsPlacedOnTheFlattenedViewAreMeasured(self):
        self.delayDisplay("Widget: measuring on the flattened view")
        widget, p, _unused = self._ruledWidget()
        widget.ui.applyButton.click()
        flattened = p.outputFlattenedVolume
        rows, columns = slicer.util.arrayFromVolume(flattened).shape[1:]
        line = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "On F")
        for world in Measurement.pixelsToFlattenedWorld(flattened, [[columns * 0.2, rows // 2], [columns * 0.5, rows // 2]]):
            line.AddControlPoint(vtk.vtkVector3d(*world))
        widget.ui.measurementMarkupsSelector.setCurrentNode(line)
        widget.updateMeasurement()
        measured = Measurement.measureOnFlattened(flattened, line)
        self.assertIn(f"{measured['imageLengthMm']:.2f}", widget.ui.measurementResultLabel.text)
        self.assertIn(f"{measured['surfaceLengthMm']:.2f}", widget.ui.measurementResultLabel.text)
        flattenedSlice = WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)
        self.assertEqual(line.GetDisplayNode().GetViewNodeIDs(), (flattenedSlice.GetID(),))

        points = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "P")
        world = Measurement.pixelsToFlattenedWorld(flattened, [[columns // 2, rows // 2]])[0]
        points.AddControlPoint(vtk.vtkVector3d(*world))
        widget.ui.measurementMarkupsSelector.setCurrentNode(points)
        widget.updateMeasurement()
        point = WidgetSupport.flattenedPointToPatient(flattened, world).point_RAS
        self.assertIn(f"R {point[0]:.1f}", widget.ui.measurementResultLabel.text)
        nodes = slicer.mrmlScene.GetNumberOfNodes()
        widget.ui.mapMeasurementToPatientButton.click()
        self.assertGreater(slicer.mrmlScene.GetNumberOfNodes(), nodes)
        self.delayDisplay("Test passed")

    def test_WidgetShowsErrorsInThePanel(self):
        self.delayDisplay("Widget: errors are one readable message in the panel")
        widget, p, curveNode = self._ruledWidget()
        p.stepMm, p.halfWidthMm = 0.05, 500.0  # far over the largest image
        nodes = slicer.mrmlScene.GetNumberOfNodes()
        self.assertTrue(widget.ui.applyButton.enabled)
        widget.ui.applyButton.click()  # must not raise
        self.assertIn("pixels", widget.ui.statusLabel.text)  # the library's message: how large it would be
        self.assertIsNone(p.outputFlattenedVolume)
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), nodes)
        curveNode.RemoveAllControlPoints()
        curveNode.AddControlPoint(vtk.vtkVector3d(0.0, 0.0, 0.0))
        self.assertFalse(widget.ui.applyButton.enabled)
        self.assertIn(curveNode.GetName(), widget.ui.applyButton.toolTip)
        self.delayDisplay("Test passed")

    def test_CancelInTheProgressDialogLeavesTheSceneAsItWas(self):
        self.delayDisplay("Widget: Cancel in the progress dialog")
        import numpy as np

        widget, p, _unused = self._ruledWidget()
        widget.ui.applyButton.click()
        before = self._flattenedArray(p)
        ids = (p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID())
        nodes = slicer.mrmlScene.GetNumberOfNodes()
        count = widget.computationCount
        widget.autoUpdatePolicy.lastSeconds = 2 * LONG_COMPUTATION_SECONDS  # the next one shows the dialog
        stages = []
        original = widget._progressCallback

        def cancelling(progressDialog, message):
            callback = original(progressDialog, message)

            def progress(fraction, stage):
                stages.append(stage)
                progressDialog.cancel()  # what a click on its Cancel button does
                callback(fraction, stage)

            return progress

        widget._progressCallback = cancelling
        try:
            p.rotationDeg = 20.0
            widget.ui.applyButton.click()  # must not raise
        finally:
            del widget._progressCallback  # the class's own again
        self.assertEqual(len(stages), 1, stages)  # stopped at the first stage
        self.assertIn("Cancelled", widget.ui.statusLabel.text)
        self.assertEqual(widget.ui.statusLabel.styleSheet, "")  # not shown as an error
        self.assertEqual(widget.computationCount, count)
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), nodes)
        self.assertEqual((p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID()), ids)
        np.testing.assert_array_equal(self._flattenedArray(p), before)

        widget.ui.applyButton.click()  # not cancelled: computed with the new rotation
        self.assertEqual(widget.computationCount, count + 1)
        self.assertEqual((p.outputFlattenedVolume.GetID(), p.outputSurfaceModel.GetID()), ids)
        again = self._flattenedArray(p)
        self.assertTrue(before.shape != again.shape or not np.array_equal(before, again))
        self.delayDisplay("Test passed")

    # --- Panel life cycle ------------------------------------------------------------------

    def test_WidgetMadeWithoutAParentIsSetUp(self):
        self.delayDisplay("Widget: made without a parent")
        from .Widget import CurvedSectionsWidget

        widget = CurvedSectionsWidget()  # ScriptedLoadableModuleWidget.__init__ calls setup() itself
        try:
            self.assertIsNotNone(widget.logic)
            self.assertIsNotNone(widget._parameterNode)
            # The observers setup() added are still there (VTKObservationMixin is initialized once).
            self.assertTrue(widget.hasObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent,
                                               widget.onSceneStartClose))
            self.assertTrue(widget._isShown())
        finally:
            widget.cleanup()
            widget.parent.deleteLater()
        self.delayDisplay("Test passed")

    def _clickInFlattenedView(self, flattened):
        """Clicks view F on the pixel a third across and halfway down the flattened image; returns where (display
        coordinates of the view)."""
        import numpy as np

        sliceWidget = slicer.app.layoutManager().sliceWidget(WidgetSupport.FLATTENED_VIEW_NAME)
        mapping = Measurement.flattenedMapping(flattened)
        rows, columns = mapping.shape[:2]
        world = Measurement.pixelsToFlattenedWorld(flattened, [[columns // 3, rows // 2]])[0]
        x, y = np.rint(WidgetSupport.worldToDisplay(sliceWidget.mrmlSliceNode(), world))
        interactionNode = slicer.app.applicationLogic().GetInteractionNode()
        interactionNode.SetCurrentInteractionMode(interactionNode.ViewTransform)
        interactor = sliceWidget.sliceView().interactor()
        interactor.SetEventPosition(int(x), int(y))
        interactor.InvokeEvent(vtk.vtkCommand.LeftButtonPressEvent)
        interactor.InvokeEvent(vtk.vtkCommand.LeftButtonReleaseEvent)
        slicer.app.processEvents()
        return x, y

    def test_LeavingTheModuleStopsViewFAndComingBackRecomputesEditsMadeMeanwhile(self):
        self.delayDisplay("Widget: another module shown, then the module again")
        import numpy as np

        widget, p, curveNode = self._ruledWidget(autoUpdate=True)
        widget.ui.applyButton.click()
        wrapper = widget._parameterNode
        self.assertTrue(widget._flattenedViewLink.observing)
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        crosshairNode.SetCrosshairRAS(0.0, 0.0, 0.0)
        count = widget.computationCount
        slicer.util.selectModule("Data")
        self.assertFalse(widget._flattenedViewLink.observing)
        self._clickInFlattenedView(p.outputFlattenedVolume)  # with another module shown: moves nothing
        np.testing.assert_allclose(crosshairNode.GetCrosshairRAS(), [0.0, 0.0, 0.0])
        index = curveNode.GetNumberOfControlPoints() // 2
        position = np.array(curveNode.GetNthControlPointPosition(index))
        curveNode.SetNthControlPointPosition(index, *(position + [0.0, 8.0, 0.0]))  # as in the Markups module
        time.sleep(2 * WidgetSupport.AUTO_UPDATE_DELAY_MS / 1000)
        slicer.app.processEvents()
        self.assertEqual(widget.computationCount, count, "recomputed while another module was shown")

        slicer.util.selectModule("CurvedSections")
        self.assertIs(widget._parameterNode, wrapper)  # the same wrapper, connected once
        self.assertEqual(len(wrapper._parameterGUIs), 1)
        self.assertTrue(widget._flattenedViewLink.observing)
        self.assertTrue(self._waitFor(lambda: widget.computationCount > count), "the edit made meanwhile was lost")
        self._clickInFlattenedView(p.outputFlattenedVolume)
        self.assertGreater(np.linalg.norm(crosshairNode.GetCrosshairRAS()), 0.0)  # clicks in F work again
        count = widget.computationCount
        slicer.util.selectModule("Data")
        slicer.util.selectModule("CurvedSections")  # nothing changed: nothing recomputes
        time.sleep(2 * WidgetSupport.AUTO_UPDATE_DELAY_MS / 1000)
        slicer.app.processEvents()
        self.assertEqual(widget.computationCount, count)
        self.delayDisplay("Test passed")

    def test_ViewsOfAnotherLayoutShowTheCurveHiddenInViewF(self):
        self.delayDisplay("Widget: a layout with more views shows the curves hidden in view F")
        widget, p, curveNode = self._ruledWidget()
        widget.ui.applyButton.click()
        layoutManager = slicer.app.layoutManager()
        moduleLayout = layoutManager.layout
        flattenedSlice = WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)
        try:
            layoutManager.setLayout(slicer.vtkMRMLLayoutNode.SlicerLayoutThreeOverThreeView)
            slicer.app.processEvents()
            added = WidgetSupport.sliceNodeByName(slicer.mrmlScene, "Red+")
            self.assertIsNotNone(added)
            for node in (curveNode, p.outputSurfaceModel):
                shown = node.GetDisplayNode().GetViewNodeIDs()
                self.assertIn(added.GetID(), shown)
                self.assertNotIn(flattenedSlice.GetID(), shown)
        finally:
            layoutManager.setLayout(moduleLayout)
        self.delayDisplay("Test passed")

    def test_PreselectionSkipsTheModulesOwnNodes(self):
        self.delayDisplay("Widget: preselection skips the module's outputs and closed curves")
        widget, p, curveNode = self._ruledWidget()
        widget.ui.applyButton.click()
        volumeNode = p.inputVolume
        closed = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsClosedCurveNode", "closed")
        slicer.util.updateMarkupsControlPointsFromArray(closed, slicer.util.arrayFromMarkupsControlPoints(curveNode))
        slicer.mrmlScene.RemoveNode(volumeNode)
        slicer.mrmlScene.RemoveNode(curveNode)
        volumeNode, curveNode = self._phantomScene("Aorta")  # added after the outputs and the closed curve
        p.inputVolume, p.inputCurve = None, None
        widget.initializeParameterNode()
        self.assertEqual(p.inputVolume, volumeNode)
        self.assertEqual(p.inputCurve, curveNode)
        self.delayDisplay("Test passed")
