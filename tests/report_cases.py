"""Shared setup of the report and print-export tests: box-shaped fragments, the report of a
measured pair and the print export called with nothing but what a test is about."""

from __future__ import annotations

import numpy as np
import trimesh
from bonegraph_nodes.io_print import ExportPrintParams, export_print
from bonegraph_nodes.report import ReportParams, report_html

from bonegraph.artifacts import Fragments, Mesh, Table


def box(lo, hi, edge_mm: float = 1.25) -> Mesh:
    """A closed box from corner ``lo`` to ``hi`` (mm), its faces subdivided to ``edge_mm`` edges."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, edge_mm)
    mesh = trimesh.Trimesh(v, f, process=True)
    return Mesh(mesh.vertices, mesh.faces)


def report_files(
    reference: Fragments, gap_before: dict, gap_after: dict, dev: dict, overlap=None, matches: Table | None = None,
    **params
) -> dict[str, bytes]:
    """The files of report.html on the outputs of evaluate.gap_overlap (before and after removal)
    and evaluate.deviation, without pins; ``matches`` a reduce.match_fracture_surfaces report;
    ``params`` as for ReportParams."""
    measured = {"gap": gap_after["metrics"], "gap_before": gap_before["metrics"], "deviation": dev["metrics"]}
    files = report_html(
        fragments=dev["fragments"], reference=reference, pins=None, overlap=overlap, matches=matches,
        params=ReportParams(**params),
        **measured,
    )
    return files["files"].files


def export_alone(
    fragments: Fragments, reference: Fragments | None = None, removal: Table | None = None, **params
) -> dict[str, bytes]:
    """The files io.export_print writes for ``fragments`` with no pins and no measurements."""
    nothing = dict.fromkeys(("pins", "gap", "gap_before", "deviation", "pin_table"))
    params = ExportPrintParams(**params)
    files = export_print(fragments=fragments, reference=reference, removal=removal, params=params, **nothing)
    return files["files"].files
