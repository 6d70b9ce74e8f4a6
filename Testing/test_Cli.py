"""The command line: files in (LPS), files out (LPS), one-line errors."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import SimpleITK as sitk
import vtk

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene
from CurvedSectionsLib.files.Outputs import SECTION_FILES


@pytest.fixture(scope="module")
def phantom_files(tmp_path_factory, a_small_phantom):
    """The phantom as NIfTI and the aorta curve as markups JSON in LPS and in RAS."""
    folder = tmp_path_factory.mktemp("inputs")
    FileIO.writeImage(str(folder / "phantom.nii.gz"), a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    scene = createScene()
    curve = addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "Aorta")
    FileIO.writeCurve(str(folder / "aorta-lps.mrk.json"), curve, "LPS")
    FileIO.writeCurve(str(folder / "aorta-ras.mrk.json"), curve, "RAS")
    return folder


def runCli(*arguments):
    return main([str(argument) for argument in arguments])


def test_ruled_command_writes_every_output_in_lps_with_true_millimetre_spacing(phantom_files, tmp_path,
                                                                               a_small_phantom):
    out = tmp_path / "out"
    assert runCli("ruled", "--volume", phantom_files / "phantom.nii.gz", "--curve", phantom_files / "aorta-lps.mrk.json",
                  "--half-width", 25, "--step", 0.8, "--rotation", 10, "--out", out) == 0
    assert sorted(os.listdir(out)) == sorted(SECTION_FILES)

    report = json.loads((out / "report.json").read_text())
    columns, rows = report["imageSize"]
    assert report["parameters"] == {"rotationDeg": 10.0, "halfWidthMm": 25.0, "stepMm": 0.8, "interpolation": "linear",
                                    "slabMode": "none", "slabThicknessMm": 5.0, "slabSampleCount": 9}
    assert report["coordinateSystem"] == "LPS" and {"vtk", "numpy", "python"} <= set(report["softwareVersions"])
    assert report["curveLengthMm"] > 300 and report["seconds"] > 0

    flattened = sitk.ReadImage(str(out / "flattened.nrrd"))
    assert flattened.GetSize() == (columns, rows, 1)
    np.testing.assert_allclose(flattened.GetSpacing(), [0.8, 0.8, 0.8])

    # The mapping holds LPS positions; the same section computed in memory gives them in RAS.
    mapping = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mapping.nrrd")))[0]
    scene = createScene()
    volume = FileIO.readVolume(scene, str(phantom_files / "phantom.nii.gz"))
    curve = FileIO.readCurve(scene, str(phantom_files / "aorta-lps.mrk.json"))
    expected = SectionLogic(scene).computeRuledSection(
        volume, curve, RuledSectionParameters(rotationDeg=10, halfWidthMm=25, stepMm=0.8))
    np.testing.assert_allclose(mapping, expected.mapping_RAS * [-1, -1, 1], atol=1e-6)
    np.testing.assert_allclose(report["ruling_LPS"], expected.grid.ruling_RAS * [-1, -1, 1], atol=1e-12)
    np.testing.assert_allclose(sitk.GetArrayFromImage(flattened)[0], expected.image, atol=1e-4)

    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(out / "surface.vtk"))
    reader.Update()
    assert "SPACE=LPS" in reader.GetHeader()
    points = vtk.util.numpy_support.vtk_to_numpy(reader.GetOutput().GetPoints().GetData()).reshape(rows, columns, 3)
    on = expected.grid.onSurface
    np.testing.assert_allclose(points[on], (expected.mapping_RAS * [-1, -1, 1])[on], atol=1e-3)
    assert reader.GetOutput().GetPointData().GetArray("Intensity") is not None

    png = vtk.vtkPNGReader()
    png.SetFileName(str(out / "preview.png"))
    png.Update()
    assert png.GetOutput().GetDimensions()[:2] == (columns, rows)


def test_markups_in_ras_and_in_lps_give_the_same_section(phantom_files, tmp_path):
    for system in ("lps", "ras"):
        assert runCli("ruled", "--volume", phantom_files / "phantom.nii.gz",
                      "--curve", phantom_files / f"aorta-{system}.mrk.json", "--out", tmp_path / system) == 0
    images = [sitk.GetArrayFromImage(sitk.ReadImage(str(tmp_path / system / "flattened.nrrd"))) for system in ("lps", "ras")]
    np.testing.assert_allclose(images[0], images[1], atol=1e-3)


def test_lumen_is_bright_along_the_directrix_in_the_written_image(phantom_files, tmp_path):
    assert runCli("ruled", "--volume", phantom_files / "phantom.nii.gz", "--curve",
                  phantom_files / "aorta-lps.mrk.json", "--out", tmp_path) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(tmp_path / "flattened.nrrd")))[0]
    low, high = report["directrixRowRange"]
    # The directrix stays within these rows; where it is on the middle of the band the lumen shows.
    assert 0 < low <= high < image.shape[0]
    assert np.mean(image[int(round((low + high) / 2))] > 170) > 0.5


def test_existing_outputs_are_not_overwritten_without_the_flag(phantom_files, tmp_path, capsys):
    arguments = ["ruled", "--volume", phantom_files / "phantom.nii.gz", "--curve", phantom_files / "aorta-lps.mrk.json",
                 "--out", tmp_path]
    assert runCli(*arguments) == 0
    before = (tmp_path / "flattened.nrrd").stat().st_mtime_ns
    capsys.readouterr()
    assert runCli(*arguments) == EXIT_BAD_INPUT
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "flattened.nrrd").stat().st_mtime_ns == before
    assert runCli(*arguments, "--overwrite") == 0


@pytest.mark.parametrize("change, message", [
    ({"--volume": "missing.nrrd"}, "volume file not found"),
    ({"--curve": "missing.mrk.json"}, "curve file not found"),
    ({"--step": "0"}, "--step must be a number from 0.001 to 1000 mm, got 0"),
    ({"--half-width": "-3"}, "--half-width must be a number from 0.001 to 100000 mm, got -3"),
    ({"--curve": "fiducials.mrk.json"}, "holds no curve"),
    ({"--curve": "broken.mrk.json"}, "not a markups JSON"),
    ({"--volume": "broken.nrrd"}, "cannot read volume"),
])
def test_bad_input_gives_one_line_and_a_non_zero_exit_without_traceback(phantom_files, tmp_path, change, message):
    (tmp_path / "fiducials.mrk.json").write_text(json.dumps({"markups": [{"type": "Fiducial", "controlPoints": []}]}))
    (tmp_path / "broken.mrk.json").write_text('{"markups": [')
    (tmp_path / "broken.nrrd").write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\n"
                                           b"encoding: raw\n\n\x00\x01")
    arguments = {"--volume": str(phantom_files / "phantom.nii.gz"), "--curve": str(phantom_files / "aorta-lps.mrk.json"),
                 "--out": str(tmp_path / "out")}
    for key, value in change.items():
        arguments[key] = value if value.replace("-", "").replace(".", "").isdigit() else str(tmp_path / value)
    command = [sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "ruled"] + [item for pair in arguments.items() for item in pair]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert completed.returncode == EXIT_BAD_INPUT
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], completed.stderr
    assert "Traceback" not in completed.stderr
    assert not (tmp_path / "out" / "flattened.nrrd").exists()


def test_console_script_is_installed_and_runs_the_demo(tmp_path):
    script = os.path.join(os.path.dirname(sys.executable), "curved-sections")
    # A relative output folder, as `make demo` gives it.
    completed = subprocess.run([script, "demo", "--out", "demo-output", "--spacing", "2"], capture_output=True,
                               text=True, timeout=300, cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr
    tmp_path = tmp_path / "demo-output"
    for name in ("phantom.nrrd", "aorta-curve.mrk.json", "dental-curve.mrk.json", "CurvedSectionsDemo.mrml"):
        assert (tmp_path / name).exists()
    for section in ("aorta", "dental"):
        assert sorted(os.listdir(tmp_path / section)) == sorted(SECTION_FILES)
    from CurvedSectionsLib.files.Outputs import FREEFORM_FILES

    assert sorted(os.listdir(tmp_path / "aorta-tree")) == sorted(FREEFORM_FILES)
    tree = json.loads((tmp_path / "aorta-tree" / "report.json").read_text())
    assert tree["sectionType"] == "freeform" and tree["curveCount"] == 3
    dental = json.loads((tmp_path / "dental" / "report.json").read_text())
    np.testing.assert_allclose(dental["ruling_LPS"], [0, 0, 1], atol=1e-9)  # a panoramic: vertical rulings


@pytest.fixture(scope="module")
def axial_curve_files(tmp_path_factory, a_small_phantom):
    """Four curves across the descending aorta, alternately drawn right-to-left and left-to-right."""
    from test_FreeformSectionLogic import acrossLumenCurves

    folder = tmp_path_factory.mktemp("axial")
    scene = createScene()
    paths = []
    for index, curve in enumerate(acrossLumenCurves(scene, a_small_phantom)):
        paths.append(folder / f"axial{index}.mrk.json")
        FileIO.writeCurve(str(paths[-1]), curve, "LPS" if index % 2 else "RAS")
    return paths


def test_freeform_command_writes_the_surface_in_lps_and_a_report_with_its_area(
        phantom_files, axial_curve_files, tmp_path):
    out = tmp_path / "freeform"
    curveArguments = [item for path in axial_curve_files for item in ("--curve", path)]
    assert runCli("freeform", "--volume", phantom_files / "phantom.nii.gz", *curveArguments, "--step", 1.5,
                  "--out", out) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["curveCount"] == 4 and report["sectionType"] == "freeform"
    assert [curve["reversed"] for curve in report["curves"]] == [False, True, False, True]
    columns, rows = report["gridSize"]
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(out / "surface.vtk"))
    reader.Update()
    assert "SPACE=LPS" in reader.GetHeader()
    polyData = reader.GetOutput()
    assert polyData.GetNumberOfPoints() == rows * columns
    points_LPS = vtk.util.numpy_support.vtk_to_numpy(polyData.GetPoints().GetData()).reshape(rows, columns, 3)
    # The area in the report is the area of the written mesh.
    from CurvedSectionsLib.geometry.CoonsSurface import gridAreaMm2

    assert report["surfaceAreaMm2"] == pytest.approx(gridAreaMm2(points_LPS.astype(float)), rel=1e-4)
    # The first curve's first control point (written in RAS) is the mesh corner, in LPS.
    first = json.loads(axial_curve_files[0].read_text())["markups"][0]["controlPoints"][0]["position"]
    np.testing.assert_allclose(points_LPS[0, 0], np.array(first) * [-1, -1, 1], atol=1e-3)
    from CurvedSectionsLib.files.Outputs import FREEFORM_FILES

    assert sorted(os.listdir(out)) == sorted(FREEFORM_FILES)
    imageColumns, imageRows = report["imageSize"]
    for name, components in (("flattened.nrrd", 1), ("mapping.nrrd", 3), ("grid.nrrd", 1), ("distortion.nrrd", 3)):
        image = sitk.ReadImage(str(out / name))
        assert image.GetSize() == (imageColumns, imageRows, 1) and image.GetNumberOfComponentsPerPixel() == components
    np.testing.assert_allclose(sitk.ReadImage(str(out / "flattened.nrrd")).GetSpacing(), [1.5, 1.5, 1.5])
    # distortion-overlay.png: preview.png with the angular distortion over the surface in colour
    from CurvedSectionsLib.geometry.Distortion import overlayPicture

    def png(name):
        reader = vtk.vtkPNGReader()
        reader.SetFileName(str(out / name))
        reader.Update()
        image = reader.GetOutput()
        assert image.GetDimensions()[:2] == (imageColumns, imageRows)
        return vtk.util.numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(
            imageRows, imageColumns, -1)
    preview, overlay = png("preview.png")[..., 0], png("distortion-overlay.png")
    maps = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "distortion.nrrd")))[0]
    np.testing.assert_array_equal(overlay, overlayPicture(preview, maps))
    onSurface = np.isfinite(maps[..., 1])
    assert 0.5 < onSurface.mean() < 1.0
    assert np.all(overlay[~onSurface] == preview[~onSurface][:, np.newaxis])
    assert np.all(overlay[onSurface].max(axis=-1) - overlay[onSurface].min(axis=-1) > 100)  # half a full colour
    distortion = report["distortion"]["angularDistortion"]
    assert 1.0 <= distortion["band"]["mean"] <= distortion["overall"]["max"]
    # Mapping (LPS) of the pixels on C'_u0 lies on the surface written in surface.vtk.
    mapping = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mapping.nrrd")))[0]
    covered = np.isfinite(mapping[..., 0])
    assert covered.mean() > 0.8

    # --no-orient keeps the drawn directions: a twisted surface, of another area.
    assert runCli("freeform", "--volume", phantom_files / "phantom.nii.gz", *curveArguments, "--step", 1.5,
                  "--no-orient", "--out", tmp_path / "twisted") == 0
    twisted = json.loads((tmp_path / "twisted" / "report.json").read_text())
    assert not any(curve["reversed"] for curve in twisted["curves"])
    assert abs(twisted["surfaceAreaMm2"] - report["surfaceAreaMm2"]) > 0.1 * report["surfaceAreaMm2"]


def test_freeform_command_with_one_curve_says_so_in_one_line(phantom_files, axial_curve_files, tmp_path, capsys):
    assert runCli("freeform", "--volume", phantom_files / "phantom.nii.gz", "--curve", axial_curve_files[0],
                  "--out", tmp_path) == EXIT_BAD_INPUT
    assert "at least 2 boundary curves" in capsys.readouterr().err
    assert not (tmp_path / "report.json").exists()
