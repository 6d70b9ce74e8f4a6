"""The command line's research-pipeline inputs and outputs: DICOM folders, compressed volumes, CSV and
.fcsv curves, JSON config files, NIfTI outputs and Slicer scene bundles, end to end on phantom files."""

import ast
import gzip
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from CurvedSectionsLib.files import FileIO, Inputs
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, main
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene, ijkToRasMatrix, scalarVolumeArray
from CurvedSectionsLib.files.Outputs import sectionFileNames
from CurvedSectionsLib.files.SceneBundle import EXTRA_PARAMETERS, readSceneBundle

RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])
PARAMETERS_SOURCE = Path(__file__).resolve().parents[1] / "CurvedSections" / "CurvedSectionsGui" / "Parameters.py"
STEP = 2.0
HALF_WIDTH = 20.0
SERIES_UID = "1.2.826.0.1.3680043.2.1125.7.1"


def writeFcsv(path, points, coordinateSystem="LPS"):
    """Slicer's fiducial CSV; coordinateSystem None writes the legacy header-less form (RAS)."""
    lines = ["# Markups fiducial file version = 4.11"]
    if coordinateSystem:
        lines.append(f"# CoordinateSystem = {coordinateSystem}")
    lines.append("# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID")
    lines += [f"vtkMRMLMarkupsFiducialNode_{index},{x},{y},{z},0,0,0,1,1,1,0,F-{index},," for index, (x, y, z)
              in enumerate(points)]
    Path(path).write_text("\n".join(lines) + "\n")


def writeDicomSeries(folder, array_KJI, ijkToRas, seriesUid):
    """One DICOM file a slice, with the position, orientation and spacing tags ITK's series reader uses."""
    os.makedirs(folder, exist_ok=True)
    image = FileIO.itkImageFromArray(np.ascontiguousarray(array_KJI), ijkToRas)
    direction = image.GetDirection()
    writer = sitk.ImageFileWriter()
    writer.KeepOriginalImageUIDOn()
    for k in range(image.GetSize()[2]):
        slice_ = image[:, :, k]
        for tag, value in (("0008|0060", "CT"), ("0020|000d", seriesUid + ".0"), ("0020|000e", seriesUid),
                           ("0008|0018", f"{seriesUid}.{k + 1}"), ("0020|0013", str(k + 1)),
                           # the directions of the rows (along i) and of the columns (along j)
                           ("0020|0037", "\\".join(f"{direction[index]:.10f}" for index in (0, 3, 6, 1, 4, 7))),
                           ("0020|0032", "\\".join(f"{value:.6f}" for value in
                                                   image.TransformIndexToPhysicalPoint((0, 0, k)))),
                           ("0018|0050", str(image.GetSpacing()[2]))):
            slice_.SetMetaData(tag, value)
        writer.SetFileName(os.path.join(folder, f"{seriesUid.split('.')[-1]}-{k:03d}.dcm"))
        writer.Execute(slice_)


@pytest.fixture(scope="module")
def input_files(tmp_path_factory, a_small_phantom):
    """The phantom as NRRD (gzip encoding), .nrrd.gz and NIfTI; the aorta curve as markups, CSV and .fcsv;
    three curves across the descending aorta for free-form sections."""
    from test_FreeformSectionLogic import acrossLumenCurves

    folder = tmp_path_factory.mktemp("pipeline-inputs")
    phantom = a_small_phantom
    FileIO.writeImage(str(folder / "phantom.nrrd"), phantom.array_KJI, phantom.ijkToRas)
    FileIO.writeImage(str(folder / "phantom.nii.gz"), phantom.array_KJI, phantom.ijkToRas)
    with open(folder / "phantom.nrrd", "rb") as source, gzip.open(folder / "phantom.nrrd.gz", "wb") as target:
        shutil.copyfileobj(source, target)
    scene = createScene()
    FileIO.writeCurve(str(folder / "aorta.mrk.json"), addCurve(scene, phantom.aortaControlPoints_RAS, "aorta"), "LPS")
    points_LPS = phantom.aortaControlPoints_RAS * RAS_TO_LPS
    (folder / "aorta-lps.csv").write_text("x,y,z\n" + "\n".join(",".join(map(str, p)) for p in points_LPS) + "\n")
    (folder / "aorta-ras.txt").write_text("\n".join(" ".join(map(str, p)) for p in phantom.aortaControlPoints_RAS))
    writeFcsv(folder / "aorta-lps.fcsv", points_LPS, "LPS")
    writeFcsv(folder / "aorta-legacy.fcsv", phantom.aortaControlPoints_RAS, None)
    for index, curve in enumerate(acrossLumenCurves(scene, phantom, heights=(-100.0, -70.0, -40.0))):
        FileIO.writeCurve(str(folder / f"axial{index}.mrk.json"), curve, "RAS")
    return folder


