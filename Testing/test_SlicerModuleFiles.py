"""Consistency checks of the Slicer module's files that run without the Slicer application.

The module file CurvedSections.py and its user interface package CurvedSectionsGui (the parameter node in
Parameters.py, the module logic in ModuleLogic.py, the panel in Widget.py, the self-test in SelfTest.py) need
Slicer (qt, ctk, slicer.app, slicer.ScriptedLoadableModule, slicer.parameterNodeWrapper) and cannot be
imported here, so they are read as source and parsed with `ast`; the .ui file is parsed as XML. What the
widget does with MRML nodes is tested in test_WidgetSupport.py; the widget itself and its self-test
(CurvedSectionsTest) only run inside Slicer. The library CurvedSectionsLib must not need Slicer: checked here
on its imports and on what it reads of the slicer module.
"""

import ast
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import slicer

from CurvedSectionsLib.views import WidgetSupport

REPO = Path(__file__).resolve().parents[1]
MODULE_DIR = REPO / "CurvedSections"
MODULE_SOURCE = MODULE_DIR / "CurvedSections.py"
UI_FILE = MODULE_DIR / "Resources" / "UI" / "CurvedSections.ui"
LIBRARY_DIR = MODULE_DIR / "CurvedSectionsLib"
GUI_DIR = MODULE_DIR / "CurvedSectionsGui"
PARAMETERS_SOURCE = GUI_DIR / "Parameters.py"
MODULE_LOGIC_SOURCE = GUI_DIR / "ModuleLogic.py"
WIDGET_SOURCE = GUI_DIR / "Widget.py"
SELF_TEST_SOURCE = GUI_DIR / "SelfTest.py"
# The module file holds the module's description and wiring only; the rest is in the two packages.
MAX_MODULE_FILE_LINES = 250
MODULE_CMAKE = MODULE_DIR / "CMakeLists.txt"
EXTENSION_CMAKE = REPO / "CMakeLists.txt"
CATALOG_ENTRY = REPO / "CurvedSections.json"
ICONS = [MODULE_DIR / "Resources" / "Icons" / "CurvedSections.png", REPO / "Resources" / "Icons" / "CurvedSections.png"]
PARAMETER_NODE_CLASS = "CurvedSectionsParameterNode"
# The fields of Slicer 5.10's extension template (Utilities/Templates/Extensions/Default/CMakeLists.txt); the
# category moved to the Extensions Index entry (the catalog JSON) with Slicer commit 437e338 ("Switch extension
# index entry format from s4ext to json").
EXTENSION_FIELDS = ["HOMEPAGE", "CONTRIBUTORS", "DESCRIPTION", "ICONURL", "SCREENSHOTURLS", "DEPENDS"]
MOVED_TO_THE_CATALOG_ENTRY = ["CATEGORY"]
# cmake_minimum_required(VERSION 3.20.6...3.22.6 FATAL_ERROR) in that template (Slicer commit c225408).
TEMPLATE_CMAKE_VERSIONS = ((3, 20, 6), (3, 22, 6))
SUPPORTED_INTERPRETERS = ["python3.10", "python3.11", "python3.12"]
# Library subpackages that are not part of the Slicer module (they run outside Slicer, on other packages).
NOT_PACKAGED_IN_SLICER = set()
# What no file of the library may import (modules and their submodules), and the attributes of the slicer
# module it may not read: they need the Slicer application (slicer-core has none of them).
SLICER_APPLICATION_MODULES = ("qt", "ctk", "slicer.ScriptedLoadableModule", "slicer.parameterNodeWrapper",
                              "CurvedSectionsGui", "__main__")
SLICER_APPLICATION_ATTRIBUTES = {"mrmlScene", "app", "ScriptedLoadableModule", "parameterNodeWrapper", "modules"}
MAX_SCREENSHOT_BYTES = 300 * 1024

# Parameters that do not change the section (display settings and the outputs themselves); every other
# parameter must be in WidgetSupport.COMPUTE_PARAMETER_NAMES, so that changing it auto-updates.
DISPLAY_PARAMETERS = {"autoUpdate", "tubeDiameterMm", "showGridOverlay", "distortionOverlay"}
OUTPUT_PARAMETERS = {"outputSurfaceModel", "outputFlattenedVolume", "outputGridOverlay", "outputDistortionMap",
                     "outputStraightenedVolume", "outputRotationSeries"}
# Parameters of the cross-sections and rotational series, computed by their own buttons (no auto-update).
ON_DEMAND_PARAMETERS = {"crossSectionSpacingMm", "crossSectionSizeMm", "crossSectionStepMm", "lumenSource",
                        "lumenSegmentation", "lumenSegmentId", "lumenThresholdHu", "rotationCount"}

# Widget classes that slicer.parameterNodeWrapper can bind to each kind of parameter
# (its connectors compare the exact widget type).
WIDGETS_FOR_KIND = {
    "float": {"ctkSliderWidget", "QDoubleSpinBox"},
    "int": {"QSpinBox", "QSlider"},
    "bool": {"QCheckBox"},
    "choice": {"QComboBox"},
    "enum": {"QComboBox"},
    "str": {"QLineEdit", "QTextEdit"},
    "node": {"qMRMLNodeComboBox"},
}

# The Slicer extensions catalog entry schema (Slicer/Schemas/slicer-extension-catalog-entry-schema-v1.0.1.json).
CATALOG_SCHEMA_URL = ("https://raw.githubusercontent.com/Slicer/Slicer/main/Schemas/"
                      "slicer-extension-catalog-entry-schema-v1.0.1.json#")
CATALOG_PROPERTIES = {"$schema": str, "category": str, "scm_url": str, "scm_revision": str, "scm_type": str,
                      "build_dependencies": list, "build_subdirectory": str, "enabled": bool, "tier": int}
CATALOG_REQUIRED = {"$schema", "category", "scm_url"}


