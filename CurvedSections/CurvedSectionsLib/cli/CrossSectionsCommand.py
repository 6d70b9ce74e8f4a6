"""`curved-sections cross-sections` and `ruled --rotations N`: the command line of cross-sections along a curve (the
straightened volume, with lumen measures) and of rotational series of ruled sections.

  curved-sections cross-sections --volume FILE --curve FILE [--spacing MM] [--size MM] [--step MM]
        [--interpolation nearest|linear|cubic] [--segmentation FILE[:LABEL] | --lumen-threshold HU] --out DIR
        [--config FILE] [--series-uid UID] [--curve-coordinates LPS|RAS] [--overwrite]
  curved-sections ruled ... --rotations N      (adds rotations.nrrd: N ruled sections over 180 degrees, and
                                               rotations-mapping.nrrd: the LPS point of each of their pixels)

Options builds its parser (CrossSectionsOptions) and resolves its options as a section command's, and
Run.runSection hands it to runCrossSections. Only argparse is imported here at first: --help stays fast.
"""

from __future__ import annotations

import argparse
import os
import sys

from CurvedSectionsLib.Errors import CurvedSectionsError

from CurvedSectionsLib.cli.CrossSectionsOptions import COMMAND, HELP, addArguments, addRotationsArgument  # noqa: F401


def splitSegmentation(text: str) -> tuple[str, int | None]:
    """FILE[:LABEL] -> (FILE, LABEL or None). A suffix after the last ':' is a label only if it is an integer."""
    path, separator, label = text.rpartition(":")
    if separator and path and label.strip().lstrip("+").isdigit():
        value = int(label)
        if value <= 0:
            raise CurvedSectionsError(f"--segmentation {text}: the label must be > 0")
        return path, value
    return text, None


def fileNames(arguments) -> tuple:
    """The files a cross-sections command writes with these (resolved) arguments."""
    from CurvedSectionsLib.files.CrossSectionOutputs import crossSectionFileNames

    return crossSectionFileNames(bool(arguments.segmentation) or arguments.lumen_threshold is not None)


def missingInput(arguments) -> str | None:
    """The segmentation file, when it is not there (for the batch, before it starts)."""
    if arguments.segmentation:
        path, _ = splitSegmentation(arguments.segmentation)
        if not os.path.exists(path):
            return f"segmentation file not found: {path}"
    return None


def runCrossSections(arguments, writeFolder: str | None = None, sourceState: dict | None = None) -> dict:
    """Reads the inputs, computes the cross-sections and writes their folder; returns the report (nothing on stdout).

    sourceState (Run.computedFrom, taken before the files are read) goes into report.json as computedFrom: what a
    batch run with --resume compares to know whether the case must be computed again.
    """
    from CurvedSectionsLib.cli import Options
    from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic, CrossSectionParameters
    from CurvedSectionsLib.files import Inputs
    from CurvedSectionsLib.files.CrossSectionOutputs import writeCrossSectionFolder
    from CurvedSectionsLib.files.Outputs import prepareOutputFolder
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene

    Options.requireArguments(arguments)
    if arguments.segmentation and arguments.lumen_threshold is not None:
        raise CurvedSectionsError("give either --segmentation or --lumen-threshold, not both")
    writeFolder = writeFolder or arguments.out
    prepareOutputFolder(writeFolder, fileNames(arguments), overwrite=arguments.overwrite)  # fail before the work
    parameters = CrossSectionParameters(spacingMm=arguments.spacing, sizeMm=arguments.size, stepMm=arguments.step,
                                        interpolation=arguments.interpolation,
                                        lumenThresholdHu=arguments.lumen_threshold)
    segmentationPath = None
    if arguments.segmentation:
        segmentationPath, parameters.segmentationLabel = splitSegmentation(arguments.segmentation)
    parameters.validate()
    scene = createScene()
    volumeNode = Inputs.readVolume(scene, arguments.volume, seriesUid=arguments.series_uid)
    curveNode = Inputs.readCurve(scene, arguments.curve, arguments.curve_coordinates)
    Inputs.checkCurvesMeetVolume(volumeNode, [curveNode], [f"curve {arguments.curve}"])
    segmentationNode = (Inputs.readVolume(scene, segmentationPath, labelmap=True) if segmentationPath else None)
    result = CrossSectionLogic(scene).computeCrossSections(volumeNode, curveNode, parameters, segmentationNode)
    inputs = {"volume": arguments.volume, "curve": arguments.curve}
    if segmentationPath:
        inputs["segmentation"] = segmentationPath
    seriesUid = volumeNode.GetAttribute(Inputs.DICOM_SERIES_ATTRIBUTE)
    if seriesUid:
        inputs["dicomSeriesInstanceUid"] = seriesUid
    extra = {"inputs": inputs, "options": Options.optionValues(COMMAND, arguments), "configFile": arguments.config}
    if sourceState is not None:
        extra["computedFrom"] = sourceState
    return writeCrossSectionFolder(writeFolder, result, extra, overwrite=arguments.overwrite,
                                   volumeName=_displayName(arguments.volume), curveName=_displayName(arguments.curve))


def _displayName(path: str) -> str:
    name = os.path.basename(os.path.normpath(path))
    for suffix in (".nii.gz", ".mrk.json", ".nrrd.gz", ".nrrd", ".nii", ".mha", ".fcsv", ".csv", ".txt", ".json"):
        if name.lower().endswith(suffix):
            return name[:-len(suffix)]
    return name


def run(arguments, sourceState: dict | None = None) -> dict:
    report = runCrossSections(arguments, sourceState=sourceState)
    columns, rows, planes = report["imageSize"]
    line = (f"cross-sections: {planes} planes of {columns} x {rows} pixels along {report['curveLengthMm']:.1f} mm")
    lumen = report.get("lumen") or {}
    if "minAreaMm2" in lumen:
        line += (f", lumen area {lumen['minAreaMm2']:.1f} mm2 at {lumen['minAreaArcLengthMm']:.1f} mm to "
                 f"{lumen['maxAreaMm2']:.1f} mm2 at {lumen['maxAreaArcLengthMm']:.1f} mm")
    sys.stdout.write(f"{line} -> {arguments.out}\n")
    return report


def addRotationSeries(scene, volumeNode, curveNode, parameters, count: int, extra: dict, extraWriters: dict) -> None:
    """ruled --rotations N: computes the series, adds rotations.nrrd and rotations-mapping.nrrd to the writers and its
    rotations to the report."""
    from CurvedSectionsLib.CrossSectionLogic import CrossSectionLogic
    from CurvedSectionsLib.files.CrossSectionOutputs import (ROTATIONS_FILE, ROTATIONS_MAPPING_FILE,
                                                             rotationsMappingWriter, rotationsReport, rotationsWriter)

    series = CrossSectionLogic(scene).computeRotationSeries(volumeNode, curveNode, parameters, count)
    extraWriters[ROTATIONS_FILE] = rotationsWriter(series)
    extraWriters[ROTATIONS_MAPPING_FILE] = rotationsMappingWriter(series)
    extra["rotationSeries"] = rotationsReport(series)
