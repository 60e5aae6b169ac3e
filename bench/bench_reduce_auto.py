"""bench_reduce_auto.py — reduction without landmarks (``reduce.match_fracture_surfaces``) on real bones.

Cases, built in the run: the LHDL femur and the tibia (its shell 0, without the fibula) at their
own resolution (~1.4 mm edges, ~35k / ~24k faces per part; no decimation), each cut in two by
the rough oblique surface of ``bench_detect.cut_bone`` (seeded per case; the cut's normal tilted
25–45° from the long axis). The larger part is the reference and stays; the other is displaced
by a seeded random pose (rotation about its centroid, uniform angle up to 45° about a random
axis, and a translation of up to 30 mm), then reduced by the node's algorithm with its defaults.

Per case: TRE (mm, RMS over all the moving part's vertices, against the true placement),
rotation error (°), the match score and flag, the overlap volume of the two reduced parts
(manifold3d A ∩ B, mm³, what the removal would have to take away), seconds (fracture
surfaces of both parts + the match), and the fracture-surface precision / recall (area) of
both parts against the cut faces (faces off the intact bone's surface). Writes
bench/results/reduce_auto.json.

Run: ``.venv/bin/python bench/bench_reduce_auto.py [--cases 10]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
BONES = ROOT.parent / "shared" / "data" / "staple_lhdl_ct_bones"
sys.path.insert(0, str(ROOT / "bench"))

from bench_detect import cut_bone  # noqa: E402

from bonegraph.geometry.mesh.solid import manifold_solid  # noqa: E402
from bonegraph.geometry.mesh.topology import face_areas, signed_volume  # noqa: E402
from bonegraph.geometry.reduce.assembly import FractureOptions, reduce_by_fracture_surfaces  # noqa: E402
from bonegraph.geometry.reduce.fracture_surface import fracture_faces  # noqa: E402
from bonegraph.geometry.reduce.rigid_transform import (  # noqa: E402
    apply_transform,
    from_rotation_translation,
    rotation_angle_deg,
)
from bonegraph.geometry.reduce.surface_match import MatchOptions  # noqa: E402
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery  # noqa: E402
from bonegraph.io.meshes import read_stl  # noqa: E402


def random_pose(rng: np.random.Generator, centre: np.ndarray) -> np.ndarray:
    """(4, 4): a rotation of up to 45° about ``centre`` (3,) mm, then a shift of up to 30 mm."""
    axis = rng.normal(size=3)
    rotation = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0.0, 45.0))).as_matrix()
    shift = rng.normal(size=3)
    shift *= rng.uniform(0.0, 30.0) / np.linalg.norm(shift)
    return from_rotation_translation(rotation, centre + shift - rotation @ centre)


def precision_recall(vertices, faces, found, intact: SurfaceQuery) -> tuple[float, float]:
    """Area precision and recall of the ``found`` (m,) faces against the cut faces."""
    cut = intact.distance(vertices[faces].mean(axis=1)) > 1e-3
    area = face_areas(vertices, faces)
    hit = area[found & cut].sum()
    return float(hit / max(area[found].sum(), 1e-12)), float(hit / max(area[cut].sum(), 1e-12))


def run_case(bone: str, seed: int) -> dict:
    path = BONES / f"{bone}_r.stl"
    shell = 0 if bone == "tibia" else None
    rng = np.random.default_rng(1000 + seed)
    angle = float(rng.uniform(25.0, 45.0))
    va, fa, vb, fb, _, _ = cut_bone(path, None, seed, angle, shell)
    parts = {"a": (va, fa), "b": (vb, fb)}
    reference, moving = sorted(parts, key=lambda n: -abs(signed_volume(*parts[n])))
    true_v, faces = parts[moving]
    displacement = random_pose(rng, true_v.mean(axis=0))
    displaced = apply_transform(displacement, true_v)
    meshes = {reference: parts[reference], moving: (displaced, faces)}
    start = time.perf_counter()
    (step,) = reduce_by_fracture_surfaces(meshes, reference, FractureOptions(), MatchOptions())
    seconds = time.perf_counter() - start
    error = apply_transform(step.matrix, displaced) - true_v
    reduced = apply_transform(step.matrix, displaced)
    overlap = (manifold_solid(*parts[reference]) ^ manifold_solid(reduced, faces)).volume()
    vertices, full_faces = read_stl(path)
    if shell is not None:
        from bonegraph.geometry.mesh.cleaning import submesh
        from bonegraph.geometry.mesh.topology import connected_components

        vertices, full_faces, _ = submesh(vertices, full_faces, connected_components(full_faces)[1] == shell)
    intact = SurfaceQuery(vertices, full_faces)
    quality = [precision_recall(v, f, fracture_faces(v, f), intact) for v, f in (parts[reference], (true_v, faces))]
    return {
        "bone": bone, "seed": seed, "cut_angle_deg": round(angle, 1),
        "faces": [len(parts[reference][1]), len(faces)],
        "displacement_mm": round(float(np.linalg.norm(np.mean(displaced - true_v, axis=0))), 1),
        "displacement_deg": round(rotation_angle_deg(displacement), 1),
        "tre_mm": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "rotation_deg": rotation_angle_deg(step.matrix @ displacement),
        "score": step.match.score, "ambiguous": step.match.ambiguous, "reason": step.match.reason,
        "overlap_mm3": float(overlap), "seconds": seconds,
        "fracture_precision": min(q[0] for q in quality), "fracture_recall": min(q[1] for q in quality),
    }


def summary(rows: list[dict]) -> dict:
    tre = [r["tre_mm"] for r in rows]
    return {
        "cases": len(rows),
        "median_tre_mm": statistics.median(tre),
        "median_rotation_deg": statistics.median(r["rotation_deg"] for r in rows),
        "within_3mm": sum(t <= 3.0 for t in tre) / len(tre),
        "flagged": sum(r["ambiguous"] for r in rows),
        "flagged_within_3mm": sum(r["ambiguous"] and r["tre_mm"] <= 3.0 for r in rows),
        "median_overlap_mm3": statistics.median(r["overlap_mm3"] for r in rows),
        "median_seconds": statistics.median(r["seconds"] for r in rows),
        "max_seconds": max(r["seconds"] for r in rows),
        "min_fracture_precision": min(r["fracture_precision"] for r in rows),
        "min_fracture_recall": min(r["fracture_recall"] for r in rows),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10, help="cases per bone")
    args = parser.parse_args()
    rows = []
    for bone in ("femur", "tibia"):
        for seed in range(args.cases):
            row = run_case(bone, seed)
            rows.append(row)
            print(f"{bone} {seed}: TRE {row['tre_mm']:.3f} mm, rot {row['rotation_deg']:.3f} deg, score "
                  f"{row['score']:.2f}{' FLAGGED' if row['ambiguous'] else ''}, overlap {row['overlap_mm3']:.1f} mm3, "
                  f"{row['seconds']:.1f} s, fracture P/R {row['fracture_precision']:.2f}/{row['fracture_recall']:.2f}",
                  flush=True)
    result = {"load_average": os.getloadavg()[0], "cases": rows,
              "summary": {bone: summary([r for r in rows if r["bone"] == bone]) for bone in ("femur", "tibia")}
              | {"all": summary(rows)}}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "reduce_auto.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
