"""Height hold of the guidance in turbulence: every registry aircraft flies a descent, a turn, a climb and a level leg.

    python benchmarks/height_hold.py [--seeds 3] [--aircraft x8,aerosonde] [--turbulence none,light,moderate]
                                     [--wind-fraction 0.4] [--jobs 2] [--tight]

Each flight (`dynamics.guidance.Pilot` on JSBSim, seeded turbulence, steady wind of `--wind-fraction` x the
aircraft's cruise from a seeded direction) starts trimmed at 1300 m MSL heading east and flies three legs
through waypoints: east with a 300 m descent to 1000 m, a 90 deg turn north with a 300 m climb back to 1300 m,
and a 90 deg turn east, level. A leg is at least 5 km long, longer when the aircraft's guidance rate needs
more path for the 300 m (the altitude change then ends 1 km or more before the waypoint); with --tight a leg
is only 10 % longer than the change needs at the guidance's rate and is judged in its last 8 % (height
lost to turbulence on the way must be made up by then). Per aircraft and
turbulence level over the seeds, it prints the largest and the 95th-percentile |altitude error| in the
last 1 km before each waypoint (against the commanded altitude), the fraction of waypoints reached within
the vertical tolerance (dynamics.task_geometry: 15 / 40 / 100 m), the true-airspeed range flown there, and
the largest deviation of a flight's time from the same seed's flight without turbulence (same wind).
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

# benchmarks/dynamics.py is named like the package: keep this directory off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from dynamics.aircraft import aircraft_names, get_aircraft  # noqa: E402
from dynamics.fdm import Atmosphere, Fdm, Turbulence  # noqa: E402
from dynamics.geodesy import GeoPoint, direct, distance_m  # noqa: E402
from dynamics.guidance import Pilot  # noqa: E402
from dynamics.task_geometry import alt_tolerance_m  # noqa: E402

HIGH_M = 1300.0
LOW_M = 1000.0
LAST_M = 1000.0  # the window before each waypoint that is judged


def fly(name: str, turbulence: str, seed: int, wind_fraction: float, tight: bool = False) -> dict:
    """One flight; the errors in the last km before each waypoint, the TAS range there and the time.
    `tight`: each leg only 10 % longer than the 300 m change needs at the guidance's rate, judged in its
    last 8 % (or km)."""
    ac = get_aircraft(name)
    g = ac.guidance
    v = ac.cruise_tas_m_s
    rate = min(g.climb_rate_m_s, g.sink_rate_m_s)
    if tight:
        leg_m = 1.1 * (HIGH_M - LOW_M) / rate * v
        last_m = min(LAST_M, 0.08 * leg_m)
    else:
        leg_m = max(5000.0, 1.3 * (HIGH_M - LOW_M) / rate * v + LAST_M)
        last_m = LAST_M
    rng = random.Random(seed)
    atmosphere = Atmosphere(wind_fraction * v, rng.uniform(0.0, 360.0), Turbulence.parse(turbulence), seed)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(atmosphere)
    start = GeoPoint(47.0, 8.0, HIGH_M)
    fdm.start_trimmed(start, 90.0, v, gear_up=ac.gear_up)
    pilot = Pilot(fdm, g)
    w1 = direct(start, 90.0, leg_m)
    w2 = direct(w1, 0.0, leg_m)
    w3 = direct(w2, 90.0, leg_m)
    errors: list[list[float]] = []
    tas: list[float] = []
    for a, b, alt in ((start, w1, LOW_M), (w1, w2, HIGH_M), (w2, w3, HIGH_M)):
        pilot.fly_leg(a, b, alt_m=alt, airspeed_m_s=v)
        errs: list[float] = []

        def record(s, errs=errs, b=b, alt=alt):  # type: ignore[no-untyped-def]
            if distance_m(GeoPoint(s.lat_deg, s.lon_deg), b) <= last_m:
                errs.append(s.alt_m - alt)
                tas.append(s.tas_m_s)

        pilot.run_until_leg_done(max_duration_s=4.0 * leg_m / v, on_update=record)
        errors.append(errs)
    return {"errors": errors, "time_s": fdm.time_s, "tas": (min(tas), max(tas))}


def _job(args: tuple) -> tuple[tuple, dict]:
    return args, fly(*args)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--aircraft", default=",".join(aircraft_names()))
    ap.add_argument("--turbulence", default="none,light,moderate")
    ap.add_argument("--wind-fraction", type=float, default=0.4, help="steady wind / cruise TAS in turbulent flights")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tight", action="store_true", help="legs only 10 %% longer than the height change needs")
    a = ap.parse_args()
    names = a.aircraft.split(",")
    levels = a.turbulence.split(",")
    levels = levels if "none" in levels else ["none", *levels]  # the time reference
    jobs = [(n, t, s, a.wind_fraction, a.tight) for n in names for t in levels for s in range(1, a.seeds + 1)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        results = dict(pool.map(_job, jobs))
    wall = time.perf_counter() - t0
    legs = "legs 10 % longer than the 300 m needs, judged in their last 8 %" if a.tight else \
        f"legs of >= 5 km, judged in the last {LAST_M:.0f} m before each waypoint"
    print(f"height hold: 300 m descent, turn, 300 m climb, turn, level; {legs}; wind {a.wind_fraction:.0%} of cruise; "
          f"seeds 1-{a.seeds}")
    print(f"{'aircraft':10} {'turb':9} {'max m':>7} {'p95 m':>7} {'inside':>7} {'tas m/s':>11} {'time dev':>10}")
    for n in names:
        for t in levels:
            rs = [results[(n, t, s, a.wind_fraction, a.tight)] for s in range(1, a.seeds + 1)]
            errs = sorted(abs(e) for r in rs for leg in r["errors"] for e in leg)
            tol = alt_tolerance_m(t)
            wps = [abs(leg[-1]) <= tol for r in rs for leg in r["errors"]]
            p95 = errs[min(len(errs) - 1, int(0.95 * len(errs)))]
            lo = min(r["tas"][0] for r in rs)
            hi = max(r["tas"][1] for r in rs)
            ratio = max(abs(r["time_s"] / results[(n, "none", s, a.wind_fraction, a.tight)]["time_s"] - 1.0) for s, r in enumerate(rs, 1))
            print(f"{n:10} {t:9} {errs[-1]:7.1f} {p95:7.1f} {sum(wps):3d}/{len(wps):<3d} {lo:5.1f}-{hi:<5.1f} {100 * ratio:9.1f}%")
    print(f"{len(jobs)} flights in {wall:.0f} s wall, {a.jobs} jobs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
