"""Benchmark: the interactive update of a free-form (Coons) section, stage by stage.

Issue 8's case: 5 boundary curves across a tube-like structure (half circles of about 59 mm radius, 204 mm
apart from the first to the last, widening, narrowing and twisting a little), a 0.4 mm step that gives a
513 x 513 pixel flattened image, a random 512^3 int16 CT covering a 256 mm cube, trilinear sampling. Also
the phantom's descending aorta crossed by 4 axial curves (a 112 x 59 pixel image at 1 mm), and the aorta
tree (the demo's figure 8 section, whose plane cuts meet iso-curves more than once).

Printed per case: the median, min and max over repeated runs of each stage of
SectionLogic.computeFreeformSection (timed inside one full update, so that the stages add up to it; those
marked "beside the flattening" ran on the logic's mesh thread meanwhile and are not in the sum),
the full update and the preview after a control point of the middle curve moved (as in a drag: the surface
recomputed, one curve new; the point is moved before the timer starts), and the updates that reuse the surface
(only the reference curve u0 or only the plane normal changed), each with its CPU time on all threads; the refined
section's CPU time by stage (the stages in order, under a progress callback) and, from its total, the least it could
take on the machine's cores (issue 21's target of 25 ms, and what bounds it). `--profile` adds the cProfile listing of
a few full updates.

Run: .venv/bin/python tools/benchmarkFreeform.py [--quick] [--repeats N] [--profile] [--numpy-flattening]
(also part of tools/benchmark.py's default run, and alone with tools/benchmark.py --freeform).
"""

from __future__ import annotations

import argparse
import cProfile
import contextlib
import io
import os
import pstats
import sys
import threading
import time

import numpy as np

from CurvedSectionsLib.geometry import CoonsSurface as coonsModule
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.geometry.flattening import Compiled as flatteningSwitch, Flatten as flatteningModule
from CurvedSectionsLib.geometry.flattening import Coverage as coverageModule, Orientation as orientationModule
from CurvedSectionsLib import Logic as logicModule, OutputNodes as outputNodesModule
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchmark import (CUBE_MM, Table, cpuSnapshot, machineDescription, otherLoad, printTargets,  # noqa: E402
                       randomCt, recordTarget, scalingMet, volumeIjkToRas)

# (stage, module, function name): each is timed where the update calls it; the functions of the logic module
# are replaced by timed wrappers during the measured runs only. Stages whose function a version of the library
# lacks are left out.
_TIMED_FUNCTIONS = (
    ("surface: Coons patches", logicModule, "CoonsSurface"),
    ("surface: mesh grid", coonsModule.CoonsSurface, "sampleGrid"),
    ("surface: fold check", logicModule, "foldWarnings"),
    ("flattening: reference curve", flatteningModule, "referenceCurve"),
    ("flattening: plane cuts", flatteningModule, "searchCuts"),
    ("flattening: cut points", flatteningModule, "cutPoints"),
    ("flattening: raster", flatteningModule, "raster"),
    ("distortion map", logicModule, "distortionMaps"),
    ("distortion summary", logicModule, "distortionSummary"),
    ("grid overlay", logicModule, "gridOverlay"),
    ("output nodes (MRML)", outputNodesModule.OutputNodesMixin, "_writeFreeformOutputs"),
    ("coverage (mesh area, pixel areas, left-out parts)", logicModule, "gridAreaMm2"),
    ("coverage (mesh area, pixel areas, left-out parts)", coverageModule, "reported"),
)
# The automatic orientation's choice: coarse flattenings of the candidates, timed as one stage (the flattening's
# stages inside it not timed apart); within the flattening (flattenRemembered), not in its parts.
_ORIENTATION = ("flattening: orientation, candidates' coarse flattenings", orientationModule, "chooseNormal")
_FLATTENING = ("flattening (flattenRemembered)", logicModule, "flattenRemembered")
_SAMPLER = (SectionLogic, "_volumeSampler")  # the samplers it makes are timed
_SURFACE = (SectionLogic, "_freeformSurface")
# The stages that run on the logic's mesh thread, beside the flattening, where the update has no progress callback
MESH_THREAD_PREFIX = "CurvedSectionsMesh"
BESIDE = " (beside the flattening)"


