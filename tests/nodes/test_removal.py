"""overlap.remove.* nodes: one interface, multi-fragment order, the report, real fracture shells."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bonegraph.artifacts import Fragments, Mesh, Table
from bonegraph.errors import ParamError
from bonegraph.registry import get_node
from overlap_cases import sphere_pair

VARIANTS = ("overlap.remove.laplacian", "overlap.remove.project", "overlap.remove.boolean")


def three_spheres() -> Fragments:
    """a–b and b–c overlap by 0.5 mm along x; a and c are far apart."""
    va, fa, vb, fb = sphere_pair()
    return Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb), "c": Mesh(vb + [15.5, 0.0, 0.0], fb)})


def run(variant: str, fragments: Fragments, **params):
    spec = get_node(variant)
    return spec.function(fragments=fragments, overlap=None, params=spec.params(**params))


def test_variants_share_one_interface_with_identical_ports():
    specs = [get_node(v) for v in VARIANTS]
    assert {s.interface for s in specs} == {"overlap.remove"}
    ports = {(tuple(s.inputs), tuple(s.outputs)) for s in specs}
    assert ports == {(("fragments", "overlap"), ("fragments", "report"))}
    assert all(s.inputs["overlap"].optional for s in specs)
    assert {
        tuple(sorted(set(s.params.model_fields) & {"clearance_mm", "order", "split", "passes"}))
        for s in specs
    } == {("clearance_mm", "order", "passes", "split")}


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_pair_of_a_chain_passes_the_check(variant):
    out = run(variant, three_spheres())
    report = out["report"]
    assert isinstance(report, Table)
    assert [r["pair"] for r in report.rows] == ["a|b", "b|c"]  # a and c never meet
    for row in report.rows:
        assert row["passed"], row
        assert row["overlap_volume_mm3"] < 1e-3
        assert row["inside_vertices_a"] == row["inside_vertices_b"] == 0
        assert row["min_surface_gap_mm"] >= 0.19
        assert row["watertight_before_a"] and row["watertight_after_a"] and row["watertight_after_b"]
        assert row["deviation_rms_mm_a"] <= 0.15 and row["deviation_rms_mm_b"] <= 0.15
        assert row["folded_faces_before_a"] == row["folded_faces_before_b"] == 0
        assert row["folded_faces_after_a"] == row["folded_faces_after_b"] == 0
        assert row["folded_area_mm2_after_a"] == row["folded_area_mm2_after_b"] == 0.0
        if variant.endswith("boolean"):  # the later fragment is cut (new faces: no displacement)
            assert row["displacement_rms_mm_b"] is None
        else:
            for side in "ab":  # the surface distance never exceeds how far the vertices moved
                assert 0 < row[f"deviation_rms_mm_{side}"] <= row[f"displacement_rms_mm_{side}"]
        assert row["former_overlap_gap_mean_mm"] <= 0.2 + 0.2 + (
            0.4 if variant.endswith("laplacian") else 0.0
        )
        assert row["seconds"] > 0
    fixed = out["fragments"]
    assert fixed.names == ("a", "b", "c")
    for name in fixed:
        assert "displacement_mm" in fixed[name].vertex_scalars
    assert fixed["b"].vertex_scalars["displacement_mm"].max() > 0.1  # b gave up overlap on both sides


def test_split_one_keeps_the_earlier_fragment_in_order():
    fragments = three_spheres()
    out = run("overlap.remove.project", fragments, order=("b",), split=1.0)
    assert np.array_equal(out["fragments"]["b"].vertices, fragments["b"].vertices)
    assert all(r["passed"] for r in out["report"].rows)
    assert [r["pair"] for r in out["report"].rows] == ["b|a", "b|c"]


def test_the_report_says_what_the_split_asks_of_each_fragment():
    """``deviation_rms_needed_mm``: the RMS of each vertex's share of its deficit to the clearance."""
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    va, fa, vb, fb = sphere_pair()
    pair = Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb)})
    deficit_b = np.clip(0.2 - SurfaceQuery(va, fa).signed_distance(vb), 0.0, None)
    deficit_a = np.clip(0.2 - SurfaceQuery(vb, fb).signed_distance(va), 0.0, None)
    for split, share_a in ((1.0, 0.0), (0.5, 0.5), (0.25, 0.75)):
        row = run("overlap.remove.project", pair, split=split)["report"].rows[0]
        expected_a = np.sqrt(np.mean((share_a * deficit_a) ** 2))
        expected_b = np.sqrt(np.mean(((1.0 - share_a) * deficit_b) ** 2))
        assert row["deviation_rms_needed_mm_a"] == pytest.approx(expected_a, rel=1e-4, abs=1e-9)
        assert row["deviation_rms_needed_mm_b"] == pytest.approx(expected_b, rel=1e-4)
        assert row["deviation_rms_mm_b"] >= 0.9 * row["deviation_rms_needed_mm_b"]


def test_unknown_names_in_order_are_a_parameter_error():
    with pytest.raises(ParamError, match="order"):
        run("overlap.remove.project", three_spheres(), order=("tibia",))


