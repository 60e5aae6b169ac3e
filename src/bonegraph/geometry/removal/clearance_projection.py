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
Once clear, former-overlap vertices the relaxation left well beyond the clearance are pulled
part of the way back and the pulls settled by a few pushes (``snugged``: on the femur bench pair the
former-overlap mean gap drops from 0.42 to 0.32 mm).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

from bonegraph.geometry.mesh.topology import directed_edges, face_cross, unique_edges
from bonegraph.geometry.removal.laplacian_flatten import PairRemoval, UmbrellaOperator, grow, pair_setup
from bonegraph.geometry.removal.pair_parts import MovingSurface
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline
from bonegraph.geometry.spatial.broadphase import vertex_bounds
from bonegraph.geometry.spatial.face_gaps import face_gaps


def free_edges(faces: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(e, 2) int64 unique edges of ``faces`` (m, 3) with at least one ``free`` (n,) endpoint."""
    edges = directed_edges(faces)
    return unique_edges(edges[free[edges].any(axis=1)], len(free))


class Pushes:
    """Per-vertex push requests of one fragment: largest deficit (n,) mm and summed direction."""

    def __init__(self, n: int) -> None:
        self.deficit = np.zeros(n)
        self.direction = np.zeros((n, 3))

    def add(self, vertices: np.ndarray, deficit: np.ndarray, direction: np.ndarray) -> None:
        """Request ``deficit`` (k,) mm along ``direction`` (k, 3) for ``vertices`` (k,) ids."""
        np.maximum.at(self.deficit, vertices, deficit)
        np.add.at(self.direction, vertices, direction)

    def apply(self, vertices: np.ndarray, movable: np.ndarray, share: float) -> np.ndarray:
        """Move the ``movable`` (n,) bool requested vertices by ``share ×`` their deficit (in place);
        return (n,) bool of every vertex with a request."""
        requested = self.deficit > 0
        hit = np.flatnonzero(requested & movable)
        if share > 0 and len(hit):
            d = self.direction[hit]
            unit = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
            vertices[hit] += (share * self.deficit[hit])[:, None] * unit
        return requested


def nearby_maximum(points: np.ndarray, values: np.ndarray, queries: np.ndarray, reach_mm: float) -> np.ndarray:
    """(k,) an upper bound on the largest of ``values`` (n,) >= 0 over the ``points`` (n, 3) mm
    within ``reach_mm`` of each of ``queries`` (k, 3) mm: the 27-cell neighbourhood maximum on a
    grid of cells that size (0 where no point with a value is)."""
    moved = values > 0
    if not moved.any() or len(queries) == 0:
        return np.zeros(len(queries))
    points, values = points[moved], values[moved]
    (lo_p, hi_p), (lo_q, hi_q) = vertex_bounds(points), vertex_bounds(queries)
    lo, hi = np.minimum(lo_p, lo_q), np.maximum(hi_p, hi_q)
    cell = reach_mm
    while np.prod(np.floor((hi - lo) / cell) + 1) > 1 << 22:  # coarser cells keep the grid small
        cell *= 2.0
    grid = np.zeros(tuple(np.floor((hi - lo) / cell).astype(np.int64) + 1))
    index = np.floor((points - lo) / cell).astype(np.int64)
    np.maximum.at(grid, (index[:, 0], index[:, 1], index[:, 2]), values)
    grid = maximum_filter(grid, size=3, mode="constant")
    cells = np.floor((queries - lo) / cell).astype(np.int64)
    return grid[cells[:, 0], cells[:, 1], cells[:, 2]]


class SampleBounds:
    """Lower bounds (mm) on each sample's signed distance to the other fragment, kept between
    rounds so that only samples that may have come nearer than the clearance are queried, each
    no farther than it can be from the other's surface.

    ``samples`` = ``(ids_a, edges_a, ids_b, edges_b)`` (vertex ids and (e, 2) edges whose
    midpoints are samples); ``edge_mm`` the longest edge of both; ``sd_a`` / ``sd_b`` (n,) mm
    each vertex's signed distance to the other at ``va`` / ``vb`` when known (``inf``: farther
    than anything that matters), else the bounds start at ``-inf``.

    Signed distance is 1-Lipschitz in the point, and moving a face by at most ``m`` changes a
    point's distance to it by at most ``m``. So after each query the bound is the distance
    found, and every round lowers it by the sample's own movement plus the largest movement of
    the other's vertices near it: a face with a vertex farther than ``D`` from the sample is
    farther than ``D − edge``, so with ``D`` = ``LOCAL_MARGIN_MM`` + clearance + edge + the
    other's largest movement such faces stay that margin beyond the clearance, and only the
    other's vertices within ``D + edge`` count (a bound is never kept above the margin).
    """

    LOCAL_MARGIN_MM = 0.5

    def __init__(self, samples, va, vb, edge_mm: float, sd_a=None, sd_b=None):
        self.samples = ((samples[0], samples[1]), (samples[2], samples[3]))
        self.edge = edge_mm
        self.previous = [va.copy(), vb.copy()]
        self.lower = []
        for (ids, edges), vertices, sd in zip(self.samples, (va, vb), (sd_a, sd_b), strict=True):
            if sd is None:
                self.lower.append(np.full(len(ids) + len(edges), -np.inf))
                continue
            half = 0.5 * np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
            self.lower.append(np.concatenate([sd[ids], np.minimum(sd[edges[:, 0]], sd[edges[:, 1]]) - half]))

    def positions(self, side: int, vertices: np.ndarray) -> np.ndarray:
        """(s, 3) mm the samples of ``side`` on ``vertices`` (vertices first, then midpoints)."""
        ids, edges = self.samples[side]
        return np.vstack([vertices[ids], 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])])

    def rows_to_query(self, va: np.ndarray, vb: np.ndarray, clearance_mm: float) -> list[np.ndarray]:
        """Lower the bounds by the movement since the last call; per side the sample rows whose
        bound is below ``clearance_mm`` (the others are certainly at least that far outside)."""
        moves = [np.linalg.norm(now - before, axis=1) for now, before in zip((va, vb), self.previous, strict=True)]
        rows = []
        for side, (ids, edges) in enumerate(self.samples):
            own, other = moves[side], moves[1 - side]
            sample_move = np.concatenate([own[ids], np.maximum(own[edges[:, 0]], own[edges[:, 1]])])
            kept = clearance_mm + self.LOCAL_MARGIN_MM
            reach = kept + 2.0 * self.edge + (other.max() if len(other) else 0.0)
            nearby = nearby_maximum(self.previous[1 - side], other, self.positions(side, self.previous[side]), reach)
            self.lower[side] = np.minimum(self.lower[side] - nearby, kept) - sample_move
            rows.append(np.flatnonzero(self.lower[side] < clearance_mm))
        self.previous = [va.copy(), vb.copy()]
        return rows

    def radius(self, side: int, rows: np.ndarray, clearance_mm: float) -> np.ndarray:
        """(r,) mm how far the nearest face of the other can be for the ``rows`` to matter: the
        clearance, or farther for a sample that may lie deeper inside (its bound is below
        ``-clearance_mm``); a sample with nothing within that is at least that far outside."""
        return np.maximum(clearance_mm, -self.lower[side][rows]) + 1e-6

    def found(self, side: int, rows: np.ndarray, sd: np.ndarray, radius: np.ndarray) -> None:
        """Record the queried ``sd`` (r,) mm of the ``rows`` (``inf``: beyond ``radius``)."""
        self.lower[side][rows] = np.where(np.isinf(sd), radius, sd)


def free_samples(setup) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], SampleBounds]:
    """The samples of a ``PairSetup``'s parts, ``(ids_a, edges_a, ids_b, edges_b)`` (the free
    vertices and the edges with a free end), and their ``SampleBounds`` at the input positions."""
    a, b = setup.part_a, setup.part_b
    samples = (
        np.flatnonzero(setup.free_a),
        free_edges(a.faces, setup.free_a),
        np.flatnonzero(setup.free_b),
        free_edges(b.faces, setup.free_b),
    )
    edge = max(a.edge_mm, b.edge_mm)
    return samples, SampleBounds(samples, a.vertices, b.vertices, edge, setup.sd_a, setup.sd_b)


def request_pushes(
    vertices: np.ndarray,
    ids: np.ndarray,
    edges: np.ndarray,
    other: MovingSurface,
    other_now: np.ndarray,
    other_faces: np.ndarray,
    own: Pushes,
    theirs: Pushes,
    clearance_mm: float,
    target_mm: float,
    rows: np.ndarray | None = None,
    radius: np.ndarray | float = np.inf,
    origins: np.ndarray | None = None,
) -> np.ndarray:
    """Test the ``ids`` vertices and ``edges`` (e, 2) midpoints of one fragment against the other
    (only the sample ``rows``, vertices first then edges, when given, each searched within its
    ``radius`` mm); returns their (r,) mm signed distances (``inf`` beyond the radius).
    ``origins`` (n, 3) mm, when given, are the input positions of ``vertices``, the other's near
    points being the input free vertices (see ``MovingSurface.signed_distance``).

    Every sample nearer than ``clearance_mm`` asks its own vertices (the vertex, or both edge
    ends) to go out along the other's outward normal by the deficit to ``target_mm``; a sample
    outside the other but too near also asks the corners of the other's nearest face to go the
    opposite way (so a side that may not move still gets its near misses fixed by the other);
    the shares are applied later. Edge midpoints catch the edge-edge approaches a vertex-only test misses.
    """
    if rows is None:
        rows = np.arange(len(ids) + len(edges))
    if len(ids) == 0 or len(rows) == 0:
        return np.zeros(len(rows))
    is_vertex = rows < len(ids)
    edge_rows = rows[~is_vertex] - len(ids)
    samples = np.empty((len(rows), 3))
    samples[is_vertex] = vertices[ids[rows[is_vertex]]]
    samples[~is_vertex] = 0.5 * (vertices[edges[edge_rows, 0]] + vertices[edges[edge_rows, 1]])
    spread = None
    if origins is not None:  # a sample is within its vertices' movement (+ half its edge) of an input free vertex
        moved = np.linalg.norm(vertices - origins, axis=1)
        ends = edges[edge_rows]
        spread = np.empty(len(rows))
        spread[is_vertex] = moved[ids[rows[is_vertex]]]
        spread[~is_vertex] = np.maximum(moved[ends[:, 0]], moved[ends[:, 1]]) + 0.5 * np.linalg.norm(
            origins[ends[:, 0]] - origins[ends[:, 1]], axis=1
        )
    sd, outward, face = other.signed_distance(samples, other_now, radius, spread)
    bad = np.flatnonzero(sd < clearance_mm)
    if len(bad) == 0:
        return sd
    deficit, direction = target_mm - sd[bad], outward[bad]
    bad_rows = rows[bad]
    is_vertex = bad_rows < len(ids)
    bad_edges = bad_rows[~is_vertex] - len(ids)
    own.add(ids[bad_rows[is_vertex]], deficit[is_vertex], direction[is_vertex])
    for end in (0, 1):
        own.add(edges[bad_edges, end], deficit[~is_vertex], direction[~is_vertex])
    # only near misses, never deep samples (their own side projects them), on the other's part
    outside = bad[(sd[bad] >= 0.0) & (face[bad] >= 0)]
    corners = other_faces[face[outside]]
    for k in range(3):
        theirs.add(corners[:, k], target_mm - sd[outside], -outward[outside])
    return sd


def clearance_round(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    setup,
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    shares: tuple[float, float],
    clearance_mm: float,
    target_mm: float,
    bounds: SampleBounds | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One test-and-push round on both fragments (in place); returns the (n,) bool masks of
    vertices of A and B that had a too-near sample (before this round's pushes). With
    ``bounds`` (built on these ``samples``) only the samples that may be too near are queried."""
    push_a, push_b = Pushes(len(va)), Pushes(len(vb))
    before = (va.copy(), vb.copy())
    rows = bounds.rows_to_query(va, vb, clearance_mm) if bounds is not None else [None, None]
    sides = (
        (samples[0], samples[1], setup.surface_b, fb, push_a, push_b),
        (samples[2], samples[3], setup.surface_a, fa, push_b, push_a),
    )
    origins = (setup.part_a.vertices, setup.part_b.vertices)
    for side, (ids, edges, other, other_faces, own, theirs) in enumerate(sides):
        radius = bounds.radius(side, rows[side], clearance_mm) if bounds is not None else np.inf
        sd = request_pushes(
            before[side],
            ids,
            edges,
            other,
            before[1 - side],
            other_faces,
            own,
            theirs,
            clearance_mm,
            target_mm,
            rows[side],
            radius,
            origins[side],
        )
        if bounds is not None:
            bounds.found(side, rows[side], sd, radius)
    near_a = push_a.apply(va, setup.free_a, shares[0])
    near_b = push_b.apply(vb, setup.free_b, shares[1])
    return near_a, near_b


