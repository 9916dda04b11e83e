"""solve(problem, settings) -> Plan with a proven bound and gap, and the registry of formulations that build the MILP.

How a formulation plugs in (planner/paper.py is the reference; add yours with one entry in FORMULATIONS):

    def build(inst: Instance, settings: Settings, start: Start | None = None) -> Model

`start` carries the heuristic's plan (found before any model, for pruning and as the solver's start) and
the deadline by which building must end.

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
solution vector into one route per vehicle: a tuple of (target, Task) visits, 0-based; `complete=False`
when the deadline cut the model short (it then holds only some plans). Everything else — infeasibility
reasons, the heuristic, the bounds (avops's own and the LP relaxation's), the deadline, progress reports,
the lexicographic tie-break, the solver call and its status/gap, the earliest schedule (times and departures
without arbitrary delays), triangles and plan assembly, validation — is common and done here, in solve()'s
numbered steps.
"""

from __future__ import annotations

import difflib
import gc
import importlib
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from planner.bounds import combinatorial_bound
from planner.child import ChildCall
from planner.errors import InfeasibleError, NoPlanInTimeError, PlannerError
from planner.fuzzy import cut_high, cut_low, expected
from planner.heuristic import incumbent
from planner.milp import CHILD_GRACE_S, LpStart, Milp, MilpResult, fixed_by_reduced_cost, solve_lp, solve_milp
from planner.plan import Departure, ModelSize, Plan, PlannedTask, PlanStatus, Route, RouteEnd, SolverReport, Visit
from planner.problem import Problem
from planner.settings import Settings, SettingsError
from planner.validate import validate_plan
from planner.vocabulary import Formulation, FuzzyMethod, Objective, Planner, Task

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
    # The MILP holds every plan better than the Start's (False: the time limit cut the building short, so the
    # MILP is a restriction whose optimum and bounds speak only for itself).
    complete: bool = True
    # Optional (makespan objective): window(a, b) -> the MILP restricted to plans whose makespan t_f is in [a, b]
    # (same columns), for the search over makespan windows (solve's step 3).
    window: Callable[..., Milp] | None = field(default=None, repr=False)
    # Optional, with window: split(x) -> ((target, task), time) from a window's LP solution x: the task time to
    # branch on (time <= that, time >= that: window(a, b, ub, boxes) with boxes ((target, task), lo, hi)), or None.
    split: Callable[[np.ndarray], tuple[tuple[int, int], float] | None] | None = field(default=None, repr=False)

    @property
    def size(self) -> ModelSize:
        m = self.milp
        binary = int(np.sum(np.asarray(m.integer, dtype=bool)))
        equality = int(np.sum(m.row_lb == m.row_ub))
        return ModelSize(self.name, binary, m.n_vars - binary, equality, m.n_rows - equality)


Builder = Callable[[Instance, Settings, "Start"], Model]

# A model with nothing in it, for plans that no solver made (the heuristic's, when the bound proves it).
_EMPTY = Milp(cost=np.zeros(0), a_row=np.zeros(0, dtype=int), a_col=np.zeros(0, dtype=int), a_val=np.zeros(0),
              row_lb=np.zeros(0), row_ub=np.zeros(0), var_lb=np.zeros(0), var_ub=np.zeros(0),
              integer=np.zeros(0, dtype=bool))


def _lazy(module: str) -> Builder:
    """A builder that imports `module` (which defines `build(inst, settings, start) -> Model`) on first use."""

    def builder(inst: Instance, settings: Settings, start: "Start | None" = None) -> Model:
        return importlib.import_module(module).build(inst, settings, start)

    builder.__doc__ = f"{module}.build"
    return builder


# formulation -> builder (planner/paper.py, planner/routes.py); keyed by str-valued members, so a name looks one up
FORMULATIONS: dict[Formulation, Builder] = {Formulation.PAPER: _lazy("planner.paper"), Formulation.FAST: _lazy("planner.routes")}


def formulation(name: str) -> Builder:
    """The builder registered as `name`; SettingsError (exit 2) with a suggestion otherwise."""
    if name not in FORMULATIONS:
        names = [f.value for f in FORMULATIONS]
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SettingsError(f"formulation: expected one of {', '.join(names)}, found {name!r}{hint}")
    return FORMULATIONS[name]


# ---- preprocessing ---------------------------------------------------------------------------


def make_instance(problem: Problem, settings: Settings) -> Instance:
    """Reduce fuzzy times to tracks, mark allowed arcs, planned tasks, earliest times and the horizon."""
    n, sep = problem.n_targets, problem.separation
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
    w, sep = p.n_vehicles, p.separation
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


# ---- solve -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Start:
    """What solve() hands a formulation besides the instance: the heuristic's plan `found` (routes as (target,
    task) int visits per vehicle and their planner.heuristic.Evaluation; None when it found none) and the
    `deadline` (a time.perf_counter() value) by which building must end, None without a time limit. A
    formulation that cannot finish by then returns a Model with `complete=False`."""

    found: tuple | None = None
    deadline: float | None = None


@dataclass(frozen=True)
class Progress:
    """The state of a solve as it goes, for a live display: `phase`, the best plan's value `incumbent` (None
    before any), the proven `bound` on the optimum (-inf before any), both on the plan's objective, and `gap`."""

    phase: str
    incumbent: float | None
    bound: float
    gap: float | None
    elapsed_s: float


def relative_gap(value: float | None, bound: float) -> float | None:
    """(value - bound) / |value|, clipped at 0; None without a value or a finite bound."""
    if value is None or not math.isfinite(bound):
        return None
    return max(0.0, value - bound) / max(abs(value), 1e-9)


