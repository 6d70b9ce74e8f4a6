"""What the web page drives, on MRML nodes only: the curve list, the parameters, live recomputation.

The controller owns the boundary curves (markups curve nodes placed by clicking on Slicer's slice
views), the section parameters and the output nodes, and recomputes the section through the same
SectionLogic the Slicer module uses whenever a curve or a parameter changes. Changes are
coalesced: the first change schedules one update after delaySeconds, later changes until then ride
along, so dragging a control point recomputes at most once per delay plus computing time.

No trame here: the page (App.py) calls these methods and renders status(); tests drive it headless.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import re
import time

import numpy as np
import slicer

from CurvedSectionsLib.geometry import Mapping
from CurvedSectionsLib.mrml import Measurement
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib import Request
from CurvedSectionsLib.AutoUpdate import AutoUpdatePolicy
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters, SectionOutputs
from CurvedSectionsLib.files.Outputs import RAS_TO_LPS
from CurvedSectionsWeb import Saving
from CurvedSectionsWeb.Curves import CURVE_COLORS, CURVE_TUBE_DIAMETER_MM, CurveListMixin  # noqa: F401

SECTION_TYPES = tuple(Request.SECTION_TYPES)
INTERPOLATIONS = Request.INTERPOLATION_MODES
SLAB_MODES = Request.SLAB_MODES
# Plane orientations offered for free-form flattening (Request.WEB_PLANE_ORIENTATIONS): the planes' normal, RAS;
# "automatic" lets the library choose (the planes that show the most surface), "custom" takes
# WebParameters.planeNormal_RAS. "auto", the page's former word for automatic, is still read.
PLANE_ORIENTATIONS = {name: Request.PLANE_AXIS_NORMALS_RAS.get(name) for name in Request.WEB_PLANE_ORIENTATIONS}
# The auto-update policy (AutoUpdate.AutoUpdatePolicy, the module's): the first change starts a timer of this
# delay, later changes ride along (maxWaitMs 0), so that a drag recomputes at most once per delay plus computing
# time; the page always follows a drag (its previews are coarse): no section is too slow for that.
UPDATE_DELAY_SECONDS = 0.03
# While a control point is dragged, free-form sections are previews (FreeformSectionParameters.preview) at this
# step at least; the full section follows when the drag ends.
INTERACTIVE_FREEFORM_STEP_MM = 2.0
PICK_NODE_NAME = "Flattened image pick"

INFO, SUCCESS, WARNING, ERROR = "info", "success", "warning", "error"


@dataclasses.dataclass
class Message:
    level: str  # info | success | warning | error (vuetify alert types)
    text: str


@dataclasses.dataclass
class WebParameters:
    """Everything the side panel sets; turned into the library's parameter objects."""

    sectionType: str = "ruled"  # a key of Request.SECTION_TYPES
    rotationDeg: float = Request.default("rotationDeg")
    halfWidthMm: float = Request.default("halfWidthMm")
    stepMm: float = Request.default("stepMm")
    interpolation: str = Request.default("interpolation")
    slabMode: str = Request.default("slabMode")
    slabThicknessMm: float = Request.default("slabThicknessMm")
    referenceU: float = Request.default("referenceU")
    planeOrientation: str = Request.default("planeOrientation")  # a key of PLANE_ORIENTATIONS
    planeNormal_RAS: tuple = (0.0, 0.0, 1.0)  # the normal when planeOrientation is "custom"
    orientCurves: bool = Request.default("orientCurves")

    def sectionParameters(self, sectionType: str | None = None):
        """The library's parameters of the section type (default: the one chosen on the page)."""
        values = {field.name: getattr(self, field.name) for field in dataclasses.fields(self)}
        values["planeNormal_RAS"] = (tuple(self.planeNormal_RAS) if self.planeOrientation == "custom"
                                     else PLANE_ORIENTATIONS[self.planeOrientation])
        return Request.sectionParameters(sectionType or self.sectionType, values)

    def ruledParameters(self) -> RuledSectionParameters:
        return self.sectionParameters(Request.RULED)

    def freeformParameters(self) -> FreeformSectionParameters:
        return self.sectionParameters(Request.FREEFORM)


# The page's controls of Request parameters (their labels name them in messages), and the choices offered.
_NUMBER_PARAMETERS = tuple(spec.name for spec in Request.PARAMETERS
                           if spec.webControl and spec.choices is None and spec.kind in (int, float))
