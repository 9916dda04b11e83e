"""Times `avops run` end to end and splits its wall time; measures how often executed task times fall in their windows.

    python benchmarks/run.py                     # 10 vehicles x 5 targets, one run, wall-time split
    python benchmarks/run.py --coverage 20       # + 20 seeded runs of examples/demo.toml: coverage of [l, u]
    python benchmarks/run.py --lose-at 0.5       # the vehicle with the most tasks left at half the planned
                                                 # makespan is lost then: the replan's time split too
    python benchmarks/run.py --lose-at 0.5 --runs 3   # three such runs, then the median of their slowest replans
    python benchmarks/run.py --plan-only         # the 10 x 5 run's plan phase alone (its table, then what
                                                 # avops run times as "plan": the solve)
    python benchmarks/run.py --plan-only --gap 0.02   # the same, planned to a proven 2 % gap

Prints the figures the README's Performance section quotes. Never fails on timing.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/dynamics.py and benchmarks/logs.py are named like packages: keep this directory off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import mission.run  # noqa: E402
from mission.run import RunOptions, planner_settings, run_scenario  # noqa: E402
from mission.scenario import flight_time_table, load_scenario  # noqa: E402
from planner import solve  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def big_scenario(path: Path, vehicles: int = 10, targets: int = 5, seed: int = 3) -> Path:
    """A generated scenario: `targets` targets in a 6 km box, `vehicles` of three aircraft types around it."""
    rng = random.Random(seed)
    aircraft = ["c172p", "J3Cub", "c172p", "t6texan2"]
    lines = ['name = "big"', "[planner]", "task_weight = 0.1", "separation_s = 5.0", "time_limit_s = 60",
             'formulation = "fast"', "[environment]", "wind_speed_m_s = 3.0", "wind_from_deg = 250.0", "samples = 8",
             "[tasks]", "sink = {lat_deg = 47.06, lon_deg = 8.0, alt_m = 900}"]
    for k in range(vehicles):
        lat = 46.95 + 0.1 * rng.random()
        lon = 7.90 + 0.2 * rng.random()
        lines += ["[[vehicles]]", f'name = "uav{k + 1}"', f'aircraft = "{aircraft[k % len(aircraft)]}"',
                  f"position = {{lat_deg = {lat:.5f}, lon_deg = {lon:.5f}, alt_m = 800}}", f"heading_deg = {rng.randrange(360)}"]
    for j in range(targets):
        lat = 46.98 + 0.05 * rng.random()
        lon = 7.96 + 0.08 * rng.random()
        lines += ["[[targets]]", f'name = "t{j + 1}"', f"position = {{lat_deg = {lat:.5f}, lon_deg = {lon:.5f}, alt_m = 450}}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--targets", type=int, default=5)
    ap.add_argument("--speedup", type=float, default=30.0)
    ap.add_argument("--coverage", type=int, default=0, help="seeded runs of examples/demo.toml for window coverage")
    ap.add_argument("--no-big", action="store_true", help="skip the 10 x 5 run (coverage only)")
    ap.add_argument("--plan-only", action="store_true", help="time the 10 x 5 run's plan phase alone, as avops run does")
    ap.add_argument("--gap", type=float, default=None, help="with --plan-only: plan to this proven gap, not to optimality")
    ap.add_argument("--lose-at", type=float, default=None, metavar="F",
                    help="lose the vehicle with the most tasks left at F times the planned makespan (0 < F < 1)")
    ap.add_argument("--runs", type=int, default=1, help="fly the generated run this many times (the replans' median)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.plan_only:
            plan_phase(Path(tmp), args)
        elif not args.no_big:
            replans = [big_run(Path(tmp), args) for _ in range(args.runs)]
            if args.runs > 1 and args.lose_at is not None:
                print(f"slowest replan of each run: {', '.join(f'{s:.1f}' for s in replans)} s; median "
                      f"{statistics.median(replans):.1f} s over {args.runs} runs")
        if args.coverage:
            coverage(Path(tmp), args.coverage)


def lose_busiest(scenario: Path, fraction: float) -> str:
    """Append to `scenario` the loss of the vehicle with the most planned tasks after `fraction` of the planned
    makespan, at that time (planned with the scenario's own table and settings, as `avops run` plans it)."""
    sc = load_scenario(scenario)
    table = flight_time_table(sc, method=sc.environment.method.value, seed=sc.environment.seed)
    plan = solve(table, planner_settings(sc, RunOptions()))
    at_s = fraction * plan.makespan
    left = [sum(1 for visit in r.visits if visit.time > at_s) for r in plan.routes]
    name = sc.vehicles[max(range(len(left)), key=lambda v: left[v])].name
    with scenario.open("a") as f:
        f.write(f'[[events]]\ntime_s = {at_s:.1f}\nkind = "lose_vehicle"\nvehicle = "{name}"\n')
    print(f"losing {name} ({max(left)} tasks left) at {at_s:.1f} s, {fraction:g} of the planned makespan "
          f"{plan.makespan:.1f} s")
    return name


def plan_phase(tmp: Path, args: argparse.Namespace) -> None:
    """The generated run's plan phase without the flight: its flight-time table, then the solve with the scenario's
    settings, timed as `avops run` times its "plan" (in this fresh process, imports included)."""
    scenario = big_scenario(tmp / "big.toml", args.vehicles, args.targets)
    sc = load_scenario(scenario)
    t0 = time.perf_counter()
    table = flight_time_table(sc, method=sc.environment.method.value, seed=sc.environment.seed)
    t1 = time.perf_counter()
    settings = dataclasses.replace(planner_settings(sc, RunOptions()), gap=args.gap)
    plan = solve(table, settings)
    t2 = time.perf_counter()
    print(f"{args.vehicles} vehicles x {args.targets} targets: table {t1 - t0:.1f} s, plan {t2 - t1:.2f} s "
          f"({plan.status.value}, J = {plan.objective:.6g}, proven gap {plan.solver.gap:.2%}, bound "
          f"{plan.solver.bound:.6g}); load average {os.getloadavg()[0]:.1f}")


class ReplanLines(logging.Handler):
    """Prints each replan's wall-time split as avops run logs it (go-tos, tables, planning, uploads)."""

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if text.startswith(("replanned in", "the new missions start")):
            print(f"  {text}")


def big_run(tmp: Path, args: argparse.Namespace) -> float:
    """One generated run, its wall time split into parts; returns its slowest replan's wall seconds (0: none)."""
    scenario = big_scenario(tmp / "big.toml", args.vehicles, args.targets)
    if args.lose_at is not None:
        lose_busiest(scenario, args.lose_at)
    # The initial plan's planner.solve timed alone (mission.run calls it by that name), apart from its table and
    # the timing on the routes' headings; a replan's solve runs in a child process and logs its own split
    solves: list[tuple[float, object]] = []

    def timed_solve(problem, settings=None, progress=None, start=None):
        began = time.perf_counter()
        plan = solve(problem, settings, progress, start)
        solves.append((time.perf_counter() - began, plan))
        return plan

    mission.run.solve = timed_solve
    replans = ReplanLines()
    logging.getLogger("mission.run").addHandler(replans)
    logging.getLogger("mission.run").setLevel(logging.INFO)
    t0 = time.perf_counter()
    try:
        result = run_scenario(scenario, RunOptions(out_path=tmp / "big.mcap", speedup=args.speedup, progress=False,
                                                   table_cache=False))
    finally:
        mission.run.solve = solve
        logging.getLogger("mission.run").removeHandler(replans)
    wall = time.perf_counter() - t0
    s = result.report["summary"]
    flight = result.timings_s.get("flight", float("nan"))
    print(f"{args.vehicles} vehicles x {args.targets} targets at speedup {args.speedup:g}: exit {result.exit_code}, "
          f"{s['tasks_executed']}/{s['tasks_planned']} tasks, plan {result.plan_status}, wall {wall:.1f} s")
    for part in ("table", "plan", "dispatch", "flight", "recording", "report", "replan_max", "replan_table",
                 "replan_upload"):
        if part in result.timings_s or not part.startswith("replan"):
            print(f"  {part:13s} {result.timings_s.get(part, 0.0):7.1f} s")
    for seconds, plan in solves:
        print(f"  solve (initial): {seconds:.2f} s, {plan.status.value}, J = {plan.objective:.6g}, "
              f"proven gap {plan.solver.gap:.2%}")
    print(f"  flight phase real-time factor: {result.mission_s / flight:.1f}x (mission {result.mission_s:.0f} s in "
          f"{flight:.1f} s, to the last vehicle in the sink; last task at {s.get('makespan_executed_s') or 0:.0f} s); "
          f"replans {result.replans}")
    return result.timings_s.get("replan_max", 0.0)


def coverage(tmp: Path, runs: int) -> None:
    """Seeded runs of the demo: how many executed task times fall inside their planned [l, u]."""
    inside = total = 0
    errors = []
    for seed in range(runs):
        r = run_scenario(ROOT / "examples" / "demo.toml", RunOptions(out_path=tmp / f"demo-{seed}.mcap", seed=seed, progress=False))
        for t in r.report["tasks"]:
            if t["executed_s"] is None:
                continue
            total += 1
            inside += bool(t["inside_window"])
            errors.append(abs(t["error_s"]) / t["planned_time_s"])
        print(f"  demo seed {seed}: exit {r.exit_code}, precedence {r.report['summary']['precedence_ok']}, coverage so far {inside}/{total}")
    print(f"demo over {runs} seeds: {inside}/{total} = {inside / max(1, total):.1%} of executed task times inside [l, u]; "
          f"median |error| {statistics.median(errors):.1%}")


if __name__ == "__main__":
    main()
