"""Report node: one self-contained HTML file with tables, pictures and warnings of a run."""

from __future__ import annotations

from bonegraph.artifacts import Files, Fragments, Record, Table
from bonegraph.params import Params, param
from bonegraph.registry import node


class ReportParams(Params):
    title: str = param("bonegraph report", "Heading of the report (put no patient identifier here)")
    limit_mm: float = param(1.0, "Colour scale of the signed-gap pictures: ± this value", unit="mm", gt=0)
    deviation_warn_mm: float = param(
        0.5, "Warn when a fragment moved more than this outside its fracture zone", unit="mm", gt=0
    )


@node(
    "report.html",
    version=1,
    inputs={
        "fragments": Fragments,
        "reference": Fragments | None,
        "gap": Record | None,
        "gap_before": Record | None,
        "deviation": Record | None,
        "pins": Table | None,
    },
    outputs={"files": Files},
    params=ReportParams,
    libraries=("matplotlib",),
)
def report_html(
    *,
    fragments: Fragments,
    reference: Fragments | None,
    gap: Record | None,
    gap_before: Record | None,
    deviation: Record | None,
    pins: Table | None,
    params: ReportParams,
) -> dict:
    """report.html: per-fragment and per-pair tables, pictures coloured by signed gap, histograms, warnings.

    Wire ``fragments`` from evaluate.gap_overlap (its ``gap_mm`` scalars colour the pictures),
    ``gap`` / ``gap_before`` from evaluate.gap_overlap after / before overlap removal,
    ``reference`` with the input fragments (faces before). The per-node timings are added
    after the run with ``bonegraph.report.html.add_run_section(text, manifest)``.
    """
    from bonegraph.report.figures import report_figures
    from bonegraph.report.html import build_report
    from bonegraph.report.metrics import collect_metrics, metric_warnings

    metrics = collect_metrics(
        fragments,
        reference=reference,
        gap=gap.data if gap else None,
        gap_before=gap_before.data if gap_before else None,
        deviation=deviation.data if deviation else None,
        pins=list(pins.rows) if pins else None,
    )
    warnings = metric_warnings(metrics, params.deviation_warn_mm)
    if gap is None:
        warnings.append("no gap/overlap evaluation was wired: the pictures show no fracture zones")
    figures = report_figures(
        fragments, list(metrics["pairs"]), deviation.data if deviation else None, params.limit_mm
    )
    text = build_report(metrics, figures, warnings, params.title)
    return {"files": Files({"report.html": text.encode("utf-8")})}
