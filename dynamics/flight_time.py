"""Flight-time tables (FORMULATION.md): legs timed by a Dubins-in-wind model or by JSBSim flights, as triangles.

Usage::

    from dynamics.flight_time import (Environment, Method, TargetSite, TaskHeights, VehicleStart,
                                      build_table)
    from dynamics.geodesy import GeoPoint

    vehicles = [VehicleStart("uav1", "c172p", GeoPoint(47.0, 7.95, 600.0), heading_deg=90.0)]
    targets = [TargetSite("t1", GeoPoint(47.0, 8.0, 400.0))]
    table = build_table(vehicles, targets, environment=Environment(wind_speed_m_s=4.0, wind_from_deg=270.0),
                        method=Method.MODEL, samples=8, seed=1)      # a JSON-ready dict, seconds

The same call serves replanning: pass the surviving vehicles' *current* states (position,
altitude, heading, remaining endurance, their original `altitude_slot`) and the targets that still
have tasks; the table's time 0 is then "now".

A leg (`Leg`) starts at node i, in steady level flight at the node's altitude with a given
heading (nose), and ends when task k is done at target j:

- classify / verify: the aircraft passes over j (crosses the line through j perpendicular to its
  final straight) at the task altitude, `target alt + agl + (slot - 1) * altitude_step_m`;
- attack: the same pass at the attack altitude (terminal);
- turnaround `[j][j]` (attack right after classifying j): the start is over j at the classify
  altitude with the heading of arrival there, and the aircraft loops back by a teardrop.

Both methods fly the same plan (`plan_leg`): the minimum-time turn-then-straight Dubins path to
the point in the steady wind (`dynamics.dubins.path_to_point_in_wind`) at the aircraft's
characterised true airspeed and turn radius. When that path is too short for the altitude change
at the guidance's climb/sink rate (descending to an attack height, typically), the aircraft passes
over j off height and comes back by a teardrop whose outbound straight is stretched to the need;
a turnaround is such a teardrop from the start (outbound at least two turn radii). The time
grows continuously with the height to lose beyond that point, never by whole loops.

- `Method.MODEL` evaluates that plan: the characterised turn (turn rate at the bank limit, plus a
  turn-entry lag fitted to JSBSim flights, `turn_entry_lag_s`) and climb/sink rates; no JSBSim.
- `Method.SIMULATE` flies it in JSBSim with `dynamics.guidance.Pilot`: an 800 m approach to the
  node on the arrival heading (so the leg starts in settled flight, not from a trim), the turns
  by bank-limited heading hold, the straights by the leg-following vector field, ending at the
  interpolated crossing time. Legs run in a process pool.

Triangles (l, m, u) - see README, "Flight times": the spread covers the possible arrival headings
at node i and seeded draws of the wind (speed and direction around the forecast) and of
turbulence: m is the median over arrival headings of the time in the forecast wind; l and u are
the lowest and highest, over arrival headings, of a normal 99% prediction interval fitted to the
wind/turbulence samples (Student t, so small N widens it), widened by the method's relative
margin (the model's measured error against JSBSim and the turbulence it cannot fly).
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import functools
import json
import logging
import math
import os
import random
import statistics
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

from dynamics import dubins
from dynamics.errors import DynamicsError, DynamicsInputError
from dynamics.fdm import Turbulence
from dynamics.geodesy import GeoPoint, LocalFrame, direct, inverse
from dynamics.task_geometry import (ACCEPTANCE_RADIUS_M, SMALL_TURN_DEG, LegPath, LegPerformance, PointKind, Task,
                                    TaskHeights, Visit, accepted_at, alt_tolerance_m, direct_approach, is_turnaround,
                                    leg_path, leg_starts)

log = logging.getLogger(__name__)

#: Length of the straight approach that settles a simulated aircraft before the node.
APPROACH_M = 800.0
#: Relative margin on [l, u] per method: the model's error against JSBSim (benchmarks/flight_times.py
#: measures it) and, for simulate, a small allowance for turbulence seeds not drawn.
MODEL_MARGIN = 0.03
SIMULATE_MARGIN = 0.01
#: Extra relative margin when the model method cannot fly turbulence: per intensity.
TURBULENCE_MARGIN = {"none": 0.0, "light": 0.01, "moderate": 0.025}
#: Two-sided coverage of the fitted prediction interval for one arrival heading.
PREDICTION_COVERAGE = 0.99


class Method(enum.Enum):
    """How a leg is timed: the characterised model, or a JSBSim flight."""

    MODEL = "model"
    SIMULATE = "simulate"

    @classmethod
    def parse(cls, value: str | Method) -> Method:
        """The member for 'model' or 'simulate'; DynamicsInputError names the choices."""
        if isinstance(value, Method):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise DynamicsInputError(f"method: expected 'model' or 'simulate', found {value!r}") from None


@dataclass(frozen=True)
class Environment:
    """The scenario's atmosphere and how uncertain it is.

    wind_speed_m_s / wind_from_deg: the forecast steady wind (blowing FROM, degrees true);
    turbulence: 'none', 'light' or 'moderate'; each sample draws the wind speed from a normal
    around the forecast with sd `wind_speed_sd_m_s` (truncated at 0) and its direction with sd
    `wind_from_sd_deg`.
    """

    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    wind_speed_sd_m_s: float = 1.0
    wind_from_sd_deg: float = 15.0

    def __post_init__(self) -> None:
        for name in ("wind_speed_m_s", "wind_speed_sd_m_s", "wind_from_sd_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise DynamicsInputError(f"environment.{name}: expected a finite number >= 0, found {v!r}")
        if not math.isfinite(self.wind_from_deg):
            raise DynamicsInputError(f"environment.wind_from_deg: expected a finite direction, found {self.wind_from_deg!r}")
        turbulence = getattr(self.turbulence, "value", self.turbulence)
        if turbulence not in [t.value for t in Turbulence]:
            raise DynamicsInputError(f"environment.turbulence: expected one of {[t.value for t in Turbulence]}, found {self.turbulence!r}")
        object.__setattr__(self, "turbulence", turbulence)

    def draw(self, rng: random.Random) -> tuple[float, float]:
        """One (wind_speed_m_s, wind_from_deg) draw."""
        speed = max(0.0, rng.gauss(self.wind_speed_m_s, self.wind_speed_sd_m_s))
        return speed, (self.wind_from_deg + rng.gauss(0.0, self.wind_from_sd_deg)) % 360.0


@dataclass(frozen=True)
class VehicleStart:
    """A vehicle where a table starts it: airborne at `position` (alt MSL) with `heading_deg` (nose).

    endurance_s: time it may still fly (None: from its fuel where the aircraft model has it,
    else unlimited); altitude_slot: 1-based slot for the altitude step (None: its index + 1; keep
    the original slot when replanning so two vehicles never share a height).
    """

    name: str
    aircraft: str
    position: GeoPoint
    heading_deg: float
    endurance_s: float | None = None
    altitude_slot: int | None = None


@dataclass(frozen=True)
class TargetSite:
    """A target: name and position (altitude MSL of the ground there)."""

    name: str
    position: GeoPoint


@dataclass(frozen=True)
class Leg:
    """One timed flight: from `start` (alt = start altitude) with `heading_deg` to the task at `target`.

    target.alt_m is the task altitude; loop_back marks the turnaround (start where the classify of the
    same target was accepted, `task_geometry.accepted_at`);
    wind/turbulence are this draw's; seed seeds the turbulence.
    """

    aircraft: str
    start: GeoPoint
    heading_deg: float
    target: GeoPoint
    task: Task
    loop_back: bool = False
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    seed: int = 0


@dataclass(frozen=True)
class LegTime:
    """The outcome of a leg: time_s, the heading (nose) on arrival, how many passes over the target
    it took (2: too short for the altitude change, came back) and the path words flown."""

    time_s: float
    arrival_heading_deg: float
    passes: int
    words: str


# --- aircraft performance for legs -----------------------------------------------------------


_PERF_CACHE: dict[tuple[str, str], LegPerformance] = {}


def leg_performance(aircraft: str, turbulence: str = "none") -> LegPerformance:
    """The leg performance of a registered aircraft in `turbulence` (none, light, moderate): its characterised
    Performance (dynamics.aircraft) with the mean airspeed it makes good at the cruise command there, and its
    turn-entry lag (this module's calibration data); cached per process."""
    key = (aircraft, turbulence)
    perf = _PERF_CACHE.get(key)
    if perf is None:
        calm = _PERF_CACHE.get((aircraft, "none"))
        if calm is None:
            calm = _PERF_CACHE[(aircraft, "none")] = replace(_registry_performance(aircraft), turn_entry_lag_s=turn_entry_lag_s(aircraft))
        if turbulence == "none":
            return calm
        from dynamics import aircraft as registry

        flown = registry.performance(aircraft).turbulence_tas_m_s(turbulence)
        perf = _PERF_CACHE[key] = replace(calm, airspeed_ratio=flown / calm.tas_m_s).at_airspeed(calm.tas_m_s)
    return perf


def _registry_performance(name: str) -> LegPerformance:
    """LegPerformance from the registry alone (no turn-entry lag)."""
    from dynamics import aircraft as registry

    ac = registry.get_aircraft(name)
    perf = registry.performance(name)
    return LegPerformance(
        aircraft=ac.name,
        tas_m_s=perf.cruise_tas_m_s,
        turn_rate_deg_s=perf.turn_rate_deg_s,
        turn_entry_lag_s=0.0,
        climb_rate_m_s=perf.climb_rate_m_s,
        sink_rate_m_s=perf.sink_rate_m_s,
        loiter_radius_m=ac.loiter_radius_m,
    )


@functools.lru_cache(maxsize=65536)
def _offset_m(target_lat: float, target_lon: float, lat: float, lon: float) -> tuple[float, float]:
    """(east_m, north_m) of a point in the target's local frame (cached: a table's legs share them)."""
    return LocalFrame(GeoPoint(target_lat, target_lon)).to_enu_deg(lat, lon)


def _leg_pose(leg: Leg) -> tuple[dubins.Pose, float, float]:
    """The leg's start pose in the target-centred frame and the wind (east, north) in m/s."""
    e, n = _offset_m(leg.target.lat_deg, leg.target.lon_deg, leg.start.lat_deg, leg.start.lon_deg)
    we, wn = dubins.wind_vector_m_s(leg.wind_speed_m_s, leg.wind_from_deg)
    return dubins.Pose(e, n, leg.heading_deg % 360.0), we, wn


def plan_leg(leg: Leg, perf: LegPerformance | None = None) -> LegPath:
    """The waypoints a leg flies and their model times (`dynamics.task_geometry.leg_path`; both
    methods fly this plan)."""
    perf = perf or leg_performance(leg.aircraft, leg.turbulence)
    pose, we, wn = _leg_pose(leg)
    return leg_path(pose, leg.start.alt_m, leg.target.alt_m, perf, we, wn, turnaround=leg.loop_back)


def model_leg_time(leg: Leg, perf: LegPerformance | None = None) -> LegTime:
    """Time a leg with the characterised performance and Dubins paths in wind (no JSBSim).

    `perf` overrides the aircraft's LegPerformance (calibration uses it)."""
    path = plan_leg(leg, perf)
    return LegTime(path.time_s, path.end.heading_deg, path.passes, "+".join(p.words for p in path.points))


# --- JSBSim flights ---------------------------------------------------------------------------


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _air_course_deg(heading_deg: float, v: float, we: float, wn: float) -> float:
    th = math.radians(90.0 - heading_deg)
    return math.degrees(math.atan2(v * math.cos(th) + we, v * math.sin(th) + wn)) % 360.0


def simulate_leg_time(leg: Leg, perf: LegPerformance | None = None) -> LegTime:
    """Fly a leg's waypoints (`plan_leg`) in JSBSim with the guidance; the time to the task's acceptance.

    The waypoints are the model's; the flight is JSBSim's. Each waypoint is flown to from the state
    where the last one was accepted: the turn planned from there (bank-limited heading hold in the
    planned direction), then leg following to the point, until it comes within the acceptance
    radius or crosses the line through it square to the leg. The task counts when accepted within
    the vertical tolerance of the task altitude; a pass off height flies the loop back again."""
    from dynamics import aircraft as registry
    from dynamics.fdm import Atmosphere, Fdm, Turbulence
    from dynamics.guidance import Pilot

    perf = perf or leg_performance(leg.aircraft, leg.turbulence)
    ac = registry.jsbsim_aircraft(leg.aircraft)  # an autopilot's entry has no JSBSim model: exit 2 with the reason
    v = perf.command_tas_m_s  # JSBSim is told the cruise command; in turbulence it makes good perf.tas_m_s
    frame = LocalFrame(leg.target)
    _, we, wn = _leg_pose(leg)
    node = leg.start
    # approach: a straight whose ground course is that of the wanted heading in this wind
    course = _air_course_deg(leg.heading_deg, v, we, wn)
    back = direct(node, course + 180.0, APPROACH_M)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(leg.wind_speed_m_s, leg.wind_from_deg, Turbulence.parse(leg.turbulence), leg.seed))
    fdm.start_trimmed(back, leg.heading_deg, v, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)
    period = 1.0 / ac.guidance.rate_hz
    pilot.fly_leg(back, node, alt_m=leg.start.alt_m, airspeed_m_s=v)
    t0 = pilot.run_until_leg_done(max_duration_s=4.0 * APPROACH_M / v + 60.0).event_time_s
    task_alt = leg.target.alt_m
    planned = plan_leg(leg, perf)
    points = list(planned.points)
    words: list[str] = []
    passes = 0
    k = 0
    while True:
        pt = points[k]
        goal = frame.from_enu(pt.east_m, pt.north_m).with_alt(task_alt)
        s = pilot.status()
        e, n = frame.to_enu_deg(s.lat_deg, s.lon_deg)
        a = direct_approach(dubins.Pose(e - pt.east_m, n - pt.north_m, s.heading_deg), perf, we, wn)
        words.append(a.path.air_path.word.value)
        path = a.path.air_path
        first = path.word.turns[0]
        if first is not dubins.Turn.STRAIGHT and path.turn_angles_deg[0] >= SMALL_TURN_DEG:
            end_heading = path.pose_at(path.segments_m[0]).heading_deg
            _turn_to(pilot, fdm, period, -1.0 if first is dubins.Turn.LEFT else 1.0, path.turn_angles_deg[0], end_heading, task_alt, v)
        pilot.fly_leg(None, goal, alt_m=task_alt, airspeed_m_s=v)
        done = pilot.step_until(lambda st: st.leg_done or inverse(GeoPoint(st.lat_deg, st.lon_deg), goal).distance_m <= ACCEPTANCE_RADIUS_M,
                                max_duration_s=4.0 * (a.time_s + 60.0))
        if pt.kind is not PointKind.TASK and pt.kind is not PointKind.APPROACH:
            k += 1
            continue
        passes += 1
        if pt.kind is PointKind.TASK and abs(done.alt_m - task_alt) <= alt_tolerance_m(leg.turbulence):
            return LegTime(done.time_s - t0, done.heading_deg, passes, "+".join(words))
        if passes >= planned.passes + 3:
            raise DynamicsError(
                f"{leg.aircraft}: {leg.task.label} leg not at {task_alt:.0f} m after {passes} passes (at {done.alt_m:.0f} m)"
            )
        if pt.kind is PointKind.TASK:
            # off height where the plan had it on: the loop back once more, planned from here
            log.debug("pass %d at %.0f m, %.0f m off the task altitude: looping back", passes, done.alt_m, done.alt_m - task_alt)
            ee, nn = frame.to_enu_deg(done.lat_deg, done.lon_deg)
            extra = leg_path(dubins.Pose(ee, nn, done.heading_deg), done.alt_m, task_alt, perf, we, wn, turnaround=True)
            points = points[: k + 1] + list(extra.points)
        k += 1


