"""report/index.html in a real headless browser (Debian's chromium over the Chrome DevTools protocol): the page
of a real run's report loads from disk with no console errors, no exceptions and no network request, and every
figure is rendered — a Plotly SVG per figure with its traces, one subplot row per run, the run's events drawn.
The same for the report of a long run (the story run tiled to 60 s and to 600 s, as benchmarks/mcap.py tiles),
whose figures are decimated to a few thousand points per line.
`make test` installs chromium when it is missing (the Makefile's `browser` target)."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import websocket

from benchmarks.mcap import tile
from cosim.analysis.html import FIGURES, PIXELS
from cosim.analysis.report import write_report
from tests.master_helpers import run, scenario

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two real lockstep runs: one with an effect switched and a swap (events to mark), one plain."""
    tmp = tmp_path_factory.mktemp("browser_runs")
    ctrls: list[dict[str, Any]] = [
        {"name": "pid", "module": "controllers.geometric", "active": True},
        {"name": "stiff", "module": "controllers.geometric", "params": {"position_frequency": 4.5}}]
    story = scenario(ctrls, name="story", duration=2.0, events=[
        {"at": 0.8, "action": "set_effect", "effect": "force_offset",
         "params": {"enabled": True, "offsets": [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]}},
        {"at": 1.4, "action": "swap", "controller": "stiff"}])
    plain = scenario([{"name": "plain", "module": "controllers.geometric", "active": True}], name="plain",
                     duration=2.0)
    dirs = []
    for name, sc in (("story", story), ("plain", plain)):
        manifest, run_dir = run(sc, tmp / name)
        assert manifest["status"] == "completed"
        dirs.append(run_dir)
    return dirs


@pytest.fixture(scope="module")
def report_dir(run_dirs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_report(run_dirs, tmp_path_factory.mktemp("browser_report") / "report", skip_s=0.5)


class DevTools:
    """A chromium page driven over its DevTools websocket; every event is kept for the assertions."""

    def __init__(self, ws_url: str) -> None:
        self.ws = websocket.create_connection(ws_url, timeout=60, suppress_origin=True)
        self.events: list[dict[str, Any]] = []
        self._id = 0

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                assert "error" not in msg, msg
                return dict(msg.get("result", {}))
            self.events.append(msg)

    def wait_for(self, method: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while not any(e.get("method") == method for e in self.events):
            assert time.monotonic() < end, f"no {method} within {timeout} s"
            self.events.append(json.loads(self.ws.recv()))

    def load(self, path: Path) -> None:
        """Open a local page and wait until it has loaded (page, console, log and network events recorded)."""
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable")
        self.call("Page.navigate", url=path.resolve().as_uri())
        self.wait_for("Page.loadEventFired")

    def evaluate(self, expression: str) -> Any:
        return json.loads(self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"]["value"])

    def errors(self) -> list[dict[str, Any]]:
        """Exceptions, console errors / failed assertions and error log entries seen so far."""
        return [e for e in self.events if e.get("method") == "Runtime.exceptionThrown"
                or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error", "assert"))
                or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]

    def requests(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]


@pytest.fixture()
def page(tmp_path: Path) -> Iterator[DevTools]:
    if CHROMIUM is None:
        pytest.fail("chromium not found: `make test` installs it (apt-get install -y chromium)")
    profile = tmp_path / "profile"
    proc = subprocess.Popen([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                             "--remote-debugging-port=0", f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        end = time.monotonic() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            assert proc.poll() is None and time.monotonic() < end, "chromium did not start its DevTools server"
            time.sleep(0.1)
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
            targets = json.loads(resp.read())
        tools = DevTools(next(t for t in targets if t["type"] == "page")["webSocketDebuggerUrl"])
        yield tools
        tools.ws.close()
    finally:
        proc.terminate()
        proc.wait(timeout=20)


COUNT_JS = """JSON.stringify(Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => ({
  id: d.id, svg: d.querySelectorAll('svg.main-svg').length, traces: d.querySelectorAll('g.trace').length,
  paths: d.querySelectorAll('g.trace path.js-line').length, rows: (d._fullLayout ? Object.keys(d._fullLayout)
  .filter(k => /^yaxis\\d*$/.test(k)).length : 0), shapes: d.querySelectorAll('.shapelayer path').length})))"""


def _renders(page: DevTools, report_dir: Path, rows: int, lines: dict[str, int], shapes: int) -> list[dict[str, Any]]:
    """The page loads clean and self-contained, each figure drawn with ``rows`` subplot rows, at least
    ``lines`` lines and ``shapes`` event lines; the per-figure counts."""
    page.load(report_dir / "index.html")
    counts = page.evaluate(COUNT_JS)
    assert page.errors() == []
    requests = page.requests()
    assert requests and all(u.startswith(("file:", "data:")) for u in requests), requests  # self-contained
    assert [c["id"] for c in counts] == [f"fig-{f}" for f in FIGURES]
    for c, figure in zip(counts, FIGURES):
        assert c["svg"] >= 1 and c["rows"] == rows, c  # one subplot row per run, each its own y-axis
        assert c["traces"] >= lines[figure] and c["paths"] >= lines[figure], c  # every line actually drawn
        assert c["shapes"] >= shapes, c  # the story run's effect switch and swap as lines on the time axis
    html = (report_dir / "index.html").read_text()
    assert html.count("<script type='text/javascript'>") == 1  # Plotly embedded once
    return list(counts)


def test_report_page_loads_clean_and_renders_every_figure(report_dir: Path, page: DevTools) -> None:
    # lines per figure over the two runs: x, y, z | roll, pitch, yaw | 6 rotors | 2 + 1 controllers' solves
    _renders(page, report_dir, 2, {"position_error": 6, "attitude": 6, "rotor_forces": 12, "solve_times": 3}, 2)


POINTS_JS = """JSON.stringify(Array.from(document.querySelectorAll('.js-plotly-plot')).flatMap(d => d._fullData
  .filter(t => t.mode === 'lines').map(t => t._length)))"""


@pytest.mark.parametrize("duration", [60.0, 600.0])
def test_long_run_report_renders_decimated(run_dirs: list[Path], duration: float, page: DevTools,
                                           tmp_path: Path) -> None:
    """The story run (2 s) tiled to ``duration``: every copy's events drawn, each line of a few thousand points."""
    long_run = tile(run_dirs[0], tmp_path / "long", duration)
    _renders(page, write_report([long_run], tmp_path / "report", skip_s=0.5), 1,
             {"position_error": 3, "attitude": 3, "rotor_forces": 6, "solve_times": 2}, int(2 * duration / 2.0))
    points = page.evaluate(POINTS_JS)
    assert points and min(points) >= PIXELS and max(points) <= 2 * PIXELS < 250 * duration, points
