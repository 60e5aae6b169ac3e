"""report.html's Print job section on io.export_print's ``print_job`` record: each plate's parts,
print time and filament, a plate the slicer refuses as a warning, how to get the estimates
without the slicer; and the export's record itself, sliced or not."""

from __future__ import annotations

import json
import re

import pytest
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap

from bonegraph.artifacts import Fragments, Record
from bonegraph.io.slicer import INSTALL_HINT
from bonegraph.report.html import duration_text
from report_cases import box, export_outputs, report_files

PARTS = ["lower", "upper", "pin_lower-upper_1"]
SLICED = {  # as io.export_print writes it for one plate sliced by PrusaSlicer 2.5.0
    "bed_mm": [250.0, 210.0],
    "plates": [{"file": "plate.3mf", "parts": PARTS, "estimated_time_s": 3205, "filament_mm": 4683.51,
                "filament_cm3": 11.27, "filament_g": None}],
    "slicer": "prusa-slicer 2.5.0+UNKNOWN",
}


@pytest.fixture(scope="module")
def measured():
    blocks = Fragments.from_dict({"lower": box([0, 0, 0], [20, 20, 10]), "upper": box([0, 0, 10.2], [20, 20, 20])})
    gap = gap_overlap(fragments=blocks, overlap=None, params=GapOverlapParams())
    dev = deviation(fragments=gap["fragments"], reference=blocks, params=DeviationParams())
    return blocks, gap, dev


def report_text(measured, job: dict | None) -> str:
    """report.html of two blocks with the print job ``job`` (None: not wired), without the 3D view."""
    blocks, gap, dev = measured
    files = report_files(blocks, gap, gap, dev, print_job=None if job is None else Record(job), viewer=False)
    return files["report.html"].decode()


def section_rows(text: str, name: str) -> tuple[str, list[list[str]]]:
    """The section ``name`` of report ``text`` and its table's body rows as cell texts."""
    section = re.search(rf'<section id="{name}">.*?</section>', text, re.DOTALL).group(0)
    return section, [re.findall(r"<td[^>]*>([^<]*)</td>", row) for row in re.findall(r"<tr><td.*?</tr>", section)]


def test_durations_read_in_hours_minutes_and_seconds():
    assert duration_text(3205) == "53 min 25 s"
    assert duration_text(3725.4) == "1 h 2 min 5 s"
    assert duration_text(7200) == "2 h"
    assert duration_text(3605) == "1 h 5 s"
    assert duration_text(0) == "0 s"
    assert duration_text(None) is None


def test_each_plate_shows_its_parts_print_time_and_filament(measured):
    section, rows = section_rows(report_text(measured, SLICED), "print-job")
    assert rows == [["plate.3mf", "lower, upper, pin_lower-upper_1", "53 min 25 s", "4683.510", "11.270", "–", "–"]]
    assert "3 parts on 1 plate of 250 × 210 mm" in section
    assert "Estimated by prusa-slicer 2.5.0+UNKNOWN from the G-code of each plate" in section


def test_without_the_slicer_the_section_says_how_to_get_the_estimates(measured):
    job = {**SLICED, "plates": [{"file": "plate.3mf", "parts": PARTS}], "slicer": INSTALL_HINT}
    section, rows = section_rows(report_text(measured, job), "print-job")
    assert rows == [["plate.3mf", "lower, upper, pin_lower-upper_1", "–", "–", "–", "–", "–"]]
    assert f'<p class="warn">{INSTALL_HINT}</p>' in section and "Estimated by" not in section


def test_a_plate_the_slicer_refuses_is_listed_and_warned_of(measured):
    refused = {"file": "plate_2.3mf", "parts": ["side"],
               "error": "prusa-slicer exit 1: There is an object with no extrusions in the first layer."}
    text = report_text(measured, {**SLICED, "plates": [*SLICED["plates"], refused]})
    _, rows = section_rows(text, "print-job")
    assert rows[1] == ["plate_2.3mf", "side", "–", "–", "–", "–", refused["error"]]
    warnings, _ = section_rows(text, "warnings")
    assert f"plate_2.3mf does not slice: {refused['error']}" in warnings


def test_no_print_job_wired_no_section(measured):
    assert 'id="print-job"' not in report_text(measured, None)


def test_the_export_gives_its_print_job_record_as_metrics_json_holds_it(measured, monkeypatch):
    blocks = measured[0]
    off = export_outputs(blocks, slice="off")
    assert off["print_job"].data == json.loads(off["files"].files["metrics.json"])["print_job"]
    assert off["print_job"].data["slicer"].startswith("not sliced (slice='off')")
    monkeypatch.setenv("PATH", "")  # no prusa-slicer to be found
    absent = export_outputs(blocks)["print_job"].data
    assert absent["slicer"] == INSTALL_HINT and absent["bed_mm"] == [250.0, 210.0]
    assert absent["plates"] == [{"file": "plate.3mf", "parts": ["lower", "upper"]}]
    section, _ = section_rows(report_text(measured, absent), "print-job")
    assert "2 parts on 1 plate of 250 × 210 mm" in section and INSTALL_HINT in section
