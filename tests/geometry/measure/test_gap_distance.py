"""Gap/overlap evaluation: boxes at known gaps and overlaps, and an independent distance check."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.geometry.measure.gap_distance import (
    area_fraction_below,
    farthest_point_sample,
    pair_gap,
    polyline_samples,
    vertex_areas,
)


def box(lo, hi, edge_mm=0.5):
    """Closed, outward box mesh [lo, hi] (mm), subdivided to edges <= ``edge_mm``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, edge_mm)
    mesh = trimesh.Trimesh(v, f, process=True)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_area_fraction_is_exact_for_linear_fields():
    values = np.array([[-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0], [-2.0, -1.0, -0.5], [0.5, 1.0, 2.0]])
    np.testing.assert_allclose(area_fraction_below(values, 0.0), [0.25, 0.75, 1.0, 0.0])
    np.testing.assert_allclose(area_fraction_below(values, 1.5), [1.0, 1.0, 1.0, 1 - 0.25 / 1.5])


def test_vertex_areas_sum_to_surface_area():
    v, f = box([0, 0, 0], [2, 3, 4])
    assert vertex_areas(v, f).sum() == pytest.approx(2 * (6 + 8 + 12))


@pytest.mark.parametrize("gap", [0.1, 0.3, 0.8])
def test_parallel_boxes_at_known_gap(gap):
    va, fa = box([0, 0, 0], [10, 10, 5])
    vb, fb = box([0, 0, 5 + gap], [10, 10, 10])
    result = pair_gap(va, fa, vb, fb, zone_mm=gap + 0.1, n_locations=8)
    s = result.stats
    for key in ("gap_mean_mm", "gap_median_mm", "gap_p95_mm", "gap_max_mm"):
        assert s[key] == pytest.approx(gap, abs=1e-4), key
    assert s["max_overlap_depth_mm"] == pytest.approx(0.0, abs=1e-4)
    assert s["overlap_area_mm2"] == pytest.approx(0.0, abs=1e-6)
    assert s["overlap_volume_mm3"] == pytest.approx(0.0, abs=1e-6)
    assert s["zone_area_mm2"] == pytest.approx(200.0)  # the two facing 10 x 10 faces
    assert s["coverage"] == pytest.approx(1.0 if gap <= 0.5 else 0.0)
    # the protocol's local gap sd_A + sd_B is the gap wherever it is sampled on the zone rim
    assert s["protocol_locations"] == 8
    np.testing.assert_allclose(result.protocol_gap_mm, gap, atol=1e-4)


def test_overlapping_boxes_depth_area_volume():
    depth = 0.4
    va, fa = box([0, 0, 0], [10, 10, 5])
    vb, fb = box([-2, -2, 5 - depth], [12, 12, 10])
    result = pair_gap(va, fa, vb, fb, zone_mm=0.6)
    a = result.a.stats
    assert a["max_overlap_depth_mm"] == pytest.approx(depth, abs=1e-4)
    # top face of A plus a 0.4 mm strip on its four sides lie inside B
    assert a["overlap_area_mm2"] == pytest.approx(100 + 40 * depth, rel=1e-4)
    assert result.stats["overlap_volume_mm3"] == pytest.approx(100 * depth, rel=1e-5)  # Boolean
    # B's grid does not hit the rim of A, so its clipped face is linearly interpolated there
    assert result.stats["overlap_volume_surface_mm3"] == pytest.approx(100 * depth, rel=1e-3)
    assert result.stats["max_overlap_depth_mm"] == pytest.approx(depth, abs=1e-4)
    assert np.all(result.a.distance_mm[result.a.zone] <= 0.6)


