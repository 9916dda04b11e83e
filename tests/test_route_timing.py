"""Pins that a plan is timed as its routes fly: each leg from a target from the heading its route arrives there with
(dynamics.flight_time.route_entries, planner.time_routes, mission.run.timed_on_routes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dynamics.flight_time import (RouteStop, TargetSite, VehicleStart, build_table, leg_performance, route_entries,
                                  with_route_entries)
from dynamics.geodesy import GeoPoint, direct
from dynamics.task_geometry import Task
from planner import Problem, Settings, solve, time_routes, validate_plan
from tests.plans import fleet_plan

SRC = GeoPoint(47.0, 8.0, 700.0)


def _in_line(km: float = 6.0) -> tuple[list[VehicleStart], list[TargetSite]]:
    """Two targets due east of a c172p heading east, `km` apart, at the height it classifies them (level legs)."""
    a = direct(SRC, 90.0, km * 1000.0)
    b = direct(a, 90.0, km * 1000.0)
    targets = [TargetSite("A", GeoPoint(a.lat_deg, a.lon_deg, 500.0)), TargetSite("B", GeoPoint(b.lat_deg, b.lon_deg, 500.0))]
    return [VehicleStart("v", "c172p", SRC, 90.0, altitude_slot=1)], targets


def test_a_leg_from_a_target_is_timed_from_the_heading_its_route_arrives_with() -> None:
    """Classify A then B, in line, level: the leg A -> B starts at A's acceptance on the route's heading, 90 deg,
    and ends at B's, 6000 m on: 6000 m at the cruise airspeed, no turn. The table's entry blends that heading with
    the one a vehicle coming from B would have (west: a turn back), so it is longer."""
    vehicles, targets = _in_line()
    entries = route_entries(vehicles, targets, [[RouteStop(0, Task.CLASSIFY), RouteStop(1, Task.CLASSIFY)]], samples=4, seed=1)
    assert list(entries) == [(0, Task.CLASSIFY, 0, 1)]  # the leg from the source is the table's own
    low, mode, high = entries[(0, Task.CLASSIFY, 0, 1)]
    assert mode == pytest.approx(6000.0 / leg_performance("c172p").tas_m_s, abs=0.01)
    assert low < mode < high
    table = build_table(vehicles, targets, samples=4, seed=1)
    assert table.times[0, Task.CLASSIFY, 0, 1, 1] > mode + 10.0


def test_a_routes_leg_from_its_source_is_the_tables_own_from_the_same_start() -> None:
    """With `sources` the leg from the vehicle's source is timed too (a late replan's fleet is not where its table
    started it): from the table's own start it is the table's own entry, bit for bit (row n + v, a source's); from
    2 km further east on the same heading, 2000 m shorter at the cruise airspeed."""
    vehicles, targets = _in_line()
    stops = [[RouteStop(0, Task.CLASSIFY), RouteStop(1, Task.CLASSIFY)]]
    entries = route_entries(vehicles, targets, stops, samples=4, seed=1, sources=True)
    assert list(entries) == [(0, Task.CLASSIFY, 2, 0), (0, Task.CLASSIFY, 0, 1)]
    table = build_table(vehicles, targets, samples=4, seed=1, every_heading=False)
    source = {(0, Task.CLASSIFY, 2, 0): entries[(0, Task.CLASSIFY, 2, 0)]}
    assert np.array_equal(with_route_entries(table, source).times, table.times, equal_nan=True)  # rounded alike
    on = [dataclasses.replace(vehicles[0], position=direct(SRC, 90.0, 2000.0).with_alt(SRC.alt_m))]
    later = route_entries(on, targets, stops, samples=4, seed=1, sources=True)
    saved = entries[(0, Task.CLASSIFY, 2, 0)][1] - later[(0, Task.CLASSIFY, 2, 0)][1]
    assert saved == pytest.approx(2000.0 / leg_performance("c172p").tas_m_s, abs=0.05)


def test_a_route_entry_replaces_that_entry_of_a_copy_only() -> None:
    vehicles, targets = _in_line()
    table = build_table(vehicles, targets, samples=4, seed=1)
    before = table.to_table()
    timed = with_route_entries(table, {(0, Task.CLASSIFY, 0, 1): (1.0, 2.0, 3.0)})
    assert table.to_table() == before
    after = timed.to_table()
    assert after["by_vehicle"][0]["classify"][0][1] == [1.0, 2.0, 3.0]
    assert after["meta"]["route_entries"] == 1
    after["by_vehicle"][0]["classify"][0][1] = before["by_vehicle"][0]["classify"][0][1]
    del after["meta"]["route_entries"]
    assert after == before


def _three_vehicle_table() -> Problem:
    vehicles, targets = _in_line(4.0)
    vehicles = [dataclasses.replace(vehicles[0], name=f"v{k}", altitude_slot=k + 1,
                                    position=direct(SRC, 180.0, 1500.0 * k).with_alt(700.0)) for k in range(3)]
    return build_table(vehicles, targets, samples=4, seed=1, separation_s=5.0)


def test_time_routes_keeps_the_assignment_and_times_it_on_the_other_table() -> None:
    """The plan's routes on a table whose entry for one of its legs from a target is 10 s longer: that visit comes
    exactly 10 s later, the routes and the solver's report stay, the plan is valid on the new table and says why."""
    problem = _three_vehicle_table()
    settings = Settings(time_limit_s=30.0)
    plan = solve(problem, settings)
    route, q = next((r, q) for r in plan.routes for q in range(1, len(r.visits)))
    visit, prev = route.visits[q], route.visits[q - 1]
    longer = problem.to_table()
    entry = longer["by_vehicle"][route.vehicle][visit.task.label][prev.target][visit.target]
    longer["by_vehicle"][route.vehicle][visit.task.label][prev.target][visit.target] = [x + 10.0 for x in entry]
    other = Problem.from_table(longer)
    timed = time_routes(other, settings, plan, "one leg 10 s longer")
    assert timed is not None and validate_plan(other, timed) == []
    assert [[(x.target, x.task) for x in r.visits] for r in timed.routes] == [[(x.target, x.task) for x in r.visits] for r in plan.routes]
    moved = next(r for r in timed.routes if r.vehicle == route.vehicle).visits[q]
    assert moved.time == pytest.approx(visit.time + 10.0, abs=1e-6)
    assert moved.time_fuzzy == pytest.approx(tuple(x + 10.0 for x in visit.time_fuzzy), abs=1e-6)
    assert timed.status == plan.status and timed.solver == plan.solver
    assert timed.notes[-1] == "one leg 10 s longer"
    same = time_routes(problem, settings, plan, "the same table")
    assert same is not None and [t.time for t in same.tasks] == pytest.approx([t.time for t in plan.tasks])


def test_time_routes_gives_nothing_for_routes_the_other_table_cannot_fly() -> None:
    """One of the plan's legs 1000 s longer in a table whose vehicles can fly 100 s past the plan's makespan: no
    schedule keeps their endurance, so no plan (the caller flies the one it solved)."""
    table = _three_vehicle_table()
    settings = Settings(time_limit_s=30.0)
    plan = solve(table, settings)
    route, q = next((r, q) for r in plan.routes for q in range(1, len(r.visits)))
    visit, prev = route.visits[q], route.visits[q - 1]
    longer = table.to_table()
    entry = longer["by_vehicle"][route.vehicle][visit.task.label][prev.target][visit.target]
    longer["by_vehicle"][route.vehicle][visit.task.label][prev.target][visit.target] = [x + 1000.0 for x in entry]
    longer["endurance"] = [plan.makespan + 100.0] * 3
    assert time_routes(Problem.from_table(longer), settings, plan, "a leg too long") is None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [32, 43])
