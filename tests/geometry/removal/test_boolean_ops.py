"""Boolean overlap removal: weld + manifold check, the clearance offset, slivers, the cases."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.solid import already_welded, manifold_solid, solid_arrays, welded
from bonegraph.geometry.mesh.topology import is_watertight, nonmanifold_vertices
from bonegraph.geometry.removal import boolean_ops
from bonegraph.geometry.removal.boolean_ops import degenerate_faces, drop_slivers, suspects_gap
from bonegraph.geometry.removal.clearance_projection import project_pair
from bonegraph.geometry.removal.overlap_check import pair_check, passes_check
from bonegraph.geometry.removal.pair_setup import SHALLOW_OVERLAP_MM, RemovalPair
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from overlap_cases import cut_cylinder_pair, helical_pair, knife_edge_pair, sphere_pair

C = 0.2


def boolean_pair(*args, **kwargs):
    """``boolean_ops.boolean_pair`` with the clearance projection, as the node gives it."""
    return boolean_ops.boolean_pair(*args, project=project_pair, **kwargs)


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


def test_the_suspects_gap_is_their_exact_signed_distance_edge_midpoints_included():
    va, fa = cube_soup()
    va, fa = welded(va, fa)
    none = np.zeros(len(va), dtype=bool)
    corner = np.zeros(len(va), dtype=bool)
    corner[np.argmax(va[:, 0] + va[:, 1] + va[:, 2])] = True  # (1, 1, 1)
    for shift, expected in ((1.15, 0.15), (0.9, -0.1)):  # B beside A, then 0.1 mm into it
        vb = 2.0 * va + [shift, -0.5, -0.5]  # a 2 mm cube whose x face is nearest to the corner
        assert suspects_gap(va, fa, vb, fa, corner, none) == pytest.approx(expected, abs=1e-5)
        assert suspects_gap(vb, fa, va, fa, none, corner) == pytest.approx(expected, abs=1e-5)
    # a 0.2 mm cube beside the middle of A's edge from (1, 1, 1) to (1, 1, 0): the corner is
    # 0.41 mm from it, the edge's midpoint sqrt(2) * 0.05 mm
    vb = 0.2 * va + [1.05, 1.05, 0.4]
    assert suspects_gap(va, fa, vb, fa, corner, none) == pytest.approx(np.sqrt(2) * 0.05, abs=1e-5)
    assert suspects_gap(va, fa, vb, fa, none, none) == np.inf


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
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, share))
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
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.fallback == ""
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_helical_cut_by_the_boolean_alone():
    """The twisted case: B cut by the projected A's offset passes the proof without the fall-back."""
    va, fa, vb, fb = helical_pair()
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.5), fall_back=False)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_the_kept_fragment_keeps_its_faces_and_the_cut_one_fits_it_at_the_clearance():
    va, fa, vb, fb = cut_cylinder_pair()
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert result.fallback == "" and np.array_equal(result.fa, fa) and len(result.fb) != len(fb)
    # B's cut follows A's moved fracture surface: A's former-overlap vertices end at the clearance
    inside = SurfaceQuery(vb, fb).signed_distance(va) < 0
    gap = SurfaceQuery(result.vb, result.fb).signed_distance(result.va[inside])
    assert gap.min() >= C - 0.01 and np.median(gap) <= C + 0.02


def test_a_knife_edge_the_offset_falls_short_at_is_settled_by_the_touch_up():
    """A 2° wedge kept as it is (split 1): its edge needs an offset factor of ~29, above the cap."""
    va, fa, vb, fb = knife_edge_pair(2.0)
    short = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.0), touch_up_rounds=0)
    assert pair_check(short.va, short.fa, short.vb, short.fb, C)["min_surface_gap_mm"] < C - 0.01
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.0))
    assert result.fallback == "" and np.array_equal(result.va, va)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_a_cut_that_fails_the_proof_falls_back_to_projecting_the_inputs():
    """A folded face of the kept sphere (a vertex moved past its neighbour) defeats its offset."""
    va, fa, vb, fb = sphere_pair(segments=48)
    tip = np.argmax(va[:, 0])  # in the overlap; its four neighbours sit 1.04 mm off the axis
    va[tip] = [va[np.unique(fa[(fa == tip).any(axis=1)]), 0].min(), 2.5, 0.0]
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.0), touch_up_rounds=1)  # one push round does not settle it
    assert result.fallback == "project"
    assert np.array_equal(result.fa, fa) and np.array_equal(result.fb, fb)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


