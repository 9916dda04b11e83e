"""Fidelity of `avops run` on generated scenarios: is what is planned what is flown, in time and height?

    python benchmarks/fidelity.py --scenarios 60                  # seeds 0..59, the issue's benchmark
    python benchmarks/fidelity.py --scenarios 5 --seed 10 --parallel 2 --speedup 20 --keep runs/
    python benchmarks/fidelity.py --scenarios 5 --json            # the figures as JSON on stdout

Each seed's scenario comes from `mission.scenario_gen.generate_scenario(seed)` (what `avops scenario
generate --seed S` writes) and is flown end to end by `avops run FILE --out X.mcap --json` in its own
process, `--parallel` at a time. Everything is judged from the report JSON (`avops logs report`),
which judges from what the MCAP recorded; the classes come from the report's rows (a task's leg start
and planned altitude, whether it is a turnaround, its plan revision) and from the scenario (wind,
aircraft): nothing is recomputed here. Prints, overall and per class, the share of executed tasks
inside their window, their height and both, the median and 95th percentile of |executed - planned| /
planned, precedence/separation breaks; the median window width (u - l) / planned; the 5 worst tasks
with the seed that reproduces each; every run's exit code (and reason); the elapsed time and load.
Tasks the report excuses (planned before a loss) are counted apart and stay in the denominators.
Never fails on its figures: exit 0 once every run was tried.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

# benchmarks/dynamics.py and benchmarks/logs.py are named like packages: keep this directory off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from logs import topics  # noqa: E402
from logs.errors import LogsError  # noqa: E402
from logs.reader import load_run, open_log  # noqa: E402
from logs.report import build_report  # noqa: E402
from mission.run import READ_LAG_WARN_S  # noqa: E402
from mission.errors import ScenarioError  # noqa: E402
from mission.scenario_gen import generate_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# 60 scenarios in 45 minutes on the 2-core machine: two runs at a time (a run's planner or its fleet
# wants about a core; 10 vehicles at 20x are ~0.4 of one) at 20x, where a vehicle still keeps its pace
# on a loaded machine. Healthy runs took 30-135 s of wall time each (seeds 0-9, load 7-25), so 60 of
# them at 2 at a time take ~40 min; a run that fails ties its slot up to its own flight time-out.
DEFAULT_SPEEDUP = 20.0
DEFAULT_PARALLEL = 2
DESCENT_M = 300.0  # a "descent over 300 m": the leg starts this much above its task
# wall seconds: a run that long is stuck (avops run caps its flight phase, not a replan's retries)
RUN_TIMEOUT_S = 600.0


@dataclass
class TaskResult:
    """One planned task of one seed, as the report judged it, with the classes it belongs to."""

    seed: int
    target: str
    task: str
    vehicle: str
    aircraft: str
    executed: bool
    inside_window: bool | None
    inside_height: bool | None
    rel_error: float | None
    error_s: float | None
    alt_error_m: float | None
    planned_time_s: float | None
    planned_s: list[float] | None
    executed_s: float | None
    window_rel: float | None
    precedence_ok: bool
    excused: str | None
    classes: list[str] = field(default_factory=list)
    over_endurance: bool = False  # done after its vehicle's endurance (the report's)
    below_ground: bool = False  # done lower than its target stands (the report's; off its height)

    @property
    def both(self) -> bool:
        """Executed inside its window and its height (an unknown is not inside)."""
        return self.executed and self.inside_window is True and self.inside_height is True


@dataclass
class RunResult:
    """One seed's run: exit code, why it was not 0, wall time, task counts."""

    seed: int
    exit_code: int
    reason: str
    wall_s: float
    tasks: int
    executed: int
    replans: int
    # the most simulated seconds avops read its vehicles late, as its warning said (None: it never warned):
    # a machine that cannot keep up with the speedup holds and paces on a past the vehicles have flown on from
    read_lag_s: float | None = None
    # the report saw two vehicles over one target within 30 s and 10 m of height (logs.report.height_conflicts)
    heights_shared: bool = False


