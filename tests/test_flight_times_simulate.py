"""Pins the simulate method against JSBSim: model-vs-flight agreement on random legs, analytic flights, simulate tables."""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from dynamics import dubins, task_geometry
from dynamics import flight_time as ft
from dynamics.aircraft import aircraft_names
from dynamics.geodesy import GeoPoint, direct, inverse

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _perf(leg: ft.Leg) -> task_geometry.LegPerformance:
    """The performance a table times `leg` with."""
    return ft.leg_performance(leg.aircraft, leg.turbulence)


def test_model_matches_jsbsim_on_seeded_random_legs() -> None:
    """A small version of acceptance 4: 12 random legs over every aircraft, wind 0-10 m/s: median <= 2%, max <= 5%."""
    legs = ft.random_legs(aircraft_names(), 12, seed=2024)
    assert {leg.aircraft for leg in legs} == set(aircraft_names())
    assert any(leg.loop_back for leg in legs) and any(leg.task is ft.Task.ATTACK and not leg.loop_back for leg in legs)
    flown = ft.leg_times(legs, ft.Method.SIMULATE, workers=2)
    model = ft.leg_times(legs, ft.Method.MODEL)
    errs = [abs(m.time_s - s.time_s) / s.time_s for m, s in zip(model, flown)]
    assert statistics.median(errs) <= 0.02, errs
    assert max(errs) <= 0.05, errs
    # both flew the same plan: as many passes over the target
    assert [m.passes for m in model] == [s.passes for s in flown]


def test_simulated_straight_leg_is_distance_over_airspeed() -> None:
    """A calm level leg flown head-on in JSBSim takes distance / true airspeed within 1%."""
    start = GeoPoint(47.0, 8.0, 800.0)
    target = direct(start, 40.0, 3000.0)
    leg = ft.Leg("c172p", start, inverse(start, target).azimuth1_deg % 360.0, target, ft.Task.CLASSIFY)
    t = ft.simulate_leg_time(leg, _perf(leg))
    assert t.time_s == pytest.approx((3000.0 - task_geometry.ACCEPTANCE_RADIUS_M) / ft.leg_performance("c172p").tas_m_s, rel=0.01)
    assert t.passes == 1


def test_simulated_turnaround_ends_over_the_target_low_enough() -> None:
    """A turnaround with a 170 m descent in a 10 m/s wind is flown in one teardrop within 5% of the model."""
    start = GeoPoint(47.0, 8.0, 800.0)
    leg = ft.Leg("J3Cub", start, 123.0, start.with_alt(630.0), ft.Task.ATTACK, True, 10.0, 200.0)
    sim, model = ft.simulate_leg_time(leg, _perf(leg)), ft.model_leg_time(leg, _perf(leg))
    assert sim.passes == model.passes == 1
    assert sim.time_s == pytest.approx(model.time_s, rel=0.05)
    assert sim.time_s >= (170.0 - task_geometry.alt_tolerance_m("none")) / ft.leg_performance("J3Cub").sink_rate_m_s


@pytest.mark.parametrize("aircraft, extra_s, wind", [("c172p", 30.0, (0.0, 0.0)), ("t6texan2", 20.0, (5.0, 250.0))])
def test_a_wait_flown_as_a_detour_takes_its_time_in_jsbsim(aircraft: str, extra_s: float, wind: tuple[float, float]) -> None:
    """A leg the plan wants `extra_s` longer than the direct flight is flown through a detour abeam the middle of
    the line, on the heading's side (task_geometry.route_points); flown in JSBSim (start → via, then on from the
    via's acceptance with the arrival heading) it takes the planned time less the lead within 2 s."""
    start, target = GeoPoint(47.0, 8.0, 800.0), GeoPoint(47.045, 8.0, 800.0)  # 5 km due north
    heading = 20.0  # a little east of the line: the detour goes east
    perf = ft.leg_performance(aircraft)
    direct_s = ft.model_leg_time(ft.Leg(aircraft, start, heading, target, ft.Task.CLASSIFY, False, *wind), perf).time_s
    visit = task_geometry.Visit(target, ft.Task.CLASSIFY, 800.0, direct_s + extra_s)
    points = task_geometry.route_points(start, heading, [visit], perf, *wind)
    assert [p.kind for p in points] == [task_geometry.PointKind.DETOUR, task_geometry.PointKind.TASK]
    via = points[0].position
    assert inverse(start, via).distance_m == pytest.approx(inverse(via, target).distance_m, rel=0.01)
    assert via.lon_deg > 8.0
    # no wait, no detour
    assert len(task_geometry.route_points(start, heading, [replace(visit, planned_time_s=direct_s)], perf, *wind)) == 1

    def flown(a: GeoPoint, hdg: float, b: GeoPoint) -> ft.LegTime:
        return ft.simulate_leg_time(ft.Leg(aircraft, a, hdg, b, ft.Task.CLASSIFY, False, *wind), perf)

    first = flown(start, heading, via.with_alt(800.0))
    we, wn = dubins.wind_vector_m_s(*wind)
    on = task_geometry.accepted_at(via.with_alt(800.0), first.arrival_heading_deg, perf, we, wn)
    second = flown(on, first.arrival_heading_deg, target)
    assert first.time_s + second.time_s == pytest.approx(direct_s + extra_s - task_geometry.WAIT_LEAD_S, abs=2.0)


