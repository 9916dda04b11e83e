"""The paper's MILP (seed section 3, typos mended as in FORMULATION.md), assembled sparsely with a big-M per row.

Variables, in this order: for each vehicle v the arcs x[i, j, v, k] (i a target or v's source, j a target,
i = j only for the attack turnaround) then its sink arcs s[i, v] (i a target or v's source); then the task
times t[r, j, k] for each track r, the departure delays d_v and t_f. With one track (crisp or `expected`)
that is w n (3n + 1) + w (n + 1) binary and 3n + w + 1 continuous variables, the seed's counts.

Rows (equation numbers of the seed): equalities (8)/(9) each task once (3n) and (21) every vehicle leaves
its source (w); inequalities (10), (11), (12), (14), (16), (17), (18), (19), (20), (22) for each vehicle and
target (11 n w), (13), (15) for each vehicle (2 w), the timing pairs (24)-(33) per track (12 n (n-1) w
between targets, 2 n w turnarounds, 6 n w from sources), (34) precedence (2n) and (5) t_f (n); plus the
endurance rows t_jk <= T_v + M (1 - Σ_i x[i, j, v, k]) where T_v is below the horizon (3 n w at most).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.milp import Milp
from planner.settings import Settings
from planner.solve import Instance, Model, Start
from planner.vocabulary import Task

NAME = "paper"


@dataclass
class _Rows:
    """COO accumulator of rows lb <= Σ a x <= ub."""

    row: list[int] = field(default_factory=list)
    col: list[int] = field(default_factory=list)
    val: list[float] = field(default_factory=list)
    lb: list[float] = field(default_factory=list)
    ub: list[float] = field(default_factory=list)

    def add(self, terms: list[tuple[int, float]], lb: float, ub: float) -> None:
        r = len(self.lb)
        for c, a in terms:
            self.row.append(r)
            self.col.append(c)
            self.val.append(a)
        self.lb.append(lb)
        self.ub.append(ub)

    def le(self, terms: list[tuple[int, float]], ub: float) -> None:
        self.add(terms, -math.inf, ub)

    def ge(self, terms: list[tuple[int, float]], lb: float) -> None:
        self.add(terms, lb, math.inf)

    def eq(self, terms: list[tuple[int, float]], rhs: float) -> None:
        self.add(terms, rhs, rhs)


def build(inst: Instance, settings: Settings, start: Start | None = None) -> Model:
    """Build the paper's model for `inst` (a planner.solve.Instance); returns a planner.solve.Model. The
    model is complete whatever the `start` (a planner.solve.Start: solve() encodes its plan as the start)."""
    p = inst.problem
    n, w, sep, c = p.n_targets, p.n_vehicles, p.separation, p.task_weight
    H = inst.horizon
    R = inst.n_tracks
    tracks = inst.tracks
    lo_tr, hi_tr, mean_tr = inst.low, inst.high, inst.mean

    # ---- variables --------------------------------------------------------------------------
    x: list[dict[tuple[int, int, int], int]] = []  # per vehicle: (i, j, k) -> column
    s: list[dict[int, int]] = []  # per vehicle: i -> column of the sink arc
    names: list[str] = []
    var_ub: list[float] = []
    var_lb: list[float] = []
    col = 0
    for v in range(w):
        src = n + v
        xv: dict[tuple[int, int, int], int] = {}
        for i in list(range(n)) + [src]:
            for j in range(n):
                for k in Task:
                    if i == j and k != Task.ATTACK:
                        continue
                    xv[(i, j, int(k))] = col
                    names.append(f"x[{i + 1},{j + 1},{v + 1},{int(k) + 1}]")
                    var_lb.append(0.0)
                    var_ub.append(1.0 if inst.allowed[v, k, i, j] else 0.0)
                    col += 1
        sv: dict[int, int] = {}
        for i in list(range(n)) + [src]:
            sv[i] = col
            names.append(f"s[{i + 1},{v + 1}]")
            var_lb.append(0.0)
            var_ub.append(1.0)
            col += 1
        x.append(xv)
        s.append(sv)
    n_binary = col
    t = np.zeros((R, n, 3), dtype=int)  # columns of the task times
    t_lb = np.zeros((R, n, 3))
    t_ub = np.full((R, n, 3), H)
    for r in range(R):
        for j in range(n):
            for k in Task:
                t[r, j, k] = col
                names.append(f"t[{r},{j + 1},{int(k) + 1}]")
                if not inst.planned[j, k]:
                    t_lb[r, j, k] = t_ub[r, j, k] = inst.done_time[j, k]
                elif r in (lo_tr, hi_tr):
                    t_lb[r, j, k] = inst.earliest[j, k]
                var_lb.append(float(t_lb[r, j, k]))
                var_ub.append(float(t_ub[r, j, k]))
                col += 1
    d = list(range(col, col + w))
    for v in range(w):
        names.append(f"d[{v + 1}]")
        var_lb.append(0.0)
        var_ub.append(H)
    col += w
    tf = col
    names.append("t_f")
    var_lb.append(0.0)
    var_ub.append(H)
    col += 1
    n_vars = col

    def into(v: int, j: int, k: int, outside: bool) -> list[int]:
        """Columns of v's arcs into (j, k); `outside`: from other nodes only (i != j)."""
        cols = [x[v][(i, j, k)] for i in range(n) if (i, j, k) in x[v] and not (outside and i == j)]
        cols.append(x[v][(n + v, j, k)])
        return cols

    def out_of(v: int, j: int) -> list[int]:
        """Columns of v's arcs leaving target j to another node (targets i != j or the sink)."""
        return [x[v][(j, i, k)] for i in range(n) if i != j for k in range(3)] + [s[v][j]]

    rows = _Rows()
    ones = lambda cols, a=1.0: [(q, a) for q in cols]  # noqa: E731

    # ---- equalities: (8)/(9) each task once (0 for done tasks), (21) leave the source ---------
    for j in range(n):
        for k in Task:
            cols = [q for v in range(w) for q in into(v, j, k, outside=k != Task.ATTACK)]
            rows.eq(ones(cols), 1.0 if inst.planned[j, k] else 0.0)
    for v in range(w):
        src = n + v
        cols = [x[v][(src, j, k)] for j in range(n) for k in range(3)] + [s[v][src]]
        rows.eq(ones(cols), 1.0)

    # ---- logical inequalities ------------------------------------------------------------------
    for v in range(w):
        for j in range(n):
            ext = {k: into(v, j, k, outside=True) for k in range(3)}
            turn = x[v][(j, j, int(Task.ATTACK))]
            attack_all = ext[Task.ATTACK] + [turn]
            out = out_of(v, j)
            rows.le(ones(ext[Task.CLASSIFY]), 1.0)  # (10) k = 1
            rows.le(ones(ext[Task.VERIFY]), 1.0)  # (10) k = 3
            rows.le(ones(attack_all), 1.0)  # (11)
            rows.le(ones(ext[0] + ext[1] + ext[2]), 1.0)  # (12) enter j from outside at most once
            rows.le(ones(out), 1.0)  # (14) leave j at most once (mended: arcs leaving j)
            rows.le(ones(ext[Task.ATTACK] + ext[Task.VERIFY]), 1.0)  # (16) never attack and verify j
            rows.le(ones(ext[Task.VERIFY]) + ones(out, -1.0), 0.0)  # (17) verify j, then leave j
            rows.le(ones(ext[Task.CLASSIFY]) + ones(out, -1.0) + [(turn, -1.0)], 0.0)  # (18) classify: leave/attack
            rows.le(ones(out) + ones(attack_all), 1.0)  # (19) an attacker never leaves j
            rows.le(ones(out) + ones(ext[0] + ext[1] + ext[2], -1.0), 0.0)  # (20) leave only after entering
            rows.le([(turn, 1.0)] + ones(ext[Task.CLASSIFY], -1.0), 0.0)  # (22) turnaround after own classify
        rows.le(ones(list(s[v].values())), 1.0)  # (13) enter the sink once
        rows.le(ones([q for j in range(n) for q in into(v, j, Task.ATTACK, outside=False)]), 1.0)  # (15)

    # ---- timing pairs (24)-(33), per track, each with its own big-M from the variable bounds ---
    def pair(r: int, j: int, k: int, col_prev: int, prev_lb: float, prev_ub: float, arc: float,
             cond: list[int], n_cond: int) -> None:
        """t[r,j,k] - prev = arc when all `cond` binaries are 1 (their sum is n_cond); relaxed otherwise."""
        tj = t[r, j, k]
        m_le = max(0.0, t_ub[r, j, k] - prev_lb - arc)
        m_ge = max(0.0, arc + prev_ub - t_lb[r, j, k])
        rows.le([(tj, 1.0), (col_prev, -1.0)] + ones(cond, m_le), arc + n_cond * m_le)
        rows.ge([(tj, 1.0), (col_prev, -1.0)] + ones(cond, -m_ge), arc - n_cond * m_ge)

    for r in range(R):
        for v in range(w):
            for j in range(n):
                for k in Task:
                    for i in range(n):
                        if i == j:
                            continue
                        arc = _arc(tracks[r, v, k, i, j])
                        for pk in (Task.CLASSIFY, Task.VERIFY):  # the vehicle classified or verified i before
                            cond = [x[v][(i, j, int(k))]] + into(v, i, pk, outside=True)
                            pair(r, j, k, t[r, i, pk], t_lb[r, i, pk], t_ub[r, i, pk], arc, cond, 2)
                # (28)/(29) with i = j: the turnaround attack after the vehicle's own classify
                arc = _arc(tracks[r, v, Task.ATTACK, j, j])
                cond = [x[v][(j, j, int(Task.ATTACK))]] + into(v, j, Task.CLASSIFY, outside=True)
                pair(r, j, Task.ATTACK, t[r, j, Task.CLASSIFY], t_lb[r, j, 0], t_ub[r, j, 0], arc, cond, 2)
                # (32)/(33): the first visit, from the source after the delay d_v
                for k in Task:
                    arc = _arc(tracks[r, v, k, n + v, j])
                    pair(r, j, k, d[v], 0.0, H, arc, [x[v][(n + v, j, int(k))]], 1)

    # ---- (34) precedence with separation, (5) t_f ---------------------------------------------
    for j in range(n):
        for k in (Task.ATTACK, Task.VERIFY):
            if not inst.planned[j, k]:
                continue  # both tasks done: what happened happened
            later, earlier = t[lo_tr, j, k], t[hi_tr, j, k - 1]
            terms = [(later, 1.0), (earlier, -1.0)]
            if inst.robust and k == Task.ATTACK:
                # A vehicle's own turnaround keeps the order by construction (its lower cut end >= sep).
                m = max(0.0, sep - t_lb[lo_tr, j, k] + t_ub[hi_tr, j, k - 1])
                terms += [(x[v][(j, j, int(Task.ATTACK))], m) for v in range(w)]
            rows.ge(terms, sep)
    for j in range(n):
        rows.le([(t[mean_tr, j, Task.VERIFY], 1.0), (tf, -1.0)], 0.0)

    # ---- endurance: no task of v after T_v (only rows that can bind) -------------------------
    for v in range(w):
        T = p.endurance[v]
        if not T < H:
            continue
        for j in range(n):
            for k in Task:
                if not inst.planned[j, k]:
                    continue
                m = t_ub[hi_tr, j, k] - T
                rows.le([(t[hi_tr, j, k], 1.0)] + ones(into(v, j, k, outside=k != Task.ATTACK), m), T + m)

    # ---- objectives ------------------------------------------------------------------------------
    makespan = np.zeros(n_vars)
    makespan[tf] = 1.0
    for j in range(n):
        for k in Task:
            if inst.planned[j, k]:
                makespan[t[mean_tr, j, k]] += c
    flight = np.zeros(n_vars)
    for v in range(w):
        for (i, j, k), q in x[v].items():
            a = tracks[mean_tr, v, k, i, j]
            if not np.isnan(a):
                flight[q] = float(a)

    integer = np.zeros(n_vars, dtype=bool)
    integer[:n_binary] = True
    milp = Milp(cost=makespan, a_row=np.array(rows.row, dtype=int), a_col=np.array(rows.col, dtype=int),
                a_val=np.array(rows.val, dtype=float), row_lb=np.array(rows.lb), row_ub=np.array(rows.ub),
                var_lb=np.array(var_lb), var_ub=np.array(var_ub), integer=integer, names=tuple(names))

    def decode(xv: np.ndarray):
        on = xv > 0.5
        out = []
        for v in range(w):
            node, visits = n + v, []
            for _ in range(3 * n + 1):
                nxt = [(j, k) for (i, j, k), q in x[v].items() if i == node and on[q]
                       and not (i == j and (not visits or visits[-1] != (j, Task.CLASSIFY)))]
                if not nxt:
                    break
                j, k = nxt[0]
                visits.append((j, Task(k)))
                if k == Task.ATTACK:
                    break
                node = j
            out.append(tuple(visits))
        return tuple(out)

    def encode(routes, sched) -> np.ndarray:
        """The x of these routes at their earliest schedule (a feasible start for the solver)."""
        xv = np.zeros(n_vars)
        for r in range(R):
            for j in range(n):
                for k in Task:
                    if not inst.planned[j, k]:
                        xv[t[r, j, k]] = inst.done_time[j, k]
        for v, visits in enumerate(routes):
            node = n + v
            for q, (j, k) in enumerate(visits):
                xv[x[v][(node, j, int(k))]] = 1.0
                for r in range(R):
                    xv[t[r, j, k]] = sched.tracks[v][q, r]
                node = j
            if not visits or visits[-1][1] != Task.ATTACK:
                xv[s[v][node]] = 1.0
            xv[d[v]] = float(sched.delays[v]) if visits else 0.0
        verify = [xv[t[mean_tr, j, Task.VERIFY]] for j in range(n)]
        xv[tf] = max(verify + [0.0])
        return xv

    return Model(name=NAME, milp=milp, costs={"makespan": (makespan, 0.0), "flight-time": (flight, 0.0)},
                 decode=decode, encode=encode)


def _arc(value: float) -> float:
    # Arcs no route may use have their binary fixed at 0, so the row is slack whatever the value.
    return 0.0 if np.isnan(value) else float(value)
