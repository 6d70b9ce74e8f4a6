"""The command line `curved-sections`: the contract that scripts and pipelines use.

  curved-sections ruled --volume FILE --curve FILE [--rotation DEG] [--half-width MM] [--step MM]
                        [--interpolation nearest|linear|cubic] [--slab-mode max|min|mean --slab-thickness MM]
                        [--labelmap] [--overwrite] --out DIR
  curved-sections freeform --volume FILE --curve FILE --curve FILE [...] [--step MM]
                           [--interpolation nearest|linear|cubic] [--no-orient] [--reference U0]
                           [--plane-normal X,Y,Z] [--band MM] [--labelmap] [--overwrite] --out DIR
  curved-sections batch --manifest FILE.csv --out DIR [--jobs N] [--resume] [--overwrite] [--quiet]
                        [--config FILE] [--dask-scheduler ADDRESS]
  curved-sections demo --out DIR [--spacing MM] [--overwrite]
  curved-sections web [--volume FILE] [--port N] [--host 127.0.0.1]   (needs the extra: pip install .[web])

ruled and freeform also take [--config FILE] [--series-uid UID] [--curve-coordinates LPS|RAS]
[--format nrrd|nii.gz] [--scene]. Options come from the defaults, then the JSON --config file (keys: the
long option names, e.g. "half-width"; relative paths are relative to the file), then the command line.

Bad input gives one line on stderr and exit code 2; an unexpected failure gives one line and exit
code 1 (with the traceback only under --debug). batch exits with 0 when every case succeeded (or was
skipped as complete), 1 when one or more failed (summary.csv says which and why), 2 when it could not
start (bad manifest, output folder not writable).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import sys
import threading

from CurvedSectionsLib.Errors import CurvedSectionsError

EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 1
EXIT_CASES_FAILED = 1  # batch: one or more cases failed; the others are done
EXIT_INTERRUPTED = 130  # Ctrl-C, as shells report SIGINT

SECTION_COMMANDS = ("ruled", "freeform")
IMAGE_FORMATS = ("nrrd", "nii.gz")  # as Outputs.IMAGE_FORMATS (not imported here: --help stays fast)
_PATH_OPTIONS = ("volume", "curve", "out")
_OPTION_ALIASES = {"curves": "curve"}
_TRUE_WORDS = ("true", "yes", "1", "on")
_FALSE_WORDS = ("false", "no", "0", "off")


class _ArgumentParser(argparse.ArgumentParser):
    """Usage mistakes in one line on stderr and exit code 2, like every other bad input."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _addCommonArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE",
                        help="JSON file of options (keys: the long option names, e.g. \"half-width\"); "
                             "options given on the command line override it")
    parser.add_argument("--volume", metavar="FILE|FOLDER",
                        help="volume file (NRRD, NIfTI, MHA, ..., also gzip-compressed) or a DICOM series folder "
                             "(required)")
    parser.add_argument("--series-uid", metavar="UID",
                        help="Series Instance UID of the DICOM series to read from the --volume folder "
                             "(default: the series with the most files)")
    parser.add_argument("--curve-coordinates", choices=("LPS", "RAS"),
                        help="coordinate system of CSV curve files (default LPS); files that state their own "
                             "(.mrk.json, .fcsv) must agree with it")
    parser.add_argument("--format", choices=IMAGE_FORMATS, default="nrrd",
                        help="file format of the image outputs (default nrrd)")
    parser.add_argument("--scene", action="store_true",
                        help="also write scene.mrb: a Slicer scene bundle with the inputs, outputs and parameters")
    parser.add_argument("--step", type=float, default=1.0, metavar="MM",
                        help="pixel (or mesh) spacing on the surface, mm (default 1)")
    parser.add_argument("--interpolation", choices=("nearest", "linear", "cubic"), default="linear")
    parser.add_argument("--labelmap", action="store_true", help="treat the volume as a label map (nearest)")
    parser.add_argument("--slab-mode", choices=("none", "max", "min", "mean"), default="none",
                        help="thick slab along the surface normal: maximum (MIP), minimum (MinIP) or mean")
    parser.add_argument("--slab-thickness", type=float, default=0.0, metavar="MM",
                        help="slab thickness, centred on the surface, mm (default 0: no slab)")
    parser.add_argument("--slab-samples", type=int, default=9, metavar="N",
                        help="samples across the slab (default 9)")
    parser.add_argument("--out", metavar="DIR", help="output folder (required)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")


