"""A rotated ruling's fast paths (performance issue 8) give the former results, compiled or not.

With a rotated ruling the directrix runs up and down the image and some pixels are off the surface: the grid
masks them (NaN points), the sampler leaves them out, the mesh clamps their points to the surface's edge and
leaves out the quads touching them. The functions below are copies of the implementations these fast paths
replaced (RuledSurface.ruledSurfaceGrid's row fill, RuledSurfaceGrid.surfacePointsClamped_RAS,
MrmlAdapters.gridPolyData's cells, Sampling.sampleRuledGrid's masking after sampling every pixel): masks and
cells must equal theirs exactly, points to 1e-9 of their magnitude (NaN where theirs are NaN) and the image to
1e-6 of its value range, on the compiled kernels and on the numpy path, for many rotations, curve directions,
sections partly outside the volume, short and long curves.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vtk.util import numpy_support

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml import MrmlAdapters
from CurvedSectionsLib.geometry import RuledSurface
from CurvedSectionsLib.sampling import Sampling
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene, gridPolyData

LIBRARY_PARENT = Path(__file__).resolve().parents[1] / "CurvedSections"
ROTATIONS_DEG = (0.0, 10.0, 45.0, -60.0, 89.0)
PATHS = ("compiled", "numpy")


# --- The former implementations -------------------------------------------------------------------------------

def referenceGrid(curvePoints_RAS, stepMm, halfWidthMm, rotationDeg):
    """(points_RAS, onSurface) as ruledSurfaceGrid filled them before (numpy, one block)."""
    unrolled = RuledSurface.unrollDirectrix(curvePoints_RAS, RuledSurface.directrixFrame(curvePoints_RAS, stepMm),
                                            stepMm, rotationDeg)
    rows, columns, firstRow = RuledSurface.ruledGridShape(unrolled.flattenedLengthMm, unrolled.minHeightMm,
                                                          unrolled.maxHeightMm, halfWidthMm, stepMm)
    columnHeightsMm = unrolled.columnHeightsMm
    rowOffsetsMm = (firstRow + np.arange(rows)) * float(stepMm)
    widthLimitMm = halfWidthMm + 1e-9 * max(1.0, halfWidthMm)
    ruling = unrolled.ruling_RAS
    columnOrigins = unrolled.columnDirectrix_RAS + np.outer(firstRow * float(stepMm) - columnHeightsMm, ruling)
    rowStepTiled = np.tile(float(stepMm) * ruling, columns)
    offsetsMm = rowOffsetsMm[:, np.newaxis] - columnHeightsMm[np.newaxis, :]
    onSurface = np.abs(offsetsMm) <= widthLimitMm
    block = np.arange(rows, dtype=float)[:, np.newaxis] * rowStepTiled
    block += columnOrigins.reshape(-1)
    points = block.reshape(rows, columns, 3)
    np.copyto(points, np.nan, where=~onSurface[..., np.newaxis])
    return points, onSurface


def referenceClampedPoints(grid):
    """RuledSurfaceGrid.surfacePointsClamped_RAS as it was."""
    if grid.onSurface.all():
        return grid.points_RAS
    rows = np.arange(grid.shape[0])[:, np.newaxis]
    offsetsMm = (rows - grid.directrixRows[np.newaxis, :]) * grid.stepMm
    np.clip(offsetsMm, -grid.halfWidthMm, grid.halfWidthMm, out=offsetsMm)
    rowCount, columnCount = grid.shape
    clamped = np.repeat(offsetsMm, 3, axis=1)
    np.multiply(clamped, np.tile(grid.ruling_RAS, columnCount), out=clamped)
    np.add(clamped, grid.directrix_RAS.reshape(-1), out=clamped)
    return clamped.reshape(rowCount, columnCount, 3)


def referenceConnectivity(valid):
    """gridPolyData's triangles as they were: the full grid's connectivity rows of the valid quads."""
    rows, columns = valid.shape
    index = np.arange(rows * columns, dtype=np.int32).reshape(rows, columns)[:-1, :-1]
    connectivity = np.empty((max(rows - 1, 0), max(columns - 1, 0), 6), np.int32)
    for corner, offset in enumerate((0, 1, columns + 1, 0, columns + 1, columns)):
        np.add(index, offset, out=connectivity[..., corner])
    connectivity = connectivity.reshape(-1, 6)
    if valid.all():
        return connectivity
    quadValid = (valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, 1:] & valid[1:, :-1]).ravel()
    return connectivity[quadValid]


def referenceSampleRuledGrid(array, origins, rowStep, rows, interpolation, fill, outputDtype, valid):
    """sampleRuledGrid as it was: every pixel sampled, then the invalid ones masked."""
    values, inside = Sampling.sampleRuledGrid(array, origins, rowStep, rows, interpolation, fill, outputDtype)
    if valid is not None and not valid.all():
        inside &= valid
        np.copyto(values, np.full(1, fill, values.dtype)[0], where=~valid, casting="unsafe")
    return values, inside


# --- Helpers -----------------------------------------------------------------------------------------------------

@pytest.fixture(params=PATHS)
def path(request, monkeypatch):
    """Runs a test on the compiled kernels and on the numpy path."""
    compiled = request.param == "compiled"
    if compiled and not Backend.available():
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    MrmlAdapters.clearTriangleCaches()  # cells made on this path only
    with Backend.compiledKernels(compiled):
        assert (Backend.surfaceKernels() is not None) == compiled
        yield request.param
    MrmlAdapters.clearTriangleCaches()


def assertIdentical(actual, expected):
    """The same type and shape; integers and masks equal, floats NaN where expected is NaN, elsewhere within 1e-9
    (float64: points) or 1e-6 (float32: sampled values) of the largest magnitude expected."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.dtype == expected.dtype and actual.shape == expected.shape
    if actual.dtype.kind != "f":
        np.testing.assert_array_equal(actual, expected)
        return
    finite = np.isfinite(expected)
    scale = max(1.0, float(np.abs(expected[finite]).max())) if finite.any() else 1.0
    relative = 1e-6 if actual.dtype == np.float32 else 1e-9
    np.testing.assert_allclose(actual, expected, rtol=0, atol=relative * scale)


