"""A fast incumbent for the route formulation: greedy insertion then iterated local search over routes, each
candidate plan timed by its earliest schedule (the least departure delays of the difference constraints).

Works on a planner.solve.Instance (tracks, allowed arcs, planned tasks, earliest times) and knows nothing of
the MILP. Every plan it returns obeys FORMULATION.md's rules, so its objective is an upper bound on the optimum
that the route formulation uses to drop routes and to start the solver.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from planner.vocabulary import Task

log = logging.getLogger(__name__)

C, A, V = int(Task.CLASSIFY), int(Task.ATTACK), int(Task.VERIFY)
# Cost added per task a partial plan leaves uncovered, so that greedy insertion prefers covering plans.
_UNCOVERED = 1e6

Visits = tuple[tuple[int, int], ...]


class _Deadline:
    """The search's budget counts this process's CPU seconds, not wall seconds: its plan (and so the routes it
    prunes and the solver's work) must not depend on how loaded the machine is; `wall` (a perf_counter value)
    still stops it for a wall-clock time limit."""

    def __init__(self, cpu_s: float = math.inf, wall: float = math.inf) -> None:
        self.cpu = time.process_time() + cpu_s
        self.wall = wall

    def over(self) -> bool:
        return time.process_time() > self.cpu or time.perf_counter() > self.wall


_NEVER = _Deadline()


@dataclass(frozen=True)
class Evaluation:
    """A plan's value: `cost` (the objective asked for), the makespan objective, the least delays (w,)."""

    cost: float
    makespan_objective: float
    delays: tuple[float, ...]


class Timing:
    """Offsets of visit sequences and earliest schedules of plans, on an Instance's tracks (crisp: one track)."""

    def __init__(self, inst, flight_time: bool = False) -> None:
        p = inst.problem
        self.inst = inst
        self.n, self.w = p.n_targets, p.n_vehicles
        self.sep, self.c = p.separation, p.task_weight
        self.endurance = p.endurance
        self.lo, self.hi, self.mean = inst.low, inst.high, inst.mean
        self.tracks = inst.tracks  # (R, w, 3, n + w, n)
        self.allowed = inst.allowed
        self.planned = inst.planned
        self.earliest = inst.earliest
        self.flight_time = flight_time
        self.n_planned = int(inst.planned.sum())
        self._cache: dict[tuple[int, Visits], np.ndarray | None] = {}
        self._summaries: dict[tuple[int, Visits], tuple | None] = {}
        # evaluate() by plan: a search revisits plans (~30 % of its calls at 10 x 5: a perturbation's local search
        # comes back by the plans around the optimum it left)
        self._evaluations: dict[tuple[Visits, ...], Evaluation | None] = {}
        self._earliest = inst.earliest.tolist()

    # ---- one vehicle ---------------------------------------------------------------------------

    def valid(self, v: int, visits: Visits) -> bool:
        """FORMULATION.md's route rules: attack last; a target entered from outside at most once, except the
        turnaround attack right after classifying it; only allowed arcs of planned tasks."""
        return self.offsets(v, visits) is not None

    def offsets(self, v: int, visits: Visits) -> np.ndarray | None:
        """(len(visits), R) cumulative arc values per track from the source at delay 0; None if not a route."""
        key = (v, visits)
        if key in self._cache:
            return self._cache[key]
        out = self._offsets(v, visits)
        if len(self._cache) > 200_000:
            self._cache.clear()
        self._cache[key] = out
        return out

    def _offsets(self, v: int, visits: Visits) -> np.ndarray | None:
        n = self.n
        node = n + v
        seen: set[int] = set()
        acc = np.zeros(self.tracks.shape[0])
        rows = []
        last = len(visits) - 1
        for q, (j, k) in enumerate(visits):
            if not self.planned[j, k]:
                return None
            if k == A:
                if q != last:
                    return None
                if j in seen and not (node == j and visits[q - 1] == (j, C)):
                    return None
            else:
                if j in seen:
                    return None
            if node == j and k != A:
                return None
            if not self.allowed[v, k, node, j]:
                return None
            seen.add(j)
            acc = acc + self.tracks[:, v, k, node, j]
            rows.append(acc)
            node = j
        if not rows:
            return np.zeros((0, self.tracks.shape[0]))
        out = np.array(rows)
        if out[:, self.hi].max() > self.endurance[v] + 1e-9 * (1.0 + abs(self.endurance[v])):
            return None  # even leaving at once, a task would fall after the endurance
        return out

    def flight(self, v: int, visits: Visits) -> float:
        """Sum of the arcs' MEAN values (sink arcs cost nothing): the flight-time objective of one route."""
        off = self.offsets(v, visits)
        return 0.0 if off is None or len(off) == 0 else float(off[-1, self.mean])

    # ---- a plan --------------------------------------------------------------------------------

    def _summary(self, v: int, visits: Visits) -> tuple | None:
        """What evaluate() reads of a route, as Python floats (numpy scalars are slow one by one): per visit the
        LOW, HIGH and MEAN offsets, their MEAN sum, and the last visit's HIGH and MEAN; None if not a route."""
        key = (v, visits)
        if key in self._summaries:
            return self._summaries[key]
        off = self.offsets(v, visits)
        out = None
        if off is not None:
            lo, hi, mean = (off[:, r].tolist() for r in (self.lo, self.hi, self.mean))
            # (the latest verification's MEAN offset: max(m + d) over them is max(m) + d, rounding being monotone)
            last_verify = max((m for m, (_, k) in zip(mean, visits) if k == V), default=None)
            out = (lo, hi, mean, float(off[:, self.mean].sum()) if len(off) else 0.0,
                   hi[-1] if len(off) else 0.0, mean[-1] if len(off) else 0.0, last_verify)
        if len(self._summaries) > 200_000:
            self._summaries.clear()
        self._summaries[key] = out
        return out

    def floor(self, routes: tuple[Visits, ...]) -> float:
        """A lower bound on evaluate(routes).cost, in floating point too (inf if some route is not one): the cost
        with every delay at 0 and the same sums in the same order (evaluate's delays are >= 0 and IEEE addition and
        max are monotone). A search skips a neighbour whose floor cannot beat its incumbent: the same plans, a third
        of the schedules (the 10 x 5 of benchmarks/run.py: 15 193 -> 4 987)."""
        tf = total = flight = 0.0
        count = 0
        for v, visits in enumerate(routes):
            sm = self._summary(v, visits)
            if sm is None:
                return math.inf
            if not visits:
                continue
            total += sm[3]
            flight += sm[5]
            count += len(visits)
            if sm[6] is not None:
                tf = max(tf, sm[6])
        makespan_obj = tf + self.c * total
        cost = (flight + 1e-6 * makespan_obj) if self.flight_time else makespan_obj
        return cost + _UNCOVERED * max(0, self.n_planned - count)

    def evaluate(self, routes: tuple[Visits, ...]) -> Evaluation | None:
        """Earliest schedule of `routes` (one per vehicle) and its objective; None if no delays work (cyclic
        precedence, endurance). Plans that leave tasks uncovered are charged _UNCOVERED per task."""
        if routes in self._evaluations:
            return self._evaluations[routes]
        out = self._evaluate(routes)
        if len(self._evaluations) > 30_000:  # ~1.3 kB each at 10 x 5
            self._evaluations.clear()
        self._evaluations[routes] = out
        return out

    def _evaluate(self, routes: tuple[Visits, ...]) -> Evaluation | None:
        sums = []
        where: dict[tuple[int, int], tuple[int, int]] = {}
        for v, visits in enumerate(routes):
            sm = self._summary(v, visits)
            if sm is None:
                return None
            sums.append(sm)
            for q, jk in enumerate(visits):
                if jk in where:
                    return None
                where[jk] = (v, q)
        sep = self.sep
        earliest = self._earliest
        cons: list[tuple[int, int, float]] = []  # d[b] >= d[a] + delta  (a = -1: the constant 0)
        for (j, k), (v, q) in where.items():
            low = sums[v][0][q]
            need = earliest[j][k]
            if need > low:
                cons.append((-1, v, need - low))
            if k > 0 and (j, k - 1) in where:
                u, pq = where[(j, k - 1)]
                if not (u == v and k == A):  # a vehicle's own turnaround keeps its order by construction
                    cons.append((u, v, sums[u][1][pq] + sep - low))
        d = [0.0] * self.w
        for _ in range(self.w + 2):
            changed = False
            for a, b, delta in cons:
                base = 0.0 if a < 0 else d[a]
                if base + delta > d[b] + 1e-12:
                    d[b] = base + delta
                    changed = True
            if not changed:
                break
        else:
            return None
        tf = 0.0
        total = 0.0
        flight = 0.0
        for v, (_, _, mean, sum_mean, last_hi, last_mean, last_verify) in enumerate(sums):
            if not mean:
                continue
            if last_hi + d[v] > self.endurance[v] + 1e-9 * (1.0 + abs(self.endurance[v])):
                return None
            total += sum_mean + len(mean) * d[v]
            flight += last_mean
            if last_verify is not None:
                tf = max(tf, last_verify + d[v])
        makespan_obj = tf + self.c * total
        missing = self.n_planned - len(where)
        cost = (flight + 1e-6 * makespan_obj) if self.flight_time else makespan_obj
        return Evaluation(cost + _UNCOVERED * missing, makespan_obj + _UNCOVERED * missing, tuple(d))


# ---- search ------------------------------------------------------------------------------------


def _neighbours(routes: list[list[tuple[int, int]]]):
    """Candidate changes (a, new route of a, b, new route of b or None): move a segment of one or two visits,
    swap two visits, exchange route tails."""
    w = len(routes)
    for a in range(w):
        ra0 = routes[a]
        for p in range(len(ra0)):
            for s in (1, 2):
                if p + s > len(ra0):
                    continue
                seg = ra0[p:p + s]
                ra = ra0[:p] + ra0[p + s:]
                for b in range(w):
                    base = ra if b == a else routes[b]
                    for q in range(len(base) + 1):
                        if b == a and q == p:
                            continue
                        rb = base[:q] + seg + base[q:]
                        if b == a:
                            yield a, rb, None, None
                        else:
                            yield a, ra, b, rb
    for a in range(w):
        for b in range(a + 1, w):
            ra0, rb0 = routes[a], routes[b]
            for p in range(len(ra0)):
                for q in range(len(rb0)):
                    ra, rb = list(ra0), list(rb0)
                    ra[p], rb[q] = rb0[q], ra0[p]
                    yield a, ra, b, rb
            for p in range(len(ra0) + 1):
                for q in range(len(rb0) + 1):
                    if (p, q) != (len(ra0), len(rb0)):
                        yield a, ra0[:p] + rb0[q:], b, rb0[:q] + ra0[p:]


def _scan(routes: list[list[tuple[int, int]]], offset: int):
    """_neighbours with their indices, from the offset-th on and then those before it."""
    for i, change in enumerate(_neighbours(routes)):
        if i >= offset:
            yield i, change
    for i, change in enumerate(_neighbours(routes)):
        if i >= offset:
            return
        yield i, change


def _key(routes: list[list[tuple[int, int]]]) -> tuple[Visits, ...]:
    return tuple(tuple(r) for r in routes)


class _Floor:
    """Timing.floor of a plan's neighbours from the plan's own per-vehicle parts: O(1) per neighbour, before any tuple
    of the neighbour is built. The sums come in another order than evaluate's, so a neighbour is skipped only when
    its floor exceeds the cost to beat by FLOOR_SLACK relative, far above their rounding (n_tasks * 1e-16)."""

    def __init__(self, tm: Timing, routes: list[list[tuple[int, int]]]) -> None:
        self.tm = tm
        sums = [tm._summary(v, tuple(r)) for v, r in enumerate(routes)]
        self.total = sum(sm[3] for sm in sums)
        self.flight = sum(sm[5] for sm in sums)
        self.count = sum(len(r) for r in routes)
        self.parts = [(sm[3], sm[5], len(sm[2]), -math.inf if sm[6] is None else sm[6]) for sm in sums]
        # the three latest verifications (a neighbour changes two vehicles at most)
        self.top = sorted(((part[3], v) for v, part in enumerate(self.parts)), reverse=True)[:3]

    def __call__(self, a: int, sa: tuple, b: int | None, sb: tuple | None) -> float:
        tm = self.tm
        pa = self.parts[a]
        total, flight, count = self.total - pa[0] + sa[3], self.flight - pa[1] + sa[5], self.count - pa[2] + len(sa[2])
        tf = max(0.0, -math.inf if sa[6] is None else sa[6])
        if sb is not None:
            pb = self.parts[b]
            total, flight, count = total - pb[0] + sb[3], flight - pb[1] + sb[5], count - pb[2] + len(sb[2])
            if sb[6] is not None:
                tf = max(tf, sb[6])
        for value, v in self.top:
            if v != a and v != b:
                tf = max(tf, value)
                break
        makespan_obj = tf + tm.c * total
        cost = (flight + 1e-6 * makespan_obj) if tm.flight_time else makespan_obj
        return cost + _UNCOVERED * max(0, tm.n_planned - count)


# A neighbour whose floor (_Floor) exceeds the cost to beat by this relative share is not scheduled.
FLOOR_SLACK = 1e-11


def _local_search(tm: Timing, routes: list[list[tuple[int, int]]], deadline: _Deadline):
    """First improvement over _neighbours until none improves, each scan going on from the index of the last
    improving neighbour (and round to it) rather than from the first: the moves early in the order are no longer
    tried first after every gain, and the searches end on better plans in fewer evaluations (10 x 15, no clock:
    seeds 1-3 10.9489, 11.4433, 11.5656 against 11.5350, 12.2986, 12.2237; seeds 0 and 4 within 0.4 %). A
    neighbour is scheduled (evaluate) only when its floor (the cost with no delays, _Floor) could beat the plan:
    the same plans as scheduling every one."""
    best = tm.evaluate(_key(routes))
    if best is None:
        return routes, None
    offset = 0
    while not deadline.over():
        improved = False
        beat = best.cost - 1e-9 * (1.0 + abs(best.cost))  # what a neighbour's cost must be below
        skip_above = beat + FLOOR_SLACK * (1.0 + abs(beat))
        floor = _Floor(tm, routes)
        for count, (index, (a, ra, b, rb)) in enumerate(_scan(routes, offset)):
            if count % 256 == 255 and deadline.over():
                break
            sa = tm._summary(a, tuple(ra))  # None: not a route
            if sa is None:
                continue
            sb = None
            if b is not None:
                sb = tm._summary(b, tuple(rb))
                if sb is None:
                    continue
            if floor(a, sa, b, sb) > skip_above:
                continue  # cannot beat the plan: not scheduled
            trial = list(routes)
            trial[a] = ra
            if b is not None:
                trial[b] = rb
            ev = tm.evaluate(_key(trial))
            if ev is not None and ev.cost < beat:
                routes, best, improved, offset = trial, ev, True, index
                break
        if not improved:
            break
    return routes, best


def _greedy(tm: Timing, rng: np.random.Generator, deadline: _Deadline = _NEVER) -> list[list[tuple[int, int]]] | None:
    """Insert the planned tasks target by target (random order), each where it raises the cost least."""
    tasks = [(int(j), k) for j in rng.permutation(tm.n) for k in (C, A, V) if tm.planned[j, k]]
    return _insert(tm, [[] for _ in range(tm.w)], tasks, deadline)


def _insert(tm: Timing, routes: list[list[tuple[int, int]]], tasks, deadline: _Deadline = _NEVER):
    """Insert `tasks` one by one into `routes`, each where it raises the cost least; None if one fits nowhere or
    the deadline passes."""
    for j, k in tasks:
        best = None
        for b in range(tm.w):
            for q in range(len(routes[b]) + 1):
                rb = routes[b][:q] + [(j, k)] + routes[b][q:]
                if tm.offsets(b, tuple(rb)) is None:
                    continue
                trial = list(routes)
                trial[b] = rb
                key = _key(trial)
                if best is not None and tm.floor(key) >= best[0]:
                    continue  # cannot beat it (Timing.floor)
                ev = tm.evaluate(key)
                if ev is not None and (best is None or ev.cost < best[0]):
                    best = (ev.cost, trial)
        if best is None or deadline.over():
            return None
        routes = best[1]
    return routes


def _repair(tm: Timing, start) -> list[list[tuple[int, int]]] | None:
    """A plan from `start` (one visit sequence per vehicle, e.g. what survives of an earlier plan): visits of
    tasks no longer planned, or that break a route rule, are dropped; missing tasks are inserted greedily."""
    routes: list[list[tuple[int, int]]] = []
    seen: set[tuple[int, int]] = set()
    for v in range(tm.w):
        keep: list[tuple[int, int]] = []
        for j, k in (start[v] if v < len(start) else ()):
            jk = (int(j), int(k))
            if jk in seen or not tm.planned[jk] or tm.offsets(v, tuple(keep + [jk])) is None:
                continue
            keep.append(jk)
            seen.add(jk)
        routes.append(keep)
    missing = [(j, k) for j in range(tm.n) for k in (C, A, V) if tm.planned[j, k] and (j, k) not in seen]
    return _insert(tm, routes, missing)


def _perturb(tm: Timing, routes, rng: np.random.Generator, moves: int):
    routes = [list(r) for r in routes]
    for _ in range(10 * moves):
        if moves <= 0:
            break
        a = int(rng.integers(tm.w))
        if not routes[a]:
            continue
        p = int(rng.integers(len(routes[a])))
        ra = routes[a][:p] + routes[a][p + 1:]
        b = int(rng.integers(tm.w))
        base = ra if b == a else routes[b]
        q = int(rng.integers(len(base) + 1))
        rb = base[:q] + [routes[a][p]] + base[q:]
        if tm.offsets(a, tuple(ra)) is None or tm.offsets(b, tuple(rb)) is None:
            continue
        routes[a] = ra
        routes[b] = rb
        moves -= 1
    return routes


def incumbent(inst, flight_time: bool = False, budget_s: float = 1.0, seed: int = 0,
              patience: int = 30, start_routes=None,
              wall_deadline: float = math.inf, stall_s: float | None = None) -> tuple[tuple[Visits, ...], Evaluation] | None:
    """The best plan found in about `budget_s` CPU seconds (or after `patience` perturbations without a gain):
    routes as (target, task) visits per vehicle (0-based, tasks as ints) and their Evaluation; None if none
    was found. `start_routes` (one visit sequence per vehicle, e.g. the surviving part of an earlier plan) is
    repaired into the first plan searched from; `wall_deadline` (a perf_counter value) stops it too; with
    `stall_s`, so does a stall: more CPU seconds since the last gain than both `stall_s` and the seconds that
    gain took. Deterministic for a given seed and budget up to the clock."""
    tm = Timing(inst, flight_time)
    rng = np.random.default_rng(seed)
    start = time.process_time()
    deadline = _Deadline(budget_s, wall_deadline)
    current = None
    if start_routes is not None:
        init = _repair(tm, start_routes)
        if init is not None:
            current = _local_search(tm, init, deadline)
            if current[1] is None or current[1].cost >= _UNCOVERED:
                current = None
    for attempt in range(0 if current is not None else 5):
        init = _greedy(tm, rng, deadline if attempt else _NEVER)  # the first plan is built whatever the clock
        if init is not None:
            current = _local_search(tm, init, deadline)
            if current[1] is not None and current[1].cost < _UNCOVERED:
                break
            current = None
        if deadline.over():
            break
    if current is None:
        log.info("heuristic: no plan found")
        return None
    best = current
    idle = 0
    gained = time.process_time() - start  # CPU seconds to the best plan so far

    def stalled() -> bool:
        return stall_s is not None and time.process_time() - start - gained > max(stall_s, gained)

    while not deadline.over() and idle < patience and not stalled():
        cand = _local_search(tm, _perturb(tm, current[0], rng, int(rng.integers(1, 4))), deadline)
        idle += 1
        if cand[1] is None:
            continue
        if cand[1].cost < current[1].cost - 1e-9 or rng.random() < 0.1:
            current = cand
        if cand[1].cost < best[1].cost - 1e-9 * (1.0 + abs(best[1].cost)):
            best = cand
            idle = 0
            gained = time.process_time() - start
    routes, ev = best
    if ev.cost >= _UNCOVERED:
        return None
    log.info("heuristic: cost %.6g in %.3f s", ev.cost, time.process_time() - start)
    return _key(routes), ev
