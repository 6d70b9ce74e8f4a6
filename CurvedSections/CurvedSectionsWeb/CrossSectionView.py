"""The page's cross-sections of the current curve and its rotational series, on MRML nodes only (no trame).

- CrossSectionBrowser: the planes perpendicular to the active curve (the library's CrossSectionLogic, the same
  computation as `curved-sections cross-sections`), with the lumen of a loaded segmentation or of a threshold in
  HU; the plane nearest an arc length, as a PNG (the lumen's outline drawn on it), its lumen measures, and the
  lumen profile (area and diameters against arc length) as an SVG the page shows as is (no plotting package).
  It is computed again only when the curve, the volume, the lumen source or its parameters changed.
- RotationPlayer: plays the ruled section's rotational series (rotations base + 180 k / N, as
  CrossSectionLogic.computeRotationSeries spreads them) through the controller, one frame at a time on the server's
  event loop: the page's events are handled between frames, and the user's rotation is the series' start and
  comes back when it stops.
"""

from __future__ import annotations

import base64
import dataclasses
import logging

import numpy as np
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.CrossSectionLogic import (CrossSectionLogic, CrossSectionOutputs, CrossSectionParameters,
                                                rotationSeriesDeg)
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Lumen import LUMEN_COLUMNS
from CurvedSectionsLib.mrml import MrmlAdapters as mrml

LUMEN_SOURCES = ("none", "segmentation", "threshold")
DEFAULT_SIZE_MM = 60.0  # an aorta's planes inside it (the library's default)
DEFAULT_PIXEL_MM = 1.0  # the real aorta's median lumen area as at 0.5 mm, in under a third of the time
DEFAULT_SPACING_MM = 2.0
PLOT_WIDTH, PLOT_HEIGHT = 300, 180
PLOT_MARGINS = {"left": 38, "right": 34, "top": 10, "bottom": 24}  # the profile's panels inside these
PLOT_PANEL_GAP = 10
OUTLINE_RGB = (255, 213, 79)
_SERIES = (("lumenAreaMm2", "#64b5f6", "area"), ("minDiameterMm", "#81c784", "diameters"),
           ("equivalentDiameterMm", "#ffb74d", "diameters"), ("maxDiameterMm", "#e57373", "diameters"))
MAX_ROTATIONS = 72
DEFAULT_FRAME_SECONDS = 0.3


@dataclasses.dataclass
class CrossSectionSettings:
    """What the page's cross-sections panel sets."""
    lumenSource: str = "none"  # one of LUMEN_SOURCES
    thresholdHu: float = 200.0
    segmentationLabel: int | None = None  # None: every non-zero label
    sizeMm: float = DEFAULT_SIZE_MM
    pixelMm: float = DEFAULT_PIXEL_MM
    spacingMm: float = DEFAULT_SPACING_MM


def _finite(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def pngDataUrl(rgb: np.ndarray) -> str:
    """A data: URL of the (rows, columns, 3) uint8 picture, row 0 at the top."""
    rows, columns = rgb.shape[:2]
    image = vtk.vtkImageData()
    image.SetDimensions(columns, rows, 1)
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(rgb[::-1]).reshape(-1, 3), deep=True,
                                         array_type=vtk.VTK_UNSIGNED_CHAR)
    image.GetPointData().SetScalars(scalars)
    writer = vtk.vtkPNGWriter()
    writer.SetInputData(image)
    writer.WriteToMemoryOn()
    writer.Write()
    data = numpy_support.vtk_to_numpy(writer.GetResult()).tobytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def planePicture(image: np.ndarray, region: np.ndarray | None, window: float, level: float) -> np.ndarray:
    """(rows, columns, 3) uint8: the plane in grey at the window and level, the lumen region's outline on it; row 0
    at the top is the plane's last row (+v up, as the flattened view shows its rows)."""
    low = level - window / 2.0
    grey = np.clip((np.nan_to_num(image.astype(float), nan=low) - low) / max(window, 1e-6), 0.0, 1.0) * 255.0
    rgb = np.repeat(grey[..., None], 3, axis=-1).astype(np.uint8)
    if region is not None and region.any():
        inner = region.copy()
        inner[1:-1, 1:-1] &= region[:-2, 1:-1] & region[2:, 1:-1] & region[1:-1, :-2] & region[1:-1, 2:]
        rgb[region & ~inner] = OUTLINE_RGB
    return rgb[::-1]


