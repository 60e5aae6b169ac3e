"""bench_cold_start.py — what a fresh clone's first run costs: kernel compiles and process start.

Each run is a fresh ``bonegraph`` CLI process (the default pool executor, as ``make demo``):

- cold demo run: ``graphs/demo.json`` with an empty numba cache (``NUMBA_CACHE_DIR``) and an
  empty result cache; the compile seconds per kernel are read from the console lines the run
  prints (``compiled <kernel> in N s``, ``bonegraph.compile_progress``), whether a node's worker
  or the compile-ahead worker compiled it; the manifest's ``kernels_ahead_s`` names those the
  compile-ahead worker finished (``bonegraph.compile_ahead``) and the 1-minute load average
  before each run is kept beside it (the machine is shared);
- warm demo run: empty result cache, the kernels cached (the cold run's numba cache);
- cached rerun: everything cached (all hits);
- the ``overlap.detect`` node in a fresh process (``graphs/detect_overlap.json`` on the 250k
  femur pair of ``bench_detect.py`` written as STL, kernels cached, ``--force detect``): the
  node's seconds from the manifest and the search's from its summary (the process's first
  kernel calls: numba's start-up and cache loads included), the search again in this process
  with its kernels loaded, beside libigl's ``find_intersections`` on the same arrays in this run
  (median of ``--repeat``), and whether both find the same faces.

Goals (issue 18): cold − warm ≤ 10 s; detect node ≤ 0.6 s with the search ≥ 2× faster than
libigl; cached rerun < 3 s. Writes bench/results/cold_start.json.

Run: ``.venv/bin/python bench/bench_cold_start.py [--repeat 3] [--faces 250000] [--only demo|detect]``
(``--only detect`` compiles the detect graph's kernels in its first, untimed run instead of
taking them from the cold demo run, and keeps the demo's rows of the results file).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
sys.path.insert(0, str(HERE))

from bench_detect import fractured_femur_pair, median_time  # noqa: E402

COMPILED = re.compile(r"compiled\s+(\S+) in ([0-9.]+) s")
LOADS: list[float] = []  # 1-minute load average before each CLI run


def bonegraph_run(graph: Path, out: Path, cache: Path, numba_cache: Path, *extra: str) -> tuple[float, str, dict]:
    """(wall s, console text, manifest) of one ``bonegraph run`` in a fresh process."""
    LOADS.append(round(os.getloadavg()[0], 2))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)}
    command = [sys.executable, "-m", "bonegraph.cli", "run", str(graph), "--out", str(out), "--cache-dir", str(cache)]
    start = time.perf_counter()
    done = subprocess.run([*command, *extra], env=env, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{graph.name} failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    return seconds, done.stdout + done.stderr, json.loads((out / "manifest.json").read_text())


def compile_seconds(console: str) -> dict[str, float]:
    """Seconds per kernel from the run's ``compiled <kernel> in N s`` lines (summed per kernel)."""
    seconds: dict[str, float] = {}
    for name, value in COMPILED.findall(console):
        seconds[name] = seconds.get(name, 0.0) + float(value)
    return dict(sorted(seconds.items(), key=lambda item: -item[1]))


def node_seconds(manifest: dict, node_id: str) -> float:
    return next(node["seconds"] for node in manifest["nodes"] if node["id"] == node_id)


def demo_runs(tmp: Path) -> dict:
    graph = ROOT / "graphs" / "demo.json"
    numba_cache = tmp / "numba"
    cold_s, console, cold = bonegraph_run(graph, tmp / "cold", tmp / "cache_cold", numba_cache)
    warm_s, _, warm = bonegraph_run(graph, tmp / "warm", tmp / "cache_warm", numba_cache)
    cached_s, _, cached = bonegraph_run(graph, tmp / "cached", tmp / "cache_warm", numba_cache)
    kernels = compile_seconds(console)
    statuses = {node["status"] for node in cached["nodes"]}
    return {
        "cold_demo_s": cold_s,
        "warm_demo_s": warm_s,
        "cold_minus_warm_s": cold_s - warm_s,
        "cached_rerun_s": cached_s,
        "cached_rerun_all_hits": statuses == {"hit"},
        "compile_s_total": sum(kernels.values()),
        "compile_s_per_kernel": kernels,
        "kernels_compiled": len(kernels),
        "kernels_ahead_s": cold.get("kernels_ahead_s", {}),
        "load_before_cold_warm_cached": LOADS[-3:],
        "cold_node_s": {node["id"]: node["seconds"] for node in cold["nodes"]},
        "warm_node_s": {node["id"]: node["seconds"] for node in warm["nodes"]},
    }


