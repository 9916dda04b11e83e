"""CBC with a start runs in a forked child (CasADi's hot start segfaults CBC when the limit strikes early): the
child's result comes back whole, a child that dies or overruns gives None and is reaped, and a solve with a start
keeps it when the child gives nothing."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from planner.child import ChildCall, in_child
from planner.milp import Milp, solve_milp


def test_child_result_comes_back_whole() -> None:
    big = np.arange(300_000, dtype=float)  # 2.4 MB: more than one pipe buffer and one read
    out = in_child(lambda: {"x": big * 2, "status": "ok"}, 30.0)
    assert out["status"] == "ok" and np.array_equal(out["x"], big * 2)


def test_a_child_that_dies_or_overruns_gives_none_and_is_reaped() -> None:
    assert in_child(lambda: os.kill(os.getpid(), signal.SIGSEGV), 30.0) is None
    assert in_child(lambda: os._exit(3), 30.0) is None
    t = time.perf_counter()
    assert in_child(lambda: time.sleep(30), 0.3) is None
    assert time.perf_counter() - t < 10
    try:  # every child was waited for: none is left
        assert os.waitpid(-1, os.WNOHANG) == (0, 0)
    except ChildProcessError:
        pass


def test_a_child_call_is_read_without_blocking_while_the_parent_works_on() -> None:
    """ready() returns at once while the child computes, True once its whole result has come; kill() stops a
    child still running and reaps it."""
    job = ChildCall(lambda: (time.sleep(0.5), np.arange(200_000, dtype=float))[1])
    t = time.perf_counter()
    assert job.ready(0.0) is False and time.perf_counter() - t < 0.2
    polls = 0
    while not job.ready(0.0):
        polls += 1
        time.sleep(0.01)
    assert polls >= 10 and np.array_equal(job.result(0.0), np.arange(200_000, dtype=float))
    slow = ChildCall(lambda: time.sleep(30))
    t = time.perf_counter()
    slow.kill()
    assert time.perf_counter() - t < 5 and slow.result(0.0) is None
    try:
        assert os.waitpid(-1, os.WNOHANG) == (0, 0)
    except ChildProcessError:
        pass


def test_cbc_with_a_start_solves_in_the_child() -> None:
    """min x0 + 2 x1 + 3 x2, x0 + x1 + x2 >= 2, binaries: optimum 3 (x0 = x1 = 1), from the start (0, 1, 1)."""
    m = Milp(cost=np.array([1.0, 2.0, 3.0]), a_row=np.zeros(3, dtype=int), a_col=np.arange(3), a_val=np.ones(3),
             row_lb=np.array([2.0]), row_ub=np.array([np.inf]), var_lb=np.zeros(3), var_ub=np.ones(3),
             integer=np.ones(3, dtype=bool))
    res = solve_milp(m, "cbc", 30.0, x0=np.array([0.0, 1.0, 1.0]))
    assert res.status == "optimal" and res.objective == 3.0 and res.x.tolist() == [1.0, 1.0, 0.0]
