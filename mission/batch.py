"""Monte-Carlo batches of `avops run` on Dask: one Dask task per run, each in its own process (variations and summaries: mission.batch_results; the cluster: mission.cluster).

Usage::

    from mission.batch import BatchSpec, Vary, run_batch
    spec = BatchSpec("examples/demo.toml", runs=8, seed=0, vary=frozenset({Vary.WIND, Vary.TURBULENCE}), out_dir="out")
    summary = run_batch(spec, workers=2)                       # a LocalCluster on 127.0.0.1
    summary = run_batch(spec, scheduler="tcp://10.0.0.5:8786")  # an existing Dask cluster
    summary.exit_code, summary.records, summary.distribution

Run i uses seed S + i; its variation (wind, turbulence, link loss, a failing vehicle) is drawn from a
random generator seeded by that seed alone, so a run is the same whatever the worker count or order.

Each run is one Dask task. The task starts the run in its own process, ``python -m mission batch-run
JOB.json`` (see `run_child`), and waits for it: the run's `avops vehicle` processes are then children of
a process whose main thread runs the run, so PR_SET_PDEATHSIG, SIGTERM and Ctrl-C behave exactly as in
`avops run`, whether or not Dask's worker processes are daemonic, and a crashing run cannot take its
worker down. The task returns the MCAP bytes and the run's result; the client writes
``DIR/run-<seed>.mcap`` (atomically, next to ``DIR/run-<seed>.json``), so workers on other machines need
no shared file system. Distribution, retries (`retries`, Dask's `allowed-failures` for killed workers)
and the dashboard are Dask's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dynamics.fdm import Turbulence
from logs.errors import LogsError
from logs.files import atomic_write, check_output
from mission import run as run_api
from mission.batch_results import (DEFAULT_VARY, SUMMARY_FILES, RunRecord, RunStatus, Variation, Vary, distribution,
                                   draw_variation, is_complete, record_from_mcap, run_path, write_summaries)
from mission.cluster import dashboard_link, open_client
from mission.errors import BatchInputError, RunFailedError
from mission.scenario import load_scenario
from planner import solve
from planner.child import die_with_parent

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 900.0  # wall-clock cap of one run (its process is stopped after it)
STOP_GRACE_S = 15.0  # SIGTERM -> SIGKILL: time for a run to stop its vehicles and close its MCAP


# ---------------------------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class RunJob:
    """What a Dask task needs to fly one run: the scenario itself (not a path: workers may be elsewhere)."""

    scenario_name: str
    scenario_text: bytes
    variation: Variation
    timeout_s: float | None = DEFAULT_TIMEOUT_S
    speedup: float | None = None


_RUNNING: dict[int, subprocess.Popen[bytes]] = {}  # this worker process's run processes, by pid
_RUNNING_LOCK = threading.Lock()


def execute_run(job: RunJob) -> dict[str, Any]:
    """The Dask task of one run: fly it in a child process; return {"result": ..., "mcap": bytes, "wall_s": ...}.

    Raises RunFailedError when the run's process fails, is killed or outlives `job.timeout_s`.
    """
    seed = job.variation.seed
    with tempfile.TemporaryDirectory(prefix=f"avops-batch-{seed}-") as tmp:
        work = Path(tmp)
        scenario_path = work / job.scenario_name
        scenario_path.write_bytes(job.scenario_text)
        out_path = work / f"run-{seed}.mcap"
        result_path = work / "result.json"
        job_path = work / "job.json"
        job_path.write_text(json.dumps({
            "scenario": str(scenario_path), "out": str(out_path), "result": str(result_path),
            "variation": job.variation.to_json(), "speedup": job.speedup, "parent_pid": os.getpid(),
        }))
        stderr_path = work / "stderr.txt"
        start = time.perf_counter()
        with open(stderr_path, "wb") as err:
            proc = subprocess.Popen([sys.executable, "-m", "mission", "batch-run", str(job_path)], cwd=work,
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
            with _RUNNING_LOCK:
                _RUNNING[proc.pid] = proc
            try:
                rc = proc.wait(timeout=job.timeout_s)
                timed_out = False
            except subprocess.TimeoutExpired:
                timed_out = True
                rc = _stop(proc)
            finally:
                if proc.poll() is None:  # an exception in this thread (the worker closing): never leave the run behind
                    _stop(proc)
                with _RUNNING_LOCK:
                    _RUNNING.pop(proc.pid, None)
        wall_s = time.perf_counter() - start
        tail = _tail(stderr_path)
        if timed_out:
            raise RunFailedError(f"seed {seed}: timed out after {job.timeout_s:.0f} s of wall time" + (f" ({tail})" if tail else ""))
        if rc != 0 or not result_path.exists() or not out_path.exists():
            how = f"killed by signal {-rc} ({_signal_name(-rc)})" if rc < 0 else f"exited with code {rc}"
            raise RunFailedError(f"seed {seed}: the run process {how}" + (f": {tail}" if tail else ""))
        return {"result": json.loads(result_path.read_text()), "mcap": out_path.read_bytes(), "wall_s": wall_s}


def _stop(proc: subprocess.Popen[bytes]) -> int:
    """SIGTERM (the run stops its vehicles and closes its MCAP), then SIGKILL after STOP_GRACE_S; the exit code."""
    with contextlib.suppress(ProcessLookupError):
        proc.terminate()
    try:
        return proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        return proc.wait()


def stop_runs_on_worker() -> int:
    """Stop every run process this worker process started (sent by the client with `Client.run` when a batch is
    interrupted: Dask cannot cancel a task that is running). Returns how many were running."""
    with _RUNNING_LOCK:
        procs = list(_RUNNING.values())
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
    return len(procs)


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown signal"


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:] if line.strip())[-600:]


def run_child(job_path: str | os.PathLike[str]) -> int:
    """The body of `avops batch-run JOB.json` (one run of a batch, in its own process): fly it and write the result.

    Returns the run's own exit code (0 every task done, 1 not); the result JSON is written either way.
    """
    job = json.loads(Path(job_path).read_text())
    # SIGTERM when the worker thread that started this run goes away: the run stops its own children
    if not die_with_parent(int(job["parent_pid"]), signal.SIGTERM):
        raise RunFailedError(f"the worker process {job['parent_pid']} that started this run is gone")
    var = Variation.from_json(job["variation"])
    scenario_path = Path(job["scenario"])
    # the turbulence override goes in as the scenario's enum (a str): mission.run may copy it into the scenario
    # model unvalidated and then read its `.value`
    turbulence = None if var.turbulence is None else Turbulence(var.turbulence)
    opts = run_api.RunOptions(out_path=job["out"], seed=var.seed, speedup=job.get("speedup"), progress=False,
                              wind_speed_m_s=var.wind_speed_m_s, wind_from_deg=var.wind_from_deg, turbulence=turbulence,
                              loss=var.loss, table_cache=True, command_line=f"avops batch (seed {var.seed})")
    fail_at_s = None
    if var.fail_vehicle is not None and var.fail_fraction is not None:
        # the failure time is a fraction of this run's own plan (the table is cached: the run reuses it)
        sc = run_api.with_overrides(load_scenario(scenario_path), opts)  # the variation applied, as the run applies it
        table = run_api.flight_table(sc, opts, scenario_path.read_bytes(), source=f"{scenario_path} (flight-time table)")
        plan = solve(table, run_api.planner_settings(sc, opts))
        makespan_s = max([t.time for t in plan.tasks] + [1.0])
        fail_at_s = round(var.fail_fraction * makespan_s, 2)
        opts = dataclasses.replace(opts, fail_vehicle_at_s=(var.fail_vehicle, fail_at_s))
    result = run_api.run_scenario(scenario_path, opts)
    Path(job["result"]).write_text(json.dumps({
        "exit_code": result.exit_code, "timings_s": result.timings_s, "replans": result.replans,
        "plan_status": result.plan_status, "notes": list(result.notes), "fail_at_s": fail_at_s,
        "summary": result.report.get("summary", {}),
    }))
    return result.exit_code


# ---------------------------------------------------------------------------------------------- batches


@dataclass(frozen=True)
class BatchSpec:
    """A batch: `runs` runs of `scenario_path`, run i with seed `seed` + i, drawing `vary`, written to `out_dir`."""

    scenario_path: str | os.PathLike[str]
    runs: int
    out_dir: str | os.PathLike[str]
    seed: int = 0
    vary: frozenset[Vary] = DEFAULT_VARY
    timeout_s: float | None = DEFAULT_TIMEOUT_S
    retries: int = 0
    speedup: float | None = None

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise BatchInputError(f"--runs: expected a number of runs >= 1, found {self.runs}")
        if self.seed < 0:
            raise BatchInputError(f"--seed: expected a seed >= 0, found {self.seed}")
        if self.timeout_s is not None and not self.timeout_s > 0:
            raise BatchInputError(f"--timeout: expected seconds > 0, found {self.timeout_s}")
        if self.retries < 0:
            raise BatchInputError(f"--retries: expected >= 0, found {self.retries}")


@dataclass(frozen=True)
class BatchStart:
    """What a batch tells its caller before the first run ends: the dashboard, how many runs, how many resumed."""

    total: int
    to_run: int
    resumed: tuple[int, ...]
    dashboard: str | None
    workers: int


@dataclass(frozen=True)
class BatchSummary:
    """A finished batch: every run's record (by seed), the distribution, where the summaries are, the exit code."""

    records: tuple[RunRecord, ...]
    distribution: dict[str, Any]
    out_dir: Path
    dashboard: str | None = None
    files: tuple[Path, ...] = field(default=())

    @property
    def exit_code(self) -> int:
        """0 when every run completed, 1 when some failed."""
        return 0 if all(r.status is RunStatus.COMPLETED for r in self.records) else 1


