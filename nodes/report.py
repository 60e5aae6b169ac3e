"""Report node: one self-contained HTML file with tables, a 3D view, pictures and warnings of a run."""

from __future__ import annotations

from bonegraph.artifacts import Files, Fragments, Record, Table
from bonegraph.artifacts.overlap import OverlapMap
from bonegraph.params import Params, param
from bonegraph.registry import node


class ReportParams(Params):
    title: str = param("bonegraph report", "Heading of the report (put no patient identifier here)")
    limit_mm: float = param(1.0, "Colour scale of the signed-gap pictures and view: ± this value", unit="mm", gt=0)
    deviation_warn_mm: float = param(
        0.5, "Warn when a fragment moved more than this outside its fracture zone", unit="mm", gt=0
    )
    viewer: bool = param(True, "Embed the interactive 3D view (false: tables and pictures only, for very large cases)")
    viewer_faces: int = param(
        60_000, "Faces per mesh in the 3D view at most (quadric decimation; the STL keeps all)", ge=500, le=1_000_000
    )


@node(
    "report.html",
    version=5,
    inputs={
        "fragments": Fragments,
        "reference": Fragments | None,
        "overlap": OverlapMap | None,
        "gap": Record | None,
        "gap_before": Record | None,
        "deviation": Record | None,
        "pins": Table | None,
        "pin_meshes": Fragments | None,
        "matches": Table | None,
        "unreduced": Fragments | None,
        "assembly": Record | None,
        "print_job": Record | None,
    },
    outputs={"files": Files, "viewer": Table},
    params=ReportParams,
    libraries=("matplotlib", "pymeshlab", "npm:three"),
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
    overlap: OverlapMap | None = None,
    pin_meshes: Fragments | None = None,
    matches: Table | None = None,
    unreduced: Fragments | None = None,
    assembly: Record | None = None,
    print_job: Record | None = None,
) -> dict:
    """report.html: tables per fragment and pair, a 3D view, pictures coloured by signed gap, histograms, warnings.

    Wire ``fragments`` from evaluate.deviation run on evaluate.gap_overlap's fragments (their
    ``gap_mm`` and ``deviation_mm`` scalars colour the pictures and the view), ``gap`` /
    ``gap_before`` from evaluate.gap_overlap after / before overlap removal, ``reference`` with
    the input fragments (faces before; the view's before state, coloured by their ``gap_mm`` when
    they come from evaluate.gap_overlap), ``overlap`` from overlap.detect on them (the overlap
    regions the view highlights), ``pin_meshes`` from connect.pins, ``matches`` from
    reduce.match_fracture_surfaces (its report: a table of each match's score, the ambiguous
    poses also listed as warnings), ``unreduced`` with the fragments before the reduction (with
    ``reference``, the reduced ones: the before / after reduction pictures), ``assembly`` from
    connect.assembly (its plan: the Assembly section, the steps with their pins, the view's assembly
    slider taking the parts out last placed first; its problems also listed as warnings), ``print_job``
    from io.export_print (the Print job section: each plate's parts, print time and filament, or how
    to get them; a plate the slicer refused also listed as a warning). The
    ``viewer`` table says whether the view is embedded and how many faces it shows (its warning,
    printed after the run, says why not when three.js is not installed). The per-node timings are
    added after the run with ``bonegraph.report.html.add_run_section(text, manifest)``.
    """
    from bonegraph.report.figures import deviation_scale_mm, reduction_figures, report_figures
    from bonegraph.report.html import build_report
    from bonegraph.report.metrics import collect_metrics, metric_warnings

    metrics = collect_metrics(
        fragments,
        reference=reference,
        gap=gap.data if gap else None,
        gap_before=gap_before.data if gap_before else None,
        deviation=deviation.data if deviation else None,
        pins=list(pins.rows) if pins else None,
        assembly=assembly.data if assembly else None,
    )
    warnings = metric_warnings(metrics, params.deviation_warn_mm)
    match_rows = list(matches.rows) if matches else None
    warnings += [row["warning"] for row in match_rows or () if row.get("warning")]
    if gap is None:
        warnings.append("no gap/overlap evaluation was wired: the pictures show no fracture zones")
    plates = print_job.data["plates"] if print_job else []
    warnings += [f"{plate['file']} does not slice: {plate['error']}" for plate in plates if plate.get("error")]
    figures = report_figures(
        fragments, list(metrics["pairs"]), deviation.data if deviation else None, params.limit_mm
    )
    if unreduced is not None and reference is not None:
        figures = reduction_figures(unreduced, reference) + figures
    section, row = "", {"viewer": "left out (viewer: false)"}
    if params.viewer:
        from bonegraph.report.viewer import ViewerUnavailable, viewer_section
        from bonegraph.report.viewer_scene import viewer_scene

        try:
            meta, packed = viewer_scene(
                fragments, reference, overlap, pin_meshes, list(pins.rows) if pins else [],
                list(metrics["pairs"]), params.viewer_faces, (metrics["assembly"] or {}).get("sequence"),
            )
            section = viewer_section(meta, packed, params.limit_mm, deviation_scale_mm(fragments))
            row = {
                "viewer": "embedded",
                "faces_input": sum(m["faces_input"] for m in meta["meshes"]),
                "faces_shown": sum(m["faces_shown"] for m in meta["meshes"]),
            }
        except ViewerUnavailable as missing:
            warnings.append(str(missing))
            row = {"viewer": "unavailable", "warning": str(missing)}
    text = build_report(metrics, figures, warnings, params.title, section, matches=match_rows,
                        print_job=print_job.data if print_job else None)
    return {"files": Files({"report.html": text.encode("utf-8")}), "viewer": Table([row], title="3D viewer")}
