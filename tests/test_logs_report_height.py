"""The report judges height as well as time, from what /tasks recorded: off-height, inside, old logs, losses."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics.geodesy import GeoPoint
from dynamics.task_geometry import ACCEPTANCE_RADIUS_M, Task, TaskHeights
from logs import topics
from logs.topics import TaskEvent
from logs.reader import load_run
from logs.recorder import Recorder
from logs.report import build_report, format_report
from logs.synthetic import make_run
from tests.plans import fleet_plan, flat_table, named_plan, scenario_of
from mission.executive import task_record
from mission.items import AltFrame, MavCmd, MissionOptions, build_missions
from mission.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission", *args], check=False, capture_output=True, text=True, timeout=300, cwd=ROOT)


def _plan(tasks: list[tuple[int, str, int, float]], routes: dict[int, list[tuple[int, str]]]) -> dict:
    return {
        "status": "optimal", "makespan": max(t[3] for t in tasks),
        "tasks": [{"target": j, "task": task, "vehicle": k, "time": t, "time_fuzzy": [t - 5, t, t + 5]} for j, task, k, t in tasks],
        "routes": [{"vehicle": k, "visits": [{"target": j, "task": task, "time": 0.0} for j, task in visits],
                    "end": "attack" if visits and visits[-1][1] == "attack" else "sink"} for k, visits in routes.items()],
    }


DONE = {"event": "done", "target": "x", "precedence_ok": True, "separation_ok": True, "lat_deg": 47.0, "lon_deg": 8.0}


def _height_run(path: Path) -> Path:
    """Vehicle a classifies x 125 m above its classify height (tolerance 15 m, calm) and attacks it 3 m low;
    c verifies it from a log that records no task altitude (as logs before it did)."""
    with Recorder(path, 1_797_000_000.0) as rec:
        rec.table(flat_table(1, 2, 5.0))
        rec.plan(named_plan(_plan([(1, "classify", 1, 100.0), (1, "attack", 1, 150.0), (1, "verify", 2, 200.0)],
                                  {1: [(1, "classify"), (1, "attack")], 2: [(1, "verify")]}), ["a", "c"], ["x"]),
                 0.0, "initial")
        rec.task(TaskEvent.from_json({**DONE, "time_s": 101.0, "task": "classify", "vehicle": "a", "executed_s": 101.0, "alt_m": 1225.0,
                  "planned_alt_m": 1100.0, "acceptance_radius_m": 50.0, "alt_tolerance_m": 15.0, "leg_start_alt_m": 1500.0}))
        rec.task(TaskEvent.from_json({**DONE, "time_s": 151.0, "task": "attack", "vehicle": "a", "executed_s": 151.0, "alt_m": 927.0,
                  "planned_alt_m": 930.0, "acceptance_radius_m": 50.0, "alt_tolerance_m": 15.0, "leg_start_alt_m": 1100.0}))
        rec.task(TaskEvent.from_json({**DONE, "time_s": 199.0, "task": "verify", "vehicle": "c", "executed_s": 199.0, "alt_m": 1130.0}))
    return path


def test_an_off_height_pass_is_reported_off_height_and_an_in_height_one_inside(tmp_path: Path) -> None:
    """Rows and summary judge height from the recorded values; the text shows the off-height pass by name."""
    path = _height_run(tmp_path / "height.mcap")
    result = _cli("logs", "report", str(path), "--json")
    assert result.returncode == 0, result.stderr
    body = json.loads(result.stdout)
    rows = {t["task"]: t for t in body["tasks"]}
    classify, attack, verify = rows["classify"], rows["attack"], rows["verify"]
    assert classify["inside_window"] is True and classify["inside_height"] is False
    assert (classify["planned_alt_m"], classify["executed_alt_m"], classify["alt_error_m"], classify["alt_tolerance_m"]) == (1100.0, 1225.0, 125.0, 15.0)
    assert classify["leg_start_alt_m"] == 1500.0 and classify["turnaround"] is False
    assert attack["inside_height"] is True and attack["alt_error_m"] == -3.0 and attack["turnaround"] is True
    assert attack["leg_start_alt_m"] == 1100.0
    # no recorded task altitude: unknown, never counted as inside or outside
    assert verify["planned_alt_m"] is None and verify["executed_alt_m"] == 1130.0
    assert verify["alt_error_m"] is None and verify["inside_height"] is None and verify["turnaround"] is False
    summary = body["summary"]
    assert summary["coverage"] == 1.0
    assert summary["height_coverage"] == 0.5 and summary["coverage_both"] == 0.5
    assert (summary["outside_window"], summary["outside_height"], summary["tasks_excused"]) == (0, 1, 0)

    text = format_report(build_report(load_run(path)))
    classify_line = next(line for line in text.splitlines() if line.startswith("x") and " classify " in line)
    assert "OFF HEIGHT" in classify_line and "+125.0 (±15)" in classify_line
    attack_line = next(line for line in text.splitlines() if line.startswith("x") and " attack " in line)
    assert "OFF HEIGHT" not in attack_line and "-3.0 (±15)" in attack_line
    assert "at their height 50 %, both 50 %" in text
    assert "precedence and separation held, but 0 of 3 executed tasks outside their window and 1 off their height;" in text
    assert "\nOff plan:\n" in text
    assert "x classify (a): 125 m above its height (tolerance 15 m)" in text


def test_a_log_without_task_altitudes_still_reports_with_heights_unknown(tmp_path: Path) -> None:
    """A log written before /tasks carried altitudes: every height field null, coverage by time as before, exit 0."""
    run = make_run(3, 1, seed=4, rate_hz=1.0, mavlink=False)
    path = tmp_path / "old.mcap"
    with Recorder(path, run.start_unix_s, {"avops_version": "0.1.0"}) as rec:
        run.replay(rec)
    result = _cli("logs", "report", str(path), "--json")
    assert result.returncode == 0, result.stderr
    body = json.loads(result.stdout)
    assert len(body["tasks"]) == 3
    for row in body["tasks"]:
        assert row["executed_s"] is not None
        assert row["planned_alt_m"] is None and row["alt_error_m"] is None and row["inside_height"] is None
    summary = body["summary"]
    assert summary["height_coverage"] is None and summary["coverage_both"] is None and summary["outside_height"] == 0
    assert summary["coverage"] == sum(r["inside_window"] for r in body["tasks"]) / 3
    text = _cli("logs", "report", str(path))
    assert text.returncode == 0
    assert "at their height - %, both - %" in text.stdout and "Heights not judged" in text.stdout


def test_a_task_flown_under_a_plan_a_loss_overtook_is_excused_and_others_are_not(tmp_path: Path) -> None:
    """b's last fix is at 60 s and the replan at 70 s names only a and c: a task of the first plan done late
    after 60 s is excused, one done late before it is not, and the replanned task is judged by its new plan."""
    path = tmp_path / "loss.mcap"
    with Recorder(path, 1_797_000_000.0) as rec:
        rec.table(flat_table(2, 3, 5.0))
        rec.plan(named_plan(_plan([(1, "classify", 1, 40.0), (2, "classify", 3, 62.0), (1, "attack", 2, 100.0)],
                                  {1: [(1, "classify")], 2: [(1, "attack")], 3: [(2, "classify")]}), ["a", "b", "c"], ["x", "y"]),
                 0.0, "initial")
        for t in range(0, 61, 10):
            rec.fix("b", float(t), 47.0, 8.0 + t * 1e-4, 1000.0)
        rec.task(TaskEvent.from_json({**DONE, "time_s": 50.0, "task": "classify", "vehicle": "a", "executed_s": 50.0}))  # 5 s late, before the loss
        rec.task(TaskEvent.from_json({**DONE, "target": "y", "time_s": 75.0, "task": "classify", "vehicle": "c", "executed_s": 75.0}))  # late, after it
        rec.plan(named_plan(_plan([(1, "attack", 1, 30.0)], {1: [(1, "attack")]}), ["a", "c"], ["x"], 70.0), 70.0, "replan: b lost (scenario event)")
        rec.task(TaskEvent.from_json({**DONE, "time_s": 120.0, "task": "attack", "vehicle": "a", "executed_s": 120.0}))
    report = build_report(load_run(path))
    rows = {(r.target, r.task): r for r in report.tasks}
    assert rows[("x", "classify")].inside_window is False and rows[("x", "classify")].excused is None
    assert rows[("y", "classify")].inside_window is False
    assert rows[("y", "classify")].excused == "planned before b was lost at 60.0 s"
    attack = rows[("x", "attack")]
    assert attack.plan_revision == 1 and attack.planned_s == (95.0, 100.0, 105.0) and attack.inside_window is False
    assert attack.excused is None  # planned after the loss: the new plan had to hold
    assert report.summary.tasks_excused == 1 and report.summary.outside_window == 3
    assert "[planned before b was lost at 60.0 s]" in format_report(report)


def _scenario(start_alt_m: float) -> Scenario:
    return scenario_of({
        "vehicles": [{"name": "a", "aircraft": "c172p", "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": start_alt_m}},
                     {"name": "b", "aircraft": "c172p", "position": {"lat_deg": 46.96, "lon_deg": 7.98, "alt_m": 1500.0}}],
        "targets": [{"name": "x", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 900.0}}],
        "tasks": {},
    })


@pytest.mark.parametrize("frame", [AltFrame.AMSL, AltFrame.RELATIVE])
def test_task_events_record_the_mission_items_altitude_amsl_radius_and_leg_start(frame: AltFrame) -> None:
    """What the executive records comes from the mission as built: the task item's altitude in AMSL whatever
    its frame, its acceptance radius, the tolerance given, and the altitude the leg starts from."""
    plan = {"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 50.0}, {"target": 1, "task": "attack", "time": 90.0}], "end": "attack"},
                       {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 120.0}], "end": "sink"}],
             "departures": []}
    missions = build_missions(fleet_plan(plan, _scenario(1400.0)), _scenario(1400.0), MissionOptions(frame=frame))
    heights, target = TaskHeights(), GeoPoint(47.0, 8.0, 900.0)
    keys = ("planned_alt_m", "acceptance_radius_m", "alt_tolerance_m", "leg_start_alt_m")
    seen = {}
    for name, mission in missions.items():
        for seq, role in mission.task_seqs().items():
            record = task_record(mission, seq, 40.0)
            seen[(name, role.task.label)] = {k: record[k] for k in keys}
            if mission.items[seq].command == MavCmd.NAV_WAYPOINT:
                assert mission.items[seq].param2 == record["acceptance_radius_m"]
        assert task_record(mission, 0, 40.0) == {}  # the home item is no task
    assert seen[("a", "classify")] == {"planned_alt_m": heights.alt_m(target, Task.CLASSIFY, 1), "acceptance_radius_m": ACCEPTANCE_RADIUS_M,
                                       "alt_tolerance_m": 40.0, "leg_start_alt_m": 1400.0}
    assert seen[("a", "attack")]["planned_alt_m"] == heights.alt_m(target, Task.ATTACK, 1) == 930.0
    assert seen[("a", "attack")]["leg_start_alt_m"] == heights.alt_m(target, Task.CLASSIFY, 1) == 1100.0
    assert seen[("b", "verify")] == {"planned_alt_m": heights.alt_m(target, Task.VERIFY, 2), "acceptance_radius_m": ACCEPTANCE_RADIUS_M,
                                     "alt_tolerance_m": 40.0, "leg_start_alt_m": 1500.0}


@pytest.mark.slow
def test_avops_run_records_each_task_altitude_and_the_report_judges_it(tmp_path: Path) -> None:
    """`avops run examples/paper.toml`: every done event carries the task item's altitude, the calm-air tolerance
    and its leg's start; the report's height verdict is |executed - planned| <= tolerance on those values."""
    out = tmp_path / "paper.mcap"
    result = _cli("run", "examples/paper.toml", "--out", str(out), "--speedup", "20", "--json")
    assert result.returncode == 0, result.stderr[-2000:]
    run = load_run(out)
    done = {(e["target"], e["task"]): e for e in run.tasks if e["event"] == "done"}
    assert len(done) == 3
    heights, target = TaskHeights(), GeoPoint(47.0, 8.0, 400.0)
    slots = {"uav1": 1, "uav2": 2, "uav3": 3}
    for (_, task), event in done.items():
        assert event["planned_alt_m"] == heights.alt_m(target, Task.from_label(task), slots[event["vehicle"]])
        assert event["alt_tolerance_m"] == 15.0 and event["acceptance_radius_m"] == 50.0
        assert event["leg_start_alt_m"] == 600.0  # each vehicle's one task, from its start
    body = json.loads(result.stdout)
    for row in body["tasks"]:
        event = done[(row["target"], row["task"])]
        assert row["executed_alt_m"] == event["alt_m"] and row["planned_alt_m"] == event["planned_alt_m"]
        assert row["inside_height"] is (abs(event["alt_m"] - event["planned_alt_m"]) <= 15.0)
    judged = [r for r in body["tasks"] if r["inside_height"] is not None]
    assert body["summary"]["height_coverage"] == sum(r["inside_height"] for r in judged) / len(judged)


def test_task_bands_keep_every_other_vehicle_a_step_away_at_one_target() -> None:
    """Brute force over configured heights and fleets of 1-12: two vehicles' task heights over one target differ by
    at least a step unless both fly one band (one height above the target, so their slots part them); a fleet of
    up to 5 with the defaults keeps the configured heights, and one vehicle is never raised."""
    target = GeoPoint(47.0, 8.0, 500.0)
    for config in ((200.0, 30.0, 200.0), (200.0, 60.0, 200.0), (150.0, 60.0, 240.0), (100.0, 100.0, 90.0)):
        for slots in range(1, 13):
            heights = TaskHeights(*config, altitude_step_m=30.0, slots=slots)
            for a in Task:
                for b in Task:
                    for j in range(1, slots + 1):
                        for k in range(1, slots + 1):
                            gap = abs(heights.alt_m(target, a, j) - heights.alt_m(target, b, k))
                            if j != k:
                                assert gap >= 30.0 - 1e-9 or heights.agl_m(a) == heights.agl_m(b), (config, slots, a, b, j, k)
            if slots == 1:
                assert [heights.agl_m(t) for t in Task] == list(config)
    assert [TaskHeights(slots=n).agl_m(t) for n in (5, 6, 10) for t in Task] == [200.0, 30.0, 200.0, 210.0, 30.0, 210.0,
                                                                                 330.0, 30.0, 330.0]
    # examples/replan.toml's five vehicles: attack 60 + 4 steps = 180 m, so classify and verify from 210 m
    assert TaskHeights(200.0, 60.0, 200.0, 30.0, slots=5).agl_m(Task.VERIFY) == 210.0


def test_an_expended_attackers_last_fixes_share_no_height(tmp_path: Path) -> None:
    """An attacker terminated over t1 at 600 m goes on reporting that point; a verifier over t1 at 602 m 20 s
    later shares no height with it. Before its termination the same pair is a conflict."""
    def record(path: Path, terminated_at_s: float) -> None:
        with Recorder(path, 1.7e9, {}) as rec:
            rec.routes(topics.routes_geojson({"a": [(47.0, 7.99), (47.0, 8.0)]}, {"t1": (47.0, 8.0)}))
            for t in (100.0, 105.0, 110.0, 115.0, 120.0):
                rec.fix("a", t, 47.0, 8.0, 600.0)
                rec.state("a", t, {"terminated": t >= terminated_at_s})
            rec.fix("v", 120.0, 47.0003, 8.0, 602.0)

    record(tmp_path / "ended.mcap", 100.0)
    record(tmp_path / "flying.mcap", 200.0)
    assert build_report(load_run(tmp_path / "ended.mcap")).height_conflicts == ()
    flying = build_report(load_run(tmp_path / "flying.mcap"))
    assert [(c.target, c.vehicles) for c in flying.height_conflicts] == [("t1", ("a", "v"))]
