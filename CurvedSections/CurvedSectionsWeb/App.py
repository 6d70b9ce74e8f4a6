"""The trame application: Slicer's views served by trame-slicer, the page's state, and its actions.

Three patient slice views (red, green, yellow; view group 0) and the 3D view show the volume, the
curves and the surface; the slice planes are shown in 3D and move with the slice views (Slicer's own
view logic). A fourth slice view (view group 1) shows the flattened image in its own frame; it has
its own interaction node, so markups placement never lands there, and a click on it (press and
release without moving) moves the patient slice views to the pixel's 3D point.
"""

from __future__ import annotations

import logging

import numpy as np
import slicer
from trame.app import TrameApp
from trame_slicer import module as trameSlicerModule
from trame_slicer.core import LayoutManager, SlicerApp
from trame_slicer.rca_view import register_rca_factories
from vtkmodules.vtkCommonCore import vtkCommand

from CurvedSectionsLib.geometry import Distortion
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsWeb import Overlays, Page, Probe, Rendering, WindowLevel
from CurvedSectionsWeb.CrossSectionPanel import CrossSectionPanel
from CurvedSectionsWeb.Page import FLATTENED_VIEW, PATIENT_SLICE_VIEWS, THREED_VIEW
from CurvedSectionsWeb.LineMeasurement import LineMeasurement
from CurvedSectionsWeb.Tabs import TabOwnership
from CurvedSectionsWeb.UploadControls import UploadControls
from CurvedSectionsWeb.Controller import WARNING, Message, SectionController, _defaultSchedule

LAYOUT_ID = "CurvedSections"
# A press and release closer than this (pixels) on the flattened view is a click, not a drag.
CLICK_TOLERANCE_PIXELS = 3
SLICE_PLANE_OPACITY_3D = 0.5
RENDER_MULTISAMPLES = 0
# The 3D view renders the frames of a window/level change at this fraction of its size: its translucent slice
# planes fill it, and in software rendering its cost is mostly pixels (Rendering's doc). Other changes (a point
# dragged, the camera turned) render in full: their control point spheres keep their size.
THREED_CHANGE_RENDER_SCALE = 0.5
# The flattened view is fitted to its image again when the image leaves it or fills less than this of it.
FLATTENED_MIN_FILL = 0.5
# The flattened view's title and notes take this band at its top: the fitted image stays clear of it.
FLATTENED_TITLE_BAND_PIXELS = 40

# Page state (trame) that maps one to one onto WebParameters fields.
PARAMETER_STATE = {"cs_sectionType": "sectionType", "cs_rotationDeg": "rotationDeg", "cs_halfWidthMm": "halfWidthMm",
                   "cs_stepMm": "stepMm", "cs_interpolation": "interpolation", "cs_slabMode": "slabMode",
                   "cs_slabThicknessMm": "slabThicknessMm", "cs_referenceU": "referenceU",
                   "cs_planeOrientation": "planeOrientation", "cs_planeNormal": "planeNormal_RAS"}


def _matrixList(vtkMatrix) -> list:
    return [[vtkMatrix.GetElement(row, column) for column in range(4)] for row in range(4)]


