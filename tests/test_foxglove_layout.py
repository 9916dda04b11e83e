"""Pins examples/foxglove-layout.json: what `avops logs layout` writes for the demo, every topic it names present in a
demo run's MCAP, the routes styled in the vehicles' colours (those of the PNGs and the layout's fixes)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from logs import topics
from logs.layout import foxglove_layout, layout_json, layout_topics
from logs.reader import load_run, open_log
from mission.cli import main
from mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "foxglove-layout.json"


def test_the_example_is_the_demos_layout() -> None:
    scen = load_scenario(ROOT / "examples" / "demo.toml")
    first = min(scen.targets, key=lambda t: t.name)
    assert EXAMPLE.read_text() == layout_json([v.name for v in scen.vehicles], (first.position.lat_deg, first.position.lon_deg))
    layout = json.loads(EXAMPLE.read_text())
    kinds = {panel.split("!")[0] for panel in layout["configById"]}
    assert kinds == {"map", "Plot", "RosOut", "RawMessages"}
    assert layout_topics(foxglove_layout(["a"])) == {"/vehicles/a/fix", "/vehicles/a/state", "/routes", "/log", "/tasks"}


@pytest.mark.slow
def test_every_topic_of_the_layout_is_in_a_demo_run(demo_mcap: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = demo_mcap
    channels = {c.topic for c in open_log(out).info().channels}
    layout = json.loads(EXAMPLE.read_text())
    assert layout_topics(layout) - channels == set()
    with pytest.raises(SystemExit) as info:
        main(["logs", "layout", str(out), "--out", str(tmp_path / "layout.json")])
    assert info.value.code == 0 and (tmp_path / "layout.json").read_text() == EXAMPLE.read_text()
    # the planned routes in each vehicle's colour, the colour of its fix on the map and of its lines in the PNGs
    run = load_run(out)
    fix_colors = layout["configById"]["map!fleet"]["topicColors"]
    for feature in run.routes[0]["features"]:
        vehicle = feature["properties"].get("vehicle")
        if vehicle is not None:
            assert feature["properties"]["style"]["color"] == fix_colors[topics.fix_topic(vehicle)] == topics.vehicle_colors(run.vehicles)[vehicle]
            # the model's path (its turns sampled every 2 s), not straight lines from target to target
            assert len(feature["geometry"]["coordinates"]) > 10, feature
