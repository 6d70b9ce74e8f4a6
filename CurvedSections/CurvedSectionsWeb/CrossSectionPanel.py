"""The page's tools below the parameters, as expansion panels of the side panel: Curve from segmentation,
Cross-sections (the plane at a chosen arc length along the active curve, its lumen measures, the lumen profile plot;
the plane shown in 3D) and Rotational series (Play / Stop through N rotations over 180 degrees, in the flattened
view).

The computing is CrossSectionView's and SegmentationCurveAction's (no trame); this file holds the page's state and
controls. Hooks into the app: CurvedSectionsWebApp builds a CrossSectionPanel before the page, Page._panel calls its
buildUi(), Page.sliceViewGutter its flattenedViewNote() (the angle playing), App.status() adds its status() under
"tools". It listens to the controller's updates and to the window/level link.
"""

from __future__ import annotations

import logging

import vtk

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml import MrmlAdapters as mrml
from CurvedSectionsWeb.Controller import SUCCESS, WARNING, Message, _defaultSchedule
from CurvedSectionsWeb.CrossSectionView import DEFAULT_FRAME_SECONDS, CrossSectionBrowser, RotationPlayer
from CurvedSectionsWeb.SegmentationCurveAction import SegmentationCurveAction, labelItems

CROSS_SECTIONS = "crossSections"
PLANE_NODE_NAME = "Cross-section plane"
PLANE_COLOR = (1.0, 0.84, 0.31)
PLANE_OPACITY_3D = 0.6
# Page state of CrossSectionView.CrossSectionSettings fields
SETTINGS_STATE = {"cs_xsSource": "lumenSource", "cs_xsThresholdHu": "thresholdHu", "cs_xsSizeMm": "sizeMm",
                  "cs_xsPixelMm": "pixelMm", "cs_xsSpacingMm": "spacingMm", "cs_segLabel": "segmentationLabel"}
_SOURCE_ITEMS = [{"title": "no lumen", "value": "none"},
                 {"title": "the loaded segmentation (the segment above)", "value": "segmentation"},
                 {"title": "a threshold (HU)", "value": "threshold"}]
_MEASURE_LABELS = (("lumenAreaMm2", "area", "mm²", 1), ("minDiameterMm", "min Ø", "mm", 2),
                   ("maxDiameterMm", "max Ø", "mm", 2), ("equivalentDiameterMm", "equivalent Ø", "mm", 2))


def measuresText(measures: dict | None) -> str:
    if not measures:
        return ""
    if measures["lumenAreaMm2"] is None:
        return "no lumen at the curve in this plane"
    parts = [f"{label} {measures[name]:.{digits}f} {unit}" for name, label, unit, digits in _MEASURE_LABELS]
    return "lumen: " + ", ".join(parts) + (" (cut by the plane's border)" if measures["touchesBorder"] else "")


