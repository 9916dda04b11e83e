"""The one module that imports the solvers: a sparse mixed-integer linear program with CBC, HiGHS or Bonmin (CasADi), and LPs priced over a restricted master (HiGHS)."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
# HiGHS's own Python interface: the one HiGHS in reach whose basis can be read and set, which CasADi's cannot
import highspy

from planner.child import in_child
from planner.errors import PlannerError
from planner.vocabulary import Solver

log = logging.getLogger(__name__)

SOLVERS = tuple(s.value for s in Solver)


@dataclass(frozen=True)
class Milp:
    """min cost·x  s.t.  row_lb <= A x <= row_ub,  var_lb <= x <= var_ub,  x[integer] integral.

    A is given as COO triplets (a_row, a_col, a_val); duplicates are summed. Infinite bounds are
    ±math.inf. `names` is optional and only used for debugging.
    """

    cost: np.ndarray
    a_row: np.ndarray
    a_col: np.ndarray
    a_val: np.ndarray
    row_lb: np.ndarray
    row_ub: np.ndarray
    var_lb: np.ndarray
    var_ub: np.ndarray
    integer: np.ndarray
    names: tuple[str, ...] = field(default=(), repr=False)
    # Per-solver options a formulation knows suit it, merged over the defaults, e.g. {"cbc": {"cuts": "off"}}.
    options: dict[str, dict] | None = field(default=None, repr=False)

    @property
    def n_vars(self) -> int:
        return len(self.cost)

    @property
    def n_rows(self) -> int:
        return len(self.row_lb)


@dataclass(frozen=True)
class MilpResult:
    """Outcome of one solve. `status` is optimal | feasible (limit hit with an incumbent) |
    infeasible | no_solution (limit hit without an incumbent) | unbounded | error.
    `bound` is the solver's proven dual bound when it reports one (else None); `gap` is relative;
    `reduced_cost` (priced LPs, solve_lp) the reduced costs of the duals whose Lagrangian is `bound`."""

    status: str
    x: np.ndarray | None
    objective: float | None
    bound: float | None
    gap: float | None
    seconds: float
    raw_status: str
    reduced_cost: np.ndarray | None = field(default=None, repr=False)


@contextlib.contextmanager
def _quiet_stdout():
    """Send C-level stdout to /dev/null while a solver runs (CBC and Bonmin print there whatever their
    log level, and `avops plan --json` promises stdout holds only the plan); keep Python's SIGINT."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    # CBC installs its own C-level SIGINT handler and leaves it behind, which swallows Ctrl-C for
    # the rest of the process: put Python's handler back afterwards (main thread only).
    main_thread = threading.current_thread() is threading.main_thread()
    sigint = signal.getsignal(signal.SIGINT) if main_thread else None
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
        if main_thread and sigint is not None:
            signal.signal(signal.SIGINT, sigint)


# The last matrix pattern _compressed_columns sorted: (a_row, a_col, n_rows, n_vars, order, first, column starts,
# row indices), one tuple (read once: threads may call). Every window LP of a model has the same pattern with other
# values (routes.build's window()), and the sort is most of the set-up of a small LP (~3 ms of ~15 at 10 x 5).
_PATTERN: list[tuple] = []


