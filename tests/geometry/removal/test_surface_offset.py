"""The outward offset that grows the Boolean tool: every face plane moves by the distance."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.mesh.solid import solid_arrays
from bonegraph.geometry.removal.surface_offset import REFINE_BELOW, offset_directions, offset_vertices
from overlap_cases import sphere_pair


def lowest_face_lift(vertices: np.ndarray, faces: np.ndarray, grown: np.ndarray) -> float:
    """mm: the least height of a moved corner above its face's old plane."""
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return min(float(np.einsum("ij,ij->i", grown[faces[:, k]] - tri[:, 0], normal).min()) for k in range(3))


def test_offset_moves_every_face_plane_by_at_least_the_distance():
    va, fa, _, _ = sphere_pair(segments=64)
    grown = offset_vertices(va, fa, 0.3)
    radius = np.linalg.norm(grown, axis=1)
    assert radius.min() >= 8.3 - 1e-9 and radius.max() <= 8.3 * 1.01
    assert lowest_face_lift(va, fa, grown) >= 0.3 - 1e-9


def test_thin_wall_corners_move_along_the_max_min_direction():
    """At a corner of a 0.1 mm slab the area-weighted normal is almost the big face's, edge-on to
    the narrow side faces (cosine ~0.07: the old 2 × cap lifted them 0.04 mm); the refined
    direction sees all three at ~1/sqrt(3)."""
    import manifold3d

    vertices, faces = solid_arrays(manifold3d.Manifold.cube([10.0, 10.0, 0.1]))
    area_weighted = np.zeros_like(vertices)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    for k in range(3):
        np.add.at(area_weighted, faces[:, k], cross)
    area_weighted /= np.linalg.norm(area_weighted, axis=1, keepdims=True)
    face_normal = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    naive = np.ones(len(vertices))
    for k in range(3):
        np.minimum.at(naive, faces[:, k], np.einsum("ij,ij->i", area_weighted[faces[:, k]], face_normal))
    assert naive.min() < 0.2
    _, cosine = offset_directions(vertices, faces)
    assert cosine.min() >= REFINE_BELOW and cosine.min() == pytest.approx(1 / np.sqrt(3), abs=0.05)
    assert lowest_face_lift(vertices, faces, offset_vertices(vertices, faces, 0.3)) >= 0.3 - 1e-9


def test_relaxed_offsets_fold_less_and_still_move_every_face_plane():
    """On the rough fracture face of the cut cylinder the plain offset folds over itself (33
    self-intersecting faces here); evened out near the other part it folds about half as much,
    every face plane still moved by the distance and nothing changed away from the other part."""
    from bonegraph.geometry.mesh.self_intersections import self_intersecting_faces
    from bonegraph.geometry.removal.overlap_check import near_surface
    from overlap_cases import cut_cylinder_pair

    va, fa, vb, fb = cut_cylinder_pair()
    near = near_surface(va, vb, fb, 0.9)
    plain = offset_vertices(va, fa, 0.2)
    relaxed = offset_vertices(va, fa, 0.2, relax=near)
    assert lowest_face_lift(va, fa, relaxed) >= 0.2 - 1e-9
    assert np.array_equal(relaxed[~near], plain[~near]) and not np.array_equal(relaxed, plain)
    assert len(self_intersecting_faces(relaxed, fa)) <= 0.6 * len(self_intersecting_faces(plain, fa))
