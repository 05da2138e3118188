"""Is an ArduPilot vehicle ready to arm, and arming / mode changes that wait until it is.

A real autopilot refuses to arm until its estimator is ready: tens of simulated seconds
after boot in SITL (longer on hardware, and again after every reboot). Each refusal is a
``COMMAND_ACK`` with ``MAV_RESULT_FAILED`` and the reason in STATUSTEXT at severity
CRITICAL ("Arm: System not initialised", "Arm: Gyros inconsistent", "Arm: Need Position
Estimate" ...; ``AP_Arming::check_failed``). The vehicle also says it in telemetry:

* ``GPS_RAW_INT.fix_type`` (3 = 3-D fix),
* ``EKF_STATUS_REPORT.flags`` (attitude, absolute horizontal position, not
  ``CONST_POS_MODE``),
* ``SYS_STATUS`` bit ``MAV_SYS_STATUS_PREARM_CHECK`` in ``onboard_control_sensors_health``
  (the 1 Hz pre-arm checks pass),
* ``HOME_POSITION`` (home set),
* its last "PreArm:"/"Arm:" STATUSTEXT.

:func:`readiness_of` folds a :class:`~autopilot_bridge.telemetry.VehicleState` into a
:class:`Readiness`; :func:`arm_when_ready` and :func:`change_mode` retry a refused command
with backoff until a timeout and then raise :class:`~autopilot_bridge.errors.NotReadyError`
naming the vehicle's own text.

>>> r = Readiness(gps_fix_type=3, ekf_flags=0xA7, prearm_ok=False, home_set=False,
...               last_arm_text="PreArm: Need Position Estimate")
>>> r.ready, r.reason()
(False, 'waiting for pre-arm: PreArm: Need Position Estimate')
"""

from __future__ import annotations

import asyncio
import dataclasses
import inspect
import logging
from collections.abc import Awaitable, Callable, Iterator, Mapping, Sequence
from typing import Any, Protocol

from autopilot_bridge.channel import Channel
from autopilot_bridge.codec import Message, message
from autopilot_bridge.errors import CommandError, CommandTimeout, ModeError, NotReadyError
from autopilot_bridge.telemetry import (
    ARM_TEXT_PREFIXES,
    MODE_TEXT_PREFIXES,
    VehicleState,
    is_booting,
    statustext,
)
from autopilot_bridge.types import MavCmd, MavResult

__all__ = [
    "EKF_ATTITUDE",
    "EKF_CONST_POS_MODE",
    "EKF_POS_HORIZ_ABS",
    "EKF_PRED_POS_HORIZ_ABS",
    "EKF_UNINITIALIZED",
    "FORCE_ARM_MAGIC",
    "Readiness",
    "RetryPolicy",
    "VehicleLike",
    "arm_when_ready",
    "change_mode",
    "readiness_of",
    "wait_ready",
]

logger = logging.getLogger(__name__)

# EKF_STATUS_FLAGS (common.xml)
EKF_ATTITUDE = 1
EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_ABS = 512
EKF_UNINITIALIZED = 1024
EKF_GPS_GLITCHING = 32768

#: ArduPilot's force-arm param2 (``GCS.h`` magic_force_arm_value; MAVLink's 21196 is not it).
FORCE_ARM_MAGIC = 2989.0

#: MAV_RESULTs that mean "not now": the command is sent again after a backoff.
RETRY_RESULTS = frozenset({MavResult.FAILED, MavResult.TEMPORARILY_REJECTED})

#: ``on_wait`` callbacks get the reason the vehicle is still waiting; they may be async.
OnWait = Callable[[str], object] | Callable[[str], Awaitable[object]]


