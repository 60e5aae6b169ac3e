"""bench_detect.py — overlap detection speed vs libigl on a realistic fractured femur pair.

Input (built once per size and kept in bench/results/detect_inputs/): the LHDL femur refined
to a uniform edge length (manifold3d), cut by an oblique (35 deg) rough surface (smooth
waves ~1 mm plus per-vertex noise at the edge length) into two closed parts, the distal part
tilted 2 deg, pushed 0.5 mm into the proximal one along the cut normal and slid 0.5 mm along
the cut (a reduction error). Sizes: ~50k, ~250k, ~1M faces per
fragment.

Timed (median of 3 after a warm-up that loads the numba caches):
- ours: exact intersecting-face search (broadphase + Devillers–Guigue) and the full
  ``detect_pair_overlap`` (search + penetration depth + regions + fracture zone);
- libigl ``igl.predicates.find_intersections`` (AABB + exact predicates) on the same arrays.
The face sets of both are compared; reading both fragments as binary STL (``io.meshes.read_stl``)
is timed too. Writes bench/results/detect.json.

Run: ``.venv/bin/python bench/bench_detect.py [--sizes 50000 250000 1000000] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
FEMUR = ROOT.parent / "shared" / "data" / "staple_lhdl_ct_bones" / "femur_r.stl"


def _rough_halfspace(centre, normal, half_width, depth, spacing, seed):
    """Closed heightfield block: top = rough surface through ``centre`` normal to ``normal``."""
    rng = np.random.default_rng(seed)
    n = int(np.ceil(2 * half_width / spacing)) + 1
    s = np.linspace(-half_width, half_width, n)
    x, y = np.meshgrid(s, s, indexing="ij")
    phases = rng.uniform(0, 2 * np.pi, 4)
    height = (
        0.6 * np.sin(x / 4.0 + phases[0]) * np.cos(y / 5.0 + phases[1])
        + 0.4 * np.sin(x / 1.7 + y / 2.3 + phases[2])
        + 0.25 * np.cos(y / 1.1 + phases[3])
        + 0.25 * np.sin(x / 0.35) * np.sin(y / 0.4)
        + rng.normal(0.0, 0.12 * spacing, x.shape)
    )
    top = np.column_stack([x.ravel(), y.ravel(), height.ravel()])
    bottom = np.array(
        [
            [-half_width, -half_width, -depth],
            [half_width, -half_width, -depth],
            [half_width, half_width, -depth],
            [-half_width, half_width, -depth],
        ]
    )
    grid = np.arange(n * n).reshape(n, n)
    a, b, c, d = grid[:-1, :-1].ravel(), grid[1:, :-1].ravel(), grid[1:, 1:].ravel(), grid[:-1, 1:].ravel()
    faces = [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
    corner = n * n + np.arange(4)
    # four walls: each boundary row of the top fanned to its two bottom corners
    rims = [grid[:, 0], grid[-1, :], grid[::-1, -1], grid[0, ::-1]]
    for side, rim in enumerate(rims):
        c0, c1 = corner[side], corner[(side + 1) % 4]
        faces.append(np.column_stack([rim[1:], rim[:-1], np.full(n - 1, c0)]))
        faces.append(np.column_stack([rim[-1:], np.array([c0]), np.array([c1])]))
    faces.append(np.array([[corner[0], corner[2], corner[1]], [corner[0], corner[3], corner[2]]]))
    frame = _frame(normal)
    return centre + np.vstack([top, bottom]) @ frame, np.vstack(faces)


def _frame(normal):
    """(3, 3) rows: x, y, z axes of a frame whose z is ``normal``."""
    z = normal / np.linalg.norm(normal)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])


def _cutter(centre, normal, spacing, seed):
    """Rough cut surface over the bone's cross-section, a plane 3 mm below it further out."""
    import manifold3d

    rough = _manifold(*_rough_halfspace(centre, normal, 60.0, 300.0, spacing, seed))
    slab = manifold3d.Manifold.cube([800.0, 800.0, 400.0], center=True).translate([0.0, 0.0, -203.0])
    frame = _frame(normal)
    matrix = np.column_stack([frame.T, centre])  # (3, 4): local -> world
    return rough + slab.transform(matrix)


def _manifold(vertices, faces):
    import manifold3d

    mesh = manifold3d.Mesh(
        np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32)
    )
    return manifold3d.Manifold(mesh)


def _arrays(manifold):
    mesh = manifold.to_mesh()
    return np.asarray(mesh.vert_properties[:, :3], dtype=np.float64), np.asarray(
        mesh.tri_verts, dtype=np.int32
    )


def _area_median_point(vertices, faces, normal):
    """Point on the surface's area-weighted median level along ``normal`` (centre of that ring)."""
    triangles = vertices[faces]
    centroids = triangles.mean(axis=1)
    areas = 0.5 * np.linalg.norm(
        np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1
    )
    level = centroids @ normal
    order = np.argsort(level)
    median = level[order][np.searchsorted(np.cumsum(areas[order]), 0.5 * areas.sum())]
    ring = np.abs(level - median) < 2.0
    return centroids[ring].mean(axis=0)


