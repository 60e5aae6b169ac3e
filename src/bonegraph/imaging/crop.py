"""imaging/crop.py — index boxes for regions of interest (mm boxes, label bounding boxes)."""

from __future__ import annotations

import numpy as np


def box_from_mm(shape: tuple[int, int, int], index_to_patient: np.ndarray, lo_mm: np.ndarray,
                hi_mm: np.ndarray) -> tuple[slice, slice, slice]:
    """Index slices of the voxels whose centres fall in the LPS box [lo_mm, hi_mm] (3,) each."""
    lo_mm, hi_mm = np.minimum(lo_mm, hi_mm), np.maximum(lo_mm, hi_mm)
    corners = np.array([[x, y, z, 1.0] for x in (lo_mm[0], hi_mm[0]) for y in (lo_mm[1], hi_mm[1])
                        for z in (lo_mm[2], hi_mm[2])])
    index = (np.linalg.inv(index_to_patient) @ corners.T)[:3].T
    start = np.clip(np.ceil(index.min(axis=0) - 1e-6), 0, shape).astype(int)
    stop = np.clip(np.floor(index.max(axis=0) + 1e-6) + 1, 0, shape).astype(int)
    if (stop <= start).any():
        raise ValueError("the region of interest does not overlap the volume")
    return tuple(slice(a, b) for a, b in zip(start, stop, strict=True))


def box_around(mask: np.ndarray, spacing_mm: np.ndarray, margin_mm: float) -> tuple[slice, slice, slice]:
    """Index slices of the bounding box of ``mask`` (bool (n0, n1, n2)) grown by ``margin_mm``."""
    present = [np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis))) for axis in range(3)]
    if any(len(p) == 0 for p in present):
        raise ValueError("the mask is empty")
    margin = np.ceil(margin_mm / np.asarray(spacing_mm)).astype(int)
    return tuple(slice(max(p[0] - m, 0), min(p[-1] + m + 1, n))
                 for p, m, n in zip(present, margin, mask.shape, strict=True))


def shifted_origin(origin_mm: np.ndarray, direction: np.ndarray, spacing_mm: np.ndarray,
                   box: tuple[slice, slice, slice]) -> np.ndarray:
    """(3,) LPS origin of the cropped grid starting at ``box``."""
    start = np.array([s.start for s in box], dtype=np.float64)
    return origin_mm + direction @ (start * spacing_mm)
