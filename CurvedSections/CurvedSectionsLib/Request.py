"""The one description of a section request: every parameter's name, type, unit, range, default, choices and help,
with the names the front ends give it (command-line option and config-file key, parameter-node field, web page
label), the section types and their dispatch, and the one place where values are checked.

The command line builds its options from PARAMETERS, the web page its controls and checks, the library its
parameter classes (RuledSectionParameters, FreeformSectionParameters, below); the Slicer module's parameter node
(CurvedSectionsGui/Parameters.py, whose enums parameterNodeWrapper needs as Python classes) is checked against
it by Testing/test_Request.py. Standard library only: `curved-sections --help` imports it and stays fast.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

from CurvedSectionsLib.Errors import CurvedSectionsError

# --- The choices, each spelled out once ---------------------------------------------------------

INTERPOLATION_MODES = ("nearest", "linear", "cubic")
IMAGE_FORMATS = ("nrrd", "nii.gz")
SLAB_MODES = ("none", "max", "min", "mean")  # none: a thin section; the others reduce samples along the normal
SLAB_MODE_LABELS = {"none": "none (thin section)", "max": "maximum (MIP)", "min": "minimum (MinIP)", "mean": "mean"}
CURVE_COORDINATE_SYSTEMS = ("LPS", "RAS")
# How a free-form flattening orients the planes along which it keeps distances. automatic: the library takes
# the candidate normal that shows the most surface (geometry/flattening/Orientation); R, A, S: the normal along
# that axis; custom: a normal typed in (web page); planeNode, sliceView: the normal of a markups plane or of a
# slice view (Slicer module).
PLANE_ORIENTATIONS = ("automatic", "R", "A", "S", "custom", "planeNode", "sliceView")
PLANE_ORIENTATION_ALIASES = {"auto": "automatic"}  # what the web page saved before "automatic"
PLANE_AXIS_NORMALS_RAS = {"R": (1.0, 0.0, 0.0), "A": (0.0, 1.0, 0.0), "S": (0.0, 0.0, 1.0)}
MODULE_PLANE_ORIENTATIONS = ("automatic", "planeNode", "sliceView")
WEB_PLANE_ORIENTATIONS = ("automatic", "R", "A", "S", "custom")
PLANE_ORIENTATION_LABELS = {"automatic": "automatic (the planes that show the most surface)",
                            "R": "R-L (normal along R)", "A": "A-P (normal along A)", "S": "S-I (normal along S)",
                            "custom": "custom normal", "planeNode": "normal of a markups plane",
                            "sliceView": "normal of a slice view"}


# --- Parameters -----------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Parameter:
    """One parameter of a section request.

    name: the library's field (RuledSectionParameters / FreeformSectionParameters) and the parameter node's;
    option: the command line's long option without dashes, also the config-file key and the manifest column
    (None: not on the command line); label: what the module and the web page call it (and their messages).
    Ranges are closed: minimum <= value <= maximum, what the library, the command line and the web page accept;
    widgetRange, where given, is the narrower range the module's slider offers (its parameter node's WithinRange).
    """

    name: str
    kind: type  # float, int, bool, str, or tuple (a direction: three numbers, not all 0)
    default: Any
    label: str
    help: str
    sections: tuple  # the section types it applies to
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None
    option: str | None = None
    metavar: str | None = None
    invertedOption: bool = False  # a bool whose command-line flag means False (--no-orient: orientCurves False)
    parameterNodeField: str | None = None  # the parameter node's field, where it has one
    webControl: bool = False  # set on the web page
    widgetRange: tuple | None = None  # (minimum, maximum) of the module's slider, where narrower than the range

    def describe(self) -> str:
        """Its range or choices, for help texts and messages."""
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer" if self.kind is int else "a number"
        return f"{kind} from {self.minimum:g} to {self.maximum:g}{unit}"


RULED, FREEFORM = "ruled", "freeform"
BOTH = (RULED, FREEFORM)

PARAMETERS = (
    Parameter("rotationDeg", float, 0.0, "Rotation", "rotation of the ruling from the PCA default", (RULED,),
              unit="deg", minimum=-360.0, maximum=360.0, option="rotation", metavar="DEG",
              parameterNodeField="rotationDeg", webControl=True, widgetRange=(-180.0, 180.0)),
    Parameter("halfWidthMm", float, 40.0, "Half-width", "extent along the ruling on each side of the curve",
              (RULED,), unit="mm", minimum=0.001, maximum=1e5, option="half-width", metavar="MM",
              parameterNodeField="halfWidthMm", webControl=True, widgetRange=(0.1, 500.0)),
    Parameter("stepMm", float, 1.0, "Step", "pixel (or mesh) spacing on the surface", BOTH, unit="mm",
              minimum=0.001, maximum=1000.0, option="step", metavar="MM", parameterNodeField="stepMm", webControl=True,
              widgetRange=(0.05, 20.0)),
    Parameter("interpolation", str, "linear", "Interpolation", "how the volume is sampled", BOTH,
              choices=INTERPOLATION_MODES, option="interpolation", parameterNodeField="interpolation",
              webControl=True),
    Parameter("slabMode", str, "none", "Slab mode",
              "thick slab along the surface normal: maximum (MIP), minimum (MinIP) or mean", BOTH,
              choices=SLAB_MODES, option="slab-mode", parameterNodeField="slabMode", webControl=True),
    Parameter("slabThicknessMm", float, 5.0, "Slab thickness",
              "slab thickness, centred on the surface (needs a slab mode other than none; 0: a thin section)", BOTH,
              unit="mm", minimum=0.0, maximum=1000.0, option="slab-thickness", metavar="MM",
              parameterNodeField="slabThicknessMm", webControl=True, widgetRange=(0.0, 100.0)),
    Parameter("slabSampleCount", int, 9, "Slab samples", "samples across the slab (needs a slab mode)", BOTH,
              minimum=1, maximum=255, option="slab-samples", metavar="N", parameterNodeField="slabSampleCount",
              widgetRange=(1, 99)),
    Parameter("orientCurves", bool, True, "Orient curves",
              "reverse curves drawn the other way round (--no-orient: keep each curve's direction)", (FREEFORM,),
              option="no-orient", invertedOption=True, parameterNodeField="orientCurves", webControl=True),
    Parameter("referenceU", float, 0.5, "Reference u0",
              "position u0 of the reference curve along the boundary curves", (FREEFORM,), minimum=0.0,
              maximum=1.0, option="reference", metavar="U0", parameterNodeField="referenceU", webControl=True),
    Parameter("planeNormal_RAS", tuple, None, "Plane normal",
              "normal of the planes along which distances are kept, LPS like the files on the command line "
              "(default: the main axis of the reference curve)", (FREEFORM,), option="plane-normal", metavar="X,Y,Z"),
    Parameter("bandMm", float, 10.0, "Band",
              "half-width of the band around the reference curve in the distortion summary", (FREEFORM,),
              unit="mm", minimum=0.01, maximum=1e4, option="band", metavar="MM"),
    Parameter("gridSpacingMm", float, 10.0, "Grid spacing", "spacing of the lines drawn in the grid overlay",
              (FREEFORM,), unit="mm", minimum=0.01, maximum=1e4, parameterNodeField="gridSpacingMm",
              widgetRange=(1.0, 100.0)),
    Parameter("planeOrientation", str, "automatic", "Plane orientation",
              "orientation of the planes along which distances are kept", (FREEFORM,), choices=PLANE_ORIENTATIONS,
              parameterNodeField="planeOrientation", webControl=True),
    Parameter("format", str, "nrrd", "Image format", "file format of the image outputs", BOTH,
              choices=IMAGE_FORMATS, option="format"),
)
_BY_NAME = {parameter.name: parameter for parameter in PARAMETERS}
_BY_OPTION = {parameter.option: parameter for parameter in PARAMETERS if parameter.option}


def parameter(name: str) -> Parameter:
    return _BY_NAME[name]


def parameterOfOption(option: str) -> Parameter | None:
    return _BY_OPTION.get(option)


def parametersOf(sectionType: str) -> tuple:
    return tuple(p for p in PARAMETERS if sectionType in p.sections)


def default(name: str):
    return _BY_NAME[name].default


def formatNumber(value) -> str:
    """A number as messages show it: %g (no 300 digits), or repr for what is no number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return repr(value)
    return f"{_float(value):g}"


