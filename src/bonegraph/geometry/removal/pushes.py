"""geometry/removal/pushes.py — one round of clearance pushes on a set-up pair.

The samples of a ``PairSetup`` (its free vertices and the midpoints of edges with a free end)
are tested against the other fragment's current surface; every one nearer than the clearance
requests a push along that surface's outward normal to the target distance (``request_pushes``),
and each fragment moves its share of the largest request per vertex (``Pushes``).
``SampleBounds`` keeps lower bounds on each sample's distance between rounds, so only samples
that may have come too near are queried. Used by the clearance projection's rounds and by the
Boolean's touch-up of its cut.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

from bonegraph.geometry.mesh.topology import directed_edges, unique_edges
from bonegraph.geometry.removal.pair_parts import MovingSurface
from bonegraph.geometry.spatial.broadphase import vertex_bounds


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

    def apply(self, vertices: np.ndarray, movable: np.ndarray, share: float | np.ndarray) -> np.ndarray:
        """Move the ``movable`` (n,) bool requested vertices by ``share ×`` their deficit (in place;
        ``share`` one for all or (n,) per vertex, ``local_shares``); return (n,) bool of every
        vertex with a request."""
        requested = self.deficit > 0
        share = np.broadcast_to(np.asarray(share, dtype=np.float64), requested.shape)
        hit = np.flatnonzero(requested & movable & (share > 0))
        if len(hit):
            d = self.direction[hit]
            unit = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
            vertices[hit] += (share[hit] * self.deficit[hit])[:, None] * unit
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
