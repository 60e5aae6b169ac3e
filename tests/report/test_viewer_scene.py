"""The 3D viewer's scene and section without a browser: decimation to the face budget with the
scalars carried along, the packed arrays, explode directions, camera presets, overlap depths,
the decimation note, ``viewer: false`` and a report written without three.js."""

from __future__ import annotations

import base64
import json
import re
import zlib

import numpy as np
import pytest
import trimesh
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap
from bonegraph_nodes.overlap import DetectParams, overlap_detect
from bonegraph_nodes.report import ReportParams, report_html

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.registry import get_node
from bonegraph.report.viewer import decimation_note
from bonegraph.report.viewer_scene import viewer_scene
from report_cases import box, report_files


def blocks(gap: float) -> Fragments:
    return Fragments.from_dict(
        {"lower": box([0, 0, 0], [20, 20, 10]), "upper": box([0, 0, 10 + gap], [20, 20, 20])}
    )


def unpacked(meta: dict, packed: bytes, index: int) -> dict[str, np.ndarray]:
    data = zlib.decompress(packed)
    out = {}
    for key, (offset, count) in meta["meshes"][index]["arrays"].items():
        dtype = "<u4" if key == "index" else "<f4"
        assert offset % 4 == 0
        out[key] = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return out


@pytest.fixture(scope="module")
def measured():
    before, after = blocks(-0.4), blocks(0.2)
    overlap = overlap_detect(fragments=before, params=DetectParams())["overlap"]
    gap_before = gap_overlap(fragments=before, overlap=overlap, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, reference=gap_before["fragments"], params=GapOverlapParams())
    dev = deviation(fragments=gap_after["fragments"], reference=gap_before["fragments"], params=DeviationParams())
    return gap_before, gap_after, dev, overlap


def test_a_big_mesh_is_decimated_to_the_budget_with_its_scalars():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=10.0)  # 20,480 faces
    mesh = Mesh(sphere.vertices, sphere.faces, vertex_scalars={"gap_mm": sphere.vertices[:, 2].copy()})
    meta, packed = viewer_scene(Fragments.from_dict({"ball": mesh}), None, None, None, [], [], max_faces=2_000)
    (entry,) = meta["meshes"]
    assert entry["faces_input"] == 20_480 and 1_800 <= entry["faces_shown"] <= 2_000
    arrays = unpacked(meta, packed, 0)
    position = arrays["position"].reshape(-1, 3)
    assert len(arrays["index"]) == 3 * entry["faces_shown"] and arrays["index"].max() < len(position)
    np.testing.assert_allclose(np.linalg.norm(position, axis=1), 10.0, atol=0.3)  # still the sphere
    edge = 2 * np.pi * 10 / np.sqrt(20_480)
    np.testing.assert_allclose(arrays["gap"], position[:, 2], atol=1e-5)  # kept vertices keep their own z
    assert edge > 0.1
    assert decimation_note(meta) == (
        f"Decimated for viewing (quadric edge collapse to at most 2,000 faces per mesh): {entry['faces_shown']:,} "
        f"faces shown of 20,480 ({100 * entry['faces_shown'] / 20_480:.1f} %); 1 of 1 meshes reduced. "
        "The exported STL files keep full resolution."
    )


def test_a_mesh_with_the_same_faces_reuses_the_reduction_on_its_own_positions():
    """Before / after a removal that keeps faces: the after mesh is the before one with some vertices
    moved; both show the same reduced faces, each at its own kept positions, scalars exact."""
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=10.0)
    moved = sphere.vertices.copy()
    moved[moved[:, 2] > 8.0] *= 0.97  # a cap pulled in, as a removal moves its region
    after = Mesh(moved, sphere.faces, vertex_scalars={"gap_mm": moved[:, 2].copy()})
    before = Mesh(sphere.vertices, sphere.faces.copy(), vertex_scalars={"gap_mm": sphere.vertices[:, 2].copy()})
    meta, packed = viewer_scene(
        Fragments.from_dict({"ball": after}), Fragments.from_dict({"ball": before}), None, None, [], [], max_faces=2_000
    )
    shown_after, shown_before = unpacked(meta, packed, 0), unpacked(meta, packed, 1)
    np.testing.assert_array_equal(shown_after["index"], shown_before["index"])
    p_after, p_before = shown_after["position"].reshape(-1, 3), shown_before["position"].reshape(-1, 3)
    assert np.abs(p_after - p_before).max() > 0.2  # each at its own positions
    np.testing.assert_allclose(shown_after["gap"], p_after[:, 2], atol=1e-5)
    np.testing.assert_allclose(shown_before["gap"], p_before[:, 2], atol=1e-5)
    kept_before = np.linalg.norm(p_before, axis=1)
    np.testing.assert_allclose(kept_before, 10.0, atol=1e-4)  # input vertices, not new ones


