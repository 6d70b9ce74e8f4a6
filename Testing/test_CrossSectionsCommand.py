"""`curved-sections cross-sections`, `ruled --rotations N` and the batch's cross-sections type: files in, files out
(LPS), the output contract (nothing overwritten, nothing left on failure)."""

import csv
import json
import os

import numpy as np
import pytest
import SimpleITK as sitk
import vtk

from CurvedSectionsLib.cli import Batch
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main
from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.files.CrossSectionOutputs import CSV_COLUMNS, crossSectionFileNames
from CurvedSectionsLib.files.Outputs import sectionFileNames
from CurvedSectionsLib.geometry.Lumen import LUMEN_COLUMNS
from CurvedSectionsLib.Logic import RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene

RADIUS_MM = 5.0
DIRECTION = np.array([2.0, -1.0, 2.0]) / 3.0
START_RAS = np.array([-20.0, 10.0, -20.0])
LENGTH_MM = 41.0


@pytest.fixture(scope="module")
def tube_files(tmp_path_factory):
    """An oblique tube (CT-like, 300 inside, a one-voxel ramp at 5 mm) of 0.5 mm voxels, its label map (label 3) and
    its centreline as markups JSON (LPS)."""
    folder = tmp_path_factory.mktemp("tube")
    voxelMm = 0.5
    end = START_RAS + LENGTH_MM * DIRECTION
    low = np.minimum(START_RAS, end) - 8
    shape = (np.ceil((np.maximum(START_RAS, end) + 8 - low) / voxelMm).astype(int) + 1)[::-1]
    k, j, i = np.indices(shape)
    points = np.stack((i, j, k), axis=-1) * voxelMm + low
    along = (points - START_RAS) @ DIRECTION
    distance = np.linalg.norm(points - START_RAS - along[..., None] * DIRECTION, axis=-1)
    ijkToRas = np.diag([voxelMm, voxelMm, voxelMm, 1.0])
    ijkToRas[:3, 3] = low
    FileIO.writeImage(str(folder / "tube.nii.gz"),
                      (300 * np.clip(0.5 + (RADIUS_MM - distance) / voxelMm, 0, 1)).astype(np.int16), ijkToRas)
    FileIO.writeImage(str(folder / "lumen.nii.gz"), ((distance <= RADIUS_MM) * 3).astype(np.uint8), ijkToRas)
    scene = createScene()
    curve = addCurve(scene, START_RAS + np.outer([0.0, LENGTH_MM], DIRECTION), "centreline")
    FileIO.writeCurve(str(folder / "centreline.mrk.json"), curve, "LPS")
    return folder


def runCli(*arguments):
    return main([str(argument) for argument in arguments])


def readCsv(path):
    with open(path, encoding="utf-8", newline="") as file:
        return list(csv.DictReader(file))


