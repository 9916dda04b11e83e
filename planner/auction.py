"""Auction baseline: the consensus-based bundle algorithm (CBBA, Choi, Brunet & How 2009) extended with precedence.

CBBA (H.-L. Choi, L. Brunet, J. P. How, "Consensus-based decentralized auctions for robust task allocation", IEEE
Transactions on Robotics 25(4), 2009) alternates two phases over synchronous rounds. Bundle construction: each
vehicle, from the winners known after the last consensus, adds tasks to its bundle one at a time, each at the
position of its path where its marginal score is best, as long as that bid beats the task's current winning bid
(ties to the lower vehicle number). Consensus: every task goes to its highest bidder; a vehicle outbid on a task
drops it and every task it added after it (their scores assumed it). The network here is fully connected (every
vehicle hears every bid each round), under which CBBA converges in at most one round per task when scores have
diminishing marginal gain. A vehicle's score is its own: minus the sum of its tasks' times (makespan objective,
the time-discounted reward of CBBA's papers with a linear discount), or minus its flight time (flight-time
objective), never the fleet's objective: it is the decentralised baseline.

Precedence and separation (classify -> attack -> verify of a target, each `separation` after the previous, by
different vehicles except a vehicle's own classify -> attack turnaround) enter as the literature on coupled
constraints has them (A. K. Whitten, H.-L. Choi, L. B. Johnson, J. P. How, "Decentralized task allocation with
coupled constraints in complex missions", ACC 2011): (1) a task is open for bidding only once its predecessor has
a winner (or is done), and a winner that loses a task loses its successors with it; (2) every bid is timed by the
earliest schedule of all winners' paths with the bid's task inserted (the times each winner announces), so a bid
that would break precedence, separation or endurance, or make the paths' order cyclic, is never placed. Bids are
warped to be non-increasing along a bundle (L. B. Johnson, H.-L. Choi, S. S. Ponda, J. P. How, "Allowing
non-submodular score functions in distributed task allocation", IEEE CDC 2012): routing scores lack CBBA's
diminishing marginal gains, and without the warp two vehicles can outbid each other forever. avops adds two rules
of its own: (3) a bid is placed only if the tasks nobody holds can still all be added to the paths with a schedule
after it (a bounded depth-first lookahead, the target's later tasks first; without it a vehicle takes the attack
that leaves the verification to nobody but the classifier: 30 of the 152 feasible brute-force instances of
tests/test_planner_fast.py unplanned, 5 with it); (4) when a round's bids, placed at once, together admit no schedule, the round's weakest new winning
bids are dropped until they do. The plan is the converged paths at their earliest schedule: precedence and
separation hold by construction, and validate_plan checks them. When CBBA converges with tasks nobody could bid on
(the lookahead's budget ran out, or the bids' order closed every way), the converged paths are completed by
insertion with backtracking (planner.repair), first keeping every winner, then releasing the incomplete targets'
tasks: the auction's repair, a centralised step after the decentralised one. The vehicle rules (an attack ends the route; a
target entered once, but for the turnaround; the verifier is neither classifier nor attacker) are each path's own
(planner.heuristic.Timing). Deterministic: no random choice, ties to the lower vehicle number.
"""

from __future__ import annotations

import math
import time

from planner.errors import InfeasibleError, NoPlanInTimeError
from planner.heuristic import _UNCOVERED, Timing, _Deadline, _key
from planner.repair import complete
from planner.vocabulary import Objective, Task

Path = list[tuple[int, int]]
# A bid must beat the winning one by this (relative) to take the task: rounding never makes two vehicles trade.
EPS = 1e-9
# Schedules the lookahead of one bid may try (then the bid stands unproven).
LOOKAHEAD = 300


