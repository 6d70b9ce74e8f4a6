"""The free-form curve list, the place widget and New curve of the module panel (a mixin of
CurvedSectionsWidget: it uses the panel's ui, parameter node and helpers)."""

import qt

import slicer
from slicer.i18n import tr as _

from CurvedSectionsLib.views import WidgetSupport

from .Parameters import SectionType


class CurveListMixin:
    """The ordered curves of a free-form section (Add, Remove, Up, Down), the curve the place widget adds
    points to, and New curve."""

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
        curve = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode",
                                                   slicer.mrmlScene.GenerateUniqueName(baseName))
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
