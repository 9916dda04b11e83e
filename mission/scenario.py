"""The scenario file: pydantic models of the TOML that every avops command reads, its loader and its writer.

Usage::

    from mission.scenario import load_scenario, scenario_to_toml
    sc = load_scenario("examples/paper.toml")        # ScenarioError (exit code 2) names file and field
    sc.vehicles[0].position.lat_deg, sc.environment.method, sc.tasks.altitude_step_m
    text = scenario_to_toml(sc)                       # load(dump(sc)) == sc

Field paths in errors are JSON paths with 0-based indices (`vehicles[1].position.lat_deg`), as
for tables. Values are checked strictly: a string where a number belongs is an error, never
converted. Positions are WGS-84 latitude/longitude in degrees and altitude in metres above mean
sea level; task heights (`*_agl_m`) are metres above the target.
"""

from __future__ import annotations

import enum
import json
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from dynamics import aircraft as registry
from dynamics.errors import DynamicsInputError
from dynamics.fdm import Turbulence
from dynamics.flight_time import Environment, Method, TargetSite, VehicleStart, build_table
from dynamics.geodesy import GeoPoint
from dynamics.task_geometry import TaskHeights, takeoff_alt_m
from logs import limits
from logs.files import require_regular
from mission.errors import ScenarioError
from mission.paths import NAME_EXPECTED, NAME_RE
from mission.sitl import SITL_AUTOPILOT
from planner.plan import DoneTask
from planner.problem import Problem
from planner.vocabulary import FuzzyMethod, Objective, Planner, Solver, Task


# the turbulence levels' name in mission/run.py (dynamics.fdm.Turbulence is the one definition)
TurbulenceLevel = Turbulence


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


_NonEmpty = Annotated[str, Field(min_length=1)]
_NonNegative = Annotated[float, Field(ge=0.0)]

# Lowest altitude of a position: Death Valley (-86 m) is in range; the Dead Sea depression (-430 m) is not.
ALT_FLOOR_M = -100.0
# A vehicle `avops run` simulates starts airborne: the start altitudes `avops vehicle` accepts.
AIRBORNE_START_ALT_M = (20.0, 15000.0)


def _check_name(name: str) -> str:
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"expected {NAME_EXPECTED}")
    return name


def _check_aircraft(name: str) -> str:
    problem = _aircraft_problem(name)
    if problem is not None:
        raise _FieldError("", problem)
    return name


# vehicle, target and scenario names become file names and topics (mission.paths)
_Name = Annotated[str, AfterValidator(_check_name)]


def _enum_field(default: Any) -> Any:
    # strict mode would only take enum instances; TOML gives their string values
    return Field(default, strict=False)


class Position(_Model):
    """A WGS-84 position: lat_deg in [-90, 90], lon_deg in [-180, 180], alt_m above mean sea level."""

    lat_deg: Annotated[float, Field(ge=-90.0, le=90.0)]
    lon_deg: Annotated[float, Field(ge=-180.0, le=180.0)]
    alt_m: Annotated[float, Field(ge=ALT_FLOOR_M, le=20000.0)]


class PlannerSection(_Model):
    """`[planner]`: objective and solver settings (every key optional)."""

    objective: Objective = _enum_field(Objective.MAKESPAN)
    task_weight: _NonNegative = 0.1
    separation_s: _NonNegative = 5.0
    solver: Solver = _enum_field(Solver.CBC)
    time_limit_s: Annotated[float, Field(gt=0.0)] = 60.0
    formulation: _NonEmpty | None = None
    fuzzy: FuzzyMethod | None = _enum_field(None)
    alpha: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    planner: Planner = _enum_field(Planner.MILP)


class EnvironmentSection(_Model):
    """`[environment]`: steady wind (from where it blows, meteorological), turbulence, sampling, method.

    wind_speed_sd_m_s / wind_from_sd_deg: how uncertain the forecast wind is (each flight-time
    sample draws speed and direction from normals around it); samples, seed: those draws.
    """

    wind_speed_m_s: Annotated[float, Field(ge=0.0, le=25.0)] = 0.0
    wind_from_deg: Annotated[float, Field(ge=0.0, le=360.0)] = 0.0
    turbulence: Turbulence = _enum_field(Turbulence.NONE)
    wind_speed_sd_m_s: Annotated[float, Field(ge=0.0, le=10.0)] = 1.0
    wind_from_sd_deg: Annotated[float, Field(ge=0.0, le=180.0)] = 15.0
    samples: Annotated[int, Field(ge=1, le=10000)] = 8
    seed: Annotated[int, Field(ge=0)] = 0
    method: Method = _enum_field(Method.MODEL)


