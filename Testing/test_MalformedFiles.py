"""Malformed input files and values on the command line: one line on stderr, exit code 2, no traceback,
no output left behind, the input files unchanged; for ruled and free-form sections (these through a good
curve and the one tested, read last).

The command runs in this process, with stderr captured at the file-descriptor level, so what native
libraries print counts too (test_Cli runs it as a separate process).
"""

import hashlib
import json

import numpy as np
import pytest
import SimpleITK as sitk

from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main

GOOD_CURVE = {"@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/"
                         "Schema/markups-schema-v1.0.3.json#",
              "markups": [{"type": "Curve", "coordinateSystem": "LPS", "coordinateUnits": "mm",
                           "controlPoints": [{"position": [2.0, -3.0, 4.0], "positionStatus": "defined"},
                                             {"position": [12.0, -5.0, 6.0], "positionStatus": "defined"},
                                             {"position": [18.0, -2.0, 9.0], "positionStatus": "defined"}]}]}


def fileDigest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def good_inputs(tmp_path_factory):
    """A small volume in several formats (LPS 0 to 19, -10 to 7, -5 to 10 mm) around the good curve."""
    folder = tmp_path_factory.mktemp("good")
    image = sitk.GetImageFromArray(np.random.default_rng(2).integers(-100, 100, size=(16, 18, 20)).astype(np.int16))
    image.SetOrigin((0.0, -10.0, -5.0))
    sitk.WriteImage(image, str(folder / "volume.nrrd"))
    for name, compress in (("raw.nrrd", False), ("gz.nrrd", True), ("volume.nii", False), ("volume.nii.gz", True),
                           ("volume.mha", False)):
        sitk.WriteImage(image, str(folder / name), useCompression=compress)
    sitk.WriteImage(sitk.GetImageFromArray(np.zeros((5, 6), np.int16)), str(folder / "flat.nrrd"))
    sitk.WriteImage(sitk.GetImageFromArray(np.zeros((4, 5, 6, 2), np.float32), isVector=True), str(folder / "two.nrrd"))
    (folder / "curve.mrk.json").write_text(json.dumps(GOOD_CURVE))
    secondCurve = json.loads(json.dumps(GOOD_CURVE))  # 5 mm posterior: a free-form surface of 5 x 22 mm
    for point in secondCurve["markups"][0]["controlPoints"]:
        point["position"][1] += 5.0
    (folder / "curve2.mrk.json").write_text(json.dumps(secondCurve))
    return folder


def truncated(source, fraction):
    def make(folder, inputs):
        data = (inputs / source).read_bytes()
        path = folder / f"truncated-{fraction}-{source}"
        path.write_bytes(data[:int(len(data) * fraction)])
        return path
    return make


def written(name, content):
    def make(folder, inputs):
        path = folder / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path
    return make


def curveChanged(change):
    """The good curve file with one change applied to its JSON (allow_nan writes NaN and Infinity)."""
    def make(folder, inputs):
        content = json.loads(json.dumps(GOOD_CURVE))
        change(content)
        path = folder / "changed.mrk.json"
        path.write_text(json.dumps(content, allow_nan=True))
        return path
    return make


def firstPoint(content):
    return content["markups"][0]["controlPoints"][0]


def existing(name):
    return lambda folder, inputs: inputs / name


BAD_VOLUMES = {
    "empty file": (written("empty.nrrd", b""), "is empty"),
    "raw NRRD cut in half": (truncated("raw.nrrd", 0.5), "fread got only"),
    "gzip NRRD cut short": (truncated("gz.nrrd", 0.9), "expected 11520 bytes but received"),
    "NIfTI cut in half": (truncated("volume.nii", 0.5), "is truncated: it holds"),
    "gzip NIfTI cut short": (truncated("volume.nii.gz", 0.8), "is truncated or damaged"),
    "MetaImage cut short": (truncated("volume.mha", 0.7), "data not read completely"),
    "NRRD header only": (truncated("raw.nrrd", 0.02), "cannot read volume"),
    "text in an NRRD file": (written("text.nrrd", "this is not an image\n"), "not in a volume format SimpleITK reads"),
    "NRRD header with wrong sizes": (written("sizes.nrrd", "NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10\n"
                                             "encoding: raw\n\n"), "parsed 2 values, but dimension is 3"),
    "2D image": (existing("flat.nrrd"), "has 2 dimensions"),
    "2-component vector image": (existing("two.nrrd"), "has 2 components"),
    "a folder without DICOM files": (lambda folder, inputs: folder, "holds no DICOM series"),
}

