"""vmtk's curved MPR (vtkvmtkCurvedMPRImageFilter, cubic: it reslices with vtkImageReslice's cubic kernel) timed in
vmtk's own Python, for the benchmarks that compare with it (tools/benchmarkCrossSections.py, and tools/benchmark.py:
benchmarkVmtk, vmtk beside our cubic ruled update per output pixel).

vmtk 1.5.2 needs Python 3.12 and its own VTK, so it runs in a Python of its own: VMTK_PYTHON (a Python that imports
vmtk), else the environment tools/compareVmtkCenterline.py makes (VMTK_VENV, default .vmtk-venv in the checkout).
The volume is handed over as a .npy file ([k, j, i], 1 mm voxels at the origin: world = voxel coordinates).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A Python with vmtk, first VMTK_PYTHON, then vmtk's own environment as tools/compareVmtkCenterline.py makes it
VMTK_PYTHONS = (os.environ.get("VMTK_PYTHON", ""),
                os.path.join(os.environ.get("VMTK_VENV", os.path.join(REPO, ".vmtk-venv")), "bin", "python"))
WHERE = ".vmtk-venv, VMTK_VENV or VMTK_PYTHON"

# Run in vmtk's interpreter: reads the volume and the centre points, makes the centreline's Frenet tangents and
# parallel transport normals with vmtk's own filters, then times the curved MPR for each thread count asked.
VMTK_WORKER = r"""
import json, sys, time
import numpy as np
import vtk
from vtk.util import numpy_support
from vmtk import vtkvmtk, vmtkscripts
volumePath, pointsPath = sys.argv[1], sys.argv[2]
pixels, stepMm, repeats = int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
threadCounts = [int(value) for value in sys.argv[6].split(",")]
defaultThreads = vtk.vtkMultiThreader.GetGlobalDefaultNumberOfThreads()
array = np.load(volumePath, mmap_mode="r")
image = vtk.vtkImageData()
image.SetDimensions(array.shape[2], array.shape[1], array.shape[0])
scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(array).reshape(-1), deep=False)
image.GetPointData().SetScalars(scalars)
points = np.load(pointsPath)
vtkPoints = vtk.vtkPoints()
line = vtk.vtkPolyLine()
line.GetPointIds().SetNumberOfIds(len(points))
for index, point in enumerate(points):
    vtkPoints.InsertNextPoint(*point)
    line.GetPointIds().SetId(index, index)
cells = vtk.vtkCellArray()
cells.InsertNextCell(line)
polyline = vtk.vtkPolyData()
polyline.SetPoints(vtkPoints)
polyline.SetLines(cells)
geometry = vmtkscripts.vmtkCenterlineGeometry()
geometry.Centerlines = polyline
geometry.Execute()
attributes = vmtkscripts.vmtkCenterlineAttributes()
attributes.Centerlines = geometry.Centerlines
attributes.Execute()
centerline = attributes.Centerlines


def timeCurvedMpr():
    times, cpuTimes = [], []
    for _ in range(repeats + 1):  # the first run is not timed (the volume's pages, the first allocations)
        cpuStart, start = time.process_time(), time.perf_counter()
        curved = vtkvmtk.vtkvmtkCurvedMPRImageFilter()
        curved.SetInputData(image)
        curved.SetCenterline(centerline)
        curved.SetParallelTransportNormalsArrayName("ParallelTransportNormals")
        curved.SetFrenetTangentArrayName("FrenetTangent")
        curved.SetInplaneOutputSpacing(stepMm, stepMm)
        curved.SetInplaneOutputSize(pixels, pixels)
        curved.SetReslicingBackgroundLevel(-1024.0)
        curved.UpdateInformation()
        info = curved.GetOutputInformation(0)
        output = curved.GetOutput()  # vmtk 1.5 with VTK 9 needs its output allocated before Update
        output.SetExtent(info.Get(vtk.vtkStreamingDemandDrivenPipeline.WHOLE_EXTENT()))
        output.AllocateScalars(image.GetScalarType(), 1)
        vtk.vtkDataObject.SetPointDataActiveScalarInfo(info, image.GetScalarType(), 1)
        curved.Update()
        times.append(time.perf_counter() - start)
        cpuTimes.append(time.process_time() - cpuStart)
    return times[1:], cpuTimes[1:], list(curved.GetOutput().GetDimensions())


runs = []
for threads in threadCounts:  # vmtk's filter makes a new vtkImageReslice each run: it takes the global default
    vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(threads)  # 0: no limit
    vtk.vtkMultiThreader.SetGlobalDefaultNumberOfThreads(threads or defaultThreads)
    seconds, cpuSeconds, dimensions = timeCurvedMpr()
    runs.append({"seconds": seconds, "cpuSeconds": cpuSeconds, "dimensions": dimensions,
                 "threads": threads or defaultThreads})
try:
    from importlib.metadata import version
    vmtkVersion = version("vmtk")
except Exception:
    vmtkVersion = "(version unknown)"
for run in runs:
    run["version"] = vmtkVersion
