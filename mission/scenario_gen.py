"""Seeded random scenarios: `generate_scenario(seed)` draws a whole scenario TOML from the distribution of issue 13.

Usage::

    from mission.scenario_gen import generate_scenario
    text = generate_scenario(3)                          # the TOML of scenario "gen-3"
    text = generate_scenario(3, targets=2, vehicles=4, aircraft=["c172p", "J3Cub"])
    sc = mission.scenario.parse_scenario(text)           # always valid

The distribution (one `random.Random(seed)`, never global state: same seed, same text):

- 1-5 targets. With two or more, two of them lie exactly `spread` apart (2-15 km) and the others
  inside the circle with that diameter, so the largest distance between two targets is the spread;
  targets are at least 500 m apart. A single target still gets a spread: it sets the area where a
  new target may appear.
- n + 1 to min(2n + 2, 10) vehicles, each of an aircraft drawn from the registry (or `aircraft`),
  each 2-15 km from its nearest target, any heading. Vehicles are listed by the aircraft's height
  limit (lowest first), so the aircraft with the lowest limit flies the lowest altitude slots.
- Target ground heights 0-2000 m AMSL: a regional height plus up to +-300 m of relief per target.
- Each vehicle starts 0-1000 m above or below its classify height over its nearest target
  (`TaskHeights.alt_m`, its slot's height), and at least 150 m above the highest ground of the
  scenario (every target, a new one included: there is no terrain model, so that is the ground
  within reach).
- Wind 0 to 40 % of the slowest cruise airspeed of the scenario's aircraft (capped at the
  scenario schema's 25 m/s), from any direction; turbulence none, light or moderate. One seed in
  five is calm: wind 0, turbulence none, no events.
- Separation 3-20 s, task weight 0-1, objective makespan, method model, a sink 1-3 km beyond the
  target area at the highest ground + the classify height.
- `lose_vehicle` in 15 % and `new_target` in 15 % of seeds (independently, never in a calm
  seed), at 30-60 % of a rough makespan estimate (the latest target's earliest straight-line or
  climb/descent time from its nearest vehicle, at cruise in still air, plus two separations): the
  event falls inside the mission. A new target lies inside the target area, 500 m from the others.
- Endurance in 30 % of seeds: the vehicles that could reach a target soonest (the most useful to
  the plan) get `endurance_s` = 1.0-1.4 x a rough time of their first pass over their nearest
  target (straight line or height change, plus half a turn circle): about room for that pass, rarely
  for the turnaround or a second target after it. Vehicles enough to fly every task without them (n + 1, one more for a loss and
  one more for a new target) stay unlimited, so the plan stays feasible.

Altitude limits (measured with JSBSim 1.3.3 and avops guidance, calm air, cruise TAS): at an
altitude h the aircraft must trim level at its cruise true airspeed, climb *into* h at its guidance
climb rate (the model's assumption) and hold h in a bank-limit turn. J3Cub: holds to 2100 m
(1.49 m/s of 1.5 climbing into 2100 m; 1.48 into 2150 m; no trim at 2200 m; the characterised
climb from 2000 m to 2300 m is 1.19 m/s); c172p: holds to 2400 m (2.98 of 3.0 m/s; 2.74 into
2500 m, 1.87 into 2600 m, no trim at 2800 m); t6texan2: holds at 4000 m (6.0 m/s, throttle 0.59);
aerosonde: holds at 4000 m (2.50 of 2.5 m/s climbing into it, a bank-limit turn within 0.3 m and
0.07 m/s, throttle 0.78-0.80); x8: holds at 4000 m (2.00 of 2.0 m/s, turn within 0.5 m, throttle
0.15-0.17). Those were measured at 47 N. Far from the equator the rudderless x8's start can fail
JSBSim's full trim at any of these heights (seed 46: 59.2 N, 2499 m, a 6.3 m/s tail wind): that is no
height limit, and Fdm.start_trimmed's longitudinal trim starts it (tests/test_scenario_gen_trims.py:
every start of seeds 0-59 and each aircraft's corners of the distribution trim).
Down low all three trim and hold 30 m above JSBSim's sea-level ground (J3Cub in moderate
turbulence within 13 m). So the generator keeps every height an aircraft flies (its start, its
task heights at its slot, its sink loiter) at or below HEIGHT_LIMIT_M: 2000 m J3Cub, 2400 m c172p,
4000 m t6texan2, aerosonde and x8. The ground is therefore capped at the lowest, over the fleet, of the limit less
the classify height at its slot (200 m, raised to 30 m per vehicle above the attack height in a fleet of
more than 5: `TaskHeights`' bands) less 30 m per slot above the first: 1800 m with a J3Cub in slot 1 of
up to 5 vehicles (1710 m with J3Cubs in slots 1-4), 1800 m with a c172p in slot 10 of 10.
"""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from typing import Sequence

