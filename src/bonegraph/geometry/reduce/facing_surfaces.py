"""geometry/reduce/facing_surfaces.py — fracture surfaces of fragments meshed from one scan: faces facing a neighbour.

Fragments segmented from one CT (or one label map) lie where the injury left them: displaced, but
their fracture surfaces still face each other across the fracture gap, while the cortex faces the
soft tissue. A face of one fragment is a *facing* face when a ray from its centroid along its
outward normal (``fracture_surface.smooth_face_normals``) meets another fragment within
``gap_mm``, or when its centroid lies within ``contact_mm`` of another fragment whose nearest face is
turned against it (where the fragments touch, a ray from a staircased face may slip past the other
surface; the cortex on either side of a closed fracture line is near too, but turned the same way). The facing
faces are tidied as the other detectors tidy theirs (``fracture_surface.tidy_surface``).

Unlike roughness or the CT's cortical shell this needs the fragments in their scanned pose, and it
finds only the fracture surfaces that still face a neighbour (a fragment that has come away keeps
none). Precision and recall against the voxel contacts of FracSegNet's fragment labels:
``bench/bench_fracture_hu.py``.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.topology import side_by_side
from bonegraph.geometry.reduce.fracture_surface import smooth_face_normals, tidy_surface
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

RAY_START_MM = 1e-3  # rays start this far out of their own face
CONTACT_MM = 1.0  # a face this close to another fragment touches it, whatever its normal


def facing_faces(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    gap_mm: float,
    contact_mm: float = CONTACT_MM,
    close_rings: int = 1,
    min_area_mm2: float = 20.0,
) -> dict[str, np.ndarray]:
    """name -> (m,) bool: the faces of each fragment of ``meshes`` (name -> (vertices (n, 3) mm, faces
    (m, 3)), closed, outward, all in one scan's frame) that face another fragment within ``gap_mm``
    or lie within ``contact_mm`` of one turned against them."""
    found = {}
    for name, (vertices, faces) in meshes.items():
        others = others_surface(meshes, name)
        vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
        if others is None or len(faces) == 0:
            found[name] = np.zeros(len(faces), dtype=bool)
            continue
        centroids = vertices[faces].mean(axis=1)
        normals = smooth_face_normals(vertices, faces)
        ahead = others.first_hit(centroids + RAY_START_MM * normals, normals) + RAY_START_MM
        closest, _, other_normals = others.closest_points(centroids)
        touching = ((np.linalg.norm(closest - centroids, axis=1) <= contact_mm)
                    & (np.einsum("ij,ij->i", normals, other_normals) < 0.0))
        marked = (ahead <= gap_mm) | touching
        found[name] = tidy_surface(vertices, faces, marked, close_rings, min_area_mm2)
    return found


def others_surface(meshes: dict[str, tuple[np.ndarray, np.ndarray]], name: str) -> SurfaceQuery | None:
    """One query surface of every fragment of ``meshes`` but ``name`` (None when there is none)."""
    others = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64))
              for other, (v, f) in meshes.items() if other != name and len(f)]
    return SurfaceQuery(*side_by_side(others)) if others else None
