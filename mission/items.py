"""Mission items as MAVLink stores them (MISSION_ITEM_INT values) and the plan → per-vehicle missions mapping."""

from __future__ import annotations

import enum
import logging
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from dynamics.flight_time import leg_performance
from dynamics.geodesy import GeoPoint
from dynamics.task_geometry import (ACCEPTANCE_RADIUS_M, LegPerformance, PointKind, TaskHeights, Visit, route_points, route_track,
                                    takeoff_alt_m)
from mission.errors import MissionError
from mission.link import MavCmd  # noqa: F401 - the one definition of MAVLink's commands, re-exported
from mission.scenario import Position, Scenario
from planner.plan import FleetPlan, Plan, PlanFormatError, RouteEnd
from planner.vocabulary import Task

log = logging.getLogger(__name__)

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
DEG_E7 = 10_000_000  # MISSION_ITEM_INT carries lat/lon as integers of 1e-7 degree


class MissionInputError(MissionError):
    """Raised when a plan, scenario or mission item value is malformed; names the field (JSON path, 0-based)."""

    exit_code = 2


class MavFrame(enum.IntEnum):
    """The MAV_FRAME values of mission items (MAVLink common.xml)."""

    GLOBAL = 0
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class MissionType(enum.IntEnum):
    """MAV_MISSION_TYPE: which list an item belongs to."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class Flavor(str, enum.Enum):
    """Autopilot conventions a mission follows: ArduPilot (seq 0 is home) or PX4 (no home item)."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class AltFrame(str, enum.Enum):
    """How altitudes are given: metres above mean sea level, or above the home position."""

    AMSL = "amsl"
    RELATIVE = "relative"


class AttackEnd(str, enum.Enum):
    """How an attack ends: flight termination, or (autopilots without one) an endless loiter at attack height."""

    TERMINATE = "terminate"
    LOITER = "loiter"


class RoleKind(str, enum.Enum):
    """What a mission item is for in the avops plan."""

    HOME = "home"
    TAKEOFF = "takeoff"
    DEPARTURE = "departure"
    TURNAROUND = "turnaround"  # the point past the target from which a classifier turns back to attack it
    DETOUR = "detour"  # a waypoint that spends a planned wait flying, on the way to the task after it
    APPROACH = "approach"  # an off-height pass over the target before a loop back to it (a height change)
    LOOP = "loop"  # the far point of a loop back that gives a height change (or a wait) its time
    TASK = "task"
    TERMINATE = "terminate"  # an attacker's end after its attack: flight termination, or an endless loiter over the target
    SINK = "sink"


# commands whose x/y/z are a position (others carry zeros there)
LOCATION_COMMANDS = frozenset(
    {
        MavCmd.NAV_WAYPOINT,
        MavCmd.NAV_LOITER_UNLIM,
        MavCmd.NAV_LOITER_TURNS,
        MavCmd.NAV_LOITER_TIME,
        MavCmd.NAV_LAND,
        MavCmd.NAV_TAKEOFF,
    }
)


def float32(value: float) -> float:
    """The nearest float32 to `value`, as a Python float (NaN stays NaN)."""
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


