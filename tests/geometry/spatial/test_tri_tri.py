"""Devillers–Guigue triangle pair test: known configurations and an exact rational reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bonegraph.geometry.spatial.tri_tri import intersection_segments, triangles_intersect
from tri_tri_reference import cross, reference_intersects, sub


def decide(t1, t2, tolerance_mm=0.0):
    """(hit, coplanar) of two triangles (3, 3) through the batched API."""
    va = np.asarray(t1, dtype=np.float64)
    vb = np.asarray(t2, dtype=np.float64)
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    hit, coplanar = triangles_intersect(va, faces, vb, faces, np.array([[0, 0]]), tolerance_mm)
    return bool(hit[0]), bool(coplanar[0])


# --- known configurations -----------------------------------------------------------------

UNIT = [[0, 0, 0], [2, 0, 0], [0, 2, 0]]


@pytest.mark.parametrize(
    ("other", "expected", "coplanar"),
    [
        ([[0.5, 0.5, -1], [0.5, 0.5, 1], [3, 3, 1]], True, False),  # piercing
        ([[0.5, 0.5, 0.1], [0.5, 0.5, 1], [3, 3, 1]], False, False),  # above the plane
        ([[5, 5, -1], [5, 5, 1], [6, 6, 1]], False, False),  # crosses the plane, beside it
        ([[0.2, 0.2, 0], [1, 0.2, 0], [0.2, 1, 0]], True, True),  # coplanar, inside
        ([[1, 1, 0], [3, 1, 0], [1, 3, 0]], True, True),  # coplanar, touching the hypotenuse
        ([[1.5, 1.5, 0], [3, 1.5, 0], [1.5, 3, 0]], False, True),  # coplanar, apart
        ([[2, 0, 0], [2, 0, 1], [3, 0, 1]], True, False),  # vertex on vertex
        ([[0, 0, 0], [2, 0, 0], [1, 0, 1]], True, False),  # shared edge, folded up
        ([[1, 0, 0], [1, -1, 1], [1, -1, -1]], True, False),  # edge touching at one point
        ([[1, -0.001, 0], [1, -1, 1], [1, -1, -1]], False, False),  # just beside the edge
    ],
)
def test_known_configurations(other, expected, coplanar):
    assert decide(UNIT, other) == (expected, coplanar)
    assert decide(other, UNIT)[0] is expected
    assert reference_intersects(UNIT, other) is expected


def test_tolerance_counts_near_touching_as_touching():
    lifted = [[0.5, 0.5, 1e-4], [0.5, 0.5, 1], [3, 3, 1]]
    assert decide(UNIT, lifted)[0] is False
    assert decide(UNIT, lifted, tolerance_mm=1e-3)[0] is True


def test_segment_of_a_piercing_pair():
    va = np.array(UNIT, dtype=np.float64)
    vb = np.array([[0.5, -1.0, -1.0], [0.5, 3.0, -1.0], [0.5, -1.0, 3.0]])
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    segments = intersection_segments(va, faces, vb, faces, np.array([[0, 0]]), np.array([False]))
    ends = np.sort(segments[0], axis=0)
    # plane x = 0.5 cuts the unit triangle along y in [0, 1.5] at z = 0
    np.testing.assert_allclose(ends, [[0.5, 0.0, 0.0], [0.5, 1.5, 0.0]], atol=1e-12)


def test_coplanar_pairs_have_no_segment():
    va = np.array(UNIT, dtype=np.float64)
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    segments = intersection_segments(va, faces, va, faces, np.array([[0, 0]]), np.array([True]))
    assert np.isnan(segments).all()


# --- property: agreement with the exact reference on small-integer triangles --------------
# Small integers make the float64 determinants exact and degenerate cases (coplanar, touching
# at vertices and edges) frequent.

point = st.tuples(*[st.integers(-3, 3)] * 3)
triangle = st.tuples(point, point, point).filter(
    lambda t: any(cross(sub(t[1], t[0]), sub(t[2], t[0])))  # non-degenerate
)


@settings(max_examples=1500, deadline=None)
@given(triangle, triangle)
def test_matches_exact_reference(t1, t2):
    assert decide(t1, t2)[0] is reference_intersects(t1, t2)
