"""A link's peers: TCP clients and UDP senders, the handshake deadline, room for new clients, signature checks."""

from __future__ import annotations

import errno
import hashlib
import logging
import math
import selectors
import socket
import time
from typing import TYPE_CHECKING, Any

from mission.link.mavlink import (
    MAVLINK_SIGNATURE_BLOCK_LEN,
    LinkAddressError,
    Message,
    Received,
    new_parser,
    signing_timestamp_now,
)

if TYPE_CHECKING:
    from mission.link.endpoint import Link

log = logging.getLogger(__name__)


_RECV_CHUNK = 65536
_COMPACT_AT = 65536
_TX_BUFFER_LIMIT = 4 * 1024 * 1024

#: A listening link serves at most this many TCP connections (a udpin link remembers as many senders).
MAX_CLIENTS = 32
#: A client that has sent no valid MAVLink frame this many seconds after connecting is closed.
HANDSHAKE_S = 5.0
#: How far (seconds) a signed packet's timestamp may be ahead of our clock, and a new stream's behind it.
SIGNING_WINDOW_S = 60.0
_SIGNING_WINDOW = round(SIGNING_WINDOW_S * 100_000)  # in signing timestamp units (10 us): 6,000,000
_LISTEN_BACKLOG = 1024  # a burst of connections waits in the kernel (not in our descriptors), not dropped
_ACCEPTS_PER_POLL = 64  # bounded: under a connection flood the vehicle must go on flying
_ACCEPT_PAUSE_S = 0.25  # out of descriptors with nobody to close: stop watching the listener this long
_ACCEPT_LOG_INTERVAL_S = 10.0  # at most one accept-error line per interval (the rest are counted in it)
# accept() errors that concern one connection only (it went away before we took it): take the next
_ACCEPT_TRANSIENT = {errno.ECONNABORTED, errno.EPROTO, errno.EPERM, errno.ETIMEDOUT, errno.EHOSTUNREACH,
                     errno.ENETUNREACH, errno.ECONNRESET}
_LISTENER = "listener"  # selector data of the listening socket
_UDP = "udp"  # ... and of the UDP socket (peers' sockets carry their _Peer)


class _Peer:
    """One remote end: its socket or UDP address, its parser, its pending output and when it last spoke.

    `valid_s` is the monotonic time of its last valid MAVLink frame (None: none yet); `connected_s` when
    it connected (or was first heard). Only peers that came to us (accepted, or new UDP senders) must
    send a valid frame within HANDSHAKE_S.
    """

    __slots__ = ("ident", "sock", "addr", "parser", "txbuf", "closed", "rejected", "connected_s", "valid_s")

    def __init__(self, ident: int, sock: socket.socket | None, addr: Any):
        self.ident = ident
        self.sock = sock
        self.addr = addr
        # no key for pymavlink: signatures are checked by the link's _SignatureCheck (see there why)
        self.parser = new_parser()
        self.txbuf = bytearray()
        self.closed = False
        self.rejected = 0
        self.connected_s = time.monotonic()
        self.valid_s: float | None = None


class _SignatureCheck:
    """Checks incoming MAVLink 2 signatures as the spec says, with one timestamp per stream for a whole link.

    pymavlink's own check (`MAVLink.check_signature`, what a parser with `signing.secret_key` does)
    keeps its stream timestamps in that parser, i.e. per connection here, so a packet captured on one
    connection is accepted again on a new one; it also records a stream's timestamp before verifying
    the signature (a sender without the key could push a stream ahead and lock its owner out) and does
    not bound timestamps from the future. So parsers get no key and every decoded frame comes here.
    """

    __slots__ = ("key", "streams", "highest")

    def __init__(self, key: bytes):
        self.key = key
        self.streams: dict[tuple[int, int, int], int] = {}  # (link id, system, component) -> last timestamp
        self.highest = 0  # the largest timestamp accepted

    def check(self, msg: Message) -> tuple[int, str]:
        """(timestamp, "") when `msg` is correctly signed and newer than its stream's last; (-1, why) otherwise."""
        raw = msg.get_msgbuf()
        if len(raw) < MAVLINK_SIGNATURE_BLOCK_LEN + 12 or raw[0] != 0xFD or not raw[2] & 0x01:
            return -1, "unsigned packet"
        if hashlib.sha256(self.key + bytes(raw[:-6])).digest()[:6] != raw[-6:]:
            return -1, "bad signature (another key, or altered)"
        link_id = raw[-13]
        timestamp = int.from_bytes(raw[-12:-6], "little")
        now = signing_timestamp_now()
        if timestamp > now + _SIGNING_WINDOW:
            return -1, f"timestamp {(timestamp - now) / 100_000:.0f} s in the future (more than {SIGNING_WINDOW_S:g} s)"
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is None:
            if timestamp < max(now, self.highest) - _SIGNING_WINDOW:
                return -1, f"timestamp of a new stream {stream} more than {SIGNING_WINDOW_S:g} s old"
        elif timestamp <= last:
            return -1, f"timestamp not newer than the last of stream {stream} (a replay)"
        self.streams[stream] = timestamp
        self.highest = max(self.highest, timestamp)
        return timestamp, ""


