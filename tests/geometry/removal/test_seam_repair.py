"""Seam sliver repair: needles collapse, caps flip, the kept vertices and the shape stay."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.mesh.solid import manifold_solid, position_keys, solid_arrays
from bonegraph.geometry.mesh.topology import is_watertight, nonmanifold_vertices, signed_volume
from bonegraph.geometry.removal.boolean_ops import degenerate_faces
from bonegraph.geometry.removal.seam_repair import repaired_seam
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


def sphere(radius: float = 10.0):
    import manifold3d

    return solid_arrays(manifold3d.Manifold.sphere(radius, 48))


def split_edge(vertices, faces, p, q, t):
    """Insert a vertex on edge p–q at fraction t from p, splitting both its faces."""
    new = len(vertices)
    vertices = np.vstack([vertices, (1 - t) * vertices[p] + t * vertices[q]])
    rows = []
    for face in faces:
        for a, b in ((p, q), (q, p)):
            k = np.flatnonzero(face == a)
            if len(k) and face[(k[0] + 1) % 3] == b:  # the face runs a → b: (a, new, c), (new, b, c)
                c = face[(k[0] + 2) % 3]
                rows += [[a, new, c], [new, b, c]]
                break
        else:
            rows.append(face)
    return vertices, np.array(rows, dtype=np.int32)


def split_face(vertices, faces, f, weights):
    """Insert a vertex inside face f at barycentric ``weights``, splitting it in three."""
    a, b, c = faces[f]
    new = len(vertices)
    vertices = np.vstack([vertices, weights @ vertices[faces[f]]])
    out = np.vstack([np.delete(faces, f, axis=0), [[a, b, new], [b, c, new], [c, a, new]]])
    return vertices, out.astype(np.int32)


def with_slivers():
    """A sphere with two needles (an edge split 1 µm from its end) and a cap (a vertex 1 µm
    inside a face, next to an edge); ``keep`` marks the sphere's own vertices."""
    vertices, faces = sphere()
    original = len(vertices)
    vertices, faces = split_edge(vertices, faces, faces[0, 0], faces[0, 1], 1e-4)
    far = int(np.argmax(vertices[faces].mean(axis=1)[:, 2]))  # a face away from the first
    vertices, faces = split_face(vertices, faces, far, np.array([0.5 - 1e-4, 0.5 - 1e-4, 2e-4]))
    keep = np.arange(len(vertices)) < original
    return vertices, faces, keep


def test_needles_collapse_and_caps_flip_away_keeping_the_shape():
    vertices, faces, keep = with_slivers()
    assert degenerate_faces(vertices, faces) >= 3
    candidate = ~keep[faces].all(axis=1)
    out_v, out_f, out_keep, operations = repaired_seam(vertices, faces, candidate, keep)
    assert operations >= 2
    assert degenerate_faces(out_v, out_f, 2.0) == 0
    assert is_watertight(out_f) and len(nonmanifold_vertices(out_f)) == 0
    assert signed_volume(out_v, out_f) == pytest.approx(signed_volume(vertices, faces), rel=1e-6)
    # the sphere's own vertices are all there, unmoved; nothing left the input surface
    assert np.array_equal(np.sort(position_keys(out_v[out_keep])), np.sort(position_keys(vertices[keep])))
    assert np.abs(SurfaceQuery(vertices, faces).signed_distance(out_v)).max() < 1e-3
    manifold_solid(out_v, out_f)  # manifold3d takes it


def test_needles_between_kept_vertices_stay_while_caps_still_flip():
    """Every vertex kept: the needles' short edges cannot collapse; the cap's flip moves none."""
    vertices, faces, keep = with_slivers()
    keep[:] = True
    out_v, out_f, _, operations = repaired_seam(vertices, faces, np.ones(len(faces), dtype=bool), keep)
    assert operations >= 1 and np.array_equal(out_v, vertices) and len(out_f) == len(faces)
    assert degenerate_faces(out_v, out_f) == 2  # the two needles
    assert is_watertight(out_f) and len(nonmanifold_vertices(out_f)) == 0


def test_faces_not_listed_are_left_alone():
    vertices, faces, keep = with_slivers()
    out_v, out_f, _, operations = repaired_seam(vertices, faces, np.zeros(len(faces), dtype=bool), keep)
    assert operations == 0 and np.array_equal(out_v, vertices) and np.array_equal(out_f, faces)


@pytest.mark.parametrize("seed", range(12))
def test_random_boolean_seams_stay_closed_manifold_solids_with_their_own_vertices(seed):
    """Spheres, cubes and cylinders cut at random poses: whatever the repair does, the cut stays
    a closed 2-manifold manifold3d takes, every vertex of the uncut solid that survived the cut is
    still there, the volume moves by under 0.05 %, and the seam has fewer slivers."""
    import manifold3d

    rng = np.random.default_rng(seed)
    kind = seed % 3
    solid = manifold3d.Manifold.cube([8, 8, 8], True) if kind == 1 else manifold3d.Manifold.sphere(5.0, 24 + seed)
    tool = manifold3d.Manifold.cylinder(10, 3, 3, 12 + seed, True) if kind == 2 else manifold3d.Manifold.sphere(4.0, 40)
    tool = tool.rotate(list(rng.uniform(0, 360, 3))).translate(list(rng.uniform(-4, 4, 3)))
    uncut, _ = solid_arrays(solid)
    vertices, faces = solid_arrays(solid - tool)
    own = np.isin(position_keys(vertices), position_keys(uncut))
    seam = ~own[faces].all(axis=1)
    out_v, out_f, out_keep, _ = repaired_seam(vertices, faces, seam, own)
    assert is_watertight(out_f) and len(nonmanifold_vertices(out_f)) == 0
    manifold_solid(out_v, out_f)
    assert np.array_equal(np.sort(position_keys(out_v[out_keep])), np.sort(position_keys(vertices[own])))
    volume = signed_volume(vertices, faces)
    assert abs(signed_volume(out_v, out_f) - volume) <= 5e-4 * volume
    out_seam = ~out_keep[out_f].all(axis=1)
    assert degenerate_faces(out_v, out_f[out_seam]) <= degenerate_faces(vertices, faces[seam])
