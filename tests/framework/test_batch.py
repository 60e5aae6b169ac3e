"""bonegraph batch over cases, locally and on a real dask.distributed LocalCluster."""

import json

from conftest import cli, write_graph


def batch_setup(tmp_path):
    graph = write_graph(
        tmp_path,
        {
            "bonegraph": 1,
            "inputs": {"data": {"type": "path"}},
            "nodes": {
                "r": {"type": "test.read_text", "inputs": {"path": "$inputs.data"}},
                "a": {"type": "test.add", "params": {"amount": 1.0}, "inputs": {"a": "r.out"}},
            },
            "outputs": {"result": "a.out"},
        },
    )
    for i in range(4):
        (tmp_path / f"case{i}.txt").write_text("x" * (i + 1))
    rows = ["case,data"] + [f"c{i},case{i}.txt" for i in range(4)] + ["broken,missing.txt"]
    (tmp_path / "cases.csv").write_text("\n".join(rows) + "\n")
    return graph


def test_batch_on_a_dask_localcluster_matches_local_runs(tmp_path):
    graph = batch_setup(tmp_path)
    dask = cli(
        "batch",
        str(graph),
        "--cases",
        str(tmp_path / "cases.csv"),
        "--out",
        str(tmp_path / "dask"),
        "--executor",
        "dask",
        "--workers",
        "2",
        "--cache-dir",
        str(tmp_path / "cache_dask"),
        timeout=300,
    )
    assert dask.returncode == 1, dask.stderr  # the broken case fails, the others finish
    summary = {row["case"]: row for row in json.loads((tmp_path / "dask/batch_summary.json").read_text())}
    assert [summary[f"c{i}"]["status"] for i in range(4)] == ["ok"] * 4
    assert summary["broken"]["status"] == "failed" and "missing.txt" in summary["broken"]["error"]
    local = cli(
        "batch",
        str(graph),
        "--cases",
        str(tmp_path / "cases.csv"),
        "--out",
        str(tmp_path / "local"),
        "--cache-dir",
        str(tmp_path / "cache_local"),
        timeout=300,
    )
    assert local.returncode == 1
    for i in range(4):
        a = (tmp_path / f"dask/c{i}/result.json").read_bytes()
        assert a == (tmp_path / f"local/c{i}/result.json").read_bytes()
        assert json.loads(a) == {"value": float(i + 2)}
        manifest = json.loads((tmp_path / f"dask/c{i}/manifest.json").read_text())
        assert manifest["executor"] == "dask"
