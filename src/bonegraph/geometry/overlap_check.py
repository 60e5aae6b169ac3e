"""geometry/overlap_check.py — prove that two fragments no longer overlap, and measure the cost.

The proof for a pair (A, B), all lengths mm:

- residual overlap volume: exact Boolean ``A ∩ B`` (manifold3d, float64), mm³;
- no vertex of one fragment inside the other: signed distance of every vertex near the other
  fragment's box (Open3D ``SurfaceQuery`` on the full closed surface), with the max depth;
- min clearance achieved: the smallest vertex-to-surface distance both ways and the exact
  surface-to-surface gap (manifold3d ``min_gap``, which also sees edge-edge approaches);
- deviation from the input: per-vertex displacement when the topology was kept, else the
  distance of every input vertex to the output surface; max and RMS overall and outside the
  fracture zone (input vertices within ``zone_mm`` of another fragment).

``clearance_field`` and ``PatchQuery`` are the penetration tests the removal methods run
between their iterations.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.signed_distance import SurfaceQuery


def in_box(points: np.ndarray, vertices: np.ndarray, reach: float) -> np.ndarray:
    """(k,) bool: ``points`` (k, 3) inside the bounding box of ``vertices`` grown by ``reach`` mm."""
    lo = vertices.min(axis=0) - reach
    hi = vertices.max(axis=0) + reach
    return np.all((points >= lo) & (points <= hi), axis=1)


def clearance_field(
    points: np.ndarray, counterpart: SurfaceQuery, box_vertices: np.ndarray, reach: float
) -> np.ndarray:
    """(k,) float64 mm signed distance of ``points`` (k, 3) to the counterpart surface.

    Only points inside the counterpart's box (``box_vertices``) grown by ``reach`` are queried;
    the others get ``+inf`` (they are farther than ``reach`` from it).
    """
    out = np.full(len(points), np.inf)
    near = np.flatnonzero(in_box(points, box_vertices, reach))
    if len(near):
        out[near] = counterpart.signed_distance(points[near])
    return out


class PatchQuery:
    """Closest points and signed distance against a *part* of a closed surface.

    ``vertices`` (n, 3) mm, ``faces`` (m, 3) int of the whole surface, ``face_mask`` (m,) bool
    of the part (e.g. the faces a removal step moved, plus rings). The sign comes from the
    normal of the face holding the closest point, so it is right near the patch (the methods
    query only vertices a few rings from the region) and wrong only behind creases sharper than
    90°; the final proof (``pair_check``) uses the whole surface instead.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray) -> None:
        self.faces = np.asarray(faces)[face_mask]
        self.empty = len(self.faces) == 0
        if not self.empty:
            self.query = SurfaceQuery(vertices, self.faces)

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(sd (k,) mm, outward (k, 3) unit)``: distance to the patch, negative behind it, and
        the unit direction from the closest point towards outside (``+inf`` and 0 when empty)."""
        if self.empty or len(points) == 0:
            return np.full(len(points), np.inf), np.zeros((len(points), 3))
        closest, _, normals = self.query.closest_points(points)
        offset = points - closest
        distance = np.linalg.norm(offset, axis=1)
        sign = np.where(np.einsum("ij,ij->i", offset, normals) < 0.0, -1.0, 1.0)
        sd = sign * distance
        return sd, outward_direction(offset, sd, normals)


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


class MovingSurface:
    """Signed distance to a closed surface of which only some vertices have moved.

    ``original``: the ``SurfaceQuery`` of the surface as it was, ``vertices`` (n, 3) mm /
    ``faces`` (m, 3) its arrays;
    ``moved_faces`` (m,) bool the faces touching vertices that may move. For a point whose
    closest point on the original lies on an unmoved face the exact original answer stands;
    the moved faces plus a buffer (``buffer_faces`` (m,) bool, a superset) are queried at their
    current positions as a ``PatchQuery`` and the nearer answer wins.
    """

    def __init__(
        self,
        original: SurfaceQuery,
        vertices: np.ndarray,
        faces: np.ndarray,
        moved_faces: np.ndarray,
        buffer_faces: np.ndarray,
    ) -> None:
        self.faces = np.asarray(faces)
        self.original = original
        self.box_vertices = np.asarray(vertices)
        self.moved_faces = np.asarray(moved_faces, dtype=bool)
        self.buffer_faces = np.asarray(buffer_faces, dtype=bool) | self.moved_faces

    def signed_distance(
        self, points: np.ndarray, current: np.ndarray, reach: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(sd (k,) mm, outward (k, 3) unit)`` of ``points`` (k, 3) to the surface whose vertices
        are now ``current`` (n, 3) mm; points beyond ``reach`` of the box get ``+inf``."""
        sd = np.full(len(points), np.inf)
        outward = np.zeros((len(points), 3))
        near = np.flatnonzero(in_box(points, np.vstack([self.box_vertices, current]), reach))
        if len(near) == 0:
            return sd, outward
        p = points[near]
        closest, face_ids, normals = self.original.closest_points(p)
        sd_original = self.original.signed_distance(p)
        dir_original = outward_direction(p - closest, sd_original, normals)
        sd_patch, dir_patch = PatchQuery(current, self.faces, self.buffer_faces).signed_distance(p)
        use_original = ~self.moved_faces[face_ids] & (np.abs(sd_original) <= np.abs(sd_patch))
        sd[near] = np.where(use_original, sd_original, sd_patch)
        outward[near] = np.where(use_original[:, None], dir_original, dir_patch)
        return sd, outward


