"""One fragment projected clear of all its held neighbours at once, on spheres with known answers."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.topology import side_by_side
from bonegraph.geometry.removal.neighbour_settle import settle_against
from bonegraph.geometry.removal.overlap_check import pair_check, passes_check
from overlap_cases import arrays

C = 0.2


def sphere(centre_x: float, radius: float = 8.0):
    import manifold3d

    return arrays(manifold3d.Manifold.sphere(radius, 96).translate([centre_x, 0.0, 0.0]))


def test_side_by_side_renumbers_the_faces_of_each_mesh():
    (va, fa), (vb, fb) = sphere(0.0, 2.0), sphere(10.0, 3.0)
    vertices, faces = side_by_side([(va, fa), (vb, fb)])
    assert np.array_equal(vertices, np.concatenate([va, vb]))
    assert np.array_equal(faces[: len(fa)], fa)
    assert np.array_equal(vertices[faces[len(fa) :]], vb[fb])


def test_a_fragment_between_two_neighbours_ends_clear_of_both_and_they_keep_their_shape():
    """A sphere overlapping one neighbour by 0.5 mm (+x) and nearer than the clearance to another
    by 0.1 mm (−x): both pairs pass the proof, the neighbours are not touched and the fragment's
    vertices far from both (|x| < 4 mm) do not move."""
    va, fa = sphere(0.0)
    right, left = sphere(15.5), sphere(-16.1)
    assert not passes_check(pair_check(va, fa, *right, C), C)
    assert not passes_check(pair_check(va, fa, *left, C), C)
    moved, converged = settle_against(va, fa, [right, left], C)
    assert converged
    for neighbour in (right, left):
        check = pair_check(moved, fa, *neighbour, C)
        assert passes_check(check, C), check
        assert check["min_surface_gap_mm"] < C + 0.1  # a snug fit, not a shrunken fragment
    far = np.abs(va[:, 0]) < 4.0
    assert np.array_equal(moved[far], va[far])
