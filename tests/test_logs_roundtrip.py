"""Round trips through logs.recorder and logs.reader: what is recorded is read back exactly."""

from __future__ import annotations

import base64
from enum import Enum
from json import loads as json_loads
import dataclasses
import math
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from logs import topics
from logs.errors import RecordError, RecorderClosedError
from logs.reader import load_run, open_log
from logs.recorder import NS_PER_S, Recorder
from planner.plan import FleetPlan, Plan, PlanFormatError
from planner.problem import Problem
from planner.vocabulary import Task
from tests.plans import flat_table, named_plan

START_S = 1_797_000_000.25
NAMES = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-", min_size=1, max_size=8)
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e12, max_value=1e12)
TIME_S = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)
TASKS = st.sampled_from(topics.TASK_ORDER)
PRIMITIVE = st.one_of(FINITE, st.integers(-(2**53), 2**53), st.booleans(), st.text(max_size=10), st.none())


@st.composite
def plans(draw: st.DrawFn) -> Plan:
    """A plan (read from the planner's JSON form) with random tasks, routes and fuzzy times."""
    n_vehicles = draw(st.integers(1, 4))
    n_targets = draw(st.integers(1, 3))
    tasks = []
    for target in range(1, n_targets + 1):
        for task in topics.TASK_ORDER:
            lo, mid, hi = sorted(draw(st.lists(st.floats(0, 1e4, allow_nan=False), min_size=3, max_size=3)))
            tasks.append({"target": target, "task": task, "vehicle": draw(st.integers(1, n_vehicles)), "time": mid, "time_fuzzy": [lo, mid, hi]})
    routes = [
        {"vehicle": k, "visits": [{"target": t["target"], "task": t["task"], "time": t["time"]} for t in tasks if t["vehicle"] == k], "end": draw(st.sampled_from(["attack", "sink"]))}
        for k in range(1, n_vehicles + 1)
    ]
    return Plan.from_dict({
        "status": draw(st.sampled_from(["optimal", "feasible"])),
        "objective": draw(FINITE),
        "makespan": draw(st.floats(0, 1e4)),
        "tasks": tasks,
        "departures": [{"vehicle": k, "delay": draw(st.floats(0, 100))} for k in range(1, n_vehicles + 1)],
        "routes": routes,
        "model": {"formulation": "paper", "binary": draw(st.integers(0, 1000)), "continuous": 7, "equality": 3, "inequality": 9},
        "solver": {"name": "cbc", "seconds": draw(st.floats(0, 10)), "gap": None},
    })


STATES = st.dictionaries(
    st.sampled_from(["roll_rad", "pitch_rad", "yaw_rad", "airspeed_m_s", "groundspeed_m_s", "alt_m", "extra_value"]), FINITE
).flatmap(lambda d: st.fixed_dictionaries({"mode": st.sampled_from(["AUTO", "LOITER", "RTL"]), "armed": st.booleans(), "mission_item": st.integers(0, 100)}).map(lambda e: {**d, **e}))

EVENTS = st.fixed_dictionaries(
    {
        "time_s": TIME_S,
        "event": st.sampled_from([e.value for e in topics.TaskEventKind]),
        "target": NAMES,
        "task": TASKS,
        "vehicle": NAMES,
        "planned_time_s": st.one_of(st.none(), TIME_S),
        "planned_s": st.one_of(st.none(), st.lists(TIME_S, min_size=3, max_size=3).map(sorted)),
        "executed_s": st.one_of(st.none(), TIME_S),
        "precedence_ok": st.one_of(st.none(), st.booleans()),
        "separation_ok": st.one_of(st.none(), st.booleans()),
    },
    optional={"lat_deg": st.floats(-90, 90), "lon_deg": st.floats(-180, 180), "note": st.text(max_size=20)},
).map(topics.TaskEvent.from_json)

