"""A link's bytes: writing to its peers (batched, bounded), reading, parsing, signature checks, loss and taps."""

from __future__ import annotations

import logging
import selectors
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

from logs.topics import Direction
from mission.link.clients import _COMPACT_AT, _LISTENER, _RECV_CHUNK, _UDP, MAX_CLIENTS, _Peer
from mission.link.mavlink import (
    PARSE_ERRORS,
    LinkClosedError,
    Message,
    Outcome,
    PacketRecord,
    Received,
    compact_parser,
    fields_of,
    reset_parser,
)

if TYPE_CHECKING:
    from mission.link.endpoint import Link

log = logging.getLogger(__name__)


class Sender:
    """Link's output: taps, writes to one peer or all, flushing a TCP peer's buffer (a mixin of Link)."""

    def _tap(self, direction: Direction, outcome: Outcome, raw: bytes, msg: Message | None, peer: int,
             reason: str = "") -> None:
        if msg is not None and outcome is not Outcome.BAD:
            v2 = raw[0] == 0xFD
            # seq, system, component from the frame itself (v2 header: 4, 5, 6; v1: 2, 3, 4)
            seq, src_sys, src_comp = (raw[4], raw[5], raw[6]) if v2 else (raw[2], raw[3], raw[4])
            rec = PacketRecord(
                direction=direction, outcome=outcome, wall_time_ns=time.time_ns(), raw=bytes(raw),
                name=msg.get_type(), msg_id=msg.get_msgId(), src_system=src_sys, src_component=src_comp, seq=seq,
                signed=bool(v2 and raw[2] & 1), fields=fields_of(msg), peer=peer, reason=reason)
        else:
            rec = PacketRecord(
                direction=direction, outcome=outcome, wall_time_ns=time.time_ns(), raw=bytes(raw),
                name="BAD_DATA", msg_id=-1, src_system=0, src_component=0, seq=0, signed=False, fields={},
                peer=peer, reason=reason)
        for tap in self._taps:
            tap(rec)

    def _write(self, raw: bytes, peer: int | None) -> None:
        if peer is not None:
            targets = [self._peers[peer]] if peer in self._peers else []
        else:
            targets = list(self._peers.values())
        if self.kind == "tcp" and targets and all(p.closed for p in targets):
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        for p in targets:
            if p.closed:
                continue
            if p.sock is None:  # UDP
                try:
                    assert self._udp is not None
                    self._udp.sendto(raw, p.addr)
                    self._counts["bytes_sent"] += len(raw)
                except OSError as exc:
                    # a UDP send to a peer that went away; the next datagram may get through
                    log.debug("%s: sendto %s failed: %s", self.address, p.addr, exc)
                continue
            p.txbuf += raw
            if not self._batch:
                self._flush_peer(p)
            if len(p.txbuf) > self._tx_limit:
                # a peer that stops reading must not stall us (ArduPilot's SITL does stall): drop its backlog
                self._counts["tx_overflow_bytes"] += len(p.txbuf)
                log.warning("%s: peer %d is not reading; dropped %d bytes of output", self.address, p.ident,
                            len(p.txbuf))
                p.txbuf.clear()

    def _flush_peer(self, p: _Peer) -> None:
        if not p.txbuf or p.sock is None or p.closed:
            return
        try:
            n = p.sock.send(p.txbuf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop_peer(p, f"send failed: {exc}")
            return
        self._counts["bytes_sent"] += n
        del p.txbuf[:n]


class Receiver:
    """Link's input: waiting for messages, reading sockets, parsing frames, checking them (a mixin of Link)."""

    def recv(self, timeout_s: float = 0.0) -> Message | None:
        """The next delivered message, waiting at most `timeout_s`; None when none arrived."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._inbox:
            remaining = deadline - time.monotonic()
            self._inbox.extend(self._read(max(0.0, remaining)))
            if self._inbox or remaining <= 0:
                break
        return self._inbox.popleft().msg if self._inbox else None

    def recv_match(
        self,
        types: str | Iterable[str] | None = None,
        condition: Callable[[Message], bool] | None = None,
        timeout_s: float = 1.0,
    ) -> Message | None:
        """The next message of one of `types` (all if None) for which `condition` holds, or None at timeout.

        Messages that do not match are discarded (subscribers and `last` still saw them).
        """
        wanted = {types} if isinstance(types, str) else (set(types) if types is not None else None)
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is not None:
                if (wanted is None or msg.get_type() in wanted) and (condition is None or condition(msg)):
                    return msg
                continue
            if time.monotonic() >= deadline:
                return None

    def wait_heartbeat(self, timeout_s: float = 10.0, src_system: int | None = None) -> Message | None:
        """The next HEARTBEAT (from `src_system` if given) within `timeout_s`, or None."""
        cond = None if src_system is None else (lambda m: m.get_srcSystem() == src_system)
        return self.recv_match("HEARTBEAT", cond, timeout_s)

    def _read(self, timeout_s: float) -> list[Received]:
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        for p in list(self._peers.values()):
            if p.txbuf:
                self._flush_peer(p)
        if self.kind == "tcp" and all(p.closed for p in self._peers.values()):
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        now = time.monotonic()
        wait_s = min(max(0.0, timeout_s), self._expire_silent(now))
        if self._listen_paused_until is not None:
            if now >= self._listen_paused_until:
                self._listen_paused_until = None
                self._selector.register(self._listener, selectors.EVENT_READ, _LISTENER)
            else:
                wait_s = min(wait_s, self._listen_paused_until - now)
        events = self._selector.select(wait_s)  # retried by Python on EINTR
        out: list[Received] = []
        for key, _ in events:
            what = key.data
            if what is _LISTENER:
                self._accept(out)
            elif what is _UDP:
                self._read_udp(out)
            elif not what.closed:  # a peer closed earlier in this loop (to make room) is skipped
                self._read_tcp(what, out)
        if not out and self.kind == "tcp" and self._peers and all(p.closed for p in self._peers.values()):
            # the remote end closed in this read: say so now, not at the next one (a caller draining a backlog
            # stops at the first read that brings nothing)
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        return out

    def _read_tcp(self, p: _Peer, out: list[Received]) -> None:
        assert p.sock is not None
        try:
            data = p.sock.recv(_RECV_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop_peer(p, f"recv failed: {exc}")
            return
        if not data:
            self._drop_peer(p, "closed by the remote end")
            return
        self._parse(p, data, out)

    def _read_udp(self, out: list[Received]) -> None:
        assert self._udp is not None
        for _ in range(256):  # bounded: other work must go on under a flood
            try:
                data, addr = self._udp.recvfrom(_RECV_CHUNK)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # e.g. ECONNREFUSED from an ICMP unreachable after a udpout send
                log.debug("%s: recvfrom failed: %s", self.address, exc)
                return
            ident = self._udp_peers.get(addr)
            if ident is None or ident not in self._peers:
                if len(self._udp_peers) >= MAX_CLIENTS:
                    # many source addresses (a flood): forget a silent one, else the one quiet the longest
                    self._make_room(f"{MAX_CLIENTS} UDP senders already known")
                peer = self._new_peer(None, addr, came_to_us=addr != self._udp_target)
                self._udp_peers[addr] = peer.ident
            else:
                peer = self._peers[ident]
            self._parse(peer, data, out)

    def _parse(self, p: _Peer, data: bytes, out: list[Received]) -> None:
        self._counts["bytes_received"] += len(data)
        parser = p.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except PARSE_ERRORS as exc:
            # robust parsing should turn bad input into BAD_DATA; anything left resets this stream
            self._counts["bad_packets"] += 1
            log.debug("%s: parser error from peer %d: %s", self.address, p.ident, exc)
            reset_parser(parser)
            msgs = []
        # pymavlink only frees its buffer when it is empty; keep a long stream from growing it
        compact_parser(parser, _COMPACT_AT)
        now_s = time.monotonic() if msgs else 0.0
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self._counts["bad_packets"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.BAD, bytes(msg.get_msgbuf()), None, p.ident,
                              str(getattr(msg, "reason", "")))
                continue
            if mtype.startswith("UNKNOWN"):
                self._counts["bad_packets"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.BAD, bytes(msg.get_msgbuf()), None, p.ident, "unknown message id")
                continue
            raw = bytes(msg.get_msgbuf())
            signed = False
            if self._signature is not None:
                timestamp, reason = self._signature.check(msg)
                if reason:
                    self._counts["signature_rejected"] += 1
                    p.rejected += 1
                    # the first rejection of a peer is a warning (visible by default), the rest are counted
                    (log.warning if p.rejected == 1 else log.debug)(
                        "%s: ignored a packet from peer %d %s: %s (%d so far)",
                        self.address, p.ident, p.addr, reason, p.rejected)
                    if self._taps:
                        self._tap(Direction.RX, Outcome.REJECTED, raw, msg, p.ident, reason)
                    continue
                signed = True
                self._encoder.follow_timestamp(timestamp)
            # a valid frame (the simulated loss below stands for the radio, after it was heard)
            if p.valid_s is None:
                self._silent.pop(p.ident, None)
            p.valid_s = now_s
            if self._loss > 0.0 and self._rng_rx.random() < self._loss:
                self._counts["dropped_rx"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.DROPPED, raw, msg, p.ident)
                continue
            self._counts["received"] += 1
            if self._taps:
                self._tap(Direction.RX, Outcome.OK, raw, msg, p.ident)
            self._last[mtype] = msg
            for cb in self._subscribers:
                cb(msg)
            out.append(Received(msg, p.ident, signed))
