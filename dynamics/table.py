"""The flight-time table of FORMULATION.md: its entries, their legs timed by a method, and its JSON form."""

from __future__ import annotations

import dataclasses
import enum
import math
import random
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from typing import Callable, Iterable, Sequence

import numpy as np

from dynamics import aircraft as registry
from dynamics import dubins
from dynamics.calibration import leg_performance
from dynamics.errors import DynamicsInputError, enum_member
from dynamics.fdm import Turbulence
from dynamics.geodesy import GeoPoint
from dynamics.legs import Leg, LegTime, model_leg_time, wrap_deg
from dynamics.simulation import simulate_leg_time
from dynamics.task_geometry import Task, TaskHeights, Visit, accepted_at, is_turnaround, leg_starts
from dynamics.triangles import triangle
from planner.plan import DoneTask
from planner.problem import Problem

#: Relative margin on [l, u] per method: the model's error against JSBSim (benchmarks/flight_times.py
#: measures it) and, for simulate, a small allowance for turbulence seeds not drawn.
MODEL_MARGIN = 0.03
SIMULATE_MARGIN = 0.01
#: Extra relative margin when the model method cannot fly turbulence: per intensity.
TURBULENCE_MARGIN = {"none": 0.0, "light": 0.01, "moderate": 0.025}


class Method(enum.Enum):
    """How a leg is timed: the characterised model, or a JSBSim flight."""

    MODEL = "model"
    SIMULATE = "simulate"

    @classmethod
    def parse(cls, value: str | Method) -> Method:
        """The member for 'model' or 'simulate'; DynamicsInputError names the choices."""
        return enum_member(cls, value, "method")


