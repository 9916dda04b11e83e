"""Benchmark: solve seconds and status of every formulation and solver on seeded random per-vehicle instances.

    python benchmarks/planner.py [--sizes 2x3,3x4,4x5,4x6,5x7,5x8] [--seeds 5] [--solvers cbc,highs]
                                 [--formulations paper,...] [--time-limit 30] [--gap G] [--no-rss]
                                 [--generated 0-39]

`--generated` takes instead the flight-time tables `avops run` plans for the scenarios `avops scenario generate`
writes for those seeds (model times; targets in one area and vehicles around it, so legs between targets are short
and long routes cheap, unlike the random instances), grouped by their number of targets.

Prints, per size n x w, the median and max wall seconds of `planner.solve` (the whole solve: heuristic, model,
bound, solver, schedule; the time limit bounds all of it), the median CPU seconds of this process and its solver
children (one thread each: less sensitive to a shared machine), the statuses (opt = proven optimal, feas = stopped by the
time limit or the gap with its proven gap, none = no plan in time) and the largest proven gap for each
formulation/solver side by side, the ratio of each formulation's median to the paper's (same solver), and the
peak RSS of one `avops plan` subprocess at the largest size. Timing never fails anything: these are figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner import FORMULATIONS, InfeasibleError, Problem, Settings, solve  # noqa: E402

DEFAULT_SIZES = "2x3,3x4,4x5,4x6,5x7,5x8"


def random_table(seed: int, n: int, w: int) -> dict:
    """Per-vehicle, per-task times: a vehicle's speed factor times task-dependent distances, with noise."""
    rng = np.random.default_rng(seed * 1000 + n * 10 + w)
    pos = rng.uniform(0, 10, size=(n + w, 2))
    dist = np.linalg.norm(pos[:, None, :] - pos[None, :n, :], axis=2)
    speed = rng.uniform(0.8, 1.25, size=w)
    by_vehicle = []
    for v in range(w):
        mats = {}
        for k, task in enumerate(("classify", "attack", "verify")):
            extra = (0.3, 0.1, 0.4)[k]
            m = dist / speed[v] + extra + rng.uniform(0, 0.3, size=dist.shape)
            for j in range(n):
                m[j, j] = 0.5 + rng.uniform(0, 0.5)  # the turnaround (used by attack only)
            mats[task] = np.round(m, 3).tolist()
        by_vehicle.append(mats)
    return {"targets": n, "vehicles": w, "separation": 0.5, "task_weight": 0.05, "by_vehicle": by_vehicle}


def run_one(problem: Problem, formulation: str, solver: str, limit: float,
            gap: float | None = None) -> tuple[float, str, float | None, float, float | None, float | None]:
    """Wall seconds, status, objective, CPU seconds (this process's and its solver children's), proven gap and
    bound of one solve."""
    start, cpu = time.perf_counter(), _cpu_s()
    try:
        plan = solve(problem, Settings(solver=solver, formulation=formulation, time_limit_s=limit, gap=gap))
        status, objective = ("opt" if plan.status.value == "optimal" else "feas"), plan.objective
        proven, bound = plan.solver.gap, plan.solver.bound
    except InfeasibleError:
        status, objective, proven, bound = "none", None, None, None
    return time.perf_counter() - start, status, objective, _cpu_s() - cpu, proven, bound


