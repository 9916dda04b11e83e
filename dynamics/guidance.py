"""Guidance for every avops aircraft: TECS-like speed/altitude hold, bank-limited heading hold, legs and loiters in wind.

Written once and used by everything that flies (flight-time estimation, simulated vehicles). It
drives an `dynamics.fdm.Fdm` through JSBSim's flight-control inputs (aileron, elevator, rudder,
throttle) and runs at `GuidanceSpec.rate_hz` (10 Hz by default), below the 120 Hz dynamics:
between two updates the controls are held and JSBSim integrates alone.

Usage::

    from dynamics.fdm import Fdm
    from dynamics.guidance import Pilot, Turn
    from dynamics.aircraft import get_aircraft
    from dynamics.geodesy import GeoPoint, direct

    ac = get_aircraft("c172p")
    fdm = Fdm(ac.model)
    start = GeoPoint(47.0, 8.0, ac.cruise_alt_m)
    fdm.start_trimmed(start, heading_deg=90.0, airspeed_m_s=ac.cruise_tas_m_s, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)                # hold the trimmed state until told otherwise

    end = direct(start, 90.0, 5000.0)
    pilot.fly_leg(start, end, alt_m=ac.cruise_alt_m, airspeed_m_s=ac.cruise_tas_m_s)
    s = pilot.run_until_leg_done(max_duration_s=600.0)   # PilotStatus when the end's abeam line is crossed
    s.event_time_s, s.cross_track_m                        # interpolated crossing time, miss distance

    pilot.loiter(end, radius_m=ac.loiter_radius_m, turn=Turn.RIGHT)   # alt/airspeed kept if omitted
    s = pilot.run_until_loiter_angle(360.0, max_duration_s=900.0)     # 360 deg travelled after capture
    pilot.fly_heading(270.0)                                  # bank-limited heading hold
    s = pilot.step(30.0)                                      # fly 30 s, returns the PilotStatus
    s = pilot.step_until(lambda st: st.alt_m > 1600, 120.0)   # any condition, checked at guidance rate

Frames: each leg or loiter defines a local frame (`dynamics.geodesy.LocalFrame`, azimuthal
equidistant) centred on the leg's start or the loiter's centre, so a leg is a radial line of that
frame, i.e. exactly the WGS-84 geodesic from start to end. Between exact geodesic fixes (every 2 s)
the position in the frame is dead-reckoned from JSBSim's ground velocity (trapezoid rule),
which keeps the guidance cheap (the geodesic inverse costs ~50 µs; the drift between fixes stays
below 5 cm, measured on a t6texan2 loiter).

Laws (see Beard & McLain, "Small Unmanned Aircraft", ch. 6 and 10, and Lambregts' TECS):
- lateral: straight legs by a vector field on the cross-track error, loiters by the orbit vector
  field with a bank feed-forward for the ground-speed turn rate; both command the ground course,
  so a steady wind is flown out by crabbing; course error -> bank (bank-limited) -> aileron with
  roll-rate damping; rudder removes sideslip.
- longitudinal (TECS-like): an altitude reference approaches the command at the aircraft's
  climb/sink rates; its rate plus the error to it -> climb-rate demand (up to twice those rates,
  so height lost to a gust is made up), airspeed error -> acceleration demand; throttle acts on the total specific
  energy rate error (flight-path angle + acceleration / g), pitch on the energy balance; both
  with integrators; pitch attitude -> elevator with pitch-rate damping. When the throttle is at
  idle or full power, height takes priority (TECS's speed weight goes to 0): updrafts, downdrafts
  and steep descents are absorbed by the airspeed, within the spec's airspeed envelope, near
  whose edges the airspeed takes priority again.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass
from typing import Callable

from dynamics.control import GuidanceSpec, InnerLoops
from dynamics.errors import DynamicsError, DynamicsInputError
from dynamics.fdm import GRAVITY_M_S2, Fdm, GuidanceSample
from dynamics.geodesy import GeoPoint, LocalFrame

log = logging.getLogger(__name__)

#: Version of the laws below and of dynamics.control's inner loops: part of every digest of characterised or
#: calibrated figures flown with them (dynamics.aircraft.Aircraft.digest), so a change of what the guidance does
#: never reuses stale figures.
#: 2: height first when the throttle is saturated (the airspeed absorbs the surplus or deficit of energy).
#: 3: the aircraft follows an altitude reference profile and makes up height lost to turbulence.
LAWS_VERSION = 3

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_FIX_PERIOD_S = 2.0  # exact geodesic position fix this often; dead reckoning in between


class GuidanceTimeout(DynamicsError):
    """Raised when a `run_until_*`/`step_until` condition is not met within its max_duration_s."""


class Turn(enum.Enum):
    """Direction of a loiter seen from above: RIGHT is clockwise, LEFT counter-clockwise."""

    RIGHT = 1
    LEFT = -1

    @classmethod
    def parse(cls, value: str | Turn) -> Turn:
        """RIGHT/LEFT from 'right'/'cw'/'clockwise' or 'left'/'ccw'/'counterclockwise'."""
        if isinstance(value, Turn):
            return value
        v = str(value).lower()
        if v in ("right", "cw", "clockwise"):
            return cls.RIGHT
        if v in ("left", "ccw", "counterclockwise", "counter-clockwise"):
            return cls.LEFT
        raise DynamicsInputError(f"turn: expected 'right' (clockwise) or 'left' (counter-clockwise), found {value!r}")


class Mode(enum.Enum):
    """What the lateral guidance is doing."""

    HEADING = "heading"
    LEG = "leg"
    LOITER = "loiter"


@dataclass(frozen=True)
class PilotStatus:
    """What the pilot reports after a step: time, state, and progress along the current command.

    Frame quantities are in the command's local frame (origin: leg start or loiter centre).
    along_track_m / cross_track_m: distance along the leg from its start and to the right of it;
    leg_length_m: start-to-end geodesic length; leg_done: the line through the end, perpendicular
    to the leg, has been crossed, at event_time_s (interpolated between guidance updates).
    loiter_angle_deg: angle travelled around the centre in the loiter's direction since capture
    (capture: radial error within 10% of the radius), radial_error_m: distance to centre - radius.
    """

    time_s: float
    mode: Mode
    lat_deg: float
    lon_deg: float
    alt_m: float
    east_m: float
    north_m: float
    tas_m_s: float
    ground_speed_m_s: float
    track_deg: float
    heading_deg: float
    roll_deg: float
    alt_cmd_m: float
    airspeed_cmd_m_s: float
    along_track_m: float = math.nan
    cross_track_m: float = math.nan
    leg_length_m: float = math.nan
    leg_done: bool = False
    event_time_s: float = math.nan
    loiter_captured: bool = False
    loiter_angle_deg: float = 0.0
    radial_error_m: float = math.nan

    @property
    def position(self) -> GeoPoint:
        """The position as a GeoPoint (altitude MSL)."""
        return GeoPoint(self.lat_deg, self.lon_deg, self.alt_m)


def _wrap_pi(angle_rad: float) -> float:
    """An angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def _leg_coords(u: tuple[float, float], east_m: float, north_m: float) -> tuple[float, float]:
    """(along, cross) of a point on a leg of unit direction `u` (east, north) from its start; cross right positive."""
    ue, un = u
    return east_m * ue + north_m * un, east_m * un - north_m * ue


