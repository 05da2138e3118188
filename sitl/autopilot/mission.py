"""Mission storage and the server side of the MAVLink mission protocol.

This mirrors ArduPilot's ``MissionItemProtocol`` (``libraries/GCS_MAVLink/
MissionItemProtocol.cpp``) and ``MissionItemProtocol_Waypoints`` exactly:

* uploads are driven by ``MISSION_REQUEST`` (id 40, not ``_INT``), re-sent
  after 1 s without an item, cancelled (``MAV_MISSION_OPERATION_CANCELLED`` +
  "Mission upload timeout") after 8 s without an accepted item;
* a wrong ``seq`` gets ``MAV_MISSION_INVALID_SEQUENCE`` and the transfer goes
  on; another sysid/compid gets ``MAV_MISSION_DENIED``; ``count > max`` gets
  ``MAV_MISSION_NO_SPACE`` (max is 0 at boot, before ``AP_Mission::init``);
  ``MISSION_COUNT`` truncates the stored mission;
  ``count == 0`` completes at once; items are written as they arrive (not
  atomic, as on ArduPilot);
* seq 0 of the waypoint mission is home: reading it returns the vehicle's
  home, writing it stores a placeholder;
* downloads answer ``MISSION_REQUEST_INT`` with ``MISSION_ITEM_INT`` and the
  legacy ``MISSION_REQUEST`` with ``MISSION_ITEM`` (plus a one-off warning);
  a download during an upload is ``DENIED``.

All times are simulated seconds. The classes are sans-I/O: they call the
``send(chan, msg)`` and ``text(severity, text, chan)`` callbacks they are given.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger(__name__)

MISSION, FENCE, RALLY = 0, 1, 2  # MAV_MISSION_TYPE
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE = 0, 1, 2, 3, 4
INVALID_PARAM5_X, INVALID_PARAM6_Y = 10, 11
INVALID_SEQUENCE, DENIED, OPERATION_CANCELLED = 13, 14, 15

UPLOAD_TIMEOUT_S = 8.0  # MissionItemProtocol.h upload_timeout_ms
REQUEST_RESEND_S = 1.0  # MissionItemProtocol::update wp_recv_timeout_ms
MAX_MISSION_ITEMS = 700
MAX_FENCE_ITEMS = 84
MAX_RALLY_ITEMS = 20

SEV_WARNING, SEV_INFO, SEV_CRITICAL = 4, 6, 2

GLOBAL_FRAMES = {0, 2, 3, 10, 5, 6, 11}  # MAV_FRAME_MISSION counts as absolute (AP_Mission)
INT_TO_PLAIN_FRAME = {5: 0, 6: 3, 11: 10}

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT, NAV_DELAY = 20, 21, 22, 82, 93
DO_JUMP, DO_CHANGE_SPEED, DO_SET_REVERSE, DO_SET_CAM_TRIGG_DIST = 177, 178, 194, 206

# Commands stored with a location (``AP_Mission::stored_in_location``); the frame must be global.
LOCATION_CMDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 189, 191, 201, 84, 85, 94})
FENCE_RALLY_LOCATION_CMDS = frozenset({5000, 5001, 5002, 5003, 5100})
NAV_CMDS = frozenset({16, 17, 18, 19, 20, 21, 22, 30, 31, 82, 84, 85, 92, 93, 94, 42702, 42703})
# Mission commands AP_Mission::mavlink_int_to_mission_cmd accepts (others: UNSUPPORTED).
MISSION_CMDS = NAV_CMDS | frozenset({
    112, 113, 114, 115, 176, 177, 178, 179, 181, 182, 183, 184, 189, 191, 194, 195, 197, 201, 202,
    203, 205, 206, 207, 208, 211, 212, 214, 215, 216, 218, 222, 223, 600, 601, 1000, 2000, 2001,
    2500, 2501, 3000, 42600,
})
FENCE_CMDS = frozenset({5000, 5001, 5002, 5003, 5004})
RALLY_CMDS = frozenset({5100})


@dataclasses.dataclass(frozen=True)
class Item:
    """A stored mission item (what ArduPilot keeps of a MISSION_ITEM_INT)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # lat degE7 (or raw int for non-location commands)
    y: int = 0  # lon degE7
    z: float = 0.0

    @property
    def lat_deg(self) -> float:
        """Latitude in degrees."""
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        """Longitude in degrees."""
        return self.y * 1e-7