class _Tracker:
    """Incumbent, bound and deadline of one solve; reports every improvement to `progress`."""

    def __init__(self, time_limit_s: float | None, progress: Callable[[Progress], None] | None) -> None:
        self.started = time.perf_counter()
        self.cpu_started = time.process_time()
        self.deadline = None if time_limit_s is None else self.started + time_limit_s
        self.progress = progress
        self.incumbent: float | None = None
        self.bound = -math.inf
        self.phase = "start"

    def cpu_share(self) -> float:
        """CPU seconds this process got per wall second so far (Bonmin counts CPU time against its limit)."""
        wall = time.perf_counter() - self.started
        return 1.0 if wall < 0.05 else (time.process_time() - self.cpu_started) / wall

    def remaining(self) -> float | None:
        return None if self.deadline is None else max(0.0, self.deadline - time.perf_counter())

    def share(self, fraction: float, cap: float = math.inf) -> float:
        """`fraction` of the remaining time (at most `cap` seconds; `cap` without a limit)."""
        left = self.remaining()
        return cap if left is None else min(cap, fraction * left)

    def update(self, phase: str, incumbent: float | None = None, bound: float | None = None) -> None:
        if incumbent is not None and (self.incumbent is None or incumbent < self.incumbent):
            self.incumbent = incumbent
        if bound is not None and math.isfinite(bound) and bound > self.bound:  # inf would prove anything
            self.bound = bound
        if self.incumbent is not None and self.bound > self.incumbent:
            self.bound = self.incumbent  # both proven: equal up to rounding
        self.phase = phase
        if self.progress is not None:
            self.progress(Progress(phase, self.incumbent, self.bound, self.gap, time.perf_counter() - self.started))

    @property
    def gap(self) -> float | None:
        return relative_gap(self.incumbent, self.bound)

    def within(self, gap: float | None) -> bool:
        """The incumbent is proven within `gap` (None: optimal, up to a relative 1e-9)."""
        g = self.gap
        return g is not None and g <= max(gap or 0.0, 1e-9)


# The heuristic's share of the time limit and its cap in CPU seconds: it normally stops on its patience (12
# perturbations without a gain: 0.03-0.05 s of CPU at 3x4, ~0.5 s at 5x8); from 8 x 12 on the cap binds.
HEURISTIC_SHARE, HEURISTIC_CAP_S = 0.2, 5.0
# ... and it stops once it has gone this many CPU seconds, and as long as its best plan took, without a gain
# (planner.heuristic.incumbent's stall_s: a stop that follows its progress; see the README's planner-scale section).
HEURISTIC_STALL_S = 1.0
# Of what is left after the heuristic, the share a formulation may spend building (route enumeration).
BUILD_SHARE = 0.6
# Seconds kept back for the schedule, validation and write-out after the last solver call.
FINISH_S = 0.2
# A model cut short (too many routes under the heuristic's value) is built again after the heuristic has gone on
# for this share of the time left, as long as it gains and more than RETRY_MIN_S seconds are left.
RETRY_SHARE, RETRY_MIN_S = 0.25, 5.0


def solve(problem: Problem, settings: Settings | None = None, progress: Callable[[Progress], None] | None = None,
          start: Routes | None = None) -> Plan:
    """Plan `problem`: the optimal (or, on the time limit or the gap, the best found) assignment and schedule,
    with a proven bound and gap (solver.bound, solver.gap) whatever stopped it.

    `settings.time_limit_s` bounds the whole solve; `progress` is called with a Progress whenever the
    incumbent or the bound improves; `start` (one visit sequence per vehicle, the problem's numbering: what
    survives of the plan being flown, planner.surviving_routes) seeds the heuristic, which repairs it (drops what
    is done or no longer possible, inserts the rest) and searches from there. Raises InfeasibleError (exit 1)
    with the reason when no plan exists or none was found in the time limit, SettingsError (exit 2) for an
    unknown formulation, PlannerError on a solver failure."""
    settings = settings or Settings()
    if settings.planner != Planner.MILP:
        from planner.baselines import plan_baseline  # noqa: PLC0415 (the baselines use this module's steps)

        return plan_baseline(problem, settings, progress)
    track = _Tracker(settings.time_limit_s, progress)
    build = formulation(settings.formulation)
    inst = make_instance(problem, settings)
    reasons = infeasibility_reasons(inst)
    if reasons:
        raise InfeasibleError("no plan exists: " + "; ".join(reasons))
    notes = objective_notes(inst, settings)
    primary = "flight-time" if settings.objective == Objective.FLIGHT_TIME else "makespan"
    flight_mode = primary == "flight-time"

    # 1. A heuristic plan (the incumbent every later step starts from) and avops's own bound.
    start_ints = None if start is None else [[(int(j), int(k)) for j, k in r] for r in start]
    found = incumbent(inst, flight_time=flight_mode, patience=12, start_routes=start_ints, budget_s=HEURISTIC_CAP_S,
                      stall_s=HEURISTIC_STALL_S,
                      wall_deadline=math.inf if track.deadline is None else
                      time.perf_counter() + track.share(HEURISTIC_SHARE))
    heuristic_routes = None if found is None else _as_routes(found[0])
    u_start = math.inf
    if found is not None:
        sched0 = earliest_schedule(inst, heuristic_routes)
        u_start = _primary_value(inst, primary, heuristic_routes, sched0)
    track.update("heuristic", incumbent=None if found is None else u_start,
                 bound=combinatorial_bound(inst, flight_time=flight_mode))
    if found is not None and not inst.robust and not flight_mode:
        # No task of an optimal plan is later than its t_f <= J* <= J(heuristic): a tighter horizon, smaller Ms.
        inst = replace(inst, horizon=min(inst.horizon, found[1].makespan_objective * (1 + 1e-9) + 1e-9))
    # (not for --formulation paper: who asks for the seed paper's model gets it built and reported)
    if found is not None and track.within(settings.gap) and settings.formulation != "paper":
        return _heuristic_plan(inst, settings, None, heuristic_routes, track, notes,
                               "the bound proves the heuristic plan")
    background = _Background.start(inst, track, heuristic_routes) if (
        found is not None and primary == "makespan" and settings.formulation != "paper"
        and time.process_time() - track.cpu_started >= PRIMAL_CHILD_AFTER_S) else None
    try:
        return _solve_rest(inst, settings, build, track, notes, found, heuristic_routes, u_start, background)
    finally:
        if background is not None:
            background.stop()