def face_gap_round(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    setup,
    shares: tuple[float, float],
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
    deepest = max(0.0, -float(min(setup.sd_a.min(initial=0.0), setup.sd_b.min(initial=0.0))))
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
    shares: tuple[float, float],
    clearance_mm: float,
    target_mm: float,
    bounds: SampleBounds,
) -> tuple[tuple[np.ndarray, np.ndarray], int]:
    """Settle a pair the samples found clear against the exact face gaps (in place): up to
    ``EXACT_ROUNDS`` face-gap rounds, each followed by up to two sample rounds for what its
    pushes moved. Returns the (n,) bool masks of vertices still too near by either test (the
    last tests move nothing) and the rounds run."""
    for done in range(1, EXACT_ROUNDS + 1):
        near = face_gap_round(va, fa, vb, fb, setup, shares, clearance_mm, target_mm)
        if not (near[0].any() or near[1].any()):
            return near, done
        for _ in range(2):
            near = clearance_round(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds)
            if not (near[0].any() or near[1].any()):
                break
    still = face_gap_round(va, fa, vb, fb, setup, (0.0, 0.0), clearance_mm, target_mm)
    sampled = clearance_round(va, fa, vb, fb, setup, samples, (0.0, 0.0), clearance_mm, target_mm, bounds)
    return (still[0] | sampled[0], still[1] | sampled[1]), EXACT_ROUNDS


