"""ArduPilot mission-protocol edge cases, driven with raw pymavlink messages over TCP.

Expected behaviour is ArduPilot's ``MissionItemProtocol.cpp`` (see
``../shared/reference/protocol.md`` §2.1): timers run in simulated time, so
wall-clock intervals are multiplied by the speedup.
"""

from __future__ import annotations

import time

import pytest

from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import (CMAC, collect, command, connect, download, item_int, mavlink,
                                  offset, set_mode, upload, wait, wait_fix, wait_with_texts)

SPEEDUP = 5.0
ACCEPTED, ERROR, NO_SPACE, INVALID_SEQUENCE, DENIED, CANCELLED = 0, 1, 4, 13, 14, 15


def _mission(conn, n_wp: int = 3, alt: float = 20.0) -> list:
    items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1], alt=CMAC[2])]
    for k in range(1, n_wp + 1):
        lat, lon = offset(CMAC[0], CMAC[1], 15.0 * k, 5.0 * k)
        items.append(item_int(conn, k, 16, 3, lat=lat, lon=lon, alt=alt + k))
    return items


@pytest.fixture(scope="module")
def copter():
    with start_sitl("copter", speedup=SPEEDUP) as sim:
        yield sim


def _ack(conn, timeout=5.0):
    return wait(conn, "MISSION_ACK", None, timeout)


def _drain(conn):
    while conn.recv_match(blocking=False) is not None:
        pass


def test_invalid_sequence_is_not_fatal_and_requests_are_mission_request(copter):
    conn = connect(copter.url)
    items = _mission(conn)
    conn.mav.mission_count_send(1, 1, len(items), 0)
    req = wait(conn, ["MISSION_REQUEST", "MISSION_REQUEST_INT"])
    assert req.get_type() == "MISSION_REQUEST" and req.seq == 0  # id 40, as ArduPilot
    conn.mav.send(items[2])                                       # wrong seq
    assert _ack(conn).type == INVALID_SEQUENCE
    for seq in range(len(items)):                                 # transfer goes on
        if seq:
            req = wait(conn, "MISSION_REQUEST")
        assert req.seq == seq
        conn.mav.send(items[seq])
    assert _ack(conn).type == ACCEPTED
    assert [i.z for i in download(conn)[1:]] == pytest.approx([21.0, 22.0, 23.0])


@pytest.mark.slow
def test_request_resent_after_1s_and_upload_cancelled_after_8s_keeping_truncation(copter):
    conn = connect(copter.url)
    items = _mission(conn, 4)
    assert upload(conn, items) == ACCEPTED
    _drain(conn)
    conn.mav.mission_count_send(1, 1, 3, 0)            # truncates to 3, then goes silent
    t0 = time.monotonic()
    wait(conn, "MISSION_REQUEST", lambda m: m.seq == 0)
    t_first = time.monotonic()
    wait(conn, "MISSION_REQUEST", lambda m: m.seq == 0, 3)
    resend_sim_s = (time.monotonic() - t_first) * SPEEDUP
    ack, texts = wait_with_texts(conn, "MISSION_ACK", None, 4)  # ArduPilot: the text first
    cancel_sim_s = (time.monotonic() - t0) * SPEEDUP
    assert ack.type == CANCELLED
    assert 0.8 <= resend_sim_s <= 1.8, resend_sim_s
    assert 7.5 <= cancel_sim_s <= 9.5, cancel_sim_s
    assert "Mission upload timeout" in texts
    back = download(conn)
    assert len(back) == 3  # the MISSION_COUNT truncation stays: uploads are not atomic
    assert [i.z for i in back[1:]] == pytest.approx([21.0, 22.0])


