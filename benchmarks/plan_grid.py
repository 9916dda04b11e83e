"""Benchmark: planner.solve's wall seconds and statuses over a grid of generated instance sizes (was `avops batch --plan-only`).

    python benchmarks/plan_grid.py [--grid targets=3..6,vehicles=4..10] [--instances 3] [--seed 0]
                                   [--time-limit 60] [--objective makespan] [--solver cbc] [--json]

Per (targets, vehicles) cell, plans `--instances` seeded random per-vehicle fuzzy tables (sites on a 10 km square,
one airspeed per vehicle, 5-15 % spreads) one after another in this process with the default formulation, and
prints the median and max wall seconds and the statuses (optimal / feasible / none / infeasible). An instance's
time limit covers checking its table and solving: the solver gets what the checks left, status `none` when they
took it all. The grid's sizes are within avops' size limits (logs.limits). Timing never fails anything: these
are figures; say the machine's load (printed) next to them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from logs import limits  # noqa: E402
from planner import InfeasibleError, NoPlanInTimeError, Objective, Problem, Settings, Solver, solve  # noqa: E402

TABLE_STREAM = 0x8A7C5  # the generated tables' random stream (the one `avops batch --plan-only` drew)
STATUSES = ("optimal", "feasible", "none", "infeasible")


class GridError(ValueError):
    """A --grid that is not targets=N..M,vehicles=N..M."""


@dataclass(frozen=True)
class Grid:
    """The planner grid: every (targets, vehicles) pair of the two ranges."""

    targets: tuple[int, ...]
    vehicles: tuple[int, ...]

    def cells(self) -> list[tuple[int, int]]:
        return [(n, w) for n in self.targets for w in self.vehicles]


def _parse_range(key: str, text: str) -> tuple[int, ...]:
    m = re.fullmatch(r"\s*(\d+)\s*(?:\.\.\s*(\d+)\s*)?", text)
    if not m:
        raise GridError(f"--grid: {key}: expected N or N..M (integers), found {text!r}")
    lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
    if lo < 1 or hi < lo:
        raise GridError(f"--grid: {key}: expected 1 <= N <= M, found {text!r}")
    limits.check(key, hi, f"--grid: {key}")  # before any cell: its table and MILP grow with targets^2 x vehicles
    return tuple(range(lo, hi + 1))


def parse_grid(text: str) -> Grid:
    """`targets=3..6,vehicles=4..10` (each N or N..M) -> Grid (GridError; LimitError beyond the size limits)."""
    parts: dict[str, tuple[int, ...]] = {}
    for item in re.split(r",(?=\s*[a-z]+\s*=)", text.strip()):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in ("targets", "vehicles"):
            raise GridError(f"--grid: expected targets=N..M,vehicles=N..M, found {item.strip()!r}")
        parts[key] = _parse_range(key, value)
    missing = [k for k in ("targets", "vehicles") if k not in parts]
    if missing:
        raise GridError(f"--grid: expected targets=N..M,vehicles=N..M, found no {' or '.join(missing)} in {text!r}")
    return Grid(parts["targets"], parts["vehicles"])


def generated_table(seed: int, targets: int, vehicles: int) -> dict[str, Any]:
    """A random per-vehicle flight-time table (triangles, seconds) of `targets` x `vehicles`, the same for the same arguments.

    Sites uniform on a 10 km square; each vehicle has its own airspeed (35-60 m/s); a leg's time is its length over
    that speed plus a task-dependent approach, with a triangle spread of 5-15 %; a target's diagonal is the turnaround.
    """
    n, w = targets, vehicles
    rng = np.random.default_rng(np.random.SeedSequence([TABLE_STREAM, seed, n, w]))
    pos = rng.uniform(0.0, 10_000.0, size=(n + w, 2))
    dist_m = np.linalg.norm(pos[:, None, :] - pos[None, :n, :], axis=2)
    speed_m_s = rng.uniform(35.0, 60.0, size=w)
    by_vehicle = []
    for v in range(w):
        mats = {}
        for k, task in enumerate(("classify", "attack", "verify")):
            m = dist_m / speed_m_s[v] + (20.0, 10.0, 30.0)[k]
            for j in range(n):
                m[j, j] = 40.0 + rng.uniform(0.0, 30.0)
            spread = rng.uniform(0.05, 0.15, size=m.shape)
            mats[task] = np.round(np.stack([m * (1 - spread), m, m * (1 + spread)], axis=-1), 2).tolist()
        by_vehicle.append(mats)
    return {"targets": n, "vehicles": w, "separation": 5.0, "task_weight": 0.1, "by_vehicle": by_vehicle}


def time_cell(targets: int, vehicles: int, seeds: Sequence[int], settings: dict[str, Any]) -> dict[str, Any]:
    """One grid cell: plan each seed's generated instance with planner.solve; wall seconds, statuses, objectives.

    An instance's time limit (settings["time_limit_s"]) covers checking its table and solving: the solver gets what
    the checks left, and none when they used it all (status "none", as when the limit strikes before any plan)."""
    limit_s = settings.get("time_limit_s")
    seconds, statuses, objectives = [], [], []
    for seed in seeds:
        table = generated_table(seed, targets, vehicles)
        start = time.perf_counter()
        problem = Problem.from_table(table, source=f"generated {targets}x{vehicles} seed {seed}")
        left_s = None if limit_s is None else limit_s - (time.perf_counter() - start)
        try:
            if left_s is not None and left_s <= 0:
                raise NoPlanInTimeError(f"checking the table took the whole time limit of {limit_s} s")
            plan = solve(problem, Settings(**{**settings, **({} if left_s is None else {"time_limit_s": left_s})}))
            status, objective = plan.status.value, plan.objective
        except NoPlanInTimeError:
            status, objective = "none", None  # the time limit struck before any plan
        except InfeasibleError:
            status, objective = "infeasible", None
        seconds.append(time.perf_counter() - start)
        statuses.append(status)
        objectives.append(objective)
    return {"targets": targets, "vehicles": vehicles, "seeds": list(seeds), "seconds": seconds, "statuses": statuses,
            "objectives": objectives, "median_s": statistics.median(seconds), "max_s": max(seconds)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="targets=3..6,vehicles=4..10", help="targets=N..M,vehicles=N..M")
    ap.add_argument("--instances", type=int, default=3, help="generated instances per cell (seeds S .. S+N-1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per instance (checks and solve)")
    ap.add_argument("--objective", choices=[o.value for o in Objective], default=Objective.MAKESPAN.value)
    ap.add_argument("--solver", choices=[s.value for s in Solver], default=Solver.CBC.value)
    ap.add_argument("--json", action="store_true", help="print the cells as JSON")
    args = ap.parse_args(argv)
    try:
        grid = parse_grid(args.grid)
    except (GridError, limits.LimitError) as exc:
        ap.error(str(exc))
    if args.instances < 1 or not args.time_limit > 0:
        ap.error("--instances: expected >= 1; --time-limit: expected seconds > 0")
    settings = {"objective": args.objective, "solver": args.solver, "time_limit_s": args.time_limit}
    seeds = list(range(args.seed, args.seed + args.instances))
    load = os.getloadavg()[0]
    cells = []
    if not args.json:
        print(f"planner grid {args.grid}, {args.instances} instances per cell, {settings} (load {load:.2f} at start)")
        print(f"{'targets':>7} {'vehicles':>8} {'median s':>9} {'max s':>8}  statuses")
    for n, w in grid.cells():
        cell = time_cell(n, w, seeds, settings)
        cells.append(cell)
        if not args.json:
            st = cell["statuses"]
            counts = ", ".join(f"{k} {st.count(k)}" for k in STATUSES if st.count(k))
            print(f"{n:>7} {w:>8} {cell['median_s']:>9.3f} {cell['max_s']:>8.3f}  {counts}", flush=True)
    if args.json:
        print(json.dumps({"settings": settings, "seeds": seeds, "cells": cells, "load": load}, indent=2))
    else:
        print(f"load {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
