"""The ports an ArduPilot SITL instance opens, and picking an instance whose ports are free.

ArduPilot keeps the instance in a ``uint8_t`` (``SITL_State::_instance``) and adds ``10 *
instance`` to every base port in ``SITL_State::_parse_command_line``: ``-I 263`` is instance 7
and listens on 5830, not 8390. Per instance it opens (``libraries/AP_HAL_SITL``):

* TCP ``5760 + 10*I`` (SERIAL0, ``"tcp:0:wait"``), ``5762 + 10*I`` and ``5763 + 10*I``
  (SERIAL1/2, ``"tcp:2"`` / ``"tcp:3"``: ``UARTDriver`` adds N <= 1000 to the base port);
* UDP ``5501 + 10*I``, the RC input (``AP_RCProtocol_UDP`` / ``SITL_State::_setup_fdm``).

``python -m sitl`` uses the same TCP ports and the same 8-bit instance.
"""

from __future__ import annotations

import socket
from collections.abc import Iterable

__all__ = ["MAX_INSTANCE", "free_instances", "instance_free", "instance_of", "tcp_ports",
           "udp_ports"]

#: The largest instance ArduPilot can hold (uint8_t).
MAX_INSTANCE = 255
BASE_TCP, RCIN_UDP = 5760, 5501


def instance_of(requested: int) -> int:
    """The instance ArduPilot ends up with for ``-I requested`` (kept in 8 bits).

    >>> instance_of(7), instance_of(263)
    (7, 7)
    """
    return int(requested) & 0xFF


def tcp_ports(instance: int) -> tuple[int, int, int]:
    """SERIAL0/1/2 TCP ports of an instance.

    >>> tcp_ports(0), tcp_ports(255)
    ((5760, 5762, 5763), (8310, 8312, 8313))
    """
    base = BASE_TCP + 10 * instance_of(instance)
    return base, base + 2, base + 3


def udp_ports(instance: int) -> tuple[int]:
    """UDP ports an instance binds (the RC input)."""
    return (RCIN_UDP + 10 * instance_of(instance),)


def _free(port: int, kind: int, host: str) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def instance_free(instance: int, host: str = "127.0.0.1") -> bool:
    """Whether every port the instance opens (TCP and UDP) can be bound now."""
    return (all(_free(p, socket.SOCK_STREAM, host) for p in tcp_ports(instance))
            and all(_free(p, socket.SOCK_DGRAM, host) for p in udp_ports(instance)))


def free_instances(n: int, *, start: int = 0, stop: int = MAX_INSTANCE + 1, first: int | None = None,
                   skip: Iterable[int] = ()) -> list[int]:
    """``n`` instances in ``start..stop-1`` (never past 255) whose ports are all free.

    The search starts at ``first`` (default ``start``) and wraps round, so processes that
    start from different points rarely race for the same instance.

    Raises
    ------
    RuntimeError
        Fewer than ``n`` free instances.
    """
    stop = min(stop, MAX_INSTANCE + 1)
    if not 0 <= start < stop:
        raise ValueError(f"instance range {start}..{stop - 1} is outside 0..{MAX_INSTANCE}")
    span = stop - start
    offset = 0 if first is None else (int(first) - start) % span
    skipped = set(skip)
    found: list[int] = []
    for k in range(span):
        i = start + (offset + k) % span
        if i not in skipped and instance_free(i):
            found.append(i)
            if len(found) == n:
                return found
    raise RuntimeError(f"no {n} free SITL instances in {start}..{stop - 1} "
                       "(TCP 5760/5762/5763 + 10*I, UDP 5501 + 10*I)")
