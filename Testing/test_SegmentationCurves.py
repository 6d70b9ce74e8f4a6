"""Curves from segmentation nodes (CurvedSectionsLib/segmentation/SegmentationCurves.py, the module's "Curve from
segmentation"): tubes of known axis as segments of real vtkMRMLSegmentationNodes (labelmap and closed surface),
the Radius measurement, bad input leaving the scene as it was, the input segmentation untouched."""

import numpy as np
import pytest
import slicer
from vtkmodules import vtkFiltersCore, vtkFiltersSources
from vtkmodules.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.segmentation import CenterlineCurves, Masks, SegmentationCurves
from test_Centerline import distancesToAxis, helixAxis_KJI, interior, obliqueIjkToRas, toKji, tubeMask


def segmentationWith(scene, masks, ijkToRas, name="vessels"):
    """A segmentation node whose segments (name -> mask [k, j, i]) are binary labelmaps on ijkToRas."""
    node = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", name)
    ids = {segmentName: SegmentationCurves.addSegmentFromMask(node, mask, ijkToRas, segmentName)
           for segmentName, mask in masks.items()}
    return node, ids


def sceneState(scene):
    return sorted(scene.GetNthNode(index).GetID() for index in range(scene.GetNumberOfNodes()))


def segmentationState(node):
    segmentation = node.GetSegmentation()
    state = [segmentation.GetSourceRepresentationName(), segmentation.GetNumberOfSegments(),
             segmentation.ContainsRepresentation("Closed surface"),
             segmentation.ContainsRepresentation("Binary labelmap")]
    for index in range(segmentation.GetNumberOfSegments()):
        segment = segmentation.GetNthSegment(index)
        state.append(segment.GetName())
        labelmap = segment.GetRepresentation("Binary labelmap")
        if labelmap is not None and labelmap.GetPointData().GetScalars() is not None:
            state.append(numpy_support.vtk_to_numpy(labelmap.GetPointData().GetScalars()).tobytes())
    return state


def curvePoints_KJI(curveNode, ijkToRas):
    return toKji(mrml.curvePoints_World(curveNode), ijkToRas)


def radii(curveNode):
    values = curveNode.GetMeasurement(CenterlineCurves.RADIUS_MEASUREMENT).GetControlPointValues()
    return numpy_support.vtk_to_numpy(values)


@pytest.mark.parametrize("kind", ["straight", "helical"])
def test_a_tube_segment_gives_a_curve_within_half_a_voxel_of_its_axis_and_its_radius(kind):
    scene = mrml.createScene()
    # The helix's curve gets control points every mm: the default spacing lets Slicer's spline stray 0.4 mm more.
    if kind == "straight":
        axis, radius, shape, spacingMm = np.array([[6.0, 20.3, 20.6], [66.0, 24.4, 22.1]]), 4.3, (72, 45, 45), None
    else:
        axis, radius, shape, spacingMm = helixAxis_KJI(np.array([0.3, 0.6, 0.2])), 4.2, (80, 62, 62), 1.0
    ijkToRas = obliqueIjkToRas((0.8, 0.8, 1.0))
    mask = tubeMask(axis, radius, shape)
    node, ids = segmentationWith(scene, {"artery": mask}, ijkToRas)
    before = segmentationState(node)
    warnings = []
    curves = SegmentationCurves.curveFromSegment(node, ids["artery"], pointSpacingMm=spacingMm, warnings=warnings)
    assert len(curves) == 1 and warnings == []
    curve = curves[0]
    assert curve.IsA("vtkMRMLMarkupsCurveNode") and curve.GetScene() is scene
    assert curve.GetName() == "artery-centerline"
    assert curve.GetAttribute(CenterlineCurves.SEGMENTATION_SOURCE_ATTRIBUTE) == "vessels:artery"
    points = curvePoints_KJI(curve, ijkToRas)
    distances = distancesToAxis(points, axis, radius)
    # Voxels of 0.8 x 0.8 x 1.0 mm: half a voxel is at least 0.4 mm, in index units 0.5.
    assert distances[interior(points, 2 * radius)].max() < 0.5
    measured = radii(curve)
    assert len(measured) == curve.GetNumberOfControlPoints()
    controlPoints = np.array([curve.GetNthControlPointPosition(i) for i in range(curve.GetNumberOfControlPoints())])
    inner = interior(toKji(controlPoints, ijkToRas), 2 * radius)
    # The inscribed radius (to the nearest voxel centre outside) is the tube's radius to within a voxel.
    assert np.median(measured[inner]) == pytest.approx(radius * 0.8, abs=0.8)
    assert segmentationState(node) == before, "the input segmentation was modified"


