"""Reduction onto the mirrored contralateral bone: the plane found from the symmetry, fragments put back.

The "contralateral" template is the LHDL femur mirrored across a known oblique plane (60 mm off
its centroid, the normal 16° off the x axis), the femur itself cut rough into pieces, every
piece but the largest displaced by a seeded pose of up to 30 mm / 45°.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonegraph.geometry.reduce.assembly import FractureOptions
from bonegraph.geometry.reduce.fracture_surface import fracture_faces
from bonegraph.geometry.reduce.mirror_reduction import MirrorOptions, reduce_by_mirrored_template
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation, rotation_angle_deg
from bonegraph.geometry.reduce.symmetry_plane import plane_angle_deg, plane_of, reflection
from bonegraph.geometry.reduce.template_fit import cortex_samples
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
from bench_reduce_auto import random_pose  # noqa: E402  (the bench's seeded displacement, up to 30 mm / 45°)

NORMAL = np.array([0.95, 0.2, 0.24]) / np.linalg.norm([0.95, 0.2, 0.24])


def test_plane_of_a_reflection_is_its_plane_and_a_leftover_turn_is_the_asymmetry():
    normal = np.array([0.3, -0.8, 0.52]) / np.linalg.norm([0.3, -0.8, 0.52])
    plane = plane_of(reflection(normal, -37.5), np.array([10.0, 4.0, -300.0]))
    assert plane_angle_deg(plane.normal, normal) < 1e-6 and plane.asymmetry_deg < 1e-6
    assert abs(plane.offset_mm * np.sign(plane.normal @ normal) + 37.5) < 1e-9
    turn = from_rotation_translation(Rotation.from_rotvec(np.radians(2.0) * normal).as_matrix(), np.zeros(3))
    turned = plane_of(turn @ reflection(normal, -37.5), np.zeros(3))  # a turn about n keeps the plane's normal
    assert plane_angle_deg(turned.normal, normal) < 1e-6 and abs(turned.asymmetry_deg - 2.0) < 1e-6
    with pytest.raises(ValueError, match="proper rotation"):
        plane_of(turn, np.zeros(3))


@pytest.fixture(scope="module")
def femur(shared_data):
    from bonegraph.io.meshes import read_stl

    path = shared_data / "staple_lhdl_ct_bones" / "femur_r.stl"
    vertices, faces = read_stl(path)
    offset = float(NORMAL @ vertices.mean(axis=0)) - 60.0
    return path, (vertices, faces), (apply_transform(reflection(NORMAL, offset), vertices), faces[:, ::-1]), offset


def pieces_of(path: Path, count: int) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import cut_bone, cut_bone_pieces

    if count == 2:
        va, fa, vb, fb, _, _ = cut_bone(path, None, 0, 35.0, None)
        return {"a": (va, fa), "b": (vb, fb)}
    return dict(zip("abc", cut_bone_pieces(path, (-40.0, 40.0), (30.0, 40.0), 1, None), strict=True))


def reduced(femur, count: int, seed: int):
    path, _, template, _ = femur
    parts = pieces_of(path, count)
    rng = np.random.default_rng(seed)
    poses = {name: random_pose(rng, v.mean(axis=0)) for name, (v, _) in parts.items() if name != "a"}
    meshes = {name: (apply_transform(poses[name], v), f) if name in poses else (v, f) for name, (v, f) in parts.items()}
    return parts, poses, meshes, reduce_by_mirrored_template(meshes, template, "a", FractureOptions(), MirrorOptions())


@pytest.fixture(scope="module")
def two_pieces(femur):
    return reduced(femur, 2, 5)


@pytest.mark.shared_data
def test_the_cortex_samples_leave_the_fracture_surface_out(femur):
    path, bone, _, _ = femur
    for vertices, faces in pieces_of(path, 2).values():
        samples = cortex_samples(vertices, faces, fracture_faces(vertices, faces), 2.0)
        off_bone = SurfaceQuery(*bone).distance(samples.points) > 1e-3  # on the cut, not the intact surface
        assert len(samples.points) > 5000 and off_bone.mean() < 0.01, off_bone.mean()


@pytest.mark.shared_data
def test_the_oblique_mirror_plane_is_recovered(femur, two_pieces):
    *_, offset = femur
    plane = two_pieces[3].plane
    assert plane_angle_deg(plane.normal, NORMAL) < 0.05
    assert abs(plane.offset_mm * np.sign(plane.normal @ NORMAL) - offset) < 0.05
    assert plane.asymmetry_deg < 0.05


def assert_back_in_place(parts, poses, meshes, result, tre_mm: float, angle_deg: float):
    assert [step.name for step in result.steps] == sorted(poses)  # each moved piece once, the reference stays
    for step in result.steps:
        error = apply_transform(step.matrix, meshes[step.name][0]) - parts[step.name][0]
        tre = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
        angle = rotation_angle_deg(step.matrix @ poses[step.name])
        assert tre < tre_mm and angle < angle_deg, (step.name, tre, angle)
        assert not step.match.ambiguous and step.final_score > 0.7, (step.name, step.match.reason, step.final_score)
        assert result.fits[step.name].score > 0.9  # the cortex lies on the mirrored template


@pytest.mark.shared_data
def test_two_femur_pieces_go_back_onto_the_mirrored_template(two_pieces):
    assert_back_in_place(*two_pieces, tre_mm=0.5, angle_deg=0.5)


@pytest.mark.shared_data
def test_three_femur_pieces_go_back_onto_the_mirrored_template(femur):
    assert_back_in_place(*reduced(femur, 3, 11), tre_mm=0.5, angle_deg=0.5)


@pytest.mark.shared_data
def test_two_runs_give_the_same_poses_bit_for_bit(femur, two_pieces):
    again = reduced(femur, 2, 5)[3]
    for first, second in zip(two_pieces[3].steps, again.steps, strict=True):
        assert np.array_equal(first.matrix, second.matrix) and first.match.score == second.match.score
    assert np.array_equal(two_pieces[3].mirror, again.mirror)


@pytest.mark.shared_data
def test_a_hip_bone_goes_back_onto_the_other_hip_bone_and_its_fracture_surface_corrects_the_template(shared_data):
    # the specimen's other hip bone as the template: a real contralateral side, not an exact mirror image
    from bonegraph.geometry.mesh.cleaning import submesh
    from bonegraph.geometry.mesh.topology import connected_components
    from bonegraph.io.meshes import read_stl

    path = shared_data / "staple_lhdl_ct_bones" / "pelvis_no_sacrum.stl"
    vertices, faces = read_stl(path)
    other = submesh(vertices, faces, connected_components(faces, len(vertices))[1] == 1)[:2]
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import cut_bone

    va, fa, vb, fb, _, _ = cut_bone(path, None, 0, 35.0, 0)
    parts = {"a": (va, fa), "b": (vb, fb)}
    reference, moved = sorted(parts, key=lambda name: -len(parts[name][1]))
    pose = random_pose(np.random.default_rng(4), parts[moved][0].mean(axis=0))
    meshes = {reference: parts[reference], moved: (apply_transform(pose, parts[moved][0]), parts[moved][1])}
    result = reduce_by_mirrored_template(meshes, other, reference, FractureOptions(), MirrorOptions())
    (step,) = result.steps

    def tre(matrix):
        return float(np.sqrt(np.mean(np.sum((apply_transform(matrix, meshes[moved][0]) - parts[moved][0]) ** 2,
                                            axis=1))))

    assert tre(result.template_poses[moved]) > 1.0  # the two sides differ: the template alone is mm off
    assert step.match.method == "template + contact icp" and tre(step.matrix) < 0.5, tre(step.matrix)
    assert not step.match.ambiguous and result.plane.asymmetry_deg > 0.5


@pytest.mark.shared_data
@pytest.mark.parametrize("input_pose", [True, False])
def test_a_piece_still_in_contact_as_scanned_keeps_its_pose_not_the_templates(femur, input_pose):
    """The template tilted 2° (the two sides differ): a piece the scan shows in place, its fracture surface
    mated, stays exactly there with the input pose; without it, it takes the template path's pose."""
    from bonegraph.geometry.reduce.surface_match import MatchOptions

    path, _, (vertices, faces), _ = femur
    tilt = from_rotation_translation(Rotation.from_rotvec(np.radians(2.0) * NORMAL[[1, 2, 0]]).as_matrix(),
                                     np.zeros(3))
    centre = vertices.mean(axis=0)
    tilted = (apply_transform(tilt, vertices - centre) + centre, faces)
    parts = pieces_of(path, 2)
    options = MirrorOptions(fracture=MatchOptions(input_pose=input_pose))
    (step,) = reduce_by_mirrored_template(parts, tilted, "a", FractureOptions(), options).steps
    if input_pose:
        assert step.match.method == "input pose" and not step.match.ambiguous, step.match
        assert np.array_equal(step.matrix, np.eye(4)) and step.match.score > 0.8
    else:
        assert step.match.method.startswith("template"), step.match
        assert not np.array_equal(step.matrix, np.eye(4))
