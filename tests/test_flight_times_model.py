"""Pins dynamics.flight_time's model method and tables: closed-form legs, statistics, table shape, replanning, CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import jsonschema
import pytest

from dynamics import dubins
from dynamics import flight_time as ft
from dynamics import task_geometry
from dynamics.errors import DynamicsInputError
from dynamics.geodesy import GeoPoint, direct, inverse
from planner import Problem
from planner.plan import DoneTask

ROOT = Path(__file__).resolve().parents[1]
START = GeoPoint(47.0, 8.0, 600.0)


def _leg(aircraft: str, heading_deg: float, target: GeoPoint, **kw) -> ft.Leg:  # type: ignore[no-untyped-def]
    return ft.Leg(aircraft, kw.pop("start", START), heading_deg, target, kw.pop("task", ft.Task.CLASSIFY), **kw)


def _model(leg: ft.Leg) -> ft.LegTime:
    """The model's time of `leg` with the performance a table times it with."""
    return ft.model_leg_time(leg, ft.leg_performance(leg.aircraft, leg.turbulence))


@pytest.mark.parametrize("aircraft", ["c172p", "J3Cub", "t6texan2"])
def test_calm_straight_leg_is_distance_over_airspeed(aircraft: str) -> None:
    """Heading straight at a level target in calm air the time is the WGS-84 distance / true airspeed."""
    target = direct(START, 63.0, 4321.0)
    heading = inverse(START, target).azimuth1_deg % 360.0
    t = _model(_leg(aircraft, heading, target))
    assert t.time_s == pytest.approx((4321.0 - task_geometry.ACCEPTANCE_RADIUS_M) / ft.leg_performance(aircraft).tas_m_s, rel=1e-6)
    assert t.passes == 1


@pytest.mark.parametrize("aircraft", ["J3Cub", "x8", "c172p"])
@pytest.mark.parametrize("turbulence", ["light", "moderate"])
def test_a_leg_in_turbulence_is_flown_at_the_airspeed_made_good_there(aircraft: str, turbulence: str) -> None:
    """In turbulence a straight leg is the distance / the characterised mean TAS made good at the cruise command
    there (the J3Cub, power-limited, makes less; the x8, near idle at cruise, more), and the turns go with it."""
    from dynamics.aircraft import performance

    target = direct(START, 63.0, 4321.0)
    heading = inverse(START, target).azimuth1_deg % 360.0
    t = _model(_leg(aircraft, heading, target, turbulence=turbulence))
    flown = performance(aircraft).turbulence_tas_m_s(turbulence)
    assert t.time_s == pytest.approx((4321.0 - task_geometry.ACCEPTANCE_RADIUS_M) / flown, rel=1e-6)
    calm, turb = ft.leg_performance(aircraft), ft.leg_performance(aircraft, turbulence)
    assert turb.tas_m_s == pytest.approx(flown, rel=1e-12) and turb.command_tas_m_s == pytest.approx(calm.tas_m_s, rel=1e-12)
    assert turb.turn_radius_m == pytest.approx(calm.turn_radius_m * (flown / calm.tas_m_s) ** 2, rel=1e-12)
    # commanded 10 % above cruise, it makes good the same fraction of it
    assert turb.at_airspeed(1.1 * calm.tas_m_s).tas_m_s == pytest.approx(1.1 * flown, rel=1e-12)
    assert turb.at_airspeed(calm.tas_m_s) == turb


def test_the_turbulence_airspeeds_are_on_the_side_the_power_puts_them() -> None:
    """The committed characterisation: in moderate turbulence the J3Cub (power-limited) flies below its cruise
    command, the x8 (cruising near idle) above, the c172p and T-6 (power to spare) within 1 %."""
    from dynamics.aircraft import performance

    ratio = {a: performance(a).moderate_turbulence_tas_m_s / performance(a).cruise_tas_m_s for a in ("J3Cub", "x8", "c172p", "t6texan2")}
    assert ratio["J3Cub"] < 0.95 and ratio["x8"] > 1.03, ratio
    assert abs(ratio["c172p"] - 1.0) < 0.01 and abs(ratio["t6texan2"] - 1.0) < 0.01, ratio