def _addRuledArguments(parser: argparse.ArgumentParser) -> None:
    _addCommonArguments(parser)
    parser.add_argument("--curve", metavar="FILE",
                        help="the curve (required): Slicer markups (.mrk.json), fiducial CSV (.fcsv) or x,y,z CSV")
    parser.add_argument("--rotation", type=float, default=0.0, metavar="DEG",
                        help="rotation of the ruling from the PCA default, degrees (default 0)")
    parser.add_argument("--half-width", type=float, default=40.0, metavar="MM",
                        help="extent along the ruling on each side of the curve, mm (default 40)")


def _addFreeformArguments(parser: argparse.ArgumentParser) -> None:
    _addCommonArguments(parser)
    parser.add_argument("--curve", action="append", metavar="FILE",
                        help="a boundary curve (.mrk.json, .fcsv or .csv); give two or more, in order")
    parser.add_argument("--no-orient", action="store_true",
                        help="keep each curve's direction (by default curves drawn the other way are reversed)")
    parser.add_argument("--reference", type=float, default=0.5, metavar="U0",
                        help="position u0 in [0, 1] of the reference curve along the boundary curves (default 0.5)")
    parser.add_argument("--plane-normal", metavar="X,Y,Z",
                        help="normal of the planes along which distances are kept, LPS like the files "
                             "(default: the main axis of the reference curve)")
    parser.add_argument("--band", type=float, default=10.0, metavar="MM",
                        help="half-width of the band around the reference curve in the distortion summary")


def buildParser() -> argparse.ArgumentParser:
    parser = _ArgumentParser(prog="curved-sections", description="Curved cross-sections of volume images, flattened.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug messages")
    parser.add_argument("--verbose", action="store_true", help="show progress messages")
    commands = parser.add_subparsers(dest="command", required=True)
    parser.commandParsers = {
        "ruled": commands.add_parser("ruled", help="ruled surface along one curve (paper section 3)"),
        "freeform": commands.add_parser("freeform",
                                        help="Coons surface through several boundary curves (paper section 4)"),
        "batch": commands.add_parser("batch", help="one section per row of a CSV manifest, cases in parallel"),
        "demo": commands.add_parser("demo", help="build the synthetic phantom and compute example sections"),
        "web": commands.add_parser("web", help="serve the interactive sections in the browser (extra: web)"),
    }
    _addRuledArguments(parser.commandParsers["ruled"])
    _addFreeformArguments(parser.commandParsers["freeform"])
    _addBatchArguments(parser.commandParsers["batch"])
    demo = parser.commandParsers["demo"]
    demo.add_argument("--out", required=True, metavar="DIR", help="output folder")
    demo.add_argument("--spacing", type=float, default=1.0, metavar="MM", help="phantom voxel size (default 1)")
    demo.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")
    web = parser.commandParsers["web"]
    web.add_argument("--volume", metavar="FILE", help="volume file (default: the phantom on 2 mm voxels)")
    web.add_argument("--port", type=int, default=8080, metavar="N", help="port to listen on (default 8080; 0: any)")
    web.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    return parser


def _addBatchArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--manifest", required=True, metavar="FILE.csv",
                        help="one case a row: columns case, type (ruled|freeform), volume, curves (separated by ;) "
                             "and optional option columns named like the long options (e.g. half-width)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder: DIR/<case>/ and DIR/summary.csv")
    parser.add_argument("--config", metavar="FILE", help="JSON file of options for every case; manifest columns "
                                                         "override it")
    parser.add_argument("--jobs", type=int, metavar="N", help="cases run in parallel processes (default: the number "
                                                              "of cores)")
    parser.add_argument("--resume", action="store_true", help="skip cases whose outputs are complete")
    parser.add_argument("--overwrite", action="store_true", help="replace existing case outputs")
    parser.add_argument("--quiet", action="store_true", help="no progress on stdout")
    parser.add_argument("--dask-scheduler", metavar="ADDRESS",
                        help="run the cases on an existing Dask distributed cluster (e.g. tcp://host:8786) "
                             "instead of local processes")


# --- Options from the command line, a config file or a manifest row ------------------------------

_optionActionsCache = {}  # by command: building the parser takes 15 ms, and a batch asks for each of its rows


