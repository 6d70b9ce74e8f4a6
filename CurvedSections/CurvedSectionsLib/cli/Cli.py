"""The command line `curved-sections`: the contract that scripts and pipelines use.

  curved-sections ruled --volume FILE --curve FILE [--rotation DEG] [--half-width MM] [--step MM]
                        [--interpolation nearest|linear|cubic] [--slab-mode max|min|mean [--slab-thickness MM]]
                        [--labelmap] [--overwrite] --out DIR
  curved-sections freeform --volume FILE --curve FILE --curve FILE [...] [--step MM]
                           [--interpolation nearest|linear|cubic] [--no-orient] [--reference U0]
                           [--plane-normal X,Y,Z] [--band MM] [--labelmap] [--overwrite] --out DIR
  curved-sections batch --manifest FILE.csv --out DIR [--jobs N] [--resume] [--overwrite] [--quiet]
                        [--config FILE] [--dask-scheduler ADDRESS]
  curved-sections cross-sections --volume FILE --curve FILE [--spacing MM] [--size MM] [--step MM]
        [--interpolation nearest|linear|cubic] [--segmentation FILE[:LABEL] | --lumen-threshold HU] --out DIR
  curved-sections centerline --segmentation FILE [--label N|NAME] [--from X,Y,Z] [--to X,Y,Z]
                             [--coordinates LPS|RAS] [--point-spacing MM] [--branches] --out CURVE.mrk.json
  curved-sections demo --out DIR [--spacing MM] [--overwrite]
  curved-sections web [--volume FILE] [--port N] [--host 127.0.0.1]   (needs the extra: pip install .[web])
  curved-sections warmup   (compiles the kernels into their cache, CurvedSectionsLib/Warmup; make venv runs it)

ruled and freeform also take [--config FILE] [--series-uid UID] [--curve-coordinates LPS|RAS]
[--format nrrd|nii.gz] [--scene] and the slab options, and --curve-from-segmentation FILE[:LABEL] instead of
--curve (the curve is the centerline of that label: CenterlineCommand). Their options, names, defaults and ranges come from
Request (the one description of a section request) through Options. Options come from the defaults, then the
JSON --config file (keys: the long option names, e.g. "half-width"; relative paths are relative to the file),
then the command line. A value out of its range, or a slab option without --slab-mode, is bad input.
Commands are registered in COMMANDS: (help, function adding its arguments, function running it).

Bad input gives one line on stderr and exit code 2; an unexpected failure gives one line and exit
code 1 (with the traceback only under --debug). batch exits with 0 when every case succeeded (or was
skipped as complete), 1 when one or more failed (summary.csv says which and why), 2 when it could not
start (bad manifest, output folder not writable).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys

from CurvedSectionsLib import Request
from CurvedSectionsLib.cli import CenterlineCommand, CrossSectionsCommand, Options, Run
from CurvedSectionsLib.cli.Options import (SECTION_COMMANDS, configLayer, optionKey, optionsFromMapping,  # noqa: F401
                                           optionValues, readConfigFile, resolveSectionArguments)
from CurvedSectionsLib.cli.Run import (EXIT_BAD_INPUT, EXIT_CASES_FAILED, EXIT_INTERNAL_ERROR,  # noqa: F401
                                       EXIT_INTERRUPTED, runSection)
from CurvedSectionsLib.Errors import CurvedSectionsError

IMAGE_FORMATS = Request.IMAGE_FORMATS
_ArgumentParser = Options.ArgumentParser
_optionActions = Options.optionActions
_quietVtk = Run.quietVtk

# The numeric options of the other commands, checked like the section parameters (Request.checkValue).
DEMO_SPACING = Request.Parameter("spacingMm", float, 1.0, "Spacing", "phantom voxel size", (), unit="mm",
                                 minimum=0.1, maximum=20.0, option="spacing", metavar="MM")
WEB_PORT = Request.Parameter("port", int, 8080, "Port", "port to listen on (0: any)", (), minimum=0, maximum=65535,
                             option="port", metavar="N")
BATCH_JOBS = Request.Parameter("jobs", int, None, "Jobs", "cases run in parallel processes (default: the number of "
                               "cores)", (), minimum=1, maximum=1024, option="jobs", metavar="N")
_NUMERIC_OPTIONS = {"demo": (DEMO_SPACING,), "web": (WEB_PORT,), "batch": (BATCH_JOBS,)}


def _addBatchArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--manifest", required=True, metavar="FILE.csv",
                        help="one case a row: columns case, type (ruled|freeform), volume, curves (separated by ;) "
                             "and optional option columns named like the long options (e.g. half-width)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder: DIR/<case>/ and DIR/summary.csv")
    parser.add_argument("--config", metavar="FILE", help="JSON file of options for every case; manifest columns "
                                                         "override it")
    Options.addParameterOption(parser, BATCH_JOBS)
    parser.add_argument("--resume", action="store_true", help="skip cases whose outputs are complete")
    parser.add_argument("--overwrite", action="store_true", help="replace existing case outputs")
    parser.add_argument("--quiet", action="store_true", help="no progress on stdout")
    parser.add_argument("--dask-scheduler", metavar="ADDRESS",
                        help="run the cases on an existing Dask distributed cluster (e.g. tcp://host:8786) "
                             "instead of local processes")


def _addDemoArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    Options.addParameterOption(parser, DEMO_SPACING)
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")


def _addWebArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--volume", metavar="FILE", help="volume file (default: the phantom on 2 mm voxels)")
    Options.addParameterOption(parser, WEB_PORT)
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")


def checkNumericOptions(arguments) -> None:
    """The numeric options of a non-section command against their ranges (the section commands' are checked by
    Options.resolveSectionArguments)."""
    for spec in _NUMERIC_OPTIONS.get(arguments.command, ()):
        dest = spec.option.replace("-", "_")
        if getattr(arguments, dest) is not None:
            setattr(arguments, dest, Request.checkValue(spec, getattr(arguments, dest), f"--{spec.option}"))


def _printWarnings(report: dict, logged: list) -> None:
    """The report's warnings on stderr, but those the logging has printed already."""
    for warning in report.get("warnings", []):
        if not any(warning in message for message in logged):
            sys.stderr.write(f"curved-sections: warning: {warning}\n")


