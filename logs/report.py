"""Plan against execution from a recorded run: per task, per vehicle and a summary (`avops logs report`)."""

from __future__ import annotations

import dataclasses
import math
import statistics
from dataclasses import dataclass
from typing import Any

from dynamics.geodesy import great_circle_m
from logs import topics
from logs.reader import RunLog, Track
from planner.plan import meta_names
from planner.vocabulary import Task

# Executive and report read one clock; the slack only absorbs float rounding of sums of seconds.
PRECEDENCE_TOLERANCE_S = 1e-6


def path_length_m(lat_deg: list[float] | tuple[float, ...], lon_deg: list[float] | tuple[float, ...]) -> float:
    """Length in metres of a polyline of (lat, lon) degrees, along great circles."""
    return sum(great_circle_m(lat_deg[i], lon_deg[i], lat_deg[i + 1], lon_deg[i + 1]) for i in range(len(lat_deg) - 1))


@dataclass(frozen=True)
class TaskRow:
    """One task: who was planned to do it when, when it was done (mission seconds), and whether it kept its rules."""

    target: str
    task: str
    vehicle: str
    planned_time_s: float | None
    planned_s: tuple[float, float, float] | None
    executed_s: float | None
    error_s: float | None
    inside_window: bool | None
    precedence_ok: bool
    executed_by: str | None
    # height, from the done event's recorded acceptance (None: not recorded, e.g. a log from before it)
    planned_alt_m: float | None = None
    executed_alt_m: float | None = None
    alt_error_m: float | None = None
    alt_tolerance_m: float | None = None
    inside_height: bool | None = None
    # what the task's leg was: the planned altitude it starts from, and whether it is one vehicle's
    # classify -> attack turnaround on one target (from the plan's route)
    leg_start_alt_m: float | None = None
    turnaround: bool = False
    plan_revision: int | None = None
    excused: str | None = None  # why the task could not keep its plan (a loss after it was planned)
    # the mission time after which the table gave the vehicle that did it no task (None: unlimited or not recorded)
    endurance_end_s: float | None = None
    # the target's own altitude (AMSL), the ground its heights are measured from (None: not recorded)
    ground_alt_m: float | None = None

    @property
    def below_ground(self) -> bool:
        """Done lower than its target stands: a pass the simulation, which has no terrain, flew through the
        ground (off its height even within the tolerance, which is wider than a low attack's height in turbulence)."""
        return self.executed_alt_m is not None and self.ground_alt_m is not None and self.executed_alt_m < self.ground_alt_m

    @property
    def over_endurance(self) -> bool:
        """Done after the endurance of the vehicle that did it: a plan the fleet could not have flown."""
        return self.executed_s is not None and self.endurance_end_s is not None and self.executed_s > self.endurance_end_s

    @property
    def on_plan(self) -> bool:
        """Executed inside its window, not off its height (an unknown height is not held against it) and within
        its vehicle's endurance."""
        return (self.executed_s is not None and self.inside_window is not False and self.inside_height is not False
                and not self.over_endurance)

    def to_json(self) -> dict[str, Any]:
        """The task's entry of the report JSON."""
        return {
            "target": self.target,
            "task": self.task,
            "vehicle": self.vehicle,
            "planned_time_s": self.planned_time_s,
            "planned_s": list(self.planned_s) if self.planned_s is not None else None,
            "executed_s": self.executed_s,
            "error_s": self.error_s,
            "inside_window": self.inside_window,
            "precedence_ok": self.precedence_ok,
            "planned_alt_m": self.planned_alt_m,
            "executed_alt_m": self.executed_alt_m,
            "alt_error_m": self.alt_error_m,
            "alt_tolerance_m": self.alt_tolerance_m,
            "inside_height": self.inside_height,
            "leg_start_alt_m": self.leg_start_alt_m,
            "turnaround": self.turnaround,
            "plan_revision": self.plan_revision,
            "excused": self.excused,
            "endurance_end_s": self.endurance_end_s,
            "over_endurance": self.over_endurance,
            "ground_alt_m": self.ground_alt_m,
            "below_ground": self.below_ground,
        }


