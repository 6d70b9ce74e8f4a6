"""The module panel's wiring, read from its source (it needs the Slicer application, so it cannot run here).

The panel (CurvedSectionsGui: Widget.py and its mixins CurveList, Computing, FlattenedView, MeasurementPanel,
SegmentationCurvePanel) is parsed with `ast`; what it does with MRML nodes is tested on real MRML in
test_WidgetSupport.py, test_FlattenedViewLink.py, test_SectionInputs.py and test_SegmentationCurves.py, and the
panel itself runs in the Slicer self-test
(CurvedSectionsGui/SelfTest.py). Checked here: the constructor works without a parent, exit() stops what
enter() starts, the parameter node is connected once, the inputs are compared on enter(), the crosshair's
frame and the preselection come from the headless library, collections are released, and the size rules.
"""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODULE_DIR = REPO / "CurvedSections"
GUI_DIR = MODULE_DIR / "CurvedSectionsGui"
VIEWS_DIR = MODULE_DIR / "CurvedSectionsLib" / "views"
WIDGET_SOURCE = GUI_DIR / "Widget.py"
SELF_TEST_SOURCE = GUI_DIR / "SelfTest.py"
PANEL_FILES = ["Widget.py", "CurveList.py", "Computing.py", "FlattenedView.py", "MeasurementPanel.py",
               "CrossSectionsPanel.py", "SegmentationCurvePanel.py"]
PANEL_CLASS = "CurvedSectionsWidget"
# Issue 18's size rule: no file over about 600 lines, no function over about 80 (unless its top says why).
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80
# What the panel may read of its bases: ScriptedLoadableModuleWidget (Slicer 5.10,
# Base/Python/slicer/ScriptedLoadableModule.py) and VTKObservationMixin (Base/Python/slicer/util.py).
BASE_ATTRIBUTES = {"parent", "layout", "moduleName", "developerMode", "resourcePath", "addObserver",
                   "removeObserver", "removeObservers", "hasObserver", "getObserver"}
# The methods of those bases (5.10): a mixin, after them in the panel's MRO, must not define one (it would
# never be called), nor Widget.py override one by mistake.
BASE_METHODS = {"__init__", "_onModuleAboutToBeUnloaded", "cleanup", "onEditSource", "onReload", "onReloadAndTest",
                "onTest", "resourcePath", "setup", "setupDeveloperSection", "addObserver", "removeObserver",
                "removeObservers", "getObserver", "hasObserver", "observer", "Observations"}
OVERRIDDEN_ON_PURPOSE = {"__init__", "setup", "cleanup"}


def tree(path):
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def panelClasses():
    """{file name: ClassDef} of the panel class and its mixins."""
    classes = {}
    for name in PANEL_FILES:
        found = [node for node in tree(GUI_DIR / name).body if isinstance(node, ast.ClassDef)]
        assert len(found) == 1, f"{name} holds {len(found)} classes"
        classes[name] = found[0]
    return classes


def panelMethods():
    """{method name: FunctionDef} of the panel and its mixins (each name defined once)."""
    methods = {}
    for fileName, classDef in panelClasses().items():
        for item in classDef.body:
            if isinstance(item, ast.FunctionDef):
                assert item.name not in methods, f"{item.name} defined twice (again in {fileName})"
                methods[item.name] = item
    return methods


def calls(function):
    """Dotted names of every call in a function, in source order ("self._isShown", "link.stop")."""
    found = [node for node in ast.walk(function) if isinstance(node, ast.Call)]
    return [ast.unparse(node.func) for node in sorted(found, key=lambda node: (node.lineno, node.col_offset))]


def panelSources():
    return {name: (GUI_DIR / name).read_text(encoding="utf-8") for name in PANEL_FILES}