def test_scene_of_the_two_blocks(measured):
    gap_before, gap_after, dev, overlap = measured
    pin = Fragments.from_dict({"pin_lower-upper_1": box([9, 9, 5], [11, 11, 15], 0.5)})
    rows = [{"pin": "pin_lower-upper_1", "fragment_a": "lower", "fragment_b": "upper"}]
    meta, packed = viewer_scene(
        dev["fragments"], gap_before["fragments"], overlap, pin, rows, ["lower|upper"], max_faces=60_000
    )
    kinds = [(m["name"], m["kind"], m["state"]) for m in meta["meshes"]]
    assert kinds == [
        ("lower", "fragment", "after"),
        ("lower", "fragment", "before"),
        ("upper", "fragment", "after"),
        ("upper", "fragment", "before"),
        ("pin_lower-upper_1", "pin", "after"),
    ]
    explode = {(m["name"], m["state"]): m["explode"] for m in meta["meshes"]}
    np.testing.assert_allclose(explode[("lower", "after")], [0, 0, -1], atol=1e-6)  # away from upper
    np.testing.assert_allclose(explode[("upper", "before")], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(explode[("pin_lower-upper_1", "after")], [0, 0, 0], atol=1e-6)  # stays between
    lower_after, lower_before = unpacked(meta, packed, 0), unpacked(meta, packed, 1)
    top = np.isclose(lower_after["position"].reshape(-1, 3)[:, 2], 10.0)
    np.testing.assert_allclose(lower_after["gap"][top], 0.2, atol=1e-4)
    assert np.isfinite(lower_after["deviation"]).all() and "deviation" not in lower_before
    z = lower_before["position"].reshape(-1, 3)[:, 2]
    top = np.isclose(z, 10.0)
    assert lower_before["overlap"][top].max() == pytest.approx(0.4, abs=1e-3)
    assert (lower_before["overlap"][z < 9.5] == 0).all()  # nothing below upper's bottom (9.6 mm)
    inner = top & (np.abs(lower_before["position"].reshape(-1, 3)[:, :2] - 10.0).max(axis=1) < 9.0)
    np.testing.assert_allclose(lower_before["gap"][inner], -0.4, atol=1e-4)  # off the rims on upper's walls
    names = [p["name"] for p in meta["presets"]]
    assert names == ["front", "back", "lower|upper"]
    face = meta["presets"][2]
    np.testing.assert_allclose(face["target"], [10, 10, 10], atol=0.4)  # lower's fracture face (and its rims)
    assert face["position"][2] > 20 and face["hide"] == ["upper"]  # seen from above, upper hidden
    assert "nothing was decimated" in decimation_note(meta)


def test_overlap_regions_without_an_overlap_map_come_from_the_negative_gap(measured):
    gap_before, _, dev, _ = measured
    meta, packed = viewer_scene(dev["fragments"], gap_before["fragments"], None, None, [], ["lower|upper"], 60_000)
    before = unpacked(meta, packed, 1)
    np.testing.assert_array_equal(before["overlap"], np.where(before["gap"] < 0, -before["gap"], 0.0))
    assert before["overlap"].max() == pytest.approx(0.4, abs=1e-4)


def test_viewer_false_leaves_it_out(measured):
    gap_before, gap_after, dev, overlap = measured
    text = report_files(gap_before["fragments"], gap_before, gap_after, dev, overlap=overlap, viewer=False)
    text = text["report.html"].decode()
    assert '<section id="viewer"' not in text and "<script" not in text
    assert '<section id="pictures">' in text


def test_the_embedded_payloads_decode(measured):
    gap_before, gap_after, dev, overlap = measured
    text = report_files(gap_before["fragments"], gap_before, gap_after, dev, overlap=overlap)["report.html"].decode()
    scripts = dict(re.findall(r'<script type="[^"]+" id="(viewer-[a-z]+)">(.*?)</script>', text, re.DOTALL))
    assert set(scripts) == {"viewer-three", "viewer-controls", "viewer-scene", "viewer-meshes"}
    three = zlib.decompress(base64.b64decode(scripts["viewer-three"]))
    assert b"Copyright 2010-2024 Three.js Authors" in three and b"export{" in three  # the ES module, licence kept
    assert b"from 'three'" in zlib.decompress(base64.b64decode(scripts["viewer-controls"]))
    scene = json.loads(scripts["viewer-scene"].replace("<\\/", "</"))
    assert scene["library"] == "three.js r0.170.0 (MIT)" and len(scene["scales"]["gap"]["colors"]) == 256
    assert scene["scales"]["gap"]["colors"][0][0] > 100 and scene["scales"]["gap"]["colors"][-1][2] > 60
    assert len(zlib.decompress(base64.b64decode(scripts["viewer-meshes"]))) > 100_000


def test_without_three_the_report_has_no_viewer_and_says_why(measured, tmp_path, monkeypatch):
    monkeypatch.setenv("BONEGRAPH_JS_LIBRARIES", str(tmp_path / "node_modules"))
    assert get_node("report.html").library_versions()["npm:three"] == "missing"  # so the key changes on install
    gap_before, gap_after, dev, overlap = measured
    text = report_files(gap_before["fragments"], gap_before, gap_after, dev, overlap=overlap)["report.html"].decode()
    assert '<section id="viewer"' not in text and "<script" not in text
    warning = re.search(r'<div class="warn">(report\.html: the 3D viewer needs [^<]*)</div>', text).group(1)
    assert "make setup" in warning and "\n" not in warning
    table = report_html(
        fragments=dev["fragments"], reference=None, gap=None, gap_before=None, deviation=None, pins=None,
        params=ReportParams(),
    )["viewer"]
    assert table.rows[0]["viewer"] == "unavailable" and table.rows[0]["warning"].startswith("report.html: the 3D")


def test_report_node_declares_three_and_its_version_is_read():
    versions = get_node("report.html").library_versions()
    assert versions["npm:three"] == "0.170.0"
    assert report_html.node_spec.version == 5
