"""Centerlines of binary masks: a minimal path along the medial axis, refined to sub-voxel accuracy. No MRML.

The method (README, "Centerlines from segmentations", says why these libraries):

1. The mask is cropped to its voxels (plus a background border), split into 26-connected pieces
   (scipy.ndimage.label), enclosed cavities are filled (scipy.ndimage.binary_fill_holes) and holes through the
   mask (loops) are counted from its Euler number (skimage.measure.euler_number).
2. The distance to the background, in mm (scipy.ndimage.distance_transform_edt), gives the cost 1 / d^2 of a
   minimal path (skimage.graph.MCP_Geometric, 26-connected, in mm): cheap along the medial axis, dear near the
   wall, impossible outside the mask.
3. The ends: the given points (snapped to the mask within snapDistanceMm), or the two ends of the mask's longest
   path: the voxel farthest (geodesically, in mm; on 2x2x2 blocks for large masks) from any voxel, then the
   voxel farthest from that one.
4. The voxel path is cut at each end where it leaves the medial axis toward the wall, resampled every half
   voxel, smoothed (Gaussian, 1.5 voxels), and each point is moved in its normal plane (within 1.5, then 0.5
   voxel) to the centre of the largest sphere that holds no voxel outside the mask (vmtk's maximal inscribed
   spheres, on the voxel centres), smoothed again (1 voxel; at last 2 voxels: where the ridge jumps, as between
   two lumens side by side, the curve bends gently). Ends not given are then
   extended along the end tangent to the mask's surface. Where the image cuts the mask, the mask is taken to
   go on: the centerline runs to the cut, its radius is that of the vessel.
5. The inscribed radius at each point: its distance to the nearest voxel centre outside the mask.
6. Branches (TEASAR-like, as kimimaro does): the voxels within 2 radii + 1 voxel of the paths found are
   covered; the uncovered voxel farthest from the main path's start is joined to the paths found by the same
   minimal path; it is a branch when it reaches beyond its parent's inscribed sphere by minBranchLengthMm
   (default: 3 of its own radii, at least 2 voxels), else its voxels are covered; until every voxel is covered.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
from scipy import ndimage, spatial

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.geometry.Curves import cumulativeArcLengthMm

SNAP_DISTANCE_MM = 5.0  # --from/--to farther than this from the mask are refused
END_RADIUS_FACTOR = 3.0  # and where arc length + this x radius is largest
END_RADIUS_FRACTION = 0.8  # a path's ends: where its radius reaches this fraction of the largest one near the end
SAMPLE_STEP_VOXELS = 0.5
SMOOTHING_VOXELS = 1.5
RIDGE_SEARCH_VOXELS = (1.5, 0.5)  # the points are moved onto the ridge within these radii, in turn
RIDGE_SAMPLES = 13  # samples across the search disk
FINAL_SMOOTHING_VOXELS = 2.0  # where the ridge jumps (two lumens side by side), the curve bends gently
BRANCH_COVER_SCALE = 2.0  # voxels within this x radius (+ 1 voxel) of a path are covered by it
BRANCH_MIN_RADII = 3.0  # default minimal branch length, in radii of the branch
MAX_BRANCH_ATTEMPTS = 200
EXTENSION_FIT_VOXELS = 4.0
COARSE_ENDS_VOXELS = 2_000_000  # larger crops find their ends on 2x2x2 blocks
_FULL_CONNECTIVITY = np.ones((3, 3, 3), dtype=bool)


@dataclasses.dataclass
class CenterlineBranch:
    """One curve: points (N, 3) RAS from its start to its end, the inscribed radius at each point, and the
    index of its parent branch (None for the main path; a branch starts on its parent)."""
    points_RAS: np.ndarray
    radiiMm: np.ndarray
    parent: int | None = None

    @property
    def lengthMm(self) -> float:
        return float(cumulativeArcLengthMm(self.points_RAS)[-1])


@dataclasses.dataclass
class CenterlineResult:
    branches: list  # [CenterlineBranch], the main path first
    warnings: list  # [str]: pieces, cavities, loops (returned, not logged: the caller says them)
    pieceCount: int
    seconds: float = 0.0

    @property
    def main(self) -> CenterlineBranch:
        return self.branches[0]


class _Grid:
    """The cropped, padded mask and its frame: crop indices [k, j, i] and local mm (index x spacing)."""

    def __init__(self, mask_KJI: np.ndarray, ijkToRas: np.ndarray):
        from CurvedSectionsLib.segmentation.Masks import boundingBox_KJI

        low, high = boundingBox_KJI(mask_KJI)
        low, high = np.maximum(low - 1, 0), np.minimum(high + 2, mask_KJI.shape)
        self.offset_KJI = low - 1  # full index = crop index + offset (the crop is padded by one voxel)
        # Which sides of the padded crop lie beyond the image: a mask cut there goes on, unseen.
        self.beyondImage = [(low[axis] == 0, high[axis] == mask_KJI.shape[axis]) for axis in range(3)]
        self.mask = np.pad(mask_KJI[low[0]:high[0], low[1]:high[1], low[2]:high[2]].astype(bool), 1)
        self.ijkToRas = np.asarray(ijkToRas, dtype=float)
        self.spacing_KJI = np.linalg.norm(self.ijkToRas[:3, :3], axis=0)[::-1].copy()
        self.voxelMm = float(np.mean(self.spacing_KJI))

    def toRas(self, points_mm: np.ndarray) -> np.ndarray:
        full_KJI = points_mm / self.spacing_KJI + self.offset_KJI
        return full_KJI[:, ::-1] @ self.ijkToRas[:3, :3].T + self.ijkToRas[:3, 3]

    def fromRas(self, points_RAS: np.ndarray) -> np.ndarray:
        """Local mm of RAS points."""
        ijk = (np.asarray(points_RAS, float) - self.ijkToRas[:3, 3]) @ np.linalg.inv(self.ijkToRas[:3, :3]).T
        return (ijk[:, ::-1] - self.offset_KJI) * self.spacing_KJI

    def sample(self, array: np.ndarray, points_mm: np.ndarray) -> np.ndarray:
        """Trilinear values of a crop array at local mm points (0 outside)."""
        return ndimage.map_coordinates(array, (points_mm / self.spacing_KJI).T, order=1, mode="constant")


# --- Pieces, holes and the ends ---------------------------------------------------------------

def _snap(grid: _Grid, point_RAS, what: str, name: str, snapDistanceMm: float) -> tuple:
    """The mask voxel (crop index) nearest to a given point, and the distance moved in mm."""
    point_mm = grid.fromRas(np.asarray(point_RAS, float).reshape(1, 3))[0]
    index = np.rint(point_mm / grid.spacing_KJI).astype(int)
    if np.all(index >= 0) and np.all(index < grid.mask.shape) and grid.mask[tuple(index)]:
        return tuple(index), 0.0
    surface = grid.mask & ~ndimage.binary_erosion(grid.mask)
    voxels = np.argwhere(surface)
    distances = np.linalg.norm(voxels * grid.spacing_KJI - point_mm, axis=1)
    nearest = int(np.argmin(distances))
    distance = max(float(distances[nearest]) - 0.5 * grid.voxelMm, 0.0)
    if distance > snapDistanceMm:
        raise CurvedSectionsError(f"{what} is {distance:.1f} mm from the mask of {name}; points within "
                                  f"{snapDistanceMm:g} mm of it are moved onto it")
    return tuple(voxels[nearest]), distance


def _choosePiece(grid: _Grid, endVoxels: list, name: str, warnings: list) -> tuple[np.ndarray, int]:
    labels, count = ndimage.label(grid.mask, _FULL_CONNECTIVITY)
    if count == 1:
        return grid.mask, 1
    sizes = np.bincount(labels.reshape(-1))[1:]
    pieces = {int(labels[voxel]) for voxel in endVoxels}
    if len(pieces) > 1:
        raise CurvedSectionsError(f"the mask of {name} is in {count} pieces, and the given points lie in different "
                                  "ones: no path joins them")
    chosen = pieces.pop() if pieces else int(np.argmax(sizes)) + 1
    how = "the piece that holds the given points" if endVoxels else "the largest piece"
    warnings.append(f"the mask of {name} is in {count} pieces (not connected to each other); the centerline follows "
                    f"{how} ({sizes[chosen - 1]} of {int(sizes.sum())} voxels)")
    return labels == chosen, count


def _fillHoles(piece: np.ndarray, name: str, warnings: list) -> np.ndarray:
    from skimage.measure import euler_number

    filled = ndimage.binary_fill_holes(piece)
    cavities = int(np.count_nonzero(filled & ~piece))
    if cavities:
        count = ndimage.label(filled & ~piece)[1]
        warnings.append(f"the mask of {name} has {count} enclosed cavit{'y' if count == 1 else 'ies'} "
                        f"({cavities} voxels), filled for the centerline")
    loops = 1 - int(euler_number(filled, connectivity=3))  # one piece, no cavity: Euler number = 1 - tunnels
    if loops > 0:
        warnings.append(f"the mask of {name} has {loops} hole{'s' if loops > 1 else ''} through it (a loop): the "
                        "centerline goes around, on the side of the wider lumen")
    return filled


def _ends(grid: _Grid, piece: np.ndarray, start, end) -> tuple:
    """(start voxel, end voxel, geodesic distances from the start): the given voxels, else the ends of the longest
    path (double sweep). The distances need only be rough: on voxels twice as large where the piece's box holds
    more than COARSE_ENDS_VOXELS (a block is in the mask when any of its voxels is)."""
    from skimage.graph import MCP_Geometric

    factor = 2 if piece.size > COARSE_ENDS_VOXELS else 1
    shape = -(-np.array(piece.shape) // factor)
    coarse = np.zeros(shape * factor, dtype=bool)
    coarse[:piece.shape[0], :piece.shape[1], :piece.shape[2]] = piece
    coarse = coarse.reshape(shape[0], factor, shape[1], factor, shape[2], factor).any(axis=(1, 3, 5))
    geodesic = MCP_Geometric(np.where(coarse, 1.0, np.inf), sampling=tuple(grid.spacing_KJI * factor))

    def fine(coarseVoxel) -> tuple:  # the voxel of the piece nearest to the block's centre
        low = np.array(coarseVoxel) * factor
        block = np.argwhere(piece[low[0]:low[0] + factor, low[1]:low[1] + factor, low[2]:low[2] + factor]) + low
        centre = low + (factor - 1) / 2.0
        return tuple(int(v) for v in block[np.argmin(np.linalg.norm(block - centre, axis=1))])

    def toCoarse(voxel) -> tuple:
        return tuple(int(v) // factor for v in voxel)

    if start is None:
        seed = toCoarse(end) if end is not None else tuple(np.argwhere(coarse)[0])
        start = fine(_farthest(geodesic.find_costs([seed])[0]))
    rootCosts = geodesic.find_costs([toCoarse(start)])[0]
    if end is None:
        end = fine(_farthest(rootCosts))
    if factor > 1:
        rootCosts = rootCosts.repeat(factor, 0).repeat(factor, 1).repeat(factor, 2)[
            :piece.shape[0], :piece.shape[1], :piece.shape[2]]
    return start, end, rootCosts


def _farthest(costs: np.ndarray) -> tuple:
    finite = np.where(np.isfinite(costs), costs, -1.0)
    return tuple(int(value) for value in np.unravel_index(int(np.argmax(finite)), finite.shape))


# --- From a voxel path to a centerline -------------------------------------------------------------

def _smooth(points: np.ndarray, sigmaMm: float, stepMm: float) -> np.ndarray:
    """Gaussian smoothing along a polyline sampled every stepMm; the ends are kept in place (odd reflection)."""
    pad = min(int(np.ceil(4 * sigmaMm / stepMm)), len(points) - 1)
    if pad < 1:
        return points
    extended = np.concatenate([2 * points[0] - points[pad:0:-1], points, 2 * points[-1] - points[-2:-pad - 2:-1]])
    return ndimage.gaussian_filter1d(extended, sigmaMm / stepMm, axis=0, mode="nearest")[pad:pad + len(points)]


def _resample(points: np.ndarray, stepMm: float) -> np.ndarray:
    lengths = cumulativeArcLengthMm(points)
    keep = np.concatenate(([True], np.diff(lengths) > 0))
    points, lengths = points[keep], lengths[keep]
    if lengths[-1] <= 0:
        return points[:1]
    count = max(int(np.ceil(lengths[-1] / stepMm)), 1) + 1
    samples = np.linspace(0.0, lengths[-1], count)
    return np.column_stack([np.interp(samples, lengths, points[:, axis]) for axis in range(3)])


def _normalFrames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tangents = np.gradient(points, axis=0)
    tangents /= np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(tangents[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    first = np.cross(tangents, helper)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    return first, np.cross(tangents, first)


def _ridgePoints(grid: _Grid, points: np.ndarray, depth: _Depth, maskValues: np.ndarray,
                 radiusVoxels: float) -> np.ndarray:
    """Each point moved, in its normal plane and within radiusVoxels, to the centre of the largest sphere that
    holds no voxel centre outside the mask (vmtk's maximal inscribed spheres, on the voxels; sampled every
    RIDGE_SAMPLES-th of the disk's diameter)."""
    if len(points) < 3:
        return points
    first, second = _normalFrames(points)
    u = np.linspace(-1.0, 1.0, RIDGE_SAMPLES)
    uu, vv = np.meshgrid(u, u)
    inside = uu ** 2 + vv ** 2 <= 1.0
    offsets = radiusVoxels * grid.voxelMm * np.stack([uu[inside], vv[inside]], axis=1)
    disk = points[:, None, :] + offsets[None, :, :1] * first[:, None, :] + offsets[None, :, 1:] * second[:, None, :]
    depths = depth(disk.reshape(-1, 3)).reshape(disk.shape[:2])
    depths = np.where(grid.sample(maskValues, disk.reshape(-1, 3)).reshape(depths.shape) >= 0.5, depths, -1.0)
    best = np.argmax(depths, axis=1)
    moved = disk[np.arange(len(points)), best]
    return np.where((depths[np.arange(len(points)), best] > 0)[:, None], moved, points)


def _endIndex(voxelPath_mm: np.ndarray, radii: np.ndarray) -> tuple[int, int]:
    """Where a voxel path leaves the medial axis toward the wall, at each end: the innermost of the first point
    (from that end) whose radius reaches END_RADIUS_FRACTION of the largest radius near the end (within 4 median
    radii) and the point where arc length + END_RADIUS_FACTOR x radius is largest (the last inscribed sphere)."""
    lengths = cumulativeArcLengthMm(voxelPath_mm)
    reachMm = min(4.0 * float(np.median(radii)), lengths[-1] / 2.0)

    def firstFromStart(fromStart: np.ndarray, radiiFromStart: np.ndarray) -> int:
        near = np.flatnonzero(fromStart <= reachMm)
        largest = radiiFromStart[near].max()
        return int(np.flatnonzero(radiiFromStart >= END_RADIUS_FRACTION * largest)[0])

    half = len(voxelPath_mm) // 2
    first = max(firstFromStart(lengths, radii), int(np.argmin((lengths - END_RADIUS_FACTOR * radii)[:max(half, 1)])))
    last = min(len(radii) - 1 - firstFromStart(lengths[-1] - lengths[::-1], radii[::-1]),
               half + int(np.argmax((lengths + END_RADIUS_FACTOR * radii)[half:])))
    return first, max(last, first)


def _extend(grid: _Grid, points: np.ndarray, distance: np.ndarray, maskValues: np.ndarray, stepMm: float):
    """The polyline continued from its last point along its end tangent (fitted over one radius, at least
    EXTENSION_FIT_VOXELS) to the mask's surface."""
    radius = float(grid.sample(distance, points[-1:])[0])
    fitMm = max(radius, EXTENSION_FIT_VOXELS * grid.voxelMm)
    tail = points[-max(3, int(round(fitMm / stepMm))):]
    centre = tail.mean(axis=0)
    direction = np.linalg.svd(tail - centre)[2][0]
    if np.dot(direction, tail[-1] - tail[0]) < 0:
        direction = -direction
    steps = np.arange(1, int(np.ceil(4 * max(radius, grid.voxelMm) / stepMm)) + 1) * stepMm
    ahead = points[-1] + steps[:, None] * direction
    inside = grid.sample(maskValues, ahead) >= 0.5
    count = int(np.argmin(inside)) if not inside.all() else len(inside)
    return np.concatenate([points, ahead[:count]])


def _centerlineFromVoxels(grid: _Grid, voxelPath: np.ndarray, distance: np.ndarray, maskValues: np.ndarray, depth,
                          trim=(True, True), extend=(True, True)) -> np.ndarray:
    """The refined centerline (local mm, every half voxel) of a voxel path (crop indices)."""
    path_mm = voxelPath * grid.spacing_KJI
    first, last = _endIndex(path_mm, distance[tuple(voxelPath.T)])
    path_mm = path_mm[first if trim[0] else 0:(last if trim[1] else len(path_mm) - 1) + 1]
    stepMm = SAMPLE_STEP_VOXELS * float(grid.spacing_KJI.min())
    if len(path_mm) < 2 or cumulativeArcLengthMm(path_mm)[-1] < stepMm:
        return path_mm[:1]
    points = _smooth(_resample(path_mm, stepMm), SMOOTHING_VOXELS * grid.voxelMm, stepMm)
    for radiusVoxels in RIDGE_SEARCH_VOXELS:
        points = _smooth(_ridgePoints(grid, points, depth, maskValues, radiusVoxels), grid.voxelMm, stepMm)
    points = _smooth(points, FINAL_SMOOTHING_VOXELS * grid.voxelMm, stepMm)
    if extend[1]:
        points = _extend(grid, points, distance, maskValues, stepMm)
    if extend[0]:
        points = _extend(grid, points[::-1], distance, maskValues, stepMm)[::-1]
    return points


def _distancesInside(inside: np.ndarray, features: np.ndarray, spacing_KJI: np.ndarray) -> np.ndarray:
    """The distance (mm) of each voxel to its feature (its nearest outside voxel), as distance_transform_edt
    computes it (the same operations, so the same numbers), but for the inside voxels only (outside: 0): a 512^3
    aorta's box is mostly outside."""
    voxels = np.nonzero(inside)
    offsets = (features[(slice(None),) + voxels] - np.stack(voxels)).astype(np.float64)
    for axis in range(3):
        offsets[axis] *= spacing_KJI[axis]
    np.multiply(offsets, offsets, offsets)
    distances = np.zeros(inside.shape)
    distances[voxels] = np.sqrt(np.add.reduce(offsets, axis=0))
    return distances


class _Depth:
    """The distance (mm) to the nearest voxel centre outside the mask, at any point: from the feature transform of
    scipy.ndimage.distance_transform_edt (the nearest outside voxel of each voxel), the nearest of those of the 8
    voxels around the point. Where the image cuts the mask, the mask is taken to go on (the crop's border layers
    beyond the image repeat the mask's last ones): its radius and medial axis are those of what is seen."""

    def __init__(self, grid: _Grid, piece: np.ndarray):
        continued = piece.copy()
        for axis, (lowSide, highSide) in enumerate(grid.beyondImage):
            for beyond, layer, inner in ((lowSide, 0, 1), (highSide, -1, -2)):
                if beyond:
                    target, source = [slice(None)] * 3, [slice(None)] * 3
                    target[axis], source[axis] = layer, inner
                    continued[tuple(target)] = continued[tuple(source)]
        self.grid = grid
        self.features = ndimage.distance_transform_edt(continued, sampling=grid.spacing_KJI, return_distances=False,
                                                       return_indices=True)
        self.voxels = _distancesInside(continued, self.features, grid.spacing_KJI)

    def __call__(self, points_mm: np.ndarray) -> np.ndarray:
        shape = np.array(self.voxels.shape)
        base = np.floor(points_mm / self.grid.spacing_KJI).astype(int)
        best = np.full(len(points_mm), np.inf)
        flatFeatures = self.features.reshape(3, -1)  # taken by flat index: faster than indexing by three arrays
        for corner in np.ndindex(2, 2, 2):
            voxel = np.clip(base + corner, 0, shape - 1)
            index = np.ravel_multi_index(voxel.T, tuple(shape))
            nearest = np.stack([flatFeatures[axis].take(index) for axis in range(3)], axis=1) * self.grid.spacing_KJI
            best = np.minimum(best, np.linalg.norm(points_mm - nearest, axis=1))
        return best


# --- Branches ------------------------------------------------------------------------------------------

class _Cover:
    """Which voxels of the piece the paths found so far cover (within 2 radii + 1 voxel of a path voxel)."""

    def __init__(self, grid: _Grid, piece: np.ndarray, distance: np.ndarray):
        self.grid, self.distance = grid, distance
        self.voxels = np.argwhere(piece)
        self.covered = np.zeros(len(self.voxels), dtype=bool)

    def add(self, voxelPath: np.ndarray) -> None:
        left = np.flatnonzero(~self.covered)
        if not len(left):
            return
        tree = spatial.cKDTree(voxelPath * self.grid.spacing_KJI)
        distances, nearest = tree.query(self.voxels[left] * self.grid.spacing_KJI)
        reach = BRANCH_COVER_SCALE * self.distance[tuple(voxelPath[nearest].T)] + self.grid.voxelMm
        self.covered[left[distances <= reach]] = True

    def uncovered(self) -> np.ndarray:
        return self.voxels[~self.covered]


def _findBranches(grid: _Grid, piece, distance, medial, rootCosts, mainPath, minBranchLengthMm):
    """[(voxel path from its junction to its tip, parent index)] of the side branches (see the module docstring)."""
    cover = _Cover(grid, piece, distance)
    cover.add(mainPath)
    paths = [mainPath]
    owner = np.full(piece.shape, -1, dtype=np.int32)
    owner[tuple(mainPath.T)] = 0
    branches = []
    for _ in range(MAX_BRANCH_ATTEMPTS):
        left = cover.uncovered()
        if not len(left):
            break
        target = tuple(left[int(np.argmax(rootCosts[tuple(left.T)]))])
        starts = np.concatenate(paths)
        medial.find_costs([tuple(voxel) for voxel in starts], [target])
        path = np.array(medial.traceback(target))
        cover.add(path)
        junction = tuple(path[0])
        protrusionMm = cumulativeArcLengthMm(path * grid.spacing_KJI)[-1] - distance[junction]
        minimumMm = minBranchLengthMm if minBranchLengthMm is not None else max(
            BRANCH_MIN_RADII * float(np.median(distance[tuple(path.T)])), 2 * grid.voxelMm)
        if protrusionMm < minimumMm or len(path) < 3:
            continue
        # Later branches join it beyond its parent's inscribed sphere at the junction, not inside the parent.
        outside = np.linalg.norm((path - junction) * grid.spacing_KJI, axis=1) > distance[junction]
        beyond = path[int(np.argmax(outside)):] if outside.any() else path[-1:]
        owner[tuple(beyond.T)] = len(paths)
        branches.append((path, int(owner[junction])))
        paths.append(beyond)
    return branches


# --- The centerline -----------------------------------------------------------------------------------

def computeCenterline(mask_KJI: np.ndarray, ijkToRas: np.ndarray, start_RAS=None, end_RAS=None,
                      branches: bool = False, name: str = "the segmentation", snapDistanceMm: float = SNAP_DISTANCE_MM,
                      minBranchLengthMm: float | None = None) -> CenterlineResult:
    """The centerline of a binary mask [k, j, i] on the grid ijkToRas (RAS), between start_RAS and end_RAS
    (points snapped to the mask within snapDistanceMm), or between the ends of its longest path (then it
    starts at its superior end). With branches, one more CenterlineBranch per side branch."""
    try:
        from skimage.graph import MCP_Geometric
    except ImportError:
        raise CurvedSectionsError("centerlines need scikit-image (pip install scikit-image)") from None

    started = time.perf_counter()
    mask_KJI = np.asarray(mask_KJI)
    if mask_KJI.ndim != 3 or not mask_KJI.any():
        raise CurvedSectionsError(f"{name} is empty: it holds no voxel")
    grid = _Grid(mask_KJI, ijkToRas)
    warnings = []
    given = []
    for point, what in ((start_RAS, "the start point (--from)"), (end_RAS, "the end point (--to)")):
        given.append(None if point is None else _snap(grid, point, what, name, snapDistanceMm))
    for (voxel, moved), what in zip([item for item in given if item], ("start", "end")):
        if moved > 0:
            logging.info("%s: the %s point moved %.1f mm onto the mask", name, what, moved)
    piece, pieceCount = _choosePiece(grid, [item[0] for item in given if item], name, warnings)
    piece = _fillHoles(piece, name, warnings)
    depth = _Depth(grid, piece)
    distance = depth.voxels
    start, end, rootCosts = _ends(grid, piece, given[0] and given[0][0], given[1] and given[1][0])
    if start == end:
        raise CurvedSectionsError(f"the start and end points of the centerline of {name} fall on the same voxel")
    costs = np.full(piece.shape, np.inf)
    costs[piece] = 1.0 / np.maximum(distance[piece], 1e-6) ** 2
    medial = MCP_Geometric(costs, sampling=tuple(grid.spacing_KJI))
    medial.find_costs([start], [end])
    mainPath = np.array(medial.traceback(end))
    maskValues = piece.astype(np.float32)
    found = [(mainPath, None)]
    if branches:
        found += _findBranches(grid, piece, distance, medial, rootCosts, mainPath, minBranchLengthMm)
    results = []
    for index, (path, parent) in enumerate(found):
        ends = (given[0] is None, given[1] is None) if index == 0 else (False, True)
        points_mm = _centerlineFromVoxels(grid, path, distance, maskValues, depth, trim=(True, True) if index == 0
                                          else (False, True), extend=ends)
        if len(points_mm) < 2:
            if index == 0:
                raise CurvedSectionsError(f"the centerline of {name} is shorter than a voxel: the mask is too "
                                          "small, or the points are too close")
            continue
        results.append(CenterlineBranch(grid.toRas(points_mm), depth(points_mm), parent))
    if given[0] is None and given[1] is None and results[0].points_RAS[0, 2] < results[0].points_RAS[-1, 2]:
        results[0] = CenterlineBranch(results[0].points_RAS[::-1].copy(), results[0].radiiMm[::-1].copy())
    return CenterlineResult(results, warnings, pieceCount, time.perf_counter() - started)
