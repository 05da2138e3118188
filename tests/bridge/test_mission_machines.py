"""Mission transfer state machines against a port of ArduPilot's server, on a fake clock."""

from __future__ import annotations

import pytest

from autopilot_bridge.codec import message
from autopilot_bridge.errors import MissionTransferError, MissionTransferTimeout
from autopilot_bridge.mission_transfer import (
    ClearMachine,
    DownloadMachine,
    TransferParams,
    UploadMachine,
)
from autopilot_bridge.types import MissionResult, items_equal
from tests.bridge.ap_peer import HOME, ApMissionServer, simulate
from tests.bridge.conftest import make_items


def _src(m, sysid=1, compid=1):
    """Give a hand-built message a source (as if decoded from the vehicle)."""
    m._header = type("H", (), {"srcSystem": sysid, "srcComponent": compid, "seq": 0})()
    return m


def _req(seq, kind="MISSION_REQUEST", mission_type=0):
    return _src(message(kind, target_system=255, target_component=190, seq=seq,
                        mission_type=mission_type))


def _ack(result, mission_type=0):
    return _src(message("MISSION_ACK", target_system=255, target_component=190, type=result,
                        mission_type=mission_type))


def _assert_stored(server, items):
    assert len(server.items) == len(items)
    assert all(items_equal(a, b) for a, b in zip(items[1:], server.items[1:]))


@pytest.mark.parametrize("loss, seed", [(0.0, 0), (0.1, 1), (0.3, 2), (0.3, 3)])
def test_upload_500_items_intact_through_loss(loss, seed):
    items = make_items(500)
    server = ApMissionServer()
    up = UploadMachine(items, target_system=1)
    simulate(up, server, loss=loss, rng=seed)
    assert up.done and up.error is None
    _assert_stored(server, items)
    assert up.stats["restarts"] == 0          # never let the vehicle's 8 s cancel fire


def test_upload_lossless_sends_each_item_about_once():
    items = make_items(200)
    up = UploadMachine(items, target_system=1)
    simulate(up, ApMissionServer(), loss=0.0)
    assert up.ack_result == MissionResult.ACCEPTED
    assert up.stats["retransmits"] <= 20       # duplicates suppressed, no timer resends


def test_upload_at_speedup_10_survives_fast_vehicle_timers():
    items = make_items(300)
    server = ApMissionServer(time_scale=10.0)   # vehicle cancels after 0.8 s of our time
    up = UploadMachine(items, target_system=1)
    simulate(up, server, loss=0.3, rng=5)
    assert up.error is None
    _assert_stored(server, items)


def test_upload_resends_count_after_timeout():
    dropped = []

    def drop_first_count(m, direction):
        if m.get_type() == "MISSION_COUNT" and not dropped:
            dropped.append(m)
            return []
        return [m]

    up = UploadMachine(make_items(5), target_system=1)
    simulate(up, ApMissionServer(), tamper=drop_first_count)
    assert dropped and up._count_sends == 2 and up.error is None


def test_upload_answers_request_int_and_duplicates():
    items = make_items(3)
    up = UploadMachine(items, target_system=1, params=TransferParams(window=0))
    up.start(0.0)
    out = up.step(_req(0, "MISSION_REQUEST_INT"), 0.01)
    assert [m.get_type() for m in out] == ["MISSION_ITEM_INT"] and out[0].seq == 0
    again = up.step(_req(0), 1.01)                   # the vehicle's 1 s re-request
    assert [m.seq for m in again] == [0]
    assert up.step(_req(1), 1.02)[0].seq == 1
    assert up.step(_req(0), 1.03) == []             # stale request after progress: ignored


def test_upload_streams_window_ahead():
    up = UploadMachine(make_items(20), target_system=1, params=TransferParams(window=4))
    up.start(0.0)
    assert [m.seq for m in up.step(_req(0), 0.01)] == [0, 1, 2, 3, 4]
    assert [m.seq for m in up.step(_req(1), 0.011)] == [5]   # 1 was sent 1 ms ago


def test_upload_nack_is_not_fatal_and_triggers_one_resend():
    up = UploadMachine(make_items(20), target_system=1, params=TransferParams(window=4))
    up.start(0.0)
    up.step(_req(0), 0.01)
    up.step(_req(1), 0.02)
    out = up.step(_ack(MissionResult.INVALID_SEQUENCE), 0.03)
    assert [m.seq for m in out] == [1, 2, 3, 4, 5]           # go back to the awaited seq
    assert up.step(_ack(MissionResult.INVALID_SEQUENCE), 0.031) == []   # holdoff
    assert not up.done and up.stats["nacks"] == 2