def meshArrays(modelNode):
    polyData = modelNode.GetPolyData()
    cells = polyData.GetPolys()
    return (numpy_support.vtk_to_numpy(polyData.GetPoints().GetData()),
            numpy_support.vtk_to_numpy(cells.GetConnectivityArray()),
            numpy_support.vtk_to_numpy(cells.GetOffsetsArray()))


def helix_RAS(turns=0.8, count=15):
    angles = np.linspace(0.0, 2 * np.pi * turns, count)
    return np.column_stack([60 + 35 * np.cos(angles), 70 + 35 * np.sin(angles), np.linspace(25, 105, count)])


def arc_RAS(lengthMm=120.0, radiusMm=50.0, count=11, centre=(64.0, 64.0, 64.0)):
    angles = np.linspace(0, lengthMm / radiusMm, count) - lengthMm / radiusMm / 2
    return np.column_stack([centre[0] + radiusMm * np.sin(angles), centre[1] - radiusMm * np.cos(angles) + 20,
                            np.full(count, centre[2]) + 8 * np.sin(3 * angles)])


CURVES = {
    "arc": arc_RAS(),
    "arc reversed": arc_RAS()[::-1].copy(),
    "helix (3D)": helix_RAS(),
    "helix reversed": helix_RAS()[::-1].copy(),
    "sagittal, descending": np.column_stack([np.full(8, 70.0), np.linspace(20, 110, 8),
                                             np.linspace(110, 30, 8) + 6 * np.sin(np.linspace(0, 3, 8))]),
    "partly outside": arc_RAS(centre=(95.0, 64.0, 118.0)),
    "short": np.array([[60.0, 60.0, 60.0], [63.0, 61.5, 60.5], [66.0, 64.0, 61.0]]),
    "long zigzag": np.column_stack([np.linspace(5, 125, 25), 64 + 40 * (np.arange(25) % 2 - 0.5),
                                    60 + 10 * np.cos(np.arange(25))]),
}


@pytest.fixture(scope="module")
def a_random_ct():
    """A random int16 CT of 64^3 voxels of 2 mm, slightly oblique (a general world-to-voxel matrix)."""
    array = np.random.default_rng(8).integers(-1024, 3072, size=(64, 60, 66), dtype=np.int16)
    angle = np.deg2rad(7.0)
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
                                 [0.0, 0.0, 1.0]]) @ np.diag([2.0, 2.1, 1.9])
    ijkToRas[:3, 3] = [3.0, -4.0, 2.5]
    return array, ijkToRas


