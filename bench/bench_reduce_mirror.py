"""bench_reduce_mirror.py — reduction onto the mirrored contralateral bone (``reduce.mirror_template``) on real bones.

Cases with ground truth, built in the run (LHDL, own resolution, ``bench_detect`` cuts):
- ``femur`` / ``tibia`` (shell 0): the template is the bone itself mirrored across a known
  oblique plane (normal 16° off x, 60 mm off the centroid); the bone cut into 2 or 3 rough pieces;
- ``pelvis``: one hip bone of ``pelvis_no_sacrum`` cut in 2, the template the *other* hip bone of
  the same specimen (a real contralateral side: the plane is not known, the sides differ).
Every piece but the largest is displaced by a seeded pose (up to 30 mm / 45°, ``bench_reduce_auto``),
then reduced with the node's defaults (the input pose tried too).
Per case: TRE (mm, RMS over the piece's vertices; the worst piece), rotation error (°), the TRE
of the template poses before the fracture-surface refinement, the plane's angle (°) and offset
error (mm) against the known one, flags, seconds per fragment (all of them: each is fitted).

FracSegNet pelves (no ground truth): the fragment labels of one hip bone meshed as
``graphs/labels_to_print.json`` does (crop, marching cubes at the HU half-maximum, clean,
Taubin), their fracture faces found facing a neighbour as scanned (6 mm, as
``labels_to_print_mirror`` finds them), the other hip bone's labels meshed alike and mirrored as the template (002: the
intact right ilium for the left's 3 fragments; 004: both sides fractured, so the other side's
fragments, as they lie, make the template). Per fragment: its fit on the template, its pose
change (RMS mm over its vertices, °), and the gap between matched fracture faces: the faces of
each fragment within 1 mm of a neighbour as segmented (where the two touch in the scan), their
distance to that neighbour after the reduction (mean / p95, both sides pooled; before: the same
faces in the scan's pose). Writes bench/results/reduce_mirror.json.

Run: ``.venv/bin/python bench/bench_reduce_mirror.py [--seeds 3] [--skip-fracsegnet]``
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

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
DATA = ROOT.parent / "shared" / "data"
BONES = DATA / "staple_lhdl_ct_bones"
sys.path.insert(0, str(ROOT / "bench"))

from bench_detect import cut_bone, cut_bone_pieces  # noqa: E402
from bench_fracture_hu import FACING_GAP_MM, labelled_fragments  # noqa: E402
from bench_reduce_auto import random_pose  # noqa: E402

from bonegraph.geometry.mesh.cleaning import submesh  # noqa: E402
from bonegraph.geometry.mesh.topology import connected_components, side_by_side, signed_volume  # noqa: E402
from bonegraph.geometry.reduce.assembly import FractureOptions  # noqa: E402
from bonegraph.geometry.reduce.facing_surfaces import facing_faces  # noqa: E402
from bonegraph.geometry.reduce.icp import pose_change  # noqa: E402
from bonegraph.geometry.reduce.mirror_reduction import MirrorOptions, reduce_by_mirrored_template  # noqa: E402
from bonegraph.geometry.reduce.rigid_transform import apply_transform, rotation_angle_deg  # noqa: E402
from bonegraph.geometry.reduce.surface_match import MatchOptions  # noqa: E402
from bonegraph.geometry.reduce.symmetry_plane import plane_angle_deg, reflection  # noqa: E402
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery  # noqa: E402
from bonegraph.io.meshes import read_stl  # noqa: E402

NORMAL = np.array([0.95, 0.2, 0.24]) / np.linalg.norm([0.95, 0.2, 0.24])
TOUCH_MM = 1.0  # a fragment's face this close to a neighbour in the scan is on their shared fracture
NODE_OPTIONS = MirrorOptions(fracture=MatchOptions(input_pose=True))  # the node's defaults (try_input_pose)


def shell(path: Path, index: int) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = read_stl(path)
    vertices, faces, _ = submesh(vertices, faces, connected_components(faces, len(vertices))[1] == index)
    return vertices, faces


def lhdl_case(bone: str, pieces: int, seed: int) -> dict:
    path = BONES / ("pelvis_no_sacrum.stl" if bone == "pelvis" else f"{bone}_r.stl")
    rng = np.random.default_rng(2000 * pieces + seed)
    index = seed % 2 if bone == "pelvis" else (0 if bone == "tibia" else None)
    if bone == "pelvis":  # the other hip bone of the specimen: a real contralateral side
        template, plane = shell(path, 1 - index), None
    else:
        vertices, faces = shell(path, 0) if index is not None else read_stl(path)
        offset = float(NORMAL @ vertices.mean(axis=0)) - 60.0
        template, plane = (apply_transform(reflection(NORMAL, offset), vertices), faces[:, ::-1]), offset
    angles = [float(a) for a in rng.uniform(25.0, 45.0, pieces - 1)]
    if pieces == 2:
        va, fa, vb, fb, _, _ = cut_bone(path, None, seed, angles[0], index)
        parts = {"a": (va, fa), "b": (vb, fb)}
    else:
        parts = dict(zip("abc", cut_bone_pieces(path, (-40.0, 40.0), angles, seed, index), strict=True))
    reference = max(parts, key=lambda n: abs(signed_volume(*parts[n])))
    poses = {n: random_pose(rng, v.mean(axis=0)) for n, (v, _) in parts.items() if n != reference}
    meshes = {n: (apply_transform(poses[n], v), f) if n in poses else (v, f) for n, (v, f) in parts.items()}
    start = time.perf_counter()
    result = reduce_by_mirrored_template(meshes, template, reference, FractureOptions(), NODE_OPTIONS)
    seconds = time.perf_counter() - start

    def tre(matrix, name):
        error = apply_transform(matrix, meshes[name][0]) - parts[name][0]
        return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))

    row = {"bone": bone, "pieces": pieces, "seed": seed, "template": "other hip bone" if plane is None else "mirror",
           "tre_mm": max(tre(s.matrix, s.name) for s in result.steps),
           "template_tre_mm": max(tre(result.template_poses[s.name], s.name) for s in result.steps),
           "rotation_deg": max(rotation_angle_deg(s.matrix @ poses[s.name]) for s in result.steps),
           "methods": [s.match.method for s in result.steps],
           "template_scores": {n: fit.score for n, fit in result.fits.items()},
           "final_score": min(s.final_score for s in result.steps),
           "ambiguous": any(s.match.ambiguous for s in result.steps),
           "reasons": [s.match.reason for s in result.steps if s.match.reason],
           "asymmetry_deg": result.plane.asymmetry_deg, "seconds": seconds,
           "seconds_per_fragment": seconds / len(parts), "load_average": os.getloadavg()[0]}
    if plane is not None:
        row["plane_angle_deg"] = plane_angle_deg(result.plane.normal, NORMAL)
        row["plane_offset_error_mm"] = abs(result.plane.offset_mm * np.sign(result.plane.normal @ NORMAL) - plane)
    return row


def label_meshes(case: str, bone: str, cache: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The fragment labels of ``case`` ``bone`` (LI / RI) meshed as graphs/labels_to_print.json does
    (``bench_fracture_hu.labelled_fragments``)."""
    fragments, _, _ = labelled_fragments(f"{case}_{bone}", cache)
    return {name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()}


