"""One agent per vehicle: its link, readiness, telemetry, mission upload/verify and resume state.

A :class:`VehicleAgent` connects to one vehicle (``url``, the vehicle of its ``kind`` on that link,
or the one with ``sysid``), publishes its telemetry and link health in the store under its ``name``,
reconnects on loss, and keeps the vehicle's mission: uploads it (journaled through a
:class:`MissionLog`), re-verifies it on every connection, after a reboot (SYSTEM_TIME going back)
and when the vehicle reports another mission size, and restores it if it differs. What the rest of
the daemon does about it is told through :class:`AgentHooks` callbacks.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, Protocol

from gcs.daemon.context import Context
from gcs.daemon.resume import publish_mission, same_items
from gcs.daemon.types import finite_lonlat, wait_reporter
from gcs.journal import MissionRow
from gcs.store import VehicleStatus

__all__ = ["REBOOT_BACK_MS", "TRANSFER_TRIES", "AgentHooks", "MissionLog", "VehicleAgent"]

logger = logging.getLogger(__name__)

#: A vehicle's boot time going back by more than this is a reboot.
REBOOT_BACK_MS = 2000
#: Mission transfers retried this many times (a DENIED or timed-out transfer, e.g. another GCS busy).
TRANSFER_TRIES = 3


class MissionLog(Protocol):
    """Where an agent journals its mission uploads (:class:`gcs.daemon.resume.RunJournal`)."""

    async def record_pending(self, name: str, items: Sequence[Any], *, vehicle_type: int | None,
                             survey: dict | None) -> None: ...

    async def record_mission(self, name: str, items: Sequence[Any], *, vehicle_type: int | None,
                             survey: dict | None) -> None: ...


@dataclasses.dataclass
class AgentHooks:
    """What an agent tells the rest of the daemon (each optional)."""

    #: Every telemetry publication of the vehicle (the survey follows the copter's flight here).
    status: Callable[[VehicleStatus], None] | None = None
    #: Every CAMERA_FEEDBACK (the imagery geotags by img_idx); one that raises is ignored with a warning.
    camera_feedback: Callable[[Any], None] | None = None
    #: The vehicle's mission was restored on it (not after a reboot): ``mission_restored(why)``.
    mission_restored: Callable[[str], None] | None = None
    #: The upload under way at a crash had completed: ``mission_adopted(items)`` is the uploaded mission.
    mission_adopted: Callable[[tuple[Any, ...]], None] | None = None
    #: After a reboot and its mission's re-verification: ``await rebooted(vehicle)``.
    rebooted: Callable[[Any], Awaitable[None]] | None = None


class VehicleAgent:
    """One vehicle of the daemon.

    Parameters
    ----------
    ctx : Context
    name : str
        Its name in the store (``/status`` ``vehicles``) and the notes, e.g. "copter", "rover".
    url : str or None
        Its link (None: not connected; :meth:`run` is not started).
    kind : str, optional
        The HEARTBEAT kind to pick on the link ("copter", "rover"; default ``name``).
    sysid : int, optional
        Pick the vehicle with this system id (several of one kind on a link).
    mission : str, optional
        The name of the mission it flies (journal, store, exports), e.g. "survey".
    mission_log : MissionLog, optional
        Journals its uploads (None: not journaled).
    wait_fields : (str, str)
        The pipeline fields an upload's waits are published in (status, reason).
    hooks : AgentHooks, optional
    """

    def __init__(self, ctx: Context, name: str, url: str | None, *, kind: str | None = None,
                 sysid: int | None = None, mission: str | None = None, mission_log: MissionLog | None = None,
                 wait_fields: tuple[str, str] = ("last_error", "last_error"), hooks: AgentHooks | None = None):
        self.ctx = ctx
        self.name = name
        self.url = url
        self.kind = kind or name
        self.sysid = sysid
        self.mission = mission or name
        self.mission_log = mission_log
        self.wait_fields = wait_fields
        self.hooks = hooks or AgentHooks()
        #: Set while the vehicle is connected (:attr:`vehicle`).
        self.ready = asyncio.Event()
        self._vehicle: Any = None
        self._lock = asyncio.Lock()  # one mission transfer at a time
        self._row: MissionRow | None = None  # its mission as last uploaded (and verified)
        self._pending: MissionRow | None = None  # an upload under way (journaled before the transfer)
        self._resume_seq: Any = None  # the mission item it was at when the journal was last written
        self._boot_ms: int | None = None
        self._verify_at = -1e9

    # -- what the other parts read ---------------------------------------------------------------
    @property
    def vehicle(self) -> Any:
        """The connected vehicle (an ``autopilot_bridge`` vehicle), or None."""
        return self._vehicle

    def status(self) -> VehicleStatus | None:
        """The vehicle's last published status."""
        return self.ctx.store.snapshot.vehicles.get(self.name)

    def position(self) -> tuple[float, float] | None:
        """(lon, lat) of its last published status, None without a GPS fix."""
        return finite_lonlat(self.status())

    async def wait_vehicle(self) -> Any:
        """The vehicle once connected (None if the daemon stops first)."""
        stop = asyncio.ensure_future(self.ctx.stop.wait())
        ready = asyncio.ensure_future(self.ready.wait())
        await asyncio.wait({stop, ready}, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        ready.cancel()
        return self._vehicle

    async def wait_position(self, timeout_s: float = 10.0) -> VehicleStatus | None:
        """Its status once it has a position (or, after ``timeout_s``, whatever it has)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end and not self.ctx.stopping:
            st = self.status()
            if finite_lonlat(st) is not None:
                return st
            await self.ctx.sleep(0.1)
        return self.status()

    def restore(self, row: MissionRow | None, pending: MissionRow | None, resume_seq: Any = None) -> None:
        """Its mission as the journal holds it (on resume, before :meth:`run`)."""
        self._row, self._pending, self._resume_seq = row, pending, resume_seq

    # -- the link --------------------------------------------------------------------------------
    async def run(self) -> None:
        """Connect, publish telemetry and link health, reconnect; until the daemon stops."""
        from autopilot_bridge import BridgeError, LinkPoolConflict
        from autopilot_bridge.signing import SigningKeyError, load_key_file

        s, name, url = self.ctx.settings, self.name, self.url
        while not self.ctx.stopping:
            try:
                key = await asyncio.to_thread(load_key_file, s.signing_key_file) if s.signing_key_file else None
                # shared with the other vehicles on this link; released (not closed) at the block's end
                async with self.ctx.link_pool.acquire(url, sysid=s.gcs_sysid, compid=s.gcs_compid,
                                                      connect_timeout_s=s.connect_timeout_s,
                                                      signing_key=key) as link:
                    vehicle = await self._wait_vehicle_on(link)
                    self._vehicle = vehicle
                    self.ready.set()
                    self.ctx.store.note(f"{name} connected: sysid {vehicle.sysid} on {url}")
                    with contextlib.suppress(BridgeError, TimeoutError):
                        await vehicle.request_telemetry(4.0)
                    feedback = None
                    watch = asyncio.create_task(self._watch(vehicle))  # verify mission, reboots
                    if self.hooks.camera_feedback is not None:
                        feedback = asyncio.create_task(self._camera_feedback(vehicle))
                    try:
                        await self._publish_telemetry(vehicle, link)
                    finally:
                        watch.cancel()
                        if feedback is not None:
                            feedback.cancel()
                            with contextlib.suppress(asyncio.CancelledError, Exception):
                                await feedback
            except LinkPoolConflict as exc:  # a configuration error: retrying cannot mend it
                self.ctx.error(f"{name}: {exc}")
                self.ctx.store.set_vehicle(VehicleStatus(name=name, kind=self.kind, url=url, connected=False,
                                                         error=f"{type(exc).__name__}: {exc}"))
                return
            except (BridgeError, OSError, TimeoutError, SigningKeyError) as exc:
                self.ctx.store.set_vehicle(VehicleStatus(name=name, kind=self.kind, url=url, connected=False,
                                                         error=f"{type(exc).__name__}: {exc}"))
            finally:
                self._vehicle = None
                self.ready.clear()
            if await self.ctx.sleep(s.retry_delay_s):
                return

    async def _camera_feedback(self, vehicle) -> None:
        async for msg in vehicle.messages("CAMERA_FEEDBACK"):
            try:
                self.hooks.camera_feedback(msg)
            except Exception as exc:  # noqa: BLE001 - a bad event must not end the stream
                logger.warning("CAMERA_FEEDBACK ignored: %s", exc)

    async def _wait_vehicle_on(self, link):
        from autopilot_bridge import LinkTimeout

        loop = asyncio.get_running_loop()
        timeout = self.ctx.settings.connect_timeout_s
        deadline = loop.time() + timeout
        while True:
            for v in list(getattr(link, "vehicles", {}).values()):
                if v.kind == self.kind and (self.sysid is None or v.sysid == self.sysid):
                    return v
            left = deadline - loop.time()
            if left <= 0:
                dropped = link.dropped_frames_note(every_s=0.0) if hasattr(link, "dropped_frames_note") else None
                raise LinkTimeout(f"no {self.kind} HEARTBEAT on {link.name} in {timeout:.0f} s"
                                  + (f"; {dropped}" if dropped else ""))
            with contextlib.suppress(Exception):
                await link.wait_vehicle(timeout=min(left, 0.5))
            await asyncio.sleep(0.05)

    async def _publish_telemetry(self, vehicle, link) -> None:
        from autopilot_bridge import LinkClosed

        lost_at: float | None = None
        verify: asyncio.Task | None = None
        try:
            while not self.ctx.stopping:
                if getattr(link, "closed", False):
                    raise LinkClosed(f"{self.url} closed")
                status = VehicleStatus.from_state(self.name, vehicle.state, url=self.url)
                self.ctx.store.set_vehicle(status)
                lost_at, regained = self._link_health(status, lost_at)
                if regained:  # the transport reconnects by itself: resynchronise as on a new connection
                    verify = asyncio.create_task(self.verify_mission(vehicle, "link regained"))
                if dropped := link.dropped_frames_note(every_s=60.0):
                    self.ctx.store.note(f"{self.name} link {self.url}: {dropped}")
                if self.hooks.status is not None:
                    self.hooks.status(status)
                await self.ctx.sleep(self.ctx.settings.telemetry_interval_s)
        finally:
            if verify is not None:
                verify.cancel()

    def _link_health(self, status: VehicleStatus, lost_at: float | None) -> tuple[float | None, bool]:
        """Tell the operator when the HEARTBEATs stop and when they come back.

        Returns the monotonic time the link was lost (None while it is up) and whether it came back now.
        """
        age = status.last_heartbeat_age_s
        if not status.connected:
            if lost_at is None and age is not None:  # None: no HEARTBEAT yet on this connection
                self.ctx.error(f"{self.name} link lost: no HEARTBEAT for {age:.0f} s")
                return time.monotonic() - age, False
            return lost_at, False
        if lost_at is not None:
            self.ctx.store.note(f"{self.name} link regained after {time.monotonic() - lost_at:.0f} s without "
                                f"HEARTBEAT: re-verifying its mission")
            return None, True
        return None, False

    # -- per connection --------------------------------------------------------------------------
    async def _watch(self, vehicle: Any) -> None:
        """On a (re)connection verify the mission; then tell reboots (SYSTEM_TIME.time_boot_ms going back)."""
        try:
            await self.verify_mission(vehicle, "connected")
            async for msg in vehicle.messages("SYSTEM_TIME"):
                boot = int(msg.time_boot_ms)
                last = self._boot_ms
                self._boot_ms = boot
                if last is not None and boot < last - REBOOT_BACK_MS:
                    await self._rebooted(vehicle, last, boot)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the link task goes on; the operator is told
            logger.exception("%s watch failed", self.name)
            self.ctx.error(f"{self.name} watch: {type(exc).__name__}: {exc}")

    async def _rebooted(self, vehicle: Any, last_ms: int, boot_ms: int) -> None:
        self.ctx.fault_counts["reboots"] += 1
        self.ctx.error(f"{self.name} rebooted (boot time {last_ms / 1000:.1f} s -> {boot_ms / 1000:.1f} s): "
                       f"re-verifying its mission")
        await self.verify_mission(vehicle, "after a reboot")
        if self.hooks.rebooted is not None:
            await self.hooks.rebooted(vehicle)

    # -- its mission -----------------------------------------------------------------------------
    async def upload_mission(self, vehicle: Any, items: Sequence[Any], *, vehicle_type: int,
                             survey: dict | None = None) -> None:
        """Upload (verified by the bridge) and journal ``items``; skipped when the vehicle holds them already."""
        from autopilot_bridge import BridgeError

        name, log = self.mission, self.mission_log
        async with self._lock:
            row = self._row
            if row is not None and row.uploaded and same_items(items, row.items):
                with contextlib.suppress(BridgeError, TimeoutError):
                    if same_items(await vehicle.download_mission(), items):
                        self.ctx.store.note(f"{name}: the {self.name} holds this mission already (verified), "
                                            f"not uploaded again")
                        return
            # journaled before the transfer: a crash mid-upload leaves the vehicle holding the old
            # mission, the new one or a part of it, and the restart tells which (verify_mission)
            self._pending = MissionRow(name, tuple(items), vehicle_type, survey, False)
            if log is not None:
                await log.record_pending(name, items, vehicle_type=vehicle_type, survey=survey)
            await self._transfer(lambda: vehicle.upload_mission(list(items), on_wait=self._upload_waits()))
            self._row = MissionRow(name, tuple(items), vehicle_type, survey, True)
            self._pending = None
        if log is not None:
            await log.record_mission(name, items, vehicle_type=vehicle_type, survey=survey)

    def _upload_waits(self):
        """``on_wait`` of an upload: a MISSION_COUNT answered NO_SPACE while the vehicle starts
        ("Only 0 items are supported": ArduPilot's mission storage is initialised part-way
        through its start-up) is sent again by the bridge; say so in the notes and the status."""
        status, reason = self.wait_fields
        return wait_reporter(self.ctx.store, self.name, status, reason)("the mission upload")

    async def _transfer(self, fn: Any) -> Any:
        """Run a mission transfer, retried on a refusal (DENIED while another GCS transfers) or a timeout."""
        from autopilot_bridge import BridgeError

        for attempt in range(TRANSFER_TRIES):
            try:
                return await fn()
            except (BridgeError, TimeoutError) as exc:
                if attempt == TRANSFER_TRIES - 1:
                    raise
                self.ctx.store.note(f"{self.name} mission transfer failed ({type(exc).__name__}: {exc}); retrying")
                await self.ctx.sleep(max(1.0, self.ctx.settings.retry_delay_s))

    async def verify_mission(self, vehicle: Any, why: str) -> None:
        """Download the vehicle's mission and compare with the journal's; upload it again if different."""
        from autopilot_bridge import BridgeError

        name, note, counts = self.name, self.ctx.store.note, self.ctx.fault_counts
        if (self._row is None or not self._row.uploaded) and self._pending is None:
            return
        self._verify_at = time.monotonic()
        try:
            async with self._lock:
                row, pending = self._row, self._pending  # an upload may have ended while we waited
                got = await self._transfer(vehicle.download_mission)
                if row is not None and row.uploaded and same_items(got, row.items):
                    counts["missions_verified"] += 1
                    note(f"{name} mission verified ({why}): {len(row.items) - 1} items as uploaded")
                    return
                if pending is not None and same_items(got, pending.items):
                    await self._adopt_pending(pending)
                    counts["missions_verified"] += 1
                    note(f"{name} mission verified ({why}): {len(pending.items) - 1} items, the upload "
                         f"under way at the stop had completed")
                    return
                if row is None or not row.uploaded:
                    note(f"{name} holds neither its old mission nor all of the one being uploaded at "
                         f"the stop ({len(got) - 1} items); it is uploaded when planned again")
                    return
                cut = ", an upload was under way at the stop" if pending is not None else ""
                note(f"{name} mission differs from the one uploaded ({why}{cut}: {len(got) - 1} items "
                     f"on the vehicle, {len(row.items) - 1} uploaded); uploading it again")
                await self._transfer(lambda: vehicle.upload_mission(list(row.items)))
                st = self.status()
                seq = st.mission_seq if st is not None and st.mission_seq else self._resume_seq
                if not (seq and 1 <= int(seq) < len(row.items)):
                    seq = None
                else:
                    with contextlib.suppress(BridgeError, TimeoutError):
                        await vehicle.set_current(int(seq))
            counts["missions_restored"] += 1
            note(f"{name} mission restored and verified ({len(row.items) - 1} items, resuming at item {seq or 1})")
            if why != "after a reboot" and self.hooks.mission_restored is not None:  # (rebooted: its own hook)
                self.hooks.mission_restored(why)
        except (BridgeError, TimeoutError) as exc:
            self.ctx.error(f"{name} mission could not be verified ({why}): {type(exc).__name__}: {exc}")

    async def _adopt_pending(self, row: MissionRow) -> None:
        """The vehicle holds the mission whose upload a crash cut short of its journal row: it is the uploaded one."""
        up = dataclasses.replace(row, uploaded=True)
        self._row, self._pending = up, None
        publish_mission(self.ctx, up)
        if self.hooks.mission_adopted is not None:
            self.hooks.mission_adopted(up.items)
        if self.mission_log is not None:
            await self.mission_log.record_mission(row.name, row.items, vehicle_type=row.vehicle_type,
                                                  survey=row.survey)

    def check_mission_count(self, st: Any) -> None:
        """The vehicle reporting another mission size than ours (MISSION_CURRENT.total) in store
        state ``st``: verify it."""
        row, v, vehicle = self._row, st.vehicles.get(self.name), self._vehicle
        if row is None or not row.uploaded or v is None or vehicle is None or v.mission_total is None:
            return
        if v.mission_total == len(row.items) - 1 or self._lock.locked():  # total excludes home
            return
        if time.monotonic() - self._verify_at < 5.0:
            return
        self._verify_at = time.monotonic()
        self.ctx.store.note(f"{self.name} reports {v.mission_total} mission items, {len(row.items) - 1} were "
                            f"uploaded: checking")
        asyncio.ensure_future(self.verify_mission(vehicle, "mission count changed"))