def test_a_segment_chosen_by_name_sharing_its_labelmap_on_a_reference_volumes_grid_gives_the_same_axis():
    scene = mrml.createScene()
    axis, radius = np.array([[5.0, 16.2, 18.4], [50.0, 19.0, 17.2]]), 3.6
    segmentGrid = obliqueIjkToRas((0.5, 0.5, 0.5), angleDeg=0.0, origin=(0.0, 0.0, 0.0))
    mask = tubeMask(axis, radius, (58, 36, 36))
    node, _ = segmentationWith(scene, {"Aorta": mask, "other": np.roll(mask, 12, axis=2)}, segmentGrid)
    node.GetSegmentation().CollapseBinaryLabelmaps(False)  # one labelmap, the segments told by their label values
    assert node.GetSegmentation().GetNumberOfLayers() == 1
    volume = mrml.addVolumeFromArray(scene, np.zeros((40, 30, 30), np.int16),
                                     obliqueIjkToRas((0.7, 0.6, 0.8), angleDeg=15.0, origin=(-2.0, -1.5, 1.0)), "ct")
    curve, = SegmentationCurves.curveFromSegment(node, "aorta", referenceVolumeNode=volume, name="Main")
    assert curve.GetName() == "Main-centerline"
    # The axis, in mm: on the volume's coarser grid, within half of its largest voxel.
    axis_RAS = (np.c_[axis[:, ::-1], np.ones(2)] @ segmentGrid.T)[:, :3]
    points_RAS = mrml.curvePoints_World(curve)
    direction = (axis_RAS[1] - axis_RAS[0]) / np.linalg.norm(axis_RAS[1] - axis_RAS[0])
    offsets = points_RAS - axis_RAS[0]
    distances = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    along = offsets @ direction
    inner = (along > 3.0) & (along < np.linalg.norm(axis_RAS[1] - axis_RAS[0]) - 3.0)
    assert distances[inner].max() < 0.4