def _float(value) -> float:
    """A real number as a float; integers too large for one are infinite."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def checkValue(name, value, label: str | None = None):
    """value of parameter name (or of the Parameter given), checked against its type, range and choices (aliases
    taken): the one check of every value; returns it as its type; raises CurvedSectionsError naming it by label
    (default: its label)."""
    spec = name if isinstance(name, Parameter) else _BY_NAME[name]
    name = spec.name
    label = label or spec.label
    if spec.kind is tuple:
        return checkPlaneNormal(value, label)
    if spec.choices is not None:
        if name == "planeOrientation":
            value = PLANE_ORIENTATION_ALIASES.get(value, value)
        if not isinstance(value, str) or value not in spec.choices:
            raise CurvedSectionsError(f"{label} must be {spec.describe()}; got {value!r}")
        return value
    if spec.kind is bool:
        if isinstance(value, bool) or type(value).__name__ in ("bool_", "bool"):
            return bool(value)
        raise CurvedSectionsError(f"{label} must be True or False, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise CurvedSectionsError(f"{label} must be {spec.describe()}, got {value!r}")
    number = _float(value)
    if spec.kind is int and (not math.isfinite(number) or not number.is_integer()):
        raise CurvedSectionsError(f"{label} must be {spec.describe()}, got {formatNumber(value)}")
    if not math.isfinite(number) or not spec.minimum <= number <= spec.maximum:
        raise CurvedSectionsError(f"{label} must be {spec.describe()}, got {formatNumber(value)}")
    return int(number) if spec.kind is int else number


def parseTriple(text, label: str, notAllZero: bool = False) -> list[float]:
    """An X,Y,Z option value (a point or a direction) as three finite numbers; raises CurvedSectionsError naming
    the option (label) otherwise, or where notAllZero and all three are 0."""
    try:
        values = [float(value) for value in str(text).split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(value) for value in values) or (notAllZero and not any(values)):
        raise CurvedSectionsError(f"{label} takes three finite numbers X,Y,Z{', not all 0' if notAllZero else ''}; "
                                  f"got {text!r}")
    return values


def checkPlaneNormal(normal, label: str = "plane normal"):
    """None, or three finite numbers not all 0 as a tuple (scaled where their size would overflow a norm)."""
    if normal is None:
        return None
    try:
        values = tuple(float(component) for component in normal)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or not all(map(math.isfinite, values)) or not any(values):
        shown = ", ".join(formatNumber(v) for v in normal) if isinstance(normal, (tuple, list)) else repr(normal)
        raise CurvedSectionsError(f"{label} must be three finite numbers x, y, z, not all 0; got {shown}")
    largest = max(abs(v) for v in values)
    if not 1e-100 < largest < 1e100:  # only its direction counts
        values = tuple(v / largest for v in values)
    return values


def _checkFields(parameters) -> None:
    for field in dataclasses.fields(parameters):
        if field.name in _BY_NAME:
            setattr(parameters, field.name, checkValue(field.name, getattr(parameters, field.name)))


@dataclasses.dataclass
class RuledSectionParameters:
    rotationDeg: float = default("rotationDeg")
    halfWidthMm: float = default("halfWidthMm")
    stepMm: float = default("stepMm")
    interpolation: str = default("interpolation")  # INTERPOLATION_MODES
    slabMode: str = default("slabMode")  # SLAB_MODES: a thick slab along the surface normal
    slabThicknessMm: float = default("slabThicknessMm")
    slabSampleCount: int = default("slabSampleCount")

    def validate(self) -> None:
        """Checks every field against PARAMETERS (raises CurvedSectionsError)."""
        _checkFields(self)


@dataclasses.dataclass
class FreeformSectionParameters:
    stepMm: float = default("stepMm")  # pixel spacing of the flattened image and mesh spacing on the surface, mm
    interpolation: str = default("interpolation")  # INTERPOLATION_MODES
    orientCurves: bool = default("orientCurves")  # reverse curves drawn the other way round
    referenceU: float = default("referenceU")  # u0 of the reference curve C_u0, in [0, 1]
    planeNormal_RAS: tuple | None = None  # normal of the planes along which distances are kept; None: automatic
    bandMm: float = default("bandMm")  # half-width of the band around C'_u0 summarized in the distortion report
    gridSpacingMm: float = default("gridSpacingMm")  # spacing along C_u0 of the lines drawn in the grid overlay
    includeCurvesModel: bool = False  # also output the boundary and side curves as a model
    slabMode: str = default("slabMode")  # SLAB_MODES: a thick slab along the surface normal
    slabThicknessMm: float = default("slabThicknessMm")
    slabSampleCount: int = default("slabSampleCount")
    # While a control point is dragged: the flattening cuts 1 iso-curve a pixel along its lines instead of 4
    # (Logic.PREVIEW_LINE_SAMPLES_PER_PIXEL): the flattening about 3 times faster, the same pixel size and extent (to
    # a row where a line ends), pixels within about 1e-2 of a pixel on smooth surfaces. The 3D mesh is twice as
    # coarse (Logic.PREVIEW_MESH_STEP_FACTOR); the distortion map and its summary are not computed (the distortion
    # node keeps the last full section's map; result.distortion and distortionSummary are None) and fold
    # warnings are not logged. The module and the web app compute the full section when the drag ends.
    preview: bool = False
    # A preview computes the distortion map too (not its summary): what the module and the web app ask for
    # while the distortion overlay is shown, so that it follows the drag (about 6 ms more for 513 x 513 pixels).
    previewDistortion: bool = False

    def validate(self) -> None:
        """Checks every field against PARAMETERS (raises CurvedSectionsError)."""
        for name in ("preview", "previewDistortion", "includeCurvesModel"):
            value = getattr(self, name)
            if not (isinstance(value, bool) or type(value).__name__ in ("bool_", "bool")):
                raise CurvedSectionsError(f"{name} must be True or False, got {value!r}")
        _checkFields(self)


# --- Section types and the one dispatch on them ------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SectionType:
    """A kind of section: its parameters class, the SectionLogic method that computes it (called as
    method(volumeNode, curves, parameters, outputs, progress), curves a single node when singleCurve) and how
    many curves it takes."""

    name: str
    label: str
    help: str
    parametersClass: type
    computeMethod: str
    singleCurve: bool
    minimumCurves: int


SECTION_TYPES = {
    RULED: SectionType(RULED, "Ruled: along one curve", "ruled surface along one curve (paper section 3)",
                       RuledSectionParameters, "computeRuledSection", singleCurve=True, minimumCurves=1),
    FREEFORM: SectionType(FREEFORM, "Free-form: through several curves",
                          "Coons surface through several boundary curves (paper section 4)",
                          FreeformSectionParameters, "computeFreeformSection", singleCurve=False, minimumCurves=2),
}


def sectionType(name: str) -> SectionType:
    if name not in SECTION_TYPES:
        raise CurvedSectionsError(f"section type must be one of {', '.join(SECTION_TYPES)}; got {name!r}")
    return SECTION_TYPES[name]


def sectionParameters(sectionTypeName: str, values: dict):
    """The parameters object of a section type from {field name: value}; values of other fields are left out
    (those of the other section type, display settings)."""
    parametersClass = sectionType(sectionTypeName).parametersClass
    names = {field.name for field in dataclasses.fields(parametersClass)}
    return parametersClass(**{name: value for name, value in values.items() if name in names})
