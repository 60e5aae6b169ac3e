"""scheduler.py — plan and run a graph: cache keys, hits, parallel misses, outputs, manifest.

A node's key is the sha256 of its *key components*: key-schema version, type,
version, implementation fingerprint, canonical params, the content hashes of its
inputs and the versions of its declared libraries. Nodes are visited in topological
order; a node whose key is in the cache is a hit without running anything, so an
unchanged rerun never starts a worker. Misses run on the executor as soon as their
inputs exist; a failure stops its descendants only. Outputs are staged inside the
out dir and moved into place; the manifest records every node and no patient data.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import time
import uuid
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path, PurePosixPath

import networkx as nx

from bonegraph import compile_progress
from bonegraph.artifacts.base import Artifact
from bonegraph.artifacts.paths import InputPath
from bonegraph.cache import Cache, CorruptEntry, default_cache_root, process_alive
from bonegraph.compile_ahead import node_kernels
from bonegraph.errors import BonegraphError, InputFileError, NodeExecutionError, UserError
from bonegraph.executors import make_executor
from bonegraph.filehash import FileHashMemo, hash_input
from bonegraph.fingerprint import module_fingerprint, remember_sources, save_sources
from bonegraph.graph import Graph
from bonegraph.hashing import canonical, canonical_json
from bonegraph.progress import Progress
from bonegraph.termination import Terminated, uninterrupted

KEY_SCHEMA = 1
STAGING_PREFIX = ".bonegraph-staging-"


def key_components(graph: Graph, node_id: str, input_hashes: dict[str, str]) -> dict:
    """The dict whose canonical hash is the node's cache key."""
    decl = graph.nodes[node_id]
    return {
        "schema": KEY_SCHEMA,
        "type": decl.type,
        "version": decl.spec.version,
        "code": module_fingerprint(decl.spec.module),
        "params": decl.params.model_dump(mode="json"),
        "inputs": dict(sorted(input_hashes.items())),
        "libraries": decl.spec.library_versions(),
    }


def key_of(components: dict) -> str:
    return hashlib.sha256(canonical_json(components).encode()).hexdigest()


def changed_components(old: dict | None, new: dict, prefix: str) -> list[str]:
    """Dotted names of the key components that differ, e.g. ``clean.params.iterations``."""
    if old is None:
        return [f"{prefix} (not run before)"]
    changes = []
    for name in sorted(set(old) | set(new)):
        a, b = old.get(name), new.get(name)
        if isinstance(a, dict) and isinstance(b, dict):
            changes += [
                f"{prefix}.{name}.{k}"
                for k in sorted(set(a) | set(b))
                if canonical(a.get(k)) != canonical(b.get(k))
            ]
        elif canonical(a) != canonical(b):
            changes.append(f"{prefix}.{name}")
    return changes


@dataclass
class NodeState:
    status: str = "pending"
    key: str | None = None
    components: dict | None = None
    outputs: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    error: str | None = None
    exit_code: int = 0
    traceback: str = ""
    waited: bool = False


@dataclass
class RunResult:
    """What ``run`` returns: the manifest, the cache, and lazy access to artefacts."""

    manifest: dict
    cache: Cache
    graph: Graph
    states: dict[str, NodeState]

    @property
    def ok(self) -> bool:
        return self.manifest["status"] == "ok"

    def artifact(self, ref: str) -> Artifact:
        """The artefact at ``"node.port"`` (read and verified from the cache)."""
        node_id, _, port = ref.partition(".")
        return self.cache.get(self.states[node_id].outputs[port])

    @property
    def outputs(self) -> dict[str, Artifact]:
        """Graph outputs by name."""
        return {name: self.artifact(ref) for name, ref in self.graph.outputs.items()}


