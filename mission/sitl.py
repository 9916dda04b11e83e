"""ArduPlane SITL instances from ../shared/sitl: start them in temp dirs, find free instance numbers, always stop them."""

from __future__ import annotations

import atexit
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mission.errors import MissionError
from planner.child import die_with_parent

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[1]
#: ArduPlane SITL port of SERIAL0 for instance 0; `-I N` adds 10 N to every port.
BASE_PORT = 5760
PORT_STEP = 10


class SitlError(MissionError):
    """Raised when the SITL binary is missing or an instance does not start."""

    exit_code = 1


class SitlMissingError(SitlError):
    """Raised when the SITL folder has no `arduplane` binary or no `plane.parm`: a setup problem, exit code 2."""

    exit_code = 2


#: Parameters avops loads on top of plane.parm: the values the shipped `arduplane-sitl` flight times were measured
#: with (plane.parm's own today), pinned so that a different plane.parm cannot silently change what avops assumes.
AVOPS_PARAMS: dict[str, float] = {
    "AIRSPEED_CRUISE": 22.0,  # m/s, the cruise of AUTO, LOITER, RTL and GUIDED
    "AIRSPEED_MIN": 10.0,  # DO_CHANGE_SPEED is clamped to [AIRSPEED_MIN, AIRSPEED_MAX]
    "AIRSPEED_MAX": 30.0,
    "ROLL_LIMIT_DEG": 65.0,
    "WP_LOITER_RAD": 80.0,
    "WP_RADIUS": 50.0,
    "NAVL1_PERIOD": 15.0,
    "TECS_CLMB_MAX": 5.0,  # m/s: ArduPlane's defaults, the climb and sink limits TECS flies height changes at
    "TECS_SINK_MAX": 5.0,
}

#: A scenario vehicle's `autopilot` (or `[run] autopilot`) that makes avops run start an ArduPlane SITL instance for it
SITL_AUTOPILOT = "arduplane-sitl"
#: SIM_WIND_TURB (m/s) of the scenario's turbulence: MIL-F-8785C's low-altitude gust intensity, 0.1 x the wind at
#: 20 ft of its light (15 kt) and moderate (30 kt) levels
SITL_TURBULENCE_M_S = {"none": 0.0, "light": 0.8, "moderate": 1.5}

#: How to get a SITL folder: said by a missing binary's error and by the tests skipped without one
SITL_HOWTO = ("build one from ArduPilot 4.5.6 (./waf configure --board sitl && ./waf plane) and put build/sitl/bin/arduplane "
              "and Tools/autotest/default_params/plane.parm there, or name their folder with --sitl-dir or AVOPS_SITL_DIR "
              "(default ../shared/sitl)")


@dataclass(frozen=True)
class SitlWind:
    """Wind and turbulence of a SITL instance: SIM_WIND_SPD (m/s), SIM_WIND_DIR (deg, where it blows from), SIM_WIND_TURB (m/s)."""

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    turbulence_m_s: float = 0.0

    def params(self) -> dict[str, float]:
        return {"SIM_WIND_SPD": self.speed_m_s, "SIM_WIND_DIR": self.from_deg % 360.0, "SIM_WIND_TURB": self.turbulence_m_s}


def sitl_dir(directory: str | os.PathLike[str] | None = None) -> Path:
    """The directory holding `arduplane` and `plane.parm`: `directory` (--sitl-dir), else $AVOPS_SITL_DIR, else
    <repo>/../shared/sitl."""
    if directory is not None:
        return Path(directory)
    env = os.environ.get("AVOPS_SITL_DIR")
    return Path(env) if env else (REPO_ROOT.parent / "shared" / "sitl").resolve()


def check_sitl(directory: str | os.PathLike[str] | None = None) -> None:
    """SitlMissingError (exit code 2), one line saying where avops looked and how to get a binary, unless it is there."""
    if not sitl_available(directory):
        d = sitl_dir(directory)
        raise SitlMissingError(f"ArduPlane SITL not found: expected an executable {d / 'arduplane'} and {d / 'plane.parm'}; {SITL_HOWTO}")