# What the page calls the fields in messages (never the internal names): Request's labels, and the others.
_FIELD_LABELS = {**{spec.name: spec.label.lower() for spec in Request.PARAMETERS},
                 "sectionType": "section type", "planeOrientation": "distances kept along planes",
                 "planeNormal_RAS": "plane normal", "preview": "preview", "previewDistortion": "preview distortion"}
_CHOICES = {"sectionType": SECTION_TYPES, "interpolation": INTERPOLATIONS, "slabMode": SLAB_MODES,
            "planeOrientation": tuple(PLANE_ORIENTATIONS)}

_INTERNAL_NAME = re.compile(r"\b(" + "|".join(sorted(_FIELD_LABELS, key=len, reverse=True)) + r")\b")


def parseParameter(name: str, value):
    """A value from the page (numbers may come as text) checked and converted (Request.checkValue, with the page's
    labels); raises CurvedSectionsError."""
    if name == "planeOrientation":
        value = Request.PLANE_ORIENTATION_ALIASES.get(value, value)
    if name in _CHOICES:
        if value not in _CHOICES[name]:
            label = Request.parameter(name).label if name != "sectionType" else "Section type"
            raise CurvedSectionsError(f"{label} must be one of {', '.join(_CHOICES[name])}; got {value!r}")
        return value
    if name == "orientCurves":
        return bool(value)
    if name == "planeNormal_RAS":
        if isinstance(value, str):
            value = [part for part in value.replace(",", " ").split() if part]
        try:
            normal = tuple(float(component) for component in value)
        except (TypeError, ValueError):
            normal = ()
        if len(normal) != 3 or not all(map(math.isfinite, normal)) or not any(normal):
            raise CurvedSectionsError(f"the plane normal needs three numbers x, y, z (RAS), not all 0; got {value!r}")
        return Request.checkPlaneNormal(normal, "Plane normal")
    if name not in _NUMBER_PARAMETERS:
        raise CurvedSectionsError(f"unknown parameter {name!r}")
    spec = Request.parameter(name)
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise CurvedSectionsError(f"{spec.label} must be {spec.describe()}; got {value!r}") from None
    return Request.checkValue(name, number)


def readableMessage(text: str) -> str:
    """A library message as the page says it: internal field names (stepMm) become the page's labels (step)."""
    return _INTERNAL_NAME.sub(lambda match: _FIELD_LABELS[match.group(0)], text)


def parameterApplies(name: str, values: dict) -> bool:
    """The parameter counts with these (page) values: the page shows its field. Choices always count."""
    sectionType = values.get("sectionType")
    if name in ("rotationDeg", "halfWidthMm"):
        return sectionType == "ruled"
    if name in ("referenceU", "planeOrientation"):
        return sectionType == "freeform"
    if name == "planeNormal_RAS":
        return sectionType == "freeform" and values.get("planeOrientation") == "custom"
    if name == "slabThicknessMm":
        return values.get("slabMode") != "none"
    return True


