"""The planning problem built from a flight-time table (JSON), validated when built."""

from __future__ import annotations

import contextlib
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import TableError
from planner.plan import DoneTask
from planner.vocabulary import TASK_LABELS, Task

log = logging.getLogger(__name__)

# Beyond 1e12 s (31,700 years) the MILP's big-M rows lose the precision to tell one time from another.
MAX_TIME = 1e12
TIME_EXPECTED = "a time >= 0 or [l, m, u] with l <= m <= u"
TIME_TOO_LARGE = "a time below 1e12 (larger times are beyond what the MILP tells apart)"
MAX_PROBLEMS = 20  # problems listed in one TableError; the rest are counted
TOP_KEYS = ("targets", "vehicles", "separation", "task_weight", "endurance", "flight_time", "by_vehicle",
            "done", "clock_s", "meta")


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated flight-time table.

    `times` has shape (w, 3, n + w, n, 3): [vehicle, task (Task), from node (0..n-1 targets, n + v the
    source of vehicle v), to target, (l, m, u)]; crisp times have l = m = u. Entries no route can use
    (from j to j for classify and verify, other vehicles' source rows) are NaN. Units are the table's.
    `endurance` is per vehicle, math.inf when unlimited. All indices are 0-based here; files are 1-based.
    """

    n_targets: int
    n_vehicles: int
    separation: float
    task_weight: float
    endurance: tuple[float, ...]
    times: np.ndarray = field(repr=False)
    done: tuple[DoneTask, ...] = ()
    clock_s: float | None = None
    meta: dict | None = None
    source: str = "table.json"

    # ---- building -------------------------------------------------------------------------

    @classmethod
    def from_file(cls, path: str | Path) -> "Problem":
        """Read and validate a table file; raises TableError naming the file on any defect."""
        path = Path(path)
        source = str(path)
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise TableError(f"{source}: cannot read: {exc.strerror or exc}") from exc
        expected = "a flight-time table (JSON) in UTF-8"
        if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            raise TableError(f"{source}: expected {expected}, found UTF-16 text (a byte-order mark); save it as UTF-8")
        if b"\x00" in raw:
            raise TableError(f"{source}: expected {expected}, found binary data (a NUL byte at offset {raw.index(0)})")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise TableError(f"{source}: expected {expected}, found a byte that is not UTF-8 at offset {exc.start} "
                             f"(0x{raw[exc.start]:02x}: another encoding such as Latin-1?)") from None
        return cls.from_json(text, source)

    @classmethod
    def from_json(cls, text: str, source: str = "table.json") -> "Problem":
        """Parse and validate a table given as JSON text."""
        try:
            data = json.loads(text, parse_constant=_nonfinite)
        except json.JSONDecodeError as exc:
            if _looks_like_scenario(text):
                raise TableError(f"{source}: expected a flight-time table (JSON), found what looks like a scenario (TOML): "
                                 f"`avops times {source} --out table.json` makes its table") from None
            raise TableError(f"{source}: expected a JSON object, found invalid JSON ({exc.msg} at line {exc.lineno} "
                             f"column {exc.colno})") from None
        except RecursionError:
            raise TableError(f"{source}: expected a JSON object, found JSON nested too deeply to read") from None
        except ValueError as exc:  # an integer longer than Python converts (sys.get_int_max_str_digits())
            raise TableError(f"{source}: expected a JSON object, found a number that cannot be read: {exc}") from None
        problem = cls.from_table(data, source)
        # The vendored schema once per file, behind the checks of from_table (which give the better messages); not for
        # tables built in memory (avops run's, ~0.25 s each for 10 x 5 with jsonschema: a sixth of a replan's budget).
        _schema_check(data, source)
        return problem

    @classmethod
    def from_table(cls, data: Any, source: str = "table.json") -> "Problem":
        """Validate a parsed table (dict) and build the Problem; raises TableError(source, path, expected, found).
        Every check but the JSON schema's, which from_json adds for files (tests/test_planner_table.py: no table
        the schema rejects passes these)."""
        return _build(data, source)

    # ---- derived --------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        """Targets plus sources (the rows of a time matrix)."""
        return self.n_targets + self.n_vehicles

    def source_node(self, vehicle: int) -> int:
        return self.n_targets + vehicle

    def usable(self) -> np.ndarray:
        """Boolean (w, 3, n + w, n): entries some route of that vehicle can use."""
        return ~np.isnan(self.times[..., 0])

    def done_task(self, target: int, task: Task) -> DoneTask | None:
        for d in self.done:
            if d.target == target and d.task == task:
                return d
        return None

    @property
    def is_fuzzy(self) -> bool:
        t = self.times[~np.isnan(self.times[..., 0])]
        return bool(np.any(t[:, 0] != t[:, 2]))

    def to_table(self) -> dict:
        """The table's JSON form (1-based, as files are; FORMULATION.md): per-vehicle matrices (`by_vehicle`, null
        where no route goes), the endurances as a list when any is limited. Problem.from_table(p.to_table()) == p."""
        n, w = self.n_targets, self.n_vehicles
        out: dict[str, Any] = {"targets": n, "vehicles": w, "separation": self.separation,
                               "task_weight": self.task_weight}
        out["by_vehicle"] = [
            {Task(k).label: [[_time_json(self.times[v, k, i, j]) for j in range(n)] for i in range(n + w)]
             for k in range(3)}
            for v in range(w)
        ]
        if any(math.isfinite(e) for e in self.endurance):
            out["endurance"] = [e if math.isfinite(e) else 1e300 for e in self.endurance]
        if self.done:
            out["done"] = [{"target": d.target + 1, "task": d.task.label,
                            "vehicle": None if d.vehicle is None else d.vehicle + 1, "time": d.time}
                           for d in self.done]
        if self.clock_s is not None:
            out["clock_s"] = self.clock_s
        if self.meta is not None:
            out["meta"] = self.meta
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Problem):
            return NotImplemented
        return (self.n_targets, self.n_vehicles, self.separation, self.task_weight, self.endurance, self.done,
                self.clock_s, self.meta) == (other.n_targets, other.n_vehicles, other.separation, other.task_weight,
                                             other.endurance, other.done, other.clock_s, other.meta) and \
            np.array_equal(self.times, other.times, equal_nan=True)

    __hash__ = None  # type: ignore[assignment]


def _looks_like_scenario(text: str) -> bool:
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):
        return False
    return "vehicles" in data or "targets" in data


def _nonfinite(name: str) -> float:
    # json accepts NaN/Infinity; keep them as floats so the field check reports them with their path.
    return float(name.replace("Infinity", "inf"))


def _time_json(t: np.ndarray) -> Any:
    if np.isnan(t[0]):
        return None
    if t[0] == t[1] == t[2]:
        return float(t[0])
    return [float(t[0]), float(t[1]), float(t[2])]


# ---- validation -------------------------------------------------------------------------------


def _found(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class _Skip(Exception):
    """A problem was recorded: the check that found it stops, the others go on."""


class _Checker:
    """Collects every problem of a table (`fail` records one and skips the rest of its check, `each` goes on
    with the next); `finish` raises them together as one TableError."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.problems: list[str] = []

    def fail(self, path: str, expected: str, found: Any, raw: bool = False) -> None:
        where = f"{self.source}: {path}: " if path else f"{self.source}: "
        self.problems.append(f"{where}expected {expected}, found {found if raw else _found(found)}")
        raise _Skip

    @contextlib.contextmanager
    def each(self):  # type: ignore[no-untyped-def]
        try:
            yield
        except _Skip:
            pass

    def finish(self) -> None:
        if self.problems:
            more = len(self.problems) - MAX_PROBLEMS
            raise TableError("\n".join(self.problems[:MAX_PROBLEMS])
                             + (f"\n{self.source}: ... and {more} more problems" if more > 0 else ""))

    def number(self, value: Any, path: str, expected: str, minimum: float | None = None,
               maximum: float | None = None, integer: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, expected, value)
        if integer and not isinstance(value, int):
            if not (isinstance(value, float) and value.is_integer()):
                self.fail(path, expected, value)
        if not math.isfinite(value):
            self.fail(path, expected, value)
        if minimum is not None and value < minimum:
            self.fail(path, expected, value)
        if maximum is not None and value > maximum:
            self.fail(path, expected, value)
        return float(value)

    def time(self, value: Any, path: str) -> tuple[float, float, float]:
        if isinstance(value, list):
            if len(value) != 3:
                self.fail(path, TIME_EXPECTED, value)
            lmu = [self.number(x, f"{path}[{c}]", TIME_EXPECTED, minimum=0.0) for c, x in enumerate(value)]
            if not lmu[0] <= lmu[1] <= lmu[2]:
                self.fail(path, TIME_EXPECTED, value)
            if lmu[2] >= MAX_TIME:
                self.fail(path, TIME_TOO_LARGE, value)
            return lmu[0], lmu[1], lmu[2]
        t = self.number(value, path, TIME_EXPECTED, minimum=0.0)
        if t >= MAX_TIME:
            self.fail(path, TIME_TOO_LARGE, value)
        return t, t, t

    def matrix(self, value: Any, path: str, n: int, w: int, usable) -> np.ndarray:
        """A (n + w) x n matrix of times; `usable(i, j)` says whether a null is an error there."""
        if not isinstance(value, list):
            self.fail(path, f"a list of {n + w} rows (targets, then sources)", value)
        if len(value) != n + w:  # before anything is allocated: a table may claim any size
            self.fail(path, f"{n + w} rows (n + w = {n} + {w}: targets, then sources)", f"{len(value)} rows", raw=True)
        out = np.full((n + w, n, 3), np.nan)
        for i, row in enumerate(value):
            with self.each():
                if not isinstance(row, list):
                    self.fail(f"{path}[{i}]", f"a row of {n} times (one per target)", row)
                if len(row) != n:
                    self.fail(f"{path}[{i}]", f"{n} entries (one per target)", f"{len(row)} entries", raw=True)
                for j, cell in enumerate(row):
                    with self.each():
                        if cell is None:
                            if usable(i, j):
                                self.fail(f"{path}[{i}][{j}]", TIME_EXPECTED + " (a route can use this entry)", cell)
                            continue
                        out[i, j] = self.time(cell, f"{path}[{i}][{j}]")
        return out


