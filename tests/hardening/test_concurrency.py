"""Simultaneous runs on one cache: everyone gets correct outputs and each shared node is computed
once (the toy node's ``log`` gets one line per real computation; the manifests say who waited).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import BONEGRAPH, cli_env  # noqa: E402


def shared_prefix_graph(log: Path, sleep_s: float) -> dict:
    """c -> a -> b -> round, and c2 -> d: every add node logs and sleeps (to overlap the runs)."""
    slow = {"sleep_s": sleep_s, "log": str(log)}
    return {
        "bonegraph": 1,
        "name": "shared",
        "nodes": {
            "c": {"type": "test.const", "params": {"value": 2.0}},
            "a": {"type": "test.add", "params": {"amount": 1.0, **slow}, "inputs": {"a": "c.out"}},
            "b": {"type": "test.add", "params": {"amount": 0.25, **slow}, "inputs": {"a": "a.out"}},
            "round": {"type": "test.round", "params": {"digits": 2}, "inputs": {"a": "b.out"}},
            "c2": {"type": "test.const", "params": {"value": 5.0}},
            "d": {"type": "test.add", "params": {"amount": 1.0, **slow}, "inputs": {"a": "c2.out"}},
        },
        "outputs": {"result": "round.out", "other": "d.out"},
    }


def start(graph: Path, out: Path, cache: Path, executor: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            *BONEGRAPH,
            "run",
            str(graph),
            "--out",
            str(out),
            "--cache-dir",
            str(cache),
            "--quiet",
            "--executor",
            executor,
            "--jobs",
            "2",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )


def finish(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err


def computations(log: Path) -> list[str]:
    """The ``amount`` of every real computation, sorted."""
    return sorted(line.split()[-1] for line in log.read_text().splitlines())


def test_four_simultaneous_runs_compute_each_node_once(tmp_path):
    log, cache = tmp_path / "computed.log", tmp_path / "cache"
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps(shared_prefix_graph(log, sleep_s=1.5)))
    outs = [tmp_path / f"out{i}" for i in range(4)]
    finish(
        [
            start(graph, out, cache, executor)
            for out, executor in zip(outs, ["pool", "serial", "pool", "serial"], strict=True)
        ]
    )

    assert computations(log) == ["0.25", "1.0", "1.0"]  # a, b and d once each, not four times
    for name, value in (("result", 3.25), ("other", 6.0)):
        contents = {(out / f"{name}.json").read_bytes() for out in outs}
        assert len(contents) == 1 and json.loads(contents.pop()) == {"value": value}
    manifests = [json.loads((out / "manifest.json").read_text()) for out in outs]
    for node_id in ("c", "a", "b", "round", "c2", "d"):
        entries = [next(n for n in m["nodes"] if n["id"] == node_id) for m in manifests]
        assert [e["status"] for e in entries].count("miss") == 1, (node_id, entries)
        assert len({e["key"] for e in entries}) == 1 and len({json.dumps(e["outputs"]) for e in entries}) == 1
    waited = [n["id"] for m in manifests for n in m["nodes"] if n.get("waited_for_other_run")]
    assert waited, "the runs overlapped, so some waited on another run's lock and reused its result"
    assert all(n["status"] == "hit" for m in manifests for n in m["nodes"] if n.get("waited_for_other_run"))
    assert (
        len(list((cache / "keys").rglob("*.json"))) == 6
    )  # one key record per node, whatever the number of runs
    locks = {p.stem for p in (cache / "locks").glob("*.lock")}
    computed_keys = {n["key"] for m in manifests for n in m["nodes"] if n["status"] == "miss"}
    assert computed_keys <= locks, "every computed key was computed under its lock"
    assert not any((cache / "tmp").iterdir()), "no staging debris after clean runs"


def test_two_runs_with_different_params_share_only_the_common_prefix(tmp_path):
    log, cache = tmp_path / "computed.log", tmp_path / "cache"
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps(shared_prefix_graph(log, sleep_s=1.5)))
    outs = [tmp_path / "quarter", tmp_path / "half"]
    finish(
        [start(graph, outs[0], cache, "pool"), start(graph, outs[1], cache, "pool", "--set", "b.amount=0.5")]
    )

    assert computations(log) == ["0.25", "0.5", "1.0", "1.0"]  # a and d once, b once per amount
    assert json.loads((outs[0] / "result.json").read_text()) == {"value": 3.25}
    assert json.loads((outs[1] / "result.json").read_text()) == {"value": 3.5}
    assert (outs[0] / "other.json").read_bytes() == (outs[1] / "other.json").read_bytes()
    manifests = [json.loads((out / "manifest.json").read_text()) for out in outs]
    status = [{n["id"]: n["status"] for n in m["nodes"]} for m in manifests]
    for node_id in ("a", "d"):
        assert sorted(s[node_id] for s in status) == ["hit", "miss"]
    assert [s["b"] for s in status] == ["miss", "miss"] and [s["round"] for s in status] == ["miss", "miss"]
    keys = [{n["id"]: n["key"] for n in m["nodes"]} for m in manifests]
    assert keys[0]["a"] == keys[1]["a"] and keys[0]["b"] != keys[1]["b"]


def test_runs_survive_cache_gc_and_verify_running_meanwhile(tmp_path):
    """Maintenance (``cache gc`` / ``cache verify``, e.g. from cron) while two runs commit results."""
    log, cache = tmp_path / "computed.log", tmp_path / "cache"
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps(shared_prefix_graph(log, sleep_s=0.5)))
    outs = [tmp_path / "quarter", tmp_path / "half"]
    runs = [
        start(graph, outs[0], cache, "serial"),
        start(graph, outs[1], cache, "pool", "--set", "b.amount=0.5"),
    ]
    maintenance = []
    while any(proc.poll() is None for proc in runs):
        for action in ("gc", "verify"):
            done = subprocess.run(
                [*BONEGRAPH, "cache", action, "--cache-dir", str(cache)],
                capture_output=True,
                text=True,
                env=cli_env(),
                timeout=60,
            )
            assert "Traceback" not in done.stderr, done.stderr
            maintenance.append((action, done.returncode))
    finish(runs)
    assert len(maintenance) >= 2, "maintenance ran while the runs were going"
    assert json.loads((outs[0] / "result.json").read_text()) == {"value": 3.25}
    assert json.loads((outs[1] / "result.json").read_text()) == {"value": 3.5}
    verify = subprocess.run(
        [*BONEGRAPH, "cache", "verify", "--cache-dir", str(cache)],
        capture_output=True,
        text=True,
        env=cli_env(),
        timeout=60,
    )
    assert verify.returncode == 0 and "clean" in verify.stdout, verify.stdout + verify.stderr