def _compressed_columns(milp: Milp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A in compressed columns, duplicates summed: (column starts, row indices, values)."""
    rows, cols = np.asarray(milp.a_row, dtype=np.int64), np.asarray(milp.a_col, dtype=np.int64)
    last = _PATTERN[0] if _PATTERN else None
    if last is not None and last[2:4] == (milp.n_rows, milp.n_vars) and np.array_equal(last[0], rows) \
            and np.array_equal(last[1], cols):
        order, first, colind, rowidx = last[4:]
    else:
        key = cols * max(1, milp.n_rows) + rows  # column-major order
        order = np.argsort(key, kind="stable")
        keys, first = np.unique(key[order], return_index=True)
        colind = np.searchsorted(keys // max(1, milp.n_rows), np.arange(milp.n_vars + 1))
        rowidx = keys % max(1, milp.n_rows)
        for a in (order, first, colind, rowidx):
            a.setflags(write=False)  # shared with every later call of the same pattern
        _PATTERN[:] = [(rows.copy(), cols.copy(), milp.n_rows, milp.n_vars, order, first, colind, rowidx)]
    values = np.add.reduceat(np.asarray(milp.a_val, dtype=float)[order], first) if first.size else np.zeros(0)
    return colind, rowidx, values


def _matrix(milp: Milp) -> ca.DM:
    """A as a CasADi sparse matrix (compressed columns, as CasADi stores it), duplicates summed."""
    colind, rows, values = _compressed_columns(milp)
    sp = ca.Sparsity(milp.n_rows, milp.n_vars, colind.tolist(), rows.tolist())
    return ca.DM(sp, values.tolist())


@dataclass(frozen=True)
class LpStart:
    """The columns a priced LP ended with (solve_lp): a like LP (same columns and rows, any bounds and
    coefficients) starts its restricted master from them."""

    columns: np.ndarray  # int, the master's columns in increasing order
    rows: np.ndarray  # int, the master's rows in increasing order
    basis: object  # highspy.HighsBasis of the master over those columns and rows; None: HiGHS starts from scratch


# Priced LPs: a column enters the restricted master when its reduced cost is below -PRICE_TOL (at most
# PRICE_BATCH per round, the most negative first); a master with more than FULL_SHARE of the columns is solved whole.
PRICE_TOL, PRICE_BATCH, FULL_SHARE = 1e-9, 400, 0.5
SIMPLEX_PRIMAL = 4  # HiGHS's simplex_strategy option for its primal simplex


def _highs() -> highspy.Highs:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    return h


def _pass(h: highspy.Highs, cost, var_lb, var_ub, row_lb, row_ub, start, index, value) -> None:
    """The arrays' overload of passModel (a HighsLp's fields would be copied element by element: ~10 ms per window
    LP at 8 x 12)."""
    h.passModel(len(cost), len(row_lb), value.size, int(highspy.MatrixFormat.kColwise),
                int(highspy.ObjSense.kMinimize), 0.0,
                *(np.asarray(a, dtype=float) for a in (cost, var_lb, var_ub, row_lb, row_ub)),
                np.asarray(start, dtype=np.int32), np.asarray(index, dtype=np.int32), np.asarray(value, dtype=float),
                np.zeros(len(cost), dtype=np.int32))


def _row_terms(y: np.ndarray, row_lb: np.ndarray, row_ub: np.ndarray) -> float:
    """Σ_i min over row i's range of y_i r_i (the rows' part of the Lagrangian bound); y_i of the wrong sign for a
    one-sided row must be 0 (see _clean)."""
    return float(np.sum(np.where(y > 0, y * np.where(y > 0, row_lb, 0.0), 0.0))
                 + np.sum(np.where(y < 0, y * np.where(y < 0, row_ub, 0.0), 0.0)))


def _box_terms(d: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """Σ_j min over x_j in [lb_j, ub_j] of d_j x_j (-inf when some d_j pushes toward an infinite bound)."""
    lo = np.where(d > 0, d * np.where(d > 0, lb, 0.0), 0.0)
    hi = np.where(d < 0, d * np.where(d < 0, ub, 0.0), 0.0)
    return float(np.sum(lo) + np.sum(hi))


def _clean(y: np.ndarray, row_lb: np.ndarray, row_ub: np.ndarray) -> np.ndarray:
    """y with the multipliers of the wrong sign for a one-sided row set to 0 (any y gives a valid bound then)."""
    return np.where(((y > 0) & ~np.isfinite(row_lb)) | ((y < 0) & ~np.isfinite(row_ub)), 0.0, y)


def solve_lp(milp: Milp, start: LpStart | None = None, time_limit_s: float | None = None
             ) -> tuple[MilpResult, LpStart | None]:
    """The LP relaxation of `milp` by HiGHS's dual simplex over a restricted master: the columns of `start`
    (what an earlier call returned for an LP of the same shape), routes priced in by their reduced costs against
    the master's duals (at most PRICE_BATCH a round, the master kept and re-solved from its basis) until none
    prices below -PRICE_TOL (a `start` without a basis: its columns, from scratch); without `start`, all columns
    at once. The result's `objective` is the master's optimum (the LP's up to the pricing tolerance); its `bound`
    is the Lagrangian bound of the master's duals over every column (a lower bound on the LP's optimum whatever
    the tolerances); `infeasible` only when a dual ray of the master proves it over every column (else the LP is
    solved whole). Returns the start for a like LP
    (_start_of; None when the LP was solved whole). Statuses as solve_milp's with relax=True.

    Measured (8 x 12 seed 0, 30 s, load 3-4, the same window LPs both ways): 229 LPs in 8.9 s against 11.6 s
    from the parent's basis over all 5701 columns; masters end with ~100-900 columns and ~200-1200 of 9158 rows."""
    began = time.perf_counter()
    n, m = milp.n_vars, milp.n_rows
    colind, rowidx, values = _compressed_columns(milp)
    cost = np.asarray(milp.cost, dtype=float)
    lb, ub = np.asarray(milp.var_lb, dtype=float), np.asarray(milp.var_ub, dtype=float)
    row_lb, row_ub = np.asarray(milp.row_lb, dtype=float), np.asarray(milp.row_ub, dtype=float)
    col_of = np.repeat(np.arange(n), np.diff(colind))
    never = (lb == 0) & (ub == 0)  # fixed at 0: outside every master
    must = ((lb != 0) | (ub < 0)) & ~never  # cannot rest at 0 outside the master
    active = ~never
    if start is not None:
        # The start's columns stay in even where now fixed at 0, so that its basis still fits the master.
        active = must.copy()
        active[start.columns] = True
        if np.count_nonzero(active) > FULL_SHARE * max(1, np.count_nonzero(~never)):
            active, start = ~never, None
    limit = time_limit_s if time_limit_s else None

    def a_t(y: np.ndarray) -> np.ndarray:
        return np.bincount(col_of, weights=values * y[rowidx], minlength=n)

    # Rows in the master: those its columns' bounds do not already keep (a row of routes outside, such as
    # t_f >= z_q + ..., would hold a column of the master alone): the least and greatest activity over its columns.
    act_lo, act_hi = np.zeros(m), np.zeros(m)
    row_in = np.zeros(m, dtype=bool)
    row_pos = np.full(m, -1, dtype=np.int64)
    cols_in: list[int] = []
    h = _highs()

    def add(cols: np.ndarray, first: bool, rows_too: np.ndarray | None = None) -> None:
        nonlocal cols_in
        cols = np.sort(cols)
        mask = np.zeros(n, dtype=bool)
        mask[cols] = True
        sel = np.flatnonzero(mask[col_of])  # their entries, column by column (compressed columns)
        with np.errstate(invalid="ignore"):
            lo_e = np.minimum(values[sel] * lb[col_of[sel]], values[sel] * ub[col_of[sel]])
            hi_e = np.maximum(values[sel] * lb[col_of[sel]], values[sel] * ub[col_of[sel]])
        lo_e, hi_e = np.nan_to_num(lo_e, nan=0.0), np.nan_to_num(hi_e, nan=0.0)  # 0 * inf: an entry 0
        act_lo[:] += np.bincount(rowidx[sel], weights=lo_e, minlength=m)
        act_hi[:] += np.bincount(rowidx[sel], weights=hi_e, minlength=m)
        binding = ~row_in & ((act_lo < row_lb) | (act_hi > row_ub))
        if rows_too is not None:
            binding[rows_too] = True
        new_rows = np.flatnonzero(binding)
        base = int(np.count_nonzero(row_in))
        row_pos[new_rows] = base + np.arange(new_rows.size)
        row_in[new_rows] = True
        # The new columns' entries in the master's rows (those in rows left out are kept by the bounds).
        sel = sel[row_in[rowidx[sel]]]
        rows = rowidx[sel]
        lens = np.bincount(np.searchsorted(cols, col_of[sel]), minlength=cols.size)
        cstart = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
        if first:
            _pass(h, cost[cols], lb[cols], ub[cols], row_lb[new_rows], row_ub[new_rows], cstart,
                  row_pos[rows], values[sel])
        else:
            if new_rows.size:
                # Rows new to the master get the entries of its earlier columns too.
                old = np.zeros(n, dtype=bool)
                old[np.asarray(cols_in, dtype=np.int64)] = True
                r_sel = np.flatnonzero(binding[rowidx] & old[col_of])
                order = np.argsort(row_pos[rowidx[r_sel]], kind="stable")
                r_sel = r_sel[order]
                r_lens = np.bincount(row_pos[rowidx[r_sel]] - base, minlength=new_rows.size)
                r_start = np.concatenate([[0], np.cumsum(r_lens)[:-1]]).astype(np.int32)
                col_pos = np.full(n, -1, dtype=np.int64)
                col_pos[np.asarray(cols_in, dtype=np.int64)] = np.arange(len(cols_in))
                h.addRows(int(new_rows.size), row_lb[new_rows], row_ub[new_rows], int(r_sel.size), r_start,
                          col_pos[col_of[r_sel]].astype(np.int32), values[r_sel])
            h.addCols(int(cols.size), cost[cols], lb[cols], ub[cols], int(sel.size), cstart[:-1],
                      row_pos[rows].astype(np.int32), values[sel])
        cols_in = cols_in + cols.tolist()

    add(np.flatnonzero(active), True, None if start is None else start.rows)
    if start is not None and start.basis is not None:
        # The start's basis over the master: its columns and rows as they were, a column new to it at its lower
        # bound, a row new to it basic (its slack), so that as many are basic as there are rows.
        cols, rows = np.asarray(cols_in, dtype=np.int64), np.flatnonzero(row_in)
        basis = highspy.HighsBasis()
        old_col = dict(zip(start.columns.tolist(), start.basis.col_status))
        old_row = dict(zip(start.rows.tolist(), start.basis.row_status))
        lower, basic = highspy.HighsBasisStatus.kLower, highspy.HighsBasisStatus.kBasic
        basis.col_status = [old_col.get(j, lower) for j in cols.tolist()]
        basis.row_status = [old_row.get(i, basic) for i in rows.tolist()]
        basis.valid = True
        if h.setBasis(basis) != highspy.HighsStatus.kOk:
            log.debug("priced LP: the start's basis does not fit; from scratch")
    def rows_of() -> np.ndarray:
        """The master's rows (indices of the LP's) in the master's order."""
        return _in_order(row_pos)

    while True:
        if limit is not None:
            left = limit - (time.perf_counter() - began)
            if left <= 0:
                return MilpResult("no_solution", None, None, None, None, time.perf_counter() - began,
                                  "time limit"), None
            h.setOptionValue("time_limit", float(left))
        h.run()
        status = h.getModelStatus()
        raw = h.modelStatusToString(status)
        rows = rows_of()
        if status == highspy.HighsModelStatus.kOptimal:
            sol = h.getSolution()
            y = np.zeros(m)
            y[rows] = np.asarray(sol.row_dual, dtype=float)
            y = _clean(y, row_lb, row_ub)
            d = cost - a_t(y)
            enter = np.flatnonzero(~active & ~never & (d < -PRICE_TOL))
            if enter.size:
                enter = enter[np.argsort(d[enter])[:PRICE_BATCH]]
                active[enter] = True
                add(enter, False)
                # The basis stays primal feasible (new columns at 0): primal simplex from it, not HiGHS's default
                # dual (the 199 window LPs of 10 x 15 seed 4 replayed five times: 3.8-5.6 s against 4.7-5.9 s).
                h.setOptionValue("simplex_strategy", SIMPLEX_PRIMAL)
                continue
            x = np.zeros(n)
            x[np.asarray(cols_in)] = np.asarray(sol.col_value, dtype=float)
            obj = float(h.getInfo().objective_function_value)
            bound = _row_terms(y, row_lb, row_ub) + _box_terms(np.where(never, 0.0, d), lb, ub)
            if not math.isfinite(bound):
                break  # the duals prove nothing (a column toward an infinite bound): solve the LP whole
            return MilpResult("optimal", x, obj, min(obj, bound), 0.0, time.perf_counter() - began,
                              raw + f" (priced, {len(cols_in)} of {n} columns)",
                              np.where(never, 0.0, d)), _start_of(h, cols_in, row_pos)
        if status == highspy.HighsModelStatus.kInfeasible:
            _, has_ray, ray = h.getDualRay()
            if not has_ray:
                break
            proven = False
            for sign in (1.0, -1.0):
                y = np.zeros(m)
                y[rows] = sign * np.asarray(ray, dtype=float)
                y = _clean(y, row_lb, row_ub)
                g = -a_t(y)
                # y proves the master infeasible when its Lagrangian over the master's columns is > 0; a column
                # outside with g_j < 0 (and room above 0) may break the proof: those enter.
                own = np.where(active, g, 0.0)
                if _row_terms(y, row_lb, row_ub) + _box_terms(own, lb, ub) <= 1e-9 * (1.0 + np.abs(y).sum()):
                    continue
                whole = _row_terms(y, row_lb, row_ub) + _box_terms(np.where(never, 0.0, g), lb, ub)
                if whole > 1e-9 * (1.0 + np.abs(y).sum()):
                    return MilpResult("infeasible", None, None, None, None, time.perf_counter() - began,
                                      raw + " (priced: a dual ray proves it)"), None
                enter = np.flatnonzero(~active & ~never & (g < 0))
                if enter.size:
                    enter = enter[np.argsort(g[enter])[:PRICE_BATCH]]
                    active[enter] = True
                    add(enter, False)
                    proven = True
                break
            if proven:
                continue
            break
        break
    res = _solve_whole(milp, None if limit is None else max(0.05, limit - (time.perf_counter() - began)))
    return replace(res, seconds=time.perf_counter() - began), None


