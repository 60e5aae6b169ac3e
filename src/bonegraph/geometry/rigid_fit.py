"""geometry/rigid_fit.py — least-squares rigid transform between paired points (weighted Kabsch).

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
from bonegraph.geometry.rigid_transform import apply_transform, from_rotation_translation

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
    moving = np.asarray(moving, dtype=np.float64)
    fixed = np.asarray(fixed, dtype=np.float64)
    k = len(moving)
    labels = [str(x) for x in labels] if labels is not None else [f"#{i}" for i in range(k)]
    if moving.shape != fixed.shape or moving.ndim != 2 or moving.shape[1:] != (3,):
        raise InputDataError(f"{where}: moving and fixed points must both be (k, 3), "
                             f"got {moving.shape} and {fixed.shape}")
    w = np.ones(k) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (k,):
        raise InputDataError(f"{where}: need one weight per pair ({k}), got {w.shape}")
    bad = ~(np.isfinite(moving).all(axis=1) & np.isfinite(fixed).all(axis=1) & np.isfinite(w))
    if bad.any():
        raise InputDataError(f"{where}: points {_names(labels, bad)} have NaN or infinite values")
    if (w <= 0).any():
        raise InputDataError(f"{where}: points {_names(labels, w <= 0)} have a weight <= 0")
    if k < 3:
        raise InputDataError(f"{where}: {k} paired points {labels} are too few; "
                             "place at least 3 landmarks with the same labels on both fragments")

    w = w / w.sum()
    centre_m = w @ moving
    centre_f = w @ fixed
    dm = moving - centre_m
    df = fixed - centre_f
    for side, d in (("moving", dm), ("fixed", df)):
        extent = np.linalg.svd(d * np.sqrt(w)[:, None], compute_uv=False)
        if extent[1] <= COLLINEAR_RATIO * extent[0]:
            raise InputDataError(f"{where}: the {side} points {labels} are collinear or coincident; "
                                 "add a landmark off their line")
    u, _, vt = np.linalg.svd((dm * w[:, None]).T @ df)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    if not allow_reflection and d < 0:
        vt[2] *= -1.0
    rotation = vt.T @ u.T
    matrix = from_rotation_translation(rotation, centre_f - rotation @ centre_m)
    fre = np.linalg.norm(apply_transform(matrix, moving) - fixed, axis=1)
    return RigidFit(matrix, fre, float(np.sqrt(np.mean(fre**2))), bool(np.linalg.det(rotation) < 0))


def _names(labels: list[str], mask: np.ndarray) -> list[str]:
    return [labels[i] for i in np.flatnonzero(mask)]