def test_upload_timer_resends_from_awaited_seq():
    up = UploadMachine(make_items(10), target_system=1, params=TransferParams(window=2))
    up.start(0.0)
    up.step(_req(0), 0.01)
    assert up.step(None, 0.02) == []
    out = up.step(None, up.deadline)
    assert [m.seq for m in out] == [0, 1, 2]
    assert up.deadline - 0.01 < 0.5                         # well under ArduPilot's 1 s


def test_upload_restarts_after_cancel_then_gives_up():
    up = UploadMachine(make_items(10), target_system=1, params=TransferParams(max_restarts=1))
    up.start(0.0)
    up.step(_req(0), 0.01)
    out = up.step(_ack(MissionResult.OPERATION_CANCELLED), 9.0)
    assert [m.get_type() for m in out] == ["MISSION_COUNT"] and up.phase == "count"
    up.step(_req(0), 9.01)
    up.step(_ack(MissionResult.OPERATION_CANCELLED), 18.0)
    assert up.done and up.error.result == MissionResult.OPERATION_CANCELLED
    assert up.error.phase == "upload"


def test_upload_cancelled_by_vehicle_timeout_recovers():
    """Everything GCS->vehicle is lost for 9 s: the vehicle cancels, the client restarts."""
    items = make_items(30)
    server = ApMissionServer()
    state = {"blackout": False, "n": 0}

    def blackout(m, direction):
        if direction == "to_vehicle" and m.get_type() == "MISSION_ITEM_INT":
            state["n"] += 1
            if state["n"] == 10:
                state["blackout"] = True
        if state["blackout"] and direction == "to_gcs" and m.get_type() == "MISSION_ACK" \
                and m.type == MissionResult.OPERATION_CANCELLED:
            state["blackout"] = False
            return [m]
        return [] if state["blackout"] and direction == "to_vehicle" else [m]

    up = UploadMachine(items, target_system=1, params=TransferParams(stall_timeout_s=20))
    simulate(up, server, tamper=blackout)
    assert up.error is None and up.stats["restarts"] == 1
    _assert_stored(server, items)


def test_upload_reports_denied_when_another_gcs_uploads():
    server = ApMissionServer()
    other = _src(message("MISSION_COUNT", target_system=1, target_component=1, count=5), 250, 1)
    server.handle(other, 0.0)
    up = UploadMachine(make_items(5), target_system=1)
    simulate(up, server)
    assert isinstance(up.error, MissionTransferError)
    assert up.error.result == MissionResult.DENIED and up.error.phase == "count"


def test_upload_reports_no_space():
    up = UploadMachine(make_items(50), target_system=1)
    simulate(up, ApMissionServer(max_items=20))
    assert up.error.result == MissionResult.NO_SPACE
    assert "MAV_MISSION_NO_SPACE" in str(up.error)


def test_upload_reports_rejected_item_with_its_seq():
    server = ApMissionServer()
    server.reject_seq = 7
    up = UploadMachine(make_items(20), target_system=1)
    simulate(up, server)
    assert up.error.result == MissionResult.INVALID_PARAM1 and up.error.item_seq == 7
    assert str(up.error) == "upload failed: MAV_MISSION_INVALID_PARAM1 at item 7"


def test_upload_times_out_when_vehicle_silent():
    up = UploadMachine(make_items(5), target_system=1, params=TransferParams(stall_timeout_s=2))
    now = 0.0
    up.start(now)
    sends = 0
    while not up.done:
        now = up.deadline
        sends += len(up.step(None, now))
    assert isinstance(up.error, MissionTransferTimeout) and up.error.phase == "count"
    assert now == pytest.approx(2.0) and sends >= 10


def test_upload_lost_final_ack_ends_as_maybe_complete():
    def drop_accept(m, direction):
        return [] if m.get_type() == "MISSION_ACK" and m.type == 0 else [m]

    items = make_items(12)
    server = ApMissionServer()
    up = UploadMachine(items, target_system=1)
    simulate(up, server, tamper=drop_accept)
    assert up.done and up.error is None and up.maybe_complete
    assert up.ack_result == MissionResult.ERROR
    _assert_stored(server, items)


def test_upload_ignores_other_mission_types_and_rejects_bad_seqs():
    up = UploadMachine(make_items(3), target_system=1)
    up.start(0.0)
    assert up.step(_req(0, mission_type=1), 0.01) == []
    with pytest.raises(ValueError, match="seq"):
        UploadMachine([make_items(3)[0], make_items(3)[2]], target_system=1)


