"""The search over makespan windows (planner/solve.py step 3): the brute force's optimum with windows split to the
smallest, and a bound <= the optimum whichever step the time limit strikes at; replanning from a surviving plan."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from brute_force import brute_force, random_table
from planner import InfeasibleError, Problem, Settings, solve, validate_plan

solve_module = importlib.import_module("planner.solve")  # the package exports the function under the same name


def _instance(seed: int) -> Problem:
    rng = np.random.default_rng(9700 + seed)
    n = int(rng.integers(1, 3))
    w = int(rng.integers(n + 1, 5))
    table = random_table(rng, n, w, per_vehicle=bool(rng.random() < 0.7), fuzzy=bool(rng.random() < 0.3))
    if rng.random() < 0.2:
        table["endurance"] = round(float(rng.uniform(8, 20)), 1)
    return Problem.from_table(table)


@pytest.fixture
def split_windows(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every window wider than 1e-3 of the makespan is halved (tiny instances would go to the solver whole)."""
    monkeypatch.setattr(solve_module, "WINDOW_SHARE", 1e-3)
    monkeypatch.setattr(solve_module, "WINDOW_ROUTES", 0)


def test_windows_find_the_brute_force_optimum(split_windows: None) -> None:
    """On 40 seeded instances (n <= 2, w <= 4, crisp and fuzzy (expected and robust), some tight endurance) the
    search over windows, split to the smallest, proves the brute force's optimum on cbc and highs."""
    searched = 0
    for seed in range(40):
        problem = _instance(seed)
        fuzzy = "robust" if seed % 4 == 3 else "expected"
        best = brute_force(problem, "makespan", fuzzy, 0.5)
        for solver in ("cbc", "highs"):
            phases: list[str] = []
            try:
                plan = solve(problem, Settings(solver=solver, fuzzy=fuzzy, alpha=0.5),
                             progress=lambda p: phases.append(p.phase))
            except InfeasibleError:
                assert not best.feasible, f"seed {seed} {solver}"
                continue
            assert best.feasible and validate_plan(problem, plan) == [], f"seed {seed} {solver}"
            assert plan.status.value == "optimal" and plan.solver.gap == 0.0, f"seed {seed} {solver}"
            assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6), f"seed {seed} {solver}"
            searched += "windows" in phases
    assert searched >= 20, searched  # the windows, not the heuristic's proof, decided most of them


@pytest.mark.parametrize("strike", [1, 3, 5, 8, 13])
def test_bound_holds_whenever_the_limit_strikes(split_windows: None, monkeypatch: pytest.MonkeyPatch,
                                                 strike: int) -> None:
    """The time limit striking at the `strike`-th deadline check (before the model, between windows, after a
    window's LP) leaves a valid plan whose bound is <= the brute force's optimum and whose gap is its own."""
    struck = 0
    for seed in range(0, 40, 2):
        problem = _instance(seed)
        best = brute_force(problem, "makespan")
        if not best.feasible:
            continue
        calls = [0]
        expired = solve_module._expired

        def strikes(track) -> bool:
            calls[0] += 1
            return calls[0] >= strike or expired(track)

        monkeypatch.setattr(solve_module, "_expired", strikes)
        phases: list[str] = []
        plan = solve(problem, Settings(solver="cbc"), progress=lambda p: phases.append(p.phase))
        monkeypatch.setattr(solve_module, "_expired", expired)
        s = plan.solver
        tol = 1e-6 * (1 + abs(best.primary))
        assert validate_plan(problem, plan) == [], seed
        assert s.bound <= best.primary + tol and plan.objective >= best.primary - tol, (seed, s.bound, best.primary)
        assert s.gap == pytest.approx(max(0.0, plan.objective - s.bound) / abs(plan.objective), abs=1e-9), seed
        if plan.status.value == "optimal":
            assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6), seed
        struck += plan.status.value == "feasible" and "windows" in phases
    assert struck >= (3 if strike >= 3 else 0), struck  # cut short inside the window search


def test_gap_stops_the_windows_within_it(split_windows: None) -> None:
    """--gap G: the windows stop once none can hold a plan better than (1 - G) times the incumbent; the plan's
    bound is <= the optimum and its gap <= G."""
    for seed in range(0, 40, 3):
        problem = _instance(seed)
        best = brute_force(problem, "makespan")
        if not best.feasible:
            continue
        plan = solve(problem, Settings(solver="cbc", gap=0.05))
        assert plan.solver.bound <= best.primary + 1e-6 * (1 + abs(best.primary)), seed
        assert plan.solver.gap <= 0.05 + 1e-9 and plan.objective <= best.primary * 1.06 + 1e-6, seed
