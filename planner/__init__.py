"""The planner: the MILP of classify → attack → verify task assignment and scheduling over a fleet."""

import importlib
import sys
import types
from typing import Any

from planner.errors import InfeasibleError, NoPlanInTimeError, PlannerError, TableError
from planner.fuzzy import Triangle
from planner.plan import (Departure, DoneTask, ModelSize, Plan, PlanFormatError, PlannedTask, PlanStatus, Route,
                          RouteEnd, SolverReport, Visit)
from planner.problem import Problem
from planner.settings import Settings, SettingsError
from planner.validate import surviving_routes, validate_plan
from planner.vocabulary import Formulation, FuzzyMethod, Objective, Planner, Solver, Task

# planner.solve imports casadi (planner.milp): its names load on first use, so `import planner` (the vocabulary,
# plans, tables) stays light for every command that never solves
_SOLVE_NAMES = ("FORMULATIONS", "Instance", "Model", "Progress", "earliest_schedule", "make_instance", "solve",
                "time_routes")


class _Package(types.ModuleType):
    """The planner package: when planner/solve.py loads (however it is first imported), the import system sets
    `planner.solve` to that module; this takes the solve names from it instead, so `planner.solve` stays the
    function it has always been."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "solve" and isinstance(value, types.ModuleType):
            for solve_name in _SOLVE_NAMES:
                super().__setattr__(solve_name, getattr(value, solve_name))
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    if name in _SOLVE_NAMES:
        importlib.import_module("planner.solve")  # sets the solve names (_Package.__setattr__)
        return globals()[name]
    raise AttributeError(f"module 'planner' has no attribute {name!r}")


__all__ = [
    "FORMULATIONS", "Departure", "DoneTask", "Formulation", "FuzzyMethod", "InfeasibleError", "Instance", "Model",
    "ModelSize", "NoPlanInTimeError", "Objective", "Plan", "PlanFormatError", "Planner", "PlanStatus", "PlannedTask",
    "PlannerError", "Progress", "Problem", "Route", "RouteEnd", "Settings", "SettingsError", "Solver", "SolverReport",
    "TableError", "Task", "Triangle", "Visit", "earliest_schedule", "make_instance", "solve", "surviving_routes",
    "time_routes", "validate_plan",
]
