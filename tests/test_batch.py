"""avops batch without flights: --vary parsing, seeded variations, resume detection, records from MCAPs, summaries, bad input."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from logs.recorder import Recorder
from logs.synthetic import SyntheticRun, make_run
from mission import batch, batch_results
from mission.batch_results import RunRecord, RunStatus, Variation, Vary
from mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def _record(path: Path, run: SyntheticRun, lost: str | None = None) -> Path:
    with Recorder(path, run.start_unix_s, {"avops_version": "0.1.0"}) as rec:
        for call in run.calls:
            getattr(rec, call.method)(*call.args, **call.kwargs)
        if lost is not None:
            rec.log("warning", f"{lost} lost: silent for 3.2 s of simulated time", 50.0)
            rec.log("warning", f"{lost} lost: counted once per vehicle", 51.0)
    return path


@pytest.fixture(scope="module")
def synthetic() -> SyntheticRun:
    return make_run(4, 2, seed=5, rate_hz=1.0, mavlink_rate_scale=0.05)


@pytest.fixture(scope="module")
def recorded(synthetic: SyntheticRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("batch") / "run-3.mcap", synthetic, lost="uav4")


def test_parse_vary_takes_any_subset_and_none() -> None:
    """--vary names a subset of the four quantities, in any order and case; none or '' is the empty set."""
    assert batch_results.parse_vary("wind,turbulence") == batch_results.DEFAULT_VARY == {Vary.WIND, Vary.TURBULENCE}
    assert batch_results.parse_vary(" Loss , vehicle-failure,wind ") == {Vary.LOSS, Vary.VEHICLE_FAILURE, Vary.WIND}
    assert batch_results.parse_vary("none") == frozenset() == batch_results.parse_vary("")


def test_parse_vary_names_the_bad_word_and_suggests() -> None:
    """A wrong word is bad input (exit 2) quoting it, the choices, and the closest one."""
    with pytest.raises(batch.BatchInputError, match=r"--vary: expected a comma-separated subset of wind, turbulence, loss, "
                       r"vehicle-failure, found 'vehicle_failure' \(did you mean 'vehicle-failure'\?\)") as info:
        batch_results.parse_vary("wind,vehicle_failure")
    assert info.value.exit_code == 2


def test_variation_depends_on_the_seed_only_and_draws_within_bounds() -> None:
    """A seed's draws are the same every time and whatever else is varied; over 300 seeds they stay in their ranges and differ."""
    sc = load_scenario(PAPER)
    everything = frozenset(Vary)
    assert batch_results.draw_variation(sc, 7, everything) == batch_results.draw_variation(sc, 7, everything)
    only_wind = batch_results.draw_variation(sc, 7, frozenset({Vary.WIND}))
    full = batch_results.draw_variation(sc, 7, everything)
    assert (only_wind.wind_speed_m_s, only_wind.wind_from_deg) == (full.wind_speed_m_s, full.wind_from_deg)
    assert only_wind.turbulence is None and only_wind.loss == 0.0 and only_wind.fail_vehicle is None
    assert batch_results.draw_variation(sc, 7, frozenset()) == Variation(seed=7)
    draws = [batch_results.draw_variation(sc, s, everything) for s in range(300)]
    span = max(2.0 * sc.environment.wind_speed_m_s, batch_results.WIND_SPEED_MIN_SPAN_M_S)
    assert all(0.0 <= d.wind_speed_m_s <= span and 0.0 <= d.wind_from_deg < 360.0 for d in draws)  # type: ignore[operator]
    assert {d.turbulence for d in draws} == {"none", "light", "moderate"}
    assert {d.fail_vehicle for d in draws} == {"uav1", "uav2", "uav3"}
    assert all(0.0 <= d.loss <= batch_results.LOSS_MAX and 0.2 <= d.fail_fraction <= 0.6 for d in draws)  # type: ignore[operator]
    assert len({(d.wind_speed_m_s, d.wind_from_deg) for d in draws}) == 300
    assert Variation.from_json(json.loads(json.dumps(full.to_json()))) == full


