"""Benchmark of flight-time estimation: model vs JSBSim legs, coverage of the table's [l, u], and `avops times` at scale.

Usage: python benchmarks/flight_times.py [--legs 210] [--coverage-runs 120] [--seed 1] [--skip-scale]
       [--table-method model|simulate] [--table DEMO_TABLE.json]

Prints three figure blocks (the README's Performance section quotes them):
1. model against simulate on seeded random legs (all registered aircraft, wind 0-10 m/s):
   relative error of the model's time (median, max, bias) and the time per leg of each method;
2. honest fuzziness: simulate runs of random table entries, from a random arrival heading among
   those the table considered, in a new wind draw with turbulence: the share inside [l, u];
3. wall time of `avops times --method model` for 5 targets x 8 vehicles x 3 aircraft types.
"""

from __future__ import annotations

import argparse
import random
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dynamics import flight_time as ft  # noqa: E402
from dynamics.aircraft import aircraft_names  # noqa: E402
from dynamics.geodesy import GeoPoint, direct  # noqa: E402


def _timed_simulate(leg: ft.Leg) -> tuple[float, float]:
    t0 = time.process_time()
    t = ft.simulate_leg_time(leg, ft.leg_performance(leg.aircraft, leg.turbulence)).time_s
    return t, time.process_time() - t0


def model_vs_simulate(n_legs: int, seed: int) -> None:
    legs = ft.random_legs(aircraft_names(), n_legs, seed)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        flown = list(pool.map(_timed_simulate, legs, chunksize=4))
    sim_wall = time.perf_counter() - t0
    model = []
    t0 = time.process_time()
    for leg in legs:
        model.append(ft.model_leg_time(leg, ft.leg_performance(leg.aircraft, leg.turbulence)).time_s)
    model_cpu = (time.process_time() - t0) / len(legs)
    sim_cpu = statistics.fmean(c for _, c in flown)
    errs = [(m - s) / s for m, (s, _) in zip(model, flown)]
    print(f"== model vs simulate: {len(legs)} seeded random legs (seed {seed}), wind 0-10 m/s, no turbulence")
    for ac in aircraft_names():
        e = [abs(x) for x, leg in zip(errs, legs) if leg.aircraft == ac]
        b = [x for x, leg in zip(errs, legs) if leg.aircraft == ac]
        print(f"   {ac:9s} {len(e):4d} legs: median |rel err| {100 * statistics.median(e):.2f}%, max {100 * max(e):.2f}%, bias {100 * statistics.fmean(b):+.2f}%")
    a = [abs(x) for x in errs]
    kinds = {"turnaround": [x for x, leg in zip(a, legs) if leg.loop_back],
             "attack": [x for x, leg in zip(a, legs) if leg.task is ft.Task.ATTACK and not leg.loop_back],
             "classify/verify": [x for x, leg in zip(a, legs) if leg.task is not ft.Task.ATTACK]}
    for k, v in kinds.items():
        if v:
            print(f"   {k:15s} {len(v):4d} legs: median {100 * statistics.median(v):.2f}%, max {100 * max(v):.2f}%")
    print(f"   ALL: median |rel err| {100 * statistics.median(a):.2f}% (goal <= 2%), max {100 * max(a):.2f}% (goal <= 5%), "
          f"bias {100 * statistics.fmean(errs):+.2f}%")
    print(f"   time per leg: model {1e3 * model_cpu:.3f} ms, simulate {sim_cpu:.3f} s CPU "
          f"({sim_wall:.1f} s wall on 2 processes) -> model {sim_cpu / model_cpu:.0f}x faster (goal >= 100x)")


def _coverage_run(args: tuple[ft.Leg, float, float]) -> tuple[float, float, float, ft.Leg]:
    leg, lo, hi = args
    return ft.simulate_leg_time(leg, ft.leg_performance(leg.aircraft, leg.turbulence)).time_s, lo, hi, leg


