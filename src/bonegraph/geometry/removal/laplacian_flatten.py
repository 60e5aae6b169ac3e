"""geometry/removal/laplacian_flatten.py — overlap removal by iterative umbrella-Laplacian flattening.

The reference method: the vertices of both fragments that lie inside the other fragment or
closer to it than the clearance (the *overlap region*), plus their one-ring, are *free*; every
other vertex is fixed, so the region boundary stays put. The free vertices still too near the
other fragment take umbrella steps ``x ← x + step · (mean of neighbours − x)`` (scipy.sparse, all
at once) in batches, the free ones already clear held. After each batch the free vertices of each
fragment are re-tested against the other fragment's current surface, until every one is at least
the clearance outside it or the iteration cap is hit. A batch that leaves no fewer too near than
before grows the moving set by rings of free vertices around them (1, 2, 4, ...); eight such
batches in a row end the flattening (``STALLED_BATCHES``: the membrane is reached).
Holding the vertices already clear keeps bone the overlap does not reach where it is: moving the
whole free set flattened the rough fracture surfaces beyond the overlap (FracSegNet 002 LI / 004 RI
max deviation 1.16 / 1.61 mm, 0.61 / 0.99 mm held; the shallow LHDL femur RMS 0.30 → 0.16 mm).
Flattening pulls the penetrating caps back onto the membrane spanned by the region boundary; where
that membrane still crosses the other fragment (twisted fracture surfaces, deep overlaps) the
method stops and the remaining regions are reported.

The pair's window, parts, regions and free sets come from ``pair_setup``, shared with the other
methods; the neighbourhood helpers from ``mesh.neighbourhood``.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import UmbrellaOperator, grow
from bonegraph.geometry.removal.pair_parts import MovingSurface
from bonegraph.geometry.removal.pair_setup import PairRemoval, RemovalPair, pair_setup
from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline

STALLED_BATCHES = 8  # batches in a row with no fewer too-near vertices (the reach doubling each)


def laplacian_flatten_pair(
    pair: RemovalPair,
    iterations: int = 5000,
    batch: int = 25,
    weight: float = 1.0,
    deadline: Deadline = NO_DEADLINE,
) -> PairRemoval:
    """Flatten the overlap of the ``pair``'s fragments A (``va`` (na, 3) mm, ``fa`` (ma, 3)) and B: umbrella
    steps on the too-near vertices of region + one ring of each (module docstring), re-tested every
    ``batch`` iterations, until every free vertex is ≥ ``clearance_mm`` outside the other, or
    ``iterations`` is hit, or ``STALLED_BATCHES`` pass without progress. The method has no
    proportional split: ``share_a`` 0 keeps A fixed, 1 keeps B fixed, anything between frees both.
    Every batch checks ``deadline``."""
    va, fa, vb, fb, clearance_mm, share_a = pair[:6]
    setup = pair_setup(va, fa, vb, fb, clearance_mm, midpoints=False)
    va, vb = setup.part_a.vertices.copy(), setup.part_b.vertices.copy()
    free_a = setup.free_a & (share_a > 0.0)
    free_b = setup.free_b & (share_a < 1.0)
    smooth_a, smooth_b = UmbrellaOperator(setup.adj_a, free_a), UmbrellaOperator(setup.adj_b, free_b)
    done, rings, fewest, stalled = 0, 0, np.inf, 0  # moving rings around the too near; their fewest count
    remaining_a, remaining_b = setup.region_a.copy(), setup.region_b.copy()
    while (remaining_a.any() or remaining_b.any()) and done < iterations and stalled < STALLED_BATCHES:
        deadline.check("the Laplacian flattening")
        steps = min(batch, iterations - done)
        smooth_a.step(va, steps, weight, only=grow(remaining_a, setup.adj_a, rings))
        smooth_b.step(vb, steps, weight, only=grow(remaining_b, setup.adj_b, rings))
        done += steps
        remaining_a = violating(va, setup.free_a, setup.surface_b, vb, clearance_mm)
        remaining_b = violating(vb, setup.free_b, setup.surface_a, va, clearance_mm)
        count = remaining_a.sum() + remaining_b.sum()
        fewest, stalled, rings = (count, 0, rings) if count < fewest else (fewest, stalled + 1, max(1, 2 * rings))
    return setup.removal(va, vb, remaining_a, remaining_b, done, (free_a, free_b))


def violating(
    vertices: np.ndarray, free: np.ndarray, other: MovingSurface, other_now: np.ndarray, clearance_mm: float
) -> np.ndarray:
    """(n,) bool free vertices of one fragment nearer than ``clearance_mm`` to the other's
    current surface (``other_now`` (n_other, 3) mm)."""
    out = np.zeros(len(vertices), dtype=bool)
    ids = np.flatnonzero(free)
    sd, _, _ = other.signed_distance(vertices[ids], other_now)
    out[ids] = sd < clearance_mm
    return out
