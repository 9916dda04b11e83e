"""Bad input to every `avops` command, run in-process through mission.cli.main: exit 2, never 3, a message naming
the file or the flag and the field (every problem of the input at once), and nothing left behind.

Hand-written cases cover every command and flag (ids starting `issue14-` are the ones issue 14 listed); hypothesis
generates damaged scenarios, tables, WPL and .plan mission files, avops mission JSON and MCAP messages. No case
flies, and the only solve is one of a 1-target table (an output that is a directory is refused after it).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.cli import main

# --------------------------------------------------------------------------------------------- harness


@dataclass(frozen=True)
class Outcome:
    code: int
    stdout: str
    stderr: str


def avops(args: list[Any], cwd: Path) -> Outcome:
    """`avops ARGS` in this process with `cwd` as the working directory (signal handlers restored after)."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    here = os.getcwd()
    out, err = io.StringIO(), io.StringIO()
    code = 0
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main([str(a) for a in args])
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        os.chdir(here)
        for s, h in handlers.items():
            signal.signal(s, h)
    return Outcome(code, out.getvalue(), err.getvalue())


def tree(root: Path) -> set[tuple[str, int]]:
    """Every path under `root` with its size (directories 0)."""
    return {(str(p.relative_to(root)), 0 if p.is_dir() else p.stat().st_size) for p in root.rglob("*")}


