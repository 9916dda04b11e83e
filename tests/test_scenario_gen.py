"""Pins the scenario generator: same seed same text, every drawn value in its range, class frequencies, binding endurance, the CLI."""

from __future__ import annotations

import dataclasses
import math
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics.aircraft import aircraft_names, get_aircraft
from dynamics.geodesy import GeoPoint, distance_m
from dynamics.task_geometry import Task
from mission.scenario import LoseVehicle, NewTarget, Scenario, flight_time_table, parse_scenario, task_heights
from mission.scenario_gen import HEIGHT_LIMIT_M, GeneratorInputError, generate_scenario, height_limit_m
from planner import Settings, solve

ROOT = Path(__file__).resolve().parents[1]
RANGE_SEEDS = range(200)
CLASS_SEEDS = range(500)


def _geo(p) -> GeoPoint:  # type: ignore[no-untyped-def]
    return GeoPoint(p.lat_deg, p.lon_deg, p.alt_m)


def _new_targets(sc: Scenario) -> list:
    return [e.target for e in sc.events if isinstance(e, NewTarget)]


def _is_calm(sc: Scenario) -> bool:
    # the generator draws a wind of at least 0.1 m/s in every other seed
    return sc.environment.wind_speed_m_s == 0.0


@pytest.fixture(scope="module")
def scenarios() -> dict[int, Scenario]:
    return {s: parse_scenario(generate_scenario(s), f"gen-{s}") for s in CLASS_SEEDS}


def test_same_seed_same_text_whatever_the_global_state_and_hash_seed() -> None:
    """A seed gives one text: global random state, call order and PYTHONHASHSEED change nothing; seeds differ."""
    texts = {s: generate_scenario(s) for s in range(5)}
    random.seed(12345)
    assert [generate_scenario(s) for s in reversed(range(5))] == [texts[s] for s in reversed(range(5))]
    assert len(set(texts.values())) == 5
    flags = dict(targets=2, vehicles=4, aircraft=["t6texan2", "c172p"])
    assert generate_scenario(7, **flags) == generate_scenario(7, **flags)
    code = "import sys; from mission.scenario_gen import generate_scenario; sys.stdout.write(generate_scenario(3))"
    for hash_seed in ("1", "999"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, check=True)
        assert out.stdout == generate_scenario(3)


def test_every_seed_parses_and_every_value_is_in_its_range(scenarios: dict[int, Scenario]) -> None:
    """200 seeds: counts, spread, distances, ground and start heights, height limits, wind, separation,
    weight, sink, events inside the mission and the area, spare unlimited vehicles: all in range."""
    for seed in RANGE_SEEDS:
        sc = scenarios[seed]
        where = f"seed {seed}"
        heights = task_heights(sc)
        n, w = len(sc.targets), len(sc.vehicles)
        assert sc.name == f"gen-{seed}" and sc.environment.seed == seed, where
        assert 1 <= n <= 5 and n + 1 <= w <= min(2 * n + 2, 10), where
        assert sc.environment.method.value == "model" and sc.planner.objective.value == "makespan", where
        sites = [_geo(t.position) for t in sc.targets]
        news = [_geo(t.position) for t in _new_targets(sc)]
        gaps = [distance_m(a, b) for i, a in enumerate(sites) for b in sites[i + 1:]]
        if n >= 2:
            assert 2000.0 <= max(gaps) <= 15000.0, where
            assert min(gaps) >= 500.0, where
        grounds = [p.alt_m for p in sites + news]
        assert all(0.0 <= g <= 2000.0 for g in grounds), where
        top_ground = max(grounds)
        for slot, v in enumerate(sc.vehicles, 1):
            start = _geo(v.position)
            dists = [distance_m(start, s) for s in sites]
            j = dists.index(min(dists))
            assert 2000.0 <= dists[j] <= 15000.0, (where, v.name)
            assert abs(start.alt_m - heights.alt_m(sites[j], Task.CLASSIFY, slot)) <= 1000.0 + 1e-9, (where, v.name)
            assert start.alt_m >= top_ground + 150.0, (where, v.name)
            assert 0.0 <= v.heading_deg < 360.0, (where, v.name)
            # every height this aircraft flies stays within its limit: start, every task, the sink loiter
            limit = height_limit_m(v.aircraft)
            flown = [start.alt_m, sc.tasks.sink.alt_m + (slot - 1) * heights.altitude_step_m]
            flown += [heights.alt_m(p, task, slot) for p in sites + news for task in Task]
            assert max(flown) <= limit, (where, v.name, max(flown), limit)
        env = sc.environment
        slowest = min(get_aircraft(v.aircraft).cruise_tas_m_s for v in sc.vehicles)
        assert 0.0 <= env.wind_speed_m_s <= min(0.4 * slowest, 25.0), where
        assert 0.0 <= env.wind_from_deg < 360.0, where
        assert 3.0 <= sc.planner.separation_s <= 20.0 and 0.0 <= sc.planner.task_weight <= 1.0, where
        sink = sc.tasks.sink
        assert sink is not None and sink.alt_m >= top_ground, where
        # events: before any plan can be done (the latest target's first pass, straight line at the
        # best ground speed or the height change, whichever is longer, then attack and verify one
        # separation apart each), and a new target inside the target area
        def first_pass_s(v, slot: int, site: GeoPoint) -> float:  # type: ignore[no-untyped-def]
            ac = get_aircraft(v.aircraft)
            dh = heights.alt_m(site, Task.CLASSIFY, slot) - v.position.alt_m
            climb = max(0.0, abs(dh) - 5.0) / (ac.climb_rate_m_s if dh > 0 else ac.sink_rate_m_s)
            return max(distance_m(_geo(v.position), site) / (ac.cruise_tas_m_s + env.wind_speed_m_s), climb)

        earliest_end = max(min(first_pass_s(v, k, s) for k, v in enumerate(sc.vehicles, 1)) for s in sites)
        earliest_end += 2.0 * sc.planner.separation_s
        for e in sc.events:
            assert 0.0 < e.time_s < earliest_end, (where, e, earliest_end)
        for p in news:
            assert all(distance_m(p, s) >= 500.0 for s in sites), where
            assert all(distance_m(p, s) <= (max(gaps) if n >= 2 else 7500.0) for s in sites), where
        limited = [v for v in sc.vehicles if v.endurance_s is not None]
        assert w - len(limited) >= n + 1 + len(sc.events), (where, "not enough unlimited vehicles to stay feasible")


