"""geometry.thin_trim: walls a removal made thinner than the print minimum are cut off, nothing else."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest

from bonegraph.geometry.boolean_ops import manifold_solid
from bonegraph.geometry.signed_distance import SurfaceQuery
from bonegraph.geometry.thin_trim import trim_new_thin
from bonegraph.geometry.topology import signed_volume
from bonegraph.geometry.wall_thickness import thin_regions
from overlap_cases import arrays
from wall_cases import cube_with_fin

FIN_MM3 = 8.0 * 8.0 * 0.4  # the 0.4 mm fin's part outside the cube


def test_a_fin_thinned_from_3_mm_to_0_4_mm_is_cut_back_to_the_cube():
    thin, thick = cube_with_fin(0.4), cube_with_fin(3.0)
    trimmed = trim_new_thin(*thin, thick, 0.8)
    assert trimmed.regions == 1 and trimmed.left_mm2 == 0.0
    assert FIN_MM3 - 1.0 <= trimmed.volume_mm3 <= FIN_MM3
    assert trimmed.volume_mm3 == pytest.approx(signed_volume(*thin) - signed_volume(trimmed.vertices, trimmed.faces))
    assert manifold_solid(trimmed.vertices, trimmed.faces).status() == manifold3d.Error.NoError
    cube = arrays(manifold3d.Manifold.cube([10.0, 10.0, 10.0]))
    assert np.abs(SurfaceQuery(*cube).signed_distance(trimmed.vertices)).max() < 0.25  # a stub under a voxel
    assert not [r for r in thin_regions(trimmed.vertices, trimmed.faces, 0.8, thick) if r.new]
    away = thin[0][thin[0][:, 0] < 8.0]  # the cube 1 mm and more from the fin's root
    assert np.abs(SurfaceQuery(trimmed.vertices, trimmed.faces).signed_distance(away)).max() < 1e-6


def test_a_wall_as_thin_in_the_input_is_left_alone():
    thin = cube_with_fin(0.4)
    trimmed = trim_new_thin(*thin, thin, 0.8)
    assert trimmed.regions == 0 and trimmed.volume_mm3 == 0.0
    assert trimmed.vertices is thin[0] and trimmed.faces is thin[1]


def test_a_wall_thinned_but_still_printable_is_left_alone():
    part = cube_with_fin(1.2)
    trimmed = trim_new_thin(*part, cube_with_fin(3.0), 0.8)
    assert trimmed.regions == 0 and trimmed.vertices is part[0]
