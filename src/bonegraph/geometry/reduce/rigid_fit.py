"""geometry/reduce/rigid_fit.py — least-squares rigid transform between paired points (weighted Kabsch).

Given moving points ``m`` (k, 3) and fixed points ``f`` (k, 3) mm with weights ``w`` (k,),
find the rotation ``R`` and translation ``t`` minimising ``sum w_i |R m_i + t - f_i|^2``
(Arun / Kabsch / Umeyama by SVD of the weighted cross-covariance). Unless reflections are
allowed, ``det R = +1`` is enforced (the reflection guard). The fiducial registration error
(FRE) is the distance ``|R m_i + t - f_i|`` per pair and its RMS.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.reduce.rigid_transform import from_rotation_translation
from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, array_type
from bonegraph.geometry.spatial.kernels import kernel

# Point sets whose second principal extent is below this fraction of the first are collinear.
COLLINEAR_RATIO = 1e-3


@dataclass(frozen=True)
class RigidFit:
    """``matrix`` (4, 4) float64 moving→fixed; ``fre_mm`` (k,) per pair; ``fre_rms_mm``."""

    matrix: np.ndarray
    fre_mm: np.ndarray
    fre_rms_mm: float
    reflection: bool


def fit_rigid(
    moving: np.ndarray,
    fixed: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    allow_reflection: bool = False,
    where: str = "paired points",
    labels: Sequence[str] | None = None,
) -> RigidFit:
    """Best rigid map of ``moving`` (k, 3) mm onto ``fixed`` (k, 3) mm, weights (k,) > 0.

    ``where`` (e.g. "fragment 'distal' onto 'proximal'") and ``labels`` (k,) name the
    input in the ``InputDataError`` raised for fewer than 3 pairs, NaN or collinear points.
    """
    moving = np.ascontiguousarray(moving, dtype=np.float64)
    fixed = np.ascontiguousarray(fixed, dtype=np.float64)
    k = len(moving)
    if moving.shape != fixed.shape or moving.ndim != 2 or moving.shape[1:] != (3,):
        raise InputDataError(f"{where}: moving and fixed points must both be (k, 3), "
                             f"got {moving.shape} and {fixed.shape}")
    w = np.ones(k) if weights is None else np.ascontiguousarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (k,):
        raise InputDataError(f"{where}: need one weight per pair ({k}), got {w.shape}")
    if not (np.isfinite(moving).all() and np.isfinite(fixed).all() and np.isfinite(w).all()):
        bad = ~(np.isfinite(moving).all(axis=1) & np.isfinite(fixed).all(axis=1) & np.isfinite(w))
        raise InputDataError(f"{where}: points {_names(labels, bad)} have NaN or infinite values")
    if (w <= 0).any():
        raise InputDataError(f"{where}: points {_names(labels, w <= 0)} have a weight <= 0")
    if k < 3:
        raise InputDataError(f"{where}: {k} paired points {_names(labels, np.ones(k, bool))} are too few; "
                             "place at least 3 landmarks with the same labels on both fragments")

    centre_m, centre_f, cross = _weighted_moments(moving, fixed, w)
    u, singular, vt = np.linalg.svd(cross)
    # for matching sets cross ~ R @ covariance, so its singular values are squared extents
    if singular[1] <= COLLINEAR_RATIO**2 * singular[0]:
        raise InputDataError(f"{where}: the {_flat_side(moving, fixed, w)} points "
                             f"{_names(labels, np.ones(k, bool))} are collinear or coincident; "
                             "add a landmark off their line")
    if not allow_reflection and np.linalg.det(vt.T @ u.T) < 0:
        vt[2] *= -1.0
    rotation = vt.T @ u.T
    matrix = from_rotation_translation(rotation, centre_f - rotation @ centre_m)
    fre = _residuals(matrix, moving, fixed)
    return RigidFit(matrix, fre, float(np.sqrt(np.mean(fre**2))), bool(np.linalg.det(rotation) < 0))


@kernel(COORDS, COORDS, array_type(F8, 1))
def _weighted_moments(moving, fixed, w):
    """Weighted centres (3,) of both sets and their cross-covariance (3, 3), in two passes."""
    total = w.sum()
    centre_m = np.zeros(3)
    centre_f = np.zeros(3)
    for i in range(len(w)):
        for a in range(3):
            centre_m[a] += w[i] * moving[i, a]
            centre_f[a] += w[i] * fixed[i, a]
    centre_m /= total
    centre_f /= total
    cross = np.zeros((3, 3))
    for i in range(len(w)):
        wx = w[i] * (moving[i, 0] - centre_m[0])
        wy = w[i] * (moving[i, 1] - centre_m[1])
        wz = w[i] * (moving[i, 2] - centre_m[2])
        fx, fy, fz = fixed[i, 0] - centre_f[0], fixed[i, 1] - centre_f[1], fixed[i, 2] - centre_f[2]
        cross[0, 0] += wx * fx
        cross[0, 1] += wx * fy
        cross[0, 2] += wx * fz
        cross[1, 0] += wy * fx
        cross[1, 1] += wy * fy
        cross[1, 2] += wy * fz
        cross[2, 0] += wz * fx
        cross[2, 1] += wz * fy
        cross[2, 2] += wz * fz
    return centre_m, centre_f, cross / total


def _flat_side(moving: np.ndarray, fixed: np.ndarray, w: np.ndarray) -> str:
    """Which point set ("moving", "fixed" or "moving and fixed") has a collinear spread."""
    flat = []
    for side, points in (("moving", moving), ("fixed", fixed)):
        centred = points - w @ points / w.sum()
        extent = np.sqrt(np.clip(np.linalg.eigvalsh((centred * w[:, None]).T @ centred), 0.0, None))
        if extent[1] <= COLLINEAR_RATIO * extent[2]:
            flat.append(side)
    return " and ".join(flat) or "moving and fixed (uncorrelated)"


@kernel(COORDS, COORDS, COORDS)
def _residuals(matrix, moving, fixed):
    """(k,) distance |matrix · moving_i - fixed_i| mm."""
    out = np.empty(len(moving))
    for i in range(len(moving)):
        total = 0.0
        for a in range(3):
            value = matrix[a, 3] - fixed[i, a]
            for b in range(3):
                value += matrix[a, b] * moving[i, b]
            total += value * value
        out[i] = np.sqrt(total)
    return out


def _names(labels: Sequence[str] | None, mask: np.ndarray, most: int = 10) -> str:
    """Labels (or ``#index``) of the points where ``mask`` is set, at most ``most`` of them."""
    picked = np.flatnonzero(mask)
    names = [str(labels[i]) if labels is not None else f"#{i}" for i in picked[:most]]
    more = f" and {len(picked) - most} more" if len(picked) > most else ""
    return "[" + ", ".join(names) + "]" + more
