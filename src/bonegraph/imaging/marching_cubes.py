"""imaging/marching_cubes.py — closed, outward-oriented surfaces of labelled voxels, in patient mm.

Each label is meshed in its own padded bounding box (so the surface is closed at the
volume border and other labels never leak in) with scikit-image marching cubes using the
true voxel spacing; vertices go to patient LPS mm through origin and direction; faces are
wound so normals point outwards (positive enclosed volume, also for left-handed grids).

Two scalar fields:
- ``mask``: the 0/1 label mask at level 0.5 (vertices on edge midpoints, never on a voxel).
- ``half_max`` (needs the HU volume): sub-voxel surfaces where the HU crosses half-way between
  the local bone value (maximum of the label's voxels in the 3³ neighbourhood) and the local
  background (minimum of the other voxels there). This removes most of the outward bias of a
  global threshold on high-contrast (cortical) edges: a 200 HU mask puts a 1500 HU cortex
  ~0.4 voxel too far out. Every voxel of the mask stays inside (so filled marrow pores give
  no internal surface and the surface never cuts into the mask) and the surface moves at most
  one voxel outside it. Exception: one-voxel-thin slivers at strong cortical edges (level >=
  threshold + 400 HU), the partial-volume tips of acute fracture edges, may be cut off by the
  half-max, so such edges do not come out ~1 voxel too long. Where the local contrast is low
  (cancellous fracture faces, level < threshold + 150 HU) and where another label touches,
  the mask decides, at mid-voxel (touching fragments share that boundary, no overlap). Specks
  and enclosed cavities of the field are removed, so each connected piece is one closed shell.
  The iso-level is offset by 0.25 HU so integer HU never puts a vertex exactly on a voxel
  (zero-area faces).

Both fields cap a bone cut by the field of view half a voxel beyond the outermost slice (or
row, column), where the scan's voxels end: beyond the scan the field is minus the field of the
nearest scanned voxel, and no HU from beyond the scan enters a local level.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

PAD = 2
HALF_MAX_OFFSET_HU = 0.25
MIN_CONTRAST_HU = 150.0   # half-max level must exceed the threshold by this to refine the surface
MASK_FIELD_HU = 300.0     # field magnitude where the mask decides (similar to cortical gradients)
SLIVER_CONTRAST_HU = 400.0  # one-voxel slivers are refined only at such strong (cortical) edges


def _padded_box(shape: tuple[int, ...], box: tuple[slice, ...]) -> tuple[tuple[slice, ...], np.ndarray]:
    """Box grown by PAD voxels (clipped to the volume) and the padding still missing per side (3, 2)."""
    grown, missing = [], []
    for s, n in zip(box, shape, strict=True):
        a, b = s.start - PAD, s.stop + PAD
        grown.append(slice(max(a, 0), min(b, n)))
        missing.append((max(-a, 0), max(b - n, 0)))
    return tuple(grown), np.array(missing)


def _scanned(shape: tuple[int, ...], missing: np.ndarray) -> tuple[slice, ...]:
    """The part of a padded box of ``shape`` that lies inside the scan (``missing``: (3, 2) voxels)."""
    return tuple(slice(a, n - b) for (a, b), n in zip(missing, shape, strict=True))


def _half_max_field(inside: np.ndarray, hu: np.ndarray, threshold_hu: float, others: np.ndarray,
                    missing: np.ndarray) -> np.ndarray:
    """(n0, n1, n2) float32 field, > 0 inside, crossing 0 at the local half-maximum (see module).

    ``others`` marks voxels of other labels: where two labels touch, the surface is put
    mid-voxel on their common boundary, so touching fragments meet without overlapping.
    ``missing`` (3, 2) counts the padding voxels per side that lie beyond the scan.
    """
    from scipy import ndimage

    hu = hu.astype(np.float32)
    scan = _scanned(inside.shape, missing)
    beyond = np.ones(inside.shape, bool)
    beyond[scan] = False
    core = ndimage.binary_erosion(inside, border_value=0)
    far = ~ndimage.binary_dilation(inside)
    band = ~core & ~far
    bone = ndimage.maximum_filter(np.where(inside, hu, -np.inf), size=3)
    background = ndimage.minimum_filter(np.where(inside | beyond, np.inf, hu), size=3)
    level = np.full(inside.shape, np.nan, np.float32)
    level[band] = 0.5 * (bone[band] + background[band])
    usable = band & ~beyond & np.isfinite(level)
    # every voxel takes the level of its nearest band voxel
    nearest = ndimage.distance_transform_edt(~usable, return_distances=False, return_indices=True)
    level = level[tuple(nearest)]
    field = hu - level - HALF_MAX_OFFSET_HU
    # low contrast (cancellous fracture faces, filled pores): the mask decides, at mid-voxel
    weak = level < threshold_hu + MIN_CONTRAST_HU
    field[weak] = np.where(inside[weak], MASK_FIELD_HU, -MASK_FIELD_HU)
    outside = ~inside
    sliver = np.zeros_like(inside)
    for axis in range(3):    # one voxel thick across some axis: a partial-volume tip, may be cut off
        sliver |= np.roll(outside, 1, axis) & np.roll(outside, -1, axis)
    kept = inside & ~(sliver & (level >= threshold_hu + SLIVER_CONTRAST_HU))
    field[kept] = np.maximum(field[kept], 1.0)   # elsewhere the surface never cuts into the mask
    field[far] = np.minimum(field[far], -1.0)
    if others.any():
        field[inside & ndimage.binary_dilation(others)] = MASK_FIELD_HU
        field[others] = -MASK_FIELD_HU
    field[beyond] = -np.abs(np.pad(field[scan], missing, mode="edge"))[beyond]   # caps at mid-voxel
    return _single_solid(field)


def _single_solid(field: np.ndarray) -> np.ndarray:
    """Drop specks (positive parts < 1 % of the largest) and fill enclosed negative cavities."""
    from scipy import ndimage

    parts, n = ndimage.label(field > 0)
    if n == 0:
        return field
    sizes = np.bincount(parts.ravel())
    sizes[0] = 0
    kept = (sizes >= 0.01 * sizes.max())[parts]
    field[(parts > 0) & ~kept] = -1.0
    field[ndimage.binary_fill_holes(kept) & ~kept] = 1.0
    return field


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def label_surface(
    labels: np.ndarray,
    label: int,
    box: tuple[slice, slice, slice],
    index_to_patient: np.ndarray,
    *,
    hu: np.ndarray | None = None,
    field: Literal["mask", "half_max"] = "mask",
    threshold_hu: float = 200.0,
    step_size: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Surface of ``labels == label`` inside index ``box``.

    Returns (vertices (n, 3) float64 LPS mm, faces (m, 3) int32), outward wound.

    ``index_to_patient`` is the (4, 4) voxel-index → LPS affine of the grid; ``hu`` the CT on the
    same grid (needed for ``field="half_max"``).
    """
    from skimage.measure import marching_cubes

    grown, missing = _padded_box(labels.shape, box)
    local = np.pad(labels[grown], missing)
    inside = local == label
    if field == "half_max":
        if hu is None:
            raise ValueError("field='half_max' needs the HU volume")
        others = (local != 0) & ~inside
        values = _half_max_field(inside, np.pad(hu[grown], missing), threshold_hu, others, missing)
        level = 0.0
    else:
        values = inside.astype(np.float32)
        level = 0.5
    vertices, faces, _, _ = marching_cubes(values, level=level, step_size=step_size,
                                           allow_degenerate=False)
    start = np.array([s.start for s in grown], dtype=np.float64) - missing[:, 0]
    vertices = (vertices + start) @ index_to_patient[:3, :3].T + index_to_patient[:3, 3]
    faces = faces.astype(np.int32)
    if len(faces) and _signed_volume(vertices, faces) < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces
