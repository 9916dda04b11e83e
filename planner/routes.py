"""The route formulation ("fast"): one enumerated route per vehicle, task times through per-route delays.

Every vehicle flies a route: a sequence of classify/verify visits to distinct targets, ending in the sink or
in an attack (from outside, or the turnaround right after classifying that target). Since the seed's timing
rows leave no slack en route, a route fixes every task time up to its vehicle's departure delay d_v: the
time of visit p on track r is d_v + offset[p, r]. So the model chooses one route per vehicle and carries the
delay of the chosen route in a variable of its own (the disaggregated, convex-hull form of "d_v when route
q is chosen"):

    y_q in {0, 1}                    route q (of vehicle v(q)) is flown
    z_q >= 0                         the delay of route q when flown (0 otherwise)
    t_f >= 0                         the makespan
    Σ_{q of v} y_q = 1               every vehicle flies one route (the empty route is the sink)
    Σ_{q covers (j,k)} y_q = 1       every planned task done once
    dmin_q y_q <= z_q <= dmax_q y_q  per-route delay window (from the data and an incumbent)
    T_lo(j,k) - T_hi(j,k-1) >= sep   precedence, with T_tr(j,k) = Σ_{q covers (j,k)} (z_q + off_q,tr y_q)
    t_f >= T_mean(j, verify)         the makespan (seed eq. 5)
    t_f >= Σ_{q in g} tf_q y_q       for each vehicle and each task group g: valid cuts from route bounds

and minimises t_f + c Σ T_mean (the makespan objective) or Σ flight(q) y_q (flight-time). Before the solver
sees anything, a heuristic plan (planner.heuristic) gives an upper bound U, and a route is dropped when a
lower bound on the objective of any plan that flies it exceeds U (its own tasks at their earliest times, the
other tasks at the earliest any other vehicle can do them, precedence propagated); the bounds are iterated to
a fixpoint. What is dropped cannot be in a plan better than U, so the optimum is the paper model's.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from planner.bounds import TaskBounds, min_arcs_in
from planner.heuristic import Timing
from planner.milp import Milp
from planner.settings import Settings
from planner.solve import Instance, Model, Start
from planner.vocabulary import Objective, Task

log = logging.getLogger(__name__)

NAME = "fast"
C, A, V = int(Task.CLASSIFY), int(Task.ATTACK), int(Task.VERIFY)
# CBC's cut generators cost far more than they save on this model (measured: 5-20x slower with them).
SOLVER_OPTIONS = {"cbc": {"cuts": "off"}}


@dataclass
class _Route:
    """One enumerated route: vehicle, visits ((target, task) ints), offsets (len, R) and its bounds."""

    v: int
    visits: tuple[tuple[int, int], ...]
    off: np.ndarray
    dmin: float = 0.0
    dmax: float = 0.0
    tf: float = 0.0  # lower bound on t_f of any plan flying it
    lb: float = 0.0  # lower bound on the objective of any plan flying it



def _enumerate(tm: Timing, bounds: TaskBounds, ub: float, flight_ub: float | None, es_all: np.ndarray,
               min_in: np.ndarray, deadline: float = math.inf,
               max_routes: int = 10**9) -> tuple[list[_Route], bool]:
    """All routes of every vehicle whose prefix bound stays within the upper bound, and True; or, when the
    deadline passes or more than `max_routes` are found first, the routes found so far and False."""
    n, w, sep, c = tm.n, tm.w, tm.sep, tm.c
    hi, mean = tm.hi, tm.mean
    planned = tm.planned
    tracks = tm.tracks
    allowed = tm.allowed
    crisp = bounds.crisp
    tol = 1e-9 * (1.0 + abs(ub)) + 1e-9
    # Per-task global bounds (any vehicle) on MEAN; a prefix's bound replaces its own tasks' global bounds by
    # their times at delay 0 (extensions only add tasks, each no earlier than its global bound).
    _, _, m_all = bounds.chain(es_all, {})
    sum_all = float(m_all[planned].sum())
    tf_all = max([0.0] + [float(m_all[j, V]) for j in range(n) if planned[j, V]])
    flight_rest = float(min_in[planned].sum()) if flight_ub is not None else 0.0
    out: list[_Route] = []

    def prefix_ok(visits, offs) -> bool:
        f = float(offs[-1][mean]) if offs else 0.0
        rest = flight_rest - sum(min_in[j, k] for j, k in visits)
        return f + rest <= flight_ub + 1e-9 * (1.0 + abs(flight_ub)) + 1e-9

    def extend(state, visits, offs, j, k, o):
        """(ok, state) of the prefix `visits` (whose last visit is (j, k) at offsets o) from its parent's state:
        makespan mode carries the parent's bound sums (total, tf), adding the new visit's terms in the order a
        walk over the visits would (the same floats)."""
        if flight_ub is not None:
            return prefix_ok(visits, offs), state
        if not math.isfinite(ub):
            return True, state
        total, tf = state
        total += o[mean] - m_all[j, k]
        if k == V:
            tf = max(tf, o[mean])
        elif crisp:  # crisp: verify of j comes at least sep (attack) or 2 sep (classify) later
            tf = max(tf, o[mean] + (sep if k == A else 2 * sep))
        return tf + c * total <= ub + tol, (total, tf)

    def emit(v, visits, offs):
        off = np.array(offs) if offs else np.zeros((0, tracks.shape[0]))
        out.append(_Route(v, tuple(visits), off))

    # Level by level (all vehicles' routes of one visit, then of two, ...), so that a deadline or the size cap
    # leaves every vehicle its short routes rather than some vehicles all of theirs and others none.
    frontier = []
    for v in range(w):
        emit(v, [], [])  # straight to the sink
        frontier.append((v, n + v, frozenset(), [], [], (sum_all, tf_all)))
    expanded = 0
    while frontier:
        nxt = []
        for v, node, visited, visits, offs, state in frontier:
            expanded += 1
            # (the clock every 256 expansions; the count, which costs nothing, at each)
            if len(out) > max_routes or (expanded % 256 == 0 and time.perf_counter() > deadline):
                return out, False
            T = tm.endurance[v]
            t_tol = 1e-9 * (1.0 + abs(T)) if math.isfinite(T) else 0.0
            cur = offs[-1] if offs else np.zeros(tracks.shape[0])
            for j in range(n):
                if j in visited:
                    continue
                # attack from outside (terminal)
                if planned[j, A] and allowed[v, A, node, j]:
                    o = cur + tracks[:, v, A, node, j]
                    if o[hi] <= T + t_tol:
                        vs, os_ = visits + [(j, A)], offs + [o]
                        if extend(state, vs, os_, j, A, o)[0]:
                            emit(v, vs, os_)
                for k in (C, V):
                    if not (planned[j, k] and allowed[v, k, node, j]):
                        continue
                    o = cur + tracks[:, v, k, node, j]
                    if o[hi] > T + t_tol:
                        continue
                    vs, os_ = visits + [(j, k)], offs + [o]
                    ok, st = extend(state, vs, os_, j, k, o)
                    if not ok:
                        continue
                    if k == C and planned[j, A] and allowed[v, A, j, j]:
                        o2 = o + tracks[:, v, A, j, j]
                        if o2[hi] <= T + t_tol:
                            vs2, os2 = vs + [(j, A)], os_ + [o2]
                            if extend(st, vs2, os2, j, A, o2)[0]:
                                emit(v, vs2, os2)
                    emit(v, vs, os_)  # end here: on to the sink
                    nxt.append((v, j, visited | {j}, vs, os_, st))
        frontier = nxt
    return out, True


def _prune(bounds: TaskBounds, routes: list[_Route], ub: float, rounds: int = 8,
           deadline: float = math.inf) -> tuple[list[_Route], np.ndarray]:
    """Iterate: bounds of other vehicles from the surviving routes -> delay windows -> drop routes whose
    objective bound exceeds ub, until the deadline. Returns the survivors and the final `others` array
    (w, n, 3, R)."""
    n, w = bounds.n, bounds.w
    R = routes[0].off.shape[1] if routes and routes[0].off.ndim == 2 else 1
    tol = (1e-9 * (1.0 + abs(ub)) + 1e-9) if math.isfinite(ub) else 0.0
    last = None
    oth = None
    for _ in range(rounds):
        best = np.full((w * n * 3, R), math.inf)
        flat = [(rt.v * n + j) * 3 + k for rt in routes for j, k in rt.visits]
        if flat:
            vals = np.concatenate([rt.off + rt.dmin for rt in routes if rt.visits])
            np.minimum.at(best, np.array(flat), vals)
        best = best.reshape(w, n, 3, R)
        oth = bounds.others(best)
        # A vehicle whose others' bounds are those of the round before keeps its routes' bounds (route() is a
        # function of them), and so its routes, which passed then: the last round of a fixpoint costs nothing.
        same = [last is not None and np.array_equal(oth[v], last[v]) for v in range(w)]
        if all(same):
            break
        last = oth
        bases = [None if same[v] else bounds.base(oth[v]) for v in range(w)]
        keep = []
        for count, rt in enumerate(routes):
            if count % 64 == 63 and time.perf_counter() > deadline:
                # Out of time: the rest keep the (weaker, still valid) bounds of the round before, or none.
                keep.extend(routes[count:])
                return keep, oth
            if same[rt.v]:
                keep.append(rt)
                continue
            bounds.route(rt, oth[rt.v], bases[rt.v])
            if not math.isfinite(rt.lb) or rt.lb > ub + tol:
                continue
            T = bounds.tm.endurance[rt.v]
            if rt.visits and rt.off[:, bounds.hi].max() + rt.dmin > T + 1e-9 * (1.0 + abs(T)):
                continue  # the delay precedence forces on it breaks the endurance
            keep.append(rt)
        dropped = len(routes) - len(keep)
        routes = keep
        if dropped == 0 or time.perf_counter() > deadline:
            break
    return routes, oth


# Route enumeration stops past this many routes (memory, and the pruning's time): the model is then a restriction.
# 30 000 cut short the tables of generated scenarios (targets in one area: 33 000-52 000 routes under the heuristic's
# value at 5 targets, 17 000-20 000 left by the pruning) and of 15 x 20, whose models are now whole (peak RSS of a
# 60 s 15 x 20 solve 1.07 GB, 513 MB before; enumerating and pruning 77 000 routes takes ~8 s there).
MAX_ROUTES = 300_000
# A restriction (enumeration stopped early) keeps at most this many routes, those of least bound, for the solver
# to search in the time left (CBC overruns its limit by far on 50 000 routes: its root alone takes minutes).
RESTRICTED_ROUTES = 3_000


def build(inst: Instance, settings: Settings, start: Start | None = None) -> Model:
    """Build the route formulation for `inst` (a planner.solve.Instance) from `start` (a planner.solve.Start:
    the heuristic's plan, whose value prunes the routes, and the deadline); returns a planner.solve.Model,
    `complete=False` when the deadline or MAX_ROUTES stopped the enumeration."""
    started = time.perf_counter()
    p = inst.problem
    n, w, sep, c = p.n_targets, p.n_vehicles, p.separation, p.task_weight
    H = inst.horizon
    flight_mode = settings.objective == Objective.FLIGHT_TIME
    tm = Timing(inst, flight_time=flight_mode)
    bounds = TaskBounds(tm)
    hi, mean = tm.hi, tm.mean
    R = inst.n_tracks

    found = None if start is None else start.found
    deadline = math.inf if start is None or start.deadline is None else start.deadline
    ub = math.inf
    flight_ub = None
    if found is not None:
        if flight_mode:
            flight_ub = sum(tm.flight(v, r) for v, r in enumerate(found[0]))
        else:
            ub = found[1].makespan_objective

    es = bounds.relaxed_earliest()  # (w, n, 3, R)
    es_all = es.min(axis=0)
    min_in = min_arcs_in(inst)
    routes, complete = _enumerate(tm, bounds, ub, flight_ub, es_all, min_in, deadline, MAX_ROUTES)
    n_enum = len(routes)
    if not complete and found is not None:
        # A restriction: make sure it holds the heuristic's plan (its routes may be longer than those found).
        have = {(rt.v, rt.visits) for rt in routes}
        for v, visits in enumerate(found[0]):
            if (v, tuple(visits)) not in have:
                off = tm.offsets(v, tuple(visits))
                routes.append(_Route(v, tuple(visits), np.zeros((0, R)) if off is None or not len(off) else off))
    routes, oth = _prune(bounds, routes, ub if not flight_mode else math.inf, deadline=deadline)
    if not complete and len(routes) > RESTRICTED_ROUTES:
        mine = {(v, tuple(r)) for v, r in enumerate(found[0])} if found is not None else set()
        ranked = sorted(routes, key=lambda rt: ((rt.v, rt.visits) not in mine, len(rt.visits) > 0, rt.lb))
        routes = ranked[:RESTRICTED_ROUTES]
    if flight_mode and flight_ub is not None:
        min_oth = _min_arcs_in_others(inst, min_in)
        keep = []
        for rt in routes:
            rest = sum(min_oth[rt.v][j, k] for j in range(n) for k in range(3)
                       if inst.planned[j, k] and (j, k) not in rt.visits)
            f = float(rt.off[-1, mean]) if rt.visits else 0.0
            if f + rest <= flight_ub + 1e-9 * (1.0 + abs(flight_ub)) + 1e-9:
                keep.append(rt)
        routes = keep

    uncovered = [v for v in range(w) if not any(rt.v == v for rt in routes)]
    tasks = {jk for rt in routes for jk in rt.visits}
    missing = [(j, k) for j in range(n) for k in (C, A, V) if inst.planned[j, k] and (j, k) not in tasks]
    if uncovered or missing:
        # Every route of some vehicle, or every route doing some task, needs a task nobody else can do.
        what = (f"vehicle {uncovered[0] + 1} has no route the others can complete" if uncovered else
                f"no route can {Task(missing[0][1]).label} target {missing[0][0] + 1} alongside routes that "
                f"do the rest")
        log.info("fast: no plan exists%s: %s; handing the solver a model that says so",
                 "" if complete else " among the routes enumerated in time", what)
        return _infeasible_model(Model, n, w, complete)

    # Delay windows.
    tol = 1e-9 * (1.0 + abs(ub)) if math.isfinite(ub) else 0.0
    for rt in routes:
        if not rt.visits:
            rt.dmin = rt.dmax = 0.0
            continue
        dmax = H - float(rt.off.max())
        T = p.endurance[rt.v]
        if math.isfinite(T):
            dmax = min(dmax, T - float(rt.off[:, hi].max()))
        if math.isfinite(ub) and not flight_mode:
            if c > 0:
                dmax = min(dmax, rt.dmin + (ub - rt.lb + tol) / (c * len(rt.visits)))
            vmeans = [rt.off[q, mean] for q, (_, k) in enumerate(rt.visits) if k == V]
            if vmeans:
                rest = rt.lb - rt.tf - c * sum(float(rt.off[q, mean]) + rt.dmin for q in range(len(rt.visits)))
                own = c * float(rt.off[:, mean].sum())
                dmax = min(dmax, (ub + tol - rest - own - max(vmeans)) / (1.0 + c * len(rt.visits)))
        rt.dmax = max(rt.dmin, dmax)

    # Make sure the incumbent's routes are there (they are, up to rounding) and know their delays.
    index = {(rt.v, rt.visits): q for q, rt in enumerate(routes)}
    start_routes = None
    if found is not None:
        sel = [index.get((v, tuple(r))) for v, r in enumerate(found[0])]
        if all(q is not None for q in sel):
            start_routes = sel
            for v, q in enumerate(sel):
                routes[q].dmax = max(routes[q].dmax, found[1].delays[v])
                routes[q].dmin = min(routes[q].dmin, found[1].delays[v])
        else:
            log.warning("fast: the heuristic plan's routes were pruned (rounding); solving without a start")

    milp, iy, iz, itf, pairs, dmax_at, groups = _assemble(inst, routes, flight_mode, c, sep)
    chains: list[list[int]] = []
    for u, v in pairs:
        if chains and chains[-1][-1] == u:
            chains[-1].append(v)
        else:
            chains.append([u, v])
    nr = len(routes)
    makespan = np.array(milp.cost, dtype=float)
    flight = np.zeros(milp.n_vars)
    for q, rt in enumerate(routes):
        flight[iy[q]] = float(rt.off[-1, mean]) if rt.visits else 0.0
    primary = flight if flight_mode else makespan
    on_of = [[q for q in range(nr) if routes[q].v == v] for v in range(w)]

    def point(sel: list[int], delays) -> np.ndarray:
        """The solution vector of routes `sel` (one index per vehicle) flown with `delays`; interchangeable
        vehicles swap routes into the order the symmetry rows ask for."""
        sel, delays = list(sel), list(delays)
        for chain in chains:
            items = sorted(((routes[sel[v]].visits, delays[v]) for v in chain), key=lambda t: t[0])
            for v, (visits, d) in zip(chain, items):
                sel[v] = index[(v, visits)]
                delays[v] = d
        x = np.zeros(milp.n_vars)
        tf = 0.0
        for v, q in enumerate(sel):
            rt = routes[q]
            x[iy[q]] = 1.0
            if rt.visits:
                x[iz[q]] = min(max(float(delays[v]), rt.dmin), rt.dmax)
            for pos, (_, k) in enumerate(rt.visits):
                if k == V:
                    tf = max(tf, float(rt.off[pos, mean]) + x[iz[q]])
        x[itf] = tf
        return x

    own_start = point(start_routes, found[1].delays) if start_routes is not None else None

    def encode(plan_routes, sched) -> np.ndarray | None:
        """A start for the solver: the given routes (with their earliest delays) or the heuristic's plan,
        whichever is better on the primary objective; None when neither is in the model."""
        best = own_start
        sel = [index.get((v, tuple((int(j), int(k)) for j, k in r))) for v, r in enumerate(plan_routes)]
        if sched is not None and all(q is not None for q in sel):
            x = point(sel, sched.delays)
            if best is None or float(primary @ x) < float(primary @ best):
                best = x
        return best

    # A lower bound on t_f from each route's own visits at delay 0 (crisp: a classify's verification comes 2 sep
    # and an attack's sep later at least, as in the enumeration's prefix bound): with t_f <= b its delay is at most
    # b minus that, and a route whose window is empty, or whose bound tf_q exceeds b, is not flown.
    tails = {V: 0.0, A: sep, C: 2 * sep} if bounds.crisp else {V: 0.0, A: -math.inf, C: -math.inf}
    own_tf = np.array([max([0.0] + [float(rt.off[q, mean]) + tails[k] for q, (_, k) in enumerate(rt.visits)])
                       for rt in routes])
    route_tf = np.array([rt.tf for rt in routes])
    route_dmin = np.array([rt.dmin if rt.visits else 0.0 for rt in routes])
    route_rest = np.array([rt.lb - rt.tf for rt in routes])  # the c Σ T part of each route's objective bound
    n_visits = np.array([len(rt.visits) for rt in routes])

    cover_mean: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for q, rt in enumerate(routes):
        for pos, jk in enumerate(rt.visits):
            cover_mean.setdefault(jk, ([], []))
            cover_mean[jk][0].append(q)
            cover_mean[jk][1].append(float(rt.off[pos, mean]))
    cover_mean = {jk: (np.array(qs, dtype=int), np.array(os_)) for jk, (qs, os_) in cover_mean.items()}

    visited = np.flatnonzero(n_visits > 0)  # the routes with a delay
    box_rows = milp.n_rows + np.arange(visited.size)
    group_rows_tf = milp.n_rows + visited.size + np.arange(len(groups))
    group_q = np.array([q for g in groups for q in g], dtype=int)
    group_y = iy[group_q]
    group_rows_y = np.repeat(group_rows_tf, [len(g) for g in groups])
    tf_rows = milp.n_rows + visited.size + len(groups) + np.arange(visited.size)

    def window(tf_lo: float, tf_hi: float, ub: float = math.inf, boxes: tuple = ()) -> Milp:
        """The MILP restricted to plans whose makespan t_f lies in [tf_lo, tf_hi], whose objective is at most
        `ub` and whose task (j, k) is done (MEAN) within [lo, hi] for each ((j, k), lo, hi) of `boxes` (the same
        columns; routes that cannot be flown there get upper bound 0, the others' delays shrink: with t_f >=
        tf_lo a route's objective bound is max(tf_q, tf_lo) + its c Σ T part, more for a delay a box forces)."""
        var_lb, var_ub = milp.var_lb.copy(), milp.var_ub.copy()
        var_lb[itf], var_ub[itf] = tf_lo, tf_hi
        slack = 1e-9 * (1.0 + abs(tf_hi))
        zmin = route_dmin.copy()
        zmax = np.minimum(var_ub[iz], tf_hi - own_tf + slack)
        for jk, b_lo, b_hi in boxes:
            qs, os_ = cover_mean.get(jk, (np.zeros(0, dtype=int), np.zeros(0)))
            zmin[qs] = np.maximum(zmin[qs], b_lo - os_)
            zmax[qs] = np.minimum(zmax[qs], b_hi - os_ + slack)
        lb = np.maximum(route_tf, tf_lo) + route_rest + c * n_visits * (zmin - route_dmin)
        if math.isfinite(ub) and not flight_mode and c > 0:
            room = (ub - lb + 1e-9 * (1.0 + abs(ub))) / np.maximum(c * n_visits, 1e-300)
            zmax = np.where(n_visits > 0, np.minimum(zmax, zmin + room), zmax)
        out = (route_tf > tf_hi + slack) | (zmax < zmin - slack) | (lb > ub + 1e-9 * (1.0 + abs(ub)))
        var_ub[iy[out]] = 0.0
        var_ub[iz] = np.where(out, 0.0, np.maximum(zmax, 0.0))
        a_row, a_col, a_val = milp.a_row, milp.a_col, milp.a_val
        row_lb, row_ub = milp.row_lb, milp.row_ub
        # z_q <= zmax_q y_q, not only z_q <= zmax_q: a route flown in part carries its delay in part (the convex
        # hull of "z_q in [zmin_q, zmax_q] if flown, 0 otherwise"); and z_q >= zmin_q y_q where a box raised zmin_q.
        a_val = a_val.copy()
        has = dmax_at >= 0
        a_val[dmax_at[has]] = -np.minimum(-a_val[dmax_at[has]], np.maximum(zmax[has], zmin[has]))
        # Every window's rows are the same ones, only their coefficients and bounds move (so that a child window's
        # LP starts from its parent's basis, planner.milp.solve_lp): z_q >= zmin_q y_q per route;
        extra_r = [box_rows, box_rows]
        extra_c = [iz[visited], iy[visited]]
        extra_v = [np.ones(visited.size), -zmin[visited]]
        # exactly one route of each group is flown and t_f >= max(tf_q, tf_lo) when it is;
        extra_r += [group_rows_tf, group_rows_y]
        extra_c += [np.full(len(groups), itf), group_y]
        extra_v += [np.ones(len(groups)), -np.maximum(route_tf[group_q], tf_lo)]
        # t_f >= z_q + own_tf_q when q is flown, t_f >= tf_lo always: t_f - z_q - (own_tf_q - tf_lo) y_q >= tf_lo
        # (one route's makespan, not the average over the routes of a task that the rows of the whole model see).
        extra_r += [tf_rows, tf_rows, tf_rows]
        extra_c += [np.full(visited.size, itf), iz[visited], iy[visited]]
        extra_v += [np.ones(visited.size), -np.ones(visited.size), -(own_tf[visited] - tf_lo)]
        a_row = np.concatenate([a_row] + extra_r)
        a_col = np.concatenate([a_col] + extra_c)
        a_val = np.concatenate([a_val] + extra_v)
        row_lb = np.concatenate([row_lb, np.zeros(visited.size + len(groups)), np.full(visited.size, tf_lo)])
        row_ub = np.concatenate([row_ub, np.full(2 * visited.size + len(groups), math.inf)])
        return replace(milp, var_lb=var_lb, var_ub=var_ub, a_row=a_row, a_col=a_col, a_val=a_val, row_lb=row_lb,
                       row_ub=row_ub)

    def split(xv: np.ndarray):
        """From a window's LP solution: the task whose time the LP averages most over routes far apart (the
        y-weighted mean absolute deviation of its routes' times) and that mean, or None when no task is split."""
        best, at = 1e-6 * (1.0 + abs(float(xv[itf]))), None
        for jk, (qs, os_) in cover_mean.items():
            yq = xv[iy[qs]]
            on = yq > 1e-6
            if np.count_nonzero(on) < 2:
                continue
            yq = yq[on]
            tq = xv[iz[qs[on]]] / yq + os_[on]
            m = float(yq @ tq / yq.sum())
            spread = float(yq @ np.abs(tq - m))
            if spread > best:
                best, at = spread, (jk, m)
        return at

    y_of = [iy[np.array(qs, dtype=int)] for qs in on_of]

    def decode(xv: np.ndarray):
        out = []
        for v in range(w):
            q = on_of[v][int(np.argmax(xv[y_of[v]]))]  # the first of the heaviest, as max() would pick
            out.append(tuple((j, Task(k)) for j, k in routes[q].visits))
        return tuple(out)

    log.info("fast: U=%s, %d routes enumerated%s, %d kept, built in %.3f s",
             f"{ub:.6g}" if math.isfinite(ub) else flight_ub, n_enum, "" if complete else " (stopped early)", nr,
             time.perf_counter() - started)
    return Model(name=NAME, milp=milp, costs={"makespan": (makespan, 0.0), "flight-time": (flight, 0.0)},
                 decode=decode, encode=encode, complete=complete, window=None if flight_mode else window,
                 split=None if flight_mode else split)


def _min_arcs_in_others(inst, min_in: np.ndarray) -> list[np.ndarray]:
    mean = inst.tracks[inst.mean]
    per_v = np.where(np.isnan(mean), np.inf, mean).min(axis=2)  # (w, 3, n)
    w = per_v.shape[0]
    out = []
    for v in range(w):
        rest = np.delete(per_v, v, axis=0)
        out.append(rest.min(axis=0).T.copy() if len(rest) else np.full_like(min_in, np.inf))
    return out


def _assemble(inst, routes: list[_Route], flight_mode: bool, c: float, sep: float):
    """The MILP over the kept routes: columns y (nr), z (nr), t_f; rows as in the module docstring."""
    p = inst.problem
    n, w = p.n_targets, p.n_vehicles
    lo, hi, mean = inst.low, inst.high, inst.mean
    planned = inst.planned
    nr = len(routes)
    iy = np.arange(nr)
    iz = nr + np.arange(nr)
    itf = 2 * nr
    n_vars = itf + 1
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    rlb: list[float] = []
    rub: list[float] = []

    seen: dict[tuple, int] = {}

    def add(cs, vs, lb, ub):
        # An identical row (same terms) only tightens the existing one: duplicates make the equality Jacobian
        # rank-deficient, which Ipopt (inside Bonmin) does not survive.
        key = tuple(sorted(zip(cs, vs)))
        if key in seen:
            r = seen[key]
            rlb[r] = max(rlb[r], lb)
            rub[r] = min(rub[r], ub)
            return starts[r]
        seen[key] = len(rlb)
        r = len(rlb)
        starts.append(len(vals))
        rows.extend([r] * len(cs))
        cols.extend(cs)
        vals.extend(vs)
        rlb.append(lb)
        rub.append(ub)
        return starts[r]

    starts: list[int] = []
    by_v: list[list[int]] = [[] for _ in range(w)]
    cover: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for q, rt in enumerate(routes):
        by_v[rt.v].append(q)
        for pos, jk in enumerate(rt.visits):
            cover.setdefault(jk, []).append((q, pos))
    for v in range(w):
        add([int(iy[q]) for q in by_v[v]], [1.0] * len(by_v[v]), 1.0, 1.0)
    for j in range(n):
        for k in (C, A, V):
            if planned[j, k]:
                lst = cover.get((j, k), [])
                add([int(iy[q]) for q, _ in lst], [1.0] * len(lst), 1.0, 1.0)
    # Precedence between planned consecutive tasks (a done predecessor is in each route's dmin).
    for j in range(n):
        for k in (A, V):
            if not (planned[j, k] and planned[j, k - 1]):
                continue
            later = {q: pos for q, pos in cover.get((j, k), [])}
            earlier = {q: pos for q, pos in cover.get((j, k - 1), [])}
            cs: list[int] = []
            vs: list[float] = []
            for q, pos in later.items():
                if q in earlier:  # the vehicle's own turnaround: in order by construction
                    cs.append(int(iy[q]))
                    vs.append(sep)
                    continue
                cs += [int(iz[q]), int(iy[q])]
                vs += [1.0, float(routes[q].off[pos, lo])]
            for q, pos in earlier.items():
                if q in later:
                    continue
                cs += [int(iz[q]), int(iy[q])]
                vs += [-1.0, -float(routes[q].off[pos, hi])]
            add(cs, vs, sep, math.inf)
    # t_f >= MEAN of each planned verify.
    for j in range(n):
        if planned[j, V]:
            cs, vs = [itf], [1.0]
            for q, pos in cover.get((j, V), []):
                cs += [int(iz[q]), int(iy[q])]
                vs += [-1.0, -float(routes[q].off[pos, mean])]
            add(cs, vs, 0.0, math.inf)
    # Delay windows (the position of each -dmax coefficient, which a makespan window tightens).
    dmax_at = np.full(nr, -1)
    for q, rt in enumerate(routes):
        if not rt.visits:
            continue
        dmax_at[q] = add([int(iz[q]), int(iy[q])], [1.0, -rt.dmax], -math.inf, 0.0) + 1
        if rt.dmin > 0:
            add([int(iz[q]), int(iy[q])], [1.0, -rt.dmin], 0.0, math.inf)
    # Identical vehicles (same arcs from their sources and between targets, same endurance and restrictions)
    # with identical route sets: any plan stays a plan when they swap routes, so order their choices by a
    # common route rank (u before v: rank(u) <= rank(v)); two of them never fly the same non-empty route.
    pairs = _identical_pairs(inst, routes, by_v)
    for u, v in pairs:
        rank = {key: r for r, key in enumerate(sorted(routes[q].visits for q in by_v[u]))}
        cs = [int(iy[q]) for q in by_v[u]] + [int(iy[q]) for q in by_v[v]]
        vs = [float(rank[routes[q].visits]) for q in by_v[u]] + [-float(rank[routes[q].visits]) for q in by_v[v]]
        add(cs, vs, -math.inf, 0.0)
    # Cuts: t_f >= Σ_{q in g} tf_q y_q for each vehicle and each planned task (exactly one route of g is flown;
    # tf_q bounds the makespan of every plan no worse than the incumbent on the objective asked for). In
    # flight-time mode they only bound t_f from below, and give the makespan tie-break a far better LP.
    groups = [by_v[v] for v in range(w)] + [[q for q, _ in cover.get((j, k), [])]
                                            for j in range(n) for k in (C, A, V) if planned[j, k]]
    for g in groups:
        cs, vs = [itf], [1.0]
        for q in g:
            if routes[q].tf > 0:
                cs.append(int(iy[q]))
                vs.append(-routes[q].tf)
        if len(cs) > 1:
            add(cs, vs, 0.0, math.inf)
    cost = np.zeros(n_vars)
    cost[itf] = 1.0
    for q, rt in enumerate(routes):
        if rt.visits:
            cost[iy[q]] = c * float(rt.off[:, mean].sum())
            cost[iz[q]] = c * len(rt.visits)
    var_lb = np.zeros(n_vars)
    var_ub = np.full(n_vars, math.inf)
    var_ub[iy] = 1.0
    for q, rt in enumerate(routes):
        var_ub[iz[q]] = rt.dmax if rt.visits else 0.0
    integer = np.zeros(n_vars, dtype=bool)
    integer[iy] = True
    names = tuple([f"y[{rt.v + 1}:{_label(rt.visits)}]" for rt in routes] +
                  [f"z[{rt.v + 1}:{_label(rt.visits)}]" for rt in routes] + ["t_f"])
    milp = Milp(cost=cost, a_row=np.array(rows, dtype=int), a_col=np.array(cols, dtype=int),
                a_val=np.array(vals, dtype=float), row_lb=np.array(rlb, dtype=float),
                row_ub=np.array(rub, dtype=float), var_lb=var_lb, var_ub=var_ub, integer=integer, names=names,
                options=SOLVER_OPTIONS)
    return milp, iy, iz, itf, pairs, dmax_at, groups


def _identical_pairs(inst, routes: list[_Route], by_v: list[list[int]]) -> list[tuple[int, int]]:
    """Consecutive pairs (u, v) of interchangeable vehicles whose kept routes have the same visits."""
    p = inst.problem
    n, w = p.n_targets, p.n_vehicles
    tr, allowed = inst.tracks, inst.allowed
    groups: dict[bytes, list[int]] = {}
    for v in range(w):
        sig = (np.nan_to_num(tr[:, v, :, :n, :], nan=-1.0).tobytes() +
               np.nan_to_num(tr[:, v, :, n + v, :], nan=-1.0).tobytes() + allowed[v, :, :n, :].tobytes() +
               allowed[v, :, n + v, :].tobytes() + repr(p.endurance[v]).encode())
        groups.setdefault(sig, []).append(v)
    pairs = []
    for members in groups.values():
        for u, v in zip(members, members[1:]):
            ku = sorted(routes[q].visits for q in by_v[u])
            if ku == sorted(routes[q].visits for q in by_v[v]):
                pairs.append((u, v))
    return pairs


def _label(visits) -> str:
    return ",".join(f"{'cav'[k]}{j + 1}" for j, k in visits) or "sink"


def _infeasible_model(model_cls, n: int, w: int, complete: bool = True):
    """A well-posed model with no solution (one binary that must reach 2), for the solver to report infeasible:
    the route enumeration already proved that no plan exists."""
    milp = Milp(cost=np.zeros(1), a_row=np.array([0]), a_col=np.array([0]), a_val=np.array([1.0]),
                row_lb=np.array([2.0]), row_ub=np.array([math.inf]), var_lb=np.zeros(1), var_ub=np.ones(1),
                integer=np.ones(1, dtype=bool), names=("infeasible",), options=SOLVER_OPTIONS)

    def decode(_x):
        return tuple(() for _ in range(w))

    return model_cls(name=NAME, milp=milp, costs={"makespan": (np.zeros(1), 0.0), "flight-time": (np.zeros(1), 0.0)},
                     decode=decode, encode=None, complete=complete)