def _optionActions(command: str) -> dict:
    """{long option name without dashes: argparse action} of a command (the same dict each time: not changed)."""
    if command not in _optionActionsCache:
        commandParser = buildParser().commandParsers[command]
        _optionActionsCache[command] = {action.option_strings[-1][2:]: action for action in commandParser._actions
                                        if action.option_strings and action.dest != "help"}
    return _optionActionsCache[command]


def optionKey(key) -> str:
    """The option name a config key or manifest column stands for: "half_width", "--half-width" -> "half-width"."""
    key = str(key).strip().lstrip("-").replace("_", "-").lower()
    return _OPTION_ALIASES.get(key, key)


def _convertOption(action, key: str, value, source: str):
    where = f"{source}: {key}"
    if isinstance(action, argparse._StoreTrueAction):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE_WORDS + _FALSE_WORDS:
            return value.strip().lower() in _TRUE_WORDS
        raise CurvedSectionsError(f"{where} must be true or false, got {json.dumps(value)}")
    if key == "curve":
        items = value if isinstance(value, list) else value.split(";") if isinstance(value, str) else None
        if items is None or not all(isinstance(item, str) for item in items):
            raise CurvedSectionsError(f"{where} must be a file name or a list of them, got {json.dumps(value)}")
        items = [item.strip() for item in items if item.strip()]
        if isinstance(action, argparse._AppendAction):
            return items
        if len(items) != 1:
            raise CurvedSectionsError(f"{where}: this command takes one curve, got {len(items)}")
        return items[0]
    if key == "plane-normal" and isinstance(value, list):
        value = ",".join(str(item) for item in value)
    if isinstance(value, (bool, list, dict)):
        raise CurvedSectionsError(f"{where} must be a single value, got {json.dumps(value)}")
    if isinstance(value, str):
        value = value.strip()
    if action.type is int and isinstance(value, float) and not value.is_integer():
        raise CurvedSectionsError(f"{where} must be an integer, got {value}")
    if action.type is not None:
        try:
            value = action.type(value)
        except (TypeError, ValueError):
            kind = "an integer" if action.type is int else "a number"
            raise CurvedSectionsError(f"{where} must be {kind}, got {json.dumps(value)}") from None
    else:
        value = str(value)
    if action.choices is not None and value not in action.choices:
        raise CurvedSectionsError(f"{where} must be one of {', '.join(action.choices)}, got {json.dumps(value)}")
    return value


def optionsFromMapping(command: str, mapping: dict, source: str, baseFolder: str | None = None,
                       strict: bool = True) -> dict:
    """{argparse dest: value} of a config file's or manifest row's options for command, checked and converted.

    Empty values (empty CSV cells, JSON null) are not set. Relative paths are taken relative to baseFolder.
    With strict False, options of the other section command are ignored (a config shared by a batch).
    """
    actions = _optionActions(command)
    values = {}
    for rawKey, value in mapping.items():
        key = optionKey(rawKey)
        if key == "config":
            raise CurvedSectionsError(f"{source}: config cannot be set there")
        empty = value is None or (isinstance(value, str) and not value.strip())
        action = actions.get(key)
        if action is None:
            others = [other for other in SECTION_COMMANDS if other != command and key in _optionActions(other)]
            if not others:
                raise CurvedSectionsError(f"{source}: unknown option {rawKey!r}")
            if empty or not strict:
                continue
            raise CurvedSectionsError(f"{source}: {key} is an option of {others[0]}, not of {command}")
        if empty:
            continue
        value = _convertOption(action, key, value, source)
        if key in _PATH_OPTIONS and baseFolder:
            value = ([os.path.join(baseFolder, item) for item in value] if isinstance(value, list)
                     else os.path.join(baseFolder, value))
        values[action.dest] = value
    return values


def readConfigFile(path: str) -> dict:
    """The options of a JSON config file: an object {option name: value}."""
    if not os.path.isfile(path):
        raise CurvedSectionsError(f"config file not found: {path}" if not os.path.exists(path)
                                  else f"config file {path} is a folder")
    try:
        with open(path, encoding="utf-8-sig") as file:  # a byte-order mark is allowed, as in CSV files
            content = json.load(file)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CurvedSectionsError(f"config file {path} is not a JSON file: {error}") from None
    if not isinstance(content, dict):
        raise CurvedSectionsError(f"config file {path} must hold a JSON object of options, not a {type(content).__name__}")
    return content


