"""report/html.py — one self-contained HTML report (opens offline: inline CSS, base64 PNGs).

``build_report(metrics, figures, warnings)`` writes the summary tables per fragment and per
pair, the fracture-surface matches when given (``matches``), the pins, the assembly plan when
``metrics["assembly"]`` holds one (its steps in order, a one-line verdict), the print job when given
(each plate's parts, print time and filament as the slicer estimates them, or how to get them), the
interactive 3D view when given (``report/viewer.py``), the pictures and the warnings. It holds no patient
identifier: only fragment names and numbers go in.

The run manifest (per-node timings, cache hits) exists only after the scheduler has run
every node, so a node cannot include it. After a run, call
``add_run_section(html_text, manifest_dict)``: it puts the graph's node table (id, type,
upstream nodes, cache status, seconds) at the ``RUN_MARKER`` comment (or before ``</body>``),
replacing any run section added before, and returns the new text.
"""

from __future__ import annotations

import base64
import html
import math
import re

from bonegraph.report.metrics import placed_pins

RUN_MARKER = "<!-- bonegraph:run-section -->"
RUN_SECTION = re.compile(r"<section id=\"run\">.*?</section>", re.DOTALL)

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2em auto;max-width:1100px;color:#222}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f2f2f2}
td:first-child,th:first-child{text-align:left}
.warn{background:#fff4e0;border-left:4px solid #e69500;padding:.4em .8em;margin:.3em 0}
.ok{color:#2a7a2a}.bad{color:#b00020;font-weight:600}
figure{display:inline-block;margin:.6em;vertical-align:top}figcaption{font-size:.85em;max-width:640px}
img{max-width:100%;border:1px solid #ddd}
"""


def _cell(value: object) -> str:
    if value is None:
        return "<td>–</td>"
    if isinstance(value, bool):
        return f'<td class="{"ok" if value else "bad"}">{"yes" if value else "no"}</td>'
    if isinstance(value, float):
        return f"<td>{value:.3f}</td>" if abs(value) < 1e5 else f"<td>{value:.4g}</td>"
    return f"<td>{html.escape(str(value))}</td>"


def table_html(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """<table> of ``rows`` showing ``columns`` [(key, header)]; missing values show as –."""
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title in columns)
    body = "".join("<tr>" + "".join(_cell(row.get(key)) for key, _ in columns) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def image_html(caption: str, png: bytes) -> str:
    """<figure> with the PNG inlined as a base64 data URI."""
    data = base64.b64encode(png).decode("ascii")
    text = html.escape(caption)
    img = f'<img alt="{text}" src="data:image/png;base64,{data}">'
    return f"<figure>{img}<figcaption>{text}</figcaption></figure>"


FRAGMENT_COLUMNS = [
    ("name", "fragment"),
    ("faces_before", "faces before"),
    ("faces", "faces after"),
    ("watertight", "watertight"),
    ("manifold", "manifold"),
    ("volume_mm3", "volume mm³"),
    ("max_mm", "deviation max mm"),
    ("rms_mm", "deviation RMS mm"),
    ("outside_zone_max_mm", "max outside zone mm"),
]
PAIR_COLUMNS = [
    ("pair", "pair"),
    ("overlap_volume_before_mm3", "overlap before mm³"),
    ("overlap_volume_after_mm3", "overlap after mm³"),
    ("max_overlap_depth_mm", "max overlap depth mm"),
    ("overlap_area_mm2", "overlap area mm²"),
    ("gap_mean_mm", "gap mean mm"),
    ("gap_median_mm", "gap median mm"),
    ("gap_p95_mm", "gap p95 mm"),
    ("gap_max_mm", "gap max mm"),
    ("coverage", "coverage ≤0.5 mm"),
    ("protocol_gap_mean_mm", "line protocol gap mm"),
]
PIN_COLUMNS = [
    ("pin", "pin"),
    ("fragment_a", "from"),
    ("fragment_b", "into"),
    ("diameter_mm", "Ø mm"),
    ("hole_diameter_mm", "hole Ø mm"),
    ("length_mm", "length mm"),
    ("min_wall_mm", "min wall mm"),
    ("contact_area_mm2", "contact area mm²"),
]
SKIPPED_PIN_COLUMNS = [
    ("pair", "pair"),
    ("pin", "pin"),
    ("reason", "why skipped"),
    ("x_mm", "best site x mm"),
    ("y_mm", "y mm"),
    ("z_mm", "z mm"),
    ("min_wall_mm", "wall there mm"),
    ("contact_area_mm2", "contact area mm²"),
]
MATCH_COLUMNS = [
    ("fragment", "fragment"),
    ("onto", "onto"),
    ("score", "score"),
    ("final_score", "final score"),
    ("contact_fraction", "contact"),
    ("penetration_fraction", "penetration"),
    ("rms_mm", "RMS mm"),
    ("second_score", "runner-up score"),
    ("fracture_faces", "fracture faces"),
    ("match_change_rms_mm", "match moves it mm RMS"),
    ("match_change_rotation_deg", "and turns it deg"),
    ("applied", "applied"),
]


def matches_html(rows: list[dict]) -> str:
    """The reduction section: one row per fragment put back by its fracture surface (reduction order)."""
    shown = [{**row, "applied": row.get("applied", not row.get("ambiguous", False))} for row in rows]
    return (
        '<section id="matches"><h2>Reduction by fracture surfaces</h2>'
        "<p>In reduction order, each fragment onto the fragments already placed. Score = contact fraction "
        "(fracture area within the contact distance of the other fracture surface) − penetration fraction; "
        "final score = rescored against all the others once every fragment is placed. A doubtful match "
        "(ambiguous) is not applied: that fragment stays at its input pose, listed under Warnings.</p>"
        + (table_html(shown, MATCH_COLUMNS) if shown else "<p>No fragment was matched.</p>")
        + "</section>"
    )


ASSEMBLY_COLUMNS = [
    ("step", "step"),
    ("fragment", "fragment"),
    ("direction_in", "goes in along"),
    ("direction_out", "comes out along"),
    ("travel_mm", "travel mm"),
    ("drafted_mm3", "drafted mm³"),
    ("draft_depth_mm", "draft depth mm"),
    ("pins", "its pins"),
    ("min_clearance_mm", "least clearance mm"),
    ("status", "status"),
    ("warning", "warning"),
]
AXIS_TOLERANCE_DEG = 10.0  # a direction this close to an axis is named by it


def direction_text(vector: list[float] | None) -> str | None:
    """A unit vector (mesh / STL frame) as ``(0.60, 0.00, -0.80)``, with ``along -z`` added when it lies
    within AXIS_TOLERANCE_DEG of an axis; None stays None."""
    if vector is None:
        return None
    text = "(" + ", ".join(f"{round(c, 2) + 0.0:.2f}" for c in vector) + ")"  # + 0.0: no "-0.00"
    axis = max(range(3), key=lambda k: abs(vector[k]))
    if abs(vector[axis]) >= math.cos(math.radians(AXIS_TOLERANCE_DEG)):
        text += f" along {'+' if vector[axis] > 0 else '-'}{'xyz'[axis]}"
    return text


def assembly_verdict(plan: dict) -> str:
    """One line: the parts go together in N steps, or why they do not (the plan's problems)."""
    if plan["assembles"]:
        return f"The parts go together in {len(plan['sequence'])} steps."
    return "Does not assemble: " + ("; ".join(plan["problems"]) or "a fragment is blocked")


def assembly_row(number: int, step: dict) -> dict:
    """The table row of assembly step ``number`` (from 1): its directions in and out as text, its pins listed."""
    out = step["direction_out"]
    return {
        **step,
        "step": number,
        "direction_in": direction_text(None if out is None else [-c for c in out]),
        "direction_out": direction_text(out),
        "pins": ", ".join(step["pins"]) or None,
        "warning": step["warning"] or None,
    }


def assembly_html(plan: dict) -> str:
    """The Assembly section of ``metrics["assembly"]``: the verdict and one row per step in order."""
    rows = [assembly_row(number, step) for number, step in enumerate(plan["sequence"], start=1)]
    return (
        '<section id="assembly"><h2>Assembly</h2>'
        f'<p class="{"ok" if plan["assembles"] else "bad"}">{html.escape(assembly_verdict(plan))}</p>'
        "<p>The order in which the printed parts go together: the first is the base, each next one slides in "
        "along its direction (a unit vector in the STL frame) by its travel, with its pins (a pin goes in with "
        "the later-placed fragment of its interface). Drafted: volume taken off so that the part slides free; "
        "blocked: no direction is free, the one shown is the best tried.</p>"
        + table_html(rows, ASSEMBLY_COLUMNS)
        + "</section>"
    )


PLATE_COLUMNS = [
    ("file", "plate"),
    ("parts", "parts"),
    ("print_time", "print time"),
    ("filament_mm", "filament mm"),
    ("filament_cm3", "filament cm³"),
    ("filament_g", "filament g"),
    ("error", "slicer error"),
]
DURATION_UNITS = (("h", 3600), ("min", 60), ("s", 1))


def duration_text(seconds: float | None) -> str | None:
    """``3725`` s as ``1 h 2 min 5 s`` (units that are 0 left out; ``0 s``); None stays None."""
    if seconds is None:
        return None
    left, words = round(seconds), []
    for unit, size in DURATION_UNITS:
        if left >= size or (unit == "s" and not words):
            words.append(f"{left // size} {unit}")
            left %= size
    return " ".join(words)


def print_job_html(job: dict) -> str:
    """The Print job section of io.export_print's ``print_job``: one row per plate (file, parts, the
    slicer's print time and filament from its G-code, or its error line) and what sliced them, or
    how to get the estimates when nothing did."""
    plates = job["plates"]
    rows = [{**plate, "parts": ", ".join(plate["parts"]), "print_time": duration_text(plate.get("estimated_time_s"))}
            for plate in plates]
    sliced = any("estimated_time_s" in plate or "error" in plate for plate in plates)
    bed = " × ".join(f"{length:g}" for length in job["bed_mm"])
    slicer = (
        f"<p>Estimated by {html.escape(job['slicer'])} from the G-code of each plate (its default print, "
        "filament and printer settings; the default filament has no density, so no grams).</p>"
        if sliced
        else f'<p class="warn">{html.escape(job["slicer"])}</p>'
    )
    return (
        '<section id="print-job"><h2>Print job</h2>'
        f"<p>{sum(len(plate['parts']) for plate in plates)} parts on {len(plates)} "
        f"plate{'s' if len(plates) > 1 else ''} of {bed} mm, each part turned to its print orientation.</p>"
        + slicer
        + table_html(rows, PLATE_COLUMNS)
        + "</section>"
    )


def build_report(
    metrics: dict,
    figures: list[tuple[str, bytes]],
    warnings: list[str],
    title: str = "bonegraph report",
    viewer: str = "",
    matches: list[dict] | None = None,
    print_job: dict | None = None,
) -> str:
    """The report as one HTML string (see module doc); ``viewer`` is the 3D viewer's section
    (``report.viewer.viewer_section``), put before the pictures, or empty; ``matches`` the rows of
    reduce.match_fracture_surfaces' report, ``print_job`` io.export_print's record of that name
    (None: no such section)."""
    pins, skipped = placed_pins(metrics), metrics["pins"]["skipped"]
    fragment_rows = [
        {"name": name, **entry, **metrics["deviation"].get(name, {})}
        for name, entry in metrics["fragments"].items()
    ]
    pair_rows = [{"pair": pair, **entry} for pair, entry in metrics["pairs"].items()]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>{len(metrics['fragments'])} fragments, {len(metrics['pairs'])} fracture interfaces, "
        f"{len(pins)} pins" + (f", {len(skipped)} skipped" if skipped else "") + ".</p>",
        '<section id="warnings"><h2>Warnings</h2>',
        "".join(f'<div class="warn">{html.escape(w)}</div>' for w in warnings) or '<p class="ok">None.</p>',
        "</section>",
        '<section id="fragments"><h2>Fragments</h2>',
        table_html(fragment_rows, FRAGMENT_COLUMNS),
        "</section>",
        '<section id="pairs"><h2>Fracture interfaces</h2>',
        table_html(pair_rows, PAIR_COLUMNS) if pair_rows else "<p>No fragments touch.</p>",
        "<p>Gap statistics over the fracture-zone vertices with a gap; overlap depth and area "
        "where a zone lies inside its counterpart; coverage = share of the zone area within "
        "0.5 mm of the counterpart; overlap volumes are exact Boolean intersections.</p></section>",
    ]
    if matches is not None:
        parts.append(matches_html(matches))
    if pins or skipped:
        parts += [
            '<section id="pins"><h2>Pins</h2>',
            table_html(pins, PIN_COLUMNS) if pins else "<p>No pin placed.</p>",
            (
                "<h3>Skipped</h3><p>No safe site (the hole would break through or thin the cortex) or too "
                "little contact: the parts are exported without these pins.</p>"
                + table_html(skipped, SKIPPED_PIN_COLUMNS)
            )
            if skipped
            else "",
            "</section>",
        ]
    if metrics["assembly"] is not None:
        parts.append(assembly_html(metrics["assembly"]))
    if print_job is not None:
        parts.append(print_job_html(print_job))
    parts += [
        viewer,
        '<section id="pictures"><h2>Pictures</h2>',
        "".join(image_html(c, p) for c, p in figures),
        "</section>",
        RUN_MARKER,
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def _upstream(node: dict) -> list[str]:
    """Upstream node ids of a graph-file node entry (``"node.port"`` references)."""
    refs = []
    for value in (node.get("inputs") or {}).values():
        for ref in value if isinstance(value, list) else [value]:
            if isinstance(ref, str):
                refs.append(ref.split(".")[0] if not ref.startswith("$") else ref)
    return sorted(set(refs))


def add_run_section(html_text: str, manifest: dict) -> str:
    """``html_text`` with the run's node table (timings, cache hits) from ``manifest`` inserted."""
    graph_nodes = ((manifest.get("graph") or {}).get("resolved") or {}).get("nodes", {})
    rows = []
    for entry in manifest.get("nodes", []):
        rows.append(
            {
                "id": entry.get("id"),
                "type": entry.get("type"),
                "upstream": ", ".join(_upstream(graph_nodes.get(entry.get("id"), {}))),
                "status": entry.get("status"),
                "seconds": entry.get("seconds"),
            }
        )
    hits = sum(1 for r in rows if r["status"] == "hit")
    graph_name = (manifest.get("graph") or {}).get("name") or ""
    section = (
        '<section id="run"><h2>Run</h2>'
        f"<p>Graph {html.escape(str(graph_name))}: {len(rows)} nodes, {hits} cache hits, "
        f"{float(manifest.get('seconds') or 0.0):.2f} s in total "
        f"({html.escape(str(manifest.get('executor', '')))} executor, status "
        f"{html.escape(str(manifest.get('status', '')))}).</p>"
        + table_html(
            rows,
            [
                ("id", "node"),
                ("type", "type"),
                ("upstream", "inputs from"),
                ("status", "cache"),
                ("seconds", "seconds"),
            ],
        )
        + "</section>"
    )
    if RUN_SECTION.search(html_text):
        return RUN_SECTION.sub(lambda _: section, html_text, count=1)
    if RUN_MARKER in html_text:
        return html_text.replace(RUN_MARKER, section + "\n" + RUN_MARKER, 1)
    return html_text.replace("</body>", section + "\n</body>", 1)
