"""Request, the one description of a section request: the command line's options, the config keys, the manifest
columns, the web page's controls, the module's parameter node and the library's parameter classes all match it;
every numeric option is checked against its range in one place, with one clear message."""

import ast
import csv
import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from CurvedSectionsLib import Request
from CurvedSectionsLib.cli import Batch, Cli, Options
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.Logic import FreeformSectionParameters, RuledSectionParameters, SectionLogic
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene

MODULE_FOLDER = Path(__file__).resolve().parents[1] / "CurvedSections"
PARAMETERS_FILE = MODULE_FOLDER / "CurvedSectionsGui" / "Parameters.py"
BAD_NUMBERS = ("0", "-1", "nan", "inf", "-inf", "1e300", "9" * 400)  # and a 400-digit number


# --- The front ends match Request -----------------------------------------------------------------

@pytest.mark.parametrize("command", list(Request.SECTION_TYPES))
def test_the_command_line_options_are_the_request_parameters(command):
    actions = Cli.buildParser().commandParsers[command]._actions
    byOption = {action.option_strings[-1][2:]: action for action in actions if action.option_strings}
    specs = [spec for spec in Request.parametersOf(command) if spec.option]
    assert specs, command
    for spec in specs:
        action = byOption[spec.option]
        if spec.kind is bool:
            assert action.default is False and action.const is True, spec.option  # a flag
            assert spec.invertedOption == spec.default, spec.option  # --no-orient: orientCurves True by default
            continue
        if spec.kind is tuple:
            assert action.default is None and action.type is None, spec.option  # text X,Y,Z
            continue
        assert action.default == spec.default, spec.option
        if spec.choices is not None:
            assert tuple(action.choices) == spec.choices, spec.option
        else:
            assert action.type is spec.kind, spec.option
            assert f"from {spec.minimum:g} to {spec.maximum:g}" in action.help, spec.option
    # every other option of a section command is an input or output, not a parameter (ruled --rotations N asks for
    # two more output files, rotations.nrrd and rotations-mapping.nrrd)
    others = set(byOption) - {spec.option for spec in specs} - {"help"}
    assert others == {"config", "volume", "curve", "series-uid", "curve-coordinates", "scene", "labelmap", "out",
                      "overwrite", "curve-from-segmentation"} | ({"rotations"} if command == "ruled" else set())


def test_the_config_keys_and_manifest_columns_are_the_options(tmp_path):
    for command in Request.SECTION_TYPES:
        for spec in Request.parametersOf(command):
            if spec.option is None or spec.kind in (bool, tuple):
                continue
            value = spec.choices[-1] if spec.choices else spec.maximum
            for key in (spec.option, spec.option.replace("-", "_")):
                dest = Options.optionActions(command)[spec.option].dest
                assert Options.optionsFromMapping(command, {key: value}, "config") == {dest: value}
    known = set().union(*(Options.optionActions(command) for command in Request.SECTION_TYPES))
    assert {spec.option for spec in Request.PARAMETERS if spec.option} <= known
    manifest = tmp_path / "manifest.csv"
    columns = ["case", "type", "volume", "curves"] + sorted(known - {"volume", "curve", "config", "out", "overwrite"})
    with open(manifest, "w", newline="") as file:
        csv.writer(file).writerows([columns, ["a", "ruled", "v.nrrd", "c.mrk.json"] + [""] * (len(columns) - 4)])
    assert [case.caseId for case in Batch.readManifest(str(manifest))] == ["a"]


def test_the_library_parameter_classes_take_their_fields_and_defaults_from_request():
    for name, kind in Request.SECTION_TYPES.items():
        fields = {field.name: field.default for field in dataclasses.fields(kind.parametersClass)}
        described = [spec for spec in Request.parametersOf(name) if spec.name in fields]
        assert {spec.name for spec in described} == {spec.name for spec in Request.parametersOf(name)} - {
            "planeOrientation", "format"}  # front-end choices: the plane normal and the files
        for spec in described:
            assert fields[spec.name] == spec.default, spec.name
    assert Request.SECTION_TYPES["ruled"].parametersClass is RuledSectionParameters  # also from Logic
    assert Request.SECTION_TYPES["freeform"].parametersClass is FreeformSectionParameters


