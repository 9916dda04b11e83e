"""What a batch varies per run and what it keeps of each: seeded variations, run records read from the runs'
MCAPs, the distribution and the summary files (summary.json, summary.csv, summary.png)."""

from __future__ import annotations

import csv
import dataclasses
import difflib
import enum
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dynamics.fdm import Turbulence
from logs.errors import LogsError
from logs.files import atomic_open, atomic_write
from logs.plot import TaskCoverage, batch_figure
from logs.reader import load_run, open_log
from logs.report import build_report
from mission.errors import BatchInputError
from mission.scenario import Scenario

VARIATION_STREAM = 0x8A7C5  # mixed into every run's seed: batch draws never share a stream with the run's own
WIND_SPEED_MIN_SPAN_M_S = 8.0  # wind speeds are drawn on [0, max(2 x scenario wind, this)]
WIND_SPEED_MAX_M_S = 25.0  # the scenario's own bound
LOSS_MAX = 0.10  # link loss fraction drawn on [0, this]
FAIL_FRACTION = (0.2, 0.6)  # a failing vehicle is killed at this fraction of its run's planned makespan
PERCENTILES = (5.0, 50.0, 95.0)
_LOST = re.compile(r"^(\S+) lost: ")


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
