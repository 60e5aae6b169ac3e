"""Plate layout: boxes inside the bed, at least the spacing apart, overflow to further plates;
the footprint turn finds the smallest box."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.geometry.printing.layout import footprint_turn, shelf_layout


def placed_boxes(sizes, plate, corner, turned):
    extent = np.where(turned[:, None], np.asarray(sizes)[:, ::-1], sizes)
    return corner, corner + extent


def assert_apart_and_inside(sizes, bed, spacing, plate, corner, turned):
    low, high = placed_boxes(sizes, plate, corner, turned)
    assert np.all(low >= -1e-9) and np.all(high <= np.asarray(bed) + 1e-9)
    for i in range(len(sizes)):
        for j in range(i + 1, len(sizes)):
            if plate[i] != plate[j]:
                continue
            gap = np.maximum(low[j] - high[i], low[i] - high[j])  # per axis, > 0 where apart
            assert gap.max() >= spacing - 1e-9, (i, j)


def test_boxes_stay_inside_the_bed_and_apart():
    rng = np.random.default_rng(3)
    sizes = rng.uniform(10, 60, size=(12, 2))
    plate, corner, turned = shelf_layout(sizes, (250.0, 210.0), 5.0)
    assert set(plate.tolist()) == {0}
    assert_apart_and_inside(sizes, (250.0, 210.0), 5.0, plate, corner, turned)


def test_what_does_not_fit_goes_to_a_second_plate():
    sizes = np.array([[150.0, 120.0], [150.0, 120.0], [20.0, 10.0]])
    plate, corner, turned = shelf_layout(sizes, (250.0, 210.0), 5.0)
    assert sorted(plate.tolist()) == [0, 0, 1]
    assert plate[0] != plate[1]  # two 150 x 120 boxes cannot share one 250 x 210 bed
    assert_apart_and_inside(sizes, (250.0, 210.0), 5.0, plate, corner, turned)


def test_a_long_box_is_turned_to_fit_and_one_too_large_is_named():
    plate, corner, turned = shelf_layout(np.array([[20.0, 240.0]]), (250.0, 210.0), 5.0)
    assert turned[0] and corner[0] == pytest.approx([5.0, 95.0])
    with pytest.raises(ValueError, match=r"box 1 of \[260.0, 220.0\] mm is larger than the bed"):
        shelf_layout(np.array([[10.0, 10.0], [260.0, 220.0]]), (250.0, 210.0), 5.0)


def test_the_footprint_turn_lays_a_rotated_rectangle_square():
    corners = np.array([[0, 0], [40, 0], [40, 10], [0, 10]], float)
    angle = np.radians(30)
    turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    found, size = footprint_turn(corners @ turn.T)
    assert sorted(size) == pytest.approx([10.0, 40.0])
    assert np.degrees(found) % 90 == pytest.approx(60.0)