class TasksSection(_Model):
    """`[tasks]`: task heights above the target, per-vehicle altitude step, the sink, and how high above
    its home a vehicle on the ground climbs in its takeoff (at least)."""

    classify_agl_m: Annotated[float, Field(gt=0.0, le=5000.0)] = 200.0
    attack_agl_m: Annotated[float, Field(ge=0.0, le=5000.0)] = 30.0
    verify_agl_m: Annotated[float, Field(gt=0.0, le=5000.0)] = 200.0
    altitude_step_m: Annotated[float, Field(ge=0.0, le=1000.0)] = 30.0
    sink: Position | None = None
    takeoff_agl_m: Annotated[float, Field(gt=0.0, le=5000.0)] = 100.0


class RunSection(_Model):
    """`[run]`: how `avops run` flies the scenario (speedup: simulated seconds per wall second; autopilot: the one
    of every vehicle that names none, "arduplane-sitl" to fly them all on ArduPlane SITL instances avops starts)."""

    speedup: Annotated[float, Field(gt=0.0, le=1000.0)] | None = None  # None: avops run's default (20)
    autopilot: Literal["arduplane-sitl"] | None = None


class Vehicle(_Model):
    """`[[vehicles]]`: a named aircraft of the registry, airborne at `position` with `heading_deg`, or
    (`on_ground`) on the ground there, its home, facing `heading_deg`. `autopilot`: the address of an autopilot
    avops run connects to, or "arduplane-sitl" for an ArduPlane SITL instance it starts (on the ground at
    `position`, flying the registry's `arduplane-sitl` airframe)."""

    name: _Name
    aircraft: Annotated[str, Field(min_length=1), AfterValidator(_check_aircraft)]
    position: Position
    heading_deg: Annotated[float, Field(ge=0.0, le=360.0)] = 0.0
    endurance_s: Annotated[float, Field(gt=0.0)] | None = None
    autopilot: Annotated[str, Field(pattern=r"^(arduplane-sitl|(tcp|tcpin|udp|udpin|udpout):[^:\s]+:[0-9]{1,5})$")] | None = None
    on_ground: bool = False


class Target(_Model):
    """`[[targets]]`: a named target position (tasks are flown at heights above it)."""

    name: _Name
    position: Position


class LoseVehicle(_Model):
    """An event: at `time_s` the vehicle named `vehicle` is lost."""

    time_s: _NonNegative
    kind: Literal["lose_vehicle"]
    vehicle: _NonEmpty


class NewTarget(_Model):
    """An event: at `time_s` a new target appears."""

    time_s: _NonNegative
    kind: Literal["new_target"]
    target: Target


Event = Annotated[Union[LoseVehicle, NewTarget], Field(discriminator="kind")]
_EVENT_KINDS = ("lose_vehicle", "new_target")


class _FieldError(ValueError):
    """A check failure carrying its JSON path (relative to where pydantic reports it) and the other problems
    found by the same check (`more`), so that every problem is reported at once."""

    def __init__(self, path: str, message: str, more: tuple[_FieldError, ...] = ()) -> None:
        super().__init__(message)
        self.path = path
        self.message = message
        self.more = more


def autopilot_key(address: str) -> tuple[str, str, int] | None:
    """(kind, host, port) of an autopilot address such as tcp:127.0.0.1:5760, for telling two that are one
    (localhost is 127.0.0.1, tcp and tcpout are one kind, udp and udpin another); None if malformed."""
    kind, _, rest = address.partition(":")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        return None
    kinds = {"tcpout": "tcp", "udp": "udpin"}
    return kinds.get(kind, kind), "127.0.0.1" if host.lower() == "localhost" else host.lower(), int(port)


