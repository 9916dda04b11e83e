"""What the simulated autopilot sends: one field builder per MAVLink message (a table), the streams and their rates."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dynamics.fdm import GuidanceSample
from mission import link
from dynamics.geodesy import flat_bearing_deg, flat_distance_m
from mission.autopilot.params import PARAM_SPECS, finite_int

if TYPE_CHECKING:
    from mission.autopilot.loop import SimVehicle

log = logging.getLogger(__name__)

# ArduPlane 4.5.6, official release (major<<24 | minor<<16 | patch<<8 | FIRMWARE_VERSION_TYPE_OFFICIAL)
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (6 << 8) | 255
CAPABILITIES = (
    link.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | link.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | link.MAV_PROTOCOL_CAPABILITY_MISSION_INT | link.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | link.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | link.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
SENSORS = (
    link.MAV_SYS_STATUS_SENSOR_3D_GYRO | link.MAV_SYS_STATUS_SENSOR_3D_ACCEL | link.MAV_SYS_STATUS_SENSOR_3D_MAG
    | link.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | link.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | link.MAV_SYS_STATUS_SENSOR_GPS | link.MAV_SYS_STATUS_AHRS
)

# default telemetry: the streams at 1 Hz, the fast ones at the configured rate (simulated time), those on request
ONE_HZ_STREAMS = ("HEARTBEAT", "SYSTEM_TIME", "GPS_RAW_INT")
FAST_STREAMS = ("SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "MISSION_CURRENT")
ON_REQUEST = ("AUTOPILOT_VERSION", "HOME_POSITION", "NAV_CONTROLLER_OUTPUT", "PARAM_VALUE")
STREAMABLE = set(ONE_HZ_STREAMS) | set(FAST_STREAMS) | {"HOME_POSITION", "NAV_CONTROLLER_OUTPUT"}
_MESSAGE_NAMES = {getattr(link, f"MAVLINK_MSG_ID_{n}"): n for n in (*ONE_HZ_STREAMS, *FAST_STREAMS, *ON_REQUEST)}

# the modes whose HEARTBEAT carries the guided flag (the autopilot navigates)
_GUIDED_FLAG_MODES = {link.PlaneMode.AUTO, link.PlaneMode.RTL, link.PlaneMode.LOITER, link.PlaneMode.GUIDED,
                      link.PlaneMode.CIRCLE}


def default_intervals(telemetry_hz: float) -> dict[str, float]:
    """Message name -> simulated seconds between sends, at start and after SET_MESSAGE_INTERVAL's 0 (default)."""
    return {name: 1.0 for name in ONE_HZ_STREAMS} | {name: 1.0 / telemetry_hz for name in FAST_STREAMS}


def message_name(msg_id: float) -> str | None:
    """The name of a message the vehicle sends (streams and on request) from its id, or None (hostile input too)."""
    if not math.isfinite(msg_id) or not 0 <= msg_id < 2**24:
        return None
    return _MESSAGE_NAMES.get(int(msg_id))


