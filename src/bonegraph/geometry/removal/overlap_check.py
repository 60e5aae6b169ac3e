"""geometry/removal/overlap_check.py — prove that two fragments no longer overlap, and measure the cost.

The proof for a pair (A, B), all lengths mm:

- residual overlap volume: exact Boolean ``A ∩ B`` (manifold3d, float64), mm³;
- no vertex of one fragment inside the other: signed distance of every vertex near the other
  fragment's box (Open3D ``SurfaceQuery`` on the full closed surface), with the max depth;
- min clearance achieved: the smallest vertex-to-surface distance both ways and the exact
  surface-to-surface gap (manifold3d ``min_gap``, which also sees edge-edge approaches);
- deviation from the input: the distance of every input vertex to the output surface (what
  a 3D comparison of the two models shows, the same for every variant), max and RMS overall
  and outside the fracture zone (input vertices within ``zone_mm`` of another fragment); with
  the topology kept also the per-vertex displacement, which counts sliding along the surface.

``clearance_field`` and ``PatchQuery`` are the penetration tests the removal methods run
between their iterations.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.topology import face_cross
from bonegraph.geometry.spatial.broadphase import vertex_bounds
from bonegraph.geometry.spatial.kernel_arrays import COORDS, FACES, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.signed_distance import FEATURE_EDGE, FEATURE_INSIDE, FaceGrid, SurfaceQuery


def in_box(points: np.ndarray, vertices: np.ndarray, reach: float) -> np.ndarray:
    """(k,) bool: ``points`` (k, 3) inside the bounding box of ``vertices`` grown by ``reach`` mm."""
    lo, hi = vertex_bounds(np.asarray(vertices, dtype=np.float64))
    return np.all((points >= lo - reach) & (points <= hi + reach), axis=1)


def near_surface(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, reach: float) -> np.ndarray:
    """(k,) bool: ``points`` (k, 3) that may lie within ``reach`` mm of the surface (V, F).

    A face within ``reach`` of a point has all its vertices within ``reach`` + its longest edge,
    so a point is kept when a vertex of the surface falls in its cell of a grid with that cell
    size or in one of the 26 neighbours (dense boolean grid over the points' box only).
    """
    from scipy.ndimage import binary_dilation

    cell = max(reach + longest_edge(vertices, faces), 1e-6)
    lo = points.min(axis=0) - cell
    dims = np.floor((points.max(axis=0) + cell - lo) / cell).astype(np.int64) + 1
    while np.prod(dims) > 1 << 24:  # coarser cells keep the grid small on huge boxes
        cell *= 2.0
        dims = np.floor((points.max(axis=0) + cell - lo) / cell).astype(np.int64) + 1
    index = np.floor((vertices - lo) / cell).astype(np.int64)
    index = index[np.all((index >= 0) & (index < dims), axis=1)]
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[index[:, 0], index[:, 1], index[:, 2]] = True
    occupied = binary_dilation(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    cells = np.clip(np.floor((points - lo) / cell).astype(np.int64), 0, dims - 1)
    return occupied[cells[:, 0], cells[:, 1], cells[:, 2]]


def clearance_field(
    points: np.ndarray, counterpart: SurfaceQuery, vertices: np.ndarray, faces: np.ndarray, reach: float
) -> np.ndarray:
    """(k,) float64 mm signed distance of ``points`` (k, 3) to the counterpart surface
    (``counterpart`` the query of ``vertices`` (n, 3) mm, ``faces`` (m, 3)), exact
    wherever it is below ``reach``; ``+inf`` for points known to be farther (outside its box
    grown by ``reach``, outside the solid and not near its surface)."""
    out = np.full(len(points), np.inf)
    boxed = np.flatnonzero(in_box(points, vertices, reach))
    if len(boxed) == 0:
        return out
    p = points[boxed]
    near = counterpart.occupancy(p) | near_surface(p, vertices, faces, reach)
    ids = boxed[near]
    if len(ids):
        out[ids] = counterpart.signed_distance(points[ids])
    return out


def longest_edge(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Length mm of the longest edge of (V (n, 3) mm, F (m, 3))."""
    return _longest_edge(coords(vertices), indices(faces))


@kernel(COORDS, FACES)
def _longest_edge(vertices, faces):
    longest = 0.0
    for f in range(len(faces)):
        for c in range(3):
            a, b = faces[f, c], faces[f, (c + 1) % 3]
            d = (
                (vertices[a, 0] - vertices[b, 0]) ** 2
                + (vertices[a, 1] - vertices[b, 1]) ** 2
                + (vertices[a, 2] - vertices[b, 2]) ** 2
            )
            longest = max(longest, d)
    return np.sqrt(longest)


def face_neighbours(faces: np.ndarray) -> np.ndarray:
    """(m, 3) int64: the face across corner-edge k (corner k to k+1) of each face, -1 on a rim."""
    from bonegraph.geometry.mesh.topology import edge_topology

    edge_of = edge_topology(faces).face_edge.reshape(-1)
    order = np.argsort(edge_of, kind="stable")
    same = edge_of[order[1:]] == edge_of[order[:-1]]
    first, second = order[:-1][same], order[1:][same]
    out = np.full(3 * len(faces), -1, dtype=np.int64)
    out[first] = second // 3
    out[second] = first // 3
    return out.reshape(-1, 3)


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-300)