def _scenario_facts(text: str) -> tuple[dict[str, str], bool]:
    """Vehicle name -> aircraft, and whether the scenario is calm (no wind, no turbulence)."""
    sc = tomllib.loads(text)
    env = sc.get("environment", {})
    calm = float(env.get("wind_speed_m_s", 0.0)) == 0.0 and env.get("turbulence", "none") == "none"
    return {v["name"]: v["aircraft"] for v in sc.get("vehicles", [])}, calm


def _log_lines(mcap: Path) -> list[dict[str, Any]]:
    """The run's /log lines (foxglove.Log: level, message, time_s), [] when the file cannot be read."""
    try:
        return [m.data for m in open_log(mcap).messages(lambda topic: topic == topics.LOG)]
    except (LogsError, OSError):
        return []


def _read_lag_s(mcap: Path) -> float | None:
    """How late avops read its vehicles when it warned (`mission.run`'s read-lag warning), None without one."""
    for m in _log_lines(mcap):
        hit = re.match(r"avops reads its vehicles (\d+) s \(simulated\) late", m["message"])
        if hit:
            return float(hit.group(1))
    return None


def _reason(code: int, stderr: str, report: dict[str, Any] | None, mcap: Path) -> str:
    """Why a run did not exit 0: what its report and its /log say (errors, losses), else its last stderr line."""
    if code == 0:
        return ""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    parts = []
    if report is not None:
        missing = [f"{t['target']} {t['task']}" for t in report["tasks"] if t["executed_s"] is None]
        if missing:
            parts.append(f"{len(missing)} task(s) never executed ({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''})")
    logged = _log_lines(mcap)
    lost = [m for m in logged if " lost: " in m["message"]]
    if lost:
        parts.append(f"{len(lost)} vehicle(s) lost, first at {lost[0]['time_s']:.0f} s: {lost[0]['message']}")
    errors = [m for m in logged if m["level"] >= topics.LogLevel.ERROR]
    if errors:
        parts.append(f"{len(errors)} error(s) logged, e.g. at {errors[0]['time_s']:.0f} s: {errors[0]['message']}"
                     + (f"; last: {errors[-1]['message']}" if len(errors) > 1 else ""))
    raised = [ln for ln in lines if ("Error:" in ln and "TasksNotExecutedError" not in ln) or ln.startswith("benchmark: killed")]
    if raised:
        parts.append(raised[-1])
    return "; ".join(parts) or (lines[-1] if lines else f"exit {code} and nothing on stderr")


# the `avops run` processes under way: each runs in its own session (so that a time-out kills it whole), which
# also keeps it from the benchmark's own Ctrl-C or SIGTERM; `main` ends them itself then
_LIVE: set[subprocess.Popen] = set()
_LIVE_LOCK = threading.Lock()


def _end_live_runs() -> None:
    """SIGTERM every run under way (avops run stops its fleet on it), SIGKILL what is left 10 s later."""
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10.0
    for proc in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def run_seed(seed: int, workdir: Path, speedup: float, timeout_s: float = RUN_TIMEOUT_S,
             fleet_aircraft: list[str] | None = None) -> tuple[RunResult, list[TaskResult]]:
    """Generate seed's scenario (of `fleet_aircraft` only, if given), fly it with `avops run`, and class its report's
    tasks."""
    text = generate_scenario(seed, aircraft=fleet_aircraft)
    scenario = workdir / f"gen-{seed}.toml"
    scenario.write_text(text)
    aircraft, calm = _scenario_facts(text)
    out = workdir / f"gen-{seed}.mcap"
    out.unlink(missing_ok=True)  # a kept directory's old log must not stand in for this run's
    cmd = [sys.executable, "-m", "mission", "run", str(scenario), "--out", str(out), "--speedup", repr(speedup), "--json"]
    t0 = time.perf_counter()
    # its own session, killed whole on a timeout (its vehicles watch it and exit when it dies)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    with _LIVE_LOCK:
        _LIVE.add(proc)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        code, stderr = -1, stderr + f"\nbenchmark: killed after {timeout_s:.0f} s of wall time (timed out)"
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    wall_s = time.perf_counter() - t0
    (workdir / f"gen-{seed}.stderr").write_text(stderr)
    report = None
    start = stdout.find("{")
    if start >= 0:
        try:
            report = json.loads(stdout[start:])
        except json.JSONDecodeError:
            report = None
    if report is None and out.exists():
        # killed or crashed before its report: the MCAP (complete chunks) still says what was planned and done
        try:
            report = build_report(load_run(out)).to_json()
        except (LogsError, OSError, KeyError, ValueError):
            report = None
    lag_s = _read_lag_s(out)
    tasks = [] if report is None else _tasks(seed, report, aircraft, calm, lag_s is not None)
    summary = (report or {}).get("summary", {})
    return (RunResult(seed, code, _reason(code, stderr, report, out), wall_s, len(tasks), sum(t.executed for t in tasks),
                      int(summary.get("replans") or 0), lag_s, summary.get("height_separation_ok") is False), tasks)


