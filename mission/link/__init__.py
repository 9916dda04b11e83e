"""MAVLink 2 links over TCP and UDP (a facade: pymavlink's one wrapper in mavlink.py, the sockets beside it).

The parts, each importing only those before it: `mavlink.py` (the only pymavlink import: constants, MavCmd,
PlaneMode, the message factory, the encoder, the parser), `views.py` (the typed views of the messages avops
reads), `clients.py` (peers, the handshake
deadline, room for clients, signature checks), `transfer.py` (writing, reading, parsing, loss, taps),
`endpoint.py` (`Link`, `open_link`, `select_links`).

Everything else in avops talks MAVLink through this module:

- `open_link(address, ...)` opens a `Link`: ``tcp:HOST:PORT`` (client), ``tcpin:HOST:PORT`` (listen;
  port 0 picks a free port, see `Link.address`), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (bind and
  answer whoever sends), ``udpout:HOST:PORT`` (send there, read the answers on the same socket).
- `message(name, **fields)` builds a message object by its MAVLink name (missing fields are zero);
  `Link.send` encodes it as MAVLink 2 (signed when a key is set) and writes it to every peer.
- `Link.poll(timeout_s)` reads what has arrived without blocking longer than `timeout_s`, and
  returns the decoded messages (pymavlink message objects: ``msg.get_type()``, ``msg.seq``, ...);
  `Link.receive(timeout_s)` returns them as `Received` (the message, the peer it came from, signed or not).
  `Link.recv_match` waits for one message of given types, bounded in time.
- The MAVLink constants avops uses are re-exported here, imported by name from pymavlink's MAVLink 2
  dialect (``link.MAV_CMD_NAV_WAYPOINT``, ``link.MAV_MISSION_ACCEPTED``, ...), so no other module imports pymavlink.
- A tap (`Link.add_tap`) sees every packet sent and received, as raw bytes plus decoded name and
  fields (`PacketRecord`), including those dropped by the simulated loss, rejected for their
  signature or unparseable: the logs recorder records them.
- `view_of(msg)` (`VIEWS`, by message name) reads a message avops reads as its typed view, units in the names and
  the wire's scaled integers converted once: `HeartbeatView`, `PositionView`, `MissionItemView`, `CommandView`,
  `CommandAckView`, ...; the ground side and the simulated autopilot read messages only through them.
- Helpers: `fields_of(msg)`, `enum_name("MAV_CMD", 16)`,
  `mode_name(10)`, `PlaneMode`, `parse_signing_key(hex)`, `select_links(links, timeout_s)`,
  `decode_packets(raw)`, `message_names()`, `Encoder` (bytes without a socket), `LinkStats`.
- ``Link(..., batch=True)`` queues TCP output until `flush_pending()` / the next `poll()` (one
  system call per burst: the simulated vehicles use it); `loss`/`seed` simulate a lossy radio.

Signing follows the MAVLink 2 spec (SHA-256, 48-bit signature, 10 us timestamps since 2015-01-01);
with a key set, unsigned and wrongly signed packets are not delivered: they are counted
(`LinkStats.signature_rejected`), logged and shown to taps with outcome "rejected". The last accepted
timestamp is kept per stream (link id, system id, component id) for the whole link, across its
connections: a packet not newer than its stream's last is rejected (a replay), as is one more than
`SIGNING_WINDOW_S` ahead of this machine's clock, or a new stream's first packet that far behind it.

A listening link (tcpin) waits with `selectors` (epoll: no 1024-descriptor bound), serves at most
`MAX_CLIENTS` connections, closes one that sends no valid MAVLink frame within `HANDSHAKE_S` of
connecting, and when full closes the oldest such silent one (else the one quiet the longest) to admit
a new client. Accept errors (EMFILE...) free a descriptor that way or pause accepting briefly, and are
logged at most once per `_ACCEPT_LOG_INTERVAL_S`. A udpin link remembers at most `MAX_CLIENTS` senders.
"""

from mission.link.mavlink import *  # noqa: F403 - pymavlink's wrapper: constants, MavCmd, messages, encoder
from mission.link.views import *  # noqa: F403 - the typed views of the messages avops reads
from mission.link.clients import HANDSHAKE_S, MAX_CLIENTS, SIGNING_WINDOW_S  # noqa: F401
from mission.link.endpoint import Link, open_link, select_links  # noqa: F401
