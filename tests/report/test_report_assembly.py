"""report.html's Assembly section and the assembly slider's scene, on three blocks (``report_cases``):
each step's pins, the steps in order with their directions, the verdict, a blocked step's warning,
the plan in the metrics and the slider's moves, last placed first."""

from __future__ import annotations

import re

import pytest
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap

from bonegraph.artifacts import Table
from bonegraph.report.html import direction_text
from bonegraph.report.metrics import assembly_steps, collect_metrics, metric_warnings
from bonegraph.report.viewer_scene import ASSEMBLY_MARGIN, viewer_scene
from report_cases import THREE_BLOCK_PINS, report_files, three_block_pin_meshes, three_block_plan, three_blocks


@pytest.fixture(scope="module")
def measured():
    blocks = three_blocks()
    gap = gap_overlap(fragments=blocks, overlap=None, params=GapOverlapParams())
    dev = deviation(fragments=gap["fragments"], reference=blocks, params=DeviationParams())
    return blocks, gap, dev


def report_text(measured, plan) -> str:
    """report.html of the three blocks with their pins and ``plan``, without the 3D view."""
    blocks, gap, dev = measured
    files = report_files(blocks, gap, gap, dev, pins=Table(THREE_BLOCK_PINS, "pins"), assembly=plan, viewer=False)
    return files["report.html"].decode()


def section_of(text: str, name: str) -> str:
    return re.search(rf'<section id="{name}">.*?</section>', text, re.DOTALL).group(0)


def test_each_step_has_the_placed_pins_onto_its_earlier_fragments():
    plan = three_block_plan().data
    rows = [*THREE_BLOCK_PINS, {"pin": "pin_side-upper_1", "fragment_a": "side", "fragment_b": "upper"}]
    steps = assembly_steps(plan, rows)
    assert [(s["fragment"], s["pins"]) for s in steps] == [
        ("lower", []),
        ("side", ["pin_lower-side_1"]),
        ("upper", ["pin_lower-upper_1", "pin_side-upper_1"]),  # the skipped side-upper row has no pin
    ]
    assert [{k: v for k, v in s.items() if k != "pins"} for s in steps] == plan["sequence"]
    onto_lower_only = {**plan, "sequence": [*plan["sequence"][:2], {**plan["sequence"][2], "onto": ["lower"]}]}
    assert assembly_steps(onto_lower_only, rows)[2]["pins"] == ["pin_lower-upper_1"]  # side-upper: in no step


def test_metrics_hold_the_plan_with_its_pins_and_warn_of_its_problems(measured):
    blocks = measured[0]
    assert collect_metrics(blocks)["assembly"] is None
    plan = three_block_plan(blocked=True).data
    metrics = collect_metrics(blocks, pins=list(THREE_BLOCK_PINS), assembly=plan)
    assert metrics["assembly"] == {**plan, "sequence": assembly_steps(plan, list(THREE_BLOCK_PINS))}
    assert "assembly: upper is blocked: no free direction out" in metric_warnings(metrics)


def test_directions_are_named_by_their_axis_when_close_to_one():
    assert direction_text([0.0, 0.0, -1.0]) == "(0.00, 0.00, -1.00) along -z"
    assert direction_text([0.99, 0.141, 0.0]) == "(0.99, 0.14, 0.00) along +x"  # 8 degrees off x
    assert direction_text([0.6, 0.0, 0.8]) == "(0.60, 0.00, 0.80)"
    assert direction_text([-0.0, -0.001, 1.0]) == "(0.00, 0.00, 1.00) along +z"
    assert direction_text(None) is None


def test_the_section_lists_the_steps_in_order_with_the_verdict(measured):
    section = section_of(report_text(measured, three_block_plan()), "assembly")
    assert '<p class="ok">The parts go together in 3 steps.</p>' in section
    rows = [re.findall(r"<td[^>]*>([^<]*)</td>", row) for row in re.findall(r"<tr><td.*?</tr>", section)]
    assert [row[:8] for row in rows] == [
        ["1", "lower", "–", "–", "0.000", "0.000", "0.000", "–"],
        ["2", "side", "(-1.00, 0.00, 0.00) along -x", "(1.00, 0.00, 0.00) along +x", "5.200", "0.000", "0.000",
         "pin_lower-side_1"],
        ["3", "upper", "(0.00, 0.00, -1.00) along -z", "(0.00, 0.00, 1.00) along +z", "5.000", "0.000", "0.000",
         "pin_lower-upper_1"],
    ]
    assert [row[9:] for row in rows] == [["base", "–"], ["free", "–"], ["free", "–"]]


def test_a_blocked_step_shows_its_warning_and_the_plan_does_not_assemble(measured):
    text = report_text(measured, three_block_plan(blocked=True))
    section = section_of(text, "assembly")
    assert '<p class="bad">Does not assemble: upper is blocked: no free direction out</p>' in section
    upper = re.findall(r"<td[^>]*>([^<]*)</td>", re.findall(r"<tr><td.*?</tr>", section)[2])
    assert upper[3] == "(0.60, 0.00, 0.80)" and upper[5] == "3.100" and upper[6] == "0.400"
    assert upper[9:] == ["blocked", "upper: every direction out hits side (best tried: 3.1 mm³ in the way)"]
    assert '<div class="warn">assembly: upper is blocked: no free direction out</div>' in section_of(text, "warnings")


def test_no_plan_no_section(measured):
    assert 'id="assembly"' not in report_text(measured, None)


def test_the_slider_takes_the_last_placed_out_first_with_its_pins(measured):
    blocks = measured[0]
    steps = assembly_steps(three_block_plan().data, list(THREE_BLOCK_PINS))
    meta, _ = viewer_scene(blocks, None, None, three_block_pin_meshes(), list(THREE_BLOCK_PINS), [], 60_000, steps)
    margin = ASSEMBLY_MARGIN * meta["radius"]
    assert meta["assembly"] == [
        {"fragment": "upper", "meshes": ["upper", "pin_lower-upper_1"], "direction": [0.0, 0.0, 1.0],
         "distance_mm": pytest.approx(5.0 + margin, abs=1e-4)},
        {"fragment": "side", "meshes": ["side", "pin_lower-side_1"], "direction": [1.0, 0.0, 0.0],
         "distance_mm": pytest.approx(5.2 + margin, abs=1e-4)},
    ]
    assert viewer_scene(blocks, None, None, None, [], [], 60_000)[0]["assembly"] == []  # no plan: no slider
