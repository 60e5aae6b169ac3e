"""Exact face-pair distances: segment and triangle kernels against dense sampling, and the
edges passing each other that vertex and midpoint samples miss."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.mesh.topology import directed_edges
from bonegraph.geometry.removal.clearance_projection import project_pair
from bonegraph.geometry.removal.overlap_check import pair_check
from bonegraph.geometry.removal.pair_setup import RemovalPair
from bonegraph.geometry.spatial.face_gaps import _pair_gaps, face_gaps, segment_segment
from bonegraph.geometry.spatial.kernel_arrays import coords, indices
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from overlap_cases import arrays


def dense_triangle(corners: np.ndarray, count: int = 40) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(0, 1, count), np.linspace(0, 1, count))
    keep = u + v <= 1.0
    u, v = u[keep], v[keep]
    return corners[0] + np.outer(u, corners[1] - corners[0]) + np.outer(v, corners[2] - corners[0])


def test_segment_distance_is_the_dense_minimum():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 401)
    for _ in range(300):
        p0, p1, q0, q1 = rng.normal(size=(4, 3))
        d2, s, u = segment_segment(p0, p1, q0, q1)
        dense = np.linalg.norm((p0 + np.outer(t, p1 - p0))[:, None] - (q0 + np.outer(t, q1 - q0))[None], axis=2)
        assert np.sqrt(d2) <= dense.min() + 1e-12
        assert dense.min() - np.sqrt(d2) < 5e-3
        closest = np.linalg.norm(p0 + s * (p1 - p0) - (q0 + u * (q1 - q0)))
        assert closest == pytest.approx(np.sqrt(d2), abs=1e-12)


def test_triangle_pair_distance_is_the_dense_minimum_and_says_where():
    rng = np.random.default_rng(11)
    vertices_a, vertices_b = rng.normal(size=(3 * 80, 3)), rng.normal(size=(3 * 80, 3)) + [0.5, 0.0, 0.0]
    faces = indices(np.arange(3 * 80).reshape(-1, 3))
    vertices_a, vertices_b = coords(vertices_a), coords(vertices_b)
    pairs = np.column_stack([np.arange(80), np.arange(80)])  # int64, as face_gaps passes them
    gap, direction, corners_a, corners_b = _pair_gaps(vertices_a, faces, vertices_b, faces, pairs, np.inf)
    crossing = 0
    for row in range(80):
        a, b = dense_triangle(vertices_a[faces[row]]), dense_triangle(vertices_b[faces[row]])
        dense = np.linalg.norm(a[:, None] - b[None], axis=2).min()
        assert gap[row] <= dense + 1e-12 and dense - gap[row] < 0.08
        crossing += gap[row] == 0.0
        if gap[row] > 0:
            assert np.linalg.norm(direction[row]) == pytest.approx(1.0)
            assert corners_a[row].any() and corners_b[row].any()
    assert 0 < crossing < 80  # random triangles: some cross, most do not
    culled, *_ = _pair_gaps(vertices_a, faces, vertices_b, faces, pairs, 0.05)
    assert np.all(culled[gap < 0.05] == gap[gap < 0.05]) and np.all(culled[gap >= 0.05] >= 0.05)


def crossed_edges(gap_mm: float = 0.1):
    """Two cubes turned 45 degrees, A's top edge along x under B's bottom edge along y, ``gap_mm``
    apart where they cross, 0.5 mm from an end and 1 mm from the midpoint of each."""
    import manifold3d

    a = manifold3d.Manifold.cube([2.0, 2.0, 2.0], True).rotate([45.0, 0.0, 0.0])
    b = manifold3d.Manifold.cube([2.0, 2.0, 2.0], True).rotate([0.0, 45.0, 0.0])
    top = np.sqrt(2.0)
    a = a.translate([-0.5, 0.0, -top])  # top edge: x in [-1.5, 0.5] at y = 0, z = 0
    b = b.translate([0.0, -0.5, top + gap_mm])  # bottom edge: y in [-1.5, 0.5] at x = 0, z = gap
    return (*arrays(a), *arrays(b))


def test_edges_passing_each_other_are_found_where_every_sample_is_farther():
    va, fa, vb, fb = crossed_edges(0.1)
    gaps = face_gaps(va, fa, vb, fb, 0.2)
    assert gaps.gap.min() == pytest.approx(0.1, abs=1e-9)
    assert pair_check(va, fa, vb, fb, 0.2)["min_surface_gap_mm"] == pytest.approx(0.1, abs=1e-6)
    for v, f, other in ((va, fa, SurfaceQuery(vb, fb)), (vb, fb, SurfaceQuery(va, fa))):
        edges = directed_edges(f)
        samples = np.vstack([v, 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])
        assert other.signed_distance(samples).min() > 0.3


def test_the_projection_clears_edges_passing_each_other():
    va, fa, vb, fb = crossed_edges(0.1)
    result = project_pair(RemovalPair(va, fa, vb, fb, 0.2, 0.5))
    assert result.converged
    assert pair_check(result.va, fa, result.vb, fb, 0.2)["min_surface_gap_mm"] >= 0.2 - 1e-6
