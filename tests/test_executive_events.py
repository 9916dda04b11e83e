"""Pins how the executive judges dispatcher events: by the mission they came from, also after a new plan is adopted."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest

from dynamics.flight_time import leg_performance
from dynamics.geodesy import GeoPoint, direct, inverse_deg
from tests.plans import fleet_plan, scenario_of, tasks_plan
from mission.dispatch import Dispatcher, EventKind, VehicleEvent
from mission.executive import Executive, Hold
from mission.pacing import LAST_PACE_S
from mission.fleet import Fleet, VehicleSpec
from mission.items import RoleKind, VehicleMission, build_missions
from mission.run import pacing_floor_m_s, pacing_top_m_s
from planner.vocabulary import Task

RAW = {
    "vehicles": [
        {"name": "uav1", "aircraft": "c172p", "heading_deg": 90.0, "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 600.0}},
        {"name": "uav2", "aircraft": "c172p", "heading_deg": 90.0, "position": {"lat_deg": 47.01, "lon_deg": 7.95, "alt_m": 610.0}},
    ],
    "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}},
                {"name": "t2", "position": {"lat_deg": 47.01, "lon_deg": 8.02, "alt_m": 450.0}}],
    "tasks": {"classify_agl_m": 200.0, "attack_agl_m": 30.0, "verify_agl_m": 150.0, "altitude_step_m": 30.0,
              "sink": {"lat_deg": 47.02, "lon_deg": 8.0, "alt_m": 600.0}},
}
SCENARIO = scenario_of(RAW)


def _plan(routes: list[dict]) -> dict:
    return {"status": "optimal", "tasks": [], "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 0.0}],
            "routes": routes}


# first plan: uav1 classifies and attacks t1; the replan (t1's attack not yet heard of) gives uav1 t2's attack instead
OLD = build_missions(fleet_plan(_plan([
    {"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 73.0}, {"target": 1, "task": "attack", "time": 150.0}], "end": "attack"},
    {"vehicle": 2, "visits": [], "end": "sink"},
]), SCENARIO), SCENARIO)
NEW = build_missions(fleet_plan(_plan([
    {"vehicle": 1, "visits": [{"target": 2, "task": "attack", "time": 90.0}], "end": "attack"},
    {"vehicle": 2, "visits": [{"target": 1, "task": "attack", "time": 120.0}], "end": "attack"},
]), SCENARIO), SCENARIO)


def _fleet(speedup: float) -> Iterator[Dispatcher]:
    """Two real simulated vehicles where the scenario has them: the executive reads their clocks."""
    specs = [VehicleSpec(v["name"], v["position"]["lat_deg"], v["position"]["lon_deg"], v["position"]["alt_m"],
                         v["heading_deg"], sysid=k + 1) for k, v in enumerate(RAW["vehicles"])]
    with Fleet(specs, speedup=speedup, epoch_margin_s=0.0) as fleet:
        d = Dispatcher()
        try:
            for spec in specs:
                d.connect(spec.name, f"tcp:127.0.0.1:{fleet.vehicles[spec.name].port}")
            yield d
        finally:
            d.close()


def _connected() -> Iterator[Dispatcher]:
    yield from _fleet(5.0)


dispatcher = pytest.fixture(scope="module")(_connected)
fresh_dispatcher = pytest.fixture(_connected)  # one whose vehicles no test has expended


@pytest.fixture
def real_time_dispatcher() -> Iterator[Dispatcher]:
    """Vehicles at speedup 1: a test that must look at one within a second or two of simulated time has them in wall time."""
    yield from _fleet(1.0)


def _task_seq(mission: VehicleMission, target: str, task: Task) -> int:
    return next(k for k, r in enumerate(mission.roles) if r.kind is RoleKind.TASK and (r.target, r.task) == (target, task))


def _event(kind: EventKind, mission: VehicleMission, vehicle_time_s: float, seq: int | None = None,
           target: str | None = None, task: Task | None = None, alt_m: float | None = None) -> VehicleEvent:
    return VehicleEvent(vehicle="uav1", kind=kind, time_s=None, vehicle_time_s=vehicle_time_s, wall_time_s=time.time(), seq=seq,
                     target=target, task=task, lat_deg=47.0, lon_deg=8.0, alt_m=alt_m, mission=mission)


def test_an_event_read_after_a_replan_is_judged_by_the_mission_it_came_from(dispatcher: Dispatcher) -> None:
    """uav1 attacked t1 on its first mission, but the event was read after the replan gave it t2: the attack counts
    for t1 at the first mission's attack height, and the flight termination that follows is its end, not a loss."""
    done: list[dict] = []
    ex = Executive(dispatcher, OLD, tasks_plan([("t1", "attack", "uav1", 150.0, (140.0, 150.0, 160.0))]),
                   {"t1": (47.0, 8.0, 400.0), "t2": (47.01, 8.02, 450.0)}, separation_s=5.0, speedup=1.0,
                   on_task=done.append)
    ex.set_plan(tasks_plan([("t2", "attack", "uav1", 90.0, (80.0, 90.0, 100.0)),
                            ("t1", "attack", "uav2", 120.0, (110.0, 120.0, 130.0))], clock_s=60.0), NEW)
    seq = _task_seq(OLD["uav1"], "t1", Task.ATTACK)
    attack_alt_m = OLD["uav1"].items[seq].z
    assert seq != _task_seq(NEW["uav1"], "t2", Task.ATTACK) or NEW["uav1"].items[seq].z != attack_alt_m

    assert ex.handle(_event(EventKind.CLOCK_START, OLD["uav1"], 1000.0)) == []
    assert ex.handle(_event(EventKind.TASK_DONE, OLD["uav1"], 1151.0, seq, "t1", Task.ATTACK, alt_m=attack_alt_m)) == []
    assert ex.handle(_event(EventKind.EXPENDED, OLD["uav1"], 1151.5)) == []

    assert [(d.target, d.task.label, d.vehicle, d.executed_s) for d in done] == [("t1", "attack", "uav1", 151.0)]
    assert done[0].planned_alt_m == attack_alt_m
    assert ex.status[("t1", Task.ATTACK)].done_vehicle == "uav1"
    assert "uav1" not in ex.live_vehicles() and not ex.tracks["uav1"].lost
    assert ("t2", Task.ATTACK) in ex.pending()


