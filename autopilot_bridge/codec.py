"""Sans-I/O MAVLink2 codec (pymavlink's generated ``ardupilotmega`` dialect, no files).

The only module that imports ``pymavlink.dialects``; the daemon never uses ``mavutil``.
It also owns the wire conversions of mission items (``int32 degE7`` for global frames).

>>> tx, rx = MavCodec(255, 190), MavCodec(1, 1)
>>> [m.get_type() for m in rx.feed(tx.encode(message("MISSION_COUNT", target_system=1,
...     target_component=1, count=3)))]
['MISSION_COUNT']
"""

from __future__ import annotations

import logging
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as _mav

from autopilot_bridge.signing import accept_unsigned, check_signed_frame, timestamp_now
from autopilot_bridge.types import MissionItem, MissionType

__all__ = [
    "MAV_AUTOPILOT_INVALID",
    "MAV_TYPE_GCS",
    "MavCodec",
    "Message",
    "item_to_msg",
    "message",
    "msg_id",
    "msg_to_item",
]

logger = logging.getLogger(__name__)

#: A decoded MAVLink message (pymavlink's generated message class).
Message = _mav.MAVLink_message

MAV_TYPE_GCS = _mav.MAV_TYPE_GCS
MAV_AUTOPILOT_INVALID = _mav.MAV_AUTOPILOT_INVALID


def _message_class(name: str) -> type:
    cls = getattr(_mav, f"MAVLink_{name.lower()}_message", None)
    if cls is None:
        raise ValueError(f"unknown MAVLink message {name!r}")
    return cls


def message(name: str, **fields: Any) -> Message:
    """Build a message by name, e.g. ``message("MISSION_COUNT", count=3, ...)``.

    Fields not given are 0 (extension fields get their defaults).
    """
    cls = _message_class(name)
    values = {f: fields.pop(f, 0) for f in cls.fieldnames}
    if fields:
        raise ValueError(f"{name}: unknown fields {sorted(fields)}")
    return cls(**values)


def msg_id(name: str) -> int:
    """Return the numeric id of a message name (``"CAMERA_FEEDBACK"`` -> 180)."""
    return int(_message_class(name).id)


