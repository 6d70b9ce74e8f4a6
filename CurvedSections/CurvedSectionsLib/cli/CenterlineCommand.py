"""`curved-sections centerline`, and `--curve-from-segmentation FILE[:LABEL]` of the section commands.

  curved-sections centerline --segmentation FILE [--label N|NAME] [--from X,Y,Z] [--to X,Y,Z]
                             [--coordinates LPS|RAS] [--point-spacing MM] [--branches] [--overwrite]
                             --out CURVE.mrk.json

The curve (a Slicer markups curve, LPS) follows the centerline of the label's mask between --from and --to
(snapped to the mask within 5 mm), or between the ends of the mask's longest path; with --branches, each side
branch of a vessel tree is one more curve, written beside CURVE.mrk.json as CURVE-branch1.mrk.json, ... (each
starts on its parent). The inscribed radius at each control point is the curve's "Radius" measurement.

Nothing here is imported by `curved-sections --help`: the parsers only are built from it.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from CurvedSectionsLib import Request
from CurvedSectionsLib.Errors import CurvedSectionsError

CURVE_SUFFIX = ".mrk.json"


COMMAND = "centerline"
HELP = "a markups curve along the centerline of a segmentation"


def addArguments(parser: argparse.ArgumentParser) -> None:
    """The options of `curved-sections centerline` (their names are the contract: keep them)."""
    parser.add_argument("--segmentation", required=True, metavar="FILE",
                        help="label image: NRRD, NIfTI, Slicer's .seg.nrrd, ... (binary or multi-label)")
    parser.add_argument("--label", metavar="N|NAME",
                        help="the label: its number, or its name where the file names them (.seg.nrrd); "
                             "needed when the file holds several")
    parser.add_argument("--from", dest="from_point", metavar="X,Y,Z",
                        help="start point (snapped to the mask within 5 mm; default: an end of the mask's longest "
                             "path)")
    parser.add_argument("--to", dest="to_point", metavar="X,Y,Z",
                        help="end point (snapped to the mask within 5 mm; default: the other end)")
    parser.add_argument("--coordinates", choices=Request.CURVE_COORDINATE_SYSTEMS, default="LPS",
                        help="coordinate system of --from and --to (default LPS); the curve file is LPS")
    parser.add_argument("--point-spacing", type=float, metavar="MM",
                        help="control points at most MM apart, evenly (default: the largest spacing, at most 10 mm, "
                             "for which Slicer's spline stays within 0.4 mm of the centerline)")
    parser.add_argument("--branches", action="store_true",
                        help="one curve per branch of a vessel tree: CURVE.mrk.json the main path, "
                             "CURVE-branch1.mrk.json, ... the side branches")
    parser.add_argument("--out", required=True, metavar="CURVE.mrk.json", help="the curve file to write")
    parser.add_argument("--overwrite", action="store_true", help="replace existing curve files")


def addCurveFromSegmentationArgument(parser: argparse.ArgumentParser, multiple: bool) -> None:
    """--curve-from-segmentation of ruled (one) and freeform (one or more, in order, like --curve)."""
    parser.add_argument("--curve-from-segmentation", action="append" if multiple else "store",
                        metavar="FILE[:LABEL]",
                        help="the curve is the centerline of the label (number or name) of a segmentation file, "
                             "instead of --curve" + ("; give one per boundary curve, in order" if multiple else ""))


def branchFileName(out: str, index: int) -> str:
    if index == 0:
        return out
    stem = out[:-len(CURVE_SUFFIX)] if out.lower().endswith(CURVE_SUFFIX) else os.path.splitext(out)[0]
    return f"{stem}-branch{index}{CURVE_SUFFIX}"


def _curveName(out: str) -> str:
    name = os.path.basename(out)
    return name[:-len(CURVE_SUFFIX)] if name.lower().endswith(CURVE_SUFFIX) else os.path.splitext(name)[0]


def runCenterline(arguments) -> dict:
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene
    from CurvedSectionsLib.segmentation import CenterlineCurves

    out = arguments.out
    if not out.lower().endswith(".json"):
        raise CurvedSectionsError(f"--out {out}: the curve is written as a Slicer markups file, CURVE.mrk.json")
    if arguments.point_spacing is not None and not arguments.point_spacing > 0:
        raise CurvedSectionsError(f"--point-spacing must be > 0 mm, got {arguments.point_spacing:g}")
    if os.path.exists(out) and not arguments.overwrite:
        raise CurvedSectionsError(f"{out} already exists; use --overwrite to replace it")
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        raise CurvedSectionsError(f"cannot write {out}: the folder {os.path.dirname(os.path.abspath(out))} "
                                  "does not exist")
    start = CenterlineCurves.parsePoint(arguments.from_point, "--from", arguments.coordinates)
    end = CenterlineCurves.parsePoint(arguments.to_point, "--to", arguments.coordinates)
    mask, result = CenterlineCurves.centerlineOfSegmentation(arguments.segmentation, arguments.label, start, end,
                                                             branches=arguments.branches)
    paths = [branchFileName(out, index) for index in range(len(result.branches))]
    existing = [path for path in paths if os.path.exists(path)]
    if existing and not arguments.overwrite:
        raise CurvedSectionsError(f"{', '.join(existing)} already exist{'s' if len(existing) == 1 else ''}; use "
                                  "--overwrite to replace them")
    scene = createScene()
    curves = []
    for index, (branch, path) in enumerate(zip(result.branches, paths)):
        curveNode, spacing = CenterlineCurves.addCenterlineCurve(
            scene, branch, _curveName(path), arguments.point_spacing)
        curves.append((path, curveNode, branch, spacing))
    written = []
    try:
        for path, curveNode, _, _ in curves:
            CenterlineCurves.writeCenterlineCurve(path, curveNode, overwrite=arguments.overwrite)
            written.append(path)
    except BaseException:
        for path in written:  # a failure leaves nothing behind
            os.remove(path)
        raise
    for warning in result.warnings:
        sys.stderr.write(f"curved-sections: warning: {warning}\n")
    for index, (path, curveNode, branch, spacing) in enumerate(curves):
        what = "centerline" if index == 0 else f"branch {index} (from branch {branch.parent})"
        sys.stdout.write(f"{what}: {branch.lengthMm:.1f} mm, {curveNode.GetNumberOfControlPoints()} control points "
                         f"(at most {spacing:g} mm apart), radius {branch.radiiMm.min():.1f}-"
                         f"{branch.radiiMm.max():.1f} mm -> {path}\n")
    return {"files": paths, "lengthsMm": [branch.lengthMm for branch in result.branches],
            "warnings": result.warnings, "seconds": result.seconds}


# --- The section commands --------------------------------------------------------------------------

def segmentationSpecs(arguments) -> list:
    value = getattr(arguments, "curve_from_segmentation", None)
    return [] if not value else [value] if isinstance(value, str) else list(value)


def hasCurves(arguments) -> bool:
    return bool(getattr(arguments, "curve", None)) or bool(segmentationSpecs(arguments))


def readSectionCurves(scene, command: str, arguments, volumeNode) -> tuple[list, list, list]:
    """(curve nodes, their names for messages, what report.json records of the segmentations) of a section
    command: its --curve files, or the centerlines of its --curve-from-segmentation labels."""
    from CurvedSectionsLib.files import Inputs

    specs = segmentationSpecs(arguments)
    if not specs:
        curvePaths = [arguments.curve] if isinstance(arguments.curve, str) else list(arguments.curve)
        return ([Inputs.readCurve(scene, path, arguments.curve_coordinates) for path in curvePaths],
                [f"curve {path}" for path in curvePaths], [])
    if getattr(arguments, "curve", None):
        raise CurvedSectionsError("give the curves either as --curve files or as --curve-from-segmentation, not "
                                  "both (their order would be ambiguous)")
    from CurvedSectionsLib.segmentation.CenterlineCurves import curveFromSegmentation

    nodes, names, records = [], [], []
    for spec in specs:
        curveNode, result = curveFromSegmentation(scene, spec, volumeNode)
        for warning in result.warnings:
            logging.warning("%s", warning)
        nodes.append(curveNode)
        names.append(f"the centerline of segmentation {spec}")
        records.append({"segmentation": spec, "lengthMm": round(result.main.lengthMm, 3),
                        "controlPoints": curveNode.GetNumberOfControlPoints(), "warnings": result.warnings})
    return nodes, names, records


def missingSegmentation(arguments) -> str | None:
    """The first --curve-from-segmentation file that is not there (batch: before the cases run)."""
    from CurvedSectionsLib.segmentation.Masks import parseSegmentationSpec

    for spec in segmentationSpecs(arguments):
        path = parseSegmentationSpec(spec)[0]
        if not os.path.exists(path):
            return f"segmentation file not found: {path}"
        if os.path.isdir(path):
            return f"segmentation file {path} is a folder"
    return None
