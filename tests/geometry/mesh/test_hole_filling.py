"""Hole filling: known holes closed, original vertices untouched, size limit respected."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh import topology
from bonegraph.geometry.mesh.cleaning import submesh
from bonegraph.geometry.mesh.hole_filling import fill_holes
from bonegraph.geometry.spatial.deviation import deviation


def holed_sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    vertices, faces = np.asarray(s.vertices), np.asarray(s.faces)
    centre = vertices[faces].mean(axis=1)
    small = np.linalg.norm(centre - [0, 0, 20.0], axis=1) < 3.0
    large = np.linalg.norm(centre - [20.0, 0, 0], axis=1) < 9.0
    return vertices, faces, submesh(vertices, faces, ~(small | large))


def test_two_holes_closed_watertight_outward_and_close_to_sphere():
    vertices, faces, (open_v, open_f, _) = holed_sphere()
    assert topology.boundary_loops(open_f)[0] == 2
    out_v, out_f, report = fill_holes(open_v, open_f)
    assert report["holes_before"] == 2 and report["holes_after"] == 0
    summary = topology.mesh_report(out_v, out_f)
    assert summary["watertight"] and summary["consistently_oriented"] and summary["volume_mm3"] > 0
    assert summary["nonmanifold_vertices"] == 0
    assert np.array_equal(out_v[: len(open_v)], open_v)
    assert report["vertices_added"] == len(out_v) - len(open_v) > 0
    # a flat-ish patch over a 9 mm radius cap on a 20 mm sphere deviates by at most the cap height
    assert deviation(out_v, out_f, vertices, faces).hausdorff_mm < 2.2


def test_holes_above_the_limit_stay_open_and_are_reported():
    _, _, (open_v, open_f, _) = holed_sphere()
    _, sizes = topology.boundary_loops(open_f)
    out_v, out_f, report = fill_holes(open_v, open_f, max_hole_edges=int(sizes[1]) + 1)
    assert report["holes_after"] == 1 and report["largest_open_hole_edges"] == sizes[0]
    assert not topology.is_watertight(out_f)


def test_closed_mesh_unchanged():
    s = trimesh.creation.icosphere(subdivisions=2)
    out_v, out_f, report = fill_holes(s.vertices, s.faces)
    assert report["holes_before"] == 0 and np.array_equal(out_f, s.faces)


def test_nonmanifold_input_is_refused_with_a_hint():
    s = trimesh.creation.icosphere(subdivisions=1)
    vertices = np.vstack([s.vertices, [[3.0, 3.0, 3.0]]])
    faces = np.vstack([s.faces, [[s.faces[0, 0], s.faces[0, 1], len(s.vertices)]]])
    with pytest.raises(InputDataError, match="run mesh.clean before mesh.fill_holes"):
        fill_holes(vertices, faces, name="frag")
