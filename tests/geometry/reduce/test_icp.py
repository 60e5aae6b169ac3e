"""Fracture-zone ICP: a real femur broken along a rough surface, displaced, reduced back."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.errors import InputDataError
from bonegraph.geometry.reduce.icp import fracture_zones, pose_change, refine_pose
from bonegraph.geometry.reduce.rigid_fit import fit_rigid
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from bonegraph.io.meshes import read_stl
from fracture_cases import break_bone, fracture_tre_mm


@pytest.fixture(scope="module")
def broken_femur(shared_data):
    vertices, faces = read_stl(shared_data / "staple_lhdl_ct_bones" / "femur_r.stl")
    return break_bone(vertices, faces, noise_mm=1.0)


def coarse_fit(case):
    labels = sorted(case.moving_landmarks)
    moving = np.array([case.moving_landmarks[k] for k in labels])
    fixed = np.array([case.fixed_landmarks[k] for k in labels])
    return fit_rigid(moving, fixed, labels=labels)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("method", "kernel"),
    [("point_to_plane", "tukey"), ("point_to_plane", "huber"), ("point_to_point", "none")],
)
def test_icp_brings_fracture_tre_below_0_3_mm_from_noisy_landmarks(broken_femur, method, kernel):
    coarse = coarse_fit(broken_femur)
    coarse_tre = fracture_tre_mm(coarse.matrix, broken_femur)
    assert coarse.fre_rms_mm > 0.5 and coarse_tre > 0.5  # 1 mm landmark noise leaves a real error
    result, source, target = refine_pose(
        broken_femur.moving, coarse.matrix, broken_femur.fixed, zone_mm=3.0, method=method,
        kernel=kernel, kernel_scale_mm=1.0, max_distance_mm=3.0, iterations=100,
    )
    tre = fracture_tre_mm(result.matrix, broken_femur)
    assert tre < 0.3, (coarse_tre, tre)
    assert result.fitness > 0.9 and result.correspondences > 100
    rms, largest, angle = pose_change(coarse.matrix, result.matrix, broken_femur.moving[0])
    assert 0.0 < rms <= largest and angle < 10.0


@pytest.mark.shared_data
def test_zone_holds_the_fracture_surface_not_the_cortex(broken_femur):
    coarse = coarse_fit(broken_femur)
    source, target = fracture_zones(broken_femur.moving, coarse.matrix, broken_femur.fixed, zone_mm=3.0)
    # moved back by the true reduction, the moving zone samples lie on the fixed fragment's surface
    reduced = apply_transform(np.linalg.inv(broken_femur.pose), source.points)
    on_fixed = np.abs(SurfaceQuery(*broken_femur.fixed).signed_distance(reduced))
    assert np.mean(on_fixed < 0.05) > 0.95
    assert len(source.points) > 200 and len(target.points) > 200
    np.testing.assert_allclose(np.linalg.norm(source.normals, axis=1), 1.0)


def test_fragments_far_apart_keep_the_coarse_pose_and_say_so():
    import manifold3d

    mesh = manifold3d.Manifold.sphere(10.0, 64).to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int32)
    far = from_rotation_translation(np.eye(3), [50.0, 0.0, 0.0])
    result, source, target = refine_pose((vertices, faces), far, (vertices, faces), zone_mm=2.0)
    assert not result.fitted and result.correspondences == 0
    assert np.array_equal(result.matrix, far)  # the coarse pose, bit for bit
    assert len(source.points) == 0 and len(target.points) == 0
    near = from_rotation_translation(np.eye(3), [19.5, 0.0, 0.0])  # the spheres overlap by 0.5 mm
    result, source, _ = refine_pose((vertices, faces), near, (vertices, faces), zone_mm=2.0)
    assert result.fitted and len(source.points) >= 3


def test_broken_meshes_are_refused_before_any_compiled_code():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(InputDataError, match="moving mesh has NaN vertices or face indices out of range"):
        fracture_zones((vertices, np.array([[0, 1, 7]])), np.eye(4), (vertices, np.array([[0, 1, 2]])), 1.0)
    with pytest.raises(InputDataError, match="fixed mesh must have"):
        fracture_zones((vertices, np.array([[0, 1, 2]])), np.eye(4), (vertices, np.zeros((0, 3))), 1.0)


@pytest.mark.shared_data
def test_a_rerun_gives_the_same_pose_bit_for_bit(broken_femur):
    """Open3D's parallel sums differ from run to run (7 distinct poses in 8 runs, up to 6e-13,
    measured before the snap); the snapped pose repeats, so the cache keys downstream do too."""
    coarse = coarse_fit(broken_femur)
    poses = set()
    for _ in range(6):
        result, _, _ = refine_pose(broken_femur.moving, coarse.matrix, broken_femur.fixed, zone_mm=3.0)
        poses.add(result.matrix.tobytes())
    assert len(poses) == 1


def test_snapping_moves_a_pose_by_at_most_its_step_and_keeps_it_rigid():
    from scipy.spatial.transform import Rotation

    from bonegraph.geometry.reduce.rigid_transform import snapped

    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = from_rotation_translation(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-300, 300, 3))
        out = snapped(pose)
        assert np.allclose(out[:3, :3] @ out[:3, :3].T, np.eye(3), atol=1e-12)
        points = rng.uniform(-200, 200, (50, 3))
        assert np.abs(apply_transform(out, points) - apply_transform(pose, points)).max() < 1e-3
        assert np.array_equal(snapped(out), out)
