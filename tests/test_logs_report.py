"""`avops logs report|plot|export` on recorded synthetic runs: exact task rows, exit codes, pictures, exports."""

from __future__ import annotations

import csv
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from tests.plans import flat_table, named_plan
from dynamics.geodesy import great_circle_m
from logs import topics
from logs.topics import TaskEvent
from logs.plot import plot_run
from logs.reader import load_run
from logs.recorder import Recorder
from logs.report import build_report, format_report
from logs.synthetic import SyntheticRun, make_run
from planner import Problem

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, timeout=120, cwd=ROOT)


def _record(path: Path, run: SyntheticRun, skip: set[tuple[str, str]] = frozenset()) -> Path:
    with Recorder(path, run.start_unix_s, {"avops_version": "0.1.0"}) as rec:
        for call in run.calls:
            if call.method == "task" and (call.args[0].target, call.args[0].task.label) in skip and call.args[0].event is topics.TaskEventKind.DONE:
                continue
            getattr(rec, call.method)(*call.args, **call.kwargs)
    return path


@pytest.fixture(scope="module")
def synthetic() -> SyntheticRun:
    """Four vehicles, two targets, fixes at 1 Hz and thin MAVLink traffic."""
    return make_run(4, 2, seed=11, rate_hz=1.0, mavlink_rate_scale=0.05)


@pytest.fixture(scope="module")
def recorded(synthetic: SyntheticRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("report") / "run.mcap", synthetic)


def test_report_json_gives_every_planned_task_its_triangle_and_executed_time(synthetic: SyntheticRun, recorded: Path) -> None:
    """`report --json` has the issue's form, every plan task with its planned triangle and executed time; exit 0."""
    result = _cli("logs", "report", str(recorded), "--json")
    assert result.returncode == 0, result.stderr
    body = json.loads(result.stdout)
    assert set(body) == {"tasks", "vehicles", "summary"}
    rows = {(t["target"], t["task"]): t for t in body["tasks"]}
    assert len(rows) == len(synthetic.plan.plan.tasks) == 6
    for expected in synthetic.expected:
        row = rows[(expected.target, expected.task)]
        assert set(row) == {"target", "task", "vehicle", "planned_time_s", "planned_s", "executed_s", "error_s", "inside_window", "precedence_ok",
                            "planned_alt_m", "executed_alt_m", "alt_error_m", "alt_tolerance_m", "inside_height", "leg_start_alt_m",
                            "turnaround", "plan_revision", "excused", "endurance_end_s", "over_endurance",
                            "ground_alt_m", "below_ground"}
        assert row["vehicle"] == expected.vehicle
        assert row["planned_time_s"] == expected.planned_time_s
        assert row["planned_s"] == list(expected.planned_s)
        assert row["executed_s"] == expected.executed_s
        assert row["error_s"] == pytest.approx(expected.executed_s - expected.planned_time_s, abs=1e-12)
        assert row["inside_window"] is (expected.planned_s[0] <= expected.executed_s <= expected.planned_s[2])
        assert row["precedence_ok"] is True
    summary = body["summary"]
    assert set(summary) == {"tasks_planned", "tasks_executed", "makespan_planned_s", "makespan_executed_s", "coverage", "median_abs_error_rel", "precedence_ok", "replans", "height_separation_ok",
                            "height_coverage", "coverage_both", "outside_window", "outside_height", "tasks_excused", "over_endurance",
                            "below_ground"}
    assert summary["tasks_planned"] == summary["tasks_executed"] == 6
    assert summary["makespan_planned_s"] == max(e.planned_time_s for e in synthetic.expected)
    assert summary["makespan_executed_s"] == max(e.executed_s for e in synthetic.expected)
    assert summary["median_abs_error_rel"] == pytest.approx(statistics.median(abs(e.executed_s - e.planned_time_s) / e.planned_time_s for e in synthetic.expected))
    assert summary["replans"] == 0 and summary["precedence_ok"] is True
    vehicles = {v["name"]: v for v in body["vehicles"]}
    assert sorted(vehicles) == ["uav1", "uav2", "uav3", "uav4"]
    assert vehicles["uav1"]["end"] == "attack" and vehicles["uav4"]["end"] == "sink"
    # planned distance: the /routes LineString along great circles
    line = next(f for f in synthetic.routes["features"] if f["properties"].get("vehicle") == "uav1")["geometry"]["coordinates"]
    assert vehicles["uav1"]["planned_distance_m"] == pytest.approx(sum(great_circle_m(a[1], a[0], b[1], b[0]) for a, b in zip(line, line[1:])))
    assert vehicles["uav1"]["flown_distance_m"] > 0.9 * vehicles["uav1"]["planned_distance_m"]


