"""`avops run`: scenario → flight-time table → plan → fleet → dispatch → executive → MCAP and report, in one process tree.

Usage::

    from mission.run import RunOptions, run_scenario
    result = run_scenario("examples/demo.toml", RunOptions(out_path="demo.mcap"))
    result.exit_code, result.report["summary"]

Every process this starts (the `avops vehicle` fleet) is stopped on success, on error and on
Ctrl-C; the vehicles also watch this process and exit when it dies (see mission.fleet).

Here: the loop (Run). Its parts: `replan` (Replanner: planning again in flight), `run_options` (RunOptions, RunResult, the
scenario's overrides), `run_tables` (the flight-time table and its cache, the planner settings), `run_shaping`
(the missions of a plan, pacing floor and top, hold distance, a plan timed on its routes' headings), `run_tap`
(what the links carry, recorded and forwarded), `run_display` (the live display); their public names are this
module's too.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

from dynamics.fdm import JSBSIM_VERSION
from dynamics.flight_time import leg_performance
from dynamics.task_geometry import alt_tolerance_m
from logs import topics
from logs.reader import load_run
from logs.recorder import Recorder
from logs.report import build_report
from mission.dispatch import Dispatcher
from mission.errors import MissionError
from mission.executive import Executive
from mission.fleet import Fleet, VehicleSpec
from mission.items import VehicleMission
from mission.paths import output_path
from mission.replan import MAX_STALE_REPLANS, REPLAN_BUDGET_S, REPLAN_TIME_LIMIT_S, Replanner
from mission.run_display import progress
from mission.run_options import RunOptions, RunResult, with_overrides
from mission.run_shaping import (PACING_SHARE, ROUTE_TIMINGS, WAIT_GROWTH_S, hold_distance_m, pacing_floor_m_s,
                                 pacing_top_m_s, run_missions, start_positions, timed_on_routes)
from mission.run_tables import cache_dir as _cache_dir  # likewise
from mission.run_tables import flight_table, planner_settings, table_cache_path
from mission.run_tap import Forwarder, LinkTap
from mission.scenario import NewTarget, Scenario, flight_time_table, load_scenario, target_sites, vehicle_starts
from mission.sitl import SITL_AUTOPILOT, SITL_TURBULENCE_M_S, SitlHome, SitlProcess, SitlWind, check_sitl, start_fleet
from planner import Problem, solve
from planner.plan import FleetPlan, FleetTask, PlanStatus

__all__ = [
    "DEFAULT_SPEEDUP", "EPOCH_MARGIN_S", "FLEET_FDM_RATE_HZ", "MAX_STALE_REPLANS", "PACING_SHARE", "READ_LAG_WARN_S",
    "REPLAN_BUDGET_S", "REPLAN_TIME_LIMIT_S", "ROUTE_TIMINGS", "TELEMETRY_WALL_HZ", "WAIT_GROWTH_S", "Forwarder",
    "LinkTap", "Replanner", "Run", "RunOptions", "RunResult", "_cache_dir", "flight_table",
    "hold_distance_m", "pacing_floor_m_s", "pacing_top_m_s", "planner_settings", "run_scenario", "table_cache_path",
    "timed_on_routes", "with_overrides",
]

log = logging.getLogger(__name__)

DEFAULT_SPEEDUP = 20.0
FLEET_FDM_RATE_HZ = 60
# the fast telemetry streams of the vehicles avops starts: 4 Hz of simulated time, fewer at high speedups so that
# the run reads at most about this many per stream and wall second (what the executive paces on: 2 looks a
# simulated second; the MCAP keeps what arrives)
TELEMETRY_WALL_HZ = 40.0
READ_LAG_WARN_S = 10.0  # simulated seconds behind the fleet clock that avops's reading may lag before it warns
EPOCH_MARGIN_S = 0.3  # wall seconds between sending the epoch and the mission clock starting


def flight_limit_s(planned: Iterable[FleetTask], speedup: float) -> float:
    """The flight phase's wall seconds for the `planned` tasks flown: three makespans and two minutes of it, and a minute."""
    return (3.0 * max([t.planned_s[2] for t in planned] + [60.0]) + 120.0) / speedup + 60.0


