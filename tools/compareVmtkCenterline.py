"""Our centerline of the real aorta mask beside vmtk's (vmtkcenterlines, Voronoi-based), with figures.

vmtk 1.5.2 comes from the package index, in a Python 3.12 virtual environment of its own (it pulls its own VTK):
this script creates it when it is missing (VMTK_VENV, default .vmtk-venv in the checkout; the interpreter:
VMTK_PYTHON, else python3.12 on the PATH or in pyenv's versions) and says "skipped" and exits 0 when it cannot
(no Python 3.12, no network, no wheel), or when the mask is absent.

The same surface for both: the mask's marching-cubes surface (skimage, level 0.5, in RAS), smoothed by vmtk's
Taubin filter (30 iterations, pass band 0.1) as vmtk's own pipelines do; vmtk's seeds are the ends of our
centerline (vmtk needs them: it snaps them to the surface). Figures: the mean distance from our curve to vmtk's
(and back), the 95th percentile, both lengths. The issue's targets: a mean within 1.5 mm, lengths within 10%.

  python tools/compareVmtkCenterline.py [--mask FILE] [--check]     (--check: exit 1 when a target is missed)
  python tools/compareVmtkCenterline.py --worker SURFACE.vtp OUT.vtp X,Y,Z X,Y,Z   (inside the vmtk environment)
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_MASK = os.path.join(os.path.dirname(REPO), "shared", "data", "ts_aorta_cta", "aorta.nii.gz")
VMTK_REQUIREMENT = "vmtk==1.5.2"
MEAN_DISTANCE_TARGET_MM = 1.5
LENGTH_TOLERANCE = 0.10


def vmtkWorker(surfacePath: str, outPath: str, source: str, target: str) -> None:
    """Runs in the vmtk environment: smoothing, then vmtkcenterlines between the two seeds."""
    from vmtk import vmtkscripts

    reader = vmtkscripts.vmtkSurfaceReader()
    reader.InputFileName = surfacePath
    reader.Execute()
    smoothing = vmtkscripts.vmtkSurfaceSmoothing()
    smoothing.Surface = reader.Surface
    smoothing.Method = "taubin"
    smoothing.NumberOfIterations = 30
    smoothing.PassBand = 0.1
    smoothing.Execute()
    centerlines = vmtkscripts.vmtkCenterlines()
    centerlines.Surface = smoothing.Surface
    centerlines.SeedSelectorName = "pointlist"
    centerlines.SourcePoints = [float(value) for value in source.split(",")]
    centerlines.TargetPoints = [float(value) for value in target.split(",")]
    centerlines.AppendEndPoints = 1
    centerlines.Resampling = 1
    centerlines.ResamplingStepLength = 0.5
    centerlines.Execute()
    writer = vmtkscripts.vmtkSurfaceWriter()
    writer.Surface = centerlines.Centerlines
    writer.OutputFileName = outPath
    writer.Execute()


def _python312() -> str | None:
    candidates = [os.environ.get("VMTK_PYTHON"), shutil.which("python3.12")]
    candidates += sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.12*/bin/python3.12")))
    for candidate in filter(None, candidates):
        try:
            completed = subprocess.run([candidate, "-c", "import sys; print(sys.version_info[:2] == (3, 12))"],
                                       capture_output=True, text=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if completed.stdout.strip() == "True":
            return candidate
    return None


def existingVmtkPython() -> str | None:
    """The python of the vmtk environment (VMTK_VENV, default .vmtk-venv), where it exists and imports vmtk."""
    python = os.path.join(os.environ.get("VMTK_VENV", os.path.join(REPO, ".vmtk-venv")), "bin", "python")
    check = [python, "-c", "from vmtk import vmtkscripts"]
    if os.path.exists(python) and subprocess.run(check, capture_output=True).returncode == 0:
        return python
    return None


def vmtkPython() -> tuple[str | None, str]:
    """(the vmtk environment's python, created where missing, or None, and why not)."""
    venv = os.environ.get("VMTK_VENV", os.path.join(REPO, ".vmtk-venv"))
    python = os.path.join(venv, "bin", "python")
    check = [python, "-c", "from vmtk import vmtkscripts"]
    if existingVmtkPython():
        return python, ""
    interpreter = _python312()
    if interpreter is None:
        return None, "no Python 3.12 found (set VMTK_PYTHON)"
    print(f"creating {venv} with {interpreter} and installing {VMTK_REQUIREMENT} (once; it pulls VTK) ...", flush=True)
    steps = [[interpreter, "-m", "venv", venv], [python, "-m", "pip", "install", "--quiet", VMTK_REQUIREMENT]]
    for step in steps:
        completed = subprocess.run(step, capture_output=True, text=True)
        if completed.returncode != 0:
            lines = (completed.stderr or completed.stdout).strip().splitlines()
            return None, f"{' '.join(step[-3:])} failed: {lines[-1] if lines else completed.returncode}"
    if subprocess.run(check, capture_output=True).returncode != 0:
        return None, f"{VMTK_REQUIREMENT} installed but does not import"
    return python, ""


def maskSurface(mask_KJI, ijkToRas):
    """The marching-cubes surface of a mask (level 0.5) as vtkPolyData in RAS."""
    import numpy as np
    import vtk
    from skimage.measure import marching_cubes
    from vtk.util import numpy_support

    vertices_KJI, faces, _, _ = marching_cubes(np.pad(mask_KJI.astype(np.float32), 1), 0.5)
    vertices_RAS = (vertices_KJI - 1)[:, ::-1] @ ijkToRas[:3, :3].T + ijkToRas[:3, 3]
    points = vtk.vtkPoints()
    points.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(vertices_RAS), deep=True))
    cells = vtk.vtkCellArray()
    cells.SetData(numpy_support.numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(faces) + 1, 3), deep=True),
                  numpy_support.numpy_to_vtkIdTypeArray(faces.astype(np.int64).ravel(), deep=True))
    surface = vtk.vtkPolyData()
    surface.SetPoints(points)
    surface.SetPolys(cells)
    return surface


