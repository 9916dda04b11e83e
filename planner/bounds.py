"""Lower bounds that avops proves itself: each task's earliest time over every vehicle (shortest paths that may
revisit targets, precedence and separation propagated through each target), for route pruning and for the
`solver.bound` of every plan, whichever formulation and solver made it."""

from __future__ import annotations

import math

import numpy as np

from planner.heuristic import Timing
from planner.vocabulary import Task

C, A, V = int(Task.CLASSIFY), int(Task.ATTACK), int(Task.VERIFY)

class TaskBounds:
    """Lower bounds on task times, per track, used to prune routes and derive delay windows."""

    def __init__(self, tm: Timing) -> None:
        inst = tm.inst
        self.tm = tm
        self.n, self.w, self.sep, self.c = tm.n, tm.w, tm.sep, tm.c
        self.crisp = not inst.robust
        self.lo, self.hi, self.mean = tm.lo, tm.hi, tm.mean
        self.planned = inst.planned
        self.earliest = inst.earliest
        self.done_time = np.nan_to_num(inst.done_time, nan=-math.inf)
        self.planned_l = self.planned.tolist()
        self.done_l = self.done_time.tolist()
        self.earliest_l = np.asarray(self.earliest, dtype=float).tolist()

    def relaxed_earliest(self) -> np.ndarray:
        """(w, n, 3, R): per vehicle, a lower bound on each track of each task at delay 0 (shortest paths that
        may revisit targets: a relaxation of the routes)."""
        tr = self.tm.tracks
        n, w, R = self.n, self.w, tr.shape[0]
        out = np.full((w, n, 3, R), math.inf)
        off_diag = ~np.eye(n, dtype=bool)
        for v in range(w):
            nodes = list(range(n)) + [n + v]
            for r in range(R):
                arcs = np.where(np.isnan(tr[r, v][:, nodes, :]), math.inf, tr[r, v][:, nodes, :])  # (3, n+1, n)
                arcs[(C, V), :n, :] = np.where(off_diag, arcs[(C, V), :n, :], math.inf)  # no revisit in place
                cv = np.minimum(arcs[C], arcs[V])
                # at[i]: earliest track value on arrival at node i after a classify/verify visit (or the source)
                at = np.full(n + 1, math.inf)
                at[n] = 0.0
                for _ in range(n + 1):
                    new = np.minimum(at[:n], (at[:, None] + cv).min(axis=0))
                    if np.array_equal(new, at[:n]):
                        break
                    at[:n] = new
                ext = arcs.copy()
                ext[A, :n, :] = np.where(off_diag, ext[A, :n, :], math.inf)
                best = (at[None, :, None] + ext).min(axis=1)  # (3, n): from another node
                cj = (at[:, None] + arcs[C]).min(axis=0)  # earliest classify of j (from another node)
                turn = cj + np.diagonal(arcs[A, :n, :])  # the turnaround attack after classifying j
                best[A] = np.minimum(best[A], turn)
                out[v, :, :, r] = best.T
        return out

    def chain(self, oth: np.ndarray, own: dict[int, dict[int, np.ndarray]],
              targets=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lower bounds (n, 3) on LOW, HIGH and MEAN of every task, given `own` exact track vectors of some
        tasks ({target: {task: (R,)}}) and `oth` (n, 3, R) bounds for the tasks others do. Targets are
        independent: with `targets`, only their rows are computed (the others stay 0)."""
        n = self.n
        L = np.zeros((n, 3))
        H = np.zeros((n, 3))
        M = np.zeros((n, 3))
        oth_l = oth if isinstance(oth, list) else oth.tolist()
        for j, (lj, hj, mj) in self._chain_rows(oth_l, own, range(n) if targets is None else targets).items():
            L[j], H[j], M[j] = lj, hj, mj
        return L, H, M

    def _chain_rows(self, oth_l: list, own: dict, rows) -> dict[int, tuple[list, list, list]]:
        """chain's rows of `rows` as Python floats, {target: (LOW, HIGH, MEAN) per task} (this runs once per route
        and round of the pruning: numpy scalars one by one would cost twice the time)."""
        sep = self.sep
        lo, hi, mean = self.lo, self.hi, self.mean
        planned, done, earliest = self.planned_l, self.done_l, self.earliest_l
        out = {}
        for j in rows:
            mine = own.get(j, {})
            lj, hj, mj = [0.0] * 3, [0.0] * 3, [0.0] * 3
            pl, hl = -math.inf, -math.inf  # LOW and HIGH of the previous task of j
            for k in (C, A, V):
                if not planned[j][k]:
                    low = high = me = done[j][k]
                elif k in mine:
                    vec = mine[k]
                    low, high, me = float(vec[lo]), float(vec[hi]), float(vec[mean])
                else:
                    o = oth_l[j][k]
                    low, high, me = o[lo], o[hi], o[mean]
                    low = max(low, earliest[j][k])
                    if k > 0:
                        # later task of another vehicle: LOW >= HIGH(prev) + sep; the turnaround of some other
                        # vehicle only guarantees LOW >= LOW(prev) + sep, HIGH >= HIGH(prev) + sep.
                        turn_possible = k == A and k - 1 not in mine
                        low = max(low, (pl if turn_possible else hl) + sep)
                        high = max(high, hl + sep)
                    high = max(high, low)
                    if self.crisp:
                        low = high = me = max(low, high, me)
                lj[k], hj[k], mj[k] = low, high, me
                pl, hl = low, high
            out[j] = (lj, hj, mj)
        return out

    def base(self, oth: np.ndarray):
        """What route() needs of `oth` (n, 3, R) alone, computed once per vehicle: the chain without own tasks
        (HIGH and MEAN as lists), each target's planned MEAN sum, and the targets by their verification bound,
        latest first."""
        oth = oth.tolist()
        L0, H0, M0 = self.chain(oth, {})
        planned = self.planned
        sums = np.where(planned, M0, 0.0).sum(axis=1)
        verify = np.where(planned[:, V], M0[:, V], -math.inf)
        order = [int(j) for j in np.argsort(-verify, kind="stable") if planned[j, V]]
        infinite = {int(j) for j in np.flatnonzero(~np.isfinite(sums))}
        finite_total = float(sums[np.isfinite(sums)].sum())
        return oth, H0.tolist(), M0.tolist(), sums.tolist(), order, infinite, finite_total

    def route(self, rt, oth: np.ndarray, base=None) -> None:
        """Set rt.dmin, rt.tf and rt.lb (makespan objective) from `oth` (n, 3, R) bounds of other vehicles
        (`base`: self.base(oth), when the caller has it). Only the route's own targets change the chain."""
        sep = self.sep
        lo = self.lo
        visits = rt.visits
        need = 0.0
        oth, H0, M0, sums, order, infinite, finite_total = base if base is not None else self.base(oth)
        planned, earliest = self.planned_l, self.earliest_l
        offs = rt.off.tolist()
        # First the bounds of the other vehicles' tasks alone, to get the delay this route must take.
        base_own: dict[int, dict[int, list]] = {}
        for (j, k), o in zip(visits, offs):
            base_own.setdefault(j, {})[k] = o
        for (j, k), o in zip(visits, offs):
            req = earliest[j][k]
            mine = base_own[j]
            if k == A and C not in mine and planned[j][C]:
                req = max(req, H0[j][C] + sep)
            elif k == V and planned[j][A]:
                req = max(req, H0[j][A] + sep)
            need = max(need, req - o[lo])
        rt.dmin = dmin = max(0.0, need)
        own = {j: {k: [x + dmin for x in vec] for k, vec in ks.items()} for j, ks in base_own.items()}
        rows = self._chain_rows(oth, own, own)
        if infinite - set(own):
            total = math.inf
        else:
            total = finite_total - sum(sums[j] for j in own if j not in infinite)
            for j, (_, _, mj) in rows.items():
                pj = planned[j]
                total += sum(mj[k] for k in (C, A, V) if pj[k])
        tf = 0.0
        for j in order:  # the latest verification of a target the route leaves to others
            if j not in own:
                tf = max(tf, M0[j][V])
                break
        for j, (_, _, mj) in rows.items():
            if planned[j][V]:
                tf = max(tf, mj[V])
        rt.tf = tf
        if not (math.isfinite(rt.tf) and math.isfinite(total) and math.isfinite(rt.dmin)):
            rt.lb = math.inf  # some task no vehicle can do alongside this route
        else:
            rt.lb = rt.tf + self.c * total

    def others(self, best: np.ndarray) -> np.ndarray:
        """(w, n, 3, R): for each vehicle v, the elementwise minimum of `best` over the other vehicles."""
        w = self.w
        out = np.full_like(best, math.inf)
        if w == 1:
            return out
        order = np.argsort(best, axis=0)
        first = np.take_along_axis(best, order[:1], axis=0)[0]
        second = np.take_along_axis(best, order[1:2], axis=0)[0]
        for v in range(w):
            out[v] = np.where(order[0] == v, second, first)
        return out


