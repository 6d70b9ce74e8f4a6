"""`curved-sections batch`: a manifest of cases, one broken; resume; an interrupted run; a Dask cluster."""

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import SimpleITK as sitk

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.cli.Batch import BatchProgress, STAGING_PREFIX, SUMMARY_FILE, readSummary
from CurvedSectionsLib.cli.Cli import EXIT_BAD_INPUT, EXIT_CASES_FAILED, main
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene
from CurvedSectionsLib.files.Outputs import sectionFileNames

RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])
AORTA_LENGTH_MM = 354.20  # the phantom aorta's curve at 2 mm voxels (test_InputFormats checks it too)
MANIFEST = """case,type,volume,curves,half-width,step,format,curve-coordinates
# one section a row; paths relative to this file
aorta-a,ruled,phantom.nii.gz,aorta.mrk.json,20,2,,
aorta-b,ruled,phantom.nii.gz,aorta.csv,12,2,nii.gz,LPS
broken,ruled,phantom.nii.gz,missing.mrk.json,20,2,,
tree,freeform,phantom.nii.gz,axial0.mrk.json;axial1.mrk.json;axial2.mrk.json,,2,,
aorta-c,ruled,phantom.nii.gz,aorta.mrk.json,25,2,,
"""
CASES = ("aorta-a", "aorta-b", "broken", "tree", "aorta-c")
GOOD_CASES = ("aorta-a", "aorta-b", "tree", "aorta-c")
TIMING_COLUMNS = ("sectionSeconds", "caseSeconds", "folder")


@pytest.fixture(scope="module")
def batch_inputs(tmp_path_factory, a_small_phantom):
    from test_FreeformSectionLogic import acrossLumenCurves

    folder = tmp_path_factory.mktemp("batch-inputs")
    FileIO.writeImage(str(folder / "phantom.nii.gz"), a_small_phantom.array_KJI, a_small_phantom.ijkToRas)
    scene = createScene()
    FileIO.writeCurve(str(folder / "aorta.mrk.json"), addCurve(scene, a_small_phantom.aortaControlPoints_RAS, "aorta"))
    (folder / "aorta.csv").write_text("\n".join(",".join(map(str, point)) for point in
                                                a_small_phantom.aortaControlPoints_RAS * RAS_TO_LPS))
    for index, curve in enumerate(acrossLumenCurves(scene, a_small_phantom, heights=(-100.0, -70.0, -40.0))):
        FileIO.writeCurve(str(folder / f"axial{index}.mrk.json"), curve)
    (folder / "manifest.csv").write_text(MANIFEST)
    return folder


def runBatch(batch_inputs, out, *extra):
    return main(["batch", "--manifest", batch_inputs / "manifest.csv", "--out", out, *extra])


def caseFiles(case):
    return sectionFileNames("freeform" if case == "tree" else "ruled", "nii.gz" if case == "aorta-b" else "nrrd")


@pytest.fixture(scope="module")
def a_finished_batch(batch_inputs, tmp_path_factory):
    """The manifest run with --jobs 2: (output folder, exit code, stdout, stderr, summary rows as written)."""
    out = tmp_path_factory.mktemp("batch") / "out"
    command = [sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "batch", "--manifest", str(batch_inputs / "manifest.csv"),
               "--out", str(out), "--jobs", "2"]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    return out, completed.returncode, completed.stdout, completed.stderr, readSummary(out)