def _f32(v: float) -> float:
    return float(np.float32(v))


def _legacy_xy(msg: Any) -> tuple[int, int] | int:
    """MISSION_ITEM x/y -> int (float32 maths, ``convert_MISSION_ITEM_to_MISSION_ITEM_INT``)."""
    if int(msg.command) in (202, 203):
        return int(msg.x), int(msg.y)
    if not -90.0 <= msg.x <= 90.0:
        return INVALID_PARAM5_X
    if not -180.0 <= msg.y <= 180.0:
        return INVALID_PARAM6_Y
    return int(np.float32(msg.x) * np.float32(1e7)), int(np.float32(msg.y) * np.float32(1e7))


def item_from_msg(msg: Any) -> tuple[Item | None, int]:
    """Convert a MISSION_ITEM(_INT) message to an :class:`Item` and a MAV_MISSION_RESULT.

    Mirrors ``AP_Mission::mavlink_int_to_mission_cmd`` checks: unknown commands
    are ``UNSUPPORTED``, non-global frames on location commands
    ``UNSUPPORTED_FRAME``, out-of-range coordinates ``INVALID_PARAM5_X/6_Y``.
    """
    if msg.get_type() == "MISSION_ITEM":
        xy = _legacy_xy(msg)
        if isinstance(xy, int):
            return None, xy
        x, y = xy
    else:
        x, y = int(msg.x), int(msg.y)
    cmd = int(msg.command)
    mtype = int(getattr(msg, "mission_type", 0))
    allowed = {MISSION: MISSION_CMDS, FENCE: FENCE_CMDS, RALLY: RALLY_CMDS}.get(mtype, frozenset())
    if cmd not in allowed:
        return None, UNSUPPORTED
    frame = int(msg.frame)
    located = cmd in LOCATION_CMDS or cmd in FENCE_RALLY_LOCATION_CMDS
    if located:
        if abs(x) > 900000000:
            return None, INVALID_PARAM5_X
        if abs(y) > 1800000000:
            return None, INVALID_PARAM6_Y
        if frame not in GLOBAL_FRAMES:
            return None, UNSUPPORTED_FRAME
    item = Item(cmd, frame, _f32(msg.param1), _f32(msg.param2), _f32(msg.param3),
                _f32(msg.param4), x, y, _f32(msg.z))
    return item, ACCEPTED


def _u16(v: float) -> float:
    return float(int(v) & 0xFFFF) if v >= 0 else 0.0


def _stored_params(item: Item) -> tuple[float, float, float, float]:
    """The params ``AP_Mission::mission_cmd_to_mavlink_int`` gives back (copter/rover build)."""
    c, p1, p2, p3, p4 = item.command, item.param1, item.param2, item.param3, item.param4
    ccw = -1.0 if p3 < 0 else 1.0
    table: dict[int, tuple[float, float, float, float]] = {
        16: (_u16(p1), 0, 0, 0), 82: (_u16(p1), 0, 0, 0), 22: (_u16(p1), 0, 0, 0),
        17: (0, 0, ccw * _u16(abs(p3)), 0),
        18: (float(int(p1) & 0xFF), 0, ccw * float(int(abs(p3)) & 0xFF), 1.0 if p4 > 0 else 0.0),
        19: (_u16(p1), 0, ccw, 1.0 if p4 > 0 else 0.0),
        20: (0, 0, 0, 0), 21: (_u16(p1), 0, 0, -1.0 if p4 < 0 else 1.0),
        30: (_u16(p1), 0, 0, 0), 31: (0, ccw * _u16(abs(p2)), 0, 1.0 if p4 > 0 else 0.0),
        92: (_u16(p1), 0, 0, 0), 112: (p1, 0, 0, 0), 114: (p1, 0, 0, 0),
        176: (_u16(p1), 0, 0, 0), 177: (_u16(p1), float(int(p2)), 0, 0),
        178: (float(int(p1) & 0xFF), p2, p3, 0), 179: (_u16(p1), 0, 0, 0),
        181: (float(int(p1) & 0xFF), float(int(p2)), 0, 0), 183: (_u16(p1), _u16(p2), 0, 0),
        184: (_u16(p1), _u16(p2), _u16(p3), p4), 189: (0, 0, 0, 0), 191: (0, 0, 0, 0), 194: (_u16(p1), 0, 0, 0),
        201: (_u16(p1), 0, 0, 0), 205: (p1, p2, p3, 0),
        206: (p1, 0, 1.0 if int(p3) == 1 else 0.0, 0), 207: (_u16(p1), 0, 0, 0),
        208: (_u16(p1), 0, 0, 0), 211: (float(int(p1) & 0xFF), float(int(p2) & 0xFF), 0, 0),
    }
    return table.get(c, (p1, p2, p3, p4))


