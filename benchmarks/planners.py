"""Benchmark: what optimality buys — each planner's objective gap to the MILP's proven bound, its time, its validity.

    python benchmarks/planners.py [--sizes 2x3,3x4,5x8,8x12,10x15] [--seeds 3] [--planners milp,greedy,...]
                                  [--time-limit 60] [--solver cbc] [--endurance-factor F]
    python benchmarks/planners.py --executed 10 [--first-seed 0] [--speedup 20] [--planners ...]

On the seeded per-vehicle instances of benchmarks/planner.py (same generator), the MILP (`--planner milp`, fast
formulation) runs first: its proven bound (its optimum when it proves one) is the reference of the instance. Each
planner then plans it; printed per size and planner: the median and largest gap (objective - bound) / objective,
the median and largest wall seconds of planner.solve, how many instances it planned with a plan validate_plan
accepts (valid / instances), on how many it found the proven optimum (within 1e-6) and on how many its own
construction left tasks out that its repair (planner.repair) then placed. `--endurance-factor F` gives each
instance a common endurance, F times the makespan of the MILP's plan without one (solved first, off the clock):
the tight endurances where the baselines' constructions leave tasks out. The baselines' own
seconds exclude the MILP's (their `solver.seconds`; the bound is the one shared run). Timing never fails
anything: these are figures, with the load average printed beside them.

`--executed N` measures the executed effect instead: generated scenarios seeds first-seed .. first-seed + N - 1
(`avops scenario generate --seed S`), each flown by `avops run S.toml --speedup 20 --json` once per planner (the
scenario's `[planner] planner` set to it; runs one at a time, in their own process). Printed per seed and planner:
the makespan the report gives as planned and as executed (mission seconds; with replans, the last task's), tasks
executed / planned, the exit code (a failed run's reason after the tables); then per planner the median and
largest executed makespan relative to the MILP's run of the same seed, and the share of executed tasks inside
their window and height.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import signal
import statistics
import subprocess
import sys
import tempfile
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
RUN_TIMEOUT_S = 900.0  # wall seconds: an `avops run` this long is stuck (killed whole, counted as exit -1)


class _Repairs(logging.Handler):
    """Counts planner.repair's completions (its 'placed' records)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += "placed" in record.getMessage()


REPAIRS = _Repairs()
logging.getLogger("planner.repair").addHandler(REPAIRS)
logging.getLogger("planner.repair").setLevel(logging.INFO)


def run_one(problem: Problem, planner: str, solver: str, limit: float, seed: int):
    """(wall seconds, objective or None, valid, plan's bound or None, repaired) of one plan."""
    start = time.perf_counter()
    before = REPAIRS.count
    try:
        plan = solve(problem, Settings(planner=planner, solver=solver, time_limit_s=limit, seed=seed))
    except InfeasibleError:
        return time.perf_counter() - start, None, False, None, False
    return (time.perf_counter() - start, plan.objective, validate_plan(problem, plan) == [], plan.solver.bound,
            REPAIRS.count > before)


def run_scenario(text: str, planner: str, workdir: Path, speedup: float) -> tuple[int, dict, float]:
    """(exit code, report JSON or {}, wall seconds) of `avops run` on scenario `text` planned by `planner`."""
    assert '\nplanner = "milp"\n' in text  # the generator writes the key: set it to `planner`
    path = workdir / f"{planner}.toml"
    path.write_text(text.replace('\nplanner = "milp"\n', f'\nplanner = "{planner}"\n', 1))
    cmd = [sys.executable, "-m", "mission", "run", str(path), "--out", str(workdir / f"{planner}.mcap"),
           "--speedup", repr(speedup), "--json"]
    start = time.perf_counter()
    # its own session, killed whole on a time-out (its vehicles watch it and exit when it dies)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        code = -1
    wall = time.perf_counter() - start
    try:
        report = json.loads(stdout[stdout.index("{"):])
    except ValueError:
        report = {}
    if code != 0:  # why, from avops run's last line (e.g. "InfeasibleError: the auction found no plan: ...")
        lines = [line for line in stderr.splitlines() if line.strip()]
        report["reason"] = lines[-1].strip() if lines else "no output"
    return code, report, wall


