"""What a hostile user of the command line tries (issue 19): every voxel type SimpleITK reads, curves with
repeated or very many control points, outputs written over inputs or over stale outputs, non-finite voxels,
slabs too large for memory, twisted free-form surfaces, unhelpful messages. Each gives a correct result or one
line and exit code 2, and leaves nothing behind.

The volume is tiny (24 x 20 x 16 voxels of 1 mm) and the commands run in this process, so the file is fast.
"""

import hashlib
import json
import os

import numpy as np
import pytest
import SimpleITK as sitk

from CurvedSectionsLib.cli.Batch import readSummary
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main
from CurvedSectionsLib.files.Outputs import SECTION_FILES, sectionFileNames

RAMP_SHAPE_KJI = (16, 20, 24)
# A curve in LPS along x, inside the volume (LPS 0 to 23, 0 to 19, 0 to 15 mm)
CURVE_LPS = np.array([[2.0, 8.0, 7.0], [8.0, 9.0, 7.5], [14.0, 11.0, 8.0], [20.0, 12.0, 8.0]])


def rampArray():
    """Voxel values 0 to 99 (i + 2 j + 3 k modulo 100): every type holds them."""
    k, j, i = np.indices(RAMP_SHAPE_KJI)
    return (i + 2 * j + 3 * k) % 100


def writeVolume(path, array, isVector=False):
    sitk.WriteImage(sitk.GetImageFromArray(array, isVector=isVector), str(path))
    return path


def writeCsvCurve(path, points_LPS):
    rows = (",".join(repr(float(value)) for value in point) for point in points_LPS)
    path.write_text("x,y,z\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile")
    writeVolume(folder / "ramp.nrrd", rampArray().astype(np.float64))
    writeCsvCurve(folder / "curve.csv", CURVE_LPS)
    return folder


def ruled(volume, curve, out, *extra):
    return main(["ruled", "--volume", str(volume), "--curve", str(curve), "--out", str(out), "--half-width", "4",
                 "--interpolation", "nearest", *map(str, extra)])


def flattened(out, name="flattened.nrrd"):
    return sitk.GetArrayFromImage(sitk.ReadImage(str(out / name)))[0]


def assertOneLineError(exitCode, captured, message):
    assert exitCode == EXIT_BAD_INPUT, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("curved-sections: error: ") and message in lines[0], captured.err
    assert "Traceback" not in captured.err


# --- Every voxel type SimpleITK reads --------------------------------------------------------

SCALAR_TYPES = ("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32", "float64")


@pytest.fixture(scope="module")
def reference_section(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "out"
    assert ruled(inputs / "ramp.nrrd", inputs / "curve.csv", out) == 0
    return flattened(out), sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mask.nrrd")))[0].astype(bool)


@pytest.mark.parametrize("labelmap", [False, True], ids=["volume", "label map"])
@pytest.mark.parametrize("scalarType", SCALAR_TYPES)
def test_every_scalar_type_gives_the_same_section_as_float64(scalarType, labelmap, inputs, reference_section,
                                                             tmp_path, capfd):
    if labelmap and scalarType.startswith("float"):
        pytest.skip("label maps hold integers")
    volume = writeVolume(tmp_path / f"{scalarType}.nrrd", rampArray().astype(scalarType))
    assert sitk.ReadImage(str(volume)).GetPixelIDTypeAsString().replace(" ", "")  # SimpleITK reads it
    capfd.readouterr()
    assert ruled(volume, inputs / "curve.csv", tmp_path / "out", *(["--labelmap"] if labelmap else [])) == 0
    captured = capfd.readouterr()
    assert captured.err == ""  # no VTK or numpy warnings either
    expected, inside = reference_section
    image = flattened(tmp_path / "out")
    np.testing.assert_array_equal(image[inside], expected[inside])
    assert set(np.unique(image[inside])) <= set(range(100))


@pytest.mark.parametrize("components", [3, 4])
@pytest.mark.parametrize("scalarType", ["uint8", "int64", "float32"])
def test_vector_volumes_of_3_or_4_components_give_one_section_a_component(components, scalarType, inputs,
                                                                          reference_section, tmp_path, capfd):
    ramp = rampArray()
    array = np.stack([(ramp + 10 * c) % 100 for c in range(components)], axis=-1).astype(scalarType)
    volume = writeVolume(tmp_path / "vector.nrrd", array, isVector=True)
    capfd.readouterr()
    assert ruled(volume, inputs / "curve.csv", tmp_path / "out") == 0
    assert capfd.readouterr().err == ""
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(tmp_path / "out" / "flattened.nrrd")))[0]
    expected, inside = reference_section
    assert image.shape == expected.shape + (components,)
    for c in range(components):
        np.testing.assert_array_equal(image[..., c][inside], (expected[inside] + 10 * c) % 100)


