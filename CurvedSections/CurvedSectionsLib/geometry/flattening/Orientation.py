"""The automatic plane orientation of a free-form flattening: the candidate normal that shows the most surface.

The paper leaves the plane normal n to the user; by default it was C_u0's main (PCA) axis. Where the boundary
curves differ in extent, C_u0 drifts sideways and its main axis tilts: the planes leave the surface through the
ends of the boundary curves and the image shows a fraction of it (28% on a rib cage). The candidates:
- "main axis": C_u0's main PCA axis (the former default);
- "end-to-end": C_u0's chord from its first point to its last;
- "curve planes": the mean normal of the boundary curves' own best-fit planes (their smallest PCA axes, each
  turned along C_u0): planes parallel to the curves cut the surface along them;
- "slice normal": where every boundary curve lies on one slice of a common axis (all its points share one R, A
  or S coordinate), that axis (the curves drawn on axial slices: the slices themselves).
Each is kept only where it keeps the paper's properties (flattenSurface refuses otherwise): every plane cuts the
surface across C_u0 (ReferenceCurve.checkPlanesCutAcross) and the lines stay away from tangent to C'_u0
(Lines.checkLinesCrossReference, MINIMUM_LINE_SINE). Among those, the one of largest coverage on a coarse
flattening (COARSE_FACTOR times the step, one iso-curve a pixel), deterministic. The incumbent, a previous choice
(its kind, the normal made again from the changed curves) or else the earliest candidate in the order above (the
former default first, so that sections it flattened well stay as they were), is kept unless another covers more
by STABILITY_MARGIN, or reaches GOOD_COVERAGE where it does not. Numpy only, no MRML.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.flattening import Coverage
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
from CurvedSectionsLib.geometry.flattening.ReferenceCurve import mainAxis

COARSE_FACTOR = 4
STABILITY_MARGIN = 0.05
GOOD_COVERAGE = 0.95
COARSE_MAX_PIXELS = 250_000
SLICE_TOLERANCE_MM = 1e-3
KIND_LABELS = {"main axis": "the main axis of C_u0", "end-to-end": "the end-to-end direction of C_u0",
               "curve planes": "the mean normal of the boundary curves' planes",
               "slice normal": "the normal of the slices the boundary curves lie on"}


@dataclasses.dataclass(frozen=True)
class OrientationChoice:
    kind: str  # a KIND_LABELS key
    normal_RAS: np.ndarray
    coverage: float  # on the coarse flattening
    coverages: dict  # kind: coarse coverage (None where the candidate breaks the paper's properties)
    ranked: tuple  # the kinds that keep the properties, best first (the chosen one first)

    def describe(self) -> str:
        others = [f"{100 * value:.0f}% for {KIND_LABELS[kind]}" for kind, value in self.coverages.items()
                  if kind != self.kind and value is not None]
        refused = [KIND_LABELS[kind] for kind, value in self.coverages.items() if value is None]
        text = f"automatic: {KIND_LABELS[self.kind]} (coverage {100 * self.coverage:.0f}%"
        text += (" vs " + ", ".join(others)) if others else ""
        text += ("; refused, planes not across C_u0 or lines near tangent: " + ", ".join(refused)) if refused else ""
        return text + ")"


def _oriented(normal, along) -> np.ndarray:
    normal = np.asarray(normal, dtype=float)
    normal = normal / np.linalg.norm(normal)
    return -normal if normal @ along < 0 else normal


def candidateNormals(surface, u0: float, only: str | None = None) -> dict:
    """{kind: unit normal}, in KIND_LABELS' order, those that exist for these curves (only: that kind's alone, the
    boundary curves' samples not looked at for C_u0's two)."""
    reference = surface.isoCurves([u0]).evaluate(0, np.linspace(0.0, surface.knotsMm[-1], 129))
    along = reference[-1] - reference[0]
    candidates = {"main axis": mainAxis(reference)}
    if np.linalg.norm(along) > 1e-9:
        candidates["end-to-end"] = _oriented(along, along)
    else:
        along = candidates["main axis"]
    if only in ("main axis", "end-to-end"):
        return candidates
    curvePoints = [curve.measureSamples(101) for curve in surface.curves]
    normals = []
    for points in curvePoints:
        centered = points - points.mean(axis=0)
        normals.append(_oriented(np.linalg.eigh(centered.T @ centered)[1][:, 0], along))
    mean = np.sum(normals, axis=0)
    if np.linalg.norm(mean) > 1e-6:
        candidates["curve planes"] = _oriented(mean, along)
    for axis in range(3):
        levels = [points[:, axis] for points in curvePoints]
        if all(np.ptp(level) < SLICE_TOLERANCE_MM for level in levels) and np.ptp([lv[0] for lv in levels]) > 1e-6:
            candidates["slice normal"] = _oriented(np.eye(3)[axis], along)
            break
    return candidates


def coarseCoverage(surface, u0: float, normal, stepMm: float, surfaceArea: float) -> float | None:
    """Coverage of the coarse flattening along normal; None where it breaks the paper's properties."""
    try:
        flattened = flattenSurface(surface, u0, normal, stepMm * COARSE_FACTOR, maxPixels=COARSE_MAX_PIXELS,
                                   lineSamplesPerPixel=1)
    except CurvedSectionsError:
        return None
    return Coverage.coverage(flattened, surfaceArea)


