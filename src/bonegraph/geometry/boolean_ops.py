"""geometry/boolean_ops.py — overlap removal by exact Boolean difference (manifold3d, float64).

For a pair (A, B) with clearance ``c`` and ``share_a`` = the part of the overlap A gives up:

1. ``B' = B − offset(A_partial, c)`` where ``A_partial`` is A with each vertex nearer than ``c``
   to B pulled back by ``share_a · (c − sd)`` along B's outward normal (the dividing surface
   of the overlap; skipped when A takes all of it);
2. ``A' = A − offset(B', c)`` (skipped when B takes all of it): A is cut by the *final* B'
   grown by the clearance, so the clearance holds by construction wherever the offset is right.

The offset moves each vertex along its area-weighted normal by ``c / min(n_v · n_f)`` over its
faces (capped at 2c): every incident face plane then moves by at least ``c`` at each corner,
hence the whole moved triangle lies at least ``c`` beyond its old plane. A true Minkowski
sum with a sphere or a level-set offset would be exact at sharp convex edges too, but costs
seconds at 250k faces and resamples the whole bone; bone meshes near a fracture are smooth on
the 0.2 mm scale (edges ~1 mm, curvature radii ≫ c), and ``overlap_check`` measures the real
clearance of the outputs anyway.

Before every Boolean the arrays are welded (coincident vertices merged) and checked to form a
closed 2-manifold (manifold3d refuses anything else). After it, components smaller than
``min_volume_mm3`` (Boolean slivers) are dropped and near-degenerate seam triangles are
collapsed (manifold3d ``simplify`` at ``seam_tolerance_mm``, off by default). Where the offset
still falls short, ``touched_up`` pushes the few too-near vertices of the last-cut fragment
out to the clearance (no topology change); if its pushes do not settle and the proof fails,
the pair falls back to the clearance projection of the inputs (``BooleanPair.fallback``). A
vertex the last push round left nearer than the proof accepts condemns the cut at once (the
full proof is skipped). Each offset tool has the topology of a manifold already built (A, or
the cut B'), so it is that manifold warped to the offset positions rather than rebuilt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.topology import face_cross
from bonegraph.geometry.validation import checked_mesh


def welded(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (k, 3) float64, faces (m', 3) int32)`` with coincident vertices merged,
    faces that collapse onto a repeated vertex dropped and unreferenced vertices removed.

    Arrays that need none of this (the usual case: every mesh after its first weld) come back
    as they are, in their own order; the test is one sort of a 64-bit hash per vertex."""
    vertices = np.asarray(vertices, dtype=np.float64) + 0.0  # + 0.0 turns -0.0 into 0.0
    faces = np.asarray(faces)
    if already_welded(vertices, faces):
        return vertices, faces.astype(np.int32)
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[np.asarray(faces, dtype=np.int64)]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    faces = faces[keep]
    used, compact = np.unique(faces, return_inverse=True)
    return unique[used], compact.reshape(-1, 3).astype(np.int32)


