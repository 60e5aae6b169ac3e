"""bench_reduce.py — reduction speed: paired-point SVD fit and fracture-zone ICP vs direct Open3D calls.

Inputs, built in the run:
- paired fit: 10k random point pairs related by a known pose plus 0.5 mm noise;
- ICP: the LHDL femur broken along a rough surface into two closed parts
  (``tests/fracture_cases.break_bone``), each refined to <= 0.72 mm edges (manifold3d, ~250k
  faces), one part displaced and coarsely placed back from 5 landmarks with 1 mm noise.

Timed (median of 3, after a warm-up):
- ``fit_rigid`` vs Open3D ``TransformationEstimationPointToPoint.compute_transformation``;
- our ``icp`` (point-to-plane with Tukey kernel, and point-to-point) vs ``registration_icp`` on
  the same fracture-zone samples with the same estimator, init and a fixed iteration count
  (both convergence tolerances 0). Open3D gets the clouds already centred, i.e. exactly the
  problem our wrapper hands it (uncentred patient coordinates make point-to-plane diverge);
  the ratio therefore measures our overhead (array checks, centring, conversion back);
- the fracture-zone extraction (two surface BVHs and closest-point queries; Open3D has no
  counterpart, reported alone).
Writes bench/results/reduce.json.

Run: ``.venv/bin/python bench/bench_reduce.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
FEMUR = ROOT.parent / "shared" / "data" / "staple_lhdl_ct_bones" / "femur_r.stl"
sys.path.insert(0, str(ROOT / "tests"))

from bonegraph.backends import open3d  # noqa: E402
from bonegraph.geometry.reduce.icp import fracture_zones, icp, point_cloud, translation  # noqa: E402
from bonegraph.geometry.reduce.rigid_fit import fit_rigid  # noqa: E402
from bonegraph.geometry.reduce.rigid_transform import (  # noqa: E402
    apply_transform,
    compose,
    from_rotation_translation,
    invert,
)
from bonegraph.io.meshes import read_stl  # noqa: E402
from fracture_cases import break_bone, fracture_tre_mm  # noqa: E402


def timed(function, repeat: int) -> tuple[float, object]:
    """(median seconds over ``repeat`` calls after one warm-up, last result)."""
    return timed_pair(function, None, repeat)[0]


def timed_pair(ours, peer, repeat: int) -> list[tuple[float, object]]:
    """Median seconds and last result of ``ours`` and ``peer`` (if any), calls interleaved.

    Alternating the two calls spreads the load of a shared machine evenly over both.
    """
    functions = [f for f in (ours, peer) if f is not None]
    results = [f() for f in functions]
    times: list[list[float]] = [[] for _ in functions]
    for _ in range(repeat):
        for i, function in enumerate(functions):
            start = time.perf_counter()
            results[i] = function()
            times[i].append(time.perf_counter() - start)
    return [(statistics.median(t), r) for t, r in zip(times, results, strict=True)]


def bench_paired_fit(o3d, repeat: int) -> dict:
    rng = np.random.default_rng(0)
    moving = rng.normal(scale=40.0, size=(10_000, 3)) + [120.0, 260.0, -630.0]
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation *= np.sign(np.linalg.det(rotation))
    pose = from_rotation_translation(rotation, [5.0, -3.0, 8.0])
    fixed = apply_transform(pose, moving) + rng.normal(scale=0.5, size=moving.shape)

    estimator = o3d.pipelines.registration.TransformationEstimationPointToPoint(False)
    pairs = np.repeat(np.arange(len(moving), dtype=np.int32)[:, None], 2, axis=1)

    def direct():
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(moving))
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fixed))
        return estimator.compute_transformation(source, target, o3d.utility.Vector2iVector(pairs))

    calls = 50  # sub-millisecond calls: time batches of them

    def batch(function):
        return lambda: [function() for _ in range(calls)][-1]

    (ours_s, fit), (peer_s, peer) = timed_pair(batch(lambda: fit_rigid(moving, fixed)), batch(direct), repeat)
    return {"step": "paired fit, 10k pairs (per call)", "ours_s": ours_s / calls, "open3d_s": peer_s / calls,
            "max_matrix_difference": float(np.abs(fit.matrix - np.asarray(peer)).max())}


def refined(mesh: tuple[np.ndarray, np.ndarray], edge_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) subdivided (manifold3d) until no edge is longer than ``edge_mm``."""
    import manifold3d

    solid = manifold3d.Manifold(
        manifold3d.Mesh64(vert_properties=mesh[0], tri_verts=mesh[1].astype(np.uint64)))
    out = solid.refine_to_length(edge_mm).to_mesh64()
    return np.asarray(out.vert_properties)[:, :3].copy(), np.asarray(out.tri_verts, dtype=np.int32)