def chooseNormal(surface, u0: float, stepMm: float, previousKind: str | None = None,
                 candidates: dict | None = None) -> OrientationChoice:
    """The candidate of largest coarse coverage (the previous kind unless another covers STABILITY_MARGIN more);
    raises CurvedSectionsError where none keeps the paper's properties. candidates: candidateNormals(surface, u0)
    where the caller has them."""
    candidates = candidateNormals(surface, u0) if candidates is None else candidates
    area = Coverage.surfaceAreaMm2(surface)
    coverages = {}
    for kind, normal in candidates.items():  # a normal equal to an earlier one's (curves on slices: the curves'
        same = [other for other in coverages if np.array_equal(candidates[other], normal)]  # planes') flattened once
        coverages[kind] = coverages[same[0]] if same else coarseCoverage(surface, u0, normal, stepMm, area)
    ranked = sorted((kind for kind, value in coverages.items() if value is not None),
                    key=lambda kind: -coverages[kind])  # stable: candidates' order on ties
    if not ranked:
        raise CurvedSectionsError("no automatic plane orientation cuts the surface across the reference curve "
                                  "with lines away from tangent to it. Give a plane normal or another reference "
                                  "curve position")
    # the incumbent (the previous kind, else the earliest candidate: the former default first) kept where it is
    # within STABILITY_MARGIN of the best, and at least GOOD_COVERAGE where the best reaches it
    top = coverages[ranked[0]]
    threshold = top - STABILITY_MARGIN if top < GOOD_COVERAGE else max(top - STABILITY_MARGIN, GOOD_COVERAGE)
    incumbents = [previousKind] if previousKind in ranked else [kind for kind in coverages if kind in ranked]
    best = next((kind for kind in incumbents if coverages[kind] >= threshold), ranked[0])
    ranked = (best, *[kind for kind in ranked if kind != best])
    return OrientationChoice(best, candidates[best], coverages[best], coverages, ranked)


def sameKindNormal(surface, u0: float, kind: str):
    """The normal of kind for these curves (the previous choice kept during a drag, not evaluated); None where
    the kind does not exist for them."""
    return candidateNormals(surface, u0, only=kind).get(kind)


def flattenOriented(surface, u0: float, normal_RAS, stepMm: float, remembered=None, keep: bool = False, **options):
    """(flattened, choice text, kind or None): flattenSurface along normal_RAS where given; else along the
    automatic choice: remembered (kind, text) kept without evaluating where keep (a drag, or the same curves),
    else chooseNormal (remembered's kind the incumbent), the next candidates tried in turn where the full
    flattening refuses one its coarse one kept."""
    if normal_RAS is not None:
        return flattenSurface(surface, u0, normal_RAS, stepMm, **options), "given (planeNormal_RAS)", None
    if keep and remembered is not None:
        normal = sameKindNormal(surface, u0, remembered[0])
        if normal is not None:
            try:
                return flattenSurface(surface, u0, normal, stepMm, **options), remembered[1], remembered[0]
            except CurvedSectionsError:
                pass  # evaluated again below
    candidates = candidateNormals(surface, u0)
    choice = chooseNormal(surface, u0, stepMm, remembered[0] if remembered else None, candidates)
    for index, kind in enumerate(choice.ranked):
        try:
            flattened = flattenSurface(surface, u0, candidates[kind], stepMm, **options)
        except CurvedSectionsError:
            if index == len(choice.ranked) - 1:
                raise
            continue
        text = choice.describe() if kind == choice.kind else (
            dataclasses.replace(choice, kind=kind, coverage=choice.coverages[kind]).describe())
        return flattened, text, kind


def flattenRemembered(memory: dict, key, surface, parameters, reused: bool, **options):
    """(flattening, planeNormalChoice) for a section's parameters (referenceU, planeNormal_RAS, stepMm, preview):
    the automatic choice remembered in memory[key] (the curve set), kept without evaluating during a drag and
    while the curves are unchanged (reused; u0 or the step changed: the same kind of normal made for them)."""
    flattened, text, kind = flattenOriented(surface, parameters.referenceU, parameters.planeNormal_RAS,
                                            parameters.stepMm, memory.get(key), keep=parameters.preview or reused,
                                            **options)
    if kind is not None:
        memory[key] = (kind, text)
    return flattened, text
