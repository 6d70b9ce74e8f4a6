"""Coverage of a free-form flattening and the automatic plane orientation (issue 20), on known geometry."""

import numpy as np
import pytest

from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.geometry.flattening import Coverage, Orientation
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.Logic import FreeformSectionParameters, SectionLogic
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve
from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS


def ribCurves(drift=25.0):
    """Three curves on three axial slices (z = 0, 20, 40), of unequal extent, drifting sideways (the rib cage)."""
    curves = []
    for k, half in enumerate((60.0, 90.0, 120.0)):
        s = np.linspace(-1.0, 1.0, 60)
        curves.append(np.column_stack((k * drift + half * s, 40.0 * np.cos(1.2 * s), np.full(60, 20.0 * k))))
    return curves


def parallelSliceCurves():
    """Three arcs of the same radius on parallel slices, straight above one another: a cylinder's part."""
    angle = np.linspace(0.2, 2.6, 50)
    return [np.column_stack((30 * np.cos(angle), 30 * np.sin(angle), np.full(50, z))) for z in (0.0, 25.0, 50.0)]


def twistedCurves():
    """Segments turning 30 degrees a curve about the axis they are stacked along: a twisted ruled surface."""
    curves = []
    for k, z in enumerate((0.0, 20.0, 40.0, 60.0)):
        angle = np.radians(30.0 * k)
        s = np.linspace(-40.0, 40.0, 40)
        curves.append(np.column_stack((s * np.cos(angle), s * np.sin(angle), np.full(40, z))))
    return curves


def planeCurves():
    """Straight parallel segments in the plane z = 0: a 100 x 60 mm rectangle."""
    s = np.linspace(0.0, 100.0, 30)
    return [np.column_stack((s, np.full(30, y), np.zeros(30))) for y in (0.0, 30.0, 60.0)]


def test_coverage_of_a_flat_rectangle_is_its_area_whatever_the_normal_across_it():
    surface = CoonsSurface(planeCurves())
    area = Coverage.surfaceAreaMm2(surface)
    assert area == pytest.approx(6000.0, rel=1e-6)
    flattened = flattenSurface(surface, 0.5, (0, 1, 0), 1.0)
    # pixel centres from edge to edge: 101 x 61 pixels of 1 mm^2 (half a pixel beyond each edge)
    assert Coverage.coveredAreaMm2(flattened) == pytest.approx(101 * 61, rel=1e-3)
    assert Coverage.leftOut(flattened, surface) == []
    tilted = flattenSurface(surface, 0.5, (0.5, 1, 0), 1.0)  # planes at 27 degrees: two corners are left out
    value = Coverage.coverage(tilted, area)
    # the planes 0.5 (x - 50) + (y - y0) = 0 through C_u0 (x = 50, y0 in [0, 60]) miss the triangles
    # y < 25 - x / 2 and y > 85 - x / 2: 50 x 25 / 2 mm^2 each
    assert value == pytest.approx(1.0 - 2 * 625.0 / 6000.0, abs=0.01)
    assert 1 - sum(part["fraction"] for part in Coverage.leftOut(tilted, surface)) == pytest.approx(value, abs=0.04)  # a coarse grid
    sides = {part["side"] for part in Coverage.leftOut(tilted, surface)}
    assert sides <= {"toward t start", "toward t end"} and sides


def test_pixel_areas_follow_the_mapping_not_the_pixel_count():
    stepMm = 1.0
    y, x = np.mgrid[0:20, 0:10].astype(float)
    mapping = np.stack((2.0 * x, y, np.zeros_like(x)), axis=-1)  # each pixel 2 mm wide on the surface
    covered = np.ones(x.shape, dtype=bool)
    assert Coverage.pixelAreasMm2(mapping, covered, stepMm).sum() == pytest.approx(400.0)
    covered[:, 5:] = False
    mapping[~covered] = np.nan
    assert Coverage.pixelAreasMm2(mapping, covered, stepMm).sum() == pytest.approx(200.0)


def test_rib_cage_default_covers_the_surface_where_the_main_axis_does_not():
    surface = CoonsSurface(ribCurves())
    area = Coverage.surfaceAreaMm2(surface)
    mainAxis = Coverage.coverage(flattenSurface(surface, 0.5, None, 1.0), area)
    sliceNormal = Coverage.coverage(flattenSurface(surface, 0.5, (0, 0, 1), 1.0), area)
    assert mainAxis < 0.6 and sliceNormal > 0.97
    choice = Orientation.chooseNormal(surface, 0.5, 1.0)
    assert choice.normal_RAS @ np.array([0, 0, 1.0]) > 0.999
    assert choice.coverage > 0.95 and choice.coverages["main axis"] < 0.6
    assert "automatic:" in choice.describe() and "main axis" in choice.describe()
    flattened, text, kind = Orientation.flattenOriented(surface, 0.5, None, 1.0)
    assert Coverage.coverage(flattened, area) > 0.97 and kind == choice.kind
    # the main axis leaves out a part toward the longest curve's ends; reported, and warned about
    parts = Coverage.leftOut(flattenSurface(surface, 0.5, None, 1.0), surface)
    assert sum(part["fraction"] for part in parts) == pytest.approx(1 - mainAxis, abs=0.08)
    assert "curve 3" in parts[0]["between"]
    assert Coverage.coverageWarning(mainAxis, parts).startswith(f"the flattened image shows only {100 * mainAxis:.0f}%")
    assert Coverage.coverageWarning(0.95, parts) is None


