"""geometry/removal/boolean_ops.py — overlap removal by exact Boolean difference (manifold3d, float64).

For a pair (A, B) with clearance ``c`` and ``share_a`` = the part of the overlap A gives up,
one fragment keeps its faces and the other is cut:

- ``0 < share_a < 1``: A gives up its share by the clearance projection (``project``: ``project_pair``, the
  faces kept, its vertices moved out of the overlap) and that surface ``A'`` divides the
  overlap; ``B' = B − offset(A', c)``;
- ``share_a = 0``: ``B' = B − offset(A, c)``; ``share_a = 1``: ``A' = A − offset(B, c)``.

The cut fragment then lies at least ``c`` from the kept one wherever the offset tool contains
the kept surface grown by ``c``, and its cut surface follows the kept one at exactly ``c``
(a snug fit). The tool is always an input-like surface: the offset of a Boolean seam (sharp
creases between the fracture surface and the cut) was the weak spot of cutting both.

The offset moves each vertex along a direction ``d`` by ``c / min_f(d · n_f)`` over its faces
(capped at 10c): every incident face plane then moves by at least ``c`` at each corner, hence
the whole moved triangle lies at least ``c`` beyond its old plane. ``d`` is the area-weighted
normal, or where that leaves a face nearly edge-on (rough fracture surfaces, folded input
faces) the direction that maximises the smallest ``d · n_f`` (``offset_directions``); near the
cut fragment the offsets are evened out and lifted back to that condition (a rough surface's
plain offset folds over itself, and the cut keeps material inside the folds). A true
Minkowski sum or a level-set offset would also be exact at sharp convex edges, but costs
seconds at 250k faces and resamples the whole bone; ``overlap_check`` measures the real
clearance of the outputs anyway.

Before every Boolean the arrays are welded (coincident vertices merged) and checked to form a
closed 2-manifold (manifold3d refuses anything else). After it, components smaller than
``min_volume_mm3`` (Boolean slivers) are dropped and the seam's sliver triangles (an angle
below ``seam_min_angle_deg``: needles and caps of the cut) are collapsed or flipped away
(``seam_repair``; the cut fragment's own vertices stay where they are). Where the offset
still falls short, ``touched_up`` pushes the few too-near vertices of the cut fragment out to
the clearance (no topology change); if its pushes do not settle and the proof fails, the pair
falls back to the clearance projection of the inputs (``BooleanPair.fallback``) when that
converges. The samples the last push round still found too near are measured again against
the whole other surface first (``cut_passes``): one nearer than the proof accepts condemns the
cut at once, all of them clear settle it (the patch queries' sign can flip at the feather edges
of a seam); only in between does the full proof run. A cut that shatters the fragment (more
than ``CUT_GROWTH_LIMIT`` times its faces: it met a surface it had been cut to in an earlier
pass) falls back to the projection at once.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.solid import manifold_solid, position_keys, solid_arrays
from bonegraph.geometry.mesh.topology import face_cross
from bonegraph.geometry.removal.overlap_check import near_surface
from bonegraph.geometry.removal.pair_setup import SHALLOW_OVERLAP_MM, PairRemoval, RemovalPair
from bonegraph.geometry.removal.surface_offset import offset_vertices
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline

TOOL_REACH_MM = 0.5  # mm: the tool's offsets are evened out within this + twice the offset of the cut one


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
    return int(np.count_nonzero(smallest_angles(vertices, faces) < np.radians(min_angle_deg)))


def smallest_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) rad: each face's smallest corner angle (0 for a zero-length edge)."""
    tri = vertices[faces]
    edges = [tri[:, (k + 1) % 3] - tri[:, k] for k in range(3)]
    lengths = [np.linalg.norm(e, axis=1) for e in edges]
    smallest = np.full(len(faces), np.pi)
    for k in range(3):
        u, w = edges[k], -edges[(k + 2) % 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", u, w) / (lengths[k] * lengths[(k + 2) % 3])
        smallest = np.minimum(smallest, np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)))
    return smallest


