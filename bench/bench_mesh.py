"""bench_mesh.py — mesh toolkit speed: our nodes vs the same PyMeshLab filters called directly.

Input, built in the run: the LHDL femur (70k faces) split once by PyMeshLab midpoint
subdivision (~282k faces, closed), written as binary STL; for hole filling the same mesh
with 40 small patches removed.

Timed (median of ``--repeat`` after one warm-up), each on arrays in and arrays out:
- load: our ``read_stl`` (np.fromfile + exact welding) vs trimesh, Open3D, PyMeshLab loaders;
- inspect: our ``mesh_report`` (linear-time incidence counts) vs PyMeshLab
  ``get_topological_measures``;
- clean: our ``clean_mesh`` vs the same PyMeshLab repair filters plus
  ``meshing_re_orient_faces_coherently`` (we also orient outward, drop specks and internal
  shells);
- fill_holes: our ``fill_holes`` (closed, patch subdivided, faired) vs the same two PyMeshLab
  filters (``meshing_close_holes`` + ``meshing_surface_subdivision_midpoint`` on the new
  faces); the filter's own ``refinehole`` is not timed: it took 42 s once on the 70k-face femur;
- smoothing, 10 iterations each: our sparse umbrella Laplacian / Taubin / HC vs PyMeshLab
  ``apply_coord_laplacian_smoothing`` (uniform weights), ``apply_coord_taubin_smoothing``
  and 10 calls of ``apply_coord_hc_laplacian_smoothing`` (it has no step count);
- decimation to 100k faces: our ``decimate`` vs ``meshing_decimation_quadric_edge_collapse``
  with the same parameters.
The "node" column runs the whole node function on a ``Fragments`` artefact (includes
validation, reports, and for smoothing the deviation measurement). PyMeshLab timings
include building the MeshSet from arrays and reading the result back, the same work our
wrappers do. Writes bench/results/mesh.json.

Run: ``.venv/bin/python bench/bench_mesh.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bonegraph_nodes import io_mesh
from bonegraph_nodes import mesh as mesh_nodes

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.backends import open3d, pymeshlab
from bonegraph.filehash import FileHashMemo, hash_input
from bonegraph.geometry.mesh import cleaning, convert, decimation, hole_filling, smoothing, topology
from bonegraph.io.meshes import read_stl
from bonegraph.params import validate_params

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
FEMUR = ROOT.parent / "shared" / "data" / "staple_lhdl_ct_bones" / "femur_r.stl"


def timed(function, repeat: int) -> float:
    """Median seconds over ``repeat`` calls after one warm-up."""
    function()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def node_call(function, params: dict | None = None, **inputs):
    spec = function.node_spec
    return lambda: function(**inputs, params=validate_params(spec.params, params or {}, spec.type))


def pymeshlab_run(vertices, faces, *filters):
    """MeshSet from arrays, the ``(name, kwargs)`` filters in order, arrays back."""

    def run():
        ms = pymeshlab().MeshSet()
        ms.add_mesh(pymeshlab().Mesh(vertex_matrix=vertices, face_matrix=faces))
        for name, kwargs in filters:
            getattr(ms, name)(**kwargs)
        return convert.current_arrays(ms)

    return run


def subdivided_femur() -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = read_stl(FEMUR)
    ms = convert.meshset(vertices, faces)
    ms.meshing_surface_subdivision_midpoint(iterations=1, threshold=pymeshlab().PureValue(0.0))
    return convert.current_arrays(ms)


def with_holes(vertices, faces, count: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Remove the faces within 1.5 mm of ``count`` spread vertices (small, separate holes)."""
    seeds = vertices[np.linspace(0, len(vertices) - 1, count).astype(int)]
    centres = vertices[faces].mean(axis=1)
    near = np.zeros(len(faces), dtype=bool)
    for seed in seeds:  # 40 seeds, each a vectorised distance test
        near |= np.linalg.norm(centres - seed, axis=1) < 1.5
    kept_v, kept_f, _ = cleaning.submesh(vertices, faces, ~near)
    return kept_v, kept_f


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    pml = pymeshlab()
    o3d = open3d()
    import trimesh

    vertices, faces = subdivided_femur()
    holed_v, holed_f = with_holes(vertices, faces)
    print(
        f"input: subdivided femur {len(faces)} faces, {len(vertices)} vertices; "
        f"holed copy {topology.boundary_loops(holed_f)[0]} holes"
    )
    fragments = Fragments.from_dict({"femur": Mesh(vertices, faces)})
    holed = Fragments.from_dict({"femur": Mesh(holed_v, holed_f)})
    rows = []

    def add(step, ours, node, peers: dict):
        row = {"step": step, "ours_s": timed(ours, args.repeat)}
        row["node_s"] = timed(node, args.repeat) if node else None
        for name, function in peers.items():
            row[f"{name}_s"] = timed(function, args.repeat)
        rows.append(row)
        print_row(row)

    with tempfile.TemporaryDirectory() as folder:
        stl = Path(folder) / "femur_282k.stl"
        stl.write_bytes(write_binary_stl(vertices, faces))
        path = hash_input(str(stl), FileHashMemo(None))

        def pymeshlab_load():
            ms = pml.MeshSet()
            ms.load_new_mesh(str(stl))
            return ms.current_mesh().face_number()

        add(
            "load (binary STL)",
            lambda: read_stl(stl),
            node_call(io_mesh.load_mesh, path=path),
            {
                "pymeshlab": pymeshlab_load,
                "trimesh": lambda: trimesh.load(stl),
                "open3d": lambda: o3d.io.read_triangle_mesh(str(stl)),
            },
        )

    def pymeshlab_topology():
        ms = pml.MeshSet()
        ms.add_mesh(pml.Mesh(vertex_matrix=vertices, face_matrix=faces))
        return ms.get_topological_measures()

    add(
        "inspect (topology)",
        lambda: topology.mesh_report(vertices, faces),
        node_call(mesh_nodes.inspect, {"self_intersections": False}, fragments=fragments),
        {"pymeshlab": pymeshlab_topology},
    )
    repair = [
        ("meshing_remove_duplicate_vertices", {}),
        ("meshing_remove_duplicate_faces", {}),
        ("meshing_remove_null_faces", {}),
        ("meshing_repair_non_manifold_edges", {"method": "Remove Faces"}),
        ("meshing_repair_non_manifold_vertices", {"vertdispratio": 0.0}),
        ("meshing_remove_unreferenced_vertices", {}),
        ("meshing_re_orient_faces_coherently", {}),
    ]
    add(
        "clean",
        lambda: cleaning.clean_mesh(vertices, faces),
        node_call(mesh_nodes.clean, fragments=fragments),
        {"pymeshlab": pymeshlab_run(vertices, faces, *repair)},
    )
    edge = hole_filling.median_edge_length(holed_v, holed_f)
    add(
        "fill_holes",
        lambda: hole_filling.fill_holes(holed_v, holed_f),
        node_call(mesh_nodes.fill_holes, fragments=holed),
        {
            "pymeshlab": pymeshlab_run(
                holed_v,
                holed_f,
                ("meshing_close_holes", {"maxholesize": 1000, "refinehole": False, "newfaceselected": True}),
                (
                    "meshing_surface_subdivision_midpoint",
                    {"iterations": 8, "threshold": pml.PureValue(1.5 * edge), "selected": True},
                ),
            ),
        },
    )
    peers = {
        "laplacian": [("apply_coord_laplacian_smoothing", {"stepsmoothnum": 10, "cotangentweight": False})],
        "taubin": [("apply_coord_taubin_smoothing", {"stepsmoothnum": 10})],
        "hc": [("apply_coord_hc_laplacian_smoothing", {})] * 10,
    }
    nodes = {
        "laplacian": mesh_nodes.smooth_laplacian,
        "taubin": mesh_nodes.smooth_taubin,
        "hc": mesh_nodes.smooth_hc,
    }
    for variant, function in smoothing.SMOOTHERS.items():
        add(
            f"smooth.{variant} x10",
            lambda f=function: f(vertices, faces, 10),
            node_call(nodes[variant], {"iterations": 10}, fragments=fragments, mask=None),
            {"pymeshlab": pymeshlab_run(vertices, faces, *peers[variant])},
        )
    quadric = {
        "targetfacenum": 100000,
        "qualitythr": 0.3,
        "preserveboundary": True,
        "preservenormal": True,
        "preservetopology": True,
        "optimalplacement": True,
        "planarquadric": True,
        "autoclean": True,
    }
    add(
        "decimate to 100k",
        lambda: decimation.decimate(vertices, faces, 100000),
        node_call(mesh_nodes.decimate, {"target_faces": 100000}, fragments=fragments),
        {"pymeshlab": pymeshlab_run(vertices, faces, ("meshing_decimation_quadric_edge_collapse", quadric))},
    )
    RESULTS.mkdir(parents=True, exist_ok=True)
    document = {"faces": len(faces), "vertices": len(vertices), "repeat": args.repeat, "rows": rows}
    (RESULTS / "mesh.json").write_text(json.dumps(document, indent=2) + "\n")
    print(f"wrote {RESULTS / 'mesh.json'}")


def print_row(row: dict) -> None:
    peers = {k[:-2]: v for k, v in row.items() if k.endswith("_s") and k not in ("ours_s", "node_s")}
    text = f"{row['step']:<22} ours {row['ours_s']:7.3f} s"
    if row["node_s"] is not None:
        text += f"  node {row['node_s']:7.3f} s"
    for name, seconds in peers.items():
        text += f"  {name} {seconds:7.3f} s (ours/{name} {row['ours_s'] / seconds:5.2f}x"
        if row["node_s"] is not None:
            text += f", node/{name} {row['node_s'] / seconds:5.2f}x"
        text += ")"
    print(text, flush=True)


if __name__ == "__main__":
    main()
