"""3D Slicer module "Curved Sections": the module file, thin; the user interface is in CurvedSectionsGui, all
computation in the headless CurvedSectionsLib library.

CurvedSectionsLib (usable without Slicer) computes the sections (Logic), measures (Measurement) and does
what the widget does with MRML nodes (WidgetSupport: layout, parameters, clicks in the flattened view,
display helpers, when auto-update recomputes), tested without Slicer. CurvedSectionsGui holds what needs the
Slicer application: the parameter node (Parameters), the module logic handing it to the library
(ModuleLogic), the panel (Widget, with its parts CurveList, Computing, FlattenedView and MeasurementPanel: qt
wiring, timers, dialogs) and the self-test (SelfTest). This file holds
the module description and puts in its namespace the names Slicer looks up there: CurvedSectionsWidget
(whose Reload reloads both packages first), CurvedSectionsLogic and CurvedSectionsTest.
"""

import importlib
import logging
import sys

import slicer
from slicer.i18n import tr as _
from slicer.i18n import translate
from slicer.ScriptedLoadableModule import ScriptedLoadableModule, ScriptedLoadableModuleWidget

from CurvedSectionsGui import Widget
# Slicer finds the module's logic and self-test classes by name in this module: <ModuleName>Logic is what
# ScriptedLoadableModuleLogic takes its module name from, ScriptedLoadableModule.runTest looks up
# <ModuleName>Test here, and slicer_add_python_unittest(SCRIPT CurvedSections.py) runs the TestCase classes
# unittest finds here (so no other TestCase class is imported into this file).
from CurvedSectionsGui.ModuleLogic import CurvedSectionsLogic, registerLayout
from CurvedSectionsGui.Parameters import CurvedSectionsParameterNode, PlaneOrientation, SectionType, SlabMode
from CurvedSectionsGui.SelfTest import CurvedSectionsTest

HOMEPAGE = "https://github.com/curved-sections/SlicerCurvedSections"

# Submodules in dependency order (each after the modules it imports at its top), reloaded by the "Reload"
# button of developer mode: the library first, then the user interface, which imports it; Slicer then reads
# this file again. Testing/test_SlicerModuleFiles.py checks both orders and that every file is listed.
LIBRARY_PACKAGE = "CurvedSectionsLib"
LIBRARY_SUBMODULES = ["Errors", "Request", "AutoUpdate", "compute.Backend", "compute.SamplingKernels",
                      "compute.FlatteningKernels", "compute.DistortionKernels", "compute.SurfaceKernels",
                      "compute.Threads", "geometry.Curves", "geometry.Mapping", "geometry.RuledSurface",
                      "geometry.CoonsCurves", "geometry.IsoCurves", "geometry.CoonsMesh", "geometry.CoonsSurface",
                      "geometry.Distortion", "geometry.CrossSections", "geometry.Lumen",
                      "geometry.flattening.Compiled", "geometry.flattening.Blocks",
                      "geometry.flattening.ReferenceCurve", "geometry.flattening.CutSearch",
                      "geometry.flattening.Lines", "geometry.flattening.FoldedCuts",
                      "geometry.flattening.PlaneCuts", "geometry.flattening.CutPoints",
                      "geometry.flattening.Raster", "geometry.flattening.Flatten", "geometry.flattening.Coverage",
                      "geometry.flattening.Orientation", "sampling.CompiledPlan", "sampling.Interpolation",
                      "sampling.VtkCubic", "sampling.PointSampling", "sampling.RuledGridSampling",
                      "sampling.Sampling", "Phantom", "mrml.VoxelTypes", "mrml.MrmlAdapters", "mrml.Measurement",
                      "files.FileIO", "files.Outputs", "files.CrossSectionOutputs", "files.Inputs",
                      "files.ProfilePlot", "files.SceneBundle", "segmentation.Masks", "segmentation.Centerline",
                      "segmentation.CenterlineCurves", "segmentation.SegmentationCurves", "SectionResults",
                      "OutputNodes", "Logic",
                      "CrossSectionLogic", "views.WidgetSupport", "views.FlattenedViewLink", "views.SectionInputs",
                      "views.CrossSectionViews", "cli.CrossSectionsOptions", "cli.CrossSectionsCommand",
                      "cli.CenterlineCommand", "cli.Options", "cli.Run", "cli.CaseFolders", "cli.Batch", "cli.Cli",
                      "cli.Demo", "Warmup"]
GUI_PACKAGE = "CurvedSectionsGui"
GUI_SUBMODULES = ["Parameters", "ModuleLogic", "CurveList", "Busy", "Computing", "FlattenedView",
                  "MeasurementPanel", "CrossSectionsPanel", "SegmentationCurvePanel", "Widget",
                  "SelfTestCrossSections", "SelfTestSegmentationCurves", "SelfTest"]

__all__ = ["CurvedSections", "CurvedSectionsWidget", "CurvedSectionsLogic", "CurvedSectionsTest",
           "CurvedSectionsParameterNode", "SectionType", "SlabMode", "PlaneOrientation", "registerLayout"]


#
# CurvedSections
#


