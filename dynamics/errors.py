"""Errors of dynamics/: one base; bad input (exit code 2) and run failures (exit code 1)."""

from __future__ import annotations

import enum
from typing import TypeVar

E = TypeVar("E", bound=enum.Enum)


class DynamicsError(Exception):
    """Raised when a flight cannot be simulated or estimated."""

    exit_code = 1


class DynamicsInputError(DynamicsError):
    """Raised when an aircraft name, scenario value or option is invalid; the message names it."""

    exit_code = 2


def enum_member(enum_type: type[E], value: str | E, field: str) -> E:
    """The member of `enum_type` whose value is `value` (in any case); DynamicsInputError names `field`, the choices
    and what was found."""
    if isinstance(value, enum_type):
        return value
    try:
        return enum_type(str(value).lower())
    except ValueError:
        raise DynamicsInputError(f"{field}: expected one of {[m.value for m in enum_type]}, found {value!r}") from None