BAD_CURVES = {
    "empty file": (written("empty.mrk.json", b""), "is empty"),
    "binary garbage": (written("garbage.mrk.json", bytes(range(256))), "is not a markups JSON file"),
    "JSON cut short": (written("cut.mrk.json", json.dumps(GOOD_CURVE)[:80]), "is not a markups JSON file"),
    "a list at the top": (written("list.mrk.json", "[1, 2, 3]"), "holds no markups"),
    "markups not a list": (curveChanged(lambda c: c.update(markups={"type": "Curve"})), "holds no markups"),
    "markups empty": (curveChanged(lambda c: c.update(markups=[])), "holds no markups"),
    "only fiducials": (curveChanged(lambda c: c["markups"][0].update(type="Fiducial")), "holds no curve"),
    "a curve after a fiducial": (curveChanged(lambda c: c["markups"].insert(0, {"type": "Fiducial"})),
                                 "the first markups item is not a curve"),
    "controlPoints missing": (curveChanged(lambda c: c["markups"][0].pop("controlPoints")), "no controlPoints list"),
    "controlPoints not a list": (curveChanged(lambda c: c["markups"][0].update(controlPoints={"0": [1, 2, 3]})),
                                 "no controlPoints list"),
    "a control point not an object": (curveChanged(lambda c: c["markups"][0]["controlPoints"].insert(1, [1, 2, 3])),
                                      "control point 2 is not an object"),
    "position with 2 numbers": (curveChanged(lambda c: firstPoint(c).update(position=[1.0, 2.0])),
                                "control point 1 has position [1.0, 2.0]; expected 3 numbers"),
    "position missing": (curveChanged(lambda c: firstPoint(c).pop("position")), "control point 1 has position null"),
    "position as text": (curveChanged(lambda c: firstPoint(c).update(position="1 2 3")), "expected 3 numbers"),
    "NaN coordinate": (curveChanged(lambda c: firstPoint(c).update(position=[float("nan"), 2.0, 3.0])),
                       "control point 1 has non-finite coordinates [NaN, 2.0, 3.0]"),
    "infinite coordinate": (curveChanged(lambda c: firstPoint(c).update(position=[1.0, float("inf"), 3.0])),
                            "non-finite coordinates"),
    "unknown coordinate system": (curveChanged(lambda c: c["markups"][0].update(coordinateSystem="IJK")),
                                  "coordinateSystem is 'IJK'; expected LPS or RAS"),
    "centimetres": (curveChanged(lambda c: c["markups"][0].update(coordinateUnits="cm")), "only mm is supported"),
    "one control point": (curveChanged(lambda c: c["markups"][0].update(controlPoints=[firstPoint(c)])),
                          "needs at least 2 control points, has 1"),
    "all points the same": (curveChanged(lambda c: c["markups"][0].update(controlPoints=[firstPoint(c)] * 3)),
                            "all points coincide"),
    "empty CSV": (written("empty.csv", b""), "is empty"),
    "CSV with a header only": (written("header.csv", "x,y,z\n"), "holds 0 points; a curve needs at least 2"),
    "CSV rows of 2 numbers": (written("two.csv", "1,2\n3,4\n"), "line 1: 2 fields"),
    "CSV with NaN": (written("nan.csv", "1,2,nan\n3,4,5\n"), "line 1: non-finite coordinates"),
    "FCSV with no points": (written("none.fcsv", "# Markups fiducial file version = 4.11\n"
                                                 "# CoordinateSystem = LPS\n"), "holds no points"),
}

