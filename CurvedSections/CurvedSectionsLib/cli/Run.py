"""One section command run: reads the inputs, computes the section and writes its folder. Shared by the single
commands (Cli) and the batch (Batch), which both import it (and not each other)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import sys
import threading

from CurvedSectionsLib import Request
from CurvedSectionsLib.cli import CenterlineCommand, CrossSectionsCommand, Options
from CurvedSectionsLib.Errors import CurvedSectionsError

EXIT_BAD_INPUT = Options.EXIT_BAD_INPUT
EXIT_INTERNAL_ERROR = 1
EXIT_CASES_FAILED = 1  # batch: one or more cases failed; the others are done
EXIT_INTERRUPTED = 130  # Ctrl-C, as shells report SIGINT


def quietVtk() -> None:
    """MRML reports problems through VTK's logger; the CLI reports them itself, in one line."""
    from vtkmodules.vtkCommonCore import vtkLogger, vtkObject  # not `import vtk`: it loads every VTK module (0.9 s)

    vtkObject.GlobalWarningDisplayOff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)


# --- Signals: SIGINT, SIGTERM and SIGHUP stop a run as Ctrl-C does ------------------------------------------

class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal: SIGINT (Ctrl-C), SIGTERM or SIGHUP; handled as Ctrl-C is (the run cleans up),
    with exit code 128 + the signal's number."""

    def __init__(self, signalNumber: int):
        super().__init__(signal.Signals(signalNumber).name)
        self.exitCode = 128 + signalNumber


_received = []  # the stop signals received while stopSignalsInterrupt was in force


def stopSignalReceived() -> int | None:
    """The number of the stop signal received during the run, if any: an error that follows it is its consequence
    (an interrupt inside a library can leave it in a state where the next call fails)."""
    return _received[-1] if _received else None


_STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


