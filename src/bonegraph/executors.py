"""executors.py — where node tasks run: in-process (serial), a local process pool, Dask.

A *task* is a small JSON-able dict (node type, params, input references, key, cache
root). ``execute_task`` runs it anywhere the cache directory is reachable: it takes
the per-key lock, re-checks the cache (another run may have finished it meanwhile),
loads and verifies inputs, calls the node, commits outputs, and returns a JSON-able
result. Artefacts never travel between processes except through the cache.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import threading
import time
import traceback
from pathlib import Path

from bonegraph import compile_progress, worker_process
from bonegraph.artifacts.base import Artifact
from bonegraph.artifacts.paths import InputPath
from bonegraph.cache import Cache, CorruptEntry
from bonegraph.compile_ahead import AheadCompiler
from bonegraph.errors import BonegraphError
from bonegraph.registry import discover, get_node


def _load_input(cache: Cache, ref: dict) -> Artifact:
    if "input_path" in ref:
        return InputPath.from_payload(ref["input_path"], {})
    return cache.get(ref["hash"])


def execute_task(task: dict) -> dict:
    """Run one node task against the cache at ``task["cache_root"]`` (see module doc)."""
    started = time.perf_counter()
    discover()
    cache = Cache(Path(task["cache_root"]))
    spec = get_node(task["type"])
    if spec is None:
        return _failure(
            f"node type {task['type']!r} is not registered in this worker process; install its package "
            "where the workers run (or set $BONEGRAPH_NODE_MODULES there too)",
            2,
            started,
        )
    try:
        with cache.lock(task["key"]):
            if not task.get("force"):
                record = cache.lookup(task["key"])
                if record is not None:
                    return {"status": "hit", "outputs": record.outputs, "seconds": 0.0, "waited": True}
            inputs = {}
            for port, ref in task["inputs"].items():
                try:
                    inputs[port] = _load_input(cache, ref)
                except CorruptEntry as exc:
                    return {"status": "corrupt-input", "hash": ref["hash"], "error": str(exc)}
            for port in spec.inputs:
                inputs.setdefault(port, None)
            params = spec.params.model_validate_json(json.dumps(task["params"]))
            compute_start = time.perf_counter()
            result = spec.function(params=params, **inputs)
            seconds = time.perf_counter() - compute_start
            _check_result(spec, result)
            hashes = cache.commit(task["key"], task["type"], result, seconds)
            summaries = {port: artifact.summary() for port, artifact in result.items()}
            return {"status": "miss", "outputs": hashes, "seconds": seconds, "summaries": summaries}
    except BonegraphError as exc:
        return _failure(str(exc), exc.exit_code, started)
    except Exception as exc:  # a node's own bug or a library error: report, never crash the run
        return _failure(f"{type(exc).__name__}: {exc}", 1, started)


def failure_result(message: str, exit_code: int = 1, trace: str = "", seconds: float = 0.0) -> dict:
    """The task result of a failed node: its one-line error, exit code and traceback."""
    return {
        "status": "failed",
        "error": message.splitlines()[0] if message else "failed",
        "exit_code": exit_code,
        "traceback": trace,
        "seconds": seconds,
    }


def _failure(message: str, exit_code: int, started: float) -> dict:
    return failure_result(message, exit_code, traceback.format_exc(), time.perf_counter() - started)


def _check_result(spec, result: object) -> None:
    if not isinstance(result, dict) or set(result) != set(spec.outputs):
        got = sorted(result) if isinstance(result, dict) else type(result).__name__
        raise TypeError(f"{spec.type} returned {got}, declared outputs are {sorted(spec.outputs)}")
    for port, artifact in result.items():
        if not isinstance(artifact, spec.outputs[port].types):
            raise TypeError(
                f"{spec.type}.{port} returned {type(artifact).__name__}, declared {spec.outputs[port].type_names}"
            )


class SerialExecutor:
    """Runs each task in this process at submission (for debugging: tracebacks are local)."""

    name = "serial"
    compiles_ahead = False   # the kernels compile in this process at their first call

    def submit(self, task: dict) -> cf.Future:
        future: cf.Future = cf.Future()
        future.set_result(execute_task(task))
        return future

    def wait(self, handles: list) -> list:
        return [h for h in handles if h.done()]

    def result(self, handle) -> dict:
        return handle.result()

    def shutdown(self) -> None:
        pass

    def terminate(self) -> None:
        pass   # tasks run in this process: the interruption already stopped them


class PoolExecutor:
    """A local process pool (PyMeshLab and Python code hold the GIL); started on first use.

    Its workers die with this process (see ``worker_process``) and never run the main script;
    their compile lines (``compile_progress``) come back through a queue and are shown by this
    process, so they reach the run's progress display instead of garbling it. ``compile_ahead``
    starts one more worker that compiles the run's kernels while the nodes run
    (``bonegraph.compile_ahead``), when the machine has a spare core."""

    name = "pool"
    compiles_ahead = True

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = max(1, jobs or os.cpu_count() or 1)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._lines = None
        self._relay: threading.Thread | None = None
        self._compiler: AheadCompiler | None = None
        self.kernels_ahead_s: dict[str, float] = {}

    def _ensure_relay(self, context) -> None:
        if self._lines is None:
            self._lines = context.SimpleQueue()
            self._relay = threading.Thread(target=_relay_lines, args=(self._lines,), daemon=True)
            self._relay.start()

    def compile_ahead(self, needs: dict[str, tuple[tuple[str, str], ...]]) -> None:
        """Compile the kernels of the nodes to come (node id -> kernels, run order) in one extra
        worker process while they wait (``compile_ahead.AheadCompiler``); once per run."""
        if self._compiler is not None or not any(needs.values()) or not spare_core():
            return
        context = worker_process.WorkerContext()
        self._ensure_relay(context)
        initargs = (os.getpid(), self._lines.put)
        self._compiler = AheadCompiler(
            lambda: cf.ProcessPoolExecutor(1, mp_context=context, initializer=_start_worker, initargs=initargs), needs
        )

    def node_finished(self, node_id: str) -> None:
        """``node_id`` is done: the kernels only it could call are no longer compiled ahead."""
        if self._compiler is not None:
            self._compiler.queue.node_finished(node_id)

    def _stop_compiler(self) -> None:
        """Stop the compile-ahead worker, keeping the seconds of the kernels it finished."""
        if self._compiler is not None:
            self._compiler.stop(worker_process.kill_workers)
            self.kernels_ahead_s.update(self._compiler.seconds)
            self._compiler = None

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            context = worker_process.WorkerContext()
            self._ensure_relay(context)
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=context,
                initializer=_start_worker,
                initargs=(os.getpid(), self._lines.put),
            )
        return self._pool

    def submit(self, task: dict) -> cf.Future:
        return self._ensure_pool().submit(execute_task, task)

    def wait(self, handles: list) -> list:
        done, _ = cf.wait(handles, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def result(self, handle) -> dict:
        try:
            return handle.result()
        except cf.process.BrokenProcessPool:
            self._pool = None  # a worker died (e.g. a native library crashed); start afresh
            return failure_result("the worker process died (a native library crashed on this input)")

    def shutdown(self) -> None:
        self._stop_compiler()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._relay is not None:
            self._lines.put(None)
            self._relay.join()
            self._lines, self._relay = None, None

    def terminate(self) -> None:
        """Stop now (the run was interrupted): kill the workers, drop queued and running tasks."""
        if self._pool is not None:
            worker_process.kill_workers(self._pool)
        self._stop_compiler()
        self.shutdown()


IDLE_SAMPLE_S = 0.1  # how long spare_core watches the processor
SPARE_CORE = 0.9  # ... and how much of a core must sit idle meanwhile


def spare_core() -> bool:
    """Whether the machine has a core nobody uses (``idle_cores`` at least ``SPARE_CORE``; where
    /proc/stat is not there, the 1-minute load average at most cores - 1): only then does compiling
    ahead gain; on a busy machine its extra process and the kernels a run ends up not calling cost
    more than the overlap saves (cold demo at load 3-4.6: 56-58 s with it, 44-52 s without). The load
    average alone misjudged an idle machine: this one's stays near 1 with every core idle."""
    idle = idle_cores(IDLE_SAMPLE_S)
    if idle is None:
        return os.getloadavg()[0] <= (os.cpu_count() or 1) - 1
    return idle >= SPARE_CORE


