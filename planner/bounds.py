"""Lower bounds that avops proves itself: each task's earliest time over every vehicle (shortest paths that may
revisit targets, precedence and separation propagated through each target), for route pruning and for the
`solver.bound` of every plan, whichever formulation and solver made it."""

from __future__ import annotations

import math

import numpy as np

from planner.heuristic import Timing
from planner.problem import Task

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

    def chain(self, oth: np.ndarray, own: dict[int, dict[int, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lower bounds (n, 3) on LOW, HIGH and MEAN of every task, given `own` exact track vectors of some
        tasks ({target: {task: (R,)}}) and `oth` (n, 3, R) bounds for the tasks others do."""
        n, sep = self.n, self.sep
        lo, hi, mean = self.lo, self.hi, self.mean
        L = np.zeros((n, 3))
        H = np.zeros((n, 3))
        M = np.zeros((n, 3))
        for j in range(n):
            mine = own.get(j, {})
            for k in (C, A, V):
                if not self.planned[j, k]:
                    L[j, k] = H[j, k] = M[j, k] = self.done_time[j, k]
                    continue
                if k in mine:
                    L[j, k], H[j, k], M[j, k] = mine[k][lo], mine[k][hi], mine[k][mean]
                    continue
                low, high, me = oth[j, k, lo], oth[j, k, hi], oth[j, k, mean]
                low = max(low, self.earliest[j, k])
                if k > 0:
                    # later task of another vehicle: LOW >= HIGH(prev) + sep; the turnaround of some other
                    # vehicle only guarantees LOW >= LOW(prev) + sep, HIGH >= HIGH(prev) + sep.
                    turn_possible = k == A and k - 1 not in mine
                    low = max(low, (L[j, k - 1] if turn_possible else H[j, k - 1]) + sep)
                    high = max(high, H[j, k - 1] + sep)
                high = max(high, low)
                if self.crisp:
                    low = high = me = max(low, high, me)
                L[j, k], H[j, k], M[j, k] = low, high, me
        return L, H, M

    def route(self, rt, oth: np.ndarray) -> None:
        """Set rt.dmin, rt.tf and rt.lb (makespan objective) from `oth` (n, 3, R) bounds of other vehicles."""
        sep = self.sep
        lo, hi = self.lo, self.hi
        visits = rt.visits
        need = 0.0
        # First the bounds of the other vehicles' tasks alone, to get the delay this route must take.
        base_own: dict[int, dict[int, np.ndarray]] = {}
        for q, (j, k) in enumerate(visits):
            base_own.setdefault(j, {})[k] = rt.off[q]
        L0, H0, _ = self.chain(oth, {})
        for q, (j, k) in enumerate(visits):
            req = self.earliest[j, k]
            mine = base_own[j]
            if k == A and C not in mine and self.planned[j, C]:
                req = max(req, H0[j, C] + sep)
            elif k == V and self.planned[j, A]:
                req = max(req, H0[j, A] + sep)
            need = max(need, req - rt.off[q, lo])
        rt.dmin = max(0.0, need)
        own = {j: {k: vec + rt.dmin for k, vec in ks.items()} for j, ks in base_own.items()}
        _, _, M = self.chain(oth, own)
        planned = self.planned
        verify = M[:, V][planned[:, V]]
        rt.tf = max(0.0, float(verify.max()) if verify.size else 0.0)
        total = float(M[planned].sum())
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
    """A lower bound on the optimum of any plan (inf when some task has no vehicle that can do it): for the
    makespan objective, every task at the earliest any vehicle could do it (precedence propagated) summed and
    the latest verification; for flight-time, the cheapest arc into every planned task."""
    if flight_time:
        m = min_arcs_in(inst)[inst.planned]
        return float(m.sum()) if m.size else 0.0
    tb = TaskBounds(Timing(inst))
    _, _, mean = tb.chain(tb.relaxed_earliest().min(axis=0), {})
    planned = inst.planned
    verify = mean[:, V][planned[:, V]]
    total = float(mean[planned].sum())
    tf = max(0.0, float(verify.max()) if verify.size else 0.0)
    value = tf + tb.c * total
    return value if math.isfinite(value) else math.inf
