"""How avops run shapes missions to its aircraft: the missions of a plan, the pacing floor and top, the hold distance, and a plan timed on its routes' own headings."""

from __future__ import annotations

import logging
from collections.abc import Collection

from dynamics.aircraft import get_aircraft, performance
from dynamics.flight_time import RouteStop, TargetSite, VehicleStart, leg_performance, route_entries, with_route_entries
from mission.executive import DECEL_M_S2, slowest_arrival_s
from mission.items import AttackEnd, MissionOptions, VehicleMission, build_missions
from mission.scenario import Position, Scenario, Target, environment_model, task_heights, vehicle_starts
from planner import Plan, PlannerError, Problem, Settings, solve, time_routes
from planner.plan import FleetPlan

log = logging.getLogger(__name__)

ROUTE_TIMINGS = 3  # rounds of timing a plan's legs on its routes' own headings (timed_on_routes)
SOLVES_ON_ROUTES = 2  # solves again on a table so timed, when the routes keep no schedule on their own legs
# a vehicle keeps the table's legs when they so timed would make it wait more at its departure than in the solved plan,
# by more than this and more than this share of what slowing to its pacing floor over its first leg absorbs
WAIT_GROWTH_S = 1.0
PACING_SHARE = 0.5


def start_positions(sc: Scenario) -> dict[str, tuple[float, float, float]]:
    """Where each vehicle's first mission starts, (lat, lon, alt AMSL): an autopilot's at its position (on the
    ground there, its mission takes off first), a simulated one's where its table row starts (`vehicle_starts`):
    `avops vehicle` cannot take off, so one the scenario puts on the ground starts where its takeoff would end,
    which is where its mission clock starts."""
    starts = {s.name: s.position for s in vehicle_starts(sc)}
    return {v.name: (v.position.lat_deg, v.position.lon_deg, v.position.alt_m if v.autopilot is not None
                     else starts[v.name].alt_m) for v in sc.vehicles}


def mission_scenario(sc: Scenario, positions: dict[str, tuple[float, float, float]], headings: dict[str, float],
                     targets: dict[str, tuple[float, float, float]], on_ground: bool) -> Scenario:
    """`sc` as its missions are built now: vehicles at `positions` on `headings` (their current ones when
    replanning, airborne), on the ground there only when `on_ground` (the first plan's: its mission takes off first;
    `avops vehicle` always starts airborne) and the scenario puts an autopilot there on the ground; `targets` (the
    scenario's and those events added)."""
    def pos(p: tuple[float, float, float]) -> Position:
        # telemetry, not a file: built as it is (model_construct), no range checks
        return Position.model_construct(lat_deg=p[0], lon_deg=p[1], alt_m=p[2])
    vehicles = tuple(v.model_copy(update={"position": pos(positions[v.name]), "heading_deg": headings[v.name],
                                          "on_ground": on_ground and v.on_ground and v.autopilot is not None})
                     for v in sc.vehicles)
    return sc.model_copy(update={"vehicles": vehicles,
                                 "targets": tuple(Target.model_construct(name=n, position=pos(p)) for n, p in targets.items())})


def run_missions(sc: Scenario, plan: FleetPlan, positions: dict[str, tuple[float, float, float]],
                 headings: dict[str, float], targets: dict[str, tuple[float, float, float]], live: Collection[str],
                 on_ground: bool) -> dict[str, VehicleMission]:
    """One mission per `live` vehicle of `sc`, flown from `positions` on `headings` as the one flight geometry has it
    (`dynamics.task_geometry`: the plan's waits are flown, not loitered). `avops vehicle` ends an attack
    in flight termination; an autopilot that refuses it gets a loiter (the dispatcher's fallback)."""
    scenario = mission_scenario(sc, positions, headings, targets, on_ground)
    vehicles = [v for v in sc.vehicles if v.name in live]
    opts = MissionOptions(
        attack_end=AttackEnd.TERMINATE,
        # each aircraft loiters on its own circle (a c172p cannot fly ArduPilot's 80 m default)
        vehicle_loiter_radius_m={v.name: get_aircraft(v.aircraft).loiter_radius_m for v in vehicles},
    )
    built = build_missions(plan, scenario, opts)
    return {v.name: built[v.name] for v in vehicles}


def route_stops(plan: Plan, vehicles: int, shift_s: float = 0.0) -> list[list[RouteStop]]:
    """Each of `vehicles` vehicles' route in `plan` as the stops `route_entries` times, on a clock `shift_s` later
    than the plan's (a route-less vehicle has none)."""
    routes: list[list[RouteStop]] = [[] for _ in range(vehicles)]
    for r in plan.routes:
        routes[r.vehicle] = [RouteStop(x.target, x.task, x.time - shift_s) for x in r.visits]
    return routes


