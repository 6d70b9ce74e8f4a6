"""The kernels' warm-up (CurvedSectionsLib/Warmup) and its cache (compute/Backend): the background warm-up leaves
the numpy paths to every other thread until it ends, the cache folder is the one chosen, a new process loads the
warm-up's kernels from it instead of compiling them. Timings are in tools/benchmarkFirstUse.py, not here."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib import Warmup
from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.Logic import RuledSectionParameters, SectionLogic

MODULE_DIR = Path(__file__).resolve().parents[1] / "CurvedSections"
needsNumba = pytest.mark.skipif(not Backend.available(), reason="numba is not available here")


def runPython(code: str, **environment) -> dict:
    """Runs code in a new interpreter with the library on its path; the JSON it prints last."""
    env = {key: value for key, value in os.environ.items() if key not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update({"PYTHONPATH": str(MODULE_DIR), **{key: str(value) for key, value in environment.items()}})
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@needsNumba
def test_during_a_background_warm_up_only_its_thread_gets_the_kernels():
    release, seen = threading.Event(), {}

    def work():
        seen["warm-up thread"] = Backend.kernels("FlatteningKernels")
        release.wait(30)
    done = []
    thread = Backend.warmUpInBackground(work, onDone=done.append)
    try:
        assert thread is not None and thread.name == Backend.WARM_UP_THREAD_NAME
        assert Backend.warmingUp()
        assert Backend.warmUpInBackground(work) is thread  # one warm-up at a time
        assert Backend.kernels("FlatteningKernels") is None  # this thread: the numpy path
        other = []
        helper = threading.Thread(target=lambda: other.append(Backend.surfaceKernels()))
        helper.start()
        helper.join()
        assert other == [None]
    finally:
        release.set()
    assert Backend.waitForWarmUp(30)
    assert done == [None]
    assert seen["warm-up thread"] is not None and seen["warm-up thread"].__name__.endswith("FlatteningKernels")
    assert Backend.kernels("FlatteningKernels") is seen["warm-up thread"]
    assert not Backend.warmingUp()


@needsNumba
def test_a_section_during_the_warm_up_takes_the_numpy_path_and_the_kernels_afterwards(
        a_phantom_volume_node, an_aorta_curve_node, a_scene, monkeypatch):
    logic = SectionLogic(a_scene)
    parameters = RuledSectionParameters(interpolation="linear", stepMm=2.0, halfWidthMm=20.0)
    samplingKernels = Backend.samplingKernels()
    calls = []

    def counted(kernel):
        return lambda *arguments: calls.append(kernel.__name__) or kernel(*arguments)
    for name in ("sampleGrid", "sampleGridCubic", "sampleWorldPoints"):
        monkeypatch.setattr(samplingKernels, name, counted(getattr(samplingKernels, name)))
    with Backend.compiledKernels(False):
        numpyImage = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, parameters).image.copy()

    release = threading.Event()
    Backend.warmUpInBackground(lambda: release.wait(30))
    try:
        during = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, parameters).image.copy()
    finally:
        release.set()
    assert calls == []  # the numpy path
    assert Backend.waitForWarmUp(30)
    after = logic.computeRuledSection(a_phantom_volume_node, an_aorta_curve_node, parameters).image
    assert calls and set(calls) <= {"sampleGrid", "sampleWorldPoints"}  # the kernels
    np.testing.assert_array_equal(during, numpyImage)
    np.testing.assert_allclose(after, numpyImage, rtol=0, atol=1e-4 * np.ptp(numpyImage))


@needsNumba
def test_a_failing_warm_up_is_reported_and_leaves_the_kernels_on():
    def work():
        raise RuntimeError("no compiler today")
    done = []
    Backend.warmUpInBackground(work, onDone=done.append)
    assert Backend.waitForWarmUp(30)
    assert len(done) == 1 and isinstance(done[0], RuntimeError)
    assert Backend.kernels("DistortionKernels") is not None


def test_without_the_kernels_there_is_no_background_warm_up(compiledSwitch):
    compiledSwitch(False)
    done = []
    assert Backend.warmUpInBackground(lambda: done.append("ran"), onDone=done.append) is None
    assert done == [] and not Backend.warmingUp()
    report = Warmup.warmUp()
    assert report["sections"] == 0 and report["unavailable"]
    assert "numpy" in Warmup.describe(report)


_CACHE_FOLDER = """
import json, os, sys
from CurvedSectionsLib.compute import Backend
if len(sys.argv) > 1: Backend.setCacheDir(sys.argv[1])
kernels = Backend.kernels("FlatteningKernels")
import numba
kernels.finiteEnds(__import__("numpy").array([float("nan"), 1.0, 2.0]))
hits, misses = (sum(counts.values()) for counts in kernels.finiteEnds.stats[1:])
print(json.dumps({"cacheDir": Backend.cacheDir(), "numba": numba.config.CACHE_DIR,
                  "environment": os.environ.get("NUMBA_CACHE_DIR"), "hits": hits, "misses": misses}))
