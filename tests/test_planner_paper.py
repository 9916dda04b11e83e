"""The paper's formulation: the seed's three cases on every solver, variable and row counts, objectives, limits."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brute_force import random_table
from planner import InfeasibleError, Objective, Problem, Settings, solve, validate_plan
from planner.solve import FORMULATIONS, make_instance

ROOT = Path(__file__).resolve().parents[1]

# FORMULATION.md "The seed's example, recomputed": J, then (task, vehicle, time) per task.
CASES = {
    1: (5.415, [("classify", 1, 3.70), ("attack", 1, 3.81), ("verify", 2, 4.24)], [0.0, 0.0, 0.0]),
    2: (6.24, [("classify", 1, 3.70), ("attack", 1, 4.80), ("verify", 2, 4.90)], [0.0, 0.66, 0.0]),
    3: (5.744, [("classify", 1, 3.70), ("attack", 2, 4.24), ("verify", 3, 4.50)], [0.0, 0.0, 0.0]),
}


@pytest.mark.parametrize("solver", ["cbc", "highs", "bonmin"])
@pytest.mark.parametrize("case", [1, 2, 3])
def test_paper_cases_on_every_solver(case: int, solver: str) -> None:
    """`avops plan examples/paper-caseN.json --json` gives the recomputed J, assignment, times and delays."""
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / f"examples/paper-case{case}.json"),
                           "--json", "--solver", solver, "--formulation", "paper"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(proc.stdout)
    j, tasks, delays = CASES[case]
    assert plan["status"] == "optimal"
    assert plan["objective"] == pytest.approx(j, abs=1e-6)
    got = [(t["task"], t["vehicle"], t["time"]) for t in plan["tasks"] if t["target"] == 1]
    assert [(k, v) for k, v, _ in got] == [(k, v) for k, v, _ in tasks]
    assert [t for _, _, t in got] == pytest.approx([t for _, _, t in tasks], abs=1e-6)
    assert [d["delay"] for d in plan["departures"]] == pytest.approx(delays, abs=1e-6)
    assert plan["model"] == {"formulation": "paper", "binary": 18, "continuous": 7, "equality": 6, "inequality": 66}
    ends = {r["vehicle"]: r["end"] for r in plan["routes"]}
    assert sorted(ends.values()) == ["attack", "sink", "sink"]
    assert plan["solver"]["name"] == solver


@pytest.mark.parametrize("n,w,binary,continuous", [(1, 3, 18, 7), (2, 3, 51, 10), (2, 4, 68, 11), (2, 5, 85, 12),
                                                   (3, 4, 136, 14)])
def test_variable_counts_equal_the_seeds(n: int, w: int, binary: int, continuous: int) -> None:
    """--formulation paper has the seed's variable counts, and rows 3n + w equalities and
    11nw + 2w + 12n(n-1)w + 8nw + 3n inequalities (no endurance rows when endurance never binds)."""
    p = Problem.from_table(random_table(np.random.default_rng(n * 10 + w), n, w, per_vehicle=True))
    s = Settings()
    size = FORMULATIONS["paper"](make_instance(p, s), s).size
    assert (size.binary, size.continuous) == (binary, continuous)
    assert size.equality == 3 * n + w
    assert size.inequality == 11 * n * w + 2 * w + 12 * n * (n - 1) * w + 8 * n * w + 3 * n


def test_n2_w3_row_counts_reported_in_readme() -> None:
    """n=2, w=3: 9 equalities (the seed's 9) and 198 inequalities (the seed says 174), as the README states."""
    p = Problem.from_table(random_table(np.random.default_rng(0), 2, 3, per_vehicle=False))
    s = Settings()
    size = FORMULATIONS["paper"](make_instance(p, s), s).size
    assert (size.equality, size.inequality) == (9, 198)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "9 equality and 198 inequality rows" in readme


def test_endurance_rows_appear_only_when_endurance_can_bind() -> None:
    """A finite endurance below the horizon adds 3nw rows t_jk <= T_v + M (1 - Σ x)."""
    table = random_table(np.random.default_rng(5), 2, 3, per_vehicle=True, endurance=[60.0, 60.0, 500.0])
    p = Problem.from_table(table)
    s = Settings()
    size = FORMULATIONS["paper"](make_instance(p, s), s).size
    assert size.inequality == 198 + 2 * 3 * 2  # two vehicles' rows; the third's endurance cannot bind


def test_tight_endurance_changes_the_assignment() -> None:
    """Case 1 with vehicle 1's endurance 3.75: it can classify at 3.70 but not attack at 3.81, so the plan
    moves to classify v1, attack v2 (4.24), verify v3 (5.38): J = 5.38 + 0.1 (3.7 + 4.24 + 5.38) = 6.712."""
    table = json.loads((ROOT / "examples/paper-case1.json").read_text())
    table["endurance"] = [3.75, 100, 100]
    plan = solve(Problem.from_table(table), Settings(solver="highs"))
    assert plan.objective == pytest.approx(6.712, abs=1e-9)
    assert [(t.task.label, t.vehicle) for t in plan.tasks] == [("classify", 0), ("attack", 1), ("verify", 2)]


def test_endurance_too_short_says_why() -> None:
    """When no vehicle can reach the target in its endurance, the error says so (exit 1)."""
    table = json.loads((ROOT / "examples/paper-case1.json").read_text())
    table["endurance"] = 3.0
    with pytest.raises(InfeasibleError, match=r"endurance too short for any vehicle to classify target 1"):
        solve(Problem.from_table(table))


def test_too_few_vehicles_says_why_and_exits_1(tmp_path: Path) -> None:
    """Two targets and two vehicles: both expended on attacks, nobody verifies: exit 1 with the count."""
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"targets": 2, "vehicles": 2, "flight_time": [[1, 2], [2, 1], [3, 3], [4, 4]]}))
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(path)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1
    assert "InfeasibleError" in proc.stderr and "at least 3 vehicles are needed" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_solver_proof_of_infeasibility_is_reported() -> None:
    """Endurance lets each vehicle reach the target but not do all three tasks in order: the counts show
    nothing, and the solver's proof is reported."""
    table = {"targets": 1, "vehicles": 2, "separation": 1.0, "endurance": 2.5,
             "flight_time": [[0.5], [1.0], [2.0]]}
    with pytest.raises(InfeasibleError, match="the solver proved no plan exists"):
        solve(Problem.from_table(table), Settings(solver="highs"))


