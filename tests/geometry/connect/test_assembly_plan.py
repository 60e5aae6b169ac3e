"""The assembly plan on parts with a known way together (tests/assembly_cases.py), checked by an
independent slide: manifold3d intersections along the planned direction, 0.1 mm steps."""

from __future__ import annotations

import numpy as np
import pytest

import assembly_cases
from bonegraph.geometry.connect.assembly_plan import PlanSettings, plan_assembly


def check_slides(plan, fragments) -> None:
    """Every step after the base slides out of the fragments placed before it (as drafted)."""
    for i, step in enumerate(plan.steps[1:], 1):
        earlier = [plan.fragments[s.fragment] for s in plan.steps[:i]]
        direction = np.asarray(step.direction_out)
        assert assembly_cases.slides_out_freely(plan.fragments[step.fragment], earlier, direction), step


def test_plane_cut_slides_along_the_cut_normal_with_nothing_drafted():
    fragments = assembly_cases.plane_cut()
    plan = plan_assembly(fragments, PlanSettings())
    base, upper = plan.steps
    assert (base.fragment, base.status, upper.fragment, upper.status) == ("lower", "base", "upper", "free")
    angle = np.degrees(np.arccos(np.clip(upper.direction_out @ np.array([0.0, 0.0, 1.0]), -1, 1)))
    assert angle < 0.5
    assert upper.onto == ("lower",) and upper.drafted_mm3 == 0.0 and plan.assembles
    assert upper.min_clearance_mm == pytest.approx(assembly_cases.GAP, abs=0.01)
    assert upper.travel_mm == pytest.approx(0.0, abs=1e-9)  # a plane normal to it already parts them
    assert plan.fragments["upper"] is fragments["upper"]
    check_slides(plan, fragments)


def test_a_trapped_slab_goes_in_before_the_plug_above_it():
    fragments = assembly_cases.cup()
    plan = plan_assembly(fragments, PlanSettings())
    assert [s.fragment for s in plan.steps] == ["cup", "slab", "plug"]
    assert [s.status for s in plan.steps] == ["base", "free", "free"]
    for step in plan.steps[1:]:
        assert step.direction_out @ np.array([0.0, 0.0, 1.0]) > np.cos(np.radians(0.3))
    assert plan.steps[2].onto == ("cup", "slab")
    check_slides(plan, fragments)


def test_a_hook_is_drafted_away_by_its_foot_and_then_slides_out():
    fragments = assembly_cases.hooked()
    plan = plan_assembly(fragments, PlanSettings(max_draft_mm=5.0))
    step = plan.steps[1]
    assert (step.fragment, step.status) == ("plate", "drafted") and plan.assembles
    assert step.drafted_mm3 == pytest.approx(assembly_cases.FOOT_MM3, rel=0.05)
    assert 3.9 < step.draft_depth_mm < 4.5  # the foot reaches 4 mm under the lip
    assert step.direction_out @ np.array([0.0, 0.0, 1.0]) > np.cos(np.radians(1.0))
    check_slides(plan, fragments)
    direction = np.asarray(step.direction_out)
    assert not assembly_cases.slides_out_freely(fragments["plate"], [fragments["block"]], direction)


def test_drafting_the_placed_side_keeps_the_hooked_plate_whole_and_cuts_the_lip_above_its_foot():
    fragments = assembly_cases.hooked()
    clearance = 0.15  # not the cavity's 0.2 mm: the cut's faces do not fall on the cavity's walls
    plan = plan_assembly(fragments, PlanSettings(max_draft_mm=5.0, draft_from="placed", clearance_mm=clearance))
    step = plan.steps[1]
    assert (step.fragment, step.status, step.drafted_parts) == ("plate", "drafted", ("block",))
    assert plan.fragments["plate"] is fragments["plate"]
    assert step.direction_out @ np.array([0.0, 0.0, 1.0]) > np.cos(np.radians(1.0))
    assert step.drafted_mm3 == pytest.approx(assembly_cases.lip_over_foot_mm3(clearance), rel=0.05)
    check_slides(plan, fragments)


def test_a_draft_deeper_than_allowed_is_refused_in_one_line():
    plan = plan_assembly(assembly_cases.hooked(), PlanSettings(max_draft_mm=2.0, draft_from="moving"))
    (problem,) = plan.problems
    assert not plan.assembles and "\n" not in problem
    assert "'plate'" in problem and "'block'" in problem and "max_draft_mm 2.0" in problem


def test_a_dovetail_without_drafting_is_reported_blocked_naming_both_parts():
    fragments = assembly_cases.dovetail()
    plan = plan_assembly(fragments, PlanSettings(draft=False))
    step = plan.steps[1]
    assert step.status == "blocked" and not plan.assembles
    (problem,) = plan.problems
    assert "\n" not in problem and "'plate'" in problem and "'block'" in problem and "draft true" in problem
    assert plan.fragments["plate"] is fragments["plate"]