def detect_run(tmp: Path, faces: int, repeat: int) -> dict:
    import igl.predicates

    import bonegraph
    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.geometry.overlap.intersections import intersecting_faces

    va, fa, vb, fb = fractured_femur_pair(faces)
    folder = tmp / "pair"
    folder.mkdir()
    for name, (v, f) in (("a", (va, fa)), ("b", (vb, fb))):
        (folder / f"{name}.stl").write_bytes(write_binary_stl(v, f))
    graph = ROOT / "graphs" / "detect_overlap.json"
    cache, numba_cache = tmp / "cache_detect", tmp / "numba"
    args = ("--input", f"fragments={folder}", "--executor", "serial")
    bonegraph_run(graph, tmp / "detect", cache, numba_cache, *args)  # kernels (and the loaded pair) cached
    runs, search_runs = [], []
    for _ in range(repeat):
        runs.append(bonegraph_run(graph, tmp / "detect", cache, numba_cache, *args, "--force", "detect"))
        search_runs.append(json.loads((tmp / "detect" / "metrics.json").read_text())["timing"]["search_s"])
    node_s = [node_seconds(manifest, "detect") for _, _, manifest in runs]
    process_s = [seconds for seconds, _, _ in runs]
    search_s = statistics.median(search_runs)

    result = bonegraph.run(graph, inputs={"fragments": str(folder)}, cache_dir=cache, executor="serial")
    pair = result.artifact("detect.overlap").pairs[0]
    loaded = result.artifact("load.fragments")
    (name_a, mesh_a), (_, mesh_b) = list(loaded.items())
    # the pair's own arrays as loaded from the STL files (float32 there), so both see the same input
    va, fa, vb, fb = mesh_a.vertices, mesh_a.faces, mesh_b.vertices, mesh_b.faces
    fa64, fb64 = fa.astype(np.int64), fb.astype(np.int64)
    igl.predicates.find_intersections(va, fa64, vb, fb64)
    igl_s, (_, igl_pairs, _) = median_time(lambda: igl.predicates.find_intersections(va, fa64, vb, fb64), repeat)
    intersecting_faces(va, fa, vb, fb, with_segments=False)  # kernels loaded in this process
    warm_s, _ = median_time(lambda: intersecting_faces(va, fa, vb, fb, with_segments=False), repeat)
    ours_a, ours_b = (pair.arrays["a/intersecting"], pair.arrays["b/intersecting"])
    if pair.a != name_a:
        ours_a, ours_b = ours_b, ours_a
    same = np.array_equal(np.sort(ours_a), np.unique(igl_pairs[:, 0])) and np.array_equal(
        np.sort(ours_b), np.unique(igl_pairs[:, 1])
    )
    return {
        "faces_a": len(fa),
        "faces_b": len(fb),
        "detect_node_s": statistics.median(node_s),
        "detect_node_s_runs": node_s,
        "detect_process_s": statistics.median(process_s),
        "search_s": search_s,
        "search_s_runs": search_runs,
        "search_loaded_s": warm_s,
        "igl_find_intersections_s": igl_s,
        "igl_over_search": igl_s / search_s,
        "igl_over_search_loaded": igl_s / warm_s,
        "identical_face_sets": bool(same),
        "load_before_runs": LOADS[-repeat:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--faces", type=int, default=250_000, help="faces per fragment of the detect pair")
    parser.add_argument("--only", choices=("demo", "detect"), help="run one section (the file keeps the other's rows)")
    args = parser.parse_args()
    path = RESULTS / "cold_start.json"
    out = json.loads(path.read_text()) if args.only and path.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only != "detect":
            out["demo"] = report_demo(demo_runs(tmp))
        if args.only != "demo":
            out["detect"] = report_detect(detect_run(tmp, args.faces, args.repeat))
    RESULTS.mkdir(parents=True, exist_ok=True)
    out.update({"python": sys.version.split()[0], "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0]})
    path.write_text(json.dumps(out, indent=2, default=float) + "\n")


def report_demo(demo: dict) -> dict:
    print(
        f"demo: cold {demo['cold_demo_s']:.1f} s, warm {demo['warm_demo_s']:.1f} s"
        f" (cold - warm {demo['cold_minus_warm_s']:.1f} s), cached rerun {demo['cached_rerun_s']:.2f} s;"
        f" {demo['kernels_compiled']} kernels compiled in {demo['compile_s_total']:.1f} s",
        flush=True,
    )
    for name, seconds in demo["compile_s_per_kernel"].items():
        print(f"  {name:<40} {seconds:6.1f} s")
    return demo


def report_detect(detect: dict) -> dict:
    print(
        f"detect node in a fresh process, {detect['faces_a']}+{detect['faces_b']} faces:"
        f" {detect['detect_node_s']:.2f} s (process {detect['detect_process_s']:.2f} s),"
        f" search {detect['search_s']:.3f} s (kernels loaded: {detect['search_loaded_s']:.3f} s),"
        f" igl {detect['igl_find_intersections_s']:.3f} s ({detect['igl_over_search']:.1f}x,"
        f" {detect['igl_over_search_loaded']:.1f}x), identical faces {detect['identical_face_sets']}"
    )
    return detect


if __name__ == "__main__":
    main()