class CurvedSectionsWebApp(TrameApp):
    """One volume, its curves and section, served to the browser."""

    def __init__(self, loadVolume, server=None):
        """loadVolume(scene) adds the volume node to the scene and returns it."""
        super().__init__(server)
        self.server.enable_module(trameSlicerModule)
        self.slicerApp = SlicerApp()
        scene = self.slicerApp.scene
        viewManager = self.slicerApp.view_manager
        register_rca_factories(viewManager, self.server, slice_view_ui_f=Page.sliceViewGutter,
                               three_d_view_ui_f=Page.threeDViewGutter, target_fps=Rendering.FRAMES_PER_SECOND,
                               blur_fps=Rendering.FRAMES_PER_SECOND)
        self.layoutManager = LayoutManager(scene, viewManager, self.server)
        self.layoutManager.register_layout(LAYOUT_ID, Page.pageLayout())
        self.layoutManager.set_layout(LAYOUT_ID)

        self.volumeNode = loadVolume(scene)
        self.controller = SectionController(scene, self.volumeNode, schedule=self._scheduleShowingBusy)
        self.windowLevelLink = WindowLevel.WindowLevelLink(
            self.volumeNode, lambda: list(self.controller._outputs.values()))
        self.windowLevelControls = WindowLevel.WindowLevelControls(self.server, self.windowLevelLink,
                                                                   Probe.valueUnit(self.volumeNode))
        self.sliceViews = {tag: viewManager.get_view(tag) for tag in PATIENT_SLICE_VIEWS}
        self.threeDView = viewManager.get_view(THREED_VIEW)
        self.flattenedView = viewManager.get_view(FLATTENED_VIEW)
        self._flattenedShown = (None, None)  # (node id, dimensions) shown in the flattened view
        self._pressPosition = None
        self._threeDFitPending = False
        self._setUpViews()
        self.windowLevelControls.deferReadout = self.renderLane.afterChangesSent

        self._initializeState()
        self.overlays = Overlays.ViewOverlays(self)
        self.lineMeasurement = LineMeasurement(self)
        self.uploadControls = UploadControls(self)
        self.tabOwnership = TabOwnership(self)
        self.crossSectionPanel = CrossSectionPanel(self)  # cross-sections, rotational series, curve from segmentation
        self.ui = Page.buildPage(self)
        self._bindActions()
        self.controller.listeners.append(self._onControllerUpdated)
        self.server.controller.on_server_bind.add(self._addHttpRoutes)
        self.controller.requestUpdate()

    def _scheduleShowingBusy(self, delaySeconds: float, callback):
        """The controller's scheduler, telling the page it is busy (cs_busy) from the change to the end of the
        computation: the state goes out while the update waits its delay, before the computation holds the server.
        The page shows its indicator only once that lasts over half a second (Page.BUSY_AFTER_SECONDS); the
        page's events meanwhile wait in the connection and are handled, in order, after the computation."""
        self._setBusy(True)

        def run():
            try:
                callback()
            finally:
                self._setBusy(False)
        return _defaultSchedule(delaySeconds, run)

    def _setBusy(self, busy: bool) -> None:
        if self.state.cs_busy != busy:
            with self.state:
                self.state.cs_busy = busy

    # --- Views ---------------------------------------------------------------------------

    def _setUpViews(self) -> None:
        scene = self.slicerApp.scene
        volumeId = self.volumeNode.GetID()
        # trame-slicer asks for 8 samples per pixel; rendered in software (no GPU on a server, Mesa), that
        # makes every frame several times slower, and the frames are what the page waits for.
        self.renderCounts = {}
        self.renderLane = Rendering.RenderLane()
        for view in list(self.sliceViews.values()) + [self.threeDView, self.flattenedView]:
            view.render_window().SetMultiSamples(RENDER_MULTISAMPLES)
            Rendering.renderOnlyWhenAsked(view, self.renderLane)
            self._countRenders(view.get_singleton_tag(), view)
        for view in self.sliceViews.values():
            view.set_background_volume_id(volumeId)
            view.set_visible_in_3d(True)
            # Translucent slice planes in 3D: the surface between them stays visible.
            sliceModel = view._logic.GetSliceModelNode()
            if sliceModel is not None and sliceModel.GetDisplayNode() is not None:
                sliceModel.GetDisplayNode().SetOpacity(SLICE_PLANE_OPACITY_3D)
                # Only in 3D: shown in the other slice views too (as a line), each wheel step re-rendered them all.
                sliceModel.GetDisplayNode().SetVisibility2D(False)
                sliceModel.GetDisplayNode().SetViewNodeIDs([self.threeDView.get_view_node_id()])
        self._renderOnlyChangedSliceViews()
        self.flattenedView.set_background_volume_id(None)
        # Placement never lands on the flattened image: its view has an interaction node of its own.
        flattenedInteraction = scene.AddNewNodeByClass("vtkMRMLInteractionNode", "Flattened view interaction")
        WindowLevel.adjustWindowLevelOnLeftDrag(flattenedInteraction)
        WindowLevel.adjustWindowLevelOnLeftDrag(scene.GetNodeByID("vtkMRMLInteractionNodeSingleton"))
        self.flattenedView.get_view_node().SetInteractionNodeID(flattenedInteraction.GetID())
        interactor = self.flattenedView.interactor()
        interactor.AddObserver(vtkCommand.LeftButtonPressEvent, self._onFlattenedPress, 10.0)
        interactor.AddObserver(vtkCommand.LeftButtonReleaseEvent, self._onFlattenedRelease, 10.0)
        viewNodeIds = [view.get_view_node_id() for view in self.sliceViews.values()]
        self.controller.setPatientViewNodeIds(viewNodeIds + [self.threeDView.get_view_node_id()])
        for view in list(self.sliceViews.values()) + [self.threeDView]:
            view.reset_view()
        # Translucent planes drawn by plain alpha blending: depth peeling drops them on offscreen Mesa.
        self.threeDView.renderer().SetUseDepthPeeling(False)
        # A change's frame blends the translucent planes in their order, without VTK's order independent
        # transparency (its extra full-window passes made up a third of the view's render in software), at
        # THREED_CHANGE_RENDER_SCALE of the view's size when the window/level changed; the still frame blends them
        # order independently, in full.
        windowLevelChanged = [False]
        self.windowLevelLink.listeners.append(lambda *_: windowLevelChanged.__setitem__(0, True))

        def threeDRenderScale() -> float:
            changed, windowLevelChanged[0] = windowLevelChanged[0], False
            return THREED_CHANGE_RENDER_SCALE if changed else 1.0
        Rendering.renderInteractively(self.threeDView, lambda interactive: self.threeDView.renderer().SetUseOIT(
            not interactive), threeDRenderScale)
        # An oblique camera, from anterior-left and a little above: all three slice planes are seen.
        camera = self.threeDView.renderer().GetActiveCamera()
        camera.Azimuth(40.0)
        camera.Elevation(20.0)
        camera.OrthogonalizeViewUp()
        self.threeDView.reset_camera()
        self.threeDView.schedule_render()

    def _renderOnlyChangedSliceViews(self) -> None:
        """A slice view moving (a wheel step) re-renders it and the 3D view only. Slicer's model displayable
        manager of every other slice view asks for a render whenever any model changes, the moved view's plane
        model ("Red Volume Slice") too, though that model is shown in 3D only: those requests are dropped."""
        movingPlane = [False]

        def setMoving(value):
            def observer(*_):
                movingPlane[0] = value
            return observer
        events = (slicer.vtkMRMLModelNode.PolyDataModifiedEvent, slicer.vtkMRMLDisplayableNode.TransformModifiedEvent,
                  slicer.vtkMRMLDisplayableNode.DisplayModifiedEvent)
        for view in self.sliceViews.values():
            sliceModel = view._logic.GetSliceModelNode()
            for event in events if sliceModel is not None else ():
                sliceModel.AddObserver(event, setMoving(True), 100.0)
                sliceModel.AddObserver(event, setMoving(False), -100.0)
        for view in list(self.sliceViews.values()) + [self.flattenedView]:
            group = view._displayable_manager_group
            group.RemoveObservers(vtkCommand.UpdateEvent)
            group.AddObserver(vtkCommand.UpdateEvent,
                              lambda *_, scheduled=view.schedule_render: None if movingPlane[0] else scheduled())

    def _countRenders(self, tag: str, view) -> None:
        """renderCounts[tag]: the frames the view rendered (the status reports them: a test checks which views a
        change re-renders)."""
        self.renderCounts[tag] = 0

        def counted(*_):
            self.renderCounts[tag] += 1
        view.render_window().AddObserver(vtkCommand.EndEvent, counted)

    def _onFlattenedPress(self, interactor, _event) -> None:
        self._pressPosition = interactor.GetEventPosition()

    def _onFlattenedRelease(self, interactor, _event) -> None:
        pressed, self._pressPosition = self._pressPosition, None
        x, y = interactor.GetEventPosition()
        if self.lineMeasurement.placing():
            return  # the click places the line's end
        if pressed is None or max(abs(x - pressed[0]), abs(y - pressed[1])) > CLICK_TOLERANCE_PIXELS:
            return
        try:
            self.jumpFromFlattenedView(x, y)
        except CurvedSectionsError as error:
            self.controller.message = Message(WARNING, str(error))
            self._onControllerUpdated(self.controller)

    def jumpFromFlattenedView(self, x: float, y: float):
        """The flattened view's pixel (x, y) (VTK display coordinates) to the patient: moves the slice views."""
        position = WidgetSupport.displayToWorld(self.flattenedView.get_view_node(), x, y)
        return self.controller.jumpToFlattenedPosition(position)

    def _showFlattened(self) -> None:
        outputs = self.controller.currentOutputs()
        flattened = outputs.flattenedVolumeNode
        shown = (None, None)
        if flattened is not None and flattened.GetImageData() is not None:
            shown = (flattened.GetID(), tuple(flattened.GetImageData().GetDimensions()))
        overlay = outputs.gridOverlayVolumeNode
        showGrid = bool(self.state.cs_showGrid) and overlay is not None and shown[0] is not None
        measure = str(self.state.cs_distortionOverlay or "none")
        self.controller.distortionOverlayShown = measure != "none"
        distortion = (WidgetSupport.updateDistortionOverlay(self.slicerApp.scene, outputs.distortionVolumeNode, measure)
                      if shown[0] is not None else None)
        # As the Slicer widget shows it: background the image, label layer the grid, foreground the distortion
        # overlay, the view in its plane.
        self.windowLevelLink.lockOverlay(distortion)
        WidgetSupport.showInFlattenedView(self.flattenedView.get_view_node(), flattened if shown[0] else None,
                                          overlay if showGrid else None, foregroundVolumeNode=distortion)
        if shown[0] is not None and (shown[0] != self._flattenedShown[0] or not self._imageFitsView(flattened)):
            self.flattenedView.fit_view_to_content()  # only then: the image stays put while a point is dragged
            self._keepTitleBandFree(flattened)
        if shown[0] is not None and self._threeDFitPending and not self.controller.updatePending:
            self._fitThreeDViewTo(outputs.surfaceModelNode)
        self._flattenedShown = shown
        self.flattenedView.schedule_render()

    def _imageFitsView(self, flattenedNode) -> bool:
        """The whole image is in the flattened view and fills at least FLATTENED_MIN_FILL of it along one axis."""
        width, height = self.flattenedView.get_view_node().GetDimensions()[:2]
        low, high = self._imageBoundsXY(flattenedNode)
        inside = low[0] >= -1 and low[1] >= -1 and high[0] <= width + 1 and high[1] <= height + 1
        fill = max((high[0] - low[0]) / max(width, 1), (high[1] - low[1]) / max(height, 1))
        return bool(inside and fill >= FLATTENED_MIN_FILL)

    def _imageBoundsXY(self, flattenedNode):
        """(low, high) display corners (x, y) of the flattened image in its view."""
        sliceNode = self.flattenedView.get_view_node()
        xyToRas = np.array([[sliceNode.GetXYToRAS().GetElement(row, column) for column in range(4)]
                            for row in range(4)])
        columns, rows = flattenedNode.GetImageData().GetDimensions()[:2]
        corners_IJK = np.array([[i, j, 0.0, 1.0] for i in (-0.5, columns - 0.5) for j in (-0.5, rows - 0.5)])
        corners_XY = (np.linalg.inv(xyToRas) @ (corners_IJK @ mrml.ijkToRasMatrix(flattenedNode).T).T).T[:, :2]
        return corners_XY.min(axis=0), corners_XY.max(axis=0)

    def _keepTitleBandFree(self, flattenedNode) -> None:
        """The fitted image leaves FLATTENED_TITLE_BAND_PIXELS free at the top (and bottom) of the view: the view's
        title and notes never cover it."""
        sliceNode = self.flattenedView.get_view_node()
        height = sliceNode.GetDimensions()[1]
        low, high = self._imageBoundsXY(flattenedNode)
        imageHeight = high[1] - low[1]
        free = height - 2 * FLATTENED_TITLE_BAND_PIXELS
        if imageHeight <= free or free <= 0:
            return
        factor = imageHeight / free
        fieldOfView = sliceNode.GetFieldOfView()
        sliceNode.SetFieldOfView(fieldOfView[0] * factor, fieldOfView[1] * factor, fieldOfView[2])

    def _fitThreeDViewTo(self, modelNode) -> None:
        """When placing ends (the curve is done): the 3D camera frames the surface."""
        if modelNode is None or modelNode.GetPolyData() is None or not modelNode.GetPolyData().GetNumberOfPoints():
            return
        bounds = [0.0] * 6
        modelNode.GetRASBounds(bounds)
        renderer = self.threeDView.renderer()
        renderer.ResetCamera(bounds)
        renderer.ResetCameraClippingRange()
        self._threeDFitPending = False
        self.threeDView.schedule_render()

    # --- Page state ----------------------------------------------------------------------

    def _initializeState(self) -> None:
        parameters = self.controller.parameters
        state = self.state
        state.trame__title = "CurvedSections"
        for stateName, field in PARAMETER_STATE.items():
            value = getattr(parameters, field)
            state[stateName] = ", ".join(f"{v:g}" for v in value) if field == "planeNormal_RAS" else value
        state.cs_showGrid = False
        state.cs_busy = False
        state.cs_segmentationName = None
        state.cs_distortionOverlay = "none"
        titles = {"angularDistortion": "angular distortion", "areaRatio": "area ratio",
                  "lengthRatioAcrossLines": "length ratio across the lines"}
        state.cs_distortionLegend = {
            measure: {"low": f"{low:g}", "high": f"{high:g}", "title": titles.get(measure, measure)}
            for measure, (low, high) in Distortion.OVERLAY_RANGES.items()}
        state.cs_volumeName = self.volumeNode.GetName()
        self._writeControllerState()

    def _writeControllerState(self) -> None:
        controller = self.controller
        state = self.state
        status = controller.status()
        state.cs_curves = status["curves"]
        state.cs_activeCurveId = status["activeCurveId"]
        state.cs_deletedCurveName = status["deletedCurveName"]
        state.cs_placing = status["placing"]
        state.cs_messageLevel = status["message"]["level"]
        state.cs_messageText = status["message"]["text"]
        section = status["section"]
        state.cs_hasFlattened = section is not None
        state.cs_sectionCurrent = bool(section and section["upToDate"])
        state.cs_canSave = state.cs_sectionCurrent
        state.cs_computeCount = status["computeCount"]
        result = controller.currentResult()
        parameters = getattr(result, "parameters", None)
        state.cs_gridSpacingMm = getattr(parameters, "gridSpacingMm", None)
        state.cs_sectionShownType = section["type"] if section else None
        if section is None:
            state.cs_info = ""
        else:
            summary = section["summary"]
            parts = [f"{section['imageSize'][0]} x {section['imageSize'][1]} pixels"]
            if "curveLengthMm" in summary:
                parts.append(f"curve {summary['curveLengthMm']:.1f} mm")
            if "surfaceAreaMm2" in summary:
                parts.append(f"surface {summary['surfaceAreaMm2']:.0f} mm²")
            if status["lastComputeSeconds"] is not None:
                parts.append(f"computed in {1000 * status['lastComputeSeconds']:.0f} ms")
            state.cs_info = ", ".join(parts)

    def _onControllerUpdated(self, _controller) -> None:
        self.windowLevelLink.attachOutputs()
        with self.state:
            self._writeControllerState()
        self._showFlattened()

    def _bindActions(self) -> None:
        state, controller = self.state, self.controller

        @state.change(*PARAMETER_STATE)
        def onParametersChanged(**values):
            controller.setParameters(**{field: values[name] for name, field in PARAMETER_STATE.items()})

        @state.change("cs_showGrid", "cs_distortionOverlay")
        def onShowGridChanged(**_):
            self._showFlattened()

        triggers = {
            "cs_newCurve": lambda: controller.startPlacing(controller.addCurve().GetID()),
            "cs_placePoints": lambda: controller.startPlacing(),
            "cs_stopPlacing": self._stopPlacing,
            "cs_selectCurve": controller.selectCurve,
            "cs_moveCurve": controller.moveCurve,
            "cs_deleteCurve": controller.deleteCurve,
            "cs_undoDeleteCurve": controller.undoDeleteCurve,
        }
        for name, action in triggers.items():
            self.server.trigger(name)(self._reportingErrors(action))
        self.server.trigger("cs_download")(self._download)

    def _stopPlacing(self) -> None:
        self._threeDFitPending = True
        self.controller.stopPlacing()

    def _reportingErrors(self, action):
        def run(*args):
            try:
                action(*args)
            except CurvedSectionsError as error:
                self.controller.message = Message(WARNING, str(error))
            self._onControllerUpdated(self.controller)
        return run

    def _download(self):
        """The outputs as a zip, through trame's attachments (the page's utils.download saves it)."""
        try:
            _, data = self.controller.outputsZip()
        except CurvedSectionsError as error:
            self.controller.message = Message(WARNING, str(error))
            self._onControllerUpdated(self.controller)
            return None
        return self.server.protocol.addAttachment(data)

    # --- Status over HTTP ----------------------------------------------------------------

    def viewsStatus(self) -> dict:
        views = {}
        for tag, view in list(self.sliceViews.items()) + [(FLATTENED_VIEW, self.flattenedView)]:
            sliceNode = view.get_view_node()
            compositeNode = view._logic.GetSliceCompositeNode()
            sliceToRas = sliceNode.GetSliceToRAS()
            views[tag] = {"viewNodeId": sliceNode.GetID(), "viewGroup": sliceNode.GetViewGroup(),
                          "planeOrigin_RAS": [sliceToRas.GetElement(row, 3) for row in range(3)],
                          "planeNormal_RAS": [sliceToRas.GetElement(row, 2) for row in range(3)],
                          "orientation": sliceNode.GetOrientation(), "xyToRas": _matrixList(sliceNode.GetXYToRAS()),
                          "dimensions": list(sliceNode.GetDimensions())[:2],
                          "renderWindowSize": list(view.render_window().GetSize()),
                          "sliceOffsetMm": view.get_slice_value(),
                          "backgroundVolumeId": compositeNode.GetBackgroundVolumeID(),
                          "foregroundVolumeId": compositeNode.GetForegroundVolumeID(),
                          "labelVolumeId": compositeNode.GetLabelVolumeID(),
                          "visibleIn3d": bool(sliceNode.GetSliceVisible())}
        views[THREED_VIEW] = {"viewNodeId": self.threeDView.get_view_node_id(),
                              "renderWindowSize": list(self.threeDView.render_window().GetSize())}
        return views

    def status(self) -> dict:
        status = self.controller.status()
        status["views"] = self.viewsStatus()
        status["windowLevel"] = self._windowLevelStatus()
        status["renderCounts"] = dict(self.renderCounts)
        status["framesSentEpochSeconds"] = {tag: list(sent) for tag, sent in self.renderLane.sentEpochSeconds.items()}
        status["frameCounts"] = {tag: dict(counts) for tag, counts in self.renderLane.frameCounts.items()}
        status["frameCosts"] = {tag: [list(cost) for cost in costs]  # (the browser test's breakdown)
                                for tag, costs in self.renderLane.frameCosts.items()}
        status["probe"], status["clickProbe"] = self.state.cs_probe, self.state.cs_clickProbe
        status["overlays"] = self.state.cs_overlays
        status["lineMeasurement"] = self.lineMeasurement.reading()
        status["ownerTab"] = self.state.cs_ownerTab
        status["tools"] = self.crossSectionPanel.status()
        status["interactionModes"] = {
            "patient": self.slicerApp.scene.GetNodeByID("vtkMRMLInteractionNodeSingleton").GetCurrentInteractionMode(),
            "flattened": self.flattenedView.get_view_node().GetInteractionNode().GetCurrentInteractionMode()}
        return status

    def _windowLevelStatus(self) -> dict:
        window, level = self.windowLevelLink.windowLevel()
        flattened, surfaces, flattenedRanges = {}, {}, {}
        for sectionType, outputs in self.controller._outputs.items():
            node = outputs.flattenedVolumeNode
            if node is not None and node.GetDisplayNode() is not None:
                flattened[sectionType] = [node.GetDisplayNode().GetWindow(), node.GetDisplayNode().GetLevel()]
                flattenedRanges[sectionType] = list(node.GetImageData().GetScalarRange())
            surface = outputs.surfaceModelNode
            if surface is not None and surface.GetDisplayNode() is not None:
                surfaces[sectionType] = list(surface.GetDisplayNode().GetScalarRange())
        return {"window": window, "level": level, "text": self.state.cs_wlText, "flattened": flattened,
                "changedEpochSeconds": self.windowLevelLink.lastChangeEpochSeconds,
                "recentChangesEpochSeconds": list(self.windowLevelLink.recentChangesEpochSeconds),
                "surfaceScalarRange": surfaces, "scalarRange": list(self.windowLevelLink.scalarRange()),
                "flattenedScalarRange": flattenedRanges,
                "rulerTypes": {tag: view.get_view_node().GetRulerType() for tag, view in
                               list(self.sliceViews.items()) + [(FLATTENED_VIEW, self.flattenedView)]}}

    def _addHttpRoutes(self, wslinkServer) -> None:
        import json

        from aiohttp import web

        from CurvedSectionsWeb.Controller import jsonSafe

        async def statusHandler(_request):
            try:
                body = json.dumps(jsonSafe(self.status()))
            except Exception as error:  # the endpoint says what broke instead of a bare 500
                logging.exception("CurvedSections web: status failed")
                return web.json_response({"error": f"{type(error).__name__}: {error}"}, status=500)
            return web.Response(text=body, content_type="application/json", headers={"Cache-Control": "no-store"})

        wslinkServer.app.router.add_get("/curved-sections/status", statusHandler)