def test_batch_of_five_with_one_broken_case_runs_the_other_four_and_names_the_broken_one(
        batch_inputs, a_finished_batch):
    out, exitCode, stdout, stderr, _ = a_finished_batch
    assert exitCode == EXIT_CASES_FAILED == 1, stderr
    summary = {row["case"]: row for row in readSummary(out)}
    assert list(summary) == list(CASES)  # manifest order
    assert [summary[case]["status"] for case in CASES] == ["ok", "ok", "failed", "ok", "ok"]
    assert summary["broken"]["error"] == f"curve file not found: {batch_inputs / 'missing.mrk.json'}"
    # The pre-check names it before the batch starts, and the last line counts the cases.
    lines = stderr.strip().splitlines()
    assert lines[0].startswith("curved-sections: case broken (manifest line 5): curve file not found")
    assert stdout.strip().splitlines()[-1].startswith("4 done, 0 skipped, 1 failed of 5 cases")
    assert "(failed: broken)" in stdout
    # stdout is not a terminal: one plain line a case, no bar.
    assert sum(line.startswith("[") and "/5] " in line for line in stdout.splitlines()) == 4 and "\r" not in stdout

    for case in GOOD_CASES:
        assert sorted(os.listdir(out / case)) == sorted(caseFiles(case)), case
    assert not os.path.exists(out / "broken")
    assert sorted(name for name in os.listdir(out) if not name.startswith(".")) == sorted(GOOD_CASES + (SUMMARY_FILE,))
    assert [name for name in os.listdir(out) if name.startswith(".")] == []
    # Each case got its own row's parameters; lengths and sizes are in the summary.
    for case, halfWidth in (("aorta-a", 20.0), ("aorta-b", 12.0), ("aorta-c", 25.0)):
        report = json.loads((out / case / "report.json").read_text())
        assert report["parameters"]["halfWidthMm"] == halfWidth and report["parameters"]["stepMm"] == 2.0
        assert float(summary[case]["curveLengthsMm"]) == pytest.approx(AORTA_LENGTH_MM, abs=0.01)
        assert [int(summary[case]["imageColumns"]), int(summary[case]["imageRows"])] == report["imageSize"]
        assert report["imageSize"][1] >= 2 * halfWidth / 2 + 1  # rows: the half-width each side, 2 mm apart
        assert float(summary[case]["caseSeconds"]) >= float(summary[case]["sectionSeconds"]) > 0
    tree = json.loads((out / "tree" / "report.json").read_text())
    assert tree["curveCount"] == 3
    assert summary["tree"]["curveLengthsMm"] == ";".join(f"{curve['lengthMm']:.2f}" for curve in tree["curves"])


def test_resume_skips_the_complete_cases_and_nothing_is_overwritten_without_the_flag(
        batch_inputs, a_finished_batch, capsys):
    out = a_finished_batch[0]
    stamps = {case: (out / case / "report.json").stat().st_mtime_ns for case in GOOD_CASES}
    assert runBatch(batch_inputs, out, "--resume") == EXIT_CASES_FAILED  # the broken case still fails
    assert [row["status"] for row in readSummary(out)] == ["skipped", "skipped", "failed", "skipped", "skipped"]
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("0 done, 4 skipped, 1 failed of 5 cases")
    assert float(readSummary(out)[0]["curveLengthsMm"]) == pytest.approx(AORTA_LENGTH_MM, abs=0.01)

    assert runBatch(batch_inputs, out, "--quiet") == EXIT_CASES_FAILED
    captured = capsys.readouterr()
    assert captured.out == ""
    assert all(row["status"] == "failed" for row in readSummary(out))
    assert "already holds outputs; use --resume to skip complete cases or --overwrite" in captured.err
    assert {case: (out / case / "report.json").stat().st_mtime_ns for case in GOOD_CASES} == stamps


