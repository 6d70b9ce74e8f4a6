"""First use after the set-up: the first ruled and the first free-form section of a new process (issue 21, "No
compile pause": at most 1.5 s and 2 s once `make demo`'s set-up is done), and the main thread beside a background
warm-up (the Slicer module's and the web page's start).

Each figure comes from a new Python process (the script runs itself with --child), using the kernels' cache as
the set-up leaves it (Backend.cacheDir(); the warm-up is run first, which loads it in seconds where it is full):

- ruled: the demo's aorta (phantom on 1 mm voxels, 40 mm half-width, 1 mm step, linear);
- free-form: the demo's aorta tree (3 curves, 0.5 mm step, linear);
- background: Warmup.warmUpInBackground() started, then the demo's ruled section computed in the main thread while it
  runs (the numpy path), and a 5 ms ticker in the main thread: its longest gap is the longest freeze a view would see.

--cold also measures the same in an empty cache folder (what a fresh installation without the warm-up saw: the
kernels compiled on first use; over a minute on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

TARGETS_S = {"ruled": 1.5, "freeform": 2.0}


def _kernelCounts() -> tuple:
    from CurvedSectionsLib import Warmup
    from CurvedSectionsLib.compute import Backend

    counts = [Warmup.dispatcherCounts(dispatcher) for module in Backend.KERNEL_MODULES
              for dispatcher in Warmup.kernelDispatchers(module).values()]
    return sum(misses for _, misses in counts), sum(hits for hits, _ in counts)


def makeDemoPhantom(folder: str) -> None:
    """The demo's phantom (1 mm voxels) and curves into folder, made once for the measuring processes."""
    from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS, makePhantom

    phantom = makePhantom(spacingMm=1.0)
    np.savez(os.path.join(folder, "phantom.npz"), array_KJI=phantom.array_KJI, ijkToRas=phantom.ijkToRas,
             aorta=phantom.aortaControlPoints_RAS, **{f"tree{index}": points for index, points in
                                                      enumerate(aortaTreeBoundaryCurves_RAS(phantom))})


def _demoInputs(folder: str):
    from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene

    saved = np.load(os.path.join(folder, "phantom.npz"))
    scene = createScene()
    volume = addVolumeFromArray(scene, saved["array_KJI"], saved["ijkToRas"], "Phantom")
    aorta = addCurve(scene, saved["aorta"], "Aorta")
    tree = [addCurve(scene, saved[f"tree{index}"], f"tree {index}") for index in range(3)]
    return scene, volume, aorta, tree


def child(kind: str, folder: str) -> dict:
    """One measurement in this (new) process."""
    importStart = time.perf_counter()
    from CurvedSectionsLib.cli.Demo import AORTA_PARAMETERS, TREE_PARAMETERS
    from CurvedSectionsLib.compute import Backend
    from CurvedSectionsLib.Logic import SectionLogic

    importSeconds = time.perf_counter() - importStart
    phantomStart = time.perf_counter()
    scene, volume, aorta, tree = _demoInputs(folder)
    phantomSeconds = time.perf_counter() - phantomStart
    logic = SectionLogic(scene)
    figures = {"imports": importSeconds, "inputs": phantomSeconds, "cacheDir": Backend.cacheDir()}
    if kind == "background":
        from CurvedSectionsLib import Warmup

        gaps, done = [], []
        warmUpStart = time.perf_counter()
        thread = Warmup.warmUpInBackground(onDone=lambda error: done.append(time.perf_counter() - warmUpStart))
        sectionStart = time.perf_counter()
        logic.computeRuledSection(volume, aorta, AORTA_PARAMETERS)
        figures["sectionDuringWarmUp"] = time.perf_counter() - sectionStart
        last = time.perf_counter()
        while thread is not None and thread.is_alive():
            time.sleep(0.005)
            now = time.perf_counter()
            gaps.append(now - last - 0.005)
            last = now
        if thread is not None:
            thread.join()
        figures.update(warmUp=done[0] if done else None, longestTickerGap=max(gaps, default=0.0), ticks=len(gaps))
        return figures
    start = time.perf_counter()
    if kind == "ruled":
        logic.computeRuledSection(volume, aorta, AORTA_PARAMETERS)
    else:
        logic.computeFreeformSection(volume, tree, TREE_PARAMETERS)
    figures["section"] = time.perf_counter() - start
    figures["compiled"], figures["loaded"] = _kernelCounts()
    return figures


def runChild(kind: str, cacheDir: str | None, folder: str) -> dict:
    env = dict(os.environ)
    if cacheDir is not None:
        env["NUMBA_CACHE_DIR"] = cacheDir
    done = subprocess.run([sys.executable, __file__, "--child", kind, folder], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(done.stderr)
    return json.loads(done.stdout.strip().splitlines()[-1])


def report(label: str, cacheDir: str | None, folder: str) -> None:
    for kind in ("ruled", "freeform"):
        figures = runChild(kind, cacheDir, folder)
        verdict = "within" if figures["section"] <= TARGETS_S[kind] else "OVER"
        print(f"  {label} first {kind:8s} section in a new process: {figures['section']:6.2f} s ({verdict} the "
              f"{TARGETS_S[kind]} s target); kernels {figures['compiled']} compiled, {figures['loaded']} loaded from "
              f"the cache (before it: imports {figures['imports']:.1f} s, inputs {figures['inputs']:.1f} s)")
    figures = runChild("background", cacheDir, folder)
    print(f"  {label} background warm-up: {figures['warmUp']:.1f} s; meanwhile the first ruled section took "
          f"{figures['sectionDuringWarmUp']:.2f} s (numpy) and the main thread's 5 ms ticker was late by at most "
          f"{1000 * figures['longestTickerGap']:.0f} ms ({figures['ticks']} ticks)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--child", nargs=2, metavar=("KIND", "FOLDER"), help=argparse.SUPPRESS)
    parser.add_argument("--cold", action="store_true", help="also measure with an empty cache (over a minute)")
    arguments = parser.parse_args()
    if arguments.child:
        print(json.dumps(child(*arguments.child)))
        return
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"First use (issue 21: first ruled section <= 1.5 s, first free-form <= 2 s in a new process after the "
          f"set-up); {os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    start = time.perf_counter()
    warmUp = subprocess.run([sys.executable, "-m", "CurvedSectionsLib.Warmup"], capture_output=True, text=True)
    print(f"  set-up's warm-up (run again; loads where the cache is full): {time.perf_counter() - start:.1f} s: "
          f"{warmUp.stdout.strip() or warmUp.stderr.strip()}")
    with tempfile.TemporaryDirectory(prefix="curved-sections-first-use-") as folder:
        makeDemoPhantom(folder)
        report("after the warm-up:", None, folder)
        if arguments.cold:
            with tempfile.TemporaryDirectory(prefix="curved-sections-cold-cache-") as cacheDir:
                report("empty cache:      ", cacheDir, folder)


if __name__ == "__main__":
    main()