class FragmentConsumed(InputDataError):
    """The Boolean cut left nothing of the fragment ``name`` (it lies inside the other)."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(
            f"{name}: the Boolean removal left nothing of this fragment (it lies inside the other); "
            "check the reduction or give the overlap to the other fragment (split)"
        )


@dataclass(frozen=True)
class BooleanPair:
    """Result of the Boolean removal on one pair: new arrays of A and B, sliver pieces dropped,
    seam sliver faces repaired (collapses + flips), seam faces left with an angle below 1°, and
    ``fallback`` = "project" when the cut and its touch-up failed the proof and the arrays are
    the clearance projection of the input pair instead ("" otherwise)."""

    va: np.ndarray
    fa: np.ndarray
    vb: np.ndarray
    fb: np.ndarray
    slivers_dropped: int
    seam_repairs: int = 0
    seam_degenerate_faces: int = 0
    fallback: str = ""


@dataclass(frozen=True)
class CutFragment:
    """The cut fragment's arrays (``vertices`` (k, 3) mm, ``faces`` (m, 3) int32), sliver pieces
    dropped, seam sliver faces repaired, and seam faces left degenerate (an angle below 1°)."""

    vertices: np.ndarray
    faces: np.ndarray
    slivers_dropped: int
    seam_repairs: int
    seam_degenerate_faces: int


def cleaned(solid, uncut: np.ndarray, min_volume_mm3: float, seam_min_angle_deg: float) -> CutFragment:
    """``solid`` (the cut of a fragment whose vertices were ``uncut`` (n, 3) mm) with its small
    components dropped and the slivers of its seam (faces with a vertex not among ``uncut``)
    repaired (``seam_repair``; 0 degrees: off)."""
    from bonegraph.geometry.removal.seam_repair import repaired_seam

    vertices, faces, slivers = drop_slivers(*solid_arrays(solid), min_volume_mm3)
    own = np.isin(position_keys(vertices), position_keys(np.asarray(uncut, dtype=np.float64) + 0.0))
    seam = ~own[faces].all(axis=1)
    repairs = 0
    if seam_min_angle_deg > 0 and seam.any():
        vertices, faces, own, repairs = repaired_seam(vertices, faces, seam, own, seam_min_angle_deg)
        seam = ~own[faces].all(axis=1)
    return CutFragment(vertices, faces, slivers, repairs, degenerate_faces(vertices, faces[seam]))


def touched_up(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float,
    move_a: bool,
    rounds: int,
    deadline: Deadline = NO_DEADLINE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(va, vb, near_a (na,) bool, near_b (nb,) bool)``: vertices of the pair after pushing
    the spots still nearer than ``clearance_mm``, and the vertices the last round still found
    too near (before its pushes; all False when the pushes settled).

    Where the offset falls short the cut fragment (A when ``move_a``, else B) moves its too-near
    vertices and edge midpoints out to the clearance along the other's normal, the other kept
    as is, for up to ``rounds`` rounds (the clearance-projection pushes, without relaxation:
    the deficits are small), each checking ``deadline``.
    """
    from bonegraph.geometry.removal.pair_setup import pair_setup
    from bonegraph.geometry.removal.pushes import clearance_round, free_samples

    tolerance = 0.005
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance)
    part_a, part_b = setup.part_a, setup.part_b
    settled = np.zeros(len(va), dtype=bool), np.zeros(len(vb), dtype=bool)
    if not (setup.region_a.any() or setup.region_b.any()):
        return np.array(va, dtype=np.float64), np.array(vb, dtype=np.float64), *settled
    pa, pb = part_a.vertices.copy(), part_b.vertices.copy()  # the pushes move the parts only
    samples, bounds = free_samples(setup)
    shares = (1.0, 0.0) if move_a else (0.0, 1.0)
    for _ in range(rounds):
        deadline.check("the Boolean's touch-up")
        near_a, near_b = clearance_round(
            pa, part_a.faces, pb, part_b.faces, setup, samples, shares, clearance_mm, clearance_mm + tolerance, bounds
        )
        if not (near_a.any() or near_b.any()):
            return part_a.scatter(pa, va), part_b.scatter(pb, vb), *settled
    near = part_a.scatter(near_a, settled[0]), part_b.scatter(near_b, settled[1])
    return part_a.scatter(pa, va), part_b.scatter(pb, vb), *near


