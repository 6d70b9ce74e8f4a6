"""The options of `curved-sections cross-sections` and of `ruled --rotations N` (argparse only, so that Options,
which builds every section command's parser, imports nothing heavy; the command itself is CrossSectionsCommand).
Their names are the contract that scripts use: keep them."""

from __future__ import annotations

import argparse

from CurvedSectionsLib import Request

COMMAND = "cross-sections"
HELP = "planes perpendicular to a curve (the straightened volume), with lumen area and diameters"


def addArguments(parser: argparse.ArgumentParser) -> None:
    """The options of `cross-sections` (their names are the contract: keep them)."""
    parser.add_argument("--config", metavar="FILE",
                        help="JSON file of options (keys: the long option names); the command line overrides it")
    parser.add_argument("--volume", metavar="FILE|FOLDER", help="volume file or DICOM series folder (required)")
    parser.add_argument("--series-uid", metavar="UID", help="Series Instance UID of the DICOM series to read")
    parser.add_argument("--curve-coordinates", choices=Request.CURVE_COORDINATE_SYSTEMS,
                        help="coordinate system of CSV curve files (default LPS)")
    parser.add_argument("--curve", metavar="FILE", help="the curve (required): .mrk.json, .fcsv or x,y,z CSV")
    parser.add_argument("--spacing", type=float, metavar="MM",
                        help="distance between planes along the curve, mm (default: the step, which makes the "
                             "stack the straightened volume)")
    parser.add_argument("--size", type=float, default=60.0, metavar="MM",
                        help="side of each square plane, mm (default 60; the curve at its centre)")
    parser.add_argument("--step", type=float, default=1.0, metavar="MM",
                        help="pixel size in the planes, mm (default 1)")
    parser.add_argument("--interpolation", choices=Request.INTERPOLATION_MODES, default="linear")
    # --segmentation and --lumen-threshold exclude each other: checked in runCrossSections (config files too)
    parser.add_argument("--segmentation", metavar="FILE[:LABEL]",
                        help="label map of the lumen; with :LABEL only that label (default: every non-zero label); "
                             "not with --lumen-threshold")
    parser.add_argument("--lumen-threshold", type=float, metavar="HU",
                        help="the lumen is the region at or above this intensity around the curve")
    parser.add_argument("--out", metavar="DIR", help="output folder (required)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")


def addRotationsArgument(ruledParser: argparse.ArgumentParser) -> None:
    """ruled --rotations N (kept apart from the ruled options, which Cli.py defines)."""
    ruledParser.add_argument("--rotations", type=int, metavar="N",
                             help="also write rotations.nrrd: N ruled sections at rotations spread over 180 degrees "
                                  "from --rotation, one per slice, all the same size, and rotations-mapping.nrrd: "
                                  "the LPS point of each of their pixels")