def test_cross_sections_command_writes_the_stack_table_profile_mapping_and_report(tube_files, tmp_path, capsys):
    out = tmp_path / "out"
    assert runCli("cross-sections", "--volume", tube_files / "tube.nii.gz",
                  "--curve", tube_files / "centreline.mrk.json",
                  "--size", 20, "--step", 0.5, "--spacing", 2, "--lumen-threshold", 150, "--out", out) == 0
    assert sorted(os.listdir(out)) == sorted(crossSectionFileNames(True))
    assert "cross-sections: 21 planes of 41 x 41 pixels" in capsys.readouterr().out
    stack = sitk.ReadImage(str(out / "cross-sections.nrrd"))
    assert stack.GetSize() == (41, 41, 21)
    np.testing.assert_allclose(stack.GetSpacing(), [0.5, 0.5, 2.0])
    rows = readCsv(out / "cross-sections.csv")
    assert tuple(rows[0]) == CSV_COLUMNS + LUMEN_COLUMNS and len(rows) == 21
    np.testing.assert_allclose([float(row["arcLengthMm"]) for row in rows], np.arange(21) * 2.0)
    # Centres and tangents in LPS: the RAS line with x and y negated.
    centres = np.array([[float(row[f"center{axis}"]) for axis in "LPS"] for row in rows])
    np.testing.assert_allclose(centres, (START_RAS + np.outer(np.arange(21) * 2.0, DIRECTION)) * [-1, -1, 1], atol=1e-4)
    tangents = np.array([[float(row[f"tangent{axis}"]) for axis in "LPS"] for row in rows])
    np.testing.assert_allclose(tangents, np.tile(DIRECTION * [-1, -1, 1], (21, 1)), atol=1e-4)
    areas = np.array([float(row["lumenAreaMm2"]) for row in rows])
    np.testing.assert_allclose(areas, np.pi * RADIUS_MM ** 2, rtol=0.01)
    for row in rows:
        assert float(row["minDiameterMm"]) <= float(row["equivalentDiameterMm"]) <= float(row["maxDiameterMm"])
    # The mapping holds every voxel's LPS point: the centre pixel of each plane is the curve's point.
    mapping = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mapping.nrrd")))
    assert mapping.shape == (21, 41, 41, 3)
    np.testing.assert_allclose(mapping[:, 20, 20], centres, atol=1e-4)
    report = json.loads((out / "report.json").read_text())
    assert report["sectionType"] == "cross-sections" and report["imageSize"] == [41, 41, 21]
    assert report["lumen"]["minAreaMm2"] == pytest.approx(areas.min())
    assert report["lumen"]["minAreaArcLengthMm"] == pytest.approx(2.0 * int(np.argmin(areas)))
    assert report["options"]["lumen-threshold"] == 150 and report["coordinateSystem"] == "LPS"
    assert len(report["ruling_LPS"]) == 3 and len(report["firstAxisAtStart_LPS"]) == 3
    picture = vtk.vtkPNGReader()
    picture.SetFileName(str(out / "lumen-profile.png"))
    picture.Update()
    assert picture.GetOutput().GetDimensions()[:2] == (1000, 600)
    # Not white only: the chart has lines and text.
    pixels = np.array(picture.GetOutput().GetPointData().GetScalars())
    assert (pixels[:, :3] < 128).any(axis=1).mean() > 0.005


def test_a_segmentation_label_gives_the_lumen_and_without_one_there_is_no_profile(tube_files, tmp_path):
    out = tmp_path / "labels"
    assert runCli("cross-sections", "--volume", tube_files / "tube.nii.gz",
                  "--curve", tube_files / "centreline.mrk.json",
                  "--size", 20, "--step", 0.5, "--spacing", 4, "--segmentation", f"{tube_files / 'lumen.nii.gz'}:3",
                  "--out", out) == 0
    areas = np.array([float(row["lumenAreaMm2"]) for row in readCsv(out / "cross-sections.csv")])
    assert np.median(areas) == pytest.approx(np.pi * RADIUS_MM ** 2, rel=0.01)
    report = json.loads((out / "report.json").read_text())
    assert report["lumen"]["source"] == {"segmentation": "lumen", "label": 3}
    plain = tmp_path / "plain"
    assert runCli("cross-sections", "--volume", tube_files / "tube.nii.gz",
                  "--curve", tube_files / "centreline.mrk.json",
                  "--out", plain) == 0
    assert sorted(os.listdir(plain)) == sorted(crossSectionFileNames(False))
    assert tuple(readCsv(plain / "cross-sections.csv")[0]) == CSV_COLUMNS
    stack = sitk.ReadImage(str(plain / "cross-sections.nrrd"))  # defaults: 60 mm planes, the step between them
    assert stack.GetSize()[:2] == (61, 61) and stack.GetSpacing() == (1.0, 1.0, 1.0)


def test_outputs_are_never_overwritten_and_a_failed_run_leaves_nothing(tube_files, tmp_path, capsys):
    out = tmp_path / "out"
    common = ("cross-sections", "--volume", tube_files / "tube.nii.gz", "--curve", tube_files / "centreline.mrk.json",
              "--size", 10, "--out", out)
    assert runCli(*common) == 0
    before = {name: (out / name).read_bytes() for name in os.listdir(out)}
    capsys.readouterr()
    assert runCli(*common, "--spacing", 3) == EXIT_BAD_INPUT
    assert "--overwrite" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in os.listdir(out)} == before
    assert runCli(*common, "--spacing", 3, "--overwrite") == 0
    assert sitk.ReadImage(str(out / "cross-sections.nrrd")).GetSpacing()[2] == 3.0
    for extra, message in ((("--segmentation", tube_files / "missing.nii.gz"), "not found"),
                           (("--segmentation", f"{tube_files / 'lumen.nii.gz'}:9"), "holds no voxel of label 9"),
                           (("--step", 0), "must be a number > 0"),
                           (("--segmentation", tube_files / "lumen.nii.gz", "--lumen-threshold", 100), "not both")):
        fresh = tmp_path / "fresh"
        assert runCli("cross-sections", "--volume", tube_files / "tube.nii.gz", "--curve",
                      tube_files / "centreline.mrk.json", "--out", fresh, *extra) == EXIT_BAD_INPUT
        error = capsys.readouterr().err
        assert message in error and len(error.strip().splitlines()) == 1
        assert not fresh.exists()