def test_an_attack_another_vehicle_flew_first_spends_the_vehicle_not_loses_it(dispatcher: Dispatcher) -> None:
    """uav2 attacked t1 first; uav1, on a mission that still had t1's attack, passes it and terminates. The attack
    stays uav2's, and uav1 is expended on it, not lost (a loss would replan, for nothing, after the last task)."""
    ex = Executive(dispatcher, OLD, tasks_plan([("t1", "attack", "uav2", 120.0, (110.0, 120.0, 130.0))]),
                   {"t1": (47.0, 8.0, 400.0)}, separation_s=5.0, speedup=1.0)
    seq = _task_seq(OLD["uav1"], "t1", Task.ATTACK)
    for name in ("uav1", "uav2"):
        ex.handle(VehicleEvent(vehicle=name, kind=EventKind.CLOCK_START, time_s=None, vehicle_time_s=1000.0, wall_time_s=0.0))
    ex.handle(VehicleEvent(vehicle="uav2", kind=EventKind.TASK_DONE, time_s=None, vehicle_time_s=1120.0, wall_time_s=0.0,
                           target="t1", task=Task.ATTACK))
    assert ex.handle(_event(EventKind.TASK_DONE, OLD["uav1"], 1151.0, seq, "t1", Task.ATTACK)) == []
    assert ex.handle(_event(EventKind.EXPENDED, OLD["uav1"], 1151.5)) == []
    assert ex.status[("t1", Task.ATTACK)].done_vehicle == "uav2" and ex.status[("t1", Task.ATTACK)].done_time_s == 120.0
    assert ex.tracks["uav1"].expended and not ex.tracks["uav1"].lost and "uav1" not in ex.live_vehicles()


def test_a_flight_terminated_before_its_missions_attack_is_a_loss(dispatcher: Dispatcher) -> None:
    """The same termination without the attack done is a vehicle lost, with the reason."""
    ex = Executive(dispatcher, OLD, tasks_plan([("t1", "attack", "uav1", 150.0, (140.0, 150.0, 160.0))]),
                   {"t1": (47.0, 8.0, 400.0)}, separation_s=5.0, speedup=1.0)
    ex.handle(_event(EventKind.CLOCK_START, OLD["uav1"], 1000.0))
    assert ex.handle(_event(EventKind.EXPENDED, OLD["uav1"], 1100.0)) == ["uav1"]
    assert ex.tracks["uav1"].lost_reason == "flight terminated before its attack"


