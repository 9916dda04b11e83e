"""Benchmark of simulated vehicles: real-time factor with telemetry (1, 5, 10 vehicles), MAVLink CPU share, uploads under loss.

Run: ``python benchmarks/vehicles.py`` (about 8 minutes on a busy machine; ``--quick`` for a shorter pass).
Both JSBSim rates are measured: 120 Hz (the default) and ``--fdm-rate-hz 60``.

1. Real-time factor: vehicles started by `mission.fleet` run flat out (``--speedup 10000``, far
   above what they can do) for ``--sim-s`` simulated seconds, all at once, each streaming its
   default telemetry (HEARTBEAT, SYS_STATUS, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, MISSION_CURRENT,
   SYSTEM_TIME, GPS_RAW_INT) to one ground process that decodes every packet (as `avops dispatch`
   does). A vehicle's factor is simulated time over wall time from the shared epoch to its
   last SYSTEM_TIME. Then 10 vehicles paced at x50: the largest lag any of them reports.
2. MAVLink CPU share: one vehicle in this process under cProfile, flat out, with a raw drain
   process: the share of its busy time spent building, encoding and sending messages (and
   reading/decoding input), and pymavlink's own share.
3. Uploads: median time of `Dispatcher.upload` and of `upload_and_verify` of a 20-item mission at
   --loss 0, 0.1, 0.3 (both directions), with localhost resend timeouts (item 15 ms, vehicle 10 ms).

Figures depend on the load of the 2-core machine (other work shares it); the load average is printed.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import logging
import os
import pstats
import statistics
import subprocess
import sys
import time

import psutil

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from mission import link  # noqa: E402
from mission.autopilot.telemetry import FIELDS  # noqa: E402
from mission.fleet import Fleet, VehicleSpec  # noqa: E402


def _ground(ports: list[int], seconds: float) -> None:
    """Ground process: connect to every port, decode everything for `seconds`, print per-port figures as JSON."""
    links = [link.open_link(f"tcp:127.0.0.1:{p}", connect_timeout_s=10.0) for p in ports]
    for ln in links:  # a client that never speaks is closed after link.HANDSHAKE_S: say hello as GCSs do
        ln.send_message("HEARTBEAT", type=link.MAV_TYPE_GCS, autopilot=link.MAV_AUTOPILOT_INVALID)
    first: dict[int, tuple[float, float]] = {}
    last: dict[int, tuple[float, float]] = {}
    counts = [0] * len(links)
    t_end = time.monotonic() + seconds
    busy = 0.0
    closed: set[int] = set()
    while time.monotonic() < t_end and len(closed) < len(links):
        link.select_links([ln for i, ln in enumerate(links) if i not in closed], 0.05)
        t0 = time.thread_time()  # CPU, not wall: the ground shares the cores with the vehicles
        for i, ln in enumerate(links):
            if i in closed:
                continue
            try:
                msgs = ln.poll(0.0)
            except link.LinkClosedError:
                closed.add(i)  # the vehicle finished its --duration-s
                continue
            counts[i] += len(msgs)
            for m in msgs:
                if m.get_type() == "SYSTEM_TIME":
                    stamp = (time.time(), m.time_boot_ms / 1000.0)
                    first.setdefault(i, stamp)
                    last[i] = stamp
        busy += time.thread_time() - t0
    out = []
    for i, p in enumerate(ports):
        out.append({"port": p, "messages": counts[i], "first": first.get(i), "last": last.get(i)})
    print(json.dumps({"vehicles": out, "decode_busy_s": busy}), flush=True)


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def real_time_factor(n: int, sim_s: float, extra: tuple[str, ...] = ()) -> dict:
    """n vehicles flat out for sim_s simulated seconds, one ground decoder; per-vehicle factors."""
    specs = [VehicleSpec(f"uav{i}", 47.0 + 0.02 * i, 8.0, 1000.0, 90.0, sysid=i) for i in range(1, n + 1)]
    # the fleet starts the shared clock once all are up; the margin lets the ground connect first
    fleet = Fleet(specs, speedup=10000.0, epoch_margin_s=3.0, extra_args=["--duration-s", str(sim_s), *extra])
    fleet.start()
    cpu: dict[int, float] = {}
    try:
        ports = [fleet.vehicles[s.name].port for s in specs]
        procs = {v.pid: psutil.Process(v.pid) for v in fleet.vehicles.values()}
        cpu0 = {pid: sum(p.cpu_times()[:2]) for pid, p in procs.items()}  # start-up CPU, not counted
        wait_s = max(10.0, fleet.epoch_unix_s - time.time() + sim_s / 20.0 + 30.0)
        ground = subprocess.Popen([sys.executable, __file__, "--ground", ",".join(map(str, ports)), str(wait_s)],
                                  stdout=subprocess.PIPE, text=True)
        while ground.poll() is None:
            # each vehicle's CPU time, sampled until it exits (the last 0.1 s may be missed)
            for pid, p in procs.items():
                try:
                    cpu[pid] = sum(p.cpu_times()[:2]) - cpu0[pid]
                except psutil.NoSuchProcess:
                    pass
            time.sleep(0.1)
        data = json.loads(ground.stdout.read().strip().splitlines()[-1])
        ground.stdout.close()
    finally:
        fleet.stop()
    factors = []
    messages = 0
    for v in data["vehicles"]:
        messages += v["messages"]
        if v["last"] is None:
            continue
        wall_end, sim_end = v["last"]
        factors.append(sim_end / max(1e-6, wall_end - fleet.epoch_unix_s))
    wall = max(v["last"][0] for v in data["vehicles"] if v["last"]) - fleet.epoch_unix_s
    return {"n": n, "factors": factors, "messages": messages, "wall_s": wall, "decode_busy_s": data["decode_busy_s"],
            "cpu_per_sim_s": sum(cpu.values()) / (n * sim_s)}


def paced(n: int, speedup: float, sim_s: float, extra: tuple[str, ...] = ()) -> float:
    """n vehicles paced at `speedup` for sim_s; the largest lag (simulated s) any reports at the end."""
    specs = [VehicleSpec(f"uav{i}", 47.0 + 0.02 * i, 8.0, 1000.0, 90.0, sysid=i) for i in range(1, n + 1)]
    fleet = Fleet(specs, speedup=speedup, epoch_margin_s=3.0, extra_args=["--duration-s", str(sim_s), *extra])
    fleet.start()
    try:
        ports = [fleet.vehicles[s.name].port for s in specs]
        wait_s = fleet.epoch_unix_s - time.time() + sim_s / speedup + 5.0
        ground = subprocess.run([sys.executable, __file__, "--ground", ",".join(map(str, ports)), str(wait_s)],
                                capture_output=True, text=True, timeout=wait_s + 60)
        data = json.loads(ground.stdout.strip().splitlines()[-1])
    finally:
        fleet.stop()
    worst = 0.0
    for v in data["vehicles"]:
        if v["last"] is None:
            return float("inf")
        wall_end, sim_end = v["last"]
        # at the end of its run a vehicle on pace is at sim_s when the wall says (sim_s / speedup) after the epoch
        expected_wall = fleet.epoch_unix_s + sim_end / speedup
        worst = max(worst, (wall_end - expected_wall) * speedup)
    return worst


def _drained_vehicle(fdm_rate_hz: float):  # type: ignore[no-untyped-def]
    """One vehicle in this process, flat out from an epoch 1.5 s ahead, its telemetry read and dropped by
    a raw socket in another process; returns (vehicle, drain process) once the epoch has come."""
    from mission.vehicle import SimVehicle, VehicleConfig

    # flat out it is always behind its pace, by design: its lag warnings are no news here
    logging.getLogger("mission.autopilot").setLevel(logging.ERROR)
    cfg = VehicleConfig(lat_deg=47.0, lon_deg=8.0, alt_m=1000.0, heading_deg=90.0, address="tcpin:127.0.0.1:0",
                        speedup=10000.0, epoch_unix_s=time.time() + 1.5, fdm_rate_hz=fdm_rate_hz)
    vehicle = SimVehicle(cfg)
    port = int(vehicle.address.rsplit(":", 1)[1])
    hello = link.Encoder(255, 190).encode(link.message("HEARTBEAT", type=link.MAV_TYPE_GCS))  # see _ground
    drain = subprocess.Popen([sys.executable, "-c", (
        "import socket\n"
        f"s = socket.create_connection(('127.0.0.1', {port}))\n"
        f"s.sendall({hello!r})\n"
        "while s.recv(1 << 20):\n    pass\n")])
    while time.time() < vehicle.epoch_unix_s:
        vehicle.link.poll(0.05)
    return vehicle, drain


def mavlink_share(sim_s: float) -> dict:
    """cProfile one vehicle flat out with telemetry drained by another process: MAVLink's share of busy time."""
    vehicle, drain = _drained_vehicle(120.0)
    prof = cProfile.Profile()
    prof.enable()
    vehicle.run(max_sim_time_s=sim_s)
    prof.disable()
    vehicle.close()
    drain.wait(10)
    stats = pstats.Stats(prof)
    total = 0.0
    idle = 0.0
    pymav = 0.0
    ours = {"send": 0.0, "read": 0.0, "build": 0.0}
    builders = {build.__name__ for build in FIELDS.values()}
    for (path, _line, func), (_cc, _nc, tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        total += tt
        if func == "<built-in method select.select>":
            idle += tt
        if "pymavlink" in path:
            pymav += tt
        if path.endswith(("mission/autopilot/loop.py", "mission/autopilot/telemetry.py")) and func in ("_send_named",
                                                                                                        "_send"):
            ours["send"] += ct  # building the fields, encoding, queueing (telemetry and protocol answers)
        elif path.endswith("mission/autopilot/telemetry.py") and func in builders:
            ours["build"] += ct  # the message's field builder (telemetry.FIELDS)
        elif path.endswith("mission/link/transfer.py") and func == "_read":
            ours["read"] += ct  # receiving and decoding (includes the idle wait, taken off below)
    busy = total - idle
    return {"busy_s": busy, "mavlink_s": ours["send"] + ours["read"] - idle, "pymavlink_s": pymav, "parts": ours}


def cpu_split(sim_s: float, fdm_rate_hz: float = 120.0) -> dict[str, float]:
    """CPU ms per simulated second of one vehicle flat out (no profiler): JSBSim, telemetry, the rest."""
    vehicle, drain = _drained_vehicle(fdm_rate_hz)
    acc = {"jsbsim": 0.0, "telemetry": 0.0}
    step, telemetry = vehicle.fdm.step, vehicle._telemetry

    def timed_step(n: int = 1) -> None:
        t0 = time.thread_time()
        step(n)
        acc["jsbsim"] += time.thread_time() - t0

    def timed_telemetry() -> None:
        t0 = time.thread_time()
        telemetry()
        acc["telemetry"] += time.thread_time() - t0

    # instance attributes shadow the methods for this one benchmark vehicle
    vehicle.fdm.step = timed_step  # type: ignore[method-assign]
    vehicle._telemetry = timed_telemetry  # type: ignore[method-assign]
    t0 = time.thread_time()
    state = vehicle.run(max_sim_time_s=sim_s)
    total = time.thread_time() - t0
    vehicle.close()
    drain.wait(10)
    per = 1000.0 / state.sim_time_s
    return {"total": total * per, "jsbsim": acc["jsbsim"] * per, "telemetry": acc["telemetry"] * per,
            "rest": (total - acc["jsbsim"] - acc["telemetry"]) * per}


def uploads(loss: float, count: int) -> tuple[float, float]:
    """Median seconds of upload and of upload+verify of 20 items at `loss`, through the dispatcher."""
    from dynamics.geodesy import direct_deg
    from mission.dispatch import Dispatcher, DispatchTimeouts
    from mission.items import MissionItem

    fleet = Fleet([VehicleSpec("uav1", 47.0, 8.0, 1000.0, 90.0)], loss=loss, seed=11, epoch_margin_s=0.0,
                  extra_args=["--mission-retry-s", "0.01"])
    fleet.start()
    try:
        d = Dispatcher(timeouts=DispatchTimeouts(item_s=0.015, retries=100, command_s=0.2))
        d.connect("uav1", fleet.address("uav1"))
        items = [MissionItem(seq=0, frame=0, command=16, x=470000000, y=80000000, z=1000.0)]
        lat, lon = 47.0, 8.0
        for seq in range(1, 20):
            lat, lon, _ = direct_deg(lat, lon, 90.0 * (seq % 4), 1000.0)
            items.append(MissionItem(seq=seq, frame=5, command=16, param2=30.0, x=round(lat * 1e7),
                                     y=round(lon * 1e7), z=1000.0 + seq))
        up, both = [], []
        for _ in range(count):
            t0 = time.perf_counter()
            d.upload("uav1", items)
            up.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            d.upload_and_verify("uav1", items)
            both.append(time.perf_counter() - t0)
        d.close()
    finally:
        fleet.stop()
    return statistics.median(up), statistics.median(both)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    parser.add_argument("--sim-s", type=float, default=None, help="simulated seconds per flat-out run")
    parser.add_argument("--ground", nargs=2, metavar=("PORTS", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.ground:
        _ground([int(p) for p in args.ground[0].split(",")], float(args.ground[1]))
        return
    sim_s = args.sim_s or (300.0 if args.quick else 1200.0)
    print(f"load average before: {_load()} (2 cores, shared)")
    for rate in ("120", "60"):
        extra = ("--fdm-rate-hz", rate)
        for n in (1, 5, 10):
            r = real_time_factor(n, sim_s if n == 1 else sim_s / 2, extra)
            f = r["factors"]
            cpu_ms = 1000.0 * r["cpu_per_sim_s"]
            ground_ms = 1000.0 * r["decode_busy_s"] / (n * (sim_s if n == 1 else sim_s / 2))
            # a vehicle is one process: one core at most each, two cores for the lot
            idle_x = 1000.0 * min(2, n) / (n * (cpu_ms + ground_ms))
            print(f"JSBSim {rate} Hz, {n:2d} vehicle(s) flat out with telemetry: real-time factor per vehicle min "
                  f"{min(f):.0f}x, median {statistics.median(f):.0f}x, sum {sum(f):.0f}x (wall clock); CPU per "
                  f"simulated second {cpu_ms:.2f} ms per vehicle + {ground_ms:.2f} ms decoding on the ground: "
                  f"2 idle cores would run these {n} at {idle_x:.0f}x each; the ground decoded {r['messages']} "
                  f"messages at {r['messages'] / max(r['decode_busy_s'], 1e-9):.0f} msg/s busy; load {_load()}")
        lag = paced(10, 50.0, 120.0 if args.quick else 600.0, extra)
        print(f"JSBSim {rate} Hz, 10 vehicles paced at x50: worst lag at the end {lag:.1f} simulated s "
              f"({'keeps' if lag < 2.0 else 'does not keep'} the pace); load {_load()}")
    share = mavlink_share(120.0 if args.quick else 300.0)
    print(f"MAVLink share of a vehicle's busy CPU (cProfile): {100 * share['mavlink_s'] / share['busy_s']:.0f}% "
          f"(sending {share['parts']['send']:.2f} s, of which building the fields {share['parts']['build']:.2f} s; "
          f"of {share['busy_s']:.2f} s busy); inside pymavlink {100 * share['pymavlink_s'] / share['busy_s']:.0f}%")
    for rate in (120.0, 60.0):
        c = cpu_split(120.0 if args.quick else 600.0, rate)
        print(f"one vehicle at JSBSim {rate:.0f} Hz, CPU ms per simulated second (thread time, no profiler): total "
              f"{c['total']:.2f} = JSBSim {c['jsbsim']:.2f} + telemetry (build, encode, queue) {c['telemetry']:.2f} "
              f"({100 * c['telemetry'] / c['total']:.0f}%) + guidance, navigation, link {c['rest']:.2f}")
    for loss in (0.0, 0.1, 0.3):
        up, both = uploads(loss, 5 if args.quick else 15)
        print(f"upload of 20 items at loss {loss:.1f}: median {up * 1000:.0f} ms; upload+verify {both * 1000:.0f} ms")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
