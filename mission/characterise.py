"""Flight-time figures of a real autopilot: fly a characterisation pattern on a connected one and measure a registry entry."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dynamics.aircraft import Aircraft, AirspeedPoint, AutopilotEntry, Performance
from dynamics.geodesy import GeoPoint, direct, inverse, inverse_deg
from dynamics.task_geometry import ACCEPTANCE_RADIUS_M
from mission.dispatch import DispatchError, Dispatcher
from mission.errors import MissionError
from mission.items import MavCmd, MavFrame, location_item

log = logging.getLogger(__name__)

VEHICLE = "autopilot"
#: What an entry records of the autopilot's set-up: the parameters its flight times depend on (ArduPlane's names).
RECORDED_PARAMS = ("AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG",
                   "WP_LOITER_RAD", "WP_RADIUS", "NAVL1_PERIOD", "NAVL1_DAMPING", "TECS_CLMB_MAX", "TECS_SINK_MAX")
#: How far ahead a GUIDED go-to is put: never reached while a figure is measured (30 m/s for 100 s is 3 km)
GOTO_M = 8000.0
#: The steady part of a turn: from this much turned to 180 minus it (the rate is measured there)
TURN_EDGE_DEG = 30.0
#: The turnaround's point lies this far ahead of the plane on its circle (room to come out straight at it) ...
TURNAROUND_LEAD_M = 1500.0
#: ... and its far point this much beyond the two turn radii and the acceptance radius of a plan's shortest loop: the
#: 120 m descent ends on the way back (the loop about 40 s at cruise, as a 150 m turnaround's)
TURNAROUND_OUT_M = 250.0


class CharacteriseError(MissionError):
    """Raised when the autopilot does not fly the pattern (no takeoff, a figure not reached in time, wind on SITL)."""

    exit_code = 1


@dataclass(frozen=True)
class CharacteriseOptions:
    """What to fly: the entry's name and description, the commanded airspeeds (m/s; empty: AIRSPEED_MIN + 25 % of
    the range, AIRSPEED_CRUISE, AIRSPEED_MAX - 25 %), the pattern's height above home and its height changes, how
    long to settle and to average (autopilot seconds), and a wall-clock limit for the whole pattern."""

    name: str
    description: str = ""
    source: str = "autopilot"
    airspeeds_m_s: tuple[float, ...] = ()
    alt_agl_m: float = 150.0
    height_change_m: float = 120.0
    settle_s: float = 15.0
    average_s: float = 30.0
    timeout_s: float = 1200.0


@dataclass(frozen=True)
class Sample:
    """One telemetry sample: autopilot time, position (AMSL), heading, ground speed and airspeed."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    groundspeed_m_s: float
    airspeed_m_s: float


class _Flight:
    """Reads one connected vehicle's telemetry into Samples while waiting for a condition, within a wall deadline."""

    def __init__(self, d: Dispatcher, timeout_s: float) -> None:
        self.d = d
        self.deadline = time.monotonic() + timeout_s
        self.last: Sample | None = None

    def _read(self) -> Sample | None:
        self.d.poll(0.02)
        st = self.d.state(VEHICLE)
        if st.link_lost or self.d.link_closed(VEHICLE):
            raise CharacteriseError("autopilot: link lost during the characterisation")
        if any(math.isnan(v) for v in (st.vehicle_time_s, st.lat_deg, st.alt_m, st.heading_deg, st.groundspeed_m_s)):
            return None
        if self.last is not None and st.vehicle_time_s <= self.last.t_s:
            return None
        self.last = Sample(st.vehicle_time_s, st.lat_deg, st.lon_deg, st.alt_m, st.heading_deg, st.groundspeed_m_s, st.airspeed_m_s)
        return self.last

    def now(self) -> Sample:
        while self.last is None:
            self.until(lambda s: True, 60.0, "first position")
        return self.last

    def until(self, done: Callable[[list[Sample]], bool], max_s: float, what: str) -> list[Sample]:
        """Samples from now until `done(samples)`; CharacteriseError after `max_s` autopilot seconds or the wall deadline."""
        samples: list[Sample] = []
        while True:
            if time.monotonic() > self.deadline:
                raise CharacteriseError(f"autopilot: {what}: the characterisation ran out of wall time")
            s = self._read()
            if s is None:
                continue
            samples.append(s)
            if done(samples):
                return samples
            if s.t_s - samples[0].t_s > max_s:
                raise CharacteriseError(f"autopilot: {what}: not done within {max_s:.0f} s of autopilot time (at {s.alt_m:.0f} m, "
                                        f"{s.airspeed_m_s:.1f} m/s)")

    def wait(self, seconds: float, what: str) -> list[Sample]:
        return self.until(lambda ss: ss[-1].t_s - ss[0].t_s >= seconds, seconds + 10.0, what)


