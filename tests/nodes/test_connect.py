"""connect.pins as a node: an interface with no safe pin site gets none (listed with the reason,
the parts go on), ``required`` stops, ``enabled`` false passes the fragments through; the pins
skipped reach metrics.json, report.html and the console; the real tibial avulsions never stop it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bonegraph_nodes import connect
from bonegraph_nodes.io_mesh import split_shells

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.stl import write_binary_stl
from bonegraph.errors import InputDataError
from bonegraph.io.meshes import read_stl
from bonegraph.params import validate_params
from bonegraph.report.html import build_report
from bonegraph.report.metrics import collect_metrics, metric_warnings, placed_pins
from overlap_cases import arrays

PROJECT = Path(__file__).resolve().parents[2]
TIBIAL_CASES = ("104375", "136682", "462844", "466654", "469456", "491142")


def pins(fragments: Fragments, **values) -> dict:
    return connect.pins(fragments=fragments, params=validate_params(connect.PinParams, values, "connect.pins"))


def block(lo, hi) -> Mesh:
    import manifold3d

    size = np.subtract(hi, lo)
    return Mesh(*arrays(manifold3d.Manifold.cube(size).translate(lo).refine_to_length(1.25)))


def thin_plate_pair() -> Fragments:
    """A 3 mm plate under a 10 mm block, 0.3 mm apart (wider than stl_fix's clearance: nothing
    to remove): a 2 x 8 mm pin's 4.1 mm half-hole breaks through the plate at every site of the
    20 x 20 mm contact face."""
    return Fragments.from_dict({"plate": block([0, 0, 7], [20, 20, 10]), "top": block([0, 0, 10.3], [20, 20, 20])})


def test_no_safe_site_skips_the_pin_and_keeps_the_parts():
    fragments = thin_plate_pair()
    out = pins(fragments, diameter_mm=2.0, length_mm=8.0, min_wall_mm=1.0)
    assert out["fragments"].names == fragments.names
    assert all(out["fragments"][name] is fragments[name] for name in fragments.names)  # nothing cut
    assert out["pins"].names == ()
    (row,) = out["table"].rows
    assert row["status"] == "skipped" and row["pin"] == "pin_plate-top_1"
    assert row["min_wall_mm"] == pytest.approx(-0.95, abs=0.01)  # 10.15 - 4.1 = 6.05 mm, 0.95 below z 7
    assert row["warning"].startswith("pin_plate-top_1 skipped between 'plate' and 'top': its hole breaks "
                                     "through the cortex by 0.95 mm")
    assert "exported without it" in row["warning"] and "required true" in row["warning"]

    metrics = collect_metrics(out["fragments"], pins=list(out["table"].rows))
    assert placed_pins(metrics) == []
    (entry,) = metrics["pins"]["skipped"]
    assert entry["pair"] == "plate|top" and entry["reason"] == row["reason"]
    assert [entry[k] for k in ("x_mm", "y_mm", "z_mm")] == [row["x_mm"], row["y_mm"], row["z_mm"]]
    warnings = metric_warnings(metrics)
    assert warnings == [f"pair plate|top: pin_plate-top_1 skipped: {row['reason']}"]
    page = build_report(metrics, [], warnings)
    assert "0 pins, 1 skipped." in page and "<h3>Skipped</h3>" in page and "plate|top" in page


def test_required_stops_with_one_line():
    with pytest.raises(InputDataError) as failure:
        pins(thin_plate_pair(), diameter_mm=2.0, length_mm=8.0, min_wall_mm=1.0, required=True)
    message = str(failure.value)
    assert "\n" not in message
    assert message.startswith("pin_plate-top_1 at (")
    assert "'plate' and 'top': its hole breaks through the cortex by 0.95 mm" in message
    assert message.endswith("lower length_mm / diameter_mm or min_wall_mm, or set required false to go on "
                            "without this pin")


def test_a_pin_that_fits_is_placed_beside_the_skipped_one():
    """Two interfaces: plate|top cannot hold the pin, top|cap (10 mm each side) can."""
    fragments = Fragments.from_dict({**dict(thin_plate_pair().items()), "cap": block([0, 0, 20.3], [20, 20, 30])})
    out = pins(fragments, diameter_mm=2.0, length_mm=8.0, min_wall_mm=1.0, count=1)
    status = {row["pin"]: row["status"] for row in out["table"].rows}
    assert status == {"pin_plate-top_1": "skipped", "pin_top-cap_1": "placed"}
    assert out["pins"].names == ("pin_top-cap_1",)
    assert out["fragments"]["plate"] is fragments["plate"]
    assert out["fragments"]["cap"].n_faces > fragments["cap"].n_faces  # holed


def test_enabled_false_passes_the_fragments_through():
    fragments = Fragments.from_dict({"block": block([0, 0, 0], [20, 20, 10]), "cap": block([0, 0, 10.1], [20, 20, 20])})
    out = pins(fragments, enabled=False)
    assert out["fragments"] is fragments  # the very artefact: same content hash, downstream stays cached
    assert out["pins"].names == () and out["table"].rows == ()
    assert pins(fragments, count=1)["pins"].names == ("pin_block-cap_1",)  # the same input pinned when enabled


@pytest.mark.slow
def test_stl_fix_exports_without_the_pin_and_says_so(tmp_path):
    """The whole stl_fix graph on the plate pair: the run finishes with parts, and the skipped
    pin is on the console, in metrics.json (pins.skipped) and in report.html."""
    folder = tmp_path / "fragments"
    folder.mkdir()
    for name, mesh in thin_plate_pair().items():
        (folder / f"{name}.stl").write_bytes(write_binary_stl(mesh.vertices, mesh.faces))
    out = tmp_path / "out"
    warning = ("bonegraph: warning: node 'pins' (connect.pins): pin_plate-top_1 skipped between 'plate' and "
               "'top': its hole breaks through the cortex by 0.95 mm")
    for _ in ("computed", "cached"):  # the warning is the result's: a rerun from the cache says it again
        done = subprocess.run(
            [sys.executable, "-m", "bonegraph.cli", "run", str(PROJECT / "graphs" / "stl_fix.json"), "--quiet",
             "--input", f"fragments={folder}", "--out", str(out), "--cache-dir", str(tmp_path / "cache")],
            capture_output=True, text=True, timeout=600, cwd=PROJECT,
        )
        assert done.returncode == 0, done.stderr
        assert [line for line in done.stderr.splitlines() if line.startswith(warning)], done.stderr
    assert "0 computed" in done.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    (entry,) = metrics["pins"]["skipped"]
    assert entry["pair"] == "plate|top" and entry["min_wall_mm"] < 0 and entry["x_mm"] is not None
    assert sorted(p.name for p in (out / "fragments").glob("*.stl")) == ["plate.stl", "top.stl"]
    page = (out / "report.html").read_text()
    assert "1 skipped" in page and "pair plate|top: pin_plate-top_1 skipped: its hole breaks" in page


@pytest.mark.shared_data
@pytest.mark.parametrize("case", TIBIAL_CASES)
def test_real_tibial_avulsions_never_stop_the_pins(shared_data, case):
    """Each Fracture-Insights case as host + fragment shells through connect.pins at stl_fix's
    settings: every interface is pinned or skipped with its reason, and every part comes out
    (with required true 5 of the 6 stop, e.g. 469456: "its hole leaves 0.32 mm of wall")."""
    vertices, faces = read_stl(shared_data / "fracture_insights_tibial_pcl" / "stl" / f"{case}.stl")
    shells = split_shells(Mesh(vertices, faces))
    fragments = Fragments.from_dict({f"{case}_{i}": mesh for i, mesh in enumerate(shells)})
    shipped = json.loads((PROJECT / "graphs" / "stl_fix.json").read_text())["nodes"]["pins"]["params"]
    out = pins(fragments, **shipped)
    assert out["fragments"].names == fragments.names
    rows = out["table"].rows
    assert rows  # every case has at least one fragment touching its host
    for row in rows:
        assert row["status"] in ("placed", "skipped")
        if row["status"] == "skipped":
            assert row["reason"] and row["warning"]
        else:
            assert row["min_wall_mm"] >= shipped["min_wall_mm"]
    placed = [row for row in rows if row["status"] == "placed"]
    assert set(out["pins"].names) == {row["pin"] for row in placed}
    holed = {row[side] for row in placed for side in ("fragment_a", "fragment_b")}
    for name in set(fragments.names) - holed:
        assert out["fragments"][name] is fragments[name]  # a part without a pin is left as it came
