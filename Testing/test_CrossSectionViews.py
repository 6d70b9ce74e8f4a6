"""What the Slicer module shows of cross-sections (views/CrossSectionViews.py), on real MRML: the table node holds
cross-sections.csv's columns and values, the profile's series plot its lumen columns against arc length, the
current-plane node sits on the curve across it, the straightened volume's voxels map to 3D and back, the layout has
its views, a segmentation node's segment is a lumen source, and the rotational series plays slice by slice."""

import csv

import numpy as np
import pytest
import slicer

from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.files.CrossSectionOutputs import CSV_COLUMNS, crossSectionColumnNames, writeCrossSectionCsv
from CurvedSectionsLib.files.Outputs import RAS_TO_LPS
from CurvedSectionsLib.geometry.CrossSections import voxelToPoint
from CurvedSectionsLib.geometry.Lumen import LUMEN_COLUMNS
from CurvedSectionsLib.Logic import RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import MAPPING_REFERENCE_ROLE, ijkToRasMatrix, nodesByClass
from CurvedSectionsLib.views import CrossSectionViews as views

from test_CrossSections import TUBE_RADIUS_MM, helix_tube, oblique_tube, sceneWith  # noqa: F401 (fixtures)

PARAMETERS = CrossSectionParameters(sizeMm=24, stepMm=0.5, spacingMm=2.0, lumenThresholdHu=200)


@pytest.fixture(scope="module")
def tube_views(oblique_tube):
    scene, volume, labels, curve = sceneWith(oblique_tube)
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, PARAMETERS)
    straightened = result.outputs.straightenedVolumeNode
    nodes = views.updateCrossSectionViewNodes(scene, result, straightened, "centreline")
    return scene, volume, labels, curve, result, nodes


def tableColumns(tableNode) -> dict:
    table = tableNode.GetTable()
    return {table.GetColumnName(n): np.array([table.GetColumn(n).GetValue(row) for row in range(table.GetNumberOfRows())])
            for n in range(table.GetNumberOfColumns())}


def test_the_table_node_holds_the_csv_columns_and_values(tube_views, tmp_path):
    scene, _, _, _, result, nodes = tube_views
    columns = tableColumns(nodes.tableNode)
    assert tuple(columns) == CSV_COLUMNS + LUMEN_COLUMNS == crossSectionColumnNames(True)
    path = tmp_path / "cross-sections.csv"
    writeCrossSectionCsv(str(path), result)
    with open(path, encoding="utf-8") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == result.frames.count == len(columns["index"])
    for name, values in columns.items():
        fromCsv = np.array([float(row[name]) if row[name] else np.nan for row in rows])
        np.testing.assert_allclose(values, fromCsv, rtol=1e-5, atol=1e-5, err_msg=name)
    np.testing.assert_array_equal(columns["index"], np.arange(result.frames.count))
    np.testing.assert_allclose(columns["arcLengthMm"], result.frames.arcLengthsMm)
    np.testing.assert_allclose(np.column_stack([columns[f"center{a}"] for a in "LPS"]),
                               result.frames.centers * RAS_TO_LPS)
    np.testing.assert_allclose(columns["lumenAreaMm2"], np.pi * TUBE_RADIUS_MM ** 2, rtol=0.01)
    assert nodes.tableNode.GetColumnUnitLabel("lumenAreaMm2") == "mm2"


def test_the_profile_plots_each_lumen_column_against_the_arc_length(tube_views):
    _, _, _, _, _, nodes = tube_views
    chart = nodes.chartNode
    assert chart.GetNumberOfPlotSeriesNodes() == len(LUMEN_COLUMNS) == len(nodes.seriesNodes)
    plotted = set()
    for index in range(chart.GetNumberOfPlotSeriesNodes()):
        series = chart.GetNthPlotSeriesNode(index)
        assert series.GetTableNode() is nodes.tableNode
        assert series.GetXColumnName() == "arcLengthMm"
        assert series.GetPlotType() == slicer.vtkMRMLPlotSeriesNode.PlotTypeScatter
        plotted.add(series.GetYColumnName())
    assert plotted == set(LUMEN_COLUMNS)