def _solve_rest(inst: Instance, settings: Settings, build: Builder, track: _Tracker, notes: list[str],
                found: tuple | None, heuristic_routes: Routes | None, u_start: float,
                background: "_Background | None") -> Plan:
    """solve()'s steps 2 and 3 (the model, the bound, the search) from the heuristic's plan `found`
    (`heuristic_routes`, of value `u_start`), with the local search in the `background` child, if any."""
    primary = "flight-time" if settings.objective == Objective.FLIGHT_TIME else "makespan"
    flight_mode = primary == "flight-time"

    # 2. The model, and its LP relaxation's bound (valid for the problem when the model holds every plan better
    # than the heuristic's: the optimum is either such a plan or the heuristic's own).
    model = build(inst, settings, Start(found, None if track.deadline is None else
                                        time.perf_counter() + track.share(BUILD_SHARE)))
    track.update("model built" if model.complete else "model cut short")
    while not model.complete and found is not None and track.deadline is not None and \
            track.remaining() > RETRY_MIN_S:
        # Too many routes under the heuristic's value to enumerate in time: a better value prunes far more (15 x 20
        # seed 0: U 17.83, more than 30 000 routes and cut short; U 15.44, 23 358 routes, complete), so the
        # heuristic goes on from its plan for a share of the time left and the model is built again with its value.
        more = incumbent(inst, flight_time=flight_mode, patience=10**9, start_routes=found[0], budget_s=math.inf,
                         wall_deadline=time.perf_counter() + track.share(RETRY_SHARE))
        if more is None:
            break
        more_routes = _as_routes(more[0])
        value = _primary_value(inst, primary, more_routes, earliest_schedule(inst, more_routes))
        if not value < u_start - 1e-9 * (1.0 + abs(u_start)):
            break
        found, heuristic_routes, u_start = more, more_routes, value
        track.update("heuristic", incumbent=value)
        if not inst.robust and not flight_mode:
            inst = replace(inst, horizon=min(inst.horizon, found[1].makespan_objective * (1 + 1e-9) + 1e-9))
        model = build(inst, settings, Start(found, time.perf_counter() + track.share(BUILD_SHARE)))
        track.update("model built" if model.complete else "model cut short")
    if not model.complete and found is not None and not _expired(track):
        # Too large to enumerate in time: the solver would search a restriction (tried: CBC proves the least-bound
        # routes hold nothing better and overruns its limit on many more), while the heuristic keeps improving
        # with time (15 x 20: 23.4 after 5 s, 17.4 after 30 s): give it the rest, from its plan.
        more = incumbent(inst, flight_time=flight_mode, patience=10**9, start_routes=found[0], budget_s=math.inf,
                         wall_deadline=time.perf_counter() + max(0.0, (track.remaining() or 0.0) - FINISH_S))
        if more is not None:
            more_routes = _as_routes(more[0])
            value = _primary_value(inst, primary, more_routes, earliest_schedule(inst, more_routes))
            if value < u_start:
                heuristic_routes, u_start = more_routes, value
                track.update("heuristic", incumbent=value)
        if background is not None:
            for cand, value in background.plans(wait=True):
                if value < u_start:
                    heuristic_routes, u_start = cand, value
                    track.update("heuristic", incumbent=value)
        return _heuristic_plan(inst, settings, model, heuristic_routes, track, notes,
                               "too large to enumerate every route in the time limit: the heuristic's best plan")
    windows = model.window is not None and model.complete and found is not None and primary == "makespan"
    # (not before the window search, whose first LP is this one restricted to plans better than the incumbent, with
    # the window rows: ~0.1 s of CasADi's HiGHS at 10 x 5 for a bound the search's first LP already gives)
    if model.complete and not windows and not _expired(track):
        try:
            lp = _run(model, primary, settings, _solver_limit(track), relax=True)
            track.update("LP bound", bound=min(u_start, float(lp.objective)))
        except (PlannerError, InfeasibleError) as exc:  # an LP that stops early proves nothing; go on
            log.info("LP relaxation gave no bound: %s", exc)
    if found is not None and (track.within(settings.gap) or _expired(track)):
        return _heuristic_plan(inst, settings, model, heuristic_routes, track, notes,
                               "the bound proves the heuristic plan" if track.within(settings.gap) else
                               "the time limit struck before the solver ran; this is the heuristic plan")

    # 3. The MILP, started from the heuristic plan: searched window by window of the makespan where the formulation
    # offers windows, else as one model.
    if windows:
        routes, status, results = _window_search(inst, settings, model, track, heuristic_routes, u_start,
                                                 background)
        return _finish(inst, settings, model, routes, status, notes, results, track)
    if background is not None:
        background.stop()  # (the solver's search, not windows: it takes no incumbents on the way)
    x0 = None
    if found is not None and model.encode is not None:
        x0 = model.encode(heuristic_routes, earliest_schedule(inst, heuristic_routes))
    track.update(f"solving ({settings.solver.value})")
    try:
        try:
            res = _run(model, primary, settings, _solver_limit(track), x0=x0, gap=settings.gap,
                       cpu_share=track.cpu_share())
        except InfeasibleError as exc:
            if model.complete or isinstance(exc, NoPlanInTimeError):
                raise
            raise NoPlanInTimeError("no plan found within the time limit among the routes enumerated in time") \
                from exc
    except NoPlanInTimeError:
        if found is None:
            raise
        return _heuristic_plan(inst, settings, model, heuristic_routes, track, notes,
                               "the solver found no plan within the time limit; this is the heuristic plan")
    routes = model.decode(res.x)
    value = _primary_value(inst, primary, routes, earliest_schedule(inst, routes))
    proven = model.complete and res.status == "optimal"
    solver_bound = res.bound if model.complete and res.bound is not None else -math.inf
    track.update("solved", incumbent=value, bound=value if proven else min(u_start, solver_bound))
    if found is not None and u_start < value - 1e-9 * (1 + abs(value)):
        routes, value = heuristic_routes, u_start  # the solver stopped on something worse than its start
    results = [res]
    status = PlanStatus.OPTIMAL if proven else PlanStatus.FEASIBLE
    if primary != "makespan":
        # Lexicographic tie-break: the best makespan objective among plans with the primary value found.
        x = model.encode(routes, earliest_schedule(inst, routes)) if model.encode is not None else res.x
        cost, _ = model.costs[primary]
        j1 = float(cost @ (x if x is not None else res.x))
        cap = j1 + 1e-7 * (1.0 + abs(j1))
        try:
            res2 = _run(model, "makespan", settings, _solver_limit(track, floor=1.0), extra=(cost, cap), x0=x,
                        cpu_share=track.cpu_share())
        except NoPlanInTimeError:
            res2 = MilpResult("no_solution", None, None, None, None, 0.0, "tie-break: no incumbent in time")
        results.append(res2)
        if res2.x is not None:
            routes = model.decode(res2.x)
            if res2.status != "optimal":
                status = PlanStatus.FEASIBLE
        else:
            status = PlanStatus.FEASIBLE
    if status == PlanStatus.FEASIBLE and track.within(None) and model.complete and primary == "makespan":
        status = PlanStatus.OPTIMAL  # the bound closed the gap (e.g. the LP bound equals the solver's plan)
    return _finish(inst, settings, model, routes, status, notes, results, track)