def test_report_text_and_exit_1_when_a_task_was_never_executed(synthetic: SyntheticRun, tmp_path: Path) -> None:
    """A plan task without a done event is listed as never executed, null in JSON, and the exit code is 1."""
    path = _record(tmp_path / "missing.mcap", synthetic, skip={("t2", "verify")})
    result = _cli("logs", "report", str(path), "--json")
    assert result.returncode == 1
    body = json.loads(result.stdout)
    row = next(t for t in body["tasks"] if (t["target"], t["task"]) == ("t2", "verify"))
    assert row["executed_s"] is None and row["error_s"] is None and row["inside_window"] is None
    assert body["summary"]["tasks_executed"] == 5
    assert "TasksNotExecutedError:" in result.stderr and "t2 verify (uav4)" in result.stderr and "Traceback" not in result.stderr
    text = _cli("logs", "report", str(path))
    assert text.returncode == 1
    assert "never" in text.stdout and "5/6 tasks executed" in text.stdout


def _plan(tasks: list[tuple[int, str, int, float]]) -> dict:
    return {
        "status": "optimal", "makespan": max(t[3] for t in tasks),
        "tasks": [{"target": j, "task": task, "vehicle": k, "time": t, "time_fuzzy": [t - 1, t, t + 2]} for j, task, k, t in tasks],
        "routes": [{"vehicle": k, "visits": [], "end": "sink"} for k in sorted({t[2] for t in tasks})],
    }


def test_replan_precedence_and_separation_are_checked_from_the_events(tmp_path: Path) -> None:
    """A replan's schedule (shifted by its clock, renumbered) replaces the old one; a verify started within the separation breaks precedence."""
    path = tmp_path / "replan.mcap"
    with Recorder(path, 1_797_000_000.0) as rec:
        rec.table(flat_table(1, 3, 10.0))
        rec.plan(named_plan(_plan([(1, "classify", 1, 100.0), (1, "attack", 1, 150.0), (1, "verify", 2, 200.0)]), ["a", "b", "c"], ["x"]), 0.0, "initial")
        done = {"event": "done", "target": "x", "precedence_ok": True, "separation_ok": True}
        rec.task(TaskEvent.from_json({**done, "time_s": 101.0, "task": "classify", "vehicle": "a", "executed_s": 101.0}))
        # a's own turnaround (classify -> attack) carries no separation: 4 s is fine
        rec.task(TaskEvent.from_json({**done, "time_s": 105.0, "task": "attack", "vehicle": "a", "executed_s": 105.0}))
        # vehicle b is lost: the replan at 160 s gives the verify to c (plan vehicle 1 = c, time 0 = 160 s)
        rec.plan(named_plan(_plan([(1, "verify", 1, 45.0)]), ["c"], ["x"], 160.0), 160.0, "lost vehicle b")
        # c starts verifying 5 s after the attack: the separation between vehicles is 10 s
        rec.task(TaskEvent.from_json({"event": "start", "time_s": 110.0, "target": "x", "task": "verify", "vehicle": "c"}))
        rec.task(TaskEvent.from_json({**done, "time_s": 206.0, "task": "verify", "vehicle": "c", "executed_s": 206.0}))
    report = build_report(load_run(path))
    rows = {r.task: r for r in report.tasks}
    assert rows["verify"].vehicle == "c" and rows["verify"].planned_time_s == 205.0
    assert rows["verify"].planned_s == (204.0, 205.0, 207.0) and rows["verify"].inside_window is True
    assert rows["attack"].precedence_ok is True  # same vehicle: 105 >= 101
    assert rows["verify"].precedence_ok is False  # started at 110 < 105 + 10
    assert report.summary.precedence_ok is False and report.summary.replans == 1
    assert report.summary.makespan_planned_s == 205.0 and report.summary.makespan_executed_s == 206.0
    assert rows["attack"].inside_window is False  # 105 s is early for its window [149, 150, 152]
    assert report.summary.coverage == pytest.approx(2 / 3)


