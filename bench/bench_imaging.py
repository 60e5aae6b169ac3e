"""bench_imaging.py — CT to cleaned fragment meshes on a 512×512×300 phantom, per node, with peers.

Input, built in the run (not timed): the fractured-bone phantom at 512×512×300 voxels of
0.5 mm (a 256 mm field of view, 150 mm of slices: a 120 mm long bone of radius 14 mm, 3
fragments, soft tissue cylinder of radius 100 mm), written as a DICOM series to a temporary
folder (300 files, 150 MB).

Timed (median of ``--repeat``), in a fresh child process so its peak memory (ru_maxrss) is the
pipeline's own: the node functions io.load_dicom (folder) → imaging.threshold →
imaging.fill_internal → imaging.split_fragments → surface.marching_cubes (half-max) →
mesh.clean, with each node's share of the total.

Peers on the same data, same run:
- fill: scipy ``binary_closing`` with a ball of the same radius (iterated structuring element)
  + ``binary_fill_holes`` on the same bounding box, vs our EDT closing in mm;
- surface: scikit-image ``marching_cubes`` on the whole HU volume at 200.5 HU (the naive
  one-surface-for-everything approach, no fragment separation), vs our per-fragment meshing.
Accuracy (``--accuracy-seeds N``, default 4): default-size phantoms for seeds 0..N-1 with 2, 3
and 4 fragments through the same chain plus mesh.smooth.taubin (as graphs/ct_to_fragments.json);
per fragment the symmetric Hausdorff distance (vertex to surface, both ways) to the exact 0.5
occupancy surface and the volume error, against the targets (< voxel diagonal, < 3 %).
Writes bench/results/imaging.json.

Run: ``.venv/bin/python bench/bench_imaging.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
SHAPE = (300, 512, 512)
PHANTOM = {"seed": 3, "n_fragments": 3, "spacing_mm": 0.5, "shape": list(SHAPE), "length_mm": 120.0,
           "radius_mm": 14.0, "cortical_mm": 3.0, "gap_mm": 3.0}
PHANTOM_DEFAULT_SPACING_MM = 0.5
STEPS = ("load_dicom", "threshold", "fill_internal", "split_fragments", "marching_cubes", "mesh_clean")


def write_phantom(folder: Path) -> dict:
    from bonegraph.imaging.phantom import render_phantom
    from bonegraph.io.dicom_writer import write_ct_series

    ph = render_phantom(seed=PHANTOM["seed"], n_fragments=PHANTOM["n_fragments"], shape=SHAPE,
                        spacing_mm=(PHANTOM["spacing_mm"],) * 3, length_mm=PHANTOM["length_mm"],
                        radius_mm=PHANTOM["radius_mm"], cortical_mm=PHANTOM["cortical_mm"],
                        gap_mm=PHANTOM["gap_mm"], body_radius_mm=100.0)
    for name, content in write_ct_series(ph.voxels, ph.spacing_mm, ph.origin_mm, ph.direction,
                                         seed=PHANTOM["seed"]).items():
        (folder / name).write_bytes(content)
    return {name: round(v, 1) for name, v in ph.volumes_mm3.items()}


def pipeline(folder: Path) -> dict:
    """Run the node chain once; seconds per step, mesh sizes and this process's peak memory."""
    from bonegraph_nodes import imaging, io_volume, surface
    from bonegraph_nodes import mesh as mesh_nodes

    from bonegraph.filehash import FileHashMemo, hash_input
    from bonegraph.params import validate_params

    def p(model, **values):
        return validate_params(model, values, "bench")

    seconds = {}

    def step(name, function):
        start = time.perf_counter()
        out = function()
        seconds[name] = time.perf_counter() - start
        return out

    path = hash_input(str(folder), FileHashMemo(None))
    volume = step("load_dicom", lambda: io_volume.load_dicom(path=path, params=p(io_volume.LoadDicomParams)))
    volume = volume["volume"]
    mask = step("threshold", lambda: imaging.threshold(volume=volume, params=p(imaging.ThresholdParams)))
    filled = step("fill_internal", lambda: imaging.fill_internal(mask=mask["mask"],
                                                                 params=p(imaging.FillParams)))
    split = step("split_fragments", lambda: imaging.split_fragments(
        mask=filled["mask"], labels=None, params=p(imaging.SplitParams)))
    meshes = step("marching_cubes", lambda: surface.marching_cubes(
        labels=split["labels"], volume=volume, params=p(surface.MarchingCubesParams)))
    clean = step("mesh_clean", lambda: mesh_nodes.clean(fragments=meshes["fragments"],
                                                           params=p(mesh_nodes.CleanParams)))
    fragments = clean["fragments"]
    return {
        "seconds": seconds,
        "faces": {name: m.n_faces for name, m in fragments.items()},
        "fragment_volumes_mm3": {r["fragment"]: round(r["volume_mm3"], 1) for r in split["report"].rows},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def peers(folder: Path, repeat: int) -> dict:
    """Our fill / surface steps vs the direct scipy / scikit-image calls on the same arrays."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    from bonegraph.imaging.crop import box_around
    from bonegraph.imaging.fill_internal import fill_internal
    from bonegraph.imaging.fragments import connected_fragments
    from bonegraph.imaging.marching_cubes import label_surface
    from bonegraph.io.dicom_series import read_dicom_series

    volume = read_dicom_series(sorted(folder.iterdir()))
    mask = volume.voxels >= 200
    spacing = volume.spacing_mm
    box = box_around(mask, spacing, 1.0)
    radius_vox = int(round(1.0 / spacing[0]))
    ball = np.linalg.norm(np.indices((2 * radius_vox + 1,) * 3) - radius_vox, axis=0) <= radius_vox

    def scipy_fill():
        padded = np.pad(mask[box], radius_vox + 1)
        return ndimage.binary_fill_holes(ndimage.binary_closing(padded, structure=ball))

    filled = fill_internal(mask, spacing, 1.0)
    labels = connected_fragments(filled, spacing, 50.0)
    boxes = ndimage.find_objects(labels)
    affine = volume.index_to_patient()

    def ours_surface():
        return [label_surface(labels, k + 1, b, affine, hu=volume.voxels, field="half_max")
                for k, b in enumerate(boxes)]

    def naive_surface():
        return marching_cubes(volume.voxels.astype(np.float32), 200.5, spacing=tuple(spacing))

    def median(function):
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            function()
            times.append(time.perf_counter() - start)
        return statistics.median(times)

    rows = {
        "fill": {"ours": median(lambda: fill_internal(mask, spacing, 1.0)), "peer": median(scipy_fill),
                 "peer_name": "scipy binary_closing(ball) + binary_fill_holes"},
        "surface": {"ours": median(ours_surface), "peer": median(naive_surface),
                    "peer_name": "skimage marching_cubes on the whole volume"},
    }
    for row in rows.values():
        row["ratio"] = row["peer"] / row["ours"]
    return rows


def accuracy(seeds: int) -> list[dict]:
    """Ground-truth errors of the ct_to_fragments chain on default phantoms (see module doc)."""
    from bonegraph_nodes import imaging, io_volume, phantom, surface
    from bonegraph_nodes import mesh as mesh_nodes
    from skimage.measure import marching_cubes

    from bonegraph.geometry.spatial.signed_distance import signed_distance
    from bonegraph.imaging.phantom import render_phantom, truth_occupancy
    from bonegraph.params import validate_params

    def p(model, **values):
        return validate_params(model, values, "bench")

    rows = []
    for seed in range(seeds):
        for n in (2, 3, 4):
            ph = render_phantom(seed=seed, n_fragments=n)
            files = phantom.fractured_bone(params=p(phantom.FracturedBoneParams, seed=seed, n_fragments=n))
            volume = io_volume.load_dicom(path=files["dicom"], params=p(io_volume.LoadDicomParams))["volume"]
            mask = imaging.threshold(volume=volume, params=p(imaging.ThresholdParams))["mask"]
            mask = imaging.fill_internal(mask=mask, params=p(imaging.FillParams))["mask"]
            labels = imaging.split_fragments(mask=mask, labels=None, params=p(imaging.SplitParams))["labels"]
            meshes = surface.marching_cubes(labels=labels, volume=volume,
                                            params=p(surface.MarchingCubesParams))["fragments"]
            meshes = mesh_nodes.clean(fragments=meshes, params=p(mesh_nodes.CleanParams))["fragments"]
            meshes = mesh_nodes.smooth_taubin(fragments=meshes, mask=None, params=p(
                mesh_nodes.TaubinParams, iterations=10, max_displacement_mm=0.25))["fragments"]
            for name, mesh in meshes.items():
                occupancy, box = truth_occupancy(ph, name)
                tv, tf, _, _ = marching_cubes(occupancy, 0.5)
                tv = (tv + [b.start for b in box]) @ (ph.direction * ph.spacing_mm).T + ph.origin_mm
                hausdorff = max(np.abs(signed_distance(tv, tf, mesh.vertices)).max(),
                                np.abs(signed_distance(mesh.vertices, mesh.faces, tv)).max())
                tri = mesh.vertices[mesh.faces]
                enclosed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
                rows.append({"seed": seed, "n_fragments": n, "fragment": name,
                             "hausdorff_mm": float(hausdorff),
                             "volume_error_pct": float(100 * (enclosed / ph.volumes_mm3[name] - 1))})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--accuracy-seeds", type=int, default=4)
    parser.add_argument("--pipeline", type=Path, help=argparse.SUPPRESS)   # child process mode
    args = parser.parse_args()
    if args.pipeline:
        print(json.dumps(pipeline(args.pipeline)))
        return

    with tempfile.TemporaryDirectory(prefix="bench-imaging-") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        truth = write_phantom(folder)
        print(f"phantom {SHAPE} written as DICOM in {time.perf_counter() - start:.1f} s (not timed below)")
        runs = []
        for _ in range(args.repeat):
            child = subprocess.run([sys.executable, __file__, "--pipeline", str(folder)],
                                   capture_output=True, text=True, check=True)
            runs.append(json.loads(child.stdout.strip().splitlines()[-1]))
        peer_rows = peers(folder, args.repeat)

    seconds = {s: statistics.median(r["seconds"][s] for r in runs) for s in STEPS}
    total = sum(seconds.values())
    peak = max(r["peak_rss_mb"] for r in runs)
    print(f"\nDICOM folder -> cleaned fragment meshes, {SHAPE[2]}x{SHAPE[1]}x{SHAPE[0]} voxels, "
          f"median of {args.repeat}")
    print(f"{'step':<18}{'seconds':>10}{'share':>9}")
    for s in STEPS:
        print(f"{s:<18}{seconds[s]:>10.2f}{100 * seconds[s] / total:>8.1f}%")
    print(f"{'total':<18}{total:>10.2f}   (target < 60 s)   peak memory {peak:.0f} MB (target < 4096)")
    print(f"faces per fragment: {runs[0]['faces']}")
    print(f"fragment volumes mm3 (segmented): {runs[0]['fragment_volumes_mm3']}  truth: {truth}")
    print(f"\n{'step':<10}{'ours s':>9}{'peer s':>9}{'peer/ours':>11}  peer")
    for name, row in peer_rows.items():
        print(f"{name:<10}{row['ours']:>9.2f}{row['peer']:>9.2f}{row['ratio']:>11.2f}  {row['peer_name']}")
    errors = accuracy(args.accuracy_seeds)
    diagonal = float(np.sqrt(3) * PHANTOM_DEFAULT_SPACING_MM)
    within = sum(r["hausdorff_mm"] < diagonal and abs(r["volume_error_pct"]) < 3 for r in errors)
    print(f"\nground truth, {len(errors)} fragments of {3 * args.accuracy_seeds} default phantoms: "
          f"{within} within Hausdorff < {diagonal:.3f} mm and volume < 3 %")
    hausdorff = [r["hausdorff_mm"] for r in errors]
    volume_error = [r["volume_error_pct"] for r in errors]
    print(f"Hausdorff mm: median {np.median(hausdorff):.3f}, max {max(hausdorff):.3f}; "
          f"volume error %: {min(volume_error):+.2f}..{max(volume_error):+.2f}")
    for r in errors:
        if r["hausdorff_mm"] >= diagonal or abs(r["volume_error_pct"]) >= 3:
            print(f"  outside target: seed {r['seed']} n {r['n_fragments']} {r['fragment']}: "
                  f"{r['hausdorff_mm']:.3f} mm, {r['volume_error_pct']:+.2f} %")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "imaging.json").write_text(json.dumps({
        "shape": SHAPE, "phantom": PHANTOM, "repeat": args.repeat, "seconds": seconds, "total_seconds": total,
        "peak_rss_mb": peak, "faces": runs[0]["faces"], "truth_volumes_mm3": truth,
        "segmented_volumes_mm3": runs[0]["fragment_volumes_mm3"], "peers": peer_rows,
        "accuracy": errors,
    }, indent=2) + "\n")


if __name__ == "__main__":
    main()