def test_flight_time_objective_breaks_ties_by_makespan() -> None:
    """Flight time is minimised (sink arcs free); among equal flight times the makespan objective decides and no
    vehicle carries an arbitrary delay."""
    plan = solve(Problem.from_file(ROOT / "examples/paper-case2.json"), Settings(objective=Objective.FLIGHT_TIME))
    # Cheapest arcs: v1 classify 3.7 + turnaround 1.1, v2 verify 4.24: 9.04 in total.
    assert plan.objective == pytest.approx(9.04, abs=1e-9)
    assert plan.makespan == pytest.approx(4.9, abs=1e-9)
    assert [d.delay for d in plan.departures] == pytest.approx([0.0, 0.66, 0.0], abs=1e-9)
    assert validate_plan(Problem.from_file(ROOT / "examples/paper-case2.json"), plan) == []


def test_survivors_objective_is_constant_and_says_so() -> None:
    """Survivors with perishable munitions is w - n; the plan says so and is the makespan plan."""
    p = Problem.from_file(ROOT / "examples/paper-case3.json")
    plan = solve(p, Settings(objective=Objective.SURVIVORS, solver="highs"))
    assert plan.objective == 2.0 and plan.survivors == 2
    assert any("w - n = 2" in note for note in plan.notes)
    assert plan.makespan == pytest.approx(4.5, abs=1e-9)
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / "examples/paper-case3.json"),
                           "--objective", "survivors"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "whatever the plan" in proc.stdout


def test_all_three_solvers_agree_on_a_two_target_instance() -> None:
    """cbc, highs and bonmin reach the same optimum on a per-vehicle n=2, w=3 instance."""
    p = Problem.from_table(random_table(np.random.default_rng(42), 2, 3, per_vehicle=True))
    values = [solve(p, Settings(solver=s)).objective for s in ("cbc", "highs", "bonmin")]
    assert values == pytest.approx([values[0]] * 3, abs=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["highs", "cbc"])
def test_time_limit_returns_the_incumbent_with_status_feasible(solver: str) -> None:
    """The paper model of a 4 x 6 per-vehicle instance cut at 3 s returns its incumbent: status feasible, a proven
    bound and gap for both solvers (avops's own where the solver reports none), and the plan is valid."""
    p = Problem.from_table(random_table(np.random.default_rng(7), 4, 6, per_vehicle=True, separation=0.5,
                                        task_weight=0.05))
    plan = solve(p, Settings(solver=solver, formulation="paper", time_limit_s=3.0))
    assert plan.status.value == "feasible"
    assert validate_plan(p, plan) == []
    assert plan.solver.gap is not None and plan.solver.gap > 0
    data = json.loads(plan.to_json())["solver"]
    assert data["gap"] == pytest.approx(plan.solver.gap) and data["bound"] <= plan.objective
    best = solve(p, Settings(formulation="fast"))  # the proven optimum
    assert best.status.value == "optimal" and plan.solver.bound <= best.objective + 1e-6


def test_unknown_formulation_is_a_usage_error() -> None:
    """--formulation with a wrong name exits 2 and names the choices."""
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / "examples/paper-case1.json"),
                           "--formulation", "papr"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "paper" in proc.stderr


def test_readable_output_and_out_file(tmp_path: Path) -> None:
    """Without --json the plan is a table of routes, task times, departures, objective and solver time; --out writes
    the same plan JSON."""
    out = tmp_path / "plan.json"
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / "examples/paper-case2.json"),
                           "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    for text in ("Vehicle routes", "Task times", "+0.66", "classify 1 @ 3.7, attack 1 @ 4.8", "objective (makespan) 6.24",
                 "solver cbc"):
        assert text in proc.stdout
    plan = json.loads(out.read_text())
    assert plan["objective"] == pytest.approx(6.24, abs=1e-9)