def _build(data: Any, source: str) -> Problem:
    c = _Checker(source)
    try:
        problem = _checked(c, data, source)
    except _Skip:  # a problem that leaves nothing else to check (the table's shape)
        problem = None
    c.finish()
    assert problem is not None
    return problem


def _checked(c: _Checker, data: Any, source: str) -> Problem:
    if not isinstance(data, dict):
        c.fail("", "a JSON object (the flight-time table)", data)
    for key in data:
        with c.each():
            if key not in TOP_KEYS:
                c.fail(str(key), "no such key (allowed: " + ", ".join(TOP_KEYS) + ")", f"unknown key {key!r}", raw=True)
    size: dict[str, int] = {}
    for key in ("targets", "vehicles"):
        with c.each():
            if key not in data:
                c.fail(key, "an integer >= 1 (required)", "nothing", raw=True)
            size[key] = int(c.number(data[key], key, "an integer >= 1", minimum=1, integer=True))
    if len(size) < 2:
        raise _Skip
    n, w = size["targets"], size["vehicles"]
    sep = weight = 0.0
    with c.each():
        sep = c.number(data.get("separation", 0.0), "separation", "a number >= 0", minimum=0.0)
    with c.each():
        weight = c.number(data.get("task_weight", 0.0), "task_weight", "a number >= 0", minimum=0.0)

    endurance: tuple[float, ...] = (math.inf,) * w
    with c.each():
        endurance_raw = data.get("endurance")
        if endurance_raw is None and "endurance" in data:
            c.fail("endurance", f"a number >= 0 or a list of {w} numbers >= 0", None)
        if isinstance(endurance_raw, list):
            if len(endurance_raw) != w:
                c.fail("endurance", f"a list of {w} numbers (one per vehicle)", f"{len(endurance_raw)} numbers", raw=True)
            endurance = tuple(c.number(e, f"endurance[{v}]", "a number >= 0", minimum=0.0) for v, e in enumerate(endurance_raw))
        elif endurance_raw is not None:
            e = c.number(endurance_raw, "endurance", f"a number >= 0 or a list of {w} numbers >= 0", minimum=0.0)
            endurance = (e,) * w
    # Endurances beyond any representable mission (to_table writes 1e300 for unlimited) are unlimited.
    endurance = tuple(math.inf if e >= 1e300 else e for e in endurance)

    has_ft, has_bv = "flight_time" in data, "by_vehicle" in data
    if has_ft == has_bv:
        c.fail("", "exactly one of flight_time or by_vehicle", "both" if has_ft else "neither", raw=True)
    matrices: dict[tuple[int, Task], np.ndarray] = {}
    if has_ft:
        m = c.matrix(data["flight_time"], "flight_time", n, w, lambda i, j: True)
        matrices = {(v, k): m for v in range(w) for k in Task}
    else:
        bv = data["by_vehicle"]
        if not isinstance(bv, list):
            c.fail("by_vehicle", f"a list of {w} objects (one per vehicle)", bv)
        if len(bv) != w:
            c.fail("by_vehicle", f"{w} objects (one per vehicle)", f"{len(bv)} objects", raw=True)
        for v, entry in enumerate(bv):
            path = f"by_vehicle[{v}]"
            with c.each():
                if not isinstance(entry, dict):
                    c.fail(path, "an object with classify, attack and verify matrices", entry)
                for key in entry:
                    with c.each():
                        if key not in TASK_LABELS:
                            c.fail(f"{path}.{key}", "no such key (allowed: classify, attack, verify)",
                                   f"unknown key {key!r}", raw=True)
                for k in Task:
                    with c.each():
                        if k.label not in entry:
                            c.fail(f"{path}.{k.label}", f"a {n + w} x {n} matrix of times (required)", "nothing", raw=True)

                        def usable(i: int, j: int, k: Task = k, v: int = v) -> bool:
                            if i < n:
                                return i != j or k == Task.ATTACK
                            return i - n == v

                        matrices[v, k] = c.matrix(entry[k.label], f"{path}.{k.label}", n, w, usable)

    done: tuple[DoneTask, ...] = ()
    with c.each():
        done = _done(c, data.get("done", []), "done" in data, n, w)
    clock = data.get("clock_s")
    with c.each():
        if "clock_s" in data:
            clock = c.number(clock, "clock_s", "a number (mission time of this table's time 0)")
    meta = data.get("meta")
    with c.each():
        if "meta" in data and not isinstance(meta, dict):
            c.fail("meta", "an object", meta)
    if c.problems:
        raise _Skip
    # allocated once every matrix has been checked to have its n + w rows of n entries
    times = np.full((w, 3, n + w, n, 3), np.nan)
    for (v, k), m in matrices.items():
        times[v, k] = m
    # Entries no route can use are NaN, whatever the table said (they are ignored).
    for j in range(n):
        times[:, Task.CLASSIFY, j, j] = np.nan
        times[:, Task.VERIFY, j, j] = np.nan
    for v in range(w):
        for u in range(w):
            if u != v:
                times[v, :, n + u] = np.nan
    times.setflags(write=False)
    return Problem(n_targets=n, n_vehicles=w, separation=sep, task_weight=weight, endurance=endurance, times=times,
                   done=done, clock_s=clock, meta=meta, source=source)


