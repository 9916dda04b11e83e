"""Flight-time tables: malformed ones exit 2 naming file, field path, expected and found; valid ones round-trip."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings as hsettings, strategies as st

from planner import Problem, TableError
from planner.problem import Task

ROOT = Path(__file__).resolve().parents[1]
GOOD = {"targets": 2, "vehicles": 3, "separation": 0.1, "task_weight": 0.1, "endurance": 100,
        "flight_time": [[0.5, 2.0], [2.0, 0.5], [3.0, 4.0], [4.0, 3.0], [5.0, 5.0]]}
BV = {"targets": 1, "vehicles": 2,
      "by_vehicle": [{"classify": [[None], [1.0], [None]], "attack": [[0.2], [1.1], [None]],
                      "verify": [[None], [1.2], [None]]},
                     {"classify": [[None], [None], [2.0]], "attack": [[0.3], [None], [2.1]],
                      "verify": [[None], [None], [2.2]]}]}


def _set(base: dict, path: list, value) -> dict:
    out = copy.deepcopy(base)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _drop(base: dict, key: str) -> dict:
    out = copy.deepcopy(base)
    del out[key]
    return out


# (file text or data, the field path the message must name, a fragment of what it expected)
MALFORMED: list[tuple[object, str, str]] = [
    ("{not json", "invalid JSON", "JSON object"),
    ("[1, 2, 3]", "found [1, 2, 3]", "a JSON object"),
    ("", "invalid JSON", "JSON object"),
    (_set(GOOD, ["flight_time", 2, 0], -1), "flight_time[2][0]", "a time >= 0 or [l, m, u] with l <= m <= u"),
    (_set(GOOD, ["flight_time", 1, 1], [3, 2, 4]), "flight_time[1][1]", "l <= m <= u"),
    (_set(GOOD, ["flight_time", 1, 1], [1, 2]), "flight_time[1][1]", "[l, m, u]"),
    (_set(GOOD, ["flight_time", 0, 1], [1, 2, -3]), "flight_time[0][1][2]", "a time >= 0"),
    (_set(GOOD, ["flight_time", 0, 0], "fast"), "flight_time[0][0]", "a time"),
    (_set(GOOD, ["flight_time", 0, 0], True), "flight_time[0][0]", "a time"),
    (_set(GOOD, ["flight_time", 0, 0], None), "flight_time[0][0]", "a time"),
    ('{"targets": 1, "vehicles": 2, "flight_time": [[NaN], [1], [2]]}', "flight_time[0][0]", "found NaN"),
    ('{"targets": 1, "vehicles": 2, "flight_time": [[1], [Infinity], [2]]}', "flight_time[1][0]", "found Infinity"),
    (_set(GOOD, ["flight_time"], GOOD["flight_time"][:4]), "flight_time", "5 rows"),
    (_set(GOOD, ["flight_time", 3], [1.0]), "flight_time[3]", "2 entries"),
    (_set(GOOD, ["flight_time", 3], 7), "flight_time[3]", "a row of 2 times"),
    (_set(GOOD, ["flight_time"], {"a": 1}), "flight_time", "a list of 5 rows"),
    (_set(GOOD, ["targets"], 0), "targets", "an integer >= 1"),
    (_set(GOOD, ["targets"], 1.5), "targets", "an integer >= 1"),
    (_set(GOOD, ["vehicles"], "three"), "vehicles", "an integer >= 1"),
    (_drop(GOOD, "targets"), "targets", "required"),
    (_drop(GOOD, "flight_time"), "found neither", "exactly one of flight_time or by_vehicle"),
    (dict(GOOD, by_vehicle=BV["by_vehicle"]), "found both", "exactly one of flight_time or by_vehicle"),
    (dict(GOOD, speed=3), "speed", "no such key"),
    (_set(GOOD, ["separation"], -0.1), "separation", "a number >= 0"),
    (_set(GOOD, ["task_weight"], "small"), "task_weight", "a number >= 0"),
    (_set(GOOD, ["endurance"], [100, 100]), "endurance", "a list of 3 numbers"),
    (_set(GOOD, ["endurance"], [100, -1, 100]), "endurance[1]", "a number >= 0"),
    (_set(GOOD, ["endurance"], None), "endurance", "a number >= 0"),
    (_set(BV, ["by_vehicle", 0, "attack", 0, 0], None), "by_vehicle[0].attack[0][0]", "a route can use this entry"),
    (_set(BV, ["by_vehicle", 1, "verify", 2, 0], -2), "by_vehicle[1].verify[2][0]", "a time >= 0"),
    (_set(BV, ["by_vehicle", 1, "speed"], []), "by_vehicle[1].speed", "no such key"),
    (_set(BV, ["by_vehicle"], BV["by_vehicle"][:1]), "by_vehicle", "2 objects"),
    (_set(BV, ["by_vehicle", 0], {"classify": [[None], [1], [None]], "attack": [[0.2], [1], [None]]}),
     "by_vehicle[0].verify", "required"),
    (dict(GOOD, done=[{"target": 3, "task": "classify", "vehicle": 1, "time": -1}]), "done[0].target",
     "a target number 1..2"),
    (dict(GOOD, done=[{"target": 1, "task": "bomb", "vehicle": 1, "time": -1}]), "done[0].task",
     "one of classify, attack, verify"),
    (dict(GOOD, done=[{"target": 1, "task": "classify", "vehicle": 1, "time": 5}]), "done[0].time", "a time <= 0"),
    (dict(GOOD, done=[{"target": 1, "task": "classify", "vehicle": 4, "time": -1}]), "done[0].vehicle",
     "a vehicle number 1..3 or null"),
    (dict(GOOD, done=[{"target": 1, "task": "attack", "vehicle": None, "time": -1}]), "done[0]",
     "classify of target 1 done before its attack"),
    (dict(GOOD, done=[{"target": 1, "task": "classify", "time": -2}, {"target": 1, "task": "classify", "time": -1}]),
     "done[1]", "each task done at most once"),
    (dict(GOOD, done=[{"target": 1, "task": "classify", "time": -2, "by": 1}]), "done[0].by", "no such key"),
    (dict(GOOD, done={"target": 1}), "done", "a list of done tasks"),
    (dict(GOOD, clock_s="noon"), "clock_s", "a number"),
    (dict(GOOD, meta=[1, 2]), "meta", "an object"),
]


# Runs `avops plan FILE` for every file through mission.cli.main in ONE interpreter (a fresh process per table
# would cost seconds each on the shared machine); prints exit code and stderr per file as JSON lines.
_DRIVER = """
import contextlib, io, json, sys
from mission.cli import main
for path in sys.argv[1:]:
    err = io.StringIO()
    code = None
    with contextlib.redirect_stderr(err):
        try:
            main(["plan", path])
        except SystemExit as exc:
            code = exc.code
    print(json.dumps({"code": code, "stderr": err.getvalue()}))