def _goto(d: Dispatcher, here: Sample, bearing_deg: float, alt_m: float) -> None:
    p = direct(GeoPoint(here.lat_deg, here.lon_deg, alt_m), bearing_deg, GOTO_M)
    d.reposition(VEHICLE, p.lat_deg, p.lon_deg, alt_m)


def _unwrapped_turn_deg(samples: Sequence[Sample]) -> list[float]:
    out = [0.0]
    for a, b in zip(samples, samples[1:]):
        out.append(out[-1] + math.remainder(b.heading_deg - a.heading_deg, 360.0))
    return out


def _time_at(samples: Sequence[Sample], values: Sequence[float], level: float) -> float:
    """The autopilot time when `values` (rising through the samples) first reach `level`, linearly interpolated."""
    for k in range(1, len(values)):
        if values[k] >= level > values[k - 1] or values[k] >= level == values[k - 1]:
            f = (level - values[k - 1]) / (values[k] - values[k - 1]) if values[k] != values[k - 1] else 0.0
            return samples[k - 1].t_s + f * (samples[k].t_s - samples[k - 1].t_s)
    raise CharacteriseError(f"autopilot: never reached {level:.1f}")


def mean_speed_m_s(samples: Sequence[Sample]) -> float:
    """Distance made good over time between the first and the last sample (in calm air: the true airspeed)."""
    a, b = samples[0], samples[-1]
    return inverse_deg(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg).distance_m / (b.t_s - a.t_s)


def turn_figures(samples: Sequence[Sample], commanded_at_s: float) -> tuple[float, float]:
    """(rate deg/s, entry lag s) of a reversal: the rate between TURN_EDGE_DEG and 180 - TURN_EDGE_DEG turned, and the
    lag that puts a turn at that rate from the command on the heading flown at TURN_EDGE_DEG."""
    turned = [abs(x) for x in _unwrapped_turn_deg(samples)]
    t0 = _time_at(samples, turned, TURN_EDGE_DEG)
    t1 = _time_at(samples, turned, 180.0 - TURN_EDGE_DEG)
    rate = (180.0 - 2.0 * TURN_EDGE_DEG) / (t1 - t0)
    return rate, t0 - commanded_at_s - TURN_EDGE_DEG / rate


def vertical_rate_m_s(samples: Sequence[Sample], from_m: float, to_m: float) -> float:
    """The vertical speed between 20 % and 80 % of a height change from `from_m` to `to_m`."""
    sign = 1.0 if to_m > from_m else -1.0
    heights = [sign * s.alt_m for s in samples]
    a = sign * (from_m + 0.2 * (to_m - from_m))
    b = sign * (from_m + 0.8 * (to_m - from_m))
    return 0.6 * abs(to_m - from_m) / (_time_at(samples, heights, b) - _time_at(samples, heights, a))


