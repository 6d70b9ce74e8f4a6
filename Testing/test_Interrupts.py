"""Runs stopped mid-way by a signal (issue 19): SIGINT or SIGTERM to the process alone, while a ruled, a free-form
or a batch run is computing. Each ends within seconds with exit code 128 + the signal's number, leaves no file
behind (a batch: its summary.csv only, saying which cases were interrupted) and no process running; a second
signal during the cleanup changes nothing (no traceback).

The commands run as separate processes on a small noise volume, with a slab of many samples so that a section
takes several seconds: the signal is sent once the output folder exists.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

LIBRARY = Path(__file__).resolve().parents[1] / "CurvedSections"
SLOW = ["--step", "0.1", "--slab-mode", "max", "--slab-thickness", "10", "--slab-samples", "40"]
END_SECONDS = 10  # from the signal to the process's end, on a busy machine (it takes about a second)
START_SECONDS = 120


@pytest.fixture(scope="module")
def slow_inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("slow")
    noise = np.random.default_rng(0).normal(size=(64, 64, 64)).astype(np.float32)
    sitk.WriteImage(sitk.GetImageFromArray(noise), str(folder / "noise.nrrd"))
    (folder / "lower.csv").write_text("x,y,z\n5,30,30\n20,34,32\n40,30,34\n58,28,30\n")
    (folder / "upper.csv").write_text("x,y,z\n5,30,40\n20,34,42\n40,30,44\n58,28,40\n")
    rows = "".join(f"case{index},ruled,noise.nrrd,lower.csv,25\n" for index in range(6))
    (folder / "manifest.csv").write_text("case,type,volume,curves,half-width,step,slab-mode,slab-thickness,"
                                         "slab-samples\n" + rows.replace(",25\n", ",25,0.1,max,10,40\n"))
    # Ten thousand quick cases: the pool holds thousands of pending futures when the signal comes (the batch
    # hung at its exit in 2 of 5 runs, waiting for the pool's threads).
    (folder / "many.csv").write_text("case,type,volume,curves,half-width,step\n" + "".join(
        f"case{index},ruled,noise.nrrd,lower.csv,5,1\n" for index in range(10000)))
    return folder


def command(kind, inputs, out):
    program = [sys.executable, "-m", "CurvedSectionsLib.cli.Cli"]
    if kind == "ruled":
        return program + ["ruled", "--volume", str(inputs / "noise.nrrd"), "--curve", str(inputs / "lower.csv"),
                          "--half-width", "25", "--out", str(out), *SLOW]
    if kind == "freeform":
        return program + ["freeform", "--volume", str(inputs / "noise.nrrd"), "--curve", str(inputs / "lower.csv"),
                          "--curve", str(inputs / "upper.csv"), "--out", str(out), *SLOW]
    manifest = "many.csv" if kind == "batch of 10,000" else "manifest.csv"
    return program + ["batch", "--manifest", str(inputs / manifest), "--out", str(out), "--jobs", "2"]


def children(pid):
    """The process ids of pid's children (Linux /proc)."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        found += [int(child) for child in (task / "children").read_text().split()]
    return found


def isRunning(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def startedComputing(kind, out):
    if kind.startswith("batch"):  # the workers are computing their first cases
        return (out / "summary.csv").exists() and any(name.startswith(".") for name in os.listdir(out))
    return out.exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("signalName", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("kind", ["ruled", "freeform", "batch", "batch of 10,000"])
def test_a_run_stopped_mid_way_by_a_signal_ends_at_once_and_leaves_nothing_behind(kind, signalName, slow_inputs,
                                                                                  tmp_path):
    out = tmp_path / "out"
    environment = dict(os.environ, PYTHONPATH=str(LIBRARY))
    process = subprocess.Popen(command(kind, slow_inputs, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=environment)
    try:
        deadline = time.monotonic() + START_SECONDS
        while not startedComputing(kind, out) and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert process.poll() is None, process.communicate()
        time.sleep(0.3)
        workers = children(process.pid)
        signalNumber = getattr(signal, signalName)
        process.send_signal(signalNumber)
        time.sleep(0.1)
        if process.poll() is None:
            process.send_signal(signalNumber)  # a second one, during the cleanup
        stdout, stderr = process.communicate(timeout=END_SECONDS)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 128 + signalNumber, stderr
    # multiprocessing's resource tracker may say it unlinked a semaphore of a worker killed mid-way (its own
    # process, after the batch has exited): not the command's output.
    lines = [line for line in stderr.splitlines() if "resource_tracker" not in line]
    assert "Traceback" not in stderr and not any("Warning" in line for line in lines), stderr
    assert [line for line in lines if line.startswith("curved-sections: ")][-1].startswith(
        "curved-sections: interrupted"), stderr
    deadline = time.monotonic() + END_SECONDS
    while any(isRunning(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(isRunning(pid) for pid in workers)
    if kind.startswith("batch"):
        assert [name for name in os.listdir(out) if not name.startswith("case")] == ["summary.csv"]
        for name in os.listdir(out):  # complete case folders only
            assert name == "summary.csv" or "report.json" in os.listdir(out / name)
        statuses = (out / "summary.csv").read_text()
        assert "interrupted" in statuses
    else:
        assert not out.exists(), sorted(os.listdir(out))


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="the interrupt is raised again from SIGALRM")
def test_a_signal_during_an_import_interrupts_once_the_import_has_ended(tmp_path, monkeypatch):
    """Raised inside an import, the interrupt would stop a module's initialisation half-way (VTK's C extensions then
    crash the process with a segmentation fault: the library imports some modules on first use): it comes once the
    import has ended, with the module whole."""
    from CurvedSectionsLib.cli import Run

    (tmp_path / "slowModuleForInterrupt.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "deadline = time.monotonic() + 0.3\n"
        "while time.monotonic() < deadline:\n"
        "    pass\n"
        "initialised = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    imported = None
    with pytest.raises(Run.Interrupted) as raised:
        with Run.stopSignalsInterrupt():
            import slowModuleForInterrupt as imported  # noqa: F401 (the signal comes during its import)
            time.sleep(2.0)  # the interrupt is raised here, a retry (50 ms) after the import ended
    assert raised.value.exitCode == 128 + signal.SIGINT
    assert imported is not None and imported.initialised
    assert sys.modules["slowModuleForInterrupt"].initialised
    del sys.modules["slowModuleForInterrupt"]
