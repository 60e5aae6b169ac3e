"""bench_reduce_auto.py — reduction without landmarks (``reduce.match_fracture_surfaces``) on real bones.

Cases, built in the run: the LHDL femur and the tibia (its shell 0, without the fibula) at their
own resolution (~1.4 mm edges; no decimation):
- 2 fragments: cut by the rough oblique surface of ``bench_detect.cut_bone`` (~36k / ~25k faces
  a part), the cut's normal tilted 25–45° from the long axis, seeded per case;
- 3 and 4 fragments: cut by 2 or 3 such surfaces ``bench_detect.cut_bone_pieces``, 80 mm apart
  (3) or 70 mm apart (4) along the long axis around the middle, each tilted 25–45°.
The largest piece is the reference and stays; every other is displaced by a seeded random pose
(rotation about its centroid, uniform angle up to 45° about a random axis, and a translation of
up to 30 mm), then all are reduced together by the node's algorithm with its defaults (the input pose a
candidate too, as ``try_input_pose`` makes it).

Per case: TRE (mm, RMS over all the vertices of a moved piece against its true placement; the
worst piece), rotation error (°, the worst piece), the lowest match score and any flag, the
overlap volume left between the reduced pieces (manifold3d A ∩ B summed over all pairs, mm³:
what the removal would take away), seconds per moved piece (fracture surfaces + matches), and
the fracture-surface precision / recall (area, the worst piece) against the cut faces (faces
off the intact bone's surface). Writes bench/results/reduce_auto.json.

Run: ``.venv/bin/python bench/bench_reduce_auto.py [--cases 8] [--multi-cases 3]``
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

from bench_detect import cut_bone, cut_bone_pieces  # noqa: E402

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


def random_pose(rng: np.random.Generator, centre: np.ndarray, max_deg: float = 45.0, max_mm: float = 30.0
                ) -> np.ndarray:
    """(4, 4): a rotation of up to ``max_deg`` about ``centre`` (3,) mm, then a shift of up to ``max_mm``."""
    axis = rng.normal(size=3)
    rotation = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0.0, max_deg))).as_matrix()
    shift = rng.normal(size=3)
    shift *= rng.uniform(0.0, max_mm) / np.linalg.norm(shift)
    return from_rotation_translation(rotation, centre + shift - rotation @ centre)


def precision_recall(vertices, faces, found, intact: SurfaceQuery) -> tuple[float, float]:
    """Area precision and recall of the ``found`` (m,) faces against the cut faces."""
    cut = intact.distance(vertices[faces].mean(axis=1)) > 1e-3
    area = face_areas(vertices, faces)
    hit = area[found & cut].sum()
    return float(hit / max(area[found].sum(), 1e-12)), float(hit / max(area[cut].sum(), 1e-12))


def intact_surface(path: Path, shell: int | None) -> SurfaceQuery:
    """Query on the uncut bone (its ``shell``-th closed shell alone unless None)."""
    vertices, faces = read_stl(path)
    if shell is not None:
        from bonegraph.geometry.mesh.cleaning import submesh
        from bonegraph.geometry.mesh.topology import connected_components

        vertices, faces, _ = submesh(vertices, faces, connected_components(faces)[1] == shell)
    return SurfaceQuery(vertices, faces)


OFFSETS_MM = {3: (-40.0, 40.0), 4: (-70.0, 0.0, 70.0)}  # cut levels along the long axis, by piece count


def run_case(bone: str, pieces: int, seed: int) -> dict:
    path = BONES / f"{bone}_r.stl"
    shell = 0 if bone == "tibia" else None
    rng = np.random.default_rng(1000 * pieces + seed)
    if pieces == 2:
        angles = [float(rng.uniform(25.0, 45.0))]
        va, fa, vb, fb, _, _ = cut_bone(path, None, seed, angles[0], shell)
        parts = {"a": (va, fa), "b": (vb, fb)}
    else:
        angles = [float(a) for a in rng.uniform(25.0, 45.0, pieces - 1)]
        parts = dict(zip("abcd", cut_bone_pieces(path, OFFSETS_MM[pieces], angles, seed, shell), strict=False))
    reference = max(parts, key=lambda n: abs(signed_volume(*parts[n])))
    displacements = {n: random_pose(rng, v.mean(axis=0)) for n, (v, _) in parts.items() if n != reference}
    meshes = {n: (apply_transform(displacements[n], v), f) if n in displacements else (v, f)
              for n, (v, f) in parts.items()}
    start = time.perf_counter()
    steps = reduce_by_fracture_surfaces(meshes, reference, FractureOptions(), MatchOptions(input_pose=True))
    seconds = time.perf_counter() - start
    tre, rotation, reduced = {}, {}, {reference: parts[reference]}
    for step in steps:
        placed = apply_transform(step.matrix, meshes[step.name][0])
        tre[step.name] = float(np.sqrt(np.mean(np.sum((placed - parts[step.name][0]) ** 2, axis=1))))
        rotation[step.name] = rotation_angle_deg(step.matrix @ displacements[step.name])
        reduced[step.name] = (placed, parts[step.name][1])
    solids = {n: manifold_solid(*mesh) for n, mesh in reduced.items()}
    names = sorted(solids)
    overlap = sum((solids[a] ^ solids[b]).volume() for i, a in enumerate(names) for b in names[i + 1:])
    intact = intact_surface(path, shell)
    quality = [precision_recall(v, f, fracture_faces(v, f), intact) for v, f in parts.values()]
    return {
        "bone": bone, "pieces": pieces, "seed": seed, "cut_angles_deg": [round(a, 1) for a in angles],
        "faces": [len(f) for _, f in parts.values()], "order": [reference] + [step.name for step in steps],
        "tre_mm": max(tre.values()), "rotation_deg": max(rotation.values()),
        "tre_per_fragment_mm": tre, "score": min(step.match.score for step in steps),
        "final_score": min(step.final_score for step in steps), "onto": [step.onto for step in steps],
        "ambiguous": any(step.match.ambiguous for step in steps),
        "reasons": [step.match.reason for step in steps if step.match.reason],
        "overlap_mm3": float(overlap), "seconds": seconds, "seconds_per_fragment": seconds / len(steps),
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
        "median_seconds_per_fragment": statistics.median(r["seconds_per_fragment"] for r in rows),
        "max_seconds_per_fragment": max(r["seconds_per_fragment"] for r in rows),
        "min_fracture_precision": min(r["fracture_precision"] for r in rows),
        "min_fracture_recall": min(r["fracture_recall"] for r in rows),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=8, help="2-fragment cases per bone")
    parser.add_argument("--multi-cases", type=int, default=3, help="3- and 4-fragment cases per bone and count")
    parser.add_argument("--pieces", type=int, nargs="+", default=[3, 4], help="multi-fragment piece counts to run")
    args = parser.parse_args()
    plan = [(bone, 2, seed) for bone in ("femur", "tibia") for seed in range(args.cases)]
    plan += [(bone, pieces, seed) for pieces in args.pieces for bone in ("femur", "tibia")
             for seed in range(args.multi_cases)]
    rows = []
    for bone, pieces, seed in plan:
        row = run_case(bone, pieces, seed)
        rows.append(row)
        print(f"{bone} x{pieces} {seed}: TRE {row['tre_mm']:.3f} mm, rot {row['rotation_deg']:.3f} deg (worst), "
              f"score {row['score']:.2f} final {row['final_score']:.2f}, onto {row['onto']}"
              f"{' FLAGGED ' + '; '.join(row['reasons']) if row['ambiguous'] else ''}, "
              f"overlap {row['overlap_mm3']:.1f} mm3, {row['seconds_per_fragment']:.1f} s/fragment, "
              f"fracture P/R {row['fracture_precision']:.2f}/{row['fracture_recall']:.2f}", flush=True)
    groups = {f"{bone}_x{pieces}": [r for r in rows if r["bone"] == bone and r["pieces"] == pieces]
              for pieces in (2, 3, 4) for bone in ("femur", "tibia")}
    groups |= {f"all_x{pieces}": [r for r in rows if r["pieces"] == pieces] for pieces in (2, 3, 4)}
    result = {"load_average": os.getloadavg()[0], "cases": rows,
              "summary": {name: summary(group) for name, group in groups.items() if group}}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "reduce_auto.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
