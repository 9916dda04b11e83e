"""Channel names and JSON Schemas of an avops MCAP log (avops' own and Foxglove's vendored ones)."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, fields
from functools import lru_cache
from importlib import resources
from typing import Any, Mapping, Sequence

from planner.vocabulary import TASK_LABELS, Task

# Versions the layout below; readers accept files of this version or lower.
FORMAT_VERSION = "1"

# The MCAP metadata record that marks a file as an avops log and carries the run's clock.
RUN_METADATA = "avops.run"
# Keys the recorder itself writes into RUN_METADATA (the caller's metadata is added beside them).
START_UNIX_NS_KEY = "start_unix_ns"
FORMAT_VERSION_KEY = "format_version"

# Header library prefix written by the recorder; an MCAP file without it and without avops
# channels is foreign.
LIBRARY_PREFIX = "avops"

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

PLAN = "/plan"
TABLE = "/table"
TASKS = "/tasks"
ROUTES = "/routes"
LOG = "/log"
VEHICLES_PREFIX = "/vehicles/"


class VehicleTopic(enum.Enum):
    """The per-vehicle channels: /vehicles/<name>/<kind>."""

    FIX = "fix"
    STATE = "state"
    MAVLINK = "mavlink"


# the three tasks' labels in their precedence order, as /tasks and /routes write them (planner.vocabulary.Task)
TASK_ORDER: tuple[str, ...] = TASK_LABELS


class TaskEventKind(enum.Enum):
    """What a /tasks event says about its task."""

    START = "start"  # the vehicle began the task (e.g. reached the task's mission item)
    DONE = "done"  # the task was performed; its executed time is the event's executed_s
    HOLD = "hold"  # the executive held the vehicle so precedence/separation hold
    DROPPED = "dropped"  # the task cannot be done any more (no plan exists for it)


@dataclass(frozen=True)
class TaskEvent:
    """One /tasks event (avops.TaskEvent): a task's start, done, hold or drop, with its plan and what happened.
    Times are mission seconds; where the vehicle was (`lat_deg`, `lon_deg`, `alt_m`) and the task item's acceptance
    (`planned_alt_m` to `model_leg_s`) are a done event's."""

    time_s: float
    event: TaskEventKind
    target: str
    task: Task
    vehicle: str
    planned_time_s: float | None = None
    planned_s: tuple[float, float, float] | None = None
    executed_s: float | None = None
    precedence_ok: bool | None = None
    separation_ok: bool | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    planned_alt_m: float | None = None
    acceptance_radius_m: float | None = None
    alt_tolerance_m: float | None = None
    leg_start_alt_m: float | None = None
    model_leg_s: float | None = None
    note: str | None = None

    def to_json(self) -> dict[str, Any]:
        """Its JSON form: the plan and the judgement always (null when unknown), the rest where known."""
        out: dict[str, Any] = {"time_s": self.time_s, "event": self.event.value, "target": self.target,
                               "task": self.task.label, "vehicle": self.vehicle, "planned_time_s": self.planned_time_s,
                               "planned_s": None if self.planned_s is None else list(self.planned_s),
                               "executed_s": self.executed_s, "precedence_ok": self.precedence_ok,
                               "separation_ok": self.separation_ok}
        out.update((f.name, getattr(self, f.name)) for f in fields(self)[len(out):] if getattr(self, f.name) is not None)
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "TaskEvent":
        """The event a /tasks message holds (its JSON form, as `to_json` writes it)."""
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["event"] = TaskEventKind(values["event"])
        values["task"] = Task.from_label(values["task"])
        if values.get("planned_s") is not None:
            values["planned_s"] = tuple(values["planned_s"])
        return cls(**values)


class Direction(enum.Enum):
    """Direction of a recorded MAVLink message, seen from avops."""

    RX = "rx"  # received from the vehicle
    TX = "tx"  # sent to the vehicle


class LogLevel(enum.IntEnum):
    """foxglove.LogLevel values (the `level` of foxglove.Log)."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


def vehicle_topic(vehicle: str, kind: VehicleTopic) -> str:
    """The topic of one vehicle's channel of `kind`, e.g. /vehicles/uav1/fix."""
    return f"{VEHICLES_PREFIX}{vehicle}/{kind.value}"


