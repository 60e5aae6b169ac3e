"""geometry/printing/fracture_faces.py — which faces of each fragment meet another fragment.

In the assembled pose a fragment's fracture zone is the set of its faces whose centroid lies
within ``reach_mm`` (default 1 mm) of another fragment's surface (Open3D distance queries,
``geometry.spatial.signed_distance.SurfaceQuery``); only centroids inside the other fragment's
bounding box grown by ``reach_mm`` are queried.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

REACH_MM = 1.0


def fracture_faces(meshes: list[tuple[np.ndarray, np.ndarray]], reach_mm: float = REACH_MM) -> list[np.ndarray]:
    """Per mesh (``vertices`` (n, 3) mm, ``faces`` (m, 3)) of ``meshes``: (m,) bool, True on the
    faces within ``reach_mm`` of any other mesh."""
    centroids = [np.asarray(v, dtype=np.float64)[np.asarray(f)].mean(axis=1) for v, f in meshes]
    zones = [np.zeros(len(c), dtype=bool) for c in centroids]
    for j, (vertices, faces) in enumerate(meshes):
        low, high = np.min(vertices, axis=0) - reach_mm, np.max(vertices, axis=0) + reach_mm
        query = None
        for i, points in enumerate(centroids):
            near = np.flatnonzero(np.all((points >= low) & (points <= high), axis=1)) if i != j else []
            if len(near):
                query = query or SurfaceQuery(vertices, faces)
                zones[i][near[query.distance(points[near]) <= reach_mm]] = True
    return zones
