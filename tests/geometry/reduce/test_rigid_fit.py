"""Paired-point rigid fit (weighted Kabsch) and the 4×4 helpers it builds on."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bonegraph.errors import InputDataError
from bonegraph.geometry.reduce.rigid_fit import fit_rigid
from bonegraph.geometry.reduce.rigid_transform import (
    apply_transform,
    compose,
    from_rotation_translation,
    invert,
    itk_transform_text,
    parse_itk_transform_text,
)


def random_pose(seed: int, shift_mm: float = 50.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rotation = Rotation.random(random_state=seed).as_matrix()
    return from_rotation_translation(rotation, rng.uniform(-shift_mm, shift_mm, 3))


def spread_points(seed: int, k: int, scale_mm: float = 40.0) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=scale_mm, size=(k, 3)) + [120.0, -80.0, -600.0]


def test_exact_landmarks_recover_pose_to_1e9_mm():
    pose = random_pose(3)
    moving = spread_points(4, 3)
    fit = fit_rigid(moving, apply_transform(pose, moving))
    probe = spread_points(5, 1000)
    assert np.abs(apply_transform(fit.matrix, probe) - apply_transform(pose, probe)).max() < 1e-9
    assert fit.fre_rms_mm < 1e-9
    assert not fit.reflection


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(3, 40))
def test_random_rigid_transforms_are_recovered(seed, k):
    pose = random_pose(seed, shift_mm=500.0)
    moving = spread_points(seed + 1, k, scale_mm=30.0)
    weights = np.random.default_rng(seed).uniform(0.1, 10.0, k)
    fit = fit_rigid(moving, apply_transform(pose, moving), weights)
    np.testing.assert_allclose(fit.matrix, pose, atol=1e-9)
    assert np.linalg.det(fit.matrix[:3, :3]) == pytest.approx(1.0)


def test_noisy_landmarks_report_the_true_fre():
    rng = np.random.default_rng(7)
    pose = random_pose(8)
    moving = spread_points(9, 12)
    fixed = apply_transform(pose, moving) + rng.normal(scale=1.0, size=(12, 3))
    fit = fit_rigid(moving, fixed)
    residual = np.linalg.norm(apply_transform(fit.matrix, moving) - fixed, axis=1)
    np.testing.assert_allclose(fit.fre_mm, residual, atol=1e-12)
    assert fit.fre_rms_mm == pytest.approx(np.sqrt(np.mean(residual**2)))
    # FRE of a least-squares fit: E[FRE^2] = (1 - 6/(3k)) * 3 sigma^2 -> ~1.5 mm for k = 12
    assert 0.8 < fit.fre_rms_mm < 2.2
    # the least-squares pose beats the true pose on the landmarks themselves
    true_residual = np.linalg.norm(apply_transform(pose, moving) - fixed, axis=1)
    assert fit.fre_rms_mm <= np.sqrt(np.mean(true_residual**2))


def test_weights_pull_the_fit_towards_heavy_points():
    moving = spread_points(1, 6)
    fixed = moving.copy()
    fixed[0] += [3.0, 0.0, 0.0]
    light = fit_rigid(moving, fixed)
    heavy = fit_rigid(moving, fixed, np.array([100.0, 1, 1, 1, 1, 1]))
    assert heavy.fre_mm[0] < light.fre_mm[0]


def test_mirror_image_is_not_fitted_by_a_reflection_unless_allowed():
    moving = spread_points(2, 8)
    mirrored = moving * [-1.0, 1.0, 1.0]
    guarded = fit_rigid(moving, mirrored)
    assert np.linalg.det(guarded.matrix[:3, :3]) == pytest.approx(1.0)
    assert guarded.fre_rms_mm > 1.0
    free = fit_rigid(moving, mirrored, allow_reflection=True)
    assert free.reflection
    assert free.fre_rms_mm < 1e-9


@pytest.mark.parametrize(
    ("moving", "message", "named"),
    [
        (np.array([[0.0, 0, 0], [10, 0, 0]]), "too few", "L2"),
        (np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [35, 0, 0]]), "collinear", "L4"),
        (np.array([[1.0, 2, 3]] * 4), "collinear", "L4"),
        (np.array([[0.0, 0, 0], [10, 0, 0], [0, np.nan, 0]]), "NaN", "L3"),
    ],
)
def test_degenerate_input_names_fragment_and_points(moving, message, named):
    labels = [f"L{i + 1}" for i in range(len(moving))]
    with pytest.raises(InputDataError, match=message) as info:
        fit_rigid(moving, moving + 1.0, where="fragment 'distal' onto 'proximal'", labels=labels)
    text = str(info.value)
    assert "fragment 'distal'" in text and named in text and "\n" not in text


def test_invert_compose_and_itk_text_round_trip():
    a, b = random_pose(11), random_pose(12)
    np.testing.assert_allclose(compose(a, invert(a)), np.eye(4), atol=1e-12)
    points = spread_points(13, 5)
    np.testing.assert_allclose(
        apply_transform(compose(a, b), points), apply_transform(a, apply_transform(b, points)), atol=1e-9
    )
    text = itk_transform_text(a)
    assert text.startswith("#Insight Transform File V1.0\n#Transform 0\n")
    assert "Transform: AffineTransform_double_3_3\n" in text
    np.testing.assert_allclose(parse_itk_transform_text(text), a, atol=1e-12)


def test_itk_text_with_a_centre_of_rotation():
    # ITK: y = R (x - c) + t + c for the resampling transform; Slicer writes c = 0 for linear transforms
    rotation = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    text = (
        "#Insight Transform File V1.0\n#Transform 0\nTransform: AffineTransform_double_3_3\n"
        f"Parameters: {' '.join(map(str, rotation.ravel()))} 0 0 0\nFixedParameters: 10 0 0\n"
    )
    modelling = parse_itk_transform_text(text)
    resampled = apply_transform(invert(modelling), np.array([[10.0, 0, 0], [11.0, 0, 0]]))
    np.testing.assert_allclose(resampled, [[10.0, 0, 0], [10.0, 1.0, 0]], atol=1e-12)
