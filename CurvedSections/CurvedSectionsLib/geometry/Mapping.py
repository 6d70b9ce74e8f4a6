"""Between a flattened image and the patient: every pixel back to 3D, and 3D points back to pixels.
Pure numpy, no MRML.

A mapping is the (rows, columns, 3) array of the 3D point of each pixel centre (NaN where the pixel is
off the surface). Continuous pixel positions (i, j) (column, row; integers at pixel centres) map to 3D
by bilinear interpolation between the four surrounding pixel centres, so a point placed between
pixels lands between their 3D points, not on the nearest one.
"""

from __future__ import annotations

import numpy as np

from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm
from CurvedSectionsLib.Errors import CurvedSectionsError

# Paths drawn on a flattened image are followed on the surface every this many pixels.
PATH_SAMPLES_PER_PIXEL = 10


def pixelToPoint(mapping: np.ndarray, pixels_IJ: np.ndarray) -> np.ndarray:
    """3D points (..., 3) of continuous pixel positions (..., 2) = (i, j); NaN off the surface."""
    pixels_IJ = np.asarray(pixels_IJ, dtype=float)
    rows, columns = mapping.shape[:2]
    i, j = pixels_IJ[..., 0], pixels_IJ[..., 1]
    inside = (i >= -1e-9) & (i <= columns - 1 + 1e-9) & (j >= -1e-9) & (j <= rows - 1 + 1e-9)
    i0 = np.clip(np.floor(np.where(inside, i, 0)).astype(int), 0, max(columns - 2, 0))
    j0 = np.clip(np.floor(np.where(inside, j, 0)).astype(int), 0, max(rows - 2, 0))
    i1, j1 = np.minimum(i0 + 1, columns - 1), np.minimum(j0 + 1, rows - 1)
    fi, fj = (np.clip(i - i0, 0, 1))[..., None], (np.clip(j - j0, 0, 1))[..., None]
    points = ((1 - fi) * (1 - fj) * mapping[j0, i0] + fi * (1 - fj) * mapping[j0, i1]
              + (1 - fi) * fj * mapping[j1, i0] + fi * fj * mapping[j1, i1])
    points[~inside] = np.nan
    return points


def densePixelPath(pixels_IJ: np.ndarray, samplesPerPixel: int = PATH_SAMPLES_PER_PIXEL) -> np.ndarray:
    """The straight segments between consecutive pixel positions, sampled samplesPerPixel per pixel."""
    pixels_IJ = np.asarray(pixels_IJ, dtype=float).reshape(-1, 2)
    pieces = [pixels_IJ[:1]]
    for start, end in zip(pixels_IJ[:-1], pixels_IJ[1:]):
        count = max(1, int(np.ceil(np.linalg.norm(end - start) * samplesPerPixel)))
        fractions = np.arange(1, count + 1)[:, None] / count
        pieces.append(start + fractions * (end - start))
    return np.concatenate(pieces)


def pathOnSurface(mapping: np.ndarray, pixels_IJ: np.ndarray) -> np.ndarray:
    """The 3D path on the surface under a polyline drawn on the image (N, 3); raises off the surface."""
    points = pixelToPoint(mapping, densePixelPath(pixels_IJ))
    if not np.all(np.isfinite(points)):
        raise CurvedSectionsError("the path leaves the surface: part of it lies on pixels with no 3D point")
    return points


def imageLengthMm(pixels_IJ: np.ndarray, stepMm: float) -> float:
    return float(cumulativeArcLengthMm(np.asarray(pixels_IJ, dtype=float).reshape(-1, 2))[-1] * stepMm)


def surfaceLengthMm(mapping: np.ndarray, pixels_IJ: np.ndarray) -> float:
    return float(cumulativeArcLengthMm(pathOnSurface(mapping, pixels_IJ))[-1])


def pointToPixel(mapping: np.ndarray, point_RAS, toleranceMm: float = 1.0):
    """(i, j, distance off the surface in mm) of the surface point nearest a 3D point.

    The nearest pixel centre is refined inside the four cells around it (Gauss-Newton on the bilinear
    patch, clamped to each cell). Raises CurvedSectionsError where the point is farther from the surface
    than toleranceMm ("not on this surface").
    """
    point = np.asarray(point_RAS, dtype=float).reshape(3)
    if not np.all(np.isfinite(point)):
        raise CurvedSectionsError("the point has non-finite coordinates")
    rows, columns = mapping.shape[:2]
    flat = mapping.reshape(-1, 3)
    valid = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    if not len(valid):
        raise CurvedSectionsError("the flattened image has no pixel on the surface")
    nearest = valid[np.argmin(np.sum((flat[valid] - point) ** 2, axis=1))]
    j0, i0 = divmod(int(nearest), columns)
    best = (float(np.linalg.norm(flat[nearest] - point)), float(i0), float(j0))
    for cellJ in (j0 - 1, j0):
        for cellI in (i0 - 1, i0):
            if 0 <= cellI < columns - 1 and 0 <= cellJ < rows - 1:
                candidate = _nearestInCell(mapping, point, cellI, cellJ)
                if candidate is not None and candidate[0] < best[0]:
                    best = candidate
    distanceMm, i, j = best
    if distanceMm > toleranceMm:
        raise CurvedSectionsError(f"the point is not on this surface: {distanceMm:.2f} mm from it "
                                  f"(tolerance {toleranceMm} mm)")
    _checkUnambiguous(mapping, flat, valid, point, (i, j), toleranceMm)
    return i, j, distanceMm


