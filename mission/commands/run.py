"""`avops run`: the whole loop from a scenario to an MCAP file and a report."""

from __future__ import annotations

import enum
import signal
import sys
from pathlib import Path
from typing import Optional

import typer

from logs.files import refuse_busy, check_output, require_regular
from logs.report import format_report
from mission.cliapp import SPEEDUP_RANGE, app, check_number
from mission.errors import UsageError
from mission.run import RunOptions, run_scenario
from mission.scenario import Method, Solver


def _udp_address_ok(text: str) -> bool:
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    return kind in ("udp", "udpout") and bool(host) and port.isdigit() and 1 <= int(port) <= 65535


class OnAbort(str, enum.Enum):
    """--on-abort: what the autopilots avops only connected to do when a run is interrupted."""

    LOITER = "loiter"
    RTL = "rtl"


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@app.command("run")
def run_command(
    scenario: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML."),
    out: Path = typer.Option(None, "--out", help="MCAP file to write (default: <scenario name>.mcap)."),
    speedup: float = typer.Option(None, "--speedup", help="Simulated seconds per wall second (default: the scenario's [run] speedup, else 20)."),
    seed: int = typer.Option(None, "--seed", help="Seed of wind draws, turbulence and vehicles (default: the scenario's)."),
    solver: Optional[Solver] = typer.Option(None, "--solver", help="MILP solver (default: the scenario's planner.solver)."),
    method: Optional[Method] = typer.Option(None, "--method", help="Flight times (default: the scenario's environment.method)."),
    mavlink_out: str = typer.Option(None, "--mavlink-out", help="Forward every vehicle's MAVLink traffic to udp:HOST:PORT (QGroundControl, MAVProxy)."),
    live: bool = typer.Option(False, "--live", help="Stream the run to the Foxglove app (WebSocket on 127.0.0.1)."),
    live_port: int = typer.Option(8765, "--live-port", help="Port of the live view (0: a free one)."),
    on_abort: OnAbort = typer.Option(OnAbort.LOITER, "--on-abort", help="On Ctrl-C, what autopilots avops only connected to do."),
    json_out: bool = typer.Option(False, "--json", help="Print the report as JSON instead of text."),
    sitl_dir: Path = typer.Option(None, "--sitl-dir", metavar="DIR",
                                  help="ArduPlane SITL folder (arduplane, plane.parm) for arduplane-sitl vehicles (default: $AVOPS_SITL_DIR, else ../shared/sitl)."),
) -> None:
    """Measure flight times, plan, start the fleet, dispatch, hold precedence, replan, record; print the report."""
    check_number("--speedup", speedup, *SPEEDUP_RANGE)
    check_number("--seed", seed, 0, integer=True)
    check_number("--live-port", live_port, 0, 65535, integer=True)
    if mavlink_out is not None and not _udp_address_ok(mavlink_out):
        raise UsageError(f"--mavlink-out: expected udp:HOST:PORT (port 1-65535), found {mavlink_out!r}")
    require_regular(scenario, "SCENARIO")  # a FIFO would block the run's first read
    if out is not None:
        check_output(out, scenario)
        refuse_busy(out)
    # Ctrl-C and SIGTERM end the run cleanly (a shell may start us with SIGINT ignored: take it back)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    opts = RunOptions(out_path=out, speedup=speedup, seed=seed, solver=solver and solver.value, method=method and method.value,
                      mavlink_out=mavlink_out, live=live, live_port=live_port, on_abort=on_abort.value, sitl_dir=sitl_dir,
                      command_line="avops " + " ".join(sys.argv[1:]))
    result = run_scenario(scenario, opts)
    if json_out:
        import json  # noqa: PLC0415

        print(json.dumps(result.report, indent=2))
    else:
        from logs.reader import load_run  # noqa: PLC0415
        from logs.report import build_report  # noqa: PLC0415

        print(format_report(build_report(load_run(result.out_path))))
        for note in result.notes:
            print(f"note: {note}")
        timings = ", ".join(f"{k} {v:.1f} s" for k, v in result.timings_s.items())
        print(f"wrote {result.out_path} ({timings})")
    not_done = [t for t in result.report.get("tasks", []) if t.get("executed_s") is None]
    if not_done:  # an outcome that is not what was asked is said on stderr too, whatever stdout is
        print(f"avops run: {len(not_done)} planned task(s) not executed: "
              + ", ".join(f"{t['target']} {t['task']}" for t in not_done), file=sys.stderr)
    raise typer.Exit(result.exit_code)
