"""Hostile MAVLink input never crashes `avops vehicle`: 12,000 malformed packets, then a clean upload still works."""

from __future__ import annotations

import json
import math
import random
import socket

import mavlink_client as mc

mavlink = mc.mavlink
# commands whose random parameters would legitimately end the flight or start a mission
_SPARED_COMMANDS = {mavlink.MAV_CMD_DO_FLIGHTTERMINATION, mavlink.MAV_CMD_MISSION_START}
_MESSAGES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)


def _value(rng: random.Random, ftype: str):
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
    if ftype in ("float", "double"):
        return rng.choice([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e38, -1e38, rng.uniform(-1e6, 1e6)])
    bits = int("".join(ch for ch in ftype if ch.isdigit()) or 8)
    if ftype.startswith("u"):
        return rng.choice([0, 1, 2**bits - 1, rng.randrange(2**bits)])
    return rng.choice([0, -1, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1, rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))])


def _random_message(rng: random.Random, cls=None, **fixed):
    """A message of a random (or given) type with random field values, CRC valid."""
    cls = cls or rng.choice(_MESSAGES)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        if name in fixed:
            args.append(fixed[name])
        elif ftype == "char":
            args.append(_value(rng, "char")[: lengths[name] or 1])
        elif lengths[name]:
            args.append([_value(rng, ftype) for _ in range(lengths[name])])
        else:
            args.append(_value(rng, ftype))
    msg = cls(*args)
    if isinstance(getattr(msg, "command", None), int) and msg.command in _SPARED_COMMANDS:
        msg.command = mavlink.MAV_CMD_NAV_WAYPOINT if cls.msgname.startswith("MISSION") else mavlink.MAV_CMD_DO_SET_MODE
    return msg


def _packets(rng: random.Random, mav, n: int) -> list[bytes]:
    """n hostile packets: noise, broken CRCs and lengths, absurd mission protocol values, random valid messages."""
    out: list[bytes] = []
    while len(out) < n:
        kind = rng.randrange(10)
        if kind == 0:  # noise
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
            continue
        if kind == 1:  # MISSION_COUNT 65535, and absurd counts for other lists
            msg = mav.mission_count_encode(1, 1, rng.choice([65535, 1000, 701]), rng.choice([0, 0, 1, 2, 255]))
        elif kind == 2:  # items with out-of-range seqs and random content, for us
            msg = _random_message(rng, mavlink.MAVLink_mission_item_int_message, target_system=1, target_component=1)
        elif kind == 3:  # a plausible upload start followed by garbage items (exercises the upload state)
            msg = mav.mission_count_encode(1, 1, rng.randrange(1, 40), 0)
            out.append(msg.pack(mav))
            msg = _random_message(rng, rng.choice([mavlink.MAVLink_mission_item_int_message,
                                                   mavlink.MAVLink_mission_item_message]),
                                  target_system=1, target_component=1, seq=rng.randrange(0, 3), mission_type=0)
        elif kind == 4:  # traffic for another system
            msg = _random_message(rng, rng.choice([mavlink.MAVLink_mission_count_message,
                                                   mavlink.MAVLink_mission_item_int_message,
                                                   mavlink.MAVLink_command_long_message]),
                                  target_system=42)
        elif kind == 5:  # commands to us with hostile parameters
            msg = _random_message(rng, rng.choice([mavlink.MAVLink_command_long_message,
                                                   mavlink.MAVLink_command_int_message]),
                                  target_system=1, target_component=rng.choice([0, 1]),
                                  command=rng.choice([176, 178, 192, 224, 400, 410, 511, 512, 520, 20, 17, 999]))
        elif kind == 6:  # download requests beyond the end, any list type
            msg = _random_message(rng, rng.choice([mavlink.MAVLink_mission_request_int_message,
                                                   mavlink.MAVLink_mission_request_message,
                                                   mavlink.MAVLink_mission_request_list_message,
                                                   mavlink.MAVLink_mission_set_current_message,
                                                   mavlink.MAVLink_param_request_read_message,
                                                   mavlink.MAVLink_param_set_message,
                                                   mavlink.MAVLink_set_mode_message]),
                                  target_system=1, target_component=1)
        else:  # any message at all, random fields
            msg = _random_message(rng, target_system=1, target_component=1) if rng.random() < 0.5 else _random_message(rng)
        raw = bytearray(msg.pack(mav))
        if kind == 7:  # wrong CRC
            raw[-1] ^= 1 + rng.randrange(255)
        elif kind == 8:  # wrong length byte or truncated
            if rng.random() < 0.5:
                raw[1] = rng.randrange(256)
            else:
                raw = raw[: rng.randrange(1, len(raw))]
        elif kind == 9 and rng.random() < 0.3:  # a MAVLink 1 start marker on a v2 body
            raw[0] = 0xFE
        out.append(bytes(raw))
    return out


def test_twelve_thousand_hostile_packets_then_a_clean_upload() -> None:
    """The vehicle survives 12,000 hostile packets without a handler exception and then answers a clean upload."""
    rng = random.Random(20261213)
    vehicle = mc.start_vehicle("--state-json", alt=1000.0, speedup=2.0)
    try:
        conn = mc.connect(vehicle.port)
        packets = _packets(rng, conn.mav, 12_000)
        assert len(packets) >= 10_000
        sock = socket.create_connection(("127.0.0.1", vehicle.port))
        for i in range(0, len(packets), 200):
            sock.sendall(b"".join(packets[i:i + 200]))
        sock.sendall(b"\0" * 600)  # close any frame left open
        conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
        assert vehicle.proc.poll() is None
        fresh = mc.connect(vehicle.port)
        items = [mc.home_item(47.0, 8.0, 1000.0)] + [mc.waypoint(i, 47.0 + 0.01 * i, 8.0, 1000.0) for i in range(1, 6)]
        mc.upload(fresh, items)
        assert mc.same_items(items, mc.download(fresh))
        sock.close()
        fresh.close()
        conn.close()
    finally:
        code = vehicle.stop()
    assert code == 0
    state = json.loads(vehicle.final_stdout.strip().splitlines()[-1])
    assert state["handler_errors"] == 0, vehicle.final_stderr[-3000:]
    assert state["link"]["bad_packets"] > 1000  # noise, CRC and length errors were seen as such
    assert state["link"]["received"] > 5000  # and the well-formed hostile ones reached the handlers
    assert not state["expended"]