BAD_VALUES = {
    "ruled": {
        "step NaN": (["--step", "nan"], "--step must be a number from 0.001 to 1000 mm, got nan"),
        "step infinite": (["--step", "inf"], "--step must be a number from 0.001 to 1000 mm, got inf"),
        "step zero": (["--step", "0"], "--step must be a number from 0.001 to 1000 mm, got 0"),
        "half-width infinite": (["--half-width", "inf"], "--half-width must be a number from 0.001 to 100000 mm, "
                                                         "got inf"),
        "rotation NaN": (["--rotation", "nan"], "--rotation must be a number from -360 to 360 deg, got nan"),
    },
    "freeform": {
        "step NaN": (["--step", "nan"], "--step must be a number from 0.001 to 1000 mm, got nan"),
        "step infinite": (["--step", "inf"], "--step must be a number from 0.001 to 1000 mm, got inf"),
        "step zero": (["--step", "0"], "--step must be a number from 0.001 to 1000 mm, got 0"),
        "reference past 1": (["--reference", "1.5"], "--reference must be a number from 0 to 1, got 1.5"),
        "reference below 0": (["--reference", "-0.1"], "--reference must be a number from 0 to 1, got -0.1"),
        "reference NaN": (["--reference", "nan"], "--reference must be a number from 0 to 1, got nan"),
        "reference infinite": (["--reference", "inf"], "--reference must be a number from 0 to 1, got inf"),
        "plane normal of 2 numbers": (["--plane-normal", "1,2"],
                                      "--plane-normal takes three finite numbers X,Y,Z, not all 0; got '1,2'"),
        "plane normal of 4 numbers": (["--plane-normal", "1,2,3,4"], "not all 0; got '1,2,3,4'"),
        "plane normal as words": (["--plane-normal", "up"], "three finite numbers X,Y,Z, not all 0; got 'up'"),
        "plane normal empty": (["--plane-normal", ""], "three finite numbers X,Y,Z, not all 0; got ''"),
        "plane normal NaN": (["--plane-normal", "nan,0,1"], "finite numbers X,Y,Z, not all 0; got 'nan,0,1'"),
        "plane normal infinite": (["--plane-normal", "0,-inf,1"], "finite numbers X,Y,Z, not all 0; got '0,-inf,1'"),
        "plane normal zero": (["--plane-normal", "0,0,0"], "takes three finite numbers X,Y,Z, not all 0"),
        # The surface runs from one curve to the other along P: planes of normal S contain that direction.
        "planes along the reference curve": (["--plane-normal", "0,0,1"], "the planes do not cut the surface across"),
        "band zero": (["--band", "0"], "--band must be a number from 0.01 to 10000 mm, got 0"),
        "band NaN": (["--band", "nan"], "--band must be a number from 0.01 to 10000 mm, got nan"),
    },
}
BAD_VALUE_CASES = [(command, case) for command, cases in BAD_VALUES.items() for case in cases]
COMMANDS = ("ruled", "freeform")


def assertOneLineErrorAndNothingLeft(exitCode, captured, message, out):
    assert exitCode == EXIT_BAD_INPUT
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("curved-sections: error: ") and message in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists(), f"left behind: {sorted(p.name for p in out.rglob('*'))}"


def runRuled(volume, curve, out, *extra):
    return main(["ruled", "--volume", str(volume), "--curve", str(curve), "--out", str(out), *map(str, extra)])


def runSection(command, volume, curve, out, *extra):
    """A ruled section along curve, or a free-form one through the good second curve and curve."""
    if command == "ruled":
        return runRuled(volume, curve, out, *extra)
    return main(["freeform", "--volume", str(volume), "--curve", str(curve.parent / "curve2.mrk.json"),
                 "--curve", str(curve), "--out", str(out), *map(str, extra)])


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", BAD_VOLUMES)
def test_a_malformed_volume_file_gives_one_line_exit_code_2_and_no_outputs(
        case, command, good_inputs, tmp_path, capfd):
    makeFile, message = BAD_VOLUMES[case]
    volume = makeFile(tmp_path, good_inputs)
    digests = {path: fileDigest(path) for path in (volume, *good_inputs.glob("curve*.mrk.json")) if path.is_file()}
    capfd.readouterr()
    exitCode = runSection(command, volume, good_inputs / "curve.mrk.json", tmp_path / "out")
    assertOneLineErrorAndNothingLeft(exitCode, capfd.readouterr(), message, tmp_path / "out")
    assert digests == {path: fileDigest(path) for path in digests}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", BAD_CURVES)
