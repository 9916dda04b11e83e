"""`avops vehicle`: run one simulated MAVLink 2 vehicle (JSBSim aircraft, ArduPlane-like autopilot)."""

from __future__ import annotations

import json
import logging
import signal
import sys

import typer

from dynamics.fdm import Turbulence
from mission.cliapp import app

log = logging.getLogger(__name__)


@app.command("vehicle")
def vehicle_command(
    lat_deg: float = typer.Option(..., "--lat-deg", help="Start latitude, degrees."),
    lon_deg: float = typer.Option(..., "--lon-deg", help="Start longitude, degrees."),
    alt_m: float = typer.Option(..., "--alt-m", help="Start altitude AMSL, metres (the vehicle starts airborne); also home."),
    heading_deg: float = typer.Option(..., "--heading-deg", help="Start true heading, degrees."),
    aircraft: str = typer.Option("c172p", "--aircraft", help="Aircraft name (dynamics' registry)."),
    airspeed_m_s: float = typer.Option(None, "--airspeed-m-s", help="Start and cruise true airspeed, m/s (default: the aircraft's cruise)."),
    sysid: int = typer.Option(1, "--sysid", help="MAVLink system id."),
    listen: str = typer.Option(None, "--listen", help="Listen here: tcp:HOST:PORT (port 0: a free port) or udp:HOST:PORT."),
    connect: str = typer.Option(None, "--connect", help="Connect instead: udpout:HOST:PORT or tcp:HOST:PORT."),
    speedup: float = typer.Option(1.0, "--speedup", help="Simulated seconds per wall second."),
    epoch_unix_s: float = typer.Option(None, "--epoch-unix-s", help="Wall-clock start shared by the vehicles of a run (default: now)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated packet loss and turbulence."),
    loss: float = typer.Option(0.0, "--loss", help="Drop each packet, in and out, with this probability."),
    signing_key: str = typer.Option(None, "--signing-key", help="MAVLink 2 signing key, 64 hex digits: unsigned or badly signed input is ignored."),
    telemetry_hz: float = typer.Option(4.0, "--telemetry-hz", help="Rate of SYS_STATUS, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, MISSION_CURRENT (simulated time)."),
    wind_speed_m_s: float = typer.Option(0.0, "--wind-speed-m-s", help="Steady wind speed, m/s."),
    wind_from_deg: float = typer.Option(0.0, "--wind-from-deg", help="Direction the wind blows from, degrees true."),
    turbulence: Turbulence = typer.Option(Turbulence.NONE, "--turbulence", help="Turbulence, seeded by --seed."),
    mission_retry_s: float = typer.Option(0.1, "--mission-retry-s", help="Wall seconds before a missing mission item is requested again."),
    mission_timeout_s: float = typer.Option(8.0, "--mission-timeout-s", help="Wall seconds without progress before an upload is cancelled."),
    fdm_rate_hz: float = typer.Option(120.0, "--fdm-rate-hz", help="JSBSim integration rate; 60 halves the physics cost (flight times assume 120)."),
    duration_s: float = typer.Option(None, "--duration-s", help="Stop after this many simulated seconds."),
    parent_pid: int = typer.Option(None, "--parent-pid", hidden=True, help="Exit when this process is gone."),
    control_stdin: bool = typer.Option(False, "--control-stdin", hidden=True,
                                       help="Read 'epoch T' from stdin (clock frozen until then); exit at its end."),
    state_json: bool = typer.Option(False, "--state-json", help="Print the final state as one JSON line on exit."),
) -> None:
    """Fly one JSBSim aircraft behind a MAVLink 2 autopilot (ArduPlane conventions: mission item 0 is home).

    With --listen tcp:127.0.0.1:0 the first stdout line is `listening tcp:127.0.0.1:PORT`.
    """
    from mission import link
    from mission.vehicle import SimVehicle, VehicleConfig, VehicleInputError

    if listen and connect:
        raise VehicleInputError("--listen and --connect: expected one of them, found both")
    if connect:
        if not connect.startswith(("udpout:", "tcp:")):
            raise VehicleInputError(f"--connect: expected udpout:HOST:PORT or tcp:HOST:PORT, found {connect!r}")
        address = connect
    else:
        text = listen or "tcp:127.0.0.1:5760"
        if text.startswith("tcp:"):
            address = "tcpin:" + text[len("tcp:"):]
        elif text.startswith("udp:"):
            address = "udpin:" + text[len("udp:"):]
        elif text.startswith(("tcpin:", "udpin:")):
            address = text
        else:
            raise VehicleInputError(f"--listen: expected tcp:HOST:PORT or udp:HOST:PORT, found {text!r}")
    key = link.parse_signing_key(signing_key) if signing_key else None
    config = VehicleConfig(
        lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m, heading_deg=heading_deg, aircraft=aircraft,
        airspeed_m_s=airspeed_m_s, sysid=sysid, address=address, speedup=speedup, epoch_unix_s=epoch_unix_s,
        seed=seed, loss=loss, signing_key=key, telemetry_hz=telemetry_hz, wind_speed_m_s=wind_speed_m_s,
        wind_from_deg=wind_from_deg, turbulence=turbulence.value, mission_retry_s=mission_retry_s, mission_timeout_s=mission_timeout_s,
        fdm_rate_hz=fdm_rate_hz, parent_pid=parent_pid, control_fd=0 if control_stdin else None,
    )
    vehicle = SimVehicle(config)
    try:
        if vehicle.link.kind in ("tcpin", "udpin"):
            print(f"listening {vehicle.address.replace('udpin:', 'udp:')}", flush=True)
        else:
            print(f"connecting {vehicle.address}", flush=True)

        def _on_signal(signum: int, frame: object) -> None:
            vehicle.stop()

        signal.signal(signal.SIGTERM, _on_signal)
        signal.signal(signal.SIGINT, _on_signal)
        state = vehicle.run(max_sim_time_s=duration_s)
    finally:
        vehicle.close()
    if state_json:
        d = {k: v for k, v in state.__dict__.items() if k != "link"}
        d["link"] = state.link.__dict__
        print(json.dumps(d), flush=True)
    sys.stdout.flush()
