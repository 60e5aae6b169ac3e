"""Reduction nodes on the imaging phantom (ground-truth poses) and on Slicer landmark files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bonegraph_nodes import reduce

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.landmarks import Landmarks
from bonegraph.artifacts.transform import Transforms
from bonegraph.errors import InputDataError, InputFileError, ParamError
from bonegraph.filehash import FileHashMemo, hash_input
from bonegraph.geometry.reduce.rigid_transform import apply_transform, invert, parse_itk_transform_text
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from bonegraph.params import validate_params

LANDMARK_DATA = Path(__file__).parents[1] / "data" / "landmarks"


def phantom_meshes(phantom) -> Fragments:
    """Marching-cubes surface (patient mm, outward) of every fragment's exact occupancy."""
    from skimage.measure import marching_cubes

    from bonegraph.imaging.phantom import truth_occupancy

    meshes = {}
    for name in sorted(phantom.poses):
        occupancy, box = truth_occupancy(phantom, name)
        vertices, faces, _, _ = marching_cubes(occupancy, 0.5)
        start = np.array([s.start for s in box])
        points = phantom.origin_mm + ((vertices + start) * phantom.spacing_mm) @ phantom.direction.T
        # marching cubes winds for an index frame; the (S, P, L) axes are left-handed
        faces = faces[:, ::-1] if np.linalg.det(phantom.direction) > 0 else faces
        meshes[name] = Mesh(points, faces)
    return Fragments.from_dict(meshes)


@pytest.fixture(scope="module")
def phantom():
    from bonegraph.imaging.phantom import render_phantom

    rendered = render_phantom(seed=3, n_fragments=3, landmark_noise_mm=0.0)
    return rendered, phantom_meshes(rendered)


@pytest.fixture(scope="module")
def phantom_chain():
    """Four fragments: fragment_2 borders only fragment_4, which borders fragment_1."""
    from bonegraph.imaging.phantom import render_phantom

    rendered = render_phantom(seed=3, n_fragments=4, landmark_noise_mm=0.0)
    return rendered, phantom_meshes(rendered)


def reductions(phantom) -> dict[str, np.ndarray]:
    return {name: invert(pose) for name, pose in phantom.poses.items()}


