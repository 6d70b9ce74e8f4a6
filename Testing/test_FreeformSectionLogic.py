"""Free-form (Coons) sections through real MRML nodes, against the phantom's geometry."""

import numpy as np
import pytest
import slicer

from conftest import nodeCount
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve
from CurvedSectionsLib.Phantom import sampleAnatomy

LUMEN_THRESHOLD_HU = 200.0


def distanceToPolyline(points, polyline):
    """Distance of each point to the nearest segment of a polyline."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(np.einsum("psx,sx->ps", points[:, None] - a[None], ab) / np.einsum("sx,sx->s", ab, ab), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)


def descendingCentre(phantom, heightMm):
    """The aorta centreline point at a height on the descending part (below the arch)."""
    centreline = phantom.aortaCenterline_RAS
    descending = centreline[np.argmax(centreline[:, 2]):]
    index = np.argmin(np.abs(descending[:, 2] - heightMm))
    return descending[index]


def acrossLumenCurves(scene, phantom, heights=(-100.0, -70.0, -40.0, 10.0), halfLengthMm=25.0):
    """One curve per axial slice, crossing the descending aorta from right to left (alternating)."""
    curves = []
    for index, height in enumerate(heights):
        centre = descendingCentre(phantom, height)
        ends = [centre + [halfLengthMm, 3.0, 0.0], centre + [0.0, -2.0, 0.0], centre - [halfLengthMm, -3.0, 0.0]]
        curves.append(addCurve(scene, ends if index % 2 == 0 else ends[::-1], f"axial{index}"))
    return curves


def test_surface_across_the_aorta_in_four_axial_slices_follows_the_lumen(
        a_scene, a_phantom_volume_node, a_small_phantom):
    curves = acrossLumenCurves(a_scene, a_small_phantom)
    result = SectionLogic(a_scene).computeFreeformSection(
        a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    assert result.surface.reversedFlags == [False, True, False, True]
    middle = result.texture[:, result.texture.shape[1] // 2]
    assert np.mean(middle > LUMEN_THRESHOLD_HU) >= 0.9
    # The surface passes through each curve: its rows v = k are the curves.
    for k, curveNode in enumerate(curves):
        row = result.grid.points_RAS[result.grid.curveRows[k]]
        curvePoints = slicer.util.arrayFromMarkupsCurvePoints(curveNode)
        assert distanceToPolyline(row, curvePoints).max() < 1e-4
    assert not result.warnings


def aortaTreeCurves(scene, phantom):
    """The paper's figure 8: a curve along the arch, two across the three branches above it."""
    from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS

    return [addCurve(scene, points, name) for points, name in
            zip(aortaTreeBoundaryCurves_RAS(phantom), ("arch", "branches88", "branches100"))]


def quadsCovering(flattened, x, y):
    """How many quads between consecutive flattened lines contain the image point (x, y) (mm)."""
    X, Y = flattened.lineX, flattened.lineY
    inColumn = (X[:-1] <= x) & (x <= X[1:])
    count = 0
    for j in np.flatnonzero(inColumn):
        weight = (x - X[j]) / (X[j + 1] - X[j])
        blended = (1 - weight) * Y[j] + weight * Y[j + 1]  # NaN where either line has ended
        low, high = np.minimum(blended[:-1], blended[1:]), np.maximum(blended[:-1], blended[1:])
        count += int(np.sum((low <= y) & (y < high)))
    return count


@pytest.mark.parametrize("makeCurves", [acrossLumenCurves, aortaTreeCurves])
def test_no_two_quads_of_the_raster_overlap_on_the_aorta_and_the_aorta_tree(
        a_scene, a_phantom_volume_node, a_small_phantom, makeCurves):
    result = SectionLogic(a_scene).computeFreeformSection(
        a_phantom_volume_node, makeCurves(a_scene, a_small_phantom), FreeformSectionParameters(stepMm=1.0))
    flattened = result.flattening
    assert np.all(np.diff(flattened.lineX) > 0)
    rows, columns = flattened.shape
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(300):
        x = flattened.originXMm + rng.uniform(0, columns - 1) * flattened.stepMm
        y = flattened.originYMm + rng.uniform(0, rows - 1) * flattened.stepMm
        counts.append(quadsCovering(flattened, x, y))
    counts = np.array(counts)
    assert counts.max() == 1 and np.mean(counts == 1) > 0.6


