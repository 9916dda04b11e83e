"""`avops export` and `avops import`: missions to and from QGroundControl `.plan` and WPL 110 `.waypoints` files."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from typer.core import TyperCommand

from logs.files import atomic_write, check_output
from mission import qgc
from mission.cliapp import AttackEndChoice, OnGround, app
from mission.items import (LOCATION_COMMANDS, AltFrame, AttackEnd, Flavor, MavCmd, MavFrame, MissionItem, MissionOptions, build_missions,
                           deg_to_e7, read_fleet_plan)
from mission.paths import name_problem, output_path

FORMATS = {"qgc-plan": ".plan", "wpl": ".waypoints"}
RELATIVE_FRAMES = (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)


def _formats(text: str) -> list[str]:
    names = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in names if f not in FORMATS]
    if not names or bad:
        raise typer.BadParameter(f"expected a comma-separated list of {', '.join(FORMATS)}, found {text!r}", param_hint="--format")
    return names


def takeoff_height(value: float | None) -> float | None:
    """--takeoff-agl-m: a finite height above 0 m (None: the scenario's)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"--takeoff-agl-m: expected a height > 0 m, found {value:g}", param_hint="--takeoff-agl-m")
    return value


def export_home_alt_m(vehicle, targets) -> float:
    """AMSL altitude of the home an exported mission is written for.

    A vehicle on the ground starts at its home. An airborne start has no home under it in the
    scenario (the autopilot sets one where it armed): the lowest ground the scenario names (its
    start, else the lowest target's ground) stands for it, so that no altitude relative to home
    is below home."""
    alt = float(vehicle.position.alt_m)
    if vehicle.on_ground:
        return alt
    return min([alt] + [float(t.position.alt_m) for t in targets])


@app.command("export")
def export_command(
    plan: Path = typer.Argument(..., metavar="PLAN", help="Plan JSON (avops plan --out)."),
    scenario: Path = typer.Option(..., "--scenario", help="Scenario TOML the plan was made from."),
    out: Path = typer.Option(..., "--out", help="Directory for <vehicle>.plan and <vehicle>.waypoints."),
    formats: str = typer.Option("qgc-plan,wpl", "--format", help="Comma-separated: qgc-plan, wpl."),
    frame: AltFrame = typer.Option(AltFrame.AMSL, "--frame", help="Altitudes AMSL or relative to home."),
    flavor: Flavor = typer.Option(Flavor.ARDUPILOT, "--flavor", help="ArduPilot (home in item 0) or PX4 (home in the file only)."),
    on_ground: OnGround = typer.Option(OnGround.AUTO, "--on-ground",
                                       help="auto (the scenario's on_ground), yes (every mission takes off first) or no."),
    attack_end: AttackEndChoice = typer.Option(AttackEndChoice.AUTO, "--attack-end",
                                               help="auto (a loiter: neither ArduPilot nor PX4 takes DO_FLIGHTTERMINATION in a mission), "
                                                    "terminate (DO_FLIGHTTERMINATION) or loiter over the target."),
    takeoff_agl_m: Optional[float] = typer.Option(None, "--takeoff-agl-m", callback=takeoff_height,
                                                  help="Height above home a takeoff climbs to at least (> 0); default the scenario's tasks.takeoff_agl_m."),
) -> None:
    """Write each vehicle's mission of a plan as QGroundControl and MAVProxy files."""
    from dynamics.aircraft import get_aircraft
    from mission.qgc import MissionFileError
    from mission.scenario import load_scenario

    kinds = _formats(formats)
    if out.exists() and not out.is_dir():
        raise MissionFileError(f"--out: expected a directory for the mission files, found the file {out}")
    data = qgc.read_json(plan, "a plan (avops plan --out)")
    scen = load_scenario(scenario)
    if on_ground is OnGround.NO:
        grounded = [f"vehicles[{i}].on_ground is true ({v.name} starts on the ground at its home)" for i, v in enumerate(scen.vehicles) if v.on_ground]
        if grounded:
            raise MissionFileError(f"--on-ground no: {scenario}: {'; '.join(grounded)}")
    homes = {v.name: export_home_alt_m(v, scen.targets) for v in scen.vehicles}
    opts = MissionOptions(frame=frame, flavor=flavor, on_ground=on_ground is OnGround.YES,
                          attack_end=AttackEnd.TERMINATE if attack_end is AttackEndChoice.TERMINATE else AttackEnd.LOITER,
                          takeoff_agl_m=takeoff_agl_m, home_alt_m=homes)
    missions = build_missions(read_fleet_plan(data, str(plan), scen), scen, opts)
    below = [f"{name}: item {it.seq}: altitude relative to home: expected >= 0 m, found {it.z:g}"
             for name, vm in missions.items() for it in vm.items if it.command in LOCATION_COMMANDS and it.frame in RELATIVE_FRAMES and it.z < 0]
    if below:
        raise MissionFileError("\n".join(f"{plan}: {b}" for b in below))
    # every path is checked before anything is written: a name never leaves --out
    paths = {(name, kind): output_path(out, name, FORMATS[kind], "vehicle name") for name in missions for kind in kinds}
    for path in paths.values():
        check_output(path, plan, scenario)
    out.mkdir(parents=True, exist_ok=True)
    console = Console(file=sys.stdout, highlight=False)
    for name, vm in missions.items():
        v = scen.vehicle(name)
        home = MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=deg_to_e7(v.position.lat_deg),
                           y=deg_to_e7(v.position.lon_deg), z=homes[name])
        for kind in kinds:
            path = paths[name, kind]
            qgc.save(path, vm.items, flavor, home=home, cruise_speed_m_s=get_aircraft(v.aircraft).cruise_tas_m_s)
            console.print(f"{path}: {len(vm.items)} items")


