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
the pair falls back to the clearance projection of the inputs (``BooleanPair.fallback``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.errors import InputDataError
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


def already_welded(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """True when (V (n, 3) float64, F (m, 3)) has no two equal vertex rows (-0.0 already made
    0.0), no face with a repeated corner and no unreferenced vertex. Equal rows have equal
    hashes of their bits; if no two hashes are equal no rows are (equal hashes of different rows
    only cost the caller the exact path)."""
    if len(vertices) == 0 or len(faces) == 0:
        return False
    bits = np.ascontiguousarray(vertices).view(np.uint64)
    with np.errstate(over="ignore"):
        key = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        key ^= bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
        key ^= bits[:, 2] * np.uint64(0x165667B19E3779F9)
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
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = len(vertices)
    normal = np.zeros((n, 3))
    for k in range(3):  # the three corners of every face at once
        np.add.at(normal, faces[:, k], cross)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    face_normal = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
    cosine = np.full(n, 1.0)
    for k in range(3):
        np.minimum.at(cosine, faces[:, k], np.einsum("ij,ij->i", normal[faces[:, k]], face_normal))
    factor = 1.0 / np.clip(cosine, 0.5, 1.0)
    return vertices + normal * (distance * factor)[:, None]


def drop_slivers(solid, min_volume_mm3: float):
    """``(solid, dropped)``: the components of ``solid`` with volume ≥ ``min_volume_mm3`` and
    how many smaller ones were removed."""
    import manifold3d

    parts = solid.decompose()
    keep = [p for p in parts if p.volume() >= min_volume_mm3]
    if len(keep) == len(parts):
        return solid, 0
    return manifold3d.Manifold.compose(keep), len(parts) - len(keep)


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


def cleaned(solid, min_volume_mm3: float, seam_tolerance_mm: float):
    """``(solid, slivers)`` after dropping small components and collapsing degenerate faces."""
    solid, slivers = drop_slivers(solid, min_volume_mm3)
    if seam_tolerance_mm > 0:
        solid = solid.simplify(seam_tolerance_mm)
    return solid, slivers


def cut_by(solid, tool_vertices: np.ndarray, tool_faces: np.ndarray, offset_mm: float, name: str):
    """``solid − (tool offset by offset_mm)``; the offset tool is welded and checked first."""
    grown = offset_vertices(tool_vertices, tool_faces, offset_mm)
    return solid - manifold_solid(grown, tool_faces, f"{name} (offset tool)")


def touched_up(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float,
    share_a: float,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Vertices of the cut fragments after pushing the spots still nearer than ``clearance_mm``,
    and whether the last round still found some (then the pushes did not settle).

    Where the vertex-normal offset falls short (knife-edge rims of a cut) the last-cut fragment
    (A unless it gave up nothing) moves its too-near vertices and edge midpoints out to the
    clearance along the other's normal, the other kept as is, for up to ``rounds`` rounds
    (the clearance-projection pushes, without relaxation: the deficits are small).
    """
    from bonegraph.geometry.clearance_projection import clearance_round, free_edges
    from bonegraph.geometry.laplacian_flatten import pair_setup

    va, vb = np.array(va, dtype=np.float64), np.array(vb, dtype=np.float64)
    tolerance = 0.005
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance)
    if not (setup.region_a.any() or setup.region_b.any()):
        return va, vb, False
    samples = (
        np.flatnonzero(setup.free_a),
        free_edges(fa, setup.free_a),
        np.flatnonzero(setup.free_b),
        free_edges(fb, setup.free_b),
    )
    shares = (1.0, 0.0) if share_a > 0 else (0.0, 1.0)
    for _ in range(rounds):
        near_a, near_b = clearance_round(
            va, fa, vb, fb, setup, samples, shares, clearance_mm, clearance_mm + tolerance
        )
        if not (near_a.any() or near_b.any()):
            return va, vb, False
    return va, vb, True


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
        solid_b, dropped = cleaned(
            cut_by(solid_b, partial, fa, offset, names[0]), min_volume_mm3, seam_tolerance_mm
        )
        vb_new, fb_new = solid_arrays(solid_b)
        slivers += dropped
    if share_a > 0.0:
        cut = cut_by(solid_a, vb_new, fb_new, offset, names[1])
        solid_a, dropped = cleaned(cut, min_volume_mm3, seam_tolerance_mm)
        va_new, fa_new = solid_arrays(solid_a)
        slivers += dropped
    if len(fa_new) == 0 or len(fb_new) == 0:
        empty = names[0] if len(fa_new) == 0 else names[1]
        raise InputDataError(
            f"{empty}: the Boolean removal left nothing of this fragment (it lies inside the other); "
            "check the reduction or give the overlap to the other fragment (split)"
        )
    unsettled = False
    if touch_up_rounds:
        va_new, vb_new, unsettled = touched_up(
            va_new, fa_new, vb_new, fb_new, clearance_mm, share_a, touch_up_rounds
        )
    if fall_back and unsettled:
        from bonegraph.geometry.overlap_check import pair_check, passes_check

        if not passes_check(pair_check(va_new, fa_new, vb_new, fb_new, clearance_mm), clearance_mm):
            # knife-edge rims the offset and the pushes miss; projecting the cut meshes was tried
            # and does not settle on their seams either, so the input pair is projected instead
            from bonegraph.geometry.clearance_projection import project_pair

            projected = project_pair(va, fa, vb, fb, clearance_mm, share_a)
            return BooleanPair(projected.va, np.asarray(fa), projected.vb, np.asarray(fb), 0, "project")
    return BooleanPair(va_new, fa_new, vb_new, fb_new, slivers)
