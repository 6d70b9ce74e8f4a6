"""The free-form update's fast paths against what they replace: sampling world points with the affine map
fused into the kernels (Sampling.sampleArrayWorld, the logic's _sampleVolume), the mesh grid and the fold check
of CoonsSurface (compiled where numba is installed, and their numpy paths), and output nodes that share the
result's arrays. Sampled values to the tolerance of reference/SamplingReference.py (points within round-off of
the footprint's edge left out where the compiled kernels map world points themselves), fold counts exactly, mesh
points to round-off."""

import dataclasses

import numpy as np
import pytest
import slicer
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.sampling import Interpolation, Sampling
from CurvedSectionsLib.sampling.CompiledPlan import CompiledPlan
from CurvedSectionsLib.sampling.PointSampling import evenTiles, walkInStrips
from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface, foldWarnings, turnedQuadCounts
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, SectionOutputs
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous, sampleArray, sampleArrayWorld, samplingPlan
from reference.SamplingReference import ambiguousPoints, assertSamplesAgree

# Infinite points make numpy's matrix product warn, as they did before.
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered in matmul:RuntimeWarning")
compiledOnly = pytest.mark.skipif(not Backend.available(),
                                  reason=f"compiled kernels unavailable: {Backend.unavailableReason()}")


@pytest.fixture(params=[(1, False), (2, False), (1, True), (2, True)],
                ids=["1 thread numpy", "2 threads numpy", "1 thread compiled", "2 threads compiled"])
def paths(request, monkeypatch):
    """Thread count, with the numpy paths or the compiled kernels (sampling and surface)."""
    count, compiled = request.param
    if compiled and not Backend.available():
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    previous = Threads.threadCount()
    Threads.setThreadCount(count)
    with Backend.compiledKernels(compiled):
        yield compiled
    Threads.setThreadCount(previous)


def assertIdentical(first, second):
    for a, b in zip(first, second):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)  # NaN equal to NaN; otherwise bit for bit


def assertSampledAlike(first, second, array, mode, ambiguous=None):
    """(values, inside) of two paths agree (assertSamplesAgree), colour values component by component."""
    (values, inside), (otherValues, otherInside) = first[:2], second[:2]
    if values.ndim == inside.ndim:
        assertSamplesAgree((values, inside), (otherValues, otherInside), array, mode, ambiguous)
        return
    for component in range(values.shape[-1]):
        assertSamplesAgree((values[..., component], inside), (otherValues[..., component], otherInside),
                           array[..., component], mode, ambiguous)


def obliqueMatrix(seed, shape_KJI):
    """A world-to-voxel matrix: a random rotation and scaling, the volume about 60 mm from the world origin."""
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = rotation * rng.uniform(0.3, 1.7, size=3)
    ijkToRas[:3, 3] = rng.uniform(-80.0, 80.0, size=3)
    return np.linalg.inv(ijkToRas), ijkToRas


def worldGrid(ijkToRas, shape_KJI, rows, columns, seed, acrossSlices=False):
    """(rows, columns, 3) world points over and around the volume, with NaN rows, NaN and infinite points and
    points on the border; acrossSlices: the grid's rows run along k (as a flattened image's may)."""
    rng = np.random.default_rng(seed)
    size = np.array(shape_KJI[::-1], float)
    along = np.linspace(-1.5, 1.0, columns)[np.newaxis, :, np.newaxis]
    down = np.linspace(-0.2, 1.2, rows)[:, np.newaxis, np.newaxis]
    first, second = (np.array([0.0, 0.0, 1.0]), np.array([0.7, 0.7, 0.0])) if acrossSlices else \
        (np.array([0.7, 0.7, 0.0]), np.array([0.0, 0.0, 1.0]))
    points_IJK = size * (0.3 + 0.8 * along * first + 0.6 * down * second) + rng.normal(0, 0.3, (rows, columns, 3))
    points_IJK[::7, ::5] = np.round(points_IJK[::7, ::5])  # voxel centres
    points_IJK[1::11, :, 0] = -0.5  # on the footprint's border
    points = applyHomogeneous(ijkToRas, points_IJK)
    points[3] = np.nan  # a row off the surface
    points[::13, ::3] = np.nan
    points[5::17, 2::19] = np.inf
    return points


