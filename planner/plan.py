"""The plan types (routes, task times, departures, tasks done, the plan a fleet flies) and their JSON; imports only the
planner's vocabulary."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

from planner.errors import PlannerError
from planner.vocabulary import Task


class PlanStatus(str, Enum):
    """`optimal`: proven; `feasible`: the solver's incumbent when a time limit stopped it."""

    OPTIMAL = "optimal"
    FEASIBLE = "feasible"


class RouteEnd(str, Enum):
    """How a route ends: expended on its attack, or on to the sink (keeps searching)."""

    ATTACK = "attack"
    SINK = "sink"


@dataclass(frozen=True)
class DoneTask:
    """A task already performed (replanning tables): 0-based target and vehicle (None if gone), time <= 0."""

    target: int
    task: Task
    vehicle: int | None
    time: float


@dataclass(frozen=True)
class PlannedTask:
    """One task of the plan (0-based target and vehicle); `time` is the expected value of `time_fuzzy`."""

    target: int
    task: Task
    vehicle: int
    time: float
    time_fuzzy: tuple[float, float, float]


@dataclass(frozen=True)
class Visit:
    """A visit of a route: do `task` at `target` (0-based) at `time` (expected value of `time_fuzzy`)."""

    target: int
    task: Task
    time: float
    time_fuzzy: tuple[float, float, float] = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class Route:
    """One vehicle's route from its source: its visits in order and how it ends."""

    vehicle: int
    visits: tuple[Visit, ...]
    end: RouteEnd


@dataclass(frozen=True)
class Departure:
    """A vehicle's staged departure: it leaves its source `delay` time units after time 0."""

    vehicle: int
    delay: float


@dataclass(frozen=True)
class ModelSize:
    """Size of the MILP that made the plan (a formulation's counts)."""

    formulation: str
    binary: int
    continuous: int
    equality: int
    inequality: int


@dataclass(frozen=True)
class SolverReport:
    """Which solver, wall seconds of the whole solve, and the proof: `bound` a proven lower bound on the plan's
    objective (for survivors, which is constant, the objective itself) and `gap` = (objective - bound) /
    |objective|, 0 when proven optimal. `bound` comes from the solver where it reports one, else avops proves it
    (planner.solve: the route model's LP relaxation, or each task's earliest time). Plans read from files written
    before bounds existed carry None."""

    name: str
    seconds: float
    gap: float | None
    status: str = ""
    bound: float | None = None


@dataclass(frozen=True)
class Plan:
    """A plan as `avops plan` writes it (see README "File formats"). Indices are 0-based here, 1-based in JSON.

    `objective_name` is makespan | flight-time | survivors; `objective` its value (makespan: t_f + c·Σ t;
    flight-time: Σ flight times of used arcs; survivors: vehicles ending in the sink). `fuzzy` is expected |
    robust and `alpha` the level of robust (None for expected). `planner` names who made the plan (milp or a
    baseline of planner.baselines)."""

    status: PlanStatus
    objective_name: str
    objective: float
    makespan: float
    tasks: tuple[PlannedTask, ...]
    departures: tuple[Departure, ...]
    routes: tuple[Route, ...]
    model: ModelSize
    solver: SolverReport
    fuzzy: str = "expected"
    alpha: float | None = None
    separation: float = 0.0
    notes: tuple[str, ...] = ()
    done: tuple[DoneTask, ...] = ()
    clock_s: float | None = None
    meta: dict | None = field(default=None, compare=False)
    planner: str = "milp"

    @property
    def survivors(self) -> int:
        return sum(1 for r in self.routes if r.end == RouteEnd.SINK)

    def task_of(self, target: int, task: Task) -> PlannedTask | None:
        for t in self.tasks:
            if t.target == target and t.task == task:
                return t
        return None

    # ---- JSON ------------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """JSON-ready data, 1-based numbering (as the table)."""
        out: dict[str, Any] = {
            "status": self.status.value,
            "objective": self.objective,
            "makespan": self.makespan,
            "tasks": [{"target": t.target + 1, "task": t.task.label, "vehicle": t.vehicle + 1, "time": t.time,
                       "time_fuzzy": list(t.time_fuzzy)} for t in self.tasks],
            "departures": [{"vehicle": d.vehicle + 1, "delay": d.delay} for d in self.departures],
            "routes": [{"vehicle": r.vehicle + 1,
                        "visits": [{"target": v.target + 1, "task": v.task.label, "time": v.time,
                                    "time_fuzzy": list(v.time_fuzzy)} for v in r.visits],
                        "end": r.end.value} for r in self.routes],
            "model": {"formulation": self.model.formulation, "binary": self.model.binary,
                      "continuous": self.model.continuous, "equality": self.model.equality,
                      "inequality": self.model.inequality},
            "solver": {"name": self.solver.name, "seconds": self.solver.seconds, "gap": self.solver.gap,
                       "bound": self.solver.bound, "status": self.solver.status},
            "settings": {"objective": self.objective_name, "fuzzy": self.fuzzy, "alpha": self.alpha,
                         "separation": self.separation, "planner": self.planner},
            "survivors": self.survivors,
            "notes": list(self.notes),
        }
        if self.done:
            out["done"] = [{"target": d.target + 1, "task": d.task.label,
                            "vehicle": None if d.vehicle is None else d.vehicle + 1, "time": d.time} for d in self.done]
        if self.clock_s is not None:
            out["clock_s"] = self.clock_s
        if self.meta is not None:
            out["meta"] = self.meta
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, data: dict, source: str = "plan.json") -> "Plan":
        """Read a plan written by to_dict; raises PlannerError (exit 2) naming the field on a malformed plan."""
        try:
            return _plan_from_dict(data)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise PlanFormatError(f"{source}: not a plan written by avops plan ({type(exc).__name__}: {exc})") from exc

    @classmethod
    def from_json(cls, text: str, source: str = "plan.json") -> "Plan":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"{source}: expected a JSON object, found invalid JSON ({exc.msg} at line "
                                  f"{exc.lineno} column {exc.colno})") from exc
        return cls.from_dict(data, source)


