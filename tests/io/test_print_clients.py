"""io.export_print's files in real print software: PrusaSlicer (Debian package prusa-slicer) and
lib3mf (PyPI), on the demo's print and on one real case of each data set that makes one (a
Fracture-Insights tibial avulsion, a FracSegNet label map, an LHDL bone cut in two as
bench/real_matrix.py cuts it; the two DICOM series make none: ct_to_print_auto stops at its match,
20 and 65 separate intact bones being over max_fragments, and ct_to_print needs landmark files).
Each case runs once through the CLI, for all the tests of the module.

Every exported STL reads in ``prusa-slicer --info`` as one manifold part with nothing repaired;
lib3mf reads plate.3mf (plate_2.3mf, ...) and assembly.3mf strictly with no warning, every object
manifold and oriented; ``prusa-slicer --export-gcode`` slices every plate, its estimates agree with
the export's ``print_job``, and the report shows them."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.io.slicer import INSTALL_HINT, gcode_estimates
from bonegraph.io.threemf import threemf_bytes
from bonegraph.report.html import duration_text
from pipelines.test_shipped_graphs import FRACSEGNET, GRAPHS, PROJECT, TIBIA, run_graph
from print_clients import NO_SLICER, PRUSA_SLICER, lib3mf_read, slice_to_gcode, stl_info, stl_repairs

needs_slicer = pytest.mark.skipif(PRUSA_SLICER is None, reason=NO_SLICER)
ESTIMATE_RTOL = 0.05  # the export slices without arranging, a user's run arranges the plate again
REAL = [pytest.mark.slow, pytest.mark.shared_data]


def lhdl_patella_halves(data: Path, folder: Path) -> dict[str, Path]:
    """The LHDL patella cut by a rough oblique surface and mis-reduced, as bench/real_matrix.py's
    lhdl_patella_r case (bench_detect.fractured_bone_pair, pushed 0.6 mm in), as two binary STL."""
    sys.path.insert(0, str(PROJECT / "bench"))
    from bench_detect import fractured_bone_pair

    va, fa, vb, fb = fractured_bone_pair(data / "staple_lhdl_ct_bones" / "patella_r.stl", None, push_mm=0.6)
    folder.mkdir()
    (folder / "proximal.stl").write_bytes(write_binary_stl(va, fa))
    (folder / "distal.stl").write_bytes(write_binary_stl(vb, fb))
    return {"fragments": folder}


CASES = {  # name: (graph, inputs from (shared data, a work folder), --set)
    "demo": ("demo.json", lambda data, work: {}, ()),
    "fi_462844": ("stl_fix.json", lambda data, work: {"fragments": data / TIBIA}, ("load.split_shells=true",)),
    "fsn_004_SA": ("labels_to_print.json", lambda data, work: {
        "ct": data / FRACSEGNET / "004_SA.nii.gz", "labels": data / FRACSEGNET / "004_SA_mask.nii.gz"},
        ("surface.step_size=2",)),  # marching cubes every second voxel keeps the run short
    "lhdl_patella_r": ("stl_fix.json", lambda data, work: lhdl_patella_halves(data, work / "inputs"), ()),
}


@pytest.fixture(scope="module", params=[
    pytest.param(name, id=name, marks=[pytest.mark.slow] if name == "demo" else REAL) for name in CASES
])
def printed(request, tmp_path_factory) -> Path:
    """The out dir of one case's print graph, run once for every test of this module."""
    graph, inputs, sets = CASES[request.param]
    data = None if request.param == "demo" else request.getfixturevalue("shared_data")
    work = tmp_path_factory.mktemp(request.param)
    manifest = run_graph(GRAPHS / graph, work / "out", work / "cache", inputs(data, work), sets)
    assert manifest["status"] == "ok"
    return work / "out"


def print_job(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())["print_job"]


def broken_part() -> tuple[np.ndarray, np.ndarray]:
    """A 10 mm cube missing one face, another face turned inside out, and a sphere beside it."""
    cube, sphere = trimesh.creation.box(extents=(10, 10, 10)), trimesh.creation.icosphere(2, 3.0)
    faces = cube.faces[:-1].copy()
    faces[0] = faces[0][::-1]
    return np.vstack([cube.vertices, sphere.vertices + [30, 0, 0]]), np.vstack([faces, sphere.faces + 8])


