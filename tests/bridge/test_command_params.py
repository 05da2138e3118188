"""COMMAND_LONG/ACK and PARAM machines, driven message by message with a fake clock."""

from __future__ import annotations

import pytest

from autopilot_bridge.codec import message
from autopilot_bridge.command import CommandMachine
from autopilot_bridge.errors import CommandError, CommandTimeout, LinkTimeout, ParamError
from autopilot_bridge.params import ParamMachine
from autopilot_bridge.types import MavCmd, MavResult
from tests.bridge.test_mission_machines import _src


def _cmd_ack(command, result, target=255):
    return _src(message("COMMAND_ACK", command=command, result=result, target_system=target))


def test_command_accepted():
    m = CommandMachine(MavCmd.DO_SET_MODE, [1, 4], target_system=1, own_sysid=255)
    out = m.start(0.0)
    assert out[0].get_type() == "COMMAND_LONG" and out[0].param2 == 4
    assert m.step(_cmd_ack(MavCmd.NAV_TAKEOFF, 0), 0.1) == []      # other command: ignored
    assert m.step(_cmd_ack(MavCmd.DO_SET_MODE, 0, target=7), 0.1) == []   # for another GCS
    m.step(_cmd_ack(MavCmd.DO_SET_MODE, 0), 0.2)
    assert m.done and m.error is None and m.ack.result == 0


def test_command_retries_increment_confirmation_then_time_out():
    m = CommandMachine(400, [1], target_system=1, retries=2, timeout_s=0.5)
    sent = m.start(0.0)
    now = 0.0
    while not m.done:
        now = m.deadline
        sent += m.step(None, now)
    assert [s.confirmation for s in sent] == [0, 1, 2]
    assert isinstance(m.error, CommandTimeout) and isinstance(m.error, LinkTimeout)
    assert m.error.result is None and now == pytest.approx(1.5)


def test_command_in_progress_extends_wait_and_failure_raises():
    m = CommandMachine(22, [0, 0, 0, 0, 0, 0, 30], target_system=1, timeout_s=0.5,
                       in_progress_timeout_s=5.0)
    m.start(0.0)
    m.step(_cmd_ack(22, MavResult.IN_PROGRESS), 0.1)
    assert m.step(None, 1.0) == [] and not m.done              # no resend while in progress
    m.step(_cmd_ack(22, MavResult.FAILED), 2.0)
    assert isinstance(m.error, CommandError) and m.error.result == MavResult.FAILED
    assert str(m.error) == "command MAV_CMD_NAV_TAKEOFF failed: MAV_RESULT_FAILED"


def test_command_int_scales_global_coordinates():
    m = CommandMachine(192, [0, 0, 0, 0, -35.1234567, 149.7654321, 20], target_system=1,
                       use_int=True, frame=6)
    out = m.start(0.0)[0]
    assert out.get_type() == "COMMAND_INT"
    assert (out.x, out.y, out.z) == (-351234567, 1497654321, 20)


def _pv(name, value, ptype=9):
    return _src(message("PARAM_VALUE", param_id=name.encode(), param_value=value,
                        param_type=ptype, param_count=1, param_index=0))


def test_param_read_and_confirmed_write():
    r = ParamMachine("WP_RADIUS", target_system=1)
    assert r.start(0.0)[0].get_type() == "PARAM_REQUEST_READ"
    r.step(_pv("WP_RADIUS_X", 9.0), 0.1)
    assert not r.done
    r.step(_pv("WP_RADIUS", 2.0), 0.1)
    assert r.value == 2.0 and r.param_type == 9
    w = ParamMachine("WP_RADIUS", target_system=1, value=3.5)
    assert w.start(0.0)[0].param_value == 3.5
    w.step(_pv("WP_RADIUS", 3.5), 0.1)
    assert w.done and w.error is None and w.value == 3.5


def test_param_write_kept_old_value_is_an_error():
    w = ParamMachine("CAM1_TYPE", target_system=1, value=1, retries=1, timeout_s=0.5)
    w.start(0.0)
    w.step(_pv("CAM1_TYPE", 0.0, 2), 0.1)           # vehicle refused: echoes old value
    assert len(w.step(None, 0.5)) == 1               # one retry
    w.step(None, 1.0)
    assert isinstance(w.error, ParamError) and "kept value 0" in str(w.error)
    with pytest.raises(ValueError, match="1-16"):
        ParamMachine("A_NAME_LONGER_THAN_16", target_system=1)