class StageTimer:
    """Wraps the functions above with timers while active; stage times per run, in ms."""

    def __init__(self, clock=time.perf_counter):
        """clock: wall time, or time.process_time for the CPU time of all the process's threads (meaningful per
        stage where the update runs its stages one after another: with a progress callback)."""
        self.current = {}
        self.inSurface = False
        self.clock = clock
        self.insideThread = None  # the thread in an exclusive stage (_ORIENTATION): its inner stages are not timed

    def _add(self, label, start):
        if threading.current_thread().name.startswith(MESH_THREAD_PREFIX):
            label += BESIDE
        self.current[label] = self.current.get(label, 0.0) + (self.clock() - start) * 1e3

    def _timed(self, function, stage, exclusive=False):
        def timed(*args, **kwargs):
            if self.insideThread == threading.get_ident():
                return function(*args, **kwargs)
            start = self.clock()
            if exclusive:
                self.insideThread = threading.get_ident()
            try:
                return function(*args, **kwargs)
            finally:
                if exclusive:
                    self.insideThread = None
                self._add(stage, start)
        return timed

    def _wrap(self, owner, name, stage, exclusive=False):
        original = owner.__dict__[name]
        function = original.__func__ if isinstance(original, staticmethod) else original
        timed = self._timed(function, stage, exclusive)
        setattr(owner, name, staticmethod(timed) if isinstance(original, staticmethod) else timed)
        return owner, name, original

    def _wrapSampler(self, owner, name):
        """The samplers owner.name makes, timed as the mesh texture where made for the surface."""
        original = owner.__dict__[name]
        function = original.__func__

        def makeSampler(*args, **kwargs):
            sampler, readsMrml = function(*args, **kwargs)
            stage = "sampling: mesh texture" if self.inSurface else "sampling: flattened image"
            return self._timed(sampler, stage), readsMrml
        setattr(owner, name, staticmethod(makeSampler))
        return owner, name, original

    @contextlib.contextmanager
    def active(self):
        wrapped = []

        def surface(owner, name):
            original = owner.__dict__[name]

            def inside(*args, **kwargs):
                self.inSurface = True
                try:
                    return original(*args, **kwargs)
                finally:
                    self.inSurface = False
            setattr(owner, name, inside)
            return owner, name, original
        try:
            for stage, owner, name in _TIMED_FUNCTIONS + (_FLATTENING,):
                if name in owner.__dict__:
                    wrapped.append(self._wrap(owner, name, stage))
            if _ORIENTATION[2] in _ORIENTATION[1].__dict__:
                wrapped.append(self._wrap(*_ORIENTATION[1:], _ORIENTATION[0], exclusive=True))
            wrapped.append(self._wrapSampler(*_SAMPLER))
            wrapped.append(surface(*_SURFACE))
            yield self
        finally:
            for owner, name, original in reversed(wrapped):
                setattr(owner, name, original)

    def run(self, function, prepare=None):
        if prepare is not None:
            prepare()  # untimed
        self.current = {}
        start = self.clock()
        function()
        self.current["FULL"] = (self.clock() - start) * 1e3
        return self.current


def tubeCurves_RAS(count: int = 5, radiusMm: float = 59.0, lengthMm: float = 204.0, bendMm: float = 20.0,
                   points: int = 60, centre=CUBE_MM / 2) -> list:
    """count half circles across a tube along S that bends toward R, widens and narrows by 8 % and turns
    by 0.1 rad; every other curve drawn the other way round (the surface orients them)."""
    curves = []
    for index, fraction in enumerate(np.linspace(0.0, 1.0, count)):
        radius = radiusMm * (1.0 + 0.08 * np.sin(2 * np.pi * fraction))
        angles = np.linspace(0.0, np.pi, points) + 0.1 * np.sin(np.pi * fraction)
        curve = np.column_stack([centre + bendMm * (np.sin(np.pi * fraction) - 0.5) + radius * np.cos(angles),
                                 centre - 0.3 * radiusMm + radius * np.sin(angles),
                                 np.full(points, centre + (fraction - 0.5) * lengthMm)])
        curves.append(curve if index % 2 == 0 else curve[::-1])
    return curves


def aortaCurves_RAS(phantom, heightsMm=(-100.0, -70.0, -40.0, 10.0), halfLengthMm: float = 25.0) -> list:
    """One curve per axial slice across the phantom's descending aorta (as in test_FreeformSectionLogic)."""
    centreline = phantom.aortaCenterline_RAS
    descending = centreline[np.argmax(centreline[:, 2]):]
    curves = []
    for index, height in enumerate(heightsMm):
        centre = descending[np.argmin(np.abs(descending[:, 2] - height))]
        ends = [centre + [halfLengthMm, 3.0, 0.0], centre + [0.0, -2.0, 0.0], centre - [halfLengthMm, -3.0, 0.0]]
        curves.append(np.array(ends if index % 2 == 0 else ends[::-1]))
    return curves


