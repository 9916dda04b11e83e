"""Interop: MAVSDK (the `mavsdk` 4.x native binding, no mavsdk_server) uploads, downloads, starts and follows a mission.

MAVSDK 4.x is a ctypes binding to the C++ library bundled in its wheel (`mavsdk/lib/libcmavsdk.so`),
so it needs neither a network nor a separately started mavsdk_server. For an ArduPilot autopilot
(which HEARTBEAT's MAV_AUTOPILOT_ARDUPILOTMEGA tells it) the MissionRaw plugin is the one to use:
the item list includes ArduPilot's item 0 (home), as the autopilot stores it.
"""

from __future__ import annotations

import time

import mavlink_client as mc
from dynamics.geodesy import direct_deg

mavlink = mc.mavlink


def test_mavsdk_uploads_downloads_starts_and_follows_to_the_end() -> None:
    """MAVSDK MissionRaw: upload 4 waypoints (+ home), download them equal, start, progress to current == total,
    flight modes MISSION then RETURN_TO_LAUNCH (ArduPlane's end of mission), position telemetry on the way."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    vehicle = mc.start_vehicle(alt=1000.0, heading=90.0, speedup=40.0)
    sdk = None
    try:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        assert sdk.add_any_connection(f"tcpout://127.0.0.1:{vehicle.port}") == 0  # ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None
        mission = MissionRaw(system)
        telemetry = Telemetry(system)
        # MAVSDK insists on exactly one item flagged current; ArduPilot's home item carries it
        items = [MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                             470000000, 80000000, 1000.0, 0)]
        lat, lon = 47.0, 8.0
        for seq in range(1, 5):
            lat, lon, _ = direct_deg(lat, lon, 90.0 * seq, 2000.0)
            items.append(MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                     0, 40.0, 0, 0, round(lat * 1e7), round(lon * 1e7), 20.0, 0))
        mission.upload_mission(items)  # raises MissionRawError unless SUCCESS
        back = mission.download_mission()
        key = lambda it: (it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,  # noqa: E731
                          it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
        assert [key(it) for it in back] == [key(it) for it in items]

        progress: list[tuple[int, int]] = []
        mission.subscribe_mission_progress(lambda p, _ud: progress.append((p.current, p.total)))
        mission.start_mission()
        modes = set()
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (progress and progress[-1][0] == progress[-1][1] > 0):
            modes.add(telemetry.flight_mode())
            time.sleep(0.2)
        assert progress and progress[-1] == (5, 5)
        currents = [c for c, _ in progress]
        assert currents == sorted(currents) and {1, 2, 3, 4} <= set(currents)
        time.sleep(0.5)
        modes.add(telemetry.flight_mode())
        assert FlightMode.MISSION in modes and FlightMode.RETURN_TO_LAUNCH in modes
        pos = telemetry.position()
        # on its way up from the mission's 1020 m to the RTL altitude, home + 100 m
        assert 1005.0 < pos.absolute_altitude_m < 1110.0 and abs(pos.latitude_deg - 47.0) < 0.05
    finally:
        if sdk is not None:
            sdk.destroy()
        vehicle.stop()