def _panelSvg(fractions, columns: dict, series, box, unit: str) -> list[str]:
    """SVG elements of one panel of the profile: its frame, its series as polylines (broken where a plane has no
    lumen) from 0 to 1.1 times their largest value, that value and the unit on the left axis."""
    left, right, top, bottom = box
    values = np.concatenate([columns[name] for name, _ in series])
    values = values[np.isfinite(values)]
    highest = float(values.max()) * 1.1 if len(values) and values.max() > 0 else 1.0
    parts = [f'<rect x="{left}" y="{top:.1f}" width="{right - left}" height="{bottom - top:.1f}" fill="none" '
             'stroke="#666"/>']
    for name, colour in series:
        runs, current = [], []
        for fraction, value in zip(fractions, columns[name]):
            if np.isfinite(value):
                x, y = left + (right - left) * fraction, bottom - (bottom - top) * value / highest
                current.append(f"{x:.1f},{y:.1f}")
            elif current:
                runs.append(current)
                current = []
        runs.append(current)
        parts += [f'<polyline class="cs-profile-{name}" points="{" ".join(run)}" fill="none" stroke="{colour}" '
                  'stroke-width="1.5"/>' for run in runs if run]
    digits = 0 if highest > 30 else 1
    parts += [f'<text x="{left - 3}" y="{top + 8:.1f}" fill="#ccc" text-anchor="end">{highest:.{digits}f}</text>',
              f'<text x="{left - 3}" y="{bottom:.1f}" fill="#ccc" text-anchor="end">0</text>',
              f'<text x="{right + 3}" y="{0.5 * (top + bottom) + 3:.1f}" fill="#ccc">{unit}</text>']
    return parts


class CrossSectionBrowser:
    """The cross-sections of the controller's active curve (see the module notes)."""

    def __init__(self, controller):
        self.controller = controller
        self.logic = CrossSectionLogic(controller.scene)
        self.settings = CrossSectionSettings()
        self.segmentationNode = None  # the label map the page loaded
        self.result = None
        self.outputs = CrossSectionOutputs()
        self.arcLengthMm = 0.0
        self.error: str | None = None
        self.computeCount = 0
        self._signature = None

    # --- Computing -----------------------------------------------------------------------

    def _inputsSignature(self):
        curve = self.controller.activeCurveNode
        points = mrml.curvePoints_World(curve) if curve is not None and curve.GetNumberOfControlPoints() > 1 else None
        volume = self.controller.volumeNode
        segmentation = self.segmentationNode if self.settings.lumenSource == "segmentation" else None
        return (curve.GetID() if curve is not None else None, None if points is None else points.tobytes(),
                volume.GetID(), (volume.GetImageData() or volume).GetMTime(),
                None if segmentation is None else segmentation.GetID(), self.controller.parameters.interpolation,
                dataclasses.astuple(self.settings))

    def parameters(self) -> CrossSectionParameters:
        settings = self.settings
        label = settings.segmentationLabel if settings.lumenSource == "segmentation" else None
        return CrossSectionParameters(spacingMm=settings.spacingMm, sizeMm=settings.sizeMm, stepMm=settings.pixelMm,
                                      interpolation=self.controller.parameters.interpolation,
                                      lumenThresholdHu=settings.thresholdHu if settings.lumenSource == "threshold"
                                      else None, segmentationLabel=label)

    def needsRefresh(self) -> bool:
        """An input changed since the last computation."""
        return self._inputsSignature() != self._signature

    def refresh(self, force: bool = False) -> bool:
        """Computes the cross-sections again where an input changed; True when it did. A problem is kept in error."""
        signature = self._inputsSignature()
        if signature == self._signature and not force:
            return False
        self._signature = signature
        curve = self.controller.activeCurveNode
        try:
            if curve is None or signature[1] is None:
                raise CurvedSectionsError("the cross-sections need a curve of at least 2 points: select or place one")
            if self.settings.lumenSource == "segmentation" and self.segmentationNode is None:
                raise CurvedSectionsError("no segmentation loaded: open one (the layers button above), or measure "
                                          "the lumen by a threshold")
            segmentation = self.segmentationNode if self.settings.lumenSource == "segmentation" else None
            self.result = self.logic.computeCrossSections(self.controller.volumeNode, curve, self.parameters(),
                                                          segmentation, self.outputs)
            self.outputs = self.result.outputs
            self.error = None
            self.computeCount += 1
        except CurvedSectionsError as error:
            self.result = None
            self.error = str(error)
        self.setArcLength(self.arcLengthMm)
        return True

    def settingsChanged(self, **values) -> None:
        """Sets settings from the page (numbers may come as text); a bad value is refused with the reason in error."""
        settings = dataclasses.replace(self.settings)
        for name, value in values.items():
            if name == "lumenSource":
                if value not in LUMEN_SOURCES:
                    raise CurvedSectionsError(f"the lumen source must be one of {', '.join(LUMEN_SOURCES)}")
            elif name == "segmentationLabel":
                value = int(value) if value not in (None, "", 0, "0") else None
            else:
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise CurvedSectionsError(f"the cross-sections' {name} must be a number, got {value!r}") from None
                if not np.isfinite(value) or (name != "thresholdHu" and value <= 0):
                    raise CurvedSectionsError(f"the cross-sections' {name} must be a number > 0, got {value!r}")
            setattr(settings, name, value)
        self.settings = settings

    # --- The plane shown -----------------------------------------------------------------

    @property
    def lastPlaneMm(self) -> float:
        """The arc length of the last plane (the slider's end)."""
        return float(self.result.frames.arcLengthsMm[-1]) if self.result is not None else 0.0

    @property
    def curveLengthMm(self) -> float:
        return float(self.result.frames.curveLengthMm) if self.result is not None else 0.0

    def setArcLength(self, arcLengthMm) -> int | None:
        """Shows the plane nearest arcLengthMm: arcLengthMm becomes the plane's; returns its index."""
        self.arcLengthMm = float(arcLengthMm)
        if self.result is None:
            return None
        index = self.planeIndex()
        self.arcLengthMm = float(self.result.frames.arcLengthsMm[index])
        return index

    def setArcLengthFraction(self, fraction: float) -> int | None:
        """A click on the profile plot at this fraction of its width (0 left edge, 1 right edge)."""
        left, right = PLOT_MARGINS["left"], PLOT_WIDTH - PLOT_MARGINS["right"]
        x = float(fraction) * PLOT_WIDTH
        return self.setArcLength((x - left) / (right - left) * self.curveLengthMm)

    def planeIndex(self) -> int | None:
        if self.result is None:
            return None
        return int(np.argmin(np.abs(self.result.frames.arcLengthsMm - self.arcLengthMm)))

    def planeMeasures(self) -> dict | None:
        """The lumen measures at the plane shown (None without a lumen source)."""
        index = self.planeIndex()
        if index is None or self.result.lumen is None:
            return None
        lumen = self.result.lumen
        measures = {name: _finite(values[index]) for name, values in lumen.columns().items()}
        measures["touchesBorder"] = bool(lumen.touchesBorder[index])
        return measures

    def planePictureUrl(self, window: float | None = None, level: float | None = None) -> str | None:
        index = self.planeIndex()
        if index is None:
            return None
        result = self.result
        region = result.lumen.regions[index] if result.lumen is not None else None
        return pngDataUrl(planePicture(result.image[index], region, window or result.window,
                                       result.level if level is None else level))

    def planeCorners_RAS(self) -> np.ndarray | None:
        """(origin, point1, point2) of the plane shown: its square's corners, for the 3D view."""
        index = self.planeIndex()
        if index is None:
            return None
        frames, half = self.result.frames, self.settings.sizeMm / 2.0
        centre, u, v = frames.centers[index], frames.axesU[index], frames.axesV[index]
        return np.array([centre - half * u - half * v, centre + half * u - half * v, centre - half * u + half * v])

    # --- The lumen profile ---------------------------------------------------------------

    def profileSvg(self) -> str:
        """The lumen profile against arc length: the area (mm², upper panel) and the three diameters (mm, lower
        panel), each from 0, the plane shown as a vertical line. Empty without a lumen."""
        result = self.result
        if result is None or result.lumen is None:
            return ""
        left, right = PLOT_MARGINS["left"], PLOT_WIDTH - PLOT_MARGINS["right"]
        top, bottom = PLOT_MARGINS["top"], PLOT_HEIGHT - PLOT_MARGINS["bottom"]
        middle = 0.5 * (top + bottom)
        total = max(self.curveLengthMm, 1e-6)
        parts = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {PLOT_WIDTH} {PLOT_HEIGHT}" '
                 'style="display:block;width:100%;height:auto;background:#1e1e1e;font:10px sans-serif">']
        for panel, (panelTop, panelBottom), unit in (("area", (top, middle - PLOT_PANEL_GAP / 2), "mm²"),
                                                     ("diameters", (middle + PLOT_PANEL_GAP / 2, bottom), "mm")):
            series = [(name, colour) for name, colour, which in _SERIES if which == panel]
            parts += _panelSvg(result.frames.arcLengthsMm / total, result.lumen.columns(), series,
                               (left, right, panelTop, panelBottom), unit)
        x = left + (right - left) * self.arcLengthMm / total
        parts += [f'<line class="cs-profile-plane" x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{bottom}" '
                  'stroke="#fff" stroke-dasharray="3,2"/>',
                  f'<text x="{left}" y="{PLOT_HEIGHT - 8}" fill="#ccc">0</text>',
                  f'<text x="{right}" y="{PLOT_HEIGHT - 8}" fill="#ccc" text-anchor="end">{total:.0f} mm</text>',
                  f'<text x="{(left + right) / 2:.0f}" y="{PLOT_HEIGHT - 8}" fill="#ccc" text-anchor="middle">'
                  'arc length</text>', "</svg>"]
        return "".join(parts)

    def status(self) -> dict:
        result = self.result
        return {"settings": dataclasses.asdict(self.settings), "error": self.error, "computeCount": self.computeCount,
                "arcLengthMm": self.arcLengthMm, "planeIndex": self.planeIndex(), "curveLengthMm": self.curveLengthMm,
                "planeCount": 0 if result is None else int(result.frames.count),
                "seconds": None if result is None else float(result.seconds),
                "planeCenter_RAS": None if result is None else result.frames.centers[self.planeIndex()].tolist(),
                "planeNormal_RAS": None if result is None else result.frames.tangents[self.planeIndex()].tolist(),
                "measures": self.planeMeasures(),
                "profile": None if result is None or result.lumen is None else {
                    "arcLengthsMm": result.frames.arcLengthsMm.tolist(),
                    **{name: [_finite(v) for v in result.lumen.columns()[name]] for name in LUMEN_COLUMNS}}}


