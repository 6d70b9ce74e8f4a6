"""Writing a section's results into MRML output nodes (SectionLogic's part that touches the scene): the nodes
given or made anew, their display like the input volume's, the grid overlay, distortion map and curves of free-form
sections, and segmentations sampled as label maps. Runs only after every computation succeeded."""

from __future__ import annotations

import contextlib
import dataclasses
import json

import numpy as np
import slicer

from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.geometry.Distortion import DISTORTION_COMPONENTS
from CurvedSectionsLib.Errors import CurvedSectionsError

from CurvedSectionsLib.SectionResults import FreeformSectionResult, RuledSectionResult, SectionOutputs

PARAMETERS_ATTRIBUTE = "CurvedSections.Parameters"
SECTION_TYPE_ATTRIBUTE = mrml.SECTION_TYPE_ATTRIBUTE

# The class each given output node must have (and one it must not: a vector volume is a scalar volume).
_OUTPUT_CLASSES = {
    "surfaceModelNode": ("vtkMRMLModelNode", None),
    "curvesModelNode": ("vtkMRMLModelNode", None),
    "flattenedVolumeNode": ("vtkMRMLScalarVolumeNode", "vtkMRMLTensorVolumeNode"),
    "gridOverlayVolumeNode": ("vtkMRMLScalarVolumeNode", "vtkMRMLTensorVolumeNode"),
    "mappingVolumeNode": ("vtkMRMLVectorVolumeNode", None),
    "distortionVolumeNode": ("vtkMRMLVectorVolumeNode", None),
}
GRID_REFERENCE_ROLE = "CurvedSectionsGridOverlay"
DISTORTION_REFERENCE_ROLE = "CurvedSectionsDistortion"


# Marks a colour table that the export of a segmentation made and section outputs show with (its value:
# the segmentation's ID); later sections of a segmentation into the same outputs reuse it.
SEGMENTATION_COLOURS_ATTRIBUTE = "CurvedSections.SegmentationColours"


