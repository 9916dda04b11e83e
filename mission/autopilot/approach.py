"""The simulated autopilot's waypoint approach: a bank-limited turn the way dynamics' model turns, then the leg."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from dynamics.errors import DynamicsError
from dynamics.flight_time import leg_performance
from dynamics.geodesy import GeoPoint, flat_bearing_deg, flat_distance_m
from dynamics.in_flight import approach_turn
from dynamics.task_geometry import LegPerformance, paced_bank_deg
from mission import link
from mission.autopilot.navigator import Nav, Phase
from mission.autopilot.protocol import NAV_COMMANDS

if TYPE_CHECKING:
    from mission.autopilot.loop import SimVehicle

TURN_DONE_DEG = 5.0  # waypoint approach: the turn ends when the track is this close to the bearing
TURN_REDECIDE_DEG = 60.0  # an approach turn this much past the model's angle is decided again
# an approach turn is decided again when the airspeed asked for moves this fraction away from the one it was
# decided at: a waypoint reached at a paced-up speed is turned from at cruise a moment later (a T-6 that
# decided at 108 m/s, where the next point lay inside its circle, flew 310 deg the long way at 90 m/s)
TURN_REDECIDE_AIRSPEED_FRACTION = 0.05
# degrees of bank past the aircraft's limit an approach turn may use to meet a point that has slid inside its turn
# circle (see Approach._approach_bank_deg)
BANK_RESERVE_DEG = 8.0
FASTER_FRACTION = 1.03  # ... while it flies this many times the airspeed asked for, or more
TURN_PHASE_MAX_S = 120.0  # ... or after this long (a point inside the turn circle)


def approach_performance(aircraft: str, turbulence: str, cruise_m_s: float, g_tan_bank_m_s2: float) -> LegPerformance:
    """The turn the model plans with for `aircraft` in `turbulence` (its characterised LegPerformance), or, for a
    model the registry has not characterised, the ideal bank-limited turn at `cruise_m_s`."""
    try:
        return leg_performance(aircraft, turbulence)
    except DynamicsError:
        return LegPerformance(aircraft, cruise_m_s, math.degrees(g_tan_bank_m_s2 / cruise_m_s), 0.0, 1.0, 1.0, 0.0)


class Approach:
    """SimVehicle's waypoint approach and loiter exit (a mixin of SimVehicle)."""

    def _turn_toward(self: SimVehicle, nav: Nav) -> None:
        """Waypoint approach: a bank-limited turn toward the point, then the straight line to it.

        The turn goes the way the model's minimum-time path goes (`dynamics.in_flight.approach_turn`,
        in the forecast wind): dynamics' flight times assume that path, so the legs flown here take the
        plan's times. Turning the short way instead would meet a point inside its turn circle, never
        pointed at. Should gusts or pacing widen the turn so that the point is not met after the model's
        angle and TURN_REDECIDE_DEG more, or the airspeed asked for change (a turn's radius goes as its square),
        the way is decided again from where the aircraft is.
        """
        assert nav.target is not None
        s = self._status
        lat, lon, alt = nav.target
        brg = flat_bearing_deg(s.lat_deg, s.lon_deg, lat, lon)
        err = (brg - s.track_deg + 180.0) % 360.0 - 180.0
        if nav.turn_sign is not None:
            nav.turn_left_deg -= abs((s.heading_deg - nav.last_heading_deg + 180.0) % 360.0 - 180.0)
            nav.last_heading_deg = s.heading_deg
        speed_moved = abs(self.target_airspeed_m_s - nav.turn_airspeed_m_s) > TURN_REDECIDE_AIRSPEED_FRACTION * nav.turn_airspeed_m_s
        if nav.turn_sign is None or nav.turn_left_deg < 0.0 or speed_moved:
            nav.turn_airspeed_m_s = self.target_airspeed_m_s
            perf = self._approach_perf.paced(self.target_airspeed_m_s)
            nav.turn_sign, angle = approach_turn(s.lat_deg, s.lon_deg, s.heading_deg, GeoPoint(lat, lon), perf,
                                                 self.config.wind_speed_m_s, self.config.wind_from_deg)
            nav.turn_left_deg, nav.last_heading_deg = angle + TURN_REDECIDE_DEG, s.heading_deg
        if nav.turn_sign == 0 or abs(err) <= TURN_DONE_DEG or self.sim_time_s - nav.phase_start_s > TURN_PHASE_MAX_S:
            nav.phase = Phase.LEG
            self.pilot.fly_leg(None, GeoPoint(lat, lon, alt), alt_m=alt, airspeed_m_s=self.target_airspeed_m_s)
            return
        crab = (s.heading_deg - s.track_deg + 180.0) % 360.0 - 180.0  # the nose is this far off the track (wind)
        if err * nav.turn_sign > 0.0:
            self.pilot.fly_heading((brg + crab) % 360.0, alt_m=alt, airspeed_m_s=self.target_airspeed_m_s,
                                   bank_limit_deg=self._approach_bank_deg(lat, lon, err))
        else:
            # the long way round: keep the bank on until the point comes round to that side
            self.pilot.fly_heading((s.track_deg + crab + 120.0 * nav.turn_sign) % 360.0, alt_m=alt,
                                   airspeed_m_s=self.target_airspeed_m_s, bank_limit_deg=self._paced_bank_deg())

    def _paced_bank_deg(self: SimVehicle) -> float:
        """The bank that flies the model's cruise turn radius at the airspeed asked for, or at the airspeed flown
        while that is higher (slowing down): the spec's bank limit at cruise and above, less when paced slower
        (`LegPerformance.paced`: pacing changes how fast the path is flown, not the path)."""
        perf, s = self._approach_perf, self._status
        flown = s.tas_m_s if math.isfinite(s.tas_m_s) else 0.0
        return paced_bank_deg(self.pilot.spec.bank_limit_deg, max(self.target_airspeed_m_s * perf.airspeed_ratio, flown),
                              perf.tas_m_s)

    def _approach_bank_deg(self: SimVehicle, lat_deg: float, lon_deg: float, off_track_deg: float) -> float:
        """The bank an approach turn may use: the paced bank (`_paced_bank_deg`), or up to BANK_RESERVE_DEG more than
        the spec's (within the load factor the airspeed allows over the minimum's) while the aircraft is still faster
        than asked and the point lies
        inside the turn circle the spec's bank flies at that speed. The way was decided at the airspeed asked for
        (as the model plans), but an aircraft slows down slower than it turns: a T-6 paced up to 99 m/s for its
        verify and slowed to cruise for the next, 130° round a turn that met it with nothing to spare at 90 m/s,
        passed it 150 m off and looped twice (+131 s)."""
        spec = self.pilot.spec
        s = self._status
        sine = abs(math.sin(math.radians(off_track_deg)))
        if sine < 1e-6 or not (math.isfinite(s.tas_m_s) and s.tas_m_s > FASTER_FRACTION * self.target_airspeed_m_s):
            return self._paced_bank_deg()  # at the airspeed asked for, the turn is the one the way was decided on
        perf = self._approach_perf
        radius_m = perf.at_airspeed(s.tas_m_s / perf.airspeed_ratio).turn_radius_m  # the model's, at the speed flown
        if flat_distance_m(s.lat_deg, s.lon_deg, lat_deg, lon_deg) >= 2.0 * radius_m * sine:
            return self._paced_bank_deg()  # on or outside that circle: the bank limit meets the point
        floor = spec.min_airspeed_m_s
        ratio = (floor / s.tas_m_s) ** 2 if s.tas_m_s > floor else 1.0
        return max(spec.bank_limit_deg, min(spec.bank_limit_deg + BANK_RESERVE_DEG, math.degrees(math.acos(ratio))))

    def _heading_to_next_ok(self: SimVehicle) -> bool:
        """True when the ground track points at the next NAV item (ArduPlane's loiter exit, param4 = 1)."""
        s = self._status
        for seq in range(self.mission.current_seq + 1, self.mission.count):
            item = self.mission.items[seq]
            if item.command in NAV_COMMANDS and item.command != link.MavCmd.NAV_RETURN_TO_LAUNCH:
                lat, lon, _ = self._item_position(item)
                if flat_distance_m(s.lat_deg, s.lon_deg, lat, lon) < 1.0:
                    return True
                brg = flat_bearing_deg(s.lat_deg, s.lon_deg, lat, lon)
                return abs((brg - s.track_deg + 180.0) % 360.0 - 180.0) <= 10.0
        return True

