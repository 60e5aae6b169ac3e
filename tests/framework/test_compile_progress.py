"""The console says which numba kernel compiles and for how long (bonegraph.compile_progress)."""

from __future__ import annotations

import json

import pytest

from conftest import cli, write_graph

GRAPH = {
    "bonegraph": 1,
    "name": "kernel",
    "nodes": {"edge": {"type": "test.longest_edge", "params": {"size": 3.0}}},
    "outputs": {"edge": "edge.out"},
}
STARTED = "compiling numba kernel overlap_check._longest_edge (first run only) ..."
FINISHED = "compiled  overlap_check._longest_edge in "


@pytest.mark.parametrize("executor", ["pool", "serial"])
def test_first_run_names_the_compiled_kernel_and_the_rerun_loads_it(tmp_path, monkeypatch, executor):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    graph = write_graph(tmp_path, GRAPH)
    args = ("run", str(graph), "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "cache"))

    first = cli(*args, "--executor", executor)
    assert first.returncode == 0, first.stderr
    lines = first.stderr.splitlines()
    started = [i for i, line in enumerate(lines) if line.strip() == STARTED.strip()]
    finished = [i for i, line in enumerate(lines) if line.strip().startswith(FINISHED.strip())]
    assert len(started) == 1 and len(finished) == 1, first.stderr
    assert started[0] < finished[0]
    seconds = float(lines[finished[0]].split(" in ")[1].removesuffix(" s"))
    assert 0.0 < seconds < 120.0
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["nodes"][0]["status"] == "miss"

    again = cli(*args, "--executor", executor, "--force", "edge")
    assert again.returncode == 0, again.stderr
    assert "compil" not in again.stderr  # loaded from numba's cache: nothing to say


def test_quiet_run_prints_no_compile_lines(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    graph = write_graph(tmp_path, GRAPH)
    done = cli("run", str(graph), "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "c"), "--quiet")
    assert done.returncode == 0, done.stderr
    assert "compil" not in done.stderr
    assert json.loads((tmp_path / "out" / "edge.json").read_text())["value"] == pytest.approx(3.0 * 2**0.5)
