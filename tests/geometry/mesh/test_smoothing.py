"""Sparse Laplacian / Taubin / HC smoothing: noise reduction, volume behaviour, exact masks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from bonegraph.geometry.mesh import smoothing, topology


@pytest.fixture(scope="module")
def noisy_sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    vertices, faces = np.asarray(s.vertices), np.asarray(s.faces)
    radial = np.random.default_rng(7).normal(0.0, 0.3, (len(vertices), 1))
    return vertices + vertices / 20.0 * radial, faces


def roughness(vertices):
    return float(np.std(np.linalg.norm(vertices, axis=1)))


@pytest.mark.parametrize("variant", ["laplacian", "taubin", "hc"])
def test_every_variant_reduces_noise(noisy_sphere, variant):
    vertices, faces = noisy_sphere
    out = smoothing.SMOOTHERS[variant](vertices, faces, 10)
    assert roughness(out) < 0.5 * roughness(vertices)


def test_hc_keeps_volume_within_half_percent_and_laplacian_shrinks(noisy_sphere):
    vertices, faces = noisy_sphere
    before = topology.signed_volume(vertices, faces)
    hc = topology.signed_volume(smoothing.hc_smooth(vertices, faces, 10), faces)
    taubin = topology.signed_volume(smoothing.taubin_smooth(vertices, faces, 10), faces)
    lap = topology.signed_volume(smoothing.laplacian_smooth(vertices, faces, 10), faces)
    assert abs(hc / before - 1) < 0.005
    assert abs(taubin / before - 1) < 0.01
    assert lap / before < 0.95


@pytest.mark.parametrize("variant", ["laplacian", "taubin", "hc"])
def test_vertices_outside_mask_never_move(noisy_sphere, variant):
    vertices, faces = noisy_sphere
    mask = vertices[:, 2] > 5.0
    out = smoothing.SMOOTHERS[variant](vertices, faces, 10, mask=mask)
    assert np.array_equal(out[~mask], vertices[~mask])
    assert np.all(np.linalg.norm(out[mask] - vertices[mask], axis=1).max() > 0.05)


def test_operator_identity_rows_outside_mask_and_rim_neighbours_only():
    grid = trimesh.creation.box().subdivide().subdivide()
    vertices, faces = np.asarray(grid.vertices), np.asarray(grid.faces)
    keep = vertices[faces].mean(axis=1)[:, 2] < 0.49  # open the top: a rim around z = 0.5
    open_faces = faces[keep]
    operator = smoothing.umbrella_operator(open_faces, len(vertices))
    rim = np.unique(topology.edge_topology(open_faces).boundary_edges)
    flat = smoothing.laplacian_smooth(vertices, open_faces, 5)
    # rim vertices average rim neighbours only, so the planar rim stays in its plane
    assert np.allclose(flat[rim, 2], vertices[rim, 2])
    assert np.allclose(operator.sum(axis=1), 1.0)
    mask = np.zeros(len(vertices), dtype=bool)
    masked = smoothing.umbrella_operator(open_faces, len(vertices), mask)
    assert (masked != sp.identity(len(vertices), format="csr")).nnz == 0


def test_displacement_summary():
    before = np.zeros((4, 3))
    after = before.copy()
    after[0, 0] = 3.0
    after[1, 1] = 4.0
    summary = smoothing.displacement_summary(before, after)
    assert summary["displacement_max_mm"] == 4.0
    assert summary["displacement_rms_mm"] == pytest.approx(np.sqrt(25 / 4))
    assert summary["moved_vertices"] == 2


def test_bad_mask_shape_rejected(noisy_sphere):
    vertices, faces = noisy_sphere
    with pytest.raises(ValueError, match="mask"):
        smoothing.hc_smooth(vertices, faces, 1, mask=np.ones(3, dtype=bool))


def test_limit_displacement_caps_every_vertex():
    before = np.zeros((3, 3))
    after = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    limited = smoothing.limit_displacement(before, after, 1.0)
    assert np.allclose(limited[0], [0.6, 0.8, 0.0])
    assert np.array_equal(limited[1:], after[1:])


def test_restore_volume_after_laplacian_shrink(noisy_sphere):
    vertices, faces = noisy_sphere
    target = topology.signed_volume(vertices, faces)
    shrunk = smoothing.laplacian_smooth(vertices, faces, 10)
    assert topology.signed_volume(shrunk, faces) < 0.95 * target
    restored = smoothing.restore_volume(shrunk, faces, target)
    assert topology.signed_volume(restored, faces) == pytest.approx(target, rel=1e-6)
    mask = vertices[:, 2] > 0
    partial = smoothing.restore_volume(shrunk, faces, target, mask)
    assert np.array_equal(partial[~mask], shrunk[~mask])
    assert topology.signed_volume(partial, faces) == pytest.approx(target, rel=1e-4)


def test_new_self_intersections_are_reverted():
    from bonegraph.geometry.mesh.self_intersections import self_intersecting_faces

    outer = trimesh.creation.icosphere(subdivisions=3, radius=10.2)
    inner = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    vertices = np.vstack([outer.vertices, inner.vertices])
    faces = np.vstack([outer.faces, inner.faces + len(outer.vertices)])
    mask = np.arange(len(vertices)) < len(outer.vertices)  # only the outer shell shrinks onto the inner
    shrunk = smoothing.laplacian_smooth(vertices, faces, 2, mask=mask)  # some of it crosses the inner one
    assert len(self_intersecting_faces(vertices, faces)) == 0
    assert len(self_intersecting_faces(shrunk, faces)) > 0
    fixed, reverted, left = smoothing.revert_new_self_intersections(vertices, shrunk, faces)
    assert left == 0 and reverted > 0
    assert len(self_intersecting_faces(fixed, faces)) == 0
    moved = np.linalg.norm(fixed - vertices, axis=1) > 0
    assert np.array_equal(fixed[moved], shrunk[moved])  # vertices kept smoothed are untouched
