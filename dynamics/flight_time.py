"""Flight-time tables (FORMULATION.md): legs timed by a Dubins-in-wind model or by JSBSim flights, as triangles.

A facade: the parts, each importing only those before it, are `dynamics.legs` (a leg, its path, the model's
time), `dynamics.simulation` (a leg flown in JSBSim), `dynamics.calibration` (a leg's performance: the registry's
figures and the turn-entry lag fitted to flights, its cache file), `dynamics.triangles` (the fuzzy times) and
`dynamics.table` (the table's entries, legs timed by a method, the table).

Usage::

    from dynamics.flight_time import (Environment, Method, TargetSite, TaskHeights, VehicleStart,
                                      build_table)
    from dynamics.geodesy import GeoPoint

    vehicles = [VehicleStart("uav1", "c172p", GeoPoint(47.0, 7.95, 600.0), heading_deg=90.0)]
    targets = [TargetSite("t1", GeoPoint(47.0, 8.0, 400.0))]
    table = build_table(vehicles, targets, environment=Environment(wind_speed_m_s=4.0, wind_from_deg=270.0),
                        method=Method.MODEL, samples=8, seed=1)      # planner.Problem; .to_table(): JSON

The same call serves replanning: pass the surviving vehicles' *current* states (position,
altitude, heading, remaining endurance, their original `altitude_slot`) and the targets that still
have tasks; the table's time 0 is then "now".

A leg (`Leg`) starts at node i, in steady level flight at the node's altitude with a given
heading (nose), and ends when task k is done at target j:

- classify / verify: the aircraft passes over j (crosses the line through j perpendicular to its
  final straight) at the task altitude, `target alt + agl + (slot - 1) * altitude_step_m`;
- attack: the same pass at the attack altitude (terminal);
- turnaround `[j][j]` (attack right after classifying j): the start is over j at the classify
  altitude with the heading of arrival there, and the aircraft loops back by a teardrop.

Both methods fly the same plan (`plan_leg`): the minimum-time turn-then-straight Dubins path to
the point in the steady wind (`dynamics.dubins.path_to_point_in_wind`) at the aircraft's
characterised true airspeed and turn radius. When that path is too short for the altitude change
at the guidance's climb/sink rate (descending to an attack height, typically), the aircraft passes
over j off height and comes back by a teardrop whose outbound straight is stretched to the need;
a turnaround is such a teardrop from the start (outbound at least two turn radii). The time
grows continuously with the height to lose beyond that point, never by whole loops.

- `Method.MODEL` evaluates that plan: the characterised turn (turn rate at the bank limit, plus a
  turn-entry lag fitted to JSBSim flights, `turn_entry_lag_s`) and climb/sink rates; no JSBSim.
- `Method.SIMULATE` flies it in JSBSim with `dynamics.guidance.Pilot`: an 800 m approach to the
  node on the arrival heading (so the leg starts in settled flight, not from a trim), the turns
  by bank-limited heading hold, the straights by the leg-following vector field, ending at the
  interpolated crossing time. Legs run in a process pool.

Triangles (l, m, u) - see README, "Flight times": the spread covers the possible arrival headings
at node i and seeded draws of the wind (speed and direction around the forecast) and of
turbulence: m is the median over arrival headings of the time in the forecast wind; l and u are
the lowest and highest, over arrival headings, of a normal 99% prediction interval fitted to the
wind/turbulence samples (Student t, so small N widens it), widened by the method's relative
margin (the model's measured error against JSBSim and the turbulence it cannot fly).
"""

from __future__ import annotations

from dynamics.calibration import (CALIBRATION_PATH, calibration_legs, characterise_turn_entry, leg_performance,
                                  registry_performance, turn_entry_lag_s, write_calibration)
from dynamics.legs import Leg, LegTime, model_leg_time, plan_leg, random_legs
from dynamics.simulation import APPROACH_M, simulate_leg_time
from dynamics.table import (MODEL_MARGIN, SIMULATE_MARGIN, TABLE_SOURCE, TURBULENCE_MARGIN, UNLIMITED_ENDURANCE_S,
                            Environment, Method, RouteKey, RouteStop, TableEntry, TargetSite, VehicleStart, build_table,
                            leg_times, route_entries, table_entries, with_route_entries)
from dynamics.task_geometry import Task, TaskHeights
from dynamics.triangles import PREDICTION_COVERAGE, student_t_quantile, triangle

__all__ = [
    "APPROACH_M", "CALIBRATION_PATH", "MODEL_MARGIN", "PREDICTION_COVERAGE", "SIMULATE_MARGIN", "TABLE_SOURCE",
    "TURBULENCE_MARGIN",
    "UNLIMITED_ENDURANCE_S", "Environment", "Leg", "LegTime", "Method", "RouteKey", "RouteStop", "TableEntry",
    "TargetSite", "Task", "TaskHeights", "VehicleStart", "build_table", "calibration_legs", "characterise_turn_entry",
    "leg_performance", "leg_times", "model_leg_time", "plan_leg", "random_legs", "registry_performance",
    "route_entries", "simulate_leg_time", "student_t_quantile", "table_entries", "triangle", "turn_entry_lag_s",
    "with_route_entries", "write_calibration",
]
