"""Pins the mission files: exact QGC .plan / WPL 110 / mission JSON round trips, MAVProxy's column layout, bad files."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import replace
from decimal import Decimal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.plans import EMPTY_PLAN, fleet_plan
from mission import qgc
from mission.errors import MissionError
from mission.items import Flavor, MavCmd, MavFrame, MissionItem

ROOT = Path(__file__).resolve().parents[1]

F32 = st.floats(width=32, allow_nan=True, allow_infinity=False)
LAT_E7 = st.integers(-900_000_000, 900_000_000)
LON_E7 = st.integers(-1_800_000_000, 1_800_000_000)
INT32 = st.integers(-(2**31), 2**31 - 1)
NAV = [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LOITER_TURNS, MavCmd.NAV_TAKEOFF]
DO = [MavCmd.DO_CHANGE_SPEED, MavCmd.DO_JUMP, MavCmd.DO_FLIGHTTERMINATION]
POS_FRAMES = [MavFrame.GLOBAL_INT, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavFrame.GLOBAL, MavFrame.GLOBAL_RELATIVE_ALT,
              MavFrame.GLOBAL_TERRAIN_ALT_INT]


@st.composite
def item_fields(draw: st.DrawFn) -> dict:
    """Fields of one mission item of any type avops writes, with arbitrary float32 params (NaN too)."""
    if draw(st.booleans()):
        cmd = draw(st.sampled_from(NAV))
        frame = draw(st.sampled_from(POS_FRAMES))
        x, y = draw(LAT_E7), draw(LON_E7)
    else:
        cmd = draw(st.sampled_from(DO))
        frame = MavFrame.MISSION
        x, y = draw(INT32), draw(INT32)
    return dict(frame=int(frame), command=int(cmd), current=draw(st.integers(0, 1)), autocontinue=draw(st.integers(0, 1)),
                param1=draw(F32), param2=draw(F32), param3=draw(F32), param4=draw(F32), x=x, y=y, z=draw(F32))


@st.composite
def missions(draw: st.DrawFn, flavor: Flavor) -> list[MissionItem]:
    """A mission of 0-12 random items after, for ArduPilot, the home item avops writes."""
    items = []
    if flavor is Flavor.ARDUPILOT:
        items.append(MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT,
                                 x=draw(LAT_E7), y=draw(LON_E7), z=draw(st.floats(-400, 9000, width=32))))
    for fields in draw(st.lists(item_fields(), max_size=12)):
        items.append(MissionItem(seq=len(items), **fields))
    return items


def _same(a: list[MissionItem], b: list[MissionItem]) -> bool:
    return len(a) == len(b) and all(x.identical(y) for x, y in zip(a, b))


# a .waypoints file that qgc.save writes has QGroundControl's frames for the _INT ones avops sends (same altitudes)
QGC_FRAMES = {MavFrame.GLOBAL_INT: MavFrame.GLOBAL, MavFrame.GLOBAL_RELATIVE_ALT_INT: MavFrame.GLOBAL_RELATIVE_ALT,
              MavFrame.GLOBAL_TERRAIN_ALT_INT: MavFrame.GLOBAL_TERRAIN_ALT}


def _qgc_frames(items: list[MissionItem]) -> list[MissionItem]:
    return [replace(it, frame=int(QGC_FRAMES.get(it.frame, it.frame))) for it in items]


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(missions(Flavor.ARDUPILOT))
def test_wpl_round_trip_is_exact(items: list[MissionItem]) -> None:
    """WPL 110 text read back gives bit-identical MISSION_ITEM_INT values for every item type."""
    assert _same(qgc.read_wpl(qgc.write_wpl(items)), items)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.sampled_from(list(Flavor)).flatmap(lambda f: st.tuples(st.just(f), missions(f))))
def test_qgc_plan_round_trip_is_exact(case: tuple[Flavor, list[MissionItem]]) -> None:
    """A QGroundControl .plan, through JSON text, reads back bit-identical items and the same flavor."""
    flavor, items = case
    home = MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=400.0)
    text = json.dumps(qgc.write_plan(items, flavor, home=None if flavor is Flavor.ARDUPILOT else home), allow_nan=False)
    back, back_flavor = qgc.read_plan(json.loads(text))
    assert back_flavor is flavor
    assert _same(back, items)


@settings(max_examples=200, deadline=None)
@given(missions(Flavor.ARDUPILOT), missions(Flavor.ARDUPILOT))
def test_mission_json_round_trip_is_exact(a: list[MissionItem], b: list[MissionItem]) -> None:
    """avops mission JSON of two vehicles reads back bit-identical items."""
    text = json.dumps(qgc.write_mission_json({"uav1": a, "uav2": b}), allow_nan=False)
    back, flavor = qgc.read_mission_json(json.loads(text))
    assert flavor is Flavor.ARDUPILOT and list(back) == ["uav1", "uav2"]
    assert _same(back["uav1"], a) and _same(back["uav2"], b)


@settings(max_examples=1000, deadline=None)
@given(F32)
def test_float32_text_is_shortest_and_exact(value: float) -> None:
    """format_float32 gives text that parses to the same float32, never longer than 9 significant digits."""
    text = qgc.format_float32(value)
    back = struct.unpack("<f", struct.pack("<f", float(text)))[0]
    assert (math.isnan(back) and math.isnan(value)) or back == value
    if math.isfinite(value) and value != 0:
        assert len(Decimal(text).normalize().as_tuple().digits) <= 9


def test_wpl_layout_is_mavproxys() -> None:
    """Columns as MAVProxy writes them: seq current frame command p1-p4 lat lon alt autocontinue, tab-separated."""
    items = [
        MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=500.0),
        MissionItem(seq=1, frame=MavFrame.GLOBAL_RELATIVE_ALT_INT, command=MavCmd.NAV_LOITER_TIME, param1=12.5,
                    param3=80.0, param4=1.0, x=470012345, y=-80000001, z=100.25),
    ]
    lines = qgc.write_wpl(items).splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t") == ["0", "0", "5", "16", "0.0", "0.0", "0.0", "0.0", "47.0000000", "8.0000000", "500.0", "1"]
    assert lines[2].split("\t") == ["1", "0", "6", "19", "12.5", "0.0", "80.0", "1.0", "47.0012345", "-8.0000001", "100.25", "1"]


def test_wpl_loads_in_mavproxys_loader(tmp_path: Path) -> None:
    """pymavlink's mavwp (what MAVProxy's `wp load` uses) reads our file with the same values."""
    mavwp = pytest.importorskip("pymavlink.mavwp")
    items = [
        MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=500.0),
        MissionItem(seq=1, frame=MavFrame.GLOBAL_RELATIVE_ALT_INT, command=MavCmd.NAV_TAKEOFF, param1=15.0, x=470000000, y=80000000, z=100.0),
        MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_TIME, param1=33.0, param3=80.0, param4=1.0, x=470100001, y=80000002, z=600.5),
        MissionItem(seq=3, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0, param4=math.nan, x=470212345, y=80154321, z=700.125),
        MissionItem(seq=4, frame=MavFrame.MISSION, command=MavCmd.DO_CHANGE_SPEED, param2=22.5, param3=-1.0),
        MissionItem(seq=5, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_TURNS, param1=2.0, param3=-120.0, x=470000001, y=80000001, z=650.0),
        MissionItem(seq=6, frame=MavFrame.MISSION, command=MavCmd.DO_JUMP, param1=3.0, param2=1.0),
        MissionItem(seq=7, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, param3=80.0, x=470300000, y=80300000, z=600.0),
        MissionItem(seq=8, frame=MavFrame.MISSION, command=MavCmd.DO_FLIGHTTERMINATION, param1=1.0),
    ]
    path = tmp_path / "m.waypoints"
    qgc.save(path, items)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(items)
    for it in items:
        w = loader.wp(it.seq)
        frame = QGC_FRAMES.get(it.frame, it.frame)  # 0 for GLOBAL_INT, 3 for GLOBAL_RELATIVE_ALT_INT, 2 (MISSION) kept
        assert (w.seq, w.current, w.frame, w.command, w.autocontinue) == (it.seq, it.current, frame, it.command, it.autocontinue)
        for name in ("param1", "param2", "param3", "param4", "z"):
            a, b = struct.unpack("<f", struct.pack("<f", getattr(w, name)))[0], getattr(it, name)
            assert (math.isnan(a) and math.isnan(b)) or a == b, (it.seq, name)
        assert round(w.x * 1e7) == it.x and round(w.y * 1e7) == it.y


def test_plan_structure_is_qgroundcontrols() -> None:
    """Home goes to plannedHomePosition, items are SimpleItems with 7 params (lat/lon degrees, NaN as null), in the frame
    QGroundControl writes (0 for AMSL; the _INT frame avops sends in avops_frame) and the altitude mode of every item."""
    items = [
        MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=500.0),
        MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0, param4=math.nan, x=470012345, y=80000000, z=650.0),
    ]
    plan = qgc.write_plan(items, Flavor.ARDUPILOT)
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert plan["mission"]["firmwareType"] == 3 and plan["mission"]["vehicleType"] == 1 and plan["mission"]["version"] == 2
    assert plan["mission"]["plannedHomePosition"] == [47.0, 8.0, 500.0]
    (entry,) = plan["mission"]["items"]
    assert entry["type"] == "SimpleItem" and entry["command"] == 16 and entry["frame"] == 0 and entry["doJumpId"] == 1
    assert entry["avops_frame"] == 5 and plan["mission"]["globalPlanAltitudeMode"] == 2
    assert plan["mission"]["cruiseSpeed"] == qgc.DEFAULT_CRUISE_SPEED_M_S
    relative = qgc.write_plan([items[0], replace(items[1], frame=MavFrame.GLOBAL_RELATIVE_ALT_INT)], Flavor.ARDUPILOT)
    assert (relative["mission"]["items"][0]["frame"], relative["mission"]["globalPlanAltitudeMode"]) == (3, 1)
    mixed = qgc.write_plan([*items, replace(items[1], seq=2, frame=MavFrame.GLOBAL_TERRAIN_ALT_INT)], Flavor.ARDUPILOT)
    assert [it["AltitudeMode"] for it in mixed["mission"]["items"]] == [2, 4] and mixed["mission"]["globalPlanAltitudeMode"] == 0
    with pytest.raises(MissionError, match="a PX4 mission needs its home"):
        qgc.write_plan(items[1:], Flavor.PX4)
    assert entry["params"] == [0.0, 50.0, 0.0, None, 47.0012345, 8.0, 650.0]
    assert entry["AltitudeMode"] == 2 and entry["autoContinue"] is True


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "expected 'QGC WPL 110'"),
        ("QGC WPL 100\n", "expected 'QGC WPL 110'"),
        ("QGC WPL 110\n0\t0\t5\t16\n", "line 2: expected 12 columns, found 4"),
        ("QGC WPL 110\n0\t0\t5\tX\t0\t0\t0\t0\t47\t8\t500\t1\n", "line 2: expected integers"),
        ("QGC WPL 110\n0\t0\t5\t16\t0\t0\t0\tabc\t47\t8\t500\t1\n", "line 2: expected numbers"),
        ("QGC WPL 110\n0\t0\t5\t16\t0\t0\t0\t0\tinf\t8\t500\t1\n", "line 2: column 9"),
        ("QGC WPL 110\n0\t0\t5\t16\t0\t0\t0\t1e39\t47\t8\t500\t1\n", "line 2: mission item 0: param4"),
        ("QGC WPL 110\n70000\t0\t5\t16\t0\t0\t0\t0\t47\t8\t500\t1\n", "seq: expected 0..65535"),
    ],
)
def test_bad_wpl_files_name_the_line(text: str, message: str) -> None:
    """Malformed WPL files raise MissionFileError (exit 2) naming the line and what was expected."""
    with pytest.raises(qgc.MissionFileError, match=message) as info:
        qgc.read_wpl(text, "f.waypoints")
    assert info.value.exit_code == 2


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"fileType": "Fence"}, "fileType: expected 'Plan'"),
        ({"fileType": "Plan"}, "mission: expected an object"),
        ({"fileType": "Plan", "mission": {"items": [], "firmwareType": 3}}, "plannedHomePosition"),
        ({"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}], "firmwareType": 12}}, r"items\[0\].type"),
        ({"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "params": [0] * 6}], "firmwareType": 12}}, r"items\[0\].params"),
        ({"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "params": [0] * 7, "command": "16", "frame": 3}], "firmwareType": 12}}, r"items\[0\].command"),
        ({"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "params": [0, 0, 0, "x", 0, 0, 0], "command": 16, "frame": 3}], "firmwareType": 12}}, r"items\[0\].params\[3\]"),
    ],
)
def test_bad_plan_files_name_the_field(data: dict, message: str) -> None:
    """Malformed .plan files raise MissionFileError naming the JSON field path."""
    with pytest.raises(qgc.MissionFileError, match=message):
        qgc.read_plan(data, "f.plan")


def test_import_cli_reads_both_formats_back(tmp_path: Path) -> None:
    """`avops import` of a .plan and a .waypoints gives the mission JSON of the same items (the .waypoints in QGroundControl's
    frames, 0 for GLOBAL_INT); bad files exit 2."""
    items = [
        MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=500.0),
        MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_TIME, param1=7.25, param3=80.0, param4=1.0, x=470000000, y=80000000, z=600.0),
        MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0, x=470054321, y=80012345, z=730.0),
        MissionItem(seq=3, frame=MavFrame.MISSION, command=MavCmd.DO_FLIGHTTERMINATION, param1=1.0),
    ]
    qgc.save(tmp_path / "uav1.plan", items)
    qgc.save(tmp_path / "uav2.waypoints", items)
    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "mission", "import", str(tmp_path / "uav1.plan"), str(tmp_path / "uav2.waypoints"),
                        "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    back, flavor = qgc.read_mission_json(json.loads(out.read_text()))
    assert flavor is Flavor.ARDUPILOT and _same(back["uav1"], items) and _same(back["uav2"], _qgc_frames(items))
    (tmp_path / "bad.waypoints").write_text("QGC WPL 110\n1 2 3\n")
    r = subprocess.run([sys.executable, "-m", "mission", "import", str(tmp_path / "bad.waypoints"), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "bad.waypoints: line 2: expected 12 columns, found 3" in r.stderr
    assert "Traceback" not in r.stderr


def test_export_cli_writes_both_files_per_vehicle_and_import_reads_them_back(tmp_path: Path) -> None:
    """`avops export` of the paper plan writes <vehicle>.plan and .waypoints; both import back to the missions dispatch builds
    (the .plan exactly, through its avops_frame key; the .waypoints in QGroundControl's frames)."""
    from mission.items import build_missions
    from mission.scenario import load_scenario

    scenario = ROOT / "examples" / "paper.toml"
    plan = {
        **EMPTY_PLAN, "status": "optimal", "tasks": [], "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 3.5}, {"vehicle": 3, "delay": 0.0}],
        "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 70.0}, {"target": 1, "task": "attack", "time": 120.0}], "end": "attack"},
                   {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 130.0}], "end": "sink"},
                   {"vehicle": 3, "visits": [], "end": "sink"}],
    }
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    out = tmp_path / "files"
    r = subprocess.run([sys.executable, "-m", "mission", "export", str(tmp_path / "plan.json"), "--scenario", str(scenario), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["uav1.plan", "uav1.waypoints", "uav2.plan", "uav2.waypoints", "uav3.plan", "uav3.waypoints"]
    from mission.items import AttackEnd, MissionOptions

    # what export writes by default: the attack ends in a loiter, home on the lowest ground of the scenario
    scen = load_scenario(scenario)
    expected = build_missions(fleet_plan(plan, scen), scen, MissionOptions(attack_end=AttackEnd.LOITER, home_alt_m={v.name: 400.0 for v in scen.vehicles}))
    for name, vm in expected.items():
        for suffix in (".plan", ".waypoints"):
            items, flavor = qgc.load(out / f"{name}{suffix}")
            want = list(vm.items) if suffix == ".plan" else _qgc_frames(list(vm.items))
            assert flavor is Flavor.ARDUPILOT and _same(items, want), (name, suffix)
    r = subprocess.run([sys.executable, "-m", "mission", "export", str(tmp_path / "plan.json"), "--scenario", str(scenario), "--out", str(out),
                        "--format", "kml"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "expected a comma-separated list of qgc-plan, wpl" in r.stderr
