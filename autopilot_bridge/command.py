"""COMMAND_LONG / COMMAND_INT with COMMAND_ACK matching, retries and timeouts.

:class:`CommandMachine` is pure (``start(now)`` / ``step(msg_or_None, now)`` return messages
to send); :func:`send_command` drives it on a link. COMMAND_LONG retries increment
``confirmation`` as the spec asks; ``MAV_RESULT_IN_PROGRESS`` extends the wait without
resending.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from autopilot_bridge.channel import Channel
from autopilot_bridge.codec import Message, message
from autopilot_bridge.errors import CommandError, CommandTimeout
from autopilot_bridge.types import GLOBAL_FRAMES, MavResult

__all__ = ["CommandMachine", "send_command"]

logger = logging.getLogger(__name__)


class CommandMachine:
    """One command transaction.

    Parameters
    ----------
    command : int
        MAV_CMD.
    params : sequence of 7 floats
        param1..param7 (for COMMAND_INT param5/6 are lat/lon degrees in global frames).
    target_system, target_component : int
        The vehicle.
    own_sysid : int or None
        Only ACKs addressed to this sysid (or to 0) count.
    use_int : bool
        Send COMMAND_INT instead of COMMAND_LONG.
    frame : int
        COMMAND_INT frame.
    retries : int
        Resends after the first attempt.
    timeout_s : float
        Wait per attempt.
    in_progress_timeout_s : float
        Extra wait after a MAV_RESULT_IN_PROGRESS.

    Attributes
    ----------
    done : bool
    error : CommandError or None
    ack : Message or None
        The final COMMAND_ACK.
    """

    def __init__(self, command: int, params: Sequence[float], *, target_system: int,
                 target_component: int = 1, own_sysid: int | None = None,
                 use_int: bool = False, frame: int = 0, retries: int = 3,
                 timeout_s: float = 1.0, in_progress_timeout_s: float = 10.0):
        p = list(params) + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"command {command}: at most 7 params, got {len(params)}")
        self.command, self.params = int(command), [float(v) for v in p]
        self.ts, self.tc, self.own_sysid = target_system, target_component, own_sysid
        self.use_int, self.frame = use_int, frame
        self.retries, self.timeout_s = retries, timeout_s
        self.in_progress_timeout_s = in_progress_timeout_s
        self.attempts = 0
        self.done = False
        self.error: CommandError | None = None
        self.ack: Message | None = None
        self.deadline = float("inf")

    def _msg(self) -> Message:
        p = self.params
        if self.use_int:
            scale = 1e7 if self.frame in GLOBAL_FRAMES else 1.0
            return message("COMMAND_INT", target_system=self.ts, target_component=self.tc,
                           frame=self.frame, command=self.command, current=0, autocontinue=0,
                           param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                           x=round(p[4] * scale), y=round(p[5] * scale), z=p[6])
        return message("COMMAND_LONG", target_system=self.ts, target_component=self.tc,
                       command=self.command, confirmation=min(self.attempts - 1, 255),
                       param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4],
                       param6=p[5], param7=p[6])

    def _send(self, now: float) -> list[Message]:
        self.attempts += 1
        self.deadline = now + self.timeout_s
        return [self._msg()]

    def start(self, now: float) -> list[Message]:
        """Send the command the first time."""
        return self._send(now)

    def _finish(self, error: CommandError | None) -> list[Message]:
        self.done, self.error, self.deadline = True, error, float("inf")
        return []

    def step(self, msg: Message | None, now: float) -> list[Message]:
        """Feed a message (``None`` = clock tick); return what to send."""
        if self.done:
            return []
        if msg is None:
            if now < self.deadline:
                return []
            if self.attempts > self.retries:
                return self._finish(CommandTimeout(
                    self.command, None, f"no COMMAND_ACK after {self.attempts} tries"))
            return self._send(now)
        if msg.get_type() != "COMMAND_ACK" or int(msg.command) != self.command:
            return []
        target = int(getattr(msg, "target_system", 0))
        if self.own_sysid is not None and target not in (0, self.own_sysid):
            return []
        if msg.result == MavResult.IN_PROGRESS:
            self.deadline = now + self.in_progress_timeout_s
            return []
        self.ack = msg
        if msg.result == MavResult.ACCEPTED:
            return self._finish(None)
        return self._finish(CommandError(self.command, int(msg.result)))


async def send_command(link: Channel, target_system: int, command: int,
                       params: Sequence[float] = (), *, target_component: int = 1,
                       use_int: bool = False, frame: int = 0, retries: int = 3,
                       timeout_s: float = 1.0) -> Message:
    """Send a command and wait for its ACCEPTED COMMAND_ACK.

    Returns
    -------
    Message
        The COMMAND_ACK.

    Raises
    ------
    CommandError
        The ACK was not ACCEPTED (``.result`` is the MAV_RESULT).
    CommandTimeout
        No ACK after ``retries + 1`` attempts.
    """
    m = CommandMachine(command, params, target_system=target_system,
                       target_component=target_component, own_sysid=link.sysid,
                       use_int=use_int, frame=frame, retries=retries, timeout_s=timeout_s)
    clock = link.clock
    async with link.subscribe("COMMAND_ACK", sysid=target_system) as sub:
        for out in m.start(clock.monotonic()):
            await link.send(out)
        while not m.done:
            msg = await sub.get(timeout=max(0.0, m.deadline - clock.monotonic()))
            for out in m.step(msg, clock.monotonic()):
                await link.send(out)
    if m.error is not None:
        raise m.error
    assert m.ack is not None
    return m.ack
