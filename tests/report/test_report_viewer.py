"""report.html's 3D viewer in headless Chromium (WebGL on SwiftShader, ``tests/devtools.py``).

Two blocks overlapping by 0.4 mm before removal and 0.2 mm apart after it: the canvas draws,
hiding a fragment, the explode slider, the before / after switch and the clipping plane change
the pixels, the fracture face's pixels have the legend's colours for +0.2 mm after and -0.4 mm
before (and the highlight colour where the overlap was), two clicks measure 10 mm, nothing is
requested but data: and blob: URLs, and no console error. On three blocks with an assembly plan, the
assembly slider takes the last placed out first along its direction by its distance, its pin with
it, the base staying put; without a plan there is no such slider. A broken mesh payload and an outside
request make the same checks fail. The screenshot is kept in pytest's tmp dir.
"""

from __future__ import annotations

import base64
import json
import re
import zlib
from pathlib import Path

import numpy as np
import pytest
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap
from bonegraph_nodes.overlap import DetectParams, overlap_detect

from bonegraph.artifacts import Fragments, Table
from devtools import HAVE_CHROMIUM, DevTools
from report_cases import THREE_BLOCK_PINS, box, report_files, three_block_pin_meshes, three_block_plan, three_blocks

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not HAVE_CHROMIUM, reason="Debian's chromium is not installed (apt-get install chromium)"),
]

STATE = "document.getElementById('viewer') && document.getElementById('viewer').dataset.state"
# every 6th pixel of the canvas as [r, g, b, ...], read back through a 2D canvas
SAMPLE = """(() => {
  const c = bonegraphViewer.canvas, t = document.createElement('canvas');
  t.width = c.width; t.height = c.height;
  const g = t.getContext('2d'); g.drawImage(c, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data, out = [];
  for (let y = 0; y < c.height; y += 6) for (let x = 0; x < c.width; x += 6) {
    const i = 4 * (y * c.width + x); out.push(d[i], d[i + 1], d[i + 2]);
  }
  return out;
})()"""
# median colour of the 9 x 9 pixels at the canvas centre
CENTRE = """(() => {
  const c = bonegraphViewer.canvas, t = document.createElement('canvas');
  t.width = c.width; t.height = c.height;
  const g = t.getContext('2d'); g.drawImage(c, 0, 0);
  const d = g.getImageData(c.width / 2 - 4, c.height / 2 - 4, 9, 9).data, channels = [[], [], []];
  for (let i = 0; i < d.length; i += 4) for (let k = 0; k < 3; k++) channels[k].push(d[i + k]);
  return channels.map((v) => v.sort((a, b) => a - b)[40]);
})()"""


def blocks(gap: float) -> Fragments:
    return Fragments.from_dict(
        {"lower": box([0, 0, 0], [20, 20, 10]), "upper": box([0, 0, 10 + gap], [20, 20, 20])}
    )


@pytest.fixture(scope="module")
def report_text() -> str:
    before, after = blocks(-0.4), blocks(0.2)
    overlap = overlap_detect(fragments=before, params=DetectParams())["overlap"]
    gap_before = gap_overlap(fragments=before, overlap=overlap, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, reference=gap_before["fragments"], params=GapOverlapParams())
    dev = deviation(fragments=gap_after["fragments"], reference=gap_before["fragments"], params=DeviationParams())
    files = report_files(gap_before["fragments"], gap_before, gap_after, dev, overlap=overlap)
    return files["report.html"].decode()


@pytest.fixture
def browser(tmp_path):
    tools = DevTools(tmp_path / "profile")
    yield tools
    tools.close()


def open_viewer(browser: DevTools, folder: Path, text: str) -> list[str]:
    """Open ``text`` as a page and return what is wrong with its viewer (empty: nothing)."""
    page = folder / "report.html"
    page.write_text(text, encoding="utf-8")
    browser.open(page.as_uri())
    state = browser.wait_for(f"{STATE} !== 'loading' && {STATE}", 30)
    problems = [] if state == "ready" else [
        f"viewer {state}: " + browser.evaluate("document.querySelector('#viewer .viewer-status').textContent")
    ]
    problems += [f"console: {e}" for e in browser.errors()]
    problems += [f"request: {u}" for u in browser.outside_requests()]
    if state == "ready":
        pixels = np.array(browser.evaluate(SAMPLE)).reshape(-1, 3)
        drawn = float(np.mean(np.any(pixels < 245, axis=1)))
        if drawn < 0.05:
            problems.append(f"canvas blank: {drawn:.1%} of the pixels drawn")
    return problems


