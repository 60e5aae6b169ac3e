"""geometry/removal/neighbour_settle.py — one fragment projected clear of all its neighbours at once.

The removal works pair by pair: a host pushed clear of one fragment can be pushed towards
another, and on a host with several small fragments (fi_466654: eight fragments) the pairwise
passes stop short, e.g. 0.12 mm apart where the clearance asks 0.2 mm. Here the fragment moves
against the union of its neighbours (their meshes side by side, held), with the whole overlap on
it (``project_pair`` with ``share_a`` 1), so every push sees every neighbour. The neighbours must
not overlap each other (the union's inside test is a ray parity); they are the pairs the passes
already cleared.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.topology import side_by_side
from bonegraph.geometry.removal.clearance_projection import project_pair
from bonegraph.geometry.removal.pair_setup import RemovalPair
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline


def settle_against(
    vertices: np.ndarray,
    faces: np.ndarray,
    neighbours: list[tuple[np.ndarray, np.ndarray]],
    clearance_mm: float,
    deadline: Deadline = NO_DEADLINE,
) -> tuple[np.ndarray, bool]:
    """New (n, 3) mm vertices of the fragment (``vertices``, ``faces`` kept) projected to
    ``clearance_mm`` from every mesh of ``neighbours`` (which keep their shape), and whether the
    projection converged."""
    held_vertices, held_faces = side_by_side(neighbours)
    result = project_pair(RemovalPair(vertices, faces, held_vertices, held_faces, clearance_mm, 1.0), deadline=deadline)
    return result.va, result.converged
