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
from bonegraph.artifacts.volume import Volume
from bonegraph.errors import InputDataError, ParamError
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


def test_more_fragments_than_max_fragments_stop_at_once_with_the_count(parts):
    """A CT of separate intact bones (65 on the TotalSegmentator series) is refused before any matching."""
    fragments = Fragments.from_dict({"bottom": Mesh(*parts[0]), "middle": Mesh(*parts[1]), "top": Mesh(*parts[2])})
    with pytest.raises(InputDataError, match="3 fragments, more than max_fragments 2"):
        reduce.match_fracture_surfaces(fragments=fragments, params=reduce.MatchFractureSurfacesParams(max_fragments=2))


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


def tube_ct(pieces: list[tuple[np.ndarray, float, float]], spacing_mm: float = 0.6) -> Volume:
    """A CT (HU) of tube pieces, each (pose (4, 4) from the tube's frame, z_low, z_high): the tube is the 60 mm
    cylinder of ``parts`` (r 12 mm), a 1.5 mm cortical shell (1400 HU) round a cancellous core (250 HU), its
    pieces cut from it at ``z_low + rough`` / ``z_high + rough`` (no rough offset at 0 and 60), 0 HU outside."""
    corners = np.array([[x, y, z] for x in (-12, 12) for y in (-12, 12) for z in (0, 60)], dtype=np.float64)
    placed = np.concatenate([apply_transform(pose, corners) for pose, _, _ in pieces])
    origin, top = placed.min(axis=0) - 3.0, placed.max(axis=0) + 3.0
    axes = [origin[k] + spacing_mm * np.arange(int(np.ceil((top[k] - origin[k]) / spacing_mm))) for k in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    hu = np.zeros(len(points), dtype=np.float32)
    for pose, low, high in pieces:
        x, y, z = (points @ np.linalg.inv(pose)[:3, :3].T + np.linalg.inv(pose)[:3, 3]).T
        cut = rough(x, y)
        bottom, roof = (0.0 if low == 0 else low + cut), (60.0 if high == 60 else high + cut)
        r = np.hypot(x, y)
        inside = (r <= 12.0) & (z >= bottom) & (z <= roof)
        cortex = (r >= 10.5) | ((low == 0) & (z <= 1.5)) | ((high == 60) & (z >= 58.5))
        hu[inside] = np.where(cortex[inside], 1400.0, 250.0)
    return Volume(hu.reshape([len(a) for a in axes]), (spacing_mm,) * 3, origin)


def test_with_the_ct_the_fracture_faces_come_from_the_cortex_and_the_piece_goes_back(parts):
    lower, upper, moved = parts
    volume = tube_ct([(np.eye(4), 0.0, 35.0), (DISPLACEMENT, 35.0, 60.0)])
    fragments = Fragments.from_dict({"top": Mesh(*moved), "bottom": Mesh(*lower)})
    out = reduce.match_fracture_surfaces(fragments=fragments, volume=volume,
                                         params=reduce.MatchFractureSurfacesParams())
    (row,) = out["report"].rows
    error = apply_transform(out["transforms"]["top"], moved[0]) - upper[0]
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.1, row
    assert row["applied"] is True and row["warning"] == "" and row["score"] > 0.8
    displaced = np.sqrt(np.mean(np.sum((moved[0] - upper[0]) ** 2, axis=1)))
    assert abs(row["match_change_rms_mm"] - displaced) < 0.1  # the move reported is the way back


def test_separate_intact_bones_stay_where_they_are_with_a_warning_each(parts):
    import manifold3d

    mesh = manifold3d.Manifold.cylinder(60.0, 12.0, 12.0, 96).refine_to_length(1.2).to_mesh64()
    tube = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64), np.asarray(mesh.tri_verts).astype(np.int32)
    beside = from_rotation_translation(np.eye(3), [30.0, 0.0, 5.0])
    volume = tube_ct([(np.eye(4), 0.0, 60.0), (beside, 0.0, 60.0)])
    fragments = Fragments.from_dict({"left": Mesh(*tube), "right": Mesh(apply_transform(beside, tube[0]), tube[1])})
    params = reduce.MatchFractureSurfacesParams(landmarks_hint="graphs/ct_to_print.json")
    out = reduce.match_fracture_surfaces(fragments=fragments, volume=volume, params=params)
    for name in ("left", "right"):
        np.testing.assert_array_equal(out["transforms"][name], np.eye(4))
    (row,) = out["report"].rows
    assert row["applied"] is False
    assert row["warning"].startswith("fragment 'right': not moved (kept at its input pose)")
    assert "under min_fracture_mm2" in row["warning"] and "graphs/ct_to_print.json" in row["warning"]


@pytest.mark.parametrize(("offset_mm", "turn_deg", "applied"), [(1.5, 2.0, True), (25.0, 0.0, False)])
def test_fracture_contact_refines_a_landmark_pose_or_keeps_it(parts, offset_mm, turn_deg, applied):
    """A coarse pose 1.5 mm / 2 deg off is refined onto the truth; one 25 mm off touches nothing and is kept."""
    from bonegraph.artifacts.transform import Transforms

    lower, upper, moved = parts
    turn = Rotation.from_rotvec(np.radians(turn_deg) * np.array([0.6, 0.0, 0.8])).as_matrix()
    error = from_rotation_translation(turn, [offset_mm, 0.0, 0.0])
    coarse = error @ np.linalg.inv(DISPLACEMENT)
    fragments = Fragments.from_dict({"bottom": Mesh(*lower), "top": Mesh(*moved)})
    out = reduce.icp_fracture_contact(fragments=fragments, transforms=Transforms.from_dict(
        {"bottom": np.eye(4), "top": coarse}), params=reduce.FractureContactParams())
    (row,) = out["report"].rows
    assert row["applied"] is applied, row
    if applied:
        residual = apply_transform(out["transforms"]["top"], moved[0]) - upper[0]
        assert np.sqrt(np.mean(np.sum(residual**2, axis=1))) < 0.05, row
        assert row["score"] > 0.8 and row["warning"] == ""
    else:
        np.testing.assert_array_equal(out["transforms"]["top"], coarse)
        assert row["warning"].startswith("fragment 'top': its coarse (landmark) pose is kept")


def test_the_roughness_threshold_is_one_default_everywhere():
    from bonegraph.geometry.reduce.assembly import FractureOptions
    from bonegraph.geometry.reduce.fracture_surface import ROUGHNESS_MM, fracture_faces

    defaults = {reduce.MatchFractureSurfacesParams().roughness_mm, reduce.FractureContactParams().roughness_mm,
                reduce.MirrorTemplateParams().roughness_mm,
                FractureOptions().roughness_mm, fracture_faces.__kwdefaults__["roughness_mm"]}
    assert defaults == {ROUGHNESS_MM}
