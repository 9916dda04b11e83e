"""A run's replanning: the survivors fly straight on while a forked child times and solves a plan for what is left, and the run's loop reads the links on; then the new missions are uploaded and started together."""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dynamics.flight_time import TargetSite, VehicleStart, leg_performance, route_entries, with_route_entries
from dynamics.geodesy import GeoPoint
from dynamics.in_flight import straight_on
from mission.errors import MissionError
from mission.executive import CATCH_UP_WALL_S, TASK_ORDER
from mission.run_shaping import route_stops, timed_on_routes
from mission.scenario import environment_model, flight_time_table, task_heights
from planner import InfeasibleError, Problem, Settings, solve, surviving_routes, time_routes
from planner.child import ChildCall
from planner.plan import DoneTask, FleetPlan

if TYPE_CHECKING:
    from mission.run import Run

__all__ = ["MAX_STALE_REPLANS", "REPLAN_BUDGET_S", "REPLAN_TIME_LIMIT_S", "Replanned", "Replanner"]

REPLAN_TIME_LIMIT_S = 2.0  # wall seconds per solve of a replan (the fleet flies straight on meanwhile)
# wall seconds the survivors fly straight on while a replan is made and uploaded, at least (see Replanner.budget_s)
REPLAN_BUDGET_S = 3.0
# wall seconds a late replan allows itself to time its plan again, before the missions (and their uploads) start
RETIME_WALL_S = 0.5
MAX_STALE_REPLANS = 2  # plans made again because the fleet changed while one was made, before one is flown as it is


@dataclass(frozen=True)
class Replanned:
    """What planning the rest gave: the plan (None: no set of the remaining targets has one) and its table, the
    targets it leaves out, wall seconds of the tables and of the whole, why the full set had no plan (if it had none)."""

    plan: FleetPlan | None
    table: Problem | None
    dropped: tuple[str, ...]
    table_s: float
    plan_s: float
    infeasible: str | None


