"""geometry/reduce/icp.py — refine a coarse fragment pose by ICP on the fracture zone (Open3D).

The *fracture zone* of a fragment is the set of its faces whose centroid lies within
``zone_mm`` of the counterpart surface once the fragment sits at its coarse pose, and whose
normal faces the counterpart's (within ``facing_deg``): there the two fracture surfaces face
each other, while the cortex beside the fracture line runs across and is left out. ICP runs
only on zone samples (face centroids with face normals), so the rest of the bone never
enters the fit; a robust kernel (Tukey or Huber, point-to-plane) and the correspondence
cut-off ``max_distance_mm`` limit what is left of wrong matches. All inputs are mm, LPS,
float64. Where no zone is left to fit (the coarse pose holds the fragments too far apart for
``zone_mm``), the coarse pose is kept and the result says so (``fitted`` False).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.reduce.rigid_transform import (
    apply_transform,
    compose,
    from_rotation_translation,
    invert,
    rotation_angle_deg,
    snapped,
)
from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, FACES, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

Method = Literal["point_to_plane", "point_to_point"]
Kernel = Literal["tukey", "huber", "none"]


@dataclass(frozen=True)
class IcpResult:
    """Refined pose ``matrix`` (4, 4) and what ICP reported (Open3D fitness and inlier RMSE mm);
    ``fitted`` False when no zone was found and ``matrix`` is the coarse pose, unchanged."""

    matrix: np.ndarray
    fitness: float
    inlier_rmse_mm: float
    correspondences: int
    fitted: bool = True


@dataclass(frozen=True)
class ZoneSamples:
    """Fracture-zone samples of one surface: ``points`` (z, 3) mm, unit ``normals`` (z, 3), ``faces`` (z,)."""

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray


def face_samples(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids (m, 3) mm, unit normals (m, 3) and a (m,) mask of faces with non-zero area."""
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    centroids = (corners[:, 0] + corners[:, 1] + corners[:, 2]) / 3.0
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.sqrt(np.einsum("ij,ij->i", normals, normals))
    valid = length > 0
    normals[valid] /= length[valid, None]
    return centroids, normals, valid