def _clamp16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def _wrap_pi_rad(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _wrap180(deg: float) -> int:
    return int((deg + 180) % 360 - 180)


def _time_boot_ms(v: SimVehicle) -> int:
    return int(v.sim_time_s * 1000.0) & 0xFFFFFFFF


def _heartbeat(v: SimVehicle) -> dict[str, Any]:
    if v.expended:
        state = link.MAV_STATE_FLIGHT_TERMINATION
    else:
        state = link.MAV_STATE_ACTIVE if v.armed else link.MAV_STATE_STANDBY
    return dict(type=link.MAV_TYPE_FIXED_WING, autopilot=link.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=v._base_mode(),
                custom_mode=int(v.mode), system_status=state, mavlink_version=3)


def _global_position_int(v: SimVehicle) -> dict[str, Any]:
    s = v._status
    moving = not v.expended
    smp = v._fdm_sample()
    return dict(time_boot_ms=_time_boot_ms(v), lat=round(s.lat_deg * 1e7), lon=round(s.lon_deg * 1e7),
                alt=round(s.alt_m * 1000.0), relative_alt=round((s.alt_m - v.home[2]) * 1000.0),
                vx=_clamp16(smp.velocity_north_m_s * 100.0) if moving else 0,
                vy=_clamp16(smp.velocity_east_m_s * 100.0) if moving else 0,
                vz=_clamp16(-smp.climb_rate_m_s * 100.0) if moving else 0,
                hdg=round(s.heading_deg * 100.0) % 36000)


def _attitude(v: SimVehicle) -> dict[str, Any]:
    smp = v._fdm_sample()
    return dict(time_boot_ms=_time_boot_ms(v), roll=smp.roll_rad, pitch=smp.pitch_rad, yaw=_wrap_pi_rad(smp.heading_rad),
                rollspeed=smp.roll_rate_rad_s, pitchspeed=smp.pitch_rate_rad_s, yawspeed=smp.yaw_rate_rad_s)


def _vfr_hud(v: SimVehicle) -> dict[str, Any]:
    s = v._status
    moving = not v.expended
    return dict(airspeed=s.tas_m_s if moving else 0.0,
                groundspeed=s.ground_speed_m_s if moving else 0.0,
                heading=round(s.heading_deg) % 360,
                throttle=round(v.fdm.throttle_norm * 100) if moving and v.armed else 0,
                alt=s.alt_m, climb=v._fdm_sample().climb_rate_m_s if moving else 0.0)


def _sys_status(v: SimVehicle) -> dict[str, Any]:
    st = v.link.stats()
    total = st.received + st.dropped_rx
    drop = round(10000 * st.dropped_rx / total) if total else 0
    return dict(onboard_control_sensors_present=SENSORS, onboard_control_sensors_enabled=SENSORS,
                onboard_control_sensors_health=0 if v.expended else SENSORS,
                load=min(1000, round(1000 * min(1.0, v.lag_s / 10.0))),
                voltage_battery=12600, current_battery=-1, battery_remaining=-1,
                drop_rate_comm=min(10000, drop), errors_comm=min(65535, st.bad_packets))


def _mission_current(v: SimVehicle) -> dict[str, Any]:
    count = v.mission.count
    if count <= 1:
        mstate = link.MISSION_STATE_NO_MISSION
    elif v._mission_complete:
        mstate = link.MISSION_STATE_COMPLETE
    elif v.mode != link.PlaneMode.AUTO:
        mstate = link.MISSION_STATE_PAUSED
    else:
        mstate = link.MISSION_STATE_ACTIVE
    return dict(seq=v.mission.current_seq, total=count - 1 if count > 1 else 0,
                mission_state=mstate, mission_mode=1 if v.mode == link.PlaneMode.AUTO else 0)


def _system_time(v: SimVehicle) -> dict[str, Any]:
    epoch = v.epoch_unix_s if v.epoch_unix_s is not None else time.time()
    return dict(time_unix_usec=round((epoch + v.sim_time_s) * 1e6), time_boot_ms=_time_boot_ms(v))


def _gps_raw_int(v: SimVehicle) -> dict[str, Any]:
    s = v._status
    return dict(time_usec=round(v.sim_time_s * 1e6), fix_type=3,
                lat=round(s.lat_deg * 1e7), lon=round(s.lon_deg * 1e7), alt=round(s.alt_m * 1000),
                eph=100, epv=150, vel=round(s.ground_speed_m_s * 100) if not v.expended else 0,
                cog=round(s.track_deg * 100) % 36000, satellites_visible=12)


def _autopilot_version(v: SimVehicle) -> dict[str, Any]:
    return dict(capabilities=CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
                uid=v.config.sysid, flight_custom_version=list(b"avops\0\0\0"))


def _home_position(v: SimVehicle) -> dict[str, Any]:
    lat, lon, alt = v.home
    return dict(latitude=round(lat * 1e7), longitude=round(lon * 1e7), altitude=round(alt * 1000),
                q=[1.0, 0.0, 0.0, 0.0], time_usec=round(v.sim_time_s * 1e6))


def _nav_controller_output(v: SimVehicle) -> dict[str, Any]:
    s = v._status
    tgt = v._nav.target
    if tgt is None:
        dist, brg, alt_err = 0, 0, 0.0
    else:
        dist = round(flat_distance_m(s.lat_deg, s.lon_deg, tgt[0], tgt[1]))
        brg = round(flat_bearing_deg(s.lat_deg, s.lon_deg, tgt[0], tgt[1]))
        alt_err = tgt[2] - s.alt_m
    return dict(nav_roll=math.degrees(v.fdm.roll_rad), nav_pitch=math.degrees(v.fdm.pitch_rad),
                nav_bearing=_wrap180(brg), target_bearing=_wrap180(brg), wp_dist=min(65535, dist), alt_error=alt_err,
                aspd_error=v.target_airspeed_m_s - s.tas_m_s, xtrack_error=0.0)


# message name -> its fields now (simulated time); PARAM_VALUE is sent by the parameter handler
FIELDS: dict[str, Callable[[SimVehicle], dict[str, Any]]] = {
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position_int,
    "ATTITUDE": _attitude,
    "VFR_HUD": _vfr_hud,
    "SYS_STATUS": _sys_status,
    "MISSION_CURRENT": _mission_current,
    "SYSTEM_TIME": _system_time,
    "GPS_RAW_INT": _gps_raw_int,
    "AUTOPILOT_VERSION": _autopilot_version,
    "HOME_POSITION": _home_position,
    "NAV_CONTROLLER_OUTPUT": _nav_controller_output,
}


class Telemetry:
    """SimVehicle's sending side: the streams due now, a message by name, STATUSTEXT (a mixin of SimVehicle)."""

    def _statustext(self: SimVehicle, severity: int, text: str) -> None:
        log.info("vehicle %d: %s", self.config.sysid, text)
        self._send(link.message("STATUSTEXT", severity=severity, text=text.encode()[:50]))

    def _base_mode(self: SimVehicle) -> int:
        base = link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in (link.PlaneMode.MANUAL,):
            base |= link.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif self.mode in _GUIDED_FLAG_MODES:
            base |= link.MAV_MODE_FLAG_GUIDED_ENABLED | link.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= link.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= link.MAV_MODE_FLAG_SAFETY_ARMED
        return base

    def _fdm_sample(self: SimVehicle) -> GuidanceSample:
        """JSBSim's state as `Fdm.guidance_sample()` gives it, read once per simulated instant."""
        if self._sample is None or self._sample_t != self.sim_time_s:
            self._sample = self.fdm.guidance_sample()
            self._sample_t = self.sim_time_s
        return self._sample

    def _send_named(self: SimVehicle, name: str, peer: int | None = None, param2: float = 0.0) -> bool:
        """Send message `name` as it reads now; False for one the vehicle does not send."""
        build = FIELDS.get(name)
        if build is None:
            if name == "PARAM_VALUE" and 0 <= finite_int(param2, -1) < len(PARAM_SPECS):
                self._send_param(finite_int(param2, -1), peer)
                return True
            return False
        try:
            # straight from the fields: the streams are most of what a vehicle sends
            self.link.send_message(name, peer=peer, **build(self))
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True
        return True

    def _telemetry(self: SimVehicle) -> None:
        t = self.sim_time_s
        due = self._due
        for name, interval in self._intervals.items():
            if t + 1e-9 >= due[name]:
                # next due one interval after the last due time, not after now: the average rate holds
                due[name] = max(due[name] + interval, t - interval)
                self._send_named(name)
