"""geometry/reduce/surface_match.py — match one fragment's fracture surface onto another's: pose, score, doubt.

Each global candidate (``global_match``) is refined by ``contact_icp`` and scored at its refined
pose:

- *contact fraction*: the area of the moving fracture samples within ``contact_mm`` of the
  fixed fracture surface and facing it, over the smaller of the two fracture areas (1 when the
  smaller surface is covered);
- *penetration fraction*: the share of the moving probes deeper than ``contact_mm`` inside the
  fixed solid;
- **score** = contact fraction − penetration fraction (at most 1).

With ``input_pose`` the fragment's input pose is a candidate too, scored as it is and refined
(fragments meshed from one scan lie near their place, and a refinement can slide a flat contact
away from it). The best-scoring candidate wins, except that the input pose as it is is only left
for a pose scoring more than ``margin`` above it: the scan is evidence too, and a few per cent more
contact is not reason enough to turn a fragment by degrees. The match is *ambiguous* when its score is below
``min_score`` (too little fracture surface, or none that fits), or when a candidate whose pose
differs from the winner's by more than ``distinct_mm`` (RMS over the moving fracture samples)
scores within ``margin`` of it (a symmetric fragment: two poses fit as well).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import grow, vertex_adjacency
from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.contact_icp import ContactFit, ContactSamples, ContactTarget, refine_contact
from bonegraph.geometry.reduce.global_match import Candidate, global_candidates
from bonegraph.geometry.reduce.icp import face_samples
from bonegraph.geometry.reduce.rigid_transform import apply_transform
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

PROBE_RINGS = 3  # probes: the fracture surface's vertices and this many rings of cortex around it


@dataclass(frozen=True)
class MatchOptions:
    """Knobs of one match (mm unless said): see the module docs of ``global_match`` and ``contact_icp``."""

    voxel_mm: float = 1.5
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    draws: int = 20_000
    fgr: bool = False
    distances_mm: tuple[float, ...] = (4.0, 2.0, 1.0)
    iterations: int = 20
    facing_deg: float = 60.0
    penetration_weight: float = 1.0
    contact_mm: float = 0.5
    min_score: float = 0.5
    margin: float = 0.1
    distinct_mm: float = 2.0
    input_pose: bool = False


@dataclass(frozen=True)
class SurfaceMatch:
    """The winning pose ``matrix`` (4, 4) and its numbers; ``second_score`` is the best score of a
    distinct candidate (NaN: none), ``reason`` why the match is ``ambiguous`` ("" when it is not)."""

    matrix: np.ndarray
    score: float
    contact_fraction: float
    penetration_fraction: float
    rms_mm: float
    method: str
    second_score: float
    candidates: int
    ambiguous: bool
    reason: str


def unmatched() -> SurfaceMatch:
    """The match of a pair with (almost) no fracture surface found: identity pose, ambiguous."""
    return SurfaceMatch(np.eye(4), 0.0, 0.0, 0.0, float("nan"), "none", float("nan"), 0, True,
                        "too little fracture surface found")


def fragment_samples(vertices: np.ndarray, faces: np.ndarray, fracture: np.ndarray) -> ContactSamples:
    """Fracture samples of (``vertices`` (n, 3) mm, ``faces`` (m, 3)) for the ``fracture`` (m,) bool faces."""
    faces = np.asarray(faces, dtype=np.int64)
    points, normals, valid = face_samples(vertices, faces[fracture])
    corners = np.asarray(vertices)[faces[fracture]]
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    on_surface = np.zeros(len(vertices), dtype=bool)
    on_surface[faces[fracture].ravel()] = True
    probes = grow(on_surface, vertex_adjacency(faces, len(vertices)), PROBE_RINGS)
    return ContactSamples(points[valid], normals[valid], areas[valid], np.asarray(vertices)[probes])


def contact_target(vertices: np.ndarray, faces: np.ndarray, fracture: np.ndarray) -> ContactTarget:
    """Queries on the fixed side: its ``fracture`` (m,) bool faces, and its whole closed surface."""
    return ContactTarget(SurfaceQuery(vertices, np.asarray(faces)[fracture]), SurfaceQuery(vertices, faces))


def free_target(union) -> tuple[ContactTarget, float]:
    """The queries on the free fracture faces of ``union`` (``placed_union.PlacedUnion``) and their area (mm²)."""
    area = float(face_areas(union.vertices, union.faces[union.free]).sum())
    return contact_target(union.vertices, union.faces, union.free), area


def contact_refined(samples: ContactSamples, start: np.ndarray, target: ContactTarget, options: MatchOptions):
    """``contact_icp.refine_contact`` of ``samples`` from ``start`` (4, 4) onto ``target`` with ``options``' knobs."""
    return refine_contact(samples, start, target, distances_mm=options.distances_mm, iterations=options.iterations,
                          facing_deg=options.facing_deg, penetration_weight=options.penetration_weight)


