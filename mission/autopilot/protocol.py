"""MAVLink's mission micro-service as ArduPilot answers it: upload, download, clear, set-current, ACK codes."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from typing import Any

from mission import link
from mission.errors import MissionError
from mission.items import MissionItem

log = logging.getLogger(__name__)

MAX_MISSION_ITEMS = 700  # ArduPilot on a board with 16 kB of mission storage holds 724
MISSION_RETRY_DEFAULT_S = 0.1  # wall seconds between re-requests of a missing item
MISSION_TIMEOUT_DEFAULT_S = 8.0  # wall seconds without progress before an upload is cancelled
RESEND_ACK_WINDOW_S = 10.0  # a re-sent last item within this is answered with the final ACK again
STALE_UPLOAD_S = 1.0  # wall seconds without progress after which another client's MISSION_COUNT takes over

NAV_COMMANDS = {
    link.MavCmd.NAV_WAYPOINT, link.MavCmd.NAV_LOITER_UNLIM, link.MavCmd.NAV_LOITER_TIME,
    link.MavCmd.NAV_LOITER_TURNS, link.MavCmd.NAV_TAKEOFF, link.MavCmd.NAV_RETURN_TO_LAUNCH,
}
DO_COMMANDS = {link.MavCmd.DO_CHANGE_SPEED, link.MavCmd.DO_JUMP, link.MavCmd.DO_FLIGHTTERMINATION}
SUPPORTED_COMMANDS = NAV_COMMANDS | DO_COMMANDS
LOCATION_FRAMES = {
    link.MAV_FRAME_GLOBAL, link.MAV_FRAME_GLOBAL_RELATIVE_ALT, link.MAV_FRAME_GLOBAL_INT,
    link.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
RELATIVE_FRAMES = {link.MAV_FRAME_GLOBAL_RELATIVE_ALT, link.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
MISSION_FRAMES = LOCATION_FRAMES | {link.MAV_FRAME_MISSION}


Send = Callable[[Any, int | None], None]  # (message, peer or None for all)


@dataclasses.dataclass
class _Upload:
    peer: int
    src: tuple[int, int]
    count: int
    mission_type: int
    items: list[MissionItem]
    expected: int
    last_request_wall_s: float
    last_progress_wall_s: float
    int_items: bool = True


class MissionProtocol:
    """MAVLink's mission micro-service as ArduPilot answers it, for the MISSION list (fence/rally are empty).

    Upload: MISSION_COUNT -> MISSION_REQUEST_INT (re-sent every `retry_s` wall seconds until the item
    comes) -> MISSION_ITEM_INT or MISSION_ITEM -> ... -> MISSION_ACK. The new mission replaces the old
    one only when complete (a failed upload keeps the old mission). Item 0 is home: it is stored as
    sent but always read back as the current home (ArduPilot). Download: MISSION_REQUEST_LIST ->
    MISSION_COUNT, then MISSION_REQUEST_INT -> MISSION_ITEM_INT, MISSION_REQUEST -> MISSION_ITEM.
    MISSION_CLEAR_ALL keeps only home; MISSION_SET_CURRENT moves the current item.

    ACK codes: ACCEPTED; NO_SPACE (count > MAX_MISSION_ITEMS); UNSUPPORTED (a fence/rally upload, a
    command this vehicle cannot fly); UNSUPPORTED_FRAME; INVALID_PARAM5_X / INVALID_PARAM6_Y (latitude
    or longitude out of range); INVALID_PARAM1..4 (NaN or infinite where a number is needed);
    INVALID_SEQUENCE (a download request past the end); DENIED (an upload while another client's is
    in progress and has progressed within STALE_UPLOAD_S, or the vehicle is expended);
    OPERATION_CANCELLED (no progress for `timeout_s`, or a stale upload taken over by another client).
    Items out of sequence during an upload are ignored and the expected one re-requested (under
    loss, duplicates are normal).
    """

    def __init__(self, sysid: int, compid: int, send: Send, home_item: Callable[[], MissionItem],
                 on_changed: Callable[[], None], retry_s: float = MISSION_RETRY_DEFAULT_S,
                 timeout_s: float = MISSION_TIMEOUT_DEFAULT_S):
        self.sysid = sysid
        self.compid = compid
        self._send = send
        self._home_item = home_item
        self._on_changed = on_changed
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.items: list[MissionItem] = [home_item()]
        self.current_seq = 0
        self.upload: _Upload | None = None
        self.denied = False  # set by the vehicle when expended
        self._last_done: tuple[int, tuple[int, int], int, float] | None = None  # peer, src, count, wall
        self.uploads_accepted = 0
        self.uploads_failed = 0
        self.ignored_items = 0

    # -- helpers -----------------------------------------------------------------------------

    @property
    def count(self) -> int:
        return len(self.items)

    def _ack(self, peer: int | None, src: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(link.message("MISSION_ACK", target_system=src[0], target_component=src[1], type=result,
                                mission_type=mission_type), peer)

    def _request(self, up: _Upload) -> None:
        name = "MISSION_REQUEST_INT"
        self._send(link.message(name, target_system=up.src[0], target_component=up.src[1], seq=up.expected,
                                mission_type=up.mission_type), up.peer)

    def item_for_download(self, seq: int) -> MissionItem:
        """Item `seq` as it reads back: home for 0, `current` set on the current item."""
        item = self._home_item() if seq == 0 else self.items[seq]
        return dataclasses.replace(item, seq=seq, current=1 if seq == self.current_seq else 0)

    # -- entry points ----------------------------------------------------------------------------

    def handle(self, msg: Any, peer: int, now_wall_s: float) -> bool:
        """Handle a mission-protocol message addressed to us from link peer `peer`; True if it was one."""
        mtype = msg.get_type()
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            return False
        handler(self, link.VIEWS[mtype](msg), peer, (msg.get_srcSystem(), msg.get_srcComponent()), now_wall_s)
        return True

    def tick(self, now_wall_s: float) -> None:
        """Re-request a missing item, or cancel an upload that has made no progress for too long."""
        up = self.upload
        if up is None:
            return
        if now_wall_s - up.last_progress_wall_s > self.timeout_s:
            log.info("mission upload from %s cancelled: no item %d for %.1f s", up.src, up.expected, self.timeout_s)
            self._ack(up.peer, up.src, link.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
            self.uploads_failed += 1
            return
        if now_wall_s - up.last_request_wall_s >= self.retry_s:
            up.last_request_wall_s = now_wall_s
            self._request(up)

    # -- handlers --------------------------------------------------------------------------------

    def _on_count(self, msg: link.MissionCountView, peer: int, src: tuple[int, int], now: float) -> None:
        count, mtype = msg.count, msg.mission_type
        if self.denied:
            self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)
            return
        up = self.upload
        if up is not None and (up.peer, up.src) != (peer, src):
            if now - up.last_progress_wall_s < STALE_UPLOAD_S:
                self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)  # another client is uploading
                return
            # a client that went quiet must not lock the others out until the timeout
            log.info("mission upload from %s dropped: stale, %s starts one", up.src, src)
            self._ack(up.peer, up.src, link.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
            self.uploads_failed += 1
        if mtype != link.MAV_MISSION_TYPE_MISSION:
            # no fence or rally points on this vehicle: an empty list is fine, anything else is not
            self._ack(peer, src, link.MAV_MISSION_ACCEPTED if count == 0 else link.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > MAX_MISSION_ITEMS:
            self.upload = None
            self._ack(peer, src, link.MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            self.upload = None
            self._replace([self._home_item()])
            self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)
            return
        self.upload = _Upload(peer=peer, src=src, count=count, mission_type=mtype, items=[], expected=0,
                              last_request_wall_s=now, last_progress_wall_s=now)
        self._request(self.upload)

    def _on_item(self, msg: link.MissionItemView, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = msg.mission_type
        up = self.upload
        seq = msg.seq
        if up is None or (up.peer, up.src) != (peer, src) or mtype != up.mission_type:
            done = self._last_done
            if (done is not None and done[0] == peer and done[1] == src and seq == done[2] - 1
                    and now - done[3] < RESEND_ACK_WINDOW_S):
                # the client did not hear our final ACK and sent the last item again
                self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)
            else:
                self.ignored_items += 1
            return
        if seq != up.expected:
            self.ignored_items += 1
            up.last_request_wall_s = now
            self._request(up)
            return
        result, item = self._convert(msg)
        if result != link.MAV_MISSION_ACCEPTED:
            log.info("mission upload from %s: item %d rejected with %s", src, seq,
                     link.enum_name("MAV_MISSION_RESULT", result))
            self._ack(peer, src, result, mtype)
            self.upload = None
            self.uploads_failed += 1
            return
        assert item is not None
        up.items.append(item)
        up.expected += 1
        up.last_progress_wall_s = now
        up.last_request_wall_s = now
        if up.expected < up.count:
            self._request(up)
            return
        self.upload = None
        self._replace(up.items)
        self._last_done = (peer, src, up.count, now)
        self.uploads_accepted += 1
        self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)

    def _convert(self, msg: link.MissionItemView) -> tuple[int, MissionItem | None]:
        """Validate a MISSION_ITEM(_INT) and convert it to the stored (int) form."""
        frame, command, params, seq = msg.frame, msg.command, msg.params, msg.seq
        codes = (link.MAV_MISSION_INVALID_PARAM1, link.MAV_MISSION_INVALID_PARAM2,
                 link.MAV_MISSION_INVALID_PARAM3, link.MAV_MISSION_INVALID_PARAM4)
        if seq != 0 and command not in SUPPORTED_COMMANDS:
            return link.MAV_MISSION_UNSUPPORTED, None
        if frame not in MISSION_FRAMES:
            return link.MAV_MISSION_UNSUPPORTED_FRAME, None
        for i, p in enumerate(params):
            if math.isinf(p):
                return codes[i], None
        # MISSION_ITEM carries degrees as float (infinite or NaN, maybe); ArduPilot stores 1e-7 degree integers
        if not (math.isfinite(msg.x_e7) and math.isfinite(msg.y_e7)):
            return (link.MAV_MISSION_INVALID_PARAM5_X if not math.isfinite(msg.x_e7)
                    else link.MAV_MISSION_INVALID_PARAM6_Y), None
        x, y = round(msg.x_e7), round(msg.y_e7)
        z = msg.z
        if command in NAV_COMMANDS and command != link.MavCmd.NAV_RETURN_TO_LAUNCH or seq == 0:
            if not -900_000_000 <= x <= 900_000_000:
                return link.MAV_MISSION_INVALID_PARAM5_X, None
            if not -1_800_000_000 <= y <= 1_800_000_000:
                return link.MAV_MISSION_INVALID_PARAM6_Y, None
            if not math.isfinite(z):
                return link.MAV_MISSION_INVALID_PARAM7, None
        if not math.isfinite(z) and not math.isnan(z):
            return link.MAV_MISSION_INVALID_PARAM7, None
        if command == link.MavCmd.DO_JUMP and not (math.isfinite(params[0]) and 0 <= params[0] < 65536):
            return link.MAV_MISSION_INVALID_PARAM1, None
        if command == link.MavCmd.NAV_LOITER_TIME and not (math.isfinite(params[0]) and params[0] >= 0):
            return link.MAV_MISSION_INVALID_PARAM1, None
        if command == link.MavCmd.NAV_LOITER_TURNS and not (math.isfinite(params[0]) and params[0] >= 0):
            return link.MAV_MISSION_INVALID_PARAM1, None
        try:
            item = MissionItem(seq=seq, frame=frame, command=command, current=msg.current,
                               autocontinue=msg.autocontinue, param1=params[0], param2=params[1],
                               param3=params[2], param4=params[3], x=x, y=y, z=z, mission_type=msg.mission_type)
        except MissionError as exc:
            log.info("mission item %d rejected: %s", seq, exc)
            return link.MAV_MISSION_INVALID, None
        return link.MAV_MISSION_ACCEPTED, item

    def _replace(self, items: list[MissionItem]) -> None:
        self.items = items
        if self.current_seq >= len(items):
            self.current_seq = 0
        self._on_changed()

    def _on_request_list(self, msg: link.MissionListView, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = msg.mission_type
        count = self.count if mtype == link.MAV_MISSION_TYPE_MISSION else 0
        self._send(link.message("MISSION_COUNT", target_system=src[0], target_component=src[1], count=count,
                                mission_type=mtype), peer)

    def _on_request(self, msg: link.MissionRequestView, peer: int, src: tuple[int, int], now: float) -> None:
        mtype, seq = msg.mission_type, msg.seq
        if mtype != link.MAV_MISSION_TYPE_MISSION or not 0 <= seq < self.count:
            self._ack(peer, src, link.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = self.item_for_download(seq)
        fields = dict(target_system=src[0], target_component=src[1], seq=seq, frame=item.frame,
                      command=item.command, current=item.current, autocontinue=item.autocontinue,
                      param1=item.param1, param2=item.param2, param3=item.param3, param4=item.param4, z=item.z,
                      mission_type=mtype)
        if msg.int_items:
            self._send(link.message("MISSION_ITEM_INT", x=item.x, y=item.y, **fields), peer)
        else:
            self._send(link.message("MISSION_ITEM", x=item.x / 1e7, y=item.y / 1e7, **fields), peer)

    def _on_clear_all(self, msg: link.MissionListView, peer: int, src: tuple[int, int], now: float) -> None:
        mtype = msg.mission_type
        if self.denied:
            self._ack(peer, src, link.MAV_MISSION_DENIED, mtype)
            return
        if mtype == link.MAV_MISSION_TYPE_MISSION or mtype == link.MAV_MISSION_TYPE_ALL:
            self.upload = None
            self._replace([self._home_item()])
        self._ack(peer, src, link.MAV_MISSION_ACCEPTED, mtype)

    def _on_set_current(self, msg: link.MissionSeqView, peer: int, src: tuple[int, int], now: float) -> None:
        self.set_current(msg.seq)

    def set_current(self, seq: int) -> bool:
        """Make `seq` the current item (False when out of range; the caller reports it)."""
        if not 0 <= seq < self.count:
            return False
        self.current_seq = seq
        self._on_changed()
        return True

    def _on_ack(self, msg: link.MissionAckView, peer: int, src: tuple[int, int], now: float) -> None:
        # the end of a download; nothing to do
        return

    _HANDLERS = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
        "MISSION_ACK": _on_ack,
    }