def min_arcs_in(inst) -> np.ndarray:
    """(n, 3): the least MEAN arc value into each task over all vehicles (a flight-time lower bound)."""
    mean = inst.tracks[inst.mean]  # (w, 3, n + w, n)
    m = np.where(np.isnan(mean), np.inf, mean).min(axis=2).min(axis=0)  # (3, n)
    return m.T.copy()



def combinatorial_bound(inst, flight_time: bool = False) -> float:
    """A lower bound on the optimum of any plan (inf when some task has no vehicle that can do it).

    Flight-time: the cheapest arc into every planned task. Makespan objective t_f + c Σ t: each task is some
    vehicle's p-th visit, no earlier than the cheapest walk of p visits from that vehicle's source (and than its
    earliest time by any vehicle, precedence propagated: `chain`), and no two tasks share a vehicle's position.
    So Σ t is at least a least-cost assignment of tasks to (vehicle, position) slots, and t_f at least the least
    threshold under which an assignment keeps every task within it (less the separations still to come before
    its target's verification, which t_f must wait for): the bottleneck assignment. Far stronger than each task
    at its earliest alone once tasks outnumber vehicles (a vehicle's third task comes after two others)."""
    if flight_time:
        m = min_arcs_in(inst)[inst.planned]
        return float(m.sum()) if m.size else 0.0
    tb = TaskBounds(Timing(inst))
    _, _, mean = tb.chain(tb.relaxed_earliest().min(axis=0), {})
    planned = inst.planned
    verify = mean[:, V][planned[:, V]]
    tf_alone = max(0.0, float(verify.max()) if verify.size else 0.0)
    alone = tf_alone + tb.c * float(mean[planned].sum())
    if not math.isfinite(alone):
        return math.inf
    slots = _slot_costs(inst, mean)  # (tasks, slots)
    if slots is None:
        return alone
    cost, tails = slots
    total = _min_assignment(cost)
    tf = _bottleneck(cost, tails)
    return max(alone, max(tf, tf_alone) + tb.c * max(total, float(mean[planned].sum())))


