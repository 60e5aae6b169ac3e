"""geometry/removal/clearance_projection.py — overlap removal by projecting vertices to a clearance.

For a pair (A, B), clearance ``c`` and ``share_a`` (the part of the overlap A gives up; B gives
up ``1 − share_a``): every vertex of A nearer than ``c`` to B (signed distance ``sd < c``,
negative inside) moves along B's outward normal at its closest point by
``share_a · (c − sd)``, and likewise every such vertex of B by ``(1 − share_a) · (c − sd)``
along A's normal. Across an overlap of thickness ``t`` the two surfaces then end ``c`` apart
(A retreats ``share_a · (t + c)``, B the rest); with ``share_a = 1`` A lands on B's offset
surface and B keeps its shape.

Then a few constrained umbrella steps relax the *displacement field* of the moved vertices and
their one-ring (every other vertex keeps a zero displacement: the fracture surface's detail
is kept, only the push is evened out so neighbours pushed along diverging normals do not fold
over each other), and the vertices nearer than ``c`` to the other fragment's *current*
surface are projected again, round after round, until none is left or the round cap is hit.
Vertices outside the region (``sd < c``) + one ring are never written: they move by exactly 0.
Once clear, every vertex that moved farther than its side's share of the thickest overlap lens
(twice the deepest vertex) + the clearance is brought back to that cap and the pair settled by a
few pushes, or left as it was where they do not settle (``unpumped``): a too-near vertex is pushed
again each round while the relaxation hands part of its push to its neighbours, and over the rounds
that pumps neighbours far beyond what the overlap asks (fsn_004_SA, 0.17 mm deep, split 0.5: max
deviation 1.80 → 0.64 mm, RMS 0.071 → 0.049 mm; the shallow LHDL femur 1.19 → 0.97 mm). Clipping
inside the rounds instead stopped the helical test cut from converging.
Once clear, former-overlap vertices the relaxation left well beyond the clearance are pulled
part of the way back and the pulls settled by a few pushes (``snugged``: on the femur bench pair the
former-overlap mean gap drops from 0.42 to 0.32 mm).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import UmbrellaOperator, grow
from bonegraph.geometry.mesh.topology import face_cross
from bonegraph.geometry.removal.local_shares import local_shares
from bonegraph.geometry.removal.pair_setup import SHALLOW_OVERLAP_MM, PairRemoval, RemovalPair, pair_setup
from bonegraph.geometry.removal.pushes import Pushes, SampleBounds, clearance_round, free_samples
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline
from bonegraph.geometry.spatial.face_gaps import face_gaps


def face_gap_round(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    setup,
    shares: tuple[np.ndarray, np.ndarray],
    clearance_mm: float,
    target_mm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One exact round on both fragments (in place): every face pair nearer than
    ``clearance_mm`` (``face_gaps``: the edge–edge and corner–face approaches the samples miss)
    asks the corners carrying its closest points to go apart along the line between them, by
    the deficit to ``target_mm`` times each side's share; returns the (n,) bool masks of the
    vertices of A and B carrying such a pair (before this round's pushes). Crossing faces
    (gap 0, no direction) ask all three corners of each face to go back behind its own plane,
    past the other face's corners there by ``target_mm`` (``crossing_pushes``): where a held
    fragment's spike pierces a face whose corners all lie outside it, no sample is too near
    the moving side and the held side's deep samples may not move. Only faces with no corner
    inside the other fragment are pushed so: the others are the overlap itself, which their
    corners' own pushes resolve."""
    gaps = face_gaps(va, fa, vb, fb, clearance_mm)
    push_a, push_b = Pushes(len(va)), Pushes(len(vb))
    rows_a, ids_a, rows_b, ids_b = gaps.vertices(fa, fb)
    deficit = target_mm - gaps.gap
    push_a.add(ids_a, deficit[rows_a], gaps.direction[rows_a])
    push_b.add(ids_b, deficit[rows_b], -gaps.direction[rows_b])
    crossing = gaps.faces[gaps.gap == 0.0]
    deepest = setup.deepest_mm
    sides = ((va, fa, vb, fb, setup.surface_b, push_a), (vb, fb, va, fa, setup.surface_a, push_b))
    for side, (own, own_f, other, other_f, surface, pushes) in enumerate(sides):
        pairs = crossing if side == 0 else crossing[:, ::-1]
        corners = own_f[pairs[:, 0]]
        sd = surface.signed_distance(own[corners.ravel()], other)[0].reshape(-1, 3)
        pierced = pairs[(sd >= 0.0).all(axis=1)]
        crossing_pushes(own, own_f[pierced[:, 0]], other, other_f[pierced[:, 1]], pushes, target_mm, deepest)
    return push_a.apply(va, setup.free_a, shares[0]), push_b.apply(vb, setup.free_b, shares[1])