# A makespan window narrower than this share of the incumbent's makespan, or with at most WINDOW_ROUTES routes
# that fit in it, is searched as a MILP; a wider one is halved (each half's LP bound is computed first).
WINDOW_SHARE, WINDOW_ROUTES = 0.03, 150
# A window's solver gets this share of the time left (at least WINDOW_MIN_S); one it cannot settle in that time is
# halved, so that no single window holds the whole limit while the others wait at their LP bounds.
WINDOW_TIME_SHARE, WINDOW_MIN_S = 0.25, 1.0
# A narrow window's first look by the solver, before it is split on task times; 0: none, the window is split at
# once (measured at 8 x 12 and 10 x 15: 1 s beat 3 s and the quarter of the time left while each window LP cost
# ~40 ms; with the priced LPs, ~25 ms, no look beats 1 s: 8x12 seed 1 16.8 against 33.6 s, seed 4 10.7 against
# 13.9 s, seed 0 45.4 against 52.5 s, 10x15 seed 1 proven in 55.9 s against 0.32 % open at 60 s, load 2.3-4;
# most 1 s looks at 8 x 12 ended with nothing).
WINDOW_FIRST_S = 0.0
# The primal heuristic of the window search (as MIP solvers run theirs between nodes): once the windows have gone
# PRIMAL_STALL_S wall seconds without a better plan, the local search runs for PRIMAL_RUN_S seconds, from the
# incumbent and, every other run, from the least-bound open window's LP solution (repaired into a plan); a better
# plan lowers the cap, which closes windows (the gap is relative: the incumbent counts as much as the bound). A run
# that finds nothing better doubles the wait before the next, so that where the windows find the plans (8 x 12,
# 10 x 15: the heuristic's plan is often optimal, or one the local search does not reach) the windows keep most
# of the time. A run is shorter when the proven gap is below PRIMAL_GAP (PRIMAL_RUN_S times gap / PRIMAL_GAP): no
# plan can gain more than the gap, and with a close bound the windows are nearer their proof (8 x 12 seed 0, gap
# ~2 % after 8 s: 17 -> 29 s with full 8 s runs). PRIMAL_STALL_S = inf: never.
PRIMAL_STALL_S, PRIMAL_RUN_S, PRIMAL_MIN_S, PRIMAL_GAP = 8.0, 8.0, 0.1, 0.05
PRIMAL_PATIENCE = 10**9  # perturbations without a gain (the slice stops it first)
# A run also stops once it has gone this many CPU seconds, and as long as its last gain took, without a gain
# (planner.heuristic.incumbent's stall_s, as the first heuristic's): a run that finds nothing costs ~1 s, not its slice.
PRIMAL_STALL_CPU_S = HEURISTIC_STALL_S
PRIMAL_FROM_LP = True
# The root window LP over a restricted master started from the incumbent's columns, the rest priced in, once the
# model has at least ROOT_PRICED_COLUMNS columns (below, all at once is as fast): at 15 x 20 (57 000 routes, ~115 000
# columns and ~170 000 rows) HiGHS took ~8-15 s on the whole LP, most of a 60 s solve's window search.
ROOT_PRICED, ROOT_PRICED_COLUMNS = True, 2_000


# The primal heuristic in a forked child beside the solve, on the machine's other core (PRIMAL_PARALLEL; where fork
# and a second CPU are there): from the end of the first heuristic, through the route enumeration (8-20 s at
# 15 x 20, when nothing else could lower the incumbent) and the window search, one slice after another (each
# PRIMAL_RUN_S wall seconds at most, or its stall: PRIMAL_STALL_CPU_S CPU seconds, and as long as its last gain
# took, without a gain), each from the incumbent or, every other slice in the windows, from the least-bound open
# window's LP solution, with a seed of its own; the windows take its plans as incumbents between their LPs. Only
# where the first heuristic ran at least PRIMAL_CHILD_AFTER_S CPU seconds: a smaller instance is solved before a
# child would find anything (a fork of a ~1 GB process costs ~10-50 ms).
PRIMAL_PARALLEL, PRIMAL_CHILD_AFTER_S = True, 1.0
# The child's niceness: it takes a core no one else wants, not the solve's own when the machine is full (under load
# 5 on the 2 cores, at the parent's priority, it halved the CPU the windows got: 15 x 20 seed 0 52 -> 37 s of 60).
PRIMAL_CHILD_NICE = 19


