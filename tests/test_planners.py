"""The baseline planners (greedy, local-search, auction, genetic) beside the MILP: valid plans, never better than the
brute-force optimum, optimal where provably so, deterministic, the paper's example, the CLI and scenario key."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from brute_force import brute_force
from planner import InfeasibleError, Plan, Problem, Settings, solve, validate_plan
from planner.problem import Task
from tests.plans import benchmark_table, fleet_plan
from test_planner_fast import _instance

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ("greedy", "local-search", "auction", "genetic")
_OPTIMA: dict[int, object] = {}


def _optimum(seed: int):
    """The brute force's optimum of test_planner_fast's instance `seed` (memoised: shared by the tests here)."""
    if seed not in _OPTIMA:
        problem, objective, method, _, alpha = _instance(seed)
        _OPTIMA[seed] = brute_force(problem, "makespan" if objective == "survivors" else objective, method, alpha)
    return _OPTIMA[seed]


def _primary(problem: Problem, plan: Plan, objective: str) -> float:
    if objective == "survivors":  # planned for the makespan objective (constant survivors)
        return plan.makespan + problem.task_weight * sum(t.time for t in plan.tasks)
    return plan.objective


def _check(seed: int, planner: str) -> str:
    """Plan brute-force instance `seed` with `planner`: 'infeasible' (both agree), 'missed' (no plan though one
    exists), 'optimal' or 'worse'; asserts validity, objective >= optimum and bound <= optimum."""
    problem, objective, method, _, alpha = _instance(seed)
    best = _optimum(seed)
    try:
        plan = solve(problem, Settings(objective=objective, fuzzy=method, alpha=alpha, planner=planner))
    except InfeasibleError:
        return "missed" if best.feasible else "infeasible"
    assert best.feasible, f"seed {seed}: {planner} found a plan, brute force none"
    assert validate_plan(problem, plan) == [], f"seed {seed}"
    assert plan.planner == planner
    value = _primary(problem, plan, objective)
    tol = 1e-6 * (1 + abs(best.primary))
    assert value >= best.primary - tol, f"seed {seed}: {planner} {value} beats the optimum {best.primary}"
    if objective != "survivors":
        assert plan.solver.bound <= best.primary + tol, f"seed {seed}: bound {plan.solver.bound} > {best.primary}"
        assert plan.solver.gap == pytest.approx((plan.objective - plan.solver.bound) / plan.objective, abs=1e-9)
    _precedence_by_times(problem, plan)
    return "optimal" if value <= best.primary + tol else "worse"


def _precedence_by_times(problem: Problem, plan: Plan) -> None:
    """Classify -> attack -> verify in order, `separation` apart between vehicles (a vehicle's own turnaround: its
    arc), from the plan's task times alone (crisp checks on expected plans; robust ones are validate_plan's)."""
    if plan.fuzzy != "expected":
        return
    sep = problem.separation
    done = {(d.target, d.task): d.time for d in problem.done}
    for j in range(problem.n_targets):
        for k in (Task.ATTACK, Task.VERIFY):
            later, earlier = plan.task_of(j, k), plan.task_of(j, Task(k - 1))
            before = done.get((j, Task(k - 1)), None if earlier is None else earlier.time)
            if later is None or before is None:
                continue
            turnaround = earlier is not None and k == Task.ATTACK and earlier.vehicle == later.vehicle
            assert later.time >= before + (0.0 if turnaround else sep) - 1e-9, (j, k)


@pytest.mark.parametrize("planner", BASELINES)
def test_baselines_are_valid_and_never_beat_the_brute_force(planner: str) -> None:
    """On the first 16 of the 200 brute-force instances, every feasible one gets a baseline plan that passes
    validate_plan, keeps precedence and separation by its times, is no better than the optimum and carries a bound
    no higher; the infeasible ones get none; how many it plans optimally (as measured: a lower bound)."""
    outcomes = [_check(seed, planner) for seed in range(16)]
    assert outcomes.count("infeasible") == 3
    assert outcomes.count("missed") == 0
    assert outcomes.count("optimal") >= {"greedy": 6, "local-search": 12, "auction": 6, "genetic": 12}[planner]


@pytest.mark.slow
def test_baselines_on_the_200_brute_force_instances() -> None:
    """All 200 brute-force instances (test_planner_fast's: crisp and robust, tight endurance, replanning tables,
    three objectives): each baseline plans every one of the 152 feasible ones, validly and no better than the
    optimum (the auction never breaks precedence or separation), and none of the 48 infeasible; how many optimally
    (pinned as measured, lower bounds)."""
    found = {p: {"optimal": 0, "worse": 0, "missed": 0, "infeasible": 0} for p in BASELINES}
    for seed in range(200):
        for planner in BASELINES:
            found[planner][_check(seed, planner)] += 1
    for planner, counts in found.items():
        assert counts["infeasible"] == 48 and counts["missed"] == 0, (planner, counts)
        assert counts["optimal"] + counts["worse"] == 152
    optimal = {"greedy": 76, "local-search": 134, "auction": 86, "genetic": 138}
    assert all(found[p]["optimal"] >= optimal[p] for p in BASELINES), found


# The brute-force instances each construction misses on its own (tests/test_planner_fast's seeds; local-search
# starts from greedy's plan, so it misses greedy's): tight endurances with 2-9 plans, or (auction) CBBA's committed
# paths leaving a verification no place with a schedule.
MISSED_ALONE = {"greedy": (12, 137, 197), "auction": (24, 89, 109, 119, 122)}


@pytest.mark.parametrize("planner", sorted(MISSED_ALONE))
def test_the_repair_plans_what_the_construction_misses(planner: str, monkeypatch) -> None:
    """On the instances where the construction alone finds no plan (its repair turned off: InfeasibleError), the
    repair's completion is a valid plan no better than the brute force's optimum."""
    module = importlib.import_module(f"planner.{planner}")
    for seed in MISSED_ALONE[planner]:
        with monkeypatch.context() as m:
            m.setattr(module, "complete", lambda *args, **kwargs: None)
            assert _check(seed, planner) == "missed", seed
        assert _check(seed, planner) in ("optimal", "worse"), seed


def test_the_genetic_search_alone_plans_the_tight_instances(monkeypatch) -> None:
    """Tight endurances with 1-7 plans, where a random population holds no fit chromosome (instance 7: one plan):
    the feasibility-first fitness (tasks left out, then the objective) leads the GA to a plan with its repair off."""
    import planner.genetic  # noqa: PLC0415

    monkeypatch.setattr(planner.genetic, "complete", lambda *args, **kwargs: None)
    assert [_check(seed, "genetic") for seed in (7, 16, 137, 188)] == ["optimal"] * 4


def test_the_repairs_last_stage_reaches_what_insertion_misses() -> None:
    """Brute-force instance 188 has two plans, both with vehicle 4 flying classify 1, classify 2, attack 2 within its
    endurance, which classify 2, attack 2 alone (from its start straight to target 2) breaks: the insertion search
    from empty routes, placing the most constrained task first, ends with nothing; appending to each route in turn
    (the repair's last stage) finds a plan, no better than the optimum."""
    from planner.heuristic import _NEVER, Timing  # noqa: PLC0415
    from planner.repair import BUDGET, _Search, complete  # noqa: PLC0415
    from planner.solve import make_instance  # noqa: PLC0415

    problem, objective, method, _, alpha = _instance(188)
    best = _optimum(188)
    tm = Timing(make_instance(problem, Settings(objective=objective, fuzzy=method, alpha=alpha)))
    tasks = [(j, k) for j in range(tm.n) for k in (0, 1, 2)]
    assert all(tm.planned[x] for x in tasks)
    assert _Search(tm, _NEVER, BUDGET).run([[] for _ in range(tm.w)], tasks) is None
    routes = complete(tm, [[] for _ in range(tm.w)])
    assert routes is not None and sorted(x for r in routes for x in r) == tasks
    assert tm.evaluate(tuple(map(tuple, routes))).makespan_objective >= best.primary - 1e-9


def _one_target_two_vehicles(seed: int, endurance=None) -> Problem:
    rng = np.random.default_rng(900 + seed)
    times = [[round(float(rng.uniform(0.5, 3.0)), 2)], [round(float(rng.uniform(1, 10)), 2)],
             [round(float(rng.uniform(1, 10)), 2)]]
    table = {"targets": 1, "vehicles": 2, "separation": 0.3, "task_weight": 0.1, "flight_time": times}
    if endurance is not None:
        table["endurance"] = endurance
    return Problem.from_table(table)


def test_a_unique_plan_is_every_baselines_plan() -> None:
    """One target, two vehicles, the second's endurance too short to attack: the only plan is vehicle 1's classify
    and turnaround attack and vehicle 2's verification, so every baseline returns it, optimal."""
    problem = Problem.from_table({"targets": 1, "vehicles": 2, "separation": 0.1, "task_weight": 0.1,
                                  "endurance": [10.0, 3.2], "flight_time": [[0.5], [1.0], [3.0]]})
    best = brute_force(problem)
    assert best.primary == pytest.approx(3.0 + 0.1 * (1.0 + 1.5 + 3.0))
    for planner in BASELINES + ("milp",):
        plan = solve(problem, Settings(planner=planner))
        assert [(t.task.label, t.vehicle, t.time) for t in plan.tasks] == \
            [("classify", 0, 1.0), ("attack", 0, 1.5), ("verify", 1, 3.0)], planner
        assert plan.objective == pytest.approx(best.primary, abs=1e-9)
        assert plan.status.value == "optimal" and plan.solver.gap == 0.0, planner


def test_local_search_and_genetic_find_the_optimum_of_two_plan_instances() -> None:
    """One target, two vehicles has exactly two plans (either vehicle classifies and turns round to attack, the
    other verifies): one exchange of route tails apart, so the local search always ends on the better; the
    genetic algorithm's 8 chromosomes are all in its first population. Greedy and auction are no better."""
    for seed in range(6):
        problem = _one_target_two_vehicles(seed)
        best = brute_force(problem)
        for planner in ("local-search", "genetic"):
            assert solve(problem, Settings(planner=planner)).objective == pytest.approx(best.primary, abs=1e-9)
        for planner in ("greedy", "auction"):
            assert solve(problem, Settings(planner=planner)).objective >= best.primary - 1e-9


# The seed paper's three cases (FORMULATION.md "The seed's example, recomputed"): J of each planner. Case 2 delays
# vehicle 2 so that it can classify, attack and let vehicle 2 verify: greedy and auction, myopic, give the attack
# to vehicle 2 and the verification to vehicle 3 (J = 4.24 + ... = 6.712).
PAPER = {"milp": (5.415, 6.24, 5.744), "greedy": (5.415, 6.712, 5.744), "local-search": (5.415, 6.24, 5.744),
         "auction": (5.415, 6.712, 5.744), "genetic": (5.415, 6.24, 5.744)}


@pytest.mark.parametrize("planner", sorted(PAPER))
def test_the_paper_cases_planned_by_each(planner: str) -> None:
    """Each planner on the seed's three cases: its J (the MILP's the paper's optimum), a valid plan."""
    for case, expected in zip((1, 2, 3), PAPER[planner]):
        problem = Problem.from_file(ROOT / f"examples/paper-case{case}.json")
        plan = solve(problem, Settings(planner=planner))
        assert plan.objective == pytest.approx(expected, abs=1e-9), (planner, case)
        assert validate_plan(problem, plan) == []


def test_the_paper_scenario_planned_by_each(tmp_path: Path) -> None:
    """examples/paper.toml's table (avops times, the model method) planned by each baseline: valid, the MILP's
    proven optimum (one target, three vehicles: every baseline finds it), with --bound the MILP's bound in the plan,
    and mission items built from the plan JSON (as avops run builds them) identical to the MILP plan's."""
    from mission.items import build_missions  # noqa: PLC0415
    from mission.scenario import load_scenario  # noqa: PLC0415

    table = tmp_path / "paper.json"
    proc = subprocess.run([sys.executable, "-m", "mission", "times", str(ROOT / "examples/paper.toml"), "--out",
                           str(table)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    problem = Problem.from_file(table)
    milp = solve(problem, Settings())
    assert milp.status.value == "optimal"
    scenario = load_scenario(ROOT / "examples/paper.toml")
    missions = build_missions(fleet_plan(milp.to_dict(), scenario), scenario)
    for planner in BASELINES:
        plan = solve(problem, Settings(planner=planner, milp_bound=True))
        assert validate_plan(problem, plan) == []
        assert plan.objective == pytest.approx(milp.objective, rel=1e-12)
        assert plan.solver.bound == pytest.approx(milp.objective, rel=1e-9)
        assert plan.status.value == "optimal" and plan.solver.gap == 0.0
        assert any("the MILP's" in note for note in plan.notes)
        assert build_missions(fleet_plan(plan.to_dict(), scenario), scenario) == missions, planner


@pytest.mark.parametrize("planner", BASELINES)
def test_a_seed_gives_one_plan(planner: str) -> None:
    """The same seed plans the same routes and times twice (a 4 x 6 instance of benchmarks/planner.py)."""
    problem = Problem.from_table(benchmark_table(1, 4, 6))
    a, b = (solve(problem, Settings(planner=planner, seed=3)) for _ in range(2))
    assert a.routes == b.routes and a.departures == b.departures and a.objective == b.objective


def test_cli_planner_bound_and_bad_value(tmp_path: Path) -> None:
    """`avops plan --planner auction --bound --json` records the planner and the MILP's bound (case 2: J 6.712
    against the optimum 6.24); an unknown --planner is exit 2 naming the flag and the choices."""
    case2 = str(ROOT / "examples/paper-case2.json")
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", case2, "--planner", "auction", "--bound", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(proc.stdout)
    assert plan["settings"]["planner"] == "auction" and plan["solver"]["name"] == "auction"
    assert plan["objective"] == pytest.approx(6.712) and plan["solver"]["bound"] == pytest.approx(6.24)
    assert plan["solver"]["gap"] == pytest.approx((6.712 - 6.24) / 6.712)
    assert plan["status"] == "feasible"
    assert Plan.from_dict(plan).planner == "auction"
    bad = subprocess.run([sys.executable, "-m", "mission", "plan", case2, "--planner", "simplex"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "--planner" in bad.stderr and "simplex" in bad.stderr and "auction" in bad.stderr
    assert "Traceback" not in bad.stderr and bad.stdout == ""


def test_scenario_planner_key(tmp_path: Path) -> None:
    """`[planner] planner` takes the planner names (default milp); another value is a ScenarioError (exit 2)
    naming the field."""
    from mission.errors import ScenarioError  # noqa: PLC0415
    from mission.scenario import load_scenario  # noqa: PLC0415

    text = (ROOT / "examples/paper.toml").read_text()
    assert load_scenario(ROOT / "examples/paper.toml").planner.planner.value == "milp"
    assert "planner" not in tomllib.loads(text)["planner"]
    good = tmp_path / "good.toml"
    good.write_text(text.replace('[planner]\n', '[planner]\nplanner = "genetic"\n', 1))
    assert load_scenario(good).planner.planner.value == "genetic"
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('[planner]\n', '[planner]\nplanner = "simplex"\n', 1))
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad)
    assert "planner.planner" in str(err.value) and err.value.exit_code == 2
