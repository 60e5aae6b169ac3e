"""summary.py — what is printed after a run: the nodes' warnings and a short metrics table.

A node warns by a non-empty ``warning`` value in a row of a ``Table`` it outputs (mesh.clean,
connect.pins, reduce.icp, ...); ``run_warnings`` collects them from every node of the run,
computed or cached alike. The table comes from the run's ``metrics.json`` and uses the stable
metric keys: ``fragments.<name>.{faces, watertight, volume_mm3}``,
``pairs.<a>|<b>.{overlap_volume_before_mm3, overlap_volume_after_mm3, gap_mean_mm, gap_max_mm}``,
``deviation.<name>.{max_mm, rms_mm}``, then the lines of ``print_notes`` and ``print_problems``.
"""

from __future__ import annotations

import json
from pathlib import Path


def _number(value: object, digits: int = 3) -> str:
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, (int, float)):
        return f"{value:.{digits}f}" if isinstance(value, float) else str(value)
    return "-"


def summary_lines(metrics: dict) -> list[str]:
    """Plain-text table lines (fragments, then pairs); empty when nothing is known."""
    lines = []
    fragments = metrics.get("fragments") or {}
    deviation = metrics.get("deviation") or {}
    if fragments:
        lines.append(
            f"{'fragment':<16}{'faces':>9}{'watertight':>12}{'volume mm3':>13}"
            f"{'dev max mm':>12}{'dev rms mm':>12}"
        )
        for name, row in fragments.items():
            dev = deviation.get(name) or {}
            lines.append(
                f"{name:<16}{_number(row.get('faces')):>9}{_number(row.get('watertight')):>12}"
                f"{_number(row.get('volume_mm3'), 1):>13}"
                f"{_number(dev.get('max_mm')):>12}{_number(dev.get('rms_mm')):>12}"
            )
    pairs = metrics.get("pairs") or {}
    if pairs:
        lines.append(
            f"{'pair':<28}{'overlap mm3 before':>20}{'after':>10}{'gap mean mm':>13}{'gap max mm':>12}"
        )
        for name, row in pairs.items():
            lines.append(
                f"{name:<28}{_number(row.get('overlap_volume_before_mm3')):>20}"
                f"{_number(row.get('overlap_volume_after_mm3'), 4):>10}{_number(row.get('gap_mean_mm')):>13}"
                f"{_number(row.get('gap_max_mm')):>12}"
            )
    lines += [f"print note: {note}" for note in metrics.get("print_notes") or ()]
    lines += [f"print problem: {problem}" for problem in metrics.get("print_problems") or ()]
    return lines


def run_warnings(result) -> list[str]:
    """``node 'id' (type): warning`` for every warning in the tables the nodes of ``result``
    (a scheduler ``RunResult``) produced, in graph order."""
    from bonegraph.artifacts import Table
    from bonegraph.registry import get_node

    lines = []
    for node_id, state in result.states.items():
        node_type = result.graph.nodes[node_id].type
        ports = get_node(node_type).outputs
        for port, artifact_hash in state.outputs.items():
            if Table not in ports[port].types:
                continue
            for row in result.cache.get(artifact_hash).rows:
                if row.get("warning"):
                    lines.append(f"node '{node_id}' ({node_type}): {row['warning']}")
    return lines


def print_run_summary(out: Path) -> None:
    """Print the summary table of ``out/metrics.json`` if the run wrote one."""
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return
    lines = summary_lines(metrics)
    if lines:
        print("\n".join(lines))
