"""worker_process.py — how local pool workers start and end: with their parent, without its script.

- ``exit_with_parent`` (the pool's initializer) ties a worker's life to the process that started
  the pool: on Linux the kernel sends it SIGKILL when that process dies (``PR_SET_PDEATHSIG``;
  it works even while the worker is inside a native library that holds the GIL for minutes),
  and on every platform a watchdog thread exits the worker once its parent pid changes (it was
  reparented: the parent is gone). ``PR_SET_PDEATHSIG`` fires when the *thread* that spawned
  the worker ends; the pool's workers are spawned by the thread that runs the graph, which
  outlives the pool (``Scheduler.run`` shuts the pool down before it returns).
- ``WorkerContext`` spawns workers without re-running the parent's ``__main__``: a plain script
  that calls ``bonegraph.run`` without an ``if __name__ == "__main__":`` guard works, because
  the workers only ever run ``executors.execute_task``, which imports what it needs.
- ``kill_workers`` stops a pool's workers at once (the run was interrupted).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing.context
import os
import signal
import sys
import threading
import time
import types

PR_SET_PDEATHSIG = 1        # linux/prctl.h
PARENT_POLL_S = 0.2         # watchdog period (s)
_SPAWNING = threading.Lock()   # one swap of sys.modules["__main__"] at a time


def exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: die when the process ``parent_pid`` that started the pool dies."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:   # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="parent-watchdog", daemon=True).start()


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


@contextlib.contextmanager
def _main_script_hidden():
    """While a worker is spawned, ``multiprocessing.spawn`` sees a ``__main__`` without a file or
    module name, so the worker does not import (and run) the parent's script as ``__mp_main__``."""
    with _SPAWNING:
        main = sys.modules.get("__main__")
        sys.modules["__main__"] = types.ModuleType("__main__")
        try:
            yield
        finally:
            if main is None:
                del sys.modules["__main__"]
            else:
                sys.modules["__main__"] = main


class WorkerProcess(multiprocessing.context.SpawnProcess):
    """A spawned process that starts without the parent's main script (see module doc)."""

    @staticmethod
    def _Popen(process_obj):
        with _main_script_hidden():
            return multiprocessing.context.SpawnProcess._Popen(process_obj)


class WorkerContext(multiprocessing.context.SpawnContext):
    """The spawn start method with ``WorkerProcess`` as its process class."""

    Process = WorkerProcess


def kill_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGKILL every worker process of ``pool`` (its tasks are abandoned)."""
    for process in list((pool._processes or {}).values()):
        with contextlib.suppress(OSError, ValueError):
            process.kill()