def test_fence_upload_and_download():
    items = make_items(6, mission_type=1, home=False)
    items = [it.__class__(**{**{f: getattr(it, f) for f in it.__dataclass_fields__},
                             "command": 5001, "param1": 6.0, "frame": 0}) for it in items]
    server = ApMissionServer(mission_type=1)
    up = UploadMachine(items, target_system=1, mission_type=1)
    simulate(up, server, loss=0.2, rng=4)
    assert up.error is None
    dl = DownloadMachine(target_system=1, mission_type=1)
    simulate(dl, server, loss=0.2, rng=5)
    assert all(items_equal(a, b, compare_home=True) for a, b in zip(items, dl.items))
    assert len(dl.items) == 6 and dl.items[0].mission_type == 1


@pytest.mark.parametrize("loss, seed", [(0.0, 0), (0.3, 1)])
def test_download_pipelined_through_loss(loss, seed):
    items = make_items(300)
    server = ApMissionServer()
    server.items = list(items)
    dl = DownloadMachine(target_system=1)
    simulate(dl, server, loss=loss, rng=seed)
    assert dl.error is None and len(dl.items) == 300
    assert dl.items[0] == HOME                                  # seq 0 reads back as home
    assert all(items_equal(a, b) for a, b in zip(items[1:], dl.items[1:]))


def test_download_denied_during_upload():
    server = ApMissionServer()
    server.handle(_src(message("MISSION_COUNT", target_system=1, target_component=1,
                               count=5), 250, 1), 0.0)
    dl = DownloadMachine(target_system=1)
    simulate(dl, server)
    assert dl.error.result == MissionResult.DENIED and dl.error.phase == "download"


def test_download_restarts_when_count_changes():
    dl = DownloadMachine(target_system=1, params=TransferParams(download_window=2))
    dl.start(0.0)
    count = lambda n: _src(message("MISSION_COUNT", target_system=255, count=n))
    assert [m.seq for m in dl.step(count(5), 0.01)] == [0, 1]
    assert dl.step(count(5), 0.02) == []
    assert [m.seq for m in dl.step(count(3), 0.03)] == [0, 1]
    assert dl.n == 3


def test_download_empty_and_timeout():
    server = ApMissionServer(mission_type=2)
    dl = DownloadMachine(target_system=1, mission_type=2)
    simulate(dl, server)
    assert dl.error is None and dl.items == []
    silent = DownloadMachine(target_system=1, params=TransferParams(stall_timeout_s=1.5))
    silent.start(0.0)
    while not silent.done:
        silent.step(None, silent.deadline)
    assert isinstance(silent.error, MissionTransferTimeout) and silent.error.phase == "download"


def test_clear_accepted_through_loss_and_refused_while_running():
    server = ApMissionServer()
    server.items = make_items(10)
    cl = ClearMachine(target_system=1)
    simulate(cl, server, loss=0.5, rng=3)
    assert cl.error is None and len(server.items) == 1
    server.armed_running = True
    cl2 = ClearMachine(target_system=1)
    simulate(cl2, server)
    assert cl2.error.result == MissionResult.ERROR and cl2.error.phase == "clear"


def test_upload_stale_error_from_earlier_transfer_does_not_restart():
    up = UploadMachine(make_items(30), target_system=1, params=TransferParams(window=2))
    up.start(0.0)
    up.step(_req(0), 0.01)
    assert up.step(_ack(MissionResult.ERROR), 0.02) == []       # late answer to stray items
    up.step(_req(1), 0.05)                                       # ... and the vehicle goes on
    up.step(None, 2.0)
    assert up.stats["restarts"] == 0 and not up.done


def test_upload_error_then_silence_restarts():
    up = UploadMachine(make_items(30), target_system=1, params=TransferParams(window=2))
    up.start(0.0)
    up.step(_req(0), 0.01)
    up.step(_ack(MissionResult.ERROR), 0.02)
    now = 0.02
    while up.phase != "count" and now < 5:
        now = up.deadline
        up.step(None, now)
    assert up.stats["restarts"] == 1 and now < 2.0


def test_upload_stale_accepted_before_last_item_is_ignored():
    up = UploadMachine(make_items(30), target_system=1)
    up.start(0.0)
    up.step(_req(0), 0.01)
    up.step(_ack(MissionResult.ACCEPTED), 0.02)
    assert not up.done


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_upload_names_the_rejected_item_even_through_loss(seed):
    server = ApMissionServer()
    server.reject_seq = 23
    up = UploadMachine(make_items(60), target_system=1)
    simulate(up, server, loss=0.2, rng=seed)
    assert up.error.result == MissionResult.INVALID_PARAM1 and up.error.item_seq == 23