class VehicleLike(Protocol):
    """What arming and mode changes need of a vehicle (:class:`autopilot_bridge.vehicle.Vehicle`).

    Attributes
    ----------
    sysid : int
        The vehicle's MAVLink system id.
    kind : str
        ``"copter"``, ``"rover"``, ``"plane"`` or ``"other"``.
    """

    sysid: int
    kind: str

    @property
    def link(self) -> Channel:
        """The link it is on (to hear its STATUSTEXT and send SET_MODE)."""
        ...

    @property
    def state(self) -> VehicleState:
        """Snapshot of its latest telemetry."""
        ...

    async def command_long(self, command: int, p1: float = 0, p2: float = 0, p3: float = 0,
                           p4: float = 0, p5: float = 0, p6: float = 0, p7: float = 0, *,
                           retries: int = 3, timeout_s: float = 1.0) -> Message:
        """Send COMMAND_LONG; return the ACCEPTED COMMAND_ACK (raise CommandError otherwise)."""
        ...

    async def _wait_heartbeat(self, pred: Callable[[Mapping[str, Any]], bool],
                              timeout: float) -> bool:
        """Wait until ``pred`` holds for the HEARTBEAT fields; ``False`` after ``timeout``."""
        ...


@dataclasses.dataclass(frozen=True, slots=True)
class Readiness:
    """What the telemetry says about arming (``-1`` / ``None`` = not reported yet).

    Attributes
    ----------
    gps_fix_type : int
        GPS_RAW_INT.fix_type.
    ekf_flags : int
        EKF_STATUS_REPORT.flags, -1 before the first report.
    prearm_ok : bool or None
        SYS_STATUS pre-arm health bit, ``None`` when the vehicle does not report it.
    home_set : bool
        A HOME_POSITION arrived.
    last_arm_text : str or None
        The vehicle's last "PreArm:"/"Arm:" STATUSTEXT.
    """

    gps_fix_type: int = 0
    ekf_flags: int = -1
    prearm_ok: bool | None = None
    home_set: bool = False
    last_arm_text: str | None = None

    @property
    def gps_ok(self) -> bool:
        """A 3-D fix (or better)."""
        return self.gps_fix_type >= 3

    @property
    def ekf_ok(self) -> bool | None:
        """EKF has attitude and an absolute position and is not in constant-position mode.

        ``None`` when no EKF_STATUS_REPORT arrived. Like ``Copter::ekf_has_absolute_position``
        while disarmed, a predicted absolute position counts.
        """
        f = self.ekf_flags
        if f < 0:
            return None
        if f & (EKF_UNINITIALIZED | EKF_CONST_POS_MODE | EKF_GPS_GLITCHING) or not f & EKF_ATTITUDE:
            return False
        return bool(f & (EKF_POS_HORIZ_ABS | EKF_PRED_POS_HORIZ_ABS))

    @property
    def estimator_ready(self) -> bool:
        """GPS fix, EKF position (when reported) and home: the start-up is over.

        A refusal after that is a check that will not pass by waiting (a bad parameter,
        a mode that cannot arm, a failsafe).
        """
        return self.gps_ok and self.ekf_ok is not False and self.home_set

    @property
    def ready(self) -> bool:
        """GPS fix, EKF position (when reported), home set, pre-arm checks passing (when reported)."""
        return self.estimator_ready and self.prearm_ok is not False

    def reason(self) -> str | None:
        """Why the vehicle is not ready yet, the vehicle's own words first (None: ready)."""
        if self.ready:
            return None
        if self.prearm_ok is False and self.last_arm_text:
            return f"waiting for pre-arm: {self.last_arm_text}"
        if not self.gps_ok:
            return f"waiting for a GPS fix (GPS_RAW_INT fix_type {self.gps_fix_type})"
        if self.ekf_ok is False:
            return f"waiting for the EKF position (EKF_STATUS_REPORT flags 0x{self.ekf_flags:x})"
        if not self.home_set:
            return "waiting for home (no HOME_POSITION yet)"
        return "waiting for pre-arm checks (SYS_STATUS pre-arm bit not healthy)"


def readiness_of(state: VehicleState) -> Readiness:
    """The :class:`Readiness` part of a vehicle state snapshot."""
    return Readiness(gps_fix_type=state.gps_fix_type, ekf_flags=state.ekf_flags,
                     prearm_ok=state.prearm_ok, home_set=state.home_set,
                     last_arm_text=state.last_arm_text)


