"""geometry.removal.thin_trim: walls a removal made thinner than the print minimum are cut off, nothing else."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest

from bonegraph.geometry.measure.wall_thickness import thin_regions
from bonegraph.geometry.mesh.solid import manifold_solid
from bonegraph.geometry.mesh.topology import signed_volume
from bonegraph.geometry.removal.thin_trim import SKIN_MM, trim_new_thin
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery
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


def folded_cube_top() -> tuple[tuple, tuple]:
    """(cube, folded): a 10 mm cube and the same with its top vertices within 1 mm of the top's
    centre pushed 1.5 mm sideways and 0.2 mm down, over their neighbours (a fold that reads as a
    0.1 mm wall: the rays from the folded faces hit the faces folded over them)."""
    cube = arrays(manifold3d.Manifold.cube([10.0, 10.0, 10.0]).refine_to_length(0.5))
    vertices = cube[0].copy()
    top = (np.abs(vertices[:, 2] - 10.0) < 1e-9) & (np.linalg.norm(vertices[:, :2] - 5.0, axis=1) < 1.0)
    vertices[top] += [1.5, 0.0, -0.2]
    return cube, (vertices, cube[1])


def test_a_fold_that_reads_thin_is_cleared_near_it_only():
    from bonegraph.geometry.removal.thin_trim import _without_lips

    cube, folded = folded_cube_top()
    regions = [r for r in thin_regions(*folded, 0.8, cube) if r.new]
    assert regions and min(r.min_mm for r in regions) < 0.2
    whole = trim_new_thin(*folded, cube, 0.8)
    assert whole.regions >= 1 and whole.left_mm2 == 0.0 and whole.volume_mm3 < 2.0
    vertices, faces = _without_lips(*folded, [r.vertices for r in regions], 0.8, rebuild=True)
    assert not [r for r in thin_regions(vertices, faces, 0.8, cube) if r.new]
    assert np.abs(SurfaceQuery(*cube).signed_distance(vertices)).max() < 0.2 + SKIN_MM + 0.05  # fold + skin
    away = cube[0][cube[0][:, 2] < 8.0]
    assert np.abs(SurfaceQuery(vertices, faces).signed_distance(away)).max() < 1e-6