def broken_femur() -> tuple:
    """The broken femur with both parts (fracture surfaces included) refined to ~250k faces."""
    case = break_bone(*read_stl(FEMUR))
    case = replace(case, fixed=refined(case.fixed, 0.72), moving=refined(case.moving, 0.72))
    labels = sorted(case.moving_landmarks)
    coarse = fit_rigid(np.array([case.moving_landmarks[k] for k in labels]),
                       np.array([case.fixed_landmarks[k] for k in labels]), labels=labels)
    return case, coarse.matrix


def bench_icp(o3d, case, coarse: np.ndarray, repeat: int) -> list[dict]:
    registration = o3d.pipelines.registration
    zone_s, (source, target) = timed(lambda: fracture_zones(case.moving, coarse, case.fixed, 3.0), repeat)
    rows = [{"step": f"fracture zones ({len(case.moving[1])} + {len(case.fixed[1])} faces)", "ours_s": zone_s,
             "open3d_s": None}]
    iterations = 30
    criteria = registration.ICPConvergenceCriteria(relative_fitness=0.0, relative_rmse=0.0,
                                                   max_iteration=iterations)
    source_shift = translation(-source.points.mean(axis=0))
    target_shift = translation(-target.points.mean(axis=0))
    centred_init = compose(target_shift, coarse, invert(source_shift))
    for method, estimation, options in (
        ("point_to_plane", registration.TransformationEstimationPointToPlane(registration.TukeyLoss(1.0)),
         {"kernel": "tukey", "kernel_scale_mm": 1.0}),
        ("point_to_point", registration.TransformationEstimationPointToPoint(False), {"kernel": "none"}),
    ):
        def ours(method=method, options=options):
            return icp(source, target, coarse, method=method, max_distance_mm=2.0, iterations=iterations,
                       tolerance=0.0, **options)

        def direct(estimation=estimation):
            return registration.registration_icp(
                point_cloud(o3d, source, source_shift), point_cloud(o3d, target, target_shift), 2.0,
                centred_init, estimation, criteria)

        (ours_s, result), (peer_s, peer) = timed_pair(ours, direct, repeat)
        peer_matrix = compose(invert(target_shift), np.asarray(peer.transformation), source_shift)
        rows.append({
            "step": f"ICP {method}, {len(source.points)} -> {len(target.points)} zone samples, "
                    f"{iterations} iterations",
            "ours_s": ours_s, "open3d_s": peer_s,
            "max_matrix_difference": float(np.abs(result.matrix - peer_matrix).max()),
            "tre_coarse_mm": fracture_tre_mm(coarse, case),
            "tre_icp_mm": fracture_tre_mm(result.matrix, case),
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    o3d = open3d()
    rows = [bench_paired_fit(o3d, args.repeat)]
    if FEMUR.is_file():
        case, coarse = broken_femur()
        rows += bench_icp(o3d, case, coarse, args.repeat)
    else:
        print(f"ICP benchmark skipped: {FEMUR} not found (shared data)")
    print(f"{'step':<75} {'ours s':>9} {'open3d s':>9} {'ratio':>6}")
    for row in rows:
        peer = row["open3d_s"]
        row["ratio"] = row["ours_s"] / peer if peer else None
        ratio = f"{row['ratio']:6.3f}" if peer else "     -"
        peer_text = f"{peer:9.4f}" if peer else "        -"
        print(f"{row['step']:<75} {row['ours_s']:9.4f} {peer_text} {ratio}")
        extra = {k: v for k, v in row.items() if k not in ("step", "ours_s", "open3d_s", "ratio")}
        if extra:
            print("    " + ", ".join(f"{k}={v:.3g}" for k, v in extra.items()))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "reduce.json").write_text(json.dumps({"repeat": args.repeat, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
