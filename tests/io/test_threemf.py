"""3MF packages: float32 coordinates that read back exactly, colours as base materials, placed
build items; lib3mf reads them strictly with no warning."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
import trimesh

from bonegraph.io.threemf import threemf_bytes, threemf_meshes
from print_clients import lib3mf_read


def parts():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    box = trimesh.creation.box(extents=(10.0, 20.0, 5.0))
    return [("sphere", np.asarray(sphere.vertices), np.asarray(sphere.faces)),
            ('pin "a"', np.asarray(box.vertices), np.asarray(box.faces))]


def placed():
    turn = np.eye(4)
    turn[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    turn[:3, 3] = [50.0, 60.0, 2.5]
    return [np.eye(4), turn]


def test_a_package_reads_back_with_its_names_float32_coordinates_and_placements():
    data = threemf_bytes(parts(), colors=[(0.8, 0.78, 0.72), (0.45, 0.47, 0.52)], placements=placed())
    back = threemf_meshes(data)
    assert [name for name, *_ in back] == ["sphere", 'pin "a"']
    for (_, v, f), (_, v_back, f_back, placement), expected in zip(parts(), back, placed(), strict=True):
        assert np.array_equal(v_back, v.astype(np.float32).astype(np.float64))
        assert np.array_equal(f_back, f) and np.allclose(placement, expected)
    with zipfile.ZipFile(io.BytesIO(data)) as package:
        assert b'<base name="sphere" displaycolor="#CCC7B8"/>' in package.read("3D/3dmodel.model")
    assert threemf_bytes(parts()) == threemf_bytes(parts())  # byte-deterministic


def test_lib3mf_reads_colours_and_placements_strictly_without_warning(tmp_path):
    pytest.importorskip("lib3mf", reason="lib3mf not installed (pip install -e '.[test]')")
    path = tmp_path / "plate.3mf"
    path.write_bytes(threemf_bytes(parts(), colors=[(0.8, 0.78, 0.72), (0.45, 0.47, 0.52)], placements=placed()))
    assert lib3mf_read(path) == (0, [("sphere", True), ('pin "a"', True)])
