"""overlap.remove.* keep walls printable: a small fragment sunk deeper than half its thickness."""

from __future__ import annotations

import pytest

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.errors import BonegraphError
from bonegraph.geometry.measure.wall_thickness import vertex_thickness
from bonegraph.registry import get_node
from wall_cases import plate_in_block

VARIANTS = ("overlap.remove.laplacian", "overlap.remove.project", "overlap.remove.boolean")


def sunk_plate(edge: float) -> Fragments:
    """A 2 mm plate sunk 1.5 mm into a block: with split 0.5 each side's nearest exit for the
    other's vertices lies through the plate's far face, so halving the overlap crushes the plate."""
    vb, fb, vp, fp = plate_in_block(2.0, 1.5, edge)
    return Fragments.from_dict({"block": Mesh(vb, fb), "plate": Mesh(vp, fp)})


def remove(variant: str, fragments: Fragments, **params) -> dict:
    spec = get_node(variant)
    return spec.function(fragments=fragments, overlap=None, params=spec.params(**params))


def test_the_block_absorbs_the_overlap_of_a_plate_sunk_into_it():
    out = remove("overlap.remove.boolean", sunk_plate(0.5), split=0.5)
    (row,) = out["report"].rows
    assert row["passed"] and row["warning"] == ""
    assert row["split_used"] == 0.0  # the plate, the later fragment, gave up nothing
    plate = out["fragments"]["plate"]
    assert vertex_thickness(plate.vertices, plate.faces).min() >= 0.8
    assert row["min_wall_before_mm_b"] == pytest.approx(2.0, abs=1e-3)
    assert row["min_wall_after_mm_b"] == pytest.approx(2.0, abs=1e-3)
    assert row["new_thin_area_mm2_a"] == row["new_thin_area_mm2_b"] == 0.0
    assert row["min_wall_after_mm_a"] >= 0.8  # the block keeps 6 - 1.5 - 0.2 mm under the plate


def test_a_shallow_overlap_keeps_the_asked_split():
    vb, fb, vp, fp = plate_in_block(2.0, 0.3, 1.0)
    fragments = Fragments.from_dict({"block": Mesh(vb, fb), "plate": Mesh(vp, fp)})
    (row,) = remove("overlap.remove.project", fragments, split=0.5)["report"].rows
    assert row["passed"] and row["split_used"] == 0.5 and row["warning"] == ""
    assert row["min_wall_after_mm_b"] >= 0.8 and row["new_thin_regions_b"] == 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_reports_the_walls_and_names_a_fragment_it_left_thin(variant):
    """Whatever a variant manages on the deep case, it says so: a fragment left with newly thin
    walls is named in the row's warning, with the thinnest wall in the columns, or the node stops
    with one line naming the fragment it crushed (``min_volume_share``)."""
    try:
        out = remove(variant, sunk_plate(1.0), split=0.5)
    except BonegraphError as exc:
        # the plate, or the block when the redo gave it the whole overlap (the projection pushes the
        # block's inside vertices along the plate's nearer, far face: it wraps the plate)
        assert str(exc).startswith((f"{variant}: plate kept ", f"{variant}: block kept ")) and "\n" not in str(exc)
        return
    (row,) = out["report"].rows
    for side, name in (("a", "block"), ("b", "plate")):
        mesh = out["fragments"][name]
        assert row[f"min_wall_after_mm_{side}"] >= vertex_thickness(mesh.vertices, mesh.faces).min()  # no specks
        thinned = row[f"new_thin_area_mm2_{side}"] > 0
        assert (f"{name}: the removal left" in row["warning"]) == thinned
        if thinned:
            assert row[f"min_wall_after_mm_{side}"] <= row[f"new_thin_min_mm_{side}"] < 0.8
    assert row["min_wall_before_mm_a"] == pytest.approx(6.0, abs=1e-3)
    assert row["min_wall_before_mm_b"] == pytest.approx(2.0, abs=1e-3)


@pytest.mark.shared_data
def test_a_real_fragment_sunk_into_its_host_keeps_its_walls(shared_data):
    """Avulsion 491142: fragment1 lies 2.7 mm deep in the host (26 % of its vertices inside,
    median wall 4.7 mm). Halving the overlap thinned 19.6 mm² of it to 0.01 mm; the redo gives
    the host the whole overlap and the fragment keeps its walls."""
    from test_removal import fracture_case

    out = remove("overlap.remove.project", fracture_case(shared_data, "491142"))
    row = next(r for r in out["report"].rows if r["pair"] == "host|fragment1")
    assert row["passed"] and row["split_used"] == 0.0
    assert row["new_thin_area_mm2_b"] == 0.0
    assert row["min_wall_after_mm_b"] == pytest.approx(row["min_wall_before_mm_b"], abs=0.01)
    assert row["new_thin_area_mm2_a"] == 0.0 and row["min_wall_after_mm_a"] >= 0.8  # the host absorbs it