def _slot_costs(inst, chain_mean: np.ndarray):
    """(cost (tasks, w * P), tails (tasks,)): a lower bound on each planned task's MEAN time as each vehicle's
    p-th visit (p = 1..P, P the number of tasks), at least its chain bound; inf where no walk gets there. Tails:
    what t_f must still wait after the task (crisp: the separations to its verification; robust: 0 for a
    verification, -inf for other tasks, whose MEAN track need not precede the verification's)."""
    p = inst.problem
    n, w, sep = p.n_targets, p.n_vehicles, p.separation
    tasks = [(j, k) for j in range(n) for k in (C, A, V) if inst.planned[j, k]]
    if not tasks:
        return None
    P = len(tasks)
    mean_tr = inst.tracks[inst.mean]  # (w, 3, n + w, n)
    arcs = np.where(np.isnan(mean_tr), math.inf, mean_tr)
    cost = np.full((len(tasks), w, P), math.inf)
    tj = np.array([j for j, _ in tasks])
    tk = np.array([k for _, k in tasks])
    off_diag = ~np.eye(n, dtype=bool)
    for v in range(w):
        a = arcs[v]  # (3, n + w, n)
        cv_t = np.where(off_diag, np.minimum(a[C, :n, :], a[V, :n, :]), math.inf)  # target -> target, C or V
        cv_s = np.minimum(a[C, n + v, :], a[V, n + v, :])  # source -> target
        # D[i]: least MEAN time of a walk of p classify/verify visits ending at target i (revisits allowed).
        D = None
        for q in range(P):
            if q == 0:
                into = a[:, n + v, :]  # (3, n): the first visit comes from the source
            else:
                into = (D[None, :, None] + np.where(off_diag[None], a[:, :n, :], math.inf)).min(axis=1)
                # the turnaround attack straight after a classify/verify at j (a relaxation of "classify j")
                into[A] = np.minimum(into[A], D + np.diagonal(a[A, :n, :]))
            cost[:, v, q] = into[tk, tj]
            D = cv_s.copy() if q == 0 else (D[:, None] + cv_t).min(axis=0)
    cost = np.maximum(cost, chain_mean[tj, tk][:, None, None])
    # A later position never costs less (a walk of more visits is no shorter than ... in the relaxation it could
    # be): take the least over positions >= p, still a lower bound, so that slots fill in order.
    cost = np.minimum.accumulate(cost[:, :, ::-1], axis=2)[:, :, ::-1]
    if inst.robust:
        tails = np.where(tk == V, 0.0, -math.inf)
    else:
        tails = (2 - tk) * sep
    return cost.reshape(len(tasks), w * P), tails.astype(float)


