"""Fracture surface from the CT: a tube of bone (cortical shell, cancellous core) cut by a rough surface; the faces
with no cortex beneath are the cut, whatever the staircase of the mesh."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.cortical_shell import cortex_free_faces, shell_hu
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
from fracture_cases import split_by_height_field

RADIUS_MM = 12.0
CORTEX_MM = 1.5
SPACING_MM = 0.5


def rough(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.2 * np.sin(x / 3.0) * np.cos(y / 4.0) + 0.8 * np.sin((x + y) / 2.0)


def bone_ct(cortical_hu: float, cancellous_hu: float) -> tuple[np.ndarray, np.ndarray]:
    """(voxels HU, index_to_patient (4, 4)) of the intact cylinder (z 0..60 mm, r 12 mm) on a 0.5 mm grid whose
    axes are (z, y, x), as a DICOM stack's are: a cortical shell 1.5 mm thick around a cancellous core, 0 HU
    outside."""
    z, y, x = np.meshgrid(*(np.arange(n) * SPACING_MM + o for n, o in ((130, -2.5), (56, -14.0), (56, -14.0))),
                          indexing="ij")
    r = np.hypot(x, y)
    inside = (r <= RADIUS_MM) & (z >= 0) & (z <= 60)
    cortex = inside & ((r >= RADIUS_MM - CORTEX_MM) | (z <= CORTEX_MM) | (z >= 60 - CORTEX_MM))
    voxels = np.where(cortex, cortical_hu, np.where(inside, cancellous_hu, 0.0)).astype(np.float32)
    affine = np.zeros((4, 4))
    affine[0, 2] = affine[1, 1] = affine[2, 0] = SPACING_MM  # index (i0, i1, i2) = (z, y, x)
    affine[:3, 3] = (-14.0, -14.0, -2.5)
    affine[3, 3] = 1.0
    return voxels, affine


@pytest.fixture(scope="module")
def upper():
    import manifold3d

    mesh = manifold3d.Manifold.cylinder(60.0, RADIUS_MM, RADIUS_MM, 96).refine_to_length(1.2).to_mesh64()
    vertices = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    _, part = split_by_height_field(vertices, np.asarray(mesh.tri_verts).astype(np.int32), 30.0, rough, refine=80)
    cut = SurfaceQuery(vertices, np.asarray(mesh.tri_verts)).distance(part[0][part[1]].mean(axis=1)) > 1e-3
    return part, cut


@pytest.mark.parametrize(("cortical_hu", "cancellous_hu"), [(1500.0, 250.0), (800.0, 150.0)])
def test_the_faces_with_no_cortex_beneath_are_the_cut(upper, cortical_hu, cancellous_hu):
    (vertices, faces), cut = upper
    voxels, affine = bone_ct(cortical_hu, cancellous_hu)
    found = cortex_free_faces(vertices, faces, voxels, affine)
    area = face_areas(vertices, faces)
    precision = area[found & cut].sum() / area[found].sum()
    recall = area[found & cut].sum() / area[cut].sum()
    # the cut's rim through the shell (r 10.5..12 mm, 23 % of its area) has cortex beneath: not found
    assert precision > 0.95 and recall > 0.7, (precision, recall)


def test_shell_hu_reads_the_cortex_beneath_a_face(upper):
    (vertices, faces), cut = upper
    voxels, affine = bone_ct(1500.0, 250.0)
    shell = shell_hu(vertices, faces, voxels, affine)
    side = ~cut & (np.abs(vertices[faces].mean(axis=1)[:, 2] - 45.0) < 5.0)  # cortex away from the cut and ends
    assert np.median(shell[side]) > 1400.0
    assert np.median(shell[cut]) < 300.0
