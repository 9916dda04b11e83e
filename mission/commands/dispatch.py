"""`avops dispatch`: turn a plan into MAVLink missions, upload and verify them on running autopilots, optionally start and follow them."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.live import Live
from rich.table import Table

from mission import link as mavlink
from mission.cliapp import AttackEndChoice, OnGround, app, check_number
from mission.dispatch import Dispatcher, EventKind, VehicleEvent, check_start
from mission.errors import MissionError
from mission.items import AltFrame, AttackEnd, Flavor, MissionOptions, RoleKind, VehicleMission, build_missions, read_fleet_plan
from mission.commands.files import takeoff_height
from mission.qgc import check_sequence, is_mission_json, read_json, read_mission_json
from mission.sitl import SITL_AUTOPILOT


class DispatchUsageError(MissionError):
    """Raised when `avops dispatch` is given inconsistent inputs (vehicle names, files); exit code 2."""

    exit_code = 2


class DispatchOutcomeError(MissionError):
    """Raised when a started mission did not end (a vehicle neither expended nor in its sink in time)."""

    exit_code = 1


def parse_vehicle_args(values: list[str]) -> dict[str, str]:
    """NAME=ADDRESS pairs of --vehicle into a dict (DispatchUsageError on a malformed or repeated one)."""
    out: dict[str, str] = {}
    for text in values:
        name, sep, address = text.partition("=")
        if not sep or not name or not address:
            raise DispatchUsageError(f"--vehicle: expected NAME=ADDRESS (e.g. uav1=tcp:127.0.0.1:5760), found {text!r}")
        if name in out:
            raise DispatchUsageError(f"--vehicle: {name} given twice")
        out[name] = address
    return out


def _one_vehicle_per_autopilot(names: list[str], addresses: dict[str, str]) -> None:
    """Refuse two vehicles on one autopilot address (the second upload would overwrite the first mission)."""
    from mission.scenario import autopilot_key  # noqa: PLC0415

    first: dict[object, str] = {}
    clashes = []
    for name in names:
        key = autopilot_key(addresses[name]) or addresses[name]
        if key in first:
            clashes.append(f"{first[key]} and {name} both at {addresses[name]}")
        first.setdefault(key, name)
    if clashes:
        raise DispatchUsageError(f"--vehicle: expected one vehicle per autopilot, found {'; '.join(clashes)} "
                                 "(the second mission would overwrite the first)")


def _state_table(d: Dispatcher, missions: dict[str, VehicleMission], last: dict[str, str]) -> Table:
    table = Table(title="avops dispatch", title_justify="left")
    for col in ("vehicle", "mode", "armed", "item", "alt m", "t s", "last event", "end"):
        table.add_column(col)
    for name in missions:
        s = d.state(name)
        total = len(missions[name].items) if name in missions else 0
        table.add_row(
            name, s.mode_name, "yes" if s.armed else "no", f"{max(s.current_seq, 0)}/{max(total - 1, 0)}",
            "" if math.isnan(s.alt_m) else f"{s.alt_m:.0f}", "" if s.time_s is None else f"{s.time_s:.1f}",
            last.get(name, ""), s.end or "",
        )
    return table


def _event_text(ev: VehicleEvent) -> str:
    t = "      -" if ev.time_s is None else f"{ev.time_s:7.1f}"
    what = ev.kind.value
    if ev.seq is not None:
        what += f" item {ev.seq}"
    if ev.task is not None:
        what += f" {ev.task} {ev.target}"
        if ev.planned_time_s is not None and ev.kind is EventKind.TASK_DONE:
            what += f" (planned {ev.planned_time_s:.1f})"
    if ev.text:
        what += f": {ev.text}"
    return f"t={t} s  {ev.vehicle}  {what}"


def _event_json(ev: VehicleEvent) -> str:
    return json.dumps(ev.to_json())


_SHOWN = {EventKind.CLOCK_START, EventKind.STARTED, EventKind.ITEM_PASSED, EventKind.TASK_DONE, EventKind.ARRIVED,
          EventKind.EXPENDED, EventKind.IN_SINK, EventKind.UPLOADED, EventKind.CONNECTED}


@app.command("dispatch")
def dispatch_command(
    plan: Path = typer.Argument(..., metavar="PLAN", help="Plan JSON (avops plan --out) or avops mission JSON (avops import)."),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="Scenario TOML (needed with a plan)."),
    vehicle: list[str] = typer.Option([], "--vehicle", metavar="<name=address>", help="NAME=ADDRESS of an autopilot, e.g. uav1=tcp:127.0.0.1:5760; default the scenario's `autopilot`."),
    start: bool = typer.Option(False, "--start", help="Arm, switch to AUTO, start the missions and follow them to their end."),
    frame: AltFrame = typer.Option(AltFrame.AMSL, "--frame", help="Altitudes AMSL (MAV_FRAME_GLOBAL_INT) or relative to home."),
    flavor: Flavor = typer.Option(Flavor.ARDUPILOT, "--flavor", help="Autopilot conventions: ArduPilot (home in item 0) or PX4."),
    signing_key: Optional[str] = typer.Option(None, "--signing-key", help="MAVLink 2 signing key, 64 hex digits."),
    on_ground: OnGround = typer.Option(OnGround.AUTO, "--on-ground", help="auto (the scenario's on_ground, else from telemetry), yes (takeoff item first) or no."),
    takeoff_agl_m: Optional[float] = typer.Option(None, "--takeoff-agl-m", callback=takeoff_height,
                                                  help="Height above home a takeoff climbs to at least (> 0); default the scenario's tasks.takeoff_agl_m."),
    attack_end: AttackEndChoice = typer.Option(AttackEndChoice.AUTO, "--attack-end",
                                               help="auto (termination, else a loiter where the autopilot has none), terminate or loiter."),
    timeout_s: float = typer.Option(900.0, "--timeout-s", help="Wall-clock limit for following started missions."),
    json_events: bool = typer.Option(False, "--json", help="Print events as JSON lines on stdout."),
) -> None:
    """Upload one mission per vehicle, read each back and compare it; with --start fly and follow them."""
    err = Console(stderr=True)
    out = Console(file=sys.stdout, soft_wrap=True, highlight=False)
    on_ground, attack_end = OnGround(on_ground).value, AttackEndChoice(attack_end).value
    check_number("--timeout-s", timeout_s, 0, above=True)
    addresses = parse_vehicle_args(vehicle)
    key = mavlink.parse_signing_key(signing_key) if signing_key else None
    data = read_json(plan, "a plan (avops plan --out) or an avops mission JSON (avops import)")
    fixed: dict[str, list] | None = None
    scen = None
    if is_mission_json(data):
        fixed, file_flavor = read_mission_json(data, str(plan))
        for name, items in fixed.items():
            check_sequence(items, file_flavor, f"{plan}: vehicles.{name}")
        flavor = file_flavor
        names = list(fixed)
    else:
        if scenario is None:
            raise DispatchUsageError(f"{plan}: a plan needs --scenario (the scenario it was planned from)")
        from mission.scenario import load_scenario

        scen = load_scenario(scenario)
        names = [v.name for v in scen.vehicles]
        for i, v in enumerate(scen.vehicles):
            if v.name not in addresses and v.autopilot and v.autopilot != SITL_AUTOPILOT:  # avops run starts those
                addresses[v.name] = v.autopilot
            if v.on_ground and on_ground == "no":
                raise DispatchUsageError(f"--on-ground no: {scenario}: vehicles[{i}].on_ground is true ({v.name} starts on the ground at its home)")
    unknown = sorted(set(addresses) - set(names))
    if unknown:
        raise DispatchUsageError(f"--vehicle: {unknown} not in {'the mission file' if fixed is not None else scenario} (vehicles: {names})")
    missing = [n for n in names if n not in addresses]
    if missing:
        raise DispatchUsageError(f"no autopilot address for {missing}: give --vehicle NAME=ADDRESS")
    _one_vehicle_per_autopilot(names, addresses)
    fleet_plan = read_fleet_plan(data, str(plan), scen) if fixed is None else None  # malformed: exit 2 before connecting

    emit = (lambda ev: out.print(_event_json(ev))) if json_events else (lambda ev: out.print(_event_text(ev)) if ev.kind in _SHOWN else None)
    missions: dict[str, VehicleMission] = {}
    last: dict[str, str] = {}
    with Dispatcher(flavor=flavor, signing_key=key) as d:
        def on_event(ev: VehicleEvent) -> None:
            last[ev.vehicle] = ev.kind.value + (f" {ev.seq}" if ev.seq is not None else "")
            emit(ev)

        d.subscribe(on_event)
        with err.status("connecting") as status:
            for name in names:
                status.update(f"connecting to {name} at {addresses[name]}")
                d.connect(name, addresses[name])
            # every mission is built and checked against its vehicle's home before anything is uploaded
            built: dict[str, VehicleMission] = {}
            for name in names if fleet_plan is not None else []:
                status.update(f"building the mission of {name}")
                v = scen.vehicle(name)
                ground = v.on_ground or (d.on_ground(name) if on_ground == "auto" else on_ground == "yes")
                home_alt = d.home_alt_m(name) if ground else v.position.alt_m
                opts = MissionOptions(
                    frame=frame, flavor=flavor, on_ground=ground, takeoff_agl_m=takeoff_agl_m,
                    attack_end=AttackEnd.LOITER if attack_end == "loiter" else AttackEnd.TERMINATE,
                    home_alt_m={name: home_alt},
                )
                built[name] = build_missions(fleet_plan, scen, opts)[name]
                if ground:
                    check_start(name, built[name], home_alt, None if v.on_ground else v.position.alt_m)
            for name in names:
                status.update(f"uploading the mission of {name}")
                if fixed is not None:
                    vm = d.upload_and_verify(name, fixed[name], attack_fallback=False)
                else:
                    vm = d.upload_and_verify(name, built[name], attack_fallback=attack_end == "auto")
                missions[name] = vm
                err.print(f"{name}: {len(vm.items)} items uploaded and verified"
                          + (" (takeoff first)" if vm.on_ground else "")
                          + (", attack ends in a loiter" if vm.end == "attack" and vm.attack_end is AttackEnd.LOITER else ""))
            if not start:
                return
            status.update(f"starting {', '.join(names)} (arming waits for GPS and EKF)")
            d.start_all(names)
        deadline = time.monotonic() + timeout_s
        with Live(_state_table(d, missions, last), console=err, refresh_per_second=4, transient=False) as live:
            while not all(d.finished(n) or d.link_closed(n) for n in names) and time.monotonic() < deadline:
                d.poll(0.1)
                live.update(_state_table(d, missions, last))
        unfinished = [n for n in names if not d.finished(n)]
        lost = [n for n in unfinished if d.link_closed(n)]
        for name in names:
            s = d.state(name)
            vm = missions[name]
            tasks = [r for r in vm.roles if r.kind is RoleKind.TASK]
            err.print(f"{name}: passed {len(d.passed(name))}/{len(vm.items)} items, {len(tasks)} task(s), end {s.end or 'not reached'}")
        if lost:
            raise DispatchOutcomeError(f"lost the link to {lost} before their missions ended")
        if unfinished:
            raise DispatchOutcomeError(f"missions not ended within {timeout_s:g} s: {unfinished} (neither expended nor in the sink)")
