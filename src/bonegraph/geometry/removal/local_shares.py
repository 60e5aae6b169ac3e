"""geometry/removal/local_shares.py — each vertex's part of a pair's overlap, so that no wall is shaved thin.

A pair's ``share_a`` splits its overlap evenly everywhere: A's vertices retreat ``share_a`` of
their deficit to the clearance, B's the rest. Where one side's wall is thinner than ``min_wall_mm``
plus its share of the overlap there (a lip 0.88–0.95 mm thick on FracSegNet pelvis 004 LI, 0.17 mm
of overlap) the even split shaves it below the wall, and the lip trim then cuts the whole wall off
(1.9 mm of deviation where the overlap was 0.17 mm deep). Here every free vertex gets its own share
of A instead: the asked share, at most what A's thinnest wall within the radius can give and at
least what B's cannot. A wall's room is ``wall − min_wall − SAFETY_MM``, counted at both its ends
(the vertex and where its ray came out: a lip thins from either face), and a share ``s`` may move a
vertex up to ``s`` × (twice the deepest overlap + the clearance), the relaxed pushes' cap
(``clearance_projection.unpumped``): a vertex that is not pushed is still carried by its pushed
neighbours. Both fragments read the same field, so a vertex of A and the vertex of B facing it (a
lens thickness apart, less than the radius) give up shares that add up to one; where they do not
the rounds still converge, each pushing the rest of the deficit. Where neither wall has the room,
the share is midway between the two bounds.

Walls are the input part's own (``wall_thickness.measure_walls`` on the pair's window: a wall
whose far side is outside the window reads as thick, and the window reaches ≥ 4 mm beyond the
overlap).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from bonegraph.geometry.measure.wall_thickness import measure_walls

SAFETY_MM = 0.1  # room kept beyond min_wall: the displacement relaxation spreads a push to its neighbours
RADIUS_MM = 1.0  # a wall bounds the shares this far around its ends (plus the pair's deepest overlap, at most 3 mm)


def wall_room(part, min_wall_mm: float, most_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(points (k, 3) mm, room (k,) mm)``: the walls of ``part`` thinner than ``min_wall_mm`` +
    ``SAFETY_MM`` + ``most_mm`` (thicker ones have room for any share), each at both its ends (the
    vertex and the vertex its ray reached: a lip thins from either face), with how much thinner
    than ``min_wall_mm`` + ``SAFETY_MM`` it may become (>= 0)."""
    walls = measure_walls(part.vertices, part.faces)
    room = walls.thickness - min_wall_mm - SAFETY_MM
    thin = np.flatnonzero(np.isfinite(room) & (room < most_mm))
    across = walls.across[thin]
    reached = across >= 0
    points = np.vstack([part.vertices[thin], part.vertices[across[reached]]])
    return points, np.maximum(np.concatenate([room[thin], room[thin][reached]]), 0.0)


def _least_room(points: np.ndarray, room: np.ndarray, queries: np.ndarray, radius_mm: float) -> np.ndarray:
    """(q,) mm the least ``room`` (k,) of the ``points`` (k, 3) mm within ``radius_mm`` of each of
    ``queries`` (q, 3) mm (inf where none is)."""
    least = np.full(len(queries), np.inf)
    if len(points) == 0 or len(queries) == 0:
        return least
    near = cKDTree(queries).sparse_distance_matrix(cKDTree(points), radius_mm, output_type="ndarray")
    np.minimum.at(least, near["i"], room[near["j"]])
    return least


def local_shares(setup, share_a: float, min_wall_mm: float, target_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """((pa,), (pb,)) the share of its deficit each vertex of the ``setup``'s parts gives up: A's
    share of the overlap per vertex of A, and one minus it per vertex of B (module docstring)."""
    a, b = setup.part_a, setup.part_b
    deepest = setup.deepest_mm
    most = 2.0 * deepest + target_mm  # the farthest a vertex moves with the whole overlap (the lens + c)
    rooms = wall_room(a, min_wall_mm, most), wall_room(b, min_wall_mm, most)
    radius = min(RADIUS_MM + deepest, 3.0)
    shares = []
    for part, free in ((a, setup.free_a), (b, setup.free_b)):
        queries = part.vertices[free]
        hi = np.clip(_least_room(*rooms[0], queries, radius) / most, 0.0, 1.0)
        lo = 1.0 - np.clip(_least_room(*rooms[1], queries, radius) / most, 0.0, 1.0)
        share = np.full(len(part.vertices), share_a)
        share[free] = np.where(lo <= hi, np.clip(share_a, lo, hi), 0.5 * (lo + hi))
        shares.append(share)
    return shares[0], 1.0 - shares[1]
