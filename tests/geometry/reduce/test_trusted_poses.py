"""A doubtful match never moves its fragment, nor one that rests on it; a sound one is applied."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.reduce.assembly import PlacedFragment
from bonegraph.geometry.reduce.rigid_transform import from_rotation_translation
from bonegraph.geometry.reduce.surface_match import SurfaceMatch
from bonegraph.geometry.reduce.trusted_poses import decide

TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z


def step(name: str, onto: str, matrix: np.ndarray, reason: str = "") -> PlacedFragment:
    match = SurfaceMatch(matrix, 0.9 if not reason else 0.1, 0.9, 0.0, 0.1, "ransac", float("nan"), 4, bool(reason),
                         reason)
    return PlacedFragment(name, onto, matrix, match, 500, match.score)


def test_a_flagged_match_keeps_the_input_pose_and_so_does_what_rests_on_it():
    square = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [-10.0, 0.0, 0.0], [0.0, -10.0, 0.0]])
    far = from_rotation_translation(TURN, [170.0, 0.0, 0.0])
    near = from_rotation_translation(np.eye(3), [0.0, 0.0, 2.0])
    steps = [step("b", "a", near), step("c", "a", far, "poor match: score 0.01 < min_score 0.5"),
             step("d", "c+a", near), step("e", "a+b", near)]
    decisions = decide(steps, dict.fromkeys("bcde", square))
    assert [d.kept for d in decisions] == [False, True, True, False]
    np.testing.assert_array_equal(decisions[1].matrix, np.eye(4))
    np.testing.assert_array_equal(decisions[2].matrix, np.eye(4))
    np.testing.assert_array_equal(decisions[3].matrix, near)
    assert decisions[1].why.startswith("poor match") and "'c'" in decisions[2].why
    # what the refused match would have done: the square's corners 10 mm out, turned 90 deg and sent 170 mm
    expected = np.sqrt(np.mean(np.sum((square @ TURN.T + [170.0, 0.0, 0.0] - square) ** 2, axis=1)))
    assert abs(decisions[1].change_rms_mm - expected) < 1e-9
    assert abs(decisions[1].change_rotation_deg - 90.0) < 1e-9
    assert abs(decisions[0].change_rms_mm - 2.0) < 1e-9 and decisions[0].change_rotation_deg < 1e-6