def test_the_current_plane_is_on_the_curve_across_it_and_the_slice_view_follows(tube_views):
    scene, _, _, curve, result, nodes = tube_views
    straightened = result.outputs.straightenedVolumeNode
    sliceNode = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName("X")
    sliceNode.SetOrientation("Axial")
    frames = result.frames
    for index in (0, 7, frames.count - 1):
        plane = views.setCurrentPlane(straightened, index, sliceNode)
        assert plane.arcLengthMm == pytest.approx(frames.arcLengthsMm[index])
        center, normal = np.zeros(3), np.zeros(3)
        nodes.planeNode.GetCenterWorld(center)
        nodes.planeNode.GetNormalWorld(normal)
        np.testing.assert_allclose(center, frames.centers[index], atol=1e-6)
        np.testing.assert_allclose(normal, frames.tangents[index], atol=1e-6)
        # The curve point at that arc length: the curve is the straight oblique line of the tube.
        start = frames.centers[0]
        assert np.linalg.norm(center - start) == pytest.approx(frames.arcLengthsMm[index] - frames.arcLengthsMm[0],
                                                              abs=1e-6)
        # The slice view is at slice index of the straightened volume: S = -index x spacing.
        assert sliceNode.GetSliceToRAS().GetElement(2, 3) == pytest.approx(-index * PARAMETERS.spacingMm)
    with pytest.raises(CurvedSectionsError, match="not one of the"):
        views.setCurrentPlane(straightened, frames.count)


def test_on_a_helix_the_plane_is_at_the_curve_point_of_its_arc_length_across_the_curve(helix_tube):
    scene, volume, _, curve = sceneWith(helix_tube)
    result, nodes = views.computeCrossSectionsWithViews(CrossSectionLogic(scene), volume, curve, CrossSectionParameters(
        sizeMm=16, stepMm=0.5, spacingMm=5.0))
    straightened = result.outputs.straightenedVolumeNode
    table = nodes.tableNode.GetTable()
    for index in range(0, result.frames.count, 4):
        plane = views.setCurrentPlane(straightened, index)
        arcLength = table.GetColumnByName("arcLengthMm").GetValue(index)
        assert plane.arcLengthMm == arcLength
        onCurve = np.zeros(3)
        curve.GetPositionAlongCurveWorld(onCurve, 0, arcLength)
        center, normal = np.zeros(3), np.zeros(3)
        nodes.planeNode.GetCenterWorld(center)
        nodes.planeNode.GetNormalWorld(normal)
        np.testing.assert_allclose(center, onCurve, atol=0.05)
        tangent = np.array([table.GetColumnByName(f"tangent{axis}").GetValue(index) for axis in "LPS"]) * RAS_TO_LPS
        np.testing.assert_allclose(normal, tangent, atol=1e-6)
        # and across the curve: the curve's neighbours 1 mm on either side are on either side of the plane
        before, after = np.zeros(3), np.zeros(3)
        curve.GetPositionAlongCurveWorld(before, 0, max(arcLength - 1.0, 0.0))
        curve.GetPositionAlongCurveWorld(after, 0, arcLength + 1.0)
        if arcLength >= 1.0:
            assert (before - center) @ normal < 0 < (after - center) @ normal


def test_the_straightened_voxels_map_to_3d_and_back(tube_views):
    _, _, _, _, result, _ = tube_views
    straightened = result.outputs.straightenedVolumeNode
    mapping = slicer.util.arrayFromVolume(straightened.GetNodeReference(MAPPING_REFERENCE_ROLE))
    ijkToRas = ijkToRasMatrix(straightened)
    rng = np.random.default_rng(3)
    shape = np.array(mapping.shape[:3][::-1]) - 1
    voxels = rng.uniform(0, 1, (50, 3)) * shape
    points = voxelToPoint(mapping, voxels)
    # Back: the plane whose centre and normal put the point on it, and the offsets along its axes.
    for voxel, point in zip(voxels, points):
        k = int(round(voxel[2]))
        if abs(voxel[2] - k) > 1e-9:
            voxel = np.array([voxel[0], voxel[1], float(k)])
            point = voxelToPoint(mapping, voxel)
        plane = views.currentPlane(straightened, k)
        offset = point - plane.center_RAS
        assert offset @ plane.normal_RAS == pytest.approx(0.0, abs=1e-6)
        axisV = np.cross(plane.normal_RAS, plane.axisU_RAS)
        centre = 0.5 * (np.array(mapping.shape[1:3][::-1]) - 1)
        back = centre + np.array([offset @ plane.axisU_RAS, offset @ axisV]) / PARAMETERS.stepMm
        np.testing.assert_allclose(back, voxel[:2], atol=1e-6)
        # And the straightened frame: the voxel's point in the volume's own frame.
        assert (ijkToRas @ np.append(voxel, 1))[2] == pytest.approx(-k * PARAMETERS.spacingMm)


