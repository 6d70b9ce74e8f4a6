"""3D Slicer module "Curved Sections": a thin GUI over the headless CurvedSectionsLib library.

All computation lives in CurvedSectionsLib (usable without Slicer): the sections in Logic, measuring in
Measurement, and what the widget does with MRML nodes (layout, parameters, clicks in the flattened view,
display helpers, when auto-update recomputes) in WidgetSupport, which is tested without Slicer. This file
holds the module description, the parameter node, the widget (qt wiring, timers, dialogs), a logic class
that hands the parameter node to the library, and the Slicer self-test.
"""

import enum
import logging
import time
import traceback
from typing import Annotated, Optional

import qt
import vtk

import slicer
from slicer import (
    vtkMRMLLabelMapVolumeNode,
    vtkMRMLMarkupsCurveNode,
    vtkMRMLMarkupsPlaneNode,
    vtkMRMLModelNode,
    vtkMRMLScalarVolumeNode,
    vtkMRMLVectorVolumeNode,
)
from slicer.i18n import tr as _
from slicer.i18n import translate
from slicer.parameterNodeWrapper import Choice, WithinRange, parameterNodeWrapper
from slicer.ScriptedLoadableModule import (
    ScriptedLoadableModule,
    ScriptedLoadableModuleLogic,
    ScriptedLoadableModuleTest,
    ScriptedLoadableModuleWidget,
)
from slicer.util import VTKObservationMixin

from CurvedSectionsLib import Measurement, WidgetSupport
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import CurvedSectionsLogic as CurvedSectionsLibLogic
from CurvedSectionsLib.Logic import RuledSectionParameters, SectionOutputs
# The library makes the flattened volume reference its mapping volume under this role.
from CurvedSectionsLib.MrmlAdapters import MAPPING_REFERENCE_ROLE

HOMEPAGE = "https://github.com/curved-sections/SlicerCurvedSections"

# Library submodules in dependency order (each after the modules it imports at its top), reloaded by the
# "Reload" button of developer mode. Testing/test_SlicerModuleFiles.py checks the order and that every
# library file is listed.
LIBRARY_PACKAGE = "CurvedSectionsLib"
LIBRARY_SUBMODULES = ["Errors", "Curves", "Mapping", "Sampling", "RuledSurface", "CoonsSurface", "Flattening",
                      "Phantom", "MrmlAdapters", "FileIO", "Inputs", "Logic", "Measurement", "Outputs", "SceneBundle",
                      "Cli", "Batch", "Demo", "WidgetSupport"]

# Parameters the widget code keeps in step with a widget (parameterNodeWrapper has no connector for a
# list of nodes): parameter name -> widget name.
PARAMETERS_BOUND_IN_CODE = {"inputCurves": "freeformCurvesListWidget"}

# Computations that took longer than this show a progress dialog the next time.
LONG_COMPUTATION_SECONDS = 1.0
# At most this many points of a point list are listed in the measurement panel.
LISTED_POINTS = 20


#
# CurvedSections
#


class CurvedSections(ScriptedLoadableModule):
    def __init__(self, parent):
        ScriptedLoadableModule.__init__(self, parent)
        self.parent.title = _("Curved Sections")
        self.parent.categories = [translate("qSlicerAbstractCoreModule", "Utilities")]
        self.parent.dependencies = []
        self.parent.contributors = ["CurvedSections developers"]
        self.parent.helpText = _("""
<p>Cuts a volume with a curved surface and unrolls the surface into a flat image, on which distances are
true millimetres on the surface and every pixel maps back to its 3D point.</p>
<ul>
<li><b>Ruled</b>: the surface follows one markups curve (an aorta centreline, or the dental arch for a
panoramic view), with parallel rulings turned by the rotation; its flattening keeps all distances.</li>
<li><b>Free-form</b>: a surface through several curves taken in order (for example one along the aortic arch
and others across its branches). Its flattening keeps distances along the reference curve (position u0)
and along planes of the chosen orientation (the image columns); the distortion map shows the rest.</li>
</ul>
<ol>
<li>Select the input volume and the section type.</li>
<li>Ruled: select a curve. Free-form: add curves to the list in order (Add, Up, Down, Remove).
<b>New curve</b> creates a curve and starts placing its points: click in the slice or 3D views,
right-click to stop.</li>
<li>Click <b>Apply</b>. The layout shows the slice views, the 3D view with the textured surface and the
curves as tubes, and the flattened image (view F).</li>
<li>With <b>Auto-update</b> on, moving, adding or removing a control point or changing a parameter updates
the same output nodes a moment later.</li>
<li>Click in view F: the slice views jump to that point in the patient (Shift + move works too). Moving the
crosshair in the slice views marks the point on view F when it is on the section.</li>
<li><b>Measure</b>: select or create a point list, line or curve and place it on view F: points show their 3D
coordinates, lines and curves their length in the image and along the surface.</li>
</ol>
""")
        self.parent.helpText += _('See the <a href="{url}">module documentation</a>.').format(url=HOMEPAGE)
        self.parent.acknowledgementText = _("""
The method follows L. Saroul, S. Gerlach, R. D. Hersch, "Exploring curved anatomic structures with surface
sections", Proceedings of IEEE Visualization 2003: ruled surfaces along one curve, free-form (Coons) surfaces
through several curves, and their user-driven flattening.
""")
        # Registered at startup, so that a scene saved with the module's layout opens in it.
        slicer.app.connect("startupCompleted()", registerLayout)


def registerLayout() -> None:
    """Registers the module's layout with the application's layout manager (none without a main window)."""
    if slicer.app.layoutManager() is not None:
        CurvedSectionsLogic.registerLayout()


#
# Choices
#


