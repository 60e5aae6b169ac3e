"""geometry/mesh/solid.py — a closed (V, F) mesh as a manifold3d solid, and back.

``welded`` merges coincident vertices (manifold3d refuses anything but a closed 2-manifold),
``manifold_solid`` builds the ``manifold3d.Manifold`` (or says which mesh is not closed),
``solid_arrays`` reads one back as float64 mm vertices and int32 faces; ``position_keys`` hashes
vertex positions bit for bit. Used by the Boolean cut, the proof's intersection volume, the
gap measures and the pins.
"""

from __future__ import annotations

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.topology import distinct_corners
from bonegraph.geometry.mesh.validation import checked_mesh


def welded(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (k, 3) float64, faces (m', 3) int32)`` with coincident vertices merged,
    faces that collapse onto a repeated vertex dropped and unreferenced vertices removed.

    Arrays that need none of this (the usual case: every mesh after its first weld) come back
    as they are, in their own order; the test is one sort of a 64-bit hash per vertex."""
    vertices = np.asarray(vertices, dtype=np.float64) + 0.0  # + 0.0 turns -0.0 into 0.0
    faces = np.asarray(faces)
    if already_welded(vertices, faces):
        return vertices, faces.astype(np.int32)
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[np.asarray(faces, dtype=np.int64)]
    faces = faces[distinct_corners(faces)]
    used, compact = np.unique(faces, return_inverse=True)
    return unique[used], compact.reshape(-1, 3).astype(np.int32)


def position_keys(vertices: np.ndarray) -> np.ndarray:
    """(n,) uint64 hash of the bits of each (n, 3) float64 row: equal rows, equal keys (-0.0
    and 0.0 differ: add 0.0 first where that matters)."""
    bits = np.ascontiguousarray(vertices, dtype=np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        key = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        key ^= bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
        key ^= bits[:, 2] * np.uint64(0x165667B19E3779F9)
    return key


def already_welded(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """True when (V (n, 3) float64, F (m, 3)) has no two equal vertex rows (-0.0 already made
    0.0), no face with a repeated corner and no unreferenced vertex. Equal rows have equal
    hashes of their bits; if no two hashes are equal no rows are (equal hashes of different rows
    only cost the caller the exact path)."""
    if len(vertices) == 0 or len(faces) == 0:
        return False
    key = position_keys(vertices)
    key.sort()
    if np.any(key[1:] == key[:-1]):
        return False
    return bool(distinct_corners(faces).all() and np.bincount(faces.ravel(), minlength=len(vertices)).all())


def manifold_solid(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """A ``manifold3d.Manifold`` of (V, F) after welding, or ``InputDataError`` if not a closed
    2-manifold (``vertices`` (n, 3) mm, ``faces`` (m, 3) int)."""
    import manifold3d

    vertices, faces = checked_mesh(vertices, faces, name)
    vertices, faces = welded(vertices, faces)
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(vertices),
            tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
        )
    )
    status = solid.status()
    if status != manifold3d.Error.NoError:
        raise InputDataError(
            f"{name}: not a closed 2-manifold for the Boolean ({status.name}); run mesh repair (close holes, "
            "fix non-manifold edges) first"
        )
    return solid


def solid_arrays(solid) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64 mm, faces (m, 3) int32)`` of a ``manifold3d.Manifold``."""
    mesh = solid.to_mesh64()
    return (
        np.ascontiguousarray(np.asarray(mesh.vert_properties)[:, :3], dtype=np.float64),
        np.ascontiguousarray(np.asarray(mesh.tri_verts), dtype=np.int32),
    )
