"""geometry/mesh/self_intersections.py — faces of one mesh that cross other faces of it.

PyMeshLab's ``compute_selection_by_self_intersections_per_face`` (a uniform-grid
broadphase plus exact triangle tests, near-linear on CT meshes) in a fresh ``MeshSet``;
faces sharing a vertex or an edge do not count. Shells of one file that interpenetrate
(host and fragments) show up here too.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.convert import meshset
from bonegraph.geometry.mesh.validation import checked_mesh


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh") -> np.ndarray:
    """(k,) int64 ids of faces of (V (n, 3) mm, F (m, 3)) that intersect another face."""
    vertices, faces = checked_mesh(vertices, faces, name)
    ms = meshset(vertices, faces, name)
    ms.compute_selection_by_self_intersections_per_face()
    return np.flatnonzero(ms.current_mesh().face_selection_array()).astype(np.int64)