def test_a_manifest_that_cannot_be_read_stops_the_batch_before_it_starts(batch_inputs, tmp_path, capsys):
    (tmp_path / "manifest.csv").write_text("case,volume,curves\na,phantom.nii.gz,aorta.mrk.json\n")
    assert main(["batch", "--manifest", tmp_path / "manifest.csv", "--out", tmp_path / "out"]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "has no column type" in error[0]
    (tmp_path / "manifest.csv").write_text("case,type,volume,curves,colour\na,ruled,v.nii,c.mrk.json,red\n")
    assert main(["batch", "--manifest", tmp_path / "manifest.csv", "--out", tmp_path / "out"]) == EXIT_BAD_INPUT
    assert "column colour is no option of ruled, freeform or cross-sections" in capsys.readouterr().err
    (tmp_path / "a-file").write_text("")
    assert runBatch(batch_inputs, tmp_path / "a-file" / "out") == EXIT_BAD_INPUT
    assert "cannot create output folder" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_plain_lines_otherwise_and_nothing_when_quiet():
    outcome = {"case": "a", "status": "ok", "imageColumns": 177, "imageRows": 21, "caseSeconds": 1.25}
    terminal, lines, quiet, errors = _Terminal(), io.StringIO(), io.StringIO(), io.StringIO()
    progresses = [BatchProgress(4, 1, 3, stream=stream, errorStream=errors, quiet=stream is quiet)
                  for stream in (terminal, lines, quiet)]
    for progress in progresses:
        progress.caseFinished(outcome)
        progress.caseFinished(dict(outcome, case="b", status="failed", error="volume file not found: v.nii"))
    bar = terminal.getvalue().split("\r")[-1]
    assert bar.startswith("[" + "#" * 21 + "." * 7 + "] 3/4 cases, 1 failed, 0:00 elapsed, about 0:00 left")
    assert lines.getvalue().splitlines()[0] == "[2/4] a: 177 x 21 pixels in 1.2 s (2/4 cases, 0:00 elapsed, about 0:00 left)"
    assert quiet.getvalue() == ""
    assert errors.getvalue().splitlines() == ["curved-sections: case b failed: volume file not found: v.nii"] * 3


def test_an_interrupted_batch_leaves_no_partial_outputs_under_final_names_and_resume_finishes_it(
        batch_inputs, tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "batch", "--manifest", str(batch_inputs / "manifest.csv"),
               "--out", str(out), "--jobs", "1"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:  # kill it (and its worker) as soon as the first case is in place
            if (out / SUMMARY_FILE).exists() and any(row["status"] == "ok" for row in readSummary(out)):
                break
            time.sleep(0.01)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    finals = [name for name in os.listdir(out) if not name.startswith(".")]
    assert SUMMARY_FILE in finals and len(readSummary(out)) == 5
    done = [name for name in finals if name != SUMMARY_FILE]
    assert 1 <= len(done) < 4
    for case in done:  # a case folder under its final name is complete
        assert sorted(os.listdir(out / case)) == sorted(caseFiles(case)), case
        json.loads((out / case / "report.json").read_text())
        flattened = "flattened.nii.gz" if case == "aorta-b" else "flattened.nrrd"
        assert sitk.ReadImage(str(out / case / flattened)).GetSize()[2] == 1
    assert all(name.startswith(STAGING_PREFIX) for name in os.listdir(out) if name.startswith("."))

    assert runBatch(batch_inputs, out, "--resume", "--jobs", "1", "--quiet") == EXIT_CASES_FAILED
    statuses = {row["case"]: row["status"] for row in readSummary(out)}
    assert {case for case, status in statuses.items() if status == "skipped"} == set(done)
    assert {case for case, status in statuses.items() if status == "ok"} == set(GOOD_CASES) - set(done)
    assert statuses["broken"] == "failed"
    assert [name for name in os.listdir(out) if name.startswith(".")] == []  # what the kill left is gone


def test_resume_computes_again_the_cross_sections_cases_whose_inputs_changed_and_skips_the_others(
        batch_inputs, a_small_phantom, tmp_path, capsys):
    """A cross-sections case records what it was computed from (its curve, its segmentation FILE:LABEL) as the
    section types do: --resume skips it while they are as they were and computes it again when one changed."""
    for name in ("same", "curve", "labels"):
        (tmp_path / f"{name}.mrk.json").write_text((batch_inputs / "aorta.mrk.json").read_text())
    segmentation = tmp_path / "lumen.nii.gz"
    lumen = (a_small_phantom.array_KJI > 150).astype(np.uint8) * 2
    FileIO.writeImage(str(segmentation), lumen, a_small_phantom.ijkToRas)
    manifest = tmp_path / "cases.csv"
    volume = batch_inputs / "phantom.nii.gz"
    manifest.write_text("case,type,volume,curves,size,step,spacing,lumen-threshold,segmentation\n"
                        f"same,cross-sections,{volume},same.mrk.json,30,2,20,150,\n"
                        f"curve,cross-sections,{volume},curve.mrk.json,30,2,20,150,\n"
                        f"labels,cross-sections,{volume},labels.mrk.json,30,2,20,,{segmentation}:2\n")
    out = tmp_path / "out"
    assert main(["batch", "--manifest", str(manifest), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    first = {case: json.loads((out / case / "report.json").read_text()) for case in ("same", "curve", "labels")}
    assert first["same"]["computedFrom"]["command"] == "cross-sections"
    assert sorted(first["labels"]["computedFrom"]["files"]) == sorted(
        str(path) for path in (volume, tmp_path / "labels.mrk.json", segmentation))
    assert first["curve"]["curveLengthMm"] == pytest.approx(AORTA_LENGTH_MM, abs=0.01)
    capsys.readouterr()

    assert main(["batch", "--manifest", str(manifest), "--out", str(out), "--jobs", "1", "--quiet", "--resume"]) == 0
    assert {row["case"]: row["status"] for row in readSummary(out)} == {
        "same": "skipped", "curve": "skipped", "labels": "skipped"}
    curve = json.loads((tmp_path / "curve.mrk.json").read_text())
    del curve["markups"][0]["controlPoints"][-1]  # a shorter curve
    (tmp_path / "curve.mrk.json").write_text(json.dumps(curve))
    FileIO.writeImage(str(segmentation), lumen, a_small_phantom.ijkToRas)  # written again: another time stamp
    stamp = segmentation.stat().st_mtime_ns + 10 ** 9
    os.utime(segmentation, ns=(stamp, stamp))
    capsys.readouterr()
    assert main(["batch", "--manifest", str(manifest), "--out", str(out), "--jobs", "1", "--quiet", "--resume"]) == 0
    errors = capsys.readouterr().err
    assert "case curve: changed since it was computed (curve.mrk.json); computing it again" in errors
    assert "case labels: changed since it was computed (lumen.nii.gz); computing it again" in errors
    assert "case same" not in errors
    assert {row["case"]: row["status"] for row in readSummary(out)} == {
        "same": "skipped", "curve": "ok", "labels": "ok"}
    assert json.loads((out / "same" / "report.json").read_text()) == first["same"]
    assert json.loads((out / "curve" / "report.json").read_text())["curveLengthMm"] < AORTA_LENGTH_MM - 10
    assert main(["batch", "--manifest", str(manifest), "--out", str(out), "--jobs", "1", "--quiet", "--resume"]) == 0
    assert {row["status"] for row in readSummary(out)} == {"skipped"}


def comparableReport(path):
    report = json.loads(path.read_text())
    for key in ("seconds", "softwareVersions", "options", "surfaceReused"):
        report.pop(key, None)
    return report


def test_the_same_batch_on_a_dask_cluster_gives_the_same_outputs_as_local_processes(
        batch_inputs, a_finished_batch, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    local = a_finished_batch[0]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        exitCode = runBatch(batch_inputs, tmp_path / "dask", "--dask-scheduler", cluster.scheduler_address)
    assert exitCode == EXIT_CASES_FAILED
    assert "curved-sections: case broken (manifest line 5): curve file not found" in capsys.readouterr().err
    onCluster, onLocal = readSummary(tmp_path / "dask"), [dict(row) for row in a_finished_batch[4]]
    for row in onCluster + onLocal:
        for column in TIMING_COLUMNS:
            row.pop(column)
    assert onCluster == onLocal
    for case in GOOD_CASES:
        assert sorted(os.listdir(tmp_path / "dask" / case)) == sorted(caseFiles(case))
        assert comparableReport(tmp_path / "dask" / case / "report.json") == \
            comparableReport(local / case / "report.json")
        for name in caseFiles(case):
            if name.startswith(("flattened", "mapping", "mask", "grid", "distortion")):
                np.testing.assert_array_equal(sitk.GetArrayFromImage(sitk.ReadImage(str(tmp_path / "dask" / case / name))),
                                              sitk.GetArrayFromImage(sitk.ReadImage(str(local / case / name))))