def test_a_successor_read_before_its_predecessor_is_judged_again_by_the_clocks(dispatcher: Dispatcher) -> None:
    """uav2's verify (done at 40 s on its clock) is read before uav1's attack (done at 20 s): judged broken when read,
    held once the attack is known (20 + 5 s separation <= 40)."""
    ex = Executive(dispatcher, NEW, tasks_plan([("t1", "attack", "uav1", 20.0, (15.0, 20.0, 25.0)),
                                     ("t1", "verify", "uav2", 40.0, (35.0, 40.0, 45.0))]),
                   {"t1": (47.0, 8.0, 400.0)}, separation_s=5.0, speedup=1.0)
    for name in ("uav1", "uav2"):
        ex.handle(VehicleEvent(vehicle=name, kind=EventKind.CLOCK_START, time_s=None, vehicle_time_s=1000.0, wall_time_s=0.0))
    done = {"kind": EventKind.TASK_DONE, "time_s": None, "wall_time_s": 0.0, "target": "t1"}
    ex.handle(VehicleEvent(vehicle="uav2", vehicle_time_s=1040.0, task=Task.VERIFY, **done))
    assert ex.status[("t1", Task.VERIFY)].precedence_ok is False
    ex.handle(VehicleEvent(vehicle="uav1", vehicle_time_s=1020.0, task=Task.ATTACK, **done))
    assert ex.status[("t1", Task.VERIFY)].precedence_ok is True and ex.status[("t1", Task.VERIFY)].separation_ok is True


def test_a_predecessor_not_yet_done_is_bounded_by_its_own_clock(fresh_dispatcher: Dispatcher) -> None:
    """uav1's attack (planned at 20 s, not done) precedes uav2's verify; uav1's link is read 20 s behind uav2's: the
    verify may come at uav1's clock plus the separation, not at uav2's (uav1 may have attacked since it was heard)."""
    ex = Executive(fresh_dispatcher, NEW, tasks_plan([("t1", "attack", "uav1", 20.0, (15.0, 20.0, 25.0)),
                                           ("t1", "verify", "uav2", 40.0, (35.0, 40.0, 45.0))]),
                   {"t1": (47.0, 8.0, 400.0)}, separation_s=5.0, speedup=1.0)
    for _ in range(200):  # until both clocks are heard (10 s at most)
        ex.step(0.05)
        if all(math.isfinite(fresh_dispatcher.state(n).vehicle_time_s) for n in ("uav1", "uav2")):
            break
    assert all(math.isfinite(fresh_dispatcher.state(n).vehicle_time_s) for n in ("uav1", "uav2")), \
        [fresh_dispatcher.state(n).vehicle_time_s for n in ("uav1", "uav2")]
    for name, mission_time_s in (("uav1", 50.0), ("uav2", 70.0)):
        ex.set_clock_zero(name, fresh_dispatcher.state(name).vehicle_time_s - mission_time_s)
    blocked, ready_s = ex.pacer.ready_s("uav2", "t1", Task.VERIFY)
    assert blocked and ready_s == pytest.approx(ex.vehicle_time_s("uav1") + 5.0, abs=1e-9)
    assert ex.vehicle_time_s("uav2") - ex.vehicle_time_s("uav1") == pytest.approx(20.0, abs=2.0)