def test_a_click_on_the_profile_selects_the_plane_of_that_row():
    assert views.planeIndexOfSelection([12], 30) == 12
    assert views.planeIndexOfSelection([40, 3], 30) == 3
    assert views.planeIndexOfSelection([], 30) is None


def test_updating_again_reuses_the_nodes_and_without_lumen_the_profile_goes(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    logic = CrossSectionLogic(scene)
    result = logic.computeCrossSections(volume, curve, PARAMETERS)
    nodes = views.updateCrossSectionViewNodes(scene, result, result.outputs.straightenedVolumeNode, "centreline")
    again = logic.computeCrossSections(volume, curve, PARAMETERS, outputs=result.outputs)
    before = scene.GetNumberOfNodes()
    nodesAgain = views.updateCrossSectionViewNodes(scene, again, again.outputs.straightenedVolumeNode, "centreline")
    assert scene.GetNumberOfNodes() == before
    assert nodesAgain.tableNode is nodes.tableNode and nodesAgain.planeNode is nodes.planeNode
    assert nodesAgain.chartNode is nodes.chartNode
    assert [n.GetID() for n in nodesAgain.seriesNodes] == [n.GetID() for n in nodes.seriesNodes]
    withoutLumen = logic.computeCrossSections(volume, curve, CrossSectionParameters(sizeMm=24, stepMm=0.5, spacingMm=2.0),
                                              outputs=result.outputs)
    plain = views.updateCrossSectionViewNodes(scene, withoutLumen, withoutLumen.outputs.straightenedVolumeNode, "c")
    assert plain.chartNode is None and not plain.seriesNodes
    assert views.crossSectionViewNodes(withoutLumen.outputs.straightenedVolumeNode).chartNode is None
    assert not nodesByClass(scene, "vtkMRMLPlotSeriesNode") and not nodesByClass(scene, "vtkMRMLPlotChartNode")
    assert tuple(tableColumns(plain.tableNode)) == CSV_COLUMNS and plain.tableNode is nodes.tableNode


def test_a_node_of_another_role_is_never_overwritten_and_a_failure_leaves_the_scene_as_it_was(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, PARAMETERS)
    straightened = result.outputs.straightenedVolumeNode
    someTable = scene.AddNewNodeByClass("vtkMRMLTableNode", "my table")
    straightened.SetNodeReferenceID(views.TABLE_REFERENCE_ROLE, someTable.GetID())
    before = scene.GetNumberOfNodes()
    with pytest.raises(CurvedSectionsError, match="my table is not the table"):
        views.updateCrossSectionViewNodes(scene, result, straightened, "centreline")
    assert scene.GetNumberOfNodes() == before and someTable.GetTable().GetNumberOfColumns() == 0


def test_a_segment_of_a_segmentation_node_is_a_lumen_source_and_adds_no_node(oblique_tube):
    scene, volume, labels, curve = sceneWith(oblique_tube)
    segmentation = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "segmentation")
    assert slicer.vtkSlicerSegmentationsModuleLogic.ImportLabelmapToSegmentationNode(labels, segmentation)
    segmentId = segmentation.GetSegmentation().GetNthSegmentID(0)
    before = {scene.GetNthNode(n).GetID() for n in range(scene.GetNumberOfNodes())}
    parameters = CrossSectionParameters(sizeMm=24, stepMm=0.5, spacingMm=2.0)
    result = CrossSectionLogic(scene).computeCrossSections(volume, curve, parameters, segmentationNode=segmentation,
                                                           segmentId=segmentId)
    added = {scene.GetNthNode(n).GetClassName() for n in range(scene.GetNumberOfNodes())
             if scene.GetNthNode(n).GetID() not in before}
    # The straightened volume, its mapping and its display: no label map or colour table of an export.
    assert added == {"vtkMRMLScalarVolumeNode", "vtkMRMLVectorVolumeNode", "vtkMRMLScalarVolumeDisplayNode"}
    assert scene.GetNumberOfNodes() == len(before) + 3
    np.testing.assert_allclose(result.lumen.areaMm2, np.pi * TUBE_RADIUS_MM ** 2, rtol=0.03)
    assert result.lumenSource == {"segmentation": "segmentation", "segment": segmentId}
    with pytest.raises(CurvedSectionsError, match="has no segment"):
        CrossSectionLogic(scene).computeCrossSections(volume, curve, parameters, segmentationNode=segmentation,
                                                      segmentId="nothing")