def test_the_choices_are_spelled_once():
    from CurvedSectionsLib.files import Outputs
    from CurvedSectionsLib.sampling import Sampling
    from CurvedSectionsLib import Logic

    assert Sampling.INTERPOLATION_MODES is Request.INTERPOLATION_MODES
    assert Outputs.IMAGE_FORMATS is Request.IMAGE_FORMATS
    assert Logic.SLAB_MODES is Request.SLAB_MODES
    offered = set(Request.MODULE_PLANE_ORIENTATIONS) | set(Request.WEB_PLANE_ORIENTATIONS)
    assert offered == set(Request.PLANE_ORIENTATIONS)
    assert set(Request.PLANE_ORIENTATION_LABELS) == set(Request.PLANE_ORIENTATIONS)
    assert set(Request.SLAB_MODE_LABELS) == set(Request.SLAB_MODES)


def test_the_web_controls_match_request():
    Controller = pytest.importorskip("CurvedSectionsWeb.Controller")
    parameters = Controller.WebParameters()
    for field in dataclasses.fields(parameters):
        if field.name in ("sectionType", "planeNormal_RAS"):
            continue
        assert getattr(parameters, field.name) == Request.default(field.name), field.name
    assert parameters.planeOrientation == "automatic"  # the module's word; the page's former "auto" is read
    assert Controller.parseParameter("planeOrientation", "auto") == "automatic"
    assert Controller._CHOICES == {"sectionType": tuple(Request.SECTION_TYPES),
                                   "interpolation": Request.INTERPOLATION_MODES, "slabMode": Request.SLAB_MODES,
                                   "planeOrientation": Request.WEB_PLANE_ORIENTATIONS}
    for name in Controller._NUMBER_PARAMETERS:
        spec = Request.parameter(name)
        assert spec.webControl
        assert Controller.parseParameter(name, str(spec.minimum)) == spec.minimum
        assert Controller.parseParameter(name, spec.maximum) == spec.maximum
        for outside in (spec.minimum - 1e-6 * max(1.0, abs(spec.minimum)), spec.maximum * (1 + 1e-6) + 1e-9):
            with pytest.raises(Request.CurvedSectionsError, match=f"^{spec.label} must be"):
                Controller.parseParameter(name, outside)
    assert set(Controller._NUMBER_PARAMETERS) == {"rotationDeg", "halfWidthMm", "stepMm", "slabThicknessMm",
                                                  "referenceU"}
    Page = pytest.importorskip("CurvedSectionsWeb.Page")
    assert [item["value"] for item in Page._PLANE_ITEMS] == list(Request.WEB_PLANE_ORIENTATIONS)
    assert [item["value"] for item in Page._SLAB_ITEMS] == list(Request.SLAB_MODES)


# --- The module's parameter node, read statically (slicer.parameterNodeWrapper needs the application) --------

def _parameterNodeClass():
    tree = ast.parse(PARAMETERS_FILE.read_text(encoding="utf-8"))
    classes = {node.name: node for node in tree.body if isinstance(node, ast.ClassDef)}
    fields = {statement.target.id: statement for statement in classes["CurvedSectionsParameterNode"].body
              if isinstance(statement, ast.AnnAssign)}
    return classes, fields


def _enumValues(classDef) -> list:
    return [ast.literal_eval(statement.value) for statement in classDef.body
            if isinstance(statement, ast.Assign) and isinstance(statement.value, ast.Constant)]


def _annotationCall(annotation, name):
    for node in ast.walk(annotation):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == name:
            return [ast.literal_eval(argument) for argument in node.args]
    return None


