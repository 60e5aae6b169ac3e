"""The shipped graphs: every one validates; the pipelines run end to end on real and phantom
cases with zero residual overlap; a variant's removal parameter reruns only what depends on
it; ``bonegraph batch`` on a Dask LocalCluster gives the bytes of local runs."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from assembly_cases import exported_plan_problems
from bonegraph.graph import load_graph
from bonegraph.registry import discover
from bonegraph.report.metrics import placed_pins

PROJECT = Path(__file__).resolve().parents[2]
GRAPHS = PROJECT / "graphs"
SHIPPED = sorted(GRAPHS.glob("*.json")) + sorted((GRAPHS / "variants").glob("*.json"))
FRACSEGNET = "fracsegnet_pelvic_fracture_ct/004"
TIBIA = "fracture_insights_tibial_pcl/stl/462844.stl"


def bonegraph(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """The CLI in a subprocess, the way a user runs it."""
    return subprocess.run([sys.executable, "-m", "bonegraph.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=PROJECT)


def run_graph(graph: Path, out: Path, cache: Path, inputs: dict, sets: tuple = ()) -> dict:
    """Run ``graph`` to ``out``; returns manifest.json (asserts the run succeeded)."""
    args = ["run", str(graph), "--out", str(out), "--cache-dir", str(cache), "--quiet"]
    args += [f"--input={name}={path}" for name, path in inputs.items()]
    args += [f"--set={s}" for s in sets]
    done = bonegraph(*args)
    assert done.returncode == 0, done.stderr
    return json.loads((out / "manifest.json").read_text())


def statuses(manifest: dict) -> dict[str, str]:
    return {n["id"]: n["status"] for n in manifest["nodes"]}


def fragment_hashes(out: Path) -> dict[str, str]:
    files = sorted((out / "fragments").glob("*.stl"))
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def phantom_case_writer():
    script = PROJECT / "examples" / "make_phantom_case.py"
    spec = importlib.util.spec_from_file_location("make_phantom_case", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_case


def assert_printable_and_apart(out: Path, pairs: int) -> dict:
    """The print layout exists; every pair is overlap-free after removal; parts are watertight."""
    for name in ("metrics.json", "report.html", "manifest.json"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["pairs"]) == pairs
    for pair, entry in metrics["pairs"].items():
        assert entry["overlap_volume_before_mm3"] > 1.0, pair  # there was something to remove
        assert entry["overlap_volume_after_mm3"] < 0.001, pair
        assert entry["max_overlap_depth_mm"] == 0.0, pair
    fragments = {name for name in metrics["fragments"]}
    assert {f"{name}.stl" for name in fragments} <= set(fragment_hashes(out))
    assert all(entry["watertight"] for entry in metrics["fragments"].values())
    return metrics


@pytest.mark.slow
def test_the_demo_runs_print_ready(tmp_path):
    """What ``make demo`` runs: the built-in phantom through every step, exported without one
    print problem (its export stops on any), every interface clean."""
    out = tmp_path / "out"
    manifest = run_graph(GRAPHS / "demo.json", out, tmp_path / "cache", {})
    assert manifest["status"] == "ok"
    metrics = assert_printable_and_apart(out, pairs=2)
    assert metrics["print_problems"] == []
    assert placed_pins(metrics)
    assert metrics["assembly"]["assembles"] and exported_plan_problems(out) == []


@pytest.mark.parametrize("path", SHIPPED, ids=[p.relative_to(GRAPHS).as_posix() for p in SHIPPED])
def test_every_shipped_graph_validates(path):
    discover()
    graph = load_graph(path)
    assert graph.nodes and graph.outputs
    assert len(json.loads(path.read_text()).get("description", "")) > 80  # the reasoning is written down


def test_print_pipelines_write_the_same_layout():
    """Graphs that end in a print export share it: report.html + fragments/ + metrics.json."""
    for name in ("labels_to_print", "stl_fix", "ct_to_print", "ct_to_print_auto"):
        graph = load_graph(GRAPHS / f"{name}.json")
        types = {decl.type for decl in graph.nodes.values()}
        assert {"overlap.detect", "connect.pins", "evaluate.gap_overlap", "evaluate.deviation",
                "report.html", "io.export_print"} <= types, name
        assert graph.nodes["remove"].inputs["overlap"] == "detect.overlap"


@pytest.mark.slow
@pytest.mark.shared_data
def test_labels_to_print_on_a_fracsegnet_sacrum(shared_data, tmp_path):
    folder = shared_data / FRACSEGNET
    out = tmp_path / "out"
    # marching cubes every second voxel keeps the run short; the label interfaces still overlap
    manifest = run_graph(GRAPHS / "labels_to_print.json", out, tmp_path / "cache",
                         {"ct": folder / "004_SA.nii.gz", "labels": folder / "004_SA_mask.nii.gz"},
                         ("surface.step_size=2",))
    assert manifest["status"] == "ok"
    metrics = assert_printable_and_apart(out, pairs=1)
    assert set(metrics["fragments"]) == {"fragment_1", "fragment_2"}
    # the sacrum's two labels hold 126.8 and 32.4 cm3 (README); pin holes take a little
    volumes = {k: v["volume_mm3"] / 1000 for k, v in metrics["fragments"].items()}
    assert volumes["fragment_1"] == pytest.approx(126.8, rel=0.05)
    assert volumes["fragment_2"] == pytest.approx(32.4, rel=0.08)
    assert all(entry["rms_mm"] < 0.5 for entry in metrics["deviation"].values())


@pytest.mark.slow
@pytest.mark.shared_data
def test_stl_fix_removes_the_real_interpenetration_of_a_tibial_avulsion(shared_data, tmp_path):
    out = tmp_path / "out"
    # print problems listed: the avulsed fragment is ~1.5 mm thick; pins at the graph's defaults
    run_graph(GRAPHS / "stl_fix.json", out, tmp_path / "cache", {"fragments": shared_data / TIBIA},
              ("load.split_shells=true", "export.on_problem=\"warn\""))
    metrics = assert_printable_and_apart(out, pairs=1)
    # the interface is pinned or, where its bone cannot hold a pin, listed with the reason
    assert placed_pins(metrics) or all(entry["reason"] for entry in metrics["pins"]["skipped"])
    assert set(metrics["fragments"]) == {"462844_0", "462844_1"}
    # README: Boolean host/fragment intersection 57.8 mm3
    (entry,) = metrics["pairs"].values()
    assert entry["overlap_volume_before_mm3"] == pytest.approx(57.8, rel=0.02)
    assert metrics["assembly"]["assembles"] and exported_plan_problems(out) == []


@pytest.mark.slow
@pytest.mark.shared_data
def test_tibial_avulsion_variant_keeps_the_fragment_and_cuts_the_host(shared_data, tmp_path):
    out = tmp_path / "out"
    run_graph(GRAPHS / "variants" / "tibial_pcl_avulsion.json", out, tmp_path / "cache",
              {"fragments": shared_data / TIBIA})
    metrics = assert_printable_and_apart(out, pairs=1)
    assert metrics["deviation"]["462844_1"]["max_mm"] == 0.0          # the fragment is untouched
    assert metrics["deviation"]["462844_0"]["max_mm"] > 0.2           # the host gave way
    assert metrics["pins"] == {"skipped": []}                         # pins.enabled false: none tried
    assert metrics["assembly"]["assembles"] and exported_plan_problems(out) == []


@pytest.mark.slow
def test_changing_the_variant_removal_clearance_reruns_only_removal_and_after(tmp_path):
    case = phantom_case_writer()(tmp_path / "case", seed=0, fragments=2, spacing_mm=1.0, length_mm=40.0,
                                 landmark_noise_mm=0.5, landmarks_per_cut=6)
    variant = GRAPHS / "variants" / "transverse_62B1.json"
    cache = tmp_path / "cache"
    first = run_graph(variant, tmp_path / "a", cache, case)
    second = run_graph(variant, tmp_path / "b", cache, case, ("remove.clearance_mm=0.4",))
    graph = load_graph(variant)
    rerun = nx.descendants(graph.dag, "remove") | {"remove"}
    assert set(statuses(first).values()) == {"miss"}
    assert {n for n, s in statuses(second).items() if s == "miss"} == rerun
    assert {n for n, s in statuses(second).items() if s == "hit"} == set(graph.nodes) - rerun
    metrics = [assert_printable_and_apart(tmp_path / out, pairs=1) for out in ("a", "b")]
    assert len(placed_pins(metrics[0])) == 1                           # the variant's one pin
    gaps = [m["pairs"]["fragment_1|fragment_2"]["gap_mean_mm"] for m in metrics]
    assert gaps[1] > gaps[0] + 0.1                                     # wider clearance, wider gap


@pytest.mark.slow
def test_batch_on_a_dask_localcluster_matches_local_runs(tmp_path):
    write_case = phantom_case_writer()
    rows = [["case", "ct"]]
    for seed in range(4):
        folders = write_case(tmp_path / f"p{seed}", seed=seed, fragments=2, spacing_mm=1.0, length_mm=30.0,
                             landmark_noise_mm=0.0, landmarks_per_cut=3)
        rows.append([f"p{seed}", folders["ct"].relative_to(tmp_path).as_posix()])
    broken = tmp_path / "broken" / "ct"
    broken.mkdir(parents=True)
    (broken / "slice_0000.dcm").write_text("not a DICOM file")
    rows.append(["broken", "broken/ct"])
    with open(tmp_path / "cases.csv", "w", newline="") as handle:
        csv.writer(handle).writerows(rows)

    graph = GRAPHS / "ct_to_fragments.json"
    done = bonegraph("batch", str(graph), "--cases", str(tmp_path / "cases.csv"), "--out",
                     str(tmp_path / "dask"), "--executor", "dask", "--workers", "2",
                     "--cache-dir", str(tmp_path / "cache_dask"))
    assert done.returncode == 1, done.stderr  # the broken case fails, the others finish
    summary = {row["case"]: row for row in json.loads((tmp_path / "dask" / "batch_summary.json").read_text())}
    assert [summary[f"p{seed}"]["status"] for seed in range(4)] == ["ok"] * 4
    assert summary["broken"]["status"] == "failed" and summary["broken"]["error"]
    for seed in range(4):
        local = tmp_path / "local" / f"p{seed}"
        run_graph(graph, local, tmp_path / "cache_local", {"ct": tmp_path / f"p{seed}" / "ct"})
        on_dask = tmp_path / "dask" / f"p{seed}"
        assert json.loads((on_dask / "manifest.json").read_text())["executor"] == "dask"
        hashes = fragment_hashes(on_dask)
        assert len(hashes) == 2 and hashes == fragment_hashes(local)


def test_example_landmarks_are_what_the_case_script_writes_and_read_back(tmp_path):
    folders = phantom_case_writer()(tmp_path / "seed0", seed=0, fragments=2, spacing_mm=1.0,
                                    length_mm=40.0, landmark_noise_mm=0.5, landmarks_per_cut=6)
    shipped = PROJECT / "examples" / "landmarks"
    written = sorted(p.name for p in folders["landmarks"].iterdir())
    assert written == sorted(p.name for p in shipped.iterdir())
    assert written == ["fragment_1.mrk.json", "fragment_2.mrk.json"]
    for name in written:
        assert (folders["landmarks"] / name).read_bytes() == (shipped / name).read_bytes()
    from bonegraph.io.landmarks import read_landmarks

    landmarks = read_landmarks(sorted(shipped.iterdir()))
    labels, _, _, _ = landmarks.pairs("fragment_2", "fragment_1")
    assert len(labels) == 6 and not landmarks.unpaired()                   # paired across the fracture


def test_example_cases_file_names_every_input_of_ct_to_print():
    from bonegraph.batch import read_cases

    discover()
    cases = read_cases(str(PROJECT / "examples" / "cases.csv"), load_graph(GRAPHS / "ct_to_print.json"))
    assert [case for case, _ in cases] == ["seed0", "seed1", "seed2", "seed3"]
    assert all(set(inputs) == {"ct", "landmarks"} for _, inputs in cases)


@pytest.mark.shared_data
def test_ct_to_fragments_keeps_a_bone_the_scan_cuts_within_half_a_voxel_of_it(shared_data, tmp_path):
    """The VHF pelvis series holds slices z = 900 .. 1047 mm, 3 mm apart; the spine and both iliac
    wings run out of it. Marching cubes caps them half a voxel beyond the outermost slices, and the
    smoothing after it keeps them there (Taubin's inflating step pushed the cap rims to 898.25 and
    1048.75 mm)."""
    from bonegraph.io.meshes import read_stl

    out = tmp_path / "out"
    run_graph(GRAPHS / "ct_to_fragments.json", out, tmp_path / "cache",
              {"ct": shared_data / "vhf_pelvis_ct_dicom" / "dicom"})
    z = np.concatenate([read_stl(p)[0][:, 2] for p in sorted((out / "fragments").glob("*.stl"))])
    assert z.min() >= 900.0 - 1.5 - 1e-4 and z.max() <= 1047.0 + 1.5 + 1e-4
    assert z.min() < 900.0 - 1.4 and z.max() > 1047.0 + 1.4  # the caps are there, not shaved off
