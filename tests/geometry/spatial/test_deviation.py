"""Deviation of an output surface from its input: a shaved box (known answer) and libigl agreement."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.geometry.spatial.deviation import deviation, distance_summary


def box(lo, hi, edge_mm=0.6):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, edge_mm)
    mesh = trimesh.Trimesh(v, f, process=True)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_shaved_box_known_deviation():
    ref_v, ref_f = box([0, 0, 0], [10, 10, 10])
    out_v, out_f = box([0, 0, 0], [10, 10, 9.8])
    top = out_v[:, 2] > 9.79
    # the top face moved 0.2 mm into the input; its rim still lies on the input's side faces
    rim = (out_v[:, :2].min(axis=1) < 1e-9) | (out_v[:, :2].max(axis=1) > 10 - 1e-9)
    expected = np.where(top & ~rim, -0.2, 0.0)
    result = deviation(out_v, out_f, ref_v, ref_f, zone=top, bin_edges=np.array([0, 0.1, 0.3, 1.0]))
    np.testing.assert_allclose(result.deviation_mm, expected, atol=1e-4)
    assert result.overall["max_mm"] == pytest.approx(0.2, abs=1e-4)
    assert result.overall["rms_mm"] == pytest.approx(np.sqrt(np.mean(expected**2)), abs=1e-4)
    assert result.overall["mean_mm"] == pytest.approx(np.abs(expected).mean(), abs=1e-4)
    assert result.outside_zone["max_mm"] == pytest.approx(0.0, abs=1e-4)
    assert result.outside_zone["vertices"] == int((~top).sum())
    assert sum(result.overall["histogram"]) == len(out_v)
    assert result.overall["histogram"] == [len(out_v) - (top & ~rim).sum(), (top & ~rim).sum(), 0]
    assert result.hausdorff_mm == pytest.approx(0.2, abs=1e-4)


def test_hausdorff_sees_a_removed_feature():
    """An output that is a subset of the input has zero one-sided deviation but a Hausdorff gap."""
    ref_v, ref_f = box([0, 0, 0], [10, 10, 10])
    out_v, out_f = box([0, 0, 0], [10, 10, 6])
    result = deviation(out_v, out_f, ref_v, ref_f)
    assert result.hausdorff_mm == pytest.approx(4.0, abs=1e-4)


def test_summary_clamps_far_values_into_last_bin():
    s = distance_summary(np.array([0.01, -0.35, 5.0]), np.linspace(0, 1, 11))
    assert s["histogram"][0] == 1 and s["histogram"][3] == 1 and s["histogram"][-1] == 1
    assert s["max_mm"] == pytest.approx(5.0)
    assert distance_summary(np.zeros(0), np.linspace(0, 1, 3))["vertices"] == 0


@pytest.mark.shared_data
def test_smoothed_real_fragment_matches_libigl(shared_data):
    igl = pytest.importorskip("igl")
    scene = trimesh.load(shared_data / "fracture_insights_tibial_pcl/stl/104375.stl", process=True)
    fragment = sorted(scene.split(only_watertight=False), key=lambda m: len(m.faces))[0]
    smoothed = fragment.copy()
    trimesh.smoothing.filter_laplacian(smoothed, iterations=5)
    result = deviation(smoothed.vertices, smoothed.faces, fragment.vertices, fragment.faces)
    squared = igl.point_mesh_squared_distance(
        np.asarray(smoothed.vertices), np.asarray(fragment.vertices), np.asarray(fragment.faces, np.int64))[0]
    reference = np.sqrt(squared)
    assert reference.max() > 0.05
    assert result.overall["max_mm"] == pytest.approx(reference.max(), abs=1e-3)
    assert result.overall["rms_mm"] == pytest.approx(np.sqrt(np.mean(reference**2)), abs=1e-3)
