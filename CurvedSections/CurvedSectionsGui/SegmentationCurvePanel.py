"""Curve from segmentation in the module panel (a mixin of CurvedSectionsWidget: it uses the panel's ui, parameter
node and helpers): a segment of a segmentation node becomes a markups curve along its centerline, made the ruled
section's curve (or appended to the free-form curves), an ordinary curve the user can edit.

The section is built in code and put after Inputs (the .ui is not edited). The curve comes from the library
(CurvedSectionsLib.segmentation.SegmentationCurves), or from SlicerVMTK's Extract Centerline logic where that
extension is installed and "Use SlicerVMTK" is checked.

Undo removes the nodes the last Create curve added (found by comparing the scene's nodes before and after) and
restores the curve selection it replaced. Slicer's scene undo is not used: it records only nodes whose undo is
enabled, and the parameter node's references are not among them.
"""

import types

import ctk
import qt
import vtk

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.views import WidgetSupport

from .Parameters import SectionType

VMTK_MODULE = "ExtractCenterline"  # SlicerVMTK's module (ExtractCenterline/ExtractCenterline.py)
# Extract Centerline's defaults (ExtractCenterlineLogic.setDefaultParameters): surface preprocessing, sampling.
VMTK_TARGET_POINTS = 5000
VMTK_DECIMATION_AGGRESSIVENESS = 4.0
VMTK_SAMPLING_MM = 1.0