def test_the_parameter_node_fields_match_request():
    classes, fields = _parameterNodeClass()
    checked = 0
    for spec in Request.PARAMETERS:
        if spec.parameterNodeField is None:
            continue
        statement = fields[spec.parameterNodeField]
        annotation = ast.unparse(statement.annotation)
        if annotation in classes:  # an enum: its values are the choices (the module offers its plane orientations)
            values = _enumValues(classes[annotation])
            expected = Request.MODULE_PLANE_ORIENTATIONS if spec.name == "planeOrientation" else spec.choices
            assert tuple(values) == expected, spec.name
            assert ast.unparse(statement.value) == f"{annotation}.{spec.default}", spec.name
            checked += 1
            continue
        default = ast.literal_eval(statement.value)
        assert default == spec.default and type(default) is spec.kind, spec.name
        if spec.choices is not None:
            assert tuple(_annotationCall(statement.annotation, "Choice")[0]) == spec.choices, spec.name
        elif spec.kind in (int, float):
            widgetRange = tuple(_annotationCall(statement.annotation, "WithinRange"))
            assert widgetRange == (spec.widgetRange or (spec.minimum, spec.maximum)), spec.name
            assert spec.minimum <= widgetRange[0] < widgetRange[1] <= spec.maximum, spec.name
        checked += 1
    assert checked == 11
    sectionTypes = _enumValues(classes["SectionType"])
    assert tuple(sectionTypes) == tuple(Request.SECTION_TYPES)
    assert ast.unparse(fields["sectionType"].value) == "SectionType.ruled"


# --- Numbers: one check, one clear message ----------------------------------------------------------

@pytest.fixture(scope="module")
def inputs(tmp_path_factory, a_small_phantom):
    folder = tmp_path_factory.mktemp("request-inputs")
    FileIO.writeImage(str(folder / "phantom.nii.gz"), a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    scene = createScene()
    FileIO.writeCurve(str(folder / "aorta.mrk.json"), addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "A"))
    from test_FreeformSectionLogic import acrossLumenCurves

    for index, curve in enumerate(acrossLumenCurves(scene, a_small_phantom)[:2]):
        FileIO.writeCurve(str(folder / f"side{index}.mrk.json"), curve)
    return folder


def _sectionCommand(command, inputs, out):
    curves = ["--curve", inputs / "aorta.mrk.json"] if command == "ruled" else \
        ["--curve", inputs / "side0.mrk.json", "--curve", inputs / "side1.mrk.json"]
    return [command, "--volume", inputs / "phantom.nii.gz", *curves, "--out", out, "--step", "2"]


def _numericCases():
    cases = []
    for command in Request.SECTION_TYPES:
        for spec in Request.parametersOf(command):
            if spec.option and spec.kind in (int, float):
                for value in BAD_NUMBERS:
                    cases.append(pytest.param(command, spec, value, id=f"{command}-{spec.option}={value[:8]}"))
    return cases


def run(argv) -> int:
    """main's exit code, also for the usage errors argparse ends with SystemExit."""
    try:
        return main([str(item) for item in argv])
    except SystemExit as exit:
        return exit.code


def _assertOneLineError(exitCode, stderr, *expected):
    lines = stderr.strip().splitlines()
    assert exitCode == EXIT_BAD_INPUT and len(lines) == 1, stderr
    assert lines[0].startswith("curved-sections") and "Traceback" not in stderr
    assert not re.search(r"\d{20}", lines[0]), lines[0]  # no 300-digit number
    assert "Mm " not in lines[0] and "Deg " not in lines[0] and "stepMm" not in lines[0], lines[0]  # no internal names
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("command, spec, value", _numericCases())
def test_every_numeric_section_option_at_bad_values_gives_one_line_or_a_correct_result(command, spec, value, inputs,
                                                                                        tmp_path, capfd):
    out = tmp_path / "out"
    argv = _sectionCommand(command, inputs, out)
    if spec.name in ("stepMm",):
        argv = argv[:-2]
    extra = ["--slab-mode", "max"] if spec.option.startswith("slab-") else []
    capfd.readouterr()
    exitCode = run(argv + extra + [f"--{spec.option}={value}"])
    captured = capfd.readouterr()
    number = float(value)
    inRange = math.isfinite(number) and spec.minimum <= number <= spec.maximum
    if not inRange:
        line = _assertOneLineError(exitCode, captured.err, f"--{spec.option}")
        assert not out.exists()
        if spec.kind is float or value in ("0", "-1"):
            assert f"must be a number from {spec.minimum:g} to {spec.maximum:g}" in line or (
                f"must be an integer from {spec.minimum:g} to {spec.maximum:g}" in line), line
        return
    assert exitCode == 0, captured.err  # a correct result: the value was used
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"][spec.name] == pytest.approx(number)
    assert report["options"][spec.option] == pytest.approx(number)


