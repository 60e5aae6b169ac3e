"""bench_assembly.py — the assembly plan and its exact slide proof on a realistic femur pair.

Input: the LHDL femur refined to ``--faces`` per fragment and cut by ``bench_detect``'s oblique
rough surface into two closed parts, the upper one lifted 0.2 mm along the cut normal (the print
clearance the removal leaves; the surfaces still face each other 0.2 mm apart everywhere).

Timed in one process:
- ours, first call (numba kernels loaded or compiled, as a fresh run pays) and the median of
  ``--repeat`` warm calls: ``plan_assembly`` (contact, candidate directions, rays, the exact
  conservative-advancement proof with the face-pair kernel);
- the peer on the same arrays: manifold3d sliding the upper part along the plan's direction in
  0.1 mm steps with one exact Boolean intersection per step until clear (as
  ../shared/tools/assembly_check.py checks a print; it samples the path, it does not prove it).
Writes bench/results/assembly.json.

Run: ``.venv/bin/python bench/bench_assembly.py [--faces 250000] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect import FEMUR, RESULTS, cut_bone  # noqa: E402

LIFT_MM = 0.2


def femur_pair(faces: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{"proximal", "distal"}: the cut femur, the distal part lifted ``LIFT_MM`` off the cut (cached)."""
    cache = RESULTS / "detect_inputs" / f"femur_assembly_{faces}.npz"
    if not cache.is_file():
        va, fa, vb, fb, _, normal = cut_bone(FEMUR, faces)
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, va=va, fa=fa, vb=vb + LIFT_MM * normal, fb=fb)
    with np.load(cache) as z:
        return {"proximal": (z["va"], z["fa"]), "distal": (z["vb"], z["fb"])}


def manifold_slide(moving, fixed, direction: np.ndarray, step_mm: float = 0.1) -> tuple[int, float]:
    """(steps, largest intersection mm³) of ``moving`` slid along ``direction`` out of ``fixed``."""
    import manifold3d

    def solid(mesh):
        return manifold3d.Manifold(manifold3d.Mesh(vert_properties=mesh[0].astype(np.float32),
                                                   tri_verts=mesh[1].astype(np.uint32)))

    body, other = solid(moving), solid(fixed)
    clear = float((fixed[0] @ direction).max() - (moving[0] @ direction).min())
    worst, steps = 0.0, 0
    for t in np.arange(step_mm, clear + step_mm, step_mm):
        worst = max(worst, (body.translate(tuple(float(x) for x in t * direction)) ^ other).volume())
        steps += 1
    return steps, worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=250_000, help="faces per fragment")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from bonegraph.geometry.connect.assembly_plan import PlanSettings, plan_assembly

    fragments = femur_pair(args.faces)
    start = time.perf_counter()
    plan = plan_assembly(fragments, PlanSettings())
    first_s = time.perf_counter() - start
    times = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        plan = plan_assembly(fragments, PlanSettings())
        times.append(time.perf_counter() - start)
    step = plan.steps[1]
    direction = np.asarray(step.direction_out)
    start = time.perf_counter()
    peer_steps, peer_worst = manifold_slide(fragments[step.fragment], fragments[plan.steps[0].fragment], direction)
    peer_s = time.perf_counter() - start
    row = {
        "faces": {name: len(f) for name, (_, f) in fragments.items()},
        "moving": step.fragment,
        "status": step.status,
        "direction_out": [float(x) for x in direction],
        "travel_mm": step.travel_mm,
        "min_clearance_mm": step.min_clearance_mm,
        "first_call_s": first_s,
        "plan_s": statistics.median(times),
        "manifold_slide_s": peer_s,
        "manifold_slide_steps": peer_steps,
        "manifold_largest_intersection_mm3": peer_worst,
        "manifold_over_ours": peer_s / statistics.median(times),
    }
    print(f"{row['faces']} {step.fragment} {step.status} travel {step.travel_mm:.1f} mm least clearance "
          f"{step.min_clearance_mm:.3f} mm  plan first {first_s:.2f} s, warm {row['plan_s']:.2f} s  "
          f"manifold3d 0.1 mm slide {peer_s:.2f} s ({peer_steps} steps, largest intersection "
          f"{peer_worst:.4f} mm³)  manifold/ours {row['manifold_over_ours']:.2f}x", flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {"python": sys.version.split()[0], "date": time.strftime("%Y-%m-%d"), "rows": [row]}
    (RESULTS / "assembly.json").write_text(json.dumps(out, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