"""


@needsNumba
def test_the_cache_folder_is_per_user_unless_chosen_and_a_new_process_loads_from_it(tmp_path):
    userCache = tmp_path / "user-cache"
    first = runPython(_CACHE_FOLDER, XDG_CACHE_HOME=userCache)
    folder = str(userCache / "curved-sections" / "numba")
    if sys.platform.startswith("linux"):
        assert first["cacheDir"] == folder
    assert first["numba"] == first["environment"] == first["cacheDir"]
    assert first["misses"] == 1 and first["hits"] == 0  # compiled, written to the cache
    indexes = list(Path(first["cacheDir"]).rglob("FlatteningKernels.finiteEnds-*.nbi"))
    assert len(indexes) == 1
    second = runPython(_CACHE_FOLDER, XDG_CACHE_HOME=userCache)
    assert (second["hits"], second["misses"]) == (1, 0)  # loaded from the cache, not compiled

    chosen = runPython(_CACHE_FOLDER.replace("sys.argv[1]", repr(str(tmp_path / "slicer-cache"))).replace(
        "len(sys.argv) > 1", "True"), XDG_CACHE_HOME=userCache)
    assert chosen["cacheDir"] == str(tmp_path / "slicer-cache") and (chosen["hits"], chosen["misses"]) == (0, 1)
    users = runPython(_CACHE_FOLDER, NUMBA_CACHE_DIR=tmp_path / "users-choice", XDG_CACHE_HOME=userCache)
    assert users["cacheDir"] == users["numba"] == str(tmp_path / "users-choice")


def test_a_cache_folder_chosen_after_the_kernels_loaded_changes_nothing():
    before = Backend.cacheDir()
    assert Backend.setCacheDir(os.path.join(os.sep, "elsewhere")) is False
    assert Backend.cacheDir() == before


@needsNumba
def test_the_warm_up_compiles_every_kernel_module_and_a_new_process_loads_them_from_the_cache():
    """One volume type and mode here (the full warm-up takes a minute where nothing is cached): its sections touch
    every kernel module; a new process computing the same sections compiles nothing."""
    report = Warmup.warmUp(volumeTypes=("int16",), labelmapTypes=(), interpolations=("linear",))
    assert report["sections"] == 7 and report["unavailable"] is None
    assert report["cacheDir"] == Backend.cacheDir()
    for module in Backend.KERNEL_MODULES:
        assert sum(report["kernels"][module].values()) >= 1, module
    sampleGrid = Warmup.kernelDispatchers("SamplingKernels")["sampleGrid"]
    assert any(str(signature[0].dtype) == "int16" for signature in sampleGrid.signatures)
    again = runPython("import json\nfrom CurvedSectionsLib import Warmup\n"
                      "r = Warmup.warmUp(volumeTypes=('int16',), labelmapTypes=(), interpolations=('linear',))\n"
                      "print(json.dumps({k: r[k] for k in ('compiled', 'loaded', 'cacheDir')}))",
                      NUMBA_CACHE_DIR=Backend.cacheDir())
    assert again["compiled"] == 0 and again["loaded"] >= len(Backend.KERNEL_MODULES)
    assert again["cacheDir"] == Backend.cacheDir()


def test_the_warmup_command_says_so_and_succeeds_without_the_kernels():
    done = subprocess.run([sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "warmup"], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(MODULE_DIR),
                                                      "CURVED_SECTIONS_COMPILED": "0"})
    assert done.returncode == 0, done.stderr
    assert "not warmed up" in done.stdout and "CURVED_SECTIONS_COMPILED" in done.stdout