from dynamics.aircraft import Aircraft, aircraft_names, get_aircraft
from dynamics.errors import DynamicsInputError
from dynamics.geodesy import GeoPoint, LocalFrame
from dynamics.task_geometry import Task, TaskHeights
from mission.errors import ScenarioError
from mission.scenario import (
    EnvironmentSection, LoseVehicle, Method, NewTarget, Objective, PlannerSection, Position, Scenario, Target,
    TasksSection, TurbulenceLevel, Vehicle, scenario_to_toml,
)

#: The highest altitude (AMSL) at which each aircraft's characterised performance holds (see the
#: module docstring for the measurements); an aircraft missing here is kept to its cruise altitude.
HEIGHT_LIMIT_M = {"J3Cub": 2000.0, "c172p": 2400.0, "t6texan2": 4000.0, "aerosonde": 4000.0, "x8": 4000.0}

MIN_TARGETS, MAX_TARGETS = 1, 5
MAX_VEHICLES = 10
SPREAD_M = (2000.0, 15000.0)            # largest distance between two targets
START_DISTANCE_M = (2000.0, 15000.0)    # from a vehicle to its nearest target
MIN_TARGET_GAP_M = 500.0
GROUND_M = (0.0, 2000.0)                # target ground heights AMSL
RELIEF_M = 300.0                        # +- around the scenario's regional ground height
START_OFFSET_M = 1000.0                 # start altitude within this of the vehicle's task height
GROUND_CLEARANCE_M = 150.0              # starts at least this above the highest ground
WIND_FRACTION = 0.4                     # of the slowest cruise airspeed
WIND_MAX_M_S = 25.0                     # the scenario schema's bound
SEPARATION_S = (3.0, 20.0)
P_CALM = 0.2
P_EVENT = 0.15                          # of all seeds, each of lose_vehicle and new_target
P_ENDURANCE = 0.3
EVENT_FRACTION = (0.3, 0.6)             # of the rough makespan estimate
ENDURANCE_FACTOR = (1.0, 1.4)           # of the rough time of the first pass over the nearest target

_G_M_S2 = 9.80665
# positions are written to 1e-7 deg (~1 cm) and heights to 0.1 m: the text does not depend on the
# last bits of the machine's floating point, and distances drawn 5 m inside their ranges stay inside
_EDGE_M = 5.0