# --- The logic, end to end ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("curveName", list(CURVES))
def test_rotated_ruled_sections_are_the_same_bit_for_bit(path, curveName, a_random_ct):
    scene = createScene()
    array, ijkToRas = a_random_ct
    volumeNode = addVolumeFromArray(scene, array, ijkToRas, "ct")
    curveNode = addCurve(scene, CURVES[curveName], curveName)
    logic = SectionLogic(scene)
    outputs = None
    checkedMasked = 0
    for rotationDeg in ROTATIONS_DEG:
        for interpolation, stepMm, halfWidthMm in (("linear", 0.7, 22.0), ("nearest", 1.3, 9.5)):
            parameters = RuledSectionParameters(rotationDeg=rotationDeg, halfWidthMm=halfWidthMm, stepMm=stepMm,
                                                interpolation=interpolation)
            result = logic.computeRuledSection(volumeNode, curveNode, parameters, outputs)
            outputs = result.outputs  # reused, as an interactive update does
            grid = result.grid
            curvePoints = MrmlAdapters.curvePoints_World(curveNode)
            points, onSurface = referenceGrid(curvePoints, stepMm, halfWidthMm, rotationDeg)
            assertIdentical(grid.points_RAS, points)
            assertIdentical(grid.onSurface, onSurface)

            worldToIjk = MrmlAdapters.worldToIjkMatrix(volumeNode)
            origins_RAS, rowStep_RAS = grid.rowTranslates_RAS()
            values, inside = referenceSampleRuledGrid(
                array, Sampling.applyHomogeneous(worldToIjk, origins_RAS), worldToIjk[:3, :3] @ rowStep_RAS,
                grid.shape[0], interpolation, MrmlAdapters.fillValue(volumeNode), np.float32, onSurface)
            assertIdentical(result.image, values)
            assertIdentical(result.insideMask, inside)

            meshPoints, connectivity, offsets = meshArrays(outputs.surfaceModelNode)
            assertIdentical(meshPoints, referenceClampedPoints(grid).reshape(-1, 3))
            expectedCells = referenceConnectivity(onSurface).reshape(-1)
            assertIdentical(connectivity, expectedCells)
            assertIdentical(offsets, np.arange(0, expectedCells.size + 1, 3, dtype=np.int32))
            checkedMasked += not onSurface.all()
    assert checkedMasked >= 4  # the rotated rulings did mask pixels


# --- Each stage on its own ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("rotationDeg", ROTATIONS_DEG)
def test_grid_and_clamped_points_match_the_former_code(path, rotationDeg):
    # Large enough for several row blocks on the sampling threads.
    curve = np.column_stack([np.linspace(0, 300, 40), 40 * np.sin(np.linspace(0, 4, 40)),
                             25 * np.cos(np.linspace(0, 3, 40))])
    for stepMm, halfWidthMm in ((0.5, 60.0), (0.37, 12.25), (2.0, 2.0)):
        grid = RuledSurface.ruledSurfaceGrid(curve, stepMm, halfWidthMm, rotationDeg)
        points, onSurface = referenceGrid(curve, stepMm, halfWidthMm, rotationDeg)
        assertIdentical(grid.points_RAS, points)
        assertIdentical(grid.onSurface, onSurface)
        assertIdentical(grid.surfacePointsClamped_RAS(), referenceClampedPoints(grid))


