"""Parent transforms of the volume and of the curve, linear and non-linear (grid, B-spline), in MRML.

The non-linear displacement fields are chosen so that the transforms represent them exactly:
d(x) = t + K (y z, x z, x y) is multilinear, which trilinear grid interpolation reproduces, and an
affine field is reproduced by cubic B-splines. The expected sample points are then known
analytically, and the sections are compared with sampling at those points, and with the phantom's
analytic anatomy displaced by the same field.
"""

import numpy as np
import pytest
import slicer
import vtk
from vtk.util import numpy_support

from conftest import arrayChecksum
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray
from CurvedSectionsLib.Phantom import sampleAnatomy
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous, sampleArray
from sectionKinds import assertSectionInvariants, boundaryCurves, computeSection, onSurface

MULTILINEAR_SHIFT_MM = np.array([4.0, -3.0, 5.0])
MULTILINEAR_K = 1e-3  # with the shift, displacements of 3 to 20 mm over the phantom
B_SPLINE_SHIFT_MM = np.array([3.0, -2.0, 5.0])
B_SPLINE_MATRIX = np.array([[0.03, 0.01, 0.0], [0.0, -0.02, 0.01], [0.005, 0.0, 0.02]])


def multilinearDisplacement(points):
    x, y, z = np.moveaxis(np.asarray(points, dtype=float), -1, 0)
    return MULTILINEAR_SHIFT_MM + MULTILINEAR_K * np.stack([y * z, x * z, x * y], axis=-1)


def affineDisplacement(points):
    return B_SPLINE_SHIFT_MM + np.asarray(points, dtype=float) @ B_SPLINE_MATRIX.T


def vectorImage(field, originMm, spacingMm, dimensions):
    """A vtkImageData of 3-vectors field(node position) on a regular grid."""
    k, j, i = np.meshgrid(*[np.arange(n) for n in dimensions[::-1]], indexing="ij")
    nodes = np.asarray(originMm, dtype=float) + np.stack([i, j, k], axis=-1) * spacingMm
    image = vtk.vtkImageData()
    image.SetDimensions(*dimensions)
    image.SetSpacing(spacingMm, spacingMm, spacingMm)
    image.SetOrigin(*originMm)
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(field(nodes).reshape(-1, 3), deep=True))
    return image


def gridTransformNode(scene, fromParent=True):
    """Grid transform of the multilinear field over +-250 mm (covers the phantom and its sections)."""
    transform = slicer.vtkOrientedGridTransform()
    transform.SetDisplacementGridData(vectorImage(multilinearDisplacement, [-250.0] * 3, 10.0, (51, 51, 51)))
    transform.SetInterpolationModeToLinear()
    node = scene.AddNewNodeByClass("vtkMRMLGridTransformNode", "warp")
    if fromParent:
        node.SetAndObserveTransformFromParent(transform)
    else:
        node.SetAndObserveTransformToParent(transform)
    return node


def bSplineTransformNode(scene):
    transform = slicer.vtkOrientedBSplineTransform()
    transform.SetCoefficientData(vectorImage(affineDisplacement, [-400.0] * 3, 25.0, (33, 33, 33)))
    node = scene.AddNewNodeByClass("vtkMRMLBSplineTransformNode", "bspline")
    node.SetAndObserveTransformFromParent(transform)
    return node