def position_keys(vertices: np.ndarray) -> np.ndarray:
    """(n,) uint64 hash of the bits of each (n, 3) float64 row: equal rows, equal keys (-0.0
    and 0.0 differ: add 0.0 first where that matters)."""
    bits = np.ascontiguousarray(vertices, dtype=np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        key = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        key ^= bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
        key ^= bits[:, 2] * np.uint64(0x165667B19E3779F9)
    return key


def already_welded(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """True when (V (n, 3) float64, F (m, 3)) has no two equal vertex rows (-0.0 already made
    0.0), no face with a repeated corner and no unreferenced vertex. Equal rows have equal
    hashes of their bits; if no two hashes are equal no rows are (equal hashes of different rows
    only cost the caller the exact path)."""
    if len(vertices) == 0 or len(faces) == 0:
        return False
    key = position_keys(vertices)
    key.sort()
    if np.any(key[1:] == key[:-1]):
        return False
    distinct = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    return bool(distinct.all() and np.bincount(faces.ravel(), minlength=len(vertices)).all())


def manifold_solid(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """A ``manifold3d.Manifold`` of (V, F) after welding, or ``InputDataError`` if not a closed
    2-manifold (``vertices`` (n, 3) mm, ``faces`` (m, 3) int)."""
    import manifold3d

    vertices, faces = checked_mesh(vertices, faces, name)
    vertices, faces = welded(vertices, faces)
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(vertices),
            tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
        )
    )
    status = solid.status()
    if status != manifold3d.Error.NoError:
        raise InputDataError(
            f"{name}: not a closed 2-manifold for the Boolean ({status.name}); run mesh repair (close holes, "
            "fix non-manifold edges) first"
        )
    return solid


def solid_arrays(solid) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64 mm, faces (m, 3) int32)`` of a ``manifold3d.Manifold``."""
    mesh = solid.to_mesh64()
    return (
        np.ascontiguousarray(np.asarray(mesh.vert_properties)[:, :3], dtype=np.float64),
        np.ascontiguousarray(np.asarray(mesh.tri_verts), dtype=np.int32),
    )


def offset_vertices(vertices: np.ndarray, faces: np.ndarray, distance: float) -> np.ndarray:
    """(n, 3) mm vertices moved outward by ``distance`` mm so each face plane moves ≥ distance.

    Each vertex goes along its area-weighted normal ``n_v`` by ``distance / min_f(n_v · n_f)``
    over its faces, the factor capped at 2 (see the module doc for why this offset suffices).
    """
    cross = face_cross(vertices, faces)
    n = len(vertices)
    corners = np.asarray(faces).ravel()  # face j's three corners are rows 3j, 3j + 1, 3j + 2
    normal = np.stack([np.bincount(corners, np.repeat(cross[:, j], 3), minlength=n) for j in range(3)], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    face_normal = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
    cosine = np.full(n, 1.0)
    for k in range(3):
        np.minimum.at(cosine, faces[:, k], np.einsum("ij,ij->i", normal[faces[:, k]], face_normal))
    factor = 1.0 / np.clip(cosine, 0.5, 1.0)
    return vertices + normal * (distance * factor)[:, None]


def own_order(solid, vertices: np.ndarray) -> np.ndarray | None:
    """(k,) int64: for each vertex of ``solid`` in its own order (the order of ``to_mesh64``
    and ``warp_batch``) the row of ``vertices`` (n, 3) mm at exactly its position; None when
    the solid's vertices are not exactly those rows (its construction welded or dropped some)."""
    own = solid_arrays(solid)[0]
    if len(own) != len(vertices):
        return None
    if np.array_equal(own, vertices):
        return np.arange(len(own))
    # rows sorted by their hash line up when the sets are equal (a hash tie between different
    # rows only fails the exact comparison: the caller then builds instead of warping)
    mine, theirs = np.argsort(position_keys(own)), np.argsort(position_keys(vertices + 0.0))
    if not np.array_equal(own[mine], vertices[theirs]):
        return None
    order = np.empty(len(own), dtype=np.int64)
    order[mine] = theirs
    return order


def offset_tool(solid, vertices: np.ndarray, faces: np.ndarray, moved: np.ndarray, distance: float, name: str):
    """The surface (``moved`` (n, 3) mm, ``faces``) offset outward by ``distance`` mm, as a
    ``manifold3d.Manifold``, where ``solid`` is the manifold built from (``vertices``, ``faces``).

    Same topology, new positions: the solid is warped (``Manifold.warp_batch``: no new
    halfedge structure, ~0.13 s instead of ~0.3 s at 250k faces) when its vertices are exactly
    the rows of ``vertices``; otherwise the offset arrays are welded, checked and built."""
    order = own_order(solid, vertices)
    if order is None:
        return manifold_solid(offset_vertices(moved, faces, distance), faces, f"{name} (offset tool)")
    grown = offset_vertices(moved[order], solid_arrays(solid)[1], distance)
    return solid.warp_batch(lambda _: grown)