def test_the_cross_section_layout_has_the_3d_view_the_straightened_views_and_the_plot_view():
    scene = slicer.vtkMRMLScene()
    layoutNode = scene.AddNewNodeByClass("vtkMRMLLayoutNode")
    layoutId = views.registerCrossSectionLayout(layoutNode)
    description = layoutNode.GetLayoutDescription(layoutId)
    for tag in (views.CROSS_SECTION_VIEW_NAME, views.ALONG_VIEW_NAME, views.PLOT_VIEW_NAME):
        assert f'singletontag="{tag}"' in description
    assert 'class="vtkMRMLPlotViewNode"' in description and 'class="vtkMRMLViewNode"' in description
    assert views.registerCrossSectionLayout(layoutNode) == layoutId
    layoutNode.AddLayoutDescription(layoutId + 5, "<layout type=\"horizontal\"></layout>")
    assert views.registerCrossSectionLayout(layoutNode, layoutId + 5) == layoutId + 6


def test_the_profile_stays_in_its_plot_view(tube_views):
    scene, _, _, _, _, nodes = tube_views
    viewNode = scene.AddNewNodeByClass("vtkMRMLPlotViewNode")
    views.showProfileInPlotView(viewNode, nodes.chartNode)
    assert viewNode.GetPlotChartNode() is nodes.chartNode and not viewNode.GetDoPropagatePlotChartSelection()


def test_the_rotational_series_plays_slice_by_slice_in_the_flattened_view(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    series = CrossSectionLogic(scene).computeRotationSeries(
        volume, curve, RuledSectionParameters(halfWidthMm=8.0, stepMm=1.0), 6)
    node = views.updateRotationSeriesNode(scene, series, None, "centreline")
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(node), series.image)
    assert views.rotationsDeg(node) == pytest.approx([0, 30, 60, 90, 120, 150])
    sliceNode = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName("F")
    composite = scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode")
    composite.SetLayoutName("F")
    for index in range(8):
        angle = views.showRotation(sliceNode, node, index)
        assert angle == pytest.approx(30.0 * (index % 6))
        assert sliceNode.GetSliceToRAS().GetElement(2, 3) == pytest.approx(-(index % 6) * series.stepMm)
    assert composite.GetBackgroundVolumeID() == node.GetID()
    assert views.updateRotationSeriesNode(scene, series, node) is node
    with pytest.raises(CurvedSectionsError, match="not a rotational series"):
        views.updateRotationSeriesNode(scene, series, volume)


