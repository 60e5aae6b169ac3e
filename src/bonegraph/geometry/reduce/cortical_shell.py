"""geometry/reduce/cortical_shell.py — find a fragment's fracture surface from its CT: faces with no cortex beneath.

A bone's outer surface is a shell of dense cortical bone; a fracture exposes the cancellous bone
inside, several hundred HU less dense. Per face, the CT is sampled (trilinear) along the inward
normal (the mean of its corners' area-weighted vertex normals, so the marching-cubes staircase does
not tilt it): the *shell HU* is the densest sample at ``SHELL_MM`` (0.5–1.5 mm) below the face,
the *core HU* the densest at ``CORE_MM`` (3–5 mm). Under the cortex the shell is denser than the
core, even where the cortex is thin and old (pelvis: 400–700 HU after partial volume); under a
fracture it is not. A face is a fracture candidate when its shell HU is below ``cortical_hu`` and
exceeds its core HU by less than ``contrast_hu``; the candidates are tidied as
the roughness path tidies its rough faces (``fracture_surface.tidy_surface``: closed by vertex
rings, patches under ``min_area_mm2`` dropped). The staircase that makes every face of a voxel
mesh look rough to a quadric fit leaves the HU beneath untouched. Precision and recall against
the voxel contacts of FracSegNet's fragment labels: ``bench/bench_fracture_hu.py``.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.reduce.fracture_surface import smooth_face_normals, tidy_surface

SHELL_MM = (0.5, 1.0, 1.5)  # depths below the face where the cortex's peak lies
CORE_MM = (3.0, 4.0, 5.0)   # depths below the face in the cancellous core (or out through a thin plate)


def shell_hu(vertices: np.ndarray, faces: np.ndarray, voxels: np.ndarray, index_to_patient: np.ndarray,
             depths_mm: tuple[float, ...] = SHELL_MM) -> np.ndarray:
    """(m,) float32 HU: the densest CT sample at ``depths_mm`` beneath each face of (``vertices`` (n, 3) LPS mm,
    ``faces`` (m, 3), outward) in ``voxels`` (HU on the grid ``index_to_patient`` (4, 4) maps to LPS mm)."""
    return samples_beneath(vertices, faces, voxels, index_to_patient, depths_mm).max(axis=0)


def samples_beneath(vertices: np.ndarray, faces: np.ndarray, voxels: np.ndarray, index_to_patient: np.ndarray,
                    depths_mm: tuple[float, ...]) -> np.ndarray:
    """(len(depths_mm), m) float32 HU: the CT (trilinear) at each of ``depths_mm`` beneath each face
    (arguments as for ``shell_hu``); the volume is read as it is, not copied."""
    from scipy.ndimage import map_coordinates

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    normals = smooth_face_normals(vertices, faces)
    centroids = vertices[faces].mean(axis=1)
    points = centroids[None] - np.asarray(depths_mm, dtype=np.float64)[:, None, None] * normals[None]
    to_index = np.linalg.inv(index_to_patient)
    index = points.reshape(-1, 3) @ to_index[:3, :3].T + to_index[:3, 3]
    samples = map_coordinates(np.asarray(voxels), index.T, output=np.float32, order=1, mode="nearest")
    return samples.reshape(len(depths_mm), len(faces))


def cortex_free_faces(
    vertices: np.ndarray,
    faces: np.ndarray,
    voxels: np.ndarray,
    index_to_patient: np.ndarray,
    *,
    cortical_hu: float = 700.0,
    contrast_hu: float = 150.0,
    close_rings: int = 1,
    min_area_mm2: float = 20.0,
) -> np.ndarray:
    """(m,) bool: the faces of (``vertices`` (n, 3) LPS mm, ``faces`` (m, 3)) with no cortex beneath them in the
    CT (``voxels``, ``index_to_patient`` as for ``shell_hu``): shell HU below ``cortical_hu`` and less than
    ``contrast_hu`` above the core HU."""
    faces = np.asarray(faces, dtype=np.int64)
    samples = samples_beneath(vertices, faces, voxels, index_to_patient, SHELL_MM + CORE_MM)  # one pass
    shell, core = samples[: len(SHELL_MM)].max(axis=0), samples[len(SHELL_MM) :].max(axis=0)
    soft = (shell < cortical_hu) & (shell - core < contrast_hu)
    return tidy_surface(vertices, faces, soft, close_rings, min_area_mm2)
