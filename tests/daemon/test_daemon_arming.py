"""The daemon starts vehicles that have just booted: it waits for their pre-arm checks.

Real ``python -m sitl`` processes with ArduPilot's boot (EKF3 needs 10+ simulated seconds
of good GPS before either vehicle may arm in GUIDED/AUTO).
"""

from __future__ import annotations

import asyncio

from gcs.daemon import Daemon
from gcs.geo.crs import LocalFrame
from gcs.settings import Settings
from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _prior_roads
from tests.daemon.test_daemon_sitl import _road_snapshot_over_prior
from tests.helpers.sitl_proc import start_sitl
import pytest

SPEEDUP = 10.0


def _settings(tmp_path, cop, rov, goal, **kw) -> Settings:
    return Settings(out_dir=tmp_path / "out", copter_url=cop.url, rover_url=rov.url if rov else None,
                    prior_roads=tmp_path / "prior.geojson", rover_goal_lonlat=goal, api_port=0,
                    telemetry_interval_s=0.2, replan_min_interval_s=0.0, survey_alt_m=40.0, **kw)


@pytest.mark.slow
async def test_daemon_waits_through_the_boot_of_both_vehicles(tmp_path):
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    home = f"--home={start[1]:.7f},{start[0]:.7f},584,0"
    # late GPS fixes (80 / 150 simulated s, 8 / 15 s wall): both are still booting when the
    # daemon starts them, however fast it plans and uploads
    with start_sitl("copter", speedup=SPEEDUP, extra=[home, "--gps-warmup", "80"]) as cop, \
            start_sitl("rover", speedup=SPEEDUP, extra=[home, "--sysid", "2", "--gps-warmup", "150"]) as rov:
        daemon = Daemon(_settings(tmp_path, cop, rov, goal, rover_start_lonlat=start))
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            state = await daemon.store.wait_for(lambda s: s.pipeline.survey_status in ("flying", "failed"),
                                                timeout=60)
            assert state.pipeline.survey_status == "flying", (state.pipeline.last_error, state.notes[-5:])
            copter_waits = [n for n in state.notes if n.startswith("copter: waiting for pre-arm: Arm: ")]
            assert copter_waits, "\n".join(state.notes)
            assert state.pipeline.last_error is None          # the wait is over, nothing failed
            await daemon.store.wait_for(lambda s: s.vehicles["copter"].armed and
                                        (s.vehicles["copter"].alt_rel_m or 0.0) > 3.0, timeout=30)

            daemon.set_road_snapshot(_road_snapshot_over_prior(frame))
            state = await daemon.store.wait_for(
                lambda s: s.pipeline.route_status in ("driving", "failed", "unreachable"), timeout=60)
            assert state.pipeline.route_status == "driving", (state.pipeline.route_reason, state.notes[-5:])
            rover_waits = [n for n in state.notes if n.startswith("rover: waiting for pre-arm: Arm: ")]
            assert rover_waits, "\n".join(state.notes)
            state = await daemon.store.wait_for(lambda s: (s.vehicles["rover"].groundspeed_m_s or 0) > 0.3,
                                                timeout=30)
            assert state.vehicles["rover"].armed and state.vehicles["rover"].mode == "AUTO"
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)


@pytest.mark.slow
async def test_daemon_reports_a_refusal_that_does_not_clear_with_the_vehicles_text(tmp_path):
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    parm = tmp_path / "bad.parm"
    parm.write_text("ANGLE_MAX 500\n")  # AP_Arming_Copter::parameter_checks: "Check ANGLE_MAX"
    extra = [f"--home={start[1]:.7f},{start[0]:.7f},584,0", "--defaults", str(parm)]
    with start_sitl("copter", speedup=SPEEDUP, extra=extra) as cop:
        daemon = Daemon(_settings(tmp_path, cop, None, goal, rover_start_lonlat=start, arm_timeout_s=6.0))
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            state = await daemon.store.wait_for(lambda s: s.pipeline.survey_status in ("flying", "failed"),
                                                timeout=60)
            assert state.pipeline.survey_status == "failed"
            assert "Arm: Check ANGLE_MAX" in state.pipeline.last_error
            assert "still refused after 6" in state.pipeline.last_error
            assert any("Arm: Check ANGLE_MAX" in n for n in state.notes if n.startswith("survey failed"))
            assert not task.done()                             # the daemon keeps running
            assert not state.vehicles["copter"].armed
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)


def test_gcs_run_passes_arm_timeout_and_refuses_a_bad_one():
    import pytest

    from gcs.cli import build_parser
    from gcs.commands.run import _settings as run_settings
    from gcs.settings import SettingsError

    args = build_parser().parse_args(["run", "--copter", "tcp:127.0.0.1:5760", "--arm-timeout-s", "45"])
    assert run_settings(args).arm_timeout_s == 45.0
    assert Settings().arm_timeout_s == 120.0
    with pytest.raises(SettingsError, match="arm_timeout_s"):
        Settings(arm_timeout_s=0)


