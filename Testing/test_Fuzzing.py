"""Property-based tests (hypothesis): random volumes, curves and parameters through real MRML nodes.

Whatever the input, a section either raises the project's documented error (CurvedSectionsError)
and leaves the scene as it was, or returns a result that satisfies the invariants below: those of any
flattened image (mapping finite exactly on the surface, masks, fill value, value range, voxel footprint,
output nodes, inputs untouched), and those of its flattening: ruled sections an isometry, free-form
sections distances kept along the flattened lines and the reference curve. The run is bounded:
200 reproducible examples by default (a quarter as many for the slower free-form sections);
CURVED_SECTIONS_FUZZ_EXAMPLES=5000 runs more, with fresh random draws each time.
"""

import dataclasses
import os

import numpy as np
import slicer
import vtk
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st
from vtk.util import numpy_support

from conftest import arrayChecksum
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsLib.sampling.Sampling import INTERPOLATION_MODES, applyHomogeneous
from sectionKinds import assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve, computeSection, onSurface

FUZZ_EXAMPLES_VARIABLE = "CURVED_SECTIONS_FUZZ_EXAMPLES"
settings.register_profile(
    "curvedSections",
    max_examples=int(os.environ.get(FUZZ_EXAMPLES_VARIABLE, "200")),
    derandomize=FUZZ_EXAMPLES_VARIABLE not in os.environ,  # the default run is the same every time
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)
FUZZ_SETTINGS = settings.get_profile("curvedSections")

CURVE_TYPES = ("spline", "linear", "polynomial", "kochanek")
GRID_K = 2e-3  # displacements of up to 0.2 mm per 10 mm squared from the volume's centre


