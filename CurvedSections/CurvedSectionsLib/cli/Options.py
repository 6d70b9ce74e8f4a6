"""The options of the section commands (`curved-sections ruled`, `freeform`, ...) from the config file, the
manifest row and the command line: built from Request (the one description of a request) and checked there.

Each section type of Request.SECTION_TYPES is a command; its options are the input options below and the
Request parameters that have an option name. Config-file keys and manifest columns are the long option names
("half-width"; "half_width" is read the same, and a file giving both is refused). Light: argparse and Request.
"""

from __future__ import annotations

import argparse
import functools
import json
import os

from CurvedSectionsLib import Request
from CurvedSectionsLib.cli import CenterlineCommand, CrossSectionsOptions
from CurvedSectionsLib.Errors import CurvedSectionsError

EXIT_BAD_INPUT = 2
# The section types of Request, and cross-sections (its options are CrossSectionsOptions': it is checked by its own
# parameters' validate, not by Request's).
SECTION_COMMANDS = tuple(Request.SECTION_TYPES) + (CrossSectionsOptions.COMMAND,)
PATH_OPTIONS = ("volume", "curve", "out", "segmentation", "curve-from-segmentation")
_OPTION_ALIASES = {"curves": "curve"}
_TRUE_WORDS = ("true", "yes", "1", "on")
_FALSE_WORDS = ("false", "no", "0", "off")
# Options that only mean something with a slab: given with slab mode none, they are refused (not ignored).
SLAB_ONLY_OPTIONS = ("slab-thickness", "slab-samples")


class ArgumentParser(argparse.ArgumentParser):
    """Usage mistakes in one line on stderr and exit code 2, like every other bad input."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _default(spec: Request.Parameter) -> str:
    if spec.default is None:
        return ""
    return f" (default {spec.default if isinstance(spec.default, str) else format(spec.default, 'g')})"


def addParameterOption(parser: argparse.ArgumentParser, spec: Request.Parameter) -> None:
    """The command-line option of a Request parameter: its name, type, default, choices and help."""
    name = f"--{spec.option}"
    if spec.kind is bool:
        parser.add_argument(name, action="store_true" if spec.invertedOption or not spec.default else "store_false",
                            help=spec.help)
    elif spec.kind is tuple:
        parser.add_argument(name, metavar=spec.metavar, help=spec.help)
    elif spec.choices is not None:
        parser.add_argument(name, choices=spec.choices, default=spec.default,
                            help=f"{spec.help}{_default(spec)}")
    else:
        parser.add_argument(name, type=spec.kind, default=spec.default, metavar=spec.metavar,
                            help=f"{spec.help}: {spec.describe()}{_default(spec)}")


def addSectionArguments(parser: argparse.ArgumentParser, sectionTypeName: str) -> None:
    """The options of a section command: inputs and outputs, then the Request parameters of its section type."""
    kind = Request.sectionType(sectionTypeName)
    parser.add_argument("--config", metavar="FILE",
                        help="JSON file of options (keys: the long option names, e.g. \"half-width\"); "
                             "options given on the command line override it")
    parser.add_argument("--volume", metavar="FILE|FOLDER",
                        help="volume file (NRRD, NIfTI, MHA, ..., also gzip-compressed) or a DICOM series folder "
                             "(required)")
    if kind.singleCurve:
        parser.add_argument("--curve", metavar="FILE",
                            help="the curve (required): Slicer markups (.mrk.json), fiducial CSV (.fcsv) or x,y,z CSV")
    else:
        parser.add_argument("--curve", action="append", metavar="FILE",
                            help=f"a boundary curve (.mrk.json, .fcsv or .csv); give {kind.minimumCurves} or more, "
                                 "in order")
    CenterlineCommand.addCurveFromSegmentationArgument(parser, multiple=not kind.singleCurve)
    parser.add_argument("--series-uid", metavar="UID",
                        help="Series Instance UID of the DICOM series to read from the --volume folder "
                             "(default: the series with the most files)")
    parser.add_argument("--curve-coordinates", choices=Request.CURVE_COORDINATE_SYSTEMS,
                        help="coordinate system of CSV curve files (default LPS); files that state their own "
                             "(.mrk.json, .fcsv) must agree with it")
    parser.add_argument("--scene", action="store_true",
                        help="also write scene.mrb: a Slicer scene bundle with the inputs, outputs and parameters")
    parser.add_argument("--labelmap", action="store_true", help="treat the volume as a label map (nearest)")
    for spec in Request.parametersOf(sectionTypeName):
        if spec.option is not None:
            addParameterOption(parser, spec)
    parser.add_argument("--out", metavar="DIR", help="output folder (required)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")


def sectionCommandHelp(name: str) -> str:
    return CrossSectionsOptions.HELP if name == CrossSectionsOptions.COMMAND else Request.sectionType(name).help


def addCommandArguments(parser: argparse.ArgumentParser, name: str) -> None:
    """The options of the section command name: Request's section types, ruled with --rotations, cross-sections."""
    if name == CrossSectionsOptions.COMMAND:
        CrossSectionsOptions.addArguments(parser)
        return
    addSectionArguments(parser, name)
    if name == "ruled":
        CrossSectionsOptions.addRotationsArgument(parser)


