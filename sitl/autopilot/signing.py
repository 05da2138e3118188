"""MAVLink2 signing of the simulated vehicle, as ArduPilot's ``GCS_Signing.cpp`` does it.

* The key and timestamp live in "storage" (:class:`SigningStorage`, kept for the life of
  the process, so they survive a MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN like ArduPilot's
  StorageKeys area does). On boot the timestamp is the stored one plus one minute; the
  stored one is saved every 30 s and raised to the GPS time on the first 3-D fix.
* With a key, every outgoing frame on every channel is signed (link_id = channel).
* An incoming frame passes when it is correctly signed with a timestamp that is new for its
  stream ``(link_id, sysid, compid)`` (a new stream may be up to one minute behind our
  timestamp), which also raises our timestamp; otherwise ``accept_unsigned_callback``
  decides: channel 0 (SERIAL0, "assumed to be secure channel. This is USB on PX4 boards";
  TCP 5760+10*I here, as in ArduPilot SITL) always passes, and so do RADIO_STATUS and
  RADIO from any channel. Everything else is dropped before the vehicle sees it.
* SETUP_SIGNING (once it has passed those rules) stores a new key and timestamp and
  activates them at once; an all-zero key with timestamp 0 switches signing off.

``python -m sitl copter --signing-key-file FILE`` loads the key from FILE (64 hex digits or a
passphrase hashed with SHA-256, as MAVProxy's ``signing setup``); a file that group or
others may read is refused. sitl imports nothing from the bridge, so this is its own copy.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import logging
import os
import pathlib
import stat
import time
from typing import Any

logger = logging.getLogger(__name__)

EPOCH_2015_UNIX_S = 1420070400
KEY_LEN = 32
ACCEPT_UNSIGNED_IDS = frozenset({109, 166})     # RADIO_STATUS, RADIO
SECURE_CHANNEL = 0                              # MAVLINK_COMM_0
MAX_STREAMS = 16                                # MAVLINK_MAX_SIGNING_STREAMS
ONE_MINUTE = 60 * 100 * 1000                    # in 10 us units
SAVE_PERIOD_S = 30.0
IFLAG_SIGNED = 0x01


class SigningKeyError(ValueError):
    """The key file is missing, readable by others, or invalid."""


def key_from_text(text: str) -> bytes:
    """64 hex digits -> that key; anything else is a passphrase -> SHA-256 of it."""
    t = text.strip()
    if len(t) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode("utf-8")).digest()


def load_key_file(path: str | os.PathLike[str]) -> bytes:
    """Read a key file (owner-only permissions, not empty)."""
    p = pathlib.Path(path)
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"--signing-key-file {p}: not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise SigningKeyError(f"--signing-key-file {p}: mode {mode:04o} lets group/others read or "
                                  f"write it; run: chmod 600 {p}")
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SigningKeyError(f"--signing-key-file {p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SigningKeyError(f"--signing-key-file {p}: not text (expected 64 hex digits or a passphrase)") from None
    if not text.strip():
        raise SigningKeyError(f"--signing-key-file {p}: empty")
    return key_from_text(text)


def unix_to_signing(unix_s: float) -> int:
    """Unix seconds -> signing timestamp (10 us units since 2015-01-01)."""
    return int(max(unix_s - EPOCH_2015_UNIX_S, 0.0) * 100_000)


@dataclasses.dataclass
class SigningStorage:
    """The stored key and timestamp (ArduPilot's ``struct SigningKey`` in StorageKeys)."""

    secret_key: bytes = bytes(KEY_LEN)
    timestamp: int = 0

    @property
    def all_zero(self) -> bool:
        """Key and timestamp all zero: signing is off."""
        return self.timestamp == 0 and self.secret_key == bytes(KEY_LEN)


class Signing:
    """The signing state shared by every channel (``GCS_MAVLINK::signing`` and its streams).

    Parameters
    ----------
    storage : SigningStorage
        Survives reboots; :meth:`load` reads it.
    """

    def __init__(self, storage: SigningStorage) -> None:
        self.storage = storage
        self.secret_key: bytes | None = None
        self.timestamp = 0
        self.streams: dict[tuple[int, int, int], int] = {}
        self.accepted = 0
        self.rejected = 0
        self._last_save_s = 0.0
        self._gps_synced = False
        self.load()

    @property
    def enabled(self) -> bool:
        """Signing is set up (outgoing signed, incoming checked)."""
        return self.secret_key is not None

    def load(self) -> None:
        """``load_signing_key``: activate the stored key, timestamp one minute past the stored one."""
        self.streams = {}
        self._gps_synced = False
        if self.storage.all_zero:
            self.secret_key = None
            return
        self.secret_key = self.storage.secret_key
        self.timestamp = self.storage.timestamp + ONE_MINUTE

    # ----------------------------------------------------------------- inbound
    def accept(self, msg: Any, chan: int) -> bool:
        """Whether a decoded message from channel ``chan`` may reach the vehicle."""
        if self.secret_key is None:
            return True
        buf = msg.get_msgbuf()
        signed = len(buf) > 13 and buf[0] == 0xFD and buf[2] & IFLAG_SIGNED
        if signed and self._check(buf, msg.get_srcSystem(), msg.get_srcComponent()):
            self.accepted += 1
            return True
        if chan == SECURE_CHANNEL or msg.get_msgId() in ACCEPT_UNSIGNED_IDS:
            return True
        self.rejected += 1
        logger.debug("chan %d: dropped %s %s", chan, "badly signed" if signed else "unsigned", msg.get_type())
        return False

    def _check(self, buf: bytes | bytearray, sysid: int, compid: int) -> bool:
        assert self.secret_key is not None
        sig = hashlib.sha256(self.secret_key + bytes(buf[:-6])).digest()[:6]
        if not hmac.compare_digest(sig, bytes(buf[-6:])):
            return False
        stream = (buf[-13], sysid, compid)
        tstamp = int.from_bytes(buf[-12:-6], "little")
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= MAX_STREAMS or tstamp + ONE_MINUTE < self.timestamp:
                return False
        elif tstamp <= last:
            return False
        self.streams[stream] = tstamp
        self.timestamp = max(self.timestamp, tstamp)
        return True

    # ----------------------------------------------------------------- outbound
    def prepare(self, encoder: Any, link_id: int) -> None:
        """Make a pymavlink encoder sign its next frame with our key and shared timestamp."""
        s = encoder.signing
        if self.secret_key is None:
            s.secret_key, s.sign_outgoing = None, False
            return
        s.secret_key, s.sign_outgoing, s.link_id = self.secret_key, True, link_id
        s.timestamp = self.timestamp

    def after_pack(self, encoder: Any) -> None:
        """Take back the timestamp the encoder advanced."""
        if self.secret_key is not None:
            self.timestamp = max(self.timestamp, int(encoder.signing.timestamp))

    # ----------------------------------------------------------------- storage
    def setup(self, msg: Any) -> None:
        """``handle_setup_signing``: store the new key and timestamp and activate them."""
        self.storage.secret_key = bytes(msg.secret_key)[:KEY_LEN].ljust(KEY_LEN, b"\0")
        self.storage.timestamp = int(msg.initial_timestamp)
        self.secret_key = None if self.storage.all_zero else self.storage.secret_key
        self.timestamp = self.storage.timestamp
        self.streams = {}
        logger.info("signing %s by SETUP_SIGNING", "enabled" if self.enabled else "disabled")

    def save(self) -> None:
        """``save_signing_timestamp``: store the current timestamp if it is newer."""
        if self.secret_key is not None and self.timestamp > self.storage.timestamp:
            self.storage.timestamp = self.timestamp

    def tick(self, sim_now_s: float, gps_unix_s: float | None) -> None:
        """Per step: raise to the GPS time on the first fix, save every 30 s."""
        if self.secret_key is None:
            return
        if gps_unix_s is not None and not self._gps_synced:
            self._gps_synced = True
            self.timestamp = max(self.timestamp, unix_to_signing(gps_unix_s))
            self.save()
            self._last_save_s = sim_now_s
        elif sim_now_s - self._last_save_s >= SAVE_PERIOD_S:
            self._last_save_s = sim_now_s
            self.save()


def storage_for_key(key: bytes | None, now_unix_s: float | None = None) -> SigningStorage:
    """Storage holding a key from ``--signing-key-file``.

    The stored timestamp is the wall clock at start: ArduPilot's would be what the last
    session saved (GPS time); the simulator's GPS clock is not the wall clock, so without
    this a client that signs with the wall clock would see the vehicle's first frames as
    a stream over a minute old.
    """
    if key is None:
        return SigningStorage()
    now = time.time() if now_unix_s is None else now_unix_s
    return SigningStorage(secret_key=key, timestamp=max(unix_to_signing(now) - ONE_MINUTE, 1))
