"""The module panel: qt wiring, timers and the parameter node. Its parts are mixins, one module each: the curve
list (CurveList), computing and auto-update (Computing), the flattened view F and its link with the patient
views (FlattenedView), measuring on F (MeasurementPanel), curves from segmentations (SegmentationCurvePanel).
What they do with MRML nodes is in CurvedSectionsLib.views and CurvedSectionsLib.segmentation (tested without
Slicer); sections are computed by the module logic."""

import os
import types
from typing import Optional

import qt
import vtk

import slicer
from slicer.i18n import tr as _
from slicer.ScriptedLoadableModule import ScriptedLoadableModuleWidget
from slicer.util import VTKObservationMixin

from CurvedSectionsLib import Warmup
from CurvedSectionsLib.views import SectionInputs, WidgetSupport
from CurvedSectionsLib.views.FlattenedViewLink import FlattenedViewLink

from .Computing import ComputingMixin
from .CrossSectionsPanel import CrossSectionsPanelMixin
from .CurveList import CurveListMixin
from .FlattenedView import CROSSHAIR_FOLLOW_DELAY_MS, FlattenedViewMixin
from .MeasurementPanel import MeasurementPanelMixin
from .SegmentationCurvePanel import SegmentationCurvePanelMixin
from .ModuleLogic import CurvedSectionsLogic
from .Parameters import CurvedSectionsParameterNode, PlaneOrientation, SectionType, SlabMode

# The measurement is read again this long after its markups last changed (ms).
MEASUREMENT_DELAY_MS = 50