@pytest.mark.parametrize("referenceGeometry", [True, False], ids=["its reference geometry", "a grid of its own"])
def test_a_closed_surface_segment_is_converted_on_a_copy_and_a_linear_transform_is_applied(referenceGeometry,
                                                                                         monkeypatch):
    scene = mrml.createScene()
    node = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "surfaces")
    node.SetSourceRepresentationToClosedSurface()
    cylinder = vtkFiltersSources.vtkCylinderSource()  # along y, centred on the origin
    cylinder.SetRadius(4.0)
    cylinder.SetHeight(50.0)
    cylinder.SetResolution(64)
    triangles = vtkFiltersCore.vtkTriangleFilter()
    triangles.SetInputConnection(cylinder.GetOutputPort())
    triangles.Update()
    segmentId = node.AddSegmentFromClosedSurfaceRepresentation(triangles.GetOutput(), "tube", [0.0, 1.0, 0.0])
    if referenceGeometry:  # 0.25 mm, as a segmentation made in Slicer has one (its source volume's)
        grid = slicer.vtkOrientedImageData()
        grid.SetSpacing(0.25, 0.25, 0.25)
        grid.SetOrigin(-5.0, -26.0, -5.0)
        grid.SetExtent(0, 40, 0, 208, 0, 40)
        node.GetSegmentation().SetConversionParameter(
            slicer.vtkSegmentationConverter.GetReferenceImageGeometryParameterName(),
            slicer.vtkSegmentationConverter.SerializeImageGeometry(grid))
    else:  # a grid of its own (Slicer's default would be 0.06 mm: 16 million voxels, 40 s); fewer voxels here
        monkeypatch.setattr(SegmentationCurves, "SURFACE_GRID_VOXELS", 500_000)
    transform = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode", "shift")
    shift = np.eye(4)
    shift[:3, 3] = [10.0, -5.0, 3.0]
    transform.SetMatrixTransformToParent(mrml.numpyToMatrix(shift))
    node.SetAndObserveTransformNodeID(transform.GetID())
    before = segmentationState(node)
    nodesBefore = scene.GetNumberOfNodes()
    mask_KJI, ijkToRas = SegmentationCurves.segmentMask(node, segmentId)
    spacingMm = np.linalg.norm(ijkToRas[:3, :3], axis=0)
    if referenceGeometry:
        np.testing.assert_allclose(spacingMm, 0.25, rtol=1e-6)
    else:  # isotropic, the finest that keeps the grid around the cylinder's bounds within its voxels
        finest = np.cbrt(8.0 * 50.0 * 8.0 / 500_000)
        assert np.ptp(spacingMm) < 1e-9 and finest <= spacingMm[0] < 1.2 * finest, spacingMm
        assert mask_KJI.size <= 500_000, mask_KJI.shape
    assert scene.GetNumberOfNodes() == nodesBefore  # the copy was converted in a scene of its own
    curve, = SegmentationCurves.curveFromSegment(node, segmentId, pointSpacingMm=5.0)
    points = mrml.curvePoints_World(curve)
    # The axis is x = 10, z = 3 (world); the curve runs along y, the cylinder's length but for its rounded ends.
    assert np.abs(points[:, [0, 2]] - [10.0, 3.0]).max() < 0.3
    assert np.ptp(points[:, 1]) == pytest.approx(50.0, abs=1.5)
    assert np.median(radii(curve)) == pytest.approx(4.0, abs=0.5)
    controlPoints = np.array([curve.GetNthControlPointPosition(i) for i in range(curve.GetNumberOfControlPoints())])
    assert np.linalg.norm(np.diff(controlPoints, axis=0), axis=1).max() <= 5.0 + 1e-6
    assert segmentationState(node) == before, "the input segmentation gained a representation"


def test_branches_give_one_curve_each_and_given_points_set_the_direction():
    scene = mrml.createScene()
    trunk = np.array([[5.0, 30.0, 30.0], [70.0, 30.0, 30.0]])
    side = np.array([[40.0, 30.0, 30.0], [60.0, 55.0, 30.0]])
    mask = tubeMask(trunk, 4.0, (76, 62, 62)) | tubeMask(side, 3.0, (76, 62, 62))
    ijkToRas = np.eye(4)
    node, ids = segmentationWith(scene, {"tree": mask}, ijkToRas)
    start_RAS = trunk[1, ::-1]  # the k = 70 end
    curves = SegmentationCurves.curveFromSegment(node, ids["tree"], fromPoint_RAS=start_RAS, branches=True)
    assert [curve.GetName() for curve in curves] == ["tree-centerline", "tree-centerline-branch1"]
    main = mrml.curvePoints_World(curves[0])
    assert main[0, 2] > main[-1, 2]  # from the given start (k = 70, RAS z = 70) down the trunk
    branch = curvePoints_KJI(curves[1], ijkToRas)
    assert distancesToAxis(branch, side, 3.0)[interior(branch, 8.0)].max() < 0.5


def test_a_label_array_gives_the_same_curve_as_its_segment():
    scene = mrml.createScene()
    axis = np.array([[5.0, 20.2, 20.7], [50.0, 22.0, 19.5]])
    labels = tubeMask(axis, 3.5, (56, 42, 42)).astype(np.uint8) * 7
    labels[:3, :3, :3] = 2
    ijkToRas = obliqueIjkToRas((0.6, 0.6, 0.9))
    curve, = SegmentationCurves.curvesFromLabelArray(scene, labels, ijkToRas, 7, name="iliac")
    node, ids = segmentationWith(scene, {"iliac": labels == 7}, ijkToRas)
    fromSegment, = SegmentationCurves.curveFromSegment(node, ids["iliac"])
    assert curve.GetName() == "iliac-centerline" and fromSegment.GetName() == "iliac-centerline_1"
    np.testing.assert_allclose(mrml.curvePoints_World(curve), mrml.curvePoints_World(fromSegment), atol=1e-6)
    with pytest.raises(CurvedSectionsError, match=r"no voxel has label 5 \(labels present: 2, 7\)"):
        SegmentationCurves.curvesFromLabelArray(scene, labels, ijkToRas, 5)