class GeneratorInputError(ScenarioError):
    """Raised when a generator argument is out of range; `option` names it (targets, vehicles, aircraft, seed)."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message


@dataclass(frozen=True)
class _Flyer:
    """What the estimates need of an aircraft: its registry operating point (not the characterised
    figures, so the text does not change when the performance data are regenerated)."""

    tas_m_s: float
    climb_m_s: float
    sink_m_s: float
    turn_radius_m: float
    limit_m: float

    @classmethod
    def of(cls, ac: Aircraft) -> _Flyer:
        radius = ac.cruise_tas_m_s ** 2 / (_G_M_S2 * math.tan(math.radians(ac.bank_limit_deg)))
        return cls(ac.cruise_tas_m_s, ac.climb_rate_m_s, ac.sink_rate_m_s, radius, HEIGHT_LIMIT_M.get(ac.name, ac.cruise_alt_m))


def height_limit_m(aircraft: str) -> float:
    """The highest altitude AMSL the generator lets `aircraft` fly (HEIGHT_LIMIT_M, else its cruise altitude)."""
    ac = get_aircraft(aircraft)
    return HEIGHT_LIMIT_M.get(ac.name, ac.cruise_alt_m)


def vehicle_range(targets: int) -> tuple[int, int]:
    """The vehicle counts allowed with `targets` targets: n + 1 to min(2n + 2, 10)."""
    return targets + 1, min(2 * targets + 2, MAX_VEHICLES)


def _check_int(option: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise GeneratorInputError(option, f"expected an integer in {lo}..{hi}, found {value!r}")
    return value


def _aircraft_pool(aircraft: Sequence[str] | None) -> list[str]:
    if aircraft is None:
        return aircraft_names()
    if isinstance(aircraft, str):
        aircraft = [aircraft]
    names = []
    for name in aircraft:
        try:
            names.append(get_aircraft(name).name)
        except DynamicsInputError as exc:
            text = str(exc)
            raise GeneratorInputError("aircraft", text[len("aircraft: "):] if text.startswith("aircraft: ") else text) from None
    if not names:
        raise GeneratorInputError("aircraft", f"expected at least one of {', '.join(aircraft_names())}, found none")
    return sorted(set(names), key=str.lower)


def _round_in(x: float, lo: float, hi: float, digits: int = 1) -> float:
    """x rounded to `digits` decimals, kept inside [lo, hi] rounded inward."""
    q = 10.0 ** digits
    return min(max(round(x, digits), math.ceil(lo * q) / q), math.floor(hi * q) / q)


@dataclass(frozen=True)
class _Spot:
    """A point of the scenario in the local plane around its centre (metres east, north) at alt_m AMSL."""

    east_m: float
    north_m: float
    alt_m: float = 0.0

    def gap_m(self, other: _Spot) -> float:
        return math.hypot(self.east_m - other.east_m, self.north_m - other.north_m)

    def moved(self, bearing_deg: float, dist_m: float) -> _Spot:
        b = math.radians(bearing_deg)
        return _Spot(self.east_m + dist_m * math.sin(b), self.north_m + dist_m * math.cos(b), self.alt_m)

    def at(self, alt_m: float) -> _Spot:
        return _Spot(self.east_m, self.north_m, alt_m)


def _in_disc(rng: random.Random, radius_m: float, others: list[_Spot]) -> _Spot:
    """A point uniform in the disc around the centre, MIN_TARGET_GAP_M from `others` (rejection; roomy discs)."""
    for _ in range(100000):
        p = _Spot(0.0, 0.0).moved(rng.uniform(0.0, 360.0), radius_m * math.sqrt(rng.random()))
        if all(p.gap_m(o) >= MIN_TARGET_GAP_M + _EDGE_M for o in others):
            return p
    raise AssertionError("no room for a target")  # unreachable: 6 points 500 m apart fit any 2 km disc


def _reach_s(f: _Flyer, start: _Spot, task_alt_m: float, site: _Spot) -> float:
    """A rough time from `start` to a pass at `task_alt_m` over `site`: the straight line at cruise in
    still air or the height change at the guidance's rate, whichever is longer (no turns)."""
    dh = task_alt_m - start.alt_m
    vertical = abs(dh) / (f.climb_m_s if dh > 0.0 else f.sink_m_s)
    return max(start.gap_m(site) / f.tas_m_s, vertical)


