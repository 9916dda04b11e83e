"""Errors of the planner: one base, bad input (exit code 2) and outcomes such as infeasible (exit code 1)."""


class PlannerError(Exception):
    """Raised when the planner cannot do what was asked."""

    exit_code = 1


class TableError(PlannerError):
    """Raised when a flight-time table is malformed; the message names the file, field path, expected and found."""

    exit_code = 2


class InfeasibleError(PlannerError):
    """Raised when no plan exists (or none was found in the time limit); the message says why."""

    exit_code = 1


class NoPlanInTimeError(InfeasibleError):
    """Raised when the time limit struck before the solver found any plan (exit code 1)."""
