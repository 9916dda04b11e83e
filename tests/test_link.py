"""mission/link/: MAVLink 2 over TCP and UDP, the message factory, signing, client limits, loss, taps, bad input."""

from __future__ import annotations

import os
import random
import socket
import struct
import time

import pytest

from mission import link


def _pump(*links: link.Link, until, timeout_s: float = 2.0, received: bool = False) -> list:
    """Poll `links` until `until(messages_so_far)` holds or the timeout passes; the messages of links[0]
    (as `link.Received`, with their peers, when `received`)."""
    got: list = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got += links[0].receive(0.01) if received else links[0].poll(0.01)
        for other in links[1:]:
            other.poll(0.0)
        if until(got):
            break
    return got


@pytest.fixture
def pair():
    server = link.open_link("tcpin:127.0.0.1:0", src_system=1, src_component=1)
    client = link.open_link(server.address, connect_timeout_s=2.0)
    _pump(server, until=lambda g: server.peer_ids(), timeout_s=2.0)  # accepted in poll()
    assert len(server.peer_ids()) == 1
    yield server, client
    client.close()
    server.close()


def test_tcp_round_trip_keeps_every_field_and_is_mavlink2(pair) -> None:
    """A MISSION_ITEM_INT sent over TCP arrives with identical fields, MAVLink 2 framing and the sender's ids."""
    server, client = pair
    raw = server.send_message("MISSION_ITEM_INT", target_system=255, target_component=190, seq=7,
                              frame=link.MAV_FRAME_GLOBAL_INT, command=link.MAV_CMD_NAV_LOITER_TIME, current=0,
                              autocontinue=1, param1=30.0, param2=0.0, param3=-700.0, param4=1.0,
                              x=470123456, y=-80123456, z=1234.5)
    assert raw[0] == 0xFD  # MAVLink 2 start marker
    msg = client.recv_match("MISSION_ITEM_INT", timeout_s=2.0)
    assert msg is not None
    assert (msg.seq, msg.command, msg.param1, msg.param3, msg.param4, msg.x, msg.y, msg.z) == (
        7, link.MAV_CMD_NAV_LOITER_TIME, 30.0, -700.0, 1.0, 470123456, -80123456, 1234.5)
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1)
    assert client.last("MISSION_ITEM_INT") is msg


def test_server_answers_the_peer_that_asked(pair) -> None:
    """A message's peer id routes the answer back to that connection only."""
    server, client = pair
    other = link.open_link(server.address)
    client.send_message("PARAM_REQUEST_LIST", target_system=1, target_component=1)
    got = _pump(server, client, other, until=lambda g: len(g) >= 1, received=True)
    assert [r.msg.get_type() for r in got] == ["PARAM_REQUEST_LIST"]
    server.send_message("STATUSTEXT", peer=got[0].peer, severity=6, text=b"for you")
    assert client.recv_match("STATUSTEXT", timeout_s=1.0).text == "for you"
    assert other.recv_match("STATUSTEXT", timeout_s=0.2) is None
    other.close()


def test_udp_in_and_out() -> None:
    """udpout sends to a udpin endpoint, which answers whoever sent."""
    server = link.open_link("udpin:127.0.0.1:0", src_system=3)
    port = int(server.address.rsplit(":", 1)[1])
    client = link.open_link(f"udpout:127.0.0.1:{port}")
    client.send_message("HEARTBEAT", type=link.MAV_TYPE_GCS, autopilot=link.MAV_AUTOPILOT_INVALID)
    got = _pump(server, until=lambda g: g)
    assert got and got[0].get_type() == "HEARTBEAT"
    server.send_message("HEARTBEAT", type=link.MAV_TYPE_FIXED_WING, autopilot=link.MAV_AUTOPILOT_ARDUPILOTMEGA)
    hb = client.recv_match("HEARTBEAT", timeout_s=2.0)
    assert hb is not None and hb.get_srcSystem() == 3 and hb.type == link.MAV_TYPE_FIXED_WING
    client.close()
    server.close()


def test_message_factory_rejects_unknown_names_and_fields() -> None:
    """message() builds by name with zero defaults and names what it expected when a name or field is wrong."""
    m = link.message("MISSION_COUNT", count=3)
    assert (m.count, m.target_system, m.mission_type) == (3, 0, 0)
    with pytest.raises(link.LinkError, match="unknown MAVLink message 'MISSION_COUNTS'"):
        link.message("MISSION_COUNTS")
    with pytest.raises(link.LinkError, match=r"unknown field\(s\) \['cont'\]"):
        link.message("MISSION_COUNT", cont=3)
    assert link.enum_name("MAV_CMD", 16) == "MAV_CMD_NAV_WAYPOINT"
    assert link.mode_name(10) == "AUTO" and link.mode_name(99) == "MODE(99)"
    assert link.PlaneMode.GUIDED == 15 and link.PLANE_MODE_RTL == 11