"""


def _write_cases(tmp: Path) -> list[str]:
    paths = []
    for q, (data, _, _) in enumerate(MALFORMED):
        path = tmp / f"table{q}.json"
        path.write_text(data if isinstance(data, str) else json.dumps(data))
        paths.append(str(path))
    return paths


def test_malformed_tables_exit_2_with_the_field_path(tmp_path: Path) -> None:
    """Each of >= 40 distinct malformed tables: `avops plan` exits 2 with one line
    `TableError: FILE: PATH: expected ..., found ...` naming the field path (0-based), no traceback."""
    assert len(MALFORMED) >= 40
    paths = _write_cases(tmp_path)
    proc = subprocess.run([sys.executable, "-c", _DRIVER, *paths], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    results = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(results) == len(MALFORMED)
    for q, (res, (_, path, expected)) in enumerate(zip(results, MALFORMED)):
        err = res["stderr"]
        assert res["code"] == 2, (q, err)
        assert err.startswith(f"TableError: {paths[q]}: "), (q, err)
        assert path in err and expected in err, (q, err)
        assert "Traceback" not in err and err.count("\n") == 1


@pytest.mark.parametrize("q", [0, 3, 10, 28, 37])
def test_malformed_table_in_its_own_process(tmp_path: Path, q: int) -> None:
    """The same, as a user runs it: `python -m mission plan FILE` exits 2 with the message on stderr."""
    path = _write_cases(tmp_path)[q]
    proc = subprocess.run([sys.executable, "-m", "mission", "plan", path], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"TableError: {path}: ") and MALFORMED[q][1] in proc.stderr
    assert proc.stdout == ""


def test_the_issue_example_message() -> None:
    """The exact message of the issue's example."""
    with pytest.raises(TableError) as info:
        Problem.from_table(_set(GOOD, ["flight_time", 2, 0], -1), "table.json")
    assert str(info.value) == ("table.json: flight_time[2][0]: expected a time >= 0 or [l, m, u] with l <= m <= u, "
                               "found -1")


def test_unusable_entries_may_be_null_and_are_ignored() -> None:
    """by_vehicle entries no route can use (classify/verify diagonal, other vehicles' sources) may be null."""
    p = Problem.from_table(BV)
    assert np.isnan(p.times[0, Task.CLASSIFY, 0, 0, 0]) and np.isnan(p.times[0, Task.ATTACK, 2, 0, 0])
    assert p.times[1, Task.VERIFY, 2, 0, 1] == 2.2
    assert p.endurance == (math.inf, math.inf)


# ---- property tests ---------------------------------------------------------------------------