def test_downwind_straight_leg_is_distance_over_ground_speed() -> None:
    """With the wind straight behind, the time to the acceptance circle is (distance - radius) / (V + W)."""
    target = direct(START, 90.0, 3000.0)
    t = _model(_leg("c172p", 90.0, target, wind_speed_m_s=7.0, wind_from_deg=270.0))
    assert t.time_s == pytest.approx((3000.0 - task_geometry.ACCEPTANCE_RADIUS_M) / (ft.leg_performance("c172p").tas_m_s + 7.0), rel=1e-6)


def test_calm_turnaround_has_the_teardrop_closed_form() -> None:
    """Calm turnaround: 2r out (to the far point's acceptance), the lag, then the turn back to a point d = 2r + V lag
    behind: d + r(2 pi - 2 atan(d/r)), less the acceptance radius on the final straight."""
    p = ft.leg_performance("c172p")
    r, v, lag = p.turn_radius_m, p.tas_m_s, p.turn_entry_lag_s
    t = _model(_leg("c172p", 30.0, START, task=ft.Task.ATTACK, loop_back=True, start=START))
    d = 2.0 * r + v * lag
    assert t.time_s == pytest.approx(2.0 * r / v + lag + (d + r * (2.0 * math.pi - 2.0 * math.atan(d / r)) - task_geometry.ACCEPTANCE_RADIUS_M) / v, rel=1e-9)


def test_a_turn_costs_the_dubins_arc_plus_the_entry_lag() -> None:
    """A target 90 deg off the nose, far away: lag + (arc + tangent straight - acceptance radius) / V from the lag-shifted start."""
    p = ft.leg_performance("J3Cub")
    target = direct(START, 90.0, 4000.0)
    t = _model(_leg("J3Cub", 0.0, target))
    shifted = dubins.Pose(-4000.0, p.tas_m_s * p.turn_entry_lag_s, 0.0)  # target-centred frame
    expected = p.turn_entry_lag_s + (dubins.path_to_point(shifted, 0.0, 0.0, p.turn_radius_m, cc=False).length_m - task_geometry.ACCEPTANCE_RADIUS_M) / p.tas_m_s
    # the legs are planned in the target's azimuthal-equidistant frame, where north at a start 4 km
    # away is ~0.04 deg off the frame's north: hence 2e-4, not 1e-6
    assert t.time_s == pytest.approx(expected, rel=2e-4)


def test_short_descending_leg_comes_back_and_grows_continuously() -> None:
    """A descent longer than the direct path costs a second pass; beyond that the time grows smoothly with the height."""
    p = ft.leg_performance("c172p")
    target = direct(START, 0.0, 1500.0)
    times = []
    for dh in range(200, 320, 5):
        t = _model(_leg("c172p", 0.0, target.with_alt(START.alt_m - dh), task=ft.Task.ATTACK))
        assert t.passes == 2
        assert t.time_s >= (dh - task_geometry.ALT_AIM_M) / p.sink_rate_m_s - 1e-6
        times.append(t.time_s)
    steps = [b - a for a, b in zip(times, times[1:])]
    assert all(0.0 <= s <= 5.0 / p.sink_rate_m_s + 1e-6 for s in steps)  # at most the descent time of 5 m


def test_student_t_quantiles_match_published_values() -> None:
    """t quantiles against the printed table (two-sided 95% and 99%)."""
    assert ft.student_t_quantile(0.975, 10) == pytest.approx(2.228, abs=1e-3)
    assert ft.student_t_quantile(0.995, 7) == pytest.approx(3.499, abs=1e-3)
    assert ft.student_t_quantile(0.995, 1) == pytest.approx(63.657, abs=1e-2)
    assert ft.student_t_quantile(0.995, 100) == pytest.approx(2.626, abs=1e-3)


