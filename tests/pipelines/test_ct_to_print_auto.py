"""graphs/ct_to_print_auto.json through the scheduler: a phantom CT of a bone broken in two, the
upper piece displaced, becomes reduced printable parts with no landmark input, and the report
holds the match table."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

import bonegraph.scheduler
from bonegraph.imaging.phantom import render_phantom
from bonegraph.io.dicom_writer import write_ct_series
from bonegraph.io.meshes import read_stl

PROJECT = Path(__file__).resolve().parents[2]
TRE_MM = 1.0       # RMS over the reduced fragment's vertices
ROTATION_DEG = 1.0


def graph_names(phantom) -> dict[str, str]:
    """Phantom fragment name -> the name the graph's split step gives it (examples/make_phantom_case.py)."""
    spec = importlib.util.spec_from_file_location("make_phantom_case", PROJECT / "examples" / "make_phantom_case.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.graph_names(phantom)


def residual(matrix: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """(RMS distance mm, rotation deg) that ``matrix`` moves ``points`` (n, 3) mm by."""
    moved = points @ matrix[:3, :3].T + matrix[:3, 3]
    angle = np.degrees(np.arccos(np.clip((np.trace(matrix[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return float(np.sqrt(np.mean(np.sum((moved - points) ** 2, axis=1)))), float(angle)


@pytest.mark.slow
def test_a_displaced_piece_is_put_back_and_the_report_lists_the_match(tmp_path):
    phantom = render_phantom(seed=2, n_fragments=2, spacing_mm=(0.5,) * 3, length_mm=40.0)
    ct = tmp_path / "ct"
    ct.mkdir()
    for name, content in write_ct_series(phantom.voxels, phantom.spacing_mm, phantom.origin_mm,
                                         phantom.direction, seed=2).items():
        (ct / name).write_bytes(content)
    names = graph_names(phantom)
    (moving,) = [graph for truth, graph in names.items() if truth != "fragment_1"]
    out = tmp_path / "out"
    result = bonegraph.scheduler.run(PROJECT / "graphs" / "ct_to_print_auto.json", inputs={"ct": str(ct)}, out=out,
                                     executor="serial", cache_dir=tmp_path / "cache")
    assert result.manifest["status"] == "ok"

    transforms = result.outputs["transforms"]
    reference = transforms.names[0]
    assert reference == names["fragment_1"]  # the largest piece, the one the phantom left in place
    np.testing.assert_array_equal(transforms[reference], np.eye(4))
    # the reduced piece q = M T p (p anatomical, T its displacement): M T must be the identity
    truth = {graph: phantom.poses[name] for name, graph in names.items()}
    error = transforms[reference] @ truth[reference] @ np.linalg.inv(truth[moving]) @ np.linalg.inv(
        transforms[moving])
    reduced, _ = read_stl(out / "fragments" / f"{moving}.stl")
    tre, angle = residual(error, reduced)
    displaced, _ = residual(np.linalg.inv(truth[moving]) @ truth[reference], reduced)
    assert displaced > 3.0  # the phantom did displace it
    assert tre < TRE_MM and angle < ROTATION_DEG, (tre, angle)

    (row,) = result.outputs["match"].rows
    assert row["fragment"] == moving and row["onto"] == reference
    assert row["score"] > 0.8 and row["ambiguous"] is False and row["applied"] is True
    text = (out / "report.html").read_text()
    section = re.search(r'<section id="matches">.*?</section>', text, re.DOTALL).group(0)
    assert f"<td>{moving}</td><td>{reference}</td><td>{row['score']:.3f}</td>" in section
    assert '<td class="ok">yes</td>' in section  # applied
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", text)
    assert captions[0].startswith("Before the reduction (as loaded)") and captions[1].startswith("After the reduction")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["print_problems"] == []
    assert list(metrics["pairs"]) == [f"{reference}|{moving}"]  # reduced: the pieces touch again
    for pair, entry in metrics["pairs"].items():
        assert entry["overlap_volume_after_mm3"] < 0.001, pair
    assert (out / "assembly.3mf").is_file()
