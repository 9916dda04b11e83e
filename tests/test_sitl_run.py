"""avops run on ArduPlane SITL instances it starts itself (`autopilot = "arduplane-sitl"`): the scenario's rules, a
whole run, the instances stopped, a missing binary refused before anything is written."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from logs.reader import load_run, open_log
from mavlink_client import mavutil  # MAVLink 2 (ArduPlane's) parsed: it sets MAVLINK20 before pymavlink loads
from mission.errors import ScenarioError
from mission.scenario import parse_scenario
from mission.sitl import SITL_HOWTO

ROOT = Path(__file__).resolve().parents[1]
# two planes on the ground 90 m apart at Canberra's model airfield, one target 900 m east
SCENARIO = textwrap.dedent("""\
    name = "sitl-two"
    [planner]
    separation_s = 5.0
    [run]
    autopilot = "arduplane-sitl"
    speedup = 10
    [[vehicles]]
    name = "p1"
    aircraft = "arduplane-sitl"
    position = {{ lat_deg = -35.3632, lon_deg = 149.1652, alt_m = {home} }}
    heading_deg = 90
    [[vehicles]]
    name = "p2"
    aircraft = "{aircraft}"
    position = {{ lat_deg = -35.3640, lon_deg = 149.1652, alt_m = 584.0 }}
    heading_deg = 90
    {p2_extra}
    [[targets]]
    name = "t1"
    position = {{ lat_deg = -35.3632, lon_deg = 149.1752, alt_m = 584.0 }}
    """)


def _scenario(home: float = 584.0, aircraft: str = "arduplane-sitl", p2_extra: str = "") -> str:
    return SCENARIO.format(home=home, aircraft=aircraft, p2_extra=p2_extra)


def test_run_autopilot_puts_every_vehicle_on_sitl_and_on_the_ground() -> None:
    """`[run] autopilot` is the autopilot of every vehicle that names none; a SITL vehicle starts on the ground."""
    sc = parse_scenario(_scenario(p2_extra='autopilot = "tcp:127.0.0.1:5760"\non_ground = true'))
    assert [(v.autopilot, v.on_ground) for v in sc.vehicles] == [("arduplane-sitl", True), ("tcp:127.0.0.1:5760", True)]


def test_a_sitl_vehicle_flies_the_sitl_airframe_from_the_ground_below_its_tasks() -> None:
    """Every problem at once: another airframe (its flight times would not be SITL's), an airborne start, a home
    above a task height (SITL's ground is flat at its home: the task would be under it), each with the numbers."""
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_scenario(home=700.0, aircraft="c172p", p2_extra="on_ground = false"), "s.toml")
    assert str(info.value).splitlines() == [
        "s.toml: vehicles[1].aircraft: expected 'arduplane-sitl' (the airframe ArduPlane SITL flies, whose flight times "
        "avops knows) on an arduplane-sitl autopilot, found 'c172p'",
        "s.toml: vehicles[1].on_ground: expected true or no value (an arduplane-sitl plane starts on the ground at its "
        "position), found False",
        "s.toml: vehicles[0].position.alt_m: expected a home no higher than its task heights (ArduPlane SITL's ground is "
        "flat at its home altitude: t1's attack at 614 m AMSL would be under it), found 700",
    ]
    assert parse_scenario(_scenario(home=614.0)).vehicles[0].position.alt_m == 614.0  # level with the attack: flown


def test_a_missing_sitl_is_exit_2_before_anything_is_written(tmp_path: Path) -> None:
    """No binary where avops looks: exit 2, one line saying where and how to get one, no MCAP."""
    (tmp_path / "s.toml").write_text(_scenario())
    out = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "mission", "run", str(tmp_path / "s.toml"), "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT, env={**os.environ, "AVOPS_SITL_DIR": str(tmp_path)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"SitlMissingError: ArduPlane SITL not found: expected an executable "
                                                        f"{tmp_path}/arduplane"), r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_sitl_dir_overrides_the_environment_and_a_missing_binary_there_is_exit_2(tmp_path: Path) -> None:
    """--sitl-dir wins over AVOPS_SITL_DIR (here a folder that has both files): a folder with plane.parm but no
    arduplane is exit 2, the one line naming the folder looked in and how to get a binary, no MCAP, no traceback."""
    (tmp_path / "s.toml").write_text(_scenario())
    empty = tmp_path / "sitl"
    empty.mkdir()
    (empty / "plane.parm").write_text("SIM_SPEEDUP 1\n")
    full = tmp_path / "full"  # what AVOPS_SITL_DIR names: would pass check_sitl, so the run must not look there
    full.mkdir()
    (full / "plane.parm").write_text("SIM_SPEEDUP 1\n")
    (full / "arduplane").write_text("#!/bin/sh\nexit 3\n")
    (full / "arduplane").chmod(0o755)
    out = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "mission", "run", str(tmp_path / "s.toml"), "--out", str(out), "--sitl-dir", str(empty)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT, env={**os.environ, "AVOPS_SITL_DIR": str(full)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"SitlMissingError: ArduPlane SITL not found: expected an executable {empty}/arduplane and {empty}/plane.parm; "
        f"{SITL_HOWTO}"], r.stderr
    assert r.stdout == "" and not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["full", "s.toml", "sitl"]


