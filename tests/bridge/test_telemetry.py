"""What the vehicle state keeps of its STATUSTEXTs (autopilot_bridge.telemetry)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_bridge.telemetry import TelemetryTracker


def _text(severity: int, text: str):
    mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    return mav.decode(bytearray(mavlink.MAVLink_statustext_message(severity, text.encode()).pack(mav)))


def test_each_crash_text_is_counted_and_kept_apart_from_mode_and_arm_texts():
    t = TelemetryTracker(2, 10)
    for i, (sev, text) in enumerate([(4, "PreArm: Need Position Estimate"), (0, "Crash: Going to HOLD"),
                                     (2, "Mode change to AUTO failed"), (0, "Crash: Going to HOLD"),
                                     (6, "Reached waypoint #2")]):
        t.update(_text(sev, text), float(i))
    s = t.snapshot(5.0, 0.0)
    assert s.crash_count == 2 and s.last_crash_text == "Crash: Going to HOLD"
    assert s.last_mode_text == "Mode change to AUTO failed"
    assert s.last_arm_text == "PreArm: Need Position Estimate"
    assert TelemetryTracker(3, 10).snapshot(0.0, 0.0).crash_count == 0