class SectionType(enum.Enum):
    ruled = "ruled"
    freeform = "freeform"

    def label(self):
        return {SectionType.ruled: _("Ruled: along one curve"),
                SectionType.freeform: _("Free-form: through several curves")}[self]


class SlabMode(enum.Enum):
    none = "none"
    max = "max"
    min = "min"
    mean = "mean"

    def label(self):
        return {SlabMode.none: _("None (thin section)"), SlabMode.max: _("Maximum (MIP)"),
                SlabMode.min: _("Minimum (MinIP)"), SlabMode.mean: _("Mean")}[self]


class PlaneOrientation(enum.Enum):
    automatic = "automatic"
    planeNode = "planeNode"
    sliceView = "sliceView"

    def label(self):
        return {PlaneOrientation.automatic: _("Automatic (across the reference curve)"),
                PlaneOrientation.planeNode: _("Normal of a markups plane"),
                PlaneOrientation.sliceView: _("Normal of a slice view")}[self]


#
# CurvedSectionsParameterNode
#


@parameterNodeWrapper
class CurvedSectionsParameterNode:
    """The module's state, saved with the scene.

    inputVolume - the volume that is cut.
    sectionType - ruled (one curve) or free-form (several curves).
    inputCurve - ruled: the curve the surface follows.
    inputCurves - free-form: the boundary curves, in order.
    stepMm - pixel size of the flattened image and sampling step on the surface, in mm.
    interpolation - how the volume is sampled.
    slabMode, slabThicknessMm, slabSampleCount - a thick section: maximum, minimum or mean of that many
        samples across that thickness along the surface normal.
    rotationDeg - ruled: rotation of the (parallel) rulings about the curve's main axis, in degrees.
    halfWidthMm - ruled: extent of the surface along the rulings on either side of the curve, in mm.
    referenceU - free-form: position u0 (0 to 1 along the curves) of the reference curve.
    planeOrientation, planeNode, planeSliceViewName - free-form: the orientation of the planes along which
        distances are kept: automatic, the normal of a markups plane, or the normal of a slice view.
    orientCurves - free-form: reverse curves drawn the other way round.
    gridSpacingMm - free-form: spacing of the lines of the grid overlay.
    autoUpdate - recompute a moment after an input or parameter changes (after the first Apply).
    tubeDiameterMm - diameter of the input curves drawn as tubes.
    showGridOverlay - free-form: show the grid overlay on the flattened view.
    outputSurfaceModel, outputFlattenedVolume, outputGridOverlay, outputDistortionMap - the outputs, created
        by the first Apply and updated in place after.
    """

    inputVolume: vtkMRMLScalarVolumeNode
    sectionType: SectionType = SectionType.ruled
    inputCurve: vtkMRMLMarkupsCurveNode
    inputCurves: list[vtkMRMLMarkupsCurveNode]
    stepMm: Annotated[float, WithinRange(0.05, 20.0)] = 1.0
    interpolation: Annotated[str, Choice(["nearest", "linear", "cubic"])] = "linear"
    slabMode: SlabMode = SlabMode.none
    slabThicknessMm: Annotated[float, WithinRange(0.0, 100.0)] = 5.0
    slabSampleCount: Annotated[int, WithinRange(1, 99)] = 9
    rotationDeg: Annotated[float, WithinRange(-180.0, 180.0)] = 0.0
    halfWidthMm: Annotated[float, WithinRange(0.1, 500.0)] = 40.0
    referenceU: Annotated[float, WithinRange(0.0, 1.0)] = 0.5
    planeOrientation: PlaneOrientation = PlaneOrientation.automatic
    planeNode: vtkMRMLMarkupsPlaneNode
    planeSliceViewName: Annotated[str, Choice(["Red", "Yellow", "Green"])] = "Red"
    orientCurves: bool = True
    gridSpacingMm: Annotated[float, WithinRange(1.0, 100.0)] = 10.0
    autoUpdate: bool = True
    tubeDiameterMm: Annotated[float, WithinRange(0.1, 20.0)] = 2.0
    showGridOverlay: bool = True
    outputSurfaceModel: vtkMRMLModelNode
    outputFlattenedVolume: vtkMRMLScalarVolumeNode
    outputGridOverlay: vtkMRMLLabelMapVolumeNode
    outputDistortionMap: vtkMRMLVectorVolumeNode


#
# CurvedSectionsWidget
#


