"""The page: Slicer's views in a grid, and the side panel that sets the section.

Element ids (cs-...) and the view anchors (.cs-view-anchor[data-view=Red], whose parent element is
the view's area) are what the browser tests address; keep them stable.
"""

from __future__ import annotations

from trame.ui.vuetify3 import VAppLayout
from trame.widgets import client, html
from trame.widgets import vuetify3 as v3
from trame_slicer.app.ui import create_vertical_slice_view_gutter_ui, create_vertical_view_gutter_ui
from trame_slicer.views import Layout, LayoutDirection, ViewLayoutDefinition, ViewProps, ViewType

from CurvedSectionsLib import Request
from CurvedSectionsLib.geometry import Distortion
from CurvedSectionsLib.views import WidgetSupport
from CurvedSectionsWeb.CrossSectionPanel import CrossSectionPanel
from CurvedSectionsWeb.LineMeasurement import LineMeasurement

PATIENT_SLICE_VIEWS = ("Red", "Green", "Yellow")
THREED_VIEW = "ThreeD"
FLATTENED_VIEW = "Flattened"
PANEL_WIDTH_PIXELS = 340
# The busy indicator shows once a computation has lasted this long.
BUSY_AFTER_SECONDS = 0.5

_CSS = """
html { overflow-y: hidden; }
.cs-read-only { position: fixed; inset: 0; z-index: 2800; background: rgba(0, 0, 0, 0.35); display: flex;
  align-items: flex-start; justify-content: center; padding-top: 30vh; }
@keyframes cs-appear { to { opacity: 1; } }
.cs-busy { position: fixed; top: 8px; left: 50%; z-index: 3000; opacity: 0; pointer-events: none;
  animation: cs-appear 0.1s linear BUSY_AFTERs forwards; }
.cs-panel .v-input { margin-bottom: 2px; }
#cs-wl-slider, #cs-wl-slider * { transition: none !important; }
.cs-flattened-empty { position: absolute; inset: 0; display: flex; align-items: center; justify-content: center;
  text-align: center; padding: 24px; color: #bbb; pointer-events: none; font-size: 0.9rem; }
.cs-view-title { position: absolute; top: 4px; right: 8px; color: #ddd; font-size: 0.75rem; pointer-events: none; }
.cs-overlay { position: absolute; color: #ffd54f; font-size: 0.8rem; font-weight: 600; pointer-events: none;
  text-shadow: 0 0 3px #000; }
.cs-overlay-text { position: absolute; color: #eee; font-size: 0.72rem; pointer-events: none; text-shadow: 0 0 3px #000;
  background: rgba(0, 0, 0, 0.45); padding: 0 4px; border-radius: 3px; }
""".replace("BUSY_AFTER", f"{BUSY_AFTER_SECONDS:g}")

_PLANE_ITEMS = [{"title": Request.PLANE_ORIENTATION_LABELS[name], "value": name}
                for name in Request.WEB_PLANE_ORIENTATIONS]
_DISTORTION_ITEMS = [{"title": "no distortion overlay", "value": "none"},
                     {"title": "angular distortion (blue 1, red 1.5)", "value": "angularDistortion"},
                     {"title": "area ratio (blue 0.5, red 1.5)", "value": "areaRatio"},
                     {"title": "length ratio across the lines (blue 0.5, red 1.5)", "value": "lengthRatioAcrossLines"}]
_SLAB_ITEMS = [{"title": Request.SLAB_MODE_LABELS[name], "value": name} for name in Request.SLAB_MODES]


def _label(name: str) -> str:
    """A control's label: the parameter's (Request), with its unit."""
    spec = Request.parameter(name)
    return f"{spec.label} ({spec.unit})" if spec.unit and spec.unit != "deg" else spec.label


def _sliderRange(name: str) -> dict:
    spec = Request.parameter(name)
    return {"min": spec.minimum, "max": spec.maximum}


