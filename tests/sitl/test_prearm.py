"""Start-up and arming checks as ArduPilot does them (``AP_Arming``, EKF3 start-up).

The conformance tests (``backend`` parameter) run the same check on ``python -m sitl``
and, when ``ARDUPILOT_DIR`` is set, on real ``arducopter``/``ardurover``. What they assert
is what ArduPilot 4.7 SITL did (``/work/shared/reference/real-ardupilot-runs.md``, issue 26):
a GUIDED set in the start-up is replaced by STABILIZE at its end and the copter arms in
STABILIZE at ~21 s, before "EKF3 IMU0 is using GPS" (34-39 s), GUIDED being refused with
"requires position" until then; an arm command answers "Arm: ..." texts *before* its
COMMAND_ACK; the periodic "PreArm: ..." come every 30 s of boot time, the first after 30 s.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from sitl.autopilot.prearm import ArmingChecks, BootTimeline, Estimator
from tests.sitl.ardupilot import BACKENDS, start_vehicle
from tests.sitl.mavclient import (
    booting,
    collect,
    command,
    command_texts,
    connect,
    ekf_position_ok_disarmed,
    set_mode,
    wait,
    wait_closed,
    wait_with_texts,
)

FAILED, ACCEPTED = 4, 0
SEV_CRITICAL = 2
PREARM_BIT = 0x10000000


# ---------------------------------------------------------------------- pure model
class _Vehicle:
    def __init__(self, kind: str = "copter", mode: int = 4, **params: float) -> None:
        self.kind, self.mode, self.home_set, self.armed = kind, mode, False, False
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
    assert 10.0 <= when["EKF3 IMU0 origin set"] - fix_s <= 16.0 + 0.8  # 10 s of good GPS + jitter
    for seed in range(20):  # the spread the brief asks for: ~10-30 s of simulated boot
        ekf, ev = _boot(seed)
        using = {txt: t for t, txt in ev}["EKF3 IMU0 is using GPS"]
        assert 14.0 <= using <= 21.5
        tl = ekf.timeline  # init_ardupilot: 2-3.5 s, the mission storage up part-way through it
        assert 2.0 <= tl.init_s <= 3.5 and 0.5 < tl.storage_s < tl.init_s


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


def test_prearm_is_reported_within_4_s_when_the_checks_start_failing_and_not_while_armed():
    """``AP_Arming::update``: ``report_immediately`` when the checks go from passing to failing
    (shown once 4 s passed since the last display); armed, ``run_pre_arm_checks`` passes."""
    tl = BootTimeline(init_s=1.5, ekf_start_s=1.7, tilt_s=2.5, gps_detect_s=2.0, fix_s=4.0,
                      gps_good_s=1.0, use_gps_after_s=0.2)
    ekf = Estimator(tl, gps_enabled=lambda: True)
    v = _Vehicle(mode=0)
    v.home_set = True
    checks = ArmingChecks(v, ekf)
    shown = []
    for k in range(1, 801):  # 80 s at 10 Hz
        t = k * 0.1
        ekf.update(t)
        if abs(t - 40.0) < 1e-6:
            v.params["ANGLE_MAX"] = 500     # the checks pass until now ...
        if abs(t - 60.0) < 1e-6:
            v.armed = True                   # ... and armed they pass again
        shown += [(round(t, 1), txt) for txt in checks.update(t)]
    times = [t for t, txt in shown if txt == "PreArm: Check ANGLE_MAX"]
    assert times and 40.0 < times[0] <= 42.0            # not 30 s after the last display
    assert all(t < 60.0 for t in times)


# ---------------------------------------------------------------------- over MAVLink
class _Arming:
    """What :func:`_arm_until_accepted` saw: ACK results, texts in arrival order, the
    HEARTBEAT mode when it armed and the first EKF_STATUS_REPORT after."""

    def __init__(self) -> None:
        self.results: list = []
        self.texts: list[tuple[int, str]] = []
        self.mode: int | None = None
        self.modes_set: list[int] = []
        self.ekf_after = None

    def text_list(self) -> list[str]:
        return [t for _, t in self.texts]

    def index(self, start: str) -> int:
        """Index of the first text starting with ``start`` (len(texts) if none)."""
        return next((i for i, (_, t) in enumerate(self.texts) if t.startswith(start)), len(self.texts))


def _arm_until_accepted(conn, timeout: float, mode: int | None = None) -> _Arming:
    """Arm every 0.5 s as an operator would, keeping the texts before and after each ACK.

    With ``mode``, set it again first whenever the HEARTBEAT shows another one (ArduPilot
    sets INITIAL_MODE at the end of its start-up, and its RC mode switch when first read).
    """
    out, hb = _Arming(), None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if mode is not None and hb is not None and hb.custom_mode != mode:
            out.modes_set.append(hb.custom_mode)
            assert set_mode(conn, mode) == ACCEPTED  # disarmed: any mode is accepted
        conn.mav.command_long_send(conn.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        end, ack = time.monotonic() + 0.5, None
        while time.monotonic() < end:
            m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT", "HEARTBEAT"], blocking=True,
                                timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                out.texts.append((m.severity, m.text))
            elif m.get_type() == "HEARTBEAT":
                hb = m if m.get_srcComponent() == 1 else hb
            elif m.command == 400:
                ack = m.result
        out.results.append(ack)
        if ack == ACCEPTED:
            armed, seen = wait_with_texts(conn, "HEARTBEAT", lambda m: m.base_mode & 128, 5)
            out.texts += [(None, t) for t in seen]
            out.mode = armed.custom_mode
            out.texts += [(m.severity, m.text) for m in collect(conn, "STATUSTEXT", 0.3)]
            out.ekf_after = wait(conn, "EKF_STATUS_REPORT", None, 5) if mode is not None else None
            return out
    raise AssertionError(f"not armed in {timeout} s; last texts {out.texts[-6:]}")


def _mode_until_accepted(conn, mode: int, timeout: float) -> tuple[list, list[str]]:
    """DO_SET_MODE every 0.5 s until accepted; return the results and every text in order."""
    results, texts = [], []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        res, got = command_texts(conn, 176, 1, mode, after=0.5)
        results.append(res)
        texts += got
        if res == ACCEPTED:
            return results, texts
    raise AssertionError(f"mode {mode} not accepted in {timeout} s; texts {texts[-4:]}")


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_copter_commanded_at_once_refuses_with_ardupilot_texts_then_arms(backend, tmp_path):
    """GUIDED at once (in the start-up), then arm until accepted: the start-up ends in
    STABILIZE (INITIAL_MODE), where arming needs no position, so it arms before EKF3 uses
    GPS; armed, GUIDED is then refused with "requires position" until it does."""
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=["DISARM_DELAY 0"],
                       sitl_args=["--gps-warmup", "15"]) as veh:
        conn = connect(veh.url, after_boot=False)
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, 1, 200000, 0, 0, 0, 0, 0)
        assert set_mode(conn, 4) == ACCEPTED  # disarmed: any mode is accepted (Copter::set_mode)
        status = wait(conn, "SYS_STATUS", None, 5)
        assert status.onboard_control_sensors_present & PREARM_BIT
        assert not status.onboard_control_sensors_health & PREARM_BIT
        arming = _arm_until_accepted(conn, 60)
        healthy, between = wait_with_texts(conn, "SYS_STATUS", None, 5)
        guided, guided_texts = _mode_until_accepted(conn, 4, 60)
    texts = arming.text_list()
    everything = texts + between + guided_texts                 # in the order they came
    refusals = [(sev, t) for sev, t in arming.texts if t.startswith("Arm: ")]
    assert arming.results[0] == FAILED and arming.results[-1] == ACCEPTED
    assert all(r in (FAILED, None) for r in arming.results[:-1])
    assert refusals and all(sev == SEV_CRITICAL for sev, _ in refusals)
    assert arming.mode == 0                                     # STABILIZE: INITIAL_MODE won
    assert "Arming motors" in texts
    assert arming.index("Arming motors") < arming.index("EKF3 IMU0 is using GPS")  # no GPS needed
    assert healthy.onboard_control_sensors_health & PREARM_BIT  # armed: the checks report passed
    assert guided[0] == FAILED and guided[-1] == ACCEPTED
    refused = [i for i, t in enumerate(everything) if t == "Mode change to GUIDED failed: requires position"]
    using = [i for i, t in enumerate(everything) if t.startswith("EKF3 IMU0 is using GPS")]
    assert refused and using and refused[-1] < using[0]         # refused until EKF3 uses GPS


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_rover_in_guided_refuses_until_the_ekf_has_a_position(backend, tmp_path):
    """After the start-up (a mode set during it would be replaced by INITIAL_MODE) GUIDED is
    accepted disarmed; arming in GUIDED waits for ``Rover::ekf_position_ok``."""
    with start_vehicle(backend, "rover", tmp_path, speedup=10) as veh:
        conn = connect(veh.url)                                  # waits for the end of the start-up
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, 193, 200000, 0, 0, 0, 0, 0)
        assert set_mode(conn, 15) == ACCEPTED  # disarmed: Mode::enter skips the position checks
        assert command(conn, 400, 1) == FAILED
        arming = _arm_until_accepted(conn, 60, mode=15)
    assert arming.mode == 15                                     # armed in GUIDED
    assert ekf_position_ok_disarmed(arming.ekf_after)
    assert any(t.startswith("Arm: ") for t in arming.text_list()) and arming.results[-1] == ACCEPTED
    assert "Throttle armed" in arming.text_list()


def _texts_at_boot_time(conn, until_s: float, timeout: float) -> list[tuple[float, str]]:
    """STATUSTEXTs with the boot time they came at (the last SYSTEM_TIME.time_boot_ms before
    them, at 10 Hz), until the vehicle's boot time reaches ``until_s``."""
    conn.mav.command_long_send(conn.target_system, 1, 511, 0, 2, 100000, 0, 0, 0, 0, 0)
    out, boot_s = [], 0.0
    deadline = time.monotonic() + timeout
    while boot_s < until_s:
        assert time.monotonic() < deadline, f"boot time {boot_s} s after {timeout} s"
        m = conn.recv_match(type=["SYSTEM_TIME", "STATUSTEXT"], blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "SYSTEM_TIME":
            boot_s = m.time_boot_ms / 1000.0
        else:
            out.append((boot_s, m.text))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_parameter_refuses_for_good_and_is_reported_every_30_s(backend, tmp_path):
    """``AP_Arming::update`` shows the failing checks as "PreArm: ..." once more than 30 s of
    boot time passed since the last display (0 at boot); an arm command answers "Arm: ..."."""
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=["ANGLE_MAX 500"]) as veh:
        conn = connect(veh.url, after_boot=False)
        shown = _texts_at_boot_time(conn, 65.0, 120.0)
        conn.mav.command_long_send(conn.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack, before = wait_with_texts(conn, "COMMAND_ACK", lambda m: m.command == 400, 5)
    periodic = [t for t, txt in shown if txt == "PreArm: Check ANGLE_MAX"]
    assert periodic and 30.0 - 0.2 < periodic[0] <= 32.0        # the first after 30 s of boot
    assert all(b - a > 30.0 - 0.2 for a, b in zip(periodic, periodic[1:]))
    assert len(periodic) in (1, 2)                               # at > 30 s and > 60 s
    assert ack.result == FAILED and "Arm: Check ANGLE_MAX" in before  # sent before its COMMAND_ACK


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_reboot_goes_through_the_start_up_again(backend, tmp_path):
    """A reboot re-executes SITL: the TCP link drops, the new process boots when a client
    connects to SERIAL0 again, and it goes through the start-up and the arming checks again."""
    with start_vehicle(backend, "copter", tmp_path, speedup=10) as veh:
        conn = connect(veh.url)
        _arm_until_accepted(conn, 60)
        assert command(conn, 400, 0) == ACCEPTED
        assert command(conn, 246, 1) == ACCEPTED
        wait_closed(conn)
        conn = connect(veh.url, timeout=30, after_boot=False)
        first = conn.messages["HEARTBEAT"]
        # a first packet: ArduPilot sends its texts to the links it heard from (and streams to)
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, 2, 1000000, 0, 0, 0, 0, 0)
        up, boot_texts = wait_with_texts(
            conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not booting(m), 30)
        res, again = command_texts(conn, 400, 1)
        later = _arm_until_accepted(conn, 60)
    assert booting(first) and not booting(up)                    # the start-up, again
    assert res == FAILED and any(t.startswith("Arm: ") for t in again)
    assert "EKF3 IMU0 initialised" in boot_texts + again + later.text_list()  # EKF3 starts again
    assert later.results[-1] == ACCEPTED and "Arming motors" in later.text_list()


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


@pytest.mark.slow
def test_boot_runs_in_simulated_time_at_speedup_1_and_10(tmp_path):
    args = ["--gps-warmup", "1", "--ekf-gps", "2", "--seed", "7"]
    got = []
    for speedup in (1, 10):
        with start_vehicle("sitl", "copter", tmp_path, speedup=speedup, sitl_args=args) as veh:
            got.append(_sim_time_of(veh.url, "EKF3 IMU0 is using GPS", 30))
    assert 3.0 < got[0] < 12.0
    assert got[0] == pytest.approx(got[1], abs=0.2)