def test_the_panel_is_one_class_and_its_mixins_and_each_self_name_it_uses_is_defined():
    classes = panelClasses()
    widget = classes["Widget.py"]
    assert widget.name == PANEL_CLASS
    bases = [ast.unparse(base) for base in widget.bases]
    mixins = {classDef.name for name, classDef in classes.items() if name != "Widget.py"}
    assert bases[:2] == ["ScriptedLoadableModuleWidget", "VTKObservationMixin"] and set(bases[2:]) == mixins
    defined = set(panelMethods()) | BASE_ATTRIBUTES | {"ui"}
    used = {}
    for fileName, classDef in classes.items():
        for node in ast.walk(classDef):
            if isinstance(node, ast.Attribute) and ast.unparse(node.value) == "self":
                if isinstance(node.ctx, ast.Store):
                    defined.add(node.attr)
                else:
                    used.setdefault(node.attr, fileName)
    undefined = {name: fileName for name, fileName in used.items() if name not in defined}
    assert not undefined, f"self names used but defined nowhere in the panel: {undefined}"
    for fileName, classDef in classes.items():
        own = {item.name for item in classDef.body if isinstance(item, ast.FunctionDef)}
        allowed = OVERRIDDEN_ON_PURPOSE if fileName == "Widget.py" else set()
        assert not (own & BASE_METHODS) - allowed, f"{fileName} redefines {sorted((own & BASE_METHODS) - allowed)}"


def test_a_widget_made_without_a_parent_has_everything_before_setup_runs():
    """Without a parent, ScriptedLoadableModuleWidget.__init__ calls setup() itself; its super().__init__()
    runs VTKObservationMixin.__init__, which a second call would undo (forgetting setup()'s observers)."""
    init = panelMethods()["__init__"]
    last = init.body[-1]
    assert isinstance(last, ast.Expr)
    assert ast.unparse(last.value) == "ScriptedLoadableModuleWidget.__init__(self, parent)"
    assert "VTKObservationMixin.__init__" not in calls(init)
    assigned = {node.attr for node in ast.walk(init)
                if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)}
    assert {"autoUpdatePolicy", "logic", "_flattenedViewLink", "_parameterNode", "_lastInputSignature"} <= assigned
    for name, source in panelSources().items():
        assert "VTKObservationMixin.__init__(" not in source, name
        # A widget made without a parent has a plain qMRMLWidget as its parent, with no isEntered.
        assert "parent.isEntered" not in source, f"{name} reads parent.isEntered: use self._isShown()"
    isShown = panelMethods()["_isShown"]
    assert "getattr(self.parent, 'isEntered', True)" in ast.unparse(isShown)


def test_exit_stops_the_link_with_view_f_and_enter_restores_it():
    methods = panelMethods()
    assert "self._stopFlattenedViewLink" in calls(methods["exit"])
    assert "self._stopFlattenedViewLink" in calls(methods["cleanup"])
    assert "self._startFlattenedViewLink" in calls(methods["enter"])
    stop = calls(methods["_stopFlattenedViewLink"])
    assert "self._flattenedViewLink.stop" in stop and "self._crosshairTimer.stop" in stop
    start = methods["_startFlattenedViewLink"]
    first = start.body[1] if isinstance(start.body[0], ast.Expr) and isinstance(start.body[0].value, ast.Constant) \
        else start.body[0]
    assert ast.unparse(first) == "if not self._isShown():\n    return", "the link starts only with the panel shown"
    assert "self._flattenedViewLink.start" in calls(start)
    # Every observer of view F's interactor and of the crosshair is the link's (FlattenedViewLink.stop
    # removes them all; test_FlattenedViewLink.py checks it on a real interactor).
    for name, source in panelSources().items():
        for event in ("LeftButtonPressEvent", "LeftButtonReleaseEvent", "MouseMoveEvent"):
            assert event not in source, f"{name} observes {event} itself"
    for function in ast.walk(ast.Module(body=list(panelClasses().values()), type_ignores=[])):
        if isinstance(function, ast.Call) and ast.unparse(function.func) == "self.addObserver":
            observed = ast.unparse(function.args[0]).lower()
            assert "crosshair" not in observed and "interactor" not in observed, ast.unparse(function)


def test_the_crosshair_frame_is_decided_by_the_link_not_guessed_from_the_mouse():
    for name, source in panelSources().items():
        assert "GetCursorPositionXYZ" not in source, f"{name} guesses the crosshair's view from the mouse"
    update = ast.unparse(panelMethods()["_updateCursorFromCrosshair"])
    assert "self._pendingCrosshair" in update and "inFlattenedFrame" in update