def idle_cores(sample_s: float) -> float | None:
    """How many cores sat idle (or waiting on I/O) over the next ``sample_s`` seconds, from the
    processor times in /proc/stat (Linux); None where they cannot be read."""

    def times() -> tuple[float, float]:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = [float(value) for value in stat.readline().split()[1:]]
        return fields[3] + fields[4], sum(fields)

    try:
        idle_before, total_before = times()
        time.sleep(sample_s)
        idle_after, total_after = times()
    except (OSError, ValueError, IndexError):
        return None
    if total_after <= total_before:
        return None
    return (os.cpu_count() or 1) * (idle_after - idle_before) / (total_after - total_before)


def _start_worker(parent_pid: int, report) -> None:
    """Pool initializer: die with the process ``parent_pid``, send compile lines to ``report``."""
    worker_process.exit_with_parent(parent_pid)
    compile_progress.set_report(report)


def _relay_lines(lines) -> None:
    """Show the workers' compile lines here until ``None`` arrives."""
    for line in iter(lines.get, None):
        compile_progress.emit(line)


class DaskExecutor:
    """Tasks on a ``dask.distributed`` cluster; workers must reach the cache directory."""

    name = "dask"
    compiles_ahead = False   # each worker compiles (or loads) a kernel at its first call

    def __init__(self, client) -> None:
        self.client = client

    def submit(self, task: dict):
        return self.client.submit(
            execute_task, task, pure=False, key=f"{task['node_id']}-{task['key'][:16]}-{time.time_ns()}"
        )

    def wait(self, handles: list) -> list:
        from distributed import wait

        done, _ = wait(handles, return_when="FIRST_COMPLETED")
        return list(done)

    def result(self, handle) -> dict:
        try:
            return handle.result()
        except Exception as exc:  # a worker lost or killed: report as a node failure
            return failure_result(f"dask worker failed: {exc}")

    def shutdown(self) -> None:
        pass

    def terminate(self) -> None:
        pass   # the cluster belongs to the batch, which closes it


def make_executor(name: str, jobs: int | None = None, client=None):
    """``serial`` | ``pool`` (default) | ``dask`` (needs ``client``)."""
    if name == "serial":
        return SerialExecutor()
    if name in ("pool", "local"):
        return PoolExecutor(jobs)
    if name == "dask":
        if client is None:
            raise ValueError("the dask executor needs a distributed.Client")
        return DaskExecutor(client)
    raise ValueError(f"unknown executor {name!r} (serial, pool, dask)")
