"""The Cross-sections part of the module panel (a mixin of CurvedSectionsWidget: it uses the panel's parameter node
and helpers), built in code below the .ui's sections: cross-sections along the curve (the straightened volume in
its own views, the current plane in 3D, the table and the lumen profile in a plot view, where a click jumps to that
plane), and the rotational series of the ruled section played in view F. What it does with MRML nodes is in
CurvedSectionsLib.views.CrossSectionViews (tested without Slicer)."""

import logging
import traceback
import types

import ctk
import qt
import vtk

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.Errors import CurvedSectionsError, SectionCancelled
from CurvedSectionsLib.views import CrossSectionViews, WidgetSupport

from .Busy import BusyIndicator
from .Parameters import LumenSource

# The widgets built here and bound to the parameter node by connectGui (their SlicerParameterName):
# parameter -> (widget name, class). Testing/test_SlicerModuleFiles.py checks them against the parameter node.
CODE_BOUND_WIDGETS = {
    "crossSectionSpacingMm": ("crossSectionSpacingSpinBox", "QDoubleSpinBox"),
    "crossSectionSizeMm": ("crossSectionSizeSpinBox", "QDoubleSpinBox"),
    "crossSectionStepMm": ("crossSectionStepSpinBox", "QDoubleSpinBox"),
    "lumenSource": ("lumenSourceComboBox", "QComboBox"),
    "lumenThresholdHu": ("lumenThresholdSpinBox", "QDoubleSpinBox"),
    "rotationCount": ("rotationCountSpinBox", "QSpinBox"),
    "outputStraightenedVolume": ("straightenedVolumeSelector", "qMRMLNodeComboBox"),
    "outputRotationSeries": ("rotationSeriesSelector", "qMRMLNodeComboBox"),
}
# Playing a rotational series: one rotation every this many ms.
PLAY_INTERVAL_MS = 300