# ---------------------------------------------------------------------------------------------
# Helpers


def uiRoot():
    return ET.parse(UI_FILE).getroot()


def uiWidgets():
    """{widget name: widget element} for every widget of the .ui."""
    return {w.get("name"): w for w in uiRoot().iter("widget")}


def stringProperty(widget, name):
    for prop in widget.findall("property"):
        if prop.get("name") == name:
            element = prop.find("string")
            return element.text if element is not None else None
    return None


def numberProperty(widget, name):
    for prop in widget.findall("property"):
        if prop.get("name") == name:
            element = prop.find("double")
            element = element if element is not None else prop.find("number")
            return float(element.text) if element is not None else None
    return None


def boundWidgets():
    """{parameter name: widget element} for every widget with a SlicerParameterName property."""
    bound = {}
    for name, widget in uiWidgets().items():
        parameter = stringProperty(widget, "SlicerParameterName")
        if parameter is not None:
            assert parameter not in bound, f"parameter {parameter!r} is bound to two widgets"
            bound[parameter] = widget
    return bound


def sourceTree(path=MODULE_SOURCE):
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def moduleTree():
    return sourceTree(MODULE_SOURCE)


def guiFiles():
    """The user interface package's .py files."""
    return sorted(path for path in GUI_DIR.glob("*.py"))


def moduleConstant(name, path=MODULE_SOURCE):
    """The literal value of a module-level assignment NAME = literal in a source file (the module file)."""
    for node in sourceTree(path).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{name} is not assigned at the top of {path.name}")


def codeBoundWidgets():
    """{parameter: (widget name, class)} of the widgets the panel builds in code and binds by SlicerParameterName
    (CODE_BOUND_WIDGETS of a user interface file, e.g. CrossSectionsPanel.py), with the file that builds them."""
    bound = {}
    for path in guiFiles():
        try:
            constant = moduleConstant("CODE_BOUND_WIDGETS", path)
        except AssertionError:
            continue
        for parameter, (widgetName, className) in constant.items():
            assert parameter not in bound, f"parameter {parameter!r} is bound to two widgets built in code"
            bound[parameter] = (widgetName, className, path)
    return bound


def moduleClasses(path=MODULE_SOURCE):
    return {node.name: node for node in sourceTree(path).body if isinstance(node, ast.ClassDef)}


def enumClasses():
    """{name: ClassDef} of the enum.Enum subclasses beside the parameter node."""
    return {name: node for name, node in moduleClasses(PARAMETERS_SOURCE).items()
            if any(ast.unparse(base) in ("enum.Enum", "Enum") for base in node.bases)}


def enumMembers(classDef):
    return [s.targets[0].id for s in classDef.body if isinstance(s, ast.Assign) and isinstance(s.targets[0], ast.Name)]


def parameterNodeClass():
    node = moduleClasses(PARAMETERS_SOURCE).get(PARAMETER_NODE_CLASS)
    assert node is not None, f"class {PARAMETER_NODE_CLASS} not found in {PARAMETERS_SOURCE.name}"
    decorators = [ast.unparse(d) for d in node.decorator_list]
    assert "parameterNodeWrapper" in decorators, f"{PARAMETER_NODE_CLASS} is not a @parameterNodeWrapper"
    return node


def parameterNodeFields():
    """{field name: annotation node} of the @parameterNodeWrapper class of the module."""
    return {s.target.id: s.annotation for s in parameterNodeClass().body
            if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}


def parameterNodeDefaults():
    return {s.target.id: s.value for s in parameterNodeClass().body
            if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name) and s.value is not None}


def parameterKind(annotation):
    """'float', 'int', 'bool', 'str', 'choice', 'enum', 'node' or 'list' for a field annotation."""
    text = ast.unparse(annotation)
    if isinstance(annotation, ast.Subscript) and ast.unparse(annotation.value) in ("Annotated", "typing.Annotated"):
        base = ast.unparse(annotation.slice.elts[0])
        if base in ("str", "int", "float", "bool") and "Choice(" in text:
            return "choice"
        return base
    if isinstance(annotation, ast.Subscript) and ast.unparse(annotation.value) in ("list", "typing.List"):
        return "list"
    if re.fullmatch(r"(slicer\.)?vtkMRML\w+Node", text):
        return "node"
    if text in enumClasses():
        return "enum"
    return text


def withinRange(annotation):
    """(minimum, maximum) of a WithinRange annotation, or None."""
    for node in ast.walk(annotation):
        if isinstance(node, ast.Call) and ast.unparse(node.func) == "WithinRange":
            return tuple(ast.literal_eval(argument) for argument in node.args)
    return None


def choices(annotation):
    for node in ast.walk(annotation):
        if isinstance(node, ast.Call) and ast.unparse(node.func) == "Choice":
            return ast.literal_eval(node.args[0])
    return None


def uiAttributesUsedByModule():
    """Names N of every `self.ui.N` and `widget.ui.N` in the module file and the user interface package
    (the widget's code and the self-test driving it)."""
    names = set()
    for path in [MODULE_SOURCE] + guiFiles():
        for node in ast.walk(sourceTree(path)):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute) and node.value.attr == "ui"
                    and isinstance(node.value.value, ast.Name) and node.value.value.id in ("self", "widget")):
                names.add(node.attr)
    return names


def cmakeList(path, variable):
    """Entries of `set(<variable> ...)` in a CMakeLists.txt, with ${MODULE_NAME} substituted."""
    text = re.sub(r"#[^\n]*", "", path.read_text(encoding="utf-8"))
    moduleName = re.search(r"set\(\s*MODULE_NAME\s+(\S+?)\s*\)", text).group(1)
    match = re.search(r"set\(\s*" + re.escape(variable) + r"\s+(.*?)\)", text, re.S)
    assert match, f"set({variable} ...) not found in {path}"
    return [entry.replace("${MODULE_NAME}", moduleName) for entry in match.group(1).split()]