def ruled(input_files, out, *extra, volume="phantom.nii.gz", curve="aorta.mrk.json"):
    return main(["ruled", "--volume", input_files / volume, "--curve", input_files / curve, "--step", STEP,
                 "--half-width", HALF_WIDTH, "--out", out, *extra])


def mrmlArray(volumeNode):
    from vtk.util import numpy_support

    imageData = volumeNode.GetImageData()
    components = imageData.GetNumberOfScalarComponents()
    return numpy_support.vtk_to_numpy(imageData.GetPointData().GetScalars()).reshape(
        tuple(reversed(imageData.GetDimensions())) + ((components,) if components > 1 else ()))


def readArray(path):
    return sitk.GetArrayFromImage(sitk.ReadImage(str(path)))


def test_csv_fcsv_and_markups_curves_through_the_same_points_give_the_same_section(input_files, tmp_path):
    assert ruled(input_files, tmp_path / "markups") == 0
    expected = json.loads((tmp_path / "markups" / "report.json").read_text())
    image = readArray(tmp_path / "markups" / "flattened.nrrd")
    for curve, extra in (("aorta-lps.csv", []), ("aorta-ras.txt", ["--curve-coordinates", "RAS"]),
                         ("aorta-lps.fcsv", []), ("aorta-legacy.fcsv", [])):
        out = tmp_path / curve
        assert ruled(input_files, out, *extra, curve=curve) == 0, curve
        report = json.loads((out / "report.json").read_text())
        assert report["curveLengthMm"] == pytest.approx(expected["curveLengthMm"], abs=1e-6), curve
        assert report["imageSize"] == expected["imageSize"]
        np.testing.assert_allclose(report["ruling_LPS"], expected["ruling_LPS"], atol=1e-9)
        np.testing.assert_allclose(readArray(out / "flattened.nrrd"), image, atol=1e-3)
    assert expected["curveLengthMm"] == pytest.approx(354.20, abs=0.01)  # the phantom aorta at 2 mm


def test_gzip_compressed_nrrd_and_nifti_volumes_are_read_with_the_same_voxels_and_geometry(
        input_files, a_small_phantom):
    for name in ("phantom.nrrd", "phantom.nrrd.gz", "phantom.nii.gz"):
        volume = Inputs.readVolume(createScene(), str(input_files / name))
        np.testing.assert_array_equal(scalarVolumeArray(volume), a_small_phantom.array_KJI)
        np.testing.assert_allclose(ijkToRasMatrix(volume), a_small_phantom.ijkToRas, atol=1e-6)
        assert volume.GetName() == "phantom"
    assert readArray(input_files / "phantom.nrrd").shape == (156, 96, 76)
    assert "encoding: gzip" in (input_files / "phantom.nrrd").read_bytes()[:400].decode(errors="replace")


def test_dicom_series_is_read_back_with_the_geometry_it_was_written_with(tmp_path):
    # An oblique, anisotropic grid: rotated 20 degrees about S and tilted 10 degrees about R.
    a, b = np.radians(20.0), np.radians(10.0)
    rotation = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ \
        np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = rotation @ np.diag([0.7, 0.8, 2.5])
    ijkToRas[:3, 3] = [12.0, -30.0, 45.5]
    array = np.random.default_rng(7).integers(-1000, 2000, size=(5, 12, 10)).astype(np.int16)
    writeDicomSeries(tmp_path / "dicom", array, ijkToRas, SERIES_UID)
    smaller = np.eye(4)
    smaller[:3, 3] = [0.0, 0.0, 300.0]
    writeDicomSeries(tmp_path / "dicom", array[:3, :4, :4], smaller, SERIES_UID + "9")

    scene = createScene()
    volume = Inputs.readVolume(scene, str(tmp_path / "dicom"))  # the larger of the two series
    assert volume.GetAttribute(Inputs.DICOM_SERIES_ATTRIBUTE) == SERIES_UID
    np.testing.assert_array_equal(scalarVolumeArray(volume), array)
    np.testing.assert_allclose(ijkToRasMatrix(volume), ijkToRas, atol=1e-4)
    other = Inputs.readVolume(scene, str(tmp_path / "dicom"), seriesUid=SERIES_UID + "9")
    np.testing.assert_array_equal(scalarVolumeArray(other), array[:3, :4, :4])
    np.testing.assert_allclose(ijkToRasMatrix(other), smaller, atol=1e-4)


