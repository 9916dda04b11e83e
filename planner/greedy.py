"""Greedy insertion baseline (cheapest insertion, Solomon 1987): tasks inserted target by target where they cost least.

The heuristic the MILP starts from (planner.heuristic), exposed on its own: the targets in an order drawn from the
seed, each target's classify, attack and verify inserted in turn at the position of any vehicle's route that raises
the objective least (each candidate timed by its earliest schedule, so precedence, separation and endurance hold
by construction). A task that fits nowhere (e.g. the verifier left is the classifier) restarts with another target
order and the tasks of each target inserted in another order (verify first leaves classify and attack to another
vehicle), up to ATTEMPTS times; when none completes, the first attempt's partial plan is completed by insertion
with backtracking (planner.repair: on tight endurances the cheapest insertions can use up the vehicles a later
attack needs, 3 of the 152 feasible brute-force instances of tests/test_planners.py without it). Reference:
M. M. Solomon, "Algorithms for the vehicle routing and scheduling problems with time window constraints",
Operations Research 35(2), 1987 (insertion heuristics).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from planner.errors import InfeasibleError, NoPlanInTimeError
from planner.heuristic import _NEVER, _UNCOVERED, Timing, _Deadline, _insert, _key
from planner.repair import complete
from planner.vocabulary import Objective, Task

ATTEMPTS = 6
# The order a target's tasks are inserted in, per attempt: classify, attack, verify first (planner.heuristic's).
TASK_ORDERS = tuple(itertools.permutations((Task.CLASSIFY, Task.ATTACK, Task.VERIFY)))


def plan_routes(inst, settings, deadline: float | None):
    """The first complete greedy plan among ATTEMPTS target and task orders (target orders drawn from the seed),
    else the first attempt's partial plan completed by planner.repair."""
    tm = Timing(inst, flight_time=settings.objective == Objective.FLIGHT_TIME)
    rng = np.random.default_rng(settings.seed)
    clock = _Deadline(wall=math.inf if deadline is None else deadline)
    first = None  # the first attempt's routes where its insertion stopped
    for attempt in range(ATTEMPTS):
        order = TASK_ORDERS[attempt % len(TASK_ORDERS)]
        tasks = [(int(j), int(k)) for j in rng.permutation(tm.n) for k in order if tm.planned[j, k]]
        routes = [[] for _ in range(tm.w)]
        for task in tasks:  # the first order is tried whatever the clock
            grown = _insert(tm, routes, [task], clock if attempt else _NEVER)
            if grown is None:
                break
            routes = grown
        else:
            ev = tm.evaluate(_key(routes))
            if ev is not None and ev.cost < _UNCOVERED:
                return _visits(routes)
        first = routes if first is None else first
        if clock.over():
            raise NoPlanInTimeError(f"the greedy planner found no plan within the time limit ({attempt + 1} target "
                                    f"and task order(s) tried)")
    repaired = complete(tm, first, clock)
    if repaired is not None:
        return _visits(repaired)
    if clock.over():
        raise NoPlanInTimeError(f"the greedy planner found no plan within the time limit ({ATTEMPTS} target and "
                                f"task orders tried, then its repair)")
    raise InfeasibleError(f"the greedy planner found no plan: in {ATTEMPTS} target and task orders some task "
                          f"fitted in no vehicle's route, and the repair's search found no completion")


def _visits(routes):
    return tuple(tuple((j, Task(k)) for j, k in r) for r in routes)
