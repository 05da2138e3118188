"""COMMAND_LONG / COMMAND_INT / SET_MODE / SET_POSITION_TARGET_GLOBAL_INT handlers.

Results follow ArduPilot's ``GCS_MAVLINK::handle_command_*`` and the vehicle
overrides (``ArduCopter/GCS_Mavlink.cpp``, ``Rover/GCS_Mavlink.cpp``):
unknown commands are ``MAV_RESULT_UNSUPPORTED``; ``SET_MODE`` is answered
with a COMMAND_ACK whose ``command`` is the SET_MODE message id (11), as
ArduPilot does.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import modes
from sitl.autopilot.vehicle import FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC

if TYPE_CHECKING:
    from sitl.autopilot.telemetry import Telemetry
    from sitl.autopilot.trigger import TriggerCamera
    from sitl.autopilot.vehicle import VehicleSim

logger = logging.getLogger(__name__)

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
FORCE_REBOOT_MAGIC = 20190226.0


class CommandTarget(Protocol):
    """What the handlers use of the autopilot (:class:`sitl.autopilot.Autopilot` has it)."""

    kind: str
    sim: VehicleSim
    telemetry: Telemetry
    camera: TriggerCamera
    reboot_requested: bool

    def send(self, chan: int | None, msg: Any) -> None:
        """Queue a message for one channel (None: every channel)."""

    def request_message(self, chan: int, msgid: int, param2: float = 0.0) -> bool:
        """Send one message on request (MAV_CMD_REQUEST_MESSAGE)."""

    def set_message_interval(self, chan: int, msgid: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL."""

    def message_interval_us(self, chan: int, msgid: int) -> int:
        """Current interval (µs) of a message on a channel (-1 if off)."""

    def _camera_trigg_dist(self, distance: float, trigger_now: float) -> None:
        """MAV_CMD_DO_SET_CAM_TRIGG_DIST."""

    def _picture(self) -> None:
        """Take one picture now."""


