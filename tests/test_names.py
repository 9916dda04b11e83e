"""Names are identifiers, and every file avops writes under a name stays inside the folder it was told to write into."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from mission.cli import main
from mission.errors import ScenarioError, UsageError
from mission.fleet import Fleet, VehicleSpec
from mission.paths import name_problem, output_path
from mission.scenario import ALT_FLOOR_M, parse_scenario

ROOT = Path(__file__).resolve().parents[1]

GOOD = ["uav1", "UAV-2", "t_3", "a.b", "0", "x" * 64, "cub-J3.7"]
BAD = ["", ".", "..", ".hidden", "../x", "/tmp/x", "a/b", "a\\b", "uav1/fix", "a b", "tab\t", "é", "x" * 65, "a:b", "*"]


@pytest.mark.parametrize("name", GOOD)
def test_a_valid_name_joins_its_folder(tmp_path: Path, name: str) -> None:
    assert name_problem(name) is None
    assert output_path(tmp_path, name, ".plan") == tmp_path / f"{name}.plan"
    assert output_path(".", name, ".mcap") == Path(f"{name}.mcap")  # the default outputs stay where they were


@pytest.mark.parametrize("name", BAD)
def test_a_name_that_is_no_identifier_is_refused(tmp_path: Path, name: str) -> None:
    """Refused with exit 2, naming what the name is and quoting it; nothing is created."""
    with pytest.raises(UsageError) as caught:
        output_path(tmp_path, name, ".plan", "vehicle name")
    assert caught.value.exit_code == 2
    assert str(caught.value).startswith("vehicle name: expected a name of 1 to 64 letters, digits") and repr(name) in str(caught.value)
    assert list(tmp_path.iterdir()) == []


def test_a_symbolic_link_out_of_the_folder_is_refused(tmp_path: Path) -> None:
    """uav1.plan already a link to a file elsewhere: writing through it would leave the folder."""
    (tmp_path / "out").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out" / "uav1.plan").symlink_to(tmp_path / "elsewhere" / "victim")
    with pytest.raises(UsageError, match=r"expected a file inside .*out, found .*uav1\.plan resolving to .*elsewhere/victim"):
        output_path(tmp_path / "out", "uav1", ".plan")


def _scenario(**names: str) -> str:
    v1, v2, t, s = names.get("v1", "uav1"), names.get("v2", "uav2"), names.get("t", "t1"), names.get("s", "n")
    return (f'name = {json.dumps(s)}\n'
            f'[[vehicles]]\nname = {json.dumps(v1)}\naircraft = "c172p"\nposition = {{lat_deg = 47.0, lon_deg = 7.95, alt_m = 600}}\n'
            f'[[vehicles]]\nname = {json.dumps(v2)}\naircraft = "c172p"\nposition = {{lat_deg = 46.97, lon_deg = 7.98, alt_m = 600}}\n'
            f'[[targets]]\nname = {json.dumps(t)}\nposition = {{lat_deg = 47.0, lon_deg = 8.0, alt_m = 450}}\n')


@pytest.mark.parametrize("name", BAD)
@pytest.mark.parametrize("field", ["s", "v1", "t"])
def test_scenario_names_are_checked_on_load(field: str, name: str) -> None:
    path = {"s": "name", "v1": "vehicles[0].name", "t": "targets[0].name"}[field]
    with pytest.raises(ScenarioError) as caught:
        parse_scenario(_scenario(**{field: name}), "s.toml")
    assert f"s.toml: {path}: expected a name of 1 to 64 letters" in str(caught.value)


@pytest.mark.parametrize("name", GOOD)
def test_valid_scenario_names_load(name: str) -> None:
    sc = parse_scenario(_scenario(s=name, v1=name, t=name), "s.toml")
    assert sc.name == sc.vehicles[0].name == sc.targets[0].name == name


def test_the_altitude_floor_is_minus_100_m() -> None:
    """-100 m is a position (Death Valley is -86 m); below it, or the Dead Sea's -430 m, is refused."""
    assert ALT_FLOOR_M == -100.0
    ok = _scenario().replace("alt_m = 450", "alt_m = -100")
    assert parse_scenario(ok).targets[0].position.alt_m == -100.0
    with pytest.raises(ScenarioError, match=r"targets\[0\]\.position\.alt_m: expected a number >= -100.0, found -400"):
        parse_scenario(_scenario().replace("alt_m = 450", "alt_m = -400"), "s.toml")


def test_fleet_refuses_a_vehicle_name_before_starting_any_vehicle(tmp_path: Path) -> None:
    """The fleet's <name>.stderr.log is output_path(log_dir, name): a bad name stops the start before any process."""
    logs = tmp_path / "logs"
    fleet = Fleet([VehicleSpec("uav1", 47.0, 8.0, 600.0, 0.0, sysid=1), VehicleSpec("../../x", 47.0, 8.0, 600.0, 0.0, sysid=2)],
                  log_dir=logs)
    with pytest.raises(UsageError, match=r"vehicle name: expected a name .*found '\.\./\.\./x'"):
        fleet.start()
    assert not fleet.vehicles
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["logs"]


def _avops(*args: object) -> int:
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.mark.slow
def test_export_writes_only_inside_its_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """times -> plan -> export: --out holds exactly <vehicle>.plan and .waypoints of each vehicle, nothing else moved."""
    s = tmp_path / "s.toml"
    s.write_text(_scenario(v1="uav-1", v2="uav.2").replace('name = "n"', 'name = "n"\n[environment]\nsamples = 1'))
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert _avops("times", s, "--out", tmp_path / "t.json") == 0
        assert _avops("plan", tmp_path / "t.json", "--out", tmp_path / "p.json") == 0
        assert _avops("export", tmp_path / "p.json", "--scenario", s, "--out", tmp_path / "out") == 0
    finally:
        os.chdir(here)
    capsys.readouterr()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["uav-1.plan", "uav-1.waypoints", "uav.2.plan", "uav.2.waypoints"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.json", "s.toml", "t.json"]
