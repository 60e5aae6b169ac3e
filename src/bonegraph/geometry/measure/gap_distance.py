"""geometry/measure/gap_distance.py — gap and overlap between two fragments across their fracture zone.

For every vertex of fragment A the signed distance to fragment B's closed surface
(negative = the vertex lies inside B: overlap; positive = gap). The *fracture zone* of A
is the set of vertices within ``zone_mm`` of B (or a label given by the caller). From the
per-vertex field come the statistics the reference study reports and better ones:

- gap mean / median / 95th percentile / max over zone vertices with a gap (d > 0),
- max overlap depth (max of -d), overlap area (exact area of the zone surface where the
  linearly interpolated d < 0), overlap volume (exact Boolean A ∩ B, manifold3d),
- coverage: share of the zone *area* with |d| <= ``coverage_mm`` (0.5 mm by default),
- the reference protocol: the local gap sd_A(p) + sd_B(p) at ``n_locations`` points spread
  along the fracture line (a given polyline, or the zone boundary of A).

All lengths mm, areas mm², volumes mm³.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.solid import manifold_solid
from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


def near_signed_distance(
    surface: SurfaceQuery, vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, limit_mm: float
) -> np.ndarray:
    """(k,) mm signed distance of ``points`` (k, 3) to the closed surface (V, F) queried by ``surface``.

    Exact (negative inside) wherever the point is inside or within ``limit_mm``; elsewhere a
    lower bound that is > ``limit_mm``. Only those points go to the exact BVH query: the others
    are ruled out by the bounding box or by the nearest vertex (KD-tree): the surface is no
    nearer than that vertex's distance minus the longest edge.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0)
    inside = surface.occupancy(points)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    box_gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo - points, points - hi)), axis=1)
    out = box_gap.copy()
    near_box = box_gap <= limit_mm
    tri = vertices[faces]
    longest_edge = float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max())
    nearest_vertex = cKDTree(vertices).query(points[near_box], k=1, workers=-1)[0]
    out[near_box] = np.maximum(box_gap[near_box], nearest_vertex - longest_edge)
    need = inside | (out <= limit_mm)
    out[need] = np.abs(surface.signed_distance(points[need]))
    return np.where(inside, -out, out)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) float64 mm²: one third of the area of every face around each vertex."""
    areas = np.repeat(face_areas(vertices, faces) / 3.0, 3)
    return np.bincount(faces.ravel(), weights=areas, minlength=len(vertices))


def area_fraction_below(values: np.ndarray, level: float) -> np.ndarray:
    """(m,) share of each triangle where the linear interpolant of ``values`` (m, 3) < ``level``.

    Exact for a linear field: a triangle cut by the level line keeps a corner triangle whose
    area ratio is ``t1 * t2`` (the edge parameters of the two cut points).
    """
    s = np.sort(np.asarray(values, dtype=np.float64) - level, axis=1)
    a, b, c = s[:, 0], s[:, 1], s[:, 2]
    out = np.zeros(len(s))
    out[c < 0] = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        one_below = (a < 0) & (b >= 0)  # corner at a is below
        out[one_below] = (a * a / ((a - b) * (a - c)))[one_below]
        two_below = (b < 0) & (c >= 0)  # corner at c is above
        out[two_below] = 1.0 - (c * c / ((c - a) * (c - b)))[two_below]
    return np.nan_to_num(out, nan=0.0)


def zone_boundary_vertices(faces: np.ndarray, zone: np.ndarray) -> np.ndarray:
    """(k,) int64 ids of zone vertices joined by an edge to a vertex outside ``zone`` (n,) bool."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    inside = zone[edges]
    crossing = edges[inside[:, 0] != inside[:, 1]]
    ids = crossing[zone[crossing]]
    return np.unique(ids).astype(np.int64)


def farthest_point_sample(points: np.ndarray, count: int) -> np.ndarray:
    """(min(count, k),) int64 indices of ``points`` (k, 3) spread by farthest-point sampling.

    Deterministic: starts at the point farthest from the centroid.
    """
    if len(points) == 0 or count <= 0:
        return np.zeros(0, dtype=np.int64)
    count = min(count, len(points))
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, count):  # loop over the few samples, each step vectorised over points
        chosen[i] = int(np.argmax(nearest))
        np.minimum(nearest, np.linalg.norm(points - points[chosen[i]], axis=1), out=nearest)
    return chosen


