"""Edge/vertex incidence, components, orientation, volume and area on known meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.geometry.mesh import topology as T


def cube() -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box(extents=(2.0, 3.0, 4.0))
    return np.asarray(box.vertices), np.asarray(box.faces)


def sphere(radius: float = 10.0, centre=(0.0, 0.0, 0.0), level: int = 3):
    s = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces)


def test_closed_cube_is_watertight_with_exact_volume_and_area():
    v, f = cube()
    report = T.mesh_report(v, f)
    assert report["watertight"] and report["consistently_oriented"] and report["orientable"]
    assert report["boundary_edges"] == 0 and report["nonmanifold_edges"] == 0
    assert report["volume_mm3"] == pytest.approx(24.0)
    assert report["area_mm2"] == pytest.approx(2 * (6 + 8 + 12))
    assert report["components"] == 1
    assert T.edge_topology(f).edges.shape == (18, 2)


def test_hole_gives_boundary_edges_and_not_watertight():
    v, f = sphere()
    open_faces = f[1:]
    topo = T.edge_topology(open_faces)
    assert topo.n_boundary_edges == 3
    assert not T.is_watertight(open_faces)
    assert T.is_watertight(f)


def test_nonmanifold_edge_counted():
    v, f = cube()
    # a fin: one extra triangle hanging on an existing edge
    a, b = f[0, 0], f[0, 1]
    v2 = np.vstack([v, [[5.0, 5.0, 5.0]]])
    f2 = np.vstack([f, [[a, b, len(v)]]])
    topo = T.edge_topology(f2)
    assert topo.n_nonmanifold_edges == 1
    assert sorted(topo.nonmanifold_edges[0]) == sorted([a, b])
    assert not T.is_watertight(f2)
    assert T.mesh_report(v2, f2)["boundary_edges"] == 2


def test_pinched_vertex_is_nonmanifold_but_edges_are_fine():
    v1, f1 = cube()
    # a second cube, shifted so its far corner lands on vertex 0 of the first, shares that vertex
    opposite = int(np.argmax(np.linalg.norm(v1 - v1[0], axis=1)))
    v2 = v1 + (v1[0] - v1[opposite])
    f2 = f1 + len(v1)
    f2[f2 == opposite + len(v1)] = 0
    vertices = np.vstack([v1, v2])
    faces = np.vstack([f1, f2])
    assert np.allclose(vertices[opposite + len(v1)], vertices[0])
    assert T.is_watertight(faces)
    assert T.nonmanifold_vertices(faces).tolist() == [0]
    assert T.connected_components(faces)[0] == 1


def test_components_sorted_by_size():
    v1, f1 = sphere(level=2)
    v2, f2 = sphere(level=1, centre=(50.0, 0, 0))
    faces = np.vstack([f2, f1 + len(v2)])
    count, labels = T.connected_components(faces)
    assert count == 2
    assert np.all(labels[: len(f2)] == 1) and np.all(labels[len(f2) :] == 0)


def test_flipped_patch_is_detected_and_reoriented_outward():
    v, f = sphere()
    bad = f.copy()
    bad[:50] = bad[:50, ::-1]
    assert T.edge_topology(bad).n_misoriented_edges > 0
    assert not T.mesh_report(v, bad)["consistently_oriented"]
    fixed, flipped = T.orient_faces(v, bad)
    assert flipped == 50
    assert T.edge_topology(fixed).n_misoriented_edges == 0
    assert T.signed_volume(v, fixed) == pytest.approx(T.signed_volume(v, f))


def test_inside_out_shell_turned_outward():
    v, f = sphere(radius=5.0)
    fixed, flipped = T.orient_faces(v, f[:, ::-1])
    assert flipped == len(f)
    assert T.signed_volume(v, fixed) > 0
    assert T.signed_volume(v, fixed) == pytest.approx(4 / 3 * np.pi * 125, rel=0.01)


def test_moebius_band_is_not_orientable():
    k = 12
    angle = np.linspace(0, 2 * np.pi, k, endpoint=False)
    twist = angle / 2
    centre = np.stack([np.cos(angle), np.sin(angle), np.zeros(k)], axis=1) * 5
    offset = np.stack([np.cos(angle) * np.cos(twist), np.sin(angle) * np.cos(twist), np.sin(twist)], axis=1)
    vertices = np.vstack([centre + offset, centre - offset])
    i = np.arange(k)
    j = (i + 1) % k
    top, bottom = i, i + k
    top_next = np.where(j == 0, k, j)  # the band closes with a half twist: top meets bottom
    bottom_next = np.where(j == 0, 0, j + k)
    faces = np.vstack([np.stack([top, bottom, top_next], 1), np.stack([bottom, bottom_next, top_next], 1)])
    assert T.edge_topology(faces).n_nonmanifold_edges == 0
    assert not T.mesh_report(vertices, faces)["orientable"]
    assert T.orientation_flips(sphere()[1])[1]


def test_volume_accurate_far_from_origin():
    v, f = cube()
    assert T.signed_volume(v + 1e6, f) == pytest.approx(24.0, rel=1e-9)


def test_a_vertex_pushed_past_its_neighbour_folds_two_faces_a_dent_none():
    sphere = trimesh.creation.uv_sphere(radius=8.0, count=[48, 48])
    vertices, faces = np.array(sphere.vertices), np.array(sphere.faces)
    assert not T.folded_faces(vertices, faces).any()
    assert not T.folded_faces(vertices * 1.01, faces).any()
    tip = int(np.argmax(vertices[:, 0]))  # on the equator at (8, 0, 0)
    ring = np.unique(faces[(faces == tip).any(axis=1)])
    dented = vertices.copy()
    dented[tip, 0] = vertices[ring[ring != tip], 0].min() - 0.05  # a dent: the fan still faces outward
    assert not T.folded_faces(dented, faces).any()
    beyond = ring[np.argmax(vertices[ring, 1])]  # the neighbour farthest along +y
    dented[tip] = vertices[beyond] + [0.0, 0.8, 0.0]  # past it: the faces between turn over
    folded = np.flatnonzero(T.folded_faces(dented, faces))
    assert len(folded) >= 1 and np.all((faces[folded] == tip).any(axis=1))


def test_a_degenerate_face_never_counts_as_folded():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])  # a zero-area face beside a flat one
    assert not T.folded_faces(vertices, faces).any()