@pytest.mark.parametrize("command, option, value", [
    (command, option, value) for command, option in (("demo", "spacing"), ("web", "port"), ("batch", "jobs"))
    for value in BAD_NUMBERS if not (option == "port" and value == "0")], ids=lambda value: str(value)[:8])  # port 0: any port (a server starts)
def test_every_numeric_option_of_the_other_commands_gives_one_line(command, option, value, tmp_path, capfd):
    argv = {"demo": ["demo", "--out", str(tmp_path / "demo")], "web": ["web"],
            "batch": ["batch", "--manifest", str(tmp_path / "m.csv"), "--out", str(tmp_path / "batch")]}[command]
    capfd.readouterr()
    exitCode = run(argv + [f"--{option}={value}"])
    _assertOneLineError(exitCode, capfd.readouterr().err, f"--{option}")
    assert not (tmp_path / "demo").exists() and not (tmp_path / "batch").exists()


def test_the_one_check_takes_numbers_of_every_type_and_refuses_the_rest_in_short_messages():
    import numpy as np

    assert Request.checkValue("stepMm", np.float32(0.5)) == 0.5 and type(Request.checkValue("stepMm", 2)) is float
    assert Request.checkValue("slabSampleCount", np.int64(7)) == 7 and Request.checkValue("slabSampleCount", 7.0) == 7
    for value, shown in ((10 ** 400, "inf"), (-10 ** 400, "-inf"), (1e300, "1e+300"), (float("nan"), "nan"),
                         ("2", "'2'"), (None, "None"), (True, "True")):
        with pytest.raises(Request.CurvedSectionsError) as error:
            Request.checkValue("stepMm", value)
        assert str(error.value) == f"Step must be a number from 0.001 to 1000 mm, got {shown}"
    with pytest.raises(Request.CurvedSectionsError, match="^Slab samples must be an integer from 1 to 255, got 2.5$"):
        Request.checkValue("slabSampleCount", 2.5)
    assert Request.checkValue("planeOrientation", "auto") == "automatic"
    assert Request.checkValue("planeNormal_RAS", (0, 0, 1e300)) == (0.0, 0.0, 1.0)


def test_step_1e300_says_so_in_one_line_instead_of_numpy_and_itk_output(inputs, tmp_path, capfd):
    capfd.readouterr()
    exitCode = main([str(item) for item in _sectionCommand("ruled", inputs, tmp_path / "out")[:-2]
                     + ["--step", "1e300"]])
    line = _assertOneLineError(exitCode, capfd.readouterr().err)
    assert line == "curved-sections: error: --step must be a number from 0.001 to 1000 mm, got 1e+300"


@pytest.mark.parametrize("normal, message", [("0,0,0", "not all 0"), ("nan,0,1", "finite"), ("1,2", "three")])
def test_a_bad_plane_normal_gives_one_line(normal, message, inputs, tmp_path, capfd):
    capfd.readouterr()
    argv = _sectionCommand("freeform", inputs, tmp_path / "out") + ["--plane-normal", normal]
    _assertOneLineError(main([str(item) for item in argv]), capfd.readouterr().err, "--plane-normal", message)


def test_a_huge_plane_normal_is_a_direction_like_any_other(inputs, tmp_path):
    assert main([str(item) for item in _sectionCommand("freeform", inputs, tmp_path / "huge")
                 + ["--plane-normal", "1e300,0,1e300"]]) == 0
    assert main([str(item) for item in _sectionCommand("freeform", inputs, tmp_path / "unit")
                 + ["--plane-normal", "1,0,1"]]) == 0
    huge, unit = (json.loads((tmp_path / name / "report.json").read_text()) for name in ("huge", "unit"))
    assert huge["parameters"]["planeNormal_RAS"] == unit["parameters"]["planeNormal_RAS"] == [-1.0, 0.0, 1.0]
    assert huge["imageSize"] == unit["imageSize"]


# --- The slab options, and a key given twice --------------------------------------------------------

