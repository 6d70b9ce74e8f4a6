"""Benchmark: the interactive update of a ruled section, and its sampling beside scipy and VTK.

Builds its own volumes (random int16 CTs of 256^3, 512^3 and 768^3 voxels covering the same
256 mm cube, and a memory-mapped 2048 x 1216 x 1871 uint8 file in a temporary folder) and prints:
- stage x size x interpolation: median, min and max over repeated runs of the ruled surface grid,
  the sampling, the output nodes and the full update through the MRML logic (computeRuledSection),
  also with a rotated ruling (10 degrees), and when only the rotation or only the width changes;
- the same sampling on the same points by scipy.ndimage.map_coordinates, vtkProbeFilter,
  vtkImageProbeFilter, vtkImageReslice with a vtkGridTransform, and the plain numpy reference,
  with our time as a ratio to each (below 1: ours is faster), and our numpy path beside the compiled
  kernels where numba is installed;
- peak memory (ru_maxrss, and tracemalloc during one update), and how much of the memory-mapped
  file the sampling brings into memory;
- vmtk's curved MPR (cubic) on as many output pixels from the same volume, per pixel beside our cubic update, where a
  Python with vmtk is found (tools/vmtkRunner.py: VMTK_PYTHON or .vmtk-venv; skipped otherwise);
- the free-form section update, stage by stage (tools/benchmarkFreeform.py; --freeform runs it alone).
- last, issues 8's and 21's targets (README, Performance) beside the figures of this run that they apply to.

Times are wall-clock on whatever else the machine runs: the minimum is the least disturbed figure.
Run: .venv/bin/python tools/benchmark.py [--quick] [--ruled] [--repeats N]   (or `make bench`)
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
import tracemalloc

import numpy as np
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.sampling import Sampling, VtkCubic
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.sampling.Sampling import INTERPOLATION_MODES, sampleRuledGrid

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "Testing"))
from reference.SamplingReference import sampleArrayReference  # noqa: E402  (the tests' plain float64 sampler)
from vmtkRunner import benchmarkVmtk  # noqa: E402  (tools/, beside this file)

if __name__ == "__main__":  # benchmarkFreeform imports this file as "benchmark": one module, one TARGETS list
    sys.modules.setdefault("benchmark", sys.modules[__name__])

CUBE_MM = 256.0  # every volume covers [0, 256) mm on each axis, whatever its voxel count
MEMMAP_SHAPE_IJK = (2048, 1216, 1871)
SCIPY_ORDER = {"nearest": 0, "linear": 1, "cubic": 3}


def machineDescription() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            cpu = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{os.cpu_count()} CPUs ({cpu}), Python {platform.python_version()}, numpy {np.__version__}, "
            f"VTK {vtk.vtkVersion.GetVTKVersion()}, sampling threads {Threads.threadCount()}, "
            f"compiled sampling {compiledSamplingDescription()}, "
            f"load average {' '.join(f'{value:.2f}' for value in os.getloadavg())}")


def compiledSamplingAvailable() -> bool:
    return Backend.available()


def compiledSamplingDescription() -> str:
    if not Backend.available():
        return f"off ({Backend.unavailableReason()})"
    import numba
    return f"numba {numba.__version__}"


def peakRssMb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def currentRssMb() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def setCompiledRuledStages(enabled: bool) -> None:
    """Switches every compiled stage of the ruled update: the sampling, the grid and the mesh's points and cells."""
    Backend.setCompiled(enabled)


def timeRuns(function, repeats: int) -> np.ndarray:
    function()  # warm up (caches, buffers, threads)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return np.array(times) * 1e3


def cpuSnapshot():
    """(busy seconds of all CPUs, CPU seconds of this process and its ended children (vmtk's runs), wall time), to tell
    how busy the rest of the machine was while a table was measured (Linux /proc/stat; None elsewhere)."""
    try:
        with open("/proc/stat") as stat:
            fields = [int(value) for value in stat.readline().split()[1:]]
    except OSError:
        return None
    ticks = os.sysconf("SC_CLK_TCK")
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    own = sum(usage.ru_utime + usage.ru_stime for usage in (resource.getrusage(resource.RUSAGE_SELF),
                                                            resource.getrusage(resource.RUSAGE_CHILDREN)))
    return (sum(fields) - idle) / ticks, own, time.perf_counter()


