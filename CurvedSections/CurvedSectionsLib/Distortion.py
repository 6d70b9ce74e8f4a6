"""The distortion of a flattening (paper section 4): how much the map from the flattened image to the surface
stretches areas, angles and lengths, per pixel, and its summary inside a band around the reference curve and
overall. Pure numpy, no MRML."""

from __future__ import annotations

import numpy as np

from .Mapping import mappingDerivatives

DISTORTION_COMPONENTS = ("areaRatio", "angularDistortion", "lengthRatioAcrossLines")


def distortionMaps(mapping_RAS: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """(rows, columns, 3): area ratio, angular distortion (sigma1 / sigma2) and length ratio across the
    lines (|dP/dx|) of the map from the image to the surface, by finite differences; NaN uncovered."""
    along, across = mappingDerivatives(mapping_RAS, stepMm)  # along the lines (rows, y), across them (x)

    def dot(a, b):  # np.sum(a * b, axis=-1), in its order, without its length-3 inner loops
        return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    e, f, g = dot(across, across), dot(across, along), dot(along, along)
    root = np.sqrt(np.maximum(((e - g) / 2) ** 2 + f * f, 0.0))
    sigma1 = np.sqrt(np.maximum((e + g) / 2 + root, 0.0))
    sigma2 = np.sqrt(np.maximum((e + g) / 2 - root, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        maps = np.stack((sigma1 * sigma2, sigma1 / sigma2, np.sqrt(e)), axis=-1)
    maps[~covered] = np.nan
    return maps


def distortionSummary(maps: np.ndarray, distanceMm: np.ndarray, bandMm: float) -> dict:
    """Mean, 95th percentile and max of each distortion measure inside the band and overall."""
    summary = {}
    for index, name in enumerate(DISTORTION_COMPONENTS):
        values = maps[..., index]
        finite = np.isfinite(values)
        for region, select in (("band", finite & (distanceMm <= bandMm)), ("overall", finite)):
            selected = values[select]
            summary.setdefault(name, {})[region] = (
                {"mean": float(selected.mean()), "p95": float(np.percentile(selected, 95)),
                 "max": float(selected.max())} if selected.size else None)
    summary["bandMm"] = float(bandMm)
    return summary
