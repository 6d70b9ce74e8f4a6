"""Window/level of the page: one W/L for the slice views, the flattened view and the surface's texture in 3D.

The volume's display node holds it. Slicer's own window/level widget (vtkMRMLWindowLevelWidget, in the
slice views trame-slicer builds) sets it on a left drag once the views' interaction nodes are in the
"adjust window/level" mouse mode; on the flattened view the drag sets the flattened volume's display node,
which is copied back to the volume. From the volume the W/L goes to every flattened volume (both section
types) and to the surfaces' scalar range, so that the 3D texture follows too. The side panel's range slider,
its automatic W/L button (trame-slicer's RangeSlider, ControlButton and VolumeWindowLevel) and the presets set
the same display node.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time

from slicer import vtkMRMLInteractionNode
from trame_slicer.core import VolumeWindowLevel
from vtkmodules.vtkCommonCore import vtkCommand

# Presets (title, window, level in HU). Bone, soft tissue and lung are Slicer's presets (its
# VolumeDisplayPresets: CT_BONE, CT_ABDOMEN, CT_LUNG); CT angio, which Slicer has not, spans the contrast-filled
# lumen (200 to 500 HU) above the soft tissue, as CTA reading windows do.
PRESETS = {"ctAngio": ("CT angio", 600.0, 170.0), "bone": ("Bone", 1000.0, 400.0),
           "softTissue": ("Soft tissue", 350.0, 40.0), "lung": ("Lung", 1400.0, -500.0)}
AUTO_PRESET = "auto"
# The wall clock of this many last changes is kept (the status reports them: the browser test's latencies).
RECENT_CHANGES = 200
# The side panel's range slider follows the W/L once it has not changed for this long (a drag's pause or end), or
# at once after a pause as long: re-rendering trame-slicer's (Vuetify's) slider made the browser lay out its page
# again, some 20 ms a step, and the views' new pictures waited for it. The W/L text follows every step.
SLIDER_SETTLE_SECONDS = 0.3


def presetItems() -> list[dict]:
    items = [{"title": f"{title} (W {window:g} / L {level:g})", "value": key}
             for key, (title, window, level) in PRESETS.items()]
    return items + [{"title": "automatic (0.1 to 99.9 percentile)", "value": AUTO_PRESET}]


def adjustWindowLevelOnLeftDrag(interactionNode) -> None:
    """The mouse mode in which a left drag on a slice view sets the window/level (Slicer's widget); markups
    control points are still dragged where the mouse is on one."""
    if interactionNode is not None and interactionNode.GetCurrentInteractionMode() != vtkMRMLInteractionNode.Place:
        interactionNode.SetCurrentInteractionMode(vtkMRMLInteractionNode.AdjustWindowLevel)


class WindowLevelLink:
    """Keeps one window/level on the volume, the flattened volumes and the surfaces' texture.

    outputsOf() gives the SectionOutputs whose nodes follow; listeners(window, level) hear every change."""

    def __init__(self, volumeNode, outputsOf):
        self.volumeNode = volumeNode
        self._outputsOf = outputsOf
        self._observed: dict = {}  # display node id -> (node, observer tag)
        self._copying = False
        self._lastCopied = None
        self.listeners: list = []
        self.lastChangeEpochSeconds = None  # wall clock of the last change copied to the views
        self.recentChangesEpochSeconds = collections.deque(maxlen=RECENT_CHANGES)  # (the browser test times them)
        self._volumeDisplay, self._volumeTag = None, None
        self.setVolume(volumeNode)

    def setVolume(self, volumeNode) -> None:
        """Follows another volume's display node (a volume loaded from the page)."""
        if self._volumeDisplay is not None:
            self._volumeDisplay.RemoveObserver(self._volumeTag)
        self.volumeNode = volumeNode
        self._volumeDisplay = VolumeWindowLevel.get_volume_display_node(volumeNode)
        self._volumeTag = self._volumeDisplay.AddObserver(vtkCommand.ModifiedEvent, self._onVolumeDisplayModified)
        self._lastCopied = None

    # --- Setting it ----------------------------------------------------------------------

    def windowLevel(self) -> tuple[float, float]:
        return float(self._volumeDisplay.GetWindow()), float(self._volumeDisplay.GetLevel())

    def setWindowLevel(self, window: float, level: float) -> None:
        VolumeWindowLevel.set_volume_node_window_level(self.volumeNode, max(float(window), 1e-3), float(level))

    def setRange(self, low: float, high: float) -> None:
        VolumeWindowLevel.set_volume_node_display_min_max_range(self.volumeNode, float(low), float(high))

    def applyPreset(self, key: str) -> None:
        if key == AUTO_PRESET:
            self.setRange(*VolumeWindowLevel.get_volume_auto_min_max_range(self.volumeNode))
            return
        _, window, level = PRESETS[key]
        self.setWindowLevel(window, level)

    def scalarRange(self) -> tuple[float, float]:
        return tuple(float(value) for value in VolumeWindowLevel.get_volume_scalar_range(self.volumeNode))

    # --- Following it --------------------------------------------------------------------

    def attachOutputs(self) -> None:
        """Observes the flattened volumes' display nodes (new ones after an update), gives them the volume's W/L."""
        for outputs in self._outputsOf():
            flattened = outputs.flattenedVolumeNode
            display = flattened.GetDisplayNode() if flattened is not None else None
            if display is None or not display.IsA("vtkMRMLScalarVolumeDisplayNode"):
                continue
            if display.GetID() not in self._observed:
                tag = display.AddObserver(vtkCommand.ModifiedEvent, self._onFlattenedDisplayModified)
                self._observed[display.GetID()] = (display, tag)
        self._copyFromVolume()

    def lockOverlay(self, overlayNode) -> None:
        """A colour overlay (the distortion map) keeps its own scale: a drag on the flattened view sets the image's
        W/L, never the overlay's."""
        display = overlayNode.GetDisplayNode() if overlayNode is not None else None
        if display is not None and display.IsA("vtkMRMLScalarVolumeDisplayNode") and not display.GetWindowLevelLocked():
            display.SetWindowLevelLocked(True)

    def _onVolumeDisplayModified(self, *_) -> None:
        if self._copying:
            return
        self._copyFromVolume()

    def _onFlattenedDisplayModified(self, display, _event) -> None:
        if self._copying:
            return
        window, level = display.GetWindow(), display.GetLevel()
        if (window, level) != self.windowLevel():
            self.setWindowLevel(window, level)  # the volume's observer copies it everywhere else

    def _copyFromVolume(self) -> None:
        window, level = self.windowLevel()
        self._copying = True
        try:
            for outputs in self._outputsOf():
                flattened = outputs.flattenedVolumeNode
                display = flattened.GetDisplayNode() if flattened is not None else None
                if display is not None and display.IsA("vtkMRMLScalarVolumeDisplayNode"):
                    if (display.GetWindow(), display.GetLevel()) != (window, level):
                        display.AutoWindowLevelOff()
                        display.SetWindowLevel(window, level)
                self._copyToSurface(outputs.surfaceModelNode, window, level)
        finally:
            self._copying = False
        if (window, level) == self._lastCopied:
            return
        self._lastCopied = (window, level)
        self.lastChangeEpochSeconds = time.time()
        self.recentChangesEpochSeconds.append(self.lastChangeEpochSeconds)
        for listener in list(self.listeners):
            try:
                listener(window, level)
            except Exception:
                logging.exception("CurvedSections web: a window/level listener failed")

    @staticmethod
    def _copyToSurface(surfaceNode, window: float, level: float) -> None:
        display = surfaceNode.GetDisplayNode() if surfaceNode is not None else None
        if display is None or display.GetScalarRangeFlag() != display.UseManualScalarRange:
            return  # colour textures map their colours directly
        low, high = level - window / 2.0, level + window / 2.0
        if tuple(display.GetScalarRange()) != (low, high):
            display.SetScalarRange(low, high)


class WindowLevelControls:
    """The side panel's window/level: trame-slicer's range slider (state cs_wl.*), the presets and automatic W/L
    (trigger cs_windowLevelPreset), and the text cs_wlText ("W 400 / L 40 HU")."""

    STATE_NAMESPACE = "cs_wl"

    def __init__(self, server, link: WindowLevelLink, unit: str):
        from trame_server.utils.typed_state import TypedState
        from trame_slicer.app.ui.slider import RangeSliderState

        self.server, self.link = server, link
        # deferReadout(key, write): the app sends the readout after the views' new pictures (RenderLane)
        self.deferReadout = lambda key, write: write()
        self._sliderHandle = None
        self._lastChangeSeconds = None
        self.typedState = TypedState(server.state, RangeSliderState, namespace=self.STATE_NAMESPACE)
        self.setVolume(unit)
        self.typedState.bind_changes({self.typedState.name.value: self._onSliderMoved})
        server.trigger("cs_windowLevelPreset")(self.applyPreset)
        link.listeners.append(self._onWindowLevelChanged)

    def setVolume(self, unit: str) -> None:
        """The slider's range and the unit of the link's (new) volume."""
        self.unit = unit
        low, high = self.link.scalarRange()
        self.typedState.data.min_value, self.typedState.data.max_value = low, high
        self.typedState.data.step = 1.0 if high - low > 50 else (high - low) / 500.0
        self._writeState(*self.link.windowLevel())

    def applyPreset(self, key: str) -> None:
        if key == AUTO_PRESET or key in PRESETS:
            self.link.applyPreset(key)

    def _onSliderMoved(self, value) -> None:
        low, high = (float(v) for v in value)
        window, level = self.link.windowLevel()
        if abs((high - low) - window) > 1e-6 or abs(0.5 * (low + high) - level) > 1e-6:
            self.link.setRange(low, high)

    def _onWindowLevelChanged(self, window: float, level: float) -> None:
        def writeText():
            with self.server.state:
                self._writeText(window, level)
        self.deferReadout("windowLevel", writeText)
        now = time.monotonic()
        settled = self._lastChangeSeconds is None or now - self._lastChangeSeconds >= SLIDER_SETTLE_SECONDS
        self._lastChangeSeconds = now
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            loop = None
        if self._sliderHandle is not None:
            self._sliderHandle.cancel()
            self._sliderHandle = None
        if loop is None or settled:
            self._writeSliderNow()
        else:
            self._sliderHandle = loop.call_later(SLIDER_SETTLE_SECONDS, self._writeSliderNow)

    def _writeSliderNow(self) -> None:
        """The slider at the W/L of now."""
        self._sliderHandle = None
        with self.server.state:
            self._writeSlider(*self.link.windowLevel())

    def _writeState(self, window: float, level: float) -> None:
        self._writeSlider(window, level)
        self._writeText(window, level)

    def _writeSlider(self, window: float, level: float) -> None:
        data = self.typedState.data
        low, high = level - window / 2.0, level + window / 2.0
        data.min_value, data.max_value = min(data.min_value, low), max(data.max_value, high)
        data.value = [low, high]

    def _writeText(self, window: float, level: float) -> None:
        self.server.state.cs_wlText = f"W {window:.0f} / L {level:.0f}{(' ' + self.unit) if self.unit else ''}"

    def buildUi(self) -> None:
        """The panel's window/level block (inside the panel's layout)."""
        from trame.widgets import html
        from trame.widgets import vuetify3 as v3
        from trame_slicer.app.ui.control_button import ControlButton
        from trame_slicer.app.ui.slider import RangeSlider

        with html.Div(classes="d-flex align-center ga-2 mt-1"):
            html.Div("Window / level", classes="text-subtitle-2")
            html.Div("{{ cs_wlText }}", id="cs-wl-text", classes="text-caption")
        with RangeSlider(typed_state=self.typedState, density="compact", id="cs-wl-slider"), \
                v3.Template(v_slot_append=True):
            ControlButton(name="Automatic window/level", icon="mdi-refresh-auto", size=28, id="cs-wl-auto",
                          click=f"trigger('cs_windowLevelPreset', ['{AUTO_PRESET}'])")
        with html.Div(classes="d-flex ga-1 flex-wrap"):
            for key, (title, window, level) in PRESETS.items():
                v3.VBtn(title, id=f"cs-wl-{key}", size="x-small", variant="tonal",
                        title=f"W {window:g} / L {level:g}", click=f"trigger('cs_windowLevelPreset', ['{key}'])")
        html.Div("left drag on a view: window (left-right) and level (up-down)", classes="text-caption text-grey")
