"""geometry/mesh/convert.py — (V, F) arrays to and from PyMeshLab and Open3D meshes, without loops.

``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int32. Arrays are validated before they
are handed to the compiled library (see ``validation.checked_mesh``). Open3D tensor meshes
keep float64 positions; Open3D legacy meshes are float64 / int32 by construction.
"""

from __future__ import annotations

import numpy as np

from bonegraph.backends import open3d, pymeshlab
from bonegraph.geometry.mesh.validation import checked_mesh


def to_pymeshlab(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """A ``pymeshlab.Mesh`` of the checked arrays (per-vertex selection cleared)."""
    vertices, faces = checked_mesh(vertices, faces, name)
    return pymeshlab().Mesh(vertex_matrix=vertices, face_matrix=faces)


def from_pymeshlab(mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64, faces (m, 3) int32)`` of a ``pymeshlab.Mesh`` (compacted)."""
    return (
        np.ascontiguousarray(mesh.vertex_matrix(), dtype=np.float64),
        np.ascontiguousarray(mesh.face_matrix(), dtype=np.int32),
    )


def meshset(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """A fresh ``pymeshlab.MeshSet`` holding one mesh (one MeshSet per job, never shared)."""
    ms = pymeshlab().MeshSet()
    ms.add_mesh(to_pymeshlab(vertices, faces, name), name)
    return ms


def current_arrays(ms) -> tuple[np.ndarray, np.ndarray]:
    """Arrays of the current mesh of a ``MeshSet`` after compacting deleted elements."""
    mesh = ms.current_mesh()
    mesh.compact()
    return from_pymeshlab(mesh)


def to_open3d(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """An Open3D legacy ``geometry.TriangleMesh`` of the checked arrays."""
    o3d = open3d()
    vertices, faces = checked_mesh(vertices, faces, name)
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))


def from_open3d(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Arrays of an Open3D legacy ``TriangleMesh``."""
    return (
        np.asarray(mesh.vertices, dtype=np.float64).copy(),
        np.asarray(mesh.triangles, dtype=np.int32).copy(),
    )


def to_open3d_tensor(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """An Open3D tensor ``t.geometry.TriangleMesh`` (positions float64, indices int32)."""
    o3d = open3d()
    vertices, faces = checked_mesh(vertices, faces, name)
    return o3d.t.geometry.TriangleMesh(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))


def from_open3d_tensor(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Arrays of an Open3D tensor ``TriangleMesh``."""
    return (
        np.ascontiguousarray(mesh.vertex.positions.numpy(), dtype=np.float64),
        np.ascontiguousarray(mesh.triangle.indices.numpy(), dtype=np.int32),
    )