def crossing_pushes(
    vertices: np.ndarray,
    faces: np.ndarray,
    other: np.ndarray,
    other_faces: np.ndarray,
    pushes: Pushes,
    target_mm: float,
    deepest_mm: float,
) -> None:
    """Ask the corners of each face (``faces`` (k, 3) of ``vertices``, crossing ``other_faces``
    row for row) to go along its inward normal by the depth of the other face's corners behind
    its plane (at most ``deepest_mm``, the pair's deepest overlap: long faces reach far behind)
    + ``target_mm``."""
    if len(faces) == 0:
        return
    normal = face_cross(vertices, faces)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    behind = -np.einsum("kij,kj->ki", other[other_faces] - vertices[faces[:, :1]], normal).min(axis=1)
    depth = np.clip(behind, 0.0, deepest_mm) + target_mm
    pushes.add(faces.ravel(), np.repeat(depth, 3), np.repeat(-normal, 3, axis=0))


def settled_exactly(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    setup,
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    shares: tuple[np.ndarray, np.ndarray],
    clearance_mm: float,
    target_mm: float,
    bounds: SampleBounds,
    relax: tuple[UmbrellaOperator, UmbrellaOperator],
    deadline: Deadline = NO_DEADLINE,
) -> tuple[tuple[np.ndarray, np.ndarray], int]:
    """Settle a pair the samples found clear against the exact face gaps (in place): up to
    ``EXACT_ROUNDS`` face-gap rounds, each followed by up to two sample rounds for what its
    pushes moved; where those leave vertices too near, up to ``EXACT_RELAXED_ROUNDS`` rounds that
    first relax the positions (``relax``, the pair's umbrella operators) within ``RELAX_RINGS`` edge
    rings of the too-near vertices, the reach doubling whenever the count stalls, then push by the
    samples and the face gaps. Pushes alone can spiral where long sliver faces carry them: on the
    helical test cut (26-30 mm edges on its step wall) 2 + 2 too-near vertices became 21 + 51
    over the six rounds, and the relaxed rounds clear them in three. Returns the (n,) bool masks
    of vertices still too near by either test (the last tests move nothing) and the rounds run."""
    for done in range(1, EXACT_ROUNDS + 1):
        near = face_gap_round(va, fa, vb, fb, setup, shares, clearance_mm, target_mm)
        if not (near[0].any() or near[1].any()):
            return near, done
        for _ in range(2):
            near = clearance_round(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds)
            if not (near[0].any() or near[1].any()):
                break
    near = _exact_test(va, fa, vb, fb, setup, samples, clearance_mm, target_mm, bounds)
    counts, rings = [], RELAX_RINGS
    adjacency = (setup.adj_a, setup.adj_b)
    while (near[0].any() or near[1].any()) and len(counts) < EXACT_RELAXED_ROUNDS:
        deadline.check("the clearance projection")
        for operator, adj, vertices, too_near in zip(relax, adjacency, (va, vb), near, strict=True):
            if too_near.any():
                operator.step(vertices, 3, 0.5, only=grow(too_near, adj, rings))
        sampled = clearance_round(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds)
        exact = face_gap_round(va, fa, vb, fb, setup, shares, clearance_mm, target_mm)
        near = (sampled[0] | exact[0], sampled[1] | exact[1])
        counts.append(int(np.count_nonzero(near[0]) + np.count_nonzero(near[1])))
        if stalled(counts):
            rings *= 2
    if counts:
        near = _exact_test(va, fa, vb, fb, setup, samples, clearance_mm, target_mm, bounds)
    return near, EXACT_ROUNDS + len(counts)


