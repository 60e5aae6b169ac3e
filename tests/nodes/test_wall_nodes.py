"""io.export_print's wall check (pre-existing vs new thin walls) and mesh.thicken, on known solids."""

from __future__ import annotations

import json

import pytest

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.errors import InputDataError
from bonegraph.registry import get_node
from report_cases import export_alone
from wall_cases import cube_with_fin, cube_with_slanted_hole


def test_a_wall_already_thin_in_the_input_is_reported_and_does_not_block():
    part = Fragments.from_dict({"plate": Mesh(*cube_with_fin(0.5))})
    files = export_alone(part, part)
    metrics = json.loads(files["metrics.json"])
    (region,) = metrics["print"]["plate"]["thin_regions"]
    assert region["new"] is False and region["min_mm"] == pytest.approx(0.5, abs=1e-3)
    assert region["centroid_mm"] == pytest.approx([14.0, 5.0, 5.0], abs=0.3)
    assert 110 < region["area_mm2"] < 140
    assert metrics["print_problems"] == []
    (note,) = metrics["print_notes"]
    assert note.startswith("plate: the input already had thin walls") and "0.50 mm" in note


def test_a_wall_made_thin_by_processing_blocks_unless_warned():
    reference = Fragments.from_dict({"plate": Mesh(*cube_with_fin(3.0))})
    output = Fragments.from_dict({"plate": Mesh(*cube_with_fin(0.5))})
    with pytest.raises(InputDataError, match=r"plate: processing made walls thin: 1 region.*0\.50 mm"):
        export_alone(output, reference)
    metrics = json.loads(export_alone(output, reference, on_problem="warn")["metrics.json"])
    (region,) = metrics["print"]["plate"]["thin_regions"]
    assert region["new"] is True
    assert metrics["print"]["plate"]["thin_area_new_mm2"] == pytest.approx(region["area_mm2"], abs=1e-3)


def test_mesh_thicken_makes_the_plate_printable_and_reports_the_cost():
    spec = get_node("mesh.thicken")
    part = Fragments.from_dict({"plate": Mesh(*cube_with_fin(0.5))})
    out = spec.function(fragments=part, params=spec.params())
    (row,) = out["report"].rows
    assert row["thin_regions_before"] == 1 and row["thin_regions_after"] == 0
    assert row["min_wall_before_mm"] == pytest.approx(0.5, abs=1e-3)
    assert row["min_wall_after_mm"] >= 0.8
    assert 0.1 < row["deviation_max_mm"] <= 0.2 and 0 < row["deviation_rms_mm"] < row["deviation_max_mm"]
    assert row["watertight_after"] and row["new_self_intersecting_faces"] == 0 and row["warning"] == ""
    files = export_alone(out["fragments"], part)  # thickened: no thin wall left at all
    assert json.loads(files["metrics.json"])["print"]["plate"]["thin_regions"] == []


def test_the_thin_lip_of_a_pin_hole_is_noted_not_blocking():
    cube, drilled, pin = cube_with_slanted_hole()
    reference = Fragments.from_dict({"part": Mesh(*cube)})
    output = Fragments.from_dict({"part": Mesh(*drilled)})
    with pytest.raises(InputDataError, match="part: processing made walls thin"):  # no pin: a new thin wall
        export_alone(output, reference)
    spec = get_node("io.export_print")
    files = spec.function(
        fragments=output,
        pins=Fragments.from_dict({"pin_part": Mesh(*pin)}),
        gap=None,
        gap_before=None,
        deviation=None,
        pin_table=None,
        reference=reference,
        params=spec.params(),
    )["files"].files
    metrics = json.loads(files["metrics.json"])
    rims = [r for r in metrics["print"]["part"]["thin_regions"] if r["pin_hole_rim"]]
    assert rims and all(r["new"] for r in rims) and metrics["print_problems"] == []
    assert any(note.startswith("part: pin hole rims are thin") for note in metrics["print_notes"])


