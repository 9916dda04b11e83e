"""Mission dispatch over MAVLink: connect to autopilots, upload and verify missions, start them, follow them into task events.

One `Dispatcher` holds the links of every vehicle of a run. It is single-threaded: every call that
waits (connect, upload, download, commands) keeps reading *all* open links while it waits, because
ArduPilot's SITL stops its simulated clock when a connected client stops reading. Between calls,
the caller (the executive, the CLI) must call `poll()` at least every ~0.1 s of wall time.

Time stamps: each vehicle's events carry `vehicle_time_s`, the autopilot's own (simulated) boot
clock from `time_boot_ms`, and `time_s`, the mission clock: 0 when the vehicle was started while
airborne at its source, or, for a vehicle that starts on the ground, when its takeoff item is done.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from dynamics.geodesy import inverse_deg
from dynamics.task_geometry import Acceptance, alt_tolerance_m
from mission import link as mavlink
from mission.errors import MissionError
from mission.items import (
    AttackEnd,
    Flavor,
    LOCATION_COMMANDS,
    ItemRole,
    MavCmd,
    MavFrame,
    MissionItem,
    RoleKind,
    VehicleMission,
    compare_stored,
    with_attack_end,
)

log = logging.getLogger(__name__)


class DispatchError(MissionError):
    """Raised when a vehicle cannot be reached, refuses a mission or a command; names vehicle, item and code."""

    exit_code = 1


class UploadError(DispatchError):
    """Raised when an autopilot refuses or drops a mission upload (the message has the item and the ACK code)."""

    def __init__(self, message: str, vehicle: str, seq: int | None, result: int | None):
        super().__init__(message)
        self.vehicle = vehicle
        self.seq = seq
        self.result = result


class VerifyError(DispatchError):
    """Raised when a read-back mission differs from the uploaded one in a field the autopilot keeps."""


class CommandError(DispatchError):
    """Raised when a COMMAND_LONG is refused (COMMAND_ACK result) or never acknowledged."""


class StartError(DispatchError):
    """Raised before any upload when a vehicle on the ground cannot fly its mission from its home; exit code 2."""

    exit_code = 2


def check_start(name: str, mission: VehicleMission, home_alt_m: float, start_alt_m: float | None = None) -> None:
    """Refuse (StartError) the mission of a vehicle on the ground that would fly below the ground at its home.

    `home_alt_m` is the AMSL altitude the autopilot reports as home (HOME_POSITION); `start_alt_m`
    the scenario's start altitude of a vehicle it places in the air (None for one whose position is
    its home). Every location item after the takeoff is compared, home-relative ones through the
    home the mission was built for.
    """
    problems = []
    if start_alt_m is not None and start_alt_m < home_alt_m:
        problems.append(f"its start altitude {start_alt_m:.1f} m is {home_alt_m - start_alt_m:.1f} m below it")
    for seq, (item, role) in enumerate(zip(mission.items, mission.roles)):
        if role.kind in (RoleKind.HOME, RoleKind.TAKEOFF) or item.command not in LOCATION_COMMANDS:
            continue
        relative = item.frame in (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)
        alt_m = item.z + (mission.home_alt_m if relative else 0.0)
        if alt_m < home_alt_m:
            what = f"{role.task} {role.target}" if role.task else role.kind.value
            what = what if role.kind is RoleKind.TASK or not role.task else f"{role.kind.value} for {what}"
            problems.append(f"item {seq} ({what}) at {alt_m:.1f} m is {home_alt_m - alt_m:.1f} m below it")
    if problems:
        raise StartError(f"vehicle {name}: cannot fly from its home on the ground at {home_alt_m:.1f} m AMSL (HOME_POSITION): "
                         + "; ".join(problems))


SLOW_TELEMETRY_FACTOR = 4  # MISSION_CURRENT and SYSTEM_TIME come this many times less often than positions
MAX_DRAIN_READS = 50  # reads of every link per poll while they still bring messages (a backlog of seconds is a few)
#: Wall seconds a poll of the flight loop goes on reading a backlog: the executive must look at its vehicles between.
#: Read until none had more, a poll took seconds on a loaded machine (speedup 20, 9 vehicles, 2 runs on 2 cores), and
#: the executive, looking once per poll, held and paced 70 simulated seconds late: verifies flown before their attacks.
DRAIN_BUDGET_S = 0.05


class EventKind(str, enum.Enum):
    """What a TaskEvent reports."""

    CONNECTED = "connected"
    UPLOADED = "uploaded"
    STARTED = "started"  # mission started (the clock starts here for airborne vehicles)
    CLOCK_START = "clock_start"  # mission clock zero: airborne at the source
    ITEM_PASSED = "item_passed"  # an item is done (MISSION_ITEM_REACHED or the current item moved past it)
    ITEM_CURRENT = "item_current"  # the autopilot's current item changed
    ARRIVED = "arrived"  # at an endless loiter (sink or attack loiter): within its radius
    TASK_DONE = "task_done"
    EXPENDED = "expended"
    IN_SINK = "in_sink"
    MODE = "mode"
    ARMED = "armed"
    DISARMED = "disarmed"
    TEXT = "text"  # STATUSTEXT
    LINK_LOST = "link_lost"  # the link closed, or no HEARTBEAT for `DispatchTimeouts.link_lost_s`
    LINK_REGAINED = "link_regained"


@dataclass(frozen=True)
class TaskEvent:
    """One thing that happened to a vehicle, with the mission clock (`time_s`) and the autopilot clock."""

    vehicle: str
    kind: EventKind
    time_s: float | None
    vehicle_time_s: float | None
    wall_time_s: float
    seq: int | None = None
    target: str | None = None
    task: str | None = None
    planned_time_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    text: str = ""
    # the mission in force on the vehicle when this happened: an event read after a replan's new mission was
    # sent (a busy machine reads late) is about the mission it came from, and is judged by that one
    mission: VehicleMission | None = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The event's JSON form (`avops dispatch --json`): its fields, the kind by name, without the mission."""
        return {f.name: (getattr(self, f.name).value if f.name == "kind" else getattr(self, f.name))
                for f in fields(self) if f.name != "mission"}


@dataclass(frozen=True)
class VehicleState:
    """The latest telemetry of one vehicle (NaN where not yet heard)."""

    name: str
    system_id: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    relative_alt_m: float
    heading_deg: float
    groundspeed_m_s: float
    airspeed_m_s: float
    mode: int
    mode_name: str
    armed: bool
    system_status: int
    current_seq: int
    vehicle_time_s: float
    time_s: float | None  # mission clock
    terminated: bool
    finished: bool
    end: str | None  # "expended" | "sink" once there
    link_lost: bool = False
    ground_velocity_m_s: tuple[float, float] = (math.nan, math.nan)  # east, north (GLOBAL_POSITION_INT vy, vx)


