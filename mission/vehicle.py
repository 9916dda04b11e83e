"""The simulated autopilot behind `avops vehicle`: a JSBSim aircraft flown by dynamics/ guidance behind MAVLink 2.

It behaves like ArduPlane where a ground station can tell (HEARTBEAT says MAV_AUTOPILOT_ARDUPILOTMEGA,
ArduPlane mode numbers, mission item 0 is home and reads back as the home position, the mission
protocol with MISSION_REQUEST_INT and MISSION_ACK codes, COMMAND_ACK for every command) and it
flies the aircraft through `dynamics.guidance` (legs, loiters, airspeed and altitude hold).

Time: the vehicle's simulated clock is ``(wall - epoch_unix_s) * speedup`` (simulated seconds since
the epoch, which every vehicle of one run shares). All MAVLink timestamps (time_boot_ms, SYSTEM_TIME)
and message rates are in simulated time; protocol timeouts (mission re-requests) are in wall time,
because the ground station lives in wall time. A vehicle that cannot keep the pace runs flat out,
reports its lag (`AutopilotState.lag_s`, a STATUSTEXT) and catches up; it never drifts silently.

Public API: `VehicleConfig`, `SimVehicle` (`SimVehicle(config).run()`), `AutopilotState`,
`MissionProtocol` (the mission micro-service alone, usable without a flight model),
`VehicleInputError`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import select
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from dynamics.errors import DynamicsError
from dynamics.flight_time import leg_performance
from dynamics.task_geometry import LegPerformance, approach_turn
from mission import link
from mission.errors import MissionError
from mission.items import MissionItem

log = logging.getLogger(__name__)

# ArduPlane defaults for the few parameters this vehicle has
WP_RADIUS_DEFAULT_M = 90.0
WP_LOITER_RAD_DEFAULT_M = 60.0
ALT_HOLD_RTL_DEFAULT_CM = 10000.0

MAX_MISSION_ITEMS = 700  # ArduPilot on a board with 16 kB of mission storage holds 724
MISSION_RETRY_DEFAULT_S = 0.1  # wall seconds between re-requests of a missing item
MISSION_TIMEOUT_DEFAULT_S = 8.0  # wall seconds without progress before an upload is cancelled
RESEND_ACK_WINDOW_S = 10.0
STALE_UPLOAD_S = 1.0  # wall seconds without progress after which another client's MISSION_COUNT takes over  # a re-sent last item within this is answered with the final ACK again

NAV_PERIOD_S = 0.05  # simulated seconds between guidance / navigation updates (20 Hz, ArduPlane's nav is 50 Hz)
MIN_SLEEP_S = 0.005  # wall seconds the paced loop sleeps at least between bursts of simulation
LAG_REPORT_S = 2.0  # simulated seconds of lag before the vehicle says it cannot keep the pace
LAG_REPORT_INTERVAL_S = 5.0  # wall seconds between lag STATUSTEXTs

FORCE_DISARM_MAGIC = 21196
MIN_RADIUS_M = 2.0  # a waypoint is reached within this however small its radius (guidance needs a leg >= 1 m)
TURN_DONE_DEG = 5.0  # waypoint approach: the turn ends when the track is this close to the bearing
TURN_REDECIDE_DEG = 60.0  # an approach turn this much past the model's angle is decided again
# an approach turn is decided again when the airspeed asked for moves this fraction away from the one it was
# decided at: a waypoint reached at a paced-up speed is turned from at cruise a moment later (a T-6 that
# decided at 108 m/s, where the next point lay inside its circle, flew 310 deg the long way at 90 m/s)
TURN_REDECIDE_AIRSPEED_FRACTION = 0.05
# degrees of bank past the aircraft's limit an approach turn may use to meet a point that has slid inside its turn
# circle (see SimVehicle._approach_bank_deg)
BANK_RESERVE_DEG = 8.0
FASTER_FRACTION = 1.03  # ... while it flies this many times the airspeed asked for, or more
TURN_PHASE_MAX_S = 120.0  # ... or after this long (a point inside the turn circle)  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight

EARTH_A_M = 6378137.0
EARTH_E2 = 6.69437999014e-3

NAV_COMMANDS = {
    link.MAV_CMD_NAV_WAYPOINT, link.MAV_CMD_NAV_LOITER_UNLIM, link.MAV_CMD_NAV_LOITER_TIME,
    link.MAV_CMD_NAV_LOITER_TURNS, link.MAV_CMD_NAV_TAKEOFF, link.MAV_CMD_NAV_RETURN_TO_LAUNCH,
}
DO_COMMANDS = {link.MAV_CMD_DO_CHANGE_SPEED, link.MAV_CMD_DO_JUMP, link.MAV_CMD_DO_FLIGHTTERMINATION}
SUPPORTED_COMMANDS = NAV_COMMANDS | DO_COMMANDS
LOCATION_FRAMES = {
    link.MAV_FRAME_GLOBAL, link.MAV_FRAME_GLOBAL_RELATIVE_ALT, link.MAV_FRAME_GLOBAL_INT,
    link.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
RELATIVE_FRAMES = {link.MAV_FRAME_GLOBAL_RELATIVE_ALT, link.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
MISSION_FRAMES = LOCATION_FRAMES | {link.MAV_FRAME_MISSION}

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

# default telemetry: message name -> interval in simulated seconds
DEFAULT_TELEMETRY_HZ = 4.0
ONE_HZ_STREAMS = ("HEARTBEAT", "SYSTEM_TIME", "GPS_RAW_INT")
FAST_STREAMS = ("SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "MISSION_CURRENT")
ON_REQUEST = ("AUTOPILOT_VERSION", "HOME_POSITION", "NAV_CONTROLLER_OUTPUT", "PARAM_VALUE")


class VehicleInputError(MissionError):
    """Raised when a vehicle option is invalid; the message names the option and the value found."""

    exit_code = 2


@dataclasses.dataclass(frozen=True)
class VehicleConfig:
    """How to start one simulated vehicle (SI units; altitudes AMSL; headings true, degrees)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    aircraft: str = "c172p"
    airspeed_m_s: float | None = None  # None: the aircraft's cruise airspeed
    sysid: int = 1
    address: str = "tcpin:127.0.0.1:5760"  # tcpin:/udpin: listen, tcp:/udpout: connect
    speedup: float = 1.0
    epoch_unix_s: float | None = None  # None: the vehicle's own start
    seed: int = 0
    loss: float = 0.0
    signing_key: bytes | None = None
    telemetry_hz: float = DEFAULT_TELEMETRY_HZ
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"  # none | light | moderate (JSBSim's Milspec model, seeded by `seed`)
    mission_retry_s: float = MISSION_RETRY_DEFAULT_S
    mission_timeout_s: float = MISSION_TIMEOUT_DEFAULT_S
    fdm_rate_hz: float = 120.0  # JSBSim integration rate (dynamics' flight times use 120 Hz)
    parent_pid: int | None = None  # exit when this process is gone (fleet children)
    # a pipe from the parent: a line "epoch <unix s>" sets the epoch (when none was given: the clock
    # stands still until then); end of file means the parent is gone and the vehicle stops
    control_fd: int | None = None

    def __post_init__(self) -> None:
        checks = [
            ("lat-deg", self.lat_deg, -90.0 <= self.lat_deg <= 90.0, "a latitude in [-90, 90]"),
            ("lon-deg", self.lon_deg, -180.0 <= self.lon_deg <= 180.0, "a longitude in [-180, 180]"),
            ("alt-m", self.alt_m, math.isfinite(self.alt_m) and 20.0 <= self.alt_m <= 15000.0,
             "an altitude AMSL in [20, 15000] m (the vehicle starts airborne)"),
            ("heading-deg", self.heading_deg, math.isfinite(self.heading_deg), "a finite heading"),
            ("sysid", self.sysid, 1 <= self.sysid <= 254, "a system id in 1..254"),
            ("speedup", self.speedup, math.isfinite(self.speedup) and 0.01 <= self.speedup <= 10000.0,
             "a factor in [0.01, 10000]"),
            ("loss", self.loss, 0.0 <= self.loss < 1.0, "a probability in [0, 1)"),
            ("telemetry-hz", self.telemetry_hz, 0.1 <= self.telemetry_hz <= 50.0, "a rate in [0.1, 50] Hz"),
            ("wind-speed-m-s", self.wind_speed_m_s, 0.0 <= self.wind_speed_m_s <= 40.0, "a speed in [0, 40] m/s"),
            ("mission-retry-s", self.mission_retry_s, 0.001 <= self.mission_retry_s <= 10.0, "[0.001, 10] s"),
            ("mission-timeout-s", self.mission_timeout_s, 0.1 <= self.mission_timeout_s <= 600.0, "[0.1, 600] s"),
            ("fdm-rate-hz", self.fdm_rate_hz, 20.0 <= self.fdm_rate_hz <= 1000.0, "a rate in [20, 1000] Hz"),
        ]
        if self.airspeed_m_s is not None:
            checks.append(("airspeed-m-s", self.airspeed_m_s,
                           math.isfinite(self.airspeed_m_s) and 5.0 <= self.airspeed_m_s <= 400.0,
                           "an airspeed in [5, 400] m/s"))
        for name, value, ok, expected in checks:
            if not ok:
                raise VehicleInputError(f"--{name}: expected {expected}, found {value!r}")