def runRuled(arguments) -> dict:
    logged = []
    report = runSection("ruled", arguments, loggedWarnings=logged)
    _printWarnings(report, logged)
    sys.stdout.write(f"ruled section: {report['imageSize'][0]} x {report['imageSize'][1]} pixels, "
                     f"curve length {report['curveLengthMm']:.1f} mm -> {arguments.out}\n")
    return report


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


def runWarmup(arguments) -> None:
    from CurvedSectionsLib import Warmup

    sys.stdout.write(Warmup.describe(Warmup.warmUp()) + "\n")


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


# The commands: name -> (help, adds its arguments to its parser, runs it and returns an exit code or None for 0).
# The section types of Request are commands of their own (Options.addSectionArguments, _runSectionCommand);
# a new command adds itself here.
COMMANDS = {}


def _runSectionCommand(arguments) -> int:
    """A section command: its own summary line where it has one, else the warnings and the image size."""
    runner = {"ruled": runRuled, "freeform": runFreeform}.get(arguments.command)
    if runner is not None:
        runner(arguments)
        return 0
    logged = []
    report = runSection(arguments.command, arguments, loggedWarnings=logged)
    _printWarnings(report, logged)
    sys.stdout.write(f"{arguments.command} section: {report['imageSize'][0]} x {report['imageSize'][1]} pixels "
                     f"-> {arguments.out}\n")
    return 0


def _runCrossSectionsCommand(arguments) -> int:
    """cross-sections: its report records what it is computed from, as a section command's does."""
    CrossSectionsCommand.run(arguments, Run.computedFrom(CrossSectionsCommand.COMMAND, arguments))
    return 0