def test_slice_normal_is_a_candidate_only_where_the_curves_lie_on_parallel_slices():
    assert "slice normal" in Orientation.candidateNormals(CoonsSurface(parallelSliceCurves()), 0.5)
    bent = parallelSliceCurves()
    bent[1] = bent[1] + np.array([0.0, 0.0, 1.0]) * np.linspace(0, 5, 50)[:, None]
    candidates = Orientation.candidateNormals(CoonsSurface(bent), 0.5)
    assert "slice normal" not in candidates and "curve planes" in candidates


@pytest.mark.parametrize("curves", [ribCurves(), ribCurves(drift=10.0), parallelSliceCurves(), twistedCurves()],
                         ids=["ribs", "ribs-small-drift", "parallel-slices", "twisted"])
def test_default_covers_95_percent_wherever_some_candidate_does(curves):
    surface = CoonsSurface(curves)
    area = Coverage.surfaceAreaMm2(surface)
    best = 0.0
    for normal in Orientation.candidateNormals(surface, 0.5).values():
        try:
            best = max(best, Coverage.coverage(flattenSurface(surface, 0.5, normal, 1.0), area))
        except Exception:  # a candidate that breaks the paper's properties
            continue
    flattened, _, _ = Orientation.flattenOriented(surface, 0.5, None, 1.0)
    assert best >= 0.95
    assert Coverage.coverage(flattened, area) >= 0.95
    again, _, _ = Orientation.flattenOriented(surface, 0.5, None, 1.0)  # deterministic
    np.testing.assert_array_equal(again.planeNormal_RAS, flattened.planeNormal_RAS)


def test_a_previous_choice_stays_unless_another_is_clearly_better():
    surface = CoonsSurface(ribCurves())
    choice = Orientation.chooseNormal(surface, 0.5, 1.0)
    second = choice.ranked[1]
    if choice.coverages[second] >= choice.coverage - Orientation.STABILITY_MARGIN:
        assert Orientation.chooseNormal(surface, 0.5, 1.0, previousKind=second).kind == second
    assert Orientation.chooseNormal(surface, 0.5, 1.0, previousKind="main axis").kind == choice.kind  # 40 points


def test_logic_reports_coverage_and_keeps_the_choice_when_a_point_moves_15_mm(a_scene, a_phantom_volume_node):
    phantom_curves = ribCurves()
    centre = np.array([0.0, 0.0, 0.0])
    nodes = [addCurve(a_scene, points + centre, f"rib{k}") for k, points in enumerate(phantom_curves)]
    logic = SectionLogic(a_scene)
    result = logic.computeFreeformSection(a_phantom_volume_node, nodes, FreeformSectionParameters(stepMm=2.0))
    summary = result.summary()
    assert summary["coverage"] > 0.95 and summary["planeNormalChoice"].startswith("automatic:")
    assert not any("shows only" in warning for warning in summary["warnings"])
    kind = logic._orientationChoices[tuple(node.GetID() for node in nodes)][0]
    moved = nodes[1].GetNthControlPointPosition(30)
    nodes[1].SetNthControlPointPosition(30, moved[0] + 15.0, moved[1], moved[2])
    preview = logic.computeFreeformSection(a_phantom_volume_node, nodes,
                                           FreeformSectionParameters(stepMm=2.0, preview=True))
    assert logic._orientationChoices[tuple(node.GetID() for node in nodes)][0] == kind
    full = logic.computeFreeformSection(a_phantom_volume_node, nodes, FreeformSectionParameters(stepMm=2.0))
    assert logic._orientationChoices[tuple(node.GetID() for node in nodes)][0] == kind
    assert full.flattening.planeNormal_RAS @ result.flattening.planeNormal_RAS > 0.99
    assert abs(preview.coverage - full.coverage) < 0.05
    given = logic.computeFreeformSection(a_phantom_volume_node, nodes,
                                         FreeformSectionParameters(stepMm=2.0, planeNormal_RAS=(0.35, 0.06, 0.94)))
    np.testing.assert_allclose(given.flattening.planeNormal_RAS, np.array([0.35, 0.06, 0.94]) / np.linalg.norm(
        [0.35, 0.06, 0.94]), atol=1e-12)
    assert given.summary()["planeNormalChoice"].startswith("given")


def test_demo_aorta_tree_coverage_is_kept_and_its_left_out_part_named(a_small_phantom):
    surface = CoonsSurface(aortaTreeBoundaryCurves_RAS(a_small_phantom))
    area = Coverage.surfaceAreaMm2(surface)
    former = Coverage.coverage(flattenSurface(surface, 0.5, None, 1.0), area)
    flattened, text, kind = Orientation.flattenOriented(surface, 0.5, None, 1.0)
    assert Coverage.coverage(flattened, area) >= former - 1e-9 and former > 0.8
    parts = Coverage.leftOut(flattened, surface)
    assert parts[0]["between"] == [surface.curves[0].name, surface.curves[1].name]


