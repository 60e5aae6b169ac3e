"""Boolean overlap removal: weld + manifold check, the clearance offset, slivers, the cases."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.errors import InputDataError
from bonegraph.geometry.boolean_ops import (
    already_welded,
    boolean_pair,
    degenerate_faces,
    drop_slivers,
    fails_for_sure,
    manifold_solid,
    offset_tool,
    offset_vertices,
    own_order,
    solid_arrays,
    welded,
)
from bonegraph.geometry.overlap_check import pair_check, passes_check
from bonegraph.geometry.topology import is_watertight, nonmanifold_vertices
from overlap_cases import cut_cylinder_pair, helical_pair, sphere_pair

C = 0.2


def cube_soup():
    """A unit cube as a triangle soup: 12 faces, 36 unshared corners."""
    import manifold3d

    vertices, faces = solid_arrays(manifold3d.Manifold.cube([1.0, 1.0, 1.0]))
    return vertices[faces].reshape(-1, 3), np.arange(3 * len(faces)).reshape(-1, 3)


def test_weld_shares_coincident_corners_and_drops_collapsed_faces():
    soup_v, soup_f = cube_soup()
    vertices, faces = welded(soup_v, soup_f)
    assert len(vertices) == 8 and len(faces) == 12
    assert is_watertight(faces)
    collapsed = np.vstack([soup_f, [[0, 0, 1]]])
    assert len(welded(soup_v, collapsed)[1]) == 12


def test_manifold_check_refuses_an_open_mesh():
    soup_v, soup_f = cube_soup()
    solid = manifold_solid(soup_v, soup_f, "cube")  # welded first, so the soup is fine
    assert solid.volume() == pytest.approx(1.0)
    with pytest.raises(InputDataError, match="open_cube.*not a closed 2-manifold"):
        manifold_solid(soup_v, soup_f[:-1], "open_cube")


def test_offset_moves_every_face_plane_by_at_least_the_distance():
    va, fa, _, _ = sphere_pair(segments=64)
    grown = offset_vertices(va, fa, 0.3)
    radius = np.linalg.norm(grown, axis=1)
    assert radius.min() >= 8.3 - 1e-9 and radius.max() <= 8.3 * 1.01
    tri = va[fa]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    for k in range(3):  # each moved corner is at least 0.3 mm beyond its face's old plane
        height = np.einsum("ij,ij->i", grown[fa[:, k]] - tri[:, 0], normal)
        assert height.min() >= 0.3 - 1e-9


def test_the_offset_tool_warps_the_built_solid_into_the_offset_surface():
    va, fa, _, _ = sphere_pair(segments=64)
    shuffle = np.random.default_rng(0).permutation(len(va))  # rows not in the solid's own order
    va, fa = va[shuffle], np.argsort(shuffle)[fa]
    solid = manifold_solid(va, fa, "A")
    order = own_order(solid, va)
    own_vertices = solid_arrays(solid)[0]
    assert not np.array_equal(own_vertices, va)
    assert order is not None and np.array_equal(own_vertices, va[order])
    moved = va * 1.01
    tool = offset_tool(solid, va, fa, moved, 0.3, "A")
    built = manifold_solid(offset_vertices(moved, fa, 0.3), fa, "A")
    assert tool.num_tri() == len(fa) and tool.status() == built.status()
    assert tool.volume() == pytest.approx(built.volume(), rel=1e-12)
    assert (tool ^ built).volume() == pytest.approx(built.volume(), rel=1e-9)
    assert own_order(solid, va[:-1]) is None and own_order(solid, va + 1e-9) is None


def test_a_vertex_nearer_than_the_proof_accepts_condemns_the_cut():
    va, fa = cube_soup()
    va, fa = welded(va, fa)
    near = np.ones(len(va), dtype=bool)
    none = np.zeros(len(va), dtype=bool)
    for gap, condemned in ((0.15, True), (0.195, False)):
        vb = va + [1.0 + gap, 0.0, 0.0]
        assert fails_for_sure(va, fa, vb, fa, near, none, C) is condemned
        assert fails_for_sure(va, fa, vb, fa, none, near, C) is condemned
        assert not fails_for_sure(va, fa, vb, fa, none, none, C)


def test_slivers_below_the_volume_threshold_are_dropped():
    import manifold3d

    big = manifold3d.Manifold.cube([10.0, 10.0, 10.0])
    sliver = manifold3d.Manifold.cube([0.05, 0.05, 0.05]).translate([20.0, 0.0, 0.0])
    vertices, faces, dropped = drop_slivers(*solid_arrays(big + sliver), 0.01)
    assert dropped == 1
    assert len(vertices) == 8 and len(faces) == 12 and is_watertight(faces)
    assert manifold_solid(vertices, faces).volume() == pytest.approx(1000.0)
    assert drop_slivers(vertices, faces, 0.01)[2] == 0


@pytest.mark.parametrize("share", [0.5, 1.0, 0.0])
def test_spheres_meet_every_criterion(share):
    va, fa, vb, fb = sphere_pair()
    result = boolean_pair(va, fa, vb, fb, C, share)
    check = pair_check(result.va, result.fa, result.vb, result.fb, C)
    assert check["overlap_volume_mm3"] < 1e-3
    assert check["inside_vertices_a"] == check["inside_vertices_b"] == 0
    assert check["min_surface_gap_mm"] >= C - 0.01
    for faces in (result.fa, result.fb):
        assert is_watertight(faces) and len(nonmanifold_vertices(faces)) == 0
    if share == 1.0:  # B gave up nothing: untouched
        assert np.array_equal(result.vb, vb) and np.array_equal(result.fb, fb)
    if share == 0.0:
        assert np.array_equal(result.va, va) and np.array_equal(result.fa, fa)
    assert degenerate_faces(result.va, result.fa) < 0.01 * len(result.fa)


def test_rough_cut_by_the_boolean_and_its_touch_up_alone():
    """The touch-up's region takes both ends of every edge whose midpoint is too near, which
    settles the rough cut's knife-edge rims without the fall-back."""
    va, fa, vb, fb = cut_cylinder_pair()
    result = boolean_pair(va, fa, vb, fb, C, 0.5)
    assert result.fallback == ""
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