def interface_gaps(meshes: dict, poses: dict) -> dict[str, dict]:
    """Per touching pair: the gap (mean / p95 mm) of the faces on their shared fracture in the scan,
    in the scan's pose and at ``poses``."""
    out = {}
    names = sorted(meshes)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            gaps = {"before": [], "after": []}
            for one, other in ((a, b), (b, a)):
                centroids = meshes[one][0][meshes[one][1]].mean(axis=1)
                touching = SurfaceQuery(*meshes[other]).distance(centroids) <= TOUCH_MM
                if not touching.any():
                    continue
                gaps["before"].append(SurfaceQuery(*meshes[other]).distance(centroids[touching]))
                moved_other = (apply_transform(poses[other], meshes[other][0]), meshes[other][1])
                gaps["after"].append(SurfaceQuery(*moved_other).distance(apply_transform(poses[one],
                                                                                         centroids[touching])))
            if gaps["before"]:
                out[f"{a}|{b}"] = {f"{when}_{stat}_mm": float(fn(np.concatenate(values)))
                                   for when, values in gaps.items()
                                   for stat, fn in (("mean", np.mean), ("p95", lambda x: np.percentile(x, 95)))}
                out[f"{a}|{b}"]["faces"] = int(sum(len(g) for g in gaps["before"]))
    return out


