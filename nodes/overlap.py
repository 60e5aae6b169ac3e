"""Overlap detection: ``overlap.detect`` (every pair of fragments whose boxes meet) and
``io.export_overlap`` (metrics.json + one depth-coloured PLY per fragment).

Detection per pair = exact intersecting-face search (cell-grid broadphase + Devillers–Guigue
predicates), penetrating vertices with depth, overlap regions with area / depth / exact volume
and border loops, and the fracture-zone face labels (``bonegraph.geometry.overlap.overlap_regions``).
Pairs run in threads (the numba kernels and Open3D queries release the GIL).
"""

from __future__ import annotations

import json

import numpy as np

from bonegraph.artifacts import Files, Fragments, Table
from bonegraph.artifacts.overlap import OverlapMap, OverlapPair
from bonegraph.params import Params, param
from bonegraph.registry import node


class DetectParams(Params):
    contact_distance_mm: float = param(
        0.5, "Fracture surface: faces with a vertex this near the other fragment", unit="mm", ge=0.0, le=10.0
    )
    tolerance_mm: float = param(
        0.0,
        "Vertices this near the other triangle's plane count as on it (touching = intersecting)",
        unit="mm",
        ge=0.0,
        le=0.1,
    )
    search_margin_mm: float = param(
        3.0,
        "Distances are searched among the other fragment's faces this far around the overlap box "
        "first (deeper vertices fall back to the whole surface)",
        unit="mm",
        gt=0.0,
        le=50.0,
    )
    threads: int = param(2, "Fragment pairs processed at the same time", ge=1, le=64)


def _pair_record(a: str, b: str, result) -> OverlapPair:
    """Arrays and JSON stats of one ``overlap_regions.PairOverlap`` (layout: artifacts/overlap.py)."""
    found = result.intersections
    arrays = {"pairs": found.pairs, "segments": found.segments, "coplanar": found.coplanar}
    arrays.update({f"region/{k}": np.asarray(v) for k, v in result.regions.items()})
    for prefix, side in (("a", result.a), ("b", result.b)):
        region_faces = np.flatnonzero(side.face_region >= 0).astype(np.int32)
        zone_faces = np.flatnonzero(side.zone).astype(np.int32)
        arrays.update(
            {
                f"{prefix}/intersecting": side.intersecting,
                f"{prefix}/penetrating": side.penetrating,
                f"{prefix}/depth_mm": side.depth_mm[side.penetrating],
                f"{prefix}/region_faces": region_faces,
                f"{prefix}/region_of_face": side.face_region[region_faces],
                f"{prefix}/zone_faces": zone_faces,
                f"{prefix}/zone_labels": side.zone[zone_faces],
                f"{prefix}/boundary_edges": side.boundary_edges,
                f"{prefix}/boundary_loop": side.boundary_loop,
                f"{prefix}/loop_region": side.loop_region,
            }
        )
    depths = result.regions["max_depth_mm"]
    stats = {
        "intersecting_pairs": int(len(found.pairs)),
        "intersecting_faces_a": int(len(result.a.intersecting)),
        "intersecting_faces_b": int(len(result.b.intersecting)),
        "penetrating_vertices_a": int(len(result.a.penetrating)),
        "penetrating_vertices_b": int(len(result.b.penetrating)),
        "regions": int(result.n_regions),
        "overlap_volume_mm3": float(result.overlap_volume_mm3),
        "max_depth_mm": float(depths.max()) if len(depths) else 0.0,
    }
    return OverlapPair(a, b, stats, arrays)