def test_low_coverage_is_a_warning_on_stderr_in_the_report_and_in_the_batch_summary(a_small_phantom, tmp_path,
                                                                                   capsys, caplog):
    import json

    from CurvedSectionsLib.cli.Batch import readSummary
    from CurvedSectionsLib.cli.Cli import main
    from CurvedSectionsLib.files import FileIO
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene

    FileIO.writeImage(str(tmp_path / "phantom.nii.gz"), a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    scene = createScene()
    names = []
    for index, points in enumerate(ribCurves()):
        names.append(f"rib{index}.mrk.json")
        FileIO.writeCurve(str(tmp_path / names[-1]), addCurve(scene, points, f"rib{index}"))
    tilted = "-0.35,-0.06,0.94"  # LPS: the main axis the rib cage had (issue 20), RAS (0.35, 0.06, 0.94)
    curveArguments = [item for name in names for item in ("--curve", tmp_path / name)]
    assert main(["freeform", "--volume", str(tmp_path / "phantom.nii.gz"), *map(str, curveArguments), "--step", "2",
                 f"--plane-normal={tilted}", "--out", str(tmp_path / "tilted")]) == 0
    # on stderr: by the logging (the command's own handler in a process of its own; pytest's here), or by the command
    assert "shows only" in capsys.readouterr().err + caplog.text
    report = json.loads((tmp_path / "tilted" / "report.json").read_text())
    assert report["coverage"] < 0.9 and report["planeNormalChoice"].startswith("given")
    assert any("shows only" in warning for warning in report["warnings"]) and report["leftOut"]
    assert {"between", "side", "fraction"} == set(report["leftOut"][0])
    (tmp_path / "manifest.csv").write_text("case,type,volume,curves,step,plane-normal\n"
                                           f"default,freeform,phantom.nii.gz,{';'.join(names)},2,\n"
                                           f'tilted,freeform,phantom.nii.gz,{";".join(names)},2,"{tilted}"\n')
    assert main(["batch", "--manifest", str(tmp_path / "manifest.csv"), "--out", str(tmp_path / "batch")]) == 0
    rows = {row["case"]: row for row in readSummary(tmp_path / "batch")}
    assert "shows only" in rows["tilted"]["warnings"] and "shows only" not in rows["default"]["warnings"]
    default = json.loads((tmp_path / "batch" / "default" / "report.json").read_text())
    assert default["coverage"] > 0.95 and default["planeNormalChoice"].startswith("automatic:")


def roughMapping(seed: int, shape):
    """A bent sheet's points with noise, NaN pixels, a NaN row and column, single NaN or infinite coordinates."""
    rng = np.random.default_rng(seed)
    j, i = np.meshgrid(np.arange(shape[0], dtype=float), np.arange(shape[1], dtype=float), indexing="ij")
    mapping = np.stack([0.4 * i, 0.4 * j + 3 * np.sin(0.05 * i), 5 * np.cos(0.03 * j)], axis=-1)
    mapping += rng.normal(0.0, 0.05, mapping.shape)
    mapping[rng.random(shape) < 0.1] = np.nan
    if min(shape) > 4:
        mapping[rng.integers(shape[0])] = np.nan
        mapping[:, rng.integers(shape[1])] = np.nan
    single = rng.random(mapping.shape) < 0.01
    mapping[single] = rng.choice([np.nan, np.inf, -np.inf], size=int(single.sum()))
    covered = np.all(np.isfinite(mapping), axis=-1) ^ (rng.random(shape) < 0.03)
    return mapping, covered


@pytest.mark.parametrize("shape", [(57, 83), (1, 7), (7, 1), (2, 2), (1, 1), (3, 300)])
def test_compiled_pixel_and_mesh_areas_are_the_numpy_paths_bit_for_bit(shape):
    from CurvedSectionsLib.compute import Backend
    from CurvedSectionsLib.geometry.CoonsMesh import gridAreaMm2
    if Backend.distortionKernels() is None:
        pytest.skip(f"compiled kernels unavailable: {Backend.unavailableReason()}")
    surface = CoonsSurface(ribCurves())
    flattened = flattenSurface(surface, 0.5, None, 1.5)
    grid = surface.sampleGrid(1.5)
    cases = [roughMapping(seed, shape) for seed in range(3)] + [(flattened.mapping_RAS, flattened.covered)]
    with np.errstate(invalid="ignore", over="ignore"):
        for mapping, covered in cases:
            with Backend.compiledKernels(False):
                expected = Coverage.pixelAreasMm2(mapping, covered, 0.4)
            assert not np.any(np.isnan(expected[~covered]))
            np.testing.assert_array_equal(Coverage.pixelAreasMm2(mapping, covered, 0.4), expected)
        for points in (grid.points_RAS, np.nan_to_num(roughMapping(5, (40, 31))[0], posinf=9.0, neginf=-9.0)):
            with Backend.compiledKernels(False):
                expected = gridAreaMm2(points)
            assert gridAreaMm2(points) == expected > 0