def configLayer(path: str, strict: bool = True) -> tuple:
    """(source, options, base folder, strict): a config file as a layer for resolveSectionArguments."""
    return (f"config file {path}", readConfigFile(path), os.path.dirname(os.path.abspath(path)), strict)


def _givenDests(argv: list) -> set:
    """The argparse dests given on the command line argv (not their defaults)."""
    parser = buildParser()
    for commandParser in [parser, *parser.commandParsers.values()]:
        for action in commandParser._actions:
            if action.option_strings:
                action.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv))) - {"command"}


def resolveSectionArguments(argv: list, layers=()) -> argparse.Namespace:
    """The arguments of a ruled or freeform command line argv (command first, global options before it):
    defaults, then the given layers (see configLayer) in order, then argv's --config file, then argv itself."""
    arguments = buildParser().parse_args(argv)
    if arguments.command not in SECTION_COMMANDS:
        raise CurvedSectionsError(f"{arguments.command} is not a section command")
    given = _givenDests(argv)
    layers = list(layers) + ([configLayer(arguments.config)] if arguments.config else [])
    for source, mapping, baseFolder, strict in layers:
        for dest, value in optionsFromMapping(arguments.command, mapping, source, baseFolder, strict).items():
            if dest not in given:
                setattr(arguments, dest, value)
    return arguments


def optionValues(command: str, arguments) -> dict:
    """{long option name: final value} of a section command: what report.json records (a valid config)."""
    return {key: getattr(arguments, action.dest, None) for key, action in _optionActions(command).items()
            if key != "config"}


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


def computedFrom(command: str, arguments) -> dict:
    """What a section is computed from, as report.json records it: its options (but where it is written) and its
    input files' sizes and modification times. A batch run with --resume recomputes a case where it differs."""
    options = {key: value for key, value in optionValues(command, arguments).items() if key not in _NOT_COMPUTED_FROM}
    curves = [arguments.curve] if isinstance(arguments.curve, str) else list(arguments.curve or [])
    paths = [arguments.volume, *curves] + ([arguments.config] if arguments.config else [])
    files = {os.path.abspath(path): _fileState(path) for path in paths if path}
    return json.loads(json.dumps({"command": command, "options": options, "files": files}))  # as read back


def _requireArguments(arguments) -> None:
    for dest, option in (("volume", "--volume"), ("curve", "--curve"), ("out", "--out")):
        if not getattr(arguments, dest, None):
            raise CurvedSectionsError(f"{option} is required (on the command line or in the --config file)")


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


def runSection(command: str, arguments, writeFolder: str | None = None, loggedWarnings: list | None = None) -> dict:
    """Reads the inputs, computes a ruled or free-form section and writes its folder; returns the report.

    arguments are resolved (resolveSectionArguments); the files go into writeFolder (default arguments.out).
    Nothing is written on stdout: the batch runs many of these. report["warnings"] holds the section's warnings
    and those the library logged meanwhile (these are also appended to loggedWarnings, when given).
    """
    with LibraryWarnings() as logged:
        return _runSection(command, arguments, writeFolder, logged, loggedWarnings)