def sitl_available(directory: str | os.PathLike[str] | None = None) -> bool:
    """True when the ArduPlane SITL binary and its parameters are there and executable."""
    d = sitl_dir(directory)
    return (d / "arduplane").is_file() and os.access(d / "arduplane", os.X_OK) and (d / "plane.parm").is_file()


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(start: int = 20, stop: int = 200, exclude: set[int] | frozenset[int] = frozenset()) -> int:
    """The lowest instance number >= `start` whose TCP ports (5760..5763 + 10 N) are all free."""
    for n in range(start, stop):
        if n in exclude:
            continue
        base = BASE_PORT + PORT_STEP * n
        if all(_port_free(base + k) for k in range(4)):
            return n
    raise SitlError(f"no free SITL instance number in {start}..{stop - 1}")


@dataclass(frozen=True)
class SitlHome:
    """Where a SITL plane starts, on the ground: position (degrees, metres AMSL) and heading."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float = 0.0

    def arg(self) -> str:
        return f"{self.lat_deg:.7f},{self.lon_deg:.7f},{self.alt_m:.2f},{self.heading_deg:.1f}"


class SitlProcess:
    """One running ArduPlane SITL instance (its own process group and temp working dir)."""

    def __init__(self, instance: int, home: SitlHome, speedup: float, workdir: Path, proc: subprocess.Popen[bytes], own_dir: bool):
        self.instance = instance
        self.home = home
        self.speedup = speedup
        self.workdir = workdir
        self.proc = proc
        self._own_dir = own_dir

    @property
    def port(self) -> int:
        """TCP port of SERIAL0 (the MAVLink port that boots it)."""
        return BASE_PORT + PORT_STEP * self.instance

    @property
    def address(self) -> str:
        """The avops link address of SERIAL0."""
        return f"tcp:127.0.0.1:{self.port}"

    @property
    def watch_address(self) -> str:
        """A second MAVLink port (SERIAL1), for a client that only watches."""
        return f"tcp:127.0.0.1:{self.port + 2}"

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def log_text(self) -> str:
        """What the instance printed so far (stdout and stderr)."""
        try:
            return (self.workdir / "sitl.log").read_text(errors="replace")
        except OSError:
            return ""

    def kill(self) -> None:
        """SIGKILL the instance's process group at once (a vehicle lost in flight); `stop` still removes its temp dir."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=10.0)

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the instance (SIGTERM to its process group, SIGKILL after `timeout_s`) and remove its temp dir."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(timeout=10.0)
        _RUNNING.discard(self)
        if self._own_dir:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> SitlProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def __hash__(self) -> int:
        return id(self)


_RUNNING: weakref.WeakSet[SitlProcess] = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:
    # no orphans: whatever a crashed caller left running goes with this process
    for p in list(_RUNNING):
        try:
            p.stop(timeout_s=2.0)
        except Exception:  # noqa: BLE001 - at exit, keep stopping the others
            log.exception("stopping SITL instance %d failed", p.instance)


def _die_with_parent(parent_pid: int) -> Callable[[], None]:
    """A preexec_fn: the child gets SIGKILL when its parent dies (Linux), so a SIGKILLed avops leaves no SITL behind."""

    def preexec() -> None:
        if not die_with_parent(parent_pid):  # the parent died before that took hold
            os._exit(1)

    return preexec