def pose_score(samples: ContactSamples, pose: np.ndarray, target: ContactTarget, fixed_area_mm2: float,
               options: MatchOptions) -> tuple[float, float, float]:
    """(score, contact fraction, penetration fraction) of ``samples`` placed by ``pose`` (4, 4)."""
    points = apply_transform(pose, samples.points)
    normals = samples.normals @ pose[:3, :3].T
    closest, _, target_normals = target.fracture.closest_points(points)
    near = np.linalg.norm(points - closest, axis=1) <= options.contact_mm
    facing = np.einsum("ij,ij->i", normals, target_normals) <= -np.cos(np.radians(options.facing_deg))
    contact = samples.areas[near & facing].sum() / max(min(samples.areas.sum(), fixed_area_mm2), 1e-12)
    depth = target.solid.signed_distance(apply_transform(pose, samples.probes))
    penetration = float(np.mean(depth < -options.contact_mm)) if len(depth) else 0.0
    return float(contact) - penetration, float(contact), penetration


def match_surfaces(
    samples: ContactSamples,
    fixed_samples: tuple[np.ndarray, np.ndarray],
    fixed_area_mm2: float,
    target: ContactTarget,
    options: MatchOptions,
) -> SurfaceMatch:
    """Best pose of the moving ``samples`` onto the fixed fracture surface (``fixed_samples``:
    points (k, 3) mm, normals (k, 3); ``fixed_area_mm2`` its area; ``target`` its queries)."""
    if len(samples.points) < 3 or len(fixed_samples[0]) < 3:
        return unmatched()
    candidates = global_candidates((samples.points, samples.normals), fixed_samples, voxel_mm=options.voxel_mm,
                                   seeds=options.seeds, draws=options.draws, fgr=options.fgr)
    if options.input_pose:
        candidates = [Candidate(np.eye(4), "input pose refined"), *candidates]
    refined = []
    for candidate in candidates:
        fit = contact_refined(samples, candidate.matrix, target, options)
        refined.append((pose_score(samples, fit.matrix, target, fixed_area_mm2, options), fit, candidate.method))
    if options.input_pose:
        as_input = ContactFit(np.eye(4), float("nan"), 0, 0)
        refined.append((pose_score(samples, as_input.matrix, target, fixed_area_mm2, options), as_input, "input pose"))
    bonus = [options.margin if method == "input pose" else 0.0 for _, _, method in refined]
    order = sorted(range(len(refined)), key=lambda i: (-(refined[i][0][0] + bonus[i]), i))
    (score, contact, penetration), fit, method = refined[order[0]]
    best_points = apply_transform(fit.matrix, samples.points)
    second = float("nan")
    for i in order[1:]:
        apart = apply_transform(refined[i][1].matrix, samples.points) - best_points
        if np.sqrt(np.mean(np.sum(apart**2, axis=1))) > options.distinct_mm:
            second = refined[i][0][0]
            break
    reason = ""
    if score < options.min_score:
        reason = f"poor match: score {score:.2f} < min_score {options.min_score}"
    elif second >= score - options.margin:
        reason = (f"two poses more than {options.distinct_mm} mm apart fit about as well "
                  f"(scores {score:.2f} and {second:.2f}): a symmetric fracture surface")
    return SurfaceMatch(fit.matrix, score, contact, penetration, fit.rms_mm, method, second,
                        len(refined), bool(reason), reason)