def fracture_case(shared_data: Path, case: str) -> Fragments:
    from bonegraph.geometry.mesh.cleaning import submesh
    from bonegraph.geometry.mesh.topology import connected_components
    from bonegraph.io.meshes import read_stl

    vertices, faces = read_stl(shared_data / "fracture_insights_tibial_pcl" / "stl" / f"{case}.stl")
    count, labels = connected_components(faces, len(vertices))
    meshes = {}
    for k in range(count):
        v, f, _ = submesh(vertices, faces, labels == k)
        if len(f) >= 20:  # the 8-face zero-volume specks are not fragments
            meshes["host" if k == 0 else f"fragment{k}"] = Mesh(v, f)
    return Fragments.from_dict(meshes)


@pytest.mark.shared_data
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("case", ["104375", "462844"])
def test_real_host_and_fragment_end_without_overlap(shared_data, variant, case):
    """Fragments sunk into the host by up to ~3 mm (README: 88 and 58 mm³ of overlap). The
    guarantee holds; the deviation of the small fragment is large because a large share of it
    was inside the host, so only the host's deviation is held to the 0.15 mm bound."""
    out = run(variant, fracture_case(shared_data, case))
    (row,) = out["report"].rows
    assert row["passed"], row
    assert row["watertight_after_a"] and row["watertight_after_b"]
    assert row["deviation_rms_mm_a"] <= 0.15


@pytest.mark.shared_data
@pytest.mark.parametrize("split", [0.0, 1.0])
@pytest.mark.parametrize("case", ["104375", "462844"])
def test_real_overlap_given_wholly_to_one_side_by_the_projection(shared_data, case, split):
    """One fragment keeps its shape: the other must wrap its coarse edges (split 0 left the
    host 0.04-0.11 mm short, split 1 an edge pair at 0.178 mm, before the exact face gaps)."""
    out = run("overlap.remove.project", fracture_case(shared_data, case), split=split)
    (row,) = out["report"].rows
    assert row["passed"], row
    kept = "a" if split == 1.0 else "b"
    assert row[f"deviation_max_mm_{kept}"] == 0.0