EXACT_ROUNDS = 6  # face-gap rounds that settle the approaches between samples
PUSH_ROUNDS = 4  # rounds of pushes alone after the relaxed ones, when those left the pair too near


def relax_displacement(operator: UmbrellaOperator, vertices: np.ndarray, start: np.ndarray, iterations: int) -> None:
    """Umbrella steps on the displacement field ``vertices − start`` (n, 3) mm of the free
    vertices (the others keep a zero displacement), in place: folds from neighbours pushed
    along diverging normals are evened out while the input's surface detail rides along."""
    displacement = vertices - start
    operator.step(displacement, iterations, 0.5)
    vertices[operator.free] = start[operator.free] + displacement[operator.free]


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
    shares: tuple[float, float],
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
        ids = np.flatnonzero(input_sd < 0.0)  # the former overlap only, not the near rim
        if share == 0 or len(ids) == 0:
            continue
        sd, outward, _ = other.signed_distance(vertices[ids], other_now)
        excess = sd - target_mm
        pull = np.flatnonzero(np.isfinite(excess) & (excess > SNUG_SLACK_MM))
        vertices[ids[pull]] -= (SNUG_SHARE * share * excess[pull])[:, None] * outward[pull]
    for done in range(1, SNUG_ROUNDS + 1):
        near = clearance_round(va, fa, vb, fb, setup, samples, shares, clearance_mm, target_mm, bounds)
        if not (near[0].any() or near[1].any()):
            return done
    near = clearance_round(va, fa, vb, fb, setup, samples, (0.0, 0.0), clearance_mm, target_mm, bounds)
    if near[0].any() or near[1].any():
        va[:], vb[:] = before
    return SNUG_ROUNDS