@dataclasses.dataclass(frozen=True, slots=True)
class RetryPolicy:
    """Backoff between attempts of a refused command.

    Attributes
    ----------
    first_s, factor, max_s : float
        Delays ``first_s, first_s*factor, ...`` capped at ``max_s`` (wall seconds).
    text_wait_s : float
        How long to wait after a refusal for the vehicle's STATUSTEXT.
    confirm_s : float
        How long an accepted command may take to show in HEARTBEAT.
    boot_wait_s : float
        How long a mode change waits for the end of the vehicle's start-up (a mode set
        during ``init_ardupilot`` is replaced by INITIAL_MODE at its end).
    """

    first_s: float = 0.5
    factor: float = 2.0
    max_s: float = 4.0
    text_wait_s: float = 0.5
    confirm_s: float = 5.0
    boot_wait_s: float = 60.0

    def delays(self) -> Iterator[float]:
        """Yield the backoff delays."""
        d = self.first_s
        while True:
            yield d
            d = min(self.max_s, d * self.factor)


async def notify_wait(on_wait: OnWait | None, reason: str) -> None:
    """Hand ``reason`` to an ``on_wait`` callback (sync or async); its errors are logged."""
    if on_wait is None:
        return
    try:
        out = on_wait(reason)
        if inspect.isawaitable(out):
            await out
    except Exception:  # a broken callback must not stop arming
        logger.exception("on_wait callback failed")


async def _attempt(v: VehicleLike, command: int, params: Sequence[float],
                   prefixes: tuple[str, ...], policy: RetryPolicy) -> tuple[int | None, list[str]]:
    """Send one command; return its MAV_RESULT (None: no ACK) and the vehicle's reason texts."""
    loop = asyncio.get_running_loop()
    async with v.link.subscribe("STATUSTEXT", sysid=v.sysid) as sub:
        try:
            await v.command_long(command, *params, retries=2, timeout_s=1.0)
            return int(MavResult.ACCEPTED), []
        except CommandTimeout:
            result: int | None = None
        except CommandError as exc:
            result = None if exc.result is None else int(exc.result)
        texts: list[str] = []
        end = loop.time() + policy.text_wait_s
        while (left := end - loop.time()) > 0:
            msg = await sub.get(timeout=left)
            if msg is None:
                break
            text = statustext(msg)
            if text.startswith(prefixes):
                texts.append(text)
                end = min(end, loop.time() + 0.1)  # the rest of a burst follows at once
        return result, texts


async def _backoff(seconds: float, wake: Callable[[], bool] | None, was: bool) -> None:
    """Sleep ``seconds``, or less once ``wake()`` turns true (it was ``was`` when the
    refused command went out; polled every 50 ms)."""
    if wake is None:
        await asyncio.sleep(seconds)
        return
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    while (left := end - loop.time()) > 0:
        await asyncio.sleep(min(0.05, left))
        now = wake()
        if now and not was:
            return
        was = now


def _prearm_passing(v: VehicleLike) -> bool:
    """The SYS_STATUS pre-arm bit reports the checks passing (the vehicle's own 1 Hz verdict)."""
    return v.state.prearm_ok is True


