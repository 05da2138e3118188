"""Parameter read/write with PARAM_VALUE confirmation (PARAM_REQUEST_READ / PARAM_SET).

ArduPilot answers both with PARAM_VALUE carrying the value as a float (whatever the type);
a refused PARAM_SET is answered with the old value, which :class:`ParamMachine` reports.
"""

from __future__ import annotations

import math

from autopilot_bridge.channel import Channel
from autopilot_bridge.codec import Message, message
from autopilot_bridge.errors import ParamError

__all__ = ["MAV_PARAM_TYPE_REAL32", "ParamMachine", "read_param", "write_param"]

MAV_PARAM_TYPE_REAL32 = 9


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


class ParamMachine:
    """Read (``value is None``) or write one parameter.

    Attributes
    ----------
    value : float or None
        The confirmed value when done.
    param_type : int or None
        MAV_PARAM_TYPE from the PARAM_VALUE.
    """

    def __init__(self, name: str, *, target_system: int, target_component: int = 1,
                 value: float | None = None, param_type: int = MAV_PARAM_TYPE_REAL32,
                 retries: int = 3, timeout_s: float = 1.0):
        if not name or len(name) > 16:
            raise ValueError(f"parameter name {name!r}: must be 1-16 characters")
        self.name = name
        self.ts, self.tc = target_system, target_component
        self.want = value
        self.req_type = param_type
        self.retries, self.timeout_s = retries, timeout_s
        self.attempts = 0
        self.done = False
        self.error: ParamError | None = None
        self.value: float | None = None
        self.param_type: int | None = None
        self.deadline = float("inf")
        self._last_seen: float | None = None

    def _send(self, now: float) -> list[Message]:
        self.attempts += 1
        self.deadline = now + self.timeout_s
        pid = self.name.encode()
        if self.want is None:
            return [message("PARAM_REQUEST_READ", target_system=self.ts, target_component=self.tc,
                            param_id=pid, param_index=-1)]
        return [message("PARAM_SET", target_system=self.ts, target_component=self.tc,
                        param_id=pid, param_value=float(self.want), param_type=self.req_type)]

    def start(self, now: float) -> list[Message]:
        """Send the request."""
        return self._send(now)

    def step(self, msg: Message | None, now: float) -> list[Message]:
        """Feed a message (``None`` = tick); return what to send."""
        if self.done:
            return []
        if msg is None:
            if now < self.deadline:
                return []
            if self.attempts > self.retries:
                detail = (f"no PARAM_VALUE after {self.attempts} tries" if self._last_seen is None
                          else f"vehicle kept value {self._last_seen:g}, wanted {self.want:g}")
                self.done, self.error = True, ParamError(self.name, detail)
                return []
            return self._send(now)
        if msg.get_type() != "PARAM_VALUE":
            return []
        pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
        if pid.rstrip("\x00") != self.name:
            return []
        v = float(msg.param_value)
        if self.want is not None and not _same(v, float(self.want)):
            self._last_seen = v
            return []
        self.value, self.param_type, self.done = v, int(msg.param_type), True
        return []


async def _run(link: Channel, m: ParamMachine) -> ParamMachine:
    clock = link.clock
    async with link.subscribe("PARAM_VALUE", sysid=m.ts) as sub:
        for out in m.start(clock.monotonic()):
            await link.send(out)
        while not m.done:
            msg = await sub.get(timeout=max(0.0, m.deadline - clock.monotonic()))
            for out in m.step(msg, clock.monotonic()):
                await link.send(out)
    if m.error is not None:
        raise m.error
    return m


async def read_param(link: Channel, target_system: int, name: str, *,
                     target_component: int = 1, retries: int = 3,
                     timeout_s: float = 1.0) -> tuple[float, int]:
    """Read a parameter; return ``(value, MAV_PARAM_TYPE)``.

    Raises
    ------
    ParamError
        No PARAM_VALUE for ``name`` (unknown parameter or a silent vehicle).
    """
    m = await _run(link, ParamMachine(name, target_system=target_system,
                                      target_component=target_component, retries=retries,
                                      timeout_s=timeout_s))
    assert m.value is not None and m.param_type is not None
    return m.value, m.param_type


async def write_param(link: Channel, target_system: int, name: str, value: float, *,
                      param_type: int = MAV_PARAM_TYPE_REAL32, target_component: int = 1,
                      retries: int = 3, timeout_s: float = 1.0) -> float:
    """Write a parameter and return the value PARAM_VALUE confirmed.

    Raises
    ------
    ParamError
        Never confirmed, or the vehicle kept another value.
    """
    m = await _run(link, ParamMachine(name, target_system=target_system,
                                      target_component=target_component, value=value,
                                      param_type=param_type, retries=retries,
                                      timeout_s=timeout_s))
    assert m.value is not None
    return m.value
