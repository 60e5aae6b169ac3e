"""report.html in headless Chromium: renders without console errors, every picture loads, screenshot.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: commands
on fd 3, replies on fd 4, NUL-terminated JSON), so nothing but the standard library is needed
and no port is opened. The screenshot is kept as a test artefact in pytest's tmp dir.
"""

from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from bonegraph_nodes.measure import DeviationParams, GapOverlapParams, deviation, gap_overlap

from bonegraph.artifacts import Fragments
from report_cases import box, report_files

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
BASH = shutil.which("bash") or "/bin/bash"
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (apt-get install chromium)"
    ),
]


class DevTools:
    """A headless Chromium and one page, spoken to over the DevTools pipe."""

    def __init__(self, profile: Path, timeout_s: float = 30.0) -> None:
        self.timeout_s = timeout_s
        cmd_read, self._cmd_write = os.pipe()
        self._reply_read, reply_write = os.pipe()

        # bash (dash takes single-digit fds only) moves our pipe ends to fds 3 (commands) and 4 (replies)
        redirect = f'exec "$0" "$@" 3<&{cmd_read} 4>&{reply_write}'
        self.process = subprocess.Popen(
            [
                BASH,
                "-c",
                redirect,
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                "--disable-extensions",
                f"--user-data-dir={profile}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(cmd_read, reply_write),
        )
        os.close(cmd_read)
        os.close(reply_write)
        self._messages: queue.Queue = queue.Queue()
        self.events: list[dict] = []
        self._next_id = 0
        threading.Thread(target=self._read, daemon=True).start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Runtime", "Log", "Page"):
            self.call(f"{domain}.enable", session=True)

    def _read(self) -> None:
        buffer = b""
        while chunk := os.read(self._reply_read, 1 << 16):
            buffer += chunk
            *complete, buffer = buffer.split(b"\0")
            for raw in complete:
                self._messages.put(json.loads(raw))

    def _wait(self, match) -> dict:
        deadline = time.monotonic() + self.timeout_s
        while True:
            message = self._messages.get(timeout=max(0.01, deadline - time.monotonic()))
            if "method" in message:
                self.events.append(message)
            if match(message):
                return message

    def call(self, method: str, session: bool = False, **params) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        os.write(self._cmd_write, json.dumps(message).encode() + b"\0")
        reply = self._wait(lambda m, i=self._next_id: m.get("id") == i)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply["result"]

    def open(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)
        self._wait(lambda m: m.get("method") == "Page.loadEventFired")

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", session=True, expression=expression, returnByValue=True)
        return result["result"].get("value")

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads seen so far."""
        time.sleep(0.3)  # let late log entries arrive
        while not self._messages.empty():
            message = self._messages.get()
            if "method" in message:
                self.events.append(message)
        found = []
        for event in self.events:
            method, params = event["method"], event.get("params", {})
            if method == "Runtime.exceptionThrown":
                found.append(params["exceptionDetails"].get("text", "exception"))
            elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
                found.append(
                    " ".join(str(a.get("value", a.get("description"))) for a in params.get("args", []))
                )
            elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                found.append(params["entry"].get("text", ""))
        return found

    def screenshot(self, path: Path) -> bytes:
        size = self.call("Page.getLayoutMetrics", session=True)["cssContentSize"]
        clip = {
            "x": 0,
            "y": 0,
            "width": min(size["width"], 1400),
            "height": min(size["height"], 6000),
            "scale": 1,
        }
        data = self.call(
            "Page.captureScreenshot", session=True, format="png", clip=clip, captureBeyondViewport=True
        )
        png = base64.b64decode(data["data"])
        path.write_bytes(png)
        return png

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except (RuntimeError, queue.Empty, OSError):
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._cmd_write)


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