def to_storage(item: Item) -> Item:
    """What ArduPilot's ``AP_Mission`` keeps of an item (and so returns on download).

    Location commands keep lat/lon, the altitude in whole centimetres and one of
    the frames GLOBAL (0), GLOBAL_RELATIVE_ALT (3), GLOBAL_TERRAIN_ALT (10);
    other commands come back with frame 0 and x = y = z = 0 (DIGICAM commands keep
    x/y); params not stored for the command come back as 0.
    """
    p = _stored_params(item)
    if item.command in LOCATION_CMDS:
        frame = {0: 0, 2: 0, 5: 0, 3: 3, 6: 3, 10: 10, 11: 10}[item.frame]
        alt_cm = int(np.float32(item.z) * np.float32(100.0))
        return Item(item.command, frame, *p, item.x, item.y, _f32(alt_cm * 0.01))
    if item.command in (202, 203):
        return Item(item.command, 0, *p, item.x, item.y, item.z if item.command == 202 else 0.0)
    return Item(item.command, 0, *p, 0, 0, 0.0)


class ItemStore:
    """Items of one mission type (fence, rally: no home slot)."""

    def __init__(self, mission_type: int, max_items: int) -> None:
        self.mission_type = mission_type
        self.max_items = max_items
        self.items: list[Item] = []
        self.change_count = 0
        self.ready: Callable[[], bool] = lambda: True  # the storage is initialised

    def capacity(self) -> int:
        """``max_items()``: 0 until the storage is initialised (``AP_Mission::init``)."""
        return self.max_items if self.ready() else 0

    def count(self) -> int:
        """Return the number of stored items (including home for the waypoint mission)."""
        return len(self.items)

    def truncate(self, count: int) -> None:
        """Drop items past ``count`` (``AP_Mission::truncate``)."""
        if len(self.items) > count:
            del self.items[count:]
            self.change_count += 1

    def replace(self, seq: int, item: Item) -> int:
        """Replace item ``seq``; return a MAV_MISSION_RESULT."""
        self.items[seq] = item
        self.change_count += 1
        return ACCEPTED

    def append(self, item: Item) -> int:
        """Append an item; return a MAV_MISSION_RESULT."""
        if len(self.items) >= self.max_items:
            return NO_SPACE
        self.items.append(item)
        self.change_count += 1
        return ACCEPTED

    def clear(self) -> bool:
        """Remove all items; return success."""
        self.items.clear()
        self.change_count += 1
        return True

    def read(self, seq: int) -> Item | None:
        """Return stored item ``seq`` or ``None``."""
        return self.items[seq] if 0 <= seq < len(self.items) else None


class WaypointStore(ItemStore):
    """The waypoint mission; seq 0 is home (``AP_Mission::read_cmd_from_storage``)."""

    def __init__(self, home_fn: Callable[[], Item], can_clear: Callable[[], bool]) -> None:
        super().__init__(MISSION, MAX_MISSION_ITEMS)
        self._home_fn = home_fn
        self._can_clear = can_clear

    def replace(self, seq: int, item: Item) -> int:
        """Replace item ``seq`` (writing seq 0 only stores a placeholder: home wins on read)."""
        return super().replace(seq, to_storage(item))

    def append(self, item: Item) -> int:
        """Append an item as ArduPilot stores it."""
        return super().append(to_storage(item))

    def read(self, seq: int) -> Item | None:
        """Return item ``seq``; seq 0 always reads the current home."""
        if seq == 0:
            return self._home_fn()
        return super().read(seq)

    def clear(self) -> bool:
        """Clear unless a mission is running with the vehicle armed (``AP_Mission::clear``)."""
        if not self._can_clear():
            return False
        return super().clear()

    def ensure_home_slot(self) -> None:
        """Give an empty mission its home slot (``AP_Mission::write_home_to_storage``)."""
        if not self.items:
            self.items.append(self._home_fn())
            self.change_count += 1


SendFn = Callable[[int, Any], None]
TextFn = Callable[[int, str, "int | None"], None]


