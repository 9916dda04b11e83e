"""Prints how ArduPlane SITL flies what avops plans (issue 16): `--legs N`, the shipped `arduplane-sitl` entry's leg-time
error against SITL flying the same legs (acceptance 2); `--scenario`, `avops run examples/sitl.toml` over seeds in the
scenario's wind and in calm air, tasks inside window and height and |executed - planned| per run and overall (acceptance 1)."""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dynamics import flight_time as ft  # noqa: E402
from dynamics.aircraft import autopilot_entry  # noqa: E402
from dynamics.geodesy import GeoPoint, LocalFrame, direct, inverse  # noqa: E402
from dynamics.task_geometry import ACCEPTANCE_RADIUS_M, LegPerformance  # noqa: E402
from mission.characterise import VEHICLE, take_off  # noqa: E402
from mission.dispatch import Dispatcher, EventKind  # noqa: E402
from mission.items import MavCmd, location_item  # noqa: E402
from mission.errors import MissionError  # noqa: E402
from mission.run import RunOptions, run_scenario  # noqa: E402
from mission.sitl import SitlHome, check_sitl, start_sitl  # noqa: E402

ENTRY = "arduplane-sitl"
HOME = SitlHome(47.0, 8.0, 500.0, 0.0)
#: the random legs' heights (600-900 m, attacks down to 350 m) lifted so that every task is 100 m or more above home; they
#: then lie about the entry's cruise altitude (1000 m): ArduPlane holds an equivalent airspeed, its true one grows with height
ALT_SHIFT_M = 250.0
#: ArduPlane passes a waypoint its acceptance radius (param2, as avops's missions give every waypoint) short of it: the
#: leg's start item is put this far past the start. Without param2 it takes WP_RADIUS scaled by the turn to the next leg
#: (a straight-on pass: 0 m), which moved both ends of a leg by up to 2 s (33 m at the start, 19 m at the task)
WP_RADIUS_M = ACCEPTANCE_RADIUS_M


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
    items = [location_item(0, s), location_item(1, a), location_item(2, direct(s, leg.heading_deg, WP_RADIUS_M))]
    items += [location_item(3 + k, frame.from_enu(p.east_m, p.north_m).with_alt(task_alt)) for k, p in enumerate(path.points)]
    task_seq = len(items) - 1
    items.append(location_item(len(items), target.with_alt(task_alt), MavCmd.NAV_LOITER_UNLIM))
    d.fly_mission_in_auto(VEHICLE, items)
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


SCENARIO = ROOT / "examples" / "sitl.toml"


def fly_scenario(seed: int, calm: bool, sitl_dir: Path | None, keep: Path | None = None) -> tuple[int, list[dict[str, Any]], float]:
    """One `avops run` of SCENARIO with `seed` (calm: wind 0, no turbulence): (exit code, the report's tasks, wall s).
    `keep`: the run's MCAP is written there as {wind|calm}-{seed}.mcap (else into a temporary folder)."""
    wall0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="avops-sitl-bench-") as tmp:
        out = (keep / f"{'calm' if calm else 'wind'}-{seed}.mcap") if keep is not None else Path(tmp) / "run.mcap"
        opts = RunOptions(out_path=out, seed=seed, progress=False, sitl_dir=sitl_dir,
                          wind_speed_m_s=0.0 if calm else None, turbulence="none" if calm else None)
        try:
            result = run_scenario(SCENARIO, opts)
        except MissionError as exc:
            print(f"seed {seed}: {type(exc).__name__}: {exc}", flush=True)
            return exc.exit_code, [], time.monotonic() - wall0
    return result.exit_code, result.report.get("tasks", []), time.monotonic() - wall0


def _figures(tasks: list[dict[str, Any]]) -> tuple[int, int, list[float], int]:
    """(tasks inside window and height, tasks planned, |executed - planned| / planned of those executed, tasks whose
    precedence or separation broke)."""
    inside = sum(1 for t in tasks if t.get("inside_window") and t.get("inside_height"))
    errors = [abs(t["error_s"]) / t["planned_time_s"] for t in tasks if t.get("error_s") is not None and t["planned_time_s"] > 0]
    return inside, len(tasks), errors, sum(1 for t in tasks if t.get("precedence_ok") is False)