def suspects_gap(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    near_a: np.ndarray,
    near_b: np.ndarray,
) -> float:
    """mm: the smallest signed distance to the other fragment's whole surface (Open3D, the sign
    by its inside test) over the ``near_a`` (na,) bool vertices of A, the ``near_b`` ones of B
    and the midpoints of their edges; ``inf`` when there are none.

    These are the samples the touch-up's last round still found too near; its patch queries
    take the sign from pseudonormals, which flip at a seam's feather edges (faces meeting at a
    few degrees: two femur samples read 0.22 mm inside while 0.22 mm outside)."""
    from bonegraph.geometry.mesh.topology import directed_edges
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    gap = np.inf
    for vertices, faces, near, other_v, other_f in ((va, fa, near_a, vb, fb), (vb, fb, near_b, va, fa)):
        if not near.any():
            continue
        edges = directed_edges(np.asarray(faces))
        edges = edges[near[edges[:, 0]]]
        points = np.vstack([vertices[near], 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])])
        gap = min(gap, float(SurfaceQuery(other_v, other_f).signed_distance(points).min()))
    return gap


def cut_passes(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    near_a: np.ndarray,
    near_b: np.ndarray,
    clearance_mm: float,
) -> bool:
    """Whether the pair passes the proof, given the ``near_a`` / ``near_b`` vertices the
    touch-up's last round still found too near (every other sample is at least
    ``clearance_mm`` away). The suspects' exact distances bound the surface gap from above (a
    point of one surface is at least that far from the other): all clear settles the pair as
    the touch-up would have, one nearer than the proof accepts condemns it, else the full proof
    decides."""
    from bonegraph.geometry.removal.overlap_check import PROOF_SLACK_MM, pair_check, passes_check

    gap = suspects_gap(va, fa, vb, fb, near_a, near_b)
    if gap >= clearance_mm:
        return True
    if gap + 1e-4 < clearance_mm - PROOF_SLACK_MM:  # 1e-4: the float32 queries' error
        return False
    return passes_check(pair_check(va, fa, vb, fb, clearance_mm), clearance_mm)


CUT_GROWTH_LIMIT = 4  # a cut fragment with more than this many times its faces (+ the slack) has shattered
CUT_GROWTH_SLACK = 2000


def cut_by_offset(
    kept: np.ndarray,
    kept_faces: np.ndarray,
    cut: np.ndarray,
    cut_faces: np.ndarray,
    clearance_mm: float,
    min_volume_mm3: float,
    seam_min_angle_deg: float,
    names: tuple[str, str],
) -> CutFragment:
    """The ``cut`` fragment minus the ``kept`` one grown by the clearance (its offsets evened
    out within ``TOOL_REACH_MM`` + twice the offset of the cut one), cleaned (``names``: kept,
    cut)."""
    kept = np.asarray(kept, dtype=np.float64)
    meets_cut = near_surface(kept, np.asarray(cut, dtype=np.float64), cut_faces, TOOL_REACH_MM + 2.0 * clearance_mm)
    grown = offset_vertices(kept, kept_faces, clearance_mm, relax=meets_cut)
    tool = manifold_solid(grown, kept_faces, f"{names[0]} (offset tool)")
    return cleaned(manifold_solid(cut, cut_faces, names[1]) - tool, cut, min_volume_mm3, seam_min_angle_deg)


def boolean_pair(
    pair: RemovalPair,
    min_volume_mm3: float = 0.01,
    seam_min_angle_deg: float = 2.0,
    names: tuple[str, str] = ("A", "B"),
    touch_up_rounds: int = 8,
    fall_back: bool = True,
    deadline: Deadline = NO_DEADLINE,
    *,
    project: Callable[..., PairRemoval],
) -> BooleanPair:
    """Remove the overlap of the ``pair``'s A (``va`` (na, 3) mm, ``fa``) and B, A giving up ``share_a`` of it
    and B the rest, leaving ``clearance_mm`` between them: B is cut by the Boolean difference
    with A (after A's share of the projection) grown by the clearance, or A by B's when A gives
    up everything (see the module doc).

    When the touch-up does not settle and the proof (``overlap_check.pair_check``) fails,
    ``fall_back`` runs the clearance projection on the input pair instead (faces kept,
    ``BooleanPair.fallback == "project"``). The projections and the touch-up check ``deadline``.
    ``project`` is the clearance projection (``clearance_projection.project_pair``, given by the
    caller: one removal method does not import another).

    A's share is projected without the snug fit (B's cut follows A' anyway, and the pulls leave A'
    rougher for its offset); where the overlap is shallower than ``SHALLOW_OVERLAP_MM`` its pumped
    vertices are brought back first (the shallow LHDL femur's A moved 1.26 mm for a 0.62 mm deep
    overlap; FracSegNet 004 LI and SA 1.9 / 1.5 mm for 0.17 / 0.24 mm), and where B's cut by that
    A' fails its proof the cut is made again by A' as the rounds left it. Deeper pairs keep the
    rounds' A' at once: on avulsion 466654 (3.6 mm deep) the cuts by the unpumped A' failed on 9 of
    41 pairs and their second cuts cost ~15 s."""
    cut = functools.partial(
        _cut_pair, pair, min_volume_mm3=min_volume_mm3, seam_min_angle_deg=seam_min_angle_deg, names=names,
        touch_up_rounds=touch_up_rounds, fall_back=fall_back, deadline=deadline, project=project,
    )
    if not 0.0 < pair[5] < 1.0:
        return cut(None)
    projected = project(pair, snug=False, deadline=deadline, unpump_shallower_mm=SHALLOW_OVERLAP_MM)
    if projected.deepest_mm >= SHALLOW_OVERLAP_MM:
        return cut(projected)
    first = cut(projected, last=False)
    return first if first is not None else cut(projected.rounds_left() if projected.rounds_left else projected)