def meta_names(meta: object, key: str) -> list[str] | None:
    """Names a table's or plan's `meta` gives under `key` ("vehicles", "targets"): a list of strings or of
    {"name": ...} objects (avops times writes these); None when it gives none."""
    raw = meta.get(key) if isinstance(meta, Mapping) else None
    if not isinstance(raw, list) or not raw:
        return None
    if all(isinstance(r, str) for r in raw):
        return list(raw)
    if all(isinstance(r, Mapping) and isinstance(r.get("name"), str) for r in raw):
        return [r["name"] for r in raw]
    return None


@dataclass(frozen=True)
class FleetTask:
    """One task of a fleet plan: by the names of its target and vehicle, on the mission clock (seconds)."""

    target: str
    task: Task
    vehicle: str
    planned_time_s: float
    planned_s: tuple[float, float, float]


@dataclass(frozen=True)
class FleetPlan:
    """A plan as a fleet flies it: the planner's plan, the names its 0-based vehicles and targets stand for, and
    the mission time of its time 0 (`clock_s`: 0 for the first plan, the replan's start for a replan). Built once
    per plan and handed to the missions, the executive and the recorder (which writes `to_dict`)."""

    plan: Plan
    vehicle_names: tuple[str, ...]
    target_names: tuple[str, ...]
    clock_s: float = 0.0

    @classmethod
    def of(cls, plan: Plan, vehicle_names: Sequence[str], target_names: Sequence[str],
           clock_s: float | None = None) -> "FleetPlan":
        """The plan with the names its `meta` gives (the table's), else `vehicle_names` / `target_names`;
        `clock_s` defaults to the plan's own. PlanFormatError when a route or task names a vehicle or target
        beyond them."""
        vnames = tuple(meta_names(plan.meta, "vehicles") or vehicle_names)
        tnames = tuple(meta_names(plan.meta, "targets") or target_names)
        problems = [f"routes[{i}].vehicle: expected 1..{len(vnames)}, found {r.vehicle + 1}"
                    for i, r in enumerate(plan.routes) if not 0 <= r.vehicle < len(vnames)]
        problems += [f"routes[{i}].visits[{n}].target: expected 1..{len(tnames)}, found {v.target + 1}"
                     for i, r in enumerate(plan.routes) for n, v in enumerate(r.visits) if not 0 <= v.target < len(tnames)]
        problems += [f"tasks[{i}]: expected vehicle 1..{len(vnames)} and target 1..{len(tnames)}, found "
                     f"{t.vehicle + 1} and {t.target + 1}" for i, t in enumerate(plan.tasks)
                     if not (0 <= t.vehicle < len(vnames) and 0 <= t.target < len(tnames))]
        if problems:
            raise PlanFormatError("plan: " + "; ".join(problems))
        return cls(plan, vnames, tnames, float(plan.clock_s or 0.0) if clock_s is None else float(clock_s))

    def at(self, clock_s: float) -> "FleetPlan":
        """The same plan with its time 0 at mission time `clock_s`."""
        return replace(self, clock_s=float(clock_s))

    @property
    def tasks(self) -> tuple[FleetTask, ...]:
        """The plan's tasks by name, on the mission clock (plan time + `clock_s`)."""
        return tuple(FleetTask(self.target_names[t.target], t.task, self.vehicle_names[t.vehicle],
                               t.time + self.clock_s, tuple(x + self.clock_s for x in t.time_fuzzy))  # type: ignore[arg-type]
                     for t in self.plan.tasks)

    def route(self, vehicle: str) -> Route | None:
        """The route of the vehicle named `vehicle`, None when the plan gives it none."""
        return next((r for r in self.plan.routes if self.vehicle_names[r.vehicle] == vehicle), None)

    def altitude_slot(self, vehicle: str) -> int | None:
        """The altitude slot the table timed `vehicle` at (its meta's `altitude_slot`), None when it says none."""
        entries = self.plan.meta.get("vehicles") if isinstance(self.plan.meta, Mapping) else None
        for entry in entries if isinstance(entries, list) else []:
            if isinstance(entry, Mapping) and entry.get("name") == vehicle and isinstance(entry.get("altitude_slot"), int):
                return int(entry["altitude_slot"])
        return None

    def to_dict(self) -> dict:
        """The plan's JSON (as `Plan.to_dict`) with this clock."""
        return {**self.plan.to_dict(), "clock_s": self.clock_s}


