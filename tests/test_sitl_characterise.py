"""Pins the autopilot characterisation: its measurements on exact tracks, the shipped arduplane-sitl entry and its refusals, one airspeed flown on SITL."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics.aircraft import (DATA_PATH, AutopilotEntry, autopilot_entry, autopilot_names, get_aircraft, jsbsim_aircraft, performance,
                               write_autopilot_entry)
from dynamics.errors import DynamicsInputError
from dynamics.geodesy import GeoPoint, direct
from mission.characterise import Sample, mean_speed_m_s, turn_figures, turnaround_figures, vertical_rate_m_s
from mission.sitl import SitlHome, start_sitl

REPO = Path(__file__).resolve().parents[1]


def _sample(t_s: float, heading_deg: float = 0.0, alt_m: float = 600.0, lat_deg: float = 47.0, lon_deg: float = 8.0) -> Sample:
    return Sample(t_s, lat_deg, lon_deg, alt_m, heading_deg % 360.0, 20.0, 20.0)


def test_a_reversal_at_20_deg_s_begun_2_s_after_the_command_is_20_deg_s_and_2_s_of_lag() -> None:
    # commanded at t = 0, straight until t = 2, then 20 deg/s to the left through north (headings wrap at 0/360)
    samples = [_sample(0.1 * k, 10.0 - 20.0 * max(0.0, 0.1 * k - 2.0)) for k in range(0, 120)]
    rate, lag = turn_figures(samples, 0.0)
    assert rate == pytest.approx(20.0, rel=1e-9) and lag == pytest.approx(2.0, abs=1e-9)


def test_vertical_rate_is_taken_between_20_and_80_percent_of_the_change() -> None:
    # 3 s level, then 4 m/s down from 700 to 600 m: the rate between 680 and 620 m
    samples = [_sample(0.5 * k, alt_m=max(600.0, 700.0 - 4.0 * max(0.0, 0.5 * k - 3.0))) for k in range(80)]
    assert vertical_rate_m_s(samples, 700.0, 600.0) == pytest.approx(4.0, rel=1e-9)
    up = [_sample(0.5 * k, alt_m=min(800.0, 600.0 + 5.0 * 0.5 * k)) for k in range(100)]
    assert vertical_rate_m_s(up, 600.0, 800.0) == pytest.approx(5.0, rel=1e-9)


def test_a_descent_begun_4_s_after_its_pass_at_3_9_m_s_is_3_9_m_s_and_4_s_of_lag() -> None:
    # passed at t = 10 s, level until 14 s, then 3.9 m/s down from 800 to 680 m; a lag is from the pass, not the samples' start
    samples = [_sample(0.1 * k, alt_m=max(680.0, 800.0 - 3.9 * max(0.0, 0.1 * k - 14.0))) for k in range(600)]
    rate, lag = turnaround_figures(samples, 10.0, 800.0, 680.0)
    assert rate == pytest.approx(3.9, rel=1e-9) and lag == pytest.approx(4.0, abs=1e-9)
    up = [_sample(0.5 * k, alt_m=min(750.0, 600.0 + 5.0 * max(0.0, 0.5 * k - 2.5))) for k in range(100)]
    assert turnaround_figures(up, 0.0, 600.0, 750.0) == (pytest.approx(5.0, rel=1e-9), pytest.approx(2.5, abs=1e-9))


def test_mean_speed_is_the_distance_made_good_over_time() -> None:
    a = GeoPoint(47.0, 8.0, 600.0)
    b = direct(a, 63.0, 2300.0)
    samples = [_sample(10.0, lat_deg=a.lat_deg, lon_deg=a.lon_deg), _sample(110.0, lat_deg=b.lat_deg, lon_deg=b.lon_deg)]
    assert mean_speed_m_s(samples) == pytest.approx(23.0, rel=1e-9)


def test_the_shipped_entry_is_served_with_its_source_and_refused_for_jsbsim() -> None:
    assert "arduplane-sitl" in autopilot_names()  # a user cache may hold more
    ac = get_aircraft("arduplane-sitl")
    entry = autopilot_entry("arduplane-sitl")
    assert entry is not None and ac.source == "ArduPlane 4.5.6 SITL" and ac.model == ""
    assert performance("arduplane-sitl") == entry.performance
    params = dict(entry.params)
    assert (params["AIRSPEED_CRUISE"], params["WP_LOITER_RAD"], params["ROLL_LIMIT_DEG"]) == (22.0, 80.0, 65.0)
    assert [a.command_m_s for a in entry.airspeeds] == [15.0, 22.0, 25.0]
    # what the entry says of the plane model: faster made good than commanded (an equivalent airspeed at 1000 m), a
    # loiter period of the circle flown (2 pi r / v within 3 %), wider than WP_LOITER_RAD, the radius a turn at that rate takes
    p = entry.performance
    assert 22.0 < p.cruise_tas_m_s < 24.5 and p.cruise_alt_m == pytest.approx(1000.0, abs=1.0)
    assert p.loiter_period_s == pytest.approx(2 * 3.14159265 * p.loiter_radius_m / p.cruise_tas_m_s, rel=0.03)
    assert p.loiter_radius_m == ac.loiter_radius_m and p.loiter_radius_m > 80.0
    assert p.turn_radius_m == pytest.approx(p.cruise_tas_m_s / (p.turn_rate_deg_s * 3.14159265 / 180.0), rel=1e-6)
    with pytest.raises(DynamicsInputError, match=r"^aircraft arduplane-sitl: measured on ArduPlane 4.5.6 SITL, not a JSBSim "
                                                 r"aircraft") as info:
        jsbsim_aircraft("arduplane-sitl")
    assert info.value.exit_code == 2
    assert jsbsim_aircraft("c172p") is get_aircraft("c172p")


def test_an_entry_round_trips_and_writing_it_keeps_the_jsbsim_figures(tmp_path: Path) -> None:
    entry = autopilot_entry("arduplane-sitl")
    assert entry is not None
    assert AutopilotEntry.from_json(json.loads(json.dumps(entry.to_json()))) == entry
    path = tmp_path / "data.json"
    path.write_text(DATA_PATH.read_text())
    renamed = AutopilotEntry.from_json({**entry.to_json(), "aircraft": {**entry.to_json()["aircraft"], "name": "other"}})
    write_autopilot_entry(renamed, path)
    old, new = json.loads(DATA_PATH.read_text()), json.loads(path.read_text())
    assert new["performance"] == old["performance"]
    assert sorted(new["autopilot"]) == ["arduplane-sitl", "other"]


def test_cli_lists_the_entry_with_its_source_and_refuses_a_jsbsim_characterisation_of_it() -> None:
    out = subprocess.run([sys.executable, "-m", "mission", "aircraft"], capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "COLUMNS": "400"}, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "Measured on autopilots (calm air)" in out.stdout
    assert "arduplane-sitl: ArduPlane SITL's built-in plane model" in out.stdout and "measured on ArduPlane 4.5.6 SITL" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "mission", "aircraft", "--characterise", "arduplane-sitl"], capture_output=True,
                         text=True, timeout=120, cwd=REPO)
    assert bad.returncode == 2 and "not a JSBSim aircraft" in bad.stderr
    alone = subprocess.run([sys.executable, "-m", "mission", "aircraft", "--autopilot", "tcp:127.0.0.1:1", "--name", "x"],
                           capture_output=True, text=True, timeout=120, cwd=REPO)
    assert alone.returncode == 2 and "--autopilot: expected together with --characterise" in alone.stderr


@pytest.mark.sitl
@pytest.mark.slow
def test_one_airspeed_flown_on_sitl_gives_the_shipped_figures(tmp_path: Path) -> None:
    """`avops aircraft --characterise --autopilot` on a fresh SITL at 22 m/s, 500 m above home as the shipped entry was:
    it takes off, flies the pattern (its turnaround descent too) and writes the entry into --out; SITL is deterministic
    enough that the figures come within a few per cent of the shipped ones, the height-change lag within half a second."""
    out = tmp_path / "data.json"
    with start_sitl(SitlHome(47.0, 8.0, 500.0, 0.0), speedup=10.0) as sp:
        r = subprocess.run([sys.executable, "-m", "mission", "aircraft", "--characterise", "--autopilot", sp.address, "--name", "probe",
                            "--airspeeds", "22", "--alt-agl-m", "500", "--source", "SITL probe", "--out", str(out)],
                           capture_output=True, text=True, timeout=400, cwd=REPO)
        log = sp.log_text()
    assert r.returncode == 0, r.stderr[-2000:] + log[-1000:]
    entry = AutopilotEntry.from_json(json.loads(out.read_text())["autopilot"]["probe"])
    shipped = autopilot_entry("arduplane-sitl")
    assert shipped is not None
    assert [a.command_m_s for a in entry.airspeeds] == [22.0] and entry.aircraft.source == "SITL probe"
    p, q = entry.performance, shipped.performance
    assert p.cruise_tas_m_s == pytest.approx(q.cruise_tas_m_s, rel=0.01)
    assert p.turn_rate_deg_s == pytest.approx(q.turn_rate_deg_s, rel=0.05)
    assert p.loiter_period_s == pytest.approx(q.loiter_period_s, rel=0.03)
    assert p.loiter_radius_m == pytest.approx(q.loiter_radius_m, rel=0.03)
    assert p.climb_rate_m_s == pytest.approx(q.climb_rate_m_s, rel=0.05)
    assert p.sink_rate_m_s == pytest.approx(q.sink_rate_m_s, rel=0.05)
    assert entry.height_change_lag_s == pytest.approx(shipped.height_change_lag_s, abs=0.5) and shipped.height_change_lag_s > 2.0
    assert dict(entry.params) == dict(shipped.params)


def test_times_model_serves_the_entry_and_simulate_and_vehicle_refuse_it(tmp_path: Path) -> None:
    """`avops times --method model` times a scenario of arduplane-sitl vehicles with the entry's own figures (its lag, no
    JSBSim fit); `--method simulate` and `avops vehicle` exit 2 saying it is not a JSBSim aircraft."""
    from dynamics.flight_time import leg_performance

    perf = leg_performance("arduplane-sitl")
    entry = autopilot_entry("arduplane-sitl")
    assert entry is not None
    assert (perf.tas_m_s, perf.turn_entry_lag_s, perf.loiter_radius_m) == (
        entry.performance.cruise_tas_m_s, entry.turn_entry_lag_s, entry.aircraft.loiter_radius_m)
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        'name = "sitl-times"\n[tasks]\nclassify_agl_m = 100\nattack_agl_m = 40\nverify_agl_m = 100\naltitude_step_m = 20\n'
        'sink = {lat_deg = 47.0, lon_deg = 8.006, alt_m = 600}\n'
        '[[vehicles]]\nname = "uav1"\naircraft = "arduplane-sitl"\nposition = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 650}\nheading_deg = 0\n'
        '[[targets]]\nname = "t1"\nposition = {lat_deg = 47.01, lon_deg = 8.003, alt_m = 500}\n')
    model = subprocess.run([sys.executable, "-m", "mission", "times", str(scenario), "--method", "model", "--out", str(tmp_path / "t.json")],
                           capture_output=True, text=True, timeout=120, cwd=REPO)
    assert model.returncode == 0, model.stderr
    for args in (["times", str(scenario), "--method", "simulate", "--out", str(tmp_path / "t2.json")],
                 ["vehicle", "--aircraft", "arduplane-sitl", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0",
                  "--listen", "tcp:127.0.0.1:0"]):
        r = subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, timeout=120, cwd=REPO)
        assert r.returncode == 2 and "aircraft arduplane-sitl: measured on ArduPlane 4.5.6 SITL, not a JSBSim aircraft" in r.stderr, args
