"""Centerlines of segmentations (CurvedSectionsLib/segmentation, `curved-sections centerline`,
--curve-from-segmentation): synthetic tubes of known axis, masks in every file format, bad input."""

import json

import numpy as np
import pytest
import SimpleITK as sitk
from scipy import ndimage, spatial

from CurvedSectionsLib.cli.Cli import main
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.mrml.MrmlAdapters import createScene, curvePoints_World
from CurvedSectionsLib.segmentation import CenterlineCurves, Masks
from CurvedSectionsLib.segmentation.Centerline import computeCenterline

RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])


def densePolyline(points, stepVoxels=0.02):
    points = np.asarray(points, dtype=float)
    lengths = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
    samples = np.arange(0.0, lengths[-1] + stepVoxels, stepVoxels)
    return np.column_stack([np.interp(samples, lengths, points[:, axis]) for axis in range(3)])


def tubeMask(axis_KJI, radiusVoxels, shape):
    """The voxels [k, j, i] within radiusVoxels of a polyline given in voxel indices (k, j, i)."""
    tree = spatial.cKDTree(densePolyline(axis_KJI))
    voxels = np.indices(shape).reshape(3, -1).T
    distances = tree.query(voxels, distance_upper_bound=radiusVoxels + 1)[0]
    return (distances <= radiusVoxels).reshape(shape)


def toKji(points_RAS, ijkToRas):
    ijk = (np.c_[points_RAS, np.ones(len(points_RAS))] @ np.linalg.inv(ijkToRas).T)[:, :3]
    return ijk[:, ::-1]


def distancesToAxis(points_KJI, axis_KJI, radiusVoxels):
    """Distances (voxels) to the axis continued at both ends by its radius along its end tangents: a tube with
    rounded caps has its centerline through them to the surface."""
    dense = densePolyline(axis_KJI)
    startTangent = (dense[0] - dense[5]) / np.linalg.norm(dense[0] - dense[5])
    endTangent = (dense[-1] - dense[-6]) / np.linalg.norm(dense[-1] - dense[-6])
    caps = np.linspace(0, radiusVoxels, 100)[:, None]
    extended = np.vstack([dense[0] + caps[::-1] * startTangent, dense, dense[-1] + caps * endTangent])
    return spatial.cKDTree(extended).query(points_KJI)[0]


def interior(points, marginVoxels):
    """The points farther than marginVoxels (along the curve) from both ends."""
    lengths = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
    return (lengths > marginVoxels) & (lengths < lengths[-1] - marginVoxels)


def helixAxis_KJI(offset):
    angles = np.linspace(0, 4 * np.pi, 800)
    return np.column_stack([8 + 5 * angles, 30 + 15 * np.cos(angles), 30 + 15 * np.sin(angles)]) + offset


def obliqueIjkToRas(spacing_IJK, angleDeg=20.0, origin=(-30.0, 12.0, 5.0)):
    angle = np.radians(angleDeg)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    matrix = np.eye(4)
    matrix[:3, :3] = rotation @ np.diag(spacing_IJK)
    matrix[:3, 3] = origin
    return matrix


OFFSETS = np.random.default_rng(22).uniform(0, 1, (3, 3))


# --- Accuracy on tubes of known axis ------------------------------------------------------------------

@pytest.mark.parametrize("offset", OFFSETS, ids=["a", "b", "c"])
@pytest.mark.parametrize("radiusVoxels", [2.3, 6.3])
def test_a_straight_tube_through_the_volume_has_its_axis_within_half_a_voxel(offset, radiusVoxels):
    axis = np.array([[-5, 20, 20], [70, 25.3, 25]]) + offset * [0, 1, 1]
    mask = tubeMask(axis, radiusVoxels, (64, 44, 48))
    result = computeCenterline(mask, np.eye(4))
    points = toKji(result.main.points_RAS, np.eye(4))
    distances = distancesToAxis(points, axis, radiusVoxels)
    assert distances.max() <= 0.5 and distances.mean() <= 0.15
    # The ends are the centres of the cut faces (the tube leaves the volume at k = -0.5 and 63.5).
    assert sorted([points[0, 0], points[-1, 0]]) == pytest.approx([-0.5, 63.5], abs=1.0)
    assert result.main.lengthMm == pytest.approx(64 * np.linalg.norm(axis[1] - axis[0]) / 75, abs=1.5)
    assert np.median(result.main.radiiMm) == pytest.approx(radiusVoxels, abs=0.5)
    assert result.warnings == [] and result.pieceCount == 1