def _runSection(command: str, arguments, writeFolder, logged: LibraryWarnings, loggedWarnings) -> dict:
    from CurvedSectionsLib.files import Inputs
    from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene
    from CurvedSectionsLib.files.Outputs import SCENE_FILE, prepareOutputFolder, sectionFileNames, writeSectionFolder

    _requireArguments(arguments)
    writeFolder = writeFolder or arguments.out
    curvePaths = [arguments.curve] if command == "ruled" else list(arguments.curve)
    inputPaths = [arguments.volume, *curvePaths] + ([arguments.config] if arguments.config else [])
    prepareOutputFolder(writeFolder, sectionFileNames(command, arguments.format, arguments.scene),
                        overwrite=arguments.overwrite, inputs=inputPaths)  # fail before the work
    sourceState = computedFrom(command, arguments)  # before the files are read: a change meanwhile is seen later
    scene = createScene()
    volumeNode = Inputs.readVolume(scene, arguments.volume, labelmap=arguments.labelmap,
                                   seriesUid=arguments.series_uid)
    curveNodes = [Inputs.readCurve(scene, path, arguments.curve_coordinates) for path in curvePaths]
    Inputs.checkCurvesMeetVolume(volumeNode, curveNodes, [f"curve {path}" for path in curvePaths])
    logic = SectionLogic(scene)
    if command == "ruled":
        parameters = RuledSectionParameters(rotationDeg=arguments.rotation, halfWidthMm=arguments.half_width,
                                            stepMm=arguments.step, interpolation=arguments.interpolation,
                                            **_slabParameters(arguments))
        result = logic.computeRuledSection(volumeNode, curveNodes[0], parameters)
        inputs = {"volume": arguments.volume, "curve": arguments.curve}
    else:
        parameters = FreeformSectionParameters(stepMm=arguments.step, interpolation=arguments.interpolation,
                                               orientCurves=not arguments.no_orient, referenceU=arguments.reference,
                                               planeNormal_RAS=_planeNormal_RAS(arguments.plane_normal),
                                               bandMm=arguments.band, **_slabParameters(arguments))
        result = logic.computeFreeformSection(volumeNode, curveNodes, parameters)
        inputs = {"volume": arguments.volume, "curves": list(arguments.curve)}
    seriesUid = volumeNode.GetAttribute(Inputs.DICOM_SERIES_ATTRIBUTE)
    if seriesUid:
        inputs["dicomSeriesInstanceUid"] = seriesUid
    warnings = list(getattr(result, "warnings", []))
    warnings += [message for message in logged.messages if not any(warning in message for warning in warnings)]
    if loggedWarnings is not None:
        loggedWarnings += logged.messages
    extra = {"inputs": inputs, "options": optionValues(command, arguments), "configFile": arguments.config,
             "warnings": warnings, "computedFrom": sourceState}
    extraWriters = {}
    if arguments.scene:
        from CurvedSectionsLib.files import SceneBundle

        SceneBundle.addParameterNode(scene, result, volumeNode, curveNodes)
        extraWriters[SCENE_FILE] = lambda path: SceneBundle.writeSceneBundle(scene, path)
    return writeSectionFolder(writeFolder, result, extra, overwrite=arguments.overwrite,
                              imageFormat=arguments.format, extraWriters=extraWriters, inputs=inputPaths)


def _printWarnings(report: dict, logged: list) -> None:
    """The report's warnings on stderr, but those the logging has printed already."""
    for warning in report["warnings"]:
        if not any(warning in message for message in logged):
            sys.stderr.write(f"curved-sections: warning: {warning}\n")


def runRuled(arguments) -> dict:
    logged = []
    report = runSection("ruled", arguments, loggedWarnings=logged)
    _printWarnings(report, logged)
    sys.stdout.write(f"ruled section: {report['imageSize'][0]} x {report['imageSize'][1]} pixels, "
                     f"curve length {report['curveLengthMm']:.1f} mm -> {arguments.out}\n")
    return report


def _slabParameters(arguments) -> dict:
    return {"slabMode": arguments.slab_mode, "slabThicknessMm": arguments.slab_thickness,
            "slabSampleCount": arguments.slab_samples}


def _planeNormal_RAS(text):
    """--plane-normal X,Y,Z (LPS, as files are) as an RAS vector, or None."""
    if text is None:
        return None
    try:
        values = [float(value) for value in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise CurvedSectionsError(f"--plane-normal takes three numbers X,Y,Z; got {text!r}")
    if not all(math.isfinite(value) for value in values):  # said here: the library would show them in RAS
        raise CurvedSectionsError(f"--plane-normal takes three finite numbers X,Y,Z; got {text!r}")
    return (-values[0], -values[1], values[2])


def runFreeform(arguments) -> dict:
    logged = []
    report = runSection("freeform", arguments, loggedWarnings=logged)
    _printWarnings(report, logged)
    sys.stdout.write(f"free-form section: {report['curveCount']} curves, {report['surfaceAreaMm2']:.0f} mm2, "
                     f"flattened {report['imageSize'][0]} x {report['imageSize'][1]} pixels -> {arguments.out}\n")
    return report


def runBatch(arguments) -> int:
    from CurvedSectionsLib.cli.Batch import runBatch as batch

    return batch(arguments)


def runDemo(arguments) -> None:
    from CurvedSectionsLib.cli.Demo import runDemo as demo

    demo(arguments.out, spacingMm=arguments.spacing, overwrite=arguments.overwrite)


def runWeb(arguments) -> None:
    try:
        import trame_slicer  # noqa: F401  (the optional extra; the rest of the CLI never needs it)
    except ImportError as error:
        raise CurvedSectionsError(f"the web app needs the optional extra 'web' ({error.name} is not installed): "
                                  "run make web, or pip install 'curved-sections[web]'") from None
    from CurvedSectionsWeb.Server import runServer

    try:
        runServer(arguments.volume, port=arguments.port, host=arguments.host, quiet=not arguments.debug)
    except KeyboardInterrupt:
        pass


def _quietVtk() -> None:
    """MRML reports problems through VTK's logger; the CLI reports them itself, in one line."""
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()
    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)


