"""No silent success: an outcome that is not what was asked (a task dropped because nobody can reach its target, a
damaged log) changes the exit code and is said on stderr and in the report."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from pathlib import Path

import pytest

from logs.reader import load_run
from logs.recorder import Recorder
from logs.report import build_report, format_report
from logs.synthetic import make_run
from logs.topics import TaskEvent, TaskEventKind
from mission.cli import main
from planner.vocabulary import Task

ROOT = Path(__file__).resolve().parents[1]


def _dropped(target: str, task: str, time_s: float) -> TaskEvent:
    """The /tasks event the executive records for a task no plan could take (mission.executive.Executive.drop)."""
    return TaskEvent(time_s, TaskEventKind.DROPPED, target, Task.from_label(task), "",
                     note="no plan exists for it with the vehicles left")


def test_a_new_target_nobody_can_reach_is_reported_never_executed(tmp_path: Path) -> None:
    """A run whose 6 planned tasks were done but whose new target t9 was dropped (three `dropped` events, in no plan):
    the report lists t9's three tasks as never executed, the summary says 6/9, and `logs report` exits 1 naming them."""
    run = make_run(3, 2, mavlink=False, rate_hz=1.0)
    path = tmp_path / "run.mcap"
    with Recorder(path, run.start_unix_s) as rec:
        run.replay(rec)
        for task in ("classify", "attack", "verify"):
            rec.task(_dropped("t9", task, 100.0))
    report = build_report(load_run(path))
    never = [(t.target, t.task) for t in report.not_executed]
    assert never == [("t9", "classify"), ("t9", "attack"), ("t9", "verify")]
    assert (report.summary.tasks_planned, report.summary.tasks_executed) == (9, 6)
    assert "Summary: 6/9 tasks executed" in format_report(report)
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err), pytest.raises(SystemExit) as caught:
        main(["logs", "report", str(path)])
    assert caught.value.code == 1
    assert "3 planned task(s) never executed: t9 classify (), t9 attack (), t9 verify ()" in err.getvalue()


UNREACHABLE = (ROOT / "examples" / "paper.toml").read_text() + (
    '\n[[events]]\ntime_s = 20\nkind = "new_target"\n'
    'target = {name = "far", position = {lat_deg = 48.5, lon_deg = 8.0, alt_m = 400}}\n')


@pytest.mark.slow
def test_avops_run_with_a_new_target_nobody_can_reach_exits_1_and_says_so(tmp_path: Path) -> None:
    """paper.toml (one target) with every vehicle's endurance at 30 min (3600 s there) and a new target 165 km away at
    20 s: the replan cannot take it, so its three tasks are dropped; `avops run` exits 1, says so on stderr, and the
    report counts them (whatever became of t1's tasks: that is the fidelity tests' business)."""
    scenario = tmp_path / "far.toml"
    text = UNREACHABLE.replace("endurance_s = 3600", "endurance_s = 1800")
    assert text.count("endurance_s = 1800") == 3
    scenario.write_text(text)
    out = tmp_path / "far.mcap"
    result = subprocess.run([sys.executable, "-m", "mission", "run", str(scenario), "--out", str(out)], capture_output=True,
                            text=True, timeout=900, cwd=tmp_path)
    assert result.returncode == 1, result.stderr[-3000:]
    line = next(x for x in result.stderr.splitlines() if x.startswith("avops run: "))
    assert "planned task(s) not executed: far classify, far attack, far verify" in line, line
    report = build_report(load_run(out))
    assert report.summary.tasks_planned == 6  # t1's three and far's three
    assert [(t.target, t.task) for t in report.not_executed if t.target == "far"] == [("far", "classify"), ("far", "attack"), ("far", "verify")]
    assert f"Summary: {report.summary.tasks_executed}/6 tasks executed" in result.stdout
