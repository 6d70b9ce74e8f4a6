"""Progress and cancellation of the headless logic: progress(fraction, message) is called between the stages
with fractions rising from 0 to 1, and a SectionCancelled raised from it stops the computation with the scene
exactly as it was (no node added, none changed, inputs and given outputs untouched); a later run gives the
same section as a fresh one."""

import numpy as np
import pytest
import slicer

from conftest import arrayChecksum, nodeCount
from CurvedSectionsLib.Errors import CurvedSectionsError, SectionCancelled
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addVolumeFromArray, nodesByClass
from sectionKinds import SECTION_KINDS, boundaryCurves
from test_Safety import inputState, outputState

STEP_MM = 2.0
HALF_WIDTH_MM = 16.0
SLAB = {"slabMode": "max", "slabThicknessMm": 4.0, "slabSampleCount": 5}


class Recorder:
    """A progress callback that records its calls and raises SectionCancelled at call number cancelAt."""

    def __init__(self, cancelAt=None):
        self.calls = []
        self.cancelAt = cancelAt

    def __call__(self, fraction, message):
        self.calls.append((fraction, message))
        if len(self.calls) - 1 == self.cancelAt:
            raise SectionCancelled(message)


def compute(kind, logic, volume, curves, progress=None, outputs=None, slab=False, stepMm=STEP_MM):
    """A section of this kind through curves (boundaryCurves), optionally with a slab."""
    if kind == "ruled":
        parameters = RuledSectionParameters(halfWidthMm=HALF_WIDTH_MM, stepMm=stepMm, **(SLAB if slab else {}))
        return logic.computeRuledSection(volume, curves[0], parameters, outputs, progress=progress)
    parameters = FreeformSectionParameters(stepMm=stepMm, **(SLAB if slab else {}))
    return logic.computeFreeformSection(volume, curves, parameters, outputs, progress=progress)


def sceneState(scene):
    """Every node of the scene by ID, with its modified time (a node changed in any way has a new one)."""
    nodes = scene.GetNodes()
    return {nodes.GetItemAsObject(index).GetID(): nodes.GetItemAsObject(index).GetMTime()
            for index in range(nodes.GetNumberOfItems())}


def resultArrays(result):
    arrays = {"image": result.image, "mapping": result.mapping_RAS, "inside": result.insideMask}
    if result.sectionType == "freeform":
        arrays.update(distortion=result.distortion, grid=result.gridLabels, texture=result.texture)
    return arrays


@pytest.fixture
def inputs(section_kind, a_scene, a_phantom_volume_node, an_aorta_curve_node):
    curves = boundaryCurves(section_kind, a_scene, [an_aorta_curve_node], HALF_WIDTH_MM)
    return section_kind, a_scene, a_phantom_volume_node, curves


def test_a_cancel_is_not_an_error_of_the_input():
    assert issubclass(SectionCancelled, Exception)
    assert not issubclass(SectionCancelled, (CurvedSectionsError, ValueError))


@pytest.mark.parametrize("slab", [False, True], ids=["thin", "slab"])
def test_progress_rises_from_zero_to_one_between_the_stages(inputs, slab):
    kind, scene, volume, curves = inputs
    progress = Recorder()
    result = compute(kind, SectionLogic(scene), volume, curves, progress, slab=slab)
    fractions = [fraction for fraction, _ in progress.calls]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0
    assert all(later > earlier for earlier, later in zip(fractions, fractions[1:])), fractions
    assert all(isinstance(message, str) and message for _, message in progress.calls)
    assert progress.calls[-1][1] == "Done"
    slabCalls = [message for _, message in progress.calls if "across the slab" in message]
    # Between each two of the samples across the slab: once for a ruled section, for the texture and the
    # image of a free-form one.
    assert len(slabCalls) == (SLAB["slabSampleCount"] - 1) * (0 if not slab else 1 if kind == "ruled" else 2)
    assert result.outputs.flattenedVolumeNode is not None


def test_without_a_callback_the_section_is_the_same(inputs):
    kind, scene, volume, curves = inputs
    silent = compute(kind, SectionLogic(scene), volume, curves)
    reported = compute(kind, SectionLogic(scene), volume, curves, Recorder())
    for name, array in resultArrays(silent).items():
        np.testing.assert_array_equal(resultArrays(reported)[name], array, err_msg=name)