def test_surface_across_the_arch_and_its_three_branches_is_continuous_and_shows_each_branch(
        a_scene, a_phantom_volume_node, a_small_phantom):
    curves = aortaTreeCurves(a_scene, a_small_phantom)
    result = SectionLogic(a_scene).computeFreeformSection(
        a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=0.5, interpolation="cubic",
                                                                 includeCurvesModel=True))
    grid = result.grid
    assert np.isfinite(grid.points_RAS).all()
    rows, columns = grid.shape
    model = result.outputs.surfaceModelNode.GetPolyData()
    assert model.GetNumberOfCells() == 2 * (rows - 1) * (columns - 1)  # no gaps
    # The texture shows the arch lumen along the first curve and three branch lumens on the others.
    assert np.mean(result.texture[grid.curveRows[0]] > LUMEN_THRESHOLD_HU) > 0.9
    for k in (1, 2):
        bright = result.texture[grid.curveRows[k]] > LUMEN_THRESHOLD_HU
        runs = np.count_nonzero(np.diff(bright.astype(int)) == 1) + int(bright[0])
        assert runs == 3, f"curve {k}: {runs} bright runs"
    # Between the curves, every branch stays visible: its lumen crosses the surface.
    assert result.outputs.curvesModelNode.GetPolyData().GetNumberOfLines() == 5
    truth = sampleAnatomy(grid.points_RAS)
    assert np.median(np.abs(truth - result.texture)) < 5


def test_free_form_outputs_are_a_textured_surface_a_flattened_volume_its_mapping_grid_and_distortion(
        a_scene, a_phantom_volume_node, a_small_phantom):
    from CurvedSectionsLib.Logic import DISTORTION_REFERENCE_ROLE, GRID_REFERENCE_ROLE
    from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE

    curves = acrossLumenCurves(a_scene, a_small_phantom)
    logic = SectionLogic(a_scene)
    result = logic.computeFreeformSection(a_phantom_volume_node, curves)
    outputs = result.outputs
    flattened = outputs.flattenedVolumeNode
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(flattened)[0], result.image)
    np.testing.assert_allclose(flattened.GetSpacing(), [1.0, 1.0, 1.0])
    assert flattened.GetNodeReference(MAPPING_REFERENCE_ROLE) is outputs.mappingVolumeNode
    assert flattened.GetNodeReference(GRID_REFERENCE_ROLE) is outputs.gridOverlayVolumeNode
    assert flattened.GetNodeReference(DISTORTION_REFERENCE_ROLE) is outputs.distortionVolumeNode
    assert outputs.gridOverlayVolumeNode.IsA("vtkMRMLLabelMapVolumeNode")
    assert set(np.unique(slicer.util.arrayFromVolume(outputs.gridOverlayVolumeNode))) == {0, 1, 2}
    assert slicer.util.arrayFromVolume(outputs.distortionVolumeNode).shape == (1,) + result.image.shape + (3,)
    scalars = slicer.util.arrayFromModelPointData(outputs.surfaceModelNode, "Intensity")
    np.testing.assert_allclose(scalars.reshape(result.texture.shape), result.texture)
    # The flattened image samples the volume at the mapped points; it shows the lumen along C'_u0.
    covered = result.flattening.covered
    truth = sampleAnatomy(result.mapping_RAS[covered])
    assert np.median(np.abs(truth - result.image[covered])) < 2
    summary = result.summary()
    assert summary["curveCount"] == 4 and summary["surfaceAreaMm2"] > 0
    assert summary["distortion"]["angularDistortion"]["band"]["max"] >= 1.0
    # Again with the same outputs: no new nodes; a new u0 reuses the surface.
    count = nodeCount(a_scene)
    again = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(referenceU=0.3),
                                         outputs)
    assert nodeCount(a_scene) == count and again.outputs.flattenedVolumeNode is flattened
    assert again.surfaceReused and again.surface is result.surface
    assert not np.array_equal(again.flattening.reference.points_RAS, result.flattening.reference.points_RAS)
    moved = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=2.0),
                                         outputs)
    assert not moved.surfaceReused