class CurvedSectionsWidget(ScriptedLoadableModuleWidget, VTKObservationMixin, CurveListMixin, ComputingMixin,
                           FlattenedViewMixin, MeasurementPanelMixin, CrossSectionsPanelMixin,
                           SegmentationCurvePanelMixin):
    """The module panel. The module file subclasses it under the same name (for its Reload), where Slicer
    looks the class up; ScriptedLoadableModuleWidget takes the module name from the class name."""

    def __init__(self, parent=None) -> None:
        # Everything setup() uses comes first: without a parent, ScriptedLoadableModuleWidget.__init__ calls
        # setup() itself (and shows the panel as a window of its own). Its super().__init__() initializes
        # VTKObservationMixin, which is not called again: a second VTKObservationMixin.__init__ would forget
        # the observers setup() added.
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None
        self._observedInputs = []  # nodes whose changes recompute the section
        self._observedMeasurement = None
        self._flattenedViewLink = FlattenedViewLink(self._onFlattenedViewClick, self._onCrosshairMoved)
        self._pendingCrosshair = None  # (point, inFlattenedFrame) of the last crosshair move not followed yet
        self._newViewFollower = None
        self._cursorMarkerNode = None
        self._computing = False
        self._queuedActions = []  # clicks (Apply, Compute) during a computation: run when it ends
        self._connectedPlotView = None  # the plot view whose clicks choose the cross-section
        self._updatingCrossSectionsPanel = False
        self._lastComputeKey = None
        self._lastInputSignature = None  # what the last section was computed from (SectionInputs.inputSignature)
        self._lastPlaneNormal = None
        self._lastImageShape = None
        self._lastLayersKey = None
        self._layoutShown = False
        self.autoUpdatePolicy = WidgetSupport.AutoUpdatePolicy()
        self.computationCount = 0  # sections computed by this widget (the self-test counts them)
        ScriptedLoadableModuleWidget.__init__(self, parent)

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)

        uiWidget = slicer.util.loadUI(self.resourcePath("UI/CurvedSections.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        self.setupSegmentationCurvePanel(uiWidget)  # built in code, after Inputs
        # The .ui connects mrmlSceneChanged(vtkMRMLScene*) to setMRMLScene of every MRML widget.
        uiWidget.setMRMLScene(slicer.mrmlScene)

        self.logic = CurvedSectionsLogic()
        # The kernels compile (or load from Slicer's cache folder) in the background; numpy serves meanwhile.
        Warmup.warmUpInBackground(cacheDir=os.path.join(slicer.app.cachePath, "CurvedSections", "numba"))

        self._autoUpdateTimer = self._singleShotTimer(self.autoUpdatePolicy.delayMs, self.onAutoUpdateTimeout)
        self._crosshairTimer = self._singleShotTimer(CROSSHAIR_FOLLOW_DELAY_MS, self._updateCursorFromCrosshair)
        self._measurementTimer = self._singleShotTimer(MEASUREMENT_DELAY_MS, self.updateMeasurement)

        for placeWidget in (self.ui.curvePlaceWidget, self.ui.measurementPlaceWidget):
            placeWidget.placeMultipleMarkups = slicer.qSlicerMarkupsPlaceWidget.ForcePlaceMultipleMarkups
            placeWidget.buttonsVisible = False
            placeWidget.placeButton().show()
            placeWidget.deleteButton().show()
        self._connectButtons()
        self._setupCrossSectionsPanel(uiWidget)  # built in code, below the .ui's sections

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        # The views created later (another layout) show the nodes hidden in view F only.
        self._newViewFollower = WidgetSupport.NewViewFollower(slicer.mrmlScene)
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.connect("layoutChanged(int)", self.onLayoutChanged)

        self.initializeParameterNode()
        self._startFlattenedViewLink()  # a widget made without a parent is shown already; a module's on enter()

    def _connectButtons(self) -> None:
        self.ui.applyButton.connect("clicked(bool)", self.onApplyButton)
        self.ui.inputCurveSelector.connect("currentNodeChanged(vtkMRMLNode*)", self._updatePlaceWidget)
        self.ui.newRuledCurveButton.connect("clicked(bool)", self.onNewCurve)
        self.ui.newFreeformCurveButton.connect("clicked(bool)", self.onNewCurve)
        self.ui.addFreeformCurveButton.connect("clicked(bool)", self.onAddFreeformCurve)
        self.ui.removeFreeformCurveButton.connect("clicked(bool)", self.onRemoveFreeformCurve)
        self.ui.moveFreeformCurveUpButton.connect("clicked(bool)", self.onMoveFreeformCurveUp)
        self.ui.moveFreeformCurveDownButton.connect("clicked(bool)", self.onMoveFreeformCurveDown)
        self.ui.freeformCurvesListWidget.connect("currentRowChanged(int)", self._updatePlaceWidget)
        self.ui.showLayoutButton.connect("clicked(bool)", self.showLayout)
        self.ui.fitFlattenedViewButton.connect("clicked(bool)", self.fitFlattenedView)
        self.ui.measurementMarkupsSelector.connect("currentNodeChanged(vtkMRMLNode*)", self.onMeasurementMarkupsChanged)
        self.ui.mapMeasurementToPatientButton.connect("clicked(bool)", self.onMapMeasurementToPatient)

    @staticmethod
    def _singleShotTimer(intervalMs, callback):
        timer = qt.QTimer()
        timer.setSingleShot(True)
        timer.setInterval(intervalMs)
        timer.connect("timeout()", callback)
        return timer

    def _isShown(self) -> bool:
        """Whether the panel is shown: the module entered (between enter() and exit()), or a widget made
        without a parent, shown as a window of its own (its parent is a plain qMRMLWidget, no module panel)."""
        return bool(getattr(self.parent, "isEntered", True))

    def cleanup(self) -> None:
        for timer in (self._autoUpdateTimer, self._crosshairTimer, self._measurementTimer):
            timer.stop()
        self._stopPlaying()
        self._disconnectProfilePlot()
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.disconnect("layoutChanged(int)", self.onLayoutChanged)
        self._stopFlattenedViewLink()
        if self._newViewFollower is not None:
            self._newViewFollower.stop()
        self._disconnectParameterNode()
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()  # the same parameter node stays connected (see setParameterNode)
        self._startFlattenedViewLink()
        self._followStraightenedView()  # exit() stopped it
        self._updateIfInputsChanged()

    def exit(self) -> None:
        # Auto-update and view F follow the module panel: nothing recomputes, and clicks in F no longer move
        # the patient views, while another module is shown. enter() restores both, and recomputes if an input
        # changed meanwhile. The parameter node stays connected to the panel's widgets.
        self._autoUpdateTimer.stop()
        self.autoUpdatePolicy.cancel()
        self._stopPlaying()
        self._observeInputs([])
        self._stopFlattenedViewLink()
        self._observeParameterNode(False)

    def onSceneStartClose(self, caller, event) -> None:
        self._stopPlaying()
        self.setParameterNode(None)
        self._observeMeasurement(None)
        self._cursorMarkerNode = None
        self._lastImageShape = None
        self._lastLayersKey = None  # node IDs are handed out again in the next scene
        self._lastInputSignature = None
        self._segmentationCurveUndo = None  # its nodes went with the scene

    def onSceneEndClose(self, caller, event) -> None:
        if self._isShown():
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())
        # Preselect inputs to save the user a few clicks (never one of the module's own nodes).
        p = self._parameterNode
        if not p.inputVolume:
            p.inputVolume = SectionInputs.preselectedVolume(slicer.mrmlScene)
        if not p.inputCurve and p.sectionType == SectionType.ruled:
            p.inputCurve = SectionInputs.preselectedCurve(slicer.mrmlScene)

    def _isCurrentParameterNode(self, parameterNode) -> bool:
        return (self._parameterNode is not None and parameterNode is not None
                and self._parameterNode.parameterNode is parameterNode.parameterNode)

    def setParameterNode(self, inputParameterNode: Optional[CurvedSectionsParameterNode]) -> None:
        """Shows a parameter node in the panel. Its widgets are connected once per parameter node: each
        connectGui adds an observer of the node that disconnectGui leaves (parameterNodeWrapper's wrapper.py),
        so the panel shown again (enter()) keeps the wrapper and the connection it has."""
        if self._isCurrentParameterNode(inputParameterNode):
            self._observeParameterNode(True)  # removed on exit()
            self._onParameterNodeModified()
            return
        self._disconnectParameterNode()
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            # Each bound widget of the .ui carries a "SlicerParameterName" dynamic property.
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self._parameterWidgets())
            self._observeParameterNode(True)
            # Outputs loaded with a scene are taken as up to date: nothing recomputes until an input changes.
            self._lastComputeKey = WidgetSupport.computeKey(self._parameterNode)
            self._lastPlaneNormal = self._currentPlaneNormal()
            self._lastInputSignature = self._inputSignature()
        self._onParameterNodeModified()

    def _parameterWidgets(self):
        """The widgets connectGui binds: the .ui's and those built in code (crossSectionsUi), by their
        SlicerParameterName."""
        return types.SimpleNamespace(**vars(self.ui), **vars(self.crossSectionsUi))

    def _observeParameterNode(self, observe: bool) -> None:
        """(Stops) observing the parameter node's changes, at most once."""
        p = self._parameterNode
        if p is None:
            return
        observed = self.hasObserver(p, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
        if observe and not observed:
            self.addObserver(p, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
        elif observed and not observe:
            self.removeObserver(p, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)

    def _disconnectParameterNode(self) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._observeParameterNode(False)
        self._parameterNodeGuiTag = None

    # --- Parameter changes -----------------------------------------------------------------

    def _onParameterNodeModified(self, caller=None, event=None) -> None:
        self._updateGuiFromParameterNode()
        p = self._parameterNode
        if p is None:
            self._observeInputs([])
            return
        self._observeInputs(self._inputNodes())
        for curve in self._sectionCurves():
            WidgetSupport.showCurveAsTube(curve, p.tubeDiameterMm)
        if not p.autoUpdate:
            self._autoUpdateTimer.stop()
            self.autoUpdatePolicy.cancel()
        if WidgetSupport.computeKey(p) != self._lastComputeKey:
            self._inputChanged()
        self._updateFlattenedViewLayers()
        self._updateCrossSectionsPanel()

    def _updateGuiFromParameterNode(self) -> None:
        p = self._parameterNode
        freeform = bool(p and p.sectionType == SectionType.freeform)
        for widget in (self.ui.ruledCurveFrame, self.ui.ruledParametersFrame):
            widget.visible = not freeform
        for widget in (self.ui.freeformCurvesFrame, self.ui.freeformParametersFrame, self.ui.freeformOutputsFrame,
                       self.ui.showGridOverlayCheckBox, self.ui.distortionOverlayLabel,
                       self.ui.distortionOverlayComboBox):
            widget.visible = freeform
        if p is not None:
            self.ui.planeNodeSelector.enabled = p.planeOrientation == PlaneOrientation.planeNode
            self.ui.planeSliceViewComboBox.enabled = p.planeOrientation == PlaneOrientation.sliceView
            slab = p.slabMode != SlabMode.none
            self.ui.slabThicknessSliderWidget.enabled = slab
            self.ui.slabSampleCountSpinBox.enabled = slab
        self._refreshFreeformCurveList()
        self._updatePlaceWidget()
        self._updateButtons()

    def _updateButtons(self) -> None:
        """Apply is enabled when the section can be computed; its tooltip says what is missing otherwise."""
        reason = self._missingInputReason()
        self.ui.applyButton.enabled = reason is None
        self.ui.applyButton.toolTip = reason or _("Compute the section (the outputs are updated in place)")
        p = self._parameterNode
        flattened = p.outputFlattenedVolume if p else None
        measured = self.ui.measurementMarkupsSelector.currentNode()
        self.ui.mapMeasurementToPatientButton.enabled = bool(flattened and measured)

    def _sectionCurves(self) -> list:
        p = self._parameterNode
        if p is None:
            return []
        if p.sectionType == SectionType.freeform:
            return WidgetSupport.presentCurves(p.inputCurves)
        return [p.inputCurve] if p.inputCurve else []

    def _inputNodes(self) -> list:
        p = self._parameterNode
        nodes = self._sectionCurves()
        if p.sectionType == SectionType.freeform and p.planeOrientation == PlaneOrientation.planeNode and p.planeNode:
            nodes.append(p.planeNode)
        if p.sectionType == SectionType.freeform and p.planeOrientation == PlaneOrientation.sliceView:
            sliceNode = WidgetSupport.sliceNodeByName(slicer.mrmlScene, p.planeSliceViewName)
            if sliceNode is not None:
                nodes.append(sliceNode)
        return nodes

    def _missingInputReason(self) -> Optional[str]:
        """Why the section cannot be computed yet, or None."""
        p = self._parameterNode
        if p is None:
            return _("The module has no parameter node.")
        if p.inputVolume is None:
            return _("Select an input volume.")
        curves = self._sectionCurves()
        if p.sectionType == SectionType.ruled and not curves:
            return _("Select a curve, or click New curve and place its points.")
        if p.sectionType == SectionType.freeform:
            if len(curves) < 2:
                return _("Add at least two curves to the list, in order.")
            if p.planeOrientation == PlaneOrientation.planeNode and p.planeNode is None:
                return _("Select a markups plane for the plane orientation.")
        for curve in curves:
            if curve.GetNumberOfDefinedControlPoints() < 2:
                return _("Curve {name} needs at least two control points.").format(name=curve.GetName())
        return None
