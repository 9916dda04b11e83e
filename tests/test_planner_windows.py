"""The search over makespan windows (planner/solve.py step 3): the brute force's optimum with windows split to the
smallest, and a bound <= the optimum whichever step the time limit strikes at; replanning from a surviving plan."""

from __future__ import annotations

import importlib
import math
import re

import numpy as np
import pytest

from brute_force import brute_force, random_table
from planner import InfeasibleError, Plan, Problem, Settings, solve, surviving_routes, validate_plan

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


def test_task_time_splits_find_the_brute_force_optimum(monkeypatch: pytest.MonkeyPatch,
                                                        caplog: pytest.LogCaptureFixture) -> None:
    """Every window narrow from the start and the solver's first look next to nothing: the windows are split on
    task times (boxes) until their LPs close them or average no task, and still prove the brute force's optimum
    on 40 seeded instances (crisp and fuzzy, some tight endurance)."""
    monkeypatch.setattr(solve_module, "WINDOW_SHARE", 10.0)
    monkeypatch.setattr(solve_module, "WINDOW_ROUTES", 0)
    monkeypatch.setattr(solve_module, "WINDOW_FIRST_S", 1e-3)
    caplog.set_level("DEBUG", logger="planner.solve")
    for seed in range(40):
        problem = _instance(seed)
        fuzzy = "robust" if seed % 4 == 3 else "expected"
        best = brute_force(problem, "makespan", fuzzy, 0.5)
        try:
            plan = solve(problem, Settings(solver="cbc", fuzzy=fuzzy, alpha=0.5))
        except InfeasibleError:
            assert not best.feasible, seed
            continue
        assert best.feasible and validate_plan(problem, plan) == [], seed
        assert plan.status.value == "optimal" and plan.solver.gap == 0.0, seed
        assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6), seed
    assert sum(" split on " in r for r in caplog.messages) >= 20, "the windows were not split on task times"


def _assert_bounded_by(problem: Problem, plan: Plan, optimum: float, seed: int) -> None:
    """A valid plan whose proven bound is at most the brute-force optimum and whose objective is at least it, with the
    gap it reports; an optimal one at the optimum."""
    s = plan.solver
    tol = 1e-6 * (1 + abs(optimum))
    assert validate_plan(problem, plan) == [], seed
    assert s.bound <= optimum + tol and plan.objective >= optimum - tol, (seed, s.bound, optimum)
    assert s.gap == pytest.approx(max(0.0, plan.objective - s.bound) / abs(plan.objective), abs=1e-9), seed
    if plan.status.value == "optimal":
        assert plan.objective == pytest.approx(optimum, rel=1e-6, abs=1e-6), seed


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
        _assert_bounded_by(problem, plan, best.primary, seed)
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


def test_surviving_routes_map_a_plan_onto_a_replanning_table() -> None:
    """The routes of a plan, mapped by the names in both tables' meta onto a replanning table that lost a vehicle
    and a target and lists the rest in another order; without names, by number."""
    names = {"vehicles": [{"name": "a"}, {"name": "b"}, {"name": "c"}], "targets": [{"name": "t1"}, {"name": "t2"}]}
    rng = np.random.default_rng(3)
    first = Problem.from_table(random_table(rng, 2, 3, per_vehicle=True) | {"meta": names})
    plan = solve(first, Settings(solver="cbc"))
    by_name = {plan.meta["vehicles"][r.vehicle]["name"]: [(plan.meta["targets"][x.target]["name"], x.task)
                                                         for x in r.visits] for r in plan.routes}
    table = random_table(rng, 1, 2, per_vehicle=True) | {"meta": {"vehicles": ["c", "a"], "targets": ["t2"]}}
    later = Problem.from_table(table)
    assert surviving_routes(plan, later) == tuple(tuple((0, k) for t, k in by_name[v] if t == "t2") for v in "ca")
    unnamed = Problem.from_table(random_table(rng, 2, 3, per_vehicle=True))
    assert surviving_routes(plan, unnamed) == tuple(tuple((x.target, x.task) for x in r.visits) for r in plan.routes)


