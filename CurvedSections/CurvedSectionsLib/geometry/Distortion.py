"""The distortion of a flattening (paper section 4): how much the map from the flattened image to the surface
stretches areas, angles and lengths, per pixel, and its summary inside a band around the reference curve and
overall. No MRML.

distortionMaps runs DistortionKernels.distortionRows where numba is installed and the kernels are on
(compute.Backend), else numpy: the same finite differences (Mapping.centralDifferences) and formulas, to about
1e-12 relative (Testing/test_DistortionFastPath.py). distortionSummary takes each measure's finite values once
(compiled: every measure and both regions in one pass), their mean with numpy, and the 95th percentile from the
two order statistics that np.percentile's linear method interpolates, found by np.partition of the values above a
threshold taken from a sample (of all values where that sample misses): np.percentile's numbers, without
partitioning a copy of all the values.

Above THREADED_PIXELS both share their blocks of rows (and the summary its six regions) between the calling
thread and the sampling threads: the compiled kernel of the maps is bound by its divisions and square roots,
and numpy's partitions and passes release the GIL.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.compute import Threads
from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Mapping import mappingDerivatives

DISTORTION_COMPONENTS = ("areaRatio", "angularDistortion", "lengthRatioAcrossLines")
PERCENTILE = 95  # the summary's "p95"

# images of fewer pixels are computed in the calling thread alone (threads would cost more than they save)
THREADED_PIXELS = 1 << 16
THREADED_BLOCK_PIXELS = 1 << 13  # compiled maps on threads: at least this many pixels a block of rows
# order statistics: below this many values, np.partition of them all; above, first a sample of every
# _SAMPLE_STRIDE-th value gives a threshold a few standard deviations below the rank
_PREFILTER_VALUES = 4096
_SAMPLE_STRIDE = 64


# The distortion overlay (a front end's colour layer over the flattened image): one measure, its colour scale
# from low to high (values beyond it take its end colours), uncovered pixels OVERLAY_UNCOVERED (transparent:
# below OVERLAY_THRESHOLD, which every measure is above: none is negative).
OVERLAY_RANGES = {"angularDistortion": (1.0, 1.5), "areaRatio": (0.5, 1.5), "lengthRatioAcrossLines": (0.5, 1.5)}
OVERLAY_UNCOVERED = -1.0
OVERLAY_THRESHOLD = -0.5
# Its colours: blue, cyan, green, yellow, red, evenly from the low end of the range to the high end, over
# OVERLAY_COLOURS entries (Slicer's own "Rainbow" table runs from red to purple); shown half opaque.
OVERLAY_COLOUR_STOPS = ((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.0), (1.0, 0.0, 0.0))
OVERLAY_COLOURS = 256
OVERLAY_OPACITY = 0.5


def overlayValues(maps: np.ndarray, measure: str) -> np.ndarray:
    """(rows, columns) float32: the measure (one of DISTORTION_COMPONENTS) of a distortion map (rows, columns, 3),
    OVERLAY_UNCOVERED where it is not finite (off the surface)."""
    if measure not in DISTORTION_COMPONENTS:
        raise CurvedSectionsError(f"unknown distortion measure {measure!r}: one of {', '.join(DISTORTION_COMPONENTS)}")
    maps = np.asarray(maps)
    if maps.ndim != 3 or maps.shape[2] != len(DISTORTION_COMPONENTS):
        raise CurvedSectionsError(
            f"a distortion map is (rows, columns, {len(DISTORTION_COMPONENTS)}), got {maps.shape}")
    values = maps[..., DISTORTION_COMPONENTS.index(measure)].astype(np.float32)
    values[~np.isfinite(values)] = OVERLAY_UNCOVERED
    return values


def overlayColourTable() -> np.ndarray:
    """(OVERLAY_COLOURS, 3) in [0, 1]: OVERLAY_COLOUR_STOPS joined by straight segments of equal length."""
    stops = np.array(OVERLAY_COLOUR_STOPS)
    position = np.arange(OVERLAY_COLOURS) / (OVERLAY_COLOURS - 1) * (len(stops) - 1)
    segment = np.minimum(position.astype(int), len(stops) - 2)
    fraction = (position - segment)[:, np.newaxis]
    return stops[segment] * (1 - fraction) + stops[segment + 1] * fraction


def overlayPicture(picture: np.ndarray, maps: np.ndarray, measure: str = "angularDistortion") -> np.ndarray:
    """(rows, columns, 3) uint8: a picture of the flattened image (rows, columns) grey or (rows, columns, 3) RGB,
    uint8) with the distortion overlay of the measure over it, OVERLAY_OPACITY opaque where the map is finite,
    as the module's flattened view shows it (the value's place in its range picks one of OVERLAY_COLOURS)."""
    values = overlayValues(maps, measure)
    picture = np.asarray(picture)
    if picture.shape[:2] != values.shape or picture.ndim not in (2, 3) or picture.dtype != np.uint8:
        raise CurvedSectionsError(f"the picture ({picture.shape}, {picture.dtype}) must be uint8 and the distortion "
                                  f"map's size {values.shape}")
    rgb = np.repeat(picture[..., np.newaxis], 3, axis=-1) if picture.ndim == 2 else picture[..., :3]
    low, high = OVERLAY_RANGES[measure]
    index = np.rint(np.clip((values - low) / (high - low), 0.0, 1.0) * (OVERLAY_COLOURS - 1)).astype(int)
    blended = (1 - OVERLAY_OPACITY) * rgb + OVERLAY_OPACITY * 255.0 * overlayColourTable()[index]
    covered = (values != OVERLAY_UNCOVERED)[..., np.newaxis]
    return np.where(covered, np.rint(blended), rgb).astype(np.uint8)


def distortionMaps(mapping_RAS: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """(rows, columns, 3): area ratio, angular distortion (sigma1 / sigma2) and length ratio across the
    lines (|dP/dx|) of the map from the image to the surface, by finite differences; NaN uncovered."""
    mapping, covered = np.asarray(mapping_RAS), np.asarray(covered, dtype=bool)
    if mapping.ndim != 3 or mapping.shape[2] != 3 or covered.shape != mapping.shape[:2]:
        raise CurvedSectionsError(f"a mapping is (rows, columns, 3) with a (rows, columns) coverage mask, got "
                                  f"{mapping.shape} and {covered.shape}")
    kernels = Backend.distortionKernels()
    if kernels is not None and mapping.dtype == np.float64 and mapping.size:
        return _compiledMaps(kernels, mapping, covered, float(stepMm))
    return _numpyMaps(mapping, covered, stepMm)


def _numpyMaps(mapping_RAS: np.ndarray, covered: np.ndarray, stepMm: float) -> np.ndarray:
    """distortionMaps in numpy: the first fundamental form of the map's derivatives, its singular values."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # NaN (off the surface) and huge points
        along, across = mappingDerivatives(mapping_RAS, stepMm)  # along the lines (rows, y), across them (x)
        e, f, g = (np.sum(a * b, axis=-1) for a, b in ((across, across), (across, along), (along, along)))
        root = np.sqrt(np.maximum(((e - g) / 2) ** 2 + f * f, 0.0))
        sigma1 = np.sqrt(np.maximum((e + g) / 2 + root, 0.0))
        sigma2 = np.sqrt(np.maximum((e + g) / 2 - root, 0.0))
        maps = np.stack((sigma1 * sigma2, sigma1 / sigma2, np.sqrt(e)), axis=-1)
    maps[~covered] = np.nan
    return maps


