"""Pins the pictures of a run as the matplotlib Figures logs.plot draws (lanes, markers, legend entries), not only
their files: a hand-made run with a loss, a replan, a hold, an expended attacker and a vehicle in the sink, and the demo's."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from logs.events import run_events
from logs.plot import events_of, gantt_figure, map_figure, plot_run, profile_figure
from logs.reader import load_run
from logs.report import build_report
from mission.scenario import load_scenario
from run_fixture import EXPENDED_S, HOLD_S, LOST_S, SINK, TARGET, record_run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory):
    return load_run(record_run(tmp_path_factory.mktemp("plots") / "tiny.mcap"))


def _by_gid(fig) -> dict[str, list]:
    out: dict[str, list] = {}
    for artist in fig.findobj():
        gid = artist.get_gid() if hasattr(artist, "get_gid") else None
        if gid:
            out.setdefault(gid, []).append(artist)
    return out


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_events_say_loss_expenditure_hold_replan_and_sink(run) -> None:
    events = events_of(run)
    assert events.lost_s == {"c": LOST_S} and events.expended_s == {"b": EXPENDED_S}
    assert [(h.vehicle, h.start_s, h.end_s) for h in events.holds] == [("a", *HOLD_S)]
    assert [(r.revision, r.time_s, r.reason) for r in events.replans] == [(1, 61.0, "c lost (scenario event)")]
    assert events.sink == SINK and run_events(run).sink is None  # the sink comes from the scenario attachment


def test_map_is_in_km_from_the_target_with_sink_loss_hold_and_each_revision_apart(run) -> None:
    events = events_of(run)
    fig, extent = map_figure(run, build_report(run), events)
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("km east of t1") and ax.get_ylabel() == "km north of t1"
    found = _by_gid(fig)
    (target,) = found["target:t1"]
    assert (target.get_xdata()[0], target.get_ydata()[0]) == (0.0, 0.0) and target.get_marker() == "X"
    # above every task marker drawn on the same spot
    assert all(target.get_zorder() > m.get_zorder() for g, ms in found.items() if g.startswith("task:") for m in ms)
    (sink,) = found["sink"]
    assert sink.get_ydata()[0] == pytest.approx((SINK[0] - TARGET[0]) * np.pi / 180 * 6371.0088, rel=1e-6)
    (lost,) = found["lost:c"]
    track = run.tracks["c"]
    assert lost.get_marker() == "x"
    flown_c = found["flown:c"][0]
    assert (flown_c.get_xdata()[-1], flown_c.get_ydata()[-1]) == pytest.approx((lost.get_xdata()[0], lost.get_ydata()[0]), abs=1e-9)
    assert len(found["hold:a"]) == 1
    # each plan revision's route in its own line style: r0 dashed, r1 dotted
    assert found["plan:r0:a"][0].get_linestyle() == "--" and found["plan:r1:a"][0].get_linestyle() == ":"
    # the planned route is the track /routes records (the model's path, here bowed), point for point, not a straight line
    for revision, collection in enumerate(run.routes):
        for feature in collection["features"]:
            name = feature["properties"].get("vehicle")
            if name is None:
                continue
            lon, lat = np.asarray(feature["geometry"]["coordinates"]).T
            line = found[f"plan:r{revision}:{name}"][0]
            assert len(lon) == 12 and np.allclose(line.get_xdata(), (lon - TARGET[1]) * np.pi / 180 * 6371.0088 * np.cos(np.radians(TARGET[0])), rtol=1e-9, atol=1e-9)
            assert np.allclose(line.get_ydata(), (lat - TARGET[0]) * np.pi / 180 * 6371.0088, rtol=1e-9, atol=1e-9)
    assert "plan:r1:c" not in found  # the lost vehicle has no route in r1
    # the expended attacker's flown line stops at its expenditure
    b = found["flown:b"][0]
    assert len(b.get_xdata()) == int(EXPENDED_S) + 1
    legend = _legend(ax)
    assert {"a", "b", "c", "flown", "plan r0", "plan r1", "classify", "attack", "verify", "target", "sink", "lost", "hold"} <= set(legend)
    assert all(extent.covers(lat, lon) for lat, lon in zip(track.lat_deg, track.lon_deg))
    # the figure takes the (tall) map's shape: the map and its legend fill the width, no white bands beside them
    legend_box = ax.get_legend().get_window_extent().transformed(fig.transFigure.inverted())
    assert fig.get_size_inches()[0] < fig.get_size_inches()[1] and ax.get_position().x0 < 0.15 and 0.9 < legend_box.x1 <= 1.0
    plt.close(fig)


def test_gantt_has_a_lane_per_vehicle_with_holds_loiter_tasks_arrows_loss_and_replan(run) -> None:
    events = events_of(run)
    fig = gantt_figure(run, build_report(run), events)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b", "c"]
    found = _by_gid(fig)
    (hold,) = found["lane:a:hold"]
    assert (hold.get_x(), hold.get_x() + hold.get_width(), hold.get_y() + hold.get_height() / 2) == pytest.approx((*HOLD_S, 0.0))
    (loiter,) = found["lane:a:loiter"]
    assert 205.0 < loiter.get_x() <= 260.0 and loiter.get_x() + loiter.get_width() == pytest.approx(300.0)
    (transit_b,) = found["lane:b:transit"]
    assert transit_b.get_x() + transit_b.get_width() == pytest.approx(EXPENDED_S) and "lane:b:loiter" not in found
    (transit_c,) = found["lane:c:transit"]
    assert transit_c.get_x() + transit_c.get_width() == pytest.approx(LOST_S)
    markers = {g: m[0] for g, m in found.items() if g.startswith("task:")}
    assert {g: (m.get_marker(), m.get_xdata()[0], m.get_ydata()[0]) for g, m in markers.items()} == {
        "task:t1:classify": ("o", 101.0, 0), "task:t1:attack": ("^", EXPENDED_S, 1), "task:t1:verify": ("s", 205.0, 0)}
    # precedence between vehicles: classify (a) -> attack (b) -> verify (a)
    assert {"arrow:t1:classify>attack", "arrow:t1:attack>verify"} <= set(found)
    assert found["lost:c"][0].get_xdata()[0] == LOST_S and found["replan:r1"][0].get_xdata()[0] == 61.0
    assert ax.get_xlim()[0] <= 0.0 and ax.get_xlim()[1] >= 300.0  # no clipped bar
    assert {"transit (vehicle colour)", "hold", "sink loiter", "classify", "attack", "verify", "precedence (between vehicles)",
            "vehicle lost", "replan"} <= set(_legend(ax))
    plt.close(fig)


def test_profile_says_amsl_and_stops_a_line_where_its_vehicle_ended(run) -> None:
    """Altitude AMSL; each line ends where its vehicle was expended or lost (no drop to the terminated vehicle's 0 m/s)."""
    fig = profile_figure(run, events_of(run))
    alt, speed = fig.axes
    assert "AMSL" in alt.get_ylabel()
    found = _by_gid(fig)
    assert max(found["alt:b"][0].get_xdata()) == EXPENDED_S and max(found["alt:c"][0].get_xdata()) == LOST_S
    # the airspeed stops at the last one flown, not on the terminated vehicle's 0 at its expenditure
    speed_b = found["speed:b"][0]
    assert max(found["alt:a"][0].get_xdata()) == 300.0 and max(speed_b.get_xdata()) == EXPENDED_S - 1.0 and min(speed_b.get_ydata()) == 30.0
    assert _legend(alt) == ["a", "b", "c"]
    plt.close(fig)


def test_plot_run_writes_the_three_pictures(run, tmp_path: Path) -> None:
    plots = plot_run(run, tmp_path)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in plots.paths)