def turnaround_figures(samples: Sequence[Sample], passed_s: float, from_m: float, to_m: float) -> tuple[float, float]:
    """(sink m/s, lag s) of a height change from `from_m` to `to_m` begun at autopilot time `passed_s`: the rate between
    20 % and 80 % of it (vertical_rate_m_s), and the lag that puts a change at that rate from `passed_s` on the height
    flown at 20 %."""
    rate = vertical_rate_m_s(samples, from_m, to_m)
    sign = 1.0 if to_m > from_m else -1.0
    at_20 = _time_at(samples, [sign * s.alt_m for s in samples], sign * (from_m + 0.2 * (to_m - from_m)))
    return rate, at_20 - passed_s - 0.2 * abs(to_m - from_m) / rate


def _turnaround(d: Dispatcher, flight: _Flight, top_m: float, low_m: float, turn_radius_m: float) -> tuple[float, float]:
    """Fly a turnaround as plans fly one (AUTO, each waypoint with avops's acceptance radius): from level at `top_m`
    over a point TURNAROUND_LEAD_M ahead, out along the track, back over it at `low_m`; (sink m/s, lag s) of that
    descent from the pass (`turnaround_figures`)."""
    here = flight.now()
    start = GeoPoint(here.lat_deg, here.lon_deg, top_m)
    over = direct(start, here.heading_deg, TURNAROUND_LEAD_M)
    far = direct(over, inverse(start, over).azimuth2_deg, 2.0 * turn_radius_m + ACCEPTANCE_RADIUS_M + TURNAROUND_OUT_M)
    items = [location_item(0, start), location_item(1, over), location_item(2, far.with_alt(low_m)),
             location_item(3, over.with_alt(low_m)), location_item(4, over.with_alt(low_m), MavCmd.NAV_LOITER_UNLIM)]
    d.fly_mission_in_auto(VEHICLE, items)
    samples = flight.until(lambda ss: ss[-1].alt_m <= low_m + 2.0, 600.0, "turnaround descent")
    # passed where ArduPlane accepts the waypoint: on entering its acceptance circle
    near = [-inverse_deg(s.lat_deg, s.lon_deg, over.lat_deg, over.lon_deg).distance_m for s in samples]
    return turnaround_figures(samples, _time_at(samples, near, -ACCEPTANCE_RADIUS_M), top_m, low_m)


def take_off(d: Dispatcher, alt_agl_m: float, timeout_s: float = 600.0) -> None:
    """Take the connected vehicle on the ground off (AUTO: NAV_TAKEOFF to `alt_agl_m` above home, then an endless
    loiter 1.5 km ahead) and return once it is within 15 m of that height."""
    flight = _Flight(d, timeout_s)
    home_alt_m = d.home_alt_m(VEHICLE)
    here = flight.now()
    ahead = direct(GeoPoint(here.lat_deg, here.lon_deg, alt_agl_m), here.heading_deg, 1500.0)
    relative = MavFrame.GLOBAL_RELATIVE_ALT_INT
    items = [location_item(0, GeoPoint(here.lat_deg, here.lon_deg, home_alt_m), param2=0.0),
             location_item(1, GeoPoint(here.lat_deg, here.lon_deg, alt_agl_m), MavCmd.NAV_TAKEOFF, relative, param1=15.0),
             location_item(2, ahead, MavCmd.NAV_LOITER_UNLIM, relative)]
    d.upload_and_verify(VEHICLE, items, attack_fallback=False)
    d.start(VEHICLE)
    flight.until(lambda ss: ss[-1].alt_m >= home_alt_m + alt_agl_m - 15.0, 600.0, "takeoff")


