"""Scheduler overhead: a 50-node graph of trivial nodes fully cached, and the input-hash memo.

Goals (issue 2): cached rerun of 50 nodes < 0.5 s wall; hashing a 300 MB input folder the
second time (memo hit) < 5% of the first. Writes bench/results/scheduler.json.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TOY = HERE.parent / "tests" / "framework"
os.environ["BONEGRAPH_NODE_MODULES"] = "toy_nodes"
os.environ["PYTHONPATH"] = os.pathsep.join([str(TOY), os.environ.get("PYTHONPATH", "")])
sys.path.insert(0, str(TOY))

import bonegraph  # noqa: E402
from bonegraph.filehash import FileHashMemo, hash_input  # noqa: E402


def fifty_node_graph() -> dict:
    nodes = {"n0": {"type": "test.const", "params": {"value": 1.0}}}
    for i in range(1, 50):
        inputs = {"a": f"n{i - 1}.out"}
        if i >= 2:
            inputs["b"] = f"n{i - 2}.out"
        nodes[f"n{i}"] = {"type": "test.add", "params": {"amount": float(i)}, "inputs": inputs}
    return {"bonegraph": 1, "name": "fifty", "nodes": nodes, "outputs": {"last": "n49.out"}}


def median_time(function, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> dict:
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        graph = tmp / "fifty.json"
        graph.write_text(json.dumps(fifty_node_graph()))
        cache = tmp / "cache"
        start = time.perf_counter()
        bonegraph.run(graph, out=tmp / "out", cache_dir=cache, executor="serial")
        results["cold_run_50_nodes_s"] = time.perf_counter() - start
        results["cached_rerun_api_s"] = median_time(
            lambda: bonegraph.run(graph, out=tmp / "out", cache_dir=cache, executor="pool")
        )
        command = [
            sys.executable,
            "-m",
            "bonegraph.cli",
            "run",
            str(graph),
            "--out",
            str(tmp / "out"),
            "--cache-dir",
            str(cache),
            "--quiet",
        ]
        results["cached_rerun_cli_s"] = median_time(
            lambda: subprocess.run(command, check=True, capture_output=True)
        )
        results["python_startup_s"] = median_time(
            lambda: subprocess.run([sys.executable, "-c", "import bonegraph.cli"], check=True)
        )

        folder = tmp / "big_input"
        folder.mkdir()
        block = os.urandom(1 << 20)
        for i in range(300):
            (folder / f"slice_{i:04d}.dcm").write_bytes(block[i:] + block[:i])
        old = time.time() - 60
        for file in folder.iterdir():
            os.utime(file, (old, old))  # older than the 2 s freshness window, as real files are
        memo_path = cache / "memo" / "bench.json"
        start = time.perf_counter()
        memo = FileHashMemo(memo_path)
        first = hash_input(str(folder), memo)
        memo.save()
        results["hash_300MB_first_s"] = time.perf_counter() - start

        def second() -> None:
            again = hash_input(str(folder), FileHashMemo(memo_path))
            assert again.digest == first.digest

        results["hash_300MB_memo_s"] = median_time(second)
    results["memo_share"] = results["hash_300MB_memo_s"] / results["hash_300MB_first_s"]
    results["goals"] = {
        "cached_rerun_under_0.5s (api)": results["cached_rerun_api_s"] < 0.5,
        "cached_rerun_under_0.5s (cli incl. python start)": results["cached_rerun_cli_s"] < 0.5,
        "memo_under_5pct": results["memo_share"] < 0.05,
    }
    return results


if __name__ == "__main__":
    numbers = main()
    for name, value in numbers.items():
        print(f"  {name:<40} {value:.4f}" if isinstance(value, float) else f"  {name:<40} {value}")
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "scheduler.json").write_text(json.dumps(numbers, indent=2) + "\n")
