"""The typer application that every `avops` subcommand registers on, and its shared options."""

from __future__ import annotations

import logging

import typer

app = typer.Typer(
    name="avops",
    help="avops: plan, fly and log classify/attack/verify missions of small fixed-wing fleets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks and debug logging."),
) -> None:
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
