"""geometry/measure/wall_thickness.py — how thick a closed part is at each vertex, and where it is too thin.

- ``ray_thickness``: a ray from just inside every vertex along its inward normal to the opposite
  side of the part (Open3D RaycastingScene, one batched call over all vertices), mm.
- ``vertex_thickness``: the lower median of the ray thickness over each vertex and its one-ring.
  A single ray at a sharp rim or a re-entrant crease can graze a neighbouring face and read
  ~0 mm; a wall is thin at a vertex only when most rays of its one-ring say so.
- ``thin_regions``: the connected vertex sets thinner than ``min_wall_mm`` whose area (one third
  of each surrounding face per vertex) reaches ``min_area_mm2``, each with its centroid, area and
  thinnest wall; given the part's reference (its input before processing) every thin vertex is
  classified as pre-existing (the reference was thin at its nearest point too) or new (thinner
  than the reference there by more than ``THINNING_TOLERANCE_MM``), and a region holds one kind.
  The reference is matched by nearest surface point, not by vertex index, so parts whose faces
  changed (a Boolean cut) are compared as well as parts whose vertices only moved.
- ``thinnest_wall``: the thinnest wall that covers at least ``min_area_mm2`` (or is not thin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

RAY_START_MM = 1e-3  # rays start this far inside the surface, so they do not hit their own faces
MIN_AREA_MM2 = 1.0  # thin spots smaller than this are not reported
THINNING_TOLERANCE_MM = 0.05  # a thin wall is new where it is thinner than its reference by more


def ray_thickness(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(thickness (n,) float64 mm, across (n,) int64)``: distance from each vertex of the closed,
    outward-oriented mesh (V (n, 3) mm, F (m, 3)) along its inward area-weighted normal to the first
    surface hit, and a corner of the face hit (the other side of the wall); inf and -1 where the
    vertex has no normal (unreferenced) or the ray leaves the part without a hit (open mesh)."""
    from bonegraph.backends import open3d
    from bonegraph.geometry.mesh.topology import vertex_normals
    from bonegraph.geometry.spatial.raycast_scene import centred_scene

    vertices = np.asarray(vertices, dtype=np.float64)
    thickness = np.full(len(vertices), np.inf)
    across = np.full(len(vertices), -1, dtype=np.int64)
    normals = vertex_normals(vertices, faces)
    ids = np.flatnonzero(np.linalg.norm(normals, axis=1) > 0.5)
    if len(ids) == 0 or len(faces) == 0:
        return thickness, across
    o3d = open3d()
    scene, origin = centred_scene(vertices, faces)
    start = vertices[ids] - origin - RAY_START_MM * normals[ids]
    rays = np.concatenate([start, -normals[ids]], axis=1).astype(np.float32)
    hits = scene.cast_rays(o3d.core.Tensor(rays))
    thickness[ids] = hits["t_hit"].numpy().astype(np.float64) + RAY_START_MM
    hit = np.isfinite(thickness[ids])
    face_hit = hits["primitive_ids"].numpy().astype(np.int64)[hit]
    across[ids[hit]] = np.asarray(faces, dtype=np.int64)[face_hit, 0]
    return thickness, across


def ring_median(values: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) the lower median of ``values`` (n,) over each vertex and its one-ring neighbours
    (a vertex without faces keeps its value)."""
    from bonegraph.geometry.mesh.topology import directed_edges, unique_edges

    n = len(values)
    edges = unique_edges(directed_edges(np.asarray(faces, dtype=np.int64)), n)
    own = np.arange(n)
    centre = np.concatenate([own, edges[:, 0], edges[:, 1]])
    other = np.concatenate([own, edges[:, 1], edges[:, 0]])
    order = np.lexsort((values[other], centre))
    counts = np.bincount(centre, minlength=n)
    starts = np.cumsum(counts) - counts
    return values[other[order[starts + (counts - 1) // 2]]]


@dataclass(frozen=True)
class Walls:
    """Wall thickness of a mesh: ``thickness`` (n,) mm per vertex (``vertex_thickness``) and
    ``across`` (n,) a vertex on the other side of the wall (-1: none)."""

    thickness: np.ndarray
    across: np.ndarray


def measure_walls(vertices: np.ndarray, faces: np.ndarray) -> Walls:
    """Walls of (V (n, 3) mm, F (m, 3)): the lower median of the ray thickness over each one-ring,
    and the vertex each ray reached."""
    thickness, across = ray_thickness(vertices, faces)
    return Walls(ring_median(thickness, faces), across)


def vertex_thickness(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) float64 mm wall thickness per vertex: the lower median of the ray thickness over its one-ring."""
    return measure_walls(vertices, faces).thickness


