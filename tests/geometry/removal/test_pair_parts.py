"""Fragment parts in the pair window: local numbering, and signed distances equal to the whole
fragment's (Open3D on the whole closed surface is the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.removal.pair_parts import Part, PartDistance, signed_distances, window
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from overlap_cases import arrays, cut_cylinder_pair, helical_pair, sphere_pair

REACH = 0.6


def ball(radius: float, centre, segments: int = 48):
    import manifold3d

    return arrays(manifold3d.Manifold.sphere(radius, segments).translate(list(centre)))


def distances_in_window(va, fa, vb, fb, margin: float):
    lo, hi = window(va, vb, margin)
    part_a, part_b = Part(va, fa, lo, hi), Part(vb, fb, lo, hi)
    return part_a, signed_distances(part_a, PartDistance(part_b, lo, hi), REACH)


def assert_like_the_whole(part, sd, vb, fb):
    """Exact below the reach and for every vertex inside; inf only for vertices farther out."""
    exact = SurfaceQuery(vb, fb).signed_distance(part.vertices[part.inner])
    mine = sd[part.inner]
    known = np.isfinite(mine)
    assert np.allclose(mine[known], exact[known], atol=1e-4)
    assert np.all(exact[~known] > REACH - 1e-4)
    assert np.all(known[exact < REACH - 1e-4])


@pytest.mark.parametrize("case", [sphere_pair, cut_cylinder_pair, helical_pair])
def test_signed_distances_equal_the_whole_fragments(case):
    va, fa, vb, fb = case()
    part, sd = distances_in_window(va, fa, vb, fb, 6.0)
    assert (sd < 0).sum() > 20  # the overlap is seen
    assert_like_the_whole(part, sd, vb, fb)


def test_a_fragment_deep_inside_takes_its_side_from_the_whole_once():
    """A 2 mm ball 5 mm deep inside a 10 mm ball: every vertex is farther from the big ball's
    surface than the reach and its edges, so the side comes from one ray-parity test."""
    va, fa = ball(2.0, [0.0, 0.0, 0.0])
    vb, fb = ball(10.0, [3.0, 0.0, 0.0])
    part, sd = distances_in_window(va, fa, vb, fb, 6.0)
    assert np.all(sd < -3.0)
    assert_like_the_whole(part, sd, vb, fb)


def test_a_far_neighbour_inside_the_box_is_outside():
    """A small ball inside the big one's box but outside the big ball (a corner of its box)."""
    va, fa = ball(1.0, [8.0, 8.0, 8.0])
    vb, fb = ball(10.0, [0.0, 0.0, 0.0])
    part, sd = distances_in_window(va, fa, vb, fb, 6.0)
    assert np.all(np.isinf(sd))


def test_parts_number_locally_and_scatter_back():
    va, fa, vb, fb = cut_cylinder_pair()
    lo, hi = window(va, vb, 3.0)
    part = Part(va, fa, lo, hi)
    assert 0 < len(part.face_ids) < len(fa)
    assert np.array_equal(part.ids[part.faces], fa[part.face_ids])
    assert np.array_equal(part.local_faces()[part.face_ids], np.arange(len(part.face_ids)))
    # an inner vertex keeps all its faces
    inner = part.ids[part.inner]
    around = np.isin(fa, inner).any(axis=1)
    assert np.all(np.isin(np.flatnonzero(around), part.face_ids))
    moved = part.scatter(part.vertices + 1.0, va)
    assert np.allclose(moved[part.ids], va[part.ids] + 1.0)
    outside = np.setdiff1d(np.arange(len(va)), part.ids)
    assert np.array_equal(moved[outside], va[outside])
