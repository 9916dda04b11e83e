"""Start N `avops vehicle` processes (one per vehicle) on free TCP ports, report the ports, and stop them cleanly.

Usage::

    from mission.fleet import Fleet, VehicleSpec

    specs = [VehicleSpec("uav1", lat_deg=47.0, lon_deg=8.0, alt_m=1500.0, heading_deg=90.0, sysid=1),
             VehicleSpec("uav2", lat_deg=47.01, lon_deg=8.0, alt_m=1500.0, heading_deg=90.0, sysid=2)]
    with Fleet(specs, speedup=20.0) as fleet:          # start() on enter, stop() on exit
        fleet.address("uav1")                         # "tcp:127.0.0.1:PORT", what dispatch connects to
        ...

Every vehicle gets the same `epoch_unix_s`, so all of them share one mission clock. When none is
given, the clock starts `epoch_margin_s` after the last vehicle reports its port: the epoch is sent
down each vehicle's stdin pipe (``--control-stdin``), and until then their clocks stand still, so a
slow start (JSBSim loading on a busy machine) never puts a vehicle behind its pace.
The children die with their parent, three ways: the stdin pipe reaches end of file, each gets
PR_SET_PDEATHSIG (SIGTERM) on Linux, and each watches the parent's PID (`--parent-pid`); they
exit within about a second of the parent going away, even when it is killed with SIGKILL.
(PR_SET_PDEATHSIG fires when the *thread* that started the child ends: start fleets from a
thread that lives as long as the fleet, e.g. the main thread; the PID watch covers the rest.)
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from mission.errors import MissionError
from mission.paths import output_path
from planner.child import die_with_parent

log = logging.getLogger(__name__)

DEFAULT_START_TIMEOUT_S = 60.0
DEFAULT_EPOCH_MARGIN_S = 0.5


class FleetError(MissionError):
    """Raised when a vehicle process does not start (the message quotes its stderr) or the fleet is misused."""

    exit_code = 1


@dataclasses.dataclass(frozen=True)
class VehicleSpec:
    """One vehicle to start: a name, where it starts (altitude AMSL, true heading), aircraft, MAVLink system id."""

    name: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    sysid: int = 1
    aircraft: str = "c172p"
    airspeed_m_s: float | None = None
    extra_args: tuple[str, ...] = ()  # more `avops vehicle` options for this vehicle only

    def __post_init__(self) -> None:
        if not self.name:
            raise FleetError("vehicle name: expected a non-empty name, found ''")
        if not 1 <= self.sysid <= 254:
            raise FleetError(f"vehicle {self.name}: sysid: expected 1..254, found {self.sysid}")


@dataclasses.dataclass(frozen=True)
class FleetVehicle:
    """A started vehicle: its name, system id, process id and where it listens."""

    name: str
    sysid: int
    pid: int
    port: int

    @property
    def address(self) -> str:
        """The link address to connect to: ``tcp:127.0.0.1:PORT``."""
        return f"tcp:127.0.0.1:{self.port}"


class Fleet:
    """N `python -m mission vehicle` processes listening on tcp:127.0.0.1:0, started together."""

    def __init__(
        self,
        specs: Sequence[VehicleSpec],
        *,
        speedup: float = 1.0,
        epoch_unix_s: float | None = None,
        seed: int = 0,
        loss: float = 0.0,
        signing_key_hex: str | None = None,
        telemetry_hz: float | None = None,
        extra_args: Sequence[str] = (),
        start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
        epoch_margin_s: float = DEFAULT_EPOCH_MARGIN_S,
        log_dir: str | os.PathLike[str] | None = None,
        python: str = sys.executable,
        defer_epoch: bool = False,
    ) -> None:
        names = [s.name for s in specs]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise FleetError(f"vehicle names: expected each once, found {dupes} more than once")
        sysids = [s.sysid for s in specs]
        if len(set(sysids)) != len(sysids):
            raise FleetError(f"vehicle sysids: expected distinct MAVLink system ids, found {sysids}")
        self.specs = list(specs)
        self.speedup = speedup
        self.epoch_unix_s = epoch_unix_s
        self._epoch_given = epoch_unix_s is not None
        # deferred: start() leaves every clock standing until start_clock() (e.g. after the missions are in)
        self._defer_epoch = defer_epoch and not self._epoch_given
        self.seed = seed
        self.loss = loss
        self.signing_key_hex = signing_key_hex
        self.telemetry_hz = telemetry_hz
        self.extra_args = tuple(extra_args)
        self.start_timeout_s = start_timeout_s
        self.epoch_margin_s = epoch_margin_s
        self._log_dir = Path(log_dir) if log_dir is not None else None
        self.python = python
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._stderr: dict[str, IO[bytes]] = {}
        self._stderr_path: dict[str, Path] = {}
        self.vehicles: dict[str, FleetVehicle] = {}

    # -- starting --------------------------------------------------------------------------------

    def command(self, spec: VehicleSpec, index: int) -> list[str]:
        """The command line that starts `spec` (the `index`-th vehicle: its loss seed is seed + index)."""
        cmd = [self.python, "-m", "mission", "vehicle", "--aircraft", spec.aircraft,
               "--lat-deg", repr(spec.lat_deg), "--lon-deg", repr(spec.lon_deg), "--alt-m", repr(spec.alt_m),
               "--heading-deg", repr(spec.heading_deg), "--sysid", str(spec.sysid),
               "--listen", "tcp:127.0.0.1:0", "--speedup", repr(self.speedup), "--seed", str(self.seed + index),
               "--loss", repr(self.loss), "--parent-pid", str(os.getpid()), "--control-stdin"]
        if self._epoch_given:
            cmd += ["--epoch-unix-s", repr(self.epoch_unix_s)]
        if spec.airspeed_m_s is not None:
            cmd += ["--airspeed-m-s", repr(spec.airspeed_m_s)]
        if self.signing_key_hex:
            cmd += ["--signing-key", self.signing_key_hex]
        if self.telemetry_hz is not None:
            cmd += ["--telemetry-hz", repr(self.telemetry_hz)]
        return cmd + list(self.extra_args) + list(spec.extra_args)

    def start(self) -> dict[str, FleetVehicle]:
        """Start every vehicle at once and wait (at most start_timeout_s) until each reports its port."""
        if self._procs:
            raise FleetError("fleet: already started")
        # every vehicle's stderr stays in log_dir/<name>.stderr.log (paths checked before any vehicle starts), or
        # without one in an anonymous file: nothing is left behind however avops ends (killed, it removes nothing)
        paths: dict[str, Path] = {}
        if self._log_dir is not None:
            self._log_dir.mkdir(parents=True, exist_ok=True)
            paths = {spec.name: output_path(self._log_dir, spec.name, ".stderr.log", "vehicle name") for spec in self.specs}
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        try:
            for i, spec in enumerate(self.specs):
                path = paths.get(spec.name)
                err = open(path, "wb") if path is not None else tempfile.TemporaryFile(prefix="avops-fleet-")  # noqa: SIM115 - closed in stop()
                self._stderr[spec.name] = err
                if path is not None:
                    self._stderr_path[spec.name] = path
                self._procs[spec.name] = subprocess.Popen(
                    self.command(spec, i), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
                    env=env, preexec_fn=functools.partial(die_with_parent, os.getpid(), signal.SIGTERM))  # noqa: PLW1509 - prctl must run in the child
            self._read_ports()
            if not self._epoch_given and not self._defer_epoch:
                # everyone is up: start the shared clock a moment from now
                self.start_clock(time.time() + self.epoch_margin_s)
        except BaseException:
            self.stop()
            raise
        return dict(self.vehicles)

    def start_clock(self, epoch_unix_s: float) -> None:
        """Start every vehicle's clock at `epoch_unix_s` (sent down their stdin; before it their clocks stand still)."""
        if self._epoch_given:
            raise FleetError("fleet: the epoch was given at construction; start_clock() cannot move it")
        self.epoch_unix_s = epoch_unix_s
        for name, proc in self._procs.items():
            assert proc.stdin is not None
            try:
                proc.stdin.write(f"epoch {epoch_unix_s!r}\n".encode())
                proc.stdin.flush()
            except (BrokenPipeError, OSError) as exc:
                log.warning("vehicle %s: cannot send the epoch: %s", name, exc)

    def _read_ports(self) -> None:
        deadline = time.monotonic() + self.start_timeout_s
        pending = {name: b"" for name in self._procs}
        sel = selectors.DefaultSelector()
        by_fd: dict[int, str] = {}
        for name, proc in self._procs.items():
            assert proc.stdout is not None
            os.set_blocking(proc.stdout.fileno(), False)
            sel.register(proc.stdout, selectors.EVENT_READ, name)
            by_fd[proc.stdout.fileno()] = name
        try:
            while pending:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise FleetError(f"vehicles {sorted(pending)} did not report a port within "
                                     f"{self.start_timeout_s:g} s{self._stderr_tail(next(iter(pending)))}")
                for key, _ in sel.select(min(remaining, 0.5)):
                    name = key.data
                    try:
                        chunk = os.read(key.fileobj.fileno(), 4096)  # type: ignore[union-attr]
                    except BlockingIOError:
                        continue
                    if not chunk:
                        sel.unregister(key.fileobj)
                        code = self._procs[name].wait(5)
                        raise FleetError(f"vehicle {name} exited with code {code} before listening"
                                         f"{self._stderr_tail(name)}")
                    pending[name] += chunk
                    if b"\n" in pending[name]:
                        line = pending.pop(name).split(b"\n", 1)[0].decode("utf-8", "replace").strip()
                        prefix = "listening tcp:127.0.0.1:"
                        if not line.startswith(prefix):
                            raise FleetError(f"vehicle {name}: expected {prefix}PORT on stdout, found {line!r}")
                        spec = next(s for s in self.specs if s.name == name)
                        self.vehicles[name] = FleetVehicle(name=name, sysid=spec.sysid, pid=self._procs[name].pid,
                                                           port=int(line[len(prefix):]))
                        sel.unregister(key.fileobj)
                for name, proc in self._procs.items():
                    if name in pending and proc.poll() is not None:
                        raise FleetError(f"vehicle {name} exited with code {proc.returncode} before listening"
                                         f"{self._stderr_tail(name)}")
        finally:
            sel.close()
        for proc in self._procs.values():
            # nothing more is read from stdout; a closed pipe would make a final print fail, so drain to nothing
            if proc.stdout is not None:
                proc.stdout.close()
                proc.stdout = None

    def _stderr_tail(self, name: str) -> str:
        text = self._stderr_bytes(name)[-2000:].decode("utf-8", "replace").strip()
        return f"; its stderr: {text}" if text else ""

    def _stderr_bytes(self, name: str) -> bytes:
        path, f = self._stderr_path.get(name), self._stderr.get(name)
        if path is not None:
            return path.read_bytes() if path.exists() else b""
        if f is None or f.closed:
            return b""
        # read at offset 0 without seeking: the vehicle's writes share the file's offset
        return os.pread(f.fileno(), os.fstat(f.fileno()).st_size, 0)

    # -- using -----------------------------------------------------------------------------------

    def address(self, name: str) -> str:
        """``tcp:127.0.0.1:PORT`` of the vehicle `name`."""
        try:
            return self.vehicles[name].address
        except KeyError:
            raise FleetError(f"fleet: no started vehicle {name!r} (have {sorted(self.vehicles)})") from None

    def alive(self, name: str) -> bool:
        """Whether the process of vehicle `name` still runs."""
        proc = self._procs.get(name)
        return proc is not None and proc.poll() is None

    def stderr_text(self, name: str) -> str:
        """What the vehicle `name` wrote on stderr so far (its log; gone after `stop` unless the fleet has a log_dir)."""
        return self._stderr_bytes(name).decode("utf-8", "replace")

    # -- stopping --------------------------------------------------------------------------------

    def stop(self, timeout_s: float = 5.0) -> dict[str, int | None]:
        """Terminate every vehicle (SIGTERM), kill those still running after `timeout_s`; their exit codes."""
        for proc in self._procs.values():
            if proc.poll() is None:
                proc.terminate()
            if proc.stdin is not None:
                try:
                    proc.stdin.close()
                except BrokenPipeError:
                    log.debug("vehicle pid %d: stdin already closed", proc.pid)
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int | None] = {}
        for name, proc in self._procs.items():
            try:
                codes[name] = proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("vehicle %s (pid %d) did not stop on SIGTERM: killing it", name, proc.pid)
                proc.kill()
                codes[name] = proc.wait(5)
            if proc.stdout is not None:
                proc.stdout.close()
        for f in self._stderr.values():
            f.close()
        self._procs.clear()
        self._stderr.clear()
        return codes

    def __enter__(self) -> Fleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
