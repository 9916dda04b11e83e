"""Pins dispatch against `avops vehicle` processes: the paper plan flown to its end, lossy and signed links, clear errors."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.plans import fleet_plan
from mission import link as mavlink
from mission.dispatch import DispatchError, Dispatcher, UploadError
from mission.fleet import Fleet, VehicleSpec
from mission.items import MavCmd, MavFrame, MissionItem, build_missions

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"
KEY = "ab" * 32


class _Vehicles:
    """`avops vehicle` processes listening on free ports; always stopped."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []
        self.addresses: list[str] = []

    def start(self, *args: str) -> str:
        proc = subprocess.Popen(
            [sys.executable, "-m", "mission", "vehicle", "--listen", "tcp:127.0.0.1:0", "--parent-pid", str(os.getpid()), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        self.procs.append(proc)
        line = proc.stdout.readline() if proc.stdout else ""
        if not line.startswith("listening "):
            proc.kill()
            raise AssertionError(f"avops vehicle did not start: {line!r} {proc.stderr.read() if proc.stderr else ''}")
        address = line.split()[1]
        self.addresses.append(address)
        return address

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@pytest.fixture
def vehicles() -> Iterator[_Vehicles]:
    v = _Vehicles()
    try:
        yield v
    finally:
        v.stop()


def _run(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, timeout=timeout_s, cwd=ROOT)


@pytest.mark.slow
def test_paper_plan_flies_on_three_avops_vehicles(tmp_path: Path) -> None:
    """`avops times` + `avops plan` of examples/paper.toml, dispatched with --start: every vehicle passes its items in order and ends expended or in the sink."""
    from mission.scenario import load_scenario

    table, plan = tmp_path / "t.json", tmp_path / "plan.json"
    r = _run("times", str(PAPER), "--out", str(table))
    assert r.returncode == 0, r.stderr
    r = _run("plan", str(table), "--json", "--out", str(plan))
    assert r.returncode == 0, r.stderr
    plan_data = json.loads(plan.read_text())
    scen = load_scenario(PAPER)
    specs = [VehicleSpec(name=v.name, lat_deg=v.position.lat_deg, lon_deg=v.position.lon_deg, alt_m=v.position.alt_m,
                         heading_deg=v.heading_deg, sysid=k, aircraft=v.aircraft) for k, v in enumerate(scen.vehicles, start=1)]
    with Fleet(specs, speedup=25.0) as fleet:
        args = [a for name, fv in fleet.vehicles.items() for a in ("--vehicle", f"{name}={fv.address}")]
        r = _run("dispatch", str(plan), "--scenario", str(PAPER), *args, "--start", "--json", "--timeout-s", "150", timeout_s=240)
    assert r.returncode == 0, r.stderr[-3000:]
    events = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    ends = {}
    for route in plan_data["routes"]:
        name = scen.vehicles[route["vehicle"] - 1].name
        evs = [e for e in events if e["vehicle"] == name]
        kinds = [e["kind"] for e in evs]
        assert kinds.index("uploaded") < kinds.index("started") < kinds.index("clock_start"), name
        passed = [e["seq"] for e in evs if e["kind"] == "item_passed"]
        # every item of the mission as the flight geometry builds it (home, the waypoints of each task's leg,
        # then termination or sink loiter), passed once, in order
        n_items = len(build_missions(fleet_plan(plan_data, scen), scen)[name].items)
        assert passed == list(range(n_items)), (name, passed)
        done = [(e["target"], e["task"]) for e in evs if e["kind"] == "task_done"]
        assert done == [(scen.targets[v["target"] - 1].name, v["task"]) for v in route["visits"]], name
        ends[name] = "expended" if "expended" in kinds else "sink" if "in_sink" in kinds else None
        assert ends[name] == ("expended" if route["end"] == "attack" else "sink"), name
        if route["end"] == "attack":
            # the vehicle itself says it terminated: HEARTBEAT in MAV_STATE_FLIGHT_TERMINATION, disarmed
            assert "disarmed" in kinds[kinds.index("started"):], name
    assert sorted(ends.values()).count("expended") == 1  # one target, one perishable attacker


def _mission(n: int) -> list[MissionItem]:
    items = [MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=600.0)]
    for s in range(1, n):
        items.append(MissionItem(seq=s, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0,
                                 x=470000000 + 1000 * s, y=80000000 + 777 * s, z=600.0 + 0.25 * s))
    return items


def test_upload_survives_a_lossy_link(vehicles: _Vehicles) -> None:
    """With 20% of packets lost both ways, uploads of a 20-item mission succeed and read back identical."""
    address = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0",
                             "--loss", "0.2", "--seed", "3", "--speedup", "5")
    items = _mission(20)
    with Dispatcher() as d:
        d.connect("uav1", address)
        for _ in range(2):
            d.upload_and_verify("uav1", items)
            back = d.download("uav1")
            assert all(a.identical(b) for a, b in zip(items[1:], back[1:])) and len(back) == 20