def randomVolume(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    if dtype == np.bool_:
        return rng.random(shape) > 0.5
    low, high = (0, 255) if np.dtype(dtype).kind == "u" else (-1000, 2000)
    return (rng.random(shape) * (high - low) + low).astype(dtype)


# --- Sampling world points ----------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(3, 4), (1,), (5, 6, 7), (2, 1, 3), (0, 4)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64])
def test_apply_homogeneous_maps_points_as_the_homogeneous_product(shape, dtype):
    rng = np.random.default_rng(len(shape))
    matrix = np.eye(4)
    matrix[:3] = rng.normal(size=(3, 4)) * [1, 1, 1, 50]
    points = (rng.normal(size=shape + (3,)) * 100).astype(dtype)
    homogeneous = np.concatenate([points.astype(float), np.ones(shape + (1,))], axis=-1)
    expected = np.einsum("ij,...j->...i", matrix, homogeneous)[..., :3]
    result = applyHomogeneous(matrix, points)
    assert result.shape == expected.shape and result.dtype == np.result_type(points, matrix)
    np.testing.assert_allclose(result, expected, rtol=1e-12, atol=1e-9)
    point = points.reshape(-1, 3)[0] if points.size else np.ones(3, dtype)  # a single point (3,)
    np.testing.assert_allclose(applyHomogeneous(matrix, point), matrix[:3, :3] @ point + matrix[:3, 3], rtol=1e-12,
                               atol=1e-9)
    np.testing.assert_allclose(applyHomogeneous(np.linalg.inv(matrix), result), points, rtol=1e-9, atol=1e-9)


LINEAR_CASES = [(np.int16, np.float32), (np.uint8, np.float32), (np.float32, np.float32), (np.float64, np.float64),
                (np.bool_, np.float32), (np.int32, np.float64)]
NEAREST_CASES = [(np.int16, np.float32), (np.int16, None), (np.uint8, None), (np.int64, None), (np.float64, np.float64)]


@pytest.mark.parametrize("mode,dtype,outputDtype", [("linear", *case) for case in LINEAR_CASES]
                         + [("nearest", *case) for case in NEAREST_CASES] + [("cubic", np.int16, np.float32)])
@pytest.mark.parametrize("acrossSlices", [False, True], ids=["rows within slices", "rows across slices"])
def test_sampling_world_points_agrees_with_sampling_their_voxel_coordinates(
        paths, monkeypatch, mode, dtype, outputDtype, acrossSlices):
    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", 700)  # many tiles, on both threads
    shape = (9, 11, 13)
    array = randomVolume(shape, dtype)
    worldToIjk, ijkToRas = obliqueMatrix(int(acrossSlices), shape)
    points = worldGrid(ijkToRas, shape, 41, 47, seed=3, acrossSlices=acrossSlices)
    fill = 0 if np.dtype(dtype).kind in "ub" else -7
    voxelPoints = applyHomogeneous(worldToIjk, points)
    ambiguous = ambiguousPoints(voxelPoints, shape, mode)
    expected = sampleArray(array, voxelPoints, mode, fill, outputDtype)
    assertSamplesAgree(sampleArrayWorld(array, points, worldToIjk, mode, fill, outputDtype), expected, array, mode,
                       ambiguous)
    for select in (np.s_[:, :1], np.s_[:, ::2], np.s_[0, :1]):  # other shapes and layouts
        flat = points[select]
        assertSamplesAgree(sampleArrayWorld(array, flat, worldToIjk, mode, fill, outputDtype),
                           sampleArray(array, applyHomogeneous(worldToIjk, flat), mode, fill, outputDtype), array,
                           mode, ambiguous[select])
    assertSamplesAgree(sampleArrayWorld(array, points.reshape(-1, 3), worldToIjk, mode, fill, outputDtype),
                       [part.reshape(-1) for part in expected], array, mode, ambiguous.reshape(-1))
    values, inside = expected
    assert inside.any() and not inside.all() and not inside[3].any()
    if paths:  # the compiled kernels against the numpy path
        with Backend.compiledKernels(False):
            assertSamplesAgree(sampleArrayWorld(array, points, worldToIjk, mode, fill, outputDtype), expected, array,
                               mode, ambiguous)


@compiledOnly
def test_sampling_world_points_runs_the_compiled_world_kernel(monkeypatch):
    """sampleArrayWorld hands the world points and the matrix to the compiled kernel (no array of voxel
    coordinates), whose values agree with sampling the voxel coordinates numpy maps."""
    used = []
    original = CompiledPlan.sampleWorldTile
    monkeypatch.setattr(CompiledPlan, "sampleWorldTile", lambda self, *args: used.append(1) or original(self, *args))
    array = randomVolume((6, 7, 8), np.int16)
    worldToIjk, ijkToRas = obliqueMatrix(1, array.shape)
    points = worldGrid(ijkToRas, array.shape, 20, 40, seed=1)
    voxelPoints = applyHomogeneous(worldToIjk, points)
    assertSamplesAgree(sampleArrayWorld(array, points, worldToIjk), sampleArray(array, voxelPoints), array, "linear",
                       ambiguousPoints(voxelPoints, array.shape, "linear"))
    assert used


def test_tiles_of_equal_sizes_cover_every_index_once():
    for count in (0, 1, 2, 5, 33, 513):
        for tileCount in (1, 2, 3, 4, 7, 600):
            tiles = evenTiles(count, tileCount, lambda first, end: (first, end))
            assert len(tiles) == min(tileCount, count)
            assert [index for first, end in tiles for index in range(first, end)] == list(range(count))
            sizes = [end - first for first, end in tiles]
            assert not sizes or max(sizes) - min(sizes) <= 1


@pytest.mark.parametrize("threads,chunkPoints", [(1, 100), (2, 100), (3, 100), (3, 1000), (4, 32768)])
@pytest.mark.parametrize("acrossSlices", [False, True], ids=["row tiles", "strip tiles"])
@pytest.mark.parametrize("mode", ["linear", "nearest"])
def test_sampling_world_points_in_tiles_of_odd_sizes_agrees_with_sampling_their_voxel_coordinates(
        monkeypatch, threads, chunkPoints, acrossSlices, mode):
    """Tiles split among 1 to 4 threads (two a thread, of at least CHUNK_POINTS points): odd counts of rows and
    strips, a last strip narrower than STRIP_COLUMNS, fewer rows or strips than tiles."""
    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", chunkPoints)
    previous = Threads.threadCount()
    Threads.setThreadCount(threads)
    try:
        shape = (9, 11, 13)
        array = randomVolume(shape, np.int16)
        worldToIjk, ijkToRas = obliqueMatrix(int(acrossSlices), shape)
        for rows, columns in ((37, 53), (4, 35), (5, 1201), (41, 2)):
            points = worldGrid(ijkToRas, shape, rows, columns, seed=rows, acrossSlices=acrossSlices)
            voxelPoints = applyHomogeneous(worldToIjk, points)
            assertSamplesAgree(sampleArrayWorld(array, points, worldToIjk, mode, -7),
                               sampleArray(array, voxelPoints, mode, -7), array, mode,
                               ambiguousPoints(voxelPoints, shape, mode))
    finally:
        Threads.setThreadCount(previous)


def test_grids_whose_rows_cross_the_slices_are_walked_in_strips_of_columns():
    shape = (50, 60, 70)
    worldToIjk, ijkToRas = obliqueMatrix(0, shape)
    strides = samplingPlan(np.zeros(shape, np.int16), "linear", 0.0, np.float32).strides
    within = worldGrid(ijkToRas, shape, 40, 50, seed=0)
    across = worldGrid(ijkToRas, shape, 40, 50, seed=0, acrossSlices=True)
    assert not walkInStrips(within, worldToIjk, strides)
    assert walkInStrips(across, worldToIjk, strides)
    assert not walkInStrips(np.full((40, 50, 3), np.nan), worldToIjk, strides)
    assert not walkInStrips(across[:, :20], worldToIjk, strides)  # too narrow for strips


# --- The logic's sampling: transforms, colour volumes, label maps, slabs ------------------------

def presentSampleVolume(volumeNode, volumeArray, points_RAS, interpolation, parameters=None):
    """SectionLogic._sampleVolume as it was: voxel coordinates through worldToIjkPoints, then sampleArray
    per component (slabs left out)."""
    labelmap = mrml.isLabelmap(volumeNode)
    interpolation = "nearest" if labelmap else interpolation
    vector = volumeArray.ndim == 4
    dtype = volumeArray.dtype if (labelmap or vector) else np.float32
    fill = mrml.fillValue(volumeNode)
    points_IJK = mrml.worldToIjkPoints(volumeNode, points_RAS)
    if vector:
        perComponent = [sampleArray(volumeArray[..., c], points_IJK, interpolation, fill, outputDtype=dtype)
                        for c in range(volumeArray.shape[-1])]
        return np.stack([v for v, _ in perComponent], axis=-1), perComponent[0][1], interpolation
    return (*sampleArray(volumeArray, points_IJK, interpolation, fill, outputDtype=dtype), interpolation)


def rigidTransformNode(scene):
    angle = np.deg2rad(25)
    matrix = np.eye(4)
    matrix[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0.3], [0, -0.3, 1]]
    matrix[:3, 3] = [8.0, -5.0, 12.0]
    node = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode", "rigid")
    node.SetMatrixTransformToParent(slicer.util.vtkMatrixFromArray(matrix))
    return node