FIXES = st.tuples(NAMES, TIME_S, st.floats(-90, 90), st.floats(-180, 180), st.floats(-500, 1e4))
MAVLINK = st.tuples(
    NAMES, TIME_S, st.sampled_from(["rx", "tx"]), st.binary(min_size=8, max_size=280), st.sampled_from(["HEARTBEAT", "ATTITUDE", "MISSION_ITEM_INT"]),
    st.dictionaries(st.sampled_from(["seq", "x", "y", "z", "param1", "command"]), st.one_of(st.integers(-(2**31), 2**31), FINITE)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    plan_list=st.lists(plans(), min_size=1, max_size=3),
    states=st.lists(st.tuples(NAMES, TIME_S, STATES), max_size=20),
    events=st.lists(EVENTS, max_size=12),
    fixes=st.lists(FIXES, max_size=30),
    mavlink=st.lists(MAVLINK, max_size=20),
    lines=st.lists(st.tuples(st.sampled_from(["debug", "info", "warning", "error"]), st.text(max_size=40), TIME_S), max_size=5),
)
def test_recorded_data_reads_back_exactly(tmp_path: Path, plan_list, states, events, fixes, mavlink, lines) -> None:
    """Random plans, states, task events, fixes, MAVLink and log lines come back from the reader unchanged."""
    path = tmp_path / f"rt-{time.perf_counter_ns()}.mcap"
    with Recorder(path, START_S, {"seed": 7, "command_line": "avops run x.toml"}) as rec:
        fleet_plans = [FleetPlan(plan, tuple(f"v{k}" for k in range(1, 5)), ("a", "b", "c"), 10.0 * i)
                       for i, plan in enumerate(plan_list)]
        for i, plan in enumerate(fleet_plans):
            assert rec.plan(plan, float(i), f"reason {i}") == i
        for vehicle, time_s, state in states:
            rec.state(vehicle, time_s, state)
        for event in events:
            rec.task(event)
        for vehicle, time_s, lat, lon, alt in fixes:
            rec.fix(vehicle, time_s, lat, lon, alt)
        for vehicle, time_s, direction, raw, name, fields in mavlink:
            rec.mavlink(vehicle, time_s, direction, raw, name, fields)
        for level, text, time_s in lines:
            rec.log(level, text, time_s)

    log = open_log(path)
    assert log.complete
    got = {}
    for m in log.messages():
        got.setdefault(m.topic, []).append(m)
    # plans: the plan JSON itself, the revision, reason, clock and names
    plan_msgs = [m.data for m in got.get(topics.PLAN, [])]
    assert [p["plan"] for p in plan_msgs] == [p.to_dict() for p in fleet_plans]
    assert [(p["revision"], p["reason"], p["clock_s"], p["time_s"]) for p in plan_msgs] == [(i, f"reason {i}", 10.0 * i, float(i)) for i in range(len(plan_list))]
    # states per vehicle, in order, with their time
    for vehicle in {s[0] for s in states}:
        expected = [{"time_s": t, **s} for v, t, s in states if v == vehicle]
        assert [m.data for m in got[topics.state_topic(vehicle)]] == expected
    assert [m.data for m in got.get(topics.TASKS, [])] == [e.to_json() for e in events]
    for vehicle in {f[0] for f in fixes}:
        recorded = [(m.data["time_s"], m.data["latitude"], m.data["longitude"], m.data["altitude"], m.data["frame_id"]) for m in got[topics.fix_topic(vehicle)]]
        assert recorded == [(t, la, lo, al, v) for v, t, la, lo, al in fixes if v == vehicle]
        for m in got[topics.fix_topic(vehicle)]:
            # log time = run start + mission time, in ns; the LocationFix stamp says the same
            assert m.log_time_ns == int(round(START_S * NS_PER_S)) + int(round(m.data["time_s"] * NS_PER_S))
            assert m.data["timestamp"]["sec"] * NS_PER_S + m.data["timestamp"]["nsec"] == m.log_time_ns
    for vehicle in {x[0] for x in mavlink}:
        recorded = [(m.data["time_s"], m.data["direction"], base64.b64decode(m.data["raw"]), m.data["name"], m.data["fields"]) for m in got[topics.mavlink_topic(vehicle)]]
        assert recorded == [(t, d, raw, n, f) for v, t, d, raw, n, f in mavlink if v == vehicle]
    logged = [(m.data["level"], m.data["message"], m.data["time_s"]) for m in got.get(topics.LOG, []) if not m.data["message"].startswith("plan r")]
    assert logged == [(int(topics.LogLevel[lv.upper()]), text, t) for lv, text, t in lines]
    # every message's publish time is the wall clock at recording (after the file was created)
    assert all(m.publish_time_ns >= path.stat().st_ctime_ns - 5 * NS_PER_S for ms in got.values() for m in ms)
    # attachments: one per plan, the plan JSON itself
    plans_attached = [a for a in log.attachments() if a.name.startswith("plan")]
    assert [a.name for a in plans_attached] == ["plan.json"] + [f"plan-r{i}.json" for i in range(1, len(plan_list))]
    meta = log.info().metadata[topics.RUN_METADATA]
    assert meta["seed"] == "7" and meta["command_line"] == "avops run x.toml"
    assert int(meta[topics.START_UNIX_NS_KEY]) == int(round(START_S * NS_PER_S))


def test_several_threads_feed_one_recorder(tmp_path: Path) -> None:
    """Four vehicle threads recording at once lose no message and keep each vehicle's order."""
    path = tmp_path / "threads.mcap"
    n = 2000
    with Recorder(path, START_S, flush_interval_s=0.05) as rec:
        def feed(vehicle: str) -> None:
            for i in range(n):
                rec.fix(vehicle, i * 0.1, 47.0 + i * 1e-6, 8.0, 100.0)
                rec.mavlink(vehicle, i * 0.1, "rx", bytes([i % 256]) * 12, "HEARTBEAT", {"seq": i})
        threads = [threading.Thread(target=feed, args=(f"uav{k}",)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sum(rec.message_counts().values()) == 4 * 2 * n
    run = load_run(path)
    for k in range(4):
        track = run.tracks[f"uav{k}"]
        assert track.time_s == tuple(i * 0.1 for i in range(n))
        assert run.mavlink_counts[f"uav{k}"] == n
    assert open_log(path).info().chunk_count > 1  # the 0.05 s timer closed chunks while recording


def test_recorder_rejects_bad_data_with_the_field(tmp_path: Path) -> None:
    """Bad values name the channel and field; a closed recorder refuses more messages."""
    rec = Recorder(tmp_path / "bad.mcap", START_S)
    with pytest.raises(RecordError, match=r"/vehicles/uav1/fix: lat_deg: expected a finite number, found nan"):
        rec.fix("uav1", 1.0, math.nan, 8.0, 100.0)
    with pytest.raises(RecordError, match=r"time_s: expected a finite number of seconds, found inf"):
        rec.state("uav1", math.inf, {})
    with pytest.raises(RecordError, match=r"vehicle: expected a name without '/' or spaces, found 'a/b'"):
        rec.fix("a/b", 1.0, 47.0, 8.0, 100.0)
    with pytest.raises(RecordError, match=r"/tasks: acceptance_radius_m: -1.0 is less than the minimum of 0"):
        rec.task(topics.TaskEvent(1.0, topics.TaskEventKind.DONE, "t1", Task.ATTACK, "uav1", acceptance_radius_m=-1.0))
    with pytest.raises(PlanFormatError, match=r"plan: tasks\[0\]: expected vehicle 1..1 and target 1..1, found 1 and 0"):
        named_plan({"tasks": [{"target": 0, "task": "attack", "vehicle": 1, "time": 1.0}]}, ["uav1"], ["t1"])
    with pytest.raises(RecordError, match=r"direction: expected 'rx' or 'tx', found 'up'"):
        rec.mavlink("uav1", 1.0, "up", b"x", "HEARTBEAT", {})
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecorderClosedError, match="the recorder is closed"):
        rec.fix("uav1", 1.0, 47.0, 8.0, 100.0)
    assert open_log(tmp_path / "bad.mcap").info().message_count == 0


JSON_VALUES = st.recursive(PRIMITIVE, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    n_targets=st.integers(1, 5),
    n_vehicles=st.integers(1, 6),
    separation=st.floats(0, 100),
    meta=st.dictionaries(st.text(min_size=1, max_size=6), JSON_VALUES, max_size=4),
    tracks=st.dictionaries(NAMES, st.lists(st.tuples(st.floats(-90, 90), st.floats(-180, 180)), min_size=2, max_size=6), max_size=3),
    attachment=st.binary(max_size=2000),
    metadata=st.dictionaries(st.text(min_size=1, max_size=8), st.text(max_size=20), max_size=5),
)
def test_tables_routes_attachments_and_metadata_read_back_exactly(tmp_path: Path, n_targets, n_vehicles, separation, meta, tracks, attachment, metadata) -> None:
    """Tables (with any meta), GeoJSON routes, attachment bytes and metadata records come back unchanged."""
    path = tmp_path / f"rt2-{time.perf_counter_ns()}.mcap"
    table = dataclasses.replace(flat_table(n_targets, n_vehicles, separation), meta=meta)
    geo = topics.routes_geojson(tracks, {"t1": (1.0, 2.0)})
    with Recorder(path, START_S) as rec:
        rec.table(table, time_s=3.0)
        rec.routes(geo, time_s=4.0)
        rec.attach("scenario.toml", attachment, "application/toml", time_s=1.0)
        rec.add_metadata("extra", metadata)
    log = open_log(path)
    messages = {m.topic: m for m in log.messages()}
    assert messages[topics.TABLE].data == {"time_s": 3.0, "table": table.to_table()}
    assert Problem.from_table(messages[topics.TABLE].data["table"]) == table
    assert json_loads(messages[topics.ROUTES].data["geojson"]) == geo
    assert messages[topics.ROUTES].log_time_ns == int(round(START_S * NS_PER_S)) + 4 * NS_PER_S
    stored = {a.name: a for a in log.attachments()}
    assert stored["scenario.toml"].data == attachment and stored["scenario.toml"].media_type == "application/toml"
    assert json_loads(stored["table.json"].data) == table.to_table()
    assert log.info().metadata["extra"] == metadata


# what the recorder asks of its writer, between messages: (method, arguments)
_WRITER_CALLS = st.sampled_from([
    ("add_metadata", ("m", {"k": "v"})),
    ("add_attachment", (5, 7, "a.json", "application/json", b"{}")),
    ("register_schema", ("s2", "jsonschema", b'{"type": "object"}')),
    ("register_channel", ("/late", "json", 1)),
    ("flush", ()),
])


@settings(max_examples=60, deadline=None)
@given(
    batches=st.lists(st.tuples(st.lists(st.tuples(st.integers(1, 3), st.integers(0, 2**62), st.binary(max_size=300), st.integers(0, 2**62)),
                                        max_size=80), _WRITER_CALLS), max_size=5),
    chunk_size=st.sampled_from([64, 1000, 1 << 20]),
)
def test_recorders_writer_writes_the_bytes_of_mcaps_own(batches, chunk_size) -> None:
    """The recorder's own MCAP writer (its Message and MessageIndex records packed by avops) writes byte for
    byte what mcap's public Writer writes for the same calls: chunks closed at the same places (small
    chunks close mid-batch), schemas and channels in chunks, attachments and metadata between them,
    statistics, indexes, summary and footer alike."""
    import io
    from collections import deque

    from mcap.writer import CompressionType, IndexType, Writer

    from logs.mcap_writer import McapWriter

    def write(ours: bool) -> bytes:
        out = io.BytesIO()
        w = McapWriter(out, chunk_size) if ours else Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                                                               index_types=IndexType.ALL)
        w.start(profile="", library="test")
        schema = w.register_schema("s", "jsonschema", b"{}")
        for k in (1, 2, 3):
            w.register_channel(f"/c{k}", "json", schema)
        counts = [0] * 5
        for messages, (method, args) in batches:
            if ours:
                queue = deque(messages)
                queue.append((None, "next"))  # the queue's other items end a batch
                w.add_queued(queue, counts)
                assert list(queue) == [(None, "next")]
            else:
                for m in messages:
                    w.add_message(*m)
            getattr(w, method)(*args)
        w.finish()
        if ours:
            assert sum(counts) == sum(len(messages) for messages, _ in batches)
        return out.getvalue()

    assert write(True) == write(False)


class _NoPrivateAccess:
    """Mixed into mcap's classes: reading an underscored attribute from outside mcap's own modules fails."""

    def __getattribute__(self, name: str):
        if name.startswith("_") and not (name.startswith("__") and name.endswith("__")):
            import sys

            caller = sys._getframe(1).f_globals.get("__name__", "")
            if caller != "mcap" and not caller.startswith("mcap."):
                raise AssertionError(f"{caller} reads mcap's private {type(self).__mro__[2].__name__}.{name}")
        return super().__getattribute__(name)


def test_recorder_touches_no_private_attribute_of_mcap(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every mcap class the recorder's writer uses, swapped for one that refuses its private attributes to callers
    outside mcap: a run with every kind of message, attachments, metadata, flushes and small chunks
    records and reads back (a refused read would fail the writer thread, and close() would raise);
    nor does the recorder's source name a private attribute of anything but its own objects."""
    import ast

    import logs.mcap_writer as mcap_writer
    import logs.recorder as recorder
    import logs.writer_thread as writer_thread

    guarded = {}
    for name, value in vars(mcap_writer).items():
        if isinstance(value, type) and value.__module__.split(".")[0] == "mcap" and not issubclass(value, Enum):  # an Enum cannot be subclassed
            guarded[name] = type(value.__name__, (_NoPrivateAccess, value), {})
            monkeypatch.setattr(mcap_writer, name, guarded[name])
    assert {"RecordBuilder", "Chunk", "ChunkIndex", "Statistics", "Footer"} <= set(guarded)
    path = tmp_path / "f.mcap"
    with Recorder(path, START_S, {"case": "guarded"}, chunk_size_bytes=2048) as rec:
        rec.attach("scenario.toml", "a = 1", "application/toml")
        for k in range(400):
            rec.fix("uav1", k * 0.25, 47.0, 8.0 + k * 1e-5, 600.0)
            rec.state("uav2", k * 0.25, {"airspeed_m_s": 25.0 + k})
            if k % 100 == 0:
                rec.log("info", f"k = {k}", k * 0.25)
                rec.flush()
        rec.add_metadata("extra", {"k": "v"})
    run = load_run(path)
    assert run.tracks["uav1"].lon_deg == tuple(8.0 + k * 1e-5 for k in range(400))
    log = open_log(path)
    assert log.info().metadata["extra"] == {"k": "v"}
    for module in (recorder, writer_thread, mcap_writer):
        source = Path(module.__file__).read_text(encoding="utf-8")
        assert "_Writer__" not in source and "._buffer" not in source
        foreign = [ast.unparse(node) for node in ast.walk(ast.parse(source)) if isinstance(node, ast.Attribute)
                   and node.attr.startswith("_") and not node.attr.endswith("__")
                   and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))]
        assert foreign == [], module.__name__