def _turn_to(pilot, fdm, period_s: float, sign: float, arc_deg: float, end_heading_deg: float, alt_m: float, v: float) -> None:  # type: ignore[no-untyped-def]
    """Turn `arc_deg` in direction `sign` (+1 right) by heading hold, until within SMALL_TURN_DEG of the end."""
    turned = 0.0
    prev = math.degrees(fdm.heading_rad)
    # beyond 170 deg to go the heading hold would take the short way round: lead it in steps
    while arc_deg - turned > 170.0:
        pilot.fly_heading(prev + sign * 120.0, alt_m=alt_m, airspeed_m_s=v)
        pilot.step(period_s)
        h = math.degrees(fdm.heading_rad)
        turned += sign * _wrap_deg(h - prev)
        prev = h
    pilot.fly_heading(end_heading_deg, alt_m=alt_m, airspeed_m_s=v)
    if abs(_wrap_deg(math.degrees(fdm.heading_rad) - end_heading_deg)) > SMALL_TURN_DEG:
        pilot.step_until(lambda st: abs(_wrap_deg(st.heading_deg - end_heading_deg)) <= SMALL_TURN_DEG, max_duration_s=600.0)


# --- calibration: the turn-entry lag ----------------------------------------------------------

#: Committed calibration data of this module (keyed by JSBSim version, then aircraft).
CALIBRATION_PATH = Path(__file__).with_name("flight_time_data.json")
CALIBRATION_FORMAT = 1
_CALIBRATION_FILE_NAME = "flight_time_data.json"
_LAG_MEMO: dict[str, float] = {}