def same_float32(a: float, b: float) -> bool:
    """True when two float32 values are identical (NaN equals NaN, as bits of a mission file would)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: params and z are float32, x/y are int32 (1e-7 deg for positions)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MissionType.MISSION

    def __post_init__(self) -> None:
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise MissionInputError(f"mission item {self.seq}: {name}: expected an integer, found {value!r}")
            object.__setattr__(self, name, int(value))
        if not 0 <= self.seq <= 65535:
            raise MissionInputError(f"mission item: seq: expected 0..65535, found {self.seq}")
        for name in ("frame", "current", "autocontinue", "mission_type"):
            if not 0 <= getattr(self, name) <= 255:
                raise MissionInputError(f"mission item {self.seq}: {name}: expected 0..255, found {getattr(self, name)}")
        if not 0 <= self.command <= 65535:
            raise MissionInputError(f"mission item {self.seq}: command: expected 0..65535, found {self.command}")
        for name in ("x", "y"):
            if not INT32_MIN <= getattr(self, name) <= INT32_MAX:
                raise MissionInputError(f"mission item {self.seq}: {name}: expected an int32, found {getattr(self, name)}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise MissionInputError(f"mission item {self.seq}: {name}: expected a number, found {value!r}")
            if math.isinf(value):
                raise MissionInputError(f"mission item {self.seq}: {name}: expected a finite float32 or NaN, found {value!r}")
            try:
                object.__setattr__(self, name, float32(value))
            except OverflowError as exc:
                raise MissionInputError(f"mission item {self.seq}: {name}: expected a float32, found {value!r}") from exc

    @property
    def lat_deg(self) -> float:
        """Latitude in degrees (x of a positional command)."""
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        """Longitude in degrees (y of a positional command)."""
        return self.y / DEG_E7

    def params(self) -> tuple[float, float, float, float]:
        """(param1, param2, param3, param4)."""
        return (self.param1, self.param2, self.param3, self.param4)

    def identical(self, other: MissionItem) -> bool:
        """Bit-exact equality (NaN params equal each other), as a file round trip must give."""
        ints = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type")
        floats = ("param1", "param2", "param3", "param4", "z")
        return all(getattr(self, n) == getattr(other, n) for n in ints) and all(
            same_float32(getattr(self, n), getattr(other, n)) for n in floats
        )

    def to_dict(self) -> dict[str, Any]:
        """The item as a JSON-ready dict (NaN params as null, as QGroundControl writes them)."""
        out: dict[str, Any] = {}
        for name in ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z", "mission_type"):
            value = getattr(self, name)
            out[name] = None if isinstance(value, float) and math.isnan(value) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "item") -> MissionItem:
        """Build an item from `to_dict` output; `where` names the input in error messages."""
        if not isinstance(data, Mapping):
            raise MissionInputError(f"{where}: expected an object, found {type(data).__name__}")
        known = {"seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z", "mission_type"}
        unknown = set(data) - known
        if unknown:
            raise MissionInputError(f"{where}: unknown keys {sorted(unknown)}")
        for name in ("seq", "frame", "command"):
            if name not in data:
                raise MissionInputError(f"{where}.{name}: missing")
        kwargs = {}
        for name, value in data.items():
            if name.startswith("param") or name == "z":
                kwargs[name] = math.nan if value is None else value
            else:
                kwargs[name] = value
        try:
            return cls(**kwargs)
        except MissionError as exc:
            raise MissionInputError(f"{where}: {exc}") from exc


@dataclass(frozen=True)
class ItemRole:
    """What one mission item does in the plan: its kind, the target and task it leads to, when the plan has it
    there (`planned_time_s`: a task's plan time, else the model's) and when the model flies it there at
    cruise (`flown_time_s`), both in seconds from the mission's start."""

    kind: RoleKind
    target: str | None = None
    task: Task | None = None
    planned_time_s: float | None = None
    flown_time_s: float | None = None
    model_leg_s: float | None = None  # a task's: the model's time for the leg that ends in it, at cruise


@dataclass(frozen=True)
class VehicleMission:
    """One vehicle's mission: its items (seq 0..n-1), the role of each, and how it ends."""

    vehicle: str
    items: tuple[MissionItem, ...]
    roles: tuple[ItemRole, ...]
    end: str  # "attack" (expended) or "sink"
    on_ground: bool = False
    attack_end: AttackEnd = AttackEnd.TERMINATE
    home_alt_m: float = 0.0
    # the ground track the model flies through the items (lat_deg, lon_deg): what a map draws as planned
    track: tuple[tuple[float, float], ...] = ()

    def task_seqs(self) -> dict[int, ItemRole]:
        """Seq → role of the items that complete a task (the pass or the attack descent)."""
        return {i: r for i, r in enumerate(self.roles) if r.kind is RoleKind.TASK}