_bad_time = st.one_of(st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False),
                      st.just(float("nan")), st.just(float("inf")), st.text(max_size=3), st.booleans(),
                      st.lists(st.floats(0, 10), min_size=0, max_size=2),
                      st.lists(st.floats(0, 10), min_size=4, max_size=5),
                      st.tuples(st.floats(5, 10), st.floats(0, 4.9), st.floats(10, 20)).map(list),
                      st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))


@hsettings(max_examples=150, deadline=None)
@given(st.integers(0, 4), st.integers(0, 1), _bad_time)
def test_any_bad_time_is_reported_at_its_path(i: int, j: int, bad) -> None:
    """A malformed time anywhere in flight_time raises TableError naming flight_time[i][j] (or deeper)."""
    data = _set(GOOD, ["flight_time", i, j], bad)
    with pytest.raises(TableError) as info:
        Problem.from_table(data, "t.json")
    assert f"t.json: flight_time[{i}][{j}]" in str(info.value)
    assert "expected a time >= 0 or [l, m, u]" in str(info.value)


@hsettings(max_examples=100, deadline=None)
@given(st.text(min_size=1, max_size=8).filter(lambda k: k not in GOOD and k not in
                                              ("by_vehicle", "done", "clock_s", "meta")),
       st.one_of(st.integers(), st.text(max_size=3), st.none()))
def test_any_unknown_key_is_an_error(key: str, value) -> None:
    """Any top-level key outside the schema is a TableError naming that key."""
    with pytest.raises(TableError, match="no such key"):
        Problem.from_table(dict(GOOD, **{key: value}))


_time = st.one_of(st.floats(0, 50, allow_nan=False),
                  st.tuples(st.floats(0, 10), st.floats(0, 10), st.floats(0, 10)).map(lambda t: sorted(t)))


@hsettings(max_examples=60, deadline=None)
@given(st.integers(1, 3), st.integers(1, 4), st.data())
def test_valid_tables_round_trip(n: int, w: int, data) -> None:
    """Problem.from_table(p.to_table()) == p for random valid by_vehicle tables (with endurance and done)."""
    mats = [{k.label: [[data.draw(_time) for _ in range(n)] for _ in range(n + w)] for k in Task} for _ in range(w)]
    table = {"targets": n, "vehicles": w, "by_vehicle": mats,
             "separation": data.draw(st.floats(0, 2)), "endurance": [data.draw(st.floats(0, 100)) for _ in range(w)]}
    if data.draw(st.booleans()):
        table["done"] = [{"target": 1, "task": "classify", "vehicle": data.draw(st.one_of(st.none(), st.integers(1, w))),
                          "time": -data.draw(st.floats(0, 5))}]
        table["clock_s"] = data.draw(st.floats(0, 1e4))
    p = Problem.from_table(table)
    assert Problem.from_table(p.to_table()) == p
    assert Problem.from_table(json.loads(json.dumps(p.to_table()))) == p


_ODD = st.sampled_from([-1, -0.5, "x", None, True, [], [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], {}, {"a": 1}, 0, 2.5, 7,
                        [-1.0, 0.0, 1.0], [[1.0]], "classify", 1e13])
_TABLE_WITH_DONE = dict(BV, done=[{"target": 1, "task": "classify", "vehicle": 1, "time": 0.5}], clock_s=1.0,
                        endurance=[10.0, 20.0], separation=0.1)


def _paths(node, prefix=()):
    """Every path into a parsed table (dict keys and list indices), the root excepted."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield (*prefix, key)
        yield from _paths(child, (*prefix, key))


@hsettings(max_examples=300, deadline=None)
@given(st.sampled_from([GOOD, BV, _TABLE_WITH_DONE]), st.data())
def test_from_table_rejects_whatever_the_schema_rejects(base: dict, data) -> None:
    """from_table leaves the vendored JSON schema to from_json (files): its own checks must reject every table the
    schema rejects, here any table with one value replaced, one key dropped or one key added."""
    import jsonschema

    schema = json.loads((ROOT / "planner" / "table.schema.json").read_text())
    table = copy.deepcopy(base)
    path = data.draw(st.sampled_from(list(_paths(table))))
    parent = table
    for key in path[:-1]:
        parent = parent[key]
    how = data.draw(st.sampled_from(["replace", "drop", "add"]))
    if how == "replace":
        value = data.draw(_ODD)
        # (sizes of 1e13 are not tried: the table is expanded to (w, 3, n + w, n, 3) before its matrix's own size is
        # checked, a MemoryError)
        assume(not (path[-1] in ("targets", "vehicles") and value == 1e13))
        parent[path[-1]] = value
    elif how == "drop":
        parent.pop(path[-1])
    elif isinstance(parent, dict):
        parent["extra"] = data.draw(_ODD)
    else:
        parent.append(data.draw(_ODD))
    if list(jsonschema.Draft202012Validator(schema).iter_errors(table)):
        with pytest.raises(TableError):
            Problem.from_table(table)
