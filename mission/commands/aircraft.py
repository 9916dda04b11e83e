"""`avops aircraft`: list the aircraft registry with its characterised figures, or regenerate them."""

from __future__ import annotations

import json
from typing import Optional

import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from dynamics.aircraft import aircraft_names, characterise, get_aircraft, performance, write_committed_data
from dynamics.fdm import JSBSIM_VERSION
from mission.cliapp import app


@app.command("aircraft")
def aircraft_command(
    name: Optional[str] = typer.Argument(None, help="Show (or with --characterise, regenerate) only this aircraft."),
    characterise_: bool = typer.Option(
        False, "--characterise", help="Fly the aircraft in JSBSim again and rewrite dynamics/aircraft_data.json."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON instead of a table."),
) -> None:
    """The registered aircraft: operating point and performance characterised from JSBSim runs."""
    names = [get_aircraft(name).name] if name is not None else aircraft_names()
    err = Console(stderr=True)
    if characterise_:
        perfs = []
        with Progress(console=err, transient=True) as progress:
            task = progress.add_task("characterising", total=len(names))
            for n in names:
                progress.update(task, description=f"characterising {n}")
                perfs.append(characterise(n))
                progress.advance(task)
        path = write_committed_data(perfs)
        err.print(f"wrote {path} (JSBSim {JSBSIM_VERSION}: {', '.join(names)})")
    else:
        perfs = [performance(n) for n in names]
    if as_json:
        typer.echo(json.dumps({p.aircraft: p.to_json() for p in perfs}, indent=2))
        return
    table = Table(title=f"Aircraft (JSBSim {JSBSIM_VERSION}, characterised at cruise, calm air)", title_justify="left")
    columns = (
        "name", "cruise alt m", "TAS m/s", "throttle", "bank deg", "turn R m", "turn deg/s",
        "loiter R m", "loiter 360 s", "climb m/s", "max climb m/s", "sink m/s", "fuel kg/h", "endurance h",
    )
    for c in columns:
        table.add_column(c, justify="left" if c == "name" else "right")
    for p in perfs:
        table.add_row(
            p.aircraft,
            f"{p.cruise_alt_m:.0f}",
            f"{p.cruise_tas_m_s:.1f}",
            f"{p.cruise_throttle_norm:.2f}",
            f"{p.bank_limit_deg:.0f}",
            f"{p.turn_radius_m:.0f}",
            f"{p.turn_rate_deg_s:.2f}",
            f"{p.loiter_radius_m:.0f}",
            f"{p.loiter_period_s:.1f}",
            f"{p.climb_rate_m_s:.2f}",
            f"{p.max_climb_rate_m_s:.2f}",
            f"{p.sink_rate_m_s:.2f}",
            f"{p.fuel_flow_kg_s * 3600.0:.1f}",
            f"{p.endurance_s / 3600.0:.1f}",
        )
    Console().print(table)
    for n in names:
        ac = get_aircraft(n)
        typer.echo(f"{ac.name}: {ac.description} (JSBSim model {ac.model}{', gear up' if ac.gear_up else ''})")
