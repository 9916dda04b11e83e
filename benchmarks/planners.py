"""Benchmark: what optimality buys — each planner's objective gap to the MILP's proven bound, its time, its validity.

    python benchmarks/planners.py [--sizes 2x3,3x4,5x8,8x12,10x15] [--seeds 3] [--planners milp,greedy,...]
                                  [--time-limit 60] [--solver cbc]

On the seeded per-vehicle instances of benchmarks/planner.py (same generator), the MILP (`--planner milp`, fast
formulation) runs first: its proven bound (its optimum when it proves one) is the reference of the instance. Each
planner then plans it; printed per size and planner: the median and largest gap (objective - bound) / objective,
the median and largest wall seconds of planner.solve, how many instances it planned with a plan validate_plan
accepts (valid / instances) and on how many it found the proven optimum (within 1e-6). The baselines' own
seconds exclude the MILP's (their `solver.seconds`; the bound is the one shared run). Timing never fails
anything: these are figures, with the load average printed beside them.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner import InfeasibleError, Planner, Problem, Settings, solve, validate_plan  # noqa: E402

_spec = importlib.util.spec_from_file_location("planner_benchmark", ROOT / "benchmarks" / "planner.py")
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
random_table = _bench.random_table

DEFAULT_SIZES = "2x3,3x4,5x8,8x12,10x15"


def run_one(problem: Problem, planner: str, solver: str, limit: float, seed: int):
    """(wall seconds, objective or None, valid, plan's bound or None) of one plan."""
    start = time.perf_counter()
    try:
        plan = solve(problem, Settings(planner=planner, solver=solver, time_limit_s=limit, seed=seed))
    except InfeasibleError:
        return time.perf_counter() - start, None, False, None
    return time.perf_counter() - start, plan.objective, validate_plan(problem, plan) == [], plan.solver.bound


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help="comma-separated n x w, e.g. 2x3,3x4")
    ap.add_argument("--seeds", type=int, default=3, help="random instances per size")
    ap.add_argument("--planners", default=",".join(p.value for p in Planner), help="comma-separated planners")
    ap.add_argument("--time-limit", type=float, default=60.0, help="wall seconds per plan (the whole solve)")
    ap.add_argument("--solver", default="cbc", help="the MILP's solver: cbc, highs, bonmin")
    args = ap.parse_args(argv)
    sizes = [tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",") if s]
    planners = [p for p in args.planners.split(",") if p]
    if "milp" in planners:
        planners.remove("milp")
    planners.insert(0, "milp")  # the reference runs first

    print(f"# planners benchmark: {args.seeds} seeded per-vehicle instances per size (benchmarks/planner.py's), "
          f"time limit {args.time_limit:g} s per plan, MILP solver {args.solver}; cores: {os.cpu_count()}, load "
          f"average {os.getloadavg()[0]:.1f}", flush=True)
    solve(Problem.from_table(random_table(0, 2, 3)), Settings())  # imports and first-call set-up, off the clock
    rows = []
    for n, w in sizes:
        runs: dict[str, list] = {p: [] for p in planners}
        for seed in range(args.seeds):
            problem = Problem.from_table(random_table(seed, n, w))
            ref = None
            for planner in planners:
                secs, obj, valid, bound = run_one(problem, planner, args.solver, args.time_limit, seed)
                if planner == "milp":
                    ref = (obj, bound)  # the MILP's plan and proven bound
                gap = None if obj is None or ref[1] is None else max(0.0, obj - ref[1]) / obj
                optimum = obj is not None and ref[0] is not None and ref[1] is not None and \
                    abs(ref[0] - ref[1]) <= 1e-6 * abs(ref[0]) and obj <= ref[0] * (1 + 1e-6)
                runs[planner].append((secs, obj, valid, gap, optimum))
                print(f"  {n}x{w} seed {seed} {planner}: {secs:.2f} s, J={obj}, valid {valid}, gap "
                      f"{'-' if gap is None else f'{100 * gap:.2f} %'}; load {os.getloadavg()[0]:.1f}",
                      file=sys.stderr, flush=True)
        for planner in planners:
            r = runs[planner]
            gaps = [x[3] for x in r if x[3] is not None]
            secs = [x[0] for x in r]
            rows.append((f"{n}x{w}", planner,
                         "-" if not gaps else f"{100 * statistics.median(gaps):.2f} / {100 * max(gaps):.2f} %",
                         f"{statistics.median(secs):.2f} / {max(secs):.2f}",
                         f"{sum(1 for x in r if x[2])}/{len(r)}", f"{sum(1 for x in r if x[4])}/{len(r)}"))
    print()
    print("| n x w | planner | gap to the MILP's bound, median / max | seconds, median / max | valid plans "
          "| optimum found |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