def _min_assignment(cost: np.ndarray) -> float:
    """The least Σ cost of giving every row its own column (inf if impossible). scipy.sparse.csgraph's matching,
    not scipy.optimize.linear_sum_assignment: _bottleneck loads csgraph anyway, and scipy.optimize costs another
    0.2-0.3 s of import in every process that plans (avops run's plan phase)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    rows, cols = np.nonzero(np.isfinite(cost))
    if np.unique(rows).size < cost.shape[0]:
        return math.inf
    # +1 on every edge (each row takes exactly one): zero costs stay explicit edges of the sparse graph.
    graph = csr_matrix((cost[rows, cols] + 1.0, (rows, cols)), shape=cost.shape)
    try:
        r, c = min_weight_full_bipartite_matching(graph)
    except ValueError:  # no matching covers every row
        return math.inf
    return float(cost[r, c].sum())


def _bottleneck(cost: np.ndarray, tails: np.ndarray) -> float:
    """The least θ such that every row gets its own column with cost + tail <= θ (rows with tail -inf: any
    column of finite cost); -inf when no row is constrained."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    free = ~np.isfinite(tails)
    value = np.where(free[:, None], cost, cost + np.where(free, 0.0, tails)[:, None])
    candidates = np.unique(value[~free][np.isfinite(value[~free])])
    if candidates.size == 0:
        return -math.inf if free.all() else math.inf
    rows = value.shape[0]

    def ok(theta: float) -> bool:
        allowed = np.where(free[:, None], np.isfinite(cost), value <= theta)
        match = maximum_bipartite_matching(csr_matrix(allowed.astype(np.int8)), perm_type="column")
        return int((match >= 0).sum()) == rows

    if not ok(float(candidates[-1])):
        return math.inf
    lo, hi = 0, candidates.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if ok(float(candidates[mid])):
            hi = mid
        else:
            lo = mid + 1
    return float(candidates[lo])