def test_crossing_curves_give_a_warning_in_the_report_not_a_crash(a_scene, a_phantom_volume_node):
    first = addCurve(a_scene, [[-20, 0, 0], [20, 0, 0]], "first")
    second = addCurve(a_scene, [[-20, 0, -15], [20, 0, 5]], "second")  # crosses the first at u = 0.75
    result = SectionLogic(a_scene).computeFreeformSection(a_phantom_volume_node, [first, second])
    assert any("cross or touch" in warning for warning in result.summary()["warnings"])


@pytest.mark.parametrize("makeCurves, message", [
    (lambda scene: [addCurve(scene, [[0, 0, 0], [10, 0, 0]], "only")], "at least 2 boundary curves"),
    (lambda scene: [addCurve(scene, [[0, 0, 0], [10, 0, 0]], "a"), addCurve(scene, [[0, 0, 5]], "lonely")],
     "lonely needs at least 2 control points"),
    (lambda scene: [addCurve(scene, [[0, 0, 0], [10, 0, 0]], "a"), addCurve(scene, [[3, 3, 3]] * 3, "dot")],
     "dot: all points coincide"),
])
def test_bad_boundary_curves_are_refused_naming_the_curve_and_leave_the_scene_as_it_was(
        a_scene, a_phantom_volume_node, makeCurves, message):
    curves = makeCurves(a_scene)
    count = nodeCount(a_scene)
    with pytest.raises(CurvedSectionsError, match=message):
        SectionLogic(a_scene).computeFreeformSection(a_phantom_volume_node, curves)
    assert nodeCount(a_scene) == count


def test_a_preview_keeps_the_image_geometry_and_its_pixels_within_a_twentieth_of_a_pixel_on_the_aorta(
        a_scene, a_phantom_volume_node, a_small_phantom):
    """FreeformSectionParameters.preview (while a point is dragged): 1 iso-curve a pixel along the lines instead
    of 4; the same outputs, marked as a preview in the parameters they keep, the next full run as before."""
    import json

    from CurvedSectionsLib.Logic import PARAMETERS_ATTRIBUTE

    curves = acrossLumenCurves(a_scene, a_small_phantom)
    logic = SectionLogic(a_scene)
    full = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    fullMapping = full.flattening.mapping_RAS.copy()
    preview = logic.computeFreeformSection(a_phantom_volume_node, curves,
                                           FreeformSectionParameters(stepMm=1.0, preview=True), full.outputs)
    assert preview.outputs.flattenedVolumeNode is full.outputs.flattenedVolumeNode
    assert preview.flattening.cut_RAS.shape[1] * 3 < full.flattening.cut_RAS.shape[1]
    assert preview.image.shape == full.image.shape
    both = preview.flattening.covered & full.flattening.covered
    assert both.sum() >= 0.98 * full.flattening.covered.sum()
    offsets = np.linalg.norm(preview.mapping_RAS[both] - fullMapping[both], axis=-1)
    assert offsets.max() < 0.05
    assert json.loads(preview.outputs.flattenedVolumeNode.GetAttribute(PARAMETERS_ATTRIBUTE))["preview"] is True
    again = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0),
                                         full.outputs)
    np.testing.assert_array_equal(again.mapping_RAS, fullMapping)
    assert json.loads(again.outputs.flattenedVolumeNode.GetAttribute(PARAMETERS_ATTRIBUTE))["preview"] is False
    with pytest.raises(CurvedSectionsError, match="preview must be True or False"):
        logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(preview="yes"))
    with pytest.raises(CurvedSectionsError, match="previewDistortion must be True or False"):
        logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(previewDistortion=1))