def test_triangle_is_the_pooled_prediction_interval() -> None:
    """l, u are the pooled-relative-sd 99% prediction bounds per mode, widened by the margin; m the nominal median."""
    nominal = [100.0, 110.0]
    a = [(98.0, 1), (102.0, 1), (100.0, 1)]
    b = [(108.0, 1), (112.0, 1), (110.0, 1), (150.0, 2)]
    l, m, u = ft.triangle(nominal, [a, b], margin=0.02)
    ss = sum((x / 100.0 - 1.0) ** 2 for x, _ in a) + sum((x / 110.0 - 1.0) ** 2 for x, _ in b[:3])
    rel = math.sqrt(ss / 4.0)
    k = ft.student_t_quantile(0.995, 4)
    low = 100.0 - k * math.sqrt(1 + 1 / 3) * rel * 100.0
    high = 150.0 * (1.0 + 0.0)  # the single-sample mode: its own value (no spread of its own)
    high = max(high, 110.0 + k * math.sqrt(1 + 1 / 3) * rel * 110.0, 150.0 + k * math.sqrt(2.0) * rel * 150.0)
    assert m == 105.0
    assert l == pytest.approx(low * 0.98, rel=1e-9)
    assert u == pytest.approx(high * 1.02, rel=1e-9)
    assert ft.triangle([5.0], [[(5.0, 1)]], 0.0) == (5.0, 5.0, 5.0)
    with pytest.raises(DynamicsInputError):
        ft.triangle([], [], 0.0)


def _paper_inputs():  # type: ignore[no-untyped-def]
    from mission.scenario import environment_model, load_scenario, target_sites, task_heights, vehicle_starts

    sc = load_scenario(ROOT / "examples" / "demo.toml")
    return vehicle_starts(sc), target_sites(sc), environment_model(sc), task_heights(sc)


def test_table_has_the_formulation_shape_and_validates() -> None:
    """The demo table: by_vehicle with n+w rows of n columns, nulls where no route goes, l <= m <= u, schema-valid, plannable."""
    vehicles, targets, env, heights = _paper_inputs()
    problem = ft.build_table(vehicles, targets, heights=heights, environment=env, samples=6, seed=3, separation_s=5.0, task_weight=0.1)
    table = problem.to_table()
    n, w = len(targets), len(vehicles)
    assert (table["targets"], table["vehicles"], table["separation"], table["task_weight"]) == (n, w, 5.0, 0.1)
    schema = json.loads((ROOT / "planner" / "table.schema.json").read_text())
    jsonschema.validate(table, schema)
    for v, mats in enumerate(table["by_vehicle"]):
        for task, rows in mats.items():
            assert len(rows) == n + w and all(len(r) == n for r in rows)
            for i, row in enumerate(rows):
                for j, e in enumerate(row):
                    usable = (i < n and (i != j or task == "attack")) or i == n + v
                    assert (e is not None) == usable, (v, task, i, j)
                    if e is not None:
                        l, m, u = e
                        assert 0.0 < l <= m <= u
    assert [t["name"] for t in table["meta"]["targets"]] == [t.name for t in targets]
    assert [x["name"] for x in table["meta"]["vehicles"]] == [v.name for v in vehicles]
    assert table["meta"]["method"] == "model" and table["meta"]["samples"] == 6
    from dynamics.aircraft import performance

    fuel = [performance(v.aircraft).endurance_s for v in vehicles]
    assert table["endurance"] == [v.endurance_s if v.endurance_s is not None else (f if f > 0 else ft.UNLIMITED_ENDURANCE_S)
                                  for v, f in zip(vehicles, fuel)]
    assert Problem.from_table(table) == problem


def test_table_is_deterministic_in_its_seed() -> None:
    """The same seed gives the same table; another seed other spreads."""
    vehicles, targets, env, heights = _paper_inputs()
    a = ft.build_table(vehicles[:2], targets, heights=heights, environment=env, samples=4, seed=1)
    b = ft.build_table(vehicles[:2], targets, heights=heights, environment=env, samples=4, seed=1)
    c = ft.build_table(vehicles[:2], targets, heights=heights, environment=env, samples=4, seed=2)
    assert a.to_table()["by_vehicle"] == b.to_table()["by_vehicle"] != c.to_table()["by_vehicle"]