def test_a_malformed_curve_file_gives_one_line_exit_code_2_and_no_outputs(
        case, command, good_inputs, tmp_path, capfd):
    makeFile, message = BAD_CURVES[case]
    curve = makeFile(tmp_path, good_inputs)
    (tmp_path / "curve2.mrk.json").write_bytes((good_inputs / "curve2.mrk.json").read_bytes())
    digests = {path: fileDigest(path) for path in (curve, tmp_path / "curve2.mrk.json", good_inputs / "volume.nrrd")}
    capfd.readouterr()
    exitCode = runSection(command, good_inputs / "volume.nrrd", curve, tmp_path / "out")
    assertOneLineErrorAndNothingLeft(exitCode, capfd.readouterr(), message, tmp_path / "out")
    assert digests == {path: fileDigest(path) for path in digests}


@pytest.mark.parametrize("command, case", BAD_VALUE_CASES)
def test_a_non_finite_zero_or_out_of_range_parameter_gives_one_line_and_no_outputs(
        command, case, good_inputs, tmp_path, capfd):
    extra, message = BAD_VALUES[command][case]
    capfd.readouterr()
    exitCode = runSection(command, good_inputs / "volume.nrrd", good_inputs / "curve.mrk.json", tmp_path / "out",
                          *extra)
    assertOneLineErrorAndNothingLeft(exitCode, capfd.readouterr(), message, tmp_path / "out")


def test_a_free_form_section_through_one_curve_gives_one_line_and_no_outputs(good_inputs, tmp_path, capfd):
    capfd.readouterr()
    exitCode = main(["freeform", "--volume", str(good_inputs / "volume.nrrd"), "--curve",
                     str(good_inputs / "curve.mrk.json"), "--out", str(tmp_path / "out")])
    assertOneLineErrorAndNothingLeft(exitCode, capfd.readouterr(), "a free-form surface needs at least 2 boundary "
                                     "curves, got 1", tmp_path / "out")


@pytest.mark.parametrize("spacing, message", [
    ("0", "--spacing must be a number from 0.1 to 20 mm, got 0"), ("-1", "--spacing must be a number from 0.1 to 20"),
    ("nan", "got nan"), ("inf", "got inf"), ("1e300", "got 1e+300"), ("0.05", "from 0.1 to 20 mm, got 0.05"),
])
def test_a_bad_demo_spacing_is_refused_before_any_folder_is_made(spacing, message, tmp_path, capfd):
    capfd.readouterr()
    exitCode = main(["demo", "--out", str(tmp_path / "demo"), "--spacing", spacing])
    assertOneLineErrorAndNothingLeft(exitCode, capfd.readouterr(), message, tmp_path / "demo")


def test_a_too_fine_demo_says_how_large_the_phantom_would_be(tmp_path, capfd):
    capfd.readouterr()
    main(["demo", "--out", str(tmp_path / "demo"), "--spacing", "0.1"])
    error = capfd.readouterr().err
    assert "would be 1501 x 1901 x 3101 = 8,848,396,501 voxels (17.7 GB)" in error, error  # 10x the 1 mm grid


def test_a_failed_run_into_an_existing_folder_leaves_it_as_it_was(good_inputs, tmp_path, capfd):
    out = tmp_path / "existing"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (tmp_path / "half.nrrd").write_bytes((good_inputs / "raw.nrrd").read_bytes()[:3000])
    for volume in (tmp_path / "missing.nrrd", tmp_path / "half.nrrd"):
        assert runRuled(volume, good_inputs / "curve.mrk.json", out) == EXIT_BAD_INPUT
        assert sorted(path.name for path in out.iterdir()) == ["notes.txt"]  # no temporary folder either


def test_the_good_inputs_do_give_a_section(good_inputs, tmp_path):
    for name in ("volume.nrrd", "raw.nrrd", "gz.nrrd", "volume.nii", "volume.nii.gz", "volume.mha"):
        assert runRuled(good_inputs / name, good_inputs / "curve.mrk.json", tmp_path / name, "--half-width", 5) == 0
    assert runSection("freeform", good_inputs / "volume.nrrd", good_inputs / "curve.mrk.json", tmp_path / "free") == 0
    assert runSection("freeform", good_inputs / "volume.nrrd", good_inputs / "curve.mrk.json", tmp_path / "normal",
                      "--plane-normal", "1,0.5,0", "--reference", "0") == 0

