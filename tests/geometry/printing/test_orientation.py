"""The resting face on shapes with a known answer: a half cylinder, a cube with a fracture face,
a cone; the rotation sets the chosen face on z = 0 facing down."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.geometry.printing.orientation import down_to_minus_z, print_orientation, resting_candidates


def half_cylinder(radius: float = 10.0, length: float = 30.0):
    """A half cylinder along z (the hull of two half-disc profiles): its flat face in the plane x = 0
    (outward normal −x), the round side towards +x."""
    t = np.linspace(-np.pi / 2, np.pi / 2, 33)
    profile = np.stack([radius * np.cos(t), radius * np.sin(t)], axis=1)
    points = np.concatenate([np.column_stack([profile, np.full(len(t), z)]) for z in (0.0, length)])
    hull = trimesh.Trimesh(points).convex_hull
    return np.asarray(hull.vertices), np.asarray(hull.faces)


def test_a_half_cylinder_lies_on_its_flat_face():
    v, f = half_cylinder()
    rotation, numbers = print_orientation(v, f)
    assert rotation @ np.array([-1.0, 0.0, 0.0]) == pytest.approx([0.0, 0.0, -1.0], abs=1e-9)
    assert numbers["overhang_mm2"] == pytest.approx(0.0, abs=1.0)
    assert numbers["contact_mm2"] == pytest.approx(20.0 * 30.0, rel=1e-6)


def test_a_cube_does_not_rest_on_its_fracture_face_and_prefers_it_up():
    box = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    fracture = np.asarray(box.face_normals)[:, 2] < -0.9  # the bottom face (−z) is a fracture surface
    rotation, numbers = print_orientation(v, f, fracture)
    down = rotation.T @ np.array([0.0, 0.0, -1.0])  # the part's own direction that now points down
    assert down[2] > -0.5  # not the fracture face
    assert numbers["fracture_down_mm2"] == 0.0 and numbers["contact_mm2"] == pytest.approx(100.0)
    _, plain = print_orientation(v, f)
    assert plain["contact_mm2"] == pytest.approx(100.0)  # any face will do without the fracture


def test_a_cone_stands_on_its_base_not_its_flank():
    cone = trimesh.creation.cone(radius=10.0, height=30.0, sections=48)
    v, f = np.asarray(cone.vertices), np.asarray(cone.faces)
    rotation, numbers = print_orientation(v, f)
    assert rotation @ np.array([0.0, 0.0, -1.0]) == pytest.approx([0.0, 0.0, -1.0], abs=1e-9)
    assert numbers["com_height_mm"] == pytest.approx(7.5, rel=1e-3)  # a cone's centroid: h / 4


def test_hull_faces_in_one_plane_are_one_candidate():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    normals, areas = resting_candidates(np.asarray(box.vertices))
    assert len(normals) == 6 and areas.sum() == pytest.approx(2 * (2 + 3 + 6))
    assert areas[:2] == pytest.approx([6.0, 6.0])


@pytest.mark.parametrize("d", [(0, 0, -1), (0, 0, 1), (1, 0, 0), (0.3, -0.4, 0.866)])
def test_down_to_minus_z_is_a_rotation_taking_the_direction_down(d):
    d = np.asarray(d, float) / np.linalg.norm(d)
    r = down_to_minus_z(d)
    assert r @ d == pytest.approx([0, 0, -1], abs=1e-12)
    assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