@pytest.mark.slow
def test_the_demos_pictures_show_its_vehicles_tasks_routes_and_ends(demo_mcap: Path) -> None:
    """The Figures of a real run, the demo's (README's pictures): a lane per vehicle, each done task where the log's /tasks
    says, an arrow wherever a target's next task falls to another vehicle, the attackers' lanes and lines ending when
    their state first says terminated, the sink vehicles' loiter, each route as /routes records it, the legends."""
    from logs.reader import open_log

    run = load_run(demo_mcap)
    scen = load_scenario(ROOT / "examples" / "demo.toml")
    names = sorted(v.name for v in scen.vehicles)
    done = {(m.data["target"], m.data["task"]): (m.data["vehicle"], m.data["executed_s"])
            for m in open_log(demo_mcap).messages() if m.topic == "/tasks" and m.data["event"] == "done"}
    assert done  # a loaded machine may leave a task undone (exit 1): the pictures show what was done
    terminated = {name: next(s["time_s"] for s in run.states[name] if s.get("terminated")) for name in names
                  if any(s.get("terminated") for s in run.states[name])}
    attackers = {vehicle for (_, task), (vehicle, _) in done.items() if task == "attack"}
    assert set(terminated) == attackers
    report, events = build_report(run), events_of(run)

    fig = gantt_figure(run, report, events)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    found = _by_gid(fig)
    markers = {g: (m[0].get_marker(), m[0].get_xdata()[0], m[0].get_ydata()[0]) for g, m in found.items() if g.startswith("task:")}
    shape = {"classify": "o", "attack": "^", "verify": "s"}
    assert markers == {f"task:{t}:{k}": (shape[k], time_s, names.index(v)) for (t, k), (v, time_s) in done.items()}
    chains = {t.name: [k for k in ("classify", "attack", "verify") if (t.name, k) in done] for t in scen.targets}
    arrows = {g for g in found if g.startswith("arrow:")}
    assert arrows == {f"arrow:{t}:{a}>{b}" for t, chain in chains.items() for a, b in zip(chain, chain[1:]) if done[t, a][0] != done[t, b][0]}
    assert arrows  # the demo hands each target from vehicle to vehicle
    for name in names:
        (transit,) = found[f"lane:{name}:transit"]
        if name in attackers:
            assert transit.get_x() + transit.get_width() == pytest.approx(terminated[name], abs=1e-9) and f"lane:{name}:loiter" not in found
        else:  # to the sink: its loiter there until the last fix
            (loiter,) = found[f"lane:{name}:loiter"]
            assert loiter.get_x() + loiter.get_width() == pytest.approx(run.tracks[name].time_s[-1], abs=1e-9)
    assert not [g for g in found if g.startswith(("lost:", "replan:"))]
    plt.close(fig)

    fig, _ = map_figure(run, report, events)
    found = _by_gid(fig)
    assert {g for g in found if g.startswith("target:")} == {f"target:{t.name}" for t in scen.targets} and "sink" in found
    routes = {f["properties"]["vehicle"]: f for f in run.routes[0]["features"] if f["properties"].get("vehicle")}
    assert {g for g in found if g.startswith("plan:")} == {f"plan:r0:{name}" for name in routes}
    first = min(scen.targets, key=lambda t: t.name).position
    for name, feature in routes.items():
        lon, lat = np.asarray(feature["geometry"]["coordinates"]).T
        line = found[f"plan:r0:{name}"][0]
        assert np.allclose(line.get_ydata(), (lat - first.lat_deg) * np.pi / 180 * 6371.0088, rtol=1e-9, atol=1e-9)
    layout_colors = json.loads((ROOT / "examples" / "foxglove-layout.json").read_text())["configById"]["map!fleet"]["topicColors"]
    for name in names:  # the colours of the Foxglove layout's fixes and routes
        assert found[f"flown:{name}"][0].get_color() == layout_colors[f"/vehicles/{name}/fix"]
    flown_s = {name: [t for t in run.tracks[name].time_s if t <= terminated[name]] for name in attackers}
    for name in attackers:  # the flown line stops at the expenditure
        assert len(found[f"flown:{name}"][0].get_xdata()) == len(flown_s[name]) < len(run.tracks[name].time_s)
    legend = _legend(fig.axes[0])
    assert legend == [*names, "flown", "plan r0", "classify", "attack", "verify", "target", "sink", *(["hold"] if events.holds else [])]
    plt.close(fig)

    fig = profile_figure(run, events)
    found = _by_gid(fig)
    for name in attackers:
        assert max(found[f"alt:{name}"][0].get_xdata()) == flown_s[name][-1] and min(found[f"speed:{name}"][0].get_ydata()) > 0.0
    assert _legend(fig.axes[0]) == names and _legend(fig.axes[1]) == names
    plt.close(fig)