def test_ruled_rotations_writes_one_ruled_section_per_slice(tube_files, tmp_path):
    out = tmp_path / "ruled"
    assert runCli("ruled", "--volume", tube_files / "tube.nii.gz", "--curve", tube_files / "centreline.mrk.json",
                  "--half-width", 6, "--rotation", 20, "--rotations", 6, "--out", out) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["rotationSeries"]["rotationsDeg"] == pytest.approx([20, 50, 80, 110, 140, 170])
    series = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "rotations.nrrd")))
    assert series.shape[0] == 6
    # Each slice is the ruled section at its rotation: the tube (300 inside) along the curve, the same for all
    # rotations of a straight tube about its axis, and the first slice holds the flattened image itself.
    flattened = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "flattened.nrrd")))[0]
    rows, columns = flattened.shape
    top = int(round(-report["rotationSeries"]["firstRowOffsetMm"]))
    start = top + int(round(report["firstRowOffsetMm"]))
    np.testing.assert_array_equal(series[0, start:start + rows, :columns], flattened)
    centreRow = series[:, top, 2:columns - 2]
    assert np.all(centreRow > 290)


def test_ruled_rotations_mapping_gives_each_pixel_the_point_of_its_own_rotations_section(tube_files, tmp_path):
    """rotations-mapping.nrrd: slice k holds, in LPS, the 3D point of every pixel of rotation k, the point of the
    ruled section computed on its own at that rotation, NaN off it, on rotations.nrrd's grid. A bent curve, so that
    the rotations' sections start on different rows of the canvas."""
    scene = createScene()
    angles = np.linspace(0.0, np.pi / 2, 20)
    arc_RAS = np.stack((10 * np.cos(angles) - 5, 10 * np.sin(angles) - 5, 3 * angles), axis=1)
    FileIO.writeCurve(str(tmp_path / "arc.mrk.json"), addCurve(scene, arc_RAS, "arc"), "LPS")
    out = tmp_path / "ruled"
    assert runCli("ruled", "--volume", tube_files / "tube.nii.gz", "--curve", tmp_path / "arc.mrk.json",
                  "--half-width", 6, "--rotation", 30, "--rotations", 4, "--out", out) == 0
    assert sorted(os.listdir(out)) == sorted(sectionFileNames("ruled", rotations=True))
    report = json.loads((out / "report.json").read_text())
    assert report["rotationSeries"]["mappingFile"] == "rotations-mapping.nrrd"
    assert report["rotationSeries"]["rotationsDeg"] == pytest.approx([30, 75, 120, 165])
    assert report["computedFrom"]["options"]["rotations"] == 4
    series, mapping = sitk.ReadImage(str(out / "rotations.nrrd")), sitk.ReadImage(str(out / "rotations-mapping.nrrd"))
    assert mapping.GetNumberOfComponentsPerPixel() == 3 and mapping.GetSize() == series.GetSize()
    for geometry in ("GetOrigin", "GetSpacing", "GetDirection"):
        assert getattr(mapping, geometry)() == getattr(series, geometry)()
    mapping_LPS = sitk.GetArrayFromImage(mapping)  # (rotations, rows, columns, 3)
    volume = FileIO.readVolume(scene, str(tube_files / "tube.nii.gz"))
    curve = FileIO.readCurve(scene, str(tmp_path / "arc.mrk.json"))
    logic = CrossSectionLogic(scene)
    firstRows, offPixels = set(), 0
    for index, rotationDeg in enumerate(report["rotationSeries"]["rotationsDeg"]):
        section = logic.computeRuledSection(volume, curve, RuledSectionParameters(halfWidthMm=6,
                                                                                    rotationDeg=rotationDeg))
        rows, columns = section.image.shape
        # where the section's pixel (0, 0) is in the file: its point of the flattened frame, in LPS, to a file index
        corner_RAS = section.imageIjkToRas @ [0.0, 0.0, 0.0, 1.0]
        column, row, _ = mapping.TransformPhysicalPointToContinuousIndex((-corner_RAS[0], -corner_RAS[1], 0.0))
        column, row = int(round(column)), int(round(row))
        assert (column, row) == pytest.approx(mapping.TransformPhysicalPointToContinuousIndex(
            (-corner_RAS[0], -corner_RAS[1], 0.0))[:2], abs=1e-6)
        firstRows.add(row)
        block = mapping_LPS[index, row:row + rows, column:column + columns]
        assert block.shape == (rows, columns, 3)
        own_LPS = section.mapping_RAS * [-1.0, -1.0, 1.0]  # NaN off its surface
        assert np.isfinite(own_LPS).all(axis=-1).mean() > 0.5
        np.testing.assert_allclose(block, own_LPS, atol=1e-3, equal_nan=True)
        off = np.ones(mapping_LPS.shape[1:3], bool)
        off[row:row + rows, column:column + columns] = False
        assert np.isnan(mapping_LPS[index][off]).all()  # the fill of mapping.nrrd off the surface
        offPixels += int(off.sum())
    assert len(firstRows) > 1 and offPixels > 0  # the sections start on different rows: some pixels are off them