@pytest.mark.parametrize("offset", OFFSETS, ids=["a", "b", "c"])
def test_a_helical_tube_has_its_axis_within_half_a_voxel(offset):
    radius = 4.2
    axis = helixAxis_KJI(offset)
    mask = tubeMask(axis, radius, (80, 60, 60))
    result = computeCenterline(mask, np.eye(4))
    points = toKji(result.main.points_RAS, np.eye(4))
    distances = distancesToAxis(points, axis, radius)
    # Within half a voxel but in the rounded caps, whose last radius is continued straight along the tangent.
    assert distances[interior(points, 2 * radius)].max() <= 0.5
    assert distances.max() <= 1.0 and distances.mean() <= 0.2
    trueLength = np.sum(np.linalg.norm(np.diff(axis, axis=0), axis=1)) + 2 * radius
    assert result.main.lengthMm == pytest.approx(trueLength, rel=0.02)
    assert np.median(result.main.radiiMm) == pytest.approx(radius, abs=0.5)


def test_anisotropic_oblique_voxels_keep_the_axis_within_half_a_voxel_in_mm():
    spacing_IJK = np.array([0.7, 0.8, 1.6])
    ijkToRas = obliqueIjkToRas(spacing_IJK)
    # The tube in mm: straight, radius 4 mm, across the volume (k from -2 to 40 slices).
    axis_mm = np.array([[-3.2, 20.0, 18.0], [64.0, 26.0, 24.0]])  # (k, j, i) in mm along the grid axes
    spacing_KJI = spacing_IJK[::-1]
    shape = (40, 56, 60)
    voxels_mm = np.indices(shape).reshape(3, -1).T * spacing_KJI
    distances = spatial.cKDTree(densePolyline(axis_mm)).query(voxels_mm, distance_upper_bound=6)[0]
    mask = (distances <= 4.0).reshape(shape)
    result = computeCenterline(mask, ijkToRas)
    points_mm = toKji(result.main.points_RAS, ijkToRas) * spacing_KJI
    error = spatial.cKDTree(densePolyline(axis_mm)).query(points_mm)[0]
    assert error.max() <= 0.5 * spacing_IJK.max() and error.mean() <= 0.25 * spacing_IJK.min()
    assert np.median(result.main.radiiMm) == pytest.approx(4.0, abs=0.5 * spacing_IJK.max())


def yTree():
    """A main tube (radius 5) along k and a side branch (radius 3) leaving it at 45 degrees."""
    main = np.array([[-3.0, 30.3, 30.6], [83.0, 30.3, 30.6]])
    branch = np.array([[35.0, 30.3, 30.6], [63.0, 58.3, 32.6]])
    shape = (80, 64, 48)
    return main, branch, tubeMask(main, 5.0, shape) | tubeMask(branch, 3.0, shape)


def test_a_branching_tube_gives_one_curve_per_branch_each_within_half_a_voxel_of_its_axis():
    main, branch, mask = yTree()
    result = computeCenterline(mask, np.eye(4), branches=True)
    assert len(result.branches) == 2
    mainPoints = toKji(result.branches[0].points_RAS, np.eye(4))
    branchPoints = toKji(result.branches[1].points_RAS, np.eye(4))
    assert result.branches[0].parent is None and result.branches[1].parent == 0
    # The main path runs along the main tube (the longest path), within half a voxel away from the junction.
    mainError = distancesToAxis(mainPoints, main, 5.0)
    awayFromJunction = np.abs(mainPoints[:, 0] - 35.0) > 10
    assert mainError[awayFromJunction].max() <= 0.5
    assert sorted([mainPoints[0, 0], mainPoints[-1, 0]]) == pytest.approx([-0.5, 79.5], abs=1.0)
    # The branch starts on the main path, at the junction, and follows its own axis beyond the main tube.
    assert np.linalg.norm(branchPoints[0] - [35.0, 30.3, 30.6]) <= 5.0 + 3.0
    beyondParent = spatial.cKDTree(densePolyline(main)).query(branchPoints)[0] > 5.0 + 3.0 * 2
    branchError = distancesToAxis(branchPoints, branch, 3.0)
    assert beyondParent.sum() > 20 and branchError[beyondParent & interior(branchPoints, 6.0)].max() <= 0.5
    assert np.linalg.norm(branchPoints[-1] - branch[1]) <= 3.0 + 1.0  # to the tip of its rounded cap
    # Without --branches, one curve.
    assert len(computeCenterline(mask, np.eye(4)).branches) == 1