class _Background:
    """The local search in a forked child (planner.child.ChildCall), one slice at a time; `plans` hands on what
    finished slices found, `run` starts the next, `stop` kills the child."""

    def __init__(self, inst: Instance, track: _Tracker) -> None:
        self.inst, self.track = inst, track
        self.child: ChildCall | None = None
        self.slices = 0

    @classmethod
    def start(cls, inst: Instance, track: _Tracker, routes: Routes) -> "_Background | None":
        """A background search from `routes`, or None where it cannot run (PRIMAL_PARALLEL off, no fork, one CPU)."""
        if not PRIMAL_PARALLEL or not hasattr(os, "fork") or (os.cpu_count() or 1) < 2:
            return None
        out = cls(inst, track)
        out.run(routes)
        return out

    @property
    def running(self) -> bool:
        return self.child is not None

    def run(self, routes: Routes) -> None:
        """The next slice, from `routes` (repaired into a plan), unless the time left is too short for one."""
        left = self.track.remaining()
        budget = PRIMAL_RUN_S if left is None else min(PRIMAL_RUN_S, left - 2 * FINISH_S)
        if budget < PRIMAL_MIN_S:
            return
        self.slices += 1
        inst, seed, deadline = self.inst, self.slices, time.perf_counter() + budget
        start = [[(int(j), int(k)) for j, k in r] for r in routes]

        def call():
            gc.freeze()  # the parent's objects stay out of the child's collections: their pages are not copied
            os.nice(PRIMAL_CHILD_NICE)
            found = incumbent(inst, patience=PRIMAL_PATIENCE, budget_s=math.inf, seed=seed, start_routes=start,
                              wall_deadline=deadline, stall_s=PRIMAL_STALL_CPU_S)
            return None if found is None else found[0]

        self.child = ChildCall(call)

    def plans(self, wait: bool = False) -> list[tuple[Routes, float]]:
        """The finished slice's plan and its makespan objective ([] while it runs, or when it found none); with
        `wait`, the running slice's, waiting until its deadline."""
        if self.child is None or not (self.child.ready(PRIMAL_RUN_S + CHILD_GRACE_S if wait else 0.0)):
            return []
        found = self.child.result(0.0)
        self.child = None
        if found is None:
            return []
        routes = _as_routes(found)
        value = _primary_value(self.inst, "makespan", routes, earliest_schedule(self.inst, routes))
        log.info("background heuristic, slice %d: %.6g", self.slices, value)
        return [(routes, value)] if math.isfinite(value) else []

    def stop(self) -> None:
        if self.child is not None:
            self.child.kill()
            self.child = None


def _incumbent_start(model: Model, inst: Instance, routes: Routes) -> LpStart | None:
    """The root window LP's first master: the incumbent's columns (its routes, their delays, t_f), the rest priced
    in (planner.milp.solve_lp), not every column at once; None (all at once) when the model cannot encode them
    or has fewer than ROOT_PRICED_COLUMNS columns."""
    if not ROOT_PRICED or model.encode is None or model.milp.n_vars < ROOT_PRICED_COLUMNS:
        return None
    x = model.encode(routes, earliest_schedule(inst, routes))
    if x is None:
        return None
    return LpStart(np.flatnonzero(x != 0), np.zeros(0, dtype=np.int64), None)


