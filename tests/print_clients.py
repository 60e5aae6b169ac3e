"""Test helper: the print files as real print software reads them.

- ``stl_info``: PrusaSlicer's ``--info`` (Debian package prusa-slicer) on STL files, per file its
  ``key = value`` lines; ``stl_repairs`` says what in them is not one clean body;
- ``lib3mf_read``: the 3MF Consortium's lib3mf (PyPI) reading a package in strict mode;
- ``slice_to_gcode``: ``prusa-slicer --export-gcode`` as a user runs it, the G-code's text.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

PRUSA_SLICER = shutil.which("prusa-slicer")
NO_SLICER = "prusa-slicer not installed (apt-get install prusa-slicer; make test does it as root)"
# what --info prints when it had to fix the file on reading (a key is left out when it is 0)
REPAIR_KEYS = ("degenerate_facets", "edges_fixed", "facets_removed", "facets_added", "facets_reversed",
               "backwards_edges", "open_edges")
TIMEOUT_S = 1200


def stl_info(paths: list[Path]) -> dict[str, dict[str, str]]:
    """``prusa-slicer --info`` of the STL ``paths`` in one call: file name -> {key: value} of its block."""
    done = subprocess.run([PRUSA_SLICER, "--info", *map(str, paths)], capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    blocks = re.split(r"^\[([^\]\n]+\.stl)\]$", done.stdout, flags=re.M | re.I)  # ['', name, body, name, ...]
    named = zip(blocks[1::2], blocks[2::2], strict=True)
    return {name: dict(re.findall(r"^(\w+) = +(.+)$", body, re.M)) for name, body in named}


def stl_repairs(info: dict[str, str]) -> list[str]:
    """What one ``stl_info`` block says is wrong: not manifold, not one part, facets it repaired."""
    found = [] if info.get("manifold") == "yes" else [f"manifold = {info.get('manifold')}"]
    if info.get("number_of_parts") != "1":
        found.append(f"number_of_parts = {info.get('number_of_parts')}")
    return found + [f"{key} = {info[key]}" for key in REPAIR_KEYS if float(info.get(key, 0)) > 0]


def lib3mf_read(path: Path) -> tuple[int, list[tuple[str, bool]]]:
    """lib3mf's strict reading of the 3MF at ``path``: (its warning count, per mesh object its name
    and ``IsManifoldAndOriented``). Raises lib3mf's error when it cannot read the package."""
    import lib3mf

    model = lib3mf.get_wrapper().CreateModel()
    reader = model.QueryReader("3mf")
    reader.SetStrictModeActive(True)
    reader.ReadFromFile(str(path))
    objects, found = model.GetMeshObjects(), []
    while objects.MoveNext():
        mesh = objects.GetCurrentMeshObject()
        found.append((mesh.GetName(), mesh.IsManifoldAndOriented()))
    return reader.GetWarningCount(), found


def slice_to_gcode(plate: Path, gcode: Path) -> tuple[subprocess.CompletedProcess, str]:
    """``prusa-slicer --export-gcode --output GCODE PLATE`` (its default settings and arrangement):
    the process and the G-code's text ('' when it wrote none)."""
    done = subprocess.run([PRUSA_SLICER, "--export-gcode", "--output", str(gcode), str(plate)],
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    return done, gcode.read_text(errors="replace") if gcode.is_file() else ""
