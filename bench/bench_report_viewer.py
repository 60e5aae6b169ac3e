"""bench_report_viewer.py — report.html with its 3D viewer: file size and time to first frame.

Cases:
- ``demo``: graphs/demo.json (the phantom, 3 fragments of 23k–31k faces), run through the API
  into bench/results/viewer_demo (cached after the first run);
- ``femur 2x250k``: bench_detect's fractured femur pair at 250k faces per fragment (0.5 mm
  overlap), the overlap removed by clearance projection (0.2 mm), gap and deviation measured,
  then the report node called alone (its seconds timed: decimation to 60k faces per mesh,
  packing, the pictures).

Time to first frame: headless Chromium (SwiftShader WebGL, ``tests/devtools.py``) opens the
file, the viewer marks ``bonegraph-viewer-first-frame`` after its first draw; its
``performance`` time from navigation start is read (median of 3 fresh browsers). Budgets:
demo <= 8 MB, 2 x 250k <= 20 MB. Writes bench/results/report_viewer.json; ``--screenshot
FILE`` also saves the demo's viewer as a PNG (docs/viewer.png).

Run: ``.venv/bin/python bench/bench_report_viewer.py [--repeat 3] [--screenshot docs/viewer.png]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

from devtools import DevTools  # noqa: E402

FIRST_FRAME = "performance.getEntriesByName('bonegraph-viewer-first-frame')[0]?.startTime"
BUDGET_MB = {"demo": 8.0, "femur 2x250k": 20.0}


def first_frame_ms(report: Path, screenshot: Path | None = None) -> float:
    """Milliseconds from navigation start to the viewer's first drawn frame, in a fresh browser."""
    with tempfile.TemporaryDirectory() as profile:
        browser = DevTools(Path(profile), timeout_s=120.0)
        try:
            browser.open(report.as_uri())
            state = browser.wait_for("document.getElementById('viewer').dataset.state !== 'loading' && "
                                     "document.getElementById('viewer').dataset.state", 120)
            if state != "ready" or browser.errors() or browser.outside_requests():
                raise SystemExit(f"{report}: viewer {state}, errors {browser.errors()}, "
                                 f"requests {browser.outside_requests()}")
            if screenshot is not None:
                browser.evaluate(
                    "(() => { const s = document.querySelector('#viewer input[name=explode]'); s.value = 25;"
                    " s.dispatchEvent(new Event('input')); })()"
                )
                browser.evaluate("document.getElementById('viewer').scrollIntoView()")
                browser.screenshot(screenshot, "#viewer")
            return float(browser.evaluate(FIRST_FRAME))
        finally:
            browser.close()


def demo_report() -> tuple[Path, float | None]:
    import bonegraph

    out = RESULTS / "viewer_demo"
    result = bonegraph.run(ROOT / "graphs" / "demo.json", out=out)
    seconds = next(n["seconds"] for n in result.manifest["nodes"] if n["id"] == "report")
    status = next(n["status"] for n in result.manifest["nodes"] if n["id"] == "report")
    return out / "report.html", seconds if status == "miss" else None


def femur_report() -> tuple[Path, float]:
    from bench_detect import fractured_femur_pair
    from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap
    from bonegraph_nodes.overlap import DetectParams, overlap_detect
    from bonegraph_nodes.report import ReportParams, report_html

    from bonegraph.artifacts import Fragments, Mesh
    from bonegraph.geometry.removal.clearance_projection import project_pair
    from bonegraph.geometry.removal.pair_setup import RemovalPair

    va, fa, vb, fb = fractured_femur_pair(250_000)
    before = Fragments.from_dict({"proximal": Mesh(va, fa), "distal": Mesh(vb, fb)})
    moved = project_pair(RemovalPair(va, fa, vb, fb, 0.2, 0.5))
    after = Fragments.from_dict({"proximal": Mesh(moved.va, fa), "distal": Mesh(moved.vb, fb)})
    overlap = overlap_detect(fragments=before, params=DetectParams())["overlap"]
    gap_before = gap_overlap(fragments=before, overlap=overlap, params=GapOverlapParams())
    gap_after = gap_overlap(fragments=after, overlap=None, reference=gap_before["fragments"], params=GapOverlapParams())
    dev = deviation(fragments=gap_after["fragments"], reference=gap_before["fragments"], params=DeviationParams())
    start = time.perf_counter()
    files = report_html(
        fragments=dev["fragments"], reference=gap_before["fragments"], overlap=overlap,
        gap=gap_after["metrics"], gap_before=gap_before["metrics"], deviation=dev["metrics"],
        pins=None, params=ReportParams(title="bench: fractured femur 2 x 250k faces"),
    )["files"].files
    seconds = time.perf_counter() - start
    path = RESULTS / "viewer_femur" / "report.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(files["report.html"])
    return path, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--screenshot", type=Path, default=None, help="PNG of the demo's viewer")
    args = parser.parse_args()
    rows = []
    for name, build in (("demo", demo_report), ("femur 2x250k", femur_report)):
        path, build_s = build()
        times = [first_frame_ms(path, args.screenshot if name == "demo" and i == 0 else None)
                 for i in range(args.repeat)]
        text = path.read_text(encoding="utf-8")
        note = text.split('<section id="viewer"', 1)[1].split("<p>", 1)[1].split(" Drag to turn", 1)[0]
        row = {
            "case": name,
            "report_mb": round(path.stat().st_size / 1e6, 2),
            "budget_mb": BUDGET_MB[name],
            "first_frame_ms": round(statistics.median(times), 0),
            "first_frame_ms_all": [round(t) for t in times],
            "report_node_s": None if build_s is None else round(build_s, 2),
            "decimation": note,
        }
        rows.append(row)
        print(json.dumps(row))
        if row["report_mb"] > row["budget_mb"]:
            raise SystemExit(f"{name}: report.html {row['report_mb']} MB is over its {row['budget_mb']} MB budget")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "report_viewer.json").write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