def fix_topic(vehicle: str) -> str:
    """The foxglove.LocationFix topic of `vehicle`."""
    return vehicle_topic(vehicle, VehicleTopic.FIX)


def state_topic(vehicle: str) -> str:
    """The avops.VehicleState topic of `vehicle`."""
    return vehicle_topic(vehicle, VehicleTopic.STATE)


def mavlink_topic(vehicle: str) -> str:
    """The avops.Mavlink topic of `vehicle`."""
    return vehicle_topic(vehicle, VehicleTopic.MAVLINK)


@dataclass(frozen=True)
class ParsedTopic:
    """A topic split into its vehicle (None for run-wide channels) and channel kind."""

    vehicle: str | None
    kind: VehicleTopic | None


def parse_topic(topic: str) -> ParsedTopic | None:
    """Split an avops topic; None when `topic` is not one of avops' channels."""
    if topic in _RUN_TOPICS:
        return ParsedTopic(None, None)
    if not topic.startswith(VEHICLES_PREFIX):
        return None
    name, sep, kind = topic[len(VEHICLES_PREFIX):].rpartition("/")
    if not sep or not name:
        return None
    try:
        return ParsedTopic(name, VehicleTopic(kind))
    except ValueError:
        return None


def is_valid_vehicle_name(name: str) -> bool:
    """A vehicle name makes a topic of its own: non-empty, no '/', no whitespace."""
    return bool(name) and "/" not in name and not any(c.isspace() for c in name)


# ---------------------------------------------------------------------------------------------
# JSON Schemas of avops' own channels. Plans and tables are the planner's JSON as it is (their
# exact rules belong to the planner); these schemas pin what the report and plots rely on.

_NUMBER = {"type": "number"}
_TIME_S = {"type": "number", "description": "mission time, seconds from the run's start"}
_TRIANGLE = {
    "type": "array",
    "items": {"type": "number"},
    "minItems": 3,
    "maxItems": 3,
    "description": "fuzzy time [l, m, u]",
}
_PRIMITIVE = {"type": ["number", "string", "boolean", "null"]}

PLAN_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "avops.Plan",
    "description": "A plan (the planner's plan JSON, 1-based numbers) as published at a (re)plan",
    "type": "object",
    "required": ["time_s", "revision", "reason", "clock_s", "vehicle_names", "target_names", "plan"],
    "properties": {
        "time_s": _TIME_S,
        "revision": {"type": "integer", "minimum": 0, "description": "0 for the first plan, +1 per replan"},
        "reason": {"type": "string"},
        "clock_s": {"type": "number", "description": "mission time of the plan's time 0"},
        "vehicle_names": {"type": "array", "items": {"type": "string"}, "description": "name of plan vehicle k at [k-1]"},
        "target_names": {"type": "array", "items": {"type": "string"}, "description": "name of plan target j at [j-1]"},
        "plan": {
            "type": "object",
            "required": ["status", "tasks", "routes"],
            "properties": {
                "status": {"type": "string"},
                "objective": {"type": ["number", "null"]},
                "makespan": {"type": ["number", "null"]},
                "tasks": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["target", "task", "vehicle", "time"],
                        "properties": {
                            "target": {"type": "integer", "minimum": 1},
                            "task": {"enum": list(TASK_ORDER)},
                            "vehicle": {"type": "integer", "minimum": 1},
                            "time": _NUMBER,
                            "time_fuzzy": _TRIANGLE,
                        },
                    },
                },
                "departures": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["vehicle", "delay"],
                        "properties": {"vehicle": {"type": "integer", "minimum": 1}, "delay": _NUMBER},
                    },
                },
                "routes": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["vehicle", "visits", "end"],
                        "properties": {
                            "vehicle": {"type": "integer", "minimum": 1},
                            "visits": {
                                "type": "array",
                                "items": {
                                    "type": "object",
                                    "required": ["target", "task", "time"],
                                    "properties": {
                                        "target": {"type": "integer", "minimum": 1},
                                        "task": {"enum": list(TASK_ORDER)},
                                        "time": _NUMBER,
                                    },
                                },
                            },
                            "end": {"enum": ["attack", "sink"]},
                        },
                    },
                },
                "model": {"type": "object"},
                "solver": {"type": "object"},
            },
        },
    },
}