def test_mav_cmd_is_defined_once_with_mavlink_s_numbers() -> None:
    """link.MavCmd holds MAVLink's numbers under MAVLink's names, every command items.MavCmd writes among them."""
    from mission import items

    assert all(link.enum_name("MAV_CMD", int(c)) == f"MAV_CMD_{c.name}" for c in link.MavCmd)
    assert (link.MavCmd.NAV_WAYPOINT, link.MavCmd.NAV_TAKEOFF, link.MavCmd.DO_FLIGHTTERMINATION) == (16, 22, 185)
    assert {c.name: int(c) for c in items.MavCmd}.items() <= {c.name: int(c) for c in link.MavCmd}.items()


def test_command_view_reads_both_command_messages() -> None:
    """CommandView reads COMMAND_INT's 1e-7 degree x, y and frame, and COMMAND_LONG's param5..7 in MAV_FRAME_GLOBAL,
    alike; decoded from the wire as a vehicle gets them."""
    enc = link.Encoder(255, 190)
    raw = enc.encode(link.message("COMMAND_INT", command=192, frame=6, param1=30.0, param2=1.0, param3=150.0,
                                  x=470100000, y=80000000, z=300.0))
    raw += enc.encode(link.message("COMMAND_LONG", command=192, param1=30.0, param2=1.0, param3=150.0, param5=47.01,
                                   param6=8.0, param7=300.0))
    as_int, as_long = (link.CommandView.of(m) for m in link.decode_packets(raw))
    assert as_int == link.CommandView(192, (30.0, 1.0, 150.0, 0.0), 47.01, 8.0, 300.0, 6, 255, 190)
    # COMMAND_LONG's params are float32 on the wire: its latitude is 47.01's nearest float32 (0.2 m off)
    lat_f32 = struct.unpack("<f", struct.pack("<f", 47.01))[0]
    assert as_long == link.CommandView(link.MavCmd.DO_REPOSITION, (30.0, 1.0, 150.0, 0.0), lat_f32, 8.0, 300.0,
                                       link.MAV_FRAME_GLOBAL, 255, 190)


def test_addresses_and_keys_are_validated() -> None:
    """Malformed addresses, losses and signing keys are bad input (exit code 2) quoting what was found."""
    with pytest.raises(link.LinkAddressError, match="found 'tcp:localhost'") as exc:
        link.open_link("tcp:localhost")
    assert exc.value.exit_code == 2
    with pytest.raises(link.LinkAddressError, match="found 'serial:/dev/tty'"):
        link.open_link("serial:/dev/tty")
    with pytest.raises(link.LinkAddressError, match="probability"):
        link.open_link("udpin:127.0.0.1:0", loss=1.5)
    with pytest.raises(link.LinkAddressError, match="64 hex"):
        link.parse_signing_key("abc")
    assert link.parse_signing_key("00" * 32) == bytes(32)
    with pytest.raises(link.LinkError, match="cannot open tcp:127.0.0.1:1"):
        link.open_link("tcp:127.0.0.1:1", connect_timeout_s=0.2)


def test_signing_rejects_unsigned_and_wrong_key_and_counts_them() -> None:
    """With a key, only packets signed with that key are delivered; the others are counted and tapped as rejected."""
    key = bytes(range(32))
    server = link.open_link("tcpin:127.0.0.1:0", src_system=1, signing_key=key)
    records: list[link.PacketRecord] = []
    server.add_tap(records.append)
    good = link.open_link(server.address, signing_key=key)
    wrong = link.open_link(server.address, signing_key=bytes(32))
    plain = link.open_link(server.address)
    for c in (good, wrong, plain):
        c.send_message("PARAM_REQUEST_LIST", target_system=1)
    got = _pump(server, good, wrong, plain, until=lambda g: server.stats().signature_rejected >= 2 and g, received=True)
    assert [r.signed for r in got] == [True]
    assert server.stats().signature_rejected == 2
    assert sorted(r.outcome.value for r in records if r.direction is link.Direction.RX) == ["ok", "rejected", "rejected"]
    # what the server sends is signed: a client with the key accepts it, one without rejects it
    server.send_message("STATUSTEXT", severity=6, text=b"signed")
    got = _pump(good, until=lambda g: any(r.msg.get_type() == "STATUSTEXT" for r in g), received=True)
    assert [r.signed for r in got if r.msg.get_type() == "STATUSTEXT"] == [True]
    for c in (good, wrong, plain):
        c.close()
    server.close()