@dataclasses.dataclass(frozen=True)
class Cmd:
    """A COMMAND_LONG or COMMAND_INT in one shape (x/y as degrees for COMMAND_INT)."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float
    p6: float
    p7: float
    frame: int | None  # None for COMMAND_LONG
    src: tuple[int, int]


def _ack(ap: CommandTarget, chan: int, cmd: Cmd, result: int) -> None:
    ap.send(chan, mavlink.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1]))


def handle_command_long(ap: CommandTarget, msg: Any, chan: int) -> None:
    """COMMAND_LONG -> COMMAND_ACK."""
    cmd = Cmd(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
              msg.param6, msg.param7, None, (msg.get_srcSystem(), msg.get_srcComponent()))
    _dispatch(ap, chan, cmd)


def handle_command_int(ap: CommandTarget, msg: Any, chan: int) -> None:
    """COMMAND_INT -> COMMAND_ACK (x/y are degE7)."""
    cmd = Cmd(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7,
              msg.y * 1e-7, msg.z, int(msg.frame), (msg.get_srcSystem(), msg.get_srcComponent()))
    _dispatch(ap, chan, cmd)


def _dispatch(ap: CommandTarget, chan: int, cmd: Cmd) -> None:
    fn = _TABLE.get(cmd.command)
    result = fn(ap, chan, cmd) if fn is not None else UNSUPPORTED
    if result is not None:
        _ack(ap, chan, cmd, result)
    post = getattr(ap, "_post_ack", None)
    if post is not None:
        ap._post_ack = None  # type: ignore[attr-defined]
        post()


def handle_set_mode(ap: CommandTarget, msg: Any, chan: int) -> None:
    """SET_MODE -> mode change, acked with command = 11 (``GCS_MAVLINK::handle_set_mode``)."""
    result = _set_mode_common(ap, int(msg.base_mode), int(msg.custom_mode))
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    ap.send(chan, mavlink.MAVLink_command_ack_message(11, result, 0, 0, src[0], src[1]))


def _set_mode_common(ap: CommandTarget, base_mode: int, custom_mode: int) -> int:
    if not base_mode & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return FAILED
    return ACCEPTED if ap.sim.set_mode(custom_mode) else FAILED


def _do_set_mode(ap: CommandTarget, chan: int, c: Cmd) -> int:
    return _set_mode_common(ap, int(c.p1), int(c.p2))


def _arm_disarm(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if c.p1 == 1.0:
        return ACCEPTED if ap.sim.arm(force=c.p2 == FORCE_ARM_MAGIC) else FAILED
    if c.p1 == 0.0:
        return ACCEPTED if ap.sim.disarm(force=c.p2 == FORCE_DISARM_MAGIC) else FAILED
    return UNSUPPORTED


def _takeoff(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if ap.kind != modes.COPTER:
        return UNSUPPORTED
    if c.frame is not None and c.frame != MAV_FRAME_GLOBAL_RELATIVE_ALT:
        return DENIED
    return ACCEPTED if ap.sim.user_takeoff(c.p7) else FAILED


def _mode_cmd(number_copter: int, number_rover: int):  # noqa: ANN202
    def fn(ap: CommandTarget, chan: int, c: Cmd) -> int:
        number = number_copter if ap.kind == modes.COPTER else number_rover
        return ACCEPTED if ap.sim.set_mode(number) else FAILED
    return fn


def _change_speed(ap: CommandTarget, chan: int, c: Cmd) -> int:
    return ACCEPTED if ap.sim.change_speed(c.p2) else FAILED


def _set_reverse(ap: CommandTarget, chan: int, c: Cmd) -> int:
    """MAV_CMD_DO_SET_REVERSE (Rover ``handle_command_int_packet``): param1 1 reverse, else forward."""
    if ap.kind != modes.ROVER:
        return UNSUPPORTED
    ap.sim.set_reversed(c.p1 == 1)
    return ACCEPTED


def _mission_start(ap: CommandTarget, chan: int, c: Cmd) -> int:
    """MAV_CMD_MISSION_START (``handle_MAV_CMD_MISSION_START``): AUTO, and copter auto-arms."""
    s = ap.sim
    if c.p1 != 0 or c.p2 != 0:  # first/last item: not supported by ArduPilot
        return DENIED
    if ap.kind == modes.COPTER:
        if not s.set_mode(3):
            return FAILED
        s.auto_armed = True
        if not s.mission_running():
            s._mission_start_or_resume()
        return ACCEPTED
    if not s.set_mode(10):
        return FAILED
    return ACCEPTED


def _set_mission_current(ap: CommandTarget, chan: int, c: Cmd) -> int:
    seq = int(c.p1)
    if c.p2 > 0.5:
        ap.sim.jump_counts.clear()
    return ACCEPTED if ap.sim.set_current(seq) else DENIED


def _set_message_interval(ap: CommandTarget, chan: int, c: Cmd) -> int:
    return ACCEPTED if ap.set_message_interval(chan, int(c.p1), c.p2) else DENIED


def _get_message_interval(ap: CommandTarget, chan: int, c: Cmd) -> int:
    mid = int(c.p1)
    if mid not in ap.telemetry.builders:
        return FAILED
    ap.send(chan, mavlink.MAVLink_message_interval_message(mid, ap.message_interval_us(chan, mid)))
    return ACCEPTED


def _request_message(ap: CommandTarget, chan: int, c: Cmd) -> int | None:
    mid = int(c.p1)
    if mid not in ap.telemetry.builders and mid != 22:
        return FAILED
    ap._post_ack = lambda: ap.request_message(chan, mid, c.p2)  # type: ignore[attr-defined]
    return ACCEPTED


def _request_capabilities(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if int(c.p1) != 1:
        return ACCEPTED
    ap._post_ack = lambda: ap.request_message(chan, 148)  # type: ignore[attr-defined]
    return ACCEPTED


def _get_home(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if not ap.sim.home_set:
        return FAILED
    ap._post_ack = lambda: ap.request_message(chan, 242)  # type: ignore[attr-defined]
    return ACCEPTED


def _set_home(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if c.p1 == 1.0:
        if not ap.sim.position_ok():
            return FAILED
        ap.sim.set_home_here()
        return ACCEPTED
    if c.p5 == 0 and c.p6 == 0:
        return FAILED
    ap.sim.set_home(c.p5, c.p6, c.p7)
    return ACCEPTED


def _reboot(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if int(c.p1) not in (1, 3):
        return UNSUPPORTED if int(c.p1) != 0 else ACCEPTED
    if ap.sim.armed and c.p6 != FORCE_REBOOT_MAGIC:
        return FAILED
    ap.reboot_requested = True
    return ACCEPTED


def _trigg_dist(ap: CommandTarget, chan: int, c: Cmd) -> int:
    ap._camera_trigg_dist(c.p1, c.p3)
    return ACCEPTED


def _digicam(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if int(c.p5) == 1:
        ap._picture()
    return ACCEPTED


def _image_start(ap: CommandTarget, chan: int, c: Cmd) -> int:
    if not ap.camera.present:
        return UNSUPPORTED
    if int(c.p3) == 1:
        ap._picture()
        return ACCEPTED
    return UNSUPPORTED


def _reposition(ap: CommandTarget, chan: int, c: Cmd) -> int:
    """MAV_CMD_DO_REPOSITION (COMMAND_INT): GUIDED goto, switching to GUIDED if param2 bit 0."""
    if c.frame is None:
        return UNSUPPORTED
    guided = 4 if ap.kind == modes.COPTER else 15
    if int(c.p2) & 1 and not ap.sim.set_mode(guided):
        return FAILED
    if ap.sim.mode != guided:
        return FAILED
    frame = c.frame if c.frame is not None else 6
    return ACCEPTED if ap.sim.guided_goto(c.p5, c.p6, c.p7, frame) else FAILED


def _accept(ap: CommandTarget, chan: int, c: Cmd) -> int:
    return ACCEPTED


_TABLE = {
    11: None,
    176: _do_set_mode, 400: _arm_disarm, 22: _takeoff, 20: _mode_cmd(6, 11), 21: _mode_cmd(9, -1),
    17: _mode_cmd(5, 5), 178: _change_speed, 194: _set_reverse, 300: _mission_start, 224: _set_mission_current,
    511: _set_message_interval, 510: _get_message_interval, 512: _request_message,
    520: _request_capabilities, 410: _get_home, 179: _set_home, 246: _reboot, 206: _trigg_dist,
    203: _digicam, 2000: _image_start, 192: _reposition, 181: _accept, 183: _accept,
    209: _accept,  # DO_MOTOR_TEST: accepted, nothing moves
}
_TABLE = {k: v for k, v in _TABLE.items() if v is not None}


def handle_position_target(ap: CommandTarget, msg: Any) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT: position targets in GUIDED only; silently ignored otherwise."""
    s = ap.sim
    guided = 4 if ap.kind == modes.COPTER else 15
    if s.mode != guided:
        return
    if int(msg.coordinate_frame) not in (0, 3, 5, 6, 10, 11):
        return
    mask = int(msg.type_mask)
    pos_ignore = mask & 0b111 == 0b111
    if pos_ignore:
        return
    s.guided_goto(msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt), int(msg.coordinate_frame))
