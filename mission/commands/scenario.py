"""`avops scenario generate`: write a seeded random scenario (mission.scenario_gen) as TOML."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from logs.files import atomic_write
from mission.cliapp import app
from mission.scenario import parse_scenario
from mission.scenario_gen import GeneratorInputError, generate_scenario

scenario_app = typer.Typer(help="Scenario files: generate seeded random scenarios.", no_args_is_help=True)
app.add_typer(scenario_app, name="scenario")


def _integer(option: str, text: str | None) -> int | None:
    # parsed here, not by click, so that the message names the flag as every other one does (the help still
    # shows `<int>`, the form --seed takes in every command)
    if text is None:
        return None
    try:
        return int(text.strip())
    except ValueError:
        raise typer.BadParameter(f"{option}: expected an integer, found {text!r}") from None


@scenario_app.command("generate")
def generate_command(
    seed: str = typer.Option(..., "--seed", metavar="<int>", help="Seed of the draws (integer >= 0): same seed, same file."),
    targets: Optional[str] = typer.Option(None, "--targets", metavar="<int>", help="Number of targets, 1-5 (default: drawn)."),
    vehicles: Optional[str] = typer.Option(
        None, "--vehicles", metavar="<int>", help="Number of vehicles, n+1 to min(2n+2, 10) for n targets (default: drawn)."
    ),
    aircraft: Optional[str] = typer.Option(
        None, "--aircraft", help="Comma-separated aircraft of the registry to draw from (default: all; see avops aircraft)."
    ),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the scenario here (default: print it on stdout)."),
) -> None:
    """Generate a random scenario from SEED: 1-5 targets over 2-15 km, n+1 to 2n+2 vehicles 0-1000 m
    above or below their task heights, wind, turbulence, endurance limits and events (README,
    `avops scenario generate`)."""
    names = None if aircraft is None else [a.strip() for a in aircraft.split(",") if a.strip()]
    try:
        text = generate_scenario(
            _integer("--seed", seed), targets=_integer("--targets", targets), vehicles=_integer("--vehicles", vehicles),
            aircraft=names,
        )
    except GeneratorInputError as exc:
        raise typer.BadParameter(f"--{exc.option}: {exc.message}") from None
    if out is None:
        typer.echo(text, nl=False)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, text)  # through a temporary file beside it and a rename: never half a file
    sc = parse_scenario(text, str(out))
    kinds = ", ".join(sorted({v.aircraft for v in sc.vehicles}, key=str.lower))
    typer.echo(f"wrote {out}: {sc.name}, {len(sc.targets)} targets, {len(sc.vehicles)} vehicles ({kinds}), "
               f"{len(sc.events)} events")