def coverage(runs: int, seed: int, table_method: str = "model", table_path: Path | None = None) -> None:
    from mission.scenario import environment_model, load_scenario, target_sites, task_heights, vehicle_starts

    sc = load_scenario(ROOT / "examples" / "demo.toml")
    env = environment_model(sc)
    vehicles, targets, heights = vehicle_starts(sc), target_sites(sc), task_heights(sc)
    samples, tseed = sc.environment.samples, sc.environment.seed
    if table_path is not None:
        import json

        table = json.loads(table_path.read_text())
        if (table["meta"]["samples"], table["meta"]["seed"], table["meta"]["method"]) != (samples, tseed, table_method):
            raise SystemExit(f"{table_path}: expected a {table_method} table of examples/demo.toml with its samples and seed")
    else:
        table = ft.build_table(vehicles, targets, heights=heights, environment=env, method=table_method, samples=samples,
                               seed=tseed).to_table()
    entries = ft.table_entries(vehicles, targets, heights=heights, environment=env, samples=samples, seed=tseed)
    rng = random.Random(f"coverage:{seed}")
    jobs = []
    for _ in range(runs):
        e = rng.choice(entries)
        nominal = rng.choice(e.nominal)  # an arrival heading (and start height) the table considered
        ws, wf = env.draw(rng)  # a new wind draw
        leg = replace(nominal, wind_speed_m_s=ws, wind_from_deg=wf, turbulence=env.turbulence, seed=rng.randrange(2**31))
        lo, _, hi = table["by_vehicle"][e.vehicle][e.task.label][e.row][e.col]
        jobs.append((leg, lo, hi))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_coverage_run, jobs, chunksize=2))
    inside = sum(lo <= t <= hi for t, lo, hi, _ in results)
    width = statistics.median((hi - lo) / t for t, lo, hi, _ in results)
    print(f"== honest fuzziness: {runs} simulate runs of random entries of the demo table ({table_method} method, "
          f"{samples} samples, turbulence {env.turbulence}, wind {env.wind_speed_m_s:g} m/s +- {env.wind_speed_sd_m_s:g}, "
          f"from {env.wind_from_deg:g} deg +- {env.wind_from_sd_deg:g})")
    print(f"   inside [l, u]: {inside}/{runs} = {100 * inside / runs:.1f}% (goal >= 95%); median (u - l)/t {100 * width:.1f}%; "
          f"{time.perf_counter() - t0:.1f} s wall")
    for t, lo, hi, leg in results:
        if not lo <= t <= hi:
            print(f"   outside: {leg.aircraft} {leg.task.label}{' turnaround' if leg.loop_back else ''} flown {t:.1f} s, "
                  f"[{lo:.1f}, {hi:.1f}], wind {leg.wind_speed_m_s:.1f} m/s")


def scale() -> None:
    rng = random.Random(11)
    centre = GeoPoint(47.0, 8.0, 450.0)
    types = ["c172p", "J3Cub", "t6texan2"]
    lines = ['name = "scale"', "[environment]", "wind_speed_m_s = 5.0", "wind_from_deg = 250.0", 'turbulence = "light"', "samples = 8", "seed = 1"]
    for i in range(8):
        p = direct(centre, rng.uniform(0, 360), rng.uniform(3000, 6000))
        lines += ["[[vehicles]]", f'name = "v{i + 1}"', f'aircraft = "{types[i % 3]}"',
                  f"position = {{lat_deg = {p.lat_deg:.6f}, lon_deg = {p.lon_deg:.6f}, alt_m = 700}}", f"heading_deg = {rng.uniform(0, 360):.1f}"]
    for j in range(5):
        p = direct(centre, rng.uniform(0, 360), rng.uniform(0, 3000))
        lines += ["[[targets]]", f'name = "t{j + 1}"', f"position = {{lat_deg = {p.lat_deg:.6f}, lon_deg = {p.lon_deg:.6f}, alt_m = 450}}"]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scale.toml"
        path.write_text("\n".join(lines) + "\n")
        walls = []
        for _ in range(2):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "mission", "times", str(path), "--method", "model", "--out", str(Path(tmp) / "t.json")],
                               capture_output=True, text=True, cwd=ROOT)
            walls.append(time.perf_counter() - t0)
            if r.returncode != 0:
                print(r.stderr)
                raise SystemExit(r.returncode)
        print("== avops times --method model, 5 targets x 8 vehicles x 3 aircraft types, 8 samples")
        print(f"   {r.stdout.strip()}")
        print(f"   wall {walls[1]:.1f} s warm (first run {walls[0]:.1f} s; goal <= 30 s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--legs", type=int, default=210)
    ap.add_argument("--coverage-runs", type=int, default=120)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skip-scale", action="store_true")
    ap.add_argument("--table-method", default="model", choices=["model", "simulate"], help="how the coverage table is made")
    ap.add_argument("--table", type=Path, default=None, help="use this table of examples/demo.toml (avops times output)")
    a = ap.parse_args()
    if a.legs:
        model_vs_simulate(a.legs, a.seed)
    if a.coverage_runs:
        coverage(a.coverage_runs, a.seed, a.table_method, a.table)
    if not a.skip_scale:
        scale()


if __name__ == "__main__":
    main()
