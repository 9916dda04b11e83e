"""Fuzzy times: crisp triangles change nothing, robust at alpha 1 = expected on symmetric triangles, the alpha curve."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brute_force import random_table
from planner import Problem, Settings, solve, validate_plan

ROOT = Path(__file__).resolve().parents[1]

# Robust (alpha cuts) on examples/fuzzy.json, HiGHS: alpha -> (makespan, objective). README shows this curve.
FUZZY_CURVE = {0.0: (15.85, 21.6375), 0.25: (15.425, 21.1275), 0.5: (14.875, 20.4425), 0.75: (13.575, 18.8825),
               1.0: (12.275, 17.3225)}


def _as_triangles(table: dict) -> dict:
    out = dict(table)
    out["flight_time"] = [[[t, t, t] for t in row] for row in table["flight_time"]]
    return out


def test_crisp_triangles_give_the_crisp_optimum_with_both_methods() -> None:
    """Paper case 2 written with triangles [t, t, t]: expected and robust (alpha 0, 0.5, 1) all give J = 6.24."""
    table = json.loads((ROOT / "examples/paper-case2.json").read_text())
    p = Problem.from_table(_as_triangles(table))
    assert not p.is_fuzzy
    values = [solve(p, Settings(solver="highs")).objective]
    values += [solve(p, Settings(solver="highs", fuzzy="robust", alpha=a)).objective for a in (0.0, 0.5, 1.0)]
    assert values == pytest.approx([6.24] * 4, abs=1e-9)


def test_crisp_triangles_on_random_instances() -> None:
    """On random per-vehicle instances, robust at any alpha with crisp triangles equals the crisp optimum."""
    for seed in range(4):
        rng = np.random.default_rng(70 + seed)
        table = random_table(rng, 2, 3, per_vehicle=False)
        crisp = solve(Problem.from_table(table), Settings(solver="highs")).objective
        robust = solve(Problem.from_table(_as_triangles(table)),
                       Settings(solver="highs", fuzzy="robust", alpha=float(rng.uniform()))).objective
        assert robust == pytest.approx(crisp, abs=1e-9)


def _symmetric(rng: np.random.Generator, n: int, w: int) -> dict:
    table = random_table(rng, n, w, per_vehicle=False)
    spread = lambda t: round(float(rng.uniform(0, 0.4 * t)), 2)  # noqa: E731
    table["flight_time"] = [[[t - s, t, t + s] for t in row for s in [spread(t)]] for row in table["flight_time"]]
    return table


def test_robust_at_alpha_one_equals_expected_on_symmetric_triangles() -> None:
    """Symmetric triangles: the expected value is the mode, so robust with alpha = 1 (modal cuts) equals expected."""
    for seed in range(5):
        rng = np.random.default_rng(90 + seed)
        p = Problem.from_table(_symmetric(rng, 1 + seed % 2, 3))
        assert p.is_fuzzy
        expected = solve(p, Settings(solver="highs"))
        robust = solve(p, Settings(solver="highs", fuzzy="robust", alpha=1.0))
        assert robust.objective == pytest.approx(expected.objective, abs=1e-9)
        assert validate_plan(p, robust) == [] and validate_plan(p, expected) == []


def test_plans_report_every_task_time_as_a_triangle() -> None:
    """Task times in the plan are the sums of the route's triangles plus the crisp delay; `time` is their
    expected value, for both methods."""
    p = Problem.from_file(ROOT / "examples/fuzzy.json")
    for settings in (Settings(solver="highs"), Settings(solver="highs", fuzzy="robust", alpha=0.5)):
        plan = solve(p, settings)
        for t in plan.tasks:
            l, m, u = t.time_fuzzy
            assert l <= m <= u and l < u
            assert t.time == pytest.approx((l + 2 * m + u) / 4, abs=1e-12)
        assert validate_plan(p, plan) == []


@pytest.mark.slow
def test_fuzzy_example_alpha_curve_never_rises() -> None:
    """examples/fuzzy.json: robust makespan and objective against alpha are the README's curve and never increase
    from alpha 0 (widest cut) to 1 (modal values); `avops plan --alpha-sweep --json` prints the same curve."""
    p = Problem.from_file(ROOT / "examples/fuzzy.json")
    got = {}
    for a in FUZZY_CURVE:
        plan = solve(p, Settings(solver="highs", fuzzy="robust", alpha=a))
        assert plan.status.value == "optimal"
        got[a] = (plan.makespan, plan.objective)
    for a, (mk, obj) in FUZZY_CURVE.items():
        assert got[a] == pytest.approx((mk, obj), abs=1e-9)
    objs = [got[a][1] for a in sorted(got)]
    makespans = [got[a][0] for a in sorted(got)]
    assert all(b <= a + 1e-12 for a, b in zip(objs, objs[1:]))
    assert all(b <= a + 1e-12 for a, b in zip(makespans, makespans[1:]))
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / "examples/fuzzy.json"),
                           "--solver", "highs", "--alpha-sweep", "0,1", "--json"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    sweep = json.loads(proc.stdout)["sweep"]
    assert [(r["alpha"], r["makespan"]) for r in sweep] == [(0.0, pytest.approx(15.85)), (1.0, pytest.approx(12.275))]
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for a, (mk, _) in FUZZY_CURVE.items():
        assert f"| {a:g} | {mk:g} |" in readme


def test_alpha_options_are_checked() -> None:
    """--alpha with --fuzzy expected, or an alpha outside [0, 1], is a usage error (exit 2)."""
    for extra in (["--fuzzy", "expected", "--alpha", "0.5"], ["--alpha-sweep", "0,2"]):
        proc = subprocess.run([sys.executable, "-m", "mission", "plan", str(ROOT / "examples/paper-case1.json"),
                               *extra], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (extra, proc.stderr)
