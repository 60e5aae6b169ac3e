"""geometry/reduce/placed_union.py — the fragments placed so far as one mesh, with their free fracture faces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.rigid_transform import apply_transform


@dataclass(frozen=True)
class PlacedUnion:
    """The placed fragments as one mesh in the reference's frame: ``vertices`` (n, 3) mm, ``faces``
    (m, 3), each face's ``owner`` (m,) index into ``names``, and the ``free`` (m,) fracture faces."""

    names: tuple[str, ...]
    vertices: np.ndarray
    faces: np.ndarray
    owner: np.ndarray
    free: np.ndarray


def placed_union(meshes: dict[str, tuple[np.ndarray, np.ndarray]], poses: dict[str, np.ndarray],
                 free: dict[str, np.ndarray]) -> PlacedUnion:
    """The fragments named in ``poses`` (name -> (4, 4)) of ``meshes`` (name -> (V, F)) moved by
    their poses, with their ``free`` (name -> (m,) bool) fracture faces."""
    names = tuple(poses)
    vertices = [apply_transform(poses[name], meshes[name][0]) for name in names]
    offsets = np.cumsum([0] + [len(v) for v in vertices])
    faces = [np.asarray(meshes[name][1], dtype=np.int64) + o for name, o in zip(names, offsets, strict=False)]
    owner = np.concatenate([np.full(len(f), i) for i, f in enumerate(faces)])
    return PlacedUnion(names, np.concatenate(vertices), np.concatenate(faces), owner,
                       np.concatenate([free[name] for name in names]))