class CurvedSections(ScriptedLoadableModule):
    def __init__(self, parent):
        ScriptedLoadableModule.__init__(self, parent)
        self.parent.title = _("Curved Sections")
        self.parent.categories = [translate("qSlicerAbstractCoreModule", "Utilities")]
        # The panel places curves with the Markups module's widgets and jumps the slice views with its logic.
        self.parent.dependencies = ["Markups", "Segmentations"]
        self.parent.contributors = ["CurvedSections developers"]
        self.parent.helpText = _("""
<p>Cuts a volume with a curved surface and unrolls the surface into a flat image, on which distances are
true millimetres on the surface and every pixel maps back to its 3D point.</p>
<ul>
<li><b>Ruled</b>: the surface follows one markups curve (an aorta centreline, or the dental arch for a
panoramic view), with parallel rulings turned by the rotation; its flattening keeps all distances.</li>
<li><b>Free-form</b>: a surface through several curves taken in order (for example one along the aortic arch
and others across its branches). Its flattening keeps distances along the reference curve (position u0)
and along planes of the chosen orientation (the image columns); the distortion map shows the rest. The
automatic orientation takes the planes that show the most of the surface; the status line gives the coverage
(the share of the surface's area the image shows) and warns below 90%.</li>
</ul>
<ol>
<li>Select the input volume and the section type.</li>
<li>Ruled: select a curve. Free-form: add curves to the list in order (Add, Up, Down, Remove).
<b>New curve</b> creates a curve and starts placing its points: click in the slice or 3D views,
right-click to stop.</li>
<li>Or <b>Curve from segmentation</b> (below Inputs): choose a segmentation and a segment (a vessel, an airway)
and click <b>Create curve</b>: a curve along its centerline, with the inscribed radius as its Radius
measurement, becomes the ruled section's curve (or the last free-form curve), an ordinary curve to edit.
<b>Branches</b> adds a curve per side branch; <b>Undo</b> removes the curves it made and restores the selection.
With SlicerVMTK installed, <b>Use SlicerVMTK</b> takes its Extract Centerline instead.</li>
<li>Click <b>Apply</b>. The layout shows the slice views, the 3D view with the textured surface and the
curves as tubes, and the flattened image (view F).</li>
<li>With <b>Auto-update</b> on, moving, adding or removing a control point or changing a parameter updates
the same output nodes a moment later (and, while a slider is moved, every 0.3 s meanwhile). While a point is
dragged, the section follows it (a free-form section as a quicker preview: a coarser 3D mesh, and the
distortion map left as it was unless the distortion overlay is shown); the full section comes when the point
is released.</li>
<li>Free-form: <b>Distortion overlay</b> colours view F from blue to red by a measure of the flattening's
distortion (angular distortion, area ratio or length ratio across the lines), where the reference curve and
plane orientation put it.</li>
<li>Click in view F: the slice views jump to that point in the patient (Shift + move works too). Moving the
crosshair in the slice views marks the point on view F when it is on the section. While another module is
shown, view F moves nothing and nothing recomputes; back in this module, inputs changed meanwhile (points
moved in the Markups module) are recomputed with Auto-update on.</li>
<li><b>Measure</b>: select or create a point list, line or curve and place it on view F: points show their 3D
coordinates, lines and curves their length in the image and along the surface.</li>
<li><b>Cross-sections and rotational series</b>: planes across the ruled section's curve (spacing, size, step;
the lumen from a segment or an intensity threshold). <b>Compute cross-sections</b> shows the current plane in
3D, the straightened volume across (view X) and along the curve (view L) and the lumen profile in a plot view;
the <b>Plane</b> slider, or a click on the profile, chooses the plane. <b>Compute rotations</b> makes N ruled
sections over 180 degrees; <b>Play</b> shows them one after the other in view F, where a click maps to the 3D
point of the rotation shown.</li>
</ol>
<p>Computations that take over half a second show a progress dialog with Cancel; clicks and changes made
meanwhile are not lost: they are computed when the computation ends.</p>
<p>Where numba is installed, the module compiles its fast kernels in the background when its panel opens (cached
in Slicer's cache folder, CurvedSections/numba, so later sessions load them in seconds); sections computed
meanwhile use numpy, a little slower, and the views never wait for the compiler.</p>
""")
        self.parent.helpText += _('See the <a href="{url}">module documentation</a>.').format(url=HOMEPAGE)
        self.parent.acknowledgementText = _("""
The method follows L. Saroul, S. Gerlach, R. D. Hersch, "Exploring curved anatomic structures with surface
sections", Proceedings of IEEE Visualization 2003: ruled surfaces along one curve, free-form (Coons) surfaces
through several curves, and their user-driven flattening.
""")
        # Registered at startup, so that a scene saved with the module's layout opens in it.
        slicer.app.connect("startupCompleted()", registerLayout)


#
# CurvedSectionsWidget
#


class CurvedSectionsWidget(Widget.CurvedSectionsWidget):
    """The module panel (CurvedSectionsGui.Widget), with the Reload of developer mode, which must live here."""

    def onReload(self) -> None:
        """Reload the library and the user interface too, so that edits to either take effect."""
        reloadSubmodules()
        ScriptedLoadableModuleWidget.onReload(self)


def reloadSubmodules() -> None:
    """Reloads each package and its submodules in the order of LIBRARY_SUBMODULES and GUI_SUBMODULES, then
    any other loaded module of the package (those of subpackages), with importlib.

    A module reloaded before the modules it imports would keep their old classes: a widget comparing the
    parameter node's SectionType with an old SectionType would find them all different. parameterNodeWrapper
    keeps no registry of wrapper classes: CurvedSectionsParameterNode is made anew with its module, and the
    widget and the logic that Slicer makes again after reading this file wrap the parameter node with it.
    """
    for package, submodules in ((LIBRARY_PACKAGE, LIBRARY_SUBMODULES), (GUI_PACKAGE, GUI_SUBMODULES)):
        names = [f"{package}.{name}" for name in submodules]
        names += sorted(name for name in sys.modules if name.startswith(package + ".") and name not in names)
        for name in [package] + names:
            if name in sys.modules:
                logging.info(f"Reloading {name}")
                importlib.reload(sys.modules[name])
