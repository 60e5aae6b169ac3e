"""Mesh toolkit nodes on artefacts (synthetic defects) and the mesh_repair graph on real bones."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import trimesh
from bonegraph_nodes import io_export, io_mesh
from bonegraph_nodes import mesh as mesh_nodes

import bonegraph.scheduler
from bonegraph.artifacts import Fragments, Mesh, Record
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.errors import InputFileError, ParamError
from bonegraph.filehash import FileHashMemo, hash_input
from bonegraph.geometry.mesh import topology
from bonegraph.geometry.mesh.cleaning import submesh
from bonegraph.geometry.spatial.deviation import deviation
from bonegraph.io.meshes import read_mesh, read_stl
from bonegraph.params import validate_params

GRAPH = Path(__file__).parents[2] / "graphs" / "mesh_repair.json"


def run_node(function, **inputs):
    spec = function.node_spec
    values = inputs.pop("params", {})
    return function(**inputs, params=validate_params(spec.params, values, spec.type))


def sphere(radius=10.0, centre=(0.0, 0.0, 0.0), level=3):
    s = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces)


def dirty_mesh() -> Mesh:
    """A sphere with a hole, a flipped patch, an internal shell and a speck."""
    v, f = sphere(20.0)
    centre = v[f].mean(axis=1)
    f = f[np.linalg.norm(centre - [0, 0, 20.0], axis=1) > 3.0].copy()
    f[:30] = f[:30, ::-1]
    inner_v, inner_f = sphere(6.0, level=2)
    speck_v, speck_f = sphere(0.1, centre=(40.0, 0, 0), level=0)
    vertices = np.vstack([v, inner_v, speck_v])
    faces = np.vstack([f, inner_f + len(v), speck_f + len(v) + len(inner_v)])
    return Mesh(vertices, faces)


def test_load_fragments_folder_units_frame_and_shells(tmp_path):
    v, f = sphere(level=1)
    two_v = np.vstack([v, v + 50.0])
    two_f = np.vstack([f, f + len(v)])
    (tmp_path / "host and frag.stl").write_bytes(write_binary_stl(two_v, two_f))
    trimesh.Trimesh(v, f).export(tmp_path / "b.ply")
    (tmp_path / "README.md").write_text("not a mesh")
    path = hash_input(str(tmp_path), FileHashMemo(None))
    loaded = run_node(io_mesh.load_fragments, path=path, params={"units": "m", "frame": "RAS"})["fragments"]
    assert loaded.names == ("b", "host_and_frag")
    assert np.allclose(loaded["b"].vertices, v * [-1000.0, -1000.0, 1000.0])
    assert topology.signed_volume(loaded["b"].vertices, loaded["b"].faces) > 0  # RAS->LPS keeps winding
    split = run_node(io_mesh.load_fragments, path=path, params={"split_shells": True})["fragments"]
    assert split.names == ("b_0", "host_and_frag_0", "host_and_frag_1")
    assert np.allclose(split["host_and_frag_1"].vertices.min(axis=0), v.min(axis=0) + 50.0, atol=1e-5)
    single = hash_input(str(tmp_path / "b.ply"), FileHashMemo(None))
    assert run_node(io_mesh.load_mesh, path=single)["mesh"].n_faces == len(f)
    with pytest.raises(InputFileError, match="one file"):
        run_node(io_mesh.load_mesh, path=path)


def test_load_rejects_bad_file_with_one_line(tmp_path):
    (tmp_path / "bad.stl").write_bytes(b"x" * 80 + np.uint32(5).tobytes() + b"\0" * 10)
    path = hash_input(str(tmp_path / "bad.stl"), FileHashMemo(None))
    with pytest.raises(InputFileError, match="truncated binary STL"):
        run_node(io_mesh.load_fragments, path=path)


def test_inspect_flags_defects_and_self_intersections():
    a_v, a_f = sphere(10.0)
    b_v, b_f = sphere(5.0, centre=(9.0, 0, 0), level=2)
    crossing = Mesh(np.vstack([a_v, b_v]), np.vstack([a_f, b_f + len(a_v)]))
    fragments = Fragments.from_dict({"dirty": dirty_mesh(), "crossing": crossing})
    rows = {r["fragment"]: r for r in run_node(mesh_nodes.inspect, fragments=fragments)["report"].rows}
    assert rows["dirty"]["boundary_edges"] > 0 and not rows["dirty"]["watertight"]
    assert not rows["dirty"]["consistently_oriented"] and not rows["dirty"]["print_ready"]
    assert rows["dirty"]["components"] == 3
    assert rows["crossing"]["watertight"] and rows["crossing"]["self_intersecting_faces"] > 0
    assert rows["crossing"]["bbox_max_x_mm"] == pytest.approx(b_v[:, 0].max())
    assert rows["crossing"]["bbox_min_z_mm"] == pytest.approx(a_v[:, 2].min())


def test_clean_fill_smooth_make_a_dirty_mesh_print_ready():
    fragments = Fragments.from_dict({"dirty": dirty_mesh()})
    cleaned = run_node(mesh_nodes.clean, fragments=fragments)
    row = cleaned["report"].rows[0]
    assert row["internal_shells_removed"] == 1 and row["small_components_removed"] == 1
    assert row["flipped_faces"] == 30
    filled = run_node(mesh_nodes.fill_holes, fragments=cleaned["fragments"])
    assert filled["report"].rows[0]["holes_after"] == 0 and filled["report"].rows[0]["warning"] == ""
    smoothed = run_node(
        mesh_nodes.smooth_hc, fragments=filled["fragments"], mask=None, params={"iterations": 5}
    )
    out = smoothed["fragments"]["dirty"]
    report = topology.mesh_report(out.vertices, out.faces)
    assert report["watertight"] and report["consistently_oriented"] and report["nonmanifold_vertices"] == 0
    assert report["components"] == 1 and report["volume_mm3"] > 0
    assert abs(smoothed["deviation"].rows[0]["volume_change_pct"]) < 1e-6


def test_smooth_variants_share_interface_ports_and_respect_masks():
    specs = [
        f.node_spec for f in (mesh_nodes.smooth_laplacian, mesh_nodes.smooth_taubin, mesh_nodes.smooth_hc)
    ]
    assert {s.interface for s in specs} == {"mesh.smooth"}
    assert len({(tuple(s.inputs.items()), tuple(s.outputs.items())) for s in specs}) == 1
    v, f = sphere()
    noisy = v * (1 + np.random.default_rng(1).normal(0, 0.02, (len(v), 1)))
    top = np.flatnonzero(noisy[:, 2] > 2.0)
    scalar = (noisy[:, 0] > 0).astype(float)
    fragments = Fragments.from_dict({"a": Mesh(noisy, f, {"zone": scalar}), "b": Mesh(noisy, f)})
    for function in (mesh_nodes.smooth_laplacian, mesh_nodes.smooth_taubin, mesh_nodes.smooth_hc):
        result = run_node(function, fragments=fragments, mask=Record({"a": top.tolist()}))
        moved = np.linalg.norm(result["fragments"]["a"].vertices - noisy, axis=1) > 0
        assert moved.any() and set(np.flatnonzero(moved)) <= set(top.tolist())
        assert np.array_equal(result["fragments"]["b"].vertices, noisy)  # not in the mask: untouched
        assert np.array_equal(result["fragments"]["a"].vertex_scalars["zone"], scalar)
        rows = {r["fragment"]: r for r in result["deviation"].rows}
        assert rows["b"]["displacement_max_mm"] == 0.0 and rows["a"]["smoothed_vertices"] == len(top)
        by_scalar = run_node(
            function,
            fragments=Fragments.from_dict({"a": fragments["a"]}),
            mask=None,
            params={"mask_scalar": "zone", "max_displacement_mm": 0.05, "surface_deviation": True},
        )
        assert 0 < by_scalar["deviation"].rows[0]["hausdorff_mm"] <= 0.05 + 1e-6
        moved = np.linalg.norm(by_scalar["fragments"]["a"].vertices - noisy, axis=1)
        assert np.all(moved[scalar == 0] == 0) and moved.max() <= 0.05 + 1e-9
    with pytest.raises(ParamError, match="no vertex scalar"):
        run_node(mesh_nodes.smooth_hc, fragments=fragments, mask=None, params={"mask_scalar": "nope"})


def test_decimate_to_budget():
    v, f = sphere(level=4)
    fragments = Fragments.from_dict({"s": Mesh(v, f)})
    result = run_node(
        mesh_nodes.decimate, fragments=fragments, params={"target_faces": 1000, "surface_deviation": True}
    )
    out = result["fragments"]["s"]
    assert out.n_faces == 1000 and topology.is_watertight(out.faces)
    assert result["report"].rows[0]["hausdorff_mm"] < 0.5
    bounded = run_node(
        mesh_nodes.decimate, fragments=fragments, params={"max_error_mm": 0.05, "surface_deviation": True}
    )
    row = bounded["report"].rows[0]
    assert row["hausdorff_mm"] <= 0.05 and row["faces_out"] < len(f)


def test_exports_round_trip_and_warn_when_not_watertight():
    v, f = sphere(level=2)
    colors = np.tile(np.array([[255, 0, 0]], np.uint8), (len(v), 1))
    fragments = Fragments.from_dict(
        {"frag 1/a": Mesh(v, f, {"depth_mm": v[:, 0]}, colors), "open": Mesh(v, f[5:])}
    )
    stl = run_node(io_export.export_stl, fragments=fragments, params={"folder": "stl"})
    assert sorted(stl["files"].files) == ["stl/frag_1_a.stl", "stl/open.stl"]
    warnings = {r["fragment"]: r["warning"] for r in stl["report"].rows}
    assert warnings["frag 1/a"] == "" and "NOT watertight" in warnings["open"]
    buffer = stl["files"].files["stl/frag_1_a.stl"]
    vertices = np.frombuffer(buffer[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])["v"]
    assert np.allclose(vertices.reshape(-1, 3), v[f].reshape(-1, 3), atol=1e-5)
    ply = run_node(io_export.export_ply, fragments=fragments)["files"].files["frag_1_a.ply"]
    parsed = trimesh.load(io.BytesIO(ply), file_type="ply", process=False)
    assert np.allclose(parsed.vertices, v) and np.array_equal(parsed.visual.vertex_colors[:, :3], colors)
    threemf = run_node(io_export.export_3mf, fragments=fragments)["files"].files["fragments.3mf"]
    model = zipfile.ZipFile(io.BytesIO(threemf)).read("3D/3dmodel.model")
    ns = {"m": "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"}
    root = ElementTree.fromstring(model)
    objects = root.findall("m:resources/m:object", ns)
    assert [o.get("name") for o in objects] == ["frag 1/a", "open"]
    assert len(root.findall("m:build/m:item", ns)) == 2
    points = np.array([[float(p.get(k)) for k in "xyz"] for p in objects[0].iter(f"{{{ns['m']}}}vertex")])
    triangles = np.array(
        [[int(t.get(k)) for k in ("v1", "v2", "v3")] for t in objects[0].iter(f"{{{ns['m']}}}triangle")]
    )
    assert np.allclose(points, v, atol=1e-6) and np.array_equal(triangles, f)
    assert threemf == run_node(io_export.export_3mf, fragments=fragments)["files"].files["fragments.3mf"]


def check_repaired(out_dir: Path, inputs: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """The done-when of the mesh toolkit: closed, manifold, outward, volume < 1 %, Hausdorff < 0.5 mm."""
    for name, (in_v, in_f) in inputs.items():
        out_v, out_f = read_stl(out_dir / "stl" / f"{name}.stl")
        report = topology.mesh_report(out_v, out_f)
        assert report["watertight"] and report["nonmanifold_edges"] == 0, name
        assert report["nonmanifold_vertices"] == 0 and report["consistently_oriented"], name
        volume = topology.signed_volume(in_v, in_f)
        assert report["volume_mm3"] > 0 and abs(report["volume_mm3"] / volume - 1) < 0.01, name
        assert deviation(out_v, out_f, in_v, in_f).hausdorff_mm < 0.5, name


@pytest.mark.shared_data
def test_mesh_repair_graph_on_lhdl_bones(shared_data, tmp_path):
    folder = shared_data / "staple_lhdl_ct_bones"
    bonegraph.scheduler.run(
        GRAPH,
        inputs={"fragments": str(folder)},
        out=tmp_path / "out",
        executor="serial",
        cache_dir=tmp_path / "cache",
    )
    inputs = {p.stem: read_stl(p) for p in sorted(folder.glob("*.stl"))}
    check_repaired(tmp_path / "out", inputs)
    rows = json.loads((tmp_path / "out" / "inspection_after.json").read_text())["rows"]
    assert all(r["print_ready"] for r in rows) and len(rows) == 5


@pytest.mark.shared_data
def test_mesh_repair_graph_on_fracture_shells(shared_data, tmp_path):
    folder = shared_data / "fracture_insights_tibial_pcl" / "stl"
    bonegraph.scheduler.run(
        GRAPH,
        overrides={"load.split_shells": True},
        inputs={"fragments": str(folder)},
        out=tmp_path / "out",
        executor="serial",
        cache_dir=tmp_path / "cache",
    )
    inputs = {}
    for path in sorted(folder.glob("*.stl")):
        vertices, faces = read_mesh(path)[:2]
        count, labels = topology.connected_components(faces)
        for k in range(count):
            part_v, part_f, _ = submesh(vertices, faces, labels == k)
            if len(part_f) >= 20 and topology.signed_volume(part_v, part_f) >= 1.0:
                inputs[f"{path.stem}_{k}"] = (part_v, part_f)
    assert len(inputs) == 23  # 6 hosts + 17 fragments; the two 8-face specks of 491142 are dropped
    check_repaired(tmp_path / "out", inputs)
    written = sorted(p.stem for p in (tmp_path / "out" / "stl").glob("*.stl"))
    assert written == sorted(inputs)


@pytest.mark.parametrize("folder", ["../escaped", "stl/../../escaped", "a\\b"])
def test_export_folder_must_stay_inside_the_output(folder):
    v, f = sphere(level=1)
    with pytest.raises(ParamError, match="folder"):
        run_node(
            io_export.export_stl, fragments=Fragments.from_dict({"s": Mesh(v, f)}), params={"folder": folder}
        )


def test_fill_holes_warns_about_holes_it_leaves_open():
    fragments = Fragments.from_dict({"dirty": dirty_mesh()})
    result = run_node(mesh_nodes.fill_holes, fragments=fragments, params={"max_hole_edges": 3})
    row = result["report"].rows[0]
    assert not row["watertight"] and row["holes_after"] == 1
    assert row["warning"].startswith("not watertight: 1 holes left open")


@pytest.mark.parametrize("keep_extent", [True, False])
def test_smoothing_keeps_a_capped_bone_inside_its_input_box(keep_extent):
    """A cylinder with flat caps (a bone the scan's field of view cut): Taubin's inflating step
    pushes the cap rims beyond the cap planes unless ``keep_extent`` holds them in the input's box."""
    import manifold3d

    from overlap_cases import arrays

    v, f = arrays(manifold3d.Manifold.cylinder(20.0, 5.0, 5.0, 24).refine_to_length(1.0))
    noisy = v + np.random.default_rng(3).normal(0.0, 0.05, v.shape) * (np.abs(v[:, 2:3] - 10.0) < 9.0)
    fragments = Fragments.from_dict({"bone": Mesh(noisy, f)})
    out = run_node(mesh_nodes.smooth_taubin, fragments=fragments, mask=None,
                   params={"iterations": 10, "keep_extent": keep_extent})["fragments"]["bone"]
    z, (low, high) = out.vertices[:, 2], (noisy[:, 2].min(), noisy[:, 2].max())  # the caps: z = 0 and 20 mm
    if keep_extent:
        assert z.min() >= low and z.max() <= high
        assert np.all(out.vertices.min(axis=0) >= noisy.min(axis=0) - 1e-12)
        assert np.all(out.vertices.max(axis=0) <= noisy.max(axis=0) + 1e-12)
    else:
        assert z.min() < low - 0.01 or z.max() > high + 0.01