STAGE_ORDER = ("surface: Coons patches", "surface: mesh grid", "sampling: mesh texture", "surface: fold check",
               "surface: mesh grid" + BESIDE, "sampling: mesh texture" + BESIDE, "surface: fold check" + BESIDE,
               _ORIENTATION[0], "flattening: reference curve", "flattening: plane cuts", "flattening: cut points",
               "flattening: raster", "flattening: rest", "coverage (mesh area, pixel areas, left-out parts)",
               "sampling: flattened image", "distortion map", "distortion summary", "grid overlay",
               "output nodes (MRML)", "rest of the update")
FLATTENING_PARTS = (_ORIENTATION[0], "flattening: reference curve", "flattening: plane cuts", "flattening: cut points",
                    "flattening: raster")


def stageTable(title, runs, shape):
    """runs: list of {stage: ms} from StageTimer; the flattening's unnamed part and the rest derived. The stages
    on the mesh thread overlap the flattening: the rest is what the calling thread spent outside its stages
    (waiting for the mesh thread included)."""
    for times in runs:
        flattening = times.get(_FLATTENING[0], 0.0)
        times["flattening: rest"] = flattening - sum(times.get(part, 0.0) for part in FLATTENING_PARTS)
        named = [value for key, value in times.items()
                 if key in STAGE_ORDER and key != "rest of the update" and not key.endswith(BESIDE)]
        times["rest of the update"] = times["FULL"] - sum(named)
    table = Table(title, ("stage", "output", "median ms", "min ms", "max ms", "ns/pixel (median)"))
    pixels = shape[0] * shape[1]
    for stage in STAGE_ORDER + (_FLATTENING[0], "FULL"):
        values = np.array([times.get(stage, np.nan) for times in runs])
        if np.all(np.isnan(values)):
            continue
        label = {"FULL": "FULL UPDATE (stages above)", _FLATTENING[0]: "  = flattening, all parts"}.get(stage, stage)
        median = float(np.nanmedian(values))
        table.add(label, f"{shape[1]} x {shape[0]}", median, float(np.nanmin(values)), float(np.nanmax(values)),
                  median * 1e6 / pixels)
    return table


class PointDrag:
    """Moves a control point of the middle curve to a new place before each update, as a drag does: the surface is
    recomputed with one curve new (the logic reuses the other curves' arc lengths and checks). The point runs back
    and forth over 64 places 0.01 mm apart, more than the logic keeps curves of."""

    PLACES = 64

    def __init__(self, curveNode):
        self.curveNode = curveNode
        self.index = curveNode.GetNumberOfControlPoints() // 2
        self.start = np.array(curveNode.GetNthControlPointPosition(self.index))
        self.count = 0

    def __call__(self):
        self.count += 1
        step = self.count % (2 * self.PLACES)
        place = step if step < self.PLACES else 2 * self.PLACES - step
        self.curveNode.SetNthControlPointPosition(self.index, *(self.start + [0.0, 0.01 * place, 0.0]))
        mrml.curvePoints_World(self.curveNode)  # the curve node's interpolation, not the section's work

    def reset(self):
        """The point back where it started (the tables after the drag use the curves as given)."""
        self.curveNode.SetNthControlPointPosition(self.index, *self.start)