def flattenedViewDefinition() -> ViewLayoutDefinition:
    return ViewLayoutDefinition(FLATTENED_VIEW, ViewType.SLICE_VIEW,
                                ViewProps(orientation="Axial", label="F", color="#b36ad9", group=WidgetSupport.FLATTENED_VIEW_GROUP))


def pageLayout() -> Layout:
    """Slice views on top; the 3D view and the flattened image below."""
    slices = Layout(LayoutDirection.Horizontal, [ViewLayoutDefinition.axial_view(), ViewLayoutDefinition.coronal_view(),
                                                 ViewLayoutDefinition.sagittal_view()])
    bottom = Layout(LayoutDirection.Horizontal, [ViewLayoutDefinition.threed_view(), flattenedViewDefinition()])
    return Layout(LayoutDirection.Vertical, [slices, bottom])


def _viewAnchor(tag: str, title: str) -> None:
    html.Div(classes="cs-view-anchor", style="display: none", raw_attrs=[f'data-view="{tag}"'])
    html.Div(title, classes="cs-view-title")


def _orientationOverlay(tag: str) -> None:
    """Orientation letters at the edges of a patient slice view and its position (Overlays.sliceOverlay)."""
    with html.Div(v_if=f"cs_overlays && cs_overlays.{tag}", style="display: contents"):
        for edge, style in (("left", "left: 44px; top: 50%"), ("right", "right: 8px; top: 50%"),
                            ("top", "top: 4px; left: 50%"), ("bottom", "bottom: 30px; left: 50%")):
            html.Div(f"{{{{ cs_overlays.{tag}.{edge} }}}}", classes="cs-overlay", style=style,
                     id=f"cs-orientation-{tag}-{edge}")
        html.Div(f"{{{{ cs_overlays.{tag}.position }}}}", classes="cs-overlay-text", style="top: 22px; right: 8px",
                 id=f"cs-position-{tag}")


def _probeOverlay(tag: str) -> None:
    """The value under the mouse (Overlays: cs_probe) at the top left of the view, beside the gutter."""
    html.Div("{{ cs_probe.text }}", v_if=f"cs_probe && cs_probe.view === '{tag}'", classes="cs-overlay-text",
             style="top: 40px; left: 44px; max-width: 75%", id=f"cs-probe-{tag}")


def sliceViewGutter(server, viewId, view) -> None:
    """trame-slicer's gutter (reset, show in 3D, slice slider) on patient views; reset only on the flattened one."""
    tag = view.get_singleton_tag()
    if tag != FLATTENED_VIEW:
        create_vertical_slice_view_gutter_ui(server, viewId, view)
        _viewAnchor(tag, {"Red": "axial", "Green": "coronal", "Yellow": "sagittal"}.get(tag, tag))
        _orientationOverlay(tag)
        _probeOverlay(tag)
        return
    create_vertical_view_gutter_ui(server, viewId, view)
    html.Div("{{ cs_messageText }}", v_if="!cs_hasFlattened", classes="cs-flattened-empty", id="cs-flattened-empty")
    html.Div("not up to date", v_if="cs_hasFlattened && !cs_sectionCurrent", classes="cs-view-title",
             style="top: 22px; color: #ffb74d")
    _viewAnchor(tag, "flattened image (click: show the point in the slice views)")
    _flattenedNotes()
    CrossSectionPanel.flattenedViewNote()  # the rotational series' angle


def _legendGradient() -> str:
    """The distortion overlay's colours (Distortion.overlayColourTable) as a CSS gradient, low end left."""
    stops = ", ".join("rgb({:.0f}, {:.0f}, {:.0f})".format(*(255 * c for c in colour))
                      for colour in Distortion.OVERLAY_COLOUR_STOPS)
    return f"linear-gradient(to right, {stops})"


