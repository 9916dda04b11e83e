"""solve() against the brute-force planner on seeded random instances, including replanning tables."""

from __future__ import annotations

import numpy as np
import pytest

from brute_force import brute_force, random_table
from planner import InfeasibleError, Problem, Settings, solve, validate_plan
from planner.problem import Task


def _instance(seed: int) -> tuple[dict, str, str]:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3))
    # Mostly enough vehicles (w >= n + 1), some too few: those are infeasible by the count.
    w = int(rng.integers(n + 1, 5)) if rng.random() < 0.85 else int(rng.integers(1, n + 1))
    endurance = None
    roll = rng.random()
    if roll < 0.2:
        endurance = round(float(rng.uniform(4, 20)), 1)  # sometimes too short: infeasible or binding
    elif roll < 0.35:
        endurance = [round(float(rng.uniform(6, 30)), 1) for _ in range(w)]
    table = random_table(rng, n, w, per_vehicle=bool(rng.random() < 0.6), endurance=endurance)
    objective = ["makespan", "makespan", "flight-time"][seed % 3]
    solver = "cbc" if (seed // 3) % 3 == 0 else "highs"  # HiGHS is the quicker of the two on these tiny models
    return table, objective, solver


def _agree(problem: Problem, objective: str, solver: str, fuzzy: str = "expected", alpha: float = 1.0):
    best = brute_force(problem, objective, fuzzy, alpha)
    try:
        plan = solve(problem, Settings(objective=objective, solver=solver, fuzzy=fuzzy, alpha=alpha))
    except InfeasibleError:
        assert not best.feasible, "solve says infeasible, brute force found a plan"
        return None
    assert best.feasible, "solve found a plan, brute force none"
    assert validate_plan(problem, plan) == []
    assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6)
    if objective == "flight-time":
        mk = plan.makespan + problem.task_weight * sum(t.time for t in plan.tasks)
        assert mk == pytest.approx(best.makespan_objective, rel=1e-6, abs=1e-6)
    return plan


def test_brute_force_agrees_with_solve_on_120_random_instances() -> None:
    """On 120 seeded instances (n <= 2, w <= 4, shared and per-vehicle-per-task times, some infeasible, makespan and
    flight-time objectives, cbc and highs) solve's optimum equals the brute force's and its plans are valid."""
    infeasible = feasible = 0
    for seed in range(120):
        table, objective, solver = _instance(seed)
        plan = _agree(Problem.from_table(table), objective, solver)
        if plan is None:
            infeasible += 1
        else:
            feasible += 1
    assert infeasible >= 10 and feasible >= 80  # both kinds are really exercised


def _replan_table(seed: int) -> dict:
    """A random table with a random prefix of each target's tasks marked done (times <= 0)."""
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(1, 3))
    w = int(rng.integers(2, 5))
    table = random_table(rng, n, w, per_vehicle=bool(rng.random() < 0.5),
                         separation=round(float(rng.uniform(0.2, 3.0)), 2))
    done = []
    for j in range(n):
        k_done = int(rng.integers(0, 4))  # none, classify, classify + attack, or all three
        t = -round(float(rng.uniform(0.5, 5.0)), 2)
        for k in range(k_done):
            vehicle = int(rng.integers(1, w + 1)) if rng.random() < 0.7 else None
            if k == 1:
                vehicle = None if rng.random() < 0.5 else vehicle  # an attacker is usually gone
            done.append({"target": j + 1, "task": ["classify", "attack", "verify"][k], "vehicle": vehicle,
                         "time": t})
            # Close to now, so the separation after a done task really binds sometimes.
            t = min(0.0, round(t + float(rng.uniform(0.0, 4.0)), 2))
    table["done"] = done
    table["clock_s"] = round(float(rng.uniform(10, 900)), 1)
    return table


def test_replanning_tables_agree_with_brute_force() -> None:
    """On 40 replanning tables, plans never redo done tasks, keep precedence and separation after them (a classifier
    never verifies its target) and equal the brute force's optimum; clock_s is carried into the plan."""
    checked = 0
    for seed in range(40):
        table = _replan_table(seed)
        problem = Problem.from_table(table)
        objective = ["makespan", "flight-time", "makespan", "survivors"][seed % 4]
        plan = _agree(problem, objective if objective != "survivors" else "makespan", "highs" if seed % 2 else "cbc")
        if plan is None:
            continue
        checked += 1
        done = {(d.target, d.task): d for d in problem.done}
        for t in plan.tasks:
            assert (t.target, t.task) not in done
            if t.task > Task.CLASSIFY and (t.target, Task(t.task - 1)) in done:
                assert t.time >= done[(t.target, Task(t.task - 1))].time + problem.separation - 1e-9
            if t.task == Task.VERIFY:
                for k in (Task.CLASSIFY, Task.ATTACK):
                    d = done.get((t.target, k))
                    assert d is None or d.vehicle != t.vehicle
        assert plan.clock_s == table["clock_s"]
        assert plan.done == problem.done
    assert checked >= 30


def test_robust_plans_agree_with_brute_force_at_every_alpha() -> None:
    """Robust alpha-cut plans on fuzzy instances equal the brute force's robust optimum (alpha 0, 0.5, 1)."""
    for seed in range(6):
        rng = np.random.default_rng(500 + seed)
        n = int(rng.integers(1, 3))
        w = n + 1
        problem = Problem.from_table(random_table(rng, n, w, per_vehicle=True, fuzzy=True))
        alpha = [0.0, 0.5, 1.0][seed % 3]
        _agree(problem, "makespan", "highs", fuzzy="robust", alpha=alpha)
        _agree(problem, "makespan", "cbc", fuzzy="expected")
