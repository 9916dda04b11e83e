"""A Foxglove layout for a run's MCAP (or the live view): a Map of every vehicle's fix and the planned routes in the
vehicles' colours (those of the PNGs and the HTML report), altitude and airspeed plots, the log and the task events."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from logs import topics


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    return {"title": title, "paths": [{"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}
                                      for value, label in paths],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating", "isSynced": True,
            "xAxisVal": "timestamp"}


def foxglove_layout(vehicles: Sequence[str], center: tuple[float, float] | None = None) -> dict[str, Any]:
    """The layout (Foxglove's JSON: configById, layout, ...) of a run of `vehicles`; `center` (lat, lon) starts the map there."""
    names = sorted(vehicles)
    colors = topics.vehicle_colors(names)
    map_config: dict[str, Any] = {
        "layer": "map", "disabledTopics": [], "zoomLevel": 13, "foxglovePanelTitle": "fleet: fixes and planned routes",
        "topicColors": {**{topics.fix_topic(n): colors[n] for n in names}, topics.ROUTES: "#444444"},
    }
    if center is not None:
        map_config["center"] = {"lat": center[0], "lon": center[1]}
    config = {
        "map!fleet": map_config,
        "Plot!altitude": _plot("altitude AMSL, m", [(f"{topics.fix_topic(n)}.altitude", n) for n in names]),
        "Plot!airspeed": _plot("airspeed, m/s", [(f"{topics.state_topic(n)}.airspeed_m_s", n) for n in names]),
        "RosOut!log": {"topicToRender": topics.LOG, "searchTerms": [], "minLogLevel": 1, "nameFilter": {}, "foxglovePanelTitle": "log"},
        "RawMessages!tasks": {"topicPath": topics.TASKS, "diffEnabled": False, "fontSize": 12, "foxglovePanelTitle": "task events"},
    }
    layout = {
        "direction": "row", "splitPercentage": 55, "first": "map!fleet",
        "second": {"direction": "column", "splitPercentage": 50,
                   "first": {"direction": "column", "first": "Plot!altitude", "second": "Plot!airspeed", "splitPercentage": 50},
                   "second": {"direction": "row", "first": "RosOut!log", "second": "RawMessages!tasks", "splitPercentage": 50}},
    }
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1}, "layout": layout}


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout names (map colours and follow topic, plot paths, log and raw-message topics)."""
    named: set[str] = set()
    for config in layout.get("configById", {}).values():
        named.update(config.get("topicColors", {}))
        named.update(t for t in [config.get("followTopic"), config.get("topicToRender"), config.get("topicPath")] if t)
        named.update(p["value"].split(".", 1)[0] for p in config.get("paths", []))
    return {t.split(".", 1)[0] for t in named}


def layout_json(vehicles: Sequence[str], center: tuple[float, float] | None = None) -> str:
    """The layout as the JSON text of examples/foxglove-layout.json."""
    return json.dumps(foxglove_layout(vehicles, center), indent=2) + "\n"