def gridTransformNode(scene):
    transform = slicer.vtkOrientedGridTransform()
    dimensions = (11, 11, 11)
    k, j, i = np.meshgrid(*[np.arange(n) for n in dimensions[::-1]], indexing="ij")
    nodes = -50.0 + np.stack([i, j, k], axis=-1) * 10.0
    image = vtk.vtkImageData()
    image.SetDimensions(*dimensions)
    image.SetSpacing(10.0, 10.0, 10.0)
    image.SetOrigin(-50.0, -50.0, -50.0)
    displacement = np.array([2.0, -1.0, 1.5]) + 1e-3 * np.stack([nodes[..., 1] * nodes[..., 2],
                                                                  nodes[..., 0] * nodes[..., 2],
                                                                  nodes[..., 0] * nodes[..., 1]], axis=-1)
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(displacement.reshape(-1, 3), deep=True))
    transform.SetDisplacementGridData(image)
    node = scene.AddNewNodeByClass("vtkMRMLGridTransformNode", "warp")
    node.SetAndObserveTransformFromParent(transform)
    return node


VOLUME_CASES = ("scalar", "scalar under a linear transform", "scalar under a grid transform", "colour (RGB)",
                "label map", "label map under a linear transform")


def makeVolume(scene, case):
    rng = np.random.default_rng(5)
    ijkToRas = np.array([[0.9, 0.1, 0.0, -12.0], [-0.1, 1.1, 0.05, -10.0], [0.0, 0.0, 1.3, -8.0], [0, 0, 0, 1]])
    if case.startswith("colour"):
        node = scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", "colour")
        slicer.util.updateVolumeFromArray(node, rng.integers(0, 256, (18, 20, 22, 3)).astype(np.uint8))
        node.SetIJKToRASMatrix(slicer.util.vtkMatrixFromArray(ijkToRas))
    else:
        labelmap = case.startswith("label")
        array = rng.integers(0, 6, (18, 20, 22)).astype(np.int16) if labelmap else \
            rng.integers(-1000, 2000, (18, 20, 22)).astype(np.int16)
        node = addVolumeFromArray(scene, array, ijkToRas, case, labelmap=labelmap)
    if "linear transform" in case:
        node.SetAndObserveTransformNodeID(rigidTransformNode(scene).GetID())
    if "grid transform" in case:
        node.SetAndObserveTransformNodeID(gridTransformNode(scene).GetID())
    return node