def finiteFloats(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


# --- Volumes -------------------------------------------------------------------------------

@st.composite
def volumes(draw):
    """(array_KJI, ijkToRas, labelmap, parent transform kind) of a small random volume."""
    shape = tuple(draw(st.integers(1, 7)) for _ in range(3))
    dtype = draw(st.sampled_from([np.int16, np.uint8, np.float32, np.float64]))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if draw(st.booleans()):
        array = rng.integers(0, 200, size=shape).astype(dtype)
    else:
        array = np.full(shape, draw(st.integers(0, 100)), dtype=dtype)  # constant
    if np.issubdtype(dtype, np.floating) and draw(st.integers(0, 3)) == 0:  # NaN voxels, as some pipelines write
        array[rng.random(shape) < draw(st.sampled_from([0.1, 0.5, 1.0]))] = np.nan
    quaternion = np.array([draw(finiteFloats(-1, 1)) for _ in range(4)])
    if np.linalg.norm(quaternion) < 1e-3:
        quaternion = np.array([1.0, 0, 0, 0])
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    flips = np.diag([draw(st.sampled_from([-1.0, 1.0])) for _ in range(3)])
    spacing = np.array([draw(finiteFloats(0.2, 5.0)) for _ in range(3)])
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = rotation @ flips * spacing
    ijkToRas[:3, 3] = [draw(finiteFloats(-50, 50)) for _ in range(3)]
    labelmap = np.issubdtype(dtype, np.integer) and draw(st.booleans())
    transform = draw(st.sampled_from(["none", "none", "linear", "grid"]))
    curveUnderTheTransform = transform != "none" and draw(st.booleans())
    return array, ijkToRas, labelmap, (transform, draw(st.integers(0, 2 ** 32 - 1)), curveUnderTheTransform)


# --- Curves --------------------------------------------------------------------------------

@st.composite
def curves(draw, centre, volumeSizeMm):
    """(control points (n, 3) in RAS, curve type, closed) of one of several awkward families."""
    count = draw(st.integers(2, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    family = draw(st.sampled_from(["random", "clustered", "collinear", "self-crossing", "repeated", "far"]))
    sizeMm = volumeSizeMm * 10.0 ** draw(finiteFloats(-1.3, 0.5))
    if family in ("random", "far"):
        points = centre + rng.uniform(-sizeMm, sizeMm, size=(count, 3))
    elif family == "clustered":
        points = centre + rng.normal(0, 10.0 ** draw(finiteFloats(-9, 0)), size=(count, 3))
    elif family == "collinear":
        direction = rng.normal(size=3)
        direction /= max(np.linalg.norm(direction), 1e-12)
        if draw(st.booleans()):  # along a patient axis, where the fallback ruling has its special cases
            direction = np.eye(3)[draw(st.integers(0, 2))]
        points = centre + np.outer(rng.uniform(-sizeMm, sizeMm, size=count), direction)  # back and forth
    elif family == "self-crossing":
        t = np.linspace(0, 2 * np.pi * draw(finiteFloats(0.5, 3.0)), count)
        axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        lissajous = np.column_stack([np.sin(t), np.sin(2 * t), draw(finiteFloats(0, 0.5)) * np.cos(3 * t)])
        points = centre + sizeMm * lissajous @ axes.T
    else:  # repeated points in a row, and the first point again at the end
        base = centre + rng.uniform(-sizeMm, sizeMm, size=(max(1, count // 3), 3))
        points = np.concatenate([np.repeat(base, 3, axis=0)[:count - 1], base[:1]])
    if family == "far":
        offset = rng.normal(size=3)
        points = points + offset / max(np.linalg.norm(offset), 1e-12) * 10.0 ** draw(finiteFloats(2, 6))
    return points, draw(st.sampled_from(CURVE_TYPES)), draw(st.integers(0, 9)) == 0


# --- Parameters ----------------------------------------------------------------------------

@st.composite
def parameters(draw):
    """Section parameters; the step and half-width as multiples of the curve's size, sometimes invalid.

    Relative values keep every image small (at most about 400 columns by a few hundred rows) so that
    the examples run fast; the size limit itself is tested elsewhere.
    """
    columns = 10.0 ** draw(finiteFloats(-0.3, 2.6))  # log-uniform from 0.5 to 400
    halfWidthSteps = 10.0 ** draw(finiteFloats(-2.0, 1.8))
    rotationDeg = draw(st.one_of(st.sampled_from([0.0, 90.0, -90.0, 180.0]), finiteFloats(-720, 720)))
    interpolation = draw(st.sampled_from(list(INTERPOLATION_MODES) * 5 + ["", "Linear", "bspline"]))
    invalid = draw(st.sampled_from([None] * 24 + ["stepMm", "halfWidthMm", "rotationDeg"]))
    badValue = draw(st.sampled_from([0.0, -1.0, float("nan"), float("inf"), -float("inf")]))
    return columns, halfWidthSteps, rotationDeg, interpolation, invalid, badValue


# --- Scene set-up --------------------------------------------------------------------------

def addGridTransform(scene, centre):
    """A multilinear displacement on a grid around centre (reproduced exactly by trilinear interpolation)."""
    dimensions, spacingMm = (6, 6, 6), 40.0
    originMm = centre - spacingMm * 2.5
    k, j, i = np.meshgrid(*[np.arange(n) for n in dimensions[::-1]], indexing="ij")
    nodes = originMm + np.stack([i, j, k], axis=-1) * spacingMm
    image = vtk.vtkImageData()
    image.SetDimensions(*dimensions)
    image.SetSpacing(spacingMm, spacingMm, spacingMm)
    image.SetOrigin(*originMm)
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(gridDisplacement(nodes, centre).reshape(-1, 3),
                                                               deep=True))
    transform = slicer.vtkOrientedGridTransform()
    transform.SetDisplacementGridData(image)
    node = scene.AddNewNodeByClass("vtkMRMLGridTransformNode")
    node.SetAndObserveTransformFromParent(transform)
    return node, (originMm, originMm + spacingMm * (np.array(dimensions) - 1))


def gridDisplacement(points, centre):
    x, y, z = np.moveaxis(np.asarray(points, float) - centre, -1, 0)
    return GRID_K * np.stack([y * z, x * z, x * y], axis=-1) / 10.0


def addInputs(scene, volume, curve):
    array, ijkToRas, labelmap, (transformKind, transformSeed, curveUnderTheTransform) = volume
    volumeNode = addVolumeFromArray(scene, array, ijkToRas, "fuzz volume", labelmap=labelmap)
    centre = applyHomogeneous(ijkToRas, (np.array(array.shape[::-1]) - 1) / 2.0)
    worldToLocal, gridBox = (lambda points: points), None
    if transformKind == "linear":
        matrix = np.eye(4)
        matrix[:3, :3] = np.linalg.qr(np.random.default_rng(transformSeed).normal(size=(3, 3)))[0]
        matrix[:3, :3] *= [1.0, 1.3, 0.7]  # scaled as well
        matrix[:3, 3] = centre - matrix[:3, :3] @ centre  # keeps the volume's centre in place
        transformNode = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")
        transformNode.SetMatrixTransformToParent(slicer.util.vtkMatrixFromArray(matrix))
        volumeNode.SetAndObserveTransformNodeID(transformNode.GetID())
        worldToLocal = lambda points: applyHomogeneous(np.linalg.inv(matrix), points)  # noqa: E731
    elif transformKind == "grid":
        transformNode, gridBox = addGridTransform(scene, centre)
        volumeNode.SetAndObserveTransformNodeID(transformNode.GetID())
        worldToLocal = lambda points: points + gridDisplacement(points, centre)  # noqa: E731

    controlPoints, curveType, closed = curve
    curveNode = addCurve(scene, controlPoints, "fuzz curve",
                         "vtkMRMLMarkupsClosedCurveNode" if closed else "vtkMRMLMarkupsCurveNode")
    {"spline": curveNode.SetCurveTypeToCardinalSpline, "linear": curveNode.SetCurveTypeToLinear,
     "polynomial": curveNode.SetCurveTypeToPolynomial, "kochanek": curveNode.SetCurveTypeToKochanekSpline}[curveType]()
    if curveUnderTheTransform:  # the control points are then local coordinates
        curveNode.SetAndObserveTransformNodeID(volumeNode.GetTransformNodeID())
    return volumeNode, curveNode, worldToLocal, gridBox


def inputChecksums(volumeNode, curveNode):
    return (arrayChecksum(slicer.util.arrayFromVolume(volumeNode)),
            arrayChecksum(np.array([curveNode.GetNthControlPointPosition(index)
                                    for index in range(curveNode.GetNumberOfControlPoints())])))


# --- Invariants ----------------------------------------------------------------------------

def assertShapesAreConsistent(result):
    rows, columns = result.image.shape
    assert result.insideMask.shape == (rows, columns) and result.insideMask.dtype == bool
    assert result.mapping_RAS.shape == (rows, columns, 3)
    assert result.grid.onSurface.shape == (rows, columns)
    assert result.grid.directrix_RAS.shape == (columns, 3) and result.grid.directrixRows.shape == (columns,)
    assert rows >= 1 and columns >= 1


def assertMappingIsFiniteExactlyOnTheSurface(result):
    finite = np.isfinite(result.mapping_RAS)
    assert np.array_equal(finite.all(axis=-1), finite.any(axis=-1))  # no half-NaN point
    assert np.array_equal(finite.all(axis=-1), result.grid.onSurface)
    assert not (result.insideMask & ~result.grid.onSurface).any()


def assertImageHoldsFillValueOutsideAndVolumeValuesInside(result, volumeNode, array, labelmap):
    fill = mrml.fillValue(volumeNode)
    assert np.isfinite(fill) and np.isfinite(result.window) and result.window > 0 and np.isfinite(result.level)
    outside = result.image[~result.insideMask]
    assert np.all(outside == np.asarray(fill, dtype=result.image.dtype))
    inside = result.image[result.insideMask].astype(float)
    if not np.isfinite(array).any():
        return
    if not np.isfinite(array).all():  # NaN voxels spread over their neighbours; the other pixels obey the rules
        inside = inside[np.isfinite(inside)]
    if inside.size == 0:
        return
    low, high = float(np.nanmin(array)), float(np.nanmax(array))
    if labelmap or result.interpolation == "nearest":
        assert np.isin(inside, array.astype(float)).all()
        if labelmap:
            assert result.image.dtype == array.dtype
    elif result.interpolation == "linear":
        assert inside.min() >= low - 1e-3 * max(1.0, abs(low)) and inside.max() <= high + 1e-3 * max(1.0, abs(high))
    else:  # Keys' kernel overshoots by at most (1.125 ** 3 - 1) / 2 of the range
        margin = 0.22 * (high - low) + 1e-3 * max(1.0, abs(low), abs(high))
        assert inside.min() >= low - margin and inside.max() <= high + margin


def assertInsideMaskMatchesTheVoxelFootprint(result, array, ijkToRas, worldToLocal, gridBox):
    on = onSurface(result)
    points = result.mapping_RAS[on]
    local = worldToLocal(points)
    ijk = applyHomogeneous(np.linalg.inv(ijkToRas), local)
    if not len(ijk):
        return
    limits = np.array(array.shape[::-1], float) - 0.5
    distanceToBorder = np.minimum(ijk + 0.5, limits - ijk).min(axis=1)
    clear = np.abs(distanceToBorder) > 1e-6 * max(1.0, np.abs(ijk).max())
    if gridBox is not None:  # the analytic field only holds inside the transform's grid
        clear &= np.all((points >= gridBox[0]) & (points <= gridBox[1]), axis=1)
    np.testing.assert_array_equal(result.insideMask[on][clear], (distanceToBorder >= 0)[clear])


def assertTheFlatteningIsAnIsometry(result, curveNode):
    """Neighbouring pixels are stepMm apart on the surface: exactly along the ruling, and along the
    directrix wherever its part across the ruling is straight between the two columns."""
    grid, step = result.grid, result.grid.stepMm
    mapping, ruling = result.mapping_RAS, grid.ruling_RAS
    scale = max(1.0, float(np.nanmax(np.abs(mapping)))) if grid.onSurface.any() else 1.0
    tolerance = 1e-3 * step + 64 * np.finfo(float).eps * scale

    bothRows = grid.onSurface[1:] & grid.onSurface[:-1]
    alongRuling = (mapping[1:] - mapping[:-1])[bothRows]
    np.testing.assert_allclose(alongRuling, np.broadcast_to(step * ruling, alongRuling.shape), atol=tolerance)

    # The curve's part across the ruling, without the segments along the ruling (they unroll to nothing).
    curve_RAS = mrml.curvePoints_World(curveNode)
    heights = (curve_RAS - curve_RAS[0]) @ ruling
    across = curve_RAS - np.outer(heights, ruling)
    lengths = np.linalg.norm(np.diff(across, axis=0), axis=1)
    keep = np.concatenate([[True], lengths > 1e-12])
    across, unrolled = across[keep], np.concatenate([[0.0], np.cumsum(lengths)])[keep]
    segments = np.diff(across, axis=0)
    directions = segments / np.linalg.norm(segments, axis=1, keepdims=True)
    # Interior vertices where it turns: chords across them are shorter than the step.
    bends = unrolled[1:-1][np.linalg.norm(np.diff(directions, axis=0), axis=1) > 1e-4]
    columnU = np.arange(mapping.shape[1]) * step
    straight = np.ones(mapping.shape[1] - 1, bool)
    for bend in bends:
        straight &= ~((columnU[:-1] < bend + tolerance) & (columnU[1:] > bend - tolerance))

    bothColumns = grid.onSurface[:, 1:] & grid.onSurface[:, :-1]
    chords = mapping[:, 1:] - mapping[:, :-1]
    chordLengths = np.linalg.norm(chords, axis=-1)
    assert np.all(chordLengths[bothColumns] <= step + tolerance)  # a chord is never longer than its arc
    assert np.all(np.abs(chords[bothColumns] @ ruling) <= tolerance)  # rows keep their place along the ruling
    checked = bothColumns & straight[np.newaxis, :]
    np.testing.assert_allclose(chordLengths[checked], step, atol=tolerance)

    # The first column holds the curve's first point; the columns cover its unrolled length.
    firstRow = int(round(grid.directrixRows[0]))
    if 0 <= firstRow < mapping.shape[0] and grid.onSurface[firstRow, 0]:
        np.testing.assert_allclose(mapping[firstRow, 0], curve_RAS[0], atol=tolerance)
    assert abs(grid.flattenedLengthMm - unrolled[-1]) <= 1e-6 * max(1.0, unrolled[-1]) + tolerance
    assert (mapping.shape[1] - 1) * step <= grid.flattenedLengthMm + tolerance
    assert mapping.shape[1] * step > grid.flattenedLengthMm - tolerance


def assertOutputNodesHoldTheResult(result):
    flattened = slicer.util.arrayFromVolume(result.outputs.flattenedVolumeNode)[0]
    np.testing.assert_array_equal(flattened, result.image)
    mapping = slicer.util.arrayFromVolume(result.outputs.mappingVolumeNode)[0]
    np.testing.assert_array_equal(mapping, result.mapping_RAS)  # NaN where NaN


@FUZZ_SETTINGS
@given(data=st.data(), volume=volumes(), parameterDraw=parameters())
def test_any_input_gives_a_ruled_section_that_keeps_every_invariant_or_a_documented_error(
        data, volume, parameterDraw):
    kind = "ruled"
    array, ijkToRas, labelmap, _ = volume
    centre = applyHomogeneous(ijkToRas, (np.array(array.shape[::-1]) - 1) / 2.0)
    volumeSizeMm = max(1.0, float(np.linalg.norm(ijkToRas[:3, :3] @ np.array(array.shape[::-1], float))))
    curve = data.draw(curves(centre, volumeSizeMm), label="curve")
    scene = createScene()
    volumeNode, curveNode, worldToLocal, gridBox = addInputs(scene, volume, curve)
    columns, halfWidthSteps, rotationDeg, interpolation, invalid, badValue = parameterDraw
    controlPolygonMm = float(np.linalg.norm(np.diff(curve[0], axis=0), axis=1).sum())
    values = {"stepMm": controlPolygonMm / columns, "rotationDeg": rotationDeg, "interpolation": interpolation}
    values["halfWidthMm"] = values["stepMm"] * halfWidthSteps
    if invalid:
        values[invalid] = badValue
    valid = interpolation in INTERPOLATION_MODES and (
        invalid is None or (invalid == "rotationDeg" and np.isfinite(badValue)))
    note(f"parameters: {values}")
    checksums = inputChecksums(volumeNode, curveNode)
    nodesBefore = scene.GetNumberOfNodes()
    try:
        result = computeSection(kind, scene, volumeNode, [curveNode], **values)
    except CurvedSectionsError as error:
        event(f"refused: {' '.join(str(error).split()[:3])}")
        assert str(error) and "\n" not in str(error)
        assert scene.GetNumberOfNodes() == nodesBefore
    else:
        assert valid, "invalid parameters were accepted"
        assert result.insideMask.any(), "a section entirely outside the volume was not refused"
        assertShapesAreConsistent(result)
        assertMappingIsFiniteExactlyOnTheSurface(result)
        assertImageHoldsFillValueOutsideAndVolumeValuesInside(result, volumeNode, array, labelmap)
        assertInsideMaskMatchesTheVoxelFootprint(result, array, ijkToRas, worldToLocal, gridBox)
        assertTheFlatteningIsAnIsometry(result, curveNode)
        assertOutputNodesHoldTheResult(result)
        # Again into the same outputs, with another rotation: updated in place, no new node.
        nodesAfter = scene.GetNumberOfNodes()
        values["rotationDeg"] = rotationDeg + 37.0 if rotationDeg + 37.0 <= 360.0 else rotationDeg - 37.0  # in range
        try:
            again = computeSection(kind, scene, volumeNode, [curveNode], **values, outputs=result.outputs)
        except CurvedSectionsError as error:  # turned away from the volume: refused, the outputs kept
            assert "entirely outside the volume" in str(error)
            assert scene.GetNumberOfNodes() == nodesAfter
            assertOutputNodesHoldTheResult(result)
        else:
            assert scene.GetNumberOfNodes() == nodesAfter
            assert again.outputs.flattenedVolumeNode is result.outputs.flattenedVolumeNode
            assertMappingIsFiniteExactlyOnTheSurface(again)
            assertOutputNodesHoldTheResult(again)
    assert inputChecksums(volumeNode, curveNode) == checksums


# --- Free-form sections --------------------------------------------------------------------

@st.composite
def curveSets(draw, centre, volumeSizeMm):
    """2 to 4 boundary curves: random, or stacked copies of one curve (shifted, sometimes reversed)."""
    count = draw(st.integers(2, 4))
    if draw(st.booleans()):
        return [draw(curves(centre, volumeSizeMm)) for _ in range(count)]
    points, curveType, _ = draw(curves(centre, volumeSizeMm))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    shift = rng.normal(size=3) * volumeSizeMm * 10.0 ** draw(finiteFloats(-3, 0))
    return [((points + index * shift)[::-1 if rng.random() < 0.3 else 1], curveType, False) for index in range(count)]


@settings(FUZZ_SETTINGS, max_examples=max(1, FUZZ_SETTINGS.max_examples // 4))  # slower: a quarter as many
@given(data=st.data(), volume=volumes())
def test_any_free_form_input_gives_a_section_that_keeps_its_invariants_or_a_documented_error(data, volume):
    from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters

    array, ijkToRas, labelmap, _ = volume
    centre = applyHomogeneous(ijkToRas, (np.array(array.shape[::-1]) - 1) / 2.0)
    volumeSizeMm = max(1.0, float(np.linalg.norm(ijkToRas[:3, :3] @ np.array(array.shape[::-1], float))))
    curveSet = data.draw(curveSets(centre, volumeSizeMm), label="curves")
    scene = createScene()
    volumeNode, firstCurve, worldToLocal, gridBox = addInputs(scene, volume, curveSet[0])
    curveNodes = [firstCurve] + [addInputs(scene, volume, curve)[1] for curve in curveSet[1:]]
    # The step from the surface's extent along the curves and across them, for at most 200 pixels either way.
    alongMm = max(float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) for points, _, _ in curveSet)
    acrossMm = float(sum(np.linalg.norm(second[0].mean(axis=0) - first[0].mean(axis=0))
                         for first, second in zip(curveSet, curveSet[1:])))
    stepMm = max(min(alongMm, acrossMm) / 10.0 ** data.draw(finiteFloats(0.3, 1.8), label="log10 pixels"),
                 max(alongMm, acrossMm) / 200.0)
    parameters = FreeformSectionParameters(
        stepMm=stepMm,
        interpolation=data.draw(st.sampled_from(INTERPOLATION_MODES)),
        referenceU=data.draw(st.sampled_from([0.0, 0.5, 1.0]) | finiteFloats(0.0, 1.0), label="u0"),
        planeNormal_RAS=data.draw(st.none() | st.tuples(finiteFloats(-1, 1), finiteFloats(-1, 1), finiteFloats(-1, 1)),
                                  label="plane normal"))
    note(f"parameters: {parameters}")
    checksums = [inputChecksums(volumeNode, curveNode) for curveNode in curveNodes]
    nodesBefore = scene.GetNumberOfNodes()
    logic = SectionLogic(scene)
    try:
        result = logic.computeFreeformSection(volumeNode, curveNodes, parameters)
    except CurvedSectionsError as error:
        event(f"refused: {' '.join(str(error).split()[:4])}")
        assert str(error) and "\n" not in str(error)
        assert scene.GetNumberOfNodes() == nodesBefore
    else:
        assert result.insideMask.any(), "a section entirely outside the volume was not refused"
        assertFreeformInvariants(result, volumeNode, array, ijkToRas, labelmap, worldToLocal, gridBox)
        # Again into the same outputs with another reference curve: the surface is reused, no new node.
        nodesAfter = scene.GetNumberOfNodes()
        try:
            again = logic.computeFreeformSection(volumeNode, curveNodes, dataclasses.replace(
                parameters, referenceU=1.0 - parameters.referenceU), result.outputs)
        except CurvedSectionsError as error:  # that reference curve may be one the flattening refuses
            assert str(error) and "\n" not in str(error)
            assert scene.GetNumberOfNodes() == nodesAfter
        else:
            assert again.surfaceReused and scene.GetNumberOfNodes() == nodesAfter
            assert again.outputs.flattenedVolumeNode is result.outputs.flattenedVolumeNode
            assertFreeformInvariants(again, volumeNode, array, ijkToRas, labelmap, worldToLocal, gridBox)
    assert [inputChecksums(volumeNode, curveNode) for curveNode in curveNodes] == checksums


def assertFreeformInvariants(result, volumeNode, array, ijkToRas, labelmap, worldToLocal, gridBox):
    rows, columns = result.image.shape
    assert result.insideMask.shape == (rows, columns) and result.mapping_RAS.shape == (rows, columns, 3)
    covered = result.flattening.covered
    finite = np.isfinite(result.mapping_RAS)
    assert np.array_equal(finite.all(axis=-1), finite.any(axis=-1))
    assert np.array_equal(finite.all(axis=-1), covered)
    assert not (result.insideMask & ~covered).any()
    assertImageHoldsFillValueOutsideAndVolumeValuesInside(result, volumeNode, array, labelmap)
    assertInsideMaskMatchesTheVoxelFootprint(result, array, ijkToRas, worldToLocal, gridBox)
    flattening = result.flattening
    scale = max(1.0, float(np.nanmax(np.abs(flattening.cut_RAS))))
    # Cut points lie on their planes to 1e-10 mm, or 1e-9 mm where a plane passes a curve's end (flattening).
    assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve(
        flattening, 1e-6 * flattening.stepMm + 2e-9 * scale)
    outputs = result.outputs
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(outputs.flattenedVolumeNode)[0], result.image)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(outputs.mappingVolumeNode)[0], result.mapping_RAS)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(outputs.gridOverlayVolumeNode)[0], result.gridLabels)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(outputs.distortionVolumeNode)[0],
                                  result.distortion.astype(np.float32))
    assert np.isnan(result.distortion[~covered]).all()  # no distortion where there is no surface
