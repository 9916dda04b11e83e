"""`avops aircraft`: list the aircraft registry with its characterised figures, or measure them again (JSBSim or an autopilot)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich import box
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from dynamics.aircraft import (autopilot_entry, aircraft_names, autopilot_names, characterise, get_aircraft, performance,
                               write_autopilot_entry, write_committed_data)
from dynamics.fdm import JSBSIM_VERSION
from mission.cliapp import app
from mission.errors import UsageError


@app.command("aircraft")
def aircraft_command(
    name: Optional[str] = typer.Argument(None, metavar="NAME", help="Show (or with --characterise, regenerate) only this aircraft."),
    characterise_: bool = typer.Option(
        False, "--characterise", help="Fly the aircraft in JSBSim again and rewrite dynamics/aircraft_data.json (with --autopilot: on that autopilot)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON instead of a table."),
    autopilot: Optional[str] = typer.Option(
        None, "--autopilot", metavar="ADDR",
        help="With --characterise: fly the pattern on the autopilot at ADDR (tcp:HOST:PORT, udpin:...) instead of JSBSim."),
    entry_name: Optional[str] = typer.Option(None, "--name", help="With --autopilot: the name of the entry it writes."),
    out: Optional[Path] = typer.Option(
        None, "--out", help="With --autopilot: the data file the entry goes into (default: the user cache's, where avops finds it)."),
    airspeeds: Optional[str] = typer.Option(
        None, "--airspeeds", metavar="M_S,...",
        help="With --autopilot: commanded airspeeds, m/s "
             "(default: AIRSPEED_MIN + 25 % of its range, AIRSPEED_CRUISE, AIRSPEED_MAX - 25 %)."),
    source: str = typer.Option("autopilot", "--source",
                               help="With --autopilot: what it is, as the listing shows it (e.g. 'ArduPlane 4.5.6 SITL')."),
    description: str = typer.Option("", "--description", help="With --autopilot: a line on the airframe the listing shows."),
    alt_agl_m: float = typer.Option(150.0, "--alt-agl-m",
                                    help="With --autopilot: the pattern's height above home, m (it climbs 120 m above it too)."),
) -> None:
    """The registered aircraft: operating point and performance characterised from JSBSim runs or measured on an autopilot."""
    err = Console(stderr=True)
    if autopilot is not None:
        _characterise_autopilot(autopilot, entry_name, out, airspeeds, source, description, alt_agl_m, characterise_, err)
        return
    names = [get_aircraft(name).name] if name is not None else aircraft_names()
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
        # an autopilot entry asked for by name comes whole (its airspeeds and parameters with its figures)
        typer.echo(json.dumps({p.aircraft: (e.to_json() if (e := autopilot_entry(p.aircraft)) else p.to_json()) for p in perfs}, indent=2))
        return
    console = Console(highlight=False)
    jsbsim = [p for p in perfs if autopilot_entry(p.aircraft) is None]
    measured = [p for p in perfs if autopilot_entry(p.aircraft) is not None] if name is not None else \
        [performance(n) for n in autopilot_names()]
    if jsbsim:
        console.print(_table(f"Aircraft (JSBSim {JSBSIM_VERSION}, characterised at cruise, calm air)", jsbsim))
    if measured:
        console.print(_table("Measured on autopilots (calm air)", measured))
    for p in jsbsim + measured:
        ac = get_aircraft(p.aircraft)
        entry = autopilot_entry(p.aircraft)
        if entry is None:
            console.print(f"{ac.name}: {ac.description} (JSBSim model {ac.model}{', gear up' if ac.gear_up else ''})")
        else:
            flown = ", ".join(f"{a.command_m_s:g}->{a.tas_m_s:.1f}" for a in entry.airspeeds)
            console.print(f"{ac.name}: {ac.description} (measured on {ac.source}; commanded->flown m/s {flown}; turn-entry lag "
                          f"{entry.turn_entry_lag_s:.2f} s; with " + " ".join(f"{k}={v:g}" for k, v in entry.params) + ")")


def _table(title: str, perfs: list) -> Table:
    # one column per aircraft and one row per figure: five aircraft fit 80 columns, fourteen figures did not
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("", justify="left", no_wrap=True)
    for p in perfs:
        table.add_column(p.aircraft, justify="right", no_wrap=True)
    rows = (
        ("cruise alt m", lambda p: f"{p.cruise_alt_m:.0f}"),
        ("cruise TAS m/s", lambda p: f"{p.cruise_tas_m_s:.1f}"),
        # an autopilot's telemetry that avops reads has no throttle
        ("throttle", lambda p: f"{p.cruise_throttle_norm:.2f}" if autopilot_entry(p.aircraft) is None else "-"),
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
    return table


def _characterise_autopilot(address: str, name: str | None, out: Path | None, airspeeds: str | None, source: str,
                            description: str, alt_agl_m: float, characterise_: bool, err: Console) -> None:
    from mission.characterise import CharacteriseOptions, characterise_autopilot
    from mission.dispatch import Dispatcher

    if not characterise_:
        raise UsageError("--autopilot: expected together with --characterise, found it alone")
    if not name:
        raise UsageError("--name: expected the name of the entry --autopilot measures, found none")
    if not alt_agl_m >= 50.0:
        raise UsageError(f"--alt-agl-m: expected >= 50 m above home, found {alt_agl_m:g}")
    if name in aircraft_names():
        raise UsageError(f"--name: expected a name that is not a JSBSim aircraft's, found {name!r}")
    try:
        speeds = tuple(float(x) for x in airspeeds.split(",")) if airspeeds else ()
    except ValueError:
        raise UsageError(f"--airspeeds: expected comma-separated m/s, found {airspeeds!r}") from None
    with Dispatcher() as d:
        err.print(f"characterising {name} on the autopilot at {address} (takes off first if on the ground)")
        entry = characterise_autopilot(d, address, CharacteriseOptions(name=name, description=description, source=source,
                                                                             airspeeds_m_s=speeds, alt_agl_m=alt_agl_m))
    path = write_autopilot_entry(entry, out)
    err.print(f"wrote {name} to {path} ({entry.performance.characterisation_wall_s:.0f} s)")
    typer.echo(json.dumps(entry.to_json(), indent=2))