def _checkUnambiguous(mapping, flat, valid, point, found_IJ, toleranceMm: float) -> None:
    """Where the surface folds, pixels far apart in the image are close to the same 3D point: refuse to
    pick one of them."""
    columns = mapping.shape[1]
    neighbourGaps = np.linalg.norm(np.diff(mapping, axis=1), axis=-1)
    pixelMm = float(np.nanmedian(neighbourGaps)) if np.isfinite(neighbourGaps).any() else 1.0
    reachMm = toleranceMm + 2.0 * pixelMm  # a single sheet holds such pixels within about this of the point
    distances = np.linalg.norm(flat[valid] - point, axis=1)
    near = valid[distances <= reachMm]
    rowsNear, columnsNear = np.divmod(near, columns)
    imageDistanceMm = np.hypot(columnsNear - found_IJ[0], rowsNear - found_IJ[1]) * pixelMm
    far = imageDistanceMm > 2.0 * reachMm + 2.0 * pixelMm
    if far.any():
        other = int(np.argmax(np.where(far, imageDistanceMm, -1)))
        raise CurvedSectionsError(
            f"the point is ambiguous: the surface folds, and it lies near pixel ({found_IJ[0]:.1f}, "
            f"{found_IJ[1]:.1f}) and near pixel ({columnsNear[other]}, {rowsNear[other]}) of the flattened image")


def _nearestInCell(mapping, point, cellI: int, cellJ: int, iterations: int = 8):
    corners = mapping[cellJ:cellJ + 2, cellI:cellI + 2]
    if not np.all(np.isfinite(corners)):
        return None
    p00, p01, p10, p11 = corners[0, 0], corners[0, 1], corners[1, 0], corners[1, 1]
    s = t = 0.5  # s along i, t along j
    for _ in range(iterations):
        value = (1 - s) * (1 - t) * p00 + s * (1 - t) * p01 + (1 - s) * t * p10 + s * t * p11
        ds = (1 - t) * (p01 - p00) + t * (p11 - p10)
        dt = (1 - s) * (p10 - p00) + s * (p11 - p01)
        jacobian = np.column_stack((ds, dt))
        update, *_ = np.linalg.lstsq(jacobian, point - value, rcond=None)
        s, t = float(np.clip(s + update[0], 0, 1)), float(np.clip(t + update[1], 0, 1))
    value = (1 - s) * (1 - t) * p00 + s * (1 - t) * p01 + (1 - s) * t * p10 + s * t * p11
    return float(np.linalg.norm(value - point)), cellI + s, cellJ + t


def centralDifferences(array: np.ndarray, axis: int, stepMm: float = 1.0) -> np.ndarray:
    """d(array)/d(index along axis) / stepMm, same shape: central differences, one-sided at the array's ends and
    where a neighbour is not finite (NaN or inf), NaN where neither neighbour is usable or the axis has fewer
    than 2 values. Central means (forward + backward) * 0.5 of the divided differences, in that order
    (Distortion's compiled kernels repeat this arithmetic bit for bit)."""
    # forward (P[k + 1] - P[k]) / step and backward (P[k] - P[k - 1]) / step are the same differences,
    # shifted: central where both exist, else the one that does
    def along(part):
        index = [slice(None)] * array.ndim
        index[axis] = part
        return tuple(index)
    if array.shape[axis] < 2:
        return np.full(array.shape, np.nan, dtype=(np.zeros(0, array.dtype) / stepMm).dtype)
    step = np.diff(array, axis=axis) / stepMm
    result = np.empty(array.shape, dtype=step.dtype)
    result[along(slice(0, 1))] = step[along(slice(0, 1))]  # no backward, no forward difference there
    result[along(slice(-1, None))] = step[along(slice(-1, None))]
    forward, backward = step[along(slice(1, None))], step[along(slice(None, -1))]
    central = np.add(forward, backward, out=result[along(slice(1, -1))])
    central *= 0.5
    bad = ~np.isfinite(central)
    if bad.any():
        central[bad] = np.where(np.isfinite(forward[bad]), forward[bad], backward[bad])
    return result


def mappingDerivatives(mapping: np.ndarray, stepMm: float = 1.0):
    """(dP/dj, dP/di) per pixel, in mm of surface per mm of image: central differences, one-sided at the
    image's and the surface's borders, NaN where no neighbour is on the surface (centralDifferences)."""
    return centralDifferences(mapping, 0, stepMm), centralDifferences(mapping, 1, stepMm)


def surfaceNormals(mapping: np.ndarray) -> np.ndarray:
    """Unit normals (rows, columns, 3) of the mapped surface, by finite differences (NaN where unknown)."""
    alongJ, alongI = mappingDerivatives(mapping)
    normal = np.cross(alongI, alongJ)
    with np.errstate(invalid="ignore", divide="ignore"):
        return normal / np.linalg.norm(normal, axis=-1, keepdims=True)


def foldedFraction(mapping: np.ndarray) -> float:
    """Fraction of pixel cells whose normal turns against its neighbour's: where the surface folds, a
    3D point can belong to several pixels and the inverse map is ambiguous."""
    normals = surfaceNormals(mapping)
    dots = np.concatenate([np.sum(normals[:, 1:] * normals[:, :-1], axis=-1).ravel(),
                           np.sum(normals[1:] * normals[:-1], axis=-1).ravel()])
    dots = dots[np.isfinite(dots)]
    return float(np.mean(dots < 0)) if dots.size else 0.0