def test_second_uploader_denied_and_download_denied_during_upload(copter):
    a = connect(copter.url, sysid=255, compid=190)
    b = connect(copter.url_serial1, sysid=250, compid=191)  # another GCS on SERIAL1
    items = _mission(a)
    a.mav.mission_count_send(1, 1, len(items), 0)
    req = wait(a, "MISSION_REQUEST")
    b.mav.mission_count_send(1, 1, 2, 0)
    assert wait(b, "MISSION_ACK").type == DENIED
    b.mav.send(item_int(b, 0, 16, 0, lat=CMAC[0], lon=CMAC[1]))  # right seq, wrong sender
    # ArduPilot NACKs on the *uploading* link, addressed to the intruder
    nack = wait(a, "MISSION_ACK", lambda m: m.target_system == 250)
    assert nack.type == DENIED
    a.mav.mission_request_list_send(1, 1, 0)
    assert wait(a, "MISSION_ACK").type == DENIED
    for seq in range(len(items)):  # A is not disturbed
        if seq:
            req = wait(a, "MISSION_REQUEST")
        a.mav.send(items[req.seq])
    assert wait(a, "MISSION_ACK").type == ACCEPTED


def test_no_space_count_zero_partial_write_and_out_of_range(copter):
    conn = connect(copter.url)
    conn.mav.mission_count_send(1, 1, 701, 0)
    assert _ack(conn).type == NO_SPACE
    items = _mission(conn, 4)
    assert upload(conn, items) == ACCEPTED
    # partial write of item 2 only
    conn.mav.mission_write_partial_list_send(1, 1, 2, 2, 0)
    req = wait(conn, "MISSION_REQUEST")
    assert req.seq == 2
    lat, lon = offset(CMAC[0], CMAC[1], 99.0, 0.0)
    conn.mav.send(item_int(conn, 2, 16, 3, lat=lat, lon=lon, alt=77.0))
    assert _ack(conn).type == ACCEPTED
    back = download(conn)
    assert [i.z for i in back[1:]] == pytest.approx([21.0, 77.0, 23.0, 24.0])
    conn.mav.mission_write_partial_list_send(1, 1, 9, 9, 0)
    assert _ack(conn).type == ERROR
    # reading beyond the end: MISSION_COUNT re-sent and an ERROR ack
    conn.mav.mission_request_int_send(1, 1, 40, 0)
    assert wait(conn, "MISSION_COUNT").count == 5
    assert _ack(conn).type == ERROR
    # count 0 completes at once (how MAVSDK clears)
    conn.mav.mission_count_send(1, 1, 0, 0)
    assert _ack(conn).type == ACCEPTED
    assert wait(conn, "MISSION_CURRENT").total == 0


def test_seq0_is_home_and_legacy_request_gets_mission_item(copter):
    conn = connect(copter.url)
    items = _mission(conn)
    items[0] = item_int(conn, 0, 16, 0, lat=1.0, lon=2.0, alt=3.0)  # a bogus "home"
    assert upload(conn, items) == ACCEPTED
    back = download(conn)
    assert abs(back[0].x * 1e-7 - CMAC[0]) < 1e-6 and abs(back[0].y * 1e-7 - CMAC[1]) < 1e-6
    conn.mav.mission_request_send(1, 1, 1)
    it, texts = wait_with_texts(conn, "MISSION_ITEM")   # the warning may come first
    assert it.seq == 1 and abs(it.z - 21.0) < 1e-3
    assert abs(it.x - items[1].x * 1e-7) < 1e-5
    texts += [m.text for m in collect(conn, "STATUSTEXT", 0.3)]
    assert "got MISSION_REQUEST; use MISSION_REQUEST_INT!" in texts


def test_set_current_command_and_message(copter):
    conn = connect(copter.url)
    assert upload(conn, _mission(conn)) == ACCEPTED
    assert command(conn, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 2) == 0
    assert wait(conn, "MISSION_CURRENT", lambda m: m.seq == 2).total == 3
    assert command(conn, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 42) == mavlink.MAV_RESULT_DENIED
    conn.mav.mission_set_current_send(1, 1, 3)
    assert wait(conn, "MISSION_CURRENT", lambda m: m.seq == 3).seq == 3


