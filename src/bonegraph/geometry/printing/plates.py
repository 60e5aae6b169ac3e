"""geometry/printing/plates.py — parts turned to their print orientation and laid out on beds.

``plate_placements(meshes, fractures, bed_mm, spacing_mm)`` gives per part the plate it goes on
and the (4, 4) rigid placement taking its assembled pose to the bed: the resting face of
``orientation.print_orientation`` down on z = 0, turned about z to its smallest footprint box
(``layout.footprint_turn``) and moved to the box ``layout.shelf_layout`` gives it.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.printing.layout import footprint_turn, shelf_layout
from bonegraph.geometry.printing.orientation import print_orientation

QUARTER_TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # (x, y) -> (-y, x)


def about_z(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def plate_placements(
    meshes: list[tuple[np.ndarray, np.ndarray]],
    fractures: list[np.ndarray | None],
    bed_mm: tuple[float, float],
    spacing_mm: float,
) -> tuple[np.ndarray, list[np.ndarray], list[dict]]:
    """``(plate (k,) int, placements [(4, 4)], numbers [dict])`` for the ``meshes`` (V (n, 3) mm,
    F (m, 3)) with their fracture faces ``fractures`` ((m,) bool or None); ``numbers`` per part:
    the orientation's overhang_mm2, fracture_down_mm2, contact_mm2, com_height_mm and its
    footprint_mm (width, depth). ``ValueError`` from ``shelf_layout`` when a part exceeds the bed."""
    turns, sizes, numbers = [], [], []
    for (vertices, faces), fracture in zip(meshes, fractures, strict=True):
        rotation, chosen = print_orientation(vertices, faces, fracture)
        angle, size = footprint_turn(vertices @ rotation[:2].T)
        turns.append(about_z(angle) @ rotation)
        sizes.append(size)
        numbers.append({**chosen, "footprint_mm": np.round(size, 3).tolist()})
    plate, corner, turned = shelf_layout(np.array(sizes), bed_mm, spacing_mm)
    placements = []
    for (vertices, _), turn, low_corner, quarter in zip(meshes, turns, corner, turned, strict=True):
        rotation = QUARTER_TURN @ turn if quarter else turn
        moved = vertices @ rotation.T
        placement = np.eye(4)
        placement[:3, :3] = rotation
        placement[:3, 3] = np.append(low_corner, 0.0) - moved.min(axis=0)
        placements.append(placement)
    return plate, placements, numbers