def _rowBlocks(rows: int, columns: int, pixels: int) -> list:
    """(first, end) row ranges of about pixels each."""
    step = max(1, pixels // max(columns, 1))
    return [(first, min(first + step, rows)) for first in range(0, rows, step)]


def _compiledMaps(kernels, mapping, covered, stepMm):
    rows, columns = mapping.shape[:2]
    mapping, covered = np.ascontiguousarray(mapping), np.ascontiguousarray(covered)
    maps = np.empty(mapping.shape)
    threads = _threads(rows * columns)
    # blocks of an eighth of a thread's share: a thread slowed by other processes leaves little behind
    blocks = [(0, rows)] if threads <= 1 else _rowBlocks(
        rows, columns, max(THREADED_BLOCK_PIXELS, -(-rows * columns // (8 * threads))))
    _inTurn(lambda index: kernels.distortionRows(mapping, covered, stepMm, *blocks[index], maps), len(blocks),
            threads)
    return maps


def _threads(pixels: int) -> int:
    """Threads for an image of pixels: the sampling threads' count for large ones, 1 for small ones or on a side thread
    (Threads.onSideThread: the sampling threads themselves, which must not wait on their pool, and the logic's mesh
    thread)."""
    if pixels < THREADED_PIXELS or Threads.onSideThread():
        return 1
    return Threads.threadCount()


def _inTurn(work, count: int, threads: int) -> None:
    """work(index) for index in range(count), taken in turn by this thread and threads - 1 sampling threads (the
    kernels and numpy's partitions and passes release the GIL): a thread slowed by other processes takes
    fewer of them."""
    if threads <= 1 or count <= 1:
        for index in range(count):
            work(index)
        return
    nextIndex = itertools.count()

    def worker():
        for index in iter(nextIndex.__next__, None):
            if index >= count:
                return
            work(index)
    helpers = [Threads.pool().submit(worker) for _ in range(min(threads, count) - 1)]
    worker()
    for helper in helpers:
        helper.result()


def distortionSummary(maps: np.ndarray, distanceMm: np.ndarray, bandMm: float) -> dict:
    """Mean, 95th percentile and max of each distortion measure inside the band and overall."""
    maps, distanceMm = np.asarray(maps), np.asarray(distanceMm)
    kernels = Backend.distortionKernels()
    threads = _threads(maps.size // 3)
    if (kernels is not None and maps.dtype == np.float64 and maps.ndim == 3
            and maps.shape[2] == len(DISTORTION_COMPONENTS) and distanceMm.shape == maps.shape[:2]
            and distanceMm.dtype == np.float64):
        region = _compiledRegions(kernels, maps, distanceMm, float(bandMm), threads)
    else:
        inBand = distanceMm <= bandMm
        finite = {}  # the mask of each measure's finite values, for both of its regions

        def region(index, name):
            values = maps[..., index]
            if index not in finite:
                finite[index] = np.isfinite(values)
            return values[finite[index] & inBand if name == "band" else finite[index]], None
    # the overall regions first: the larger, they are then shared out evenly between the threads
    regions = [(index, name) for name in ("overall", "band") for index in range(len(DISTORTION_COMPONENTS))]
    statistics = {}

    def measure(task):
        statistics[regions[task]] = _statistics(*region(*regions[task]))
    _inTurn(measure, len(regions), threads)
    summary = {name: {part: statistics[index, part] for part in ("band", "overall")}
               for index, name in enumerate(DISTORTION_COMPONENTS)}
    summary["bandMm"] = float(bandMm)
    return summary


def _compiledRegions(kernels, maps, distanceMm, bandMm, threads: int = 1):
    """region(k, "band" or "overall"): the finite values of measure k in the band or overall, in row-major order
    (those numpy's boolean indexing gives), and their maximum, from one compiled pass: one block of rows a
    thread, each block's values written from its first pixel's place (and its count of band pixels before it),
    then moved next to the previous block's by region()."""
    rows, columns, measures = maps.shape
    maps = np.ascontiguousarray(maps)
    inBand = distanceMm <= bandMm
    blocks = _rowBlocks(rows, columns, -(-rows * columns // threads)) or [(0, rows)]
    overall = np.empty((measures, rows * columns))
    band = np.empty((measures, np.count_nonzero(inBand)))  # exactly the band's pixels: no page of it left unused
    # where each block's values start, as counts and maxima: [0] in the band, [1] overall
    starts = np.array([(np.count_nonzero(inBand[:first]), first * columns) for first, _ in blocks], dtype=np.int64)
    counts, maxima = np.empty((len(blocks), 2, measures), np.int64), np.empty((len(blocks), 2, measures))
    _inTurn(lambda index: kernels.summaryValues(maps, inBand, *blocks[index], overall, starts[index, 1], band,
                                                starts[index, 0], counts[index], maxima[index]),
            len(blocks), threads)

    def region(k, name):
        part = 0 if name == "band" else 1
        return (_joined(band[k] if part == 0 else overall[k], starts[:, part].tolist(), counts[:, part, k].tolist()),
                max(maxima[:, part, k].tolist()))
    return region


def _joined(buffer, starts, counts):
    """buffer's segments [starts[i], starts[i] + counts[i]) moved one after the other from its start."""
    end = 0
    for start, count in zip(starts, counts):
        if start != end:
            buffer[end:end + count] = buffer[start:start + count]  # numpy copies overlapping ranges correctly
        end += count
    return buffer[:end]


def _statistics(values: np.ndarray, maximum=None) -> dict | None:
    """np.mean's sum divided by the count (what it computes, without its checks), the 95th percentile, the max."""
    if not values.size:
        return None
    return {"mean": float(np.add.reduce(values) / values.size), "p95": float(percentileOfFinite(values, PERCENTILE)),
            "max": float(values.max() if maximum is None else maximum)}


def percentileOfFinite(values: np.ndarray, percent: float):
    """np.percentile(values, percent) (its default linear method) of 1-D finite float values, equal to it bit
    for bit: the same virtual index and interpolation (numpy's _lerp, in the values' type: float64 in Python
    floats, the same operations), between the two order statistics it needs (_orderStatistics) instead of
    partitioning a copy of all values."""
    if values.dtype.kind != "f" or values.ndim != 1 or not values.size:
        return np.percentile(values, percent)
    count = values.size
    if values.dtype == np.float64:
        virtual = (count - 1) * (percent / 100.0)
        if virtual >= count - 1:
            return values.max()
        lowerRank = math.floor(virtual)
        gamma = virtual - lowerRank
        lower, upper = (float(value) for value in _orderStatistics(values, lowerRank))
    else:
        virtual = (count - 1) * np.true_divide(percent, values.dtype.type(100))
        if virtual >= count - 1:
            return values.max()
        lowerRank = int(np.floor(virtual))
        gamma = values.dtype.type(virtual - lowerRank)
        lower, upper = _orderStatistics(values, lowerRank)
    difference = upper - lower
    result = upper - difference * (1 - gamma) if gamma >= 0.5 else lower + difference * gamma
    return values.dtype.type(result)


def _orderStatistics(values: np.ndarray, rank: int) -> tuple:
    """The rank-th and (rank + 1)-th smallest of values (rank + 1 < values.size). Where there are many values,
    those at or above a threshold from a strided sample (its rank lowered by sqrt(sample size) + 8: at the 95th
    percentile, 4.6 standard deviations of a random sample's quantile, more for a small sample) hold both ranks
    almost always: partitioning them is several times faster. The threshold is checked (every value below it
    ranks lower), else all are partitioned: the result is exact whatever the sample."""
    count = values.size
    if count >= _PREFILTER_VALUES:
        sample = values[::_SAMPLE_STRIDE]
        sampleRank = rank * sample.size // count - int(sample.size ** 0.5) - 8
        if sampleRank > 0:
            threshold = np.partition(sample, sampleRank)[sampleRank]
            candidates = values[values >= threshold]
            below = count - candidates.size
            if below <= rank:
                return adjacentOrderStatistics(candidates, rank - below)
    return adjacentOrderStatistics(values, rank)


def adjacentOrderStatistics(values: np.ndarray, rank: int) -> tuple:
    """The rank-th and (rank + 1)-th smallest of values (rank + 1 < values.size), from one partition."""
    partitioned = np.partition(values, rank)
    return partitioned[rank], partitioned[rank + 1:].min()
