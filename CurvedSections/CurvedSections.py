"""3D Slicer module "Curved Sections": a thin GUI over the headless CurvedSectionsLib library.

All computation lives in CurvedSectionsLib (usable without Slicer); this file only holds the
module description, the widget bound to a typed parameter node, a logic class that passes the
parameter values to the library, and a self-test on a synthetic phantom.
"""

import logging
import traceback
from typing import Annotated, Optional

import vtk

import slicer
from slicer import vtkMRMLMarkupsCurveNode, vtkMRMLModelNode, vtkMRMLScalarVolumeNode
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

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import CurvedSectionsLogic as CurvedSectionsLibLogic
from CurvedSectionsLib.Logic import RuledSectionParameters, SectionOutputs
# The library makes the flattened volume reference its mapping volume under this role.
from CurvedSectionsLib.MrmlAdapters import MAPPING_REFERENCE_ROLE

HOMEPAGE = "https://github.com/curved-sections/SlicerCurvedSections"

# Library submodules, dependencies first, reloaded by the "Reload" button of developer mode.
LIBRARY_PACKAGE = "CurvedSectionsLib"
LIBRARY_SUBMODULES = ["Errors", "Curves", "RuledSurface", "CoonsSurface", "Flattening", "Sampling", "Phantom", "MrmlAdapters", "FileIO",
                      "Logic", "Mapping", "Measurement", "Outputs", "Demo", "Cli"]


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
Cuts a volume with a ruled surface that passes through a markups curve and shows the surface unrolled
(flattened) as a 2D image, so that a curved structure can be seen whole in one view.
All rulings are parallel: by default they follow the normal of the plane that best fits the curve,
and the rotation turns them about the curve's main axis.
<ol>
<li>Select the input volume and a markups curve placed along the structure of interest
(for example the aorta, or the dental arch for a panoramic view).</li>
<li>Set the rotation of the rulings, the half-width of the section on each side of the curve and the sampling step.</li>
<li>Click Apply. The surface is shown in 3D as a model and the flattened section as a single-slice volume.
For a planar curve the curve lies on the middle row of the flattened image; otherwise it runs up and down the image.
Distances measured on the flattened image are true distances on the surface.</li>
</ol>
Moving a control point of the curve and clicking Apply again updates the same output nodes.
""")
        self.parent.helpText += _('See the <a href="{url}">module documentation</a>.').format(url=HOMEPAGE)
        self.parent.acknowledgementText = _("""
