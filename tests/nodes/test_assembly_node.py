"""connect.assembly as a node, and connect.pins following its plan: a block resting on the floor
and against the wall of an L-shaped base gets one direction out of the corner, every pin of it
parallel to that direction (without the plan, the pins near the floor and the wall point some 70° apart);
the pinned block still slides out (independent manifold3d check); bad parameters are one line."""

from __future__ import annotations

import numpy as np
import pytest
from bonegraph_nodes import connect

import assembly_cases
from bonegraph.artifacts import Fragments, Mesh
from bonegraph.errors import InputDataError
from bonegraph.params import validate_params

PIN = {"diameter_mm": 2.0, "length_mm": 6.0, "min_wall_mm": 1.0, "count": 2, "contact_mm": 0.5}


def as_fragments(meshes: dict) -> Fragments:
    return Fragments.from_dict({name: Mesh(*mesh) for name, mesh in meshes.items()})


def corner() -> Fragments:
    return as_fragments(assembly_cases.corner())


def assembly(fragments: Fragments, **values) -> dict:
    params = validate_params(connect.AssemblyParams, values, "connect.assembly")
    return connect.assembly(fragments=fragments, params=params)


def pins(fragments: Fragments, plan=None) -> dict:
    params = validate_params(connect.PinParams, PIN, "connect.pins")
    return connect.pins(fragments=fragments, params=params, plan=plan)


def pin_axes(table) -> np.ndarray:
    return np.array([[row["axis_x"], row["axis_y"], row["axis_z"]] for row in table.rows if row["status"] == "placed"])


def degrees_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(a @ b), -1.0, 1.0))))


def test_the_corner_block_leaves_between_wall_and_floor_and_its_pins_follow():
    fragments = corner()
    out = assembly(fragments)
    plan = out["plan"].data
    assert plan["assembles"] and [s["fragment"] for s in plan["sequence"]] == ["base", "block"]
    step = plan["sequence"][1]
    direction = np.asarray(step["direction_out"])
    assert step["status"] == "free" and step["onto"] == ["base"] and step["drafted_mm3"] == 0.0
    assert direction[0] > 0.1 and direction[2] > 0.1  # away from the wall and up from the floor
    assert out["fragments"]["block"] is fragments["block"]  # nothing drafted
    (row,) = [r for r in out["table"].rows if r["fragment"] == "block"]
    assert row["status"] == "free" and row["onto"] == "base"

    free_axes = pin_axes(pins(fragments)["table"])
    assert len(free_axes) == 2 and degrees_between(*free_axes) > 45  # towards the floor and the wall

    pinned = pins(out["fragments"], out["plan"])
    axes = pin_axes(pinned["table"])
    assert len(axes) == 2
    assert max(degrees_between(axis, direction) for axis in axes) < 1e-6
    holed = {name: (m.vertices, m.faces) for name, m in pinned["fragments"].items()}
    assert assembly_cases.slides_out_freely(holed["block"], [holed["base"]], direction)
    for name in pinned["pins"].names:  # each pin comes out of the base's hole with the block
        pin = pinned["pins"][name]
        assert assembly_cases.slides_out_freely((pin.vertices, pin.faces), [holed["base"]], direction)


def test_the_pins_of_a_plane_cut_are_drilled_along_its_normal():
    out = assembly(as_fragments(assembly_cases.plane_cut()))
    (step,) = out["plan"].data["sequence"][1:]
    assert step["status"] == "free" and step["drafted_mm3"] == 0.0
    axes = pin_axes(pins(out["fragments"], out["plan"])["table"])
    assert len(axes) == 2
    assert max(degrees_between(axis, np.array([0.0, 0.0, 1.0])) for axis in axes) < 0.5
    assert max(degrees_between(axis, np.asarray(step["direction_out"])) for axis in axes) < 1e-6


def test_a_base_that_is_not_a_fragment_is_refused_in_one_line():
    with pytest.raises(InputDataError, match=r"base 'femur' is not a fragment \(there are base, block\)"):
        assembly(corner(), base="femur")


def test_a_draft_clearance_not_above_the_kept_gap_is_refused():
    with pytest.raises(InputDataError, match="clearance_mm 0.1 must be above min_gap_mm 0.1"):
        assembly(corner(), clearance_mm=0.1)


def test_a_proof_step_not_below_the_kept_gap_is_refused():
    with pytest.raises(InputDataError, match="min_step_mm 0.2 must be below min_gap_mm 0.1"):
        assembly(corner(), min_step_mm=0.2)