def noisy(landmarks: dict, sigma_mm: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {f: {label: np.asarray(p) + rng.normal(scale=sigma_mm, size=3) for label, p in group.items()}
            for f, group in landmarks.items()}


def fracture_tre_mm(phantom, fragments: Fragments, name: str, estimate: np.ndarray) -> float:
    """RMS error (mm) of ``estimate`` on ``name``'s vertices that touch a neighbour when reduced."""
    truth = reductions(phantom)
    reduced = apply_transform(truth[name], fragments[name].vertices)
    touching = np.zeros(len(reduced), dtype=bool)
    for other in fragments.names:
        if other != name:
            other_reduced = apply_transform(truth[other], fragments[other].vertices)
            query = SurfaceQuery(other_reduced, fragments[other].faces)
            touching |= np.abs(query.signed_distance(reduced)) < 0.25
    assert touching.sum() > 100
    error = apply_transform(estimate, fragments[name].vertices[touching]) - reduced[touching]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def test_phantom_exact_landmarks_recover_every_pose_to_1e9_mm(phantom):
    rendered, fragments = phantom
    landmarks = Landmarks.from_dict(rendered.landmarks)
    out = reduce.paired_points(fragments=fragments, landmarks=landmarks, params=reduce.PairedPointsParams())
    transforms = out["transforms"]
    assert transforms.names[0] == "fragment_1"  # the largest stays in place
    assert sorted(transforms.names) == sorted(rendered.poses)
    for name, truth in reductions(rendered).items():
        mesh = fragments[name].vertices
        assert np.abs(apply_transform(transforms[name], mesh) - apply_transform(truth, mesh)).max() < 1e-9
    assert max(row["fre_mm"] for row in out["fre"].rows) < 1e-9


@pytest.mark.parametrize("variant", ["point_to_plane", "point_to_point"])
def test_phantom_noisy_landmarks_then_icp_below_0_3_mm_on_the_fracture(phantom, variant):
    rendered, fragments = phantom
    landmarks = Landmarks.from_dict(noisy(rendered.landmarks, 1.0, seed=5))
    coarse = reduce.paired_points(fragments=fragments, landmarks=landmarks,
                                  params=reduce.PairedPointsParams())
    # the FRE table is the distance of every fitted landmark pair, in mm
    for row in coarse["fre"].rows:
        moved = apply_transform(coarse["transforms"][row["fragment"]],
                                landmarks.fragment(row["fragment"])[1][
                                    landmarks.fragment(row["fragment"])[0].index(row["label"])])
        fixed_labels, fixed_points, _ = landmarks.fragment(row["onto"])
        target = apply_transform(coarse["transforms"][row["onto"]],
                                 fixed_points[fixed_labels.index(row["label"])])
        assert row["fre_mm"] == pytest.approx(np.linalg.norm(moved - target), abs=1e-9)
    node, params = {"point_to_plane": (reduce.icp_point_to_plane, reduce.PointToPlaneParams()),
                    "point_to_point": (reduce.icp_point_to_point, reduce.IcpParams())}[variant]
    refined = node(fragments=fragments, transforms=coarse["transforms"], params=params)
    assert [row["fragment"] for row in refined["report"].rows] == list(coarse["transforms"].names[1:])
    for name in coarse["transforms"].names[1:]:
        before = fracture_tre_mm(rendered, fragments, name, coarse["transforms"][name])
        after = fracture_tre_mm(rendered, fragments, name, refined["transforms"][name])
        assert before > 0.3 and after < 0.3, (name, before, after)
    for row in refined["report"].rows:
        assert row["fitness"] > 0.5 and row["change_rms_mm"] > 0 and row["zone_faces"] > 100


def test_a_fragment_placed_far_away_keeps_its_paired_point_pose_and_the_others_go_on(phantom):
    """fragment_2's paired-point pose is moved 80 mm off: no face of it lies within zone_mm of
    fragment_1, so ICP keeps that pose, warns naming it, and still refines fragment_3."""
    rendered, fragments = phantom
    coarse = reduce.paired_points(fragments=fragments, landmarks=Landmarks.from_dict(noisy(rendered.landmarks, 1.0, 5)),
                                  params=reduce.PairedPointsParams())["transforms"]
    shifted = {name: coarse[name] for name in coarse.names}
    shifted["fragment_2"] = shifted["fragment_2"].copy()
    shifted["fragment_2"][:3, 3] += [80.0, 0.0, 0.0]
    refined = reduce.icp_point_to_plane(fragments=fragments, transforms=Transforms.from_dict(shifted),
                                        params=reduce.PointToPlaneParams())
    rows = {row["fragment"]: row for row in refined["report"].rows}
    assert np.array_equal(refined["transforms"]["fragment_2"], shifted["fragment_2"])
    far = rows["fragment_2"]
    assert not far["fitted"] and far["correspondences"] == 0 and far["change_max_mm"] == 0.0
    assert far["warning"].startswith("fragment 'fragment_2': at its paired-point pose no fracture zone lies within")
    assert "raise zone_mm" in far["warning"] and "landmarks" in far["warning"]
    other = rows["fragment_3"]
    assert other["fitted"] and other["warning"] == "" and other["change_rms_mm"] > 0
    assert fracture_tre_mm(rendered, fragments, "fragment_3", refined["transforms"]["fragment_3"]) < 0.3


def test_explicit_order_reduces_onto_an_already_reduced_fragment(phantom_chain):
    rendered, fragments = phantom_chain
    landmarks = Landmarks.from_dict(rendered.landmarks)
    params = validate_params(reduce.PairedPointsParams,
                             {"reference": "fragment_1",
                              "order": ["fragment_4", ["fragment_2", "fragment_4"]]}, "reduce")
    transforms = reduce.paired_points(fragments=fragments, landmarks=landmarks, params=params)["transforms"]
    assert transforms.names[:3] == ("fragment_1", "fragment_4", "fragment_2")
    np.testing.assert_allclose(transforms["fragment_2"], reductions(rendered)["fragment_2"], atol=1e-9)


def test_bad_orders_and_unpaired_fragments_are_named(phantom_chain):
    rendered, fragments = phantom_chain
    landmarks = Landmarks.from_dict(rendered.landmarks)

    def run(**values):
        params = validate_params(reduce.PairedPointsParams, values, "reduce")
        return reduce.paired_points(fragments=fragments, landmarks=landmarks, params=params)

    with pytest.raises(ParamError, match="'fragment_4' is not reduced yet"):
        run(reference="fragment_1", order=[["fragment_2", "fragment_4"]])
    with pytest.raises(InputDataError, match="fragment 'fragment_2' onto 'fragment_1': 0 paired points"):
        run(reference="fragment_1", order=[["fragment_2", "fragment_1"]])
    with pytest.raises(ParamError, match="no fragment 'tibia'"):
        run(reference="tibia")


def test_apply_is_exact_and_export_round_trips(phantom):
    rendered, fragments = phantom
    transforms = Transforms.from_dict(reductions(rendered))
    moved = reduce.apply(fragments=fragments, transforms=transforms, params=None)["fragments"]
    for name in fragments.names:
        np.testing.assert_array_equal(moved[name].vertices,
                                      apply_transform(transforms[name], fragments[name].vertices))
        np.testing.assert_array_equal(moved[name].faces, fragments[name].faces)
    files = reduce.export_transforms(transforms=transforms, params=None)["files"].files
    document = json.loads(files["transforms.json"])
    assert document["coordinate_system"] == "LPS" and document["order"] == list(transforms.names)
    for name, matrix in transforms.items():
        np.testing.assert_array_equal(np.array(document["transforms"][name]), matrix)
        tfm = parse_itk_transform_text(files[f"transforms/{name}.tfm"].decode())
        np.testing.assert_allclose(tfm, matrix, atol=1e-12)


def test_load_landmarks_from_a_slicer_folder():
    path = hash_input(str(LANDMARK_DATA / "slicer_ras"), FileHashMemo(None))
    landmarks = reduce.load_landmarks(path=path, params=None)["landmarks"]
    assert sorted(landmarks.names) == ["distal", "proximal"]
    assert landmarks.pairs("distal", "proximal")[0] == ("L1", "L2", "L3", "L4")


def write_slicer_landmarks(folder: Path, name: str, points: dict, suffix: str) -> None:
    """Landmarks as 3D Slicer saves them: .mrk.json in LPS, or .fcsv in RAS."""
    if suffix == ".mrk.json":
        schema = ("https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
                  "Resources/Schema/markups-schema-v1.0.3.json#")
        points = [{"label": k, "position": [float(v) for v in p], "positionStatus": "defined"}
                  for k, p in points.items()]
        markup = {"type": "Fiducial", "coordinateSystem": "LPS", "coordinateUnits": "mm",
                  "controlPoints": points}
        (folder / f"{name}.mrk.json").write_text(json.dumps({"@schema": schema, "markups": [markup]}))
    else:
        lines = ["# Markups fiducial file version = 4.11", "# CoordinateSystem = RAS",
                 "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID"]
        lines += [f"{i + 1},{-p[0]:.6f},{-p[1]:.6f},{p[2]:.6f},0,0,0,1,1,1,0,{k},,"
                  for i, (k, p) in enumerate(points.items())]
        (folder / f"{name}.fcsv").write_text("\n".join(lines) + "\n")


@pytest.mark.shared_data
def test_reduce_graph_on_a_broken_femur(shared_data, tmp_path):
    from scipy.spatial import cKDTree

    import bonegraph.scheduler
    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.io.meshes import read_stl
    from fracture_cases import break_bone

    case = break_bone(*read_stl(shared_data / "staple_lhdl_ct_bones" / "femur_r.stl"))
    meshes, marks = tmp_path / "fragments", tmp_path / "landmarks"
    meshes.mkdir()
    marks.mkdir()
    (meshes / "distal.stl").write_bytes(write_binary_stl(*case.fixed))
    (meshes / "proximal.stl").write_bytes(write_binary_stl(*case.moving))
    write_slicer_landmarks(marks, "distal", case.fixed_landmarks, ".mrk.json")
    write_slicer_landmarks(marks, "proximal", case.moving_landmarks, ".fcsv")
    out = tmp_path / "out"
    graph = Path(__file__).parents[2] / "graphs" / "reduce.json"
    bonegraph.scheduler.run(graph, inputs={"fragments": str(meshes), "landmarks": str(marks)}, out=out,
                            executor="serial", cache_dir=tmp_path / "cache")
    document = json.loads((out / "transforms.json").read_text())
    assert document["order"] == ["distal", "proximal"]  # the larger part is the reference
    np.testing.assert_array_equal(document["transforms"]["distal"], np.eye(4))
    assert sorted(p.name for p in (out / "transforms").iterdir()) == ["distal.tfm", "proximal.tfm"]
    reduced, _ = read_stl(out / "fragments" / "proximal.stl")
    displaced, _ = read_stl(meshes / "proximal.stl")
    truth = apply_transform(invert(case.pose), displaced)
    assert cKDTree(truth).query(reduced)[0].max() < 0.3


def test_load_landmarks_skips_other_files_in_a_folder(tmp_path):
    import shutil

    shutil.copytree(LANDMARK_DATA / "slicer_lps", tmp_path / "case")
    (tmp_path / "case" / "Scene.mrml").write_text("<MRML></MRML>\n")
    path = hash_input(str(tmp_path / "case"), FileHashMemo(None))
    assert sorted(reduce.load_landmarks(path=path, params=None)["landmarks"].names) == ["distal", "proximal"]
    (tmp_path / "only").mkdir()
    (tmp_path / "only" / "a.txt").write_text("x")
    (tmp_path / "only" / "b.txt").write_text("y")
    with pytest.raises(InputFileError, match="no landmark file"):
        reduce.load_landmarks(path=hash_input(str(tmp_path / "only"), FileHashMemo(None)), params=None)


def test_mirror_landmarks_need_allow_reflection_and_apply_keeps_normals_outward():
    import manifold3d

    from bonegraph.geometry.mesh.topology import signed_volume

    box = manifold3d.Manifold.cube([10.0, 20.0, 30.0]).to_mesh64()
    mesh = Mesh(np.asarray(box.vert_properties)[:, :3], np.asarray(box.tri_verts))
    fragments = Fragments.from_dict({"left": mesh, "right": mesh})
    points = {"A": (0.0, 0.0, 0.0), "B": (10.0, 0.0, 0.0), "C": (0.0, 20.0, 0.0), "D": (0.0, 0.0, 30.0)}
    mirrored = {k: (-x, y, z) for k, (x, y, z) in points.items()}
    landmarks = Landmarks.from_dict({"left": points, "right": mirrored})

    def run(allow: bool):
        values = {"reference": "left", "allow_reflection": allow}
        params = validate_params(reduce.PairedPointsParams, values, "r")
        return reduce.paired_points(fragments=fragments, landmarks=landmarks, params=params)

    guarded = run(False)
    assert guarded["fre"].rows[0]["fragment_fre_rms_mm"] > 1.0 and not guarded["fre"].rows[0]["reflection"]
    free = run(True)
    assert free["fre"].rows[0]["reflection"] and free["fre"].rows[0]["fragment_fre_rms_mm"] < 1e-9
    moved = reduce.apply(fragments=fragments, transforms=free["transforms"], params=None)["fragments"]
    assert signed_volume(moved["right"].vertices, moved["right"].faces) == pytest.approx(6000.0)
