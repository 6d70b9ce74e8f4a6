"""The demo job: the project's own phantom, two ruled sections, and a scene that opens in Slicer.

DIR receives phantom.nrrd, aorta-curve.mrk.json and dental-curve.mrk.json (the inputs, so the
same sections can be recomputed with `curved-sections ruled` and `freeform`), aorta/ and dental/ (ruled
sections), aorta-tree/ (a free-form section through the arch and its branches, flattened; curves
arch, branches-lower and branches-upper), and CurvedSectionsDemo.mrml with its data in scene-data/.
"""

from __future__ import annotations

import logging
import os
import sys

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene, nodesByClass
from CurvedSectionsLib.files.Outputs import prepareOutputFolder, writeSectionFolder
from CurvedSectionsLib.Phantom import aortaTreeBoundaryCurves_RAS, makePhantom, phantomGridDimensions

DEMO_FILES = ("phantom.nrrd", "aorta-curve.mrk.json", "dental-curve.mrk.json", "arch-curve.mrk.json",
              "branches-lower-curve.mrk.json", "branches-upper-curve.mrk.json", "CurvedSectionsDemo.mrml")
TREE_CURVE_NAMES = ("arch", "branches-lower", "branches-upper")

# A panoramic view of the dental arch: a planar curve, so the default ruling is vertical (S).
DENTAL_PARAMETERS = RuledSectionParameters(halfWidthMm=20.0, stepMm=0.5, interpolation="cubic")
AORTA_PARAMETERS = RuledSectionParameters(halfWidthMm=40.0, stepMm=1.0, interpolation="linear")
TREE_PARAMETERS = FreeformSectionParameters(stepMm=0.5, interpolation="linear", includeCurvesModel=True)


def runDemo(outDir: str, spacingMm: float = 1.0, overwrite: bool = False) -> dict:
    """Builds the phantom, writes the inputs and both sections; returns the two reports."""
    phantomGridDimensions(spacingMm)  # a bad or too fine spacing is refused before any folder is made
    prepareOutputFolder(outDir, DEMO_FILES, overwrite)
    for sectionFolder in ("aorta", "dental", "aorta-tree"):
        prepareOutputFolder(os.path.join(outDir, sectionFolder), overwrite=overwrite)
    _say(f"Building the phantom ({spacingMm} mm voxels) ...")
    phantom = makePhantom(spacingMm=spacingMm)
    scene = createScene()
    volumeNode = addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "Phantom")
    aortaCurve = addCurve(scene, phantom.aortaControlPoints_RAS, "Aorta")
    dentalCurve = addCurve(scene, phantom.dentalArchControlPoints_RAS, "DentalArch")
    FileIO.writeImage(os.path.join(outDir, "phantom.nrrd"), phantom.array_KJI, phantom.ijkToRas)
    FileIO.writeCurve(os.path.join(outDir, "aorta-curve.mrk.json"), aortaCurve)
    FileIO.writeCurve(os.path.join(outDir, "dental-curve.mrk.json"), dentalCurve)

    logic = SectionLogic(scene)
    reports = {}
    for name, curveNode, parameters in (("aorta", aortaCurve, AORTA_PARAMETERS),
                                        ("dental", dentalCurve, DENTAL_PARAMETERS)):
        result = logic.computeRuledSection(volumeNode, curveNode, parameters)
        reports[name] = writeSectionFolder(os.path.join(outDir, name), result,
                                           {"inputs": {"volume": "phantom.nrrd", "curve": f"{name}-curve.mrk.json"}},
                                           overwrite=overwrite)
        columns, rows = reports[name]["imageSize"]
        _say(f"  {name}: {columns} x {rows} pixels, curve {reports[name]['curveLengthMm']:.1f} mm, "
             f"{result.seconds * 1000:.0f} ms -> {os.path.join(outDir, name)}")
    # A free-form section through the arch and its three branches (paper figure 8), flattened.
    treeCurves = []
    for name, points in zip(TREE_CURVE_NAMES, aortaTreeBoundaryCurves_RAS(phantom)):
        treeCurves.append(addCurve(scene, points, name))
        FileIO.writeCurve(os.path.join(outDir, f"{name}-curve.mrk.json"), treeCurves[-1])
    result = logic.computeFreeformSection(volumeNode, treeCurves, TREE_PARAMETERS)
    reports["aorta-tree"] = writeSectionFolder(
        os.path.join(outDir, "aorta-tree"), result,
        {"inputs": {"volume": "phantom.nrrd", "curves": [f"{name}-curve.mrk.json" for name in TREE_CURVE_NAMES]}},
        overwrite=overwrite)
    columns, rows = reports["aorta-tree"]["imageSize"]
    _say(f"  aorta-tree (free-form, 3 curves): {columns} x {rows} pixels, "
         f"{reports['aorta-tree']['surfaceAreaMm2']:.0f} mm2, {result.seconds * 1000:.0f} ms -> "
         f"{os.path.join(outDir, 'aorta-tree')}")
    scenePath = saveScene(scene, outDir, "CurvedSectionsDemo.mrml")
    _say(f"Scene for Slicer: {scenePath} (File > Add Data, or drag it onto Slicer)")
    return reports


def saveScene(scene, outDir: str, fileName: str) -> str:
    """Writes every storable node into outDir/scene-data and the scene file beside it."""
    # MRML resolves relative file names against the scene's root directory: work with absolute ones.
    outDir = os.path.abspath(outDir)
    dataDir = os.path.join(outDir, "scene-data")
    os.makedirs(dataDir, exist_ok=True)
    scene.SetRootDirectory(outDir)
    for node in _storableNodes(scene):
        storageNode = node.GetStorageNode()
        if storageNode is None:
            node.AddDefaultStorageNode()
            storageNode = node.GetStorageNode()
        if storageNode is None:
            continue
        extension = storageNode.GetDefaultWriteFileExtension()
        safeName = "".join(character if character.isalnum() or character in "-_" else "_"
                           for character in node.GetName())
        storageNode.SetFileName(os.path.join(dataDir, f"{safeName}.{extension}"))
        if not storageNode.WriteData(node):
            raise CurvedSectionsError(f"cannot write {node.GetName()} into {dataDir}")
    scenePath = os.path.join(outDir, fileName)
    scene.SetURL(scenePath)
    if not scene.Commit(scenePath):
        raise CurvedSectionsError(f"cannot write scene {scenePath}")
    return scenePath


def _storableNodes(scene):
    for node in nodesByClass(scene, "vtkMRMLStorableNode"):
        if node.GetSaveWithScene():
            yield node


def _say(message: str) -> None:
    logging.info(message)
    sys.stdout.write(message + "\n")
