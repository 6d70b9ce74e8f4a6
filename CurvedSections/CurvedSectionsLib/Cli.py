"""The command line `curved-sections`: the contract that scripts and pipelines use.

  curved-sections ruled --volume FILE --curve FILE [--rotation DEG] [--half-width MM] [--step MM]
                        [--interpolation nearest|linear|cubic] [--slab-mode max|min|mean --slab-thickness MM]
                        [--labelmap] [--overwrite] --out DIR
  curved-sections freeform --volume FILE --curve FILE --curve FILE [...] [--step MM]
                           [--interpolation nearest|linear|cubic] [--no-orient] [--reference U0]
                           [--plane-normal X,Y,Z] [--band MM] [--labelmap] [--overwrite] --out DIR
  curved-sections demo --out DIR [--spacing MM] [--overwrite]

Bad input gives one line on stderr and exit code 2; an unexpected failure gives one line and exit
code 1 (with the traceback only under --debug).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys

from .Errors import CurvedSectionsError

EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 1


def _addCommonArguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--volume", required=True, metavar="FILE", help="volume file (NRRD, NIfTI, MHA, ...)")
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
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")


def _addRuledArguments(parser: argparse.ArgumentParser) -> None:
    _addCommonArguments(parser)
    parser.add_argument("--curve", required=True, metavar="FILE", help="Slicer markups curve (.mrk.json)")
    parser.add_argument("--rotation", type=float, default=0.0, metavar="DEG",
                        help="rotation of the ruling from the PCA default, degrees (default 0)")
    parser.add_argument("--half-width", type=float, default=40.0, metavar="MM",
                        help="extent along the ruling on each side of the curve, mm (default 40)")


def _addFreeformArguments(parser: argparse.ArgumentParser) -> None:
    _addCommonArguments(parser)
    parser.add_argument("--curve", required=True, action="append", metavar="FILE",
                        help="a boundary curve (.mrk.json); give two or more, in order")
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
    parser = argparse.ArgumentParser(prog="curved-sections",
                                     description="Curved cross-sections of volume images, flattened.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug messages")
    parser.add_argument("--verbose", action="store_true", help="show progress messages")
    commands = parser.add_subparsers(dest="command", required=True)
    _addRuledArguments(commands.add_parser("ruled", help="ruled surface along one curve (paper section 3)"))
    _addFreeformArguments(commands.add_parser(
        "freeform", help="Coons surface through several boundary curves (paper section 4)"))
    demo = commands.add_parser("demo", help="build the synthetic phantom and compute example sections")
    demo.add_argument("--out", required=True, metavar="DIR", help="output folder")
    demo.add_argument("--spacing", type=float, default=1.0, metavar="MM", help="phantom voxel size (default 1)")
    demo.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")
    return parser


def runRuled(arguments) -> dict:
    from . import FileIO
    from .Logic import CurvedSectionsLogic, RuledSectionParameters
    from .MrmlAdapters import createScene
    from .Outputs import prepareOutputFolder, writeSectionFolder

    prepareOutputFolder(arguments.out, overwrite=arguments.overwrite)  # fail before the work
    scene = createScene()
    volumeNode = FileIO.readVolume(scene, arguments.volume, labelmap=arguments.labelmap)
    curveNode = FileIO.readCurve(scene, arguments.curve)
    parameters = RuledSectionParameters(rotationDeg=arguments.rotation, halfWidthMm=arguments.half_width,
                                        stepMm=arguments.step, interpolation=arguments.interpolation,
                                        **_slabParameters(arguments))
    result = CurvedSectionsLogic(scene).computeRuledSection(volumeNode, curveNode, parameters)
    report = writeSectionFolder(arguments.out, result, {"inputs": {"volume": arguments.volume,
                                                                   "curve": arguments.curve}},
                                overwrite=arguments.overwrite)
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
    return (-values[0], -values[1], values[2])


def runFreeform(arguments) -> dict:
    from . import FileIO
    from .Logic import CurvedSectionsLogic, FreeformSectionParameters
    from .MrmlAdapters import createScene
    from .Outputs import FREEFORM_FILES, prepareOutputFolder, writeSectionFolder

    prepareOutputFolder(arguments.out, FREEFORM_FILES, overwrite=arguments.overwrite)  # fail before the work
    scene = createScene()
    volumeNode = FileIO.readVolume(scene, arguments.volume, labelmap=arguments.labelmap)
    curveNodes = [FileIO.readCurve(scene, path) for path in arguments.curve]
    parameters = FreeformSectionParameters(stepMm=arguments.step, interpolation=arguments.interpolation,
                                           orientCurves=not arguments.no_orient, referenceU=arguments.reference,
                                           planeNormal_RAS=_planeNormal_RAS(arguments.plane_normal),
                                           bandMm=arguments.band, **_slabParameters(arguments))
    result = CurvedSectionsLogic(scene).computeFreeformSection(volumeNode, curveNodes, parameters)
    report = writeSectionFolder(arguments.out, result, {"inputs": {"volume": arguments.volume,
                                                                    "curves": list(arguments.curve)}},
                                 overwrite=arguments.overwrite)
    for warning in report["warnings"]:
        sys.stderr.write(f"curved-sections: warning: {warning}\n")
    sys.stdout.write(f"free-form section: {report['curveCount']} curves, {report['surfaceAreaMm2']:.0f} mm2, "
                     f"flattened {report['imageSize'][0]} x {report['imageSize'][1]} pixels -> {arguments.out}\n")
    return report


def runDemo(arguments) -> None:
    from .Demo import runDemo as demo

    demo(arguments.out, spacingMm=arguments.spacing, overwrite=arguments.overwrite)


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


def main(argv=None) -> int:
    arguments = buildParser().parse_args(argv)
    level = logging.DEBUG if arguments.debug else logging.INFO if arguments.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s")
    if not arguments.debug:
        _quietVtk()
    outDir = getattr(arguments, "out", None)
    outDirExisted = outDir is not None and os.path.exists(outDir)
    try:
        {"ruled": runRuled, "freeform": runFreeform, "demo": runDemo}[arguments.command](arguments)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
