"""The compiled nearest-face search against Open3D's, and on degenerate triangles."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.spatial.signed_distance import FEATURE_INSIDE, FaceGrid, SurfaceQuery
from overlap_cases import arrays


def _sphere():
    import manifold3d

    return arrays(manifold3d.Manifold.sphere(10.0, 48))


def test_grid_nearest_agrees_with_open3d_on_a_sphere():
    vertices, faces = _sphere()
    points = np.random.default_rng(3).uniform(-14.0, 14.0, size=(2000, 3))
    distance, face, _, closest = FaceGrid(vertices, faces, np.arange(len(faces))).nearest(points)
    expected = np.abs(SurfaceQuery(vertices, faces).signed_distance(points))
    np.testing.assert_allclose(distance, expected, atol=1e-4)  # Open3D answers in float32
    np.testing.assert_allclose(np.linalg.norm(points - closest, axis=1), distance, atol=1e-9)
    assert (face >= 0).all()


def test_a_radius_leaves_farther_points_unanswered():
    vertices, faces = _sphere()
    points = np.array([[0.0, 0.0, 10.5], [0.0, 0.0, 13.0]])
    distance, face, _, _ = FaceGrid(vertices, faces, np.arange(len(faces))).nearest(points, 1.0)
    assert distance[0] == pytest.approx(0.5, abs=0.05) and face[0] >= 0
    assert np.isinf(distance[1]) and face[1] == -1


def test_degenerate_triangles_answer_without_dividing_by_zero():
    # a unit right triangle, one with a zero-length edge and one with collinear corners
    vertices = np.array(
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 0.0, 0.0]]
    )
    faces = np.array([[0, 1, 2], [3, 3, 4], [3, 4, 5]])
    points = np.array([[0.25, 0.25, 1.0], [2.5, 0.0, 1.0], [3.5, 1.0, 0.0], [2.0, 0.0, -2.0]])
    distance, face, feature, closest = FaceGrid(vertices, faces, np.arange(3)).nearest(points)
    np.testing.assert_allclose(distance, [1.0, 1.0, 1.0, 2.0], atol=1e-12)
    assert face[0] == 0 and feature[0] == FEATURE_INSIDE
    assert set(face[1:]) <= {1, 2}
    np.testing.assert_allclose(closest[1:3], [[2.5, 0.0, 0.0], [3.5, 0.0, 0.0]], atol=1e-12)