def otherLoad(start) -> str:
    """How many CPUs other processes kept busy on average since the snapshot start."""
    end = cpuSnapshot()
    if start is None or end is None or end[2] - start[2] < 0.5:  # /proc/stat counts in ticks of 10 ms
        return ""
    others = max(0.0, (end[0] - start[0]) - (end[1] - start[1])) / (end[2] - start[2])
    return f" [other processes kept {others:.2f} of {os.cpu_count()} CPUs busy meanwhile]"


class Table:
    def __init__(self, title: str, columns):
        self.title, self.columns, self.rows = title, columns, []
        self.started = cpuSnapshot()

    def add(self, *values):
        self.rows.append([f"{value:.2f}" if isinstance(value, float) else str(value) for value in values])

    def print(self):
        widths = [max(len(str(column)), *(len(row[index]) for row in self.rows)) for index, column in
                  enumerate(self.columns)]
        print(f"\n{self.title}{otherLoad(self.started)}")
        print("  ".join(str(column).ljust(width) for column, width in zip(self.columns, widths)))
        print("  ".join("-" * width for width in widths))
        for row in self.rows:
            print("  ".join(value.ljust(width) for value, width in zip(row, widths)))
        sys.stdout.flush()


# Issue 8's and issue 21's targets, each recorded by the table that measures it and printed together at the
# end of the run
TARGETS = []


def recordTarget(target: str, measured: str, met) -> None:
    """One row of the targets table: met True, False, or None for a figure that has no target of its own."""
    TARGETS.append((target, measured, "-" if met is None else ("met" if met else "NOT MET")))


def scalingMet(medians, pixels, slack: float = 1.25):
    """(text, met) for "about linear in the pixels": each larger output at most slack times the pixel ratio."""
    ratios = [(medians[index + 1] / medians[index], pixels[index + 1] / pixels[index])
              for index in range(len(medians) - 1)]
    text = ", ".join(f"x{time:.2f} time for x{count:.2f} pixels" for time, count in ratios)
    return text, all(time <= slack * count for time, count in ratios)


def printTargets(quick: bool) -> None:
    if not TARGETS:
        return
    title = "Issues 8's and 21's targets on this machine"
    table = Table(title + (" (--quick: not the targets' sizes, nothing to judge)" if quick else ""),
                  ("target", "measured", "status"))
    for row in TARGETS:
        table.add(*(row if not quick else (*row[:2], "-")))
    table.print()


TIMING_COLUMNS = ("stage", "volume", "output", "interp.", "median ms", "min ms", "max ms", "ns/pixel (median)")


def addTiming(table: Table, stage, volume, shape, interpolation, times):
    pixels = shape[0] * shape[1]
    table.add(stage, volume, f"{shape[1]} x {shape[0]}", interpolation, float(np.median(times)), float(times.min()),
              float(times.max()), float(np.median(times) * 1e6 / pixels))


def arcCurve_RAS(lengthMm: float = 255.6, radiusMm: float = 90.0, count: int = 12) -> np.ndarray:
    """Control points of an axial arc through the middle of the cube (length about lengthMm)."""
    angles = np.linspace(0, lengthMm / radiusMm, count) - lengthMm / radiusMm / 2
    centre = CUBE_MM / 2
    return np.column_stack([centre + radiusMm * np.sin(angles), centre - radiusMm * np.cos(angles) + 30,
                            np.full(count, centre)])


def randomCt(voxels: int, seed: int = 0) -> np.ndarray:
    """A random int16 volume (CT-like values); random data has no cache advantage over smooth data."""
    return np.random.default_rng(seed).integers(-1024, 3072, size=(voxels,) * 3, dtype=np.int16)


def volumeIjkToRas(voxels: int) -> np.ndarray:
    matrix = np.diag([CUBE_MM / voxels] * 3 + [1.0])
    return matrix


