"""Start-up and arming checks as ArduPilot does them (``AP_Arming``, EKF3 start-up).

The conformance tests (``backend`` parameter) run the same check on ``python -m sitl``
and, when ``ARDUPILOT_DIR`` is set, on real ``arducopter``/``ardurover``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from sitl.prearm import ArmingChecks, BootTimeline, Estimator
from tests.sitl.ardupilot import BACKENDS, start_vehicle
from tests.sitl.mavclient import collect, command, connect, ekf_has_position, set_mode, wait

FAILED, ACCEPTED = 4, 0
SEV_CRITICAL = 2
PREARM_BIT = 0x10000000


# ---------------------------------------------------------------------- pure model
class _Vehicle:
    def __init__(self, kind: str = "copter", mode: int = 4, **params: float) -> None:
        self.kind, self.mode, self.home_set = kind, mode, False
        self.params = {"ARMING_CHECK": 1, "ANGLE_MAX": 3000, "PILOT_SPEED_UP": 250,
                       "WP_SPEED": 2.0, "CRUISE_SPEED": 2.0, **params}

    def param(self, name: str) -> float:
        return self.params[name]

    def mode_requires_position(self) -> bool:
        return self.mode in (3, 4, 5, 6, 10, 15)

    def mode_allows_arming(self) -> bool:
        return self.mode != 3


def _boot(seed: int, **kw: float) -> tuple[Estimator, list[tuple[float, str]]]:
    tl = BootTimeline.draw(np.random.default_rng(seed), gps_warmup_s=kw.get("gps_warmup_s", 4.0),
                           ekf_gps_s=kw.get("ekf_gps_s", 10.0))
    ekf = Estimator(tl, gps_enabled=lambda: True)
    events = []
    for k in range(1, 3001):  # 60 s in 20 ms steps
        t = k * 0.02
        events += [(t, text) for _, text in ekf.update(t)]
    return ekf, events


def test_boot_timeline_is_seeded_ordered_and_takes_ekf3s_gps_wait():
    _, a = _boot(5)
    _, b = _boot(5)
    _, c = _boot(6)
    assert a == b and a != c
    texts = [txt for _, txt in a]
    order = ["EKF3 IMU0 initialised", "EKF3 IMU0 tilt alignment complete", "EKF3 IMU0 origin set",
             "EKF3 IMU0 is using GPS"]
    assert [texts.index(x) for x in order] == sorted(texts.index(x) for x in order)
    when = {txt: t for t, txt in a}
    fix_s = 4.0
    assert 10.0 <= when["EKF3 IMU0 origin set"] - fix_s <= 16.0 + 0.1  # 10 s of good GPS + jitter
    for seed in range(20):  # the spread the brief asks for: ~10-30 s of simulated boot
        _, ev = _boot(seed)
        using = {txt: t for t, txt in ev}["EKF3 IMU0 is using GPS"]
        assert 14.0 <= using <= 21.0


def test_prearm_texts_in_order_every_30_s_and_force_arm_keeps_mandatory_checks():
    ekf = Estimator(BootTimeline(init_s=1.5, ekf_start_s=1.7, tilt_s=2.5, gps_detect_s=2.0,
                                 fix_s=4.0, gps_good_s=10.0, use_gps_after_s=0.2),
                    gps_enabled=lambda: True)
    v = _Vehicle(ANGLE_MAX=500)
    checks = ArmingChecks(v, ekf)
    ekf.update(0.5)
    assert checks.arm_failures(0.5, force=False) == ["Arm: System not initialised"]
    assert checks.arm_failures(0.5, force=True) == ["Arm: AHRS: EKF3 not started",
                                                    "Arm: Need Alt Estimate"]
    ekf.update(3.0)
    assert checks.arm_failures(3.0, force=False) == [
        "Arm: Check ANGLE_MAX", "Arm: Gyros inconsistent", "Arm: GPS 1: Bad fix"]
    reported = []
    for k in range(1, 651):  # 65 s at 10 Hz
        t = k * 0.1
        ekf.update(t)
        reported += [(round(t, 1), txt) for txt in checks.update(t)]
    shown = [t for t, txt in reported if txt == "PreArm: Check ANGLE_MAX"]
    assert len(shown) == 2 and 30.0 < shown[0] <= 31.2 and 29.95 < shown[1] - shown[0] <= 31.1
    assert not checks.passed
    v.params["ANGLE_MAX"] = 3000
    v.home_set = True
    assert checks.arm_failures(65.0, force=False) == []
    # force-arming skips the pre-arm checks, not the mandatory ones (AHRS, position in GUIDED)
    early = Estimator(ekf.timeline, gps_enabled=lambda: True)
    early.update(3.0)
    assert ArmingChecks(v, early).arm_failures(3.0, force=True) == [
        "Arm: AHRS: Waiting for 3D fix"]
    v.mode = 0  # STABILIZE needs no position
    assert ArmingChecks(v, early).arm_failures(3.0, force=True) == []


# ---------------------------------------------------------------------- over MAVLink
def _arm_until_accepted(conn, timeout: float) -> tuple[list, list[str]]:
    """Arm repeatedly (every 0.5 s) as an operator would; return the ACK results and texts."""
    results, texts = [], []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.command_long_send(conn.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        end = time.monotonic() + 0.5
        ack = None
        while time.monotonic() < end:
            m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                texts.append((m.severity, m.text))
            elif m.command == 400:
                ack = m.result
        results.append(ack)
        if ack == ACCEPTED:
            texts += [(m.severity, m.text) for m in collect(conn, "STATUSTEXT", 0.3)]
            return results, texts
    raise AssertionError(f"not armed in {timeout} s; last texts {texts[-6:]}")


@pytest.mark.parametrize("backend", BACKENDS)
def test_copter_commanded_at_once_refuses_with_ardupilot_texts_then_arms(backend, tmp_path):
    with start_vehicle(backend, "copter", tmp_path, speedup=10) as veh:
        conn = connect(veh.url)
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, 1, 200000, 0, 0, 0, 0, 0)
        assert set_mode(conn, 4) == ACCEPTED  # disarmed: any mode is accepted (Copter::set_mode)
        status = wait(conn, "SYS_STATUS", None, 5)
        assert status.onboard_control_sensors_present & PREARM_BIT
        assert not status.onboard_control_sensors_health & PREARM_BIT
        results, texts = _arm_until_accepted(conn, 60)
        status = wait(conn, "SYS_STATUS", None, 5)
    refusals = [t for sev, t in texts if t.startswith("Arm: ")]
    assert results[0] == FAILED and results[-1] == ACCEPTED
    assert all(r in (FAILED, None) for r in results[:-1])
    assert refusals and all(sev == SEV_CRITICAL for sev, t in texts if t.startswith("Arm: "))
    assert any(t.startswith("EKF3 IMU0 is using GPS") for _, t in texts)
    assert texts.index(next(x for x in texts if x[1].startswith("EKF3 IMU0 is using GPS"))) < \
        texts.index(next(x for x in texts if x[1] == "Arming motors"))
    assert status.onboard_control_sensors_health & PREARM_BIT  # armed: the checks report passed


@pytest.mark.parametrize("backend", BACKENDS)
def test_rover_in_guided_refuses_until_the_ekf_has_a_position(backend, tmp_path):
    with start_vehicle(backend, "rover", tmp_path, speedup=10) as veh:
        conn = connect(veh.url)
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, 193, 200000, 0, 0, 0, 0, 0)
        assert set_mode(conn, 15) == ACCEPTED  # disarmed: Mode::enter skips the position checks
        assert command(conn, 400, 1) == FAILED
        results, texts = _arm_until_accepted(conn, 60)
        ekf = wait(conn, "EKF_STATUS_REPORT", None, 5)
    assert ekf_has_position(ekf)
    assert any(t.startswith("Arm: ") for _, t in texts) and results[-1] == ACCEPTED
    assert "Throttle armed" in [t for _, t in texts]


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_parameter_refuses_for_good_and_is_reported_every_30_s(backend, tmp_path):
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=["ANGLE_MAX 500"]) as veh:
        conn = connect(veh.url)
        periodic = [m.text for m in collect(conn, "STATUSTEXT", 7.0)]  # 70 simulated s
        assert command(conn, 400, 1) == FAILED
        texts = [m.text for m in collect(conn, "STATUSTEXT", 0.5)]
    assert 1 <= periodic.count("PreArm: Check ANGLE_MAX") <= 3
    assert "Arm: Check ANGLE_MAX" in texts


@pytest.mark.parametrize("backend", BACKENDS)
def test_reboot_goes_through_the_start_up_again(backend, tmp_path):
    with start_vehicle(backend, "copter", tmp_path, speedup=10) as veh:
        conn = connect(veh.url)
        _arm_until_accepted(conn, 60)
        assert command(conn, 400, 0) == ACCEPTED
        assert command(conn, 246, 1) == ACCEPTED
        conn.close()
        time.sleep(1.5)
        conn = connect(veh.url, timeout=30)
        assert command(conn, 400, 1) == FAILED
        again = [m.text for m in collect(conn, "STATUSTEXT", 0.5)]
        _, texts = _arm_until_accepted(conn, 60)
    assert any(t.startswith("Arm: ") for t in again)
    assert any(t.startswith("EKF3 IMU0 origin set") for _, t in texts)


def _sim_time_of(url: str, text: str, timeout: float) -> float:
    """Simulated boot time (SYSTEM_TIME.time_boot_ms) at which STATUSTEXT ``text`` arrived."""
    conn = connect(url)
    conn.mav.command_long_send(conn.target_system, 1, 511, 0, 2, 20000, 0, 0, 0, 0, 0)  # 50 Hz
    last = 0
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["SYSTEM_TIME", "STATUSTEXT"], blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "SYSTEM_TIME":
            last = m.time_boot_ms
        elif m.text == text:
            conn.close()
            return last / 1000.0
    raise AssertionError(f"no {text!r} in {timeout} s")


def test_boot_runs_in_simulated_time_at_speedup_1_and_10(tmp_path):
    args = ["--gps-warmup", "1", "--ekf-gps", "2", "--seed", "7"]
    got = []
    for speedup in (1, 10):
        with start_vehicle("sitl", "copter", tmp_path, speedup=speedup, sitl_args=args) as veh:
            got.append(_sim_time_of(veh.url, "EKF3 IMU0 is using GPS", 30))
    assert 3.0 < got[0] < 12.0
    assert got[0] == pytest.approx(got[1], abs=0.2)
