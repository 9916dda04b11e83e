"""Benchmark of dynamics/: raw JSBSim vs our wrapper + guidance, real-time factor, characterisation, `avops times`.

Prints, per registered aircraft (dt 1/120 s, 300 s of simulated flight per measurement, best of
--repeats, raw and ours interleaved in the same run so machine load hits both alike):
  raw steps/s      bare FGFDMExec.run() loop (no reads, no checks)
  wrapper steps/s  Fdm.step in guidance-period chunks (JSBSim + our checks)
  ours steps/s     Fdm + Pilot flying a loiter (reads, guidance at 10 Hz, geodesic fixes, writes)
  ours/raw         goal >= 60%
  real time x      simulated seconds per wall second with guidance
  characterise s   dynamics.aircraft.characterise wall time (goal <= 120 s)
and, once `avops times` exists, the warm wall time of `avops times --method model` on a generated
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


def _raw(name: str) -> float:
    fdm = get_aircraft(name).start_fdm()
    n = round(SIM_S / fdm.dt_s)
    t = time.perf_counter()
    fdm.run_raw_steps(n)
    return n / (time.perf_counter() - t)


def _wrapper(name: str) -> float:
    ac = get_aircraft(name)
    fdm = ac.start_fdm()
    chunk = round(1.0 / (ac.guidance.rate_hz * fdm.dt_s))
    n = round(SIM_S / fdm.dt_s) // chunk
    t = time.perf_counter()
    for _ in range(n):
        fdm.step(chunk)
    return n * chunk / (time.perf_counter() - t)


def _ours(name: str) -> float:
    ac = get_aircraft(name)
    fdm = ac.start_fdm()
    pilot = Pilot(fdm, ac.guidance)
    pilot.loiter(direct(fdm.position, 90.0, ac.loiter_radius_m), ac.loiter_radius_m, Turn.RIGHT)
    steps0 = round(fdm.time_s / fdm.dt_s)
    t = time.perf_counter()
    pilot.step(SIM_S)
    wall = time.perf_counter() - t
    return (round(fdm.time_s / fdm.dt_s) - steps0) / wall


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
    print(f"JSBSim {JSBSIM_VERSION}, dt 1/120 s, {SIM_S:.0f} s simulated per measurement, best of {args.repeats}")
    header = f"{'aircraft':<10} {'raw steps/s':>12} {'wrapper':>10} {'ours':>10} {'ours/raw':>9} {'real time x':>12} {'characterise s':>15}"
    print(header)
    for name in aircraft_names():
        raw = wrap = ours = 0.0
        for _ in range(args.repeats):
            raw = max(raw, _raw(name))
            wrap = max(wrap, _wrapper(name))
            ours = max(ours, _ours(name))
        dt = get_aircraft(name).start_fdm().dt_s
        t = time.perf_counter()
        characterise(name)
        char_s = time.perf_counter() - t
        print(f"{name:<10} {raw:>12.0f} {wrap:>10.0f} {ours:>10.0f} {ours / raw:>8.0%} {ours * dt:>12.0f} {char_s:>15.2f}")
    if not args.no_times:
        print(_times_benchmark())


if __name__ == "__main__":
    main()
