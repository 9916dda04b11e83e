"""The simulated autopilot's paced loop: SimVehicle flies against the shared epoch and serves its MAVLink link."""

from __future__ import annotations

import logging
import math
import os
import select
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from dynamics.aircraft import jsbsim_aircraft
from dynamics.errors import DynamicsError
from dynamics.fdm import GRAVITY_M_S2, Atmosphere, Fdm, GuidanceSample
from dynamics.geodesy import GeoPoint
from dynamics.guidance import Pilot
from mission import link
from mission.autopilot.approach import Approach, approach_performance
from mission.autopilot.commands import Commands
from mission.autopilot.config import AutopilotState, VehicleConfig
from mission.autopilot.navigator import Nav, Navigator
from mission.autopilot.params import Parameters, default_params
from mission.autopilot.protocol import MissionProtocol
from mission.autopilot.telemetry import Telemetry, default_intervals

log = logging.getLogger(__name__)

MIN_SLEEP_S = 0.005  # wall seconds the paced loop sleeps at least between bursts of simulation
LAG_REPORT_S = 2.0  # simulated seconds of lag before the vehicle says it cannot keep the pace
LAG_REPORT_INTERVAL_S = 5.0  # wall seconds between lag STATUSTEXTs


class SimVehicle(Commands, Parameters, Telemetry, Navigator, Approach):
    """One simulated autopilot: a JSBSim aircraft flown by `dynamics.guidance.Pilot` behind a MAVLink link.

    `run()` serves the link and flies, paced against the epoch, until `stop()` (or SIGTERM in the
    command), a wall-clock or simulated-time limit, or the parent process going away.
    `state()` is a snapshot. Not thread-safe except `stop()`.
    """

    def __init__(self, config: VehicleConfig, tap: link.Tap | None = None) -> None:
        self.config = config
        ac = jsbsim_aircraft(config.aircraft)  # an autopilot's entry has no JSBSim model to fly: exit 2 with the reason
        cruise = config.airspeed_m_s if config.airspeed_m_s is not None else ac.cruise_tas_m_s
        self.fdm = Fdm(ac.model, dt_s=1.0 / config.fdm_rate_hz)
        self.fdm.set_atmosphere(Atmosphere(wind_speed_m_s=config.wind_speed_m_s, wind_from_deg=config.wind_from_deg,
                                           turbulence=config.turbulence, seed=config.seed))
        start = GeoPoint(config.lat_deg, config.lon_deg, config.alt_m)
        self.fdm.start_trimmed(start, heading_deg=config.heading_deg, airspeed_m_s=cruise, gear_up=ac.gear_up)
        spec = ac.guidance
        self.pilot = Pilot(self.fdm, spec)
        self._approach_perf = approach_performance(config.aircraft, config.turbulence, cruise,
                                                   GRAVITY_M_S2 * math.tan(math.radians(spec.bank_limit_deg)))
        steps = max(1, round(1.0 / (spec.rate_hz * self.fdm.dt_s)))
        self.nav_period_s = steps * self.fdm.dt_s
        self._fdm_t0 = self.fdm.time_s

        self.home = (config.lat_deg, config.lon_deg, config.alt_m)
        self.params = default_params(config.sysid, cruise, ac.loiter_radius_m, ac.min_tas_m_s, ac.max_tas_m_s)
        self.link = link.open_link(config.address, src_system=config.sysid, src_component=link.MAV_COMP_ID_AUTOPILOT1,
                                   signing_key=config.signing_key, loss=config.loss, seed=config.seed, tap=tap,
                                   batch=True)
        self.mission = MissionProtocol(config.sysid, link.MAV_COMP_ID_AUTOPILOT1, self._send, self._home_item,
                                       self._mission_changed, retry_s=config.mission_retry_s,
                                       timeout_s=config.mission_timeout_s)
        self.sim_time_s = 0.0
        self.epoch_unix_s: float | None = config.epoch_unix_s
        if self.epoch_unix_s is None and config.control_fd is None:
            self.epoch_unix_s = time.time()
        self._control_buf = b""
        self._control_check_s = 0.0
        self.mode = link.PlaneMode.LOITER
        self.armed = True  # started airborne, engine running
        self.expended = False
        self.target_airspeed_m_s = float(cruise)
        self.reached: deque[int] = deque(maxlen=1000)  # bounded: a DO_JUMP loop may reach items for ever
        self._nav = Nav()
        self._jumps: dict[int, int] = {}
        self._guided_target: tuple[float, float, float, float] | None = None
        self.lag_s = 0.0
        self.max_lag_s = 0.0
        self._lag_reported_wall_s = -math.inf
        self._lagging = False
        self.handler_errors = 0
        self._stop = False
        self._status: Any = self.pilot.status()
        self._intervals = default_intervals(config.telemetry_hz)
        self._due: dict[str, float] = dict.fromkeys(self._intervals, 0.0)
        self._boot_heartbeat_wall_s = -math.inf
        self._mission_complete = False
        self._after_ack: list[Callable[[], Any]] = []
        self._sample: GuidanceSample | None = None
        self._sample_t = math.nan
        self._enter_mode(link.PlaneMode.LOITER)

    # -- public ----------------------------------------------------------------------------------

    @property
    def address(self) -> str:
        """Where the vehicle listens or sends (``tcp:127.0.0.1:PORT`` once bound)."""
        return self.link.address

    def stop(self) -> None:
        """Make `run()` return at its next iteration (safe from a signal handler or another thread)."""
        self._stop = True

    def state(self) -> AutopilotState:
        """A snapshot of the autopilot."""
        s = self._status
        return AutopilotState(
            sim_time_s=self.sim_time_s, mode=link.mode_name(int(self.mode)), custom_mode=int(self.mode),
            armed=self.armed, expended=self.expended, lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_m=s.alt_m,
            airspeed_m_s=0.0 if self.expended else s.tas_m_s, ground_speed_m_s=0.0 if self.expended else s.ground_speed_m_s,
            heading_deg=s.heading_deg, target_airspeed_m_s=self.target_airspeed_m_s,
            mission_count=self.mission.count, current_seq=self.mission.current_seq, reached=tuple(self.reached),
            lag_s=self.lag_s, max_lag_s=self.max_lag_s, link=self.link.stats(), handler_errors=self.handler_errors)

    def target_sim_time_s(self, now_wall_s: float | None = None) -> float:
        """The simulated time the pace asks for at wall time `now_wall_s` (negative before the epoch)."""
        if self.epoch_unix_s is None:
            return -math.inf  # waiting for the epoch from the control pipe
        now = time.time() if now_wall_s is None else now_wall_s
        return (now - self.epoch_unix_s) * self.config.speedup

    def run(self, max_wall_s: float | None = None, max_sim_time_s: float | None = None) -> AutopilotState:
        """Serve the link and fly, paced against the epoch, until stopped or a limit is reached."""
        wall_start = time.monotonic()
        parent_check = 0.0
        speedup = self.config.speedup
        try:
            while not self._stop:
                now_mono = time.monotonic()
                if max_wall_s is not None and now_mono - wall_start >= max_wall_s:
                    break
                if max_sim_time_s is not None and self.sim_time_s >= max_sim_time_s:
                    break
                if self.config.parent_pid is not None and now_mono - parent_check > 0.5:
                    parent_check = now_mono
                    if not _process_alive(self.config.parent_pid) or os.getppid() == 1:
                        log.warning("parent process %d is gone: stopping", self.config.parent_pid)
                        break
                if self.config.control_fd is not None and now_mono - self._control_check_s > 0.1:
                    self._control_check_s = now_mono
                    if not self._read_control():
                        log.warning("vehicle %d: control pipe closed (parent gone): stopping", self.config.sysid)
                        break
                target = self.target_sim_time_s()
                if target < 0.0:
                    # before the epoch the clock stands still; stay visible with a 1 Hz (wall) heartbeat
                    wall = time.time()
                    if wall - self._boot_heartbeat_wall_s >= 1.0:
                        self._boot_heartbeat_wall_s = wall
                        self._send_named("HEARTBEAT")
                    self._service_link(min(0.05, -target / speedup))
                    continue
                steps = 0
                budget_end = now_mono + 0.02  # serve the link at least every 20 ms of wall time
                while self.sim_time_s + self.nav_period_s <= target:
                    self._advance()
                    steps += 1
                    if max_sim_time_s is not None and self.sim_time_s >= max_sim_time_s:
                        break
                    if time.monotonic() > budget_end:
                        break
                self.link.flush_pending()
                behind = target - self.sim_time_s
                self._update_lag(behind)
                if steps and behind > self.nav_period_s:
                    self._service_link(0.0)
                else:
                    # sleep at least MIN_SLEEP_S: at high speedups waking for every 0.1 s of simulated time
                    # costs more than the flying (timestamps stay exact, delivery is in bursts of 5 ms)
                    min_sleep_s = min(MIN_SLEEP_S, 0.5 / speedup)  # never more than 0.5 s simulated
                    wait_s = max(min_sleep_s, (self.sim_time_s + self.nav_period_s - target) / speedup)
                    self._service_link(min(wait_s, 0.05))
        finally:
            self.link.flush(0.2)
        return self.state()

    def close(self) -> None:
        """Close the link."""
        self.link.close()

    def _read_control(self) -> bool:
        """Read the parent's control pipe without blocking; False at end of file."""
        fd = self.config.control_fd
        assert fd is not None
        while True:
            readable, _, _ = select.select([fd], [], [], 0.0)
            if not readable:
                return True
            try:
                chunk = os.read(fd, 4096)
            except BlockingIOError:
                return True
            except OSError:
                return False
            if not chunk:
                return False
            self._control_buf += chunk
            while b"\n" in self._control_buf:
                line, self._control_buf = self._control_buf.split(b"\n", 1)
                self._control_line(line.decode("utf-8", "replace").strip())
            if len(self._control_buf) > 4096:
                self._control_buf = b""  # not ours: never grow without bound

    def _control_line(self, line: str) -> None:
        words = line.split()
        if len(words) == 2 and words[0] == "epoch":
            try:
                epoch = float(words[1])
            except ValueError:
                log.warning("vehicle %d: bad control line %r", self.config.sysid, line)
                return
            if math.isfinite(epoch) and self.epoch_unix_s is None:
                self.epoch_unix_s = epoch
                log.info("vehicle %d: epoch %.3f", self.config.sysid, epoch)
        elif line:
            log.warning("vehicle %d: unknown control line %r", self.config.sysid, line)

    # -- time, lag ---------------------------------------------------------------------------------

    def _update_lag(self, behind_s: float) -> None:
        lag = max(0.0, behind_s - self.nav_period_s)
        self.lag_s = lag
        self.max_lag_s = max(self.max_lag_s, lag)
        wall = time.time()
        if lag > LAG_REPORT_S:
            if not self._lagging or wall - self._lag_reported_wall_s > LAG_REPORT_INTERVAL_S:
                self._lagging = True
                self._lag_reported_wall_s = wall
                self._statustext(link.MAV_SEVERITY_WARNING, f"Lagging {lag:.1f}s behind x{self.config.speedup:g} pace")
                log.warning("vehicle %d is %.1f s (simulated) behind its pace", self.config.sysid, lag)
        elif self._lagging and lag < 0.5 * LAG_REPORT_S:
            self._lagging = False
            self._statustext(link.MAV_SEVERITY_INFO, "Pace recovered")

    # -- link ------------------------------------------------------------------------------------

    def _send(self, msg: Any, peer: int | None = None) -> None:
        try:
            self.link.send(msg, peer)
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True

    def _service_link(self, timeout_s: float) -> None:
        try:
            received = self.link.receive(timeout_s)
        except link.LinkClosedError:
            log.warning("vehicle %d: link closed by the remote end", self.config.sysid)
            self._stop = True
            return
        for peer in self.link.take_new_peers():
            # greet a new client at once: one that waits for a HEARTBEAT before speaking must not wait a
            # simulated second (10 wall seconds at --speedup 0.1) and be closed as silent (link.HANDSHAKE_S)
            self._send_named("HEARTBEAT", peer)
        now = time.time()
        for msg, peer, _signed in received:
            try:
                self._handle(msg, peer, now)
            except Exception:  # noqa: BLE001 - hostile input must never stop the vehicle; counted and logged
                self.handler_errors += 1
                log.exception("vehicle %d: handling %s failed", self.config.sysid, msg.get_type())
        self.mission.tick(now)
        self.link.flush_pending()

    def _advance(self) -> None:
        if not self.expended:
            prev = self.fdm.time_s
            try:
                self._status = self.pilot.step(self.nav_period_s)
            except DynamicsError as exc:
                # the aircraft hit the ground or left JSBSim's envelope (a mission flown into terrain,
                # say): the vehicle is lost, and says so, as a real one would be
                log.error("vehicle %d: %s", self.config.sysid, exc)
                self.sim_time_s += self.nav_period_s
                self._terminate(f"Crashed: {exc}"[:50])
                return
            self.sim_time_s += self.fdm.time_s - prev
        else:
            self.sim_time_s += self.nav_period_s
        self._navigate()
        self._telemetry()



def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