def fixed_by_reduced_cost(milp: Milp, res: MilpResult, cap: float) -> tuple[np.ndarray, np.ndarray]:
    """`milp`'s variable bounds tightened by the reduced costs of its LP `res` (solve_lp's, with `reduced_cost`)
    for solutions of value <= `cap`: the Lagrangian grows by d_j for each unit x_j leaves the bound d_j pushes it
    to, so x_j stays within (cap - bound) / |d_j| of it (integers rounded in; a slack of 1e-9 relative keeps
    rounding from cutting a solution off). Valid for every restriction of `milp` too (fewer solutions)."""
    lb, ub = np.array(milp.var_lb, dtype=float), np.array(milp.var_ub, dtype=float)
    d = res.reduced_cost
    room = cap - float(res.bound)
    if d is None or not math.isfinite(room) or room < 0:
        return lb, ub
    room += 1e-9 * (1.0 + abs(cap))
    integer = np.asarray(milp.integer, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.where(d != 0, room / np.abs(d), math.inf)
    reach = np.where(integer, np.floor(reach + 1e-9), reach * (1.0 + 1e-9))
    up, down = (d > 0) & np.isfinite(lb), (d < 0) & np.isfinite(ub)
    ub = np.where(up, np.minimum(ub, lb + reach), ub)
    lb = np.where(down, np.maximum(lb, ub - reach), lb)
    return lb, ub


def _in_order(pos: np.ndarray) -> np.ndarray:
    """The indices whose position `pos` is set (>= 0), in the order of their positions."""
    return np.argsort(np.where(pos >= 0, pos, np.iinfo(np.int64).max))[:int(np.count_nonzero(pos >= 0))]


def _start_of(h: highspy.Highs, cols_in: list[int], row_pos: np.ndarray) -> LpStart:
    """The start a like LP takes from master `h`: its basic and nonbasic-at-upper columns (the others rest at 0
    and are priced again) and its rows whose slack is not basic, with the basis over them (dropping nonbasic
    columns and basic rows keeps it a basis)."""
    b = h.getBasis()
    col_status, row_status = b.col_status, b.row_status  # (each read of these copies the whole list)
    lower = highspy.HighsBasisStatus.kLower
    keep = [q for q, s_ in enumerate(col_status) if s_ != lower]
    cols = np.asarray(cols_in, dtype=np.int64)[keep]
    order = np.argsort(cols)
    rows = _in_order(row_pos)
    # Rows whose slack is basic go too (that keeps a basis as well); the child adds back what its bounds need.
    basic = highspy.HighsBasisStatus.kBasic
    tight = np.array([s_ != basic for s_ in row_status], dtype=bool)
    r_order = np.flatnonzero(tight)[np.argsort(rows[tight])]
    basis = highspy.HighsBasis()
    basis.col_status = [col_status[keep[q]] for q in order.tolist()]
    basis.row_status = [row_status[q] for q in r_order.tolist()]
    basis.valid = True
    return LpStart(cols[order], rows[r_order], basis)


def _solve_whole(milp: Milp, time_limit_s: float | None = None) -> MilpResult:
    """The LP relaxation of `milp` by HiGHS's simplex from scratch, all columns at once."""
    h = _highs()
    if time_limit_s:
        h.setOptionValue("time_limit", float(time_limit_s))
    start, index, value = _compressed_columns(milp)
    began = time.perf_counter()
    _pass(h, milp.cost, milp.var_lb, milp.var_ub, milp.row_lb, milp.row_ub, start, index, value)
    h.run()
    seconds = time.perf_counter() - began
    status = h.getModelStatus()
    raw = h.modelStatusToString(status)
    if status == highspy.HighsModelStatus.kOptimal:
        x = np.asarray(h.getSolution().col_value, dtype=float)
        obj = float(h.getInfo().objective_function_value)
        return MilpResult("optimal", x, obj, obj, 0.0, seconds, raw)
    if status == highspy.HighsModelStatus.kInfeasible:
        return MilpResult("infeasible", None, None, None, None, seconds, raw)
    return MilpResult("no_solution", None, None, None, None, seconds, raw)


def _gap(objective: float | None, bound: float | None) -> float | None:
    if objective is None or bound is None or not math.isfinite(bound):
        return None
    return abs(objective - bound) / max(1e-9, abs(objective))


def solve_milp(
    milp: Milp,
    solver: str = "cbc",
    time_limit_s: float | None = None,
    relax: bool = False,
    x0: np.ndarray | None = None,
    gap: float | None = None,
    cpu_share: float = 1.0,
) -> MilpResult:
    """Solve `milp` with one of SOLVERS. With `relax`, integrality is dropped (the LP relaxation). The time
    limit is wall-clock time for every solver. `gap` (relative) lets CBC and HiGHS stop once their own bound
    proves the incumbent within it: the result is then `feasible` with that bound (CBC's, which CasADi does not
    report, as objective - gap |objective|, what its stopping rule guarantees).

    `x0`, a feasible solution, gives CBC its value as a cutoff (CBC then prunes every node that cannot beat it)
    and CasADi's `hot_start` (CBC searches from it; since that crashes CBC when the time limit strikes early, CBC
    then runs in a forked child, killed CHILD_GRACE_S past the limit; a dead child leaves x0 as the result) and
    seeds Bonmin;
    CasADi's HiGHS interface takes no MIP start, so HiGHS ignores it. With a cutoff, x0 is the result when the
    solver finds nothing better (optimal if its search completed). An infeasible x0 is dropped."""
    if solver not in SOLVERS:
        raise PlannerError(f"unknown solver {solver!r}: expected one of {', '.join(SOLVERS)}")
    if x0 is not None and not _feasible(milp, np.asarray(x0, dtype=float), relax):
        log.warning("initial solution violates the model; solving without it")
        x0 = None
    discrete = [bool(b) and not relax for b in milp.integer]
    a = _matrix(milp)
    lbx, ubx = ca.DM(milp.var_lb), ca.DM(milp.var_ub)
    lba, uba = ca.DM(milp.row_lb), ca.DM(milp.row_ub)
    g = ca.DM(milp.cost)
    limit = float(time_limit_s) if time_limit_s else 1e9
    # Bonmin counts CPU seconds: its limit is the wall limit times the CPU share this process has had so far.
    cpu_limit = limit * min(1.0, max(0.05, cpu_share)) if time_limit_s else 1e9
    start = time.perf_counter()
    if solver == "bonmin":
        x = ca.MX.sym("x", milp.n_vars)
        nlp = {"x": x, "f": ca.dot(g, x), "g": ca.mtimes(a, x)}
        opts = {
            "discrete": discrete,
            "print_time": False,
            "error_on_fail": False,
            "bonmin": {"time_limit": cpu_limit, "print_level": 0, "bb_log_level": 0, "nlp_log_level": 0,
                       "lp_log_level": 0, "milp_log_level": 0,
                       # Outer approximation: exact for a linear model and robust; B-BB (Ipopt at every node)
                       # was seen to abort with "Uncaught error in Bonmin" on a 2 x 3 instance.
                       "algorithm": "B-OA"},
        }
        opts["bonmin"].update((milp.options or {}).get("bonmin", {}))
        fn = ca.nlpsol("avops_bonmin", "bonmin", nlp, opts)
        try:
            with _quiet_stdout():
                res = fn(lbx=lbx, ubx=ubx, lbg=lba, ubg=uba, **({} if x0 is None else {"x0": ca.DM(x0)}))
        except RuntimeError as exc:
            raise PlannerError(f"solver bonmin failed: {str(exc).splitlines()[-1]}") from exc
        stats = fn.stats()
        seconds = time.perf_counter() - start
        raw = str(stats.get("return_status"))
        xval = np.array(res["x"]).ravel()
        obj = float(res["f"])
        if raw == "SUCCESS":
            return MilpResult("optimal", xval, obj, obj, 0.0, seconds, raw)
        if raw in ("INFEASIBLE",):
            return MilpResult("infeasible", None, None, None, None, seconds, raw)
        if raw in ("LIMIT_EXCEEDED", "TIME_LIMIT") and _feasible(milp, xval, relax):
            return MilpResult("feasible", xval, obj, None, None, seconds, raw)
        if raw in ("LIMIT_EXCEEDED", "TIME_LIMIT"):
            return MilpResult("no_solution", None, None, None, None, seconds, raw)
        return MilpResult("error", None, None, None, None, seconds, raw)

    opts: dict = {"discrete": discrete, "error_on_fail": False, "verbose": False}
    if solver == "cbc":
        # Wall-clock seconds (CBC counts CPU seconds by default, which overran the limit on a loaded machine).
        # This crashed CBC together with CasADi's hot start, which avops no longer uses (a cutoff instead).
        opts["cbc"] = {"loglevel": 0, "MaximumSeconds": limit, "timeMode": "elapsed"}
        if gap and not relax:
            opts["cbc"]["AllowableFractionGap"] = float(gap)
        if x0 is not None and not relax:
            u = float(milp.cost @ x0)
            opts["cbc"]["cutoff"] = u + 1e-7 * (1.0 + abs(u))
    else:
        opts["highs"] = {"time_limit": limit, "output_flag": False, "threads": 1}
        if gap and not relax:
            opts["highs"]["mip_rel_gap"] = float(gap)
    opts[solver].update((milp.options or {}).get(solver, {}))
    h = ca.Sparsity(milp.n_vars, milp.n_vars)
    hot = solver == "cbc" and x0 is not None and not relax and hasattr(os, "fork")
    if hot:
        # CasADi's hot start: CBC then searches best-first from the start's value instead of diving for a first
        # plan of its own (10 x 15 seed 0 of benchmarks/planner.py: proven in 24.5 s against 87.4 s with the
        # cutoff alone). It crashes CBC (SIGSEGV) when the limit strikes early, so it runs in a child process.
        opts["hot_start"] = True
    fn = ca.conic("avops_milp", solver, {"a": a.sparsity(), "h": h}, opts)
    args = dict(g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx, **({} if x0 is None else {"x0": ca.DM(x0)}))
    if hot:
        out = in_child(lambda: _call(fn, args, quiet_in_child=True), limit + CHILD_GRACE_S)
        if out is None:  # the child died or overran: the start is the best plan known, nothing proven
            u = float(milp.cost @ x0)
            return MilpResult("feasible", np.asarray(x0, dtype=float), u, None, None, time.perf_counter() - start,
                              "CBC stopped without a result (the time limit struck early); the start is kept")
        stats, res = out
    else:
        with _quiet_stdout():
            stats, res = _call(fn, args)
    seconds = time.perf_counter() - start
    raw = f"{stats.get('return_status')} / {stats.get('secondary_return_status', '')}".strip(" /")
    result = _conic_result(milp, solver, relax, gap, stats, res, seconds, raw)
    if solver == "cbc" and result.status == "infeasible" and time_limit_s and seconds >= limit:
        # CBC stopped by its limit can call a feasible model's "linear relaxation not feasible (or worse than
        # cutoff)" (a 24-route makespan window with a 1 ms limit: 40 times in 40; with 3 ms it says "stopped on
        # time"): at the limit an infeasibility proves nothing.
        result = MilpResult("no_solution", None, None, None, None, seconds, raw + " (at the time limit: no proof)")
    if solver == "cbc" and x0 is not None and not relax and result.x is None and result.status in (
            "infeasible", "no_solution", "error"):
        # Nothing beats the cutoff: x0 is optimal (search completed), within the gap, or the best known (limit).
        u = float(milp.cost @ x0)
        x0 = np.asarray(x0, dtype=float)
        if "stopped on gap" in raw and gap:
            return MilpResult("feasible", x0, u, u - gap * abs(u), gap, seconds, raw + " (nothing beats x0)")
        if result.status == "infeasible":
            return MilpResult("optimal", x0, u, u, 0.0, seconds, raw + " (nothing beats x0)")
        if result.status == "no_solution":
            return MilpResult("feasible", x0, u, None, None, seconds, raw)
    return result


# Seconds a child solver may run past its own limit before it is killed (CBC stops on its own well within).
CHILD_GRACE_S = 2.0


def _call(fn, args: dict, quiet_in_child: bool = False) -> tuple[dict, dict]:
    """Call a CasADi conic function: (the stats _conic_result reads, {"x", "cost"})."""
    if quiet_in_child:
        # In a forked child: no Python stdout (another thread of the parent may have held its lock at the fork).
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
    res = fn(**args)
    raw = fn.stats()
    stats = {k: raw.get(k) for k in ("return_status", "secondary_return_status", "unified_return_status", "success",
                                      "mip_dual_bound")}
    stats = {k: (v if isinstance(v, (bool, int, float)) else str(v)) for k, v in stats.items() if v is not None}
    return stats, {"x": np.array(res["x"]).ravel(), "cost": float(res["cost"])}


def _conic_result(milp: Milp, solver: str, relax: bool, gap: float | None, stats: dict, res, seconds: float,
                  raw: str) -> MilpResult:
    """Read a CBC or HiGHS outcome (CasADi's conic interface) into a MilpResult."""
    unified = str(stats.get("unified_return_status"))
    xval = np.array(res["x"]).ravel()
    obj = float(res["cost"])
    if not relax and unified in ("SOLVER_RET_SUCCESS", "SOLVER_RET_LIMITED") and not _feasible(milp, xval, relax):
        # CBC sometimes returns continuous values off its own rows (seen: 0.1 on a big-M row) with an
        # integral, valid assignment: re-solve the LP with the integers fixed to repair them.
        repaired = _repair(milp, xval)
        if repaired is not None:
            log.info("solver %s: continuous values repaired by an LP with the integers fixed", solver)
            xval = repaired
            obj = float(milp.cost @ xval)
    bound = stats.get("mip_dual_bound") if solver == "highs" else None
    bound = float(bound) if bound is not None else None
    stopped_on_gap = solver == "cbc" and "stopped on gap" in raw and bool(gap) and not relax
    if (unified == "SOLVER_RET_SUCCESS" or stopped_on_gap) and _feasible(milp, xval, relax):
        if relax or not gap:
            return MilpResult("optimal", xval, obj, obj, 0.0, seconds, raw)
        if solver == "cbc" or bound is None:
            bound = obj - float(gap) * abs(obj)
        return MilpResult("feasible", xval, obj, min(bound, obj), _gap(obj, min(bound, obj)), seconds, raw)
    if solver == "cbc" and "completed" in raw.lower() and not (stats.get("success", False) and _feasible(milp, xval, relax)):
        # CBC through CasADi reports a completed search that proved infeasibility as "finished / search
        # completed with solution", success False and cost 1e50 (seen with casadi 3.8.2), or success True with
        # an x off the rows (the makespan windows' "cost <= cap" row: the x and cost of the incumbent above cap)
        return MilpResult("infeasible", None, None, None, None, seconds, raw)
    if unified == "SOLVER_RET_INFEASIBLE" or "infeasible" in raw.lower() or "not feasible" in raw.lower():
        return MilpResult("infeasible", None, None, None, None, seconds, raw)
    if unified == "SOLVER_RET_UNBOUNDED" or "unbounded" in raw.lower():
        return MilpResult("unbounded", None, None, None, None, seconds, raw)
    if unified == "SOLVER_RET_LIMITED" or "limit" in raw.lower() or "maxtime" in raw.lower():
        if _feasible(milp, xval, relax):
            return MilpResult("feasible", xval, obj, bound, _gap(obj, bound), seconds, raw)
        return MilpResult("no_solution", None, None, bound, None, seconds, raw)
    log.warning("solver %s ended with %s (%s)", solver, raw, unified)
    return MilpResult("error", None, None, None, None, seconds, raw)


def _repair(milp: Milp, x: np.ndarray) -> np.ndarray | None:
    """Fix the integer variables at round(x) and solve the LP in the continuous ones (HiGHS); None if that fails."""
    if x is None or len(x) != milp.n_vars or not np.all(np.isfinite(x)):
        return None
    ints = np.asarray(milp.integer, dtype=bool)
    if np.any(np.abs(x[ints] - np.round(x[ints])) > 1e-5):
        return None
    lb, ub = milp.var_lb.copy(), milp.var_ub.copy()
    lb[ints] = ub[ints] = np.round(x[ints])
    fixed = Milp(milp.cost, milp.a_row, milp.a_col, milp.a_val, milp.row_lb, milp.row_ub, lb, ub,
                 np.zeros(milp.n_vars, dtype=bool))
    a = _matrix(fixed)
    fn = ca.conic("avops_repair", "highs", {"a": a.sparsity(), "h": ca.Sparsity(milp.n_vars, milp.n_vars)},
                  {"error_on_fail": False, "verbose": False, "highs": {"output_flag": False, "threads": 1}})
    with _quiet_stdout():
        res = fn(g=ca.DM(fixed.cost), a=a, lba=ca.DM(fixed.row_lb), uba=ca.DM(fixed.row_ub), lbx=ca.DM(lb),
                 ubx=ca.DM(ub))
    xr = np.array(res["x"]).ravel()
    return xr if _feasible(milp, xr) else None


def _feasible(milp: Milp, x: np.ndarray, relax: bool = False, tol: float = 1e-6) -> bool:
    """Check x against bounds, rows and integrality (solvers return garbage x when they have none)."""
    if x is None or len(x) != milp.n_vars or not np.all(np.isfinite(x)):
        return False
    if np.any(x < milp.var_lb - tol) or np.any(x > milp.var_ub + tol):
        return False
    ax = np.zeros(milp.n_rows)
    np.add.at(ax, milp.a_row.astype(int), milp.a_val * x[milp.a_col.astype(int)])
    scale = 1.0 + np.abs(ax)
    if np.any(ax < milp.row_lb - tol * scale) or np.any(ax > milp.row_ub + tol * scale):
        return False
    if relax:
        return True
    ints = np.asarray(milp.integer, dtype=bool)
    return bool(np.all(np.abs(x[ints] - np.round(x[ints])) <= 1e-5))
