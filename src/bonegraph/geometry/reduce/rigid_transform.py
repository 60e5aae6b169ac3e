"""geometry/reduce/rigid_transform.py — apply, compose and invert 4×4 rigid transforms; ITK/Slicer text.

A transform is a (4, 4) float64 matrix ``T`` in homogeneous coordinates acting on column
vectors, mm, LPS: ``p' = T[:3, :3] @ p + T[:3, 3]``. Rigid means ``T[:3, :3]`` is a rotation
(orthonormal, det +1; det -1 only where a reflection was asked for) and the last row is
``(0, 0, 0, 1)``.
"""

from __future__ import annotations

import numpy as np

from bonegraph.errors import InputDataError

ITK_HEADER = "#Insight Transform File V1.0"


def checked_matrix(matrix: np.ndarray, where: str = "transform", tolerance: float = 1e-6) -> np.ndarray:
    """(4, 4) float64 copy of ``matrix`` after checking it is finite and rigid (or a reflection)."""
    m = np.array(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise InputDataError(f"{where}: a transform must be a 4x4 matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise InputDataError(f"{where}: the transform contains NaN or infinity")
    if not np.allclose(m[3], (0.0, 0.0, 0.0, 1.0), atol=tolerance):
        raise InputDataError(f"{where}: the last row of a rigid transform must be 0 0 0 1, got {m[3]}")
    rotation = m[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=tolerance):
        raise InputDataError(f"{where}: the 3x3 part is not orthonormal (scaling or shear); "
                             "give a rigid transform")
    return m


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (n, 3) float64 mm mapped by ``matrix`` (4, 4): (n, 3) float64 mm."""
    points = np.asarray(points, dtype=np.float64)
    matrix = np.asarray(matrix, dtype=np.float64)
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def compose(*matrices: np.ndarray) -> np.ndarray:
    """``compose(A, B, C)`` = A @ B @ C: apply C first, then B, then A. (4, 4) float64."""
    out = np.eye(4)
    for m in matrices:
        out = out @ np.asarray(m, dtype=np.float64)
    return out


def invert(matrix: np.ndarray) -> np.ndarray:
    """Exact inverse of a rigid (4, 4) transform: ``[R^T, -R^T t]``."""
    matrix = np.asarray(matrix, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = matrix[:3, :3].T
    out[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return out


def from_rotation_translation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(4, 4) float64 from a (3, 3) rotation and a (3,) translation mm."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def snapped(matrix: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """The rigid (4, 4) ``matrix`` with its rotation vector (rad) and translation (mm) rounded to
    multiples of ``step``. Multi-threaded reductions (Open3D's ICP) return poses that differ by
    ~1e-13 from run to run; snapped, the same input gives the same pose (unless a value falls
    within that noise of a multiple of ``step``: ~1e-6 per value) and the cache keys downstream
    repeat. 1e-6 rad moves a point 200 mm away by 2e-4 mm."""
    from scipy.spatial.transform import Rotation

    rotvec = np.round(Rotation.from_matrix(matrix[:3, :3]).as_rotvec() / step) * step
    translation = np.round(matrix[:3, 3] / step) * step
    return from_rotation_translation(Rotation.from_rotvec(rotvec).as_matrix(), translation)


def rotation_angle_deg(matrix: np.ndarray) -> float:
    """Angle (degrees) of the rotation part of a rigid transform."""
    cos = (np.trace(np.asarray(matrix, dtype=np.float64)[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def itk_transform_text(matrix: np.ndarray) -> str:
    """ITK/Slicer transform file text (``.tfm``) for moving a model by ``matrix`` (LPS mm).

    ITK files hold the *resampling* transform (fixed to moving, i.e. the inverse of the
    modelling transform) in LPS; Slicer inverts it back when loading, so a model placed
    under the loaded transform moves exactly as ``apply_transform(matrix, ·)`` moves it.
    """
    resampling = invert(checked_matrix(matrix))
    values = [*resampling[:3, :3].ravel(), *resampling[:3, 3]]
    parameters = " ".join(repr(float(v)) for v in values)
    return (
        f"{ITK_HEADER}\n#Transform 0\nTransform: AffineTransform_double_3_3\n"
        f"Parameters: {parameters}\nFixedParameters: 0 0 0\n"
    )


def parse_itk_transform_text(text: str, where: str = "transform file") -> np.ndarray:
    """Modelling transform (4, 4) LPS mm from ITK ``AffineTransform_double_3_3`` text."""
    fields = dict(
        line.split(":", 1) for line in text.splitlines() if ":" in line and not line.startswith("#")
    )
    try:
        values = np.array(fields["Parameters"].split(), dtype=np.float64)
        centre = np.array(fields.get("FixedParameters", "0 0 0").split(), dtype=np.float64)
    except (KeyError, ValueError):
        raise InputDataError(f"{where}: not an ITK affine transform (needs a Parameters line)") from None
    if values.shape != (12,) or centre.shape != (3,):
        raise InputDataError(f"{where}: expected 12 Parameters and 3 FixedParameters")
    rotation = values[:9].reshape(3, 3)
    # ITK: y = R (x - c) + t + c
    resampling = from_rotation_translation(rotation, values[9:] + centre - rotation @ centre)
    return invert(checked_matrix(resampling, where))