def test_explicit_zone_and_fracture_line():
    va, fa = box([0, 0, 0], [10, 10, 5])
    vb, fb = box([0, 0, 5.25], [10, 10, 10])
    zone_a = va[:, 2] > 4.99
    zone_b = vb[:, 2] < 5.26
    line = np.array([[0.0, 5.0, 5.1], [10.0, 5.0, 5.1]])
    result = pair_gap(va, fa, vb, fb, zone_a=zone_a, zone_b=zone_b, fracture_line=line, n_locations=5)
    assert result.a.zone.sum() == zone_a.sum()
    np.testing.assert_allclose(result.protocol_points[:, 0], [0, 2.5, 5, 7.5, 10])
    np.testing.assert_allclose(result.protocol_gap_mm, 0.25, atol=1e-4)


def test_sampling_helpers():
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [10, 0, 0], [5, 0, 0]])
    chosen = farthest_point_sample(pts, 3)
    assert set(chosen.tolist()) == {0, 2, 3}
    np.testing.assert_allclose(polyline_samples(np.array([[0.0, 0, 0], [2, 0, 0], [2, 2, 0]]), 3),
                               [[0, 0, 0], [2, 0, 0], [2, 2, 0]])


@pytest.mark.shared_data
def test_real_fragment_matches_independent_signed_distance(shared_data):
    """Gap stats of a real avulsion fragment vs its host agree with libigl's to 0.01 mm."""
    igl = pytest.importorskip("igl")
    scene = trimesh.load(shared_data / "fracture_insights_tibial_pcl/stl/462844.stl", process=True)
    parts = sorted(scene.split(only_watertight=False), key=lambda m: -len(m.faces))
    host, fragment = parts[0], parts[1]
    # pull the fragment 0.3 mm out of its bed so the zone holds both gaps and overlaps
    direction = fragment.centroid - host.centroid
    fragment.apply_translation(0.3 * direction / np.linalg.norm(direction))
    va, fa = np.asarray(fragment.vertices), np.asarray(fragment.faces)
    vb, fb = np.asarray(host.vertices), np.asarray(host.faces)
    result = pair_gap(va, fa, vb, fb, zone_mm=1.0)

    reference = igl.signed_distance(va, vb, fb.astype(np.int64))[0]
    exact = reference <= 1.0  # inside the host or within the zone: beyond that only a bound is kept
    np.testing.assert_allclose(result.a.distance_mm[exact], reference[exact], atol=1e-3)
    assert np.all(result.a.distance_mm[~exact] > 1.0)
    zone = reference <= 1.0
    gaps = reference[zone & (reference > 0)]
    s = result.a.stats
    assert gaps.size > 10 and (reference[zone] < 0).sum() > 10
    assert s["gap_mean_mm"] == pytest.approx(gaps.mean(), abs=0.01)
    assert s["gap_median_mm"] == pytest.approx(np.median(gaps), abs=0.01)
    assert s["gap_p95_mm"] == pytest.approx(np.percentile(gaps, 95), abs=0.01)
    assert s["gap_max_mm"] == pytest.approx(gaps.max(), abs=0.01)
    assert s["max_overlap_depth_mm"] == pytest.approx(-reference[zone].min(), abs=0.01)


@pytest.mark.shared_data
@pytest.mark.parametrize("case", ["104375", "462844", "469456"])
def test_surface_overlap_volume_matches_the_boolean_on_real_fragments(shared_data, case):
    """Divergence-theorem volume of host ∩ fragment vs the exact Boolean (README: 87.9, 57.8, 22.1 mm³).

    These meshes are coarse (edges 1-1.4 mm, host caps up to 25 mm): the linear clipping of
    the distance field across such faces is off by up to ~10 % (0.3 % at 250k faces).
    """
    scene = trimesh.load(shared_data / f"fracture_insights_tibial_pcl/stl/{case}.stl", process=True)
    host, fragment = sorted(scene.split(only_watertight=False), key=lambda m: -len(m.faces))[:2]
    result = pair_gap(host.vertices, host.faces, fragment.vertices, fragment.faces)
    exact = result.stats["overlap_volume_mm3"]
    assert exact > 10.0
    assert result.stats["overlap_volume_surface_mm3"] == pytest.approx(exact, rel=0.10)