def thickness_at(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, thickness: np.ndarray) -> np.ndarray:
    """(k,) mm: the per-vertex ``thickness`` (n,) of the mesh (V, F) at the surface points nearest to
    ``points`` (k, 3) mm, interpolated linearly over the nearest face (inf where a corner is inf)."""
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    if len(points) == 0:
        return np.zeros(0)
    closest, face_ids, _ = SurfaceQuery(vertices, faces).closest_points(points)
    corners = np.asarray(faces, dtype=np.int64)[face_ids]
    tri = np.asarray(vertices, dtype=np.float64)[corners]
    weights = _barycentric(closest, tri)
    values = thickness[corners]
    finite = np.isfinite(values).all(axis=1)
    return np.where(finite, np.sum(weights * np.where(np.isfinite(values), values, 0.0), axis=1), np.inf)


def _barycentric(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(k, 3) barycentric weights of ``points`` (k, 3) in triangles ``tri`` (k, 3, 3), clipped to
    the triangle (degenerate triangles: equal weights)."""
    e1, e2, d = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], points - tri[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d1, d2 = (d * e1).sum(1), (d * e2).sum(1)
    det = d11 * d22 - d12 * d12
    ok = det > 1e-300
    safe = np.where(ok, det, 1.0)
    v = np.where(ok, (d22 * d1 - d12 * d2) / safe, 1.0 / 3.0)
    w = np.where(ok, (d11 * d2 - d12 * d1) / safe, 1.0 / 3.0)
    weights = np.clip(np.column_stack([1.0 - v - w, v, w]), 0.0, 1.0)
    return weights / weights.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class ThinRegion:
    """One connected thin part of a surface: ``vertices`` (k,) ids, where (centroid, mm), how large
    (mm²), its thinnest wall (mm), and whether processing made it thin (``new``)."""

    vertices: np.ndarray
    centroid_mm: tuple[float, float, float]
    area_mm2: float
    min_mm: float
    new: bool

    def as_dict(self) -> dict:
        """The JSON-ready record (no vertex ids) that metrics.json and the report tables list."""
        return {
            "centroid_mm": [round(x, 3) for x in self.centroid_mm],
            "area_mm2": round(self.area_mm2, 3),
            "min_mm": round(self.min_mm, 3),
            "new": self.new,
        }


def thin_regions(
    vertices: np.ndarray,
    faces: np.ndarray,
    min_wall_mm: float,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
    min_area_mm2: float = MIN_AREA_MM2,
    walls: Walls | None = None,
    reference_walls: Walls | None = None,
) -> list[ThinRegion]:
    """Thin regions of the closed mesh (V (n, 3) mm, F (m, 3)), largest first; the two sides of
    one thin wall (joined by the rays across it) are one region.

    ``reference``: the part before processing, (V, F) of any triangulation; without it every
    region is new. ``walls`` / ``reference_walls``: ``measure_walls`` of either, when already
    measured.
    """
    from bonegraph.geometry.measure.gap_distance import vertex_areas
    from bonegraph.geometry.mesh.neighbourhood import label_regions, vertex_adjacency

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    walls = walls if walls is not None else measure_walls(vertices, faces)
    thickness = walls.thickness
    thin = thickness < min_wall_mm
    new = thin.copy()
    if reference is not None and thin.any():
        before = reference_walls if reference_walls is not None else measure_walls(*reference)
        at_reference = thickness_at(vertices[thin], *reference, before.thickness)
        new[thin] = thickness[thin] < at_reference - THINNING_TOLERANCE_MM
    areas = vertex_areas(vertices, faces)
    ids = np.flatnonzero(thin & (walls.across >= 0))
    across = sp.coo_matrix((np.ones(len(ids)), (ids, walls.across[ids])), shape=(len(vertices),) * 2)
    adjacency = vertex_adjacency(faces, len(vertices)) + across + across.T
    regions = []
    for kind, mask in ((True, thin & new), (False, thin & ~new)):
        count, labels = label_regions(adjacency, mask)
        if count == 0:
            continue
        ids = labels[mask]
        area = np.bincount(ids, weights=areas[mask], minlength=count)
        weighted = np.column_stack(
            [np.bincount(ids, weights=areas[mask] * vertices[mask, k], minlength=count) for k in range(3)]
        )
        lowest = np.full(count, np.inf)
        np.minimum.at(lowest, ids, thickness[mask])
        members = np.flatnonzero(mask)
        order = np.argsort(ids, kind="stable")
        groups = np.split(members[order], np.cumsum(np.bincount(ids, minlength=count))[:-1])
        for k in np.flatnonzero(area >= min_area_mm2):
            centroid = weighted[k] / area[k]
            regions.append(
                ThinRegion(groups[k], tuple(float(x) for x in centroid), float(area[k]), float(lowest[k]), kind)
            )
    return sorted(regions, key=lambda r: -r.area_mm2)


def thinnest_wall(walls: Walls, regions: list[ThinRegion], min_wall_mm: float) -> float:
    """The thinnest wall (mm) that counts: the thinnest of the ``regions`` (from ``thin_regions`` with
    this ``min_wall_mm``), else the thinnest vertex at or above ``min_wall_mm`` (thin spots below the
    regions' area threshold are left out); inf when no ray hit."""
    at_least = walls.thickness[walls.thickness >= min_wall_mm]
    return float(min([r.min_mm for r in regions] + ([at_least.min()] if len(at_least) else [np.inf])))
