"""Every plan's proven bound and gap: bound <= the true optimum (brute force, or a long solve) whether or not the
time limit struck, for every formulation and solver; --gap stops within the gap asked for; progress reports."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brute_force import brute_force, random_table
from planner import InfeasibleError, Problem, Progress, Settings, make_instance, solve, validate_plan
from planner.bounds import _min_assignment, combinatorial_bound
from tests.plans import benchmark_table

ROOT = Path(__file__).resolve().parents[1]

# (formulation, solver, time limit s, gap): no limit; a limit that strikes before anything is solved; a paper
# model cut short; a gap to stop at.
CONFIGS = [("fast", "cbc", None, None), ("fast", "highs", 1e-3, None), ("paper", "cbc", 0.05, None),
           ("fast", "cbc", None, 0.3), ("paper", "highs", None, 0.2), ("fast", "bonmin", 1e-3, None)]


def _instance(seed: int) -> tuple[Problem, str]:
    rng = np.random.default_rng(9100 + seed)
    n = int(rng.integers(1, 3))
    w = int(rng.integers(n + 1, 5))
    table = random_table(rng, n, w, per_vehicle=bool(rng.random() < 0.6), fuzzy=bool(rng.random() < 0.2))
    if rng.random() < 0.2:
        table["endurance"] = round(float(rng.uniform(6, 20)), 1)
    return Problem.from_table(table), ["makespan", "makespan", "flight-time"][seed % 3]


def _check(problem: Problem, plan, optimum: float, gap: float | None, what: str) -> None:
    s = plan.solver
    assert validate_plan(problem, plan) == [], what
    assert s.bound is not None and s.gap is not None, what
    tol = 1e-6 * (1 + abs(optimum))
    assert s.bound <= optimum + tol, f"{what}: bound {s.bound} above the optimum {optimum}"
    assert s.bound <= plan.objective + tol and plan.objective >= optimum - tol, what
    assert s.gap == pytest.approx(max(0.0, plan.objective - s.bound) / abs(plan.objective), abs=1e-9), what
    if plan.status.value == "optimal":
        assert plan.objective == pytest.approx(optimum, rel=1e-6, abs=1e-6) and s.gap == 0.0, what
    if gap is not None and plan.status.value == "feasible" and not any("time limit" in n for n in plan.notes):
        assert s.gap <= gap + 1e-9, what


@pytest.mark.slow
def test_bound_is_below_the_brute_force_optimum_on_every_solver_with_and_without_a_limit() -> None:
    """On 40 seeded instances (n <= 2, w <= 4; makespan and flight-time; crisp and fuzzy; tight endurance) every
    plan of every configuration (fast and paper; cbc, highs, bonmin; no limit, a limit that strikes at once, a
    gap) carries a bound <= the brute-force optimum and the gap (objective - bound) / objective; a plan proven
    optimal is the optimum, and a plan stopped by --gap is within it."""
    struck = proven = 0
    for seed in range(40):
        problem, objective = _instance(seed)
        best = brute_force(problem, objective)
        for k, (form, solver, limit, gap) in enumerate(CONFIGS):
            if solver == "bonmin" and seed % 4:
                continue  # Bonmin is the slow one: every fourth instance
            settings = Settings(objective=objective, solver=solver, formulation=form, time_limit_s=limit, gap=gap)
            what = f"seed {seed} {objective} {form}/{solver} limit {limit} gap {gap}"
            try:
                plan = solve(problem, settings)
            except InfeasibleError:
                assert not best.feasible or limit is not None, what
                continue
            assert best.feasible, what
            _check(problem, plan, best.primary, gap, what)
            struck += plan.status.value == "feasible" and limit is not None
            proven += plan.status.value == "optimal"
        if problem.times[..., 0].tolist() != problem.times[..., 2].tolist():  # fuzzy: robust too, cut at once
            alpha = [0.0, 0.5, 1.0][seed % 3]
            robust = brute_force(problem, objective, "robust", alpha)
            try:
                plan = solve(problem, Settings(objective=objective, fuzzy="robust", alpha=alpha, time_limit_s=1e-3))
            except InfeasibleError as exc:
                assert not robust.feasible or "time limit" in str(exc), f"seed {seed} robust: {exc}"
                continue
            assert robust.feasible, f"seed {seed} robust"
            _check(problem, plan, robust.primary, None, f"seed {seed} robust alpha {alpha}")
    assert struck >= 20 and proven >= 60, (struck, proven)


def test_combinatorial_bound_is_below_the_optimum() -> None:
    """avops's own bound before any model (each task's earliest time, the assignment of tasks to vehicles'
    positions, the bottleneck for t_f) never exceeds the brute-force optimum: crisp, expected and robust, makespan
    and flight-time, replanning tables included."""
    checked = 0
    for seed in range(60):
        rng = np.random.default_rng(9500 + seed)
        n = int(rng.integers(1, 3))
        table = random_table(rng, n, int(rng.integers(n + 1, 5)), per_vehicle=bool(seed % 2), fuzzy=seed % 3 == 0)
        if seed % 5 == 0:
            table["done"] = [{"target": 1, "task": "classify", "vehicle": 1, "time": -1.0}]
        problem = Problem.from_table(table)
        for objective in ("makespan", "flight-time"):
            for fuzzy, alpha in (("expected", 1.0), ("robust", [0.0, 0.5, 1.0][seed % 3])):
                best = brute_force(problem, objective, fuzzy, alpha)
                if not best.feasible:
                    continue
                inst = make_instance(problem, Settings(objective=objective, fuzzy=fuzzy, alpha=alpha))
                bound = combinatorial_bound(inst, flight_time=objective == "flight-time")
                assert bound <= best.primary + 1e-9 * (1 + abs(best.primary)), (seed, objective, fuzzy, alpha)
                checked += 1
    assert checked >= 150


@pytest.mark.slow
def test_bound_of_a_cut_solve_is_below_the_long_solves_optimum() -> None:
    """A 5 x 8 benchmark instance cut at 0.5 s and at 2 s (cbc, highs) carries a bound <= the optimum that a
    solve without a limit proves; the progress reports never lose ground (incumbent falls, bound rises)."""
    problem = Problem.from_table(benchmark_table(0, 5, 8))
    exact = solve(problem, Settings())
    assert exact.status.value == "optimal"
    for solver, limit in (("cbc", 0.5), ("highs", 2.0), ("cbc", 2.0)):
        seen: list[Progress] = []
        plan = solve(problem, Settings(solver=solver, time_limit_s=limit), progress=seen.append)
        _check(problem, plan, exact.objective, None, f"{solver} limit {limit}")
        assert seen and all(a.bound <= b.bound + 1e-12 for a, b in zip(seen, seen[1:]))
        incumbents = [p.incumbent for p in seen if p.incumbent is not None]
        assert all(a >= b - 1e-12 for a, b in zip(incumbents, incumbents[1:]))
        assert plan.solver.bound >= seen[-1].bound - 1e-9 or plan.status.value == "optimal"


def test_gap_flag_on_the_command_line(tmp_path: Path) -> None:
    """`avops plan --gap 0.5 --json` stops within 50 % and writes the bound and the gap; a gap outside [0, 1)
    is a usage error (exit 2)."""
    table = tmp_path / "t.json"
    table.write_text(json.dumps(benchmark_table(1, 4, 6)))
    out = subprocess.run([sys.executable, "-m", "mission", "plan", str(table), "--gap", "0.5", "--json"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["solver"]["gap"] <= 0.5 and data["solver"]["bound"] <= data["objective"]
    bad = subprocess.run([sys.executable, "-m", "mission", "plan", str(table), "--gap", "1.5"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 2 and "--gap" in bad.stderr


def test_min_assignment_is_the_least_cost_matching() -> None:
    """The assignment inside the combinatorial bound: on 400 random matrices (rows <= columns, inf where a row may
    not take a column, ties and zeros) the least Σ cost over every injection of rows into columns, inf if none."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        k = int(rng.integers(1, 7))
        m = int(rng.integers(1, k + 1))
        cost = rng.choice([0.0, 1.0, 2.5, 4.0], size=(m, k)) if trial % 2 else rng.random((m, k)) * 10.0
        cost[rng.random((m, k)) < rng.random() * 0.6] = math.inf
        best = min((sum(cost[r, c] for r, c in enumerate(cols)) for cols in itertools.permutations(range(k), m)),
                   default=math.inf)
        assert _min_assignment(cost) == pytest.approx(best, rel=1e-12, abs=1e-12), (trial, cost)
