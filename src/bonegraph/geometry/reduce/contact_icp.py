"""geometry/reduce/contact_icp.py — refine a fracture-surface pose by ICP that penalises interpenetration.

Gauss–Newton on two sums of squares over a small rigid motion (rotation about the samples'
centroid, then translation), in mm:

- *contact*: point-to-plane residuals of the moving fragment's fracture samples (face
  centroids, in its own frame, placed by the current pose) to their closest points on the fixed
  fracture surface, kept where closer than the round's correspondence distance and facing it
  (normals within ``facing_deg`` of opposite), Huber-weighted beyond ``huber_mm``;
- *interpenetration*: for the moving ``probes`` (vertices on and around its fracture surface)
  that lie inside the fixed solid, their signed distance (negative) to the fixed surface,
  weighted by ``penetration_weight`` per probe relative to a contact sample. A pose sinking
  one fragment into the other costs more than one resting on it.

The correspondence distance shrinks over ``distances_mm`` (one round each). Everything is numpy
in one thread (closest points from ``SurfaceQuery``), so the same input gives the same pose;
it is ``snapped`` as the ICP poses are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.rigid_transform import apply_transform, compose, from_rotation_translation, snapped
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

STEP_TOLERANCE = 1e-7  # stop a round when the update moves less than this (rad, mm)


@dataclass(frozen=True)
class ContactSamples:
    """One fragment's fracture samples in its own frame: ``points`` (k, 3) mm, unit ``normals``
    (k, 3), ``areas`` (k,) mm², and the ``probes`` (p, 3) mm checked for interpenetration."""

    points: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    probes: np.ndarray


@dataclass(frozen=True)
class ContactTarget:
    """What the moving fragment is fitted against: the fixed fracture surface (open, for closest
    points) and the fixed solid (closed, for the sign)."""

    fracture: SurfaceQuery
    solid: SurfaceQuery


@dataclass(frozen=True)
class ContactFit:
    """``matrix`` (4, 4); ``rms_mm`` point-to-plane RMS of the last round's correspondences;
    ``correspondences`` their count; ``iterations`` in all rounds."""

    matrix: np.ndarray
    rms_mm: float
    correspondences: int
    iterations: int


def rotation_from_vector(omega: np.ndarray) -> np.ndarray:
    """(3, 3) rotation by the rotation vector ``omega`` (3,) rad (Rodrigues)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(omega).as_matrix()


def contact_rows(samples: ContactSamples, pose: np.ndarray, target: ContactTarget, distance_mm: float,
                 facing_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Placed points (c, 3) mm, their target normals (c, 3) and signed point-to-plane residuals (c,) mm."""
    points = apply_transform(pose, samples.points)
    normals = samples.normals @ pose[:3, :3].T
    closest, _, target_normals = target.fracture.closest_points(points)
    offset = points - closest
    near = np.einsum("ij,ij->i", offset, offset) <= distance_mm**2
    facing = np.einsum("ij,ij->i", normals, target_normals) <= -np.cos(np.radians(facing_deg))
    keep = near & facing
    return points[keep], target_normals[keep], np.einsum("ij,ij->i", offset[keep], target_normals[keep])


def penetration_rows(samples: ContactSamples, pose: np.ndarray, target: ContactTarget
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Placed probes inside the fixed solid (q, 3) mm, the outward normals there (q, 3), their
    signed distances (q,) mm (negative)."""
    probes = apply_transform(pose, samples.probes)
    depth, _, _, normals = target.solid.signed_closest_points(probes)
    inside = depth < 0
    return probes[inside], normals[inside], depth[inside]


def refine_contact(
    samples: ContactSamples,
    init: np.ndarray,
    target: ContactTarget,
    *,
    distances_mm: tuple[float, ...] = (4.0, 2.0, 1.0),
    iterations: int = 20,
    facing_deg: float = 60.0,
    huber_mm: float = 0.5,
    penetration_weight: float = 1.0,
) -> ContactFit:
    """Pose (4, 4) of ``samples`` against ``target`` from ``init``; see the module doc."""
    pose = np.asarray(init, dtype=np.float64)
    rms, count, steps = float("nan"), 0, 0
    for distance_mm in distances_mm:
        for _ in range(iterations):
            points, normals, residual = contact_rows(samples, pose, target, distance_mm, facing_deg)
            count = len(residual)
            if count < 6:
                break
            probes, probe_normals, depth = penetration_rows(samples, pose, target)
            weight = np.minimum(1.0, huber_mm / np.maximum(np.abs(residual), 1e-12))
            rms = float(np.sqrt(np.mean(residual**2)))
            centre = points.mean(axis=0)
            rows = np.vstack([np.column_stack([np.cross(points - centre, normals), normals]),
                              np.column_stack([np.cross(probes - centre, probe_normals), probe_normals])])
            values = np.concatenate([residual, depth])
            weights = np.concatenate([weight, np.full(len(depth), penetration_weight)])
            normal_matrix = (rows * weights[:, None]).T @ rows + 1e-9 * np.eye(6)
            step = np.linalg.solve(normal_matrix, -(rows * weights[:, None]).T @ values)
            update = compose(from_rotation_translation(np.eye(3), centre + step[3:]),
                             from_rotation_translation(rotation_from_vector(step[:3]), np.zeros(3)),
                             from_rotation_translation(np.eye(3), -centre))
            pose = update @ pose
            steps += 1
            if np.abs(step).max() < STEP_TOLERANCE:
                break
    return ContactFit(snapped(pose), rms, count, steps)
