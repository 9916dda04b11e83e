"""mission/fleet: N vehicle processes on reported ports, one shared mission clock, clean stops, death with the parent."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

import mavlink_client as mc
from mission.fleet import Fleet, FleetError, VehicleSpec


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_fleet_starts_vehicles_on_their_ports_with_one_clock_and_stops_them() -> None:
    """Three vehicles report distinct ports, answer as their sysids, share the epoch, and exit 0 on stop()."""
    specs = [VehicleSpec(f"uav{i}", 47.0 + 0.01 * i, 8.0, 1000.0, 90.0, sysid=i) for i in (1, 2, 3)]
    with Fleet(specs, speedup=5.0, epoch_margin_s=0.0) as fleet:
        ports = [fleet.vehicles[s.name].port for s in specs]
        assert len(set(ports)) == 3
        times = {}
        for spec in specs:
            conn = mc.connect(fleet.vehicles[spec.name].port)
            assert conn.target_system == spec.sysid
            st = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=3.0)
            times[spec.name] = (st.time_unix_usec / 1e6 - st.time_boot_ms / 1000.0)  # = the epoch
            conn.close()
        assert max(times.values()) - min(times.values()) < 0.01
        assert abs(times["uav1"] - fleet.epoch_unix_s) < 0.01
        assert all(fleet.alive(s.name) for s in specs)
        pids = [fleet.vehicles[s.name].pid for s in specs]
    assert not any(_alive(p) for p in pids)


def test_fleet_rejects_duplicate_names_and_sysids() -> None:
    """Two vehicles of one name, or one MAVLink system id, are refused before anything starts."""
    a = VehicleSpec("uav1", 47.0, 8.0, 1000.0, 0.0, sysid=1)
    with pytest.raises(FleetError, match=r"found \['uav1'\] more than once"):
        Fleet([a, a])
    with pytest.raises(FleetError, match="distinct MAVLink system ids"):
        Fleet([a, VehicleSpec("uav2", 47.0, 8.0, 1000.0, 0.0, sysid=1)])


def test_a_vehicle_that_cannot_start_is_reported_with_its_stderr() -> None:
    """A bad option makes start() raise FleetError quoting the vehicle's own error message."""
    bad = VehicleSpec("uav1", 47.0, 8.0, 5.0, 0.0, sysid=1)  # 5 m AMSL: below what an airborne start allows
    with pytest.raises(FleetError, match=r"uav1 exited with code 2 .*--alt-m"):
        Fleet([bad]).start()


def test_vehicles_exit_within_five_seconds_when_the_parent_is_killed(tmp_path) -> None:
    """SIGKILL of the process that started the fleet takes its vehicles down within 5 s (PDEATHSIG + PID watch)."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import time
        from mission.fleet import Fleet, VehicleSpec
        fleet = Fleet([VehicleSpec(f"uav{i}", 47.0, 8.0 + 0.01 * i, 1000.0, 0.0, sysid=i) for i in (1, 2)])
        fleet.start()
        print(" ".join(str(v.pid) for v in fleet.vehicles.values()), flush=True)
        time.sleep(120)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        line = parent.stdout.readline()
        pids = [int(p) for p in line.split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.kill()
        parent.wait(5)
        t0 = time.monotonic()
        while any(_alive(p) for p in pids) and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids), f"still running after {time.monotonic() - t0:.1f} s"
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.stdout.close()
