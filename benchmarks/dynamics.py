"""Benchmark of dynamics/: raw JSBSim vs our wrapper + guidance, real-time factor, characterisation, `avops times`.

Prints, per registered aircraft (dt 1/120 s, 300 s of simulated flight per measurement, raw,
wrapper and ours alternating in 10 s chunks so machine load hits all alike; of --repeats runs the
one with the median ours/raw is shown):
  raw steps/s      bare FGFDMExec.run() loop (no reads, no checks)
  wrapper steps/s  Fdm.step in guidance-period chunks (JSBSim + our checks)
  ours steps/s     Fdm + Pilot flying a loiter (reads, guidance at 10 Hz, geodesic fixes, writes)
  ours/raw         goal >= 60%
  real time x      simulated seconds per wall second with guidance
  characterise s   dynamics.aircraft.characterise wall time (goal <= 120 s)
then straight-leg and loiter accuracy against the guidance rate (5 to 120 Hz), and, once
`avops times` exists, the warm wall time of `avops times --method model` on a generated
scenario of 5 targets x 8 vehicles x 3 aircraft types (goal <= 30 s).

Usage: python benchmarks/dynamics.py [--repeats 3] [--no-times]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# This script is named like the package it measures: keep its own directory off the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from dynamics.aircraft import aircraft_names, characterise, get_aircraft  # noqa: E402
from dynamics.fdm import JSBSIM_VERSION  # noqa: E402
from dynamics.geodesy import GeoPoint, direct  # noqa: E402
from dynamics.guidance import Pilot, Turn  # noqa: E402

SIM_S = 300.0


CHUNK_S = 10.0  # raw, wrapper and ours alternate in chunks of this much simulated time


def _interleaved(name: str) -> tuple[float, float, float]:
    """Steps/s of (raw, wrapper, ours) measured in alternating chunks, so load hits all three alike."""
    ac = get_aircraft(name)
    raw_fdm = ac.start_fdm()
    wrap_fdm = ac.start_fdm()
    fdm = ac.start_fdm()
    pilot = Pilot(fdm, ac.guidance)
    pilot.loiter(direct(fdm.position, 90.0, ac.loiter_radius_m), ac.loiter_radius_m, Turn.RIGHT)
    per_update = round(1.0 / (ac.guidance.rate_hz * fdm.dt_s))
    chunk_steps = round(CHUNK_S / fdm.dt_s)
    walls = [0.0, 0.0, 0.0]
    steps = [0, 0, 0]
    for _ in range(round(SIM_S / CHUNK_S)):
        t = time.perf_counter()
        raw_fdm.run_raw_steps(chunk_steps)
        walls[0] += time.perf_counter() - t
        steps[0] += chunk_steps
        t = time.perf_counter()
        for _ in range(chunk_steps // per_update):
            wrap_fdm.step(per_update)
        walls[1] += time.perf_counter() - t
        steps[1] += chunk_steps // per_update * per_update
        n0 = round(fdm.time_s / fdm.dt_s)
        t = time.perf_counter()
        pilot.step(CHUNK_S)
        walls[2] += time.perf_counter() - t
        steps[2] += round(fdm.time_s / fdm.dt_s) - n0
    return steps[0] / walls[0], steps[1] / walls[1], steps[2] / walls[2]


def _rate_accuracy(name: str, rate_hz: float) -> tuple[float, float, float, float]:
    """(leg miss m, straight-leg time error %, loiter max radial error m, loiter time error %) at `rate_hz`."""
    import dataclasses
    import math

    from dynamics.geodesy import inverse

    ac = get_aircraft(name)
    fdm = ac.start_fdm()
    pilot = Pilot(fdm, dataclasses.replace(ac.guidance, rate_hz=rate_hz))
    here = fdm.position
    end, far = direct(here, 60.0, 5000.0), direct(here, 60.0, 10000.0)
    pilot.fly_leg(here, end)
    s = pilot.run_until_leg_done(600.0)
    t0, miss = s.event_time_s, abs(s.cross_track_m)
    pilot.fly_leg(here, far)
    s = pilot.run_until_leg_done(600.0)
    leg_err = (s.event_time_s - t0) / (inverse(end, far).distance_m / ac.cruise_tas_m_s) - 1.0
    r = ac.loiter_radius_m
    pilot.loiter(direct(s.position, s.track_deg + 90.0, r), r, Turn.RIGHT)
    pilot.step_until(lambda st: st.loiter_captured, 300.0)
    pilot.run_until_loiter_angle(90.0, 600.0)
    t1 = pilot.status().event_time_s
    worst = [0.0]
    s = pilot.run_until_loiter_angle(450.0, 600.0, on_update=lambda st: worst.__setitem__(0, max(worst[0], abs(st.radial_error_m))))
    loiter_err = (s.event_time_s - t1) / (2.0 * math.pi * r / ac.cruise_tas_m_s) - 1.0
    return miss, 100.0 * leg_err, worst[0], 100.0 * loiter_err


def _scenario_toml(path: Path) -> None:
    names = aircraft_names()
    lines = ['name = "bench-5x8"', "[environment]", "wind_speed_m_s = 5.0", "wind_from_deg = 250.0",
             'turbulence = "light"', "samples = 8", "seed = 1", 'method = "model"', ""]
    base = GeoPoint(47.0, 8.0, 600.0)
    for k in range(8):
        p = direct(base, 45.0 * k, 6000.0)
        lines += ["[[vehicles]]", f'name = "uav{k + 1}"', f'aircraft = "{names[k % len(names)]}"',
                  f"position = {{lat_deg = {p.lat_deg:.6f}, lon_deg = {p.lon_deg:.6f}, alt_m = 600}}",
                  f"heading_deg = {(45.0 * k + 180.0) % 360.0:.0f}", ""]
    for j in range(5):
        p = direct(base, 72.0 * j + 10.0, 2500.0)
        lines += ["[[targets]]", f'name = "t{j + 1}"',
                  f"position = {{lat_deg = {p.lat_deg:.6f}, lon_deg = {p.lon_deg:.6f}, alt_m = 400}}", ""]
    path.write_text("\n".join(lines))


def _times_benchmark() -> str:
    probe = subprocess.run([sys.executable, "-m", "mission", "times", "--help"], capture_output=True, text=True)
    if probe.returncode != 0:
        return "avops times: not available yet"
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "bench.toml"
        out = Path(tmp) / "table.json"
        _scenario_toml(scenario)
        cmd = [sys.executable, "-m", "mission", "times", str(scenario), "--method", "model", "--out", str(out)]
        walls = []
        for _ in range(2):  # the first run warms the characterisation/calibration caches
            t = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True)
            walls.append(time.perf_counter() - t)
            if r.returncode != 0:
                return f"avops times --method model failed (exit {r.returncode}): {r.stderr.strip()[-300:]}"
        return (f"avops times --method model, 5 targets x 8 vehicles x {len(aircraft_names())} aircraft types: "
                f"{walls[1]:.2f} s warm (first run {walls[0]:.2f} s; goal <= 30 s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-times", action="store_true", help="skip the `avops times` measurement")
    args = parser.parse_args()
    print(f"JSBSim {JSBSIM_VERSION}, dt 1/120 s, {SIM_S:.0f} s simulated per measurement, "
          f"median of {args.repeats} interleaved runs")
    header = f"{'aircraft':<10} {'raw steps/s':>12} {'wrapper':>10} {'ours':>10} {'ours/raw':>9} {'real time x':>12} {'characterise s':>15}"
    print(header)
    for name in aircraft_names():
        runs = sorted((_interleaved(name) for _ in range(args.repeats)), key=lambda t: t[2] / t[0])
        raw, wrap, ours = runs[len(runs) // 2]  # the repeat with the median ours/raw
        dt = get_aircraft(name).start_fdm().dt_s
        t = time.perf_counter()
        characterise(name)
        char_s = time.perf_counter() - t
        print(f"{name:<10} {raw:>12.0f} {wrap:>10.0f} {ours:>10.0f} {ours / raw:>8.0%} {ours * dt:>12.0f} {char_s:>15.2f}")
    print("\naccuracy against the guidance rate (calm air; leg begun 60 deg off heading, then 5 km straight on; one loiter):")
    print(f"{'aircraft':<10} {'rate Hz':>8} {'leg miss m':>11} {'leg time err %':>15} {'loiter |dR| m':>14} {'loiter time err %':>18}")
    for name in aircraft_names():
        for rate in (5.0, 10.0, 40.0, 120.0):
            miss, leg_err, radial, loiter_err = _rate_accuracy(name, rate)
            print(f"{name:<10} {rate:>8.0f} {miss:>11.2f} {leg_err:>15.3f} {radial:>14.2f} {loiter_err:>18.3f}")
    if not args.no_times:
        print()
        print(_times_benchmark())


if __name__ == "__main__":
    main()