def fracsegnet_case(case: str, side: str, template_side: str, cache: Path) -> dict:
    fragments = label_meshes(case, side, cache)
    template = side_by_side(list(label_meshes(case, template_side, cache).values()))
    reference = max(fragments, key=lambda n: abs(signed_volume(*fragments[n])))
    start = time.perf_counter()
    masks = facing_faces(fragments, gap_mm=FACING_GAP_MM)  # as labels_to_print_mirror finds them
    result = reduce_by_mirrored_template(fragments, template, reference, FractureOptions(), NODE_OPTIONS, masks)
    seconds = time.perf_counter() - start
    poses = {reference: np.eye(4)} | {s.name: s.matrix for s in result.steps}
    rows = {reference: {"template_score": result.fits[reference].score, "role": "reference"}}
    for step in result.steps:
        moved_rms, _, moved_deg = pose_change(np.eye(4), step.matrix, fragments[step.name][0])
        rows[step.name] = {"template_score": result.fits[step.name].score, "onto": step.onto,
                           "method": step.match.method, "final_score": step.final_score,
                           "moved_rms_mm": moved_rms, "moved_deg": moved_deg, "ambiguous": step.match.ambiguous,
                           "reason": step.match.reason, "fracture_faces": step.fracture_faces}
    return {"case": f"fsn_{case}_{side}", "template": f"{case} {template_side} mirrored", "fragments": rows,
            "faces": {n: len(f) for n, (_, f) in fragments.items()},
            "plane": {"normal": result.plane.normal.tolist(), "offset_mm": result.plane.offset_mm,
                      "asymmetry_deg": result.plane.asymmetry_deg},
            "gaps": interface_gaps(fragments, poses), "seconds": seconds,
            "seconds_per_fragment": seconds / len(fragments), "load_average": os.getloadavg()[0]}


def summary(rows: list[dict]) -> dict:
    return {"cases": len(rows), "median_tre_mm": statistics.median(r["tre_mm"] for r in rows),
            "max_tre_mm": max(r["tre_mm"] for r in rows),
            "median_rotation_deg": statistics.median(r["rotation_deg"] for r in rows),
            "median_template_tre_mm": statistics.median(r["template_tre_mm"] for r in rows),
            "within_3mm": sum(r["tre_mm"] <= 3.0 for r in rows) / len(rows),
            "flagged": sum(r["ambiguous"] for r in rows),
            "max_seconds_per_fragment": max(r["seconds_per_fragment"] for r in rows)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="cases per bone and piece count")
    parser.add_argument("--skip-fracsegnet", action="store_true")
    args = parser.parse_args()
    plan = [("femur", 2), ("femur", 3), ("tibia", 2), ("pelvis", 2)]
    rows = []
    for bone, pieces in plan:
        for seed in range(args.seeds):
            row = lhdl_case(bone, pieces, seed)
            rows.append(row)
            plane = (f", plane {row['plane_angle_deg']:.3f} deg / {row['plane_offset_error_mm']:.3f} mm"
                     if "plane_angle_deg" in row else f", asymmetry {row['asymmetry_deg']:.2f} deg")
            print(f"{bone} x{pieces} {seed}: TRE {row['tre_mm']:.3f} mm (template {row['template_tre_mm']:.3f}), "
                  f"rot {row['rotation_deg']:.3f} deg{plane}, {row['methods']}"
                  f"{' FLAGGED ' + '; '.join(row['reasons']) if row['ambiguous'] else ''}, "
                  f"{row['seconds_per_fragment']:.1f} s/fragment, load {row['load_average']:.1f}", flush=True)
    groups = {f"{bone}_x{pieces}": [r for r in rows if r["bone"] == bone and r["pieces"] == pieces]
              for bone, pieces in plan}
    result = {"cases": rows, "summary": {name: summary(group) for name, group in groups.items() if group}}
    if not args.skip_fracsegnet:
        cache = RESULTS / "reduce_mirror_cache"
        result["fracsegnet"] = []
        for case, side, other in (("002", "LI", "RI"), ("004", "LI", "RI"), ("004", "RI", "LI")):
            row = fracsegnet_case(case, side, other, cache)
            result["fracsegnet"].append(row)
            print(json.dumps(row, indent=1), flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "reduce_mirror.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