def extensionFields():
    """{FIELD: value} of every `set(EXTENSION_FIELD "value")` in the top-level CMakeLists.txt."""
    text = EXTENSION_CMAKE.read_text(encoding="utf-8")
    return {m.group(1): m.group(2) for m in re.finditer(r'set\(\s*EXTENSION_(\w+)\s+"([^"]*)"\s*\)', text)}


def packageFiles(packageDir=LIBRARY_DIR):
    """A package's .py files relative to the module folder, without the subpackages Slicer does not get."""
    files = set()
    for path in packageDir.rglob("*.py"):
        relative = path.relative_to(packageDir)
        if "__pycache__" in path.parts or relative.parts[0] in NOT_PACKAGED_IN_SLICER:
            continue
        files.add(path.relative_to(MODULE_DIR).as_posix())
    return files


def libraryFiles():
    return packageFiles(LIBRARY_DIR)


def topLevelLibraryImports(path, packageDir=LIBRARY_DIR):
    """Modules of its own package that a file imports at its top level (what a reload must see first), as
    dotted names below the package ("geometry.Curves"): relative imports, and absolute ones naming the package."""
    def module(dotted):
        return dotted if (packageDir / (dotted.replace(".", "/") + ".py")).exists() else None

    def fromImport(base, names):
        found = {module(f"{base}.{name}" if base else name) for name in names}
        return found - {None} or ({module(base)} - {None} if base else set())

    imported = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            imported |= fromImport(node.module or "", [alias.name for alias in node.names])
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            parts = node.module.split(".")
            if parts[0] == packageDir.name:
                imported |= fromImport(".".join(parts[1:]), [alias.name for alias in node.names])
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == packageDir.name and len(parts) > 1:
                    imported |= {module(".".join(parts[1:]))} - {None}
    return imported


