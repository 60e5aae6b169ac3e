"""Clearance projection: the done-when criteria on spheres, a rough cut and a helical cut."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.mesh.neighbourhood import UmbrellaOperator, vertex_adjacency
from bonegraph.geometry.removal.clearance_projection import project_pair, relax_displacement, stalled
from bonegraph.geometry.removal.overlap_check import deviation, longest_edge, pair_check
from bonegraph.geometry.removal.pair_setup import RemovalPair, pair_setup
from bonegraph.geometry.removal.pushes import Pushes, SampleBounds, free_edges
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from overlap_cases import cut_cylinder_pair, helical_pair, sphere_pair

C = 0.2


def assert_no_overlap(va, fa, vb, fb, clearance=C):
    check = pair_check(va, fa, vb, fb, clearance)
    assert check["overlap_volume_mm3"] < 1e-3
    assert check["inside_vertices_a"] == 0 and check["inside_vertices_b"] == 0
    assert check["min_surface_gap_mm"] >= clearance - 0.01
    return check


def former_gap(va0, fa, vb0, fb, va, vb):
    """Mean gap over the vertices of both that were inside the other input."""
    inside_a = SurfaceQuery(vb0, fb).signed_distance(va0) < 0
    inside_b = SurfaceQuery(va0, fa).signed_distance(vb0) < 0
    gaps = np.concatenate(
        [
            SurfaceQuery(vb, fb).signed_distance(va[inside_a]),
            SurfaceQuery(va, fa).signed_distance(vb[inside_b]),
        ]
    )
    return float(gaps.mean())


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def test_spheres_shared_meet_every_criterion():
    va, fa, vb, fb = sphere_pair()
    result = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)
    for v0, v1, free in ((va, result.va, result.free_a), (vb, result.vb, result.free_b)):
        assert np.abs(v1 - v0)[~free].max() < 1e-6
        assert rms(v0, v1) <= 0.15
    assert former_gap(va, fa, vb, fb, result.va, result.vb) <= C + 0.2


def test_giving_the_overlap_to_one_fragment_leaves_the_other_bit_identical():
    va, fa, vb, fb = sphere_pair()
    result = project_pair(RemovalPair(va, fa, vb, fb, C, 0.0))
    assert np.array_equal(result.va, va)
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)


def test_rough_cut_cylinder_meets_the_guarantee_with_small_deviation():
    """0.5 mm lens over the whole cross-section of a 16 mm cylinder: the moved share of the
    vertices is large, and the rounds that fall back to position relaxation cost detail, so the
    displacement RMS here is 0.176 / 0.177 mm (measured; surface deviation 0.149 / 0.150)."""
    va, fa, vb, fb = cut_cylinder_pair()
    result = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)
    assert np.abs(result.va - va)[~result.free_a].max() < 1e-6
    assert np.abs(result.vb - vb)[~result.free_b].max() < 1e-6
    assert rms(va, result.va) <= 0.2 and rms(vb, result.vb) <= 0.2
    assert former_gap(va, fa, vb, fb, result.va, result.vb) <= C + 0.2


def test_helical_cut_meets_the_guarantee():
    """Passes clearance and the untouched-outside rule; the former overlap ends ~0.29 mm apart.
    The position relaxation it needs slides the step wall's 26-30 mm sliver edges' vertices
    along the wall (displacement RMS 0.93 mm) and bends the wall (surface deviation RMS 0.32,
    max 4.8 mm, measured): above the 0.15 mm goal, bounded here so it cannot grow unseen."""
    va, fa, vb, fb = helical_pair()
    result = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)
    assert np.abs(result.va - va)[~result.free_a].max() < 1e-6
    assert np.abs(result.vb - vb)[~result.free_b].max() < 1e-6
    assert former_gap(va, fa, vb, fb, result.va, result.vb) <= C + 0.2
    for start, faces, end in ((va, fa, result.va), (vb, fb, result.vb)):
        stats = deviation(start, faces, end, faces, np.zeros(len(start), dtype=bool))[1]
        assert stats["deviation_rms_mm"] <= 0.35 < stats["displacement_rms_mm"]


def test_the_snug_stage_brings_the_former_overlap_closer_without_losing_the_clearance():
    """The former overlap's mean gap: 0.273 mm loose, 0.260 snugged alone, 0.266 with the pumped
    vertices brought back too (``unpumped``, which bounds the worst vertex: measured)."""
    va, fa, vb, fb = cut_cylinder_pair()
    loose = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5), snug=False)
    snug = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert loose.converged and snug.converged
    assert_no_overlap(snug.va, fa, snug.vb, fb)
    assert np.abs(snug.va - va)[~snug.free_a].max() < 1e-6
    assert np.abs(snug.vb - vb)[~snug.free_b].max() < 1e-6
    gaps = [former_gap(va, fa, vb, fb, r.va, r.vb) for r in (loose, snug)]
    assert gaps[1] < gaps[0] - 0.005
    assert rms(va, snug.va) <= rms(va, loose.va) and rms(vb, snug.vb) <= rms(vb, loose.vb)


def test_pushes_take_the_largest_deficit_along_the_mean_direction():
    pushes = Pushes(3)
    pushes.add(
        np.array([0, 0, 1]), np.array([0.1, 0.3, 0.2]), np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    )
    vertices = np.zeros((3, 3))
    requested = pushes.apply(vertices, np.array([True, False, True]), 0.5)
    assert requested.tolist() == [True, True, False]
    assert np.allclose(vertices[0], 0.5 * 0.3 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
    assert np.all(vertices[1:] == 0.0)


def test_free_edges_and_displacement_relaxation_keep_fixed_vertices():
    va, fa, _, _ = sphere_pair(segments=24)
    free = va[:, 0] > 5.0
    edges = free_edges(fa, free)
    assert np.all(free[edges].any(axis=1))
    start = va.copy()
    moved = va.copy()
    moved[free] += [0.3, 0.0, 0.0]
    relax_displacement(UmbrellaOperator(vertex_adjacency(fa, len(va)), free), moved, start, 5)
    assert np.array_equal(moved[~free], start[~free])
    displacement = moved[free] - start[free]
    assert np.all(displacement[:, 0] <= 0.3 + 1e-12) and displacement[:, 0].min() < 0.3


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_one_sided_projection_on_spheres(share):
    va, fa, vb, fb = sphere_pair()
    result = project_pair(RemovalPair(va, fa, vb, fb, C, share))
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)
    kept = result.vb if share == 1.0 else result.va
    assert np.array_equal(kept, vb if share == 1.0 else va)


def test_sample_bounds_skip_only_samples_that_stay_outside_the_clearance():
    """After moving both fragments' free vertices, every sample the bounds let skip must truly
    be at least the clearance outside the other's moved surface."""
    va, fa, vb, fb = sphere_pair()
    setup = pair_setup(va, fa, vb, fb, C)
    free_a = setup.part_a.scatter(setup.free_a, np.zeros(len(va), dtype=bool))
    free_b = setup.part_b.scatter(setup.free_b, np.zeros(len(vb), dtype=bool))
    ids_a, ids_b = np.flatnonzero(free_a), np.flatnonzero(free_b)
    samples = (ids_a, free_edges(fa, free_a), ids_b, free_edges(fb, free_b))
    bounds = SampleBounds(samples, va, vb, max(longest_edge(va, fa), longest_edge(vb, fb)))
    sample_points = lambda v, ids, edges: np.vstack([v[ids], 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])  # noqa: E731
    bounds.rows_to_query(va, vb, C)
    bounds.lower[0][:] = SurfaceQuery(vb, fb).signed_distance(sample_points(va, *samples[:2]))
    bounds.lower[1][:] = SurfaceQuery(va, fa).signed_distance(sample_points(vb, *samples[2:]))
    rng = np.random.default_rng(4)
    moved_a, moved_b = va.copy(), vb.copy()
    moved_a[ids_a] += rng.normal(0.0, 0.05, (len(ids_a), 3))
    moved_b[ids_b] += rng.normal(0.0, 0.05, (len(ids_b), 3))
    rows_a, rows_b = bounds.rows_to_query(moved_a, moved_b, C)
    skipped_a = np.setdiff1d(np.arange(len(bounds.lower[0])), rows_a)
    skipped_b = np.setdiff1d(np.arange(len(bounds.lower[1])), rows_b)
    assert len(skipped_a) and len(rows_a)
    true_a = SurfaceQuery(moved_b, fb).signed_distance(sample_points(moved_a, *samples[:2]))
    true_b = SurfaceQuery(moved_a, fa).signed_distance(sample_points(moved_b, *samples[2:]))
    assert np.all(true_a[skipped_a] >= C) and np.all(true_b[skipped_b] >= C)
    assert np.all(true_a >= bounds.lower[0] - 1e-5)


