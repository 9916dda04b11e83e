"""Pins the scenario file: the examples load, bad files fail with exit code 2 naming the field path, TOML round trips."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.errors import ScenarioError
from mission.scenario import (
    EnvironmentSection,
    LoseVehicle,
    NewTarget,
    PlannerSection,
    Position,
    RunSection,
    Scenario,
    TasksSection,
    Target,
    Vehicle,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
name = "t"
[planner]
task_weight = 0.1
separation_s = 5.0
[environment]
wind_speed_m_s = 4.0
wind_from_deg = 270.0
turbulence = "light"
samples = 8
seed = 1
[tasks]
sink = {lat_deg = 47.02, lon_deg = 8.0, alt_m = 600}
[[vehicles]]
name = "uav1"
aircraft = "c172p"
position = {lat_deg = 47.0, lon_deg = 7.95, alt_m = 600}
heading_deg = 90
endurance_s = 3600
[[vehicles]]
name = "uav2"
aircraft = "J3Cub"
position = {lat_deg = 47.0, lon_deg = 7.96, alt_m = 600}
[[targets]]
name = "t1"
position = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 400}
[[events]]
time_s = 300
kind = "lose_vehicle"
vehicle = "uav1"
[[events]]
time_s = 400
kind = "new_target"
target = {name = "t2", position = {lat_deg = 47.01, lon_deg = 8.02, alt_m = 400}}
"""


