"""bench_remove.py — overlap removal speed and memory on a realistic fractured femur pair.

Input: the detection benchmark's pair (``bench_detect.fractured_femur_pair``: the LHDL femur
refined to a uniform edge, cut by an oblique rough surface, the distal part pushed 0.5 mm into
the proximal one), ~250k faces per fragment, cached under bench/results/detect_inputs/.

Timed (median of ``--repeat`` after one warm-up call, wall and CPU seconds: the machine is
shared), each variant in its own spawned process so its peak memory is its own (peak RSS of
the process, which includes the ~0.3 GB of imported libraries, and the tracemalloc peak of the
numpy/Python allocations of one more, untimed call: tracing slows allocation-heavy code):
- ours: ``project_pair``, ``boolean_pair`` (with its fall-back to the projection when the cut
  fails the proof, and without it), ``laplacian_flatten_pair`` (clearance 0.2 mm, overlap shared
  50/50);
- peer: manifold3d ``B − A`` called directly on the same arrays (Manifold construction
  included, as our Boolean includes it).
After timing, each result is checked once (``overlap_check.pair_check``, not timed; "FAIL"
where one call does not pass the proof: the node then processes the pair again) and its cost
measured: RMS deviation of each fragment (input vertices to the output surface, mm) and
the mean gap the former overlap ended at (mm; the peer's plain B − A leaves no clearance).
Writes bench/results/remove.json.

Run: ``.venv/bin/python bench/bench_remove.py [--faces 250000] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
CLEARANCE = 0.2


def sunk_fragment_pair(case: str = "104375", share: float = 1 / 3):
    """A real avulsion (Fracture-Insights ``case``: host tibia + one fragment) with the fragment
    pushed into the host until ``share`` of its volume lies inside (deeper than it is thick):
    the deep-overlap case. Returns (va, fa, vb, fb) host then fragment, float64 mm / int32,
    cached as .npz under bench/results."""
    import numpy as np

    cache = RESULTS / "detect_inputs" / f"sunk_{case}_{share:.3f}.npz"
    if cache.is_file():
        with np.load(cache) as z:
            return z["va"], z["fa"], z["vb"], z["fb"]
    import manifold3d

    from bonegraph.geometry.mesh.cleaning import submesh
    from bonegraph.geometry.mesh.topology import connected_components
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
    from bonegraph.io.meshes import read_stl

    vertices, faces = read_stl(ROOT.parent / "shared" / "data" / "fracture_insights_tibial_pcl" / "stl" / f"{case}.stl")
    _, labels = connected_components(faces, len(vertices))
    (va, fa, _), (vb, fb, _) = (submesh(vertices, faces, labels == k) for k in (0, 1))

    def solid(v, f):
        return manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(v),
                                                     tri_verts=f.astype(np.uint64)))

    host, volume = solid(va, fa), solid(vb, fb).volume()
    inside = SurfaceQuery(va, fa).signed_distance(vb) < 0
    direction = vb[inside].mean(axis=0) - vb.mean(axis=0)
    direction /= np.linalg.norm(direction)
    low, high = 0.0, 30.0  # mm along ``direction``: bisect the push to the wanted share
    for _ in range(40):
        push = 0.5 * (low + high)
        inside_share = (host ^ solid(vb + push * direction, fb)).volume() / volume
        low, high = (push, high) if inside_share < share else (low, push)
    vb = vb + 0.5 * (low + high) * direction
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, va=va, fa=fa, vb=vb, fb=fb)
    return va, fa, vb, fb


def _pair(case: str, faces: int):
    if case == "deep":
        return sunk_fragment_pair()
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_detect import fractured_femur_pair

    return fractured_femur_pair(faces)


def _run(variant: str):
    """Run one variant; returns (arrays of the result or None, extra info)."""
    import numpy as np

    va, fa, vb, fb = _ARRAYS
    if variant == "project":
        from bonegraph.geometry.removal.clearance_projection import project_pair
        from bonegraph.geometry.removal.pair_setup import RemovalPair

        r = project_pair(RemovalPair(va, fa, vb, fb, CLEARANCE, 0.5))
        return (r.va, fa, r.vb, fb), {"converged": r.converged, "rounds": r.iterations}
    if variant in ("boolean", "boolean alone"):
        from bonegraph.geometry.removal.boolean_ops import boolean_pair
        from bonegraph.geometry.removal.clearance_projection import project_pair
        from bonegraph.geometry.removal.pair_setup import RemovalPair

        r = boolean_pair(
            RemovalPair(va, fa, vb, fb, CLEARANCE, 0.5),
            fall_back=variant == "boolean",
            project=project_pair,
        )
        details = {"slivers_dropped": r.slivers_dropped, "seam_degenerate_faces": r.seam_degenerate_faces}
        return (r.va, r.fa, r.vb, r.fb), {**details, "fallback": r.fallback}
    if variant == "laplacian":
        from bonegraph.geometry.removal.laplacian_flatten import laplacian_flatten_pair
        from bonegraph.geometry.removal.pair_setup import RemovalPair

        r = laplacian_flatten_pair(RemovalPair(va, fa, vb, fb, CLEARANCE))
        return (r.va, fa, r.vb, fb), {"converged": r.converged, "iterations": r.iterations}
    if variant == "manifold3d B-A":
        import manifold3d

        def solid(v, f):
            return manifold3d.Manifold(
                manifold3d.Mesh64(vert_properties=np.ascontiguousarray(v), tri_verts=f.astype(np.uint64))
            )

        out = (solid(vb, fb) - solid(va, fa)).to_mesh64()  # to arrays: forces the evaluation
        return (va, fa, np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts, dtype=np.int64)), {}
    raise ValueError(variant)


_ARRAYS = None


def _cost(before, after) -> dict:
    """RMS deviation (mm) of each fragment and the mean gap (mm) the former overlap ended at:
    the vertices of each input inside the other input, against the other's output surface."""
    import numpy as np

    from bonegraph.geometry.removal.overlap_check import deviation
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    (va, fa, vb, fb), (wa, ga, wb, gb) = before, after
    rms = [
        deviation(v, f, w, g, np.zeros(len(v), dtype=bool))[1]["deviation_rms_mm"]
        for v, f, w, g in ((va, fa, wa, ga), (vb, fb, wb, gb))
    ]
    inside_a = SurfaceQuery(vb, fb).signed_distance(va) < 0
    inside_b = SurfaceQuery(va, fa).signed_distance(vb) < 0
    gaps = []
    if len(ga) == len(fa) and np.array_equal(ga, fa):  # a cut fragment's vertices are new ones
        gaps.append(SurfaceQuery(wb, gb).signed_distance(wa[inside_a]))
    if len(gb) == len(fb) and np.array_equal(gb, fb):
        gaps.append(SurfaceQuery(wa, ga).signed_distance(wb[inside_b]))
    return {"deviation_rms_mm": rms, "former_gap_mean_mm": float(np.concatenate(gaps).mean()) if gaps else None}