@node(
    "overlap.detect",
    version=2,
    inputs={"fragments": Fragments},
    outputs={"overlap": OverlapMap, "summary": Table, "fragments": Fragments},
    params=DetectParams,
    libraries=("numba", "open3d-cpu"),
)
def overlap_detect(*, fragments: Fragments, params: DetectParams) -> dict:
    """Intersecting faces, penetration depth, overlap regions and fracture zones of every fragment pair."""
    from concurrent.futures import ThreadPoolExecutor

    from bonegraph.geometry.mesh.validation import checked_mesh
    from bonegraph.geometry.overlap.overlap_regions import detect_pair_overlap
    from bonegraph.geometry.spatial.broadphase import vertex_bounds

    names = list(fragments.names)
    arrays = [checked_mesh(m.vertices, m.faces, f"fragment {n!r}") for n, m in fragments.items()]
    bounds = [vertex_bounds(v) for v, _ in arrays]
    reach = params.contact_distance_mm + params.tolerance_mm
    todo = [
        (i, j)
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if np.all(bounds[i][0] - reach <= bounds[j][1]) and np.all(bounds[j][0] - reach <= bounds[i][1])
    ]

    def run(pair: tuple[int, int]):
        (va, fa), (vb, fb) = arrays[pair[0]], arrays[pair[1]]
        return detect_pair_overlap(
            va, fa, vb, fb, params.contact_distance_mm, params.tolerance_mm, params.search_margin_mm
        )

    with ThreadPoolExecutor(max_workers=params.threads) as pool:
        results = list(pool.map(run, todo))
    records = tuple(_pair_record(names[i], names[j], r) for (i, j), r in zip(todo, results, strict=True))
    overlap = OverlapMap(
        tuple(names),
        tuple(len(v) for v, _ in arrays),
        tuple(len(f) for _, f in arrays),
        records,
    )
    # the seconds go to the summary only: in the map they would change its content hash on every run
    rows = [
        {"a": r.a, "b": r.b, **r.stats, **{k: float(v) for k, v in result.timing.items()}}
        for r, result in zip(records, results, strict=True)
    ]
    coloured = fragments.map(
        lambda name, mesh: mesh.replace(
            vertex_scalars={**mesh.vertex_scalars, "depth_mm": overlap.depth(name)}
        )
    )
    return {
        "overlap": overlap,
        "summary": Table(tuple(rows), "overlap per fragment pair"),
        "fragments": coloured,
    }


def depth_colors(depth: np.ndarray, full_mm: float) -> np.ndarray:
    """(n, 3) uint8: light grey at depth 0 blending to red at ``full_mm`` and deeper."""
    t = np.clip(depth / max(full_mm, 1e-9), 0.0, 1.0)[:, None]
    grey, red = np.array([200.0, 200.0, 200.0]), np.array([220.0, 20.0, 20.0])
    return np.round(grey + t * (red - grey)).astype(np.uint8)


class ExportOverlapParams(Params):
    full_red_mm: float = param(1.0, "Depth drawn fully red in the PLY files", unit="mm", gt=0.0)


@node(
    "io.export_overlap",
    version=2,
    inputs={"overlap": OverlapMap, "fragments": Fragments, "summary": Table | None},
    outputs={"files": Files},
    params=ExportOverlapParams,
)
def export_overlap(
    *, overlap: OverlapMap, fragments: Fragments, summary: Table | None, params: ExportOverlapParams
) -> dict:
    """metrics.json (per fragment and pair: counts, volume, depth; the detection's seconds per
    stage when its ``summary`` is given) + <fragment>_overlap.ply."""
    from bonegraph.io.meshes import ply_bytes

    metrics = {"pairs": {f"{item.a}|{item.b}": dict(item.stats) for item in overlap.pairs}}
    if summary is not None:
        stages = ("search_s", "penetration_s", "regions_s", "zone_s")
        metrics["timing"] = {key: float(sum(row.get(key, 0.0) for row in summary.rows)) for key in stages}
    per_fragment = {}
    files = {}
    for name, mesh in fragments.items():
        depth = overlap.depth(name)
        per_fragment[name] = {
            "faces": mesh.n_faces,
            "penetrating_vertices": int(np.count_nonzero(depth > 0)),
            "max_depth_mm": float(depth.max(initial=0.0)),
        }
        files[f"{name}_overlap.ply"] = ply_bytes(
            mesh.vertices, mesh.faces, {"depth_mm": depth}, depth_colors(depth, params.full_red_mm)
        )
    metrics["fragments"] = per_fragment
    files["metrics.json"] = (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode()
    return {"files": Files(files)}