def _removeFolderIfNothingWritten(outDir: str | None, existedBefore: bool) -> None:
    """A failed run leaves no trace: the output folder it created goes again if it holds no file."""
    if outDir is None or existedBefore or not os.path.isdir(outDir):
        return
    if not any(files for _, _, files in os.walk(outDir)):
        shutil.rmtree(outDir, ignore_errors=True)


class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal: SIGINT (Ctrl-C), SIGTERM or SIGHUP; handled as Ctrl-C is (the run cleans up),
    with exit code 128 + the signal's number."""

    def __init__(self, signalNumber: int):
        super().__init__(signal.Signals(signalNumber).name)
        self.exitCode = 128 + signalNumber


_STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def ignoreStopSignals() -> None:
    """Further SIGINT, SIGTERM and SIGHUP are ignored: the cleanup after the first runs to its end (no traceback)."""
    if threading.current_thread() is threading.main_thread():
        for signalNumber in _STOP_SIGNALS:
            signal.signal(signalNumber, signal.SIG_IGN)


@contextlib.contextmanager
def _stopSignalsInterrupt():
    """Meanwhile, the first SIGINT, SIGTERM or SIGHUP raises Interrupted and the next ones are ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signalNumber, frame):
        ignoreStopSignals()
        raise Interrupted(signalNumber)

    previous = {signalNumber: signal.signal(signalNumber, handler) for signalNumber in _STOP_SIGNALS}
    try:
        yield
    finally:
        for signalNumber, handler in previous.items():
            signal.signal(signalNumber, handler)


def _exitAtOnce(code: int) -> None:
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


def main(argv=None) -> int:
    """The command line (argv: the arguments after the program's name; None: sys.argv's, the program itself,
    which then ends at once after an interrupt, see _exitAtOnce)."""
    isProgram = argv is None
    with _stopSignalsInterrupt():
        code = _main(argv)
    if isProgram and code >= 128:
        _exitAtOnce(code)
    return code


def _main(argv) -> int:
    argv = [str(argument) for argument in (sys.argv[1:] if argv is None else argv)]
    arguments = buildParser().parse_args(argv)
    level = logging.DEBUG if arguments.debug else logging.INFO if arguments.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s")
    if not arguments.debug:
        _quietVtk()
    outDir = getattr(arguments, "out", None)
    outDirExisted = outDir is not None and os.path.exists(outDir)
    try:
        if arguments.command in SECTION_COMMANDS:
            arguments = resolveSectionArguments(argv)  # adds the --config file's options
            outDir = arguments.out
            outDirExisted = outDir is not None and os.path.exists(outDir)
        if arguments.command == "batch":
            return runBatch(arguments)  # 0, or EXIT_CASES_FAILED when a case failed
        {"ruled": runRuled, "freeform": runFreeform, "demo": runDemo, "web": runWeb}[arguments.command](arguments)
        return 0
    except KeyboardInterrupt as interrupt:
        ignoreStopSignals()  # restored by main once the cleanup is done
        _removeFolderIfNothingWritten(outDir, outDirExisted)
        stopped = f" ({interrupt})" if isinstance(interrupt, Interrupted) and str(interrupt) != "SIGINT" else ""
        sys.stderr.write(f"curved-sections: interrupted{stopped}\n")
        return getattr(interrupt, "exitCode", EXIT_INTERRUPTED)
    except CurvedSectionsError as error:
        _removeFolderIfNothingWritten(outDir, outDirExisted)
        if arguments.debug:
            raise
        sys.stderr.write(f"curved-sections: error: {error}\n")
        return EXIT_BAD_INPUT
    except Exception as error:  # one readable line, not a traceback, for pipeline logs
        _removeFolderIfNothingWritten(outDir, outDirExisted)
        if arguments.debug:
            raise
        sys.stderr.write(f"curved-sections: internal error: {type(error).__name__}: {error} "
                         "(run with --debug for details)\n")
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
