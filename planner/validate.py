"""validate_plan: a plan checked against its table by FORMULATION.md's rules alone; what of a plan survives a replan."""

from __future__ import annotations

import math

import numpy as np

from planner.fuzzy import Triangle
from planner.plan import Plan, Route, RouteEnd, meta_names
from planner.problem import Problem
from planner.vocabulary import Task

TOL = 1e-6


def surviving_routes(plan: Plan, problem: Problem) -> tuple[tuple[tuple[int, Task], ...], ...]:
    """What survives of `plan` (the one being flown) on `problem` (a replanning table): for each of the problem's
    vehicles, the visits the same vehicle had in the plan to targets the problem still has, in the plan's order,
    numbered as the problem numbers them. Vehicles and targets are matched by the names in both `meta` (as
    `avops times` writes them), else by number. For solve(problem, settings, start=...), whose heuristic drops
    what is done or no longer possible and inserts the rest."""
    vehicles = _index_by_name(plan.meta, problem.meta, "vehicles", problem.n_vehicles)
    targets = _index_by_name(plan.meta, problem.meta, "targets", problem.n_targets)
    routes: list[tuple[tuple[int, Task], ...]] = [() for _ in range(problem.n_vehicles)]
    for r in plan.routes:
        v = vehicles.get(r.vehicle)
        if v is not None:
            routes[v] = tuple((targets[x.target], x.task) for x in r.visits if x.target in targets)
    return tuple(routes)


def _index_by_name(old_meta: dict | None, new_meta: dict | None, key: str, count: int) -> dict[int, int]:
    """Old index -> new index of the vehicles or targets (`key`), by name when both metas name each once."""
    old, new = meta_names(old_meta, key), meta_names(new_meta, key)
    if old is None or new is None or len(set(old)) < len(old) or len(set(new)) < len(new):
        return {i: i for i in range(count)}
    where = {name: i for i, name in enumerate(new)}
    return {i: where[name] for i, name in enumerate(old) if name in where}


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= TOL * (1.0 + abs(a) + abs(b))


def _le(a: float, b: float) -> bool:
    return a <= b + TOL * (1.0 + abs(a) + abs(b))


