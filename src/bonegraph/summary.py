"""summary.py — the short table printed after a run, from the run's ``metrics.json``.

Uses the stable metric keys: ``fragments.<name>.{faces, watertight, volume_mm3}``,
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


def print_run_summary(out: Path) -> None:
    """Print the summary table of ``out/metrics.json`` if the run wrote one."""
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return
    lines = summary_lines(metrics)
    if lines:
        print("\n".join(lines))
