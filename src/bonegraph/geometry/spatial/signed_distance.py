"""geometry/spatial/signed_distance.py — signed distance, closest points and occupancy w.r.t. a surface.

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
from bonegraph.geometry.spatial.broadphase import (
    MAX_CELLS,
    bucket_boxes,
    cell_index,
    face_boxes,
    mean_edge_length,
    vertex_bounds,
)
from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, FACES, I8, IDS, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.raycast_scene import centred_scene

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

        vertices, faces = _checked_surface(vertices, faces)
        self._core = open3d().core
        self._scene, self.origin = centred_scene(vertices, faces)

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
        return self._scene.compute_signed_distance(self._tensor(points), nthreads=THREADS).numpy().astype(np.float64)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(k,) float64 mm unsigned distance of ``points`` (k, 3) mm to the surface (no ray cast)."""
        if len(points) == 0:
            return np.zeros(0)
        return self._scene.compute_distance(self._tensor(points), nthreads=THREADS).numpy().astype(np.float64)

    def first_hit(self, points: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(k,) float64 mm along the unit ``directions`` (k, 3) from ``points`` (k, 3) mm to the first
        surface hit, inf where the ray meets nothing."""
        return self.first_hit_faces(points, directions)[0]

    def first_hit_faces(self, points: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t (k,) mm, face ids (k,) int64)`` of the first surface hit along the unit ``directions``
        (k, 3) from ``points`` (k, 3) mm: inf and -1 where the ray meets nothing."""
        if len(points) == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        rays = np.concatenate([self._tensor(points).numpy(), np.asarray(directions, dtype=np.float32)], axis=1)
        hits = self._scene.cast_rays(self._core.Tensor(rays), nthreads=THREADS)
        t = hits["t_hit"].numpy().astype(np.float64)
        ids = hits["primitive_ids"].numpy().astype(np.int64)
        return t, np.where(np.isfinite(t), ids, -1)

    def occupancy(self, points: np.ndarray, rays: int = 1) -> np.ndarray:
        """(k,) bool: True where ``points`` (k, 3) mm lie inside the closed surface.

        ``rays`` (odd) > 1 takes the majority over that many ray-parity tests, for points whose
        single ray might graze an edge.
        """
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        return self._scene.compute_occupancy(self._tensor(points), nthreads=THREADS, nsamples=rays).numpy() > 0.5

    def signed_closest_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


# closest-point features of a triangle (i, j, k): its corners, its edges (i-j, j-k, k-i), inside
FEATURE_EDGE = 3  # 3 + c: the edge from corner c to corner c + 1
FEATURE_INSIDE = 6


@nb.njit(cache=True, nogil=True)
def closest_on_triangle(p, vertices, i, j, k):
    """``(squared distance mm², closest x, y, z, feature)`` from ``p`` (3,) to the closed triangle
    of vertex rows i, j, k (Ericson's region tests, scalar float64 arithmetic: no temporaries);
    feature 0–2 a corner, ``FEATURE_EDGE + c`` the edge from corner c, ``FEATURE_INSIDE``.
    A degenerate triangle (a zero-length edge, collinear corners: Boolean seams have them)
    answers with a point of it, never divides by zero; its edges are its neighbours' too."""
    ax, ay, az = vertices[i, 0], vertices[i, 1], vertices[i, 2]
    abx, aby, abz = vertices[j, 0] - ax, vertices[j, 1] - ay, vertices[j, 2] - az
    acx, acy, acz = vertices[k, 0] - ax, vertices[k, 1] - ay, vertices[k, 2] - az
    apx, apy, apz = p[0] - ax, p[1] - ay, p[2] - az
    d1, d2 = _dot3(abx, aby, abz, apx, apy, apz), _dot3(acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:  # corner i
        return _dot3(apx, apy, apz, apx, apy, apz), ax, ay, az, 0
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3, d4 = _dot3(abx, aby, abz, bpx, bpy, bpz), _dot3(acx, acy, acz, bpx, bpy, bpz)
    if d3 >= 0.0 and d4 <= d3:  # corner j
        return _dot3(bpx, bpy, bpz, bpx, bpy, bpz), ax + abx, ay + aby, az + abz, 1
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5, d6 = _dot3(abx, aby, abz, cpx, cpy, cpz), _dot3(acx, acy, acz, cpx, cpy, cpz)
    if d6 >= 0.0 and d5 <= d6:  # corner k
        return _dot3(cpx, cpy, cpz, cpx, cpy, cpz), ax + acx, ay + acy, az + acz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge i-j
        t = d1 / (d1 - d3) if d1 > d3 else 0.0
        u, v = t, 0.0
        feature = FEATURE_EDGE
    else:
        vb = d5 * d2 - d1 * d6
        if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge k-i
            u, v = 0.0, d2 / (d2 - d6) if d2 > d6 else 0.0
            feature = FEATURE_EDGE + 2
        else:
            va = d3 * d6 - d5 * d4
            if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:  # edge j-k
                span = (d4 - d3) + (d5 - d6)
                t = (d4 - d3) / span if span > 0.0 else 0.0
                u, v = 1.0 - t, t
                feature = FEATURE_EDGE + 1
            else:  # inside
                total = va + vb + vc
                scale = 1.0 / total if total > 0.0 else 0.0
                u, v = vb * scale, vc * scale
                feature = FEATURE_INSIDE
    cx, cy, cz = ax + abx * u + acx * v, ay + aby * u + acy * v, az + abz * u + acz * v
    rx, ry, rz = p[0] - cx, p[1] - cy, p[2] - cz
    return _dot3(rx, ry, rz, rx, ry, rz), cx, cy, cz, feature


@nb.njit(cache=True, nogil=True, inline="always")
def _box_distance2(p, box):
    """Squared distance mm² from ``p`` (3,) to the box (6,) = (min xyz, max xyz)."""
    total = 0.0
    for d in range(3):
        gap = max(box[d] - p[d], p[d] - box[d + 3], 0.0)
        total += gap * gap
    return total


@kernel(
    COORDS, COORDS, FACES, IDS, COORDS, array_type(I8, 1), IDS, array_type(F8, 1), F8, array_type(I8, 1), F8,
    array_type(F8, 1),
)
def grid_nearest(points, vertices, faces, ids, boxes, start, members, origin, inverse, dims, cell, radius):
    """Nearest of the faces ``ids`` (boxes (f, 6), bucketed: ``start``/``members`` over the grid) to each point:
    ``(distance (k,) mm, face (k,) int64, feature (k,) int8, closest (k, 3) mm)``; distance inf and
    face -1 where the nearest is farther than ``radius`` (k,) mm."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    out = np.full(len(points), np.inf)
    nearest_face = np.full(len(points), -1, dtype=np.int64)
    nearest_feature = np.zeros(len(points), dtype=np.int8)
    closest = np.zeros((len(points), 3))
    for i in range(len(points)):
        p = points[i]
        reach = min(cell, radius[i])
        while True:
            # only faces within the reach count: the box test then skips most of the rest
            best, best_face, best_feature, bx, by, bz = reach * reach * (1.0 + 1e-12), -1, 0, 0.0, 0.0, 0.0
            x0, x1 = cell_index(p[0] - reach, origin[0], inverse, nx), cell_index(p[0] + reach, origin[0], inverse, nx)
            y0, y1 = cell_index(p[1] - reach, origin[1], inverse, ny), cell_index(p[1] + reach, origin[1], inverse, ny)
            z0, z1 = cell_index(p[2] - reach, origin[2], inverse, nz), cell_index(p[2] + reach, origin[2], inverse, nz)
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    for z in range(z0, z1 + 1):
                        c = (x * ny + y) * nz + z
                        for m in range(start[c], start[c + 1]):
                            if _box_distance2(p, boxes[members[m]]) >= best:
                                continue
                            f = ids[members[m]]
                            d2, cx, cy, cz, feature = closest_on_triangle(
                                p, vertices, faces[f, 0], faces[f, 1], faces[f, 2]
                            )
                            if d2 < best:
                                best, best_face, best_feature, bx, by, bz = d2, f, feature, cx, cy, cz
            if best_face >= 0:
                out[i], nearest_face[i], nearest_feature[i] = np.sqrt(best), best_face, best_feature
                closest[i, 0], closest[i, 1], closest[i, 2] = bx, by, bz
                break
            if reach >= radius[i]:
                break
            reach = min(2.0 * reach, radius[i])
    return out, nearest_face, nearest_feature, closest


@kernel(COORDS, COORDS, FACES, ahead=False)
def all_faces_distances(points, vertices, faces):
    """(k,) float64 exact distance (mm) of ``points`` (k, 3) to the closed surface (V, F) by
    testing every face: for a handful of points, cheaper than building any search structure
    (a rare case: compiled at its first call, not ahead)."""
    out = np.full(len(points), np.inf)
    for i in range(len(points)):
        for f in range(len(faces)):
            d2 = closest_on_triangle(points[i], vertices, faces[f, 0], faces[f, 1], faces[f, 2])[0]
            if d2 < out[i]:
                out[i] = d2
    return np.sqrt(out)


class FaceGrid:
    """A uniform grid (cell ~ 1.5 x mean edge) over the faces ``face_ids`` (f,) of (V, F) at
    their current positions ``vertices`` (n, 3) mm, for nearest-face searches (``nearest``);
    ``boxes`` (f, 6) their boxes when the caller has them."""

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray, boxes: np.ndarray | None = None
    ) -> None:
        self.vertices, self.faces, self.ids = coords(vertices), indices(faces), indices(face_ids)
        if len(self.ids) == 0:
            return
        if boxes is None:
            boxes = face_boxes(self.vertices, self.faces, self.ids)
        self.origin, _ = vertex_bounds(boxes[:, :3])
        extent = np.maximum(vertex_bounds(boxes[:, 3:])[1] - self.origin, 1e-9)
        edge = mean_edge_length(self.vertices, self.faces, self.ids)
        self.cell = max(1.5 * edge, float(np.cbrt(np.prod(extent) / MAX_CELLS)), 1e-9)
        self.dims = np.maximum(np.ceil(extent / self.cell).astype(np.int64), 1)
        self.boxes = coords(boxes)
        self.start, self.members = bucket_boxes(self.boxes, self.origin, 1.0 / self.cell, self.dims)

    def nearest(self, points: np.ndarray, radius_mm: float | np.ndarray = np.inf):
        """``grid_nearest`` of ``points`` (k, 3) mm within ``radius_mm`` (scalar or (k,))."""
        points = coords(points)
        if len(points) == 0 or len(self.ids) == 0:
            k = len(points)
            return np.full(k, np.inf), np.full(k, -1, dtype=np.int64), np.zeros(k, dtype=np.int8), np.zeros((k, 3))
        radius = coords(np.broadcast_to(np.asarray(radius_mm, dtype=np.float64), len(points)))
        return grid_nearest(
            points,
            self.vertices,
            self.faces,
            self.ids,
            self.boxes,
            self.start,
            self.members,
            self.origin,
            1.0 / self.cell,
            self.dims,
            self.cell,
            radius,
        )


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

    ``FaceGrid.nearest``: each point searches the faces within a reach that doubles (from one
    cell) until one is found or the reach is ``radius_mm``.
    Exact w.r.t. the whole surface for points whose every other face is farther than the result.
    """
    return FaceGrid(vertices, faces, face_ids, face_boxes).nearest(points, radius_mm)[0]
