"""geometry/signed_distance.py — signed distance, closest points and occupancy w.r.t. a surface.

Backed by Open3D's tensor ``RaycastingScene`` (an embree BVH). The sign is only meaningful
for a **closed, outward-oriented** triangle surface (every edge shared by two faces, normals
pointing out of the solid): points inside get a negative distance. Open3D works in float32;
coordinates are shifted to the surface's bounding-box centre first, so the absolute error
stays ~1e-5 mm for bone-sized meshes (~100 mm) instead of growing with the distance from
the patient origin.
"""

from __future__ import annotations

import numpy as np

from bonegraph.errors import InputDataError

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
        return self._scene.compute_signed_distance(self._tensor(points), nthreads=THREADS).numpy().astype(np.float64)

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
        return self._scene.compute_occupancy(self._tensor(points), nthreads=THREADS, nsamples=rays).numpy() > 0.5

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