class Run:
    """One `avops run`: owns the fleet, the dispatcher, the recorder, the link tap, the executive and the replanner;
    flies the plan, replanning on a vehicle lost or a scenario event."""

    def __init__(self, scenario_path: str | os.PathLike[str], opts: RunOptions):
        self.scenario_path = Path(scenario_path)
        self.opts = opts
        self.scenario_text = self.scenario_path.read_bytes() if self.scenario_path.exists() else b""
        self.sc = with_overrides(load_scenario(self.scenario_path), opts)
        self.speedup = opts.speedup or self.sc.run.speedup or DEFAULT_SPEEDUP
        self.seed = self.sc.environment.seed if opts.seed is None else opts.seed
        self.out_path = Path(opts.out_path) if opts.out_path else output_path(".", self.sc.name, ".mcap", "name")
        self.settings = planner_settings(self.sc, opts)
        self.timings_s: dict[str, float] = {}
        self.notes: list[str] = []
        self.targets = {t.name: (t.position.lat_deg, t.position.lon_deg, t.position.alt_m) for t in self.sc.targets}
        self.sim_names = [v.name for v in self.sc.vehicles if v.autopilot is None]
        if any(v.autopilot == SITL_AUTOPILOT for v in self.sc.vehicles):
            check_sitl(opts.sitl_dir)  # no binary: exit 2 saying where avops looked, before anything is planned or written
        self.fleet: Fleet | None = None
        self.sitl: dict[str, SitlProcess] = {}  # the ArduPlane SITL instances this run started, by vehicle
        self.dispatcher: Dispatcher | None = None
        self.recorder: Recorder | None = None
        self.executive: Executive | None = None
        self.forwarder: Forwarder | None = None
        self.tap: LinkTap | None = None  # made with the recorder
        self.live = None
        self.epoch_unix_s = 0.0
        self.plan: FleetPlan | None = None  # the initial plan
        self.flying: FleetPlan | None = None  # the plan the fleet flies now: the initial plan, then each replan's
        self.plan_status = ""
        self.mission_end_s = 0.0
        self.read_lag_max_s = 0.0  # the most simulated seconds the latest word of a live vehicle was behind the clock
        self._pending_events = sorted(self.sc.events, key=lambda e: e.time_s)
        self._fault = opts.fail_vehicle_at_s
        self.replanner = Replanner(self)

    # ------------------------------------------------------------------ clock and log

    def mission_time_s(self, vehicle: str | None = None) -> float:
        """Mission time: from the shared epoch for `avops vehicle` processes, else the vehicle's own clock."""
        if vehicle is not None and vehicle not in self.sim_names:
            boot = self.tap.boot_s.get(vehicle) if self.tap else None
            zero = self.executive.tracks[vehicle].clock_zero_s if self.executive and vehicle in self.executive.tracks else None
            return max(0.0, boot - zero) if boot is not None and zero is not None else 0.0
        if self.sim_names:
            return max(0.0, (time.time() - self.epoch_unix_s) * self.speedup)
        return self.executive.now_s() if self.executive else 0.0

    def _on_task(self, event: topics.TaskEvent) -> None:
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.task(event)

    def on_log(self, level: str, text: str, time_s: float) -> None:
        """A line of the run's log, to the MCAP's /log and to the terminal: a run that goes wrong says so while it runs."""
        log.log(logging.getLevelName(level.upper()), "%s", text)
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.log(level, text, time_s)

    # ------------------------------------------------------------------ the run

    def execute(self) -> RunResult:
        """Run the whole loop; always stops the fleet and closes the MCAP."""
        t0 = time.perf_counter()
        table = flight_table(self.sc, self.opts, self.scenario_text, source=f"{self.scenario_path} (flight-time table)")
        self.timings_s["table"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        plan = solve(table, self.settings)  # InfeasibleError: exit 1 with the reason
        plan, table = timed_on_routes(self.sc, self.settings, plan, table, vehicle_starts(self.sc), target_sites(self.sc))
        self.timings_s["plan"] = time.perf_counter() - t1
        if self.sc.events:
            # a replan's table (model times, one arrival heading per target: Replanner._table) with the targets events
            # add, timed now while no clock runs, so that the first replan's straight-on budget is known (every heading
            # took 4-6 times as long and made it 30 minutes at 30x; without seed 115's new target, 47 s late)
            t2, added = time.perf_counter(), tuple(e.target for e in self.sc.events if isinstance(e, NewTarget))
            flight_time_table(self.sc, method="model", seed=self.seed, every_heading=False,
                              targets=target_sites(self.sc, self.sc.targets + added))
            self.timings_s["model_table_idle"] = time.perf_counter() - t2
        self.plan = FleetPlan.of(plan, [v.name for v in self.sc.vehicles], [t.name for t in self.sc.targets])
        self.flying = self.plan
        self.plan_status = plan.status.value
        if plan.status is not PlanStatus.OPTIMAL:
            self.notes.append(f"plan is {self.plan_status} (time limit reached; solver gap {plan.solver.gap})")
        interrupted = False
        try:
            self._start(table)
            self._fly()
        except KeyboardInterrupt:
            interrupted = True
            self._abort()
        finally:
            self._shutdown()
        t_report = time.perf_counter()
        report = build_report(load_run(self.out_path)).to_json()
        self.timings_s["report"] = time.perf_counter() - t_report
        report["summary"]["replans"] = self.executive.replans if self.executive else 0
        if interrupted:
            raise KeyboardInterrupt
        not_done = [t for t in report["tasks"] if t.get("executed_s") is None]
        return RunResult(self.out_path, report, 1 if not_done else 0, self.timings_s,
                         self.executive.replans if self.executive else 0, self.plan_status, self.notes, self.mission_end_s)

    def _start(self, table: Problem) -> None:
        t0 = time.perf_counter()
        sc = self.sc
        # the vehicles' clocks stand still until the epoch, sent once every mission is in and started
        self.epoch_unix_s = math.inf
        self.run_start_unix_s = time.time()
        metadata = {"avops_version": _version(), "jsbsim_version": JSBSIM_VERSION, "solver": self.settings.solver.value,
                    "formulation": self.settings.formulation, "seed": self.seed, "speedup": self.speedup,
                    "scenario": sc.name, "command_line": self.opts.command_line or " ".join(sys.argv)}
        live_sink = None
        if self.opts.live:
            from logs.live import LiveServer  # noqa: PLC0415 - foxglove is only needed for --live
            self.live = LiveServer(self.opts.live_port)
            self.live.start()
            live_sink = self.live
            print(f"live view: {self.live.url}", file=sys.stderr, flush=True)
        # log time = run start + mission time (the mission clock starts once the missions are in)
        self.recorder = Recorder(self.out_path, self.run_start_unix_s, metadata, live=live_sink)
        self.recorder.attach(self.scenario_path.name, self.scenario_text, "application/toml")
        self.recorder.table(table)
        positions = start_positions(sc)
        missions = self.missions_for(self.plan, positions, {v.name: v.heading_deg for v in sc.vehicles}, on_ground=True)
        self.record_plan(self.plan, 0.0, "initial plan", missions)
        if self.opts.mavlink_out:
            self.forwarder = Forwarder(self.opts.mavlink_out)
        self.tap = LinkTap(self.recorder, self.forwarder, self.mission_time_s)
        specs = [VehicleSpec(v.name, *positions[v.name], v.heading_deg, sysid=k + 1, aircraft=v.aircraft)
                 for k, v in enumerate(sc.vehicles) if v.autopilot is None]
        self.tap.system_ids.update({spec.name: spec.sysid for spec in specs})
        wind = sc.environment
        extra = ["--wind-speed-m-s", repr(wind.wind_speed_m_s), "--wind-from-deg", repr(wind.wind_from_deg),
                 "--turbulence", wind.turbulence.value,
                 # 60 Hz JSBSim flies the same legs within 0.1 % of the 120 Hz the tables use, at half the CPU
                 "--fdm-rate-hz", str(FLEET_FDM_RATE_HZ)]
        # the dispatcher asks each vehicle (a SITL's too) for this rate again: with its own default the ground side
        # read ~440 messages per vehicle and wall second at 30x, a third of a core taken from a replan's planner
        telemetry_hz = min(4.0, max(1.0, TELEMETRY_WALL_HZ / self.speedup))
        if specs:
            self.fleet = Fleet(specs, speedup=self.speedup, seed=self.seed, loss=self.opts.loss, extra_args=extra,
                               defer_epoch=True, telemetry_hz=telemetry_hz)
            self.fleet.start()
        self.sitl = _start_sitl(sc, self.speedup, self.opts.sitl_dir)
        self.timings_s["fleet_start"] = time.perf_counter() - t0
        self.dispatcher = self.tap.dispatcher = Dispatcher(tap=self.tap.on_packet, telemetry_hz=telemetry_hz)
        for v in sc.vehicles:
            address = (self.sitl[v.name].address if v.name in self.sitl else v.autopilot
                       or self.fleet.address(v.name))  # type: ignore[union-attr]
            self.tap.system_ids[v.name] = self.dispatcher.connect(v.name, address).system_id
        self.executive = self.tap.executive = Executive(
            self.dispatcher, missions, self.plan, self.targets, separation_s=sc.planner.separation_s, speedup=self.speedup,
            cruise_m_s={v.name: leg_performance(v.aircraft).tas_m_s for v in sc.vehicles},
            min_airspeed_m_s={v.name: pacing_floor_m_s(v.aircraft) for v in sc.vehicles},
            max_airspeed_m_s={v.name: pacing_top_m_s(v.aircraft) for v in sc.vehicles},
            hold_distance_m={v.name: hold_distance_m(v.aircraft) for v in sc.vehicles},
            on_task=self._on_task, on_log=self.on_log, alt_tolerance_m=alt_tolerance_m(sc.environment.turbulence),
            performance={v.name: leg_performance(v.aircraft, sc.environment.turbulence.value) for v in sc.vehicles},
            wind_speed_m_s=sc.environment.wind_speed_m_s, wind_from_deg=sc.environment.wind_from_deg)
        self.executive.start_clock(math.inf)  # nobody is silent before the clock runs
        if not self.opts.pace:
            self.executive.suspend(math.inf)
        for name in self.sim_names:
            self.executive.set_clock_zero(name, 0.0)
        self.timings_s["connect"] = time.perf_counter() - t0 - self.timings_s["fleet_start"]
        for name, m in missions.items():
            flown = self.dispatcher.upload_and_verify(name, m)
            self.executive.missions[name] = flown
        self.timings_s["upload"] = time.perf_counter() - t0 - self.timings_s["fleet_start"] - self.timings_s["connect"]
        self.dispatcher.start_all(list(missions))
        self.timings_s["dispatch"] = time.perf_counter() - t0
        if self.fleet is None:
            # autopilots only: each one's mission clock is its own (from its start or its takeoff), no epoch to wait
            # for (waited for one, a run of two ArduPlane SITL planes never left this loop)
            self.epoch_unix_s = time.time()
            self.executive.start_clock(time.monotonic())
            return
        self.epoch_unix_s = time.time() + EPOCH_MARGIN_S
        self.fleet.start_clock(self.epoch_unix_s)
        self.recorder.add_metadata("avops.clock", {"epoch_unix_s": f"{self.epoch_unix_s:.6f}"})
        self.executive.start_clock(time.monotonic() + max(0.0, self.epoch_unix_s - time.time()))
        while time.time() < self.epoch_unix_s:
            self.executive.step(min(0.05, max(0.0, self.epoch_unix_s - time.time())))

    def missions_for(self, plan: FleetPlan, positions: dict[str, tuple[float, float, float]],
                     headings: dict[str, float], on_ground: bool = False) -> dict[str, VehicleMission]:
        """One mission per live vehicle, flown from `positions` on `headings` (run_shaping.run_missions)."""
        live = set(self.executive.live_vehicles()) if self.executive else {v.name for v in self.sc.vehicles}
        return run_missions(self.sc, plan, positions, headings, self.targets, live, on_ground)

    def record_plan(self, plan: FleetPlan, time_s: float, reason: str, missions: Mapping[str, VehicleMission]) -> None:
        """The plan and, in /routes, the ground track the model flies for each mission (turns included), coloured
        as the PNGs colour every vehicle of the scenario."""
        assert self.recorder is not None
        self.recorder.plan(plan, time_s, reason)
        tracks = {name: list(m.track) for name, m in missions.items() if m.track}
        colors = topics.vehicle_colors(sorted(v.name for v in self.sc.vehicles))
        self.recorder.routes(topics.routes_geojson(tracks, {n: p[:2] for n, p in self.targets.items()}, colors), time_s)

    def _fly(self) -> None:
        ex = self.executive
        assert ex is not None and self.dispatcher is not None
        t0 = time.perf_counter()
        def plan_limit_s() -> float:  # wall seconds from t0 for the plan flown (a replan's may end later)
            return self.opts.timeout_s or flight_limit_s([st.planned for st in ex.status.values() if st.planned], self.speedup)
        limit_s = plan_limit_s()
        with progress(self.opts.progress, self.sc.name, ex, self.dispatcher, self.mission_time_s) as update:
            while not ex.finished():
                if time.perf_counter() - t0 > limit_s:
                    self.on_log("error", f"flight phase timed out after {time.perf_counter() - t0:.0f} s of wall time", self.mission_time_s())
                    for target, task in ex.pending():
                        ex.drop(target, task, "the run timed out")
                    break
                lost = ex.step(0.02)
                now = self.mission_time_s()
                self._watch_read_lag(now)
                reasons = [f"{n} lost ({ex.tracks[n].lost_reason})" for n in lost]
                reasons += self._scenario_events(now)
                if reasons:
                    self.replanner.replan("; ".join(reasons))
                    limit_s = max(limit_s, plan_limit_s())
                update()
        self.timings_s["flight"] = time.perf_counter() - t0
        self.timings_s["recording"] = self.tap.record_s if self.tap else 0.0
        self.mission_end_s = self.mission_time_s()

    def _watch_read_lag(self, now_s: float) -> None:
        """Warn once when avops reads its own vehicles more than READ_LAG_WARN_S late: the machine cannot keep up
        with the speedup, and holds and pacing then act on a past that the vehicles have flown on from."""
        ex = self.executive
        assert ex is not None
        live = ex.live_vehicles()
        heard = [t for n in self.sim_names if n in live for t in [ex.vehicle_time_s(n)] if t is not None]
        if not heard:
            return
        lag_s = now_s - min(heard)
        # telemetry comes TELEMETRY_WALL_HZ times a wall second: at a high speedup its spacing alone is simulated seconds
        warn_s = max(READ_LAG_WARN_S, 3.0 * self.speedup / TELEMETRY_WALL_HZ)
        if lag_s > warn_s >= self.read_lag_max_s:
            self.on_log("warning", f"avops reads its vehicles {lag_s:.0f} s (simulated) late: this machine cannot keep up "
                        f"with speedup {self.speedup:g}; holds and pacing act late (try a lower --speedup)", now_s)
        self.read_lag_max_s = max(self.read_lag_max_s, lag_s)

    def _scenario_events(self, now_s: float) -> list[str]:
        reasons = []
        if self._fault is not None and now_s >= self._fault[1]:
            name, _ = self._fault
            self._fault = None
            self._kill(name)  # the executive notices the silence
        while self._pending_events and self._pending_events[0].time_s <= now_s:
            ev = self._pending_events.pop(0)
            if ev.kind == "lose_vehicle":
                self._kill(ev.vehicle)
                assert self.executive is not None
                if self.executive.mark_lost(ev.vehicle, f"scenario event at {ev.time_s:.0f} s"):
                    reasons.append(f"{ev.vehicle} lost (scenario event)")
            elif ev.kind == "new_target":
                t = ev.target
                self.targets[t.name] = (t.position.lat_deg, t.position.lon_deg, t.position.alt_m)
                assert self.executive is not None
                self.executive.add_target(t.name, self.targets[t.name])
                self.on_log("info", f"new target {t.name} at {t.position.lat_deg:.5f}, {t.position.lon_deg:.5f}", now_s)
                reasons.append(f"new target {t.name}")
        return reasons

    def _kill(self, name: str) -> None:
        """Take vehicle `name` out of the run: kill its process (an `avops vehicle` or the SITL instance avops started),
        or send an autopilot it only connected to home."""
        if self.fleet is not None and name in self.fleet.vehicles:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.fleet.vehicles[name].pid, signal.SIGKILL)
        elif name in self.sitl:
            self.sitl[name].kill()
        elif self.dispatcher is not None:
            with contextlib.suppress(MissionError):
                self.dispatcher.set_mode(name, "RTL")

    # ------------------------------------------------------------------ ending

    def _abort(self) -> None:
        """Ctrl-C: autopilots we only connected to loiter (or RTL); our own vehicles are stopped in _shutdown."""
        if self.dispatcher is None:
            return
        mode = "RTL" if self.opts.on_abort == "rtl" else "LOITER"
        for v in self.sc.vehicles:
            if v.autopilot is not None and v.name not in self.sitl and v.name in self.dispatcher.names:
                with contextlib.suppress(MissionError):
                    self.dispatcher.set_mode(v.name, mode)
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.log("warning", f"interrupted: vehicles stopped, autopilots set to {mode}", self.mission_time_s())

    def _shutdown(self) -> None:
        for closer in (lambda: self.dispatcher and self.dispatcher.close(), lambda: self.fleet and self.fleet.stop(),
                       *(p.stop for p in self.sitl.values()),
                       lambda: self.forwarder and self.forwarder.close(), lambda: self.recorder and self.recorder.close(),
                       lambda: self.live and self.live.stop()):
            try:
                closer()
            except Exception:  # every part must get its chance to stop; the first error is logged
                log.exception("while shutting the run down")


