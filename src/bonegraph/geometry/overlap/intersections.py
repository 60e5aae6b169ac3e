"""geometry/overlap/intersections.py — the intersecting face pairs of two meshes (broadphase + exact test).

``intersecting_faces(va, fa, vb, fb)`` returns every pair (face of A, face of B) whose closed
triangles share a point, with the intersection segment of each pair. Faces are compared only
if their boxes share a cell of the grid over the two meshes' intersection bounding box
(``broadphase.candidate_pairs``), then decided by the Devillers–Guigue predicate test
(``tri_tri.triangles_intersect``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.validation import checked_mesh
from bonegraph.geometry.spatial.broadphase import candidate_pairs
from bonegraph.geometry.spatial.tri_tri import intersection_segments, triangles_intersect


@dataclass(frozen=True)
class Intersections:
    """Intersecting face pairs of meshes A and B.

    ``pairs`` (k, 2) int32 (face of A, face of B), sorted; ``segments`` (k, 2, 3) float64 mm
    intersection segment end points (NaN for coplanar pairs); ``coplanar`` (k,) bool;
    ``candidates``: how many pairs the broadphase passed to the exact test.
    """

    pairs: np.ndarray
    segments: np.ndarray
    coplanar: np.ndarray
    candidates: int

    @property
    def faces_a(self) -> np.ndarray:
        """(p,) int32 sorted unique faces of A that intersect B."""
        return np.unique(self.pairs[:, 0])

    @property
    def faces_b(self) -> np.ndarray:
        """(q,) int32 sorted unique faces of B that intersect A."""
        return np.unique(self.pairs[:, 1])


def intersecting_faces(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    tolerance_mm: float = 0.0,
    with_segments: bool = True,
) -> Intersections:
    """Intersecting face pairs of mesh A (``va`` (na, 3) float64 mm, ``fa`` (ma, 3) int32) and B.

    ``tolerance_mm``: vertices within this distance of the other triangle's plane count as on
    it, and boxes are grown by it, so touching within the tolerance counts as intersecting.
    """
    va, fa = checked_mesh(va, fa, "mesh A")
    vb, fb = checked_mesh(vb, fb, "mesh B")
    broad = candidate_pairs(va, fa, vb, fb, margin_mm=tolerance_mm)
    hit, coplanar = triangles_intersect(va, fa, vb, fb, broad.pairs, tolerance_mm)
    pairs = broad.pairs[hit]
    coplanar = coplanar[hit]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    pairs, coplanar = pairs[order], coplanar[order]
    if with_segments:
        segments = intersection_segments(va, fa, vb, fb, pairs, coplanar)
    else:
        segments = np.zeros((0, 2, 3))
    return Intersections(pairs, segments, coplanar, len(broad.pairs))