def sectionParameters(outputPixels: int, interpolation: str, rotationDeg: float = 0.0) -> RuledSectionParameters:
    """About outputPixels x outputPixels pixels along the arc (255.6 mm long), 255.5 mm wide."""
    stepMm = 256.0 / outputPixels
    halfRows = outputPixels // 2 - 1
    return RuledSectionParameters(rotationDeg=rotationDeg, halfWidthMm=(halfRows + 0.5) * stepMm, stepMm=stepMm,
                                  interpolation=interpolation)


def benchmarkUpdates(scene, sizes, outputs, repeats, targetVoxels, targetOutput):
    """Every stage and mode for the target volume and output size; then the full linear update across
    volume sizes (at the target output) and output sizes (on the target volume), the runs of the
    sizes compared interleaved so that a busy moment of the machine weighs on all of them alike."""
    curveNode = mrml.addCurve(scene, arcCurve_RAS(), "arc")
    volumeNodes = {}
    for voxels in sizes:
        array = randomCt(voxels)
        volumeNodes[voxels] = mrml.addVolumeFromArray(scene, array, volumeIjkToRas(voxels), f"ct{voxels}")
        del array
        mrml.fillValue(volumeNodes[voxels])  # VTK computes the scalar range once and keeps it
    memoryNotes = []

    table = Table(f"Ruled section update, stages ({targetVoxels}^3 int16 volume)", TIMING_COLUMNS)
    volumeNode = volumeNodes[targetVoxels]
    volumeArray = mrml.scalarVolumeArray(volumeNode)
    volumeLabel = f"{targetVoxels}^3 int16"
    logic = SectionLogic(scene)
    curvePoints = mrml.curvePoints_World(curveNode)
    for interpolation in INTERPOLATION_MODES:
        parameters = sectionParameters(targetOutput, interpolation)
        result = logic.computeRuledSection(volumeNode, curveNode, parameters)
        shape = result.image.shape
        cache = logic._ruledSurfaceCache()
        grid = cache.grid(curvePoints, parameters.stepMm, parameters.halfWidthMm, 0.0)
        runs = max(3, repeats // 4) if interpolation == "cubic" else repeats
        if interpolation == "linear":
            addTiming(table, "grid (cached frame)", volumeLabel, shape, "-", timeRuns(
                lambda: cache.grid(curvePoints, parameters.stepMm, parameters.halfWidthMm, 0.0), runs))

            def coldGrid():
                cache.clear()
                cache.grid(curvePoints, parameters.stepMm, parameters.halfWidthMm, 0.0)
            addTiming(table, "grid (cold)", volumeLabel, shape, "-", timeRuns(coldGrid, runs))
        addTiming(table, "sampling", volumeLabel, shape, interpolation, timeRuns(
            lambda: logic._sampleRuledGrid(volumeNode, volumeArray, grid, interpolation), runs))
        if interpolation == "linear":
            addTiming(table, "output nodes", volumeLabel, shape, "-", timeRuns(
                lambda: logic._writeOutputs(result, volumeNode, curveNode), runs))
        outputNodes = result.outputs
        times = timeRuns(lambda: logic.computeRuledSection(volumeNode, curveNode, parameters, outputNodes), runs)
        addTiming(table, "FULL UPDATE", volumeLabel, shape, interpolation, times)
        if interpolation == "linear":
            recordTarget(f"ruled, {shape[1]} x {shape[0]} from {volumeLabel}, trilinear: full update <= 10 ms median",
                         f"{np.median(times):.1f} ms", bool(np.median(times) <= 10.0))
        if interpolation == "cubic":  # issue 21
            cpuTimes = []
            for _ in range(runs):  # its CPU time on all threads, as vmtk's is measured (benchmarkVmtk)
                cpuStart = time.process_time()
                logic.computeRuledSection(volumeNode, curveNode, parameters, outputNodes)
                cpuTimes.append((time.process_time() - cpuStart) * 1e3)
            cubicFull = (times, shape, np.array(cpuTimes))
            recordTarget(f"ruled, {shape[1]} x {shape[0]} from {volumeLabel}, cubic (Keys): full update <= 15 ms "
                         f"median", f"{np.median(times):.1f} ms", bool(np.median(times) <= 15.0))
        if interpolation != "linear":
            continue
        # A rotated ruling: the directrix runs up and down the image, pixels beyond the half-width are masked
        # and the mesh leaves their quads out. Same parameters each run (the mesh cells of the mask are reused),
        # and a ruling dragged from 9 to 11 degrees (0.03 degrees a run: a new directrix, mask and cells each run).
        rotated = sectionParameters(targetOutput, interpolation, 10.0)
        rotatedResult = logic.computeRuledSection(volumeNode, curveNode, rotated, outputNodes)
        addTiming(table, "FULL UPDATE, ruling rotated 10 deg", volumeLabel, rotatedResult.image.shape, interpolation,
                  timeRuns(lambda: logic.computeRuledSection(volumeNode, curveNode, rotated, outputNodes), runs))
        rotations = iter(np.tile(9.0 + 0.03 * np.arange(67), 100))
        addTiming(table, "full, ruling dragged 9 to 11 deg", volumeLabel, rotatedResult.image.shape,
                  interpolation, timeRuns(lambda: logic.computeRuledSection(volumeNode, curveNode, sectionParameters(
                      targetOutput, interpolation, next(rotations)), outputNodes), runs))
        rotations = iter(np.tile([0.0, 10.0], 1000))
        addTiming(table, "full, rotation changed", volumeLabel, shape, interpolation, timeRuns(
            lambda: logic.computeRuledSection(volumeNode, curveNode, sectionParameters(
                targetOutput, interpolation, next(rotations)), outputNodes), runs))
        widths = iter(np.tile([parameters.halfWidthMm, parameters.halfWidthMm - 1.0], 1000))
        addTiming(table, "full, width changed", volumeLabel, shape, interpolation, timeRuns(
            lambda: logic.computeRuledSection(volumeNode, curveNode, RuledSectionParameters(
                halfWidthMm=next(widths), stepMm=parameters.stepMm), outputNodes), runs))
        previous = Threads.threadCount()
        Threads.setThreadCount(1)
        addTiming(table, "FULL UPDATE, 1 thread", volumeLabel, shape, interpolation, timeRuns(
            lambda: logic.computeRuledSection(volumeNode, curveNode, parameters, outputNodes), runs))
        Threads.setThreadCount(previous)
        if compiledSamplingAvailable():
            setCompiledRuledStages(False)
            addTiming(table, "FULL UPDATE, numpy only", volumeLabel, shape, interpolation, timeRuns(
                lambda: logic.computeRuledSection(volumeNode, curveNode, parameters, outputNodes), runs))
            addTiming(table, "FULL UPDATE, numpy only, rotated 10 deg", volumeLabel, rotatedResult.image.shape,
                      interpolation, timeRuns(
                          lambda: logic.computeRuledSection(volumeNode, curveNode, rotated, outputNodes), runs))
            setCompiledRuledStages(True)
        tracemalloc.start()
        logic.computeRuledSection(volumeNode, curveNode, parameters, outputNodes)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        memoryNotes.append(f"numpy/Python memory allocated during one full update on {volumeLabel} "
                           f"({shape[1]} x {shape[0]}): peak {peak / 2 ** 20:.1f} MB "
                           f"(the volume itself is {volumeArray.nbytes / 2 ** 20:.0f} MB)")
        worldToIjk = mrml.worldToIjkMatrix(volumeNode)
        origins_RAS, rowStep_RAS = grid.rowTranslates_RAS()
        comparisonInputs = (np.array(volumeArray), Sampling.applyHomogeneous(worldToIjk, origins_RAS),
                            worldToIjk[:3, :3] @ rowStep_RAS, grid.shape[0], mrml.fillValue(volumeNode))
    table.print()

    # Scaling: one full linear update per case and round (after an untimed one, as in a drag: consecutive updates
    # of one section), the cases taken in turn.
    cases = [(f"{voxels}^3 int16", volumeNodes[voxels], targetOutput) for voxels in sizes]
    cases += [(f"{targetVoxels}^3 int16", volumeNode, outputPixels) for outputPixels in outputs
              if outputPixels != targetOutput]
    runners, shapes = [], []
    for label, node, outputPixels in cases:
        caseLogic = SectionLogic(scene)
        parameters = sectionParameters(outputPixels, "linear")
        first = caseLogic.computeRuledSection(node, curveNode, parameters)
        shapes.append(first.image.shape)
        runners.append(lambda caseLogic=caseLogic, node=node, parameters=parameters, outputNodes=first.outputs:
                       caseLogic.computeRuledSection(node, curveNode, parameters, outputNodes))
    times = [[] for _ in cases]
    started = cpuSnapshot()
    for _ in range(repeats):
        for index, runner in enumerate(runners):
            runner()  # untimed: a case timed right after another's larger buffers were freed pays their page faults
            start = time.perf_counter()
            runner()
            times[index].append(time.perf_counter() - start)
    scaling = Table("Scaling of the full linear update (interleaved runs): with the volume size at a fixed output, "
                    "with the output size on a fixed volume",
                    ("volume", "output", "pixels", "median ms", "min ms", "max ms", "ns/pixel (median)",
                     f"median / {targetVoxels}^3 at {shapes[sizes.index(targetVoxels)][1]} px"))
    scaling.started = started
    reference = float(np.median(times[sizes.index(targetVoxels)]))
    for (label, _, _), shape, caseTimes in zip(cases, shapes, times):
        caseTimes = np.array(caseTimes) * 1e3
        median = float(np.median(caseTimes))
        scaling.add(label, f"{shape[1]} x {shape[0]}", shape[0] * shape[1], median, float(caseTimes.min()),
                    float(caseTimes.max()), median * 1e6 / (shape[0] * shape[1]), median / (reference * 1e3))
    scaling.print()
    medians = [float(np.median(caseTimes)) * 1e3 for caseTimes in times]
    volumeMedians = medians[:len(sizes)]
    spread = max(volumeMedians) / min(volumeMedians)
    recordTarget(f"ruled, the same section from {', '.join(f'{voxels}^3' for voxels in sizes)}: within 1.5x",
                 f"{spread:.2f}x ({' / '.join(f'{value:.1f}' for value in volumeMedians)} ms)", bool(spread <= 1.5))
    order = sorted([sizes.index(targetVoxels)] + list(range(len(sizes), len(cases))),
                   key=lambda index: shapes[index][0] * shapes[index][1])
    text, met = scalingMet([medians[index] for index in order], [shapes[index][0] * shapes[index][1]
                                                                 for index in order])
    recordTarget(f"ruled, outputs {', '.join(f'{outputPixels}^2' for outputPixels in outputs)}: about linear "
                 "(at most 1.25 x the pixel ratio)", text, met)
    for node in list(volumeNodes.values()):
        scene.RemoveNode(node)
    return comparisonInputs, memoryNotes, cubicFull


def vtkImageFromArray(array_KJI: np.ndarray) -> vtk.vtkImageData:
    """The array as vtkImageData (no copy), origin 0 and spacing 1: physical coordinates are (i, j, k)."""
    image = vtk.vtkImageData()
    image.SetDimensions(array_KJI.shape[::-1])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array_KJI.reshape(-1), deep=False))
    return image