def _flattenedNotes() -> None:
    """At the flattened view's bottom left: the ruler's validity on a free-form image, the grid's spacing,
    the distortion overlay's colour legend."""
    with html.Div(v_if="cs_hasFlattened", classes="cs-overlay-text d-flex flex-column ga-1",
                  style="bottom: 4px; left: 44px; max-width: 60%; background: rgba(0, 0, 0, 0.55)"):
        html.Div("{{ cs_probe.text }}", v_if="cs_probe && cs_probe.view === 'Flattened'", id="cs-probe-Flattened")
        LineMeasurement.buildViewNote()
        html.Div("ruler: true mm along the columns (the kept planes) and along the u0 row only",
                 v_if="cs_sectionShownType === 'freeform'", id="cs-ruler-note")
        html.Div("ruler: true mm in both directions", v_if="cs_sectionShownType === 'ruled'", id="cs-ruler-note-ruled")
        html.Div("grid: a line every {{ cs_gridSpacingMm }} mm along the u0 curve, and the u0 curve",
                 v_if="cs_showGrid && cs_gridSpacingMm && cs_sectionShownType === 'freeform'", id="cs-grid-label")
        with html.Div(v_if="cs_distortionOverlay !== 'none'", id="cs-distortion-legend",
                      classes="d-flex align-center ga-1"):
            html.Span("{{ cs_distortionLegend[cs_distortionOverlay].low }}", id="cs-legend-low")
            html.Div(style=f"width: 110px; height: 10px; background: {_legendGradient()}; opacity: 0.85")
            html.Span("{{ cs_distortionLegend[cs_distortionOverlay].high }}", id="cs-legend-high")
            html.Span("{{ cs_distortionLegend[cs_distortionOverlay].title }}")


def threeDViewGutter(server, viewId, view) -> None:
    create_vertical_view_gutter_ui(server, viewId, view)
    _viewAnchor(THREED_VIEW, "3D")


def _numberField(label: str, stateName: str, elementId: str, **kwargs) -> None:
    v3.VTextField(label=label, v_model=(stateName,), type="number", density="compact", hide_details="auto",
                  variant="outlined", id=elementId, **kwargs)


def _curveList() -> None:
    with html.Div(classes="d-flex ga-2 flex-wrap"):
        v3.VBtn("New curve", id="cs-new-curve", prepend_icon="mdi-plus", size="small", color="primary",
                click="trigger('cs_newCurve')")
        v3.VBtn("Place points", id="cs-place", v_if="!cs_placing", size="small", prepend_icon="mdi-cursor-default-click",
                disabled=("!cs_curves.length",), click="trigger('cs_placePoints')")
        v3.VBtn("Done placing", id="cs-stop", v_else=True, size="small", color="warning", prepend_icon="mdi-check",
                click="trigger('cs_stopPlacing')")
    html.Div("{{ cs_placing ? 'Click on a slice view to add points to the selected curve; drag points to move them.'"
             " : 'Drag a curve\\'s points on the slice views to move them.' }}", classes="text-caption text-grey")
    with html.Div(v_if="cs_deletedCurveName", classes="d-flex align-center ga-2 text-caption", id="cs-deleted-curve"):
        html.Span("{{ cs_deletedCurveName }} deleted")
        v3.VBtn("Undo", id="cs-undo-delete", size="x-small", variant="tonal", prepend_icon="mdi-undo",
                click="trigger('cs_undoDeleteCurve')")
    with v3.VList(density="compact", id="cs-curve-list", classes="py-0", bg_color="transparent"):
        with v3.VListItem(v_for="curve in cs_curves", key="curve.id", classes="cs-curve px-1",
                          active=("curve.active",), click="trigger('cs_selectCurve', [curve.id])",
                          raw_attrs=[':data-curve-id="curve.id"', ':data-curve-name="curve.name"']):
            with v3.Template(v_slot_prepend=True):
                v3.VIcon("mdi-vector-polyline", color=("curve.color",), classes="mr-2")
            v3.VListItemTitle("{{ curve.index + 1 }}. {{ curve.name }}")
            v3.VListItemSubtitle("{{ curve.numberOfControlPoints }} points")
            with v3.Template(v_slot_append=True):
                for icon, elementClass, offset, disabled in (("mdi-arrow-up", "cs-curve-up", -1, "curve.index === 0"),
                                                             ("mdi-arrow-down", "cs-curve-down", 1,
                                                              "curve.index === cs_curves.length - 1")):
                    v3.VBtn(icon=icon, size="x-small", variant="text", classes=elementClass, disabled=(disabled,),
                            raw_attrs=[f"@click.stop=\"trigger('cs_moveCurve', [curve.id, {offset}])\""])
                v3.VBtn(icon="mdi-delete-outline", size="x-small", variant="text", classes="cs-curve-delete",
                        raw_attrs=["@click.stop=\"trigger('cs_deleteCurve', [curve.id])\""])


