"""The mission protocol, ground end: a start check, upload (with ArduPilot's boot retries), download, verify."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from mission import link as mavlink
from mission.ground.connections import Connections
from mission.ground.errors import DispatchError, StartError, UploadError, VerifyError
from mission.ground.events import EventKind, EventStream
from mission.ground.state import GroundVehicle
from mission.items import (
    AttackEnd,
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
            what = f"{role.task} {role.target}" if role.task is not None else role.kind.value
            what = what if role.kind is RoleKind.TASK or role.task is None else f"{role.kind.value} for {what}"
            problems.append(f"item {seq} ({what}) at {alt_m:.1f} m is {home_alt_m - alt_m:.1f} m below it")
    if problems:
        raise StartError(f"vehicle {name}: cannot fly from its home on the ground at {home_alt_m:.1f} m AMSL (HOME_POSITION): "
                         + "; ".join(problems))


def mission_result_name(code: int) -> str:
    """MAV_MISSION_RESULT name of an ACK code (e.g. 4 -> "MAV_MISSION_NO_SPACE")."""
    return mavlink.enum_name("MAV_MISSION_RESULT", code)


def item_from_view(item: mavlink.MissionItemView) -> MissionItem:
    """The MissionItem a MISSION_ITEM_INT (or MISSION_ITEM) read back carries (positions in 1e-7 degree)."""
    return MissionItem(
        seq=item.seq, frame=item.frame, command=item.command, current=item.current, autocontinue=item.autocontinue,
        param1=item.params[0], param2=item.params[1], param3=item.params[2], param4=item.params[3],
        x=int(round(item.x_e7)), y=int(round(item.y_e7)), z=item.z, mission_type=item.mission_type,
    )


def bare_mission(name: str, items: Sequence[MissionItem]) -> VehicleMission:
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


class MissionClient:
    """Upload, download and verify missions over the vehicles' links; a verified mission is tracked for events."""

    def __init__(self, connections: Connections, stream: EventStream):
        self._conn = connections
        self._emit = stream.emit

    def upload(self, name: str, items: Sequence[MissionItem]) -> None:
        """Upload `items` (seq 0..n-1) with MISSION_COUNT and answers to MISSION_REQUEST(_INT).

        Resends the count or the last item when the autopilot goes quiet, retries while ArduPilot
        is still booting (ACK "no space", "Only 0 items are supported"), and raises UploadError
        naming the vehicle, the item and the ACK code when the autopilot refuses.
        """
        veh = self._conn.vehicle(name)
        items = list(items)
        for n, it in enumerate(items):
            if it.seq != n:
                raise UploadError(f"vehicle {name}: item {n} has seq {it.seq}; expected {n}", name, n, None)
        t = self._conn.timeouts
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
                self._conn.pump_for(1.0)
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
                + veh.said_since(texts_before),
                name, seq, result,
            )

    def _answer_timeout_s(self, veh: GroundVehicle) -> float:
        """How long to wait for a protocol answer before resending: a few round trips, at most `item_s`."""
        if veh.rtt_s is None:
            return self._conn.timeouts.item_s
        return min(self._conn.timeouts.item_s, max(0.15, 4.0 * veh.rtt_s))

    @staticmethod
    def _note_rtt(veh: GroundVehicle, sample_s: float) -> None:
        veh.rtt_s = sample_s if veh.rtt_s is None else 0.8 * veh.rtt_s + 0.2 * sample_s

    def _upload_once(self, veh: GroundVehicle, items: list[MissionItem]) -> tuple[int | None, int | None]:
        t = self._conn.timeouts
        count = len(items)

        def send_count() -> None:
            self._conn.send(veh, "MISSION_COUNT", target_system=veh.system_id, target_component=veh.component_id,
                            count=count, mission_type=0)

        send_count()
        last_sent: int | None = None
        quiet = 0
        requested: set[int] = set()
        sent_at = time.monotonic()
        while True:
            msg = self._conn.wait(veh, (mavlink.MissionRequestView, mavlink.MissionAckView),
                                  t.item_s if last_sent is None else self._answer_timeout_s(veh))
            if msg is None:
                quiet += 1
                if quiet > t.retries:
                    return None, last_sent
                if last_sent is None:
                    send_count()
                else:
                    self._conn.send_item(veh, items[last_sent])
                continue
            if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                continue
            if isinstance(msg, mavlink.MissionAckView):
                if msg.result == mavlink.MAV_MISSION_ACCEPTED and last_sent is None and count:
                    # a stale ACK of an earlier exchange: wait for this upload's requests
                    continue
                return msg.result, (last_sent if msg.result != mavlink.MAV_MISSION_ACCEPTED else None)
            seq = msg.seq
            if not 0 <= seq < count:
                log.warning("%s: autopilot requested item %d of %d; ignored", veh.name, seq, count)
                continue
            if quiet == 0 and seq not in requested:
                self._note_rtt(veh, time.monotonic() - sent_at)
            quiet = 0
            requested.add(seq)
            last_sent = seq
            self._conn.send_item(veh, items[seq])
            sent_at = time.monotonic()

    def download(self, name: str) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item)."""
        veh = self._conn.vehicle(name)
        t = self._conn.timeouts
        send = self._conn.send
        veh.proto.clear()
        count_msg = None
        for _ in range(t.retries + 1):
            send(veh, "MISSION_REQUEST_LIST", target_system=veh.system_id, target_component=veh.component_id, mission_type=0)
            count_msg = self._conn.wait(veh, (mavlink.MissionCountView,), t.item_s,
                                        lambda c: c.mission_type == mavlink.MAV_MISSION_TYPE_MISSION)
            if count_msg is not None:
                break
        if count_msg is None:
            raise DispatchError(f"vehicle {name}: no MISSION_COUNT answer to MISSION_REQUEST_LIST after {t.retries} resends")
        count = count_msg.count
        out: list[MissionItem] = []
        for seq in range(count):
            got = None
            for attempt in range(t.retries + 1):
                sent_at = time.monotonic()
                send(veh, "MISSION_REQUEST_INT", target_system=veh.system_id, target_component=veh.component_id, seq=seq, mission_type=0)
                got = self._conn.wait(veh, (mavlink.MissionItemView,), self._answer_timeout_s(veh) * (1 + attempt // 4),
                                      lambda m, s=seq: m.seq == s)
                if got is not None:
                    self._note_rtt(veh, time.monotonic() - sent_at)
                    break
            if got is None:
                raise DispatchError(f"vehicle {name}: download: no item {seq} of {count} after {t.retries} resends")
            out.append(item_from_view(got))
        send(veh, "MISSION_ACK", target_system=veh.system_id, target_component=veh.component_id,
             type=mavlink.MAV_MISSION_ACCEPTED, mission_type=0)
        return out

    def verify(self, name: str, items: Sequence[MissionItem]) -> list[MissionItem]:
        """Download and compare with `items` field by field, as the autopilot stores them; returns the read-back."""
        got = self.download(name)
        problems = compare_stored(items, got, self._conn.vehicle(name).flavor)
        if problems:
            raise VerifyError(f"vehicle {name}: read-back differs: " + "; ".join(problems[:5])
                              + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""))
        return got

    def upload_and_verify(self, name: str, mission: VehicleMission | Sequence[MissionItem], attack_fallback: bool = True,
                          keep_clock: bool = False) -> VehicleMission:
        """Upload a mission, read it back and compare; returns the mission as flown (tracked for events).

        With `attack_fallback`, an autopilot that refuses DO_FLIGHTTERMINATION in a mission
        (ArduPilot answers MAV_MISSION_UNSUPPORTED) gets the attack as a loiter over the target at
        attack height instead; the vehicle then counts as expended once it is on that loiter. A
        replanned mission (`keep_clock`) keeps the mission clock of the first.
        """
        veh = self._conn.vehicle(name)
        vm = mission if isinstance(mission, VehicleMission) else bare_mission(name, mission)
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
        veh.track(vm, keep_clock)
        return vm
