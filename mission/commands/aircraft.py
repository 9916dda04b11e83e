"""`avops aircraft`: list the aircraft registry with its characterised figures, or regenerate them."""

from __future__ import annotations

import json
from typing import Optional

import typer
from rich import box
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from dynamics.aircraft import aircraft_names, characterise, get_aircraft, performance, write_committed_data
from dynamics.fdm import JSBSIM_VERSION
from mission.cliapp import app


@app.command("aircraft")
def aircraft_command(
    name: Optional[str] = typer.Argument(None, metavar="NAME", help="Show (or with --characterise, regenerate) only this aircraft."),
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
    # one column per aircraft and one row per figure: five aircraft fit 80 columns, fourteen figures did not
    table = Table(title=f"Aircraft (JSBSim {JSBSIM_VERSION}, characterised at cruise, calm air)", title_justify="left",
                  box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("", justify="left", no_wrap=True)
    for p in perfs:
        table.add_column(p.aircraft, justify="right", no_wrap=True)
    rows = (
        ("cruise alt m", lambda p: f"{p.cruise_alt_m:.0f}"),
        ("cruise TAS m/s", lambda p: f"{p.cruise_tas_m_s:.1f}"),
        ("throttle", lambda p: f"{p.cruise_throttle_norm:.2f}"),
        ("bank limit deg", lambda p: f"{p.bank_limit_deg:.0f}"),
        ("turn radius m", lambda p: f"{p.turn_radius_m:.0f}"),
        ("turn rate deg/s", lambda p: f"{p.turn_rate_deg_s:.2f}"),
        ("loiter radius m", lambda p: f"{p.loiter_radius_m:.0f}"),
        ("loiter 360 s", lambda p: f"{p.loiter_period_s:.1f}"),
        ("climb m/s", lambda p: f"{p.climb_rate_m_s:.2f}"),
        ("max climb m/s", lambda p: f"{p.max_climb_rate_m_s:.2f}"),
        ("sink m/s", lambda p: f"{p.sink_rate_m_s:.2f}"),
        # electric models burn no fuel: their endurance is not a fuel figure (0 in the data), say so
        ("fuel kg/h", lambda p: f"{p.fuel_flow_kg_s * 3600.0:.1f}" if p.fuel_flow_kg_s > 0 else "none"),
        ("endurance h", lambda p: f"{p.endurance_s / 3600.0:.1f}" if p.fuel_flow_kg_s > 0 else "unlimited"),
    )
    for label, cell in rows:
        table.add_row(label, *(cell(p) for p in perfs))
    console = Console(highlight=False)
    console.print(table)
    for n in names:
        ac = get_aircraft(n)
        console.print(f"{ac.name}: {ac.description} (JSBSim model {ac.model}{', gear up' if ac.gear_up else ''})")