@dataclass(frozen=True)
class DispatchTimeouts:
    """Wall-clock limits of the protocol steps (seconds)."""

    heartbeat_s: float = 30.0
    item_s: float = 0.5  # no request / item within this: resend
    retries: int = 12  # resends of one step before giving up
    boot_s: float = 60.0  # how long "no space" answers (ArduPilot still booting) are retried
    command_s: float = 1.0
    arm_s: float = 90.0  # arming is refused until GPS and EKF are ready
    link_lost_s: float = 5.0  # wall seconds without HEARTBEAT before a vehicle's link counts as lost


# PX4 custom modes: main mode in bits 16-23, sub mode in 24-31 (px4_custom_mode.h)
_PX4_MAIN_AUTO = 4
_PX4_SUB_MISSION = 4
_PX4_MAIN_MANUAL = 1
_PX4_SUB_LOITER = 3
_PX4_SUB_RTL = 5

#: loiter radius assumed until the autopilot's WP_LOITER_RAD is read (ArduPlane's default)
DEFAULT_LOITER_RADIUS_M = 60.0

_PROTOCOL_TYPES = frozenset(
    {"PARAM_VALUE", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "COMMAND_ACK"}
)


def mission_result_name(code: int) -> str:
    """MAV_MISSION_RESULT name of an ACK code (e.g. 4 -> "MAV_MISSION_NO_SPACE")."""
    return mavlink.enum_name("MAV_MISSION_RESULT", code)


def command_result_name(code: int) -> str:
    """MAV_RESULT name of a COMMAND_ACK result."""
    return mavlink.enum_name("MAV_RESULT", code)


def item_to_message(item: MissionItem, target_system: int, target_component: int) -> Any:
    """The MISSION_ITEM_INT message of `item` for the given target."""
    return mavlink.message(
        "MISSION_ITEM_INT",
        target_system=target_system, target_component=target_component, seq=item.seq, frame=item.frame,
        command=item.command, current=item.current, autocontinue=item.autocontinue,
        param1=item.param1, param2=item.param2, param3=item.param3, param4=item.param4,
        x=item.x, y=item.y, z=item.z, mission_type=item.mission_type,
    )


