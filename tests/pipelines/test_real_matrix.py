"""The real-data matrix (bench/real_matrix.py) on one case of each real data set: every shipped
print graph and removal variant that applies finishes with parts, zero residual overlap between
the exported fragments and at least the requested clearance. ``make matrix`` runs all cases.

Every row here must finish clean: a row that stops is a defect to fix; the one known defect is
listed with the issue that fixes it (strict: its row fails once it passes)."""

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
    "fsn_002_LI_mirror_print": ("labels_to_print_mirror",),  # onto the mirrored intact other side
}
CLEARANCE_MM = 0.2
KNOWN_DEFECTS = {  # (case, graph): the open issue that fixes it; strict: the row fails the day it passes
    ("fi_466654", "stl_fix+boolean"): "issue 34 (closed as read back): the Boolean removal leaves 466654_2 with "
    "slivers that weld into a non-manifold edge no local repair reads back clean; the export stops naming it",
}
ROWS = [pytest.param(case, graph, id=f"{case}-{graph}",
                     marks=[pytest.mark.xfail(reason=KNOWN_DEFECTS[case, graph], strict=True)]
                     if (case, graph) in KNOWN_DEFECTS else [])
        for case, graphs in GRAPHS.items() for graph in graphs]


@pytest.fixture(scope="module")
def matrix(shared_data, tmp_path_factory):
    work = tmp_path_factory.mktemp("real_matrix")
    write_variants(work)
    wanted = set(GRAPHS) | {case for case, _ in AUTO_ROWS}
    return work, {case.name: case for case in real_cases(work) if case.name in wanted}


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
        assert row["assembles"], row  # the plan: every fragment slides in along one proved direction
        assert row["widest_pin_spread_deg"] < 0.01, row  # every pin of an interface along it
        assert row.get("slices", True), row  # every plate sliced, where prusa-slicer is installed
        for judge in ("assembly_check", "print_check"):  # the independent checks, where ../shared/tools has them
            assert row.get(judge, "ok").startswith("ok"), row[judge]


FAR_MM = 10.0  # the fragments of these cases sit where they broke (FracSegNet) or are intact bones (DICOM)
AUTO_ROWS = [("fsn_004_LI", "labels_to_print_auto"), ("fsn_004_SA", "labels_to_print_auto")]


def match_until_match(matrix, case: str, graph: str):
    """(the match node's report rows, its transforms) of ``graph`` run on ``case`` up to its match."""
    import bonegraph.scheduler
    from bonegraph.cache import Cache

    work, cases = matrix
    cache = work / "cache" / case
    result = bonegraph.scheduler.run(work / "graphs" / f"{graph}.json", until="match", executor="serial",
                                     cache_dir=cache, inputs={k: str(v) for k, v in cases[case].inputs.items()})
    (node,) = [n for n in result.manifest["nodes"] if n["id"] == "match"]
    return Cache(cache).get(node["outputs"]["report"]).rows, Cache(cache).get(node["outputs"]["transforms"])


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize(("case", "graph"), AUTO_ROWS, ids=[f"{c}-{g}" for c, g in AUTO_ROWS])
def test_reduction_without_landmarks_never_throws_a_real_fragment_far(matrix, case, graph):
    """Run up to the match: every match is either applied and moves its fragment little, or refused with
    the fragment left where the scan has it and a warning naming it."""
    import numpy as np

    matches, transforms = match_until_match(matrix, case, graph)
    assert matches
    for match in matches:
        if match["applied"]:
            assert match["match_change_rms_mm"] < FAR_MM, match
        else:
            np.testing.assert_array_equal(transforms[match["fragment"]], np.eye(4))
            assert match["warning"].startswith(f"fragment {match['fragment']!r}: not moved"), match


@pytest.mark.slow
@pytest.mark.shared_data
def test_a_real_fragment_in_contact_as_scanned_is_confirmed_by_its_fracture_surfaces(matrix):
    """FracSegNet 004 SA's two sacral fragments touch on ~950 mm² in the scan: the faces facing each other
    mate there, so the match is trusted and leaves the fragment where the scan has it (before the faces
    facing a neighbour, it was refused: 61 % of the fragment read as fracture)."""
    matches, _ = match_until_match(matrix, "fsn_004_SA", "labels_to_print_auto")
    (match,) = matches
    assert match["applied"] and not match["ambiguous"] and match["score"] >= 0.5, match
    assert match["match_change_rms_mm"] < 0.5, match


@pytest.mark.slow
@pytest.mark.shared_data
def test_a_ct_of_separate_intact_bones_stops_at_the_match_in_one_line(matrix):
    """The VHF pelvis series holds 20 separate intact bones: ct_to_print_auto stops at its match with the
    count and what to do (before max_fragments it matched them all, then the removal passed its time
    limit on two of them)."""
    work, cases = matrix
    row = run_case(cases["dicom_vhf"], "ct_to_print_auto.json", work)
    assert not row["finished"]
    assert row["error"].startswith("bonegraph: error: node 'match' (reduce.match_fracture_surfaces)"), row
    assert "more than max_fragments 12" in row["error"] and "crop the CT" in row["error"], row
