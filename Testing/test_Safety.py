"""Nothing lost: inputs are never changed, failures leave outputs as they were, repeating a computation
adds no node and no memory, and requests far too large are refused at once, before allocating."""

import gc
import hashlib
import time
import tracemalloc

import numpy as np
import pytest
import slicer
from vtk.util import numpy_support

from conftest import arrayChecksum, nodeCount
from CurvedSectionsLib import FileIO
from CurvedSectionsLib.Demo import saveScene
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import MAX_OUTPUT_PIXELS, PARAMETERS_ATTRIBUTE, SectionOutputs
from CurvedSectionsLib.MrmlAdapters import (MAPPING_REFERENCE_ROLE, addCurve, addVolumeFromArray, createScene,
                                            ijkToRasMatrix)
from CurvedSectionsLib.Outputs import writeSectionFolder
from sectionKinds import computeSection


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


def inputState(volume, curve):
    """Checksums of everything an operation could change on its inputs."""
    transform = volume.GetParentTransformNode()
    return {
        "voxels": arrayChecksum(slicer.util.arrayFromVolume(volume)),
        "geometry": ijkToRasMatrix(volume).tobytes(),
        "volume transform": volume.GetTransformNodeID(),
        "volume type": slicer.util.arrayFromVolume(volume).dtype.str,
        "control points": arrayChecksum(np.array([curve.GetNthControlPointPosition(i)
                                                  for i in range(curve.GetNumberOfControlPoints())])),
        "control points in world": arrayChecksum(np.array([curve.GetNthControlPointPositionWorld(i)
                                                           for i in range(curve.GetNumberOfControlPoints())])),
        "curve type": curve.GetCurveType(),
        "curve transform": curve.GetTransformNodeID(),
        "transform": None if transform is None else transform.GetMTime(),
    }


def outputState(outputs):
    """Everything about the output nodes a failed operation must not change, down to their modified times."""
    state = {}
    for field in ("flattenedVolumeNode", "mappingVolumeNode", "surfaceModelNode"):
        node = getattr(outputs, field)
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


def test_no_operation_changes_its_inputs(section_kind, a_scene, small_inputs, tmp_path):
    volume, curve = small_inputs
    before = inputState(volume, curve)
    outputs = None
    for interpolation in ("nearest", "linear", "cubic"):
        result = computeSection(section_kind, a_scene, volume, [curve], stepMm=0.7, halfWidthMm=6,
                                interpolation=interpolation, outputs=outputs)
        outputs = result.outputs
        assert inputState(volume, curve) == before
    writeSectionFolder(str(tmp_path / "folder"), result)
    FileIO.writeCurve(str(tmp_path / "curve.mrk.json"), curve)
    saveScene(a_scene, str(tmp_path / "scene"), "scene.mrml")
    assert inputState(volume, curve) == before
    for bad in ({"stepMm": 0}, {"interpolation": "sinc"}, {"stepMm": 1e-4}, {"halfWidthMm": float("nan")}):
        with pytest.raises(CurvedSectionsError):
            computeSection(section_kind, a_scene, volume, [curve], **{"stepMm": 0.7, "halfWidthMm": 6, **bad})
        assert inputState(volume, curve) == before
    labels = addVolumeFromArray(a_scene, (slicer.util.arrayFromVolume(volume) > 0).astype(np.uint8),
                                ijkToRasMatrix(volume), "labels", labelmap=True)
    labelsBefore = inputState(labels, curve)
    computeSection(section_kind, a_scene, labels, [curve], stepMm=0.7, halfWidthMm=6)
    assert inputState(labels, curve) == labelsBefore


