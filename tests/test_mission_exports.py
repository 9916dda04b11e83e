"""Pins what `avops export` writes against what QGroundControl, MAVProxy/Mission Planner and the autopilots take:
WPL 110 read by pymavlink's mavwp (line 0 home), .plan against QGroundControl's plan-file rules, ArduPlane SITL
accepting an exported default file unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dynamics.aircraft import get_aircraft
# mavwp loads mavutil, which picks its dialect once, from MAVLINK20: the vehicle tests' client sets it first, so that
# mavutil speaks MAVLink 2 whichever test file pytest collects first
import mavlink_client  # noqa: F401
from tests.plans import EMPTY_PLAN
from mission import qgc
from pymavlink import mavwp  # isort: skip
from mission.cli import main
from mission.items import MavCmd, MavFrame
from mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"
PLAN = {
    **EMPTY_PLAN, "status": "optimal", "tasks": [], "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 3.5}, {"vehicle": 3, "delay": 0.0}],
    "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 70.0}, {"target": 1, "task": "attack", "time": 120.0}], "end": "attack"},
               {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 130.0}], "end": "sink"},
               {"vehicle": 3, "visits": [], "end": "sink"}],
}
# QGroundControl's AltMode of an item's frame in a plan: relative 1, AMSL 2 (QGroundControlQmlGlobal.AltMode)
QGC_ALT_MODE = {MavFrame.GLOBAL: 2, MavFrame.GLOBAL_RELATIVE_ALT: 1}


def export(tmp_path: Path, capsys: pytest.CaptureFixture, scenario: Path, plan: dict, *args: str) -> tuple[int, str, str]:
    """`avops export` in this process (its exit code, stdout, stderr)."""
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    with pytest.raises(SystemExit) as info:
        main(["export", str(tmp_path / "plan.json"), "--scenario", str(scenario), "--out", str(tmp_path / "out"), *args])
    out, err = capsys.readouterr()
    return info.value.code, out, err


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
@pytest.mark.parametrize("frame", ["amsl", "relative"])
def test_exports_follow_qgroundcontrol_and_mavproxy_rules(tmp_path: Path, capsys: pytest.CaptureFixture, flavor: str, frame: str) -> None:
    """Home right for the flavour, QGroundControl's frames (in both files) and altitude modes, the aircraft's cruise speed, no
    DO_FLIGHTTERMINATION by default, no altitude below home; the .waypoints (mavwp) and the .plan hold the same items."""
    code, _, err = export(tmp_path, capsys, PAPER, PLAN, "--flavor", flavor, "--frame", frame)
    assert code == 0, err
    scen = load_scenario(PAPER)
    home_alt = min(t.position.alt_m for t in scen.targets)  # airborne starts: the lowest ground the scenario names
    assert home_alt == 400.0
    for v in scen.vehicles:
        loader = mavwp.MAVWPLoader()
        count = loader.load(str(tmp_path / "out" / f"{v.name}.waypoints"))
        wps = [loader.wp(i) for i in range(count)]
        # line 0 is home for QGroundControl and Mission Planner, whatever the firmware
        assert (wps[0].seq, wps[0].command, wps[0].frame) == (0, MavCmd.NAV_WAYPOINT, MavFrame.GLOBAL)
        assert (wps[0].x, wps[0].y, wps[0].z) == (pytest.approx(v.position.lat_deg, abs=1e-7), pytest.approx(v.position.lon_deg, abs=1e-7), home_alt)
        assert [w.seq for w in wps] == list(range(count))
        assert MavCmd.DO_FLIGHTTERMINATION not in [w.command for w in wps]
        located = [w for w in wps[1:] if w.command != MavCmd.DO_JUMP]
        # QGroundControl's frames, as in the .plan: it reads any other frame of a .waypoints line (the _INT ones
        # avops sends) as relative to home, and Mission Planner has no altitude mode for them
        assert {w.frame for w in located} == {MavFrame.GLOBAL if frame == "amsl" else MavFrame.GLOBAL_RELATIVE_ALT}
        assert all(w.z > 0 for w in located)

        plan = json.loads((tmp_path / "out" / f"{v.name}.plan").read_text())
        assert (plan["fileType"], plan["version"], plan["groundStation"]) == ("Plan", 1, "QGroundControl")
        m = plan["mission"]
        assert (m["version"], m["vehicleType"], m["firmwareType"]) == (2, 1, 3 if flavor == "ardupilot" else 12)
        assert m["plannedHomePosition"] == [pytest.approx(v.position.lat_deg, abs=1e-7), pytest.approx(v.position.lon_deg, abs=1e-7), home_alt]
        assert m["cruiseSpeed"] == get_aircraft(v.aircraft).cruise_tas_m_s
        want_frame = MavFrame.GLOBAL if frame == "amsl" else MavFrame.GLOBAL_RELATIVE_ALT
        assert m["globalPlanAltitudeMode"] == QGC_ALT_MODE[want_frame]
        assert [it["doJumpId"] for it in m["items"]] == list(range(1, len(m["items"]) + 1))
        for it, w in zip(m["items"], wps[1:], strict=True):
            assert it["type"] == "SimpleItem" and isinstance(it["autoContinue"], bool) and len(it["params"]) == 7
            assert it["frame"] == w.frame == want_frame and it["AltitudeMode"] == QGC_ALT_MODE[want_frame]
            assert it["Altitude"] == it["params"][6] == pytest.approx(w.z, abs=1e-3)
            assert (it["command"], it["params"][4], it["params"][5]) == (w.command, pytest.approx(w.x, abs=1e-7), pytest.approx(w.y, abs=1e-7))
        # the attacker ends on a loiter over the target at attack height
        if v.name == "uav1":
            assert m["items"][-1]["command"] == MavCmd.NAV_LOITER_UNLIM
            assert m["items"][-1]["params"][6] == pytest.approx(430.0 - (home_alt if frame == "relative" else 0.0), abs=1.0)


def test_export_flags_take_the_forms_dispatch_takes(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """--attack-end terminate writes the termination; --on-ground yes a takeoff first, no is refused for a vehicle on the ground."""
    code, _, err = export(tmp_path, capsys, PAPER, PLAN, "--attack-end", "terminate", "--on-ground", "yes", "--format", "wpl")
    assert code == 0, err
    items, _ = qgc.load(tmp_path / "out" / "uav1.waypoints")
    assert (items[1].command, items[-1].command) == (MavCmd.NAV_TAKEOFF, MavCmd.DO_FLIGHTTERMINATION)
    grounded = tmp_path / "g.toml"
    grounded.write_text(PAPER.read_text().replace('heading_deg = 90\n', 'heading_deg = 90\non_ground = true\n', 1))
    code, _, err = export(tmp_path, capsys, grounded, PLAN, "--on-ground", "no")
    assert code == 2 and "--on-ground no: " in err and "vehicles[0].on_ground is true (uav1 starts on the ground at its home)" in err
    code, _, err = export(tmp_path, capsys, PAPER, PLAN, "--on-ground", "maybe")
    assert code == 2 and "'maybe' is not one of 'auto', 'yes', 'no'" in err


@pytest.mark.sitl
@pytest.mark.slow
def test_arduplane_sitl_takes_the_default_export_unchanged(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The default export (ArduPilot, AMSL, attack end auto) uploads to ArduPlane SITL as written: the .waypoints as MAVProxy
    loads it, the .plan as QGroundControl reads it (frames 0/3, avops's own keys ignored); both read back as stored."""
    from mission.dispatch import Dispatcher
    from mission.sitl import SitlHome, start_sitl

    scenario = tmp_path / "s.toml"
    scenario.write_text(PAPER.read_text())
    code, _, err = export(tmp_path, capsys, scenario, PLAN)
    assert code == 0, err
    for_qgc = json.loads((tmp_path / "out" / "uav1.plan").read_text())
    for item in for_qgc["mission"]["items"]:
        for key in [k for k in item if k.startswith("avops_")]:
            del item[key]
    (tmp_path / "qgc.plan").write_text(json.dumps(for_qgc))
    with start_sitl(SitlHome(47.0, 7.951352, 400.0, 90.0), speedup=10.0) as sp, Dispatcher() as d:
        d.connect("uav1", sp.address, timeout_s=30)
        for path in (tmp_path / "out" / "uav1.waypoints", tmp_path / "qgc.plan"):
            items, _ = qgc.load(path)
            assert MavCmd.DO_FLIGHTTERMINATION not in [it.command for it in items]
            d.upload("uav1", items)
            back = d.verify("uav1", items)
            assert len(back) == len(items), path