def _tasks(seed: int, report: dict[str, Any], aircraft: dict[str, str], calm: bool, read_late: bool) -> list[TaskResult]:
    out = []
    for row in report["tasks"]:
        planned = row.get("planned_time_s")
        executed = row.get("executed_s") is not None
        rel = abs(row["error_s"]) / planned if executed and row.get("error_s") is not None and planned else None
        window = row.get("planned_s")
        classes = ["calm" if calm else "wind"]
        start_alt, task_alt = row.get("leg_start_alt_m"), row.get("planned_alt_m")
        if start_alt is not None and task_alt is not None:
            if start_alt - task_alt > DESCENT_M:
                classes.append(f"descent > {DESCENT_M:.0f} m")
            elif task_alt - start_alt > DESCENT_M:
                classes.append(f"climb > {DESCENT_M:.0f} m")
        if row.get("turnaround"):
            classes.append("turnaround")
        if (row.get("plan_revision") or 0) > 0:
            classes.append("replanned")
        if read_late:
            classes.append("read late")
        vehicle = row["vehicle"]
        kind = aircraft.get(vehicle, "?")
        classes.append(kind)
        out.append(TaskResult(
            seed=seed, target=row["target"], task=row["task"], vehicle=vehicle, aircraft=kind, executed=executed,
            inside_window=row.get("inside_window"), inside_height=row.get("inside_height"), rel_error=rel,
            error_s=row.get("error_s"), alt_error_m=row.get("alt_error_m"), planned_time_s=planned,
            planned_s=window, executed_s=row.get("executed_s"),
            window_rel=(window[2] - window[0]) / planned if window is not None and planned else None,
            precedence_ok=bool(row.get("precedence_ok", True)), excused=row.get("excused"), classes=classes,
            over_endurance=bool(row.get("over_endurance", False)), below_ground=bool(row.get("below_ground", False)),
        ))
    return out


def _percentile(values: list[float], q: float) -> float | None:
    """The q-th percentile (0-100), linear between order statistics; None for no values."""
    if not values:
        return None
    s = sorted(values)
    pos = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def figures(tasks: list[TaskResult]) -> dict[str, Any]:
    """The fidelity figures of a set of tasks (shares over executed tasks; excused ones stay in)."""
    executed = [t for t in tasks if t.executed]
    rel = [t.rel_error for t in executed if t.rel_error is not None]
    n = len(executed)

    def share(pred: Any) -> float | None:
        return sum(1 for t in executed if pred(t)) / n if n else None

    return {
        "tasks": len(tasks),
        "executed": n,
        "excused": sum(1 for t in tasks if t.excused),
        "inside_window": share(lambda t: t.inside_window is True),
        "inside_height": share(lambda t: t.inside_height is True),
        "inside_both": share(lambda t: t.both),
        "height_unknown": sum(1 for t in executed if t.inside_height is None),
        "median_rel_error": statistics.median(rel) if rel else None,
        "p95_rel_error": _percentile(rel, 95.0),
        "max_rel_error": max(rel) if rel else None,
        "precedence_broken": sum(1 for t in tasks if not t.precedence_ok),
        "over_endurance": sum(1 for t in tasks if t.over_endurance),
        "below_ground": sum(1 for t in tasks if t.below_ground),
    }