def wrappedRotationDeg(angleDeg: float) -> float:
    """The angle in [-180, 180): the rotation control's range."""
    return float((angleDeg + 180.0) % 360.0 - 180.0)


class RotationPlayer:
    """Steps the controller's ruled section through count rotations over 180 degrees (see the module notes).
    baseRotation() gives the user's rotation (the page's control), read at every frame; schedule(delay, callback)
    is the event loop's call_later; onFrame(player) is told after each frame."""

    def __init__(self, controller, baseRotation, schedule, onFrame=None):
        self.controller = controller
        self.baseRotation = baseRotation
        self.schedule = schedule
        self.onFrame = onFrame
        self.count = 12
        self.frameSeconds = DEFAULT_FRAME_SECONDS
        self.index = -1
        self.playing = False
        self.framesShown = 0
        self._handle = None

    @property
    def angleDeg(self) -> float | None:
        if self.index < 0:
            return None
        return wrappedRotationDeg(float(rotationSeriesDeg(float(self.baseRotation()), self.count)[self.index]))

    def start(self, count: int, frameSeconds: float | None = None) -> None:
        try:
            count = int(count)
        except (TypeError, ValueError):
            raise CurvedSectionsError(f"the number of rotations must be an integer, got {count!r}") from None
        if not 2 <= count <= MAX_ROTATIONS:
            raise CurvedSectionsError(f"the number of rotations must be from 2 to {MAX_ROTATIONS}, got {count}")
        if self.controller.parameters.sectionType != "ruled":
            raise CurvedSectionsError("the rotational series is of the ruled section: choose Ruled first")
        if self.controller.activeCurveNode is None:
            raise CurvedSectionsError("the rotational series needs a curve: place one first")
        self.stop(restore=False)
        self.count = count
        if frameSeconds is not None:
            self.frameSeconds = max(float(frameSeconds), 0.05)
        self.index, self.playing, self.framesShown = -1, True, 0
        self.step()

    def step(self) -> None:
        """Shows the next rotation (a frame), then schedules the next one while playing."""
        self._handle = None
        if not self.playing:
            return
        controller = self.controller
        if controller.parameters.sectionType != "ruled" or controller.activeCurveNode is None:
            self._stopAndTell()
            return
        self.index = (self.index + 1) % self.count
        controller.parameters.rotationDeg = self.angleDeg
        try:
            controller.update()
        except Exception:  # a frame that fails stops the series, the page stays usable
            logging.exception("CurvedSections web: a frame of the rotational series failed")
            self._stopAndTell()
            return
        self.framesShown += 1
        if self.onFrame is not None:
            self.onFrame(self)
        if self.playing:
            self._handle = self.schedule(self.frameSeconds, self.step)

    def _stopAndTell(self) -> None:
        self.stop()
        if self.onFrame is not None:
            self.onFrame(self)

    def stop(self, restore: bool = True) -> None:
        """Stops playing; the section goes back to the user's rotation."""
        if self._handle is not None and hasattr(self._handle, "cancel"):
            self._handle.cancel()
        self._handle = None
        wasPlaying, self.playing = self.playing, False
        if restore and wasPlaying:
            self.index = -1
            self.controller.parameters.rotationDeg = float(self.baseRotation())
            self.controller.requestUpdate()

    def status(self) -> dict:
        return {"playing": self.playing, "count": self.count, "index": self.index, "angleDeg": self.angleDeg,
                "framesShown": self.framesShown, "frameSeconds": self.frameSeconds}