def drop_slivers(vertices: np.ndarray, faces: np.ndarray, min_volume_mm3: float) -> tuple[np.ndarray, np.ndarray, int]:
    """``(vertices (k, 3) mm, faces (m', 3) int32, dropped)``: the connected components of the
    closed surface (``vertices`` (n, 3) mm, ``faces`` (m, 3)) enclosing at least
    ``min_volume_mm3`` and how many smaller ones were removed (vertices renumbered)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, dtype=np.int64)
    n = len(vertices)
    graph = coo_matrix((np.ones(2 * len(faces)), (faces[:, :2].ravel(), faces[:, 1:].ravel())), shape=(n, n))
    count, label = connected_components(graph, directed=False)
    if count <= 1:
        return vertices, faces.astype(np.int32), 0
    centred = vertices - vertices.mean(axis=0)  # less cancellation in the sums
    tet = np.einsum("ij,ij->i", centred[faces[:, 0]], face_cross(centred, faces)) / 6.0  # v0 · (v1 × v2) / 6
    keep = np.bincount(label[faces[:, 0]], weights=tet, minlength=count) >= min_volume_mm3
    if keep.all():
        return vertices, faces.astype(np.int32), 0
    kept_vertex = keep[label]
    renumber = np.cumsum(kept_vertex) - 1
    kept_faces = renumber[faces[keep[label[faces[:, 0]]]]].astype(np.int32)
    return vertices[kept_vertex], kept_faces, int(count - np.count_nonzero(keep))


def degenerate_faces(vertices: np.ndarray, faces: np.ndarray, min_angle_deg: float = 1.0) -> int:
    """Number of faces with a corner angle below ``min_angle_deg`` (needles and caps)."""
    tri = vertices[faces]
    edges = [tri[:, (k + 1) % 3] - tri[:, k] for k in range(3)]
    lengths = [np.linalg.norm(e, axis=1) for e in edges]
    smallest = np.full(len(faces), np.pi)
    for k in range(3):
        u, w = edges[k], -edges[(k + 2) % 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", u, w) / (lengths[k] * lengths[(k + 2) % 3])
        smallest = np.minimum(smallest, np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)))
    return int(np.count_nonzero(smallest < np.radians(min_angle_deg)))


@dataclass(frozen=True)
class BooleanPair:
    """Result of the Boolean removal on one pair: new arrays of A and B, slivers dropped, and
    ``fallback`` = "project" when the cut and its touch-up failed the proof and the arrays are
    the clearance projection of the input pair instead ("" otherwise)."""

    va: np.ndarray
    fa: np.ndarray
    vb: np.ndarray
    fb: np.ndarray
    slivers_dropped: int
    fallback: str = ""


def cleaned(solid, min_volume_mm3: float, seam_tolerance_mm: float) -> tuple[np.ndarray, np.ndarray, int]:
    """``(vertices (k, 3) mm, faces (m, 3) int32, slivers)`` of ``solid`` after dropping small
    components and collapsing degenerate faces."""
    vertices, faces, slivers = drop_slivers(*solid_arrays(solid), min_volume_mm3)
    if seam_tolerance_mm > 0:
        vertices, faces = solid_arrays(manifold_solid(vertices, faces).simplify(seam_tolerance_mm))
    return vertices, faces, slivers


def touched_up(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float,
    share_a: float,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(va, vb, near_a (na,) bool, near_b (nb,) bool)``: vertices of the cut fragments after
    pushing the spots still nearer than ``clearance_mm``, and the vertices the last round still
    found too near (before its pushes; all False when the pushes settled).

    Where the vertex-normal offset falls short (knife-edge rims of a cut) the last-cut fragment
    (A unless it gave up nothing) moves its too-near vertices and edge midpoints out to the
    clearance along the other's normal, the other kept as is, for up to ``rounds`` rounds
    (the clearance-projection pushes, without relaxation: the deficits are small).
    """
    from bonegraph.geometry.clearance_projection import clearance_round, free_samples
    from bonegraph.geometry.laplacian_flatten import pair_setup

    tolerance = 0.005
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance)
    part_a, part_b = setup.part_a, setup.part_b
    settled = np.zeros(len(va), dtype=bool), np.zeros(len(vb), dtype=bool)
    if not (setup.region_a.any() or setup.region_b.any()):
        return np.array(va, dtype=np.float64), np.array(vb, dtype=np.float64), *settled
    pa, pb = part_a.vertices.copy(), part_b.vertices.copy()  # the pushes move the parts only
    samples, bounds = free_samples(setup)
    shares = (1.0, 0.0) if share_a > 0 else (0.0, 1.0)
    for _ in range(rounds):
        near_a, near_b = clearance_round(
            pa, part_a.faces, pb, part_b.faces, setup, samples, shares, clearance_mm, clearance_mm + tolerance, bounds
        )
        if not (near_a.any() or near_b.any()):
            return part_a.scatter(pa, va), part_b.scatter(pb, vb), *settled
    near = part_a.scatter(near_a, settled[0]), part_b.scatter(near_b, settled[1])
    return part_a.scatter(pa, va), part_b.scatter(pb, vb), *near


