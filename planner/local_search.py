"""Iterated local search baseline (Lourenço, Martin & Stützle 2003): greedy insertion, then moves and perturbations.

The MILP's incumbent search (planner.heuristic.incumbent) exposed on its own: the greedy baseline's plan
(planner.greedy, same seed, with its repair) improved by
first-improvement local search (move one or two visits, swap two, exchange route tails), then perturbed and
searched again until PATIENCE perturbations bring no gain or the budget (CPU seconds, so the plan does not depend
on the machine's load; at most the time limit) is spent. Reference: H. R. Lourenço, O. C. Martin, T. Stützle,
"Iterated local search", in Handbook of Metaheuristics, Kluwer, 2003.
"""

from __future__ import annotations

import math

from planner import greedy
from planner.errors import InfeasibleError
from planner.heuristic import incumbent
from planner.vocabulary import Objective, Task

PATIENCE = 30
BUDGET_S = 10.0  # CPU seconds without a time limit


def plan_routes(inst, settings, deadline: float | None):
    """The best plan of the iterated local search from the greedy plan (InfeasibleError when greedy finds none)."""
    start = greedy.plan_routes(inst, settings, deadline)
    budget = BUDGET_S if settings.time_limit_s is None else min(BUDGET_S, 0.9 * settings.time_limit_s)
    found = incumbent(inst, flight_time=settings.objective == Objective.FLIGHT_TIME, budget_s=budget,
                      seed=settings.seed, patience=PATIENCE, start_routes=[[(j, int(k)) for j, k in r] for r in start],
                      wall_deadline=math.inf if deadline is None else deadline)
    if found is None:
        raise InfeasibleError("the local-search planner found no plan")
    return tuple(tuple((int(j), Task(k)) for j, k in r) for r in found[0])
