"""The baseline planners beside the MILP: plan_baseline runs one (greedy, local search, auction, genetic) into a Plan.

Each baseline is a module of planner/ with `plan_routes(inst, settings, deadline) -> Routes` (one visit sequence
per vehicle; InfeasibleError with its reason when it finds none; `deadline` a perf_counter() value or None). The
rest is common and the MILP's own: the preprocessing (planner.solve.make_instance), the counts that prove no plan
exists, the earliest schedule of the routes, plan assembly and validate_plan (planner.solve.routes_plan), so a
baseline's plan is checked by the same rules and feeds the loop unchanged. Its proven bound is avops's assignment
bound (planner.bounds.combinatorial_bound) or, with `Settings.milp_bound`, also the MILP's bound, run with the
same settings and limits.
"""

from __future__ import annotations

import importlib
import logging
import math
import time
from dataclasses import replace
from typing import Callable

from planner.bounds import combinatorial_bound
from planner.errors import InfeasibleError
from planner.plan import Plan
from planner.problem import Problem
from planner.settings import Settings
from planner.solve import (NoPlanInTimeError, Progress, infeasibility_reasons, make_instance, objective_notes,
                           relative_gap, routes_plan, solve)
from planner.vocabulary import Objective, Planner

log = logging.getLogger(__name__)

# planner -> the module whose plan_routes makes its routes
MODULES = {
    Planner.GREEDY: "planner.greedy",
    Planner.LOCAL_SEARCH: "planner.local_search",
    Planner.AUCTION: "planner.auction",
    Planner.GENETIC: "planner.genetic",
}


def plan_baseline(problem: Problem, settings: Settings, progress: Callable[[Progress], None] | None = None) -> Plan:
    """Plan `problem` with the baseline `settings.planner`; InfeasibleError (exit 1) with the reason when no plan
    exists or the baseline found none."""
    started = time.perf_counter()
    name = settings.planner.value
    deadline = None if settings.time_limit_s is None else started + settings.time_limit_s
    inst = make_instance(problem, settings)
    reasons = infeasibility_reasons(inst)
    if reasons:
        raise InfeasibleError("no plan exists: " + "; ".join(reasons))
    flight = settings.objective == Objective.FLIGHT_TIME
    bound = combinatorial_bound(inst, flight_time=flight)

    def report(phase: str, value: float | None = None) -> None:
        if progress is not None:
            b = bound if math.isfinite(bound) else -math.inf
            progress(Progress(phase, value, b, relative_gap(value, b), time.perf_counter() - started))

    report(f"planning ({name})")
    routes = importlib.import_module(MODULES[settings.planner]).plan_routes(inst, settings, deadline)
    own_s = time.perf_counter() - started
    notes = objective_notes(inst, settings)
    if settings.milp_bound:
        t0 = time.perf_counter()
        report("MILP bound")
        try:
            milp = solve(problem, replace(settings, planner=Planner.MILP, milp_bound=False))
        except NoPlanInTimeError:
            notes.append("bound: the MILP found nothing in its time limit; the bound is avops's assignment bound")
        else:
            if milp.solver.bound is not None:
                bound = max(bound, milp.solver.bound)
            notes.append(f"bound: the MILP's ({settings.solver.value}, {settings.formulation}) proven bound "
                         f"{milp.solver.bound:.6g}; its plan {milp.objective:.6g} ({milp.status.value}) in "
                         f"{milp.solver.seconds:.3g} s")
        started += time.perf_counter() - t0  # solver.seconds is the baseline's own time, not the MILP's
    else:
        notes.append("bound: avops's assignment bound (--bound adds the MILP's)")
    plan = routes_plan(inst, settings, routes, started, bound, notes)
    log.info("%s: objective %.6g in %.3f s (gap %s)", name, plan.objective, own_s, plan.solver.gap)
    report("done", plan.objective)
    return plan