def badRequests(scene, volume, curve, outputs):
    """(name, volume, curve, parameter overrides, outputs) that must each fail without touching anything."""
    otherScene = createScene()
    onePoint = addCurve(scene, [[1.0, 2.0, 3.0]], "one point")
    vectorVolume = scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", "vector")
    return [
        ("zero step", volume, curve, {"stepMm": 0.0}, outputs),
        ("negative half-width", volume, curve, {"halfWidthMm": -1.0}, outputs),
        ("unknown interpolation", volume, curve, {"interpolation": "sinc"}, outputs),
        ("NaN rotation", volume, curve, {"rotationDeg": float("nan")}, outputs),
        ("a request far too large", volume, curve, {"stepMm": 1e-4}, outputs),
        ("a curve of one point", volume, onePoint, {}, outputs),
        ("no volume", None, curve, {}, outputs),
        ("a vector volume", vectorVolume, curve, {}, outputs),
        ("the input as an output", volume, curve, {}, SectionOutputs(
            flattenedVolumeNode=volume, mappingVolumeNode=outputs.mappingVolumeNode,
            surfaceModelNode=outputs.surfaceModelNode)),
        # The others would be written before the surface if the classes were not checked first.
        ("a volume given as the surface", volume, curve, {}, SectionOutputs(
            flattenedVolumeNode=outputs.flattenedVolumeNode, mappingVolumeNode=outputs.mappingVolumeNode,
            surfaceModelNode=scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode"))),
        ("one node given for two outputs", volume, curve, {}, SectionOutputs(
            flattenedVolumeNode=outputs.flattenedVolumeNode, mappingVolumeNode=outputs.mappingVolumeNode,
            surfaceModelNode=outputs.surfaceModelNode, curvesModelNode=outputs.surfaceModelNode)),
        ("an output of another scene", volume, curve, {}, SectionOutputs(
            flattenedVolumeNode=outputs.flattenedVolumeNode, surfaceModelNode=outputs.surfaceModelNode,
            mappingVolumeNode=otherScene.AddNewNodeByClass("vtkMRMLVectorVolumeNode"))),
    ]


def test_a_failed_operation_leaves_every_output_node_and_the_scene_as_they_were(
        section_kind, a_scene, small_inputs):
    volume, curve = small_inputs
    first = computeSection(section_kind, a_scene, volume, [curve], stepMm=0.8, halfWidthMm=5)
    before, inputsBefore = outputState(first.outputs), inputState(volume, curve)
    for name, badVolume, badCurve, overrides, outputs in badRequests(a_scene, volume, curve, first.outputs):
        count = nodeCount(a_scene)
        with pytest.raises(CurvedSectionsError):
            computeSection(section_kind, a_scene, badVolume, [badCurve],
                           **{"stepMm": 0.8, "halfWidthMm": 5, **overrides}, outputs=outputs)
        assert nodeCount(a_scene) == count, name
        assert outputState(first.outputs) == before, name
        assert inputState(volume, curve) == inputsBefore, name


def residentMegabytes():
    with open("/proc/self/statm") as file:
        return int(file.read().split()[1]) * 4096 / 1e6


def test_repeating_a_computation_a_hundred_times_adds_no_node_and_no_memory(section_kind, a_scene, small_inputs):
    volume, curve = small_inputs
    tracemalloc.start()  # before the warm-up, so that what it allocates and frees again is not counted
    result = computeSection(section_kind, a_scene, volume, [curve], stepMm=0.5, halfWidthMm=6)
    for _ in range(10):  # warm up: caches, first-time allocations
        result = computeSection(section_kind, a_scene, volume, [curve], stepMm=0.5, halfWidthMm=6,
                                outputs=result.outputs)
    gc.collect()
    count, rss, traced = nodeCount(a_scene), residentMegabytes(), tracemalloc.get_traced_memory()[0]
    for _ in range(100):
        result = computeSection(section_kind, a_scene, volume, [curve], stepMm=0.5, halfWidthMm=6,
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


@pytest.mark.parametrize("curvePoints, stepMm, halfWidthMm, size", [
    ([[0.0, 0, 0], [19999.0, 0, 0]], 1.0, 9999.5, "20000 x 19999"),  # 20000 mm long, 20000 mm wide
    ([[0.0, 0, 0], [199.99, 0, 0]], 0.01, 99.995, "20000 x 19999"),  # the same in 0.01 mm pixels
    ([[0.0, 0, 0], [1.6e7, 0, 0]], 1.0, 1.0, "16000001 x 3"),  # 16 km long: a directrix of 16 million samples
    ([[0.0, 0, 0], [1e4, 0, 0], [1e4, 1e4, 0], [0, 1e4, 0], [0, 0, 0]], 0.01, 1.0, "4000001 x 201"),
    ([[0.0, 0, 0], [0, 0, 1e5]], 0.01, 0.01, "10000001 x 3"),  # along S: the fallback ruling
])
def test_a_request_far_too_large_fails_at_once_saying_how_large_it_would_be(
        section_kind, a_scene, curvePoints, stepMm, halfWidthMm, size):
    volume = addVolumeFromArray(a_scene, np.zeros((4, 4, 4), np.int16), np.eye(4))
    curve = addCurve(a_scene, curvePoints)
    curve.SetCurveTypeToLinear()
    count = nodeCount(a_scene)
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(CurvedSectionsError) as error:
        computeSection(section_kind, a_scene, volume, [curve], stepMm=stepMm, halfWidthMm=halfWidthMm)
    seconds = time.perf_counter() - start
    peakBytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert seconds < 1.0
    assert peakBytes < 20e6, f"{peakBytes / 1e6:.0f} MB allocated before refusing"
    message = str(error.value)
    assert f"would be {size} = " in message and f"over the limit of {MAX_OUTPUT_PIXELS:,} pixels" in message
    assert nodeCount(a_scene) == count
