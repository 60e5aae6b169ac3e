"""Intersecting face pairs of two meshes: exact reference, libigl, PyMeshLab on real fractures."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.errors import InputDataError
from bonegraph.geometry.overlap.intersections import intersecting_faces
from tri_tri_reference import reference_intersects


def box(lo, hi, subdivisions=0):
    mesh = trimesh.creation.box(bounds=[lo, hi])
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)


def sphere(centre, radius, subdivisions):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices) + centre, np.asarray(mesh.faces, dtype=np.int32)


def reference_pairs(va, fa, vb, fb):
    return {
        (i, j)
        for i in range(len(fa))
        for j in range(len(fb))
        if reference_intersects(va[fa[i]].tolist(), vb[fb[j]].tolist())
    }


def test_cubes_overlapping_by_a_box_match_the_exact_reference():
    va, fa = box([0, 0, 0], [2, 2, 2], 1)
    vb, fb = box([1.25, 0.5, 0.75], [3.0, 2.5, 2.75], 1)  # binary fractions: exact in float64
    found = intersecting_faces(va, fa, vb, fb)
    expected = reference_pairs(va, fa, vb, fb)
    assert set(map(tuple, found.pairs.tolist())) == expected
    assert len(expected) > 0
    # every reported segment lies on both triangles' planes
    normals_a = np.cross(va[fa[:, 1]] - va[fa[:, 0]], va[fa[:, 2]] - va[fa[:, 0]])
    ends = found.segments[~found.coplanar]
    rows = found.pairs[~found.coplanar, 0]
    offsets = np.einsum("ij,ikj->ik", normals_a[rows], ends - va[fa[rows, 0]][:, None])
    np.testing.assert_allclose(offsets, 0.0, atol=1e-9)


def test_disjoint_and_touching_cubes():
    va, fa = box([0, 0, 0], [1, 1, 1])
    vb, fb = box([2, 0, 0], [3, 1, 1])
    assert len(intersecting_faces(va, fa, vb, fb).pairs) == 0
    vb, fb = box([1, 0.25, 0.25], [2, 0.75, 0.75])  # face-to-face contact: coplanar pairs
    touching = intersecting_faces(va, fa, vb, fb)
    assert len(touching.pairs) > 0 and touching.coplanar.any()


def test_agrees_with_libigl_on_spheres():
    predicates = pytest.importorskip("igl.predicates")

    va, fa = sphere(np.zeros(3), 10.0, 4)
    vb, fb = sphere(np.array([15.0, 1.0, 0.5]), 10.0, 4)
    found = intersecting_faces(va, fa, vb, fb)
    _, pairs, _ = predicates.find_intersections(va, fa.astype(np.int64), vb, fb.astype(np.int64))
    assert set(map(tuple, found.pairs.tolist())) == set(map(tuple, pairs.tolist()))


def test_bad_input_is_named():
    va, fa = box([0, 0, 0], [1, 1, 1])
    with pytest.raises(InputDataError, match="mesh B"):
        intersecting_faces(va, fa, va, fa + 100)
    with pytest.raises(InputDataError, match="mesh A"):
        intersecting_faces(np.full_like(va, np.nan), fa, va, fa)


def shells(path):
    from bonegraph.geometry.mesh.topology import connected_components
    from bonegraph.io.meshes import read_stl

    vertices, faces = read_stl(path)
    count, labels = connected_components(faces, len(vertices))
    sizes = np.bincount(labels, minlength=count)
    parts = []
    for label in np.argsort(-sizes)[:2]:
        own = faces[labels == label]
        used, compact = np.unique(own, return_inverse=True)
        parts.append((vertices[used], compact.reshape(-1, 3).astype(np.int32)))
    return parts


@pytest.mark.shared_data
@pytest.mark.parametrize("case", ["104375", "462844", "136682"])
def test_agrees_with_pymeshlab_self_intersection_on_real_fractures(shared_data, case):
    from bonegraph.backends import pymeshlab

    (vh, fh), (vf, ff) = shells(shared_data / "fracture_insights_tibial_pcl" / "stl" / f"{case}.stl")
    found = intersecting_faces(vh, fh, vf, ff)
    ours = set(found.faces_a.tolist()) | {len(fh) + f for f in found.faces_b.tolist()}
    ms = pymeshlab().MeshSet()
    merged_faces = np.vstack([fh, ff + len(vh)])
    ms.add_mesh(pymeshlab().Mesh(np.vstack([vh, vf]), merged_faces))
    ms.compute_selection_by_self_intersections_per_face()
    theirs = set(np.flatnonzero(ms.current_mesh().face_selection_array()).tolist())
    assert len(ours) > 100
    agreement = len(ours & theirs) / len(ours | theirs)
    assert agreement >= 0.999, (len(ours), len(theirs), len(ours - theirs), len(theirs - ours))
