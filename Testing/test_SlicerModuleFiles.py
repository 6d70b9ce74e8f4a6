"""Consistency checks of the Slicer module's files that run without the Slicer application.

The module file CurvedSections.py needs Slicer (qt, ctk, slicer.ScriptedLoadableModule) and cannot
be imported here, so it is read as source and parsed with `ast`; the .ui file is parsed as XML.
"""

import ast
import re
import os
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODULE_DIR = REPO / "CurvedSections"
MODULE_SOURCE = MODULE_DIR / "CurvedSections.py"
UI_FILE = MODULE_DIR / "Resources" / "UI" / "CurvedSections.ui"
LIBRARY_DIR = MODULE_DIR / "CurvedSectionsLib"
MODULE_CMAKE = MODULE_DIR / "CMakeLists.txt"
EXTENSION_CMAKE = REPO / "CMakeLists.txt"
ICONS = [MODULE_DIR / "Resources" / "Icons" / "CurvedSections.png", REPO / "Resources" / "Icons" / "CurvedSections.png"]
PARAMETER_NODE_CLASS = "CurvedSectionsParameterNode"
EXTENSION_FIELDS = ["HOMEPAGE", "CATEGORY", "CONTRIBUTORS", "DESCRIPTION", "ICONURL", "SCREENSHOTURLS", "DEPENDS"]
SUPPORTED_INTERPRETERS = ["python3.10", "python3.11", "python3.12"]

# Widget classes that slicer.parameterNodeWrapper can bind to each kind of parameter
# (its connectors compare the exact widget type).
WIDGETS_FOR_KIND = {
    "float": {"ctkSliderWidget", "QDoubleSpinBox"},
    "int": {"QSpinBox", "QSlider"},
    "bool": {"QCheckBox"},
    "choice": {"QComboBox"},
    "str": {"QLineEdit", "QTextEdit"},
    "node": {"qMRMLNodeComboBox"},
}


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


def boundWidgets():
    """{parameter name: widget element} for every widget with a SlicerParameterName property."""
    bound = {}
    for name, widget in uiWidgets().items():
        parameter = stringProperty(widget, "SlicerParameterName")
        if parameter is not None:
            assert parameter not in bound, f"parameter {parameter!r} is bound to two widgets"
            bound[parameter] = widget
    return bound


def moduleTree():
    return ast.parse(MODULE_SOURCE.read_text(encoding="utf-8"), filename=str(MODULE_SOURCE))


def parameterNodeFields():
    """{field name: annotation node} of the @parameterNodeWrapper class of the module."""
    for node in ast.walk(moduleTree()):
        if isinstance(node, ast.ClassDef) and node.name == PARAMETER_NODE_CLASS:
            decorators = [ast.unparse(d) for d in node.decorator_list]
            assert "parameterNodeWrapper" in decorators, f"{PARAMETER_NODE_CLASS} is not a @parameterNodeWrapper"
            return {s.target.id: s.annotation for s in node.body
                    if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}
    raise AssertionError(f"class {PARAMETER_NODE_CLASS} not found in {MODULE_SOURCE.name}")


def parameterKind(annotation):
    """'float', 'int', 'bool', 'str', 'choice' or 'node' for a field annotation."""
    text = ast.unparse(annotation)
    if isinstance(annotation, ast.Subscript) and ast.unparse(annotation.value) in ("Annotated", "typing.Annotated"):
        base = ast.unparse(annotation.slice.elts[0])
        if base in ("str", "int", "float", "bool") and "Choice(" in text:
            return "choice"
        return base
    if re.fullmatch(r"(slicer\.)?vtkMRML\w+Node", text):
        return "node"
    return text


def uiAttributesUsedByModule():
    """Names N of every `self.ui.N` in the module source."""
    names = set()
    for node in ast.walk(moduleTree()):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute) and node.value.attr == "ui"
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "self"):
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


def pythonFiles():
    files = [p for base in (MODULE_DIR, REPO / "Testing") for p in sorted(base.rglob("*.py"))]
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


