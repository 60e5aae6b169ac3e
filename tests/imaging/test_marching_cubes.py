"""imaging/marching_cubes.py: closed outward surfaces in patient mm, sub-voxel half-max placement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from bonegraph.artifacts.volume import LabelMap
from bonegraph.imaging.marching_cubes import label_surface


def edges_shared_twice(faces: np.ndarray) -> bool:
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def signed_volume(vertices, faces):
    tri = vertices[faces]
    return np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6


def face_areas(vertices, faces):
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


# a left-handed grid (slice, row, column) = (S, P, L) with anisotropic spacing, as from DICOM
SPACING = np.array([0.8, 0.5, 0.4])
ORIGIN = np.array([10.0, -20.0, 300.0])
DIRECTION = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
CENTRE_MM = np.array([22.8, -4.0, 320.0])  # LPS, voxel (25, 32, 32)


@pytest.fixture(scope="module")
def grid():
    return LabelMap(np.zeros((50, 64, 64), np.int32), SPACING, ORIGIN, DIRECTION)


def distance_to_centre(grid) -> np.ndarray:
    index = np.indices(grid.shape).reshape(3, -1).T
    patient = index @ grid.index_to_patient()[:3, :3].T + grid.origin_mm
    return np.linalg.norm(patient - CENTRE_MM, axis=1).reshape(grid.shape)


def test_mask_surface_is_closed_outward_and_in_patient_mm(grid):
    labels = (distance_to_centre(grid) <= 8.0).astype(np.int32) * 3
    box = ndimage.find_objects(labels)[2]
    vertices, faces = label_surface(labels, 3, box, grid.index_to_patient())
    assert edges_shared_twice(faces)
    assert signed_volume(vertices, faces) > 0                       # outward on a left-handed grid
    np.testing.assert_allclose(vertices.mean(axis=0), CENTRE_MM, atol=0.1)
    np.testing.assert_allclose(np.linalg.norm(vertices - CENTRE_MM, axis=1).mean(), 8.0, atol=0.3)
    assert face_areas(vertices, faces).min() > 0
    coarse, coarse_faces = label_surface(labels, 3, box, grid.index_to_patient(), step_size=2)
    assert len(coarse_faces) < len(faces) / 2 and edges_shared_twice(coarse_faces)


def test_label_touching_the_volume_border_is_still_closed(grid):
    labels = np.zeros(grid.shape, np.int32)
    labels[:10, :20, :20] = 1
    vertices, faces = label_surface(labels, 1, ndimage.find_objects(labels)[0], grid.index_to_patient())
    assert edges_shared_twice(faces)
    assert signed_volume(vertices, faces) == pytest.approx(10 * 20 * 20 * np.prod(SPACING), rel=0.05)


def test_half_max_recovers_a_partial_volume_ball_better_than_the_mask(grid):
    radius = 7.3
    distance = distance_to_centre(grid)
    occupancy = np.clip(0.5 - (distance - radius) / SPACING.mean(), 0, 1)
    hu = np.rint(40 + 1460 * occupancy).astype(np.int16)             # integer HU
    labels = (hu >= 200).astype(np.int32)
    box = ndimage.find_objects(labels)[0]
    truth = 4 / 3 * np.pi * radius**3
    mask_v, mask_f = label_surface(labels, 1, box, grid.index_to_patient())
    vertices, faces = label_surface(labels, 1, box, grid.index_to_patient(), hu=hu, field="half_max")
    assert edges_shared_twice(faces)
    assert face_areas(vertices, faces).min() > 0                      # no zero-area faces on integer HU
    radial = np.linalg.norm(vertices - CENTRE_MM, axis=1)
    assert np.abs(radial - radius).max() < 0.25
    half_max_error = abs(signed_volume(vertices, faces) / truth - 1)
    mask_error = signed_volume(mask_v, mask_f) / truth - 1            # the 200 HU mask is too big
    assert half_max_error < 0.03 and half_max_error < mask_error / 2


def test_half_max_needs_the_ct(grid):
    labels = (distance_to_centre(grid) <= 5.0).astype(np.int32)
    with pytest.raises(ValueError, match="needs the HU"):
        label_surface(labels, 1, ndimage.find_objects(labels)[0], grid.index_to_patient(), field="half_max")


def test_marrow_cavity_gives_no_internal_shell(grid):
    distance = distance_to_centre(grid)
    hu = np.where(distance <= 9.0, 1500, 40).astype(np.int16)
    hu[distance <= 6.0] = 20                                         # marrow, filled in the mask
    labels = (distance <= 9.0).astype(np.int32)
    vertices, faces = label_surface(labels, 1, ndimage.find_objects(labels)[0], grid.index_to_patient(),
                                    hu=hu, field="half_max")
    assert np.linalg.norm(vertices - CENTRE_MM, axis=1).min() > 8.0
    assert edges_shared_twice(faces)


def test_touching_labels_meet_mid_voxel_without_overlap(grid):
    labels = np.zeros(grid.shape, np.int32)
    labels[10:30, 10:40, 10:30] = 1
    labels[10:30, 10:40, 30:50] = 2                                   # touch across column 29.5
    hu = np.where(labels > 0, 1500, 40).astype(np.int16)
    affine = grid.index_to_patient()
    boxes = ndimage.find_objects(labels)
    contact_x = affine[0, 2] * 29.5 + affine[0, 3]                    # LPS x of the shared face
    one, one_f = label_surface(labels, 1, boxes[0], affine, hu=hu, field="half_max")
    two, two_f = label_surface(labels, 2, boxes[1], affine, hu=hu, field="half_max")
    assert one[:, 0].max() == pytest.approx(contact_x, abs=1e-9)
    assert two[:, 0].min() == pytest.approx(contact_x, abs=1e-9)
    assert edges_shared_twice(one_f) and edges_shared_twice(two_f)


def test_half_max_trims_the_partial_volume_tip_of_an_acute_edge():
    """A 60 degree wedge of cortex: the 200 HU mask runs 0.4 mm past the true edge (x = 0)."""
    spacing, half_angle = 0.5, np.radians(30.0)
    grid = LabelMap(np.zeros((24, 48, 40), np.int32), (spacing,) * 3, (-5.85, -12.0, -6.0), np.eye(3))
    index = np.indices(grid.shape).reshape(3, -1).T
    x, y, z = (index @ grid.index_to_patient()[:3, :3].T + grid.origin_mm).T
    sides = np.maximum(x * np.sin(half_angle) + y * np.cos(half_angle),
                       x * np.sin(half_angle) - y * np.cos(half_angle))
    distance = np.maximum.reduce([sides, -x - 4.0, np.abs(z) - 4.0])
    occupancy = np.clip(0.5 - distance / spacing, 0, 1).reshape(grid.shape)
    hu = np.rint(40 + 1460 * occupancy).astype(np.int16)
    labels = (hu >= 200).astype(np.int32)
    box = ndimage.find_objects(labels)[0]
    affine = grid.index_to_patient()
    mask_tip = label_surface(labels, 1, box, affine)[0][:, 0].max()
    vertices, faces = label_surface(labels, 1, box, affine, hu=hu, field="half_max")
    assert mask_tip > 0.3
    assert vertices[:, 0].max() < 0.1              # 0.15 without trimming the one-voxel sliver
    assert edges_shared_twice(faces)


def test_bone_cut_by_the_field_of_view_is_capped_half_a_voxel_beyond_the_scan(grid):
    """A cortical cylinder along the slice axis, cut by both end slices and by the first row:
    the half-max surface ends half a voxel beyond the outermost slice and row, as the voxels do."""
    radius = 6.2
    index = np.indices(grid.shape).reshape(3, -1).T * SPACING
    axis_mm = np.array([0.0, 1.5, 32.0]) * SPACING                 # centre 1.5 rows from the border
    radial = np.linalg.norm(index[:, 1:] - axis_mm[1:], axis=1).reshape(grid.shape)
    occupancy = np.clip(0.5 - (radial - radius) / SPACING[1:].mean(), 0, 1)
    hu = np.rint(40 + 1460 * occupancy).astype(np.int16)
    labels = (hu >= 200).astype(np.int32)
    affine = grid.index_to_patient()
    vertices, faces = label_surface(labels, 1, ndimage.find_objects(labels)[0], affine, hu=hu,
                                    field="half_max")
    assert edges_shared_twice(faces) and face_areas(vertices, faces).min() > 0
    local = (vertices - affine[:3, 3]) @ np.linalg.inv(affine[:3, :3]).T     # back to voxel index
    n_slices = grid.shape[0]
    assert local[:, 0].min() == pytest.approx(-0.5, abs=1e-6)               # caps at mid-voxel
    assert local[:, 0].max() == pytest.approx(n_slices - 0.5, abs=1e-6)
    assert local[:, 1].min() == pytest.approx(-0.5, abs=1e-6)               # the row border too
    scanned_area = np.pi * radius**2 - _circle_cap_area(radius, radius - (1.5 + 0.5) * SPACING[1])
    truth = scanned_area * n_slices * SPACING[0]
    assert signed_volume(vertices, faces) == pytest.approx(truth, rel=0.03)


def _circle_cap_area(radius: float, height: float) -> float:
    """Area (mm²) of the segment of a circle of ``radius`` cut off by a chord ``height`` from its edge."""
    d = radius - height
    return radius**2 * np.arccos(d / radius) - d * np.sqrt(radius**2 - d**2)