TABLE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "avops.Table",
    "description": "The flight-time table the plan was made from (the planner's table JSON)",
    "type": "object",
    "required": ["time_s", "table"],
    "properties": {
        "time_s": _TIME_S,
        "table": {
            "type": "object",
            "required": ["targets", "vehicles"],
            "properties": {
                "targets": {"type": "integer", "minimum": 1},
                "vehicles": {"type": "integer", "minimum": 1},
                "separation": {"type": "number", "minimum": 0},
            },
        },
    },
}

_MEASURED = {"type": ["number", "null"], "description": "null when the vehicle reports no finite value"}

VEHICLE_STATE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "avops.VehicleState",
    "description": "One vehicle's state as it reports it; SI units, angles in radians",
    "type": "object",
    "required": ["time_s"],
    "properties": {
        "time_s": _TIME_S,
        "roll_rad": _MEASURED,
        "pitch_rad": _MEASURED,
        "yaw_rad": _MEASURED,
        "airspeed_m_s": _MEASURED,
        "groundspeed_m_s": _MEASURED,
        "climb_m_s": _MEASURED,
        "alt_m": _MEASURED,
        "mode": {"type": ["string", "null"]},
        "armed": {"type": ["boolean", "null"]},
        "mission_item": {"type": ["integer", "null"]},
        "fuel_fraction": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
    },
    "additionalProperties": _PRIMITIVE,
}

MAVLINK_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "avops.Mavlink",
    "description": "One MAVLink message sent to or received from a vehicle: raw bytes and decoded fields",
    "type": "object",
    "required": ["time_s", "direction", "name", "fields", "raw"],
    "properties": {
        "time_s": _TIME_S,
        "direction": {"enum": [d.value for d in Direction]},
        "name": {"type": "string", "description": "MAVLink message name, e.g. GLOBAL_POSITION_INT"},
        "fields": {"type": "object", "description": "decoded fields (bytes as lists of integers, NaN as null)"},
        "raw": {"type": "string", "contentEncoding": "base64", "description": "the message's bytes on the wire"},
    },
}

TASK_EVENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "avops.TaskEvent",
    "description": "A task's start, done, hold or drop, with its plan and what happened",
    "type": "object",
    "required": ["time_s", "event", "target", "task", "vehicle"],
    "properties": {
        "time_s": _TIME_S,
        "event": {"enum": [e.value for e in TaskEventKind]},
        "target": {"type": "string"},
        "task": {"enum": list(TASK_ORDER)},
        "vehicle": {"type": "string"},
        "planned_time_s": {"type": ["number", "null"], "description": "mission time the plan scheduled"},
        "planned_s": {"oneOf": [_TRIANGLE, {"type": "null"}], "description": "the plan's triangle, mission time"},
        "executed_s": {"type": ["number", "null"], "description": "mission time the task was performed"},
        "precedence_ok": {"type": ["boolean", "null"]},
        "separation_ok": {"type": ["boolean", "null"]},
        "lat_deg": {"type": "number", "description": "the vehicle's latitude at the event"},
        "lon_deg": {"type": "number", "description": "the vehicle's longitude at the event"},
        "alt_m": {"type": "number", "description": "the vehicle's altitude (AMSL) at the event: at `done`, the executed altitude"},
        # the task's acceptance, as the mission flew it (done events; absent in logs of format 1 before them)
        "planned_alt_m": {"type": "number", "description": "the task item's altitude, AMSL"},
        "acceptance_radius_m": {"type": "number", "minimum": 0, "description": "horizontal acceptance radius of the task item"},
        "alt_tolerance_m": {"type": "number", "minimum": 0, "description": "vertical tolerance of the task altitude (the scenario's turbulence)"},
        "leg_start_alt_m": {"type": "number", "description": "planned altitude (AMSL) the leg to the task starts from: the vehicle's previous task, else its mission's start"},
        "model_leg_s": {"type": "number", "minimum": 0, "description": "the flight-time model's time for the leg that ends in the task, at cruise"},
        "note": {"type": "string"},
    },
    "additionalProperties": _PRIMITIVE,
}