@dataclass(frozen=True)
class VehicleRow:
    """One vehicle: planned and flown distance (m), its route's end, and when its last task was planned and done."""

    name: str
    planned_distance_m: float | None
    flown_distance_m: float
    end: str | None
    planned_time_s: float | None
    flown_time_s: float | None

    def to_json(self) -> dict[str, Any]:
        """The vehicle's entry of the report JSON."""
        return {
            "name": self.name,
            "planned_distance_m": self.planned_distance_m,
            "flown_distance_m": self.flown_distance_m,
            "end": self.end,
            "planned_time_s": self.planned_time_s,
            "flown_time_s": self.flown_time_s,
        }


@dataclass(frozen=True)
class ReportSummary:
    """The run in a few numbers: tasks, makespans (mission s), window coverage, median relative error."""

    tasks_planned: int
    tasks_executed: int
    makespan_planned_s: float | None
    makespan_executed_s: float | None
    coverage: float | None
    median_abs_error_rel: float | None
    precedence_ok: bool
    replans: int
    height_separation_ok: bool = True  # no two vehicles over one target at one height within 30 s
    height_coverage: float | None = None  # share of executed tasks with a recorded height flown inside it
    coverage_both: float | None = None  # share of executed tasks inside window and height (both judged)
    outside_window: int = 0  # executed tasks outside their window
    outside_height: int = 0  # executed tasks off their height
    tasks_excused: int = 0
    over_endurance: int = 0  # executed tasks done after their vehicle's endurance
    below_ground: int = 0  # executed tasks done lower than their target stands

    def to_json(self) -> dict[str, Any]:
        """The summary of the report JSON."""
        return {
            "tasks_planned": self.tasks_planned,
            "tasks_executed": self.tasks_executed,
            "makespan_planned_s": self.makespan_planned_s,
            "makespan_executed_s": self.makespan_executed_s,
            "coverage": self.coverage,
            "median_abs_error_rel": self.median_abs_error_rel,
            "precedence_ok": self.precedence_ok,
            "replans": self.replans,
            "height_separation_ok": self.height_separation_ok,
            "height_coverage": self.height_coverage,
            "coverage_both": self.coverage_both,
            "outside_window": self.outside_window,
            "outside_height": self.outside_height,
            "tasks_excused": self.tasks_excused,
            "over_endurance": self.over_endurance,
            "below_ground": self.below_ground,
        }


@dataclass(frozen=True)
class HeightConflict:
    """Two vehicles over one target within `OVERFLIGHT_WINDOW_S` of each other, closer in height than `OVERFLIGHT_HEIGHT_M`."""

    target: str
    vehicles: tuple[str, str]
    time_s: tuple[float, float]
    alt_m: tuple[float, float]


# Over a target: within this horizontal distance of it (a pass, an attack descent, a loiter over it).
OVERFLIGHT_RADIUS_M = 150.0
OVERFLIGHT_WINDOW_S = 30.0
OVERFLIGHT_HEIGHT_M = 10.0  # the scenario's altitude step (30 m by default) keeps passes well apart


def target_positions(run: RunLog) -> dict[str, tuple[float, float]]:
    """Targets' (lat_deg, lon_deg) from the recorded /routes GeoJSON Points."""
    out: dict[str, tuple[float, float]] = {}
    for collection in run.routes:
        for feature in collection.get("features", []):
            geometry = feature.get("geometry") or {}
            target = (feature.get("properties") or {}).get("target")
            if target is not None and geometry.get("type") == "Point":
                lon, lat = geometry["coordinates"][:2]
                out[target] = (lat, lon)
    return out


