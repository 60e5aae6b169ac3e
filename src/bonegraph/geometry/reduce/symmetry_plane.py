"""geometry/reduce/symmetry_plane.py — plane reflections: build one, and read the plane off a registered mirror.

A plane is a unit ``normal`` n (3,) and an ``offset_mm`` d: the points x with n·x = d. Its
reflection maps x to x − 2 (n·x − d) n: a (4, 4) with det −1 that is its own inverse.

The mid-sagittal plane of a scan is found from its symmetry, not assumed: mirror the
contralateral bone across any first guess G (``first_guess``), register the mirror rigidly onto
the bone of this side (T), and S = T G maps the contralateral bone onto this side. Were the two
sides exact mirror images placed symmetrically, S would be a plane reflection; a real pair is
not, so ``plane_of`` takes the nearest one: n is the direction that S's 3×3 part turns round
(the leading eigenvector of the symmetric part of (I − R) / 2, which is n nᵀ for a reflection),
and the plane passes through the midpoint of a point and its image. What is left of S once
that reflection is taken out (a proper rotation) is the pair's ``asymmetry_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.reduce.rigid_transform import rotation_angle_deg


@dataclass(frozen=True)
class Plane:
    """The plane n·x = ``offset_mm`` (``normal`` (3,) unit); ``asymmetry_deg`` the rotation left over
    when it was read off a registered mirror (0 for an exact reflection)."""

    normal: np.ndarray
    offset_mm: float
    asymmetry_deg: float = 0.0


def reflection(normal: np.ndarray, offset_mm: float) -> np.ndarray:
    """(4, 4) reflection across the plane ``normal`` (3,) · x = ``offset_mm`` (mm)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    matrix = np.eye(4)
    matrix[:3, :3] -= 2.0 * np.outer(n, n)
    matrix[:3, 3] = 2.0 * offset_mm * n
    return matrix


def first_guess(template: np.ndarray, side: np.ndarray) -> np.ndarray:
    """(4, 4) a first mirror of the ``template`` vertices (n, 3) mm towards the ``side`` vertices (k, 3)
    mm: across the plane halfway between their centroids, normal to the line joining them (the x
    axis through the template's centroid when the centroids are closer than 1 mm)."""
    a, b = np.asarray(template).mean(axis=0), np.asarray(side).mean(axis=0)
    apart = b - a
    if np.linalg.norm(apart) < 1.0:
        return reflection(np.array([1.0, 0.0, 0.0]), float(a[0]))
    normal = apart / np.linalg.norm(apart)
    return reflection(normal, float(normal @ (a + b) / 2.0))


def plane_of(mirror: np.ndarray, point: np.ndarray) -> Plane:
    """The plane whose reflection is nearest the improper rigid ``mirror`` (4, 4), through the midpoint
    of ``point`` (3,) mm (e.g. the template's centroid) and its image; see the module doc."""
    rotation = np.asarray(mirror, dtype=np.float64)[:3, :3]
    if np.linalg.det(rotation) > 0:
        raise ValueError("plane_of: the transform is a proper rotation, not a mirror")
    half = (np.eye(3) - rotation) / 2.0
    _, vectors = np.linalg.eigh((half + half.T) / 2.0)
    normal = vectors[:, -1]
    normal = normal * (1.0 if normal[np.argmax(np.abs(normal))] > 0 else -1.0)  # one sign per plane
    image = rotation @ point + mirror[:3, 3]
    offset = float(normal @ (np.asarray(point) + image) / 2.0)
    rest = np.asarray(mirror) @ reflection(normal, offset)  # the reflection taken out: a proper motion
    return Plane(normal, offset, rotation_angle_deg(rest))


def plane_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (°, 0–90) between two plane normals (3,), whichever way they point."""
    cosine = abs(float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))))
    return float(np.degrees(np.arccos(min(1.0, cosine))))
