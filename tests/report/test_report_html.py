"""report.html and io.export_print: content of the HTML, metrics.json keys, print check, run section."""

from __future__ import annotations

import base64
import io
import json
import re
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from bonegraph_nodes.io_print import ExportPrintParams, export_print
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap

from bonegraph.artifacts import Fragments, Mesh, Table
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.errors import InputDataError
from bonegraph.report.html import RUN_MARKER, add_run_section, build_report
from report_cases import box, export_alone, report_files

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def blocks(gap: float) -> Fragments:
    """Two 20 x 20 x 10 mm blocks stacked with ``gap`` mm between them (negative = overlap)."""
    return Fragments.from_dict(
        {"lower": box([0, 0, 0], [20, 20, 10]), "upper": box([0, 0, 10 + gap], [20, 20, 20])}
    )


@pytest.fixture(scope="module")
def evaluated():
    before, after = blocks(-0.4), blocks(0.2)
    gap_before = gap_overlap(fragments=before, overlap=None, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, params=GapOverlapParams(zone_mm=0.5))
    dev = deviation(fragments=gap_after["fragments"], reference=gap_before["fragments"], params=DeviationParams())
    return before, gap_before, gap_after, dev


def test_gap_node_reports_the_known_gap_and_overlap(evaluated):
    _, gap_before, gap_after, _ = evaluated
    (row,) = gap_after["table"].rows
    assert row["pair"] == "lower|upper"
    assert row["gap_mean_mm"] == pytest.approx(0.2, abs=1e-4)
    assert row["gap_max_mm"] == pytest.approx(0.2, abs=1e-4)
    assert row["overlap_volume_mm3"] == pytest.approx(0.0, abs=1e-6)
    before = gap_before["metrics"].data["pairs"]["lower|upper"]
    assert before["overlap_volume_mm3"] == pytest.approx(400 * 0.4, rel=1e-5)
    assert before["max_overlap_depth_mm"] == pytest.approx(0.4, abs=1e-4)
    lower = gap_after["fragments"]["lower"].vertex_scalars
    on_top = np.isclose(gap_after["fragments"]["lower"].vertices[:, 2], 10.0)
    np.testing.assert_allclose(lower["gap_mm"][on_top], 0.2, atol=1e-4)
    assert np.all(lower["gap_partner"][on_top] == 1) and np.isnan(lower["gap_mm"][~on_top]).all()


def test_deviation_node_measures_the_moved_block(evaluated):
    _, _, _, dev = evaluated
    rows = {r["fragment"]: r for r in dev["table"].rows}
    assert rows["lower"]["max_mm"] == pytest.approx(0.0, abs=1e-4)
    # the upper block's bottom face moved up by 0.6 mm (its zone); the rest stayed on the input
    assert rows["upper"]["max_mm"] == pytest.approx(0.6, abs=1e-4)
    assert rows["upper"]["outside_zone_max_mm"] == pytest.approx(0.0, abs=1e-4)
    assert "deviation_mm" in dev["fragments"]["upper"].vertex_scalars


def pulled_back(fragments: Fragments, bottom_mm: float, top_mm: float) -> Fragments:
    """The upper block's vertices moved (same faces) so its bottom face rises to ``bottom_mm`` and
    its top face to ``top_mm``; its side vertices stay on the side walls."""
    upper = fragments["upper"]
    v = upper.vertices.copy()
    lo, hi = v[:, 2].min(), v[:, 2].max()
    v[:, 2] = bottom_mm + (v[:, 2] - lo) * (top_mm - bottom_mm) / (hi - lo)
    return Fragments.from_dict({"lower": fragments["lower"], "upper": upper.replace(vertices=v)})


def pulled_apart(same_faces: bool):
    """``(before, after, gap before, gap after on its own zone)``: the blocks overlapping by 0.4 mm,
    then 1.2 mm apart (the upper one's vertices moved, or a new mesh); the after-gap's own zone
    is empty, as the faces are farther apart than zone_mm."""
    before = blocks(-0.4)
    after = pulled_back(before, 11.2, 20.3) if same_faces else blocks(1.2)
    gap_before = gap_overlap(fragments=before, overlap=None, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, params=GapOverlapParams())
    assert np.isnan(gap_after["fragments"]["upper"].vertex_scalars["gap_mm"]).all()  # no zone left after
    return before, after, gap_before, gap_after