def _bad(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


# (case, TOML text, field path the message must name, a fragment of what it says)
BAD = [
    ("missing name", _bad('name = "t"\n', ""), ": name: ", "required field missing"),
    ("missing vehicles", GOOD[: GOOD.index("[[vehicles]]")] + GOOD[GOOD.index("[[targets]]") :].replace('vehicle = "uav1"', 'vehicle = "x"'), "vehicles", "required field missing"),
    ("missing targets", _bad('[[targets]]\nname = "t1"\nposition = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 400}\n', ""), "targets", "required field missing"),
    ("missing vehicle name", _bad('name = "uav2"\n', ""), "vehicles[1].name", "required field missing"),
    ("missing position field", _bad("lon_deg = 7.96, alt_m = 600}", "lon_deg = 7.96}"), "vehicles[1].position.alt_m", "required field missing"),
    ("unknown aircraft", _bad('"J3Cub"', '"c172"'), "vehicles[1].aircraft", "did you mean 'c172p'"),
    ("lat out of range", _bad("lat_deg = 47.0, lon_deg = 7.95", "lat_deg = 97.0, lon_deg = 7.95"), "vehicles[0].position.lat_deg", "<= 90"),
    ("lon out of range", _bad("lon_deg = 8.0, alt_m = 400}\n[[events]]", "lon_deg = 181.0, alt_m = 400}\n[[events]]"), "targets[0].position.lon_deg", "<= 180"),
    ("negative endurance", _bad("endurance_s = 3600", "endurance_s = -5"), "vehicles[0].endurance_s", "> 0"),
    ("duplicate vehicle", _bad('name = "uav2"', 'name = "uav1"'), "vehicles[1].name", "unique vehicle name"),
    ("duplicate target via event", _bad('{name = "t2"', '{name = "t1"'), "events[1].target.name", "new target name"),
    ("heading as text", _bad("heading_deg = 90", 'heading_deg = "east"'), "vehicles[0].heading_deg", "valid number"),
    ("samples as float", _bad("samples = 8", "samples = 8.5"), "environment.samples", "integer"),
    ("samples as string", _bad("samples = 8", 'samples = "8"'), "environment.samples", "integer"),
    ("seed as bool", _bad("seed = 1", "seed = true"), "environment.seed", "integer"),
    ("bad turbulence", _bad('"light"', '"severe"'), "environment.turbulence", "'none', 'light' or 'moderate'"),
    ("bad method", _bad("seed = 1", 'seed = 1\nmethod = "guess"'), "environment.method", "'model' or 'simulate'"),
    ("negative wind", _bad("wind_speed_m_s = 4.0", "wind_speed_m_s = -1.0"), "environment.wind_speed_m_s", ">= 0"),
    ("unknown key", _bad("separation_s = 5.0", "separation_s = 5.0\nseperation = 1"), "planner.seperation", "unknown key"),
    ("unknown section", GOOD + "\n[weather]\nrain = true\n", "weather", "unknown key"),
    ("unknown event kind", _bad('kind = "lose_vehicle"', 'kind = "explode"'), "events[0]", "kind one of"),
    ("event for unknown vehicle", _bad('vehicle = "uav1"', 'vehicle = "uav9"'), "events[0].vehicle", "name of a vehicle"),
    ("negative event time", _bad("time_s = 300", "time_s = -3"), "events[0].time_s", ">= 0"),
    ("bad autopilot", _bad("endurance_s = 3600", 'endurance_s = 3600\nautopilot = "serial:/dev/ttyS0"'), "vehicles[0].autopilot", "match pattern"),
    ("nan altitude", _bad("lon_deg = 7.96, alt_m = 600}", "lon_deg = 7.96, alt_m = nan}"), "vehicles[1].position.alt_m", "finite"),
    ("targets not a list", _bad('name = "t"\n', 'name = "t"\ntargets = "all"\n').replace('[[targets]]\nname = "t1"\nposition = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 400}\n', ""), ": targets: ", "found 'all'"),
    ("bad TOML", _bad("[tasks]", "[tasks"), "line", "valid TOML"),
    ("empty name", _bad('name = "t"', 'name = ""'), "name", "1 to 64 letters, digits"),
    ("negative alpha", _bad("task_weight = 0.1", "task_weight = 0.1\nalpha = -0.5"), "planner.alpha", ">= 0"),
    ("bad objective", _bad("task_weight = 0.1", 'task_weight = 0.1\nobjective = "fastest"'), "planner.objective", "makespan"),
]


def test_there_are_at_least_twenty_distinct_bad_files() -> None:
    """The bad-file corpus has >= 20 distinct cases covering the issue's kinds of mistake."""
    assert len({text for _, text, _, _ in BAD}) == len(BAD) >= 20


@pytest.mark.parametrize("case,text,path,fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_is_an_exit_2_error_naming_the_field(tmp_path: Path, case: str, text: str, path: str, fragment: str) -> None:
    """Each bad file raises ScenarioError (exit code 2) whose message names the file, the field path and the problem."""
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    msg = str(info.value)
    assert info.value.exit_code == 2
    assert msg.startswith(f"{f}: ")
    assert path in msg, msg
    assert fragment in msg, msg


@pytest.mark.parametrize("index", [5, 6, 9, 11, 26])
def test_bad_scenario_exits_2_through_the_cli(tmp_path: Path, index: int) -> None:
    """`avops times BAD.toml` exits 2 with `ScenarioError: <file>: <field path>: ...` on stderr."""
    case, text, path, fragment = BAD[index]
    f = tmp_path / "bad.toml"
    f.write_text(text)
    r = subprocess.run([sys.executable, "-m", "mission", "times", str(f), "--out", str(tmp_path / "t.json")],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2, (case, r.stderr)
    assert r.stderr.startswith(f"ScenarioError: {f}: ")
    assert path in r.stderr and fragment in r.stderr
    assert not (tmp_path / "t.json").exists()


def test_missing_file_is_exit_2(tmp_path: Path) -> None:
    """A scenario path that does not exist is a ScenarioError naming it."""
    with pytest.raises(ScenarioError, match="cannot read the scenario file") as info:
        load_scenario(tmp_path / "nope.toml")
    assert info.value.exit_code == 2


def test_examples_load_with_the_documented_content() -> None:
    """examples/paper.toml is 3 c172p vehicles and 1 target; demo.toml is 2 targets, 4 vehicles, >= 2 types, wind."""
    paper = load_scenario(ROOT / "examples" / "paper.toml")
    assert (len(paper.vehicles), len(paper.targets)) == (3, 1)
    demo = load_scenario(ROOT / "examples" / "demo.toml")
    assert (len(demo.vehicles), len(demo.targets)) == (4, 2)
    assert len({v.aircraft for v in demo.vehicles}) >= 2
    assert demo.environment.wind_speed_m_s > 0


def test_paper_example_source_distances_are_in_the_papers_proportions() -> None:
    """The paper scenario's vehicles start 3.70, 4.24 and 5.38 km from the target (WGS-84, 1 m)."""
    from dynamics.geodesy import GeoPoint, distance_m

    sc = load_scenario(ROOT / "examples" / "paper.toml")
    t = sc.targets[0].position
    d = [distance_m(GeoPoint(v.position.lat_deg, v.position.lon_deg), GeoPoint(t.lat_deg, t.lon_deg)) for v in sc.vehicles]
    assert d == pytest.approx([3700.0, 4240.0, 5380.0], abs=1.0)


def test_defaults_fill_optional_sections() -> None:
    """A minimal file gets the documented defaults (makespan, model, no wind, 200/30/200 m, step 30 m, speedup unset)."""
    sc = parse_scenario(
        'name = "m"\n[[vehicles]]\nname = "a"\naircraft = "c172p"\nposition = {lat_deg = 1.0, lon_deg = 2.0, alt_m = 500}\n'
        '[[targets]]\nname = "t"\nposition = {lat_deg = 1.0, lon_deg = 2.01, alt_m = 0}\n'
    )
    assert sc.planner.objective.value == "makespan" and sc.environment.method.value == "model"
    assert (sc.tasks.classify_agl_m, sc.tasks.attack_agl_m, sc.tasks.verify_agl_m, sc.tasks.altitude_step_m) == (200, 30, 200, 30)
    assert sc.environment.wind_speed_m_s == 0.0 and sc.run.speedup is None and sc.events == ()


# --- hypothesis round trip -------------------------------------------------------------------

_names = st.from_regex(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,11}", fullmatch=True)  # names are identifiers (mission.paths)
_finite = dict(allow_nan=False, allow_infinity=False)
_positions = st.builds(
    Position,
    lat_deg=st.floats(-90, 90, **_finite),
    lon_deg=st.floats(-180, 180, **_finite),
    alt_m=st.floats(-100, 20000, **_finite),
)
_airborne = st.builds(Position, lat_deg=st.floats(-90, 90, **_finite), lon_deg=st.floats(-180, 180, **_finite),
                      alt_m=st.floats(20, 15000, **_finite))


@st.composite
def _scenarios(draw) -> Scenario:  # type: ignore[no-untyped-def]
    vnames = draw(st.lists(_names, min_size=1, max_size=4, unique=True))
    tnames = draw(st.lists(_names, min_size=2, max_size=5, unique=True))
    vehicles = tuple(
        Vehicle(
            name=n,
            aircraft=draw(st.sampled_from(["c172p", "J3Cub", "t6texan2"])),
            position=draw(_airborne),
            heading_deg=draw(st.floats(0, 360, **_finite)),
            endurance_s=draw(st.none() | st.floats(0.001, 1e6, **_finite)),
            autopilot=draw(st.none() | st.just(f"tcp:127.0.0.1:{5760 + k}")),  # one vehicle per autopilot
        )
        for k, n in enumerate(vnames)
    )
    targets = tuple(Target(name=n, position=draw(_positions)) for n in tnames[:-1])
    events = []
    if draw(st.booleans()):
        events.append(LoseVehicle(time_s=draw(st.floats(0, 1e4, **_finite)), kind="lose_vehicle", vehicle=vnames[0]))
    if draw(st.booleans()):
        events.append(NewTarget(time_s=draw(st.floats(0, 1e4, **_finite)), kind="new_target", target=Target(name=tnames[-1], position=draw(_positions))))
    return Scenario(
        name=draw(_names),
        planner=PlannerSection(
            task_weight=draw(st.floats(0, 10, **_finite)),
            separation_s=draw(st.floats(0, 100, **_finite)),
            solver=draw(st.sampled_from(["cbc", "highs", "bonmin"])),
            fuzzy=draw(st.none() | st.sampled_from(["expected", "robust"])),
            alpha=draw(st.none() | st.floats(0, 1, **_finite)),
            formulation=draw(st.none() | _names),
        ),
        environment=EnvironmentSection(
            wind_speed_m_s=draw(st.floats(0, 25, **_finite)),
            wind_from_deg=draw(st.floats(0, 360, **_finite)),
            turbulence=draw(st.sampled_from(["none", "light", "moderate"])),
            samples=draw(st.integers(1, 10000)),
            seed=draw(st.integers(0, 2**40)),
            method=draw(st.sampled_from(["model", "simulate"])),
        ),
        tasks=TasksSection(
            classify_agl_m=draw(st.floats(0.5, 5000, **_finite)),
            altitude_step_m=draw(st.floats(0, 1000, **_finite)),
            sink=draw(st.none() | _positions),
        ),
        run=RunSection(speedup=draw(st.floats(0.01, 1000, **_finite))),
        vehicles=vehicles,
        targets=targets,
        events=tuple(events),
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_scenarios())
def test_scenario_round_trips_through_toml(sc: Scenario) -> None:
    """Any valid scenario written by scenario_to_toml reads back equal (names, floats, optional keys)."""
    assert parse_scenario(scenario_to_toml(sc)) == sc
