"""The live page of ``launch --dashboard``, watched in a real browser (headless Chromium driven by
playwright) while a 3-UAV LeNet swarm runs: the UAV markers sit in the cells each slot's plan
chose, the links carry the channel model's rates, the completed count and the latency chart grow
as requests complete, and after the run the final state stays served until Ctrl-C (exit 0).

The browser test skips only where playwright, aiohttp or the system's Chromium is missing
(.ci/run installs them). Two switches for a person at the terminal:

- ``DASHBOARD_TEST_CUT_STREAM=1`` serves the page but cuts its event stream (the SSE feed sends
  nothing): the browser test must then fail, which shows it reads the page's live feed;
- ``DASHBOARD_SCREENSHOT=docs/dashboard.png`` saves a screenshot of the page at the end of the run.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from splitinfer.runtime.hooks import HookFanout, Hooks

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--net", "lenet", "--uavs", "3", "--requests", "12", "--slots", "6", "--planner", "random", "--seed", "2"]

# the launch under test; with the stream cut, the page is served but its event stream sends nothing
CUT = "from splitinfer.dashboard.feed import EventFeed\nEventFeed.since = lambda self, index: []\n"
LAUNCH = "import sys\n{patch}\nfrom splitinfer.cli import main\nsys.exit(main(['launch', *sys.argv[1:]]))\n"


class Recorder(Hooks):
    def __init__(self, extra: bool = False) -> None:
        self.seen = []
        if extra:
            self.begin = lambda *a: self.seen.append(("begin", a))

    def phase(self, text):
        self.seen.append(("phase", text))

    def request(self, record):
        self.seen.append(("request", record))


def test_fanout_gives_every_event_to_each_hook_and_extras_to_those_that_have_them():
    a, b = Recorder(), Recorder(extra=True)
    fan = HookFanout(a, b)
    fan.phase("x")
    fan.request("r")
    fan.slot(0, 1, 2)  # the base class's no-op on both
    assert a.seen == b.seen == [("phase", "x"), ("request", "r")]
    assert hasattr(fan, "begin") and not hasattr(fan, "grow")
    fan.begin("greedy", 0)
    assert b.seen[-1] == ("begin", ("greedy", 0)) and a.seen[-1] == ("request", "r")


@pytest.mark.parametrize("text, expect", [("127.0.0.1:8765", ("127.0.0.1", 8765)), ("0", ("127.0.0.1", 0)),
                                          (":9000", ("127.0.0.1", 9000)), ("[::1]:80", ("::1", 80)),
                                          ("0.0.0.0:8080", ("0.0.0.0", 8080))])
def test_dashboard_addresses(text, expect):
    from splitinfer.dashboard.option import parse_address

    assert parse_address(text) == expect


@pytest.mark.parametrize("text", ["host:port", "70000", "localhost:-1"])
def test_a_bad_dashboard_address_is_one_line(text):
    from splitinfer.core.errors import UserError
    from splitinfer.dashboard.option import parse_address

    with pytest.raises(UserError, match="--dashboard takes HOST:PORT or PORT"):
        parse_address(text)


def test_without_aiohttp_dashboard_names_the_extra(monkeypatch):
    from splitinfer.core.errors import UserError
    from splitinfer.dashboard.server import require_aiohttp

    monkeypatch.setitem(sys.modules, "aiohttp", None)
    with pytest.raises(UserError, match=re.escape("pip install 'splitinfer[dashboard]'")):
        require_aiohttp()


def test_the_page_loads_nothing_from_another_host():
    static = ROOT / "splitinfer" / "dashboard" / "static"
    for f in static.iterdir():
        urls = set(re.findall(r"(?:https?:)?//[\w.-]+\.\w+[^\s\"'`)]*", f.read_text()))
        assert urls <= {"http://www.w3.org/2000/svg"}, (f.name, urls)


def test_the_server_replays_the_log_then_streams_new_events():
    pytest.importorskip("aiohttp", reason="aiohttp is not installed (pip install 'splitinfer[dashboard]')")
    import urllib.request

    from splitinfer.dashboard.feed import EventFeed
    from splitinfer.dashboard.server import DashboardServer

    feed = EventFeed()
    feed.append({"type": "phase", "text": "one"})
    server = DashboardServer(feed, "127.0.0.1", 0)
    url = server.start()
    try:
        assert b"/app.js" in urllib.request.urlopen(url, timeout=10).read()
        stream = urllib.request.urlopen(url + "events", timeout=10)
        threading.Timer(0.3, feed.append, ({"type": "phase", "text": "two"},)).start()
        got = []
        while len(got) < 2:
            line = stream.readline().decode()
            if line.startswith("data: "):
                got.append(json.loads(line[6:])["text"])
        assert got == ["one", "two"]
        resumed = urllib.request.Request(url + "events", headers={"Last-Event-ID": "0"})
        line = next(ln for ln in urllib.request.urlopen(resumed, timeout=10) if ln.startswith(b"data: "))
        assert json.loads(line[6:])["text"] == "two"  # a reconnect resumes after the last event it had
    finally:
        server.stop()


def test_a_port_in_use_is_one_line():
    pytest.importorskip("aiohttp", reason="aiohttp is not installed (pip install 'splitinfer[dashboard]')")
    from splitinfer.core.errors import UserError
    from splitinfer.dashboard.feed import EventFeed
    from splitinfer.dashboard.server import DashboardServer

    first = DashboardServer(EventFeed(), "127.0.0.1", 0)
    first.start()
    try:
        with pytest.raises(UserError, match=f"--dashboard cannot serve on 127.0.0.1:{first.port}: .*in use"):
            DashboardServer(EventFeed(), "127.0.0.1", first.port).start()
    finally:
        first.stop()


def _browser():
    """playwright and Chromium, or a skip saying which is missing."""
    pytest.importorskip("aiohttp", reason="aiohttp is not installed (pip install -e '.[test]')")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed "
                                   "(pip install -e '.[test]')")
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    return sync_api


class Launch:
    """``splitinfer launch ARGS --dashboard 127.0.0.1:0`` with its stderr read in a thread."""

    def __init__(self, out: Path, cut: bool) -> None:
        code = LAUNCH.format(patch=CUT if cut else "")
        self.proc = subprocess.Popen([sys.executable, "-c", code, *ARGS, "--record", str(out), "--dashboard",
                                      "127.0.0.1:0"], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        self.url: str | None = None
        self.has_url, self.finished = threading.Event(), threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)
            m = re.search(r"dashboard at (http://\S+)", line)
            if m:
                self.url = m.group(1)
                self.has_url.set()
            if "run finished; its final state stays at" in line:
                self.finished.set()
        self.has_url.set()
        self.finished.set()

    def stderr(self) -> str:
        return "".join(self.lines)[-3000:]

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


SAMPLE = """() => ({
  slot: document.getElementById("grid").dataset.slot,
  cells: Object.fromEntries([...document.querySelectorAll("#grid .uav")].map(g => [g.dataset.uav, +g.dataset.cell])),
  completed: +document.getElementById("completed").textContent,
  measured: document.querySelectorAll("#chart circle.measured").length,
  predicted: document.querySelectorAll("#chart circle.predicted").length,
  points: +(document.getElementById("chart").dataset.points || 0),
})"""


def _route_links(rec: dict) -> set[tuple[int, int]]:
    """The UAV-to-UAV transfers of one request: camera to the first layer, then each change of UAV."""
    path = [rec["source"], *rec["route"]]
    return {(a, b) for a, b in zip(path, path[1:]) if a != b}


def test_the_page_follows_a_real_swarm_in_a_browser(tmp_path):
    sync_api = _browser()
    from splitinfer.cli import build_parser
    from splitinfer.cli.options import scenario_from_args
    from splitinfer.core.channel import rate_table_bps

    out = tmp_path / "run.json"
    samples = []
    launch = None
    try:
        with sync_api.sync_playwright() as p:
            # the browser first, so that the page is open before the swarm's first slot
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1300, "height": 860})
            launch = Launch(out, cut=os.environ.get("DASHBOARD_TEST_CUT_STREAM") == "1")
            assert launch.has_url.wait(120) and launch.url, launch.stderr()
            page.goto(launch.url)
            deadline = time.monotonic() + 180
            while not launch.finished.is_set() and time.monotonic() < deadline:
                samples.append(page.evaluate(SAMPLE))
                time.sleep(0.05)
            assert launch.finished.is_set(), launch.stderr()
            time.sleep(0.5)  # the last events' render
            final = page.evaluate(SAMPLE)
            done = [s["completed"] for s in samples] + [final["completed"]]
            assert len(set(done)) >= 3 and final["completed"] == 12, \
                f"the page's completed count took only the values {sorted(set(done))} (12 requests completed)"
            page.wait_for_function("document.body.dataset.ended === 'true'", timeout=10000)
            links = page.evaluate("""() => [...document.querySelectorAll("#grid .link")].map(l => ({
                uavs: l.dataset.uavs.split(",").map(Number), fwd: l.dataset.rateFwd, back: l.dataset.rateBack}))""")
            inside = page.evaluate("""() => [...document.querySelectorAll("#grid .uav")].map(g => {
                const c = g.querySelector("circle").getBoundingClientRect();
                const r = document.querySelector(`#grid rect.cell[data-cell="${g.dataset.cell}"]`).getBoundingClientRect();
                const x = c.x + c.width / 2, y = c.y + c.height / 2;
                return [g.dataset.uav, x > r.left && x < r.right && y > r.top && y < r.bottom]; })""")
            if os.environ.get("DASHBOARD_SCREENSHOT"):
                page.screenshot(path=os.environ["DASHBOARD_SCREENSHOT"], full_page=True)
            browser.close()
        launch.proc.send_signal(signal.SIGINT)  # Ctrl-C ends the wait
        assert launch.proc.wait(30) == 0, launch.stderr()
        assert "(waiting: Ctrl-C to exit)" in launch.stderr()
    finally:
        if launch is not None:
            launch.kill()

    doc = json.loads(out.read_text())
    recs = doc["requests"]
    assert [r["status"] for r in recs] == ["completed"] * 12
    planned = {r["slot"]: {u: c for u, c in r["positions"].items()} for r in recs}
    # the completed count and the chart grew while the run went on, not only at its end
    assert done == sorted(done) and done[0] < 12, done
    assert all(s["points"] == s["completed"] == s["measured"] == s["predicted"] for s in samples + [final])
    # every slot the page drew put each UAV marker in the cell that slot's plan chose
    drawn = {int(s["slot"]): s["cells"] for s in samples + [final] if s["slot"] not in (None, "", "null")}
    assert len(drawn) >= 3, f"the page drew the plans of slots {sorted(drawn)} only"
    for slot, cells in drawn.items():
        if slot in planned:
            assert cells == {u: c for u, c in planned[slot].items()}, (slot, cells, planned[slot])
    last = max(planned)
    assert final["cells"] == planned[last] and int(final["slot"]) == last
    assert inside and all(ok for _, ok in inside), inside
    # the links of the last slot are its routes' transfers, at the channel model's rates
    expected = set().union(*(_route_links(r) for r in recs if r["slot"] == last))
    shown = set()
    for link in links:
        lo, hi = link["uavs"]
        shown |= ({(lo, hi)} if link["fwd"] else set()) | ({(hi, lo)} if link["back"] else set())
    assert shown == expected, (shown, expected)
    s = scenario_from_args(build_parser(load={"launch"}).parse_args(["launch", *ARGS]))
    rates = rate_table_bps(s.channel.channel(), s.grid.grid(), {int(u): c for u, c in planned[last].items()})
    for link in links:
        lo, hi = link["uavs"]
        for key, (a, b) in (("fwd", (lo, hi)), ("back", (hi, lo))):
            if link[key]:
                assert float(link[key]) == pytest.approx(rates[(a, b)], rel=1e-9)
