"""The module logic: hands the parameter node to the headless library; the module's layout."""

import slicer
from slicer.ScriptedLoadableModule import ScriptedLoadableModuleLogic

from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.views import CrossSectionViews, WidgetSupport
from CurvedSectionsLib.Logic import SectionLogic
from CurvedSectionsLib.Logic import RuledSectionParameters, SectionOutputs
# The library makes the flattened volume reference its mapping volume under this role.
from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE

from .Parameters import CurvedSectionsParameterNode, LumenSource


def registerLayout() -> None:
    """Registers the module's layout with the application's layout manager (none without a main window)."""
    if slicer.app.layoutManager() is not None:
        CurvedSectionsLogic.registerLayout()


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

    def sectionLogic(self, scene=None) -> SectionLogic:
        """The library's logic of the scene: a CrossSectionLogic, the SectionLogic with cross-sections."""
        scene = scene or slicer.mrmlScene
        if self._sectionLogic is None or self._sectionLogic.scene is not scene:
            self._sectionLogic = CrossSectionLogic(scene)
        return self._sectionLogic

    @staticmethod
    def crossSectionParameters(parameterNode) -> CrossSectionParameters:
        p = parameterNode
        threshold = p.lumenThresholdHu if p.lumenSource == LumenSource.threshold else None
        return CrossSectionParameters(spacingMm=p.crossSectionSpacingMm or None, sizeMm=p.crossSectionSizeMm,
                                      stepMm=p.crossSectionStepMm, interpolation=p.interpolation,
                                      lumenThresholdHu=threshold)

    def computeCrossSections(self, parameterNode, progress=None):
        """Cross-sections along the parameter node's curve into its straightened volume (made the first time), with
        the table, lumen profile and current plane (CrossSectionViews); returns (result, view nodes)."""
        p = parameterNode
        segment = p.lumenSource == LumenSource.segment
        result, nodes = CrossSectionViews.computeCrossSectionsWithViews(
            self.sectionLogic(), p.inputVolume, p.inputCurve, self.crossSectionParameters(p),
            p.lumenSegmentation if segment else None, p.outputStraightenedVolume, progress,
            segmentId=p.lumenSegmentId if segment else None)
        p.outputStraightenedVolume = result.outputs.straightenedVolumeNode
        return result, nodes

    def computeRotationSeries(self, parameterNode, progress=None):
        """The rotational series (rotationCount ruled sections over 180 degrees from rotationDeg) of the parameter
        node's curve, into its rotation series volume (made the first time); returns (series, volume node)."""
        p = parameterNode
        series = self.sectionLogic().computeRotationSeries(
            p.inputVolume, p.inputCurve, WidgetSupport.ruledSectionParameters(p), int(p.rotationCount), progress)
        node = CrossSectionViews.updateRotationSeriesNode(slicer.mrmlScene, series, p.outputRotationSeries,
                                                          p.inputCurve.GetName())
        p.outputRotationSeries = node
        return series, node

    @staticmethod
    def registerCrossSectionLayout() -> int:
        """Registers the cross-sections layout (3D view, straightened volume across and along, lumen profile)."""
        return CrossSectionViews.registerCrossSectionLayout(slicer.app.layoutManager().layoutLogic().GetLayoutNode())

    def computeSection(self, parameterNode, progress=None, preview: bool = False):
        """The section the parameter node describes; its output nodes are reused (created when empty)
        and stored back. Raises CurvedSectionsError (a ValueError) with a readable message on bad input.

        progress: None, or a callback progress(fraction, message) called between the stages, which may
        raise SectionCancelled to stop before anything in the scene changed (see CurvedSectionsLib.Logic).
        preview: a free-form section computed while a control point is dragged (FreeformSectionParameters.preview).
        """
        p = parameterNode
        result = self.sectionLogic().computeSection(  # the one dispatch on the section type
            WidgetSupport.plainValue(p.sectionType), p.inputVolume, WidgetSupport.sectionCurves(p),
            WidgetSupport.sectionParameters(p, slicer.mrmlScene, preview), WidgetSupport.sectionOutputs(p), progress)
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