def test_ruled_command_reads_a_dicom_folder_and_records_the_series_it_read(input_files, a_small_phantom, tmp_path):
    # Ten axial slices of the phantom (S 15 to 33 mm) that the aorta curve crosses.
    ijkToRas = a_small_phantom.ijkToRas.copy()
    ijkToRas[:3, 3] += ijkToRas[:3, 2] * 80
    writeDicomSeries(tmp_path / "dicom", a_small_phantom.array_KJI[80:90], ijkToRas, SERIES_UID)
    assert ruled(input_files, tmp_path / "out", volume=tmp_path / "dicom") == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["inputs"]["dicomSeriesInstanceUid"] == SERIES_UID
    assert report["curveLengthMm"] == pytest.approx(354.20, abs=0.01)
    assert 0 < report["pixelsOutsideVolume"] < report["imageSize"][0] * report["imageSize"][1]


def test_config_file_sets_the_options_and_command_line_flags_override_it(input_files, tmp_path):
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"volume": str(input_files / "phantom.nii.gz"), "curve": "aorta.mrk.json",
                                  "half_width": 15, "step": 2, "interpolation": "nearest", "format": "nii.gz",
                                  "rotation": 30}))
    shutil.copy(input_files / "aorta.mrk.json", tmp_path / "aorta.mrk.json")  # relative to the config file
    assert main(["ruled", "--config", config, "--half-width", "12", "--out", tmp_path / "out"]) == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["parameters"] == {"rotationDeg": 30.0, "halfWidthMm": 12.0, "stepMm": 2.0,
                                    "interpolation": "nearest", "slabMode": "none", "slabThicknessMm": 5.0,
                                    "slabSampleCount": 9}
    assert report["options"]["half-width"] == 12.0 and report["options"]["format"] == "nii.gz"
    assert report["options"]["curve"] == str(tmp_path / "aorta.mrk.json")
    assert report["configFile"] == str(config)
    assert sorted(os.listdir(tmp_path / "out")) == sorted(sectionFileNames("ruled", "nii.gz"))
    # The recorded options are themselves a config that gives the same section.
    replay = tmp_path / "replay.json"
    replay.write_text(json.dumps(dict(report["options"], out=str(tmp_path / "replayed"))))
    assert main(["ruled", "--config", replay]) == 0
    np.testing.assert_array_equal(readArray(tmp_path / "replayed" / "flattened.nii.gz"),
                                  readArray(tmp_path / "out" / "flattened.nii.gz"))


def test_nifti_outputs_hold_the_same_images_as_nrrd_outputs(input_files, tmp_path):
    assert ruled(input_files, tmp_path / "nrrd") == 0
    assert ruled(input_files, tmp_path / "nifti", "--format", "nii.gz") == 0
    assert sorted(os.listdir(tmp_path / "nifti")) == sorted(
        ["flattened.nii.gz", "mapping.nii.gz", "mask.nii.gz", "surface.vtk", "preview.png", "report.json"])
    for name in ("flattened", "mask"):
        nrrd, nifti = sitk.ReadImage(str(tmp_path / "nrrd" / f"{name}.nrrd")), sitk.ReadImage(
            str(tmp_path / "nifti" / f"{name}.nii.gz"))
        np.testing.assert_array_equal(sitk.GetArrayFromImage(nifti), sitk.GetArrayFromImage(nrrd))
        np.testing.assert_allclose(nifti.GetSpacing(), [STEP] * 3, atol=1e-6)
        np.testing.assert_allclose(nifti.GetOrigin(), nrrd.GetOrigin(), atol=1e-4)
        np.testing.assert_allclose(nifti.GetDirection(), nrrd.GetDirection(), atol=1e-6)
    # ITK reads the 3-component mapping as a 2D image of vectors (the single slice is dropped), and
    # NaN (off the surface) as 0: there, mask.nii.gz says which pixels are on the surface.
    mapping, expected = readArray(tmp_path / "nifti" / "mapping.nii.gz"), readArray(tmp_path / "nrrd" / "mapping.nrrd")[0]
    onSurface = np.isfinite(expected[..., 0])
    assert 0.2 < onSurface.mean() < 1.0
    np.testing.assert_array_equal(mapping[onSurface], expected[onSurface])
    np.testing.assert_array_equal(mapping[~onSurface], 0.0)


