"""Benchmark: the straightened volume (cross-sections along a curve) beside VTK's and vmtk's ways of making it.

Builds a random int16 CT of 512^3 voxels (1 mm) and a 500 mm curve through it (three quarters of a helix of 100 mm
radius), then times, in the same run, the same straightened volume of 61 x 61 planes at 1 mm every 1 mm (501 planes,
1.86 million voxels), trilinear:
- CurvedSections: CrossSectionLogic.computeCrossSections (frames, plane points, sampling, output nodes), and its
  sampling alone (sampleArrayWorld on the plane points);
- vtkImageReslice, one Update a plane, on the same planes (centres and axes from our frames);
- vtkProbeFilter on the same 1.86 million points;
- vmtk's vtkvmtkCurvedMPRImageFilter (vmtk 1.5.2, cubic) on the same centre points, where a Python with vmtk is
  found (tools/vmtkRunner.py: VMTK_PYTHON, or .vmtk-venv in the checkout as tools/compareVmtkCenterline.py makes it,
  VMTK_VENV): it runs in that interpreter, on the same volume handed over as a .npy file; skipped otherwise.
Each figure: the median (min) of --repeats runs; cost per output voxel in ns, and our full update's time as a ratio to
each (below 1: ours is faster).

Run: .venv/bin/python tools/benchmarkCrossSections.py [--quick] [--repeats N]   (part of `make bench`)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
from CurvedSectionsLib.geometry import CrossSections
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.sampling.Sampling import sampleArrayWorld

from vmtkRunner import WHERE, runCurvedMpr, vmtkPython

def timed(function, repeats: int):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), float(np.min(times))


def helixCurve(cubeMm: float, lengthMm: float) -> np.ndarray:
    """Three quarters of a helix about the cube's axis, lengthMm long (radius 0.2 of the cube, rise to match)."""
    radius = 0.2 * cubeMm * (lengthMm / 500.0)
    turnAngle = 1.5 * np.pi
    rise = np.sqrt(max(lengthMm ** 2 - (radius * turnAngle) ** 2, 1.0))
    t = np.linspace(0.0, turnAngle, 400)
    centre = 0.5 * cubeMm
    return np.column_stack((centre + radius * np.cos(t), centre + radius * np.sin(t),
                            centre - 0.5 * rise + rise * t / turnAngle))


def vtkImage(array_KJI: np.ndarray) -> vtk.vtkImageData:
    image = vtk.vtkImageData()
    image.SetDimensions(array_KJI.shape[2], array_KJI.shape[1], array_KJI.shape[0])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array_KJI.reshape(-1), deep=False))
    return image


def resliceEveryPlane(image: vtk.vtkImageData, frames, pixels: int, stepMm: float) -> np.ndarray:
    """vtkImageReslice on each plane (the volume's voxels are 1 mm at the origin: world = voxel coordinates)."""
    reslice = vtk.vtkImageReslice()
    reslice.SetInputData(image)
    reslice.SetOutputDimensionality(2)
    reslice.SetInterpolationModeToLinear()
    reslice.SetOutputSpacing(stepMm, stepMm, 1.0)
    origin = -0.5 * (pixels - 1) * stepMm
    reslice.SetOutputOrigin(origin, origin, 0.0)
    reslice.SetOutputExtent(0, pixels - 1, 0, pixels - 1, 0, 0)
    output = np.empty((frames.count, pixels, pixels), np.float32)
    for index in range(frames.count):
        reslice.SetResliceAxesDirectionCosines(*frames.axesU[index], *frames.axesV[index], *frames.tangents[index])
        reslice.SetResliceAxesOrigin(*frames.centers[index])
        reslice.Update()
        output[index] = numpy_support.vtk_to_numpy(reslice.GetOutput().GetPointData().GetScalars()).reshape(
            pixels, pixels)
    return output


