"""geometry/overlap/fracture_zone.py — the reference study's four face classes of one fragment in a pair.

Per face of a fragment (n vertices, m faces), with respect to its counterpart:

- ``ZONE_FRAGMENT`` (0): ordinary fragment surface;
- ``ZONE_FRACTURE`` (1): fracture surface — a vertex lies within ``contact_distance_mm`` of the
  counterpart's surface, or inside the counterpart;
- ``ZONE_BOUNDARY`` (2): intersecting boundary layer — the face crosses the counterpart's surface;
- ``ZONE_EXTENSION`` (3): one-ring extension layer — shares a vertex with a boundary-layer face.

Later classes win (a boundary face is never also called fracture surface).
"""

from __future__ import annotations

import numpy as np

ZONE_FRAGMENT, ZONE_FRACTURE, ZONE_BOUNDARY, ZONE_EXTENSION = 0, 1, 2, 3
ZONE_NAMES = ("fragment", "fracture", "boundary", "extension")


def fracture_zone_labels(
    faces: np.ndarray,
    near: np.ndarray,
    distance_mm: np.ndarray,
    inside: np.ndarray,
    crossing_faces: np.ndarray,
    contact_distance_mm: float,
) -> np.ndarray:
    """(m,) uint8 zone label per face of ``faces`` (m, 3) int32.

    ``near`` (k,) int32: the only faces that can be within reach of the counterpart;
    ``distance_mm`` (n,) float64 vertex distance to the counterpart's surface (NaN = far);
    ``inside`` (n,) bool: vertex inside the counterpart; ``crossing_faces`` (q,) int32 faces
    that intersect the counterpart's surface.
    """
    labels = np.zeros(len(faces), dtype=np.uint8)
    corners = faces[near]
    close = (np.nan_to_num(distance_mm, nan=np.inf) <= contact_distance_mm) | inside
    labels[near[close[corners].any(axis=1)]] = ZONE_FRACTURE
    ring_vertex = np.zeros(len(distance_mm), dtype=bool)
    ring_vertex[faces[crossing_faces].ravel()] = True
    labels[near[ring_vertex[corners].any(axis=1)]] = ZONE_EXTENSION
    labels[crossing_faces] = ZONE_BOUNDARY
    return labels