@pytest.mark.xfail(
    strict=True,
    reason="known: the vertex-normal clearance offset is short at the knife-edge rims of the helical "
    "cut (surfaces crossing at small angles) and the touch-up does not settle them",
)
def test_helical_cut_by_the_boolean_alone():
    va, fa, vb, fb = helical_pair()
    result = boolean_pair(va, fa, vb, fb, C, 0.5, fall_back=False)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_a_cut_that_fails_the_proof_falls_back_to_projecting_the_inputs():
    va, fa, vb, fb = helical_pair()
    result = boolean_pair(va, fa, vb, fb, C, 0.5)
    assert result.fallback == "project"
    assert np.array_equal(result.fa, fa) and np.array_equal(result.fb, fb)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_a_clean_cut_keeps_the_boolean_result():
    va, fa, vb, fb = sphere_pair()
    result = boolean_pair(va, fa, vb, fb, C, 0.5)
    assert result.fallback == "" and len(result.fa) != len(fa)


def test_an_engulfed_fragment_is_an_input_error():
    import manifold3d

    va, fa = solid_arrays(manifold3d.Manifold.sphere(8.0, 48))
    vb, fb = solid_arrays(manifold3d.Manifold.sphere(1.0, 24))
    with pytest.raises(InputDataError, match="left nothing"):
        boolean_pair(va, fa, vb, fb, C, 0.0, names=("host", "chip"))


def test_already_welded_arrays_pass_through_and_signed_zeros_still_merge():
    soup_v, soup_f = cube_soup()
    assert not already_welded(soup_v, soup_f)
    vertices, faces = welded(soup_v, soup_f)
    assert already_welded(vertices, faces)
    again_v, again_f = welded(vertices, faces)
    assert np.array_equal(again_v, vertices) and np.array_equal(again_f, faces)
    negative = soup_v.copy()
    negative[soup_v == 0.0] = -0.0  # the same corners, written as -0.0 in one copy
    mixed_v = np.vstack([vertices, negative[:3]])
    mixed_f = np.vstack([faces, [[len(vertices), len(vertices) + 1, len(vertices) + 2]]])
    merged_v, _ = welded(mixed_v, mixed_f)
    assert len(merged_v) == len(vertices)