def _defaultSchedule(delaySeconds: float, callback):
    """callback after delaySeconds on the running asyncio loop (trame's), or at once without one."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        callback()
        return None
    return loop.call_later(delaySeconds, callback)


def _nodeInfo(node) -> dict | None:
    return None if node is None else {"id": node.GetID(), "name": node.GetName()}


class SectionController(CurveListMixin):
    """Curves, parameters and outputs of one web session's section, recomputed live."""

    def __init__(self, scene, volumeNode, schedule=None, delaySeconds: float = UPDATE_DELAY_SECONDS,
                 patientViewGroup: int = WidgetSupport.PATIENT_VIEW_GROUP):
        if volumeNode is None:
            raise CurvedSectionsError("no volume given")
        self.scene = scene
        self.volumeNode = volumeNode
        self.logic = SectionLogic(scene)
        self.parameters = WebParameters()
        self.curveNodes: list = []
        self.activeCurveNode = None
        self.patientViewNodeIds: list[str] = []
        self.patientViewGroup = patientViewGroup
        self.delaySeconds = delaySeconds
        self.message = Message(INFO, "Press New curve, then click on a slice view to place the curve's points.")
        self.listeners: list = []  # callables(controller), called after every update
        self.computeCount = 0
        # The page shows the distortion overlay: previews while dragging then compute the distortion map too
        self.distortionOverlayShown = False
        self.lastComputeSeconds: float | None = None
        self.lastLatencySeconds: float | None = None  # from the first change to the outputs updated
        self.lastUpdateEpochSeconds: float | None = None  # wall clock when the outputs were last updated
        self.pickedPoint_RAS: np.ndarray | None = None
        self._schedule = schedule or _defaultSchedule
        # The module's auto-update policy, at the page's delay; the page always follows a drag (slowSeconds inf).
        delayMs = int(round(delaySeconds * 1000))
        self.autoUpdatePolicy = AutoUpdatePolicy(delayMs=delayMs, dragDelayMs=delayMs, maxWaitMs=0,
                                                 slowSeconds=math.inf)
        self._pendingHandle = None
        self._firstChangeTime: float | None = None
        self._observations: dict = {}
        self._outputs = {sectionType: SectionOutputs() for sectionType in SECTION_TYPES}
        self._results = {sectionType: None for sectionType in SECTION_TYPES}
        self._current = {sectionType: False for sectionType in SECTION_TYPES}  # last update succeeded
        self._curveCount = 0
        self._pickNode = None
        self._parameterProblems = False
        self._preview = {sectionType: False for sectionType in SECTION_TYPES}  # computed at the preview step

    # --- Views ---------------------------------------------------------------------------

    def setPatientViewNodeIds(self, viewNodeIds) -> None:
        """The views in patient space (slices and 3D): curves, surfaces and the pick show only there,
        not in the flattened image's view."""
        self.patientViewNodeIds = list(viewNodeIds)
        nodes = list(self.curveNodes) + [self._pickNode]
        nodes += [outputs.surfaceModelNode for outputs in self._outputs.values()]
        for node in nodes:
            self._restrictToPatientViews(node)

    def _restrictToPatientViews(self, node) -> None:
        if node is None or not self.patientViewNodeIds:
            return
        for index in range(node.GetNumberOfDisplayNodes()):
            displayNode = node.GetNthDisplayNode(index)
            if displayNode is not None:
                displayNode.SetViewNodeIDs(self.patientViewNodeIds)

    # --- Parameters ----------------------------------------------------------------------

    def setParameters(self, **values) -> None:
        """Sets parameters from the page; a bad value leaves that parameter as it was and says why. A bad value
        of a field the page does not show (a custom normal once the orientation is automatic) blocks nothing."""
        problems, changed = [], False
        for name, value in values.items():
            try:
                parsed = parseParameter(name, value)
            except CurvedSectionsError as error:
                if parameterApplies(name, {**dataclasses.asdict(self.parameters), **values}):
                    problems.append(str(error))
                continue
            if parsed != getattr(self.parameters, name):
                setattr(self.parameters, name, parsed)
                changed = True
        if problems:
            self._parameterProblems = True
            self.message = Message(ERROR, readableMessage("; ".join(problems)))
            # told from the event loop, as updates are: the page's state changes inside its own change callback
            # (where setParameters is called) do not reach the browser
            self._schedule(0.0, self._notify)
        elif changed or self._parameterProblems:
            self._parameterProblems = False  # the message of the bad value goes with the next update
            self.requestUpdate()

    # --- Updates -------------------------------------------------------------------------

    def requestUpdate(self) -> None:
        """Something changed: the auto-update policy says whether to (re)start the timer (the first change does;
        later ones ride along: coalescing)."""
        if self._firstChangeTime is None:
            self._firstChangeTime = time.perf_counter()
        if self.autoUpdatePolicy.inputChanged(timerActive=self._pendingHandle is not None):
            self._startTimer()

    def _startTimer(self) -> None:
        if self._pendingHandle not in (None, True):
            self._pendingHandle.cancel()
        self._pendingHandle = True  # set before scheduling: a scheduler may call back at once
        handle = self._schedule(self.autoUpdatePolicy.timerDelayMs / 1000.0, self._runScheduledUpdate)
        if self._pendingHandle is True:
            self._pendingHandle = handle

    def _runScheduledUpdate(self) -> None:
        self._pendingHandle = None
        self.update()

    @property
    def updatePending(self) -> bool:
        return self._pendingHandle is not None

    def update(self) -> None:
        """Recomputes the section of the current type now; the outcome is in message and status()."""
        if self._pendingHandle not in (None, True):
            self._pendingHandle.cancel()
        self._pendingHandle = None
        changedAt = self._firstChangeTime or time.perf_counter()
        self._firstChangeTime = None
        sectionType = self.parameters.sectionType
        startTime = time.perf_counter()
        self._preview[sectionType] = False
        previews = hasattr(Request.sectionType(sectionType).parametersClass, "preview")
        self.autoUpdatePolicy.started(preview=self.dragging and previews)
        try:
            result = self._compute(sectionType)
        except CurvedSectionsError as error:
            self._current[sectionType] = False
            self.message = Message(WARNING, self._withStaleNote(readableMessage(str(error)), sectionType))
        except Exception as error:  # shown in the page too, not only in the server's log
            logging.exception("CurvedSections web: computing the %s section failed", sectionType)
            self._current[sectionType] = False
            self.message = Message(ERROR, self._withStaleNote(f"internal error: {type(error).__name__}: {error}",
                                                              sectionType))
        else:
            self._results[sectionType] = result
            self._outputs[sectionType] = result.outputs
            self._current[sectionType] = not self._preview[sectionType]
            self._configureOutputDisplays(result.outputs)
            if self._parameterProblems and self.message.level == ERROR:
                pass  # a field still holds a bad value: its message stays until it is corrected
            else:
                self.message = self._resultMessage(result)
            if self._preview[sectionType] and self.message.level != ERROR:
                self.message = Message(INFO, f"{self.message.text} (a {result.parameters.stepMm:g} mm preview while "
                                             "a point is dragged)")
            self.computeCount += 1
            self.lastComputeSeconds = time.perf_counter() - startTime
            self.lastLatencySeconds = time.perf_counter() - changedAt
            self.lastUpdateEpochSeconds = time.time()
        self.autoUpdatePolicy.finished(time.perf_counter() - startTime)
        self._showOutputsOf(sectionType)
        self._notify()

    def _compute(self, sectionType: str):
        kind = Request.sectionType(sectionType)
        curves = self._curvesOf(sectionType)
        if not curves:
            raise CurvedSectionsError("no curve yet: press New curve, then click on a slice view to place "
                                      "at least 2 points")
        if len(curves) < kind.minimumCurves:
            name = kind.label.split(":")[0].lower()
            raise CurvedSectionsError(f"a {name} section needs at least {kind.minimumCurves} "
                                      f"curves, there {'is' if len(curves) == 1 else 'are'} {len(curves)}: press New "
                                      "curve to add one")
        parameters = self.parameters.sectionParameters(sectionType)
        self._preview[sectionType] = self.dragging and hasattr(parameters, "preview")
        if self._preview[sectionType]:  # the library's preview, at a coarser step too where the step is finer
            parameters.preview = True
            parameters.previewDistortion = bool(self.distortionOverlayShown)
            parameters.stepMm = max(parameters.stepMm, INTERACTIVE_FREEFORM_STEP_MM)
        return self.logic.computeSection(sectionType, self.volumeNode, curves, parameters,  # the one dispatch
                                         self._outputs[sectionType])

    def _withStaleNote(self, text: str, sectionType: str) -> str:
        if self._results[sectionType] is not None:
            return f"{text}. The views show the last section that could be computed."
        return text

    def _resultMessage(self, result) -> Message:
        inside = int(np.count_nonzero(result.insideMask))
        total = int(result.insideMask.size)
        columns, rows = result.image.shape[1], result.image.shape[0]
        text = f"{result.sectionType} section: {columns} x {rows} pixels in {result.seconds * 1000:.0f} ms"
        if hasattr(result, "coverage"):  # free-form: the share of the surface shown (a warning below 90%)
            text += f", coverage {result.coverage:.0%}"
        warnings = list(getattr(result, "warnings", []))
        if inside < 0.5 * total and result.sectionType == "ruled":
            warnings.append(f"{100.0 * (total - inside) / total:.0f}% of the image lies outside the volume")
        if warnings:
            return Message(WARNING, text + "; " + "; ".join(warnings))
        return Message(SUCCESS, text)

    def _configureOutputDisplays(self, outputs: SectionOutputs) -> None:
        surface = outputs.surfaceModelNode
        if surface is not None:
            if surface.GetDisplayNode() is None:
                surface.CreateDefaultDisplayNodes()
            displayNode = surface.GetDisplayNode()
            displayNode.SetBackfaceCulling(0)
            displayNode.SetVisibility2D(True)
            self._restrictToPatientViews(surface)

    def _showOutputsOf(self, sectionType: str) -> None:
        for otherType, outputs in self._outputs.items():
            surface = outputs.surfaceModelNode
            if surface is not None and surface.GetDisplayNode() is not None:
                surface.GetDisplayNode().SetVisibility(otherType == sectionType)

    def currentOutputs(self) -> SectionOutputs:
        return self._outputs[self.parameters.sectionType]

    def currentResult(self):
        return self._results[self.parameters.sectionType]

    def isCurrent(self) -> bool:
        """The outputs shown belong to the curves and parameters as they are now."""
        return self._current[self.parameters.sectionType] and not self.updatePending

    def _notify(self) -> None:
        for listener in list(self.listeners):
            try:
                listener(self)
            except Exception:
                logging.exception("CurvedSections web: a page update failed")

    # --- The flattened image back to the patient -----------------------------------------

    def _flattenedNode(self):
        flattenedNode = self.currentOutputs().flattenedVolumeNode
        if flattenedNode is None or flattenedNode.GetImageData() is None:
            raise CurvedSectionsError("there is no flattened image yet")
        return flattenedNode

    def jumpToFlattenedPosition(self, position_Flattened) -> np.ndarray:
        """A click on the flattened view (a position in the flattened volume's frame, as the Slicer widget
        reads it): moves the patient slice views to its 3D point, and returns the point."""
        pick = WidgetSupport.flattenedPointToPatient(self._flattenedNode(), position_Flattened)
        return self._jumpTo(pick.pixel_IJ, pick.point_RAS)

    def jumpToFlattenedPixel(self, i: float, j: float) -> np.ndarray:
        """Moves the patient slice views to the 3D point of pixel (i, j) of the flattened image; returns it."""
        point = Mapping.pixelToPoint(Measurement.flattenedMapping(self._flattenedNode()), np.array([i, j], dtype=float))
        return self._jumpTo((i, j), point if np.all(np.isfinite(point)) else None)

    def _jumpTo(self, pixel_IJ, point_RAS) -> np.ndarray:
        i, j = (float(value) for value in pixel_IJ)
        if point_RAS is None:
            raise CurvedSectionsError(f"pixel ({i:.1f}, {j:.1f}) of the flattened image has no 3D point: "
                                      "it is off the surface")
        point = np.asarray(point_RAS, dtype=float)
        slicer.vtkMRMLSliceNode.JumpAllSlices(self.scene, float(point[0]), float(point[1]), float(point[2]),
                                              slicer.vtkMRMLSliceNode.DefaultJumpSlice, self.patientViewGroup)
        self._showPick(point)
        self.pickedPoint_RAS = point
        self.message = Message(INFO, f"flattened pixel ({i:.1f}, {j:.1f}) is the patient point R {point[0]:.1f}, "
                                     f"A {point[1]:.1f}, S {point[2]:.1f} mm: the slice views show it")
        self._notify()
        return point

    def _showPick(self, point_RAS) -> None:
        if self._pickNode is None or self.scene.GetNodeByID(self._pickNode.GetID()) is None:
            self._pickNode = mrml.addNode(self.scene, "vtkMRMLMarkupsFiducialNode", PICK_NODE_NAME)
            self._pickNode.CreateDefaultDisplayNodes()
            displayNode = self._pickNode.GetDisplayNode()
            displayNode.SetSelectedColor(1.0, 1.0, 0.0)
            displayNode.SetPointLabelsVisibility(False)
            self._pickNode.SetLocked(True)
            self._restrictToPatientViews(self._pickNode)
        self._pickNode.RemoveAllControlPoints()
        self._pickNode.AddControlPoint(*[float(value) for value in point_RAS])

    # --- Saving --------------------------------------------------------------------------

    def outputsZip(self) -> tuple[str, bytes]:
        """(file name, zip bytes) of the current section's outputs as the command line writes them
        (Outputs.writeSectionFolder), with the curves as markups files."""
        sectionType = self.parameters.sectionType
        result = self._results[sectionType]
        if result is None:
            raise CurvedSectionsError("there is no section to save yet")
        if not self.isCurrent():
            raise CurvedSectionsError("the section shown is not up to date with the curves: fix the problem shown "
                                      "first")
        curveNodes = self._curvesOf(sectionType)
        return f"curved-section-{sectionType}.zip", Saving.sectionZip(result, self.volumeNode, curveNodes,
                                                                      self.parameters)

    def _curvesOf(self, sectionType: str) -> list:
        if Request.sectionType(sectionType).singleCurve:  # the active curve
            return [self.activeCurveNode] if self.activeCurveNode is not None else []
        return list(self.curveNodes)

    # --- Status --------------------------------------------------------------------------

    def curveList(self) -> list[dict]:
        curves = []
        for index, node in enumerate(self.curveNodes):
            color = node.GetDisplayNode().GetSelectedColor() if node.GetDisplayNode() else (1.0, 1.0, 1.0)
            defined = [list(node.GetNthControlPointPositionWorld(k)) for k in range(node.GetNumberOfControlPoints())
                       if node.GetNthControlPointPositionStatus(k) == slicer.vtkMRMLMarkupsNode.PositionDefined]
            curves.append({"id": node.GetID(), "name": node.GetName(), "index": index,
                           "color": "#%02x%02x%02x" % tuple(int(round(255 * c)) for c in color),
                           "active": node is self.activeCurveNode, "numberOfControlPoints": len(defined),
                           "controlPoints_RAS": defined})
        return curves

    def status(self) -> dict:
        """A JSON-able summary: what the page shows, and what tests check."""
        sectionType = self.parameters.sectionType
        outputs = self._outputs[sectionType]
        result = self._results[sectionType]
        section = None
        if result is not None:
            flattened = outputs.flattenedVolumeNode
            surface = outputs.surfaceModelNode
            polyData = surface.GetPolyData() if surface is not None else None
            summary = jsonSafe(result.summary())
            section = {
                "type": result.sectionType,
                "upToDate": self.isCurrent(),
                "preview": self._preview[sectionType],
                "imageSize": summary["imageSize"],
                "summary": summary,
                "insideFraction": float(np.count_nonzero(result.insideMask)) / max(1, result.insideMask.size),
                "flattenedVolume": None if flattened is None else {
                    **_nodeInfo(flattened), "dimensions": list(flattened.GetImageData().GetDimensions()),
                    "spacingMm": list(flattened.GetSpacing()),
                    "ijkToRas": mrml.ijkToRasMatrix(flattened).tolist()},
                "mappingVolume": _nodeInfo(outputs.mappingVolumeNode),
                "surfaceModel": None if surface is None else {
                    **_nodeInfo(surface), "numberOfPoints": polyData.GetNumberOfPoints() if polyData else 0,
                    "numberOfCells": polyData.GetNumberOfCells() if polyData else 0},
            }
        imageData = self.volumeNode.GetImageData()
        return {
            "volume": {**_nodeInfo(self.volumeNode), "dimensions": list(imageData.GetDimensions()),
                       "spacingMm": list(self.volumeNode.GetSpacing())},
            "sectionType": sectionType,
            "parameters": jsonSafe(dataclasses.asdict(self.parameters)),
            "curves": self.curveList(),
            "activeCurveId": self.activeCurveNode.GetID() if self.activeCurveNode is not None else None,
            "deletedCurveName": self.deletedCurve.name if getattr(self, "deletedCurve", None) else None,
            "placing": self.isPlacing(),
            "message": dataclasses.asdict(self.message),
            "section": section,
            "updatePending": self.updatePending,
            "dragging": self.dragging,
            "computeCount": self.computeCount,
            "lastComputeSeconds": self.lastComputeSeconds,
            "lastLatencySeconds": self.lastLatencySeconds,
            "lastUpdateEpochSeconds": self.lastUpdateEpochSeconds,
            "pickedPoint_RAS": None if self.pickedPoint_RAS is None else [float(v) for v in self.pickedPoint_RAS],
            "pickedPoint_LPS": None if self.pickedPoint_RAS is None else
            [float(v) + 0.0 for v in np.asarray(self.pickedPoint_RAS) * RAS_TO_LPS],
        }


def jsonSafe(value):
    """value with numpy scalars and arrays as plain Python numbers and lists (NaN as None)."""
    if isinstance(value, dict):
        return {str(key): jsonSafe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonSafe(item) for item in value]
    if isinstance(value, np.ndarray):
        return jsonSafe(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value