def zone_samples(
    vertices: np.ndarray,
    faces: np.ndarray,
    counterpart: tuple[np.ndarray, np.ndarray],
    zone_mm: float,
    facing_deg: float,
) -> ZoneSamples:
    """Samples of the faces of (``vertices`` (n, 3), ``faces`` (m, 3)) that face ``counterpart`` (V, F).

    A face is in the zone when its centroid is within ``zone_mm`` of the counterpart surface
    and its normal is within ``facing_deg`` of the reversed normal there (the two fracture
    surfaces face each other; the cortex next to the fracture line runs across instead).
    Only faces with a vertex inside the counterpart's bounding box grown by ``zone_mm`` are
    examined.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    other_vertices = np.asarray(counterpart[0], dtype=np.float64)
    other_faces = np.asarray(counterpart[1])
    ids = np.flatnonzero(faces_meeting_box(coords(vertices), indices(faces), other_vertices.min(axis=0) - zone_mm,
                                           other_vertices.max(axis=0) + zone_mm))
    centroids, normals, valid = face_samples(vertices, faces[ids])
    keep = np.flatnonzero(valid)
    if len(keep):
        # only counterpart faces whose box meets the candidates' box grown by zone_mm can hold a
        # closest point within zone_mm: the surface BVH is built on those alone
        low, high = centroids[keep].min(axis=0) - zone_mm, centroids[keep].max(axis=0) + zone_mm
        nearby = faces_meeting_box(coords(other_vertices), indices(other_faces), low, high)
        if not nearby.any():
            return ZoneSamples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.intp))
        query = SurfaceQuery(other_vertices, other_faces[nearby])
        closest, _, closest_normals = query.closest_points(centroids[keep])
        near = np.linalg.norm(closest - centroids[keep], axis=1) <= zone_mm
        facing = np.einsum("ij,ij->i", normals[keep], closest_normals) <= -np.cos(np.radians(facing_deg))
        keep = keep[near & facing]
    return ZoneSamples(centroids[keep], normals[keep], ids[keep])


@kernel(COORDS, FACES, array_type(F8, 1), array_type(F8, 1))
def faces_meeting_box(vertices, faces, low, high):
    """(m,) bool: the bounding box of face i of (``vertices`` (n, 3), ``faces`` (m, 3)) meets [low, high]."""
    out = np.empty(len(faces), dtype=np.bool_)
    for i in range(len(faces)):
        meets = True
        for a in range(3):
            x0, x1, x2 = vertices[faces[i, 0], a], vertices[faces[i, 1], a], vertices[faces[i, 2], a]
            if min(x0, x1, x2) > high[a] or max(x0, x1, x2) < low[a]:
                meets = False
                break
        out[i] = meets
    return out


def _checked(vertices: np.ndarray, faces: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """float64 vertices and int64 faces after checking they are finite, non-empty and in range."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    shapes_ok = vertices.ndim == 2 and vertices.shape[1] == 3 and faces.ndim == 2 and faces.shape[1] == 3
    if not shapes_ok or not len(faces):
        raise InputDataError(f"fracture zone: the {side} mesh must have (n, 3) vertices and (m, 3) faces, "
                             f"got {vertices.shape} and {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices) or not np.isfinite(vertices).all():
        raise InputDataError(f"fracture zone: the {side} mesh has NaN vertices or face indices out of "
                             "range; clean it first")
    return vertices, faces


def fracture_zones(
    moving: tuple[np.ndarray, np.ndarray],
    coarse: np.ndarray,
    fixed: tuple[np.ndarray, np.ndarray],
    zone_mm: float,
    facing_deg: float = 60.0,
) -> tuple[ZoneSamples, ZoneSamples]:
    """Zone samples of ``moving`` (in its own frame) and ``fixed`` (as given), at the ``coarse`` pose.

    ``moving``/``fixed`` are (vertices (n, 3) mm, faces (m, 3)); ``coarse`` (4, 4) places moving
    against fixed. The moving samples stay in moving's own frame so ICP can start from ``coarse``.
    """
    moving_vertices, moving_faces = _checked(*moving, "moving")
    fixed_vertices, fixed_faces = fixed = _checked(*fixed, "fixed")
    placed = apply_transform(coarse, moving_vertices)
    moving_zone = zone_samples(placed, moving_faces, fixed, zone_mm, facing_deg)
    fixed_zone = zone_samples(fixed_vertices, fixed_faces, (placed, moving_faces), zone_mm, facing_deg)
    back = invert(coarse)
    own = ZoneSamples(apply_transform(back, moving_zone.points), moving_zone.normals @ back[:3, :3].T,
                      moving_zone.faces)
    return own, fixed_zone


def icp(
    source: ZoneSamples,
    target: ZoneSamples,
    init: np.ndarray,
    *,
    method: Method = "point_to_plane",
    max_distance_mm: float = 2.0,
    iterations: int = 50,
    kernel: Kernel = "tukey",
    kernel_scale_mm: float = 1.0,
    tolerance: float = 1e-7,
) -> IcpResult:
    """Open3D ICP of ``source`` samples onto ``target`` samples starting from ``init`` (4, 4).

    ``kernel`` applies to point-to-plane (Open3D's point-to-point estimator has none: there
    ``max_distance_mm`` alone trims outliers). Returns the pose mapping source onto target,
    ``snapped`` to 1e-6 rad / mm so that a rerun gives the same pose (Open3D's parallel sums
    do not).
    """
    from bonegraph.backends import open3d

    o3d = open3d()
    registration = o3d.pipelines.registration
    if method == "point_to_plane":
        loss = {"tukey": registration.TukeyLoss, "huber": registration.HuberLoss}.get(kernel)
        estimation = (registration.TransformationEstimationPointToPlane(loss(kernel_scale_mm)) if loss
                      else registration.TransformationEstimationPointToPlane())
    else:
        estimation = registration.TransformationEstimationPointToPoint(False)
    criteria = registration.ICPConvergenceCriteria(
        relative_fitness=tolerance, relative_rmse=tolerance, max_iteration=iterations
    )
    # Open3D linearises rotations about the origin: centre both clouds so that a patient
    # frame hundreds of mm away does not turn a weakly constrained slide into a huge step.
    source_shift = translation(-source.points.mean(axis=0))
    target_shift = translation(-target.points.mean(axis=0))
    result = registration.registration_icp(
        point_cloud(o3d, source, source_shift), point_cloud(o3d, target, target_shift), max_distance_mm,
        compose(target_shift, init, invert(source_shift)), estimation, criteria,
    )
    return IcpResult(
        snapped(compose(invert(target_shift), np.asarray(result.transformation, dtype=np.float64), source_shift)),
        float(result.fitness),
        float(result.inlier_rmse),
        len(result.correspondence_set),
    )


def translation(shift: np.ndarray) -> np.ndarray:
    """(4, 4) transform translating by ``shift`` (3,) mm."""
    return from_rotation_translation(np.eye(3), shift)


def point_cloud(o3d, samples: ZoneSamples, shift: np.ndarray):
    """Open3D legacy point cloud (float64) of zone samples translated by ``shift`` (4, 4), with normals."""
    points = apply_transform(shift, samples.points)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))
    cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(samples.normals))
    return cloud


def refine_pose(
    moving: tuple[np.ndarray, np.ndarray],
    coarse: np.ndarray,
    fixed: tuple[np.ndarray, np.ndarray],
    *,
    zone_mm: float,
    facing_deg: float = 60.0,
    rounds: int = 3,
    **icp_options,
) -> tuple[IcpResult, ZoneSamples, ZoneSamples]:
    """Fracture-zone ICP of ``moving`` onto ``fixed`` from ``coarse``; see ``icp`` for options.

    The zones are re-extracted at the current pose before each of ``rounds`` ICP runs (a
    coarse pose a few mm off picks a zone that is partly wrong). Returns the last result and
    the zones it was fitted on. A zone of fewer than ``MIN_ZONE_SAMPLES`` samples ends the
    rounds: before the first, the result keeps ``coarse`` (``fitted`` False) with the zones found.
    """
    pose = np.asarray(coarse, dtype=np.float64)
    result = None
    for _ in range(rounds):
        zones = fracture_zones(moving, pose, fixed, zone_mm, facing_deg)
        if min(len(zone.points) for zone in zones) < MIN_ZONE_SAMPLES:
            break
        source, target = zones
        result = icp(source, target, pose, **icp_options)
        pose = result.matrix
    if result is None:
        return IcpResult(pose, 0.0, float("nan"), 0, fitted=False), *zones
    return result, source, target


MIN_ZONE_SAMPLES = 3  # fewer fracture-zone samples than this leave a pose undetermined


def pose_change(before: np.ndarray, after: np.ndarray, points: np.ndarray) -> tuple[float, float, float]:
    """(RMS mm, max mm) displacement of ``points`` (n, 3) between two poses, and the rotation (deg)."""
    moved = np.linalg.norm(apply_transform(after, points) - apply_transform(before, points), axis=1)
    angle = rotation_angle_deg(compose(after, invert(before)))
    return float(np.sqrt(np.mean(moved**2))), float(moved.max()), angle
