"""executables.py — the version of a program a node runs from PATH, for its cache key.

A node declaring ``libraries=("bin:prusa-slicer",)`` has that program's version in its cache key
(``"missing"`` when it is not on PATH), so installing or upgrading the program recomputes what it
made. The version is the first ``N.N...`` word following the program's name or a dash in the first
lines ``PROGRAM --version`` (else ``--help``) prints, e.g. ``PrusaSlicer-2.5.0+UNKNOWN`` -> ``2.5.0+UNKNOWN``;
asked once per program file (path and modification time).
"""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
from pathlib import Path

VERSION = re.compile(r"(?:^|[\s-])v?(\d+\.\d+[\w.+~-]*)")
TIMEOUT_S = 20


def program_version(name: str) -> str | None:
    """Version of program ``name`` on PATH, None when it is not there (or says no version)."""
    path = shutil.which(name)
    if path is None:
        return None
    return _asked(path, Path(path).stat().st_mtime_ns)


@functools.cache
def _asked(path: str, modified_ns: int) -> str | None:
    for flag in ("--version", "--help"):
        try:
            done = subprocess.run([path, flag], capture_output=True, text=True, timeout=TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            return None
        for line in done.stdout.splitlines()[:5]:
            if "[trace]" not in line and (found := VERSION.search(line)):
                return found.group(1)
    return None