def _exact_test(va, fa, vb, fb, setup, samples, clearance_mm, target_mm, bounds) -> tuple[np.ndarray, np.ndarray]:
    """(n,) bool masks of the vertices of A and B too near by the face gaps or the samples (moves nothing)."""
    still = face_gap_round(va, fa, vb, fb, setup, (0.0, 0.0), clearance_mm, target_mm)
    sampled = clearance_round(va, fa, vb, fb, setup, samples, (0.0, 0.0), clearance_mm, target_mm, bounds)
    return still[0] | sampled[0], still[1] | sampled[1]


EXACT_ROUNDS = 6  # face-gap rounds that settle the approaches between samples
EXACT_RELAXED_ROUNDS = 24  # relaxed rounds after them, where the pushes alone did not settle
PUSH_ROUNDS = 4  # rounds of pushes alone after the relaxed ones, when those left the pair too near


def relax_displacement(operator: UmbrellaOperator, vertices: np.ndarray, start: np.ndarray, iterations: int) -> None:
    """Umbrella steps on the displacement field ``vertices − start`` (n, 3) mm of the free
    vertices (the others keep a zero displacement), in place: folds from neighbours pushed
    along diverging normals are evened out while the input's surface detail rides along."""
    displacement = vertices - start
    operator.step(displacement, iterations, 0.5)
    vertices[operator.free] = start[operator.free] + displacement[operator.free]


def capped(vertices: np.ndarray, start: np.ndarray, cap_mm: np.ndarray) -> None:
    """Scale back, in place, every displacement from ``start`` longer than its vertex's ``cap_mm`` (n,)."""
    length = np.linalg.norm(vertices - start, axis=1)
    over = length > cap_mm
    vertices[over] = start[over] + (vertices[over] - start[over]) * (cap_mm[over] / length[over])[:, None]


def settled_or_undone(
    va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds, before, rounds: int
) -> int:
    """Settle the small moves just made to a clear pair with up to ``rounds`` push rounds (in
    place), or put the vertices back to ``before`` (va, vb) where they do not settle; the rounds run."""
    for done in range(1, rounds + 1):
        near = clearance_round(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds)
        if not (near[0].any() or near[1].any()):
            return done
    near = clearance_round(va, fa, vb, fb, setup, samples, (0.0, 0.0), clearance_mm, target_mm, bounds)
    if near[0].any() or near[1].any():
        va[:], vb[:] = before
    return rounds


def unpumped(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds, starts, caps, rounds) -> int:
    """Bring every vertex of a clear pair that moved farther than its side's cap back to the cap
    (``capped``; the former overlap's too: leaving them to ``snugged`` kept the shallow femur's
    worst at 1.17 mm), then settle with up to ``rounds`` push rounds, in place; undone when
    they do not settle. Returns the rounds run."""
    before = va.copy(), vb.copy()
    for vertices, start, cap in zip((va, vb), starts, caps, strict=True):
        capped(vertices, start, cap)
    return settled_or_undone(
        va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds, before, rounds
    )


def stalled(counts: list[int], rounds: int = 2, drop: float = 0.1) -> bool:
    """True when the too-near vertex count has not dropped by ``drop`` (share) over ``rounds``."""
    return len(counts) > rounds and counts[-1] > (1.0 - drop) * counts[-1 - rounds]


def snugged(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    setup,
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    shares: tuple[np.ndarray, np.ndarray],
    clearance_mm: float,
    target_mm: float,
    bounds: SampleBounds,
) -> int:
    """Pull the vertices that were inside the other fragment and ended farther than
    ``target_mm + SNUG_SLACK_MM`` from it back towards it by ``SNUG_SHARE`` × their side's
    share of the excess (A first, then B against the pulled A), then settle the pulls with up
    to ``SNUG_ROUNDS`` push rounds (no relaxation: the deficits are small), in place on a
    clear pair. Pulls that do not settle are undone. Returns the rounds run.

    The displacement relaxation evens the pushes out, so most of the region ends farther than
    the clearance (the femur bench pair's former-overlap vertices moved ~1.7 × their share of
    depth + clearance); this takes a good part of that back, never below the clearance."""
    before = va.copy(), vb.copy()
    sides = ((va, setup.sd_a, setup.surface_b, vb), (vb, setup.sd_b, setup.surface_a, va))
    for (vertices, input_sd, other, other_now), share in zip(sides, shares, strict=True):
        ids = np.flatnonzero((input_sd < 0.0) & (share > 0))  # the former overlap only, not the near rim
        if len(ids) == 0:
            continue
        sd, outward, _ = other.signed_distance(vertices[ids], other_now)
        excess = sd - target_mm
        pull = np.flatnonzero(np.isfinite(excess) & (excess > SNUG_SLACK_MM))
        vertices[ids[pull]] -= (SNUG_SHARE * share[ids[pull]] * excess[pull])[:, None] * outward[pull]
    return settled_or_undone(
        va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds, before, SNUG_ROUNDS
    )


