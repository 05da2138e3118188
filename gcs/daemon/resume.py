"""The run journal: ``OUT/state.sqlite`` written as things happen and read back after a crash.

:class:`RunJournal` is the daemon's one writer of the journal (:class:`gcs.journal.Journal`):
phase changes and notes as the store publishes them, every processed frame, the frames'
placements, and the missions the vehicle agents upload. It reads the journal back on resume
(:meth:`RunJournal.read`); the composition root hands each part its share of what was read.

Writes go through :func:`asyncio.to_thread` (a commit with ``synchronous=FULL`` is an fsync).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
from collections.abc import Callable, Sequence
from typing import Any

from gcs.daemon.context import Context
from gcs.journal import DuplicateFrame, Journal, JournalError, MissionRow

__all__ = ["PHASE_KEYS", "SURVEY_UNDER_WAY", "Resumed", "RunJournal", "new_notes", "publish_mission", "same_items"]

logger = logging.getLogger(__name__)

#: Pipeline fields kept in the journal's phase table.
PHASE_KEYS = ("survey_status", "route_status", "route_reason", "route_length_m", "replans", "camera_feedback",
              "road_km")
#: Survey phases after which a resumed daemon does not plan and upload a new survey.
SURVEY_UNDER_WAY = ("flying", "done", "complete", "uploaded")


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


def publish_mission(ctx: Context, row: MissionRow) -> None:
    """Publish a journaled mission in the store (``/mission/<name>.*``)."""
    from autopilot_bridge.missionfile import MissionFile

    kw = {"cruise_speed_m_s": ctx.settings.survey_speed_m_s} if row.name == "survey" else {}
    mf = MissionFile.from_items(row.items, vehicle_type=row.vehicle_type or 0, **kw)
    ctx.store.set_mission(row.name, mf, survey=row.survey, vehicle_type=row.vehicle_type)


@dataclasses.dataclass(frozen=True)
class Resumed:
    """What the journal held at start-up (empty on a first run)."""

    phase: dict[str, Any]
    missions: dict[str, MissionRow]
    #: Uploads under way when the journal was last written (a crash mid-transfer), by mission name.
    pending: dict[str, MissionRow]
    frames: list[Any]  # gcs.journal.FrameRow, in processing order

    @property
    def any(self) -> bool:
        """Whether there was a run to resume."""
        return bool(self.phase or self.missions or self.frames)


class RunJournal:
    """The journal's writer and reader for one daemon run.

    Parameters
    ----------
    ctx : Context
    extra_phase : callable, optional
        ``extra_phase() -> dict`` of phase values kept besides :data:`PHASE_KEYS` (the router's
        last route status), read on every store update.
    on_state : sequence of callables, optional
        Called with every store state the journal task sees, after it is written (the vehicle
        agents check their mission size there).
    """

    def __init__(self, ctx: Context, *, extra_phase: Callable[[], dict[str, Any]] = dict,
                 on_state: Sequence[Callable[[Any], None]] = ()):
        self.ctx = ctx
        self.extra_phase = extra_phase
        self.on_state = list(on_state)
        self.journal: Journal | None = None
        self._journaled_notes: tuple[str, ...] = ()

    # -- open / resume ---------------------------------------------------------------------------
    def open(self) -> None:
        """Open ``OUT/state.sqlite`` (raises :class:`JournalError` with the reason, e.g. a read-only folder)."""
        self.journal = Journal.open(self.ctx.settings.out_dir / "state.sqlite")

    async def read(self) -> Resumed:
        """Read the journal back; when there was a run, its notes go back into the store."""
        j = self.journal
        assert j is not None
        phase, missions, pending, rows, notes = await asyncio.to_thread(
            lambda: (j.phase(), j.missions(), j.pending_missions(), j.frames(), j.notes()))
        res = Resumed(phase, dict(missions), dict(pending), rows)
        if res.any and notes:
            self.ctx.store.update(notes=tuple(notes))
            self._journaled_notes = self.ctx.store.snapshot.notes
        return res

    def restore_counts(self, rows: Sequence[Any], phase: dict[str, Any], restored: set[str]) -> None:
        """The pipeline's counters and phase fields as the journal left them."""
        rejected: dict[str, int] = {}
        reg = geo = skipped = 0
        for r in rows:
            if r.status == "rejected":
                key = (r.reason or "rejected")[:80]
                rejected[key] = rejected.get(key, 0) + 1
            elif r.status == "skipped_redundant":  # counted apart, never as placed (as the imagery counts)
                skipped += 1
            elif r.name in restored or r.placement is None:
                reg += r.status == "registered"
                geo += r.status != "registered"
        fields = {k: phase[k] for k in PHASE_KEYS if k in phase}
        self.ctx.store.update_pipeline(images_ingested=reg + geo, frames_registered=reg, frames_geotag=geo,
                                       skipped_redundant=skipped, images_rejected=rejected, **fields)

    # -- writing ---------------------------------------------------------------------------------
    async def run(self) -> None:
        """The journal task: record phase changes, vehicle progress and notes as the store publishes them."""
        j = self.journal
        assert j is not None
        last_notes = self._journaled_notes  # notes since (daemon starting, resumed from ...) are new
        last: dict[str, Any] = {}
        async for st in self.ctx.store.subscribe():
            p = st.pipeline
            phase = {k: getattr(p, k) for k in PHASE_KEYS}
            phase.update(self.extra_phase())
            for name, v in st.vehicles.items():
                if v.mission_seq is not None:
                    phase[f"{name}_mission_seq"] = v.mission_seq
            changed = {k: v for k, v in phase.items() if last.get(k) != v}
            notes = new_notes(last_notes, st.notes)
            last_notes, last = st.notes, phase
            if changed or notes:
                try:
                    await asyncio.to_thread(self._write_phase, changed, notes)
                except JournalError as exc:
                    logger.error("journal: %s", exc)
            for fn in self.on_state:
                fn(st)

    def _write_phase(self, changed: dict[str, Any], notes: list[str]) -> None:
        j = self.journal
        assert j is not None
        if changed:
            j.record_phase(**changed)
        for n in notes:
            j.record_note(n)

    async def record_frame(self, outcome: Any) -> None:
        """Record one processed image (a :class:`~gcs.daemon.types.FrameOutcome`)."""
        if self.journal is None:
            return
        rec = outcome.record or {}
        try:
            await asyncio.to_thread(self.journal.record_frame, outcome.name, outcome.status, outcome.reason,
                                    placement=rec.get("placement"), links=rec.get("links"))
        except DuplicateFrame:
            self.ctx.error(f"image {outcome.name} processed twice (already in the journal)")
        except JournalError as exc:
            self.ctx.error(f"journal: {exc}")

    async def record_placements(self, placements: Callable[[], Any]) -> None:
        """Record every frame's current placement (``placements()``, run in a worker thread, gives
        them after the outputs' global adjustment)."""
        if self.journal is None:
            return
        try:
            rows = await asyncio.to_thread(placements)
            await asyncio.to_thread(self.journal.update_placements, rows)
        except JournalError as exc:
            self.ctx.error(f"journal: {exc}")

    async def record_pending(self, name: str, items: Sequence[Any], *, vehicle_type: int | None,
                             survey: dict | None) -> None:
        """An upload of mission ``name`` is about to start."""
        if self.journal is not None:
            await asyncio.to_thread(self.journal.record_pending, name, items, vehicle_type=vehicle_type,
                                    survey=survey)

    async def record_mission(self, name: str, items: Sequence[Any], *, vehicle_type: int | None,
                             survey: dict | None) -> None:
        """Mission ``name`` uploaded and verified on its vehicle."""
        if self.journal is not None:
            await asyncio.to_thread(self.journal.record_mission, name, items, vehicle_type=vehicle_type,
                                    survey=survey, uploaded=True)

    def close(self) -> None:
        if self.journal is not None:
            with contextlib.suppress(Exception):
                p = self.ctx.store.snapshot.pipeline
                self._write_phase({k: getattr(p, k) for k in PHASE_KEYS if getattr(p, k) is not None}, [])
            self.journal.close()
