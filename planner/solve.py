"""solve(problem, settings) -> Plan, and the registry of formulations that build the MILP.

How a formulation plugs in (planner/paper.py is the reference; add yours with one entry in FORMULATIONS):

    def build(inst: Instance, settings: Settings) -> Model

`Instance` is the problem after the common preprocessing: fuzzy times reduced to crisp *tracks*
(one track, the expected value, for `--fuzzy expected`; three tracks LOW / HIGH / MEAN = lower cut
end, upper cut end, expected value for `--fuzzy robust`), the arcs a route may use (`allowed`), the
tasks still to plan (`planned`), the lower bound of each task's LOW track (`earliest`: done
predecessor + separation) and a horizon that bounds every time of some optimal plan (for big-M).
A formulation's times must obey, per track: a visit's value = the previous visit's (or the crisp
departure delay d_v) + the arc's value; precedence `HIGH(earlier) + sep <= LOW(later)` between
different vehicles (a vehicle's own classify -> attack turnaround needs nothing: `allowed` already
drops turnarounds shorter than sep); endurance `HIGH <= T_v`; objective on MEAN.

`Model` returns the Milp whose cost is the makespan objective, the cost vectors of each objective
(`costs["makespan"]`, `costs["flight-time"]`, each (vector, constant)) and `decode(x)`, which turns a
solution vector into one route per vehicle: a tuple of (target, Task) visits, 0-based. Everything
else — infeasibility reasons, the lexicographic tie-break, the solver call and its status/gap, the
earliest schedule (times and departures without arbitrary delays), triangles and plan assembly,
validation — is common and done here.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from planner.errors import InfeasibleError, PlannerError
from planner.fuzzy import cut_high, cut_low, expected
from planner.milp import Milp, MilpResult, solve_milp
from planner.plan import (Departure, ModelSize, Plan, PlannedTask, PlanStatus, Route, RouteEnd, SolverReport, Visit,
                          validate_plan)
from planner.problem import Problem, Task
from planner.settings import FuzzyMethod, Objective, Settings, SettingsError

log = logging.getLogger(__name__)

RouteVisits = tuple[tuple[int, Task], ...]
Routes = tuple[RouteVisits, ...]

# Track indices of a robust Instance (a crisp Instance has one track, 0, that plays all three roles).
LOW, HIGH, MEAN = 0, 1, 2


@dataclass(frozen=True, eq=False)
class Instance:
    """The problem as formulations see it (see the module docstring).

    tracks: (r, w, 3, n + w, n) arc values per track, NaN where not `allowed`;
    allowed: bool (w, 3, n + w, n); planned: bool (n, 3); earliest: (n, 3); done_time: (n, 3), NaN if not
    done; horizon: a bound on every time variable (task times, delays, t_f) of some optimal plan."""

    problem: Problem
    tracks: np.ndarray
    allowed: np.ndarray
    planned: np.ndarray
    earliest: np.ndarray
    done_time: np.ndarray
    horizon: float
    robust: bool
    alpha: float | None

    @property
    def n_tracks(self) -> int:
        return self.tracks.shape[0]

    @property
    def low(self) -> int:
        return LOW if self.robust else 0

    @property
    def high(self) -> int:
        return HIGH if self.robust else 0

    @property
    def mean(self) -> int:
        return MEAN if self.robust else 0


@dataclass(frozen=True)
class Model:
    """A built formulation: `milp` (cost = makespan objective), `costs` per objective, `decode(x) -> Routes`."""

    name: str
    milp: Milp
    costs: dict[str, tuple[np.ndarray, float]]
    decode: Callable[[np.ndarray], Routes] = field(repr=False)
    # Optional: routes and their earliest Schedule -> a feasible x (used as the solver's start).
    encode: Callable[[Routes, "Schedule"], np.ndarray] | None = field(default=None, repr=False)

    @property
    def size(self) -> ModelSize:
        m = self.milp
        binary = int(np.sum(np.asarray(m.integer, dtype=bool)))
        equality = int(np.sum(m.row_lb == m.row_ub))
        return ModelSize(self.name, binary, m.n_vars - binary, equality, m.n_rows - equality)


Builder = Callable[[Instance, Settings], Model]


def _lazy(module: str) -> Builder:
    """A builder that imports `module` (which defines `build(inst, settings) -> Model`) on first use."""

    def builder(inst: Instance, settings: Settings) -> Model:
        return importlib.import_module(module).build(inst, settings)

    builder.__doc__ = f"{module}.build"
    return builder


# name -> builder. "fast" (issue 7, planner/routes.py) registers itself here when that module exists.
FORMULATIONS: dict[str, Builder] = {"paper": _lazy("planner.paper")}
if importlib.util.find_spec("planner.routes") is not None:
    FORMULATIONS["fast"] = _lazy("planner.routes")


def formulation(name: str) -> Builder:
    """The builder registered as `name`; SettingsError (exit 2) with a suggestion otherwise."""
    if name not in FORMULATIONS:
        close = difflib.get_close_matches(name, FORMULATIONS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SettingsError(f"formulation: expected one of {', '.join(FORMULATIONS)}, found {name!r}{hint}")
    return FORMULATIONS[name]


# ---- preprocessing ---------------------------------------------------------------------------


def make_instance(problem: Problem, settings: Settings) -> Instance:
    """Reduce fuzzy times to tracks, mark allowed arcs, planned tasks, earliest times and the horizon."""
    n, w, sep = problem.n_targets, problem.n_vehicles, problem.separation
    lmu = problem.times
    robust = settings.fuzzy == FuzzyMethod.ROBUST
    alpha = float(settings.alpha) if robust else None
    if robust:
        tracks = np.stack([cut_low(lmu, alpha), cut_high(lmu, alpha), expected(lmu)])
    else:
        tracks = expected(lmu)[None]
    allowed = ~np.isnan(lmu[..., 0])
    planned = np.ones((n, 3), dtype=bool)
    done_time = np.full((n, 3), np.nan)
    earliest = np.zeros((n, 3))
    for d in problem.done:
        planned[d.target, d.task] = False
        done_time[d.target, d.task] = d.time
        allowed[:, d.task, :, d.target] = False
    for d in problem.done:
        nxt = d.task + 1
        if nxt <= Task.VERIFY and planned[d.target, nxt]:
            earliest[d.target, nxt] = max(0.0, d.time + sep)
        # A vehicle that classified (or attacked) a target never verifies it.
        if d.vehicle is not None and d.task in (Task.CLASSIFY, Task.ATTACK):
            allowed[d.vehicle, Task.VERIFY, :, d.target] = False
    # A turnaround shorter than the separation cannot keep classify -> attack apart (robust: lower cut end).
    low = tracks[LOW if robust else 0]
    for j in range(n):
        short = low[:, Task.ATTACK, j, j] < sep - 1e-12
        allowed[short, Task.ATTACK, j, j] = False
    tracks = np.where(allowed[None], tracks, np.nan)
    finite = tracks[~np.isnan(tracks)]
    max_arc = float(finite.max()) if finite.size else 0.0
    # Every time of an earliest schedule is a sum of at most 3n arcs and 2n + 1 separations (module docs).
    horizon = 3 * n * max_arc + (2 * n + 1) * sep
    if not robust and all(math.isfinite(e) for e in problem.endurance):
        horizon = min(horizon, max(problem.endurance))
    horizon = horizon * (1 + 1e-9) + 1e-9
    return Instance(problem, tracks, allowed, planned, earliest, done_time, horizon, robust, alpha)


def infeasibility_reasons(inst: Instance) -> list[str]:
    """Reasons a simple count proves that no plan exists (empty when the counts show none)."""
    p = inst.problem
    n, w = p.n_targets, p.n_vehicles
    reasons: list[str] = []
    need_attack = [j for j in range(n) if inst.planned[j, Task.ATTACK]]
    targets = _count(len(need_attack), "target")
    if len(need_attack) > w:
        reasons.append(f"{targets} still need an attack and each attack expends its vehicle, "
                       f"but there {'is' if w == 1 else 'are'} only {_count(w, 'vehicle')}")
    elif need_attack and len(need_attack) == w:
        reasons.append(f"{targets} still need an attack and then a verification by a vehicle that is not the "
                       f"attacker: with all {_count(w, 'vehicle')} expended on attacks, none is left to verify the "
                       f"last target attacked (at least {len(need_attack) + 1} vehicles are needed)")
    high = inst.tracks[inst.high]
    # Earliest time (upper track) each vehicle can be at each target: shortest paths from its source.
    for j in range(n):
        for k in Task:
            if not inst.planned[j, k]:
                continue
            if not inst.allowed[:, k, :, j].any():
                reasons.append(f"no vehicle may {k.label} target {j + 1} (no usable flight time, or the vehicles "
                               f"that could are excluded by the done tasks or the separation)")
    if reasons:
        return reasons
    reach = np.full((w, n + w), math.inf)
    for v in range(w):
        reach[v, n + v] = 0.0
        for _ in range(n):
            for i in list(range(n)) + [n + v]:
                if not math.isfinite(reach[v, i]):
                    continue
                for j in range(n):
                    arcs = high[v, :, i, j]
                    arcs = arcs[~np.isnan(arcs)]
                    if i != j and arcs.size:
                        reach[v, j] = min(reach[v, j], reach[v, i] + float(arcs.min()))
    for j in range(n):
        for k in Task:
            if not inst.planned[j, k]:
                continue
            best = None
            ok = False
            for v in range(w):
                froms = [i for i in list(range(n)) + [n + v] if inst.allowed[v, k, i, j]]
                arrive = min((reach[v, i] + high[v, k, i, j] for i in froms), default=math.inf)
                if arrive <= p.endurance[v] + 1e-9:
                    ok = True
                    break
                if best is None or arrive < best[0]:
                    best = (arrive, v)
            if not ok:
                how = "" if best is None or not math.isfinite(best[0]) else \
                    f" (the earliest is {best[0]:g} by vehicle {best[1] + 1}, whose endurance is {p.endurance[best[1]]:g})"
                reasons.append(f"endurance too short for any vehicle to {k.label} target {j + 1}{how}")
    return reasons


def _count(k: int, noun: str) -> str:
    return f"{k} {noun}{'' if k == 1 else 's'}"


# ---- schedule --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Schedule:
    """Earliest schedule of fixed routes: delays (w,), per vehicle per visit the track values (r,) and triangles (3,)."""

    delays: np.ndarray
    tracks: tuple[np.ndarray, ...]
    triangles: tuple[np.ndarray, ...]


def earliest_schedule(inst: Instance, routes: Routes, tol: float = 1e-9) -> Schedule | None:
    """The least departure delays for which `routes` keep precedence and separation (longest paths over the
    difference constraints d_v >= d_u + c). None if the routes are cyclic (no delays work) or break endurance.
    The earliest schedule is optimal for fixed routes: every objective grows with every time."""
    p = inst.problem
    n, w, sep = p.n_targets, p.n_vehicles, p.separation
    lo, hi = inst.low, inst.high
    cum: list[np.ndarray] = []
    tri: list[np.ndarray] = []
    where: dict[tuple[int, int], tuple[int, int]] = {}
    for v, visits in enumerate(routes):
        prev = p.source_node(v)
        acc = np.zeros(inst.n_tracks)
        acc3 = np.zeros(3)
        rows, rows3 = [], []
        for q, (j, k) in enumerate(visits):
            acc = acc + np.nan_to_num(inst.tracks[:, v, k, prev, j])
            acc3 = acc3 + np.nan_to_num(p.times[v, k, prev, j])
            rows.append(acc.copy())
            rows3.append(acc3.copy())
            where[(j, int(k))] = (v, q)
            prev = j
        cum.append(np.array(rows).reshape(len(visits), inst.n_tracks))
        tri.append(np.array(rows3).reshape(len(visits), 3))
    # Constraints d_v >= bound: from earliest[j, k] and from the predecessor task's upper track.
    delays = np.zeros(w)
    for _ in range(w + 2):
        changed = False
        for (j, k), (v, q) in where.items():
            need = inst.earliest[j, k]
            pred = where.get((j, k - 1)) if k > 0 else None
            if pred is not None:
                u, pq = pred
                turnaround = u == v and k == Task.ATTACK
                if not turnaround:
                    need = max(need, delays[u] + cum[u][pq, hi] + sep)
            bound = need - cum[v][q, lo]
            if bound > delays[v] + tol:
                delays[v] = bound
                changed = True
        if not changed:
            break
    else:
        return None
    tracks = tuple(delays[v] + cum[v] for v in range(w))
    triangles = tuple(delays[v] + tri[v] for v in range(w))
    for v in range(w):
        if tracks[v].size and np.any(tracks[v][:, hi] > p.endurance[v] + 1e-7 * (1 + p.endurance[v])):
            return None
    return Schedule(delays, tracks, triangles)


def greedy_routes(inst: Instance) -> tuple[Routes, float] | None:
    """A quick incumbent: targets one by one, each given the (classifier, attacker, verifier) appended to the
    vehicles' routes that keeps the makespan objective (expected values) lowest. None if it finds no plan."""
    p = inst.problem
    n, w = p.n_targets, p.n_vehicles
    routes: list[list[tuple[int, Task]]] = [[] for _ in range(w)]

    def value(rs: list[list[tuple[int, Task]]]) -> float | None:
        sched = earliest_schedule(inst, tuple(tuple(r) for r in rs))
        if sched is None:
            return None
        mean = inst.mean
        times = [float(sched.tracks[v][q, mean]) for v in range(w) for q in range(len(rs[v]))]
        verify = [float(sched.tracks[v][q, mean]) for v in range(w) for q, (_, k) in enumerate(rs[v])
                  if k == Task.VERIFY]
        return max(verify + [0.0]) + p.task_weight * sum(times)

    for j in range(n):
        todo = [k for k in Task if inst.planned[j, k]]
        best: tuple[float, list] | None = None
        for combo in _combos(todo, w):
            trial = [list(r) for r in routes]
            ok = True
            for k, v in zip(todo, combo):
                if trial[v] and trial[v][-1][1] == Task.ATTACK:  # expended
                    ok = False
                    break
                prev = trial[v][-1][0] if trial[v] else p.source_node(v)
                if not inst.allowed[v, k, prev, j] or (prev == j and k != Task.ATTACK):
                    ok = False
                    break
                trial[v].append((j, k))
            if not ok:
                continue
            val = value(trial)
            if val is not None and (best is None or val < best[0]):
                best = (val, trial)
        if best is None:
            return None
        routes = best[1]
    final = tuple(tuple(r) for r in routes)
    val = value(routes)
    return None if val is None else (final, val)