def test_ruled_rotations_files_are_never_overwritten_silently_and_go_with_overwrite(tube_files, tmp_path, capsys):
    common = ("ruled", "--volume", tube_files / "tube.nii.gz", "--curve", tube_files / "centreline.mrk.json",
              "--half-width", 4, "--step", 2)
    out = tmp_path / "ruled"
    out.mkdir()
    (out / "rotations-mapping.nrrd").write_bytes(b"a former run's")
    assert runCli(*common, "--rotations", 2, "--out", out) == EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert "rotations-mapping.nrrd" in error and "--overwrite" in error and len(error.strip().splitlines()) == 1
    assert os.listdir(out) == ["rotations-mapping.nrrd"]
    assert (out / "rotations-mapping.nrrd").read_bytes() == b"a former run's"
    assert runCli(*common, "--rotations", 2, "--out", out, "--overwrite") == 0
    assert sitk.ReadImage(str(out / "rotations-mapping.nrrd")).GetSize()[2] == 2
    # Without --rotations, --overwrite leaves the folder with this run's files only: the series and its mapping go.
    assert runCli(*common, "--out", out, "--overwrite") == 0
    assert sorted(os.listdir(out)) == sorted(sectionFileNames("ruled"))
    # A failure leaves nothing behind.
    fresh = tmp_path / "fresh"
    assert runCli(*common, "--rotations", 0, "--out", fresh) == EXIT_BAD_INPUT
    assert "number of rotations" in capsys.readouterr().err
    assert not fresh.exists()


