"""Pins the SITL launcher: parameters and wind reach the autopilot, instances die with a SIGKILLed parent, a missing binary is exit 2."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mission.dispatch import Dispatcher
from mission.sitl import AVOPS_PARAMS, OWNER_FILE, SitlHome, SitlMissingError, SitlWind, start_sitl, sweep_stale_workdirs

REPO = Path(__file__).resolve().parents[1]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie not yet reaped by its new parent counts as gone
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] != "Z"
    except (OSError, IndexError):
        return False


def test_a_missing_binary_is_exit_2_with_where_and_how(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AVOPS_SITL_DIR", str(tmp_path))
    with pytest.raises(SitlMissingError) as info:
        start_sitl(SitlHome(47.0, 8.0, 500.0, 0.0))
    text = str(info.value)
    assert info.value.exit_code == 2 and "\n" not in text
    assert text.startswith(f"ArduPlane SITL not found: expected an executable {tmp_path}/arduplane and {tmp_path}/plane.parm; ")
    assert "./waf configure --board sitl" in text and "AVOPS_SITL_DIR" in text


def test_work_folders_of_a_dead_avops_are_swept_and_no_others(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """sweep_stale_workdirs removes avops-sitl-* folders whose owner pid is gone; it keeps a live owner's, one with
    no owner file (older, or being made), an unreadable owner and folders of other names."""
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folders = {"avops-sitl-3-dead": str(dead.pid), "avops-sitl-4-live": str(os.getpid()), "avops-sitl-5-new": None,
               "avops-sitl-6-junk": "x", "avops-fleet-abc": str(dead.pid)}
    for name, owner in folders.items():
        (tmp_path / name / "logs").mkdir(parents=True)
        if owner is not None:
            (tmp_path / name / OWNER_FILE).write_text(owner)
    assert sweep_stale_workdirs() == [tmp_path / "avops-sitl-3-dead"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(folders) - {"avops-sitl-3-dead"})


def test_wind_params_are_sitl_names_with_the_direction_wrapped() -> None:
    assert SitlWind(7.5, 370.0, 1.5).params() == {"SIM_WIND_SPD": 7.5, "SIM_WIND_DIR": 10.0, "SIM_WIND_TURB": 1.5}


@pytest.mark.sitl
@pytest.mark.slow
def test_avops_params_and_wind_reach_the_autopilot() -> None:
    """The autopilot reads back what avops.parm set on top of plane.parm: the wind, avops's pinned values, a caller's own."""
    with start_sitl(SitlHome(47.0, 8.0, 500.0, 90.0), speedup=5.0, wind=SitlWind(6.0, 250.0, 0.0),
                    params={"WP_LOITER_RAD": 95.0}) as sp, Dispatcher() as d:
        d.connect("p", sp.address, timeout_s=30)
        assert d.read_param("p", "SIM_WIND_SPD") == pytest.approx(6.0)
        assert d.read_param("p", "SIM_WIND_DIR") == pytest.approx(250.0)
        assert d.read_param("p", "WP_LOITER_RAD") == pytest.approx(95.0)
        assert d.read_param("p", "AIRSPEED_CRUISE") == pytest.approx(AVOPS_PARAMS["AIRSPEED_CRUISE"])
        assert d.read_param("p", "TECS_SINK_MAX") == pytest.approx(AVOPS_PARAMS["TECS_SINK_MAX"])


@pytest.mark.sitl
@pytest.mark.slow
def test_ctrl_c_stops_the_instances_and_removes_their_folders() -> None:
    """SIGINT to a process that started instances and never stops them: KeyboardInterrupt, then the atexit hook stops
    every instance and removes its temp folder."""
    script = textwrap.dedent("""
        import time
        from mission.sitl import SitlHome, start_fleet
        fleet = start_fleet([SitlHome(47.0, 8.0, 500.0, 0.0), SitlHome(47.0, 8.003, 500.0, 0.0)], speedup=1.0)
        print(" ".join(str(p.pid) for p in fleet), flush=True)
        print(" ".join(str(p.workdir) for p in fleet), flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        pids = [int(x) for x in parent.stdout.readline().split()]  # type: ignore[union-attr]
        workdirs = [Path(w) for w in parent.stdout.readline().split()]  # type: ignore[union-attr]
        assert len(pids) == 2 and all(_alive(p) for p in pids) and all(w.is_dir() for w in workdirs)
        parent.send_signal(signal.SIGINT)
        _, err = parent.communicate(timeout=30)
        # Python ends an uncaught KeyboardInterrupt by dying of SIGINT itself, after the atexit hooks
        assert parent.returncode == -signal.SIGINT and "KeyboardInterrupt" in err
        assert not any(_alive(p) for p in pids) and not any(w.exists() for w in workdirs)
    finally:
        if parent.poll() is None:
            parent.kill()


@pytest.mark.sitl
@pytest.mark.slow
def test_a_sigkilled_parent_leaves_no_sitl_within_5_s() -> None:
    """The instances get SIGKILL with their parent (PR_SET_PDEATHSIG): no atexit, no signal handler runs on SIGKILL;
    the work folders it left are the next avops's to remove (sweep_stale_workdirs, as start_sitl calls it)."""
    script = textwrap.dedent("""
        import time
        from mission.sitl import SitlHome, start_fleet
        fleet = start_fleet([SitlHome(47.0, 8.0, 500.0, 0.0), SitlHome(47.0, 8.003, 500.0, 0.0)], speedup=1.0)
        print(" ".join(str(p.pid) for p in fleet), flush=True)
        print(" ".join(str(p.workdir) for p in fleet), flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO)
    workdirs: list[str] = []
    try:
        pids = [int(x) for x in parent.stdout.readline().split()]  # type: ignore[union-attr]
        workdirs = parent.stdout.readline().split()  # type: ignore[union-attr]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids)
        assert all(Path(w, OWNER_FILE).read_text() == str(parent.pid) for w in workdirs)
        removed = sweep_stale_workdirs()
        assert sorted(map(str, removed)) == sorted(workdirs) and not any(Path(w).exists() for w in workdirs)
    finally:
        if parent.poll() is None:
            parent.kill()
        for w in workdirs:
            shutil.rmtree(w, ignore_errors=True)  # a SIGKILLed parent removes nothing: its temp folders are left
