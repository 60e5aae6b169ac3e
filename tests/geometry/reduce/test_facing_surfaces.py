"""Fracture faces of fragments as scanned: the faces that face a neighbour across the fracture gap."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.facing_surfaces import facing_faces
from bonegraph.geometry.reduce.rigid_transform import apply_transform, from_rotation_translation
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from fracture_cases import shaft_cylinder, split_by_height_field


def waves(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.0 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.5 * np.sin((x + y) / 2.0)


@pytest.fixture(scope="module")
def broken_shaft():
    """(intact cylinder, lower part, upper part) of a shaft cut across at z = 30 mm by ``waves``."""
    cylinder = shaft_cylinder()
    lower, upper = split_by_height_field(*cylinder, 30.0, waves, refine=80)
    return cylinder, lower, upper


def cut_faces(cylinder, part) -> tuple[np.ndarray, np.ndarray]:
    """(m,) bool twice: the faces of ``part`` off the intact cylinder's surface (the fracture surface), and
    those with the ring of cortex faces along it (the rim, which touches the other part's rim)."""
    cut = SurfaceQuery(*cylinder).distance(part[0][part[1]].mean(axis=1)) > 1e-3
    on_cut = np.zeros(len(part[0]), dtype=bool)
    on_cut[part[1][cut].ravel()] = True
    return cut, on_cut[part[1]].any(axis=1)


def opened(part, gap_mm: float, tilt_deg: float = 0.0):
    """``part`` pushed up the shaft by ``gap_mm`` and tilted by ``tilt_deg`` about x through the cut."""
    tilt = from_rotation_translation(Rotation.from_euler("x", tilt_deg, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    about_cut = from_rotation_translation(np.eye(3), [0.0, 0.0, 30.0])
    pose = about_cut @ tilt @ np.linalg.inv(about_cut)
    pose[2, 3] += gap_mm
    return apply_transform(pose, part[0]), part[1]


@pytest.mark.parametrize(("gap_mm", "tilt_deg"), [(0.0, 0.0), (2.0, 0.0), (2.5, 6.0)])
def test_the_faces_facing_the_other_fragment_are_the_fracture_surface(broken_shaft, gap_mm, tilt_deg):
    cylinder, lower, upper = broken_shaft
    found = facing_faces({"lower": lower, "upper": opened(upper, gap_mm, tilt_deg)}, gap_mm=6.0)
    for name, part in (("lower", lower), ("upper", upper)):
        (cut, with_rim), area = cut_faces(cylinder, part), face_areas(*part)
        precision = area[found[name] & with_rim].sum() / area[found[name]].sum()
        recall = area[found[name] & cut].sum() / area[cut].sum()
        assert precision > 0.95 and recall > 0.95, (name, precision, recall)


def test_fragments_further_apart_than_the_gap_or_alone_have_no_facing_faces(broken_shaft):
    _, lower, upper = broken_shaft
    found = facing_faces({"lower": lower, "upper": opened(upper, 10.0)}, gap_mm=6.0)
    assert not found["lower"].any() and not found["upper"].any()
    assert not facing_faces({"lower": lower}, gap_mm=6.0)["lower"].any()