def _attack_ahead(dispatcher: Dispatcher, distance_m: float, planned_s: float,
                  window_s: tuple[float, float, float] | None = None) -> tuple[Executive, VehicleMission, list]:
    """uav1's mission to attack a target `distance_m` ahead of it at `planned_s`, uploaded and started; the executive
    of it (its log lines collected; the attack's window `window_s`, else planned +- 5 s) with uav1's clock zero at
    the start."""
    dispatcher.position_alt_m("uav1")
    st = dispatcher.state("uav1")
    ahead = direct(GeoPoint(st.lat_deg, st.lon_deg), st.heading_deg, distance_m)
    target = {"name": "t1", "position": {"lat_deg": ahead.lat_deg, "lon_deg": ahead.lon_deg, "alt_m": st.alt_m - 30.0}}
    scenario = scenario_of({**RAW, "vehicles": [{**RAW["vehicles"][0], "heading_deg": st.heading_deg,
                                                 "position": {"lat_deg": st.lat_deg, "lon_deg": st.lon_deg, "alt_m": st.alt_m}}],
                            "targets": [target]})
    perf = leg_performance("c172p")
    plan = {"status": "optimal", "tasks": [], "departures": [{"vehicle": 1, "delay": 0.0}],
            "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "attack", "time": planned_s}], "end": "attack"}]}
    mission = build_missions(fleet_plan(plan, scenario), scenario)["uav1"]
    logs: list[tuple[str, str]] = []
    ex = Executive(dispatcher, {"uav1": mission}, tasks_plan([("t1", "attack", "uav1", planned_s, window_s or (planned_s - 5.0, planned_s, planned_s + 5.0))]),
                   {"t1": (ahead.lat_deg, ahead.lon_deg, st.alt_m - 30.0)}, separation_s=5.0, speedup=5.0,
                   cruise_m_s={"uav1": perf.tas_m_s}, min_airspeed_m_s={"uav1": pacing_floor_m_s("c172p")},
                   max_airspeed_m_s={"uav1": pacing_top_m_s("c172p")}, performance={"uav1": perf},
                   on_log=lambda level, text, _t: logs.append((level, text)))
    ex.missions["uav1"] = dispatcher.upload_and_verify("uav1", mission)
    dispatcher.start_all(["uav1"])
    ex.set_clock_zero("uav1", dispatcher.state("uav1").vehicle_time_s)
    return ex, mission, logs


def test_a_hold_for_a_task_the_vehicle_is_past_is_released(fresh_dispatcher: Dispatcher) -> None:
    """A hold is for one task. uav1 is held for a classify (its hold came late, as on a link read 40 s behind: seed 17
    of the generator, a c172p put in GUIDED two items past its held verify, looped there 180 s and attacked 255 s late);
    its current item is an attack it is early for: the stale hold is released, and a hold, if any, is the attack's."""
    cruise_s = 1200.0 / leg_performance("c172p").tas_m_s  # flown at cruise (no detour), the attack's window 100 s on
    ex, mission, logs = _attack_ahead(fresh_dispatcher, 1200.0, cruise_s, (cruise_s + 100.0, cruise_s + 120.0, cruise_s + 140.0))
    for _ in range(100):
        fresh_dispatcher.poll(0.05)
        if fresh_dispatcher.state("uav1").current_seq == 1:
            break
    assert mission.roles[fresh_dispatcher.state("uav1").current_seq].kind is RoleKind.TASK
    ex.tracks["uav1"].holding = Hold("uav1", "t1", Task.CLASSIFY, 0.0, None, "a hold read late")
    ex.pacer.look("uav1")
    assert [h.task for h in ex.holds] == [Task.CLASSIFY] and "item changed" in " ".join(t for _, t in logs), logs
    assert ex.tracks["uav1"].holding is None or ex.tracks["uav1"].holding.task is Task.ATTACK


def test_an_attacker_on_its_termination_is_not_commanded(fresh_dispatcher: Dispatcher) -> None:
    """uav1, paced below cruise, passes its attack: its current item is the flight termination, where an autopilot
    takes no more commands (ArduPilot and `avops vehicle` deny them). The executive, looking at it before it has
    read the expended event (a loaded machine reads late), sends no airspeed back to cruise and logs no refusal
    (11 of 60 generated runs logged one)."""
    ex, mission, logs = _attack_ahead(fresh_dispatcher, 800.0, 20.0)
    assert mission.roles[-1].kind is RoleKind.TERMINATE
    for _ in range(600):  # the dispatcher reads on; the executive hears nothing of it (30 s at most)
        fresh_dispatcher.poll(0.05)
        if fresh_dispatcher.finished("uav1"):
            break
    assert fresh_dispatcher.state("uav1").current_seq == len(mission.roles) - 1 and fresh_dispatcher.finished("uav1")
    ex.tracks["uav1"].commanded_airspeed_m_s = 0.8 * leg_performance("c172p").tas_m_s  # as paced on its way
    ex.pacer.look("uav1")
    assert not [text for level, text in logs if level == "error"], logs


def test_no_airspeed_is_commanded_in_the_last_seconds_to_an_item(real_time_dispatcher: Dispatcher) -> None:
    """uav1, late for its attack 450 m ahead, is asked for its top airspeed while the attack is more than LAST_PACE_S
    away; inside that, back at cruise as far as pacing knows, it is asked for nothing: a speed change there no longer
    moves the arrival and reaches an autopilot past the item (an expended one denied a c172p its 61.7 m/s 47 m out)."""
    d = real_time_dispatcher
    ex, mission, logs = _attack_ahead(d, 450.0, 1.0)  # planned 1 s after the start: late from the first look on
    seq = _task_seq(mission, "t1", Task.ATTACK)
    item = mission.items[seq]
    tas = leg_performance("c172p").tas_m_s
    top = pacing_top_m_s("c172p")

    def seconds_out() -> float:  # to the acceptance circle, at the fastest it may fly
        st = d.state("uav1")
        if st.current_seq != seq or math.isnan(st.lat_deg):
            return math.nan
        return (inverse_deg(st.lat_deg, st.lon_deg, item.x * 1e-7, item.y * 1e-7).distance_m - 50.0) / top

    looked = []
    for _ in range(400):  # 20 s of wall at most; the attack is 8 s of flight away
        d.poll(0.05)
        out = seconds_out()
        if not looked and LAST_PACE_S + 1.5 < out:
            ex.pacer.look("uav1")
            looked.append(ex.tracks["uav1"].commanded_airspeed_m_s)
            ex.tracks["uav1"].commanded_airspeed_m_s = None  # as if back at cruise: a look would ask for the top again
        elif looked and 0.5 < out < LAST_PACE_S - 0.5:
            ex.pacer.look("uav1")
            looked.append(ex.tracks["uav1"].commanded_airspeed_m_s)
            break
    assert looked == [pytest.approx(top), None], (looked, logs)
    assert top > tas + 1.0 and not [text for level, text in logs if level == "error"], logs