@pytest.mark.parametrize("case", VOLUME_CASES)
@pytest.mark.parametrize("interpolation", ["linear", "nearest", "cubic"])
def test_the_logic_samples_world_points_as_it_did_through_voxel_coordinates(paths, monkeypatch, a_scene, case,
                                                                            interpolation):
    monkeypatch.setattr(Interpolation, "CHUNK_POINTS", 500)
    volume = makeVolume(a_scene, case)
    volumeArray = mrml.scalarVolumeArray(volume)
    rng = np.random.default_rng(2)
    u, v = np.meshgrid(np.linspace(-25.0, 25.0, 61), np.linspace(-20.0, 30.0, 37))
    points = np.stack([u, 0.4 * u + v, 0.5 * v + 3.0], axis=-1) + rng.normal(0, 0.2, u.shape + (3,))
    points[2] = np.nan
    points[::5, ::7] = np.nan
    for grid in (points, np.ascontiguousarray(points.transpose(1, 0, 2))):  # rows within, then across slices
        expected = presentSampleVolume(volume, volumeArray, grid, interpolation)
        result = SectionLogic._sampleVolume(volume, volumeArray, grid, interpolation)
        assert result[2] == expected[2]
        ambiguous = ambiguousPoints(mrml.worldToIjkPoints(volume, grid), volumeArray.shape[:3], result[2])
        assertSampledAlike(result, expected, volumeArray, result[2], ambiguous)
        assert expected[1].any() and not expected[1].all()  # inside and outside points
        if paths:  # the compiled kernels against the numpy path
            with Backend.compiledKernels(False):
                assertSampledAlike(SectionLogic._sampleVolume(volume, volumeArray, grid, interpolation), expected,
                                   volumeArray, result[2], ambiguous)


@pytest.mark.parametrize("case", ("scalar", "scalar under a linear transform", "colour (RGB)"))
def test_slabs_sample_world_points_as_they_did(paths, a_scene, case):
    from CurvedSectionsLib.geometry.Mapping import surfaceNormals

    volume = makeVolume(a_scene, case)
    volumeArray = mrml.scalarVolumeArray(volume)
    u, v = np.meshgrid(np.linspace(-15.0, 15.0, 31), np.linspace(-10.0, 12.0, 23))
    points = np.stack([u, v, 0.02 * u * u + 2.0], axis=-1)
    parameters = FreeformSectionParameters(slabMode="max", slabThicknessMm=4.0, slabSampleCount=5)
    normals = np.nan_to_num(surfaceNormals(points))
    samples = [presentSampleVolume(volume, volumeArray, points + offset * normals if offset else points, "linear")
               for offset in np.linspace(-0.5, 0.5, 5) * 4.0]
    dtype = samples[0][0].dtype
    expected = (np.max(np.stack([s[0] for s in samples]), axis=0).astype(dtype),
                np.any([s[1] for s in samples], axis=0))
    assertSampledAlike(SectionLogic._sampleVolume(volume, volumeArray, points, "linear", parameters), expected,
                       volumeArray, "linear")


# --- Mesh grid and fold check --------------------------------------------------------------------

def randomCurves(seed, folded=False):
    rng = np.random.default_rng(seed)
    curves = []
    for k in range(int(rng.integers(2, 6))):
        count = int(rng.integers(8, 60))
        s = np.linspace(0.0, 1.0, count)
        wave = rng.uniform(-8.0, 8.0) * np.sin(np.pi * s * rng.uniform(0.5, 2.5) + rng.uniform(0, np.pi))
        z = 15.0 * k + (rng.uniform(-14.0, 14.0) * np.sin(2 * np.pi * s) if folded else 0.0)
        curve = np.column_stack([rng.uniform(20.0, 60.0) * s + rng.normal(0, 0.2, count), wave + 4.0 * k,
                                 z + rng.normal(0, 0.2, count)]) + rng.uniform(-200, 200, 3)
        curves.append(curve if rng.random() < 0.7 else curve[::-1])
    return curves