@pytest.mark.parametrize("where", ["command line", "config file"])
@pytest.mark.parametrize("option, value", [("slab-thickness", "3"), ("slab-samples", "5")])
def test_a_slab_option_without_a_slab_mode_is_refused_not_ignored(where, option, value, inputs, tmp_path, capfd):
    argv = [str(item) for item in _sectionCommand("ruled", inputs, tmp_path / "out")]
    if where == "config file":
        config = tmp_path / "config.json"
        config.write_text(json.dumps({option: float(value)}))
        argv += ["--config", str(config)]
    else:
        argv += [f"--{option}", value]
    capfd.readouterr()
    line = _assertOneLineError(main(argv), capfd.readouterr().err, "needs a slab mode (--slab-mode max, min or mean)")
    assert (f"config file {tmp_path / 'config.json'}: {option}" if where == "config file" else f"--{option}") in line
    assert not (tmp_path / "out").exists()


def test_a_slab_mode_alone_takes_the_default_thickness_of_5_mm(inputs, tmp_path):
    assert Request.default("slabThicknessMm") == 5.0  # the module's default, now everywhere
    assert main([str(item) for item in _sectionCommand("ruled", inputs, tmp_path / "out")
                 + ["--slab-mode", "max"]]) == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["parameters"]["slabMode"] == "max" and report["parameters"]["slabThicknessMm"] == 5.0
    assert report["options"]["slab-thickness"] == 5.0
    thin = json.loads(json.dumps(Options.optionValues("ruled", Options.resolveSectionArguments(["ruled"]))))
    assert "slab-thickness" not in thin and "slab-samples" not in thin  # report.json stays a valid config


def test_a_config_file_giving_one_option_under_two_keys_is_refused(inputs, tmp_path, capfd):
    config = tmp_path / "config.json"
    config.write_text('{"half-width": 10, "half_width": 20}')
    argv = [str(item) for item in _sectionCommand("ruled", inputs, tmp_path / "out")] + ["--config", str(config)]
    capfd.readouterr()
    line = _assertOneLineError(main(argv), capfd.readouterr().err)
    assert line.endswith(f"config file {config}: 'half-width' and 'half_width' are the same option half-width; "
                         "give it once")


def test_a_manifest_giving_one_option_in_two_columns_is_refused(tmp_path):
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("case,type,volume,curves,half-width,half_width\na,ruled,v.nrrd,c.mrk.json,10,20\n")
    with pytest.raises(Request.CurvedSectionsError, match="has the column half-width, half_width twice"):
        Batch.readManifest(str(manifest))


def test_bad_numbers_in_a_manifest_fail_their_case_in_one_line_naming_the_column(inputs, tmp_path, capfd):
    manifest = tmp_path / "manifest.csv"
    rows = [["case", "type", "volume", "curves", "step", "slab-thickness"],
            ["huge", "ruled", inputs / "phantom.nii.gz", inputs / "aorta.mrk.json", "1e300", ""],
            ["thin", "ruled", inputs / "phantom.nii.gz", inputs / "aorta.mrk.json", "2", "3"]]
    with open(manifest, "w", newline="") as file:
        csv.writer(file).writerows(rows)
    capfd.readouterr()
    assert run(["batch", "--manifest", manifest, "--out", tmp_path / "out", "--quiet"]) == Cli.EXIT_CASES_FAILED
    summary = {row["case"]: row for row in Batch.readSummary(str(tmp_path / "out"))}
    assert summary["huge"]["error"] == "manifest: step must be a number from 0.001 to 1000 mm, got 1e+300"
    assert summary["thin"]["error"].startswith("manifest: slab-thickness needs a slab mode (--slab-mode max")
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize("command, spec", [
    pytest.param(command, spec, id=f"{command}-{spec.option}") for command in Request.SECTION_TYPES
    for spec in Request.parametersOf(command) if spec.option and spec.kind in (int, float)])
