"""MAVLink2 signing: sitl enforces it as ArduPilot does; the bridge signs and checks.

Everything runs over real TCP against ``python -m sitl`` subprocesses. The vehicle side is
probed with a plain pymavlink (mavutil) client, as a third-party GCS would. SERIAL0
(5760+10*I) is ArduPilot's "secure channel" that accepts unsigned frames; the rejection
tests therefore use SERIAL1 (5762+10*I), the telemetry-radio port.
"""

from __future__ import annotations

import asyncio
import hashlib
import struct
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_bridge import CommandTimeout, LinkTimeout, connect
from autopilot_bridge.codec import MavCodec, message
from autopilot_bridge.signing import (
    SigningKeyError,
    generate_key_file,
    key_from_text,
    load_key_file,
)
from sitl.autopilot.signing import SigningKeyError as SitlKeyError
from sitl.autopilot.signing import load_key_file as sitl_load_key_file
from tests.helpers.sitl_proc import _wait_port, start_sitl

KEY = bytes(range(1, 33))
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION = 148


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "signing.key"
    p.write_text(KEY.hex() + "\n")
    p.chmod(0o600)
    return p


def _client(port: int, key: bytes | None = None, link_id: int = 7, *, wait: bool = True):
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                      autoreconnect=False)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
    if wait:
        assert conn.wait_heartbeat(timeout=10) is not None, "no HEARTBEAT"
    return conn


