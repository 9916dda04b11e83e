"""Pins what is planned is what is flown (the fidelity issue): steep descents, turnarounds, departure delays,
replanned missions and generated scenarios, each task judged against its planned window and height."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from logs.reader import load_run
from mission.run import RunOptions, run_scenario
from mission.scenario_gen import generate_scenario

DATA = Path(__file__).resolve().parent / "data"
# the generated scenarios are drawn from these three (pinned: the registry may grow)
FULL_SIZE = ("c172p", "J3Cub", "t6texan2")

pytestmark = pytest.mark.slow


def _assert_faithful(report: dict, *, excused_ok: bool = False) -> None:
    """Every task done inside its window [l, u] and within the vertical tolerance of its height."""
    for task in report["tasks"]:
        if excused_ok and task.get("excused"):
            continue
        assert task["executed_s"] is not None, task
        assert task["inside_window"] is True, task
        assert task["inside_height"] is True, task


def test_steep_descents_turnarounds_and_departure_delays_fly_their_plan(tmp_path: Path) -> None:
    """Vehicles 600 m above their tasks (approach pass and loop back), two classify -> attack turnarounds and two
    departure delays: every task inside its window and height, the median error within 1 %. (Before the one
    flight geometry, 3 of these 6 tasks were flown 26-82 s early, one 125 m high.) Not asserted yet: t1's verify,
    planned exactly one separation after its attack, is flown 3.7 s after it when the attack is 0.7 s late (an
    open defect of the executive's pacing, in the fidelity issue's notes)."""
    result = run_scenario(DATA / "fidelity-high.toml", RunOptions(out_path=tmp_path / "h.mcap", progress=False))
    assert result.exit_code == 0
    plan = next(p for p in load_run(tmp_path / "h.mcap").plans if p["revision"] == 0)["plan"]
    assert sum(d["delay"] > 5.0 for d in plan["departures"]) >= 1
    turnarounds = [r for r in plan["routes"] if [v["task"] for v in r["visits"]][:2] == ["classify", "attack"]]
    assert len(turnarounds) >= 1
    _assert_faithful(result.report)
    assert result.report["summary"]["median_abs_error_rel"] <= 0.01


def test_a_replanned_mission_keeps_its_new_times(tmp_path: Path) -> None:
    """A verifier lost at 60 s: the survivors fly straight on while the fleet is replanned from where they will be,
    and every task of the new plan is flown inside its new window and height."""
    text = (DATA / "fidelity-high.toml").read_text() + '\n[[events]]\ntime_s = 60\nkind = "lose_vehicle"\nvehicle = "b"\n'
    (tmp_path / "loss.toml").write_text(text)
    result = run_scenario(tmp_path / "loss.toml", RunOptions(out_path=tmp_path / "l.mcap", progress=False))
    assert result.exit_code == 0 and result.replans == 1
    run = load_run(tmp_path / "l.mcap")
    assert [p["revision"] for p in run.plans] == [0, 1]
    replanned = [t for t in result.report["tasks"] if t.get("plan_revision") == 1]
    assert replanned, result.report["tasks"]
    _assert_faithful(result.report)
    assert result.report["summary"]["precedence_ok"] is True


@pytest.mark.parametrize("seed", [1, 4, 6])
def test_generated_scenarios_meet_the_fidelity_goals(tmp_path: Path, seed: int) -> None:
    """Generated scenarios flown end to end (1: calm; 4: 13.6 m/s wind, a c172p 413 m above its classify, a
    turnaround, a vehicle lost and the fleet replanned; 6: 11.6 m/s wind, a vehicle 790 m above its task):
    every task inside its window and height."""
    text = generate_scenario(seed, aircraft=FULL_SIZE)
    tomllib.loads(text)
    (tmp_path / "g.toml").write_text(text)
    result = run_scenario(tmp_path / "g.toml", RunOptions(out_path=tmp_path / "g.mcap", progress=False))
    assert result.exit_code in (0, 1)
    _assert_faithful(result.report, excused_ok=True)