def _arduplanes() -> list[int]:
    r = subprocess.run(["pgrep", "-f", "arduplane --model"], capture_output=True, text=True)
    return [int(p) for p in r.stdout.split()]


def _heartbeats(conn: mavutil.mavfile, stop: threading.Event, seen: dict[int, int]) -> None:
    """Count the autopilots' heartbeats (component 1, not a ground station) arriving on `conn`, by system id."""
    while not stop.is_set():
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == 1 and m.type != mavutil.mavlink.MAV_TYPE_GCS:
            seen[m.get_srcSystem()] = seen.get(m.get_srcSystem(), 0) + 1


@pytest.mark.sitl
@pytest.mark.slow
def test_avops_run_flies_examples_sitl_on_three_sitl_planes_watched_through_mavlink_out(tmp_path: Path) -> None:
    """`avops run examples/sitl.toml --mavlink-out udp:127.0.0.1:PORT`: three ArduPlane SITL instances started (system
    ids 1..3), every task done by its planned vehicle with precedence and separation held (exit 0), a plain pymavlink client on PORT
    hears the heartbeats of all three autopilots during the run, and no instance is left when it ends."""
    before = _arduplanes()
    out = tmp_path / "run.mcap"
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250)
    port = conn.port.getsockname()[1]
    seen: dict[int, int] = {}
    stop = threading.Event()
    watcher = threading.Thread(target=_heartbeats, args=(conn, stop, seen), daemon=True)
    watcher.start()
    try:
        r = subprocess.run([sys.executable, "-m", "mission", "run", str(ROOT / "examples" / "sitl.toml"), "--out", str(out),
                            "--json", "--mavlink-out", f"udp:127.0.0.1:{port}"],
                           capture_output=True, text=True, timeout=400, cwd=ROOT)
    finally:
        stop.set()
        watcher.join(timeout=5.0)
        conn.close()
    assert r.returncode == 0, r.stderr[-3000:]
    assert set(seen) == {1, 2, 3} and min(seen.values()) >= 5, seen  # a heartbeat a second, the run far longer than 5 s
    report = json.loads(r.stdout)
    planned = {(t["target"], t["task"]): t["vehicle"] for t in report["tasks"]}
    done = {(e["target"], e["task"]): e["vehicle"] for e in load_run(out).tasks if e["event"] == "done"}
    assert len(planned) == 6 and done == planned  # every task of the 2 targets, by the vehicle the plan gave it
    assert all(t["precedence_ok"] and t["executed_s"] is not None for t in report["tasks"])  # and separation
    # the MCAP's heartbeats: each plane's own system id, the k-th vehicle's k
    sysids: dict[str, set[int]] = {}
    for m in open_log(out).messages():
        if m.topic.endswith("/mavlink") and m.data["direction"] == "rx" and m.data["name"] == "HEARTBEAT":
            sysids.setdefault(m.topic.split("/")[2], set()).add(base64.b64decode(m.data["raw"])[5])  # MAVLink 2's sysid
    assert sysids == {"p1": {1}, "p2": {2}, "p3": {3}}
    assert _arduplanes() == before, "a SITL instance outlived avops run"