class CrossSectionPanel:
    def __init__(self, app):
        self.app = app
        controller = app.controller
        self.browser = CrossSectionBrowser(controller)
        self.segmentationCurve = SegmentationCurveAction(controller)
        self.player = RotationPlayer(controller, lambda: float(app.state.cs_rotationDeg or 0.0), _defaultSchedule,
                                     onFrame=lambda _player: self._writeRotationState())
        self._planeNode = None
        self._refreshPending = False
        self._initializeState()
        self._bind()
        controller.listeners.append(self._onControllerUpdated)
        app.windowLevelLink.listeners.append(self._onWindowLevel)  # the plane's picture at the page's W/L

    # --- State ---------------------------------------------------------------------------

    def _initializeState(self) -> None:
        state, settings = self.app.state, self.browser.settings
        state.cs_toolsOpen = []
        for stateName, field in SETTINGS_STATE.items():
            state[stateName] = getattr(settings, field)
        state.cs_segLabel = 0
        state.cs_segLabels = []
        state.cs_segCreatedName = None
        state.cs_xsArcLengthMm = 0.0
        state.cs_xsLengthMm = 0.0
        state.cs_xsPlaneSpacingMm = 1.0
        state.cs_xsImage = None
        state.cs_xsPlot = ""
        state.cs_xsMeasures = ""
        state.cs_xsError = ""
        state.cs_xsInfo = ""
        state.cs_rotCount = self.player.count
        state.cs_rotFrameMs = int(round(1000 * DEFAULT_FRAME_SECONDS))
        state.cs_rotPlaying = False
        state.cs_rotText = ""

    @property
    def crossSectionsOpen(self) -> bool:
        return CROSS_SECTIONS in (self.app.state.cs_toolsOpen or [])

    def _bind(self) -> None:
        state, server = self.app.state, self.app.server

        @state.change(*SETTINGS_STATE)
        def onSettings(**values):
            self._reporting(lambda: self.browser.settingsChanged(
                **{field: values[name] for name, field in SETTINGS_STATE.items()}))
            self._showCrossSection()

        @state.change("cs_toolsOpen")
        def onToolsOpen(**_):
            self._showCrossSection()

        @state.change("cs_xsArcLengthMm")
        def onArcLength(cs_xsArcLengthMm, **_):
            if self.browser.result is not None and abs(float(cs_xsArcLengthMm) - self.browser.arcLengthMm) > 1e-9:
                self.browser.setArcLength(float(cs_xsArcLengthMm))
                self._writePlaneState(refreshArcLength=abs(float(cs_xsArcLengthMm) - self.browser.arcLengthMm) > 1e-6)

        @state.change("cs_segmentationName")
        def onSegmentation(**_):
            self.segmentationChanged()

        triggers = {"cs_segCreateCurve": self.createCurveFromSegmentation,
                    "cs_segUndoCreate": self.undoCreatedCurve,
                    "cs_xsPlotClick": self.plotClicked,
                    "cs_rotPlay": self.play,
                    "cs_rotStop": self.stop}
        for name, action in triggers.items():
            server.trigger(name)(self._reportingTrigger(action))

    def _reporting(self, action):
        try:
            return action()
        except CurvedSectionsError as error:
            self.app.controller.message = Message(WARNING, str(error))
            self.app._onControllerUpdated(self.app.controller)
        return None

    def _reportingTrigger(self, action):
        def run(*args):
            self._reporting(lambda: action(*args))
        return run

    # --- Curve from segmentation ---------------------------------------------------------

    def segmentationChanged(self) -> None:
        """A segmentation was loaded: its labels become the choices, the cross-sections can measure it."""
        node = self.app.uploadControls.segmentationNode
        self.browser.segmentationNode = node
        items = labelItems(node)
        with self.app.state:
            self.app.state.cs_segLabels = items
            if items and self.app.state.cs_segLabel not in [item["value"] for item in items]:
                self.app.state.cs_segLabel = items[0]["value"]
        self._showCrossSection()

    def createCurveFromSegmentation(self) -> None:
        """The centerline takes a second or more: the page shows it is busy (the state goes out first, the
        computation follows on the event loop)."""
        node = self.app.uploadControls.segmentationNode
        if node is None:
            raise CurvedSectionsError("no segmentation loaded: open one first (the layers button)")
        if self.browser.segmentationNode is not node:
            self.segmentationChanged()
        self.app._setBusy(True)

        def run():
            try:
                self._reporting(lambda: self._createCurve(node))
            finally:
                self.app._setBusy(False)
        _defaultSchedule(0.05, run)

    def _createCurve(self, node) -> None:
        app = self.app
        curve = self.segmentationCurve.createCurve(node, app.state.cs_segLabel)
        result = self.segmentationCurve.lastResult
        text = (f"{curve.GetName()}: {curve.GetNumberOfControlPoints()} control points along the centerline "
                f"({result.main.lengthMm:.0f} mm) of {mrml.nodeName(node)}; drag them to edit it")
        app._threeDFitPending = True
        with app.state:
            app.state.cs_segCreatedName = curve.GetName()
        app.controller.update()  # the section along it; then the page says what was made
        app.controller.message = Message(WARNING if result.warnings else SUCCESS,
                                         text + ("; " + "; ".join(result.warnings) if result.warnings else ""))
        app._onControllerUpdated(app.controller)

    def undoCreatedCurve(self) -> None:
        name = self.segmentationCurve.createdCurveName
        self.segmentationCurve.undoCreate()
        with self.app.state:
            self.app.state.cs_segCreatedName = None
        self.app.controller.update()
        self.app.controller.message = Message(SUCCESS, f"{name} removed (Undo below the curves brings it back)")
        self.app._onControllerUpdated(self.app.controller)

    # --- Cross-sections ------------------------------------------------------------------

    def _onControllerUpdated(self, controller) -> None:
        if not self.segmentationCurve.canUndo() and self.app.state.cs_segCreatedName:
            with self.app.state:
                self.app.state.cs_segCreatedName = None
        if not controller.dragging:  # while a point is dragged the section follows; the planes when it ends
            self._showCrossSection()

    def _showCrossSection(self) -> None:
        """The planes of the active curve while the panel is open. Computing them takes up to a second or two on
        an aorta: the page is told it is busy first, the computation follows on the event loop."""
        if not self.crossSectionsOpen:
            self._showPlaneIn3d(None)
            return
        if not self.browser.needsRefresh():
            self._writePlaneState()
        elif not self._refreshPending:
            self._refreshPending = True
            self.app._setBusy(True)
            _defaultSchedule(0.05, self._refreshNow)

    def _refreshNow(self) -> None:
        self._refreshPending = False
        try:
            self.browser.refresh()
        except Exception as error:  # said in the panel, not only in the log
            logging.exception("CurvedSections web: the cross-sections failed")
            self.browser.result, self.browser.error = None, f"internal error: {type(error).__name__}: {error}"
        finally:
            self.app._setBusy(False)
        self._writePlaneState()

    def _onWindowLevel(self, *_) -> None:
        if self.crossSectionsOpen and self.browser.result is not None:
            window, level = self.app.windowLevelLink.windowLevel()
            with self.app.state:
                self.app.state.cs_xsImage = self.browser.planePictureUrl(window, level)

    def plotClicked(self, fraction) -> None:
        if self.browser.result is None:
            raise CurvedSectionsError("there are no cross-sections yet")
        self.browser.setArcLengthFraction(float(fraction))
        self._writePlaneState()

    def _writePlaneState(self, refreshArcLength: bool = True) -> None:
        browser, state = self.browser, self.app.state
        window, level = self.app.windowLevelLink.windowLevel()
        result = browser.result
        with state:
            state.cs_xsError = browser.error or ""
            state.cs_xsLengthMm = round(browser.lastPlaneMm, 3)
            state.cs_xsPlaneSpacingMm = result.frames.spacingMm if result is not None else 1.0
            if refreshArcLength:
                state.cs_xsArcLengthMm = round(browser.arcLengthMm, 2)
            state.cs_xsImage = browser.planePictureUrl(window, level) if result is not None else None
            state.cs_xsPlot = browser.profileSvg()
            state.cs_xsMeasures = measuresText(browser.planeMeasures())
            state.cs_xsInfo = "" if result is None else (
                f"plane {browser.planeIndex() + 1} of {result.frames.count} at {browser.arcLengthMm:.1f} mm "
                f"of {browser.curveLengthMm:.1f} mm; {result.pixels} x {result.pixels} pixels of "
                f"{result.parameters.stepMm:g} mm")
        self._showPlaneIn3d(browser.planeCorners_RAS() if result is not None else None)

    def _showPlaneIn3d(self, corners_RAS) -> None:
        """The plane shown, as a translucent square in the 3D view only (None: hidden)."""
        scene = self.app.slicerApp.scene
        node = self._planeNode
        if corners_RAS is None:
            if node is not None and node.GetDisplayNode() is not None and node.GetDisplayNode().GetVisibility():
                node.GetDisplayNode().SetVisibility(False)
                self.app.threeDView.schedule_render()
            return
        if node is None or scene.GetNodeByID(node.GetID()) is None:
            node = self._planeNode = mrml.addNode(scene, "vtkMRMLModelNode", PLANE_NODE_NAME)
            node.CreateDefaultDisplayNodes()
            display = node.GetDisplayNode()
            display.SetColor(*PLANE_COLOR)
            display.SetOpacity(PLANE_OPACITY_3D)
            display.SetBackfaceCulling(0)
            display.SetVisibility2D(False)
            display.SetViewNodeIDs([self.app.threeDView.get_view_node_id()])
        source = vtk.vtkPlaneSource()
        source.SetOrigin(*corners_RAS[0])
        source.SetPoint1(*corners_RAS[1])
        source.SetPoint2(*corners_RAS[2])
        source.Update()
        node.SetAndObservePolyData(source.GetOutput())
        node.GetDisplayNode().SetVisibility(True)
        self.app.threeDView.schedule_render()

    # --- Rotational series ---------------------------------------------------------------

    def play(self) -> None:
        state = self.app.state
        self.player.start(state.cs_rotCount, float(state.cs_rotFrameMs or 0) / 1000.0)
        self._writeRotationState()

    def stop(self) -> None:
        self.player.stop()
        self._writeRotationState()

    def _writeRotationState(self) -> None:
        player = self.player
        with self.app.state:
            self.app.state.cs_rotPlaying = player.playing
            self.app.state.cs_rotText = "" if player.angleDeg is None else (
                f"rotation {player.angleDeg:.1f}° ({player.index + 1} of {player.count})")

    def status(self) -> dict:
        return {"crossSections": {**self.browser.status(), "open": self.crossSectionsOpen,
                                  "measuresText": self.app.state.cs_xsMeasures,
                                  "planeShownIn3d": bool(self._planeNode is not None and
                                                         self._planeNode.GetDisplayNode().GetVisibility())},
                "rotation": {**self.player.status(), "text": self.app.state.cs_rotText},
                "segmentationCurve": {"labels": self.app.state.cs_segLabels,
                                      "createdCurveId": self.segmentationCurve.createdCurveId,
                                      "createdCurveName": self.segmentationCurve.createdCurveName}}

    # --- The page ------------------------------------------------------------------------

    @staticmethod
    def flattenedViewNote() -> None:
        """In the flattened view (Page.sliceViewGutter): the rotation shown while the series plays."""
        from trame.widgets import html

        html.Div("{{ cs_rotText }}", v_if="cs_rotPlaying && cs_rotText", classes="cs-overlay-text",
                 style="top: 40px; right: 8px", id="cs-rot-angle-Flattened")

    def buildUi(self) -> None:
        from trame.widgets import html
        from trame.widgets import vuetify3 as v3

        with v3.VExpansionPanels(v_model=("cs_toolsOpen",), multiple=True, variant="accordion", id="cs-tools",
                                 classes="mt-1"):
            with v3.VExpansionPanel(value="segmentationCurve", id="cs-tool-segmentation-curve"):
                v3.VExpansionPanelTitle("Curve from segmentation", id="cs-seg-title")
                with v3.VExpansionPanelText():
                    self._segmentationCurveUi(html, v3)
            with v3.VExpansionPanel(value=CROSS_SECTIONS, id="cs-tool-cross-sections"):
                v3.VExpansionPanelTitle("Cross-sections", id="cs-xs-title")
                with v3.VExpansionPanelText():
                    self._crossSectionsUi(html, v3)
            with v3.VExpansionPanel(value="rotations", id="cs-tool-rotations"):
                v3.VExpansionPanelTitle("Rotational series", id="cs-rot-title")
                with v3.VExpansionPanelText():
                    self._rotationsUi(html, v3)

    @staticmethod
    def _segmentationCurveUi(html, v3) -> None:
        html.Div("Open a segmentation first (the layers button at the top).", v_if="!cs_segmentationName",
                 classes="text-caption text-grey")
        v3.VSelect(label="Segment", v_model=("cs_segLabel",), items=("cs_segLabels",), density="compact",
                   hide_details=True, variant="outlined", id="cs-seg-label", disabled=("!cs_segmentationName",))
        v3.VBtn("Create curve", id="cs-seg-create", prepend_icon="mdi-vector-curve", size="small", color="primary",
                classes="mt-2", disabled=("!cs_segmentationName",), click="trigger('cs_segCreateCurve')")
        html.Div("the centerline of the segment, as a curve of the list: drag its points to edit it",
                 classes="text-caption text-grey")
        with html.Div(v_if="cs_segCreatedName", classes="d-flex align-center ga-2 text-caption", id="cs-seg-created"):
            html.Span("{{ cs_segCreatedName }} created")
            v3.VBtn("Undo", id="cs-seg-undo", size="x-small", variant="tonal", prepend_icon="mdi-undo",
                    click="trigger('cs_segUndoCreate')")

    @staticmethod
    def _crossSectionsUi(html, v3) -> None:
        html.Div("Planes perpendicular to the selected curve.", classes="text-caption text-grey")
        v3.VSelect(label="Lumen from", v_model=("cs_xsSource",), items=("cs_xsSourceItems", _SOURCE_ITEMS),
                   density="compact", hide_details=True, variant="outlined", id="cs-xs-source")
        v3.VTextField(label="Lumen threshold (HU)", v_model=("cs_xsThresholdHu",), type="number", density="compact",
                      hide_details=True, variant="outlined", id="cs-xs-threshold", classes="mt-2",
                      v_if="cs_xsSource === 'threshold'")
        with html.Div(classes="d-flex ga-1 mt-2"):
            for label, stateName, elementId in (("Size (mm)", "cs_xsSizeMm", "cs-xs-size"),
                                                ("Pixel (mm)", "cs_xsPixelMm", "cs-xs-pixel"),
                                                ("Spacing (mm)", "cs_xsSpacingMm", "cs-xs-spacing")):
                v3.VTextField(label=label, v_model=(stateName,), type="number", density="compact", hide_details=True,
                              variant="outlined", id=elementId, style="flex: 1")
        v3.VSlider(label=("'Position ' + Number(cs_xsArcLengthMm).toFixed(1) + ' mm'",), v_model=("cs_xsArcLengthMm",),
                   min=0, max=("cs_xsLengthMm",), step=("cs_xsPlaneSpacingMm",), hide_details=True, density="compact",
                   id="cs-xs-position",
                   disabled=("!cs_xsImage",), classes="mt-2")
        html.Div("{{ cs_xsError }}", v_if="cs_xsError", classes="text-caption text-warning", id="cs-xs-error")
        html.Img(src=("cs_xsImage",), v_if="cs_xsImage", id="cs-xs-image",
                 style="width: 100%; image-rendering: pixelated; display: block")
        html.Div("{{ cs_xsInfo }}", classes="text-caption text-grey", id="cs-xs-info")
        html.Div("{{ cs_xsMeasures }}", v_if="cs_xsMeasures", classes="text-caption", id="cs-xs-measures")
        html.Div(v_html=("cs_xsPlot",), v_if="cs_xsPlot", id="cs-xs-plot", style="cursor: crosshair",
                 click="trigger('cs_xsPlotClick', [($event.clientX - $event.currentTarget.getBoundingClientRect()"
                       ".left) / $event.currentTarget.getBoundingClientRect().width])")
        html.Div("lumen profile: area (blue, mm²) above, min / equivalent / max Ø (green / orange / red, mm) "
                 "below; click: that plane", v_if="cs_xsPlot", classes="text-caption text-grey")

    @staticmethod
    def _rotationsUi(html, v3) -> None:
        html.Div("The ruled section at N rotations over 180°, from the rotation set above, in the flattened view.",
                 classes="text-caption text-grey")
        with html.Div(classes="d-flex ga-1 align-center"):
            v3.VTextField(label="Rotations", v_model=("cs_rotCount",), type="number", density="compact",
                          hide_details=True, variant="outlined", id="cs-rot-count", style="flex: 1")
            v3.VTextField(label="Frame (ms)", v_model=("cs_rotFrameMs",), type="number", density="compact",
                          hide_details=True, variant="outlined", id="cs-rot-frame", style="flex: 1")
            v3.VBtn("Play", id="cs-rot-play", v_if="!cs_rotPlaying", prepend_icon="mdi-play", size="small",
                    color="primary", disabled=("cs_sectionType !== 'ruled'",), click="trigger('cs_rotPlay')")
            v3.VBtn("Stop", id="cs-rot-stop", v_else=True, prepend_icon="mdi-stop", size="small", color="warning",
                    click="trigger('cs_rotStop')")
        html.Div("{{ cs_rotText }}", classes="text-caption", id="cs-rot-angle")
