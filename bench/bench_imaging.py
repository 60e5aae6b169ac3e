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
STEPS = ("load_dicom", "threshold", "fill_internal", "split_fragments", "marching_cubes", "mesh_clean")


def write_phantom(folder: Path) -> dict:
    from bonegraph.imaging.dicom_writer import write_ct_series
    from bonegraph.imaging.phantom import render_phantom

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
    from bonegraph.imaging.dicom_series import read_dicom_series
    from bonegraph.imaging.fill_internal import fill_internal
    from bonegraph.imaging.fragments import connected_fragments
    from bonegraph.imaging.marching_cubes import label_surface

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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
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
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "imaging.json").write_text(json.dumps({
        "shape": SHAPE, "phantom": PHANTOM, "repeat": args.repeat, "seconds": seconds, "total_seconds": total,
        "peak_rss_mb": peak, "faces": runs[0]["faces"], "truth_volumes_mm3": truth,
        "segmented_volumes_mm3": runs[0]["fragment_volumes_mm3"], "peers": peer_rows,
    }, indent=2) + "\n")


if __name__ == "__main__":
    main()