def _start_sitl(sc: Scenario, speedup: float, directory: str | os.PathLike[str] | None) -> dict[str, SitlProcess]:
    """An ArduPlane SITL instance per vehicle on one (`autopilot = "arduplane-sitl"`), by name: each on the ground at
    its position, in the scenario's wind, at the run's speedup; the run stops them (and the kernel, when avops dies:
    PR_SET_PDEATHSIG)."""
    sitl = [v for v in sc.vehicles if v.autopilot == SITL_AUTOPILOT]
    if not sitl:
        return {}
    env = sc.environment
    homes = [SitlHome(v.position.lat_deg, v.position.lon_deg, v.position.alt_m, v.heading_deg) for v in sitl]
    started = start_fleet(homes, speedup=speedup, wind=SitlWind(env.wind_speed_m_s, env.wind_from_deg,
                                                                SITL_TURBULENCE_M_S[env.turbulence.value]),
                         directory=directory)
    return {v.name: p for v, p in zip(sitl, started)}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    try:
        return version("avops")
    except PackageNotFoundError:
        return "0+unknown"


def run_scenario(scenario_path: str | os.PathLike[str], opts: RunOptions | None = None) -> RunResult:
    """Run `scenario_path` end to end (see the module docstring)."""
    return Run(scenario_path, opts or RunOptions()).execute()
