"""Fracture-zone face labels: fragment / fracture surface / boundary layer / one-ring extension."""

from __future__ import annotations

import numpy as np
import trimesh

from bonegraph.geometry.overlap.fracture_zone import (
    ZONE_BOUNDARY,
    ZONE_EXTENSION,
    ZONE_FRACTURE,
    ZONE_FRAGMENT,
    fracture_zone_labels,
)
from bonegraph.geometry.overlap.overlap_regions import detect_pair_overlap


def strip():
    """Six faces in a row: quads (0,1,2) on vertices 0..7 along x."""
    vertices = np.array([[x, y, 0.0] for x in range(4) for y in range(2)])
    faces = []
    for x in range(3):
        a, b, c, d = 2 * x, 2 * x + 1, 2 * x + 2, 2 * x + 3
        faces += [[a, c, b], [b, c, d]]
    return vertices, np.array(faces, dtype=np.int32)


def test_label_precedence_on_a_strip():
    vertices, faces = strip()
    distance = np.array([0.1, 0.1, 0.3, 0.3, 2.0, 2.0, 5.0, 5.0])
    inside = np.zeros(8, dtype=bool)
    near = np.arange(6, dtype=np.int32)
    labels = fracture_zone_labels(faces, near, distance, inside, np.array([0], dtype=np.int32), 0.5)
    # face 0 crosses; face 1 shares its vertices; faces 2-3 have a vertex within 0.5 mm (vertex 2, 3)
    assert labels[0] == ZONE_BOUNDARY
    assert labels[1] == ZONE_EXTENSION
    assert labels[2] == ZONE_EXTENSION  # shares vertex 2 with face 0
    assert labels[3] == ZONE_FRACTURE
    assert labels[4] == ZONE_FRAGMENT and labels[5] == ZONE_FRAGMENT
    # a deep inside vertex is fracture surface whatever its distance
    inside[6] = True
    labels = fracture_zone_labels(faces, near, distance, inside, np.array([0], dtype=np.int32), 0.5)
    assert labels[4] == ZONE_FRACTURE and labels[5] == ZONE_FRACTURE


def test_zones_of_overlapping_cubes():
    a = trimesh.creation.box(bounds=[[0, 0, 0], [2, 2, 2]]).subdivide().subdivide().subdivide()
    b = trimesh.creation.box(bounds=[[1.3217, 0.5531, 0.7093], [3.1, 2.57, 2.93]])
    b = b.subdivide().subdivide().subdivide()
    result = detect_pair_overlap(a.vertices, a.faces, b.vertices, b.faces, contact_distance_mm=0.3)
    zone = result.a.zone
    np.testing.assert_array_equal(np.flatnonzero(zone == ZONE_BOUNDARY), result.a.intersecting)
    ring = np.isin(a.faces, a.faces[result.a.intersecting]).any(axis=1) & (zone != ZONE_BOUNDARY)
    np.testing.assert_array_equal(zone == ZONE_EXTENSION, ring)
    # fracture surface: every other face with a vertex within 0.3 mm of B or inside it
    distance = np.nan_to_num(result.a.distance_mm, nan=np.inf)
    close = ((distance <= 0.3) | (result.a.depth_mm > 0))[a.faces].any(axis=1)
    np.testing.assert_array_equal(zone == ZONE_FRACTURE, close & (zone != ZONE_BOUNDARY) & ~ring)
    assert (zone == ZONE_FRAGMENT).sum() > len(zone) // 2  # the far side of the cube