def _sidecar_path(mcap: Path) -> Path:
    return mcap.with_suffix(".json")


def _read_sidecar(mcap: Path) -> dict[str, Any] | None:
    with contextlib.suppress(OSError, ValueError):
        return json.loads(_sidecar_path(mcap).read_text())
    return None


def run_batch(spec: BatchSpec, *, workers: int | None = None, scheduler: str | None = None,
              security: str | os.PathLike[str] | None = None, on_start: Callable[[BatchStart], None] | None = None,
              on_record: Callable[[RunRecord], None] | None = None) -> BatchSummary:
    """Run the batch on Dask (see the module docstring); resume skips runs whose MCAP is complete.

    `on_start` is called once the cluster is up, `on_record` as each run finishes (in finishing order).
    Raises BatchInputError (exit 2) on bad input, ScenarioError (exit 2) on a bad scenario.
    """
    scenario_path = Path(spec.scenario_path)
    scenario = load_scenario(scenario_path)
    scenario_text = scenario_path.read_bytes()
    digest = hashlib.sha256(scenario_text).hexdigest()
    out_dir = Path(spec.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise BatchInputError(f"--out: expected a directory, found the file {out_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    variations = [draw_variation(scenario, spec.seed + i, spec.vary) for i in range(spec.runs)]
    for written in (*SUMMARY_FILES, *(n for v in variations for n in (run_path(out_dir, v.seed).name, _sidecar_path(run_path(out_dir, v.seed)).name))):
        check_output(out_dir / written, scenario_path)
    records: dict[int, RunRecord] = {}
    todo: list[Variation] = []
    for var in variations:
        path = run_path(out_dir, var.seed)
        if not is_complete(path):
            todo.append(var)
            continue
        side = _read_sidecar(path)
        if side is not None and (side.get("scenario_sha256") != digest or side.get("variation") != var.to_json()):
            raise BatchInputError(
                f"--out {out_dir}: {path.name} was made by another batch (scenario or --vary differ: expected "
                f"{var.to_json()} of scenario sha256 {digest[:12]}, found {side.get('variation')} of {str(side.get('scenario_sha256'))[:12]}); "
                "use another --out directory")
        try:
            records[var.seed] = record_from_mcap(path, var, side, resumed=True)
        except LogsError as exc:
            log.warning("%s: complete but unreadable (%s): running it again", path, exc)
            todo.append(var)
    meta = {"scenario": str(scenario_path), "scenario_sha256": digest, "runs": spec.runs, "seed": spec.seed,
            "vary": sorted(v.value for v in spec.vary), "scheduler": scheduler}
    dashboard = None
    if todo:
        with open_client(workers, scheduler, security) as client:
            dashboard = dashboard_link(client)
            n_workers = len(client.scheduler_info().get("workers", {}))
            meta["workers"] = n_workers
            if on_start is not None:
                on_start(BatchStart(spec.runs, len(todo), tuple(sorted(records)), dashboard, n_workers))
            for rec in _run_on(client, spec, scenario_path.name, scenario_text, digest, todo, out_dir):
                records[rec.seed] = rec
                if on_record is not None:
                    on_record(rec)
    elif on_start is not None:
        on_start(BatchStart(spec.runs, 0, tuple(sorted(records)), None, 0))
    ordered = tuple(records[v.seed] for v in variations)
    dist = distribution(ordered)
    write_summaries(out_dir, ordered, dist, meta)
    files = tuple(out_dir / name for name in SUMMARY_FILES)
    return BatchSummary(ordered, dist, out_dir, dashboard, files)


def _run_on(client: Any, spec: BatchSpec, scenario_name: str, scenario_text: bytes, digest: str,
            todo: Sequence[Variation], out_dir: Path) -> Iterator[RunRecord]:
    """Submit one task per run and yield each run's record as it finishes (MCAP and sidecar written first)."""
    from distributed import as_completed  # noqa: PLC0415

    by_key: dict[str, Variation] = {}
    futures = []
    for var in todo:
        job = RunJob(scenario_name, scenario_text, var, spec.timeout_s, spec.speedup)
        key = f"avops-run-{digest[:10]}-{var.seed}-{os.getpid()}-{time.time_ns()}"
        futures.append(client.submit(execute_run, job, key=key, pure=False, retries=spec.retries))
        by_key[key] = var
    try:
        for fut in as_completed(futures):
            var = by_key[fut.key]
            path = run_path(out_dir, var.seed)
            try:
                payload = fut.result()
            except Exception as exc:  # a failed run is an outcome of the batch: recorded, and the batch goes on
                log.warning("run seed %d failed: %s: %s", var.seed, type(exc).__name__, exc)
                yield RunRecord(var.seed, RunStatus.FAILED, var, error=f"{type(exc).__name__}: {exc}")
                continue
            finally:
                fut.release()
            side = {"seed": var.seed, "scenario_sha256": digest, "variation": var.to_json(),
                    "result": payload["result"], "wall_s": payload["wall_s"]}
            atomic_write(_sidecar_path(path), json.dumps(side, indent=2))  # a resumed batch never sees half a file
            atomic_write(path, payload["mcap"])
            try:
                yield record_from_mcap(path, var, side)
            except LogsError as exc:  # the run ended but left a log its report cannot read: failed, the batch goes on
                yield RunRecord(var.seed, RunStatus.FAILED, var, mcap=str(path), error=f"{type(exc).__name__}: {exc}")
    except BaseException:
        # interrupted (Ctrl-C) or the client failed: running tasks cannot be cancelled, so their run processes are
        # stopped on every worker; then the futures are dropped and the cluster closes (open_client)
        with contextlib.suppress(Exception):
            client.cancel(futures)
        with contextlib.suppress(Exception):
            client.run(stop_runs_on_worker, wait=True, timeout="10s")
        raise