class Scheduler:
    """Runs one graph against one cache with one executor."""

    def __init__(
        self,
        graph: Graph,
        cache: Cache,
        executor: str = "pool",
        jobs: int | None = None,
        client=None,
        progress: bool = True,
    ) -> None:
        self.graph = graph
        self.cache = cache
        self.executor = make_executor(executor, jobs, client)
        self.progress_enabled = progress
        self._compiling_ahead = False   # started at the run's first miss

    # --- inputs -----------------------------------------------------------------------
    def resolve_inputs(self, given: dict[str, str], nodes: list[str] | None = None) -> dict[str, InputPath]:
        """Hash the graph inputs that ``nodes`` (default: all) read: ``--input`` or the default
        (relative to the graph file)."""
        unknown = set(given) - set(self.graph.inputs)
        if unknown:
            known = ", ".join(self.graph.inputs) or "none"
            raise UserError(
                f"--input {sorted(unknown)[0]}: the graph declares no such input (inputs: {known})"
            )
        needed = {
            wire.partition(".")[2]
            for node_id, decl in self.graph.nodes.items()
            if nodes is None or node_id in nodes
            for wire in decl.inputs.values()
            if wire.startswith("$inputs.")
        }
        memo = FileHashMemo(self.cache.memo_file if self.cache.root.exists() else None)
        resolved = {}
        for name in sorted(needed):
            spec = given.get(name)
            if spec is None:
                default = self.graph.inputs[name].get("default")
                if default is None:
                    raise UserError(f"graph input {name!r} is required: pass --input {name}=PATH")
                base = self.graph.source.parent if self.graph.source else Path.cwd()
                spec = str(base / default)
            resolved[name] = hash_input(str(spec), memo)
        memo.save()
        return resolved

    # --- run --------------------------------------------------------------------------
    def run(
        self,
        out: Path | None,
        inputs: dict[str, str] | None = None,
        force: tuple[str, ...] = (),
        until: str | None = None,
    ) -> RunResult:
        started = time.perf_counter()
        out_dir = prepare_out_dir(out) if out is not None else None
        self.cache.ensure_writable()
        selected = self._selected(until)
        forced = self._forced(force)
        resolved_inputs = self.resolve_inputs(inputs or {}, selected)
        history = self._load_history()
        states = {nid: NodeState() for nid in selected}
        progress = Progress({nid: self.graph.nodes[nid].type for nid in selected}, self.progress_enabled)
        written: list[str] = []
        output_error: BonegraphError | None = None
        remember_sources(self.cache.source_memo_file if self.cache.root.exists() else None)
        try:
            with compile_progress.reporting(progress.message):
                self._execute(selected, forced, resolved_inputs, states, progress)
                save_sources()
                if out_dir is not None and all(s.status in ("hit", "miss") for s in states.values()):
                    try:
                        written = self._materialise(out_dir, states, selected, forced, resolved_inputs, progress)
                    except BonegraphError as exc:
                        output_error = exc
        except (KeyboardInterrupt, Terminated):
            self.executor.terminate()   # stop the workers now, not after their running nodes
            raise
        finally:
            progress.close()
            self.executor.shutdown()
        self._save_history(history, states)
        manifest = self._manifest(states, resolved_inputs, time.perf_counter() - started, written)
        if output_error is not None:
            manifest["status"], manifest["error"] = "failed", scrub_paths(str(output_error), resolved_inputs)
        if out_dir is not None:
            write_json_atomic(out_dir / "manifest.json", manifest)
        if output_error is not None:
            raise output_error
        return RunResult(manifest, self.cache, self.graph, states)

    def _selected(self, until: str | None) -> list[str]:
        order = self.graph.order()
        if until is None:
            return order
        if until not in self.graph.nodes:
            raise UserError(f"--until {until}: no such node (nodes: {', '.join(order)})")
        keep = nx.ancestors(self.graph.dag, until) | {until}
        return [n for n in order if n in keep]

    def _forced(self, force: tuple[str, ...]) -> set[str]:
        forced: set[str] = set()
        for node_id in force:
            if node_id not in self.graph.nodes:
                raise UserError(f"--force {node_id}: no such node in the graph")
            forced |= nx.descendants(self.graph.dag, node_id) | {node_id}
        return forced

    def _input_refs(self, node_id: str, states: dict[str, NodeState], inputs: dict[str, InputPath]):
        """(port -> content hash, port -> task reference) for a node whose inputs are ready."""
        hashes, refs = {}, {}
        for port, wire in self.graph.nodes[node_id].inputs.items():
            head, _, tail = wire.partition(".")
            if head == "$inputs":
                artifact = inputs[tail]
                hashes[port] = artifact.content_hash()
                refs[port] = {"input_path": artifact.to_payload()[0]}
            else:
                hashes[port] = states[head].outputs[tail]
                refs[port] = {"hash": hashes[port]}
        return hashes, refs

    def _compile_ahead(self, nodes: list[str]) -> None:
        """Start compiling the numba kernels of ``nodes`` (run order) beside them (``compile_ahead``)."""
        specs = {node_id: self.graph.nodes[node_id].spec for node_id in nodes}
        self.executor.compile_ahead({n: node_kernels(spec.module, spec.function.__name__) for n, spec in specs.items()})

    def _execute(self, selected, forced, inputs, states, progress) -> None:
        running: dict = {}
        waiting = list(selected)
        while waiting or running:
            before = len(waiting)
            for node_id in list(waiting):
                preds = list(self.graph.dag.predecessors(node_id))
                if any(states[p].status in ("failed", "skipped") for p in preds):
                    states[node_id].status = "skipped"
                    states[node_id].error = "an upstream node failed"
                    progress.update(node_id, "skipped")
                    waiting.remove(node_id)
                    continue
                if not all(states[p].status in ("hit", "miss") for p in preds):
                    continue
                waiting.remove(node_id)
                hashes, refs = self._input_refs(node_id, states, inputs)
                state = states[node_id]
                state.components = key_components(self.graph, node_id, hashes)
                state.key = key_of(state.components)
                record = None if node_id in forced else self.cache.lookup(state.key)
                if record is not None:
                    state.status, state.outputs = "hit", record.outputs
                    progress.update(node_id, "hit")
                    continue
                task = self._task(node_id, state, refs, node_id in forced)
                if self.executor.compiles_ahead and not self._compiling_ahead:
                    # the run's first miss: its kernels and those to come, decided before the pool's
                    # workers start (their imports would fill the cores spare_core looks at)
                    self._compiling_ahead = True
                    self._compile_ahead([node_id, *waiting])
                progress.update(node_id, "running")
                running[self.executor.submit(task)] = node_id
            if not running:
                if len(waiting) == before:
                    raise BonegraphError(f"scheduler stalled with {waiting} waiting (a bug: please report)")
                continue
            for handle in self.executor.wait(list(running)):
                node_id = running.pop(handle)
                result = self.executor.result(handle)
                if self.executor.compiles_ahead:
                    self.executor.node_finished(node_id)
                self._finish(node_id, result, states, waiting, progress)

    def _task(self, node_id: str, state: NodeState, refs: dict, force: bool) -> dict:
        decl = self.graph.nodes[node_id]
        return {
            "cache_root": str(self.cache.root),
            "node_id": node_id,
            "type": decl.type,
            "params": decl.params.model_dump(mode="json"),
            "inputs": refs,
            "key": state.key,
            "force": force,
        }

    def _finish(self, node_id, result, states, waiting, progress) -> None:
        state = states[node_id]
        status = result["status"]
        if status == "corrupt-input":
            producer = self._producer_of(result["hash"], states)
            if producer is not None and producer not in waiting:
                self.cache.forget(states[producer].key)
                states[producer] = NodeState()
                waiting[:0] = [producer]
                progress.update(producer, "pending", note="cached payload was corrupt: recomputing")
            states[node_id] = NodeState()
            waiting.append(node_id)
            return
        state.status = status
        state.seconds = result.get("seconds", 0.0)
        state.waited = result.get("waited", False)
        if status == "failed":
            state.error, state.exit_code, state.traceback = (
                result["error"],
                result["exit_code"],
                result["traceback"],
            )
            progress.update(node_id, "failed", state.seconds, note=state.error)
        else:
            state.outputs = result["outputs"]
            progress.update(
                node_id, status, state.seconds, note="computed by another run" if state.waited else ""
            )

    def _producer_of(self, artifact_hash: str, states: dict[str, NodeState]) -> str | None:
        for node_id, state in states.items():
            if artifact_hash in state.outputs.values():
                return node_id
        return None

    # --- outputs ----------------------------------------------------------------------
    def _materialise(self, out_dir, states, selected, forced, inputs, progress) -> list[str]:
        """Write graph outputs under ``out_dir``; a corrupt cached output is recomputed once."""
        chosen = {n: r for n, r in self.graph.outputs.items() if r.partition(".")[0] in states}
        artifacts = {}
        for name, ref in chosen.items():
            node_id, _, port = ref.partition(".")
            try:
                artifacts[name] = self.cache.get(states[node_id].outputs[port])
            except CorruptEntry:
                self.cache.forget(states[node_id].key)
                states[node_id] = NodeState()
                self._execute([node_id], forced, inputs, states, progress)
                if states[node_id].status not in ("hit", "miss"):
                    return []
                artifacts[name] = self.cache.get(states[node_id].outputs[port])
        return write_outputs(out_dir, artifacts)

    # --- provenance -------------------------------------------------------------------
    def _graph_id(self) -> str:
        source = str(self.graph.source.resolve()) if self.graph.source else self.graph.name
        return hashlib.sha256(source.encode()).hexdigest()[:24]

    def _load_history(self) -> dict:
        try:
            return json.loads(self.cache.history_file(self._graph_id()).read_text())
        except (OSError, ValueError):
            return {}

    def _save_history(self, history: dict, states: dict[str, NodeState]) -> None:
        for node_id, state in states.items():
            if state.components is not None and state.status in ("hit", "miss"):
                history[node_id] = state.components
        # The history only feeds `explain`; a run must not fail because it cannot be written.
        with contextlib.suppress(OSError):
            write_json_atomic(self.cache.history_file(self._graph_id()), history)

    def explain(self, inputs: dict[str, str] | None = None) -> list[dict]:
        """Per node: would it hit, and which key components changed since the last run."""
        resolved = self.resolve_inputs(inputs or {})
        history = self._load_history()
        states = {nid: NodeState() for nid in self.graph.order()}
        rows = []
        for node_id in self.graph.order():
            preds = list(self.graph.dag.predecessors(node_id))
            if not all(states[p].status == "hit" for p in preds):
                stale = [p for p in preds if states[p].status != "hit"]
                rows.append({"node": node_id, "status": "miss", "changed": [f"upstream {', '.join(stale)}"]})
                states[node_id].status = "miss"
                continue
            hashes, _ = self._input_refs(node_id, states, resolved)
            components = key_components(self.graph, node_id, hashes)
            record = self.cache.lookup(key_of(components))
            if record is not None:
                states[node_id].status, states[node_id].outputs = "hit", record.outputs
                rows.append({"node": node_id, "status": "hit", "changed": []})
            else:
                states[node_id].status = "miss"
                changed = changed_components(history.get(node_id), components, node_id)
                rows.append(
                    {"node": node_id, "status": "miss", "changed": changed or ["cache entry missing"]}
                )
        return rows

    def _manifest(self, states, inputs, seconds, written) -> dict:
        failed = [n for n, s in states.items() if s.status == "failed"]
        libraries = {}
        for decl in self.graph.nodes.values():
            libraries.update(decl.spec.library_versions())
        for name in ("bonegraph", "numpy"):
            libraries[name] = metadata.version(name)
        return {
            "bonegraph_manifest": 1,
            "graph": {
                "name": self.graph.name,
                "file": self.graph.source.name if self.graph.source else None,
                "resolved": self.graph.document,
                "params": self.graph.resolved_params(),
            },
            "status": "failed"
            if failed
            else ("ok" if all(s.status in ("hit", "miss") for s in states.values()) else "incomplete"),
            "inputs": {name: {"digest": a.digest, "files": len(a.files)} for name, a in inputs.items()},
            "nodes": [
                {
                    "id": node_id,
                    "type": self.graph.nodes[node_id].type,
                    "version": self.graph.nodes[node_id].spec.version,
                    "key": state.key,
                    "status": state.status,
                    "seconds": round(state.seconds, 4),
                    "outputs": state.outputs,
                    **({"waited_for_other_run": True} if state.waited else {}),
                    **({"error": scrub_paths(state.error, inputs)} if state.error else {}),
                }
                for node_id, state in states.items()
            ],
            "outputs": sorted(written),
            "libraries": dict(sorted(libraries.items())),
            "python": platform.python_version(),
            "seconds": round(seconds, 4),
            "executor": self.executor.name,
            "kernels_ahead_s": getattr(self.executor, "kernels_ahead_s", {}),
        }


