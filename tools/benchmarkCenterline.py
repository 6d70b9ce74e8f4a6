"""Benchmark of `curved-sections centerline` on a 512^3 mask (the issue's target: at most 5 s on 2 cores).

The mask is an aorta-like tube (radius 15 voxels: ascending, arch, descending, about 900 voxels long) in a
512^3 label image of 0.7 mm voxels, as a CT angiogram's TotalSegmentator aorta. Prints the time of the
centerline computation from the array (CurvedSectionsLib.segmentation.Centerline.computeCenterline) and of the
whole command (a new process: its imports, reading the compressed NIfTI file, the centerline, the curve file),
each the best of --repeat runs, beside the target (TARGET_SECONDS). Wall times grow with the machine's load.

  python tools/benchmarkCenterline.py [--size 512] [--repeat 2] [--threads 2]
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "CurvedSections"))
TARGET_SECONDS = 5.0  # issue 22: the whole command on a 512^3 mask, on 2 cores


def archAxis_KJI(size: int) -> np.ndarray:
    """The axis (k, j, i) of an aorta-like arch scaled to a size^3 volume."""
    scale = size / 512.0
    turn = np.linspace(0, np.pi, 600)
    ascending = np.column_stack([np.linspace(100, 420, 600), np.full(600, 180.0), np.linspace(250, 256, 600)])
    arch = np.column_stack([420 + 60 * np.sin(turn), 245 - 65 * np.cos(turn), np.full(600, 256.0)])
    descending = np.column_stack([np.linspace(420, 20, 800), np.full(800, 310.0), np.linspace(256, 262, 800)])
    return np.vstack([ascending, arch, descending]) * scale


def archMask(size: int, radiusVoxels: float) -> np.ndarray:
    from scipy import ndimage

    axis = archAxis_KJI(size)
    low = np.maximum(np.floor(axis.min(axis=0) - radiusVoxels - 2).astype(int), 0)
    high = np.minimum(np.ceil(axis.max(axis=0) + radiusVoxels + 3).astype(int), size)
    notAxis = np.ones(tuple(high - low), dtype=bool)
    notAxis[tuple(np.clip(np.rint(axis - low).astype(int), 0, high - low - 1).T)] = False
    mask = np.zeros((size,) * 3, dtype=np.uint8)
    mask[low[0]:high[0], low[1]:high[1], low[2]:high[2]] = ndimage.distance_transform_edt(notAxis) <= radiusVoxels
    return mask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2, help="OMP/BLAS threads (the target is for 2 cores)")
    arguments = parser.parse_args()
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[variable] = str(arguments.threads)

    import SimpleITK as sitk

    from CurvedSectionsLib.segmentation.Centerline import computeCenterline

    size = arguments.size
    spacingMm = 0.7
    mask = archMask(size, 15 * size / 512)
    ijkToRas = np.diag([spacingMm, spacingMm, spacingMm, 1.0])
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times grow with it)")
    print(f"mask: {size}^3 voxels of {spacingMm} mm, {int(mask.sum()):,} in the tube (radius {15 * size / 512:.0f} "
          "voxels)")
    computeCenterline(mask[:64, :64, :64] | 1, ijkToRas)  # imports and first calls outside the timing
    best = bestCpu = np.inf
    for _ in range(arguments.repeat):
        started, startedCpu = time.perf_counter(), time.process_time()
        result = computeCenterline(mask, ijkToRas)
        best, bestCpu = min(best, time.perf_counter() - started), min(bestCpu, time.process_time() - startedCpu)
    print(f"centerline from the array: {best:.2f} s (best of {arguments.repeat}), {bestCpu:.2f} s of CPU; length "
          f"{result.main.lengthMm:.0f} mm, median radius {np.median(result.main.radiiMm):.1f} mm (true {15 * size / 512 * spacingMm:.1f})")
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "aorta.nii.gz")
        image = sitk.GetImageFromArray(mask)
        image.SetSpacing((spacingMm,) * 3)
        sitk.WriteImage(image, path, useCompression=True)
        command = [sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "centerline", "--segmentation", path]
        environment = dict(os.environ, PYTHONPATH=os.path.join(REPO, "CurvedSections"))
        best = bestCpu = np.inf
        for run in range(arguments.repeat):
            out = os.path.join(folder, f"c{run}.mrk.json")
            started, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(command + ["--out", out], check=True, env=environment, capture_output=True)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            best = min(best, time.perf_counter() - started)
            bestCpu = min(bestCpu, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        verdict = "within" if best <= TARGET_SECONDS else "OVER"
        print(f"curved-sections centerline (a new process: imports, reading the .nii.gz, the curve file): "
              f"{best:.2f} s (best of {arguments.repeat}), {bestCpu:.2f} s of CPU; target {TARGET_SECONDS:g} s on 2 "
              f"cores: {verdict}")


if __name__ == "__main__":
    main()