def rowsPerPatchReference(surface, stepMm):
    """CoonsSurface.sampleGrid's row counts as first written: each patch measured on its own."""
    uMeasure = np.linspace(0.0, 1.0, surface.MEASURE_SAMPLES)
    rows = []
    for k in range(surface.curveCount - 1):
        t0, t1 = surface.knotsMm[k], surface.knotsMm[k + 1]
        widest = max(np.linalg.norm(surface.curves[k + 1](uMeasure) - surface.curves[k](uMeasure), axis=-1).max(),
                     surface.side0.arcLengthMm(t0, t1), surface.side1.arcLengthMm(t0, t1))
        rows.append(max(1, int(np.ceil(widest / stepMm))))
    return rows


@pytest.mark.parametrize("seed", range(8))
def test_the_mesh_grid_is_the_surface_to_round_off_with_the_rows_measured_as_before(monkeypatch, seed):
    surface = CoonsSurface(randomCurves(seed, folded=seed % 2 == 1), blending="linear" if seed % 3 == 2 else "hermite")
    for stepMm in (0.7, 1.0, 2.3):
        assert surface.gridLayout(stepMm)[1] == rowsPerPatchReference(surface, stepMm)
    grids = {}
    for compiled in ([False, True] if Backend.available() else [False]):
        with Backend.compiledKernels(compiled):
            grids[compiled] = surface.sampleGrid(0.7)
    numpyGrid = grids[False]
    np.testing.assert_array_equal(numpyGrid.points_RAS, surface.isoCurves(numpyGrid.u).grid(
        surface.tFromV(numpyGrid.v)))  # the numpy path: the same einsums as before
    for grid in grids.values():
        for field in ("u", "v", "curveRows"):
            np.testing.assert_array_equal(getattr(grid, field), getattr(numpyGrid, field))
        np.testing.assert_allclose(grid.points_RAS, numpyGrid.points_RAS, rtol=0, atol=1e-12)
        np.testing.assert_allclose(grid.points_RAS, surface.evaluate(grid.u[None, :], surface.tFromV(grid.v)[:, None]),
                                   rtol=0, atol=1e-10)


def turnedQuadCountsReference(points, curveRows):
    """foldWarnings' quad count as first written (np.cross, np.linalg.norm, np.sum of the products)."""
    normals = np.cross(points[:-1, 1:] - points[:-1, :-1], points[1:, :-1] - points[:-1, :-1])
    with np.errstate(invalid="ignore", divide="ignore"):
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    counts = []
    for k in range(len(curveRows) - 1):
        patchNormals = normals[curveRows[k]:curveRows[k + 1]]
        turned = np.zeros(patchNormals.shape[:2], dtype=bool)
        with np.errstate(invalid="ignore"):
            acrossU = np.sum(patchNormals[:, 1:] * patchNormals[:, :-1], axis=-1) < 0
            acrossV = np.sum(patchNormals[1:] * patchNormals[:-1], axis=-1) < 0
        turned[:, 1:] |= acrossU
        turned[:, :-1] |= acrossU
        turned[1:] |= acrossV
        turned[:-1] |= acrossV
        counts.append(int(turned.sum()))
    return counts


def awkwardGrids():
    """(name, points, curveRows): folded noise, degenerate and NaN quads, neighbours exactly and nearly at 90
    degrees (the sign of their dot product decided by the unit normals' rounding), tiny and huge coordinates."""
    rng = np.random.default_rng(11)
    rows, columns = 61, 83
    v, u = np.meshgrid(np.arange(rows, dtype=float), np.arange(columns, dtype=float), indexing="ij")
    flat = np.stack([u, v, np.zeros_like(u)], axis=-1)
    grids = [("noisy, folded", flat + rng.normal(0, 0.45, flat.shape), [0, 20, 45, 60])]
    degenerate = flat.copy()
    degenerate[10:14, 20] = degenerate[10:14, 21]  # zero-width quads: NaN normals
    degenerate[30, 30:40] = np.nan
    degenerate[40:45, 50:55] = degenerate[40, 50]  # a collapsed block
    grids.append(("degenerate and NaN", degenerate, [0, 35, 60]))
    # A sheet bent through right angles along a column and a row: neighbours at exactly and nearly 90 degrees.
    bent = flat.copy()
    bent[:, 40:, 2] = bent[:, 40:, 0] - 40.0
    bent[:, 40:, 0] = 40.0
    bent[:, 60:, 2] += rng.choice([-1e-13, 0.0, 1e-13], size=(rows, columns - 60)) * (bent[:, 60:, 0] + 1)
    bent[30:, :, 2] += (bent[30:, :, 1] - 30.0)
    bent[30:, :, 1] = 30.0
    bent[20:25, 10:15] += rng.normal(0, 1e-12, (5, 5, 3))
    grids.append(("bent at right angles", bent, [0, 30, 60]))
    flipped = flat.copy()
    flipped[:, ::9, 2] = rng.uniform(-3.0, 3.0, (rows, len(range(0, columns, 9))))
    grids.append(("spiky", flipped, [0, 60]))
    grids.append(("tiny", (flat + rng.normal(0, 0.45, flat.shape)) * 1e-100, [0, 30, 60]))
    grids.append(("huge", (flat + rng.normal(0, 0.45, flat.shape)) * 1e120, [0, 30, 60]))
    v, u = np.meshgrid(np.arange(420.0), np.arange(400.0), indexing="ij")
    large = np.stack([u, v, np.zeros_like(u)], axis=-1) + rng.normal(0, 0.35, (420, 400, 3))  # blocks on threads
    grids.append(("large", large, [0, 100, 101, 300, 419]))
    return grids


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("name,points,curveRows", awkwardGrids(), ids=[grid[0] for grid in awkwardGrids()])
def test_fold_counts_equal_the_first_version_on_both_paths(paths, name, points, curveRows):
    expected = turnedQuadCountsReference(points, curveRows)
    assert turnedQuadCounts(points, np.array(curveRows)) == expected
    if name in ("noisy, folded", "spiky", "large"):
        assert any(expected)