def test_large_masks_find_their_ends_on_coarser_blocks_with_the_same_accuracy(monkeypatch):
    from CurvedSectionsLib.segmentation import Centerline

    monkeypatch.setattr(Centerline, "COARSE_ENDS_VOXELS", 1000)  # the Y tree's box holds 245 760 voxels
    main, branch, mask = yTree()
    result = computeCenterline(mask, np.eye(4), branches=True)
    assert len(result.branches) == 2
    mainPoints = toKji(result.branches[0].points_RAS, np.eye(4))
    assert sorted([mainPoints[0, 0], mainPoints[-1, 0]]) == pytest.approx([-0.5, 79.5], abs=1.0)
    assert distancesToAxis(mainPoints, main, 5.0)[np.abs(mainPoints[:, 0] - 35.0) > 10].max() <= 0.5
    assert np.linalg.norm(toKji(result.branches[1].points_RAS, np.eye(4))[-1] - branch[1]) <= 3.0 + 1.0


def test_small_bumps_are_not_branches():
    main = np.array([[-3.0, 20.0, 20.0], [60.0, 20.0, 20.0]])
    mask = tubeMask(main, 5.0, (56, 40, 40))
    mask |= tubeMask(np.array([[25.0, 20.0, 20.0], [25.0, 27.0, 20.0]]), 2.0, mask.shape)  # 2 voxels out
    assert len(computeCenterline(mask, np.eye(4), branches=True).branches) == 1


# --- Given points, pieces, holes ------------------------------------------------------------------------

def test_given_points_are_snapped_to_the_mask_and_set_the_direction():
    axis = helixAxis_KJI(OFFSETS[0])
    mask = tubeMask(axis, 4.2, (80, 60, 60))
    outside = axis[700] + [0, 0, 4.2 + 3.0]  # 3 voxels (mm) off the wall
    start, end = axis[100], outside
    result = computeCenterline(mask, np.eye(4), start_RAS=start[::-1], end_RAS=end[::-1])
    points = toKji(result.main.points_RAS, np.eye(4))
    # The curve runs on the centerline from the point nearest the start to the point nearest the end.
    assert np.linalg.norm(points[0] - axis[100]) <= 1.0
    assert np.linalg.norm(points[-1] - axis[700]) <= 4.2
    assert distancesToAxis(points, axis, 4.2).max() <= 0.5
    reversed_ = computeCenterline(mask, np.eye(4), start_RAS=end[::-1], end_RAS=start[::-1])
    assert np.linalg.norm(toKji(reversed_.main.points_RAS, np.eye(4))[-1] - axis[100]) <= 1.0
    radial = axis[400] - [axis[400][0], 30 + OFFSETS[0][1], 30 + OFFSETS[0][2]]
    far = axis[400] + radial / np.linalg.norm(radial) * (4.2 + 12.0)  # 12 voxels (mm) off the wall
    with pytest.raises(CurvedSectionsError, match=r"the start point \(--from\) is 1[12]\.\d mm from the mask"):
        computeCenterline(mask, np.eye(4), start_RAS=far[::-1])


def twoPieces():
    long = tubeMask(np.array([[-3.0, 12.0, 12.0], [60.0, 12.0, 12.0]]), 4.0, (56, 50, 30))
    short = tubeMask(np.array([[10.0, 35.0, 12.0], [30.0, 35.0, 12.0]]), 3.0, (56, 50, 30))
    return long, short