def item_from_message(msg: Any) -> MissionItem:
    """A MissionItem from a MISSION_ITEM_INT (or MISSION_ITEM, positions converted to 1e-7 degree)."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(
        seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current, autocontinue=msg.autocontinue,
        param1=msg.param1, param2=msg.param2, param3=msg.param3, param4=msg.param4, x=x, y=y, z=msg.z,
        mission_type=getattr(msg, "mission_type", 0),
    )


class _Vehicle:
    """Book-keeping of one connected vehicle: link, ids, telemetry, protocol inbox, mission tracking."""

    def __init__(self, name: str, link: mavlink.Link, flavor: Flavor):
        self.name = name
        self.link = link
        self.flavor = flavor
        self.system_id = 0
        self.component_id = 0
        self.autopilot = 0
        self.proto: deque[Any] = deque(maxlen=2000)
        self.lat_deg = math.nan
        self.lon_deg = math.nan
        self.alt_m = math.nan
        self.relative_alt_m = math.nan
        self.heading_deg = math.nan
        self.groundspeed_m_s = math.nan
        self.ground_velocity_m_s = (math.nan, math.nan)  # east, north
        self.airspeed_m_s = math.nan
        self.mode = -1
        self.armed = False
        self.system_status = 0
        self.current_seq = -1
        self.time_boot_ms: int | None = None
        self.home_alt_m: float | None = None
        self.loiter_radius_m = DEFAULT_LOITER_RADIUS_M  # WP_LOITER_RAD once read
        self.texts: deque[str] = deque(maxlen=50)
        self.text_count = 0  # STATUSTEXTs received so far
        self.rtt_s: float | None = None  # smoothed request -> answer time of the mission protocol
        self.last_heartbeat_wall_s = 0.0
        self.link_lost = False
        # mission tracking
        self.mission: VehicleMission | None = None
        self.started = False
        self.mission_started = False  # MISSION_START acknowledged for the current mission
        self.clock_zero_ms: int | None = None
        self.clock_zero_pending = False  # started before any clock was heard: the first one is mission time 0
        self.passed: set[int] = set()
        self.arrived: set[int] = set()
        self.end: str | None = None
        self.terminated = False

    def vehicle_time_s(self) -> float | None:
        return None if self.time_boot_ms is None else self.time_boot_ms / 1000.0

    def mission_time_s(self) -> float | None:
        if self.time_boot_ms is None or self.clock_zero_ms is None:
            return None
        return (self.time_boot_ms - self.clock_zero_ms) / 1000.0


class Dispatcher:
    """MAVLink ground side of avops for a fleet: connect, upload_and_verify, start, commands and the event stream."""

    def __init__(
        self,
        flavor: Flavor | str = Flavor.ARDUPILOT,
        signing_key: bytes | None = None,
        timeouts: DispatchTimeouts | None = None,
        source_system: int = mavlink.GCS_SYSTEM_ID,
        tap: mavlink.Tap | None = None,
        telemetry_hz: float = 4.0,
    ):
        self.flavor = Flavor(flavor)
        self.signing_key = signing_key
        self.timeouts = timeouts or DispatchTimeouts()
        self.source_system = source_system
        self.tap = tap
        self.telemetry_hz = telemetry_hz
        self._vehicles: dict[str, _Vehicle] = {}
        self._events: deque[TaskEvent] = deque()
        self._listeners: list[Callable[[TaskEvent], None]] = []

    # ---------------------------------------------------------------- connections

    @property
    def names(self) -> list[str]:
        """Names of the connected vehicles (links open), in connection order."""
        return [n for n, v in self._vehicles.items() if not v.link.closed]

    def disconnect(self, name: str) -> None:
        """Close vehicle `name`'s link (a vehicle given up as lost); its last state stays readable."""
        veh = self._vehicle(name)
        if not veh.link.closed:
            veh.link.close()
            veh.link_lost = True
            log.info("%s: disconnected", name)

    def connect(self, name: str, address: str, timeout_s: float | None = None, system_id: int | None = None) -> VehicleState:
        """Open `address` (tcp:HOST:PORT, udpin:..., udpout:...) and wait for the autopilot's HEARTBEAT.

        The target component is taken from the heartbeat's source (pymavlink leaves it 0). Telemetry
        is requested at `telemetry_hz`. Raises DispatchError naming the vehicle when nothing answers.
        """
        if name in self._vehicles:
            raise DispatchError(f"vehicle {name}: already connected")
        wait_s = self.timeouts.heartbeat_s if timeout_s is None else timeout_s
        try:
            link = mavlink.open_link(address, src_system=self.source_system, signing_key=self.signing_key,
                                     connect_timeout_s=wait_s, tap=self.tap)
        except mavlink.LinkError as exc:
            raise DispatchError(f"vehicle {name}: cannot connect to {address}: {exc}") from exc
        veh = _Vehicle(name, link, self.flavor)
        self._vehicles[name] = veh
        deadline = time.monotonic() + wait_s
        while veh.system_id == 0:
            if time.monotonic() > deadline:
                self._vehicles.pop(name)
                link.close()
                raise DispatchError(f"vehicle {name}: no autopilot HEARTBEAT from {address} within {wait_s:.0f} s")
            self._pump(0.1)
            if system_id is not None and veh.system_id not in (0, system_id):
                veh.system_id = 0
        self._request_telemetry(veh)
        radius = self.read_param(name, "WP_LOITER_RAD")
        if radius is not None and radius != 0:
            veh.loiter_radius_m = abs(radius)
        self._emit(veh, EventKind.CONNECTED, text=f"{address} system {veh.system_id} component {veh.component_id}")
        return self.state(name)

    def read_param(self, name: str, param_id: str, timeout_s: float = 3.0) -> float | None:
        """The value of parameter `param_id` (PARAM_REQUEST_READ, resent once a second), or None if unanswered."""
        veh = self._vehicle(name)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._send(veh, "PARAM_REQUEST_READ", target_system=veh.system_id, target_component=veh.component_id,
                       param_id=param_id.encode(), param_index=-1)
            msg = self._wait(veh, ("PARAM_VALUE",), min(1.0, max(0.0, deadline - time.monotonic())),
                             lambda m: _text(m.param_id) == param_id)
            if msg is not None:
                return float(msg.param_value)
        log.info("%s: no PARAM_VALUE for %s", name, param_id)
        return None

    def close(self) -> None:
        """Close every link (idempotent)."""
        for veh in self._vehicles.values():
            veh.link.close()

    def __enter__(self) -> Dispatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _vehicle(self, name: str) -> _Vehicle:
        try:
            return self._vehicles[name]
        except KeyError:
            raise DispatchError(f"vehicle {name}: not connected (connected: {list(self._vehicles)})") from None

    def _send(self, veh: _Vehicle, name: str, **fields: Any) -> None:
        try:
            veh.link.send_message(name, **fields)
        except mavlink.LinkClosedError as exc:
            raise DispatchError(f"vehicle {veh.name}: link closed: {exc}") from exc

    def _send_item(self, veh: _Vehicle, item: MissionItem) -> None:
        try:
            veh.link.send(item_to_message(item, veh.system_id, veh.component_id))
        except mavlink.LinkClosedError as exc:
            raise UploadError(f"vehicle {veh.name}: link closed while sending item {item.seq}: {exc}", veh.name, item.seq, None) from exc

    def _request_telemetry(self, veh: _Vehicle) -> None:
        # ArduPilot honours the old stream requests; SET_MESSAGE_INTERVAL covers the rest
        rate = max(1, int(round(self.telemetry_hz)))
        self._send(veh, "REQUEST_DATA_STREAM", target_system=veh.system_id, target_component=veh.component_id,
                   req_stream_id=mavlink.MAV_DATA_STREAM_ALL, req_message_rate=rate, start_stop=1)
        interval_us = int(1e6 / max(0.1, self.telemetry_hz))
        # position and airspeed at the full rate; the current item (also sent when it changes) and the clock (also
        # in every position) a quarter as often: fewer messages for a busy ground side to read
        for msg_id, every in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1), (mavlink.MAVLINK_MSG_ID_VFR_HUD, 1),
                              (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, SLOW_TELEMETRY_FACTOR),
                              (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, SLOW_TELEMETRY_FACTOR)):
            self._send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                       command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, param1=msg_id, param2=interval_us * every)

    # ---------------------------------------------------------------- reading

    def poll(self, timeout_s: float = 0.0, budget_s: float = DRAIN_BUDGET_S) -> list[TaskEvent]:
        """Read every link (waiting at most `timeout_s`), then again while they bring more and `budget_s` wall
        seconds last (a caller that must know the present polls until its vehicles are heard there:
        `Executive.step(catch_up_to_s=...)`), update states; return the events since the last call."""
        read = self._pump(timeout_s)
        deadline = time.monotonic() + budget_s
        for _ in range(MAX_DRAIN_READS):
            if not read or time.monotonic() >= deadline:
                break
            read = self._pump(0.0)
        out = list(self._events)
        self._events.clear()
        return out

    def subscribe(self, callback: Callable[[TaskEvent], None]) -> None:
        """Call `callback(event)` for every event as it happens (also during uploads and commands)."""
        self._listeners.append(callback)

    def _pump(self, timeout_s: float) -> int:
        """Read every link once (waiting at most `timeout_s` for any); how many messages came."""
        links = [v.link for v in self._vehicles.values() if not v.link.closed]
        if not links:
            time.sleep(max(0.0, timeout_s))
            return 0
        mavlink.select_links(links, timeout_s)
        now = time.monotonic()
        read = 0
        for veh in list(self._vehicles.values()):
            if veh.link.closed:
                continue
            try:
                msgs = veh.link.poll(0.0)
            except mavlink.LinkClosedError as exc:
                # one vehicle gone must not stop the others being followed
                log.warning("%s: link closed by the autopilot: %s", veh.name, exc)
                veh.link.close()
                veh.link_lost = True
                self._emit(veh, EventKind.LINK_LOST, text=f"link closed: {exc}")
                continue
            read += len(msgs)
            for msg in msgs:
                self._handle(veh, msg)
            if (not veh.link_lost and veh.last_heartbeat_wall_s
                    and now - veh.last_heartbeat_wall_s > self.timeouts.link_lost_s):
                veh.link_lost = True
                self._emit(veh, EventKind.LINK_LOST, text=f"no HEARTBEAT for {now - veh.last_heartbeat_wall_s:.1f} s")
        return read

    def _wait(self, veh: _Vehicle, types: Iterable[str], timeout_s: float, cond: Callable[[Any], bool] | None = None) -> Any | None:
        """The next protocol message of `types` from `veh` (pumping every link meanwhile), or None at timeout."""
        wanted = set(types)
        deadline = time.monotonic() + timeout_s
        while True:
            if veh.link.closed:
                raise DispatchError(f"vehicle {veh.name}: link closed by the autopilot")
            while veh.proto:
                msg = veh.proto.popleft()
                if msg.get_type() in wanted and (cond is None or cond(msg)):
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._pump(min(0.05, remaining))

    def _handle(self, veh: _Vehicle, msg: Any) -> None:
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            if veh.system_id == 0:
                veh.system_id = src
                veh.component_id = msg.get_srcComponent()
                veh.autopilot = msg.autopilot
            if src != veh.system_id:
                return
            veh.last_heartbeat_wall_s = time.monotonic()
            if veh.link_lost:
                veh.link_lost = False
                self._emit(veh, EventKind.LINK_REGAINED)
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed != veh.armed:
                veh.armed = armed
                self._emit(veh, EventKind.ARMED if armed else EventKind.DISARMED)
            if msg.custom_mode != veh.mode:
                veh.mode = msg.custom_mode
                self._emit(veh, EventKind.MODE, text=self._mode_name(veh.mode))
            veh.system_status = msg.system_status
            if msg.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION and not veh.terminated:
                veh.terminated = True
                self._on_terminated(veh)
            return
        if veh.system_id == 0 or src != veh.system_id:
            return
        if mtype in _PROTOCOL_TYPES:
            target = getattr(msg, "target_system", self.source_system)
            if target in (0, self.source_system):
                veh.proto.append(msg)
            return
        if hasattr(msg, "time_boot_ms") and mtype in ("GLOBAL_POSITION_INT", "ATTITUDE", "SYSTEM_TIME"):
            veh.time_boot_ms = int(msg.time_boot_ms)
            if veh.clock_zero_pending and veh.clock_zero_ms is None:
                veh.clock_zero_ms, veh.clock_zero_pending = veh.time_boot_ms, False
        if mtype == "GLOBAL_POSITION_INT":
            veh.lat_deg = msg.lat / 1e7
            veh.lon_deg = msg.lon / 1e7
            veh.alt_m = msg.alt / 1000.0
            veh.relative_alt_m = msg.relative_alt / 1000.0
            if msg.hdg != 65535:
                veh.heading_deg = msg.hdg / 100.0
            veh.groundspeed_m_s = math.hypot(msg.vx, msg.vy) / 100.0
            veh.ground_velocity_m_s = (msg.vy / 100.0, msg.vx / 100.0)
            self._check_arrival(veh)
        elif mtype == "VFR_HUD":
            veh.airspeed_m_s = float(msg.airspeed)
            veh.groundspeed_m_s = float(msg.groundspeed)
        elif mtype == "HOME_POSITION":
            veh.home_alt_m = msg.altitude / 1000.0
        elif mtype == "MISSION_CURRENT":
            self._on_current(veh, int(msg.seq))
        elif mtype == "MISSION_ITEM_REACHED":
            self._on_reached(veh, int(msg.seq))
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
            text = text.rstrip("\x00")
            veh.texts.append(text)
            veh.text_count += 1
            log.info("%s: %s", veh.name, text)
            self._emit(veh, EventKind.TEXT, text=text)

    def _mode_name(self, mode: int) -> str:
        if self.flavor is Flavor.PX4:
            main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
            return f"PX4({main},{sub})"
        return mavlink.mode_name(mode)

    # ---------------------------------------------------------------- events and tracking

    def _emit(self, veh: _Vehicle, kind: EventKind, seq: int | None = None, role: ItemRole | None = None, text: str = "") -> None:
        ev = TaskEvent(
            vehicle=veh.name, kind=kind, time_s=veh.mission_time_s(), vehicle_time_s=veh.vehicle_time_s(),
            wall_time_s=time.time(), seq=seq,
            target=role.target if role else None, task=role.task if role else None,
            planned_time_s=role.planned_time_s if role else None,
            lat_deg=None if math.isnan(veh.lat_deg) else veh.lat_deg,
            lon_deg=None if math.isnan(veh.lon_deg) else veh.lon_deg,
            alt_m=None if math.isnan(veh.alt_m) else veh.alt_m, text=text, mission=veh.mission,
        )
        self._events.append(ev)
        for cb in self._listeners:
            cb(ev)

    def _role(self, veh: _Vehicle, seq: int) -> ItemRole | None:
        if veh.mission is None or not 0 <= seq < len(veh.mission.roles):
            return None
        return veh.mission.roles[seq]

    def _pass_through(self, veh: _Vehicle, last_seq: int, how: str) -> None:
        """Mark every item up to `last_seq` passed, in order (items the autopilot skipped over count as passed)."""
        if veh.mission is None or not veh.started:
            return
        for seq in range(0, min(last_seq, len(veh.mission.items) - 1) + 1):
            if seq in veh.passed:
                continue
            veh.passed.add(seq)
            role = self._role(veh, seq)
            self._emit(veh, EventKind.ITEM_PASSED, seq, role, text=how)
            if role is None:
                continue
            if role.kind is RoleKind.TAKEOFF and veh.clock_zero_ms is None:
                veh.clock_zero_ms = veh.time_boot_ms
                self._emit(veh, EventKind.CLOCK_START, seq, role, text="airborne after takeoff")
            elif role.kind is RoleKind.TASK:
                self._emit(veh, EventKind.TASK_DONE, seq, role)
            elif role.kind is RoleKind.TERMINATE:
                self._finish(veh, "expended")

    def _on_reached(self, veh: _Vehicle, seq: int) -> None:
        self._pass_through(veh, seq, "reached")

    def _on_current(self, veh: _Vehicle, seq: int) -> None:
        if seq == veh.current_seq:
            return
        previous = veh.current_seq
        veh.current_seq = seq
        if not veh.started:
            return
        self._emit(veh, EventKind.ITEM_CURRENT, seq, self._role(veh, seq))
        if previous >= 0 and seq > previous:
            self._pass_through(veh, seq - 1, "current moved on")
        self._check_arrival(veh)

    def _check_arrival(self, veh: _Vehicle) -> None:
        """An endless loiter never reports reached: call it arrived when the vehicle is on its circle."""
        m = veh.mission
        if m is None or not veh.started or veh.current_seq < 0 or veh.current_seq >= len(m.items):
            return
        seq = veh.current_seq
        item = m.items[seq]
        if item.command != MavCmd.NAV_LOITER_UNLIM or seq in veh.arrived or math.isnan(veh.lat_deg):
            return
        radius_m = abs(item.param3) if item.param3 else veh.loiter_radius_m
        dist_m = inverse_deg(veh.lat_deg, veh.lon_deg, item.lat_deg, item.lon_deg).distance_m
        if dist_m > radius_m * 1.25 + 25.0:
            return
        relative = item.frame in (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)
        alt_now_m = veh.relative_alt_m if relative else veh.alt_m
        # an endless loiter counts as reached at its height by the one acceptance rule (calm air's tolerance)
        if not Acceptance(float(item.z), radius_m, alt_tolerance_m("none")).inside_height(alt_now_m):
            return
        veh.arrived.add(seq)
        role = self._role(veh, seq)
        self._emit(veh, EventKind.ARRIVED, seq, role, text=f"{dist_m:.0f} m from the loiter centre")
        self._pass_through(veh, seq, "on the loiter")
        if role is not None and role.kind is RoleKind.TASK:
            # attack without flight termination: the loiter over the target at attack height is its end
            self._finish(veh, "expended")
        elif role is not None and role.kind is RoleKind.SINK:
            self._finish(veh, "sink")

    def _on_terminated(self, veh: _Vehicle) -> None:
        if veh.mission is not None and veh.started:
            term = [i for i, r in enumerate(veh.mission.roles) if r.kind is RoleKind.TERMINATE]
            if term:
                self._pass_through(veh, term[0], "flight terminated")
        self._finish(veh, "expended")

    def _finish(self, veh: _Vehicle, end: str) -> None:
        if veh.end is not None:
            return
        veh.end = end
        self._emit(veh, EventKind.EXPENDED if end == "expended" else EventKind.IN_SINK)

    # ---------------------------------------------------------------- state

    def state(self, name: str) -> VehicleState:
        """The latest telemetry and mission progress of vehicle `name`."""
        veh = self._vehicle(name)
        vt = veh.vehicle_time_s()
        return VehicleState(
            name=veh.name, system_id=veh.system_id, lat_deg=veh.lat_deg, lon_deg=veh.lon_deg, alt_m=veh.alt_m,
            relative_alt_m=veh.relative_alt_m, heading_deg=veh.heading_deg, groundspeed_m_s=veh.groundspeed_m_s,
            ground_velocity_m_s=veh.ground_velocity_m_s,
            airspeed_m_s=veh.airspeed_m_s, mode=veh.mode, mode_name=self._mode_name(veh.mode) if veh.mode >= 0 else "",
            armed=veh.armed, system_status=veh.system_status, current_seq=veh.current_seq,
            vehicle_time_s=math.nan if vt is None else vt, time_s=veh.mission_time_s(), terminated=veh.terminated,
            finished=veh.end is not None, end=veh.end, link_lost=veh.link_lost,
        )

    def loiter_radius_m(self, name: str) -> float:
        """The vehicle's loiter radius (its WP_LOITER_RAD when it answered, else ArduPlane's default)."""
        return self._vehicle(name).loiter_radius_m

    def link_closed(self, name: str) -> bool:
        """True once the vehicle's link has closed (its process or connection is gone)."""
        return self._vehicle(name).link.closed

    def passed(self, name: str) -> list[int]:
        """Seqs of the items vehicle `name` has passed, in order."""
        return sorted(self._vehicle(name).passed)

    def finished(self, name: str) -> bool:
        """True once vehicle `name` is expended or loitering in the sink."""
        return self._vehicle(name).end is not None

    def mission(self, name: str) -> VehicleMission | None:
        """The mission last uploaded to vehicle `name` (None before an upload)."""
        return self._vehicle(name).mission

    def on_ground(self, name: str, wait_s: float = 5.0) -> bool:
        """True when vehicle `name` sits on the ground (disarmed and not moving), judged from telemetry."""
        veh = self._vehicle(name)
        deadline = time.monotonic() + wait_s
        while math.isnan(veh.groundspeed_m_s) and time.monotonic() < deadline:
            self._pump(0.05)
        if math.isnan(veh.groundspeed_m_s):
            raise DispatchError(f"vehicle {name}: no position telemetry within {wait_s:.0f} s")
        return not veh.armed and veh.groundspeed_m_s < 3.0

    def home_alt_m(self, name: str, wait_s: float = 60.0) -> float:
        """The AMSL altitude of the vehicle's home (HOME_POSITION, requested once a second until set).

        ArduPilot sets home with its first GPS fix; GLOBAL_POSITION_INT reads ~0 m before that, so a
        vehicle on the ground must be asked for its home before home-relative altitudes mean anything.
        """
        veh = self._vehicle(name)
        deadline = time.monotonic() + wait_s
        next_request = 0.0
        while veh.home_alt_m is None:
            now = time.monotonic()
            if now > deadline:
                raise DispatchError(f"vehicle {name}: no HOME_POSITION within {wait_s:.0f} s (no GPS fix yet?)")
            if now >= next_request:
                self._send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                           command=mavlink.MAV_CMD_REQUEST_MESSAGE, param1=float(mavlink.MAVLINK_MSG_ID_HOME_POSITION))
                next_request = now + 1.0
            self._pump(0.05)
        return veh.home_alt_m

    def position_alt_m(self, name: str, wait_s: float = 5.0) -> float:
        """The vehicle's AMSL altitude from GLOBAL_POSITION_INT (waits up to `wait_s` for one)."""
        veh = self._vehicle(name)
        deadline = time.monotonic() + wait_s
        while math.isnan(veh.alt_m) and time.monotonic() < deadline:
            self._pump(0.05)
        if math.isnan(veh.alt_m):
            raise DispatchError(f"vehicle {name}: no GLOBAL_POSITION_INT within {wait_s:.0f} s")
        return veh.alt_m

    # ---------------------------------------------------------------- mission protocol

    def upload(self, name: str, items: Sequence[MissionItem]) -> None:
        """Upload `items` (seq 0..n-1) with MISSION_COUNT and answers to MISSION_REQUEST(_INT).

        Resends the count or the last item when the autopilot goes quiet, retries while ArduPilot
        is still booting (ACK "no space", "Only 0 items are supported"), and raises UploadError
        naming the vehicle, the item and the ACK code when the autopilot refuses.
        """
        veh = self._vehicle(name)
        items = list(items)
        for n, it in enumerate(items):
            if it.seq != n:
                raise UploadError(f"vehicle {name}: item {n} has seq {it.seq}; expected {n}", name, n, None)
        t = self.timeouts
        boot_deadline = time.monotonic() + t.boot_s
        while True:
            veh.proto.clear()
            texts_before = veh.text_count
            result, seq = self._upload_once(veh, items)
            if result == mavlink.MAV_MISSION_ACCEPTED:
                log.info("%s: uploaded %d items", name, len(items))
                self._emit(veh, EventKind.UPLOADED, text=f"{len(items)} items")
                return
            if result == mavlink.MAV_MISSION_NO_SPACE and time.monotonic() < boot_deadline:
                # ArduPilot answers "no space" until it has finished booting
                log.info("%s: MISSION_ACK %s (still booting?); retrying", name, mission_result_name(result))
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    self._pump(0.05)
                continue
            if result is None:
                where = f"item {seq}" if seq is not None else "MISSION_COUNT (no item requested)"
                raise UploadError(f"vehicle {name}: upload failed at {where}: no answer after {t.retries} resends", name, seq, None)
            where = f"item {seq}" if seq is not None else "the item count"
            cmd = ""
            if seq is not None and 0 <= seq < len(items):
                try:
                    cmd = f" ({MavCmd(items[seq].command).name})"
                except ValueError:
                    cmd = f" (command {items[seq].command})"
            raise UploadError(
                f"vehicle {name}: upload refused at {where}{cmd}: MISSION_ACK {mission_result_name(result)} ({result})"
                + _said(veh, texts_before),
                name, seq, result,
            )

    def _answer_timeout_s(self, veh: _Vehicle) -> float:
        """How long to wait for a protocol answer before resending: a few round trips, at most `item_s`."""
        if veh.rtt_s is None:
            return self.timeouts.item_s
        return min(self.timeouts.item_s, max(0.15, 4.0 * veh.rtt_s))

    @staticmethod
    def _note_rtt(veh: _Vehicle, sample_s: float) -> None:
        veh.rtt_s = sample_s if veh.rtt_s is None else 0.8 * veh.rtt_s + 0.2 * sample_s

    def _upload_once(self, veh: _Vehicle, items: list[MissionItem]) -> tuple[int | None, int | None]:
        t = self.timeouts
        count = len(items)

        def send_count() -> None:
            self._send(veh, "MISSION_COUNT", target_system=veh.system_id, target_component=veh.component_id,
                       count=count, mission_type=0)

        send_count()
        last_sent: int | None = None
        quiet = 0
        requested: set[int] = set()
        sent_at = time.monotonic()
        while True:
            msg = self._wait(veh, ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"),
                             t.item_s if last_sent is None else self._answer_timeout_s(veh))
            if msg is None:
                quiet += 1
                if quiet > t.retries:
                    return None, last_sent
                if last_sent is None:
                    send_count()
                else:
                    self._send_item(veh, items[last_sent])
                continue
            if getattr(msg, "mission_type", 0) != 0:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mavlink.MAV_MISSION_ACCEPTED and last_sent is None and count:
                    # a stale ACK of an earlier exchange: wait for this upload's requests
                    continue
                return int(msg.type), (last_sent if msg.type != mavlink.MAV_MISSION_ACCEPTED else None)
            seq = int(msg.seq)
            if not 0 <= seq < count:
                log.warning("%s: autopilot requested item %d of %d; ignored", veh.name, seq, count)
                continue
            if quiet == 0 and seq not in requested:
                self._note_rtt(veh, time.monotonic() - sent_at)
            quiet = 0
            requested.add(seq)
            last_sent = seq
            self._send_item(veh, items[seq])
            sent_at = time.monotonic()

    def download(self, name: str) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item)."""
        veh = self._vehicle(name)
        t = self.timeouts
        veh.proto.clear()
        count_msg = None
        for _ in range(t.retries + 1):
            self._send(veh, "MISSION_REQUEST_LIST", target_system=veh.system_id, target_component=veh.component_id, mission_type=0)
            count_msg = self._wait(veh, ("MISSION_COUNT",), t.item_s, lambda m: getattr(m, "mission_type", 0) == 0)
            if count_msg is not None:
                break
        if count_msg is None:
            raise DispatchError(f"vehicle {name}: no MISSION_COUNT answer to MISSION_REQUEST_LIST after {t.retries} resends")
        count = int(count_msg.count)
        out: list[MissionItem] = []
        for seq in range(count):
            got = None
            for attempt in range(t.retries + 1):
                sent_at = time.monotonic()
                self._send(veh, "MISSION_REQUEST_INT", target_system=veh.system_id, target_component=veh.component_id, seq=seq, mission_type=0)
                got = self._wait(veh, ("MISSION_ITEM_INT", "MISSION_ITEM"), self._answer_timeout_s(veh) * (1 + attempt // 4),
                                 lambda m, s=seq: m.seq == s)
                if got is not None:
                    self._note_rtt(veh, time.monotonic() - sent_at)
                    break
            if got is None:
                raise DispatchError(f"vehicle {name}: download: no item {seq} of {count} after {t.retries} resends")
            out.append(item_from_message(got))
        self._send(veh, "MISSION_ACK", target_system=veh.system_id, target_component=veh.component_id,
                   type=mavlink.MAV_MISSION_ACCEPTED, mission_type=0)
        return out

    def verify(self, name: str, items: Sequence[MissionItem]) -> list[MissionItem]:
        """Download and compare with `items` field by field, as the autopilot stores them; returns the read-back."""
        got = self.download(name)
        problems = compare_stored(items, got, self._vehicle(name).flavor)
        if problems:
            raise VerifyError(f"vehicle {name}: read-back differs: " + "; ".join(problems[:5])
                              + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""))
        return got

    def upload_and_verify(self, name: str, mission: VehicleMission | Sequence[MissionItem], attack_fallback: bool = True,
                          keep_clock: bool = False) -> VehicleMission:
        """Upload a mission, read it back and compare; returns the mission as flown (tracked for events).

        With `attack_fallback`, an autopilot that refuses DO_FLIGHTTERMINATION in a mission
        (ArduPilot answers MAV_MISSION_UNSUPPORTED) gets the attack as a loiter over the target at
        attack height instead; the vehicle then counts as expended once it is on that loiter.
        """
        veh = self._vehicle(name)
        vm = mission if isinstance(mission, VehicleMission) else _bare_mission(name, mission)
        try:
            self.upload(name, vm.items)
        except UploadError as exc:
            bad = exc.seq
            if (attack_fallback and exc.result == mavlink.MAV_MISSION_UNSUPPORTED and bad is not None
                    and 0 <= bad < len(vm.items) and vm.items[bad].command == MavCmd.DO_FLIGHTTERMINATION):
                log.warning("%s: autopilot has no DO_FLIGHTTERMINATION in missions; the attack ends in a loiter", name)
                self._emit(veh, EventKind.TEXT, text="no flight termination: attack ends in a loiter over the target")
                vm = with_attack_end(vm, AttackEnd.LOITER)
                self.upload(name, vm.items)
            else:
                raise
        self.verify(name, vm.items)
        veh.mission = vm
        veh.passed.clear()
        veh.arrived.clear()
        veh.end = None
        # following starts again with start(), which flies the new mission from its first item;
        # a replanned mission (keep_clock) keeps the mission clock of the first
        veh.started = False
        veh.mission_started = False
        if not keep_clock:
            veh.clock_zero_ms, veh.clock_zero_pending = None, False
        return vm

    # ---------------------------------------------------------------- commands

    def command(self, name: str, command: int, *params: float, accept_in_progress: bool = True) -> int:
        """Send COMMAND_LONG (resent while unanswered) and return its COMMAND_ACK result; CommandError when refused."""
        veh = self._vehicle(name)
        p = list(params) + [0.0] * (7 - len(params))
        cmd_name = mavlink.enum_name("MAV_CMD", command)
        texts_before = veh.text_count
        for attempt in range(self.timeouts.retries + 1):
            self._send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                       command=command, confirmation=min(attempt, 255), param1=p[0], param2=p[1], param3=p[2],
                       param4=p[3], param5=p[4], param6=p[5], param7=p[6])
            ack = self._wait(veh, ("COMMAND_ACK",), self.timeouts.command_s, lambda m: m.command == command)
            if ack is None:
                continue
            ok = ack.result == mavlink.MAV_RESULT_ACCEPTED or (accept_in_progress and ack.result == mavlink.MAV_RESULT_IN_PROGRESS)
            if not ok:
                raise CommandError(f"vehicle {name}: {cmd_name} refused: COMMAND_ACK {command_result_name(ack.result)} ({ack.result})"
                                   + _said(veh, texts_before))
            return int(ack.result)
        raise CommandError(f"vehicle {name}: {cmd_name}: no COMMAND_ACK after {self.timeouts.retries} resends")

    def arm(self, name: str, timeout_s: float | None = None) -> None:
        """Arm, retrying while the autopilot refuses (GPS and EKF not ready yet) up to `timeout_s`."""
        veh = self._vehicle(name)
        if veh.armed:
            return
        deadline = time.monotonic() + (self.timeouts.arm_s if timeout_s is None else timeout_s)
        while True:
            try:
                self.command(name, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            except CommandError as exc:
                if time.monotonic() > deadline:
                    raise CommandError(f"vehicle {name}: could not arm within the time limit: {exc}") from exc
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    self._pump(0.05)
                continue
            end = time.monotonic() + 3.0
            while not veh.armed and time.monotonic() < end:
                self._pump(0.05)
            if veh.armed:
                return
            if time.monotonic() > deadline:
                raise CommandError(f"vehicle {name}: arming accepted but HEARTBEAT never showed armed")

    def set_mode(self, name: str, mode: str | int) -> None:
        """Switch flight mode: a name (AUTO, LOITER, RTL, GUIDED, MANUAL...) or the autopilot's number.

        ArduPilot: DO_SET_MODE with ArduPlane's mode numbers. PX4: its main/sub custom modes.
        Waits until the HEARTBEAT shows the mode.
        """
        veh = self._vehicle(name)
        if veh.flavor is Flavor.PX4:
            names = {"AUTO": (_PX4_MAIN_AUTO, _PX4_SUB_MISSION), "MISSION": (_PX4_MAIN_AUTO, _PX4_SUB_MISSION),
                     "LOITER": (_PX4_MAIN_AUTO, _PX4_SUB_LOITER), "RTL": (_PX4_MAIN_AUTO, _PX4_SUB_RTL),
                     "MANUAL": (_PX4_MAIN_MANUAL, 0)}
            if isinstance(mode, str):
                if mode.upper() not in names:
                    raise DispatchError(f"vehicle {name}: mode: expected one of {sorted(names)}, found {mode!r}")
                main, sub = names[mode.upper()]
            else:
                main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
            self.command(name, mavlink.MAV_CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))
            wanted = (main << 16) | (sub << 24)
            check = lambda: (veh.mode & 0xFFFF0000) == wanted  # noqa: E731
        else:
            if isinstance(mode, str):
                try:
                    number = int(mavlink.PlaneMode[mode.upper()])
                except KeyError:
                    raise DispatchError(f"vehicle {name}: mode: expected one of {[m.name for m in mavlink.PlaneMode]}, found {mode!r}") from None
            else:
                number = int(mode)
            self.command(name, mavlink.MAV_CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number))
            check = lambda: veh.mode == number  # noqa: E731
        end = time.monotonic() + 5.0
        while not check() and time.monotonic() < end:
            self._pump(0.05)
        if not check():
            raise CommandError(f"vehicle {name}: mode {mode} accepted but HEARTBEAT still shows {self._mode_name(veh.mode)}")

    def start(self, name: str, arm: bool = True) -> None:
        """Start the uploaded mission: arm (if needed), AUTO, MISSION_START.

        For a vehicle airborne at its source the mission clock starts now; for one on the ground it
        starts when its takeoff item is done.
        """
        veh = self._vehicle(name)
        if veh.mission is None:
            raise DispatchError(f"vehicle {name}: start: no mission uploaded")
        if arm:
            self.arm(name)
        has_takeoff = any(r.kind is RoleKind.TAKEOFF for r in veh.mission.roles)
        if not has_takeoff and veh.clock_zero_ms is None:
            # airborne at the source: the mission clock starts with the mission (a replan keeps it)
            self._zero_clock(veh)
        veh.started = True
        if not veh.mission_started and veh.current_seq != 1 and len(veh.mission.items) > 1:
            # a new mission keeps the autopilot's current index: a replan's shorter mission may have its
            # flight termination there, which AUTO would fly at once (before MISSION_START restarts it)
            self.set_current(name, 1)
        self.set_mode(name, "AUTO")
        if not veh.mission_started:
            self.command(name, mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)
            veh.mission_started = True
        if not has_takeoff:
            self._emit(veh, EventKind.STARTED)
            self._emit(veh, EventKind.CLOCK_START, text="airborne at the source")
        else:
            self._emit(veh, EventKind.STARTED, text="taking off")
        if veh.current_seq >= 0:
            cur, veh.current_seq = veh.current_seq, -1
            self._on_current(veh, cur)

    def start_all(self, names: Sequence[str] | None = None, arm: bool = True) -> None:
        """Start several vehicles' missions together (default: every connected one).

        Arms each first (a vehicle on the ground waits for its GPS), then sends AUTO and MISSION_START
        to all in one burst, so that airborne vehicles' mission clocks start within milliseconds of
        wall time of each other, then collects (and where needed resends) the acknowledgements.
        """
        chosen = list(self._vehicles) if names is None else list(names)
        vehs = [self._vehicle(n) for n in chosen]
        for veh in vehs:
            if veh.mission is None:
                raise DispatchError(f"vehicle {veh.name}: start: no mission uploaded")
        if arm:
            for veh in vehs:
                self.arm(veh.name)
        for veh in vehs:
            p = self._auto_mode_params(veh)
            if not veh.mission_started and veh.mission is not None and len(veh.mission.items) > 1:
                self._send(veh, "MISSION_SET_CURRENT", target_system=veh.system_id, target_component=veh.component_id, seq=1)
            for command, params in ((mavlink.MAV_CMD_DO_SET_MODE, p), (mavlink.MAV_CMD_MISSION_START, (0.0, 0.0, 0.0))):
                self._send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                           command=command, param1=params[0], param2=params[1], param3=params[2])
            if not self._has_takeoff(veh) and veh.clock_zero_ms is None:
                self._zero_clock(veh)
            # followed from the burst on: a mission whose first item is already within reach (a replan's straight-on
            # can end over the next target) reports it while the acknowledgements are awaited, and must count
            veh.started = True
        for veh in vehs:
            ack = self._wait(veh, ("COMMAND_ACK",), 2.0 * self.timeouts.command_s,
                             lambda m: m.command == mavlink.MAV_CMD_MISSION_START)
            veh.mission_started = ack is not None and ack.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)
            # what the burst did not get done (a lost packet, a refused mode) is redone with resends
            self.start(veh.name, arm=False)

    @staticmethod
    def _zero_clock(veh: _Vehicle) -> None:
        """Mission time 0 is now; with no clock heard yet (connect returns on the first HEARTBEAT, which
        carries none, and a fleet's clocks stand still until their epoch) it is the first one heard."""
        if veh.time_boot_ms is None:
            veh.clock_zero_pending = True
        else:
            veh.clock_zero_ms = veh.time_boot_ms

    @staticmethod
    def _has_takeoff(veh: _Vehicle) -> bool:
        return veh.mission is not None and any(r.kind is RoleKind.TAKEOFF for r in veh.mission.roles)

    def _auto_mode_params(self, veh: _Vehicle) -> tuple[float, float, float]:
        """DO_SET_MODE params 1-3 that select the mission mode of this vehicle's flavor."""
        flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if veh.flavor is Flavor.PX4:
            return (flag, float(_PX4_MAIN_AUTO), float(_PX4_SUB_MISSION))
        return (flag, float(mavlink.PlaneMode.AUTO), 0.0)

    def set_current(self, name: str, seq: int) -> None:
        """Make item `seq` the current one (MISSION_SET_CURRENT, resent until MISSION_CURRENT shows it)."""
        veh = self._vehicle(name)
        for _ in range(self.timeouts.retries + 1):
            self._send(veh, "MISSION_SET_CURRENT", target_system=veh.system_id, target_component=veh.component_id, seq=seq)
            end = time.monotonic() + self.timeouts.command_s
            while time.monotonic() < end:
                self._pump(0.05)
                if veh.current_seq == seq:
                    return
        raise CommandError(f"vehicle {name}: MISSION_SET_CURRENT {seq}: MISSION_CURRENT still {veh.current_seq}")

    def hold(self, name: str) -> None:
        """Hold the vehicle where it is: LOITER (ArduPlane) / Hold (PX4); `resume` goes on with the mission."""
        self.set_mode(name, "LOITER")

    def resume(self, name: str) -> None:
        """Back to AUTO: the autopilot continues the mission at its current item."""
        self.set_mode(name, "AUTO")

    def reposition(self, name: str, lat_deg: float, lon_deg: float, alt_m: float, counter_clockwise: bool = False) -> None:
        """GUIDED go-to (COMMAND_INT DO_REPOSITION, AMSL altitude); the vehicle then loiters there, on its default
        radius, clockwise or `counter_clockwise` (param4 1; 0 is clockwise: ArduPlane reads NaN as clockwise since
        4.x and as counter-clockwise before)."""
        veh = self._vehicle(name)
        command = mavlink.MAV_CMD_DO_REPOSITION
        for _ in range(self.timeouts.retries + 1):
            self._send(veh, "COMMAND_INT", target_system=veh.system_id, target_component=veh.component_id,
                       frame=mavlink.MAV_FRAME_GLOBAL_INT, command=command, param1=-1.0,
                       param2=float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), param4=1.0 if counter_clockwise else 0.0,
                       x=int(round(lat_deg * 1e7)), y=int(round(lon_deg * 1e7)), z=float(alt_m))
            ack = self._wait(veh, ("COMMAND_ACK",), self.timeouts.command_s, lambda m: m.command == command)
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandError(f"vehicle {name}: MAV_CMD_DO_REPOSITION refused: COMMAND_ACK {command_result_name(ack.result)} ({ack.result})")
            return
        raise CommandError(f"vehicle {name}: MAV_CMD_DO_REPOSITION: no COMMAND_ACK after {self.timeouts.retries} resends")

    def change_speed(self, name: str, airspeed_m_s: float) -> None:
        """Command a new airspeed (DO_CHANGE_SPEED, speed type airspeed, throttle unchanged)."""
        self.command(name, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, float(airspeed_m_s), -1.0)

    def follow(self, until: Callable[[], bool] | None = None, timeout_s: float = 600.0,
               on_event: Callable[[TaskEvent], None] | None = None) -> list[TaskEvent]:
        """Poll until `until()` (default: every started vehicle finished) or `timeout_s`; returns the events."""
        started = [n for n, v in self._vehicles.items() if v.started]
        done = until or (lambda: all(self._vehicles[n].end is not None or self._vehicles[n].link.closed for n in started))
        events: list[TaskEvent] = []
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                break
            for ev in self.poll(0.05):
                events.append(ev)
                if on_event:
                    on_event(ev)
        events.extend(self.poll(0.0))
        return events