class CurvedSectionsWidget(ScriptedLoadableModuleWidget, VTKObservationMixin):
    def __init__(self, parent=None) -> None:
        ScriptedLoadableModuleWidget.__init__(self, parent)
        VTKObservationMixin.__init__(self)  # needed for parameter node observation
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None
        self._observedInputs = []  # nodes whose changes recompute the section
        self._observedMeasurement = None
        self._flattenedViewInteractor = None
        self._pressPosition = None
        self._cursorMarkerNode = None
        self._settingCrosshair = False
        self._computing = False
        self._lastComputeKey = None
        self._lastPlaneNormal = None
        self._lastImageShape = None
        self._lastLayersKey = None
        self._layoutShown = False
        self.autoUpdatePolicy = WidgetSupport.AutoUpdatePolicy()
        self.computationCount = 0  # sections computed by this widget (the self-test counts them)

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)

        uiWidget = slicer.util.loadUI(self.resourcePath("UI/CurvedSections.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        # The .ui connects mrmlSceneChanged(vtkMRMLScene*) to setMRMLScene of every MRML widget.
        uiWidget.setMRMLScene(slicer.mrmlScene)

        self.logic = CurvedSectionsLogic()

        self._autoUpdateTimer = self._singleShotTimer(self.autoUpdatePolicy.delayMs, self.onAutoUpdateTimeout)
        self._crosshairTimer = self._singleShotTimer(100, self._updateCursorFromCrosshair)
        self._measurementTimer = self._singleShotTimer(50, self.updateMeasurement)

        for placeWidget in (self.ui.curvePlaceWidget, self.ui.measurementPlaceWidget):
            placeWidget.placeMultipleMarkups = slicer.qSlicerMarkupsPlaceWidget.ForcePlaceMultipleMarkups
            placeWidget.buttonsVisible = False
            placeWidget.placeButton().show()
            placeWidget.deleteButton().show()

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

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.connect("layoutChanged(int)", self.onLayoutChanged)

        self.initializeParameterNode()
        self._installFlattenedViewObservers()

    @staticmethod
    def _singleShotTimer(intervalMs, callback):
        timer = qt.QTimer()
        timer.setSingleShot(True)
        timer.setInterval(intervalMs)
        timer.connect("timeout()", callback)
        return timer

    def cleanup(self) -> None:
        for timer in (self._autoUpdateTimer, self._crosshairTimer, self._measurementTimer):
            timer.stop()
        layoutManager = slicer.app.layoutManager()
        if layoutManager is not None:
            layoutManager.disconnect("layoutChanged(int)", self.onLayoutChanged)
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()
        self._installFlattenedViewObservers()

    def exit(self) -> None:
        # Auto-update and the view synchronization follow the module panel: nothing recomputes while
        # another module is shown.
        self._autoUpdateTimer.stop()
        self.autoUpdatePolicy.cancel()
        self._observeInputs([])
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)

    def onSceneStartClose(self, caller, event) -> None:
        self.setParameterNode(None)
        self._observeMeasurement(None)
        self._cursorMarkerNode = None
        self._lastImageShape = None
        self._lastLayersKey = None  # node IDs are handed out again in the next scene

    def onSceneEndClose(self, caller, event) -> None:
        if self.parent.isEntered:
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())
        # Preselect inputs to save the user a few clicks.
        p = self._parameterNode
        if not p.inputVolume:
            p.inputVolume = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLScalarVolumeNode")
        if not p.inputCurve and p.sectionType == SectionType.ruled:
            p.inputCurve = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLMarkupsCurveNode")

    def setParameterNode(self, inputParameterNode: Optional[CurvedSectionsParameterNode]) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            # Each bound widget of the .ui carries a "SlicerParameterName" dynamic property.
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._onParameterNodeModified)
            # Outputs loaded with a scene are taken as up to date: nothing recomputes until an input changes.
            self._lastComputeKey = WidgetSupport.computeKey(self._parameterNode)
            self._lastPlaneNormal = self._currentPlaneNormal()
        self._onParameterNodeModified()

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

    def _updateGuiFromParameterNode(self) -> None:
        p = self._parameterNode
        freeform = bool(p and p.sectionType == SectionType.freeform)
        for widget in (self.ui.ruledCurveFrame, self.ui.ruledParametersFrame):
            widget.visible = not freeform
        for widget in (self.ui.freeformCurvesFrame, self.ui.freeformParametersFrame, self.ui.freeformOutputsFrame,
                       self.ui.showGridOverlayCheckBox):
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
        self.ui.mapMeasurementToPatientButton.enabled = bool(flattened and self.ui.measurementMarkupsSelector.currentNode())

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

    # --- Curves ----------------------------------------------------------------------------

    def _refreshFreeformCurveList(self) -> None:
        listWidget = self.ui.freeformCurvesListWidget
        curves = WidgetSupport.presentCurves(self._parameterNode.inputCurves) if self._parameterNode else []
        names = [f"{index + 1}. {curve.GetName()}" for index, curve in enumerate(curves)]
        current = [listWidget.item(row).text() for row in range(listWidget.count)]
        if names == current:
            return
        row = listWidget.currentRow
        wasBlocked = listWidget.blockSignals(True)
        listWidget.clear()
        for name, curve in zip(names, curves):
            item = qt.QListWidgetItem(name)
            item.setData(qt.Qt.UserRole, curve.GetID())
            listWidget.addItem(item)
        listWidget.setCurrentRow(min(max(row, 0), len(curves) - 1) if curves else -1)
        listWidget.blockSignals(wasBlocked)

    def _freeformCurves(self) -> list:
        return WidgetSupport.presentCurves(self._parameterNode.inputCurves)

    def _activeCurve(self):
        """The curve the place widget adds points to: the ruled curve, or the selected one of the list."""
        p = self._parameterNode
        if p is None:
            return None
        if p.sectionType == SectionType.ruled:
            return p.inputCurve
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        return curves[row] if 0 <= row < len(curves) else None

    def _updatePlaceWidget(self, *unused) -> None:
        curve = self._activeCurve()
        if self.ui.curvePlaceWidget.currentNode() != curve:
            self.ui.curvePlaceWidget.setCurrentNode(curve)
        self.ui.curvePlaceWidget.enabled = curve is not None
        row, count = self.ui.freeformCurvesListWidget.currentRow, self.ui.freeformCurvesListWidget.count
        self.ui.removeFreeformCurveButton.enabled = 0 <= row < count
        self.ui.moveFreeformCurveUpButton.enabled = 0 < row < count
        self.ui.moveFreeformCurveDownButton.enabled = 0 <= row < count - 1

    def setFreeformCurves(self, curves, selectedRow=None) -> None:
        """Stores the ordered curves in the parameter node (the list widget follows)."""
        self._parameterNode.inputCurves = list(curves)
        if selectedRow is not None:
            self.ui.freeformCurvesListWidget.setCurrentRow(selectedRow)

    def onAddFreeformCurve(self) -> None:
        curve = self.ui.freeformCurveToAddSelector.currentNode()
        curves = self._freeformCurves()
        if curve is None or curve in curves:
            return
        self.setFreeformCurves(curves + [curve], len(curves))

    def onRemoveFreeformCurve(self) -> None:
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        if 0 <= row < len(curves):
            del curves[row]
            self.setFreeformCurves(curves, min(row, len(curves) - 1))

    def onMoveFreeformCurveUp(self) -> None:
        self.onMoveFreeformCurve(-1)

    def onMoveFreeformCurveDown(self) -> None:
        self.onMoveFreeformCurve(+1)

    def onMoveFreeformCurve(self, offset: int) -> None:
        curves, row = self._freeformCurves(), self.ui.freeformCurvesListWidget.currentRow
        target = row + offset
        if 0 <= row < len(curves) and 0 <= target < len(curves):
            curves[row], curves[target] = curves[target], curves[row]
            self.setFreeformCurves(curves, target)

    def onNewCurve(self) -> None:
        """A new curve, made the ruled curve or appended to the free-form list, and point placement started."""
        p = self._parameterNode
        freeform = p.sectionType == SectionType.freeform
        baseName = _("Boundary curve") if freeform else _("Section curve")
        curve = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", slicer.mrmlScene.GenerateUniqueName(baseName))
        curve.CreateDefaultDisplayNodes()
        WidgetSupport.showCurveAsTube(curve, p.tubeDiameterMm)
        self._hideInFlattenedView([curve])
        if freeform:
            curves = self._freeformCurves()
            self.setFreeformCurves(curves + [curve], len(curves))
        else:
            p.inputCurve = curve
        self._updatePlaceWidget()
        self.ui.curvePlaceWidget.setPlaceModeEnabled(True)

    # --- Auto-update -----------------------------------------------------------------------

    def _observeInputs(self, nodes) -> None:
        """Observes the curves (and the plane or slice view giving the orientation) of the section."""
        if [node.GetID() for node in nodes] == [node.GetID() for node in self._observedInputs if node.GetScene()]:
            return
        self.removeObservers(self._onInputModified)
        self.removeObservers(self._onOrientationModified)
        self.removeObservers(self._onDragStarted)
        self.removeObservers(self._onDragEnded)
        for node in nodes:
            if node.IsA("vtkMRMLMarkupsCurveNode"):
                for event in (slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointAddedEvent,
                              slicer.vtkMRMLMarkupsNode.PointRemovedEvent,
                              slicer.vtkMRMLTransformableNode.TransformModifiedEvent):
                    self.addObserver(node, event, self._onInputModified)
                self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointStartInteractionEvent, self._onDragStarted)
                self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointEndInteractionEvent, self._onDragEnded)
            else:  # a plane or a slice node: only a changed normal matters
                self.addObserver(node, vtk.vtkCommand.ModifiedEvent, self._onOrientationModified)
                if node.IsA("vtkMRMLMarkupsNode"):
                    self.addObserver(node, slicer.vtkMRMLMarkupsNode.PointModifiedEvent, self._onOrientationModified)
                    self.addObserver(node, slicer.vtkMRMLTransformableNode.TransformModifiedEvent,
                                     self._onOrientationModified)
        self._observedInputs = list(nodes)

    def _onInputModified(self, caller, event) -> None:
        self._updateButtons()  # a curve may just have got (or lost) its second point
        self._inputChanged()

    def _onOrientationModified(self, caller, event) -> None:
        if self._currentPlaneNormal() != self._lastPlaneNormal:
            self._inputChanged()

    def _onDragStarted(self, caller, event) -> None:
        self.autoUpdatePolicy.dragStarted(caller.GetID())

    def _onDragEnded(self, caller, event) -> None:
        if self.autoUpdatePolicy.dragEnded(caller.GetID()) and self._canAutoUpdate():
            self._autoUpdateTimer.start()

    def _currentPlaneNormal(self):
        p = self._parameterNode
        if p is None or p.sectionType != SectionType.freeform:
            return None
        try:
            normal = WidgetSupport.planeNormal_RAS(p, slicer.mrmlScene)
        except CurvedSectionsError:
            return None
        return tuple(round(value, 9) for value in normal) if normal is not None else None

    def _canAutoUpdate(self) -> bool:
        """Auto-update recomputes existing outputs: after the first Apply, with the panel shown."""
        p = self._parameterNode
        return bool(p and p.autoUpdate and p.outputFlattenedVolume is not None and self.parent.isEntered)

    def _inputChanged(self) -> None:
        """An input changed: (re)start the coalescing timer, or wait for the end of a drag."""
        if not self._canAutoUpdate():
            return
        if self.autoUpdatePolicy.inputChanged():
            self._autoUpdateTimer.start()

    def onAutoUpdateTimeout(self) -> None:
        if not self._canAutoUpdate():
            self.autoUpdatePolicy.cancel()
            return
        if self._computing:
            self._autoUpdateTimer.start()
            return
        reason = self._missingInputReason()
        if reason:  # e.g. a curve whose points are being placed: no error, just what is missing
            self.autoUpdatePolicy.cancel()
            self._showStatus(reason)
            return
        self.computeSection(interactive=True)

    # --- Computing -------------------------------------------------------------------------

    def onApplyButton(self) -> None:
        if self.computeSection(interactive=False) and not self._layoutShown:
            self.showLayout()

    def computeSection(self, interactive: bool = False) -> bool:
        """Computes the section from the parameter node; errors go to the panel, never only to the console.

        interactive: an auto-update (no dialogs; a progress dialog only after a long computation).
        """
        p = self._parameterNode
        reason = self._missingInputReason()
        if reason:
            self._showStatus(reason, error=True)
            return False
        self._autoUpdateTimer.stop()
        self.autoUpdatePolicy.started()
        self._lastComputeKey = WidgetSupport.computeKey(p)
        self._lastPlaneNormal = self._currentPlaneNormal()
        freeform = p.sectionType == SectionType.freeform
        expectLong = self.autoUpdatePolicy.lastSeconds > LONG_COMPUTATION_SECONDS or (freeform and not interactive)
        message = (_("Computing the free-form section through {count} curves...").format(count=len(self._sectionCurves()))
                   if freeform else _("Computing the ruled section..."))
        progress = None
        startTime = time.perf_counter()
        self._computing = True
        try:
            if expectLong:
                progress = slicer.util.createProgressDialog(windowTitle=_("Curved Sections"), labelText=message,
                                                            maximum=0)
                progress.setCancelButton(None)  # one library call: it cannot be interrupted midway
                slicer.app.processEvents()
            else:
                slicer.util.showStatusMessage(message, 2000)
            with slicer.util.WaitCursor():
                result = self.logic.computeSection(p)
        except CurvedSectionsError as error:
            self._showStatus(_("Cannot compute the section: {message}").format(message=error), error=True)
            return False
        except Exception as error:
            logging.exception("Curved section failed")
            text = _("Failed to compute the section: {message}").format(message=error)
            self._showStatus(text, error=True)
            if not interactive:
                slicer.util.errorDisplay(text, detailedText=traceback.format_exc())
            return False
        finally:
            self._computing = False
            self.autoUpdatePolicy.finished(time.perf_counter() - startTime)
            if progress is not None:
                progress.close()
        self.computationCount += 1
        self._showResult(result)
        self._showStatus(self._resultSummary(result))
        if self.autoUpdatePolicy.pending:  # changed while computing
            self._autoUpdateTimer.start()
        return True

    @staticmethod
    def _resultSummary(result) -> str:
        summary = result.summary()
        columns, rows = summary["imageSize"]
        step = summary["spacingMm"][0]
        if summary["sectionType"] == "freeform":
            text = _("Free-form section through {count} curves: {columns} x {rows} pixels of {step:g} mm, "
                     "surface {area:.0f} mm², {seconds:.2f} s.").format(
                count=summary["curveCount"], columns=columns, rows=rows, step=step, area=summary["surfaceAreaMm2"],
                seconds=result.seconds)
            angular = (summary["distortion"].get("angularDistortion") or {}).get("band")
            if angular:
                text += " " + _("Angular distortion near the reference curve: mean {mean:.3f}, max {max:.3f}.").format(
                    mean=angular["mean"], max=angular["max"])
            for warning in summary["warnings"]:
                text += "\n" + _("Warning: {warning}").format(warning=warning)
            return text
        return _("Ruled section: {columns} x {rows} pixels of {step:g} mm, curve {length:.1f} mm, {seconds:.2f} s.").format(
            columns=columns, rows=rows, step=step, length=summary["curveLengthMm"], seconds=result.seconds)

    def _showStatus(self, text: str, error: bool = False) -> None:
        """One readable message in the panel (red for errors); errors are logged too."""
        if error:
            logging.error(text)
        self.ui.statusLabel.text = text
        self.ui.statusLabel.styleSheet = "color: #c0392b" if error else ""

    # --- Views -----------------------------------------------------------------------------

    def showLayout(self) -> None:
        """The module's layout: slice views, 3D view and the flattened view F."""
        layoutManager = slicer.app.layoutManager()
        if layoutManager is None:
            return
        layoutId = self.logic.registerLayout()
        if layoutManager.layout != layoutId:
            layoutManager.setLayout(layoutId)
            slicer.app.processEvents()  # the new views get their size before they are fitted
        self._layoutShown = True
        self._installFlattenedViewObservers()
        p = self._parameterNode
        if p is not None and p.outputFlattenedVolume is not None:
            self._updateFlattenedViewLayers(fit=True)
            self._hideInFlattenedView(self._sectionCurves() + [p.outputSurfaceModel])
            threeDWidget = layoutManager.threeDWidget(0)
            if threeDWidget is not None:
                threeDWidget.threeDView().resetFocalPoint()

    def onLayoutChanged(self, layoutId) -> None:
        self._installFlattenedViewObservers()
        if self._flattenedSliceNode() is not None:
            self._updateFlattenedViewLayers(fit=True)

    def _flattenedSliceWidget(self):
        layoutManager = slicer.app.layoutManager()
        return layoutManager.sliceWidget(WidgetSupport.FLATTENED_VIEW_NAME) if layoutManager else None

    def _flattenedSliceNode(self):
        return WidgetSupport.sliceNodeByName(slicer.mrmlScene, WidgetSupport.FLATTENED_VIEW_NAME)

    def _showResult(self, result) -> None:
        p = self._parameterNode
        WidgetSupport.showVolumeInEmptyViews(slicer.mrmlScene, p.inputVolume)
        self._hideInFlattenedView(self._sectionCurves() + [result.outputs.surfaceModelNode])
        shape = result.image.shape
        self._updateFlattenedViewLayers(fit=shape != self._lastImageShape, force=True)
        self._lastImageShape = shape
        self._installFlattenedViewObservers()
        self._measurementTimer.start()

    def _updateFlattenedViewLayers(self, fit: bool = False, force: bool = False) -> None:
        """The flattened image in view F, with the grid overlay of a free-form section as its label layer
        (only when they changed, unless forced: turning the view resets it to the image's plane)."""
        p = self._parameterNode
        sliceNode = self._flattenedSliceNode()
        if p is None or sliceNode is None or p.outputFlattenedVolume is None:
            return
        overlay = None
        if p.sectionType == SectionType.freeform and p.showGridOverlay:
            overlay = p.outputGridOverlay
        key = (sliceNode.GetID(), p.outputFlattenedVolume.GetID(), overlay.GetID() if overlay else None)
        if key == self._lastLayersKey and not (force or fit):
            return
        self._lastLayersKey = key
        WidgetSupport.showInFlattenedView(sliceNode, p.outputFlattenedVolume, overlay)
        if fit:
            self.fitFlattenedView()

    def fitFlattenedView(self) -> None:
        sliceWidget = self._flattenedSliceWidget()
        if sliceWidget is not None:
            sliceWidget.sliceLogic().FitSliceToAll()

    def _hideInFlattenedView(self, nodes) -> None:
        """Patient-space nodes would be drawn at meaningless places on the flattened image."""
        sliceNode = self._flattenedSliceNode()
        if sliceNode is None:
            return
        for node in nodes:
            if node is not None:
                WidgetSupport.hideInView(node, sliceNode.GetID())

    # --- Flattened view <-> patient --------------------------------------------------------

    def _installFlattenedViewObservers(self) -> None:
        """Observes clicks in view F and the crosshair (its widget exists once the layout has shown it)."""
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        if crosshairNode is not None and not self.hasObserver(crosshairNode, vtk.vtkCommand.ModifiedEvent,
                                                              self._onCrosshairModified):
            self.addObserver(crosshairNode, vtk.vtkCommand.ModifiedEvent, self._onCrosshairModified)
        sliceWidget = self._flattenedSliceWidget()
        interactor = sliceWidget.sliceView().interactor() if sliceWidget is not None else None
        if interactor == self._flattenedViewInteractor:
            return
        self.removeObservers(self._onFlattenedViewPress)
        self.removeObservers(self._onFlattenedViewRelease)
        if interactor is not None:
            # Before the view's own interactor style (priority 0), which may abort the event.
            self.addObserver(interactor, vtk.vtkCommand.LeftButtonPressEvent, self._onFlattenedViewPress, priority=1.0)
            self.addObserver(interactor, vtk.vtkCommand.LeftButtonReleaseEvent, self._onFlattenedViewRelease,
                             priority=1.0)
        self._flattenedViewInteractor = interactor

    def _onFlattenedViewPress(self, interactor, event) -> None:
        self._pressPosition = interactor.GetEventPosition()

    def _onFlattenedViewRelease(self, interactor, event) -> None:
        press, self._pressPosition = self._pressPosition, None
        x, y = interactor.GetEventPosition()
        if press is None or max(abs(x - press[0]), abs(y - press[1])) > WidgetSupport.CLICK_TOLERANCE_PIXELS:
            return  # a drag: window/level or pan
        interactionNode = slicer.app.applicationLogic().GetInteractionNode()
        if interactionNode is not None and interactionNode.GetCurrentInteractionMode() != interactionNode.ViewTransform:
            return  # a click that places a markups point
        sliceNode = self._flattenedSliceNode()
        if sliceNode is not None:
            self.jumpToFlattenedPoint(WidgetSupport.displayToWorld(sliceNode, x, y))

    def jumpToFlattenedPoint(self, point_World):
        """Moves the crosshair and the patient slice views to the 3D point of a point of view F (given in
        the flattened volume's frame); returns that 3D point, or None off the section."""
        p = self._parameterNode
        flattened = p.outputFlattenedVolume if p else None
        if flattened is None:
            return None
        try:
            pick = WidgetSupport.flattenedPointToPatient(flattened, point_World)
        except CurvedSectionsError as error:
            self._showStatus(str(error), error=True)
            return None
        i, j = pick.pixel_IJ
        if pick.point_RAS is None:
            self.ui.cursorLabel.text = _("Pixel ({i:.1f}, {j:.1f}) is not on the section.").format(i=i, j=j)
            return None
        x, y, z = (float(value) for value in pick.point_RAS)
        self._setCursorMarker(point_World)
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        self._settingCrosshair = True
        try:
            if crosshairNode is not None:
                crosshairNode.SetCrosshairRAS(x, y, z)
            slicer.modules.markups.logic().JumpSlicesToLocation(x, y, z, True, WidgetSupport.PATIENT_VIEW_GROUP)
        finally:
            self._settingCrosshair = False
        self.ui.cursorLabel.text = _("Pixel ({i:.1f}, {j:.1f}) is at R {x:.1f}, A {y:.1f}, S {z:.1f} mm.").format(
            i=i, j=j, x=x, y=y, z=z)
        return pick.point_RAS

    def _onCrosshairModified(self, crosshairNode, event) -> None:
        if not self._settingCrosshair:
            self._crosshairTimer.start()

    def _updateCursorFromCrosshair(self) -> None:
        """Shift + move in view F jumps the patient views; elsewhere the crosshair is marked on view F."""
        p = self._parameterNode
        crosshairNode = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLCrosshairNode")
        flattenedSlice = self._flattenedSliceNode()
        if p is None or p.outputFlattenedVolume is None or crosshairNode is None or flattenedSlice is None:
            return
        point = crosshairNode.GetCrosshairRAS()
        cursorSliceNode = crosshairNode.GetCursorPositionXYZ([0.0, 0.0, 0.0])
        if cursorSliceNode is not None and cursorSliceNode.GetID() == flattenedSlice.GetID():
            self.jumpToFlattenedPoint(point)  # the crosshair was set in view F: its point is in the flattened frame
            return
        flattenedPoint = WidgetSupport.patientPointToFlattenedWorld(
            p.outputFlattenedVolume, point, WidgetSupport.crosshairTolerance(p.outputFlattenedVolume))
        self._setCursorMarker(flattenedPoint)

    def _setCursorMarker(self, point_World) -> None:
        """A marker on view F (only there, not saved with the scene); hidden when point_World is None."""
        flattenedSlice = self._flattenedSliceNode()
        if flattenedSlice is None:
            return
        marker = self._cursorMarkerNode
        if marker is None or marker.GetScene() is None:
            marker = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "CurvedSections cursor")
            marker.SetSaveWithScene(False)
            marker.SetHideFromEditors(True)
            marker.SetLocked(True)
            marker.CreateDefaultDisplayNodes()
            displayNode = marker.GetDisplayNode()
            displayNode.SetSaveWithScene(False)
            displayNode.SetGlyphTypeFromString("CrossDot2D")
            displayNode.SetGlyphScale(4.0)
            displayNode.SetSelectedColor(1.0, 0.85, 0.1)
            displayNode.SetPointLabelsVisibility(False)
            self._cursorMarkerNode = marker
        WidgetSupport.showOnlyInView(marker, flattenedSlice.GetID())
        if point_World is None:
            marker.GetDisplayNode().SetVisibility(False)
            return
        if marker.GetNumberOfControlPoints() == 0:
            marker.AddControlPoint(vtk.vtkVector3d(*point_World))
        else:
            marker.SetNthControlPointPosition(0, *point_World)
        marker.GetDisplayNode().SetVisibility(True)

    # --- Measuring on the flattened view ---------------------------------------------------

    def onMeasurementMarkupsChanged(self, markupsNode) -> None:
        if markupsNode is not None and markupsNode in self._sectionCurves():
            self._showStatus(_("{name} is an input of the section; measure with a markups placed on view F.").format(
                name=markupsNode.GetName()), error=True)
            self.ui.measurementMarkupsSelector.setCurrentNode(None)
            return
        self.ui.measurementPlaceWidget.setCurrentNode(markupsNode)
        flattenedSlice = self._flattenedSliceNode()
        if markupsNode is not None and flattenedSlice is not None:
            WidgetSupport.showOnlyInView(markupsNode, flattenedSlice.GetID())
        self._observeMeasurement(markupsNode)
        self._updateGuiFromParameterNode()
        self.updateMeasurement()

    def _observeMeasurement(self, markupsNode) -> None:
        self.removeObservers(self._onMeasurementModified)
        for event in (slicer.vtkMRMLMarkupsNode.PointModifiedEvent, slicer.vtkMRMLMarkupsNode.PointAddedEvent,
                      slicer.vtkMRMLMarkupsNode.PointRemovedEvent, slicer.vtkMRMLMarkupsNode.PointPositionDefinedEvent):
            if markupsNode is not None:
                self.addObserver(markupsNode, event, self._onMeasurementModified)
        self._observedMeasurement = markupsNode

    def _onMeasurementModified(self, caller, event) -> None:
        self._measurementTimer.start()

    def updateMeasurement(self) -> None:
        """3D coordinates of points, or image and surface lengths of a line or curve, placed on view F."""
        p = self._parameterNode
        markupsNode = self.ui.measurementMarkupsSelector.currentNode()
        flattened = p.outputFlattenedVolume if p else None
        if markupsNode is None or flattened is None:
            self.ui.measurementResultLabel.text = ""
            return
        try:
            reading = WidgetSupport.readMarkupsOnFlattened(flattened, markupsNode)
        except CurvedSectionsError as error:
            self.ui.measurementResultLabel.text = str(error)
            return
        self.ui.measurementResultLabel.text = self._measurementText(reading)

    @staticmethod
    def _measurementText(reading) -> str:
        if reading["kind"] == "incomplete":
            return _("Place a second point on view F.")
        if reading["kind"] == "length":
            text = _("Length in the image: {image:.2f} mm. Along the surface: {surface:.2f} mm ({difference:+.2%}).").format(
                image=reading["imageLengthMm"], surface=reading["surfaceLengthMm"], difference=reading["relativeDifference"])
            if not reading["alongPreservedOrientation"]:
                text += " " + _("A free-form flattening keeps lengths only along the image columns: the surface "
                                "length is the true one.")
            return text
        lines = []
        for point in reading["points"][:LISTED_POINTS]:
            i, j = point.pixel_IJ
            if point.point_RAS is None:
                lines.append(_("{label}: pixel ({i:.1f}, {j:.1f}) is not on the section").format(label=point.label, i=i, j=j))
            else:
                x, y, z = point.point_RAS
                lines.append(_("{label}: R {x:.1f}, A {y:.1f}, S {z:.1f} mm").format(label=point.label, x=x, y=y, z=z))
        if len(reading["points"]) > LISTED_POINTS:
            lines.append(_("... and {count} more").format(count=len(reading["points"]) - LISTED_POINTS))
        return "\n".join(lines) or _("Place points on view F.")

    def onMapMeasurementToPatient(self) -> None:
        """A copy of the measurement markups in the patient (curves follow the surface)."""
        p = self._parameterNode
        markupsNode = self.ui.measurementMarkupsSelector.currentNode()
        if p is None or p.outputFlattenedVolume is None or markupsNode is None:
            return
        try:
            patientNode = Measurement.mapMarkupsToPatient(slicer.mrmlScene, p.outputFlattenedVolume, markupsNode)
        except CurvedSectionsError as error:
            self._showStatus(_("Cannot map {name} to the patient: {message}").format(
                name=markupsNode.GetName(), message=error), error=True)
            return
        self._hideInFlattenedView([patientNode])
        self._showStatus(_("Created {name} in the patient.").format(name=patientNode.GetName()))

    # --- Development -----------------------------------------------------------------------

    def onReload(self) -> None:
        """Reload the library submodules too, so that edits to CurvedSectionsLib take effect."""
        import importlib
        import sys

        loaded = [f"{LIBRARY_PACKAGE}.{name}" for name in LIBRARY_SUBMODULES]
        loaded += sorted(name for name in sys.modules if name.startswith(LIBRARY_PACKAGE + ".") and name not in loaded)
        for name in [LIBRARY_PACKAGE] + loaded:
            if name in sys.modules:
                logging.info(f"Reloading {name}")
                importlib.reload(sys.modules[name])
        ScriptedLoadableModuleWidget.onReload(self)


