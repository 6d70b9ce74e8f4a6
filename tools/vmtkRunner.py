"""vmtk's curved MPR (vtkvmtkCurvedMPRImageFilter, cubic: it reslices with vtkImageReslice's cubic kernel) timed in
vmtk's own Python, for the benchmarks that compare with it (tools/benchmarkCrossSections.py, tools/benchmark.py).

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
    times = []
    for _ in range(repeats + 1):  # the first run is not timed (the volume's pages, the first allocations)
        start = time.perf_counter()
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
    return times[1:], list(curved.GetOutput().GetDimensions())


runs = []
for threads in threadCounts:  # vmtk's filter makes a new vtkImageReslice each run: it takes the global default
    vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(threads)  # 0: no limit
    vtk.vtkMultiThreader.SetGlobalDefaultNumberOfThreads(threads or defaultThreads)
    seconds, dimensions = timeCurvedMpr()
    runs.append({"seconds": seconds, "dimensions": dimensions, "threads": threads or defaultThreads})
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
    seconds, dimensions, threads, version."""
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