def timeUpdates(logic, volumeNode, curveNodes, parameters, repeats, label, targets: bool = False):
    """Stage table of full updates (a control point moved before each), then full and reusing updates without
    timers; targets: record issue 8's free-form targets from them."""
    first = logic.computeFreeformSection(volumeNode, curveNodes, parameters)
    outputs, shape = first.outputs, first.image.shape
    drag = PointDrag(curveNodes[len(curveNodes) // 2])

    def full(parameters=parameters, progress=None):
        return logic.computeFreeformSection(volumeNode, curveNodes, parameters, outputs, progress=progress)
    previewParameters = _replace(parameters, preview=True)
    for kind, stageParameters in (("", parameters), (" (preview, as while a point is dragged)", previewParameters)):
        timer = StageTimer()
        started = cpuSnapshot()
        with timer.active():
            drag()
            full(stageParameters)  # warm up
            runs = [timer.run(lambda: full(stageParameters), drag) for _ in range(repeats)]
        table = stageTable(f"Free-form section update{kind}, stages: {label}, {parameters.interpolation}, step "
                           f"{parameters.stepMm} mm", runs, shape)
        table.started = started
        table.print()
    cpuStageTable(full, parameters, drag, repeats, shape, label)

    summary = Table(f"Free-form section updates without timers: {label}",
                    ("update", "output", "median ms", "min ms", "max ms", "ns/pixel (median)",
                     "CPU ms (median, all threads)"))
    references = iter(np.tile([parameters.referenceU, parameters.referenceU - 0.05], 1000))
    normal = first.flattening.planeNormal_RAS
    tilted = normal + 0.05 * np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    normals = iter([tuple(normal), tuple(tilted)] * 1000)
    cases = (("FULL UPDATE (a point moved, surface recomputed)", full, drag),
             ("PREVIEW while a point is dragged (surface recomputed)", lambda: full(previewParameters), drag),
             ("preview with the distortion map (its overlay shown)",
              lambda: full(_replace(previewParameters, previewDistortion=True)), drag),
             ("u0 changed (surface reused)", lambda: logic.computeFreeformSection(
                 volumeNode, curveNodes, _replace(parameters, referenceU=float(next(references))), outputs), None),
             ("plane normal changed (surface reused)", lambda: logic.computeFreeformSection(
                 volumeNode, curveNodes, _replace(parameters, planeNormal_RAS=next(normals)), outputs), None))
    medians = {}
    for name, function, prepare in cases:
        function()
        times, cpuTimes = [], []
        for _ in range(repeats):
            if prepare is not None:
                prepare()
            cpuStart, start = time.process_time(), time.perf_counter()
            result = function()
            times.append((time.perf_counter() - start) * 1e3)
            cpuTimes.append((time.process_time() - cpuStart) * 1e3)
        times = np.array(times)
        rows, columns = result.image.shape
        summary.add(name, f"{columns} x {rows}", float(np.median(times)), float(times.min()), float(times.max()),
                    float(np.median(times) * 1e6 / (rows * columns)), float(np.median(cpuTimes)))
        medians[name.split()[0]] = float(np.median(times)), float(np.median(cpuTimes))
    summary.print()
    cores = os.cpu_count() or 1
    for name in ("FULL", "PREVIEW"):
        wall, cpu = medians[name]
        print(f"{name.lower()}: {wall:.1f} ms wall, {cpu:.1f} ms of CPU on all threads: at least {cpu / cores:.1f} ms "
              f"on {cores} cores, were every stage spread over them without a wait")
    if targets:
        recordTarget(f"free-form, {columns} x {rows} ({label}): update while a point is dragged, every stage "
                     "<= 25 ms median", f"{medians['PREVIEW'][0]:.1f} ms", medians["PREVIEW"][0] <= 25.0)
        wall, cpu = medians["FULL"]
        recordTarget("free-form, the same: the refined section once the point is released (4 cuts a pixel, full "
                     "mesh, distortion map and summary) <= 25 ms median",
                     f"{wall:.1f} ms; {cpu:.1f} ms of CPU: >= {cpu / cores:.1f} ms on {cores} cores", wall <= 25.0)
    drag.reset()
    return full


def cpuStageTable(full, parameters, drag, repeats, shape, label):
    """The refined section's CPU time by stage, on all threads (time.process_time): the stages one after another
    (a progress callback keeps the mesh in order before the flattening), so that each stage's figure is its own
    CPU time wherever it ran; what bounds the section on few cores."""
    timer = StageTimer(clock=time.process_time)

    def progress(fraction, message):
        pass
    started = cpuSnapshot()
    with timer.active():
        drag()
        full(parameters, progress)  # warm up
        runs = [timer.run(lambda: full(parameters, progress), drag) for _ in range(repeats)]
    table = stageTable(f"Free-form section update, CPU time by stage (ms of CPU on all threads; the stages in order: "
                       f"a progress callback): {label}, step {parameters.stepMm} mm", runs, shape)
    table.started = started
    table.print()


def samplingDensityTable(surface, parameters, repeats):
    """flattenSurface alone by iso-curves cut a pixel along the lines (lineSamplesPerPixel): the logic's 4, its
    preview's 1, and 2; what each costs, and how far its pixels are from those at 16 (the lines' polylines are
    finer and their lengths closer to the surface's arc lengths)."""
    table = Table("Flattening alone (flattenSurface) by iso-curves a pixel along the lines: the logic cuts 4, 1 in "
                  "a preview; pixels against 16", ("samples a pixel", "output", "median ms", "min ms", "max ms",
                                                   "max offset from 16, pixels", "pixels covered differently"))

    def flatten(samples):
        return flattenSurface(surface, parameters.referenceU, parameters.planeNormal_RAS, parameters.stepMm,
                              lineSamplesPerPixel=samples)
    reference = flatten(16)
    for samples in (4, 2, 1):
        flattening = flatten(samples)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            flatten(samples)
            times.append((time.perf_counter() - start) * 1e3)
        times = np.array(times)
        rows, columns = flattening.shape
        if flattening.shape == reference.shape and flattening.originYMm == reference.originYMm:
            both = reference.covered & flattening.covered
            offsets = np.linalg.norm(flattening.mapping_RAS[both] - reference.mapping_RAS[both], axis=-1)
            difference = float(offsets.max() / parameters.stepMm)
            changed = int((reference.covered != flattening.covered).sum())
        else:
            difference, changed = float("nan"), -1
        table.add(samples, f"{columns} x {rows}", float(np.median(times)), float(times.min()), float(times.max()),
                  f"{difference:.2e}", changed)
    table.print()


def scalingTable(scene, curveNodes, repeats, quick: bool = False):
    """Issue 8's scaling: the same free-form section (full and preview) from 256^3, 512^3 and 768^3 volumes at a
    fixed output, and at three output sizes (steps 0.8, 0.4 and 0.29 mm, the last near MAX_FREEFORM_PIXELS) on the
    512^3 volume; a control point moved before each update (untimed), the cases taken in turn in each round so that
    a busy moment of the machine weighs on all of them alike, each timed update after an untimed one of its case (as
    in a drag: consecutive updates of one section)."""
    sizes, target = ((24, 48, 72), 48) if quick else ((256, 512, 768), 512)
    steps, targetStep = ((8.0, 4.0, 2.9), 4.0) if quick else ((0.8, 0.4, 0.29), 0.4)
    volumeNodes = {}
    for voxels in sizes:
        array = randomCt(voxels)
        volumeNodes[voxels] = mrml.addVolumeFromArray(scene, array, volumeIjkToRas(voxels), f"ct{voxels}")
        del array
    cases = [(voxels, targetStep, preview) for preview in (False, True) for voxels in sizes]
    cases += [(target, stepMm, preview) for preview in (False, True) for stepMm in steps if stepMm != targetStep]
    drag = PointDrag(curveNodes[len(curveNodes) // 2])
    runners, shapes = [], []
    for voxels, stepMm, preview in cases:
        caseLogic = SectionLogic(scene)
        parameters = FreeformSectionParameters(stepMm=stepMm, preview=preview)
        first = caseLogic.computeFreeformSection(volumeNodes[voxels], curveNodes, parameters)
        shapes.append(first.image.shape)
        runners.append(lambda caseLogic=caseLogic, node=volumeNodes[voxels], parameters=parameters,
                       outputs=first.outputs: caseLogic.computeFreeformSection(node, curveNodes, parameters, outputs))
    times = [[] for _ in cases]
    started = cpuSnapshot()
    for _ in range(repeats):
        for index, runner in enumerate(runners):
            drag()
            runner()  # untimed: an update right after another case's larger buffers were freed pays their page faults
            drag()
            start = time.perf_counter()
            runner()
            times[index].append((time.perf_counter() - start) * 1e3)
    drag.reset()
    table = Table("Scaling of the free-form update (interleaved runs, a point moved before each): with the volume "
                  "size at a fixed output, with the output size on a fixed volume",
                  ("update", "volume", "output", "pixels", "median ms", "min ms", "max ms", "ns/pixel (median)",
                   f"median / {target}^3 at {targetStep} mm"))
    table.started = started
    references = {preview: float(np.median(times[cases.index((target, targetStep, preview))]))
                  for preview in (False, True)}
    for (voxels, stepMm, preview), shape, caseTimes in zip(cases, shapes, times):
        caseTimes = np.array(caseTimes)
        median = float(np.median(caseTimes))
        pixels = shape[0] * shape[1]
        table.add("preview" if preview else "full", f"{voxels}^3 int16", f"{shape[1]} x {shape[0]}", pixels, median,
                  float(caseTimes.min()), float(caseTimes.max()), median * 1e6 / pixels, median / references[preview])
    table.print()
    medians = {case: float(np.median(caseTimes)) for case, caseTimes in zip(cases, times)}
    pixels = {case: shape[0] * shape[1] for case, shape in zip(cases, shapes)}
    for preview, kind in ((True, "while dragging"), (False, "refined section")):
        volumeMedians = [medians[voxels, targetStep, preview] for voxels in sizes]
        spread = max(volumeMedians) / min(volumeMedians)
        recordTarget(f"free-form {kind}, the same section from {', '.join(f'{voxels}^3' for voxels in sizes)}: "
                     "within 1.5x", f"{spread:.2f}x ({' / '.join(f'{value:.1f}' for value in volumeMedians)} ms)",
                     bool(spread <= 1.5))
        bySize = sorted(steps, reverse=True)
        text, met = scalingMet([medians[target, stepMm, preview] for stepMm in bySize],
                               [pixels[target, stepMm, preview] for stepMm in bySize])
        counts = ", ".join(str(pixels[target, stepMm, preview]) for stepMm in bySize)
        recordTarget(f"free-form {kind}, outputs {counts} pixels: about linear (at most 1.25 x the pixel ratio)",
                     text, met)
    for node in volumeNodes.values():
        scene.RemoveNode(node)


def _replace(parameters, **changes):
    import dataclasses

    return dataclasses.replace(parameters, **changes)


def profileUpdates(function, count: int = 3, lines: int = 25):
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(count):
        function()
    profile.disable()
    stream = io.StringIO()
    stats = pstats.Stats(profile, stream=stream)
    stats.sort_stats("tottime").print_stats(lines)
    print(f"\ncProfile of {count} full updates, by own time (first {lines} functions):")
    print("\n".join(line for line in stream.getvalue().splitlines() if line.strip())[:6000])


def benchmarkFreeform(repeats: int, quick: bool = False, profile: bool = False) -> None:
    scene = mrml.createScene()
    logic = SectionLogic(scene)
    voxels = 48 if quick else 512
    array = randomCt(voxels)
    volumeNode = mrml.addVolumeFromArray(scene, array, volumeIjkToRas(voxels), f"ct{voxels}")
    del array
    mrml.fillValue(volumeNode)
    curveNodes = [mrml.addCurve(scene, points, f"tube{index}") for index, points in enumerate(tubeCurves_RAS())]
    stepMm = 4.0 if quick else 0.4
    parameters = FreeformSectionParameters(stepMm=stepMm)
    full = timeUpdates(logic, volumeNode, curveNodes, parameters, repeats,
                       f"5 curves across a tube, {voxels}^3 int16 volume", targets=True)
    if profile:
        profileUpdates(full)
    samplingDensityTable(full().surface, parameters, max(3, repeats // 4))
    scene.RemoveNode(volumeNode)
    scalingTable(scene, curveNodes, repeats, quick)

    from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS, makePhantom

    phantom = makePhantom(spacingMm=2.0 if quick else 1.0)
    phantomNode = mrml.addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "phantom")
    spacing = "2 mm" if quick else "1 mm"
    for name, curves in (("the phantom's descending aorta, 4 axial curves", aortaCurves_RAS(phantom)),
                         ("the phantom's aorta tree (figure 8), 3 curves", aortaTreeBoundaryCurves_RAS(phantom))):
        nodes = [mrml.addCurve(scene, points, f"curve{index}") for index, points in enumerate(curves)]
        full = timeUpdates(SectionLogic(scene), phantomNode, nodes, FreeformSectionParameters(stepMm=1.0),
                           repeats, f"{name}, phantom on {spacing} voxels")
        if profile:
            profileUpdates(full)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny volume and coarse step (a smoke test)")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per figure (default 20; 3 if --quick)")
    parser.add_argument("--profile", action="store_true", help="also print cProfile listings of full updates")
    parser.add_argument("--numpy-flattening", action="store_true",
                        help="every algorithm on its numpy path, without the compiled kernels (Backend.setCompiled)")
    args = parser.parse_args(argv)
    if args.numpy_flattening:
        Backend.setCompiled(False)
    compiledFlattening = "on" if flatteningSwitch.flatteningKernels() is not None else "off"
    print(f"Machine: {machineDescription()}, compiled flattening {compiledFlattening}")
    started = cpuSnapshot()
    benchmarkFreeform(args.repeats or (3 if args.quick else 20), args.quick, args.profile)
    printTargets(args.quick)
    print(f"\nFree-form benchmark done{otherLoad(started)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
