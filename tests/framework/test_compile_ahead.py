"""Kernels compiled ahead (bonegraph.compile_ahead): the kernels a node type can call, found in the
source; compiled without data in one process, loaded without compiling in the next; a graph
compiles no kernel it cannot call."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bonegraph.compile_ahead import AheadQueue, node_kernels
from bonegraph.registry import get_node
from conftest import chain_graph, cli, write_graph

ROOT = Path(__file__).resolve().parents[2]
OVERLAP_CHECK = "bonegraph.geometry.removal.overlap_check"


def kernels_of(node_type: str) -> set[str]:
    spec = get_node(node_type)
    return {f"{module.rpartition('.')[2]}.{name}" for module, name in node_kernels(spec.module, spec.function.__name__)}


def test_a_node_reaches_the_kernels_its_code_calls_and_no_others():
    detect = kernels_of("overlap.detect")
    assert {"tri_tri._test_pairs", "tri_tri._segments", "broadphase._pairs", "overlap_regions._edge_parity"} <= detect
    assert "seam_repair._repair" not in detect and "face_gaps._pair_gaps" not in detect
    assert {"face_gaps._pair_gaps", "seam_repair._repair"} <= kernels_of("overlap.remove.boolean")
    # the projection's Boolean cut is its Fallback(cut, 0.0): its seam repair is left to its first call
    assert "face_gaps._pair_gaps" in kernels_of("overlap.remove.project")
    assert "seam_repair._repair" not in kernels_of("overlap.remove.project")
    assert kernels_of("reduce.paired_points") == {"rigid_fit._weighted_moments", "rigid_fit._residuals"}
    assert kernels_of("test.longest_edge") == {"overlap_check._longest_edge"}   # through `import ... as kernel`
    assert kernels_of("mesh.clean") == set() and kernels_of("test.const") == set()


FALLBACKS = '''
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial import signed_distance


@kernel()
def main_kernel(): ...


@kernel()
def rescue_kernel(): ...


@kernel()
def shared_kernel(): ...


@kernel(ahead=False)
def rare_kernel(): ...


def run_pairs(method, checked, fallback=None):
    return method() or (fallback is not None and fallback())


def rescue():
    rescue_kernel()
    shared_kernel()


def by_position():
    def method():
        main_kernel()
        shared_kernel()

    def cut():
        rescue()

    return run_pairs(method, True, cut)


def by_keyword():
    return run_pairs(main_kernel, True, fallback=lambda: signed_distance.grid_nearest())


def module_function_as_fallback():
    return run_pairs(main_kernel, True, rescue)


def called_on_the_normal_path_too():
    def cut():
        rescue_kernel()

    cut()
    return run_pairs(main_kernel, True, fallback=cut)


def rare_branch(points):
    main_kernel()
    if len(points) < 3:
        rare_kernel()
'''


def test_kernels_only_a_fallback_or_a_rare_branch_reaches_are_left_out(tmp_path, monkeypatch):
    (tmp_path / "fallback_source.py").write_text(FALLBACKS)   # read as source, never imported
    monkeypatch.syspath_prepend(str(tmp_path))

    def reached(function: str) -> set[str]:
        return {name for _, name in node_kernels("fallback_source", function)}

    assert reached("by_position") == {"main_kernel", "shared_kernel"}
    assert reached("by_keyword") == {"main_kernel"}   # grid_nearest only through the fallback lambda
    assert reached("module_function_as_fallback") == {"main_kernel"}
    assert reached("called_on_the_normal_path_too") == {"main_kernel", "rescue_kernel"}
    assert reached("rare_branch") == {"main_kernel"}
    # the shipped nodes: the projection's Boolean fallback (seam repair) and the deep-point branch
    # of the detection are compiled when they run, the Boolean node's own seam repair ahead
    assert "seam_repair._repair" not in kernels_of("overlap.remove.project")
    assert {"face_gaps._pair_gaps", "signed_distance.grid_nearest"} <= kernels_of("overlap.remove.project")
    assert "seam_repair._repair" in kernels_of("overlap.remove.boolean")
    assert "signed_distance.all_faces_distances" not in kernels_of("overlap.detect")


def test_the_queue_gives_kernels_first_use_first_once_and_only_for_nodes_not_done():
    needs = {n: node_kernels(get_node(t).module, get_node(t).function.__name__) for n, t in (
        ("fit", "reduce.paired_points"), ("detect", "overlap.detect"), ("remove", "overlap.remove.boolean"))}
    queue = AheadQueue(needs)
    first = [queue.next() for _ in range(3)]
    assert first == [*needs["fit"], needs["detect"][0]]
    queue.node_finished("detect")   # done: its own kernels are dropped, those remove shares are not
    rest = list(iter(queue.next, None))
    assert set(rest) == set(needs["remove"]) - set(first)
    assert len(rest) == len(set(rest)) and ("bonegraph.geometry.spatial.tri_tri", "_test_pairs") not in rest
    assert ("bonegraph.geometry.removal.seam_repair", "_repair") in rest
    queue = AheadQueue(needs)
    queue.node_finished("remove")
    assert ("bonegraph.geometry.removal.seam_repair", "_repair") not in set(iter(queue.next, None))


def run_python(code: str, numba_cache: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


LOAD_AND_COUNT = """
import json, sys
from numba.core import event
compiled = []
class Count(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())
import bonegraph
from bonegraph.compile_ahead import kernel_label, node_kernels
from bonegraph.geometry.spatial.kernels import declared_kernel
result = bonegraph.run(sys.argv[1], inputs={"fragments": sys.argv[2]}, cache_dir=sys.argv[3], executor="serial")
loaded = sorted(
    kernel_label(k) for k in node_kernels(sys.argv[4], sys.argv[5])
    if sum(declared_kernel(*k).dispatcher.stats.cache_hits.values()) > 0
)
regions = result.artifact("detect.overlap").pairs[0].stats["regions"]
print(json.dumps({"compiled": compiled, "loaded": loaded, "regions": regions}))
"""


@pytest.mark.slow
def test_detect_kernels_compiled_ahead_load_in_the_node_without_a_compile(tmp_path):
    """Compiled from their declared types alone, in one process; the detect node in a fresh
    process then loads every kernel it calls from numba's cache and compiles nothing."""
    from bonegraph.artifacts.stl import write_binary_stl
    from overlap_cases import sphere_pair

    numba_cache = tmp_path / "numba"
    spec = get_node("overlap.detect")
    ahead = f"""
from bonegraph.compile_ahead import compile_kernel, node_kernels
for kernel in node_kernels({spec.module!r}, {spec.function.__name__!r}):
    compile_kernel(kernel)
"""
    run_python(ahead, numba_cache)
    assert list(numba_cache.rglob("tri_tri._test_pairs-*.nbi")) and list(numba_cache.rglob("*_edge_parity-*.nbi"))
    assert not list(numba_cache.rglob("*_pair_gaps*")) and not list(numba_cache.rglob("*seam_repair*"))

    va, fa, vb, fb = sphere_pair(push=0.5)
    folder = tmp_path / "pair"
    folder.mkdir()
    (folder / "a.stl").write_bytes(write_binary_stl(va, fa))
    (folder / "b.stl").write_bytes(write_binary_stl(vb, fb))
    script = LOAD_AND_COUNT
    graph = ROOT / "graphs" / "detect_overlap.json"
    env_args = [str(graph), str(folder), str(tmp_path / "cache"), spec.module, spec.function.__name__]
    done = subprocess.run(
        [sys.executable, "-c", script, *env_args],
        env={**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["compiled"] == []
    assert {"tri_tri._test_pairs", "tri_tri._segments", "broadphase._pairs", "overlap_regions._edge_parity"} <= set(
        report["loaded"]
    )
    assert report["regions"] == 1   # two overlapping spheres: one lens


def test_a_pool_run_compiles_only_the_kernels_its_graph_can_call(tmp_path, monkeypatch):
    numba_cache = tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(numba_cache))
    plain = write_graph(tmp_path, chain_graph(), "plain.json")
    done = cli("run", str(plain), "--out", str(tmp_path / "plain"), "--cache-dir", str(tmp_path / "c1"))
    assert done.returncode == 0, done.stderr
    assert "compil" not in done.stderr
    assert json.loads((tmp_path / "plain" / "manifest.json").read_text())["kernels_ahead_s"] == {}
    assert not numba_cache.exists() or not any(numba_cache.rglob("*.nbi"))

    graph = {
        "bonegraph": 1,
        "name": "kernel",
        "nodes": {"edge": {"type": "test.longest_edge", "params": {"size": 3.0}}},
        "outputs": {"edge": "edge.out"},
    }
    edge = write_graph(tmp_path, graph, "edge.json")
    done = cli("run", str(edge), "--out", str(tmp_path / "edge"), "--cache-dir", str(tmp_path / "c2"))
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("compiled  overlap_check._longest_edge in ") == 1   # by the node or ahead, once
    assert set(json.loads((tmp_path / "edge" / "manifest.json").read_text())["kernels_ahead_s"]) <= {
        "overlap_check._longest_edge"
    }
    indexed = {path.name.split("-")[0] for path in numba_cache.rglob("*.nbi")}
    assert "overlap_check._longest_edge" in indexed
    assert not {name for name in indexed if not name.startswith("overlap_check.")}


def test_the_pool_compiles_a_kernel_ahead_into_numbas_cache(tmp_path, monkeypatch):
    from bonegraph import executors

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))   # the spawned worker inherits it
    monkeypatch.setattr(executors, "spare_core", lambda: True)
    pool = executors.PoolExecutor(1)
    try:
        pool.compile_ahead({"edge": ((OVERLAP_CHECK, "_longest_edge"),)})
        deadline = time.monotonic() + 300
        while "overlap_check._longest_edge" not in pool._compiler.seconds and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        pool.shutdown()
    assert "overlap_check._longest_edge" in pool.kernels_ahead_s
    assert list((tmp_path / "numba").rglob("overlap_check._longest_edge-*.nbi"))