def test_seeded_loss_drops_the_same_packets_at_the_asked_rate() -> None:
    """--loss P drops a fraction P of packets, the same ones for the same seed, and taps them as dropped."""
    def run(seed: int) -> list[bool]:
        a = link.open_link("udpin:127.0.0.1:0", loss=0.3, seed=seed)
        records: list[link.PacketRecord] = []
        a.add_tap(records.append)
        # no peer yet: sends go nowhere, but the drop decision is still drawn and tapped
        for i in range(2000):
            a.send_message("MISSION_ACK", target_system=i % 256)
        a.close()
        return [r.outcome is link.Outcome.DROPPED for r in records]

    first, again, other = run(5), run(5), run(6)
    assert first == again
    assert first != other
    assert 0.27 < sum(first) / len(first) < 0.33


def test_bad_bytes_are_counted_and_the_stream_recovers(pair) -> None:
    """Random bytes and a corrupted CRC never raise; the next good packet is delivered."""
    server, client = pair
    rng = random.Random(1)
    junk = bytes(rng.randrange(256) for _ in range(5000))
    client.send_bytes(junk)
    good = link.Encoder(255, 190).encode(link.message("PING", seq=42))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    client.send_bytes(bytes(bad_crc))
    client.send_bytes(b"\0" * 300)  # flush any partial frame the junk left open
    for _ in range(3):
        client.send_bytes(good)
    got = _pump(server, client, until=lambda g: any(m.get_type() == "PING" for m in g))
    assert any(m.get_type() == "PING" and m.seq == 42 for m in got)
    assert server.stats().bad_packets >= 1


def test_closed_remote_raises_on_client_link() -> None:
    """A client link whose server went away says so (LinkClosedError), not silently."""
    server = link.open_link("tcpin:127.0.0.1:0")
    client = link.open_link(server.address)
    _pump(server, until=lambda g: server.peer_ids(), timeout_s=0.5)
    server.close()
    with pytest.raises(link.LinkClosedError):
        for _ in range(100):
            client.poll(0.01)
    client.close()


def test_recv_match_is_bounded_in_time(pair) -> None:
    """recv_match returns None at its timeout when nothing matches."""
    _, client = pair
    t0 = time.monotonic()
    assert client.recv_match("HEARTBEAT", timeout_s=0.2) is None
    assert 0.15 < time.monotonic() - t0 < 1.0


def test_taps_see_raw_bytes_names_and_fields(pair) -> None:
    """A tap gets the exact wire bytes plus decoded name and fields for sent and received packets."""
    server, client = pair
    tx: list[link.PacketRecord] = []
    rx: list[link.PacketRecord] = []
    client.add_tap(tx.append)
    server.add_tap(rx.append)
    raw = client.send_message("COMMAND_LONG", target_system=1, target_component=1,
                              command=link.MAV_CMD_MISSION_START, param1=1.0)
    _pump(server, client, until=lambda g: g)
    assert tx[0].raw == raw and tx[0].name == "COMMAND_LONG" and tx[0].direction is link.Direction.TX
    assert rx[0].raw == raw and rx[0].fields["command"] == link.MAV_CMD_MISSION_START
    assert rx[0].src_system == 255 and rx[0].outcome is link.Outcome.OK


def test_a_peer_that_stops_reading_does_not_stall_the_sender() -> None:
    """Output to a TCP peer that never reads is bounded: send() keeps returning at once."""
    server = link.open_link("tcpin:127.0.0.1:0", tx_buffer_limit_bytes=65536)
    sock = socket.create_connection(("127.0.0.1", int(server.address.rsplit(":", 1)[1])))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    _pump(server, until=lambda g: server.peer_ids(), timeout_s=1.0)
    payload = os.urandom(200)
    t0 = time.monotonic()
    for _ in range(40000):
        server.send_message("FILE_TRANSFER_PROTOCOL", payload=list(payload[:251].ljust(251, b"\0")))
    assert time.monotonic() - t0 < 30.0
    assert server.stats().tx_overflow_bytes > 0
    sock.close()
    server.close()