def angle_weighted_normals(vertices: np.ndarray, faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n, 3) unit angle-weighted vertex normals from ``faces`` (m, 3) at ``vertices`` (n, 3)."""
    tri = vertices[faces]
    face_normal = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    out = np.zeros((n_vertices, 3))
    for k in range(3):  # the three corners of every face at once
        u = _unit(tri[:, (k + 1) % 3] - tri[:, k])
        w = _unit(tri[:, (k + 2) % 3] - tri[:, k])
        angle = np.arccos(np.clip(np.einsum("ij,ij->i", u, w), -1.0, 1.0))
        np.add.at(out, faces[:, k], face_normal * angle[:, None])
    return _unit(out)


class PatchQuery:
    """Closest points and signed distance against a *part* of a closed surface.

    ``vertices`` (n, 3) mm (current positions), ``faces`` (m, 3) int of the whole surface,
    ``face_mask`` (m,) bool of the part, ``neighbours`` (m, 3) from ``face_neighbours``. A
    ``FaceGrid`` over the part finds the nearest face and the feature of it holding the closest
    point; the sign is that of the angle-weighted pseudonormal there (face normal inside a face,
    the sum of the two face normals on an edge, the angle-weighted vertex normal at a corner),
    which is exact for a closed surface (Bærentzen & Aanæs 2005) as long as the closest point of
    the patch is the closest point of the whole surface; the final proof (``pair_check``) uses
    the whole surface instead.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray, neighbours: np.ndarray):
        self.faces = np.ascontiguousarray(faces)
        self.ids = np.flatnonzero(face_mask)
        self.neighbours = neighbours
        # vertex pseudonormals need every face around a patch vertex: the patch and its one-ring
        touching = np.zeros(len(vertices), dtype=bool)
        touching[self.faces[self.ids]] = True
        self.ring = np.flatnonzero(touching[self.faces].any(axis=1))
        self.at(vertices)

    def at(self, vertices: np.ndarray) -> PatchQuery:
        """Re-place the patch at ``vertices`` (n, 3) mm (same faces, new positions), in place."""
        self.vertices = vertices
        self.grid = FaceGrid(vertices, self.faces, self.ids)
        return self

    def _face_normals(self, face_ids: np.ndarray) -> np.ndarray:
        return _unit(face_cross(self.vertices, self.faces[face_ids]))

    def _pseudonormals(self, face_ids: np.ndarray, features: np.ndarray, face_normals: np.ndarray) -> np.ndarray:
        normal = face_normals.copy()
        on_edge = (features >= FEATURE_EDGE) & (features < FEATURE_INSIDE)
        if on_edge.any():
            across = self.neighbours[face_ids[on_edge], features[on_edge] - FEATURE_EDGE]
            other_normal = self._face_normals(np.maximum(across, 0))
            normal[on_edge] += np.where((across >= 0)[:, None], other_normal, 0.0)
        at_corner = features < FEATURE_EDGE
        if at_corner.any():
            corner = self.faces[face_ids[at_corner], features[at_corner]]
            around = self.faces[self.ring]
            around = around[np.isin(around, corner).any(axis=1)]
            ids, local = np.unique(around, return_inverse=True)
            vertex_normals = angle_weighted_normals(self.vertices[ids], local.reshape(-1, 3), len(ids))
            normal[at_corner] = vertex_normals[np.searchsorted(ids, corner)]
        return normal

    def signed_distance(
        self, points: np.ndarray, radius_mm: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sd (k,) mm, outward (k, 3) unit, face (k,) int64)``: distance to the patch (negative
        behind it), the unit direction from the closest point towards outside and the face
        holding it; ``+inf``, 0 and -1 where the patch is empty or farther than ``radius_mm``."""
        distance, face_ids, features, closest = self.grid.nearest(points, radius_mm)
        sd, outward = distance, np.zeros((len(points), 3))
        found = np.flatnonzero(face_ids >= 0)
        if len(found):
            offset = points[found] - closest[found]
            normals = self._face_normals(face_ids[found])
            pseudo = self._pseudonormals(face_ids[found], features[found], normals)
            sd[found] = np.where(np.einsum("ij,ij->i", offset, pseudo) < 0.0, -1.0, 1.0) * distance[found]
            outward[found] = outward_direction(offset, sd[found], normals)
        return sd, outward, face_ids


def outward_direction(offset: np.ndarray, sd: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(k, 3) unit vectors pointing out of the counterpart at each query point.

    ``offset`` (k, 3) = point − closest point, ``sd`` (k,) signed distance, ``normals`` (k, 3)
    face normals at the closest points (used when the point is on the surface, |sd| < 1e-6 mm).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        direction = offset / sd[:, None]
    on_surface = np.abs(sd) < 1e-6
    direction[on_surface] = normals[on_surface]
    return direction


def intersection_volume(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray) -> float:
    """Exact volume mm³ of A ∩ B (manifold3d, float64) of two closed manifold meshes."""
    from bonegraph.geometry.mesh.solid import manifold_solid

    return float((manifold_solid(va, fa, "A") ^ manifold_solid(vb, fb, "B")).volume())


def pair_check(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, clearance_mm: float) -> dict[str, float]:
    """The no-overlap proof for fragments A (``va`` (n, 3) mm, ``fa`` (m, 3)) and B.

    Keys: ``overlap_volume_mm3``, ``inside_vertices_a`` / ``_b`` (vertices with negative signed
    distance to the other), ``max_depth_mm`` (0 when none), ``min_vertex_clearance_mm`` (smallest
    signed vertex distance both ways, ``inf`` when the boxes are apart), ``min_surface_gap_mm``
    (exact, searched up to 2 × clearance + 1 mm).
    """
    from bonegraph.geometry.mesh.solid import manifold_solid

    reach = 2.0 * clearance_mm + 1.0
    sd_a = clearance_field(va, SurfaceQuery(vb, fb), vb, fb, reach)
    sd_b = clearance_field(vb, SurfaceQuery(va, fa), va, fa, reach)
    low = min(sd_a.min(), sd_b.min())
    solid_a, solid_b = manifold_solid(va, fa, "A"), manifold_solid(vb, fb, "B")  # built once for both
    return {
        "overlap_volume_mm3": float((solid_a ^ solid_b).volume()),
        "inside_vertices_a": int(np.count_nonzero(sd_a < 0)),
        "inside_vertices_b": int(np.count_nonzero(sd_b < 0)),
        "max_depth_mm": float(max(0.0, -low)),
        "min_vertex_clearance_mm": float(low),
        "min_surface_gap_mm": float(solid_a.min_gap(solid_b, reach)),
    }


PROOF_SLACK_MM = 0.01  # the surface gap may fall this far short of the clearance


def passes_check(check: dict[str, float], clearance_mm: float) -> bool:
    """The done-when test of one ``pair_check``: no volume (< 0.001 mm³; a negative one is an
    inside-out fragment), surface gap within ``PROOF_SLACK_MM`` of ``clearance_mm``, and no vertex
    inside the other unless the surfaces are apart (exact gap > 0, no volume: a vertex inside would
    need a whole part nested in the other, which the volume sees; the ray-parity inside test then
    misreads a fold or a sliver)."""
    no_inside = check["inside_vertices_a"] == 0 and check["inside_vertices_b"] == 0
    return bool(
        abs(check["overlap_volume_mm3"]) < 1e-3
        and check["min_surface_gap_mm"] >= clearance_mm - PROOF_SLACK_MM
        and (no_inside or check["min_surface_gap_mm"] > 0.0)
    )


def deviation(
    v_in: np.ndarray,
    f_in: np.ndarray,
    v_out: np.ndarray,
    f_out: np.ndarray,
    zone: np.ndarray,
) -> tuple[np.ndarray, dict[str, float | None]]:
    """How far the output surface left the input one, per input vertex, and its statistics.

    ``v_in`` (n, 3) mm, ``f_in`` (m, 3); ``v_out``/``f_out`` the output; ``zone`` (n,) bool the
    input's fracture zone. The deviation is the unsigned distance of each input vertex to the
    output surface: a vertex that slid along the surface (the projection's relaxation does)
    moved without changing the shape. Returns ``(deviation (n,) mm, {deviation_max_mm,
    deviation_rms_mm, deviation_outside_zone_max_mm, deviation_outside_zone_rms_mm,
    displacement_max_mm, displacement_rms_mm})``; with unchanged faces the displacement
    ``|v_out − v_in|`` bounds the deviation (an unmoved vertex deviates by exactly 0), with new
    faces the displacement entries are None.
    """
    displacement = {"displacement_max_mm": None, "displacement_rms_mm": None}
    if f_in.shape == f_out.shape and np.array_equal(f_in, f_out):
        moved = np.linalg.norm(v_out - v_in, axis=1)
        dev = moved.copy()
        ids = np.flatnonzero(moved > 0.0)
        if len(ids):
            closest, _, _ = SurfaceQuery(v_out, f_out).closest_points(v_in[ids])
            dev[ids] = np.minimum(moved[ids], np.linalg.norm(v_in[ids] - closest, axis=1))
        displacement = {"displacement_max_mm": float(moved.max()), "displacement_rms_mm": _rms(moved)}
    else:
        dev = np.abs(SurfaceQuery(v_out, f_out).signed_distance(v_in))
    outside = dev[~zone]
    return dev, {
        "deviation_max_mm": float(dev.max()),
        "deviation_rms_mm": _rms(dev),
        "deviation_outside_zone_max_mm": float(outside.max()) if len(outside) else 0.0,
        "deviation_outside_zone_rms_mm": _rms(outside) if len(outside) else 0.0,
        **displacement,
    }


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))
