"""Reduction without landmarks: a cylinder cut by a rough surface, displaced by a known pose, put back."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.assembly import FractureOptions, reduce_by_fracture_surfaces
from bonegraph.geometry.reduce.fracture_surface import ROUGHNESS_MM, fracture_faces
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation, rotation_angle_deg
from bonegraph.geometry.reduce.surface_match import MatchOptions
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from fracture_cases import shaft_cylinder, split_by_height_field

DISPLACEMENT = from_rotation_translation(Rotation.from_rotvec([0.4, -0.5, 0.3]).as_matrix(), [20.0, -10.0, 8.0])


def rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.2 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.8 * np.sin((x + y) / 2.0) + 0.4 * np.cos(x / 1.3 - y / 1.7)


@pytest.fixture(scope="module")
def cylinder():
    return shaft_cylinder()


def broken(cylinder, height):
    lower, upper = split_by_height_field(*cylinder, 30.0, height, refine=80)
    return lower, upper, (apply_transform(DISPLACEMENT, upper[0]), upper[1])


@pytest.mark.parametrize(("roughness_mm", "min_recall"), [(0.1, 0.85), (ROUGHNESS_MM, 0.6)])
def test_fracture_faces_are_the_cut_not_the_cortex(cylinder, roughness_mm, min_recall):
    """At the matcher's 0.12 mm the smoother stretches of this cut are missed (recall 0.61), at 0.1 mm not."""
    _, upper, _ = broken(cylinder, rough)
    cut = SurfaceQuery(*cylinder).distance(upper[0][upper[1]].mean(axis=1)) > 1e-3
    found = fracture_faces(*upper, roughness_mm=roughness_mm)
    area = face_areas(*upper)
    precision = area[found & cut].sum() / area[found].sum()
    recall = area[found & cut].sum() / area[cut].sum()
    assert precision > 0.9 and recall > min_recall, (precision, recall)


def test_displaced_fragment_goes_back_within_0_05_mm(cylinder):
    lower, upper, moved = broken(cylinder, rough)
    (step,) = reduce_by_fracture_surfaces({"lower": lower, "upper": moved}, "lower", FractureOptions(),
                                          MatchOptions())
    error = apply_transform(step.matrix, moved[0]) - upper[0]
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.05
    assert rotation_angle_deg(step.matrix @ DISPLACEMENT) < 0.05
    assert step.onto == "lower" and not step.match.ambiguous and step.match.score > 0.8
    assert step.match.penetration_fraction < 0.01


def test_two_runs_give_the_same_pose_bit_for_bit(cylinder):
    lower, _, moved = broken(cylinder, rough)
    runs = [reduce_by_fracture_surfaces({"lower": lower, "upper": moved}, "lower", FractureOptions(),
                                        MatchOptions())[0] for _ in range(2)]
    assert np.array_equal(runs[0].matrix, runs[1].matrix)
    assert runs[0].match.score == runs[1].match.score


@pytest.mark.parametrize(
    ("height", "reason"),
    [(lambda x, y: 0.0 * x, "too little fracture surface"),  # a smooth saw cut: nothing rough to match
     (lambda x, y: 1.5 * np.sin(np.hypot(x, y) / 1.5), "poor match")],  # rings about the axis: no unique pose
)
def test_a_fragment_without_a_unique_fracture_match_is_flagged(cylinder, height, reason):
    lower, _, moved = broken(cylinder, height)
    (step,) = reduce_by_fracture_surfaces({"lower": lower, "upper": moved}, "lower", FractureOptions(),
                                          MatchOptions())
    assert step.match.ambiguous and reason in step.match.reason