@pytest.mark.parametrize("components", [2, 5])
def test_vector_volumes_of_other_component_counts_are_refused_in_one_line(components, inputs, tmp_path, capfd):
    volume = writeVolume(tmp_path / "vector.nrrd", np.zeros(RAMP_SHAPE_KJI + (components,), np.float32), True)
    capfd.readouterr()
    assertOneLineError(ruled(volume, inputs / "curve.csv", tmp_path / "out"), capfd.readouterr(),
                       f"has {components} components per pixel")
    assert not (tmp_path / "out").exists()


def test_a_vector_label_map_is_refused_in_one_line(inputs, tmp_path, capfd):
    volume = writeVolume(tmp_path / "vector.nrrd", np.zeros(RAMP_SHAPE_KJI + (3,), np.uint8), True)
    capfd.readouterr()
    assertOneLineError(ruled(volume, inputs / "curve.csv", tmp_path / "out", "--labelmap"), capfd.readouterr(),
                       "a label map has one")


# --- Curves: repeated points, very many points, several markups, byte-order marks ------------------------

def markupsJson(points_LPS, extraMarkups=()):
    return {"markups": [{"type": "Curve", "coordinateSystem": "LPS", "coordinateUnits": "mm",
                         "controlPoints": [{"position": [float(value) for value in point]} for point in points_LPS]},
                        *extraMarkups]}


def writeJsonCurve(path, points_LPS, extraMarkups=(), prefix=""):
    path.write_text(prefix + json.dumps(markupsJson(points_LPS, extraMarkups)), encoding="utf-8")
    return path