def test_signed_link_works_and_unsigned_uploads_are_ignored(vehicles: _Vehicles) -> None:
    """A vehicle with a signing key takes a signed upload; an unsigned one gets no answer and fails naming the vehicle."""
    address = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0",
                             "--signing-key", KEY, "--speedup", "5")
    from mission.dispatch import DispatchTimeouts

    with Dispatcher(signing_key=bytes.fromhex(KEY)) as d:
        d.connect("uav1", address)
        d.upload_and_verify("uav1", _mission(5))
    with Dispatcher(timeouts=DispatchTimeouts(item_s=0.3, retries=2)) as d:
        d.connect("uav1", address)  # its heartbeats are signed but readable
        with pytest.raises(UploadError, match=r"vehicle uav1: upload failed at MISSION_COUNT \(no item requested\): no answer after 2 resends"):
            d.upload("uav1", _mission(5))


def test_dispatch_cli_bad_input_exits_2(tmp_path: Path) -> None:
    """Unknown vehicle names, malformed --vehicle and plans without --scenario exit 2 with the reason."""
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"routes": [], "departures": []}))
    r = _run("dispatch", str(plan), "--scenario", str(PAPER), "--vehicle", "uav9=tcp:127.0.0.1:1")
    assert r.returncode == 2 and "--vehicle: ['uav9'] not in" in r.stderr
    r = _run("dispatch", str(plan), "--scenario", str(PAPER), "--vehicle", "uav1")
    assert r.returncode == 2 and "--vehicle: expected NAME=ADDRESS" in r.stderr
    r = _run("dispatch", str(plan), "--vehicle", "uav1=tcp:127.0.0.1:1")
    assert r.returncode == 2 and "a plan needs --scenario" in r.stderr
    r = _run("dispatch", str(plan), "--scenario", str(PAPER), "--vehicle", "uav1=tcp:127.0.0.1:1")
    assert r.returncode == 2 and "no autopilot address for ['uav2', 'uav3']" in r.stderr
    assert "Traceback" not in r.stderr


def test_executive_commands_on_a_flying_vehicle(vehicles: _Vehicles) -> None:
    """start, set_current, change_speed, hold/resume and reposition act on an avops vehicle and its HEARTBEAT shows them."""
    address = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "10")
    # waypoints 3 km apart and an endless loiter at the end: the mission lasts while we command
    items = [MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=600.0)]
    items += [MissionItem(seq=s, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0,
                          x=470000000 + 270000 * s, y=80000000, z=600.0) for s in range(1, 5)]
    items.append(MissionItem(seq=5, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, x=471500000, y=80000000, z=600.0))
    with Dispatcher() as d:
        d.connect("uav1", address)
        assert not d.on_ground("uav1")  # started airborne and armed
        d.upload_and_verify("uav1", items)
        d.start("uav1")
        assert d.state("uav1").mode_name == "AUTO" and d.state("uav1").time_s is not None
        d.set_current("uav1", 4)
        assert d.state("uav1").current_seq == 4
        d.change_speed("uav1", 45.0)
        d.hold("uav1")
        assert d.state("uav1").mode_name == "LOITER"
        d.resume("uav1")
        assert d.state("uav1").mode_name == "AUTO"
        d.reposition("uav1", 47.01, 8.01, 650.0)
        d.poll(0.5)
        assert d.state("uav1").mode_name == "GUIDED"
        events = d.poll(0.0)
        assert all(e.vehicle == "uav1" for e in events)


