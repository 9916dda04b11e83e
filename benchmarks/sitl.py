"""Prints the leg-time error of the shipped `arduplane-sitl` entry against ArduPlane SITL flying the same legs (issue 16 acceptance 2)."""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dynamics import flight_time as ft  # noqa: E402
from dynamics.aircraft import autopilot_entry  # noqa: E402
from dynamics.geodesy import GeoPoint, LocalFrame, direct, inverse  # noqa: E402
from dynamics.task_geometry import LegPerformance  # noqa: E402
from mission.characterise import VEHICLE, take_off  # noqa: E402
from mission.dispatch import Dispatcher, EventKind  # noqa: E402
from mission.items import MavCmd, MavFrame, MissionItem  # noqa: E402
from mission.sitl import SitlHome, check_sitl, start_sitl  # noqa: E402

ENTRY = "arduplane-sitl"
HOME = SitlHome(47.0, 8.0, 500.0, 0.0)
#: the random legs' heights (600-900 m, attacks down to 350 m) lifted so that every task is 100 m or more above home; they
#: then lie about the entry's cruise altitude (1000 m): ArduPlane holds an equivalent airspeed, its true one grows with height
ALT_SHIFT_M = 250.0
#: ArduPlane passes a waypoint WP_RADIUS (50 m) short of it: the leg's start item is put this far past the start
WP_RADIUS_M = 50.0


def leg_performance() -> LegPerformance:
    """The flight-time model's figures of the shipped entry (what `leg_performance(ENTRY)` serves once flight_time reads
    autopilot entries' turn-entry lag; built here so that this benchmark measures the entry itself either way)."""
    e = autopilot_entry(ENTRY)
    if e is None:
        raise SystemExit(f"no registry entry {ENTRY}: dynamics/aircraft_data.json has none")
    p = e.performance
    return LegPerformance(ENTRY, p.cruise_tas_m_s, p.turn_rate_deg_s, e.turn_entry_lag_s, p.climb_rate_m_s, p.sink_rate_m_s,
                          p.loiter_radius_m)


def _item(seq: int, point: GeoPoint, command: MavCmd = MavCmd.NAV_WAYPOINT) -> MissionItem:
    return MissionItem(seq=seq, frame=MavFrame.GLOBAL_INT, command=command, x=int(round(point.lat_deg * 1e7)),
                       y=int(round(point.lon_deg * 1e7)), z=point.alt_m)


def fly(d: Dispatcher, leg: ft.Leg, perf: LegPerformance, timeout_s: float) -> tuple[ft.Leg, float, float, float]:
    """Fly `leg`, moved to start ahead of the plane, on the autopilot: (the leg flown, model s, flown s, height off at the task m).

    The mission: a point ahead of the plane far enough to reach the start height, the approach (ft.APPROACH_M on the
    leg's heading), the start, the model's waypoints of the leg (`plan_leg`), an endless loiter over the target. The
    flown time runs from the start item's pass (at the start: the item lies WP_RADIUS_M past it) to the task's."""
    st = d.state(VEHICLE)
    start_alt = leg.start.alt_m + ALT_SHIFT_M
    task_alt = leg.target.alt_m + ALT_SHIFT_M
    lead_m = 1000.0 + abs(start_alt - st.alt_m) / perf.sink_rate_m_s * perf.tas_m_s
    a = direct(GeoPoint(st.lat_deg, st.lon_deg, start_alt), st.heading_deg, lead_m)
    s = direct(a, leg.heading_deg, ft.APPROACH_M)
    g = inverse(leg.start, leg.target)
    target = s if leg.loop_back else direct(s, g.azimuth1_deg, g.distance_m)
    moved = ft.Leg(ENTRY, s, leg.heading_deg, target.with_alt(task_alt), leg.task, leg.loop_back)
    path = ft.plan_leg(moved, perf)
    frame = LocalFrame(target)
    items = [_item(0, s), _item(1, a), _item(2, direct(s, leg.heading_deg, WP_RADIUS_M))]
    items += [_item(3 + k, frame.from_enu(p.east_m, p.north_m).with_alt(task_alt)) for k, p in enumerate(path.points)]
    task_seq = len(items) - 1
    items.append(_item(len(items), target.with_alt(task_alt), MavCmd.NAV_LOITER_UNLIM))
    # item 1 current before the new mission arrives: ArduPlane keeps its index across an upload, and the old index read
    # against the new mission would count its first items as passed at once
    d.set_current(VEHICLE, 1)
    d.upload_and_verify(VEHICLE, items, attack_fallback=False)
    d.start(VEHICLE, arm=False)
    t0 = t1 = alt = math.nan
    deadline = time.monotonic() + timeout_s
    while math.isnan(t1):
        if time.monotonic() > deadline:
            raise SystemExit(f"leg not flown within {timeout_s:.0f} s of wall time")
        for ev in d.poll(0.05):
            if ev.kind is EventKind.ITEM_PASSED and ev.seq == 2:
                t0 = ev.vehicle_time_s
            elif ev.kind is EventKind.ITEM_PASSED and ev.seq == task_seq and ev.vehicle_time_s > t0:
                t1, alt = ev.vehicle_time_s, ev.alt_m
    return moved, path.time_s, t1 - t0, alt - task_alt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--legs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--speedup", type=float, default=10.0)
    args = ap.parse_args()
    check_sitl()
    perf = leg_performance()
    legs = ft.random_legs([ENTRY], args.legs, args.seed, wind_max_m_s=0.0)
    wall0 = time.monotonic()
    errors: list[float] = []
    with start_sitl(HOME, speedup=args.speedup) as sp, Dispatcher(telemetry_hz=10.0) as d:
        d.connect(VEHICLE, sp.address, timeout_s=60.0)
        take_off(d, 150.0)
        d.change_speed(VEHICLE, dict(autopilot_entry(ENTRY).params)["AIRSPEED_CRUISE"])  # the cruise it was measured at
        print(f"{'leg':>3} {'kind':<11} {'km':>5} {'dh m':>6} {'model s':>8} {'flown s':>8} {'error':>7} {'height off':>10}")
        for k, leg in enumerate(legs):
            moved, model_s, flown_s, off_m = fly(d, leg, perf, 600.0)
            err = (model_s - flown_s) / flown_s
            errors.append(err)
            kind = "turnaround" if leg.loop_back else leg.task.label
            km = inverse(moved.start, moved.target).distance_m / 1000.0
            print(f"{k:>3} {kind:<11} {km:>5.2f} {moved.target.alt_m - moved.start.alt_m:>6.0f} {model_s:>8.1f} {flown_s:>8.1f} "
                  f"{100 * err:>6.2f}% {off_m:>9.1f}m", flush=True)
    med = statistics.median(abs(e) for e in errors)
    worst = max(abs(e) for e in errors)
    print(f"arduplane-sitl entry vs ArduPlane 4.5.6 SITL, {len(errors)} random legs (seed {args.seed}, calm air, speedup "
          f"{args.speedup:g}): median |error| {100 * med:.2f} %, max {100 * worst:.2f} %, mean {100 * statistics.fmean(errors):+.2f} % "
          f"(acceptance: median <= 2 %, max <= 5 %); {time.monotonic() - wall0:.0f} s wall; load {os.getloadavg()[0]:.2f}")
    return 0 if med <= 0.02 and worst <= 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