def fine_rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Roughness at 1-5 mm wavelengths, ~0.6 mm amplitude (what a fracture surface shows at the 3 mm scale)."""
    return 0.6 * np.sin(x / 1.3) * np.cos(y / 1.7) + 0.4 * np.sin((x + 2.0 * y) / 1.1) + 0.3 * np.cos(x / 0.8 - y / 0.9)


def displaced_reduction(fixed, upper, displacement):
    (step,) = reduce_by_fracture_surfaces({"proximal": fixed, "distal": (apply_transform(displacement, upper[0]),
                                                                          upper[1])},
                                          "proximal", FractureOptions(), MatchOptions())
    error = apply_transform(step.matrix @ displacement, upper[0]) - upper[0]
    return step, float(np.sqrt(np.mean(np.sum(error**2, axis=1)))), rotation_angle_deg(step.matrix @ displacement)


@pytest.fixture(scope="module")
def lhdl_femur(shared_data):
    from bonegraph.io.meshes import read_stl

    return read_stl(shared_data / "staple_lhdl_ct_bones" / "femur_r.stl")


LARGE = from_rotation_translation(Rotation.from_rotvec([0.45, -0.4, 0.35]).as_matrix(), [18.0, -15.0, 20.0])


@pytest.mark.shared_data
def test_lhdl_femur_cut_rough_and_displaced_goes_back_within_0_5_mm(lhdl_femur):
    z_cut = 0.5 * (lhdl_femur[0][:, 2].min() + lhdl_femur[0][:, 2].max())
    fixed, upper = split_by_height_field(*lhdl_femur, z_cut, fine_rough, refine=120)
    step, tre, angle = displaced_reduction(fixed, upper, LARGE)
    assert tre < 0.5 and angle < 0.5, (tre, angle)
    assert not step.match.ambiguous and step.match.score > 0.7


@pytest.mark.shared_data
def test_lhdl_femur_cut_smooth_at_the_3_mm_scale_is_flagged_not_trusted(lhdl_femur):
    from fracture_cases import break_bone

    # break_bone's cut: 3 mm waves over 25 mm, smooth at the fit scale (median roughness 0.05 mm)
    case = break_bone(*lhdl_femur)
    upper = (apply_transform(np.linalg.inv(case.pose), case.moving[0]), case.moving[1])
    step, tre, _ = displaced_reduction(case.fixed, upper, LARGE)
    assert step.match.ambiguous, (tre, step.match.score)


def test_three_pieces_go_back_largest_first_then_best_match(cylinder):
    def other_rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 1.0 * np.cos(x / 2.3 + 1.0) * np.sin(y / 3.1) + 0.7 * np.sin((x - y) / 1.7) + 0.4 * np.sin(x / 1.1)

    bottom, rest = split_by_height_field(*cylinder, 18.0, rough, refine=80)
    middle, top = split_by_height_field(*rest, 38.0, other_rough, refine=80)
    second = from_rotation_translation(Rotation.from_rotvec([-0.3, 0.2, 0.6]).as_matrix(), [-12.0, 18.0, 5.0])
    moved = {"bottom": bottom, "middle": (apply_transform(DISPLACEMENT, middle[0]), middle[1]),
             "top": (apply_transform(second, top[0]), top[1])}
    steps = reduce_by_fracture_surfaces(moved, "bottom", FractureOptions(), MatchOptions())
    assert [(s.name, s.onto) for s in steps] == [("middle", "bottom"), ("top", "middle")]
    for step, truth in zip(steps, (middle, top), strict=True):
        error = apply_transform(step.matrix, moved[step.name][0]) - truth[0]
        assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.1 and not step.match.ambiguous


def third_rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (0.9 * np.sin(y / 2.1 - 0.5) * np.cos(x / 3.7) + 0.6 * np.cos((x + 2.0 * y) / 1.9)
            + 0.4 * np.sin(x / 1.2 + y / 1.5))


@pytest.fixture(scope="module")
def four_pieces(cylinder):
    """Four pieces of the cylinder (two short middle ones, 14 mm) cut by three unlike rough surfaces."""
    def other_rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 1.0 * np.cos(x / 2.3 + 1.0) * np.sin(y / 3.1) + 0.7 * np.sin((x - y) / 1.7) + 0.4 * np.sin(x / 1.1)

    bottom, rest = split_by_height_field(*cylinder, 16.0, rough, refine=80)
    lower, rest = split_by_height_field(*rest, 30.0, other_rough, refine=80)
    upper, top = split_by_height_field(*rest, 44.0, third_rough, refine=80)
    return {"bottom": bottom, "lower": lower, "upper": upper, "top": top}


def test_four_pieces_each_go_onto_a_fracture_surface_still_free(four_pieces):
    poses = {"lower": DISPLACEMENT,
             "upper": from_rotation_translation(Rotation.from_rotvec([-0.3, 0.2, 0.6]).as_matrix(), [-12.0, 18.0, 5.0]),
             "top": from_rotation_translation(Rotation.from_rotvec([0.5, 0.4, -0.2]).as_matrix(), [10.0, 14.0, -9.0])}
    moved = {name: (apply_transform(poses[name], v), f) if name in poses else (v, f)
             for name, (v, f) in four_pieces.items()}
    steps = reduce_by_fracture_surfaces(moved, "bottom", FractureOptions(), MatchOptions())
    assert {s.name: s.onto for s in steps} == {"lower": "bottom", "upper": "lower", "top": "upper"}
    for step in steps:
        error = apply_transform(step.matrix, moved[step.name][0]) - four_pieces[step.name][0]
        assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.1, step.name
        assert not step.match.ambiguous and step.final_score > 0.8, (step.name, step.final_score)


def test_a_later_fragment_sunk_into_an_earlier_one_flags_both_at_the_final_check(four_pieces):
    from bonegraph.geometry.reduce.assembly import PlacedFragment
    from bonegraph.geometry.reduce.assembly_check import checked_steps
    from bonegraph.geometry.reduce.surface_match import SurfaceMatch, fragment_samples

    pieces = four_pieces
    masks = {name: fracture_faces(*mesh) for name, mesh in pieces.items()}
    samples = {name: fragment_samples(*pieces[name], masks[name]) for name in pieces}
    sunk = from_rotation_translation(np.eye(3), [0.0, 0.0, -4.0])  # "top" 4 mm down into "upper"

    def step(name, matrix, onto):  # each scored 0.9 at its match, nothing inside what was placed before it
        match = SurfaceMatch(matrix, 0.9, 0.9, 0.0, 0.1, "ransac seed 0", float("nan"), 4, False, "")
        return PlacedFragment(name, onto, matrix, match, int(masks[name].sum()), 0.9)

    first = [step("lower", np.eye(4), "bottom"), step("upper", np.eye(4), "lower")]
    right = checked_steps([*first, step("top", np.eye(4), "upper")], pieces, masks, samples, "bottom",
                          MatchOptions())
    assert [s.match.ambiguous for s in right] == [False, False, False]
    assert min(s.final_score for s in right) > 0.8
    wrong = checked_steps([*first, step("top", sunk, "upper")], pieces, masks, samples, "bottom", MatchOptions())
    assert [s.match.ambiguous for s in wrong] == [False, True, True]
    assert "inside the others" in wrong[1].match.reason and wrong[2].final_score < 0.5


@pytest.mark.parametrize("first", ["top", "middle"])
def test_two_pieces_with_alike_cuts_are_told_apart_by_the_whole_assembly(cylinder, first):
    # both cuts are the same surface 20 mm apart: "top" fits the bottom's cut as well as "middle" does
    bottom, rest = split_by_height_field(*cylinder, 18.0, rough, refine=80)
    middle, top = split_by_height_field(*rest, 38.0, lambda x, y: rough(x, y), refine=80)
    truth = {"middle": middle, "top": top}
    poses = {"middle": DISPLACEMENT,
             "top": from_rotation_translation(Rotation.from_rotvec([-0.3, 0.2, 0.6]).as_matrix(), [-12.0, 18.0, 5.0])}
    order = [first, "top" if first == "middle" else "middle"]
    moved = {"bottom": bottom} | {name: (apply_transform(poses[name], truth[name][0]), truth[name][1])
                                  for name in order}
    steps = reduce_by_fracture_surfaces(moved, "bottom", FractureOptions(), MatchOptions())
    assert {s.name: s.onto for s in steps} == {"middle": "bottom", "top": "middle"}
    for step in steps:
        error = apply_transform(step.matrix, moved[step.name][0]) - truth[step.name][0]
        assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.1 and not step.match.ambiguous




AS_SCANNED = from_rotation_translation(Rotation.from_euler("x", 1.5, degrees=True).as_matrix(), [0.3, -0.2, 0.8])


@pytest.mark.parametrize("input_pose", [True, False])
def test_a_fragment_near_its_place_as_scanned_is_put_back_from_its_input_pose(cylinder, monkeypatch, input_pose):
    """The global search misleads (its only candidate is 40 mm off, as FracSegNet 002's was); the input
    pose, where the scan left the fragment 0.8 mm / 1.5 deg off its place, still puts it back."""
    import bonegraph.geometry.reduce.surface_match as surface_match
    from bonegraph.geometry.reduce.global_match import Candidate

    far = from_rotation_translation(Rotation.from_rotvec([0.0, 1.2, 0.0]).as_matrix(), [40.0, 0.0, 0.0])
    monkeypatch.setattr(surface_match, "global_candidates", lambda *_, **__: [Candidate(far, "ransac seed 0")])
    lower, upper = split_by_height_field(*cylinder, 30.0, rough, refine=80)
    scanned = (apply_transform(AS_SCANNED, upper[0]), upper[1])
    (step,) = reduce_by_fracture_surfaces({"lower": lower, "upper": scanned}, "lower", FractureOptions(),
                                          MatchOptions(input_pose=input_pose))
    error = apply_transform(step.matrix, scanned[0]) - upper[0]
    tre = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    if input_pose:
        assert step.match.method == "input pose refined" and not step.match.ambiguous, step.match
        assert tre < 0.05 and step.match.score > 0.8 and step.match.candidates == 3, (tre, step.match)
    else:
        assert step.match.ambiguous and "poor match" in step.match.reason, (tre, step.match)


def test_a_fragment_already_in_place_as_scanned_is_not_moved(cylinder):
    """Nothing scores more than margin above the input pose of a fragment in place: it stays exactly there."""
    lower, upper = split_by_height_field(*cylinder, 30.0, rough, refine=80)
    (step,) = reduce_by_fracture_surfaces({"lower": lower, "upper": upper}, "lower", FractureOptions(),
                                          MatchOptions(input_pose=True))
    assert step.match.method == "input pose" and not step.match.ambiguous, step.match
    assert np.array_equal(step.matrix, np.eye(4)) and step.match.score > 0.8