def height_conflicts(run: RunLog) -> tuple[HeightConflict, ...]:
    """Every pair of recorded fixes of two vehicles over the same target, < 30 s apart and < 10 m apart in height.
    A vehicle's fixes from its flight termination on are left out: an expended attacker's autopilot goes on
    reporting the point where it ended, and a verifier passing over it later was counted as sharing its height."""
    found: list[HeightConflict] = []
    ended_s = {vehicle: next((float(s["time_s"]) for s in states if s.get("terminated")), math.inf)
               for vehicle, states in run.states.items()}
    for target, (lat, lon) in sorted(target_positions(run).items()):
        over: list[tuple[float, str, float]] = []
        for vehicle, track in run.tracks.items():
            for t, la, lo, alt in zip(track.time_s, track.lat_deg, track.lon_deg, track.alt_m):
                if t < ended_s.get(vehicle, math.inf) and great_circle_m(la, lo, lat, lon) <= OVERFLIGHT_RADIUS_M:
                    over.append((t, vehicle, alt))
        over.sort()
        seen: set[tuple[str, str]] = set()
        for i, (t1, v1, a1) in enumerate(over):
            for t2, v2, a2 in over[i + 1:]:
                if t2 - t1 > OVERFLIGHT_WINDOW_S:
                    break
                pair = tuple(sorted((v1, v2)))
                if v1 != v2 and abs(a1 - a2) < OVERFLIGHT_HEIGHT_M and pair not in seen:
                    seen.add(pair)  # type: ignore[arg-type]
                    found.append(HeightConflict(target, (v1, v2), (t1, t2), (a1, a2)))
    return tuple(found)


@dataclass(frozen=True)
class Report:
    """The whole report; `missing` says what a truncated log lacks."""

    tasks: tuple[TaskRow, ...]
    vehicles: tuple[VehicleRow, ...]
    summary: ReportSummary
    missing: str | None
    height_conflicts: tuple[HeightConflict, ...] = ()

    @property
    def not_executed(self) -> tuple[TaskRow, ...]:
        """Tasks planned but never executed."""
        return tuple(t for t in self.tasks if t.executed_s is None)

    def to_json(self) -> dict[str, Any]:
        """The report JSON: {"tasks": [...], "vehicles": [...], "summary": {...}}."""
        return {
            "tasks": [t.to_json() for t in self.tasks],
            "vehicles": [v.to_json() for v in self.vehicles],
            "summary": self.summary.to_json(),
        }


@dataclass
class _Planned:
    vehicle: str
    time_s: float
    triangle: tuple[float, float, float]
    revision: int = 0
    published_s: float = 0.0
    turnaround: bool = False


def planned_tasks(run: RunLog) -> dict[tuple[str, str], _Planned]:
    """(target, task) -> the latest plan's schedule for it, in mission seconds."""
    planned: dict[tuple[str, str], _Planned] = {}
    for revision, message in enumerate(run.plans):
        clock = float(message.get("clock_s", 0.0))
        vehicles, targets = message["vehicle_names"], message["target_names"]
        # an attack right after the same vehicle classified the same target: a turnaround
        turnarounds = {(r.get("vehicle"), b.get("target"))
                       for r in message["plan"].get("routes", [])
                       for a, b in zip(r.get("visits", []), r.get("visits", [])[1:])
                       if a.get("task") == "classify" and b.get("task") == "attack" and a.get("target") == b.get("target")}
        for task in message["plan"].get("tasks", []):
            fuzzy = task.get("time_fuzzy") or [task["time"]] * 3
            planned[(targets[task["target"] - 1], task["task"])] = _Planned(
                vehicle=vehicles[task["vehicle"] - 1],
                time_s=clock + float(task["time"]),
                triangle=(clock + fuzzy[0], clock + fuzzy[1], clock + fuzzy[2]),
                revision=int(message.get("revision", revision)),
                published_s=float(message.get("time_s", clock)),
                turnaround=task["task"] == "attack" and (task["vehicle"], task["target"]) in turnarounds,
            )
    return planned


def loss_times(run: RunLog, done: dict[tuple[str, str], dict[str, Any]]) -> dict[str, float]:
    """Vehicle -> when it was lost: a vehicle of one plan missing from the next (a replan names only the
    live vehicles) that had not done its attack; lost when its last fix was recorded."""
    attacked = {e.get("vehicle") for (_, task), e in done.items() if task == Task.ATTACK.label}
    lost: dict[str, float] = {}
    for before, after in zip(run.plans, run.plans[1:]):
        for name in set(before["vehicle_names"]) - set(after["vehicle_names"]) - attacked:
            track = run.tracks.get(name)
            if name not in lost:
                lost[name] = track.time_s[-1] if track is not None and track.time_s else float(after.get("time_s", 0.0))
    return lost


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def _separation_s(run: RunLog) -> float:
    for message in reversed(run.tables):
        value = message.get("table", {}).get("separation")
        if value is not None:
            return float(value)
    return 0.0