class Scenario(_Model):
    """A whole scenario file (see README, File formats: scenario)."""

    name: _Name
    planner: PlannerSection = PlannerSection()
    environment: EnvironmentSection = EnvironmentSection()
    tasks: TasksSection = TasksSection()
    run: RunSection = RunSection()
    # TOML arrays are lists: strict mode would refuse them for tuples, so these three are lax
    # about the container only (their items are strict models)
    vehicles: tuple[Vehicle, ...] = Field(min_length=1, strict=False)
    targets: tuple[Target, ...] = Field(min_length=1, strict=False)
    events: tuple[Event, ...] = Field((), strict=False)

    @model_validator(mode="before")
    @classmethod
    def _sitl_vehicles(cls, data: Any) -> Any:
        """`[run] autopilot` is every vehicle's that names none; a vehicle on ArduPlane SITL starts on the ground."""
        if not isinstance(data, dict) or not isinstance(data.get("vehicles"), list):
            return data
        default = data.get("run", {}).get("autopilot") if isinstance(data.get("run"), dict) else None
        vehicles = [({"autopilot": default, **v} if default is not None and "autopilot" not in v else v)
                    if isinstance(v, dict) else v for v in data["vehicles"]]
        vehicles = [{"on_ground": True, **v} if isinstance(v, dict) and v.get("autopilot") == SITL_AUTOPILOT else v
                    for v in vehicles]
        return {**data, "vehicles": vehicles}

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        problems = [_FieldError(path, message) for path, message in _cross_problems(self.model_dump())]
        problems += [_FieldError(path, message) for path, message in _sitl_ground_problems(self)]
        if problems:
            raise _FieldError(problems[0].path, problems[0].message, tuple(problems[1:]))
        return self

    def vehicle(self, name: str) -> Vehicle:
        """The vehicle named `name` (KeyError if none)."""
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)


