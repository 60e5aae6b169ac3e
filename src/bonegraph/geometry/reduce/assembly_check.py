"""geometry/reduce/assembly_check.py — rescore every placed fragment once all are in place; flag what no longer fits.

A fragment is matched onto the fragments placed before it; those placed after it may sink into it
or rest where it was meant to. So once every fragment has its pose, each one (the reference
aside) is scored again (``pose_score``) against the whole fracture surfaces and solids of all the
others: contact fraction over the smaller of its fracture area and theirs, minus the share of its
probes inside any of them. Its pose is flagged ambiguous when this final score is below
``min_score``, or when its penetration fraction has grown by more than ``margin`` since its match
(a later fragment sinks into it: one of the two is out of place).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bonegraph.geometry.reduce.contact_icp import ContactSamples
from bonegraph.geometry.reduce.placed_union import placed_union
from bonegraph.geometry.reduce.surface_match import MatchOptions, free_target, pose_score


def final_score(name: str, pose: np.ndarray, samples: ContactSamples, others: dict[str, np.ndarray],
                meshes: dict[str, tuple[np.ndarray, np.ndarray]], masks: dict[str, np.ndarray],
                options: MatchOptions) -> tuple[float, float, float]:
    """(score, contact fraction, penetration fraction) of fragment ``name`` at ``pose`` (4, 4) against
    the ``others`` (name -> pose) with all their fracture faces ``masks``."""
    union = placed_union(meshes, others, masks)
    if not union.free.any() or len(samples.points) == 0:
        return 0.0, 0.0, 0.0
    target, area = free_target(union)
    return pose_score(samples, pose, target, area, options)


def checked_steps(steps: list, meshes: dict[str, tuple[np.ndarray, np.ndarray]], masks: dict[str, np.ndarray],
                  samples: dict[str, ContactSamples], reference: str, options: MatchOptions) -> list:
    """The ``steps`` (``assembly.PlacedFragment``) with their ``final_score`` set, and their match
    flagged ambiguous where the final score says so (see the module doc)."""
    poses = {reference: np.eye(4)} | {step.name: step.matrix for step in steps}
    checked = []
    for step in steps:
        match = step.match
        if match.method == "none":
            checked.append(step)
            continue
        others = {name: pose for name, pose in poses.items() if name != step.name}
        score, _, penetration = final_score(step.name, step.matrix, samples[step.name], others, meshes, masks,
                                            options)
        reason = match.reason
        if not reason and penetration > match.penetration_fraction + options.margin:
            reason = (f"with every fragment in place {penetration:.0%} of its probes are inside the others "
                      f"(score {match.score:.2f} -> {score:.2f})")
        elif not reason and score < options.min_score:
            reason = f"with every fragment in place its score is {score:.2f} < min_score {options.min_score}"
        checked.append(replace(step, final_score=score, match=replace(match, ambiguous=bool(reason), reason=reason)))
    return checked
