"""`avops times`: the flight-time table of a scenario (model or JSBSim flights), written as JSON for `avops plan`."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from dynamics import flight_time
from logs.files import atomic_write, check_output
from mission.cliapp import app
from mission.errors import ScenarioError
from mission.scenario import Method, flight_time_table, load_scenario
from planner import Problem


def table_json(table: Problem) -> str:
    """The table's JSON form as text with one matrix row per line (triangles stay on their row)."""
    lines = ["{"]
    items = list(table.to_table().items())
    for k, (key, value) in enumerate(items):
        comma = "," if k < len(items) - 1 else ""
        if key == "by_vehicle":
            lines.append('  "by_vehicle": [')
            for vi, matrices in enumerate(value):
                lines.append("    {")
                tasks = list(matrices.items())
                for ti, (task, rows) in enumerate(tasks):
                    lines.append(f"      {json.dumps(task)}: [")
                    lines.extend("        " + json.dumps(row) + ("," if ri < len(rows) - 1 else "") for ri, row in enumerate(rows))
                    lines.append("      ]" + ("," if ti < len(tasks) - 1 else ""))
                lines.append("    }" + ("," if vi < len(value) - 1 else ""))
            lines.append("  ]" + comma)
        elif isinstance(value, dict):
            lines.append(f"  {json.dumps(key)}: " + json.dumps(value, indent=2).replace("\n", "\n  ") + comma)
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}{comma}")
    lines.append("}")
    return "\n".join(lines)


def _workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def _calibrate(value: bool) -> None:
    # eager, as --help is: it needs neither SCENARIO nor --out, and ends the command
    if not value:
        return
    from dynamics.aircraft import aircraft_names

    with Console(stderr=True).status("fitting turn-entry lags to JSBSim flights"):
        lags = flight_time.write_calibration(aircraft_names())
    for name, lag in lags.items():
        typer.echo(f"{name}: turn-entry lag {lag:.2f} s")
    typer.echo(f"wrote {flight_time.CALIBRATION_PATH}")
    raise typer.Exit(0)


@app.command("times")
def times_command(
    scenario: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML file (see README, File formats: scenario)."),
    out: Path = typer.Option(..., "--out", help="Write the flight-time table (JSON) here."),
    method: Optional[Method] = typer.Option(
        None, "--method", help="model (characterised performance + Dubins in wind) or simulate (JSBSim flights). "
        "Scenario key: environment.method."
    ),
    samples: Optional[int] = typer.Option(None, "--samples", help="Wind/turbulence draws per entry. Scenario key: environment.samples."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the draws. Scenario key: environment.seed."),
    calibrate: bool = typer.Option(
        False, "--calibrate", callback=_calibrate, is_eager=True,
        help="Instead: refit every aircraft's turn-entry lag to JSBSim flights and rewrite "
        "dynamics/flight_time_data.json (no SCENARIO or --out needed)."
    ),
) -> None:
    """Estimate the flight-time table of SCENARIO: triangles [l, m, u] in seconds for every vehicle,
    task, start node and target, with the scenario's separation, task weight and endurance."""
    err = Console(stderr=True)
    sc = load_scenario(scenario)
    check_output(out, scenario)
    env = sc.environment
    chosen = method if method is not None else env.method
    n_samples = env.samples if samples is None else samples
    n_seed = env.seed if seed is None else seed
    if n_samples < 1:
        raise typer.BadParameter(f"--samples: expected an integer >= 1, found {n_samples}")
    if n_seed < 0:
        raise typer.BadParameter(f"--seed: expected an integer >= 0, found {n_seed}")

    t0 = time.perf_counter()
    columns = (
        TextColumn(f"[bold]{sc.name}[/bold] {chosen.value} legs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=err, transient=False) as progress:
        task = progress.add_task("legs", total=None)

        def tick(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        table = flight_time_table(
            sc, method=chosen, samples=n_samples, seed=n_seed, progress=tick, workers=_workers(),
            meta={"scenario_file": str(scenario)},
        )
    wall = time.perf_counter() - t0
    table = dataclasses.replace(table, meta={**(table.meta or {}), "wall_s": round(wall, 3)})
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(f"{out}: cannot write the table: {exc.strerror or exc}") from None
    atomic_write(out, table_json(table) + "\n")  # OutputError (exit 2) when it cannot; an old table stays whole
    typer.echo(
        f"wrote {out}: {table.n_targets} targets, {table.n_vehicles} vehicles, {table.meta['legs']} legs "
        f"timed by {chosen.value} in {wall:.1f} s"
    )