def test_class_frequencies_over_500_seeds(scenarios: dict[int, Scenario]) -> None:
    """Calm (wind 0, turbulence none, no events) in 1/5, lose_vehicle in 15 %, new_target in 15 % of
    seeds (within 4 binomial sd), endurance limits in about 30 %; every turbulence and aircraft drawn."""
    total = len(CLASS_SEEDS)

    def within(count: int, p: float) -> bool:
        return abs(count - total * p) <= 4.0 * math.sqrt(total * p * (1.0 - p))

    calm = [s for s in CLASS_SEEDS if _is_calm(scenarios[s])]
    lose = [s for s in CLASS_SEEDS if any(isinstance(e, LoseVehicle) for e in scenarios[s].events)]
    new = [s for s in CLASS_SEEDS if _new_targets(scenarios[s])]
    limited = [s for s in CLASS_SEEDS if any(v.endurance_s is not None for v in scenarios[s].vehicles)]
    assert within(len(calm), 0.2), len(calm)
    assert all(scenarios[s].environment.turbulence.value == "none" and not scenarios[s].events for s in calm)
    assert within(len(lose), 0.15), len(lose)
    assert within(len(new), 0.15), len(new)
    assert within(len(limited), 0.3), len(limited)
    assert {scenarios[s].environment.turbulence.value for s in CLASS_SEEDS} == {"none", "light", "moderate"}
    kinds = {v.aircraft for s in CLASS_SEEDS for v in scenarios[s].vehicles}
    assert kinds == set(aircraft_names())


def test_flags_fix_the_counts_and_restrict_the_aircraft() -> None:
    """--targets, --vehicles and --aircraft are obeyed; bad values raise GeneratorInputError naming the argument."""
    for seed in range(20):
        sc = parse_scenario(generate_scenario(seed, targets=3, vehicles=5, aircraft=["J3Cub"]))
        assert len(sc.targets) == 3 and len(sc.vehicles) == 5
        assert {v.aircraft for v in sc.vehicles} == {"J3Cub"}
    for kwargs, option in (
        (dict(targets=0), "targets"), (dict(targets=6), "targets"), (dict(targets=2, vehicles=2), "vehicles"),
        (dict(targets=2, vehicles=7), "vehicles"), (dict(aircraft=["c172p", "Cessna"]), "aircraft"),
        (dict(aircraft=[]), "aircraft"), (dict(targets=True), "targets"),
    ):
        with pytest.raises(GeneratorInputError) as info:
            generate_scenario(1, **kwargs)  # type: ignore[arg-type]
        assert info.value.option == option and info.value.exit_code == 2
    with pytest.raises(GeneratorInputError, match="^seed: expected an integer >= 0, found -1$"):
        generate_scenario(-1)