def test_a_point_of_view_f_showing_rotation_k_maps_to_that_rotations_own_section_and_back(helix_tube):
    """Every pixel of view F maps back to its 3D point: while F shows rotation k of a series, a click there maps
    through rotation k's mapping (not the flattened section's), the same point as a ruled section computed on its own
    at that rotation; a patient point on it comes back to the same place in F."""
    import dataclasses

    from CurvedSectionsLib.views.WidgetSupport import displayToWorld, flattenedPointToPatient, worldToDisplay

    scene, volume, _, curve = sceneWith(helix_tube)
    parameters = RuledSectionParameters(rotationDeg=10.0, halfWidthMm=8.0, stepMm=1.0)
    logic = CrossSectionLogic(scene)
    flattened = logic.computeRuledSection(volume, curve, parameters).outputs.flattenedVolumeNode  # rotation 10
    series = logic.computeRotationSeries(volume, curve, parameters, 4)
    node = views.updateRotationSeriesNode(scene, series, None, "helix")
    mappingNode = node.GetNodeReference(MAPPING_REFERENCE_ROLE)
    assert mappingNode.IsA("vtkMRMLVectorVolumeNode") and mappingNode.GetHideFromEditors()
    sliceNode = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName("F4")
    scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode").SetLayoutName("F4")
    assert views.sectionShownInView(sliceNode, flattened, node) is flattened  # before the series is played
    # The references: each rotation's ruled section computed on its own, in a scene of its own.
    otherScene, otherVolume, _, otherCurve = sceneWith(helix_tube)
    rng = np.random.default_rng(23)
    for index, rotationDeg in enumerate(series.rotationsDeg):
        assert views.showRotation(sliceNode, node, index) == pytest.approx(rotationDeg)
        assert views.sectionShownInView(sliceNode, flattened, node) is node
        reference = CrossSectionLogic(otherScene).computeRuledSection(
            otherVolume, otherCurve, dataclasses.replace(parameters, rotationDeg=float(rotationDeg)))
        referenceNode = reference.outputs.flattenedVolumeNode
        rows, columns = reference.image.shape
        differences = []
        for i, j in rng.uniform([0, 0], [columns - 1, rows - 1], size=(200, 2)):
            x, y, _ = (ijkToRasMatrix(referenceNode) @ np.array([i, j, 0.0, 1.0]))[:3]
            expected = flattenedPointToPatient(referenceNode, (x, y, 0.0)).point_RAS
            if expected is None:
                continue  # off that rotation's section
            clicked = displayToWorld(sliceNode, *worldToDisplay(sliceNode, (x, y, 0.0)))  # a click in F there
            assert clicked[2] == pytest.approx(-index * series.stepMm)  # on rotation k's slice
            assert views.rotationIndexAt(node, clicked) == index
            pick = views.sectionPointToPatient(node, clicked)
            np.testing.assert_allclose(pick.point_RAS, expected, atol=1e-4)
            np.testing.assert_allclose(views.patientPointToSectionWorld(node, expected, 0.5, sliceNode), clicked,
                                       atol=1e-3)
            onFlattened = flattenedPointToPatient(flattened, clicked).point_RAS
            if onFlattened is not None:
                differences.append(np.linalg.norm(onFlattened - expected))
        assert len(differences) > 20
        if index == 0:  # rotation 0 is the flattened section's own rotation
            assert max(differences) < 1e-4
        else:  # what the flattened section's mapping would have said: elsewhere in the patient
            assert max(differences) > 3.0
    # A rotational series is not one flattened image: its first rotation's mapping is never taken for all.
    with pytest.raises(CurvedSectionsError, match="rotational series"):
        flattenedPointToPatient(node, (0.0, 0.0, 0.0))


def test_a_rotational_series_made_again_keeps_its_mapping_node_and_a_failure_leaves_nothing(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    series = CrossSectionLogic(scene).computeRotationSeries(volume, curve, RuledSectionParameters(halfWidthMm=6.0), 3)
    node = views.updateRotationSeriesNode(scene, series, None, "centreline")
    mappingNode = node.GetNodeReference(MAPPING_REFERENCE_ROLE)
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(mappingNode), series.mapping_RAS)
    count = scene.GetNumberOfNodes()
    assert views.updateRotationSeriesNode(scene, series, node) is node
    assert scene.GetNumberOfNodes() == count and node.GetNodeReference(MAPPING_REFERENCE_ROLE) is mappingNode
    import dataclasses

    with pytest.raises(CurvedSectionsError, match="no mapping"):
        views.updateRotationSeriesNode(scene, dataclasses.replace(series, mapping_RAS=None), None, "centreline")
    assert scene.GetNumberOfNodes() == count


def test_the_straightened_volume_is_shown_across_and_along(tube_views):
    scene, _, _, _, result, _ = tube_views
    straightened = result.outputs.straightenedVolumeNode
    across, along = (scene.AddNewNodeByClass("vtkMRMLSliceNode") for _ in range(2))
    for node, name in ((across, "X2"), (along, "L2")):
        node.SetLayoutName(name)
        scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode").SetLayoutName(name)
    views.showStraightenedVolume(across, straightened, along, index=3)
    for node in (across, along):
        assert slicer.vtkMRMLSliceLogic.GetSliceCompositeNode(node).GetBackgroundVolumeID() == straightened.GetID()
    assert across.GetSliceToRAS().GetElement(2, 3) == pytest.approx(-3 * PARAMETERS.spacingMm)
    # Along: the coronal plane through the curve (A = 0 in the straightened frame).
    assert along.GetSliceToRAS().GetElement(1, 3) == pytest.approx(0.0, abs=1e-9)