@compiledOnly
def test_the_compiled_fold_check_decides_near_perpendicular_neighbours_as_the_numpy_path():
    """Pairs whose plain dot product is within 1e-12 of 0 relative to the normals' lengths go to the unit normals'
    own arithmetic; many random near-perpendicular pairs, on both sides of 0."""
    rng = np.random.default_rng(3)
    rows, columns = 9, 301
    for _ in range(20):
        # A zig-zag across u (every other column raised by about 1): neighbouring quads' normals (-h, 0, dx) and
        # (h', 0, dx') are perpendicular where dx dx' = h h', here to a few units of the last place either way.
        x = np.concatenate(([0.0], np.cumsum(1.0 + rng.integers(-4, 5, columns - 1) * 2.0 ** -52)))
        z = (np.arange(columns) % 2) * (1.0 + rng.integers(-4, 5, columns) * 2.0 ** -52)
        points = np.stack(np.broadcast_arrays(x, np.arange(rows, dtype=float)[:, None], z), axis=-1)
        points[4:] += rng.normal(0, 1e-15, points[4:].shape)
        curveRows = np.array([0, 4, rows - 1])
        assert turnedQuadCounts(points, curveRows) == turnedQuadCountsReference(points, curveRows)
    exact = np.stack(np.broadcast_arrays(np.arange(columns, dtype=float), np.arange(rows, dtype=float)[:, None],
                                         (np.arange(columns) % 2).astype(float)), axis=-1)  # dot products exactly 0
    assert turnedQuadCounts(exact, np.array([0, rows - 1])) == turnedQuadCountsReference(exact, [0, rows - 1]) == [0]


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_fold_counts_of_small_grids_equal_the_first_version(paths):
    """Grids of 2 to 6 rows and columns (one quad a row, patches of one row), half of them on whole coordinates:
    zero, equal and exactly perpendicular normals, decided by the unit normals' arithmetic."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        rows, columns = (int(count) for count in rng.integers(2, 7, size=2))
        points = rng.normal(size=(rows, columns, 3))
        if trial % 2:
            points = np.round(points)
        curveRows = sorted({0, rows - 1, *(int(row) for row in rng.integers(0, rows, size=2))})
        assert turnedQuadCounts(points, np.array(curveRows)) == turnedQuadCountsReference(points, curveRows), trial


def onThread(name, function):
    """function() run on a thread named name... (as the logic's mesh thread, "CurvedSectionsMesh_0")."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1, thread_name_prefix=name) as executor:
        return executor.submit(function).result()


@compiledOnly
@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_mesh_grid_is_horners_rule_on_any_thread(seed):
    """The compiled grid (rows of x, y, z contiguous) is ((c3 s + c2) s + c1) s + c0 of each iso-curve's
    polynomial in its row's patch (to 1e-12 relative), whether its rows are shared between the sampling threads
    (a large grid) or computed on the logic's mesh thread."""
    surface = CoonsSurface(randomCurves(seed, folded=seed % 2 == 1))
    columns, rowsPerPatch = surface.gridLayout(1.0)
    # about 150000 points (several blocks of rows on Sampling's threads) for the first ones, fewer for the others
    stepMm = float(np.sqrt(columns * (sum(rowsPerPatch) + 1) / 150000.0)) if seed < 2 else 0.9
    grid = surface.sampleGrid(stepMm)
    curves = surface.isoCurves(grid.u)
    patch, s = curves.patchAndLocal(surface.tFromV(grid.v))
    c = curves.coefficients[:, patch].transpose(1, 0, 2, 3)  # (rows, columns, 4, 3)
    s = s[:, None, None]
    expected = ((c[..., 3, :] * s + c[..., 2, :]) * s + c[..., 1, :]) * s + c[..., 0, :]
    assert grid.points_RAS.shape == expected.shape and (seed >= 2 or expected[..., 0].size > 65536)
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(grid.points_RAS, expected, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(onThread("CurvedSectionsMesh", lambda: surface.sampleGrid(stepMm)).points_RAS,
                               expected, rtol=0, atol=1e-12 * scale)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("threadName", ["CurvedSectionsMesh", "CurvedSectionsSampling"])
def test_fold_counts_on_a_side_thread_are_those_of_the_first_version(paths, threadName):
    """On the logic's mesh thread (and Sampling's own threads) the fold check runs its blocks of rows in the thread
    itself (Threads.onSideThread), not on Sampling's threads: the same counts."""
    for name, points, curveRows in awkwardGrids():
        expected = turnedQuadCountsReference(points, curveRows)
        assert onThread(threadName, lambda: turnedQuadCounts(points, np.array(curveRows))) == expected, name


@pytest.mark.parametrize("seed", range(6))
def test_fold_warnings_are_the_same_on_both_paths(monkeypatch, seed):
    try:
        surface = CoonsSurface(randomCurves(seed, folded=True), orient=seed % 2 == 0)
    except CurvedSectionsError:
        pytest.skip("coinciding curves")
    grid = surface.sampleGrid(0.8)
    warnings = []
    for compiled in ([False, True] if Backend.available() else [False]):
        with Backend.compiledKernels(compiled):
            warnings.append(foldWarnings(surface, grid))
    assert all(w == warnings[0] for w in warnings)
    folds = [int(w.split("(")[1].split()[0]) for w in warnings[0] if "folds over itself" in w]
    assert folds == [count for count in turnedQuadCountsReference(grid.points_RAS, grid.curveRows) if count]


# --- Output nodes --------------------------------------------------------------------------------

def nodeContents(node):
    image = node.GetImageData()
    scalars = image.GetPointData().GetScalars()
    return dict(className=node.GetClassName(), dimensions=image.GetDimensions(), type=scalars.GetDataType(),
                components=scalars.GetNumberOfComponents(), name=scalars.GetName(),
                voxels=numpy_support.vtk_to_numpy(scalars).copy(), ijkToRas=mrml.ijkToRasMatrix(node),
                origin=image.GetOrigin(), spacing=image.GetSpacing(),
                attributes={name: node.GetAttribute(name) for name in node.GetAttributeNames()})


def modelContents(node):
    polyData = node.GetPolyData()
    display = node.GetDisplayNode()
    return dict(points=numpy_support.vtk_to_numpy(polyData.GetPoints().GetData()).copy(),
                pointType=polyData.GetPoints().GetDataType(),
                scalars=numpy_support.vtk_to_numpy(polyData.GetPointData().GetScalars()).copy(),
                scalarsName=polyData.GetPointData().GetScalars().GetName(),
                cells=numpy_support.vtk_to_numpy(polyData.GetPolys().GetConnectivityArray()).copy(),
                offsets=numpy_support.vtk_to_numpy(polyData.GetPolys().GetOffsetsArray()).copy(),
                display=(display.GetActiveScalarName(), display.GetScalarVisibility(), display.GetScalarRange(),
                         display.GetColorNodeID(), display.GetScalarRangeFlag()))


def assertSameContents(first, second):
    assert first.keys() == second.keys()
    for key in first:
        if isinstance(first[key], np.ndarray):
            assert first[key].dtype == second[key].dtype, key
            np.testing.assert_array_equal(first[key], second[key], err_msg=key)
        else:
            assert first[key] == second[key], key


@pytest.mark.parametrize("volumeCase", ["scalar", "label map", "colour (RGB)"])
def test_output_nodes_share_the_results_arrays_and_hold_what_copies_held(monkeypatch, a_scene, volumeCase):
    volume = makeVolume(a_scene, volumeCase)
    curves = [addCurve(a_scene, [[-10.0, y, z], [0.0, y + 2, z + 1], [10.0, y, z]], f"c{index}")
              for index, (y, z) in enumerate([(-6.0, 1.0), (0.0, 4.0), (6.0, 2.0)])]
    logic = SectionLogic(a_scene)
    result = logic.computeFreeformSection(volume, curves, FreeformSectionParameters(stepMm=0.5))
    shared = {name: nodeContents(getattr(result.outputs, name)) for name in
              ("flattenedVolumeNode", "mappingVolumeNode", "gridOverlayVolumeNode", "distortionVolumeNode")}
    sharedModel = modelContents(result.outputs.surfaceModelNode)
    arrays = {"flattenedVolumeNode": result.image, "mappingVolumeNode": result.mapping_RAS,
              "gridOverlayVolumeNode": result.gridLabels}
    for name, array in arrays.items():
        assert np.shares_memory(slicer.util.arrayFromVolume(getattr(result.outputs, name)), array), name
    polyData = result.outputs.surfaceModelNode.GetPolyData()
    assert np.shares_memory(numpy_support.vtk_to_numpy(polyData.GetPoints().GetData()), result.grid.points_RAS)
    # The same outputs written into new nodes as before: deep copies.
    monkeypatch.setattr(mrml, "updateVolumeNodeSharingArray", mrml.updateVolumeNode)
    original = mrml.updateSurfaceModelNode
    monkeypatch.setattr(mrml, "updateSurfaceModelNode", lambda *args, copy=True: original(*args, copy=True))
    copies = dataclasses.replace(result, outputs=SectionOutputs())
    logic._writeFreeformOutputs(copies, volume, "copies")
    for name, contents in shared.items():
        expected = nodeContents(getattr(copies.outputs, name))
        assertSameContents(contents, expected)
    assertSameContents(sharedModel, modelContents(copies.outputs.surfaceModelNode))
    # A later update leaves the earlier result's arrays as they were (colour outputs are not reused: refused).
    image, mapping = result.image.copy(), result.mapping_RAS.copy()
    logic.computeFreeformSection(volume, curves, FreeformSectionParameters(stepMm=0.5, referenceU=0.3),
                                 None if volumeCase.startswith("colour") else result.outputs)
    np.testing.assert_array_equal(result.image, image)
    np.testing.assert_array_equal(result.mapping_RAS, mapping)


def test_a_shared_volume_array_is_named_as_a_copied_one(a_scene):
    array = np.arange(60, dtype=np.float32).reshape(1, 6, 10)
    copied, shared = (mrml.addNode(a_scene, "vtkMRMLScalarVolumeNode", name) for name in ("copied", "shared"))
    mrml.updateVolumeNode(copied, array, np.eye(4))
    mrml.updateVolumeNodeSharingArray(shared, array, np.eye(4))
    assertSameContents({key: value for key, value in nodeContents(copied).items() if key != "className"},
                       {key: value for key, value in nodeContents(shared).items() if key != "className"})


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8, np.int8, np.int16, np.uint16, np.int32,
                                   np.uint32, np.int64, np.uint64])