def test_a_lost_vehicle_does_not_stop_the_others(vehicles: _Vehicles) -> None:
    """When one vehicle's process dies, poll() reports link_lost for it and keeps following the other."""
    a = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "10")
    b = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.01", "--alt-m", "600", "--heading-deg", "0", "--speedup", "10")
    with Dispatcher() as d:
        d.connect("uav1", a)
        d.connect("uav2", b)
        for _ in range(100):  # connect returns on the first HEARTBEAT, which carries no clock: wait for one
            if math.isfinite(d.state("uav2").vehicle_time_s):
                break
            d.poll(0.05)
        vehicles.procs[0].kill()
        vehicles.procs[0].wait(timeout=10)
        lost, t_before = [], d.state("uav2").vehicle_time_s
        for _ in range(100):
            lost += [e for e in d.poll(0.05) if e.kind.value == "link_lost"]
            if lost:
                break
        assert [e.vehicle for e in lost] == ["uav1"] and d.link_closed("uav1") and d.state("uav1").link_lost
        d.poll(0.5)
        assert d.state("uav2").vehicle_time_s > t_before and not d.link_closed("uav2")
        with pytest.raises(DispatchError, match="vehicle uav1: link closed"):
            d.upload("uav1", _mission(3))
        assert d.names == ["uav2"]
        d.disconnect("uav2")  # given up by the executive: its last state stays readable
        assert d.names == [] and d.state("uav2").link_lost and d.poll(0.0) == []


def test_a_replanned_upload_keeps_the_mission_clock(vehicles: _Vehicles) -> None:
    """Uploading a new mission with keep_clock and starting it flies it from item 1 while time_s goes on from the first start."""
    address = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "20")
    first = [MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=600.0),
             MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, x=470300000, y=80000000, z=600.0)]
    second = [first[0],
              MissionItem(seq=1, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0, x=470000000, y=80100000, z=600.0),
              MissionItem(seq=2, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_LOITER_UNLIM, x=470000000, y=80200000, z=600.0)]
    with Dispatcher() as d:
        d.connect("uav1", address)
        d.upload_and_verify("uav1", first)
        d.start("uav1")
        d.follow(until=lambda: (d.state("uav1").time_s or 0.0) > 10.0, timeout_s=10.0)
        t_mid = d.state("uav1").time_s
        assert t_mid is not None and t_mid > 5.0
        d.upload_and_verify("uav1", second, keep_clock=True)
        d.start("uav1")
        events = d.follow(timeout_s=30.0)
        passed = [e for e in events if e.kind.value == "item_passed"]
        assert [e.seq for e in passed][-2:] == [1, 2] and d.finished("uav1") and d.state("uav1").end == "sink"
        assert all(e.time_s is not None and e.time_s > t_mid for e in passed)