def test_a_generated_plan_is_timed_as_its_routes_fly(seed: int) -> None:
    """Generated calm scenarios: the plan timed on its routes' own headings is what the one flight geometry flies,
    every task within 1 % of its planned time (the missions' model times, no executive), and no vehicle waits longer
    at its departure than in the plan as solved. Seed 32, solved on the table alone: its T-6 (1 km turns) came to
    t3 30 s sooner than planned (8.6 %), on a heading the table never considered, with a wait no detour of its fits
    (flown 6.7 % early in benchmarks/fidelity.py). Seed 43: its T-6's legs so timed are shorter, so the attack
    waiting for t2's classify would have become a 10 s wait at its first task 29 s out (held, it looped and came
    66 s late): it keeps the table's legs."""
    from mission.items import MissionOptions, RoleKind, build_missions
    from mission.run import RunOptions, planner_settings, timed_on_routes
    from mission.scenario import flight_time_table, parse_scenario, target_sites, vehicle_starts
    from mission.scenario_gen import generate_scenario

    sc = parse_scenario(generate_scenario(seed, aircraft=("aerosonde", "c172p", "J3Cub", "t6texan2", "x8")))
    assert sc.environment.wind_speed_m_s == 0.0
    table = flight_time_table(sc, method="model")
    settings = dataclasses.replace(planner_settings(sc, RunOptions()), time_limit_s=60.0)
    solved = solve(table, settings)
    timed, timed_table = timed_on_routes(sc, settings, solved, table, vehicle_starts(sc), target_sites(sc))
    assert timed_table.meta["route_entries"] > 0 and validate_plan(timed_table, timed) == []
    waits = {d.vehicle: d.delay for d in solved.departures}
    assert all(d.delay <= waits[d.vehicle] + 1.0 for d in timed.departures)
    missions = build_missions(fleet_plan(timed.to_dict(), sc), sc, MissionOptions())
    roles = [r for m in missions.values() for r in m.roles if r.kind is RoleKind.TASK]
    assert len(roles) == len(timed.tasks)
    assert max(abs(r.flown_time_s - r.planned_time_s) / r.planned_time_s for r in roles) <= 0.01