def fractured_femur_pair(
    faces_per_fragment: int, push_mm: float = 0.5, seed: int = 0, angle_deg: float = 35.0
):
    """Two closed parts of the femur refined to ``faces_per_fragment`` each (``fractured_bone_pair``)."""
    return fractured_bone_pair(FEMUR, faces_per_fragment, push_mm, seed, angle_deg)


def _bone_solid(bone: Path, faces_per_fragment: int | None, shell: int | None):
    """(vertices, faces, manifold, edge mm) of the bone in ``bone`` (STL), its ``shell``-th closed shell
    alone unless None, refined to ~2 * ``faces_per_fragment`` faces unless None."""
    from bonegraph.geometry.mesh.hole_filling import median_edge_length
    from bonegraph.geometry.mesh.topology import surface_area
    from bonegraph.io.meshes import read_stl

    vertices, faces = read_stl(bone)
    if shell is not None:
        from bonegraph.geometry.mesh.cleaning import submesh
        from bonegraph.geometry.mesh.topology import connected_components

        vertices, faces, _ = submesh(vertices, faces, connected_components(faces, len(vertices))[1] == shell)
    if faces_per_fragment is None:
        return vertices, faces, _manifold(vertices, faces), median_edge_length(vertices, faces)
    edge = float(np.sqrt(surface_area(vertices, faces) / (2 * faces_per_fragment) * 4 / np.sqrt(3)))
    for _ in range(4):  # refine_to_length overshoots: correct the length until within 5 %
        bone_solid = _manifold(vertices, faces).refine_to_length(edge)
        ratio = bone_solid.num_tri() / (2 * faces_per_fragment)
        if abs(ratio - 1) < 0.05:
            break
        edge *= np.sqrt(ratio)
    return vertices, faces, bone_solid, edge


def _cut_normal(angle_deg: float) -> np.ndarray:
    return np.array([np.sin(np.radians(angle_deg)), 0.0, np.cos(np.radians(angle_deg))])


def cut_bone(bone: Path, faces_per_fragment: int | None = None, seed: int = 0, angle_deg: float = 35.0,
             shell: int | None = None):
    """The bone in ``bone`` (STL) cut by the rough surface of ``fractured_bone_pair`` into two closed
    parts, in place. Returns (va, fa, vb, fb, centre (3,) mm, normal (3,)) of the cut."""
    vertices, faces, bone_solid, edge = _bone_solid(bone, faces_per_fragment, shell)
    normal = _cut_normal(angle_deg)
    centre = _area_median_point(vertices, faces, normal)
    cutter = _cutter(centre, normal, edge, seed)
    va, fa = _arrays(bone_solid ^ cutter)
    vb, fb = _arrays(bone_solid - cutter)
    return va, fa, vb, fb, centre, normal


def cut_bone_pieces(bone: Path, offsets_mm, angles_deg, seed: int = 0, shell: int | None = None):
    """The bone in ``bone`` (STL, own resolution) cut by len(``offsets_mm``) rough surfaces into that many
    plus one closed pieces, in place: cut k passes ``offsets_mm[k]`` (ascending) along the long axis from
    the bone's area-median level, its normal tilted ``angles_deg[k]`` from it, roughness seeded
    ``seed + k``. Returns the pieces [(V, F), ...] from the lowest up."""
    vertices, faces, rest, edge = _bone_solid(bone, None, shell)
    centre = _area_median_point(vertices, faces, _cut_normal(0.0))
    pieces = []
    for k, (offset, angle) in enumerate(zip(offsets_mm, angles_deg, strict=True)):
        cutter = _cutter(centre + [0.0, 0.0, offset], _cut_normal(angle), edge, seed + k)
        pieces.append(_arrays(rest ^ cutter))
        rest = rest - cutter
    return [*pieces, _arrays(rest)]


def fractured_bone_pair(
    bone: Path,
    faces_per_fragment: int | None = None,
    push_mm: float = 0.5,
    seed: int = 0,
    angle_deg: float = 35.0,
    shell: int | None = None,
    tilt_deg: float = 2.0,
):
    """Two closed parts of the bone surface in ``bone`` (STL), interpenetrating by ``push_mm``
    across a rough cut; ``faces_per_fragment`` None keeps the bone's own triangles (the cut's
    roughness then follows its median edge); ``shell`` k cuts only the file's k-th closed shell
    (one hip bone of a pelvis), None all of them (a tibia with its fibula); ``tilt_deg`` the
    reduction error's tilt about an in-cut axis.

    Returns (va, fa, vb, fb) float64 mm / int32, cached as .npz under bench/results.
    """
    size = "native" if faces_per_fragment is None else str(faces_per_fragment)
    tag = f"{size}_{push_mm}_{seed}" + ("" if angle_deg == 35.0 else f"_{angle_deg:g}deg")
    tag += ("" if shell is None else f"_shell{shell}") + ("" if tilt_deg == 2.0 else f"_tilt{tilt_deg:g}")
    stem = "femur" if bone == FEMUR else bone.stem
    cache = RESULTS / "detect_inputs" / f"{stem}_{tag}.npz"
    if cache.is_file():
        with np.load(cache) as z:
            return z["va"], z["fa"], z["vb"], z["fb"]
    va, fa, vb, fb, centre, normal = cut_bone(bone, faces_per_fragment, seed, angle_deg, shell)
    # reduction error: tilted about an in-cut axis, pushed in along the normal and slid
    # 0.5 mm along the cut, so the rough fracture surfaces cross each other, not only at the rim
    frame = _frame(normal)
    angle = np.radians(tilt_deg)
    tilt = (
        frame.T
        @ np.array(
            [[np.cos(angle), 0.0, np.sin(angle)], [0.0, 1.0, 0.0], [-np.sin(angle), 0.0, np.cos(angle)]]
        )
        @ frame
    )
    vb = (vb - centre) @ tilt.T + centre - push_mm * normal + 0.5 * frame[0]
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, va=va, fa=fa, vb=vb, fb=fb)
    return va, fa, vb, fb


