"""mesh cleaning on synthetic defects with known answers, and on real closed bones."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh import topology
from bonegraph.geometry.mesh.cleaning import clean_mesh, submesh
from bonegraph.geometry.mesh.internal_shells import enclosed_components
from bonegraph.io.meshes import read_stl


def sphere(radius=10.0, centre=(0.0, 0.0, 0.0), level=3):
    s = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces)


def join(*meshes):
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(vertices), np.vstack(faces)


def assert_closed_outward(vertices, faces):
    report = topology.mesh_report(vertices, faces)
    assert report["watertight"] and report["consistently_oriented"]
    assert report["nonmanifold_edges"] == 0 and report["nonmanifold_vertices"] == 0
    assert report["volume_mm3"] > 0
    return report


def test_duplicated_unwelded_shell_is_merged_away():
    v, f = sphere()
    vertices, faces = join((v, f), (v + 1e-4, f))
    out_v, out_f, report = clean_mesh(vertices, faces, merge_tolerance_mm=0.001)
    assert report["merged_vertices"] == len(v)
    assert report["duplicate_faces"] == len(f)
    assert len(out_f) == len(f)
    assert_closed_outward(out_v, out_f)


def test_internal_sphere_inside_sphere_is_removed_but_touching_fragment_kept():
    outer = sphere(20.0)
    cavity = sphere(5.0, centre=(3.0, 0.0, 0.0), level=2)
    fragment = sphere(4.0, centre=(19.0, 0.0, 0.0), level=2)  # half in, half out: interpenetrates
    vertices, faces = join(outer, (cavity[0], cavity[1][:, ::-1]), fragment)
    out_v, out_f, report = clean_mesh(vertices, faces)
    assert report["internal_shells_removed"] == 1
    assert report["internal_shell_volume_mm3"] == pytest.approx(topology.signed_volume(*cavity))
    assert report["components_out"] == 2
    assert len(out_f) == len(outer[1]) + len(fragment[1])
    assert_closed_outward(out_v, out_f)


def test_enclosed_components_by_label():
    vertices, faces = join(sphere(20.0), sphere(5.0, level=1), sphere(3.0, centre=(50.0, 0, 0), level=1))
    _, labels = topology.connected_components(faces)
    assert enclosed_components(vertices, faces, labels).tolist() == [False, True, False]


def test_flipped_patch_and_inside_out_mesh_become_outward():
    v, f = sphere()
    bad = f[:, ::-1].copy()
    bad[:40] = f[:40]
    out_v, out_f, report = clean_mesh(v, bad)
    assert report["flipped_faces"] == len(f) - 40
    rep = assert_closed_outward(out_v, out_f)
    assert rep["volume_mm3"] == pytest.approx(topology.signed_volume(v, f))


def test_nonmanifold_fin_removed_and_specks_dropped():
    v, f = sphere()
    a, b = f[0, 0], f[0, 1]
    fin_v = np.vstack([v, [[30.0, 30.0, 30.0]]])
    fin_f = np.vstack([f, [[a, b, len(v)]]])
    speck = sphere(0.2, centre=(40.0, 0, 0), level=0)
    vertices, faces = join((fin_v, fin_f), speck)
    assert topology.edge_topology(faces).n_nonmanifold_edges == 1
    out_v, out_f, report = clean_mesh(vertices, faces)
    assert report["nonmanifold_edge_faces"] >= 1
    assert report["small_components_removed"] == 1
    assert topology.edge_topology(out_f).n_nonmanifold_edges == 0
    assert topology.connected_components(out_f)[0] == 1


def test_zero_area_face_removed():
    v, f = sphere()
    vertices = np.vstack([v, [[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]])
    faces = np.vstack([f, [[len(v), len(v) + 1, len(v) + 2]]])
    _, out_f, report = clean_mesh(vertices, faces, min_faces=1, min_volume_mm3=0.0)
    assert report["zero_area_faces"] == 1 and len(out_f) == len(f)


def cube(edge_mm, corner=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents=(edge_mm,) * 3)
    return np.asarray(box.vertices) + edge_mm / 2 + corner, np.asarray(box.faces)


def test_small_closed_solid_is_kept_by_volume_and_open_junk_by_face_count():
    """A closed 10 mm cube is 12 faces and 1000 mm³: kept at min_faces 20. Its open twin (the
    same cube less one side, 10 faces) has no volume to judge and goes by min_faces; a closed
    0.5 mm cube (0.125 mm³) goes by min_volume_mm3."""
    solid = cube(10.0)
    open_box = cube(10.0, (30.0, 0, 0))
    open_box = open_box[0], open_box[1][2:]
    speck = cube(0.5, (60.0, 0, 0))
    vertices, faces = join(solid, open_box, speck)
    out_v, out_f, report = clean_mesh(vertices, faces, min_faces=20, min_volume_mm3=1.0)
    assert report["small_components_removed"] == 2 and report["components_out"] == 1
    assert len(out_f) == 12
    assert assert_closed_outward(out_v, out_f)["volume_mm3"] == pytest.approx(1000.0)
    _, out_f, report = clean_mesh(vertices, faces, min_faces=10, min_volume_mm3=1.0)
    assert report["components_out"] == 2 and len(out_f) == 22  # the open box now has enough faces


def test_all_degenerate_faces_fail_naming_the_input():
    vertices = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    faces = np.array([[0, 1, 2], [1, 2, 3], [0, 2, 3], [0, 1, 3]])
    with pytest.raises(InputDataError, match=r"^flat_scan: all 4 faces are degenerate \(zero area\).*export it"):
        clean_mesh(vertices, faces, name="flat_scan")
    tiny = cube(1e-4)  # 0.1 µm: every face collapses when vertices within 1 µm are merged
    with pytest.raises(InputDataError, match=r"all 12 faces are degenerate \(zero area once vertices closer"):
        clean_mesh(*tiny, merge_tolerance_mm=0.001, name="tiny")


def test_submesh_keeps_vertex_order():
    v, f = sphere(level=1)
    keep = np.zeros(len(f), dtype=bool)
    keep[5:9] = True
    sub_v, sub_f, ids = submesh(v, f, keep)
    assert np.array_equal(sub_v[sub_f], v[f[keep]])
    assert np.all(np.diff(ids) > 0)


def test_bad_arrays_raise():
    v, f = sphere(level=1)
    with pytest.raises(InputDataError, match="outside"):
        clean_mesh(v, f + 1, name="frag")
    with pytest.raises(InputDataError, match="no faces"):
        clean_mesh(v, f[:0], name="frag")


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["pelvis_no_sacrum.stl", "talus_r.stl"])
def test_real_closed_bones_pass_unchanged(shared_data, name):
    vertices, faces = read_stl(shared_data / "staple_lhdl_ct_bones" / name)
    out_v, out_f, report = clean_mesh(vertices, faces)
    assert len(out_f) == len(faces) and report["flipped_faces"] == 0
    assert_closed_outward(out_v, out_f)
    assert topology.signed_volume(out_v, out_f) == pytest.approx(topology.signed_volume(vertices, faces))


@pytest.mark.shared_data
def test_real_fracture_specks_dropped_fragments_kept(shared_data):
    vertices, faces = read_stl(shared_data / "fracture_insights_tibial_pcl" / "stl" / "491142.stl")
    out_v, out_f, report = clean_mesh(vertices, faces)
    assert report["small_components_removed"] == 2 and report["internal_shells_removed"] == 0
    assert report["components_out"] == 4
    assert_closed_outward(out_v, out_f)