def test_is_complete_only_for_a_whole_avops_mcap(recorded: Path, tmp_path: Path) -> None:
    """Resume skips a run only when its MCAP has its summary: a truncated, foreign or missing file is run again."""
    assert batch_results.is_complete(recorded)
    data = recorded.read_bytes()
    truncated = tmp_path / "run-1.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    assert not batch_results.is_complete(truncated)
    (tmp_path / "run-2.mcap").write_bytes(b"not an mcap file at all")
    assert not batch_results.is_complete(tmp_path / "run-2.mcap")
    assert not batch_results.is_complete(tmp_path / "run-9.mcap")
    assert not batch_results.is_complete(tmp_path)


def test_record_from_mcap_takes_the_report_figures(synthetic: SyntheticRun, recorded: Path) -> None:
    """A run's record carries its report's makespans, tasks and coverage, the makespan triangle and the vehicles lost."""
    var = Variation(seed=3, wind_speed_m_s=4.0, wind_from_deg=10.0)
    rec = batch_results.record_from_mcap(recorded, var, {"result": {"exit_code": 0, "replans": 2, "fail_at_s": None}, "wall_s": 12.5})
    exp = synthetic.expected
    assert rec.status is RunStatus.COMPLETED and rec.seed == 3 and rec.variation == var
    assert rec.tasks_planned == rec.tasks_done == len(exp) == 6
    assert rec.planned_makespan_s == max(e.planned_time_s for e in exp)
    assert rec.executed_makespan_s == max(e.executed_s for e in exp)
    assert rec.planned_makespan_fuzzy_s == tuple(max(e.planned_s[k] for e in exp) for k in range(3))
    inside = sum(1 for e in exp if e.planned_s[0] <= e.executed_s <= e.planned_s[2]) / len(exp)
    assert rec.coverage == pytest.approx(inside)
    assert rec.failures == 1 and rec.replans == 2 and rec.wall_s == 12.5 and rec.exit_code == 0
    assert {(t["target"], t["task"], t["vehicle"]) for t in rec.tasks} == {(e.target, e.task, e.vehicle) for e in exp}


def _rec(seed: int, makespan: float | None, status: RunStatus = RunStatus.COMPLETED) -> RunRecord:
    return RunRecord(seed, status, Variation(seed), planned_makespan_s=100.0, executed_makespan_s=makespan,
                     tasks_planned=3, tasks_done=3 if seed % 2 else 2, coverage=0.5, replans=seed % 3, wall_s=10.0 + seed,
                     planned_makespan_fuzzy_s=(90.0, 100.0, 112.0),
                     tasks=({"target": "t1", "task": "classify", "executed_s": 50.0, "inside_window": bool(seed % 2)},),
                     error=None if status is RunStatus.COMPLETED else "RunFailedError: seed 99: the run process killed by signal 9 (SIGKILL)")


def test_distribution_is_over_completed_runs_with_linear_percentiles() -> None:
    """Makespans 1..21 over 21 completed runs: median 11, 5th percentile 2, 95th 20 (linear); failed runs are only counted."""
    records = [_rec(i, float(i + 1)) for i in range(21)] + [_rec(99, None, RunStatus.FAILED)]
    d = batch_results.distribution(records)
    assert (d["runs"], d["completed"], d["failed"]) == (22, 21, 1)
    assert d["executed_makespan_s"] == {"n": 21, "median": 11.0, "p5": 2.0, "p95": 20.0, "mean": 11.0}
    assert d["all_tasks_done"] == 10
    assert d["replans"]["median"] == float(np.median([i % 3 for i in range(21)]))
    assert batch_results.distribution([_rec(1, None, RunStatus.FAILED)])["executed_makespan_s"]["median"] is None


