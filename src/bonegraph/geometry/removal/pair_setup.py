"""geometry/removal/pair_setup.py — what every overlap-removal method shares about a pair.

Before moving anything, each method (``laplacian_flatten``, ``clearance_projection``,
``boolean_ops``) sets the pair up here: the window around the overlap and the fragments' parts in
it (``pair_parts``), each part vertex's signed distance to the other fragment, the regions that
must move (nearer than the clearance, with the ends of too-near edge midpoints, ``too_near``, and
the corners of too-near face pairs, ``face_gaps``), the free sets (region + one ring) and the
moving surfaces; ``PairRemoval`` is what every method returns. The proof that a result keeps the
clearance is ``overlap_check``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from bonegraph.geometry.mesh.neighbourhood import faces_touching, grow, vertex_adjacency
from bonegraph.geometry.mesh.topology import directed_edges
from bonegraph.geometry.removal.overlap_check import longest_edge
from bonegraph.geometry.removal.pair_parts import MovingSurface, Part, PartDistance, signed_distances, window
from bonegraph.geometry.spatial.face_gaps import face_gaps


class RemovalPair(NamedTuple):
    """What every removal method is given: fragments A (``va`` (na, 3) mm, ``fa`` (ma, 3) int) and
    B (``vb``, ``fb``), the ``clearance_mm`` to leave between them and ``share_a``, the part of
    the overlap A gives up (B gives up the rest: 0 keeps A as it is, 1 keeps B); ``min_wall_mm``
    > 0 moves a split between 0 and 1 off the walls it would shave thinner than that, vertex by
    vertex (``local_shares``; the clearance projection and the Boolean's projected share)."""

    va: np.ndarray
    fa: np.ndarray
    vb: np.ndarray
    fb: np.ndarray
    clearance_mm: float = 0.2
    share_a: float = 0.5
    min_wall_mm: float = 0.0


SHALLOW_OVERLAP_MM = 1.0  # overlaps shallower than this (mm) are fitted closer: the deviation goal's scope


@dataclass(frozen=True)
class PairRemoval:
    """Outcome of one removal method on one fragment pair.

    ``va``/``vb`` (n, 3) mm new vertex positions (faces unchanged); ``region_a``/``_b`` (n,) bool
    vertices that had to change (inside or nearer than the clearance); ``free_a``/``_b`` (n,)
    bool vertices allowed to move (region + one ring); ``remaining_a``/``_b`` (n,) bool free
    vertices still nearer than the clearance when the method stopped; ``iterations`` done;
    ``converged`` True only when nothing remains; ``deepest_mm`` the pair's deepest overlap before;
    ``rounds_left``, where a projection brought its pumped vertices back: the same projection as its
    rounds left it, settled when called (``clearance_projection.project_pair``).
    """

    va: np.ndarray
    vb: np.ndarray
    region_a: np.ndarray
    region_b: np.ndarray
    free_a: np.ndarray
    free_b: np.ndarray
    remaining_a: np.ndarray
    remaining_b: np.ndarray
    iterations: int
    converged: bool
    deepest_mm: float = 0.0
    rounds_left: Callable[[], PairRemoval] | None = None


@dataclass
class PairSetup:
    """What every removal method needs about a pair before moving anything, on the two
    fragments' parts (``part_a`` / ``part_b``: local numbering, see ``pair_parts``).

    ``sd_a`` (pa,) / ``sd_b`` (pb,) mm signed distance of each part vertex to the other input
    fragment (exact up to the clearance + half the longest edge, ``inf`` beyond); ``region_*``
    (p,) bool ``sd < clearance`` (and ``too_near`` edge ends); ``free_*`` region + one ring;
    ``adj_*`` vertex adjacency of the parts; ``surface_a``/``_b`` the ``MovingSurface`` of each
    fragment (its free vertices may move).
    """

    part_a: Part
    part_b: Part
    sd_a: np.ndarray
    sd_b: np.ndarray
    region_a: np.ndarray
    region_b: np.ndarray
    free_a: np.ndarray
    free_b: np.ndarray
    adj_a: sp.csr_matrix
    adj_b: sp.csr_matrix
    surface_a: MovingSurface
    surface_b: MovingSurface

    @property
    def deepest_mm(self) -> float:
        """The deepest vertex of either part inside the other input fragment (mm, 0 when none is)."""
        return max(0.0, -float(min(self.sd_a.min(initial=0.0), self.sd_b.min(initial=0.0))))

    def removal(
        self,
        va: np.ndarray,
        vb: np.ndarray,
        remaining_a: np.ndarray,
        remaining_b: np.ndarray,
        iterations: int,
        free: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> PairRemoval:
        """The ``PairRemoval`` on the whole fragments of the parts' new vertices ``va`` (pa, 3) /
        ``vb`` (pb, 3) mm, the (p,) bool vertices still too near and the ``free`` ones (the
        setup's unless given)."""
        a, b = self.part_a, self.part_b
        free_a, free_b = free if free is not None else (self.free_a, self.free_b)
        none_a, none_b = np.zeros(len(a.whole[0]), dtype=bool), np.zeros(len(b.whole[0]), dtype=bool)
        return PairRemoval(
            a.scatter(va, a.whole[0]),
            b.scatter(vb, b.whole[0]),
            a.scatter(self.region_a, none_a),
            b.scatter(self.region_b, none_b),
            a.scatter(free_a, none_a),
            b.scatter(free_b, none_b),
            a.scatter(remaining_a, none_a),
            b.scatter(remaining_b, none_b),
            iterations,
            not (remaining_a.any() or remaining_b.any()),
            self.deepest_mm,
        )


def too_near(
    vertices: np.ndarray,
    faces: np.ndarray,
    sd: np.ndarray,
    other: PartDistance,
    clearance_mm: float,
    reach: float,
) -> np.ndarray:
    """(n,) bool vertices nearer than ``clearance_mm`` to the other fragment, and both ends of
    every edge whose midpoint is (``sd`` (n,) mm exact below ``reach``, which must exceed the
    clearance by half the longest edge): a face can pass nearer than its corners."""
    region = sd < clearance_mm
    edges = directed_edges(faces)
    edges = edges[(sd[edges] < reach).all(axis=1) & ~region[edges].all(axis=1)]
    if len(edges):
        ends = vertices[edges]
        # a midpoint lies within half the edge of either end, so no deeper inside than this bound:
        # searching that far (at least the clearance) tells whether it is nearer than the clearance
        lower = sd[edges].min(axis=1) - 0.5 * np.linalg.norm(ends[:, 0] - ends[:, 1], axis=1)
        midpoint_sd = other.signed_distance(0.5 * (ends[:, 0] + ends[:, 1]), np.maximum(clearance_mm, -lower) + 1e-6)
        region[edges[midpoint_sd < clearance_mm].ravel()] = True
    return region


QUERY_MARGIN_MM = 1.5  # how far beyond clearance + depth the local query pieces reach


DEPTH_ALLOWANCE_MM = 2.0  # overlap depth the first window is sized for (a deeper one widens it)


def pair_setup(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float,
    midpoints: bool = True,
) -> PairSetup:
    """Regions, free sets and queries of fragments A (``va`` (na, 3) mm, ``fa``) and B, on their
    parts in the window (``pair_parts``); the regions include the ends of too-near edge
    midpoints (``too_near``) and the corners of too-near face pairs (``face_gaps``: edges
    passing each other) unless ``midpoints`` is False (the reference method's vertex-only
    regions).

    The window's margin covers a region vertex's distance to the other (clearance), the query
    reach from it (clearance + ``QUERY_MARGIN_MM`` + depth) and three longest edges (the rings
    around the regions, the faces at the reach); a pair deeper than ``DEPTH_ALLOWANCE_MM`` is
    set up again in a window widened by its depth."""
    va, vb = np.asarray(va, dtype=np.float64), np.asarray(vb, dtype=np.float64)
    edge = max(longest_edge(va, fa), longest_edge(vb, fb))
    depth = DEPTH_ALLOWANCE_MM
    while True:
        margin = 2.0 * clearance_mm + QUERY_MARGIN_MM + depth + 3.0 * edge
        setup, found_depth = _setup_in_window(va, fa, vb, fb, clearance_mm, midpoints, margin, edge, depth)
        if setup is not None:
            return setup
        depth = 2.0 * max(found_depth, depth)


def _setup_in_window(va, fa, vb, fb, clearance_mm, midpoints, margin, edge, depth):
    """``(PairSetup, depth)``, or ``(None, depth mm)`` when the overlap is deeper than the
    window was sized for (``depth``)."""
    lo, hi = window(va, vb, margin)
    part_a, part_b = Part(va, fa, lo, hi), Part(vb, fb, lo, hi)
    to_a, to_b = PartDistance(part_a, lo, hi), PartDistance(part_b, lo, hi)
    reach_a = clearance_mm + 0.5 * edge  # any edge midpoint nearer than the clearance has both
    reach_b = reach_a  # ends within this
    sd_a = signed_distances(part_a, to_b, reach_a)
    sd_b = signed_distances(part_b, to_a, reach_b)
    found_depth = max(0.0, -float(min(sd_a.min(initial=np.inf), sd_b.min(initial=np.inf))))
    if found_depth > depth:
        return None, found_depth
    if midpoints:
        region_a = too_near(part_a.vertices, part_a.faces, sd_a, to_b, clearance_mm, reach_a)
        region_b = too_near(part_b.vertices, part_b.faces, sd_b, to_a, clearance_mm, reach_b)
        # face pairs whose corners the samples all flagged add nothing: test the others only
        unflagged_a = part_a.faces[~region_a[part_a.faces].all(axis=1)]
        unflagged_b = part_b.faces[~region_b[part_b.faces].all(axis=1)]
        for faces_a, faces_b in ((unflagged_a, part_b.faces), (part_a.faces, unflagged_b)):
            gaps = face_gaps(part_a.vertices, faces_a, part_b.vertices, faces_b, clearance_mm)
            _, corners_a, _, corners_b = gaps.vertices(faces_a, faces_b)
            region_a[corners_a], region_b[corners_b] = True, True
    else:
        region_a, region_b = sd_a < clearance_mm, sd_b < clearance_mm
    adj_a, adj_b = vertex_adjacency(part_a.faces, len(sd_a)), vertex_adjacency(part_b.faces, len(sd_b))
    free_a, free_b = grow(region_a, adj_a, 1), grow(region_b, adj_b, 1)
    # queries come from the other fragment's free vertices, which move about the overlap depth
    reach = clearance_mm + QUERY_MARGIN_MM + found_depth

    def moving(part, adj, free, near) -> MovingSurface:
        rings = grow(free, adj, 2)
        if not part.inner[rings].all():  # the window is sized so that this cannot happen
            raise AssertionError("pair_setup: the rings around an overlap region leave the window")
        moved, buffer = faces_touching(part.faces, free), faces_touching(part.faces, rings)
        return MovingSurface(part, moved, buffer, near, reach)

    surface_a = moving(part_a, adj_a, free_a, part_b.vertices[free_b])
    surface_b = moving(part_b, adj_b, free_b, part_a.vertices[free_a])
    setup = PairSetup(
        part_a, part_b, sd_a, sd_b, region_a, region_b, free_a, free_b, adj_a, adj_b, surface_a, surface_b
    )
    return setup, found_depth
