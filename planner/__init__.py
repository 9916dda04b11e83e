"""The planner: the MILP of classify → attack → verify task assignment and scheduling over a fleet."""

from planner.errors import InfeasibleError, PlannerError, TableError
from planner.fuzzy import Triangle
from planner.plan import (Departure, ModelSize, Plan, PlanFormatError, PlannedTask, PlanStatus, Route, RouteEnd,
                          SolverReport, Visit, surviving_routes, validate_plan)
from planner.problem import DoneTask, Problem, Task
from planner.settings import FuzzyMethod, Objective, Planner, Settings, SettingsError, Solver
from planner.solve import (FORMULATIONS, Instance, Model, NoPlanInTimeError, Progress, earliest_schedule,
                           make_instance, solve)

__all__ = [
    "FORMULATIONS", "Departure", "DoneTask", "FuzzyMethod", "InfeasibleError", "Instance", "Model", "ModelSize",
    "NoPlanInTimeError", "Objective", "Plan", "PlanFormatError", "Planner", "PlanStatus", "PlannedTask", "PlannerError",
    "Progress",
    "Problem", "Route",
    "RouteEnd", "Settings", "SettingsError", "Solver", "SolverReport", "TableError", "Task", "Triangle", "Visit",
    "earliest_schedule", "make_instance", "solve", "surviving_routes", "validate_plan",
]