async def _retry(v: VehicleLike, command: int, params: Sequence[float], *, what: str,
                 prefixes: tuple[str, ...], fallback_text: Callable[[], str | None],
                 timeout_s: float, on_wait: OnWait | None, policy: RetryPolicy,
                 wake: Callable[[], bool] | None = None,
                 before: Callable[[float], Awaitable[None]] | None = None) -> None:
    """Send ``command`` until it is ACCEPTED; retry refusals with backoff until ``timeout_s``.

    ``wake`` cuts a backoff short when it turns true (arming: the pre-arm bit turns healthy);
    ``before(seconds_left)`` runs before every attempt (arming: put the mode back).
    """
    loop = asyncio.get_running_loop()
    start = loop.time()
    end = start + max(0.0, timeout_s)
    delays = policy.delays()
    attempts, last_text, last_reason = 0, None, None
    while True:
        attempts += 1
        if before is not None:
            await before(end - loop.time())
        was = bool(wake()) if wake is not None else False
        result, texts = await _attempt(v, command, params, prefixes, policy)
        if result == MavResult.ACCEPTED:
            return
        if result is not None and result not in RETRY_RESULTS:
            raise CommandError(command, result, "; ".join(texts) or fallback_text() or "")
        last_text = "; ".join(texts) or last_text or fallback_text()
        reason = last_text or readiness_of(v.state).reason() or "refused without a reason"
        if reason != last_reason:
            last_reason = reason
            logger.info("%r %s: %s", v, what, reason)
            await notify_wait(on_wait, reason)
        left = end - loop.time()
        if left <= 0:
            raise NotReadyError(command, result, vehicle_text=last_text,
                                waited_s=loop.time() - start, attempts=attempts,
                                ready=readiness_of(v.state).estimator_ready,
                                what=f"{v.kind} {what}")
        await _backoff(min(next(delays), left), wake, was)


async def _wait_boot_end(v: VehicleLike, what: str, on_wait: OnWait | None, policy: RetryPolicy) -> None:
    """Wait (up to ``policy.boot_wait_s``) until the HEARTBEAT no longer shows the start-up."""
    if not v.state.booting:
        return
    await notify_wait(on_wait, f"{what}: waiting for the end of the vehicle's start-up (HEARTBEAT "
                               f"{'MAV_STATE_BOOT' if v.kind != 'rover' else 'INITIALISING'}): a mode "
                               "set now would be replaced by INITIAL_MODE")
    await v._wait_heartbeat(lambda f: not is_booting(f.get("kind", ""), f.get("system_status"),
                                                     f.get("custom_mode")), policy.boot_wait_s)


def _mode_keeper(v: VehicleLike, mode: tuple[str, int], on_wait: OnWait | None,
                 policy: RetryPolicy) -> Callable[[float], Awaitable[None]]:
    """Before each arming attempt: put ``mode`` back if the vehicle is in another one.

    ArduPilot changes the mode itself: the end of ``init_ardupilot`` sets INITIAL_MODE over
    a mode a GCS set during the start-up, and the RC mode switch sets its mode when first
    read. Disarmed, any mode is accepted (``Copter::set_mode``: ``ignore_checks``).
    """
    name, number = mode

    async def keep(left_s: float) -> None:
        if v.state.custom_mode == number and not v.state.booting:
            return
        if not v.state.booting:
            await notify_wait(on_wait, f"in {v.state.mode}, not {name} (the vehicle changed it): "
                                       f"setting {name} again")
        await change_mode(v, name, number, timeout_s=max(1.0, left_s), on_wait=on_wait, policy=policy)

    return keep


