"""geometry/reduce/refine_from_pose.py — refine given coarse poses (from landmarks) by the fracture surfaces alone.

No global search: each fragment, in the given order after the first, starts at its coarse pose
and is refined by ``contact_icp`` (contact on the fracture surfaces, interpenetration
penalised) onto the fracture faces of the fragments refined before it, then scored as a match is
(``surface_match.pose_score``). A refinement scoring below ``min_score`` is not applied: the
landmarks win, the coarse pose is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.icp import pose_change
from bonegraph.geometry.reduce.placed_union import placed_union
from bonegraph.geometry.reduce.surface_match import (
    MatchOptions,
    contact_refined,
    fragment_samples,
    free_target,
    pose_score,
)


@dataclass(frozen=True)
class Refined:
    """Fragment ``name`` refined onto ``onto`` ("+"-joined): the ``matrix`` (4, 4) kept, the refinement's
    ``score`` / ``contact_fraction`` / ``penetration_fraction`` / ``rms_mm``, whether it was ``applied`` (else
    ``why`` not), and how far the refinement moves it from its coarse pose (``change_rms_mm``, ``change_deg``)."""

    name: str
    onto: str
    matrix: np.ndarray
    score: float
    contact_fraction: float
    penetration_fraction: float
    rms_mm: float
    applied: bool
    why: str
    change_rms_mm: float
    change_deg: float


def refine_from_poses(meshes: dict[str, tuple[np.ndarray, np.ndarray]], masks: dict[str, np.ndarray],
                      coarse: dict[str, np.ndarray], options: MatchOptions) -> list[Refined]:
    """One ``Refined`` per fragment of ``coarse`` (name -> (4, 4), in reduction order) after the first, which
    stays (``meshes``: name -> (V (n, 3) mm, F); ``masks``: name -> (m,) bool fracture faces)."""
    names = list(coarse)
    placed = {names[0]: coarse[names[0]]}
    out = []
    for name in names[1:]:
        union = placed_union(meshes, placed, masks)
        samples = fragment_samples(*meshes[name], masks[name])
        onto = "+".join(placed)
        if len(samples.points) < 3 or np.count_nonzero(union.free) < 3:
            out.append(Refined(name, onto, coarse[name], 0.0, 0.0, 0.0, float("nan"), False,
                               "too little fracture surface found", 0.0, 0.0))
            placed[name] = coarse[name]
            continue
        target, area = free_target(union)
        fit = contact_refined(samples, coarse[name], target, options)
        score, contact, penetration = pose_score(samples, fit.matrix, target, area, options)
        why = "" if score >= options.min_score else f"poor fit: score {score:.2f} < min_score {options.min_score}"
        rms, _, angle = pose_change(coarse[name], fit.matrix, meshes[name][0])
        matrix = coarse[name] if why else fit.matrix
        out.append(Refined(name, onto, matrix, score, contact, penetration, fit.rms_mm, not why, why, rms, angle))
        placed[name] = matrix
    return out
