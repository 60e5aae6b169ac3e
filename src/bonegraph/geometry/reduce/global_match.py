"""geometry/reduce/global_match.py — candidate poses of one fracture surface onto another (Open3D features).

Both surfaces come as samples (points (k, 3) mm, unit outward normals (k, 3)). Mating fracture
surfaces face each other, so the fixed side's normals are reversed first: at the true pose the
two clouds then coincide with the same normals, which is what FPFH (fast point feature
histograms, over ``feature_radius`` = 5 voxels) and the registrations below expect. Both clouds
are thinned to one point per ``voxel_mm`` voxel and centred on the fixed cloud's centroid
(Open3D works near the origin). Candidates: RANSAC on feature matches (3 pairs edge-length
and distance checks) once per seed, and fast global registration (FGR) once. Open3D's RANSAC
draws from its own generator, seeded before each run; with one thread it repeats exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.rigid_transform import compose, from_rotation_translation, invert

FEATURE_VOXELS = 5.0  # FPFH radius, in voxels
NORMAL_VOXELS = 2.5  # radius of the normal re-estimation on the thinned cloud, in voxels


@dataclass(frozen=True)
class Candidate:
    """A pose ``matrix`` (4, 4) mapping the moving samples onto the fixed ones; ``method`` names its source."""

    matrix: np.ndarray
    method: str


def thinned_cloud(o3d, points: np.ndarray, normals: np.ndarray, voxel_mm: float, shift: np.ndarray):
    """Open3D cloud of ``points`` + ``shift`` (3,) mm thinned to ``voxel_mm`` with its FPFH features."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points + shift)))
    cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals))
    cloud = cloud.voxel_down_sample(voxel_mm)
    given = np.asarray(cloud.normals).copy()
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(NORMAL_VOXELS * voxel_mm))
    fitted = np.asarray(cloud.normals)
    # a local plane fit has no side: orient each fitted normal like the averaged surface normal
    cloud.normals = o3d.utility.Vector3dVector(fitted * np.sign(np.einsum("ij,ij->i", fitted, given))[:, None])
    features = o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamRadius(FEATURE_VOXELS * voxel_mm))
    return cloud, features


def feature_matches(source_features: np.ndarray, target_features: np.ndarray) -> np.ndarray:
    """(c, 2) int pairs (source, target): each point's nearest neighbour in the other's feature space
    (``source_features`` (s, 33), ``target_features`` (t, 33)), both ways, without repeats."""
    from scipy.spatial import cKDTree

    forward = cKDTree(target_features).query(source_features)[1]
    backward = cKDTree(source_features).query(target_features)[1]
    pairs = np.concatenate([np.column_stack([np.arange(len(source_features)), forward]),
                            np.column_stack([backward, np.arange(len(target_features))])])
    return np.unique(pairs, axis=0)


