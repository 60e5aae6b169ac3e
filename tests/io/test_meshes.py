"""Mesh readers/writers: round trips against trimesh, welding, and one-line errors on bad files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.errors import InputFileError
from bonegraph.geometry.mesh import topology
from bonegraph.io import meshes


@pytest.fixture
def sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=7.0)


def test_binary_stl_welds_to_closed_mesh(tmp_path, sphere):
    path = tmp_path / "s.stl"
    path.write_bytes(write_binary_stl(sphere.vertices, sphere.faces))
    vertices, faces = meshes.read_stl(path)
    assert vertices.dtype == np.float64 and faces.dtype == np.int32
    assert len(vertices) == len(sphere.vertices) and len(faces) == len(sphere.faces)
    assert topology.is_watertight(faces)
    assert np.allclose(np.sort(vertices, axis=0), np.sort(sphere.vertices, axis=0), atol=1e-5)
    assert topology.signed_volume(vertices, faces) == pytest.approx(sphere.volume, rel=1e-5)


def test_negative_zero_welds_with_zero(tmp_path):
    corners = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [-0.0, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    vertices, faces = meshes.weld_corners(corners)
    assert len(vertices) == 4
    assert faces[0, 0] == faces[1, 0]


def test_ascii_stl_and_other_formats_match_trimesh(tmp_path, sphere):
    (tmp_path / "a.stl").write_text(trimesh.exchange.stl.export_stl_ascii(sphere))
    vertices, faces = meshes.read_stl(tmp_path / "a.stl")
    assert len(vertices) == len(sphere.vertices) and topology.is_watertight(faces)
    for suffix in ("ply", "obj", "off"):
        path = tmp_path / f"s.{suffix}"
        sphere.export(path)
        got = meshes.read_mesh(path)
        assert np.allclose(got.vertices, sphere.vertices), suffix
        assert np.array_equal(got.faces, sphere.faces), suffix
    sphere.export(tmp_path / "t.ply", encoding="ascii")
    assert np.array_equal(meshes.read_mesh(tmp_path / "t.ply").faces, sphere.faces)


def test_polygons_are_fan_triangulated(tmp_path):
    (tmp_path / "q.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 2 0\nf 1/1 2/2 3/3 4/4\nf -1 -2 3\n"
    )
    got = meshes.read_mesh(tmp_path / "q.obj")
    assert got.faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 3, 2]]
    (tmp_path / "q.off").write_text("OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 2 0\n4 0 1 2 3\n3 4 3 2\n")
    assert meshes.read_mesh(tmp_path / "q.off").faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 3, 2]]


def test_ply_writer_keeps_colours_and_scalars(tmp_path, sphere):
    depth = np.linspace(0, 1, len(sphere.vertices))
    colors = np.tile(np.array([[10, 200, 30]], np.uint8), (len(sphere.vertices), 1))
    path = tmp_path / "c.ply"
    path.write_bytes(meshes.ply_bytes(sphere.vertices, sphere.faces, {"depth_mm": depth}, colors))
    got = meshes.read_mesh(path)
    assert np.array_equal(got.vertices, sphere.vertices) and np.array_equal(got.faces, sphere.faces)
    assert np.array_equal(got.vertex_scalars["depth_mm"], depth)
    assert np.array_equal(got.vertex_colors, colors)
    other = trimesh.load(path, process=False)
    assert np.allclose(other.vertices, sphere.vertices) and np.array_equal(other.faces, sphere.faces)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.stl", b"", "empty"),
        ("short.stl", b"abc", "not an STL"),
        ("zero.stl", b"x" * 80 + b"\0\0\0\0", "0 triangles"),
        ("cut.stl", b"x" * 80 + np.uint32(10).tobytes() + b"\0" * 120, "truncated binary STL"),
        (
            "nan.stl",
            b"solid a\nfacet normal 0 0 0\nouter loop\nvertex nan 0 0\nvertex 1 0 0\n"
            b"vertex 0 1 0\nendloop\nendfacet\nendsolid a\n",
            "NaN",
        ),
        (
            "junk.stl",
            b"solid a\nfacet normal 0 0 0\nouter loop\nvertex 0 zz 0\nvertex 1 0 0\n"
            b"vertex 0 1 0\nendloop\nendfacet\nendsolid a\n",
            "non-numeric",
        ),
        ("noface.stl", b"solid a\nendsolid a\n", "0 triangles"),
        ("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "only 3 exist"),
        ("none.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "0 faces"),
        ("garbage.ply", b"\x00\x01garbage", "not a PLY"),
        (
            "cut.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            b"end_header\n" + b"\0" * 20,
            "truncated PLY",
        ),
        ("cut.off", b"OFF\n3 1\n0 0 0\n", "truncated OFF"),
        ("bad.off", b"OFF\nthree one\n0 0 0\n", "OFF header"),
        ("mesh.xyz", b"1 2 3", "unsupported"),
    ],
)
def test_bad_files_raise_one_line_input_file_error(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputFileError, match=message) as info:
        meshes.read_mesh(path)
    assert "\n" not in str(info.value) and name in str(info.value)


def test_missing_and_oversized_files(tmp_path, sphere):
    with pytest.raises(InputFileError, match="no such mesh file"):
        meshes.read_mesh(tmp_path / "gone.stl")
    path = tmp_path / "big.stl"
    path.write_bytes(write_binary_stl(sphere.vertices, sphere.faces))
    with pytest.raises(InputFileError, match="limit"):
        meshes.read_stl(path, max_bytes=1000)


@pytest.mark.shared_data
def test_real_stl_matches_readme_counts(shared_data):
    vertices, faces = meshes.read_stl(shared_data / "staple_lhdl_ct_bones" / "tibia_r.stl")
    assert len(faces) == 77514
    report = topology.mesh_report(vertices, faces)
    assert report["watertight"] and report["components"] == 2 and report["nonmanifold_vertices"] == 0
    assert report["volume_mm3"] == pytest.approx(409651, rel=1e-4)
    vertices, faces = meshes.read_stl(shared_data / "fracture_insights_tibial_pcl" / "stl" / "466654.stl")
    count, labels = topology.connected_components(faces)
    assert count == 8 and np.bincount(labels).tolist() == [12446, 2578, 2486, 1236, 938, 768, 746, 508]