@pytest.mark.slow
async def test_daemon_starts_again_a_copter_that_disarmed_before_taking_off(tmp_path):
    """MAV_CMD_MISSION_START lost for 3 s: ArduPilot's DISARM_DELAY (10 simulated s) disarms the
    copter waiting in AUTO; the daemon arms it again (through lost ARMs too, which it reports as
    a wait) and the survey goes on as "flying" to its end."""
    import time

    from tests.helpers.relay import TcpRelay

    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    window = {"until": None}
    dropped = {"start": 0, "arm": 0}

    def drop(m) -> bool:
        if m.get_type() != "COMMAND_LONG":
            return False
        now = time.monotonic()
        if m.command == 300 and window["until"] is None:
            window["until"] = now + 3.0
        if window["until"] is None:
            return False
        if m.command == 300 and now < window["until"]:
            dropped["start"] += 1
            return True
        if m.command == 400 and m.param1 == 1 and dropped["arm"] < 3:
            dropped["arm"] += 1  # the restart's first ARM and its two resends: no answer, a wait
            return True
        return False

    with start_sitl("copter", speedup=SPEEDUP, extra=[f"--home={start[1]:.7f},{start[0]:.7f},584,0"]) as cop, \
            TcpRelay(int(cop.url.rsplit(":", 1)[1]), drop=drop) as relay:
        settings = _settings(tmp_path, relay, None, goal, rover_start_lonlat=start)
        daemon = Daemon(settings)
        task = asyncio.create_task(daemon.run())
        try:
            async def until(pred, timeout: float):
                try:
                    return await daemon.store.wait_for(pred, timeout=timeout)
                except TimeoutError:
                    snap = daemon.store.snapshot
                    raise AssertionError(f"{snap.pipeline}\n{snap.vehicles.get('copter')}\n{dropped}\n"
                                         + "\n".join(snap.notes[-15:])) from None

            await daemon.wait_started()
            state = await until(
                lambda s: any("disarmed on the ground before taking off" in n for n in s.notes)
                or s.pipeline.survey_status == "failed", timeout=40)
            assert state.pipeline.survey_status != "failed", (state.pipeline.last_error, state.notes[-8:])
            state = await until(
                lambda s: s.pipeline.survey_status == "flying" and (s.vehicles["copter"].alt_rel_m or 0) > 3.0,
                timeout=60)
            assert dropped["start"] >= 1 and dropped["arm"] == 3, dropped
            restart = max(i for i, n in enumerate(state.notes) if "before taking off" in n)
            assert any(n.startswith("copter: waiting for pre-arm") for n in state.notes[restart:]), "\n".join(state.notes)
            assert state.pipeline.last_error is None or "waiting" not in state.pipeline.last_error
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)


@pytest.mark.slow
async def test_daemon_waits_out_an_upload_refused_during_the_copters_start_up(tmp_path):
    """ArduPilot answers a MISSION_COUNT before ``AP_Mission::init()`` with NO_SPACE and "Only 0
    items are supported" (issue 26, both mission-flow uploads on real SITL): the survey upload
    is a wait, told in the notes, not a failed survey. A slow start-up (``--init 60``: 6 s wall)
    makes sure the daemon's upload comes during it."""
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    home = f"--home={start[1]:.7f},{start[0]:.7f},584,0"
    with start_sitl("copter", speedup=SPEEDUP, extra=[home, "--init", "60"]) as cop:
        daemon = Daemon(_settings(tmp_path, cop, None, goal, rover_start_lonlat=start, fly_survey=False))
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            state = await daemon.store.wait_for(lambda s: s.pipeline.survey_status in ("uploaded", "failed"),
                                                timeout=60)
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
    assert state.pipeline.survey_status == "uploaded", (state.pipeline.last_error, state.notes[-5:])
    waits = [n for n in state.notes if n.startswith("copter: waiting for the mission upload: ")]
    assert waits and "NO_SPACE" in waits[0] and "Only 0 items are supported" in waits[0], state.notes
    assert not any("mission transfer failed" in n for n in state.notes)


@pytest.mark.slow
async def test_daemon_tells_a_copter_reboot_although_the_copter_streams_nothing_by_itself(tmp_path):
    """A reboot makes ArduPilot forget the requested rates (the copter's SRn_* are 0: after it,
    no SYSTEM_TIME comes unless asked for). The bridge asks again once it sees the start-up, and
    the daemon tells the reboot by SYSTEM_TIME.time_boot_ms going back."""
    from tests.sitl.mavclient import command, connect

    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    with start_sitl("copter", speedup=SPEEDUP, extra=[f"--home={start[1]:.7f},{start[0]:.7f},584,0"]) as cop:
        daemon = Daemon(_settings(tmp_path, cop, None, goal, rover_start_lonlat=start, fly_survey=False))
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            await daemon.store.wait_for(lambda s: s.pipeline.survey_status in ("uploaded", "failed"), timeout=60)
            await asyncio.sleep(3.0)                      # SYSTEM_TIME well past REBOOT_BACK_MS
            other = await asyncio.to_thread(connect, cop.url_serial1)
            assert await asyncio.to_thread(command, other, 246, 1) == 0
            other.close()
            state = await daemon.store.wait_for(
                lambda s: any(n.startswith("copter mission verified (after a reboot)") for n in s.notes),
                timeout=30)
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
    assert any("copter rebooted" in n for n in state.notes), state.notes[-8:]
