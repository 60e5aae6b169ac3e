"""The no-overlap proof on cases with known answers (boxes, spheres, the shared overlap cases)."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.removal.overlap_check import (
    PatchQuery,
    deviation,
    face_neighbours,
    intersection_volume,
    near_surface,
    pair_check,
)
from bonegraph.geometry.removal.pair_parts import MovingSurface, Part
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from overlap_cases import arrays, cut_cylinder_pair, helical_pair, sphere_pair


def _box(lo, hi):
    import manifold3d

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return arrays(manifold3d.Manifold.cube(list(hi - lo)).translate(list(lo)).refine_to_length(1.0))


def test_intersection_volume_of_two_boxes_is_the_shared_box():
    va, fa = _box([0, 0, 0], [10, 10, 10])
    vb, fb = _box([9.5, 2, 3], [19.5, 8, 9])
    assert intersection_volume(va, fa, vb, fb) == pytest.approx(0.5 * 6 * 6, rel=1e-9)


def test_pair_check_sees_overlap_depth_and_inside_vertices():
    va, fa = _box([0, 0, 0], [10, 10, 10])
    vb, fb = _box([9.5, 2, 3], [19.5, 8, 9])
    check = pair_check(va, fa, vb, fb, 0.2)
    assert check["overlap_volume_mm3"] == pytest.approx(18.0, rel=1e-9)
    assert check["inside_vertices_a"] > 0 and check["inside_vertices_b"] > 0
    assert check["max_depth_mm"] == pytest.approx(0.5, abs=1e-4)
    assert check["min_surface_gap_mm"] == 0.0


def test_pair_check_measures_the_gap_of_separated_boxes():
    va, fa = _box([0, 0, 0], [10, 10, 10])
    vb, fb = _box([10.3, 2, 3], [19.5, 8, 9])
    check = pair_check(va, fa, vb, fb, 0.2)
    assert check["overlap_volume_mm3"] == 0.0
    assert check["inside_vertices_a"] == check["inside_vertices_b"] == 0
    assert check["max_depth_mm"] == 0.0
    assert check["min_vertex_clearance_mm"] == pytest.approx(0.3, abs=1e-4)
    assert check["min_surface_gap_mm"] == pytest.approx(0.3, abs=1e-9)


def test_surface_gap_sees_an_edge_passing_near_a_face_that_vertex_tests_miss():
    """A coarse tetra whose sharp edge crosses just below a flat box face: vertices are far."""
    import manifold3d

    va, fa = arrays(manifold3d.Manifold.cube([20.0, 20.0, 5.0]).translate([-10.0, -10.0, 0.0]))
    tip = np.array([[-30.0, 0.0, -0.05], [30.0, 0.0, -0.05], [0.0, -3.0, -30.0], [0.0, 3.0, -30.0]])
    tetra = manifold3d.Manifold.hull_points(tip)
    vb, fb = arrays(tetra)
    check = pair_check(va, fa, vb, fb, 0.2)
    assert check["min_surface_gap_mm"] == pytest.approx(0.05, abs=1e-6)
    assert check["min_vertex_clearance_mm"] > 1.0


def test_near_surface_keeps_every_point_within_reach():
    va, fa, _, _ = sphere_pair(segments=48)
    rng = np.random.default_rng(0)
    points = rng.uniform(-10, 10, (5000, 3))
    distance = np.abs(SurfaceQuery(va, fa).signed_distance(points))
    kept = near_surface(points, va, fa, 0.5)
    assert np.all(kept[distance <= 0.5])
    assert not kept.all()  # it does prune


def _points_near_the_cut_cylinder(seed: int, spread_mm: float):
    """3000 points scattered ``spread_mm`` about the cylinder's vertices, their exact signed
    distance (Open3D) and the whole surface as a ``PatchQuery``."""
    va, fa, _, _ = cut_cylinder_pair()
    rng = np.random.default_rng(seed)
    points = va[rng.choice(len(va), 3000)] + rng.normal(0.0, spread_mm, (3000, 3))
    exact = SurfaceQuery(va, fa).signed_distance(points)
    return points, exact, PatchQuery(va, fa, np.ones(len(fa), dtype=bool), face_neighbours(fa))


def test_patch_query_sign_matches_the_closed_surface():
    points, exact, patch = _points_near_the_cut_cylinder(1, 0.3)
    sd, outward, face = patch.signed_distance(points)
    assert np.allclose(sd, exact, atol=1e-4)
    assert np.allclose(np.linalg.norm(outward, axis=1), 1.0)
    assert face.min() >= 0


def test_patch_query_within_a_radius_is_exact_or_says_farther():
    points, exact, patch = _points_near_the_cut_cylinder(5, 0.4)
    sd, _, face = patch.signed_distance(points, 0.25)
    within, beyond = np.abs(exact) < 0.25 - 1e-4, np.abs(exact) > 0.25 + 1e-4
    assert within.sum() > 500 and beyond.sum() > 500
    assert np.allclose(sd[within], exact[within], atol=1e-4) and face[within].min() >= 0
    assert np.all(np.isinf(sd[beyond])) and np.all(face[beyond] == -1)


def test_deviation_is_the_distance_to_the_output_surface_bounded_by_the_displacement():
    va, fa, _, _ = sphere_pair(segments=48)
    zone = va[:, 0] > 6.0
    moved = va.copy()
    moved[zone] *= 1.01
    dev, stats = deviation(va, fa, moved, fa, zone)
    displacement = np.linalg.norm(moved - va, axis=1)
    assert np.all(dev <= displacement) and np.all(dev[~zone] == 0.0)
    inner = va[:, 0] > 7.0  # away from the zone's rim the surface moved out along its normal
    assert np.allclose(dev[inner], displacement[inner], atol=2e-3)
    assert stats["deviation_outside_zone_max_mm"] == 0.0
    assert stats["displacement_max_mm"] == pytest.approx(displacement.max())
    grown = va * 1.05  # a different mesh (faces reversed order) of a sphere 5% larger
    dev, stats = deviation(va, fa, grown, fa[::-1].copy(), zone)
    assert stats["deviation_rms_mm"] == pytest.approx(0.4, abs=0.01)
    assert stats["displacement_rms_mm"] is None  # new faces: no vertex correspondence


def test_vertices_sliding_along_the_surface_are_displaced_but_do_not_deviate():
    va, fa, _, _ = sphere_pair(segments=48)
    turn = np.radians(4.0)  # about the sphere's own axis (z, through its centre at the origin)
    rotation = np.array([[np.cos(turn), -np.sin(turn), 0.0], [np.sin(turn), np.cos(turn), 0.0], [0.0, 0.0, 1.0]])
    _, stats = deviation(va, fa, va @ rotation.T, fa, np.zeros(len(va), dtype=bool))
    assert stats["displacement_max_mm"] == pytest.approx(8.0 * turn, rel=1e-3)  # 0.56 mm at the equator
    assert stats["deviation_max_mm"] < 0.05  # the chords of a 48-segment sphere of radius 8


@pytest.mark.parametrize("case", [sphere_pair, cut_cylinder_pair, helical_pair])
def test_cases_overlap_as_built(case):
    va, fa, vb, fb = case()
    check = pair_check(va, fa, vb, fb, 0.2)
    assert check["overlap_volume_mm3"] > 1.0
    assert 0.3 < check["max_depth_mm"] < 3.0


def test_signed_closest_points_agrees_with_the_separate_queries():
    va, fa, _, _ = sphere_pair(segments=48)
    query = SurfaceQuery(va, fa)
    points = np.random.default_rng(2).normal(0.0, 6.0, (2000, 3))
    sd, closest, face, normals = query.signed_closest_points(points)
    assert np.allclose(sd, query.signed_distance(points), atol=1e-4)
    expected_closest, expected_face, _ = query.closest_points(points)
    assert np.allclose(closest, expected_closest) and np.array_equal(face, expected_face)


def test_moving_surface_piece_answers_like_the_whole_surface():
    """Queries near the ``near_points`` use the local piece; far ones fall back to the whole
    surface; both must give the whole moved surface's signed distance."""
    va, fa, vb, fb = cut_cylinder_pair()
    moved_vertex = vb[:, 2] < vb[:, 2].min() + 2.0  # the upper part's fracture face
    moved_faces = moved_vertex[fb].any(axis=1)
    current = vb.copy()
    current[moved_vertex] += [0.0, 0.0, 0.3]
    near = va[va[:, 2] > -2.0]
    rng = np.random.default_rng(3)
    points = np.vstack(
        [near[rng.choice(len(near), 2000)] + rng.normal(0, 0.4, (2000, 3)), [[0.0, 0.0, -30.0]]]
    )
    everything = Part(vb, fb, np.full(3, -np.inf), np.full(3, np.inf))
    surface = MovingSurface(everything, moved_faces, moved_faces, near, 1.0)
    sd, outward, face = surface.signed_distance(points, current)
    exact = SurfaceQuery(current, fb).signed_distance(points)
    assert np.allclose(sd, exact, atol=1e-4)
    assert np.allclose(np.linalg.norm(outward, axis=1), 1.0)
    # within a radius: the same answer; beyond it inf (or the exact answer where the piece
    # cannot tell and the whole surface was asked), never a wrong distance
    sd, _, face = surface.signed_distance(points, current, 0.3)
    within, beyond = np.abs(exact) < 0.3 - 1e-4, np.abs(exact) > 0.3 + 1e-4
    assert within.sum() > 100 and beyond.sum() > 100
    assert np.allclose(sd[within], exact[within], atol=1e-4)
    farther = np.isinf(sd[beyond])
    assert farther.sum() > 100 and np.all(face[beyond][farther] == -1)
    assert np.allclose(sd[beyond][~farther], exact[beyond][~farther], atol=1e-4)


def _check(volume: float, gap: float, inside: int) -> dict:
    return {
        "overlap_volume_mm3": volume,
        "inside_vertices_a": inside,
        "inside_vertices_b": 0,
        "max_depth_mm": 0.0,
        "min_vertex_clearance_mm": 0.0,
        "min_surface_gap_mm": gap,
    }


def test_the_proof_trusts_the_exact_gap_and_volume_over_a_misread_inside_vertex():
    """A vertex read inside while the surfaces are exactly 0.2 mm apart with no shared volume is a
    ray-parity misreading (it would need a whole nested part, which the volume sees); where the
    surfaces cross (gap 0) an inside vertex fails the pair, as does a negative volume (an inside-out
    fragment)."""
    from bonegraph.geometry.removal.overlap_check import passes_check

    assert passes_check(_check(0.0, 0.2, 1), 0.2)
    assert not passes_check(_check(0.0, 0.0, 1), 0.0)
    assert passes_check(_check(0.0, 0.0, 0), 0.0)
    assert not passes_check(_check(-5.0, 0.2, 0), 0.2)
    assert not passes_check(_check(0.002, 0.2, 0), 0.2)
    assert not passes_check(_check(0.0, 0.18, 0), 0.2)
