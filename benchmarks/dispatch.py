"""Prints dispatch figures: upload+verify wall time of missions on `avops vehicle` at several packet losses, and on ArduPlane SITL."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.dispatch import Dispatcher  # noqa: E402
from mission.items import MavCmd, MavFrame, MissionItem  # noqa: E402
from mission.sitl import SitlHome, sitl_available, start_sitl  # noqa: E402


def mission(n: int) -> list[MissionItem]:
    """Home and n-1 waypoints."""
    items = [MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, x=470000000, y=80000000, z=600.0)]
    items += [MissionItem(seq=s, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT, param2=50.0,
                          x=470000000 + 900 * s, y=80000000 + 500 * s, z=600.0) for s in range(1, n)]
    return items


def vehicle(loss: float, seed: int) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission", "vehicle", "--listen", "tcp:127.0.0.1:0", "--lat-deg", "47", "--lon-deg", "8",
         "--alt-m", "600", "--heading-deg", "0", "--loss", str(loss), "--seed", str(seed), "--speedup", "5",
         "--parent-pid", str(os.getpid())],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    assert proc.stdout is not None
    return proc, proc.stdout.readline().split()[1]


def main() -> None:
    print("upload + read-back verify, wall seconds (median / max of the runs), avops vehicle at --speedup 5:")
    print(f"{'items':>6} {'loss':>5} {'runs':>5} {'median s':>9} {'max s':>7}")
    for n in (20, 100):
        for loss in (0.0, 0.1, 0.3):
            runs = 5 if n == 20 else 3
            times = []
            for seed in range(runs):
                proc, address = vehicle(loss, seed)
                try:
                    with Dispatcher() as d:
                        d.connect("uav1", address)
                        t0 = time.perf_counter()
                        d.upload_and_verify("uav1", mission(n))
                        times.append(time.perf_counter() - t0)
                finally:
                    proc.terminate()
                    proc.wait(timeout=10)
            print(f"{n:>6} {loss:>5.1f} {runs:>5} {statistics.median(times):>9.3f} {max(times):>7.3f}")
    if not sitl_available():
        print("ArduPlane SITL: not found")
        return
    print("ArduPlane 4.5.6 SITL (--speedup 10), wall seconds:")
    with start_sitl(SitlHome(47.0, 8.0, 500.0, 0.0), speedup=10.0) as sp, Dispatcher() as d:
        t0 = time.perf_counter()
        d.connect("uav1", sp.address)
        t1 = time.perf_counter()
        d.upload_and_verify("uav1", mission(20))
        t2 = time.perf_counter()
        d.upload_and_verify("uav1", mission(100))
        t3 = time.perf_counter()
        print(f"  connect (boot to first heartbeat, WP_LOITER_RAD read) {t1 - t0:.3f}")
        print(f"  first upload+verify of 20 items (incl. boot-time 'no space' retries) {t2 - t1:.3f}")
        print(f"  upload+verify of 100 items {t3 - t2:.3f}")


if __name__ == "__main__":
    main()