def probeFilter(image: vtk.vtkImageData, points: np.ndarray) -> np.ndarray:
    polyData = vtk.vtkPolyData()
    vtkPoints = vtk.vtkPoints()
    vtkPoints.SetData(numpy_support.numpy_to_vtk(points.reshape(-1, 3), deep=False))
    polyData.SetPoints(vtkPoints)
    probe = vtk.vtkProbeFilter()
    probe.SetInputData(polyData)
    probe.SetSourceData(image)
    probe.Update()
    return numpy_support.vtk_to_numpy(probe.GetOutput().GetPointData().GetScalars())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="256^3 voxels and a 250 mm curve (a smoke run)")
    parser.add_argument("--repeats", type=int, default=5)
    arguments = parser.parse_args()
    size, lengthMm = (256, 250.0) if arguments.quick else (512, 500.0)
    pixels, stepMm = 61, 1.0
    print(f"Cross-sections benchmark: {size}^3 int16 voxels of 1 mm, a {lengthMm:.0f} mm curve, {pixels} x {pixels} "
          f"planes at {stepMm} mm every {stepMm} mm, trilinear; {Threads.threadCount()} sampling threads; load average "
          f"{' '.join(f'{value:.2f}' for value in os.getloadavg())}")
    array = np.random.default_rng(8).integers(-1024, 3000, size=(size, size, size), dtype=np.int16)
    scene = mrml.createScene()
    volume = mrml.addVolumeFromArray(scene, array, np.eye(4), "random CT")
    curve = mrml.addCurve(scene, helixCurve(float(size), lengthMm), "helix")
    logic = CrossSectionLogic(scene)
    parameters = CrossSectionParameters(sizeMm=(pixels - 1) * stepMm, stepMm=stepMm)
    result = logic.computeCrossSections(volume, curve, parameters)  # compiles the kernels, warms the caches
    outputs = result.outputs
    frames = result.frames
    voxels = result.image.size
    print(f"curve {frames.curveLengthMm:.1f} mm: {frames.count} planes, {voxels:,} output voxels")
    rows = []
    full = timed(lambda: logic.computeCrossSections(volume, curve, parameters, outputs=outputs), arguments.repeats)
    rows.append(("CurvedSections computeCrossSections (frames, points, sampling, output nodes)", full))
    points = CrossSections.planeGridPoints(frames, pixels, stepMm)
    worldToIjk = mrml.worldToIjkMatrix(volume)
    rows.append(("CurvedSections sampling alone (sampleArrayWorld)",
                 timed(lambda: sampleArrayWorld(array, points, worldToIjk, "linear", -1024.0), arguments.repeats)))
    rows.append(("CurvedSections frames and plane points",
                 timed(lambda: CrossSections.planeGridPoints(CrossSections.planeFrames(
                     mrml.curvePoints_World(curve), stepMm, result.ruling_RAS), pixels, stepMm), arguments.repeats)))
    image = vtkImage(array)
    # The volume node's RAS is the voxel grid here (identity), so VTK's world coordinates are the same points.
    resliced = resliceEveryPlane(image, frames, pixels, stepMm)
    ours, _ = sampleArrayWorld(array, points, worldToIjk, "linear", -1024.0)
    inside = result.insideMask
    agreement = float(np.max(np.abs(resliced[inside] - ours[inside])))
    rows.append((f"vtkImageReslice, one Update a plane (int16 output; max difference to ours {agreement:.3g})",
                 timed(lambda: resliceEveryPlane(image, frames, pixels, stepMm), arguments.repeats)))
    rows.append(("vtkProbeFilter on the same points",
                 timed(lambda: probeFilter(image, points), max(1, arguments.repeats // 2))))
    python = vmtkPython()
    if python is None:
        print(f"vmtk: skipped (no Python with vmtk: {WHERE})")
    else:
        vmtkRuns, problem = runCurvedMpr(python, array, frames.centers, pixels, stepMm, arguments.repeats)
        if problem:
            print(f"vmtk: skipped ({problem})")
        else:
            vmtkResult = vmtkRuns[0]
            seconds = vmtkResult["seconds"]
            rows.append((f"vmtk {vmtkResult['version']} vtkvmtkCurvedMPRImageFilter (cubic, its one mode; output "
                         f"{' x '.join(map(str, vmtkResult['dimensions']))})",
                         (float(np.median(seconds)), float(np.min(seconds)))))
    width = max(len(name) for name, _ in rows)
    print(f"{'method'.ljust(width)}  median (min) ms  ns per voxel  ours / theirs")
    for name, (median, minimum) in rows:
        ratio = full[0] / median if not name.startswith("CurvedSections") else float("nan")
        print(f"{name.ljust(width)}  {median * 1e3:8.1f} ({minimum * 1e3:.1f})  {median / voxels * 1e9:12.1f}  "
              + (f"{ratio:12.2f}" if np.isfinite(ratio) else ""))
    print(f"load average at the end: {' '.join(f'{value:.2f}' for value in os.getloadavg())}")


if __name__ == "__main__":
    sys.exit(main())