def test_a_replan_from_the_surviving_plan_is_the_brute_force_optimum() -> None:
    """Replanning tables (a prefix of each target's tasks done, a vehicle gone) solved from what survives of the
    plan being flown (the heuristic repairs it: the done classify and the lost vehicle's visits go) give the brute
    force's optimum, proven."""
    checked = 0
    for seed in range(20):
        rng = np.random.default_rng(9900 + seed)
        n, w = int(rng.integers(1, 3)), int(rng.integers(3, 5))
        table = random_table(rng, n, w, per_vehicle=True)
        table["meta"] = {"vehicles": [f"v{i}" for i in range(w)], "targets": [f"t{j}" for j in range(n)]}
        try:
            plan = solve(Problem.from_table(table), Settings(solver="cbc"))
        except InfeasibleError:
            continue
        # The vehicle 0 is lost; target 0's classify is done; the rest keep their numbers shifted down by one.
        later = _without_vehicle(table, 0)
        later["done"] = [{"target": 1, "task": "classify", "vehicle": None, "time": -1.0}]
        later["clock_s"] = 5.0
        later["meta"] = {"vehicles": table["meta"]["vehicles"][1:], "targets": table["meta"]["targets"]}
        problem = Problem.from_table(later)
        best = brute_force(problem, "makespan")
        start = surviving_routes(plan, problem)
        assert len(start) == w - 1
        try:
            replan = solve(problem, Settings(solver="cbc"), start=start)
        except InfeasibleError:
            assert not best.feasible, seed
            continue
        assert best.feasible and validate_plan(problem, replan) == [], seed
        assert replan.status.value == "optimal" and replan.objective == pytest.approx(best.primary, rel=1e-6), seed
        checked += 1
    assert checked >= 10, checked


def _without_vehicle(table: dict, v: int) -> dict:
    """A by_vehicle table without vehicle v (its times and its source's row in the others' matrices)."""
    n = table["targets"]
    rows = [m for m in range(n + table["vehicles"]) if m != n + v]
    by_vehicle = [{task: [matrix[m] for m in rows] for task, matrix in times.items()}
                  for u, times in enumerate(table["by_vehicle"]) if u != v]
    return table | {"vehicles": table["vehicles"] - 1, "by_vehicle": by_vehicle}


def test_a_window_cut_short_is_split_and_the_bound_holds(split_windows: None, monkeypatch: pytest.MonkeyPatch,
                                                          caplog: pytest.LogCaptureFixture) -> None:
    """A window the solver cannot settle in its share of the time (here next to none) is split rather than left
    to hold the limit; whatever remains open when the limit strikes, the bound is <= the brute force's optimum
    (seed 2 is one whose windows' LPs leave some to the solver)."""
    monkeypatch.setattr(solve_module, "WINDOW_TIME_SHARE", 1e-12)
    monkeypatch.setattr(solve_module, "WINDOW_MIN_S", 0.0)
    monkeypatch.setattr(solve_module, "WINDOW_FIRST_S", 1.0)  # narrow windows go to the solver before a split
    caplog.set_level("INFO", logger="planner.solve")
    for seed in (2, 3, 6, 9, 12):
        problem = _instance(seed)
        best = brute_force(problem, "makespan")
        if not best.feasible:
            continue
        plan = solve(problem, Settings(solver="cbc", time_limit_s=1.5))
        assert validate_plan(problem, plan) == [], seed
        assert plan.solver.bound <= best.primary + 1e-6 * (1 + abs(best.primary)), seed
        assert plan.objective >= best.primary - 1e-6 * (1 + abs(best.primary)), seed
    cut = [r for r in caplog.messages if r.startswith("window [") and (": no_solution in" in r or ": feasible in" in r)]
    assert cut, "no window was cut short"