def test_the_parameter_node_is_connected_once_and_stays_connected_while_hidden():
    """parameterNodeWrapper's connectGui adds an observer of the node that disconnectGui leaves: one
    connectGui per enter() piled them up."""
    methods = panelMethods()
    connecting = [name for name, method in methods.items() if any(c.endswith(".connectGui") for c in calls(method))]
    assert connecting == ["setParameterNode"]
    setParameterNode = methods["setParameterNode"]
    body = [s for s in setParameterNode.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
    guard = body[0]
    assert isinstance(guard, ast.If) and ast.unparse(guard.test) == "self._isCurrentParameterNode(inputParameterNode)"
    assert isinstance(guard.body[-1], ast.Return)
    assert not any(c.endswith("connectGui") for c in calls(guard))
    assert "parameterNode is parameterNode.parameterNode" in ast.unparse(methods["_isCurrentParameterNode"])
    for name in ("exit", "enter"):
        forbidden = {"self._parameterNode.disconnectGui", "self._disconnectParameterNode",
                     "self.setParameterNode(None)"}
        assert not forbidden & set(calls(methods[name])), f"{name} disconnects the parameter node"
    assert "self._observeParameterNode" in calls(methods["exit"])


def test_enter_recomputes_when_the_inputs_changed_while_the_panel_was_hidden():
    methods = panelMethods()
    enter = calls(methods["enter"])
    assert enter.index("self.initializeParameterNode") < enter.index("self._updateIfInputsChanged")
    update = methods["_updateIfInputsChanged"]
    text = ast.unparse(update)
    assert "self._inputSignature() != self._lastInputSignature" in text and "self._inputChanged" in calls(update)
    assert "SectionInputs.inputSignature" in calls(methods["_inputSignature"])
    # The signature of the last section: taken when it is computed, and for outputs loaded with a scene.
    for name in ("computeSection", "setParameterNode"):
        assigned = [ast.unparse(node) for node in ast.walk(methods[name]) if isinstance(node, ast.Assign)]
        assert "self._lastInputSignature = self._inputSignature()" in assigned, name
    # And what the signature covers is what auto-update observes.
    assert "self._inputNodes" in calls(methods["_inputSignature"])


def test_inputs_are_preselected_by_the_library_rule_never_by_the_first_node_of_a_class():
    methods = panelMethods()
    initialize = calls(methods["initializeParameterNode"])
    assert "SectionInputs.preselectedVolume" in initialize and "SectionInputs.preselectedCurve" in initialize
    for name, method in methods.items():
        for node in ast.walk(method):
            if isinstance(node, ast.Call) and ast.unparse(node.func).endswith("GetFirstNodeByClass"):
                assert ast.literal_eval(node.args[0]) == "vtkMRMLCrosshairNode", f"{name}: {ast.unparse(node)}"
    # Measurements placed on F, and their patient copies, are marked as the module's.
    mark = [c for m in ("onMeasurementMarkupsChanged", "onMapMeasurementToPatient") for c in calls(methods[m])]
    assert mark.count("SectionInputs.markAsModuleNode") == 2


def test_the_views_created_later_follow_the_nodes_hidden_in_view_f():
    methods = panelMethods()
    assert "WidgetSupport.NewViewFollower" in calls(methods["setup"])
    assert "self._newViewFollower.stop" in calls(methods["cleanup"])


def test_every_collection_of_nodes_by_class_goes_through_the_helper_that_releases_it():
    """vtkMRMLScene.GetNodesByClass returns a collection the caller must delete: MrmlAdapters.nodesByClass."""
    offenders = []
    for path in sorted(MODULE_DIR.rglob("*.py")) + sorted((REPO / "Testing").rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        for function in ast.walk(tree(path)):
            if not isinstance(function, ast.FunctionDef):
                continue
            for node in ast.walk(function):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr in ("GetNodesByClass", "GetNodesByClassByName")
                        and function.name not in ("nodesByClass", "GetNodesByClass")):
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno} in {function.name}")
    assert not offenders, "\n".join(offenders)
    helper = next(node for node in ast.walk(tree(MODULE_DIR / "CurvedSectionsLib" / "mrml" / "MrmlAdapters.py"))
                  if isinstance(node, ast.FunctionDef) and node.name == "nodesByClass")
    assert "collection.UnRegister" in calls(helper)