def calibration_legs(aircraft: str, count: int, seed: int, *, wind_max_m_s: float = 10.0) -> list[Leg]:
    """`count` seeded random level legs (2-5 km, any headings, wind 0..wind_max_m_s) for `aircraft`."""
    from dynamics import aircraft as registry

    ac = registry.get_aircraft(aircraft)
    rng = random.Random(f"{aircraft}:{seed}")
    legs = []
    for _ in range(count):
        start = GeoPoint(47.0 + rng.uniform(-0.05, 0.05), 8.0 + rng.uniform(-0.05, 0.05), 600.0 + rng.uniform(0.0, 400.0))
        target = direct(start, rng.uniform(0.0, 360.0), rng.uniform(2000.0, 5000.0))
        legs.append(
            Leg(ac.name, start, rng.uniform(0.0, 360.0), target.with_alt(start.alt_m), Task.CLASSIFY, False,
                rng.uniform(0.0, wind_max_m_s), rng.uniform(0.0, 360.0), "none", rng.randrange(2**31))
        )
    return legs


def random_legs(aircraft: Sequence[str], count: int, seed: int, *, wind_max_m_s: float = 10.0, turbulence: str = "none") -> list[Leg]:
    """`count` seeded random legs like those of tables, cycling through `aircraft`: classify/verify
    passes 1.5-6 km away with -60..+60 m of height change, attacks with 150-250 m of descent, and
    one in six a turnaround (170-230 m down); any heading, wind 0..wind_max_m_s from anywhere."""
    rng = random.Random(f"random-legs:{seed}")
    legs = []
    for k in range(count):
        ac = aircraft[k % len(aircraft)]
        start = GeoPoint(47.0 + rng.uniform(-0.05, 0.05), 8.0 + rng.uniform(-0.05, 0.05), rng.uniform(600.0, 900.0))
        loop = rng.random() < 1.0 / 6.0
        task = Task.ATTACK if loop else rng.choice(list(Task))
        if loop:
            target, dh = start, -rng.uniform(170.0, 230.0)
        else:
            target = direct(start, rng.uniform(0.0, 360.0), rng.uniform(1500.0, 6000.0))
            dh = -rng.uniform(150.0, 250.0) if task is Task.ATTACK else rng.uniform(-60.0, 60.0)
        legs.append(
            Leg(ac, start, rng.uniform(0.0, 360.0), target.with_alt(start.alt_m + dh), task, loop,
                rng.uniform(0.0, wind_max_m_s), rng.uniform(0.0, 360.0), turbulence, rng.randrange(2**31))
        )
    return legs


