"""The guidance's inner loops: airspeed and wind estimates, bank to aileron and rudder, TECS-like height and speed."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dynamics.errors import DynamicsInputError
from dynamics.fdm import GRAVITY_M_S2

_WIND_FILTER_S = 5.0  # time constant of the wind estimate
_ACCEL_FILTER_S = 0.3  # time constant of the airspeed-rate estimate
_TAS_FILTER_K1 = 0.4  # complementary filter gains: natural frequency 0.2 rad/s, damping 1
_TAS_FILTER_K2 = 0.04
_PRIORITY_CLIMB_M_S = 0.5  # a saturated throttle against a climb/sink demand beyond this is not an energy surplus/deficit
_SPEED_BAND = 0.1  # fraction of the airspeed command over which speed takes over from height near the envelope's edge
_OPEN_ENVELOPE = 0.25  # without an envelope in the spec, airspeed may deviate this fraction of the command for height
_SPEED_WEIGHT_FILTER_S = 1.0  # time constant of the speed weight
_CATCH_UP = 2.0  # height lost off the altitude profile is made up at up to this times the climb/sink rate
_ROLL_INTEGRATE_RAD = math.radians(5.0)  # bank errors below this are trim, integrated; larger ones are roll-ins


@dataclass(frozen=True)
class GuidanceSpec:
    """Limits and gains of the guidance for one aircraft (angles in degrees, rates SI).

    bank_limit_deg: largest bank the guidance commands; climb_rate_m_s / sink_rate_m_s: the climb
    and descent rates demanded for altitude changes (kept inside what the aircraft can do at its
    cruise airspeed, so altitude changes fly at these constant rates); rate_hz: guidance rate.
    min_airspeed_m_s / max_airspeed_m_s: the true-airspeed envelope airspeed commands are clamped
    into (with the throttle saturated in level flight pitch holds height, so an airspeed below the
    stall must be refused here). The remaining fields are loop gains with defaults for light aircraft.
    """

    bank_limit_deg: float = 30.0
    climb_rate_m_s: float = 2.5
    sink_rate_m_s: float = 2.5
    rate_hz: float = 10.0
    min_airspeed_m_s: float = 0.0  # airspeed commands are clamped into [min, max] (true airspeed)
    max_airspeed_m_s: float = math.inf
    # lateral
    course_gain_1_s: float = 0.5  # course error (rad) -> turn rate demand (rad/s)
    path_time_s: float = 10.0  # time constant of cross-track convergence on a leg
    path_approach_deg: float = 60.0  # approach angle to a leg from far away
    orbit_gain: float = 2.5  # orbit vector-field gain (radial error / radius -> course offset)
    roll_gain: float = 1.5  # aileron per rad of bank error
    roll_rate_gain_s: float = 0.25  # aileron per rad/s of roll rate
    bank_slew_deg_s: float = 20.0  # fastest change of the bank demand
    roll_integral_1_s: float = 0.5  # integral of bank error (trims out engine torque)
    sideslip_gain: float = 2.0  # rudder per rad of sideslip
    yaw_damper_gain_s: float = 0.0  # rudder per rad/s of (yaw rate - coordinated yaw rate)
    # longitudinal
    alt_gain_1_s: float = 0.25  # altitude error (m) -> climb rate demand (m/s)
    speed_gain_1_s: float = 0.25  # airspeed error (m/s) -> acceleration demand (m/s2)
    accel_limit_m_s2: float = 1.0
    throttle_gain: float = 3.0  # throttle per unit total-energy-rate error (dimensionless)
    throttle_integral_1_s: float = 1.0
    throttle_per_gamma: float = 4.0  # feed-forward: throttle per rad of demanded flight-path angle
    pitch_gain: float = 1.0  # pitch (rad) per unit energy-balance-rate error
    pitch_integral_1_s: float = 0.3
    pitch_att_gain: float = 2.5  # elevator per rad of pitch error
    pitch_rate_gain_s: float = 0.6  # elevator per rad/s of pitch rate

    def __post_init__(self) -> None:
        for name in ("bank_limit_deg", "climb_rate_m_s", "sink_rate_m_s", "rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise DynamicsInputError(f"{name}: expected a positive number, found {v!r}")
        if not (0.0 <= self.min_airspeed_m_s < self.max_airspeed_m_s):
            raise DynamicsInputError(
                f"min_airspeed_m_s, max_airspeed_m_s: expected 0 <= min < max, found {self.min_airspeed_m_s!r}, {self.max_airspeed_m_s!r}"
            )
        if self.bank_limit_deg >= 75.0:
            raise DynamicsInputError(f"bank_limit_deg: expected < 75 degrees, found {self.bank_limit_deg!r}")


class InnerLoops:
    """The loops under the guidance's course and height commands, with their memory (integrators, filters).

    Built from the trimmed state (bank, pitch, throttle, altitude: the loops' references); each guidance update
    calls `estimate` (airspeed rate and wind), then `roll` (a course or heading error to aileron and rudder),
    then `pitch_and_throttle` (altitude and airspeed commands to elevator and throttle), every `dt_s` seconds.
    """

    __slots__ = ("throttle_i", "aileron_i", "bank_cmd_rad", "throttle_saturation", "speed_weight", "pitch_i",
                 "tas_f_m_s", "accel_m_s2", "accel_bias_m_s2", "wind_n_m_s", "wind_e_m_s", "hdot_prev_m_s", "spec",
                 "dt_s", "throttle_trim", "pitch_trim_rad", "alt_ref_m")

    def __init__(self, spec: GuidanceSpec, dt_s: float, bank_rad: float, pitch_rad: float, throttle_norm: float,
                 alt_m: float) -> None:
        self.spec = spec
        self.dt_s = dt_s
        self.throttle_i: float = 0.0
        self.aileron_i: float = 0.0
        self.bank_cmd_rad: float = bank_rad  # the bank demanded, slew-limited
        self.throttle_saturation: int = 0  # +1 full power, -1 idle, 0 in range (last update)
        self.speed_weight: float = 1.0  # TECS speed weight: 0 pitch holds height, 1 balance, 2 pitch holds airspeed
        self.pitch_i: float = 0.0
        self.tas_f_m_s: float = math.nan  # filtered true airspeed
        self.accel_m_s2: float = 0.0  # airspeed rate estimate
        self.accel_bias_m_s2: float = 0.0  # learnt bias of the projected inertial acceleration
        self.wind_n_m_s: float = 0.0  # wind estimate (ground velocity - air velocity)
        self.wind_e_m_s: float = 0.0
        self.hdot_prev_m_s: float = 0.0
        # the trimmed state is the loops' reference
        self.throttle_trim = throttle_norm
        self.pitch_trim_rad = pitch_rad
        self.alt_ref_m = alt_m  # the altitude profile the aircraft follows toward the command

    def estimate(self, tas: float, vn: float, ve: float, hdot: float, psi: float, vn_prev: float,
                 ve_prev: float) -> None:
        """Update the airspeed-rate and wind estimates from this update's air and ground velocities and the last's."""
        dt = self.dt_s
        # Airspeed rate from the inertial acceleration along the air-relative velocity (gusts move
        # the measured airspeed by metres per second in a fraction of a second; the aircraft's
        # inertia does not), with the wind estimated as ground velocity minus air velocity.
        if math.isnan(self.tas_f_m_s):
            self.tas_f_m_s = tas
            self.wind_n_m_s = vn - tas * math.cos(psi)
            self.wind_e_m_s = ve - tas * math.sin(psi)
            self.hdot_prev_m_s = hdot
        self.wind_n_m_s += (vn - tas * math.cos(psi) - self.wind_n_m_s) * (dt / _WIND_FILTER_S)
        self.wind_e_m_s += (ve - tas * math.sin(psi) - self.wind_e_m_s) * (dt / _WIND_FILTER_S)
        # Project the mean acceleration of the period on the mid-period air velocity.
        un = 0.5 * (vn + vn_prev) - self.wind_n_m_s
        ue = 0.5 * (ve + ve_prev) - self.wind_e_m_s
        ud = 0.5 * (hdot + self.hdot_prev_m_s)
        norm = math.sqrt(un * un + ue * ue + ud * ud) or 1.0
        a_along = ((vn - vn_prev) * un + (ve - ve_prev) * ue + (hdot - self.hdot_prev_m_s) * ud) / (dt * norm)
        self.hdot_prev_m_s = hdot
        # Second-order complementary filter: integrated acceleration at high frequency, measured TAS
        # at low frequency, and an integrator that learns the bias of the projected acceleration (a
        # steady turn leaks some centripetal acceleration into it).
        tas_err = tas - self.tas_f_m_s
        self.accel_bias_m_s2 -= _TAS_FILTER_K2 * tas_err * dt
        accel = a_along - self.accel_bias_m_s2
        self.tas_f_m_s += (accel + _TAS_FILTER_K1 * tas_err) * dt
        self.accel_m_s2 += (accel - self.accel_m_s2) * min(1.0, dt / _ACCEL_FILTER_S)

    def roll(self, err: float, bank_ff: float, gs: float, bank_limit_rad: float, tas: float, phi: float, p: float,
             r: float, beta: float) -> tuple[float, float]:
        """(aileron, rudder) for a course (or heading) error `err` (rad) and a bank feed-forward (rad)."""
        spec = self.spec
        dt = self.dt_s
        turn_rate = spec.course_gain_1_s * err
        bank_cmd = bank_ff + math.atan(max(gs, 1.0) * turn_rate / GRAVITY_M_S2)
        lim = bank_limit_rad
        bank_cmd = -lim if bank_cmd < -lim else lim if bank_cmd > lim else bank_cmd
        # Slew-limit the bank demand: a step to the limit would overshoot it with fast-rolling aircraft.
        step = spec.bank_slew_deg_s * (math.pi / 180.0) * dt
        prev_cmd = self.bank_cmd_rad
        bank_cmd = prev_cmd - step if bank_cmd < prev_cmd - step else prev_cmd + step if bank_cmd > prev_cmd + step else bank_cmd
        self.bank_cmd_rad = bank_cmd
        bank_err = bank_cmd - phi
        if abs(bank_err) < _ROLL_INTEGRATE_RAD:  # integrate trim errors only, not roll-ins (overshoot)
            self.aileron_i += spec.roll_integral_1_s * spec.roll_gain * bank_err * dt
        self.aileron_i = -0.2 if self.aileron_i < -0.2 else 0.2 if self.aileron_i > 0.2 else self.aileron_i
        aileron = spec.roll_gain * bank_err - spec.roll_rate_gain_s * p + self.aileron_i
        r_coord = GRAVITY_M_S2 * math.tan(phi) / max(tas, 1.0)
        rudder = -spec.sideslip_gain * beta - spec.yaw_damper_gain_s * (r - r_coord * math.cos(phi))
        return aileron, rudder

    def pitch_and_throttle(self, alt_cmd_m: float, airspeed_cmd_m_s: float, alt_m: float, hdot: float, tas: float,
                           phi: float, theta: float, q: float) -> tuple[float, float]:
        """(elevator, throttle) for the altitude (m MSL) and true airspeed (m/s) commands: TECS-like."""
        spec = self.spec
        dt = self.dt_s
        tas_f = self.tas_f_m_s
        v = max(tas, 1.0)
        # The altitude reference approaches the command at the climb/sink rates (exponentially over the
        # last metres); the aircraft follows the reference with its rate as feed-forward, and height lost
        # to turbulence (an updraft in a descent, a downdraft in a climb) is made up at up to
        # _CATCH_UP times those rates, so the profile, not just the rate demand, is kept.
        ref_rate = spec.alt_gain_1_s * (alt_cmd_m - self.alt_ref_m)
        ref_rate = -spec.sink_rate_m_s if ref_rate < -spec.sink_rate_m_s else spec.climb_rate_m_s if ref_rate > spec.climb_rate_m_s else ref_rate
        self.alt_ref_m += ref_rate * dt
        hdot_cmd = ref_rate + spec.alt_gain_1_s * (self.alt_ref_m - alt_m)
        lo_rate, hi_rate = -_CATCH_UP * spec.sink_rate_m_s, _CATCH_UP * spec.climb_rate_m_s
        hdot_cmd = lo_rate if hdot_cmd < lo_rate else hi_rate if hdot_cmd > hi_rate else hdot_cmd
        acc_cmd = spec.speed_gain_1_s * (airspeed_cmd_m_s - tas_f)
        al = spec.accel_limit_m_s2
        acc_cmd = -al if acc_cmd < -al else al if acc_cmd > al else acc_cmd
        gamma_cmd = hdot_cmd / v
        gamma = hdot / v
        g = GRAVITY_M_S2
        gamma_err = gamma_cmd - gamma
        accel_err = (acc_cmd - self.accel_m_s2) / g
        ste_err = gamma_err + accel_err
        # Energy balance (TECS's speed weight w: pitch acts on w_h * climb error - w * speed error,
        # w_h = 2 - w). Normally climb and speed weigh alike (w = 1). When the throttle is saturated
        # the energy demand cannot be met and height comes first (w -> 0): a surplus on idle (an
        # updraft, a descent steeper than idle glides) goes into airspeed, a deficit on full power
        # (a downdraft, a climb beyond the engine) comes out of it, until the airspeed nears the
        # envelope's edge, where speed takes over (w -> 2: no overspeed, no stall). The weight
        # moves smoothly: a throttle flickering at its stop in turbulence must not jerk the pitch.
        sat = self.throttle_saturation
        v_cmd = airspeed_cmd_m_s
        band = max(1.0, _SPEED_BAND * v_cmd)
        if sat < 0 and hdot_cmd < _PRIORITY_CLIMB_M_S:
            hi = spec.max_airspeed_m_s if math.isfinite(spec.max_airspeed_m_s) else (1.0 + _OPEN_ENVELOPE) * v_cmd
            w_target = 2.0 * min(1.0, max(0.0, (tas_f - (hi - band)) / band))
        elif sat > 0 and hdot_cmd > -_PRIORITY_CLIMB_M_S:
            lo = spec.min_airspeed_m_s if spec.min_airspeed_m_s > 0.0 else (1.0 - _OPEN_ENVELOPE) * v_cmd
            w_target = 2.0 * min(1.0, max(0.0, (lo + band - tas_f) / band))
        else:
            w_target = 1.0
        self.speed_weight += (w_target - self.speed_weight) * min(1.0, dt / _SPEED_WEIGHT_FILTER_S)
        w = self.speed_weight
        seb_err = (2.0 - w) * gamma_err - w * accel_err
        speed_priority = w > 1.0 and sat != 0
        # Extra drag in a turn (load factor n = 1/cos(bank)) feeds forward into throttle and pitch.
        turn_load = 1.0 / max(math.cos(phi), 0.3) - 1.0
        thr_unclamped = (
            self.throttle_trim
            + spec.throttle_per_gamma * (gamma_cmd + acc_cmd / g)
            + spec.throttle_gain * ste_err
            + self.throttle_i
            + 0.5 * turn_load
        )
        # Anti-windup: integrate only while the throttle is not saturated in the error's direction.
        if not ((thr_unclamped >= 1.0 and ste_err > 0.0) or (thr_unclamped <= 0.0 and ste_err < 0.0)):
            self.throttle_i += spec.throttle_integral_1_s * spec.throttle_gain * ste_err * dt
        throttle = 0.0 if thr_unclamped < 0.0 else 1.0 if thr_unclamped > 1.0 else thr_unclamped
        self.throttle_saturation = 1 if thr_unclamped > 1.0 else -1 if thr_unclamped < 0.0 else 0
        # Flight-path feed-forward, limited to the flight path being flown under speed priority
        # (a climb the engine cannot power must not be asked of the pitch).
        gamma_ff = gamma_cmd
        if speed_priority:
            gamma_ff = min(gamma_cmd, gamma) if sat > 0 else max(gamma_cmd, gamma)
        pitch_cmd = self.pitch_trim_rad + gamma_ff + spec.pitch_gain * seb_err + self.pitch_i
        self.pitch_i += spec.pitch_integral_1_s * spec.pitch_gain * seb_err * dt
        pi_lim = math.radians(15.0)
        self.pitch_i = -pi_lim if self.pitch_i < -pi_lim else pi_lim if self.pitch_i > pi_lim else self.pitch_i
        # JSBSim: elevator +1 is nose down.
        elevator = spec.pitch_att_gain * (theta - pitch_cmd) + spec.pitch_rate_gain_s * q
        return elevator, throttle
