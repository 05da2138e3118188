"""Bytes that are no MAVLink at all (the text ArduPilot SITL prints on SERIAL0 at boot) are counted
as such, apart from frames whose CRC fails."""

from __future__ import annotations

import asyncio

from autopilot_bridge import connect
from autopilot_bridge.codec import MavCodec, message

#: Console text as ArduPilot SITL writes it on SERIAL0 while it boots, between its MAVLink frames.
BOOT_TEXT = (b"Init ArduCopter V4.5.7 (2a3dc4b7)\r\n\r\nFree RAM: 65535\r\nFW Ver: 120\r\n"
             b"----------------------------------------\r\n\r\n\r\nInit Gyro", b"***\r\n\r\n", b"Ready to FLY ")


def _frames(n: int) -> tuple[list[bytes], bytes]:
    """``n`` valid HEARTBEAT frames of a copter (sysid 1) and one with a corrupted payload."""
    tx = MavCodec(1, 1)
    hb = message("HEARTBEAT", type=2, autopilot=3, base_mode=1, custom_mode=0, system_status=3, mavlink_version=3)
    good = [tx.encode(hb) for _ in range(n)]
    bad = bytearray(tx.encode(hb))
    bad[12] ^= 0x20  # a flipped bit in the payload: the CRC no longer matches
    return good, bytes(bad)


def _stream() -> tuple[bytes, int, int]:
    """Text, frames, more text, a corrupted frame, frames: the bytes, the text length and the good frames."""
    good, bad = _frames(5)
    text = sum(len(t) for t in BOOT_TEXT)
    data = BOOT_TEXT[0] + good[0] + BOOT_TEXT[1] + good[1] + good[2] + BOOT_TEXT[2] + bad + good[3] + good[4]
    return data, text, len(good)


async def _received(link, n: int, timeout_s: float = 5.0) -> None:
    async with asyncio.timeout(timeout_s):
        while link.received < n:
            await asyncio.sleep(0.01)


def test_text_between_frames_is_non_mavlink_data_and_a_corrupted_frame_a_crc_failure():
    data, text, n_good = _stream()
    for chunk in (len(data), 1, 7, 64):  # however the bytes arrive
        rx = MavCodec()
        got = [m for i in range(0, len(data), chunk) for m in rx.feed(data[i:i + chunk])]
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * n_good, chunk
        assert (rx.non_mavlink_bytes, rx.bad_frames, rx.unknown_frames) == (text, 1, 0), chunk
        assert rx.non_mavlink_text.endswith("------ Init Gyro*** Ready to FLY"), rx.non_mavlink_text


def test_binary_noise_is_counted_but_not_shown_as_text():
    good, _ = _frames(2)
    rx = MavCodec()
    assert len(rx.feed(b"\x00\x13\x37\x81\x82\x83\x84" + good[0] + good[1])) == 2
    assert (rx.non_mavlink_bytes, rx.bad_frames, rx.non_mavlink_text) == (7, 0, None)


async def test_sitl_boot_text_over_tcp_is_reported_as_non_mavlink_data_not_bad_crc():
    """A TCP peer that writes, as ArduPilot SITL on SERIAL0, its boot text between its first frames."""
    data, text, n_good = _stream()
    good, _ = _frames(40)

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writer.write(data)
        for frame in good:  # then HEARTBEATs only, as a booted vehicle
            await asyncio.sleep(0.05)
            writer.write(frame)
            await writer.drain()
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        async with await connect(f"tcp:127.0.0.1:{port}", heartbeat_interval_s=None) as link:
            v = await link.wait_vehicle(timeout=5)
            assert (v.sysid, v.kind) == (1, "copter")
            await _received(link, n_good + 1)  # the first burst and one HEARTBEAT after it
            stats = link.frame_stats
            assert (stats["non_mavlink_bytes"], stats["bad_crc"], stats["unknown_id"]) == (text, 1, 0)
            note = link.dropped_frames_note(every_s=0.0)
            assert note == (f"dropped frames so far: 1 with a bad CRC; {text} bytes of non-MAVLink data so far "
                            f"(text: {link.codec.non_mavlink_text!r})")
            assert "Init Gyro*** Ready to FLY" in note
            assert link.dropped_frames_note(every_s=0.0) is None  # nothing new
    finally:
        server.close()
        await server.wait_closed()


async def test_only_text_gives_no_dropped_frames_line():
    good, _ = _frames(20)

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writer.write(b"".join(BOOT_TEXT))
        for frame in good:
            writer.write(frame)
            await writer.drain()
            await asyncio.sleep(0.05)
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        async with await connect(f"tcp:127.0.0.1:{port}", heartbeat_interval_s=None) as link:
            await link.wait_vehicle(timeout=5)
            await _received(link, 2)
            note = link.dropped_frames_note(every_s=0.0)
            assert note.startswith(f"{sum(map(len, BOOT_TEXT))} bytes of non-MAVLink data so far (text: '")
            assert "bad CRC" not in note and "dropped frames" not in note
    finally:
        server.close()
        await server.wait_closed()
