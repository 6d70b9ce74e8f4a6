"""Nothing lost: inputs are never changed, failures leave outputs as they were, repeating a computation
adds no node and no memory, and requests far too large are refused at once, before allocating."""

import dataclasses
import gc
import hashlib
import time
import tracemalloc

import numpy as np
import pytest
import slicer
from vtk.util import numpy_support

from conftest import arrayChecksum, nodeCount
from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.cli.Demo import saveScene
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import MAX_FREEFORM_PIXELS, MAX_OUTPUT_PIXELS, PARAMETERS_ATTRIBUTE, SectionOutputs
from CurvedSectionsLib.mrml.MrmlAdapters import (MAPPING_REFERENCE_ROLE, addCurve, addVolumeFromArray, createScene,
                                            ijkToRasMatrix)
from CurvedSectionsLib.files.Outputs import writeSectionFolder
from sectionKinds import SECTION_KINDS, assertSectionInvariants, boundaryCurves, computeSection


@pytest.fixture
def small_inputs(a_scene):
    """A 14 x 12 x 10 volume (oblique, 1.5 mm) and a curve through it."""
    ijkToRas = np.eye(4)
    angle = np.deg2rad(20)
    ijkToRas[:3, :3] = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                                 [0, 0, 1]]) * 1.5
    ijkToRas[:3, 3] = [3.0, -4.0, 2.0]
    array = np.random.default_rng(4).integers(-1000, 1000, size=(10, 12, 14)).astype(np.int16)
    volume = addVolumeFromArray(a_scene, array, ijkToRas, "small")
    curve = addCurve(a_scene, [[2.0, 1.0, 8.0], [9.0, 7.0, 9.0], [14.0, 15.0, 7.5], [18.0, 22.0, 8.0]], "small curve")
    return volume, curve


def inputState(volume, curves):
    """Checksums of everything an operation could change on its inputs (the volume and each curve)."""
    transform = volume.GetParentTransformNode()
    state = {
        "voxels": arrayChecksum(slicer.util.arrayFromVolume(volume)),
        "geometry": ijkToRasMatrix(volume).tobytes(),
        "volume transform": volume.GetTransformNodeID(),
        "volume type": slicer.util.arrayFromVolume(volume).dtype.str,
        "transform": None if transform is None else transform.GetMTime(),
    }
    for index, curve in enumerate(curves):
        state[index] = {
            "control points": arrayChecksum(np.array([curve.GetNthControlPointPosition(i)
                                                      for i in range(curve.GetNumberOfControlPoints())])),
            "control points in world": arrayChecksum(np.array([curve.GetNthControlPointPositionWorld(i)
                                                               for i in range(curve.GetNumberOfControlPoints())])),
            "curve type": curve.GetCurveType(),
            "curve transform": curve.GetTransformNodeID(),
        }
    return state


OUTPUT_FIELDS = ("flattenedVolumeNode", "mappingVolumeNode", "surfaceModelNode", "gridOverlayVolumeNode",
                 "distortionVolumeNode")  # the last two: free-form


def outputState(outputs):
    """Everything about the output nodes a failed operation must not change, down to their modified times."""
    state = {}
    for field in OUTPUT_FIELDS:
        node = getattr(outputs, field)
        if node is None:
            continue
        state[field] = {"name": node.GetName(), "modified": node.GetMTime(),
                        "attribute": node.GetAttribute(PARAMETERS_ATTRIBUTE),
                        "mapping": node.GetNodeReferenceID(MAPPING_REFERENCE_ROLE)}
        if node.IsA("vtkMRMLVolumeNode"):
            state[field].update(voxels=hashlib.sha256(slicer.util.arrayFromVolume(node).tobytes()).hexdigest(),
                                geometry=ijkToRasMatrix(node).tobytes(),
                                imageModified=node.GetImageData().GetMTime())
        else:
            polyData = node.GetPolyData()
            state[field].update(points=arrayChecksum(slicer.util.arrayFromModelPoints(node)),
                                cells=polyData.GetNumberOfCells(), polyDataModified=polyData.GetMTime(),
                                scalars=arrayChecksum(numpy_support.vtk_to_numpy(polyData.GetPointData().GetScalars())))
        display = node.GetDisplayNode()
        state[field]["display"] = display and (display.GetMTime(), display.GetColorNodeID())
    return state


