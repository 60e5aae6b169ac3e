"""geometry/signed_distance.py — signed distance, closest points and occupancy w.r.t. a surface.

Backed by Open3D's tensor ``RaycastingScene`` (an embree BVH). The sign is only meaningful
for a **closed, outward-oriented** triangle surface (every edge shared by two faces, normals
pointing out of the solid): points inside get a negative distance. Open3D works in float32;
coordinates are shifted to the surface's bounding-box centre first, so the absolute error
stays ~1e-5 mm for bone-sized meshes (~100 mm) instead of growing with the distance from
the patient origin.

``bounded_distances`` is the exact float64 alternative for points near a part of the surface
(a numba grid search, no BVH to build): overlap detection uses it for vertices near the
other fragment and falls back to ``SurfaceQuery`` only for the rare deeper points.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.broadphase import MAX_CELLS, bucket_boxes, cell_index, mean_edge_length

# Open3D's default (all hardware threads) oversubscribes a shared machine: a 5k-point query
# took 0.29 s with it and 0.05 s with one thread here. Callers parallelise over fragments.
THREADS = 1


def _checked_surface(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InputDataError(f"signed distance: vertices must be non-empty (n, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputDataError(f"signed distance: faces must be non-empty (m, 3), got {faces.shape}")
    if not np.isfinite(vertices).all():
        raise InputDataError("signed distance: vertices contain NaN or infinity; clean the mesh first")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputDataError("signed distance: face indices out of range; repair the mesh first")
    return vertices, faces


class SurfaceQuery:
    """Repeated point queries against one closed surface (the BVH is built once).

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int, closed and outward-oriented.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        from bonegraph.backends import open3d

        o3d = open3d()
        vertices, faces = _checked_surface(vertices, faces)
        self.origin = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._core = o3d.core
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(vertices - self.origin, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
        )

    def _tensor(self, points: np.ndarray):
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputDataError(f"signed distance: query points must be (k, 3), got {points.shape}")
        if not np.isfinite(points).all():
            raise InputDataError("signed distance: query points contain NaN or infinity")
        return self._core.Tensor(np.ascontiguousarray(points - self.origin, dtype=np.float32))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(k,) float64 mm distance of ``points`` (k, 3) mm to the surface, negative inside."""
        if len(points) == 0:
            return np.zeros(0)
        return (
            self._scene.compute_signed_distance(self._tensor(points), nthreads=THREADS)
            .numpy()
            .astype(np.float64)
        )

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(k,) float64 mm unsigned distance of ``points`` (k, 3) mm to the surface (no ray cast)."""
        if len(points) == 0:
            return np.zeros(0)
        return self._scene.compute_distance(self._tensor(points), nthreads=THREADS).numpy().astype(np.float64)

    def occupancy(self, points: np.ndarray, rays: int = 1) -> np.ndarray:
        """(k,) bool: True where ``points`` (k, 3) mm lie inside the closed surface.

        ``rays`` (odd) > 1 takes the majority over that many ray-parity tests, for points whose
        single ray might graze an edge.
        """
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        return (
            self._scene.compute_occupancy(self._tensor(points), nthreads=THREADS, nsamples=rays).numpy() > 0.5
        )

    def signed_closest_points(
        self, points: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(sd (k,) mm, closest (k, 3) mm, face ids (k,) int64, unit face normals (k, 3))`` of
        ``points`` (k, 3) mm from one closest-point pass and one ray-parity pass (what
        ``signed_distance`` and ``closest_points`` called one after the other compute, with one
        closest-point search fewer); sd is negative inside."""
        closest, face_ids, normals = self.closest_points(points)
        if len(points) == 0:
            return np.zeros(0), closest, face_ids, normals
        distance = np.linalg.norm(np.asarray(points, dtype=np.float64) - closest, axis=1)
        return np.where(self.occupancy(points), -distance, distance), closest, face_ids, normals

    def closest_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points (k, 3) mm, their face ids (k,) int64, unit face normals (k, 3)."""
        if len(points) == 0:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        result = self._scene.compute_closest_points(self._tensor(points), nthreads=THREADS)
        closest = result["points"].numpy().astype(np.float64) + self.origin
        face_ids = result["primitive_ids"].numpy().astype(np.int64)
        normals = result["primitive_normals"].numpy().astype(np.float64)
        return closest, face_ids, normals


def signed_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(k,) float64 mm signed distance of ``points`` (k, 3) mm to the closed surface (V, F).

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int32; negative inside. The surface must
    be closed and outward-oriented for the sign to mean inside/outside.
    """
    return SurfaceQuery(vertices, faces).signed_distance(points)


@nb.njit(cache=True, nogil=True, inline="always")
def _dot3(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@nb.njit(cache=True, nogil=True)
def _point_triangle_distance(p, vertices, i, j, k):
    """Distance (mm) from ``p`` (3,) to the closed triangle of vertex rows i, j, k (Ericson's
    region tests, scalar float64 arithmetic: no temporaries)."""
    ax, ay, az = vertices[i, 0], vertices[i, 1], vertices[i, 2]
    abx, aby, abz = vertices[j, 0] - ax, vertices[j, 1] - ay, vertices[j, 2] - az
    acx, acy, acz = vertices[k, 0] - ax, vertices[k, 1] - ay, vertices[k, 2] - az
    apx, apy, apz = p[0] - ax, p[1] - ay, p[2] - az
    d1, d2 = _dot3(abx, aby, abz, apx, apy, apz), _dot3(acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:  # vertex a
        return np.sqrt(_dot3(apx, apy, apz, apx, apy, apz))
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3, d4 = _dot3(abx, aby, abz, bpx, bpy, bpz), _dot3(acx, acy, acz, bpx, bpy, bpz)
    if d3 >= 0.0 and d4 <= d3:  # vertex b
        return np.sqrt(_dot3(bpx, bpy, bpz, bpx, bpy, bpz))
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5, d6 = _dot3(abx, aby, abz, cpx, cpy, cpz), _dot3(acx, acy, acz, cpx, cpy, cpz)
    if d6 >= 0.0 and d5 <= d6:  # vertex c
        return np.sqrt(_dot3(cpx, cpy, cpz, cpx, cpy, cpz))
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge ab
        t = d1 / (d1 - d3)
        rx, ry, rz = apx - t * abx, apy - t * aby, apz - t * abz
        return np.sqrt(_dot3(rx, ry, rz, rx, ry, rz))
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge ac
        t = d2 / (d2 - d6)
        rx, ry, rz = apx - t * acx, apy - t * acy, apz - t * acz
        return np.sqrt(_dot3(rx, ry, rz, rx, ry, rz))
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:  # edge bc
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        rx, ry, rz = bpx - t * (acx - abx), bpy - t * (acy - aby), bpz - t * (acz - abz)
        return np.sqrt(_dot3(rx, ry, rz, rx, ry, rz))
    scale = 1.0 / (va + vb + vc)  # interior
    v, w = vb * scale, vc * scale
    rx, ry, rz = apx - abx * v - acx * w, apy - aby * v - acy * w, apz - abz * v - acz * w
    return np.sqrt(_dot3(rx, ry, rz, rx, ry, rz))


@nb.njit(cache=True, nogil=True)
def _grid_distances(points, vertices, faces, ids, start, members, origin, inverse, dims, cell, radius):
    nx, ny, nz = dims[0], dims[1], dims[2]
    out = np.full(len(points), np.inf)
    for i in range(len(points)):
        p = points[i]
        reach = min(cell, radius[i])
        while True:
            best = np.inf
            x0, x1 = (
                cell_index(p[0] - reach, origin[0], inverse, nx),
                cell_index(p[0] + reach, origin[0], inverse, nx),
            )
            y0, y1 = (
                cell_index(p[1] - reach, origin[1], inverse, ny),
                cell_index(p[1] + reach, origin[1], inverse, ny),
            )
            z0, z1 = (
                cell_index(p[2] - reach, origin[2], inverse, nz),
                cell_index(p[2] + reach, origin[2], inverse, nz),
            )
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    for z in range(z0, z1 + 1):
                        c = (x * ny + y) * nz + z
                        for k in range(start[c], start[c + 1]):
                            f = ids[members[k]]
                            d = _point_triangle_distance(p, vertices, faces[f, 0], faces[f, 1], faces[f, 2])
                            if d < best:
                                best = d
            if best <= reach:
                out[i] = best
                break
            if reach >= radius[i]:
                break
            # the nearest face is within the best distance seen: one more pass at that reach
            reach = min(best if best < np.inf else 2.0 * reach, radius[i])
    return out


@nb.njit(cache=True, nogil=True)
def all_faces_distances(points, vertices, faces):
    """(k,) float64 exact distance (mm) of ``points`` (k, 3) to the closed surface (V, F) by
    testing every face: for a handful of points, cheaper than building any search structure."""
    out = np.full(len(points), np.inf)
    for i in range(len(points)):
        for f in range(len(faces)):
            d = _point_triangle_distance(points[i], vertices, faces[f, 0], faces[f, 1], faces[f, 2])
            if d < out[i]:
                out[i] = d
    return out


def bounded_distances(
    points: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    face_ids: np.ndarray,
    face_boxes: np.ndarray,
    radius_mm: float | np.ndarray,
) -> np.ndarray:
    """(k,) float64 exact distance (mm) of ``points`` (k, 3) to the faces ``face_ids`` (f,) of
    (V, F), inf where it exceeds ``radius_mm`` (scalar or (k,)); ``face_boxes`` (f, 6) boxes.

    A uniform grid (cell ~ 1.5 x mean edge) over the faces; each point searches a cube that
    grows (doubling, or straight to the nearest distance seen) until the nearest face found lies
    inside it (or the cube reaches ``radius_mm``).
    Exact w.r.t. the whole surface for points whose every other face is farther than the result.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    if len(points) == 0 or len(face_ids) == 0:
        return np.full(len(points), np.inf)
    lo, hi = face_boxes[:, :3].min(axis=0), face_boxes[:, 3:].max(axis=0)
    extent = np.maximum(hi - lo, 1e-9)
    edge = mean_edge_length(vertices, faces, face_ids)
    cell = max(1.5 * edge, float(np.cbrt(np.prod(extent) / MAX_CELLS)), 1e-9)
    dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
    start, members = bucket_boxes(face_boxes, lo, 1.0 / cell, dims)
    return _grid_distances(
        points,
        vertices,
        faces,
        face_ids,
        start,
        members,
        lo,
        1.0 / cell,
        dims,
        cell,
        np.ascontiguousarray(np.broadcast_to(np.asarray(radius_mm, dtype=np.float64), len(points))),
    )
