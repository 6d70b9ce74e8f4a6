"""Benchmark: CurvedSections' user-driven flattening beside global methods (LSCM and ARAP from libigl).

On the same non-developable, tube-like Coons surface (half tubes around a bent vessel), each method
flattens the same triangle mesh. Printed per method: the length error of the edges along the lines
where CurvedSections keeps distances (the image columns), the length error of all edges, and the
angular (sigma1 / sigma2) and area distortion of the triangles, with the time taken.

libigl is installed only for this benchmark (`make bench` installs it): `pip install libigl==2.6.3`.
Run: .venv/bin/python tools/benchmarkFlattening.py
"""

from __future__ import annotations

import time

import numpy as np

from CurvedSectionsLib.geometry.CoonsSurface import CoonsSurface
from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface

STEP_MM = 1.0


def tubeLikeSurface() -> CoonsSurface:
    """Half circles of radius 12 mm around a vessel that bends by 60 degrees on a 60 mm radius."""
    curves = []
    for bendDeg in np.linspace(0, 60, 5):
        angle = np.deg2rad(bendDeg)
        centre = np.array([60.0 * (1 - np.cos(angle)), 0.0, 60.0 * np.sin(angle)])
        tangent = np.array([np.sin(angle), 0.0, np.cos(angle)])
        across = np.cross(tangent, [0.0, 1.0, 0.0])
        halfCircle = np.linspace(0, np.pi, 120)
        curves.append(centre + 12.0 * (np.cos(halfCircle)[:, None] * across + np.sin(halfCircle)[:, None] * [0, 1, 0]))
    return CoonsSurface(curves)


def pixelMesh(mapping: np.ndarray):
    """Vertices (the mapped pixel centres), triangles of the fully covered pixel quads, image positions."""
    rows, columns = mapping.shape[:2]
    valid = np.all(np.isfinite(mapping), axis=-1)
    index = -np.ones((rows, columns), dtype=np.int64)
    index[valid] = np.arange(valid.sum())
    quad = valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, :-1] & valid[1:, 1:]
    a, b = index[:-1, :-1][quad], index[:-1, 1:][quad]
    c, d = index[1:, 1:][quad], index[1:, :-1][quad]
    faces = np.vstack((np.column_stack((a, b, c)), np.column_stack((a, c, d))))
    jj, ii = np.nonzero(valid)
    return mapping[valid], faces, np.column_stack((ii, jj)).astype(float) * STEP_MM, index


def edgeLengthErrors(vertices3d, vertices2d, edges):
    length3d = np.linalg.norm(vertices3d[edges[:, 0]] - vertices3d[edges[:, 1]], axis=1)
    length2d = np.linalg.norm(vertices2d[edges[:, 0]] - vertices2d[edges[:, 1]], axis=1)
    return np.abs(length2d - length3d) / length3d


