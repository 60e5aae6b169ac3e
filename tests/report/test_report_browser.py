"""report.html in headless Chromium: renders without console errors, every picture loads, screenshot.

Chromium is driven over the DevTools pipe (``tests/devtools.py``). The screenshot is kept as a
test artefact in pytest's tmp dir.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap

from bonegraph.artifacts import Fragments
from devtools import HAVE_CHROMIUM, DevTools
from report_cases import box, report_files

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not HAVE_CHROMIUM, reason="Debian's chromium is not installed (apt-get install chromium)"),
]


@pytest.fixture
def browser(tmp_path):
    tools = DevTools(tmp_path / "profile")
    yield tools
    tools.close()


def write_report(folder: Path) -> Path:
    before = Fragments.from_dict(
        {"lower": box([0, 0, 0], [20, 20, 10]), "upper": box([2, 2, 9.6], [18, 18, 20])}
    )
    after = Fragments.from_dict({"lower": before["lower"], "upper": box([2, 2, 10.2], [18, 18, 20])})
    gap_before = gap_overlap(fragments=before, overlap=None, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, params=GapOverlapParams())
    dev = deviation(fragments=gap_after["fragments"], reference=before, params=DeviationParams())
    path = folder / "report.html"
    path.write_bytes(report_files(before, gap_before, gap_after, dev)["report.html"])
    return path


def test_report_renders_in_chromium(browser, tmp_path):
    report = write_report(tmp_path)
    browser.open(report.as_uri())
    images = browser.evaluate(
        "Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])"
    )
    assert len(images) >= 4
    assert all(complete and width > 0 and height > 0 for complete, width, height in images), images
    assert browser.evaluate("document.querySelectorAll('section#pairs table tbody tr').length") == 1
    assert browser.errors() == []
    png = browser.screenshot(tmp_path / "report_screenshot.png")
    assert png.startswith(b"\x89PNG") and len(png) > 20_000


def test_the_harness_sees_errors_and_broken_pictures(browser, tmp_path):
    """Negative control: a page with a missing picture and a console error fails both checks."""
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><body><img src="missing.png">'
        "<script>console.error('boom')</script></body></html>"
    )
    browser.open(page.as_uri())
    images = browser.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
    assert images == [[True, 0]]
    errors = browser.errors()
    assert any("boom" in e for e in errors) and len(errors) >= 2