@pytest.mark.sitl
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_or_killed_avops_run_leaves_no_sitl_instance(tmp_path: Path, sig: signal.Signals) -> None:
    """Ctrl-C (SIGINT) while both planes fly: exit 130, the MCAP reads, no instance left; SIGKILL: every instance
    gone within 5 s (the kernel stops them with their parent)."""
    before = set(_arduplanes())
    (tmp_path / "s.toml").write_text(_scenario())
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "mission", "run", str(tmp_path / "s.toml"), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120.0
        while len(set(_arduplanes()) - before) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert len(set(_arduplanes()) - before) == 2, "avops run did not start two instances"
        time.sleep(6.0)  # connected, missions up, flying
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
        gone_by = time.monotonic() + 5.0
        while set(_arduplanes()) - before and time.monotonic() < gone_by:
            time.sleep(0.1)
        assert set(_arduplanes()) - before == set(), "a SITL instance outlived avops run"
        if sig is signal.SIGINT:
            assert code == 130, proc.stderr.read().decode()[-2000:] if proc.stderr else code
            assert open_log(out).info().message_count > 0
        else:
            assert code == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _remaining_at(plan: dict, time_s: float) -> dict[str, int]:
    """Tasks each vehicle of a /plan message (its vehicles numbered from 1 in vehicle_names' order) has after `time_s`."""
    names = plan["vehicle_names"]
    return {names[r["vehicle"] - 1]: sum(1 for v in r["visits"] if v["time"] > time_s) for r in plan["plan"]["routes"]}


@pytest.mark.sitl
@pytest.mark.slow
def test_the_sitl_plane_with_most_tasks_left_killed_at_half_the_makespan_is_lost_and_replanned_around(tmp_path: Path) -> None:
    """examples/sitl.toml's plan (seed 3, in wind: makespan 104.9 s) leaves p2 its two verifies after half its makespan,
    as many as any plane (p3 has two as well; the first such plane is taken, as benchmarks/run.py --lose-at takes it):
    its SITL instance, SIGKILLed then, falls silent, p2 is lost and the others replanned (both plans in the MCAP); the
    run exits 0 when every task is still done, 1 naming what had to be dropped (here: no plane is left to verify);
    nothing of p2 after its loss, no instance left."""
    from mission.run import RunOptions, run_scenario

    before = _arduplanes()
    out = tmp_path / "lost.mcap"
    half_s = 104.948 / 2.0
    result = run_scenario(ROOT / "examples" / "sitl.toml", RunOptions(out_path=out, progress=False, fail_vehicle_at_s=("p2", half_s)))
    run = load_run(out)
    first = run.plans[0]
    makespan_s = first["plan"]["makespan"]
    assert makespan_s / 2.0 == pytest.approx(half_s, abs=1.0)  # the plan this test was written for
    left = _remaining_at(first, half_s)
    assert max(left, key=left.get) == "p2" and left["p2"] > 0, left
    assert len(run.plans) >= 2 and "p2 lost" in run.plans[1]["reason"], [p["reason"] for p in run.plans]
    tasks = result.report["tasks"]
    done_by_p2 = [t for t in tasks if t["vehicle"] == "p2" and t["executed_s"] is not None]
    assert all(t["executed_s"] < half_s for t in done_by_p2), done_by_p2
    not_done = [t for t in tasks if t["executed_s"] is None]
    assert result.exit_code == (1 if not_done else 0), (result.exit_code, not_done)
    assert all(t["precedence_ok"] for t in tasks if t["executed_s"] is not None)
    assert _arduplanes() == before, "a SITL instance outlived avops run"