class _PathsCommand(TyperCommand):
    """A command whose variadic argument takes paths: help shows `FILES <path>...` as an option's tag reads (typer
    tags a list argument with its Python type, `<list[Path]>`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for param in self.params:
            if param.param_type_name == "argument" and param.nargs != 1:
                param.display_type_rich = lambda ctx: "<path>..."  # type: ignore[method-assign]


@app.command("import", cls=_PathsCommand)
def import_command(
    files: list[Path] = typer.Argument(..., metavar="FILES", help="QGroundControl .plan or WPL 110 .waypoints files (one vehicle each, named by file stem)."),
    out: Path = typer.Option(..., "--out", help="avops mission JSON to write (what `avops dispatch` uploads)."),
    vehicle: Optional[list[str]] = typer.Option(None, "--vehicle", metavar="<name>", help="Vehicle names, one per file (default: the file stems)."),
) -> None:
    """Read mission files back into avops mission JSON (exact MISSION_ITEM_INT values)."""
    names = list(vehicle) if vehicle else [f.stem for f in files]
    if len(names) != len(files):
        raise qgc.MissionFileError(f"--vehicle: expected one name per file ({len(files)}), found {len(names)}")
    if len(set(names)) != len(names):
        raise qgc.MissionFileError(f"--vehicle: names must differ, found {names}")
    problems = [f"--vehicle: {p}" for p in map(name_problem, names) if p is not None]
    missions = {}
    flavors = set()
    for name, path in zip(names, files):
        try:
            items, flavor = qgc.load(path)
        except qgc.MissionFileError as exc:  # every file's problems at once
            problems.append(str(exc))
            continue
        missions[name] = items
        flavors.add(flavor)
    if problems:
        raise qgc.MissionFileError("\n".join(problems))
    if len(flavors) > 1:
        raise qgc.MissionFileError(f"{', '.join(map(str, files))}: mixes ArduPilot and PX4 missions")
    flavor = flavors.pop() if flavors else Flavor.ARDUPILOT
    check_output(out, *files)
    atomic_write(out, json.dumps(qgc.write_mission_json(missions, flavor), indent=2) + "\n")
    Console(file=sys.stdout, highlight=False).print(f"{out}: " + ", ".join(f"{n} {len(m)} items" for n, m in missions.items()))
