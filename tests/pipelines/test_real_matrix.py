"""The real-data matrix (bench/real_matrix.py) on one case of each real data set: every shipped
print graph and removal variant that applies finishes with parts, zero residual overlap between
the exported fragments and at least the requested clearance. ``make bench`` runs all cases."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

PROJECT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(PROJECT / "bench"))
CASES = ("fi_462844", "sunk_104375", "lhdl_patella_r", "fsn_004_SA", "dicom_vhf")
CLEARANCE_MM = 0.2


@pytest.fixture(scope="module")
def matrix(shared_data, tmp_path_factory):
    from real_matrix import _write_variants, real_cases

    work = tmp_path_factory.mktemp("real_matrix")
    _write_variants(work)
    return work, {case.name: case for case in real_cases(work) if case.name in CASES}


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize("case", CASES)
def test_every_print_graph_finishes_clean_on_a_real_case(matrix, case):
    from real_matrix import run_case

    work, cases = matrix
    for graph in cases[case].graphs:
        row = run_case(cases[case], graph, work)
        assert row["finished"], row
        assert row["parts"] >= 2, row
        if "residual_overlap_mm3" in row:
            assert row["residual_overlap_mm3"] < 0.001, row
            assert row["min_clearance_mm"] >= CLEARANCE_MM - 0.01, row
            assert row["volume_loss_max_pct"] < 50.0, row
