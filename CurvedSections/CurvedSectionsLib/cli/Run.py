"""One section command run: reads the inputs, computes the section and writes its folder. Shared by the single
commands (Cli) and the batch (Batch), which both import it (and not each other)."""

from __future__ import annotations

from CurvedSectionsLib import Request
from CurvedSectionsLib.cli import CenterlineCommand, CrossSectionsCommand, Options
from CurvedSectionsLib.Errors import CurvedSectionsError

EXIT_BAD_INPUT = Options.EXIT_BAD_INPUT
EXIT_INTERNAL_ERROR = 1
EXIT_CASES_FAILED = 1  # batch: one or more cases failed; the others are done
EXIT_INTERRUPTED = 130  # Ctrl-C, as shells report SIGINT


def quietVtk() -> None:
    """MRML reports problems through VTK's logger; the CLI reports them itself, in one line."""
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()
    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)


def runSection(command: str, arguments, writeFolder: str | None = None) -> dict:
    """Reads the inputs, computes a section of type command (Request.SECTION_TYPES) and writes its folder;
    returns the report.

    arguments are resolved (Options.resolveSectionArguments); the files go into writeFolder (default
    arguments.out). Nothing is written on stdout: the batch runs many of these.
    """
    from CurvedSectionsLib.files import Inputs
    from CurvedSectionsLib.Logic import SectionLogic
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene
    from CurvedSectionsLib.files.Outputs import SCENE_FILE, prepareOutputFolder, sectionFileNames, writeSectionFolder

    if command == CrossSectionsCommand.COMMAND:
        return CrossSectionsCommand.runCrossSections(arguments, writeFolder)
    Options.requireArguments(arguments)
    kind = Request.sectionType(command)
    writeFolder = writeFolder or arguments.out
    prepareOutputFolder(writeFolder, sectionFileNames(command, arguments.format, arguments.scene),
                        overwrite=arguments.overwrite)  # fail before the work
    parameters = Options.sectionParameters(command, arguments)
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
    extra = {"inputs": inputs, "options": Options.optionValues(command, arguments), "configFile": arguments.config}
    extraWriters = {}
    if command == "ruled" and getattr(arguments, "rotations", None) is not None:  # rotations.nrrd
        CrossSectionsCommand.addRotationSeries(scene, volumeNode, curveNodes[0], parameters, arguments.rotations, extra,
                                               extraWriters)
    if arguments.scene:
        from CurvedSectionsLib.files import SceneBundle

        SceneBundle.addParameterNode(scene, result, volumeNode, curveNodes)
        extraWriters[SCENE_FILE] = lambda path: SceneBundle.writeSceneBundle(scene, path)
    return writeSectionFolder(writeFolder, result, extra, overwrite=arguments.overwrite,
                              imageFormat=arguments.format, extraWriters=extraWriters)