def parameterNodeFieldNames():
    """Field names of the module's CurvedSectionsParameterNode (read from source: it needs Slicer)."""
    tree = ast.parse(PARAMETERS_SOURCE.read_text(encoding="utf-8"))
    node = next(item for item in ast.walk(tree)
                if isinstance(item, ast.ClassDef) and item.name == "CurvedSectionsParameterNode")
    return [item.target.id for item in node.body if isinstance(item, ast.AnnAssign)]


def test_scene_bundle_reopens_with_every_node_the_volume_geometry_and_the_module_parameters(
        input_files, a_small_phantom, tmp_path):
    assert ruled(input_files, tmp_path / "out", "--scene", "--rotation", "15") == 0
    assert sorted(os.listdir(tmp_path / "out")) == sorted(sectionFileNames("ruled", "nrrd", scene=True))
    scene = createScene()
    readSceneBundle(scene, str(tmp_path / "out" / "scene.mrb"))
    parameterNode = scene.GetSingletonNode("CurvedSections", "vtkMRMLScriptedModuleNode")
    assert parameterNode is not None and parameterNode.GetAttribute("ModuleName") == "CurvedSections"
    # Under the field names of the module's parameter node (nodes as references under the same name).
    fields = parameterNodeFieldNames()
    written = set(parameterNode.GetParameterNamesAsCommaSeparatedList().split(","))
    assert written - set(fields) <= set(EXTRA_PARAMETERS)
    for field in ("inputVolume", "inputCurve", "outputSurfaceModel", "outputFlattenedVolume"):
        assert field in fields and parameterNode.GetParameter(field) == "" and parameterNode.GetNodeReference(field)
    assert parameterNode.GetParameter("rotationDeg") == "15.0"
    assert parameterNode.GetParameter("halfWidthMm") == "20.0" and parameterNode.GetParameter("stepMm") == "2.0"
    assert parameterNode.GetParameter("interpolation") == "linear"
    assert parameterNode.GetParameter("sectionType") == "ruled"

    volume = parameterNode.GetNodeReference("inputVolume")
    assert volume.IsA("vtkMRMLScalarVolumeNode") and volume.GetImageData().GetDimensions() == (76, 96, 156)
    np.testing.assert_allclose(ijkToRasMatrix(volume), a_small_phantom.ijkToRas, atol=1e-9)
    np.testing.assert_array_equal(scalarVolumeArray(volume), a_small_phantom.array_KJI)
    curve = parameterNode.GetNodeReference("inputCurve")
    assert curve.IsA("vtkMRMLMarkupsCurveNode") and curve.GetNumberOfControlPoints() == 10
    np.testing.assert_allclose(curve.GetNthControlPointPosition(0), a_small_phantom.aortaControlPoints_RAS[0],
                               atol=1e-6)
    flattened = parameterNode.GetNodeReference("outputFlattenedVolume")
    np.testing.assert_allclose(scalarVolumeArray(flattened), readArray(tmp_path / "out" / "flattened.nrrd"), atol=1e-4)
    mapping = flattened.GetNodeReference("CurvedSectionsMapping")
    assert mapping is not None and mapping.IsA("vtkMRMLVectorVolumeNode")
    np.testing.assert_allclose(mrmlArray(mapping), readArray(tmp_path / "out" / "mapping.nrrd") * RAS_TO_LPS,
                               atol=1e-6)  # RAS in the scene, LPS in the file
    assert flattened.GetAttribute("CurvedSections.SectionType") == "ruled"
    surface = parameterNode.GetNodeReference("outputSurfaceModel")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    columns, rows = report["imageSize"]
    assert surface.IsA("vtkMRMLModelNode") and surface.GetPolyData().GetNumberOfPoints() == columns * rows


