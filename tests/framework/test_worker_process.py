"""Pool and Dask workers die with a killed CLI; the Python API runs from a plain script (no main guard)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bonegraph.cache import Cache
from bonegraph.executors import execute_task
from conftest import BONEGRAPH, write_graph

EXIT_DEADLINE_S = 2.0   # the bound the workers must meet after the CLI is killed


def proc_stat(pid: int) -> tuple[str, int, str] | None:
    """(state, parent pid, start time) of a process from /proc/<pid>/stat, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1]), fields[19]


def descendants(pid: int) -> dict[int, str]:
    """{pid: start time} of every process below ``pid`` (children, grandchildren, ...)."""
    children: dict[int, list[int]] = {}
    starts = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := proc_stat(int(entry.name))) is not None:
            children.setdefault(stat[1], []).append(int(entry.name))
            starts[int(entry.name)] = stat[2]
    found, todo = {}, [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found[child] = starts[child]
            todo.append(child)
    return found


def running(processes: dict[int, str]) -> list[int]:
    """The pids of ``processes`` still running (not gone, not a zombie, not a reused pid)."""
    alive = []
    for pid, start in processes.items():
        stat = proc_stat(pid)
        if stat is not None and stat[0] != "Z" and stat[2] == start:
            alive.append(pid)
    return alive


def wait_for_lines(path: Path, count: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> list[str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        lines = path.read_text().splitlines() if path.exists() else []
        if len(lines) >= count:
            return lines
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError(f"{count} nodes did not start within {timeout_s} s")


def slow_graph(log: Path) -> dict:
    """Two independent nodes that each sleep a minute in a worker (and log their pid on start)."""
    slow = {"amount": 1.0, "sleep_s": 60.0, "log": str(log)}
    return {
        "bonegraph": 1,
        "name": "slow",
        "nodes": {
            "c": {"type": "test.const"},
            "a": {"type": "test.add", "params": slow, "inputs": {"a": "c.out"}},
            "b": {"type": "test.add", "params": {**slow, "amount": 2.0}, "inputs": {"a": "c.out"}},
        },
        "outputs": {"a": "a.out", "b": "b.out"},
    }


def start_cli(tmp_path: Path, executor: str) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / "started.log"
    graph = write_graph(tmp_path, slow_graph(log))
    cache, out = str(tmp_path / "cache"), str(tmp_path / "out")
    if executor == "pool":
        args = ["run", str(graph), "--out", out, "--cache-dir", cache, "--jobs", "2", "--quiet"]
    else:
        (tmp_path / "cases.csv").write_text("case\nonly\n")
        args = ["batch", str(graph), "--cases", str(tmp_path / "cases.csv"), "--out", out,
                "--cache-dir", cache, "--executor", "dask", "--workers", "2"]
    proc = subprocess.Popen([*BONEGRAPH, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, log


@pytest.mark.parametrize("executor", ["pool", "dask"])
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "sigterm"])
def test_workers_exit_within_2_s_of_the_cli(tmp_path, executor, how):
    proc, log = start_cli(tmp_path, executor)
    workers = {}
    try:
        started = wait_for_lines(log, 2, proc)
        workers = descendants(proc.pid)
        computing = {int(line.split()[0]) for line in started}
        assert computing <= set(workers), "the nodes run in worker processes below the CLI"
        os.kill(proc.pid, how)
        _, err = proc.communicate(timeout=30)
        deadline = time.monotonic() + EXIT_DEADLINE_S
        while running(workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert running(workers) == [], f"workers still running {EXIT_DEADLINE_S} s after the CLI ended"
    finally:
        for pid in running(workers):   # a failed run of this test leaves no orphans either
            os.kill(pid, signal.SIGKILL)
    if how == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM, err
        assert "Traceback" not in err
        assert [line for line in err.splitlines() if line.startswith("bonegraph:")] == [
            "bonegraph: terminated (SIGTERM): workers stopped, finished nodes stay cached"
        ]
        out = tmp_path / "out" / ("only" if executor == "dask" else "")
        assert not (out / "a.json").exists() and not list(out.glob(".bonegraph-staging-*"))
        assert Cache(tmp_path / "cache").verify() == []


PLAIN_SCRIPT = """\
import json
import bonegraph

with open({marker!r}, "a") as handle:   # top-level code: must run once, in this process only
    handle.write("ran\\n")
result = bonegraph.run({graph!r}, out={out!r}, cache_dir={cache!r})
print(json.dumps(result.outputs["result"].data))
"""


def test_python_api_runs_from_a_plain_script_without_a_main_guard(tmp_path):
    graph = write_graph(tmp_path, {
        "bonegraph": 1,
        "nodes": {
            "c": {"type": "test.const", "params": {"value": 2.0}},
            "a": {"type": "test.add", "params": {"amount": 1.5}, "inputs": {"a": "c.out"}},
            "b": {"type": "test.add", "params": {"amount": 0.5}, "inputs": {"a": "a.out"}},
        },
        "outputs": {"result": "b.out"},
    })
    marker, out = tmp_path / "ran.txt", tmp_path / "out"
    script = tmp_path / "plain.py"
    script.write_text(PLAIN_SCRIPT.format(marker=str(marker), graph=str(graph), out=str(out),
                                          cache=str(tmp_path / "cache")))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == {"value": 4.0}
    assert json.loads((out / "result.json").read_text()) == {"value": 4.0}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executor"] == "pool"
    assert [n["status"] for n in manifest["nodes"]] == ["miss", "miss", "miss"]
    assert marker.read_text() == "ran\n"


def test_a_worker_without_the_node_module_names_the_fix(tmp_path):
    result = execute_task({"cache_root": str(tmp_path / "cache"), "node_id": "n", "type": "elsewhere.only",
                           "params": {}, "inputs": {}, "key": "ab" * 32, "force": False})
    assert result["status"] == "failed" and result["exit_code"] == 2
    assert result["error"].startswith("node type 'elsewhere.only' is not registered in this worker process")