for _name in Request.SECTION_TYPES:
    COMMANDS[_name] = (Options.sectionCommandHelp(_name),
                       lambda parser, name=_name: Options.addCommandArguments(parser, name), _runSectionCommand)
COMMANDS[CrossSectionsCommand.COMMAND] = (CrossSectionsCommand.HELP, CrossSectionsCommand.addArguments,
                                          _runCrossSectionsCommand)
COMMANDS[CenterlineCommand.COMMAND] = (CenterlineCommand.HELP, CenterlineCommand.addArguments,
                                       lambda arguments: CenterlineCommand.runCenterline(arguments) and 0)
COMMANDS.update({
    "batch": ("one section per row of a CSV manifest, cases in parallel", _addBatchArguments, runBatch),
    "demo": ("build the synthetic phantom and compute example sections", _addDemoArguments, runDemo),
    "web": ("serve the interactive sections in the browser (extra: web)", _addWebArguments, runWeb),
    "warmup": ("compile the kernels into their cache before the first section (make venv runs it)",
               lambda parser: None, runWarmup),
})


def buildParser() -> argparse.ArgumentParser:
    parser = _ArgumentParser(prog="curved-sections", description="Curved cross-sections of volume images, flattened.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug messages")
    parser.add_argument("--verbose", action="store_true", help="show progress messages")
    commands = parser.add_subparsers(dest="command", required=True)
    parser.commandParsers = {}
    for name, (helpText, addArguments, _) in COMMANDS.items():
        parser.commandParsers[name] = commands.add_parser(name, help=helpText)
        addArguments(parser.commandParsers[name])
    return parser


def _removeFolderIfNothingWritten(outDir: str | None, existedBefore: bool) -> None:
    """A failed run leaves no trace: the output folder it created goes again if it holds no file."""
    if outDir is None or existedBefore or not os.path.isdir(outDir):
        return
    if not any(files for _, _, files in os.walk(outDir)):
        shutil.rmtree(outDir, ignore_errors=True)


def _interrupted(interrupt: KeyboardInterrupt, outDir: str | None, outDirExisted: bool) -> int:
    """Cleans up after an interrupt and returns its exit code (130, or 128 + the signal)."""
    Run.ignoreStopSignals()  # restored by main once the cleanup is done
    _removeFolderIfNothingWritten(outDir, outDirExisted)
    stopped = f" ({interrupt})" if isinstance(interrupt, Run.Interrupted) and str(interrupt) != "SIGINT" else ""
    sys.stderr.write(f"curved-sections: interrupted{stopped}\n")
    return getattr(interrupt, "exitCode", EXIT_INTERRUPTED)


def main(argv=None) -> int:
    """The command line (argv: the arguments after the program's name; None: sys.argv's, the program itself,
    which then ends at once after an interrupt, see Run.exitAtOnce)."""
    isProgram = argv is None
    with Run.stopSignalsInterrupt():
        code = _main(argv)
    if isProgram and code >= 128:
        Run.exitAtOnce(code)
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
        checkNumericOptions(arguments)
        return COMMANDS[arguments.command][2](arguments) or 0  # batch: 0, or EXIT_CASES_FAILED when a case failed
    except KeyboardInterrupt as interrupt:
        return _interrupted(interrupt, outDir, outDirExisted)
    except CurvedSectionsError as error:
        _removeFolderIfNothingWritten(outDir, outDirExisted)
        if arguments.debug:
            raise
        sys.stderr.write(f"curved-sections: error: {error}\n")
        return EXIT_BAD_INPUT
    except Exception as error:  # one readable line, not a traceback, for pipeline logs
        if Run.stopSignalReceived() is not None:  # the consequence of an interrupt inside a library
            return _interrupted(Run.Interrupted(Run.stopSignalReceived()), outDir, outDirExisted)
        _removeFolderIfNothingWritten(outDir, outDirExisted)
        if arguments.debug:
            raise
        sys.stderr.write(f"curved-sections: internal error: {type(error).__name__}: {error} "
                         "(run with --debug for details)\n")
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