@needs_slicer
def test_the_slicer_check_sees_an_open_folded_part_of_two_bodies(tmp_path):
    """Negative control of the STL check: what --info prints for a broken part fails it."""
    path = tmp_path / "broken.stl"
    path.write_bytes(write_binary_stl(*broken_part()))
    repairs = stl_repairs(stl_info([path])["broken.stl"])
    assert {"manifold = no", "number_of_parts = 2"} <= set(repairs) and any("open_edges" in r for r in repairs)


def test_the_lib3mf_check_sees_an_open_object(tmp_path):
    """Negative control of the 3MF check: lib3mf calls the broken part not manifold and oriented."""
    pytest.importorskip("lib3mf", reason="lib3mf not installed (pip install -e '.[test]')")
    path = tmp_path / "broken.3mf"
    path.write_bytes(threemf_bytes([("broken", *broken_part())]))
    assert lib3mf_read(path) == (0, [("broken", False)])


@needs_slicer
def test_every_stl_reads_as_one_manifold_part_with_nothing_to_repair(printed):
    stls = sorted((printed / "fragments").glob("*.stl"))
    info = stl_info(stls)
    assert sorted(info) == [p.name for p in stls]
    assert {name: stl_repairs(block) for name, block in info.items() if stl_repairs(block)} == {}
    assert all(int(block["number_of_facets"]) > 0 for block in info.values())


def test_lib3mf_reads_every_3mf_strictly_without_warning_every_object_manifold(printed):
    pytest.importorskip("lib3mf", reason="lib3mf not installed (pip install -e '.[test]')")
    parts = sorted(p.stem for p in (printed / "fragments").glob("*.stl"))
    on_plates = []
    for package in sorted(printed.glob("plate*.3mf")) + [printed / "assembly.3mf"]:
        warnings, objects = lib3mf_read(package)
        assert warnings == 0, package.name
        assert [name for name, manifold in objects if not manifold] == [], package.name
        if package.name != "assembly.3mf":
            on_plates += [name for name, _ in objects]
        else:
            assert sorted(name for name, _ in objects) == parts
    assert sorted(on_plates) == parts  # every part on one plate


@pytest.fixture(scope="module")
def sliced(printed, tmp_path_factory) -> dict[str, tuple]:
    """Every plate of ``printed`` sliced by ``prusa-slicer --export-gcode``: file -> (process, G-code)."""
    if PRUSA_SLICER is None:
        pytest.skip(NO_SLICER)
    folder = tmp_path_factory.mktemp("gcode")
    return {p.name: slice_to_gcode(p, folder / f"{p.stem}.gcode") for p in sorted(printed.glob("plate*.3mf"))}


def test_prusa_slicer_slices_every_plate_as_the_export_estimated(printed, sliced):
    job = print_job(printed)
    assert [plate["file"] for plate in job["plates"]] == list(sliced)
    for plate in job["plates"]:
        done, gcode = sliced[plate["file"]]
        assert done.returncode == 0 and len(gcode) > 1000, (done.stdout + done.stderr)[-400:]
        estimates = gcode_estimates(gcode)
        assert estimates["estimated_time_s"] > 0 and estimates["filament_cm3"] > 0
        for key in ("estimated_time_s", "filament_mm", "filament_cm3"):
            assert plate[key] == pytest.approx(estimates[key], rel=ESTIMATE_RTOL), (plate["file"], key)
    assert job["slicer"].startswith("prusa-slicer ")


def test_the_report_shows_each_plate_with_its_print_time_and_filament_or_how_to_get_them(printed):
    text = (printed / "report.html").read_text()
    section = re.search(r'<section id="print-job">.*?</section>', text, re.DOTALL).group(0)
    rows = [re.findall(r"<td[^>]*>([^<]*)</td>", row) for row in re.findall(r"<tr><td.*?</tr>", section)]
    plates = print_job(printed)["plates"]
    if PRUSA_SLICER is None:
        assert INSTALL_HINT in section and {row[2] for row in rows} == {"–"}
    else:
        assert [row[2:5] for row in rows] == [
            [duration_text(plate["estimated_time_s"]), f"{plate['filament_mm']:.3f}", f"{plate['filament_cm3']:.3f}"]
            for plate in plates
        ]
    assert [row[:2] for row in rows] == [[plate["file"], ", ".join(plate["parts"])] for plate in plates]
    assert "does not slice" not in text
