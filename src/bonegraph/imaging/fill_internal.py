"""imaging/fill_internal.py — close the cortical shell and fill the interior of a bone mask.

Marrow and low-density cancellous bone fall below a bone threshold; left as they are they
produce internal surfaces (a mesh inside the mesh). A morphological closing with a ball of
``closing_mm`` (exact, by Euclidean distance transforms in mm) bridges pores and cortical
gaps narrower than 2 × ``closing_mm``; 3D hole filling then fills every cavity enclosed by
bone. Separate fragments closer than 2 × ``closing_mm`` merge, so keep it below half the
narrowest fracture gap.
"""

from __future__ import annotations

import numpy as np

from bonegraph.imaging.crop import box_around

SMALL_BALL_VOXELS = 400   # up to this many voxels in the ball, structuring elements beat the EDT


def ball_in_mm(spacing_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Bool structuring element: offsets whose length in mm is <= ``radius_mm``."""
    half = np.floor(radius_mm / np.asarray(spacing_mm)).astype(int)
    offsets = np.indices(2 * half + 1).reshape(3, -1).T - half
    inside = np.linalg.norm(offsets * spacing_mm, axis=1) <= radius_mm
    return inside.reshape(2 * half + 1)


def closing(mask: np.ndarray, spacing_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Binary closing of ``mask`` (bool (n0, n1, n2)) by a ball of ``radius_mm``; same shape.

    Small balls use a structuring element, large ones two Euclidean distance transforms; both
    give exactly {x : every ball of radius_mm holding x meets the mask}.
    """
    from scipy import ndimage

    spacing_mm = np.asarray(spacing_mm, dtype=np.float64)
    if radius_mm <= 0 or not mask.any():
        return mask.copy()
    pad = int(np.ceil(radius_mm / np.min(spacing_mm))) + 1
    padded = np.pad(mask, pad)
    ball = ball_in_mm(spacing_mm, radius_mm)
    if ball.sum() <= SMALL_BALL_VOXELS:
        closed = ndimage.binary_erosion(ndimage.binary_dilation(padded, ball), ball, border_value=1)
    else:
        dilated = ndimage.distance_transform_edt(~padded, sampling=spacing_mm) <= radius_mm
        closed = ndimage.distance_transform_edt(dilated, sampling=spacing_mm) > radius_mm
    return closed[pad:-pad, pad:-pad, pad:-pad] | mask


def fill_internal(mask: np.ndarray, spacing_mm: np.ndarray, closing_mm: float = 1.0) -> np.ndarray:
    """``mask`` closed by ``closing_mm`` and with enclosed cavities filled; bool, same shape.

    Work is done in the bounding box of the mask, so large empty fields of view are cheap.
    """
    from scipy import ndimage

    spacing_mm = np.asarray(spacing_mm, dtype=np.float64)
    out = np.zeros_like(mask, dtype=bool)
    if not mask.any():
        return out
    box = box_around(mask, spacing_mm, 0.0)
    local = closing(mask[box], spacing_mm, closing_mm)
    out[box] = ndimage.binary_fill_holes(local)
    return out
