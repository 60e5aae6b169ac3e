"""overlap.detect and io.export_overlap: pairs whose boxes meet, OverlapMap, summary, files, graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

import bonegraph
from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.base import read_artifact, write_artifact
from bonegraph.artifacts.overlap import OverlapMap
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.geometry.overlap.fracture_zone import ZONE_BOUNDARY
from bonegraph.registry import get_node

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "detect_overlap.json"
BOXES = {
    "a": ([0, 0, 0], [2, 2, 2]),
    "b": ([1.3217, 0.5531, 0.7093], [3.1, 2.57, 2.93]),
    "far": ([10, 10, 10], [11, 11, 11]),
}


def box_mesh(lo, hi) -> Mesh:
    mesh = trimesh.creation.box(bounds=[lo, hi]).subdivide().subdivide()
    return Mesh(mesh.vertices, mesh.faces)


def fragments() -> Fragments:
    return Fragments.from_dict({name: box_mesh(*bounds) for name, bounds in BOXES.items()})


def detect(frags: Fragments, **params) -> dict:
    spec = get_node("overlap.detect")
    return spec.function(fragments=frags, params=spec.params(**params))


def test_detect_pairs_whose_boxes_meet():
    out = detect(fragments())
    overlap = out["overlap"]
    assert [(p.a, p.b) for p in overlap.pairs] == [("a", "b")]
    pair = overlap.pair("b", "a")
    exact = np.prod(np.array([2.0, 2.0, 2.0]) - np.array(BOXES["b"][0]))
    assert pair.stats["overlap_volume_mm3"] == pytest.approx(exact, rel=1e-6)
    assert pair.stats["regions"] == 1 == pair.n_regions
    row = out["summary"].rows[0]
    assert (row["a"], row["b"], row["regions"]) == ("a", "b", 1)
    assert row["intersecting_faces_a"] == len(overlap.side("a", "b")["intersecting"]) > 0
    # per-vertex depth for colouring, zero on the far fragment
    deepest = max(out["fragments"][n].vertex_scalars["depth_mm"].max() for n in ("a", "b"))
    assert deepest == pytest.approx(pair.stats["max_depth_mm"], abs=1e-9) and deepest > 0
    assert not out["fragments"]["far"].vertex_scalars["depth_mm"].any()
    zone = overlap.zone("a")
    np.testing.assert_array_equal(
        np.flatnonzero(zone == ZONE_BOUNDARY), overlap.side("a", "b")["intersecting"]
    )
    assert not overlap.zone("far").any()


def test_equal_inputs_give_equal_overlap_maps():
    """The map holds no timings (they changed its content hash on every run, so everything
    downstream of a rerun detection recomputed); the summary keeps them."""
    first, again = detect(fragments()), detect(fragments())
    assert first["overlap"].content_hash() == again["overlap"].content_hash()
    assert {"search_s", "penetration_s", "regions_s", "zone_s"} <= set(first["summary"].rows[0])


def test_overlap_map_round_trips(tmp_path):
    overlap = detect(fragments())["overlap"]
    write_artifact(overlap, tmp_path)
    again = read_artifact(tmp_path)
    assert isinstance(again, OverlapMap)
    assert again.content_hash() == overlap.content_hash()
    np.testing.assert_array_equal(again.depth("b"), overlap.depth("b"))


def test_export_writes_metrics_and_coloured_ply():
    frags = fragments()
    out = detect(frags)
    spec = get_node("io.export_overlap")
    files = spec.function(
        overlap=out["overlap"], fragments=out["fragments"], summary=out["summary"], params=spec.params()
    ).get("files")
    metrics = json.loads(files.files["metrics.json"])
    pair = metrics["pairs"]["a|b"]
    for key in (
        "intersecting_faces_a",
        "intersecting_faces_b",
        "penetrating_vertices_a",
        "penetrating_vertices_b",
        "regions",
        "overlap_volume_mm3",
        "max_depth_mm",
    ):
        assert key in pair
    assert set(metrics["timing"]) >= {"search_s", "penetration_s", "regions_s"}
    assert sorted(files.files) == ["a_overlap.ply", "b_overlap.ply", "far_overlap.ply", "metrics.json"]
    assert files.files["a_overlap.ply"].startswith(b"ply\n")


def test_graph_run_writes_the_issue_layout(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for name, bounds in BOXES.items():
        mesh = box_mesh(*bounds)
        (folder / f"{name}.stl").write_bytes(write_binary_stl(mesh.vertices, mesh.faces))
    out = tmp_path / "out"
    bonegraph.run(
        GRAPH, inputs={"fragments": str(folder)}, out=out, executor="serial", cache_dir=tmp_path / "c"
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["pairs"]["a|b"]["regions"] == 1
    assert (out / "a_overlap.ply").is_file()
