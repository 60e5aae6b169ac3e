"""geometry/reduce/trusted_poses.py — which matched poses to apply: a doubtful match never moves a fragment.

A flagged match (ambiguous: a poor score, or a second pose fitting as well) is not applied: the
fragment keeps its input pose (where the scan or the landmarks put it). A match that rests on a
fragment kept so is not applied either, since its pose only holds relative to the pose that was
refused. What each match would have moved its fragment by is reported either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.assembly import PlacedFragment
from bonegraph.geometry.reduce.icp import pose_change


@dataclass(frozen=True)
class Decision:
    """``step`` and the ``matrix`` (4, 4) applied to it: the match's pose, or the identity when ``kept``
    (``why``: the reason); ``change_rms_mm`` / ``change_rotation_deg`` what the match's pose moves the
    fragment's vertices by."""

    step: PlacedFragment
    matrix: np.ndarray
    kept: bool
    why: str
    change_rms_mm: float
    change_rotation_deg: float


def decide(steps: list[PlacedFragment], vertices: dict[str, np.ndarray]) -> list[Decision]:
    """One ``Decision`` per step of ``steps`` (in order; ``vertices``: name -> (n, 3) mm, input frame)."""
    kept: set[str] = set()
    decisions = []
    for step in steps:
        rests_on_kept = [name for name in step.onto.split("+") if name in kept]
        why = step.match.reason if step.match.ambiguous else (
            f"it rests on {', '.join(map(repr, rests_on_kept))}, kept at its input pose" if rests_on_kept else "")
        rms, _, angle = pose_change(np.eye(4), step.matrix, vertices[step.name])
        if why:
            kept.add(step.name)
        decisions.append(Decision(step, np.eye(4) if why else step.matrix, bool(why), why, rms, angle))
    return decisions
