"""Pair overlap: penetrating vertices, depth, regions, exact volume, border loops."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.geometry.overlap.overlap_regions import detect_pair_overlap

LO_B, HI_B = np.array([1.3217, 0.5531, 0.7093]), np.array([3.1, 2.57, 2.93])


def box(lo, hi, subdivisions=0):
    mesh = trimesh.creation.box(bounds=[lo, hi])
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)


def sphere(centre, radius, subdivisions=5):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices) + centre, np.asarray(mesh.faces, dtype=np.int32)


@pytest.mark.parametrize("subdivisions", [0, 3])
def test_two_cubes_overlapping_by_a_known_box(subdivisions):
    va, fa = box([0, 0, 0], [2, 2, 2], subdivisions)
    vb, fb = box(LO_B, HI_B, subdivisions)
    result = detect_pair_overlap(va, fa, vb, fb)
    exact = np.prod(np.array([2.0, 2.0, 2.0]) - LO_B)
    assert result.n_regions == 1
    assert result.overlap_volume_mm3 == pytest.approx(exact, rel=1e-6)
    inside_a = np.flatnonzero(np.all((va > LO_B) & (va < HI_B), axis=1))
    inside_b = np.flatnonzero(np.all((vb > 0) & (vb < 2), axis=1))
    np.testing.assert_array_equal(result.a.penetrating, inside_a)
    np.testing.assert_array_equal(result.b.penetrating, inside_b)
    # depth of an inside vertex of A = distance to the nearest face of box B (exact float64)
    expected_depth = np.min(np.hstack([va[inside_a] - LO_B, HI_B - va[inside_a]]), axis=1)
    np.testing.assert_allclose(result.a.depth_mm[inside_a], expected_depth, atol=1e-9)
    assert result.regions["max_depth_mm"][0] == pytest.approx(
        max(expected_depth.max(), result.b.depth_mm.max()), abs=1e-9
    )
    # every region face is intersecting or has all vertices inside
    region_faces = np.flatnonzero(result.a.face_region >= 0)
    calm = region_faces[~np.isin(region_faces, result.a.intersecting)]
    assert np.isin(fa[calm], inside_a).all()
    # one closed border loop per side (around the overlap patch)
    for side in (result.a, result.b):
        assert len(side.loop_region) == 1
        degree = np.bincount(side.boundary_edges.ravel())
        assert set(degree[degree > 0].tolist()) == {2}


def test_sphere_pushed_into_sphere_depth_and_volume():
    radius, distance = 10.0, 17.0
    va, fa = sphere(np.zeros(3), radius)
    vb, fb = sphere(np.array([distance, 0.0, 0.0]), radius)
    result = detect_pair_overlap(va, fa, vb, fb)
    assert result.n_regions == 1
    # deepest point of A in B: (R, 0, 0), at depth 2R - d; the facets sag by < 0.01 mm
    assert result.regions["max_depth_mm"][0] == pytest.approx(2 * radius - distance, abs=0.01)
    # analytic depth of every penetrating vertex: R - |p - c_B| (up to facet sag)
    p = va[result.a.penetrating]
    analytic = radius - np.linalg.norm(p - [distance, 0.0, 0.0], axis=1)
    np.testing.assert_allclose(result.a.depth_mm[result.a.penetrating], analytic, atol=0.01)
    lens = np.pi * (4 * radius + distance) * (2 * radius - distance) ** 2 / 12
    assert result.overlap_volume_mm3 == pytest.approx(lens, rel=5e-3)


def test_volume_matches_exact_boolean():
    from bonegraph.geometry.mesh.solid import manifold_solid

    va, fa = sphere(np.zeros(3), 10.0, 4)
    vb, fb = sphere(np.array([14.0, 3.0, 1.0]), 8.0, 4)
    result = detect_pair_overlap(va, fa, vb, fb)
    boolean = (manifold_solid(va, fa) ^ manifold_solid(vb, fb)).volume()
    assert result.overlap_volume_mm3 == pytest.approx(boolean, rel=1e-9)


def test_two_separate_overlaps_are_two_regions():
    left_v, left_f = box([0, 0, 0], [1, 1, 1], 2)
    right_v, right_f = box([3, 0, 0], [4, 1, 1], 2)
    va = np.vstack([left_v, right_v])
    fa = np.vstack([left_f, right_f + len(left_v)]).astype(np.int32)
    vb, fb = box([0.61, 0.23, 0.37], [3.37, 0.71, 0.83], 2)  # a bar through both cubes
    result = detect_pair_overlap(va, fa, vb, fb)
    assert result.n_regions == 2
    pieces = [0.37 * 0.48 * 0.46, 0.39 * 0.48 * 0.46]  # x overlaps 3..3.37 and 0.61..1
    assert result.overlap_volume_mm3 == pytest.approx(sum(pieces), rel=1e-6)
    np.testing.assert_allclose(np.sort(result.regions["volume_mm3"]), pieces, rtol=1e-6)
    # region ids on A follow the cubes
    left_regions = set(result.a.face_region[: len(left_f)].tolist()) - {-1}
    right_regions = set(result.a.face_region[len(left_f) :].tolist()) - {-1}
    assert len(left_regions) == len(right_regions) == 1 and left_regions != right_regions


def test_apart_fragments_have_no_overlap():
    va, fa = box([0, 0, 0], [1, 1, 1], 1)
    vb, fb = box([1.2, 0, 0], [2, 1, 1], 1)
    result = detect_pair_overlap(va, fa, vb, fb, contact_distance_mm=0.5)
    assert result.n_regions == 0 and result.overlap_volume_mm3 == 0.0
    assert len(result.a.penetrating) == 0
    # within the contact distance: distances are known on the facing side
    assert np.nanmin(result.a.distance_mm) == pytest.approx(0.2, abs=1e-6)


def test_fragment_within_the_other_box_needs_one_ray_per_piece():
    from bonegraph.geometry.mesh.solid import manifold_solid

    va, fa = sphere(np.zeros(3), 10.0, 4)
    vb, fb = sphere(np.array([7.0, 7.0, 0.0]), 2.0, 3)  # its box lies inside A's box
    result = detect_pair_overlap(va, fa, vb, fb)
    boolean = (manifold_solid(va, fa) ^ manifold_solid(vb, fb)).volume()
    assert result.n_regions == 1
    assert result.overlap_volume_mm3 == pytest.approx(boolean, rel=1e-9)
    inside = np.linalg.norm(vb, axis=1) < 10.0 - 0.05  # clear of the facets of A
    assert np.isin(np.flatnonzero(inside), result.b.penetrating).all()


def test_fragment_wholly_inside_the_other():
    va, fa = sphere(np.zeros(3), 10.0, 4)
    vb, fb = sphere(np.array([1.0, 0.5, 0.0]), 2.0, 3)
    result = detect_pair_overlap(va, fa, vb, fb)
    assert len(result.intersections.pairs) == 0
    assert result.n_regions == 1
    np.testing.assert_array_equal(result.b.penetrating, np.arange(len(vb)))
    from bonegraph.geometry.mesh.topology import signed_volume

    assert result.overlap_volume_mm3 == pytest.approx(signed_volume(vb, fb), rel=1e-9)
