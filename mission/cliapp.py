"""The typer application that every `avops` subcommand registers on, and its shared options."""

from __future__ import annotations

import enum
import logging
import math
from typing import Any

import typer
from typer.core import TyperGroup

# --speedup of run and batch: `avops vehicle` runs at 0.01x to 10000x, the scenario's [run] speedup up to 1000x
SPEEDUP_RANGE = (0.01, 1000.0)



class OnGround(str, enum.Enum):
    """--on-ground of dispatch and export: whether the missions start with a takeoff."""

    AUTO = "auto"  # the scenario's on_ground (dispatch: else the autopilot's telemetry)
    YES = "yes"
    NO = "no"


class AttackEndChoice(str, enum.Enum):
    """--attack-end of dispatch and export: how an attack ends (mission.items.AttackEnd, or auto)."""

    AUTO = "auto"  # dispatch: termination, a loiter where the autopilot refuses it; export: a loiter
    TERMINATE = "terminate"
    LOITER = "loiter"


class _RootGroup(TyperGroup):
    """The `avops` group: --help lists the commands by name, as click does (typer lists them in the order their modules
    happened to register them: export and import before dispatch, logs after vehicle)."""

    def list_commands(self, ctx: Any) -> list[str]:  # typer's own copy of click's Context
        return sorted(super().list_commands(ctx))


app = typer.Typer(
    name="avops",
    cls=_RootGroup,
    help="avops: plan, fly and log classify/attack/verify missions of small fixed-wing fleets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # click's plain help: rich panels tag every switch `<bool>` as if it took a value, cut the
    # cells at 80 columns and read `[l, m, u]` in a docstring as markup
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version  # noqa: PLC0415

        typer.echo(f"avops {version('avops')}")
        raise typer.Exit(0)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks and debug logging."),
    _show_version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def check_number(flag: str, value: float | None, low: float | None = None, high: float | None = None, *,
                 above: bool = False, integer: bool = False) -> None:
    """Refuse (UsageError, exit 2, naming `flag`) a value that is not a finite number in [low, high] (low itself
    excluded with `above`; a whole number with `integer`); None (the flag not given) passes."""
    from mission.errors import UsageError  # noqa: PLC0415 - cliapp stays light: every command imports it

    if value is None:
        return
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (not integer or float(value).is_integer())
    ok = ok and (low is None or (value > low if above else value >= low)) and (high is None or value <= high)
    if not ok:
        bounds = [f"{'>' if above else '>='} {low:g}" if low is not None else "", f"<= {high:g}" if high is not None else ""]
        kind = "an integer" if integer else "a finite number"
        raise UsageError(f"{flag}: expected {kind} {' and '.join(b for b in bounds if b)}, found {value!r}".replace("  ", " "))