def _parse_address(address: str) -> tuple[str, str, int]:
    text = address.strip()
    for prefix in ("tcpin:", "tcp:", "udpin:", "udpout:", "udp:"):
        if text.startswith(prefix):
            rest = text[len(prefix):]
            host, sep, port_text = rest.rpartition(":")
            if not sep or not host:
                break
            try:
                port = int(port_text)
            except ValueError:
                break
            if not 0 <= port <= 65535:
                break
            kind = prefix[:-1]
            if kind == "udp":
                kind = "udpin"  # mavutil's convention: udp: binds and listens
            return kind, host, port
    raise LinkAddressError(
        f"link address: expected tcp:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or "
        f"udp:HOST:PORT, found {address!r}"
    )


class Clients:
    """Link's peers: adding, dropping, closing the silent, accepting within the descriptors (a mixin of Link)."""

    def _new_peer(self, sock: socket.socket | None, addr: Any, came_to_us: bool = False) -> _Peer:
        peer = _Peer(self._next_peer, sock, addr)
        self._next_peer += 1
        self._peers[peer.ident] = peer
        if sock is not None:
            self._selector.register(sock, selectors.EVENT_READ, peer)
        if came_to_us:
            self._silent[peer.ident] = peer
            self._new_peers.append(peer.ident)
            if len(self._new_peers) > 4 * MAX_CLIENTS:  # nobody takes them (a ground link): keep it bounded
                self._new_peers = [i for i in self._new_peers if i in self._peers]
        return peer

    def _add_peer(self, sock: socket.socket, addr: Any, came_to_us: bool = False) -> _Peer:
        peer = self._new_peer(sock, addr, came_to_us)
        log.debug("%s: peer %d connected from %s", getattr(self, "address", "?"), peer.ident, addr)
        return peer


    def _drop_peer(self, p: _Peer, why: str) -> None:
        if p.closed:
            return
        log.debug("%s: peer %d gone (%s)", self.address, p.ident, why)
        p.closed = True
        self._silent.pop(p.ident, None)
        if p.sock is not None:
            try:
                self._selector.unregister(p.sock)
            except (KeyError, ValueError):
                pass  # never registered, or its descriptor is already gone
            try:
                p.sock.close()
            except OSError:
                log.debug("close of peer %d failed", p.ident, exc_info=True)
        elif self._udp_peers.get(p.addr) == p.ident:
            del self._udp_peers[p.addr]
        if self.kind != "tcp":
            # server side: forget it; a client link keeps the closed peer so send() can raise
            self._peers.pop(p.ident, None)

    def _close_client(self, p: _Peer, why: str) -> None:
        """Close (TCP) or forget (UDP) a client that came to us, counted in `clients_closed`."""
        self._counts["clients_closed"] += 1
        log.debug("%s: closing client %d %s: %s", self.address, p.ident, p.addr, why)
        self._drop_peer(p, why)

    def _make_room(self, why: str, silent_only: bool = False) -> bool:
        """Close the client that has been silent longest (no valid frame yet), else (not `silent_only`) the one
        quiet the longest. The udpout target is never chosen. False when there was nobody to close.
        """
        victim = next(iter(self._silent.values()), None)
        if victim is None and not silent_only:
            spoken = [p for p in self._peers.values()
                      if not p.closed and p.valid_s is not None and p.addr != self._udp_target]
            victim = min(spoken, key=lambda p: p.valid_s or 0.0, default=None)
        if victim is None:
            return False
        self._close_client(victim, why)
        return True

    def _expire_silent(self, now: float) -> float:
        """Close the clients that have sent no valid frame within HANDSHAKE_S; seconds until the next expires."""
        while self._silent:
            p = next(iter(self._silent.values()))
            left = p.connected_s + HANDSHAKE_S - now
            if left > 0.0:
                return left
            self._close_client(p, f"no valid MAVLink frame within {HANDSHAKE_S:g} s")
        return math.inf

    def _accept(self, out: list[Received]) -> None:
        assert self._listener is not None
        for _ in range(_ACCEPTS_PER_POLL):
            try:
                sock, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._counts["accept_errors"] += 1
                self._log_accept_error(exc)
                if exc.errno in _ACCEPT_TRANSIENT:
                    continue
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM) and \
                        self._make_room("to free a file descriptor for a new client", silent_only=True):
                    continue
                # nothing to free: the pending connection would wake us at once, again and again;
                # stop watching the listener for a while (the kernel keeps the connections queued)
                self._selector.unregister(self._listener)
                self._listen_paused_until = time.monotonic() + _ACCEPT_PAUSE_S
                return
            try:
                sock.setblocking(False)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError as exc:  # reset before we could take it
                log.debug("%s: new connection from %s failed: %s", self.address, addr, exc)
                sock.close()
                continue
            if sum(1 for p in self._peers.values() if not p.closed) >= MAX_CLIENTS:
                self._make_room(f"{MAX_CLIENTS} clients already connected")
            peer = self._add_peer(sock, addr, came_to_us=True)
            # a client that speaks first is heard at once: under a flood of silent connections it is
            # then past its handshake before the newer ones can push it out
            self._read_tcp(peer, out)

    def _log_accept_error(self, exc: OSError) -> None:
        now = time.monotonic()
        if now - self._accept_logged_s < _ACCEPT_LOG_INTERVAL_S:
            self._accept_unlogged += 1
            return
        more = f" ({self._accept_unlogged} more in the last {now - self._accept_logged_s:.0f} s)" \
            if self._accept_unlogged else ""
        log.warning("%s: cannot accept a connection: %s%s", self.address, exc.strerror or exc, more)
        self._accept_logged_s = now
        self._accept_unlogged = 0
