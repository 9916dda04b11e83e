"""Mission dispatch over MAVLink: the ground side's facade (`Dispatcher`) over mission/ground/, one module per capability."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from mission import link as mavlink
from mission.ground.commands import Commands, command_result_name
from mission.ground.connections import DRAIN_BUDGET_S, MAX_DRAIN_READS, Connections, VehicleTap, item_to_message
from mission.ground.errors import CommandError, DispatchError, StartError, UploadError, VerifyError
from mission.ground.events import EventKind, EventStream, Progress, VehicleEvent
from mission.ground.mission_client import MissionClient, check_start, item_from_view, mission_result_name
from mission.ground.state import DEFAULT_LOITER_RADIUS_M, DispatchTimeouts, VehicleState
from mission.ground.telemetry import SLOW_TELEMETRY_FACTOR, Telemetry, TelemetryDecoder
from mission.items import Flavor, MissionItem, VehicleMission

__all__ = [
    "CommandError", "DEFAULT_LOITER_RADIUS_M", "DRAIN_BUDGET_S", "DispatchError", "DispatchTimeouts", "Dispatcher",
    "EventKind", "MAX_DRAIN_READS", "SLOW_TELEMETRY_FACTOR", "StartError", "VehicleEvent", "UploadError", "VehicleState",
    "VerifyError", "check_start", "command_result_name", "item_from_view", "item_to_message", "mission_result_name",
]


class Dispatcher:
    """MAVLink ground side of avops for a fleet: connect, upload_and_verify, start, commands and the event stream.

    One `Dispatcher` holds the links of every vehicle of a run. It is single-threaded: every call that
    waits (connect, upload, download, commands) keeps reading *all* open links while it waits, because
    ArduPilot's SITL stops its simulated clock when a connected client stops reading. Between calls,
    the caller (the executive, the CLI) must call `poll()` at least every ~0.1 s of wall time.

    Time stamps: each vehicle's events carry `vehicle_time_s`, the autopilot's own (simulated) boot
    clock from `time_boot_ms`, and `time_s`, the mission clock: 0 when the vehicle was started while
    airborne at its source, or, for a vehicle that starts on the ground, when its takeoff item is done.

    The capabilities, as MAVSDK's System has them: `connections` (links, reading, loss), `telemetry`,
    `missions` (upload, download, verify) and `commands` (parameters, modes per flavour, starts, holds);
    the methods here are theirs, by vehicle name.
    """

    def __init__(
        self,
        flavor: Flavor | str = Flavor.ARDUPILOT,
        signing_key: bytes | None = None,
        timeouts: DispatchTimeouts | None = None,
        source_system: int = mavlink.GCS_SYSTEM_ID,
        tap: VehicleTap | None = None,
        telemetry_hz: float = 4.0,
    ):
        self.flavor = Flavor(flavor)
        self.signing_key = signing_key
        self.timeouts = timeouts or DispatchTimeouts()
        self.source_system = source_system
        self.tap = tap
        self.telemetry_hz = telemetry_hz
        self._stream = EventStream()
        progress = Progress(self._stream)
        decoder = TelemetryDecoder(self._stream, progress, source_system)
        self.connections = Connections(self.flavor, signing_key, self.timeouts, source_system, tap, self._stream, decoder)
        self.telemetry = Telemetry(self.connections, telemetry_hz)
        self.missions = MissionClient(self.connections, self._stream)
        self.commands = Commands(self.connections, self._stream, progress)

    # ---------------------------------------------------------------- connections

    @property
    def names(self) -> list[str]:
        """Names of the connected vehicles (links open), in connection order."""
        return self.connections.names

    def connect(self, name: str, address: str, timeout_s: float | None = None, system_id: int | None = None) -> VehicleState:
        """Open `address` (tcp:HOST:PORT, udpin:..., udpout:...) and wait for the autopilot's HEARTBEAT.

        The target component is taken from the heartbeat's source (pymavlink leaves it 0). Telemetry
        is requested at `telemetry_hz`. Raises DispatchError naming the vehicle when nothing answers.
        """
        wait_s = self.timeouts.heartbeat_s if timeout_s is None else timeout_s
        veh = self.connections.open(name, address, wait_s, system_id)
        self.telemetry.request(veh)
        radius = self.read_param(name, "WP_LOITER_RAD")
        if radius is not None and radius != 0:
            veh.loiter_radius_m = abs(radius)
        self._stream.emit(veh, EventKind.CONNECTED, text=f"{address} system {veh.system_id} component {veh.component_id}")
        return self.state(name)

    def disconnect(self, name: str) -> None:
        """Close vehicle `name`'s link (a vehicle given up as lost); its last state stays readable."""
        self.connections.disconnect(name)

    def close(self) -> None:
        """Close every link (idempotent)."""
        self.connections.close()

    def __enter__(self) -> Dispatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def link_closed(self, name: str) -> bool:
        """True once the vehicle's link has closed (its process or connection is gone)."""
        return self.connections.vehicle(name).link.closed

    # ---------------------------------------------------------------- reading and events

    def poll(self, timeout_s: float = 0.0, budget_s: float = DRAIN_BUDGET_S) -> list[VehicleEvent]:
        """Read every link (waiting at most `timeout_s`), then again while they bring more and `budget_s` wall
        seconds last (a caller that must know the present polls until its vehicles are heard there:
        `Executive.step(catch_up_to_s=...)`), update states; return the events since the last call."""
        self.connections.drain(timeout_s, budget_s)
        return self._stream.take()

    def subscribe(self, callback: Callable[[VehicleEvent], None]) -> None:
        """Call `callback(event)` for every event as it happens (also during uploads and commands)."""
        self._stream.subscribe(callback)

    def follow(self, until: Callable[[], bool] | None = None, timeout_s: float = 600.0,
               on_event: Callable[[VehicleEvent], None] | None = None) -> list[VehicleEvent]:
        """Poll until `until()` (default: every started vehicle finished) or `timeout_s`; returns the events."""
        vehicles = self.connections.vehicles
        started = [n for n, v in vehicles.items() if v.started]
        done = until or (lambda: all(vehicles[n].end is not None or vehicles[n].link.closed for n in started))
        events: list[VehicleEvent] = []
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

    # ---------------------------------------------------------------- state

    def state(self, name: str) -> VehicleState:
        """The latest telemetry and mission progress of vehicle `name`."""
        return self.connections.vehicle(name).state()

    def loiter_radius_m(self, name: str) -> float:
        """The vehicle's loiter radius (its WP_LOITER_RAD when it answered, else ArduPlane's default)."""
        return self.connections.vehicle(name).loiter_radius_m

    def passed(self, name: str) -> list[int]:
        """Seqs of the items vehicle `name` has passed, in order."""
        return sorted(self.connections.vehicle(name).passed)

    def finished(self, name: str) -> bool:
        """True once vehicle `name` is expended or loitering in the sink."""
        return self.connections.vehicle(name).end is not None

    def mission(self, name: str) -> VehicleMission | None:
        """The mission last uploaded to vehicle `name` (None before an upload)."""
        return self.connections.vehicle(name).mission

    def on_ground(self, name: str, wait_s: float = 5.0) -> bool:
        """True when vehicle `name` sits on the ground (disarmed and not moving), judged from telemetry."""
        return self.telemetry.on_ground(name, wait_s)

    def home_alt_m(self, name: str, wait_s: float = 60.0) -> float:
        """The AMSL altitude of the vehicle's home (HOME_POSITION, requested until set): `Telemetry.home_alt_m`."""
        return self.telemetry.home_alt_m(name, wait_s)

    def position_alt_m(self, name: str, wait_s: float = 5.0) -> float:
        """The vehicle's AMSL altitude from GLOBAL_POSITION_INT (waits up to `wait_s` for one)."""
        return self.telemetry.position_alt_m(name, wait_s)

    # ---------------------------------------------------------------- mission protocol

    def upload(self, name: str, items: Sequence[MissionItem]) -> None:
        """Upload `items` (seq 0..n-1); UploadError naming the vehicle, item and ACK code: `MissionClient.upload`."""
        self.missions.upload(name, items)

    def download(self, name: str) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item)."""
        return self.missions.download(name)

    def verify(self, name: str, items: Sequence[MissionItem]) -> list[MissionItem]:
        """Download and compare with `items` field by field, as the autopilot stores them; returns the read-back."""
        return self.missions.verify(name, items)

    def upload_and_verify(self, name: str, mission: VehicleMission | Sequence[MissionItem], attack_fallback: bool = True,
                          keep_clock: bool = False) -> VehicleMission:
        """Upload a mission, read it back and compare; returns the mission as flown (tracked for events), with the
        attack a loiter where the autopilot refuses flight termination: `MissionClient.upload_and_verify`."""
        return self.missions.upload_and_verify(name, mission, attack_fallback, keep_clock)

    def fly_mission_in_auto(self, name: str, items: Sequence[MissionItem]) -> VehicleMission:
        """Replace the mission of a vehicle flying (armed, in AUTO or GUIDED) with `items` and fly it from item 1.
        Item 1 is made current before and after the upload: ArduPlane keeps its index across one (read against the new
        mission, the old index counts its first items as passed), and in AUTO it flies the item it had loaded (the old
        mission's) until it passes it."""
        self.set_current(name, 1)
        flown = self.upload_and_verify(name, items, attack_fallback=False)
        self.set_current(name, 1)
        self.start(name, arm=False)
        return flown

    # ---------------------------------------------------------------- commands

    def read_param(self, name: str, param_id: str, timeout_s: float = 3.0) -> float | None:
        """The value of parameter `param_id` (PARAM_REQUEST_READ, resent once a second), or None if unanswered."""
        return self.commands.read_param(name, param_id, timeout_s)

    def command(self, name: str, command: int, *params: float, accept_in_progress: bool = True) -> int:
        """Send COMMAND_LONG (resent while unanswered) and return its COMMAND_ACK result; CommandError when refused."""
        return self.commands.command(name, command, *params, accept_in_progress=accept_in_progress)

    def arm(self, name: str, timeout_s: float | None = None) -> None:
        """Arm, retrying while the autopilot refuses (GPS and EKF not ready yet) up to `timeout_s`."""
        self.commands.arm(name, timeout_s)

    def set_mode(self, name: str, mode: str | int) -> None:
        """Switch flight mode (a name or the autopilot's number) and wait until HEARTBEAT shows it: `Commands.set_mode`."""
        self.commands.set_mode(name, mode)

    def start(self, name: str, arm: bool = True) -> None:
        """Start the uploaded mission: arm (if needed), AUTO, MISSION_START: `Commands.start`."""
        self.commands.start(name, arm)

    def start_all(self, names: Sequence[str] | None = None, arm: bool = True) -> None:
        """Start several vehicles' missions together in one burst (default: every connected one): `Commands.start_all`."""
        self.commands.start_all(names, arm)

    def set_current(self, name: str, seq: int) -> None:
        """Make item `seq` the current one (MISSION_SET_CURRENT, resent until MISSION_CURRENT shows it)."""
        self.commands.set_current(name, seq)

    def hold(self, name: str) -> None:
        """Hold the vehicle where it is: LOITER (ArduPlane) / Hold (PX4); `resume` goes on with the mission."""
        self.set_mode(name, "LOITER")

    def resume(self, name: str) -> None:
        """Back to AUTO: the autopilot continues the mission at its current item."""
        self.set_mode(name, "AUTO")

    def reposition(self, name: str, lat_deg: float, lon_deg: float, alt_m: float, counter_clockwise: bool = False) -> None:
        """GUIDED go-to (COMMAND_INT DO_REPOSITION, AMSL altitude), then a loiter there: `Commands.reposition`."""
        self.commands.reposition(name, lat_deg, lon_deg, alt_m, counter_clockwise)

    def change_speed(self, name: str, airspeed_m_s: float) -> None:
        """Command a new airspeed (DO_CHANGE_SPEED, speed type airspeed, throttle unchanged)."""
        self.commands.change_speed(name, airspeed_m_s)