class ItemProtocol:
    """Server side of the mission protocol for one mission type (``MissionItemProtocol``)."""

    def __init__(self, store: ItemStore, sysid_fn: Callable[[], int], send: SendFn,
                 text: TextFn, *, buffered: bool = False,
                 on_complete: Callable[[], None] | None = None) -> None:
        self.store = store
        self._sysid = sysid_fn
        self._send = send
        self._text = text
        self._buffered = buffered
        self._on_complete = on_complete
        self.receiving = False
        self.request_i = 0
        self.request_last = 0
        self.dest: tuple[int, int] = (0, 0)
        self.chan: int | None = None
        self.t_receive = 0.0
        self.t_request = 0.0
        self._pending: list[Item] | None = None
        self._warned_item = False
        self._warned_request = False

    @property
    def mission_type(self) -> int:
        """The MAV_MISSION_TYPE served."""
        return self.store.mission_type

    # ------------------------------------------------------------------ helpers
    def _ack(self, chan: int, sysid: int, compid: int, result: int) -> None:
        self._send(chan, mavlink.MAVLink_mission_ack_message(sysid, compid, result, self.mission_type))

    def _count(self) -> int:
        return len(self._pending) if self._pending is not None else self.store.count()

    def _send_request(self, now: float) -> None:
        if not self.receiving or self.request_i > self.request_last or self.chan is None:
            return
        self._send(self.chan, mavlink.MAVLink_mission_request_message(
            self.dest[0], self.dest[1], self.request_i, self.mission_type))
        self.t_request = now

    def _init_requests(self, msg: Any, chan: int, first: int, last: int, now: float) -> None:
        self.t_receive = now
        self.receiving = True
        self.request_i, self.request_last = first, last
        self.dest = (msg.get_srcSystem(), msg.get_srcComponent())
        self.chan = chan
        self._send_request(now)

    def _finish(self, chan: int, msg: Any) -> None:
        if self._pending is not None:
            self.store.items = list(self._pending)
            self.store.change_count += 1
            self._pending = None
        if self.mission_type == MISSION:
            self._text(SEV_INFO, "Flight plan received", chan)
        self._ack(chan, msg.get_srcSystem(), msg.get_srcComponent(), ACCEPTED)
        self.receiving = False
        self.chan = None
        if self._on_complete is not None:
            self._on_complete()

    # ------------------------------------------------------------------ handlers
    def handle_count(self, msg: Any, chan: int, now: float) -> None:
        """MISSION_COUNT: start (or restart) an upload."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.receiving:
            if src != self.dest:
                self._ack(chan, src[0], src[1], DENIED)
                return
            self._pending = None
        count = int(msg.count)
        if count > self.store.capacity():
            self._ack(chan, src[0], src[1], NO_SPACE)
            self._text(SEV_WARNING, f"Only {self.store.capacity()} items are supported", None)
            return
        if self._buffered:
            self._pending = []
        else:
            self.store.truncate(count)
        if count == 0:
            self._finish(chan, msg)
            return
        self._init_requests(msg, chan, 0, count - 1, now)

    def handle_write_partial(self, msg: Any, chan: int, now: float) -> None:
        """MISSION_WRITE_PARTIAL_LIST: re-write items ``start..end``."""
        start, end = int(msg.start_index), int(msg.end_index)
        n = self.store.count()
        if self._buffered or start > n or end > n or end < start:
            self._text(SEV_WARNING, "Flight plan update rejected", None)
            self._ack(chan, msg.get_srcSystem(), msg.get_srcComponent(), ERROR)
            return
        self._init_requests(msg, chan, start, end, now)

    def handle_item(self, msg: Any, chan: int, now: float) -> None:
        """MISSION_ITEM(_INT) while receiving (GCS_MAVLINK::handle_mission_item routes here)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        legacy = msg.get_type() == "MISSION_ITEM"
        if not self.receiving:
            self._ack(chan, src[0], src[1], ERROR)
            return
        up_chan = self.chan if self.chan is not None else chan
        if int(msg.seq) != self.request_i:
            self._ack(up_chan, src[0], src[1], INVALID_SEQUENCE)
        elif src != self.dest:
            self._ack(up_chan, src[0], src[1], DENIED)
        else:
            self._store_item(msg, up_chan, src, now)
        if legacy and not self._warned_item:
            self._warned_item = True
            self._text(SEV_WARNING, "got MISSION_ITEM; GCS should send MISSION_ITEM_INT", chan)

    def _store_item(self, msg: Any, chan: int, src: tuple[int, int], now: float) -> None:
        item, result = item_from_msg(msg)
        if item is not None:
            result = self._write(int(msg.seq), item)
        if result != ACCEPTED:
            self._ack(chan, src[0], src[1], result)
            self.receiving = False
            self.chan = None
            self._pending = None
            return
        self.t_receive = now
        self.request_i += 1
        if self.request_i > self.request_last:
            self._finish(chan, msg)
            return
        self._send_request(now)

    def _write(self, seq: int, item: Item) -> int:
        target = self._pending if self._pending is not None else None
        n = len(target) if target is not None else self.store.count()
        if seq < n:
            if target is not None:
                target[seq] = item
                return ACCEPTED
            return self.store.replace(seq, item)
        if seq == n:
            if target is not None:
                target.append(item)
                return ACCEPTED
            return self.store.append(item)
        return ERROR

    def handle_request_list(self, msg: Any, chan: int) -> None:
        """MISSION_REQUEST_LIST: answer MISSION_COUNT (DENIED while an upload runs)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.receiving:
            self._ack(chan, src[0], src[1], DENIED)
            return
        self._send(chan, mavlink.MAVLink_mission_count_message(
            src[0], src[1], self.store.count(), self.mission_type))

    def handle_request(self, msg: Any, chan: int, current_seq: int | None) -> None:
        """MISSION_REQUEST_INT (-> MISSION_ITEM_INT) or MISSION_REQUEST (-> MISSION_ITEM)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        legacy = msg.get_type() == "MISSION_REQUEST"
        if legacy and not self._warned_request:
            self._warned_request = True
            self._text(SEV_WARNING, "got MISSION_REQUEST; use MISSION_REQUEST_INT!", chan)
        if self.receiving:
            self._ack(chan, src[0], src[1], DENIED)
            return
        seq = int(msg.seq)
        item = self._get_item(seq, chan, src)
        if item is None:
            self._ack(chan, src[0], src[1], ERROR)
            return
        frame = INT_TO_PLAIN_FRAME.get(item.frame, item.frame)
        # MissionItemProtocol_Waypoints::get_item compares the command *id* with the current
        # nav index (sic) to set ``current``; reproduced as is.
        current = 1 if (current_seq is not None and item.command == current_seq) else 0
        if legacy:
            out = mavlink.MAVLink_mission_item_message(
                src[0], src[1], seq, frame, item.command, current, 1, item.param1, item.param2,
                item.param3, item.param4, item.x * 1e-7, item.y * 1e-7, item.z, self.mission_type)
        else:
            out = mavlink.MAVLink_mission_item_int_message(
                src[0], src[1], seq, frame, item.command, current, 1, item.param1, item.param2,
                item.param3, item.param4, item.x, item.y, item.z, self.mission_type)
        self._send(chan, out)

    def _get_item(self, seq: int, chan: int, src: tuple[int, int]) -> Item | None:
        if self.mission_type == MISSION:
            if seq != 0 and seq >= self.store.count():
                # "try to educate the GCS on the actual size of the mission"
                self._send(chan, mavlink.MAVLink_mission_count_message(
                    src[0], src[1], self.store.count(), MISSION))
                return None
        return self.store.read(seq)

    def handle_clear_all(self, msg: Any, chan: int) -> None:
        """MISSION_CLEAR_ALL: ACCEPTED, or ERROR while receiving or when clear is refused."""
        ok = (not self.receiving) and self.store.clear()
        self._ack(chan, msg.get_srcSystem(), msg.get_srcComponent(), ACCEPTED if ok else ERROR)
        if ok and self._on_complete is not None:
            self._on_complete()

    def update(self, now: float) -> None:
        """Run the upload timers (``MissionItemProtocol::update``)."""
        if not self.receiving or self.chan is None:
            return
        if now - self.t_receive > UPLOAD_TIMEOUT_S:
            chan = self.chan
            self.receiving = False
            self._pending = None
            self._text(SEV_WARNING, "Mission upload timeout", chan)
            self._send(chan, mavlink.MAVLink_mission_ack_message(
                self.dest[0], self.dest[1], OPERATION_CANCELLED, self.mission_type))
            self.chan = None
            return
        if now - self.t_request > REQUEST_RESEND_S:
            self._send_request(now)

    def drop_link(self) -> None:
        """Forget an upload in progress (used on reboot)."""
        self.receiving = False
        self.chan = None
        self._pending = None
