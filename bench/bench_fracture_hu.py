"""bench_fracture_hu.py — fracture surfaces found facing a neighbour, from the CT and from roughness, on real fragments.

The FracSegNet pelves in ../shared/data come with per-fragment labels. Each label is meshed as
``graphs/labels_to_print.json`` meshes it (marching cubes on the CT, cleaned, Taubin-smoothed) and
its faces are judged against two ground truths from the label map:

- *contact*: the face's centroid lies within ``CONTACT_MM`` of a voxel of another label — the
  fracture faces where the fragments still touch (a part of the fracture surface: where the
  fragments have come apart, the fracture faces touch nothing);
- *zone*: within ``ZONE_MM`` of another label — the contact faces and the fracture faces across a
  small gap (and the cortex rim along the fracture line).

Reported per fragment (area-weighted): recall of the contact faces, precision against the zone,
the area marked (mm², of the fragment's total), seconds; for the faces facing another fragment as
segmented (``facing_faces`` at ``FACING_GAP_MM``, what ``labels_to_print_auto`` runs; both ground
truths come from the same label map, so this scores how well the meshes keep what the labels say),
the same faces with no cortex beneath (what ``ct_to_print_auto`` runs), the CT method
(``cortex_free_faces``) and the roughness method (``fracture_faces``, as the STL-only path runs it).
Writes bench/results/fracture_hu.json.

Run: ``.venv/bin/python bench/bench_fracture_hu.py [--cases 004_LI ...] [--work out/fracture_hu]``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "fracsegnet_pelvic_fracture_ct"
RESULTS = ROOT / "bench" / "results"
CASES = ("002_LI", "004_LI", "004_RI", "004_SA")
CONTACT_MM = 1.0
ZONE_MM = 3.0
FACING_GAP_MM = 6.0  # the neighbour_gap_mm of labels_to_print_auto and ct_to_print_auto


def labelled_fragments(case: str, cache_dir: Path):
    """(fragments, cropped CT volume, split label map) of a FracSegNet ``case`` ("004_LI"), meshed by
    graphs/labels_to_print.json up to its smoothing."""
    import bonegraph.scheduler
    from bonegraph.cache import Cache

    number, bone = case.split("_")
    folder = DATA / number
    result = bonegraph.scheduler.run(
        ROOT / "graphs" / "labels_to_print.json", executor="serial", until="smooth", cache_dir=cache_dir,
        inputs={"ct": str(folder / f"{case}.nii.gz"), "labels": str(folder / f"{case}_mask.nii.gz")})
    outputs = {node["id"]: node["outputs"] for node in result.manifest["nodes"]}
    cache = Cache(cache_dir)
    return (cache.get(outputs["smooth"]["fragments"]), cache.get(outputs["crop"]["image"]),
            cache.get(outputs["split"]["labels"]))


def distance_to_other_labels(labels, value: int, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) mm from each face centroid's voxel to the nearest voxel of a label other than ``value``
    (``labels``: a LabelMap, the meshes in its LPS mm)."""
    from scipy.ndimage import distance_transform_edt

    other = (labels.labels > 0) & (labels.labels != value)
    distance = distance_transform_edt(~other, sampling=labels.spacing_mm)
    to_index = np.linalg.inv(labels.index_to_patient())
    index = np.rint(vertices[faces].mean(axis=1) @ to_index[:3, :3].T + to_index[:3, 3]).astype(np.int64)
    index = np.clip(index, 0, np.array(labels.labels.shape) - 1)
    return distance[tuple(index.T)]


def scores(found: np.ndarray, distance: np.ndarray, areas: np.ndarray) -> dict:
    """Contact recall, zone precision and area marked (see the module doc) of the ``found`` (m,) faces."""
    contact, zone = distance <= CONTACT_MM, distance <= ZONE_MM
    return {"contact_recall": round(float(areas[found & contact].sum() / max(areas[contact].sum(), 1e-12)), 3),
            "zone_precision": round(float(areas[found & zone].sum() / max(areas[found].sum(), 1e-12)), 3),
            "marked_mm2": round(float(areas[found].sum()), 1)}


def main() -> None:
    from bonegraph.geometry.mesh.topology import face_areas
    from bonegraph.geometry.reduce.cortical_shell import cortex_free_faces
    from bonegraph.geometry.reduce.facing_surfaces import facing_faces
    from bonegraph.geometry.reduce.fracture_surface import fracture_faces

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=CASES)
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "fracture_hu")
    parser.add_argument("--no-roughness", action="store_true", help="skip the (slow) roughness method")
    args = parser.parse_args()
    rows = []
    for case in args.cases:
        fragments, volume, labels = labelled_fragments(case, args.work / "cache")
        start = time.perf_counter()
        facing = facing_faces({name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()},
                              gap_mm=FACING_GAP_MM)
        facing_seconds = (time.perf_counter() - start) / len(fragments)
        for value, name in labels.names.items():
            mesh = fragments[name]
            v, f = mesh.vertices, mesh.faces
            distance, areas = distance_to_other_labels(labels, value, v, f), face_areas(v, f)
            row = {"case": case, "fragment": name, "faces": len(f), "area_mm2": round(float(areas.sum()), 1),
                   "contact_mm2": round(float(areas[distance <= CONTACT_MM].sum()), 1)}
            row["facing"] = scores(facing[name], distance, areas) | {"seconds": round(facing_seconds, 2)}
            start = time.perf_counter()
            found = cortex_free_faces(v, f, volume.voxels, volume.index_to_patient())
            row["ct"] = scores(found, distance, areas) | {"seconds": round(time.perf_counter() - start, 2)}
            row["facing_ct"] = scores(found & facing[name], distance, areas)
            if not args.no_roughness:
                start = time.perf_counter()
                found = fracture_faces(v, f)
                row["roughness"] = scores(found, distance, areas) | {"seconds": round(time.perf_counter() - start, 2)}
            print(json.dumps(row), flush=True)
            rows.append(row)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "fracture_hu.json").write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