def _acked(conn, listener=None, timeout: float = 2.0) -> bool:
    """Send REQUEST_MESSAGE(AUTOPILOT_VERSION) once on ``conn``; True if its COMMAND_ACK comes back.

    The ACK is read on ``listener`` (another client of the same port, which hears the same
    channel) when given: a client with a wrong key could not read the vehicle's frames.
    """
    conn.mav.command_long_send(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    rx = listener or conn
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = rx.recv_match(type="COMMAND_ACK", blocking=True, timeout=deadline - time.monotonic())
        if m is not None and m.command == MAV_CMD_REQUEST_MESSAGE:
            return True
    return False


def _signed_heartbeat(conn, key: bytes, timeout: float = 5.0):
    """The next HEARTBEAT that verifies with ``key`` (checked here, not by pymavlink)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=deadline - time.monotonic())
        if m is None:
            continue
        buf = bytes(m.get_msgbuf())
        if buf[0] == 0xFD and buf[2] & 1 and hashlib.sha256(key + buf[:-6]).digest()[:6] == buf[-6:]:
            return m, int.from_bytes(buf[-12:-6], "little")
    raise AssertionError("no HEARTBEAT signed with the key")


# ----------------------------------------------------------------------------- key files
@pytest.mark.parametrize("loader,error", [(load_key_file, SigningKeyError), (sitl_load_key_file, SitlKeyError)])
def test_key_file_must_be_owner_only(tmp_path, loader, error):
    p = tmp_path / "k"
    p.write_text(KEY.hex())
    for mode in (0o644, 0o640, 0o604, 0o660):
        p.chmod(mode)
        with pytest.raises(error, match=rf"{p}.*mode {mode:04o}.*chmod 600"):
            loader(p)
    p.chmod(0o600)
    assert loader(p) == KEY
    p.chmod(0o400)
    assert loader(p) == KEY


@pytest.mark.parametrize("loader,error", [(load_key_file, SigningKeyError), (sitl_load_key_file, SitlKeyError)])
def test_key_file_missing_or_empty(tmp_path, loader, error):
    with pytest.raises(error, match="cannot read"):
        loader(tmp_path / "absent")
    p = tmp_path / "empty"
    p.write_text("  \n")
    p.chmod(0o600)
    with pytest.raises(error, match="empty"):
        loader(p)


def test_passphrase_is_hashed_like_mavproxy(tmp_path):
    assert key_from_text("hunter2\n") == hashlib.sha256(b"hunter2").digest()
    assert key_from_text(KEY.hex().upper()) == KEY
    p = tmp_path / "new.key"
    key = generate_key_file(p)
    assert oct(p.stat().st_mode & 0o777) == "0o600"
    assert load_key_file(p) == key and len(key) == 32
    with pytest.raises(SigningKeyError, match="cannot create"):
        generate_key_file(p)  # never overwrites


def test_sitl_refuses_a_world_readable_key_file(tmp_path):
    p = tmp_path / "k"
    p.write_text(KEY.hex())
    p.chmod(0o644)
    r = subprocess.run([sys.executable, "-m", "sitl", "copter", "-I", "390", "--signing-key-file", str(p)],
                       check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert f"--signing-key-file {p}: mode 0644" in r.stderr
    assert KEY.hex() not in r.stderr + r.stdout


# ----------------------------------------------------------------------------- the vehicle side
@pytest.mark.slow
def test_signed_sitl_ignores_unsigned_commands_on_serial1(key_file):
    with start_sitl("copter", extra=["--signing-key-file", str(key_file)]) as sim:
        plain = _client(sim.port + 2)
        assert not _acked(plain), "an unsigned COMMAND_LONG on SERIAL1 was answered"
        wrong = _client(sim.port + 2, key=hashlib.sha256(b"not the key").digest(), wait=False)
        assert not _acked(wrong, listener=plain), "a COMMAND_LONG signed with another key was answered"
        wrong.close()
        good = _client(sim.port + 2, key=KEY)
        assert _acked(good, listener=plain)  # the listener does hear ACKs on this channel
        plain.close()
        assert _acked(good)
        _, tstamp = _signed_heartbeat(good, KEY)  # the vehicle signs what it sends
        assert tstamp > 0
        good.close()
        secure = _client(sim.port)  # SERIAL0: ArduPilot's secure channel accepts unsigned
        assert _acked(secure)
        secure.close()
        assert KEY.hex() not in sim.log()


@pytest.mark.slow
def test_a_replayed_signed_frame_is_rejected(key_file):
    with start_sitl("copter", extra=["--signing-key-file", str(key_file)]) as sim:
        conn = _client(sim.port + 2, key=KEY)
        cmd = mavlink.MAVLink_command_long_message(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION,
                                                   0, 0, 0, 0, 0, 0)
        frame = cmd.pack(conn.mav)
        conn.mav.seq = (conn.mav.seq + 1) % 256
        conn.write(frame)
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2) is not None
        conn.write(frame)  # same bytes: same timestamp on the same stream
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2) is None
        assert _acked(conn)  # a fresh frame still passes
        conn.close()


@pytest.mark.slow
def test_setup_signing_enables_then_disables_signing():
    with start_sitl("copter") as sim:
        radio = _client(sim.port + 2)
        assert _acked(radio)  # no key yet: everything passes
        usb = _client(sim.port)
        now = int((time.time() - 1420070400) * 100_000)
        usb.mav.setup_signing_send(1, 1, list(KEY), now)
        time.sleep(0.5)
        assert not _acked(radio), "unsigned command accepted after SETUP_SIGNING"
        signed = _client(sim.port + 2, key=KEY)
        assert _acked(signed)
        _signed_heartbeat(signed, KEY)
        signed.mav.setup_signing_send(1, 1, [0] * 32, 0)  # over the radio, signed: accepted
        time.sleep(0.5)
        assert _acked(radio), "signing still on after an all-zero SETUP_SIGNING"
        for c in (radio, usb, signed):
            c.close()


@pytest.mark.slow
def test_signing_timestamp_survives_a_reboot(key_file):
    with start_sitl("copter", speedup=10, extra=["--signing-key-file", str(key_file)]) as sim:
        conn = _client(sim.port + 2, key=KEY)
        _, before = _signed_heartbeat(conn, KEY)
        conn.mav.command_long_send(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0)  # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3) is not None
        conn.close()
        time.sleep(1.5)
        # the rebooted SITL boots once a client comes to SERIAL0 (tcp:0:wait), as arducopter does
        _wait_port(sim.port, sim.proc, 10.0)
        conn = _client(sim.port + 2, key=KEY, link_id=8)
        _, after = _signed_heartbeat(conn, KEY)
        # stored timestamp + one minute (10 us units): never goes back, so old frames stay replays
        assert after >= before + 60 * 100_000
        assert _acked(conn)
        conn.close()


# ----------------------------------------------------------------------------- the bridge side
@pytest.mark.slow
async def test_bridge_signs_everything_for_a_signed_sitl(key_file):
    with start_sitl("copter", extra=["--signing-key-file", str(key_file), "--gps-warmup", "0"]) as sim:
        async with await connect(sim.url_serial1, signing_key=KEY) as link:
            v = await link.wait_vehicle(timeout=10)
            ack = await v.command_long(MAV_CMD_REQUEST_MESSAGE, AUTOPILOT_VERSION)
            assert ack.result == 0
            await v.set_param("WPNAV_SPEED", 750.0)
            assert await v.get_param("WPNAV_SPEED") == 750.0
            assert link.frame_stats["rejected_unsigned"] == 0
        async with await connect(sim.url_serial1) as plain:  # no key: hears the vehicle, is not obeyed
            v = await plain.wait_vehicle(timeout=10)
            with pytest.raises(CommandTimeout):
                await v.command_long(MAV_CMD_REQUEST_MESSAGE, AUTOPILOT_VERSION, retries=1, timeout_s=0.5)
        wrong = hashlib.sha256(b"wrong").digest()
        async with await connect(sim.url_serial1, signing_key=wrong) as bad:
            with pytest.raises(LinkTimeout):
                await bad.wait_vehicle(timeout=3)
            assert bad.frame_stats["rejected_unsigned"] > 0


async def _serve_frames(frames: list[bytes]) -> tuple[asyncio.base_events.Server, int]:
    async def handle(reader, writer):
        for f in frames:
            writer.write(f)
            await writer.drain()
            await asyncio.sleep(0.01)
        await reader.read()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    return server, server.sockets[0].getsockname()[1]


async def test_bridge_drops_unsigned_spoofed_vehicle_but_keeps_radio_status():
    spoof = MavCodec(1, 1)  # an attacker without the key
    hb = message("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
    radio = message("RADIO_STATUS", rssi=200, remrssi=190, txbuf=90, noise=40, remnoise=41)
    frames = [spoof.encode(hb) for _ in range(5)] + [MavCodec(51, 68).encode(radio)]
    server, port = await _serve_frames(frames)
    url = f"tcp:127.0.0.1:{port}"
    async with server, await connect(url, signing_key=KEY, heartbeat_interval_s=None) as link:
        sub = link.subscribe("RADIO_STATUS")
        assert (await sub.get(timeout=3)).rssi == 200
        with pytest.raises(LinkTimeout):
            await link.wait_vehicle(timeout=0.5)
        assert link.frame_stats["rejected_unsigned"] == 5


def _signed_frame(key: bytes, tstamp: int, link_id: int = 0, forge: bool = False) -> bytes:
    codec = MavCodec(1, 1, signing_key=key, link_id=link_id, initial_timestamp=tstamp)
    frame = bytearray(codec.encode(message("HEARTBEAT", type=2, autopilot=3, mavlink_version=3)))
    if forge:
        frame[-1] ^= 0xFF
    return bytes(frame)


def test_a_forged_frame_cannot_lock_out_a_stream():
    """A badly signed frame with a far-future timestamp must not move the stream (C order)."""
    t0 = 10**10
    rx = MavCodec(255, 190, signing_key=KEY, initial_timestamp=t0)
    assert rx.feed(_signed_frame(KEY, t0 + 1000)) != []
    assert rx.feed(_signed_frame(KEY, 2**47, forge=True)) == []
    assert rx.rejected_frames == 1
    assert [m.get_type() for m in rx.feed(_signed_frame(KEY, t0 + 1001))] == ["HEARTBEAT"]
    assert rx.feed(_signed_frame(KEY, t0 + 1001)) == []  # replay
    assert rx.signing_timestamp == t0 + 1001  # ours follows the highest accepted
    assert rx.feed(_signed_frame(KEY, t0 + 1001 - 6000 * 1000 - 1, link_id=3)) == []  # new stream > 1 min old
    assert rx.feed(_signed_frame(KEY, t0 + 1001 - 6000 * 1000, link_id=4)) != []  # exactly 1 min: accepted
    assert rx.rejected_frames == 3


def test_the_codec_counts_bad_crc_and_unknown_ids():
    tx, rx = MavCodec(1, 1), MavCodec()
    good = tx.encode(message("HEARTBEAT", type=2, autopilot=3, mavlink_version=3))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x55
    unknown = bytearray(good)
    unknown[7:10] = struct.pack("<I", 0xABCDE)[:3]  # msgid 703710: not in the dialect
    got = rx.feed(bytes(bad_crc) + bytes(unknown) + good)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert (rx.bad_frames, rx.unknown_frames) == (1, 1)