def characterise_autopilot(d: Dispatcher, address: str, opts: CharacteriseOptions) -> AutopilotEntry:
    """Connect to the autopilot at `address` (on the ground: it takes off first) and fly, in GUIDED at home +
    alt_agl_m: per commanded airspeed (DO_CHANGE_SPEED) a straight leg (mean speed made good) and a reversal (turn
    rate, radius, entry lag); at cruise a loiter at its WP_LOITER_RAD (period), on it a climb at its limits, and in
    AUTO a turnaround back down (sink rate and height-change lag).
    Calm air only: it refuses a SITL whose SIM_WIND_SPD is not 0."""
    wall0 = time.perf_counter()
    d.connect(VEHICLE, address, timeout_s=60.0)
    params = {p: v for p in RECORDED_PARAMS if (v := d.read_param(VEHICLE, p)) is not None}
    missing = [p for p in ("AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG", "WP_LOITER_RAD") if p not in params]
    if missing:
        raise CharacteriseError(f"autopilot at {address}: no value for {', '.join(missing)} (an ArduPlane is needed)")
    wind = d.read_param(VEHICLE, "SIM_WIND_SPD", timeout_s=1.5)
    if wind:
        raise CharacteriseError(f"autopilot at {address}: SIM_WIND_SPD is {wind:g} m/s: characterise in calm air")
    lo, cruise, hi = params["AIRSPEED_MIN"], params["AIRSPEED_CRUISE"], params["AIRSPEED_MAX"]
    speeds = opts.airspeeds_m_s or (lo + 0.25 * (hi - lo), cruise, hi - 0.25 * (hi - lo))
    bad = [v for v in speeds if not lo <= v <= hi]
    if bad:
        raise CharacteriseError(f"airspeeds: expected within AIRSPEED_MIN..AIRSPEED_MAX ({lo:g}..{hi:g} m/s), found {bad}")
    flight = _Flight(d, opts.timeout_s)
    home = d.home_alt_m(VEHICLE)
    alt = home + opts.alt_agl_m
    if d.on_ground(VEHICLE):
        take_off(d, opts.alt_agl_m, opts.timeout_s)

    points: list[AirspeedPoint] = []
    for v in sorted(speeds, key=lambda s: (s != cruise, s)):  # cruise first: the loiter and the climbs follow it
        d.change_speed(VEHICLE, v)
        here = flight.now()
        _goto(d, here, here.heading_deg, alt)
        flight.until(lambda ss: abs(ss[-1].airspeed_m_s - v) < 0.5 and abs(ss[-1].alt_m - alt) < 3.0
                     and ss[-1].t_s - ss[0].t_s > opts.settle_s, 300.0, f"level at {v:g} m/s")
        flight.wait(opts.settle_s, "settling")
        tas = mean_speed_m_s(flight.wait(opts.average_s, f"cruise at {v:g} m/s"))
        here = flight.now()
        _goto(d, here, here.heading_deg + 180.0, alt)
        commanded = flight.now().t_s
        turn = flight.until(lambda ss: abs(_unwrapped_turn_deg(ss)[-1]) >= 175.0, 300.0, f"reversal at {v:g} m/s")
        rate, lag = turn_figures(turn, commanded)
        points.append(AirspeedPoint(v, tas, rate, tas / math.radians(rate), lag))
        log.info("%g m/s commanded: %.2f m/s made good, turn %.2f deg/s, entry lag %.2f s", v, tas, rate, lag)
    d.change_speed(VEHICLE, cruise)
    at_cruise = min(points, key=lambda p: abs(p.command_m_s - cruise))

    # loiter: a go-to 3 radii to the side, then one full circle once on it
    radius = abs(params["WP_LOITER_RAD"])
    here = flight.now()
    centre = direct(GeoPoint(here.lat_deg, here.lon_deg, alt), here.heading_deg + 90.0, 3.0 * radius)
    d.reposition(VEHICLE, centre.lat_deg, centre.lon_deg, alt)

    def on_circle(ss: list[Sample]) -> bool:
        s = ss[-1]
        return abs(inverse_deg(s.lat_deg, s.lon_deg, centre.lat_deg, centre.lon_deg).distance_m - radius) < 0.2 * radius
    try:
        flight.until(on_circle, 300.0, "loiter capture")
    except CharacteriseError as exc:
        s = flight.now()
        off = inverse_deg(s.lat_deg, s.lon_deg, centre.lat_deg, centre.lon_deg).distance_m
        raise CharacteriseError(f"{exc}; {off:.0f} m from the centre, loiter radius {radius:g} m") from exc
    flight.wait(opts.settle_s, "loiter settling")
    circle = flight.until(lambda ss: abs(_unwrapped_turn_deg(ss)[-1]) >= 360.0, 300.0, "loiter circle")
    turned = [abs(x) for x in _unwrapped_turn_deg(circle)]
    period = _time_at(circle, turned, 360.0) - circle[0].t_s
    # the circle it flies, not the one it is told: ArduPlane's L1 loiter settles outside a radius short for its
    # NAVL1_PERIOD (the plane model: about 105 m on WP_LOITER_RAD 80), and holds and loops take that room
    flown_radius = sum(inverse_deg(s.lat_deg, s.lon_deg, centre.lat_deg, centre.lon_deg).distance_m for s in circle) / len(circle)

    # a climb on that circle: ArduPlane spreads a height change over the way to a go-to (its glide slope) and goes
    # at its limits (TECS_CLMB_MAX) only where the way is short, as to a loiter it is on
    top = alt + opts.height_change_m
    d.reposition(VEHICLE, centre.lat_deg, centre.lon_deg, top)
    climb = vertical_rate_m_s(flight.until(lambda ss: ss[-1].alt_m >= top - 2.0, 600.0, "climb"), alt, top)
    flight.wait(opts.settle_s, "level after the climb")
    # the descent as a turnaround's (plans lose height fast only in their loops): ArduPlane begins it seconds late
    # (TECS ramps it in, the glide slope spreads it over the way out) and sinks slower in the loop's turn than on a
    # circle. Measured on the circle (4.84 m/s, no lag), 170-230 m turnaround attacks came 45-57 m high on SITL
    sink, lag = _turnaround(d, flight, top, alt, at_cruise.turn_radius_m)
    try:
        d.set_mode(VEHICLE, "LOITER")  # leave it circling where it is
    except DispatchError as exc:
        log.warning("could not switch to LOITER after the characterisation: %s", exc)

    ac = Aircraft(name=opts.name, model="", description=opts.description or f"measured on {opts.source}", cruise_alt_m=alt,
                  cruise_tas_m_s=at_cruise.tas_m_s, bank_limit_deg=params["ROLL_LIMIT_DEG"], loiter_radius_m=flown_radius,
                  climb_rate_m_s=climb, sink_rate_m_s=sink, min_tas_m_s=lo, max_tas_m_s=hi, source=opts.source)
    perf = Performance(
        aircraft=opts.name, jsbsim_version="", digest=ac.digest(), cruise_alt_m=alt, cruise_tas_m_s=at_cruise.tas_m_s,
        cruise_throttle_norm=0.0,  # not read: MAVLink telemetry avops asks for has no throttle it keeps
        turn_radius_m=at_cruise.turn_radius_m, turn_rate_deg_s=at_cruise.turn_rate_deg_s, bank_limit_deg=params["ROLL_LIMIT_DEG"],
        loiter_radius_m=flown_radius, loiter_period_s=period, climb_rate_m_s=climb, sink_rate_m_s=sink, max_climb_rate_m_s=climb,
        fuel_flow_kg_s=0.0, fuel_kg=0.0, endurance_s=0.0,  # no fuel model: endurance unlimited, as for avops's electric models
        light_turbulence_tas_m_s=at_cruise.tas_m_s, moderate_turbulence_tas_m_s=at_cruise.tas_m_s,  # calm air only
        characterisation_wall_s=time.perf_counter() - wall0,
    )
    return AutopilotEntry(ac, perf, at_cruise.turn_entry_lag_s, tuple(sorted(points, key=lambda p: p.command_m_s)),
                          tuple(sorted(params.items())), height_change_lag_s=lag)
