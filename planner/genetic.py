"""Genetic algorithm baseline (Shima, Rasmussen, Sparks & Passino 2006): task orders and vehicles evolved together.

The encoding of T. Shima, S. J. Rasmussen, A. G. Sparks, K. M. Passino, "Multiple task assignments for cooperating
uninhabited aerial vehicles using genetic algorithms", Computers & Operations Research 33(11), 2006, written for
this very classify -> attack -> verify problem: a chromosome is a sequence of genes (target, vehicle), one per
planned task; the m-th gene of a target is its m-th planned task, so every order of the genes lists each target's
tasks in precedence order, and each vehicle's path is its genes in chromosome order. All paths are then
subsequences of one order that precedence follows, so their earliest schedule has no cyclic wait: precedence and
separation hold by construction. A gene whose vehicle cannot take the task (an attack already ends its path, it
classified the target it would verify, no arc in the table) passes to the next vehicle that can (repair). Fitness
is the objective (planner.heuristic.Timing), feasibility first: when the paths break the endurance, the genes are
placed again each only where the paths keep a schedule, those that fit nowhere left out, and the chromosome costs
_UNCOVERED per task left out on top (without that grading, on a tight endurance a random population can hold no
fit chromosome and selection has nothing to prefer). Search: POPULATION chromosomes drawn from the seed,
tournament selection of 2, order crossover of the genes (a segment of one parent, the rest in the other's order),
mutation swapping two genes or changing a gene's vehicle, ELITE kept; it stops after PATIENCE generations without
a gain, GENERATIONS in all, or the time limit. When the fittest still leaves tasks out, its paths are completed by
insertion with backtracking (planner.repair). Deterministic for a given seed (no clock in its choices; the time
limit only stops it).
"""

from __future__ import annotations

import math
import time

import numpy as np

from planner.errors import InfeasibleError
from planner.heuristic import _UNCOVERED, Timing, _Deadline, _key
from planner.repair import complete
from planner.vocabulary import Objective, Task

POPULATION = 30
GENERATIONS = 400
PATIENCE = 40
ELITE = 2
CROSSOVER, MUTATION = 0.9, 0.3

Gene = tuple[int, int]  # (target, vehicle)


class _Decoder:
    """Chromosome -> paths (with the vehicle repair) and their cost, memoised."""

    def __init__(self, tm: Timing) -> None:
        self.tm = tm
        self.todo = {j: [k for k in (0, 1, 2) if tm.planned[j, k]] for j in range(tm.n)}
        self.cache: dict[tuple[Gene, ...], tuple[float, tuple]] = {}

    def decode(self, genes: tuple[Gene, ...]) -> tuple[float, tuple]:
        """(cost, paths) of `genes`. Each gene goes to its vehicle or the next one whose route can take the task; when
        the paths then have no schedule (endurance) or a gene fits no route, they are decoded again placing each gene
        only where the paths keep a schedule and leaving out a gene that fits nowhere: such an unfit chromosome
        costs its plan's objective plus _UNCOVERED per task left out (feasibility first: selection prefers fewer
        left out), and its paths are the schedulable part the repair starts from."""
        if genes in self.cache:
            return self.cache[genes]
        out = self._place(genes, timed=False) or self._place(genes, timed=True)
        if len(self.cache) > 100_000:
            self.cache.clear()
        self.cache[genes] = out
        return out

    def _place(self, genes: tuple[Gene, ...], timed: bool) -> tuple[float, tuple] | None:
        tm = self.tm
        paths: list[list[tuple[int, int]]] = [[] for _ in range(tm.w)]
        seen = {j: 0 for j in self.todo}
        for j, v in genes:
            task = (j, self.todo[j][seen[j]])
            seen[j] += 1
            for u in [(v + i) % tm.w for i in range(tm.w)]:
                grown = paths[u] + [task]
                if tm.offsets(u, tuple(grown)) is not None and \
                        (not timed or tm.evaluate(_key(paths[:u] + [grown] + paths[u + 1:])) is not None):
                    paths[u] = grown
                    break
            else:
                if not timed:
                    return None
        ev = tm.evaluate(_key(paths))
        return None if ev is None else (ev.cost, _key(paths))


