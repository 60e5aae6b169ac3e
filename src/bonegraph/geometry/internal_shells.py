"""geometry/internal_shells.py — which components of a mesh are enclosed by another one.

Cancellous bone leaves closed shells *inside* the cortical surface after marching cubes.
A component counts as enclosed when every sampled vertex of it lies inside a larger closed
component (ray-parity occupancy, Open3D ``RaycastingScene`` via ``SurfaceQuery``). A
fragment that merely interpenetrates its host has vertices outside it and is kept.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.signed_distance import SurfaceQuery
from bonegraph.geometry.topology import edge_topology, signed_volumes


def enclosed_components(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, samples: int = 64
) -> np.ndarray:
    """(k,) bool per component label: True when the component lies inside another one.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int, ``labels`` (m,) int component id
    per face (``0..k-1``). Only closed components (every edge shared by two faces) act as
    containers; up to ``samples`` vertices per component are tested.
    """
    faces = np.asarray(faces, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    count = int(labels.max()) + 1 if len(labels) else 0
    volume = np.abs(np.bincount(labels, weights=signed_volumes(vertices, faces), minlength=count))
    topo = edge_topology(faces)
    open_edge_faces = np.bincount(
        labels.repeat(3), weights=(topo.face_count[topo.face_edge.reshape(-1)] != 2), minlength=count
    )
    closed = open_edge_faces == 0
    # one representative vertex list per component, evenly spread over its vertex ids
    vertex_label = np.full(len(vertices), -1, dtype=np.int64)
    vertex_label[faces.reshape(-1)] = labels.repeat(3)
    order = np.argsort(vertex_label, kind="stable")
    sorted_labels = vertex_label[order]
    starts = np.searchsorted(sorted_labels, np.arange(count))
    ends = np.searchsorted(sorted_labels, np.arange(count), side="right")
    enclosed = np.zeros(count, dtype=bool)
    for container in np.flatnonzero(closed & (volume > 0)):
        candidates = np.flatnonzero((volume < volume[container]) & ~enclosed)
        candidates = candidates[candidates != container]
        if len(candidates) == 0:
            continue
        picks = [
            order[
                np.unique(np.linspace(starts[c], ends[c] - 1, min(samples, ends[c] - starts[c])).astype(int))
            ]
            for c in candidates
        ]
        points = vertices[np.concatenate(picks)]
        owner = np.repeat(candidates, [len(p) for p in picks])
        query = SurfaceQuery(vertices, faces[labels == container])
        outside = ~query.occupancy(points)
        any_outside = np.bincount(owner, weights=outside, minlength=count) > 0
        enclosed[candidates[~any_outside[candidates]]] = True
    return enclosed