class SegmentationCurvePanelMixin:
    """The Curve from segmentation section: segment selector, options, Create curve and Undo."""

    def setupSegmentationCurvePanel(self, uiWidget) -> None:
        """Builds the section and inserts it after the Inputs section of the .ui's layout."""
        section = ctk.ctkCollapsibleButton()
        section.text = _("Curve from segmentation")
        section.collapsed = True
        form = qt.QFormLayout(section)
        selector = slicer.qMRMLSegmentSelectorWidget()
        selector.noneEnabled = True
        selector.setMRMLScene(slicer.mrmlScene)
        selector.toolTip = _("The segment whose centerline becomes the curve (a vessel, an airway, a canal).")
        form.addRow(_("Segment:"), selector)
        branches = qt.QCheckBox()
        branches.toolTip = _("One more curve for each side branch of a vessel tree (the main path is the section's "
                             "curve).")
        form.addRow(_("Branches:"), branches)
        spacing = qt.QDoubleSpinBox()
        spacing.minimum, spacing.maximum, spacing.decimals, spacing.singleStep = 0.0, 50.0, 1, 0.5
        spacing.suffix = " mm"
        spacing.specialValueText = _("automatic")
        spacing.toolTip = _("Control points at most this far apart; automatic: the largest spacing (at most 10 mm) "
                            "for which the curve stays within 0.4 mm of the centerline.")
        form.addRow(_("Point spacing:"), spacing)
        useVmtk = qt.QCheckBox(_("Use SlicerVMTK"))
        useVmtk.toolTip = _("Compute the centerline with SlicerVMTK's Extract Centerline (from the segment's "
                            "surface) instead of this module's own method.")
        form.addRow(useVmtk)
        vmtkAvailable = self._vmtkAvailable()
        if not vmtkAvailable:
            useVmtk.hide()  # after addRow: a widget without a parent would show as a window of its own
        buttons = qt.QWidget()
        row = qt.QHBoxLayout(buttons)
        row.setContentsMargins(0, 0, 0, 0)
        create, undo = qt.QPushButton(_("Create curve")), qt.QPushButton(_("Undo"))
        create.toolTip = _("Make the segment's centerline the section's curve (an ordinary, editable curve).")
        undo.toolTip = _("Remove the curves the last Create curve made and restore the curve selection.")
        row.addWidget(create)
        row.addWidget(undo)
        form.addRow(buttons)
        layout = uiWidget.layout()
        layout.insertWidget(layout.indexOf(self.ui.inputsCollapsibleButton) + 1, section)
        self._segmentationCurveWidgets = types.SimpleNamespace(
            section=section, selector=selector, branches=branches, spacing=spacing, useVmtk=useVmtk,
            vmtkAvailable=vmtkAvailable, create=create, undo=undo)
        self._segmentationCurveUndo = None
        selector.connect("currentNodeChanged(vtkMRMLNode*)", self._updateSegmentationCurveButtons)
        selector.connect("currentSegmentChanged(QString)", self._updateSegmentationCurveButtons)
        create.connect("clicked(bool)", self.onCreateCurveFromSegmentation)
        undo.connect("clicked(bool)", self.onUndoCurveFromSegmentation)
        self._updateSegmentationCurveButtons()

    @staticmethod
    def _vmtkAvailable() -> bool:
        return slicer.app.moduleManager().module(VMTK_MODULE) is not None

    def _updateSegmentationCurveButtons(self, *unused) -> None:
        widgets = self._segmentationCurveWidgets
        widgets.create.enabled = bool(widgets.selector.currentNode() and widgets.selector.currentSegmentID())
        widgets.undo.enabled = self._segmentationCurveUndo is not None

    def selectSegmentForCurve(self, segmentationNode, segmentId) -> None:
        """Selects a segment in the section (as the user would)."""
        self._segmentationCurveWidgets.selector.setCurrentNode(segmentationNode)
        self._segmentationCurveWidgets.selector.setCurrentSegmentID(segmentId)
        self._updateSegmentationCurveButtons()

    def onCreateCurveFromSegmentation(self) -> None:
        widgets = self._segmentationCurveWidgets
        segmentationNode, segmentId = widgets.selector.currentNode(), widgets.selector.currentSegmentID()
        if self._parameterNode is None or segmentationNode is None or not segmentId:
            return
        spacingMm = widgets.spacing.value or None
        useVmtk = widgets.vmtkAvailable and widgets.useVmtk.checked
        qt.QApplication.setOverrideCursor(qt.Qt.WaitCursor)
        try:
            curves, warnings = self.createCurveFromSegment(segmentationNode, segmentId, widgets.branches.checked,
                                                           spacingMm, useVmtk)
        except CurvedSectionsError as error:
            self._showStatus(_("No curve from the segment: {message}").format(message=error), error=True)
            return
        finally:
            qt.QApplication.restoreOverrideCursor()
        message = _("Created {names} along the segment's centerline.").format(
            names=", ".join(curve.GetName() for curve in curves))
        self._showStatus(" ".join([message] + list(warnings)))

    def createCurveFromSegment(self, segmentationNode, segmentId, branches=False, spacingMm=None, useVmtk=False):
        """(curve nodes, warnings): the segment's centerline curves, the first made the section's curve; what
        Undo removes is recorded. Raises CurvedSectionsError, the scene left as it was."""
        p = self._parameterNode
        scene = slicer.mrmlScene
        before = {scene.GetNthNode(index).GetID() for index in range(scene.GetNumberOfNodes())}
        selection = (p.inputCurve, list(p.inputCurves))
        warnings = []
        try:
            if useVmtk:
                curves = self._vmtkCurves(segmentationNode, segmentId, branches, spacingMm)
            else:  # imported here: the centerline needs scipy and scikit-image, which the rest of the module does not
                try:
                    from CurvedSectionsLib.segmentation import SegmentationCurves
                except ImportError as error:
                    raise CurvedSectionsError(_("the centerline needs scipy and scikit-image "
                                                "(slicer.util.pip_install): {error}").format(error=error)) from None
                curves = SegmentationCurves.curveFromSegment(segmentationNode, segmentId, pointSpacingMm=spacingMm,
                                                             branches=branches, warnings=warnings)
        except Exception as error:  # what SlicerVMTK added is removed too; its errors are not ours
            for node in self._nodesAddedSince(before):
                if scene.IsNodePresent(node):  # a display node may have gone with its node
                    scene.RemoveNode(node)
            if isinstance(error, CurvedSectionsError) or not useVmtk:
                raise
            raise CurvedSectionsError(_("SlicerVMTK: {message}").format(message=error)) from error
        created = self._nodesAddedSince(before)
        self._segmentationCurveUndo = (created, selection)
        for curve in curves:
            WidgetSupport.showCurveAsTube(curve, p.tubeDiameterMm)
        self._hideInFlattenedView(curves)
        if p.sectionType == SectionType.freeform:
            existing = self._freeformCurves()
            self.setFreeformCurves(existing + [curves[0]], len(existing))
        else:
            p.inputCurve = curves[0]
        self._updateSegmentationCurveButtons()
        return curves, warnings

    @staticmethod
    def _nodesAddedSince(nodeIds) -> list:
        scene = slicer.mrmlScene
        nodes = [scene.GetNthNode(index) for index in range(scene.GetNumberOfNodes())]
        return [node for node in nodes if node.GetID() not in nodeIds]

    def onUndoCurveFromSegmentation(self) -> None:
        """Removes the nodes the last Create curve added (those still in the scene) and restores the selection."""
        if self._segmentationCurveUndo is None:
            return
        created, (inputCurve, inputCurves) = self._segmentationCurveUndo
        self._segmentationCurveUndo = None
        scene = slicer.mrmlScene
        present = lambda node: node is not None and scene.IsNodePresent(node)  # noqa: E731
        p = self._parameterNode
        if p is not None:
            p.inputCurve = inputCurve if present(inputCurve) and inputCurve not in created else None
            p.inputCurves = [curve for curve in inputCurves if present(curve) and curve not in created]
        for node in created:
            if present(node):
                scene.RemoveNode(node)
        self._updateSegmentationCurveButtons()
        self._showStatus(_("Removed the curves made from the segment."))

    def _vmtkCurves(self, segmentationNode, segmentId, branches, spacingMm) -> list:
        """The centerline curves of SlicerVMTK's Extract Centerline logic (its network gives the end points:
        the widest first, then the farthest from it, or every one with branches). Like Extract Centerline, it adds
        the closed surface representation to the segmentation."""
        logic = slicer.util.getModuleLogic(VMTK_MODULE)
        segmentName = segmentationNode.GetSegmentation().GetSegment(segmentId).GetName()
        surface = logic.polyDataFromNode(segmentationNode, segmentId)
        if surface is None or surface.GetNumberOfPoints() == 0:
            raise CurvedSectionsError(_("segment {name} has no surface").format(name=segmentName))
        surface = logic.preprocess(surface, VMTK_TARGET_POINTS, VMTK_DECIMATION_AGGRESSIVENESS, False)
        endPoints = logic.getEndPoints(logic.extractNetwork(surface, None), None)
        if len(endPoints) < 2:
            raise CurvedSectionsError(_("SlicerVMTK found fewer than two ends of segment {name}").format(
                name=segmentName))
        if not branches:
            start = endPoints[0]
            endPoints = [start, max(endPoints[1:], key=lambda point: vtk.vtkMath.Distance2BetweenPoints(start, point))]
        scene = slicer.mrmlScene
        endPointsNode = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "CenterlineEndPoints")
        try:
            for position in endPoints:
                endPointsNode.AddControlPoint(vtk.vtkVector3d(position))
            endPointsNode.SetNthControlPointSelected(0, False)  # the unselected point is the start
            centerline, _voronoi = logic.extractCenterline(surface, endPointsNode, spacingMm or VMTK_SAMPLING_MM)
        finally:
            scene.RemoveNode(endPointsNode)
        before = {scene.GetNthNode(index).GetID() for index in range(scene.GetNumberOfNodes())}
        mainCurve = scene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", f"{segmentName}-centerline")
        logic.createCurveTreeFromCenterline(centerline, mainCurve, None, spacingMm or VMTK_SAMPLING_MM)
        others = [node for node in self._nodesAddedSince(before)
                  if node.IsA("vtkMRMLMarkupsCurveNode") and node is not mainCurve]
        return [mainCurve] + others
