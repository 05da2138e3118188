"""Persistence and resume: the journal (``OUT/state.sqlite``) written as things happen, the state
read back after a crash, and missions re-verified on the vehicles (on every connection, after a
reboot, and when the vehicle's mission count changes under us, e.g. a second GCS uploading).

Writes go through :func:`asyncio.to_thread` (a commit with ``synchronous=FULL`` is an fsync).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import time
from collections.abc import Sequence
from typing import Any

from gcs.journal import DuplicateFrame, Journal, JournalError, MissionRow

logger = logging.getLogger(__name__)

#: Pipeline fields kept in the journal's phase table.
PHASE_KEYS = ("survey_status", "route_status", "route_reason", "route_length_m", "replans", "camera_feedback",
              "road_km")
#: Survey phases after which a resumed daemon does not plan and upload a new survey.
SURVEY_UNDER_WAY = ("flying", "done", "complete", "uploaded")
#: The mission each vehicle role flies.
MISSION_OF = {"copter": "survey", "rover": "rover_route"}
#: A vehicle's boot time going back by more than this is a reboot.
REBOOT_BACK_MS = 2000
#: Mission transfers retried this many times (a DENIED or timed-out transfer, e.g. another GCS busy).
TRANSFER_TRIES = 3


def new_notes(old: Sequence[str], new: Sequence[str]) -> list[str]:
    """Notes in ``new`` after the longest overlap of ``old``'s end with ``new``'s start.

    >>> new_notes(("a", "b"), ("a", "b", "c"))
    ['c']
    >>> new_notes(("a", "b", "c"), ("b", "c", "d", "e"))
    ['d', 'e']
    """
    old, new = tuple(old), tuple(new)
    for k in range(min(len(old), len(new)), 0, -1):
        if old[len(old) - k:] == new[:k]:
            return list(new[k:])
    return list(new)


def same_items(held: Sequence[Any], ours: Sequence[Any]) -> bool:
    """Does the vehicle hold our mission? Item 0 (home) is not compared; an item matches exactly
    or as ArduPilot stores it (DO commands without a location come back in frame 0, params as float32)."""
    from autopilot_bridge.mission_transfer import ardupilot_item_matches
    from autopilot_bridge.types import items_equal

    return len(held) == len(ours) and all(items_equal(h, o) or ardupilot_item_matches(o, h)
                                          for h, o in zip(held[1:], ours[1:]))


class ResumeTasks:
    """Mixin of :class:`gcs.daemon.core.Daemon`: the journal, resume, and mission re-verification."""

    journal: Journal | None = None

    # -- open / resume ---------------------------------------------------------------------------
    def _open_journal(self) -> None:
        """Open ``OUT/state.sqlite`` (raises :class:`JournalError` with the reason, e.g. a read-only folder)."""
        self.journal = Journal.open(self.settings.out_dir / "state.sqlite")
        self._journal_missions: dict[str, MissionRow] = {}
        #: Uploads under way when the journal was last written (a crash mid-transfer), by mission name.
        self._journal_pending: dict[str, MissionRow] = {}
        self._resume_phase: dict[str, Any] = {}
        self._mission_locks = {"copter": asyncio.Lock(), "rover": asyncio.Lock()}
        self._boot_ms: dict[str, int] = {}
        self._journaled_notes: tuple[str, ...] = ()
        self._verify_at: dict[str, float] = {}
        #: Counters for the bench: missions restored on a vehicle, reboots seen, frames restored.
        self.fault_counts = {"missions_restored": 0, "missions_verified": 0, "reboots": 0, "frames_restored": 0}

    async def _resume(self) -> bool:
        """Read the journal back into the store, the pipeline and the route; True if there was a run to resume."""
        j = self.journal
        assert j is not None
        phase, missions, pending, rows, notes = await asyncio.to_thread(
            lambda: (j.phase(), j.missions(), j.pending_missions(), j.frames(), j.notes()))
        self._journal_missions = dict(missions)
        self._journal_pending = dict(pending)
        self._resume_phase = phase
        if not (phase or missions or rows):
            return False
        if notes:
            self.store.update(notes=tuple(notes))
            self._journaled_notes = self.store.snapshot.notes
        restored, lost = [], []
        s = self.settings
        if rows and s.images_dir is not None and hasattr(self.stages, "restore_frames"):
            restored, lost = await asyncio.to_thread(self.stages.restore_frames, rows, s.images_dir)
        self._restore_counts(rows, phase, set(restored))
        for row in missions.values():
            self._publish_mission(row)
        rover = missions.get("rover_route")
        if rover is not None and rover.uploaded:
            self._uploaded_route = rover.items
        self._last_route_status = phase.get("last_route_status")
        if restored:
            self._unwritten += len(restored)
            self._outputs_due.set()
        await asyncio.to_thread(self._images_pending)  # restored frames wait for the outputs: not settled yet
        self.fault_counts["frames_restored"] = len(restored)
        self.store.note(f"resumed from {j.path}: {len(restored)} frames re-placed without registration, "
                        f"{len(rows) - len(restored) - len(lost)} rejected/skipped kept, survey "
                        f"{phase.get('survey_status', 'idle')}, route {phase.get('route_status', 'idle')}, "
                        f"missions {', '.join(sorted(missions)) or 'none'}")
        for what in lost:
            self._error(f"resume: frame not restored: {what}")
        return True

    def _restore_counts(self, rows: Sequence[Any], phase: dict[str, Any], restored: set[str]) -> None:
        rejected: dict[str, int] = {}
        reg = geo = skipped = 0
        for r in rows:
            if r.status == "rejected":
                key = (r.reason or "rejected")[:80]
                rejected[key] = rejected.get(key, 0) + 1
            elif r.status == "skipped_redundant":  # counted apart, never as placed (as _count_frame does)
                skipped += 1
            elif r.name in restored or r.placement is None:
                reg += r.status == "registered"
                geo += r.status != "registered"
        fields = {k: phase[k] for k in PHASE_KEYS if k in phase}
        self.store.update_pipeline(images_ingested=reg + geo, frames_registered=reg, frames_geotag=geo,
                                   skipped_redundant=skipped, images_rejected=rejected, **fields)

    def _publish_mission(self, row: MissionRow) -> None:
        from autopilot_bridge.missionfile import MissionFile

        kw = {"cruise_speed_m_s": self.settings.survey_speed_m_s} if row.name == "survey" else {}
        mf = MissionFile.from_items(row.items, vehicle_type=row.vehicle_type or 0, **kw)
        self.store.set_mission(row.name, mf, survey=row.survey, vehicle_type=row.vehicle_type)

    def _survey_resumes(self) -> bool:
        """Whether the resumed run's survey is under way (no new plan/upload, only re-verification)."""
        return self._resume_phase.get("survey_status") in SURVEY_UNDER_WAY and "survey" in self._journal_missions

    # -- writing ---------------------------------------------------------------------------------
    async def _journal_task(self) -> None:
        """Record phase changes, vehicle progress and notes as the store publishes them."""
        j = self.journal
        assert j is not None
        last_notes = self._journaled_notes  # notes since (daemon starting, resumed from ...) are new
        last: dict[str, Any] = {}
        async for st in self.store.subscribe():
            p = st.pipeline
            phase = {k: getattr(p, k) for k in PHASE_KEYS}
            phase["last_route_status"] = self._last_route_status
            for role, v in st.vehicles.items():
                if v.mission_seq is not None:
                    phase[f"{role}_mission_seq"] = v.mission_seq
            changed = {k: v for k, v in phase.items() if last.get(k) != v}
            notes = new_notes(last_notes, st.notes)
            last_notes, last = st.notes, phase
            if changed or notes:
                try:
                    await asyncio.to_thread(self._write_phase, changed, notes)
                except JournalError as exc:
                    logger.error("journal: %s", exc)
            self._check_mission_count(st)

    def _write_phase(self, changed: dict[str, Any], notes: list[str]) -> None:
        j = self.journal
        assert j is not None
        if changed:
            j.record_phase(**changed)
        for n in notes:
            j.record_note(n)

    async def _journal_frame(self, outcome: Any) -> None:
        """Record one processed image (called by the imagery task for every outcome)."""
        if self.journal is None:
            return
        rec = outcome.record or {}
        try:
            await asyncio.to_thread(self.journal.record_frame, outcome.name, outcome.status, outcome.reason,
                                    placement=rec.get("placement"), links=rec.get("links"))
        except DuplicateFrame:
            self._error(f"image {outcome.name} processed twice (already in the journal)")
        except JournalError as exc:
            self._error(f"journal: {exc}")

    async def _journal_placements(self) -> None:
        """Record every frame's current placement (after the outputs' global adjustment)."""
        if self.journal is None or not hasattr(self.stages, "placements"):
            return
        try:
            rows = await asyncio.to_thread(self.stages.placements)
            await asyncio.to_thread(self.journal.update_placements, rows)
        except JournalError as exc:
            self._error(f"journal: {exc}")

    def _close_journal(self) -> None:
        if self.journal is not None:
            with contextlib.suppress(Exception):
                p = self.store.snapshot.pipeline
                self._write_phase({k: getattr(p, k) for k in PHASE_KEYS if getattr(p, k) is not None}, [])
            self.journal.close()

    # -- missions --------------------------------------------------------------------------------
    async def _upload_mission(self, role: str, vehicle: Any, items: Sequence[Any], *, vehicle_type: int,
                              survey: dict | None = None) -> None:
        """Upload (verified by the bridge) and journal ``items``; skipped when the vehicle holds them already."""
        from autopilot_bridge import BridgeError

        name = MISSION_OF[role]
        async with self._mission_locks[role]:
            row = self._journal_missions.get(name)
            if row is not None and row.uploaded and same_items(items, row.items):
                with contextlib.suppress(BridgeError, TimeoutError):
                    if same_items(await vehicle.download_mission(), items):
                        self.store.note(f"{name}: the {role} holds this mission already (verified), not uploaded again")
                        return
            # journaled before the transfer: a crash mid-upload leaves the vehicle holding the old
            # mission, the new one or a part of it, and the restart tells which (_verify_mission)
            pending = MissionRow(name, tuple(items), vehicle_type, survey, False)
            self._journal_pending[name] = pending
            if self.journal is not None:
                await asyncio.to_thread(self.journal.record_pending, name, items, vehicle_type=vehicle_type,
                                        survey=survey)
            await self._transfer(role, lambda: vehicle.upload_mission(list(items),
                                                                      on_wait=self._upload_waits(role)))
            self._journal_missions[name] = MissionRow(name, tuple(items), vehicle_type, survey, True)
            self._journal_pending.pop(name, None)
        if self.journal is not None:
            await asyncio.to_thread(self.journal.record_mission, name, items, vehicle_type=vehicle_type,
                                    survey=survey, uploaded=True)

    def _upload_waits(self, role: str):
        """``on_wait`` of an upload: a MISSION_COUNT answered NO_SPACE while the vehicle starts
        ("Only 0 items are supported": ArduPilot's mission storage is initialised part-way
        through its start-up) is sent again by the bridge; say so in the notes and the status."""
        from gcs.daemon.types import wait_reporter

        status, reason = ("survey_status", "last_error") if role == "copter" else ("route_status", "route_reason")
        return wait_reporter(self.store, role, status, reason)("the mission upload")

    async def _transfer(self, role: str, fn: Any) -> Any:
        """Run a mission transfer, retried on a refusal (DENIED while another GCS transfers) or a timeout."""
        from autopilot_bridge import BridgeError

        for attempt in range(TRANSFER_TRIES):
            try:
                return await fn()
            except (BridgeError, TimeoutError) as exc:
                if attempt == TRANSFER_TRIES - 1:
                    raise
                self.store.note(f"{role} mission transfer failed ({type(exc).__name__}: {exc}); retrying")
                await self._sleep(max(1.0, self.settings.retry_delay_s))

    async def _verify_mission(self, role: str, vehicle: Any, why: str) -> None:
        """Download the vehicle's mission and compare with the journal's; upload it again if different."""
        from autopilot_bridge import BridgeError

        name = MISSION_OF[role]
        row = self._journal_missions.get(name)
        if (row is None or not row.uploaded) and name not in self._journal_pending:
            return
        self._verify_at[role] = time.monotonic()
        try:
            async with self._mission_locks[role]:
                # an upload may have ended while we waited
                row, pending = self._journal_missions.get(name), self._journal_pending.get(name)
                got = await self._transfer(role, vehicle.download_mission)
                if row is not None and row.uploaded and same_items(got, row.items):
                    self.fault_counts["missions_verified"] += 1
                    self.store.note(f"{role} mission verified ({why}): {len(row.items) - 1} items as uploaded")
                    return
                if pending is not None and same_items(got, pending.items):
                    await self._adopt_pending(role, pending)
                    self.fault_counts["missions_verified"] += 1
                    self.store.note(f"{role} mission verified ({why}): {len(pending.items) - 1} items, the upload "
                                    f"under way at the stop had completed")
                    return
                if row is None or not row.uploaded:
                    self.store.note(f"{role} holds neither its old mission nor all of the one being uploaded at "
                                    f"the stop ({len(got) - 1} items); it is uploaded when planned again")
                    return
                cut = ", an upload was under way at the stop" if pending is not None else ""
                self.store.note(f"{role} mission differs from the one uploaded ({why}{cut}: {len(got) - 1} items "
                                f"on the vehicle, {len(row.items) - 1} uploaded); uploading it again")
                await self._transfer(role, lambda: vehicle.upload_mission(list(row.items)))
                seq = self._resume_phase.get(f"{role}_mission_seq")
                st = self._vehicle_status(role)
                seq = st.mission_seq if st is not None and st.mission_seq else seq
                if not (seq and 1 <= int(seq) < len(row.items)):
                    seq = None
                else:
                    with contextlib.suppress(BridgeError, TimeoutError):
                        await vehicle.set_current(int(seq))
            self.fault_counts["missions_restored"] += 1
            self.store.note(f"{role} mission restored and verified ({len(row.items) - 1} items, resuming at "
                            f"item {seq or 1})")
            if role == "rover" and why != "after a reboot":  # (_rebooted starts it itself)
                # it may have finished the other mission: AUTO stays stopped on a new one
                self._drive_again("its route was restored")
        except (BridgeError, TimeoutError) as exc:
            self._error(f"{role} mission could not be verified ({why}): {type(exc).__name__}: {exc}")

    async def _adopt_pending(self, role: str, row: MissionRow) -> None:
        """The vehicle holds the mission whose upload a crash cut short of its journal row: it is the uploaded one."""
        up = dataclasses.replace(row, uploaded=True)
        self._journal_missions[row.name] = up
        self._journal_pending.pop(row.name, None)
        self._publish_mission(up)
        if role == "rover":
            self._uploaded_route = up.items
        if self.journal is not None:
            await asyncio.to_thread(self.journal.record_mission, row.name, row.items, vehicle_type=row.vehicle_type,
                                    survey=row.survey, uploaded=True)

    def _check_mission_count(self, st: Any) -> None:
        """A vehicle reporting another mission size than ours (MISSION_CURRENT.total): verify it."""
        for role, name in MISSION_OF.items():
            row = self._journal_missions.get(name)
            v = st.vehicles.get(role)
            vehicle = self._vehicles.get(role)
            if row is None or not row.uploaded or v is None or vehicle is None or v.mission_total is None:
                continue
            if v.mission_total == len(row.items) - 1 or self._mission_locks[role].locked():  # total excludes home
                continue
            if time.monotonic() - self._verify_at.get(role, -1e9) < 5.0:
                continue
            self._verify_at[role] = time.monotonic()
            self.store.note(f"{role} reports {v.mission_total} mission items, {len(row.items) - 1} were "
                            f"uploaded: checking")
            asyncio.ensure_future(self._verify_mission(role, vehicle, "mission count changed"))

    # -- per connection --------------------------------------------------------------------------
    async def _watch_vehicle(self, role: str, vehicle: Any) -> None:
        """On a (re)connection verify the mission; then tell reboots (SYSTEM_TIME.time_boot_ms going back)."""
        try:
            await self._verify_mission(role, vehicle, "connected")
            async for msg in vehicle.messages("SYSTEM_TIME"):
                boot = int(msg.time_boot_ms)
                last = self._boot_ms.get(role)
                self._boot_ms[role] = boot
                if last is not None and boot < last - REBOOT_BACK_MS:
                    await self._rebooted(role, vehicle, last, boot)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the link task goes on; the operator is told
            logger.exception("%s watch failed", role)
            self._error(f"{role} watch: {type(exc).__name__}: {exc}")

    async def _rebooted(self, role: str, vehicle: Any, last_ms: int, boot_ms: int) -> None:
        self.fault_counts["reboots"] += 1
        self._error(f"{role} rebooted (boot time {last_ms / 1000:.1f} s -> {boot_ms / 1000:.1f} s): "
                    f"re-verifying its mission")
        await self._verify_mission(role, vehicle, "after a reboot")
        p = self.store.snapshot.pipeline
        # sent a route and not there yet (route_status may be "planning" this very moment)
        driving = self._uploaded_route is not None and p.route_status != "arrived"
        if role == "rover" and driving and self.settings.drive_rover:
            self.store.note("rover: driving the route again after its reboot")
            if await self._start_rover(vehicle, self._uploaded_route):
                self.store.update_pipeline(route_status="driving")
