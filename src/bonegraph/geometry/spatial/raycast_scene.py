"""geometry/spatial/raycast_scene.py — an Open3D ray-casting scene of a mesh, centred for float32 precision."""

from __future__ import annotations

import numpy as np


def centred_scene(vertices: np.ndarray, faces: np.ndarray):
    """``(scene, origin (3,) mm)``: an Open3D RaycastingScene of (V, F) shifted by ``-origin`` (the
    box centre) so its float32 coordinates keep their precision far from the scanner's origin;
    queries must be shifted the same way."""
    from bonegraph.backends import open3d

    o3d = open3d()
    origin = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices - origin, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    return scene, origin