def benchmarkComparisons(inputs, repeats, cubicFull):
    """The ruled grid's points sampled by others; cubicFull: (wall ms, shape, CPU ms) of our full cubic update, for
    issue 21's targets."""
    array, origins_IJK, rowStep_IJK, rows, fill = inputs
    points_IJK = origins_IJK[np.newaxis] + np.arange(rows)[:, np.newaxis, np.newaxis] * rowStep_IJK
    shape = points_IJK.shape[:2]
    pixels = shape[0] * shape[1]
    flatPoints = np.ascontiguousarray(points_IJK.reshape(-1, 3))
    coordinates_KJI = np.ascontiguousarray(flatPoints[:, ::-1].T)
    image = vtkImageFromArray(array)
    polyData = vtk.vtkPolyData()
    vtkPoints = vtk.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(flatPoints, deep=True))
    polyData.SetPoints(vtkPoints)
    from scipy import ndimage

    table = Table(f"Sampling the same {shape[1]} x {shape[0]} points of a {array.shape[0]}^3 int16 volume "
                  "(ratio = our median / theirs)",
                  ("method", "interp.", "median ms", "min ms", "max ms", "ns/pixel", "ours/theirs"))
    for interpolation in INTERPOLATION_MODES:
        runs = max(3, repeats // 4) if interpolation == "cubic" else repeats
        ours = timeRuns(lambda: sampleRuledGrid(array, origins_IJK, rowStep_IJK, rows, interpolation, fill), runs)
        oursMedian = float(np.median(ours))

        def add(method, times):
            table.add(method, interpolation, float(np.median(times)), float(times.min()), float(times.max()),
                      float(np.median(times) * 1e6 / pixels), float(oursMedian / np.median(times)))
            return float(np.median(times))

        add("CurvedSections sampleRuledGrid" + (" (compiled)" if Backend.compiledEnabled() else
                                                (" (VTK reslice)" if interpolation == "cubic" else "")), ours)
        if compiledSamplingAvailable():
            Backend.setCompiled(False)
            if interpolation == "cubic":
                add("CurvedSections sampleRuledGrid (VTK reslice)", timeRuns(
                    lambda: sampleRuledGrid(array, origins_IJK, rowStep_IJK, rows, interpolation, fill), runs))
            VtkCubic.USE_VTK_CUBIC = False
            add("CurvedSections sampleRuledGrid (numpy only)", timeRuns(
                lambda: sampleRuledGrid(array, origins_IJK, rowStep_IJK, rows, interpolation, fill), runs))
            VtkCubic.USE_VTK_CUBIC = True
            Backend.setCompiled(None)
        order = SCIPY_ORDER[interpolation]
        add(f"scipy map_coordinates order {order}" + (" (B-spline, no prefilter)" if order == 3 else ""), timeRuns(
            lambda: ndimage.map_coordinates(array, coordinates_KJI, order=order, mode="nearest", prefilter=False,
                                            output=np.float32), runs))
        if interpolation == "linear":
            probe = vtk.vtkProbeFilter()
            probe.SetInputData(polyData)
            probe.SetSourceData(image)

            def runProbe():
                probe.Modified()
                probe.Update()
            add("vtkProbeFilter (trilinear cells)", timeRuns(runProbe, runs))
        interpolator = vtk.vtkImageInterpolator()
        interpolator.SetInterpolationMode({"nearest": vtk.VTK_NEAREST_INTERPOLATION,
                                           "linear": vtk.VTK_LINEAR_INTERPOLATION,
                                           "cubic": vtk.VTK_CUBIC_INTERPOLATION}[interpolation])
        interpolator.SetTolerance(0.5)
        imageProbe = vtk.vtkImageProbeFilter()
        imageProbe.SetInputData(polyData)
        imageProbe.SetSourceData(image)
        imageProbe.SetInterpolator(interpolator)

        def runImageProbe():
            imageProbe.Modified()
            imageProbe.Update()
        probeMedian = add("vtkImageProbeFilter (int16 output)", timeRuns(runImageProbe, runs))
        if interpolation == "cubic":  # issue 21: judged on runs taken in turn, so that the machine's load weighs alike
            pairs = np.array([(timeRuns(lambda: sampleRuledGrid(array, origins_IJK, rowStep_IJK, rows, interpolation,
                                                                 fill), 1)[0], timeRuns(runImageProbe, 1)[0])
                              for _ in range(runs)])
            oursInTurn, probeInTurn = np.median(pairs, axis=0)
            fullMedian = float(np.median(cubicFull[0]))
            recordTarget(f"cubic sampling faster than vtkImageProbeFilter on the same {shape[1]} x {shape[0]} points "
                         "(runs in turn)", f"{oursInTurn:.1f} ms against {probeInTurn:.1f} ms",
                         bool(oursInTurn < probeInTurn))
            recordTarget("cubic full ruled update (grid, sampling, output nodes) faster than vtkImageProbeFilter's "
                         "sampling alone", f"{fullMedian:.1f} ms against {probeMedian:.1f} ms",
                         bool(fullMedian < probeMedian))

        def runReslice():
            # A displacement grid the size of the output: transform(i, j) = point (i, j).
            displacement = points_IJK.copy()
            displacement[..., 0] -= np.arange(shape[1])
            displacement[..., 1] -= np.arange(shape[0])[:, np.newaxis]
            grid = vtk.vtkImageData()
            grid.SetDimensions(shape[1], shape[0], 1)
            grid.GetPointData().SetScalars(numpy_support.numpy_to_vtk(displacement.reshape(-1, 3), deep=False))
            transform = vtk.vtkGridTransform()
            transform.SetDisplacementGridData(grid)
            reslice = vtk.vtkImageReslice()
            reslice.SetInputData(image)
            reslice.SetResliceTransform(transform)
            reslice.SetOutputExtent(0, shape[1] - 1, 0, shape[0] - 1, 0, 0)
            reslice.SetOutputOrigin(0, 0, 0)
            reslice.SetOutputSpacing(1, 1, 1)
            reslice.SetOutputScalarType(vtk.VTK_FLOAT)
            reslice.SetInterpolationMode({"nearest": vtk.VTK_NEAREST_INTERPOLATION,
                                          "linear": vtk.VTK_LINEAR_INTERPOLATION,
                                          "cubic": vtk.VTK_CUBIC_INTERPOLATION}[interpolation])
            reslice.SetBackgroundLevel(fill)
            reslice.Update()
        add("vtkImageReslice + vtkGridTransform", timeRuns(runReslice, runs))
        add("numpy reference (float64, before)", timeRuns(
            lambda: sampleArrayReference(array, points_IJK, interpolation, fill), 2 if interpolation == "cubic" else 3))
    table.print()


def benchmarkMemmap(repeats, quick):
    """A uint8 file larger than RAM would comfortably hold in a process, sampled where a section passes."""
    shape_IJK = (128, 96, 80) if quick else MEMMAP_SHAPE_IJK
    shape_KJI = shape_IJK[::-1]
    nbytes = int(np.prod(shape_KJI))
    folder = tempfile.mkdtemp(prefix="curvedSectionsBench")
    try:
        free = shutil.disk_usage(folder).free
        if free < 2 * nbytes:
            scale = (free / (2 * nbytes)) ** (1 / 3)
            shape_KJI = tuple(max(16, int(n * scale)) for n in shape_KJI)
            nbytes = int(np.prod(shape_KJI))
            print(f"\nNote: {free / 2 ** 30:.1f} GB free in {folder}: memory-mapped volume scaled down to "
                  f"{shape_KJI[::-1]} voxels")
        nk, nj, ni = shape_KJI
        path = os.path.join(folder, "volume.raw")
        with open(path, "wb") as file:
            file.truncate(nbytes)  # sparse: no disk blocks until written
        # The section: an arc in the axial plane (i along the arc, a shallow bend in j) at the middle
        # slice, its rulings along k. Voxels are written (random) in the band of rows it crosses only.
        columns, rows = (64, 64) if quick else (512, 512)
        t = np.linspace(0, 1, columns)
        origins_IJK = np.column_stack([ni * (0.25 + 0.5 * t), nj * 0.5 + 0.02 * nj * np.sin(np.pi * t),
                                       np.full(columns, nk / 2 - rows / 2 * 0.8)])
        rowStep_IJK = np.array([0.0, 0.0, 0.8])
        jLow, jHigh = int(nj * 0.5) - 4, int(nj * 0.52) + 6
        kLow, kHigh = int(origins_IJK[0, 2]) - 3, int(origins_IJK[0, 2] + rows * 0.8) + 4
        rng = np.random.default_rng(0)
        with open(path, "r+b") as file:
            for k in range(kLow, kHigh):
                file.seek((k * nj + jLow) * ni)
                file.write(rng.integers(0, 256, size=(jHigh - jLow) * ni, dtype=np.uint8).tobytes())
        written = (kHigh - kLow) * (jHigh - jLow) * ni
        volume = np.memmap(path, dtype=np.uint8, mode="r", shape=shape_KJI)
        before = currentRssMb()
        table = Table(f"Memory-mapped {ni} x {nj} x {nk} uint8 volume ({nbytes / 1e9:.2f} GB file, sparse: "
                      f"{written / 1e6:.0f} MB of it written, where the section passes)", TIMING_COLUMNS)
        for interpolation in INTERPOLATION_MODES:
            runs = max(3, repeats // 4) if interpolation == "cubic" else repeats
            addTiming(table, "sampling (memmap)", "memmap uint8", (rows, columns), interpolation, timeRuns(
                lambda: sampleRuledGrid(volume, origins_IJK, rowStep_IJK, rows, interpolation), runs))
        values, inside = sampleRuledGrid(volume, origins_IJK, rowStep_IJK, rows, "linear")
        after = currentRssMb()
        broughtIn = (after - before) * 2 ** 20 / nbytes
        recordTarget(f"memory-mapped {nbytes / 1e9:.2f} GB uint8 file: sampling touches only voxels near the surface "
                     "(under 10 % of the file)", f"{after - before:.0f} MB brought in ({100 * broughtIn:.1f} %)",
                     bool(broughtIn < 0.1))
        table.print()
        print(f"Resident memory of the process: {before:.0f} MB before sampling the memory-mapped volume, "
              f"{after:.0f} MB after ({after - before:.1f} MB brought in, "
              f"{100 * (after - before) * 2 ** 20 / nbytes:.2f} % of the file); {inside.mean() * 100:.0f} % of the "
              f"pixels inside, mean value {values[inside].mean():.1f} (random bytes: about 127.5)")
        del volume
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny volumes and few runs (a smoke test)")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per figure (default 20; 3 if --quick)")
    parser.add_argument("--freeform", action="store_true",
                        help="only the free-form section update (tools/benchmarkFreeform.py; in the default run too)")
    parser.add_argument("--ruled", action="store_true",
                        help="only the ruled section update: stages, scaling, its sampling beside scipy, VTK and vmtk "
                        "(in the default run too)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 20)
    started = time.perf_counter()
    print(f"Machine: {machineDescription()}")
    from benchmarkFreeform import benchmarkFreeform  # here: it imports this module's helpers
    if args.freeform:
        benchmarkFreeform(repeats, args.quick)
        printTargets(args.quick)
        return 0
    scene = mrml.createScene()
    sizes = (24, 32, 48) if args.quick else (256, 512, 768)  # the same 256 mm cube
    outputs = (32, 64, 128) if args.quick else (256, 512, 1024)
    if args.ruled:
        comparisonInputs, memoryNotes, cubicFull = benchmarkUpdates(scene, sizes, outputs, repeats, sizes[1],
                                                                    outputs[1])
        benchmarkComparisons(comparisonInputs, repeats, cubicFull)
        benchmarkVmtk(comparisonInputs[0], cubicFull, repeats, args.quick)
        del comparisonInputs
        print()
        for note in memoryNotes:
            print(note)
        printTargets(args.quick)
        return 0
    benchmarkMemmap(repeats, args.quick)  # first, while the process holds little memory
    comparisonInputs, memoryNotes, cubicFull = benchmarkUpdates(scene, sizes, outputs, repeats, sizes[1], outputs[1])
    benchmarkComparisons(comparisonInputs, repeats, cubicFull)
    benchmarkVmtk(comparisonInputs[0], cubicFull, repeats, args.quick)
    del comparisonInputs
    benchmarkFreeform(repeats, args.quick)
    print()
    for note in memoryNotes:
        print(note)
    print(f"Peak resident memory of the process (ru_maxrss): {peakRssMb():.0f} MB")
    printTargets(args.quick)
    print(f"Machine at the end: load average {' '.join(f'{value:.2f}' for value in os.getloadavg())}; "
          f"benchmark took {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