def _cpu_s() -> float:
    """CPU seconds of this process and of its children waited for (CBC with a start runs in a forked child)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def generated_table(seed: int) -> Problem:
    """The flight-time table `avops run` plans for the scenario `avops scenario generate --seed SEED` writes."""
    from mission.scenario import flight_time_table, parse_scenario  # noqa: PLC0415 (only this option needs dynamics)
    from mission.scenario_gen import generate_scenario  # noqa: PLC0415

    sc = parse_scenario(generate_scenario(seed))
    return flight_time_table(sc, method=sc.environment.method.value, seed=sc.environment.seed)


def _seeds(text: str) -> list[int]:
    """0-39 or 3,5,11 (or both, comma-separated)."""
    out: list[int] = []
    for part in (p for p in text.split(",") if p):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def peak_rss_mb(table: dict, solver: str, formulation: str, limit: float) -> float:
    """Peak resident set size of one `avops plan` process: the largest of this script's children (which also
    counts the forked CBC children of that process and of this one)."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(table, f)
    try:
        subprocess.run([sys.executable, "-m", "mission", "plan", f.name, "--solver", solver, "--formulation",
                        formulation, "--time-limit", str(limit), "--json"], capture_output=True, check=False,
                       cwd=ROOT)
    finally:
        os.unlink(f.name)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help="comma-separated n x w, e.g. 2x3,3x4")
    ap.add_argument("--seeds", type=int, default=5, help="random instances per size")
    ap.add_argument("--solvers", default="cbc,highs", help="comma-separated: cbc, highs, bonmin")
    ap.add_argument("--formulations", default=",".join(FORMULATIONS), help="comma-separated formulation names")
    ap.add_argument("--time-limit", type=float, default=30.0, help="wall seconds per solve (the whole solve)")
    ap.add_argument("--gap", type=float, default=None, help="stop each solve once its proven gap is at most this")
    ap.add_argument("--no-rss", action="store_true", help="skip the peak-RSS subprocess")
    ap.add_argument("--generated", default=None, metavar="SEEDS",
                    help="the tables of generated scenarios of these seeds (0-39, 3,5,11) instead of random instances")
    args = ap.parse_args(argv)
    # (label, instances, their names): a size of random instances, or the generated tables of one target count
    groups: list[tuple[str, list[Problem], list[str]]] = []
    if args.generated:
        by_n: dict[int, list[tuple[int, Problem]]] = {}
        for seed in _seeds(args.generated):
            table = generated_table(seed)
            by_n.setdefault(table.n_targets, []).append((seed, table))
        for n, items in sorted(by_n.items()):
            ws = [t.n_vehicles for _, t in items]
            span = f"{min(ws)}" if min(ws) == max(ws) else f"{min(ws)}-{max(ws)}"
            groups.append((f"gen {n}x{span}", [t for _, t in items], [f"gen seed {s}" for s, _ in items]))
    else:
        for n, w in (tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",") if s):
            groups.append((f"{n}x{w}", [Problem.from_table(random_table(seed, n, w)) for seed in range(args.seeds)],
                           [f"seed {seed}" for seed in range(args.seeds)]))
    solvers = [s for s in args.solvers.split(",") if s]
    forms = [f for f in args.formulations.split(",") if f]
    combos = [(f, s) for f in forms for s in solvers]

    what = (f"the tables of generated scenarios {args.generated}" if args.generated else
            f"{args.seeds} seeded per-vehicle instances per size")
    print(f"# planner benchmark: {what}, time limit "
          f"{args.time_limit:g} s per solve{'' if args.gap is None else f', gap {args.gap:g}'}, wall seconds of "
          f"planner.solve; cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}", flush=True)
    results: dict[tuple[str, str, str], list[tuple[float, str, float | None, float | None, float | None, float | None]]] = {}
    for label, problems, names in groups:
        for f, s in combos:
            runs = []
            for name, p in zip(names, problems):
                runs.append(run_one(p, f, s, args.time_limit, args.gap))
                r = runs[-1]
                gap = "-" if r[4] is None else f"{100 * r[4]:.2f} %"
                print(f"  {label} {f}/{s} {name} ({p.n_targets}x{p.n_vehicles}): {r[0]:.2f} s wall, {r[3]:.2f} s cpu, {r[1]} J={r[2]} "
                      f"bound={r[5]} gap {gap}; load average {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
            results[(label, f, s)] = runs

    header = ["n x w"] + [f"{f}/{s}" for f, s in combos]
    print()
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for label, _, _ in groups:
        cells = [label]
        for f, s in combos:
            runs = results[(label, f, s)]
            secs = [r[0] for r in runs]
            cpus = [r[3] for r in runs]
            counts = {k: sum(1 for r in runs if r[1] == k) for k in ("opt", "feas", "none")}
            status = " ".join(f"{v} {k}" for k, v in counts.items() if v)
            gaps = [r[4] for r in runs if r[4] is not None]
            worst = f", gap <= {100 * max(gaps):.2f} %" if gaps and max(gaps) > 0 else ""
            cells.append(f"{statistics.median(secs):.2f} / {max(secs):.2f} s, cpu {statistics.median(cpus):.2f} "
                         f"({status}{worst})")
        print("| " + " | ".join(cells) + " |")
    others = [f for f in forms if f != "paper"]
    if "paper" in forms and others:
        print()
        print("median seconds relative to paper (same solver; < 1 is faster):")
        for label, _, _ in groups:
            parts = []
            for f in others:
                for s in solvers:
                    base = statistics.median(r[0] for r in results[(label, "paper", s)])
                    mine = statistics.median(r[0] for r in results[(label, f, s)])
                    parts.append(f"{f}/{s} {mine / base:.2f}")
            print(f"  {label}: " + ", ".join(parts))
    if not args.no_rss:
        label, problems, names = groups[-1]
        f, s = combos[-1]
        rss = peak_rss_mb(problems[0].to_table(), s, f, args.time_limit)
        print()
        print(f"peak RSS of `avops plan` ({label} {names[0]}, {f}/{s}, limit {args.time_limit:g} s): {rss:.0f} MB")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