# Parameters each kind refuses (besides a zero step, an unknown interpolation and a request far too large).
BAD_PARAMETERS = {
    "ruled": {"negative half-width": {"halfWidthMm": -1.0}, "NaN half-width": {"halfWidthMm": float("nan")},
              "NaN rotation": {"rotationDeg": float("nan")}},
    "freeform": {"u0 past 1": {"referenceU": 1.5}, "NaN u0": {"referenceU": float("nan")},
                 "a zero plane normal": {"planeNormal_RAS": (0.0, 0.0, 0.0)},
                 "a NaN plane normal": {"planeNormal_RAS": (float("nan"), 0.0, 1.0)},
                 "a negative band": {"bandMm": -2.0}, "a zero grid spacing": {"gridSpacingMm": 0.0}},
}


def test_no_operation_changes_its_inputs(section_kind, a_scene, small_inputs, tmp_path):
    volume, curve = small_inputs
    curves = boundaryCurves(section_kind, a_scene, [curve], halfWidthMm=6)
    before = inputState(volume, curves)
    outputs = None
    for interpolation in ("nearest", "linear", "cubic"):
        result = computeSection(section_kind, a_scene, volume, curves, stepMm=0.7, halfWidthMm=6,
                                interpolation=interpolation, outputs=outputs)
        outputs = result.outputs
        assertSectionInvariants(result, volume)
        assert inputState(volume, curves) == before
    writeSectionFolder(str(tmp_path / "folder"), result)
    FileIO.writeCurve(str(tmp_path / "curve.mrk.json"), curve)
    saveScene(a_scene, str(tmp_path / "scene"), "scene.mrml")
    assert inputState(volume, curves) == before
    for bad in [{"stepMm": 0}, {"interpolation": "sinc"}, {"stepMm": 1e-4}, *BAD_PARAMETERS[section_kind].values()]:
        with pytest.raises(CurvedSectionsError):
            computeSection(section_kind, a_scene, volume, curves, **{"stepMm": 0.7, "halfWidthMm": 6, **bad})
        assert inputState(volume, curves) == before
    labels = addVolumeFromArray(a_scene, (slicer.util.arrayFromVolume(volume) > 0).astype(np.uint8),
                                ijkToRasMatrix(volume), "labels", labelmap=True)
    labelsBefore = inputState(labels, curves)
    computeSection(section_kind, a_scene, labels, curves, stepMm=0.7, halfWidthMm=6)
    assert inputState(labels, curves) == labelsBefore