@dataclasses.dataclass(frozen=True)
class AutopilotState:
    """A snapshot of the simulated autopilot (simulated time; SI units; altitudes AMSL)."""

    sim_time_s: float
    mode: str
    custom_mode: int
    armed: bool
    expended: bool
    lat_deg: float
    lon_deg: float
    alt_m: float
    airspeed_m_s: float
    ground_speed_m_s: float
    heading_deg: float
    target_airspeed_m_s: float
    mission_count: int  # items including home (seq 0)
    current_seq: int
    reached: tuple[int, ...]  # seqs reported reached, in order
    lag_s: float  # simulated seconds behind the wall-clock pace now
    max_lag_s: float
    link: link.LinkStats
    handler_errors: int  # messages whose handling raised (logged with a traceback)


# ----------------------------------------------------------------------------------------------
# Geometry: a flat-earth approximation good to ~1e-4 over the few km of a leg; cheaper than geodesics


def local_offset_m(lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(north_m, east_m) of a point from a reference, on the WGS-84 ellipsoid's local radii."""
    phi = math.radians(0.5 * (lat0_deg + lat_deg))
    s2 = math.sin(phi) ** 2
    w = math.sqrt(1.0 - EARTH_E2 * s2)
    r_meridian = EARTH_A_M * (1.0 - EARTH_E2) / (w * w * w)
    r_normal = EARTH_A_M / w
    dlon = (lon_deg - lon0_deg + 540.0) % 360.0 - 180.0
    return (math.radians(lat_deg - lat0_deg) * r_meridian, math.radians(dlon) * r_normal * math.cos(phi))


def flat_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Horizontal distance between two points (metres, see `local_offset_m`)."""
    n, e = local_offset_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.hypot(n, e)


def bearing_deg(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """True bearing from point 1 to point 2 in [0, 360) degrees (see `local_offset_m`)."""
    n, e = local_offset_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.degrees(math.atan2(e, n)) % 360.0


# ----------------------------------------------------------------------------------------------
# The mission micro-service


Send = Callable[[Any, int | None], None]  # (message, peer or None for all)


@dataclasses.dataclass
class _Upload:
    peer: int
    src: tuple[int, int]
    count: int
    mission_type: int
    items: list[MissionItem]
    expected: int
    last_request_wall_s: float
    last_progress_wall_s: float
    int_items: bool = True


class MissionProtocol:
    """MAVLink's mission micro-service as ArduPilot answers it, for the MISSION list (fence/rally are empty).

    Upload: MISSION_COUNT -> MISSION_REQUEST_INT (re-sent every `retry_s` wall seconds until the item
    comes) -> MISSION_ITEM_INT or MISSION_ITEM -> ... -> MISSION_ACK. The new mission replaces the old
    one only when complete (a failed upload keeps the old mission). Item 0 is home: it is stored as
    sent but always read back as the current home (ArduPilot). Download: MISSION_REQUEST_LIST ->
    MISSION_COUNT, then MISSION_REQUEST_INT -> MISSION_ITEM_INT, MISSION_REQUEST -> MISSION_ITEM.
    MISSION_CLEAR_ALL keeps only home; MISSION_SET_CURRENT moves the current item.

    ACK codes: ACCEPTED; NO_SPACE (count > MAX_MISSION_ITEMS); UNSUPPORTED (a fence/rally upload, a
    command this vehicle cannot fly); UNSUPPORTED_FRAME; INVALID_PARAM5_X / INVALID_PARAM6_Y (latitude
    or longitude out of range); INVALID_PARAM1..4 (NaN or infinite where a number is needed);
    INVALID_SEQUENCE (a download request past the end); DENIED (an upload while another client's is
    in progress and has progressed within STALE_UPLOAD_S, or the vehicle is expended);
    OPERATION_CANCELLED (no progress for `timeout_s`, or a stale upload taken over by another client).
    Items out of sequence during an upload are ignored and the expected one re-requested (under
    loss, duplicates are normal).
    """

    def __init__(self, sysid: int, compid: int, send: Send, home_item: Callable[[], MissionItem],
                 on_changed: Callable[[], None], retry_s: float = MISSION_RETRY_DEFAULT_S,
                 timeout_s: float = MISSION_TIMEOUT_DEFAULT_S):
        self.sysid = sysid
        self.compid = compid
        self._send = send
        self._home_item = home_item
        self._on_changed = on_changed
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.items: list[MissionItem] = [home_item()]
        self.current_seq = 0
        self.upload: _Upload | None = None
        self.denied = False  # set by the vehicle when expended
        self._last_done: tuple[int, tuple[int, int], int, float] | None = None  # peer, src, count, wall
        self.uploads_accepted = 0
        self.uploads_failed = 0
        self.ignored_items = 0

    # -- helpers -----------------------------------------------------------------------------

    @property
    def count(self) -> int:
        return len(self.items)

    def _ack(self, peer: int | None, src: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(link.message("MISSION_ACK", target_system=src[0], target_component=src[1], type=result,
                                mission_type=mission_type), peer)

    def _request(self, up: _Upload) -> None:
        name = "MISSION_REQUEST_INT"
        self._send(link.message(name, target_system=up.src[0], target_component=up.src[1], seq=up.expected,
                                mission_type=up.mission_type), up.peer)

    def item_for_download(self, seq: int) -> MissionItem:
        """Item `seq` as it reads back: home for 0, `current` set on the current item."""
        item = self._home_item() if seq == 0 else self.items[seq]
        return dataclasses.replace(item, seq=seq, current=1 if seq == self.current_seq else 0)

    # -- entry points ----------------------------------------------------------------------------

    def handle(self, msg: Any, peer: int, now_wall_s: float) -> bool:
        """Handle a mission-protocol message addressed to us from link peer `peer`; True if it was one."""
        mtype = msg.get_type()
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            return False
        handler(self, msg, peer, (msg.get_srcSystem(), msg.get_srcComponent()), now_wall_s)
        return True

    def tick(self, now_wall_s: float) -> None:
        """Re-request a missing item, or cancel an upload that has made no progress for too long."""
        up = self.upload
        if up is None:
            return
        if now_wall_s - up.last_progress_wall_s > self.timeout_s:
            log.info("mission upload from %s cancelled: no item %d for %.1f s", up.src, up.expected, self.timeout_s)
            self._ack(up.peer, up.src, link.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
            self.uploads_failed += 1
            return
        if now_wall_s - up.last_request_wall_s >= self.retry_s:
            up.last_request_wall_s = now_wall_s
            self._request(up)

    # -- handlers --------------------------------------------------------------------------------

    def _on_count(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        count = int(msg.count)
        mtype = int(getattr(msg, "mission_type", 0))
        if self.denied:
            self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)
            return
        up = self.upload
        if up is not None and (up.peer, up.src) != (peer, src):
            if now - up.last_progress_wall_s < STALE_UPLOAD_S:
                self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)  # another client is uploading
                return
            # a client that went quiet must not lock the others out until the timeout
            log.info("mission upload from %s dropped: stale, %s starts one", up.src, src)
            self._ack(up.peer, up.src, link.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
            self.uploads_failed += 1
        if mtype != link.MAV_MISSION_TYPE_MISSION:
            # no fence or rally points on this vehicle: an empty list is fine, anything else is not
            self._ack(peer, src, link.MAV_MISSION_ACCEPTED if count == 0 else link.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > MAX_MISSION_ITEMS:
            self.upload = None
            self._ack(peer, src, link.MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            self.upload = None
            self._replace([self._home_item()])
            self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)
            return
        self.upload = _Upload(peer=peer, src=src, count=count, mission_type=mtype, items=[], expected=0,
                              last_request_wall_s=now, last_progress_wall_s=now)
        self._request(self.upload)

    def _on_item(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        up = self.upload
        seq = int(msg.seq)
        if up is None or (up.peer, up.src) != (peer, src) or mtype != up.mission_type:
            done = self._last_done
            if (done is not None and done[0] == peer and done[1] == src and seq == done[2] - 1
                    and now - done[3] < RESEND_ACK_WINDOW_S):
                # the client did not hear our final ACK and sent the last item again
                self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)
            else:
                self.ignored_items += 1
            return
        if seq != up.expected:
            self.ignored_items += 1
            up.last_request_wall_s = now
            self._request(up)
            return
        result, item = self._convert(msg)
        if result != link.MAV_MISSION_ACCEPTED:
            log.info("mission upload from %s: item %d rejected with %s", src, seq,
                     link.enum_name("MAV_MISSION_RESULT", result))
            self._ack(peer, src, result, mtype)
            self.upload = None
            self.uploads_failed += 1
            return
        assert item is not None
        up.items.append(item)
        up.expected += 1
        up.last_progress_wall_s = now
        up.last_request_wall_s = now
        if up.expected < up.count:
            self._request(up)
            return
        self.upload = None
        self._replace(up.items)
        self._last_done = (peer, src, up.count, now)
        self.uploads_accepted += 1
        self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)

    def _convert(self, msg: Any) -> tuple[int, MissionItem | None]:
        """Validate a MISSION_ITEM(_INT) and convert it to the stored (int) form."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        frame = int(msg.frame)
        command = int(msg.command)
        params = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        codes = (link.MAV_MISSION_INVALID_PARAM1, link.MAV_MISSION_INVALID_PARAM2,
                 link.MAV_MISSION_INVALID_PARAM3, link.MAV_MISSION_INVALID_PARAM4)
        seq = int(msg.seq)
        if seq != 0 and command not in SUPPORTED_COMMANDS:
            return link.MAV_MISSION_UNSUPPORTED, None
        if frame not in MISSION_FRAMES:
            return link.MAV_MISSION_UNSUPPORTED_FRAME, None
        for i, p in enumerate(params):
            if math.isinf(p):
                return codes[i], None
        if is_int:
            x, y = int(msg.x), int(msg.y)
        else:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return (link.MAV_MISSION_INVALID_PARAM5_X if not math.isfinite(msg.x)
                        else link.MAV_MISSION_INVALID_PARAM6_Y), None
            # MISSION_ITEM carries degrees as float; ArduPilot stores 1e-7 degree integers
            x, y = round(float(msg.x) * 1e7), round(float(msg.y) * 1e7)
        z = float(msg.z)
        if command in NAV_COMMANDS and command != link.MAV_CMD_NAV_RETURN_TO_LAUNCH or seq == 0:
            if not -900_000_000 <= x <= 900_000_000:
                return link.MAV_MISSION_INVALID_PARAM5_X, None
            if not -1_800_000_000 <= y <= 1_800_000_000:
                return link.MAV_MISSION_INVALID_PARAM6_Y, None
            if not math.isfinite(z):
                return link.MAV_MISSION_INVALID_PARAM7, None
        if not math.isfinite(z) and not math.isnan(z):
            return link.MAV_MISSION_INVALID_PARAM7, None
        if command == link.MAV_CMD_DO_JUMP and not (math.isfinite(params[0]) and 0 <= params[0] < 65536):
            return link.MAV_MISSION_INVALID_PARAM1, None
        if command == link.MAV_CMD_NAV_LOITER_TIME and not (math.isfinite(params[0]) and params[0] >= 0):
            return link.MAV_MISSION_INVALID_PARAM1, None
        if command == link.MAV_CMD_NAV_LOITER_TURNS and not (math.isfinite(params[0]) and params[0] >= 0):
            return link.MAV_MISSION_INVALID_PARAM1, None
        try:
            item = MissionItem(seq=seq, frame=frame, command=command, current=int(msg.current),
                               autocontinue=int(msg.autocontinue), param1=params[0], param2=params[1],
                               param3=params[2], param4=params[3], x=x, y=y, z=z,
                               mission_type=int(getattr(msg, "mission_type", 0)))
        except MissionError as exc:
            log.info("mission item %d rejected: %s", seq, exc)
            return link.MAV_MISSION_INVALID, None
        return link.MAV_MISSION_ACCEPTED, item

    def _replace(self, items: list[MissionItem]) -> None:
        self.items = items
        if self.current_seq >= len(items):
            self.current_seq = 0
        self._on_changed()

    def _on_request_list(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        count = self.count if mtype == link.MAV_MISSION_TYPE_MISSION else 0
        self._send(link.message("MISSION_COUNT", target_system=src[0], target_component=src[1], count=count,
                                mission_type=mtype), peer)

    def _on_request(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        seq = int(msg.seq)
        if mtype != link.MAV_MISSION_TYPE_MISSION or not 0 <= seq < self.count:
            self._ack(peer, src, link.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = self.item_for_download(seq)
        fields = dict(target_system=src[0], target_component=src[1], seq=seq, frame=item.frame,
                      command=item.command, current=item.current, autocontinue=item.autocontinue,
                      param1=item.param1, param2=item.param2, param3=item.param3, param4=item.param4, z=item.z,
                      mission_type=mtype)
        if msg.get_type() == "MISSION_REQUEST_INT":
            self._send(link.message("MISSION_ITEM_INT", x=item.x, y=item.y, **fields), peer)
        else:
            self._send(link.message("MISSION_ITEM", x=item.x / 1e7, y=item.y / 1e7, **fields), peer)

    def _on_clear_all(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if self.denied:
            self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)
            return
        if mtype == link.MAV_MISSION_TYPE_MISSION or mtype == link.MAV_MISSION_TYPE_ALL:
            self.upload = None
            self._replace([self._home_item()])
        self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)

    def _on_set_current(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        self.set_current(int(msg.seq))

    def set_current(self, seq: int) -> bool:
        """Make `seq` the current item (False when out of range; the caller reports it)."""
        if not 0 <= seq < self.count:
            return False
        self.current_seq = seq
        self._on_changed()
        return True

    def _on_ack(self, msg: Any, peer: int, src: tuple[int, int], now: float) -> None:
        # the end of a download; nothing to do
        return

    _HANDLERS = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
        "MISSION_ACK": _on_ack,
    }


# ----------------------------------------------------------------------------------------------
# Parameters


@dataclasses.dataclass(frozen=True)
class _ParamSpec:
    name: str
    low: float
    high: float
    read_only: bool = False


_PARAM_SPECS = (
    _ParamSpec("SYSID_THISMAV", 1, 254, read_only=True),  # set with --sysid
    _ParamSpec("WP_RADIUS", 1, 32767),  # m: acceptance radius when an item's param2 is 0
    _ParamSpec("WP_LOITER_RAD", -32767, 32767),  # m: loiter radius (negative: counter-clockwise)
    _ParamSpec("AIRSPEED_CRUISE", 5, 400),  # m/s: target (true) airspeed of AUTO, LOITER, RTL, GUIDED
    _ParamSpec("AIRSPEED_MIN", 5, 400),  # m/s: DO_CHANGE_SPEED is clamped to [MIN, MAX]
    _ParamSpec("AIRSPEED_MAX", 5, 400),
    _ParamSpec("ALT_HOLD_RTL", -1, 1_000_000),  # cm above home for RTL; -1: keep the current altitude
)


# ----------------------------------------------------------------------------------------------
# The vehicle


class _Nav:
    """What the navigator is doing for the current mission item (mutable, private to SimVehicle)."""

    __slots__ = ("seq", "started", "kind", "target", "radius_m", "loiter_start_s", "phase", "phase_start_s",
                 "turn_sign", "turn_left_deg", "last_heading_deg", "turn_airspeed_m_s")

    def __init__(self) -> None:
        self.seq = -1
        self.started = False
        self.kind = ""
        self.target: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
        self.radius_m = 0.0
        self.loiter_start_s: float | None = None
        self.phase = ""  # waypoints: "turn" (heading hold toward it), then "leg" (straight-line following)
        self.phase_start_s = 0.0
        self.turn_sign: int | None = None  # the approach turn's direction (+1 right), None: not decided yet
        self.turn_left_deg = 0.0  # how much more of it (nose, as the model's air-frame angle) before it is decided again
        self.last_heading_deg = 0.0
        self.turn_airspeed_m_s = 0.0  # the airspeed the turn was decided at (its radius goes as its square)


class SimVehicle:
    """One simulated autopilot: a JSBSim aircraft flown by `dynamics.guidance.Pilot` behind a MAVLink link.

    `run()` serves the link and flies, paced against the epoch, until `stop()` (or SIGTERM in the
    command), a wall-clock or simulated-time limit, or the parent process going away.
    `state()` is a snapshot. Not thread-safe except `stop()`.
    """

    def __init__(self, config: VehicleConfig, tap: link.Tap | None = None) -> None:
        from dynamics.fdm import GRAVITY_M_S2, Atmosphere, Fdm
        from dynamics.geodesy import GeoPoint
        from dynamics.guidance import GuidanceSpec, Pilot, Turn

        self.config = config
        self._GeoPoint = GeoPoint
        self._Turn = Turn
        ac = _aircraft_profile(config.aircraft)
        cruise = config.airspeed_m_s if config.airspeed_m_s is not None else ac["cruise_tas_m_s"]
        if cruise is None:
            raise VehicleInputError(
                f"--airspeed-m-s: needed for aircraft {config.aircraft!r} (no characterised cruise airspeed)")
        self.fdm = Fdm(ac["model"], dt_s=1.0 / config.fdm_rate_hz)
        self.fdm.set_atmosphere(Atmosphere(wind_speed_m_s=config.wind_speed_m_s, wind_from_deg=config.wind_from_deg,
                                           turbulence=config.turbulence, seed=config.seed))
        start = GeoPoint(config.lat_deg, config.lon_deg, config.alt_m)
        self.fdm.start_trimmed(start, heading_deg=config.heading_deg, airspeed_m_s=cruise, gear_up=ac["gear_up"])
        spec = ac["guidance"] if ac["guidance"] is not None else GuidanceSpec()
        self.pilot = Pilot(self.fdm, spec)
        self._approach_perf = _approach_performance(config.aircraft, config.turbulence, cruise,
                                                    GRAVITY_M_S2 * math.tan(math.radians(spec.bank_limit_deg)))
        steps = max(1, round(1.0 / (spec.rate_hz * self.fdm.dt_s)))
        self.nav_period_s = steps * self.fdm.dt_s
        self._fdm_t0 = self.fdm.time_s

        self.home = (config.lat_deg, config.lon_deg, config.alt_m)
        self.params: dict[str, float] = {
            "SYSID_THISMAV": float(config.sysid),
            "WP_RADIUS": WP_RADIUS_DEFAULT_M,
            "WP_LOITER_RAD": float(ac["loiter_radius_m"] or WP_LOITER_RAD_DEFAULT_M),
            "AIRSPEED_CRUISE": float(cruise),
            "AIRSPEED_MIN": float(ac["min_tas_m_s"] or 0.7 * cruise),
            "AIRSPEED_MAX": float(ac["max_tas_m_s"] or 1.3 * cruise),
            "ALT_HOLD_RTL": ALT_HOLD_RTL_DEFAULT_CM,
        }
        self.link = link.open_link(config.address, src_system=config.sysid, src_component=link.MAV_COMP_ID_AUTOPILOT1,
                                   signing_key=config.signing_key, loss=config.loss, seed=config.seed, tap=tap,
                                   batch=True)
        self.mission = MissionProtocol(config.sysid, link.MAV_COMP_ID_AUTOPILOT1, self._send, self._home_item,
                                       self._mission_changed, retry_s=config.mission_retry_s,
                                       timeout_s=config.mission_timeout_s)
        self.sim_time_s = 0.0
        self.epoch_unix_s: float | None = config.epoch_unix_s
        if self.epoch_unix_s is None and config.control_fd is None:
            self.epoch_unix_s = time.time()
        self._control_buf = b""
        self._control_check_s = 0.0
        self.mode = link.PlaneMode.LOITER
        self.armed = True  # started airborne, engine running
        self.expended = False
        self.target_airspeed_m_s = float(cruise)
        self.reached: deque[int] = deque(maxlen=1000)  # bounded: a DO_JUMP loop may reach items for ever
        self._nav = _Nav()
        self._jumps: dict[int, int] = {}
        self._guided_target: tuple[float, float, float, float] | None = None
        self.lag_s = 0.0
        self.max_lag_s = 0.0
        self._lag_reported_wall_s = -math.inf
        self._lagging = False
        self.handler_errors = 0
        self._stop = False
        self._status: Any = self.pilot.status()
        period = 1.0 / config.telemetry_hz
        self._intervals: dict[str, float] = {name: 1.0 for name in ONE_HZ_STREAMS}
        self._intervals.update({name: period for name in FAST_STREAMS})
        self._due: dict[str, float] = dict.fromkeys(self._intervals, 0.0)
        self._boot_heartbeat_wall_s = -math.inf
        self._mission_complete = False
        self._after_ack: list[Callable[[], Any]] = []
        self._sample: tuple[float, ...] = ()
        self._sample_t = math.nan
        self._enter_mode(link.PlaneMode.LOITER)

    # -- public ----------------------------------------------------------------------------------

    @property
    def address(self) -> str:
        """Where the vehicle listens or sends (``tcp:127.0.0.1:PORT`` once bound)."""
        return self.link.address

    def stop(self) -> None:
        """Make `run()` return at its next iteration (safe from a signal handler or another thread)."""
        self._stop = True

    def state(self) -> AutopilotState:
        """A snapshot of the autopilot."""
        s = self._status
        return AutopilotState(
            sim_time_s=self.sim_time_s, mode=link.mode_name(int(self.mode)), custom_mode=int(self.mode),
            armed=self.armed, expended=self.expended, lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_m=s.alt_m,
            airspeed_m_s=0.0 if self.expended else s.tas_m_s, ground_speed_m_s=0.0 if self.expended else s.ground_speed_m_s,
            heading_deg=s.heading_deg, target_airspeed_m_s=self.target_airspeed_m_s,
            mission_count=self.mission.count, current_seq=self.mission.current_seq, reached=tuple(self.reached),
            lag_s=self.lag_s, max_lag_s=self.max_lag_s, link=self.link.stats(), handler_errors=self.handler_errors)

    def target_sim_time_s(self, now_wall_s: float | None = None) -> float:
        """The simulated time the pace asks for at wall time `now_wall_s` (negative before the epoch)."""
        if self.epoch_unix_s is None:
            return -math.inf  # waiting for the epoch from the control pipe
        now = time.time() if now_wall_s is None else now_wall_s
        return (now - self.epoch_unix_s) * self.config.speedup

    def run(self, max_wall_s: float | None = None, max_sim_time_s: float | None = None) -> AutopilotState:
        """Serve the link and fly, paced against the epoch, until stopped or a limit is reached."""
        wall_start = time.monotonic()
        parent_check = 0.0
        speedup = self.config.speedup
        try:
            while not self._stop:
                now_mono = time.monotonic()
                if max_wall_s is not None and now_mono - wall_start >= max_wall_s:
                    break
                if max_sim_time_s is not None and self.sim_time_s >= max_sim_time_s:
                    break
                if self.config.parent_pid is not None and now_mono - parent_check > 0.5:
                    parent_check = now_mono
                    if not _process_alive(self.config.parent_pid) or os.getppid() == 1:
                        log.warning("parent process %d is gone: stopping", self.config.parent_pid)
                        break
                if self.config.control_fd is not None and now_mono - self._control_check_s > 0.1:
                    self._control_check_s = now_mono
                    if not self._read_control():
                        log.warning("vehicle %d: control pipe closed (parent gone): stopping", self.config.sysid)
                        break
                target = self.target_sim_time_s()
                if target < 0.0:
                    # before the epoch the clock stands still; stay visible with a 1 Hz (wall) heartbeat
                    wall = time.time()
                    if wall - self._boot_heartbeat_wall_s >= 1.0:
                        self._boot_heartbeat_wall_s = wall
                        self._send_named("HEARTBEAT")
                    self._service_link(min(0.05, -target / speedup))
                    continue
                steps = 0
                budget_end = now_mono + 0.02  # serve the link at least every 20 ms of wall time
                while self.sim_time_s + self.nav_period_s <= target:
                    self._advance()
                    steps += 1
                    if max_sim_time_s is not None and self.sim_time_s >= max_sim_time_s:
                        break
                    if time.monotonic() > budget_end:
                        break
                self.link.flush_pending()
                behind = target - self.sim_time_s
                self._update_lag(behind)
                if steps and behind > self.nav_period_s:
                    self._service_link(0.0)
                else:
                    # sleep at least MIN_SLEEP_S: at high speedups waking for every 0.1 s of simulated time
                    # costs more than the flying (timestamps stay exact, delivery is in bursts of 5 ms)
                    min_sleep_s = min(MIN_SLEEP_S, 0.5 / speedup)  # never more than 0.5 s simulated
                    wait_s = max(min_sleep_s, (self.sim_time_s + self.nav_period_s - target) / speedup)
                    self._service_link(min(wait_s, 0.05))
        finally:
            self.link.flush(0.2)
        return self.state()

    def close(self) -> None:
        """Close the link."""
        self.link.close()

    def _read_control(self) -> bool:
        """Read the parent's control pipe without blocking; False at end of file."""
        fd = self.config.control_fd
        assert fd is not None
        while True:
            readable, _, _ = select.select([fd], [], [], 0.0)
            if not readable:
                return True
            try:
                chunk = os.read(fd, 4096)
            except BlockingIOError:
                return True
            except OSError:
                return False
            if not chunk:
                return False
            self._control_buf += chunk
            while b"\n" in self._control_buf:
                line, self._control_buf = self._control_buf.split(b"\n", 1)
                self._control_line(line.decode("utf-8", "replace").strip())
            if len(self._control_buf) > 4096:
                self._control_buf = b""  # not ours: never grow without bound

    def _control_line(self, line: str) -> None:
        words = line.split()
        if len(words) == 2 and words[0] == "epoch":
            try:
                epoch = float(words[1])
            except ValueError:
                log.warning("vehicle %d: bad control line %r", self.config.sysid, line)
                return
            if math.isfinite(epoch) and self.epoch_unix_s is None:
                self.epoch_unix_s = epoch
                log.info("vehicle %d: epoch %.3f", self.config.sysid, epoch)
        elif line:
            log.warning("vehicle %d: unknown control line %r", self.config.sysid, line)

    # -- time, lag ---------------------------------------------------------------------------------

    def _update_lag(self, behind_s: float) -> None:
        lag = max(0.0, behind_s - self.nav_period_s)
        self.lag_s = lag
        self.max_lag_s = max(self.max_lag_s, lag)
        wall = time.time()
        if lag > LAG_REPORT_S:
            if not self._lagging or wall - self._lag_reported_wall_s > LAG_REPORT_INTERVAL_S:
                self._lagging = True
                self._lag_reported_wall_s = wall
                self._statustext(link.MAV_SEVERITY_WARNING, f"Lagging {lag:.1f}s behind x{self.config.speedup:g} pace")
                log.warning("vehicle %d is %.1f s (simulated) behind its pace", self.config.sysid, lag)
        elif self._lagging and lag < 0.5 * LAG_REPORT_S:
            self._lagging = False
            self._statustext(link.MAV_SEVERITY_INFO, "Pace recovered")

    def _time_boot_ms(self) -> int:
        return int(self.sim_time_s * 1000.0) & 0xFFFFFFFF

    # -- link ------------------------------------------------------------------------------------

    def _send(self, msg: Any, peer: int | None = None) -> None:
        try:
            self.link.send(msg, peer)
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True

    def _service_link(self, timeout_s: float) -> None:
        try:
            received = self.link.receive(timeout_s)
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True
            return
        for peer in self.link.take_new_peers():
            # greet a new client at once: one that waits for a HEARTBEAT before speaking must not wait a
            # simulated second (10 wall seconds at --speedup 0.1) and be closed as silent (link.HANDSHAKE_S)
            self._send_named("HEARTBEAT", peer)
        now = time.time()
        for msg, peer, _signed in received:
            try:
                self._handle(msg, peer, now)
            except Exception:  # noqa: BLE001 - hostile input must never stop the vehicle; counted and logged
                self.handler_errors += 1
                log.exception("vehicle %d: handling %s failed", self.config.sysid, msg.get_type())
        self.mission.tick(now)
        self.link.flush_pending()

    def _addressed_to_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is None:
            return True
        if ts not in (0, self.config.sysid):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, link.MAV_COMP_ID_AUTOPILOT1)

    def _handle(self, msg: Any, peer: int, now_wall_s: float) -> None:
        mtype = msg.get_type()
        if mtype == "HEARTBEAT" or mtype.startswith("UNKNOWN") or not self._addressed_to_us(msg):
            return
        if self.mission.handle(msg, peer, now_wall_s):
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, peer)
        elif mtype == "SET_MODE":
            result = self._set_mode(int(msg.custom_mode), int(msg.base_mode))
            self._ack_command(msg, peer, link.MAVLINK_MSG_ID_SET_MODE, result)
        elif mtype == "PARAM_REQUEST_LIST":
            for i, p in enumerate(_PARAM_SPECS):
                self._send_param(i, peer)
        elif mtype == "PARAM_REQUEST_READ":
            idx = int(msg.param_index)
            if idx < 0:
                name = _param_id(msg.param_id)
                idx = next((i for i, p in enumerate(_PARAM_SPECS) if p.name == name), -1)
            if 0 <= idx < len(_PARAM_SPECS):
                self._send_param(idx, peer)
        elif mtype == "PARAM_SET":
            self._on_param_set(msg, peer)
        elif mtype == "REQUEST_DATA_STREAM":
            return  # ArduPilot's legacy stream rates: our streams are set by SET_MESSAGE_INTERVAL

    # -- commands ------------------------------------------------------------------------------------

    def _ack_command(self, msg: Any, peer: int, command: int, result: int) -> None:
        self._send(link.message("COMMAND_ACK", command=command, result=result, target_system=msg.get_srcSystem(),
                                target_component=msg.get_srcComponent()), peer)

    def _on_command(self, msg: Any, peer: int) -> None:
        cmd = int(msg.command)
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        if msg.get_type() == "COMMAND_INT":
            lat, lon, alt = int(msg.x) / 1e7, int(msg.y) / 1e7, float(msg.z)
            frame = int(msg.frame)
        else:
            lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
            frame = link.MAV_FRAME_GLOBAL
        self._after_ack.clear()
        result = self._command(msg, peer, cmd, p, lat, lon, alt, frame)
        if result is not None:
            self._ack_command(msg, peer, cmd, result)
        for send in self._after_ack:
            send()
        self._after_ack.clear()

    def _command(self, msg: Any, peer: int, cmd: int, p: list[float], lat: float, lon: float, alt: float,
                 frame: int) -> int | None:
        R = link
        if cmd == R.MAV_CMD_REQUEST_MESSAGE:
            name = _message_name(p[0])
            if name is None or (self._fields(name) is None and name != "PARAM_VALUE"):
                return R.MAV_RESULT_UNSUPPORTED if name is None else R.MAV_RESULT_DENIED
            # as ArduPilot: the ACK first, then the message
            self._after_ack.append(lambda: self._send_named(name, peer, param2=p[1]))
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack.append(lambda: self._send_named("AUTOPILOT_VERSION", peer))
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if cmd == R.MAV_CMD_GET_HOME_POSITION:
            self._after_ack.append(lambda: self._send_named("HOME_POSITION", peer))
            return R.MAV_RESULT_ACCEPTED
        if self.expended:
            return R.MAV_RESULT_DENIED
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self.armed = True
                return R.MAV_RESULT_ACCEPTED
            if _finite_int(p[1]) != FORCE_DISARM_MAGIC:
                self._statustext(R.MAV_SEVERITY_CRITICAL, "Disarm refused: flying")
                return R.MAV_RESULT_DENIED
            self.armed = False  # forced: the engine stops; the aircraft glides on its guidance
            self._statustext(R.MAV_SEVERITY_WARNING, "Disarmed in flight (forced)")
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_MISSION_START:
            if self.mission.count <= 1:
                self._statustext(R.MAV_SEVERITY_WARNING, "Mission start refused: no mission")
                return R.MAV_RESULT_FAILED
            first = int(p[0]) if math.isfinite(p[0]) and 1 <= p[0] < self.mission.count else 1
            self._jumps.clear()
            self._mission_complete = False
            self.mission.current_seq = first
            self._enter_mode(R.PlaneMode.AUTO)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_DO_SET_MODE:
            return self._set_mode(int(p[1]) if math.isfinite(p[1]) else -1, int(p[0]) if math.isfinite(p[0]) else 0)
        if cmd == R.MAV_CMD_DO_CHANGE_SPEED:
            return R.MAV_RESULT_ACCEPTED if self._change_speed(p[1]) else R.MAV_RESULT_DENIED
        if cmd == R.MAV_CMD_DO_REPOSITION:
            if not (_finite_int(p[1]) & R.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) and self.mode != R.PlaneMode.GUIDED:
                return R.MAV_RESULT_DENIED
            if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
                return R.MAV_RESULT_DENIED
            if not math.isfinite(alt):
                alt = self._status.alt_m
            elif frame in RELATIVE_FRAMES:
                alt += self.home[2]
            # ArduPlane's rules: param3 > 0 is the loiter radius, else WP_LOITER_RAD's; param4 (yaw) other than 0 or
            # NaN loiters counter-clockwise, as does a negative WP_LOITER_RAD
            default = self.params["WP_LOITER_RAD"]
            radius = p[2] if math.isfinite(p[2]) and p[2] > 0 else abs(default)
            ccw = (math.isfinite(p[3]) and p[3] != 0) or default < 0
            if math.isfinite(p[0]) and p[0] > 0:
                self._change_speed(p[0])
            self._guided_target = (lat, lon, alt, -radius if ccw else radius)
            self._enter_mode(R.PlaneMode.GUIDED)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.mission.set_current(seq):
                return R.MAV_RESULT_DENIED
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] >= 0.5:
                self._terminate("Flight terminated by command")
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._set_mode(int(R.PlaneMode.RTL), R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if cmd == R.MAV_CMD_NAV_LOITER_UNLIM:
            return self._set_mode(int(R.PlaneMode.LOITER), R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return R.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, custom_mode: int, base_mode: int) -> int:
        if self.expended:
            return link.MAV_RESULT_DENIED
        if not base_mode & link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return link.MAV_RESULT_UNSUPPORTED
        try:
            mode = link.PlaneMode(custom_mode)
        except ValueError:
            return link.MAV_RESULT_UNSUPPORTED
        if mode not in _FLYABLE_MODES:
            return link.MAV_RESULT_UNSUPPORTED
        if mode == link.PlaneMode.AUTO and self.mission.current_seq == 0:
            self.mission.current_seq = 1 if self.mission.count > 1 else 0
        if mode == link.PlaneMode.GUIDED:
            self._guided_target = None
        self._enter_mode(mode)
        return link.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        name = _message_name(msg_id)
        if name is None or not math.isfinite(interval_us):
            return link.MAV_RESULT_DENIED
        if interval_us < 0:
            self._intervals.pop(name, None)
            self._due.pop(name, None)
            return link.MAV_RESULT_ACCEPTED
        if interval_us == 0:
            default = {n: 1.0 for n in ONE_HZ_STREAMS} | {n: 1.0 / self.config.telemetry_hz for n in FAST_STREAMS}
            if name not in default:
                self._intervals.pop(name, None)
                self._due.pop(name, None)
                return link.MAV_RESULT_ACCEPTED
            interval_s = default[name]
        else:
            interval_s = max(interval_us / 1e6, self.nav_period_s)
        if name not in _STREAMABLE:
            return link.MAV_RESULT_DENIED
        self._intervals[name] = interval_s
        self._due[name] = self.sim_time_s
        return link.MAV_RESULT_ACCEPTED

    def _change_speed(self, speed_m_s: float) -> bool:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0:
            return speed_m_s == -1 or speed_m_s == 0  # "no change" is accepted
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        self.target_airspeed_m_s = min(hi, max(lo, float(speed_m_s)))
        self.pilot.hold(airspeed_m_s=self.target_airspeed_m_s)
        return True

    # -- params ----------------------------------------------------------------------------------

    def _send_param(self, index: int, peer: int | None) -> None:
        spec = _PARAM_SPECS[index]
        self._send(link.message("PARAM_VALUE", param_id=spec.name.encode(), param_value=self.params[spec.name],
                                param_type=link.MAV_PARAM_TYPE_REAL32, param_count=len(_PARAM_SPECS),
                                param_index=index), peer)

    def _on_param_set(self, msg: Any, peer: int) -> None:
        name = _param_id(msg.param_id)
        idx = next((i for i, p in enumerate(_PARAM_SPECS) if p.name == name), -1)
        if idx < 0:
            self._statustext(link.MAV_SEVERITY_WARNING, f"Unknown parameter {name[:16]}")
            return
        spec = _PARAM_SPECS[idx]
        value = float(msg.param_value)
        if not spec.read_only and math.isfinite(value) and spec.low <= value <= spec.high:
            self.params[name] = value
            if name == "AIRSPEED_CRUISE":
                self.target_airspeed_m_s = value
                self.pilot.hold(airspeed_m_s=value)
        # ArduPilot answers every PARAM_SET with the value now in force
        self._send_param(idx, peer)

    # -- telemetry -------------------------------------------------------------------------------

    def _statustext(self, severity: int, text: str) -> None:
        log.info("vehicle %d: %s", self.config.sysid, text)
        self._send(link.message("STATUSTEXT", severity=severity, text=text.encode()[:50]))

    def _base_mode(self) -> int:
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

    def _fdm_sample(self) -> tuple[float, ...]:
        """JSBSim's state as `Fdm.guidance_sample()` gives it, read once per simulated instant."""
        if self._sample_t != self.sim_time_s:
            self._sample = self.fdm.guidance_sample()
            self._sample_t = self.sim_time_s
        return self._sample

    def _build(self, name: str) -> Any | None:
        """The message `name` as the vehicle would send it now, or None for one it does not send."""
        fields = self._fields(name)
        return None if fields is None else link.message(name, **fields)

    def _fields(self, name: str) -> dict[str, Any] | None:
        """The fields of message `name` now (simulated time), or None for one it does not send."""
        s = self._status
        t_ms = self._time_boot_ms()
        if name == "HEARTBEAT":
            if self.expended:
                state = link.MAV_STATE_FLIGHT_TERMINATION
            else:
                state = link.MAV_STATE_ACTIVE if self.armed else link.MAV_STATE_STANDBY
            return dict(type=link.MAV_TYPE_FIXED_WING, autopilot=link.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                base_mode=self._base_mode(), custom_mode=int(self.mode), system_status=state,
                                mavlink_version=3)
        if name == "GLOBAL_POSITION_INT":
            moving = not self.expended
            smp = self._fdm_sample()
            return dict(time_boot_ms=t_ms, lat=round(s.lat_deg * 1e7), lon=round(s.lon_deg * 1e7),
                alt=round(s.alt_m * 1000.0), relative_alt=round((s.alt_m - self.home[2]) * 1000.0),
                vx=_clamp16(smp[4] * 100.0) if moving else 0,
                vy=_clamp16(smp[5] * 100.0) if moving else 0,
                vz=_clamp16(-smp[2] * 100.0) if moving else 0,
                hdg=round(s.heading_deg * 100.0) % 36000)
        if name == "ATTITUDE":
            # (time, alt, hdot, tas, vn, ve, phi, theta, p, q, r, beta, psi): one call for all of it
            _, _, _, _, _, _, phi, theta, p, q, r, _, psi = self._fdm_sample()
            return dict(time_boot_ms=t_ms, roll=phi, pitch=theta, yaw=_wrap_pi_rad(psi),
                                rollspeed=p, pitchspeed=q, yawspeed=r)
        if name == "VFR_HUD":
            moving = not self.expended
            return dict(airspeed=s.tas_m_s if moving else 0.0,
                                groundspeed=s.ground_speed_m_s if moving else 0.0,
                                heading=round(s.heading_deg) % 360,
                                throttle=round(self.fdm.throttle_norm * 100) if moving and self.armed else 0,
                                alt=s.alt_m, climb=self._fdm_sample()[2] if moving else 0.0)
        if name == "SYS_STATUS":
            st = self.link.stats()
            total = st.received + st.dropped_rx
            drop = round(10000 * st.dropped_rx / total) if total else 0
            sensors = SENSORS
            return dict(onboard_control_sensors_present=sensors,
                                onboard_control_sensors_enabled=sensors,
                                onboard_control_sensors_health=0 if self.expended else sensors,
                                load=min(1000, round(1000 * min(1.0, self.lag_s / 10.0))),
                                voltage_battery=12600, current_battery=-1, battery_remaining=-1,
                                drop_rate_comm=min(10000, drop), errors_comm=min(65535, st.bad_packets))
        if name == "MISSION_CURRENT":
            count = self.mission.count
            if count <= 1:
                mstate = link.MISSION_STATE_NO_MISSION
            elif self._mission_complete:
                mstate = link.MISSION_STATE_COMPLETE
            elif self.mode != link.PlaneMode.AUTO:
                mstate = link.MISSION_STATE_PAUSED
            else:
                mstate = link.MISSION_STATE_ACTIVE
            return dict(seq=self.mission.current_seq, total=count - 1 if count > 1 else 0,
                                mission_state=mstate, mission_mode=1 if self.mode == link.PlaneMode.AUTO else 0)
        if name == "SYSTEM_TIME":
            epoch = self.epoch_unix_s if self.epoch_unix_s is not None else time.time()
            return dict(time_unix_usec=round((epoch + self.sim_time_s) * 1e6),
                                time_boot_ms=t_ms)
        if name == "GPS_RAW_INT":
            return dict(time_usec=round(self.sim_time_s * 1e6), fix_type=3,
                                lat=round(s.lat_deg * 1e7), lon=round(s.lon_deg * 1e7), alt=round(s.alt_m * 1000),
                                eph=100, epv=150, vel=round(s.ground_speed_m_s * 100) if not self.expended else 0,
                                cog=round(s.track_deg * 100) % 36000, satellites_visible=12)
        if name == "AUTOPILOT_VERSION":
            return dict(capabilities=CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
                                uid=self.config.sysid, flight_custom_version=list(b"avops\0\0\0"))
        if name == "HOME_POSITION":
            lat, lon, alt = self.home
            return dict(latitude=round(lat * 1e7), longitude=round(lon * 1e7),
                                altitude=round(alt * 1000), q=[1.0, 0.0, 0.0, 0.0],
                                time_usec=round(self.sim_time_s * 1e6))
        if name == "NAV_CONTROLLER_OUTPUT":
            tgt = self._nav.target
            if tgt is None:
                dist, brg, alt_err = 0, 0, 0.0
            else:
                dist = round(flat_distance_m(s.lat_deg, s.lon_deg, tgt[0], tgt[1]))
                brg = round(bearing_deg(s.lat_deg, s.lon_deg, tgt[0], tgt[1]))
                alt_err = tgt[2] - s.alt_m
            return dict(nav_roll=math.degrees(self.fdm.roll_rad),
                                nav_pitch=math.degrees(self.fdm.pitch_rad), nav_bearing=_wrap180(brg),
                                target_bearing=_wrap180(brg), wp_dist=min(65535, dist), alt_error=alt_err,
                                aspd_error=self.target_airspeed_m_s - s.tas_m_s, xtrack_error=0.0)
        return None

    def _send_named(self, name: str, peer: int | None = None, param2: float = 0.0) -> bool:
        fields = self._fields(name)
        if fields is None:
            if name == "PARAM_VALUE" and 0 <= _finite_int(param2, -1) < len(_PARAM_SPECS):
                self._send_param(_finite_int(param2, -1), peer)
                return True
            return False
        try:
            # straight from the fields: the streams are most of what a vehicle sends
            self.link.send_message(name, peer=peer, **fields)
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True
        return True

    def _telemetry(self) -> None:
        t = self.sim_time_s
        due = self._due
        for name, interval in self._intervals.items():
            if t + 1e-9 >= due[name]:
                # next due one interval after the last due time, not after now: the average rate holds
                due[name] = max(due[name] + interval, t - interval)
                self._send_named(name)

    # -- flying --------------------------------------------------------------------------------------

    def _advance(self) -> None:
        if not self.expended:
            prev = self.fdm.time_s
            try:
                self._status = self.pilot.step(self.nav_period_s)
            except DynamicsError as exc:
                # the aircraft hit the ground or left JSBSim's envelope (a mission flown into terrain,
                # say): the vehicle is lost, and says so, as a real one would be
                log.error("vehicle %d: %s", self.config.sysid, exc)
                self.sim_time_s += self.nav_period_s
                self._terminate(f"Crashed: {exc}"[:50])
                return
            self.sim_time_s += self.fdm.time_s - prev
        else:
            self.sim_time_s += self.nav_period_s
        self._navigate()
        self._telemetry()

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.home
        return MissionItem(seq=0, frame=link.MAV_FRAME_GLOBAL, command=link.MAV_CMD_NAV_WAYPOINT, current=0,
                           autocontinue=1, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)

    def _mission_changed(self) -> None:
        # a new mission, a clear or a new current item: navigation starts that item afresh
        self._jumps.clear()
        self._mission_complete = False
        self._restart_nav()
        self._send_named("MISSION_CURRENT")

    def _restart_nav(self) -> None:
        self._nav = _Nav()
        if self.mode == link.PlaneMode.AUTO and not self.expended:
            self._navigate()

    def _enter_mode(self, mode: link.PlaneMode) -> None:
        changed = mode != self.mode
        self.mode = mode
        self._nav = _Nav()
        s = self._status
        radius = self.params["WP_LOITER_RAD"]
        if self.expended:
            return
        if mode == link.PlaneMode.AUTO:
            self._navigate()
        elif mode in (link.PlaneMode.LOITER, link.PlaneMode.CIRCLE):
            self._loiter((s.lat_deg, s.lon_deg, s.alt_m), radius)
        elif mode == link.PlaneMode.RTL:
            self._rtl()
        elif mode == link.PlaneMode.GUIDED:
            if self._guided_target is None:
                self._loiter((s.lat_deg, s.lon_deg, s.alt_m), radius)
            else:
                lat, lon, alt, r = self._guided_target
                self._loiter((lat, lon, alt), r)
        else:  # MANUAL, STABILIZE, FBWA, FBWB, CRUISE: wings level on the current heading and altitude
            self.pilot.fly_heading(s.heading_deg, alt_m=s.alt_m, airspeed_m_s=self.target_airspeed_m_s)
        if changed:
            self._send_named("HEARTBEAT")

    def _rtl(self) -> None:
        s = self._status
        rtl_cm = self.params["ALT_HOLD_RTL"]
        alt = s.alt_m if rtl_cm < 0 else self.home[2] + rtl_cm / 100.0
        self._loiter((self.home[0], self.home[1], alt), self.params["WP_LOITER_RAD"])

    def _loiter(self, center: tuple[float, float, float], radius_m: float) -> None:
        turn = self._Turn.RIGHT if radius_m >= 0 else self._Turn.LEFT
        r = abs(radius_m) if radius_m != 0 else abs(self.params["WP_LOITER_RAD"]) or WP_LOITER_RAD_DEFAULT_M
        self.pilot.loiter(self._GeoPoint(center[0], center[1], center[2]), radius_m=r, turn=turn, alt_m=center[2],
                          airspeed_m_s=self.target_airspeed_m_s)
        self._nav.target = center
        self._nav.radius_m = r

    def _terminate(self, why: str) -> None:
        if self.expended:
            return
        self.expended = True
        self.armed = False
        self.mission.denied = True
        self.mission.upload = None
        self._statustext(link.MAV_SEVERITY_CRITICAL, why)
        self._send_named("HEARTBEAT")

    def _item_alt_m(self, item: MissionItem) -> float:
        if item.frame in RELATIVE_FRAMES:
            return self.home[2] + item.z
        return item.z

    def _item_position(self, item: MissionItem) -> tuple[float, float, float]:
        s = self._status
        if item.x == 0 and item.y == 0:
            # ArduPilot: a location of 0,0 means "here"
            return (s.lat_deg, s.lon_deg, self._item_alt_m(item) if item.z != 0 else s.alt_m)
        return (item.x / 1e7, item.y / 1e7, self._item_alt_m(item))

    def _reach(self, seq: int, text: str) -> None:
        self.reached.append(seq)
        # position first: a ground station sees where the aircraft was when the item was reached
        self._send_named("GLOBAL_POSITION_INT")
        self._send(link.message("MISSION_ITEM_REACHED", seq=seq))
        self._statustext(link.MAV_SEVERITY_INFO, text)

    def _advance_item(self) -> None:
        nxt = self.mission.current_seq + 1
        if nxt >= self.mission.count:
            self._mission_complete = True
            self._statustext(link.MAV_SEVERITY_INFO, "Mission complete, changing mode to RTL")
            self._enter_mode(link.PlaneMode.RTL)
            return
        self.mission.current_seq = nxt
        self._nav = _Nav()
        self._send_named("MISSION_CURRENT")

    def _navigate(self) -> None:
        if self.expended or self.mode != link.PlaneMode.AUTO:
            return
        for _ in range(64):  # DO items run at once; a DO_JUMP loop without a NAV item must not hang us
            seq = self.mission.current_seq
            if seq <= 0 or seq >= self.mission.count:
                if self.mission.count <= 1:
                    self._advance_item()  # nothing to fly: "mission complete" -> RTL
                    return
                self.mission.current_seq = 1
                seq = 1
            item = self.mission.items[seq]
            nav = self._nav
            if nav.seq != seq:
                nav = self._nav = _Nav()
                nav.seq = seq
            cmd = item.command
            if cmd in DO_COMMANDS:
                if not self._do_command(seq, item):
                    return
                continue
            if not nav.started:
                self._start_nav(nav, item)
            if not self._nav_done(nav, item):
                return
            self._advance_item()
            if self.mode != link.PlaneMode.AUTO:
                return

    def _do_command(self, seq: int, item: MissionItem) -> bool:
        """Run a DO item; True to go on with the next item in this period."""
        cmd = item.command
        if cmd == link.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(item.param2)
            self._reach(seq, f"Speed set to {self.target_airspeed_m_s:.1f} m/s")
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        if cmd == link.MAV_CMD_DO_JUMP:
            target = int(item.param1)
            repeat = int(item.param2) if math.isfinite(item.param2) else 0
            left = self._jumps.get(seq, repeat)
            if (left > 0 or repeat < 0) and 1 <= target < self.mission.count:
                if repeat >= 0:
                    self._jumps[seq] = left - 1
                self.mission.current_seq = target
                self._nav = _Nav()
                self._send_named("MISSION_CURRENT")
                return True
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        if cmd == link.MAV_CMD_DO_FLIGHTTERMINATION:
            if item.param1 >= 0.5:
                self._reach(seq, f"Mission item {seq}: flight terminated")
                self._terminate("Flight terminated: vehicle expended")
                return False
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        self._advance_item()
        return self.mode == link.PlaneMode.AUTO

    def _start_nav(self, nav: _Nav, item: MissionItem) -> None:
        nav.started = True
        s = self._status
        cmd = item.command
        if cmd == link.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            nav.kind = "rtl"
            self._rtl()
            return
        target = self._item_position(item)
        nav.target = target
        if cmd == link.MAV_CMD_NAV_WAYPOINT or cmd == link.MAV_CMD_NAV_TAKEOFF:
            nav.kind = "waypoint" if cmd == link.MAV_CMD_NAV_WAYPOINT else "takeoff"
            radius = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else self.params["WP_RADIUS"]
            nav.radius_m = radius
            nav.phase = "turn"
            nav.phase_start_s = self.sim_time_s
            nav.turn_sign = None
            self.pilot.hold(alt_m=target[2], airspeed_m_s=self.target_airspeed_m_s)
            return
        # loiters: param3 is the radius (negative: counter-clockwise), 0 -> WP_LOITER_RAD
        nav.kind = {link.MAV_CMD_NAV_LOITER_UNLIM: "loiter_unlim", link.MAV_CMD_NAV_LOITER_TIME: "loiter_time",
                    link.MAV_CMD_NAV_LOITER_TURNS: "loiter_turns"}[cmd]
        radius = item.param3 if math.isfinite(item.param3) and item.param3 != 0 else self.params["WP_LOITER_RAD"]
        self._loiter(target, radius)

    def _nav_done(self, nav: _Nav, item: MissionItem) -> bool:
        s = self._status
        seq = nav.seq
        if nav.kind in ("waypoint", "takeoff"):
            assert nav.target is not None
            if nav.kind == "takeoff":
                self._reach(seq, f"Takeoff complete at {s.alt_m:.0f} m")
                return True
            dist = flat_distance_m(s.lat_deg, s.lon_deg, nav.target[0], nav.target[1])
            if dist <= max(nav.radius_m, MIN_RADIUS_M):
                self._reach(seq, f"Reached waypoint #{seq} dist {dist:.0f}m")
                return True
            if nav.phase == "leg":
                if s.leg_done:
                    # ArduPlane: crossing the line through the waypoint, square to the leg, also completes it
                    self._reach(seq, f"Passed waypoint #{seq} dist {dist:.0f}m")
                    return True
                return False
            self._turn_toward(nav)
            return False
        if nav.kind == "loiter_time":
            if nav.loiter_start_s is None:
                if s.loiter_captured:
                    nav.loiter_start_s = self.sim_time_s
                return False
            if self.sim_time_s - nav.loiter_start_s < max(0.0, item.param1):
                return False
            if item.param4 >= 1.0 and not self._heading_to_next_ok():
                return False
            self._reach(seq, f"Loiter time {item.param1:.0f}s done")
            return True
        if nav.kind == "loiter_turns":
            if not s.loiter_captured or s.loiter_angle_deg < 360.0 * max(0.0, item.param1):
                return False
            if item.param4 >= 1.0 and not self._heading_to_next_ok():
                return False
            self._reach(seq, f"Loiter {item.param1:g} turns done")
            return True
        return False  # loiter_unlim, rtl: never done

    def _turn_toward(self, nav: _Nav) -> None:
        """Waypoint approach: a bank-limited turn toward the point, then the straight line to it.

        The turn goes the way the model's minimum-time path goes (`dynamics.task_geometry.approach_turn`,
        in the forecast wind): dynamics' flight times assume that path, so the legs flown here take the
        plan's times. Turning the short way instead would meet a point inside its turn circle, never
        pointed at. Should gusts or pacing widen the turn so that the point is not met after the model's
        angle and TURN_REDECIDE_DEG more, or the airspeed asked for change (a turn's radius goes as its square),
        the way is decided again from where the aircraft is.
        """
        assert nav.target is not None
        s = self._status
        lat, lon, alt = nav.target
        brg = bearing_deg(s.lat_deg, s.lon_deg, lat, lon)
        err = (brg - s.track_deg + 180.0) % 360.0 - 180.0
        if nav.turn_sign is not None:
            nav.turn_left_deg -= abs((s.heading_deg - nav.last_heading_deg + 180.0) % 360.0 - 180.0)
            nav.last_heading_deg = s.heading_deg
        speed_moved = abs(self.target_airspeed_m_s - nav.turn_airspeed_m_s) > TURN_REDECIDE_AIRSPEED_FRACTION * nav.turn_airspeed_m_s
        if nav.turn_sign is None or nav.turn_left_deg < 0.0 or speed_moved:
            nav.turn_airspeed_m_s = self.target_airspeed_m_s
            perf = self._approach_perf.at_airspeed(self.target_airspeed_m_s)
            nav.turn_sign, angle = approach_turn(s.lat_deg, s.lon_deg, s.heading_deg, self._GeoPoint(lat, lon), perf,
                                                 self.config.wind_speed_m_s, self.config.wind_from_deg)
            nav.turn_left_deg, nav.last_heading_deg = angle + TURN_REDECIDE_DEG, s.heading_deg
        if nav.turn_sign == 0 or abs(err) <= TURN_DONE_DEG or self.sim_time_s - nav.phase_start_s > TURN_PHASE_MAX_S:
            nav.phase = "leg"
            self.pilot.fly_leg(None, self._GeoPoint(lat, lon, alt), alt_m=alt, airspeed_m_s=self.target_airspeed_m_s)
            return
        crab = (s.heading_deg - s.track_deg + 180.0) % 360.0 - 180.0  # the nose is this far off the track (wind)
        if err * nav.turn_sign > 0.0:
            self.pilot.fly_heading((brg + crab) % 360.0, alt_m=alt, airspeed_m_s=self.target_airspeed_m_s,
                                   bank_limit_deg=self._approach_bank_deg(lat, lon, err))
        else:
            # the long way round: keep the bank on until the point comes round to that side
            self.pilot.fly_heading((s.track_deg + crab + 120.0 * nav.turn_sign) % 360.0, alt_m=alt,
                                   airspeed_m_s=self.target_airspeed_m_s)

    def _approach_bank_deg(self, lat_deg: float, lon_deg: float, off_track_deg: float) -> float | None:
        """The bank an approach turn may use: the spec's, or up to BANK_RESERVE_DEG more (within the load factor
        the airspeed allows over the minimum's) while the aircraft is still faster than asked and the point lies
        inside the turn circle the spec's bank flies at that speed. The way was decided at the airspeed asked for
        (as the model plans), but an aircraft slows down slower than it turns: a T-6 paced up to 99 m/s for its
        verify and slowed to cruise for the next, 130° round a turn that met it with nothing to spare at 90 m/s,
        passed it 150 m off and looped twice (+131 s)."""
        spec = self.pilot.spec
        s = self._status
        sine = abs(math.sin(math.radians(off_track_deg)))
        if sine < 1e-6 or not (math.isfinite(s.tas_m_s) and s.tas_m_s > FASTER_FRACTION * self.target_airspeed_m_s):
            return None  # at the airspeed asked for, the turn is the one the way was decided on
        perf = self._approach_perf
        radius_m = perf.at_airspeed(s.tas_m_s / perf.airspeed_ratio).turn_radius_m  # the model's, at the speed flown
        if flat_distance_m(s.lat_deg, s.lon_deg, lat_deg, lon_deg) >= 2.0 * radius_m * sine:
            return None  # on or outside that circle: the bank limit meets the point
        floor = spec.min_airspeed_m_s
        ratio = (floor / s.tas_m_s) ** 2 if s.tas_m_s > floor else 1.0
        return max(spec.bank_limit_deg, min(spec.bank_limit_deg + BANK_RESERVE_DEG, math.degrees(math.acos(ratio))))

    def _heading_to_next_ok(self) -> bool:
        """True when the ground track points at the next NAV item (ArduPlane's loiter exit, param4 = 1)."""
        s = self._status
        for seq in range(self.mission.current_seq + 1, self.mission.count):
            item = self.mission.items[seq]
            if item.command in NAV_COMMANDS and item.command != link.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                lat, lon, _ = self._item_position(item)
                if flat_distance_m(s.lat_deg, s.lon_deg, lat, lon) < 1.0:
                    return True
                brg = bearing_deg(s.lat_deg, s.lon_deg, lat, lon)
                return abs((brg - s.track_deg + 180.0) % 360.0 - 180.0) <= 10.0
        return True


_FLYABLE_MODES = {
    link.PlaneMode.MANUAL, link.PlaneMode.CIRCLE, link.PlaneMode.STABILIZE, link.PlaneMode.FLY_BY_WIRE_A,
    link.PlaneMode.FLY_BY_WIRE_B, link.PlaneMode.CRUISE, link.PlaneMode.AUTO, link.PlaneMode.RTL,
    link.PlaneMode.LOITER, link.PlaneMode.GUIDED,
}
_GUIDED_FLAG_MODES = {link.PlaneMode.AUTO, link.PlaneMode.RTL, link.PlaneMode.LOITER, link.PlaneMode.GUIDED,
                      link.PlaneMode.CIRCLE}
_STREAMABLE = set(ONE_HZ_STREAMS) | set(FAST_STREAMS) | {"HOME_POSITION", "NAV_CONTROLLER_OUTPUT"}


def _message_name(msg_id: float) -> str | None:
    if not math.isfinite(msg_id) or not 0 <= msg_id < 2**24:
        return None
    names = {getattr(link, f"MAVLINK_MSG_ID_{n}"): n for n in
             (*ONE_HZ_STREAMS, *FAST_STREAMS, *ON_REQUEST)}
    return names.get(int(msg_id))


def _finite_int(value: float, default: int = 0) -> int:
    """`value` rounded to an int, or `default` when it is NaN, infinite or beyond 32 bits (hostile input)."""
    if not math.isfinite(value) or abs(value) >= 2**31:
        return default
    return round(value)


def _param_id(raw: Any) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", errors="replace")
    return str(raw).strip()


def _clamp16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def _wrap_pi_rad(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _wrap180(deg: float) -> int:
    return int((deg + 180) % 360 - 180)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _approach_performance(aircraft: str, turbulence: str, cruise_m_s: float, g_tan_bank_m_s2: float) -> LegPerformance:
    """The turn the model plans with for `aircraft` in `turbulence` (its characterised LegPerformance), or, for a
    model the registry has not characterised, the ideal bank-limited turn at `cruise_m_s`."""
    try:
        return leg_performance(aircraft, turbulence)
    except DynamicsError:
        return LegPerformance(aircraft, cruise_m_s, math.degrees(g_tan_bank_m_s2 / cruise_m_s), 0.0, 1.0, 1.0, 0.0)


def _aircraft_profile(name: str) -> dict[str, Any]:
    """The model, cruise airspeed, loiter radius and guidance limits of `name` from dynamics' registry."""
    try:
        from dynamics import aircraft as registry
    except ImportError:  # the registry is not there: fly the JSBSim model of that name on default guidance
        log.warning("dynamics.aircraft is not available; flying JSBSim model %r on default guidance", name)
        return {"model": name, "cruise_tas_m_s": None, "loiter_radius_m": None, "guidance": None,
                "gear_up": False, "min_tas_m_s": None, "max_tas_m_s": None}
    ac = registry.jsbsim_aircraft(name)  # an autopilot's entry has no JSBSim model to fly: exit 2 with the reason
    return {
        "model": ac.model,
        "cruise_tas_m_s": ac.cruise_tas_m_s,
        "loiter_radius_m": getattr(ac, "loiter_radius_m", None),
        "guidance": getattr(ac, "guidance", None),
        "gear_up": getattr(ac, "gear_up", False),
        "min_tas_m_s": getattr(ac, "min_tas_m_s", None),
        "max_tas_m_s": getattr(ac, "max_tas_m_s", None),
    }