def triangleDistortion(vertices3d, vertices2d, faces):
    """sigma1 / sigma2 and area ratio (2D / 3D) of the affine map of each triangle."""
    p0, p1, p2 = (vertices3d[faces[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    x = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    normal = np.cross(e1, e2)
    y = np.cross(normal / np.linalg.norm(normal, axis=1, keepdims=True), x)
    local = np.stack((np.column_stack((np.sum(e1 * x, 1), np.sum(e1 * y, 1))),
                      np.column_stack((np.sum(e2 * x, 1), np.sum(e2 * y, 1)))), axis=2)  # 3D edges in 2D frame
    q0, q1, q2 = (vertices2d[faces[:, k]] for k in range(3))
    flat = np.stack((q1 - q0, q2 - q0), axis=2)
    jacobian = flat @ np.linalg.inv(local)
    singular = np.linalg.svd(jacobian, compute_uv=False)
    return singular[:, 0] / singular[:, 1], singular[:, 0] * singular[:, 1]


def normalizedScale(vertices3d, vertices2d, faces):
    """Scale a 2D layout so that its total area equals the surface's (conformal maps have no scale)."""
    def area(points, dims):
        a, b, c = (points[faces[:, k]] for k in range(3))
        if dims == 2:
            return 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]).sum()
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    return vertices2d * np.sqrt(area(vertices3d, 3) / area(vertices2d, 2))


def report(name, seconds, vertices3d, vertices2d, faces, columnEdges, allEdges, exactOnLines=None):
    angular, areaRatio = triangleDistortion(vertices3d, vertices2d, faces)
    alongLines = edgeLengthErrors(vertices3d, vertices2d, columnEdges)
    everywhere = edgeLengthErrors(vertices3d, vertices2d, allEdges)
    onLines = f"{exactOnLines:9.1e}" if exactOnLines is not None else "        -"
    print(f"{name:16s} {seconds * 1000:8.0f} {onLines} {alongLines.max() * 100:10.3f} {everywhere.max() * 100:10.3f} "
          f"{np.median(angular):8.4f} {np.percentile(angular, 95):8.4f} {np.percentile(np.abs(areaRatio - 1), 95):8.4f}")


def main() -> None:
    import igl

    surface = tubeLikeSurface()
    start = time.perf_counter()
    flattening = flattenSurface(surface, u0=0.5, stepMm=STEP_MM)
    ourSeconds = time.perf_counter() - start
    vertices3d, faces, vertices2d, index = pixelMesh(flattening.mapping_RAS)
    rows, columns = index.shape
    vertical = (index[:-1] >= 0) & (index[1:] >= 0)
    columnEdges = np.column_stack((index[:-1][vertical], index[1:][vertical]))
    horizontal = (index[:, :-1] >= 0) & (index[:, 1:] >= 0)
    allEdges = np.vstack((columnEdges, np.column_stack((index[:, :-1][horizontal], index[:, 1:][horizontal]))))
    # Exactly on the kept lines (the transversal curves), to the sampled polylines:
    lineLengths3d = np.linalg.norm(np.diff(flattening.cut_RAS, axis=1), axis=-1)
    lineLengths2d = np.abs(np.diff(flattening.lineY, axis=1))
    keep = np.isfinite(lineLengths3d)
    exactOnLines = float(np.max(np.abs(lineLengths2d[keep] - lineLengths3d[keep]) / lineLengths3d[keep]))

    print(f"Tube-like Coons surface: {surface.curveCount} half circles, flattened {columns} x {rows} pixels, "
          f"{len(vertices3d)} vertices, {len(faces)} triangles")
    print(f"{'method':16s} {'ms':>8s} {'on lines':>9s} {'columns %':>10s} {'edges %':>10s} "
          f"{'ang med':>8s} {'ang p95':>8s} {'area p95':>8s}")
    report("CurvedSections", ourSeconds, vertices3d, vertices2d, faces, columnEdges, allEdges, exactOnLines)

    boundary = igl.boundary_loop(faces)
    pinned = np.array([boundary[0], boundary[len(boundary) // 2]], dtype=np.int64)
    start = time.perf_counter()
    uvLscm, _ = igl.lscm(vertices3d, faces, pinned, vertices2d[pinned])
    lscmSeconds = time.perf_counter() - start
    uvLscm = normalizedScale(vertices3d, uvLscm, faces)
    report("LSCM (libigl)", lscmSeconds, vertices3d, uvLscm, faces, columnEdges, allEdges)

    start = time.perf_counter()
    data = igl.ARAPData()
    data.max_iter = 100
    igl.arap_precomputation(vertices3d, faces, 2, np.zeros(0, dtype=np.int32), data)
    uvArap = igl.arap_solve(np.zeros((0, 2)), data, uvLscm)
    arapSeconds = time.perf_counter() - start
    report("ARAP (libigl)", arapSeconds, vertices3d, uvArap, faces, columnEdges, allEdges)
    print("on lines: max relative length error along the kept lines (CurvedSections' transversal curves);")
    print("columns %, edges %: max relative length error of the pixel-mesh edges along the image columns, and of")
    print("all edges; ang: sigma1/sigma2 of the triangles (median, 95th percentile); area p95: |area ratio - 1|.")


if __name__ == "__main__":
    main()