def test_precedence_is_judged_by_the_executed_times_not_by_the_order_events_were_read(tmp_path: Path) -> None:
    """A busy machine read the verify (executed 237.7 s) before the attack (214.4 s): the verify's event said its
    predecessor was not done, but 237.7 >= 214.4 + 14.6 holds the order and the separation. 225 s would not."""
    for verify_s, held in ((237.7, True), (225.0, False)):
        path = tmp_path / f"order-{verify_s}.mcap"
        with Recorder(path, 1_797_000_000.0) as rec:
            rec.table(flat_table(1, 2, 14.6))
            rec.plan(named_plan(_plan([(1, "classify", 1, 140.0), (1, "attack", 1, 210.0), (1, "verify", 2, 230.0)]), ["a", "b"], ["x"]), 0.0, "initial")
            base = {"event": "done", "target": "x", "separation_ok": True}
            rec.task(TaskEvent.from_json({**base, "time_s": 139.5, "task": "classify", "vehicle": "a", "executed_s": 139.5, "precedence_ok": True}))
            rec.task(TaskEvent.from_json({**base, "time_s": 250.0, "task": "verify", "vehicle": "b", "executed_s": verify_s,
                      "precedence_ok": False, "separation_ok": False}))
            rec.task(TaskEvent.from_json({**base, "time_s": 251.0, "task": "attack", "vehicle": "a", "executed_s": 214.4, "precedence_ok": True}))
        rows = {r.task: r for r in build_report(load_run(path)).tasks}
        assert rows["verify"].precedence_ok is held and rows["attack"].precedence_ok is True


def test_a_task_done_after_its_vehicles_endurance_is_off_plan(tmp_path: Path) -> None:
    """The first table's endurance (a: 150 s, b unlimited) on the mission clock: a's attack done at 160.5 s is
    10.5 s past it, off plan even inside its window; b's verify at 400 s is not; a table without vehicle names
    judges nothing."""
    for named in (True, False):
        path = tmp_path / f"endurance-{named}.mcap"
        table = {"targets": 1, "vehicles": 2, "separation": 1.0, "endurance": [150.0, 1.0e6],
                 "flight_time": [[1.0], [1.0], [1.0]], **({"meta": {"vehicles": ["a", "b"]}} if named else {})}
        with Recorder(path, 1_797_000_000.0) as rec:
            rec.table(Problem.from_table(table))
            rec.plan(named_plan(_plan([(1, "classify", 1, 100.0), (1, "attack", 1, 160.0), (1, "verify", 2, 400.0)]),
                                ["a", "b"], ["x"]), 0.0, "initial")
            done = {"event": "done", "target": "x", "precedence_ok": True, "separation_ok": True}
            for task, vehicle, t in (("classify", "a", 100.0), ("attack", "a", 160.5), ("verify", "b", 400.0)):
                rec.task(TaskEvent.from_json({**done, "time_s": t, "task": task, "vehicle": vehicle, "executed_s": t}))
        report = build_report(load_run(path))
        rows = {r.task: r for r in report.tasks}
        assert rows["attack"].inside_window is True
        assert [rows[k].over_endurance for k in ("classify", "attack", "verify")] == [False, named, False]
        assert rows["attack"].on_plan is not named and report.summary.over_endurance == int(named)
        assert rows["attack"].to_json()["endurance_end_s"] == (150.0 if named else None)
        text = format_report(report)
        assert ("x attack (a): 10.5 s after its vehicle's endurance (150.0 s)" in text) is named
        assert ("1 done after their vehicle's endurance" in text) is named


