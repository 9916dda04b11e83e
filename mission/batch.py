"""Monte-Carlo batches of `avops run` on Dask: seeded variations, one Dask task per run, summaries (the planner's timing grid is benchmarks/plan_grid.py).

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
import csv
import ctypes
import dataclasses
import difflib
import enum
import hashlib
import json
import logging
import math
import os
import re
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

import numpy as np
from matplotlib.figure import Figure

from dynamics.fdm import Turbulence
from logs.errors import LogsError
from logs.files import atomic_open, atomic_write, check_output, require_regular
from logs.plot import TaskCoverage, batch_figure
from logs.reader import load_run, open_log
from logs.report import build_report
from mission import run as run_api
from mission.errors import MissionError
from mission.scenario import Scenario, load_scenario
from planner import Problem, solve

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 900.0  # wall-clock cap of one run (its process is stopped after it)
STOP_GRACE_S = 15.0  # SIGTERM -> SIGKILL: time for a run to stop its vehicles and close its MCAP
VARIATION_STREAM = 0x8A7C5  # mixed into every run's seed: batch draws never share a stream with the run's own
WIND_SPEED_MIN_SPAN_M_S = 8.0  # wind speeds are drawn on [0, max(2 x scenario wind, this)]
WIND_SPEED_MAX_M_S = 25.0  # the scenario's own bound
LOSS_MAX = 0.10  # link loss fraction drawn on [0, this]
FAIL_FRACTION = (0.2, 0.6)  # a failing vehicle is killed at this fraction of its run's planned makespan
PERCENTILES = (5.0, 50.0, 95.0)
PR_SET_PDEATHSIG = 1
_LOST = re.compile(r"^(\S+) lost: ")


class BatchError(MissionError):
    """Raised when a batch cannot go on as a whole (no scheduler, a results directory made by another batch); exit code 1."""

    exit_code = 1


class BatchInputError(BatchError):
    """Raised on bad batch input (a --vary or --grid value, a run count, a directory); the message says what was expected and found; exit code 2."""

    exit_code = 2


class RunFailedError(BatchError):
    """Raised in a Dask worker when one run fails (its process crashed, was killed or timed out); the batch records it and goes on."""


class Vary(str, enum.Enum):
    """What a batch draws per run."""

    WIND = "wind"
    TURBULENCE = "turbulence"
    LOSS = "loss"
    VEHICLE_FAILURE = "vehicle-failure"


class RunStatus(str, enum.Enum):
    """A run's outcome in the batch: it ran to its end and left a complete MCAP, or it did not."""

    COMPLETED = "completed"
    FAILED = "failed"


DEFAULT_VARY = frozenset({Vary.WIND, Vary.TURBULENCE})


