"""tools/makeFigures.py (the README's figures from the real CT): its building blocks on known geometry, and on the
real data where it is present. The whole run (about 25 s) is not part of the suite."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(TOOLS))

import makeFigures  # noqa: E402


def test_the_script_answers_help_and_names_its_figures():
    completed = subprocess.run([sys.executable, str(TOOLS / "makeFigures.py"), "--help"], capture_output=True,
                               text=True, timeout=120)
    assert completed.returncode == 0, completed.stderr
    assert "--out" in completed.stdout and "--work" in completed.stdout
    assert "real CT" in completed.stdout


def test_tree_boundary_curves_run_from_the_right_to_the_left_at_the_heights_asked():
    """A vertical ascending aorta at L = 5, P = -180 up to S = 740, then an arch back; branches leaving its top
    to the right (-L) and the left (+L), rising 1 mm per mm sideways."""
    heights = np.linspace(650.0, 740.0, 91)
    ascending = np.stack([np.full_like(heights, 5.0), np.full_like(heights, -180.0), heights], axis=1)
    arch = np.array([[5.0, -150.0, 745.0], [5.0, -120.0, 700.0]])
    aorta = np.vstack([ascending, arch])
    rise = np.linspace(0.0, 40.0, 41)
    right = np.stack([5.0 - rise, np.full_like(rise, -180.0), 740.0 + rise], axis=1)
    left = np.stack([5.0 + rise, np.full_like(rise, -180.0), 740.0 + rise], axis=1)
    curves = makeFigures.treeBoundaryCurves_LPS(aorta, [right, left], trunkHeightsMm=(670.0, 700.0),
                                                branchHeightsMm=(750.0, 760.0), halfWidthMm=20.0, overhangMm=10.0)
    assert len(curves) == 4
    for curve, height in zip(curves[:2], (670.0, 700.0)):  # across the trunk: its centre +- the half-width
        np.testing.assert_allclose(curve, [[-15.0, -180.0, height], [5.0, -180.0, height], [25.0, -180.0, height]],
                                   atol=0.3)
    for curve, height in zip(curves[2:], (750.0, 760.0)):
        offset = height - 740.0  # the branches' centres, then 10 mm beyond them outward
        np.testing.assert_allclose(curve[1:3], [[5.0 - offset, -180.0, height], [5.0 + offset, -180.0, height]],
                                   atol=0.3)
        np.testing.assert_allclose(curve[[0, 3], 0], [5.0 - offset - 10.0, 5.0 + offset + 10.0], atol=0.3)
        assert np.all(np.diff(curve[:, 0]) > 0)  # from the patient's right (-L) to the left, as the trunk's


def writeSection(folder: Path, image: np.ndarray, rowRange) -> Path:
    folder.mkdir()
    sitk.WriteImage(sitk.GetImageFromArray(image[np.newaxis].astype(np.float32)), str(folder / "flattened.nrrd"))
    (folder / "report.json").write_text(json.dumps({"directrixRowRange": list(rowRange)}))
    return folder


def test_the_stent_is_the_longest_run_of_columns_with_struts_near_the_curve(tmp_path):
    image = np.full((80, 200), 300.0)  # contrast-filled lumen
    image[38:42, 30:70] = 2000.0  # struts, with a gap of 5 columns (closed) ...
    image[38:42, 75:120] = 2000.0
    image[38:42, 150:160] = 2000.0  # ... and a shorter run apart
    image[0:3, 0:200] = 3000.0  # metal far from the curve's rows does not count
    assert makeFigures.stentColumns(writeSection(tmp_path / "mip", image, (35.0, 45.0))) == (30, 119)
    assert makeFigures.stentColumns(writeSection(tmp_path / "none", np.full((80, 200), 300.0), (35.0, 45.0))) is None


def test_posterized_pictures_keep_the_ends_and_take_the_nearest_level():
    pixels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    levels = makeFigures.posterized(pixels, 48)
    assert levels.min() == 0 and levels.max() == 255 and len(np.unique(levels)) == 48
    assert np.abs(levels.astype(int) - pixels).max() <= 255 / 47 / 2 + 0.5


def test_a_mask_sampled_at_the_cross_sections_points(tmp_path):
    """A mask of 2 mm voxels (origin (-10, -10, 0) LPS) holding the block i 3-5, j 0-9, k 4-6; the planes' points
    straight from mapping.nrrd (LPS)."""
    mask = np.zeros((10, 10, 10), np.uint8)
    mask[4:7, :, 3:6] = 1
    image = sitk.GetImageFromArray(mask)
    image.SetSpacing((2.0, 2.0, 2.0))
    image.SetOrigin((-10.0, -10.0, 0.0))
    sitk.WriteImage(image, str(tmp_path / "mask.nii.gz"))
    x = np.linspace(-10.0, 8.0, 10)  # the voxel centres along L, at P = 0 and S = 10 (k = 5)
    mapping = np.stack([x, np.zeros(10), np.full(10, 10.0)], axis=1).reshape(1, 1, 10, 3)
    (tmp_path / "cross").mkdir()
    sitk.WriteImage(sitk.GetImageFromArray(mapping, isVector=True), str(tmp_path / "cross" / "mapping.nrrd"))
    inside = makeFigures.maskInPlanes({"cross": tmp_path / "cross"}, tmp_path / "mask.nii.gz")
    assert inside.shape == (1, 1, 10)
    np.testing.assert_array_equal(np.flatnonzero(inside[0, 0]), [3, 4, 5])


def test_a_canvas_is_written_with_its_pictures_and_text(tmp_path):
    canvas = makeFigures.Canvas(300, 120)
    canvas.paste(np.full((40, 100, 3), 200, np.uint8), 150, 60)
    canvas.text("Lumen", 10, 10, 24)
    canvas.write(tmp_path / "figure.png")
    pixels = makeFigures.readPng(tmp_path / "figure.png")
    assert pixels.shape == (120, 300, 3)
    np.testing.assert_array_equal(pixels[70, 200], makeFigures.posterized(np.array([200] * 3)))
    background = makeFigures.posterized(np.rint(np.array(makeFigures.BACKGROUND) * 255))
    text = pixels[10:40, 10:100]
    assert (np.abs(text.astype(int) - background).sum(axis=-1) > 200).mean() > 0.05  # white letters drawn
    np.testing.assert_array_equal(pixels[110, 10], background)


def test_on_the_real_ct_the_tree_curves_pass_through_the_branch_masks(real_data_dir, tmp_path):
    aortaCurve, branchCurves = tmp_path / "aorta.mrk.json", []
    makeFigures.run("centerline", "--segmentation", real_data_dir / makeFigures.AORTA_MASK, "--out", aortaCurve)
    for mask in makeFigures.BRANCH_MASKS:
        branchCurves.append(tmp_path / mask.replace(".nii.gz", ".mrk.json"))
        makeFigures.run("centerline", "--segmentation", real_data_dir / mask, "--out", branchCurves[-1])
    curves = makeFigures.treeBoundaryCurves_LPS(makeFigures.controlPoints_LPS(aortaCurve),
                                                [makeFigures.controlPoints_LPS(path) for path in branchCurves])
    heights = makeFigures.TRUNK_HEIGHTS_MM + makeFigures.BRANCH_HEIGHTS_MM
    assert len(curves) == makeFigures.TREE_CURVES == len(heights)
    masks = {name: sitk.ReadImage(str(real_data_dir / name)) for name in (makeFigures.AORTA_MASK,
                                                                         *makeFigures.BRANCH_MASKS)}

    def inside(name, point_LPS):
        index = masks[name].TransformPhysicalPointToIndex(tuple(float(value) for value in point_LPS))
        near = sitk.GetArrayFromImage(masks[name])[tuple(slice(max(i - 1, 0), i + 2) for i in index[::-1])]
        return near.any()  # within a voxel of the mask

    for curve, height in zip(curves, heights):
        np.testing.assert_allclose(curve[:, 2], height, atol=1.5)  # each curve lies across at its height
        assert np.all(np.diff(curve[:, 0]) > 0)  # from the patient's right to the left
    for curve in curves[:len(makeFigures.TRUNK_HEIGHTS_MM)]:
        assert inside(makeFigures.AORTA_MASK, curve[1])  # the ascending aorta's centre
    for curve in curves[len(makeFigures.TRUNK_HEIGHTS_MM):]:
        assert inside(makeFigures.BRANCH_MASKS[0], curve[1]) and inside(makeFigures.BRANCH_MASKS[1], curve[2])
