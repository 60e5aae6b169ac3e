"""geometry/reduce/assembly.py — put several fragments back by their fracture surfaces, best match first.

The reference stays where it is. At each step every pending fragment is matched
(``surface_match``) onto the union of the *free* fracture surfaces of all the fragments placed
so far, its penetration counted against all of their solids; the pending fragment whose match
scores best is placed next. A fracture face stops being free once a placed fragment's surface
lies within ``TAKEN_MM`` of it: placing a fragment takes the faces where it rests, on itself
and on the fragments it touches (free patches left under ``min_area_mm2`` are dropped too), so a
fracture surface mated once is not offered to the next fragment. n fragments cost
n (n − 1) / 2 matches. Fracture surfaces are found once per fragment in its own frame; at the end
every placed fragment is rescored against all the others (``assembly_check``). When that flags a
pose, the reduction is redone with each step's runner-up placed instead of its winner, and the
assembly with the highest sum of final scores is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.assembly_check import checked_steps
from bonegraph.geometry.reduce.fracture_surface import ROUGHNESS_MM, fracture_faces, large_regions
from bonegraph.geometry.reduce.icp import face_samples
from bonegraph.geometry.reduce.placed_union import PlacedUnion, placed_union
from bonegraph.geometry.reduce.rigid_transform import apply_transform
from bonegraph.geometry.reduce.surface_match import (
    MatchOptions,
    SurfaceMatch,
    contact_target,
    fragment_samples,
    match_surfaces,
    unmatched,
)
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

TAKEN_MM = 1.0  # a fracture face this close to a placed fragment's surface rests on it (mm)


@dataclass(frozen=True)
class FractureOptions:
    """``fracture_faces`` knobs (mm, mm²)."""

    radius_mm: float = 3.0
    roughness_mm: float = ROUGHNESS_MM
    close_rings: int = 1
    min_area_mm2: float = 20.0

    def faces(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(m,) bool: the rough fracture faces of (``vertices`` (n, 3) mm, ``faces`` (m, 3)) by these knobs."""
        return fracture_faces(vertices, faces, radius_mm=self.radius_mm, roughness_mm=self.roughness_mm,
                              close_rings=self.close_rings, min_area_mm2=self.min_area_mm2)


@dataclass(frozen=True)
class PlacedFragment:
    """One step of the reduction: ``name`` placed ``onto`` earlier fragments ("+"-joined, most contact
    first) by ``match`` (``matrix`` (4, 4) is its pose in the reference's frame); ``fracture_faces``
    found on it; ``final_score`` its score against all the other fragments once every one is placed."""

    name: str
    onto: str
    matrix: np.ndarray
    match: SurfaceMatch
    fracture_faces: int
    final_score: float


def match_onto_placed(samples, union: PlacedUnion, options: MatchOptions) -> tuple[SurfaceMatch, str]:
    """Best pose of the moving fracture ``samples`` onto the free fracture surfaces of ``union``, and
    the names of the placed fragments it rests on ("+"-joined, most contact area first)."""
    if not union.free.any():
        return unmatched(), ""
    points, normals, valid = face_samples(union.vertices, union.faces[union.free])
    area = float(face_areas(union.vertices, union.faces[union.free])[valid].sum())
    target = contact_target(union.vertices, union.faces, union.free)
    match = match_surfaces(samples, (points[valid], normals[valid]), area, target, options)
    if match.method == "none":
        return match, ""
    return match, resting_on(samples, match.matrix, union, target)


def resting_on(samples, pose: np.ndarray, union: PlacedUnion, target) -> str:
    """Names of the placed fragments of ``union`` that the fracture ``samples`` placed by ``pose`` (4, 4)
    rest on ("+"-joined, most contact area first; ``target``: the queries of union's free faces)."""
    placed = apply_transform(pose, samples.points)
    closest, face_ids, _ = target.fracture.closest_points(placed)
    near = np.linalg.norm(placed - closest, axis=1) <= TAKEN_MM
    owners = union.owner[np.flatnonzero(union.free)[face_ids[near]]]
    contact = np.bincount(owners, weights=samples.areas[near], minlength=len(union.names))
    return "+".join(union.names[i] for i in np.argsort(-contact, kind="stable") if contact[i] > 0)


def taken_faces(vertices: np.ndarray, faces: np.ndarray, candidates: np.ndarray, other: SurfaceQuery) -> np.ndarray:
    """(m,) bool: the ``candidates`` (m,) faces of (``vertices`` placed (n, 3) mm, ``faces``) whose
    centroid lies within ``TAKEN_MM`` of the ``other`` surface."""
    taken = np.zeros(len(faces), dtype=bool)
    ids = np.flatnonzero(candidates)
    taken[ids] = other.distance(np.asarray(vertices)[np.asarray(faces)[ids]].mean(axis=1)) <= TAKEN_MM
    return taken