def test_modal_times_follow_the_vehicles_distances() -> None:
    """In the paper scenario each vehicle's source-to-target classify m is (distance - acceptance radius) / airspeed (head-on, calm)."""
    from mission.scenario import environment_model, load_scenario, target_sites, task_heights, vehicle_starts

    sc = load_scenario(ROOT / "examples" / "paper.toml")
    table = ft.build_table(vehicle_starts(sc), target_sites(sc), heights=task_heights(sc), environment=environment_model(sc), samples=4)
    v = ft.leg_performance("c172p").tas_m_s
    for k, d in enumerate((3700.0, 4240.0, 5380.0)):
        l, m, u = table.times[k, ft.Task.CLASSIFY, 1 + k, 0]
        climb = k * 30.0  # slot k+1 passes (k) * altitude_step higher: never limiting here
        assert m == pytest.approx((d - task_geometry.ACCEPTANCE_RADIUS_M) / v, abs=0.01), (k, climb)


def test_replanning_table_from_current_states_and_a_subset_of_targets() -> None:
    """Current positions/headings/remaining endurance of survivors and the remaining targets give a renumbered table."""
    vehicles, targets, env, heights = _paper_inputs()
    now = [
        replace(vehicles[2], position=GeoPoint(47.005, 8.01, 700.0), heading_deg=200.0, endurance_s=900.0, altitude_slot=3),
        replace(vehicles[0], position=GeoPoint(46.995, 7.99, 650.0), heading_deg=45.0, endurance_s=0.0, altitude_slot=1),
    ]
    problem = ft.build_table(now, targets[1:], heights=heights, environment=env, samples=4, seed=5, meta={"clock_s": 812.5})
    table = problem.to_table()
    assert (table["targets"], table["vehicles"]) == (1, 2)
    assert table["endurance"] == [900.0, 0.0]
    assert [x["name"] for x in table["meta"]["vehicles"]] == [vehicles[2].name, vehicles[0].name]
    assert [x["altitude_slot"] for x in table["meta"]["vehicles"]] == [3, 1]
    assert table["meta"]["targets"][0]["name"] == targets[1].name and table["meta"]["clock_s"] == 812.5
    # the source row is the vehicle's current position: compare with a leg flown from there
    cur = now[0]
    l, m, u = table["by_vehicle"][0]["classify"][1][0]
    nominal = _model(
        ft.Leg(cur.aircraft, cur.position, cur.heading_deg, targets[1].position.with_alt(heights.alt_m(targets[1].position, ft.Task.CLASSIFY, 3)),
               ft.Task.CLASSIFY, False, env.wind_speed_m_s, env.wind_from_deg, env.turbulence)
    ).time_s
    assert m == pytest.approx(nominal, abs=1e-3)  # it leaves on its heading: one heading, the nominal leg (in the turbulence)
    assert Problem.from_table(table) == problem


def test_bad_table_inputs_are_input_errors() -> None:
    """No vehicles, no targets, zero samples and negative separation are DynamicsInputError (exit code 2)."""
    vehicles, targets, env, heights = _paper_inputs()
    for kwargs, match in (
        (dict(vehicles=[], targets=targets), "vehicles"),
        (dict(vehicles=vehicles, targets=[]), "targets"),
        (dict(vehicles=vehicles, targets=targets, samples=0), "samples"),
        (dict(vehicles=vehicles, targets=targets, separation_s=-1.0), "separation_s"),
    ):
        with pytest.raises(DynamicsInputError, match=match) as info:
            ft.build_table(**kwargs)
        assert info.value.exit_code == 2
    with pytest.raises(DynamicsInputError, match="method"):
        ft.Method.parse("guess")