def test_priced_window_lps_agree_with_a_cold_solve(split_windows: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every window LP priced from its parent window's master (planner.milp.solve_lp) has the status and optimum
    that CasADi's HiGHS gives it from scratch over all columns, and its Lagrangian bound is at most that optimum
    and within 1e-7 of it, on 24 seeded instances split to the smallest windows."""
    from planner import milp  # noqa: PLC0415 (the solver module, loaded with planner.solve)

    warm_calls, raws = [], []
    original = milp.solve_lp

    def checked(m, start=None, time_limit_s=None):
        res, out = original(m, start, time_limit_s)
        if start is not None:
            cold = milp.solve_milp(m, "highs", relax=True)
            warm_calls.append((res.status, res.objective, res.bound, cold.status, cold.objective))
            raws.append(res.raw_status)
        return res, out

    monkeypatch.setattr(solve_module, "solve_lp", checked)
    # Tiny LPs: every master starts from its parent's columns, and one column enters per round.
    monkeypatch.setattr(milp, "FULL_SHARE", 1.0)
    monkeypatch.setattr(milp, "PRICE_BATCH", 1)
    for seed in range(24):
        try:
            solve(_instance(seed), Settings(solver="highs"))
        except InfeasibleError:
            continue
    assert len(warm_calls) >= 50, len(warm_calls)
    # Masters smaller than their LP, and infeasibility proven by a master's dual ray over every column.
    sizes = [tuple(map(int, m.groups())) for m in (re.search(r"priced, (\d+) of (\d+) columns", raw) for raw in raws)
             if m]
    assert sum(k < n for k, n in sizes) >= 20, sizes[:5]
    assert sum("a dual ray proves it" in raw for raw in raws) >= 5, raws[:5]
    for status, obj, bound, cold_status, cold_obj in warm_calls:
        assert status == cold_status
        if status == "optimal":
            assert obj == pytest.approx(cold_obj, rel=1e-7, abs=1e-7)
            assert cold_obj - 1e-7 * (1 + abs(cold_obj)) <= bound <= cold_obj + 1e-9 * (1 + abs(cold_obj))


def test_a_model_cut_short_is_built_again_from_a_better_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    """The route enumeration capped at 40 routes and the first heuristic plan its greedy one (its cap 0 s): where
    the greedy plan's value leaves too many routes, the model cut short is built again once the heuristic, gone
    on from its plan, has gained; where it is then complete, the windows prove the brute force's optimum; every
    plan's bound is <= the optimum whatever happened."""
    monkeypatch.setattr(solve_module, "HEURISTIC_CAP_S", 0.0)
    monkeypatch.setattr(solve_module, "RETRY_MIN_S", 0.5)
    monkeypatch.setattr(importlib.import_module("planner.routes"), "MAX_ROUTES", 40)
    retried = 0
    for seed in range(40):
        problem = _instance(seed)
        best = brute_force(problem, "makespan")
        if not best.feasible:
            continue
        phases: list[str] = []
        plan = solve(problem, Settings(solver="cbc", time_limit_s=3.0), progress=lambda p: phases.append(p.phase))
        _assert_bounded_by(problem, plan, best.primary, seed)
        if "model cut short" in phases and "model built" in phases[phases.index("model cut short"):]:
            retried += 1
            assert plan.status.value == "optimal", (seed, phases)
    assert retried >= 3, retried


def test_reduced_cost_fixing_pins_a_covering_lp() -> None:
    """min x1 + 2 x2 + 3 x3, x1 + x2 + x3 = 1, binary: the LP's dual 1 leaves reduced costs (0, 1, 2), so for plans
    of value <= 2.5 x3 (it would raise the bound by 2 > 1.5) is 0 and x2 (by 1) stays free."""
    from planner import milp  # noqa: PLC0415 (the solver module, loaded with planner.solve)

    m = milp.Milp(cost=np.array([1.0, 2.0, 3.0]), a_row=np.zeros(3, dtype=int), a_col=np.arange(3),
                  a_val=np.ones(3), row_lb=np.array([1.0]), row_ub=np.array([1.0]), var_lb=np.zeros(3),
                  var_ub=np.ones(3), integer=np.ones(3, dtype=bool))
    res, _ = milp.solve_lp(m)
    assert res.bound == pytest.approx(1.0) and res.reduced_cost == pytest.approx([0.0, 1.0, 2.0])
    lb, ub = milp.fixed_by_reduced_cost(m, res, 2.5)
    assert lb.tolist() == [0.0, 0.0, 0.0] and ub.tolist() == [1.0, 1.0, 0.0]
    lb, ub = milp.fixed_by_reduced_cost(m, res, 1.5)
    assert ub.tolist() == [1.0, 0.0, 0.0]


def test_reduced_cost_fixing_keeps_every_solution_under_the_cap() -> None:
    """On 60 seeded binary programs (8 variables, a covering row, two knapsack rows, one continuous variable
    linked to a binary) every solution of value <= cap, enumerated, lies within the bounds the LP's reduced costs
    prove for that cap; and the bounds do cut (some variable fixed in most programs)."""
    from itertools import product  # noqa: PLC0415

    from planner import milp  # noqa: PLC0415 (the solver module, loaded with planner.solve)

    cut = 0
    for seed in range(60):
        rng = np.random.default_rng(4200 + seed)
        k = 8
        cost = np.append(rng.uniform(1, 10, k).round(2), 0.5)  # x8 continuous in [0, 3], x8 <= 3 x0
        rows, cols, vals, lo, hi = [], [], [], [], []
        for r, (coef, b_lo, b_hi) in enumerate([(np.ones(k), 3.0, math.inf),
                                                (rng.uniform(0, 5, k).round(1), -math.inf, 12.0),
                                                (rng.uniform(0, 5, k).round(1), -math.inf, 14.0)]):
            rows += [r] * k
            cols += list(range(k))
            vals += coef.tolist()
            lo.append(b_lo)
            hi.append(b_hi)
        rows += [3, 3, 4, 4]  # x8 - 3 x0 <= 0; x8 + x1 >= 1
        cols += [8, 0, 8, 1]
        vals += [1.0, -3.0, 1.0, 1.0]
        lo += [-math.inf, 1.0]
        hi += [0.0, math.inf]
        m = milp.Milp(cost=cost, a_row=np.array(rows), a_col=np.array(cols), a_val=np.array(vals),
                      row_lb=np.array(lo), row_ub=np.array(hi), var_lb=np.zeros(k + 1),
                      var_ub=np.append(np.ones(k), 3.0), integer=np.append(np.ones(k, dtype=bool), False))
        res, _ = milp.solve_lp(m)
        if res.status != "optimal":
            continue
        a = np.zeros((5, k + 1))
        np.add.at(a, (m.a_row, m.a_col), m.a_val)
        values = []
        for bits in product((0.0, 1.0), repeat=k):
            for x8 in np.linspace(0.0, 3.0, 31):
                x = np.array(bits + (x8,))
                act = a @ x
                if np.all(act >= m.row_lb - 1e-9) and np.all(act <= m.row_ub + 1e-9):
                    values.append((float(cost @ x), x))
        best = min(v for v, _ in values)
        cap = best + 0.3 * (best - float(res.bound))
        lb, ub = milp.fixed_by_reduced_cost(m, res, cap)
        for v, x in values:
            if v <= cap:
                assert np.all(x >= lb - 1e-9) and np.all(x <= ub + 1e-9), (seed, x, lb, ub)
        cut += bool(np.any(ub < m.var_ub) or np.any(lb > m.var_lb))
    assert cut >= 30, cut


def test_cbc_at_its_time_limit_proves_no_infeasibility(monkeypatch: pytest.MonkeyPatch) -> None:
    """CBC stopped by a 1 ms limit calls the first makespan window of seed 9 (24 routes, a plan of 11.839 in it)
    "linear relaxation not feasible": planner.milp.solve_milp reports no solution there, not infeasible (which
    would close the window and prove a worse plan optimal), and without a limit CBC finds the 11.839."""
    from planner import milp  # noqa: PLC0415 (the solver module, loaded with planner.solve)

    monkeypatch.setattr(solve_module, "WINDOW_SHARE", 10.0)
    monkeypatch.setattr(solve_module, "WINDOW_ROUTES", 0)
    monkeypatch.setattr(solve_module, "WINDOW_FIRST_S", 1e-3)
    windows: list = []
    original = solve_module.solve_milp

    def captured(m, *args, **kwargs):
        windows.append(m)
        return original(m, *args, **kwargs)

    monkeypatch.setattr(solve_module, "solve_milp", captured)
    solve(_instance(9), Settings(solver="cbc", fuzzy="expected", alpha=0.5))
    window = windows[0]
    assert [milp.solve_milp(window, "cbc", 1e-3).status for _ in range(10)].count("infeasible") == 0
    whole = milp.solve_milp(window, "cbc")
    assert whole.status == "optimal" and whole.objective == pytest.approx(11.839, abs=1e-9)


def _proven_with_heuristic_gains(instances: int) -> int:
    """Solve the first `instances` seeded instances: each feasible one must be proven at the brute force's optimum;
    how many of them a heuristic's plan improved in the window search."""
    improved = 0
    for seed in range(instances):
        problem = _instance(seed)
        fuzzy = "robust" if seed % 4 == 3 else "expected"
        best = brute_force(problem, "makespan", fuzzy, 0.5)
        if not best.feasible:
            continue
        phases: list[str] = []
        plan = solve(problem, Settings(solver="cbc", fuzzy=fuzzy, alpha=0.5), progress=lambda p: phases.append(p.phase))
        assert validate_plan(problem, plan) == [], seed
        assert plan.status.value == "optimal" and plan.solver.gap == 0.0, seed
        assert plan.objective == pytest.approx(best.primary, rel=1e-6, abs=1e-6), seed
        improved += "windows (heuristic)" in phases
    return improved


def test_the_primal_heuristic_feeds_the_windows(split_windows: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """The first plan the greedy one (the heuristic's cap 0 s) and the window search's primal heuristic run before
    every window (no wait, a few perturbations each), from the incumbent and from the next window's LP solution:
    its plans, fed to the search as incumbents, beat the incumbent on some of 40 seeded instances, and the windows
    still prove the brute force's optimum on every one (crisp and fuzzy, some tight endurance)."""
    monkeypatch.setattr(solve_module, "HEURISTIC_CAP_S", 0.0)
    monkeypatch.setattr(solve_module, "PRIMAL_STALL_S", 0.0)
    monkeypatch.setattr(solve_module, "PRIMAL_PATIENCE", 3)
    monkeypatch.setattr(solve_module, "PRIMAL_GAP", 1e-9)  # runs as long as the patience lets them
    calls = [0]
    incumbent = solve_module.incumbent

    def counted(*args, **kwargs):
        calls[0] += kwargs.get("patience") == 3
        return incumbent(*args, **kwargs)

    monkeypatch.setattr(solve_module, "incumbent", counted)
    improved = _proven_with_heuristic_gains(40)
    assert calls[0] >= 100, calls[0]  # (378 when written)
    assert improved >= 3, improved  # (5)


def test_the_background_heuristic_feeds_the_windows(split_windows: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """The local search in a forked child beside the search (planner.solve._Background: from the first plan, the
    greedy one, and then slice after slice, a few perturbations each), its every slice waited for so that the test
    does not hang on the clock: its plans, fed to the windows as incumbents, beat the incumbent on some of 25
    seeded instances, and the windows still prove the brute force's optimum on every one."""
    monkeypatch.setattr(solve_module, "HEURISTIC_CAP_S", 0.0)
    monkeypatch.setattr(solve_module, "PRIMAL_CHILD_AFTER_S", 0.0)
    monkeypatch.setattr(solve_module, "PRIMAL_PATIENCE", 3)
    plans = solve_module._Background.plans
    monkeypatch.setattr(solve_module._Background, "plans", lambda self, wait=False: plans(self, wait=True))
    improved = _proven_with_heuristic_gains(25)
    assert improved >= 3, improved  # (12 of 25 when written)