# ---------------------------------------------------------------------------------------------
# The .ui file and its binding to the parameter node


def test_the_ui_file_parses_as_qt_designer_xml_with_a_qmrmlwidget_root():
    root = uiRoot()
    assert root.tag == "ui"
    top = root.find("widget")
    assert top is not None and top.get("class") == "qMRMLWidget" and top.get("name") == "CurvedSections"


def test_every_ui_widget_the_module_uses_exists_in_the_ui_file():
    used = uiAttributesUsedByModule()
    assert "applyButton" in used
    missing = used - set(uiWidgets())
    assert not missing, f"self.ui names without a widget in {UI_FILE.name}: {sorted(missing)}"


def test_every_slicer_parameter_name_in_the_ui_is_a_field_of_the_parameter_node():
    unknown = set(boundWidgets()) - set(parameterNodeFields())
    assert not unknown, f"SlicerParameterName values that are not {PARAMETER_NODE_CLASS} fields: {sorted(unknown)}"


def test_every_parameter_node_field_has_a_widget_bound_to_it():
    unbound = set(parameterNodeFields()) - set(boundWidgets())
    assert not unbound, f"{PARAMETER_NODE_CLASS} fields without a widget in {UI_FILE.name}: {sorted(unbound)}"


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


def test_every_node_selector_receives_the_scene_from_the_top_level_widget():
    selectors = {name for name, w in uiWidgets().items() if w.get("class") == "qMRMLNodeComboBox"}
    connected = {c.findtext("receiver") for c in uiRoot().iter("connection")
                 if c.findtext("sender") == "CurvedSections"
                 and c.findtext("signal") == "mrmlSceneChanged(vtkMRMLScene*)"
                 and c.findtext("slot") == "setMRMLScene(vtkMRMLScene*)"}
    assert selectors and selectors <= connected, f"selectors without the scene: {sorted(selectors - connected)}"


def test_the_interpolation_combo_box_offers_the_choices_of_the_parameter_node():
    field = ast.unparse(parameterNodeFields()["interpolation"])
    choices = re.search(r"Choice\(\[(.*?)\]\)", field).group(1)
    expected = [c.strip().strip("'\"") for c in choices.split(",")]
    widget = boundWidgets()["interpolation"]
    items = [item.find("property/string").text for item in widget.findall("item")]
    assert items == expected == ["nearest", "linear", "cubic"]


# ---------------------------------------------------------------------------------------------
# CMake files


def test_every_library_python_file_is_listed_in_the_module_cmakelists():
    listed = set(cmakeList(MODULE_CMAKE, "MODULE_PYTHON_SCRIPTS"))
    files = {p.relative_to(MODULE_DIR).as_posix() for p in LIBRARY_DIR.rglob("*.py") if "__pycache__" not in p.parts}
    assert files, "no library files found"
    missing = files - listed
    assert not missing, f"library files missing from MODULE_PYTHON_SCRIPTS in {MODULE_CMAKE}: {sorted(missing)}"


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
                     "${Slicer_EXTENSION_CPACK}"):
        assert required in text


def test_the_extension_urls_all_point_to_the_extension_homepage():
    fields = extensionFields()
    for field in ("ICONURL", "SCREENSHOTURLS"):
        for url in fields[field].split():
            assert url.startswith(fields["HOMEPAGE"] + "/"), f"EXTENSION_{field} {url} is outside the homepage"


# ---------------------------------------------------------------------------------------------
# Python sources and icons


@pytest.mark.parametrize("command", ["running interpreter"] + SUPPORTED_INTERPRETERS)
def test_every_python_file_compiles_under_each_supported_interpreter(command):
    interpreter = sys.executable if command == "running interpreter" else workingInterpreter(command)
    if interpreter is None:
        pytest.skip(f"{command} is not available on PATH")
    files = [str(p) for p in pythonFiles()]
    assert str(MODULE_SOURCE) in files and __file__ in files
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