def test_a_task_done_below_its_targets_ground_is_off_its_height(tmp_path: Path) -> None:
    """x stands at 1366.3 m (the table's meta), its attack item at 1396.3 m with a tolerance of 100 m: done at
    1342.4 m, 54 m low, is within the tolerance but 24 m through the ground (the simulation has no terrain), so off
    its height; at 1370.0 m it is at its height. A table without target positions judges the ground not at all."""
    for alt_m, meta, below in ((1342.4, True, True), (1370.0, True, False), (1342.4, False, False)):
        path = tmp_path / f"ground-{alt_m}-{meta}.mcap"
        targets = [{"name": "x", "position": {"lat_deg": -27.9, "lon_deg": -127.7, "alt_m": 1366.3}}]
        table = {"targets": 1, "vehicles": 2, "separation": 1.0, "flight_time": [[1.0], [1.0], [1.0]],
                 **({"meta": {"vehicles": ["a", "b"], "targets": targets}} if meta else {})}
        with Recorder(path, 1_797_000_000.0) as rec:
            rec.table(Problem.from_table(table))
            rec.plan(named_plan(_plan([(1, "classify", 1, 100.0), (1, "attack", 1, 160.0), (1, "verify", 2, 400.0)]),
                                ["a", "b"], ["x"]), 0.0, "initial")
            done = {"event": "done", "target": "x", "precedence_ok": True, "separation_ok": True, "alt_tolerance_m": 100.0}
            for task, vehicle, t, planned_alt_m, flown_alt_m in (("classify", "a", 100.0, 1566.3, 1560.0),
                                                                 ("attack", "a", 160.0, 1396.3, alt_m),
                                                                 ("verify", "b", 400.0, 1566.3, 1570.0)):
                rec.task(TaskEvent.from_json({**done, "time_s": t, "task": task, "vehicle": vehicle, "executed_s": t,
                                              "planned_alt_m": planned_alt_m, "alt_m": flown_alt_m}))
        report = build_report(load_run(path))
        rows = {r.task: r for r in report.tasks}
        assert [rows[k].below_ground for k in ("classify", "attack", "verify")] == [False, below, False]
        assert rows["attack"].inside_height is not below and rows["attack"].on_plan is not below
        assert report.summary.below_ground == int(below) and report.summary.outside_height == int(below)
        assert rows["attack"].to_json()["ground_alt_m"] == (1366.3 if meta else None)
        text = format_report(report)
        assert ("x attack (a): 24 m below its target's ground (1366 m)" in text) is below
        assert "below its height" not in text  # 54 m low is within the tolerance: the ground is what it broke


def test_plot_writes_three_nontrivial_pngs_and_the_map_covers_every_position(synthetic: SyntheticRun, recorded: Path, tmp_path: Path) -> None:
    """map.png, gantt.png and altitude_airspeed.png are real pictures; the map's limits hold every fix and target."""
    run = load_run(recorded)
    plots = plot_run(run, tmp_path / "plots")
    for path in plots.paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 20_000
        image = matplotlib.image.imread(path)
        assert image.shape[0] >= 300 and image.shape[1] >= 500
        # not a blank canvas: many distinct colours and a fair share of non-white pixels
        rgb = (image[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
        assert len(np.unique(rgb, axis=0)) > 50
        assert np.mean(np.any(rgb < 200, axis=1)) > 0.01
    extent = plots.map_extent
    for track in run.tracks.values():
        assert all(extent.covers(lat, lon) for lat, lon in zip(track.lat_deg, track.lon_deg))
    assert all(extent.covers(lat, lon) for lat, lon in synthetic.targets.values())
    # equal metres per degree on both axes within the picture: the limits are not absurdly wide either
    span_lat = max(max(t.lat_deg) for t in run.tracks.values()) - min(min(t.lat_deg) for t in run.tracks.values())
    assert extent.lat_max_deg - extent.lat_min_deg < 3 * span_lat
    result = _cli("logs", "plot", str(recorded), "--out", str(tmp_path / "cli"))
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (tmp_path / "cli").iterdir()) == ["altitude_airspeed.png", "gantt.png", "map.png"]


def test_export_csv_and_jsonl(recorded: Path, tmp_path: Path) -> None:
    """export writes one row/line per message of the topic (or glob) with dotted fields; unknown topics exit 2."""
    run = load_run(recorded)
    out = tmp_path / "fix.csv"
    result = _cli("logs", "export", str(recorded), "--topic", "/vehicles/uav1/fix", "--format", "csv", "--out", str(out))
    assert result.returncode == 0, result.stderr
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(run.tracks["uav1"].time_s)
    assert [float(r["latitude"]) for r in rows] == list(run.tracks["uav1"].lat_deg)
    assert {"timestamp.sec", "timestamp.nsec", "log_time_ns", "publish_time_ns"} <= set(rows[0])
    out = tmp_path / "states.jsonl"
    result = _cli("logs", "export", str(recorded), "--topic", "/vehicles/*/state", "--format", "jsonl", "--out", str(out))
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == sum(len(s) for s in run.states.values())
    assert {line["topic"] for line in lines} == {topics.state_topic(v) for v in run.states}
    assert all(math.isfinite(line["message"]["airspeed_m_s"]) for line in lines)
    bad = _cli("logs", "export", str(recorded), "--topic", "/nope", "--format", "csv", "--out", str(tmp_path / "x.csv"))
    assert bad.returncode == 2
    assert "TopicError:" in bad.stderr and "found '/nope'" in bad.stderr and "/vehicles/uav1/fix" in bad.stderr