def test_simulate_table_through_the_cli(tmp_path: Path) -> None:
    """`avops times examples/paper.toml --method simulate --samples 4` writes a valid table flown in JSBSim."""
    out = tmp_path / "t.json"
    r = subprocess.run([sys.executable, "-m", "mission", "times", "examples/paper.toml", "--method", "simulate", "--samples", "4",
                        "--out", str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    table = json.loads(out.read_text())
    assert table["meta"]["method"] == "simulate" and table["meta"]["margin"] == ft.SIMULATE_MARGIN
    model = ft.build_table(
        [ft.VehicleStart(v["name"], v["aircraft"], GeoPoint(**v["position"]), v["heading_deg"], v["endurance_s"]) for v in table["meta"]["vehicles"]],
        [ft.TargetSite(t["name"], GeoPoint(**t["position"])) for t in table["meta"]["targets"]],
        samples=4, seed=1).to_table()
    for v, mats in enumerate(table["by_vehicle"]):
        for task, rows in mats.items():
            for i, row in enumerate(rows):
                for j, e in enumerate(row):
                    assert (e is None) == (model["by_vehicle"][v][task][i][j] is None)
                    if e is not None:
                        assert 0.0 <= e[0] <= e[1] <= e[2]
                        # the flown modal time agrees with the model's (calm air: headings only)
                        assert e[1] == pytest.approx(model["by_vehicle"][v][task][i][j][1], rel=0.03)
    assert math.isclose(table["separation"], 5.0)


def test_committed_turn_entry_lag_still_fits_the_guidance(tmp_path: Path) -> None:
    """Refitting the J3Cub's turn-entry lag to fresh JSBSim flights gives the committed value within 0.3 s."""
    path = tmp_path / "flight_time_data.json"
    fitted = ft.write_calibration(["J3Cub"], path=path)["J3Cub"]
    committed = json.loads(ft.CALIBRATION_PATH.read_text())["turn_entry_lag_s"]
    (version, table), = [(k, v) for k, v in committed.items() if any(key.startswith("J3Cub:") for key in v)]
    lag = [v for key, v in table.items() if key.startswith("J3Cub:")][0]
    assert fitted == pytest.approx(lag, abs=0.3)
    assert json.loads(path.read_text())["turn_entry_lag_s"][version]


def test_a_descent_in_turbulence_is_timed_at_its_own_airspeed() -> None:
    """At idle in turbulence the guidance puts height first and the airspeed takes the energy the throttle cannot:
    an X8 descends 6 % faster than it cruises in light turbulence. A straight 3 km leg with a 250 m descent, flown in
    JSBSim on four seeds, takes the model's time within 2.5 % when the model flies the descent at the airspeed
    characterised for it (`LegPerformance.changing_height`; 1.5 % measured); at the level airspeed it is 5.8 % long."""
    perf = ft.leg_performance("x8", "light")
    level = replace(perf, sink_airspeed_ratio=perf.airspeed_ratio)
    start = GeoPoint(47.0, 8.0, 1300.0)
    target = direct(start, 30.0, 3000.0).with_alt(1050.0)
    legs = [ft.Leg("x8", start, 0.0, target, ft.Task.VERIFY, False, 0.0, 0.0, "light", seed) for seed in (1, 2, 3, 4)]
    flown = statistics.mean(ft.simulate_leg_time(leg, perf).time_s for leg in legs)
    model, at_level = ft.model_leg_time(legs[0], perf).time_s, ft.model_leg_time(legs[0], level).time_s
    assert model == pytest.approx(flown, rel=0.025), (model, at_level, flown)
    assert at_level / flown - 1.0 > 0.04, (model, at_level, flown)