def _said(veh: _Vehicle, texts_before: int) -> str:
    """'; autopilot says: ...' with the STATUSTEXTs received since `texts_before`, or ''."""
    new = min(veh.text_count - texts_before, len(veh.texts))
    if new <= 0:
        return ""
    return "; autopilot says: " + " | ".join(list(veh.texts)[-new:][-3:])


def _text(value: Any) -> str:
    """A MAVLink char[] field as str (pymavlink gives str or bytes), without trailing NULs."""
    if isinstance(value, (bytes, bytearray)):
        value = bytes(value).decode("utf-8", "replace")
    return str(value).rstrip("\x00")


def _bare_mission(name: str, items: Sequence[MissionItem]) -> VehicleMission:
    """A VehicleMission for plain items (no plan roles, beyond home and the final loiter)."""
    roles = []
    for it in items:
        if it.seq == 0 and it.command == MavCmd.NAV_WAYPOINT:
            roles.append(ItemRole(RoleKind.HOME))
        elif it.command == MavCmd.NAV_TAKEOFF:
            roles.append(ItemRole(RoleKind.TAKEOFF))
        elif it.command == MavCmd.DO_FLIGHTTERMINATION:
            roles.append(ItemRole(RoleKind.TERMINATE))
        else:
            roles.append(ItemRole(RoleKind.DEPARTURE if it.command == MavCmd.NAV_LOITER_TIME else RoleKind.TASK))
    if roles and items[-1].command == MavCmd.NAV_LOITER_UNLIM:
        roles[-1] = ItemRole(RoleKind.SINK)
    end = "attack" if any(r.kind is RoleKind.TERMINATE for r in roles) else "sink"
    return VehicleMission(vehicle=name, items=tuple(items), roles=tuple(roles), end=end,
                          on_ground=any(r.kind is RoleKind.TAKEOFF for r in roles))