def endurance_ends_s(run: RunLog) -> dict[str, float]:
    """Vehicle -> the mission time after which no task of it may fall (FORMULATION.md's endurance), from the first
    recorded table, whose time 0 is the mission's (a replanning table gives what is left of the same ends)."""
    if not run.tables:
        return {}
    table = run.tables[0].get("table", {})
    names, endurance = meta_names(table.get("meta"), "vehicles"), table.get("endurance")
    if names is None or endurance is None:
        return {}
    ends = endurance if isinstance(endurance, list) else [endurance] * len(names)
    clock_s = float(table.get("clock_s", 0.0))
    return {name: clock_s + float(end) for name, end in zip(names, ends) if end is not None}


def ground_alts_m(run: RunLog) -> dict[str, float]:
    """Target -> its altitude (AMSL), from the first recorded table's meta (`avops times` writes the targets there)."""
    meta = run.tables[0].get("table", {}).get("meta") if run.tables else None
    targets = meta.get("targets") if isinstance(meta, dict) else None
    return {t["name"]: float(t["position"]["alt_m"]) for t in targets if isinstance(t, dict)
            and isinstance(t.get("position"), dict) and "alt_m" in t["position"]} if isinstance(targets, list) else {}


def _task_sort_key(key: tuple[str, str]) -> tuple[Any, ...]:
    target, task = key
    order = topics.TASK_ORDER.index(task) if task in topics.TASK_ORDER else len(topics.TASK_ORDER)
    # t2 before t10: natural order of the trailing number
    head = target.rstrip("0123456789")
    tail = target[len(head):]
    return (head, int(tail) if tail else -1, target, order, task)


