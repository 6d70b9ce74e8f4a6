"""The distortion map and summary written plainly: the references of their compiled and numpy paths."""

import numpy as np

from CurvedSectionsLib.geometry.Distortion import DISTORTION_COMPONENTS, PERCENTILE
from CurvedSectionsLib.geometry.Mapping import mappingDerivatives


def distortionSummaryReference(maps: np.ndarray, distanceMm: np.ndarray, bandMm: float) -> dict:
    """distortionSummary with np.percentile of each region's values."""
    summary = {}
    for index, name in enumerate(DISTORTION_COMPONENTS):
        values = maps[..., index]
        finite = np.isfinite(values)
        for region, select in (("band", finite & (distanceMm <= bandMm)), ("overall", finite)):
            selected = values[select]
            summary.setdefault(name, {})[region] = (
                {"mean": float(selected.mean()), "p95": float(np.percentile(selected, PERCENTILE)),
                 "max": float(selected.max())} if selected.size else None)
    summary["bandMm"] = float(bandMm)
    return summary


def distortionMapsReference(mapping_RAS: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """distortionMaps written plainly: the singular values of the map's derivatives, by finite differences."""
    along, across = mappingDerivatives(mapping_RAS, stepMm)  # along the lines (rows, y), across them (x)
    e, f, g = (np.einsum("...k,...k->...", a, b) for a, b in ((across, across), (across, along), (along, along)))
    root = np.sqrt(np.maximum(((e - g) / 2) ** 2 + f * f, 0.0))
    sigma1 = np.sqrt(np.maximum((e + g) / 2 + root, 0.0))
    sigma2 = np.sqrt(np.maximum((e + g) / 2 - root, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        maps = np.stack((sigma1 * sigma2, sigma1 / sigma2, np.sqrt(e)), axis=-1)
    maps[~np.asarray(covered, dtype=bool)] = np.nan
    return maps