def scrub_paths(text: str, inputs: dict[str, InputPath]) -> str:
    """``text`` with every input folder replaced by ``$inputs.<name>``: clinical folder names
    often name the patient, and the manifest must not."""
    for name, artifact in inputs.items():
        for location in sorted({str(artifact.root), artifact.spec}, key=len, reverse=True):
            if location and location != "/":
                text = text.replace(location, f"$inputs.{name}")
    return text


def prepare_out_dir(out: Path) -> Path:
    """Create the out dir and prove it writable, or raise a one-line ``UserError``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".bonegraph-probe-{uuid.uuid4().hex}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(
            f"--out {out}: cannot write there ({exc.strerror}); choose a writable folder"
        ) from None
    remove_dead_staging(out)
    return out.resolve()


def write_outputs(out_dir: Path, artifacts: dict[str, Artifact]) -> list[str]:
    """Export artefacts into a staging folder inside ``out_dir``, then move each file in.

    Every target must stay inside ``out_dir``: ``..``, absolute names and symlinks that
    lead outside are refused, and nothing is moved until every export succeeded. Files an earlier
    run wrote into the same folders and this one does not (``stale_outputs``) go, so a print
    folder never mixes parts of two runs.
    """
    staging = out_dir / f"{STAGING_PREFIX}{os.getpid()}-{uuid.uuid4().hex}"
    staging.mkdir()
    try:
        produced, written_by = [], {}
        for name, artifact in artifacts.items():
            for path in artifact.export(staging, name):
                if path in written_by:
                    raise UserError(f"graph outputs {written_by[path]!r} and {name!r} both write "
                                    f"{path.relative_to(staging)}; rename one of the outputs")
                written_by[path] = name
                produced.append(path)
        moves = []
        for path in produced:
            relative = path.resolve().relative_to(staging.resolve())
            target = out_dir / relative
            _check_inside(out_dir, target)
            moves.append((path, target))
        written = [str(target.relative_to(out_dir)) for _, target in moves]
        stale = stale_outputs(out_dir, written)
        with uninterrupted():   # all of the run's files or none
            for source, target in moves:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
            for path in stale:
                path.unlink(missing_ok=True)
        return written
    except OSError as exc:
        raise UserError(f"--out {out_dir}: cannot write outputs ({exc.strerror})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def stale_outputs(out_dir: Path, written: list[str]) -> list[Path]:
    """The files the previous run's manifest in ``out_dir`` lists as its outputs that this run,
    writing ``written`` (paths relative to ``out_dir``), does not write again, in the folders it
    writes into (a run stopped early with ``--until`` leaves the other folders alone). Only files
    bonegraph wrote are ever named; none outside ``out_dir``."""
    try:
        previous = json.loads((out_dir / "manifest.json").read_text()).get("outputs") or []
    except (OSError, ValueError, AttributeError):
        return []
    folders = {PurePosixPath(path).parent for path in written}
    stale = []
    for name in set(previous) - set(written):
        if not isinstance(name, str) or PurePosixPath(name).parent not in folders:
            continue
        path = out_dir / name
        try:
            _check_inside(out_dir, path)
        except InputFileError:
            continue
        if path.is_file() and not path.is_symlink():
            stale.append(path)
    return sorted(stale)


def remove_dead_staging(out_dir: Path) -> None:
    """Delete staging folders left in ``out_dir`` by runs that died (their pid is gone)."""
    for folder in out_dir.glob(f"{STAGING_PREFIX}*"):
        owner = folder.name[len(STAGING_PREFIX) :].split("-", 1)[0]
        if not owner.isdigit() or not process_alive(int(owner)):
            shutil.rmtree(folder, ignore_errors=True)


def _check_inside(out_dir: Path, target: Path) -> None:
    root = out_dir.resolve()
    probe = target
    while probe != out_dir and probe != probe.parent:
        if probe.is_symlink():
            raise InputFileError(target, f"is a link leading outside the out dir {out_dir}; remove it")
        probe = probe.parent
    if not target.resolve().is_relative_to(root):
        raise InputFileError(target, f"resolves outside the out dir {out_dir}; refusing to write")


def write_json_atomic(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")
    os.replace(tmp, path)


def run(
    graph: Graph | str | Path,
    overrides: dict[str, object] | None = None,
    inputs: dict[str, str] | None = None,
    out: str | Path | None = None,
    *,
    executor: str = "pool",
    jobs: int | None = None,
    force: tuple[str, ...] = (),
    until: str | None = None,
    cache_dir: str | Path | None = None,
    client=None,
    progress: bool = False,
) -> RunResult:
    """Run a graph (object or file) and return its ``RunResult`` (manifest + artefacts).

    Raises ``NodeExecutionError`` for the first failed node after the run finished
    every independent branch (the manifest is written either way).
    """
    from bonegraph.graph import load_graph

    if not isinstance(graph, Graph):
        graph = load_graph(graph, overrides)
    elif overrides:
        raise ValueError("pass overrides with a graph path, or apply them when loading")
    cache = Cache(Path(cache_dir)) if cache_dir else Cache(default_cache_root(graph.source))
    scheduler = Scheduler(graph, cache, executor=executor, jobs=jobs, client=client, progress=progress)
    result = scheduler.run(Path(out) if out is not None else None, inputs, force, until)
    failures = [(n, s) for n, s in result.states.items() if s.status == "failed"]
    if failures:
        node_id, state = failures[0]
        error = NodeExecutionError(
            node_id, graph.nodes[node_id].type, state.error or "failed", state.exit_code or 1
        )
        error.result = result
        error.node_traceback = state.traceback
        raise error
    return result


__all__ = ["BonegraphError", "RunResult", "Scheduler", "run"]
