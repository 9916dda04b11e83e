"""Pins the ground side's capabilities one by one, without a vehicle: modes per flavour, message decoding, task-event inference, import order."""

from __future__ import annotations

import ast
import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from mission import link as mavlink
from mission.ground.errors import DispatchError
from mission.ground.events import EventKind, EventStream, Progress, VehicleEvent
from mission.ground.mission_client import bare_mission
from mission.ground.modes import auto_mode_params, mode_name, mode_request
from mission.ground.state import GroundVehicle
from mission.ground.telemetry import TelemetryDecoder
from mission.items import Flavor, ItemRole, MavCmd, MavFrame, MissionItem, RoleKind
from planner.vocabulary import Task

ROOT = Path(__file__).resolve().parents[1]
GCS = 255
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)  # main mode AUTO (4), sub mode MISSION (4)


def test_ardupilot_modes_are_arduplane_numbers() -> None:
    """LOITER is DO_SET_MODE (custom mode enabled, 12) and shown by custom_mode 12 exactly; AUTO selects 10."""
    loiter = mode_request(Flavor.ARDUPILOT, "uav1", "loiter")
    assert loiter.params == (1.0, 12.0) and (loiter.shown(12), loiter.shown(10), loiter.shown(12 | 1 << 16)) == (True, False, False)
    assert mode_request(Flavor.ARDUPILOT, "uav1", 10).params == (1.0, 10.0)
    assert auto_mode_params(Flavor.ARDUPILOT) == (1.0, 10.0, 0.0)
    assert (mode_name(Flavor.ARDUPILOT, 10), mode_name(Flavor.ARDUPILOT, 12)) == ("AUTO", "LOITER")


def test_px4_modes_are_main_and_sub_modes() -> None:
    """PX4's AUTO is main 4 sub 4, shown whatever the low 16 bits of custom_mode; a number selects its own bits."""
    auto = mode_request(Flavor.PX4, "uav1", "AUTO")
    assert auto.params == (1.0, 4.0, 4.0) and auto_mode_params(Flavor.PX4) == (1.0, 4.0, 4.0)
    assert (auto.shown(PX4_AUTO_MISSION | 0x1234), auto.shown((4 << 16) | (3 << 24))) == (True, False)
    assert mode_request(Flavor.PX4, "uav1", (1 << 16)).params == (1.0, 1.0, 0.0)
    assert mode_name(Flavor.PX4, PX4_AUTO_MISSION) == "PX4(4,4)"


@pytest.mark.parametrize("flavor, listed", [
    (Flavor.PX4, "['AUTO', 'LOITER', 'MANUAL', 'MISSION', 'RTL']"),
    (Flavor.ARDUPILOT, "['MANUAL', 'CIRCLE', 'STABILIZE'"),
])
def test_an_unknown_mode_names_vehicle_and_choices(flavor: Flavor, listed: str) -> None:
    """A mode the flavour lacks: DispatchError naming the vehicle, the modes it has, and what was asked."""
    with pytest.raises(DispatchError, match=re.escape(f"vehicle uav3: mode: expected one of {listed}")) as caught:
        mode_request(flavor, "uav3", "glide")
    assert str(caught.value).endswith("found 'glide'")


def _msg(mtype: str, src: int = 7, comp: int = 1, **fields: Any) -> mavlink.Message:
    """A MAVLink message as the decoder receives it: encoded to MAVLink 2 bytes by system `src`, component `comp`,
    and parsed back by pymavlink."""
    (msg,) = mavlink.decode_packets(mavlink.Encoder(src, comp).encode(mavlink.message(mtype, **fields)))
    return msg


def _heartbeat(src: int = 7, **fields: Any) -> mavlink.Message:
    values = {"type": 1, "autopilot": 3, "base_mode": 0, "custom_mode": 0, "system_status": 4} | fields
    return _msg("HEARTBEAT", src=src, **values)


def _decoder() -> tuple[TelemetryDecoder, GroundVehicle, list[VehicleEvent]]:
    stream = EventStream()
    events: list[VehicleEvent] = []
    stream.subscribe(events.append)
    veh = GroundVehicle("uav1", link=None, flavor=Flavor.ARDUPILOT)  # type: ignore[arg-type]  # the decoder never sends
    return TelemetryDecoder(stream, Progress(stream), GCS), veh, events


def test_the_first_autopilot_heartbeat_sets_the_ids_and_its_changes_are_events() -> None:
    """A GCS's heartbeat is not the vehicle; the autopilot's gives system and component, arming and mode events."""
    decode, veh, events = _decoder()
    decode(veh, _heartbeat(src=200, type=6))  # another ground station
    assert (veh.system_id, events) == (0, [])
    decode(veh, _heartbeat(src=7, comp=1, base_mode=128, custom_mode=10))
    decode(veh, _heartbeat(src=9, base_mode=0, custom_mode=12))  # another system on the same link: ignored
    assert (veh.system_id, veh.component_id, veh.armed, veh.mode) == (7, 1, True, 10)
    assert [(e.kind, e.text) for e in events] == [(EventKind.ARMED, ""), (EventKind.MODE, "AUTO")]