def _cut_pair(
    pair: RemovalPair,
    projected: PairRemoval | None,
    *,
    min_volume_mm3: float,
    seam_min_angle_deg: float,
    names: tuple[str, str],
    touch_up_rounds: int,
    fall_back: bool,
    deadline: Deadline,
    project: Callable[..., PairRemoval],
    last: bool = True,
) -> BooleanPair | None:
    """``boolean_pair``'s cut of B by A' (``projected``'s A, or A itself for a split of 0) grown by
    the clearance, or of A by B for a split of 1; touched up and, where that fails its proof, the
    projection of the inputs (``fall_back``) or, unless this is the ``last`` cut to try, None."""
    va, fa, vb, fb, clearance_mm, share_a = pair[:6]
    cut_a = share_a >= 1.0
    if cut_a:
        kept, kept_faces, cut, cut_faces = vb, fb, va, fa
    elif projected is not None:
        kept, kept_faces, cut, cut_faces = projected.va, fa, vb, fb
    else:
        kept, kept_faces, cut, cut_faces = va, fa, vb, fb
    kept_name, cut_name = names[::-1] if cut_a else names
    piece = cut_by_offset(
        kept, kept_faces, cut, cut_faces, clearance_mm, min_volume_mm3, seam_min_angle_deg, (kept_name, cut_name)
    )
    if len(piece.faces) > CUT_GROWTH_LIMIT * len(cut_faces) + CUT_GROWTH_SLACK and fall_back:
        # the cut met a surface it had been cut to before (a second pass): near-coincident faces
        # shatter into many (avulsion 466654: 3460 -> 136610 faces, then minutes of touch-up);
        # the projection of the inputs keeps both topologies
        projected = project(pair, deadline=deadline)
        return BooleanPair(projected.va, np.asarray(fa), projected.vb, np.asarray(fb), 0, fallback="project")
    cut, cut_faces = piece.vertices, piece.faces
    if len(cut_faces) == 0:
        raise FragmentConsumed(cut_name)
    va_new, fa_new, vb_new, fb_new = (cut, cut_faces, kept, kept_faces) if cut_a else (kept, kept_faces, cut, cut_faces)
    near_a = np.zeros(len(va_new), dtype=bool)
    near_b = np.zeros(len(vb_new), dtype=bool)
    if touch_up_rounds:
        va_new, vb_new, near_a, near_b = touched_up(
            va_new, fa_new, vb_new, fb_new, clearance_mm, cut_a, touch_up_rounds, deadline
        )
    near = near_a.any() or near_b.any()
    failed = near and not cut_passes(va_new, fa_new, vb_new, fb_new, near_a, near_b, clearance_mm)
    if failed and not last:
        return None
    if failed and fall_back:
        # the offset fell short where the touch-up could not reach (folded kept faces, knife
        # edges): the projection of the inputs keeps both topologies and often settles those;
        # when it does not either, the cut stays (the caller's proof reports the pair)
        if projected is None:
            projected = project(pair, deadline=deadline)
        if projected.converged:
            return BooleanPair(projected.va, np.asarray(fa), projected.vb, np.asarray(fb), 0, fallback="project")
    return BooleanPair(
        va_new, fa_new, vb_new, fb_new, piece.slivers_dropped, piece.seam_repairs, piece.seam_degenerate_faces
    )