def _panel(app) -> None:
    with html.Div(classes="cs-panel pa-3 d-flex flex-column ga-2"):
        html.Div("CurvedSections", classes="text-h6")
        html.Div("volume: {{ cs_volumeName }}{{ cs_segmentationName ? ', segmentation: ' + cs_segmentationName : '' }}",
                 classes="text-caption text-grey", id="cs-volume-name")
        app.uploadControls.buildUi()
        v3.VAlert(id="cs-message", type=("cs_messageLevel",), text=("cs_messageText",), density="compact",
                  variant="tonal", raw_attrs=[':data-level="cs_messageLevel"'])
        html.Div("{{ cs_info }}", id="cs-info", classes="text-caption")
        html.Div("{{ cs_clickProbe ? 'clicked (' + cs_clickProbe.view + '): ' + cs_clickProbe.text : '' }}",
                 id="cs-click-probe", classes="text-caption")

        app.windowLevelControls.buildUi()

        html.Div("Section", classes="text-subtitle-2 mt-1")
        with v3.VBtnToggle(v_model=("cs_sectionType",), mandatory=True, density="compact", color="primary",
                           divided=True, variant="outlined", id="cs-section-type"):
            v3.VBtn("Ruled", value="ruled", id="cs-type-ruled")
            v3.VBtn("Free-form", value="freeform", id="cs-type-freeform")
        html.Div("{{ cs_sectionType === 'ruled' ? 'A ruled surface along the selected curve.' : "
                 "'A Coons surface through all curves, in list order.' }}", classes="text-caption text-grey")

        html.Div("Curves", classes="text-subtitle-2 mt-1")
        _curveList()

        html.Div("Parameters", classes="text-subtitle-2 mt-1")
        with html.Div(v_if="cs_sectionType === 'ruled'", classes="d-flex flex-column ga-2"):
            # Its number and unit in the label; Home goes back to no rotation (0°), End stays the slider's maximum.
            v3.VSlider(label=("'Rotation ' + Number(cs_rotationDeg).toFixed(0) + '°'",), v_model=("cs_rotationDeg",),
                       **_sliderRange("rotationDeg"), step=1, thumb_label=True, hide_details=True, density="compact",
                       id="cs-rotation", raw_attrs=['@keydown.home.capture.prevent.stop="cs_rotationDeg = 0"'])
            _numberField(_label("halfWidthMm"), "cs_halfWidthMm", "cs-half-width")
        with html.Div(v_else=True, classes="d-flex flex-column ga-2"):
            v3.VSlider(label=_label("referenceU"), v_model=("cs_referenceU",), **_sliderRange("referenceU"), step=0.05,
                       thumb_label=True,
                       hide_details=True, density="compact", id="cs-reference-u")
            v3.VSelect(label="Distances kept along planes", v_model=("cs_planeOrientation",),
                       items=("cs_planeItems", _PLANE_ITEMS), density="compact", hide_details=True,
                       variant="outlined", id="cs-plane-orientation")
            v3.VTextField(label="Plane normal x, y, z (RAS)", v_model=("cs_planeNormal",), density="compact",
                          hide_details="auto", variant="outlined", id="cs-plane-normal",
                          v_if="cs_planeOrientation === 'custom'")
            v3.VCheckbox(label="Show the distance grid", v_model=("cs_showGrid",), density="compact",
                         hide_details=True, id="cs-show-grid")
            v3.VSelect(label="Distortion overlay", v_model=("cs_distortionOverlay",),
                       items=("cs_distortionItems", _DISTORTION_ITEMS), density="compact", hide_details=True,
                       variant="outlined", id="cs-distortion-overlay")
        _numberField(_label("stepMm"), "cs_stepMm", "cs-step")
        v3.VSelect(label=_label("interpolation"), v_model=("cs_interpolation",),
                   items=("cs_interpolationItems", list(Request.INTERPOLATION_MODES)), density="compact",
                   hide_details=True, variant="outlined", id="cs-interpolation")
        with html.Div(classes="d-flex ga-2"):
            v3.VSelect(label="Slab", v_model=("cs_slabMode",), items=("cs_slabItems", _SLAB_ITEMS), density="compact",
                       hide_details=True, variant="outlined", id="cs-slab-mode", style="flex: 1")
            _numberField(_label("slabThicknessMm"), "cs_slabThicknessMm", "cs-slab-thickness", style="flex: 1",
                         disabled=("cs_slabMode === 'none'",))
        app.lineMeasurement.buildUi()
        app.crossSectionPanel.buildUi()  # CrossSectionPanel: curve from segmentation, cross-sections, rotations


