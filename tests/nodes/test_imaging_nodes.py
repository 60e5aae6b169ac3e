"""Imaging nodes end to end: phantom -> DICOM -> ct_to_fragments graph -> ground-truth fragments; real CT."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bonegraph_nodes import imaging, io_volume, phantom, surface
from scipy import sparse
from scipy.spatial import cKDTree

import bonegraph.scheduler
from bonegraph.artifacts import Files
from bonegraph.artifacts.volume import LabelMap
from bonegraph.errors import InputDataError, InputFileError, ParamError
from bonegraph.filehash import FileHashMemo, hash_input
from bonegraph.imaging.phantom import render_phantom, truth_occupancy
from bonegraph.params import validate_params

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "ct_to_fragments.json"


def params(module_params, **values):
    return validate_params(module_params, values, "test")


def components(faces: np.ndarray, n_vertices: int) -> int:
    rows = np.repeat(np.arange(len(faces)), 3)
    graph = sparse.coo_matrix((np.ones(rows.size), (faces.ravel(), rows)), shape=(n_vertices, len(faces)))
    return sparse.csgraph.connected_components(graph @ graph.T, directed=False)[0]


def watertight(faces: np.ndarray) -> bool:
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def signed_volume(vertices, faces):
    tri = vertices[faces]
    return np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6


def truth_surface(ph, name):
    """Vertices (n, 3) LPS mm of the exact 0.5 occupancy surface of a phantom fragment."""
    from skimage.measure import marching_cubes

    occupancy, box = truth_occupancy(ph, name)
    vertices = marching_cubes(occupancy, 0.5)[0] + [s.start for s in box]
    return vertices @ (ph.direction * ph.spacing_mm).T + ph.origin_mm


@pytest.fixture(scope="module")
def phantom_out():
    return phantom.fractured_bone(params=params(phantom.FracturedBoneParams, seed=1, n_fragments=3))


def test_phantom_node_outputs_and_dicom_round_trip(phantom_out):
    out = phantom_out
    assert isinstance(out["dicom"], Files) and len(out["dicom"].files) == out["volume"].shape[0]
    loaded = io_volume.load_dicom(path=out["dicom"], params=params(io_volume.LoadDicomParams))
    volume = loaded["volume"]
    np.testing.assert_array_equal(volume.voxels, out["volume"].voxels)
    np.testing.assert_allclose(volume.index_to_patient(), out["volume"].index_to_patient(), atol=1e-9)
    assert "Phantom" not in json.dumps(volume.metadata) and "PHANTOM" not in json.dumps(volume.metadata)
    truth = out["truth"].data
    assert sorted(truth["fragments"]) == ["fragment_1", "fragment_2", "fragment_3"]
    assert np.allclose(truth["fragments"]["fragment_1"]["displacement"], np.eye(4))
    landmarks = out["landmarks"]
    for a, b in truth["neighbours"]:
        labels, pa, pb, _ = landmarks.pairs(a, b)
        assert len(labels) == 4
        ta, tb = (np.array(truth["fragments"][n]["displacement"]) for n in (a, b))
        back_a = (pa - ta[:3, 3]) @ ta[:3, :3]
        back_b = (pb - tb[:3, 3]) @ tb[:3, :3]
        np.testing.assert_allclose(back_a, back_b, atol=1e-9)
    assert out["labels"].same_grid(out["volume"])


def test_ct_to_fragments_graph_matches_the_phantom_ground_truth(tmp_path):
    ph = render_phantom(seed=1, n_fragments=3)
    out = phantom.fractured_bone(params=params(phantom.FracturedBoneParams, seed=1, n_fragments=3))
    np.testing.assert_array_equal(out["volume"].voxels, ph.voxels)
    out["dicom"].export(tmp_path / "ct", "dicom")
    result = bonegraph.scheduler.run(GRAPH, inputs={"ct": str(tmp_path / "ct")}, out=tmp_path / "out",
                                     executor="serial", cache_dir=tmp_path / "cache")
    assert result.ok
    fragments = result.artifact("smooth.fragments")
    assert sorted(fragments.names) == sorted(ph.poses)
    voxel_diagonal = float(np.linalg.norm(ph.spacing_mm))
    for name, mesh in fragments.items():
        truth = truth_surface(ph, name)
        hausdorff = max(cKDTree(truth).query(mesh.vertices)[0].max(),
                        cKDTree(mesh.vertices).query(truth)[0].max())
        assert hausdorff < voxel_diagonal, name
        assert signed_volume(mesh.vertices, mesh.faces) == pytest.approx(ph.volumes_mm3[name], rel=0.03)
        assert watertight(mesh.faces)
        assert components(mesh.faces, mesh.n_vertices) == 1                 # no internal shells
    assert sorted(p.name for p in (tmp_path / "out" / "fragments").iterdir()) == [
        "fragment_1.stl", "fragment_2.stl", "fragment_3.stl"]


def test_node_errors_are_one_line_and_name_the_parameter(phantom_out):
    volume = phantom_out["volume"]
    with pytest.raises(InputDataError, match="no voxel reaches"):
        imaging.threshold(volume=volume, params=params(imaging.ThresholdParams, low_hu=5000.0))
    mask = imaging.threshold(volume=volume, params=params(imaging.ThresholdParams))["mask"]
    with pytest.raises(ParamError, match="needs the `labels` input"):
        imaging.split_fragments(mask=mask, labels=None, params=params(imaging.SplitParams, method="labels"))
    with pytest.raises(ParamError, match="wire `volume`"):
        surface.marching_cubes(labels=mask, volume=None, params=params(surface.MarchingCubesParams))
    with pytest.raises(ParamError, match="both lo_mm and hi_mm"):
        imaging.crop(image=volume, roi=None, params=params(imaging.CropParams, lo_mm=[0.0, 0.0, 0.0]))


def test_crop_split_by_labels_and_multi_region(phantom_out):
    volume, truth_labels = phantom_out["volume"], phantom_out["labels"]
    cropped = imaging.crop(image=volume, roi=truth_labels,
                           params=params(imaging.CropParams, label=2, margin_mm=1.0))["image"]
    inside = (truth_labels.labels == 2).nonzero()
    corner = np.array([i.min() for i in inside]) - 2
    np.testing.assert_allclose(cropped.origin_mm, volume.index_to_patient()[:3] @ [*corner, 1])
    assert cropped.voxels.shape[0] == inside[0].max() - inside[0].min() + 5
    by_mm = imaging.crop(image=volume, roi=None, params=params(
        imaging.CropParams, lo_mm=[-5.0, -5.0, -5.0], hi_mm=[5.0, 5.0, 5.0]))["image"]
    assert by_mm.shape == (21, 21, 21)
    mask = LabelMap.on_grid_of(volume, truth_labels.labels > 0)
    split = imaging.split_fragments(mask=mask, labels=truth_labels,
                                    params=params(imaging.SplitParams, method="labels"))
    assert [r["fragment"] for r in split["report"].rows] == ["fragment_1", "fragment_2", "fragment_3"]
    classes = imaging.multi_region(volume=volume, params=params(imaging.MultiRegionParams, method="otsu",
                                                                classes=3))
    assert classes["labels"].labels.max() == 2
    bone = classes["mask"].labels > 0
    assert (bone & (truth_labels.labels > 0)).sum() > 0.5 * bone.sum()


@pytest.mark.shared_data
def test_visible_human_pelvis_segments_to_a_closed_bone_surface(shared_data):
    folder = shared_data / "vhf_pelvis_ct_dicom" / "dicom"
    path = hash_input(str(folder), FileHashMemo(None))
    volume = io_volume.load_dicom(path=path, params=params(io_volume.LoadDicomParams))["volume"]
    mask = imaging.threshold(volume=volume, params=params(imaging.ThresholdParams, low_hu=250.0))["mask"]
    filled = imaging.fill_internal(mask=mask, params=params(imaging.FillParams, closing_mm=1.0))["mask"]
    split = imaging.split_fragments(mask=filled, labels=None,
                                    params=params(imaging.SplitParams, min_volume_mm3=20000.0))
    meshes = surface.marching_cubes(labels=split["labels"], volume=volume,
                                    params=params(surface.MarchingCubesParams, threshold_hu=250.0))
    largest = meshes["fragments"]["fragment_1"]
    assert watertight(largest.faces)
    extent = np.ptp(largest.vertices, axis=0)
    assert extent[2] > 140 and extent[0] > 140                # pelvis + spine over the 147 mm stack
    assert 3e5 < signed_volume(largest.vertices, largest.faces) < 3e6
    # the spine and both iliac wings run out of the scan (slices z = 900 .. 1047 mm, 3 mm apart):
    # capped half a voxel beyond the outermost slices, not ~2 slices further (894.0 / 1053.0 before)
    z = largest.vertices[:, 2]
    assert z.min() == pytest.approx(900.0 - 1.5, abs=1e-6) and z.max() == pytest.approx(1047.0 + 1.5, abs=1e-6)


@pytest.mark.shared_data
def test_fracsegnet_fragment_labels_to_meshes(shared_data):
    folder = shared_data / "fracsegnet_pelvic_fracture_ct" / "002"
    volume = io_volume.load_volume(path=hash_input(str(folder / "002_LI.nii.gz"), FileHashMemo(None)),
                                   params=params(io_volume.NoParams))["volume"]
    mask_file = hash_input(str(folder / "002_LI_mask.nii.gz"), FileHashMemo(None))
    labels = io_volume.load_label_map(path=mask_file, params=params(io_volume.NoParams))["labels"]
    assert volume.same_grid(labels) and volume.voxels.min() == -80
    mask = LabelMap.on_grid_of(labels, labels.labels > 0)
    split = imaging.split_fragments(mask=mask, labels=labels,
                                    params=params(imaging.SplitParams, method="labels"))["labels"]
    meshes = surface.marching_cubes(labels=split, volume=None,
                                    params=params(surface.MarchingCubesParams, field="mask"))["fragments"]
    assert meshes.names == ("fragment_1", "fragment_2", "fragment_3")
    for name, cm3 in (("fragment_1", 183.3), ("fragment_2", 23.7), ("fragment_3", 54.7)):
        mesh = meshes[name]
        assert watertight(mesh.faces)
        assert signed_volume(mesh.vertices, mesh.faces) / 1000 == pytest.approx(cm3, rel=0.01)
    assert components(meshes["fragment_3"].faces, meshes["fragment_3"].n_vertices) >= 2


def test_load_volume_refuses_nan_voxels(tmp_path):
    import nibabel

    data = np.zeros((4, 4, 4), np.float32)
    data[1, 2, 3] = np.nan
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), tmp_path / "nan.nii")
    with pytest.raises(InputFileError, match="NaN or infinite"):
        io_volume.load_volume(path=hash_input(str(tmp_path / "nan.nii"), FileHashMemo(None)),
                              params=params(io_volume.NoParams))
