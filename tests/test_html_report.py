"""Pins `avops logs report RUN.mcap --html OUT.html`: one self-contained page that headless Chromium (driven over its
DevTools protocol) opens with no console error and no network request, every section drawn."""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import os
import re
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from logs.html import SECTIONS
from mission.cli import main
from logs.events import vehicle_colors
from run_fixture import EXPENDED_S, LOST_S, TARGET, record_run

# every element of a section, into the shadow roots Bokeh draws in: its table rows and canvases
_DOM_PROBE = """(() => {
  const walk = (node, out) => { for (const el of node.querySelectorAll('*')) {
      if (el.tagName === 'TR') out.rows += 1; if (el.tagName === 'CANVAS') out.canvases += 1;
      if (el.shadowRoot) walk(el.shadowRoot, out); } return out; };
  const out = {};
  for (const s of document.querySelectorAll('section')) out[s.id] = walk(s, {rows: 0, canvases: 0});
  out.idle = typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0 && Bokeh.documents.every(d => d.is_idle);
  return JSON.stringify(out); })()"""


def _chromium() -> str | None:
    return os.environ.get("AVOPS_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("html")
    log = record_run(tmp / "tiny.mcap")
    with pytest.raises(SystemExit) as info:
        main(["logs", "report", str(log), "--html", str(tmp / "report.html")])
    assert info.value.code == 0
    return tmp / "report.html"


def test_the_profile_stops_each_line_where_its_vehicle_ended(tmp_path: Path) -> None:
    """The page's altitude and airspeed lines end where the vehicle was expended or lost, as in the PNG: no drop to the
    terminated attacker's 0 m/s (the hand-made run's b is expended at EXPENDED_S, c lost at LOST_S)."""
    from logs.events import events_of
    from logs.html import _profile_plot
    from logs.reader import load_run

    run = load_run(record_run(tmp_path / "tiny.mcap"))
    alt, speed = _profile_plot(run, events_of(run)).children
    ends = {p: {r.glyph.line_color: (max(r.data_source.data["x"]), min(r.data_source.data["y"])) for r in p.renderers} for p in (alt, speed)}
    colors = vehicle_colors(run.vehicles)
    assert ends[speed] == {colors["a"]: (300.0, 30.0), colors["b"]: (EXPENDED_S - 1.0, 30.0), colors["c"]: (LOST_S, 30.0)}
    assert {c: x for c, (x, _) in ends[alt].items()} == {colors["a"]: 300.0, colors["b"]: EXPENDED_S, colors["c"]: LOST_S}


def test_the_lanes_have_windows_precedence_arrows_loss_replan_and_a_legend(tmp_path: Path) -> None:
    """The page's vehicle lanes are gantt.png's: bars per kind, each task's planned window, arrows classify (a) -> attack (b)
    -> verify (a) between the lanes, the loss and replan instants across them, and a legend of all of these."""
    from bokeh.models import Arrow

    from logs.events import events_of
    from logs.html import _gantt_plot
    from logs.reader import load_run
    from logs.report import build_report

    run = load_run(record_run(tmp_path / "tiny.mcap"))
    lanes = _gantt_plot(run, build_report(run), events_of(run))
    legend = {item.label.value: item.renderers for item in lanes.legend[0].items}
    assert list(legend) == ["transit (vehicle colour)", "hold", "sink loiter", "planned window [l, u], | planned", "classify", "attack",
                            "verify", "precedence (between vehicles)", "vehicle lost", "replan"]
    (arrow,) = [a for a in lanes.center if isinstance(a, Arrow)]
    links = arrow.source.data
    # lanes a, b, c from the top: a's factor at 2.5, b's at 1.5
    assert list(zip(links["x0"], links["y0"], links["x1"], links["y1"])) == [(101.0, 2.5, EXPENDED_S, 1.5), (EXPENDED_S, 1.5, 205.0, 2.5)]
    windows = legend["planned window [l, u], | planned"][0].data_source.data
    assert (list(windows["l"]), list(windows["u"])) == ([92.0, 142.0, 192.0], [110.0, 160.0, 210.0])
    (hold,) = legend["hold"]
    assert (list(hold.data_source.data["left"]), list(hold.data_source.data["right"])) == ([160.0], [180.0])
    assert list(legend["vehicle lost"][0].data_source.data["x0"]) == [LOST_S] and list(legend["replan"][0].data_source.data["x0"]) == [61.0]


def test_the_map_marks_the_sink_the_loss_and_the_hold(tmp_path: Path) -> None:
    """The page's map, as map.png: each revision's routes, the flown tracks, the sink, where c was lost and where a's hold began."""
    from logs.events import events_of
    from logs.html import _map_plot
    from logs.reader import load_run
    from logs.report import build_report

    run = load_run(record_run(tmp_path / "tiny.mcap"))
    fig = _map_plot(run, build_report(run), events_of(run))
    legend = {item.label.value: item.renderers for item in fig.legend[0].items}
    assert list(legend) == ["plan r0", "plan r1", "a", "b", "c", "sink", "lost", "hold"]
    (ring,) = legend["hold"]
    a = run.tracks["a"]
    k = a.time_s.index(160.0)  # the hold began at 160 s
    north_km = (a.lat_deg[k] - TARGET[0]) * np.pi / 180 * 6371.0088
    assert ring.data_source.data["y"][0] == pytest.approx(north_km, rel=1e-9)


def _table(text: str, css_class: str) -> list[list[str]]:
    """The cells of the page's <table class=css_class>, row by row (header cells too)."""
    table = re.search(rf'<table class="{css_class}">(.*?)</table>', text, re.S).group(1)
    return [[html.unescape(c) for c in re.findall(r"<t[dh]>(.*?)</t[dh]>", row, re.S)] for row in re.findall(r"<tr[^>]*>(.*?)</tr>", table, re.S)]


@pytest.mark.slow
def test_the_task_table_gives_times_heights_and_inside_or_not(demo_mcap: Path, tmp_path: Path) -> None:
    """The demo's page: a row per done task with its times, window and heights as the log's /tasks events say, inside or
    not worked out here (l <= executed <= u; |executed alt - planned alt| <= the recorded tolerance); the summary's counts."""
    from logs.reader import open_log

    with pytest.raises(SystemExit) as info:
        main(["logs", "report", str(demo_mcap), "--html", str(tmp_path / "demo.html")])
    assert info.value.code in (0, 1)
    text = (tmp_path / "demo.html").read_text(encoding="utf-8")
    done = [m.data for m in open_log(demo_mcap).messages() if m.topic == "/tasks" and m.data["event"] == "done"]
    header, *rows = _table(text, "tasks")
    assert header == ["target", "task", "vehicle", "planned s", "window [l, m, u] s", "executed s", "error s", "inside window",
                      "planned alt m", "executed alt m", "at its height"]
    yes = {True: "yes", False: "no"}
    want = {}
    for d in done:
        (l, m, u), t = d["planned_s"], d["executed_s"]
        want[d["target"], d["task"]] = [d["target"], d["task"], d["vehicle"], f"{d['planned_time_s']:.1f}", f"[{l:.1f}, {m:.1f}, {u:.1f}]",
                                        f"{t:.1f}", f"{t - d['planned_time_s']:.1f}", yes[l <= t <= u], f"{d['planned_alt_m']:.1f}",
                                        f"{d['alt_m']:.1f}", yes[abs(d["alt_m"] - d["planned_alt_m"]) <= d["alt_tolerance_m"]]]
    # a loaded machine may leave a task undone (exit 1): its row says "-" where a time would be
    assert {tuple(r[:2]): r for r in rows if r[5] != "-"} == want and len(rows) == 6 and done
    summary = dict(_table(text, "summary"))
    assert summary["tasks executed"] == f"{len(done)} of 6" and summary["replans"] == "0"
    assert summary["makespan planned / executed, s"].endswith(f" / {max(d['executed_s'] for d in done):.1f}")


def test_the_page_is_self_contained(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\ssrc=|<link[^>]*\shref=", text)  # BokehJS is inlined, nothing is fetched
    assert [m for m in re.findall(r'<section id="(\w+)">', text)] == [sid for sid, _ in SECTIONS]


class DevTools:
    """One page of a headless Chromium, over the DevTools protocol (websockets, 127.0.0.1)."""

    def __init__(self, binary: str, profile: Path) -> None:
        self.proc = subprocess.Popen([binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--remote-debugging-address=127.0.0.1",
                                      "--remote-debugging-port=0", f"--user-data-dir={profile}", "--window-size=1200,900", "about:blank"],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        url = None
        while url is None and time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line and self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited with {self.proc.returncode}")
            m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
            if m:
                targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/json/list", timeout=10))
                url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        from websockets.sync.client import connect

        self.stack = contextlib.ExitStack()  # websockets >= 17.1 warns of a connection not entered as a context
        self.ws = self.stack.enter_context(connect(url, max_size=None, open_timeout=10))
        self.events: list[dict] = []
        self.n = 0

    def call(self, method: str, **params: object) -> dict:
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self.n:
                assert "error" not in msg, msg
                return msg["result"]
            self.events.append(msg)

    def wait_for(self, method: str) -> None:
        while not any(e.get("method") == method for e in self.events):
            self.events.append(json.loads(self.ws.recv(timeout=30)))

    def close(self) -> None:
        self.stack.close()
        self.proc.terminate()
        self.proc.wait(timeout=20)


def test_chromium_draws_every_section_without_a_console_error(page: Path, tmp_path: Path) -> None:
    binary = _chromium()
    if binary is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("no Chromium (chromium or chromium-browser on PATH, or $AVOPS_CHROMIUM): .ci/run installs Debian's chromium")
        pytest.skip("no Chromium found (chromium or chromium-browser on PATH, or $AVOPS_CHROMIUM): apt-get install chromium")
    browser = DevTools(binary, tmp_path / "profile")
    try:
        for domain in ("Runtime", "Log", "Page", "Network"):
            browser.call(f"{domain}.enable")
        browser.call("Page.navigate", url=page.as_uri())
        browser.wait_for("Page.loadEventFired")
        drawn = {}
        for _ in range(100):  # BokehJS draws after the load event
            drawn = json.loads(browser.call("Runtime.evaluate", expression=_DOM_PROBE, returnByValue=True)["result"]["value"])
            if drawn["idle"]:
                break
            time.sleep(0.1)
        shot = base64.b64decode(browser.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"])
    finally:
        browser.close()
    assert drawn.pop("idle") is True
    assert drawn["summary"]["rows"] >= 7 and drawn["tasks"]["rows"] == 1 + 3  # the header and the three tasks
    assert all(drawn[sid]["canvases"] >= 1 for sid in ("map", "gantt", "profile")), drawn
    errors = [e["params"] for e in browser.events if e.get("method") == "Runtime.exceptionThrown"
              or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error", "assert"))
              or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]
    assert errors == []
    fetched = {e["params"]["request"]["url"].split(":", 1)[0] for e in browser.events if e.get("method") == "Network.requestWillBeSent"}
    assert fetched <= {"file", "data", "blob"}, fetched
    image = matplotlib.image.imread(io.BytesIO(shot), format="png")
    assert image.shape[0] > 1500 and image.shape[1] >= 1000  # the whole page, every section
    rgb = (image[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 100