def refused(root: Path, args: list[Any], *names: str) -> Outcome:
    """Run `avops ARGS` in root/work: exit 2, no traceback, every one of `names` in stderr, nothing written under root."""
    work = root / "work"
    work.mkdir(exist_ok=True)
    before = tree(root)
    r = avops(args, work)
    assert r.code == 2, (args, r.code, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr[-2000:]
    for name in names:
        assert name in r.stderr, (name, r.stderr[-2000:])
    assert tree(root) == before, sorted(tree(root) ^ before)
    return r


# --------------------------------------------------------------------------------------------- inputs


def scenario_dict() -> dict[str, Any]:
    """A small valid scenario: two c172p airborne at 600 m, one target, model flight times, one sample."""
    return {
        "name": "hb",
        "planner": {"separation_s": 5.0, "time_limit_s": 10.0},
        "environment": {"wind_speed_m_s": 3.0, "wind_from_deg": 250.0, "samples": 1, "method": "model"},
        "tasks": {"classify_agl_m": 200.0, "attack_agl_m": 30.0, "verify_agl_m": 200.0},
        "vehicles": [
            {"name": "uav1", "aircraft": "c172p", "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 600.0}, "heading_deg": 70.0},
            {"name": "uav2", "aircraft": "c172p", "position": {"lat_deg": 46.97, "lon_deg": 7.98, "alt_m": 600.0}, "heading_deg": 20.0},
        ],
        "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 450.0}}],
    }


def _toml_value(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return repr(x) if math.isfinite(x) else ("nan" if math.isnan(x) else ("inf" if x > 0 else "-inf"))
    if isinstance(x, str):
        # TOML has no surrogate-pair escapes; DEL (which JSON leaves bare) must be escaped in TOML
        return json.dumps(x, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(x, list):
        return "[" + ", ".join(_toml_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in x.items()) + "}"
    raise TypeError(type(x))


def toml_text(doc: dict[str, Any]) -> str:
    """TOML of a scenario-shaped document: scalars, then [tables], then [[arrays of tables]]."""
    def is_tables(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(i, dict) for i in v)

    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and not is_tables(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += [f"[{json.dumps(k)}]"] + [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in doc.items():
        if is_tables(v):
            for item in v:
                lines += [f"[[{json.dumps(k)}]]"] + [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def table_dict() -> dict[str, Any]:
    """A valid flight-time table: 1 target, 2 vehicles, one shared matrix (n + w = 3 rows)."""
    return {"targets": 1, "vehicles": 2, "separation": 5.0, "task_weight": 0.1, "flight_time": [[30.0], [100.0], [120.0]]}


HOME = dict(seq=0, frame=5, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
            x=470000000, y=80000000, z=450.0, mission_type=0)


def mission_items(n: int = 2) -> list[dict[str, Any]]:
    """An ArduPilot mission: home and n - 1 waypoints (MISSION_ITEM_INT fields)."""
    return [HOME] + [dict(HOME, seq=k, frame=6, z=200.0, x=470000000 + 1000 * k) for k in range(1, n)]


def wpl_text(items: list[dict[str, Any]]) -> str:
    from mission.items import MissionItem
    from mission.qgc import write_wpl

    return write_wpl([MissionItem(**it) for it in items])


def mission_json(vehicles: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    return {"format": "avops-mission", "version": 1, "flavor": "ardupilot", "vehicles": vehicles}


def write(path: Path, content: str | bytes | dict[str, Any] | list[Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    else:
        path.write_text(json.dumps(content), encoding="utf-8")
    return path


def set_at(doc: Any, path: str, value: Any) -> Any:
    """`doc` with the field at a dotted path (`vehicles.0.position.alt_m`) set to `value` (in place)."""
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    node = doc
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return doc


def json_path(path: str) -> str:
    """`vehicles.0.position.alt_m` as the messages write it: `vehicles[0].position.alt_m`."""
    out = ""
    for k in path.split("."):
        out += f"[{k}]" if k.isdigit() else (f".{k}" if out else k)
    return out


def mcap_log(path: Path, messages: dict[str, list[bytes]]) -> Path:
    """An MCAP file that looks like avops' (header library `avops`) with raw JSON messages on the given topics."""
    from mcap.writer import Writer

    from logs import topics

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="avops test")
        for k, (topic, datas) in enumerate(messages.items()):
            name = topics.schema_name_for(topic)
            schema = w.register_schema(name, topics.SCHEMA_ENCODING, topics.schema_bytes(name))
            channel = w.register_channel(topic, "json", schema)
            for i, data in enumerate(datas):
                w.add_message(channel, 1_797_000_000_000_000_000 + 1_000_000 * i, data, 1_797_000_000_000_000_000 + 1_000_000 * i)
        w.finish()
    return path


def synthetic_log(path: Path) -> Path:
    """A short synthetic run (plan, tasks, fixes) recorded by the real Recorder, in several chunks."""
    from logs.recorder import Recorder
    from logs.synthetic import make_run

    run = make_run(3, 2, mavlink=False, rate_hz=1.0)
    with Recorder(path, run.start_unix_s, flush_interval_s=0.01) as rec:
        run.replay(rec)
    return path


# --------------------------------------------------------------------------------------------- fixtures

@pytest.fixture()
def root(tmp_path: Path) -> Path:
    (tmp_path / "in").mkdir()
    return tmp_path


def good_scenario(root: Path, **changes: Any) -> Path:
    doc = scenario_dict()
    for path, value in changes.items():
        set_at(doc, path.replace("__", "."), value)
    return write(root / "in" / "s.toml", toml_text(doc))


# --------------------------------------------------------------------------------------------- scenarios

# (id, dotted path -> bad value, the field paths the message must name); each is given to `avops times S --out`
SCENARIO_CASES: list[tuple[str, dict[str, Any], list[str]]] = [
    ("issue14-scenario-name-absolute", {"name": "/tmp/y"}, ["name"]),
    ("issue14-scenario-name-up", {"name": "../y"}, ["name"]),
    ("issue14-vehicle-name-absolute", {"vehicles.0.name": "/tmp/x"}, ["vehicles[0].name"]),
    ("issue14-vehicle-name-up", {"vehicles.0.name": "../../x"}, ["vehicles[0].name"]),
    ("issue14-vehicle-name-slash", {"vehicles.1.name": "uav1/fix"}, ["vehicles[1].name"]),
    ("issue14-target-name-dot", {"targets.0.name": ".hidden"}, ["targets[0].name"]),
    ("issue14-target-name-space", {"targets.0.name": "t 1"}, ["targets[0].name"]),
    ("issue14-alt-400", {"targets.0.position.alt_m": -400.0}, ["targets[0].position.alt_m"]),
    ("issue14-vehicle-alt-400", {"vehicles.0.position.alt_m": -400.0}, ["vehicles[0].position.alt_m"]),
    ("issue14-vehicle-alt-not-airborne", {"vehicles.1.position.alt_m": 5.0}, ["vehicles[1].position.alt_m", "airborne"]),
    ("issue14-wind-type-and-aircraft-typo", {"environment.wind_speed_m_s": "5", "vehicles.1.aircraft": "c172"},
     ["environment.wind_speed_m_s", "vehicles[1].aircraft", "did you mean 'c172p'"]),
    ("issue14-duplicates-and-wind-at-once", {"vehicles.1.name": "uav1", "environment.turbulence": "heavy"},
     ["vehicles[1].name", "environment.turbulence"]),
    ("issue14-one-autopilot-two-vehicles", {"vehicles.0.autopilot": "tcp:localhost:5760", "vehicles.1.autopilot": "tcp:127.0.0.1:5760"},
     ["vehicles[1].autopilot", "one vehicle per autopilot"]),
    ("issue14-every-cross-check-at-once", {"vehicles.1.name": "uav1", "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 450.0}}] * 2,
                                           "events": [{"time_s": 5.0, "kind": "lose_vehicle", "vehicle": "uav9"}]},
     ["vehicles[1].name", "targets[1].name", "events[0].vehicle"]),
    ("name-empty", {"name": ""}, ["name"]),
    ("name-too-long", {"name": "a" * 65}, ["name"]),
    ("name-not-a-string", {"name": 5}, ["name"]),
    ("lat-out-of-range", {"vehicles.0.position.lat_deg": 97.0}, ["vehicles[0].position.lat_deg"]),
    ("lon-out-of-range", {"targets.0.position.lon_deg": -181.0}, ["targets[0].position.lon_deg"]),
    ("alt-too-high", {"targets.0.position.alt_m": 20001.0}, ["targets[0].position.alt_m"]),
    ("alt-nan", {"targets.0.position.alt_m": math.nan}, ["targets[0].position.alt_m"]),
    ("alt-inf", {"vehicles.0.position.alt_m": math.inf}, ["vehicles[0].position.alt_m"]),
    ("heading-out-of-range", {"vehicles.0.heading_deg": 400.0}, ["vehicles[0].heading_deg"]),
    ("endurance-zero", {"vehicles.1.endurance_s": 0.0}, ["vehicles[1].endurance_s"]),
    ("autopilot-malformed", {"vehicles.0.autopilot": "serial:/dev/ttyS0"}, ["vehicles[0].autopilot"]),
    ("aircraft-unknown", {"vehicles.0.aircraft": "f16"}, ["vehicles[0].aircraft"]),
    ("aircraft-empty", {"vehicles.0.aircraft": ""}, ["vehicles[0].aircraft"]),
    ("objective-unknown", {"planner.objective": "fastest"}, ["planner.objective"]),
    ("solver-unknown", {"planner.solver": "cplex"}, ["planner.solver"]),
    ("separation-negative", {"planner.separation_s": -1.0}, ["planner.separation_s"]),
    ("time-limit-zero", {"planner.time_limit_s": 0.0}, ["planner.time_limit_s"]),
    ("alpha-1.5", {"planner.alpha": 1.5}, ["planner.alpha"]),
    ("fuzzy-unknown", {"planner.fuzzy": "fuzzy"}, ["planner.fuzzy"]),
    ("wind-too-strong", {"environment.wind_speed_m_s": 26.0}, ["environment.wind_speed_m_s"]),
    ("wind-from-negative", {"environment.wind_from_deg": -1.0}, ["environment.wind_from_deg"]),
    ("samples-zero", {"environment.samples": 0}, ["environment.samples"]),
    ("samples-float", {"environment.samples": 2.5}, ["environment.samples"]),
    ("seed-negative", {"environment.seed": -1}, ["environment.seed"]),
    ("method-unknown", {"environment.method": "guess"}, ["environment.method"]),
    ("classify-height-zero", {"tasks.classify_agl_m": 0.0}, ["tasks.classify_agl_m"]),
    ("step-negative", {"tasks.altitude_step_m": -5.0}, ["tasks.altitude_step_m"]),
    ("sink-bad", {"tasks.sink": {"lat_deg": 100.0, "lon_deg": 8.0, "alt_m": 500.0}}, ["tasks.sink.lat_deg"]),
    ("run-speedup-zero", {"run": {"speedup": 0.0}}, ["run.speedup"]),
    ("unknown-top-key", {"colour": "red"}, ["colour"]),
    ("unknown-vehicle-key", {"vehicles.0.colour": "red"}, ["vehicles[0].colour"]),
    ("vehicles-empty", {"vehicles": []}, ["vehicles"]),
    ("targets-not-a-list", {"targets": "all"}, ["targets"]),
    ("event-kind-unknown", {"events": [{"time_s": 1.0, "kind": "explode"}]}, ["events[0]"]),
    ("event-time-negative", {"events": [{"time_s": -1.0, "kind": "lose_vehicle", "vehicle": "uav1"}]}, ["events[0].time_s"]),
    ("new-target-bad-name", {"events": [{"time_s": 1.0, "kind": "new_target", "target": {"name": "a/b", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 0.0}}}]},
     ["events[0].target.name"]),
    ("new-target-duplicate", {"events": [{"time_s": 1.0, "kind": "new_target", "target": {"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 0.0}}}]},
     ["events[0].target.name"]),
]


@pytest.mark.parametrize("case", SCENARIO_CASES, ids=[c[0] for c in SCENARIO_CASES])
def test_bad_scenario_to_times(root: Path, case: tuple[str, dict[str, Any], list[str]]) -> None:
    """`avops times S --out T`: exit 2 naming the file and every bad field; no table written."""
    _, changes, fields = case
    doc = scenario_dict()
    for path, value in changes.items():
        set_at(doc, path, value)
    s = write(root / "in" / "s.toml", toml_text(doc))
    refused(root, ["times", s, "--out", root / "out" / "t.json"], f"{s}: ", *fields)


RAW_SCENARIOS: list[tuple[str, bytes, str]] = [
    ("issue14-deeply-nested-toml", b'name = "x"\nz = ' + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
    ("issue14-5000-digit-integer-toml", b'name = "x"\nz = ' + b"9" * 5000 + b"\n", "cannot be read"),
    ("binary", b"\x00\x01\x02\xff", "UTF-8"),
    ("latin-1", 'name = "caf\xe9"\n'.encode("latin-1"), "UTF-8"),
    ("utf-16", 'name = "x"\n'.encode("utf-16"), "UTF-8"),
    ("toml-syntax", b"name = \n", "expected valid TOML"),
    ("json-not-toml", b'{"name": "x"}', "expected valid TOML"),
    ("empty", b"", "name"),
]


@pytest.mark.parametrize("case", RAW_SCENARIOS, ids=[c[0] for c in RAW_SCENARIOS])
def test_unreadable_scenario(root: Path, case: tuple[str, bytes, str]) -> None:
    _, data, fragment = case
    s = write(root / "in" / "s.toml", data)
    refused(root, ["times", s, "--out", root / "out" / "t.json"], f"{s}: ", fragment)


def test_scenario_is_a_directory(root: Path) -> None:
    (root / "in" / "d.toml").mkdir()
    refused(root, ["times", root / "in" / "d.toml", "--out", root / "out" / "t.json"], "d.toml")


# every command that reads a scenario refuses a bad one before it writes or connects anything
def _scenario_commands(root: Path, s: Path) -> dict[str, list[Any]]:
    plan = write(root / "in" / "plan.json", {"status": "optimal", "tasks": [], "routes": []})
    return {
        "times": ["times", s, "--out", root / "out" / "t.json"],
        "run": ["run", s, "--out", root / "out" / "r.mcap"],
        "run-default-out": ["run", s],
        "batch": ["batch", s, "--runs", "2", "--out", root / "out" / "b"],
        "batch-default-out": ["batch", s, "--runs", "2"],
        "export": ["export", plan, "--scenario", s, "--out", root / "out" / "missions"],
        "dispatch": ["dispatch", plan, "--scenario", s, "--vehicle", "uav1=tcp:127.0.0.1:9"],
    }


SCENARIO_COMMANDS = ["times", "run", "run-default-out", "batch", "batch-default-out", "export", "dispatch"]
NAME_ESCAPES = [("issue14-scenario-absolute", {"name": "ABS/y"}, "name"),
                ("issue14-vehicle-absolute", {"vehicles.0.name": "ABS/x"}, "vehicles[0].name"),
                ("issue14-vehicle-up", {"vehicles.1.name": "../../x"}, "vehicles[1].name"),
                ("issue14-vehicle-alt-only-run-used-to-see", {"vehicles.1.position.alt_m": 5.0}, "vehicles[1].position.alt_m")]


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@pytest.mark.parametrize("case", NAME_ESCAPES, ids=[c[0] for c in NAME_ESCAPES])
def test_every_scenario_command_refuses_names_that_leave_their_folder(root: Path, command: str, case: tuple[str, dict[str, Any], str]) -> None:
    """A name like /tmp/y or ../../x (here inside the test's folder) is refused at load by every command that reads a
    scenario: nothing is written, neither in --out nor where the name points."""
    _, changes, field = case
    doc = scenario_dict()
    for path, value in changes.items():
        set_at(doc, path, value.replace("ABS", str(root / "elsewhere")) if isinstance(value, str) else value)
    s = write(root / "in" / "s.toml", toml_text(doc))
    refused(root, _scenario_commands(root, s)[command], f"{s}: ", field)


# --------------------------------------------------------------------------------------------- tables

RAW_TABLES: list[tuple[str, bytes, list[str]]] = [
    ("issue14-binary", b"\x00\x9c\xffrandom", ["binary"]),
    ("issue14-latin-1", '{"targets": 1, "meta": {"by": "Jos\xe9"}}'.encode("latin-1"), ["not UTF-8", "Latin-1"]),
    ("issue14-utf-16", json.dumps(table_dict()).encode("utf-16"), ["UTF-16"]),
    ("issue14-5000-digit-integer", b'{"targets": ' + b"9" * 5000 + b"}", ["cannot be read"]),
    ("issue14-deep-nesting", b"[" * 100000 + b"]" * 100000, ["nested too deeply"]),
    ("issue14-targets-1e9", json.dumps(dict(table_dict(), targets=1e9)).encode(), ["flight_time", "1000000002 rows"]),
    ("issue14-times-1e12", json.dumps(dict(table_dict(), flight_time=[[30.0], [1e12], [120.0]])).encode(), ["flight_time[1][0]", "below 1e12"]),
    ("issue14-triangle-1e15", json.dumps(dict(table_dict(), flight_time=[[30.0], [100.0], [[1.0, 2.0, 1e15]]])).encode(), ["flight_time[2][0]"]),
    ("issue14-scenario-toml-given", toml_text(scenario_dict()).encode(), ["looks like a scenario", "avops times"]),
    ("issue14-every-problem-at-once", json.dumps({"targets": 1, "vehicles": 2, "separation": -1, "task_weight": "x", "extra": 1,
                                                 "flight_time": [[-1], [None], ["a"]]}).encode(),
     ["separation", "task_weight", "extra", "flight_time[0][0]", "flight_time[1][0]", "flight_time[2][0]"]),
    ("null", b"null", ["JSON object"]),
    ("list", b"[1, 2]", ["JSON object"]),
    ("invalid-json", b'{"targets": 1,', ["invalid JSON"]),
    ("empty", b"", ["invalid JSON"]),
    ("nan", json.dumps(dict(table_dict(), separation=math.nan)).encode(), ["separation", "NaN"]),
    ("targets-zero", json.dumps(dict(table_dict(), targets=0)).encode(), ["targets"]),
    ("targets-string", json.dumps(dict(table_dict(), targets="1")).encode(), ["targets"]),
    ("vehicles-missing", json.dumps({k: v for k, v in table_dict().items() if k != "vehicles"}).encode(), ["vehicles"]),
    ("both-matrices", json.dumps(dict(table_dict(), by_vehicle=[])).encode(), ["exactly one of flight_time or by_vehicle"]),
    ("rows-short", json.dumps(dict(table_dict(), flight_time=[[1.0]])).encode(), ["flight_time", "3 rows"]),
    ("row-long", json.dumps(dict(table_dict(), flight_time=[[1.0, 2.0], [1.0], [1.0]])).encode(), ["flight_time[0]"]),
    ("triangle-unordered", json.dumps(dict(table_dict(), flight_time=[[[3.0, 2.0, 1.0]], [1.0], [1.0]])).encode(), ["flight_time[0][0]"]),
    ("endurance-negative", json.dumps(dict(table_dict(), endurance=-5)).encode(), ["endurance"]),
    ("endurance-list-short", json.dumps(dict(table_dict(), endurance=[100.0])).encode(), ["endurance"]),
    ("done-bad", json.dumps(dict(table_dict(), done=[{"target": 5, "task": "attack", "time": 1.0}])).encode(), ["done[0].target"]),
    ("by-vehicle-key", json.dumps({"targets": 1, "vehicles": 2, "by_vehicle": [{"classify": [], "land": []}, {}]}).encode(),
     ["by_vehicle[0].land", "by_vehicle[0].classify", "by_vehicle[1].classify"]),
    ("meta-not-object", json.dumps(dict(table_dict(), meta=[])).encode(), ["meta"]),
    ("clock-string", json.dumps(dict(table_dict(), clock_s="now")).encode(), ["clock_s"]),
]


@pytest.mark.parametrize("case", RAW_TABLES, ids=[c[0] for c in RAW_TABLES])
def test_bad_table_to_plan(root: Path, case: tuple[str, bytes, list[str]]) -> None:
    """`avops plan T --out P`: exit 2 naming the table and every bad field; no plan written."""
    _, data, fragments = case
    t = write(root / "in" / "t.json", data)
    refused(root, ["plan", t, "--out", root / "out" / "p.json"], f"{t}: ", *fragments)


def test_plan_out_a_directory(root: Path) -> None:
    """`--out` a directory: exit 2 naming it, the directory left as it was (after a trivial solve)."""
    t = write(root / "in" / "t.json", table_dict())
    (root / "out").mkdir()
    refused(root, ["plan", t, "--out", root / "out"], str(root / "out"))


def test_table_is_a_directory(root: Path) -> None:
    (root / "in" / "t.json").mkdir()
    refused(root, ["plan", root / "in" / "t.json"], "t.json")


def test_missing_table(root: Path) -> None:
    refused(root, ["plan", root / "in" / "nope.json"], "nope.json")


# --------------------------------------------------------------------------------------------- flags


def _flag_cases(root: Path) -> dict[str, tuple[list[Any], list[str]]]:
    s = good_scenario(root)
    t = write(root / "in" / "t.json", table_dict())
    m = write(root / "in" / "m.json", mission_json({"uav1": mission_items(), "uav2": mission_items()}))
    out = root / "out"
    return {
        # plan
        "issue14-plan-alpha-1.5": (["plan", t, "--alpha", "1.5"], ["--alpha"]),
        "plan-alpha-negative": (["plan", t, "--alpha", "-0.1"], ["--alpha"]),
        "plan-alpha-nan": (["plan", t, "--alpha", "nan"], ["--alpha"]),
        "plan-alpha-word": (["plan", t, "--alpha", "half"], ["--alpha"]),
        "plan-alpha-and-sweep": (["plan", t, "--alpha", "0.5", "--alpha-sweep", "0,1"], ["--alpha"]),
        "plan-alpha-with-expected": (["plan", t, "--fuzzy", "expected", "--alpha", "0.5"], ["--fuzzy"]),
        "plan-sweep-out-of-range": (["plan", t, "--alpha-sweep", "0,2"], ["--alpha-sweep"]),
        "plan-sweep-words": (["plan", t, "--alpha-sweep", "a,b"], ["--alpha-sweep"]),
        "plan-time-limit-negative": (["plan", t, "--time-limit", "-1"], ["--time-limit"]),
        "plan-time-limit-zero": (["plan", t, "--time-limit", "0"], ["--time-limit"]),
        "plan-time-limit-nan": (["plan", t, "--time-limit", "nan"], ["--time-limit"]),
        "plan-time-limit-inf": (["plan", t, "--time-limit", "inf"], ["--time-limit"]),
        "plan-formulation": (["plan", t, "--formulation", "quantum"], ["--formulation"]),
        "plan-objective": (["plan", t, "--objective", "cheapest"], ["--objective"]),
        "plan-solver": (["plan", t, "--solver", "cplex"], ["--solver"]),
        "plan-fuzzy": (["plan", t, "--fuzzy", "maybe"], ["--fuzzy"]),
        "plan-unknown-flag": (["plan", t, "--fast"], ["--fast"]),
        "plan-no-table": (["plan"], ["TABLE"]),
        # run
        "issue14-run-speedup-0": (["run", s, "--speedup", "0"], ["--speedup"]),
        "issue14-run-speedup-1e9": (["run", s, "--speedup", "1e9"], ["--speedup"]),
        "issue14-run-speedup-nan": (["run", s, "--speedup", "nan"], ["--speedup"]),
        "run-speedup-negative": (["run", s, "--speedup", "-2"], ["--speedup"]),
        "run-speedup-inf": (["run", s, "--speedup", "inf"], ["--speedup"]),
        "issue14-run-mavlink-out-malformed": (["run", s, "--mavlink-out", "garbage"], ["--mavlink-out"]),
        "run-mavlink-out-tcp": (["run", s, "--mavlink-out", "tcp:127.0.0.1:14550"], ["--mavlink-out"]),
        "run-mavlink-out-port-0": (["run", s, "--mavlink-out", "udp:127.0.0.1:0"], ["--mavlink-out"]),
        "run-mavlink-out-port-big": (["run", s, "--mavlink-out", "udp:127.0.0.1:99999"], ["--mavlink-out"]),
        "run-mavlink-out-no-host": (["run", s, "--mavlink-out", "udp::14550"], ["--mavlink-out"]),
        "run-seed-negative": (["run", s, "--seed", "-1"], ["--seed"]),
        "run-solver": (["run", s, "--solver", "cplex"], ["--solver"]),
        "run-method": (["run", s, "--method", "guess"], ["--method"]),
        "run-on-abort": (["run", s, "--on-abort", "land"], ["--on-abort"]),
        "run-live-port": (["run", s, "--live-port", "70000"], ["--live-port"]),
        "run-speedup-word": (["run", s, "--speedup", "fast"], ["--speedup"]),
        "run-missing-scenario": (["run", root / "in" / "nope.toml"], ["nope.toml"]),
        # batch
        "issue14-batch-workers-0": (["batch", s, "--runs", "2", "--workers", "0", "--out", out / "b"], ["--workers"]),
        "issue14-batch-speedup-0": (["batch", s, "--runs", "2", "--speedup", "0", "--out", out / "b"], ["--speedup"]),
        "batch-runs-0": (["batch", s, "--runs", "0", "--out", out / "b"], ["--runs"]),
        "batch-runs-negative": (["batch", s, "--runs", "-3", "--out", out / "b"], ["--runs"]),
        "batch-runs-missing": (["batch", s, "--out", out / "b"], ["--runs"]),
        "batch-timeout-negative": (["batch", s, "--runs", "2", "--timeout-s", "-5", "--out", out / "b"], ["--timeout-s"]),
        "batch-timeout-nan": (["batch", s, "--runs", "2", "--timeout-s", "nan", "--out", out / "b"], ["--timeout-s"]),
        "batch-retries-negative": (["batch", s, "--runs", "2", "--retries", "-1", "--out", out / "b"], ["--retries"]),
        "batch-seed-negative": (["batch", s, "--runs", "2", "--seed", "-1", "--out", out / "b"], ["--seed"]),
        "batch-speedup-1e9": (["batch", s, "--runs", "2", "--speedup", "1e9", "--out", out / "b"], ["--speedup"]),
        "batch-vary": (["batch", s, "--runs", "2", "--vary", "weather", "--out", out / "b"], ["--vary"]),
        "batch-scheduler-and-workers": (["batch", s, "--runs", "2", "--scheduler", "tls://127.0.0.1:1", "--workers", "2", "--out", out / "b"], ["--workers"]),
        "batch-no-scenario": (["batch", "--runs", "2", "--out", out / "b"], ["SCENARIO"]),
        # dispatch (a mission JSON: nothing is connected before these are refused)
        "issue14-dispatch-two-names-one-autopilot": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:5760", "--vehicle", "uav2=tcp:localhost:5760"],
                                                     ["--vehicle", "one vehicle per autopilot", "uav1 and uav2"]),
        "issue14-dispatch-timeout-negative": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1", "--vehicle", "uav2=tcp:127.0.0.1:2", "--timeout-s", "-5"], ["--timeout-s"]),
        "dispatch-timeout-nan": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1", "--timeout-s", "nan"], ["--timeout-s"]),
        "dispatch-timeout-zero": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1", "--timeout-s", "0"], ["--timeout-s"]),
        "dispatch-vehicle-malformed": (["dispatch", m, "--vehicle", "uav1"], ["--vehicle"]),
        "dispatch-vehicle-twice": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1", "--vehicle", "uav1=tcp:127.0.0.1:2"], ["--vehicle"]),
        "dispatch-vehicle-unknown": (["dispatch", m, "--vehicle", "uav9=tcp:127.0.0.1:1"], ["--vehicle", "uav9"]),
        "dispatch-no-address": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1"], ["uav2"]),
        "dispatch-on-ground": (["dispatch", m, "--on-ground", "maybe"], ["--on-ground"]),
        "dispatch-attack-end": (["dispatch", m, "--attack-end", "land"], ["--attack-end"]),
        "dispatch-signing-key": (["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:1", "--vehicle", "uav2=tcp:127.0.0.1:2", "--signing-key", "zz"], ["signing"]),
        "dispatch-plan-without-scenario": (["dispatch", t, "--vehicle", "uav1=tcp:127.0.0.1:1"], ["--scenario"]),
        "dispatch-frame": (["dispatch", m, "--frame", "agl"], ["--frame"]),
        # times
        "times-samples-0": (["times", s, "--out", out / "t.json", "--samples", "0"], ["--samples"]),
        "times-seed-negative": (["times", s, "--out", out / "t.json", "--seed", "-1"], ["--seed"]),
        "times-method": (["times", s, "--out", out / "t.json", "--method", "guess"], ["--method"]),
        "times-no-out": (["times", s], ["--out"]),
        "times-out-a-directory": (["times", s, "--out", root / "in"], [str(root / "in"), "directory"]),
        "issue14-import-out-a-directory": (["import", write(root / "in" / "uav1.waypoints", wpl_text(mission_items())), "--out", root / "in"],
                                           [str(root / "in"), "directory"]),
        "export-out-a-file": (["export", t, "--scenario", s, "--out", t], ["--out"]),
        "times-no-scenario": (["times", "--out", out / "t.json"], ["SCENARIO"]),
        # export
        "export-format": (["export", t, "--scenario", s, "--out", out / "x", "--format", "kml"], ["--format"]),
        "export-frame": (["export", t, "--scenario", s, "--out", out / "x", "--frame", "agl"], ["--frame"]),
        "export-takeoff": (["export", t, "--scenario", s, "--out", out / "x", "--takeoff-agl-m", "-10"], ["--takeoff-agl-m"]),
        "export-plan-binary": (["export", write(root / "in" / "b.json", b"\x00\xff"), "--scenario", s, "--out", out / "x"], ["b.json", "binary"]),
        "export-plan-latin-1": (["export", write(root / "in" / "l.json", '{"a": "\xe9"}'.encode("latin-1")), "--scenario", s, "--out", out / "x"], ["l.json", "UTF-8"]),
        "export-plan-deep": (["export", write(root / "in" / "d.json", b"[" * 100000 + b"]" * 100000), "--scenario", s, "--out", out / "x"], ["d.json", "deeply"]),
        "export-missing-out": (["export", t, "--scenario", s], ["--out"]),
        # vehicle (the configuration is checked before any aircraft or socket exists)
        "vehicle-alt-400": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "-400", "--heading-deg", "0", "--listen", "tcp:127.0.0.1:0"], ["--alt-m"]),
        "vehicle-lat": (["vehicle", "--lat-deg", "91", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0"], ["--lat-deg"]),
        "vehicle-speedup-0": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--speedup", "0"], ["--speedup"]),
        "vehicle-sysid": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--sysid", "300"], ["--sysid"]),
        "vehicle-loss": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--loss", "1.5"], ["--loss"]),
        "vehicle-heading-nan": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "nan"], ["--heading-deg"]),
        "vehicle-listen": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--listen", "serial:x"], ["--listen"]),
        "vehicle-listen-and-connect": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0",
                                        "--listen", "tcp:127.0.0.1:0", "--connect", "tcp:127.0.0.1:1"], ["--listen", "--connect"]),
        "vehicle-connect": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--connect", "serial:x"], ["--connect"]),
        "vehicle-telemetry": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--telemetry-hz", "0"], ["--telemetry-hz"]),
        "vehicle-fdm-rate": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--fdm-rate-hz", "5"], ["--fdm-rate-hz"]),
        "vehicle-wind": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--wind-speed-m-s", "99"], ["--wind-speed-m-s"]),
        "vehicle-airspeed": (["vehicle", "--lat-deg", "47", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0", "--airspeed-m-s", "1"], ["--airspeed-m-s"]),
        "vehicle-missing-lat": (["vehicle", "--lon-deg", "8", "--alt-m", "600", "--heading-deg", "0"], ["--lat-deg"]),
        # aircraft, unknown commands
        "aircraft-unknown": (["aircraft", "f16"], ["f16"]),
        "unknown-command": (["fly"], ["fly"]),
    }


with tempfile.TemporaryDirectory() as _tmp:
    FLAG_IDS = sorted(_flag_cases(Path(_tmp)))


@pytest.mark.parametrize("case", FLAG_IDS)
def test_bad_flag(root: Path, case: str) -> None:
    """Each flag out of range, malformed or contradicting another: exit 2 naming the flag, nothing written."""
    args, fragments = _flag_cases(root)[case]
    refused(root, args, *fragments)


# --------------------------------------------------------------------------------------------- mission files

def _wpl(items: list[dict[str, Any]]) -> str:
    return wpl_text(items)


IMPORT_CASES: list[tuple[str, Callable[[], str | bytes], list[str]]] = [
    ("issue14-import-frame-99", lambda: _wpl([HOME, dict(HOME, seq=1, frame=99)]), ["item 1: frame", "found 99"]),
    ("issue14-import-sequence-gap", lambda: _wpl([HOME, dict(HOME, seq=1, frame=6), dict(HOME, seq=3, frame=6)]), ["item 2: seq", "found 3"]),
    ("issue14-import-empty-wpl", lambda: "QGC WPL 110\n", ["at least one mission item"]),
    ("issue14-import-home-only", lambda: _wpl([HOME]), ["at least one mission item after home"]),
    ("issue14-import-empty-plan", lambda: json.dumps({"fileType": "Plan", "mission": {"items": [], "plannedHomePosition": [47.0, 8.0, 450.0]}}),
     ["at least one mission item"]),
    ("issue14-import-every-problem", lambda: _wpl([HOME, dict(HOME, seq=2, frame=99), dict(HOME, seq=5, frame=42)]),
     ["item 1: seq", "item 1: frame", "item 2: seq", "item 2: frame"]),
    ("plan-frame-99", lambda: json.dumps({"fileType": "Plan", "mission": {"plannedHomePosition": [47.0, 8.0, 450.0], "items": [
        {"type": "SimpleItem", "command": 16, "frame": 99, "params": [0, 0, 0, 0, 47.0, 8.0, 100.0], "autoContinue": True}]}}), ["frame", "found 99"]),
    ("wpl-bad-header", lambda: "QGC WPL 120\n", ["line 1"]),
    ("wpl-columns", lambda: "QGC WPL 110\n0\t0\t5\t16\n", ["line 2", "12 columns"]),
    ("wpl-not-numbers", lambda: "QGC WPL 110\n0\t0\t5\t16\ta\t0\t0\t0\t47\t8\t450\t1\n", ["line 2"]),
    ("wpl-lat-nan", lambda: "QGC WPL 110\n0\t0\t5\t16\t0\t0\t0\t0\tnan\t8\t450\t1\n", ["line 2", "column 9"]),
    ("binary", lambda: b"\x00\x01\xff", ["binary"]),
    ("latin-1", lambda: "QGC WPL 110\n# caf\xe9\n".encode("latin-1"), ["UTF-8"]),
    ("utf-16", lambda: "QGC WPL 110\n".encode("utf-16"), ["UTF-16"]),
    ("json-deep", lambda: "[" * 100000 + "]" * 100000, ["deeply"]),
    ("json-huge-int", lambda: '{"fileType": ' + "9" * 5000 + "}", ["cannot be read"]),
    ("plan-not-plan", lambda: json.dumps({"fileType": "Survey"}), ["fileType"]),
    ("plan-complex-item", lambda: json.dumps({"fileType": "Plan", "mission": {"plannedHomePosition": [47.0, 8.0, 450.0], "items": [{"type": "ComplexItem"}]}}),
     ["mission.items[0].type"]),
    ("plan-params-short", lambda: json.dumps({"fileType": "Plan", "mission": {"plannedHomePosition": [47.0, 8.0, 450.0], "items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0]}]}}), ["mission.items[0].params"]),
    ("neither", lambda: "hello", ["a QGC WPL 110 or QGroundControl .plan file", "invalid JSON"]),
]


@pytest.mark.parametrize("case", IMPORT_CASES, ids=[c[0] for c in IMPORT_CASES])
def test_bad_mission_file_to_import(root: Path, case: tuple[str, Callable[[], str | bytes], list[str]]) -> None:
    """`avops import F --out M`: exit 2 naming the file and what is wrong; no mission JSON written."""
    _, make, fragments = case
    f = write(root / "in" / "uav1.waypoints", make())
    refused(root, ["import", f, "--out", root / "out" / "m.json"], f"{f}: ", *fragments)


def test_import_reports_every_file_at_once(root: Path) -> None:
    a = write(root / "in" / "a.waypoints", "QGC WPL 110\n")
    b = write(root / "in" / "b.waypoints", _wpl([HOME, dict(HOME, seq=1, frame=99)]))
    refused(root, ["import", a, b, "--out", root / "out" / "m.json"], f"{a}: ", f"{b}: ")


@pytest.mark.parametrize("name", ["../x", "/tmp/x", ".x", "a b"])
def test_import_vehicle_names_are_identifiers(root: Path, name: str) -> None:
    f = write(root / "in" / "uav1.waypoints", _wpl(mission_items()))
    refused(root, ["import", f, "--vehicle", name, "--out", root / "out" / "m.json"], "--vehicle", repr(name))


def test_import_vehicle_count(root: Path) -> None:
    f = write(root / "in" / "uav1.waypoints", _wpl(mission_items()))
    refused(root, ["import", f, "--vehicle", "a", "--vehicle", "b", "--out", root / "out" / "m.json"], "--vehicle")


MISSION_JSON_CASES: list[tuple[str, Any, list[str]]] = [
    ("format", {"format": "qgc"}, ["--scenario"]),  # not a mission JSON: a plan, which needs its scenario
    ("version", dict(mission_json({}), version=2), ["version"]),
    ("flavor", dict(mission_json({}), flavor="inav"), ["flavor"]),
    ("vehicles-not-object", dict(mission_json({}), vehicles=[]), ["vehicles"]),
    ("vehicle-name", mission_json({"../x": mission_items()}), ["vehicles", "'../x'"]),
    ("items-not-list", mission_json({"uav1": {}}), ["vehicles.uav1"]),
    ("item-bad-field", mission_json({"uav1": [HOME, dict(HOME, seq=1, command="go")]}), ["vehicles.uav1[1]"]),
    ("seq-gap", mission_json({"uav1": [HOME, dict(HOME, seq=4, frame=6)]}), ["vehicles.uav1", "seq"]),
    ("frame-99", mission_json({"uav1": [HOME, dict(HOME, seq=1, frame=99)]}), ["vehicles.uav1", "frame"]),
    ("empty-mission", mission_json({"uav1": [HOME]}), ["vehicles.uav1", "at least one mission item"]),
]


@pytest.mark.parametrize("case", MISSION_JSON_CASES, ids=[c[0] for c in MISSION_JSON_CASES])
def test_bad_mission_json_to_dispatch(root: Path, case: tuple[str, Any, list[str]]) -> None:
    """`avops dispatch M`: a bad avops mission JSON is refused before any connection, naming the file and field."""
    _, doc, fragments = case
    m = write(root / "in" / "m.json", doc)
    refused(root, ["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:9"], f"{m}: ", *fragments)


# --------------------------------------------------------------------------------------------- logs

def _plan_message(**changes: Any) -> bytes:
    plan = {"time_s": 0.0, "revision": 0, "reason": "initial plan", "clock_s": 0.0, "vehicle_names": ["uav1", "uav2"],
            "target_names": ["t1"], "plan": {"status": "optimal", "tasks": [{"target": 1, "task": "classify", "vehicle": 1, "time": 10.0}],
                                             "routes": [{"vehicle": 1, "visits": [], "end": "sink"}]}}
    for path, value in changes.items():
        set_at(plan, path.replace("__", "."), value)
    return json.dumps(plan).encode()


LOG_MESSAGE_CASES: list[tuple[str, str, bytes, list[str]]] = [
    ("issue14-null-plan", "/plan", b"null", ["/plan", "null"]),
    ("issue14-null-task", "/tasks", b"null", ["/tasks", "null"]),
    ("issue14-plan-names-wrong-type", "/plan", _plan_message(vehicle_names=5), ["/plan", "vehicle_names"]),
    ("issue14-plan-task-time-string", "/plan", _plan_message(plan__tasks__0__time="soon"), ["/plan", "plan.tasks[0].time"]),
    ("issue14-task-event-time-null", "/tasks", json.dumps({"time_s": None, "event": "done", "target": "t1", "task": "attack", "vehicle": "uav1"}).encode(),
     ["/tasks", "time_s"]),
    ("task-event-kind", "/tasks", json.dumps({"time_s": 1.0, "event": "won", "target": "t1", "task": "attack", "vehicle": "uav1"}).encode(), ["/tasks", "event"]),
    ("plan-list", "/plan", b"[1, 2]", ["/plan", "list"]),
    ("table-string", "/table", json.dumps({"time_s": 0.0, "table": "big"}).encode(), ["/table", "table"]),
    ("fix-string", "/vehicles/uav1/fix", json.dumps({"latitude": "47", "longitude": 8.0, "altitude": 500.0}).encode(), ["/vehicles/uav1/fix"]),
    ("fix-missing", "/vehicles/uav1/fix", json.dumps({"latitude": 47.0}).encode(), ["/vehicles/uav1/fix"]),
    ("state-time-string", "/vehicles/uav1/state", json.dumps({"time_s": "late"}).encode(), ["/vehicles/uav1/state", "time_s"]),
    ("routes-not-geojson", "/routes", json.dumps({"timestamp": {"sec": 0, "nsec": 0}, "geojson": "[1]"}).encode(), ["/routes", "geojson"]),
    ("not-json", "/tasks", b"{not json", ["/tasks", "JSON"]),
]


@pytest.mark.parametrize("command", ["report", "plot"])
@pytest.mark.parametrize("case", LOG_MESSAGE_CASES, ids=[c[0] for c in LOG_MESSAGE_CASES])
def test_bad_message_in_a_log(root: Path, command: str, case: tuple[str, str, bytes, list[str]]) -> None:
    """A message of the wrong shape (null, wrong type) in an avops log: `logs report` and `logs plot` exit 2 naming
    the file, the topic and the field; plot writes no PNG."""
    _, topic, data, fragments = case
    messages = {"/plan": [_plan_message()]}
    messages.setdefault(topic, []).append(data)
    log = mcap_log(root / "in" / "run.mcap", messages)
    extra = ["--out", root / "out" / "plots"] if command == "plot" else []
    refused(root, ["logs", command, log, *extra], f"{log}: ", *fragments)


@pytest.fixture(scope="module")
def whole_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return synthetic_log(tmp_path_factory.mktemp("log") / "run.mcap").read_bytes()


def _first_chunk(data: bytes) -> int:
    return data.index(b"\x28\xb5\x2f\xfd")  # the first zstd frame: the first chunk's records


@pytest.mark.parametrize("cut", [1.0, 0.6], ids=["whole", "issue14-killed-run"])
@pytest.mark.parametrize("where", [0, 40, 400])
def test_damaged_first_chunk_is_no_silent_report(root: Path, whole_log: bytes, cut: float, where: int) -> None:
    """A log whose first chunk is damaged (whole, or also cut short as a killed run's): `logs report` exits 2 saying
    what was damaged or lost, never '0/0 tasks executed; precedence and separation held' with exit 0."""
    data = bytearray(whole_log[: int(len(whole_log) * cut)])
    data[_first_chunk(whole_log) + where] ^= 0xFF
    log = write(root / "in" / "run.mcap", bytes(data))
    r = refused(root, ["logs", "report", log], f"{log}: ")
    assert "0/0 tasks executed" not in r.stdout
    assert ("corrupt" in r.stderr) or ("no plan and no task" in r.stderr and "skipped" in r.stderr), r.stderr


def test_issue14_logs_export_out_a_directory(root: Path, whole_log: bytes) -> None:
    log = write(root / "in" / "run.mcap", whole_log)
    (root / "out").mkdir()
    refused(root, ["logs", "export", log, "--topic", "/tasks", "--out", root / "out"], str(root / "out"))


def test_logs_export_unknown_topic(root: Path, whole_log: bytes) -> None:
    log = write(root / "in" / "run.mcap", whole_log)
    refused(root, ["logs", "export", log, "--topic", "/nothing", "--out", root / "out" / "x.csv"], "/nothing")


@pytest.mark.parametrize("command", ["info", "report", "plot", "export"])
@pytest.mark.parametrize("kind", ["binary", "empty", "directory", "missing"])
def test_every_logs_command_refuses_a_file_that_is_no_log(root: Path, command: str, kind: str) -> None:
    path = root / "in" / "x.mcap"
    if kind == "binary":
        write(path, b"\x00\xffnot an mcap")
    elif kind == "empty":
        write(path, b"")
    elif kind == "directory":
        path.mkdir()
    extra = {"plot": ["--out", root / "out" / "p"], "export": ["--topic", "/plan", "--out", root / "out" / "x.csv"]}.get(command, [])
    refused(root, ["logs", command, path, *extra], "x.mcap")


# --------------------------------------------------------------------------------------------- generated (hypothesis)

HYPOTHESIS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
_finite = dict(allow_nan=False, allow_infinity=False)
_bad_names = st.sampled_from(["", ".x", "a/b", "../x", "a b", "x" * 65, "/abs", "tab\t", "é"]) | st.integers(-5, 5)
_not_number = st.text(max_size=3) | st.booleans() | st.lists(st.integers(), max_size=2)
SCENARIO_LEAVES: dict[str, st.SearchStrategy[Any]] = {
    "name": _bad_names,
    "planner.separation_s": st.floats(max_value=-1e-3, **_finite) | _not_number,
    "planner.solver": st.sampled_from(["cplex", "gurobi", ""]) | st.integers(),
    "planner.time_limit_s": st.floats(max_value=0.0, **_finite) | _not_number,
    "environment.wind_speed_m_s": st.floats(25.001, 1e9, **_finite) | st.floats(max_value=-1e-3, **_finite) | _not_number,
    "environment.wind_from_deg": st.floats(360.001, 1e9, **_finite) | _not_number,
    "environment.samples": st.integers(max_value=0) | st.integers(10001, 10**9) | st.floats(0.5, 9.5).filter(lambda x: not x.is_integer()),
    "environment.method": st.sampled_from(["guess", "MODEL", ""]),
    "tasks.classify_agl_m": st.floats(max_value=0.0, **_finite) | st.floats(5000.001, 1e9, **_finite),
    "tasks.altitude_step_m": st.floats(max_value=-1e-3, **_finite) | _not_number,
    "vehicles.0.name": _bad_names,
    "vehicles.1.aircraft": st.sampled_from(["c172", "cessna", "", "J3cub"]) | st.integers(),
    "vehicles.0.position.lat_deg": st.floats(90.001, 1e9, **_finite) | st.floats(max_value=-90.001, **_finite) | _not_number,
    "vehicles.1.position.alt_m": st.floats(-1e6, 19.99, **_finite) | st.floats(20000.001, 1e9, **_finite),
    "vehicles.0.heading_deg": st.floats(360.001, 1e9, **_finite) | _not_number,
    "vehicles.1.endurance_s": st.floats(max_value=0.0, **_finite) | _not_number,
    "targets.0.name": _bad_names,
    "targets.0.position.lon_deg": st.floats(180.001, 1e9, **_finite) | _not_number,
    "targets.0.position.alt_m": st.floats(-1e9, -100.001, **_finite) | st.just(math.nan) | st.just(math.inf),
}


@HYPOTHESIS
@given(st.dictionaries(st.sampled_from(sorted(SCENARIO_LEAVES)), st.none(), min_size=1, max_size=4).flatmap(
    lambda picked: st.fixed_dictionaries({k: SCENARIO_LEAVES[k] for k in picked})))
def test_generated_bad_scenarios(changes: dict[str, Any]) -> None:
    """1 to 4 fields of a valid scenario made wrong at once: `avops times` names every one of them."""
    doc = scenario_dict()
    for path, value in changes.items():
        set_at(doc, path, value)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        s = write(root / "in" / "s.toml", toml_text(doc))
        refused(root, ["times", s, "--out", root / "out" / "t.json"], f"{s}: ", *[json_path(p) for p in changes])


_bad_time = (st.floats(max_value=-1e-6, **_finite) | st.floats(1e12, 1e300, **_finite) | st.just(math.nan) | st.just(math.inf)
             | st.text(max_size=2) | st.booleans() | st.just(None)
             | st.lists(st.floats(0, 10, **_finite), min_size=0, max_size=2) | st.just([3.0, 2.0, 1.0]))


@HYPOTHESIS
@given(st.dictionaries(st.tuples(st.integers(0, 2), st.just(0)), _bad_time, min_size=1, max_size=3),
       st.sampled_from(["", "separation", "task_weight", "endurance", "clock_s"]),
       st.text(max_size=3) | st.booleans() | st.floats(max_value=-1e-3, **_finite))
def test_generated_bad_tables(cells: dict[tuple[int, int], Any], key: str, value: Any) -> None:
    """Bad cells (negative, >= 1e12, NaN, wrong type, bad triangles) and a bad top-level field: `avops plan` names
    every one of them at once."""
    table = table_dict()
    for (i, j), v in cells.items():
        table["flight_time"][i][j] = v
    paths = [f"flight_time[{i}][{j}]" for i, j in cells]
    if key and not (key == "clock_s" and isinstance(value, float)):
        table[key] = value
        paths.append(key)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t = write(root / "in" / "t.json", json.dumps(table, allow_nan=True))
        refused(root, ["plan", t, "--out", root / "out" / "p.json"], f"{t}: ", *paths)


@HYPOTHESIS
@given(st.lists(st.tuples(st.sampled_from(["seq", "frame"]), st.integers(1, 5)), min_size=1, max_size=3, unique_by=lambda x: x[1]),
       st.booleans())
def test_generated_bad_mission_files(damage: list[tuple[str, int]], as_plan: bool) -> None:
    """A 6-item mission with seqs moved or frames outside MAV_FRAME, as WPL or QGroundControl .plan: `avops import`
    names every bad item (a .plan numbers its items itself, so only frames apply there)."""
    items = mission_items(6)
    expected = []
    for what, k in damage:
        if what == "seq" and not as_plan:
            items[k] = dict(items[k], seq=k + 10)
            expected.append(f"item {k}: seq")
        else:
            items[k] = dict(items[k], frame=99)
            expected.append(f"item {k}: frame")
    if as_plan:
        from mission.items import Flavor, MissionItem
        from mission.qgc import write_plan

        text = json.dumps(write_plan([MissionItem(**dict(it, frame=5 if it is items[0] else it["frame"])) for it in items], Flavor.ARDUPILOT))
    else:
        text = _wpl(items)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        f = write(root / "in" / ("uav1.plan" if as_plan else "uav1.waypoints"), text)
        refused(root, ["import", f, "--out", root / "out" / "m.json"], f"{f}: ", *expected)


# (field, values wrong for it): counters 0..255 or 0..65535, coordinates int32, params and z finite float32 or null
_ITEM_BAD: dict[str, st.SearchStrategy[Any]] = {
    **{f: st.just(-1) | st.just(2**40) | st.none() for f in ("seq", "frame", "command", "current", "autocontinue", "mission_type")},
    **{f: st.just(2**40) | st.none() | st.just(1.5) for f in ("x", "y")},
    **{f: st.just(1e39) | st.just(True) for f in ("z", "param1")},
}


@HYPOTHESIS
@given(st.sampled_from(sorted(_ITEM_BAD)).flatmap(lambda f: st.tuples(st.just(f), _ITEM_BAD[f] | st.text(max_size=3) | st.lists(st.integers(), max_size=1))),
       st.integers(0, 2))
def test_generated_bad_mission_json(field_value: tuple[str, Any], k: int) -> None:
    """A field of an item of an avops mission JSON given a wrong value: `avops dispatch` refuses the file, naming
    it and the vehicle, before it connects to anything."""
    field, value = field_value
    items = mission_items(3)
    items[k] = dict(items[k], **{field: value})
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        m = write(root / "in" / "m.json", mission_json({"uav1": items}))
        refused(root, ["dispatch", m, "--vehicle", "uav1=tcp:127.0.0.1:9"], f"{m}: ", "vehicles.uav1")


_plan_fields = st.sampled_from(["time_s", "revision", "vehicle_names", "target_names", "plan", "plan.status", "plan.tasks",
                                "plan.tasks.0.target", "plan.tasks.0.time", "plan.tasks.0.task", "plan.routes", "plan.routes.0.end"])


@HYPOTHESIS
@given(_plan_fields, st.none() | st.text(min_size=1, max_size=3).filter(lambda s: s not in ("sink", "attack") and not s.isdigit())
       | st.lists(st.booleans(), min_size=1, max_size=2) | st.just({"x": 1}) | st.just(-7))
def test_generated_bad_plan_messages(field: str, value: Any) -> None:
    """A /plan message with one field of the wrong type or value: `avops logs report` exits 2 naming the topic."""
    if value == -7 and field in ("time_s", "plan.tasks.0.time"):
        value = "soon"  # any number is a valid time
    if field == "plan.status" and isinstance(value, str):
        value = 5  # any string is a status
    data = _plan_message(**{field.replace(".", "__"): value})
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "in").mkdir()
        log = mcap_log(root / "in" / "run.mcap", {"/plan": [data]})
        refused(root, ["logs", "report", log], f"{log}: ", "/plan")


@HYPOTHESIS
@given(st.integers(0, 4000), st.integers(1, 255))
def test_generated_damage_in_the_first_chunk(whole_log: bytes, offset: int, xor: int) -> None:
    """A byte of the first chunk of a killed run's log (no summary) flipped: `logs report` exits 2 (damaged, or no
    plan left), never a report of nothing as a success."""
    data = bytearray(whole_log[: int(len(whole_log) * 0.6)])
    start = _first_chunk(whole_log)
    data[start + offset % 2000] ^= xor
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        log = write(root / "in" / "run.mcap", bytes(data))
        work = root / "work"
        work.mkdir()
        before = tree(root)
        r = avops(["logs", "report", log], work)
        assert "Traceback" not in r.stderr and r.code != 3, r.stderr
        assert tree(root) == before
        # a flip the chunk's CRC misses (it covers the decompressed records) may leave a readable report
        assert r.code == 2 or (r.code in (0, 1) and "0/0 tasks executed" not in r.stdout), (r.code, r.stderr)