def _done(c: _Checker, raw: Any, present: bool, n: int, w: int) -> tuple[DoneTask, ...]:
    if present and not isinstance(raw, list):
        c.fail("done", "a list of done tasks", raw)
    out: list[DoneTask] = []
    seen: dict[tuple[int, Task], int] = {}
    for q, entry in enumerate(raw):
        path = f"done[{q}]"
        if not isinstance(entry, dict):
            c.fail(path, "an object {target, task, vehicle, time}", entry)
        for key in entry:
            if key not in ("target", "task", "vehicle", "time"):
                c.fail(f"{path}.{key}", "no such key (allowed: target, task, vehicle, time)", f"unknown key {key!r}",
                       raw=True)
        for key in ("target", "task", "time"):
            if key not in entry:
                c.fail(f"{path}.{key}", "a value (required)", "nothing", raw=True)
        target = int(c.number(entry["target"], f"{path}.target", f"a target number 1..{n}", minimum=1, maximum=n,
                              integer=True))
        if entry["task"] not in TASK_LABELS:
            c.fail(f"{path}.task", "one of classify, attack, verify", entry["task"])
        task = Task.from_label(entry["task"])
        vehicle_raw = entry.get("vehicle")
        vehicle = None
        if vehicle_raw is not None:
            vehicle = int(c.number(vehicle_raw, f"{path}.vehicle", f"a vehicle number 1..{w} or null", minimum=1,
                                   maximum=w, integer=True)) - 1
        time = c.number(entry["time"], f"{path}.time", "a time <= 0 (done tasks happened before now)", maximum=0.0)
        key = (target - 1, task)
        if key in seen:
            c.fail(path, "each task done at most once", f"{task.label} of target {target} also in done[{seen[key]}]",
                   raw=True)
        seen[key] = q
        out.append(DoneTask(target - 1, task, vehicle, time))
    for (j, task), q in seen.items():
        for earlier in Task:
            if earlier < task and (j, earlier) not in seen:
                c.fail(f"done[{q}]", f"{earlier.label} of target {j + 1} done before its {task.label}",
                       f"{task.label} done without {earlier.label}", raw=True)
    return tuple(sorted(out, key=lambda d: (d.target, d.task)))


_SCHEMA: dict | None = None


def _schema_check(data: dict, source: str) -> None:
    """The vendored JSON Schema as a safety net behind the checks above (which give the better messages)."""
    global _SCHEMA
    import jsonschema

    if _SCHEMA is None:
        _SCHEMA = json.loads(resources.files("planner").joinpath("table.schema.json").read_text(encoding="utf-8"))
    validator = jsonschema.Draft202012Validator(_SCHEMA)
    error = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if error is not None:
        path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path).lstrip(".")
        raise TableError(f"{source}: {path or '(top level)'}: expected what the table schema allows "
                         f"({error.validator}), found {_found(error.instance)}: {error.message}")
