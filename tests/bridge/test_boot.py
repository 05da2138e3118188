"""The bridge through ArduPilot's start-up (``init_ardupilot``), against ``python -m sitl``.

The link answers from the first HEARTBEAT, but until ``AP_Mission::init()`` a MISSION_COUNT
gets ``MAV_MISSION_NO_SPACE`` with "Only 0 items are supported", and the end of the start-up
sets INITIAL_MODE over a mode set before (ArduPilot 4.7 SITL, issue 26: the copter armed in
STABILIZE after a GUIDED set at once; both mission-flow uploads got NO_SPACE).
"""

from __future__ import annotations

import time

import pytest

from autopilot_bridge import MissionTransferError, connect, items_equal
from autopilot_bridge.mission_transfer.boot_wait import NoSpace, capacity_of, no_space_verdict
from autopilot_bridge.telemetry import is_booting
from sitl.autopilot.mission import MAX_MISSION_ITEMS
from tests.bridge.conftest import make_items
from tests.helpers.sitl_proc import start_sitl


def test_no_space_is_a_wait_only_while_the_vehicle_may_be_starting():
    assert capacity_of("Only 0 items are supported") == 0 and capacity_of("Only 718 items are supported") == 718
    wait = lambda cap, booting, waited: no_space_verdict(NoSpace(20, cap, booting, waited, 60.0))  # noqa: E731
    assert "not initialised" in wait(0, False, 0.0)           # ArduPilot before AP_Mission::init
    assert wait(718, True, 0.0) is not None                   # it would fit: not "too big"
    assert wait(10, True, 0.0) is None                        # really too big: fail at once
    assert "starting" in wait(None, True, 5.0)                # no text, but the HEARTBEAT says so
    assert wait(None, False, 5.0) is not None                 # no reason given: a bounded wait
    assert wait(0, True, 60.0) is None and wait(None, True, 61.0) is None   # past the window
    assert is_booting("copter", 1, 0) and is_booting("rover", 2, 16)
    assert not is_booting("copter", 3, 4) and not is_booting("rover", 3, 15)


@pytest.mark.slow
async def test_an_upload_during_the_start_up_is_answered_no_space_and_sent_again(tmp_path):
    items = make_items(12)
    with start_sitl("copter", speedup=1, log_dir=tmp_path) as sim:
        async with await connect(sim.url) as link:
            v = await link.wait_vehicle(timeout=15)
            booting = v.state.booting
            waits: list[str] = []
            rep = await v.upload_mission(items, on_wait=waits.append)
            got = await v.download_mission()
    assert booting                                  # the first HEARTBEAT is the start-up's
    assert rep.boot_waits >= 1 and rep.count == len(items)
    assert waits and "NO_SPACE" in waits[0] and "Only 0 items are supported" in waits[0]
    assert len(got) == len(items) and all(items_equal(a, b) for a, b in zip(items[1:], got[1:]))


async def test_a_mission_larger_than_the_vehicle_holds_fails_at_once(tmp_path):
    with start_sitl("copter", speedup=10, log_dir=tmp_path) as sim:
        async with await connect(sim.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.upload_mission(make_items(3))        # through the start-up
            t0 = time.monotonic()
            with pytest.raises(MissionTransferError) as ei:
                await v.upload_mission(make_items(MAX_MISSION_ITEMS + 1))
            took = time.monotonic() - t0
    err = ei.value
    assert (err.result.name, err.phase) == ("NO_SPACE", "count")
    assert f"Only {MAX_MISSION_ITEMS} items are supported" in str(err)
    assert took < v.transfer_params.boot_wait_s / 4          # not waited out as a start-up


@pytest.mark.slow
async def test_a_mode_set_during_the_start_up_waits_for_its_end(tmp_path):
    with start_sitl("rover", speedup=1, log_dir=tmp_path) as sim:
        async with await connect(sim.url) as link:
            v = await link.wait_vehicle(timeout=15)
            first = v.state
            waits: list[str] = []
            await v.set_mode("HOLD", on_wait=waits.append)
            at_once = v.state.mode
            later = await v.wait_message("HEARTBEAT", timeout=5,
                                         predicate=lambda m: m.get_srcComponent() == 1)
    assert first.booting and first.mode == "INITIALISING"
    assert waits and "start-up" in waits[0]
    assert at_once == "HOLD" and later is not None and later.custom_mode == 4