# Foxglove's published schemas, vendored byte for byte (see logs/schemas/README.md).
LOCATION_FIX = "foxglove.LocationFix"
GEOJSON = "foxglove.GeoJSON"
FOXGLOVE_LOG = "foxglove.Log"
FOXGLOVE_SCHEMAS = (LOCATION_FIX, GEOJSON, FOXGLOVE_LOG)

_OWN_SCHEMAS: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (PLAN_SCHEMA, TABLE_SCHEMA, VEHICLE_STATE_SCHEMA, MAVLINK_SCHEMA, TASK_EVENT_SCHEMA)
}

_RUN_TOPICS: dict[str, str] = {
    PLAN: "avops.Plan",
    TABLE: "avops.Table",
    TASKS: "avops.TaskEvent",
    ROUTES: GEOJSON,
    LOG: FOXGLOVE_LOG,
}
_VEHICLE_SCHEMAS: dict[VehicleTopic, str] = {
    VehicleTopic.FIX: LOCATION_FIX,
    VehicleTopic.STATE: "avops.VehicleState",
    VehicleTopic.MAVLINK: "avops.Mavlink",
}


def schema_name_for(topic: str) -> str:
    """The schema name of an avops topic; KeyError when the topic is not avops'."""
    parsed = parse_topic(topic)
    if parsed is None:
        raise KeyError(topic)
    if parsed.kind is None:
        return _RUN_TOPICS[topic]
    return _VEHICLE_SCHEMAS[parsed.kind]


def schema_names() -> tuple[str, ...]:
    """Every schema name an avops log uses."""
    return tuple(_OWN_SCHEMAS) + FOXGLOVE_SCHEMAS


@lru_cache(maxsize=None)
def schema_bytes(name: str) -> bytes:
    """The schema `name` as written into the MCAP file (vendored files byte for byte)."""
    if name in FOXGLOVE_SCHEMAS:
        return resources.files("logs.schemas").joinpath(f"{name}.json").read_bytes()
    return json.dumps(_OWN_SCHEMAS[name], indent=1).encode("utf-8")


def schema(name: str) -> dict[str, Any]:
    """The schema `name` as a JSON object (a fresh copy)."""
    return json.loads(schema_bytes(name))


# matplotlib's tab10, by sorted vehicle name: the PNGs, the HTML report and the Foxglove layout agree
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def vehicle_colors(names: list[str]) -> dict[str, str]:
    """Each vehicle's colour (hex), in the order given (RunLog.vehicles is sorted)."""
    return {name: TAB10[k % len(TAB10)] for k, name in enumerate(names)}


def routes_geojson(
    tracks: Mapping[str, Sequence[tuple[float, float]]],
    targets: Mapping[str, tuple[float, float]] | None = None,
    colors: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """A GeoJSON FeatureCollection of planned tracks and targets, the form /routes carries.

    `tracks` maps a vehicle name to its planned track as (lat_deg, lon_deg) points;
    `targets` maps a target name to its (lat_deg, lon_deg). GeoJSON orders coordinates
    [lon, lat]; the report reads LineStrings with a `vehicle` property and Points with a
    `target` property. Each feature carries `name` and a Leaflet `style`, which Foxglove's Map
    panel draws: a route dashed in its vehicle's colour (`colors`, default `vehicle_colors` of
    the sorted track names, as the PNGs colour them), a target black.
    """
    colors = dict(colors) if colors is not None else vehicle_colors(sorted(tracks))
    features: list[dict[str, Any]] = []
    for vehicle, points in tracks.items():
        features.append({
            "type": "Feature",
            "properties": {"vehicle": vehicle, "kind": "planned track", "name": f"{vehicle} planned route",
                           "style": {"color": colors.get(vehicle, "#7f7f7f"), "weight": 3, "opacity": 0.9, "dashArray": "8 6"}},
            "geometry": {"type": "LineString", "coordinates": [[lon, lat] for lat, lon in points]},
        })
    for name, (lat, lon) in (targets or {}).items():
        features.append({
            "type": "Feature",
            "properties": {"target": name, "kind": "target", "name": f"target {name}", "style": {"color": "#000000", "weight": 4}},
            "geometry": {"type": "Point", "coordinates": [lon, lat]},
        })
    return {"type": "FeatureCollection", "features": features}