@dataclass(frozen=True)
class Environment:
    """The scenario's atmosphere and how uncertain it is.

    wind_speed_m_s / wind_from_deg: the forecast steady wind (blowing FROM, degrees true);
    turbulence: 'none', 'light' or 'moderate'; each sample draws the wind speed from a normal
    around the forecast with sd `wind_speed_sd_m_s` (truncated at 0) and its direction with sd
    `wind_from_sd_deg`.
    """

    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    wind_speed_sd_m_s: float = 1.0
    wind_from_sd_deg: float = 15.0

    def __post_init__(self) -> None:
        for name in ("wind_speed_m_s", "wind_speed_sd_m_s", "wind_from_sd_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise DynamicsInputError(f"environment.{name}: expected a finite number >= 0, found {v!r}")
        if not math.isfinite(self.wind_from_deg):
            raise DynamicsInputError(f"environment.wind_from_deg: expected a finite direction, found {self.wind_from_deg!r}")
        object.__setattr__(self, "turbulence", enum_member(Turbulence, self.turbulence, "environment.turbulence").value)

    def draw(self, rng: random.Random) -> tuple[float, float]:
        """One (wind_speed_m_s, wind_from_deg) draw."""
        speed = max(0.0, rng.gauss(self.wind_speed_m_s, self.wind_speed_sd_m_s))
        return speed, (self.wind_from_deg + rng.gauss(0.0, self.wind_from_sd_deg)) % 360.0


@dataclass(frozen=True)
class VehicleStart:
    """A vehicle where a table starts it: airborne at `position` (alt MSL) with `heading_deg` (nose).

    endurance_s: time it may still fly (None: from its fuel where the aircraft model has it,
    else unlimited); altitude_slot: 1-based slot for the altitude step (None: its index + 1; keep
    the original slot when replanning so two vehicles never share a height).
    """

    name: str
    aircraft: str
    position: GeoPoint
    heading_deg: float
    endurance_s: float | None = None
    altitude_slot: int | None = None


@dataclass(frozen=True)
class TargetSite:
    """A target: name and position (altitude MSL of the ground there)."""

    name: str
    position: GeoPoint


def leg_times(
    legs: Sequence[Leg],
    method: Method | str = Method.MODEL,
    *,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> list[LegTime]:
    """Time every leg with `method` (simulate: in a pool of `workers` processes), in order.

    progress(done, total) is called as legs finish.
    """
    method = Method.parse(method)
    if method is Method.SIMULATE:
        for name in sorted({leg.aircraft for leg in legs}):
            registry.jsbsim_aircraft(name)  # refused here, before any flight, not in a worker
    total = len(legs)
    out: list[LegTime | None] = [None] * total
    if method is Method.MODEL or workers <= 1 or total <= 1:
        fn = model_leg_time if method is Method.MODEL else simulate_leg_time
        for i, leg in enumerate(legs):
            out[i] = fn(leg, leg_performance(leg.aircraft, leg.turbulence))
            if progress is not None:
                progress(i + 1, total)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(simulate_leg_time, leg, leg_performance(leg.aircraft, leg.turbulence)): i
                       for i, leg in enumerate(legs)}
            for k, fut in enumerate(as_completed(futures)):
                out[futures[fut]] = fut.result()
                if progress is not None:
                    progress(k + 1, total)
    return [o for o in out if o is not None]


@dataclass(frozen=True)
class TableEntry:
    """One entry of a table: vehicle index, task, row (start node), column (target), and per arrival
    heading considered the nominal (forecast-wind) leg and the sampled legs."""

    vehicle: int
    task: Task
    row: int
    col: int
    nominal: tuple[Leg, ...]
    samples: tuple[tuple[Leg, ...], ...]


def _dedupe_headings(headings: Iterable[float]) -> tuple[float, ...]:
    out: list[float] = []
    for h in headings:
        h = h % 360.0
        if all(abs(wrap_deg(h - o)) > 1.0 for o in out):
            out.append(h)
    return tuple(out)


def _pass_alts(heights: TaskHeights, target: GeoPoint, slot: int) -> tuple[float, ...]:
    a = heights.alt_m(target, Task.CLASSIFY, slot)
    b = heights.alt_m(target, Task.VERIFY, slot)
    return (a,) if abs(a - b) < 0.5 else (a, b)


def _flight_key(leg: Leg) -> Leg:
    """The leg as a flight: the task does not change how it is flown (its target height does)."""
    if leg.task is Task.CLASSIFY:
        return leg
    return Leg(leg.aircraft, leg.start, leg.heading_deg, leg.target, Task.CLASSIFY, leg.loop_back, leg.wind_speed_m_s,
               leg.wind_from_deg, leg.turbulence, leg.seed)


def _entry_legs(aircraft: str, start: GeoPoint, heading: float, goal: GeoPoint, task: Task, loop: bool,
                environment: Environment, draws: Sequence[tuple[float, float]], seed: int) -> tuple[Leg, tuple[Leg, ...]]:
    """The nominal leg of an entry (the forecast wind) and its sampled legs (`draws`), to the task at `goal`."""
    turb = environment.turbulence
    # the turbulence seed depends on the flight (not on the entry), so entries flying the same
    # leg (classify and verify at one height) share it; no seed matters without turbulence
    geometry = f"{aircraft}|{start}|{heading:.9f}|{goal}|{loop}"
    # the nominal leg: the forecast wind, in the scenario's turbulence (the airspeed it makes good there)
    nom = Leg(aircraft, start, heading, goal, task, loop, environment.wind_speed_m_s, environment.wind_from_deg % 360.0,
              turb, 0 if turb == "none" else zlib.crc32(f"{seed}|nominal|{geometry}".encode()) & 0x7FFFFFFF)
    samp = tuple(  # built, not dataclasses.replace'd: a table makes ~10^4 of them
        Leg(aircraft, start, heading, goal, task, loop, ws, wf, turb,
            0 if turb == "none" else zlib.crc32(f"{seed}|{s}|{geometry}".encode()) & 0x7FFFFFFF)
        for s, (ws, wf) in enumerate(draws)
    )
    return nom, samp


def table_entries(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    samples: int = 8,
    seed: int = 0,
    every_heading: bool = True,
) -> list[TableEntry]:
    """The entries of a table and the legs each is made of (what `build_table` times).

    Arrival headings considered: at a source, the vehicle's heading (it leaves on it: waits are
    flown, not loitered); at a target, the arrival heading of the leg from the vehicle's source
    and of the leg from every other target (itself reached from the source), in the forecast
    wind; with `every_heading` False only the one from the source (a replan's table, whose plan is then
    timed on its routes' own headings: `route_entries`). Start altitudes at a target: the vehicle's
    classify and verify heights there.
    """
    n = len(targets)
    rng = random.Random(seed)
    draws = [environment.draw(rng) for _ in range(samples)]
    turb = environment.turbulence
    nominal_wind = (environment.wind_speed_m_s, environment.wind_from_deg % 360.0)

    entries: list[TableEntry] = []
    for vi, veh in enumerate(vehicles):
        perf = leg_performance(veh.aircraft, turb)
        slot = veh.altitude_slot if veh.altitude_slot is not None else vi + 1
        we, wn = dubins.wind_vector_m_s(*nominal_wind)

        def legs_for(start: GeoPoint, heading: float, tgt: GeoPoint, task: Task, loop: bool) -> tuple[Leg, tuple[Leg, ...]]:
            return _entry_legs(veh.aircraft, start, heading, tgt.with_alt(heights.alt_m(tgt, task, slot)), task, loop,
                               environment, draws, seed)

        # arrival headings at each target: from this vehicle's source, and from every other target
        # (itself reached from the source), all in the forecast wind
        src = veh.position
        arrive_from_src = {
            j: model_leg_time(Leg(veh.aircraft, src, veh.heading_deg, t.position.with_alt(_pass_alts(heights, t.position, slot)[0]), Task.CLASSIFY, False, *nominal_wind, turb), perf).arrival_heading_deg
            for j, t in enumerate(targets)
        }
        arrivals: dict[int, tuple[float, ...]] = {}
        for j, t in enumerate(targets):
            hs = [arrive_from_src[j]]
            for i, ti in enumerate(targets):
                if i == j or not every_heading:
                    continue
                alt_i = _pass_alts(heights, ti.position, slot)[0]
                leg = Leg(veh.aircraft, accepted_at(ti.position.with_alt(alt_i), arrive_from_src[i], perf, we, wn), arrive_from_src[i], t.position.with_alt(_pass_alts(heights, t.position, slot)[0]), Task.CLASSIFY, False, *nominal_wind, turb)
                hs.append(model_leg_time(leg, perf).arrival_heading_deg)
            arrivals[j] = _dedupe_headings(hs)

        for j, t in enumerate(targets):
            for task in Task:
                # from the source: the known heading
                heads = (veh.heading_deg % 360.0,)
                noms, samps = [], []
                for h in heads:
                    a, b = legs_for(src, h, t.position, task, False)
                    noms.append(a)
                    samps.append(b)
                entries.append(TableEntry(vi, task, n + vi, j, tuple(noms), tuple(samps)))
                # from every target i (for attack also i == j: the turnaround)
                for i, ti in enumerate(targets):
                    if i == j and task is not Task.ATTACK:
                        continue
                    noms, samps = [], []
                    if i == j:
                        starts = [(accepted_at(ti.position.with_alt(heights.alt_m(ti.position, Task.CLASSIFY, slot)), h, perf, we, wn), h) for h in arrivals[i]]
                    else:
                        starts = [(accepted_at(ti.position.with_alt(alt), h, perf, we, wn), h) for alt in _pass_alts(heights, ti.position, slot) for h in arrivals[i]]
                    for start, h in starts:
                        a, b = legs_for(start, h, t.position, task, i == j)
                        noms.append(a)
                        samps.append(b)
                    entries.append(TableEntry(vi, task, i, j, tuple(noms), tuple(samps)))

    return entries


def build_table(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    method: Method | str = Method.MODEL,
    samples: int = 8,
    seed: int = 0,
    separation_s: float = 0.0,
    task_weight: float = 0.0,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    meta: dict | None = None,
    done: Sequence[DoneTask] = (),
    clock_s: float | None = None,
    every_heading: bool = True,
) -> Problem:
    """The flight-time table of FORMULATION.md (the planner's `Problem`, its JSON form `Problem.to_table()`;
    seconds; triangles).

    Rows: targets then the vehicles' current positions (sources); columns: targets. Each vehicle's
    matrices fill its own source row and every target row; the others are NaN (null in JSON), as are
    the classify/verify diagonals. Each vehicle's endurance is its endurance_s (or what its fuel
    gives) when any is known. `meta` carries names, positions, method, samples, seed, wind and
    the extra `meta` given. For a replanning table pass the current states as `vehicles`, the
    targets still to serve, and the already done tasks and mission clock as `done` (0-based, vehicle
    numbers in the new numbering) and `clock_s`: they are kept as given.
    Raises DynamicsInputError on bad input.
    """
    method = Method.parse(method)
    if not vehicles:
        raise DynamicsInputError("vehicles: expected at least one vehicle, found none")
    if not targets:
        raise DynamicsInputError("targets: expected at least one target, found none")
    if not (isinstance(samples, int) and samples >= 1):
        raise DynamicsInputError(f"samples: expected an integer >= 1, found {samples!r}")
    for name, value in (("separation_s", separation_s), ("task_weight", task_weight)):
        if not (math.isfinite(value) and value >= 0.0):
            raise DynamicsInputError(f"{name}: expected a finite number >= 0, found {value!r}")
    n, w = len(targets), len(vehicles)
    turb = environment.turbulence
    entries = table_entries(vehicles, targets, heights=heights, environment=environment, samples=samples, seed=seed,
                            every_heading=every_heading)

    # time every distinct leg once
    # (the task only names a leg: classify and verify at one height are one flight)
    unique: dict[Leg, int] = {}
    for e in entries:
        for leg in (*e.nominal, *(x for s in e.samples for x in s)):
            unique.setdefault(_flight_key(leg), len(unique))
    legs = list(unique)
    times = leg_times(legs, method, workers=workers, progress=progress)
    margin = (MODEL_MARGIN + TURBULENCE_MARGIN[turb]) if method is Method.MODEL else SIMULATE_MARGIN

    cells = np.full((w, len(Task), n + w, n, 3), np.nan)  # NaN: entries no route of that vehicle uses
    for e in entries:
        nom = [times[unique[_flight_key(leg)]].time_s for leg in e.nominal]
        smp = [[(times[unique[_flight_key(leg)]].time_s, times[unique[_flight_key(leg)]].passes) for leg in s] for s in e.samples]
        cells[e.vehicle, e.task, e.row, e.col] = _rounded(triangle(nom, smp, margin))
    cells.setflags(write=False)

    endurance = [_endurance_s(v) for v in vehicles]
    known = any(e is not None for e in endurance)
    table_meta = {
        **(meta or {}),
        "units": "s",
        "method": method.value,
        "samples": samples,
        "seed": seed,
        "margin": margin,
        "arrival_headings": "every" if every_heading else "source",
        "environment": {
            "wind_speed_m_s": environment.wind_speed_m_s,
            "wind_from_deg": environment.wind_from_deg,
            "turbulence": turb,
            "wind_speed_sd_m_s": environment.wind_speed_sd_m_s,
            "wind_from_sd_deg": environment.wind_from_sd_deg,
        },
        "heights": dataclasses.asdict(heights),
        "targets": [{"name": t.name, "position": _pos(t.position)} for t in targets],
        "vehicles": [
            {
                "name": v.name,
                "aircraft": v.aircraft,
                "position": _pos(v.position),
                "heading_deg": v.heading_deg,
                "altitude_slot": v.altitude_slot if v.altitude_slot is not None else i + 1,
                "endurance_s": endurance[i],
            }
            for i, v in enumerate(vehicles)
        ],
        "legs": len(legs),
        "how": (
            "each entry [l, m, u] seconds: m = median over the arrival headings considered of the leg time in the "
            "forecast wind; l, u = extremes over those headings of a normal 99% prediction interval fitted to "
            f"{samples} seeded wind/turbulence draws, widened by {margin:.1%}; times from "
            + ("characterised performance and Dubins paths in wind" if method is Method.MODEL else "JSBSim flights with avops guidance")
        ),
    }
    return Problem(
        n_targets=n, n_vehicles=w, separation=float(separation_s), task_weight=float(task_weight),
        # unknown beside known endurances: UNLIMITED_ENDURANCE_S, as the table file has always said
        endurance=tuple((UNLIMITED_ENDURANCE_S if e is None else float(e)) if known else math.inf for e in endurance),
        times=cells, done=tuple(done), clock_s=None if clock_s is None else float(clock_s), meta=table_meta,
        source=TABLE_SOURCE)


#: What a table built here is called in the planner's messages (a file's table is named by its path).
TABLE_SOURCE = "flight-time table"


def _rounded(triangle: tuple[float, float, float]) -> tuple[float, float, float]:
    """A triangle to the millisecond, as the table file writes it (a table and its file plan alike)."""
    l, m, u = triangle
    return round(l, 3), round(m, 3), round(u, 3)


@dataclass(frozen=True)
class RouteStop:
    """One visit of a planned route in a table's numbering: the target (0-based), the task, the plan's time (s)."""

    target: int
    task: Task
    planned_time_s: float | None = None


RouteKey = tuple[int, Task, int, int]  # (vehicle, task, row, column) of a table entry, as `by_vehicle` holds it


def route_entries(
    vehicles: Sequence[VehicleStart],
    targets: Sequence[TargetSite],
    routes: Sequence[Sequence[RouteStop]],
    *,
    heights: TaskHeights = TaskHeights(),
    environment: Environment = Environment(),
    samples: int = 8,
    seed: int = 0,
    start_time_s: float = 0.0,
    sources: bool = False,
) -> dict[RouteKey, tuple[float, float, float]]:
    """The entries planned routes fly from a target, each leg timed from where and on what nose heading its
    route starts it (`task_geometry.leg_starts`: the previous visit's acceptance, after that leg's waits, detours
    and loops), not over the arrival headings a table can foresee there (a T-6's 1 km turns make a leg's time
    depend on that heading by half a minute). `routes[v]` is vehicle v's route (the table's vehicles and targets,
    in its order); legs from a source are left out (the table's own entry starts on the vehicle's heading) unless
    `sources` (a fleet that is not where its table started it: a late replan). The
    model method and the table's wind and turbulence draws (same `samples`, `seed`): a triangle as `build_table`
    makes one, over the one heading. Raises DynamicsInputError on a route of an unknown vehicle or target."""
    if len(routes) > len(vehicles):
        raise DynamicsInputError(f"routes: expected at most {len(vehicles)} (one per vehicle), found {len(routes)}")
    rng = random.Random(seed)
    draws = [environment.draw(rng) for _ in range(samples)]
    wanted: list[tuple[RouteKey, Leg, tuple[Leg, ...]]] = []
    for vi, (veh, stops) in enumerate(zip(vehicles, routes)):
        if any(not 0 <= stop.target < len(targets) for stop in stops):
            raise DynamicsInputError(f"routes[{vi}]: a target outside 0..{len(targets) - 1}")
        slot = veh.altitude_slot if veh.altitude_slot is not None else vi + 1
        perf = leg_performance(veh.aircraft, environment.turbulence)
        visits = [Visit(targets[s.target].position, s.task, heights.alt_m(targets[s.target].position, s.task, slot),
                        s.planned_time_s) for s in stops]
        starts = leg_starts(veh.position, veh.heading_deg, visits, perf, environment.wind_speed_m_s,
                            environment.wind_from_deg, start_time_s)
        for q in range(0 if sources else 1, len(stops)):
            (start, heading), visit = starts[q], visits[q]
            nom, samp = _entry_legs(veh.aircraft, start, heading, visit.target.with_alt(visit.alt_m), visit.task,
                                    q > 0 and is_turnaround(visits[q - 1], visit), environment, draws, seed)
            row = stops[q - 1].target if q else len(targets) + vi  # a source's row follows the targets'
            wanted.append(((vi, stops[q].task, row, stops[q].target), nom, samp))
    unique: dict[Leg, int] = {}
    for _, nom, samp in wanted:
        for leg in (nom, *samp):
            unique.setdefault(_flight_key(leg), len(unique))
    times = leg_times(list(unique), Method.MODEL)
    margin = MODEL_MARGIN + TURBULENCE_MARGIN[environment.turbulence]

    def timed(leg: Leg) -> LegTime:
        return times[unique[_flight_key(leg)]]

    return {key: triangle([timed(nom).time_s], [[(timed(x).time_s, timed(x).passes) for x in samp]], margin)
            for key, nom, samp in wanted}


def with_route_entries(table: Problem, entries: dict[RouteKey, tuple[float, float, float]]) -> Problem:
    """`table` (build_table's) with `entries` (`route_entries`) in place of its own; its meta counts them."""
    cells = table.times.copy()
    for (v, task, row, col), tri in entries.items():
        cells[v, task, row, col] = _rounded(tri)
    cells.setflags(write=False)
    return replace(table, times=cells, meta={**(table.meta or {}), "route_entries": len(entries)})


#: Endurance written for a vehicle whose endurance is unknown when others' are known (seconds).
UNLIMITED_ENDURANCE_S = 1.0e6


def _endurance_s(vehicle: VehicleStart) -> float | None:
    if vehicle.endurance_s is not None:
        if not (math.isfinite(vehicle.endurance_s) and vehicle.endurance_s >= 0.0):
            raise DynamicsInputError(f"vehicle {vehicle.name!r}: endurance_s: expected a number >= 0, found {vehicle.endurance_s!r}")
        return float(vehicle.endurance_s)
    fuel = registry.performance(vehicle.aircraft).endurance_s  # full tanks at cruise; 0 if no fuel model
    return float(fuel) if fuel > 0.0 else None


def _pos(p: GeoPoint) -> dict:
    return {"lat_deg": p.lat_deg, "lon_deg": p.lon_deg, "alt_m": p.alt_m}