print(json.dumps(runs))
"""


def vmtkPython() -> str | None:
    """The first Python of VMTK_PYTHONS that has vmtk's curved MPR, or None."""
    for candidate in VMTK_PYTHONS:
        if candidate and os.path.exists(candidate):
            check = subprocess.run([candidate, "-c", "from vmtk import vtkvmtk; vtkvmtk.vtkvmtkCurvedMPRImageFilter"],
                                   capture_output=True, text=True)
            if check.returncode == 0:
                return candidate
    return None


def runCurvedMpr(python: str, array_KJI: np.ndarray, centres: np.ndarray, pixels: int, stepMm: float, repeats: int,
                 threadCounts=(0,)):
    """(runs, None) or (None, why not): vmtk's curved MPR of pixels x pixels planes at centres (voxel coordinates),
    repeats timed runs (after an untimed one) for each of threadCounts (0: VTK's default). A run a thread count:
    seconds (wall), cpuSeconds (the process's CPU time, all threads), dimensions, threads, version."""
    with tempfile.TemporaryDirectory(prefix="curved-sections-vmtk-") as folder:
        volumePath, pointsPath = os.path.join(folder, "volume.npy"), os.path.join(folder, "points.npy")
        np.save(volumePath, array_KJI)
        np.save(pointsPath, centres)
        completed = subprocess.run([python, "-c", VMTK_WORKER, volumePath, pointsPath, str(pixels), str(stepMm),
                                    str(repeats), ",".join(map(str, threadCounts))], capture_output=True, text=True,
                                   timeout=600)
    if completed.returncode != 0:
        lastLine = (completed.stderr.strip().splitlines() or ["no message"])[-1]
        return None, f"vmtk failed: {lastLine}"
    return json.loads(completed.stdout.strip().splitlines()[-1]), None


def benchmarkVmtk(array, cubicFull, repeats, quick):
    """vmtk's curved MPR (vtkvmtkCurvedMPRImageFilter, cubic) of as many output pixels as our ruled section (64 planes
    of 64 x 64, 1 voxel apart, along an arc), from the same volume, on one thread and on VTK's default, beside our
    full cubic ruled update, per output pixel (issue 21; tools/benchmark.py's table and target). cubicFull: (wall ms,
    shape, CPU ms) of our update's runs."""
    from benchmark import Table, cpuSnapshot, recordTarget  # here: benchmark imports this module
    from CurvedSectionsLib.compute.Threads import threadCount

    python = vmtkPython()
    if python is None:
        print(f"\nvmtk: skipped (no Python with vmtk: {WHERE})")
        return
    side = max(8, int(round(np.sqrt(np.prod(cubicFull[1])) ** (2 / 3))))  # side^3 pixels, about the section's
    radius, middle = 0.35 * array.shape[0], 0.5 * (np.array(array.shape) - 1)
    angles = (np.arange(side) - side / 2) / radius
    centres_IJK = np.column_stack([middle[2] + radius * np.sin(angles), middle[1] - radius * np.cos(angles) + radius,
                                   np.full(side, middle[0])])
    started = cpuSnapshot()
    runs, problem = runCurvedMpr(python, array, centres_IJK, side, 1.0, max(3, repeats // 4), (1, 0))
    if problem:
        print(f"\nvmtk: skipped ({problem})")
        return
    oursMedian, ourPixels = float(np.median(cubicFull[0])), cubicFull[1][0] * cubicFull[1][1]
    ours = oursMedian * 1e6 / ourPixels
    oursCpu = float(np.median(cubicFull[2])) * 1e6 / ourPixels
    table = Table(f"Cubic per output pixel: our full ruled update beside vmtk {runs[0]['version']}'s curved MPR, same "
                  f"{array.shape[0]}^3 int16 volume (ratio = ours / theirs, per pixel)",
                  ("method", "output", "pixels", "median ms", "min ms", "ns/pixel", "CPU ns/pixel", "ours/theirs"))
    table.started = started
    table.add(f"CurvedSections computeRuledSection, cubic (Keys), {threadCount()} threads",
              f"{cubicFull[1][1]} x {cubicFull[1][0]}", ourPixels, oursMedian, float(cubicFull[0].min()), ours,
              oursCpu, 1.0)
    figures = []
    for run in runs:
        pixels = int(np.prod(run["dimensions"]))
        theirs = float(np.median(run["seconds"])) * 1e9 / pixels
        figures.append((theirs, run["threads"], float(np.median(run["cpuSeconds"])) * 1e9 / pixels))
        table.add(f"vtkvmtkCurvedMPRImageFilter, {run['threads']} thread{'s' if run['threads'] > 1 else ''}",
                  " x ".join(map(str, run["dimensions"])), pixels, float(np.median(run["seconds"])) * 1e3,
                  float(np.min(run["seconds"])) * 1e3, theirs, figures[-1][2], ours / theirs)
    table.print()
    # the measure: vmtk on one thread; its figure on VTK's default threads beside it, without a target
    for theirs, threads, theirsCpu in figures:
        label = "1 thread, the issue's measure" if threads == 1 else f"{threads} threads, VTK's default"
        recordTarget(f"cubic per pixel <= 1/2 vmtk's (vmtk {label})", f"{ours:.0f} ns against {theirs:.0f} ns: "
                     f"x{theirs / ours:.1f} (CPU: {oursCpu:.0f} against {theirsCpu:.0f} ns)",
                     bool(ours <= 0.5 * theirs) if threads == 1 else None)