def build_report(run: RunLog) -> Report:
    """Compare every planned task with its task events, and every vehicle's plan with its track."""
    planned = planned_tasks(run)
    separation_s = _separation_s(run)
    done: dict[tuple[str, str], dict[str, Any]] = {}
    started: dict[tuple[str, str], float] = {}
    from_events: dict[tuple[str, str], dict[str, Any]] = {}
    for event in sorted(run.tasks, key=lambda e: e["time_s"]):
        key = (event["target"], event["task"])
        if key not in from_events or from_events[key].get("planned_time_s") is None:
            from_events[key] = event  # the first event that says what was planned, else the first
        kind = event["event"]
        if kind == topics.TaskEventKind.START.value:
            started.setdefault(key, float(event["time_s"]))
        elif kind == topics.TaskEventKind.DONE.value and key not in done:
            done[key] = event

    # a dropped task is a planned-but-never-executed row too (a new target no plan could take has no plan of its own)
    dropped = {(e["target"], e["task"]) for e in run.tasks if e["event"] == topics.TaskEventKind.DROPPED.value}
    keys = sorted(set(planned) | set(done) | dropped | {k for k, e in from_events.items() if e.get("planned_time_s") is not None},
                  key=_task_sort_key)
    executed: dict[tuple[str, str], float] = {}
    for key, event in done.items():
        value = event.get("executed_s")
        executed[key] = float(value if value is not None else event["time_s"])

    losses = loss_times(run, done)
    endurance_ends = endurance_ends_s(run)
    grounds = ground_alts_m(run)
    rows: list[TaskRow] = []
    for key in keys:
        target, task = key
        plan = planned.get(key)
        event = from_events.get(key, {})
        if plan is not None:
            vehicle, planned_time_s, triangle = plan.vehicle, plan.time_s, plan.triangle
        else:
            vehicle = event.get("vehicle", "")
            planned_time_s = event.get("planned_time_s")
            fuzzy = event.get("planned_s")
            triangle = tuple(float(x) for x in fuzzy) if fuzzy is not None else None  # type: ignore[assignment]
        executed_s = executed.get(key)
        error_s = executed_s - planned_time_s if executed_s is not None and planned_time_s is not None else None
        inside = triangle[0] <= executed_s <= triangle[2] if executed_s is not None and triangle is not None else None
        # height: judged from what the done event recorded (the task item's altitude and tolerance), never recomputed
        done_event = done.get(key, {})
        planned_alt_m, executed_alt_m = _float(done_event.get("planned_alt_m")), _float(done_event.get("alt_m"))
        tolerance_m = _float(done_event.get("alt_tolerance_m"))
        alt_error_m = executed_alt_m - planned_alt_m if executed_alt_m is not None and planned_alt_m is not None else None
        inside_height = abs(alt_error_m) <= tolerance_m if alt_error_m is not None and tolerance_m is not None else None
        row = TaskRow(
            target=target,
            task=task,
            vehicle=vehicle,
            planned_time_s=planned_time_s,
            planned_s=triangle,  # type: ignore[arg-type]
            executed_s=executed_s,
            error_s=error_s,
            inside_window=inside,
            # judged from the executed times (the vehicles' clocks), not from the executive's judgement at the time it
            # read the event: a busy machine can read a successor before its predecessor
            precedence_ok=_precedence_held(key, executed, started, done, separation_s),
            executed_by=done[key]["vehicle"] if key in done else None,
            planned_alt_m=planned_alt_m,
            executed_alt_m=executed_alt_m,
            alt_error_m=alt_error_m,
            alt_tolerance_m=tolerance_m,
            inside_height=inside_height,
            leg_start_alt_m=_float(done_event.get("leg_start_alt_m")),
            turnaround=plan.turnaround if plan is not None else False,
            plan_revision=plan.revision if plan is not None else None,
            endurance_end_s=endurance_ends.get(done[key]["vehicle"]) if key in done else None,
            ground_alt_m=grounds.get(target),
        )
        if row.below_ground:
            row = dataclasses.replace(row, inside_height=False)
        if not row.on_plan and plan is not None:
            # a loss after the task was planned (and before it was done) that no newer plan of it answered
            hit = [(t, name) for name, t in losses.items()
                   if plan.published_s <= t and (executed_s is None or t <= executed_s)]
            if hit:
                row = dataclasses.replace(row, excused=f"planned before {min(hit)[1]} was lost at {min(hit)[0]:.1f} s")
        rows.append(row)

    vehicles = _vehicle_rows(run, rows)
    conflicts = height_conflicts(run)
    executed_rows = [r for r in rows if r.executed_s is not None]
    windowed = [r for r in executed_rows if r.inside_window is not None]
    heighted = [r for r in executed_rows if r.inside_height is not None]
    both = [r for r in heighted if r.inside_window is not None]
    relative = [abs(r.error_s) / r.planned_time_s for r in executed_rows if r.error_s is not None and r.planned_time_s]
    planned_times = [r.planned_time_s for r in rows if r.planned_time_s is not None]
    summary = ReportSummary(
        tasks_planned=len(rows),
        tasks_executed=len(executed_rows),
        makespan_planned_s=max(planned_times) if planned_times else None,
        makespan_executed_s=max(r.executed_s for r in executed_rows) if executed_rows else None,  # type: ignore[type-var]
        coverage=sum(1 for r in windowed if r.inside_window) / len(windowed) if windowed else None,
        median_abs_error_rel=statistics.median(relative) if relative else None,
        precedence_ok=all(r.precedence_ok for r in rows),
        replans=max(0, len(run.plans) - 1),
        height_separation_ok=not conflicts,
        height_coverage=sum(1 for r in heighted if r.inside_height) / len(heighted) if heighted else None,
        coverage_both=sum(1 for r in both if r.inside_window and r.inside_height) / len(both) if both else None,
        outside_window=sum(1 for r in executed_rows if r.inside_window is False),
        outside_height=sum(1 for r in executed_rows if r.inside_height is False),
        tasks_excused=sum(1 for r in rows if r.excused is not None),
        over_endurance=sum(1 for r in rows if r.over_endurance),
        below_ground=sum(1 for r in rows if r.below_ground),
    )
    return Report(tasks=tuple(rows), vehicles=vehicles, summary=summary, missing=run.info.missing, height_conflicts=conflicts)