def test_a_mask_in_pieces_follows_the_largest_or_the_one_that_holds_the_given_points():
    long, short = twoPieces()
    result = computeCenterline(long | short, np.eye(4), name="tubes")
    assert result.pieceCount == 2
    assert result.warnings == ["the mask of tubes is in 2 pieces (not connected to each other); the centerline "
                               f"follows the largest piece ({long.sum()} of {long.sum() + short.sum()} voxels)"]
    assert toKji(result.main.points_RAS, np.eye(4))[:, 1] == pytest.approx(12.0, abs=0.5)
    inShort = computeCenterline(long | short, np.eye(4), start_RAS=(12.0, 35.0, 12.0), name="tubes")
    assert "follows the piece that holds the given points" in inShort.warnings[0]
    assert toKji(inShort.main.points_RAS, np.eye(4))[:, 1] == pytest.approx(35.0, abs=0.5)
    with pytest.raises(CurvedSectionsError, match="is in 2 pieces, and the given points lie in different ones"):
        computeCenterline(long | short, np.eye(4), start_RAS=(12.0, 35.0, 12.0), end_RAS=(12.0, 12.0, 40.0))


def test_a_hole_through_the_mask_is_said_and_the_path_goes_around_it():
    # A wide flat bar along k with a round hole through its middle (along i): the path must go round it.
    shape = (60, 30, 16)
    mask = np.zeros(shape, dtype=bool)
    mask[:, 3:27, 3:13] = True
    k, j = np.ogrid[:60, :30]
    hole = (k - 30) ** 2 + (j - 15) ** 2 <= 5.0 ** 2
    mask[hole[:, :, None].repeat(16, axis=2)] = False
    result = computeCenterline(mask, np.eye(4), name="bar")
    assert result.warnings == ["the mask of bar has 1 hole through it (a loop): the centerline goes around, on the "
                               "side of the wider lumen"]
    points = toKji(result.main.points_RAS, np.eye(4))
    values = ndimage.map_coordinates(np.pad(mask, 1).astype(float), points.T + 1, order=1)
    assert values.min() >= 0.5  # never through the hole
    assert np.hypot(points[:, 0] - 30, points[:, 1] - 15).min() > 5.0
    assert np.abs(points[np.abs(points[:, 0] - 30) < 2, 1] - 15).min() > 6.0  # beside the hole, in the bar


def test_an_enclosed_cavity_is_filled():
    axis = np.array([[-3.0, 20.2, 20.4], [60.0, 20.2, 20.4]])
    mask = tubeMask(axis, 6.0, (56, 40, 40))
    cavity = tubeMask(np.array([[28.0, 22.0, 20.4], [28.0, 22.0, 20.4]]), 2.5, mask.shape)
    result = computeCenterline(mask & ~cavity, np.eye(4), name="tube")
    assert result.warnings == [f"the mask of tube has 1 enclosed cavity ({cavity.sum()} voxels), filled for the "
                               "centerline"]
    assert distancesToAxis(toKji(result.main.points_RAS, np.eye(4)), axis, 6.0).max() <= 0.5


# --- Mask files -----------------------------------------------------------------------------------------

def writeLabels(path, labels_KJI, ijkToRas=np.eye(4), metadata=None, vector=False):
    image = FileIO.itkImageFromArray(labels_KJI, ijkToRas, isVector=vector)
    for key, value in (metadata or {}).items():
        image.SetMetaData(key, str(value))
    sitk.WriteImage(image, str(path), useCompression=True)
    return str(path)


def segNrrd(tmp_path, long, short):
    """A Slicer .seg.nrrd: two overlapping layers, three segments (one of them empty)."""
    layers = np.stack([long.astype(np.uint8) * 1 + short.astype(np.uint8) * 2, long.astype(np.uint8) * 5], axis=-1)
    metadata = {"Segment0_Name": "aorta", "Segment0_LabelValue": 1, "Segment0_Layer": 0,
                "Segment1_Name": "branch", "Segment1_LabelValue": 2, "Segment1_Layer": 0,
                "Segment2_Name": "copy", "Segment2_LabelValue": 5, "Segment2_Layer": 1,
                "Segment3_Name": "nothing", "Segment3_LabelValue": 3, "Segment3_Layer": 0}
    return writeLabels(tmp_path / "tubes.seg.nrrd", layers, metadata=metadata, vector=True)


