"""batch.py — one graph over many cases, locally or on a Dask cluster, sharing one cache.

Cases come from a CSV (a ``case`` column, then one column per graph input, paths
relative to the CSV) or from a glob of case folders (each folder feeds the graph's
only input). Every case writes ``OUT/<case>/``; a failing case never stops the
others; ``OUT/batch_summary.json`` and ``.csv`` list status, seconds and key metrics.
On Dask every node of every case is a task on the cluster; artefacts travel through
the cache directory, which all workers must reach (a shared filesystem).
"""

from __future__ import annotations

import csv
import glob as globbing
import json
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bonegraph.cache import Cache, default_cache_root
from bonegraph.errors import BonegraphError, UserError
from bonegraph.graph import Graph, load_graph
from bonegraph.scheduler import Scheduler

CASE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
SUMMARY_METRICS = ("overlap_volume_after_mm3", "gap_mean_mm", "rms_mm")


def read_cases(spec: str, graph: Graph) -> list[tuple[str, dict[str, str]]]:
    """[(case name, {input name: path})] from a cases CSV or a folder glob."""
    path = Path(spec)
    if path.suffix.lower() == ".csv":
        if not path.is_file():
            raise UserError(f"--cases {spec}: no such file")
        try:
            with open(path, newline="", encoding="utf-8") as handle:
                rows = list(csv.DictReader(handle))
        except UnicodeDecodeError:
            raise UserError(f"--cases {spec}: not UTF-8 text; save the cases file as UTF-8 CSV") from None
        for number, row in enumerate(rows, start=2):
            if None in row:
                raise UserError(f"--cases {spec}: line {number} has more fields than the header")
        if not rows or "case" not in rows[0]:
            raise UserError(
                f"--cases {spec}: needs a header with a 'case' column and one column per graph input"
            )
        unknown = set(rows[0]) - {"case"} - set(graph.inputs)
        if unknown:
            raise UserError(
                f"--cases {spec}: column {sorted(unknown)[0]!r} is not a graph input ({', '.join(graph.inputs)})"
            )
        cases = [
            (row["case"], {k: str(path.parent / v) for k, v in row.items() if k != "case" and v})
            for row in rows
        ]
    else:
        if len(graph.inputs) != 1:
            raise UserError(f"--cases {spec}: a folder glob needs a graph with exactly one input; use a CSV")
        (name,) = graph.inputs
        matches = sorted(Path(p) for p in globbing.glob(spec))
        if not matches:
            raise UserError(f"--cases {spec}: the pattern matches nothing")
        cases = [(m.name, {name: str(m)}) for m in matches]
    names = [case for case, _ in cases]
    for case in names:
        if not CASE_NAME.match(case):
            raise UserError(f"case name {case!r} must be letters, digits, '_', '-', '.' (it names a folder)")
    if len(set(names)) != len(names):
        raise UserError(f"--cases {spec}: case names must be unique")
    return cases


def _key_metrics(out: Path) -> dict:
    """A few headline numbers from the case's metrics.json, if it wrote one."""
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return {}
    found = {}
    for section in ("pairs", "deviation"):
        for entry in (metrics.get(section) or {}).values():
            for key in SUMMARY_METRICS:
                if isinstance(entry, dict) and isinstance(entry.get(key), (int, float)):
                    found[key] = max(found.get(key, float("-inf")), entry[key])
    return found


def run_case(graph: Graph, cache: Cache, case: str, inputs: dict, out: Path, executor: str, client) -> dict:
    started = time.perf_counter()
    row = {"case": case, "status": "ok", "seconds": 0.0, "computed": 0, "cached": 0, "error": ""}
    try:
        scheduler = Scheduler(graph, cache, executor=executor, client=client, progress=False)
        result = scheduler.run(out / case, inputs)
        statuses = [n["status"] for n in result.manifest["nodes"]]
        row["computed"], row["cached"] = statuses.count("miss"), statuses.count("hit")
        failed = [n for n in result.manifest["nodes"] if n["status"] == "failed"]
        if failed:
            row["status"], row["error"] = "failed", f"node '{failed[0]['id']}': {failed[0].get('error', '')}"
        row.update(_key_metrics(out / case))
    except BonegraphError as exc:
        row["status"], row["error"] = "failed", str(exc).splitlines()[0]
    except Exception as exc:  # one case's unexpected error must not stop the other cases
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}"
    row["seconds"] = round(time.perf_counter() - started, 3)
    return row


def batch(
    graph_path: Path,
    cases_spec: str,
    out: Path,
    executor: str = "local",
    scheduler_address: str | None = None,
    workers: int = 2,
    overrides: dict | None = None,
    cache_dir: Path | None = None,
) -> list[dict]:
    """Run every case; return the summary rows (also written to OUT/batch_summary.*)."""
    graph = load_graph(graph_path, overrides)
    cases = read_cases(cases_spec, graph)
    cache = Cache(cache_dir) if cache_dir else Cache(default_cache_root(graph.source))
    cache.ensure_writable()
    out.mkdir(parents=True, exist_ok=True)
    if executor == "dask":
        rows = _run_on_dask(graph, cache, cases, out, scheduler_address, workers)
    else:
        rows = [run_case(graph, cache, case, inputs, out, "pool", None) for case, inputs in cases]
    write_summary(out, rows)
    return rows


def _run_on_dask(graph, cache, cases, out, address, workers) -> list[dict]:
    from distributed import Client, LocalCluster

    cluster = None
    if address is None:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        address = cluster
    client = Client(address)
    try:
        lock = threading.Lock()
        rows: dict[str, dict] = {}

        def one(case_inputs):
            case, inputs = case_inputs
            row = run_case(graph, cache, case, inputs, out, "dask", client)
            with lock:
                rows[case] = row

        pool = ThreadPoolExecutor(max_workers=max(1, min(len(cases), 8)))
        try:
            list(pool.map(one, cases))
        finally:   # on SIGTERM do not wait for the cases: closing the cluster below ends them
            pool.shutdown(wait=False, cancel_futures=True)
        return [rows[case] for case, _ in cases]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def write_summary(out: Path, rows: list[dict]) -> None:
    (out / "batch_summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(out / "batch_summary.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