def test_cli_times_then_plan_on_the_paper_example(tmp_path: Path) -> None:
    """`avops times examples/paper.toml --out t.json && avops plan t.json` works; flags override the scenario."""
    out = tmp_path / "t.json"
    r = subprocess.run([sys.executable, "-m", "mission", "times", "examples/paper.toml", "--out", str(out), "--samples", "5", "--seed", "9"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    table = json.loads(out.read_text())
    assert table["meta"]["samples"] == 5 and table["meta"]["seed"] == 9 and table["meta"]["scenario"] == "paper"
    assert table["separation"] == 5.0 and table["task_weight"] == 0.1 and table["endurance"] == [3600.0] * 3
    for mats in table["by_vehicle"]:
        for rows in mats.values():
            for row in rows:
                for e in row:
                    assert e is None or 0.0 <= e[0] <= e[1] <= e[2]
    p = subprocess.run([sys.executable, "-m", "mission", "plan", str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    bad = subprocess.run([sys.executable, "-m", "mission", "times", "examples/paper.toml", "--out", str(out), "--method", "guess"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode == 2 and "--method" in bad.stderr


def test_scenario_replanning_table_carries_done_and_clock() -> None:
    """mission.scenario.flight_time_table with current states, remaining targets, done tasks and the clock plans."""
    from mission.scenario import flight_time_table, load_scenario, target_sites, vehicle_starts

    sc = load_scenario(ROOT / "examples" / "demo.toml")
    now = [replace(v, position=GeoPoint(v.position.lat_deg + 0.01, v.position.lon_deg, v.position.alt_m), endurance_s=1200.0)
           for v in vehicle_starts(sc)[1:]]
    done = [DoneTask(0, ft.Task.CLASSIFY, 0, -40.0)]
    problem = flight_time_table(sc, vehicles=now, targets=target_sites(sc), done=done, clock_s=812.5, samples=3)
    table = problem.to_table()  # FORMULATION.md's form: 1-based
    assert table["done"] == [{"target": 1, "task": "classify", "vehicle": 1, "time": -40.0}]
    assert table["clock_s"] == 812.5 and table["vehicles"] == 3
    assert table["endurance"] == [1200.0] * 3 and table["meta"]["scenario"] == "demo"
    assert Problem.from_table(table) == problem and problem.done == tuple(done)


@pytest.mark.parametrize("aircraft", ["c172p", "J3Cub", "t6texan2", "x8", "arduplane-sitl"])
def test_a_point_ahead_on_the_track_is_reached_as_the_solved_path_reaches_it(aircraft: str) -> None:
    """point_ahead (a loop's far point, in closed form) against _point, which solves the turn-then-straight in wind
    to it: the same time, acceptance pose and heading, for 300 seeded poses, winds up to 12 m/s and 2r + 50 m to 3 km."""
    import random

    rng = random.Random(f"ahead:{aircraft}")
    perf = ft.leg_performance(aircraft)
    for _ in range(300):
        pose = dubins.Pose(rng.uniform(-500.0, 500.0), rng.uniform(-500.0, 500.0), rng.uniform(0.0, 360.0))
        we, wn = dubins.wind_vector_m_s(rng.uniform(0.0, 12.0), rng.uniform(0.0, 360.0))
        out_m = rng.uniform(2.0 * perf.turn_radius_m + task_geometry.ACCEPTANCE_RADIUS_M, 3000.0)
        ahead = task_geometry.point_ahead(task_geometry.PointKind.LOOP, pose, out_m, perf, we, wn, 7.0)
        solved = task_geometry._point(task_geometry.PointKind.LOOP, pose, ahead.east_m, ahead.north_m, perf, we, wn, 7.0)
        assert ahead.time_s == pytest.approx(solved.time_s, abs=1e-6)
        assert (ahead.pose.east_m, ahead.pose.north_m) == pytest.approx((solved.pose.east_m, solved.pose.north_m), abs=1e-6)
        assert abs((ahead.pose.heading_deg - solved.pose.heading_deg + 180.0) % 360.0 - 180.0) < 1e-6
        assert math.hypot(ahead.east_m - pose.east_m, ahead.north_m - pose.north_m) == pytest.approx(out_m, rel=1e-12)


def test_the_height_change_lag_counts_only_from_level_flight() -> None:
    """altitude_time_s: the autopilot entry's height-change lag, then the rate, from level flight (a leg's start);
    a change already under way toward the task at half its rate or more has spent the lag; a JSBSim aircraft has
    none either way."""
    sitl, c172 = ft.leg_performance("arduplane-sitl"), ft.leg_performance("c172p")
    aim = task_geometry.ALT_AIM_M
    down = (120.0 - aim) / sitl.sink_rate_m_s
    assert task_geometry.altitude_time_s(sitl, 620.0, 500.0) == pytest.approx(sitl.height_change_lag_s + down, abs=1e-12)
    assert sitl.height_change_lag_s > 2.0
    for climb, lag in ((-sitl.sink_rate_m_s, 0.0), (-0.5 * sitl.sink_rate_m_s, 0.0), (-0.4 * sitl.sink_rate_m_s, 1.0),
                       (0.0, 1.0), (2.0, 1.0)):
        got = task_geometry.altitude_time_s(sitl, 620.0, 500.0, climb)
        assert got == pytest.approx(lag * sitl.height_change_lag_s + down, abs=1e-12), climb
    up = (80.0 - aim) / sitl.climb_rate_m_s
    assert task_geometry.altitude_time_s(sitl, 500.0, 580.0, sitl.climb_rate_m_s) == pytest.approx(up, abs=1e-12)
    assert task_geometry.altitude_time_s(sitl, 500.0, 580.0, -3.0) == pytest.approx(sitl.height_change_lag_s + up, abs=1e-12)
    assert task_geometry.altitude_time_s(sitl, 500.0, 500.0 + aim, -3.0) == 0.0
    assert c172.height_change_lag_s == 0.0
    assert task_geometry.altitude_time_s(c172, 620.0, 500.0) == task_geometry.altitude_time_s(c172, 620.0, 500.0, -4.0)



def test_a_straight_descent_is_flown_at_its_airspeed_for_its_share_of_the_way() -> None:
    """A straight 3 km leg descending 100 m in light turbulence: the X8 flies the descent's share of it (need / level
    time) at its descent airspeed and the rest at its level one, so the leg is the distance over that blend; the turn
    radius at the bank limit grows with the square of the airspeed; a level leg or a calm one keeps its performance."""
    perf = ft.leg_performance("x8", "light")
    assert perf.sink_airspeed_ratio > perf.airspeed_ratio * 1.04  # characterised: idle in light turbulence
    pose = dubins.Pose(0.0, -3000.0, 0.0)
    need_s = task_geometry.altitude_time_s(perf, 1100.0, 1000.0)
    level_s = task_geometry.leg_path(pose, 1000.0, 1000.0, perf, 0.0, 0.0).time_s
    assert level_s == pytest.approx((3000.0 - task_geometry.ACCEPTANCE_RADIUS_M) / perf.tas_m_s, rel=1e-9)
    path = task_geometry.leg_path(pose, 1100.0, 1000.0, perf, 0.0, 0.0)
    share = need_s / level_s
    ratio = perf.airspeed_ratio + share * (perf.sink_airspeed_ratio - perf.airspeed_ratio)
    assert path.perf.tas_m_s == pytest.approx(perf.command_tas_m_s * ratio, rel=1e-12)
    assert path.perf.turn_radius_m == pytest.approx(perf.turn_radius_m * (ratio / perf.airspeed_ratio) ** 2, rel=1e-12)
    assert path.time_s == pytest.approx((3000.0 - task_geometry.ACCEPTANCE_RADIUS_M) / path.perf.tas_m_s, rel=1e-9)
    assert task_geometry.leg_path(pose, 1000.0, 1000.0, perf, 0.0, 0.0).perf is perf
    calm = ft.leg_performance("x8")
    assert task_geometry.leg_path(pose, 1100.0, 1000.0, calm, 0.0, 0.0).perf is calm  # calm: within SMALL_RATIO_CHANGE
    # a loop stretched to the descent flies all of it at the descent's airspeed
    short = task_geometry.leg_path(dubins.Pose(0.0, -600.0, 0.0), 1300.0, 1000.0, perf, 0.0, 0.0)
    assert short.passes == 2 and short.perf.tas_m_s == pytest.approx(perf.command_tas_m_s * perf.sink_airspeed_ratio, rel=1e-12)