def test_every_numeric_section_option_at_its_largest_value_gives_a_result_or_one_line(command, spec, inputs,
                                                                                       tmp_path, capfd):
    out = tmp_path / "out"
    argv = _sectionCommand(command, inputs, out)
    argv = argv[:-2] if spec.option == "step" else argv
    extra = ["--slab-mode", "max"] if spec.option.startswith("slab-") else []
    capfd.readouterr()
    exitCode = run(argv + extra + [f"--{spec.option}={spec.maximum:g}"])
    captured = capfd.readouterr()
    if exitCode == EXIT_BAD_INPUT:  # a size limit, a curve too short for the step: said in one line
        _assertOneLineError(exitCode, captured.err)
        assert not out.exists()
        return
    assert exitCode == 0, captured.err
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"][spec.name] == spec.maximum


# --- One dispatch, one run function, no cycle, a light --help -----------------------------------------

def test_the_one_dispatch_computes_each_section_type_as_its_own_method_does(a_scene, a_phantom_volume_node,
                                                                            an_aorta_curve_node):
    logic = SectionLogic(a_scene)
    parameters = RuledSectionParameters(halfWidthMm=10.0, stepMm=2.0)
    dispatched = logic.computeSection("ruled", a_phantom_volume_node, [an_aorta_curve_node], parameters)
    direct = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, parameters)
    assert dispatched.sectionType == "ruled" and (dispatched.image == direct.image).all()
    with pytest.raises(Request.CurvedSectionsError, match="takes one curve, got 2"):
        logic.computeSection("ruled", a_phantom_volume_node, [an_aorta_curve_node] * 2, parameters)
    with pytest.raises(Request.CurvedSectionsError, match="takes FreeformSectionParameters, not RuledSection"):
        logic.computeSection("freeform", a_phantom_volume_node, [an_aorta_curve_node] * 2, parameters)
    with pytest.raises(Request.CurvedSectionsError, match="section type must be one of ruled, freeform; got 'planar'"):
        logic.computeSection("planar", a_phantom_volume_node, [an_aorta_curve_node], parameters)


def test_the_module_the_web_page_and_the_command_line_dispatch_through_compute_section():
    for relative in ("CurvedSectionsGui/ModuleLogic.py", "CurvedSectionsWeb/Controller.py",
                     "CurvedSectionsLib/cli/Run.py"):
        calls = {node.func.attr for node in ast.walk(ast.parse((MODULE_FOLDER / relative).read_text("utf-8")))
                 if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)}
        assert "computeSection" in calls, relative
        assert not calls & {"computeRuledSection", "computeFreeformSection"} or relative.endswith("ModuleLogic.py"), (
            relative)  # the module logic's process() is the console's ruled shortcut


def _topImports(path: Path) -> set:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def test_batch_and_cli_do_not_import_each_other_both_run_through_run():
    cliFolder = MODULE_FOLDER / "CurvedSectionsLib" / "cli"
    batchImports = _topImports(cliFolder / "Batch.py")
    assert not any(name.endswith("cli.Cli") or name == "CurvedSectionsLib.cli.Cli" for name in batchImports)
    assert "CurvedSectionsLib.cli.Run" in batchImports and "CurvedSectionsLib.cli.Run" in _topImports(
        cliFolder / "Cli.py")
    for light in ("Options.py", "Run.py"):
        assert not {"CurvedSectionsLib.cli.Cli", "CurvedSectionsLib.cli.Batch"} & _topImports(cliFolder / light)
    requestImports = _topImports(MODULE_FOLDER / "CurvedSectionsLib" / "Request.py")
    assert {name.split(".")[0] for name in requestImports} <= {"__future__", "dataclasses", "math", "numbers",
                                                                 "typing", "CurvedSectionsLib"}
    assert requestImports & {"CurvedSectionsLib.Errors"} and not any(
        name.startswith("CurvedSectionsLib.") and not name.startswith("CurvedSectionsLib.Errors")
        for name in requestImports)


def test_the_help_of_the_section_commands_imports_no_numpy_vtk_or_slicer():
    code = ("import sys; from CurvedSectionsLib.cli import Cli; Cli.buildParser().format_help(); "
            "Options = Cli.Options; Options.resolveSectionArguments(['ruled', '--step', '2']); "
            "print(sorted(m for m in ('numpy', 'vtk', 'slicer') if m in sys.modules))")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                               env={"PYTHONPATH": str(MODULE_FOLDER), "PATH": ""})
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip() == "[]"