The method follows L. Saroul, S. Gerlach, R. D. Hersch, "Exploring curved anatomic structures with surface sections",
Proceedings of IEEE Visualization 2003.
""")


#
# CurvedSectionsParameterNode
#


@parameterNodeWrapper
class CurvedSectionsParameterNode:
    """The module's state, saved with the scene.

    inputVolume - the volume that is cut.
    inputCurve - the curve the surface follows.
    rotationDeg - rotation of the (parallel) rulings about the curve's main axis, in degrees.
    halfWidthMm - extent of the surface along the rulings on either side of the curve, in mm.
    stepMm - sampling step along the curve and along the rulings, in mm.
    interpolation - how the volume is sampled.
    outputSurfaceModel - the ruled surface as a model (created when empty).
    outputFlattenedVolume - the flattened section as a single-slice volume (created when empty).
    """

    inputVolume: vtkMRMLScalarVolumeNode
    inputCurve: vtkMRMLMarkupsCurveNode
    rotationDeg: Annotated[float, WithinRange(-180, 180)] = 0
    halfWidthMm: Annotated[float, WithinRange(0.1, 500)] = 40
    stepMm: Annotated[float, WithinRange(0.05, 20)] = 1
    interpolation: Annotated[str, Choice(["nearest", "linear", "cubic"])] = "linear"
    outputSurfaceModel: vtkMRMLModelNode
    outputFlattenedVolume: vtkMRMLScalarVolumeNode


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

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)

        uiWidget = slicer.util.loadUI(self.resourcePath("UI/CurvedSections.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        # The .ui connects mrmlSceneChanged(vtkMRMLScene*) to setMRMLScene of every node selector.
        uiWidget.setMRMLScene(slicer.mrmlScene)

        self.logic = CurvedSectionsLogic()

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        self.ui.applyButton.connect("clicked(bool)", self.onApplyButton)

        self.initializeParameterNode()

    def cleanup(self) -> None:
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()

    def exit(self) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._checkCanApply)

    def onSceneStartClose(self, caller, event) -> None:
        self.setParameterNode(None)

    def onSceneEndClose(self, caller, event) -> None:
        if self.parent.isEntered:
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())
        # Preselect inputs to save the user a few clicks.
        if not self._parameterNode.inputVolume:
            self._parameterNode.inputVolume = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLScalarVolumeNode")
        if not self._parameterNode.inputCurve:
            self._parameterNode.inputCurve = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLMarkupsCurveNode")

    def setParameterNode(self, inputParameterNode: Optional[CurvedSectionsParameterNode]) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._checkCanApply)
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            # Each bound widget of the .ui carries a "SlicerParameterName" dynamic property.
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent, self._checkCanApply)
        self._checkCanApply()

    def _checkCanApply(self, caller=None, event=None) -> None:
        canApply = bool(self._parameterNode and self._parameterNode.inputVolume and self._parameterNode.inputCurve)
        self.ui.applyButton.enabled = canApply
        self.ui.applyButton.toolTip = (_("Compute the curved section") if canApply
                                       else _("Select an input volume and an input curve"))

    def onApplyButton(self) -> None:
        p = self._parameterNode
        try:
            with slicer.util.WaitCursor():
                result = self.logic.process(
                    p.inputVolume, p.inputCurve,
                    rotationDeg=p.rotationDeg, halfWidthMm=p.halfWidthMm, stepMm=p.stepMm,
                    interpolation=p.interpolation,
                    outputSurfaceModel=p.outputSurfaceModel, outputFlattenedVolume=p.outputFlattenedVolume)
        except CurvedSectionsError as e:
            slicer.util.errorDisplay(_("Cannot compute the curved section: {message}").format(message=e))
            return
        except Exception as e:
            logging.exception("Curved section failed")
            slicer.util.errorDisplay(_("Failed to compute the curved section: {message}").format(message=e),
                                     detailedText=traceback.format_exc())
            return
        p.outputSurfaceModel = result.outputs.surfaceModelNode
        p.outputFlattenedVolume = result.outputs.flattenedVolumeNode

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
    """Hands the work to CurvedSectionsLib; usable from the Python console without the widget."""

    def __init__(self) -> None:
        ScriptedLoadableModuleLogic.__init__(self)

    def getParameterNode(self):
        return CurvedSectionsParameterNode(super().getParameterNode())

    def process(self, inputVolume, inputCurve, rotationDeg=0.0, halfWidthMm=40.0, stepMm=1.0,
                interpolation="linear", outputSurfaceModel=None, outputFlattenedVolume=None,
                showResult=True):
        """Compute the ruled section of inputVolume along inputCurve.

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
        result = CurvedSectionsLibLogic(slicer.mrmlScene).computeRuledSection(inputVolume, inputCurve, parameters,
                                                                               outputs)
        if showResult:
            self.showFlattenedVolume(result.outputs.flattenedVolumeNode)
        return result

    @staticmethod
    def showFlattenedVolume(volumeNode, viewName="Red") -> None:
        """Show the flattened section in one slice view, in its own plane, fitted to the view."""
        layoutManager = slicer.app.layoutManager()
        if not volumeNode or layoutManager is None or layoutManager.sliceWidget(viewName) is None:
            return
        sliceWidget = layoutManager.sliceWidget(viewName)
        sliceLogic = sliceWidget.sliceLogic()
        sliceLogic.GetSliceCompositeNode().SetBackgroundVolumeID(volumeNode.GetID())
        sliceWidget.mrmlSliceNode().RotateToVolumePlane(volumeNode)
        sliceLogic.FitSliceToAll()


#
# CurvedSectionsTest
#


class CurvedSectionsTest(ScriptedLoadableModuleTest):
    """Runs the module logic on the library's synthetic phantom (no network access)."""

    _phantom = None  # built once, it takes a few seconds

    def setUp(self):
        slicer.mrmlScene.Clear()

    def runTest(self):
        for test in (self.test_PanoramicOfThePlanarDentalArchHasTheExpectedSize,
                     self.test_SectionAlongTheAortaIsBrightOnTheCurve,
                     self.test_MovingAControlPointChangesTheSection,
                     self.test_BadInputRaisesAReadableError):
            self.setUp()
            test()

    def _phantomScene(self, curveName):
        from CurvedSectionsLib.Phantom import makePhantom

        if CurvedSectionsTest._phantom is None:
            CurvedSectionsTest._phantom = makePhantom()
        phantom = CurvedSectionsTest._phantom
        volumeNode = slicer.util.addVolumeFromArray(phantom.array_KJI, ijkToRAS=phantom.ijkToRas,
                                                    name="CurvedSectionsPhantom")
        points = phantom.aortaControlPoints_RAS if curveName == "Aorta" else phantom.dentalArchControlPoints_RAS
        curveNode = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsCurveNode", curveName)
        slicer.util.updateMarkupsControlPointsFromArray(curveNode, points)
        return volumeNode, curveNode

    def _assertNodeHoldsTheImage(self, result):
        import numpy as np

        array = slicer.util.arrayFromVolume(result.outputs.flattenedVolumeNode)
        self.assertEqual(array.shape, (1,) + result.image.shape)  # one slice, rows x columns
        np.testing.assert_allclose(array[0], result.image)
        self.assertGreater(result.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints(), 0)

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
