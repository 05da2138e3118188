"""Vehicle facade: what the rest of the GCS uses to talk to one autopilot.

>>> link = await connect("tcp:127.0.0.1:5760")          # doctest: +SKIP
>>> v = await link.wait_vehicle(timeout=15)             # doctest: +SKIP
>>> await v.set_mode("GUIDED"); await v.arm()          # doctest: +SKIP
>>> await v.upload_mission(items)                      # doctest: +SKIP  (verified by download)
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Sequence

from autopilot_bridge import mission_transfer as mt
from autopilot_bridge import readiness
from autopilot_bridge.clock import SYSTEM_CLOCK, Clock
from autopilot_bridge.codec import Message, message, msg_id
from autopilot_bridge.command import send_command
from autopilot_bridge.errors import (
    CommandError,
    CommandTimeout,
    MissionTransferError,
    MissionTransferTimeout,
    ModeError,
)
from autopilot_bridge.faults import FaultParams
from autopilot_bridge.link import MavLink, open_link
from autopilot_bridge.modes import mode_number
from autopilot_bridge.params import read_param, write_param
from autopilot_bridge.telemetry import TelemetryTracker, VehicleState, kind_of_mav_type
from autopilot_bridge.types import MavCmd, MavFrame, MavResult, MissionItem, MissionType

__all__ = [
    "FORCE_ARM_MAGIC",
    "FORCE_DISARM_MAGIC",
    "POSITION_ONLY_MASK",
    "STREAM_OF_MESSAGE",
    "Vehicle",
    "connect",
]

logger = logging.getLogger(__name__)

#: ArduPilot's magic param2 values (``GCS.h``): 2989 force-arms, 21196 force-disarms.
FORCE_ARM_MAGIC = readiness.FORCE_ARM_MAGIC
FORCE_DISARM_MAGIC = 21196.0
#: SET_POSITION_TARGET_GLOBAL_INT type_mask: position only (ignore vel, acc, yaw, yaw rate).
POSITION_ONLY_MASK = 0x0FF8

#: Legacy REQUEST_DATA_STREAM stream carrying each message (``STREAM_*_msgs`` in ArduCopter
#: and Rover GCS_Mavlink.cpp): EXTENDED_STATUS (2) = SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT,
#: NAV_CONTROLLER_OUTPUT, POSITION_TARGET_GLOBAL_INT; EXTRA3 (12) = SYSTEM_TIME,
#: BATTERY_STATUS, EKF_STATUS_REPORT, VIBRATION. HOME_POSITION is in no stream.
STREAM_OF_MESSAGE = {
    "SYS_STATUS": 2, "GPS_RAW_INT": 2, "MISSION_CURRENT": 2, "NAV_CONTROLLER_OUTPUT": 2,
    "POSITION_TARGET_GLOBAL_INT": 2, "GLOBAL_POSITION_INT": 6, "LOCAL_POSITION_NED": 6,
    "ATTITUDE": 10, "VFR_HUD": 11, "RAW_IMU": 1, "RC_CHANNELS": 3, "BATTERY_STATUS": 12,
    "SYSTEM_TIME": 12, "EKF_STATUS_REPORT": 12, "VIBRATION": 12,
}

#: A time_boot_ms going back by more than this (ms) is a reboot.
REBOOT_BACK_MS = 2000

#: Messages :meth:`Vehicle.request_telemetry` asks for (name -> highest rate in Hz, or None
#: for the requested rate): position/attitude, readiness (SYS_STATUS, GPS_RAW_INT,
#: EKF_STATUS_REPORT, HOME_POSITION), mission progress, and SYSTEM_TIME (its time_boot_ms
#: going back tells a reboot; the copter's SRn_* are 0, so it only comes when asked for).
TELEMETRY_MESSAGES: dict[str, float | None] = {
    "GLOBAL_POSITION_INT": None, "ATTITUDE": None, "GPS_RAW_INT": None, "SYS_STATUS": None,
    "VFR_HUD": None, "MISSION_CURRENT": None, "EKF_STATUS_REPORT": 2.0, "HOME_POSITION": 0.5,
    "SYSTEM_TIME": 1.0,
}


class Vehicle:
    """One autopilot on a link, found by its HEARTBEAT.

    Attributes
    ----------
    sysid, compid : int
        The autopilot's ids.
    kind : str
        ``"copter"``, ``"rover"``, ``"plane"`` or ``"other"`` (from HEARTBEAT.type).
    transfer_params : mission_transfer.TransferParams
        Timers used for mission transfers.
    """

    def __init__(self, link: MavLink[Vehicle], sysid: int, compid: int, mav_type: int):
        self.link, self.sysid, self.compid = link, sysid, compid
        self.mav_type = mav_type
        self.autopilot = 3                  # MAV_AUTOPILOT of the last HEARTBEAT (3 ArduPilot)
        self.kind = kind_of_mav_type(mav_type)
        self._tm = TelemetryTracker(sysid, mav_type)
        self._hb_event = asyncio.Event()
        self.transfer_params = mt.TransferParams()
        #: Reboots seen (the start-up in a HEARTBEAT again, or time_boot_ms going back).
        self.reboots = 0
        self._rates: dict[str, float] = {}      # what set_message_rate asked for
        self._seen_up = False
        self._boot_ms = -1
        self._connects = self._link_connects()
        self._reapply: asyncio.Task | None = None

    def __repr__(self) -> str:
        return f"<Vehicle sysid={self.sysid} {self.kind} on {self.link.name}>"

    def _on_message(self, msg: Message) -> None:
        self._tm.update(msg, self.link.clock.monotonic())
        mtype = msg.get_type()
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == self.compid:
            self.kind = self._tm.fields["kind"]
            self.autopilot = int(msg.autopilot)
            self._hb_event.set()
            booting = self.state.booting
            connects = self._link_connects()
            if booting and (self._seen_up or connects != self._connects):
                self._rebooted("its HEARTBEAT shows the start-up again")
            elif connects != self._connects:
                self._ask_again("the link reconnected")  # SITL drops TCP when it reboots
            self._connects = connects
            self._seen_up = self._seen_up or not booting
        elif mtype in ("SYSTEM_TIME", "ATTITUDE", "GLOBAL_POSITION_INT"):
            ms = int(msg.time_boot_ms)
            if 0 <= ms < self._boot_ms - REBOOT_BACK_MS:
                self._rebooted(f"time_boot_ms went back from {self._boot_ms} to {ms}")
            self._boot_ms = ms

    def _rebooted(self, why: str) -> None:
        """ArduPilot forgets at a reboot what the GCS asked to stream (SET_MESSAGE_INTERVAL,
        REQUEST_DATA_STREAM; the copter's SRn_* default to 0): ask for it again."""
        self.reboots += 1
        self._seen_up = False
        self._boot_ms = -1
        self._ask_again(f"rebooted: {why}")

    def _link_connects(self) -> int:
        return int(getattr(self.link.transport, "connects", 0))

    def _ask_again(self, why: str) -> None:
        if not self._rates:
            return
        logger.warning("%r %s: asking again for %d message rates", self, why, len(self._rates))
        if self._reapply is None or self._reapply.done():
            self._reapply = asyncio.ensure_future(self._request_rates_again())

    async def _request_rates_again(self) -> None:
        for name, rate in list(self._rates.items()):
            try:
                await self.set_message_rate(name, rate)
            except Exception as exc:  # noqa: BLE001 - the link may be going away; HEARTBEATs tell
                logger.info("%r: %s at %g Hz not requested again: %s", self, name, rate, exc)

    @property
    def state(self) -> VehicleState:
        """Snapshot of the latest telemetry, heartbeat age and inbound loss."""
        return self._tm.snapshot(self.link.clock.monotonic(), self.link.loss_pct(self.sysid))

    # -- streams --------------------------------------------------------------------------
    async def messages(self, *types: str, maxsize: int = 256) -> AsyncIterator[Message]:
        """Yield this vehicle's messages of the given types (all if none), as they arrive."""
        async with self.link.subscribe(types or None, sysid=self.sysid, maxsize=maxsize) as sub:
            async for msg in sub:
                yield msg

    async def wait_message(self, mtype: str, *, timeout: float = 5.0,
                           predicate=None) -> Message | None:
        """Return the next ``mtype`` message matching ``predicate``, or ``None`` on timeout."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        async with self.link.subscribe(mtype, sysid=self.sysid) as sub:
            while (left := end - loop.time()) > 0:
                msg = await sub.get(timeout=left)
                if msg is not None and (predicate is None or predicate(msg)):
                    return msg
        return None

    # -- commands -------------------------------------------------------------------------
    async def command_long(self, command: int, p1: float = 0, p2: float = 0, p3: float = 0,
                           p4: float = 0, p5: float = 0, p6: float = 0, p7: float = 0, *,
                           retries: int = 3, timeout_s: float = 1.0) -> Message:
        """Send COMMAND_LONG and return its ACCEPTED COMMAND_ACK (raises CommandError)."""
        return await send_command(self.link, self.sysid, command, (p1, p2, p3, p4, p5, p6, p7),
                                  target_component=self.compid, retries=retries,
                                  timeout_s=timeout_s)

    async def command_int(self, command: int, frame: int, p1: float = 0, p2: float = 0,
                          p3: float = 0, p4: float = 0, x: float = 0, y: float = 0,
                          z: float = 0, *, retries: int = 3, timeout_s: float = 1.0) -> Message:
        """Send COMMAND_INT (x/y in degrees for global frames) and return the ACK."""
        return await send_command(self.link, self.sysid, command, (p1, p2, p3, p4, x, y, z),
                                  target_component=self.compid, use_int=True, frame=frame,
                                  retries=retries, timeout_s=timeout_s)

    async def _wait_heartbeat(self, pred, timeout: float) -> bool:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while not pred(self._tm.fields):
            if (left := end - loop.time()) <= 0:
                return False
            self._hb_event.clear()
            try:
                async with asyncio.timeout(left):
                    await self._hb_event.wait()
            except TimeoutError:
                return pred(self._tm.fields)
        return True

    async def set_mode(self, name: str, *, timeout: float = 5.0,
                       on_wait: readiness.OnWait | None = None) -> None:
        """Switch mode by name (ArduCopter/Rover tables), confirmed by HEARTBEAT.custom_mode.

        Uses COMMAND_LONG DO_SET_MODE (SET_MODE when unsupported); a refusal
        (MAV_RESULT_FAILED / TEMPORARILY_REJECTED) is retried with backoff for up to
        ``timeout`` seconds (:func:`autopilot_bridge.readiness.change_mode`).

        Raises
        ------
        ModeError
            Unknown name, or the HEARTBEAT never showed the mode.
        NotReadyError
            Still refused after ``timeout``; names the vehicle's STATUSTEXT.
        CommandError
            Refused for good (DENIED).
        """
        try:
            number = mode_number(self.kind, name)
        except ValueError as exc:
            raise ModeError(name, str(exc)) from None
        await readiness.change_mode(self, name, number, timeout_s=timeout, on_wait=on_wait)

    async def arm(self, *, force: bool = False, timeout: float = 5.0,
                  on_wait: readiness.OnWait | None = None) -> None:
        """Arm (``force`` sends ArduPilot's 2989 to skip pre-arm checks); confirmed by HEARTBEAT.

        Refusals are retried for up to ``timeout`` seconds; see :meth:`arm_when_ready`
        for the long wait after a boot.
        """
        await readiness.arm_when_ready(self, timeout_s=timeout, force=force, on_wait=on_wait)

    async def arm_when_ready(self, *, timeout_s: float = 120.0, force: bool = False,
                             on_wait: readiness.OnWait | None = None,
                             mode: str | None = None) -> None:
        """Arm as soon as the vehicle lets it: retry refusals with backoff until ``timeout_s``.

        ``on_wait(reason)`` is called (sync or async) whenever the reason changes, e.g.
        "Arm: Gyros inconsistent" then "Arm: Need Position Estimate". With ``mode`` it arms
        in that mode, setting it again whenever the vehicle left it (ArduPilot's start-up
        ends by setting INITIAL_MODE); see :func:`autopilot_bridge.readiness.arm_when_ready`.

        Raises
        ------
        NotReadyError
            Still refused after ``timeout_s``; ``.vehicle_text`` is the vehicle's reason.
        ModeError
            Unknown ``mode``, or the HEARTBEAT never showed it.
        """
        wanted = None
        if mode is not None:
            try:
                wanted = (mode.strip().upper(), mode_number(self.kind, mode))
            except ValueError as exc:
                raise ModeError(mode, str(exc)) from None
        await readiness.arm_when_ready(self, timeout_s=timeout_s, force=force, on_wait=on_wait,
                                       mode=wanted)

    async def wait_ready(self, *, timeout_s: float,
                         on_wait: readiness.OnWait | None = None) -> readiness.Readiness:
        """Wait until telemetry shows GPS fix, EKF position, home and passing pre-arm checks."""
        return await readiness.wait_ready(self, timeout_s=timeout_s, on_wait=on_wait)

    @property
    def readiness(self) -> readiness.Readiness:
        """GPS fix, EKF flags, pre-arm bit, home and the last "PreArm:"/"Arm:" text."""
        return readiness.readiness_of(self.state)

    async def disarm(self, *, force: bool = False, timeout: float = 5.0) -> None:
        """Disarm (``force`` sends 21196); confirmed by HEARTBEAT."""
        await self.command_long(MavCmd.COMPONENT_ARM_DISARM, 0,
                                FORCE_DISARM_MAGIC if force else 0)
        if not await self._wait_heartbeat(lambda f: f.get("armed") is False, timeout):
            raise CommandError(MavCmd.COMPONENT_ARM_DISARM, None, "HEARTBEAT still shows armed")

    async def takeoff(self, alt_m: float) -> None:
        """Copter: MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (GUIDED and armed first)."""
        await self.command_long(MavCmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

    async def goto(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0, *,
                   frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT) -> None:
        """GUIDED go-to with a position-only SET_POSITION_TARGET_GLOBAL_INT (no ACK exists).

        ArduPilot ignores it unless the vehicle is in GUIDED.
        """
        if self._tm.fields.get("mode") != "GUIDED":
            logger.warning("goto: %r is in %s, not GUIDED; ArduPilot will ignore it", self,
                           self._tm.fields.get("mode"))
        await self.link.send(message(
            "SET_POSITION_TARGET_GLOBAL_INT", time_boot_ms=0, target_system=self.sysid,
            target_component=self.compid, coordinate_frame=int(frame),
            type_mask=POSITION_ONLY_MASK, lat_int=round(lat_deg * 1e7),
            lon_int=round(lon_deg * 1e7), alt=float(alt_m)))

    # -- message rates --------------------------------------------------------------------
    async def set_message_rate(self, name: str, rate_hz: float) -> str:
        """Ask for ``name`` at ``rate_hz`` (0 stops it); asked again after a reboot.

        Uses MAV_CMD_SET_MESSAGE_INTERVAL, falling back to REQUEST_DATA_STREAM; returns
        ``"interval"`` or ``"stream"`` saying which worked.
        """
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        self._rates[name] = rate_hz
        try:
            await self.command_long(MavCmd.SET_MESSAGE_INTERVAL, msg_id(name), interval_us,
                                    retries=1, timeout_s=0.7)
            return "interval"
        except (CommandError, CommandTimeout) as exc:
            logger.info("SET_MESSAGE_INTERVAL %s: %s; using REQUEST_DATA_STREAM", name, exc)
        stream = STREAM_OF_MESSAGE.get(name)
        if stream is None:  # in no stream: ask for it once (REQUEST_DATA_STREAM 0 would be ALL)
            try:
                await self.command_long(MavCmd.REQUEST_MESSAGE, msg_id(name), retries=1,
                                        timeout_s=0.7)
            except (CommandError, CommandTimeout) as exc:
                logger.info("REQUEST_MESSAGE %s: %s", name, exc)
            return "once"
        await self.link.send(message(
            "REQUEST_DATA_STREAM", target_system=self.sysid, target_component=self.compid,
            req_stream_id=stream, req_message_rate=max(1, round(rate_hz)) if rate_hz > 0 else 0,
            start_stop=1 if rate_hz > 0 else 0))
        return "stream"

    async def request_telemetry(self, rate_hz: float = 4.0) -> None:
        """Ask for the messages behind :attr:`state` and :attr:`readiness` at ``rate_hz``."""
        for name, cap in TELEMETRY_MESSAGES.items():
            await self.set_message_rate(name, rate_hz if cap is None else min(rate_hz, cap))

    # -- parameters -----------------------------------------------------------------------
    async def get_param(self, name: str, *, timeout_s: float = 1.0, retries: int = 3) -> float:
        """Read a parameter (PARAM_REQUEST_READ -> PARAM_VALUE)."""
        value, _ = await read_param(self.link, self.sysid, name, target_component=self.compid,
                                    timeout_s=timeout_s, retries=retries)
        return value

    async def set_param(self, name: str, value: float, *, timeout_s: float = 1.0,
                        retries: int = 3) -> float:
        """Write a parameter, confirmed by PARAM_VALUE; return the confirmed value.

        The type is read from the vehicle first so integer parameters keep their type.
        """
        _, ptype = await read_param(self.link, self.sysid, name, target_component=self.compid,
                                    timeout_s=timeout_s, retries=retries)
        return await write_param(self.link, self.sysid, name, value, param_type=ptype,
                                 target_component=self.compid, timeout_s=timeout_s,
                                 retries=retries)

    # -- missions -------------------------------------------------------------------------
    async def upload_mission(self, items: Sequence[MissionItem], *,
                             mission_type: int = MissionType.MISSION, verify: bool = True,
                             on_wait: readiness.OnWait | None = None) -> mt.UploadReport:
        """Upload items (seq 0 = home placeholder for MISSION) and verify by download.

        A MISSION_COUNT answered NO_SPACE while the vehicle is starting ("Only 0 items are
        supported", or a HEARTBEAT in the start-up) is sent again with backoff for up to
        ``transfer_params.boot_wait_s``; ``on_wait`` hears why. A mission larger than the
        capacity the vehicle names fails at once.
        """
        return await mt.upload(self.link, self.sysid, items, target_component=self.compid,
                               mission_type=mission_type, params=self.transfer_params,
                               verify=verify, ardupilot=self.autopilot == 3,
                               booting=lambda: self.state.booting, on_wait=on_wait)

    async def download_mission(self, *, mission_type: int = MissionType.MISSION
                               ) -> list[MissionItem]:
        """Download the items (seq 0 is home for MISSION)."""
        return await mt.download(self.link, self.sysid, target_component=self.compid,
                                 mission_type=mission_type, params=self.transfer_params)

    async def clear_mission(self, *, mission_type: int = MissionType.MISSION) -> None:
        """MISSION_CLEAR_ALL, confirmed by MISSION_ACK."""
        await mt.clear(self.link, self.sysid, target_component=self.compid,
                       mission_type=mission_type, params=self.transfer_params)

    async def set_current(self, seq: int, *, timeout: float = 3.0) -> None:
        """Make ``seq`` the current mission item.

        MAV_CMD_DO_SET_MISSION_CURRENT; if unsupported or unanswered, MISSION_SET_CURRENT
        confirmed by a MISSION_CURRENT echo with that seq.
        """
        try:
            await self.command_long(MavCmd.DO_SET_MISSION_CURRENT, seq, 0, retries=2,
                                    timeout_s=0.7)
            return
        except CommandTimeout:
            pass
        except CommandError as exc:
            if exc.result != MavResult.UNSUPPORTED:
                raise MissionTransferError(None, "set_current", seq, str(exc)) from exc
        await self._set_current_legacy(seq, timeout)

    async def _set_current_legacy(self, seq: int, timeout: float) -> None:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        msg = message("MISSION_SET_CURRENT", target_system=self.sysid,
                      target_component=self.compid, seq=seq)
        async with self.link.subscribe("MISSION_CURRENT", sysid=self.sysid) as sub:
            while (left := end - loop.time()) > 0:
                await self.link.send(msg)
                until = loop.time() + min(0.5, left)
                while (w := until - loop.time()) > 0:
                    got = await sub.get(timeout=w)
                    if got is not None and int(got.seq) == seq:
                        return
        raise MissionTransferTimeout(None, "set_current", seq,
                                     f"no MISSION_CURRENT with seq {seq} in {timeout} s")


async def connect(url: str, *, sysid: int = 255, compid: int = 190,
                  heartbeat_interval_s: float | None = 1.0, connect_timeout_s: float = 5.0,
                  faults: FaultParams | None = None, fault_rng: int | None = None,
                  clock: Clock = SYSTEM_CLOCK, signing_key: bytes | None = None,
                  signing_link_id: int | None = None) -> MavLink[Vehicle]:
    """Open a link from a connection string and start its tasks; each autopilot is a :class:`Vehicle`.

    :func:`autopilot_bridge.link.open_link` with ``vehicle_factory=Vehicle``; the parameters are its own.
    """
    return await open_link(url, vehicle_factory=Vehicle, sysid=sysid, compid=compid,
                           heartbeat_interval_s=heartbeat_interval_s,
                           connect_timeout_s=connect_timeout_s, faults=faults, fault_rng=fault_rng,
                           clock=clock, signing_key=signing_key, signing_link_id=signing_link_id)
