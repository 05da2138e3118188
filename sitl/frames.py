"""MAVLink v1/v2 framing without decoding: whole, CRC-checked frames out of a byte stream (sans-I/O).

The router (:mod:`sitl.router`) forwards frames byte for byte, so it needs only each frame's
extent, its CRC check (with the message's ``CRC_EXTRA``), its source ids and its target ids,
the way mavlink-router's ``Endpoint::read_msg`` reads them::

    v1: FE len seq sysid compid msgid            payload crc(2)
    v2: FD len incompat compat seq sysid compid msgid(3, LE) payload crc(2) [signature(13)]

The CRC (X.25 / MCRF4XX) covers the bytes after the start byte up to the end of the payload,
then ``CRC_EXTRA``; the signature is not checked (nor changed). A MAVLink2 payload may be cut
after its last non-zero byte, so a target field past the received length reads 0 (broadcast).
Message ids the dialect (pymavlink's ``ardupilotmega``) does not know cannot be checked and are
dropped. After a bad frame the splitter skips one byte and looks for the next start byte.
"""

from __future__ import annotations

import dataclasses
import re
import struct

from pymavlink.dialects.v20 import ardupilotmega as _dialect
from pymavlink.generator.mavcrc import x25crc

__all__ = ["NO_TARGET", "Frame", "FrameSplitter", "MessageInfo", "message_info"]

STX_V1, STX_V2 = 0xFE, 0xFD
HEADER_V1, HEADER_V2 = 6, 10
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
#: ``target_system`` / ``target_component`` of a message without that field.
NO_TARGET = -1
_MAX_FRAME = HEADER_V2 + 255 + 2 + SIGNATURE_LEN


@dataclasses.dataclass(frozen=True, slots=True)
class MessageInfo:
    """What framing needs of one message id: CRC_EXTRA and the payload offsets of the targets."""

    crc_extra: int
    target_system_ofs: int | None
    target_component_ofs: int | None


def _field_offsets(cls: type) -> dict[str, int]:
    tokens = re.findall(r"\d*[a-zA-Z]", cls.unpacker.format[1:])  # type: ignore[attr-defined]
    offsets, at = {}, 0
    for name, tok in zip(cls.ordered_fieldnames, tokens):  # type: ignore[attr-defined]
        offsets[name] = at
        at += struct.calcsize("<" + tok)
    return offsets


def _build_table() -> dict[int, MessageInfo]:
    table = {}
    for msgid, cls in _dialect.mavlink_map.items():
        ofs = _field_offsets(cls)
        table[msgid] = MessageInfo(cls.crc_extra, ofs.get("target_system"), ofs.get("target_component"))
    return table


_TABLE = _build_table()


def message_info(msgid: int) -> MessageInfo | None:
    """CRC_EXTRA and target offsets of ``msgid``, or ``None`` for an id the dialect lacks.

    >>> info = message_info(76)           # COMMAND_LONG: seven floats and a uint16 first
    >>> info.crc_extra, info.target_system_ofs, info.target_component_ofs
    (152, 30, 31)
    >>> message_info(0).target_system_ofs is None      # HEARTBEAT has no target
    True
    """
    return _TABLE.get(msgid)


@dataclasses.dataclass(frozen=True, slots=True)
class Frame:
    """One whole MAVLink frame, exactly as received.

    Attributes
    ----------
    data : bytes
        The frame's bytes (header to CRC, and the signature when signed).
    msgid, src_system, src_component : int
        From the header.
    target_system, target_component : int
        From the payload; :data:`NO_TARGET` (-1) when the message has no such field, 0 for
        broadcast (or a MAVLink2 payload cut before the field).
    """

    data: bytes
    msgid: int
    src_system: int
    src_component: int
    target_system: int = NO_TARGET
    target_component: int = NO_TARGET


def _target(payload: bytes, ofs: int | None) -> int:
    if ofs is None:
        return NO_TARGET
    return payload[ofs] if ofs < len(payload) else 0


class FrameSplitter:
    """Cut a byte stream into CRC-checked :class:`Frame` s; partial frames wait for more bytes.

    Counters: ``frames`` (good), ``bad_crc``, ``unknown_id`` (dropped frames) and
    ``skipped_bytes`` (bytes outside any good frame).

    Examples
    --------
    >>> from pymavlink.dialects.v20 import ardupilotmega as mav
    >>> enc = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    >>> raw = bytes(mav.MAVLink_command_long_message(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc))
    >>> s = FrameSplitter()
    >>> s.feed(raw[:7]), [(f.src_system, f.target_system, f.data == raw) for f in s.feed(raw[7:])]
    ([], [(2, 1, True)])
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = self.bad_crc = self.unknown_id = self.skipped_bytes = 0

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the whole good frames they complete, in order."""
        self._buf += data
        out: list[Frame] = []
        while True:
            self._to_start()
            if not self._buf:
                return out
            size = self._frame_size()
            if size is None or len(self._buf) < size:
                return out
            frame = self._check(bytes(self._buf[:size]))
            if frame is None:
                self._skip(1)
                continue
            del self._buf[:size]
            self.frames += 1
            out.append(frame)

    def _skip(self, n: int) -> None:
        del self._buf[:n]
        self.skipped_bytes += n

    def _to_start(self) -> None:
        for i, b in enumerate(self._buf):
            if b in (STX_V1, STX_V2):
                if i:
                    self._skip(i)
                return
        self._skip(len(self._buf))

    def _frame_size(self) -> int | None:
        b = self._buf
        if b[0] == STX_V1:
            return HEADER_V1 + b[1] + 2 if len(b) >= 2 else None
        if len(b) < 3:
            return None
        return HEADER_V2 + b[1] + 2 + (SIGNATURE_LEN if b[2] & IFLAG_SIGNED else 0)

    def _check(self, raw: bytes) -> Frame | None:
        v2 = raw[0] == STX_V2
        header = HEADER_V2 if v2 else HEADER_V1
        plen = raw[1]
        if v2:
            sysid, compid = raw[5], raw[6]
            msgid = raw[7] | raw[8] << 8 | raw[9] << 16
        else:
            sysid, compid, msgid = raw[3], raw[4], raw[5]
        info = _TABLE.get(msgid)
        if info is None:
            self.unknown_id += 1
            return None
        crc = x25crc(raw[1:header + plen])
        crc.accumulate(bytes([info.crc_extra]))
        if crc.crc != raw[header + plen] | raw[header + plen + 1] << 8:
            self.bad_crc += 1
            return None
        payload = raw[header:header + plen]
        return Frame(raw, msgid, sysid, compid, _target(payload, info.target_system_ofs),
                     _target(payload, info.target_component_ofs))