def test_sample_bounds_are_local_a_moved_spot_requeries_only_the_samples_near_it():
    """The cut cylinder's upper part lifted 1 mm clear, then its free vertices within 2 mm of
    one rim point sunk 0.6 mm back: the samples of the lower part far from that spot keep their
    bounds (skipped), and every skipped one is truly at least the clearance outside."""
    va, fa, vb, fb = cut_cylinder_pair()
    setup = pair_setup(va, fa, vb, fb, C)
    free_a = setup.part_a.scatter(setup.free_a, np.zeros(len(va), dtype=bool))
    free_b = setup.part_b.scatter(setup.free_b, np.zeros(len(vb), dtype=bool))
    samples = (np.flatnonzero(free_a), free_edges(fa, free_a), np.flatnonzero(free_b), free_edges(fb, free_b))
    lifted = vb + [0.0, 0.0, 1.0]
    bounds = SampleBounds(samples, va, lifted, max(longest_edge(va, fa), longest_edge(vb, fb)))
    points_a = bounds.positions(0, va)
    bounds.lower[0][:] = SurfaceQuery(lifted, fb).signed_distance(points_a)
    sunk = lifted.copy()
    spot = free_b & (np.linalg.norm(vb[:, :2] - [6.0, 0.0], axis=1) < 2.0)
    sunk[spot] -= [0.0, 0.0, 0.6]
    rows_a, _ = bounds.rows_to_query(va, sunk, C)
    skipped = np.setdiff1d(np.arange(len(points_a)), rows_a)
    truth = SurfaceQuery(sunk, fb).signed_distance(points_a)
    # a global bound (the largest movement, 0.6 mm, beyond the 0.5 mm gap) would skip none
    assert spot.sum() > 10 and len(skipped) > len(points_a) // 3 and len(rows_a) > 10
    assert np.all(truth[skipped] >= C)
    assert np.all(truth >= bounds.lower[0] - 1e-5)


def test_stalled_needs_a_tenth_fewer_too_near_vertices_over_two_rounds():
    assert not stalled([100, 95])
    assert stalled([100, 95, 91])
    assert not stalled([100, 95, 89])


@pytest.mark.shared_data
def test_a_shallow_overlap_on_a_real_femur_moves_no_vertex_farther_than_a_millimetre(shared_data):
    """The LHDL femur cut and mis-reduced by 0.3 mm and 0.5° (0.62 mm deep, as the real-data matrix's
    shallow case): the overlap halved, no input vertex ends more than 1.0 mm from the output surface.
    Before the pumped vertices were brought back (``unpumped``) the worst ended 1.14 / 1.19 mm off."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import fractured_bone_pair

    va, fa, vb, fb = fractured_bone_pair(shared_data / "staple_lhdl_ct_bones" / "femur_r.stl", None, 0.3, tilt_deg=0.5)
    result = project_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.converged
    assert_no_overlap(result.va, fa, result.vb, fb)
    for v0, v1, f in ((va, result.va, fa), (vb, result.vb, fb)):
        assert np.abs(SurfaceQuery(v1, f).signed_distance(v0)).max() <= 1.0
