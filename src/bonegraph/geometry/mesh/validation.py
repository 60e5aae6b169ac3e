"""geometry/mesh/validation.py — check (V, F) arrays before a compiled library sees them.

PyMeshLab and Open3D can crash the interpreter on NaN coordinates, empty meshes or face
indices past the vertex array; every wrapper calls ``checked_mesh`` first.
"""

from __future__ import annotations

import numpy as np

from bonegraph.errors import InputDataError


def checked_mesh(
    vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"
) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous ``(vertices (n, 3) float64, faces (m, 3) int32)`` or ``InputDataError``.

    Rejects wrong shapes, no faces, NaN/inf coordinates and indices outside ``0..n-1``.
    """
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputDataError(f"{name}: vertices must be (n, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputDataError(f"{name}: faces must be (m, 3), got {faces.shape}")
    if len(faces) == 0 or len(vertices) == 0:
        raise InputDataError(f"{name}: the mesh has no faces; check the input file or the previous step")
    if not np.issubdtype(faces.dtype, np.integer):
        raise InputDataError(f"{name}: face indices must be integers, got {faces.dtype}")
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise InputDataError(f"{name}: vertices contain NaN or infinity; fix the input mesh")
    low, high = int(faces.min()), int(faces.max())
    if low < 0 or high >= len(vertices):
        raise InputDataError(
            f"{name}: face indices {low}..{high} outside the {len(vertices)} vertices; repair the mesh"
        )
    return vertices, np.ascontiguousarray(faces, dtype=np.int32)
