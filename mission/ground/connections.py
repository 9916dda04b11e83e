"""The links of a fleet's vehicles: opening them, reading every one while anything waits, sending, loss."""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

from mission import link as mavlink
from mission.ground.errors import DispatchError, UploadError
from mission.ground.events import EventKind, EventStream
from mission.ground.state import DispatchTimeouts, GroundVehicle
from mission.items import Flavor, MissionItem

log = logging.getLogger(__name__)

V = TypeVar("V")  # the typed view a wait is for

MAX_DRAIN_READS = 50  # reads of every link per poll while they still bring messages (a backlog of seconds is a few)
#: Wall seconds a poll of the flight loop goes on reading a backlog: the executive must look at its vehicles between.
#: Read until none had more, a poll took seconds on a loaded machine (speedup 20, 9 vehicles, 2 runs on 2 cores), and
#: the executive, looking once per poll, held and paced 70 simulated seconds late: verifies flown before their attacks.
DRAIN_BUDGET_S = 0.05

#: what reads a message of a vehicle into its state (the telemetry decoder)
Handler = Callable[[GroundVehicle, Any], None]
#: what sees every packet of a vehicle's link, with the vehicle's name: by link, not by system id (two ArduPlane
#: SITL instances are both system 1: told apart by id, one's telemetry was taken for the other's)
VehicleTap = Callable[[str, mavlink.PacketRecord], None]


def item_to_message(item: MissionItem, target_system: int, target_component: int) -> Any:
    """The MISSION_ITEM_INT message of `item` for the given target."""
    return mavlink.message(
        "MISSION_ITEM_INT",
        target_system=target_system, target_component=target_component, seq=item.seq, frame=item.frame,
        command=item.command, current=item.current, autocontinue=item.autocontinue,
        param1=item.param1, param2=item.param2, param3=item.param3, param4=item.param4,
        x=item.x, y=item.y, z=item.z, mission_type=item.mission_type,
    )


class Connections:
    """Every vehicle's link, read together: whatever waits on one vehicle keeps reading all (ArduPilot's SITL stops
    its simulated clock when a connected client stops reading)."""

    def __init__(self, flavor: Flavor, signing_key: bytes | None, timeouts: DispatchTimeouts, source_system: int,
                 tap: VehicleTap | None, stream: EventStream, handle: Handler):
        self.flavor = flavor
        self.signing_key = signing_key
        self.timeouts = timeouts
        self.source_system = source_system
        self.tap = tap
        self._stream = stream
        self._handle = handle
        self.vehicles: dict[str, GroundVehicle] = {}

    @property
    def names(self) -> list[str]:
        """Names of the connected vehicles (links open), in connection order."""
        return [n for n, v in self.vehicles.items() if not v.link.closed]

    def open(self, name: str, address: str, wait_s: float, system_id: int | None) -> GroundVehicle:
        """Open `address` and wait up to `wait_s` for the autopilot's HEARTBEAT (of `system_id`, when given)."""
        if name in self.vehicles:
            raise DispatchError(f"vehicle {name}: already connected")
        try:
            link = mavlink.open_link(address, src_system=self.source_system, signing_key=self.signing_key,
                                     connect_timeout_s=wait_s, tap=None if self.tap is None else functools.partial(self.tap, name))
        except mavlink.LinkError as exc:
            raise DispatchError(f"vehicle {name}: cannot connect to {address}: {exc}") from exc
        veh = GroundVehicle(name, link, self.flavor)
        self.vehicles[name] = veh
        deadline = time.monotonic() + wait_s
        while veh.system_id == 0:
            if time.monotonic() > deadline:
                self.vehicles.pop(name)
                link.close()
                raise DispatchError(f"vehicle {name}: no autopilot HEARTBEAT from {address} within {wait_s:.0f} s")
            self.pump(0.1)
            if system_id is not None and veh.system_id not in (0, system_id):
                veh.system_id = 0
        return veh

    def disconnect(self, name: str) -> None:
        """Close vehicle `name`'s link (a vehicle given up as lost); its last state stays readable."""
        veh = self.vehicle(name)
        if not veh.link.closed:
            veh.link.close()
            veh.link_lost = True
            log.info("%s: disconnected", name)

    def close(self) -> None:
        """Close every link (idempotent)."""
        for veh in self.vehicles.values():
            veh.link.close()

    def vehicle(self, name: str) -> GroundVehicle:
        try:
            return self.vehicles[name]
        except KeyError:
            raise DispatchError(f"vehicle {name}: not connected (connected: {list(self.vehicles)})") from None

    def send(self, veh: GroundVehicle, name: str, **fields: Any) -> None:
        """Send message `name` with `fields` to `veh` (its target system and component are the caller's to give)."""
        try:
            veh.link.send_message(name, **fields)
        except mavlink.LinkClosedError as exc:
            raise DispatchError(f"vehicle {veh.name}: link closed: {exc}") from exc

    def send_item(self, veh: GroundVehicle, item: MissionItem) -> None:
        try:
            veh.link.send(item_to_message(item, veh.system_id, veh.component_id))
        except mavlink.LinkClosedError as exc:
            raise UploadError(f"vehicle {veh.name}: link closed while sending item {item.seq}: {exc}", veh.name, item.seq, None) from exc

    def drain(self, timeout_s: float, budget_s: float) -> None:
        """Read every link (waiting at most `timeout_s`), then again while they bring more and `budget_s` wall
        seconds last."""
        read = self.pump(timeout_s)
        deadline = time.monotonic() + budget_s
        for _ in range(MAX_DRAIN_READS):
            if not read or time.monotonic() >= deadline:
                break
            read = self.pump(0.0)

    def pump_for(self, wall_s: float) -> None:
        """Read every link for `wall_s` wall seconds."""
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.pump(0.05)

    def pump(self, timeout_s: float) -> int:
        """Read every link once (waiting at most `timeout_s` for any); how many messages came."""
        links = [v.link for v in self.vehicles.values() if not v.link.closed]
        if not links:
            time.sleep(max(0.0, timeout_s))
            return 0
        mavlink.select_links(links, timeout_s)
        now = time.monotonic()
        read = 0
        for veh in list(self.vehicles.values()):
            if veh.link.closed:
                continue
            try:
                msgs = veh.link.poll(0.0)
            except mavlink.LinkClosedError as exc:
                # one vehicle gone must not stop the others being followed
                log.warning("%s: link closed by the autopilot: %s", veh.name, exc)
                veh.link.close()
                veh.link_lost = True
                self._stream.emit(veh, EventKind.LINK_LOST, text=f"link closed: {exc}")
                continue
            read += len(msgs)
            for msg in msgs:
                self._handle(veh, msg)
            if (not veh.link_lost and veh.last_heartbeat_wall_s
                    and now - veh.last_heartbeat_wall_s > self.timeouts.link_lost_s):
                veh.link_lost = True
                self._stream.emit(veh, EventKind.LINK_LOST, text=f"no HEARTBEAT for {now - veh.last_heartbeat_wall_s:.1f} s")
        return read

    def wait(self, veh: GroundVehicle, views: tuple[type[V], ...], timeout_s: float,
             match: Callable[[V], bool] | None = None) -> V | None:
        """The next protocol answer from `veh` that is one of `views` (the messages' typed views: `mavlink.VIEWS`) and
        `match`es (pumping every link meanwhile), or None at timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            if veh.link.closed:
                raise DispatchError(f"vehicle {veh.name}: link closed by the autopilot")
            while veh.proto:
                view = veh.proto.popleft()
                if isinstance(view, views) and (match is None or match(view)):
                    return view
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self.pump(min(0.05, remaining))
