"""The run's link tap: what a vehicle's packets put on its /fix channel (real MAVLink bytes, a real MCAP)."""

from __future__ import annotations

import time
from pathlib import Path

from logs.reader import load_run, open_log
from logs.recorder import Recorder
from mission import link
from mission.run_tap import LinkTap


def _position(encoder: link.Encoder, lat_e7: int, lon_e7: int, time_boot_ms: int) -> link.PacketRecord:
    msg = link.message("GLOBAL_POSITION_INT", time_boot_ms=time_boot_ms, lat=lat_e7, lon=lon_e7, alt=512_000,
                       relative_alt=12_000, vx=0, vy=0, vz=0, hdg=9000)
    raw = encoder.encode(msg)
    return link.PacketRecord(link.Direction.RX, link.Outcome.OK, time.time_ns(), raw, "GLOBAL_POSITION_INT",
                             msg.get_msgId(), 1, 1, 0, False, link.fields_of(msg), peer=0)


def test_a_position_of_0_n_0_e_is_no_fix(tmp_path: Path) -> None:
    """ArduPilot reports 0 N 0 E until it has a position (before GPS): the tap records those packets but no fix
    from them; the first real position is the vehicle's first fix (a SITL plane's report counted 5286 km flown)."""
    path = tmp_path / "tap.mcap"
    encoder = link.Encoder(1, 1)
    with Recorder(path, 1_797_000_000.0) as rec:
        tap = LinkTap(rec, None, lambda name: float(len(tap.boot_s)))
        tap.system_ids["p1"] = 1
        for k, (lat, lon) in enumerate([(0, 0), (0, 0), (470_000_000, 80_000_000), (470_010_000, 80_000_000)]):
            tap.on_packet("p1", _position(encoder, lat, lon, 1000 * k))
    run = load_run(path)
    track = run.tracks["p1"]
    assert list(zip(track.lat_deg, track.lon_deg)) == [(47.0, 8.0), (47.001, 8.0)]
    assert sum(1 for m in open_log(path).messages() if m.topic == "/vehicles/p1/mavlink") == 4  # every packet kept