def _precedence_held(
    key: tuple[str, str],
    executed: dict[tuple[str, str], float],
    started: dict[tuple[str, str], float],
    done: dict[tuple[str, str], dict[str, Any]],
    separation_s: float,
) -> bool:
    """The task began no earlier than its predecessor on the same target was done, plus the separation
    when another vehicle did the predecessor (one vehicle's own turnaround is ordered by construction)."""
    target, task = key
    if task not in topics.TASK_ORDER or key not in executed and key not in started:
        return True
    index = topics.TASK_ORDER.index(task)
    if index == 0:
        return True
    before = (target, topics.TASK_ORDER[index - 1])
    if before not in executed:
        return False  # this task happened while its predecessor never did
    began = started.get(key, executed.get(key))
    same_vehicle = key in done and done[key].get("vehicle") == done[before].get("vehicle")
    gap_s = 0.0 if same_vehicle else separation_s
    return began >= executed[before] + gap_s - PRECEDENCE_TOLERANCE_S  # type: ignore[operator]


def _vehicle_rows(run: RunLog, rows: list[TaskRow]) -> tuple[VehicleRow, ...]:
    planned_tracks: dict[str, float] = {}
    for collection in run.routes:
        for feature in collection.get("features", []):
            geometry = feature.get("geometry") or {}
            vehicle = (feature.get("properties") or {}).get("vehicle")
            if vehicle is None or geometry.get("type") != "LineString":
                continue
            coordinates = geometry.get("coordinates", [])
            planned_tracks[vehicle] = path_length_m([c[1] for c in coordinates], [c[0] for c in coordinates])
    ends: dict[str, str] = {}
    for message in run.plans:
        names = message["vehicle_names"]
        for route in message["plan"].get("routes", []):
            ends[names[route["vehicle"] - 1]] = route.get("end")
    result = []
    for name in run.vehicles:
        track: Track | None = run.tracks.get(name)
        flown = path_length_m(track.lat_deg, track.lon_deg) if track is not None else 0.0
        mine = [r for r in rows if r.vehicle == name]
        planned_times = [r.planned_time_s for r in mine if r.planned_time_s is not None]
        done_times = [r.executed_s for r in rows if r.executed_by == name and r.executed_s is not None]
        result.append(VehicleRow(
            name=name,
            planned_distance_m=planned_tracks.get(name),
            flown_distance_m=flown,
            end=ends.get(name),
            planned_time_s=max(planned_times) if planned_times else None,
            flown_time_s=max(done_times) if done_times else None,
        ))
    return tuple(result)


def _num(value: float | None, fmt: str = "{:.1f}") -> str:
    return "-" if value is None else fmt.format(value)