def functionLengths(path):
    for node in ast.walk(tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.end_lineno - node.lineno + 1


def test_the_panel_and_the_views_library_keep_to_the_size_rule():
    files = sorted(GUI_DIR.glob("*.py")) + sorted(VIEWS_DIR.glob("*.py"))
    for path in files:
        lines = path.read_text(encoding="utf-8").count("\n")
        assert lines <= MAX_FILE_LINES, f"{path.name} has {lines} lines"
        long = [(name, length) for name, length in functionLengths(path) if length > MAX_FUNCTION_LINES]
        assert not long, f"functions of {path.name} over {MAX_FUNCTION_LINES} lines: {long}"
    widget = panelClasses()["Widget.py"]
    assert widget.end_lineno - widget.lineno < MAX_FILE_LINES // 2, "the panel's parts belong in its mixins"


# --- The Cross-sections section (CrossSectionsPanel.py) and the busy indication (Busy.py, issue 21) -----------------

def finallyCalls(function):
    """Dotted names of the calls in the finally blocks of a function."""
    found = []
    for node in ast.walk(function):
        if isinstance(node, ast.Try):
            found += [ast.unparse(call.func) for statement in node.finalbody for call in ast.walk(statement)
                      if isinstance(call, ast.Call)]
    return found


def test_the_cross_sections_section_is_built_in_code_before_the_parameter_node_is_connected():
    setup = calls(panelMethods()["setup"])
    assert setup.count("self._setupCrossSectionsPanel") == 1
    assert setup.index("self._setupCrossSectionsPanel") < setup.index("self.initializeParameterNode")
    assert "crossSections" not in (MODULE_DIR / "Resources" / "UI" / "CurvedSections.ui").read_text(encoding="utf-8")
    # Its widgets are bound by the one connectGui, with those of the .ui.
    assert "self._parameterWidgets" in calls(panelMethods()["setParameterNode"])
    assert "self._updateCrossSectionsPanel" in calls(panelMethods()["_onParameterNodeModified"])


def test_playing_stops_when_the_panel_is_left_closed_or_its_scene_closes():
    methods = panelMethods()
    for name in ("exit", "cleanup", "onSceneStartClose"):
        assert "self._stopPlaying" in calls(methods[name]), name
    assert "self._playTimer.stop" in calls(methods["_stopPlaying"])


def test_clicks_on_the_profile_come_from_the_plot_views_signal_connected_once():
    connect = ast.unparse(panelMethods()["_connectProfilePlot"])
    signature = "'dataSelected(vtkStringArray*, vtkCollection*)'"  # qMRMLPlotView.h (Slicer 5.10)
    assert f"plotView.connect({signature}, self.onProfilePointSelected)" in connect
    assert "if self._connectedPlotView is not plotView:" in connect
    assert "self._disconnectProfilePlot" in calls(panelMethods()["_connectProfilePlot"])
    disconnect = ast.unparse(panelMethods()["_disconnectProfilePlot"])
    assert f"plotView.disconnect({signature}, self.onProfilePointSelected)" in disconnect
    assert "plotView, self._connectedPlotView = (self._connectedPlotView, None)" in disconnect
    assert "self._disconnectProfilePlot" in calls(panelMethods()["cleanup"])  # a reloaded panel gets no click
    assert "CrossSectionViews.planeIndexOfSelection" in calls(panelMethods()["onProfilePointSelected"])


def test_view_x_follows_the_plane_slider_again_when_the_panel_is_shown_again():
    methods = panelMethods()
    assert "self._observeStraightenedView" in calls(methods["_stopPlaying"])  # exit() stops following view X
    assert "self._followStraightenedView" in calls(methods["enter"])
    follow = calls(methods["_followStraightenedView"])
    assert "self._observeStraightenedView" in follow and "self._onStraightenedViewModified" in follow
    assert "CrossSectionViews.planeCount" in follow  # only while the straightened volume is there


def test_a_point_of_view_f_maps_through_the_section_f_shows():
    """While view F plays the rotational series, its clicks and the crosshair go through the rotation's mapping."""
    methods = panelMethods()
    assert "CrossSectionViews.sectionShownInView" in calls(methods["_sectionShownInViewF"])
    assert "CrossSectionViews.sectionPointToPatient" in calls(methods["jumpToFlattenedPoint"])
    assert "CrossSectionViews.patientPointToSectionWorld" in calls(methods["_updateCursorFromCrosshair"])
    for name in ("jumpToFlattenedPoint", "_updateCursorFromCrosshair"):
        assert "WidgetSupport.flattenedPointToPatient" not in calls(methods[name]), name
        assert "WidgetSupport.patientPointToFlattenedWorld" not in calls(methods[name]), name


def test_the_module_is_shown_busy_from_half_a_second_and_a_click_during_a_computation_is_kept():
    busy = tree(GUI_DIR / "Busy.py")
    constants = {target.id: ast.literal_eval(node.value) for node in busy.body if isinstance(node, ast.Assign)
                 for target in node.targets if isinstance(target, ast.Name)}
    assert constants["BUSY_SECONDS"] == 0.5
    source = (GUI_DIR / "Busy.py").read_text(encoding="utf-8")
    assert "dialog.setWindowModality(qt.Qt.NonModal)" in source  # a modal dialog would swallow the clicks
    assert "if self.dialog is None and self.elapsedSeconds >= self.busySeconds:" in source
    assert "LONG_COMPUTATION_SECONDS = BUSY_SECONDS" in (GUI_DIR / "Computing.py").read_text(encoding="utf-8")
    methods = panelMethods()
    for name in ("computeSection", "_runBusy"):
        method = methods[name]
        guard = next(node for node in ast.walk(method) if isinstance(node, ast.If)
                     and ast.unparse(node.test) == "self._computing")
        assert "self._queueAfterComputing" in [ast.unparse(c.func) for c in ast.walk(guard) if isinstance(c, ast.Call)]
        assert "self._computeWhatCameMeanwhile" in finallyCalls(method), name
        assert "BusyIndicator" in calls(method), name
    assert "qt.QTimer.singleShot" in calls(methods["_computeWhatCameMeanwhile"])
# Verified against SlicerVMTK's ExtractCenterline/ExtractCenterline.py (ExtractCenterlineLogic).
VMTK_LOGIC_METHODS = {"polyDataFromNode", "preprocess", "extractNetwork", "getEndPoints", "extractCenterline",
                      "createCurveTreeFromCenterline"}


def test_curve_from_segmentation_is_a_section_after_inputs_whose_undo_removes_what_it_added():
    methods = panelMethods()
    setup = calls(methods["setup"])
    assert setup.index("slicer.util.childWidgetVariables") < setup.index("self.setupSegmentationCurvePanel")
    build = ast.unparse(methods["setupSegmentationCurvePanel"])
    assert "layout.insertWidget(layout.indexOf(self.ui.inputsCollapsibleButton) + 1, section)" in build
    assert "slicer.qMRMLSegmentSelectorWidget" in calls(methods["setupSegmentationCurvePanel"])
    source = (GUI_DIR / "SegmentationCurvePanel.py").read_text(encoding="utf-8")
    assert "UI/" not in source, "the section is built in code, not in the .ui"
    # Undo: the nodes added since the scene was looked at before, and the selection they replaced.
    create = ast.unparse(methods["createCurveFromSegment"])
    assert "self._segmentationCurveUndo = (created, selection)" in create
    assert "selection = (p.inputCurve, list(p.inputCurves))" in create
    undo = methods["onUndoCurveFromSegmentation"]
    assert "scene.RemoveNode" in calls(undo) and "scene.IsNodePresent(node)" in ast.unparse(undo)
    assigned = {ast.unparse(target) for node in ast.walk(undo) if isinstance(node, ast.Assign)
                for target in node.targets}
    assert {"p.inputCurve", "p.inputCurves"} <= assigned
    assert "self._segmentationCurveUndo = None" in ast.unparse(methods["onSceneStartClose"])
    # A failure removes what was added (SlicerVMTK's nodes too).
    handlers = [node for node in ast.walk(methods["createCurveFromSegment"]) if isinstance(node, ast.ExceptHandler)]
    assert any("scene.RemoveNode" in ast.unparse(handler) for handler in handlers)


def test_curve_from_segmentation_imports_the_centerline_only_when_used_and_calls_only_slicervmtks_logic():
    panel = tree(GUI_DIR / "SegmentationCurvePanel.py")
    topLevel = {ast.unparse(node) for node in panel.body if isinstance(node, (ast.Import, ast.ImportFrom))}
    assert not any("segmentation" in statement for statement in topLevel), "scipy and scikit-image load with it"
    vmtk = panelMethods()["_vmtkCurves"]
    used = {node.func.attr for node in ast.walk(vmtk) if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute) and ast.unparse(node.func.value) == "logic"}
    assert used and used <= VMTK_LOGIC_METHODS, sorted(used - VMTK_LOGIC_METHODS)
    assert 'VMTK_MODULE = "ExtractCenterline"' in (GUI_DIR / "SegmentationCurvePanel.py").read_text(encoding="utf-8")
