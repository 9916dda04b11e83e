"""Pins the takeoff of a vehicle on the ground: its altitude rule, the table's source row, the missions built, and the refusal of a start below home."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics.task_geometry import takeoff_alt_m
from tests.plans import EMPTY_PLAN, fleet_plan
from mission.dispatch import Dispatcher, StartError, check_start
from mission.errors import ScenarioError
from mission.items import LOCATION_COMMANDS, AltFrame, MavCmd, MissionOptions, RoleKind, build_missions
from mission.scenario import flight_time_table, parse_scenario, scenario_to_toml, vehicle_starts

ROOT = Path(__file__).resolve().parents[1]

SCENARIO = """
name = "ground"
[environment]
samples = 2
[tasks]
classify_agl_m = 100
attack_agl_m = 40
verify_agl_m = 100
altitude_step_m = 20
takeoff_agl_m = {agl}
[[vehicles]]
name = "uav1"
aircraft = "c172p"
position = {{lat_deg = 47.0, lon_deg = 8.0, alt_m = {alt}}}
heading_deg = 30
{extra}
[[targets]]
name = "t1"
position = {{lat_deg = 47.02, lon_deg = 8.01, alt_m = {target_alt}}}
"""
PLAN = {**EMPTY_PLAN, "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 60.0}], "end": "sink"}]}


def _scenario(alt: float = 500.0, on_ground: bool = True, agl: float = 80.0, target_alt: float = 500.0):  # type: ignore[no-untyped-def]
    return parse_scenario(SCENARIO.format(alt=alt, agl=agl, target_alt=target_alt, extra="on_ground = true" if on_ground else ""))


def test_takeoff_altitude_is_the_higher_of_home_plus_agl_and_the_first_item() -> None:
    assert takeoff_alt_m(500.0, 100.0, 550.0) == 600.0
    assert takeoff_alt_m(500.0, 100.0, 700.0) == 700.0
    assert takeoff_alt_m(500.0, 100.0, 600.0) == 600.0
    assert takeoff_alt_m(-20.0, 30.0, -100.0) == 10.0


def test_scenario_keys_default_round_trip_and_are_checked() -> None:
    sc = parse_scenario(SCENARIO.replace("takeoff_agl_m = {agl}\n", "").format(alt=500, target_alt=500, extra=""))
    assert (sc.tasks.takeoff_agl_m, sc.vehicles[0].on_ground) == (100.0, False)
    sc = _scenario(agl=80.0)
    assert (sc.tasks.takeoff_agl_m, sc.vehicles[0].on_ground) == (80.0, True)
    assert parse_scenario(scenario_to_toml(sc)) == sc
    with pytest.raises(ScenarioError, match=r"^<scenario>: vehicles\[0\]\.on_ground: expected a valid boolean, found 'yes'$"):
        parse_scenario(SCENARIO.format(alt=500, agl=80, target_alt=500, extra='on_ground = "yes"'))
    with pytest.raises(ScenarioError, match=r"^<scenario>: tasks\.takeoff_agl_m: expected a number > 0\.0, found 0$"):
        _scenario(agl=0)


def test_on_ground_source_row_starts_where_the_takeoff_ends() -> None:
    """The table of a vehicle on the ground at 500 m with takeoff_agl_m 300 is the table of one airborne at 800 m there."""
    ground = _scenario(alt=500.0, agl=300.0)
    start = vehicle_starts(ground)[0]
    assert (start.position.lat_deg, start.position.lon_deg, start.position.alt_m, start.heading_deg) == (47.0, 8.0, 800.0, 30.0)
    airborne = _scenario(alt=800.0, on_ground=False, agl=300.0)
    assert vehicle_starts(airborne)[0] == start
    table_ground = flight_time_table(ground, workers=1).to_table()["by_vehicle"]
    assert table_ground == flight_time_table(airborne, workers=1).to_table()["by_vehicle"]
    # not the table of one airborne at its home's altitude: from 800 m the first classify (600 m) is 200 m down
    at_home = flight_time_table(_scenario(alt=500.0, on_ground=False, agl=300.0), workers=1).to_table()["by_vehicle"]
    assert table_ground[0]["classify"][1][0][1] > at_home[0]["classify"][1][0][1] + 30.0


def _takeoff_and_sink_z(vm):  # type: ignore[no-untyped-def]
    kinds = [r.kind for r in vm.roles]
    assert kinds[:2] == [RoleKind.HOME, RoleKind.TAKEOFF] and kinds[-1] is RoleKind.SINK and vm.on_ground
    assert (vm.items[1].command, vm.items[-1].command) == (MavCmd.NAV_TAKEOFF, MavCmd.NAV_LOITER_UNLIM)
    return vm.items[1].z, vm.items[-1].z


def test_missions_of_a_vehicle_on_the_ground() -> None:
    """Takeoff first, to home + takeoff_agl_m or the first item if higher; the mission goes on from over home at that height."""
    # on the ground at 500 m, takeoff_agl_m 150: the takeoff ends at 650 m (above the classify at 600 m), and
    # the sink loiter over the source (the scenario has no sink) is where the takeoff ended
    assert _takeoff_and_sink_z(build_missions(fleet_plan(PLAN, _scenario(agl=150.0)), _scenario(agl=150.0))["uav1"]) == (650.0, 650.0)
    # the option overrides the scenario's height; home-relative altitudes
    rel = build_missions(fleet_plan(PLAN, _scenario(agl=80.0)), _scenario(agl=80.0), MissionOptions(frame=AltFrame.RELATIVE, takeoff_agl_m=150.0))["uav1"]
    assert rel.items[0].z == 500.0 and _takeoff_and_sink_z(rel) == (150.0, 150.0)
    # placed in the air at 600 m, found on the ground at 500 m with takeoff_agl_m 50: the takeoff climbs to where the mission goes on
    vm = build_missions(fleet_plan(PLAN, _scenario(alt=600.0, on_ground=False, agl=50.0)), _scenario(alt=600.0, on_ground=False, agl=50.0), MissionOptions(on_ground=True, home_alt_m={"uav1": 500.0}))["uav1"]
    assert vm.items[0].z == 500.0 and _takeoff_and_sink_z(vm) == (600.0, 600.0)
    # no location item of these is below the takeoff's end
    assert min(it.z for it in vm.items[2:] if it.command in LOCATION_COMMANDS) == 600.0
    # airborne, not on the ground: no takeoff
    vm = build_missions(fleet_plan(PLAN, _scenario(alt=600.0, on_ground=False)), _scenario(alt=600.0, on_ground=False))["uav1"]
    assert not vm.on_ground and RoleKind.TAKEOFF not in [r.kind for r in vm.roles]


def test_a_task_below_home_is_refused_with_the_numbers() -> None:
    # home-relative altitudes count from the home the mission was built for (500 m): the classify is at 520 m
    vm = build_missions(fleet_plan(PLAN, _scenario(target_alt=420.0)), _scenario(target_alt=420.0), MissionOptions(frame=AltFrame.RELATIVE))["uav1"]
    check_start("uav1", vm, 500.0)
    check_start("uav1", vm, 520.0)
    with pytest.raises(StartError, match=r"^vehicle uav1: cannot fly from its home on the ground at 530\.0 m AMSL \(HOME_POSITION\): "
                                         r"(.*; )?item \d+ \(classify t1\) at 520\.0 m is 10\.0 m below it$") as info:
        check_start("uav1", vm, 530.0)
    assert info.value.exit_code == 2
    # placed in the air at 480 m, on the ground at 500 m
    vm = build_missions(fleet_plan(PLAN, _scenario(alt=480.0, on_ground=False)), _scenario(alt=480.0, on_ground=False), MissionOptions(on_ground=True, home_alt_m={"uav1": 500.0}))["uav1"]
    with pytest.raises(StartError, match=r"at 500\.0 m AMSL \(HOME_POSITION\): its start altitude 480\.0 m is 20\.0 m below it; .*"
                                         r"item \d+ \(sink\) at 480\.0 m is 20\.0 m below it$"):
        check_start("uav1", vm, 500.0, start_alt_m=480.0)


@pytest.fixture
def vehicle_500():  # type: ignore[no-untyped-def]
    """An `avops vehicle` whose home is at 47.0, 8.0, 500 m (it reports that in HOME_POSITION)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission", "vehicle", "--listen", "tcp:127.0.0.1:0", "--parent-pid", str(os.getpid()),
         "--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "500", "--heading-deg", "30", "--speedup", "5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        assert line.startswith("listening "), (line, proc.stderr.read() if proc.stderr else "")
        yield line.split()[1]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_dispatch_refuses_a_task_below_home_before_uploading(vehicle_500: str, tmp_path: Path) -> None:
    """`avops dispatch`: exit 2 naming the vehicle, the item and the altitudes; the autopilot keeps its empty mission."""
    (tmp_path / "s.toml").write_text(SCENARIO.format(alt=500, agl=80, target_alt=350, extra="on_ground = true"))
    (tmp_path / "plan.json").write_text(json.dumps(PLAN))
    r = subprocess.run([sys.executable, "-m", "mission", "dispatch", str(tmp_path / "plan.json"), "--scenario", str(tmp_path / "s.toml"),
                        "--vehicle", f"uav1={vehicle_500}", "--takeoff-agl-m", "120"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert re.fullmatch(r"StartError: vehicle uav1: cannot fly from its home on the ground at 500\.0 m AMSL \(HOME_POSITION\): "
                        r"(.*; )?item \d+ \(classify t1\) at 450\.0 m is 50\.0 m below it", r.stderr.strip().splitlines()[-1]), r.stderr
    assert "Traceback" not in r.stderr and "uploaded" not in r.stderr
    with Dispatcher() as d:
        d.connect("uav1", vehicle_500)
        assert len(d.download("uav1")) == 1  # home only: nothing was uploaded


def test_export_takeoff_height_option(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(SCENARIO.format(alt=500, agl=150, target_alt=500, extra="on_ground = true"))
    (tmp_path / "plan.json").write_text(json.dumps(PLAN))
    from mission import qgc

    for extra, takeoff_m in (([], 650.0), (["--takeoff-agl-m", "200"], 700.0)):
        r = subprocess.run([sys.executable, "-m", "mission", "export", str(tmp_path / "plan.json"), "--scenario", str(tmp_path / "s.toml"),
                            "--out", str(tmp_path / "out"), "--format", "wpl", *extra], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        items, _ = qgc.load(tmp_path / "out" / "uav1.waypoints")
        assert (items[1].command, items[1].z, items[-1].z) == (MavCmd.NAV_TAKEOFF, takeoff_m, takeoff_m)
    r = subprocess.run([sys.executable, "-m", "mission", "export", str(tmp_path / "plan.json"), "--scenario", str(tmp_path / "s.toml"),
                        "--out", str(tmp_path / "out"), "--takeoff-agl-m", "0"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "--takeoff-agl-m: expected a height > 0 m, found 0" in r.stderr


def test_avops_runs_first_missions_take_an_autopilot_on_the_ground_off() -> None:
    """avops run's missions: an autopilot the scenario puts on the ground takes off first in the first plan (its
    on_ground was dropped, and two ArduPlane SITL planes sat in AUTO on a waypoint for 2960 s); a replan's mission
    (flown from where the vehicle is) and an `avops vehicle` (always airborne) have no takeoff."""
    from mission.run_shaping import mission_scenario

    sc = parse_scenario(SCENARIO.format(alt=500.0, agl=80.0, target_alt=500.0, extra='on_ground = true\nautopilot = "tcp:127.0.0.1:5760"'))
    positions = {"uav1": (47.0, 8.0, 500.0)}
    targets = {"t1": (47.02, 8.01, 500.0)}

    def kinds(on_ground: bool, scenario=sc) -> list[RoleKind]:  # type: ignore[no-untyped-def]
        return [r.kind for r in build_missions(fleet_plan(PLAN, mission_scenario(scenario, positions, {"uav1": 30.0}, targets, on_ground)), mission_scenario(scenario, positions, {"uav1": 30.0}, targets, on_ground))["uav1"].roles]

    assert kinds(True)[:2] == [RoleKind.HOME, RoleKind.TAKEOFF]
    assert RoleKind.TAKEOFF not in kinds(False)
    assert RoleKind.TAKEOFF not in kinds(True, _scenario())