def summarise(runs: list[RunResult], tasks: list[TaskResult]) -> dict[str, Any]:
    """Every figure the benchmark prints, as one JSON-able dict."""
    classes = sorted({c for t in tasks for c in t.classes})
    widths = [t.window_rel for t in tasks if t.window_rel is not None]

    def badness(t: TaskResult) -> tuple[Any, ...]:
        # off plan before on plan; then the larger relative time error, then the larger height error
        return (t.both, -(t.rel_error or 0.0), -abs(t.alt_error_m or 0.0))

    worst = sorted((t for t in tasks if t.executed), key=badness)[:5]
    return {
        "overall": figures(tasks),
        "classes": {c: figures([t for t in tasks if c in t.classes]) for c in classes},
        "median_window_width_rel": statistics.median(widths) if widths else None,
        "not_executed": [f"seed {t.seed}: {t.target} {t.task} ({t.vehicle})" for t in tasks if not t.executed],
        "worst": [asdict(t) for t in worst],
        "runs": [asdict(r) for r in runs],
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _row(name: str, f: dict[str, Any]) -> tuple[str, ...]:
    return (name, str(f["tasks"]), str(f["executed"]), str(f["excused"]), _pct(f["inside_window"]), _pct(f["inside_height"]),
            _pct(f["inside_both"]), _pct(f["median_rel_error"]), _pct(f["p95_rel_error"]), str(f["precedence_broken"]),
            str(f["over_endurance"]), str(f["below_ground"]))


def _align(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]


def format_figures(result: dict[str, Any], aircraft: list[str] | None = None) -> str:
    """The figures as the text the README quotes."""
    lines = []
    header = ("class", "tasks", "executed", "excused", "in window", "in height", "in both", "median |err|", "p95 |err|", "prec/sep broken",
              "past endurance", "below ground")
    table = [header, _row("all", result["overall"])] + [_row(c, f) for c, f in result["classes"].items()]
    lines += _align(table)
    lines.append("(shares over executed tasks, excused ones included; |err| = |executed - planned| / planned; "
                 "prec/sep broken: tasks begun before their predecessor was done plus the separation; past endurance: "
                 "done after their vehicle's endurance; below ground: done lower than their target stands, off their height)")
    lines.append(f"median window width (u - l) / planned: {_pct(result['median_window_width_rel'])}")
    if result["not_executed"]:
        lines.append(f"never executed: {len(result['not_executed'])}: " + "; ".join(result["not_executed"][:10])
                     + ("; ..." if len(result["not_executed"]) > 10 else ""))
    only = f" --aircraft {','.join(aircraft)}" if aircraft else ""
    lines.append(f"worst tasks (reproduce: avops scenario generate --seed S{only} --out s.toml && avops run s.toml):")
    for t in result["worst"]:
        window = "-" if t["planned_s"] is None else f"[{t['planned_s'][0]:.1f}, {t['planned_s'][2]:.1f}]"
        alt = "-" if t["alt_error_m"] is None else f"{t['alt_error_m']:+.0f} m"
        lines.append(f"  seed {t['seed']}: {t['target']} {t['task']} by {t['vehicle']} ({t['aircraft']}): planned "
                     f"{t['planned_time_s']:.1f} s {window}, executed {t['executed_s']:.1f} s ({t['error_s']:+.1f} s, "
                     f"{_pct(t['rel_error'])}), height {alt}; {' / '.join(t['classes'])}"
                     + (f" [excused: {t['excused']}]" if t["excused"] else ""))
    late = [r for r in result["runs"] if r.get("read_lag_s") is not None]
    lines.append(f"runs where avops read its vehicles more than {READ_LAG_WARN_S:g} s late (the machine did not keep up; "
                 f"class 'read late'): {len(late)} of {len(result['runs'])}"
                 + (": " + ", ".join(f"seed {r['seed']} ({r['read_lag_s']:.0f} s)" for r in late) if late else ""))
    shared = [r for r in result["runs"] if r.get("heights_shared")]
    lines.append(f"runs whose report saw two vehicles over one target within 30 s at one height (10 m): {len(shared)} of "
                 f"{len(result['runs'])}" + (": " + ", ".join(f"seed {r['seed']}" for r in shared) if shared else ""))
    codes = [r["exit_code"] for r in result["runs"]]
    lines.append(f"exit codes: {sum(c == 0 for c in codes)} of {len(codes)} runs exited 0")
    for r in result["runs"]:
        if r["exit_code"] != 0:
            lines.append(f"  seed {r['seed']}: exit {r['exit_code']}: {r['reason']}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, required=True, help="how many seeds to run")
    ap.add_argument("--seed", type=int, default=0, help="first seed (default 0): seeds S .. S+N-1")
    ap.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, help=f"avops run --speedup (default {DEFAULT_SPEEDUP:g})")
    ap.add_argument("--parallel", type=int, default=DEFAULT_PARALLEL, help=f"runs at a time (default {DEFAULT_PARALLEL})")
    ap.add_argument("--run-timeout", type=float, default=RUN_TIMEOUT_S, help=f"wall seconds before a run is killed (default {RUN_TIMEOUT_S:g})")
    ap.add_argument("--keep", type=Path, default=None, help="keep each seed's TOML, MCAP and stderr in this directory")
    ap.add_argument("--aircraft", default=None, help="comma-separated aircraft the scenarios draw from (avops scenario "
                    "generate --aircraft; default: all)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON on stdout (progress on stderr)")
    args = ap.parse_args()
    aircraft = args.aircraft.split(",") if args.aircraft else None
    if args.scenarios < 1 or args.seed < 0 or args.parallel < 1 or not args.speedup > 0:
        ap.error("expected --scenarios >= 1, --seed >= 0, --parallel >= 1, --speedup > 0")
    seeds = list(range(args.seed, args.seed + args.scenarios))
    try:
        generate_scenario(seeds[0], aircraft=aircraft)  # a bad --aircraft says so before any run starts
    except ScenarioError as exc:
        ap.error(f"--aircraft: {exc}")
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job of a script starts with it ignored
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        runs: list[RunResult] = []
        tasks: list[TaskResult] = []
        with ThreadPoolExecutor(max_workers=args.parallel) as pool:
            try:
                for run, seed_tasks in pool.map(lambda s: run_seed(s, workdir, args.speedup, args.run_timeout, aircraft), seeds):
                    runs.append(run)
                    tasks.extend(seed_tasks)
                    print(f"seed {run.seed}: exit {run.exit_code}, {run.executed}/{run.tasks} tasks executed, "
                          f"{run.wall_s:.0f} s wall{', ' + run.reason if run.reason else ''}", file=sys.stderr, flush=True)
            except BaseException:
                # Ctrl-C or SIGTERM: no run may outlive the benchmark (seeds not started yet are dropped)
                pool.shutdown(wait=False, cancel_futures=True)
                _end_live_runs()
                raise
    result = summarise(runs, tasks)
    result.update(seeds=[seeds[0], seeds[-1]], speedup=args.speedup, parallel=args.parallel, aircraft=aircraft,
                  elapsed_s=time.perf_counter() - t0, load_average=[load0, os.getloadavg()[0]])
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"fidelity of avops run on generated scenarios, seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} runs"
          f"{', aircraft ' + ', '.join(aircraft) if aircraft else ''}), speedup {args.speedup:g}, {args.parallel} at a time")
    print(format_figures(result, aircraft))
    print(f"elapsed {result['elapsed_s']:.0f} s wall; load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
          f"({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