_COMPILER_FOLDERS = (f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")
_IMPORT_MACHINERY = "<frozen importlib"
_RETRY_SECONDS = 0.05


def _unsafeToInterrupt(frame) -> bool:
    """The signal came where an exception must not be raised: while numba compiles or loads a kernel (its Python
    frames on the stack, or llvmlite's callbacks: the exception is lost in a ctypes callback or leaves numba's type
    registry broken), or inside an import (a C extension's initialisation interrupted half-way, VTK's for one, makes
    the process crash with a segmentation fault; the library imports some modules on first use)."""
    while frame is not None:
        fileName = frame.f_code.co_filename
        if fileName.startswith(_IMPORT_MACHINERY) or any(folder in fileName for folder in _COMPILER_FOLDERS):
            return hasattr(signal, "setitimer")
        frame = frame.f_back
    return False


def ignoreStopSignals() -> None:
    """Further SIGINT, SIGTERM and SIGHUP are ignored: the cleanup after the first runs to its end (no traceback)."""
    if threading.current_thread() is threading.main_thread():
        for signalNumber in _STOP_SIGNALS:
            signal.signal(signalNumber, signal.SIG_IGN)


@contextlib.contextmanager
def stopSignalsInterrupt():
    """Meanwhile, the first SIGINT, SIGTERM or SIGHUP raises Interrupted and the next ones are ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signalNumber, frame):
        ignoreStopSignals()
        _received.append(signalNumber)
        if _unsafeToInterrupt(frame):  # in the compiler or an import: raised a little later, once out of it
            signal.signal(signal.SIGALRM, retry)
            signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
            return
        raise Interrupted(signalNumber)

    def retry(alarmNumber, frame):
        handler(_received[-1], frame)

    saved = list(_STOP_SIGNALS) + ([signal.SIGALRM] if hasattr(signal, "SIGALRM") else [])
    previous = {signalNumber: signal.getsignal(signalNumber) for signalNumber in saved}
    for signalNumber in _STOP_SIGNALS:
        signal.signal(signalNumber, handler)
    _received.clear()
    try:
        yield
    finally:
        if hasattr(signal, "setitimer"):
            signal.setitimer(signal.ITIMER_REAL, 0)
        for signalNumber, previousHandler in previous.items():
            signal.signal(signalNumber, previousHandler)


def exitAtOnce(code: int) -> None:
    """Ends the process now, with code: after an interrupt, threads of the batch's process pool may wait at the
    interpreter's exit for workers that were ended (a join that hung over 60 s)."""
    if "multiprocessing" in sys.modules:
        # The finalizers that close the pool's queues and unlink their semaphores (priority 0 and above), not those
        # that join their feeder threads (below 0): the semaphores would be reported leaked, though not left behind.
        from multiprocessing import util

        with contextlib.suppress(Exception):
            util._run_finalizers(0)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


# --- A section run -------------------------------------------------------------------------------------------

class LibraryWarnings(logging.Handler):
    """Collects the warnings the library logs meanwhile (used as a context manager): they go into report.json."""

    LIBRARY_FOLDER = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages = []

    def emit(self, record):
        if os.path.abspath(record.pathname).startswith(self.LIBRARY_FOLDER + os.sep):
            message = record.getMessage()
            if message not in self.messages:
                self.messages.append(message)

    def __enter__(self):
        logging.getLogger().addHandler(self)
        return self

    def __exit__(self, *exception):
        logging.getLogger().removeHandler(self)


_NOT_COMPUTED_FROM = ("out", "overwrite")  # options that do not change what a section is


def _fileState(path: str) -> dict:
    """A file's size and modification time (a folder's: those of its files, a DICOM series)."""
    def state(filePath):
        status = os.stat(filePath)
        return [status.st_size, status.st_mtime_ns]
    if os.path.isdir(path):
        return {name: state(os.path.join(path, name)) for name in sorted(os.listdir(path))
                if os.path.isfile(os.path.join(path, name))}
    return {"": state(path)} if os.path.exists(path) else {}


def inputPaths(arguments) -> list[str]:
    """The files (and DICOM folders) a section command reads: its volume, curves and config file."""
    curves = getattr(arguments, "curve", None)
    curves = curves if isinstance(curves, list) else [curves]
    segmentations = [spec if os.path.exists(spec) else spec.rpartition(":")[0]  # FILE[:LABEL]
                     for spec in CenterlineCommand.segmentationSpecs(arguments)]
    lumenSegmentation = getattr(arguments, "segmentation", None)  # cross-sections: FILE[:LABEL]
    if isinstance(lumenSegmentation, str) and lumenSegmentation and not os.path.exists(lumenSegmentation):
        lumenSegmentation = CrossSectionsCommand.splitSegmentation(lumenSegmentation)[0]
    paths = [getattr(arguments, "volume", None), *curves, *segmentations, lumenSegmentation,
             getattr(arguments, "config", None)]
    return [path for path in paths if isinstance(path, str) and path]


def computedFrom(command: str, arguments) -> dict:
    """What a section is computed from, as report.json records it: its options (but where it is written) and its
    input files' sizes and modification times. A batch run with --resume recomputes a case where it differs."""
    options = {key: value for key, value in Options.optionValues(command, arguments).items()
               if key not in _NOT_COMPUTED_FROM}
    files = {os.path.abspath(path): _fileState(path) for path in inputPaths(arguments)}
    return json.loads(json.dumps({"command": command, "options": options, "files": files}))  # as read back


def runSection(command: str, arguments, writeFolder: str | None = None, loggedWarnings: list | None = None) -> dict:
    """Reads the inputs, computes a section of type command (Request.SECTION_TYPES) and writes its folder;
    returns the report.

    arguments are resolved (Options.resolveSectionArguments); the files go into writeFolder (default
    arguments.out). Nothing is written on stdout: the batch runs many of these. report["warnings"] holds the
    section's warnings and those the library logged meanwhile (these are also appended to loggedWarnings).
    """
    with LibraryWarnings() as logged:
        report = _runSection(command, arguments, writeFolder, logged)
    if loggedWarnings is not None:
        loggedWarnings += logged.messages
    return report


def _runSection(command: str, arguments, writeFolder, logged: LibraryWarnings) -> dict:
    from CurvedSectionsLib.files import Inputs
    from CurvedSectionsLib.Logic import SectionLogic
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene
    from CurvedSectionsLib.files.Outputs import SCENE_FILE, prepareOutputFolder, sectionFileNames, writeSectionFolder

    if command == CrossSectionsCommand.COMMAND:  # what it is computed from: before the files are read
        return CrossSectionsCommand.runCrossSections(arguments, writeFolder, computedFrom(command, arguments))
    Options.requireArguments(arguments)
    kind = Request.sectionType(command)
    writeFolder = writeFolder or arguments.out
    sources = inputPaths(arguments)
    withRotations = command == "ruled" and getattr(arguments, "rotations", None) is not None
    prepareOutputFolder(writeFolder, sectionFileNames(command, arguments.format, arguments.scene, withRotations),
                        overwrite=arguments.overwrite, inputs=sources)  # fail before the work
    parameters = Options.sectionParameters(command, arguments)
    sourceState = computedFrom(command, arguments)  # before the files are read: a change meanwhile is seen later
    scene = createScene()
    volumeNode = Inputs.readVolume(scene, arguments.volume, labelmap=arguments.labelmap,
                                   seriesUid=arguments.series_uid)
    curveNodes, curveNames, segmentations = CenterlineCommand.readSectionCurves(scene, command, arguments, volumeNode)
    Inputs.checkCurvesMeetVolume(volumeNode, curveNodes, curveNames)
    result = SectionLogic(scene).computeSection(command, volumeNode, curveNodes, parameters)
    inputs = ({"volume": arguments.volume, "curve": arguments.curve} if kind.singleCurve
              else {"volume": arguments.volume, "curves": list(arguments.curve or [])})
    if segmentations:
        inputs["curveFromSegmentation"] = segmentations
    seriesUid = volumeNode.GetAttribute(Inputs.DICOM_SERIES_ATTRIBUTE)
    if seriesUid:
        inputs["dicomSeriesInstanceUid"] = seriesUid
    warnings = list(getattr(result, "warnings", []))
    warnings += [message for message in logged.messages if not any(warning in message for warning in warnings)]
    extra = {"inputs": inputs, "options": Options.optionValues(command, arguments), "configFile": arguments.config,
             "warnings": warnings, "computedFrom": sourceState}
    extraWriters = {}
    if withRotations:  # rotations.nrrd, rotations-mapping.nrrd
        CrossSectionsCommand.addRotationSeries(scene, volumeNode, curveNodes[0], parameters, arguments.rotations, extra,
                                               extraWriters)
    if arguments.scene:
        from CurvedSectionsLib.files import SceneBundle

        SceneBundle.addParameterNode(scene, result, volumeNode, curveNodes)
        extraWriters[SCENE_FILE] = lambda path: SceneBundle.writeSceneBundle(scene, path)
    return writeSectionFolder(writeFolder, result, extra, overwrite=arguments.overwrite,
                              imageFormat=arguments.format, extraWriters=extraWriters, inputs=sources)
