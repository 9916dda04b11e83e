"""End-to-end runs of `avops run` on real vehicle processes, sockets, solvers and MCAP files."""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from logs.reader import load_run
from mission.run import RunOptions, flight_limit_s, run_scenario
from mission.run_shaping import start_positions
from mission.scenario import parse_scenario, vehicle_starts
from planner.plan import FleetTask
from planner.vocabulary import Task

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

pytestmark = pytest.mark.slow


def _avops(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mission", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def _vehicle_children(pid: int) -> list[psutil.Process]:
    try:
        return [p for p in psutil.Process(pid).children(recursive=True) if "vehicle" in " ".join(p.cmdline())]
    except psutil.NoSuchProcess:
        return []


@pytest.mark.slow
def test_demo_in_wind_keeps_its_schedule(tmp_path: Path) -> None:
    """examples/demo.toml (5 m/s wind, light turbulence, uav1's 14 s departure delay flown as a detour):
    every task inside its planned [l, u], within 5 s of its planned time, precedence held. (Until 7843d6f the
    T-6 waited 22 s instead: those routes keep no schedule on their own legs and are planned again.)"""
    result = run_scenario(EXAMPLES / "demo.toml", RunOptions(out_path=tmp_path / "demo.mcap", seed=3, progress=False))
    assert result.exit_code == 0
    report = result.report
    assert report["summary"]["tasks_executed"] == report["summary"]["tasks_planned"] == 6
    assert report["summary"]["precedence_ok"] is True
    for task in report["tasks"]:
        assert task["inside_window"] is True, task
        assert abs(task["error_s"]) <= 5.0, task
    run = load_run(tmp_path / "demo.mcap")
    plan = next(p for p in run.plans if p["revision"] == 0)["plan"]
    # uav1 (vehicle 1) waits for the J3Cub's attack before its verify (16 s until the J3Cub's descent was timed at its
    # descent airspeed, 4 % faster than it cruises in light turbulence: its attack came 2 s sooner)
    assert plan["departures"][0]["delay"] > 12.0
    # it flies the delay as a dog-leg north of its line east-north-east to t1 (47.0 N, 8.0 E), not a 700 m loiter
    # circle (which would take it back west and south of its start)
    track = run.tracks["uav1"]
    first_leg = [(lat, lon) for t, lat, lon in zip(track.time_s, track.lat_deg, track.lon_deg) if t < 70.0]
    assert max(lat for lat, _ in first_leg) > 47.004
    assert min(lat for lat, _ in first_leg) > 46.989 and min(lon for _, lon in first_leg) > 7.956


def test_paper_scenario_flies_as_planned(tmp_path: Path) -> None:
    """examples/paper.toml in calm air: every task by its planned vehicle, in order, within 2 % median / 5 % max of its planned time."""
    out = tmp_path / "paper.mcap"
    result = run_scenario(EXAMPLES / "paper.toml", RunOptions(out_path=out, progress=False))
    assert result.exit_code == 0
    report = result.report
    assert report["summary"]["tasks_executed"] == report["summary"]["tasks_planned"] == 3
    assert report["summary"]["precedence_ok"] is True
    assert report["summary"]["height_separation_ok"] is True
    rel = []
    for task in report["tasks"]:
        assert task["executed_s"] is not None
        assert task["precedence_ok"] is True
        rel.append(abs(task["error_s"]) / task["planned_time_s"])
    rel.sort()
    assert rel[len(rel) // 2] <= 0.02, rel
    assert rel[-1] <= 0.05, rel
    # executed in the planned order: classify, attack, verify
    executed = sorted(report["tasks"], key=lambda t: t["executed_s"])
    assert [t["task"] for t in executed] == ["classify", "attack", "verify"]
    run = load_run(out)
    assert len(run.plans) == 1
    # the fleet's telemetry comes TELEMETRY_WALL_HZ (40) times a wall second: at speedup 20 a fix every 0.5 s of
    # mission time; the dispatcher asks each vehicle for that rate too (its own 4 Hz default read twice as much)
    for name, track in run.tracks.items():
        assert statistics.median(b - a for a, b in zip(track.time_s, track.time_s[1:])) == pytest.approx(0.5, rel=0.1), name


def test_replan_scenario_loses_a_vehicle_and_adds_a_target(tmp_path: Path) -> None:
    """examples/replan.toml: uav2 is lost, t3 appears; both replans are recorded with their reasons and every task is done."""
    out = tmp_path / "replan.mcap"
    result = run_scenario(EXAMPLES / "replan.toml", RunOptions(out_path=out, progress=False))
    run = load_run(out)
    reasons = [p["reason"] for p in run.plans]
    assert reasons[0] == "initial plan"
    assert any("uav2 lost" in r for r in reasons[1:]), reasons
    assert any("new target t3" in r for r in reasons[1:]), reasons
    tasks = {(t["target"], t["task"]): t for t in result.report["tasks"]}
    # what the run logged, to read a failure by (the mechanism is timing: a busy machine reads the fleet late)
    told = "\n".join(f"{m.get('time_s', 0.0):8.1f} {m['message']}" for m in run.logs)
    assert {t for t, _ in tasks} == {"t1", "t2", "t3"}
    assert all(t["executed_s"] is not None for t in tasks.values()), f"{tasks}\n{told}"
    assert all(t["precedence_ok"] for t in tasks.values()), f"{tasks}\n{told}"
    assert result.report["summary"]["height_separation_ok"] is True
    assert all(t["vehicle"] != "uav2" or t["executed_s"] < 60.0 for t in tasks.values()), told
    assert result.exit_code == 0, told


def test_killed_vehicle_process_is_replanned_around(tmp_path: Path) -> None:
    """A vehicle process killed with SIGKILL mid-run is declared lost and its tasks go to the others."""
    out = tmp_path / "killed.mcap"
    result = run_scenario(EXAMPLES / "paper.toml", RunOptions(out_path=out, progress=False, fail_vehicle_at_s=("uav2", 40.0)))
    run = load_run(out)
    assert len(run.plans) >= 2
    assert "uav2 lost" in run.plans[1]["reason"]
    tasks = result.report["tasks"]
    assert all(t["executed_s"] is not None for t in tasks)
    assert all(t["vehicle"] != "uav2" for t in tasks)
    assert result.report["summary"]["precedence_ok"] is True


def test_ctrl_c_stops_every_vehicle_and_leaves_a_valid_mcap(tmp_path: Path) -> None:
    """SIGINT during a run: exit 130, every vehicle process ends, and `avops logs info` reads the MCAP."""
    out = tmp_path / "interrupted.mcap"
    proc = _avops("run", str(EXAMPLES / "paper.toml"), "--out", str(out), "--speedup", "5")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_vehicle_children(proc.pid)) < 3:
        time.sleep(0.2)
    children = _vehicle_children(proc.pid)
    assert len(children) == 3
    time.sleep(16.0)  # past the mission epoch, into the flight
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    gone, alive = psutil.wait_procs(children, timeout=5)
    assert alive == []
    info = subprocess.run([sys.executable, "-m", "mission", "logs", "info", str(out)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    assert "/vehicles/uav1/fix" in info.stdout


def test_vehicles_exit_when_avops_run_is_killed(tmp_path: Path) -> None:
    """SIGKILL of `avops run`: its vehicle processes notice and exit within 5 s (no orphans), and nothing of the
    fleet is left in the temporary folder (the vehicles' stderr goes to anonymous files)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = _avops("run", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "killed.mcap"), "--speedup", "5",
                  env={**os.environ, "TMPDIR": str(tmp)})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_vehicle_children(proc.pid)) < 3:
        time.sleep(0.2)
    children = _vehicle_children(proc.pid)
    assert len(children) == 3
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    gone, alive = psutil.wait_procs(children, timeout=5)
    assert alive == [], [p.pid for p in alive]
    assert [p.name for p in tmp.iterdir() if p.name.startswith("avops-fleet")] == []


def test_bad_scenario_exits_2_without_traceback(tmp_path: Path) -> None:
    """`avops run` on a malformed scenario: exit 2, the field path named, no traceback, no MCAP written."""
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "paper.toml").read_text().replace("lat_deg = 47.0,", "lat_deg = 147.0,", 1))
    proc = subprocess.run([sys.executable, "-m", "mission", "run", str(bad), "--out", str(tmp_path / "x.mcap")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "targets[0].position.lat_deg" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_live_view_streams_a_vehicles_fixes_during_a_run(tmp_path: Path) -> None:
    """`avops run --live`: a Foxglove WebSocket client subscribes to uav1's LocationFix and receives it while the run goes on."""
    import asyncio

    from test_logs_live import SUBPROTOCOL, _free_port, _subscribe_and_receive

    port = _free_port()
    proc = _avops("run", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "live.mcap"), "--speedup", "5",
                  "--live", "--live-port", str(port))
    try:
        deadline = time.monotonic() + 90
        received: list = []
        while time.monotonic() < deadline and not received:
            try:
                channel, received = asyncio.run(_subscribe_and_receive(f"ws://127.0.0.1:{port}", SUBPROTOCOL, "/vehicles/uav1/fix", want=5))
            except (OSError, asyncio.TimeoutError, KeyError):
                time.sleep(0.5)
        assert channel["schemaName"] == "foxglove.LocationFix"
        assert len(received) >= 5
        assert all(abs(msg["latitude"] - 47.0) < 0.1 for _, _, msg in received)
        assert proc.poll() is None, "the run should still be going"
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


def test_report_flags_two_vehicles_over_a_target_at_one_height(tmp_path: Path) -> None:
    """The report's height check: two fixes over one target 10 s apart at one height are a conflict; 30 m apart they are not."""
    from logs.recorder import Recorder
    from logs.report import build_report
    from logs import topics

    def record(path: Path, second_alt_m: float) -> None:
        with Recorder(path, 1.7e9, {}) as rec:
            rec.routes(topics.routes_geojson({"uav1": [(47.0, 7.99), (47.0, 8.0)]}, {"t1": (47.0, 8.0)}))
            rec.fix("uav1", 100.0, 47.0, 8.0, 600.0)
            rec.fix("uav2", 110.0, 47.0005, 8.0, second_alt_m)
            rec.fix("uav2", 200.0, 47.0, 8.0, 600.0)  # 100 s later: no conflict

    record(tmp_path / "same.mcap", 603.0)
    record(tmp_path / "apart.mcap", 630.0)
    same = build_report(load_run(tmp_path / "same.mcap"))
    apart = build_report(load_run(tmp_path / "apart.mcap"))
    assert same.summary.height_separation_ok is False
    assert [(c.target, c.vehicles) for c in same.height_conflicts] == [("t1", ("uav1", "uav2"))]
    assert apart.summary.height_separation_ok is True and apart.height_conflicts == ()


def test_a_replan_slower_than_its_budget_is_planned_again_and_timed_from_its_start(tmp_path: Path, monkeypatch) -> None:
    """examples/replan.toml (uav2 lost at 60 s) with uav5's process killed while the first replan solves: that plan
    is for a fleet that is no more, so avops plans again without uav5, and that solve is held 9 wall seconds (180 s
    simulated at speedup 20, longer than the fleet's straight-on budget): its plan is timed again from where the
    fleet will be when the missions start (`Replanner._retimed`), and from then. t1 and t2 are flown, in order; t3
    (at 120 s) has too few vehicles left."""
    import mission.replan as replan_module
    from mission.fleet import Fleet

    fleets = []
    real_start = Fleet.start

    def start_and_keep(self):
        fleets.append(self)
        return real_start(self)

    real_solve = replan_module.solve
    calls = tmp_path / "replan-solves"  # a replan solves in a forked child: its calls are counted in a file

    def slow_replan(problem, settings, **kw):
        with calls.open("a") as f:
            f.write("x")
        n = len(calls.read_text())
        if n == 1:  # the first replan: uav5 dies meanwhile
            os.kill(fleets[0].vehicles["uav5"].pid, signal.SIGKILL)
            time.sleep(1.0)
        elif n == 2:  # the replan for the fleet without uav5 takes longer than the straight-on budget
            time.sleep(9.0)
        return real_solve(problem, settings, **kw)

    monkeypatch.setattr(Fleet, "start", start_and_keep)
    monkeypatch.setattr(replan_module, "solve", slow_replan)
    out = tmp_path / "slow.mcap"
    result = run_scenario(EXAMPLES / "replan.toml", RunOptions(out_path=out, progress=False))
    run = load_run(out)
    told = "\n".join(f"{m.get('time_s', 0.0):8.1f} {m['message']}" for m in run.logs)
    assert any("while planning: uav5 no longer flying" in p["reason"] for p in run.plans), told
    assert any("more than the" in m["message"] and "its plan is timed again from where the fleet will be" in m["message"]
               for m in run.logs), told
    late = next(p for p in run.plans if "while planning: uav5 no longer flying" in p["reason"])
    assert late["clock_s"] == pytest.approx(late["time_s"], abs=1.0), told  # timed from when its missions started
    tasks = result.report["tasks"]
    flown = [t for t in tasks if t["target"] in ("t1", "t2")]
    assert len(flown) == 6 and all(t["executed_s"] is not None and t["precedence_ok"] for t in flown), f"{tasks}\n{told}"
    assert all(t["vehicle"] not in ("uav2", "uav5") or t["executed_s"] < 60.0 for t in flown), told
    assert [t["executed_s"] for t in tasks if t["target"] == "t3"] == [None, None, None], tasks
    assert result.exit_code == 1, told


def test_reading_the_fleet_late_is_warned_once(tmp_path: Path, monkeypatch) -> None:
    """avops stalled for 1.5 wall seconds (30 s simulated at speedup 20) once after 30 s of mission: it warns once
    that it reads its vehicles late and names the speedup; the run goes on to fly every task."""
    from mission.executive import Executive

    real_step = Executive.step
    stalled = []

    def step_then_stall(self, timeout_s: float = 0.05):
        lost = real_step(self, timeout_s)
        if not stalled and self.now_s() > 30.0:
            stalled.append(self.now_s())
            time.sleep(1.5)
        return lost

    monkeypatch.setattr(Executive, "step", step_then_stall)
    out = tmp_path / "stall.mcap"
    result = run_scenario(EXAMPLES / "paper.toml", RunOptions(out_path=out, progress=False))
    warned = [m["message"] for m in load_run(out).logs if "reads its vehicles" in m["message"]]
    assert stalled
    assert len(warned) == 1, warned
    assert "speedup 20" in warned[0]
    assert all(t["executed_s"] is not None for t in result.report["tasks"])


def test_the_flight_phase_limit_follows_the_plan_flown() -> None:
    """Three makespans and two minutes of mission time over the speedup, and a minute of wall time: a replan whose
    plan ends later gets the longer limit (the run re-reads it after each replan; it kept the first plan's, and cut
    benchmarks/run.py --lose-at 0.5 short at 4 of 15 tasks)."""
    first = [FleetTask("t1", Task.CLASSIFY, "uav1", 100.0, (90.0, 100.0, 110.0))]
    later = [*first, FleetTask("t1", Task.ATTACK, "uav2", 1000.0, (980.0, 1000.0, 1020.0))]
    assert flight_limit_s(first, 10.0) == 105.0
    assert flight_limit_s(later, 10.0) == (3 * 1020.0 + 120.0) / 10.0 + 60.0 == 378.0
    assert flight_limit_s([], 30.0) == 70.0  # no plan: a minute of makespan


def test_a_simulated_vehicle_on_the_ground_starts_where_its_takeoff_ends() -> None:
    """`avops vehicle` cannot take off: the demo's uav1 put on the ground at 480 m starts at 480 + 100 m (the
    takeoff's end, where its mission clock and its table row start; it used to start flying at 480 m, 100 m under
    its row); an autopilot's mission starts from its home, an airborne vehicle where it is."""
    text = (EXAMPLES / "demo.toml").read_text()
    text = text.replace("alt_m = 650}\nheading_deg = 70\n", "alt_m = 480}\nheading_deg = 70\non_ground = true\n")
    text = text.replace("alt_m = 650}\nheading_deg = 20\n",
                        "alt_m = 480}\nheading_deg = 20\non_ground = true\nautopilot = \"udp:127.0.0.1:14550\"\n")
    sc = parse_scenario(text)
    positions = start_positions(sc)
    assert positions["uav1"] == (46.989224, 7.956765, 580.0)
    assert positions["uav2"] == (46.966188, 7.982024, 480.0)
    assert positions["cub"] == (47.012589, 7.968110, 650.0)
    rows = {s.name: s.position for s in vehicle_starts(sc)}
    assert rows["uav1"].alt_m == positions["uav1"][2] and rows["cub"].alt_m == positions["cub"][2]