def test_mesh_cells_of_arbitrary_masks_match_the_former_code(path):
    rng = np.random.default_rng(3)
    for rows, columns, density in ((6, 9, 0.8), (1, 5, 1.0), (5, 1, 0.5), (2, 2, 1.0), (300, 241, 0.97),
                                   (401, 160, 0.5), (64, 64, 0.0)):
        points = rng.random((rows, columns, 3))
        scalars = rng.random((rows, columns)).astype(np.float32)
        valid = rng.random((rows, columns)) < density
        if valid.all() and rows * columns > 4:
            valid[rows // 2, columns // 2] = False
        polyData = gridPolyData(points, valid, scalars)
        expected = referenceConnectivity(valid).reshape(-1)
        cells = polyData.GetPolys()
        assertIdentical(numpy_support.vtk_to_numpy(cells.GetConnectivityArray()), expected)
        assertIdentical(numpy_support.vtk_to_numpy(cells.GetOffsetsArray()),
                        np.arange(0, expected.size + 1, 3, dtype=np.int32))
        assert polyData.GetNumberOfCells() == expected.size // 3
        # A mask in another memory layout (Fortran order) gives the same cells.
        assertIdentical(numpy_support.vtk_to_numpy(gridPolyData(points, np.asfortranarray(valid), scalars)
                                                   .GetPolys().GetConnectivityArray()), expected)


def test_mesh_cells_are_reused_while_the_mask_stays_the_same(path):
    rows, columns = 40, 30
    points = np.random.default_rng(0).random((rows, columns, 3))
    scalars = np.zeros((rows, columns), np.float32)
    valid = np.ones((rows, columns), bool)
    valid[:5, :7] = False
    first = gridPolyData(points, valid, scalars)
    again = gridPolyData(points + 1, valid.copy(), scalars)
    assert again.GetPolys() is first.GetPolys()
    other = valid.copy()
    other[-1, -1] = False
    changed = gridPolyData(points, other, scalars)
    assert changed.GetPolys() is not first.GetPolys()
    assertIdentical(numpy_support.vtk_to_numpy(changed.GetPolys().GetConnectivityArray()),
                    referenceConnectivity(other).reshape(-1))
    valid[:] = True  # changing the caller's mask afterwards changes no cached cells
    masked = valid.copy()
    masked[:5, :7] = False
    assertIdentical(numpy_support.vtk_to_numpy(gridPolyData(points, masked, scalars).GetPolys()
                                               .GetConnectivityArray()), referenceConnectivity(masked).reshape(-1))


@pytest.mark.parametrize("interpolation", ["nearest", "linear", "cubic"])
@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.float32, np.float64])
def test_masked_ruled_sampling_matches_sampling_every_pixel_then_masking(path, interpolation, dtype):
    rng = np.random.default_rng(5)
    array = (rng.random((30, 34, 38)) * 2000 - 500).astype(dtype)
    rows = 57
    origins = np.column_stack([np.linspace(-3, 40, 45), 17 + 9 * np.sin(np.linspace(0, 5, 45)),
                               np.full(45, -2.0)])
    rowStep = np.array([0.05, -0.08, 0.61])
    for valid in (rng.random((rows, 45)) < 0.7, np.ones((rows, 45), bool), np.zeros((rows, 45), bool),
                  np.abs(np.arange(rows)[:, None] - 28 - 15 * np.sin(np.arange(45) / 7)) < 17):
        for outputDtype in (np.float32, None):
            expected = referenceSampleRuledGrid(array, origins, rowStep, rows, interpolation, -7.5, outputDtype,
                                                valid)
            actual = Sampling.sampleRuledGrid(array, origins, rowStep, rows, interpolation, -7.5, outputDtype,
                                              valid=valid)
            for a, b in zip(actual, expected):
                assertIdentical(a, b)


def test_the_compiled_mesh_and_sampling_kernels_are_used():
    if not Backend.available():
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    array = np.full((8, 8, 8), 5, np.int16)
    plan = Sampling.samplingPlan(array, "linear", -1.0, np.float32)
    assert plan.compiled is not None
    valid = np.array([[True, False, True], [False, True, True]])
    values, inside = np.zeros((2, 3), np.float32), np.zeros((2, 3), bool)
    plan.compiled.sampleGrid(np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0]]), np.array([0.5, 0.0, 0.0]),
                             0, 2, 0, 3, values, inside, valid)
    np.testing.assert_array_equal(inside, valid)  # the masked pixels are not sampled: the fill, not inside
    np.testing.assert_array_equal(values, np.where(valid, 5.0, -1.0))
    kernels = Backend.surfaceKernels()
    for name in ("ruledGridRows", "clampedRulingRows", "validQuadCount", "validQuadTriangles"):
        assert hasattr(kernels, name)


