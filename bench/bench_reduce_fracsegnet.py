"""bench_reduce_fracsegnet.py — automatic reduction on real fracture surfaces: FracSegNet fragments moved, put back.

The FracSegNet pelves in ../shared/data come with per-fragment labels, and in these scans the
fragments still touch (200–950 mm² of voxel contact per fragment, ``bench_fracture_hu``), so where
the scan has them is a ground truth for how their real fracture surfaces mate. Each case is meshed
as ``graphs/labels_to_print.json`` meshes it (``bench_fracture_hu.labelled_fragments``), its
fracture faces found as ``labels_to_print_auto`` finds them (``facing_faces`` at 6 mm, as scanned;
a fragment with less than 100 mm² of them is not matched, as the node does). The largest fragment
stays; every other with fracture faces is moved by a seeded random pose at one of two scales:

- *residual*: up to 3 mm / 3°, the displacement a scan of a barely displaced fracture leaves;
- *gross*: up to 30 mm / 45° (``bench_reduce_auto``'s), where only the global match can help.

All are then reduced together by the node's algorithm with its defaults (the input pose, here the
moved one, is a candidate too). Per case: TRE (mm, RMS over the moved fragment's vertices against
where the scan has it; the worst fragment), rotation error (°), the lowest score, whether a pose
was flagged (a flagged pose is not applied by the node: the fragment stays where it was moved, and
its TRE is then the displacement's), seconds per moved fragment. Writes
bench/results/reduce_fracsegnet.json.

Run: ``.venv/bin/python bench/bench_reduce_fracsegnet.py [--seeds 3] [--work out/fracture_hu]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT / "bench"))
from bench_fracture_hu import CASES, FACING_GAP_MM, labelled_fragments  # noqa: E402
from bench_reduce_auto import random_pose  # noqa: E402

from bonegraph.geometry.mesh.topology import face_areas, signed_volume  # noqa: E402
from bonegraph.geometry.reduce.assembly import FractureOptions, reduce_by_fracture_surfaces  # noqa: E402
from bonegraph.geometry.reduce.facing_surfaces import facing_faces  # noqa: E402
from bonegraph.geometry.reduce.rigid_transform import apply_transform, rotation_angle_deg  # noqa: E402
from bonegraph.geometry.reduce.surface_match import MatchOptions  # noqa: E402

SCALES = {"residual": (3.0, 3.0), "gross": (45.0, 30.0)}  # name -> (max degrees, max mm)
MIN_FRACTURE_MM2 = 100.0  # the node's min_fracture_mm2


def run_case(case: str, meshes: dict, masks: dict, scale: str, seed: int) -> dict:
    """One reduction of ``case``'s fragments (``meshes`` as scanned, fracture ``masks``) after moving
    every matchable one but the largest by a ``scale`` pose drawn from ``seed``."""
    rng = np.random.default_rng([seed, list(SCALES).index(scale)])  # the scales draw apart
    reference = max(meshes, key=lambda n: abs(signed_volume(*meshes[n])))
    moved_names = [n for n in sorted(meshes) if n != reference and masks[n].any()]
    max_deg, max_mm = SCALES[scale]
    displacements = {n: random_pose(rng, meshes[n][0].mean(axis=0), max_deg, max_mm) for n in moved_names}
    moved = {n: (apply_transform(displacements[n], v), f) if n in displacements else (v, f)
             for n, (v, f) in meshes.items()}
    start = time.perf_counter()
    steps = reduce_by_fracture_surfaces(moved, reference, FractureOptions(), MatchOptions(input_pose=True), masks)
    seconds = time.perf_counter() - start
    tre, rotation = {}, {}
    for step in steps:
        if step.name not in displacements:
            continue
        pose = np.eye(4) if step.match.ambiguous else step.matrix  # the node applies no flagged pose
        placed = apply_transform(pose, moved[step.name][0])
        tre[step.name] = float(np.sqrt(np.mean(np.sum((placed - meshes[step.name][0]) ** 2, axis=1))))
        rotation[step.name] = rotation_angle_deg(pose @ displacements[step.name])
    scored = [s for s in steps if s.name in displacements]
    return {"case": case, "scale": scale, "seed": seed, "moved": moved_names,
            "tre_mm": max(tre.values()), "rotation_deg": max(rotation.values()), "tre_per_fragment_mm": tre,
            "score": min(s.match.score for s in scored), "methods": [s.match.method for s in scored],
            "ambiguous": any(s.match.ambiguous for s in scored),
            "reasons": [s.match.reason for s in scored if s.match.reason],
            "seconds_per_fragment": seconds / len(moved_names)}


def summary(rows: list[dict]) -> dict:
    tre = [r["tre_mm"] for r in rows]
    return {"cases": len(rows), "median_tre_mm": statistics.median(tre),
            "median_rotation_deg": statistics.median(r["rotation_deg"] for r in rows),
            "within_3mm": sum(t <= 3.0 for t in tre) / len(tre), "flagged": sum(r["ambiguous"] for r in rows),
            "median_seconds_per_fragment": statistics.median(r["seconds_per_fragment"] for r in rows)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=CASES)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "fracture_hu")
    args = parser.parse_args()
    rows = []
    for case in args.cases:
        fragments, _, _ = labelled_fragments(case, args.work / "cache")
        meshes = {name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()}
        masks = facing_faces(meshes, gap_mm=FACING_GAP_MM)
        masks = {n: m if face_areas(*meshes[n])[m].sum() >= MIN_FRACTURE_MM2 else np.zeros_like(m)
                 for n, m in masks.items()}
        for scale in SCALES:
            for seed in range(args.seeds):
                row = run_case(case, meshes, masks, scale, seed)
                print(json.dumps(row), flush=True)
                rows.append(row)
    result = {"rows": rows, "summary": {scale: summary([r for r in rows if r["scale"] == scale])
                                        for scale in SCALES}}
    print(json.dumps(result["summary"], indent=2))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "reduce_fracsegnet.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