def importedModules(tree):
    """Every module an import statement anywhere in the tree names (with `from M import N`: M and M.N)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def isWithin(module, parents):
    """Whether the module is one of the parents or a submodule of one."""
    return any(module == parent or module.startswith(parent + ".") for parent in parents)


def assertReloadOrder(packageDir, submodules, listName):
    """submodules (a reload list) names every module of the package, each after those it imports at its top."""
    modules = {".".join(path.relative_to(packageDir).with_suffix("").parts) for path in packageDir.rglob("*.py")
               if path.stem != "__init__" and "__pycache__" not in path.parts}
    assert set(submodules) == modules, (
        f"{listName} misses {sorted(modules - set(submodules))}, has unknown {sorted(set(submodules) - modules)}")
    assert len(submodules) == len(set(submodules)), f"{listName} names a module twice"
    position = {name: index for index, name in enumerate(submodules)}
    for name in submodules:
        for dependency in topLevelLibraryImports(packageDir / (name.replace(".", "/") + ".py"), packageDir):
            if dependency in position:
                assert position[dependency] < position[name], (
                    f"{name} imports {dependency} at its top: {dependency} must be reloaded first")


def pythonFiles():
    files = [p for base in (MODULE_DIR, REPO / "Testing", REPO / "tools") for p in sorted(base.rglob("*.py"))]
    return [p for p in files if "__pycache__" not in p.parts and ".egg-info" not in str(p)]


def workingInterpreter(command):
    """Absolute path of an interpreter that runs, or None.

    pyenv shims exist for versions that are installed but not selected, so the pyenv versions
    folder is searched too.
    """
    candidates = [shutil.which(command)]
    pyenvRoot = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    candidates += sorted(str(path) for path in pyenvRoot.glob(f"versions/*/bin/{command}"))
    candidates += [f"/usr/bin/{command}", f"/usr/local/bin/{command}"]
    for path in candidates:
        if not path or not os.path.exists(path):
            continue
        try:
            if subprocess.run([path, "-c", "pass"], capture_output=True, timeout=60).returncode == 0:
                return path
        except (OSError, subprocess.TimeoutExpired):
            continue
    return None


def pngSize(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG file"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def repositoryPathOfUrl(url):
    """The file of this repository that an EXTENSION_*URL names (.../raw/<branch>/<path>)."""
    match = re.match(re.escape(extensionFields()["HOMEPAGE"]) + r"/raw/[^/]+/(.+)$", url)
    assert match, f"{url} is not a raw file URL of the extension's repository"
    return REPO / match.group(1)


# ---------------------------------------------------------------------------------------------
# The .ui file and its binding to the parameter node


def test_the_ui_file_parses_as_qt_designer_xml_with_a_qmrmlwidget_root():
    root = uiRoot()
    assert root.tag == "ui"
    top = root.find("widget")
    assert top is not None and top.get("class") == "qMRMLWidget" and top.get("name") == "CurvedSections"


def test_widget_names_are_unique_and_every_custom_widget_class_is_declared():
    names = [w.get("name") for w in uiRoot().iter("widget")]
    assert len(names) == len(set(names)), "duplicate widget names in the .ui"
    declared = {c.findtext("class") for c in uiRoot().iter("customwidget")}
    used = {w.get("class") for w in uiRoot().iter("widget")}
    custom = {cls for cls in used if cls.startswith(("ctk", "qMRML", "qSlicer"))}
    assert custom <= declared, f"custom widgets used but not declared: {sorted(custom - declared)}"


def test_every_ui_widget_the_module_uses_exists_in_the_ui_file():
    used = uiAttributesUsedByModule()
    assert {"applyButton", "statusLabel", "freeformCurvesListWidget", "curvePlaceWidget"} <= used
    missing = used - set(uiWidgets())
    assert not missing, f"self.ui names without a widget in {UI_FILE.name}: {sorted(missing)}"


def test_every_slicer_parameter_name_in_the_ui_is_a_field_of_the_parameter_node():
    unknown = set(boundWidgets()) - set(parameterNodeFields())
    assert not unknown, f"SlicerParameterName values that are not {PARAMETER_NODE_CLASS} fields: {sorted(unknown)}"


def test_every_parameter_node_field_has_a_widget_bound_to_it():
    boundInCode = moduleConstant("PARAMETERS_BOUND_IN_CODE", PARAMETERS_SOURCE)
    inCode = codeBoundWidgets()
    assert not set(inCode) & set(boundWidgets()), "parameters bound in the .ui and in code"
    unbound = set(parameterNodeFields()) - set(boundWidgets()) - set(boundInCode) - set(inCode)
    assert not unbound, f"{PARAMETER_NODE_CLASS} fields without a widget in {UI_FILE.name}: {sorted(unbound)}"


def test_parameters_bound_in_code_are_lists_with_a_list_widget_the_code_fills():
    fields, widgets, used = parameterNodeFields(), uiWidgets(), uiAttributesUsedByModule()
    boundInCode = moduleConstant("PARAMETERS_BOUND_IN_CODE", PARAMETERS_SOURCE)
    assert boundInCode == {"inputCurves": "freeformCurvesListWidget", "lumenSegmentation": "lumenSegmentSelector",
                           "lumenSegmentId": "lumenSegmentSelector"}
    # The segment of the lumen: a segment selector built in code, which writes both fields.
    panel = (GUI_DIR / "CrossSectionsPanel.py").read_text(encoding="utf-8")
    assert "w.lumenSegmentSelector = slicer.qMRMLSegmentSelectorWidget()" in panel
    assert "p.lumenSegmentation = selector.currentNode()" in panel and "p.lumenSegmentId = selector.currentSegmentID()" \
        in panel
    assert ast.unparse(fields["lumenSegmentation"]) == "vtkMRMLSegmentationNode"
    assert parameterKind(fields["lumenSegmentId"]) == "str"
    for parameter, widgetName in boundInCode.items():
        if widgetName == "lumenSegmentSelector":
            continue
        assert parameterKind(fields[parameter]) == "list"
        assert ast.unparse(fields[parameter]) == "list[vtkMRMLMarkupsCurveNode]"
        assert widgets[widgetName].get("class") == "QListWidget"
        assert stringProperty(widgets[widgetName], "SlicerParameterName") is None
        assert widgetName in used
    for button in ("addFreeformCurveButton", "removeFreeformCurveButton", "moveFreeformCurveUpButton",
                   "moveFreeformCurveDownButton", "newFreeformCurveButton", "newRuledCurveButton"):
        assert widgets[button].get("class") == "QPushButton" and button in used


def test_each_widget_built_in_code_is_bound_and_of_a_class_the_parameter_node_wrapper_can_connect():
    fields = parameterNodeFields()
    bound = codeBoundWidgets()
    assert {"crossSectionSpacingMm", "lumenSource", "rotationCount", "outputStraightenedVolume"} <= set(bound)
    for parameter, (widgetName, className, path) in bound.items():
        kind = parameterKind(fields[parameter])
        assert className in WIDGETS_FOR_KIND[kind], f"{widgetName} ({className}) cannot be bound to {parameter}"
        source = path.read_text(encoding="utf-8")
        assert f"w.{widgetName} = " in source, f"{path.name} does not build {widgetName}"
        constructor = {"qMRMLNodeComboBox": "self._outputSelector(", "QDoubleSpinBox": "self._spinBox("}.get(
            className, f"qt.{className}()")
        assert f"w.{widgetName} = {constructor}" in source, f"{widgetName} is not made as a {className}"
    assert 'getattr(w, name).setProperty("SlicerParameterName", parameter)' in source
    assert "return types.SimpleNamespace(**vars(self.ui), **vars(self.crossSectionsUi))" in WIDGET_SOURCE.read_text(
        encoding="utf-8")


def test_each_bound_widget_is_of_a_class_the_parameter_node_wrapper_can_connect():
    fields = parameterNodeFields()
    for parameter, widget in boundWidgets().items():
        kind = parameterKind(fields[parameter])
        assert widget.get("class") in WIDGETS_FOR_KIND[kind], (
            f"{widget.get('name')} ({widget.get('class')}) cannot be bound to {parameter} ({kind})")
        if kind == "node":
            nodeTypes = [s.text for s in widget.iter("string")]
            assert ast.unparse(fields[parameter]).split(".")[-1] in nodeTypes, (
                f"{widget.get('name')} does not list {ast.unparse(fields[parameter])} in nodeTypes")


def test_the_node_classes_of_the_parameter_node_exist_in_mrml():
    for parameter, annotation in parameterNodeFields().items():
        text = ast.unparse(annotation)
        for className in re.findall(r"vtkMRML\w+Node", text):
            assert hasattr(slicer, className), f"{parameter}: {className} is not an MRML class"


def test_bound_sliders_and_spin_boxes_span_the_range_of_their_parameter():
    fields = parameterNodeFields()
    for parameter, widget in boundWidgets().items():
        if widget.get("class") not in ("ctkSliderWidget", "QSpinBox", "QDoubleSpinBox"):
            continue
        bounds = withinRange(fields[parameter])
        assert bounds is not None, f"{parameter} is bound to a slider but has no WithinRange"
        assert (numberProperty(widget, "minimum"), numberProperty(widget, "maximum")) == tuple(map(float, bounds)), (
            f"{widget.get('name')} range differs from {parameter}'s WithinRange{bounds}")


def test_choice_combo_boxes_offer_the_choices_of_the_parameter_node():
    fields = parameterNodeFields()
    for parameter, widget in boundWidgets().items():
        if parameterKind(fields[parameter]) != "choice":
            continue
        items = [item.find("property/string").text for item in widget.findall("item")]
        assert items == choices(fields[parameter]), f"{widget.get('name')} items differ from {parameter}'s choices"
    assert choices(fields["interpolation"]) == ["nearest", "linear", "cubic"]
    assert choices(fields["planeSliceViewName"]) == list(WidgetSupport.PATIENT_SLICE_VIEW_NAMES)


def test_enum_parameters_label_every_member_and_default_to_a_member():
    fields, defaults, enums = parameterNodeFields(), parameterNodeDefaults(), enumClasses()
    enumFields = {name: ast.unparse(annotation) for name, annotation in fields.items()
                  if parameterKind(annotation) == "enum"}
    assert set(enumFields) == {"sectionType", "slabMode", "planeOrientation", "distortionOverlay", "lumenSource"}
    for parameter, enumName in enumFields.items():
        classDef = enums[enumName]
        members = enumMembers(classDef)
        assert any(isinstance(s, ast.FunctionDef) and s.name == "label" for s in classDef.body), (
            f"{enumName} has no label() for the combo box")
        labelSource = ast.unparse(next(s for s in classDef.body if isinstance(s, ast.FunctionDef) and s.name == "label"))
        assert all(f"{enumName}.{member}" in labelSource for member in members), f"{enumName}.label misses a member"
        assert ast.unparse(defaults[parameter]) in {f"{enumName}.{member}" for member in members}
    # The values are the library's words.
    assert enumMembers(enums["SlabMode"]) == ["none", "max", "min", "mean"]
    assert enumMembers(enums["SectionType"]) == ["ruled", "freeform"]
    overlays = enumMembers(enums["DistortionOverlay"])  # none first (the default), then the measures, any order
    assert overlays[0] == "none" and sorted(overlays) == sorted(WidgetSupport.DISTORTION_OVERLAY_CHOICES)


def test_every_parameter_either_recomputes_the_section_or_is_a_display_setting_or_an_output():
    fields = set(parameterNodeFields())
    compute = set(WidgetSupport.COMPUTE_PARAMETER_NAMES)
    assert compute <= fields, f"COMPUTE_PARAMETER_NAMES that are not parameters: {sorted(compute - fields)}"
    others = DISPLAY_PARAMETERS | OUTPUT_PARAMETERS | ON_DEMAND_PARAMETERS
    assert compute | others == fields, f"parameters neither recomputing nor display nor output: {sorted(fields - compute - others)}"
    assert not compute & others


def test_every_mrml_widget_receives_the_scene_from_the_top_level_widget():
    mrmlWidgets = {name for name, w in uiWidgets().items()
                   if w.get("class") in ("qMRMLNodeComboBox", "qSlicerMarkupsPlaceWidget")}
    connected = {c.findtext("receiver") for c in uiRoot().iter("connection")
                 if c.findtext("sender") == "CurvedSections"
                 and c.findtext("signal") == "mrmlSceneChanged(vtkMRMLScene*)"
                 and c.findtext("slot") == "setMRMLScene(vtkMRMLScene*)"}
    assert {"curvePlaceWidget", "measurementPlaceWidget", "planeNodeSelector"} <= mrmlWidgets
    assert mrmlWidgets <= connected, f"widgets without the scene: {sorted(mrmlWidgets - connected)}"


def test_the_measurement_selector_offers_the_markups_measureOnFlattened_takes():
    widget = uiWidgets()["measurementMarkupsSelector"]
    assert [s.text for s in widget.iter("string") if s.text and s.text.startswith("vtkMRML")] == [
        "vtkMRMLMarkupsFiducialNode", "vtkMRMLMarkupsLineNode", "vtkMRMLMarkupsCurveNode"]


# ---------------------------------------------------------------------------------------------
# The module file and the user interface package


def test_the_module_file_and_the_user_interface_use_logging_not_print_and_importlib_not_imp():
    for path in [MODULE_SOURCE] + guiFiles():
        tree = sourceTree(path)
        prints = [node.lineno for node in ast.walk(tree)
                  if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print"]
        assert not prints, f"print() in {path.name} at lines {prints}"
        imported = {alias.name for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
                    for alias in node.names}
        assert "imp" not in imported, f"{path.name} imports imp (Python 3.12 has none)"
    imported = {alias.name for node in ast.walk(moduleTree()) if isinstance(node, (ast.Import, ast.ImportFrom))
                for alias in node.names}
    assert "importlib" in imported


def test_the_module_file_stays_thin():
    lines = MODULE_SOURCE.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_MODULE_FILE_LINES, (
        f"{MODULE_SOURCE.name} has {lines} lines (at most {MAX_MODULE_FILE_LINES}): widget code goes to "
        f"{GUI_DIR.name}, computing to {LIBRARY_DIR.name}")
    classes = moduleClasses()
    assert set(classes) == {"CurvedSections", "CurvedSectionsWidget"}, sorted(classes)
    # The widget of the module file only adds the Reload to the one of the user interface package.
    widget = classes["CurvedSectionsWidget"]
    assert [ast.unparse(base) for base in widget.bases] == ["Widget.CurvedSectionsWidget"]
    assert [s.name for s in widget.body if isinstance(s, ast.FunctionDef)] == ["onReload"]
    imported = importedModules(moduleTree())
    assert not {"qt", "ctk", "vtk"} & imported, "the module file needs no qt, ctk or vtk: they are for the package"


def test_the_names_slicer_looks_up_are_in_the_module_file():
    """Slicer takes <ModuleName>Widget from the module file's namespace, ScriptedLoadableModuleWidget and
    ScriptedLoadableModuleLogic take the module name from their class names, ScriptedLoadableModule.runTest
    looks up <ModuleName>Test in the module file, and slicer_add_python_unittest runs every TestCase class
    unittest finds there: CurvedSectionsTest alone."""
    imports = {alias.asname or alias.name: node.module for node in moduleTree().body
               if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert imports.get("CurvedSectionsLogic") == "CurvedSectionsGui.ModuleLogic"
    assert imports.get("CurvedSectionsTest") == "CurvedSectionsGui.SelfTest"
    assert imports.get("Widget") == "CurvedSectionsGui"
    assert "CurvedSectionsWidget" in moduleClasses()
    assert "ScriptedLoadableModuleTest" not in imports and "unittest" not in importedModules(moduleTree())
    assert "TestCase" not in imports
    bases = {
        (WIDGET_SOURCE, "CurvedSectionsWidget"): "ScriptedLoadableModuleWidget",
        (MODULE_LOGIC_SOURCE, "CurvedSectionsLogic"): "ScriptedLoadableModuleLogic",
        (SELF_TEST_SOURCE, "CurvedSectionsTest"): "ScriptedLoadableModuleTest",
    }
    for (path, className), base in bases.items():
        classDef = moduleClasses(path).get(className)
        assert classDef is not None, f"class {className} not found in {path.name}"
        assert base in [ast.unparse(b) for b in classDef.bases], f"{className} is not a {base}"
    # One TestCase class in the user interface package: the module file imports it.
    testClasses = [name for path in guiFiles() for name, node in moduleClasses(path).items()
                   if any(ast.unparse(b) in ("ScriptedLoadableModuleTest", "unittest.TestCase") for b in node.bases)]
    assert testClasses == ["CurvedSectionsTest"]
    exported = moduleConstant("__all__")
    assert {"CurvedSectionsWidget", "CurvedSectionsLogic", "CurvedSectionsTest"} <= set(exported)
    assert all(name in moduleClasses() or name in imports for name in exported), exported


def test_the_library_submodules_cover_every_library_module_in_dependency_order():
    assertReloadOrder(LIBRARY_DIR, moduleConstant("LIBRARY_SUBMODULES"), "LIBRARY_SUBMODULES")
    assert moduleConstant("LIBRARY_PACKAGE") == LIBRARY_DIR.name


def test_the_gui_submodules_cover_every_user_interface_module_in_dependency_order():
    assert moduleConstant("GUI_PACKAGE") == GUI_DIR.name
    assertReloadOrder(GUI_DIR, moduleConstant("GUI_SUBMODULES"), "GUI_SUBMODULES")


def test_reload_goes_through_the_library_before_the_user_interface_that_imports_it():
    reload = next(node for node in moduleTree().body if isinstance(node, ast.FunctionDef)
                  and node.name == "reloadSubmodules")
    names = [node.id for node in ast.walk(reload) if isinstance(node, ast.Name)]
    assert names.index("LIBRARY_SUBMODULES") < names.index("GUI_SUBMODULES")
    assert any(ast.unparse(node) == "importlib.reload" for node in ast.walk(reload))
    onReload = next(s for s in moduleClasses()["CurvedSectionsWidget"].body if isinstance(s, ast.FunctionDef))
    calls = [ast.unparse(node.func) for node in ast.walk(onReload) if isinstance(node, ast.Call)]
    assert calls == ["reloadSubmodules", "ScriptedLoadableModuleWidget.onReload"]
    # The library never imports the user interface: it is reloaded first, and must run without Slicer.
    for path in LIBRARY_DIR.rglob("*.py"):
        assert not any(isWithin(module, [GUI_DIR.name]) for module in importedModules(sourceTree(path))), path


def test_the_library_needs_no_slicer_application():
    """No file of CurvedSectionsLib imports qt, ctk, slicer.ScriptedLoadableModule, the parameter node wrapper
    or the user interface, nor reads slicer.mrmlScene, slicer.app, slicer.modules (the web front end
    included: it gets its scene from trame-slicer)."""
    offenders = []
    for path in sorted(LIBRARY_DIR.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        tree = sourceTree(path)
        name = path.relative_to(MODULE_DIR).as_posix()
        for module in sorted(importedModules(tree)):
            if isWithin(module, SLICER_APPLICATION_MODULES) or (
                    module.startswith("slicer.") and module.split(".")[1] in SLICER_APPLICATION_ATTRIBUTES):
                offenders.append(f"{name} imports {module}")
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "slicer"
                    and node.attr in SLICER_APPLICATION_ATTRIBUTES):
                offenders.append(f"{name}:{node.lineno} reads slicer.{node.attr}")
    assert not offenders, "\n".join(offenders)
    # The checks see what they look for.
    sample = ast.parse("import qt\nfrom slicer.ScriptedLoadableModule import ScriptedLoadableModuleLogic\n"
                       "from slicer import app\nx = slicer.mrmlScene\n")
    assert {"qt", "slicer.ScriptedLoadableModule", "slicer.app"} <= importedModules(sample)
    assert any(isinstance(n, ast.Attribute) and n.attr == "mrmlScene" for n in ast.walk(sample))


def test_the_help_text_has_a_how_to_and_the_acknowledgement_cites_the_paper():
    source = MODULE_SOURCE.read_text(encoding="utf-8")
    help = re.search(r"self\.parent\.helpText = _\(\"\"\"(.*?)\"\"\"\)", source, re.S).group(1)
    acknowledgement = re.search(r"self\.parent\.acknowledgementText = _\(\"\"\"(.*?)\"\"\"\)", source, re.S).group(1)
    assert "<ol>" in help and "Apply" in help and "Auto-update" in help and "New curve" in help
    for words in ("Saroul", "Gerlach", "Hersch", "Exploring curved anatomic structures with surface",
                  "IEEE Visualization 2003"):
        assert words in " ".join(acknowledgement.split()), f"acknowledgement does not cite {words!r}"


def moduleDependencies():
    """The list literal of `self.parent.dependencies = [...]` in the module file."""
    for node in ast.walk(moduleTree()):
        if isinstance(node, ast.Assign) and any(ast.unparse(t) == "self.parent.dependencies" for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("the module file sets no self.parent.dependencies")


def test_the_module_depends_on_every_slicer_module_it_uses():
    """Slicer loads a module's dependencies first: the panel places curves with the Markups module's place
    widgets (qSlicerMarkupsPlaceWidget) and jumps the slice views with slicer.modules.markups.logic()."""
    dependencies = {name.lower() for name in moduleDependencies()}
    used = set()
    for path in [MODULE_SOURCE] + [p for p in guiFiles() if p != SELF_TEST_SOURCE]:
        for node in ast.walk(sourceTree(path)):
            if isinstance(node, ast.Attribute) and ast.unparse(node.value) == "slicer.modules":
                used.add(node.attr.lower())
            if isinstance(node, ast.Attribute) and node.attr.startswith("qSlicerMarkups"):
                used.add("markups")
    assert "markups" in used
    assert used <= dependencies, f"modules used but not declared as dependencies: {sorted(used - dependencies)}"


def test_the_self_test_runs_every_test_method_it_defines():
    testClass = moduleClasses(SELF_TEST_SOURCE)["CurvedSectionsTest"]
    assert any(ast.unparse(base) == "ScriptedLoadableModuleTest" for base in testClass.bases)
    defined = {s.name for s in testClass.body if isinstance(s, ast.FunctionDef) and s.name.startswith("test_")}
    # and those of its mixins of test cases (SelfTest*.py beside it)
    mixins = {ast.unparse(base) for base in testClass.bases} - {"ScriptedLoadableModuleTest"}
    for path in sorted(GUI_DIR.glob("SelfTest?*.py")):
        for name, classDef in moduleClasses(path).items():
            if name in mixins:
                mixins.discard(name)
                defined |= {s.name for s in classDef.body if isinstance(s, ast.FunctionDef) and s.name.startswith("test_")}
    assert not mixins, f"test case mixins not found beside {SELF_TEST_SOURCE.name}: {sorted(mixins)}"
    runTest = next(s for s in testClass.body if isinstance(s, ast.FunctionDef) and s.name == "runTest")
    called = {node.attr for node in ast.walk(runTest) if isinstance(node, ast.Attribute) and node.attr.startswith("test_")}
    assert defined == called, f"test methods runTest does not run: {sorted(defined - called)}"
    for name in ("test_WidgetAppliesAndReusesItsOutputs", "test_WidgetAutoUpdatesOnceAfterABurstOfPointMoves",
                 "test_WidgetComputesAFreeformSectionThroughThreeOrderedCurves",
                 "test_ClickInTheFlattenedViewJumpsTheSliceViewsToIts3DPoint",
                 "test_CancelInTheProgressDialogLeavesTheSceneAsItWas",
                 "test_CrossSectionsOfTheAortaShowTheStraightenedVolumeThePlaneAndTheProfile",
                 "test_ChangesAndClicksDuringAComputationAreComputedAfterIt"):
        assert name in defined


def test_the_self_test_needs_no_network():
    source = SELF_TEST_SOURCE.read_text(encoding="utf-8")
    for forbidden in ("SampleData", "urllib", "requests", "http://", "download"):
        assert forbidden not in source.split("class CurvedSectionsTest")[1], f"the self-test uses {forbidden}"


# ---------------------------------------------------------------------------------------------
# CMake files


def test_every_library_and_user_interface_python_file_is_listed_in_the_module_cmakelists():
    listed = set(cmakeList(MODULE_CMAKE, "MODULE_PYTHON_SCRIPTS"))
    for packageDir in (LIBRARY_DIR, GUI_DIR):
        files = packageFiles(packageDir)
        assert files, f"no files found in {packageDir.name}"
        missing = files - listed
        assert not missing, f"files missing from MODULE_PYTHON_SCRIPTS in {MODULE_CMAKE}: {sorted(missing)}"
    absent = {entry for entry in listed if not (MODULE_DIR / entry).is_file()}
    assert not absent, f"MODULE_PYTHON_SCRIPTS lists files that do not exist: {sorted(absent)}"
    # Nothing that Slicer does not need: the web front end runs outside Slicer (a pip extra).
    assert listed == packageFiles(LIBRARY_DIR) | packageFiles(GUI_DIR) | {"CurvedSections.py"}, sorted(listed)
    assert not any(entry.startswith("CurvedSectionsWeb/") for entry in listed)
    assert {"CurvedSectionsGui/__init__.py", "CurvedSectionsGui/Widget.py", "CurvedSectionsGui/SelfTest.py"} <= listed


def test_the_module_cmakelists_lists_the_module_script_and_registers_its_unittest():
    assert "CurvedSections.py" in cmakeList(MODULE_CMAKE, "MODULE_PYTHON_SCRIPTS")
    text = MODULE_CMAKE.read_text(encoding="utf-8")
    assert "slicerMacroBuildScriptedModule(" in text
    assert re.search(r"if\(BUILD_TESTING\).*slicer_add_python_unittest\(SCRIPT \$\{MODULE_NAME\}\.py\).*endif\(\)",
                     text, re.S)


def test_every_resource_listed_in_the_module_cmakelists_exists():
    resources = cmakeList(MODULE_CMAKE, "MODULE_PYTHON_RESOURCES")
    assert "Resources/UI/CurvedSections.ui" in resources and "Resources/Icons/CurvedSections.png" in resources
    missing = [r for r in resources if not (MODULE_DIR / r).is_file()]
    assert not missing, f"resources listed but absent: {missing}"


def test_the_extension_cmakelists_sets_every_extension_field_to_a_non_empty_value():
    fields = extensionFields()
    empty = [f for f in EXTENSION_FIELDS if not fields.get(f, "").strip()]
    assert not empty, f"EXTENSION_* fields missing or empty in {EXTENSION_CMAKE}: {empty}"
    text = EXTENSION_CMAKE.read_text(encoding="utf-8")
    for required in ("project(CurvedSections)", "find_package(Slicer REQUIRED)", "add_subdirectory(CurvedSections)",
                     "${Slicer_EXTENSION_GENERATE_CONFIG}", "${Slicer_EXTENSION_CPACK}"):
        assert required in text
    assert "Saroul" in fields["DESCRIPTION"] and "free-form" in fields["DESCRIPTION"]


def test_the_extension_cmakelists_follows_slicer_5_10s_extension_template():
    text = re.sub(r"#[^\n]*", "", EXTENSION_CMAKE.read_text(encoding="utf-8"))
    match = re.search(r"cmake_minimum_required\(\s*VERSION\s+([\d.]+)\.\.\.([\d.]+)\s+FATAL_ERROR\s*\)", text)
    assert match, "cmake_minimum_required(VERSION <min>...<max> FATAL_ERROR) not found"
    minimum, maximum = (tuple(int(part) for part in version.split(".")) for version in match.groups())
    assert minimum >= TEMPLATE_CMAKE_VERSIONS[0], f"CMake {match.group(1)} is older than Slicer 5.10's template asks"
    assert maximum >= TEMPLATE_CMAKE_VERSIONS[1], f"CMake policies up to {match.group(2)} only"
    assert text.index("cmake_minimum_required") < text.index("project(")
    moved = [field for field in MOVED_TO_THE_CATALOG_ENTRY if re.search(r"set\(\s*EXTENSION_" + field + r"\b", text)]
    assert not moved, f"EXTENSION_{moved} belong in {CATALOG_ENTRY.name} now"


def test_the_extension_urls_all_point_to_files_of_the_repository():
    fields = extensionFields()
    assert fields["HOMEPAGE"].startswith("https://github.com/")
    assert "slicer" in fields["HOMEPAGE"].rsplit("/", 1)[-1].lower()  # the Extensions Index asks for Slicer<Name>
    for field in ("ICONURL", "SCREENSHOTURLS"):
        for url in fields[field].split():
            assert url.startswith(fields["HOMEPAGE"] + "/"), f"EXTENSION_{field} {url} is outside the homepage"
            assert repositoryPathOfUrl(url).is_file(), f"EXTENSION_{field} {url} names no file of the repository"


# ---------------------------------------------------------------------------------------------
# The extension catalog entry


def catalogEntry():
    return json.loads(CATALOG_ENTRY.read_text(encoding="utf-8"))


def test_the_catalog_entry_follows_the_extensions_index_schema():
    entry = catalogEntry()
    assert CATALOG_REQUIRED <= set(entry)
    unknown = set(entry) - set(CATALOG_PROPERTIES)
    assert not unknown, f"properties the catalog schema does not allow: {sorted(unknown)}"
    for key, value in entry.items():
        assert isinstance(value, CATALOG_PROPERTIES[key]), f"{key} must be a {CATALOG_PROPERTIES[key].__name__}"
    assert entry["$schema"] == CATALOG_SCHEMA_URL
    assert entry.get("scm_type", "git") in ("git", "local")
    assert entry.get("tier", 5) in (1, 3, 5)
    assert all(isinstance(item, str) for item in entry.get("build_dependencies", []))
    assert urlScheme(entry["scm_url"]) in ("git", "https")


def urlScheme(url):
    return url.split("://", 1)[0] if "://" in url else ""


def test_the_catalog_entry_agrees_with_the_extension_cmakelists():
    entry, fields = catalogEntry(), extensionFields()
    project = re.search(r"project\((\w+)", EXTENSION_CMAKE.read_text(encoding="utf-8")).group(1)
    assert CATALOG_ENTRY.stem == project  # the Extensions Index names the file after the extension
    # The category is the catalog entry's alone now: the module's own category in the module file.
    moduleCategories = re.findall(r'translate\("qSlicerAbstractCoreModule", "([^"]+)"\)',
                                  MODULE_SOURCE.read_text(encoding="utf-8"))
    assert entry["category"] in moduleCategories and entry["category"].strip()
    assert entry["scm_url"].removesuffix(".git") == fields["HOMEPAGE"]
    depends = [] if fields["DEPENDS"] == "NA" else fields["DEPENDS"].split()
    assert entry.get("build_dependencies", []) == depends
    assert entry.get("build_subdirectory", ".") == "."  # not a superbuild


# ---------------------------------------------------------------------------------------------
# Python sources, icons and the screenshot


@pytest.mark.parametrize("command", ["running interpreter"] + SUPPORTED_INTERPRETERS)
def test_every_python_file_compiles_under_each_supported_interpreter(command):
    interpreter = sys.executable if command == "running interpreter" else workingInterpreter(command)
    if interpreter is None:
        pytest.skip(f"{command} is not available on PATH")
    files = [str(p) for p in pythonFiles()]
    assert str(MODULE_SOURCE) in files and __file__ in files
    assert {str(path) for path in guiFiles()} <= set(files)
    # compile() rather than py_compile: nothing is written next to the sources.
    script = ("import sys\n"
              "for f in sys.argv[1:]:\n"
              "    compile(open(f, 'rb').read(), f, 'exec', dont_inherit=True)\n")
    result = subprocess.run([interpreter, "-c", script, *files], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"{command} ({interpreter}) cannot compile:\n{result.stderr}"


@pytest.mark.parametrize("icon", ICONS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_the_icon_is_a_128_by_128_png(icon):
    assert pngSize(icon) == (128, 128)


def test_the_module_icon_and_the_extension_icon_are_the_same_image():
    assert ICONS[0].read_bytes() == ICONS[1].read_bytes()


def test_every_screenshot_is_a_png_of_a_reasonable_size():
    urls = extensionFields()["SCREENSHOTURLS"].split()
    assert urls
    for url in urls:
        path = repositoryPathOfUrl(url)
        width, height = pngSize(path)
        assert width >= 800 and height >= 400, f"{path.name} is {width} x {height}"
        assert path.stat().st_size <= MAX_SCREENSHOT_BYTES, f"{path.name} is {path.stat().st_size} bytes"