def report(out):
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def reference_report(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("reference-report") / "out"
    assert ruled(inputs / "ramp.nrrd", inputs / "curve.csv", out) == 0
    return report(out), flattened(out)


@pytest.mark.parametrize("fileType", ["csv", "mrk.json"])
def test_repeated_control_points_are_merged_with_a_note_and_give_the_curve_without_repeats(
        fileType, inputs, reference_report, tmp_path, capfd):
    repeated = np.repeat(CURVE_LPS, 3, axis=0)
    path = tmp_path / f"repeated.{fileType}"
    writeCsvCurve(path, repeated) if fileType == "csv" else writeJsonCurve(path, repeated)
    capfd.readouterr()
    assert ruled(inputs / "ramp.nrrd", path, tmp_path / "out") == 0
    expected, expectedImage = reference_report
    written = report(tmp_path / "out")
    assert written["curveLengthMm"] == pytest.approx(expected["curveLengthMm"], rel=1e-9)
    np.testing.assert_array_equal(flattened(tmp_path / "out"), expectedImage)
    assert any("repeats 8 control points in a row; the repeats are merged" in warning
               for warning in written["warnings"]), written["warnings"]
    assert expected["warnings"] == []


def denseCurve_LPS(count):
    """count points along a helix-like curve inside the ramp volume, and the curve's length."""
    t = np.linspace(0.0, 1.0, count)
    points = np.column_stack([3.0 + 17.0 * t, 10.0 + 3.0 * np.sin(2 * np.pi * t), 8.0 + 2.0 * np.cos(2 * np.pi * t)])
    fine = np.linspace(0.0, 1.0, 2_000_001)
    exact = np.column_stack([3.0 + 17.0 * fine, 10.0 + 3.0 * np.sin(2 * np.pi * fine),
                             8.0 + 2.0 * np.cos(2 * np.pi * fine)])
    return points, float(np.linalg.norm(np.diff(exact, axis=0), axis=1).sum())


@pytest.mark.parametrize("count", [10_000, 100_000])
@pytest.mark.parametrize("fileType", ["csv", "mrk.json"])
def test_curves_of_ten_and_a_hundred_thousand_points_are_resampled_with_a_note(count, fileType, inputs, tmp_path):
    points, lengthMm = denseCurve_LPS(count)
    path = tmp_path / f"dense.{fileType}"
    writeCsvCurve(path, points) if fileType == "csv" else writeJsonCurve(path, points)
    assert ruled(inputs / "ramp.nrrd", path, tmp_path / "out") == 0
    written = report(tmp_path / "out")
    assert written["curveLengthMm"] == pytest.approx(lengthMm, rel=1e-3)
    notes = [warning for warning in written["warnings"] if f"has {count} control points" in warning]
    assert len(notes) == 1 and "resampled to 2000 points" in notes[0], written["warnings"]


def test_a_second_curve_in_a_markups_file_is_named_as_not_read(inputs, reference_report, tmp_path):
    other = markupsJson(CURVE_LPS + [0.0, 3.0, 0.0])["markups"][0]
    path = writeJsonCurve(tmp_path / "two.mrk.json", CURVE_LPS, [other])
    assert ruled(inputs / "ramp.nrrd", path, tmp_path / "out") == 0
    written = report(tmp_path / "out")
    assert written["curveLengthMm"] == pytest.approx(reference_report[0]["curveLengthMm"], rel=1e-9)
    assert any("holds 2 markups (Curve, Curve); only the first, a Curve, is read" in warning
               for warning in written["warnings"]), written["warnings"]


def test_json_files_with_a_byte_order_mark_are_read_like_csv_files(inputs, reference_report, tmp_path):
    curve = writeJsonCurve(tmp_path / "bom.mrk.json", CURVE_LPS, prefix="\ufeff")
    config = tmp_path / "config.json"
    config.write_text("\ufeff" + json.dumps({"half-width": 3}), encoding="utf-8")
    assert main(["ruled", "--volume", str(inputs / "ramp.nrrd"), "--curve", str(curve), "--config", str(config),
                 "--interpolation", "nearest", "--out", str(tmp_path / "out")]) == 0
    written = report(tmp_path / "out")
    assert written["parameters"]["halfWidthMm"] == 3.0
    assert written["curveLengthMm"] == pytest.approx(reference_report[0]["curveLengthMm"], rel=1e-9)


# --- --overwrite: never an input, never stale files ----------------------------------------------------------

def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def freeform(volume, out, *extra):
    """A free-form section between the curve and the same curve 4 mm further along L... (S + 4 mm)."""
    return main(["freeform", "--volume", str(volume), "--curve", str(out.parent / "lower.csv"), "--curve",
                 str(out.parent / "upper.csv"), "--out", str(out), "--step", "1", *map(str, extra)])


@pytest.mark.parametrize("name", ["flattened.nrrd", "report.json", "scene.mrb", "grid.nii.gz"])
def test_overwrite_never_replaces_an_input_that_has_an_output_name(name, inputs, tmp_path, capfd):
    out = tmp_path / "out"
    out.mkdir()
    volume = out / (name if name == "flattened.nrrd" else "volume.nrrd")
    volume.write_bytes((inputs / "ramp.nrrd").read_bytes())
    if name != "flattened.nrrd":  # the volume read from its own name, the same file under an output's name
        os.link(volume, out / name)
    before = {path.name: digest(path) for path in out.iterdir()}
    capfd.readouterr()
    assertOneLineError(ruled(volume, inputs / "curve.csv", out, "--overwrite"), capfd.readouterr(),
                       f"holds the input {volume} as {name}, an output's name; inputs are never replaced")
    assert {path.name: digest(path) for path in out.iterdir()} == before


def test_overwrite_leaves_the_files_of_the_new_run_only_and_the_users_own_files(inputs, tmp_path):
    writeCsvCurve(tmp_path / "lower.csv", CURVE_LPS)
    writeCsvCurve(tmp_path / "upper.csv", CURVE_LPS + [0.0, 0.0, 4.0])
    out = tmp_path / "out"
    assert freeform(inputs / "ramp.nrrd", out, "--scene") == 0
    assert sorted(os.listdir(out)) == sorted(sectionFileNames("freeform", "nrrd", True))
    (out / "notes.txt").write_text("the user's own")
    assert ruled(inputs / "ramp.nrrd", inputs / "curve.csv", out, "--overwrite", "--format", "nii.gz") == 0
    assert sorted(os.listdir(out)) == sorted(sectionFileNames("ruled", "nii.gz") + ("notes.txt",))
    assert report(out)["sectionType"] == "ruled"
    assert ruled(inputs / "ramp.nrrd", inputs / "curve.csv", out, "--overwrite") == 0
    assert sorted(os.listdir(out)) == sorted(SECTION_FILES + ("notes.txt",))
    assert (out / "notes.txt").read_text() == "the user's own"


def test_without_overwrite_the_files_of_another_kind_of_run_are_refused_too(inputs, tmp_path, capfd):
    writeCsvCurve(tmp_path / "lower.csv", CURVE_LPS)
    writeCsvCurve(tmp_path / "upper.csv", CURVE_LPS + [0.0, 0.0, 4.0])
    out = tmp_path / "out"
    assert freeform(inputs / "ramp.nrrd", out, "--format", "nii.gz") == 0
    before = sorted(os.listdir(out))
    capfd.readouterr()
    assertOneLineError(ruled(inputs / "ramp.nrrd", inputs / "curve.csv", out), capfd.readouterr(),
                       "report.json, flattened.nii.gz, mapping.nii.gz, mask.nii.gz, distortion-overlay.png, "
                       "grid.nii.gz")
    assert sorted(os.listdir(out)) == before


# --- Batch: case ids, the batch's own files, inputs inside case folders ----------------------------------------

def writeManifest(path, rows, header="case,type,volume,curves,half-width,interpolation"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def batch(manifest, out, *extra):
    return main(["batch", "--manifest", str(manifest), "--out", str(out), "--jobs", "1", "--quiet", *map(str, extra)])


@pytest.mark.parametrize("caseId, message", [
    ("summary.csv", "is the name of a file the batch writes"),
    ("SUMMARY.CSV", "is the name of a file the batch writes"),
    ("..", "is not a folder name"),
    ("../escaped", "is not a folder name"),
    ("a/b", "is not a folder name"),
    ("/tmp/absolute", "is not a folder name"),
    (".hidden", "is not a folder name"),
    ("back\\\\slash", "is not a folder name"),
])
def test_case_ids_that_collide_with_the_batchs_files_or_escape_its_folder_are_refused(
        caseId, message, inputs, tmp_path, capfd):
    row = f"ruled,{inputs / 'ramp.nrrd'},{inputs / 'curve.csv'},4,"
    manifest = writeManifest(tmp_path / "manifest.csv", [f"ok,{row}", f"{caseId},{row}"])
    capfd.readouterr()
    assertOneLineError(batch(manifest, tmp_path / "out"), capfd.readouterr(), message)
    assert not (tmp_path / "out").exists() and sorted(os.listdir(tmp_path)) == ["manifest.csv"]


def test_a_manifest_that_is_the_batchs_summary_file_is_refused_and_kept(inputs, tmp_path, capfd):
    out = tmp_path / "out"
    out.mkdir()
    manifest = writeManifest(out / "summary.csv", [f"a,ruled,{inputs / 'ramp.nrrd'},{inputs / 'curve.csv'},4,"])
    before = manifest.read_text()
    capfd.readouterr()
    assertOneLineError(batch(manifest, out, "--overwrite"), capfd.readouterr(), "which the batch writes")
    assert manifest.read_text() == before and os.listdir(out) == ["summary.csv"]


def test_a_case_folder_holding_an_input_is_never_replaced(inputs, tmp_path, capfd):
    out = tmp_path / "out"
    (out / "a").mkdir(parents=True)
    volume = out / "a" / "flattened.nrrd"
    volume.write_bytes((inputs / "ramp.nrrd").read_bytes())
    manifest = writeManifest(tmp_path / "manifest.csv", [f"a,ruled,{volume},{inputs / 'curve.csv'},4,",
                                                         f"b,ruled,{volume},{inputs / 'curve.csv'},4,"])
    before = digest(volume)
    assert batch(manifest, out, "--overwrite") == 1
    rows = {row["case"]: row for row in readSummary(out)}
    assert rows["a"]["status"] == "failed" and f"holds the input {volume}" in rows["a"]["error"]
    assert rows["b"]["status"] == "ok"
    assert digest(volume) == before and os.listdir(out / "a") == ["flattened.nrrd"]


# --- Non-finite voxels, slabs too large for memory -------------------------------------------------------------

@pytest.fixture(scope="module")
def non_finite_volume(inputs):
    array = rampArray().astype(np.float32) + 5.0  # the smallest finite value: 5
    array[5:9, 8:12, 5:10] = np.nan
    array[10, 10, 12:15] = np.inf
    array[3, 3, 3] = -np.inf
    return writeVolume(inputs / "non-finite.nrrd", array)


@pytest.mark.parametrize("kind", ["ruled", "freeform"])
def test_non_finite_voxels_are_named_and_pixels_off_the_surface_get_the_smallest_finite_value(
        kind, inputs, non_finite_volume, tmp_path, capfd):
    import warnings

    writeCsvCurve(tmp_path / "lower.csv", CURVE_LPS)
    writeCsvCurve(tmp_path / "upper.csv", CURVE_LPS + [0.0, 0.0, 4.0])
    out = tmp_path / "out"
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if kind == "ruled":  # a rotated ruling: pixels off the surface
            assert ruled(non_finite_volume, inputs / "curve.csv", out, "--rotation", 40, "--half-width", 12) == 0
        else:
            assert freeform(non_finite_volume, out) == 0
    assert [str(warning.message) for warning in caught] == []  # numpy's RuntimeWarnings among them
    assert "RuntimeWarning" not in capfd.readouterr().err
    notes = [warning for warning in report(out)["warnings"] if "non-finite voxels" in warning]
    assert len(notes) == 1 and "has 84 non-finite voxels (NaN or infinite) of 7,680" in notes[0]
    assert "smallest finite value, 5" in notes[0]
    image = flattened(out)
    inside = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mask.nrrd")))[0].astype(bool)
    assert (~inside).any() and np.all(image[~inside] == 5.0)


def test_a_slab_whose_samples_would_not_fit_in_memory_is_refused_before_it_is_sampled(inputs, tmp_path, capfd):
    import re

    from CurvedSectionsLib.Logic import MAX_SLAB_BYTES

    capfd.readouterr()
    exitCode = ruled(inputs / "ramp.nrrd", inputs / "curve.csv", tmp_path / "out", "--half-width", 400, "--step", 0.05,
                     "--slab-mode", "max", "--slab-thickness", 4, "--slab-samples", 255)
    captured = capfd.readouterr()
    assertOneLineError(exitCode, captured, "a slab of 255 samples across ")
    pixels = int(re.search(r"across ([\d,]+) pixels", captured.err).group(1).replace(",", ""))
    assert 16001 * 300 < pixels < 16001 * 400  # 16,001 rows 0.05 mm apart, a column every 0.05 mm of 18.5 mm
    needed = 2 * pixels * 255 * (4 + 1)  # float32 values and a mask byte a sample, kept then stacked
    most = MAX_SLAB_BYTES // (2 * pixels * 5)
    assert (f"would need {needed / 2 ** 30:,.1f} GB of memory, over the limit of 2 GB: take at most {most:,} "
            "samples") in captured.err
    assert not (tmp_path / "out").exists()


def test_resume_computes_again_the_cases_whose_options_or_input_files_changed(inputs, tmp_path, capfd):
    for name in ("a", "b", "c"):
        writeCsvCurve(tmp_path / f"{name}.csv", CURVE_LPS)
    rows = [f"{name},ruled,{inputs / 'ramp.nrrd'},{name}.csv,4,nearest" for name in ("a", "b", "c")]
    manifest = writeManifest(tmp_path / "manifest.csv", rows)
    out = tmp_path / "out"
    assert batch(manifest, out) == 0
    first = {name: report(out / name) for name in ("a", "b", "c")}
    writeManifest(manifest, [rows[0], rows[1].replace(",4,", ",3,"), rows[2]])  # b: another half-width
    writeCsvCurve(tmp_path / "c.csv", CURVE_LPS + [0.0, 1.0, 0.0])  # c: another curve
    capfd.readouterr()
    assert batch(manifest, out, "--resume") == 0
    errors = capfd.readouterr().err
    assert "case b: changed since it was computed (half-width); computing it again" in errors
    assert "case c: changed since it was computed (c.csv); computing it again" in errors
    statuses = {row["case"]: row["status"] for row in readSummary(out)}
    assert statuses == {"a": "skipped", "b": "ok", "c": "ok"}
    assert report(out / "a") == first["a"]
    assert report(out / "b")["parameters"]["halfWidthMm"] == 3.0
    assert report(out / "c")["computedFrom"]["files"] != first["c"]["computedFrom"]["files"]
    assert [name for name in os.listdir(out) if name.startswith(".")] == []
    assert batch(manifest, out, "--resume") == 0  # now every case is as computed
    assert {row["status"] for row in readSummary(out)} == {"skipped"}


# --- DICOM series: several in a folder, missing slices ------------------------------------------------------

def rampDicom(folder, seriesUid):
    from test_InputFormats import writeDicomSeries

    writeDicomSeries(folder, rampArray().astype(np.int16), np.diag([-1.0, -1.0, 1.0, 1.0]), seriesUid)


def test_a_dicom_folder_of_two_series_names_the_one_it_did_not_read(inputs, reference_section, tmp_path):
    from test_InputFormats import SERIES_UID, writeDicomSeries

    rampDicom(tmp_path / "dicom", SERIES_UID)
    writeDicomSeries(tmp_path / "dicom", np.zeros((3, 4, 4), np.int16), np.eye(4), SERIES_UID + "9")
    assert ruled(tmp_path / "dicom", inputs / "curve.csv", tmp_path / "out") == 0
    written = report(tmp_path / "out")
    assert written["inputs"]["dicomSeriesInstanceUid"] == SERIES_UID
    assert any(f"holds 2 series; reading the largest, {SERIES_UID} (16 files), not {SERIES_UID}9 (3 files)" in warning
               for warning in written["warnings"]), written["warnings"]
    expected, inside = reference_section
    np.testing.assert_array_equal(flattened(tmp_path / "out")[inside], expected[inside])


def test_a_dicom_series_with_missing_slices_is_refused_naming_the_gap(inputs, tmp_path, capfd):
    from test_InputFormats import SERIES_UID

    rampDicom(tmp_path / "dicom", SERIES_UID)
    files = sorted(os.listdir(tmp_path / "dicom"))
    for name in files[6:8]:  # slices 7 and 8 of 16
        os.remove(tmp_path / "dicom" / name)
    capfd.readouterr()
    assertOneLineError(ruled(tmp_path / "dicom", inputs / "curve.csv", tmp_path / "out"), capfd.readouterr(),
                       f"is not equally spaced: slices 6 and 7 ({files[5]}, {files[8]}) are 3 mm apart, the others "
                       "1 mm; about 2 slices are missing; its geometry would be wrong")
    assert not (tmp_path / "out").exists()


# --- Messages that help: degenerate geometry, huge coordinates --------------------------------------------------

def nrrdHeader(spaceDirections, origin="(0,0,0)"):
    return (f"NRRD0004\ntype: float\ndimension: 3\nspace: left-posterior-superior\nsizes: 24 20 16\n"
            f"space directions: {spaceDirections}\nkinds: domain domain domain\nendian: little\nencoding: raw\n"
            f"space origin: {origin}\n\n").encode() + bytes(24 * 20 * 16 * 4)


@pytest.mark.parametrize("header, message", [
    (nrrdHeader("(1,0,0) (1,0,0) (0,0,1)"),
     "has a degenerate direction matrix (1 1 0; 0 0 0; 0 0 1): its axes are not independent"),
    (nrrdHeader("(1,0,0) (0,1,0) (0,0,1)", "(1e308,1e308,0)"),
     "lies beyond 1,000,000 mm from the origin (origin 1e+308, 1e+308, 0 mm, spacing 1 x 1 x 1 mm)"),
], ids=["collinear axes", "origin at 1e308"])
def test_a_volume_of_impossible_geometry_is_refused_with_a_message_that_says_why(header, message, inputs, tmp_path,
                                                                                 capfd):
    (tmp_path / "volume.nrrd").write_bytes(header)
    capfd.readouterr()
    assertOneLineError(ruled(tmp_path / "volume.nrrd", inputs / "curve.csv", tmp_path / "out"), capfd.readouterr(),
                       message)


@pytest.mark.parametrize("fileType", ["csv", "mrk.json"])
def test_curve_points_of_300_digit_coordinates_are_refused_in_a_short_line(fileType, inputs, tmp_path, capfd):
    points = [[1e300, 0.0, 0.0], [2e300, 1.0, 1.0]]
    path = tmp_path / f"far.{fileType}"
    writeCsvCurve(path, points) if fileType == "csv" else writeJsonCurve(path, points)
    capfd.readouterr()
    captured = (ruled(inputs / "ramp.nrrd", path, tmp_path / "out"), capfd.readouterr())
    assertOneLineError(*captured, "(1e+300, 0, 0) lies beyond 1,000,000 mm from the origin")
    assert len(captured[1].err) < 300


def test_a_curve_far_outside_the_volume_shows_both_extents_in_whole_millimetres(inputs, tmp_path, capfd):
    path = writeCsvCurve(tmp_path / "far.csv", [[1e5, 0.0, 0.0], [2e5, 1.0, 1.0]])
    capfd.readouterr()
    assertOneLineError(ruled(inputs / "ramp.nrrd", path, tmp_path / "out"), capfd.readouterr(),
                       "the curve spans [100000, 200000] x [0, 1] x [0, 1] mm, the volume [0, 24] x [0, 20] x [0, 16] "
                       "mm (LPS)")


def test_a_free_form_surface_twisted_by_no_orient_is_named_in_a_warning(inputs, tmp_path):
    writeCsvCurve(tmp_path / "lower.csv", CURVE_LPS)
    writeCsvCurve(tmp_path / "upper.csv", (CURVE_LPS + [0.0, 0.0, 4.0])[::-1])  # drawn the other way
    assert freeform(inputs / "ramp.nrrd", tmp_path / "twisted", "--no-orient") == 0
    twisted = report(tmp_path / "twisted")
    notes = [warning for warning in twisted["warnings"] if "the surface is twisted" in warning]
    assert len(notes) == 1 and notes[0].startswith("curve upper runs the other way from the curve before")
    angular = twisted["distortion"]["angularDistortion"]["overall"]["max"]
    assert f"angular distortion up to {angular:.3g}" in notes[0]
    assert freeform(inputs / "ramp.nrrd", tmp_path / "oriented") == 0  # the same curves, oriented: no twist
    oriented = report(tmp_path / "oriented")
    assert [curve["reversed"] for curve in oriented["curves"]] == [False, True]
    assert not any("twisted" in warning for warning in oriented["warnings"])
    assert oriented["distortion"]["angularDistortion"]["overall"]["max"] < angular


def test_a_manifest_of_thousands_of_rows_is_prepared_and_says_so_first(inputs, tmp_path, capsys):
    from CurvedSectionsLib.cli import Batch

    rows = [f"case{index},ruled,missing{index}.nrrd,{inputs / 'curve.csv'},{1 + index % 7},nearest"
            for index in range(3000)]
    manifest = writeManifest(tmp_path / "manifest.csv", rows)
    cases = Batch.readManifest(str(manifest))
    Batch.prepareCases(cases, str(manifest))
    assert [case.arguments["half_width"] for case in cases[:8]] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 1.0]
    assert all(case.problem == f"volume file not found: {tmp_path / f'missing{index}.nrrd'}"
               for index, case in enumerate(cases))
    capsys.readouterr()
    assert main(["batch", "--manifest", str(manifest), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 1
    assert capsys.readouterr().out.splitlines()[0] == f"3000 cases in {manifest}; checking their inputs"
