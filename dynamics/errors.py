"""Errors of dynamics/: one base; bad input (exit code 2) and run failures (exit code 1)."""


class DynamicsError(Exception):
    """Raised when a flight cannot be simulated or estimated."""

    exit_code = 1


class DynamicsInputError(DynamicsError):
    """Raised when an aircraft name, scenario value or option is invalid; the message names it."""

    exit_code = 2