def parse_vary(text: str) -> frozenset[Vary]:
    """`wind,turbulence,loss,vehicle-failure` (any subset; `none` or '' for none) -> the set (BatchInputError, exit 2)."""
    out: set[Vary] = set()
    names = [v.value for v in Vary]
    for raw in text.split(","):
        word = raw.strip().lower()
        if word in ("", "none"):
            continue
        try:
            out.add(Vary(word))
        except ValueError:
            near = difflib.get_close_matches(word, names, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise BatchInputError(f"--vary: expected a comma-separated subset of {', '.join(names)}, found {raw.strip()!r}{hint}") from None
    return frozenset(out)


@dataclass(frozen=True)
class Variation:
    """One run's draws; None means the scenario's own value (that quantity is not varied)."""

    seed: int
    wind_speed_m_s: float | None = None
    wind_from_deg: float | None = None
    turbulence: str | None = None
    loss: float = 0.0
    fail_vehicle: str | None = None
    fail_fraction: float | None = None  # of the run's planned makespan

    def to_json(self) -> dict[str, Any]:
        """The variation as JSON-ready data (the run's sidecar, summary.json)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Variation:
        """The inverse of to_json."""
        return cls(**data)


def draw_variation(scenario: Scenario, seed: int, vary: frozenset[Vary]) -> Variation:
    """Run `seed`'s variation of `scenario`: every quantity is drawn in a fixed order from a generator seeded by
    `seed` alone (and used only when varied), so switching one quantity on never changes the others' draws.

    wind: speed uniform on [0, max(2 x the scenario's, 8)] m/s (at most 25), direction uniform on [0, 360) deg;
    turbulence: none | light | moderate, equally likely; loss: link loss uniform on [0, 0.1];
    vehicle-failure: one of the simulated vehicles, uniformly, killed at 20-60 % of the run's planned makespan.
    """
    rng = np.random.default_rng(np.random.SeedSequence([VARIATION_STREAM, int(seed)]))
    span = min(WIND_SPEED_MAX_M_S, max(2.0 * scenario.environment.wind_speed_m_s, WIND_SPEED_MIN_SPAN_M_S))
    speed = float(rng.uniform(0.0, span))
    direction = float(rng.uniform(0.0, 360.0))
    levels = [t.value for t in Turbulence]
    turbulence = levels[int(rng.integers(len(levels)))]
    loss = float(rng.uniform(0.0, LOSS_MAX))
    simulated = [v.name for v in scenario.vehicles if v.autopilot is None]
    failing = simulated[int(rng.integers(len(simulated)))] if simulated else None
    fraction = float(rng.uniform(*FAIL_FRACTION))
    fail = Vary.VEHICLE_FAILURE in vary and failing is not None
    return Variation(
        seed=int(seed),
        wind_speed_m_s=round(speed, 3) if Vary.WIND in vary else None,
        wind_from_deg=round(direction, 2) if Vary.WIND in vary else None,
        turbulence=turbulence if Vary.TURBULENCE in vary else None,
        loss=round(loss, 4) if Vary.LOSS in vary else 0.0,
        fail_vehicle=failing if fail else None,
        fail_fraction=round(fraction, 4) if fail else None,
    )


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


def _die_with_parent(parent_pid: int) -> None:
    """In the run process: SIGTERM when the worker thread that started it goes away (Linux); gone already: stop now."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        log.debug("PR_SET_PDEATHSIG unavailable; the run relies on its own timeout")
    if os.getppid() != parent_pid:
        raise RunFailedError(f"the worker process {parent_pid} that started this run is gone")


def run_child(job_path: str | os.PathLike[str]) -> int:
    """The body of `avops batch-run JOB.json` (one run of a batch, in its own process): fly it and write the result.

    Returns the run's own exit code (0 every task done, 1 not); the result JSON is written either way.
    """
    job = json.loads(Path(job_path).read_text())
    _die_with_parent(int(job["parent_pid"]))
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
        sc = load_scenario(scenario_path)
        overrides = getattr(run_api, "with_overrides", None)  # newer mission.run applies the variation to the scenario
        if overrides is not None:
            sc = overrides(sc, opts)
        table = run_api.flight_table(sc, opts, scenario_path.read_bytes())
        plan = solve(Problem.from_table(table, source=f"{scenario_path} (flight-time table)"), run_api.planner_settings(sc, opts))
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


# ---------------------------------------------------------------------------------------------- records


@dataclass(frozen=True)
class RunRecord:
    """One run of a batch: its variation and outcome, with the figures of its report (mission seconds)."""

    seed: int
    status: RunStatus
    variation: Variation
    mcap: str | None = None
    error: str | None = None
    resumed: bool = False  # its MCAP was already complete: not run again
    exit_code: int | None = None  # the run's own: 0 every task done, 1 some not
    planned_makespan_s: float | None = None
    planned_makespan_fuzzy_s: tuple[float, float, float] | None = None  # componentwise max of the task triangles
    executed_makespan_s: float | None = None
    tasks_planned: int = 0
    tasks_done: int = 0
    coverage: float | None = None  # fraction of executed tasks inside their planned [l, u]
    replans: int = 0
    failures: int = 0  # vehicles lost during the run
    fail_at_s: float | None = None
    plan_status: str | None = None
    wall_s: float | None = None
    tasks: tuple[dict[str, Any], ...] = ()  # the report's task rows

    def to_json(self) -> dict[str, Any]:
        """The run's entry of summary.json."""
        d = dataclasses.asdict(self)
        d["status"] = self.status.value
        d["variation"] = self.variation.to_json()
        d["tasks"] = list(self.tasks)
        if self.planned_makespan_fuzzy_s is not None:
            d["planned_makespan_fuzzy_s"] = list(self.planned_makespan_fuzzy_s)
        return d


def run_path(out_dir: Path, seed: int) -> Path:
    """Where run `seed` of a batch writes its MCAP."""
    return out_dir / f"run-{seed}.mcap"


def is_complete(path: Path) -> bool:
    """True when `path` is an avops MCAP with its summary (a run that ended); False when absent, truncated or foreign."""
    if not path.is_file():
        return False
    try:
        return open_log(path).complete
    except LogsError:
        return False


def record_from_mcap(path: Path, variation: Variation, sidecar: dict[str, Any] | None = None, *, resumed: bool = False) -> RunRecord:
    """The record of a completed run, from its MCAP (the truth) and its sidecar (timings, exit code) when there is one."""
    run = load_run(path)
    report = build_report(run).to_json()
    s = report["summary"]
    triangles = [t["planned_s"] for t in report["tasks"] if t.get("planned_s")]
    fuzzy = tuple(float(max(tr[k] for tr in triangles)) for k in range(3)) if triangles else None
    lost = {m.group(1) for line in run.logs if (m := _LOST.match(str(line.get("message", ""))))}
    side = sidecar or {}
    result = side.get("result", {})
    not_done = sum(1 for t in report["tasks"] if t.get("executed_s") is None)
    return RunRecord(
        seed=variation.seed, status=RunStatus.COMPLETED, variation=variation, mcap=str(path), resumed=resumed,
        exit_code=result.get("exit_code", 1 if not_done else 0),
        planned_makespan_s=s.get("makespan_planned_s"), planned_makespan_fuzzy_s=fuzzy,  # type: ignore[arg-type]
        executed_makespan_s=s.get("makespan_executed_s"), tasks_planned=int(s.get("tasks_planned") or 0),
        tasks_done=int(s.get("tasks_executed") or 0), coverage=s.get("coverage"),
        replans=int(result.get("replans", s.get("replans") or 0)), failures=len(lost), fail_at_s=result.get("fail_at_s"),
        plan_status=result.get("plan_status"), wall_s=side.get("wall_s"), tasks=tuple(report["tasks"]),
    )


def _percentiles(values: Sequence[float]) -> dict[str, float | int | None]:
    xs = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if xs.size == 0:
        return {"n": 0, "median": None, "p5": None, "p95": None, "mean": None}
    p5, p50, p95 = np.percentile(xs, PERCENTILES)  # linear interpolation between order statistics
    return {"n": int(xs.size), "median": float(p50), "p5": float(p5), "p95": float(p95), "mean": float(xs.mean())}


def distribution(records: Sequence[RunRecord]) -> dict[str, Any]:
    """Counts, and median / 5th / 95th percentiles (and mean) of each figure over the completed runs."""
    done = [r for r in records if r.status is RunStatus.COMPLETED]
    return {
        "runs": len(records),
        "completed": len(done),
        "failed": len(records) - len(done),
        "all_tasks_done": sum(1 for r in done if r.tasks_planned and r.tasks_done == r.tasks_planned),
        "planned_makespan_s": _percentiles([r.planned_makespan_s for r in done]),  # type: ignore[misc]
        "executed_makespan_s": _percentiles([r.executed_makespan_s for r in done]),  # type: ignore[misc]
        "tasks_done": _percentiles([float(r.tasks_done) for r in done]),
        "coverage": _percentiles([r.coverage for r in done]),  # type: ignore[misc]
        "replans": _percentiles([float(r.replans) for r in done]),
        "failures": _percentiles([float(r.failures) for r in done]),
        "wall_s": _percentiles([r.wall_s for r in done]),  # type: ignore[misc]
    }


CSV_COLUMNS = ("seed", "status", "planned_makespan_s", "executed_makespan_s", "tasks_planned", "tasks_done", "coverage",
               "replans", "failures", "wind_speed_m_s", "wind_from_deg", "turbulence", "loss", "fail_vehicle", "fail_at_s",
               "wall_s", "resumed", "error")
_CSV_STATS = ("planned_makespan_s", "executed_makespan_s", "tasks_done", "coverage", "replans", "failures", "wall_s")


SUMMARY_FILES = ("summary.json", "summary.csv", "summary.png")


def _csv_cell(value: Any) -> Any:
    """A summary.csv cell: '' for None, a float to the millisecond / thousandth (143.429, not a median's
    143.42925000000002); summary.json keeps every digit."""
    if value is None:
        return ""
    if isinstance(value, float):
        return round(value, 3)
    return value


def write_summaries(out_dir: Path, records: Sequence[RunRecord], dist: dict[str, Any], meta: dict[str, Any]) -> None:
    """DIR/summary.json, DIR/summary.csv (one row per run, then rows median, p5, p95) and DIR/summary.png."""
    data = {"batch": meta, "runs": [r.to_json() for r in records], "distribution": dist}
    atomic_write(out_dir / "summary.json", json.dumps(data, indent=2))
    with atomic_open(out_dir / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in records:
            v = r.variation
            row = {"seed": r.seed, "status": r.status.value, "planned_makespan_s": r.planned_makespan_s,
                   "executed_makespan_s": r.executed_makespan_s, "tasks_planned": r.tasks_planned, "tasks_done": r.tasks_done,
                   "coverage": r.coverage, "replans": r.replans, "failures": r.failures, "wind_speed_m_s": v.wind_speed_m_s,
                   "wind_from_deg": v.wind_from_deg, "turbulence": v.turbulence, "loss": v.loss, "fail_vehicle": v.fail_vehicle,
                   "fail_at_s": r.fail_at_s, "wall_s": None if r.wall_s is None else round(r.wall_s, 2),
                   "resumed": int(r.resumed), "error": r.error}
            w.writerow([_csv_cell(row[c]) for c in CSV_COLUMNS])
        for stat in ("median", "p5", "p95"):
            row = {c: dist[c][stat] for c in _CSV_STATS}
            w.writerow([stat if c == "seed" else _csv_cell(row.get(c)) for c in CSV_COLUMNS])
    write_plot(out_dir / "summary.png", records)


def summary_figure(records: Sequence[RunRecord]) -> Figure:
    """The Figure of summary.png (logs.plot.batch_figure) from the completed runs: executed makespans, planned
    triangles and each task's window coverage, tasks in the order the runs first report them."""
    done = [r for r in records if r.status is RunStatus.COMPLETED]
    cover: dict[str, list[int]] = {}
    for r in done:
        for t in r.tasks:
            n_in, n_done, n = cover.setdefault(f"{t['target']} {t['task']}", [0, 0, 0])
            cover[f"{t['target']} {t['task']}"] = [n_in + int(bool(t.get("inside_window"))),
                                                   n_done + int(t.get("executed_s") is not None), n + 1]
    return batch_figure([r.executed_makespan_s for r in done if r.executed_makespan_s is not None],
                        [r.planned_makespan_fuzzy_s for r in done if r.planned_makespan_fuzzy_s is not None],
                        [TaskCoverage(task, n, n_done, n_in) for task, (n_in, n_done, n) in cover.items()],
                        len(done), len(records))


def write_plot(path: Path, records: Sequence[RunRecord]) -> None:
    """summary.png: `summary_figure` as a PNG."""
    with atomic_open(path, "wb") as f:
        summary_figure(records).savefig(f, format="png", dpi=100)


# ---------------------------------------------------------------------------------------------- the cluster


def load_security(path: str | os.PathLike[str]) -> Any:
    """The distributed.Security of a Dask configuration file (YAML with distributed.comm.tls.*: ca-file, client.cert,
    client.key, require-encryption; the file `dask scheduler` and `dask worker` read through DASK_CONFIG), its
    certificates loaded now (BatchInputError, exit 2, naming the file and the field when one is missing or bad)."""
    import dask.config  # noqa: PLC0415
    import yaml  # noqa: PLC0415 - dask's own YAML library
    from distributed.security import Security  # noqa: PLC0415

    where = f"--security {path}"
    try:
        data = yaml.safe_load(require_regular(path, "--security").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BatchInputError(f"{where}: expected a Dask configuration file (YAML), found: {exc}") from None
    tls = data
    for key in ("distributed", "comm", "tls"):
        tls = tls.get(key) if isinstance(tls, dict) else None
    if not isinstance(tls, dict) or not tls:
        raise BatchInputError(f"{where}: distributed.comm.tls: expected the TLS settings (ca-file, client.cert, client.key), found none")
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = value

    walk("", data)  # dotted keys: setting the nested mapping would replace all of dask's `distributed` defaults
    for field_name in ("ca-file", "client.cert"):
        value = flat.get(f"distributed.comm.tls.{field_name}")
        if not value:
            raise BatchInputError(f"{where}: distributed.comm.tls.{field_name}: expected a PEM file, found none")
    with dask.config.set(flat):
        security = Security()
    try:
        security.get_connection_args("client")  # reads and checks the certificates now, not at the first connection
    except (OSError, ValueError) as exc:
        raise BatchInputError(f"{where}: distributed.comm.tls: cannot load the certificates: {exc}") from None
    return security


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, security: str | os.PathLike[str] | None = None) -> Iterator[Any]:
    """A Dask client: on `scheduler` (e.g. tls://host:8786) with the Dask configuration file `security` (load_security),
    else on a private LocalCluster of `workers` worker processes (one thread each) bound to 127.0.0.1 with its
    dashboard on a free port. The LocalCluster speaks TLS with a certificate made for it alone
    (Security.temporary()): a client without it is refused, so no other user of the machine can run code in the
    batch. Closed (and the cluster stopped) on exit."""
    from distributed import Client, LocalCluster  # noqa: PLC0415 - Dask is only imported by batches
    from distributed.security import Security  # noqa: PLC0415

    if scheduler is not None:
        if not re.match(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+$", scheduler):
            raise BatchInputError(f"--scheduler: expected an address like tls://HOST:8786, found {scheduler!r}")
        sec = load_security(security) if security is not None else None
        if scheduler.startswith("tls://") and sec is None:
            raise BatchInputError(f"--scheduler {scheduler}: a TLS scheduler needs --security FILE (the cluster's Dask configuration)")
        if sec is None:
            log.warning("--scheduler %s: an unsecured Dask scheduler runs code for anyone who reaches it (README: a secured cluster)", scheduler)
        try:
            client = Client(scheduler, timeout="15s", security=sec)
        except (OSError, TimeoutError) as exc:
            raise BatchError(f"--scheduler {scheduler}: no Dask scheduler answered within 15 s, or it refused our credentials ({exc})") from exc
        try:
            yield client
        finally:
            client.close()
        return
    if security is not None:
        raise BatchInputError("--security: configures the connection to --scheduler; the LocalCluster makes its own certificate")
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise BatchInputError(f"--workers: expected a number of worker processes >= 1, found {n}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", security=Security.temporary(),
                           dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)  # a failed run is reported by its record
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def dashboard_link(client: Any) -> str | None:
    """The dashboard's URL, or None when the cluster has none."""
    try:
        return client.dashboard_link
    except (AttributeError, KeyError):
        return None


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