def format_report(report: Report) -> str:
    """The report as aligned text (mission seconds, kilometres)."""
    lines: list[str] = []
    header = ("target", "task", "vehicle", "planned s", "[l, m, u] s", "executed s", "error s", "window",
              "planned alt m", "alt error m", "height", "precedence")
    table = [header]
    for r in report.tasks:
        triangle = "-" if r.planned_s is None else "[" + ", ".join(f"{x:.1f}" for x in r.planned_s) + "]"
        vehicle = r.vehicle if r.executed_by in (None, r.vehicle) else f"{r.vehicle} (done by {r.executed_by})"
        window = "-" if r.inside_window is None else ("inside" if r.inside_window else "OUTSIDE")
        height = "-" if r.inside_height is None else ("inside" if r.inside_height else "OFF HEIGHT")
        error_m = "-" if r.alt_error_m is None else f"{r.alt_error_m:+.1f} (±{r.alt_tolerance_m:.0f})"
        table.append((r.target, r.task, vehicle, _num(r.planned_time_s), triangle,
                      "never" if r.executed_s is None else _num(r.executed_s), _num(r.error_s, "{:+.1f}"),
                      window, _num(r.planned_alt_m), error_m, height, "held" if r.precedence_ok else "BROKEN"))
    lines.append("Tasks (mission time, s; altitudes AMSL, m)")
    lines.extend(_align(table))
    lines.append("")
    lines.append("Vehicles")
    vtable = [("vehicle", "planned km", "flown km", "end", "last task planned s", "last task done s")]
    for v in report.vehicles:
        vtable.append((v.name, _num(None if v.planned_distance_m is None else v.planned_distance_m / 1000, "{:.2f}"),
                       f"{v.flown_distance_m / 1000:.2f}", v.end or "-", _num(v.planned_time_s), _num(v.flown_time_s)))
    lines.extend(_align(vtable))
    s = report.summary
    lines.append("")
    # holding precedence is not keeping to the plan: the same sentence says when tasks were not flown as planned
    off_plan = (f", but {s.outside_window} of {s.tasks_executed} executed tasks outside their window and "
                f"{s.outside_height} off their height") if s.outside_window or s.outside_height else ""
    if s.over_endurance:
        off_plan += f"{', and' if off_plan else ', but'} {s.over_endurance} done after their vehicle's endurance"
    if s.below_ground:
        off_plan += f" ({s.below_ground} below their target's ground)"
    lines.append(
        f"Summary: {s.tasks_executed}/{s.tasks_planned} tasks executed; makespan planned {_num(s.makespan_planned_s)} s, "
        f"executed {_num(s.makespan_executed_s)} s; inside the fuzzy window {_pct(s.coverage)} %, "
        f"at their height {_pct(s.height_coverage)} %, both {_pct(s.coverage_both)} %; "
        f"median |error| {_num(None if s.median_abs_error_rel is None else 100 * s.median_abs_error_rel, '{:.2f}')} %; "
        f"precedence and separation {'held' if s.precedence_ok else 'BROKEN'}{off_plan}; "
        f"heights over targets {'apart' if s.height_separation_ok else 'SHARED'}; replans {s.replans}"
    )
    if s.outside_window or s.outside_height or s.over_endurance:
        lines.append("Off plan:")
        for r in report.tasks:
            if r.executed_s is None or r.on_plan:
                continue
            what = []
            if r.inside_window is False and r.planned_s is not None:
                early = r.executed_s < r.planned_s[0]
                off_s = r.planned_s[0] - r.executed_s if early else r.executed_s - r.planned_s[2]
                what.append(f"{off_s:.1f} s {'before' if early else 'after'} its window")
            if r.alt_error_m is not None and abs(r.alt_error_m) > r.alt_tolerance_m:  # type: ignore[operator]
                what.append(f"{abs(r.alt_error_m):.0f} m {'above' if r.alt_error_m > 0 else 'below'} its height "
                            f"(tolerance {r.alt_tolerance_m:.0f} m)")
            if r.below_ground:
                what.append(f"{r.ground_alt_m - r.executed_alt_m:.0f} m below its target's ground "  # type: ignore[operator]
                            f"({r.ground_alt_m:.0f} m)")
            if r.over_endurance:
                what.append(f"{r.executed_s - r.endurance_end_s:.1f} s after its vehicle's endurance "  # type: ignore[operator]
                            f"({r.endurance_end_s:.1f} s)")
            excuse = f" [{r.excused}]" if r.excused else ""
            lines.append(f"  {r.target} {r.task} ({r.executed_by or r.vehicle}): {', '.join(what)}{excuse}")
    if s.height_coverage is None and s.tasks_executed:
        lines.append("Heights not judged: the log records no task altitudes (written before avops recorded them)")
    for c in report.height_conflicts:
        lines.append(f"Height conflict over {c.target}: {c.vehicles[0]} at {c.time_s[0]:.1f} s ({c.alt_m[0]:.0f} m) and "
                     f"{c.vehicles[1]} at {c.time_s[1]:.1f} s ({c.alt_m[1]:.0f} m)")
    if report.missing:
        lines.append(f"Note: the log is incomplete: {report.missing}")
    return "\n".join(lines)


def _pct(value: float | None) -> str:
    return _num(None if value is None else 100 * value, "{:.0f}")


def _align(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
