"""reduce.match_fracture_surfaces and graphs/reduce_auto.json: fragments in, no landmarks, poses out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bonegraph_nodes import reduce
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import bonegraph.scheduler
from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.errors import ParamError
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation
from bonegraph.io.meshes import read_stl
from fracture_cases import split_by_height_field

DISPLACEMENT = from_rotation_translation(Rotation.from_rotvec([0.3, 0.5, -0.4]).as_matrix(), [-15.0, 12.0, 20.0])


def rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.2 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.8 * np.sin((x + y) / 2.0) + 0.4 * np.cos(x / 1.3 - y / 1.7)


@pytest.fixture(scope="module")
def parts():
    """(lower, upper in place, upper displaced): a cylinder 24 mm wide cut off-centre by a rough surface."""
    import manifold3d

    mesh = manifold3d.Manifold.cylinder(60.0, 12.0, 12.0, 96).refine_to_length(1.2).to_mesh64()
    vertices = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    lower, upper = split_by_height_field(vertices, np.asarray(mesh.tri_verts).astype(np.int32), 35.0, rough,
                                         refine=80)
    return lower, upper, (apply_transform(DISPLACEMENT, upper[0]), upper[1])


def test_the_larger_fragment_stays_and_the_other_goes_back(parts):
    lower, upper, moved = parts
    fragments = Fragments.from_dict({"top": Mesh(*moved), "bottom": Mesh(*lower)})
    out = reduce.match_fracture_surfaces(fragments=fragments, params=reduce.MatchFractureSurfacesParams())
    transforms, (row,) = out["transforms"], out["report"].rows
    assert transforms.names == ("bottom", "top")  # reduction order: the larger part, the reference, first
    np.testing.assert_array_equal(transforms["bottom"], np.eye(4))
    error = apply_transform(transforms["top"], moved[0]) - upper[0]
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.05
    assert row["fragment"] == "top" and row["onto"] == "bottom" and row["score"] > 0.8
    assert row["ambiguous"] is False and row["warning"] == ""


def test_a_smooth_cut_is_flagged_with_a_warning_naming_the_fragment(parts):
    import manifold3d

    mesh = manifold3d.Manifold.cylinder(60.0, 12.0, 12.0, 96).refine_to_length(1.2).to_mesh64()
    vertices = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    lower, upper = split_by_height_field(vertices, np.asarray(mesh.tri_verts).astype(np.int32), 35.0,
                                         lambda x, y: 0.0 * x)
    fragments = Fragments.from_dict({"bottom": Mesh(*lower), "top": Mesh(*upper)})
    (row,) = reduce.match_fracture_surfaces(fragments=fragments, params=reduce.MatchFractureSurfacesParams()
                                            )["report"].rows
    assert row["ambiguous"] is True
    assert "fragment 'top'" in row["warning"] and "landmarks" in row["warning"]


def test_an_unknown_reference_is_refused(parts):
    fragments = Fragments.from_dict({"bottom": Mesh(*parts[0]), "top": Mesh(*parts[2])})
    with pytest.raises(ParamError, match="reduce.match_fracture_surfaces.reference: no fragment 'shaft'"):
        reduce.match_fracture_surfaces(fragments=fragments,
                                       params=reduce.MatchFractureSurfacesParams(reference="shaft"))


def test_reduce_auto_graph_writes_the_reduced_fragments_and_transforms(parts, tmp_path):
    lower, upper, moved = parts
    meshes = tmp_path / "fragments"
    meshes.mkdir()
    (meshes / "bottom.stl").write_bytes(write_binary_stl(*lower))
    (meshes / "top.stl").write_bytes(write_binary_stl(*moved))
    out = tmp_path / "out"
    graph = Path(__file__).parents[2] / "graphs" / "reduce_auto.json"
    result = bonegraph.scheduler.run(graph, inputs={"fragments": str(meshes)}, out=out, executor="serial",
                                     cache_dir=tmp_path / "cache")
    document = json.loads((out / "transforms.json").read_text())
    assert document["order"] == ["bottom", "top"]
    reduced, _ = read_stl(out / "fragments" / "top.stl")
    assert cKDTree(upper[0]).query(reduced)[0].max() < 0.2  # STL float32 and a pose within 0.05 mm RMS
    assert result.outputs["match"].rows[0]["fragment"] == "top"