def polyline_samples(line: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) points equally spaced by arc length along the polyline ``line`` (k, 3) mm."""
    line = np.asarray(line, dtype=np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    targets = np.linspace(0.0, arc[-1], count)
    return np.column_stack([np.interp(targets, arc, line[:, k]) for k in range(3)])


GAP_KEYS = ("gap_mean_mm", "gap_median_mm", "gap_p95_mm", "gap_max_mm")


@dataclass(frozen=True)
class SideGap:
    """Gap field of one fragment against its counterpart.

    ``distance_mm`` (n,) signed distance of every vertex to the counterpart (exact near it and
    inside it, see ``side_gap``), ``zone`` (n,) bool fracture-zone vertices, plus the
    statistics over the zone (see module doc).
    """

    distance_mm: np.ndarray
    zone: np.ndarray
    stats: dict[str, float] = field(default_factory=dict)


def gap_summary(gaps: np.ndarray) -> dict[str, float]:
    """Mean / median / 95th percentile / max of positive gaps (k,) mm; zeros when there are none."""
    if len(gaps) == 0:
        return dict.fromkeys(GAP_KEYS, 0.0)
    return {
        "gap_mean_mm": float(gaps.mean()),
        "gap_median_mm": float(np.median(gaps)),
        "gap_p95_mm": float(np.percentile(gaps, 95)),
        "gap_max_mm": float(gaps.max()),
    }


def side_statistics(
    vertices: np.ndarray, faces: np.ndarray, distance: np.ndarray, zone: np.ndarray, coverage_mm: float
) -> dict[str, float]:
    """Zone statistics of one side: counts, gap stats, overlap depth/area, coverage."""
    zone_d = distance[zone]
    gaps = zone_d[zone_d > 0]
    zone_faces = zone[faces].all(axis=1)
    areas = face_areas(vertices, faces)
    face_d = distance[faces]
    zone_area = float(areas[zone_faces].sum())
    overlap_area = float((areas * area_fraction_below(face_d, 0.0)).sum())
    within = area_fraction_below(face_d[zone_faces], coverage_mm) - area_fraction_below(
        face_d[zone_faces], -coverage_mm
    )
    return {
        "zone_vertices": int(zone.sum()),
        "zone_area_mm2": zone_area,
        "gap_vertices": int(len(gaps)),
        **gap_summary(gaps),
        "signed_mean_mm": float(zone_d.mean()) if len(zone_d) else 0.0,
        "max_overlap_depth_mm": float(max(0.0, -zone_d.min())) if len(zone_d) else 0.0,
        "overlap_area_mm2": overlap_area,
        "coverage": float((areas[zone_faces] * within).sum() / zone_area) if zone_area > 0 else 0.0,
    }


def side_gap(
    vertices: np.ndarray,
    faces: np.ndarray,
    counterpart: SurfaceQuery,
    counterpart_mesh: tuple[np.ndarray, np.ndarray],
    zone_mm: float,
    coverage_mm: float = 0.5,
    zone: np.ndarray | None = None,
) -> SideGap:
    """Signed distance of every vertex (n, 3) mm to the counterpart; zone = d <= ``zone_mm``.

    ``counterpart`` queries the closed ``counterpart_mesh`` (V, F). Distances are exact inside
    the counterpart and up to max(zone_mm, coverage_mm) away, a lower bound beyond (see
    ``near_signed_distance``). ``zone`` (n,) bool overrides the distance rule (e.g.
    fracture-surface labels); distances are then exact everywhere.
    """
    limit = max(zone_mm, coverage_mm) if zone is None else np.inf
    distance = near_signed_distance(counterpart, *counterpart_mesh, vertices, limit)
    zone = distance <= zone_mm if zone is None else np.asarray(zone, dtype=bool)
    return SideGap(distance, zone, side_statistics(vertices, faces, distance, zone, coverage_mm))


def overlap_volume(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray) -> float:
    """Volume mm³ of A ∩ B by exact Boolean (manifold3d); NaN if either is not a closed manifold."""
    try:
        return float((manifold_solid(va, fa, "A") ^ manifold_solid(vb, fb, "B")).volume())
    except InputDataError:
        return float("nan")


def surface_overlap_volume(
    va: np.ndarray, fa: np.ndarray, da: np.ndarray, vb: np.ndarray, fb: np.ndarray, db: np.ndarray
) -> float:
    """Volume mm³ of A ∩ B from the signed distance fields ``da`` (n,) of A to B and ``db`` of B to A.

    Divergence theorem over the boundary of A ∩ B = (part of A inside B) ∪ (part of B inside A):
    V = 1/3 ∫ (x - o) · n dA, and (x - o) · n is constant on a face plane, so each face adds
    (n · (corner - o)) times its clipped area. The origin ``o`` is the centroid of the inside
    vertices, which keeps the error of the interpolated clip curve small.
    """
    inside = np.concatenate([va[da < 0], vb[db < 0]])
    if len(inside) == 0:
        return 0.0
    origin = inside.mean(axis=0)
    total = 0.0
    for v, f, d in ((va, fa, da), (vb, fb, db)):
        tri = v[f] - origin
        doubled_area_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        share = area_fraction_below(d[f], 0.0)
        total += float((0.5 * np.einsum("ij,ij->i", doubled_area_normal, tri[:, 0]) * share).sum()) / 3.0
    return max(0.0, total)


def local_gap(query_a: SurfaceQuery, query_b: SurfaceQuery, points: np.ndarray) -> np.ndarray:
    """(k,) mm local gap sd_A(p) + sd_B(p) at ``points`` (k, 3): > 0 gap, < 0 overlap width."""
    return query_a.signed_distance(points) + query_b.signed_distance(points)


@dataclass(frozen=True)
class PairGap:
    """Both sides of one fragment pair plus the pooled pair statistics and the protocol samples."""

    a: SideGap
    b: SideGap
    stats: dict[str, float]
    protocol_points: np.ndarray
    protocol_gap_mm: np.ndarray


def pair_gap(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    *,
    zone_mm: float = 1.0,
    coverage_mm: float = 0.5,
    n_locations: int = 10,
    zone_a: np.ndarray | None = None,
    zone_b: np.ndarray | None = None,
    fracture_line: np.ndarray | None = None,
    volume_method: str = "auto",
    boolean_max_faces: int = 100_000,
) -> PairGap:
    """Gap/overlap evaluation of fragments A (va (n,3) mm, fa (m,3)) and B across their zones.

    Pair statistics pool the zone vertices of both sides (gap stats), take the deeper overlap
    and add the areas. ``overlap_volume_surface_mm3`` is the volume of A ∩ B by the divergence
    theorem over both clipped surfaces (exact for the linearly clipped polyhedron, no Boolean);
    ``overlap_volume_mm3`` is the exact Boolean volume (manifold3d; NaN when a mesh is not a
    closed manifold) with ``volume_method`` "boolean", the surface value with "surface"; "auto"
    takes the Boolean up to ``boolean_max_faces`` faces in the pair (where it is cheap and the
    coarse faces make the surface value ~10 % off) and the surface value above (0.3 % off at
    250k faces, seconds faster). The protocol samples ``n_locations`` points
    along ``fracture_line`` (k, 3) mm, else along the zone boundary of A, and reports the local
    gap there.
    """
    query_a, query_b = SurfaceQuery(va, fa), SurfaceQuery(vb, fb)
    side_a = side_gap(va, fa, query_b, (vb, fb), zone_mm, coverage_mm, zone_a)
    side_b = side_gap(vb, fb, query_a, (va, fa), zone_mm, coverage_mm, zone_b)
    pooled = np.concatenate([side_a.distance_mm[side_a.zone], side_b.distance_mm[side_b.zone]])
    gaps = pooled[pooled > 0]
    zone_area = side_a.stats["zone_area_mm2"] + side_b.stats["zone_area_mm2"]
    stats = {
        "zone_vertices": int(len(pooled)),
        "zone_area_mm2": zone_area,
        **gap_summary(gaps),
        "max_overlap_depth_mm": max(
            side_a.stats["max_overlap_depth_mm"], side_b.stats["max_overlap_depth_mm"]
        ),
        "overlap_area_mm2": side_a.stats["overlap_area_mm2"] + side_b.stats["overlap_area_mm2"],
        "coverage": (
            (
                side_a.stats["coverage"] * side_a.stats["zone_area_mm2"]
                + side_b.stats["coverage"] * side_b.stats["zone_area_mm2"]
            )
            / zone_area
            if zone_area > 0
            else 0.0
        ),
    }
    stats["overlap_volume_surface_mm3"] = surface_overlap_volume(
        va, fa, side_a.distance_mm, vb, fb, side_b.distance_mm
    )
    stats["overlap_volume_mm3"] = (
        overlap_volume(va, fa, vb, fb)
        if volume_method == "boolean" or (volume_method == "auto" and len(fa) + len(fb) <= boolean_max_faces)
        else stats["overlap_volume_surface_mm3"]
    )
    if fracture_line is not None and len(fracture_line) >= 2:
        points = polyline_samples(fracture_line, n_locations)
    else:
        boundary = zone_boundary_vertices(fa, side_a.zone)
        points = va[boundary[farthest_point_sample(va[boundary], n_locations)]]
    protocol = local_gap(query_a, query_b, points) if len(points) else np.zeros(0)
    stats["protocol_locations"] = int(len(points))
    stats["protocol_gap_mean_mm"] = float(protocol.mean()) if len(protocol) else 0.0
    stats["protocol_gap_max_mm"] = float(protocol.max()) if len(protocol) else 0.0
    return PairGap(side_a, side_b, stats, points, protocol)


def boxes_touch(va: np.ndarray, vb: np.ndarray, margin: float) -> bool:
    """True if the bounding boxes of vertex sets (n, 3), (k, 3) overlap once grown by ``margin`` mm."""
    return bool(
        np.all(va.min(axis=0) - margin <= vb.max(axis=0))
        and np.all(vb.min(axis=0) - margin <= va.max(axis=0))
    )


@dataclass(frozen=True)
class FragmentsGap:
    """Every touching pair's ``PairGap`` (key ``"a|b"``) and the per-fragment fields.

    ``gap_mm[name]`` (n,) signed distance to the counterpart of the zone a vertex belongs to
    (NaN outside every zone; the most overlapping value where zones meet); ``partner[name]``
    (n,) index of that counterpart in the input order (NaN outside).
    """

    pairs: dict[str, PairGap]
    gap_mm: dict[str, np.ndarray]
    partner: dict[str, np.ndarray]


def fragments_gap(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    labels: dict[str, np.ndarray] | None = None,
    label_reach_mm: float = 5.0,
    min_zone_vertices: int = 3,
    **pair_options,
) -> FragmentsGap:
    """``pair_gap`` over every pair of ``meshes`` {name: (V, F)} whose zones hold vertices.

    ``labels`` {name: (n,) bool} are fracture-surface labels: when given, a zone is the
    labelled vertices within ``label_reach_mm`` of the counterpart instead of the distance rule.
    """
    names = list(meshes)
    gap_mm = {n: np.full(len(meshes[n][0]), np.nan) for n in names}
    partner = {n: np.full(len(meshes[n][0]), np.nan) for n in names}
    pairs: dict[str, PairGap] = {}
    labels = labels or {}
    zone_mm = pair_options.get("zone_mm", 1.0)
    for i, a in enumerate(names):  # loops over fragment pairs (a handful), never over vertices
        for j in range(i + 1, len(names)):
            b = names[j]
            (va, fa), (vb, fb) = meshes[a], meshes[b]
            if not boxes_touch(va, vb, max(zone_mm, label_reach_mm if labels else 0.0)):
                continue
            zones = {}
            for own, other in ((a, b), (b, a)):
                if own in labels:
                    reach = SurfaceQuery(*meshes[other]).signed_distance(meshes[own][0]) <= label_reach_mm
                    zones[own] = np.asarray(labels[own], dtype=bool) & reach
            result = pair_gap(va, fa, vb, fb, zone_a=zones.get(a), zone_b=zones.get(b), **pair_options)
            if result.a.zone.sum() < min_zone_vertices and result.b.zone.sum() < min_zone_vertices:
                continue
            pairs[f"{a}|{b}"] = result
            for own, side, other_index in ((a, result.a, j), (b, result.b, i)):
                field_ = gap_mm[own]
                better = side.zone & ~(field_ <= side.distance_mm)  # NaN compares False: first zone wins
                field_[better] = side.distance_mm[better]
                partner[own][better] = other_index
    return FragmentsGap(pairs, gap_mm, partner)
