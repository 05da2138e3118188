"""sitl.frames: whole CRC-checked MAVLink v1/v2 frames out of a byte stream, byte for byte."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.frames import NO_TARGET, FrameSplitter, message_info

KEY = bytes(range(32))


def _encoder(sysid: int, compid: int = 1, *, signed: bool = False) -> mav.MAVLink:
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if signed:
        enc.signing.secret_key = KEY
        enc.signing.sign_outgoing = True
        enc.signing.link_id = 3
        enc.signing.timestamp = 123456789
    return enc


def _heartbeat(sysid: int, **kw) -> bytes:
    return bytes(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(_encoder(sysid, **kw)))


def _command(sysid: int, target: int, target_comp: int = 1, *, v1: bool = False, **kw) -> bytes:
    msg = mav.MAVLink_command_long_message(target, target_comp, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(_encoder(sysid, **kw), force_mavlink1=v1))


def test_message_info_offsets_match_the_wire_layout():
    # MISSION_ITEM_INT: 4 floats, 2 int32, 1 float, 2 uint16 = 32 bytes, then target_system
    info = message_info(73)
    assert (info.target_system_ofs, info.target_component_ofs) == (32, 33)
    # SET_MODE: custom_mode (uint32) first, then target_system; no target_component
    info = message_info(11)
    assert (info.target_system_ofs, info.target_component_ofs) == (4, None)
    assert message_info(2**23) is None


def test_v2_v1_and_signed_frames_come_out_whole_and_identical():
    raws = [_heartbeat(1), _command(255, 2, v1=True), _command(255, 1, signed=True)]
    assert raws[1][0] == 0xFE and raws[2][2] & 1                   # a v1 frame; a signed v2 frame
    s = FrameSplitter()
    frames = s.feed(b"".join(raws))
    assert [f.data for f in frames] == raws
    assert [(f.src_system, f.src_component, f.target_system, f.target_component) for f in frames] == [
        (1, 1, NO_TARGET, NO_TARGET), (255, 1, 2, 1), (255, 1, 1, 1)]
    assert [f.msgid for f in frames] == [0, 76, 76]
    assert (s.frames, s.bad_crc, s.skipped_bytes) == (3, 0, 0)


def test_frames_split_across_reads_wait_for_their_end():
    raw = _command(255, 2) + _heartbeat(2)
    s = FrameSplitter()
    out = []
    for i in range(len(raw)):                                      # one byte at a time
        out += s.feed(raw[i:i + 1])
    assert [f.data for f in out] == [raw[:len(raw) - len(_heartbeat(2))], _heartbeat(2)]


def test_a_cut_mavlink2_payload_reads_its_targets_as_broadcast():
    raw = _command(255, 0, 0)                                      # trailing zero bytes are cut
    assert raw[1] < 33                                             # the payload is shorter than 33
    (f,) = FrameSplitter().feed(raw)
    assert (f.target_system, f.target_component) == (0, 0)


def test_bad_crc_garbage_and_unknown_ids_are_dropped_and_the_stream_resynchronises():
    good = _command(255, 2)
    bad = bytearray(_command(255, 1))
    bad[12] ^= 0xFF                                                # a payload byte flipped
    unknown = bytearray(_heartbeat(1))
    unknown[7:10] = (0xFF, 0xFF, 0x7F)                             # msgid 0x7FFFFF: not in the dialect
    s = FrameSplitter()
    frames = s.feed(b"Init Gyro\r\n" + bytes(bad) + bytes(unknown) + good)
    assert [f.data for f in frames] == [good]
    assert s.bad_crc >= 1 and s.unknown_id >= 1
    assert s.skipped_bytes == len(b"Init Gyro\r\n") + len(bad) + len(unknown)