def test_bad_input_gives_one_clear_error_and_leaves_the_scene_as_it_was():
    scene = mrml.createScene()
    mask = tubeMask(np.array([[5.0, 15.0, 15.0], [40.0, 15.0, 15.0]]), 3.0, (46, 30, 30))
    node, ids = segmentationWith(scene, {"vessel": mask, "empty": np.zeros_like(mask),
                                         "dot": np.pad(np.ones((1, 1, 1), bool), ((3, 42), (3, 26), (3, 26)))},
                                 np.eye(4))
    empty = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "blank")
    farVolume = mrml.addVolumeFromArray(scene, np.zeros((10, 10, 10), np.int16),
                                        obliqueIjkToRas((1.0, 1.0, 1.0), 0.0, (500.0, 500.0, 500.0)), "far")
    before, segmentation = sceneState(scene), segmentationState(node)
    cases = [
        (lambda: SegmentationCurves.curveFromSegment(node, "vein"), r"has no segment 'vein' \(its segments: "
                                                                    r"'vessel', 'empty', 'dot'\)"),
        (lambda: SegmentationCurves.curveFromSegment(empty, "x"), "segmentation blank has no segments"),
        (lambda: SegmentationCurves.curveFromSegment(node, ids["empty"]), "segment 'empty' .* is empty"),
        (lambda: SegmentationCurves.curveFromSegment(node, "vessel", referenceVolumeNode=farVolume),
         "within the reference volume far"),
        (lambda: SegmentationCurves.curveFromSegment(node, "dot"), "fall on the same voxel"),
        (lambda: SegmentationCurves.curveFromSegment(node, "vessel", pointSpacingMm=0.0), "point spacing must be > 0"),
        (lambda: SegmentationCurves.curveFromSegment(node, "vessel", fromPoint_RAS=(15.0, 15.0, 100.0)),
         r"the start point \(--from\) is .* mm from the mask"),
        (lambda: SegmentationCurves.curveFromSegment(farVolume, "vessel"), "a segmentation node is needed"),
    ]
    for call, message in cases:
        with pytest.raises(CurvedSectionsError, match=message):
            call()
        assert sceneState(scene) == before, message
    assert segmentationState(node) == segmentation


def test_a_failure_while_the_curves_are_added_removes_those_already_added(monkeypatch):
    scene = mrml.createScene()
    trunk, side = np.array([[5.0, 30.0, 30.0], [70.0, 30.0, 30.0]]), np.array([[40.0, 30.0, 30.0], [60.0, 55.0, 30.0]])
    mask = tubeMask(trunk, 4.0, (76, 62, 62)) | tubeMask(side, 3.0, (76, 62, 62))
    node, ids = segmentationWith(scene, {"tree": mask}, np.eye(4))
    before = sceneState(scene)
    addCurve = CenterlineCurves.addCenterlineCurve
    made = []

    def failingSecond(*arguments, **options):
        if made:
            raise RuntimeError("disk full")
        made.append(addCurve(*arguments, **options))
        return made[-1]

    monkeypatch.setattr(CenterlineCurves, "addCenterlineCurve", failingSecond)
    with pytest.raises(RuntimeError, match="disk full"):
        SegmentationCurves.curveFromSegment(node, ids["tree"], branches=True)
    assert made and sceneState(scene) == before


def test_the_aorta_mask_as_a_segmentation_gives_the_command_lines_curve(real_data_dir):
    mask = Masks.readLabelMask(str(real_data_dir / "aorta.nii.gz"))
    scene = mrml.createScene()
    node, ids = segmentationWith(scene, {"aorta": mask.array_KJI}, mask.ijkToRas, "TotalSegmentator")
    curve, = SegmentationCurves.curveFromSegment(node, "aorta")
    cliCurve, _ = CenterlineCurves.curveFromSegmentation(mrml.createScene(), str(real_data_dir / "aorta.nii.gz"))
    np.testing.assert_allclose(mrml.curvePoints_World(curve), mrml.curvePoints_World(cliCurve), atol=1e-4)
    np.testing.assert_allclose(radii(curve), radii(cliCurve), atol=1e-6)
