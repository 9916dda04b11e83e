"""The route formulation ('fast'): same optimum as the paper's model and the brute force, tighter LP, every solver."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brute_force import brute_force, random_table
from planner import InfeasibleError, Problem, Settings, solve, validate_plan
from planner.milp import solve_milp
from planner.solve import formulation, make_instance
from tests.plans import benchmark_table

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _instance(seed: int) -> tuple[Problem, str, str, str, float]:
    """A seeded random instance (n <= 2, w <= 5): shared or per-vehicle times, crisp or fuzzy, sometimes too few
    vehicles, sometimes a tight endurance, sometimes a replanning table; with an objective, fuzzy method, alpha."""
    rng = np.random.default_rng(7000 + seed)
    n = int(rng.integers(1, 3))
    w = int(rng.integers(n + 1, 6 if n == 1 else 5)) if rng.random() < 0.88 else int(rng.integers(1, n + 1))
    fuzzy = bool(rng.random() < 0.2)
    table = random_table(rng, n, w, per_vehicle=bool(rng.random() < 0.6), fuzzy=fuzzy)
    roll = rng.random()
    if roll < 0.25:
        # Tight: around the time a vehicle needs to reach a target and do two or three tasks.
        table["endurance"] = round(float(rng.uniform(3, 16)), 1)
    elif roll < 0.35:
        table["endurance"] = [round(float(rng.uniform(2, 25)), 1) for _ in range(w)]
    if rng.random() < 0.2:
        done = []
        for j in range(n):
            t = -round(float(rng.uniform(0.5, 4.0)), 2)
            for k in range(int(rng.integers(0, 3))):
                vehicle = int(rng.integers(1, w + 1)) if (k == 0 and rng.random() < 0.7) else None
                done.append({"target": j + 1, "task": ["classify", "attack"][k], "vehicle": vehicle, "time": t})
                t = min(0.0, round(t + float(rng.uniform(0.0, 3.0)), 2))
        table["done"] = done
        if rng.random() < 0.3:
            table["endurance"] = [0.0] + [50.0] * (w - 1)  # a vehicle with nothing left
    objective = ["makespan", "makespan", "flight-time", "survivors"][seed % 4]
    method = "robust" if fuzzy and seed % 2 else "expected"
    alpha = [0.0, 0.5, 1.0][seed % 3]
    return Problem.from_table(table), objective, method, "highs" if seed % 2 else "cbc", alpha


def _makespan_objective(problem: Problem, plan) -> float:
    return plan.makespan + problem.task_weight * sum(t.time for t in plan.tasks)


@pytest.mark.slow
def test_fast_equals_brute_force_and_paper_on_200_random_instances() -> None:
    """On 200 seeded instances (n <= 2, w <= 5; shared and per-vehicle-per-task times; crisp, expected and robust
    fuzzy; tight endurance; replanning tables; makespan, flight-time and survivors; cbc and highs) the fast
    formulation's optimum (and its makespan tie-break) equals the brute force's, every fifth also the paper
    model's; infeasible instances are infeasible for all; every plan passes validate_plan."""
    kinds = {"infeasible": 0, "feasible": 0, "endurance binds": 0, "replanning": 0, "robust": 0}
    for seed in range(200):
        problem, objective, method, solver, alpha = _instance(seed)
        primary = "makespan" if objective == "survivors" else objective
        best = brute_force(problem, primary, method, alpha)
        settings = Settings(objective=objective, solver=solver, formulation="fast", fuzzy=method, alpha=alpha)
        try:
            plan = solve(problem, settings)
        except InfeasibleError:
            assert not best.feasible, f"seed {seed}: fast says infeasible, brute force found {best.primary}"
            kinds["infeasible"] += 1
            continue
        assert best.feasible, f"seed {seed}: fast found a plan, brute force none"
        assert validate_plan(problem, plan) == [], f"seed {seed}"
        value = plan.objective if objective != "survivors" else _makespan_objective(problem, plan)
        assert value == pytest.approx(best.primary, rel=1e-6, abs=1e-6), f"seed {seed}"
        assert _makespan_objective(problem, plan) == pytest.approx(best.makespan_objective, rel=1e-6, abs=1e-6)
        if seed % 5 == 0:
            ref = solve(problem, Settings(objective=objective, solver="highs", formulation="paper", fuzzy=method,
                                          alpha=alpha))
            assert plan.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6), f"seed {seed}"
        kinds["feasible"] += 1
        kinds["replanning"] += bool(problem.done)
        kinds["robust"] += method == "robust"
        unlimited = Problem.from_table({**problem.to_table(), "endurance": 1e300})
        if math.isfinite(max(problem.endurance)) and brute_force(unlimited, primary, method, alpha).primary < \
                best.primary - 1e-6:
            kinds["endurance binds"] += 1
    assert kinds["infeasible"] >= 20 and kinds["feasible"] >= 120, kinds
    assert kinds["endurance binds"] >= 5 and kinds["replanning"] >= 15 and kinds["robust"] >= 8, kinds