def _window_search(inst: Instance, settings: Settings, model: Model, track: _Tracker, routes: Routes,
                   value: float, background: "_Background | None" = None
                   ) -> tuple[Routes, PlanStatus, list[MilpResult]]:
    """Branch on the makespan: best-first over windows [a, b] of t_f, each bounded by the LP relaxation of the
    model restricted to it (routes that cannot be flown with t_f <= b go, the rest's delays shrink, t_f >= a
    holds, so the LP no longer averages the makespan over routes far apart). A window whose bound reaches the
    incumbent is closed; a narrow one is searched by the solver for a plan better than the incumbent (a row
    cost <= the incumbent's value, less the gap asked for: infeasible closes it); a wide one is halved. The
    proven bound is the least over the open windows (and what closed windows proved), so it holds whenever the
    time limit strikes. Returns the best routes, the status and the solver results."""
    cost, _ = model.costs["makespan"]
    cost = np.asarray(cost, dtype=float)
    gap = settings.gap or 0.0
    sched = earliest_schedule(inst, routes)
    mean = inst.mean
    makespan = max([float(sched.tracks[v][q, mean]) for v in range(len(routes))
                    for q, (_, k) in enumerate(routes[v]) if k == Task.VERIFY] + [0.0])
    narrow = WINDOW_SHARE * max(makespan, 1e-9)
    proven = math.inf  # the least bound proven by the closed windows
    results: list[MilpResult] = []
    integer = np.asarray(model.milp.integer, dtype=bool)

    def cap_of(v: float) -> tuple[float, float]:
        """(cap, closed_at): only plans of value <= cap are sought; a window without one proves closed_at (with
        no gap asked for, the value itself: better by less than 1e-9 relative is rounding)."""
        cap = v - max(gap * abs(v), 1e-9 * (1.0 + abs(v)))
        return cap, (cap if gap else v)

    cap, closed_at = cap_of(value)

    def window(a: float, b: float, boxes: tuple, fixed) -> tuple[Milp, Milp | None]:
        """The model restricted to the window, and that within the variable bounds `fixed` an enclosing window's
        reduced costs proved (None: none; see lp_bound), or None when these leave it no solution."""
        base = replace(model.window(a, b, cap, boxes), cost=cost)
        if fixed is None:
            return base, base
        lo_at, lo_val, hi_at, hi_val = fixed
        lo, hi = base.var_lb.copy(), base.var_ub.copy()
        lo[lo_at] = np.maximum(lo[lo_at], lo_val)
        hi[hi_at] = np.minimum(hi[hi_at], hi_val)
        return base, None if np.any(lo > hi) else replace(base, var_lb=lo, var_ub=hi)

    def lp_bound(a: float, b: float, boxes: tuple, floor: float, basis=None, fixed=None) -> tuple:
        """The window's LP bound on plans of value <= cap (inf: none has its makespan there), at least `floor`,
        the LP's solution (None if it has none), the columns it ended with (None if none), priced from the
        parent window's (every window's LP has the same rows and columns: planner.milp.solve_lp), and the
        variable bounds its reduced costs prove for plans of value <= cap in it, with those `fixed` for the
        window around (planner.milp.fixed_by_reduced_cost: a route that would raise the bound above cap is not
        flown in any window inside), as the (indices, values) of the lower and upper bounds tighter than the
        window's own (few: kept with every open window)."""
        base, m = window(a, b, boxes, fixed)
        if m is None:
            return math.inf, None, None, None
        res, out = solve_lp(m, basis, _solver_limit(track))
        if res.status == "infeasible":
            return math.inf, None, None, None
        if res.status != "optimal":
            return floor, None, None, fixed
        lo, hi = fixed_by_reduced_cost(m, res, cap)
        lo_at, hi_at = np.flatnonzero(lo > base.var_lb), np.flatnonzero(hi < base.var_ub)
        return max(floor, float(res.bound)), res.x, out, (lo_at, lo[lo_at], hi_at, hi[hi_at])

    def children(a: float, b: float, boxes: tuple, at) -> list[tuple[float, float, tuple]]:
        """Two halves of the window: on the task time `at` ((target, task), time) where given, else on t_f."""
        if at is None:
            mid = 0.5 * (a + b)
            return [(a, mid, boxes), (mid, b, boxes)]
        jk, t = at
        log.debug("window [%.6g, %.6g] split on %s%d at %.6g", a, b, "cav"[jk[1]], jk[0] + 1, t)
        old = {k: (lo_, hi_) for k, lo_, hi_ in boxes}
        lo_, hi_ = old.get(jk, (-math.inf, math.inf))
        rest = tuple(box for box in boxes if box[0] != jk)
        return [(a, b, rest + ((jk, lo_, t),)), (a, b, rest + ((jk, t, hi_),))]

    planned = sorted((int(j), int(k)) for j, k in zip(*np.nonzero(inst.planned)))

    def rounded(x: np.ndarray | None) -> None:
        """A plan from an LP solution: each vehicle's heaviest route, when these do every task once and beat
        the incumbent (a cheap search at every window the LP bounds)."""
        nonlocal routes, value, cap, closed_at, stalled_since
        if x is None:
            return
        cand = model.decode(x)
        if sorted((int(j), int(k)) for r in cand for j, k in r) != planned:
            return
        cand_value = _primary_value(inst, "makespan", cand, earliest_schedule(inst, cand))
        if cand_value < value:
            routes, value = cand, cand_value
            cap, closed_at = cap_of(value)
            stalled_since = time.perf_counter()
            track.update("windows", incumbent=value)

    stalled_since = time.perf_counter()  # the last better plan, or the primal heuristic's last run
    primal_runs, primal_wait = 0, PRIMAL_STALL_S

    def primal(x: np.ndarray | None) -> None:
        """The local search for a slice of the time left, from the incumbent (or from `x`, an LP solution,
        repaired into a plan: each vehicle's heaviest route, tasks done twice dropped, missing ones inserted)."""
        nonlocal routes, value, cap, closed_at, stalled_since, primal_runs, primal_wait
        now = time.perf_counter()
        left = track.remaining()
        budget = PRIMAL_RUN_S * min(1.0, (track.gap if track.gap is not None else 1.0) / PRIMAL_GAP)
        budget = budget if left is None else min(budget, left - 2 * FINISH_S)
        primal_runs += 1
        primal_wait *= 2
        if budget >= PRIMAL_MIN_S:
            start = model.decode(x) if x is not None else routes
            found = incumbent(inst, patience=PRIMAL_PATIENCE, budget_s=math.inf, seed=primal_runs,
                              start_routes=[[(int(j), int(k)) for j, k in r] for r in start],
                              wall_deadline=now + budget, stall_s=PRIMAL_STALL_CPU_S)
            if found is not None:
                cand = _as_routes(found[0])
                cand_value = _primary_value(inst, "makespan", cand, earliest_schedule(inst, cand))
                log.info("windows: primal heuristic %d from %s, %.3f s: %.6g (incumbent %.6g)", primal_runs,
                         "an LP" if x is not None else "the incumbent", time.perf_counter() - now, cand_value,
                         value)
                if cand_value < value:
                    routes, value = cand, cand_value
                    cap, closed_at = cap_of(value)
                    primal_wait = PRIMAL_STALL_S
                    track.update("windows (heuristic)", incumbent=value)
        stalled_since = time.perf_counter()

    def from_background(x: np.ndarray | None) -> None:
        """The background child's plans (planner.solve._Background) as incumbents; its next slice starts from the
        incumbent or, every other slice, from `x`, the least-bound open window's LP solution."""
        nonlocal routes, value, cap, closed_at, stalled_since
        for cand, cand_value in background.plans():
            if cand_value < value:
                routes, value = cand, cand_value
                cap, closed_at = cap_of(value)
                stalled_since = time.perf_counter()
                track.update("windows (heuristic)", incumbent=value)
        if not background.running:
            background.run(model.decode(x) if x is not None and PRIMAL_FROM_LP and background.slices % 2 else routes)

    if background is not None:
        from_background(None)  # what it found while the model was built
    # t_f <= J <= the incumbent's value (every task time and the weight are >= 0).
    root, root_x, root_basis, root_fixed = lp_bound(0.0, value, (), track.bound,
                                                    _incumbent_start(model, inst, routes))
    rounded(root_x)
    open_: list[tuple[float, float, float, tuple, np.ndarray | None, object, object]] = [
        (root, 0.0, value, (), root_x, root_basis, root_fixed)]
    while open_:
        open_.sort(key=lambda item: item[0])
        if background is not None:
            from_background(open_[0][4])
            open_.sort(key=lambda item: item[0])
        # (with the child too: at niceness 19 it gets little of a full machine, where this one still runs)
        if time.perf_counter() - stalled_since >= primal_wait and not _expired(track):
            primal(open_[0][4] if PRIMAL_FROM_LP and primal_runs % 2 else None)
            open_.sort(key=lambda item: item[0])
        lb, a, b, boxes, x, basis, fixed = open_[0]
        # (lb bounds the window's plans of value <= cap only: with a gap asked for, the others are bounded by
        # closed_at, not by the incumbent's value)
        track.update("windows", bound=min(value, proven, lb, closed_at))
        if lb > cap:  # so are all the others
            proven = min(proven, closed_at, lb)
            open_.clear()
            break
        if _expired(track):
            break
        open_.pop(0)
        m = window(a, b, boxes, fixed)[1]
        if m is None:  # the incumbent improved since: its cap leaves the window nothing
            proven = min(proven, closed_at)
            continue
        fits = int(np.count_nonzero(m.var_ub[integer] > 0))
        # A narrow window is split on the task time its LP averages most (halving t_f further leaves the LP where
        # it was: what it averages then is the Σ T part); the solver sees it first, briefly (WINDOW_FIRST_S > 0),
        # and again once the LP averages no task or few routes are left.
        at = model.split(x) if (model.split is not None and x is not None and b - a <= narrow) else None
        if fits <= WINDOW_ROUTES or (b - a <= narrow and (at is None or (not boxes and WINDOW_FIRST_S > 0))):
            # Only a plan better than the incumbent (by the gap asked for) is sought: a row cost <= cap.
            nz = np.flatnonzero(cost)
            m = replace(m, a_row=np.concatenate([m.a_row, np.full(nz.size, m.n_rows)]),
                        a_col=np.concatenate([m.a_col, nz]), a_val=np.concatenate([m.a_val, cost[nz]]),
                        row_lb=np.append(m.row_lb, -math.inf), row_ub=np.append(m.row_ub, cap))
            track.update(f"windows ({settings.solver.value})")
            left = _solver_limit(track)
            limit = None if left is None else min(left, max(WINDOW_MIN_S, WINDOW_TIME_SHARE * left))
            if at is not None and fits > WINDOW_ROUTES:  # a first look: the split is there to fall back on
                limit = WINDOW_FIRST_S if limit is None else min(limit, WINDOW_FIRST_S)
            res = solve_milp(m, settings.solver.value, limit, cpu_share=track.cpu_share())
            results.append(res)
            log.info("window [%.6g, %.6g]%s (%d routes): %s in %.3f s (%s)", a, b,
                     "".join(f" {'cav'[k]}{j + 1} in [{lo_:.4g}, {hi_:.4g}]" for (j, k), lo_, hi_ in boxes), fits,
                     res.status, res.seconds, res.raw_status)
            if res.x is not None and res.status in ("optimal", "feasible"):
                found_routes = model.decode(res.x)
                found_value = _primary_value(inst, "makespan", found_routes, earliest_schedule(inst, found_routes))
                if found_value < value:
                    routes, value = found_routes, found_value
                    cap, closed_at = cap_of(value)
                    stalled_since = time.perf_counter()
                    track.update("windows", incumbent=value)
            if res.status == "infeasible":
                proven = min(proven, closed_at)
                continue
            if res.status == "optimal":
                proven = min(proven, value)  # the window's optimum (or within rounding of the incumbent)
                continue
            # Cut short: at its bound (or the solver's, if higher), split if time is left, else it stays open.
            lb = max(lb, res.bound if res.bound is not None else -math.inf)
            if _expired(track) or (b - a <= 1e-9 * (1.0 + abs(b)) and at is None):
                open_.append((lb, a, b, boxes, x, basis, fixed))
                break
        for lo_, hi_, bx in children(a, b, boxes, at):
            child, cx, cbasis, cfixed = lp_bound(lo_, hi_, bx, lb, basis, fixed)
            rounded(cx)
            if _expired(track) and not math.isfinite(child):
                child = lb  # an LP cut short proves nothing about the window
            if child <= cap:
                open_.append((child, lo_, hi_, bx, cx, cbasis, cfixed))
            else:
                proven = min(proven, closed_at, child)
    bound = min([value, proven] + [min(item[0], closed_at) for item in open_])  # (closed_at: as in the loop)
    track.update("windows", incumbent=value, bound=bound)
    status = PlanStatus.OPTIMAL if track.within(None) else PlanStatus.FEASIBLE
    if not results:
        results.append(MilpResult("feasible" if status == PlanStatus.FEASIBLE else "optimal", None, None, bound,
                                  None, 0.0, "windows: closed by their LP bounds"))
    return routes, status, results