def test_fence_and_rally_transfers_and_unknown_type(copter):
    conn = connect(copter.url)
    fence = []
    for k, (n, e) in enumerate([(-50, -50), (-50, 50), (50, 50), (50, -50)]):
        lat, lon = offset(CMAC[0], CMAC[1], n, e)
        fence.append(item_int(conn, k, 5001, 0, 4, lat=lat, lon=lon, mission_type=1))
    assert upload(conn, fence, mission_type=1) == ACCEPTED
    assert len(download(conn, mission_type=1)) == 4
    lat, lon = offset(CMAC[0], CMAC[1], 30, 30)
    rally = [item_int(conn, 0, 5100, 0, lat=lat, lon=lon, alt=20, mission_type=2)]
    assert upload(conn, rally, mission_type=2) == ACCEPTED
    assert download(conn, mission_type=2)[0].x == rally[0].x
    bad = [item_int(conn, 0, 16, 3, lat=lat, lon=lon, mission_type=1)]  # not a fence command
    conn.mav.mission_count_send(1, 1, 1, 1)
    wait(conn, "MISSION_REQUEST")
    conn.mav.send(bad[0])
    assert _ack(conn).type == mavlink.MAV_MISSION_UNSUPPORTED
    # the waypoint mission is untouched by fence/rally transfers
    conn.mav.mission_count_send(1, 1, 1, 7)
    assert _ack(conn).type == mavlink.MAV_MISSION_UNSUPPORTED


@pytest.mark.slow
def test_clear_refused_while_running_armed_and_upload_allowed_in_auto():
    with start_sitl("rover", speedup=SPEEDUP) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        items = _mission(conn, 3, alt=0.0)
        assert upload(conn, items) == ACCEPTED
        assert set_mode(conn, 10) == 0 and command(conn, 400, 1) == 0
        wait(conn, "MISSION_CURRENT", lambda m: m.seq == 1 and m.mission_state == 3)
        conn.mav.mission_clear_all_send(1, 1, 0)
        assert _ack(conn).type == ERROR
        # a new mission while AUTO runs: accepted, the rover carries on from its current seq
        new = _mission(conn, 3, alt=0.0)
        lat, lon = offset(CMAC[0], CMAC[1], 10.0, -20.0)
        new[2] = item_int(conn, 2, 16, 3, lat=lat, lon=lon)
        assert upload(conn, new) == ACCEPTED
        cur = wait(conn, "MISSION_CURRENT", None)
        assert cur.seq >= 1 and cur.mission_state == 3
        wait(conn, "MISSION_ITEM_REACHED", lambda m: m.seq == 2, 30)
        pos = wait(conn, "GLOBAL_POSITION_INT")
        assert command(conn, 400, 0) == 0
        conn.mav.mission_clear_all_send(1, 1, 0)
        assert _ack(conn).type == ACCEPTED
    from tests.sitl.mavclient import distance_m
    assert distance_m(pos.lat * 1e-7, pos.lon * 1e-7, lat, lon) < 6.0  # drove to the NEW item 2


@pytest.mark.slow
def test_an_upload_in_the_start_up_gets_no_space_then_goes_through():
    """``MissionItemProtocol::handle_mission_count``: count > ``max_items()`` -> NO_SPACE and
    "Only N items are supported". Until ``AP_Mission::init()`` (part-way through
    ``init_ardupilot``) N is 0, and the link already answers: as ArduPilot 4.7 SITL answered
    the mission-flow uploads (issue 26). Once the start-up is over the same upload is accepted."""
    with start_sitl("copter", speedup=1) as sim:
        conn = connect(sim.url, after_boot=False)
        items = _mission(conn)
        conn.mav.mission_count_send(1, 1, len(items), 0)
        ack, before = wait_with_texts(conn, "MISSION_ACK", None, 5)
        texts = before + [m.text for m in collect(conn, "STATUSTEXT", 0.3)]
        early = conn.messages["HEARTBEAT"]
        wait(conn, "HEARTBEAT", lambda m: m.system_status != 1, 10)   # MAV_STATE_BOOT no more
        again = upload(conn, items)
        back = download(conn)
    assert early.system_status == 1                                   # MAV_STATE_BOOT
    assert ack.type == NO_SPACE and "Only 0 items are supported" in texts
    assert again == ACCEPTED and len(back) == len(items)