@pytest.mark.shared_data
@pytest.mark.parametrize(("faces", "split"), [(60000, 0.0), (60000, 1.0), (250000, 1.0)])
def test_the_rough_femur_overlap_given_wholly_to_one_side_by_the_projection(shared_data, faces, split):
    """The LHDL femur cut by a rough surface (up to ~1.1 mm deep; 250k: the benchmark pair): the
    moving side must wrap the held one's deepest spots, where each round's relaxation pulled
    back part of the pushes before it. Split 1 ended 0.07 mm (60k) and 0.17 mm (250k) apart
    before the crossing pushes and the rounds of pushes alone; at 250k it still does without
    the latter."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_detect import fractured_femur_pair

    va, fa, vb, fb = fractured_femur_pair(faces)
    out = run("overlap.remove.project", Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb)}), split=split)
    (row,) = out["report"].rows
    assert row["passed"], row
    kept = "a" if split == 1.0 else "b"
    assert row[f"deviation_max_mm_{kept}"] == 0.0


@pytest.mark.parametrize("split", [0.0, 1.0])
def test_the_helical_overlap_given_wholly_to_one_side_by_the_projection(split):
    """The twisted case with one fragment held: faces of the moving one are pierced by faces of
    the held one with every corner outside it (a gap of 0 no sample sees), which the crossing
    pushes move back behind their planes, at most by the pair's deepest overlap (its 26 mm
    sliver faces reach far behind: uncapped, they turned split 1 inside out). Both failed."""
    from overlap_cases import helical_pair

    va, fa, vb, fb = helical_pair()
    out = run("overlap.remove.project", Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb)}), split=split)
    (row,) = out["report"].rows
    assert row["passed"], row
    kept = "a" if split == 1.0 else "b"
    assert row[f"deviation_max_mm_{kept}"] == 0.0


def test_detect_feeds_remove_and_its_fracture_zone_is_used():
    fragments = three_spheres()
    detect = get_node("overlap.detect")
    overlap = detect.function(fragments=fragments, params=detect.params())["overlap"]
    spec = get_node("overlap.remove.project")
    assert spec.inputs["overlap"].accepts((type(overlap),))
    with_map = spec.function(fragments=fragments, overlap=overlap, params=spec.params())
    without = spec.function(fragments=fragments, overlap=None, params=spec.params())
    assert all(r["passed"] for r in with_map["report"].rows)
    assert np.array_equal(with_map["fragments"]["b"].vertices, without["fragments"]["b"].vertices)
    zone_rms = [r["deviation_outside_zone_rms_mm_b"] for r in with_map["report"].rows]
    assert all(np.isfinite(zone_rms))


@pytest.mark.shared_data
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("case", ["136682", "469456"])
def test_real_multi_fragment_cases_end_clean_against_every_neighbour(shared_data, variant, case):
    """A host with two or three fragments, fragments touching each other too; every Boolean
    cut passes the proof itself (no projection fall-back). A row may only warn about a fragment
    left with newly thin walls (named, with its thin area); a host that took a fragment's whole
    share to keep the fragment's walls (``split_used`` 0) moves more (136682, projection: 0.175 mm
    RMS, where halving the overlap thinned 24 mm² of fragment1)."""
    out = run(variant, fracture_case(shared_data, case))
    rows = out["report"].rows
    assert len(rows) >= 3
    absorbed = any(r["split_used"] != 0.5 for r in rows if r["pair"].startswith("host|"))
    for row in rows:
        assert row["passed"], row
        for name, side in zip(row["pair"].split("|"), "ab", strict=True):
            thinned = row[f"new_thin_area_mm2_{side}"] > 0
            assert (f"{name}: the removal left" in row["warning"]) == thinned, row
        assert row["warning"] == "" or "removal left" in row["warning"], row
        assert row["watertight_after_a"] and row["watertight_after_b"]
        if row["pair"].startswith("host|"):
            assert row["deviation_rms_mm_a"] <= (0.2 if absorbed else 0.15)
    if variant.endswith("boolean"):
        assert {row["fallback"] for row in rows} == {""}


def test_a_pair_left_unclean_is_reported_loudly_never_as_passed():
    va, fa, vb, fb = sphere_pair()
    fragments = Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb)})
    out = run("overlap.remove.laplacian", fragments, iterations=1, batch=1, passes=1, fallback=False)
    (row,) = out["report"].rows
    assert not row["passed"] and not row["converged"] and row["fallback"] == ""
    assert row["warning"].startswith("NOT CLEAN after 1 passes") and "do not print" in row["warning"]
    assert "try overlap.remove.project or overlap.remove.boolean" in row["warning"]  # not itself


def test_a_pair_the_flattening_leaves_unclean_is_done_by_the_projection():
    va, fa, vb, fb = sphere_pair()
    fragments = Fragments.from_dict({"a": Mesh(va, fa), "b": Mesh(vb, fb)})
    (row,) = run("overlap.remove.laplacian", fragments, iterations=1, batch=1, passes=1)["report"].rows
    assert row["passed"] and row["fallback"] == "project" and row["warning"] == ""


def cube(size_mm: float, centre: np.ndarray) -> Mesh:
    """A closed axis-aligned cube (12 faces, outward winding) of edge ``size_mm`` at ``centre``."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float) - 0.5
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int32)
    return Mesh(corners * size_mm + centre, faces)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_speck_inside_another_fragment_is_dropped_with_a_warning_and_the_rest_go_on(variant):
    """An 8 mm³ cube sunk wholly in ``a`` (the Boolean used to stop: "left nothing of this
    fragment"); a 8 mm³ cube standing free is no speck to drop."""
    from bonegraph.geometry.mesh.topology import signed_volume

    spheres = three_spheres()
    centre = spheres["a"].vertices.mean(axis=0)
    assert signed_volume(cube(2.0, centre).vertices, cube(2.0, centre).faces) == pytest.approx(8.0)
    fragments = Fragments.from_dict({**dict(spheres.items()), "speck": cube(2.0, centre),
                                     "free": cube(2.0, centre + [0.0, 40.0, 0.0])})
    out = run(variant, fragments)
    assert out["fragments"].names == ("a", "b", "c", "free")
    dropped = [row for row in out["report"].rows if "dropped" in row]
    assert [row["dropped"] for row in dropped] == ["speck"]
    assert dropped[0]["volume_mm3"] == pytest.approx(8.0) and dropped[0]["inside_share"] == 1.0
    assert "speck" in dropped[0]["warning"] and "speck_mm3 20" in dropped[0]["warning"]
    assert all(row["passed"] for row in out["report"].rows if "pair" in row)


def test_a_speck_is_kept_when_speck_mm3_is_zero_and_the_boolean_then_names_it():
    spheres = three_spheres()
    fragments = Fragments.from_dict({**dict(spheres.items()), "speck": cube(2.0, spheres["a"].vertices.mean(axis=0))})
    with pytest.raises(Exception, match="speck: the Boolean removal left nothing"):
        run("overlap.remove.boolean", fragments, speck_mm3=0.0)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_fragment_left_with_less_than_its_volume_share_stops_the_run_naming_it(variant):
    from bonegraph.errors import BonegraphError

    message = r"remove\.\w+: a kept [0-9.]+ of its [0-9.]+ mm3 \(min_volume_share 1.0\)"
    with pytest.raises(BonegraphError, match=message):
        run(variant, three_spheres(), min_volume_share=1.0)


def test_a_removal_past_its_time_limit_stops_naming_the_pair():
    from bonegraph.errors import BonegraphError

    message = r"pair a\|b, pass 1 of 3: the (removal|clearance projection) passed the 1e-06 s time limit"
    with pytest.raises(BonegraphError, match=message):
        run("overlap.remove.project", three_spheres(), time_limit_s=1e-6)