def objective_notes(inst: Instance, settings: Settings) -> list[str]:
    """What the plan's notes say about its objective (survivors: constant, planned for the makespan)."""
    if settings.objective != Objective.SURVIVORS:
        return []
    survivors = inst.problem.n_vehicles - int(inst.planned[:, Task.ATTACK].sum())
    return [f"with perishable munitions every attack expends its vehicle, so the survivors are "
            f"w - n = {survivors} whatever the plan; planned for the makespan objective instead"]


def _as_routes(visits) -> Routes:
    return tuple(tuple((int(j), Task(k)) for j, k in r) for r in visits)


def _primary_value(inst: Instance, primary: str, routes: Routes, sched: "Schedule | None") -> float:
    """The primary objective (makespan objective or flight time, expected values) of routes at `sched`."""
    if sched is None:
        return math.inf
    p = inst.problem
    mean = inst.mean
    if primary == "flight-time":
        total = 0.0
        for v, visits in enumerate(routes):
            prev = p.source_node(v)
            for j, k in visits:
                total += float(inst.tracks[mean, v, k, prev, j])
                prev = j
        return total
    times = [float(sched.tracks[v][q, mean]) for v in range(len(routes)) for q in range(len(routes[v]))]
    verify = [float(sched.tracks[v][q, mean]) for v in range(len(routes)) for q, (_, k) in enumerate(routes[v])
              if k == Task.VERIFY]
    return max(verify + [0.0]) + p.task_weight * sum(times)


def _expired(track: _Tracker) -> bool:
    left = track.remaining()
    return left is not None and left <= FINISH_S


def _solver_limit(track: _Tracker, floor: float = 0.05) -> float | None:
    left = track.remaining()
    return None if left is None else max(floor, left - FINISH_S)


def _heuristic_plan(inst: Instance, settings: Settings, model: Model | None, routes: Routes, track: _Tracker,
                    notes: list[str], why: str) -> Plan:
    """The heuristic's plan, returned when the bound proves it (within the gap asked for) or time ran out."""
    status = PlanStatus.OPTIMAL if track.within(None) and settings.objective != Objective.FLIGHT_TIME \
        else PlanStatus.FEASIBLE  # flight-time: its makespan tie-break is not proven
    if status == PlanStatus.FEASIBLE:
        notes.append(why)
    log.info("%s (gap %s)", why, track.gap)
    if model is None:
        model = Model(name=settings.formulation, milp=_EMPTY, costs={}, decode=lambda x: routes)
    res = MilpResult("feasible", None, None, None, None, 0.0, why)
    return _finish(inst, settings, model, routes, status, notes, [res], track)