class Replanner:
    """The run's replanning: the fleet flies straight on while a plan for what is left is timed, solved (the largest set
    of targets that has one), uploaded and started together; a plan made for a fleet that changed meanwhile is made
    again (MAX_STALE_REPLANS times at most)."""

    def __init__(self, run: Run) -> None:
        self.run = run

    def replan(self, reason: str, stale_replans: int = 0) -> None:
        """Plan again for what is left (the vehicles still flying, the tasks not done) and fly it: while the
        planner works the fleet flies straight on; `reason` goes to the log."""
        run = self.run
        ex = run.executive
        assert ex is not None and run.dispatcher is not None and run.recorder is not None
        # what the links already hold happened before now: the plan must start from it (a busy machine reads late)
        for name in ex.step(0.0, catch_up_to_s=run.mission_time_s()):
            reason += f"; {name} lost ({ex.tracks[name].lost_reason})"
        now, live, pending = run.mission_time_s(), ex.live_vehicles(), ex.pending()
        if not pending:  # a vehicle lost after the last task: nothing to plan again
            run.on_log("info", f"nothing left to replan at {now:.1f} s: {reason}", now)
            return
        run.on_log("warning", f"replanning at {now:.1f} s: {reason}", now)
        ex.replans += 1
        if not live:
            for target, task in pending:
                ex.drop(target, task, "no vehicle left")
            return
        pending_targets = list(dict.fromkeys(t for t, _ in pending))
        # While the planner works the survivors fly straight on at cruise (a GUIDED go-to far ahead on their
        # track): where each will be when the new missions start is then known, and the table starts there.
        budget_s = self.budget_s()
        wall0 = time.perf_counter()
        start_s = now + budget_s * run.speedup
        ex.suspend(start_s)
        positions = {v.name: (v.position.lat_deg, v.position.lon_deg, v.position.alt_m) for v in run.sc.vehicles}
        starts = []
        headings = {v.name: v.heading_deg for v in run.sc.vehicles}
        slots = {v.name: k + 1 for k, v in enumerate(run.sc.vehicles)}
        t_goto = time.perf_counter()
        for name in live:
            v = run.sc.vehicle(name)
            there, far, heading = self._straight_on(name, v.heading_deg, start_s - now)
            headings[name] = heading
            try:
                run.dispatcher.reposition(name, far.lat_deg, far.lon_deg, there.alt_m)
            except MissionError as exc:
                run.on_log("warning", f"{name}: GUIDED go-to refused while replanning: {exc}", now)
            positions[name] = (there.lat_deg, there.lon_deg, there.alt_m)
            endurance = None if v.endurance_s is None else max(0.0, v.endurance_s - start_s)
            starts.append(VehicleStart(name, v.aircraft, there, heading, endurance_s=endurance, altitude_slot=slots[name]))
        goto_s = time.perf_counter() - t_goto
        settings = dataclasses.replace(run.settings, time_limit_s=min(run.settings.time_limit_s or REPLAN_TIME_LIMIT_S, REPLAN_TIME_LIMIT_S))
        job = ChildCall(lambda: self._plan_rest(starts, start_s, pending_targets, settings)) if hasattr(os, "fork") else None
        lost_meanwhile: list[str] = []
        late = False
        try:
            # the links are read on while the child plans (on the machine's other core): what happens meanwhile is
            # handled as it comes, and no backlog is left for the catch-up to read
            while job is not None and not job.ready(0.0):
                lost_meanwhile += ex.step(0.01)
                if not late and run.mission_time_s() >= start_s:
                    late = True
                    ex.suspend(math.inf)  # late: no pacing of the old missions while the fleet flies straight on
            out = None if job is None else job.result(0.0)
        finally:
            if job is not None:
                job.kill()
        if out is None:  # no fork, or the child failed: plan here (a planner error then raises here, with its message)
            out = self._plan_rest(starts, start_s, pending_targets, settings)
        if out.infeasible is not None:
            run.on_log("warning", f"no plan for every remaining task: {out.infeasible}", now)
        plan, table, dropped, table_s, plan_s = out.plan, out.table, out.dropped, out.table_s, out.plan_s
        run.timings_s["plan"] = run.timings_s.get("plan", 0.0) + plan_s
        run.timings_s["replan_table"] = max(run.timings_s.get("replan_table", 0.0), table_s)
        for target in (pending_targets if plan is None else dropped):
            for tgt, task in pending:
                if tgt == target:
                    ex.drop(tgt, task, "no plan exists for it with the vehicles left")
        if plan is None:
            return
        # what happened while the planner worked (a task flown, a vehicle expended or lost before its straight-on
        # took hold) makes this plan one of a fleet that is no more: plan again from what is now known
        t_catch = time.perf_counter()
        lost_meanwhile += ex.step(0.0, catch_up_to_s=run.mission_time_s())
        catch_s = time.perf_counter() - t_catch
        changed = [k for k in pending if ex.status[k].done_time_s is not None], sorted(set(live) - set(ex.live_vehicles()))
        if (changed[0] or changed[1]) and stale_replans < MAX_STALE_REPLANS:
            what = [f"{t} {k} done" for t, k in changed[0]] + [f"{n} no longer flying" for n in changed[1]]
            self.replan(f"{reason}; while planning: {', '.join(what)}", stale_replans + 1)
            return
        # a replan slower than its budget would start the missions late, the vehicles further on their straights
        # than the table starts them: the plan is timed again from where they will be when the missions start
        # (same routes; seed 115: 10 s of wall time on a loaded machine against a 7.8 s budget put a c172p's
        # classifies 11-18 s late and past its endurance, the whole fleet 47 s behind its plan)
        start_missions_s = run.mission_time_s() + run.speedup * (RETIME_WALL_S + 1.5 * run.timings_s.get("replan_upload", 0.0))
        if start_missions_s > start_s:
            retimed = self._retimed(plan, table, starts, start_s, start_missions_s, settings)
            if retimed is not None:
                run.on_log("warning", f"the replan took {time.perf_counter() - wall0:.1f} s of wall time, more than the "
                           f"{budget_s:.1f} s the fleet flew straight on: its plan is timed again from where the fleet "
                           f"will be at {start_missions_s:.1f} s, {start_missions_s - start_s:.1f} s later",
                           run.mission_time_s())
                plan, table, moved = retimed
                positions.update(moved)
                start_s = start_missions_s
        t_missions = time.perf_counter()
        missions = run.missions_for(plan, positions, headings)
        missions_s = time.perf_counter() - t_missions
        uploaded = {}
        t_upload = time.perf_counter()
        for name, m in missions.items():  # the fleet still flies straight on: upload everything, then start together
            try:
                uploaded[name] = run.dispatcher.upload_and_verify(name, m, keep_clock=True)
            except MissionError as exc:
                run.on_log("error", f"{name}: new mission not taken: {exc}", run.mission_time_s())
        upload_s = time.perf_counter() - t_upload
        run.timings_s["replan_upload"] = max(run.timings_s.get("replan_upload", 0.0), upload_s)
        # the new plan's time 0 is when its missions start from where the table starts them
        took_s = time.perf_counter() - wall0
        run.timings_s["replan_max"] = max(run.timings_s.get("replan_max", 0.0), took_s)
        late_s = run.mission_time_s() - start_s
        gap = plan.plan.solver.gap
        legs = (table.meta or {}).get("legs") if table is not None else None
        parts = (f"go-tos {goto_s:.1f} s, tables {table_s:.1f} s ({len(plan.target_names)} targets, {legs} legs), "
                 f"planning {plan_s - table_s:.1f} s ({plan.plan.status.value}, J = {plan.plan.objective:.6g}, proven gap "
                 f"{'?' if gap is None else f'{gap:.1%}'}), catch-up {catch_s:.1f} s, missions {missions_s:.1f} s, "
                 f"uploads {upload_s:.1f} s")
        if late_s > 0.0:
            run.on_log("warning", f"the new missions start {late_s:.1f} s late: the replan took {took_s:.1f} s of wall time "
                       f"({parts}), the fleet flew straight on for {budget_s:.1f} s; the new plan is timed from then",
                       run.mission_time_s())
            # the plan's times count from when its missions start, not from when they were meant to: its windows
            # then hold for the flight from there (the vehicles flew on along the start headings meanwhile)
            start_s = run.mission_time_s()
            ex.suspend(start_s)
        else:
            run.on_log("info", f"replanned in {took_s:.1f} s of wall time ({parts}) of the {budget_s:.1f} s the fleet "
                       "flies straight on", run.mission_time_s())
        # events read during the uploads are about the old missions: they are handled before the new plan is
        # adopted (at least once, also when the replan is late)
        lost_meanwhile += ex.step(0.0, catch_up_to_s=run.mission_time_s())
        while run.mission_time_s() < start_s:
            lost_meanwhile += ex.step(0.01)
        plan = plan.at(start_s)
        ex.set_plan(plan, uploaded)
        run.flying = plan
        try:
            run.dispatcher.start_all(list(uploaded), arm=False)
        except MissionError as exc:
            run.on_log("error", f"new missions not all started: {exc}", run.mission_time_s())
        run.recorder.table(table, start_s)
        run.record_plan(plan, start_s, f"replan: {reason}", missions)
        if lost_meanwhile:
            self.replan("; ".join(f"{n} lost ({ex.tracks[n].lost_reason})" for n in lost_meanwhile))

    def budget_s(self) -> float:
        """Wall seconds the fleet flies straight on while it is replanned: a solve's limit, the model table and
        the uploads, and a second to spare; at least 1.2 times the slowest replan so far. Before the first
        replan the table is the one timed before the epoch, on an idle machine: in flight the fleet's
        vehicles take most of it, and the same table took up to four times as long (6 vehicles x 3
        targets at speedup 20 on 2 cores); uploads to a fleet in flight take twice the first ones; the catch-up
        with the fleet after the solve may take CATCH_UP_WALL_S."""
        run = self.run
        t = run.timings_s
        table_s = max(1.5 * t.get("replan_table", 0.0), 4.0 * t.get("model_table_idle", 0.0))
        upload_s = max(1.5 * t.get("replan_upload", 0.0), 2.0 * t.get("upload", 0.0))
        return max(REPLAN_BUDGET_S, REPLAN_TIME_LIMIT_S + table_s + upload_s + CATCH_UP_WALL_S, 1.2 * t.get("replan_max", 0.0))

    def _straight_on(self, name: str, heading_deg: float, duration_s: float) -> tuple[GeoPoint, GeoPoint, float]:
        """Where vehicle `name`, flying straight on from its telemetry now at its altitude, is `duration_s` of mission
        time later; a point far ahead on that line (its go-to); the heading it holds (its telemetry's, else
        `heading_deg`)."""
        run = self.run
        env = run.sc.environment
        st = run.dispatcher.state(name)
        heading = st.heading_deg if math.isfinite(st.heading_deg) else heading_deg
        perf = leg_performance(run.sc.vehicle(name).aircraft, env.turbulence.value)
        there, far = straight_on(st.lat_deg, st.lon_deg, heading, perf, max(0.0, duration_s), env.wind_speed_m_s, env.wind_from_deg)
        return GeoPoint(there.lat_deg, there.lon_deg, st.alt_m), far, heading

    def _retimed(self, plan: FleetPlan, table: Problem, starts: list[VehicleStart], start_s: float, later_s: float,
                 settings: Settings) -> tuple[FleetPlan, Problem, dict[str, tuple[float, float, float]]] | None:
        """`plan` (made on `table`, whose time 0 is `start_s`, for the fleet at `starts`) timed again for its missions
        starting at `later_s`, the vehicles then where their straights take them: the same routes, every leg timed
        from there (`route_entries` with the sources), the table's endurances and done tasks counted from then.
        Also the positions the missions start from; None when the routes keep no schedule from there."""
        run = self.run
        shift = later_s - start_s
        now = run.mission_time_s()
        moved, positions = [], {}
        for s in starts:
            there, _, heading = self._straight_on(s.name, s.heading_deg, later_s - now)
            positions[s.name] = (there.lat_deg, there.lon_deg, there.alt_m)
            moved.append(dataclasses.replace(s, position=there, heading_deg=heading))
        sites = [TargetSite(n, GeoPoint(*run.targets[n])) for n in plan.target_names]
        meta = table.meta or {}
        entries = route_entries(moved, sites, route_stops(plan.plan, len(moved), shift), heights=task_heights(run.sc), environment=environment_model(run.sc),
                                samples=meta.get("samples", 8), seed=meta.get("seed", 0), sources=True)
        later = with_route_entries(dataclasses.replace(
            table, clock_s=later_s, endurance=tuple(max(0.0, e - shift) for e in table.endurance),
            done=tuple(dataclasses.replace(d, time=d.time - shift) for d in table.done)), entries)
        timed = time_routes(later, settings, plan.plan, f"timed again from {later_s:.1f} s, where the fleet flew on to "
                            f"while it was replanned; status, bound and gap are of the solve before")
        if timed is None:
            return None
        return FleetPlan.of(timed, plan.vehicle_names, plan.target_names), later, positions

    def _plan_rest(self, starts: list[VehicleStart], start_s: float, pending_targets: list[str],
                   settings: Settings) -> Replanned:
        """A plan for the largest set of the remaining targets that has one (all of them, if possible), timed from
        `start_s` with the survivors at `starts`: the tables and solves of a replan (run in a child process)."""
        run = self.run
        live = [s.name for s in starts]
        infeasible = None
        candidates = [list(c) for k in range(len(pending_targets), 0, -1) for c in itertools.combinations(pending_targets, k)]
        t0 = time.perf_counter()
        table_s = 0.0
        for attempt, subset in enumerate(candidates[:32]):
            t_table = time.perf_counter()
            sites = [TargetSite(n, GeoPoint(*run.targets[n])) for n in subset]
            table = self._table(starts, sites, start_s)
            table_s += time.perf_counter() - t_table
            try:
                # what survives of the plan being flown (matched by vehicle and target names) starts the search
                start = surviving_routes(run.flying.plan, table) if run.flying else None
                solved, table = timed_on_routes(run.sc, settings, solve(table, settings, start=start), table, starts, sites)
            except InfeasibleError as exc:
                if attempt == 0:
                    infeasible = str(exc)
                continue
            return Replanned(FleetPlan.of(solved, live, subset), table, tuple(t for t in pending_targets if t not in subset),
                             table_s, time.perf_counter() - t0, infeasible)
        return Replanned(None, None, (), table_s, time.perf_counter() - t0, infeasible)

    def _table(self, starts: list[VehicleStart], sites: list[TargetSite], now_s: float) -> Problem:
        run = self.run
        ex = run.executive
        assert ex is not None
        names = [s.name for s in starts]
        targets = [t.name for t in sites]
        done = []
        for target in targets:
            # only an unbroken classify → attack → verify prefix counts as done: a task flown before its
            # predecessor (a broken precedence) is flown again after it
            for task in TASK_ORDER:
                st = ex.status.get((target, task))
                if st is None or st.done_time_s is None or not st.precedence_ok:
                    break
                done.append(DoneTask(targets.index(target), task,
                                     names.index(st.done_vehicle) if st.done_vehicle in names else None,
                                     min(0.0, st.done_time_s - now_s)))
        # model times take milliseconds (simulate would fork a process pool next to our threads); at each target only
        # the arrival heading from the vehicle's position: the plan is timed on its routes' own headings after
        # (timed_on_routes), and every other heading cost a leg per target, per vehicle and sample (10 vehicles x 6
        # targets took 25 s of a 29 s replan budget while the fleet flew: the new missions started 330 s late)
        return dataclasses.replace(flight_time_table(run.sc, method="model", seed=run.seed, vehicles=starts, targets=sites,
                                                     done=done, clock_s=now_s, every_heading=False), source="replanning table")
