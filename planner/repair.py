"""The baselines' repair: a partial plan completed by insertion with backtracking when the method itself left tasks out.

A baseline's construction is myopic: on tight endurances its cheapest insertions (greedy), its bids (auction) or its
chromosomes (genetic) can use up the vehicles a later task needed, though a plan exists (each attack ends a route,
the verifier is neither classifier nor attacker, and an earlier task delays the later ones of a short-endurance
vehicle past its endurance). `complete` then finishes the method's own partial plan: a depth-first search over
insertions of the missing tasks, the most constrained first (the fewest places where it leaves a schedule, so a
task that fits in one place only is placed before a cheaper one takes it), each task's places cheapest first,
backtracking as soon as some missing task fits nowhere. When the partial plan admits no completion within the
budget, the tasks of the targets it left incomplete are taken out and inserted again, then the whole plan is
searched from empty routes. That insertion search is not exhaustive: the flight-time tables need not obey the
triangle inequality, so a plan without one of its visits may break the endurance, and a task may fit where the
plan has it only once another is placed (brute-force instance 188: vehicle 4's classify 1, classify 2, attack 2
fits its 16.6 endurance, 2.01 + 6.76 + 7.0, but classify 2, attack 2 alone does not, 9.98 + 7.0; the search, which
places the most constrained task first, puts attack 2 elsewhere before classify 1 is there). The last stage is:
each vehicle's route built in turn by appending tasks (cheapest first, backtracking), which reaches every plan,
since the prefixes of a plan's routes are a plan (arcs take no negative time; fewer tasks, fewer waits), so it
finds a plan whenever one exists and its budget lasts. Every candidate is timed by its earliest schedule
(planner.heuristic.Timing), so precedence, separation and endurance hold by construction. The budget counts
schedules, not seconds, so the plan does not depend on the machine's load. No MILP: the repair is a search of the
baseline's own kind.
"""

from __future__ import annotations

import logging

from planner.heuristic import _NEVER, _UNCOVERED, Timing, _Deadline, _key

log = logging.getLogger(__name__)

Route = list[tuple[int, int]]
# Schedules each stage may try. Measured: a brute-force instance's repair (tests/test_planners.py) tries at most 89
# (instance 188 from empty routes: 300 with the last stage); one insertion pass from empty routes of
# benchmarks/planner.py's 10 x 15 seed 0 tries 7 664 (0.4 s); where no plan exists and the counts do not prove it
# (5 x 8 with a short endurance), the stages spend their budgets: 1.3-3.8 s wall at load ~2.
BUDGET = 60_000
# The search from empty routes may try ten times more: benchmarks/planners.py's 8 x 12 seed 2 with endurance 1.1 x
# (--endurance-factor 1.1) needs 418 475 (18 s wall, load ~2), where the partial plans' stages fail fast.
FROM_EMPTY_BUDGET = 10 * BUDGET


class _Out(Exception):
    """Raised inside the search when its budget or deadline is spent."""


def complete(tm: Timing, routes: list[Route], deadline: _Deadline = _NEVER,
             budget: int = BUDGET) -> list[Route] | None:
    """`routes` (one visit sequence per vehicle, with a schedule) with every planned task they miss inserted; the
    stages above in turn; None when none completes within `budget` schedules each (ten times that from empty
    routes) or the deadline passes."""
    planned = [(j, k) for j in range(tm.n) for k in (0, 1, 2) if tm.planned[j, k]]
    held = {x for r in routes for x in r}
    short = {j for j, k in planned if (j, k) not in held}
    stages = [[list(r) for r in routes],
              [[x for x in r if x[0] not in short] for r in routes],
              [[] for _ in routes]]
    seen = []
    tried = 0
    for stage, start in enumerate(stages, 1):
        if start in seen or tm.evaluate(_key(start)) is None:
            continue
        seen.append(start)
        have = {x for r in start for x in r}
        allowed = budget if any(start) else FROM_EMPTY_BUDGET * budget // BUDGET
        search = _Search(tm, deadline, allowed)
        found = search.run(start, [x for x in planned if x not in have])
        tried += allowed - max(search.left, 0)
        if found is not None or deadline.over():
            return _told(found, stage, tried, len(planned) - len(held))
    search = _Search(tm, deadline, budget)
    found = search.run(stages[-1], planned, exhaustive=True)
    return _told(found, 4, tried + budget - max(search.left, 0), len(planned) - len(held))


def _told(found: list[Route] | None, stage: int, tried: int, missing: int) -> list[Route] | None:
    if found is None:
        log.info("repair: no completion of the %d missing task(s) (%d schedules tried)", missing, tried)
    else:
        log.info("repair: %d missing task(s) placed at stage %d of 4 (%d schedules tried)", missing, stage, tried)
    return found


class _Search:
    """One depth-first completion: `left` schedules to try."""

    def __init__(self, tm: Timing, deadline: _Deadline, budget: int) -> None:
        self.tm, self.deadline, self.left = tm, deadline, budget

    def run(self, routes: list[Route], missing: list[tuple[int, int]], exhaustive: bool = False) -> list[Route] | None:
        try:
            return self._append(routes, 0, missing) if exhaustive else self._dive(routes, missing)
        except _Out:
            return None

    def _schedule(self, routes: list[Route]):
        self.left -= 1
        if self.left < 0 or (self.left % 256 == 0 and self.deadline.over()):
            raise _Out
        return self.tm.evaluate(_key(routes))

    def _places(self, routes: list[Route], task: tuple[int, int]) -> list[tuple[float, int, int, list[Route]]]:
        """(cost, vehicle, position, routes) of every insertion of `task` that leaves a schedule, cheapest first."""
        tm = self.tm
        out = []
        for b in range(tm.w):
            for q in range(len(routes[b]) + 1):
                rb = routes[b][:q] + [task] + routes[b][q:]
                if tm.offsets(b, tuple(rb)) is None:
                    continue
                trial = list(routes)
                trial[b] = rb
                ev = self._schedule(trial)
                if ev is not None:
                    out.append((ev.cost, b, q, trial))
        out.sort(key=lambda x: x[:3])
        return out

    def _dive(self, routes: list[Route], missing: list[tuple[int, int]]) -> list[Route] | None:
        if not missing:
            ev = self.tm.evaluate(_key(routes))
            return routes if ev is not None and ev.cost < _UNCOVERED else None
        best = None
        for task in missing:
            places = self._places(routes, task)
            if not places:
                return None  # this task fits nowhere: back to the last choice
            if best is None or len(places) < len(best[1]):
                best = (task, places)
                if len(places) == 1:
                    break
        task, places = best
        rest = [x for x in missing if x != task]
        for _, _, _, trial in places:
            found = self._dive(trial, rest)
            if found is not None:
                return found
        return None

    def _append(self, routes: list[Route], v: int, missing: list[tuple[int, int]]) -> list[Route] | None:
        """Vehicles before v done, v's route open: append a missing task to it (cheapest first), or close it."""
        if not missing:
            ev = self.tm.evaluate(_key(routes))
            return routes if ev is not None and ev.cost < _UNCOVERED else None
        if v == self.tm.w:
            return None
        grown = []
        for task in missing:
            rv = routes[v] + [task]
            if self.tm.offsets(v, tuple(rv)) is None:
                continue
            trial = list(routes)
            trial[v] = rv
            ev = self._schedule(trial)
            if ev is not None:
                grown.append((ev.cost, task, trial))
        grown.sort(key=lambda x: x[:2])
        for _, task, trial in grown:
            found = self._append(trial, v, [x for x in missing if x != task])
            if found is not None:
                return found
        return self._append(routes, v + 1, missing)