@pytest.mark.slow
def test_routes_that_break_an_endurance_on_their_own_legs_are_planned_again() -> None:
    """Generated seed 17 cut to targets t1-t3 and five vehicles (wind 5.4 m/s): the plan solved on the table sends
    the T-6 uav6 from classifying one target to another with a large descent, a leg the table's blend of arrival
    headings times far shorter than its route flies it, and the attack behind it then falls after the 255 s
    endurance of its attacker. Flown as solved (no second solve), the fleet came tens of seconds late to every
    task behind that leg; planned again on the table with those legs, the plan holds every endurance and the
    missions fly it to within 1 %."""
    from mission.items import MissionOptions, RoleKind, build_missions
    from mission.run import RunOptions, planner_settings, timed_on_routes
    from mission.scenario import (environment_model, flight_time_table, parse_scenario, target_sites, task_heights,
                                  vehicle_starts)
    from mission.scenario_gen import generate_scenario

    full = parse_scenario(generate_scenario(17))
    sc = full.model_copy(update={
        "vehicles": tuple(v for v in full.vehicles if v.name in ("uav1", "uav2", "uav4", "uav6", "uav7")),
        "targets": tuple(t for t in full.targets if t.name in ("t1", "t2", "t3"))})
    table = flight_time_table(sc, method="model")
    settings = planner_settings(sc, RunOptions())
    solved = solve(table, settings)
    starts, sites = vehicle_starts(sc), target_sites(sc)
    routes = [[] for _ in starts]
    for r in solved.routes:
        routes[r.vehicle] = [RouteStop(x.target, x.task, x.time) for x in r.visits]
    own = with_route_entries(table, route_entries(starts, sites, routes, heights=task_heights(sc),
                                                  environment=environment_model(sc), samples=table.meta["samples"],
                                                  seed=table.meta["seed"]))
    assert time_routes(own, settings, solved, "its own legs") is None  # what the second solve is for
    assert timed_on_routes(sc, settings, solved, table, starts, sites, solves=0)[0] is solved
    timed, timed_table = timed_on_routes(sc, settings, solved, table, starts, sites)
    assert timed is not solved and timed_table.meta["route_entries"] > 0 and validate_plan(timed_table, timed) == []
    missions = build_missions(fleet_plan(timed.to_dict(), sc), sc, MissionOptions())
    roles = [r for m in missions.values() for r in m.roles if r.kind is RoleKind.TASK]
    assert len(roles) == len(timed.tasks)
    assert max(abs(r.flown_time_s - r.planned_time_s) / r.planned_time_s for r in roles) <= 0.01