def test_shared_vtk_arrays_are_those_of_numpy_to_vtk_and_share_the_memory(dtype):
    import gc

    for shape in ((0,), (7,), (5, 1), (6, 3), (4, 4)):
        for _ in range(2):  # a type seen first goes through numpy_to_vtk itself, then through the fast path
            array = (np.arange(int(np.prod(shape))) % 100).astype(dtype).reshape(shape)
            shared, reference = mrml.sharedVtkArray(array), numpy_support.numpy_to_vtk(array, deep=False)
            assert shared.GetClassName() == reference.GetClassName()
            assert shared.GetNumberOfComponents() == reference.GetNumberOfComponents()
            assert shared.GetNumberOfTuples() == reference.GetNumberOfTuples()
            values = numpy_support.vtk_to_numpy(shared)
            assert values.dtype == array.dtype and np.array_equal(values, numpy_support.vtk_to_numpy(reference))
            if array.size:
                assert np.shares_memory(values, array)
            expected = array.copy()
            del array, values, reference
            gc.collect()  # the VTK array keeps the numpy array's memory
            assert np.array_equal(numpy_support.vtk_to_numpy(shared).reshape(expected.shape), expected)
    strided = np.arange(20, dtype=dtype)[::2]  # not contiguous: numpy_to_vtk's copy
    assert np.array_equal(numpy_support.vtk_to_numpy(mrml.sharedVtkArray(strided)), strided)