#
# CurvedSectionsLogic
#


class CurvedSectionsLogic(ScriptedLoadableModuleLogic):
    """Hands the work to CurvedSectionsLib; usable from the Python console without the widget.

    One library logic is kept per scene: it caches what an interactive update can reuse (the PCA frame of
    an unchanged curve, the free-form surface when only the flattening changes).
    """

    def __init__(self) -> None:
        ScriptedLoadableModuleLogic.__init__(self)
        self._sectionLogic = None

    def getParameterNode(self):
        return CurvedSectionsParameterNode(super().getParameterNode())

    def sectionLogic(self, scene=None) -> CurvedSectionsLibLogic:
        scene = scene or slicer.mrmlScene
        if self._sectionLogic is None or self._sectionLogic.scene is not scene:
            self._sectionLogic = CurvedSectionsLibLogic(scene)
        return self._sectionLogic

    def computeSection(self, parameterNode):
        """The section the parameter node describes; its output nodes are reused (created when empty)
        and stored back. Raises CurvedSectionsError (a ValueError) with a readable message on bad input."""
        p = parameterNode
        outputs = WidgetSupport.sectionOutputs(p)
        if p.sectionType == SectionType.freeform:
            result = self.sectionLogic().computeFreeformSection(
                p.inputVolume, WidgetSupport.presentCurves(p.inputCurves),
                WidgetSupport.freeformSectionParameters(p, slicer.mrmlScene), outputs)
        else:
            result = self.sectionLogic().computeRuledSection(p.inputVolume, p.inputCurve,
                                                             WidgetSupport.ruledSectionParameters(p), outputs)
        WidgetSupport.storeOutputs(p, result.outputs)
        return result

    def process(self, inputVolume, inputCurve, rotationDeg=0.0, halfWidthMm=40.0, stepMm=1.0,
                interpolation="linear", outputSurfaceModel=None, outputFlattenedVolume=None,
                showResult=True):
        """Compute the ruled section of inputVolume along inputCurve (for the Python console).

        Output nodes that are None are created. Returns the library's result: result.outputs holds the
        output nodes, result.image the flattened image, result.grid the surface geometry.
        Raises CurvedSectionsError (a ValueError) with a readable message on bad input.
        """
        parameters = RuledSectionParameters(rotationDeg=float(rotationDeg), halfWidthMm=float(halfWidthMm),
                                            stepMm=float(stepMm), interpolation=str(interpolation))
        # Reuse the mapping volume of the last computation, so Apply updates nodes instead of adding them.
        mappingVolume = outputFlattenedVolume.GetNodeReference(MAPPING_REFERENCE_ROLE) if outputFlattenedVolume else None
        outputs = SectionOutputs(surfaceModelNode=outputSurfaceModel, flattenedVolumeNode=outputFlattenedVolume,
                                 mappingVolumeNode=mappingVolume)
        result = self.sectionLogic().computeRuledSection(inputVolume, inputCurve, parameters, outputs)
        if showResult:
            self.showFlattenedVolume(result.outputs.flattenedVolumeNode)
        return result

    @staticmethod
    def registerLayout() -> int:
        """Registers the module's layout (3D view, slice views, flattened view F); returns its id."""
        layoutNode = slicer.app.layoutManager().layoutLogic().GetLayoutNode()
        return WidgetSupport.registerLayout(layoutNode)

    @staticmethod
    def showFlattenedVolume(volumeNode, viewName="Red") -> None:
        """Show the flattened section in one slice view, in its own plane, fitted to the view."""
        layoutManager = slicer.app.layoutManager()
        if not volumeNode or layoutManager is None or layoutManager.sliceWidget(viewName) is None:
            return
        sliceWidget = layoutManager.sliceWidget(viewName)
        WidgetSupport.showInFlattenedView(sliceWidget.mrmlSliceNode(), volumeNode)
        sliceWidget.sliceLogic().FitSliceToAll()