def timed_on_routes(sc: Scenario, settings: Settings, plan: Plan, table: Problem, vehicles: list[VehicleStart],
                    sites: list[TargetSite], solves: int = SOLVES_ON_ROUTES) -> tuple[Plan, Problem]:
    """`plan` (solved with `settings` on `table`, of `sc`'s `vehicles` and `sites`) with each leg from a target timed
    as its route flies it (dynamics.flight_time.route_entries: from that route's own arrival heading, not the blend
    of the headings the table foresees there), and the table so timed; the missions fly the same geometry.

    A vehicle whose legs so timed would wait longer at its departure than in `plan`, by more than pacing can absorb
    over its first leg (PACING_SHARE of it), keeps the table's legs: a plan has no slack en route (FORMULATION.md),
    so a precedence later in its route that its shorter legs reach too soon becomes a wait at its first task, which
    an aircraft may have no way to fly there (seed 43: a T-6 cannot lose 10 s on a 29 s leg, slowing to its floor
    gains 3.5 s there, no detour fits, a hold costs a loop); with the table's longer legs the executive spends it by
    pacing along the whole route. On a long first leg the wait is flown there (seed 28: 21 s on a T-6's 128 s,
    where slowing gains 45 s; on the table's legs it came 21 s early to a verify, was held and looped). A wait changes the heading the next leg starts on, so the
    timing is repeated until the legs repeat (ROUTE_TIMINGS rounds at most).

    Routes that keep no schedule on their own legs (an endurance the longer ones break) are not flown as solved: the
    plan is solved again on the table with those legs (at most `solves` times), and its routes timed in turn (seed 17:
    a T-6's classify leg takes 131 s as its route flies it, 90 s on the table's blend of headings; the attack behind
    it, due at 238 s, then fell after its attacker's 255 s endurance, so the fleet flew the table's times and came
    50 s late). A simulated table is left as it is (its legs are JSBSim flights)."""
    meta = table.meta or {}
    if meta.get("method") != "model":
        return plan, table
    delay = {d.vehicle: d.delay for d in plan.departures}
    timed, timed_table, last = plan, table, None
    for _ in range(ROUTE_TIMINGS):
        entries = route_entries(vehicles, sites, route_stops(timed, len(vehicles)), heights=task_heights(sc),
                                environment=environment_model(sc), samples=meta["samples"], seed=meta["seed"])
        rounded = {k: tuple(round(x, 1) for x in v) for k, v in entries.items()}
        if rounded == last:
            break
        last = rounded
        kept = set(range(len(vehicles)))
        while True:
            mine = {k: v for k, v in entries.items() if k[0] in kept}
            candidate_table = with_route_entries(table, mine)
            candidate = time_routes(candidate_table, settings, plan, f"timed on its routes' own arrival headings ({len(mine)} legs from "
                                    f"targets); status, bound and gap are of the solve on the table before, objective "
                                    f"{plan.objective:.6g} there")
            waiting = {d.vehicle for d in candidate.departures
                       if d.delay - delay.get(d.vehicle, 0.0) > max(WAIT_GROWTH_S, PACING_SHARE * _pacing_slack_s(
                           vehicles[d.vehicle].aircraft, _first_leg_s(candidate, d.vehicle, d.delay), sc))} \
                if candidate is not None else set()
            if not waiting & kept:
                break
            kept -= waiting
        if candidate is None:
            honest = with_route_entries(table, entries)
            try:
                again = solve(honest, settings) if solves else None
            except PlannerError as exc:
                log.warning("the plan's routes keep no schedule on their own legs and no plan was found on those "
                            "legs (%s): flying the plan as solved", exc)
                again = None
            if again is None:
                break  # fly the plan as solved
            return timed_on_routes(sc, settings, again, honest, vehicles, sites, solves - 1)
        timed, timed_table = candidate, candidate_table
    return timed, timed_table


def _first_leg_s(plan: Plan, vehicle: int, delay_s: float) -> float:
    route = next(r for r in plan.routes if r.vehicle == vehicle)
    return route.visits[0].time - delay_s if route.visits else 0.0


def _pacing_slack_s(aircraft: str, leg_s: float, sc: Scenario) -> float:
    """How much longer a leg flown in `leg_s` at cruise lasts when the aircraft slows down to its pacing floor
    from its start (at the executive's deceleration), in calm air."""
    cruise = leg_performance(aircraft, sc.environment.turbulence.value).tas_m_s
    return slowest_arrival_s(cruise * leg_s, cruise, 0.0, pacing_floor_m_s(aircraft), DECEL_M_S2) - leg_s


def pacing_floor_m_s(aircraft: str) -> float:
    """The slowest airspeed the executive paces an aircraft to: 5 % above its minimum airspeed."""
    return 1.05 * get_aircraft(aircraft).min_tas_m_s


def pacing_top_m_s(aircraft: str) -> float:
    """The fastest airspeed the executive paces a late aircraft to: 20 % above cruise, within its maximum."""
    ac = get_aircraft(aircraft)
    return min(ac.max_tas_m_s, 1.2 * ac.cruise_tas_m_s)


def hold_distance_m(aircraft: str) -> float:
    """How far (along its path) from a target a hold may begin: out to where a loiter circle around the vehicle
    and a turn at the bank limit still fit before the target (nearer, the executive moves the circle out:
    `executive.hold_centre_deg`)."""
    return 2.0 * get_aircraft(aircraft).loiter_radius_m + performance(aircraft).turn_radius_m + 300.0
