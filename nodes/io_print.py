"""Print export: binary STL per part, one 3MF with every part, metrics.json, print-readiness check."""

from __future__ import annotations

import json
from pathlib import PurePosixPath
from typing import Literal

from bonegraph.artifacts import Files, Fragments, Record, Table
from bonegraph.errors import InputDataError
from bonegraph.params import Params, param
from bonegraph.registry import node


class ExportPrintParams(Params):
    min_wall_mm: float = param(
        0.8, "Thinnest printable wall (ray thickness, lower median over each vertex's one-ring)", unit="mm", ge=0
    )
    min_thin_area_mm2: float = param(
        1.0, "Thin walls covering less surface than this are not reported", unit="mm2", ge=0
    )
    min_volume_mm3: float = param(1.0, "Smallest printable part", unit="mm3", ge=0)
    on_problem: Literal["error", "warn"] = param(
        "error",
        "A part that is not print-ready (open, too small, walls made thin by processing, or a pair the removal "
        "left overlapping or nearer than its clearance) stops the run (error) or is listed in metrics.json "
        "(warn); walls already thin in the reference never stop it",
    )


CLEARANCE_SLACK_MM = 0.01  # a pair this much nearer than its clearance still assembles (print tolerance)


def _apart_less_than_asked(row: dict) -> bool:
    """Whether a removal report's row (``pair_check`` columns and ``clearance_mm``) says the pair
    overlaps (>= 0.001 mm³) or lies nearer than its clearance by more than ``CLEARANCE_SLACK_MM``;
    a row without those columns counts as its ``passed`` says."""
    if "overlap_volume_mm3" not in row or "clearance_mm" not in row:
        return True
    return row["overlap_volume_mm3"] >= 1e-3 or row["min_surface_gap_mm"] < row["clearance_mm"] - CLEARANCE_SLACK_MM


@node(
    "io.export_print",
    version=4,
    inputs={
        "fragments": Fragments,
        "pins": Fragments | None,
        "gap": Record | None,
        "gap_before": Record | None,
        "deviation": Record | None,
        "pin_table": Table | None,
        "reference": Fragments | None,
        "removal": Table | None,
    },
    outputs={"files": Files},
    params=ExportPrintParams,
    libraries=("open3d-cpu",),
)
def export_print(
    *,
    fragments: Fragments,
    pins: Fragments | None,
    gap: Record | None,
    gap_before: Record | None,
    deviation: Record | None,
    pin_table: Table | None,
    reference: Fragments | None,
    params: ExportPrintParams,
    removal: Table | None = None,
) -> dict:
    """fragments/<name>.stl (pins beside), assembly.3mf with every part, metrics.json; checks printability.

    metrics.json keys are documented in bonegraph.report.metrics (fragments.<name>.faces /
    watertight / volume_mm3, pairs.<a>|<b>.overlap_volume_before_mm3 ..., deviation.<name>.max_mm /
    rms_mm) plus ``print.<part>`` with the readiness numbers (``thin_regions``: centroid_mm, area_mm2,
    min_mm, new, pin_hole_rim), ``print_problems`` and ``print_notes`` (thin walls the ``reference``
    already had, matched by part name, and the thin lips of pin holes; a part without a reference
    counts every thin wall as new), and ``dropped``: the specks the ``removal`` (an
    ``overlap.remove.*`` report) left out (fragment, volume_mm3, inside_share, warning). A pair that
    report says is not clean and that still overlaps or lies nearer than its clearance by more than
    ``CLEARANCE_SLACK_MM`` is a print problem: parts that do not assemble.
    """
    from bonegraph_nodes.io_export import unique_file_names

    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.io.threemf import threemf_bytes
    from bonegraph.report.metrics import collect_metrics
    from bonegraph.report.print_check import print_readiness

    parts = list(fragments.items()) + (list(pins.items()) if pins is not None else [])
    clash = sorted(set(fragments.names) & set(pins.names if pins is not None else ()))
    if clash:
        raise InputDataError(f"io.export_print: pins and fragments share the names {clash}; rename one side")
    paths = unique_file_names(Fragments.from_dict(dict(parts)), "fragments", ".stl")
    stems = {name: PurePosixPath(path).stem for name, path in paths.items()}
    readiness, problems, notes = {}, [], []
    pin_surfaces = [(pin.vertices, pin.faces) for _, pin in pins.items()] if pins is not None else []
    for name, mesh in parts:
        before = reference[name] if reference is not None and name in reference.names else None
        numbers, found, noted = print_readiness(
            name,
            mesh.vertices,
            mesh.faces,
            params.min_wall_mm,
            params.min_volume_mm3,
            (before.vertices, before.faces) if before is not None else None,
            params.min_thin_area_mm2,
            pin_surfaces if name in fragments.names else [],
        )
        readiness[stems[name]] = numbers
        problems += found
        notes += noted
    problems += [
        f"{row['pair']}: the removal left this pair {row['warning'].split(';')[0]}"
        for row in (removal.rows if removal is not None else ())
        if "pair" in row and not row.get("passed", True) and _apart_less_than_asked(row)
    ]
    if problems and params.on_problem == "error":
        raise InputDataError(
            "io.export_print: not print-ready: "
            + "; ".join(problems)
            + " (or set on_problem='warn' to export anyway)"
        )
    metrics = collect_metrics(
        fragments,
        reference=reference,
        gap=gap.data if gap else None,
        gap_before=gap_before.data if gap_before else None,
        deviation=deviation.data if deviation else None,
        pins=list(pin_table.rows) if pin_table else None,
    )
    metrics["print"] = readiness
    metrics["print_problems"] = problems
    metrics["print_notes"] = notes
    metrics["dropped"] = [
        {"fragment": row["dropped"], **{k: row[k] for k in ("volume_mm3", "inside_share", "warning")}}
        for row in (removal.rows if removal is not None else ())
        if "dropped" in row
    ]
    files = {paths[name]: write_binary_stl(mesh.vertices, mesh.faces) for name, mesh in parts}
    files["assembly.3mf"] = threemf_bytes((stems[name], mesh.vertices, mesh.faces) for name, mesh in parts)
    files["metrics.json"] = (json.dumps(Record(metrics).data, indent=2, sort_keys=True) + "\n").encode()
    return {"files": Files(files)}