@dataclass(frozen=True)
class Fragments:
    """What the search keeps fixed: ``meshes`` (name -> (V (n, 3) mm, F)) in their own frames, their
    fracture faces ``masks``, match ``samples``, face ``areas`` (mm²), and the knobs."""

    meshes: dict[str, tuple[np.ndarray, np.ndarray]]
    masks: dict[str, np.ndarray]
    samples: dict
    areas: dict[str, np.ndarray]
    fracture: FractureOptions
    options: MatchOptions


@dataclass(frozen=True)
class Assembly:
    """A reduction under way: ``poses`` (name -> (4, 4)) and ``free`` fracture faces of the fragments
    placed, the ``steps`` that placed them."""

    poses: dict[str, np.ndarray]
    free: dict[str, np.ndarray]
    steps: tuple[PlacedFragment, ...]


def ranked_matches(fragments: Fragments, assembly: Assembly) -> list[tuple[str, SurfaceMatch, str]]:
    """(name, match, onto) of every pending fragment onto the free fracture surfaces placed, best first."""
    pending = [name for name in fragments.meshes if name not in assembly.poses]
    union = placed_union(fragments.meshes, assembly.poses, assembly.free)
    matches = [(name, *match_onto_placed(fragments.samples[name], union, fragments.options)) for name in pending]
    return sorted(matches, key=lambda m: -m[1].score)  # stable: ties keep the fragments' order


def with_placed(fragments: Fragments, assembly: Assembly, name: str, match: SurfaceMatch, onto: str) -> Assembly:
    """``assembly`` with ``name`` placed by ``match``: the fracture faces where it rests taken, on it and on
    the fragments it touches."""
    meshes, masks = fragments.meshes, fragments.masks
    vertices, faces = apply_transform(match.matrix, meshes[name][0]), meshes[name][1]
    union = placed_union(meshes, assembly.poses, assembly.free)
    moved = SurfaceQuery(vertices, faces)
    free = dict(assembly.free)
    free[name] = masks[name] & ~taken_faces(vertices, faces, masks[name], SurfaceQuery(union.vertices, union.faces))
    for other in union.names:
        other_vertices = apply_transform(assembly.poses[other], meshes[other][0])
        free[other] = free[other] & ~taken_faces(other_vertices, meshes[other][1], free[other], moved)
    for other in (name, *union.names):
        free[other] = large_regions(meshes[other][1], free[other], fragments.areas[other],
                                    fragments.fracture.min_area_mm2)
    step = PlacedFragment(name, onto, match.matrix, match, int(np.count_nonzero(masks[name])), match.score)
    return Assembly(assembly.poses | {name: match.matrix}, free, (*assembly.steps, step))


def greedy_from(fragments: Fragments, assembly: Assembly, ranked: list | None = None
                ) -> tuple[Assembly, list[tuple[Assembly, list]]]:
    """``assembly`` completed best match first (``ranked``: the matches at ``assembly``, if known), and the
    (assembly, ranked matches) met on the way."""
    path = []
    while len(assembly.poses) < len(fragments.meshes):
        ranked = ranked if ranked is not None else ranked_matches(fragments, assembly)
        path.append((assembly, ranked))
        assembly = with_placed(fragments, assembly, *ranked[0])
        ranked = None
    return assembly, path


def reduce_by_fracture_surfaces(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    reference: str,
    fracture: FractureOptions,
    options: MatchOptions,
    masks: dict[str, np.ndarray] | None = None,
) -> list[PlacedFragment]:
    """Reduction order and poses of every fragment but ``reference`` (``meshes``: name -> (V (n, 3) mm, F);
    ``masks``: name -> (m,) bool fracture faces found otherwise, e.g. from the CT; None: by roughness).

    Best match first; when the final check flags a pose, each step's runner-up is tried in its place
    (the rest best first again) and the assembly with the highest sum of final scores is kept."""
    if masks is None:
        masks = {name: fracture.faces(v, f) for name, (v, f) in meshes.items()}
    fragments = Fragments(meshes, masks, {name: fragment_samples(*meshes[name], masks[name]) for name in meshes},
                          {name: face_areas(*meshes[name]) for name in meshes}, fracture, options)
    start = Assembly({reference: np.eye(4)}, dict(masks), ())

    def checked(assembly: Assembly) -> list[PlacedFragment]:
        return checked_steps(list(assembly.steps), meshes, masks, fragments.samples, reference, options)

    def total(steps: list[PlacedFragment]) -> float:
        return sum(step.final_score for step in steps)

    done, path = greedy_from(fragments, start)
    best = checked(done)
    if not any(step.match.ambiguous for step in best):
        return best
    for assembly, ranked in path:
        if len(ranked) < 2 or ranked[1][1].method == "none":
            continue
        tried = checked(greedy_from(fragments, with_placed(fragments, assembly, *ranked[1]))[0])
        if total(tried) > total(best):
            best = tried
    return best
