"""geometry/connect/directions.py — the candidate directions along which a part may slide out.

1. ``sphere_directions``: near-uniform unit vectors over the sphere (Fibonacci lattice).
2. ``Contact``: the moving part's faces within ``contact_mm`` of the fixed parts and facing them,
   with their outward normals and areas. Sliding along ``d`` opens the contact where
   ``d · n < 0`` and drives into it where ``d · n > 0``: ``undercut_area`` sums the area turned to ``d``, so
   the directions that free the contact locally come first (pruning the sphere to ``keep``).
3. ``blocked_volume``: for each kept direction, rays from the moving part's vertices along ``d``
   and from the fixed parts' vertices along ``−d`` (Open3D ray casting): a ray that meets the
   other side is a point that will collide on the way out. Their area times the thinner solid
   along the ray estimates the mm³ a draft would cut (0: nothing the rays see); the swept proof
   (``sweep``) then decides exactly.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int, directions (k, 3) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.measure.gap_distance import vertex_areas
from bonegraph.geometry.mesh.topology import face_areas, face_cross
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

MAX_RAYS = 20_000  # ray origins per side and direction (an even subsample of larger parts)
RAY_START_MM = 1e-3  # rays that measure a solid's depth start this far past the surface they leave
FACING_COS = 0.5  # a contact face and the surface it faces are turned against each other within 60°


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
    [(query, (box lo (3,), box hi (3,)) mm)] and that face it (its normal and the other surface's at
    the closest point turned against each other within 60°, ``FACING_COS``: a face running past
    another part's edge, such as a side wall just above a floor, is no contact).
    Only centroids in a grown box are queried."""
    centroids = vertices[faces].mean(axis=1)
    cross = face_cross(vertices, faces)
    unit = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-30)
    near = np.zeros(len(faces), dtype=bool)
    for query, (lo, hi) in others:
        ask = np.flatnonzero(np.all((centroids >= lo - contact_mm) & (centroids <= hi + contact_mm), axis=1))
        closest, _, their_normals = query.closest_points(centroids[ask])
        close = np.linalg.norm(closest - centroids[ask], axis=1) <= contact_mm
        facing = np.einsum("ij,ij->i", unit[ask], their_normals) < -FACING_COS
        near[ask[close & facing]] = True
    return Contact(unit[near], face_areas(vertices, faces[near]))


def ray_origins(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points (k, 3) mm, areas (k,) mm²)``: the vertices as ray origins, at most ``MAX_RAYS`` of
    them evenly strided, each carrying the area of the vertices it stands for."""
    areas = vertex_areas(vertices, faces)
    stride = max(1, int(np.ceil(len(vertices) / MAX_RAYS)))
    return vertices[::stride], areas[::stride] * stride


def depth_behind(query: SurfaceQuery, points: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(k,) mm of the solid of ``query`` from surface ``points`` (k, 3) along ``direction`` (3,) to
    its other side (0 where the ray leaves the solid at once)."""
    rays = np.broadcast_to(direction, points.shape)
    depth = query.first_hit(points + RAY_START_MM * direction, rays)
    return np.where(np.isfinite(depth), depth, 0.0)


def blocked_volume(
    moving: tuple[np.ndarray, np.ndarray],
    moving_query: SurfaceQuery,
    fixed: list[tuple[np.ndarray, np.ndarray]],
    fixed_queries: list[SurfaceQuery],
    directions: np.ndarray,
) -> np.ndarray:
    """(d,) mm³ that stands in the way when ``moving`` slides along each direction, as rays see it.

    A ray from a moving vertex along ``d`` that meets a fixed part, or from a fixed vertex along
    ``−d`` that meets the moving part, marks material that collides; what a draft would cut there is
    at most the thinner of the two solids along the ray (the moving one behind its vertex, the fixed
    one beyond the hit), times the vertex's area. The sum ranks locked directions by the draft they
    would need (a direction whose rays meet nothing scores 0)."""
    own_points, own_areas = ray_origins(*moving)
    their = [ray_origins(v, f) for v, f in fixed]
    blocked = np.zeros(len(directions))
    for i, d in enumerate(directions):  # one batch of rays per direction (tens), not per triangle
        own_depth = None
        for query, (points, areas) in zip(fixed_queries, their, strict=True):
            reach = query.first_hit(own_points, np.broadcast_to(d, own_points.shape))
            hit = np.isfinite(reach)
            if hit.any():
                own_depth = depth_behind(moving_query, own_points, -d) if own_depth is None else own_depth
                theirs = depth_behind(query, own_points[hit] + reach[hit, None] * d, d)
                blocked[i] += (own_areas[hit] * np.minimum(own_depth[hit], theirs)).sum()
            reach = moving_query.first_hit(points, np.broadcast_to(-d, points.shape))
            hit = np.isfinite(reach)
            if hit.any():
                mine = depth_behind(moving_query, points[hit] - reach[hit, None] * d, -d)
                blocked[i] += (areas[hit] * np.minimum(depth_behind(query, points[hit], d), mine)).sum()
    return blocked