def test_a_preview_has_a_coarser_mesh_and_leaves_the_distortion_map_to_the_full_section(
        a_scene, a_phantom_volume_node, a_small_phantom, tmp_path):
    """While a point is dragged the mesh is twice as coarse (the same surface: its points on the full mesh's
    surface) and the distortion map is not recomputed: its node keeps the full section's map until the next full
    section, which gives it the new one; a first preview makes no distortion node; a preview is not written."""
    from CurvedSectionsLib.Logic import PREVIEW_MESH_STEP_FACTOR
    from CurvedSectionsLib.files.Outputs import writeSectionFolder

    curves = acrossLumenCurves(a_scene, a_small_phantom)
    logic = SectionLogic(a_scene)
    full = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    fullDistortion = slicer.util.arrayFromVolume(full.outputs.distortionVolumeNode).copy()
    fullPoints = full.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints()
    preview = logic.computeFreeformSection(a_phantom_volume_node, curves,
                                           FreeformSectionParameters(stepMm=1.0, preview=True), full.outputs)
    assert PREVIEW_MESH_STEP_FACTOR == 2 and preview.grid.stepMm == 2.0
    assert preview.outputs.surfaceModelNode is full.outputs.surfaceModelNode
    previewPoints = preview.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints()
    assert previewPoints == preview.grid.points_RAS[..., 0].size and 3.5 < fullPoints / previewPoints < 4.5
    # the coarse mesh's points are points of the same surface: its rows at the full mesh's curves agree
    np.testing.assert_allclose(preview.grid.points_RAS[preview.grid.curveRows][:, [0, -1]],
                               full.grid.points_RAS[full.grid.curveRows][:, [0, -1]], atol=1e-9)
    assert preview.texture.shape == preview.grid.shape
    assert preview.distortion is None and preview.distortionSummary is None and preview.summary()["distortion"] is None
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(preview.outputs.distortionVolumeNode), fullDistortion)
    with pytest.raises(CurvedSectionsError, match="is a preview"):
        writeSectionFolder(str(tmp_path / "preview"), preview)
    assert not (tmp_path / "preview").exists()
    moved = acrossLumenCurves(a_scene, a_small_phantom, heights=(-100.0, -70.0, -40.0, 0.0))
    after = logic.computeFreeformSection(a_phantom_volume_node, moved, FreeformSectionParameters(stepMm=1.0),
                                         full.outputs)
    assert after.distortion.shape == after.image.shape + (3,) and after.image.shape != full.image.shape
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(after.outputs.distortionVolumeNode)[0],
                                  after.distortion.astype(np.float32))
    assert after.grid.stepMm == 1.0
    first = SectionLogic(a_scene).computeFreeformSection(
        a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0, preview=True))
    assert first.outputs.distortionVolumeNode is None and first.outputs.flattenedVolumeNode is not None


def test_the_mesh_computed_beside_the_flattening_equals_the_one_computed_before_it(
        a_scene, a_phantom_volume_node, a_small_phantom):
    """Without a progress callback the mesh and its texture are computed on a second thread while the
    flattening runs; with one (which may need the calling thread), before it. The same section either way."""
    import threading

    from CurvedSectionsLib.geometry import CoonsSurface as coonsModule

    curves = acrossLumenCurves(a_scene, a_small_phantom)
    threads = []
    original = coonsModule.CoonsSurface.sampleGrid

    def recordingSampleGrid(surface, *args, **kwargs):
        threads.append(threading.current_thread().name)
        return original(surface, *args, **kwargs)
    coonsModule.CoonsSurface.sampleGrid = recordingSampleGrid
    try:
        beside = SectionLogic(a_scene).computeFreeformSection(
            a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
        before = SectionLogic(a_scene).computeFreeformSection(
            a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0), progress=lambda *_: None)
    finally:
        coonsModule.CoonsSurface.sampleGrid = original
    assert threads[0].startswith("CurvedSectionsMesh") and threads[1] == threading.current_thread().name
    for name in ("points_RAS", "u", "v", "curveRows"):
        np.testing.assert_array_equal(getattr(beside.grid, name), getattr(before.grid, name))
    np.testing.assert_array_equal(beside.texture, before.texture)
    np.testing.assert_array_equal(beside.image, before.image)
    np.testing.assert_array_equal(beside.mapping_RAS, before.mapping_RAS)
    assert beside.warnings == before.warnings
    points = beside.outputs.surfaceModelNode.GetPolyData().GetNumberOfPoints()
    assert points == beside.grid.points_RAS[..., 0].size