def scenario_mode(seeds: int, airs: list[bool], sitl_dir: Path | None, keep: Path | None = None) -> int:
    """Fly SCENARIO over `seeds` seeds in its wind and/or calm (`airs`: calm or not); print per run and overall."""
    check_sitl(sitl_dir)
    print(f"avops run {SCENARIO.relative_to(ROOT)} on ArduPlane SITL; a seed changes the flight-time table's wind draws "
          f"(the plan's times and windows), not SITL's own turbulence")
    print(f"{'air':<5} {'seed':>4} {'exit':>4} {'inside':>12} {'median err':>10} {'max err':>8} {'wall s':>7}  off plan")
    ok = True
    for calm in airs:
        inside_all = planned_all = 0
        errors_all: list[float] = []
        codes: list[int] = []
        broken_runs = 0
        for seed in range(1, seeds + 1):
            code, tasks, wall_s = fly_scenario(seed, calm, sitl_dir, keep)
            inside, planned, errors, broken = _figures(tasks)
            broken_runs += broken > 0
            inside_all, planned_all = inside_all + inside, planned_all + planned
            errors_all += errors
            codes.append(code)
            off = ", ".join(f"{t['target']} {t['task']} ({t['vehicle']}) {t['error_s']:+.1f} s"
                            + ("" if t.get("precedence_ok", True) else " precedence/separation broken")
                            for t in tasks if t.get("error_s") is not None
                            and not (t.get("inside_window") and t.get("inside_height") and t.get("precedence_ok", True)))
            med = f"{100 * statistics.median(errors):.2f}%" if errors else "-"
            worst = f"{100 * max(errors):.2f}%" if errors else "-"
            print(f"{'calm' if calm else 'wind':<5} {seed:>4} {code:>4} {inside:>3}/{planned:<3} {100 * inside / max(1, planned):>3.0f}% {med:>10} {worst:>8} {wall_s:>7.0f}  {off}",
                  flush=True)
            print("           every task, executed - planned: " + ", ".join(
                f"{t['target']} {t['task']} ({t['vehicle']}) {t['error_s']:+.1f} s / {t['planned_time_s']:.0f} s"
                for t in tasks if t.get("error_s") is not None), flush=True)
        share = inside_all / planned_all if planned_all else 0.0
        med_all = statistics.median(errors_all) if errors_all else math.inf
        print(f"{'calm' if calm else 'wind'} overall: {inside_all}/{planned_all} tasks inside window and height "
              f"({100 * share:.0f} %), median |executed - planned| {100 * med_all:.2f} %, max "
              f"{100 * max(errors_all, default=math.inf):.2f} % of planned; precedence or separation broken in "
              f"{broken_runs} of {len(codes)} runs; exit codes {codes}")
        ok = ok and all(c == 0 for c in codes) and broken_runs == 0 and (med_all <= 0.02 if calm else share >= 0.9)
    print(f"acceptance 1 ({' and '.join('calm' if c else 'wind' for c in airs)}): >= 90 % inside window and height in "
          f"wind, median <= 2 % calm, precedence and separation held, every exit 0: "
          f"{'met' if ok else 'NOT met'}; load {os.getloadavg()[0]:.2f}")
    return 0 if ok else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--legs", type=int, default=30, help="fly N random legs on one SITL instance (default mode)")
    mode.add_argument("--scenario", action="store_true", help="fly examples/sitl.toml over --seeds seeds, in wind and calm")
    ap.add_argument("--seeds", type=int, default=5, help="with --scenario: seeds 1..N of each air")
    ap.add_argument("--air", choices=("both", "wind", "calm"), default="both",
                    help="with --scenario: the scenario's wind, calm (--calm: wind 0, no turbulence) or both")
    ap.add_argument("--calm", action="store_const", const="calm", dest="air", help="with --scenario: calm air only")
    ap.add_argument("--only", default=None, metavar="K,K", help="with --legs: fly only these of the N legs (0-based)")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--sitl-dir", type=Path, default=None, help="ArduPlane SITL folder (default: $AVOPS_SITL_DIR, else ../shared/sitl)")
    ap.add_argument("--keep", type=Path, default=None, help="with --scenario: write each run's MCAP into this folder")
    args = ap.parse_args()
    if args.scenario:
        airs = {"both": [False, True], "wind": [False], "calm": [True]}[args.air]
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
        return scenario_mode(args.seeds, airs, args.sitl_dir, args.keep)
    check_sitl(args.sitl_dir)
    perf = ft.leg_performance(ENTRY)
    legs = ft.random_legs([ENTRY], args.legs, args.seed, wind_max_m_s=0.0)
    wall0 = time.monotonic()
    errors: list[float] = []
    with start_sitl(HOME, speedup=args.speedup, directory=args.sitl_dir) as sp, Dispatcher(telemetry_hz=10.0) as d:
        d.connect(VEHICLE, sp.address, timeout_s=60.0)
        take_off(d, 150.0)
        d.change_speed(VEHICLE, dict(autopilot_entry(ENTRY).params)["AIRSPEED_CRUISE"])  # the cruise it was measured at
        print(f"{'leg':>3} {'kind':<11} {'km':>5} {'dh m':>6} {'model s':>8} {'flown s':>8} {'error':>7} {'height off':>10}")
        only = None if args.only is None else {int(k) for k in args.only.split(",")}
        for k, leg in enumerate(legs):
            if only is not None and k not in only:
                continue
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