def test_matrix_conversions_keep_every_element_in_place():
    matrix = np.random.default_rng(5).normal(size=(4, 4)) * 1e3
    vtkMatrix = mrml.numpyToMatrix(matrix)
    assert [[vtkMatrix.GetElement(row, column) for column in range(4)] for row in range(4)] == matrix.tolist()
    assert np.array_equal(mrml.matrixToNumpy(vtkMatrix), matrix)
    single = matrix.astype(np.float32)
    assert np.array_equal(mrml.matrixToNumpy(mrml.numpyToMatrix(single)), single)


def test_curve_points_are_read_as_vtk_to_numpy_gives_them(a_scene):
    rng = np.random.default_rng(8)
    curve = addCurve(a_scene, rng.normal(size=(6, 3)) * 40, "random")
    transform = a_scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")
    matrix = vtk.vtkMatrix4x4()
    matrix.SetElement(0, 3, 12.5)
    matrix.SetElement(1, 0, 0.3)
    transform.SetMatrixTransformToParent(matrix)
    for parent in (None, transform.GetID()):
        curve.SetAndObserveTransformNodeID(parent)
        points = mrml.curvePoints_World(curve)
        expected = numpy_support.vtk_to_numpy(curve.GetCurvePointsWorld().GetData()).astype(float)
        assert points.dtype == np.float64 and points.shape == expected.shape and len(points) > 6
        assert np.array_equal(points, expected)
        assert not np.shares_memory(points, numpy_support.vtk_to_numpy(curve.GetCurvePointsWorld().GetData()))