def test_every_registry_aircraft_has_a_measured_height_limit() -> None:
    """A new aircraft in the registry needs its altitude limit measured (see mission/scenario_gen.py)."""
    assert sorted(HEIGHT_LIMIT_M, key=str.lower) == aircraft_names()


@pytest.mark.slow
def test_height_limits_hold_in_jsbsim() -> None:
    """At its height limit each aircraft trims at cruise TAS and climbs into that height at its
    guidance climb rate (within 2 %): the model's performance holds at every height generated."""
    from dynamics.guidance import Pilot

    for name in aircraft_names():
        ac = get_aircraft(name)
        limit = height_limit_m(name)
        fdm = ac.start_fdm(GeoPoint(47.0, 8.0, limit - 300.0))
        pilot = Pilot(fdm, ac.guidance)
        pilot.hold(alt_m=limit)
        s0 = pilot.step_until(lambda st: st.alt_m >= limit - 240.0, 600.0)
        s1 = pilot.step_until(lambda st: st.alt_m >= limit - 60.0, 600.0)
        climb = (s1.alt_m - s0.alt_m) / (s1.time_s - s0.time_s)
        assert climb >= 0.98 * ac.climb_rate_m_s, (name, climb)
        ac.start_fdm(GeoPoint(47.0, 8.0, limit))  # raises TrimError if it cannot fly level there


def _assignment(plan) -> list:  # type: ignore[no-untyped-def]
    return sorted((r.vehicle, tuple((v.target, v.task.label) for v in r.visits)) for r in plan.routes)


@pytest.mark.slow
def test_endurance_binds_in_at_least_10_percent_of_seeds() -> None:
    """20 seeds of 1-2 targets, timed by the model and planned with and without their endurance
    limits: the objective or the assignment changes in >= 2 of them; events fall before the plan ends."""
    binds = []
    for seed in range(20):
        sc = parse_scenario(generate_scenario(seed, targets=1 + seed % 2))
        if not (sc.events or any(v.endurance_s is not None for v in sc.vehicles)):
            continue
        table = flight_time_table(sc, samples=2, workers=1)
        limited = solve(table, Settings())
        for e in sc.events:
            assert e.time_s < limited.makespan, (seed, e.time_s, limited.makespan)
        if all(math.isinf(e) for e in table.endurance) or all(v.endurance_s is None for v in sc.vehicles):
            continue
        free = solve(dataclasses.replace(table, endurance=(math.inf,) * table.n_vehicles), Settings())
        if abs(limited.objective - free.objective) > 1e-6 * abs(free.objective) or _assignment(limited) != _assignment(free):
            binds.append(seed)
    assert len(binds) >= 2, binds


def _avops(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_cli_writes_a_scenario_that_avops_times_accepts(tmp_path: Path) -> None:
    """`avops scenario generate --seed 3 --out f.toml` writes the generator's text (nothing else beside
    it), which `avops times` reads; without --out the same text goes to stdout."""
    out = _avops("scenario", "generate", "--seed", "3", "--out", "f.toml", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "f.toml").read_text(encoding="utf-8") == generate_scenario(3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.toml"]
    printed = _avops("scenario", "generate", "--seed", "3", cwd=tmp_path)
    assert printed.returncode == 0 and printed.stdout == generate_scenario(3)
    times = _avops("times", "f.toml", "--out", "t.json", "--samples", "1", cwd=tmp_path)
    assert times.returncode == 0, times.stderr
    assert (tmp_path / "t.json").exists()


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--targets", "0"], "--targets"),
        (["--targets", "99"], "--targets"),
        (["--targets", "two"], "--targets"),
        (["--targets", "2", "--vehicles", "9"], "--vehicles"),
        (["--aircraft", "c172p,Concorde"], "--aircraft"),
        (["--seed", "-4"], "--seed"),
    ],
)
def test_cli_bad_flags_exit_2_naming_the_flag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str], args: list[str], flag: str) -> None:
    """A bad flag exits 2 with a message naming it, no traceback, and writes nothing."""
    from mission.cli import main

    monkeypatch.chdir(tmp_path)
    seed = [] if "--seed" in args else ["--seed", "3"]
    with pytest.raises(SystemExit) as info:
        main(["scenario", "generate", *seed, *args, "--out", "f.toml"])
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert f"{flag}:" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