def badRequests(kind, scene, volume, curves, first):
    """(name, volume, curves, parameter overrides, outputs) that must each fail without touching anything,
    after the section first."""
    outputs = first.outputs
    otherScene = createScene()
    onePoint = boundaryCurves(kind, scene, [addCurve(scene, [[1.0, 2.0, 3.0]], "one point")])
    vectorVolume = scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", "vector")
    scalarVolume = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode")
    requests = [
        ("zero step", volume, curves, {"stepMm": 0.0}, outputs),
        ("unknown interpolation", volume, curves, {"interpolation": "sinc"}, outputs),
        ("a request far too large", volume, curves, {"stepMm": 1e-4}, outputs),
        *[(name, volume, curves, overrides, outputs) for name, overrides in BAD_PARAMETERS[kind].items()],
        ("a curve of one point", volume, onePoint, {}, outputs),
        ("no volume", None, curves, {}, outputs),
        ("a vector volume", vectorVolume, curves, {}, outputs),
        ("the input as an output", volume, curves, {}, dataclasses.replace(outputs, flattenedVolumeNode=volume)),
        # The others would be written before the surface if the classes were not checked first.
        ("a volume given as the surface", volume, curves, {}, dataclasses.replace(
            outputs, surfaceModelNode=scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode"))),
        ("one node given for two outputs", volume, curves, {}, dataclasses.replace(
            outputs, curvesModelNode=outputs.surfaceModelNode)),
        ("an output of another scene", volume, curves, {}, dataclasses.replace(
            outputs, mappingVolumeNode=otherScene.AddNewNodeByClass("vtkMRMLVectorVolumeNode"))),
    ]
    if kind == "freeform":
        # Planes along the reference curve (their normal across it, in the surface) do not cut the surface across it.
        reference = first.flattening.reference
        along = np.cross(reference.points_RAS[-1] - reference.points_RAS[0], reference.normals_RAS[len(reference.t) // 2])
        requests += [
            ("planes along the reference curve", volume, curves, {"planeNormal_RAS": tuple(along)}, outputs),
            ("a curve given twice", volume, [curves[0], curves[0]], {}, outputs),
            ("a curve as an output", volume, curves, {}, dataclasses.replace(outputs, surfaceModelNode=curves[1])),
            ("a scalar volume as the distortion map", volume, curves, {}, dataclasses.replace(
                outputs, distortionVolumeNode=scalarVolume)),
            ("a model as the grid overlay", volume, curves, {}, dataclasses.replace(
                outputs, gridOverlayVolumeNode=scene.AddNewNodeByClass("vtkMRMLModelNode"))),
        ]
    return requests


def test_a_failed_operation_leaves_every_output_node_and_the_scene_as_they_were(
        section_kind, a_scene, small_inputs):
    volume, curve = small_inputs
    curves = boundaryCurves(section_kind, a_scene, [curve], halfWidthMm=5)
    first = computeSection(section_kind, a_scene, volume, curves, stepMm=0.8, halfWidthMm=5)
    before, inputsBefore = outputState(first.outputs), inputState(volume, curves)
    for name, badVolume, badCurves, overrides, outputs in badRequests(section_kind, a_scene, volume, curves, first):
        count = nodeCount(a_scene)
        with pytest.raises(CurvedSectionsError):
            computeSection(section_kind, a_scene, badVolume, badCurves,
                           **{"stepMm": 0.8, "halfWidthMm": 5, **overrides}, outputs=outputs)
        assert nodeCount(a_scene) == count, name
        assert outputState(first.outputs) == before, name
        assert inputState(volume, curves) == inputsBefore, name


def residentMegabytes():
    with open("/proc/self/statm") as file:
        return int(file.read().split()[1]) * 4096 / 1e6


def test_repeating_a_computation_a_hundred_times_adds_no_node_and_no_memory(section_kind, a_scene, small_inputs):
    volume, curve = small_inputs
    curves = boundaryCurves(section_kind, a_scene, [curve], halfWidthMm=6)
    stepMm = {"ruled": 0.5, "freeform": 1.5}[section_kind]  # a free-form section takes 30 times longer
    tracemalloc.start()  # before the warm-up, so that what it allocates and frees again is not counted
    result = computeSection(section_kind, a_scene, volume, curves, stepMm=stepMm, halfWidthMm=6)
    for _ in range(10):  # warm up: caches, first-time allocations
        result = computeSection(section_kind, a_scene, volume, curves, stepMm=stepMm, halfWidthMm=6,
                                outputs=result.outputs)
    gc.collect()
    count, rss, traced = nodeCount(a_scene), residentMegabytes(), tracemalloc.get_traced_memory()[0]
    for _ in range(100):
        result = computeSection(section_kind, a_scene, volume, curves, stepMm=stepMm, halfWidthMm=6,
                                outputs=result.outputs)
    gc.collect()
    tracedGrowth = tracemalloc.get_traced_memory()[0] - traced
    tracemalloc.stop()
    assert nodeCount(a_scene) == count
    # One image, mapping and mesh of these 28 x 54 pixels take about 80 kB: a leak of them would show at once.
    assert tracedGrowth < 100_000, f"{tracedGrowth} bytes more held by Python after 100 runs"
    assert residentMegabytes() - rss < 8.0, "resident memory grew"


def test_making_and_dropping_scenes_frees_them():
    createScene()
    gc.collect()
    rss = residentMegabytes()
    for _ in range(40):
        scene = createScene()
        addVolumeFromArray(scene, np.zeros((20, 20, 20), np.float32), np.eye(4))
        del scene
    gc.collect()
    assert residentMegabytes() - rss < 10.0  # a scene kept alive holds 2.5 MB of colour tables: 100 MB


# Sizes (columns x rows) of the ruled image, and of the free-form mesh through the curve and its copies moved
# the half-width to either side along the ruling (the same surface): it covers the curve's ends and the width
# up to a whole step more (Slicer keeps curve points in single precision: 199.99 mm becomes 199.990005 mm).
@pytest.mark.parametrize("curvePoints, stepMm, halfWidthMm, sizes", [
    ([[0.0, 0, 0], [19999.0, 0, 0]], 1.0, 9999.5, ("20000 x 19999", "20000 x 20001")),  # 20000 mm long and wide
    ([[0.0, 0, 0], [199.99, 0, 0]], 0.01, 99.995, ("20000 x 19999", "20001 x 20001")),  # the same in 0.01 mm pixels
    ([[0.0, 0, 0], [1.6e7, 0, 0]], 1.0, 1.0, ("16000001 x 3",) * 2),  # 16 km long: a directrix of 16 million samples
    ([[0.0, 0, 0], [1e4, 0, 0], [1e4, 1e4, 0], [0, 1e4, 0], [0, 0, 0]], 0.01, 1.0, ("4000001 x 201",) * 2),
    ([[0.0, 0, 0], [0, 0, 1e5]], 0.01, 0.01, ("10000001 x 3",) * 2),  # along S: the fallback ruling
])
def test_a_request_far_too_large_fails_at_once_saying_how_large_it_would_be(
        section_kind, a_scene, curvePoints, stepMm, halfWidthMm, sizes):
    volume = addVolumeFromArray(a_scene, np.zeros((4, 4, 4), np.int16), np.eye(4))
    curve = addCurve(a_scene, curvePoints)
    curve.SetCurveTypeToLinear()
    curves = boundaryCurves(section_kind, a_scene, [curve], halfWidthMm, spread=0.0)
    count = nodeCount(a_scene)
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(CurvedSectionsError) as error:
        computeSection(section_kind, a_scene, volume, curves, stepMm=stepMm, halfWidthMm=halfWidthMm)
    seconds = time.perf_counter() - start
    peakBytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert seconds < 1.0
    assert peakBytes < 20e6, f"{peakBytes / 1e6:.0f} MB allocated before refusing"
    message = str(error.value)
    size = sizes[SECTION_KINDS.index(section_kind)]
    limit = (f"over the limit of {MAX_OUTPUT_PIXELS:,} pixels" if section_kind == "ruled"
             else f"over the limit of {MAX_FREEFORM_PIXELS:,} points")
    assert f"would be {size} = " in message and limit in message, message
    assert nodeCount(a_scene) == count


def test_a_free_form_section_as_large_as_the_largest_ruled_one_fails_at_once(a_scene):
    # 4000 x 4000 pixels: its flattening's 16 000 x 16 000 samples would take 80 GB and an hour.
    volume = addVolumeFromArray(a_scene, np.zeros((4, 4, 4), np.int16), np.eye(4))
    curves = [addCurve(a_scene, [[0.0, 0.0, z], [3999.0, 0.0, z]]) for z in (0.0, 3999.0)]
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(CurvedSectionsError) as error:
        computeSection("freeform", a_scene, volume, curves, stepMm=1.0)
    seconds = time.perf_counter() - start
    peakBytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert seconds < 1.0 and peakBytes < 20e6
    assert 4000 * 4000 <= MAX_OUTPUT_PIXELS
    assert str(error.value) == ("the surface mesh would be 4000 x 4000 = 16,000,000 points, over the limit of "
                                f"{MAX_FREEFORM_PIXELS:,} points; use a larger step")


def test_the_free_form_size_limit_is_checked_on_the_flattening_before_it_samples_the_surface():
    from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
    from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface

    # 100 mm curves 100 mm apart at a 1 mm step: 101 x 101 pixels, 101 lines of 401 samples each.
    surface = CoonsSurface([[[0.0, 0.0, z], [100.0, 0.0, z]] for z in (0.0, 100.0)])
    tracemalloc.start()
    with pytest.raises(CurvedSectionsError) as error:
        flattenSurface(surface, stepMm=1.0, maxPixels=401 * 101 // 4)
    peakBytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peakBytes < 2e6  # the samples would take some 4 MB
    assert str(error.value) == ("the flattening's sampling (4 samples a pixel along the lines) would be 101 x 401 = "
                                "40,501 samples, over the limit of 40,500 samples; use a larger step")
    flattening = flattenSurface(surface, stepMm=1.0, maxPixels=101 * 101)
    assert flattening.shape == (101, 101) and flattening.covered.all()  # lines 50 mm either side of C'_u0, to 1e-14
