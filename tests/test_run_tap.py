"""The run's link tap: what a vehicle's packets put on its /fix channel (real MAVLink bytes, a real MCAP)."""

from __future__ import annotations

import time
from pathlib import Path

from logs.reader import load_run, open_log
from logs.recorder import Recorder
from mission import link
from mission.run_tap import LinkTap


def _packet(encoder: link.Encoder, name: str, **fields: int) -> link.PacketRecord:
    msg = link.message(name, **fields)
    return link.PacketRecord(link.Direction.RX, link.Outcome.OK, time.time_ns(), encoder.encode(msg), name,
                             msg.get_msgId(), 1, 1, 0, False, link.fields_of(msg), peer=0)


def _position(encoder: link.Encoder, lat_e7: int, lon_e7: int) -> link.PacketRecord:
    return _packet(encoder, "GLOBAL_POSITION_INT", time_boot_ms=1000, lat=lat_e7, lon=lon_e7, alt=512_000,
                   relative_alt=12_000, vx=0, vy=0, vz=0, hdg=9000)


def _gps(encoder: link.Encoder, fix_type: int) -> link.PacketRecord:
    return _packet(encoder, "GPS_RAW_INT", time_usec=1, fix_type=fix_type, lat=0, lon=0, alt=0, eph=100, epv=150,
                   vel=0, cog=0, satellites_visible=0 if fix_type < 3 else 12)


def test_a_position_before_a_gps_fix_is_no_fix(tmp_path: Path) -> None:
    """ArduPlane SITL reports dead reckoning from 0 N 0 E until its GPS has a 3D fix: the tap records those packets
    but no fix from them, nor from any position before the first GPS report; the positions after a 3D fix are the
    vehicle's fixes (a SITL plane's report counted 14 953 km flown from the others)."""
    path = tmp_path / "tap.mcap"
    encoder = link.Encoder(1, 1)
    packets = [_position(encoder, 232, 1022), _gps(encoder, 1), _position(encoder, 731, 3136), _gps(encoder, 3),
               _position(encoder, 470_000_000, 80_000_000), _position(encoder, 470_010_000, 80_000_000)]
    with Recorder(path, 1_797_000_000.0) as rec:
        tap = LinkTap(rec, None, lambda name: 0.0)
        tap.system_ids["p1"] = 1
        for packet in packets:
            tap.on_packet("p1", packet)
    track = load_run(path).tracks["p1"]
    assert list(zip(track.lat_deg, track.lon_deg)) == [(47.0, 8.0), (47.001, 8.0)]
    assert sum(1 for m in open_log(path).messages() if m.topic == "/vehicles/p1/mavlink") == 6  # every packet kept