@pytest.mark.shared_data
@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_the_rough_cut_real_femur_passes_at_every_split_without_the_fall_back(shared_data, share):
    """The LHDL femur cut by a rough surface (the removal benchmark's pair at ~50k faces per
    fragment): folded fracture faces, a tool that folds where its offsets cross."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import fractured_femur_pair

    va, fa, vb, fb = fractured_femur_pair(60000)
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, share))
    assert result.fallback == ""
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_a_shallow_pair_is_cut_by_the_projected_share_with_its_pumped_vertices_brought_back():
    """The cut cylinder at split 0.5 (0.5 mm deep): A' is the projection with its pumped vertices
    brought back (its worst input vertex 0.70 mm off, 0.74 mm left pumped), and B's cut by it passes."""
    va, fa, vb, fb = cut_cylinder_pair()
    pair = RemovalPair(va, fa, vb, fb, C, 0.5)
    unpumped = project_pair(pair, snug=False, unpump_shallower_mm=SHALLOW_OVERLAP_MM)
    pumped = project_pair(pair, snug=False)
    result = boolean_pair(pair)
    assert unpumped.deepest_mm < SHALLOW_OVERLAP_MM
    assert result.fallback == "" and np.array_equal(result.va, unpumped.va)

    def worst(v1):
        return np.abs(SurfaceQuery(v1, fa).signed_distance(va)).max()

    assert worst(unpumped.va) < worst(pumped.va) - 0.01
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_a_deep_pair_is_cut_by_the_projected_share_as_the_rounds_left_it():
    """The cut cylinder pushed 2.4 mm: deeper than ``SHALLOW_OVERLAP_MM``, so A' is the rounds' own."""
    va, fa, vb, fb = cut_cylinder_pair(push=2.4)
    pair = RemovalPair(va, fa, vb, fb, C, 0.5)
    pumped = project_pair(pair, snug=False)
    assert pumped.deepest_mm > SHALLOW_OVERLAP_MM
    assert np.array_equal(boolean_pair(pair).va, pumped.va)


@pytest.mark.shared_data
def test_where_the_cut_by_the_unpumped_share_fails_it_is_made_by_the_pumped_one(shared_data):
    """The LHDL femur cut and mis-reduced by 0.3 mm and 0.5° (0.62 mm deep), split 0.5: B cut by the
    unpumped A' does not pass its proof (the touch-up cannot reach a seam); cut by A' as the rounds
    left it, the pair passes without the projection fallback."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import fractured_bone_pair

    va, fa, vb, fb = fractured_bone_pair(shared_data / "staple_lhdl_ct_bones" / "femur_r.stl", None, 0.3, tilt_deg=0.5)
    pair = RemovalPair(va, fa, vb, fb, C, 0.5)
    unpumped = project_pair(pair, snug=False, unpump_shallower_mm=SHALLOW_OVERLAP_MM)
    pumped = project_pair(pair, snug=False)
    assert not np.array_equal(unpumped.va, pumped.va)
    result = boolean_pair(pair)
    assert result.fallback == ""
    assert np.array_equal(result.va, pumped.va)
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)


def test_an_engulfed_fragment_is_an_input_error():
    import manifold3d

    va, fa = solid_arrays(manifold3d.Manifold.sphere(8.0, 48))
    vb, fb = solid_arrays(manifold3d.Manifold.sphere(1.0, 24))
    with pytest.raises(InputDataError, match="left nothing"):
        boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.0), names=("host", "chip"))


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


@pytest.mark.shared_data
def test_the_real_femur_cut_seam_is_left_without_slivers(shared_data):
    """The cut leaves hundreds of needles and caps along its seam; they are collapsed or flipped
    away and the pair still passes the proof."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "bench"))
    from bench_detect import fractured_femur_pair

    va, fa, vb, fb = fractured_femur_pair(60000)
    raw = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.5), seam_min_angle_deg=0.0)
    result = boolean_pair(RemovalPair(va, fa, vb, fb, C, 0.5))
    assert raw.seam_repairs == 0 and raw.seam_degenerate_faces >= 50
    assert result.seam_repairs > raw.seam_degenerate_faces
    assert result.seam_degenerate_faces <= 0.1 * raw.seam_degenerate_faces
    assert is_watertight(result.fb) and len(nonmanifold_vertices(result.fb)) == 0
    assert passes_check(pair_check(result.va, result.fa, result.vb, result.fb, C), C)
