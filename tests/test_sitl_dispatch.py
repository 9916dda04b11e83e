"""Pins dispatch on a real autopilot: two ArduPlane 4.5.6 SITL instances flown by `avops dispatch --start` to the end of their missions."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.plans import EMPTY_PLAN, fleet_plan, scenario_of
from mission import link as mavlink
from mission.dispatch import DispatchError, Dispatcher, UploadError
from mission.errors import MissionError
from mission.items import AltFrame, AttackEnd, MavCmd, MavFrame, MissionItem, MissionOptions, RoleKind, build_missions
from mission.scenario import parse_scenario
from mission.sitl import SitlHome, start_fleet, start_sitl

pytestmark = [pytest.mark.sitl, pytest.mark.slow]

SCENARIO = """
name = "sitl-two"
[tasks]
classify_agl_m = 100
attack_agl_m = 40
verify_agl_m = 100
altitude_step_m = 20
sink = {lat_deg = 47.0, lon_deg = 8.006, alt_m = 600}
[[vehicles]]
name = "uav1"
aircraft = "c172p"
position = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 600}
heading_deg = 0
[[vehicles]]
name = "uav2"
aircraft = "c172p"
position = {lat_deg = 47.0, lon_deg = 8.003, alt_m = 600}
heading_deg = 0
[[targets]]
name = "t1"
position = {lat_deg = 47.005, lon_deg = 8.0015, alt_m = 500}
"""
# one target, two vehicles: uav1 classifies and attacks, uav2 departs 10 s later and verifies
PLAN = {
    **EMPTY_PLAN, "status": "optimal", "objective": 60.0, "makespan": 60.0,
    "tasks": [{"target": 1, "task": "classify", "vehicle": 1, "time": 30.0, "time_fuzzy": [30.0, 30.0, 30.0]},
              {"target": 1, "task": "attack", "vehicle": 1, "time": 50.0, "time_fuzzy": [50.0, 50.0, 50.0]},
              {"target": 1, "task": "verify", "vehicle": 2, "time": 60.0, "time_fuzzy": [60.0, 60.0, 60.0]}],
    "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 10.0}],
    "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 30.0},
                                         {"target": 1, "task": "attack", "time": 50.0}], "end": "attack"},
               {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 60.0}], "end": "sink"}],
}


@pytest.fixture(scope="module")
def sitls():
    fleet = start_fleet([SitlHome(47.0, 8.0, 500.0, 0.0), SitlHome(47.0, 8.003, 500.0, 0.0)], speedup=10.0)
    try:
        yield fleet
    finally:
        for p in fleet:
            p.stop()
    assert all(not p.running() for p in fleet)


def test_dispatch_start_flies_both_sitl_planes_to_the_end(sitls, tmp_path: Path) -> None:
    """Both planes take off first, arm in AUTO, pass every item in order, one ends expended over the target, one in the sink.

    Home-relative altitudes (`--frame relative`): home comes from HOME_POSITION, set at the first GPS fix.
    """
    (tmp_path / "s.toml").write_text(SCENARIO)
    (tmp_path / "plan.json").write_text(json.dumps(PLAN))
    r = subprocess.run(
        [sys.executable, "-m", "mission", "dispatch", str(tmp_path / "plan.json"), "--scenario", str(tmp_path / "s.toml"),
         "--vehicle", f"uav1={sitls[0].address}", "--vehicle", f"uav2={sitls[1].address}", "--start", "--json", "--frame", "relative",
         "--timeout-s", "240"],
        capture_output=True, text=True, timeout=360,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    events = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    by = {n: [e for e in events if e["vehicle"] == n] for n in ("uav1", "uav2")}
    for name, evs in by.items():
        kinds = [e["kind"] for e in evs]
        # protocol: uploaded (and verified: the command exits non-zero otherwise), armed, AUTO, started
        assert kinds.index("uploaded") < kinds.index("armed") < kinds.index("started"), name
        assert any(e["kind"] == "mode" and e["text"] == "AUTO" for e in evs), name
        # the takeoff item first: the mission clock starts when item 1 (NAV_TAKEOFF) is done
        clock = [e for e in evs if e["kind"] == "clock_start"]
        assert len(clock) == 1 and clock[0]["seq"] == 1 and clock[0]["time_s"] == 0.0, name
        assert clock[0]["text"] == "airborne after takeoff"
        # every item passed exactly once, in order, to the last one
        passed = [e["seq"] for e in evs if e["kind"] == "item_passed"]
        assert passed == list(range(len(passed))), (name, passed)
        assert kinds.index("clock_start") < kinds.index("arrived")
        assert all(e["time_s"] >= 0 for e in evs if e["kind"] == "task_done")
        assert [e["seq"] for e in evs if e["kind"] == "arrived"] == [passed[-1]]
    # the missions as the flight geometry builds them for planes on the ground at 500 m (home, takeoff, the
    # waypoints of each leg; the attack's waypoint, then a loiter over the target: no termination in ArduPilot
    # missions; or the sink loiter), every item passed
    built = build_missions(fleet_plan(PLAN, parse_scenario(SCENARIO)), parse_scenario(SCENARIO), MissionOptions(
        frame=AltFrame.RELATIVE, on_ground=True, home_alt_m={"uav1": 500.0, "uav2": 500.0}, attack_end=AttackEnd.LOITER))
    tasks = {n: [(r.task.label, k) for k, r in enumerate(vm.roles) if r.kind is RoleKind.TASK] for n, vm in built.items()}
    last = {n: len(vm.items) - 1 for n, vm in built.items()}
    assert built["uav1"].items[-1].command == MavCmd.NAV_LOITER_UNLIM and built["uav1"].roles[-1].kind is RoleKind.TERMINATE
    assert [e["seq"] for e in by["uav1"] if e["kind"] == "item_passed"] == list(range(last["uav1"] + 1))
    assert [(e["task"], e["seq"]) for e in by["uav1"] if e["kind"] == "task_done"] == tasks["uav1"]
    assert [t for t, _ in tasks["uav1"]] == ["classify", "attack"]
    assert any("no flight termination" in e["text"] for e in by["uav1"] if e["kind"] == "text")
    assert "expended" in [e["kind"] for e in by["uav1"]]
    assert [e["seq"] for e in by["uav2"] if e["kind"] == "item_passed"] == list(range(last["uav2"] + 1))
    assert [(e["task"], e["seq"]) for e in by["uav2"] if e["kind"] == "task_done"] == tasks["uav2"]
    assert [t for t, _ in tasks["uav2"]] == ["verify"]
    assert "in_sink" in [e["kind"] for e in by["uav2"]]
    # the attack loiter is over the target at attack height (500 + 40 m), within 15 m
    arrived = next(e for e in by["uav1"] if e["kind"] == "arrived")
    assert abs(arrived["alt_m"] - 540.0) <= 15.0


class _Watcher(threading.Thread):
    """Records a SITL plane's GLOBAL_POSITION_INT (time_boot_ms, lat, lon, alt AMSL) from its second MAVLink port.

    It reads all the while: ArduPlane SITL stops its clock when a connected client stops reading.
    """

    def __init__(self, address: str) -> None:
        super().__init__(daemon=True)
        self.address = address
        self.track: list[tuple[int, float, float, float]] = []
        self._done = threading.Event()

    def run(self) -> None:
        link = None
        while link is None and not self._done.is_set():
            try:
                link = mavlink.open_link(self.address, src_system=250)
            except (OSError, MissionError):  # SERIAL1 opens once the instance boots
                self._done.wait(0.2)
        asked = False
        while link is not None and not self._done.is_set() and not link.closed:
            try:
                msgs = link.poll(0.05)
            except MissionError:  # the instance is gone
                break
            for msg in msgs:
                if msg.get_type() == "HEARTBEAT" and not asked:
                    link.send_message("COMMAND_LONG", target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent(),
                                      command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, param1=mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                      param2=50_000)
                    asked = True
                elif msg.get_type() == "GLOBAL_POSITION_INT":
                    self.track.append((msg.time_boot_ms, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0))
        if link is not None:
            link.close()

    def stop(self) -> None:
        self._done.set()
        self.join(timeout=10.0)


GROUND_SCENARIO = """
name = "sitl-ground"
[tasks]
classify_agl_m = 100
attack_agl_m = 40
verify_agl_m = 100
altitude_step_m = 20
takeoff_agl_m = 80
sink = {lat_deg = 47.0, lon_deg = 8.006, alt_m = 600}
[[vehicles]]
name = "uav1"
aircraft = "c172p"
position = {lat_deg = 47.0, lon_deg = 8.0, alt_m = 500}
heading_deg = 0
on_ground = true
[[vehicles]]
name = "uav2"
aircraft = "c172p"
position = {lat_deg = 47.0, lon_deg = 8.003, alt_m = 500}
heading_deg = 0
on_ground = true
[[targets]]
name = "t1"
position = {lat_deg = 47.005, lon_deg = 8.0015, alt_m = 500}
"""


def test_planes_on_the_ground_at_their_home_take_off_and_fly_the_mission(tmp_path: Path) -> None:
    """`on_ground = true` at the ground altitude (the issue's case): each takes off to home + takeoff_agl_m, passes its
    first task within 50 m of the target and 15 m of its height, and goes on to the end of its mission (AMSL frame)."""
    from dynamics.geodesy import inverse_deg

    (tmp_path / "s.toml").write_text(GROUND_SCENARIO)
    (tmp_path / "plan.json").write_text(json.dumps(PLAN))
    fleet = start_fleet([SitlHome(47.0, 8.0, 500.0, 0.0), SitlHome(47.0, 8.003, 500.0, 0.0)], speedup=10.0)
    watchers = [_Watcher(p.watch_address) for p in fleet]
    try:
        for w in watchers:
            w.start()
        r = subprocess.run(
            [sys.executable, "-m", "mission", "dispatch", str(tmp_path / "plan.json"), "--scenario", str(tmp_path / "s.toml"),
             "--vehicle", f"uav1={fleet[0].address}", "--vehicle", f"uav2={fleet[1].address}", "--start", "--json", "--timeout-s", "240"],
            capture_output=True, text=True, timeout=360,
        )
    finally:
        for w in watchers:
            w.stop()
        for p in fleet:
            p.stop()
    tracks = {"uav1": watchers[0].track, "uav2": watchers[1].track}
    assert r.returncode == 0, r.stderr[-3000:]
    assert "uav1: " in r.stderr and "(takeoff first)" in r.stderr
    events = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    # planned first task heights: classify 500 + 100 (slot 1), verify 500 + 100 + 20 (slot 2); the takeoffs end at 580 m
    first_task = {"uav1": ("classify", 600.0), "uav2": ("verify", 620.0)}
    for name, (task, planned_alt_m) in first_task.items():
        evs = [e for e in events if e["vehicle"] == name]
        kinds = [e["kind"] for e in evs]
        clock = [e for e in evs if e["kind"] == "clock_start"]
        assert len(clock) == 1 and clock[0]["seq"] == 1 and clock[0]["text"] == "airborne after takeoff", name
        # off the ground: the takeoff is done at least 80 m up (ArduPlane calls it done a few metres short of its
        # altitude), and not above the first task (it climbs to the first location item when that is higher)
        assert 570.0 <= clock[0]["alt_m"] <= planned_alt_m + 15.0, (name, clock[0])
        done = [e for e in evs if e["kind"] == "task_done"]
        assert done and done[0]["task"] == task, (name, done)
        # its track (20 Hz of simulated time) before the task was done: the closest pass to the target and its height
        t_done_ms = done[0]["vehicle_time_s"] * 1000.0
        track = [(inverse_deg(lat, lon, 47.005, 8.0015).distance_m, alt) for t_ms, lat, lon, alt in tracks[name] if t_ms <= t_done_ms + 500]
        assert track and min(a for _, a in track) < 505.0, name  # it was on the ground
        dist_m, alt_m = min(track)
        assert dist_m <= 50.0 and abs(alt_m - planned_alt_m) <= 15.0, (name, dist_m, alt_m)
        passed = [e["seq"] for e in evs if e["kind"] == "item_passed"]
        assert passed == list(range(len(passed))) and kinds.index("clock_start") < kinds.index("task_done"), (name, passed)
    assert "expended" in [e["kind"] for e in events if e["vehicle"] == "uav1"]
    assert "in_sink" in [e["kind"] for e in events if e["vehicle"] == "uav2"]


def test_refusals_name_vehicle_item_and_ack_code() -> None:
    """ArduPlane's MISSION_ACK refusals become UploadError with the item and the code; a good mission reads back as stored."""
    # its own instance: ArduPlane SITL often stops its clock for good once a client has disconnected,
    # so an instance is not reused after `avops dispatch` closed its link
    with start_sitl(SitlHome(47.0, 8.003, 500.0, 0.0), speedup=10.0) as sp, Dispatcher() as d:
        try:
            d.connect("uav2", sp.address, timeout_s=30)
        except DispatchError as exc:
            pytest.fail(f"{exc}; SITL log: {sp.log_text()[-1500:]}")
        home = MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80030000, z=500.0)
        wp = MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0, x=470010000, y=80030000, z=600.0)
        bad_lat = MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=950000000, y=80030000, z=600.0)
        # what the autopilot said meanwhile follows (at boot its EKF messages may come during the upload)
        with pytest.raises(UploadError, match=r"vehicle uav2: upload refused at item 2 \(NAV_WAYPOINT\): MISSION_ACK MAV_MISSION_INVALID_PARAM5_X \(10\)"
                                              r"(; autopilot says: .*)?$") as info:
            d.upload("uav2", [home, wp, bad_lat])
        assert (info.value.vehicle, info.value.seq, info.value.result) == ("uav2", 2, 10)
        term = MissionItem(seq=2, frame=MavFrame.MISSION, command=MavCmd.DO_FLIGHTTERMINATION, param1=1.0)
        with pytest.raises(UploadError, match=r"item 2 \(DO_FLIGHTTERMINATION\): MISSION_ACK MAV_MISSION_UNSUPPORTED \(3\)"):
            d.upload("uav2", [home, wp, term])
        nan_loiter = MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, param4=math.nan,
                                 x=470020000, y=80030000, z=600.0)
        with pytest.raises(UploadError, match=r"item 2 \(NAV_LOITER_UNLIM\): MISSION_ACK MAV_MISSION_INVALID_PARAM4 \(9\)"):
            d.upload("uav2", [home, wp, nan_loiter])  # ArduPilot allows NaN in param4 of waypoints, not of loiters
        loiter = MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, param3=-90.5,
                             x=470020000, y=80030000, z=600.123)
        wp_nan = MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param1=3.0, param2=50.7, param4=math.nan,
                             x=470010000, y=80030000, z=600.0)
        d.upload("uav2", [home, wp_nan, loiter])
        back = d.verify("uav2", [home, wp_nan, loiter])
        # what ArduPlane keeps: radius as an integer with its sign, altitude in centimetres, frame without _INT;
        # a waypoint keeps its acceptance radius as a whole metre and drops hold time and yaw
        assert (back[2].param3, back[2].frame, back[2].z) == (-90.0, MavFrame.GLOBAL, pytest.approx(600.12, abs=1e-4))
        assert back[1].params() == (0.0, 50.0, 0.0, 0.0)
        # the plan's mission in home-relative altitudes, takeoff first, verifies too (frames come back without _INT)
        scenario = scenario_of({"vehicles": [{"name": "uav2", "aircraft": "c172p", "position": {"lat_deg": 47.0, "lon_deg": 8.003, "alt_m": 600.0}}],
                                "targets": [{"name": "t1", "position": {"lat_deg": 47.005, "lon_deg": 8.0015, "alt_m": 500.0}}],
                                "tasks": {"sink": {"lat_deg": 47.0, "lon_deg": 8.006, "alt_m": 600.0}}})
        plan = {"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "verify", "time": 60.0}], "end": "sink"}]}
        # home as `avops dispatch` takes it for a vehicle on the ground: HOME_POSITION, set at the GPS fix
        assert d.home_alt_m("uav2") == pytest.approx(500.0, abs=0.5)
        vm = build_missions(fleet_plan(plan, scenario), scenario, MissionOptions(frame=AltFrame.RELATIVE, on_ground=True, home_alt_m={"uav2": 500.0}))["uav2"]
        d.upload_and_verify("uav2", vm)
        back = d.download("uav2")
        assert [it.frame for it in back[1:]] == [MavFrame.GLOBAL_RELATIVE_ALT] * (len(vm.items) - 1)
        assert [it.z for it in back[1:]] == [it.z for it in vm.items[1:]]
        # the takeoff climbs to the verify height (500 + 200 m, above home + 100 m); the sink loiter is at 600 m
        assert (back[1].command, back[1].z, back[-1].command, back[-1].z) == (MavCmd.NAV_TAKEOFF, 200.0, MavCmd.NAV_LOITER_UNLIM, 100.0)


def test_sitl_instances_are_always_stopped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """stop() leaves no process and no temp dir; a missing binary is a SitlError naming the path."""
    import os

    from mission.sitl import SitlError

    sp = start_sitl(SitlHome(47.0, 8.0, 500.0, 0.0), speedup=5.0)
    pid, workdir = sp.pid, sp.workdir
    assert sp.running() and workdir.is_dir()
    sp.stop()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert not workdir.exists()
    monkeypatch.setenv("AVOPS_SITL_DIR", str(tmp_path))
    with pytest.raises(SitlError, match=f"ArduPlane SITL not found: expected an executable {tmp_path}/arduplane"):
        start_sitl(SitlHome(47.0, 8.0, 500.0, 0.0))