def test_masks_are_read_from_nifti_nrrd_and_seg_nrrd_by_number_or_name(tmp_path):
    long, short = twoPieces()
    labels = long.astype(np.uint8) + 2 * short.astype(np.uint8)
    for name in ("labels.nii.gz", "labels.nrrd"):
        path = writeLabels(tmp_path / name, labels)
        assert np.array_equal(Masks.readLabelMask(path, "2").array_KJI, short)
        assert np.array_equal(Masks.readLabelMask(path, 1).array_KJI, long)
        with pytest.raises(CurvedSectionsError, match=r"holds 2 labels \(1, 2\); choose one"):
            Masks.readLabelMask(path)
        with pytest.raises(CurvedSectionsError, match=r"has no label 7 \(its labels: 1, 2\)"):
            Masks.readLabelMask(path, "7")
        with pytest.raises(CurvedSectionsError, match="names no labels"):
            Masks.readLabelMask(path, "aorta")
    segmentation = segNrrd(tmp_path, long, short)
    assert np.array_equal(Masks.readLabelMask(segmentation, "Aorta").array_KJI, long)
    assert np.array_equal(Masks.readLabelMask(segmentation, "branch").array_KJI, short)
    assert np.array_equal(Masks.readLabelMask(segmentation, "5").array_KJI, long)  # layer 1
    assert Masks.readLabelMask(segmentation, "copy").segment == Masks.Segment(5, 1, "copy")
    with pytest.raises(CurvedSectionsError, match=r"segment 'nothing' \(label 3\) is empty"):
        Masks.readLabelMask(segmentation, "nothing")
    with pytest.raises(CurvedSectionsError, match=r"no segment 'liver' \(its segments: segment 'aorta' \(label 1\)"):
        Masks.readLabelMask(segmentation, "liver")
    with pytest.raises(CurvedSectionsError, match="holds 4 segments"):
        Masks.readLabelMask(segmentation)
    empty = writeLabels(tmp_path / "empty.nrrd", np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(CurvedSectionsError, match="is empty: it holds no labelled"):
        Masks.readLabelMask(empty)
    probabilities = writeLabels(tmp_path / "p.nrrd", np.full((4, 4, 4), 0.3, np.float32))
    with pytest.raises(CurvedSectionsError, match="not a label image"):
        Masks.readLabelMask(probabilities)
    with pytest.raises(CurvedSectionsError, match="segmentation file not found"):
        Masks.readLabelMask(str(tmp_path / "missing.nii.gz"))
    assert Masks.parseSegmentationSpec(f"{segmentation}:aorta") == (segmentation, "aorta")
    assert Masks.parseSegmentationSpec(segmentation) == (segmentation, None)


def test_a_mask_on_another_grid_is_fine_but_one_that_does_not_overlap_the_volume_is_refused():
    mask = Masks.LabelMask(np.pad(np.ones((4, 4, 4), bool), 2), obliqueIjkToRas([0.5, 0.5, 0.5]), Masks.Segment(1),
                           "m.nii.gz")
    near = np.diag([2.0, 2.0, 2.0, 1.0])
    near[:3, 3] = (-40.0, 0.0, 0.0)
    Masks.checkMaskOverlapsVolume(mask, near, (40, 40, 10), "ct")  # 0.5 mm oblique voxels in 2 mm ones: fine
    far = np.diag([1.0, 1.0, 1.0, 1.0])
    far[:3, 3] = (500.0, 0.0, 0.0)
    with pytest.raises(CurvedSectionsError, match=r"segmentation m.nii.gz label 1 does not overlap the volume ct: "
                                                  r"the mask spans \[.*\] mm, the volume \[-540, -500\]"):
        Masks.checkMaskOverlapsVolume(mask, far, (40, 40, 10), "ct")


# --- The markups curve ----------------------------------------------------------------------------------

def test_the_default_spacing_keeps_slicers_spline_within_half_a_millimetre_and_the_radius_is_measured(tmp_path):
    axis = helixAxis_KJI(OFFSETS[1])
    ijkToRas = np.diag([0.8, 0.8, 0.8, 1.0])
    mask = tubeMask(axis, 4.2, (80, 60, 60))
    path = writeLabels(tmp_path / "helix.nii.gz", mask.astype(np.uint8), ijkToRas)
    out = tmp_path / "helix.mrk.json"
    assert main(["centerline", "--segmentation", path, "--out", out]) == 0
    content = json.loads(out.read_text())["markups"][0]
    assert content["coordinateSystem"] == "LPS"
    radius = [item for item in content["measurements"] if item["name"] == "Radius"][0]
    assert len(radius["controlPointValues"]) == len(content["controlPoints"])
    assert np.median(radius["controlPointValues"]) == pytest.approx(4.2 * 0.8, abs=0.4)
    curveNode = FileIO.readCurve(createScene(), str(out))
    spline_RAS = curvePoints_World(curveNode)
    result = computeCenterline(mask, ijkToRas)
    dense = densePolyline(result.main.points_RAS, 0.02)
    assert spatial.cKDTree(dense).query(spline_RAS)[0].max() <= 0.5
    assert spatial.cKDTree(densePolyline(spline_RAS, 0.02)).query(result.main.points_RAS)[0].max() <= 0.5
    spacings = np.linalg.norm(np.diff(np.array([p["position"] for p in content["controlPoints"]]), axis=0), axis=1)
    # Even along the curve (the chords of a helix vary a little), at most 10 mm.
    assert spacings.max() <= 10.0 + 1e-6 and spacings.max() - spacings.min() < 0.03 * spacings.max()
    # The curve is the helix's axis, to within half a voxel (0.4 mm) plus the 0.5 mm spline tolerance.
    points = toKji(spline_RAS, ijkToRas)
    assert distancesToAxis(points, axis, 4.2)[interior(points, 2 * 4.2)].max() * 0.8 <= 0.5 + 0.5


def test_a_given_point_spacing_places_control_points_that_far_apart():
    axis = np.array([[-3.0, 10.0, 10.0], [40.0, 10.0, 10.0]])
    result = computeCenterline(tubeMask(axis, 3.0, (36, 20, 20)), np.eye(4))
    curveNode, spacing = CenterlineCurves.addCenterlineCurve(createScene(), result.main, "c", pointSpacingMm=4.0)
    points = np.array([curveNode.GetNthControlPointPosition(i) for i in range(curveNode.GetNumberOfControlPoints())])
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert spacing == 4.0 and steps.max() <= 4.0 + 1e-9 and steps.min() > 3.5
    assert len(points) == int(np.ceil(result.main.lengthMm / 4.0 - 1e-9)) + 1


# --- The command line -----------------------------------------------------------------------------------

def test_centerline_command_writes_the_curve_and_its_branches_and_never_overwrites(tmp_path, capsys):
    main_, branch, mask = yTree()
    path = writeLabels(tmp_path / "tree.seg.nrrd", mask.astype(np.uint8), metadata={
        "Segment0_Name": "vessels", "Segment0_LabelValue": 1, "Segment0_Layer": 0})
    out = tmp_path / "tree.mrk.json"
    assert main(["centerline", "--segmentation", path, "--label", "vessels", "--branches", "--out", out]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("centerline: ") and lines[1].startswith("branch 1 (from branch 0): ")
    assert (tmp_path / "tree-branch1.mrk.json").is_file() and sorted(p.name for p in tmp_path.iterdir()) == [
        "tree-branch1.mrk.json", "tree.mrk.json", "tree.seg.nrrd"]
    before = out.read_bytes()
    assert main(["centerline", "--segmentation", path, "--out", out]) == 2
    assert "already exists; use --overwrite" in capsys.readouterr().err and out.read_bytes() == before
    # --from / --to in LPS (the default) or RAS.
    start_RAS, end_RAS = np.array([30.6, 30.3, 5.0]), np.array([32.6, 58.3, 63.0])
    ras = tmp_path / "ras.mrk.json"
    assert main(["centerline", "--segmentation", path, "--coordinates", "RAS", "--from", ",".join(map(str, start_RAS)),
                 "--to", ",".join(map(str, end_RAS)), "--out", ras]) == 0
    points_LPS = np.array([p["position"] for p in json.loads(ras.read_text())["markups"][0]["controlPoints"]])
    assert np.linalg.norm(points_LPS[0] * RAS_TO_LPS - start_RAS) <= 1.0
    assert np.linalg.norm(points_LPS[-1] * RAS_TO_LPS - end_RAS) <= 3.0 + 0.5


@pytest.mark.parametrize("arguments, message", [
    (["--label", "liver"], "has no segment 'liver'"),
    (["--label", "2"], "has no segment '2'"),
    (["--from", "1,2"], "--from takes three finite numbers"),
    (["--to=-30.6,-30.3,-200"], r"the end point \(--to\) is \d+\.\d mm from the mask"),
    (["--point-spacing", "0"], "--point-spacing must be > 0 mm"),
])
def test_centerline_command_bad_input_gives_one_line_and_exit_code_2(tmp_path, capsys, arguments, message):
    _, _, mask = yTree()
    path = writeLabels(tmp_path / "tree.seg.nrrd", mask.astype(np.uint8), metadata={
        "Segment0_Name": "vessels", "Segment0_LabelValue": 1, "Segment0_Layer": 0})
    out = tmp_path / "c.mrk.json"
    assert main(["centerline", "--segmentation", path, *arguments, "--out", out]) == 2
    error = capsys.readouterr().err
    assert len(error.strip().splitlines()) == 1 and error.startswith("curved-sections: error: ")
    assert __import__("re").search(message, error) and not out.exists()


def tubeVolume(tmp_path):
    """A CT-like volume (0.9 mm voxels) with two bright tubes (1000) in a 0 background, and their label map on
    another grid (1.2 mm voxels, shifted): labels 1 and 2."""
    volumeIjkToRas = obliqueIjkToRas([0.9, 0.9, 0.9], angleDeg=0.0, origin=(0.0, 0.0, 0.0))
    shape = (70, 50, 50)
    first = tubeMask(np.array([[-3.0, 20.0, 18.0], [73.0, 22.0, 18.0]]), 4.0, shape)
    second = tubeMask(np.array([[-3.0, 20.0, 32.0], [73.0, 22.0, 32.0]]), 4.0, shape)
    volume = writeLabels(tmp_path / "ct.nii.gz", np.where(first | second, 1000, 0).astype(np.int16), volumeIjkToRas)
    labelIjkToRas = obliqueIjkToRas([1.2, 1.2, 1.2], angleDeg=0.0, origin=(0.3, -0.4, 0.2))
    centres_RAS = (np.indices((53, 38, 38)).reshape(3, -1).T[:, ::-1] * 1.2 + [0.3, -0.4, 0.2])
    labels = ndimage.map_coordinates(np.where(first, 1, np.where(second, 2, 0)).astype(float),
                                     (centres_RAS / 0.9)[:, ::-1].T, order=0).reshape(53, 38, 38)
    segmentation = writeLabels(tmp_path / "tubes.nii.gz", labels.astype(np.uint8), labelIjkToRas)
    return volume, segmentation


def test_ruled_and_freeform_take_curves_from_a_segmentation_on_another_grid(tmp_path):
    volume, segmentation = tubeVolume(tmp_path)
    assert main(["ruled", "--volume", volume, "--curve-from-segmentation", f"{segmentation}:1", "--half-width",
                 "10", "--out", tmp_path / "ruled"]) == 0
    report = json.loads((tmp_path / "ruled" / "report.json").read_text())
    assert report["inputs"]["curveFromSegmentation"][0]["segmentation"] == f"{segmentation}:1"
    flattened = sitk.GetArrayFromImage(sitk.ReadImage(str(tmp_path / "ruled" / "flattened.nrrd")))[0]
    assert report["curveLengthMm"] == pytest.approx(70 * 0.9, abs=2.0)
    directrixRow = flattened.shape[0] // 2
    assert np.mean(flattened[directrixRow - 2:directrixRow + 3] > 900) >= 0.95  # the bright tube, all along
    assert main(["freeform", "--volume", volume, "--curve-from-segmentation", f"{segmentation}:1",
                 "--curve-from-segmentation", f"{segmentation}:2", "--out", tmp_path / "freeform"]) == 0
    report = json.loads((tmp_path / "freeform" / "report.json").read_text())
    assert report["curveCount"] == 2 and len(report["inputs"]["curveFromSegmentation"]) == 2


def test_section_commands_refuse_a_segmentation_that_does_not_overlap_the_volume_and_mixed_curves(tmp_path, capsys):
    volume, _ = tubeVolume(tmp_path)
    far = writeLabels(tmp_path / "far.nii.gz", np.pad(np.ones((20, 6, 6), np.uint8), 3),
                      obliqueIjkToRas([1, 1, 1], 0.0, (400.0, 0.0, 0.0)))
    assert main(["ruled", "--volume", volume, "--curve-from-segmentation", far, "--out", tmp_path / "o"]) == 2
    error = capsys.readouterr().err
    assert "does not overlap the volume ct" in error and not (tmp_path / "o").exists()
    curve = tmp_path / "c.csv"
    curve.write_text("0,0,0\n10,0,0\n")
    assert main(["freeform", "--volume", volume, "--curve", curve, "--curve", curve, "--curve-from-segmentation",
                 far, "--out", tmp_path / "o"]) == 2
    assert "either as --curve files or as --curve-from-segmentation, not both" in capsys.readouterr().err


def test_a_batch_manifest_takes_a_segmentation_column(tmp_path):
    volume, segmentation = tubeVolume(tmp_path)
    manifest = tmp_path / "cases.csv"
    manifest.write_text("case,type,volume,segmentation,half-width\n"
                        f"one,ruled,{volume},{segmentation}:1,8\n"
                        f"two,freeform,{volume},{segmentation}:1;{segmentation}:2,\n"
                        f"three,ruled,{volume},{segmentation}:9,\n")
    assert main(["batch", "--manifest", manifest, "--out", tmp_path / "out", "--jobs", "1", "--quiet"]) == 1
    from CurvedSectionsLib.cli.Batch import readSummary

    rows = {row["case"]: row for row in readSummary(str(tmp_path / "out"))}
    assert rows["one"]["status"] == "ok" and rows["two"]["status"] == "ok"
    assert rows["three"]["status"] == "failed" and "has no label 9 (its labels: 1, 2)" in rows["three"]["error"]
    assert float(rows["one"]["curveLengthsMm"]) == pytest.approx(70 * 0.9, abs=2.0)


def test_a_seg_nrrd_as_slicer_writes_it_with_layers_on_a_list_axis(tmp_path):
    # Slicer writes overlapping segments as layers: a 4D NRRD whose first (fastest) axis is of kind "list".
    data = np.zeros((6, 5, 4, 2), np.uint8)  # [k, j, i, layer]
    data[..., 0] = 1
    data[2, 3, 1, 1] = 3
    header = ("NRRD0004\ntype: unsigned char\ndimension: 4\nspace: left-posterior-superior\nsizes: 2 4 5 6\n"
              "space directions: none (1,0,0) (0,1,0) (0,0,2)\nkinds: list domain domain domain\nencoding: raw\n"
              "space origin: (10,20,30)\nSegment0_Name:=aorta\nSegment0_LabelValue:=1\nSegment0_Layer:=0\n"
              "Segment1_Name:=calcification\nSegment1_LabelValue:=3\nSegment1_Layer:=1\n\n")
    path = tmp_path / "slicer.seg.nrrd"
    path.write_bytes(header.encode() + data.tobytes())
    calcification = Masks.readLabelMask(str(path), "calcification")
    assert np.argwhere(calcification.array_KJI).tolist() == [[2, 3, 1]]
    assert calcification.ijkToRas == pytest.approx(np.array([[-1, 0, 0, -10], [0, -1, 0, -20], [0, 0, 2, 30],
                                                             [0, 0, 0, 1.0]]))
    assert Masks.readLabelMask(str(path), "aorta").array_KJI.all()


def test_the_centerline_command_loads_only_the_vtk_modules_it_uses(tmp_path):
    """`import vtk` loads every VTK module (0.9 s of the command's 4 s on a 512^3 mask): the library imports the
    ones it uses from vtkmodules (the speed itself is tools/benchmarkCenterline.py's)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    mask = tubeMask(np.array([[3.0, 8.0, 8.0], [30.0, 8.0, 8.0]]), 3.0, (34, 16, 16)).astype(np.uint8)
    path = writeLabels(tmp_path / "tube.nii.gz", mask)
    script = ("import sys; from CurvedSectionsLib.cli.Cli import main; "
              f"code = main(['centerline', '--segmentation', {path!r}, '--out', {str(tmp_path / 'c.mrk.json')!r}]); "
              "print(code, 'vtk' in sys.modules, len([m for m in sys.modules if m.startswith('vtkmodules.vtk')]))")
    folder = str(Path(__file__).resolve().parents[1] / "CurvedSections")
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join([folder, os.environ.get("PYTHONPATH", "")]))
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment,
                            check=True).stdout.split()
    code, fullVtk, vtkModules = output[-3:]
    assert code == "0" and fullVtk == "False" and int(vtkModules) < 80  # `import vtk`: over 150