class _SigningMAVLink(_mav.MAVLink):
    """pymavlink's parser with the signature checked in C order (signature, then timestamp)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        s = self.signing
        assert s.secret_key is not None
        tstamp = check_signed_frame(s.secret_key, msgbuf, (srcSystem, srcComponent),
                                    s.stream_timestamps, s.timestamp)
        if tstamp is None:
            return False
        s.timestamp = max(s.timestamp, tstamp)
        return True


#: How many of the last non-MAVLink bytes :attr:`MavCodec.non_mavlink_text` shows.
NON_MAVLINK_TAIL = 48


class MavCodec:
    """Encode and decode MAVLink2 frames without doing any I/O.

    Parameters
    ----------
    sysid, compid : int
        Our system and component id, written into every frame we encode.
    signing_key : bytes or None
        32-byte MAVLink2 signing key: every frame we encode is signed, and received
        frames that are unsigned or badly signed are dropped (counted in
        :attr:`rejected_frames`) except RADIO_STATUS / RADIO (see :mod:`autopilot_bridge.signing`).
    link_id : int
        Our signing link id (0-255).
    initial_timestamp : int or None
        First signing timestamp (10 us units since 2015); default: the wall clock.

    Attributes
    ----------
    bad_frames : int
        Frames (from a MAVLink start byte 0xFE / 0xFD on) dropped for a bad CRC (or a bad length
        or header flags).
    non_mavlink_bytes : int
        Bytes skipped before a MAVLink start byte: not MAVLink at all, e.g. the plain text real
        ArduPilot SITL writes on SERIAL0 at boot (``Init Gyro***``); :attr:`non_mavlink_text`
        shows their end.
    unknown_frames : int
        CRC-unverifiable frames of message ids this dialect does not know (dropped).
    rejected_frames : int
        Frames dropped by the signing rules.
    """

    def __init__(self, sysid: int = 255, compid: int = 190, *, signing_key: bytes | None = None,
                 link_id: int = 0, initial_timestamp: int | None = None):
        self._mav = _SigningMAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self.sysid = sysid
        self.compid = compid
        self.bad_frames = 0
        self.non_mavlink_bytes = 0
        self._non_mavlink_tail = bytearray()
        self.unknown_frames = 0
        self.rejected_frames = 0
        if signing_key is not None:
            self._setup_signing(signing_key, link_id, initial_timestamp)

    def _setup_signing(self, key: bytes, link_id: int, initial_timestamp: int | None) -> None:
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {link_id}")
        s = self._mav.signing
        s.secret_key = bytes(key)
        s.sign_outgoing = True
        s.link_id = link_id
        s.timestamp = timestamp_now() if initial_timestamp is None else initial_timestamp
        s.allow_unsigned_callback = lambda _mav_obj, msg_id: accept_unsigned(msg_id)

    @property
    def signing(self) -> bool:
        """Whether frames are signed and checked."""
        return self._mav.signing.secret_key is not None

    @property
    def signing_timestamp(self) -> int:
        """The next signing timestamp we send (0 without signing)."""
        return int(self._mav.signing.timestamp) if self.signing else 0

    def feed(self, data: bytes) -> list[Message]:
        """Parse bytes (any chunking) and return the complete, CRC-valid, accepted messages."""
        try:
            out = self._mav.parse_buffer(data) or []
        except _mav.MAVError as exc:  # pragma: no cover - robust_parsing avoids most
            logger.debug("codec: parse error %s", exc)
            self.bad_frames += 1
            return []
        good = []
        for m in out:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = getattr(m, "reason", "")
                if reason == "Invalid signature":
                    self.rejected_frames += 1
                elif reason == "Bad prefix":  # pymavlink skipped bytes up to the next start byte
                    self._skipped(bytes(m.data))
                else:
                    self.bad_frames += 1
                continue
            if kind.startswith("UNKNOWN"):
                self.unknown_frames += 1
                continue
            good.append(m)
        return good

    def _skipped(self, data: bytes) -> None:
        self.non_mavlink_bytes += len(data)
        self._non_mavlink_tail = (self._non_mavlink_tail + data)[-NON_MAVLINK_TAIL:]

    @property
    def non_mavlink_text(self) -> str | None:
        """The last non-MAVLink bytes as text (runs of spaces and control characters as one space),
        or ``None`` when there were none or they are not mostly printable ASCII.

        >>> c = MavCodec(); _ = c.feed(b"Init Gyro***\\r\\n\\r\\nReady to FLY ")
        >>> c.non_mavlink_bytes, c.non_mavlink_text
        (29, 'Init Gyro*** Ready to FLY')
        """
        tail = bytes(self._non_mavlink_tail)
        if not tail or sum(32 <= b < 127 or b in b"\t\r\n" for b in tail) < 0.9 * len(tail):
            return None
        text = " ".join("".join(chr(b) if 32 <= b < 127 else " " for b in tail).split())
        return text or None

    def encode(self, msg: Message) -> bytes:
        """Pack a message into a MAVLink2 frame with our ids and the next sequence number."""
        return bytes(msg.pack(self._mav, force_mavlink1=False))


def item_to_msg(item: MissionItem, target_system: int, target_component: int) -> Message:
    """Convert a :class:`MissionItem` into a MISSION_ITEM_INT message (degE7 for global frames)."""
    if item.is_global:
        x, y = round(item.x * 1e7), round(item.y * 1e7)
    else:
        x, y = round(item.x), round(item.y)
    return _mav.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, x, y, item.z,
        item.mission_type,
    )


def msg_to_item(msg: Message) -> MissionItem:
    """Convert MISSION_ITEM_INT (or legacy float MISSION_ITEM) into a :class:`MissionItem`."""
    mission_type = int(getattr(msg, "mission_type", MissionType.MISSION))
    item = MissionItem(
        seq=int(msg.seq), command=int(msg.command), frame=int(msg.frame),
        current=int(msg.current), autocontinue=int(msg.autocontinue),
        param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
        param4=float(msg.param4), x=float(msg.x), y=float(msg.y), z=float(msg.z),
        mission_type=mission_type,
    )
    if msg.get_type() == "MISSION_ITEM_INT":
        scale = 1e-7 if item.is_global else 1.0
        return MissionItem(**{**_fields(item), "x": msg.x * scale, "y": msg.y * scale})
    return item


def _fields(item: MissionItem) -> dict[str, Any]:
    return {f: getattr(item, f) for f in MissionItem.__dataclass_fields__}