def generate_scenario(
    seed: int,
    *,
    targets: int | None = None,
    vehicles: int | None = None,
    aircraft: Sequence[str] | None = None,
) -> str:
    """The TOML text of scenario `gen-<seed>`, drawn from the module's distribution (valid for
    mission.scenario.parse_scenario). `targets` (1-5), `vehicles` (n + 1 to min(2n + 2, 10)) fix
    those counts; `aircraft` restricts the registry's aircraft drawn from. GeneratorInputError
    (a ScenarioError, exit code 2) names a bad argument."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise GeneratorInputError("seed", f"expected an integer >= 0, found {seed!r}")
    if targets is not None:
        _check_int("targets", targets, MIN_TARGETS, MAX_TARGETS)
    pool = _aircraft_pool(aircraft)
    rng = random.Random(seed)

    # classes first, so that --targets/--vehicles do not change which classes a seed has
    calm = rng.random() < P_CALM
    lose = not calm and rng.random() < P_EVENT / (1.0 - P_CALM)
    new = not calm and rng.random() < P_EVENT / (1.0 - P_CALM)
    endurance = rng.random() < P_ENDURANCE

    n_drawn = rng.randint(MIN_TARGETS, MAX_TARGETS)
    n = n_drawn if targets is None else targets
    w_lo, w_hi = vehicle_range(n)
    if vehicles is not None:
        w = _check_int("vehicles", vehicles, w_lo, w_hi)
    else:
        # room for the spare vehicles a loss, a new target and endurance limits need
        w = rng.randint(min(w_hi, w_lo + lose + new + endurance), w_hi)
    kinds = [rng.choice(pool) for _ in range(w)]
    kinds.sort(key=lambda k: (height_limit_m(k), k.lower()))  # lowest limit -> lowest slots
    flyers = [_Flyer.of(get_aircraft(k)) for k in kinds]
    heights = TaskHeights(slots=w)  # the defaults' bands, raised clear of each other for this fleet

    # every task height of every slot within its aircraft's limit (the sink loiter is lower)
    sea = GeoPoint(0.0, 0.0, 0.0)
    ground_cap = min([GROUND_M[1]] + [f.limit_m - max(heights.alt_m(sea, t, slot) for t in Task) for slot, f in enumerate(flyers, 1)])
    if ground_cap < GROUND_M[0]:  # not with the registry's aircraft: the lowest limit is 2000 m
        raise GeneratorInputError("aircraft", f"expected aircraft that fly {GROUND_M[0] - ground_cap:.0f} m higher, found {', '.join(sorted(set(kinds)))}")

    # the area: the targets in the plane around a centre away from the poles and the antimeridian
    spread = rng.uniform(SPREAD_M[0] + _EDGE_M, SPREAD_M[1] - _EDGE_M)
    axis = rng.uniform(0.0, 360.0)
    origin = _Spot(0.0, 0.0)
    sites = [origin.moved(axis, spread / 2.0), origin.moved(axis + 180.0, spread / 2.0)] if n >= 2 else [origin]
    while len(sites) < n:
        sites.append(_in_disc(rng, spread / 2.0 - _EDGE_M, sites))
    regional = rng.uniform(GROUND_M[0], ground_cap)

    def ground() -> float:
        return _round_in(regional + rng.uniform(-RELIEF_M, RELIEF_M), GROUND_M[0], ground_cap)

    sites = [p.at(ground()) for p in sites]
    new_site = _in_disc(rng, spread / 2.0 - _EDGE_M, sites).at(ground()) if new else None
    top_ground = max(p.alt_m for p in sites + ([new_site] if new_site else []))

    def task_alt(site: _Spot, task: Task, slot: int) -> float:
        return heights.alt_m(GeoPoint(0.0, 0.0, site.alt_m), task, slot)

    # the fleet: 2-15 km from the nearest target, 0-1000 m off its classify height there
    starts: list[_Spot] = []
    nearest: list[_Spot] = []
    headings: list[float] = []
    for slot, f in enumerate(flyers, 1):
        for _ in range(100000):
            p = rng.choice(sites).moved(rng.uniform(0.0, 360.0), rng.uniform(START_DISTANCE_M[0] + _EDGE_M, START_DISTANCE_M[1] - _EDGE_M))
            if min(p.gap_m(q) for q in sites) >= START_DISTANCE_M[0] + _EDGE_M:
                break
        else:
            raise AssertionError("no start 2 km from every target")  # unreachable: most of the ring is clear
        nearest.append(min(sites, key=p.gap_m))
        home = task_alt(nearest[-1], Task.CLASSIFY, slot)
        lo = max(home - START_OFFSET_M, top_ground + GROUND_CLEARANCE_M)
        hi = min(home + START_OFFSET_M, f.limit_m)
        starts.append(p.at(_round_in(rng.uniform(lo, hi), lo, hi)))
        headings.append(round(rng.uniform(0.0, 360.0), 1) % 360.0)

    slowest = min(f.tas_m_s for f in flyers)
    if calm:
        wind, wind_from, turbulence = 0.0, 0.0, TurbulenceLevel.NONE
    else:
        wind_max = min(WIND_FRACTION * slowest, WIND_MAX_M_S)
        wind = _round_in(rng.uniform(0.0, wind_max), 0.1, wind_max)  # 0 only in a calm seed
        wind_from = round(rng.uniform(0.0, 360.0), 1) % 360.0
        turbulence = rng.choice(list(TurbulenceLevel))
    separation = round(rng.uniform(*SEPARATION_S), 1)
    task_weight = round(rng.uniform(0.0, 1.0), 3)
    sink = origin.moved(rng.uniform(0.0, 360.0), spread / 2.0 + rng.uniform(1000.0, 3000.0)).at(
        round(top_ground + max(heights.agl_m(t) for t in Task), 1))

    # rough makespan: the latest target's earliest first pass by any vehicle, then two separations
    first_pass = [[_reach_s(f, p, task_alt(q, Task.CLASSIFY, slot), q) for q in sites]
                  for slot, (f, p) in enumerate(zip(flyers, starts), 1)]
    makespan = max(min(row[j] for row in first_pass) for j in range(n)) + 2.0 * separation
    names = [f"uav{i}" for i in range(1, w + 1)]
    events: list[tuple[float, str, object]] = []
    if lose:
        events.append((round(rng.uniform(*EVENT_FRACTION) * makespan, 1), "lose_vehicle", rng.choice(names)))
    if new_site is not None:
        events.append((round(rng.uniform(*EVENT_FRACTION) * makespan, 1), "new_target", new_site))
    events.sort(key=lambda e: e[0])

    limits: dict[int, float] = {}
    spare = w - (n + 1 + lose + new)
    if endurance and spare >= 1:
        # the vehicles that can be first over a target soonest: those the plan wants most
        soonest = sorted((min(row), i) for i, row in enumerate(first_pass))
        for _, i in soonest[: rng.randint(1, spare)]:
            f, p, q = flyers[i], starts[i], nearest[i]
            # about its first pass over the nearest target (half a turn circle to face it): room for
            # that pass, rarely for the turnaround or a second target after it
            first_s = _reach_s(f, p, task_alt(q, Task.CLASSIFY, i + 1), q) + math.pi * f.turn_radius_m / f.tas_m_s
            limits[i] = float(math.ceil(first_s * rng.uniform(*ENDURANCE_FACTOR)))

    # to WGS-84 last: the draws above do not depend on the geodesy's last bits
    centre = GeoPoint(rng.uniform(-60.0, 60.0), rng.uniform(-170.0, 170.0), 0.0)
    frame = LocalFrame(centre)

    def position(p: _Spot) -> Position:
        g = frame.from_enu(p.east_m, p.north_m)
        return Position(lat_deg=round(g.lat_deg, 7), lon_deg=round(g.lon_deg, 7), alt_m=p.alt_m)

    def event(time_s: float, kind: str, what: object) -> LoseVehicle | NewTarget:
        if kind == "lose_vehicle":
            return LoseVehicle(time_s=time_s, kind="lose_vehicle", vehicle=str(what))
        return NewTarget(time_s=time_s, kind="new_target", target=Target(name=f"t{n + 1}", position=position(what)))  # type: ignore[arg-type]

    scenario = Scenario(
        name=f"gen-{seed}",
        planner=PlannerSection(objective=Objective.MAKESPAN, task_weight=task_weight, separation_s=separation),
        environment=EnvironmentSection(
            wind_speed_m_s=wind, wind_from_deg=wind_from, turbulence=turbulence, seed=seed, method=Method.MODEL,
        ),
        tasks=TasksSection(**{k: v for k, v in dataclasses.asdict(heights).items() if k != "slots"}, sink=position(sink)),
        vehicles=tuple(
            Vehicle(name=names[i], aircraft=kinds[i], position=position(starts[i]), heading_deg=headings[i],
                    endurance_s=limits.get(i))
            for i in range(w)
        ),
        targets=tuple(Target(name=f"t{j + 1}", position=position(p)) for j, p in enumerate(sites)),
        events=tuple(event(*e) for e in events),
    )
    classes = ["calm" if calm else f"wind {wind:g} m/s, turbulence {turbulence.value}"]
    classes += [e[1] for e in events] + (["endurance"] if limits else [])
    flags = "".join(f" --{k} {v}" for k, v in (("targets", targets), ("vehicles", vehicles)) if v is not None)
    if aircraft is not None:
        flags += f" --aircraft {','.join(pool)}"
    header = f"# avops scenario generate --seed {seed}{flags}\n# {n} targets, {w} vehicles; {'; '.join(classes)}\n"
    return header + scenario_to_toml(scenario)