def sample(browser: DevTools) -> np.ndarray:
    return np.array(browser.evaluate(SAMPLE)).reshape(-1, 3)


def changed(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the sampled pixels that differ by more than 8 in a channel."""
    return float(np.mean(np.abs(a.astype(int) - b.astype(int)).max(axis=1) > 8))


def clicked(browser: DevTools, selector: str) -> None:
    browser.evaluate(f"document.querySelector({json.dumps(selector)}).click()")


def test_viewer_draws_and_answers_its_controls(browser, tmp_path, report_text):
    assert open_viewer(browser, tmp_path, report_text) == []
    shown = sample(browser)
    assert browser.evaluate("document.querySelector('#viewer input[name=assembly]')") is None  # no plan
    clicked(browser, "#viewer input[name=part][value=upper]")
    hidden = sample(browser)
    assert changed(shown, hidden) > 0.03
    clicked(browser, "#viewer input[name=part][value=upper]")
    assert changed(shown, sample(browser)) < 0.001  # back as it was
    slide(browser, "explode", 100)
    exploded = sample(browser)
    assert changed(shown, exploded) > 0.03
    clicked(browser, "#viewer input[name=stage][value=before]")
    assert changed(exploded, sample(browser)) > 0.005  # the input's zones are red where the output's are blue
    clicked(browser, "#viewer input[name=clip]")
    assert changed(exploded, sample(browser)) > 0.03
    browser.evaluate("document.getElementById('viewer').scrollIntoView()")
    png = browser.screenshot(tmp_path / "viewer_screenshot.png", "#viewer")
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    assert browser.errors() == []


def slide(browser: DevTools, name: str, value: int) -> None:
    """Set the range input ``name`` of the viewer to ``value`` as a user would."""
    browser.evaluate(
        f"(() => {{ const s = document.querySelector('#viewer input[name={name}]'); s.value = {value};"
        " s.dispatchEvent(new Event('input')); })()"
    )


def test_the_assembly_slider_takes_the_last_placed_out_first(browser, tmp_path):
    blocks = three_blocks()
    gap = gap_overlap(fragments=blocks, overlap=None, params=GapOverlapParams())
    dev = deviation(fragments=gap["fragments"], reference=blocks, params=DeviationParams())
    plan = three_block_plan()
    text = report_files(blocks, gap, gap, dev, pins=Table(THREE_BLOCK_PINS, "pins"),
                        pin_meshes=three_block_pin_meshes(), assembly=plan)["report.html"].decode()
    assert open_viewer(browser, tmp_path, text) == []
    moves = {m["fragment"]: m for m in browser.evaluate(
        "JSON.parse(document.getElementById('viewer-scene').textContent).assembly")}
    travel = {step["fragment"]: step["travel_mm"] for step in plan.data["sequence"]}
    assert set(moves) == {"upper", "side"} and moves["upper"]["distance_mm"] > travel["upper"]

    def shift(name: str) -> np.ndarray:
        return np.array(browser.evaluate(f"bonegraphViewer.shift({json.dumps(name)})"))

    assembled = sample(browser)
    assert browser.evaluate("document.querySelector('#viewer input[name=assembly]').max") == "200"
    slide(browser, "assembly", 50)  # half of the first move: upper (placed last) half out
    np.testing.assert_allclose(shift("upper"), [0, 0, moves["upper"]["distance_mm"] / 2], atol=1e-4)
    slide(browser, "assembly", 100)  # upper out along +z by its travel and the margin, its pin with it
    for name in ("upper", "pin_lower-upper_1"):
        np.testing.assert_allclose(shift(name), [0, 0, moves["upper"]["distance_mm"]], atol=1e-4)
    for name in ("lower", "side", "pin_lower-side_1"):
        np.testing.assert_allclose(shift(name), 0, atol=1e-6)
    assert changed(assembled, sample(browser)) > 0.01
    slide(browser, "assembly", 200)  # then side out along +x; the base stays
    np.testing.assert_allclose(shift("side"), [moves["side"]["distance_mm"], 0, 0], atol=1e-4)
    np.testing.assert_allclose(shift("upper"), [0, 0, moves["upper"]["distance_mm"]], atol=1e-4)
    np.testing.assert_allclose(shift("lower"), 0, atol=1e-6)
    assert browser.evaluate("document.querySelector('#viewer .assembly-out').textContent") == "out: upper, side"
    browser.evaluate("document.getElementById('viewer').scrollIntoView()")
    png = browser.screenshot(tmp_path / "assembly_screenshot.png", "#viewer")
    assert png.startswith(b"\x89PNG") and browser.errors() == []
    slide(browser, "assembly", 0)
    assert changed(assembled, sample(browser)) < 0.001  # all back in place


def colour_at_centre(browser: DevTools) -> tuple[list[int], list[int] | None]:
    return browser.evaluate(CENTRE)


def test_gap_colours_match_the_legend_where_the_overlap_was(browser, tmp_path, report_text):
    assert open_viewer(browser, tmp_path, report_text) == []
    clicked(browser, "#viewer input[name=lighting]")  # unlit: colours exactly as the legend
    clicked(browser, "#viewer button[data-view='lower|upper']")  # lower's fracture face, upper hidden
    after = colour_at_centre(browser)
    legend_after = browser.evaluate("bonegraphViewer.legendColour(0.2)")
    assert np.abs(np.subtract(after, legend_after)).max() <= 3, (after, legend_after)
    assert legend_after[2] > legend_after[0] + 20  # blue: a gap
    clicked(browser, "#viewer input[name=stage][value=before]")
    highlighted = colour_at_centre(browser)
    assert np.abs(np.subtract(highlighted, [255, 176, 0])).max() <= 3, highlighted  # the overlap region
    clicked(browser, "#viewer input[name=highlight]")
    before = colour_at_centre(browser)
    legend_before = browser.evaluate("bonegraphViewer.legendColour(-0.4)")
    assert np.abs(np.subtract(before, legend_before)).max() <= 3, (before, legend_before)
    assert legend_before[0] > legend_before[2] + 20  # red: an overlap
    clicked(browser, "#viewer input[name=colour][value=plain]")
    plain = colour_at_centre(browser)
    assert np.abs(np.subtract(plain, [204, 199, 184])).max() <= 3, plain  # lower's own colour
    assert browser.errors() == []


def test_two_clicks_measure_the_distance_in_mm(browser, tmp_path, report_text):
    assert open_viewer(browser, tmp_path, report_text) == []
    clicked(browser, "#viewer button[data-view='lower|upper']")
    clicked(browser, "#viewer input[name=measure]")
    browser.evaluate("bonegraphViewer.canvas.scrollIntoView()")
    for point in ([4.0, 10.0, 10.0], [16.0, 13.0, 10.0]):  # on lower's top face, 12.37 mm apart
        browser.click(*browser.evaluate(f"bonegraphViewer.project({', '.join(map(str, point))})"))
    measured = float(browser.evaluate("document.querySelector('#viewer .measure-readout').dataset.mm"))
    assert measured == pytest.approx(np.hypot(12.0, 3.0), abs=0.15)
    assert "mm" in browser.evaluate("document.querySelector('#viewer .measure-readout').textContent")


def broken_indices(text: str) -> str:
    """``text`` with the first face of the first mesh naming a vertex that does not exist."""
    scene = json.loads(re.search(r'id="viewer-scene">(.*?)</script>', text).group(1).replace("<\\/", "</"))
    payload = re.search(r'id="viewer-meshes">([A-Za-z0-9+/=]+)</script>', text).group(1)
    data = bytearray(zlib.decompress(base64.b64decode(payload)))
    offset = scene["meshes"][0]["arrays"]["index"][0]
    data[offset : offset + 4] = np.uint32(10**8).tobytes()
    return text.replace(payload, base64.b64encode(zlib.compress(bytes(data))).decode())


def truncated(text: str) -> str:
    """``text`` with its mesh payload cut to half."""
    payload = re.search(r'id="viewer-meshes">([A-Za-z0-9+/=]+)</script>', text).group(1)
    return text.replace(payload, payload[: len(payload) // 8 * 4])


@pytest.mark.parametrize("damage", [broken_indices, truncated], ids=["index-out-of-range", "truncated"])
def test_a_broken_mesh_payload_fails_the_check(browser, tmp_path, report_text, damage):
    """Negative control: the checks that pass on the real report fail on a damaged one."""
    problems = open_viewer(browser, tmp_path, damage(report_text))
    assert any(p.startswith("viewer error") for p in problems), problems
    assert any(p.startswith("console: bonegraph viewer") for p in problems), problems


def test_an_outside_request_fails_the_check(browser, tmp_path, report_text):
    """Negative control: a page loading anything but data: / blob: is reported."""
    problems = open_viewer(browser, tmp_path, report_text.replace("</body>", '<img src="elsewhere.png"></body>'))
    assert any(p.startswith("request: file:") and p.endswith("elsewhere.png") for p in problems), problems