def _combos(todo: list[Task], w: int):
    import itertools

    return itertools.product(range(w), repeat=len(todo))


# ---- solve -----------------------------------------------------------------------------------


def solve(problem: Problem, settings: Settings | None = None) -> Plan:
    """Plan `problem`: the optimal (or, on a time limit, best found) assignment and schedule.

    Raises InfeasibleError (exit 1) with the reason when no plan exists or none was found in the time
    limit, SettingsError (exit 2) for an unknown formulation, PlannerError on a solver failure."""
    settings = settings or Settings()
    build = formulation(settings.formulation)
    inst = make_instance(problem, settings)
    reasons = infeasibility_reasons(inst)
    if reasons:
        raise InfeasibleError("no plan exists: " + "; ".join(reasons))
    notes: list[str] = []
    if settings.objective == Objective.SURVIVORS:
        survivors = problem.n_vehicles - int(inst.planned[:, Task.ATTACK].sum())
        notes.append(f"with perishable munitions every attack expends its vehicle, so the survivors are "
                     f"w - n = {survivors} whatever the plan; planned for the makespan objective instead")
    greedy = greedy_routes(inst)
    if greedy is not None and not inst.robust and settings.objective != Objective.FLIGHT_TIME:
        # No task of an optimal plan is later than its t_f <= J* <= J(greedy): a tighter horizon, smaller Ms.
        inst = replace(inst, horizon=min(inst.horizon, greedy[1] * (1 + 1e-9) + 1e-9))
    model = build(inst, settings)
    primary = "flight-time" if settings.objective == Objective.FLIGHT_TIME else "makespan"
    started = time.perf_counter()
    x0 = None
    if greedy is not None and model.encode is not None:
        sched0 = earliest_schedule(inst, greedy[0])
        x0 = model.encode(greedy[0], sched0) if sched0 is not None else None
    try:
        res = _run(model, primary, settings, settings.time_limit_s, x0=x0)
    except NoPlanInTimeError:
        if greedy is None:
            raise
        # The limit struck before the solver found an incumbent: the greedy plan is ours.
        log.info("no incumbent from %s in %g s: returning the greedy plan", settings.solver.value,
                 settings.time_limit_s)
        res = MilpResult("feasible", None, None, None, None, time.perf_counter() - started, "time limit, no incumbent")
        notes.append("the solver found no plan within the time limit; this is the greedy plan")
        return _finish(inst, settings, model, greedy[0], PlanStatus.FEASIBLE, notes, [res])
    results = [res]
    x = res.x
    status = PlanStatus.OPTIMAL if res.status == "optimal" else PlanStatus.FEASIBLE
    if primary != "makespan":
        # Lexicographic tie-break: the best makespan objective among plans with the optimal primary value.
        remaining = None
        if settings.time_limit_s is not None:
            remaining = max(1.0, settings.time_limit_s - (time.perf_counter() - started))
        cost, const = model.costs[primary]
        j1 = float(cost @ res.x)
        cap = j1 + 1e-7 * (1.0 + abs(j1))
        try:
            res2 = _run(model, "makespan", settings, remaining, extra=(cost, cap))
        except NoPlanInTimeError:
            res2 = MilpResult("no_solution", None, None, None, None, 0.0, "tie-break: no incumbent in time")
        results.append(res2)
        if res2.x is not None:
            x = res2.x
            if res2.status != "optimal":
                status = PlanStatus.FEASIBLE
    return _finish(inst, settings, model, model.decode(x), status, notes, results)


