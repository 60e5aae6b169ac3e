"""geometry/mesh/internal_shells.py — which components of a mesh are enclosed by another one.

Cancellous bone leaves closed shells *inside* the cortical surface after marching cubes.
A component counts as enclosed when every sampled vertex of it lies inside a larger
component. Inside is decided by ray parity along several fixed directions with a
majority vote (Open3D ``RaycastingScene.count_intersections``), so a container with a few
small holes still works. A fragment that merely interpenetrates its host has vertices
outside it and is kept.
"""

from __future__ import annotations

import numpy as np

from bonegraph.backends import open3d
from bonegraph.geometry.mesh.topology import edge_topology, signed_volumes
from bonegraph.geometry.spatial.raycast_scene import centred_scene

# five well-spread, non-axis-aligned unit directions (no ray runs along a grid edge)
RAY_DIRECTIONS = np.array(
    [
        [0.5773, 0.5774, 0.5773],
        [-0.6201, 0.3327, 0.7104],
        [0.2113, -0.7887, 0.5774],
        [-0.3015, -0.3015, -0.9045],
        [0.8729, -0.2182, -0.4364],
    ]
)
RAY_DIRECTIONS = RAY_DIRECTIONS / np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True)


def inside_by_parity(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(k,) bool: ``points`` (k, 3) mm inside the surface (V, F) by majority ray parity."""
    o3d = open3d()
    scene, centre = centred_scene(vertices, faces)
    origins = np.repeat(points - centre, len(RAY_DIRECTIONS), axis=0)
    directions = np.tile(RAY_DIRECTIONS, (len(points), 1))
    rays = o3d.core.Tensor(np.hstack([origins, directions]).astype(np.float32))
    odd = scene.count_intersections(rays).numpy().reshape(len(points), -1) % 2 == 1
    return odd.sum(axis=1) * 2 > len(RAY_DIRECTIONS)


def enclosed_components(
    vertices: np.ndarray,
    faces: np.ndarray,
    labels: np.ndarray,
    samples: int = 64,
    max_open_fraction: float = 0.01,
) -> np.ndarray:
    """(k,) bool per component label: True when the component lies inside another one.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int, ``labels`` (m,) int component id
    per face (``0..k-1``). Components with at most ``max_open_fraction`` of their edges on
    a hole rim act as containers; up to ``samples`` vertices per component are tested.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    count = int(labels.max()) + 1 if len(labels) else 0
    volume = np.abs(np.bincount(labels, weights=signed_volumes(vertices, faces), minlength=count))
    topo = edge_topology(faces)
    rim_corner = topo.face_count[topo.face_edge.reshape(-1)] == 1
    open_share = np.bincount(labels.repeat(3), weights=rim_corner, minlength=count) / (
        3 * np.bincount(labels, minlength=count)
    )
    container_ok = open_share <= max_open_fraction
    # an evenly spread sample of each component's vertices
    vertex_label = np.full(len(vertices), -1, dtype=np.int64)
    vertex_label[faces.reshape(-1)] = labels.repeat(3)
    order = np.argsort(vertex_label, kind="stable")
    starts = np.searchsorted(vertex_label[order], np.arange(count))
    ends = np.searchsorted(vertex_label[order], np.arange(count), side="right")
    enclosed = np.zeros(count, dtype=bool)
    for container in np.flatnonzero(container_ok & (volume > 0)):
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
        owner = np.repeat(candidates, [len(p) for p in picks])
        inside = inside_by_parity(vertices, faces[labels == container], vertices[np.concatenate(picks)])
        any_outside = np.bincount(owner, weights=~inside, minlength=count) > 0
        enclosed[candidates[~any_outside[candidates]]] = True
    return enclosed
