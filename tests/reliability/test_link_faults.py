"""Link faults over a whole mission: the real ``gcs run`` against ``python -m sitl`` copter and rover
subprocesses, driving the rover to the goal while the links misbehave (the scenarios, worlds and
checks are in :mod:`tests.reliability.link_scenarios`):

* 30 % loss with 5 % duplication and 5 % reordering on both vehicle links, at speedup 10 and 1;
* a 20 s cut of the copter link mid-survey through a TCP relay;
* the rover rebooted while it drives (forced, from a second GCS);
* a second GCS on the rover: an upload left stalled across the daemon's route uploads, then a
  mission of its own completed while the rover drives.

Together about 6 min wall (the speedup-1 run about 2 min of it).
"""

from __future__ import annotations

import contextlib
import time

import pytest

from tests.helpers.relay import TcpRelay
from tests.helpers.second_gcs import SecondGcs

pytest.importorskip("sitl.world.world")

from tests.reliability.link_scenarios import (
    check_cut,
    check_loss,
    check_reboot,
    check_second_gcs,
    run_cut,
    run_loss,
    run_reboot,
    run_second_gcs,
)


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_relay_cuts_and_restores_a_sitl_link() -> None:
    """The relay itself: a black hole keeps the connection and passes nothing until it ends; a drop
    closes the connection and refuses new ones until it ends; then heartbeats flow again."""
    import socket

    from tests.helpers.sitl_proc import start_sitl

    def wait_restored(relay: TcpRelay) -> None:
        while relay.cutting:
            time.sleep(0.05)

    with start_sitl("rover", speedup=10, extra=["--sysid", "2"]) as r, TcpRelay(r.port) as relay:
        with SecondGcs(relay.url, target_system=2) as gcs:
            relay.cut(2.0, mode="blackhole")
            time.sleep(0.3)
            while gcs.m.recv_match(blocking=False) is not None:  # what crossed before the cut
                pass
            assert gcs.m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0) is None
            wait_restored(relay)
            assert gcs.m.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None  # same connection
        with socket.create_connection(("127.0.0.1", relay.port), timeout=5.0) as conn:
            while relay.stats.accepted < 2:  # relayed, not only in the listen backlog
                time.sleep(0.02)
            relay.cut(2.0, mode="drop")
            end = time.monotonic() + 1.5
            with contextlib.suppress(ConnectionResetError):  # closed with bytes unread: a reset
                while time.monotonic() < end and conn.recv(65536):
                    pass
            assert time.monotonic() < end, "the relayed connection was not closed"
            with pytest.raises(ConnectionRefusedError):
                socket.create_connection(("127.0.0.1", relay.port), timeout=1.0).close()
        wait_restored(relay)
        time.sleep(0.2)
        with SecondGcs(relay.url, target_system=2, timeout_s=5.0) as gcs:
            assert gcs.m.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None
        assert relay.stats.discarded > 0 and relay.stats.accepted == 3, relay.stats


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_loss_dup_reorder_on_both_links_whole_mission_at_speedup_10(tmp_path) -> None:
    check_loss(run_loss(tmp_path, speedup=10))


@pytest.mark.slow
@pytest.mark.timeout(330)
def test_loss_dup_reorder_on_both_links_whole_mission_at_speedup_1(tmp_path) -> None:
    check_loss(run_loss(tmp_path, speedup=1))


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_copter_link_cut_for_20_s_mid_survey_reconnects_and_resynchronises(tmp_path) -> None:
    check_cut(run_cut(tmp_path))


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_rover_rebooted_while_driving_is_detected_and_driven_on_to_the_goal(tmp_path) -> None:
    check_reboot(run_reboot(tmp_path))


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_second_gcs_stalling_then_uploading_its_own_mission_to_the_rover(tmp_path) -> None:
    check_second_gcs(run_second_gcs(tmp_path))
