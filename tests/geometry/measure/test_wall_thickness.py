"""geometry/measure/wall_thickness.py and wall_thickening.py on solids with walls of known thickness."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.measure.wall_thickening import thicken_walls
from bonegraph.geometry.measure.wall_thickness import Walls, ray_thickness, ring_median, thin_regions, vertex_thickness
from wall_cases import cube_with_fin


def test_the_fin_reads_its_thickness_and_nothing_else_is_thin():
    v, f = cube_with_fin(0.5)
    thickness = vertex_thickness(v, f)
    on_fin_faces = (v[:, 0] > 10.5) & (v[:, 0] < 17.5) & (np.abs(np.abs(v[:, 2] - 5.0) - 0.25) < 1e-6)
    inside = on_fin_faces & (v[:, 1] > 1.5) & (v[:, 1] < 8.5)  # a ring in from the rims
    assert np.allclose(thickness[inside], 0.5, atol=1e-4)
    assert thickness[~on_fin_faces].min() > 0.45  # the fin's rims read through its width, the cube ~10 mm
    (region,) = thin_regions(v, f, 0.8)
    assert region.new  # no reference: nothing says it was thin before
    assert region.min_mm == pytest.approx(0.5, abs=1e-4)
    assert 110.0 < region.area_mm2 < 140.0  # the two 8 x 8 mm faces, less a ring at the rims
    assert region.centroid_mm == pytest.approx((14.0, 5.0, 5.0), abs=0.3)


def test_a_single_grazing_ray_does_not_make_a_wall():
    v, f = cube_with_fin(3.0)
    rays, across = ray_thickness(v, f)
    rays[np.argmax(v[:, 0])] = 0.01  # one vertex at the fin's tip reads a graze
    walls = Walls(ring_median(rays, f), across)
    assert walls.thickness.min() > 2.9
    assert thin_regions(v, f, 0.8, walls=walls) == []


def test_thin_walls_are_told_apart_by_the_reference_by_nearest_point():
    thin, thick = cube_with_fin(0.5), cube_with_fin(3.0, edge=0.7)  # other triangulation
    (already,) = thin_regions(*thin, 0.8, reference=thin)
    (made,) = thin_regions(*thin, 0.8, reference=thick)
    assert not already.new and made.new
    assert made.area_mm2 == pytest.approx(already.area_mm2)


def test_thickening_brings_a_half_millimetre_plate_to_the_minimum_wall():
    v, f = cube_with_fin(0.5)
    result = thicken_walls(v, f, 0.8)
    assert vertex_thickness(result.vertices, f).min() >= 0.8
    assert result.new_self_intersecting_faces == 0
    moved = np.linalg.norm(result.vertices - v, axis=1)
    assert moved.max() <= 0.5 * (0.8 - 0.5) + 0.03  # each side moves by half the deficit
    assert moved[v[:, 0] < 8.0].max() == 0.0  # far from the fin nothing moves
