"""`curved-sections batch`: one section per row of a CSV manifest, each case in its own folder.

The manifest has a header line and one case a row. Columns: ``case`` (the case id, also its folder name:
letters, digits, ``.``, ``_``, ``-``), ``type`` (ruled, freeform or cross-sections), ``volume`` (file or DICOM folder),
``curves`` (curve files separated by ``;``, in order), and optionally any option of the single commands
under its long name (``half-width``, ``step``, ``interpolation``, ``series-uid``, ``curve-coordinates``,
``format``, ``scene``, ...). Empty cells are not set; relative paths are relative to the manifest's folder.
Options come from the defaults, then the batch's --config file, then the row.

Each case runs the code of the single commands (Run.runSection) in a worker process into a hidden
staging folder in DIR, which is renamed to DIR/<case>/ once every file is written: a case folder is
there complete or not at all, whatever happens to the run. DIR/summary.csv (rewritten, atomically,
after every case) gives each case's status (ok, skipped, failed, pending, interrupted), curve lengths,
image size, timings, warnings and error message.

Cases run through a concurrent.futures executor: a ProcessPoolExecutor of --jobs processes, or, with
--dask-scheduler, the executor of a dask.distributed Client connected to that scheduler (the workers
need CurvedSections installed and the files under the same paths; run them with one thread each,
``dask worker ADDRESS --nthreads 1``). Both run the same function, runCase, on the same tasks.
A case that fails is recorded and the others go on; a worker process that dies is replaced and its case
tried once more. Exit code: 0 when no case failed, 1 (Run.EXIT_CASES_FAILED) when one or more did.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import dataclasses
import io
import json
import logging
import multiprocessing
import os
import re
import shutil
import signal
import sys
import time
import traceback
import uuid

from CurvedSectionsLib.cli import CaseFolders, CenterlineCommand, CrossSectionsCommand, Options, Run
from CurvedSectionsLib.Errors import CurvedSectionsError

SUMMARY_FILE = CaseFolders.SUMMARY_FILE
SUMMARY_COLUMNS = ("case", "type", "status", "error", "curveLengthsMm", "imageColumns", "imageRows",
                   "sectionSeconds", "caseSeconds", "warnings", "folder")
# cross-sections cases with lumen measures: the smallest and largest lumen area and where along the curve they are
LUMEN_SUMMARY_COLUMNS = ("minAreaMm2", "minAreaArcLengthMm", "maxAreaMm2", "maxAreaArcLengthMm")
SUMMARY_COLUMNS = SUMMARY_COLUMNS[:-2] + LUMEN_SUMMARY_COLUMNS + SUMMARY_COLUMNS[-2:]
REQUIRED_COLUMNS = ("case", "type", "volume", "curves")  # or, instead of curves, segmentation
# The segmentation column: for ruled and freeform cases the curves' centerlines (--curve-from-segmentation), for
# cross-sections cases the lumen's label map (its --segmentation).
SEGMENTATION_COLUMN = "segmentation"
STAGING_PREFIX = CaseFolders.STAGING_PREFIX  # hidden staging folders in DIR, renamed to DIR/<case> when complete
_COLUMN_ALIASES = {"case id": "case", "case-id": "case", "caseid": "case", "id": "case", "section": "type",
                   "section type": "type", "section-type": "type", "curve": "curves"}
_BATCH_OPTIONS = ("out", "overwrite", "config")  # set for the whole batch, not per case
_CASE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")  # a folder name in DIR: no separator, no leading dot
RESERVED_NAMES = (SUMMARY_FILE,)  # the batch's own files in DIR (compared without case: some file systems ignore it)
_MAX_ATTEMPTS = 2  # a case whose worker process died is tried once more


@dataclasses.dataclass
class BatchCase:
    caseId: str
    command: str  # ruled | freeform
    options: dict  # the row's option columns (volume and curves included), as read
    lineNumber: int
    arguments: dict | None = None  # the resolved options of the command (argparse dests)
    problem: str | None = None  # why the case cannot run, found before the batch starts


# --- The manifest ------------------------------------------------------------------------------

def _columnName(name) -> str:
    key = str(name or "").strip().lower()
    return _COLUMN_ALIASES.get(key, _COLUMN_ALIASES.get(key.replace("_", " "), key))


def readManifest(path: str) -> list[BatchCase]:
    """The cases of a manifest; refuses a manifest that cannot be read as a whole (columns, case ids)."""
    if not os.path.isfile(path):
        raise CurvedSectionsError(f"manifest not found: {path}" if not os.path.exists(path)
                                  else f"manifest {path} is a folder")
    try:
        with open(path, encoding="utf-8-sig", newline="") as file:
            rows = list(csv.reader(file))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise CurvedSectionsError(f"manifest {path} cannot be read as CSV: {error}") from None
    numbered = [(number, row) for number, row in enumerate(rows, start=1)
                if any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")]
    if not numbered:
        raise CurvedSectionsError(f"manifest {path} is empty; it needs a header line and one case a row")
    header = [_columnName(name) for name in numbered[0][1]]
    missing = [column for column in REQUIRED_COLUMNS if column not in header
               and not (column == "curves" and SEGMENTATION_COLUMN in header)]
    if missing:
        raise CurvedSectionsError(f"manifest {path} has no column {', '.join(missing)} (its columns: "
                                  f"{', '.join(numbered[0][1])}); needed: {', '.join(REQUIRED_COLUMNS)}")
    keys = [name if name in REQUIRED_COLUMNS else Options.optionKey(name) for name in header]  # half_width: half-width
    duplicated = sorted({name for name, key in zip(header, keys) if keys.count(key) > 1 and name})
    if duplicated:
        raise CurvedSectionsError(f"manifest {path} has the column {', '.join(duplicated)} twice")
    known = set().union(*(Options.optionActions(command) for command in Options.SECTION_COMMANDS))
    for name in header:
        if name in ("case", "type", "curves") or not name:
            continue
        if Options.optionKey(name) in _BATCH_OPTIONS:
            raise CurvedSectionsError(f"manifest {path}: column {name} is set for the whole batch, not per case")
        if Options.optionKey(name) not in known:
            raise CurvedSectionsError(f"manifest {path}: column {name} is no option of "
                                      f"{', '.join(Options.SECTION_COMMANDS[:-1])} or {Options.SECTION_COMMANDS[-1]}")
    cases, seen = [], {}
    for number, row in numbered[1:]:
        if len(row) > len(header) and any(cell.strip() for cell in row[len(header):]):
            raise CurvedSectionsError(f"manifest {path}, line {number}: {len(row)} fields, the header has {len(header)}")
        values = {name: (row[index].strip() if index < len(row) else "") for index, name in enumerate(header) if name}
        caseId = values.pop("case")
        if not _CASE_ID.match(caseId):
            raise CurvedSectionsError(f"manifest {path}, line {number}: case id {caseId!r} is not a folder name "
                                      "(letters, digits, . _ -, not starting with . _ -)")
        if caseId.lower() in RESERVED_NAMES:
            raise CurvedSectionsError(f"manifest {path}, line {number}: case id {caseId!r} is the name of a file the "
                                      f"batch writes into its output folder ({', '.join(RESERVED_NAMES)}); rename "
                                      "the case")
        if caseId.lower() in seen:
            raise CurvedSectionsError(f"manifest {path}, line {number}: case {caseId} is already on line "
                                      f"{seen[caseId.lower()]}")
        seen[caseId.lower()] = number
        command = values.pop("type").lower()
        if command != CrossSectionsCommand.COMMAND and SEGMENTATION_COLUMN in values:
            values["curve-from-segmentation"] = values.pop(SEGMENTATION_COLUMN)
        cases.append(BatchCase(caseId, command, values, number))
    if not cases:
        raise CurvedSectionsError(f"manifest {path} lists no case")
    return cases


def _missingInput(arguments: argparse.Namespace) -> str | None:
    """The first input file of a case that is not there, as the single commands would say it."""
    if not os.path.exists(arguments.volume):
        return f"volume file not found: {arguments.volume}"
    for path in [arguments.curve] if isinstance(arguments.curve, str) else arguments.curve or []:
        if not os.path.exists(path):
            return f"curve file not found: {path}"
        if os.path.isdir(path):
            return f"curve file {path} is a folder"
    if hasattr(arguments, "lumen_threshold"):
        return CrossSectionsCommand.missingInput(arguments)
    return CenterlineCommand.missingSegmentation(arguments)


def prepareCases(cases: list[BatchCase], manifestPath: str, layers=()) -> None:
    """Resolves each case's options (defaults, the layers, then the row) and checks that its files exist;
    what is wrong with a case goes into its problem, and the case will not run."""
    manifestFolder = os.path.dirname(os.path.abspath(manifestPath))
    for case in cases:
        if case.command not in Options.SECTION_COMMANDS:
            case.problem = (f"type must be one of {', '.join(Options.SECTION_COMMANDS)}, "
                            f"got {case.command or 'nothing'!r}")
            continue
        source = "manifest"
        try:
            arguments = Options.resolveSectionArguments(
                [case.command], list(layers) + [(source, case.options, manifestFolder, True)])
            if not arguments.volume:
                raise CurvedSectionsError("no volume given")
            if not CenterlineCommand.hasCurves(arguments):
                raise CurvedSectionsError("no curves (or segmentation) given")
        except CurvedSectionsError as error:
            case.problem = str(error)
            continue
        case.problem = _missingInput(arguments)
        values = vars(arguments)
        case.arguments = {dest: value for dest, value in values.items() if dest not in ("command", "debug", "verbose")}


def expectedFiles(case: BatchCase) -> tuple:
    from CurvedSectionsLib.files.Outputs import sectionFileNames

    if case.command == CrossSectionsCommand.COMMAND:
        return CrossSectionsCommand.fileNames(argparse.Namespace(**case.arguments))
    return sectionFileNames(case.command, case.arguments["format"], case.arguments["scene"],
                            case.arguments.get("rotations") is not None)


# --- One case, in a worker ------------------------------------------------------------------------

class _CollectedWarnings(logging.Handler):
    """The library's warnings during a case (not those of other code in the process, e.g. a Dask worker's)."""

    PACKAGE_FOLDER = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the library's, every layer

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages = []

    def emit(self, record):
        if os.path.abspath(record.pathname).startswith(self.PACKAGE_FOLDER + os.sep):
            self.messages.append(record.getMessage())


def _reportFields(report: dict) -> dict:
    lengths = ([curve["lengthMm"] for curve in report["curves"]] if "curves" in report
               else [report["curveLengthMm"]])
    columns, rows = report["imageSize"][:2]
    fields = {"curveLengthsMm": ";".join(f"{length:.2f}" for length in lengths), "imageColumns": columns,
              "imageRows": rows, "sectionSeconds": round(float(report["seconds"]), 3)}
    lumen = report.get("lumen") or {}
    fields.update({name: round(float(lumen[name]), 3) for name in LUMEN_SUMMARY_COLUMNS if name in lumen})
    return fields


def runCase(task: dict) -> dict:
    """Computes one case into DIR/<case>/ (through a staging folder); returns its summary row.

    task: {"case", "command", "arguments" (resolved options), "outDir", "overwrite", "debug"}. Never raises
    for a failing case: the row says status failed and why.
    """
    started = time.perf_counter()
    caseFolder = os.path.join(task["outDir"], task["case"])
    outcome = {"case": task["case"], "type": task["command"], "status": "failed", "error": "", "folder": caseFolder}
    collected = _CollectedWarnings()
    logging.getLogger().addHandler(collected)
    if not task.get("debug"):
        Run.quietVtk()
    stagingFolder = os.path.join(task["outDir"], f"{STAGING_PREFIX}{task['case']}-{uuid.uuid4().hex[:12]}")
    try:
        os.mkdir(stagingFolder)
        arguments = argparse.Namespace(**task["arguments"])
        arguments.out, arguments.overwrite = caseFolder, False
        report = Run.runSection(task["command"], arguments, writeFolder=stagingFolder)
        CaseFolders.moveInPlace(stagingFolder, caseFolder, task["overwrite"])
        outcome.update(status="ok", **_reportFields(report))
        collected.messages += [warning for warning in report.get("warnings", [])  # unless already logged
                               if not any(warning in message for message in collected.messages)]
    except CurvedSectionsError as error:
        outcome["error"] = str(error).replace(stagingFolder, caseFolder)
    except Exception as error:  # recorded like any failure: one case never stops the batch
        outcome["error"] = f"internal error: {type(error).__name__}: {error}".replace(stagingFolder, caseFolder)
        if task.get("debug"):
            outcome["traceback"] = traceback.format_exc()
    finally:
        logging.getLogger().removeHandler(collected)
        shutil.rmtree(stagingFolder, ignore_errors=True)
    outcome["warnings"] = "; ".join(collected.messages)
    outcome["caseSeconds"] = round(time.perf_counter() - started, 3)
    return outcome


def _prepareWorker() -> None:
    """Imports what every case needs once a worker process starts, so that case timings are the cases'."""
    from CurvedSectionsLib.files import Inputs, Outputs, SceneBundle  # noqa: F401
    from CurvedSectionsLib import Logic

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the batch's to handle: it ends the workers