#
# CurvedSectionsTest
#


class CurvedSectionsTest(ScriptedLoadableModuleTest):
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
                     self.test_ClickInTheFlattenedViewJumpsTheSliceViewsToIts3DPoint,
                     self.test_MarkupsPlacedOnTheFlattenedViewAreMeasured,
                     self.test_WidgetShowsErrorsInThePanel):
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
        from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS

        volumeNode, _unused = self._phantomScene("Aorta")
        curves = []
        for name, points in zip(("arch", "branches lower", "branches upper"),
                                aortaTreeBoundaryCurves_RAS(self._getPhantom())):
            curve = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", name)
            slicer.util.updateMarkupsControlPointsFromArray(curve, points)
            curves.append(curve)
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

        widget.ui.freeformCurvesListWidget.setCurrentRow(2)
        widget.ui.removeFreeformCurveButton.click()
        self.assertEqual(list(p.inputCurves), [arch, lower])
        widget.ui.freeformCurvesListWidget.setCurrentRow(1)
        widget.ui.removeFreeformCurveButton.click()
        self.assertFalse(widget.ui.applyButton.enabled)  # one curve is not enough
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
        i, j = columns // 3, rows // 2
        self.assertTrue(np.all(np.isfinite(mapping[j, i])))
        x, y = np.rint(WidgetSupport.worldToDisplay(sliceNode, Measurement.pixelsToFlattenedWorld(flattened, [[i, j]])[0]))
        expected = WidgetSupport.flattenedPointToPatient(flattened, WidgetSupport.displayToWorld(sliceNode, x, y)).point_RAS
        self.assertIsNotNone(expected)

        interactionNode = slicer.app.applicationLogic().GetInteractionNode()
        interactionNode.SetCurrentInteractionMode(interactionNode.ViewTransform)
        interactor = sliceWidget.sliceView().interactor()
        interactor.SetEventPosition(int(x), int(y))
        interactor.InvokeEvent(vtk.vtkCommand.LeftButtonPressEvent)
        interactor.InvokeEvent(vtk.vtkCommand.LeftButtonReleaseEvent)
        slicer.app.processEvents()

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
