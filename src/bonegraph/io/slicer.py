"""io/slicer.py — slice a print plate with PrusaSlicer's command line and read its estimates.

``slice_plate(package, bed_mm)`` writes the 3MF to a temporary folder, runs
``prusa-slicer --export-gcode --dont-arrange --bed-shape ... --output plate.gcode plate.3mf``
(PrusaSlicer's default print, filament and printer settings on a bed of ``bed_mm``) and reads the
summary comments PrusaSlicer writes at the end of the G-code:
``; estimated printing time (normal mode) = 1h 2m 3s``, ``; filament used [mm] = 1075.42``,
``; filament used [cm3] = 2.59`` and ``; total filament used [g] = 0.00`` (grams need a filament
density; PrusaSlicer's default has none, then ``filament_g`` is None). The G-code is not kept.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

PROGRAM = "prusa-slicer"
INSTALL_HINT = "prusa-slicer not found on PATH: apt-get install prusa-slicer to get print time and filament"
TIMEOUT_S = 1200
DURATION = re.compile(r"(\d+)\s*([dhms])")
SECONDS = {"d": 86400, "h": 3600, "m": 60, "s": 1}
SUMMARY = {
    "filament_mm": re.compile(r"^; filament used \[mm\] = ([\d.]+)", re.M),
    "filament_cm3": re.compile(r"^; filament used \[cm3\] = ([\d.]+)", re.M),
    "filament_g": re.compile(r"^; total filament used \[g\] = ([\d.]+)", re.M),
}
TIME = re.compile(r"^; estimated printing time \(normal mode\) = (.+)$", re.M)


def slicer_available() -> bool:
    return shutil.which(PROGRAM) is not None


def gcode_estimates(gcode: str) -> dict:
    """``estimated_time_s``, ``filament_mm``, ``filament_cm3``, ``filament_g`` (None where the
    G-code ``gcode`` does not say, grams also when it says 0) from PrusaSlicer's summary comments."""
    out: dict = {key: float(m.group(1)) if (m := pattern.search(gcode)) else None for key, pattern in SUMMARY.items()}
    if not out["filament_g"]:
        out["filament_g"] = None
    found = TIME.search(gcode)
    out["estimated_time_s"] = (
        sum(int(n) * SECONDS[unit] for n, unit in DURATION.findall(found.group(1))) if found else None
    )
    return out


def slice_plate(package: bytes, bed_mm: tuple[float, float]) -> dict:
    """The estimates of ``gcode_estimates`` for 3MF ``package`` sliced on a ``bed_mm`` (x, y) bed,
    or ``{"error": one line}`` when the slicer fails or writes no G-code."""
    bed = f"0x0,{bed_mm[0]:g}x0,{bed_mm[0]:g}x{bed_mm[1]:g},0x{bed_mm[1]:g}"
    with tempfile.TemporaryDirectory(prefix="bonegraph-slice-") as folder:
        plate, gcode = Path(folder) / "plate.3mf", Path(folder) / "plate.gcode"
        plate.write_bytes(package)
        command = [PROGRAM, "--export-gcode", "--dont-arrange", "--bed-shape", bed, "--output", str(gcode), str(plate)]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as error:
            return {"error": f"{PROGRAM} did not finish: {error}"[:300]}
        if done.returncode != 0 or not gcode.is_file():
            lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip() and "[trace]" not in ln]
            return {"error": f"{PROGRAM} exit {done.returncode}: {lines[-1] if lines else 'no G-code written'}"[:300]}
        return gcode_estimates(gcode.read_text(errors="replace"))