def test_the_specks_a_removal_dropped_are_listed_in_metrics_json():
    """``overlap.remove.*`` drops a speck with a warning row; io.export_print lists it under
    ``dropped`` (the parts exported are the others)."""
    from bonegraph.artifacts import Table
    from overlap_cases import sphere_pair

    va, fa, _, _ = sphere_pair()
    block = Mesh(va, fa)
    warning = "speck: a 8.0 mm3 speck (100% of it inside another fragment) dropped: below speck_mm3 20.0"
    removal = Table(({"pair": "a|b", "passed": True},
                     {"dropped": "speck", "volume_mm3": 8.0, "inside_share": 1.0, "warning": warning}))
    files = export_alone(Fragments.from_dict({"block": block}), removal=removal)
    metrics = json.loads(files["metrics.json"])
    assert metrics["dropped"] == [{"fragment": "speck", "volume_mm3": 8.0, "inside_share": 1.0, "warning": warning}]
    assert set(metrics["fragments"]) == {"block"}


@pytest.mark.parametrize("on_problem", ["error", "warn"])
def test_a_pair_the_removal_left_unclean_blocks_the_export_unless_warned(on_problem):
    """An ``overlap.remove.*`` row with ``passed`` false (parts that would not assemble) is a print
    problem naming the pair and what is left."""
    from bonegraph.artifacts import Table
    from overlap_cases import sphere_pair

    va, fa, _, _ = sphere_pair()
    warning = ("NOT CLEAN after 3 passes: 0/0 vertices inside, 0 mm3 overlap, gap 0.123 mm (clearance 0.2 mm); "
               "do not print as is: raise passes, try overlap.remove.boolean, or fix the reduction")
    removal = Table(({"pair": "a|b", "passed": False, "warning": warning}, {"pair": "a|c", "passed": True}))
    spec = get_node("io.export_print")

    def run():
        return spec.function(fragments=Fragments.from_dict({"a": Mesh(va, fa)}), pins=None, gap=None,
                             gap_before=None, deviation=None, pin_table=None, reference=None, removal=removal,
                             params=spec.params(on_problem=on_problem))

    expected = "a|b: the removal left this pair NOT CLEAN after 3 passes: 0/0 vertices inside, 0 mm3 overlap, gap 0.123"
    if on_problem == "error":
        with pytest.raises(InputDataError, match=expected.replace("|", r"\|").replace("(", r"\(")) as caught:
            run()
        assert "a|c" not in str(caught.value) and "\n" not in str(caught.value)
        return
    metrics = json.loads(run()["files"].files["metrics.json"])
    assert len(metrics["print_problems"]) == 1 and metrics["print_problems"][0].startswith(expected)


def test_a_pair_short_of_its_clearance_by_less_than_the_print_tolerance_exports():
    """466654 (Boolean, split 0): the proof failed a pair on one vertex for a surface gap of
    0.197 mm against 0.2 mm; 0.003 mm assembles. The same pair 0.123 mm apart stops the export."""
    from bonegraph.artifacts import Table
    from overlap_cases import sphere_pair

    va, fa, _, _ = sphere_pair()
    spec = get_node("io.export_print")

    def export_with(gap_mm: float):
        warning = f"NOT CLEAN after 3 passes: 1/0 vertices inside, 0 mm3 overlap, gap {gap_mm} mm (clearance 0.2 mm)"
        row = {"pair": "a|b", "passed": False, "warning": warning, "overlap_volume_mm3": 0.0,
               "min_surface_gap_mm": gap_mm, "clearance_mm": 0.2}
        return spec.function(fragments=Fragments.from_dict({"a": Mesh(va, fa)}), pins=None, gap=None,
                             gap_before=None, deviation=None, pin_table=None, reference=None,
                             removal=Table((row,)), params=spec.params())

    assert json.loads(export_with(0.197)["files"].files["metrics.json"])["print_problems"] == []
    with pytest.raises(InputDataError, match=r"a\|b: the removal left this pair NOT CLEAN"):
        export_with(0.123)
