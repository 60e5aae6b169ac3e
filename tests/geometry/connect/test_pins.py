"""Pins across a fracture interface: placement, cortex check, holes and assembly by Boolean."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bonegraph.errors import InputDataError
from bonegraph.geometry.connect.pins import (
    PinSettings,
    frame_along,
    hole_surface_samples,
    place_pins,
)
from bonegraph.geometry.mesh.solid import manifold_solid, solid_arrays
from bonegraph.geometry.mesh.topology import vertex_normals


def box(lo, hi, edge_mm=1.25):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, edge_mm)
    mesh = trimesh.Trimesh(v, f, process=True)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def volume(solid) -> float:
    return float(solid.volume())


def test_frame_and_normals():
    for axis in ([0, 0, 1], [1, 0, 0], [0.3, -0.4, 0.87]):
        r = frame_along(np.array(axis, float))
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(r[:, 2], np.array(axis) / np.linalg.norm(axis))
        assert np.linalg.det(r) == pytest.approx(1.0)
    v, f = box([0, 0, 0], [2, 2, 2])
    n = vertex_normals(v, f)
    top = np.isclose(v[:, 2], 2) & (v[:, 0] > 0.1) & (v[:, 0] < 1.9) & (v[:, 1] > 0.1) & (v[:, 1] < 1.9)
    np.testing.assert_allclose(n[top], [[0, 0, 1]] * top.sum(), atol=1e-12)


def test_hole_samples_lie_on_the_cylinder():
    centre, axis = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.6, 0.8])
    p = hole_surface_samples(centre, axis, 1.6, 5.1) - centre
    t = p @ axis
    radial = np.linalg.norm(p - t[:, None] * axis, axis=1)
    on_side = np.isclose(radial, 1.6)
    on_cap = np.isclose(np.abs(t), 5.1)
    assert np.all(on_side | on_cap) and np.all(np.abs(t) <= 5.1 + 1e-9) and np.all(radial <= 1.6 + 1e-9)
    assert on_cap.sum() > 20 and on_side.sum() > 200


def two_blocks(gap=0.1, bottom=0.0):
    return {
        "lower": box([0, 0, bottom], [20, 20, 10]),
        "upper": box([0, 0, 10 + gap], [20, 20, 20]),
    }


def test_pin_goes_through_both_blocks_and_assembles():
    fragments = two_blocks()
    settings = PinSettings(diameter_mm=3.0, length_mm=10.0, tolerance_mm=0.2, min_wall_mm=1.0, count=1)
    result = place_pins(fragments, settings)
    assert list(result.pins) == ["pin_lower-upper_1"]
    row = result.rows[0]
    np.testing.assert_allclose([row["x_mm"], row["y_mm"], row["z_mm"]], [10, 10, 10.05], atol=1e-6)
    np.testing.assert_allclose([row["axis_x"], row["axis_y"], row["axis_z"]], [0, 0, 1], atol=1e-9)
    # the deepest wall is under the hole bottoms: 20 - (10.05 + 5.1) = 4.85 mm in the upper block
    assert row["min_wall_mm"] == pytest.approx(4.85, abs=0.01)

    pin = manifold_solid(*result.pins["pin_lower-upper_1"], "pin")
    r = 1.5
    assert volume(pin) == pytest.approx(24 * np.sin(2 * np.pi / 48) * r * r * 10, rel=1e-4)
    for name, (v, f) in fragments.items():
        original = manifold_solid(v, f, name)
        holed = manifold_solid(*result.fragments[name], name)
        assert volume(pin ^ holed) == pytest.approx(0.0, abs=1e-3)  # the pin fits: no interference
        # the pin sits in this fragment's hole: (10 - 0.1) / 2 mm of its length is inside each block
        assert volume(pin ^ original) == pytest.approx(volume(pin) * 4.95 / 10, rel=1e-3)
        hole_r, hole_depth = 1.6, 5.1 - 0.05
        removed = volume(original) - volume(holed)
        assert removed == pytest.approx(24 * np.sin(2 * np.pi / 48) * hole_r**2 * hole_depth, rel=1e-3)
        assert holed.genus() == 0  # a blind hole, not a tunnel


def test_pin_that_would_break_through_is_skipped_with_its_best_site_or_stops_when_required():
    """The lower plate is 3 mm thick and the hole 5.05 mm deep: no site of the contact zone holds
    it, so the interface gets no pin, says why and where it tried, and the plates stay whole."""
    fragments = two_blocks(bottom=7.0)
    result = place_pins(fragments, PinSettings(count=1))
    assert result.pins == {} and result.rows == []
    assert all(result.fragments[name] is fragments[name] for name in fragments)
    (skip,) = result.skipped
    assert skip["pin"] == "pin_lower-upper_1" and (skip["fragment_a"], skip["fragment_b"]) == ("lower", "upper")
    # the hole reaches 10.05 - 5.1 = 4.95 mm, 2.05 mm below the plate's underside at z 7
    assert skip["min_wall_mm"] == pytest.approx(-2.05, abs=0.01)
    assert skip["reason"].startswith("its hole breaks through the cortex by 2.05 mm")
    assert skip["z_mm"] == pytest.approx(10.05, abs=1e-6)  # mid-gap, where the pin would have sat
    # the 20 x 20 mm contact face, plus the vertex areas its rim takes from the sides
    assert 400.0 <= skip["contact_area_mm2"] < 440.0
    with pytest.raises(InputDataError, match=r"^pin_lower-upper_1 at \(.*\) mm between 'lower' and 'upper': its hole "
                       r"breaks through the cortex by 2\.05 mm.*set required false"):
        place_pins(fragments, PinSettings(count=1, required=True))


def test_too_little_contact_is_listed_without_a_site():
    result = place_pins(two_blocks(), PinSettings(min_contact_area_mm2=1000.0))
    (skip,) = result.skipped
    assert result.pins == {} and skip["pin"] == "" and skip["min_wall_mm"] is None and skip["x_mm"] is None
    assert skip["reason"] == f"{skip['contact_area_mm2']:.1f} mm² of contact, less than min_contact_area_mm2 1000.0"


def test_a_pin_refused_at_the_zone_centre_moves_where_the_wall_holds():
    """A pocket under the middle of the lower block leaves 3 mm of bone there (the 5.05 mm hole
    would break through); the pin moves off the pocket, away from the sides too."""
    lower = manifold_solid(*box([0, 0, 0], [20, 20, 10]), "lower") - manifold_solid(
        *box([7, 7, -1], [13, 13, 7]), "pocket"
    )
    fragments = {"lower": solid_arrays(lower.refine_to_length(1.25)), "upper": box([0, 0, 10.1], [20, 20, 20])}
    (row,) = place_pins(fragments, PinSettings(count=1)).rows
    assert row["min_wall_mm"] >= 1.0
    x, y = row["x_mm"], row["y_mm"]
    hole_r = 1.6
    off_pocket = max(7 - (x + hole_r), (x - hole_r) - 13, 7 - (y + hole_r), (y - hole_r) - 13)
    assert off_pocket >= 1.0 - 1e-6  # the hole's side keeps a wall from the pocket
    assert min(x, y, 20 - x, 20 - y) - hole_r >= 1.0 - 1e-6  # and from the block's sides


def test_an_automatic_count_drops_the_pins_the_bone_cannot_hold():
    """The lower block is 10 mm thick on one half and 3 mm on the other: of the three pins its
    800 mm² of contact asks for, those over the thin half cannot keep a wall, so fewer, larger
    clusters are planned until every pin fits (here one, in the thick half)."""
    lower = manifold_solid(*box([0, 0, 0], [20, 20, 10]), "thick") + manifold_solid(
        *box([20, 0, 7], [40, 20, 10]), "thin"
    )
    fragments = {"lower": solid_arrays(lower.refine_to_length(1.25)), "upper": box([0, 0, 10.1], [40, 20, 20])}
    result = place_pins(fragments, PinSettings())
    assert 1 <= len(result.rows) < 3 and result.skipped == []
    assert all(row["min_wall_mm"] >= 1.0 and row["x_mm"] < 20 for row in result.rows)
    # a count asked for is kept: the pins over the thick half are cut, those over the thin half skipped
    result = place_pins(fragments, PinSettings(count=3))
    assert result.rows and result.skipped and len(result.rows) + len(result.skipped) == 3
    assert all(row["x_mm"] < 20 for row in result.rows) and all(row["x_mm"] > 20 for row in result.skipped)
    assert all("breaks through the cortex" in row["reason"] for row in result.skipped)
    assert set(result.pins) == {row["pin"] for row in result.rows}


def test_thin_wall_is_refused_with_the_measured_wall():
    fragments = two_blocks(bottom=4.0)  # hole bottom at 4.95 mm: 0.95 mm of wall
    (skip,) = place_pins(fragments, PinSettings(min_wall_mm=1.0, count=1)).skipped
    assert skip["min_wall_mm"] == pytest.approx(0.95, abs=0.01)
    assert skip["reason"].startswith("its hole leaves 0.95 mm of wall")
    with pytest.raises(InputDataError, match=r"leaves 0\.9\d mm of wall"):
        place_pins(fragments, PinSettings(min_wall_mm=1.0, count=1, required=True))
    row = place_pins(fragments, PinSettings(min_wall_mm=0.5, count=1)).rows[0]
    assert row["min_wall_mm"] == pytest.approx(0.95, abs=0.01)


def test_contact_area_sets_the_pin_count():
    fragments = two_blocks()
    result = place_pins(fragments, PinSettings(area_per_pin_mm2=150.0, max_count=2))
    assert len(result.pins) == 2  # 400 mm² of contact
    centres = np.array([[r["x_mm"], r["y_mm"]] for r in result.rows])
    assert np.linalg.norm(centres[0] - centres[1]) > 5.0
    holed = manifold_solid(*result.fragments["lower"], "lower")
    for name in result.pins:
        assert volume(manifold_solid(*result.pins[name], name) ^ holed) == pytest.approx(0.0, abs=1e-3)


def test_separate_fragments_get_no_pin():
    fragments = {"a": box([0, 0, 0], [5, 5, 5]), "b": box([0, 0, 8], [5, 5, 12])}
    result = place_pins(fragments, PinSettings())
    assert result.pins == {} and result.rows == [] and result.skipped == []
    assert result.fragments["a"] is fragments["a"]


def test_open_fragment_is_rejected_by_name():
    v, f = box([0, 0, 0], [20, 20, 10])
    fragments = {"lower": (v, f[:-2]), "upper": box([0, 0, 10.1], [20, 20, 20])}
    with pytest.raises(InputDataError, match="lower: not a closed 2-manifold"):
        place_pins(fragments, PinSettings())


def real_case(shared_data, case):
    scene = trimesh.load(shared_data / f"fracture_insights_tibial_pcl/stl/{case}.stl", process=True)
    parts = sorted(scene.split(only_watertight=False), key=lambda m: -len(m.faces))
    host, fragment = parts[0], parts[1]
    return {
        "host": (np.asarray(host.vertices), np.asarray(host.faces)),
        "fragment": (np.asarray(fragment.vertices), np.asarray(fragment.faces)),
    }


@pytest.mark.shared_data
def test_real_avulsion_fragment_pin_fits(shared_data):
    fragments = real_case(shared_data, "462844")
    result = place_pins(fragments, PinSettings(diameter_mm=1.5, length_mm=4.0, min_wall_mm=0.5))
    assert list(result.pins) == ["pin_host-fragment_1"]
    assert result.rows[0]["min_wall_mm"] >= 0.5
    pin = manifold_solid(*result.pins["pin_host-fragment_1"], "pin")
    for name in fragments:
        assert volume(pin ^ manifold_solid(*result.fragments[name], name)) == pytest.approx(0.0, abs=1e-3)
        assert volume(pin ^ manifold_solid(*fragments[name], name)) > 0.4 * volume(pin)  # in both


@pytest.mark.shared_data
def test_real_thin_fragment_skips_a_long_pin(shared_data):
    fragments = real_case(shared_data, "104375")
    settings = PinSettings(diameter_mm=3.0, length_mm=10.0, min_wall_mm=0.8)
    result = place_pins(fragments, settings)
    (skip,) = result.skipped
    assert result.pins == {} and skip["pin"] == "pin_host-fragment_1" and skip["min_wall_mm"] < 0
    assert skip["reason"].startswith("its hole breaks through the cortex by")
    with pytest.raises(InputDataError, match=r"pin_host-fragment_1 at .* breaks through the cortex by"):
        place_pins(fragments, replace(settings, required=True))


@pytest.mark.shared_data
def test_real_thin_fragment_takes_a_short_pin_where_it_is_thick_enough(shared_data):
    """A 6 mm x 2 mm pin breaks through the 13 mm avulsion fragment at its contact zone's
    centre; another site of the zone leaves the wall."""
    fragments = real_case(shared_data, "104375")
    (row,) = place_pins(fragments, PinSettings(diameter_mm=2.0, length_mm=6.0, min_wall_mm=0.8)).rows
    assert row["min_wall_mm"] >= 0.8


@pytest.mark.slow
def test_phantom_pins_assemble(tmp_path):
    """The demo graph's phantom up to connect.pins: every pin fits its holes and lies in both fragments."""
    import bonegraph

    graph = Path(__file__).resolve().parents[3] / "graphs" / "demo.json"
    result = bonegraph.run(graph, until="pins", cache_dir=tmp_path / "cache", executor="serial")
    before, holed = result.artifact("remove.fragments"), result.artifact("pins.fragments")
    pins, rows = result.artifact("pins.pins"), result.artifact("pins.table").rows
    assert len(pins.names) >= 2 and all(row["min_wall_mm"] >= 1.0 for row in rows)
    for row in rows:
        pin = manifold_solid(pins[row["pin"]].vertices, pins[row["pin"]].faces, row["pin"])
        for name in (row["fragment_a"], row["fragment_b"]):
            assert volume(pin ^ manifold_solid(holed[name].vertices, holed[name].faces, name)) == pytest.approx(
                0.0, abs=1e-3
            )
            inside = volume(pin ^ manifold_solid(before[name].vertices, before[name].faces, name))
            assert inside > 0.4 * volume(pin)  # about half the pin sits in each fragment