def _leg_course_error(leg_course_rad: float, chi_inf_rad: float, path_time_s: float, gs: float, cross: float,
                      course: float) -> float:
    """The course error (rad) of the leg-following vector field at `cross` metres right of the leg."""
    k_path = 1.0 / (path_time_s * max(gs, 1.0) * chi_inf_rad * (2.0 / math.pi))
    chi_cmd = leg_course_rad - chi_inf_rad * (2.0 / math.pi) * math.atan(k_path * cross)
    return _wrap_pi(chi_cmd - course)


def _orbit_command(az: float, d: float, radius: float, lam: int, orbit_gain: float, gs: float,
                   course: float) -> tuple[float, float]:
    """(course error, bank feed-forward) in rad of the orbit vector field, `d` from the centre at azimuth `az`,
    circling `radius` in direction `lam` (+1 clockwise)."""
    chi_cmd = az + lam * (_HALF_PI + math.atan(orbit_gain * (d - radius) / radius))
    err = _wrap_pi(chi_cmd - course)
    bank_ff = 0.0
    if abs(d - radius) < 0.5 * radius:
        # Bank that keeps the ground track on the circle at the current ground speed.
        bank_ff = lam * math.atan(gs * gs / (GRAVITY_M_S2 * radius))
    return err, bank_ff