async def arm_when_ready(v: VehicleLike, *, timeout_s: float = 120.0, force: bool = False,
                         on_wait: OnWait | None = None,
                         policy: RetryPolicy = RetryPolicy(),
                         mode: tuple[str, int] | None = None) -> None:
    """Arm, retrying refusals until ``timeout_s``; confirmed by HEARTBEAT.

    With ``mode`` = (name, custom_mode) it arms in that mode: before every attempt the mode
    is set again if the vehicle left it (the end of its start-up, its mode switch), and if
    it still armed in another one the mode is changed once the vehicle accepts it (armed,
    a mode needing a position waits for the EKF: "requires position" goes to ``on_wait``).

    Parameters
    ----------
    v : VehicleLike
        The vehicle (:class:`~autopilot_bridge.vehicle.Vehicle`).
    timeout_s : float
        Give up (raise) after this many wall seconds of refusals.
    force : bool
        ArduPilot's force-arm (param2 = 2989): skips the pre-arm checks but not the
        mandatory ones (the AHRS must be healthy).
    on_wait : callable, optional
        Called with the reason (the vehicle's text when it sent one) whenever it changes.
    policy : RetryPolicy
        Backoff.

    Raises
    ------
    NotReadyError
        Still refused at the timeout; ``.vehicle_text`` is the vehicle's last reason.
    CommandError
        Refused for good (DENIED, UNSUPPORTED), or HEARTBEAT never showed armed.
    """
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    if not v.state.armed:
        await _retry(v, MavCmd.COMPONENT_ARM_DISARM, (1, FORCE_ARM_MAGIC if force else 0),
                     what="arm", prefixes=ARM_TEXT_PREFIXES,
                     fallback_text=lambda: v.state.last_arm_text, timeout_s=timeout_s,
                     on_wait=on_wait, policy=policy, wake=lambda: _prearm_passing(v),
                     before=None if mode is None else _mode_keeper(v, mode, on_wait, policy))
        if not await v._wait_heartbeat(lambda f: f.get("armed") is True, policy.confirm_s):
            raise CommandError(MavCmd.COMPONENT_ARM_DISARM, None, "HEARTBEAT never showed armed")
    if mode is not None and v.state.custom_mode != mode[1]:
        await notify_wait(on_wait, f"armed in {v.state.mode}, not {mode[0]}: changing the mode once "
                                   "the vehicle accepts it")
        await change_mode(v, mode[0], mode[1], timeout_s=max(1.0, end - loop.time()),
                          on_wait=on_wait, policy=policy)


async def change_mode(v: VehicleLike, name: str, number: int, *, timeout_s: float = 5.0,
                      on_wait: OnWait | None = None,
                      policy: RetryPolicy = RetryPolicy()) -> None:
    """Switch to mode ``number`` (named ``name``) with DO_SET_MODE, retrying refusals.

    Falls back to the SET_MODE message when DO_SET_MODE is unsupported or unanswered.

    While the HEARTBEAT shows the vehicle's start-up it first waits for its end (up to
    ``policy.boot_wait_s``): ArduPilot accepts a mode then, but replaces it by INITIAL_MODE
    when ``init_ardupilot`` ends.

    Raises
    ------
    NotReadyError
        Still refused at the timeout ("Mode change to GUIDED failed: requires position").
    ModeError
        HEARTBEAT never showed the mode.
    """
    await _wait_boot_end(v, f"mode {name}", on_wait, policy)
    try:
        await _retry(v, MavCmd.DO_SET_MODE, (1, number), what=f"mode {name}",
                     prefixes=MODE_TEXT_PREFIXES, fallback_text=lambda: v.state.last_mode_text,
                     timeout_s=timeout_s, on_wait=on_wait, policy=policy)
    except NotReadyError as exc:
        if exc.result is not None:
            raise
        await v.link.send(message("SET_MODE", target_system=v.sysid, base_mode=1,
                                  custom_mode=number))
    except CommandError as exc:
        if exc.result != MavResult.UNSUPPORTED:
            raise
        await v.link.send(message("SET_MODE", target_system=v.sysid, base_mode=1,
                                  custom_mode=number))
    confirm = max(policy.confirm_s, timeout_s)
    if not await v._wait_heartbeat(lambda f: f.get("custom_mode") == number, confirm):
        raise ModeError(name, f"HEARTBEAT did not show custom_mode {number} in {confirm} s")


async def wait_ready(v: VehicleLike, *, timeout_s: float, on_wait: OnWait | None = None,
                     poll_s: float = 0.2) -> Readiness:
    """Wait until the telemetry says ready (:attr:`Readiness.ready`) or ``timeout_s`` passes.

    Returns the last :class:`Readiness` (check ``.ready``); ``on_wait`` gets each new reason.
    """
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    last = None
    while True:
        r = readiness_of(v.state)
        why = r.reason()
        if why is None or loop.time() >= end:
            return r
        if why != last:
            last = why
            await notify_wait(on_wait, why)
        await asyncio.sleep(poll_s)