def executed(seeds: range, planners: list[str], speedup: float) -> None:
    """The executed effect: each planner's `avops run` of generated scenarios, one run at a time."""
    from mission.scenario_gen import generate_scenario  # noqa: PLC0415

    print(f"# planners benchmark, executed: avops run of generated seeds {seeds.start}-{seeds.stop - 1} with each "
          f"of {', '.join(planners)}; speedup {speedup:g}, one run at a time; cores: {os.cpu_count()}, load average "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    rows, ratios, failures = [], {p: [] for p in planners}, []
    inside = {p: [0, 0] for p in planners}  # tasks inside window and height, tasks judged
    with tempfile.TemporaryDirectory(prefix="avops-planners-") as tmp:
        for seed in seeds:
            text = generate_scenario(seed)
            head = text.splitlines()[1].lstrip("# ")
            workdir = Path(tmp) / f"gen-{seed}"
            workdir.mkdir()
            ref = None
            for planner in planners:
                code, report, wall = run_scenario(text, planner, workdir, speedup)
                s = report.get("summary", {})
                done, made = s.get("makespan_executed_s"), s.get("makespan_planned_s")
                if planner == "milp":
                    ref = done
                if done is not None and ref:
                    ratios[planner].append(done / ref)
                for t in report.get("tasks", []):
                    if t.get("inside_window") is not None and t.get("inside_height") is not None:
                        inside[planner][0] += bool(t["inside_window"] and t["inside_height"])
                        inside[planner][1] += 1
                fmt = (lambda x: "-" if x is None else f"{x:.1f}")
                rows.append((str(seed), head, planner, fmt(made), fmt(done),
                             f"{s.get('tasks_executed', '-')}/{s.get('tasks_planned', '-')}", str(s.get("replans", "-")),
                             str(code)))
                if code != 0:
                    failures.append(f"seed {seed} {planner}: exit {code}: {report['reason']}")
                print(f"  seed {seed} {planner}: exit {code}, makespan planned {fmt(made)} s, executed {fmt(done)} s, "
                      f"{wall:.0f} s wall; load {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
    print()
    print("| seed | scenario | planner | makespan planned, s | makespan executed, s | tasks executed | replans | exit |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print()
    print("| planner | executed makespan / the MILP's, median / max | runs compared | inside window and height |")
    print("|---|---|---|---|")
    for planner in planners:
        r, (good, judged) = ratios[planner], inside[planner]
        print(f"| {planner} | " + ("-" if not r else f"{statistics.median(r):.3f} / {max(r):.3f}")
              + f" | {len(r)}/{len(seeds)} | " + ("-" if not judged else f"{100 * good / judged:.1f} % of {judged}")
              + " |")
    for line in failures:
        print(line)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help="comma-separated n x w, e.g. 2x3,3x4")
    ap.add_argument("--seeds", type=int, default=3, help="random instances per size")
    ap.add_argument("--planners", default=",".join(p.value for p in Planner), help="comma-separated planners")
    ap.add_argument("--time-limit", type=float, default=60.0, help="wall seconds per plan (the whole solve)")
    ap.add_argument("--solver", default="cbc", help="the MILP's solver: cbc, highs, bonmin")
    ap.add_argument("--endurance-factor", type=float, default=None, metavar="F",
                    help="a common endurance: F x the makespan of the MILP's plan without one")
    ap.add_argument("--executed", type=int, default=0, metavar="N",
                    help="instead: avops run of N generated scenarios with each planner (executed makespans)")
    ap.add_argument("--first-seed", type=int, default=0, help="--executed: the first generated seed")
    ap.add_argument("--speedup", type=float, default=20.0, help="--executed: avops run's --speedup")
    args = ap.parse_args(argv)
    sizes = [tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",") if s]
    planners = [p for p in args.planners.split(",") if p]
    if "milp" in planners:
        planners.remove("milp")
    planners.insert(0, "milp")  # the reference runs first
    if args.executed:
        executed(range(args.first_seed, args.first_seed + args.executed), planners, args.speedup)
        return

    print(f"# planners benchmark: {args.seeds} seeded per-vehicle instances per size (benchmarks/planner.py's), "
          f"time limit {args.time_limit:g} s per plan, MILP solver {args.solver}"
          + ("" if args.endurance_factor is None else f", endurance {args.endurance_factor:g} x the MILP's makespan "
             "without one") + f"; cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}", flush=True)
    solve(Problem.from_table(random_table(0, 2, 3)), Settings())  # imports and first-call set-up, off the clock
    rows = []
    for n, w in sizes:
        runs: dict[str, list] = {p: [] for p in planners}
        for seed in range(args.seeds):
            table = random_table(seed, n, w)
            if args.endurance_factor is not None:
                free = solve(Problem.from_table(table), Settings(solver=args.solver, time_limit_s=args.time_limit))
                table = dict(table, endurance=round(args.endurance_factor * free.makespan, 2))
            problem = Problem.from_table(table)
            ref = None
            for planner in planners:
                secs, obj, valid, bound, repaired = run_one(problem, planner, args.solver, args.time_limit, seed)
                if planner == "milp":
                    ref = (obj, bound)  # the MILP's plan and proven bound
                gap = None if obj is None or ref[1] is None else max(0.0, obj - ref[1]) / obj
                optimum = obj is not None and ref[0] is not None and ref[1] is not None and \
                    abs(ref[0] - ref[1]) <= 1e-6 * abs(ref[0]) and obj <= ref[0] * (1 + 1e-6)
                runs[planner].append((secs, obj, valid, gap, optimum, repaired))
                print(f"  {n}x{w} seed {seed} {planner}: {secs:.2f} s, J={obj}, valid {valid}, gap "
                      f"{'-' if gap is None else f'{100 * gap:.2f} %'}{', repaired' if repaired else ''}; load "
                      f"{os.getloadavg()[0]:.1f}",
                      file=sys.stderr, flush=True)
        for planner in planners:
            r = runs[planner]
            gaps = [x[3] for x in r if x[3] is not None]
            secs = [x[0] for x in r]
            rows.append((f"{n}x{w}", planner,
                         "-" if not gaps else f"{100 * statistics.median(gaps):.2f} / {100 * max(gaps):.2f} %",
                         f"{statistics.median(secs):.2f} / {max(secs):.2f}",
                         f"{sum(1 for x in r if x[2])}/{len(r)}", f"{sum(1 for x in r if x[4])}/{len(r)}",
                         "-" if planner == "milp" else f"{sum(1 for x in r if x[5])}/{len(r)}"))
    print()
    print("| n x w | planner | gap to the MILP's bound, median / max | seconds, median / max | valid plans "
          "| optimum found | repaired |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
