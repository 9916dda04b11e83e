"""Test helper: exact brute-force planner for tiny problems (enumerate assignments and route orders, earliest schedule).

Independent of planner.solve and of any MILP: it reads only the Problem's table data (times, endurance,
separation, done tasks) and FORMULATION.md's rules.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

C, A, V = 0, 1, 2


@dataclass(frozen=True)
class Best:
    """Optimum found by enumeration: `primary` is the objective asked for, `makespan_objective` its tie-break."""

    feasible: bool
    primary: float = math.nan
    makespan_objective: float = math.nan
    makespan: float = math.nan
    routes: tuple = ()
    delays: tuple = ()


def _tracks(problem, fuzzy: str, alpha: float):
    t = problem.times
    e = (t[..., 0] + 2 * t[..., 1] + t[..., 2]) / 4
    if fuzzy == "robust":
        lo = t[..., 0] + alpha * (t[..., 1] - t[..., 0])
        hi = t[..., 2] - alpha * (t[..., 2] - t[..., 1])
        return lo, hi, e
    return e, e, e


def _orders(tasks: list[tuple[int, int]]):
    """Valid visit orders of one vehicle's task set (attack last; a target entered from outside once, except
    classify j directly followed by the turnaround attack of j)."""
    attacks = [x for x in tasks if x[1] == A]
    if len(attacks) > 1:
        return []
    others = [x for x in tasks if x[1] != A]
    targets = [j for j, _ in others]
    if len(set(targets)) != len(targets):
        return []  # would enter a target from outside twice (classify and verify it)
    out = []
    for perm in itertools.permutations(others):
        if attacks and attacks[0][0] in targets and perm[-1] != (attacks[0][0], C):
            continue  # only the turnaround, right after classifying it, may attack a target already visited
        out.append(tuple(perm) + tuple(attacks))
    return out


def brute_force(problem, objective: str = "makespan", fuzzy: str = "expected", alpha: float = 1.0) -> Best:
    """The optimum of `problem` by enumeration (n <= 2, w <= 4 runs in well under a second)."""
    n, w, sep, c = problem.n_targets, problem.n_vehicles, problem.separation, problem.task_weight
    lo, hi, mean = _tracks(problem, fuzzy, alpha)
    done = {(d.target, int(d.task)): d for d in problem.done}
    todo = [(j, k) for j in range(n) for k in (C, A, V) if (j, k) not in done]
    best = None
    order_cache: dict = {}
    for assign in itertools.product(range(w), repeat=len(todo)):
        who = dict(zip(todo, assign))
        # Who did what, planned or done (a done task by a vanished vehicle has vehicle None).
        def by(j, k):
            if (j, k) in who:
                return who[(j, k)]
            d = done.get((j, k))
            return None if d is None else d.vehicle
        ok = True
        for j in range(n):
            ver = by(j, V) if (j, V) in who else None
            if ver is not None and (ver == by(j, C) or ver == by(j, A)):
                ok = False
                break
        if not ok:
            continue
        per_vehicle = [[x for x in todo if who[x] == v] for v in range(w)]
        choices = []
        for v in range(w):
            key = (v, tuple(per_vehicle[v]))
            if key not in order_cache:
                order_cache[key] = _orders(per_vehicle[v])
            if not order_cache[key]:
                ok = False
                break
            choices.append(order_cache[key])
        if not ok:
            continue
        for routes in itertools.product(*choices):
            cand = _evaluate(problem, routes, lo, hi, mean, done, sep, c, objective)
            if cand is None:
                continue
            if best is None or _better(cand, best):
                best = cand
    if best is None:
        return Best(False)
    return best


def _better(a: Best, b: Best) -> bool:
    tol = 1e-7 * (1 + abs(b.primary))
    if a.primary < b.primary - tol:
        return True
    if a.primary > b.primary + tol:
        return False
    return a.makespan_objective < b.makespan_objective - 1e-9


def _evaluate(problem, routes, lo, hi, mean, done, sep, c, objective):
    n, w = problem.n_targets, problem.n_vehicles
    cum = []  # per vehicle, per visit: (lo, hi, mean) offsets from the departure
    where = {}
    flight = 0.0
    for v, seq in enumerate(routes):
        prev = n + v
        acc = np.zeros(3)
        rows = []
        for q, (j, k) in enumerate(seq):
            if np.isnan(lo[v, k, prev, j]):
                return None
            if prev == j and lo[v, k, prev, j] < sep - 1e-12:
                return None  # turnaround shorter than the separation
            acc = acc + np.array([lo[v, k, prev, j], hi[v, k, prev, j], mean[v, k, prev, j]])
            flight += mean[v, k, prev, j]
            rows.append(acc.copy())
            where[(j, k)] = (v, q)
            prev = j
        cum.append(rows)
    d = [0.0] * w
    for _round in range(w + 2):
        changed = False
        for (j, k), (v, q) in where.items():
            need = 0.0
            if k > 0:
                if (j, k - 1) in done:
                    need = max(need, done[(j, k - 1)].time + sep)
                else:
                    u, p = where[(j, k - 1)]
                    if not (u == v and k == A):
                        need = max(need, d[u] + cum[u][p][1] + sep)
            if need - cum[v][q][0] > d[v] + 1e-12:
                d[v] = need - cum[v][q][0]
                changed = True
        if not changed:
            break
    else:
        return None  # cyclic: no delays keep the order
    times = {}
    for (j, k), (v, q) in where.items():
        if d[v] + cum[v][q][1] > problem.endurance[v] + 1e-9 * (1 + problem.endurance[v]):
            return None
        times[(j, k)] = d[v] + cum[v][q][2]
    makespan = max([t for (j, k), t in times.items() if k == V] + [0.0])
    mk_obj = makespan + c * sum(times.values())
    if objective == "makespan":
        primary = mk_obj
    elif objective == "flight-time":
        primary = flight
    else:
        primary = -float(sum(1 for seq in routes if not seq or seq[-1][1] != A))
    return Best(True, primary, mk_obj, makespan, tuple(routes), tuple(d))


def random_table(rng: np.random.Generator, n: int, w: int, per_vehicle: bool, fuzzy: bool = False,
                 endurance: float | list | None = None, separation: float | None = None,
                 task_weight: float | None = None) -> dict:
    """A seeded random flight-time table (times 0.5..10, rounded to 0.01 so ties are possible)."""

    def time():
        m = round(float(rng.uniform(0.5, 10.0)), 2)
        if not fuzzy:
            return m
        return [round(m - float(rng.uniform(0, 0.5 * m)), 2), m, round(m + float(rng.uniform(0, 0.5 * m)), 2)]

    def matrix():
        return [[time() for _ in range(n)] for _ in range(n + w)]

    table = {"targets": n, "vehicles": w,
             "separation": round(float(rng.uniform(0, 1.5)), 2) if separation is None else separation,
             "task_weight": round(float(rng.choice([0.0, 0.1, 0.05])), 2) if task_weight is None else task_weight}
    if endurance is not None:
        table["endurance"] = endurance
    if per_vehicle:
        table["by_vehicle"] = [{"classify": matrix(), "attack": matrix(), "verify": matrix()} for _ in range(w)]
    else:
        table["flight_time"] = matrix()
    return table
