"""The bridge waits for a vehicle's readiness (:mod:`autopilot_bridge.readiness`).

Conformance tests (``backend``) run on ``python -m sitl`` and, with ``ARDUPILOT_DIR`` set,
on real ArduPilot SITL. On ArduPilot 4.7 SITL (issue 26) a GUIDED set at once was replaced by
STABILIZE at the end of the start-up and the copter armed in STABILIZE at ~21 s: GUIDED is
refused ("requires position") until the EKF uses GPS at ~34-39 s.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from autopilot_bridge import MavResult, NotReadyError, connect
from tests.sitl.ardupilot import BACKENDS, start_vehicle

CMAC = (-35.363261, 149.165230, 584.0)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
async def test_arm_when_ready_gets_through_the_boot(backend, tmp_path):
    with start_vehicle(backend, "copter", tmp_path, speedup=10) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            reasons: list[str] = []
            await v.set_mode("GUIDED", on_wait=reasons.append)  # after the start-up: disarmed, at once
            # armed in GUIDED: the mode is set again if the vehicle changed it (INITIAL_MODE at
            # the end of its start-up, its mode switch); GUIDED needs the EKF's position
            await v.arm_when_ready(timeout_s=60, on_wait=reasons.append, mode="GUIDED")
            state, ready = v.state, v.readiness
            await v.disarm()
    assert state.armed and state.mode == "GUIDED"
    assert any(r.startswith("Arm: ") for r in reasons)          # the vehicle's own words
    assert all(a != b for a, b in zip(reasons, reasons[1:]))    # reported when they change
    assert ready.gps_ok and ready.ekf_ok and ready.home_set
    assert state.home_lat_deg == pytest.approx(CMAC[0], abs=1e-4)
    assert state.home_alt_msl_m == pytest.approx(CMAC[2], abs=1.0)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
async def test_permanent_refusal_names_the_vehicles_text_within_the_timeout(backend, tmp_path):
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=["ANGLE_MAX 500"]) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            await v.set_mode("GUIDED")
            t0 = time.monotonic()
            with pytest.raises(NotReadyError) as ei:
                await v.arm_when_ready(timeout_s=8)
            took = time.monotonic() - t0
    err = ei.value
    assert 8.0 <= took <= 11.0
    assert err.result == MavResult.FAILED and err.attempts >= 4
    assert "Arm: Check ANGLE_MAX" in err.vehicle_text and "Check ANGLE_MAX" in str(err)
    assert err.ready            # the estimator was ready: this check fails for good


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
async def test_mode_change_refused_while_armed_is_retried_until_the_ekf_has_a_position(
        backend, tmp_path):
    args = ["--gps-warmup", "15"]
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=["DISARM_DELAY 0"],
                       sitl_args=args) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            while not v.state.ekf_flags & 1 or v.state.ekf_flags < 0:   # attitude aligned
                await asyncio.sleep(0.05)
            await v.arm(force=True, timeout=10)                         # STABILIZE
            with pytest.raises(NotReadyError) as ei:
                await v.set_mode("GUIDED", timeout=0.5)
            waited: list[str] = []
            await v.set_mode("GUIDED", timeout=40, on_wait=waited.append)
            state = v.state
            await v.disarm(force=True)
    assert "Mode change to GUIDED failed: requires position" in ei.value.vehicle_text
    assert state.mode == "GUIDED" and state.armed and v.readiness.ekf_ok
    assert waited and "requires position" in waited[0]


@pytest.mark.slow
async def test_no_position_before_the_gps_fix_then_the_gps_one(tmp_path):
    """GLOBAL_POSITION_INT says 0, 0 until the fix: the state keeps NaN, readiness says why."""
    with start_vehicle("sitl", "rover", tmp_path, speedup=10, sitl_args=["--gps-warmup", "30"]) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            raw = await v.wait_message("GLOBAL_POSITION_INT", timeout=3)
            before, why = v.state, v.readiness.reason()
            deadline = time.monotonic() + 30
            while math.isnan(v.state.lat_deg) and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
            after = v.state
    assert raw is not None and raw.lat == 0 and raw.lon == 0
    assert math.isnan(before.lat_deg) and math.isnan(before.lon_deg) and math.isnan(before.alt_msl_m)
    assert "GPS fix" in why
    assert after.gps_fix_type >= 3
    assert after.lat_deg == pytest.approx(CMAC[0], abs=1e-4)
    assert after.lon_deg == pytest.approx(CMAC[1], abs=1e-4)