def _finish(inst: Instance, settings: Settings, model: Model, routes: Routes, status: PlanStatus, notes: list[str],
            results: list[MilpResult]) -> Plan:
    sched = earliest_schedule(inst, routes)
    if sched is None:
        raise PlannerError(f"formulation {model.name!r} returned routes that admit no schedule: {routes}")
    seconds = sum(r.seconds for r in results)
    plan = _assemble(inst, settings, model, routes, sched, status, notes, results, seconds)
    problems = validate_plan(inst.problem, plan)
    if problems:
        raise PlannerError(f"formulation {model.name!r} produced an invalid plan: " + "; ".join(problems[:5]))
    return plan


class NoPlanInTimeError(InfeasibleError):
    """Raised when the time limit struck before the solver found any plan (exit code 1)."""


def _run(model: Model, objective: str, settings: Settings, limit: float | None,
         extra: tuple[np.ndarray, float] | None = None, x0: np.ndarray | None = None) -> MilpResult:
    milp = model.milp
    cost, _ = model.costs[objective]
    milp = replace(milp, cost=np.asarray(cost, dtype=float))
    if extra is not None:
        row_cost, cap = extra
        nz = np.flatnonzero(row_cost)
        r = milp.n_rows
        milp = replace(milp,
                       a_row=np.concatenate([milp.a_row, np.full(nz.size, r)]),
                       a_col=np.concatenate([milp.a_col, nz]),
                       a_val=np.concatenate([milp.a_val, row_cost[nz]]),
                       row_lb=np.append(milp.row_lb, -math.inf),
                       row_ub=np.append(milp.row_ub, cap))
    res = solve_milp(milp, settings.solver.value, limit, x0=x0)
    log.info("%s/%s on %s: %s in %.3f s (%s)", model.name, settings.solver.value, objective, res.status, res.seconds,
             res.raw_status)
    if res.status == "infeasible":
        raise InfeasibleError("no plan exists: the solver proved no plan exists")
    if res.status == "no_solution":
        raise NoPlanInTimeError(f"no plan found within the time limit of {limit:g} s")
    if res.status not in ("optimal", "feasible") or res.x is None:
        raise PlannerError(f"solver {settings.solver.value} failed: {res.raw_status}")
    return res