def start_sitl(
    home: SitlHome,
    instance: int | None = None,
    speedup: float = 5.0,
    workdir: Path | None = None,
    params: dict[str, float] | None = None,
    model: str = "plane",
    wind: SitlWind = SitlWind(),
    directory: str | os.PathLike[str] | None = None,
) -> SitlProcess:
    """Start one ArduPlane SITL instance on the ground at `home`; returns once it listens on its port.

    `instance` None picks a free one (`free_instance`). AVOPS_PARAMS, then `params`, then `wind`'s are written to
    a parameter file loaded after ../shared/sitl/plane.parm. The instance boots only when a client connects to
    `address`; it keeps its eeprom and logs in `workdir` (a temp dir removed on stop by default). It dies with
    this process, even a SIGKILLed one (PR_SET_PDEATHSIG: with the thread that started it, so start instances
    from a thread that outlives them). `directory` is where the binary is (`sitl_dir`).
    """
    check_sitl(directory)
    home_dir = sitl_dir(directory).resolve()
    if speedup <= 0:
        raise SitlError(f"speedup: expected > 0, found {speedup}")
    n = free_instance() if instance is None else instance
    own = workdir is None
    if own:
        sweep_stale_workdirs()
        wd = Path(tempfile.mkdtemp(prefix=f"{WORKDIR_PREFIX}{n}-"))
        (wd / OWNER_FILE).write_text(str(os.getpid()))
    else:
        wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    extra = wd / "avops.parm"
    extra.write_text("".join(f"{k} {v:g}\n" for k, v in {**AVOPS_PARAMS, **(params or {}), **wind.params()}.items()))
    defaults = [str(home_dir / "plane.parm"), str(extra)]
    cmd = [
        str(home_dir / "arduplane"), "--model", model, "--speedup", f"{speedup:g}",
        "--defaults", ",".join(defaults), f"-I{n}", "--home", home.arg(), "--wipe",
    ]
    log.info("starting SITL: %s (in %s)", " ".join(cmd), wd)
    logf = open(wd / "sitl.log", "wb")  # noqa: SIM115 - handed to the child, closed below
    try:
        proc = subprocess.Popen(cmd, cwd=wd, stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=_die_with_parent(os.getpid()))
    finally:
        logf.close()
    sp = SitlProcess(n, home, speedup, wd, proc, own)
    _RUNNING.add(sp)
    deadline = time.monotonic() + 15.0
    while True:
        if proc.poll() is not None:
            text = sp.log_text()
            sp.stop()
            raise SitlError(f"SITL instance {n} exited with code {proc.returncode}: {text[-500:]}")
        if "Waiting for connection" in sp.log_text() or "SERIAL0 on TCP port" in sp.log_text():
            return sp
        if time.monotonic() > deadline:
            text = sp.log_text()
            sp.stop()
            raise SitlError(f"SITL instance {n} did not open port {sp.port} within 15 s: {text[-500:]}")
        time.sleep(0.05)


#: the temporary work folders of SITL instances: avops-sitl-<instance>-<random>, with the pid of the avops that
#: made it in OWNER_FILE (a SIGKILLed avops cannot remove its own: the next one to start an instance does)
WORKDIR_PREFIX = "avops-sitl-"
OWNER_FILE = "avops.owner"


def sweep_stale_workdirs() -> list[Path]:
    """Remove the SITL work folders in the temporary folder whose avops is gone (its instances died with it); a
    folder without an owner file, or whose owner runs (or cannot be asked), is kept. Returns those removed."""
    removed = []
    for d in Path(tempfile.gettempdir()).glob(f"{WORKDIR_PREFIX}*"):
        try:
            pid = int((d / OWNER_FILE).read_text())
            if pid <= 0:
                continue
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
        except (OSError, ValueError):  # not ours, being made, or another user's live process
            continue
    return removed


def start_fleet(homes: list[SitlHome], speedup: float = 5.0, params: dict[str, float] | None = None,
                wind: SitlWind = SitlWind(), directory: str | os.PathLike[str] | None = None) -> list[SitlProcess]:
    """Start one instance per home on distinct free instance numbers, the k-th (from 0) with SYSID_THISMAV k + 1 (a
    ground station watching them all, through --mavlink-out, tells them apart); stops the started ones if one fails."""
    started: list[SitlProcess] = []
    used: set[int] = set()
    try:
        for k, home in enumerate(homes):
            n = free_instance(exclude=used)
            used.add(n)
            started.append(start_sitl(home, instance=n, speedup=speedup, params={**(params or {}), "SYSID_THISMAV": k + 1},
                                      wind=wind, directory=directory))
    except BaseException:
        for p in started:
            p.stop()
        raise
    return started