def characterise_turn_entry(aircraft: str, legs: int = 16, seed: int = 0) -> float:
    """Fly `legs` calibration legs in JSBSim and fit the turn-entry lag (s) that makes the model's
    times best match (least squares on relative error, lag searched on a 0.02 s grid in [0, 4])."""
    base = _registry_performance(aircraft)
    sample = calibration_legs(base.aircraft, legs, seed)
    flown = [simulate_leg_time(leg, base).time_s for leg in sample]
    best = (math.inf, 0.0)
    for k in range(201):
        perf = replace(base, turn_entry_lag_s=0.02 * k)
        err = sum(((model_leg_time(leg, perf).time_s - t) / t) ** 2 for leg, t in zip(sample, flown))
        best = min(best, (err, round(0.02 * k, 2)))
    log.info("%s: turn-entry lag %.2f s (rms relative error %.3f%%)", aircraft, best[1], 100 * math.sqrt(best[0] / legs))
    return best[1]


def _calibration_key(aircraft: str) -> tuple[str, str]:
    from dynamics import aircraft as registry
    from dynamics.fdm import JSBSIM_VERSION

    ac = registry.get_aircraft(aircraft)
    return JSBSIM_VERSION, f"{ac.name}:{ac.digest()}"


def _read_calibration(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except json.JSONDecodeError as exc:
        raise DynamicsInputError(f"{path}: expected flight-time calibration JSON, found invalid JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
        raise DynamicsInputError(f"{path}: expected {{'format': {CALIBRATION_FORMAT}, 'turn_entry_lag_s': {{...}}}}")
    return data.get("turn_entry_lag_s", {})


def _write_calibration(path: Path, table: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CALIBRATION_FORMAT,
        "about": "Turn-entry lag of each aircraft's guidance, fitted by dynamics.flight_time.characterise_turn_entry "
        "to JSBSim flights; keyed by JSBSim version then 'aircraft:digest'. Regenerate: "
        "avops times --calibrate",
        "turn_entry_lag_s": table,
    }
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def turn_entry_lag_s(aircraft: str) -> float:
    """The turn-entry lag of `aircraft`: committed data, else the user cache, else fitted now and cached."""
    memo = _LAG_MEMO.get(aircraft)
    if memo is not None:
        return memo
    from dynamics import aircraft as registry

    entry = registry.autopilot_entry(aircraft)
    if entry is not None:  # measured on its autopilot with its other figures: nothing to fit in JSBSim
        return entry.turn_entry_lag_s
    version, key = _calibration_key(aircraft)
    lag = _read_calibration(CALIBRATION_PATH).get(version, {}).get(key)
    if lag is None:
        from dynamics import aircraft as registry

        cache = registry.cache_dir() / _CALIBRATION_FILE_NAME
        table = _read_calibration(cache)
        lag = table.get(version, {}).get(key)
        if lag is None:
            log.warning("no turn-entry calibration for %s on JSBSim %s: fitting it (cached in %s)", aircraft, version, cache)
            lag = characterise_turn_entry(aircraft)
            table.setdefault(version, {})[key] = lag
            _write_calibration(cache, table)
    _LAG_MEMO[aircraft] = float(lag)
    return float(lag)


def write_calibration(aircraft: Sequence[str], path: Path = CALIBRATION_PATH) -> dict[str, float]:
    """Fit the turn-entry lag of each aircraft and merge it into the committed data file."""
    table = _read_calibration(path)
    out = {}
    for name in aircraft:
        version, key = _calibration_key(name)
        out[name] = table.setdefault(version, {})[key] = characterise_turn_entry(name)
        _LAG_MEMO.pop(name, None)
        for level in ("none", "light", "moderate"):
            _PERF_CACHE.pop((name, level), None)
    _write_calibration(path, table)
    return out


# --- many legs, and tables --------------------------------------------------------------------


def leg_times(
    legs: Sequence[Leg],
    method: Method | str = Method.MODEL,
    *,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> list[LegTime]:
    """Time every leg with `method` (simulate: in a pool of `workers` processes), in order.

    progress(done, total) is called as legs finish.
    """
    method = Method.parse(method)
    if method is Method.SIMULATE:
        from dynamics import aircraft as registry

        for name in sorted({leg.aircraft for leg in legs}):
            registry.jsbsim_aircraft(name)  # refused here, before any flight, not in a worker
    total = len(legs)
    out: list[LegTime | None] = [None] * total
    if method is Method.MODEL or workers <= 1 or total <= 1:
        fn = model_leg_time if method is Method.MODEL else simulate_leg_time
        for i, leg in enumerate(legs):
            out[i] = fn(leg)
            if progress is not None:
                progress(i + 1, total)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(simulate_leg_time, leg): i for i, leg in enumerate(legs)}
            from concurrent.futures import as_completed

            for k, fut in enumerate(as_completed(futures)):
                out[futures[fut]] = fut.result()
                if progress is not None:
                    progress(k + 1, total)
    return [o for o in out if o is not None]


@functools.lru_cache(maxsize=256)
def student_t_quantile(p: float, dof: int) -> float:
    """The p-quantile (0.5 < p < 1) of Student's t with `dof` degrees of freedom (Simpson-integrated
    density, bisection; about 1e-6 absolute)."""
    if not (0.5 < p < 1.0) or dof < 1:
        raise DynamicsInputError(f"student_t_quantile: expected 0.5 < p < 1 and dof >= 1, found p={p!r}, dof={dof!r}")
    c = math.exp(math.lgamma((dof + 1) / 2.0) - math.lgamma(dof / 2.0)) / math.sqrt(dof * math.pi)

    def pdf(x: float) -> float:
        return c * (1.0 + x * x / dof) ** (-(dof + 1) / 2.0)

    def cdf(t: float) -> float:
        n = 4000  # even
        h = t / n
        acc = pdf(0.0) + pdf(t) + sum((4.0 if k % 2 else 2.0) * pdf(k * h) for k in range(1, n))
        return 0.5 + acc * h / 3.0

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-7:
            break
    return 0.5 * (lo + hi)


def triangle(
    nominal_s: Sequence[float], samples: Sequence[Sequence[tuple[float, int]]], margin: float
) -> tuple[float, float, float]:
    """(l, m, u) from per-heading nominal times and per-heading sampled (time_s, mode) pairs.

    m: median over headings of the nominal (forecast-wind) times. The samples of one heading fall
    into modes (1: the direct path suffices, 2: it came back by a teardrop for the height), which
    are fitted apart: a normal prediction interval (coverage PREDICTION_COVERAGE) around each mode's
    mean, with the relative spread pooled over every mode of every heading of the entry (Student t
    on the pooled degrees of freedom). l, u: the extremes over headings and modes, widened by the
    relative `margin`; l >= 0 and l <= m <= u always.
    """
    if not nominal_s or len(nominal_s) != len(samples):
        raise DynamicsInputError("triangle: expected one nominal time and one sample list per heading")
    m = statistics.median(nominal_s)
    groups: list[list[float]] = []
    for xs in samples:
        modes: dict[int, list[float]] = {}
        for t, mode in xs:
            modes.setdefault(mode, []).append(t)
        groups.extend(modes.values())
    dof = sum(len(g) - 1 for g in groups)
    ss = sum(sum((x / statistics.fmean(g) - 1.0) ** 2 for x in g) for g in groups if len(g) > 1)
    rel_sd = math.sqrt(ss / dof) if dof > 0 else 0.0
    k = student_t_quantile(0.5 + PREDICTION_COVERAGE / 2.0, dof) if dof > 0 else 0.0
    lows = list(nominal_s)
    highs = list(nominal_s)
    for g in groups:
        mu = statistics.fmean(g)
        half = k * math.sqrt(1.0 + 1.0 / len(g)) * rel_sd * mu
        lows.append(min(min(g), mu - half))
        highs.append(max(max(g), mu + half))
    low = max(0.0, min(lows) * (1.0 - margin))
    high = max(highs) * (1.0 + margin)
    return min(low, m), m, max(high, m)


@dataclass(frozen=True)
class TableEntry:
    """One entry of a table: vehicle index, task, row (start node), column (target), and per arrival
    heading considered the nominal (forecast-wind) leg and the sampled legs."""

    vehicle: int
    task: Task
    row: int
    col: int
    nominal: tuple[Leg, ...]
    samples: tuple[tuple[Leg, ...], ...]


def _dedupe_headings(headings: Iterable[float]) -> tuple[float, ...]:
    out: list[float] = []
    for h in headings:
        h = h % 360.0
        if all(abs(_wrap_deg(h - o)) > 1.0 for o in out):
            out.append(h)
    return tuple(out)


def _pass_alts(heights: TaskHeights, target: GeoPoint, slot: int) -> tuple[float, ...]:
    a = heights.alt_m(target, Task.CLASSIFY, slot)
    b = heights.alt_m(target, Task.VERIFY, slot)
    return (a,) if abs(a - b) < 0.5 else (a, b)


def _flight_key(leg: Leg) -> Leg:
    """The leg as a flight: the task does not change how it is flown (its target height does)."""
    return leg if leg.task is Task.CLASSIFY else replace(leg, task=Task.CLASSIFY)


def _entry_legs(aircraft: str, start: GeoPoint, heading: float, goal: GeoPoint, task: Task, loop: bool,
                environment: Environment, draws: Sequence[tuple[float, float]], seed: int) -> tuple[Leg, tuple[Leg, ...]]:
    """The nominal leg of an entry (the forecast wind) and its sampled legs (`draws`), to the task at `goal`."""
    turb = environment.turbulence
    # the turbulence seed depends on the flight (not on the entry), so entries flying the same
    # leg (classify and verify at one height) share it; no seed matters without turbulence
    geometry = f"{aircraft}|{start}|{heading:.9f}|{goal}|{loop}"
    # the nominal leg: the forecast wind, in the scenario's turbulence (the airspeed it makes good there)
    nom = Leg(aircraft, start, heading, goal, task, loop, environment.wind_speed_m_s, environment.wind_from_deg % 360.0,
              turb, 0 if turb == "none" else zlib.crc32(f"{seed}|nominal|{geometry}".encode()) & 0x7FFFFFFF)
    samp = tuple(
        replace(nom, wind_speed_m_s=ws, wind_from_deg=wf, turbulence=turb,
                seed=0 if turb == "none" else zlib.crc32(f"{seed}|{s}|{geometry}".encode()) & 0x7FFFFFFF)
        for s, (ws, wf) in enumerate(draws)
    )
    return nom, samp


def table_entries(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    samples: int = 8,
    seed: int = 0,
    every_heading: bool = True,
) -> list[TableEntry]:
    """The entries of a table and the legs each is made of (what `build_table` times).

    Arrival headings considered: at a source, the vehicle's heading (it leaves on it: waits are
    flown, not loitered); at a target, the arrival heading of the leg from the vehicle's source
    and of the leg from every other target (itself reached from the source), in the forecast
    wind; with `every_heading` False only the one from the source (a replan's table, whose plan is then
    timed on its routes' own headings: `route_entries`). Start altitudes at a target: the vehicle's
    classify and verify heights there.
    """
    n = len(targets)
    rng = random.Random(seed)
    draws = [environment.draw(rng) for _ in range(samples)]
    turb = environment.turbulence
    nominal_wind = (environment.wind_speed_m_s, environment.wind_from_deg % 360.0)

    entries: list[TableEntry] = []
    for vi, veh in enumerate(vehicles):
        perf = leg_performance(veh.aircraft, turb)
        slot = veh.altitude_slot if veh.altitude_slot is not None else vi + 1
        we, wn = dubins.wind_vector_m_s(*nominal_wind)

        def legs_for(start: GeoPoint, heading: float, tgt: GeoPoint, task: Task, loop: bool) -> tuple[Leg, tuple[Leg, ...]]:
            return _entry_legs(veh.aircraft, start, heading, tgt.with_alt(heights.alt_m(tgt, task, slot)), task, loop,
                               environment, draws, seed)

        # arrival headings at each target: from this vehicle's source, and from every other target
        # (itself reached from the source), all in the forecast wind
        src = veh.position
        arrive_from_src = {
            j: model_leg_time(Leg(veh.aircraft, src, veh.heading_deg, t.position.with_alt(_pass_alts(heights, t.position, slot)[0]), Task.CLASSIFY, False, *nominal_wind, turb)).arrival_heading_deg
            for j, t in enumerate(targets)
        }
        arrivals: dict[int, tuple[float, ...]] = {}
        for j, t in enumerate(targets):
            hs = [arrive_from_src[j]]
            for i, ti in enumerate(targets):
                if i == j or not every_heading:
                    continue
                alt_i = _pass_alts(heights, ti.position, slot)[0]
                leg = Leg(veh.aircraft, accepted_at(ti.position.with_alt(alt_i), arrive_from_src[i], perf, we, wn), arrive_from_src[i], t.position.with_alt(_pass_alts(heights, t.position, slot)[0]), Task.CLASSIFY, False, *nominal_wind, turb)
                hs.append(model_leg_time(leg).arrival_heading_deg)
            arrivals[j] = _dedupe_headings(hs)

        for j, t in enumerate(targets):
            for task in Task:
                # from the source: the known heading
                heads = (veh.heading_deg % 360.0,)
                noms, samps = [], []
                for h in heads:
                    a, b = legs_for(src, h, t.position, task, False)
                    noms.append(a)
                    samps.append(b)
                entries.append(TableEntry(vi, task, n + vi, j, tuple(noms), tuple(samps)))
                # from every target i (for attack also i == j: the turnaround)
                for i, ti in enumerate(targets):
                    if i == j and task is not Task.ATTACK:
                        continue
                    noms, samps = [], []
                    if i == j:
                        starts = [(accepted_at(ti.position.with_alt(heights.alt_m(ti.position, Task.CLASSIFY, slot)), h, perf, we, wn), h) for h in arrivals[i]]
                    else:
                        starts = [(accepted_at(ti.position.with_alt(alt), h, perf, we, wn), h) for alt in _pass_alts(heights, ti.position, slot) for h in arrivals[i]]
                    for start, h in starts:
                        a, b = legs_for(start, h, t.position, task, i == j)
                        noms.append(a)
                        samps.append(b)
                    entries.append(TableEntry(vi, task, i, j, tuple(noms), tuple(samps)))

    return entries


def build_table(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    method: Method | str = Method.MODEL,
    samples: int = 8,
    seed: int = 0,
    separation_s: float = 0.0,
    task_weight: float = 0.0,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    meta: dict | None = None,
    done: Sequence[dict] | None = None,
    clock_s: float | None = None,
    every_heading: bool = True,
) -> dict:
    """The flight-time table of FORMULATION.md (a JSON-ready dict; seconds; triangles; `by_vehicle`).

    Rows: targets 1..n then the vehicles' current positions (sources); columns: targets. Each
    vehicle's matrices fill its own source row and every target row; the others are null, as are
    the classify/verify diagonals. `endurance` lists each vehicle's endurance_s (or what its fuel
    gives) when any is known. `meta` carries names, positions, method, samples, seed, wind and
    the extra `meta` given. For a replanning table pass the current states as `vehicles`, the
    targets still to serve, and the already done tasks and mission clock as `done` (FORMULATION.md
    form, vehicle numbers in the new numbering) and `clock_s`: they are written as given.
    Raises DynamicsInputError on bad input.
    """
    method = Method.parse(method)
    if not vehicles:
        raise DynamicsInputError("vehicles: expected at least one vehicle, found none")
    if not targets:
        raise DynamicsInputError("targets: expected at least one target, found none")
    if not (isinstance(samples, int) and samples >= 1):
        raise DynamicsInputError(f"samples: expected an integer >= 1, found {samples!r}")
    for name, value in (("separation_s", separation_s), ("task_weight", task_weight)):
        if not (math.isfinite(value) and value >= 0.0):
            raise DynamicsInputError(f"{name}: expected a finite number >= 0, found {value!r}")
    n, w = len(targets), len(vehicles)
    turb = environment.turbulence
    entries = table_entries(vehicles, targets, heights=heights, environment=environment, samples=samples, seed=seed,
                            every_heading=every_heading)

    # time every distinct leg once
    # (the task only names a leg: classify and verify at one height are one flight)
    unique: dict[Leg, int] = {}
    for e in entries:
        for leg in (*e.nominal, *(x for s in e.samples for x in s)):
            unique.setdefault(_flight_key(leg), len(unique))
    legs = list(unique)
    times = leg_times(legs, method, workers=workers, progress=progress)
    margin = (MODEL_MARGIN + TURBULENCE_MARGIN[turb]) if method is Method.MODEL else SIMULATE_MARGIN

    by_vehicle = [{task.label: [[None] * n for _ in range(n + w)] for task in Task} for _ in range(w)]
    for e in entries:
        nom = [times[unique[_flight_key(leg)]].time_s for leg in e.nominal]
        smp = [[(times[unique[_flight_key(leg)]].time_s, times[unique[_flight_key(leg)]].passes) for leg in s] for s in e.samples]
        l, m, u = triangle(nom, smp, margin)
        by_vehicle[e.vehicle][e.task.label][e.row][e.col] = [round(l, 3), round(m, 3), round(u, 3)]

    table: dict = {
        "targets": n,
        "vehicles": w,
        "separation": float(separation_s),
        "task_weight": float(task_weight),
        "by_vehicle": by_vehicle,
    }
    endurance = [_endurance_s(v) for v in vehicles]
    if any(e is not None for e in endurance):
        table["endurance"] = [UNLIMITED_ENDURANCE_S if e is None else float(e) for e in endurance]
    if done:
        table["done"] = [dict(d) for d in done]
    if clock_s is not None:
        table["clock_s"] = float(clock_s)
    table["meta"] = {
        **(meta or {}),
        "units": "s",
        "method": method.value,
        "samples": samples,
        "seed": seed,
        "margin": margin,
        "arrival_headings": "every" if every_heading else "source",
        "environment": {
            "wind_speed_m_s": environment.wind_speed_m_s,
            "wind_from_deg": environment.wind_from_deg,
            "turbulence": turb,
            "wind_speed_sd_m_s": environment.wind_speed_sd_m_s,
            "wind_from_sd_deg": environment.wind_from_sd_deg,
        },
        "heights": dataclasses.asdict(heights),
        "targets": [{"name": t.name, "position": _pos(t.position)} for t in targets],
        "vehicles": [
            {
                "name": v.name,
                "aircraft": v.aircraft,
                "position": _pos(v.position),
                "heading_deg": v.heading_deg,
                "altitude_slot": v.altitude_slot if v.altitude_slot is not None else i + 1,
                "endurance_s": endurance[i],
            }
            for i, v in enumerate(vehicles)
        ],
        "legs": len(legs),
        "how": (
            "each entry [l, m, u] seconds: m = median over the arrival headings considered of the leg time in the "
            "forecast wind; l, u = extremes over those headings of a normal 99% prediction interval fitted to "
            f"{samples} seeded wind/turbulence draws, widened by {margin:.1%}; times from "
            + ("characterised performance and Dubins paths in wind" if method is Method.MODEL else "JSBSim flights with avops guidance")
        ),
    }
    return table


@dataclass(frozen=True)
class RouteStop:
    """One visit of a planned route in a table's numbering: the target (0-based), the task, the plan's time (s)."""

    target: int
    task: Task
    planned_time_s: float | None = None


RouteKey = tuple[int, Task, int, int]  # (vehicle, task, row, column) of a table entry, as `by_vehicle` holds it


def route_entries(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    routes: Sequence[Sequence[RouteStop]],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    samples: int = 8,
    seed: int = 0,
    start_time_s: float = 0.0,
) -> dict[RouteKey, tuple[float, float, float]]:
    """The entries planned routes fly from a target, each leg timed from where and on what nose heading its
    route starts it (`task_geometry.leg_starts`: the previous visit's acceptance, after that leg's waits, detours
    and loops), not over the arrival headings a table can foresee there (a T-6's 1 km turns make a leg's time
    depend on that heading by half a minute). `routes[v]` is vehicle v's route (the table's vehicles and targets,
    in its order); legs from a source are left out (the table's own entry starts on the vehicle's heading). The
    model method and the table's wind and turbulence draws (same `samples`, `seed`): a triangle as `build_table`
    makes one, over the one heading. Raises DynamicsInputError on a route of an unknown vehicle or target."""
    if len(routes) > len(vehicles):
        raise DynamicsInputError(f"routes: expected at most {len(vehicles)} (one per vehicle), found {len(routes)}")
    rng = random.Random(seed)
    draws = [environment.draw(rng) for _ in range(samples)]
    wanted: list[tuple[RouteKey, Leg, tuple[Leg, ...]]] = []
    for vi, (veh, stops) in enumerate(zip(vehicles, routes)):
        if any(not 0 <= stop.target < len(targets) for stop in stops):
            raise DynamicsInputError(f"routes[{vi}]: a target outside 0..{len(targets) - 1}")
        slot = veh.altitude_slot if veh.altitude_slot is not None else vi + 1
        perf = leg_performance(veh.aircraft, environment.turbulence)
        visits = [Visit(targets[s.target].position, s.task, heights.alt_m(targets[s.target].position, s.task, slot),
                        s.planned_time_s) for s in stops]
        starts = leg_starts(veh.position, veh.heading_deg, visits, perf, environment.wind_speed_m_s,
                            environment.wind_from_deg, start_time_s)
        for q in range(1, len(stops)):
            (start, heading), visit = starts[q], visits[q]
            nom, samp = _entry_legs(veh.aircraft, start, heading, visit.target.with_alt(visit.alt_m), visit.task,
                                    is_turnaround(visits[q - 1], visit), environment, draws, seed)
            wanted.append(((vi, stops[q].task, stops[q - 1].target, stops[q].target), nom, samp))
    unique: dict[Leg, int] = {}
    for _, nom, samp in wanted:
        for leg in (nom, *samp):
            unique.setdefault(_flight_key(leg), len(unique))
    times = leg_times(list(unique), Method.MODEL)
    margin = MODEL_MARGIN + TURBULENCE_MARGIN[environment.turbulence]

    def timed(leg: Leg) -> LegTime:
        return times[unique[_flight_key(leg)]]

    return {key: triangle([timed(nom).time_s], [[(timed(x).time_s, timed(x).passes) for x in samp]], margin)
            for key, nom, samp in wanted}


def with_route_entries(table: dict, entries: dict[RouteKey, tuple[float, float, float]]) -> dict:
    """A copy of `table` (build_table's) with `entries` (`route_entries`) in place of its own; its meta counts them."""
    out = copy.deepcopy(table)
    for (v, task, row, col), (l, m, u) in entries.items():
        out["by_vehicle"][v][task.label][row][col] = [round(l, 3), round(m, 3), round(u, 3)]
    out.setdefault("meta", {})["route_entries"] = len(entries)
    return out


#: Endurance written for a vehicle whose endurance is unknown when others' are known (seconds).
UNLIMITED_ENDURANCE_S = 1.0e6


def _endurance_s(vehicle: VehicleStart) -> float | None:
    if vehicle.endurance_s is not None:
        if not (math.isfinite(vehicle.endurance_s) and vehicle.endurance_s >= 0.0):
            raise DynamicsInputError(f"vehicle {vehicle.name!r}: endurance_s: expected a number >= 0, found {vehicle.endurance_s!r}")
        return float(vehicle.endurance_s)
    from dynamics import aircraft as registry

    fuel = registry.performance(vehicle.aircraft).endurance_s  # full tanks at cruise; 0 if no fuel model
    return float(fuel) if fuel > 0.0 else None


def _pos(p: GeoPoint) -> dict:
    return {"lat_deg": p.lat_deg, "lon_deg": p.lon_deg, "alt_m": p.alt_m}

