"""reduce.mirror_template and graphs/reduce_mirror.json: fragments + the contralateral bone in, poses out."""

from __future__ import annotations

import json
import sys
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
from bonegraph.geometry.mesh.topology import signed_volume
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation
from bonegraph.geometry.reduce.symmetry_plane import plane_angle_deg, reflection
from bonegraph.io.meshes import read_stl
from fracture_cases import split_by_height_field

DISPLACEMENT = from_rotation_translation(Rotation.from_rotvec([0.3, 0.5, -0.4]).as_matrix(), [-15.0, 12.0, 20.0])
NORMAL = np.array([0.95, 0.2, 0.24]) / np.linalg.norm([0.95, 0.2, 0.24])


def rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.2 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.8 * np.sin((x + y) / 2.0) + 0.4 * np.cos(x / 1.3 - y / 1.7)


@pytest.fixture(scope="module")
def cylinder_case():
    """(fragments, template): a cylinder cut rough, its upper part displaced; the template, its mirror
    image 80 mm away: every turn about the axis fits it."""
    import manifold3d

    mesh = manifold3d.Manifold.cylinder(60.0, 12.0, 12.0, 96).refine_to_length(1.2).to_mesh64()
    vertices = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    faces = np.asarray(mesh.tri_verts).astype(np.int32)
    lower, upper = split_by_height_field(vertices, faces, 35.0, rough, refine=80)
    fragments = Fragments.from_dict({"bottom": Mesh(*lower),
                                     "top": Mesh(apply_transform(DISPLACEMENT, upper[0]), upper[1])})
    return fragments, Mesh(apply_transform(reflection([1.0, 0.0, 0.0], 40.0), vertices), faces[:, ::-1])


def test_a_fragment_symmetric_on_the_template_is_flagged_with_a_warning_naming_it(cylinder_case):
    fragments, template = cylinder_case
    out = reduce.mirror_template(fragments=fragments, template=template, params=reduce.MirrorTemplateParams())
    rows = {row["fragment"]: row for row in out["report"].rows}
    assert out["transforms"].names == ("bottom", "top")  # the larger part, the reference, first
    assert set(rows) == {"bottom", "top"} and rows["bottom"]["onto"] == "the mirrored template"
    flagged = [row for row in rows.values() if row["ambiguous"]]
    assert flagged, rows
    for row in flagged:
        assert f"fragment {row['fragment']!r}" in row["warning"] and "landmarks" in row["warning"]
    assert rows["top"]["ambiguous"] and not rows["top"]["applied"]  # a doubtful pose is not applied
    np.testing.assert_array_equal(out["transforms"]["top"], np.eye(4))
    assert "kept at its input pose" in rows["top"]["warning"]
    (plane,) = out["plane"].rows
    assert abs(np.linalg.norm([plane["normal_x"], plane["normal_y"], plane["normal_z"]]) - 1.0) < 1e-9


def test_an_unknown_reference_and_no_seeds_are_refused(cylinder_case):
    fragments, template = cylinder_case
    with pytest.raises(ParamError, match="reduce.mirror_template.reference: no fragment 'shaft'"):
        reduce.mirror_template(fragments=fragments, template=template,
                               params=reduce.MirrorTemplateParams(reference="shaft"))
    with pytest.raises(ParamError, match="reduce.mirror_template.seeds: empty"):
        reduce.mirror_template(fragments=fragments, template=template, params=reduce.MirrorTemplateParams(seeds=()))