def fails_for_sure(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    near_a: np.ndarray,
    near_b: np.ndarray,
    clearance_mm: float,
) -> bool:
    """True when a ``near_a`` (na,) bool vertex of A lies so near B's surface (or a ``near_b``
    vertex of B so near A's) that ``passes_check`` must fail: the distance of a surface point
    to any part of the other surface bounds the surface gap from above, so the full proof can
    be skipped. The part is the other's faces touching the box of the near vertices grown by
    the clearance (a small query instead of the whole fragment's).

    The distances come from float32 queries (~1e-5 mm at bone coordinates), so each bound is
    raised by 1e-4 mm: a pair this cannot condemn goes to the full proof."""
    from bonegraph.geometry.overlap_check import in_box, passes_check
    from bonegraph.geometry.signed_distance import SurfaceQuery

    gap = np.inf
    for vertices, near, other_v, other_f in ((va, near_a, vb, fb), (vb, near_b, va, fa)):
        points = vertices[near]
        if len(points) == 0:
            continue
        nearby = in_box(other_v, points, clearance_mm)
        part = np.asarray(other_f)[nearby[other_f].any(axis=1)]
        if len(part):
            gap = min(gap, float(SurfaceQuery(other_v, part).distance(points).min()) + 1e-4)
    bound = {"overlap_volume_mm3": 0.0, "inside_vertices_a": 0, "inside_vertices_b": 0, "min_surface_gap_mm": gap}
    return not passes_check(bound, clearance_mm)


def boolean_pair(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float = 0.2,
    share_a: float = 0.5,
    min_volume_mm3: float = 0.01,
    seam_tolerance_mm: float = 0.0,
    names: tuple[str, str] = ("A", "B"),
    touch_up_rounds: int = 8,
    fall_back: bool = True,
) -> BooleanPair:
    """Remove the overlap of A (``va`` (na, 3) mm, ``fa``) and B by Boolean differences, A
    giving up ``share_a`` of it and B the rest, leaving ``clearance_mm`` between them.

    When the touch-up does not settle and the proof (``overlap_check.pair_check``) fails,
    ``fall_back`` runs the clearance projection on the input pair instead (faces kept,
    ``BooleanPair.fallback == "project"``)."""
    from bonegraph.geometry.clearance_projection import pulled_back

    solid_a, solid_b = manifold_solid(va, fa, names[0]), manifold_solid(vb, fb, names[1])
    slivers = 0
    # the offset of a simplified surface may sit short by the simplification tolerance
    offset = clearance_mm + seam_tolerance_mm
    va_new, fa_new, vb_new, fb_new = va, fa, vb, fb
    if share_a < 1.0:
        partial = pulled_back(va, fa, vb, fb, clearance_mm, share_a)
        solid_b = solid_b - offset_tool(solid_a, va, fa, partial, offset, names[0])
        vb_new, fb_new, dropped = cleaned(solid_b, min_volume_mm3, seam_tolerance_mm)
        slivers += dropped
    if share_a > 0.0:
        # B' is warped when it is the cut itself (no sliver dropped, no simplify), else built
        cut = solid_a - offset_tool(solid_b, vb_new, fb_new, vb_new, offset, names[1])
        va_new, fa_new, dropped = cleaned(cut, min_volume_mm3, seam_tolerance_mm)
        slivers += dropped
    if len(fa_new) == 0 or len(fb_new) == 0:
        empty = names[0] if len(fa_new) == 0 else names[1]
        raise InputDataError(
            f"{empty}: the Boolean removal left nothing of this fragment (it lies inside the other); "
            "check the reduction or give the overlap to the other fragment (split)"
        )
    near_a = np.zeros(len(va_new), dtype=bool)
    near_b = np.zeros(len(vb_new), dtype=bool)
    if touch_up_rounds:
        va_new, vb_new, near_a, near_b = touched_up(
            va_new, fa_new, vb_new, fb_new, clearance_mm, share_a, touch_up_rounds
        )
    if fall_back and (near_a.any() or near_b.any()):
        from bonegraph.geometry.overlap_check import pair_check, passes_check

        if fails_for_sure(va_new, fa_new, vb_new, fb_new, near_a, near_b, clearance_mm) or not passes_check(
            pair_check(va_new, fa_new, vb_new, fb_new, clearance_mm), clearance_mm
        ):
            # knife-edge rims the offset and the pushes miss; projecting the cut meshes was tried
            # and does not settle on their seams either, so the input pair is projected instead
            from bonegraph.geometry.clearance_projection import project_pair

            projected = project_pair(va, fa, vb, fb, clearance_mm, share_a)
            return BooleanPair(projected.va, np.asarray(fa), projected.vb, np.asarray(fb), 0, "project")
    return BooleanPair(va_new, fa_new, vb_new, fb_new, slivers)