SNUG_SLACK_MM = 0.1  # vertices this much farther than the target from the other are pulled back
SNUG_SHARE = 0.6  # by this share of their excess (times their side's share of the overlap)
SNUG_ROUNDS = 4  # push rounds that settle the pulls
UNPUMP_ROUNDS = 4  # push rounds that settle the capped moves
UNPUMP_ROUNDS_SHALLOW = 8  # where the overlap is shallower than SHALLOW_OVERLAP_MM (FracSegNet 004 SA's local
# split needs 5-8; given to deeper pairs too, avulsion 469456's fragment then lost 48 % instead of 22 %)
RELAX_RINGS = 3  # first reach (edge rings) of the position relaxation around the too-near vertices
DETAIL_DROP = 0.25  # the displacement relaxation goes on while each 2 rounds remove this share of the too-near


def pair_shares(setup, share_a: float, min_wall_mm: float, target_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """((pa,), (pb,)) the share of its deficit each part vertex gives up: ``share_a`` and its rest
    everywhere, or per vertex off the thin walls (``local_shares``) for a split strictly between 0
    and 1 and ``min_wall_mm`` > 0 (a split of 0 or 1 names the fragment that keeps its shape)."""
    if min_wall_mm > 0 and 0.0 < share_a < 1.0:
        return local_shares(setup, share_a, min_wall_mm, target_mm)
    return np.full(len(setup.sd_a), share_a), np.full(len(setup.sd_b), 1.0 - share_a)


def project_pair(
    pair: RemovalPair,
    rounds: int = 12,
    relax_iterations: int = 3,
    tolerance_mm: float = 0.005,
    snug: bool = True,
    deadline: Deadline = NO_DEADLINE,
    unpump_shallower_mm: float = 0.0,
) -> PairRemoval:
    """Clearance projection of the ``pair``'s fragments A (``va`` (na, 3) mm, ``fa`` (ma, 3)) and B.

    Aims at ``clearance_mm + tolerance_mm`` so float32 queries still meet ``clearance_mm``.
    Up to ``rounds`` rounds relax the displacement field (detail-preserving) before each
    re-projection, fewer when the too-near count drops by less than ``DETAIL_DROP`` over two
    rounds (``stalled``: the displacement relaxation and the pushes then mostly undo each
    other); if vertices are still too near, up to ``rounds`` more relax the positions
    themselves (umbrella smoothing, which also untangles folds that a displacement relaxation
    cannot), trading some surface detail for the
    guarantee: only the free vertices within ``RELAX_RINGS`` edge rings of the too-near ones,
    the reach doubling whenever the count stalls, so the rest of the region keeps its detail.
    When one fragment keeps its shape (``share_a`` 0 or 1) every round also pushes along the
    exact face gaps (``face_gap_round``): the moving fragment must wrap the held one's edges and
    corners, which its samples see only as near misses that stall (the tibial fragments' hosts
    stopped 0.04-0.11 mm short). If the relaxed rounds end too near, up to ``PUSH_ROUNDS``
    rounds push alone: each relaxation had pulled back part of the pushes before it (the femur
    benchmark pair with the whole overlap on one side ended 0.17 mm apart, with 12 of its
    vertices too near after the last push). Unless ``snug`` is False (a surface the Boolean is to
    offset: both leave it rougher), a clear pair is then made to fit more snugly (``snugged``)
    and has its pumped vertices brought back (``unpumped``; with ``snug`` False only where the
    pair's deepest overlap is shallower than ``unpump_shallower_mm``, the result then keeping the
    pair as its rounds left it in ``rounds_left``); last it is settled against the exact face gaps
    (``settled_exactly``).
    Every round checks ``deadline`` (``TimeLimitExceeded``).
    """
    va, fa, vb, fb, clearance_mm, share_a, min_wall_mm = pair
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance_mm)
    va, vb = setup.part_a.vertices.copy(), setup.part_b.vertices.copy()
    fa, fb = setup.part_a.faces, setup.part_b.faces
    target = clearance_mm + tolerance_mm
    shares = pair_shares(setup, share_a, min_wall_mm, target)
    adjacency = (setup.adj_a, setup.adj_b)
    movable = (setup.free_a & (shares[0] > 0), setup.free_b & (shares[1] > 0))
    relax = [UmbrellaOperator(adj, free) for adj, free in zip(adjacency, movable, strict=True)]
    no_edges = np.zeros((0, 2), dtype=np.int64)
    region = (np.flatnonzero(setup.region_a), no_edges, np.flatnonzero(setup.region_b), no_edges)
    full, bounds = free_samples(setup)
    # a fragment keeping its shape (here or all over): the other must wrap its edges exactly
    held = min(float(share.min(initial=1.0)) for share in shares) == 0.0
    starts = (va.copy(), vb.copy())
    deepest = setup.deepest_mm
    caps = tuple(share * 2.0 * deepest + target for share in shares)  # a side's share of the thickest lens + c
    # first projection: the region vertices of both against the input surfaces at once
    near = clearance_round(va, fa, vb, fb, setup, region, shares, target, target)
    done, detail_rounds, rings = 0, rounds, RELAX_RINGS
    counts: list[int] = []
    while done < detail_rounds + rounds and (near[0].any() or near[1].any()):
        deadline.check("the clearance projection")
        for operator, adj, vertices, start, share, too_near in zip(
            relax, adjacency, (va, vb), starts, shares, near, strict=True
        ):
            if share.any() and done < detail_rounds:
                relax_displacement(operator, vertices, start, relax_iterations)
            elif share.any() and too_near.any():
                operator.step(vertices, relax_iterations, 0.5, only=grow(too_near, adj, rings))
        near = clearance_round(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds)
        if held:
            exact = face_gap_round(va, fa, vb, fb, setup, shares, clearance_mm, target)
            near = (near[0] | exact[0], near[1] | exact[1])
        done += 1
        counts.append(int(np.count_nonzero(near[0]) + np.count_nonzero(near[1])))
        if done < detail_rounds and stalled(counts, drop=DETAIL_DROP):
            detail_rounds = done
        elif done > detail_rounds + 2 and stalled(counts):
            rings *= 2
    for _ in range(PUSH_ROUNDS):  # each relaxation pulled back part of the pushes before it: push alone
        if not (near[0].any() or near[1].any()):
            break
        deadline.check("the clearance projection")
        near = clearance_round(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds)
        if held:
            exact = face_gap_round(va, fa, vb, fb, setup, shares, clearance_mm, target)
            near = (near[0] | exact[0], near[1] | exact[1])
        done += 1
    if near[0].any() or near[1].any():  # the last pushes moved vertices: test again, move nothing
        near = clearance_round(va, fa, vb, fb, setup, full, (0.0, 0.0), clearance_mm, target, bounds)
    if near[0].any() or near[1].any():
        return setup.removal(va, vb, near[0], near[1], done)

    def settled(va: np.ndarray, vb: np.ndarray, done: int) -> PairRemoval:
        near, rounds = settled_exactly(
            va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds, tuple(relax), deadline
        )
        return setup.removal(va, vb, near[0], near[1], done + rounds)

    if snug:
        done += snugged(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds)
    if not (snug or deepest < unpump_shallower_mm):
        return settled(va, vb, done)
    rounds_left = None if snug else functools.partial(settled, va.copy(), vb.copy(), done)
    settle = UNPUMP_ROUNDS_SHALLOW if deepest < SHALLOW_OVERLAP_MM else UNPUMP_ROUNDS
    done += unpumped(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds, starts, caps, settle)
    return dataclasses.replace(settled(va, vb, done), rounds_left=rounds_left)
