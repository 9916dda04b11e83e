"""`avops run`: the whole loop from a scenario to an MCAP file and a report."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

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


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@app.command("run")
def run_command(
    scenario: Path = typer.Argument(..., help="Scenario TOML."),
    out: Path = typer.Option(None, "--out", help="MCAP file to write (default: <scenario name>.mcap)."),
    speedup: float = typer.Option(None, "--speedup", help="Simulated seconds per wall second (default: the scenario's [run] speedup, else 20)."),
    seed: int = typer.Option(None, "--seed", help="Seed of wind draws, turbulence and vehicles (default: the scenario's)."),
    solver: str = typer.Option(None, "--solver", help="cbc | highs | bonmin (default: the scenario's)."),
    method: str = typer.Option(None, "--method", help="Flight times: model | simulate (default: the scenario's)."),
    mavlink_out: str = typer.Option(None, "--mavlink-out", help="Forward every vehicle's MAVLink traffic to udp:HOST:PORT (QGroundControl, MAVProxy)."),
    live: bool = typer.Option(False, "--live", help="Stream the run to the Foxglove app (WebSocket on 127.0.0.1)."),
    live_port: int = typer.Option(8765, "--live-port", help="Port of the live view (0: a free one)."),
    on_abort: str = typer.Option("loiter", "--on-abort", help="On Ctrl-C, autopilots avops only connected to: loiter | rtl."),
    json_out: bool = typer.Option(False, "--json", help="Print the report as JSON instead of text."),
) -> None:
    """Measure flight times, plan, start the fleet, dispatch, hold precedence, replan, record; print the report."""
    if on_abort not in ("loiter", "rtl"):
        raise typer.BadParameter(f"expected loiter or rtl, found {on_abort!r}", param_hint="--on-abort")
    check_number("--speedup", speedup, *SPEEDUP_RANGE)
    check_number("--seed", seed, 0, integer=True)
    check_number("--live-port", live_port, 0, 65535, integer=True)
    if solver is not None and solver not in [s.value for s in Solver]:
        raise UsageError(f"--solver: expected one of {', '.join(s.value for s in Solver)}, found {solver!r}")
    if method is not None and method not in [m.value for m in Method]:
        raise UsageError(f"--method: expected one of {', '.join(m.value for m in Method)}, found {method!r}")
    if mavlink_out is not None and not _udp_address_ok(mavlink_out):
        raise UsageError(f"--mavlink-out: expected udp:HOST:PORT (port 1-65535), found {mavlink_out!r}")
    require_regular(scenario, "SCENARIO")  # a FIFO would block the run's first read
    if out is not None:
        check_output(out, scenario)
        refuse_busy(out)
    # Ctrl-C and SIGTERM end the run cleanly (a shell may start us with SIGINT ignored: take it back)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    opts = RunOptions(out_path=out, speedup=speedup, seed=seed, solver=solver, method=method, mavlink_out=mavlink_out,
                      live=live, live_port=live_port, on_abort=on_abort, command_line="avops " + " ".join(sys.argv[1:]))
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
