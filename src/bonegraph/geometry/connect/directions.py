"""geometry/connect/directions.py — the candidate directions along which a part may slide out.

1. ``sphere_directions``: near-uniform unit vectors over the sphere (Fibonacci lattice).
2. ``Contact``: the moving part's faces within ``contact_mm`` of the fixed parts, with their
   outward normals and areas (facing the fixed parts). Sliding along ``d`` opens the contact where
   ``d · n < 0`` and drives into it where ``d · n > 0``: ``undercut_area`` sums the area turned to ``d``, so
   the directions that free the contact locally come first (pruning the sphere to ``keep``).
3. ``blocked_area``: for each kept direction, rays from the moving part's vertices along ``d``
   and from the fixed parts' vertices along ``−d`` (Open3D ray casting): a ray that meets the
   other side is a point that will collide on the way out. The mm² of such vertices is what stands
   in the way (0: nothing the rays see); the swept proof (``sweep``) then decides exactly.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int, directions (k, 3) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.measure.gap_distance import vertex_areas
from bonegraph.geometry.mesh.topology import face_areas, face_cross
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

MAX_RAYS = 20_000  # ray origins per side and direction (an even subsample of larger parts)


def sphere_directions(count: int) -> np.ndarray:
    """(count, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


@dataclass(frozen=True)
class Contact:
    """The moving part's faces near the fixed parts: unit outward ``normals`` (k, 3), ``areas`` (k,) mm²."""

    normals: np.ndarray
    areas: np.ndarray

    @property
    def area_mm2(self) -> float:
        return float(self.areas.sum())

    def undercut_area(self, directions: np.ndarray) -> np.ndarray:
        """(d,) mm²-weighted share of the contact driven into by each direction (d, 3): Σ a · max(0, d·n)."""
        return np.maximum(0.0, directions @ self.normals.T) @ self.areas

    def mean_opening(self) -> np.ndarray:
        """(3,) unit: the area-weighted mean of −n, the direction that leaves the contact most squarely
        on average (a plane cut's normal exactly); zero when the normals cancel."""
        mean = -(self.normals * self.areas[:, None]).sum(axis=0)
        norm = np.linalg.norm(mean)
        return mean / norm if norm > 1e-9 * max(self.area_mm2, 1e-12) else np.zeros(3)

    def opening(self, directions: np.ndarray) -> np.ndarray:
        """(d,) area-weighted mean of −d·n over the contact: how squarely each direction leaves it."""
        return -(directions @ self.normals.T) @ self.areas / max(self.area_mm2, 1e-12)


def contact_faces(
    vertices: np.ndarray, faces: np.ndarray, others: list[tuple[SurfaceQuery, tuple]], contact_mm: float
) -> Contact:
    """The faces of (V, F) whose centroid lies within ``contact_mm`` of any of ``others``
    [(query, (box lo (3,), box hi (3,)) mm)] (only centroids in a grown box are queried)."""
    centroids = vertices[faces].mean(axis=1)
    near = np.zeros(len(faces), dtype=bool)
    for query, (lo, hi) in others:
        ask = np.flatnonzero(np.all((centroids >= lo - contact_mm) & (centroids <= hi + contact_mm), axis=1))
        near[ask[query.distance(centroids[ask]) <= contact_mm]] = True
    cross = face_cross(vertices, faces[near])
    areas = face_areas(vertices, faces[near])
    normals = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-30)
    return Contact(normals, areas)


def ray_origins(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points (k, 3) mm, areas (k,) mm²)``: the vertices as ray origins, at most ``MAX_RAYS`` of
    them evenly strided, each carrying the area of the vertices it stands for."""
    areas = vertex_areas(vertices, faces)
    stride = max(1, int(np.ceil(len(vertices) / MAX_RAYS)))
    return vertices[::stride], areas[::stride] * stride


def blocked_area(
    moving: tuple[np.ndarray, np.ndarray],
    moving_query: SurfaceQuery,
    fixed: list[tuple[np.ndarray, np.ndarray]],
    fixed_queries: list[SurfaceQuery],
    directions: np.ndarray,
) -> np.ndarray:
    """(d,) mm² of ray origins that meet the other side when ``moving`` slides along each direction."""
    own_points, own_areas = ray_origins(*moving)
    their = [ray_origins(v, f) for v, f in fixed]
    blocked = np.zeros(len(directions))
    for i, d in enumerate(directions):  # one batch of rays per direction (tens), not per triangle
        rays = np.broadcast_to(d, own_points.shape)
        for query in fixed_queries:
            hit = np.isfinite(query.first_hit(own_points, rays))
            blocked[i] += own_areas[hit].sum()
        for points, areas in their:
            hit = np.isfinite(moving_query.first_hit(points, np.broadcast_to(-d, points.shape)))
            blocked[i] += areas[hit].sum()
    return blocked