class CrossSectionsPanelMixin:
    """The Cross-sections section: its widgets (self.crossSectionsUi), Compute, the current plane, the plot's clicks,
    and the rotational series with Play/Stop."""

    # --- Building ----------------------------------------------------------------------------------------

    def _setupCrossSectionsPanel(self, uiWidget) -> None:
        """Builds the section and inserts it below the status label of the .ui (before its final spacer)."""
        w = self.crossSectionsUi = types.SimpleNamespace()
        button = ctk.ctkCollapsibleButton()
        button.text = _("Cross-sections and rotational series")
        button.collapsed = True
        form = qt.QFormLayout(button)
        w.crossSectionSpacingSpinBox = self._spinBox(_("Spacing between the planes along the curve (0: the step, "
                                                       "which makes the stack the straightened volume)"))
        w.crossSectionSpacingSpinBox.specialValueText = _("the step")
        w.crossSectionSizeSpinBox = self._spinBox(_("Side of each square plane; the curve at its centre"))
        w.crossSectionStepSpinBox = self._spinBox(_("Pixel size in the planes"))
        w.lumenSourceComboBox = qt.QComboBox()
        w.lumenSourceComboBox.toolTip = _("Where the lumen area and diameters of each plane come from")
        w.lumenSegmentSelector = slicer.qMRMLSegmentSelectorWidget()
        w.lumenSegmentSelector.toolTip = _("The segment of the lumen (the region of it at each plane's centre)")
        w.lumenSegmentSelector.setMRMLScene(slicer.mrmlScene)
        w.lumenThresholdSpinBox = self._spinBox(_("The lumen: the region at or above this intensity around the "
                                                  "curve"), suffix=" HU")
        w.straightenedVolumeSelector = self._outputSelector(_("The straightened volume (made by the first Compute)"))
        w.computeCrossSectionsButton = qt.QPushButton(_("Compute cross-sections"))
        w.planeSliderWidget = ctk.ctkSliderWidget()
        w.planeSliderWidget.decimals = 0
        w.planeSliderWidget.singleStep = 1
        w.planeSliderWidget.toolTip = _("The plane shown in the 3D view and in view X (a click on the profile "
                                        "chooses it too)")
        w.planeLabel = qt.QLabel()
        w.rotationCountSpinBox = qt.QSpinBox()
        w.rotationCountSpinBox.toolTip = _("Ruled sections of the series, at rotations spread over 180 degrees")
        w.rotationSeriesSelector = self._outputSelector(_("The rotational series (made by the first Compute)"))
        w.computeRotationsButton = qt.QPushButton(_("Compute rotations"))
        w.rotationSliderWidget = ctk.ctkSliderWidget()
        w.rotationSliderWidget.decimals = 0
        w.rotationSliderWidget.singleStep = 1
        w.playRotationsButton = qt.QPushButton(_("Play"))
        w.playRotationsButton.checkable = True
        w.rotationLabel = qt.QLabel()
        w.crossSectionsStatusLabel = qt.QLabel()
        w.crossSectionsStatusLabel.wordWrap = True
        for parameter, (name, _className) in CODE_BOUND_WIDGETS.items():
            getattr(w, name).setProperty("SlicerParameterName", parameter)
        for label, widget in ((_("Spacing:"), w.crossSectionSpacingSpinBox), (_("Size:"), w.crossSectionSizeSpinBox),
                              (_("Step:"), w.crossSectionStepSpinBox), (_("Lumen:"), w.lumenSourceComboBox),
                              (_("Segment:"), w.lumenSegmentSelector), (_("Threshold:"), w.lumenThresholdSpinBox),
                              (_("Straightened volume:"), w.straightenedVolumeSelector),
                              ("", w.computeCrossSectionsButton), (_("Plane:"), w.planeSliderWidget),
                              ("", w.planeLabel), (_("Rotations:"), w.rotationCountSpinBox),
                              (_("Rotational series:"), w.rotationSeriesSelector), ("", w.computeRotationsButton),
                              (_("Rotation:"), w.rotationSliderWidget), ("", w.playRotationsButton),
                              ("", w.rotationLabel), ("", w.crossSectionsStatusLabel)):
            form.addRow(label, widget)
        layout = uiWidget.layout()
        layout.insertWidget(layout.indexOf(self.ui.statusLabel) + 1, button)
        self._playTimer = qt.QTimer()
        self._playTimer.setInterval(PLAY_INTERVAL_MS)
        self._playTimer.connect("timeout()", self._onPlayTimeout)
        self._connectCrossSectionsPanel()
        self._updateCrossSectionsPanel()

    @staticmethod
    def _spinBox(toolTip: str, suffix: str = " mm"):
        spinBox = qt.QDoubleSpinBox()
        spinBox.decimals = 2
        spinBox.suffix = suffix
        spinBox.toolTip = toolTip
        return spinBox

    @staticmethod
    def _outputSelector(toolTip: str):
        selector = slicer.qMRMLNodeComboBox()
        selector.nodeTypes = ["vtkMRMLScalarVolumeNode"]
        selector.showChildNodeTypes = False
        selector.addEnabled = False
        selector.removeEnabled = False
        selector.noneEnabled = True
        selector.noneDisplay = _("Create new volume")
        selector.toolTip = toolTip
        selector.setMRMLScene(slicer.mrmlScene)
        return selector

    def _connectCrossSectionsPanel(self) -> None:
        w = self.crossSectionsUi
        w.computeCrossSectionsButton.connect("clicked(bool)", self.onComputeCrossSections)
        w.computeRotationsButton.connect("clicked(bool)", self.onComputeRotations)
        w.planeSliderWidget.connect("valueChanged(double)", self.onPlaneChanged)
        w.rotationSliderWidget.connect("valueChanged(double)", self.onRotationChanged)
        w.playRotationsButton.connect("toggled(bool)", self.onPlayRotations)
        w.lumenSegmentSelector.connect("currentNodeChanged(vtkMRMLNode*)", self._onLumenSegmentChanged)
        w.lumenSegmentSelector.connect("currentSegmentChanged(QString)", self._onLumenSegmentChanged)

    # --- State -------------------------------------------------------------------------------------------

    def _onLumenSegmentChanged(self, *unused) -> None:
        """The segment selector is bound in code (no connector of parameterNodeWrapper takes it)."""
        p = self._parameterNode
        if p is None or self._updatingCrossSectionsPanel:
            return
        selector = self.crossSectionsUi.lumenSegmentSelector
        with slicer.util.NodeModify(p.parameterNode):
            p.lumenSegmentation = selector.currentNode()
            p.lumenSegmentId = selector.currentSegmentID() or ""

    def _updateCrossSectionsPanel(self) -> None:
        """The panel from the parameter node: the lumen widgets of its source, the segment, the sliders' ranges."""
        w = getattr(self, "crossSectionsUi", None)
        p = self._parameterNode
        if w is None:
            return
        self._updatingCrossSectionsPanel = True
        try:
            source = p.lumenSource if p is not None else LumenSource.none
            w.lumenSegmentSelector.enabled = source == LumenSource.segment
            w.lumenThresholdSpinBox.enabled = source == LumenSource.threshold
            if p is not None and source == LumenSource.segment:
                if w.lumenSegmentSelector.currentNode() is not p.lumenSegmentation:
                    w.lumenSegmentSelector.setCurrentNode(p.lumenSegmentation)
                if p.lumenSegmentId and w.lumenSegmentSelector.currentSegmentID() != p.lumenSegmentId:
                    w.lumenSegmentSelector.setCurrentSegmentID(p.lumenSegmentId)
            canCompute = bool(p and p.inputVolume and p.inputCurve)
            w.computeCrossSectionsButton.enabled = canCompute
            w.computeRotationsButton.enabled = canCompute
            planes = CrossSectionViews.planeCount(p.outputStraightenedVolume) if p is not None else 0
            w.planeSliderWidget.enabled = planes > 0
            w.planeSliderWidget.maximum = max(planes - 1, 0)
            rotations = self._rotationCountShown()
            for widget in (w.rotationSliderWidget, w.playRotationsButton):
                widget.enabled = rotations > 0
            w.rotationSliderWidget.maximum = max(rotations - 1, 0)
        finally:
            self._updatingCrossSectionsPanel = False

    def _rotationCountShown(self) -> int:
        p = self._parameterNode
        node = p.outputRotationSeries if p is not None else None
        try:
            return len(CrossSectionViews.rotationsDeg(node)) if node is not None else 0
        except CurvedSectionsError:
            return 0

    def _crossSectionsMissingInput(self):
        p = self._parameterNode
        if p is None or p.inputVolume is None:
            return _("Select an input volume.")
        if p.inputCurve is None or p.inputCurve.GetNumberOfDefinedControlPoints() < 2:
            return _("Select the ruled section's curve (at least two control points): the planes follow it.")
        if p.lumenSource == LumenSource.segment and (p.lumenSegmentation is None or not p.lumenSegmentId):
            return _("Select the segment of the lumen.")
        return None

    def _showCrossSectionsStatus(self, text: str, error: bool = False) -> None:
        if error:
            logging.error(text)
        label = self.crossSectionsUi.crossSectionsStatusLabel
        label.text = text
        label.styleSheet = "color: #c0392b" if error else ""

    # --- Computing ---------------------------------------------------------------------------------------

    def _runBusy(self, message: str, compute, again):
        """compute(progress) shown as busy (Busy), one computation at a time; None after an error or a Cancel
        (said in the section's status label). During another computation, again() is queued to run after it."""
        if self._computing:
            self._queueAfterComputing(again)
            return None
        reason = self._crossSectionsMissingInput()
        if reason:
            self._showCrossSectionsStatus(reason, error=True)
            return None
        self._computing = True
        try:
            with BusyIndicator(message, True, self._progressCallback) as busy:
                return compute(busy.progress)
        except SectionCancelled:
            self._showCrossSectionsStatus(_("Cancelled: the outputs are as they were."))
        except CurvedSectionsError as error:
            self._showCrossSectionsStatus(_("Cannot compute: {message}").format(message=error), error=True)
        except Exception as error:
            logging.exception("Cross-sections failed")
            text = _("Failed to compute: {message}").format(message=error)
            self._showCrossSectionsStatus(text, error=True)
            slicer.util.errorDisplay(text, detailedText=traceback.format_exc())
        finally:
            self._computing = False
            self._computeWhatCameMeanwhile(cancelled=False)
            self._updateCrossSectionsPanel()
        return None

    def onComputeCrossSections(self) -> None:
        computed = self._runBusy(_("Computing the cross-sections..."),
                                 lambda progress: self.logic.computeCrossSections(self._parameterNode, progress),
                                 self.onComputeCrossSections)
        if computed is None:
            return
        result, nodes = computed
        self._updateCrossSectionsPanel()
        self.showCrossSections(nodes)
        summary = result.lumenSummary()
        text = _("{planes} planes of {pixels} x {pixels} pixels along {length:.1f} mm, {seconds:.2f} s.").format(
            planes=result.frames.count, pixels=result.pixels, length=result.frames.curveLengthMm,
            seconds=result.seconds)
        if summary and "minAreaMm2" in summary:
            lumen = _("Lumen area {low:.1f} mm² at {lowAt:.1f} mm to {high:.1f} mm² at {highAt:.1f} mm.")
            text += " " + lumen.format(low=summary["minAreaMm2"], lowAt=summary["minAreaArcLengthMm"],
                                       high=summary["maxAreaMm2"], highAt=summary["maxAreaArcLengthMm"])
        self._showCrossSectionsStatus(text)

    def onComputeRotations(self) -> None:
        computed = self._runBusy(_("Computing the rotational series..."),
                                 lambda progress: self.logic.computeRotationSeries(self._parameterNode, progress),
                                 self.onComputeRotations)
        if computed is None:
            return
        series, _node = computed
        self._updateCrossSectionsPanel()
        self._showRotationsInViewF()
        self._showCrossSectionsStatus(_("Rotational series: {count} ruled sections over 180 degrees.").format(
            count=len(series.rotationsDeg)))

    # --- Showing -----------------------------------------------------------------------------------------

    def showCrossSections(self, nodes=None) -> None:
        """The cross-sections layout: the straightened volume across (X) and along (L), the current plane in 3D,
        the lumen profile in the plot view (a click on a point jumps to its plane)."""
        layoutManager = slicer.app.layoutManager()
        p = self._parameterNode
        straightened = p.outputStraightenedVolume if p is not None else None
        if layoutManager is None or straightened is None:
            return
        nodes = nodes or CrossSectionViews.crossSectionViewNodes(straightened)
        layoutId = self.logic.registerCrossSectionLayout()
        if layoutManager.layout != layoutId:
            layoutManager.setLayout(layoutId)
            slicer.app.processEvents()  # the new views get their size before they are fitted
        across = layoutManager.sliceWidget(CrossSectionViews.CROSS_SECTION_VIEW_NAME)
        along = layoutManager.sliceWidget(CrossSectionViews.ALONG_VIEW_NAME)
        if across is None or along is None:
            return
        index = int(self.crossSectionsUi.planeSliderWidget.value)
        index = min(index, CrossSectionViews.planeCount(straightened) - 1)
        CrossSectionViews.showStraightenedVolume(across.mrmlSliceNode(), straightened, along.mrmlSliceNode(), index)
        for sliceWidget in (across, along):
            sliceWidget.sliceLogic().FitSliceToAll()
            for node in [nodes.planeNode, p.outputSurfaceModel] + self._sectionCurves():
                if node is not None:  # patient-space nodes have no place in the straightened frame
                    WidgetSupport.hideInView(node, sliceWidget.mrmlSliceNode().GetID())
        self._hideInFlattenedView([nodes.planeNode])
        CrossSectionViews.setCurrentPlane(straightened, index, across.mrmlSliceNode())  # after the fit
        self._connectProfilePlot(layoutManager, nodes.chartNode)
        self.onPlaneChanged(index)
        self._observeStraightenedView(across.mrmlSliceNode())

    def _observeStraightenedView(self, sliceNode) -> None:
        """View X scrolled (mouse wheel, arrow keys) moves the plane in 3D and the slider with it."""
        self.removeObservers(self._onStraightenedViewModified)
        if sliceNode is not None:
            self.addObserver(sliceNode, vtk.vtkCommand.ModifiedEvent, self._onStraightenedViewModified)

    def _followStraightenedView(self) -> None:
        """On enter(): view X, if it still shows the straightened volume, moves the plane and the slider again (as
        after Compute cross-sections); where it was scrolled meanwhile is the plane now."""
        p = self._parameterNode
        straightened = p.outputStraightenedVolume if p is not None else None
        sliceNode = WidgetSupport.sliceNodeByName(slicer.mrmlScene, CrossSectionViews.CROSS_SECTION_VIEW_NAME)
        compositeNode = slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(sliceNode) if sliceNode is not None else None
        if (straightened is None or compositeNode is None or CrossSectionViews.planeCount(straightened) == 0
                or compositeNode.GetBackgroundVolumeID() != straightened.GetID()):
            return
        self._observeStraightenedView(sliceNode)
        self._onStraightenedViewModified(sliceNode, vtk.vtkCommand.ModifiedEvent)

    def _onStraightenedViewModified(self, caller, event) -> None:
        p = self._parameterNode
        straightened = p.outputStraightenedVolume if p is not None else None
        slider = self.crossSectionsUi.planeSliderWidget
        index = CrossSectionViews.planeIndexOfSlice(straightened, caller) if straightened is not None else None
        if index is not None and index != int(round(slider.value)):
            slider.value = index  # onPlaneChanged: the plane in 3D (view X is there already)

    def _connectProfilePlot(self, layoutManager, chartNode) -> None:
        for viewIndex in range(layoutManager.plotViewCount):
            plotWidget = layoutManager.plotWidget(viewIndex)
            viewNode = plotWidget.mrmlPlotViewNode() if plotWidget is not None else None
            if viewNode is None or viewNode.GetLayoutName() != CrossSectionViews.PLOT_VIEW_NAME:
                continue
            CrossSectionViews.showProfileInPlotView(viewNode, chartNode)
            plotView = plotWidget.plotView()
            if self._connectedPlotView is not plotView:
                self._disconnectProfilePlot()
                plotView.connect("dataSelected(vtkStringArray*, vtkCollection*)", self.onProfilePointSelected)
                self._connectedPlotView = plotView

    def _disconnectProfilePlot(self) -> None:
        """cleanup(): the plot view's clicks no longer reach this panel."""
        plotView, self._connectedPlotView = self._connectedPlotView, None
        if plotView is not None:
            try:
                plotView.disconnect("dataSelected(vtkStringArray*, vtkCollection*)", self.onProfilePointSelected)
            except (RuntimeError, ValueError):  # PythonQt: the view was deleted already (its connection with it)
                logging.debug("The plot view of the lumen profile was deleted before its clicks were disconnected")

    def onProfilePointSelected(self, plotSeriesIds, selectionCollection) -> None:
        """A click on the profile: the plane of the point's table row (qMRMLPlotView's dataSelected gives the
        series' IDs and one vtkIdTypeArray of point IDs per series)."""
        p = self._parameterNode
        planes = CrossSectionViews.planeCount(p.outputStraightenedVolume) if p is not None else 0
        for item in range(selectionCollection.GetNumberOfItems()):
            pointIds = selectionCollection.GetItemAsObject(item)
            ids = [pointIds.GetValue(n) for n in range(pointIds.GetNumberOfValues())]
            index = CrossSectionViews.planeIndexOfSelection(ids, planes)
            if index is not None:
                self.crossSectionsUi.planeSliderWidget.value = index  # moves the plane (onPlaneChanged)
                return

    def onPlaneChanged(self, value) -> None:
        p = self._parameterNode
        straightened = p.outputStraightenedVolume if p is not None else None
        if straightened is None or CrossSectionViews.planeCount(straightened) == 0:
            return
        index = min(int(round(value)), CrossSectionViews.planeCount(straightened) - 1)
        across = WidgetSupport.sliceNodeByName(slicer.mrmlScene, CrossSectionViews.CROSS_SECTION_VIEW_NAME)
        try:
            plane = CrossSectionViews.setCurrentPlane(straightened, index, across)
        except CurvedSectionsError as error:
            self._showCrossSectionsStatus(str(error), error=True)
            return
        self.crossSectionsUi.planeLabel.text = _("Plane {index} at {arc:.1f} mm along the curve").format(
            index=plane.index, arc=plane.arcLengthMm)

    def onRotationChanged(self, value) -> None:
        p = self._parameterNode
        node = p.outputRotationSeries if p is not None else None
        sliceNode = self._flattenedSliceNode()
        if node is None or sliceNode is None or self._rotationCountShown() == 0:
            return
        angle = CrossSectionViews.showRotation(sliceNode, node, int(round(value)))
        self.crossSectionsUi.rotationLabel.text = _("Rotation {angle:.1f} degrees").format(angle=angle)
        self._measurementTimer.start()  # measurements are made on the flattened section, not on a rotation

    def _showRotationsInViewF(self) -> None:
        """The module's layout, its view F showing the current rotation of the series, fitted."""
        self.showLayout()
        self.onRotationChanged(self.crossSectionsUi.rotationSliderWidget.value)
        self.fitFlattenedView()  # and back to the slider's rotation (FitSliceToAll centres the view)

    def onPlayRotations(self, playing: bool) -> None:
        w = self.crossSectionsUi
        w.playRotationsButton.text = _("Stop") if playing else _("Play")
        if playing and self._rotationCountShown() > 0:
            layoutManager = slicer.app.layoutManager()
            if layoutManager is not None and layoutManager.layout != self.logic.registerLayout():
                self._showRotationsInViewF()
            self._playTimer.start()
        else:
            self._playTimer.stop()

    def _onPlayTimeout(self) -> None:
        count = self._rotationCountShown()
        if count == 0:
            self.crossSectionsUi.playRotationsButton.checked = False
            return
        slider = self.crossSectionsUi.rotationSliderWidget
        slider.value = (int(slider.value) + 1) % count  # shows it (onRotationChanged)

    def _stopPlaying(self) -> None:
        """Stops playing the rotational series and following view X (exit, cleanup, scene close)."""
        self._observeStraightenedView(None)
        if getattr(self, "_playTimer", None) is not None:
            self._playTimer.stop()
            self.crossSectionsUi.playRotationsButton.checked = False