def requireArguments(arguments) -> None:
    for dest, option in (("volume", "--volume"), ("out", "--out")):
        if not getattr(arguments, dest, None):
            raise CurvedSectionsError(f"{option} is required (on the command line or in the --config file)")
    if not CenterlineCommand.hasCurves(arguments):
        curveFromSegmentation = " (or --curve-from-segmentation)" if hasattr(arguments, "curve_from_segmentation") else ""
        raise CurvedSectionsError(f"--curve{curveFromSegmentation} is required (on the command line or in the "
                                  "--config file)")


@functools.lru_cache(maxsize=None)
def _sectionCommandsParser(suppressDefaults: bool = False) -> ArgumentParser:
    """The section commands alone, with the global options before them (what resolveSectionArguments reads);
    made once (parsing leaves a parser as it is)."""
    parser = ArgumentParser(prog="curved-sections")
    parser.add_argument("--debug", action="store_true")
    parser.add_argument("--verbose", action="store_true")
    commands = parser.add_subparsers(dest="command", required=True)
    parser.commandParsers = {}
    for name in SECTION_COMMANDS:
        parser.commandParsers[name] = commands.add_parser(name, help=sectionCommandHelp(name))
        addCommandArguments(parser.commandParsers[name], name)
    if suppressDefaults:  # parses into the options given only
        for commandParser in [parser, *parser.commandParsers.values()]:
            for action in commandParser._actions:
                if action.option_strings:
                    action.default = argparse.SUPPRESS
    return parser


@functools.lru_cache(maxsize=None)
def optionActions(command: str) -> dict:
    """{long option name without dashes: argparse action} of a section command (read only: they are shared)."""
    commandParser = _sectionCommandsParser().commandParsers[command]
    return {action.option_strings[-1][2:]: action for action in commandParser._actions
            if action.option_strings and action.dest != "help"}


def optionKey(key) -> str:
    """The option name a config key or manifest column stands for: "half_width", "--half-width" -> "half-width"."""
    key = str(key).strip().lstrip("-").replace("_", "-").lower()
    return _OPTION_ALIASES.get(key, key)


