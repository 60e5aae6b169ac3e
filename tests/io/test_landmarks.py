"""Landmark files: 3D Slicer .mrk.json / .fcsv (RAS and LPS) and our JSON, with their errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonegraph.artifacts.landmarks import Landmarks
from bonegraph.errors import InputFileError
from bonegraph.geometry.reduce.rigid_fit import fit_rigid
from bonegraph.geometry.reduce.rigid_transform import apply_transform
from bonegraph.io.landmarks import landmarks_json, read_landmarks

DATA = Path(__file__).parents[1] / "data" / "landmarks"

# the pose the distal landmarks in tests/data/landmarks were displaced by (LPS mm)
POSE_ROTATION = Rotation.from_euler("xyz", [4.0, -7.0, 12.0], degrees=True).as_matrix()
POSE_SHIFT = np.array([3.5, -2.0, 6.0])
PROXIMAL_LPS = np.array([[12.5, -30.25, -612.0], [-8.75, -18.5, -615.5], [3.0, -42.0, -609.25],
                         [15.5, -22.0, -620.0]])


def files(folder: Path) -> list[Path]:
    return sorted(folder.iterdir())


@pytest.mark.parametrize("variant", ["slicer_lps", "slicer_ras"])
def test_slicer_files_read_in_lps_and_pair_by_label(variant):
    landmarks = read_landmarks(files(DATA / variant))
    assert sorted(landmarks.names) == ["distal", "proximal"]
    labels, distal, proximal, weights = landmarks.pairs("distal", "proximal")
    assert labels == ("L1", "L2", "L3", "L4")
    np.testing.assert_array_equal(proximal, PROXIMAL_LPS)
    # .fcsv stores 6 significant digits, as Slicer writes them
    np.testing.assert_allclose(distal, PROXIMAL_LPS @ POSE_ROTATION.T + POSE_SHIFT, atol=1e-3)
    np.testing.assert_array_equal(weights, np.ones(4))


def test_ras_and_lps_variants_give_the_same_points():
    lps = read_landmarks(files(DATA / "slicer_lps"))
    ras = read_landmarks(files(DATA / "slicer_ras"))
    for name in ("distal", "proximal"):
        np.testing.assert_array_equal(lps.fragment(name)[1], ras.fragment(name)[1])


def test_pose_from_slicer_landmarks():
    landmarks = read_landmarks(files(DATA / "slicer_ras"))
    labels, distal, proximal, _ = landmarks.pairs("distal", "proximal")
    fit = fit_rigid(distal, proximal, where="distal onto proximal", labels=labels)
    np.testing.assert_allclose(fit.matrix[:3, :3], POSE_ROTATION.T, atol=1e-4)
    # near the landmarks (the 6-digit .fcsv rounding grows with distance from them)
    probe = PROXIMAL_LPS.mean(axis=0) + np.random.default_rng(0).normal(scale=20.0, size=(50, 3))
    displaced = probe @ POSE_ROTATION.T + POSE_SHIFT
    np.testing.assert_allclose(apply_transform(fit.matrix, displaced), probe, atol=2e-3)
    assert fit.fre_rms_mm < 1e-3


def test_our_json_round_trip_with_weights(tmp_path):
    original = Landmarks.from_dict(
        {"fragment_2": {"L1": (1.0, 2.0, 3.0), "L2": (4.0, 5.0, 6.5)},
         "fragment_1": {"L2": (0.1, 0.2, 0.3), "L1": (7.0, 8.0, 9.0)}},
        weights={"fragment_1": {"L1": 2.5}},
    )
    path = tmp_path / "all.json"
    path.write_text(landmarks_json(original))
    loaded = read_landmarks([path])
    assert loaded.names == original.names
    assert loaded.to_dict() == original.to_dict()
    np.testing.assert_array_equal(loaded.fragment("fragment_1")[2], [1.0, 2.5])


def test_one_of_our_json_files_per_fragment_in_ras(tmp_path):
    for name, xyz in (("a", [1.0, 2.0, 3.0]), ("b", [4.0, 5.0, 6.0])):
        document = {"bonegraph_landmarks": 1, "coordinate_system": "RAS", "points": {"P": xyz}}
        (tmp_path / f"{name}.json").write_text(json.dumps(document))
    loaded = read_landmarks(files(tmp_path))
    np.testing.assert_array_equal(loaded.fragment("a")[1], [[-1.0, -2.0, 3.0]])


def edited_copy(tmp_path: Path, variant: str, name: str, old: str, new: str) -> list[Path]:
    folder = tmp_path / variant
    shutil.copytree(DATA / variant, folder)
    path = folder / name
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return files(folder)


@pytest.mark.parametrize(
    ("variant", "name", "old", "new", "message"),
    [
        ("slicer_lps", "distal.fcsv", ",L4,", ",L9,", r"\['L9'\] of fragment 'distal' have no partner"),
        ("slicer_lps", "distal.fcsv", ",L4,", ",L3,", r"labels \['L3'\] appear more than once"),
        ("slicer_lps", "distal.fcsv", "88.03,", "nan,", "'L4': position has NaN"),
        ("slicer_lps", "distal.fcsv", "= LPS", "= IJK", "coordinate system 'IJK' is not supported"),
        ("slicer_lps", "distal.fcsv", "# columns = id,x,y,z", "# columns = id,x,y,w", r"lacks \['z'\]"),
        ("slicer_ras", "proximal.mrk.json", '"label": "L2"', '"label": "L1"', "appear more than once"),
        ("slicer_ras", "proximal.mrk.json", '"label": "L2"', '"label": ""', "control point 2 has no label"),
        ("slicer_ras", "proximal.mrk.json", '"positionStatus": "defined"', '"positionStatus": "undefined"',
         "'L1' has no position"),
        ("slicer_ras", "proximal.mrk.json", '"markups": [', '"markups": [[', "invalid JSON"),
    ],
)
def test_bad_files_give_one_line_errors_naming_the_file(tmp_path, variant, name, old, new, message):
    with pytest.raises(InputFileError, match=message) as info:
        read_landmarks(edited_copy(tmp_path, variant, name, old, new))
    assert name in str(info.value) and "\n" not in str(info.value)


def test_a_fragment_given_twice_or_alone_is_refused(tmp_path):
    folder = tmp_path / "twice"
    shutil.copytree(DATA / "slicer_lps", folder)
    shutil.copy(DATA / "slicer_ras" / "proximal.mrk.json", folder / "distal.mrk.json")
    with pytest.raises(InputFileError, match="fragment 'distal' already has landmarks"):
        read_landmarks(files(folder))
    with pytest.raises(InputFileError, match="at least two fragments"):
        read_landmarks([DATA / "slicer_lps" / "distal.fcsv"])
    with pytest.raises(InputFileError, match="not a landmark file"):
        read_landmarks([tmp_path / "notes.txt"])
    with pytest.raises(InputFileError, match="no such file"):
        read_landmarks([tmp_path / "gone.fcsv", DATA / "slicer_lps" / "distal.fcsv"])


def test_landmarks_artefact_pairs_codec_and_errors(tmp_path):
    from bonegraph.artifacts import read_artifact, write_artifact
    from bonegraph.errors import InputDataError

    landmarks = Landmarks.from_dict(
        {"a": {"L1": (1.0, 2.0, 3.0), "L2": (4.0, 5.0, 6.0), "X": (0.0, 0.0, 0.0)},
         "b": {"L2": (7.0, 8.0, 9.0), "L1": (1.5, 2.5, 3.5)}},
        weights={"a": {"L1": 2.0}, "b": {"L1": 3.0}},
    )
    labels, moving, fixed, weights = landmarks.pairs("a", "b")
    assert labels == ("L1", "L2")
    np.testing.assert_array_equal(moving, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(fixed, [[1.5, 2.5, 3.5], [7.0, 8.0, 9.0]])
    np.testing.assert_array_equal(weights, [6.0, 1.0])
    assert landmarks.unpaired() == {"a": ("X",)}
    write_artifact(landmarks, tmp_path)
    again = read_artifact(tmp_path)
    assert again.content_hash() == landmarks.content_hash() and again.to_dict() == landmarks.to_dict()
    with pytest.raises(InputDataError, match="fragment 'a': landmarks \\['L1'\\] have NaN"):
        Landmarks.from_dict({"a": {"L1": (np.nan, 0.0, 0.0)}})
    with pytest.raises(InputDataError, match="need a finite weight > 0"):
        Landmarks.from_dict({"a": {"L1": (0.0, 0.0, 0.0)}}, weights={"a": {"L1": 0.0}})
    with pytest.raises(InputDataError, match="no landmarks for fragment 'c'"):
        landmarks.pairs("a", "c")


def test_transforms_artefact_codec_identity_default_and_rigidity(tmp_path):
    from bonegraph.artifacts import read_artifact, write_artifact
    from bonegraph.artifacts.transform import Transforms
    from bonegraph.errors import InputDataError

    pose = np.eye(4)
    pose[:3, :3] = POSE_ROTATION
    pose[:3, 3] = POSE_SHIFT
    transforms = Transforms.from_dict({"distal": pose, "proximal": np.eye(4)})
    write_artifact(transforms, tmp_path)
    again = read_artifact(tmp_path)
    assert again.names == ("distal", "proximal")
    np.testing.assert_array_equal(again["distal"], pose)
    np.testing.assert_array_equal(transforms["elsewhere"], np.eye(4))  # no entry: stays put
    with pytest.raises(InputDataError, match="fragment 'bad'.*not orthonormal"):
        Transforms.from_dict({"bad": np.diag([2.0, 1.0, 1.0, 1.0])})
