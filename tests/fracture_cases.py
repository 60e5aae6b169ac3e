"""Test helper: a closed bone surface broken in two along a rough surface, one part displaced.

``break_bone`` cuts (V, F) with a rough height field ``z = z_cut + h(x, y)`` (exact Booleans,
manifold3d), so both parts are closed and share the fracture surface exactly. The upper
part is then moved by a known rigid pose about its fracture centre; landmarks are picked on
the fracture surface and seen from both sides with Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from bonegraph.geometry.reduce.rigid_transform import apply_transform, compose, from_rotation_translation
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


@dataclass(frozen=True)
class BrokenBone:
    fixed: tuple[np.ndarray, np.ndarray]       # lower part (V, F), in place
    moving: tuple[np.ndarray, np.ndarray]      # upper part (V, F), displaced by ``pose``
    pose: np.ndarray                           # (4, 4) displacement; its inverse reduces ``moving``
    fracture_vertices: np.ndarray              # (k, 3) mm: moving's fracture surface, in place
    fixed_landmarks: dict[str, np.ndarray]     # label -> (3,) mm (noisy)
    moving_landmarks: dict[str, np.ndarray]    # label -> (3,) mm (noisy, displaced)


def _arrays(manifold) -> tuple[np.ndarray, np.ndarray]:
    mesh = manifold.to_mesh64()
    return np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy(), np.asarray(
        mesh.tri_verts, dtype=np.int32)


def shaft_cylinder() -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder 60 mm long, 12 mm in radius, edges ~1.2 mm (V, F): a bone shaft to break."""
    import manifold3d

    return _arrays(manifold3d.Manifold.cylinder(60.0, 12.0, 12.0, 96).refine_to_length(1.2))


def split_by_height_field(
    vertices: np.ndarray, faces: np.ndarray, z_cut: float, height, *, refine: int = 60
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(lower, upper) closed parts of the closed (V, F) cut by the surface ``z = z_cut + height(x, y)``
    (``height`` maps (k,) x and y mm to (k,) mm; the cutting block's top is refined ``refine`` times)."""
    import manifold3d

    bone = manifold3d.Manifold(manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint64)))
    lo, hi = vertices.min(axis=0) - 5.0, vertices.max(axis=0) + 5.0
    size = hi - lo

    def warp(p: np.ndarray) -> np.ndarray:
        p = p.copy()
        top = p[:, 2] > z_cut - 1e-6
        p[top, 2] += height(p[top, 0], p[top, 1])
        return p

    cutter = manifold3d.Manifold.cube([size[0], size[1], z_cut - lo[2]]).translate(
        lo.tolist()).refine(refine).warp_batch(warp)
    return _arrays(bone ^ cutter), _arrays(bone - cutter)


def break_bone(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    seed: int = 1,
    angles_deg: tuple[float, float, float] = (6.0, -4.0, 9.0),
    shift_mm: tuple[float, float, float] = (4.0, -3.0, 6.0),
    n_landmarks: int = 5,
    noise_mm: float = 1.0,
    refine: int = 60,
) -> BrokenBone:
    """Break (V (n, 3) mm, F (m, 3)) across the middle of its z extent; see the module doc."""
    lo, hi = vertices.min(axis=0) - 5.0, vertices.max(axis=0) + 5.0
    z_cut = 0.5 * (lo[2] + hi[2])

    def rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = x - lo[0], y - lo[1]
        return 3.0 * np.sin(x / 4.0) * np.cos(y / 5.0) + 1.5 * np.sin((x + y) / 2.5) + 0.06 * x

    fixed, upper = split_by_height_field(vertices, faces, z_cut, rough, refine=refine)
    on_fracture = np.abs(SurfaceQuery(*fixed).signed_distance(upper[0])) < 1e-4
    fracture = upper[0][on_fracture]
    centre = fracture.mean(axis=0)
    rotation = Rotation.from_euler("xyz", angles_deg, degrees=True).as_matrix()
    pose = compose(from_rotation_translation(np.eye(3), centre + np.asarray(shift_mm)),
                   from_rotation_translation(rotation, np.zeros(3)),
                   from_rotation_translation(np.eye(3), -centre))
    rng = np.random.default_rng(seed)
    picks = fracture[rng.choice(len(fracture), n_landmarks, replace=False)]
    labels = [f"L{i + 1}" for i in range(n_landmarks)]
    fixed_lm = picks + rng.normal(scale=noise_mm, size=picks.shape)
    moving_lm = apply_transform(pose, picks) + rng.normal(scale=noise_mm, size=picks.shape)
    return BrokenBone(
        fixed=fixed,
        moving=(apply_transform(pose, upper[0]), upper[1]),
        pose=pose,
        fracture_vertices=fracture,
        fixed_landmarks=dict(zip(labels, fixed_lm, strict=True)),
        moving_landmarks=dict(zip(labels, moving_lm, strict=True)),
    )


def fracture_tre_mm(estimate: np.ndarray, case: BrokenBone) -> float:
    """RMS target registration error (mm) of ``estimate`` (4, 4) on moving's fracture surface."""
    displaced = apply_transform(case.pose, case.fracture_vertices)
    error = apply_transform(estimate, displaced) - case.fracture_vertices
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