class _Auction:
    """The state of one CBBA run: paths (visit order), bundles (order added) and winning bids per task."""

    def __init__(self, inst, flight_time: bool, deadline: float | None) -> None:
        self.tm = Timing(inst, flight_time=flight_time)
        self.flight_time = flight_time
        self.deadline = math.inf if deadline is None else deadline
        tm = self.tm
        self.tasks = [(j, k) for j in range(tm.n) for k in (0, 1, 2) if tm.planned[j, k]]
        self.paths: list[Path] = [[] for _ in range(tm.w)]
        self.bundles: list[Path] = [[] for _ in range(tm.w)]
        self.win: dict[tuple[int, int], tuple[float, int]] = {}  # task -> (bid, vehicle)
        self.rounds = 0
        self.built: dict[int, Path] = {}
        # CBBA's bundle length L_t: twice a fair share, so the fleet holds every task twice over
        self.bundle_max = max(3, math.ceil(2 * len(self.tasks) / tm.w))

    # ---- scores --------------------------------------------------------------------------------

    def score(self, v: int, routes: list[Path]) -> float | None:
        """Vehicle v's own score with `routes` flown at their earliest schedule (None: no schedule)."""
        ev = self.tm.evaluate(_key(routes))
        if ev is None:
            return None
        path = routes[v]
        if not path:
            return 0.0
        off = self.tm.offsets(v, tuple(path))
        total = float(off[:, self.tm.mean].sum()) + len(path) * ev.delays[v]
        if self.flight_time:
            return -(float(off[-1, self.tm.mean]) + 1e-6 * total)
        return -total

    def open(self, task: tuple[int, int], mine: Path) -> bool:
        """A task is open for bidding once its predecessor is done, won by someone or in the bidder's own path."""
        j, k = task
        if k == 0 or not self.tm.planned[j, k - 1]:
            return True
        pred = (j, k - 1)
        return pred in self.win or pred in mine

    def best_bid(self, v: int, mine: Path, others: list[Path], cap: float) -> tuple[float, tuple[int, int], int] | None:
        """Vehicle v's best (bid, task, position) over the tasks it can take from their winners, or None. The bid
        is the marginal score warped down to `cap`, the last bid of v's bundle (a task on the way to another gains
        from it: routing scores lack diminishing marginal gains)."""
        tm = self.tm
        routes = list(others)
        routes[v] = mine
        base = self.score(v, routes)
        if base is None:
            return None
        bids = []
        for task in self.tasks:
            if task in mine or not self.open(task, mine):
                continue
            holder = self.win.get(task)
            trial = list(routes)
            if holder is not None and holder[1] != v:
                lost = [x for x in others[holder[1]] if x != task]
                if tm.offsets(holder[1], tuple(lost)) is None:
                    continue
                trial[holder[1]] = lost
            for q in range(len(mine) + 1):
                cand = mine[:q] + [task] + mine[q:]
                if tm.offsets(v, tuple(cand)) is None:
                    continue
                trial[v] = cand
                s = self.score(v, trial)
                if s is None:
                    continue
                gain = s - base
                bid = min(gain, cap)
                if holder is None or _beats(bid, v, holder):
                    bids.append((gain, bid, task, q, list(trial)))
        # The best gain whose target's later tasks stay possible (ties: the first task, the first position).
        bids.sort(key=lambda b: -b[0])
        for _, bid, task, q, trial in bids:
            if self.later_possible(task, trial):
                return bid, task, q
        return None

    def later_possible(self, task: tuple[int, int], routes: list[Path]) -> bool:
        """After `task` is placed as in `routes`, every task nobody holds (the target's later ones first) can still
        be added to vehicles' paths with a schedule: a depth-first search over their placements, of at most
        LOOKAHEAD schedules (then the bid stands). The lookahead keeps a bid from leaving, say, the verification
        to nobody but the classifier or the attacker, or from closing the only order the rest could be flown in."""
        j, k = task
        held = {x for r in routes for x in r}
        rest = [x for x in self.tasks if x not in held and x not in self.win]
        rest.sort(key=lambda x: (x[0] != j, x))
        self._budget = LOOKAHEAD
        return self._placeable(rest, list(routes))

    def _placeable(self, tasks: list[tuple[int, int]], routes: list[Path]) -> bool:
        if not tasks or self._budget <= 0:
            return True
        head, rest = tasks[0], tasks[1:]
        for u in range(self.tm.w):
            for q in range(len(routes[u]) + 1):
                cand = routes[u][:q] + [head] + routes[u][q:]
                if self.tm.offsets(u, tuple(cand)) is None:
                    continue
                trial = list(routes)
                trial[u] = cand
                self._budget -= 1
                if self.tm.evaluate(_key(trial)) is not None and self._placeable(rest, trial):
                    return True
                if self._budget <= 0:
                    return True
        return False

    # ---- the two phases ------------------------------------------------------------------------

    def build_bundles(self) -> dict[int, list[tuple[tuple[int, int], float]]]:
        """Phase 1: each vehicle, from the last consensus, adds its best bids one by one; returns its new bids."""
        snapshot = [list(p) for p in self.paths]
        self.built = {}  # vehicle -> its path with its new bids, where it placed them
        claims: dict[int, list[tuple[tuple[int, int], float]]] = {}
        for v in range(self.tm.w):
            mine = list(snapshot[v])
            new: list[tuple[tuple[int, int], float]] = []
            cap = min((self.win[t][0] for t in self.bundles[v]), default=math.inf)
            while len(mine) < self.bundle_max and time.perf_counter() < self.deadline:
                found = self.best_bid(v, mine, snapshot, cap)
                if found is None:
                    break
                bid, task, q = found
                cap = bid
                mine = mine[:q] + [task] + mine[q:]
                new.append((task, bid))
            if new:
                claims[v] = new
                self.built[v] = mine
        return claims

    def consensus(self, claims: dict[int, list[tuple[tuple[int, int], float]]]) -> bool:
        """Phase 2: the highest bid wins each task; the outbid drop the task and what they added after it; tasks
        whose predecessor lost its winner are dropped; a round that admits no schedule loses its weakest new bids.
        Returns whether anything changed."""
        before = (tuple(map(tuple, self.paths)), dict(self.win))
        added: dict[tuple[int, int], tuple[float, int]] = {}
        for v, new in claims.items():
            for task, bid in new:
                holder = self.win.get(task)
                if holder is None or _beats(bid, v, holder):
                    self.win[task] = (bid, v)
                    added[task] = (bid, v)
        # Rebuild every bundle from its owner's path and claims, in the order the tasks were added.
        for v in range(self.tm.w):
            self.bundles[v] = self.bundles[v] + [t for t, _ in claims.get(v, [])]
            self.paths[v] = self.built.get(v, self.paths[v])
        self._release_lost()
        while self.tm.evaluate(_key(self.paths)) is None:
            weakest = min((t for t in added if self.win.get(t, (None, -1))[1] == added[t][1]),
                          key=lambda t: (added[t][0], t), default=None)
            if weakest is None:  # only the earlier rounds' bids are left: the weakest of all goes
                weakest = min(self.win, key=lambda t: (self.win[t][0], t))
            del self.win[weakest]
            added.pop(weakest, None)
            self._release_lost()
        return (tuple(map(tuple, self.paths)), self.win) != before

    def _release_lost(self) -> None:
        """Until stable: a vehicle keeps the prefix of its bundle it still wins (whose predecessors have winners)."""
        changed = True
        while changed:
            changed = False
            for v in range(self.tm.w):
                keep: list[tuple[int, int]] = []
                for task in self.bundles[v]:
                    won = self.win.get(task, (None, -1))[1] == v
                    j, k = task
                    pred_ok = k == 0 or not self.tm.planned[j, k - 1] or (j, k - 1) in self.win
                    if not (won and pred_ok):
                        break
                    keep.append(task)
                dropped = self.bundles[v][len(keep):]
                if dropped:
                    changed = True
                    for task in dropped:
                        if self.win.get(task, (None, -1))[1] == v:
                            del self.win[task]
                    self.bundles[v] = keep
                    path = [x for x in self.paths[v] if x in keep]
                    # A shorter path may break its own rules (an arc not in the table); the bundle goes then.
                    while path and self.tm.offsets(v, tuple(path)) is None:
                        last = self.bundles[v].pop()
                        self.win.pop(last, None)
                        path = [x for x in path if x != last]
                    self.paths[v] = path

    def run(self, max_rounds: int) -> list[Path]:
        for self.rounds in range(1, max_rounds + 1):
            if time.perf_counter() > self.deadline:
                break
            claims = self.build_bundles()
            if not self.consensus(claims) and not claims:
                break
        return self.paths