@pytest.mark.slow
def test_fast_equals_paper_on_three_targets() -> None:
    """With n = 3 (beyond the brute force) the fast optimum equals the paper model's (per-vehicle and shared times)."""
    for seed in (27, 28):  # seeds the paper's model proves within about 15 s with HiGHS (most take far longer)
        rng = np.random.default_rng(seed)
        problem = Problem.from_table(random_table(rng, 3, 4, per_vehicle=bool(seed % 2)))
        fast = solve(problem, Settings(formulation="fast", solver="cbc"))
        paper = solve(problem, Settings(formulation="paper", solver="highs"))
        assert fast.status.value == paper.status.value == "optimal"
        assert fast.objective == pytest.approx(paper.objective, rel=1e-6, abs=1e-6)
        assert validate_plan(problem, fast) == []


CASES = {1: (5.415, {("classify", 1), ("attack", 1), ("verify", 2)}),
         2: (6.24, {("classify", 1), ("attack", 1), ("verify", 2)}),
         3: (5.744, {("classify", 1), ("attack", 2), ("verify", 3)})}


@pytest.mark.parametrize("solver", ["cbc", "highs", "bonmin"])
@pytest.mark.parametrize("case", [1, 2, 3])
def test_paper_cases_on_every_solver(case: int, solver: str) -> None:
    """The seed's three cases give J = 5.415, 6.24, 5.744 and FORMULATION.md's assignment with every solver."""
    problem = Problem.from_file(EXAMPLES / f"paper-case{case}.json")
    plan = solve(problem, Settings(formulation="fast", solver=solver))
    value, assignment = CASES[case]
    assert plan.status.value == "optimal"
    assert plan.objective == pytest.approx(value, abs=1e-6)
    assert {(t.task.label, t.vehicle + 1) for t in plan.tasks} == assignment
    assert plan.model.formulation == "fast"


def _lp_bound(problem: Problem, name: str) -> float:
    settings = Settings(formulation=name)
    model = formulation(name)(make_instance(problem, settings), settings)
    res = solve_milp(model.milp, "highs", relax=True)
    assert res.status == "optimal"
    return res.objective


def test_lp_relaxation_is_tighter_than_the_papers() -> None:
    """The fast model's LP relaxation bound is >= the paper model's on small instances and strictly higher on the
    seed's second case (paper: the big-M rows let the LP ignore the delay; fast: each route carries its own)."""
    problem = Problem.from_file(EXAMPLES / "paper-case2.json")
    paper, fast = _lp_bound(problem, "paper"), _lp_bound(problem, "fast")
    assert fast > paper + 0.1
    assert fast <= 6.24 + 1e-6  # still a bound on the optimum
    for seed in range(4):
        rng = np.random.default_rng(300 + seed)
        problem = Problem.from_table(random_table(rng, 2, 3, per_vehicle=True))
        optimum = solve(problem, Settings(formulation="fast")).objective
        paper, fast = _lp_bound(problem, "paper"), _lp_bound(problem, "fast")
        assert paper - 1e-6 <= fast <= optimum + 1e-6


@pytest.mark.slow
def test_the_heuristic_alone_reaches_a_10_by_15_optimum() -> None:
    """Seed 3 of the 10 x 15 benchmark (benchmarks/planner.py): the local search, without a clock (12 perturbations
    without a gain), ends on the optimum the window search proves, 11.56555 (each scan going on from its last
    improving neighbour; restarting every scan from the first ended on 12.2237)."""
    from planner.heuristic import incumbent  # noqa: PLC0415

    problem = Problem.from_table(benchmark_table(3, 10, 15))
    _, evaluation = incumbent(make_instance(problem, Settings()), patience=12, budget_s=math.inf)
    assert evaluation.cost == pytest.approx(11.56555, abs=1e-9)