def routes_plan(inst: Instance, settings: Settings, routes: Routes, started: float, bound: float,
                notes: list[str]) -> Plan:
    """The validated plan of fixed `routes` made by a baseline (settings.planner) at their earliest schedule, with
    the proven lower `bound` on the primary objective; `started` is the solve's perf_counter() start. Status
    optimal only when the bound proves it (flight-time: never, its makespan tie-break is not proven)."""
    track = _Tracker(None, None)
    track.started = started
    primary = "flight-time" if settings.objective == Objective.FLIGHT_TIME else "makespan"
    track.update(settings.planner.value, incumbent=_primary_value(inst, primary, routes,
                                                                  earliest_schedule(inst, routes)), bound=bound)
    status = PlanStatus.OPTIMAL if track.within(None) and primary == "makespan" else PlanStatus.FEASIBLE
    name = settings.planner.value
    model = Model(name=name, milp=_EMPTY, costs={}, decode=lambda x: routes)
    res = MilpResult("feasible", None, None, None, None, 0.0, name)
    plan = _finish(inst, settings, model, routes, status, notes, [res], track)
    return replace(plan, planner=name, solver=replace(plan.solver, name=name))


def time_routes(problem: Problem, settings: Settings, plan: Plan, note: str) -> Plan | None:
    """`plan`'s routes (who does which task, in which order) at their earliest schedule on `problem`, another
    table of the same vehicles and targets (its legs timed on the headings these routes fly them with, say): the
    plan as that table times it, with `note` saying so; None when the routes keep no schedule there (endurance) or
    break one of its rules (a turnaround shorter than the separation). The status and the solver's report (bound,
    gap) stay `plan`'s: they prove the assignment on the table it was solved on."""
    routes: list[RouteVisits] = [() for _ in range(problem.n_vehicles)]
    for r in plan.routes:
        routes[r.vehicle] = tuple((x.target, x.task) for x in r.visits)
    inst = make_instance(problem, settings)
    sched = earliest_schedule(inst, tuple(routes))
    if sched is None:
        return None
    model = Model(name=plan.model.formulation, milp=_EMPTY, costs={}, decode=lambda x: tuple(routes))
    timed = _assemble(inst, settings, model, tuple(routes), sched, plan.status, [], [], _Tracker(None, None))
    out = replace(plan, objective=timed.objective, makespan=timed.makespan, tasks=timed.tasks,
                  departures=timed.departures, routes=timed.routes, notes=(*plan.notes, note), meta=problem.meta)
    return None if validate_plan(problem, out) else out


def _finish(inst: Instance, settings: Settings, model: Model, routes: Routes, status: PlanStatus, notes: list[str],
            results: list[MilpResult], track: _Tracker) -> Plan:
    sched = earliest_schedule(inst, routes)
    if sched is None:
        raise PlannerError(f"formulation {model.name!r} returned routes that admit no schedule: {routes}")
    plan = _assemble(inst, settings, model, routes, sched, status, notes, results, track)
    problems = validate_plan(inst.problem, plan)
    if problems:
        raise PlannerError(f"formulation {model.name!r} produced an invalid plan: " + "; ".join(problems[:5]))
    return plan


def _run(model: Model, objective: str, settings: Settings, limit: float | None,
         extra: tuple[np.ndarray, float] | None = None, x0: np.ndarray | None = None, relax: bool = False,
         gap: float | None = None, cpu_share: float = 1.0) -> MilpResult:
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
    # Bonmin solves no plain LP through CasADi's MILP path: the relaxation goes to HiGHS whatever the solver.
    solver = "highs" if relax else settings.solver.value
    res = solve_milp(milp, solver, limit, x0=x0, relax=relax, gap=gap, cpu_share=cpu_share)
    log.info("%s/%s on %s%s: %s in %.3f s (%s)", model.name, solver, objective, " (LP)" if relax else "", res.status,
             res.seconds, res.raw_status)
    if res.status == "infeasible":
        raise InfeasibleError("no plan exists: the solver proved no plan exists")
    if res.status == "no_solution":
        raise NoPlanInTimeError(f"no plan found within the time limit of {limit:g} s")
    if relax and res.status != "optimal":
        raise PlannerError(f"LP relaxation: {res.raw_status}")
    if res.status not in ("optimal", "feasible") or res.x is None:
        raise PlannerError(f"solver {solver} failed: {res.raw_status}")
    return res


def _assemble(inst: Instance, settings: Settings, model: Model, routes: Routes, sched: Schedule,
              status: PlanStatus, notes: list[str], results: list[MilpResult], track: _Tracker) -> Plan:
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
    # The proof: the tracker's bound is on the primary objective of the plans it saw; the plan returned is the
    # best of them up to the tie-break, which does not change the primary value.
    primary = _primary_value(inst, "flight-time" if settings.objective == Objective.FLIGHT_TIME else "makespan",
                             routes, sched)
    bound = primary if status == PlanStatus.OPTIMAL else min(track.bound, primary)
    if settings.objective == Objective.SURVIVORS:
        bound = objective  # constant whatever the plan: proven
    gap = 0.0 if status == PlanStatus.OPTIMAL else relative_gap(objective, bound)
    seconds = time.perf_counter() - track.started
    raw = " | ".join(r.raw_status for r in results)
    return Plan(
        status=status, objective_name=settings.objective.value, objective=objective, makespan=makespan,
        tasks=tuple(tasks), departures=tuple(Departure(v, delays[v]) for v in range(p.n_vehicles)),
        routes=tuple(plan_routes), model=model.size,
        solver=SolverReport(settings.solver.value, seconds, gap, raw, bound),
        fuzzy=settings.fuzzy.value, alpha=inst.alpha, separation=p.separation, notes=tuple(notes), done=p.done,
        clock_s=p.clock_s, meta=p.meta)