@dataclass(frozen=True)
class MissionOptions:
    """Choices of the plan → mission mapping (units in names; defaults fit small fixed-wing aircraft)."""

    frame: AltFrame = AltFrame.AMSL
    flavor: Flavor = Flavor.ARDUPILOT
    on_ground: bool = False
    attack_end: AttackEnd = AttackEnd.TERMINATE
    acceptance_radius_m: float = 50.0
    # 0: the autopilot's own loiter radius (WP_LOITER_RAD), which suits its aircraft
    loiter_radius_m: float = 0.0
    takeoff_pitch_deg: float = 15.0
    # height above home the takeoff climbs to at least; None: the scenario's [tasks] takeoff_agl_m (default 100)
    takeoff_agl_m: float | None = None
    # per vehicle name: its own loiter radius (its aircraft's), else loiter_radius_m
    vehicle_loiter_radius_m: Mapping[str, float] = field(default_factory=dict)
    # per vehicle name: AMSL altitude of its home (relative frame); default its scenario position's altitude
    home_alt_m: Mapping[str, float] = field(default_factory=dict)
    # the forecast wind the paths are planned in; None: the scenario's [environment]
    wind_speed_m_s: float | None = None
    wind_from_deg: float | None = None
    # per vehicle name: the performance its paths are planned with; default its aircraft's (dynamics)
    performance: Mapping[str, LegPerformance] = field(default_factory=dict)
    # mission time at which the missions start (a replanned mission: the replanning clock)
    start_time_s: float = 0.0


# the role of each waypoint kind of the flight geometry that is not the task itself
_POINT_ROLES = {PointKind.DETOUR: RoleKind.DETOUR, PointKind.APPROACH: RoleKind.APPROACH, PointKind.LOOP: RoleKind.LOOP}


@dataclass(frozen=True)
class _Place:
    lat_deg: float
    lon_deg: float
    alt_m: float


def _place(position: Position) -> _Place:
    return _Place(position.lat_deg, position.lon_deg, position.alt_m)


def deg_to_e7(value_deg: float) -> int:
    """Degrees → the int32 of 1e-7 degree that MISSION_ITEM_INT carries (rounded to nearest)."""
    return int(round(value_deg * DEG_E7))


def location_item(seq: int, point: GeoPoint, command: MavCmd = MavCmd.NAV_WAYPOINT, frame: MavFrame = MavFrame.GLOBAL_INT,
                  **params: float) -> MissionItem:
    """A mission item at `point` (its alt_m read in `frame`); a waypoint is passed at avops's acceptance radius (param2)
    unless `params` say otherwise, as build_missions' waypoints are."""
    if command == MavCmd.NAV_WAYPOINT:
        params.setdefault("param2", ACCEPTANCE_RADIUS_M)
    return MissionItem(seq=seq, frame=frame, command=command, x=deg_to_e7(point.lat_deg), y=deg_to_e7(point.lon_deg),
                       z=point.alt_m, **params)


def read_fleet_plan(data: object, source: str, scenario: Scenario) -> FleetPlan:
    """A plan file's JSON (`avops plan --out`) as the fleet of `scenario` flies it: the names its meta gives, else
    the scenario's vehicles and targets in order; PlanFormatError (exit 2) names what is malformed."""
    if not isinstance(data, Mapping):
        raise PlanFormatError(f"{source}: expected a plan object (avops plan --out), found {type(data).__name__}")
    return FleetPlan.of(Plan.from_dict(dict(data), source), [v.name for v in scenario.vehicles],
                        [t.name for t in scenario.targets])


