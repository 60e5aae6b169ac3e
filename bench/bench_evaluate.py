"""Benchmark: gap/overlap + deviation evaluation and report of two 250k-face fragments; pins.

Input: the host tibia and avulsion fragment of a real case (Fracture-Insights 462844, in
their fracture bed, interpenetrating) subdivided to ~250k faces each; the "reference" for the
deviation is the same pair before a light Taubin smoothing. Timed (median of 3):
evaluate.gap_overlap, evaluate.deviation, report.html (together: target < 5 s) and
connect.pins (target < 3 s); the signed distance of one side is also timed against libigl.
Writes bench/results/evaluate.json.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import trimesh
from bonegraph_nodes.connect import PinParams, pins
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap
from bonegraph_nodes.report import ReportParams, report_html

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

DATA = Path(__file__).resolve().parents[2] / "shared/data/fracture_insights_tibial_pcl/stl/462844.stl"
TARGET_FACES = 250_000
RESULTS = Path(__file__).resolve().parent / "results" / "evaluate.json"


def refined(mesh: trimesh.Trimesh, target_faces: int) -> trimesh.Trimesh:
    """``mesh`` midpoint-subdivided to at least ``target_faces`` faces (edges split uniformly)."""
    area_per_face = mesh.area / target_faces
    # split edges fall between max_edge / 2 and max_edge: aim the mean edge at the target
    edge = 1.7 * np.sqrt(4 * area_per_face / np.sqrt(3))
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=edge, max_iter=20)
    return trimesh.Trimesh(v, f, process=True)


def median_time(fn, repeat: int = 3) -> tuple[float, object]:
    """(median wall seconds, last result); CPU seconds of each call go to ``CPU_SECONDS``."""
    times, cpu, result = [], [], None
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    CPU_SECONDS.append(statistics.median(cpu))
    return statistics.median(times), result


CPU_SECONDS: list[float] = []


def main() -> None:
    scene = trimesh.load(DATA, process=True)
    host, fragment = sorted(scene.split(only_watertight=False), key=lambda m: -len(m.faces))[:2]
    parts = {"host": refined(host, TARGET_FACES), "fragment": refined(fragment, TARGET_FACES)}
    output = Fragments.from_dict({n: Mesh(m.vertices, m.faces) for n, m in parts.items()})
    smoothed = {}
    for name, mesh in parts.items():
        copy = mesh.copy()
        trimesh.smoothing.filter_taubin(copy, iterations=2)
        smoothed[name] = Mesh(copy.vertices, copy.faces)
    reference = Fragments.from_dict(smoothed)
    faces = {n: m.n_faces for n, m in output.items()}
    print(f"input: {faces} faces")

    SurfaceQuery(host.vertices, host.faces)  # load Open3D once, untimed
    t_gap, gap = median_time(lambda: gap_overlap(fragments=output, overlap=None, params=GapOverlapParams()))
    t_dev, dev = median_time(
        lambda: deviation(fragments=gap["fragments"], reference=reference, params=DeviationParams())
    )
    t_report, _ = median_time(
        lambda: report_html(
            fragments=dev["fragments"],
            reference=reference,
            gap=gap["metrics"],
            gap_before=None,
            deviation=dev["metrics"],
            pins=None,
            params=ReportParams(viewer=False),  # the pictures; the 3D view: bench_report_viewer.py
        )
    )
    pin_params = PinParams(diameter_mm=1.5, length_mm=4.0, min_wall_mm=0.5)
    t_pins, pinned = median_time(lambda: pins(fragments=output, params=pin_params))

    host_mesh, frag_mesh = output["host"], output["fragment"]

    def ours_distance():
        return SurfaceQuery(host_mesh.vertices, host_mesh.faces).signed_distance(frag_mesh.vertices)

    t_ours, d_ours = median_time(ours_distance)
    cpu_gap, cpu_dev, cpu_report, cpu_pins, cpu_ours = CPU_SECONDS[:5]
    rows = [
        ("evaluate.gap_overlap", t_gap, cpu_gap, None),
        ("evaluate.deviation", t_dev, cpu_dev, None),
        ("report.html", t_report, cpu_report, None),
        (
            "evaluation + report (target < 5 s)",
            t_gap + t_dev + t_report,
            cpu_gap + cpu_dev + cpu_report,
            None,
        ),
        ("connect.pins (target < 3 s)", t_pins, cpu_pins, None),
        ("signed distance fragment->host: ours (Open3D BVH)", t_ours, cpu_ours, None),
    ]
    peers = {}
    try:
        import igl

        t_igl, d_igl = median_time(
            lambda: igl.signed_distance(
                frag_mesh.vertices, host_mesh.vertices, host_mesh.faces.astype(np.int64)
            )[0]
        )
        peers["libigl signed_distance"] = {
            "seconds": t_igl,
            "max_abs_difference_mm": float(np.abs(d_igl - d_ours).max()),
        }
        rows.append(("signed distance fragment->host: libigl", t_igl, CPU_SECONDS[5], t_igl / t_ours))
    except ImportError:
        print("libigl not installed: no peer timing")
    print(f"load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'step':58s} {'wall s':>8s} {'cpu s':>8s} {'peer/ours':>10s}")
    for name, seconds, cpu, ratio in rows:
        print(f"{name:58s} {seconds:8.3f} {cpu:8.3f} {'' if ratio is None else f'{ratio:10.1f}'}")
    pair = gap["metrics"].data["pairs"]["host|fragment"]
    print(
        f"gap mean {pair['gap_mean_mm']:.3f} mm, overlap volume {pair['overlap_volume_mm3']:.2f} mm3, "
        f"pins: {[r['pin'] for r in pinned['table'].rows if r['status'] == 'placed']}"
    )
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "faces": faces,
                "seconds": {name: seconds for name, seconds, _, _ in rows},
                "cpu_seconds": {name: cpu for name, _, cpu, _ in rows},
                "load_average": os.getloadavg()[0],
                "peers": peers,
                "targets_met": {
                    "evaluation_report_under_5s": t_gap + t_dev + t_report < 5.0,
                    "pins_under_3s": t_pins < 3.0,
                },
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
