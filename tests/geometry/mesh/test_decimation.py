"""Decimation and isotropic remeshing keep a closed bone closed and close to the input."""

from __future__ import annotations

import pytest

from bonegraph.geometry.mesh import topology
from bonegraph.geometry.mesh.decimation import decimate, decimate_to_error
from bonegraph.geometry.mesh.remeshing import isotropic_remesh
from bonegraph.geometry.spatial.deviation import deviation
from bonegraph.io import meshes


@pytest.fixture(scope="module")
def talus(shared_data):
    return meshes.read_stl(shared_data / "staple_lhdl_ct_bones" / "talus_r.stl")


@pytest.mark.shared_data
def test_decimate_to_budget_stays_closed(talus):
    vertices, faces = talus
    out_v, out_f = decimate(vertices, faces, 4000)
    assert len(out_f) == 4000
    report = topology.mesh_report(out_v, out_f)
    assert report["watertight"] and report["nonmanifold_vertices"] == 0 and report["consistently_oriented"]
    assert report["volume_mm3"] == pytest.approx(topology.signed_volume(vertices, faces), rel=0.005)
    assert deviation(out_v, out_f, vertices, faces).hausdorff_mm < 0.3
    same_v, same_f = decimate(vertices, faces, len(faces) + 1)
    assert len(same_f) == len(faces)


@pytest.mark.shared_data
def test_isotropic_remesh_edge_length(talus):
    vertices, faces = talus
    out_v, out_f = isotropic_remesh(vertices, faces, 2.0)
    edges = topology.edge_topology(out_f).edges
    lengths = ((out_v[edges[:, 0]] - out_v[edges[:, 1]]) ** 2).sum(axis=1) ** 0.5
    assert 1.4 < float(sorted(lengths)[len(lengths) // 2]) < 2.6
    assert topology.is_watertight(out_f)
    assert deviation(out_v, out_f, vertices, faces).hausdorff_mm < 0.5


@pytest.mark.shared_data
def test_decimate_to_error_bound(talus):
    vertices, faces = talus
    out_v, out_f, error = decimate_to_error(vertices, faces, 0.1)
    assert 0 < error <= 0.1 and len(out_f) < len(faces) / 2
    assert deviation(out_v, out_f, vertices, faces).hausdorff_mm == pytest.approx(error)
    assert topology.is_watertight(out_f)
    # a tighter bound keeps more faces
    assert len(decimate_to_error(vertices, faces, 0.02)[1]) > len(out_f)