def rigidMatrix():
    angle = np.deg2rad(25)
    matrix = np.eye(4)
    matrix[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    matrix[:3, 3] = [8.0, -5.0, 12.0]
    return matrix


def linearTransformNode(scene, matrix):
    node = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode", "rigid")
    node.SetMatrixTransformToParent(slicer.util.vtkMatrixFromArray(matrix))
    return node


def fixedPointInverse(displacement, world, iterations=60):
    """Local points l with l + displacement(l) = world (a contraction for these small fields)."""
    local = np.array(world, dtype=float)
    for _ in range(iterations):
        local = world - displacement(local)
    return local


# Each case: how to put the volume under its transform, and the analytic world-to-local map.
def underGridFromParent(scene, volume):
    volume.SetAndObserveTransformNodeID(gridTransformNode(scene).GetID())
    return lambda world: world + multilinearDisplacement(world)


def underGridToParent(scene, volume):
    volume.SetAndObserveTransformNodeID(gridTransformNode(scene, fromParent=False).GetID())
    return lambda world: fixedPointInverse(multilinearDisplacement, world)


def underBSpline(scene, volume):
    volume.SetAndObserveTransformNodeID(bSplineTransformNode(scene).GetID())
    return lambda world: world + affineDisplacement(world)


def underGridBelowARigidTransform(scene, volume):
    rigid = rigidMatrix()
    grid = gridTransformNode(scene)
    grid.SetAndObserveTransformNodeID(linearTransformNode(scene, rigid).GetID())
    volume.SetAndObserveTransformNodeID(grid.GetID())
    worldToParent = np.linalg.inv(rigid)

    def worldToLocal(world):
        parent = applyHomogeneous(worldToParent, world)
        return parent + multilinearDisplacement(parent)
    return worldToLocal


NON_LINEAR_CASES = {
    "grid transform from parent": (underGridFromParent, 1e-3),
    # Stored toward the parent, the grid is inverted iteratively by VTK (to about 0.01 mm).
    "grid transform to parent": (underGridToParent, 3.0),
    "B-spline transform": (underBSpline, 1e-3),
    "grid transform under a rigid one": (underGridBelowARigidTransform, 1e-3),
}


@pytest.mark.parametrize("case", NON_LINEAR_CASES)
def test_volume_under_a_non_linear_transform_is_resampled_through_it(
        case, section_kind, a_scene, a_small_phantom, an_aorta_curve_node):
    phantom = a_small_phantom
    volume = addVolumeFromArray(a_scene, phantom.array_KJI, phantom.ijkToRas, "warped phantom")
    placeVolume, toleranceHu = NON_LINEAR_CASES[case]
    worldToLocal = placeVolume(a_scene, volume)
    assert not volume.GetParentTransformNode().IsTransformToWorldLinear()
    result = computeSection(section_kind, a_scene, volume, [an_aorta_curve_node], stepMm=1.5, halfWidthMm=20)
    assertSectionInvariants(result, volume)

    inside = result.insideMask
    local_RAS = worldToLocal(result.mapping_RAS[inside])
    expected, expectedInside = sampleArray(phantom.array_KJI, applyHomogeneous(phantom.rasToIjk, local_RAS), "linear",
                                           fillValue=phantom.airHu)
    assert inside.sum() > 0.9 * onSurface(result).sum() and expectedInside.all()
    np.testing.assert_allclose(result.image[inside], expected, atol=toleranceHu)
    # The image shows the displaced anatomy; ignoring the transform would show the undisplaced one.
    displacedError = np.abs(result.image[inside] - sampleAnatomy(local_RAS))
    undisplacedError = np.abs(result.image[inside] - sampleAnatomy(result.mapping_RAS[inside]))
    assert np.median(displacedError) < 2.0 and np.percentile(displacedError, 99) < 120.0
    assert np.percentile(undisplacedError, 95) > 150.0


def distancesToPolyline(points, polyline):
    a, b = polyline[:-1], polyline[1:]
    fractions = np.clip(np.einsum("psx,sx->ps", points[:, None] - a, b - a) / np.sum((b - a) ** 2, axis=1), 0, 1)
    return np.linalg.norm(points[:, None] - (a + fractions[..., None] * (b - a)), axis=-1).min(axis=1)


def test_volume_and_curve_under_linear_transforms_are_sampled_where_slicer_shows_them(
        section_kind, a_scene, a_small_phantom, an_aorta_curve_node):
    phantom = a_small_phantom
    volume = addVolumeFromArray(a_scene, phantom.array_KJI, phantom.ijkToRas, "moved phantom")
    volumeMatrix = rigidMatrix()
    volumeMatrix[:3, :3] = volumeMatrix[:3, :3] @ np.diag([1.1, 0.9, 1.05])  # scaled as well
    volume.SetAndObserveTransformNodeID(linearTransformNode(a_scene, volumeMatrix).GetID())
    curveMatrix = np.linalg.inv(rigidMatrix())
    curveMatrix[:3, 3] += [3.0, 2.0, -4.0]
    an_aorta_curve_node.SetAndObserveTransformNodeID(linearTransformNode(a_scene, curveMatrix).GetID())
    curves = boundaryCurves(section_kind, a_scene, [an_aorta_curve_node], halfWidthMm=20)
    result = computeSection(section_kind, a_scene, volume, curves, stepMm=1.5, halfWidthMm=20)
    assertSectionInvariants(result, volume)

    inside = result.insideMask
    local_RAS = applyHomogeneous(np.linalg.inv(volumeMatrix), result.mapping_RAS[inside])
    expected, expectedInside = sampleArray(phantom.array_KJI, applyHomogeneous(phantom.rasToIjk, local_RAS), "linear",
                                           fillValue=phantom.airHu)
    assert inside.sum() > 0.5 * onSurface(result).sum() and expectedInside.all()
    np.testing.assert_allclose(result.image[inside], expected, atol=1e-3)
    # The surface runs along the curve where Slicer shows it: its control points moved by their transform.
    curve_World = applyHomogeneous(curveMatrix, numpy_support.vtk_to_numpy(
        an_aorta_curve_node.GetCurvePoints().GetData()).astype(float))
    alongCurve = result.grid.directrix_RAS if section_kind == "ruled" else result.grid.points_RAS[result.grid.curveRows[1]]
    assert distancesToPolyline(alongCurve, curve_World).max() < 1e-4
    assert distancesToPolyline(applyHomogeneous(curveMatrix, phantom.aortaControlPoints_RAS), curve_World).max() < 1e-4


def test_world_to_ijk_points_keep_nan_points_nan_and_their_shape(a_scene, a_small_phantom):
    volume = addVolumeFromArray(a_scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    points = np.array([[[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan]], [[10.0, -20.0, 30.0], [1.0, np.nan, 2.0]]])
    for transformed in (False, True):
        if transformed:
            underGridFromParent(a_scene, volume)
        ijk = mrml.worldToIjkPoints(volume, points)
        assert ijk.shape == points.shape
        finite = np.all(np.isfinite(points), axis=-1)
        assert np.array_equal(np.all(np.isfinite(ijk), axis=-1), finite)
        expectedLocal = points[finite] + (multilinearDisplacement(points[finite]) if transformed else 0.0)
        np.testing.assert_allclose(ijk[finite], applyHomogeneous(a_small_phantom.rasToIjk, expectedLocal), atol=1e-9)


def test_linear_parent_transforms_keep_the_single_matrix_path(a_scene, a_small_phantom):
    volume = addVolumeFromArray(a_scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    volume.SetAndObserveTransformNodeID(linearTransformNode(a_scene, rigidMatrix()).GetID())
    points = np.random.default_rng(1).uniform(-100, 100, size=(7, 5, 3))
    np.testing.assert_array_equal(mrml.worldToIjkPoints(volume, points),
                                  applyHomogeneous(mrml.worldToIjkMatrix(volume), points))


def test_resampling_through_a_non_linear_transform_leaves_volume_and_transform_untouched(
        a_scene, a_small_phantom, an_aorta_curve_node):
    volume = addVolumeFromArray(a_scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    underGridFromParent(a_scene, volume)
    grid = volume.GetParentTransformNode().GetTransformFromParent().GetDisplacementGrid()
    before = (arrayChecksum(slicer.util.arrayFromVolume(volume)),
              arrayChecksum(numpy_support.vtk_to_numpy(grid.GetPointData().GetScalars())))
    computeSection("ruled", a_scene, volume, [an_aorta_curve_node], stepMm=2.0)
    assert before == (arrayChecksum(slicer.util.arrayFromVolume(volume)),
                      arrayChecksum(numpy_support.vtk_to_numpy(grid.GetPointData().GetScalars())))


def test_curve_under_a_non_linear_transform_is_used_as_slicer_shows_it_in_world_coordinates(
        section_kind, a_scene, a_phantom_volume_node):
    controlPoints_local = np.array([[-40.0, 10.0, -60.0], [-10.0, 30.0, -20.0], [20.0, 5.0, 10.0], [45.0, -20.0, 40.0]])
    curve = addCurve(a_scene, controlPoints_local, "warped curve")
    curve.SetAndObserveTransformNodeID(gridTransformNode(a_scene, fromParent=False).GetID())  # local -> world: l + d(l)
    curve_local = numpy_support.vtk_to_numpy(curve.GetCurvePoints().GetData()).astype(float)
    expected_World = curve_local + multilinearDisplacement(curve_local)
    np.testing.assert_allclose(mrml.curvePoints_World(curve), expected_World, atol=1e-4)

    curves = boundaryCurves(section_kind, a_scene, [curve], halfWidthMm=10)  # free-form: under the same transform
    result = computeSection(section_kind, a_scene, a_phantom_volume_node, curves, stepMm=1.0, halfWidthMm=10)
    assertSectionInvariants(result, a_phantom_volume_node)
    firstControlPoint_World = controlPoints_local[0] + multilinearDisplacement(controlPoints_local[0])
    worldLengthMm = np.linalg.norm(np.diff(expected_World, axis=0), axis=1).sum()
    if section_kind == "ruled":
        # Column 0 is the curve's first point; its row is where the directrix is in that column.
        row = result.grid.directrixRows[0]
        assert row == pytest.approx(round(row), abs=1e-9)
        np.testing.assert_allclose(result.mapping_RAS[int(round(row)), 0], firstControlPoint_World, atol=1e-4)
        assert result.curveLengthMm == pytest.approx(worldLengthMm, rel=1e-6)
    else:
        # The surface passes through the curve in world coordinates (its mesh row v = 1), from its first point;
        # the derived curves beside it are warped alike, and the flattening keeps its distances.
        middle = result.grid.points_RAS[result.grid.curveRows[1]]
        np.testing.assert_allclose(middle[0], firstControlPoint_World, atol=1e-4)
        assert distancesToPolyline(middle, expected_World).max() < 1e-4
        assert result.surface.curves[1].lengthMm == pytest.approx(worldLengthMm, rel=1e-6)
        assert result.surface.reversedFlags == [False, False, False]
        # Across the lines they are not: the derived curves make a saddle, stretched there by up to 16 %.
        assert np.nanmax(result.distortion[..., 2]) > 1.1
    assert np.linalg.norm(expected_World - curve_local, axis=1).max() > 2.0  # the transform does move the curve


def test_a_free_form_section_follows_a_change_of_the_non_linear_transform_under_its_volume(
        a_scene, a_small_phantom):
    # Its surface and texture are reused while nothing they depend on changes; the transform counts.
    from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters

    volume = addVolumeFromArray(a_scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    underGridFromParent(a_scene, volume)
    curves = [addCurve(a_scene, [[-40.0, 20, z], [0, 25, z], [40, 20, z]]) for z in (-50.0, 50.0)]
    logic = SectionLogic(a_scene)
    parameters = FreeformSectionParameters(stepMm=2.0)
    first = logic.computeFreeformSection(volume, curves, parameters)
    firstTexture = first.texture.copy()
    grid = volume.GetParentTransformNode().GetTransformFromParent().GetDisplacementGrid()
    displacements = numpy_support.vtk_to_numpy(grid.GetPointData().GetScalars()).reshape(51, 51, 51, 3)
    displacements[:, :, 28:] += 8.0  # only where x > 30 mm: the geometry probed near the origin stays
    grid.GetPointData().GetScalars().Modified()
    again = logic.computeFreeformSection(volume, curves, parameters, first.outputs)
    fresh = SectionLogic(a_scene).computeFreeformSection(volume, curves, parameters)
    assert not np.array_equal(again.texture, firstTexture)
    np.testing.assert_array_equal(again.texture, fresh.texture)
    np.testing.assert_array_equal(again.image, fresh.image)