class Pilot:
    """Flies an `Fdm` with the guidance laws of this module; see the module docstring for usage.

    Right after construction the pilot holds the current altitude, true airspeed and heading.
    Commands (`fly_heading`, `fly_leg`, `loiter`) switch the lateral mode and optionally change the
    altitude/airspeed commands (None keeps the current ones); `step`/`step_until`/`run_until_*`
    fly and return a PilotStatus. Airspeeds are TRUE airspeeds in m/s.
    """

    def __init__(self, fdm: Fdm, spec: GuidanceSpec) -> None:
        self.fdm = fdm
        self.spec = spec
        self._steps_per_update = max(1, round(1.0 / (spec.rate_hz * fdm.dt_s)))
        self._dt_update_s = self._steps_per_update * fdm.dt_s
        self._fix_every = max(1, round(_FIX_PERIOD_S / self._dt_update_s))  # exact geodesic fixes
        self._bank_limit_rad = math.radians(spec.bank_limit_deg)
        # Trim values, taken as the references of the loops.
        s = fdm.guidance_sample()
        self._loops = InnerLoops(spec, self._dt_update_s, s.roll_rad, s.pitch_rad, fdm.throttle_norm, s.alt_m)
        self._alt_cmd_m = s.alt_m
        self._airspeed_cmd_m_s = s.tas_m_s
        self._heading_cmd_rad = s.heading_rad
        self._mode = Mode.HEADING
        self._turn = 1
        self._radius_m = 0.0
        self._frame = LocalFrame(fdm.position)
        self._east_m = 0.0
        self._north_m = 0.0
        self._leg_u = (0.0, 1.0)
        self._leg_course_rad = 0.0
        self._chi_inf_rad = math.radians(spec.path_approach_deg)
        self._leg_length_m = math.nan
        self._along_m = math.nan
        self._cross_m = math.nan
        self._leg_done = False
        self._event_time_s = math.nan
        self._captured = False
        self._loiter_angle_rad = 0.0
        self._azimuth_prev_rad = math.nan
        self._updates = 0
        self._vn_prev = s.velocity_north_m_s
        self._ve_prev = s.velocity_east_m_s
        self._fix()
        # No update here: the controls keep their (trimmed) values until the first period ends.

    # -- commands --------------------------------------------------------------------------------------

    def _set_vertical(self, alt_m: float | None, airspeed_m_s: float | None) -> None:
        if alt_m is not None:
            if not math.isfinite(alt_m):
                raise DynamicsInputError(f"alt_m: expected a finite altitude, found {alt_m!r}")
            self._alt_cmd_m = float(alt_m)
        if airspeed_m_s is not None:
            if not (math.isfinite(airspeed_m_s) and airspeed_m_s > 0.0):
                raise DynamicsInputError(f"airspeed_m_s: expected a positive airspeed, found {airspeed_m_s!r}")
            lo, hi = self.spec.min_airspeed_m_s, self.spec.max_airspeed_m_s
            v = lo if airspeed_m_s < lo else hi if airspeed_m_s > hi else float(airspeed_m_s)
            if v != airspeed_m_s:
                log.debug("airspeed command %.1f m/s clamped to %.1f m/s", airspeed_m_s, v)
            self._airspeed_cmd_m_s = v

    def hold(self, alt_m: float | None = None, airspeed_m_s: float | None = None) -> None:
        """Change only the altitude (m MSL) and/or true airspeed (m/s) commands."""
        self._set_vertical(alt_m, airspeed_m_s)

    def fly_heading(self, heading_deg: float, alt_m: float | None = None, airspeed_m_s: float | None = None,
                    bank_limit_deg: float | None = None) -> None:
        """Hold the true heading `heading_deg` (of the nose) with turns limited to `bank_limit_deg` (None: the
        spec's; more only for as long as this command lasts)."""
        self._set_vertical(alt_m, airspeed_m_s)
        limit_deg = self.spec.bank_limit_deg if bank_limit_deg is None else bank_limit_deg
        if not (0.0 < limit_deg < 75.0):
            raise DynamicsInputError(f"bank_limit_deg: expected 0-75 degrees, found {bank_limit_deg!r}")
        self._bank_limit_rad = math.radians(limit_deg)
        self._mode = Mode.HEADING
        self._heading_cmd_rad = math.radians(heading_deg)
        self._event_time_s = math.nan

    def fly_leg(
        self,
        start: GeoPoint | None,
        end: GeoPoint,
        alt_m: float | None = None,
        airspeed_m_s: float | None = None,
    ) -> None:
        """Follow the geodesic from `start` (None: the current position) to `end` and beyond it.

        Progress is in the status: along_track_m, cross_track_m, leg_done once the line through
        `end` perpendicular to the leg is crossed (use run_until_leg_done)."""
        self._set_vertical(alt_m, airspeed_m_s)
        origin = self.fdm.position if start is None else start
        self._frame = LocalFrame(origin)
        e, n = self._frame.to_enu_deg(end.lat_deg, end.lon_deg)
        length = math.hypot(e, n)
        if length < 1.0:
            raise DynamicsInputError(f"fly_leg: expected end at least 1 m from start, found {length:.3f} m")
        self._leg_u = (e / length, n / length)
        self._leg_course_rad = math.atan2(e, n)
        self._leg_length_m = length
        self._bank_limit_rad = math.radians(self.spec.bank_limit_deg)
        self._mode = Mode.LEG
        self._leg_done = False
        self._event_time_s = math.nan
        self._fix()
        self._along_m, self._cross_m = _leg_coords(self._leg_u, self._east_m, self._north_m)

    def loiter(
        self,
        center: GeoPoint,
        radius_m: float,
        turn: Turn | str = Turn.RIGHT,
        alt_m: float | None = None,
        airspeed_m_s: float | None = None,
    ) -> None:
        """Circle `center` at `radius_m` in direction `turn`; loiter_angle_deg counts from capture."""
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise DynamicsInputError(f"radius_m: expected a positive radius, found {radius_m!r}")
        self._set_vertical(alt_m, airspeed_m_s)
        self._frame = LocalFrame(center)
        self._radius_m = float(radius_m)
        self._turn = Turn.parse(turn).value
        self._bank_limit_rad = math.radians(self.spec.bank_limit_deg)
        self._mode = Mode.LOITER
        self._captured = False
        self._loiter_angle_rad = 0.0
        self._event_time_s = math.nan
        self._fix()
        self._azimuth_prev_rad = math.atan2(self._east_m, self._north_m)

    # -- flying ----------------------------------------------------------------------------------------

    def step(self, duration_s: float) -> PilotStatus:
        """Fly `duration_s` seconds (whole guidance periods) and return the status."""
        n = max(0, round(duration_s / self._dt_update_s))
        for _ in range(n):
            self._period()
        return self.status()

    def step_until(self, condition: Callable[[PilotStatus], bool], max_duration_s: float) -> PilotStatus:
        """Fly until `condition(status)` holds (checked every guidance update); GuidanceTimeout after
        `max_duration_s` seconds."""
        n = max(1, math.ceil(max_duration_s / self._dt_update_s))
        for _ in range(n):
            self._period()
            status = self.status()
            if condition(status):
                return status
        raise GuidanceTimeout(f"condition not met within {max_duration_s:g} s (at t={self.fdm.time_s:.1f} s)")

    def run_until_leg_done(
        self, max_duration_s: float, on_update: Callable[[PilotStatus], object] | None = None
    ) -> PilotStatus:
        """Fly the current leg until its end's abeam line is crossed; status.event_time_s is the
        crossing time interpolated between guidance updates. GuidanceTimeout after max_duration_s.
        `on_update(status)`, if given, is called after every guidance update (for logging/telemetry)."""
        if self._mode is not Mode.LEG:
            raise DynamicsInputError(f"run_until_leg_done: expected mode 'leg', found {self._mode.value!r}")
        n = max(1, math.ceil(max_duration_s / self._dt_update_s))
        for _ in range(n):
            if self._leg_done:
                return self.status()
            self._period()
            if on_update is not None:
                on_update(self.status())
        if self._leg_done:
            return self.status()
        raise GuidanceTimeout(
            f"leg of {self._leg_length_m:.0f} m not done within {max_duration_s:g} s "
            f"(along track {self._along_m:.0f} m, cross track {self._cross_m:.0f} m)"
        )

    def run_until_loiter_angle(
        self, angle_deg: float, max_duration_s: float, on_update: Callable[[PilotStatus], object] | None = None
    ) -> PilotStatus:
        """Loiter until `angle_deg` has been travelled around the centre since capture;
        status.event_time_s is the interpolated time. GuidanceTimeout after max_duration_s.
        `on_update(status)`, if given, is called after every guidance update."""
        if self._mode is not Mode.LOITER:
            raise DynamicsInputError(f"run_until_loiter_angle: expected mode 'loiter', found {self._mode.value!r}")
        target = math.radians(angle_deg)
        n = max(1, math.ceil(max_duration_s / self._dt_update_s))
        for _ in range(n):
            prev_angle = self._loiter_angle_rad
            prev_t = self.fdm.time_s
            self._period()
            if on_update is not None:
                on_update(self.status())
            if self._captured and self._loiter_angle_rad >= target:
                span = self._loiter_angle_rad - prev_angle
                frac = (target - prev_angle) / span if span > 0.0 else 1.0
                self._event_time_s = prev_t + frac * (self.fdm.time_s - prev_t)
                return self.status()
        raise GuidanceTimeout(
            f"loiter angle {angle_deg:g} deg not reached within {max_duration_s:g} s "
            f"(travelled {math.degrees(self._loiter_angle_rad):.0f} deg, captured={self._captured})"
        )

    def status(self) -> PilotStatus:
        """The current status (see PilotStatus)."""
        fdm = self.fdm
        vn = fdm.velocity_north_m_s
        ve = fdm.velocity_east_m_s
        return PilotStatus(
            time_s=fdm.time_s,
            mode=self._mode,
            lat_deg=fdm.lat_deg,
            lon_deg=fdm.lon_deg,
            alt_m=fdm.alt_m,
            east_m=self._east_m,
            north_m=self._north_m,
            tas_m_s=fdm.tas_m_s,
            ground_speed_m_s=math.hypot(vn, ve),
            track_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
            heading_deg=math.degrees(fdm.heading_rad) % 360.0,
            roll_deg=math.degrees(fdm.roll_rad),
            alt_cmd_m=self._alt_cmd_m,
            airspeed_cmd_m_s=self._airspeed_cmd_m_s,
            along_track_m=self._along_m if self._mode is Mode.LEG else math.nan,
            cross_track_m=self._cross_m if self._mode is Mode.LEG else math.nan,
            leg_length_m=self._leg_length_m if self._mode is Mode.LEG else math.nan,
            leg_done=self._leg_done if self._mode is Mode.LEG else False,
            event_time_s=self._event_time_s,
            loiter_captured=self._captured if self._mode is Mode.LOITER else False,
            loiter_angle_deg=math.degrees(self._loiter_angle_rad) if self._mode is Mode.LOITER else 0.0,
            radial_error_m=(math.hypot(self._east_m, self._north_m) - self._radius_m)
            if self._mode is Mode.LOITER
            else math.nan,
        )

    # -- internals -------------------------------------------------------------------------------------

    def _fix(self) -> None:
        """Exact position in the current frame from the geodesic inverse (resets dead reckoning)."""
        fdm = self.fdm
        self._east_m, self._north_m = self._frame.to_enu_deg(fdm.lat_deg, fdm.lon_deg)

    def _period(self) -> None:
        """Hold the controls for one guidance period, then run one guidance update."""
        self.fdm.step(self._steps_per_update)
        self._update(self.fdm.guidance_sample())

    def _update(self, s: GuidanceSample) -> None:
        time_s, alt_m, hdot, tas = s.time_s, s.alt_m, s.climb_rate_m_s, s.tas_m_s
        vn, ve, psi, beta = s.velocity_north_m_s, s.velocity_east_m_s, s.heading_rad, s.beta_rad
        phi, theta, p, q, r = s.roll_rad, s.pitch_rad, s.roll_rate_rad_s, s.pitch_rate_rad_s, s.yaw_rate_rad_s
        spec = self.spec
        dt = self._dt_update_s
        # Position in the frame: dead reckoning by the trapezoid rule, an exact fix every _FIX_PERIOD_S.
        self._updates += 1
        if self._updates % self._fix_every == 0:
            self._fix()
        else:
            self._east_m += 0.5 * (ve + self._ve_prev) * dt
            self._north_m += 0.5 * (vn + self._vn_prev) * dt
        self._loops.estimate(tas, vn, ve, hdot, psi, self._vn_prev, self._ve_prev)
        self._vn_prev = vn
        self._ve_prev = ve
        east, north = self._east_m, self._north_m
        gs = math.hypot(vn, ve)
        course = math.atan2(ve, vn)

        # ---- lateral: demanded course (or heading) -> bank ----
        mode = self._mode
        bank_ff = 0.0
        if mode is Mode.LEG:
            along_prev = self._along_m
            along, cross = _leg_coords(self._leg_u, east, north)
            self._along_m, self._cross_m = along, cross
            if not self._leg_done and along >= self._leg_length_m:
                self._leg_done = True
                span = along - along_prev
                frac = (self._leg_length_m - along_prev) / span if span > 0.0 else 1.0
                frac = min(1.0, max(0.0, frac))
                self._event_time_s = time_s - (1.0 - frac) * dt
            err = _leg_course_error(self._leg_course_rad, self._chi_inf_rad, spec.path_time_s, gs, cross, course)
        elif mode is Mode.LOITER:
            d = math.hypot(east, north)
            lam = self._turn
            radius = self._radius_m
            az = math.atan2(east, north)
            if not math.isnan(self._azimuth_prev_rad):
                daz = _wrap_pi(az - self._azimuth_prev_rad) * lam
                if self._captured:
                    self._loiter_angle_rad += daz
            self._azimuth_prev_rad = az
            if not self._captured and abs(d - radius) <= 0.1 * radius:
                # Captured: on the circle and flying along it (course within 30 deg of the tangent).
                tangent = az + lam * _HALF_PI
                self._captured = abs(_wrap_pi(tangent - course)) <= math.radians(30.0)
            err, bank_ff = _orbit_command(az, d, radius, lam, spec.orbit_gain, gs, course)
        else:
            err = _wrap_pi(self._heading_cmd_rad - psi)

        # ---- the inner loops (dynamics.control): bank, height and speed -> the controls ----
        aileron, rudder = self._loops.roll(err, bank_ff, gs, self._bank_limit_rad, tas, phi, p, r, beta)
        elevator, throttle = self._loops.pitch_and_throttle(self._alt_cmd_m, self._airspeed_cmd_m_s, alt_m, hdot, tas,
                                                            phi, theta, q)
        self.fdm.apply_controls(aileron, elevator, rudder, throttle)
