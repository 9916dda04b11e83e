"""A MAVLink 2 endpoint over one socket (and, listening, the connections it accepted): Link, open_link."""

from __future__ import annotations

import logging
import math
import random
import selectors
import socket
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from logs.topics import Direction
from mission.link.clients import (
    _LISTEN_BACKLOG,
    _LISTENER,
    _TX_BUFFER_LIMIT,
    _UDP,
    Clients,
    _Peer,
    _SignatureCheck,
    _parse_address,
)
from mission.link.mavlink import (
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    Encoder,
    LinkAddressError,
    LinkClosedError,
    LinkError,
    LinkStats,
    Message,
    Outcome,
    Received,
    Tap,
    message,
)
from mission.link.transfer import Receiver, Sender

log = logging.getLogger(__name__)


class Link(Clients, Sender, Receiver):
    """A MAVLink 2 endpoint over one socket (and, for tcpin, the connections it accepted).

    Not thread-safe: use one link from one thread. Every call returns within its `timeout_s`.
    With ``batch=True`` TCP output waits in a buffer until `flush_pending()` or the next `poll()`.
    """

    def __init__(
        self,
        address: str,
        *,
        src_system: int = GCS_SYSTEM_ID,
        src_component: int = GCS_COMPONENT_ID,
        signing_key: bytes | None = None,
        link_id: int = 0,
        loss: float = 0.0,
        seed: int | None = None,
        connect_timeout_s: float = 10.0,
        tap: Tap | None = None,
        tx_buffer_limit_bytes: int = _TX_BUFFER_LIMIT,
        batch: bool = False,
    ):
        if not 0.0 <= loss <= 1.0:
            raise LinkAddressError(f"loss: expected a probability in [0, 1], found {loss!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise LinkAddressError(f"signing key: expected 32 bytes, found {len(signing_key)}")
        self.kind, host, port = _parse_address(address)
        self._signing_key = signing_key
        self._tx_limit = int(tx_buffer_limit_bytes)
        # batch: TCP output is queued by send() and written by flush_pending() (or the next poll):
        # one system call per burst instead of one per packet
        self._batch = bool(batch)
        self._encoder = Encoder(src_system, src_component, signing_key, link_id)
        self._signature = _SignatureCheck(signing_key) if signing_key is not None else None
        self._loss = float(loss)
        # separate streams so the pattern of drops on one side does not depend on the other's traffic
        self._rng_tx = random.Random(f"{seed}:tx")
        self._rng_rx = random.Random(f"{seed}:rx")
        self._taps: list[Tap] = [tap] if tap is not None else []
        self._subscribers: list[Callable[[Message], None]] = []
        self._peers: dict[int, _Peer] = {}
        self._udp_peers: dict[Any, int] = {}
        self._udp_target: Any = None
        self._next_peer = 1
        self._inbox: deque[Received] = deque()
        self._last: dict[str, Message] = {}
        self._counts = dict.fromkeys(
            ("sent", "received", "dropped_tx", "dropped_rx", "signature_rejected", "bad_packets",
             "bytes_sent", "bytes_received", "tx_overflow_bytes", "clients_closed", "accept_errors"), 0)
        self._closed = False
        self._listener: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._selector = selectors.DefaultSelector()
        # peers that came to us and have sent no valid frame yet, oldest first (closed after HANDSHAKE_S)
        self._silent: dict[int, _Peer] = {}
        self._new_peers: list[int] = []
        self._listen_paused_until: float | None = None
        self._accept_logged_s = -math.inf
        self._accept_unlogged = 0
        try:
            if self.kind == "tcp":
                sock = self._connect_tcp(host, port, connect_timeout_s)
                self._add_peer(sock, (host, port))
                self.address = f"tcp:{host}:{port}"
            elif self.kind == "tcpin":
                lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                lsock.bind((host, port))
                lsock.listen(_LISTEN_BACKLOG)
                lsock.setblocking(False)
                self._listener = lsock
                self._selector.register(lsock, selectors.EVENT_READ, _LISTENER)
                self.address = f"tcp:{host}:{lsock.getsockname()[1]}"
            elif self.kind == "udpin":
                usock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                usock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                usock.bind((host, port))
                usock.setblocking(False)
                self._udp = usock
                self._selector.register(usock, selectors.EVENT_READ, _UDP)
                self.address = f"udpin:{host}:{usock.getsockname()[1]}"
            else:  # udpout
                usock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                usock.setblocking(False)
                self._udp = usock
                self._selector.register(usock, selectors.EVENT_READ, _UDP)
                target = (socket.gethostbyname(host), port)
                self._udp_target = target  # never forgotten, however many others send
                self._udp_peers[target] = self._new_peer(None, target).ident
                self.address = f"udpout:{host}:{port}"
        except OSError as exc:
            self.close()
            raise LinkError(f"cannot open {address}: {exc}") from exc

    # -- opening -------------------------------------------------------------------------------

    @staticmethod
    def _connect_tcp(host: str, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.settimeout(max(0.05, min(1.0, deadline - time.monotonic())))
            try:
                sock.connect((host, port))
            except OSError:
                sock.close()
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.05)
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return sock

    # -- public API ------------------------------------------------------------------------------

    @property
    def src_system(self) -> int:
        return self._encoder.src_system

    @property
    def src_component(self) -> int:
        return self._encoder.src_component

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def signing(self) -> bool:
        """True when outgoing packets are signed and incoming ones must be."""
        return self._signing_key is not None

    def peer_ids(self) -> list[int]:
        """The ids of the peers currently connected (TCP) or heard from / sent to (UDP)."""
        return [p.ident for p in self._peers.values() if not p.closed]

    def take_new_peers(self) -> list[int]:
        """The ids of the clients that connected (or, UDP, were first heard) since the last call."""
        new, self._new_peers = self._new_peers, []
        return [i for i in new if i in self._peers]

    def add_tap(self, tap: Tap) -> None:
        """Call `tap(PacketRecord)` for every packet sent or received from now on."""
        self._taps.append(tap)

    def subscribe(self, callback: Callable[[Message], None]) -> None:
        """Call `callback(msg)` for every message delivered, before it is queued for `recv`."""
        self._subscribers.append(callback)

    def last(self, name: str) -> Message | None:
        """The latest delivered message of type `name`, or None."""
        return self._last.get(name)

    def stats(self) -> LinkStats:
        """A snapshot of the link's counters."""
        return LinkStats(peers=len(self.peer_ids()), **self._counts)

    def send(self, msg: Message, peer: int | None = None) -> bytes:
        """Encode `msg` and write it to `peer` (an id from `Received.peer` or `peer_ids`) or to every peer; returns the bytes.

        A packet dropped by the simulated loss is still encoded (and tapped as "dropped").
        Raises LinkClosedError when this is a client link whose remote end has closed.
        """
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        raw = self._encoder.encode(msg)
        self._counts["sent"] += 1
        dropped = self._loss > 0.0 and self._rng_tx.random() < self._loss
        if self._taps:
            self._tap(Direction.TX, Outcome.DROPPED if dropped else Outcome.OK, raw, msg, peer or 0)
        if dropped:
            self._counts["dropped_tx"] += 1
            return raw
        self._write(raw, peer)
        return raw

    def send_message(self, name: str, peer: int | None = None, **fields: Any) -> bytes:
        """Build the message `name` from `fields` (see `message`) and send it.

        Without taps, the streamed messages are packed straight from `fields` (no message object),
        the same bytes as `send(message(name, **fields))` at about half the cost.
        """
        if not self._taps and not self._closed:
            raw = self._encoder.encode_values(name, fields)
            if raw is not None:
                self._counts["sent"] += 1
                if self._loss > 0.0 and self._rng_tx.random() < self._loss:
                    self._counts["dropped_tx"] += 1
                    return raw
                self._write(raw, peer)
                return raw
        return self.send(message(name, **fields), peer=peer)

    def send_bytes(self, raw: bytes, peer: int | None = None) -> None:
        """Write raw bytes as they are (no encoding, no loss): for fuzzing and relays."""
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        self._write(bytes(raw), peer)

    def poll(self, timeout_s: float = 0.0) -> list[Message]:
        """Read what has arrived (waiting at most `timeout_s` when nothing is queued); return new messages.

        Messages left queued by `recv` come first. Subscribers and `last` see every message.
        """
        return [r.msg for r in self.receive(timeout_s)]

    def receive(self, timeout_s: float = 0.0) -> list[Received]:
        """`poll`, each message with the peer it came from and whether it was signed."""
        out = list(self._inbox)
        self._inbox.clear()
        out.extend(self._read(0.0 if out else timeout_s))
        return out

    def flush_pending(self) -> None:
        """Write what `send` queued (batch mode) as far as the sockets take it now, without waiting."""
        for p in list(self._peers.values()):
            if p.txbuf:
                self._flush_peer(p)

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Wait until pending TCP output is written (at most `timeout_s`); True when all was written."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            pending = [p for p in self._peers.values() if p.txbuf and p.sock is not None and not p.closed]
            if not pending:
                return True
            for p in pending:
                self._flush_peer(p)
            if time.monotonic() >= deadline:
                return False
            socks = [p.sock for p in pending if p.txbuf and not p.closed]
            if socks:
                with selectors.DefaultSelector() as sel:
                    for sock in socks:
                        sel.register(sock, selectors.EVENT_WRITE)
                    sel.select(min(0.05, max(0.0, deadline - time.monotonic())))

    def fileno_list(self) -> list[int]:
        """The file descriptors to wait on (for `select_links` over several links)."""
        fds = [p.sock.fileno() for p in self._peers.values() if p.sock is not None and not p.closed]
        if self._listener is not None and self._listen_paused_until is None:
            fds.append(self._listener.fileno())
        if self._udp is not None:
            fds.append(self._udp.fileno())
        return fds

    def close(self) -> None:
        """Close every socket of the link (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for p in self._peers.values():
            if p.sock is not None:
                try:
                    p.sock.close()
                except OSError:
                    log.debug("closing peer %d failed", p.ident, exc_info=True)
            p.closed = True
        for s in (self._listener, self._udp):
            if s is not None:
                s.close()
        self._selector.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_link(address: str, **kwargs: Any) -> Link:
    """Open a link (see `Link` for the keyword options: src_system, signing_key, loss, seed, tap, ...)."""
    return Link(address, **kwargs)


def select_links(links: Sequence[Link], timeout_s: float) -> None:
    """Wait at most `timeout_s` until any of `links` has something to read."""
    fds = {fd for ln in links if not ln.closed for fd in ln.fileno_list()}
    if not fds:
        time.sleep(max(0.0, timeout_s))
        return
    with selectors.DefaultSelector() as sel:  # epoll: descriptors above 1024 are fine
        for fd in fds:
            sel.register(fd, selectors.EVENT_READ)
        sel.select(max(0.0, timeout_s))