def test_position_and_protocol_messages_are_read_into_the_vehicle() -> None:
    """GLOBAL_POSITION_INT in 1e-7 degree, mm and cm/s becomes degrees, metres and (east, north) m/s; protocol
    answers addressed to us (or to all) go to the inbox, others' are dropped; other systems' positions are not ours."""
    decode, veh, _ = _decoder()
    decode(veh, _heartbeat())
    position = {"time_boot_ms": 12_500, "lat": 470_000_000, "lon": 80_000_000, "alt": 612_300, "relative_alt": 112_300,
                "vx": 300, "vy": -400, "vz": 250, "hdg": 9_000}
    decode(veh, _msg("GLOBAL_POSITION_INT", src=8, **position))
    assert veh.time_boot_ms is None
    decode(veh, _msg("GLOBAL_POSITION_INT", **position))
    assert (veh.lat_deg, veh.lon_deg, veh.alt_m, veh.relative_alt_m, veh.heading_deg) == (47.0, 8.0, 612.3, 112.3, 90.0)
    assert (veh.ground_velocity_m_s, veh.groundspeed_m_s, veh.vehicle_time_s()) == ((-4.0, 3.0), 5.0, 12.5)
    assert veh.climb_m_s == -2.5 and veh.state().climb_m_s == -2.5  # vz is down
    for k, target in enumerate((GCS, 0, 200)):
        decode(veh, _msg("COMMAND_ACK", command=176, result=k, target_system=target))
    assert list(veh.proto) == [mavlink.CommandAckView(176, 0), mavlink.CommandAckView(176, 1)]  # typed, as waits read them


def _item(seq: int, command: int, lat_deg: float = 47.0, lon_deg: float = 8.0, z: float = 600.0) -> MissionItem:
    return MissionItem(seq=seq, frame=MavFrame.GLOBAL_INT, command=command, x=round(lat_deg * 1e7), y=round(lon_deg * 1e7), z=z)


def _started(items: list[MissionItem]) -> tuple[Progress, GroundVehicle, list[VehicleEvent]]:
    stream = EventStream()
    events: list[VehicleEvent] = []
    stream.subscribe(events.append)
    veh = GroundVehicle("uav1", link=None, flavor=Flavor.ARDUPILOT)  # type: ignore[arg-type]
    veh.track(bare_mission("uav1", items), keep_clock=False)
    veh.started, veh.time_boot_ms = True, 10_000
    return Progress(stream), veh, events


def test_items_skipped_over_are_passed_in_order_and_the_sink_ends_on_its_circle() -> None:
    """The current item moving from 1 to 3 passes 0-2 (the takeoff starts the mission clock, the waypoint is a task
    done); on the sink's circle, at its height, the vehicle has arrived and is in the sink, once."""
    progress, veh, events = _started([_item(0, MavCmd.NAV_WAYPOINT), _item(1, MavCmd.NAV_TAKEOFF),
                                      _item(2, MavCmd.NAV_WAYPOINT, lon_deg=8.01), _item(3, MavCmd.NAV_LOITER_UNLIM, lat_deg=47.01)])
    assert [r.kind for r in veh.mission.roles] == [RoleKind.HOME, RoleKind.TAKEOFF, RoleKind.TASK, RoleKind.SINK]
    progress.on_current(veh, 1)
    progress.on_current(veh, 3)
    veh.time_boot_ms, veh.lat_deg, veh.lon_deg, veh.alt_m = 25_000, 47.0105, 8.0, 603.0  # 56 m from the centre
    progress.check_arrival(veh)
    progress.check_arrival(veh)
    assert [(e.kind, e.seq, e.time_s) for e in events] == [
        (EventKind.ITEM_CURRENT, 1, None), (EventKind.ITEM_CURRENT, 3, None),
        (EventKind.ITEM_PASSED, 0, None), (EventKind.ITEM_PASSED, 1, None), (EventKind.CLOCK_START, 1, 0.0),
        (EventKind.ITEM_PASSED, 2, 0.0), (EventKind.TASK_DONE, 2, 0.0),
        (EventKind.ARRIVED, 3, 15.0), (EventKind.ITEM_PASSED, 3, 15.0), (EventKind.IN_SINK, None, 15.0)]
    assert (veh.end, veh.passed) == ("sink", {0, 1, 2, 3})