def test_summaries_json_csv_png(tmp_path: Path) -> None:
    """summary.json holds runs and distribution; summary.csv a row per run then median/p5/p95 rows; summary.png is a PNG."""
    records = [_rec(i, 100.0 + i) for i in range(5)] + [_rec(5, None, RunStatus.FAILED)]
    dist = batch_results.distribution(records)
    batch_results.write_summaries(tmp_path, records, dist, {"scenario": "x.toml"})
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [r["seed"] for r in data["runs"]] == [0, 1, 2, 3, 4, 5]
    assert [r["status"] for r in data["runs"]] == ["completed"] * 5 + ["failed"]
    assert data["runs"][5]["error"].endswith("killed by signal 9 (SIGKILL)")
    assert data["distribution"]["executed_makespan_s"]["median"] == 102.0
    rows = list(csv.DictReader(open(tmp_path / "summary.csv")))
    assert tuple(rows[0]) == batch_results.CSV_COLUMNS
    assert [r["seed"] for r in rows] == ["0", "1", "2", "3", "4", "5", "median", "p5", "p95"]
    assert rows[2]["executed_makespan_s"] == "102.0" and rows[5]["status"] == "failed" and rows[5]["executed_makespan_s"] == ""
    assert float(rows[6]["executed_makespan_s"]) == 102.0
    # what people read: to the millisecond, not the percentile's 100.19999999999999 (summary.json keeps it)
    assert rows[7]["executed_makespan_s"] == "100.2"
    assert (tmp_path / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_figure_keeps_legends_off_the_bars() -> None:
    """summary.png's Figure: edged histogram bars, a thick triangle with l, m, u marked, legends outside the axes."""
    import matplotlib.pyplot as plt

    fig = batch_results.summary_figure([_rec(i, 100.0 + 3 * i) for i in range(12)])
    ax1, ax2, twin = fig.axes
    fig.canvas.draw()
    bars = [p for p in ax1.patches]
    assert bars and all(p.get_edgecolor()[:3] == (0.0, 0.0, 0.0) and p.get_linewidth() > 0 for p in bars)
    curve = twin.lines[0]  # then the l, m, u verticals
    assert curve.get_linewidth() >= 2 and [t.get_text() for t in twin.texts] == ["l", "m", "u"]
    for ax in (ax1, ax2):
        legend = ax.get_legend().get_window_extent()
        assert not legend.overlaps(ax.get_window_extent()), ax.get_title()
    assert [t.get_text() for t in ax1.get_legend().get_texts()] == ["executed (12 runs)", "planned triangle"]
    plt.close(fig)


def test_resume_refuses_a_directory_of_another_batch(recorded: Path, tmp_path: Path) -> None:
    """A complete MCAP whose sidecar says another variation is not silently reused nor overwritten: exit 2."""
    shutil.copy(recorded, tmp_path / "run-0.mcap")
    (tmp_path / "run-0.json").write_text(json.dumps({"scenario_sha256": "0" * 64, "variation": Variation(seed=0).to_json()}))
    spec = batch.BatchSpec(PAPER, runs=1, out_dir=tmp_path)
    with pytest.raises(batch.BatchInputError, match=r"run-0.mcap was made by another batch .* use another --out directory"):
        batch.run_batch(spec, workers=1)
    assert (tmp_path / "run-0.mcap").read_bytes() == recorded.read_bytes()


@pytest.mark.parametrize(("args", "message"), [
    (["batch", "examples/paper.toml", "--runs", "0"], "UsageError: --runs: expected an integer >= 1, found 0"),
    (["batch", "examples/paper.toml", "--runs", "2", "--vary", "gusts"], "BatchInputError: --vary: expected a comma-separated subset"),
    (["batch", "examples/paper.toml"], "BatchInputError: --runs: expected a number of runs >= 1, found none"),
    (["batch", "--runs", "2"], "BatchInputError: SCENARIO: expected a scenario TOML, found none"),
    (["batch", "examples/paper.toml", "--runs", "2", "--scheduler", "localhost"], "BatchInputError: --scheduler: expected an address like tls://HOST:8786, found 'localhost'"),
    (["batch", "examples/paper.toml", "--runs", "2", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "BatchInputError: --workers: sizes the LocalCluster only"),
    (["batch", "examples/nope.toml", "--runs", "2"], "nope.toml"),
])
def test_bad_input_exits_2_with_the_reason(args: list[str], message: str, tmp_path: Path) -> None:
    """Bad input to avops batch exits 2 with `ErrorType: message` naming the option and what was found."""
    proc = _cli(*[str(ROOT / a) if a.startswith("examples/") else a for a in args], "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