class PlanFormatError(PlannerError):
    """Raised when a plan file is malformed (bad input: exit code 2)."""

    exit_code = 2


def _plan_from_dict(d: dict) -> Plan:
    def tri(x: Any) -> tuple[float, float, float]:
        a, b, c = x
        return float(a), float(b), float(c)

    settings = d.get("settings", {})
    return Plan(
        status=PlanStatus(d["status"]),
        objective_name=settings.get("objective", "makespan"),
        objective=float(d["objective"]),
        makespan=float(d["makespan"]),
        tasks=tuple(PlannedTask(int(t["target"]) - 1, Task.from_label(t["task"]), int(t["vehicle"]) - 1,
                                float(t["time"]), tri(t.get("time_fuzzy", [t["time"]] * 3))) for t in d["tasks"]),
        departures=tuple(Departure(int(x["vehicle"]) - 1, float(x["delay"])) for x in d["departures"]),
        routes=tuple(Route(int(r["vehicle"]) - 1,
                           tuple(Visit(int(v["target"]) - 1, Task.from_label(v["task"]), float(v["time"]),
                                       tri(v.get("time_fuzzy", [v["time"]] * 3))) for v in r["visits"]),
                           RouteEnd(r["end"])) for r in d["routes"]),
        model=ModelSize(d["model"]["formulation"], int(d["model"]["binary"]), int(d["model"]["continuous"]),
                        int(d["model"]["equality"]), int(d["model"]["inequality"])),
        solver=SolverReport(d["solver"]["name"], float(d["solver"]["seconds"]),
                            None if d["solver"].get("gap") is None else float(d["solver"]["gap"]),
                            str(d["solver"].get("status", "")),
                            None if d["solver"].get("bound") is None else float(d["solver"]["bound"])),
        fuzzy=settings.get("fuzzy", "expected"),
        alpha=settings.get("alpha"),
        separation=float(settings.get("separation", 0.0)),
        notes=tuple(d.get("notes", ())),
        done=tuple(DoneTask(int(x["target"]) - 1, Task.from_label(x["task"]),
                            None if x.get("vehicle") is None else int(x["vehicle"]) - 1, float(x["time"]))
                   for x in d.get("done", ())),
        clock_s=d.get("clock_s"),
        meta=d.get("meta"),
        planner=str(settings.get("planner", "milp")),
    )