@pytest.mark.shared_data
def test_reduce_mirror_graph_writes_the_reduced_fragments_transforms_and_plane(shared_data, tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_detect import cut_bone

    path = shared_data / "staple_lhdl_ct_bones" / "femur_r.stl"
    vertices, faces = read_stl(path)
    offset = float(NORMAL @ vertices.mean(axis=0)) - 60.0
    va, fa, vb, fb, _, _ = cut_bone(path, None, 0, 35.0, None)
    pieces = {"proximal": (va, fa), "distal": (vb, fb)}
    reference = max(pieces, key=lambda name: abs(signed_volume(*pieces[name])))  # the node's default reference
    moved = next(name for name in pieces if name != reference)
    meshes = tmp_path / "fragments"
    meshes.mkdir()
    (meshes / f"{reference}.stl").write_bytes(write_binary_stl(*pieces[reference]))
    (meshes / f"{moved}.stl").write_bytes(write_binary_stl(apply_transform(DISPLACEMENT, pieces[moved][0]),
                                                           pieces[moved][1]))
    template = tmp_path / "femur_l.stl"
    template.write_bytes(write_binary_stl(apply_transform(reflection(NORMAL, offset), vertices), faces[:, ::-1]))
    out = tmp_path / "out"
    graph = Path(__file__).parents[2] / "graphs" / "reduce_mirror.json"
    result = bonegraph.scheduler.run(graph, inputs={"fragments": str(meshes), "template": str(template)}, out=out,
                                     executor="serial", cache_dir=tmp_path / "cache")
    assert json.loads((out / "transforms.json").read_text())["order"] == [reference, moved]
    reduced, _ = read_stl(out / "fragments" / f"{moved}.stl")
    assert cKDTree(pieces[moved][0]).query(reduced)[0].max() < 1.0  # STL float32, the pose within ~0.3 mm RMS
    rows = {row["fragment"]: row for row in result.outputs["match"].rows}
    assert not rows[moved]["ambiguous"] and rows[moved]["warning"] == ""
    assert rows[moved]["applied"] and rows[moved]["match_change_rms_mm"] > 10.0  # the displacement was undone
    (plane,) = result.outputs["plane"].rows
    assert plane_angle_deg(np.array([plane["normal_x"], plane["normal_y"], plane["normal_z"]]), NORMAL) < 0.05


def test_a_fragment_refined_onto_a_kept_one_is_kept_too(monkeypatch):
    """The mirror decides as the matching does (trusted_poses): "c" was refined onto "b", whose pose is
    flagged and not applied, so c's pose holds only beside where b is not: c stays too, and says why."""
    import manifold3d

    from bonegraph.geometry.reduce import mirror_reduction
    from bonegraph.geometry.reduce.assembly import PlacedFragment
    from bonegraph.geometry.reduce.surface_match import SurfaceMatch
    from bonegraph.geometry.reduce.symmetry_plane import Plane

    def box(x: float) -> Mesh:
        mesh = manifold3d.Manifold.cube([10.0, 10.0, 10.0]).translate([x, 0.0, 0.0]).to_mesh64()
        return Mesh(np.asarray(mesh.vert_properties)[:, :3].astype(np.float64), np.asarray(mesh.tri_verts))

    def match(ambiguous: bool) -> SurfaceMatch:
        return SurfaceMatch(np.eye(4), 0.9, 0.9, 0.0, 0.1, "template + contact icp", float("nan"), 4, ambiguous,
                            "two poses fit about as well" if ambiguous else "")

    moved = from_rotation_translation(np.eye(3), [0.0, 5.0, 0.0])
    steps = [PlacedFragment("b", "a", moved, match(True), 10, 0.9),
             PlacedFragment("c", "b", moved, match(False), 10, 0.9)]
    fits = {name: match(False) for name in "abc"}
    result = mirror_reduction.MirrorReduction(Plane(np.array([1.0, 0.0, 0.0]), 0.0), np.eye(4), fits,
                                              {name: np.eye(4) for name in "abc"}, steps, dict.fromkeys("abc", 10))
    monkeypatch.setattr(mirror_reduction, "reduce_by_mirrored_template", lambda *_, **__: result)
    fragments = Fragments.from_dict({"a": box(0.0), "b": box(10.0), "c": box(20.0)})
    out = reduce.mirror_template(fragments=fragments, template=box(-40.0),
                                 params=reduce.MirrorTemplateParams(reference="a"))
    rows = {row["fragment"]: row for row in out["report"].rows}
    assert not rows["b"]["applied"] and not rows["c"]["applied"], rows
    for name in "bc":
        np.testing.assert_array_equal(out["transforms"][name], np.eye(4))
    assert "rests on 'b', kept at its input pose" in rows["c"]["warning"], rows["c"]["warning"]
    assert rows["c"]["warning"].startswith("fragment 'c' onto 'b'")