@pytest.mark.parametrize("same_faces", [True, False], ids=["moved-vertices", "new-mesh"])
def test_deviation_zone_is_the_inputs_fracture_zone(same_faces):
    """A fracture face pulled back beyond zone_mm (1.2 mm gap after a 0.4 mm overlap) is still
    fracture surface: only the anatomical surface (the top face, moved 0.3 mm when the vertices
    move) counts as outside the zone, whether the step kept the faces or made a new mesh."""
    before, after, gap_before, gap_after = pulled_apart(same_faces)
    dev = deviation(fragments=gap_after["fragments"], reference=gap_before["fragments"], params=DeviationParams())
    rows = {r["fragment"]: r for r in dev["table"].rows}
    assert rows["upper"]["max_mm"] == pytest.approx(1.6, abs=1e-4)
    assert rows["upper"]["outside_zone_max_mm"] == pytest.approx(0.3 if same_faces else 0.0, abs=1e-4)
    assert rows["lower"]["max_mm"] == pytest.approx(0.0, abs=1e-4)
    unzoned = deviation(fragments=after, reference=before, params=DeviationParams())
    assert unzoned["table"].rows[1]["outside_zone_max_mm"] == pytest.approx(1.6, abs=1e-4)  # no zone: all


@pytest.mark.parametrize("same_faces", [True, False], ids=["moved-vertices", "new-mesh"])
def test_gap_after_a_step_is_measured_on_the_inputs_zone(same_faces):
    """A fracture face pulled back to a 1.2 mm gap leaves the 1 mm distance zone, so the gap is
    only seen when the zone is the input's (``reference``): 1.2 mm across the faces, not nothing."""
    _, after, gap_before, _ = pulled_apart(same_faces)
    measured = gap_overlap(
        fragments=after, overlap=None, reference=gap_before["fragments"], params=GapOverlapParams()
    )
    lower = measured["fragments"]["lower"]
    on_top = np.isclose(lower.vertices[:, 2], 10.0)
    np.testing.assert_allclose(lower.vertex_scalars["gap_mm"][on_top], 1.2, atol=1e-4)
    (row,) = measured["table"].rows  # the zone's side-wall rims open wider than the faces
    assert row["gap_max_mm"] >= 1.2 - 1e-4 and row["overlap_volume_mm3"] == pytest.approx(0.0, abs=1e-6)


def test_report_is_self_contained_with_tables_and_pictures(evaluated):
    before, gap_before, gap_after, dev = evaluated
    files = report_files(before, gap_before, gap_after, dev)
    text = files["report.html"].decode()
    assert text.startswith("<!DOCTYPE html>") and RUN_MARKER in text
    images = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([A-Za-z0-9+/=]+)">', text)
    assert len(images) >= 4  # two assembled views, a fracture zone, histograms
    assert all(base64.b64decode(i).startswith(PNG_SIGNATURE) for i in images)
    assert not re.search(r"(src|href)=\"(https?:|//|file:)", text)  # nothing fetched from outside
    scripts = re.findall(r"<script([^>]*)>", text)
    assert len(scripts) == 5 and not any("src=" in s for s in scripts)  # the 3D view's, all inline
    assert "lower|upper" in text and "160.000" in text  # pair row with the overlap volume before
    assert "Deviation map: distance of each output vertex" in text
    assert '<section id="warnings"><h2>Warnings</h2>\n<p class="ok">None.</p>' in text

    assert 'id="matches"' not in text  # no match table wired: no reduction section


