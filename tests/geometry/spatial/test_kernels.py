"""Declared kernels (geometry/spatial/kernels.py): loaded from numba's cache in a fresh process
without numba's compiler set-up, the same results as their Python source, and a kernel the cache
does not hold still compiles in that process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

LOAD = """
import json, sys
import numpy as np
from numba.core import event
compiled = []
class Count(event.Listener):
    def on_start(self, ev):
        function = ev.data["dispatcher"].py_func
        if function.__module__.startswith("bonegraph"):   # not numba's own overloads compiled with it
            compiled.append(function.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())
from bonegraph.geometry.spatial.broadphase import face_boxes, mean_edge_length
rng = np.random.default_rng(3)
vertices = rng.normal(size=(40, 3)) * 5.0           # writable arrays: numba converts them to the
faces = rng.integers(0, 40, size=(30, 3), dtype=np.int32)   # declared read-only ones
ids = np.arange(0, 30, 2, dtype=np.int32)
edge = mean_edge_length(vertices, faces, ids)
scipy_linalg = "scipy.linalg" in sys.modules   # imported by numba's compiler set-up
if sys.argv[1] == "both":
    boxes = face_boxes(vertices, faces, ids)
    assert np.array_equal(boxes, face_boxes.dispatcher.py_func(vertices, faces, ids))
print(json.dumps({
    "compiled": compiled,
    "same": bool(edge == mean_edge_length.dispatcher.py_func(vertices, faces, ids)),
    "hits": sum(mean_edge_length.dispatcher.stats.cache_hits.values()),
    "scipy_linalg_before_a_compile": scipy_linalg,
}))
"""


def run(numba_cache: Path, which: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache)}
    done = subprocess.run(
        [sys.executable, "-c", LOAD, which], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_a_cached_kernel_loads_without_the_compiler_set_up_and_a_missing_one_still_compiles(tmp_path):
    numba_cache = tmp_path / "numba"
    first = run(numba_cache, "one")
    assert first["compiled"] == ["mean_edge_length"] and first["same"] and first["hits"] == 0
    second = run(numba_cache, "both")
    # loaded, not compiled; numba's typing and lowering library (and scipy.linalg) left unloaded
    assert second["hits"] == 1 and second["same"] and not second["scipy_linalg_before_a_compile"]
    assert second["compiled"] == ["face_boxes"]   # not in the cache: compiled in the same process


COMPILE = """
import sys
from bonegraph.geometry.spatial.kernels import compile_ahead
print(compile_ahead("bonegraph.geometry.spatial.broadphase", "face_boxes", wait=False))
"""


def compile_face_boxes(numba_cache: Path, tmp: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache), "TMPDIR": str(tmp)}
    done = subprocess.run(
        [sys.executable, "-c", COMPILE], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.split()[-1]


def test_the_compile_lock_lives_in_the_kernels_numba_cache_folder_and_goes_with_it(tmp_path):
    import fcntl
    import shutil

    numba_cache, tmp = tmp_path / "numba", tmp_path / "tmp"
    tmp.mkdir()
    assert compile_face_boxes(numba_cache, tmp) != "None"   # compiled: seconds
    (index,) = numba_cache.rglob("broadphase.face_boxes-*.nbi")
    lock = index.parent / "broadphase.face_boxes.lock"
    assert lock.is_file() and list(numba_cache.rglob("*.lock")) == [lock]
    assert list(tmp.iterdir()) == []   # nothing left in the temp folder
    with open(lock, "rb") as held:
        fcntl.flock(held, fcntl.LOCK_EX)   # another process holds the kernel: skipped, not waited for
        assert compile_face_boxes(numba_cache, tmp) == "None"
    assert compile_face_boxes(numba_cache, tmp) != "None"   # released: loaded from the cache
    shutil.rmtree(numba_cache)   # clearing the cache clears its locks
    assert not any(tmp_path.rglob("*.lock"))