# --- Progress ------------------------------------------------------------------------------------

def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


class BatchProgress:
    """Cases done, elapsed time and an estimate of the time left: a bar on a terminal, a line a case
    otherwise, nothing when quiet. Failures are written on stderr in every mode."""

    BAR_WIDTH = 28

    def __init__(self, total: int, alreadyDone: int, toRun: int, quiet: bool = False, stream=None,
                 errorStream=None):
        self.stream = stream or sys.stdout
        self.errorStream = errorStream or sys.stderr
        self.mode = "quiet" if quiet else "bar" if _isTerminal(self.stream) else "lines"
        self.total, self.done, self.toRun, self.ran, self.failed = total, alreadyDone, toRun, 0, 0
        self.started = time.monotonic()
        self._drawn = False
        self._draw()

    def _status(self) -> str:
        elapsed = time.monotonic() - self.started
        left = ""
        if self.ran and self.ran < self.toRun:
            left = f", about {_duration(elapsed / self.ran * (self.toRun - self.ran))} left"
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.done}/{self.total} cases{failed}, {_duration(elapsed)} elapsed{left}"

    def _draw(self) -> None:
        if self.mode != "bar":
            return
        filled = int(self.BAR_WIDTH * self.done / max(self.total, 1))
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.BAR_WIDTH - filled)}] {self._status()}\x1b[K")
        self.stream.flush()
        self._drawn = True

    def _clear(self) -> None:
        if self.mode == "bar" and self._drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def tick(self) -> None:
        """Redraws the bar (the elapsed time goes on while cases run)."""
        self._draw()

    def error(self, line: str) -> None:
        self._clear()
        self.errorStream.write(line + "\n")
        self.errorStream.flush()
        self._draw()

    def caseFinished(self, outcome: dict, ran: bool = True) -> None:
        self.done += 1
        self.ran += ran
        self.failed += outcome["status"] == "failed"
        if outcome["status"] == "failed" and ran:
            self.error(f"curved-sections: case {outcome['case']} failed: {outcome['error']}")
        if self.mode == "lines":
            details = (f"{outcome['imageColumns']} x {outcome['imageRows']} pixels" if outcome["status"] == "ok"
                       else outcome["status"])
            self.stream.write(f"[{self.done}/{self.total}] {outcome['case']}: {details} in "
                              f"{float(outcome.get('caseSeconds') or 0):.1f} s ({self._status()})\n")
            self.stream.flush()
        self._draw()

    def close(self, line: str) -> None:
        self._clear()
        if self.mode != "quiet":
            self.stream.write(line + "\n")
            self.stream.flush()


def _isTerminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


# --- The batch -------------------------------------------------------------------------------------

def writeSummary(outDir: str, cases: list[BatchCase], outcomes: dict) -> str:
    """DIR/summary.csv, one row a case in manifest order; written to a temporary name and moved in place."""
    path = os.path.join(outDir, SUMMARY_FILE)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, SUMMARY_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for case in cases:
        writer.writerow(outcomes.get(case.caseId) or {"case": case.caseId, "type": case.command, "status": "pending",
                                                       "folder": os.path.join(outDir, case.caseId)})
    temporaryPath = os.path.join(outDir, f".{SUMMARY_FILE}.{uuid.uuid4().hex[:12]}")
    with open(temporaryPath, "w", encoding="utf-8", newline="") as file:
        file.write(buffer.getvalue())
    os.replace(temporaryPath, path)
    return path


def readSummary(outDir: str) -> list[dict]:
    with open(os.path.join(outDir, SUMMARY_FILE), encoding="utf-8", newline="") as file:
        return list(csv.DictReader(file))


def _prepareBatchFolder(outDir: str) -> None:
    try:
        os.makedirs(outDir, exist_ok=True)
    except OSError as error:
        raise CurvedSectionsError(f"cannot create output folder {outDir}: {error.strerror}") from None
    if not os.access(outDir, os.W_OK | os.X_OK):
        raise CurvedSectionsError(f"output folder {outDir} is not writable")
    probe = os.path.join(outDir, f".curved-sections-probe-{uuid.uuid4().hex[:12]}")
    try:
        os.mkdir(probe)
        os.rmdir(probe)
    except OSError as error:
        raise CurvedSectionsError(f"output folder {outDir} is not writable: {error.strerror}") from None
    CaseFolders.removeStagingFolders(outDir)  # what a killed run left


def _skippedOutcome(case: BatchCase, caseFolder: str) -> dict:
    outcome = {"case": case.caseId, "type": case.command, "status": "skipped", "error": "", "folder": caseFolder}
    try:
        with open(os.path.join(caseFolder, "report.json"), encoding="utf-8") as file:
            report = json.load(file)
        outcome.update(_reportFields(report))
        outcome["warnings"] = "; ".join(report.get("warnings", []))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return outcome


class _Executors:
    """concurrent.futures executors for the cases: local processes, or a Dask cluster's."""

    def __init__(self, jobs: int, daskScheduler: str | None):
        self.jobs, self.daskScheduler, self.client = jobs, daskScheduler, None
        if daskScheduler:
            try:
                from distributed import Client
            except ImportError:
                raise CurvedSectionsError("--dask-scheduler needs dask.distributed: pip install "
                                          "'dask[distributed]'") from None
            try:
                self.client = Client(daskScheduler, timeout=30)
            except (OSError, TimeoutError, ValueError) as error:
                raise CurvedSectionsError(f"cannot connect to the Dask scheduler {daskScheduler}: {error}") from None

    def new(self) -> concurrent.futures.Executor:
        if self.client is not None:
            return self.client.get_executor(pure=False)
        # Fresh interpreters: no state (threads, VTK objects, open scenes) is inherited from this process.
        return concurrent.futures.ProcessPoolExecutor(max_workers=self.jobs, initializer=_prepareWorker,
                                                      mp_context=multiprocessing.get_context("spawn"))

    def close(self) -> None:
        if self.client is not None:
            self.client.close()


def _completed(futures, tick, intervalSeconds: float = 1.0):
    """Yields the futures as they complete, calling tick() about every intervalSeconds meanwhile."""
    waiting = set(futures)
    while waiting:
        done, waiting = concurrent.futures.wait(waiting, timeout=intervalSeconds,
                                                return_when=concurrent.futures.FIRST_COMPLETED)
        yield from done
        tick()


_WORKER_END_SECONDS = 1.0  # how long terminated workers are given to end before they are killed


def _stopWorkers(executor) -> None:
    """Ends an executor's work now: a Dask executor cancels its tasks; the processes of a process pool are
    terminated, and killed where they have not ended within _WORKER_END_SECONDS (a case cut short leaves its
    hidden staging folder, which runBatch removes)."""
    if isinstance(executor, concurrent.futures.ProcessPoolExecutor):
        processes = list((getattr(executor, "_processes", None) or {}).values())
        for process in processes:
            if process.is_alive():
                process.terminate()
        deadline = time.monotonic() + _WORKER_END_SECONDS
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join(_WORKER_END_SECONDS)
        executor.shutdown(wait=False)
    else:
        executor.shutdown(wait=False)


def _runCases(tasks: list[dict], executors: _Executors, record, tick=lambda: None) -> None:
    """Runs the tasks, calling record(outcome) as each finishes; retries a case whose worker died."""
    attempts = {task["case"]: 0 for task in tasks}
    pending = list(tasks)
    while pending:
        executor = executors.new()
        futures = {}
        try:
            futures = {executor.submit(runCase, task): task for task in pending}
            pending = []
            for future in _completed(futures, tick):
                task = futures[future]
                try:
                    outcome = future.result()
                except Exception as error:  # the worker itself failed, not the case's computation
                    attempts[task["case"]] += 1
                    if attempts[task["case"]] < _MAX_ATTEMPTS:
                        logging.warning("case %s: worker failed (%s: %s); trying again", task["case"],
                                        type(error).__name__, error)
                        pending.append(task)
                        continue
                    outcome = {"case": task["case"], "type": task["command"], "status": "failed",
                               "error": f"worker failed: {type(error).__name__}: {error}",
                               "folder": os.path.join(task["outDir"], task["case"])}
                record(outcome)
        except BaseException:  # Ctrl-C: cancel what has not started and end what runs
            Run.ignoreStopSignals()  # a second Ctrl-C changes nothing: the cleanup takes a second or two
            _stopWorkers(executor)  # the pool then fails the futures left (cancelled first, it would raise on them)
            raise
        executor.shutdown(wait=True)


def _planCases(cases: list[BatchCase], outDir: str, arguments, foldersHoldingInputs: dict) -> tuple[dict, list]:
    """(outcomes of the cases that will not run: skipped or failed, tasks of those that will), said on stderr."""
    outcomes, tasks = {}, []
    for case in cases:
        caseFolder = os.path.join(outDir, case.caseId)
        if case.problem is None:
            case.problem = CaseFolders.caseFolderProblem(caseFolder, foldersHoldingInputs)
        if case.problem is None and os.path.exists(caseFolder):
            replace = arguments.overwrite
            if arguments.resume and CaseFolders.caseIsComplete(caseFolder, expectedFiles(case)):
                changes = CaseFolders.changesSinceComputed(case, caseFolder)
                if not changes:
                    outcomes[case.caseId] = _skippedOutcome(case, caseFolder)
                    continue
                sys.stderr.write(f"curved-sections: case {case.caseId}: changed since it was computed "
                                 f"({', '.join(changes)}); computing it again\n")
                replace = True
            if not replace:
                case.problem = (f"{caseFolder} holds incomplete or other outputs; use --overwrite to replace them"
                                if arguments.resume else
                                f"{caseFolder} already holds outputs; use --resume to skip complete cases or "
                                "--overwrite to replace them")
        if case.problem is not None:
            outcomes[case.caseId] = {"case": case.caseId, "type": case.command, "status": "failed",
                                     "error": case.problem, "folder": caseFolder}
            sys.stderr.write(f"curved-sections: case {case.caseId} (manifest line {case.lineNumber}): "
                             f"{case.problem}\n")
            continue
        tasks.append({"case": case.caseId, "command": case.command, "arguments": case.arguments, "outDir": outDir,
                      "overwrite": arguments.overwrite or os.path.exists(caseFolder), "debug": arguments.debug})
    return outcomes, tasks


def runBatch(arguments) -> int:
    """Runs the batch the command line describes; returns the exit code (0, or EXIT_CASES_FAILED)."""
    manifestPath = os.path.abspath(arguments.manifest)
    outDir = os.path.abspath(arguments.out)
    jobs = arguments.jobs if arguments.jobs is not None else (os.cpu_count() or 1)
    if jobs < 1:
        raise CurvedSectionsError(f"--jobs must be at least 1, got {jobs}")
    cases = readManifest(manifestPath)
    if not arguments.quiet:
        sys.stdout.write(f"{len(cases)} cases in {manifestPath}; checking their inputs\n")
        sys.stdout.flush()
    layers = [Options.configLayer(arguments.config, strict=False)] if arguments.config else []
    prepareCases(cases, arguments.manifest, layers)
    inputPaths = [manifestPath] + ([arguments.config] if arguments.config else [])
    inputPaths += [path for case in cases for path in CaseFolders.caseInputs(case)]
    CaseFolders.refuseInputsAmongOutputs(outDir, inputPaths)
    _prepareBatchFolder(outDir)

    outcomes, tasks = _planCases(cases, outDir, arguments, CaseFolders.foldersHoldingInputs(inputPaths))
    cannotRun = sum(outcome["status"] == "failed" for outcome in outcomes.values())
    if cannotRun:
        sys.stderr.write(f"curved-sections: {cannotRun} of {len(cases)} cases cannot run (see above); "
                         f"running the other {len(tasks)}\n")
    writeSummary(outDir, cases, outcomes)

    progress = BatchProgress(len(cases), len(outcomes), len(tasks), quiet=arguments.quiet)
    started = time.monotonic()

    def record(outcome: dict) -> None:
        outcomes[outcome["case"]] = outcome
        if outcome.get("traceback"):
            progress.error(outcome["traceback"].rstrip())
        writeSummary(outDir, cases, outcomes)
        progress.caseFinished(outcome)

    if tasks:
        executors = _Executors(min(jobs, len(tasks)), arguments.dask_scheduler)
        try:
            _runCases(tasks, executors, record, progress.tick)
        except KeyboardInterrupt:
            Run.ignoreStopSignals()
            CaseFolders.removeStagingFolders(outDir)  # the workers have ended
            for task in tasks:
                outcomes.setdefault(task["case"], {"case": task["case"], "type": task["command"],
                                                   "status": "interrupted", "folder": os.path.join(outDir, task["case"])})
            writeSummary(outDir, cases, outcomes)
            progress.close("interrupted")
            raise
        finally:
            executors.close()
    counts = {status: sum(outcome["status"] == status for outcome in outcomes.values())
              for status in ("ok", "skipped", "failed")}
    failedCases = [case.caseId for case in cases if outcomes[case.caseId]["status"] == "failed"]
    progress.close(f"{counts['ok']} done, {counts['skipped']} skipped, {counts['failed']} failed of {len(cases)} cases "
                   f"in {_duration(time.monotonic() - started)}"
                   + (f" (failed: {', '.join(failedCases)})" if failedCases else "")
                   + f"; summary: {os.path.join(outDir, SUMMARY_FILE)}")
    return Run.EXIT_CASES_FAILED if failedCases else 0