def test_with_compiling_disabled_the_numpy_path_gives_the_same_section(tmp_path):
    """CURVED_SECTIONS_COMPILED=0 in a new process: the same grid, image and mesh as with the kernels on."""
    script = r"""
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from vtk.util import numpy_support
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml import MrmlAdapters
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
scene = MrmlAdapters.createScene()
array = np.random.default_rng(8).integers(-1024, 3072, size=(40, 40, 40), dtype=np.int16)
volume = MrmlAdapters.addVolumeFromArray(scene, array, np.diag([2.0, 2.0, 2.0, 1.0]), "ct")
angles = np.linspace(-1, 1, 9)
curve = MrmlAdapters.addCurve(scene, np.column_stack([40 + 30 * np.sin(angles), 30 - 30 * np.cos(angles) + 20,
                                                      40 + 5 * angles]), "arc")
parts = {}
for rotationDeg in (0.0, 10.0, -60.0):
    result = SectionLogic(scene).computeRuledSection(volume, curve, RuledSectionParameters(
        rotationDeg=rotationDeg, halfWidthMm=14.0, stepMm=0.8))
    polyData = result.outputs.surfaceModelNode.GetPolyData()
    for name, part in (("grid", result.grid.points_RAS), ("image", result.image), ("inside", result.insideMask),
                       ("meshPoints", numpy_support.vtk_to_numpy(polyData.GetPoints().GetData())),
                       ("cells", numpy_support.vtk_to_numpy(polyData.GetPolys().GetConnectivityArray()))):
        parts[f"{name} {rotationDeg}"] = np.array(part)
np.savez(sys.argv[2], **parts)
print(Backend.available())
"""
    sections = {}
    for setting in ("0", "1"):
        environment = dict(os.environ, CURVED_SECTIONS_COMPILED=setting)
        path = tmp_path / f"section{setting}.npz"
        output = subprocess.run([sys.executable, "-c", script, str(LIBRARY_PARENT), str(path)], capture_output=True,
                                text=True, env=environment, timeout=300, check=True).stdout.split()
        sections[setting] = (output[-1], dict(np.load(path)))
    assert sections["0"][0] == "False"
    if sections["1"][0] == "True":
        numpyParts, compiledParts = sections["0"][1], sections["1"][1]
        assert numpyParts.keys() == compiledParts.keys()
        for name in numpyParts:
            assertIdentical(compiledParts[name], numpyParts[name])


def test_mesh_buffers_are_reused_only_where_nothing_refers_to_them():
    first = MrmlAdapters.meshBuffer((1000, 3), np.float64)
    second = MrmlAdapters.meshBuffer((1000, 3), np.float64)
    assert not np.shares_memory(first, second)
    wrapped = numpy_support.numpy_to_vtk(first.reshape(-1, 3), deep=False)  # a VTK array using first's memory
    address = first.__array_interface__["data"][0]
    del first
    for _ in range(3):
        other = MrmlAdapters.meshBuffer((1000, 3), np.float64)
        assert other.__array_interface__["data"][0] != address and not np.shares_memory(other, second)
    del wrapped, other
    again = MrmlAdapters.meshBuffer((900, 3), np.float64)  # free now: reused (any free buffer large enough)
    assert again.flags.c_contiguous and again.shape == (900, 3) and again.dtype == np.float64
    huge = MrmlAdapters.meshBuffer((MrmlAdapters.MESH_BUFFER_MAX_BYTES // 8 + 1,), np.float64)
    assert huge.base is None  # too large to be kept: a plain array


def test_an_earlier_mesh_kept_by_the_caller_is_never_overwritten(path, a_random_ct):
    scene = createScene()
    array, ijkToRas = a_random_ct
    volumeNode = addVolumeFromArray(scene, array, ijkToRas, "ct")
    curveNode = addCurve(scene, CURVES["helix (3D)"], "helix")
    logic = SectionLogic(scene)
    result = logic.computeRuledSection(volumeNode, curveNode, RuledSectionParameters(rotationDeg=10.0,
                                                                                     halfWidthMm=15.0))
    kept = result.outputs.surfaceModelNode.GetPolyData()  # held here while later updates replace it
    keptPoints, keptCells, _ = (part.copy() for part in meshArrays(result.outputs.surfaceModelNode))
    for rotationDeg in (10.0, 10.5, -60.0, 45.0, 10.0, 11.0):
        logic.computeRuledSection(volumeNode, curveNode, RuledSectionParameters(rotationDeg=rotationDeg,
                                                                                halfWidthMm=15.0), result.outputs)
    assert result.outputs.surfaceModelNode.GetPolyData() is not kept
    assertIdentical(numpy_support.vtk_to_numpy(kept.GetPoints().GetData()), keptPoints)
    assertIdentical(numpy_support.vtk_to_numpy(kept.GetPolys().GetConnectivityArray()), keptCells)