def build_missions(plan: FleetPlan, scenario: Scenario, options: MissionOptions | None = None) -> dict[str, VehicleMission]:
    """A fleet plan + scenario → one VehicleMission per scenario vehicle, in scenario order.

    Each route is flown as `dynamics.task_geometry.route_points` has it (the one flight geometry:
    task altitudes, approach passes and loops for height changes, turnarounds, detours that spend
    the plan's waits), from the vehicle's scenario position and heading in the forecast wind; every
    waypoint carries the acceptance radius, and its role the model's time at acceptance (a task's:
    the plan's time). The sink loiter is at `TaskHeights.sink_alt_m`. With `frame=relative` every
    altitude is relative to the vehicle's home (`options.home_alt_m`, default its scenario position
    altitude).
    """
    opts = options or MissionOptions()
    vehicles, targets = scenario.vehicles, scenario.targets
    vnames, tnames = [v.name for v in vehicles], [t.name for t in targets]
    for key, names, known in (("vehicles", plan.vehicle_names, vnames), ("targets", plan.target_names, tnames)):
        unknown = [n for n in names if n not in known]
        if unknown:
            raise MissionInputError(f"plan: meta.{key}: {unknown} not in the scenario (has {known})")
    tasks_cfg, env = scenario.tasks, scenario.environment
    heights = TaskHeights.of(tasks_cfg, slots=len(vehicles))
    wind = (env.wind_speed_m_s if opts.wind_speed_m_s is None else opts.wind_speed_m_s,
            env.wind_from_deg if opts.wind_from_deg is None else opts.wind_from_deg)
    # the airspeed each aircraft makes good in the scenario's turbulence times its paths (dynamics.flight_time)
    turbulence = env.turbulence.value
    sink = _place(tasks_cfg.sink) if tasks_cfg.sink is not None else None

    out: dict[str, VehicleMission] = {}
    for k, (vehicle, vname) in enumerate(zip(vehicles, vnames), start=1):
        src = _place(vehicle.position)
        route = plan.route(vname)
        index = None if route is None else plan.plan.routes.index(route)
        slot = k if (given := plan.altitude_slot(vname)) is None else given
        home_alt = float(opts.home_alt_m.get(vname, src.alt_m))

        def alt(amsl_m: float) -> float:
            return amsl_m - home_alt if opts.frame is AltFrame.RELATIVE else amsl_m

        frame = MavFrame.GLOBAL_RELATIVE_ALT_INT if opts.frame is AltFrame.RELATIVE else MavFrame.GLOBAL_INT
        items: list[dict[str, Any]] = []
        roles: list[ItemRole] = []

        def add(role: ItemRole, command: MavCmd, place: _Place | None = None, amsl_m: float = 0.0, **params: float) -> None:
            item: dict[str, Any] = {"frame": frame, "command": command, **params}
            if place is not None:
                item.update(x=deg_to_e7(place.lat_deg), y=deg_to_e7(place.lon_deg), z=alt(amsl_m))
            elif command not in LOCATION_COMMANDS:
                item["frame"] = MavFrame.MISSION
            items.append(item)
            roles.append(role)

        if opts.flavor is Flavor.ARDUPILOT:
            # ArduPilot keeps home in seq 0 (AMSL, rewritten by the autopilot); we send the vehicle's start
            items.append({"frame": MavFrame.GLOBAL_INT, "command": MavCmd.NAV_WAYPOINT, "x": deg_to_e7(src.lat_deg), "y": deg_to_e7(src.lon_deg), "z": home_alt})
            roles.append(ItemRole(RoleKind.HOME))
        # a vehicle the scenario puts on the ground (its position is its home) always takes off, and its
        # mission, like the table's source row, starts where the takeoff ends: over home, at the takeoff altitude
        home_start = vehicle.on_ground
        on_ground = opts.on_ground or home_start
        takeoff_agl = tasks_cfg.takeoff_agl_m if opts.takeoff_agl_m is None else opts.takeoff_agl_m
        if home_start:
            src = _Place(src.lat_deg, src.lon_deg, takeoff_alt_m(home_alt, takeoff_agl, home_alt))
        takeoff_seq = len(items) if on_ground else None
        if on_ground:
            add(ItemRole(RoleKind.TAKEOFF), MavCmd.NAV_TAKEOFF, src, src.alt_m, param1=opts.takeoff_pitch_deg)
        loiter_radius_m = float(opts.vehicle_loiter_radius_m.get(vname, opts.loiter_radius_m))
        visits = route.visits if route is not None else ()
        expended = False
        flown: list[Visit] = []
        for n, visit in enumerate(visits):
            if expended:
                raise MissionInputError(f"plan: routes[{index}].visits[{n}]: a visit after the attack that expended {vname}")
            ti = tnames.index(plan.target_names[visit.target])
            tpos = _place(targets[ti].position)
            ground = GeoPoint(tpos.lat_deg, tpos.lon_deg, tpos.alt_m)
            flown.append(Visit(ground, visit.task, heights.alt_m(ground, visit.task, slot),
                               None if math.isnan(visit.time) else visit.time))
            expended = visit.task is Task.ATTACK
        perf = opts.performance.get(vname) or leg_performance(vehicle.aircraft, turbulence)
        heading = vehicle.heading_deg
        origin = GeoPoint(src.lat_deg, src.lon_deg, src.alt_m)
        points = route_points(origin, heading, flown, perf, *wind, opts.start_time_s) if flown else []
        track = tuple((g.lat_deg, g.lon_deg) for g in route_track(origin, heading, flown, perf, *wind)) if flown else ()
        names = [plan.target_names[v.target] for v in visits]
        for pt in points:
            tname, v = names[pt.visit], flown[pt.visit]
            place = _Place(pt.position.lat_deg, pt.position.lon_deg, pt.position.alt_m)
            if pt.kind is PointKind.TASK:
                role = ItemRole(RoleKind.TASK, target=tname, task=v.task,
                                planned_time_s=v.planned_time_s if v.planned_time_s is not None else pt.time_s,
                                flown_time_s=pt.time_s, model_leg_s=pt.time_s - pt.leg_start_s)
                add(role, MavCmd.NAV_WAYPOINT, place, place.alt_m, param2=ACCEPTANCE_RADIUS_M)
                if v.task is Task.ATTACK and opts.attack_end is AttackEnd.LOITER:
                    add(ItemRole(RoleKind.TERMINATE, target=tname), MavCmd.NAV_LOITER_UNLIM, place, place.alt_m,
                        param3=loiter_radius_m)
                elif v.task is Task.ATTACK:
                    add(ItemRole(RoleKind.TERMINATE, target=tname), MavCmd.DO_FLIGHTTERMINATION, param1=1.0)
                continue
            kind = RoleKind.TURNAROUND if pt.turnaround else _POINT_ROLES[pt.kind]
            add(ItemRole(kind, target=tname, task=v.task, planned_time_s=pt.time_s, flown_time_s=pt.time_s),
                MavCmd.NAV_WAYPOINT, place,
                place.alt_m, param2=ACCEPTANCE_RADIUS_M)
        if route is not None and (route.end is RouteEnd.ATTACK) != expended:
            raise MissionInputError(f"plan: routes[{index}].end: says {route.end.value!r} but the visits "
                                    f"{'end' if expended else 'do not end'} in an attack")
        if not expended:
            # without a sink in the scenario a vehicle with nothing left to do loiters over its source
            end_place = sink if sink is not None else src
            add(ItemRole(RoleKind.SINK), MavCmd.NAV_LOITER_UNLIM, end_place, heights.sink_alt_m(end_place.alt_m, slot),
                param3=loiter_radius_m)
        if takeoff_seq is not None:
            # the takeoff climbs to where the mission goes on: its first location item (AMSL), at least takeoff_agl_m up
            first_m = next(it["z"] + (home_alt if opts.frame is AltFrame.RELATIVE else 0.0)
                           for it in items[takeoff_seq + 1:] if it["command"] in LOCATION_COMMANDS)
            items[takeoff_seq]["z"] = alt(takeoff_alt_m(home_alt, takeoff_agl, first_m))
        built = tuple(MissionItem(seq=s, **it) for s, it in enumerate(items))
        out[vname] = VehicleMission(
            vehicle=vname,
            items=built,
            roles=tuple(roles),
            end="attack" if expended else "sink",
            on_ground=on_ground,
            attack_end=opts.attack_end,
            home_alt_m=home_alt,
            track=track,
        )
    return out