def _child(variant: str, case: str, faces: int, repeat: int, queue) -> None:
    global _ARRAYS
    from bonegraph.backends import open3d

    open3d()
    import manifold3d  # noqa: F401  (imports outside the timing)

    _ARRAYS = _pair(case, faces)
    _run(variant)  # warm-up: numba kernels load (or compile) and Open3D starts, outside the timing
    times, cpu = [], []
    result, info = None, {}
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        result, info = _run(variant)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    tracemalloc.start()  # one more run for the allocation peak: tracing slows numpy, so never timed
    _run(variant)
    peaks = [tracemalloc.get_traced_memory()[1]]
    tracemalloc.stop()
    check = {}
    if result is not None:
        from bonegraph.geometry.removal.overlap_check import pair_check, passes_check

        check = pair_check(*result, CLEARANCE)
        check = {**check, "proof": passes_check(check, CLEARANCE), **_cost(_ARRAYS, result)}
    queue.put(
        {
            "variant": variant,
            "faces": [len(_ARRAYS[1]), len(_ARRAYS[3])],
            "seconds": times,
            "median_s": statistics.median(times),
            "cpu_seconds": cpu,
            "median_cpu_s": statistics.median(cpu),
            "load_average": os.getloadavg()[0],
            "tracemalloc_peak_mb": max(peaks) / 2**20,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "check": check,
            **info,
        }
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=250000)
    parser.add_argument("--case", choices=("femur", "deep"), default="femur",
                        help="femur: the detection pair; deep: a real fragment sunk a third into its host")
    parser.add_argument("--repeat", type=int, default=3)
    variants = ["manifold3d B-A", "project", "boolean", "boolean alone", "laplacian"]
    parser.add_argument("--variants", nargs="*", default=variants)
    args = parser.parse_args()
    _pair(args.case, args.faces)  # build and cache the input once, outside the timed processes
    context = multiprocessing.get_context("spawn")
    rows = []
    for variant in args.variants:
        queue = context.Queue()
        process = context.Process(target=_child, args=(variant, args.case, args.faces, args.repeat, queue))
        process.start()
        rows.append(queue.get())
        process.join()
    peer = next((r["median_s"] for r in rows if r["variant"] == "manifold3d B-A"), None)
    peer_cpu = next((r["median_cpu_s"] for r in rows if r["variant"] == "manifold3d B-A"), None)
    print(f"overlap removal, clearance {CLEARANCE} mm, faces {rows[0]['faces']}, median of {args.repeat}")
    print("wall s on a shared machine (load average at the end of each variant beside it); CPU s")
    print("(time.process_time, all threads) is the steadier measure there")
    header = f"{'variant':16s} {'wall s':>8s} {'vs B-A':>7s} {'CPU s':>7s} {'vs B-A':>7s} {'load':>5s}"
    print(f"{header} {'RSS MB':>7s} {'py MB':>6s}  check")
    for row in rows:
        ratio = f"{row['median_s'] / peer:6.2f}x" if peer else "-"
        cpu_ratio = f"{row['median_cpu_s'] / peer_cpu:6.2f}x" if peer_cpu else "-"
        check = row["check"]
        former = check.get("former_gap_mean_mm")
        summary = (
            f"{'pass' if check['proof'] else 'FAIL'} vol {check['overlap_volume_mm3']:.2e} "
            f"inside {check['inside_vertices_a']}/{check['inside_vertices_b']} "
            f"gap {check['min_surface_gap_mm']:.3f} "
            f"rms {check['deviation_rms_mm'][0]:.3f}/{check['deviation_rms_mm'][1]:.3f} "
            f"former gap {'-' if former is None else f'{former:.2f}'}"
            if check
            else ""
        ) + (f" fallback {row['fallback']}" if row.get("fallback") else "")
        if "seam_degenerate_faces" in row:
            summary += f" seam faces < 1 deg {row['seam_degenerate_faces']}"
        print(
            f"{row['variant']:16s} {row['median_s']:8.3f} {ratio:>7s} "
            f"{row['median_cpu_s']:7.3f} {cpu_ratio:>7s} "
            f"{row['load_average']:5.1f} {row['peak_rss_mb']:7.0f} "
            f"{row['tracemalloc_peak_mb']:6.0f}  {summary}"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = "remove.json" if args.case == "femur" else f"remove_{args.case}.json"
    (RESULTS / name).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