def _convertOption(action, key: str, value, source: str):
    where = f"{source}: {key}"
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE_WORDS + _FALSE_WORDS:
            return value.strip().lower() in _TRUE_WORDS
        raise CurvedSectionsError(f"{where} must be true or false, got {json.dumps(value)}")
    if key in ("curve", "curve-from-segmentation"):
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
        raise CurvedSectionsError(f"{where} must be an integer, got {Request.formatNumber(value)}")
    if action.type is not None:
        try:
            value = action.type(value)
        except (TypeError, ValueError, OverflowError):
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
    With strict False, options of the other section commands are ignored (a config shared by a batch). Two keys
    of one option ("half-width" and "half_width") are refused.
    """
    actions = optionActions(command)
    values, keys = {}, {}
    for rawKey, value in mapping.items():
        key = optionKey(rawKey)
        if key in keys:
            raise CurvedSectionsError(f"{source}: {keys[key]!r} and {rawKey!r} are the same option {key}; "
                                      "give it once")
        keys[key] = rawKey
        if key == "config":
            raise CurvedSectionsError(f"{source}: config cannot be set there")
        empty = value is None or (isinstance(value, str) and not value.strip())
        action = actions.get(key)
        if action is None:
            others = [other for other in SECTION_COMMANDS if other != command and key in optionActions(other)]
            if not others:
                raise CurvedSectionsError(f"{source}: unknown option {rawKey!r}")
            if empty or not strict:
                continue
            raise CurvedSectionsError(f"{source}: {key} is an option of {others[0]}, not of {command}")
        if empty:
            continue
        value = _convertOption(action, key, value, source)
        if key in PATH_OPTIONS and baseFolder:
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
        raise CurvedSectionsError(f"config file {path} must hold a JSON object of options, "
                                  f"not a {type(content).__name__}")
    return content


def configLayer(path: str, strict: bool = True) -> tuple:
    """(source, options, base folder, strict): a config file as a layer for resolveSectionArguments."""
    return (f"config file {path}", readConfigFile(path), os.path.dirname(os.path.abspath(path)), strict)


def _givenDests(argv: list) -> set:
    """The argparse dests given on the command line argv (not their defaults)."""
    return set(vars(_sectionCommandsParser(suppressDefaults=True).parse_args(argv))) - {"command"}


def resolveSectionArguments(argv: list, layers=()) -> argparse.Namespace:
    """The arguments of a section command line argv (command first, global options before it): defaults, then
    the given layers (see configLayer) in order, then argv's --config file, then argv itself; checked against
    Request (checkSectionArguments)."""
    arguments = _sectionCommandsParser().parse_args(argv)
    given = _givenDests(argv)
    sources = {dest: None for dest in given}  # None: the command line
    layers = list(layers) + ([configLayer(arguments.config)] if arguments.config else [])
    for source, mapping, baseFolder, strict in layers:
        for dest, value in optionsFromMapping(arguments.command, mapping, source, baseFolder, strict).items():
            if dest not in given:
                setattr(arguments, dest, value)
                sources[dest] = source
    checkSectionArguments(arguments.command, arguments, sources)
    return arguments


def _where(option: str, sources: dict, dest: str) -> str:
    """How a message names an option: --step on the command line, "config file F: step" from a file."""
    source = sources.get(dest)
    return f"--{option}" if source is None else f"{source}: {option}"


def checkSectionArguments(command: str, arguments, sources: dict | None = None) -> None:
    """Every Request parameter of the command against its range and choices (the one check, Request.checkValue),
    the slab options (refused without a slab mode), and --plane-normal; raises CurvedSectionsError naming the
    option and its source. sources: {dest: source} of the options set (None: the command line); the others are defaults."""
    sources = sources or {}
    if command not in Request.SECTION_TYPES:
        return  # cross-sections: CrossSectionParameters.validate
    actions = optionActions(command)
    for spec in Request.parametersOf(command):
        if spec.option is None or spec.kind in (bool, tuple):
            continue
        dest = actions[spec.option].dest
        setattr(arguments, dest, Request.checkValue(spec.name, getattr(arguments, dest),
                                                    _where(spec.option, sources, dest)))
    slabMode = arguments.slab_mode
    if slabMode == "none":
        for option in SLAB_ONLY_OPTIONS:
            dest = actions[option].dest
            if dest in sources:
                raise CurvedSectionsError(f"{_where(option, sources, dest)} needs a slab mode (--slab-mode max, min "
                                          "or mean): without one the section is thin")
    if "plane-normal" in actions:
        planeNormal_RAS(arguments.plane_normal, _where("plane-normal", sources, "plane_normal"))


def planeNormal_RAS(text, label: str = "--plane-normal"):
    """--plane-normal X,Y,Z (LPS, as files are) as an RAS vector, or None."""
    if text is None:
        return None
    x, y, z = Request.checkPlaneNormal(Request.parseTriple(text, label, notAllZero=True), label)
    return (-x, -y, z)


def sectionParameters(command: str, arguments):
    """The library's parameters of a section command from its resolved arguments."""
    actions = optionActions(command)
    values = {}
    for spec in Request.parametersOf(command):
        if spec.option is None:
            continue
        value = getattr(arguments, actions[spec.option].dest)
        if spec.kind is tuple:
            value = planeNormal_RAS(value)
        values[spec.name] = (not value) if spec.invertedOption else value
    return Request.sectionParameters(command, values)


def optionValues(command: str, arguments) -> dict:
    """{long option name: final value} of a section command: what report.json records (a valid config: the slab
    options are left out without a slab)."""
    values = {key: getattr(arguments, action.dest, None) for key, action in optionActions(command).items()
              if key != "config"}
    if values.get("slab-mode") == "none":
        for option in SLAB_ONLY_OPTIONS:
            values.pop(option, None)
    return values