def with_attack_end(mission: VehicleMission, attack_end: AttackEnd, loiter_radius_m: float = 0.0) -> VehicleMission:
    """The same mission with its attack ending the other way (termination ↔ loiter over the target): the attack's
    waypoint stays, the item after it changes."""
    if mission.end != "attack" or mission.attack_end is attack_end:
        return replace(mission, attack_end=attack_end)
    last = max(i for i, r in enumerate(mission.roles) if r.kind is RoleKind.TASK)
    wp = mission.items[last]
    if attack_end is AttackEnd.LOITER:
        end = replace(wp, seq=last + 1, command=MavCmd.NAV_LOITER_UNLIM, param2=0.0, param3=loiter_radius_m)
    else:
        end = MissionItem(seq=last + 1, frame=MavFrame.MISSION, command=MavCmd.DO_FLIGHTTERMINATION, param1=1.0)
    items = [*mission.items[: last + 1], end]
    roles = [*mission.roles[: last + 1], ItemRole(RoleKind.TERMINATE, target=mission.roles[last].target)]
    return replace(mission, items=tuple(items), roles=tuple(roles), attack_end=attack_end)


# ---- what an ArduPilot autopilot keeps of each command (AP_Mission::mavlink_int_to_mission_cmd) ----

def _trunc_u8(value: float) -> int:
    return max(0, min(255, int(abs(value)) if not math.isnan(value) else 0))


