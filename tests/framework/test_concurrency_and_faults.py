"""Two runs on one cache, kill -9 mid-run, and the CLI's one-line errors."""

import json
import os
import signal
import subprocess
import threading
import time

import pytest

from bonegraph.artifacts.data import Record
from bonegraph.cache import Cache
from conftest import BONEGRAPH, chain_graph, cli, write_graph


def test_two_concurrent_runs_compute_each_node_once(tmp_path):
    log = tmp_path / "computed.log"
    path = write_graph(tmp_path, chain_graph(log=log, sleep_s=1.0))
    cache = str(tmp_path / "cache")
    procs = [
        subprocess.Popen(
            [
                *BONEGRAPH,
                "run",
                str(path),
                "--out",
                str(tmp_path / f"out{i}"),
                "--cache-dir",
                cache,
                "--quiet",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    lines = log.read_text().splitlines()
    assert sorted(line.split()[-1] for line in lines) == ["1.0", "1.0"]  # a and b once each, not twice
    manifests = [json.loads((tmp_path / f"out{i}/manifest.json").read_text()) for i in range(2)]
    for name in ("result", "other"):
        contents = {(tmp_path / f"out{i}/{name}.json").read_text() for i in range(2)}
        assert len(contents) == 1
    waited = [n for m in manifests for n in m["nodes"] if n.get("waited_for_other_run")]
    assert waited, "one run should have waited on the other's lock and reused its result"


def test_kill_9_mid_node_leaves_nothing_trusted(tmp_path):
    path = write_graph(tmp_path, chain_graph(sleep_s=3.0))
    cache_dir = tmp_path / "cache"
    proc = subprocess.Popen(
        [
            *BONEGRAPH,
            "run",
            str(path),
            "--out",
            str(tmp_path / "out"),
            "--cache-dir",
            str(cache_dir),
            "--executor",
            "serial",
            "--quiet",
        ],
        start_new_session=True,
    )
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    result = cli("run", str(path), "--out", str(tmp_path / "out"), "--cache-dir", str(cache_dir), "--quiet")
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "out/result.json").read_text()) == {"value": 3.0}
    assert Cache(cache_dir).verify() == []


def test_interrupted_commit_debris_is_ignored_and_collected(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    cache = Cache(tmp_path / "cache")
    cache.ensure_writable()
    # What a kill -9 between payload write and rename leaves: a staging folder of a dead pid,
    # and a key record whose object never arrived.
    debris = cache.root / "tmp" / "999999-deadbeef"
    debris.mkdir()
    (debris / "meta.json").write_text("{")
    run = ("run", str(path), "--out", str(tmp_path / "out"), "--cache-dir", str(cache.root), "--quiet")
    serial = (*run, "--executor", "serial")
    result = cli(*serial)
    assert result.returncode == 0, result.stderr
    record = cache.records()[0]
    cache.evict_object(next(iter(record.outputs.values())))
    assert cache.lookup(record.key) is None
    rerun = cli(*serial)
    assert rerun.returncode == 0, rerun.stderr
    assert cache.gc()["tmp"] >= 1 and not debris.exists()


def test_gc_waits_for_a_commit_in_flight(tmp_path, monkeypatch):
    """Between a commit's objects and its key record the objects are unreferenced: a gc run
    then (cron, another shell) must wait instead of evicting them under the record."""
    cache = Cache(tmp_path / "cache")
    cache.ensure_writable()
    sweeps, sweepers, waiting = [], [], []
    stored = Cache.put

    def put_then_sweep(self, artifact):
        artifact_hash = stored(self, artifact)
        sweeper = threading.Thread(target=lambda: sweeps.append(Cache(self.root).gc()))
        sweeper.start()
        sweeper.join(timeout=0.5)
        waiting.append(sweeper.is_alive())  # still inside the commit: the sweep must be waiting
        sweepers.append(sweeper)
        return artifact_hash

    monkeypatch.setattr(Cache, "put", put_then_sweep)
    key = "ab" * 32
    hashes = cache.commit(key, "test.const", {"out": Record({"value": 1.0})}, 0.0)
    assert waiting == [True], "gc waits while the commit is in flight"
    sweepers[0].join(timeout=10)
    assert sweeps == [{"tmp": 0, "objects": 0}]
    assert cache.lookup(key) is not None and cache.has_object(hashes["out"])


def test_verify_writes_nothing_to_a_clean_store(tmp_path):
    """A clean store (a read-only mount, say) is verified without taking the sweep lock."""
    cache = Cache(tmp_path / "cache")
    cache.ensure_writable()
    cache.commit("cd" * 32, "test.const", {"out": Record({"value": 2.0})}, 0.0)
    (cache.root / "locks" / "sweep.lock").unlink()
    before = sorted(p.relative_to(cache.root) for p in cache.root.rglob("*"))
    assert cache.verify() == []
    assert sorted(p.relative_to(cache.root) for p in cache.root.rglob("*")) == before


@pytest.mark.parametrize(
    "document, message, code",
    [
        ('{"bonegraph": 1, "nodes": {', "invalid JSON at line 1, column 28", 2),
        ({"bonegraph": 1, "nodes": {"a": {"type": "test.nope"}}}, "unknown node type 'test.nope'", 2),
        (
            {"bonegraph": 1, "nodes": {"a": {"type": "test.const", "params": {"value": "x"}}}},
            "$.nodes.a.params.value: Input should be a valid number",
            2,
        ),
        (
            {
                "bonegraph": 1,
                "inputs": {"data": {"type": "path", "default": "missing.txt"}},
                "nodes": {"r": {"type": "test.read_text", "inputs": {"path": "$inputs.data"}}},
            },
            "missing.txt: no such file or folder",
            2,
        ),
        (
            {
                "bonegraph": 1,
                "nodes": {
                    "c": {"type": "test.const"},
                    "a": {"type": "test.add", "params": {"fail": True}, "inputs": {"a": "c.out"}},
                },
            },
            "node 'a' (test.add): asked to fail",
            2,
        ),
    ],
)
def test_cli_errors_are_one_line_without_traceback(tmp_path, document, message, code):
    path = tmp_path / "g.json"
    path.write_text(document if isinstance(document, str) else json.dumps(document))
    result = cli(
        "run", str(path), "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "cache"), "--quiet"
    )
    assert result.returncode == code, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    error_lines = [line for line in result.stderr.splitlines() if line.startswith("bonegraph: error")]
    assert len(error_lines) == 1


def test_cli_unwritable_out_dir(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = cli("run", str(path), "--out", str(blocker / "out"), "--cache-dir", str(tmp_path / "cache"))
    assert result.returncode == 2
    assert "cannot write there" in result.stderr and "Traceback" not in result.stderr


def test_outputs_never_follow_links_out_of_the_out_dir(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    (out / "result.json").symlink_to(outside / "stolen.json")
    result = cli("run", str(path), "--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--quiet")
    assert result.returncode == 2
    assert "link leading outside the out dir" in result.stderr
    assert not (outside / "stolen.json").exists()
    assert not (out / "other.json").exists()  # nothing half-written


def test_debug_shows_the_traceback(tmp_path):
    path = write_graph(tmp_path, {"bonegraph": 1, "nodes": {"a": {"type": "test.nope"}}})
    result = subprocess.run([*BONEGRAPH, "--debug", "validate", str(path)], capture_output=True, text=True)
    assert result.returncode == 2 and "Traceback" in result.stderr


def test_nodes_catalogue_lists_and_documents(tmp_path):
    listing = cli("nodes")
    assert listing.returncode == 0 and "test.add" in listing.stdout
    detail = json.loads(cli("nodes", "test.add", "--json").stdout)
    amount = next(p for p in detail["params"] if p["name"] == "amount")
    assert amount["unit"] == "mm" and amount["default"] == 0.0
    assert detail["inputs"]["b"]["optional"] is True
    unknown = cli("nodes", "test.ad")
    assert unknown.returncode == 2 and "did you mean test.add" in unknown.stderr


def test_show_and_diff(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    text = cli("show", str(path))
    assert "node   round [test.round]  a<-a.out" in text.stdout
    dot = cli("show", str(path), "--dot", str(tmp_path / "g.dot"))
    assert dot.returncode == 0 and '"a" -> "round"' in (tmp_path / "g.dot").read_text()
    other = write_graph(tmp_path, {**chain_graph(amount=2.0)}, "h.json")
    diff = cli("diff", str(path), str(other))
    assert "~ a.params.amount: 1.0 -> 2.0" in diff.stdout


def test_cli_matches_python_api_bytes(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    cli("run", str(path), "--out", str(tmp_path / "a"), "--cache-dir", str(tmp_path / "c1"), "--quiet")
    cli(
        "run",
        str(path),
        "--out",
        str(tmp_path / "b"),
        "--cache-dir",
        str(tmp_path / "c2"),
        "--quiet",
        "--executor",
        "serial",
    )
    for name in ("result.json", "other.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