def validate_plan(problem: Problem, plan: Plan) -> list[str]:
    """Check `plan` against every rule of FORMULATION.md "What a solution is" (plus the reported objective),
    from the plan and the table alone, independent of any MILP. Returns the violations (empty: valid).

    Times are checked as triangles (sums of the arcs' triangles plus the crisp delay); precedence,
    separation and endurance use the plan's fuzzy method: expected values, or alpha cuts for robust
    (different vehicles: upper cut end of the earlier task + sep <= lower cut end of the later; one
    vehicle's classify -> attack turnaround: its lower cut end >= sep; endurance on the upper cut end)."""
    v_: list[str] = []
    n, w, sep = problem.n_targets, problem.n_vehicles, problem.separation
    robust = plan.fuzzy == "robust"
    alpha = plan.alpha if plan.alpha is not None else 1.0

    def lo(t: Triangle) -> float:
        return t.cut(alpha)[0] if robust else t.expected

    def hi(t: Triangle) -> float:
        return t.cut(alpha)[1] if robust else t.expected

    # Rule: every vehicle leaves its source once: one route and one departure delay >= 0 each.
    route_of: dict[int, Route] = {}
    for r in plan.routes:
        if not 0 <= r.vehicle < w:
            v_.append(f"route of vehicle {r.vehicle + 1}: no such vehicle (the table has {w})")
        elif r.vehicle in route_of:
            v_.append(f"vehicle {r.vehicle + 1}: more than one route")
        else:
            route_of[r.vehicle] = r
    delay_of: dict[int, float] = {}
    for d in plan.departures:
        if not 0 <= d.vehicle < w or d.vehicle in delay_of:
            v_.append(f"departure of vehicle {d.vehicle + 1}: unknown vehicle or listed twice")
            continue
        if not (math.isfinite(d.delay) and d.delay >= -TOL):
            v_.append(f"vehicle {d.vehicle + 1}: departure delay {d.delay} is not >= 0")
        delay_of[d.vehicle] = d.delay
    for v in range(w):
        if v not in route_of:
            v_.append(f"vehicle {v + 1}: no route (every vehicle leaves its source exactly once)")
        if v not in delay_of:
            v_.append(f"vehicle {v + 1}: no departure delay")

    done = {(d.target, d.task): d for d in problem.done}
    performed: dict[tuple[int, Task], tuple[int, Triangle, float]] = {}  # (j,k) -> (vehicle, triangle, time)
    turnaround: set[int] = set()  # targets classified then attacked by one vehicle
    for v, r in sorted(route_of.items()):
        delay = delay_of.get(v, 0.0)
        prev_node = problem.source_node(v)
        clock = Triangle.crisp(delay)
        entered: set[int] = set()
        for q, visit in enumerate(r.visits):
            j, k = visit.target, visit.task
            where = f"vehicle {v + 1} visit {q + 1} ({k.label} target {j + 1})"
            if not 0 <= j < n:
                v_.append(f"{where}: no such target (the table has {n})")
                break
            if visit.task == Task.ATTACK and q != len(r.visits) - 1:
                v_.append(f"{where}: an attack expends the vehicle, yet the route goes on")
            is_turn = prev_node == j
            if is_turn and k != Task.ATTACK:
                v_.append(f"{where}: only an attack may follow a visit of the same target")
            if is_turn and q > 0 and r.visits[q - 1].task != Task.CLASSIFY:
                v_.append(f"{where}: the turnaround attack must follow this vehicle's classify of the target")
            if not is_turn:
                if j in entered:
                    v_.append(f"{where}: the vehicle enters target {j + 1} from outside a second time")
                entered.add(j)
            arc = problem.times[v, k, prev_node, j]
            if np.isnan(arc[0]):
                v_.append(f"{where}: no flight time for this arc in the table")
                arc = np.zeros(3)
            clock = clock + Triangle(*map(float, arc))
            if not all(_close(a, b) for a, b in zip(visit.time_fuzzy, clock.as_tuple())):
                v_.append(f"{where}: time {list(visit.time_fuzzy)} is not the previous visit's time (or the delay) "
                          f"plus the flight time, {list(clock.as_tuple())}")
            if not _close(visit.time, clock.expected):
                v_.append(f"{where}: time {visit.time} is not the expected value {clock.expected} of its triangle")
            if is_turn and k == Task.ATTACK:
                turnaround.add(j)
                if not _le(sep, lo(Triangle(*map(float, arc)))):
                    v_.append(f"{where}: the turnaround is shorter than the separation {sep}")
            if (j, k) in done:
                v_.append(f"{where}: this task is already done (replanning table); it is planned again")
            elif (j, k) in performed:
                v_.append(f"{where}: {k.label} of target {j + 1} is performed more than once")
            else:
                performed[(j, k)] = (v, clock, clock.expected)
            if not _le(hi(clock), problem.endurance[v]):
                v_.append(f"{where}: at {hi(clock)} after the vehicle's endurance {problem.endurance[v]}")
            prev_node = j
        last_attack = bool(r.visits) and r.visits[-1].task == Task.ATTACK
        if r.end == RouteEnd.ATTACK and not last_attack:
            v_.append(f"vehicle {v + 1}: route ends 'attack' but its last visit is no attack")
        if r.end == RouteEnd.SINK and last_attack:
            v_.append(f"vehicle {v + 1}: route ends 'sink' after an attack (the munition is expended)")

    # Rule: each task of each target exactly once (done ones not again), in order with separation.
    for j in range(n):
        for k in Task:
            if (j, k) not in done and (j, k) not in performed:
                v_.append(f"{k.label} of target {j + 1} is never performed")
        for k in (Task.ATTACK, Task.VERIFY):
            later = performed.get((j, k))
            if later is None:
                continue
            earlier_done = done.get((j, Task(k - 1)))
            earlier = performed.get((j, Task(k - 1)))
            if earlier_done is not None:
                if not _le(earlier_done.time + sep, lo(later[1])):
                    v_.append(f"target {j + 1}: {k.label} at {lo(later[1])} is less than {sep} after the done "
                              f"{Task(k - 1).label} at {earlier_done.time}")
            elif earlier is not None:
                same = k == Task.ATTACK and j in turnaround and earlier[0] == later[0]
                if robust and same:
                    continue  # one vehicle's turnaround: the order holds by construction (checked above)
                if not _le(hi(earlier[1]) + sep, lo(later[1])):
                    v_.append(f"target {j + 1}: {k.label} at {lo(later[1])} is not {sep} after "
                              f"{Task(k - 1).label} at {hi(earlier[1])}")
        # A vehicle never both classifies (or attacks) and verifies one target, done tasks included.
        ver = performed.get((j, Task.VERIFY))
        if ver is not None:
            for k in (Task.CLASSIFY, Task.ATTACK):
                other = performed.get((j, k))
                d = done.get((j, k))
                by = other[0] if other is not None else (d.vehicle if d is not None else None)
                if by is not None and by == ver[0]:
                    v_.append(f"target {j + 1}: vehicle {by + 1} verifies a target it {'classified' if k == 0 else 'attacked'}")

    # The task list agrees with the routes.
    listed = {(t.target, t.task): t for t in plan.tasks}
    if len(listed) != len(plan.tasks):
        v_.append("tasks: a task is listed twice")
    for key, (veh, tri, time) in performed.items():
        t = listed.get(key)
        if t is None or t.vehicle != veh or not _close(t.time, time) or \
                not all(_close(a, b) for a, b in zip(t.time_fuzzy, tri.as_tuple())):
            v_.append(f"tasks: {key[1].label} of target {key[0] + 1} does not match the routes")
    for key in listed:
        if key not in performed:
            v_.append(f"tasks: {key[1].label} of target {key[0] + 1} is listed but no route performs it")

    # The reported makespan and objective are those of the plan.
    verify_times = [p[2] for (j, k), p in performed.items() if k == Task.VERIFY]
    makespan = max(verify_times, default=0.0)
    makespan = max(makespan, 0.0)
    if not _close(plan.makespan, makespan):
        v_.append(f"makespan {plan.makespan} is not the last verification time {makespan}")
    expected_obj = plan_objective(problem, plan.objective_name, route_of, delay_of, performed, makespan)
    if expected_obj is not None and not _close(plan.objective, expected_obj):
        v_.append(f"objective {plan.objective} is not the plan's {plan.objective_name}, {expected_obj}")
    return v_


def plan_objective(problem: Problem, objective: str, route_of: dict, delay_of: dict, performed: dict,
                   makespan: float) -> float | None:
    """The value of `objective` for routes/times as collected by validate_plan (expected values)."""
    if objective == "makespan":
        return makespan + problem.task_weight * sum(p[2] for p in performed.values())
    if objective == "flight-time":
        total = 0.0
        for v, r in route_of.items():
            prev = problem.source_node(v)
            for visit in r.visits:
                arc = problem.times[v, visit.task, prev, visit.target]
                if not np.isnan(arc[0]):
                    total += float(Triangle(*map(float, arc)).expected)
                prev = visit.target
        return total
    if objective == "survivors":
        return float(sum(1 for r in route_of.values() if r.end == RouteEnd.SINK))
    return None