def test_dispatch_uploads_an_imported_mission_file(vehicles: _Vehicles, tmp_path: Path) -> None:
    """`avops dispatch MISSION.json` (from `avops import`) uploads the file's items as they are (the .waypoints'
    plain frames kept: QGroundControl's and MAVProxy's); a read-back matches them exactly."""
    from mission import qgc

    items = _mission(8)
    qgc.save(tmp_path / "uav1.waypoints", items)
    r = _run("import", str(tmp_path / "uav1.waypoints"), "--out", str(tmp_path / "m.json"))
    assert r.returncode == 0, r.stderr
    address = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "5")
    r = _run("dispatch", str(tmp_path / "m.json"), "--vehicle", f"uav1={address}")
    assert r.returncode == 0, r.stderr
    assert "uav1: 8 items uploaded and verified" in r.stderr
    missions, _ = qgc.read_mission_json(qgc.read_json(tmp_path / "m.json", "an avops mission JSON"))
    imported = missions["uav1"]
    assert [(i.x, i.y, i.z) for i in imported] == [(i.x, i.y, i.z) for i in items]
    with Dispatcher() as d:
        d.connect("uav1", address)
        back = d.download("uav1")
    assert len(back) == 8 and all(a.identical(b) for a, b in zip(imported[1:], back[1:]))


def test_two_autopilots_with_one_system_id_are_told_apart_by_link(vehicles: _Vehicles) -> None:
    """Two vehicles that are both MAVLink system 1 (as every ArduPlane SITL instance is): the tap sees each packet
    with the name of the link it came on, so each one's positions are its own (told apart by system id, avops run
    took both links' telemetry for the vehicle connected last, and the other for lost)."""
    a = vehicles.start("--lat-deg", "47.0", "--lon-deg", "8.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "5")
    b = vehicles.start("--lat-deg", "46.0", "--lon-deg", "7.0", "--alt-m", "600", "--heading-deg", "0", "--speedup", "5")
    seen: dict[str, list[float]] = {"a": [], "b": []}
    sent: set[str] = set()

    def tap(name: str, rec: mavlink.PacketRecord) -> None:
        if rec.direction is mavlink.Direction.TX:
            sent.add(name)
        elif rec.name == "GLOBAL_POSITION_INT":
            seen[name].append(rec.fields["lat"] / 1e7)

    with Dispatcher(tap=tap) as d:
        assert d.connect("a", a).system_id == d.connect("b", b).system_id == 1
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and min(len(v) for v in seen.values()) < 5:
            d.poll(0.1)
    assert min(len(v) for v in seen.values()) >= 5 and sent == {"a", "b"}
    assert all(abs(lat - 47.0) < 0.01 for lat in seen["a"]) and all(abs(lat - 46.0) < 0.01 for lat in seen["b"])


@pytest.mark.slow
def test_avops_run_flies_a_fleet_of_autopilots_it_only_connects_to(tmp_path: Path) -> None:
    """examples/paper.toml with every vehicle an autopilot at an address (`avops vehicle` processes started here, each
    on its own clock): avops run plans, flies and ends, every task done by its planned vehicle (with no simulated
    fleet of its own it waited for an epoch that never came: a run of two ArduPlane SITL planes never ended)."""
    from mission.scenario import load_scenario

    scen = load_scenario(PAPER)
    specs = [VehicleSpec(name=v.name, lat_deg=v.position.lat_deg, lon_deg=v.position.lon_deg, alt_m=v.position.alt_m,
                         heading_deg=v.heading_deg, sysid=k, aircraft=v.aircraft) for k, v in enumerate(scen.vehicles, start=1)]
    with Fleet(specs, speedup=20.0) as fleet:
        text = PAPER.read_text()
        for name, fv in fleet.vehicles.items():
            text = text.replace(f'name = "{name}"\n', f'name = "{name}"\nautopilot = "{fv.address}"\n', 1)
        (tmp_path / "s.toml").write_text(text)
        r = _run("run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "s.mcap"), "--json", timeout_s=240)
    assert r.returncode == 0, r.stderr[-3000:]
    tasks = json.loads(r.stdout)["tasks"]
    # done and in order; not judged on their windows: these vehicles flew on from the scenario's positions while the
    # run planned (an autopilot avops only connects to is planned for from where the scenario says it is)
    assert len(tasks) == 3 and all(t["executed_s"] is not None and t["precedence_ok"] for t in tasks), tasks
