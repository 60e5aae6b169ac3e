"""geometry/printing/layout.py — parts laid out on print beds without touching.

Each part is first turned about z so its footprint's axis-aligned box has the least area
(``footprint_turn``: rotating calipers over the 2D convex hull's edges). The boxes are then
packed in shelves (``shelf_layout``): largest first, each box laid long side along the bed's x
when it fits so, into the first shelf of the first plate with room, else a new shelf, else a
new plate; boxes stand ``spacing_mm`` apart and each plate's boxes are centred on its bed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull


def footprint_turn(points_xy: np.ndarray) -> tuple[float, np.ndarray]:
    """``(angle rad, size (2,) mm)``: the turn about z (counter-clockwise) that gives ``points_xy``
    (n, 2) mm the smallest axis-aligned bounding box, and that box's (width, depth)."""
    points = np.asarray(points_xy, dtype=np.float64)
    hull = points[ConvexHull(points).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    angles = -np.arctan2(edges[:, 1], edges[:, 0])  # turning by this lays an edge along x
    cos, sin = np.cos(angles), np.sin(angles)
    x = hull[:, 0][None] * cos[:, None] - hull[:, 1][None] * sin[:, None]  # (edges, hull points)
    y = hull[:, 0][None] * sin[:, None] + hull[:, 1][None] * cos[:, None]
    size = np.stack([x.max(axis=1) - x.min(axis=1), y.max(axis=1) - y.min(axis=1)], axis=1)
    best = int(np.argmin(size.prod(axis=1)))
    return float(angles[best]), size[best]


def shelf_layout(
    sizes: np.ndarray, bed_mm: tuple[float, float], spacing_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(plate (k,) int, corner (k, 2) mm, turned (k,) bool)`` for boxes ``sizes`` (k, 2) mm
    (width, depth): the plate each goes on (0, 1, ...), the low corner of its box on that bed and
    whether it is turned by 90° (then its width runs along y). Raises ``ValueError`` naming the
    index of a box larger than the bed either way."""
    sizes = np.asarray(sizes, dtype=np.float64).reshape(-1, 2)
    bed = np.asarray(bed_mm, dtype=np.float64)
    k = len(sizes)
    plate, corner, turned = np.zeros(k, dtype=np.int64), np.zeros((k, 2)), np.zeros(k, dtype=bool)
    plates: list[list[list[float]]] = []  # per plate its shelves [y, depth, x used]
    for i in np.argsort(-sizes.prod(axis=1), kind="stable"):
        long_x = np.sort(sizes[i])[::-1]
        options = [(long_x, bool(sizes[i, 0] < sizes[i, 1])), (long_x[::-1], bool(sizes[i, 0] >= sizes[i, 1]))]
        fitting = [(box, turn) for box, turn in options if np.all(box <= bed)]
        if not fitting:
            raise ValueError(f"box {i} of {sizes[i].round(1).tolist()} mm is larger than the bed {bed.tolist()} mm")
        box, turned[i] = fitting[0]
        plate[i], corner[i] = _place(plates, box, bed, spacing_mm)
    for p in range(len(plates)):  # centre each plate's boxes on its bed
        on = plate == p
        extent = np.where(turned[on, None], sizes[on, ::-1], sizes[on])
        low, high = corner[on].min(axis=0), (corner[on] + extent).max(axis=0)
        corner[on] += (bed - (high - low)) / 2 - low
    return plate, corner, turned


def _place(plates: list[list[list[float]]], box: np.ndarray, bed: np.ndarray, spacing: float):
    """(plate, corner (2,)) of ``box`` (2,) mm in the first shelf with room, else a new shelf or plate."""
    for p, shelves in enumerate(plates):
        for shelf in shelves:
            start = shelf[2] + spacing if shelf[2] > 0 else 0.0
            if box[1] <= shelf[1] and start + box[0] <= bed[0]:
                shelf[2] = start + box[0]
                return p, np.array([start, shelf[0]])
        top = shelves[-1][0] + shelves[-1][1] + spacing
        if top + box[1] <= bed[1]:
            shelves.append([top, box[1], box[0]])
            return p, np.array([0.0, top])
    plates.append([[0.0, box[1], box[0]]])
    return len(plates) - 1, np.zeros(2)