def test_fast_encoder_gives_pymavlink_bytes_for_every_eligible_message() -> None:
    """Encoder's own packing (telemetry messages: no arrays, no strings) is byte for byte pymavlink's, signed or not."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    rng = random.Random(3)
    checked = 0
    for key in (None, bytes(range(32))):
        for cls in dialect.mavlink_map.values():
            if link.mavlink._fast_spec(cls) is None:
                continue
            for _ in range(3):
                args = []
                for ftype in cls.fieldtypes:
                    if ftype in ("float", "double"):
                        args.append(rng.choice([0.0, -0.0, rng.uniform(-1e5, 1e5)]))
                    else:
                        bits = int("".join(c for c in ftype if c.isdigit()))
                        lo, hi = (0, 2**bits) if ftype.startswith("u") else (-(2 ** (bits - 1)), 2 ** (bits - 1))
                        args.append(rng.choice([0, lo, hi - 1, rng.randrange(lo, hi)]))
                enc = link.Encoder(7, 9, key, link_id=3)
                ref = dialect.MAVLink(None, srcSystem=7, srcComponent=9)
                if key is not None:
                    ref.signing.secret_key, ref.signing.sign_outgoing, ref.signing.link_id = key, True, 3
                seq = rng.randrange(256)
                enc._mav.seq = ref.seq = seq
                ours = enc.encode(cls(*args))
                # the same signing timestamp as ours used (it is advanced to wall time inside encode)
                ref.signing.timestamp = enc._mav.signing.timestamp - 1
                assert ours == cls(*args).pack(ref), cls.msgname
                checked += 1
    assert checked > 1000


def test_udp_peers_are_bounded_under_many_source_addresses() -> None:
    """A udpin link remembers at most 32 senders (the most recent), so a spoofed flood cannot grow it."""
    server = link.open_link("udpin:127.0.0.1:0")
    port = int(server.address.rsplit(":", 1)[1])
    raw = link.Encoder(9, 1).encode(link.message("HEARTBEAT", type=link.MAV_TYPE_GCS))
    senders = []
    for _ in range(100):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(raw, ("127.0.0.1", port))
        senders.append(s)
    got = _pump(server, until=lambda g: len(g) >= 100, timeout_s=3.0, received=True)
    assert len(got) == 100
    # the 32 heard from most recently are kept
    assert server.peer_ids() == [r.peer for r in got[-32:]]
    assert server.stats().clients_closed == 100 - 32
    for s in senders:
        s.close()
    server.close()


def test_send_message_from_fields_gives_the_bytes_of_a_built_message(monkeypatch) -> None:
    """Encoder.encode_values (send_message's path without taps) equals encode(message(...)), signed or not;
    messages it cannot pack itself (arrays, strings) are left to the message path."""
    fields = dict(time_boot_ms=123456, lat=470000001, lon=-80000002, alt=1000500, relative_alt=500, vx=-12,
                  vy=345, vz=-6, hdg=35999)
    monkeypatch.setattr(link.mavlink, "signing_timestamp_now", lambda: 5_000_000)  # one signing clock for both
    for key in (None, bytes(range(32))):
        a, b = link.Encoder(4, 1, key), link.Encoder(4, 1, key)
        for _ in range(3):
            built = a.encode(link.message("GLOBAL_POSITION_INT", **fields))
            assert b.encode_values("GLOBAL_POSITION_INT", fields) == built
    assert link.Encoder(1, 1).encode_values("STATUSTEXT", {"text": b"x"}) is None
    assert link.Encoder(1, 1).encode_values("GLOBAL_POSITION_INT", {"latt": 1}) is None
    with pytest.raises(link.LinkError, match="GLOBAL_POSITION_INT"):
        link.Encoder(1, 1).encode_values("GLOBAL_POSITION_INT", {"hdg": 70000})  # uint16 overflow


def _signed_frame(key: bytes, timestamp: int, link_id: int = 0, src: tuple[int, int] = (255, 190)) -> bytes:
    """A PARAM_REQUEST_LIST to system 1 signed by pymavlink itself with the given timestamp and link id."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    mav = dialect.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return dialect.MAVLink_param_request_list_message(1, 1).pack(mav)


def test_signed_timestamps_are_kept_per_stream_across_connections() -> None:
    """Each frame on a new connection: a replay, an older or equal timestamp of a known (link, system, component)
    stream, one over a minute ahead of our clock, or a new stream's first over a minute behind, is rejected;
    a frame with a bad signature does not move its stream's timestamp."""
    key = bytes(range(32))
    server = link.open_link("tcpin:127.0.0.1:0", src_system=1, signing_key=key)
    port = int(server.address.rsplit(":", 1)[1])
    records: list[link.PacketRecord] = []
    server.add_tap(records.append)
    now = link.signing_timestamp_now()
    minute = 6_000_000
    first = _signed_frame(key, now)
    cases = [  # (frame, delivered, words of the reason)
        (first, True, ""),
        (first, False, "a replay"),  # the same bytes on another connection
        (_signed_frame(key, now - 1), False, "not newer"),
        (_signed_frame(key, now + 1), True, ""),
        (_signed_frame(key, now + 1, src=(255, 191)), True, ""),  # another component: its own stream
        (_signed_frame(key, now - minute - 500_000, link_id=3), False, "more than 60 s old"),
        (_signed_frame(key, now - minute + 500_000, link_id=4), True, ""),
        (_signed_frame(bytes(32), now + minute - 500_000, link_id=5), False, "bad signature"),
        (_signed_frame(key, now + 2, link_id=5), True, ""),  # the forged frame above did not push stream 5 ahead
        (_signed_frame(key, now + minute + 500_000, link_id=6), False, "in the future"),
        (_signed_frame(key, now + minute - 500_000, link_id=7), True, ""),
    ]
    for frame, delivered, reason in cases:
        sock = socket.create_connection(("127.0.0.1", port))
        sock.sendall(frame)
        seen = len(records)
        got = _pump(server, until=lambda g: len(records) > seen, received=True)
        sock.close()
        rec = records[-1]
        assert rec.raw == frame and rec.name == "PARAM_REQUEST_LIST"
        assert (rec.outcome is link.Outcome.OK) == delivered, (rec.outcome, rec.reason)
        assert reason in rec.reason
        assert [r.signed for r in got] == ([True] if delivered else [])
    assert server.stats().signature_rejected == sum(1 for _, ok, _ in cases if not ok)
    server.close()


def test_silent_clients_make_room_and_are_closed_after_the_handshake_time(monkeypatch) -> None:
    """At most 32 clients: a new one closes the oldest that has sent no valid frame (else the one quiet longest);
    a client sending no valid frame within HANDSHAKE_S is closed; one that spoke stays."""
    monkeypatch.setattr(link.clients, "HANDSHAKE_S", 1.0)
    server = link.open_link("tcpin:127.0.0.1:0")
    port = int(server.address.rsplit(":", 1)[1])
    hb = link.Encoder(9, 1).encode(link.message("HEARTBEAT", type=link.MAV_TYPE_GCS))
    silent = [socket.create_connection(("127.0.0.1", port)) for _ in range(40)]
    _pump(server, until=lambda g: server.stats().clients_closed >= 8, timeout_s=2.0)
    assert len(server.peer_ids()) == 32 and server.stats().clients_closed == 8
    assert silent[0].recv(100) == b""  # the oldest were closed
    speaker = socket.create_connection(("127.0.0.1", port))
    speaker.sendall(hb + b"\0" * 50)  # garbage after a valid frame does not undo it
    got = _pump(server, until=lambda g: g, received=True)
    assert [r.msg.get_type() for r in got] == ["HEARTBEAT"]
    speaker_id = got[0].peer
    silent += [socket.create_connection(("127.0.0.1", port)) for _ in range(40)]
    _pump(server, until=lambda g: server.stats().clients_closed >= 49, timeout_s=2.0)
    assert len(server.peer_ids()) == 32 and speaker_id in server.peer_ids()
    # after the handshake time only the client that spoke is left
    _pump(server, until=lambda g: len(server.peer_ids()) == 1, timeout_s=3.0)
    assert server.peer_ids() == [speaker_id] and server.stats().clients_closed == 80
    # full of clients that all spoke: a new one closes the one quiet the longest (the first speaker)
    speakers = [speaker]
    for _ in range(31):
        speakers.append(socket.create_connection(("127.0.0.1", port)))
        speakers[-1].sendall(hb)
    _pump(server, until=lambda g: len(server.peer_ids()) == 32)
    assert len(server.peer_ids()) == 32
    late = socket.create_connection(("127.0.0.1", port))
    _pump(server, until=lambda g: speaker_id not in server.peer_ids())
    assert speaker_id not in server.peer_ids() and len(server.peer_ids()) == 32
    assert server.stats().clients_closed == 81
    for s in silent + speakers + [late]:
        s.close()
    server.close()