def test_freeform_command_with_scene_and_nifti_outputs_bundles_all_its_curves(input_files, tmp_path):
    curves = [item for index in range(3) for item in ("--curve", input_files / f"axial{index}.mrk.json")]
    assert main(["freeform", "--volume", input_files / "phantom.nrrd.gz", *curves, "--step", STEP, "--scene",
                 "--format", "nii.gz", "--plane-normal", "0,0.2,1", "--out", tmp_path]) == 0
    assert sorted(os.listdir(tmp_path)) == sorted(sectionFileNames("freeform", "nii.gz", scene=True))
    scene = createScene()
    readSceneBundle(scene, str(tmp_path / "scene.mrb"))
    parameterNode = scene.GetSingletonNode("CurvedSections", "vtkMRMLScriptedModuleNode")
    # The module's list[vtkMRMLMarkupsCurveNode] field: inputCurves_len, inputCurves_0, ...
    assert parameterNode.GetParameter("inputCurves_len") == "3"
    names = [parameterNode.GetNodeReference(f"inputCurves_{index}").GetName() for index in range(3)]
    assert names == ["axial0", "axial1", "axial2"]
    assert parameterNode.GetParameter("sectionType") == "freeform"
    assert parameterNode.GetParameter("orientCurves") == "True" and parameterNode.GetParameter("referenceU") == "0.5"
    # --plane-normal (LPS) becomes the module's plane orientation: the normal of a markups plane (RAS).
    assert parameterNode.GetParameter("planeOrientation") == "planeNode"
    normal = [0.0, 0.0, 0.0]
    parameterNode.GetNodeReference("planeNode").GetNormalWorld(normal)
    np.testing.assert_allclose(normal, np.array([0.0, -0.2, 1.0]) / np.hypot(0.2, 1.0), atol=1e-9)
    fields = parameterNodeFieldNames()
    for role in ("outputGridOverlay", "outputDistortionMap", "outputSurfaceModel", "outputFlattenedVolume"):
        assert role in fields and parameterNode.GetNodeReference(role) is not None, role


@pytest.fixture
def bad_inputs(input_files, tmp_path):
    (tmp_path / "points.mrk.json").write_text(json.dumps(
        {"markups": [{"type": "Fiducial", "coordinateSystem": "LPS", "controlPoints": [{"position": [1, 2, 3]}]}]}))
    scene = createScene()
    far = FileIO.readCurve(scene, str(input_files / "aorta.mrk.json"))
    for index in range(far.GetNumberOfControlPoints()):
        x, y, z = far.GetNthControlPointPosition(index)
        far.SetNthControlPointPosition(index, x + 1000.0, y, z)
    FileIO.writeCurve(str(tmp_path / "far.mrk.json"), far)
    (tmp_path / "curve.vtk").write_text("# vtk DataFile Version 3.0\n")
    (tmp_path / "notes.txt").write_text("not a volume\n")
    (tmp_path / "one-point.csv").write_text("x,y,z\n1,2,3\n")
    (tmp_path / "empty-folder").mkdir()
    (tmp_path / "a-file").write_text("")
    (tmp_path / "config.json").write_text(json.dumps({"half-width": 10, "colour": "red"}))
    return tmp_path


@pytest.mark.parametrize("change, message", [
    ({"--volume": "missing.nrrd"}, "volume file not found"),
    ({"--volume": "notes.txt"}, "not in a volume format SimpleITK reads"),
    ({"--volume": "empty-folder"}, "holds no DICOM series"),
    ({"--series-uid": "1.2.3"}, "only for DICOM folders"),
    ({"--curve": "curve.vtk"}, "unsupported format"),
    ({"--curve": "points.mrk.json"}, "holds no curve"),
    ({"--curve": "one-point.csv"}, "holds 1 point; a curve needs at least 2"),
    ({"--curve": "far.mrk.json"}, "lies entirely outside the volume"),
    ({"--curve-coordinates": "RAS"}, "states coordinate system LPS, but RAS is asked for"),
    ({"--curve": "aorta-lps.fcsv", "--curve-coordinates": "RAS"}, "states coordinate system LPS, but RAS"),
    ({"--out": "a-file/out"}, "cannot create output folder"),
    ({"--config": "config.json"}, "unknown option 'colour'"),
    ({"--format": "png"}, "invalid choice: 'png'"),
])
def test_bad_input_gives_one_line_exit_code_2_and_no_output(input_files, bad_inputs, capfd, change, message):
    arguments = {"--volume": str(input_files / "phantom.nii.gz"), "--curve": str(input_files / "aorta.mrk.json"),
                 "--out": str(bad_inputs / "out")}
    for key, value in change.items():
        if key in ("--volume", "--curve", "--out", "--config"):
            value = str(input_files / value) if (input_files / value).exists() else str(bad_inputs / value)
        arguments[key] = value
    capfd.readouterr()
    try:
        exitCode = main(["ruled", *[item for pair in arguments.items() for item in pair]])
    except SystemExit as exit_:  # argparse's own usage errors
        exitCode = exit_.code
    captured = capfd.readouterr()
    lines = captured.err.strip().splitlines()
    assert exitCode == EXIT_BAD_INPUT
    assert len(lines) == 1 and message in lines[0], captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert not (bad_inputs / "out").exists()
