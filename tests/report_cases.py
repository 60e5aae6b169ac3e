"""Shared setup of the report and print-export tests: box-shaped fragments, the report of a
measured pair and the print export called with nothing but what a test is about."""

from __future__ import annotations

import numpy as np
import trimesh
from bonegraph_nodes.io_print import ExportPrintParams, export_print
from bonegraph_nodes.report import ReportParams, report_html

from bonegraph.artifacts import Fragments, Mesh, Record, Table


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
    pins: Table | None = None, pin_meshes: Fragments | None = None, assembly: Record | None = None,
    print_job: Record | None = None, **params
) -> dict[str, bytes]:
    """The files of report.html on the outputs of evaluate.gap_overlap (before and after removal)
    and evaluate.deviation; ``matches`` a reduce.match_fracture_surfaces report, ``pins`` /
    ``pin_meshes`` connect.pins' table and meshes, ``assembly`` a connect.assembly plan,
    ``print_job`` io.export_print's record (all None: not wired); ``params`` as for ReportParams."""
    measured = {"gap": gap_after["metrics"], "gap_before": gap_before["metrics"], "deviation": dev["metrics"]}
    files = report_html(
        fragments=dev["fragments"], reference=reference, pins=pins, overlap=overlap, matches=matches,
        pin_meshes=pin_meshes, assembly=assembly, print_job=print_job, params=ReportParams(**params),
        **measured,
    )
    return files["files"].files


def three_blocks() -> Fragments:
    """Three blocks 0.2 mm apart: ``lower`` (20 x 20 x 10 mm), ``side`` beside it and ``upper`` on it."""
    return Fragments.from_dict(
        {
            "lower": box([0, 0, 0], [20, 20, 10]),
            "side": box([20.2, 0, 0], [30, 20, 20]),
            "upper": box([0, 0, 10.2], [20, 20, 20]),
        }
    )


THREE_BLOCK_PINS = (  # pins of three_blocks: lower-side and lower-upper placed, side-upper skipped
    {"pin": "pin_lower-side_1", "fragment_a": "lower", "fragment_b": "side", "status": "placed"},
    {"pin": "pin_lower-upper_1", "fragment_a": "lower", "fragment_b": "upper", "status": "placed"},
    {"pin": None, "fragment_a": "side", "fragment_b": "upper", "status": "skipped", "reason": "too little contact"},
)


def three_block_pin_meshes() -> Fragments:
    """The meshes of the two placed THREE_BLOCK_PINS, each across its interface."""
    return Fragments.from_dict(
        {"pin_lower-side_1": box([15, 9, 4], [25, 11, 6], 0.5), "pin_lower-upper_1": box([9, 9, 5], [11, 11, 15], 0.5)}
    )


def three_block_plan(blocked: bool = False) -> Record:
    """A connect.assembly plan of three_blocks: lower first, side in along -x, upper in along -z onto
    both; ``blocked``: upper has no free direction (its best one tried tilted)."""
    upper = {"fragment": "upper", "direction_out": [0.0, 0.0, 1.0], "onto": ["lower", "side"], "travel_mm": 5.0,
             "drafted_mm3": 0.0, "draft_depth_mm": 0.0, "status": "free", "min_clearance_mm": 0.2, "warning": ""}
    if blocked:
        upper.update(direction_out=[0.6, 0.0, 0.8], drafted_mm3=3.1, draft_depth_mm=0.4, status="blocked",
                     warning="upper: every direction out hits side (best tried: 3.1 mm³ in the way)")
    sequence = [
        {"fragment": "lower", "direction_out": None, "onto": [], "travel_mm": 0.0, "drafted_mm3": 0.0,
         "draft_depth_mm": 0.0, "status": "base", "min_clearance_mm": None, "warning": ""},
        {"fragment": "side", "direction_out": [1.0, 0.0, 0.0], "onto": ["lower"], "travel_mm": 5.2,
         "drafted_mm3": 0.0, "draft_depth_mm": 0.0, "status": "free", "min_clearance_mm": 0.2, "warning": ""},
        upper,
    ]
    problems = ["upper is blocked: no free direction out"] if blocked else []
    return Record({"sequence": sequence, "assembles": not blocked, "problems": problems, "seconds": 1.4})


def export_outputs(
    fragments: Fragments, reference: Fragments | None = None, removal: Table | None = None, **params
) -> dict:
    """The outputs of io.export_print (files, print_job) for ``fragments`` with no pins and no measurements."""
    nothing = dict.fromkeys(("pins", "gap", "gap_before", "deviation", "pin_table"))
    return export_print(fragments=fragments, reference=reference, removal=removal, params=ExportPrintParams(**params),
                        **nothing)


def export_alone(
    fragments: Fragments, reference: Fragments | None = None, removal: Table | None = None, **params
) -> dict[str, bytes]:
    """The files io.export_print writes for ``fragments`` with no pins and no measurements."""
    return export_outputs(fragments, reference, removal, **params)["files"].files