def _trunc_u16(value: float) -> int:
    return max(0, min(65535, int(value))) if not math.isnan(value) and value > 0 else 0


def stored_form(item: MissionItem) -> tuple[Any, ...]:
    """The fields of `item` an ArduPilot autopilot stores, quantised as it stores them.

    AP_Mission packs each command into 15 bytes: for ArduPlane, NAV_WAYPOINT keeps acceptance
    radius and pass-by distance as bytes (hold time and yaw are dropped), loiters keep radius or
    time as integers and the direction as a sign, altitude in whole centimetres, frames lose the
    _INT distinction. Comparing these tuples compares what an autopilot can give back; an
    autopilot that stores everything exactly (avops vehicle) compares equal as well.
    """
    cmd = item.command
    if cmd == MavCmd.NAV_WAYPOINT:
        params: tuple[Any, ...] = (_trunc_u8(item.param2), _trunc_u8(item.param3))
    elif cmd == MavCmd.NAV_LOITER_UNLIM:
        params = (_trunc_u16(abs(item.param3)), item.param3 < 0)
    elif cmd == MavCmd.NAV_LOITER_TURNS:
        radius = abs(item.param3)
        # radii above 255 m are stored in units of 10 m
        radius_q = int(radius) if radius <= 255 else int(radius / 10) * 10
        params = (_trunc_u8(item.param1), radius_q, item.param3 < 0, item.param4 > 0)
    elif cmd == MavCmd.NAV_LOITER_TIME:
        params = (_trunc_u16(item.param1), item.param3 < 0, item.param4 > 0)
    elif cmd == MavCmd.NAV_TAKEOFF:
        params = (_trunc_u16(item.param1),)
    elif cmd == MavCmd.DO_CHANGE_SPEED:
        params = (_trunc_u8(item.param1), item.param2, item.param3)
    elif cmd == MavCmd.DO_JUMP:
        params = (_trunc_u16(item.param1), int(item.param2))
    else:
        params = tuple(None if math.isnan(p) else p for p in item.params())
    if cmd in LOCATION_COMMANDS:
        relative = item.frame in (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)
        terrain = item.frame in (MavFrame.GLOBAL_TERRAIN_ALT, MavFrame.GLOBAL_TERRAIN_ALT_INT)
        where: tuple[Any, ...] = (relative, terrain, item.x, item.y)
    else:
        where = ()
    return (item.seq, cmd, params, where)


def stored_alt_matches(sent: MissionItem, got: MissionItem) -> bool:
    """Altitudes agree within what AP_Mission keeps (int32 centimetres, computed in float32)."""
    if sent.command not in LOCATION_COMMANDS:
        return True
    return abs(sent.z - got.z) <= 0.0105


def compare_stored(sent: Sequence[MissionItem], got: Sequence[MissionItem], flavor: Flavor = Flavor.ARDUPILOT) -> list[str]:
    """Differences between an uploaded mission and its read-back, field by field, as text (empty: equal).

    Item 0 of an ArduPilot mission is home, rewritten by the autopilot: only its command is compared.
    """
    problems: list[str] = []
    if len(sent) != len(got):
        problems.append(f"count: sent {len(sent)} items, read back {len(got)}")
    for a, b in zip(sent, got):
        if flavor is Flavor.ARDUPILOT and a.seq == 0:
            if b.command != MavCmd.NAV_WAYPOINT:
                problems.append(f"item 0 (home): command: expected {int(MavCmd.NAV_WAYPOINT)}, found {b.command}")
            continue
        sa, sb = stored_form(a), stored_form(b)
        if sa != sb:
            problems.append(f"item {a.seq}: sent {_describe(a)}, read back {_describe(b)}")
        elif not stored_alt_matches(a, b):
            problems.append(f"item {a.seq}: z: sent {a.z}, read back {b.z}")
    return problems


def _describe(item: MissionItem) -> str:
    try:
        name = MavCmd(item.command).name
    except ValueError:
        name = str(item.command)
    return f"{name} frame {item.frame} params {item.params()} x {item.x} y {item.y} z {item.z}"