def _saveButton() -> None:
    """At the foot of the side panel, always in sight (the panel above it scrolls)."""
    with html.Div(classes="pa-3 pt-1"):
        v3.VBtn("Save outputs", id="cs-save", prepend_icon="mdi-download", color="success", block=True,
                disabled=("!cs_canSave",),
                click="utils.download('curved-section-' + cs_sectionType + '.zip', trigger('cs_download'), "
                      "'application/zip')")
        html.Div("flattened NRRD, mapping, mask, surface model, preview, report and the curves, as the command line "
                 "writes them", classes="text-caption text-grey")


def _readOnlyVeil(app) -> None:
    """Tabs.TabOwnership: the tab's id and claim when the page mounts, and the veil of a tab that does not control
    the session."""
    app.tabOwnership.triggers = client.ClientTriggers(
        ref="cs_tabs", mounted="cs_tabId = Math.random().toString(36).slice(2); trigger('cs_claimTab', [cs_tabId])",
        claim="trigger('cs_claimTab', [cs_tabId])")
    with html.Div(v_if="cs_ownerTab && cs_tabId && cs_tabId !== cs_ownerTab", classes="cs-read-only",
                  id="cs-read-only"):
        with v3.VCard(max_width=460, classes="pa-4"):
            html.Div("Read-only: another tab controls this session (the server holds one scene). This tab shows "
                     "what it does.", classes="mb-3")
            v3.VBtn("Take control", id="cs-take-control", color="primary",
                    click="trigger('cs_claimTab', [cs_tabId, true])")


def buildPage(app):
    """The whole page for a CurvedSectionsWebApp; returns the trame layout."""
    with VAppLayout(app.server, full_height=True) as layout:
        layout.root.theme = "dark"
        client.Style(_CSS)
        _readOnlyVeil(app)
        with html.Div(v_if="cs_busy", classes="cs-busy", id="cs-busy"):
            v3.VChip("computing…", prepend_icon="mdi-timer-sand", color="warning", variant="elevated", size="small")
        with v3.VNavigationDrawer(permanent=True, width=PANEL_WIDTH_PIXELS, location="left", id="cs-side-panel"):
            _panel(app)
            with v3.Template(v_slot_append=True):
                _saveButton()
        with v3.VMain(style="height: 100vh"):
            with html.Div(style="height: 100%; display: flex; flex-direction: column"):
                app.layoutManager.initialize_layout_grid(layout)
    return layout