def _assemble(inst: Instance, settings: Settings, model: Model, routes: Routes, sched: Schedule,
              status: PlanStatus, notes: list[str], results: list[MilpResult], seconds: float) -> Plan:
    p = inst.problem
    mean = inst.mean
    tasks: list[PlannedTask] = []
    plan_routes: list[Route] = []
    for v, visits in enumerate(routes):
        out = []
        for q, (j, k) in enumerate(visits):
            tri = tuple(float(c) for c in sched.triangles[v][q])
            t = (tri[0] + 2 * tri[1] + tri[2]) / 4.0
            out.append(Visit(j, Task(k), t, tri))
            tasks.append(PlannedTask(j, Task(k), v, t, tri))
        end = RouteEnd.ATTACK if visits and visits[-1][1] == Task.ATTACK else RouteEnd.SINK
        plan_routes.append(Route(v, tuple(out), end))
    tasks.sort(key=lambda t: (t.target, t.task))
    delays = [0.0 if not routes[v] else float(sched.delays[v]) for v in range(p.n_vehicles)]
    makespan = max([t.time for t in tasks if t.task == Task.VERIFY] + [0.0])
    total = sum(t.time for t in tasks)
    if settings.objective == Objective.MAKESPAN:
        objective = makespan + p.task_weight * total
    elif settings.objective == Objective.FLIGHT_TIME:
        objective = 0.0
        for v, visits in enumerate(routes):
            prev = p.source_node(v)
            for j, k in visits:
                objective += float(inst.tracks[mean, v, k, prev, j]) if not inst.robust else \
                    float(expected(p.times[v, k, prev, j]))
                prev = j
    else:
        objective = float(sum(1 for r in plan_routes if r.end == RouteEnd.SINK))
    gap: float | None = 0.0
    if status == PlanStatus.FEASIBLE:
        last = results[-1] if results[-1].x is not None else results[0]
        gap = last.gap  # None when the solver proves no bound (CBC through CasADi)
    raw = " | ".join(r.raw_status for r in results)
    return Plan(
        status=status, objective_name=settings.objective.value, objective=objective, makespan=makespan,
        tasks=tuple(tasks), departures=tuple(Departure(v, delays[v]) for v in range(p.n_vehicles)),
        routes=tuple(plan_routes), model=model.size,
        solver=SolverReport(settings.solver.value, seconds, gap, raw),
        fuzzy=settings.fuzzy.value, alpha=inst.alpha, separation=p.separation, notes=tuple(notes), done=p.done,
        clock_s=p.clock_s, meta=p.meta)