def test_computing_with_the_views_reuses_the_nodes_and_a_failure_removes_the_ones_it_made(oblique_tube):
    scene, volume, _, curve = sceneWith(oblique_tube)
    logic = CrossSectionLogic(scene)
    result, nodes = views.computeCrossSectionsWithViews(logic, volume, curve, PARAMETERS)
    straightened = result.outputs.straightenedVolumeNode
    made = scene.GetNumberOfNodes()
    again, nodesAgain = views.computeCrossSectionsWithViews(logic, volume, curve, PARAMETERS, None, straightened)
    assert again.outputs.straightenedVolumeNode is straightened and scene.GetNumberOfNodes() == made
    assert nodesAgain.tableNode is nodes.tableNode
    # The view nodes failing after the computation: the straightened volume and mapping it made go too.
    scene2, volume2, _, curve2 = sceneWith(oblique_tube)
    logic2 = CrossSectionLogic(scene2)
    ids = {scene2.GetNthNode(n).GetID() for n in range(scene2.GetNumberOfNodes())}
    original = views.updateCrossSectionViewNodes

    def failing(*arguments, **keywords):
        raise CurvedSectionsError("the view nodes failed")

    views.updateCrossSectionViewNodes = failing
    try:
        with pytest.raises(CurvedSectionsError, match="the view nodes failed"):
            views.computeCrossSectionsWithViews(logic2, volume2, curve2, PARAMETERS)
    finally:
        views.updateCrossSectionViewNodes = original
    assert {scene2.GetNthNode(n).GetID() for n in range(scene2.GetNumberOfNodes())} == ids


def test_a_rotational_series_reports_its_progress_and_can_be_cancelled(oblique_tube):
    from CurvedSectionsLib.Errors import SectionCancelled

    scene, volume, _, curve = sceneWith(oblique_tube)
    stages = []
    CrossSectionLogic(scene).computeRotationSeries(volume, curve, RuledSectionParameters(halfWidthMm=6.0, stepMm=1.0),
                                                   3, lambda fraction, stage: stages.append((fraction, stage)))
    assert [fraction for fraction, _ in stages] == pytest.approx([0, 1 / 3, 2 / 3, 1])
    count = scene.GetNumberOfNodes()

    def cancel(fraction, stage):
        if fraction > 0.5:
            raise SectionCancelled(stage)

    with pytest.raises(SectionCancelled):
        CrossSectionLogic(scene).computeRotationSeries(volume, curve, RuledSectionParameters(halfWidthMm=6.0), 3, cancel)
    assert scene.GetNumberOfNodes() == count


def test_scrolling_view_x_reads_back_the_plane_it_shows(tube_views):
    scene, _, _, _, result, _ = tube_views
    straightened = result.outputs.straightenedVolumeNode
    sliceNode = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    sliceNode.SetLayoutName("X3")
    scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode").SetLayoutName("X3")
    views.showStraightenedVolume(sliceNode, straightened)
    for index in (0, 4, result.frames.count - 1):
        views.setCurrentPlane(straightened, index, sliceNode)
        assert views.planeIndexOfSlice(straightened, sliceNode) == index
    sliceNode.JumpSliceByOffsetting(0.0, 0.0, -(4 + 0.4) * PARAMETERS.spacingMm)  # scrolled between two planes
    assert views.planeIndexOfSlice(straightened, sliceNode) == 4
    sliceNode.JumpSliceByOffsetting(0.0, 0.0, 10.0)  # above the first plane
    assert views.planeIndexOfSlice(straightened, sliceNode) is None
    assert sliceNode.SetOrientationToCoronal()
    assert abs(sliceNode.GetSliceToRAS().GetElement(1, 2)) == pytest.approx(1.0)
    assert views.planeIndexOfSlice(straightened, sliceNode) is None  # along the curve: no one plane
