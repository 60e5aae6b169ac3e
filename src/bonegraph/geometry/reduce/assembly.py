"""geometry/reduce/assembly.py — put several fragments back by their fracture surfaces, best match first.

The reference stays where it is. Every other fragment is matched (``surface_match``) onto each
fragment already placed; the pending fragment with the best-scoring match is placed next, by
that match, onto that one fragment, and the matches onto it are computed for the others; the
rest wait. Matches are computed once per (moving, placed) pair, so n fragments cost at most
n (n − 1) / 2 matches; before each choice they are rescored with their penetration into every
fragment placed so far (``against_all_placed``). Fracture surfaces are found once per fragment in its own frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.fracture_surface import fracture_faces
from bonegraph.geometry.reduce.rigid_transform import apply_transform
from bonegraph.geometry.reduce.surface_match import (
    MatchOptions,
    SurfaceMatch,
    against_all_placed,
    contact_target,
    fragment_samples,
    match_surfaces,
    unmatched,
)
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


@dataclass(frozen=True)
class FractureOptions:
    """``fracture_faces`` knobs (mm, mm²)."""

    radius_mm: float = 3.0
    roughness_mm: float = 0.12
    close_rings: int = 1
    min_area_mm2: float = 20.0


@dataclass(frozen=True)
class PlacedFragment:
    """One step of the reduction: ``name`` placed ``onto`` an earlier fragment by ``match``
    (``matrix`` (4, 4) is its pose in the reference's frame); ``fracture_faces`` found on it."""

    name: str
    onto: str
    matrix: np.ndarray
    match: SurfaceMatch
    fracture_faces: int


def placed_surface(meshes: dict[str, tuple[np.ndarray, np.ndarray]], poses: dict[str, np.ndarray]) -> SurfaceQuery:
    """One query on the surfaces of all ``meshes`` (name -> (V, F)) moved by their ``poses`` (4, 4)."""
    vertices = [apply_transform(poses[name], v) for name, (v, _) in meshes.items()]
    offsets = np.cumsum([0] + [len(v) for v in vertices])
    faces = [np.asarray(f, dtype=np.int64) + o for (_, f), o in zip(meshes.values(), offsets, strict=False)]
    return SurfaceQuery(np.concatenate(vertices), np.concatenate(faces))


def reduce_by_fracture_surfaces(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    reference: str,
    fracture: FractureOptions,
    options: MatchOptions,
) -> list[PlacedFragment]:
    """Reduction order and poses of every fragment but ``reference`` (``meshes``: name -> (V (n, 3) mm, F))."""
    masks = {name: fracture_faces(v, f, radius_mm=fracture.radius_mm, roughness_mm=fracture.roughness_mm,
                                  close_rings=fracture.close_rings, min_area_mm2=fracture.min_area_mm2)
             for name, (v, f) in meshes.items()}
    samples = {name: fragment_samples(*meshes[name], masks[name]) for name in meshes}
    poses = {reference: np.eye(4)}
    matches: dict[tuple[str, str], SurfaceMatch] = {}
    pending = [name for name in meshes if name != reference]
    steps = []
    new = reference
    while pending:
        for name in pending:
            matches[name, new] = unmatched()
        if masks[new].any():
            vertices, faces = meshes[new]
            target = contact_target(apply_transform(poses[new], vertices), faces, masks[new])
            fixed = samples[new]
            fixed_samples = (apply_transform(poses[new], fixed.points), fixed.normals @ poses[new][:3, :3].T)
            for name in pending:
                matches[name, new] = match_surfaces(samples[name], fixed_samples, float(fixed.areas.sum()),
                                                    target, options)
        if len(poses) > 1:
            placed = placed_surface({n: meshes[n] for n in poses}, poses)
            matches = {pair: against_all_placed(match, samples[pair[0]], placed, options)
                       for pair, match in matches.items()}
        name, onto = max(((m, p) for m in pending for p in poses),
                         key=lambda pair: (matches[pair].score, -pending.index(pair[0])))
        match = matches[name, onto]
        poses[name] = match.matrix
        steps.append(PlacedFragment(name, onto, poses[name], match, int(np.count_nonzero(masks[name]))))
        pending.remove(name)
        new = name
    return steps