def test_report_shows_the_match_table_and_warns_of_an_ambiguous_pose(evaluated):
    before, gap_before, gap_after, dev = evaluated
    warning = ("fragment 'upper' onto 'lower': ambiguous pose, score 0.31 below min_score 0.5; check it, "
               "or reduce this fragment from landmarks (graphs/reduce.json)")
    rows = ({"fragment": "upper", "onto": "lower", "score": 0.3125, "final_score": 0.2875, "contact_fraction": 0.4,
             "penetration_fraction": 0.0875, "rms_mm": 0.21, "second_score": 0.25, "method": "ransac",
             "candidates": 4, "fracture_faces": 812, "ambiguous": True, "applied": False,
             "match_change_rms_mm": 41.25, "match_change_rotation_deg": 12.5, "warning": warning},)
    text = report_files(before, gap_before, gap_after, dev, matches=Table(rows, "fracture-surface matching"),
                        viewer=False)["report.html"].decode()
    section = re.search(r'<section id="matches">.*?</section>', text, re.DOTALL).group(0)
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", section)
    assert cells == ["upper", "lower", "0.312", "0.287", "0.400", "0.087", "0.210", "0.250", "812", "41.250", "12.500",
                     "no"]
    assert '<td class="bad">no</td>' in section  # the ambiguous pose is not applied
    warnings = re.search(r'<section id="warnings">.*?</section>', text, re.DOTALL).group(0)
    assert f'<div class="warn">{warning.replace(chr(39), "&#x27;")}</div>' in warnings


def test_run_section_is_added_and_replaced():
    metrics = {"fragments": {}, "pairs": {}, "deviation": {}, "pins": {"skipped": []}, "assembly": None}
    text = build_report(metrics, [], [])
    manifest = {
        "graph": {
            "name": "demo",
            "resolved": {
                "nodes": {
                    "load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.fragments"}},
                    "gap": {"type": "evaluate.gap_overlap", "inputs": {"fragments": "load.fragments"}},
                }
            },
        },
        "status": "ok",
        "seconds": 1.5,
        "executor": "serial",
        "nodes": [
            {"id": "load", "type": "io.load_fragments", "status": "hit", "seconds": 0.01},
            {"id": "gap", "type": "evaluate.gap_overlap", "status": "miss", "seconds": 1.25},
        ],
    }
    once = add_run_section(text, manifest)
    assert "1 cache hits" in once and "<td>load</td>" in once and "1.250" in once
    manifest["nodes"][1]["status"] = "hit"
    twice = add_run_section(once, manifest)
    assert twice.count('<section id="run">') == 1 and "2 cache hits" in twice


def test_export_print_files_and_metrics_keys(evaluated):
    before, gap_before, gap_after, dev = evaluated
    pins = Fragments.from_dict({"pin_lower-upper_1": box([9, 9, 5], [11, 11, 15], 0.5)})
    files = export_print(
        fragments=dev["fragments"],
        pins=pins,
        gap=gap_after["metrics"],
        gap_before=gap_before["metrics"],
        deviation=dev["metrics"],
        pin_table=None,
        reference=before,
        params=ExportPrintParams(),
    )["files"].files
    assert set(files) == {
        "fragments/lower.stl",
        "fragments/upper.stl",
        "fragments/pin_lower-upper_1.stl",
        "assembly.3mf",
        "plate.3mf",
        "metrics.json",
    }
    lower = dev["fragments"]["lower"]
    assert files["fragments/lower.stl"] == write_binary_stl(lower.vertices, lower.faces)
    with zipfile.ZipFile(io.BytesIO(files["assembly.3mf"])) as package:
        model = ElementTree.fromstring(package.read("3D/3dmodel.model"))
    objects = model.findall(".//{*}object")
    assert [o.get("name") for o in objects] == ["lower", "upper", "pin_lower-upper_1"]
    assert len(objects[0].findall(".//{*}triangle")) == lower.n_faces
    metrics = json.loads(files["metrics.json"])
    assert metrics["fragments"]["lower"]["faces"] == lower.n_faces
    assert metrics["fragments"]["lower"]["watertight"] is True
    assert metrics["fragments"]["upper"]["volume_mm3"] == pytest.approx(20 * 20 * 9.8)
    pair = metrics["pairs"]["lower|upper"]
    assert pair["overlap_volume_before_mm3"] == pytest.approx(160.0, rel=1e-5)
    assert pair["overlap_volume_after_mm3"] == pytest.approx(0.0, abs=1e-6)
    assert pair["max_overlap_depth_mm"] == pytest.approx(0.0, abs=1e-4)
    assert pair["gap_mean_mm"] == pytest.approx(0.2, abs=1e-4) and pair["gap_max_mm"] == pytest.approx(
        0.2, abs=1e-4
    )
    assert metrics["deviation"]["upper"]["max_mm"] == pytest.approx(0.6, abs=1e-4)
    assert set(metrics["deviation"]["upper"]) >= {"max_mm", "rms_mm"}
    assert metrics["print"]["lower"]["wall_mm"] == pytest.approx(10.0, abs=0.01)
    assert metrics["print_problems"] == []


