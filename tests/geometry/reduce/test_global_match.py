"""RANSAC over feature matches: inliers on a line (a sliver of fracture surface) give a pose, not an error."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.reduce.global_match import ransac_pose


def test_collinear_inliers_keep_the_triples_pose():
    source = np.stack([np.arange(10) * 3.0, np.zeros(10), np.zeros(10)], axis=1)  # 10 points on a line, 3 mm apart
    target = source + [5.0, -2.0, 1.0]
    matches = np.stack([np.arange(10), np.arange(10)], axis=1)
    pose, count = ransac_pose(source, target, matches, np.random.default_rng(0), draws=200, inlier_mm=0.5)
    assert count == 10
    np.testing.assert_allclose(source @ pose[:3, :3].T + pose[:3, 3], target, atol=1e-6)