def _crossover(a: tuple[Gene, ...], b: tuple[Gene, ...], rng: np.random.Generator) -> tuple[Gene, ...]:
    """Order crossover on a multiset of targets: a's genes on [p, q), the others in b's order."""
    size = len(a)
    p, q = sorted(int(x) for x in rng.integers(0, size + 1, size=2))
    need: dict[int, int] = {}
    for j, _ in a[:p] + a[q:]:
        need[j] = need.get(j, 0) + 1
    fill = []
    for j, v in b:
        if need.get(j, 0) > 0:
            need[j] -= 1
            fill.append((j, v))
    return tuple(fill[:p]) + a[p:q] + tuple(fill[p:])


def _mutate(genes: tuple[Gene, ...], w: int, rng: np.random.Generator) -> tuple[Gene, ...]:
    g = list(genes)
    if rng.random() < 0.5 and len(g) > 1:
        p, q = (int(x) for x in rng.choice(len(g), size=2, replace=False))
        g[p], g[q] = g[q], g[p]
    else:
        p = int(rng.integers(len(g)))
        g[p] = (g[p][0], int(rng.integers(w)))
    return tuple(g)


def plan_routes(inst, settings, deadline: float | None):
    """The fittest plan the GA finds from settings.seed; InfeasibleError when no chromosome decodes to a plan."""
    tm = Timing(inst, flight_time=settings.objective == Objective.FLIGHT_TIME)
    dec = _Decoder(tm)
    rng = np.random.default_rng(settings.seed)
    base = [j for j in range(tm.n) for _ in dec.todo[j]]
    stop = math.inf if deadline is None else deadline
    if not base:  # a replanning table with every task done
        return tuple(() for _ in range(tm.w))

    def random_chromosome() -> tuple[Gene, ...]:
        order = rng.permutation(len(base))
        return tuple((base[int(i)], int(rng.integers(tm.w))) for i in order)

    pop = [random_chromosome() for _ in range(POPULATION)]
    fit = [dec.decode(c)[0] for c in pop]
    best = min(range(POPULATION), key=lambda i: fit[i])
    best_c, best_f = pop[best], fit[best]
    idle = 0
    for _ in range(GENERATIONS):
        if idle >= PATIENCE or time.perf_counter() > stop:
            break
        ranked = sorted(range(POPULATION), key=lambda i: fit[i])
        nxt = [pop[i] for i in ranked[:ELITE]]

        def pick() -> tuple[Gene, ...]:
            i, k = (int(x) for x in rng.integers(POPULATION, size=2))
            return pop[i] if fit[i] <= fit[k] else pop[k]

        while len(nxt) < POPULATION:
            a, b = pick(), pick()
            child = _crossover(a, b, rng) if rng.random() < CROSSOVER else a
            if rng.random() < MUTATION:
                child = _mutate(child, tm.w, rng)
            nxt.append(child)
        pop = nxt
        fit = [dec.decode(c)[0] for c in pop]
        gen_best = min(range(POPULATION), key=lambda i: fit[i])
        if fit[gen_best] < best_f - 1e-9 * (1.0 + abs(best_f)):
            best_c, best_f, idle = pop[gen_best], fit[gen_best], 0
        else:
            idle += 1
    paths = dec.decode(best_c)[1]
    if not best_f < _UNCOVERED:
        repaired = complete(tm, [list(p) for p in paths], _Deadline(wall=stop))
        if repaired is None:
            raise InfeasibleError("the genetic planner found no plan: no chromosome decoded to routes with a schedule "
                                  "within the endurance, and the repair's search found no completion")
        paths = repaired
    return tuple(tuple((j, Task(k)) for j, k in p) for p in paths)