SNUG_SLACK_MM = 0.1  # vertices this much farther than the target from the other are pulled back
SNUG_SHARE = 0.6  # by this share of their excess (times their side's share of the overlap)
SNUG_ROUNDS = 4  # push rounds that settle the pulls
RELAX_RINGS = 3  # first reach (edge rings) of the position relaxation around the too-near vertices
DETAIL_DROP = 0.25  # the displacement relaxation goes on while each 2 rounds remove this share of the too-near


def project_pair(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float = 0.2,
    share_a: float = 0.5,
    rounds: int = 12,
    relax_iterations: int = 3,
    tolerance_mm: float = 0.005,
    snug: bool = True,
    deadline: Deadline = NO_DEADLINE,
) -> PairRemoval:
    """Clearance projection of fragments A (``va`` (na, 3) mm, ``fa`` (ma, 3)) and B.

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
    vertices too near after the last push). A clear pair is then made to fit more snugly (``snugged``)
    unless ``snug`` is False, and settled against the exact face gaps (``settled_exactly``).
    Every round checks ``deadline`` (``TimeLimitExceeded``).
    """
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance_mm)
    va, vb = setup.part_a.vertices.copy(), setup.part_b.vertices.copy()
    fa, fb = setup.part_a.faces, setup.part_b.faces
    target = clearance_mm + tolerance_mm
    shares = (share_a, 1.0 - share_a)
    adjacency = (setup.adj_a, setup.adj_b)
    relax = [UmbrellaOperator(adj, free) for adj, free in zip(adjacency, (setup.free_a, setup.free_b), strict=True)]
    no_edges = np.zeros((0, 2), dtype=np.int64)
    region = (np.flatnonzero(setup.region_a), no_edges, np.flatnonzero(setup.region_b), no_edges)
    full, bounds = free_samples(setup)
    held = min(shares) == 0.0  # one fragment keeps its shape: the other must wrap its edges exactly
    starts = (va.copy(), vb.copy())
    # first projection: the region vertices of both against the input surfaces at once
    near = clearance_round(va, fa, vb, fb, setup, region, shares, target, target)
    done, detail_rounds, rings = 0, rounds, RELAX_RINGS
    counts: list[int] = []
    while done < detail_rounds + rounds and (near[0].any() or near[1].any()):
        deadline.check("the clearance projection")
        for operator, adj, vertices, start, share, too_near in zip(
            relax, adjacency, (va, vb), starts, shares, near, strict=True
        ):
            if share > 0 and done < detail_rounds:
                relax_displacement(operator, vertices, start, relax_iterations)
            elif share > 0 and too_near.any():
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
    if not (near[0].any() or near[1].any()):
        if snug:
            done += snugged(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds)
        near, rounds = settled_exactly(va, fa, vb, fb, setup, full, shares, clearance_mm, target, bounds)
        done += rounds
    return setup.removal(va, vb, near[0], near[1], done)
