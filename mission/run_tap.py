"""What avops run's vehicle links carry: each packet recorded (and each vehicle's fixes and states from it) and copied to a UDP address."""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable

from logs.recorder import Recorder
from mission import link as mavlink
from mission.dispatch import Dispatcher
from mission.errors import MissionError
from mission.executive import Executive


GPS_FIX_3D = 3  # GPS_RAW_INT.fix_type (MAVLink's GPS_FIX_TYPE_3D_FIX): a position to record


class Forwarder:
    """Copies every MAVLink packet the vehicles send to a UDP address (QGroundControl, MAVProxy)."""

    def __init__(self, address: str):
        kind, _, rest = address.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in ("udp", "udpout") or not host or not port.isdigit():
            raise MissionError(f"--mavlink-out: expected udp:HOST:PORT, found {address!r}")
        self.target = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, raw: bytes) -> None:
        """Copy one packet; a send that fails is dropped (the ground station may not listen yet)."""
        with contextlib.suppress(OSError):
            self.sock.sendto(raw, self.target)

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class LinkTap:
    """Records every packet of the run's links (MAVLink, and from ATTITUDE and GLOBAL_POSITION_INT each vehicle's fix
    and state) and forwards what the vehicles send; keeps each vehicle's boot time, its mission clock's source."""

    def __init__(self, recorder: Recorder, forwarder: Forwarder | None, mission_time_s: Callable[[str], float]) -> None:
        self.recorder = recorder
        self.forwarder = forwarder
        self._mission_time_s = mission_time_s
        self.system_ids: dict[str, int] = {}  # each vehicle's autopilot's MAVLink system id (the SITL's are all 1)
        self.dispatcher: Dispatcher | None = None  # set once connected: the states recorded with each fix
        self.executive: Executive | None = None  # set once made: who was heard, who holds
        self.boot_s: dict[str, float] = {}  # each vehicle's latest time_boot_ms, in seconds
        self._attitude: dict[str, dict[str, float]] = {}
        self._gps_fixed: dict[str, bool] = {}  # per vehicle: its latest GPS_RAW_INT has a 3D fix
        self.record_s = 0.0  # wall seconds spent here

    def on_packet(self, name: str, rec: mavlink.PacketRecord) -> None:
        """The dispatcher's tap: one packet `rec` on vehicle `name`'s link, sent or received."""
        start = time.perf_counter()
        incoming = rec.direction is mavlink.Direction.RX
        sysid = self.system_ids.get(name)
        if sysid is None or incoming and rec.src_system != sysid:
            return  # before its heartbeat, or another system on its link
        if incoming and self.executive is not None:
            self.executive.heard(name)
        if incoming and self.forwarder is not None:
            self.forwarder.send(rec.raw)
        if incoming and "time_boot_ms" in rec.fields:
            self.boot_s[name] = rec.fields["time_boot_ms"] / 1000.0
        t = self._mission_time_s(name)
        r = self.recorder
        if r.closed:
            return
        r.mavlink(name, t, "rx" if incoming else "tx", rec.raw, rec.name, rec.fields)
        if incoming and rec.name == "ATTITUDE":
            f = rec.fields
            self._attitude[name] = {"roll_rad": f["roll"], "pitch_rad": f["pitch"], "yaw_rad": f["yaw"]}
        elif incoming and rec.name == "GPS_RAW_INT":
            self._gps_fixed[name] = rec.fields["fix_type"] >= GPS_FIX_3D
        elif incoming and rec.name == "GLOBAL_POSITION_INT" and self._gps_fixed.get(name, False):
            # before its GPS has a 3D fix an autopilot's position is no fix (the packet is kept): ArduPlane SITL reports
            # dead reckoning from 0 N 0 E until then, which added 14 953 km to each plane's flown distance
            f = rec.fields
            hdg = f.get("hdg", 65535)
            r.fix(name, t, f["lat"] / 1e7, f["lon"] / 1e7, f["alt"] / 1000.0,
                  heading_rad=None if hdg == 65535 else math.radians(hdg / 100.0))
            if self.dispatcher is not None:
                st = self.dispatcher.state(name)
                state = {"airspeed_m_s": _finite(st.airspeed_m_s), "groundspeed_m_s": _finite(st.groundspeed_m_s),
                         "alt_m": f["alt"] / 1000.0, "mode": st.mode_name, "armed": st.armed,
                         "mission_item": st.current_seq, "terminated": st.terminated,
                         "holding": bool(self.executive and self.executive.tracks.get(name) and self.executive.tracks[name].holding)}
                state.update(self._attitude.get(name, {}))
                r.state(name, t, state)
        self.record_s += time.perf_counter() - start


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None
