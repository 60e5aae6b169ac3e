"""bonegraph from Python, without a notebook: make a phantom case, run ct_to_print in two steps
(fragments first, as a user would before picking landmarks in 3D Slicer), then try a wider
print clearance and compare the gaps. Run from the repository root:

    .venv/bin/python examples/run_python.py [OUT]        # default OUT: out/run_python

Nodes run in worker processes that never import this script, so a script without an
``if __name__ == "__main__"`` guard works too; the guard keeps ``main`` importable.
"""

from __future__ import annotations

import sys
from pathlib import Path

import bonegraph

HERE = Path(__file__).resolve().parent
GRAPH = HERE.parent / "graphs" / "ct_to_print.json"


def mean_gaps(result: bonegraph.RunResult) -> dict[str, float]:
    """Mean signed gap (mm) of every fragment pair after overlap removal."""
    pairs = result.artifact("gap_after.metrics").data["pairs"]
    return {pair: entry["gap_mean_mm"] for pair, entry in pairs.items()}


def main(out: Path) -> None:
    sys.path.insert(0, str(HERE))
    from make_phantom_case import write_case

    case = write_case(out / "case", seed=0, fragments=2, spacing_mm=1.0, length_mm=40.0,
                      landmark_noise_mm=0.5, landmarks_per_cut=6)
    inputs = {name: str(path) for name, path in case.items()}
    # step 1: fragments only (what you would load into Slicer to place landmarks on)
    preview = bonegraph.run(GRAPH, inputs=inputs, out=out / "preview", until="preview")
    print("fragments:", [row["fragment"] for row in preview.artifact("split.report").rows])

    # step 2: the whole pipeline; everything up to the fragments comes from the cache
    result = bonegraph.run(GRAPH, inputs=inputs, out=out / "print")
    hits = [n["id"] for n in result.manifest["nodes"] if n["status"] == "hit"]
    print(f"cached: {len(hits)} nodes ({', '.join(hits)})")
    print("report:", out / "print" / "report.html")

    # the same with a wider clearance: only removal and what follows it is recomputed
    wider = bonegraph.run(GRAPH, inputs=inputs, overrides={"remove.clearance_mm": 0.4},
                          out=out / "clearance_0.4")
    rerun = [n["id"] for n in wider.manifest["nodes"] if n["status"] == "miss"]
    print("recomputed for clearance 0.4 mm:", ", ".join(rerun))
    for pair, gap in mean_gaps(result).items():
        print(f"{pair}: mean gap {gap:.3f} mm at 0.2 mm clearance, {mean_gaps(wider)[pair]:.3f} mm at 0.4 mm")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/run_python"))