def test_an_attack_is_done_at_its_waypoint_and_the_loiter_after_it_expends_the_vehicle() -> None:
    """Without flight termination the attack is its waypoint over the target, done when passed as every task, and the
    endless loiter after it (role terminate) ends the mission: on its 80 m circle at attack height the vehicle is
    expended, not before (140 m out is beyond the band of 1.25 r + 25 m)."""
    progress, veh, events = _started([_item(0, MavCmd.NAV_WAYPOINT), _item(1, MavCmd.NAV_TAKEOFF),
                                      _item(2, MavCmd.NAV_WAYPOINT), _item(3, MavCmd.NAV_LOITER_UNLIM)])
    attack = ItemRole(RoleKind.TASK, target="t1", task=Task.ATTACK, planned_time_s=7.0)
    roles = (*veh.mission.roles[:2], attack, ItemRole(RoleKind.TERMINATE, target="t1"))
    veh.track(replace(veh.mission, roles=roles, end="attack"), keep_clock=False)
    veh.started = True
    veh.loiter_radius_m = 80.0  # the loiter's own radius is 0: the vehicle's WP_LOITER_RAD
    progress.on_current(veh, 1)
    progress.on_current(veh, 2)  # the takeoff passed: the mission clock starts (time_boot_ms 10 000)
    del events[:]
    veh.time_boot_ms = 17_000
    progress.on_reached(veh, 2)
    assert [(e.kind, e.seq, e.time_s) for e in events] == [(EventKind.ITEM_PASSED, 2, 7.0), (EventKind.TASK_DONE, 2, 7.0)]
    progress.on_current(veh, 3)
    del events[:]
    m_per_deg = 111_195.0 * math.cos(math.radians(47.0))
    for t_ms, west_m in ((18_000, 140.0), (19_000, 100.0)):
        veh.time_boot_ms, veh.lat_deg, veh.lon_deg, veh.alt_m = t_ms, 47.0, 8.0 - west_m / m_per_deg, 600.0
        progress.check_arrival(veh)
    assert [(e.kind, e.seq, e.time_s) for e in events] == [
        (EventKind.ARRIVED, 3, 9.0), (EventKind.ITEM_PASSED, 3, 9.0), (EventKind.EXPENDED, None, 9.0)]
    assert veh.end == "expended"


def test_a_loiter_off_its_height_or_circle_is_not_arrived_and_termination_expends() -> None:
    """Beside the circle (160 m from the centre of a 60 m circle) or 40 m above it, no arrival; a flight termination passes everything up
    to the mission's terminate item and the vehicle is expended."""
    progress, veh, events = _started([_item(0, MavCmd.NAV_WAYPOINT), _item(1, MavCmd.NAV_LOITER_UNLIM),
                                      _item(2, MavCmd.DO_FLIGHTTERMINATION)])
    veh.current_seq = 1
    for lat_deg, alt_m in ((47.0 + 160.0 / 111_195.0, 600.0), (47.0, 640.0)):
        veh.lat_deg, veh.lon_deg, veh.alt_m = lat_deg, 8.0, alt_m
        progress.check_arrival(veh)
    assert events == [] and veh.arrived == set()
    progress.on_terminated(veh)
    assert [(e.kind, e.seq) for e in events] == [
        (EventKind.ITEM_PASSED, 0), (EventKind.ITEM_PASSED, 1), (EventKind.TASK_DONE, 1), (EventKind.ITEM_PASSED, 2),
        (EventKind.EXPENDED, None)]
    assert veh.end == "expended"


# the capabilities in the order they may import each other: each only those before it, none the facade
GROUND_ORDER = ("errors", "modes", "state", "events", "connections", "telemetry", "mission_client", "commands")


def _own_imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mission"):
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("mission"))
    return out


def test_the_capabilities_import_one_way_and_only_the_facade_sees_them_all() -> None:
    """mission/ground/ modules import only the capabilities before them (and never mission.dispatch, the executive
    or the runner); the executive reaches the ground side only through the facade."""
    assert sorted(p.stem for p in (ROOT / "mission" / "ground").glob("*.py")) == sorted(GROUND_ORDER + ("__init__",))
    bad = []
    for k, stem in enumerate(GROUND_ORDER):
        for module in _own_imports(ROOT / "mission" / "ground" / f"{stem}.py"):
            if module.startswith("mission.ground.") and module.split(".")[2] not in GROUND_ORDER[:k]:
                bad.append(f"{stem} imports {module}")
            if module in ("mission.dispatch", "mission.executive", "mission.run"):
                bad.append(f"{stem} imports {module}")
    bad += [f"executive imports {m}" for m in _own_imports(ROOT / "mission" / "executive.py") if m.startswith("mission.ground")]
    assert bad == []