def test_a_kernel_outside_bonegraph_is_refused_not_imported():
    from bonegraph.geometry.spatial.kernels import declared_kernel

    assert "this" not in sys.modules  # the stdlib module that prints on import: never imported here
    with pytest.raises(ValueError, match="bonegraph modules only"):
        declared_kernel("this", "s")
    assert "this" not in sys.modules


@pytest.mark.parametrize(("idle", "load", "spare"), [(1.4, 1.0, True), (0.3, 0.0, False), (None, 0.5, True),
                                                     (None, 5.0, False)])
def test_a_spare_core_is_one_that_sits_idle_the_load_average_only_where_that_cannot_be_read(
        monkeypatch, idle, load, spare):
    """An idle machine whose load average stays near 1 (this one's) still has a spare core."""
    from bonegraph import executors

    monkeypatch.setattr(executors, "idle_cores", lambda _: idle)
    monkeypatch.setattr(executors.os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(executors.os, "cpu_count", lambda: 2)
    assert executors.spare_core() is spare


def test_idle_cores_counts_at_most_every_core():
    from bonegraph.executors import idle_cores

    idle = idle_cores(0.05)
    if not sys.platform.startswith("linux"):
        assert idle is None or idle >= 0.0
        return
    assert 0.0 <= idle <= (os.cpu_count() or 1) + 1e-9
