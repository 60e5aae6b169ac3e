"""A mesh as print software reads it, on cases with a known answer: two vertices 1e-9 mm apart,
a zero-area sliver, two shells, a speck, a hole that no weld closes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.artifacts.stl import binary_stl_corners, write_binary_stl
from bonegraph.geometry.mesh.readback import as_read, printable_shells, read_problems
from bonegraph.io.meshes import weld_corners


def cube(edge=10.0, corner=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents=(edge,) * 3)
    return np.asarray(box.vertices) + edge / 2 + np.asarray(corner), np.asarray(box.faces)


def test_two_vertices_1e_9_mm_apart_weld_into_one_and_their_two_facets_go():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    v, f = np.asarray(sphere.vertices).copy(), np.asarray(sphere.faces)
    i, j = f[0, 0], f[0, 1]
    v[j] = v[i] * (1 + 1e-10)  # 1e-9 mm away: closed by index, but float32 cannot tell the two apart
    assert read_problems(v, f) == ["2 zero-area facets"]  # closed and manifold by index
    welded = as_read(v, f)
    assert len(welded[0]) == len(v) - 1 and read_problems(*welded)[0] == "2 zero-area facets"
    (part,), notes = printable_shells("sphere", v, f, 1.0)
    assert part[0] == "sphere" and len(part[2]) == len(f) - 2
    assert read_problems(part[1], part[2]) == [] and notes["problems"] == []
    assert notes["repaired"]["collapsed_facets"] == 2


def test_a_zero_area_sliver_on_an_edge_is_collapsed_back_to_the_cube():
    v, f = cube()
    a, b, c = f[0]
    d = next(face[(list(face).index(a) + 1) % 3] for face in f[1:] if a in face and b in face)
    m = len(v)
    v = np.vstack([v, (v[a] + v[b]) / 2])  # on the edge a-b: the sliver (b, m, a) has no area
    f = np.vstack([f[1:], [[a, m, c], [m, b, c], [b, m, a]]])
    assert d is not None and read_problems(v, f) == ["1 zero-area facets"]
    (part,), notes = printable_shells("cube", v, f, 1.0)
    assert len(part[2]) == 12 and read_problems(part[1], part[2]) == []
    assert trimesh.Trimesh(part[1], part[2]).volume == pytest.approx(1000.0)
    assert notes["repaired"]["problems"] == ["1 zero-area facets"]


def test_two_shells_become_two_named_parts_and_a_speck_is_dropped():
    big, other, speck = cube(10.0), cube(5.0, (20, 0, 0)), cube(0.1, (40, 0, 0))
    v = np.vstack([big[0], other[0], speck[0]])
    f = np.vstack([big[1], other[1] + 8, speck[1] + 16])
    parts, notes = printable_shells("frag", v, f, 1.0)
    assert [name for name, _, _ in parts] == ["frag", "frag_2"]
    assert [round(trimesh.Trimesh(p[1], p[2]).volume) for p in parts] == [1000, 125]
    assert notes["dropped_mm3"] == [pytest.approx(0.001, rel=1e-3)] and notes["repaired"] == {}


def test_a_hole_no_weld_closes_is_a_problem_naming_the_part():
    v, f = cube()
    parts, notes = printable_shells("lid_off", v, f[2:], 1.0)
    assert notes["problems"] and notes["problems"][0].startswith("lid_off: print software reads its float32 STL")
    assert "open edges" in notes["problems"][0]


def test_an_stl_reads_back_as_its_float32_weld():
    v, f = cube()
    data = write_binary_stl(v, f)
    back = weld_corners(binary_stl_corners(data))
    assert [a.tolist() for a in back] == [a.tolist() for a in as_read(v, f)]


def test_two_solids_welded_along_an_edge_are_cut_apart_there_and_closed_again():
    import manifold3d

    def refined_cube(corner):
        solid = manifold3d.Manifold.cube((10.0, 10.0, 10.0)).translate(corner).refine_to_length(1.0).to_mesh64()
        return np.asarray(solid.vert_properties)[:, :3], np.asarray(solid.tri_verts).astype(np.int64)

    (va, fa), (vb, fb) = refined_cube((0.0, 0.0, 0.0)), refined_cube((10.0, 10.0, 0.0))  # touching along z
    v, f = np.vstack([va, vb]), np.vstack([fa, fb + len(va)])
    welded = as_read(v, f)
    assert any("non-manifold edges" in problem for problem in read_problems(*welded))
    parts, notes = printable_shells("pair", v, f, 1.0)
    assert notes["problems"] == [] and notes["repaired"]["refilled_faces"] > 0
    assert [name for name, _, _ in parts] == ["pair", "pair_2"]
    for _, pv, pf in parts:
        assert read_problems(*as_read(pv, pf)) == []
        assert abs(trimesh.Trimesh(pv, pf).volume - 1000.0) < 20.0  # one edge ring along the 10 mm edge, flat
