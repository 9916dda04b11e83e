"""`avops batch`: Monte-Carlo runs of a scenario on Dask, with a progress bar and summaries."""

from __future__ import annotations

import logging
import os
import signal
import sys
from pathlib import Path

import typer

from mission.cliapp import SPEEDUP_RANGE, app, check_number
from mission.paths import output_path

# mission.batch (and Dask) are imported inside the commands: `avops` starts fast for every other command


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _quiet_dask() -> None:
    """Dask's INFO lines (cluster start and stop) would bury the progress bar; --debug keeps them."""
    import distributed  # noqa: F401,PLC0415 - importing it configures its loggers; quieten them after

    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.WARNING)
        # the dashboard binds to 127.0.0.1; bokeh's warning about its host wildcard is only noise here
        os.environ.setdefault("BOKEH_PY_LOG_LEVEL", "error")


@app.command("batch")
def batch_command(
    scenario: Path = typer.Argument(None, metavar="SCENARIO", help="Scenario TOML."),
    runs: int = typer.Option(None, "--runs", help="Number of runs."),
    seed: int = typer.Option(0, "--seed", help="Run i uses seed S + i."),
    vary: str = typer.Option("wind,turbulence", "--vary", help="What each run draws: a subset of wind,turbulence,loss,vehicle-failure (or none)."),
    scheduler: str = typer.Option(None, "--scheduler", help="An existing Dask scheduler, e.g. tls://HOST:8786 (default: a private TLS LocalCluster on 127.0.0.1)."),
    security: Path = typer.Option(None, "--security", help="With --scheduler: the cluster's Dask configuration file (YAML, distributed.comm.tls.*; see README)."),
    workers: int = typer.Option(None, "--workers", help="Worker processes of the LocalCluster (default: the number of cores)."),
    out: Path = typer.Option(None, "--out", help="Results directory (default: <scenario name>-batch)."),
    timeout: float = typer.Option(900.0, "--timeout-s", help="Wall-clock seconds after which a run is stopped and recorded failed."),
    retries: int = typer.Option(0, "--retries", help="Dask retries of a failed run (a killed worker is retried by Dask's allowed-failures anyway)."),
    speedup: float = typer.Option(None, "--speedup", help="Simulated seconds per wall second of every run (default: the scenario's, else 20)."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON instead of text."),
) -> None:
    """Run seeded variations of SCENARIO in parallel on Dask; write DIR/run-<seed>.mcap, summary.json/.csv/.png; exit 1 if a run failed."""
    from mission import batch, batch_results  # noqa: PLC0415

    check_number("--runs", runs, 1, integer=True)
    check_number("--seed", seed, 0, integer=True)
    check_number("--workers", workers, 1, integer=True)
    check_number("--timeout-s", timeout, 0, above=True)
    check_number("--retries", retries, 0, integer=True)
    check_number("--speedup", speedup, *SPEEDUP_RANGE)
    _quiet_dask()
    if scheduler is not None and workers is not None:
        raise batch.BatchInputError("--workers: sizes the LocalCluster only; with --scheduler the cluster's own workers run the batch")
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    # Ctrl-C stops the batch even when it was started with SIGINT ignored (a background job of a script)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if scenario is None:
        raise batch.BatchInputError("SCENARIO: expected a scenario TOML, found none")
    if runs is None:
        raise batch.BatchInputError("--runs: expected a number of runs >= 1, found none")
    from mission.scenario import load_scenario  # noqa: PLC0415

    sc = load_scenario(scenario)
    spec = batch.BatchSpec(scenario, runs, out or output_path(".", sc.name, "-batch", "name"), seed=seed, vary=batch_results.parse_vary(vary),
                           timeout_s=timeout, retries=retries, speedup=speedup)
    summary = _with_progress(batch, spec, scheduler, workers, security)
    if json_out:
        import json  # noqa: PLC0415

        print(json.dumps({"runs": [r.to_json() for r in summary.records], "distribution": summary.distribution}, indent=2))
    else:
        _print_summary(summary)
    raise typer.Exit(summary.exit_code)


def _with_progress(batch, spec, scheduler, workers, security):  # type: ignore[no-untyped-def]
    from rich.console import Console  # noqa: PLC0415
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn  # noqa: PLC0415

    console = Console(stderr=True, soft_wrap=True)
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("failed {task.fields[failed]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                        console=console, transient=False)
    state: dict[str, int] = {}

    def on_start(start) -> None:  # type: ignore[no-untyped-def]
        where = scheduler or f"LocalCluster on 127.0.0.1, {start.workers} workers"
        console.print(f"batch: {start.total} runs, {len(start.resumed)} already complete (skipped), {start.to_run} to run on {where}")
        if start.dashboard:
            console.print(f"Dask dashboard: {start.dashboard}")
        progress.start()
        state["task"] = progress.add_task("runs", total=start.to_run, failed=0)
        state["failed"] = 0

    def on_record(rec) -> None:  # type: ignore[no-untyped-def]
        if rec.status is batch.RunStatus.FAILED:
            state["failed"] += 1
            progress.console.print(f"seed {rec.seed}: [red]failed[/red]: {rec.error}")
        else:
            ms = "-" if rec.executed_makespan_s is None else f"{rec.executed_makespan_s:.1f} s"
            progress.console.print(f"seed {rec.seed}: completed, {rec.tasks_done}/{rec.tasks_planned} tasks, makespan {ms}, "
                                   f"replans {rec.replans}, wall {rec.wall_s or 0:.0f} s")
        progress.update(state["task"], advance=1, failed=state["failed"])

    try:
        return batch.run_batch(spec, workers=workers, scheduler=scheduler, security=security, on_start=on_start, on_record=on_record)
    finally:
        progress.stop()


def _fmt(stats: dict, unit: str = "", pct: bool = False) -> str:  # type: ignore[type-arg]
    if not stats.get("n"):
        return "-"
    f = (lambda x: f"{100 * x:.0f} %") if pct else (lambda x: f"{x:.1f}{unit}")
    return f"median {f(stats['median'])} (5 % {f(stats['p5'])}, 95 % {f(stats['p95'])})"


def _print_summary(summary) -> None:  # type: ignore[no-untyped-def]
    d = summary.distribution
    print(f"runs: {d['completed']} completed, {d['failed']} failed of {d['runs']}; every task done in {d['all_tasks_done']}")
    print(f"planned makespan:  {_fmt(d['planned_makespan_s'], ' s')}")
    print(f"executed makespan: {_fmt(d['executed_makespan_s'], ' s')}")
    print(f"window coverage:   {_fmt(d['coverage'], pct=True)}")
    print(f"replans:           {_fmt(d['replans'])}")
    for r in summary.records:
        if r.status.value == "failed":
            print(f"failed: seed {r.seed}: {r.error}")
    print("wrote " + ", ".join(str(p) for p in summary.files) + f" and {sum(1 for r in summary.records if r.mcap)} MCAP files in {summary.out_dir}")


@app.command("batch-run", hidden=True)
def batch_run_command(job: Path = typer.Argument(..., metavar="JOB", help="The job file a batch task wrote.")) -> None:
    """One run of a batch, in its own process (started by the Dask task of `avops batch`)."""
    from mission import batch  # noqa: PLC0415

    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # the run then stops its vehicles and closes its MCAP
    batch.run_child(job)
    sys.stdout.flush()
    raise typer.Exit(0)  # the run ended (its own exit code is in the result file)
