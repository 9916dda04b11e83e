"""validate_plan: no violation in solved plans, the violation in one hand-broken plan per rule; plan JSON round trip."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings as hsettings, strategies as st

from planner import Plan, Problem, Settings, solve, validate_plan
from planner.plan import Departure, Route, RouteEnd, Visit
from planner.problem import Task

ROOT = Path(__file__).resolve().parents[1]
CASE2 = json.loads((ROOT / "examples/paper-case2.json").read_text())


@pytest.fixture(scope="module")
def solved() -> tuple[Problem, Plan]:
    p = Problem.from_table(CASE2)
    return p, solve(p, Settings(solver="highs"))


def _route(plan: Plan, v: int) -> Route:
    return next(r for r in plan.routes if r.vehicle == v)


def _with_route(plan: Plan, route: Route) -> Plan:
    return replace(plan, routes=tuple(route if r.vehicle == route.vehicle else r for r in plan.routes))


def _crisp(t: float) -> tuple[float, float, float]:
    return (t, t, t)


def test_solved_plan_is_valid(solved) -> None:
    """The plan solve returns has no violation."""
    p, plan = solved
    assert validate_plan(p, plan) == []


def _broken(p: Problem, plan: Plan) -> dict[str, tuple[Problem, Plan]]:
    """One broken plan per rule: name -> (problem, plan). Case 2: v1 classify 3.7 + attack 4.8, v2 (+0.66)
    verify 4.9, v3 to the sink."""
    r1, r2, r3 = (_route(plan, v) for v in range(3))
    cases: dict[str, tuple[Problem, Plan]] = {}
    cases["every vehicle leaves its source exactly once"] = (p, replace(plan, routes=(r1, r2)))
    cases["not >= 0"] = (p, replace(plan, departures=(Departure(0, -0.5),) + plan.departures[1:]))
    # Attack terminal: v1 attacks and then goes on to verify (a fourth visit would also be a repeat).
    attack_then = Route(0, r1.visits + (Visit(0, Task.VERIFY, 9.0, _crisp(9.0)),), RouteEnd.SINK)
    cases["an attack expends the vehicle"] = (p, _with_route(plan, attack_then))
    # Classify then verify the same target without leaving it.
    same_node = Route(0, (r1.visits[0], Visit(0, Task.VERIFY, 3.81, _crisp(3.81))), RouteEnd.SINK)
    cases["only an attack may follow a visit of the same target"] = (p, _with_route(plan, same_node))
    # v2 verifies target 1, but also classified it earlier (entered twice): a 2-target table helps here.
    two = Problem.from_table({"targets": 2, "vehicles": 3, "flight_time": [[1, 1], [1, 1], [1, 1], [1, 1], [1, 1]]})
    twice = Route(0, (Visit(0, Task.CLASSIFY, 1.0, _crisp(1.0)), Visit(1, Task.CLASSIFY, 2.0, _crisp(2.0)),
                      Visit(0, Task.VERIFY, 3.0, _crisp(3.0))), RouteEnd.SINK)
    cases["from outside a second time"] = (two, replace(plan, routes=(twice, r2, r3)))
    # Times with slack en route.
    slack = Route(1, (replace(r2.visits[0], time=5.0, time_fuzzy=_crisp(5.0)),), RouteEnd.SINK)
    cases["plus the flight time"] = (p, _with_route(plan, slack))
    # time not the expected value of its triangle.
    mis = Route(1, (replace(r2.visits[0], time=4.95),), RouteEnd.SINK)
    cases["is not the expected value"] = (p, _with_route(plan, mis))
    # A turnaround shorter than the separation: same plan, the table's separation raised to 2.
    table = dict(CASE2, separation=2.0)
    cases["turnaround is shorter than the separation"] = (Problem.from_table(table), plan)
    # Each task exactly once: v3 verifies too.
    v3_verify = Route(2, (Visit(0, Task.VERIFY, 5.38, _crisp(5.38)),), RouteEnd.SINK)
    cases["performed more than once"] = (p, _with_route(plan, v3_verify))
    cases["never performed"] = (p, _with_route(plan, Route(1, (), RouteEnd.SINK)))
    # Precedence and separation: v2 leaves on time and verifies 4.24, before the attack at 4.8.
    early = replace(plan, departures=(plan.departures[0], Departure(1, 0.0), plan.departures[2]),
                    routes=(r1, Route(1, (replace(r2.visits[0], time=4.24, time_fuzzy=_crisp(4.24)),), RouteEnd.SINK),
                            r3))
    cases["is not 0.1 after"] = (p, early)
    # Endurance: vehicle 2 may fly 4.5 only.
    cases["after the vehicle's endurance"] = (Problem.from_table(dict(CASE2, endurance=[100, 4.5, 100])), plan)
    # Replanning: classify already done, planned again; and its done classifier verifies.
    done_c = Problem.from_table(dict(CASE2, done=[{"target": 1, "task": "classify", "vehicle": 2, "time": -1.0}]))
    cases["already done"] = (done_c, plan)
    only_av = replace(plan, routes=(Route(0, (Visit(0, Task.ATTACK, 3.7, _crisp(3.7)),), RouteEnd.ATTACK),
                                    Route(1, (Visit(0, Task.VERIFY, 4.24, _crisp(4.24)),), RouteEnd.SINK), r3),
                      departures=(Departure(0, 0.0), Departure(1, 0.0), Departure(2, 0.0)))
    cases["verifies a target it classified"] = (done_c, only_av)
    # Route end consistent with the last visit.
    cases["ends 'attack' but"] = (p, _with_route(plan, replace(r2, end=RouteEnd.ATTACK)))
    cases["ends 'sink' after an attack"] = (p, _with_route(plan, replace(r1, end=RouteEnd.SINK)))
    # Task list and routes disagree.
    wrong_vehicle = tuple(replace(t, vehicle=2) if t.task == Task.VERIFY else t for t in plan.tasks)
    cases["does not match the routes"] = (p, replace(plan, tasks=wrong_vehicle))
    cases["listed but no route performs it"] = (p, _with_route(plan, Route(1, (), RouteEnd.SINK)))
    cases["is not the last verification time"] = (p, replace(plan, makespan=4.24))
    cases["is not the plan's makespan"] = (p, replace(plan, objective=6.0))
    return cases


def test_each_broken_rule_is_found(solved) -> None:
    """Every hand-broken plan yields a violation naming its rule."""
    p, plan = solved
    cases = _broken(p, plan)
    assert len(cases) >= 18
    for expected, (problem, broken) in cases.items():
        found = validate_plan(problem, broken)
        assert any(expected in v for v in found), (expected, found)


def test_robust_precedence_uses_cut_ends() -> None:
    """A robust plan is checked on the alpha cuts: declared at alpha 1 it is fine, re-declared at alpha 0 its
    different-vehicle precedence (upper end of the earlier task + sep <= lower end of the later) breaks."""
    p = Problem.from_file(ROOT / "examples/fuzzy.json")
    plan = solve(p, Settings(solver="highs", fuzzy="robust", alpha=1.0))
    assert validate_plan(p, plan) == []
    assert any("is not 0.5 after" in v for v in validate_plan(p, replace(plan, alpha=0.0)))


@hsettings(max_examples=25, deadline=None)
@given(st.integers(0, 2), st.floats(0, 10), st.sampled_from(["makespan", "flight-time", "survivors"]))
def test_plan_json_round_trip(case: int, clock: float, objective: str) -> None:
    """Plan.from_json(plan.to_json()) is the plan (clock_s and meta carried)."""
    table = json.loads((ROOT / f"examples/paper-case{case + 1}.json").read_text())
    table["clock_s"] = clock
    p = Problem.from_table(table)
    plan = _PLANS.setdefault((case, objective), solve(p, Settings(solver="highs", objective=objective)))
    plan = replace(plan, clock_s=clock)
    back = Plan.from_json(plan.to_json())
    assert back == plan
    assert back.meta == plan.meta


_PLANS: dict = {}