def compare(maskPath: str, python: str) -> dict:
    """Our centerline and vmtk's of the mask; the figures."""
    import numpy as np
    import vtk
    from scipy import spatial
    from vtk.util import numpy_support

    sys.path.insert(0, os.path.join(REPO, "CurvedSections"))
    from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm, resampleByArcLengthMm
    from CurvedSectionsLib.segmentation import Masks
    from CurvedSectionsLib.segmentation.Centerline import computeCenterline

    mask = Masks.readLabelMask(maskPath)
    ours = computeCenterline(mask.array_KJI, mask.ijkToRas, name=mask.description).main
    with tempfile.TemporaryDirectory() as folder:
        surfacePath, outPath = os.path.join(folder, "surface.vtp"), os.path.join(folder, "centerline.vtp")
        writer = vtk.vtkXMLPolyDataWriter()
        writer.SetFileName(surfacePath)
        writer.SetInputData(maskSurface(mask.array_KJI, mask.ijkToRas))
        writer.Write()
        seeds = [",".join(f"{value:.4f}" for value in point) for point in (ours.points_RAS[0], ours.points_RAS[-1])]
        completed = subprocess.run([python, os.path.abspath(__file__), "--worker", surfacePath, outPath, *seeds],
                                   capture_output=True, text=True, timeout=1200)
        if completed.returncode != 0 or not os.path.exists(outPath):
            raise RuntimeError(f"vmtk failed: {(completed.stderr or completed.stdout).strip()[-500:]}")
        reader = vtk.vtkXMLPolyDataReader()
        reader.SetFileName(outPath)
        reader.Update()
        theirs = reader.GetOutput()
    line = theirs.GetCell(0)  # source to target: one line
    ids = [line.GetPointId(index) for index in range(line.GetNumberOfPoints())]
    vmtk_RAS = numpy_support.vtk_to_numpy(theirs.GetPoints().GetData()).astype(float)[ids]
    oursDense = resampleByArcLengthMm(ours.points_RAS, 0.1)[0]
    vmtkDense = resampleByArcLengthMm(vmtk_RAS, 0.1)[0]
    toVmtk = spatial.cKDTree(vmtkDense).query(oursDense)[0]
    toOurs = spatial.cKDTree(oursDense).query(vmtkDense)[0]
    radii = numpy_support.vtk_to_numpy(theirs.GetPointData().GetArray("MaximumInscribedSphereRadius"))[ids]
    return {"mask": maskPath, "oursLengthMm": float(cumulativeArcLengthMm(ours.points_RAS)[-1]),
            "vmtkLengthMm": float(cumulativeArcLengthMm(vmtk_RAS)[-1]),
            "meanDistanceToVmtkMm": float(toVmtk.mean()), "meanDistanceFromVmtkMm": float(toOurs.mean()),
            "p95DistanceToVmtkMm": float(np.percentile(toVmtk, 95)), "maxDistanceToVmtkMm": float(toVmtk.max()),
            "oursMedianRadiusMm": float(np.median(ours.radiiMm)), "vmtkMedianRadiusMm": float(np.median(radii))}


def main(argv: list) -> int:
    if argv[:1] == ["--worker"]:
        vmtkWorker(*argv[1:5])
        return 0
    maskPath = argv[argv.index("--mask") + 1] if "--mask" in argv else DEFAULT_MASK
    if not os.path.exists(maskPath):
        print(f"vmtk comparison: skipped (no mask {maskPath})")
        return 0
    python, reason = vmtkPython()
    if python is None:
        print(f"vmtk comparison: skipped ({reason})")
        return 0
    figures = compare(maskPath, python)
    lengthRatio = figures["oursLengthMm"] / figures["vmtkLengthMm"]
    print(f"vmtk comparison ({os.path.basename(maskPath)}): mean distance {figures['meanDistanceToVmtkMm']:.2f} mm "
          f"(vmtk to ours {figures['meanDistanceFromVmtkMm']:.2f}, 95th percentile "
          f"{figures['p95DistanceToVmtkMm']:.2f}, max {figures['maxDistanceToVmtkMm']:.2f}); length {figures['oursLengthMm']:.1f} mm, vmtk "
          f"{figures['vmtkLengthMm']:.1f} mm ({100 * (lengthRatio - 1):+.1f}%); median radius "
          f"{figures['oursMedianRadiusMm']:.1f} mm, vmtk {figures['vmtkMedianRadiusMm']:.1f} mm")
    if "--json" in argv:
        print(json.dumps(figures))
    missed = figures["meanDistanceToVmtkMm"] > MEAN_DISTANCE_TARGET_MM or abs(lengthRatio - 1) > LENGTH_TOLERANCE
    return 1 if missed and "--check" in argv else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
