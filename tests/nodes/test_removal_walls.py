"""overlap.remove.* keep walls printable: a small fragment sunk deeper than half its thickness."""

from __future__ import annotations

import numpy as np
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


def block_under_shifted_block(edge: float = 0.5) -> Fragments:
    """A 10 mm cube ("bottom") under a block ("top") sunk 0.5 mm into it but shifted 0.3 mm in +x:
    cutting the bottom by the top grown by 0.2 mm leaves it a lip 0.1 mm wide and 0.7 mm tall
    along its x = 0 edge, where the cube was 10 mm thick."""
    import manifold3d

    from overlap_cases import arrays

    bottom = arrays(manifold3d.Manifold.cube([10.0, 10.0, 10.0]).refine_to_length(edge))
    top = arrays(manifold3d.Manifold.cube([9.7, 10.0, 5.0]).translate([0.3, 0.0, 9.5]).refine_to_length(edge))
    return Fragments.from_dict({"top": Mesh(*top), "bottom": Mesh(*bottom)})


@pytest.mark.parametrize("trim_thin", [False, True])
def test_the_lip_a_boolean_cut_leaves_is_trimmed_or_named(trim_thin):
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    fragments = block_under_shifted_block()
    out = remove("overlap.remove.boolean", fragments, split=1.0, trim_thin=trim_thin)
    (row,) = out["report"].rows
    assert row["passed"] and row["new_thin_area_mm2_a"] == 0.0
    if not trim_thin:
        assert row["new_thin_area_mm2_b"] > 10.0 and row["new_thin_min_mm_b"] < 0.2
        assert "bottom: the removal left 1 region(s)" in row["warning"]
        assert row["thin_trimmed_mm3_b"] == 0.0
        return
    assert row["warning"] == "" and row["new_thin_area_mm2_b"] == 0.0 and row["min_wall_after_mm_b"] >= 0.8
    assert row["thin_trimmed_regions_b"] == 1
    assert 0.7 <= row["thin_trimmed_mm3_b"] <= 3.0  # the 0.1 × 0.7 × 10 mm lip and the corner it stood on
    bottom, before = out["fragments"]["bottom"], fragments["bottom"].vertices
    away = before[(before[:, 2] < 9.0) & ((before[:, 0] > 2.0) | (before[:, 2] < 7.0))]  # below the cut, off the lip
    assert np.abs(SurfaceQuery(bottom.vertices, bottom.faces).signed_distance(away)).max() < 1e-6


@pytest.mark.shared_data
def test_a_fragment_sunk_a_third_into_its_host_is_projected_where_flattening_would_crush_it(shared_data):
    """Avulsion 104375 with the fragment pushed a third of its volume into the host: the Laplacian
    flattening kept 236 of the fragment's 754 mm³ (it cannot carve the host a pocket); the pair
    falls back to the clearance projection, which ends clean with the fragment's walls kept."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_remove import sunk_fragment_pair

    from bonegraph.geometry.mesh.topology import signed_volume

    va, fa, vb, fb = sunk_fragment_pair("104375")
    fragments = Fragments.from_dict({"host": Mesh(va, fa), "fragment": Mesh(vb, fb)})
    out = remove("overlap.remove.laplacian", fragments)
    (row,) = out["report"].rows
    assert row["passed"] and row["fallback"] == "project", row
    fragment = out["fragments"]["fragment"]
    assert signed_volume(fragment.vertices, fragment.faces) >= 0.5 * signed_volume(vb, fb)
    assert row["new_thin_area_mm2_b"] == 0.0