def test_a_generated_scenarios_routes_are_enumerated_whole() -> None:
    """The table `avops run` plans for generated scenario 7 (5 targets in one area, 8 vehicles around it: short legs
    between targets make long routes cheap): under the heuristic's value (3689.91, no clock) 33 298 routes are
    enumerated, past the old cap of 30 000, which left the model incomplete (the heuristic got the time and the
    plan a 20-25 % gap on seeds 3, 5, 11, 47); whole, the window search proves seeds 5, 11 and 47 in 33-48 s."""
    from mission.scenario import flight_time_table, parse_scenario  # noqa: PLC0415 (a table of avops run's)
    from mission.scenario_gen import generate_scenario  # noqa: PLC0415
    from planner.heuristic import incumbent  # noqa: PLC0415
    from planner.solve import Start  # noqa: PLC0415

    sc = parse_scenario(generate_scenario(7))
    inst = make_instance(flight_time_table(sc, method="model", seed=sc.environment.seed), Settings())
    found = incumbent(inst, patience=12, budget_s=math.inf)
    assert found is not None
    model = formulation("fast")(inst, Settings(), Start(found, None))
    assert model.complete


def test_time_limit_returns_a_valid_incumbent() -> None:
    """With a time limit far too short to prove a 5 x 8 instance, fast returns a valid plan (the heuristic's or
    the solver's incumbent, status feasible) with a proven gap, or proves it; never nothing."""
    rng = np.random.default_rng(5)
    problem = Problem.from_table(random_table(rng, 5, 8, per_vehicle=True))
    plan = solve(problem, Settings(formulation="fast", solver="cbc", time_limit_s=0.3))
    assert validate_plan(problem, plan) == []
    assert plan.status.value in ("optimal", "feasible")
    assert plan.solver.gap is not None and plan.solver.bound is not None
    assert plan.solver.bound <= plan.objective + 1e-9
    if plan.status.value == "optimal":
        assert plan.solver.gap == 0.0


def test_cli_plans_with_fast_on_every_solver(tmp_path: Path) -> None:
    """`avops plan --formulation fast --json` prints the plan of the first case with each solver."""
    for solver in ("cbc", "highs", "bonmin"):
        out = subprocess.run([sys.executable, "-m", "mission", "plan", str(EXAMPLES / "paper-case1.json"),
                              "--formulation", "fast", "--solver", solver, "--json"],
                             capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert out.returncode == 0, out.stderr
        data = json.loads(out.stdout)
        assert data["objective"] == pytest.approx(5.415, abs=1e-6)
        assert data["model"]["formulation"] == "fast"


def test_identical_vehicles_keep_the_optimum() -> None:
    """Vehicles with the same times from one base are interchangeable: the symmetry rows that order their route
    choices keep the brute force's optimum (every solver), and the incumbent is reordered to satisfy them."""
    rng = np.random.default_rng(77)
    for n, w in ((1, 3), (2, 4), (2, 3)):
        table = random_table(rng, n, w, per_vehicle=False)
        base = table["flight_time"][n]
        table["flight_time"][n:] = [list(base) for _ in range(w)]
        problem = Problem.from_table(table)
        best = brute_force(problem)
        settings = Settings(formulation="fast")
        model = formulation("fast")(make_instance(problem, settings), settings)
        m = model.milp
        signs: dict[int, set] = {}
        for r, c, a in zip(m.a_row, m.a_col, m.a_val):
            signs.setdefault(int(r), set()).add((m.names[c][0], a > 0))
        # Symmetry rows: route choices only (no delay, no t_f), ranks of one vehicle minus another's.
        ordered = [r for r, sg in signs.items() if {k for k, _ in sg} == {"y"} and {b for _, b in sg} == {True, False}]
        assert len(ordered) == w - 1
        for solver in ("cbc", "highs", "bonmin"):
            plan = solve(problem, Settings(formulation="fast", solver=solver))
            assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6)
            assert validate_plan(problem, plan) == []