def _cross_problems(data: Any) -> list[tuple[str, str]]:
    """(path, message) of every check across fields: unique names, one vehicle per autopilot, an airborne start
    altitude, events naming known vehicles and new targets. Run on the raw document too (scenario_from_dict), so
    that these problems are reported with the field errors that keep pydantic from reaching its model checks."""
    def entries(key: str) -> list[tuple[int, dict[str, Any]]]:
        value = data.get(key) if isinstance(data, dict) else None
        return [(i, x) for i, x in enumerate(value) if isinstance(x, dict)] if isinstance(value, (list, tuple)) else []

    def number(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    problems: list[tuple[str, str]] = []
    seen: dict[str, int] = {}
    addresses: dict[tuple[str, str, int], int] = {}
    low, high = AIRBORNE_START_ALT_M
    run = data.get("run") if isinstance(data, dict) else None
    default = run.get("autopilot") if isinstance(run, dict) else None
    for i, v in entries("vehicles"):
        name, autopilot = v.get("name"), v.get("autopilot", default)
        if autopilot == SITL_AUTOPILOT:
            if v.get("aircraft", SITL_AUTOPILOT) != SITL_AUTOPILOT:
                problems.append((f"vehicles[{i}].aircraft", f"expected {SITL_AUTOPILOT!r} (the airframe ArduPlane SITL "
                                 f"flies, whose flight times avops knows) on an {SITL_AUTOPILOT} autopilot, found "
                                 f"{v.get('aircraft')!r}"))
            if v.get("on_ground", True) is not True:
                problems.append((f"vehicles[{i}].on_ground", f"expected true or no value (an {SITL_AUTOPILOT} plane "
                                 f"starts on the ground at its position), found {v.get('on_ground')!r}"))
        if isinstance(name, str) and name in seen:
            problems.append((f"vehicles[{i}].name", f"expected a unique vehicle name, found {name!r} again (first at vehicles[{seen[name]}])"))
        if isinstance(name, str):
            seen.setdefault(name, i)
        key = autopilot_key(autopilot) if isinstance(autopilot, str) else None
        if key is not None and key in addresses:
            # two missions uploaded to one autopilot: the second overwrites the first
            problems.append((f"vehicles[{i}].autopilot", f"expected one vehicle per autopilot, found {autopilot!r} "
                             f"also at vehicles[{addresses[key]}].autopilot"))
        elif key is not None:
            addresses[key] = i
        position = v.get("position")
        alt = position.get("alt_m") if isinstance(position, dict) else None
        # a vehicle avops simulates starts airborne (out of the position's own range is that field's error)
        if autopilot is None and v.get("on_ground", False) is False and number(alt) and ALT_FLOOR_M <= alt <= 20000.0 \
                and not low <= alt <= high:
            problems.append((f"vehicles[{i}].position.alt_m", f"expected an airborne start altitude in [{low:g}, {high:g}] m "
                             f"(or on_ground = true), found {float(alt):g}"))
    tseen: dict[str, str] = {}
    for i, t in entries("targets"):
        name = t.get("name")
        if isinstance(name, str) and name in tseen:
            problems.append((f"targets[{i}].name", f"expected a unique target name, found {name!r} again (first at {tseen[name]})"))
        if isinstance(name, str):
            tseen.setdefault(name, f"targets[{i}]")
    for i, e in entries("events"):
        vehicle, target = e.get("vehicle"), e.get("target")
        if e.get("kind") == "lose_vehicle" and isinstance(vehicle, str) and vehicle not in seen:
            problems.append((f"events[{i}].vehicle", f"expected the name of a vehicle ({', '.join(seen)}), found {vehicle!r}"))
        name = target.get("name") if e.get("kind") == "new_target" and isinstance(target, dict) else None
        if isinstance(name, str) and name in tseen:
            problems.append((f"events[{i}].target.name", f"expected a new target name, found {name!r} (already at {tseen[name]})"))
        if isinstance(name, str):
            tseen.setdefault(name, f"events[{i}].target")
    return problems


def _aircraft_problem(name: str) -> str | None:
    """None if `name` is a registered aircraft, else 'expected one of ..., found ...' with a suggestion."""
    try:
        registry.get_aircraft(name)
    except DynamicsInputError as exc:
        text = str(exc)
        return text[len("aircraft: ") :] if text.startswith("aircraft: ") else text
    return None


def _json_path(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    prev: int | str | None = None
    for i, item in enumerate(loc):
        # a discriminated union puts the tag into the location: events[0].new_target.target -> events[0].target
        if isinstance(item, str) and item in _EVENT_KINDS and isinstance(prev, int) and i >= 2 and loc[i - 2] == "events":
            prev = item
            continue
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
        prev = item
    return "".join(parts) or "(top level)"


def _describe(err: dict[str, Any]) -> str:
    kind = err.get("type", "")
    found = err.get("input")
    if kind == "missing":
        return "expected a value, found none (required field missing)"
    if kind == "extra_forbidden":
        return f"expected no such field (unknown key), found {found!r}"
    if kind == "union_tag_invalid" or kind == "union_tag_not_found":
        kind_found = found.get("kind") if isinstance(found, dict) else found
        shown_kind = "no kind" if kind_found is None else repr(kind_found)
        return f"expected kind one of {', '.join(repr(k) for k in _EVENT_KINDS)}, found {shown_kind}"
    ctx = err.get("ctx") or {}
    bounds = {"less_than_equal": ("<=", "le"), "less_than": ("<", "lt"), "greater_than_equal": (">=", "ge"), "greater_than": (">", "gt")}
    if kind in bounds:
        op, key = bounds[kind]
        return f"expected a number {op} {ctx.get(key)}, found {found!r}"
    if kind == "too_short":
        return f"expected at least {ctx.get('min_length')} item(s), found {ctx.get('actual_length')}"
    if kind == "string_too_short":
        return f"expected a non-empty string, found {found!r}"
    msg = str(err.get("msg", "invalid value"))
    if msg.startswith("Input should be "):
        msg = "expected " + msg[len("Input should be ") :]
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    else:
        msg = "expected " + msg[0].lower() + msg[1:]
    if isinstance(found, (dict, list)):
        shown = type(found).__name__
    else:
        shown = repr(found)
    return f"{msg}, found {shown}"


def _sitl_ground_problems(sc: Scenario) -> list[tuple[str, str]]:
    """(path, message) for each ArduPlane SITL vehicle whose home lies above a task height: SITL's ground is flat at
    the home altitude, so a task under it would be flown into the ground."""
    heights = task_heights(sc)
    problems = []
    for i, v in enumerate(sc.vehicles):
        if v.autopilot != SITL_AUTOPILOT:
            continue
        below = [f"{t.name}'s {task.label} at {alt:.0f} m" for t in sc.targets for task in Task
                 if (alt := heights.alt_m(GeoPoint(t.position.lat_deg, t.position.lon_deg, t.position.alt_m), task, i + 1))
                 < v.position.alt_m]
        if below:
            problems.append((f"vehicles[{i}].position.alt_m", f"expected a home no higher than its task heights (ArduPlane "
                             f"SITL's ground is flat at its home altitude: {', '.join(below)} AMSL would be under it), "
                             f"found {v.position.alt_m:g}"))
    return problems


def scenario_from_dict(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML document; ScenarioError names `source` and every bad field path."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        cross = [f"{source}: {path}: {message}" for path, message in _cross_problems(data)]
        errors = exc.errors()
        # a list whose items failed also reports "too short" (nothing valid left): say only the cause
        failed = {tuple(e["loc"]) for e in errors}
        errors = [
            e for e in errors
            if not (e["type"] == "too_short" and any(len(f) > len(e["loc"]) and f[: len(e["loc"])] == tuple(e["loc"]) for f in failed))
        ]
        lines = []
        for err in errors:
            ctx_error = (err.get("ctx") or {}).get("error")
            if isinstance(ctx_error, _FieldError):
                where = _json_path(tuple(err["loc"])) if err["loc"] else ""
                for e in (ctx_error, *ctx_error.more):
                    path = where + ("." if where and e.path and not e.path.startswith("[") else "") + e.path
                    lines.append(f"{source}: {path or '(top level)'}: {e.message}")
            else:
                lines.append(f"{source}: {_json_path(tuple(err['loc']))}: {_describe(err)}")
        # the model's own cross-checks said the same when every field was valid: each line once
        raise ScenarioError("\n".join(dict.fromkeys(lines + cross))) from None


def parse_scenario(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and validate scenario TOML text; ScenarioError (exit code 2) on bad TOML or bad fields."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: expected valid TOML, found a syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: expected a scenario (TOML), found arrays or tables nested too deeply to read") from None
    except ValueError as exc:  # an integer longer than Python converts (sys.get_int_max_str_digits())
        raise ScenarioError(f"{source}: expected a scenario (TOML), found a value that cannot be read: {exc}") from None
    return scenario_from_dict(data, source)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate the scenario file at `path` (TOML); ScenarioError names the file and field."""
    p = require_regular(path)  # a FIFO would block the read, a device never end it (InputFileError, exit 2)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read the scenario file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: expected UTF-8 TOML, found a byte that is not UTF-8 at offset {exc.start}") from None
    sc = parse_scenario(text, str(p))
    limits.check("targets", len(sc.targets), f"{p}: targets")
    limits.check("vehicles", len(sc.vehicles), f"{p}: vehicles")
    return sc


# --- writing -----------------------------------------------------------------------------------


def _toml_value(value: Any) -> str:
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write a non-finite number {value!r}")
        return repr(value)
    if isinstance(value, str):
        # JSON string escapes are valid TOML basic-string escapes; DEL must be escaped in TOML too
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, BaseModel):
        return _inline_table(value)
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _fields(model: BaseModel) -> list[tuple[str, Any]]:
    return [(k, getattr(model, k)) for k in type(model).model_fields if getattr(model, k) is not None]


def _inline_table(model: BaseModel) -> str:
    return "{" + ", ".join(f"{_key(k)} = {_toml_value(v)}" for k, v in _fields(model)) + "}"


def _key(name: str) -> str:
    return name  # our field names are all bare keys


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as TOML text that `parse_scenario` reads back to an equal Scenario."""
    out = [f"name = {_toml_value(scenario.name)}"]
    for section in ("planner", "environment", "tasks", "run"):
        out.append("")
        out.append(f"[{section}]")
        out.extend(f"{_key(k)} = {_toml_value(v)}" for k, v in _fields(getattr(scenario, section)))
    for table, items in (("vehicles", scenario.vehicles), ("targets", scenario.targets), ("events", scenario.events)):
        for item in items:
            out.append("")
            out.append(f"[[{table}]]")
            out.extend(f"{_key(k)} = {_toml_value(v)}" for k, v in _fields(item))
    return "\n".join(out) + "\n"


# --- what the flight-time estimation takes ------------------------------------------------------


def _geo(p: Position) -> GeoPoint:
    return GeoPoint(p.lat_deg, p.lon_deg, p.alt_m)


def vehicle_starts(scenario: Scenario) -> list[VehicleStart]:
    """The scenario's vehicles as dynamics.flight_time.VehicleStart (slot = 1-based index).

    The mission clock of a vehicle on the ground starts when its takeoff is done, so its start is
    where the takeoff ends: over its home, at the takeoff altitude, on its heading.
    """
    def start(v: Vehicle) -> GeoPoint:
        p = v.position
        # the table knows no plan: its source row is at the lowest end of the takeoff, home + takeoff_agl_m
        alt_m = takeoff_alt_m(p.alt_m, scenario.tasks.takeoff_agl_m, p.alt_m) if v.on_ground else p.alt_m
        return GeoPoint(p.lat_deg, p.lon_deg, alt_m)

    return [
        VehicleStart(v.name, v.aircraft, start(v), v.heading_deg, v.endurance_s, i + 1)
        for i, v in enumerate(scenario.vehicles)
    ]


def target_sites(scenario: Scenario, targets: tuple[Target, ...] | None = None) -> list[TargetSite]:
    """The scenario's targets (or `targets`) as dynamics.flight_time.TargetSite."""
    return [TargetSite(t.name, _geo(t.position)) for t in (scenario.targets if targets is None else targets)]


def environment_model(scenario: Scenario) -> Environment:
    """The scenario's [environment] as dynamics.flight_time.Environment."""
    e = scenario.environment
    return Environment(e.wind_speed_m_s, e.wind_from_deg % 360.0, e.turbulence.value, e.wind_speed_sd_m_s, e.wind_from_sd_deg)


def task_heights(scenario: Scenario) -> TaskHeights:
    """The scenario's [tasks] heights as dynamics.task_geometry.TaskHeights, for its fleet's altitude slots."""
    return TaskHeights.of(scenario.tasks, slots=len(scenario.vehicles))


def table_legs_estimate(targets: int, vehicles: int, samples: int) -> int:
    """About how many legs build_table keeps in memory (some 0.6 kB each), known before the first is made: each
    vehicle flies to each target from its source and from every target (two heights, an arrival heading from every
    other target), nominal and per sample. Measured: the legs timed are 0.83-0.85 of this (6x6 to 10x10, 8 samples)."""
    return 2 * vehicles * targets**2 * (targets + 1) * (samples + 1)


def flight_time_table(
    scenario: Scenario,
    *,
    method: str | Method | None = None,
    samples: int | None = None,
    seed: int | None = None,
    vehicles: list | None = None,
    targets: list | None = None,
    progress=None,  # type: ignore[no-untyped-def]
    meta: dict | None = None,
    done: Sequence[DoneTask] = (),
    clock_s: float | None = None,
    workers: int = 2,
    every_heading: bool = True,
) -> Problem:
    """The flight-time table of `scenario` (dynamics.flight_time.build_table with its settings).

    method / samples / seed override [environment]; `vehicles` (VehicleStart states) and
    `targets` (TargetSite) replace the scenario's for a replanning table, with `done` and
    `clock_s` kept as given. progress(done, total) is called as legs finish.
    """
    env = scenario.environment
    n_samples = env.samples if samples is None else samples
    limits.check("samples", n_samples, "samples (--samples or environment.samples)")
    n_targets = len(scenario.targets if targets is None else targets)
    n_vehicles = len(scenario.vehicles if vehicles is None else vehicles)
    limits.check("legs", table_legs_estimate(n_targets, n_vehicles, n_samples),
                 f"{scenario.name}: the flight-time table of {n_targets} targets x {n_vehicles} vehicles x {n_samples} samples")
    chosen = env.method if method is None else Method(getattr(method, "value", method))
    return build_table(
        vehicle_starts(scenario) if vehicles is None else vehicles,
        target_sites(scenario) if targets is None else targets,
        heights=task_heights(scenario),
        environment=environment_model(scenario),
        method=chosen.value,
        samples=env.samples if samples is None else samples,
        seed=env.seed if seed is None else seed,
        separation_s=scenario.planner.separation_s,
        task_weight=scenario.planner.task_weight,
        workers=workers,
        progress=progress,
        meta={"scenario": scenario.name, **(meta or {})},
        done=done,
        clock_s=clock_s,
        every_heading=every_heading,
    )