def test_batch_cross_sections_cases_report_the_smallest_and_largest_area(tube_files, tmp_path):
    manifest = tmp_path / "cases.csv"
    volume, curve, labels = tube_files / "tube.nii.gz", tube_files / "centreline.mrk.json", tube_files / "lumen.nii.gz"
    manifest.write_text("case,type,volume,curves,size,step,spacing,lumen-threshold,segmentation,rotations,half-width\n"
                        f"t1,cross-sections,{volume},{curve},20,0.5,2,150,,,\n"
                        f"t2,cross-sections,{volume},{curve},20,0.5,5,,{labels}:3,,\n"
                        f"r1,ruled,{volume},{curve},,,,,,3,6\n"
                        f"bad,cross-sections,{volume},{curve},20,0.5,2,,{tmp_path / 'none.nii.gz'},,\n")
    out = tmp_path / "results"
    assert runCli("batch", "--manifest", manifest, "--out", out, "--jobs", 1, "--quiet") == 1
    summary = {row["case"]: row for row in Batch.readSummary(str(out))}
    assert summary["bad"]["status"] == "failed" and "segmentation file not found" in summary["bad"]["error"]
    for case in ("t1", "t2"):
        row = summary[case]
        assert row["status"] == "ok"
        areas = np.array([float(line["lumenAreaMm2"]) for line in readCsv(out / case / "cross-sections.csv")])
        arcLengths = np.array([float(line["arcLengthMm"]) for line in readCsv(out / case / "cross-sections.csv")])
        assert float(row["minAreaMm2"]) == pytest.approx(areas.min(), abs=1e-3)
        assert float(row["maxAreaMm2"]) == pytest.approx(areas.max(), abs=1e-3)
        assert float(row["minAreaArcLengthMm"]) == pytest.approx(arcLengths[np.argmin(areas)])
        assert float(row["maxAreaArcLengthMm"]) == pytest.approx(arcLengths[np.argmax(areas)])
    assert summary["r1"]["status"] == "ok" and summary["r1"]["minAreaMm2"] == ""
    assert sitk.ReadImage(str(out / "r1" / "rotations.nrrd")).GetSize()[2] == 3
    mapping = sitk.ReadImage(str(out / "r1" / "rotations-mapping.nrrd"))
    assert mapping.GetSize()[2] == 3 and mapping.GetNumberOfComponentsPerPixel() == 3
    assert json.loads((out / "r1" / "report.json").read_text())["computedFrom"]["options"]["rotations"] == 3
    # --resume finds every case complete (rotations.nrrd, its mapping and the profile counted) and runs none again.
    assert runCli("batch", "--manifest", manifest, "--out", out, "--jobs", 1, "--quiet", "--resume") == 1
    assert {row["case"]: row["status"] for row in Batch.readSummary(str(out))} == {
        "t1": "skipped", "t2": "skipped", "r1": "skipped", "bad": "failed"}
    # A case folder without the series' mapping is not complete: --resume (with --overwrite) computes it again.
    os.remove(out / "r1" / "rotations-mapping.nrrd")
    assert runCli("batch", "--manifest", manifest, "--out", out, "--jobs", 1, "--quiet", "--resume") == 1
    assert {row["case"]: row["status"] for row in Batch.readSummary(str(out))}["r1"] == "failed"
    assert runCli("batch", "--manifest", manifest, "--out", out, "--jobs", 1, "--quiet", "--resume", "--overwrite") == 1
    assert {row["case"]: row["status"] for row in Batch.readSummary(str(out))} == {
        "t1": "skipped", "t2": "skipped", "r1": "ok", "bad": "failed"}
    assert (out / "r1" / "rotations-mapping.nrrd").exists()


def test_the_logic_gives_the_command_lines_numbers(tube_files):
    """The library call and the command agree (the command adds only files)."""
    scene = createScene()
    volume = FileIO.readVolume(scene, str(tube_files / "tube.nii.gz"))
    curve = FileIO.readCurve(scene, str(tube_files / "centreline.mrk.json"))
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, CrossSectionParameters(
        sizeMm=20, stepMm=0.5, spacingMm=2.0, lumenThresholdHu=150))
    np.testing.assert_allclose(result.lumen.areaMm2, np.pi * RADIUS_MM ** 2, rtol=0.01)
    ruled = CrossSectionLogic(scene).computeRotationSeries(volume, curve, RuledSectionParameters(halfWidthMm=6), 2)
    np.testing.assert_allclose(ruled.rotationsDeg, [0, 90])


def test_a_config_file_gives_the_options_with_paths_relative_to_it(tube_files, tmp_path):
    config = tube_files / "cross-sections.json"
    config.write_text(json.dumps({"volume": "tube.nii.gz", "curve": "centreline.mrk.json",
                                  "segmentation": "lumen.nii.gz:3", "size": 16, "step": 0.5, "spacing": 10}))
    out = tmp_path / "configured"
    assert runCli("cross-sections", "--config", config, "--spacing", 20, "--out", out) == 0  # the command line wins
    report = json.loads((out / "report.json").read_text())
    assert report["options"]["spacing"] == 20 and report["options"]["size"] == 16
    assert report["inputs"]["segmentation"] == str(tube_files / "lumen.nii.gz")
    assert report["imageSize"] == [33, 33, 3] and report["lumen"]["source"]["label"] == 3
    config.write_text(json.dumps({"volume": "tube.nii.gz", "curve": "centreline.mrk.json", "half-width": 3}))
    assert runCli("cross-sections", "--config", config, "--out", tmp_path / "refused") == EXIT_BAD_INPUT
