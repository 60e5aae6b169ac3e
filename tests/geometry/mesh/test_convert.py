"""Conversions to PyMeshLab / Open3D meshes keep arrays exactly and reject bad arrays."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh import convert


@pytest.fixture
def arrays():
    s = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    return np.asarray(s.vertices) + 1000.0, np.asarray(s.faces, dtype=np.int32)


@pytest.mark.parametrize(
    ("to", "back"),
    [
        (convert.to_pymeshlab, convert.from_pymeshlab),
        (convert.to_open3d, convert.from_open3d),
        (convert.to_open3d_tensor, convert.from_open3d_tensor),
    ],
)
def test_round_trip_is_exact(arrays, to, back):
    vertices, faces = back(to(*arrays))
    assert vertices.dtype == np.float64 and faces.dtype == np.int32
    assert np.array_equal(vertices, arrays[0]) and np.array_equal(faces, arrays[1])


def test_meshset_round_trip(arrays):
    vertices, faces = convert.current_arrays(convert.meshset(*arrays))
    assert np.array_equal(vertices, arrays[0]) and np.array_equal(faces, arrays[1])


@pytest.mark.parametrize(
    "damage",
    [
        lambda v, f: (v, f + len(v)),
        lambda v, f: (v, -f),
        lambda v, f: (np.where(np.arange(len(v))[:, None] == 3, np.nan, v), f),
        lambda v, f: (v, f[:0]),
        lambda v, f: (v[:, :2], f),
        lambda v, f: (v, f.astype(float)),
    ],
)
def test_bad_arrays_never_reach_the_library(arrays, damage):
    vertices, faces = damage(*arrays)
    for to in (convert.to_pymeshlab, convert.to_open3d, convert.to_open3d_tensor):
        with pytest.raises(InputDataError):
            to(vertices, faces, "frag")
