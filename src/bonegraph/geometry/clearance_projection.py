"""geometry/clearance_projection.py — overlap removal by projecting vertices to a clearance.

For a pair (A, B), clearance ``c`` and ``share_a`` (the part of the overlap A gives up; B gives
up ``1 − share_a``): every vertex of A nearer than ``c`` to B (signed distance ``sd < c``,
negative inside) moves along B's outward normal at its closest point by
``share_a · (c − sd)``, and likewise every such vertex of B by ``(1 − share_a) · (c − sd)``
along A's normal. Across an overlap of thickness ``t`` the two surfaces then end ``c`` apart
(A retreats ``share_a · (t + c)``, B the rest); with ``share_a = 1`` A lands on B's offset
surface and B keeps its shape.

Then a few constrained umbrella steps relax the moved vertices and their one-ring (every
other vertex fixed), and the vertices nearer than ``c`` to the other fragment's *current*
surface are projected again, round after round, until none is left or the round cap is hit.
Vertices outside the region (``sd < c``) + one ring are never written: they move by exactly 0.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.laplacian_flatten import PairRemoval, UmbrellaOperator, pair_setup, violating
from bonegraph.geometry.overlap_check import MovingSurface, clearance_field, outward_direction
from bonegraph.geometry.signed_distance import SurfaceQuery


def pulled_back(
    va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, clearance_mm: float, share_a: float
) -> np.ndarray:
    """(na, 3) mm: A's vertices nearer than ``clearance_mm`` to B moved by
    ``share_a · (clearance − sd)`` along B's outward normal, one shot, no relaxation."""
    query = SurfaceQuery(vb, fb)
    sd = clearance_field(va, query, vb, clearance_mm)
    ids = np.flatnonzero(sd < clearance_mm)
    out = np.array(va, dtype=np.float64)
    if len(ids):
        closest, _, normals = query.closest_points(out[ids])
        direction = outward_direction(out[ids] - closest, sd[ids], normals)
        out[ids] += (share_a * (clearance_mm - sd[ids]))[:, None] * direction
    return out


def push_out(
    vertices: np.ndarray,
    ids: np.ndarray,
    other: MovingSurface,
    other_now: np.ndarray,
    share: float,
    clearance_mm: float,
    target_mm: float,
) -> np.ndarray:
    """Move the ``ids`` vertices nearer than ``clearance_mm`` to the other fragment by
    ``share · (target − sd)`` along its outward normal (in place); return (n,) bool of the
    vertices that were too near."""
    too_near = np.zeros(len(vertices), dtype=bool)
    if len(ids) == 0:
        return too_near
    sd, outward = other.signed_distance(vertices[ids], other_now, target_mm)
    bad = sd < clearance_mm
    too_near[ids[bad]] = True
    if share > 0 and bad.any():
        vertices[ids[bad]] += (share * (target_mm - sd[bad]))[:, None] * outward[bad]
    return too_near


def project_pair(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    clearance_mm: float = 0.2,
    share_a: float = 0.5,
    rounds: int = 10,
    relax_rounds: int = 2,
    relax_iterations: int = 3,
    tolerance_mm: float = 0.005,
) -> PairRemoval:
    """Clearance projection of fragments A (``va`` (na, 3) mm, ``fa`` (ma, 3)) and B.

    Aims at ``clearance_mm + tolerance_mm`` so float32 queries still meet ``clearance_mm``;
    ``relax_rounds`` of the ``rounds`` start with ``relax_iterations`` umbrella steps.
    """
    va, vb = np.array(va, dtype=np.float64), np.array(vb, dtype=np.float64)
    setup = pair_setup(va, fa, vb, fb, clearance_mm + tolerance_mm)
    share_b = 1.0 - share_a
    target = clearance_mm + tolerance_mm
    free_a, free_b = np.flatnonzero(setup.free_a), np.flatnonzero(setup.free_b)
    relax_a = UmbrellaOperator(setup.adj_a, setup.free_a) if share_a > 0 else None
    relax_b = UmbrellaOperator(setup.adj_b, setup.free_b) if share_b > 0 else None
    # first projection: both against the input surfaces at once
    input_a, input_b = va.copy(), vb.copy()
    push_out(va, np.flatnonzero(setup.region_a), setup.surface_b, input_b, share_a, target, target)
    push_out(vb, np.flatnonzero(setup.region_b), setup.surface_a, input_a, share_b, target, target)
    done = 0
    remaining_a = remaining_b = np.ones(1, dtype=bool)
    while done < rounds:
        if done < relax_rounds:
            for relax, vertices in ((relax_a, va), (relax_b, vb)):
                if relax is not None:
                    relax.step(vertices, relax_iterations, 0.5)
        before_a, before_b = va.copy(), vb.copy()
        remaining_a = push_out(va, free_a, setup.surface_b, before_b, share_a, clearance_mm, target)
        remaining_b = push_out(vb, free_b, setup.surface_a, before_a, share_b, clearance_mm, target)
        done += 1
        if not (remaining_a.any() or remaining_b.any()):
            break
    if remaining_a.any() or remaining_b.any():  # the last pushes moved vertices: re-test them
        remaining_a = violating(va, setup.free_a, setup.surface_b, vb, clearance_mm)
        remaining_b = violating(vb, setup.free_b, setup.surface_a, va, clearance_mm)
    converged = not (remaining_a.any() or remaining_b.any())
    return PairRemoval(
        va,
        vb,
        setup.region_a,
        setup.region_b,
        setup.free_a,
        setup.free_b,
        remaining_a,
        remaining_b,
        done,
        converged,
    )