def intersection_volume(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray) -> float:
    """Exact volume mm³ of A ∩ B (manifold3d, float64) of two closed manifold meshes."""
    from bonegraph.geometry.boolean_ops import manifold_solid

    return float((manifold_solid(va, fa, "A") ^ manifold_solid(vb, fb, "B")).volume())


def surface_gap(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, search_mm: float) -> float:
    """Exact smallest distance mm between the two surfaces, capped at ``search_mm`` (0 if they meet)."""
    from bonegraph.geometry.boolean_ops import manifold_solid

    return float(manifold_solid(va, fa, "A").min_gap(manifold_solid(vb, fb, "B"), search_mm))


def pair_check(
    va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, clearance_mm: float
) -> dict[str, float]:
    """The no-overlap proof for fragments A (``va`` (n, 3) mm, ``fa`` (m, 3)) and B.

    Keys: ``overlap_volume_mm3``, ``inside_vertices_a`` / ``_b`` (vertices with negative signed
    distance to the other), ``max_depth_mm`` (0 when none), ``min_vertex_clearance_mm`` (smallest
    signed vertex distance both ways, ``inf`` when the boxes are apart), ``min_surface_gap_mm``
    (exact, searched up to 2 × clearance + 1 mm).
    """
    reach = 2.0 * clearance_mm + 1.0
    sd_a = clearance_field(va, SurfaceQuery(vb, fb), vb, reach)
    sd_b = clearance_field(vb, SurfaceQuery(va, fa), va, reach)
    low = min(sd_a.min(), sd_b.min())
    return {
        "overlap_volume_mm3": intersection_volume(va, fa, vb, fb),
        "inside_vertices_a": int(np.count_nonzero(sd_a < 0)),
        "inside_vertices_b": int(np.count_nonzero(sd_b < 0)),
        "max_depth_mm": float(max(0.0, -low)),
        "min_vertex_clearance_mm": float(low),
        "min_surface_gap_mm": surface_gap(va, fa, vb, fb, reach),
    }


def deviation(
    v_in: np.ndarray,
    f_in: np.ndarray,
    v_out: np.ndarray,
    f_out: np.ndarray,
    zone: np.ndarray,
) -> tuple[np.ndarray, dict[str, float]]:
    """How far the output surface left the input one, per input vertex, and its statistics.

    ``v_in`` (n, 3) mm, ``f_in`` (m, 3); ``v_out``/``f_out`` the output; ``zone`` (n,) bool the
    input's fracture zone. With unchanged faces the deviation is the vertex displacement
    ``|v_out − v_in|``, otherwise the unsigned distance of each input vertex to the output
    surface. Returns ``(deviation (n,) mm, {deviation_max_mm, deviation_rms_mm,
    deviation_outside_zone_max_mm, deviation_outside_zone_rms_mm})``.
    """
    if f_in.shape == f_out.shape and np.array_equal(f_in, f_out):
        dev = np.linalg.norm(v_out - v_in, axis=1)
    else:
        dev = np.abs(SurfaceQuery(v_out, f_out).signed_distance(v_in))
    outside = dev[~zone]
    return dev, {
        "deviation_max_mm": float(dev.max()),
        "deviation_rms_mm": float(np.sqrt(np.mean(dev**2))),
        "deviation_outside_zone_max_mm": float(outside.max()) if len(outside) else 0.0,
        "deviation_outside_zone_rms_mm": float(np.sqrt(np.mean(outside**2))) if len(outside) else 0.0,
    }
