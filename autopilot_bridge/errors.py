"""Exceptions raised by :mod:`autopilot_bridge`.

The tree (catch the widest class you can act on)::

    BridgeError
     ├── LinkError                      the link itself failed
     │    ├── LinkClosed                the link was closed (by us or the peer)
     │    └── LinkTimeout               no answer in time (vehicle silent, lossy link)
     ├── ProtocolError                  malformed or unexpected message (carries msg id / seq)
     ├── CommandError(command, result)  COMMAND_ACK was not ACCEPTED, or no ACK at all
     │    ├── CommandTimeout            ... no ACK after every retry (also a LinkTimeout)
     │    └── NotReadyError             arming / a mode change still refused when the retry
     │                                  timeout ran out; carries the vehicle's own STATUSTEXT
     ├── ParamError(name)               PARAM_VALUE never confirmed the read/write
     ├── ModeError(mode)                unknown mode name, or the HEARTBEAT never showed it
     └── MissionTransferError(result, phase, item_seq)
          ├── MissionTransferTimeout    the vehicle went silent (also a LinkTimeout)
          └── MissionVerifyError        read-back differs from what was uploaded

``result`` of a :class:`MissionTransferError` is the vehicle's ``MAV_MISSION_RESULT`` (a
:class:`~autopilot_bridge.types.MissionResult`) or ``None`` when the vehicle never answered.
"""

from __future__ import annotations

from autopilot_bridge.types import MavCmd, MavResult, MissionResult

__all__ = [
    "BridgeError",
    "CommandError",
    "CommandTimeout",
    "LinkClosed",
    "LinkError",
    "LinkTimeout",
    "MissionTransferError",
    "MissionTransferTimeout",
    "MissionVerifyError",
    "ModeError",
    "NotReadyError",
    "ParamError",
    "ProtocolError",
]


class BridgeError(Exception):
    """Base class of every error raised by the bridge."""


class LinkError(BridgeError):
    """The MAVLink link failed."""


class LinkClosed(LinkError):
    """The link is closed; nothing more can be sent or received on it."""


class LinkTimeout(LinkError):
    """The peer did not answer in time."""


class ProtocolError(BridgeError):
    """A malformed or unexpected message.

    Parameters
    ----------
    message : str
        What was wrong.
    msg_id : int or None
        MAVLink message id of the offending message.
    seq : int or None
        Its sequence number (mission seq or packet seq) when known.
    """

    def __init__(self, message: str, *, msg_id: int | None = None, seq: int | None = None):
        super().__init__(message)
        self.msg_id = msg_id
        self.seq = seq


def _as_enum(enum_cls: type, value: int | None) -> object:
    if value is None:
        return None
    try:
        return enum_cls(value)
    except ValueError:
        return value


def _enum_name(value: object, prefix: str) -> str:
    name = getattr(value, "name", None)
    if name is not None:
        return f"{prefix}{name}"
    return "no answer" if value is None else f"{prefix}{value}"


class CommandError(BridgeError):
    """A COMMAND_LONG/INT was not accepted.

    Parameters
    ----------
    command : int
        The MAV_CMD that failed.
    result : int or None
        The MAV_RESULT of the COMMAND_ACK, ``None`` when no ACK came.
    detail : str
        Extra context for the message.
    """

    def __init__(self, command: int, result: int | None, detail: str = ""):
        self.command = _as_enum(MavCmd, command)
        self.result = _as_enum(MavResult, result)
        cmd = _enum_name(self.command, "MAV_CMD_")
        res = _enum_name(self.result, "MAV_RESULT_")
        text = f"command {cmd} failed: {res}"
        super().__init__(f"{text} ({detail})" if detail else text)


class CommandTimeout(CommandError, LinkTimeout):
    """No COMMAND_ACK after every retry."""


class NotReadyError(CommandError):
    """The vehicle kept refusing a command (FAILED / TEMPORARILY_REJECTED) until the timeout.

    Parameters
    ----------
    command : int
        The MAV_CMD (COMPONENT_ARM_DISARM, DO_SET_MODE).
    result : int or None
        MAV_RESULT of the last refusal (``None``: the last attempt got no ACK).
    vehicle_text : str or None
        The vehicle's own reason: the STATUSTEXTs of its last refusal ("Arm: Gyros
        inconsistent", "Mode change to GUIDED failed: requires position"), joined by "; ".
    waited_s : float
        How long it was retried.
    attempts : int
        Commands sent.
    ready : bool
        Whether the vehicle's telemetry said its start-up was over (GPS fix, EKF position,
        home) when it gave up: the refusal then is not a start-up wait but a check that
        fails for good (a bad parameter, a mode that cannot arm).
    """

    def __init__(self, command: int, result: int | None, *, vehicle_text: str | None,
                 waited_s: float, attempts: int, ready: bool = False, what: str = ""):
        self.vehicle_text = vehicle_text
        self.waited_s = waited_s
        self.attempts = attempts
        self.ready = ready
        why = vehicle_text or "the vehicle sent no reason"
        lead = f"{what}: " if what else ""
        super().__init__(command, result, f"{lead}still refused after {waited_s:.1f} s and "
                                          f"{attempts} attempts: {why}")


class ParamError(BridgeError):
    """A parameter read or write was not confirmed by PARAM_VALUE."""

    def __init__(self, name: str, detail: str):
        self.name = name
        super().__init__(f"parameter {name}: {detail}")


class ModeError(BridgeError):
    """A mode name is unknown for the vehicle type, or the vehicle never entered it."""

    def __init__(self, mode: str, detail: str):
        self.mode = mode
        super().__init__(f"mode {mode}: {detail}")


class MissionTransferError(BridgeError):
    """A mission/fence/rally transfer failed.

    Parameters
    ----------
    result : MissionResult or int or None
        The vehicle's MAV_MISSION_RESULT, ``None`` when it never answered.
    phase : str
        ``"count"``, ``"upload"``, ``"download"``, ``"verify"``, ``"clear"`` or ``"set_current"``.
    item_seq : int or None
        The item the failure concerns, when known.
    detail : str
        Extra context.
    """

    def __init__(
        self,
        result: int | None,
        phase: str,
        item_seq: int | None = None,
        detail: str = "",
    ):
        self.result = _as_enum(MissionResult, result)
        self.phase = phase
        self.item_seq = item_seq
        self.detail = detail
        res = _enum_name(self.result, "MAV_MISSION_") if result is not None else "timeout"
        at = f" at item {item_seq}" if item_seq is not None else ""
        text = f"{phase} failed: {res}{at}"
        super().__init__(f"{text} ({detail})" if detail else text)


class MissionTransferTimeout(MissionTransferError, LinkTimeout):
    """The vehicle stopped answering during a transfer."""


class MissionVerifyError(MissionTransferError):
    """The mission read back after an upload differs from the one sent."""