def median_time(function, repeat: int):
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def bench_size(target: int, repeat: int, angle_deg: float) -> dict:
    import igl
    import igl.predicates

    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.geometry.overlap.intersections import intersecting_faces
    from bonegraph.geometry.overlap.overlap_regions import detect_pair_overlap
    from bonegraph.geometry.spatial.broadphase import candidate_pairs
    from bonegraph.io.meshes import read_stl

    va, fa, vb, fb = fractured_femur_pair(target, angle_deg=angle_deg)
    fa64, fb64 = fa.astype(np.int64), fb.astype(np.int64)
    stl = [RESULTS / "detect_inputs" / f"femur_{target}_{angle_deg:g}deg_{side}.stl" for side in "ab"]
    for path, (v, f) in zip(stl, ((va, fa), (vb, fb)), strict=True):
        if not path.is_file():
            path.write_bytes(write_binary_stl(v, f))
    load_s, _ = median_time(lambda: [read_stl(path) for path in stl], repeat)
    intersecting_faces(va, fa, vb, fb)  # warm-up: numba caches, page cache
    broad = candidate_pairs(va, fa, vb, fb)
    search_s, ours = median_time(lambda: intersecting_faces(va, fa, vb, fb, with_segments=False), repeat)
    full_s, overlap = median_time(lambda: detect_pair_overlap(va, fa, vb, fb), repeat)
    igl.predicates.find_intersections(va, fa64, vb, fb64)
    igl_s, (_, igl_pairs, _) = median_time(
        lambda: igl.predicates.find_intersections(va, fa64, vb, fb64), repeat
    )
    same_a = np.array_equal(ours.faces_a, np.unique(igl_pairs[:, 0]))
    same_b = np.array_equal(ours.faces_b, np.unique(igl_pairs[:, 1]))
    same_pairs = len(ours.pairs) == len(igl_pairs) and np.array_equal(
        ours.pairs, igl_pairs[np.lexsort((igl_pairs[:, 1], igl_pairs[:, 0]))]
    )
    return {
        "faces_a": len(fa),
        "faces_b": len(fb),
        "load_two_stl_s": load_s,
        "ibb_face_share": (broad.faces_in_box_a + broad.faces_in_box_b) / (len(fa) + len(fb)),
        "candidates": ours.candidates,
        "intersecting_pairs": len(ours.pairs),
        "intersecting_faces_a": len(ours.faces_a),
        "intersecting_faces_b": len(ours.faces_b),
        "regions": overlap.n_regions,
        "overlap_volume_mm3": overlap.overlap_volume_mm3,
        "search_s": search_s,
        "full_s": full_s,
        "full_timing": overlap.timing,
        "igl_find_intersections_s": igl_s,
        "igl_over_ours_search": igl_s / search_s,
        "identical_face_sets": bool(same_a and same_b),
        "identical_pairs": bool(same_pairs),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50_000, 250_000, 1_000_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--angle", type=float, default=35.0, help="cut obliquity vs the femur axis, deg")
    args = parser.parse_args()
    rows = []
    for target in args.sizes:
        row = bench_size(target, args.repeat, args.angle)
        rows.append(row)
        print(
            f"{row['faces_a']:>8}+{row['faces_b']:<8} cand {row['candidates']:>8}"
            f" hits {row['intersecting_pairs']:>6} in IBB {100 * row['ibb_face_share']:.0f}%"
            f"  search {row['search_s']:.3f}s  igl {row['igl_find_intersections_s']:.3f}s"
            f"  igl/ours {row['igl_over_ours_search']:.2f}x  full {row['full_s']:.3f}s"
            f"  identical {row['identical_face_sets']}/{row['identical_pairs']}"
            f"  load {row['load_two_stl_s']:.3f}s",
            flush=True,
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak_mb:.0f} MB")
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {"python": sys.version.split()[0], "angle_deg": args.angle, "peak_rss_mb": peak_mb, "sizes": rows}
    name = "detect.json" if args.angle == 35.0 else f"detect_{args.angle:g}deg.json"
    (RESULTS / name).write_text(json.dumps(out, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