@pytest.mark.parametrize("slab", [False, True], ids=["thin", "slab"])
@pytest.mark.parametrize("withOutputs", [False, True], ids=["new outputs", "given outputs"])
def test_a_cancel_at_any_stage_leaves_the_scene_and_the_inputs_as_they_were(inputs, slab, withOutputs):
    """New outputs: each run on a fresh logic, as a first Apply (the free-form surface is computed, not
    cached). Given outputs: the outputs of a first run and its logic, as an update (the surface cached)."""
    kind, scene, volume, curves = inputs
    logic = SectionLogic(scene)
    first = compute(kind, logic, volume, curves, slab=slab)
    outputs = first.outputs if withOutputs else None
    newLogic = (lambda: logic) if withOutputs else (lambda: SectionLogic(scene))
    reference = Recorder()
    compute(kind, newLogic(), volume, curves, reference, outputs, slab=slab)  # the stages the runs below pass
    before, inputsBefore, outputsBefore = sceneState(scene), inputState(volume, curves), outputState(first.outputs)
    count = nodeCount(scene)
    for stage in range(len(reference.calls) - 1):  # every call but the last, made once the section is complete
        progress = Recorder(cancelAt=stage)
        with pytest.raises(SectionCancelled):
            compute(kind, newLogic(), volume, curves, progress, outputs, slab=slab)
        assert progress.calls == reference.calls[:stage + 1]
        message = reference.calls[stage][1]
        assert nodeCount(scene) == count, message
        assert sceneState(scene) == before, message
        assert inputState(volume, curves) == inputsBefore, message
        assert outputState(first.outputs) == outputsBefore, message


@pytest.mark.parametrize("withOutputs", [False, True], ids=["new outputs", "given outputs"])
def test_a_run_after_cancels_gives_the_same_section_as_a_fresh_one(inputs, withOutputs):
    """The same logic cancelled at every stage (its caches filled by the cancelled runs), then run to the end."""
    kind, scene, volume, curves = inputs
    logic = SectionLogic(scene)
    outputs = compute(kind, SectionLogic(scene), volume, curves).outputs if withOutputs else None
    stage = 0
    while True:
        try:
            compute(kind, logic, volume, curves, Recorder(cancelAt=stage), outputs)
        except SectionCancelled:
            stage += 1
            continue
        break  # the cancel fell on the last call: too late, the section was complete
    assert stage >= 3
    again = compute(kind, logic, volume, curves, Recorder(), outputs)
    fresh = compute(kind, SectionLogic(scene), volume, curves)
    for name, array in resultArrays(fresh).items():
        np.testing.assert_array_equal(resultArrays(again)[name], array, err_msg=name)
    for field in ("flattenedVolumeNode", "mappingVolumeNode"):
        assert arrayChecksum(slicer.util.arrayFromVolume(getattr(again.outputs, field))) == arrayChecksum(
            slicer.util.arrayFromVolume(getattr(fresh.outputs, field))), field
    if withOutputs:
        assert again.outputs.flattenedVolumeNode is outputs.flattenedVolumeNode


def test_a_cancel_raised_by_the_last_call_comes_too_late_and_is_ignored(inputs):
    kind, scene, volume, curves = inputs
    reference = Recorder()
    compute(kind, SectionLogic(scene), volume, curves, reference)
    count = nodeCount(scene)
    late = Recorder(cancelAt=len(reference.calls) - 1)
    result = compute(kind, SectionLogic(scene), volume, curves, late)  # does not raise
    assert late.calls[-1] == (1.0, "Done")
    assert nodeCount(scene) > count  # the section's new output nodes, complete
    np.testing.assert_array_equal(slicer.util.arrayFromVolume(result.outputs.flattenedVolumeNode)[0], result.image)


@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_a_cancelled_section_of_a_segmentation_removes_its_temporary_label_map_and_its_nodes(kind, a_scene, a_small_phantom,
                                                                              an_aorta_curve_node):
    labels = np.where(a_small_phantom.array_KJI > 170, 1, 0).astype(np.uint8)
    labelNode = addVolumeFromArray(a_scene, labels, a_small_phantom.ijkToRas, "lumen", labelmap=True)
    segmentation = a_scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "segmentation")
    assert slicer.vtkSlicerSegmentationsModuleLogic.ImportLabelmapToSegmentationNode(labelNode, segmentation)
    curves = boundaryCurves(kind, a_scene, [an_aorta_curve_node], HALF_WIDTH_MM)
    reference = Recorder()
    compute(kind, SectionLogic(a_scene), segmentation, curves, reference)
    count, names = nodeCount(a_scene), {node.GetName() for node in nodesByClass(a_scene, "vtkMRMLNode")}
    for stage in range(len(reference.calls) - 1):
        with pytest.raises(SectionCancelled):
            compute(kind, SectionLogic(a_scene), segmentation, curves, Recorder(cancelAt=stage))
        assert nodeCount(a_scene) == count
        assert {node.GetName() for node in nodesByClass(a_scene, "vtkMRMLNode")} == names
    # A section that fails on its parameters, found once the label map was made, leaves nothing behind either.
    with pytest.raises(CurvedSectionsError):
        compute(kind, SectionLogic(a_scene), segmentation, curves, Recorder(), stepMm=0.0)
    assert nodeCount(a_scene) == count