def test_export_print_fails_loudly_on_an_open_or_thin_part():
    open_box = box([0, 0, 0], [5, 5, 5])
    open_box = Mesh(open_box.vertices, open_box.faces[:-3])
    thin = box([0, 0, 0], [10, 10, 0.3], 0.5)
    fragments = Fragments.from_dict({"open": open_box, "thin": thin})
    thin_wall = r"thin: processing made walls thin: 1 region, .*down to 0\.30 mm"  # no reference: new
    with pytest.raises(InputDataError, match=r"open: not watertight .*" + thin_wall):
        export_alone(fragments, min_wall_mm=0.8)
    files = export_alone(fragments, min_wall_mm=0.8, on_problem="warn")
    problems = json.loads(files["metrics.json"])["print_problems"]
    assert problems[0].startswith("open: not watertight") and sum(p.startswith("thin:") for p in problems) == 1
    assert all(p.startswith("thin:") or "open" in p for p in problems)  # the rest: how the open part reads back
    assert "assembly.3mf: open reads back with 5 open edges" in problems


def test_export_print_sanitises_part_names():
    fragments = Fragments.from_dict(
        {"left femur": box([0, 0, 0], [5, 5, 5]), "left/femur": box([9, 0, 0], [14, 5, 5])}
    )
    files = export_alone(fragments)
    assert {"fragments/left_femur.stl", "fragments/left_femur_1.stl"} <= set(files)
    assert set(json.loads(files["metrics.json"])["print"]) == {"left_femur", "left_femur_1"}


def test_gap_zones_from_the_overlap_map_labels():
    from bonegraph_nodes.overlap import DetectParams, overlap_detect

    fragments = blocks(-0.4)
    overlap = overlap_detect(fragments=fragments, params=DetectParams())["overlap"]
    labelled = gap_overlap(fragments=fragments, overlap=overlap, params=GapOverlapParams(zone_mm=0.2))
    by_distance = gap_overlap(fragments=fragments, overlap=None, params=GapOverlapParams(zone_mm=0.2))
    zone = np.isfinite(labelled["fragments"]["lower"].vertex_scalars["gap_mm"])
    labels = np.zeros(fragments["lower"].n_vertices, dtype=bool)
    labels[fragments["lower"].faces[overlap.zone("lower") > 0].ravel()] = True
    np.testing.assert_array_equal(
        zone, labels & (labelled["fragments"]["lower"].vertex_scalars["gap_mm"] <= 5.0)
    )
    row, plain = labelled["table"].rows[0], by_distance["table"].rows[0]
    assert row["max_overlap_depth_mm"] == pytest.approx(0.4, abs=1e-4)
    assert row["overlap_volume_mm3"] == pytest.approx(plain["overlap_volume_mm3"])
    other = blocks(-0.3)
    with pytest.raises(InputDataError, match="overlap map of 'lower' is for another mesh"):
        gap_overlap(
            fragments=Fragments.from_dict(
                {"lower": box([0, 0, 0], [20, 20, 10], 2.5), "upper": other["upper"]}
            ),
            overlap=overlap,
            params=GapOverlapParams(),
        )
