"""MAVLink2 message signing for the bridge: key files, timestamps and the accept rules.

A signed frame carries ``link_id`` (1 byte), a 48-bit timestamp in 10 us units since
2015-01-01 and the first 6 bytes of ``sha256(key + header + payload + crc + link_id +
timestamp)``. The rules below are those of the MAVLink C library
(``mavlink_signature_check``) and ArduPilot (``GCS_Signing.cpp``):

* the signature is checked first; only a correctly signed frame may move a stream's
  timestamp (pymavlink's own check records the timestamp before checking the signature,
  so one forged frame could lock a stream out; :class:`SigningParser` does it in C order);
* per stream ``(link_id, sysid, compid)`` the timestamp must grow; a new stream is
  accepted when its timestamp is at most one minute behind ours;
* our timestamp follows the highest one accepted;
* unsigned (or badly signed) frames are dropped except RADIO_STATUS / RADIO, which SiK
  radios inject without a signature (:data:`ACCEPT_UNSIGNED_IDS`).

Key files hold either 64 hex digits (the 32-byte key itself) or a passphrase, hashed with
SHA-256 as MAVProxy's ``signing setup`` and Mission Planner do. A key file readable or
writable by group or others is refused (:func:`load_key_file`); the key is never logged.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import pathlib
import secrets
import stat
import time
from collections.abc import Callable

__all__ = [
    "ACCEPT_UNSIGNED_IDS",
    "EPOCH_2015_UNIX_S",
    "KEY_LEN",
    "MAX_SIGNING_STREAMS",
    "NEW_STREAM_WINDOW",
    "SigningKeyError",
    "check_signed_frame",
    "generate_key_file",
    "key_from_text",
    "load_key_file",
    "timestamp_now",
]

#: 2015-01-01T00:00:00Z, the signing timestamp's epoch.
EPOCH_2015_UNIX_S = 1420070400
#: Secret key length (bytes).
KEY_LEN = 32
#: RADIO_STATUS (109) and RADIO (166): accepted unsigned (ArduPilot ``accept_list``).
ACCEPT_UNSIGNED_IDS = frozenset({109, 166})
#: Streams remembered at once (``MAVLINK_MAX_SIGNING_STREAMS``).
MAX_SIGNING_STREAMS = 16
#: A new stream may be this far behind our timestamp (one minute in 10 us units).
NEW_STREAM_WINDOW = 6000 * 1000


class SigningKeyError(ValueError):
    """A signing key file is missing, unsafe or invalid (the message names the file)."""


def timestamp_now(now_unix_s: float | None = None) -> int:
    """Signing timestamp for a wall-clock time: 10 us units since 2015-01-01."""
    now = time.time() if now_unix_s is None else now_unix_s
    return int(max(now - EPOCH_2015_UNIX_S, 0.0) * 100_000)


def key_from_text(text: str) -> bytes:
    """The 32-byte key a key file's text stands for (64 hex digits, or a passphrase).

    >>> key_from_text("00" * 32) == bytes(32)
    True
    >>> len(key_from_text("correct horse battery staple"))
    32
    """
    t = text.strip()
    if len(t) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode("utf-8")).digest()


def load_key_file(path: str | os.PathLike[str]) -> bytes:
    """Read a signing key file, refusing one that group or others may read or write.

    Raises
    ------
    SigningKeyError
        Missing / unreadable file, mode other than owner-only (e.g. 0644), empty file,
        or an all-zero key (which means "signing off" in SETUP_SIGNING).
    """
    p = pathlib.Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"signing key file {p}: not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise SigningKeyError(f"signing key file {p}: mode {mode:04o} lets group/others read or write it; "
                              f"run: chmod 600 {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"signing key file {p}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if not text.strip():
        raise SigningKeyError(f"signing key file {p}: empty (expected 64 hex digits or a passphrase)")
    key = key_from_text(text)
    if key == bytes(KEY_LEN):
        raise SigningKeyError(f"signing key file {p}: an all-zero key disables signing; use a real key")
    return key


def generate_key_file(path: str | os.PathLike[str]) -> bytes:
    """Create ``path`` (mode 0600, must not exist) holding a new random key as hex; return the key.

    Raises
    ------
    SigningKeyError
        The file exists or cannot be created.
    """
    p = pathlib.Path(path)
    key = secrets.token_bytes(KEY_LEN)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: cannot create: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(key.hex() + "\n")
    return key


def check_signed_frame(key: bytes, frame: bytes | bytearray, src: tuple[int, int],
                       streams: dict[tuple[int, int, int], int], timestamp: int) -> int | None:
    """Check one signed frame as ``mavlink_signature_check`` does.

    Parameters
    ----------
    key : bytes
        The secret key.
    frame : bytes
        The whole frame, signature block (13 bytes) last.
    src : (sysid, compid)
        Its source.
    streams : dict
        ``(link_id, sysid, compid) -> last timestamp``; updated on success.
    timestamp : int
        Our current timestamp.

    Returns
    -------
    int or None
        The frame's timestamp when it is accepted, else ``None``.
    """
    sig = hashlib.sha256(key + bytes(frame[:-6])).digest()[:6]
    if not hmac.compare_digest(sig, bytes(frame[-6:])):
        return None
    link_id = frame[-13]
    tstamp = int.from_bytes(frame[-12:-6], "little")
    stream = (link_id, src[0], src[1])
    last = streams.get(stream)
    if last is None:
        if len(streams) >= MAX_SIGNING_STREAMS or tstamp + NEW_STREAM_WINDOW < timestamp:
            return None
    elif tstamp <= last:
        return None
    streams[stream] = tstamp
    return tstamp


def accept_unsigned(msg_id: int) -> bool:
    """The bridge's accept-unsigned rule: RADIO_STATUS / RADIO only."""
    return msg_id in ACCEPT_UNSIGNED_IDS


AcceptUnsigned = Callable[[int], bool]
