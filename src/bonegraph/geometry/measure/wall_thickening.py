"""geometry/measure/wall_thickening.py — offset the too-thin walls of a closed part up to a thickness.

Each round measures the wall thickness per vertex (``wall_thickness.vertex_thickness``); every
vertex thinner than the target moves outward along its normal by half its deficit, so the two
sides of a thin wall together close it, and the displacement is blended into ``blend_rings``
rings around them (harmonic fall-off to zero: umbrella steps with the thin vertices and the
vertices beyond the band held). Rounds repeat, re-measured, until no vertex is thin or the
round cap is hit. Faces are kept (the part stays closed); faces the offset made self-intersecting
are put back to their input positions (``smoothing.revert_new_self_intersections``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TARGET_MARGIN_MM = 0.02  # aim this far beyond the thickness asked for, so a re-measure passes
BLEND_STEPS_PER_RING = 8  # umbrella steps per blended ring


@dataclass(frozen=True)
class Thickened:
    """``vertices`` (n, 3) mm after the offset, ``rounds`` run, ``reverted_vertices`` put back and
    ``new_self_intersecting_faces`` left (0 when the offset is clean)."""

    vertices: np.ndarray
    rounds: int
    reverted_vertices: int
    new_self_intersecting_faces: int


def thicken_walls(
    vertices: np.ndarray, faces: np.ndarray, min_wall_mm: float, rounds: int = 6, blend_rings: int = 3
) -> Thickened:
    """Offset the walls of the closed mesh (V (n, 3) mm, F (m, 3)) thinner than ``min_wall_mm``."""
    from bonegraph.geometry.measure.wall_thickness import vertex_thickness
    from bonegraph.geometry.mesh.neighbourhood import UmbrellaOperator, grow, vertex_adjacency
    from bonegraph.geometry.mesh.smoothing import revert_new_self_intersections
    from bonegraph.geometry.mesh.topology import vertex_normals

    faces = np.asarray(faces, dtype=np.int64)
    x = np.array(vertices, dtype=np.float64)
    adjacency = vertex_adjacency(faces, len(x))
    done = 0
    for done in range(1, rounds + 1):
        thickness = vertex_thickness(x, faces)
        thin = thickness < min_wall_mm
        if not thin.any():
            done -= 1
            break
        push = np.zeros((len(x), 1))
        push[thin, 0] = 0.5 * (min_wall_mm + TARGET_MARGIN_MM - thickness[thin])
        band = grow(thin, adjacency, blend_rings) & ~thin
        UmbrellaOperator(adjacency, band).step(push, BLEND_STEPS_PER_RING * blend_rings, 1.0)
        x += push * vertex_normals(x, faces)
    x, reverted, left = revert_new_self_intersections(np.asarray(vertices, dtype=np.float64), x, faces)
    return Thickened(x, done, reverted, left)
