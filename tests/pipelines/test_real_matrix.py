"""The real-data matrix (bench/real_matrix.py) on one case of each real data set: every shipped
print graph and removal variant that applies finishes with parts, zero residual overlap between
the exported fragments and at least the requested clearance. ``make matrix`` runs all cases.

Every row here must finish clean: a row that stops is a defect to fix, not to mark as expected."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

PROJECT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(PROJECT / "bench"))
from real_matrix import real_cases, run_case, write_variants  # noqa: E402

GRAPHS = {
    "fi_462844": ("stl_fix+project", "stl_fix+boolean", "stl_fix+laplacian", "tibial_pcl_avulsion"),
    "fi_466654": ("stl_fix+project", "stl_fix+boolean"),  # eight fragments: a host pushed clear of one towards another
    "sunk_104375": ("stl_fix+project", "stl_fix+boolean", "stl_fix+laplacian"),
    "lhdl_patella_r": ("stl_fix+project", "stl_fix+boolean", "stl_fix+laplacian"),
    "fsn_004_SA": ("labels_to_print+project", "labels_to_print+boolean", "labels_to_print+laplacian"),
    "dicom_vhf": ("ct_to_fragments",),
}
CLEARANCE_MM = 0.2
ROWS = [pytest.param(case, graph, id=f"{case}-{graph}") for case, graphs in GRAPHS.items() for graph in graphs]


@pytest.fixture(scope="module")
def matrix(shared_data, tmp_path_factory):
    work = tmp_path_factory.mktemp("real_matrix")
    write_variants(work)
    return work, {case.name: case for case in real_cases(work) if case.name in GRAPHS}


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize(("case", "graph"), ROWS)
def test_a_shipped_graph_finishes_clean_on_a_real_case(matrix, case, graph):
    work, cases = matrix
    assert f"{graph}.json" in cases[case].graphs
    row = run_case(cases[case], f"{graph}.json", work)
    assert row["finished"], row["error"]
    assert row["parts"] >= 2, row
    if "residual_overlap_mm3" in row:  # a print graph: measured from its exported parts
        assert row["residual_overlap_mm3"] < 0.001, row
        assert row["min_clearance_mm"] >= CLEARANCE_MM - 0.01, row
        assert row["volume_loss_max_pct"] < 50.0, row