class OutputNodesMixin:
    """The output-node methods of SectionLogic (which holds self.scene)."""

    def _writeFreeformOutputs(self, result: FreeformSectionResult, volumeNode, baseName: str) -> None:
        with self._outputNodes(result.outputs, baseName) as ensure:
            labelmap = mrml.isLabelmap(volumeNode)
            flattened = ensure("flattenedVolumeNode",
                               mrml.outputVolumeClass(volumeNode), "flattened")
            mapping = ensure("mappingVolumeNode", "vtkMRMLVectorVolumeNode", "mapping")
            overlay = ensure("gridOverlayVolumeNode", "vtkMRMLLabelMapVolumeNode", "flattening grid")
            # a preview leaves the distortion node (if any) to the full section that follows it
            distortion = (ensure("distortionVolumeNode", "vtkMRMLVectorVolumeNode", "distortion")
                          if result.distortion is not None else None)
            surface = ensure("surfaceModelNode", "vtkMRMLModelNode", "free-form surface")
            ijkToRas = result.imageIjkToRas
            # The nodes share the result's arrays, as the ruled section's do (no copies: each update makes new
            # ones; the distortion map is converted to float32 once, into the node's own array).
            mrml.updateVolumeNodeSharingArray(flattened, result.image[np.newaxis], ijkToRas)
            mrml.updateVolumeNodeSharingArray(mapping, result.mapping_RAS[np.newaxis], ijkToRas)
            mrml.updateVolumeNodeSharingArray(overlay, result.gridLabels[np.newaxis], ijkToRas)
            if distortion is not None:
                mrml.updateVolumeNodeSharingArray(distortion, result.distortion[np.newaxis].astype(np.float32),
                                                  ijkToRas)
                distortion.SetAttribute("CurvedSections.Components", ",".join(DISTORTION_COMPONENTS))
                flattened.SetNodeReferenceID(DISTORTION_REFERENCE_ROLE, distortion.GetID())
            mapping.SetHideFromEditors(True)
            flattened.SetNodeReferenceID(mrml.MAPPING_REFERENCE_ROLE, mapping.GetID())
            flattened.SetNodeReferenceID(GRID_REFERENCE_ROLE, overlay.GetID())
            flattened.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(dataclasses.asdict(result.parameters)))
            flattened.SetAttribute(SECTION_TYPE_ATTRIBUTE, result.sectionType)
            colorNodeId = self._showLikeInput(flattened, volumeNode, result.window, result.level)
            if overlay.GetDisplayNode() is None:
                overlay.CreateDefaultDisplayNodes()
            grid = result.grid
            # The mesh shares the grid's points and the texture, which the surface cache keeps unchanged.
            mrml.updateSurfaceModelNode(surface, grid.points_RAS, np.ones(grid.shape, bool), result.texture,
                                        result.window, result.level, colorNodeId, copy=False)
            if result.parameters.includeCurvesModel:
                curvesModel = ensure("curvesModelNode", "vtkMRMLModelNode", "free-form curves")
                mrml.updatePolylinesModelNode(curvesModel, self._boundaryAndSideCurves(result))

    @staticmethod
    def _boundaryAndSideCurves(result: FreeformSectionResult) -> list:
        points = result.grid.points_RAS
        return [points[row] for row in result.grid.curveRows] + [points[:, 0], points[:, -1]]

    @staticmethod
    def _showLikeInput(outputVolumeNode, volumeNode, window: float, level: float):
        """Grey with the input's window/level, or the input's colour table for label maps."""
        if mrml.isLabelmap(volumeNode):
            mrml.setLabelDisplay(outputVolumeNode, volumeNode)
            return volumeNode.GetDisplayNode().GetColorNodeID() if volumeNode.GetDisplayNode() else None
        if mrml.isColorVolume(volumeNode):
            if outputVolumeNode.GetDisplayNode() is None:
                outputVolumeNode.CreateDefaultDisplayNodes()
            return None
        mrml.setGreyDisplay(outputVolumeNode, window, level)
        return None

    @contextlib.contextmanager
    def _segmentationAsLabelmap(self, segmentationNode, outputs: SectionOutputs | None = None):
        """A segmentation as a temporary label map (segment k has label k + 1), removed afterwards with the
        display node the export made for it; yields (label map, keepOneColourTable).

        The export also makes a colour table, which the outputs of a section that succeeds show with.
        keepOneColourTable(result) (call it on the result before returning it) keeps one such table per
        outputs: when the outputs already show with one from an earlier section of a segmentation, the new
        table's colours are copied into it and the new one goes, so that repeated updates add no node.
        When the section fails or is cancelled, every node the export made goes.
        """
        nodes = self.scene.GetNodes()
        knownIds = {nodes.GetItemAsObject(index).GetID() for index in range(nodes.GetNumberOfItems())}
        previousColourNode = None
        flattened = outputs.flattenedVolumeNode if outputs is not None else None
        if flattened is not None and flattened.GetDisplayNode() is not None:
            candidate = flattened.GetDisplayNode().GetColorNode()
            if candidate is not None and candidate.GetAttribute(SEGMENTATION_COLOURS_ATTRIBUTE):
                previousColourNode = candidate
        labelmapNode = mrml.addNode(self.scene, "vtkMRMLLabelMapVolumeNode", f"{mrml.nodeName(segmentationNode)} labels")

        def madeByTheExport():
            displayNodes = [labelmapNode.GetNthDisplayNode(index)
                            for index in range(labelmapNode.GetNumberOfDisplayNodes())]
            colourNodes = [node.GetColorNode() for node in displayNodes if node is not None]
            isNew = [node is not None and node.GetScene() is self.scene and node.GetID() not in knownIds
                     for node in displayNodes + colourNodes]
            return ([node for node, new in zip(displayNodes, isNew) if new],
                    [node for node, new in zip(colourNodes, isNew[len(displayNodes):]) if new])

        def keepOneColourTable(result):
            _, colourNodes = madeByTheExport()
            for colourNode in colourNodes:
                colourNode.SetAttribute(SEGMENTATION_COLOURS_ATTRIBUTE, segmentationNode.GetID())
                if previousColourNode is None or previousColourNode.GetScene() is not self.scene:
                    continue
                previousColourNode.Copy(colourNode)  # its colours (CopyContent leaves the table out), not its ID
                for node in (getattr(result.outputs, field.name) for field in dataclasses.fields(result.outputs)):
                    for index in range(node.GetNumberOfDisplayNodes() if node is not None else 0):
                        display = node.GetNthDisplayNode(index)
                        if display is not None and display.GetColorNodeID() == colourNode.GetID():
                            display.SetAndObserveColorNodeID(previousColourNode.GetID())
                self.scene.RemoveNode(colourNode)
            return result

        try:
            exported = slicer.vtkSlicerSegmentationsModuleLogic.ExportAllSegmentsToLabelmapNode(
                segmentationNode, labelmapNode, 0)
            if not exported or labelmapNode.GetImageData() is None:
                raise CurvedSectionsError(f"segmentation {mrml.nodeName(segmentationNode)} could not be exported "
                                          "to a label map (is it empty?)")
            yield labelmapNode, keepOneColourTable
        except BaseException:
            displayNodes, colourNodes = madeByTheExport()
            for node in displayNodes + colourNodes:
                self.scene.RemoveNode(node)
            raise
        else:
            for node in madeByTheExport()[0]:
                self.scene.RemoveNode(node)
        finally:
            self.scene.RemoveNode(labelmapNode)

    @contextlib.contextmanager
    def _outputNodes(self, outputs: SectionOutputs, baseName: str):
        """Yields ensure(field, className, suffix): the given output node or a new one; new ones are
        removed again if anything fails."""
        created = []

        def ensure(fieldName: str, className: str, suffix: str):
            if getattr(outputs, fieldName) is None:
                node = mrml.addNode(self.scene, className, f"{baseName} {suffix}")
                created.append(node)
                setattr(outputs, fieldName, node)
            return getattr(outputs, fieldName)

        try:
            yield ensure
        except Exception:
            for node in created:
                self.scene.RemoveNode(node)
            raise

    def _checkOutputsAreNotInputs(self, outputs: SectionOutputs, *inputNodes) -> None:
        """Given outputs must be nodes of this scene, of the class they are filled as, each used once and
        none an input: checked before anything is touched, so that no output is half written."""
        seen = {}
        for field in dataclasses.fields(outputs):
            node = getattr(outputs, field.name)
            if node is None:
                continue
            if any(node is inputNode for inputNode in inputNodes):
                raise CurvedSectionsError(f"output {field.name} is the input node {mrml.nodeName(node)}; "
                                          "inputs are never overwritten")
            className, excludedClass = _OUTPUT_CLASSES.get(field.name, ("vtkMRMLNode", None))
            if field.name == "flattenedVolumeNode" and inputNodes and inputNodes[0] is not None \
                    and hasattr(inputNodes[0], "IsA") and mrml.isColorVolume(inputNodes[0]):
                className, excludedClass = "vtkMRMLVectorVolumeNode", None  # a colour image, as made the first time
            if not hasattr(node, "IsA") or not node.IsA(className) or (excludedClass and node.IsA(excludedClass)):
                kind = node.GetClassName() if hasattr(node, "GetClassName") else type(node).__name__
                raise CurvedSectionsError(f"output {field.name} is a {kind}; a {className} is needed")
            if node.GetScene() is not self.scene:
                raise CurvedSectionsError(f"output {field.name} ({mrml.nodeName(node)}) is not a node of this scene")
            if id(node) in seen:
                raise CurvedSectionsError(f"outputs {seen[id(node)]} and {field.name} are the same node "
                                          f"{mrml.nodeName(node)}")
            seen[id(node)] = field.name

    def _writeOutputs(self, result: RuledSectionResult, volumeNode, curveNode) -> None:
        """Creates missing output nodes and fills all of them; removes the new ones on failure."""
        grid = result.grid
        # The mesh's points, before any node is touched: on the surface, points_RAS itself; with a rotated ruling,
        # clamped to the surface's edge, in memory of former meshes where no mesh uses it anymore.
        points_RAS = grid.surfacePointsClamped_RAS(
            None if grid.onSurface.all() else mrml.meshBuffer(grid.points_RAS.shape, np.float64))
        with self._outputNodes(result.outputs, mrml.nodeName(curveNode)) as ensure:
            flattened = ensure("flattenedVolumeNode", mrml.outputVolumeClass(volumeNode), "flattened")
            mapping = ensure("mappingVolumeNode", "vtkMRMLVectorVolumeNode", "mapping")
            surface = ensure("surfaceModelNode", "vtkMRMLModelNode", "surface")
            ijkToRas = result.imageIjkToRas
            # The nodes share the result's arrays (no copies; each run makes new arrays).
            mrml.updateVolumeNodeSharingArray(flattened, result.image[np.newaxis], ijkToRas)
            mrml.updateVolumeNodeSharingArray(mapping, result.mapping_RAS[np.newaxis], ijkToRas)
            mapping.SetHideFromEditors(True)  # an internal companion of the flattened volume
            flattened.SetNodeReferenceID(mrml.MAPPING_REFERENCE_ROLE, mapping.GetID())
            flattened.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(dataclasses.asdict(result.parameters)))
            flattened.SetAttribute(SECTION_TYPE_ATTRIBUTE, result.sectionType)
            colorNodeId = self._showLikeInput(flattened, volumeNode, result.window, result.level)
            mrml.updateSurfaceModelNode(surface, points_RAS, result.grid.onSurface, result.image, result.window,
                                        result.level, colorNodeId, copy=False)