def _beats(bid: float, v: int, holder: tuple[float, int]) -> bool:
    """CBBA's rule: a higher bid wins, a tie goes to the lower vehicle number."""
    other, u = holder
    if bid > other + EPS * (1 + abs(other)):
        return True
    return abs(bid - other) <= EPS * (1 + abs(other)) and v < u


def plan_routes(inst, settings, deadline: float | None):
    """The converged CBBA assignment, completed by planner.repair when it leaves tasks with no vehicle able to bid on
    them; InfeasibleError when the repair finds no completion either."""
    auction = _Auction(inst, settings.objective == Objective.FLIGHT_TIME, deadline)
    paths = auction.run(max_rounds=4 * len(auction.tasks) + 10)
    ev = auction.tm.evaluate(_key(paths))
    left = [t for t in auction.tasks if t not in auction.win]
    if ev is None or ev.cost >= _UNCOVERED or left:
        repaired = complete(auction.tm, [list(p) for p in paths], _Deadline(wall=auction.deadline))
        if repaired is not None:
            paths, left = repaired, []
            ev = auction.tm.evaluate(_key(paths))
    if ev is None or ev.cost >= _UNCOVERED or left:
        if time.perf_counter() > auction.deadline:
            raise NoPlanInTimeError(f"the auction found no plan within the time limit ({auction.rounds} rounds, "
                                  f"{len(left)} of {len(auction.tasks)} tasks still unassigned)")
        what = ", ".join(f"{Task(k).label} {j + 1}" for j, k in left[:3]) + (" ..." if len(left) > 3 else "")
        raise InfeasibleError(f"the auction found no plan: after {auction.rounds} rounds no vehicle could bid on "
                              f"{what or 'a task'}, and the repair's search found no completion")
    return tuple(tuple((j, Task(k)) for j, k in p) for p in paths)
