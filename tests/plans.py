"""Fleet plans for tests from the parts of a plan's JSON a test names (the rest: an empty optimal plan), flat
flight-time tables and the planner benchmark's instances."""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from mission.items import read_fleet_plan
from mission.scenario import Scenario
from planner.plan import FleetPlan, Plan, PlannedTask
from planner.problem import Problem
from planner.vocabulary import Task

EMPTY_PLAN = {"status": "optimal", "objective": 0.0, "makespan": 0.0, "tasks": [], "departures": [], "routes": [],
              "model": {"formulation": "test", "binary": 0, "continuous": 0, "equality": 0, "inequality": 0},
              "solver": {"name": "test", "seconds": 0.0, "gap": 0.0}}


def scenario_of(data: dict[str, Any]) -> Scenario:
    """A scenario from the parts a test names (its name: 'test'), validated as a scenario file is."""
    return Scenario.model_validate({"name": "test", **data})


def fleet_plan(data: dict[str, Any], scenario: Scenario) -> FleetPlan:
    """`data` over EMPTY_PLAN, read as `avops dispatch` reads a plan file for `scenario`."""
    return read_fleet_plan({**EMPTY_PLAN, **data}, "test plan", scenario)


def tasks_plan(tasks: Sequence[tuple[str, str, str, float, tuple[float, float, float]]], clock_s: float = 0.0) -> FleetPlan:
    """A fleet plan of (target, task, vehicle, planned_time_s, planned_s) on the mission clock, its time 0 at
    `clock_s`; vehicles and targets named in the order they first appear."""
    vehicles = list(dict.fromkeys(v for _, _, v, _, _ in tasks))
    targets = list(dict.fromkeys(t for t, _, _, _, _ in tasks))
    planned = tuple(PlannedTask(targets.index(t), Task.from_label(k), vehicles.index(v), time_s - clock_s,
                                tuple(x - clock_s for x in tri)) for t, k, v, time_s, tri in tasks)  # type: ignore[misc]
    plan = replace(Plan.from_dict(EMPTY_PLAN), tasks=planned)
    return FleetPlan(plan, tuple(vehicles), tuple(targets), clock_s)


def named_plan(data: dict[str, Any], vehicle_names: Sequence[str], target_names: Sequence[str],
               clock_s: float = 0.0) -> FleetPlan:
    """`data` over EMPTY_PLAN as a fleet plan of these names, its time 0 at `clock_s`."""
    return FleetPlan.of(Plan.from_dict({**EMPTY_PLAN, **data}), vehicle_names, target_names, clock_s)


def flat_table(targets: int, vehicles: int, separation_s: float = 0.0, time_s: float = 1.0) -> Problem:
    """A table of `time_s` for every leg (one matrix for all vehicles and tasks) and this separation."""
    return Problem.from_table({"targets": targets, "vehicles": vehicles, "separation": separation_s,
                               "flight_time": [[time_s] * targets for _ in range(targets + vehicles)]})


def benchmark_table(seed: int, n: int, w: int) -> dict[str, Any]:
    """Instance `seed` of size n x w of the planner benchmark (benchmarks/planner.py's random_table: per-vehicle,
    per-task times around a map), which is a script, not a package."""
    spec = importlib.util.spec_from_file_location("planner_benchmark",
                                                  Path(__file__).resolve().parents[1] / "benchmarks" / "planner.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench.random_table(seed, n, w)