def kabsch_batch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotations (h, 3, 3) and translations (h, 3) mapping ``source`` (h, k, 3) onto
    ``target`` (h, k, 3), proper rotations only."""
    source_centre, target_centre = source.mean(axis=1), target.mean(axis=1)
    cross = np.einsum("hki,hkj->hij", source - source_centre[:, None], target - target_centre[:, None])
    u, _, vt = np.linalg.svd(cross)
    flip = np.linalg.det(np.einsum("hji,hkj->hik", vt, u)) < 0
    vt[flip, 2] *= -1.0
    rotation = np.einsum("hji,hkj->hik", vt, u)
    return rotation, target_centre - np.einsum("hij,hj->hi", rotation, source_centre)


def ransac_pose(
    source: np.ndarray, target: np.ndarray, matches: np.ndarray, rng: np.random.Generator, *,
    draws: int, inlier_mm: float, edge_ratio: float = 0.9, batch: int = 512,
) -> tuple[np.ndarray, int]:
    """Best pose (4, 4) from ``draws`` random triples of ``matches`` (c, 2) between ``source`` (s, 3)
    and ``target`` (t, 3) mm, and its count of matches within ``inlier_mm``.

    A triple is tried only when its three edges agree in length on both sides (ratio above
    ``edge_ratio``); the winner is refitted on all its inliers (``fit_rigid``) unless they lie on a line or
    a point (a sliver of fracture surface on a small piece), where the triple's pose is kept."""
    from bonegraph.errors import InputDataError
    from bonegraph.geometry.reduce.rigid_fit import fit_rigid

    matched_source, matched_target = source[matches[:, 0]], target[matches[:, 1]]
    triples = rng.integers(0, len(matches), size=(draws, 3))
    a, b = matched_source[triples], matched_target[triples]
    edges_a = np.linalg.norm(a - np.roll(a, 1, axis=1), axis=2)
    edges_b = np.linalg.norm(b - np.roll(b, 1, axis=1), axis=2)
    ratio = np.minimum(edges_a, edges_b) / np.maximum(np.maximum(edges_a, edges_b), 1e-12)
    keep = (ratio >= edge_ratio).all(axis=1) & (edges_a.min(axis=1) > 2.0 * inlier_mm)
    a, b = a[keep], b[keep]
    best, best_count = np.eye(4), -1
    for start in range(0, len(a), batch):
        rotation, shift = kabsch_batch(a[start:start + batch], b[start:start + batch])
        mapped = np.einsum("hij,cj->hci", rotation, matched_source) + shift[:, None]
        counts = (np.sum((mapped - matched_target) ** 2, axis=2) <= inlier_mm**2).sum(axis=1)
        winner = int(np.argmax(counts))
        if counts[winner] > best_count:
            best_count = int(counts[winner])
            best = from_rotation_translation(rotation[winner], shift[winner])
    if best_count >= 3:
        mapped = matched_source @ best[:3, :3].T + best[:3, 3]
        inliers = np.sum((mapped - matched_target) ** 2, axis=1) <= inlier_mm**2
        try:
            best = fit_rigid(matched_source[inliers], matched_target[inliers]).matrix
        except InputDataError:  # degenerate inliers: the triple's pose is as good as they can tell
            pass
    return best, max(best_count, 0)


def global_candidates(
    moving: tuple[np.ndarray, np.ndarray],
    fixed: tuple[np.ndarray, np.ndarray],
    *,
    voxel_mm: float = 1.5,
    seeds: tuple[int, ...] = (0, 1, 2, 3),
    draws: int = 20_000,
    fgr: bool = True,
) -> list[Candidate]:
    """Poses mapping ``moving`` (points, normals) onto ``fixed`` (points, normals), one per seed
    (RANSAC over ``draws`` triples) plus FGR; poses act on moving's own coordinates (mm)."""
    from bonegraph.backends import open3d

    o3d = open3d()
    registration = o3d.pipelines.registration
    centre = np.asarray(fixed[0], dtype=np.float64).mean(axis=0)
    source, source_features = thinned_cloud(o3d, moving[0], moving[1], voxel_mm, -centre)
    target, target_features = thinned_cloud(o3d, fixed[0], -np.asarray(fixed[1]), voxel_mm, -centre)
    shift = from_rotation_translation(np.eye(3), -centre)

    def world(matrix) -> np.ndarray:
        return compose(invert(shift), np.asarray(matrix, dtype=np.float64), shift)

    source_points, target_points = np.asarray(source.points), np.asarray(target.points)
    matches = feature_matches(np.asarray(source_features.data).T, np.asarray(target_features.data).T)
    candidates = []
    for seed in seeds:
        pose, _ = ransac_pose(source_points, target_points, matches, np.random.default_rng(seed),
                              draws=draws, inlier_mm=1.5 * voxel_mm)
        candidates.append(Candidate(world(pose), f"ransac seed {seed}"))
    if fgr:
        option = registration.FastGlobalRegistrationOption(
            maximum_correspondence_distance=1.5 * voxel_mm, use_absolute_scale=True)
        result = registration.registration_fgr_based_on_feature_matching(
            source, target, source_features, target_features, option)
        candidates.append(Candidate(world(result.transformation), "fgr"))
    return candidates