def test_an_error_on_the_mesh_thread_comes_first_and_leaves_the_scene_and_the_cache_as_they_were(
        a_scene, a_phantom_volume_node, a_small_phantom, monkeypatch):
    """An error while the mesh is computed beside the flattening reaches the caller (before the flattening's
    own, as when the mesh came first); no node is made, the surface is not cached, and the next run works."""
    from CurvedSectionsLib import Logic as logicModule

    curves = acrossLumenCurves(a_scene, a_small_phantom)
    logic = SectionLogic(a_scene)
    count = nodeCount(a_scene)

    def failingFoldCheck(surface, grid):
        raise CurvedSectionsError("the fold check failed on purpose")
    monkeypatch.setattr(logicModule, "foldWarnings", failingFoldCheck)
    with pytest.raises(CurvedSectionsError, match="failed on purpose"):
        logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    # the flattening refuses too (planes along the reference curve): the mesh's error still comes first
    across = FreeformSectionParameters(stepMm=1.0, planeNormal_RAS=(0.0, 1.0, 0.0))
    with pytest.raises(CurvedSectionsError, match="failed on purpose"):
        logic.computeFreeformSection(a_phantom_volume_node, curves, across)
    assert nodeCount(a_scene) == count and getattr(logic, "_surfaceCache", None) is None
    monkeypatch.undo()
    with pytest.raises(CurvedSectionsError, match="do not cut the surface across"):
        logic.computeFreeformSection(a_phantom_volume_node, curves, across)
    assert nodeCount(a_scene) == count
    result = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    assert result.surfaceReused  # the mesh made beside the refused flattening was cached


def test_dragging_a_control_point_reuses_the_other_curves_and_gives_the_section_a_new_logic_gives(
        a_scene, a_phantom_volume_node, a_small_phantom):
    curves = acrossLumenCurves(a_scene, a_small_phantom)
    logic = SectionLogic(a_scene)
    previous = logic.computeFreeformSection(a_phantom_volume_node, curves, FreeformSectionParameters(stepMm=1.0))
    dragged = curves[2]
    start = np.array(dragged.GetNthControlPointPosition(1))
    for step, preview in ((1, True), (2, True), (3, False)):  # as while a point is dragged, then its release
        dragged.SetNthControlPointPosition(1, *(start + [0.0, 1.5 * step, 0.5 * step]))
        parameters = FreeformSectionParameters(stepMm=1.0, preview=preview)
        freshLogic = SectionLogic(a_scene)  # told the automatic orientation chosen before the drag (issue 20)
        freshLogic._orientationChoices = dict(logic._orientationChoices)
        result = logic.computeFreeformSection(a_phantom_volume_node, curves, parameters, previous.outputs)
        fresh = freshLogic.computeFreeformSection(a_phantom_volume_node, curves, parameters)
        assert not result.surfaceReused and result.surface.reversedFlags == [False, True, False, True]
        for index, (curve, earlier) in enumerate(zip(result.surface.curves, previous.surface.curves)):
            assert (curve is earlier) == (index != 2)  # the dragged curve made anew, the others reused
        for name in ("image", "mapping_RAS", "texture", "gridLabels", "insideMask"):
            assert np.array_equal(getattr(result, name), getattr(fresh, name), equal_nan=True), name
        assert np.array_equal(result.grid.points_RAS, fresh.grid.points_RAS)
        assert np.array_equal(result.surface.knotsMm, fresh.surface.knotsMm)
        assert result.warnings == fresh.warnings
        if not preview:
            assert np.array_equal(result.distortion, fresh.distortion, equal_nan=True)
        previous = result
