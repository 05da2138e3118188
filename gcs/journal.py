"""The daemon's state journal: ``OUT/state.sqlite``, written as things happen, read back on resume.

What is kept (schema version :data:`SCHEMA_VERSION`):

* ``phase``: key -> JSON value (``survey_status``, ``route_status``, the route plan, counters);
* ``missions``: name -> the items as uploaded (MISSION_ITEM_INT fields), vehicle type, survey dict,
  and whether the upload was verified;
* ``pending_missions``: name -> the items of an upload under way (written before the transfer starts,
  deleted when it is verified): after a crash mid-upload the vehicle may hold either mission, or a
  part of the new one, and resume tells which;
* ``frames``: one row per image file, in processing order: status (``registered`` / ``geotag`` /
  ``rejected`` / ``skipped_redundant``), reason and, for placed frames, the placement as the pipeline
  computed it (a JSON document, see :mod:`gcs.daemon.restore`) plus a binary blob (feature links);
* ``notes``: the store's events.

SQLite in WAL mode with ``synchronous=FULL``: every commit is on disk when the method returns, so
a ``kill -9`` or a power cut loses at most the write in progress, never a committed one, and never
leaves a half-written row (each method is one short transaction). The connection is shared by the
event loop and worker threads behind a lock.

Example
-------
>>> import tempfile, pathlib
>>> j = Journal.open(pathlib.Path(tempfile.mkdtemp()) / "state.sqlite")
>>> j.record_phase(survey_status="flying")
>>> j.phase()["survey_status"]
'flying'
>>> j.record_frame("img_0001.jpg", "rejected", "jpeg: truncated")
>>> [f.name for f in j.frames()]
['img_0001.jpg']
>>> j.close()
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sqlite3
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "SCHEMA_VERSION",
    "DuplicateFrame",
    "FrameRow",
    "Journal",
    "JournalError",
    "MissionRow",
    "items_from_json",
    "items_to_json",
]

#: Bumped on every incompatible schema change; an older file is refused with a clear message.
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS phase (key TEXT PRIMARY KEY, value TEXT NOT NULL, updated_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS missions (
    name TEXT PRIMARY KEY, items TEXT NOT NULL, vehicle_type INTEGER, survey TEXT,
    uploaded INTEGER NOT NULL DEFAULT 0, updated_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS pending_missions (
    name TEXT PRIMARY KEY, items TEXT NOT NULL, vehicle_type INTEGER, survey TEXT, updated_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS frames (
    id INTEGER PRIMARY KEY AUTOINCREMENT, name TEXT NOT NULL UNIQUE, status TEXT NOT NULL, reason TEXT,
    placement TEXT, links BLOB, created_at REAL NOT NULL, updated_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS notes (id INTEGER PRIMARY KEY AUTOINCREMENT, t REAL NOT NULL, text TEXT NOT NULL);
"""

_INSERT_FRAME = (
    "INSERT INTO frames (name, status, reason, placement, links, created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?, ?) "
    "ON CONFLICT(name) DO UPDATE SET status=excluded.status, reason=excluded.reason, placement=excluded.placement, "
    "links=excluded.links, updated_at=excluded.updated_at WHERE frames.status='rejected'")
_UPDATE_PLACEMENT = (
    "UPDATE frames SET status=?, placement=json_set(placement, '$.result', json(?)), links=?, updated_at=? "
    "WHERE name=? AND placement IS NOT NULL")

_ITEM_FIELDS = ("seq", "command", "frame", "current", "autocontinue", "param1", "param2", "param3", "param4",
                "x", "y", "z", "mission_type")


class JournalError(RuntimeError):
    """The journal cannot be opened or written (names the file and why)."""


class DuplicateFrame(JournalError):
    """A frame was recorded a second time (an image processed twice)."""


@dataclasses.dataclass(frozen=True)
class FrameRow:
    """One image as recorded: ``placement`` is None for rejected / skipped files."""

    seq: int
    name: str
    status: str
    reason: str | None
    placement: Mapping[str, Any] | None
    links: bytes | None


@dataclasses.dataclass(frozen=True)
class MissionRow:
    """A mission as the daemon uploaded it (``items``: MissionItem values)."""

    name: str
    items: tuple[Any, ...]
    vehicle_type: int | None
    survey: Mapping[str, Any] | None
    uploaded: bool


def items_to_json(items: Sequence[Any]) -> str:
    """MissionItem values -> JSON (every MISSION_ITEM_INT field)."""
    return json.dumps([{f: getattr(it, f) for f in _ITEM_FIELDS} for it in items])


def items_from_json(text: str) -> tuple[Any, ...]:
    """The inverse of :func:`items_to_json`."""
    from autopilot_bridge.types import MissionItem

    return tuple(MissionItem(**{f: d[f] for f in _ITEM_FIELDS if f in d}) for d in json.loads(text))


class Journal:
    """The SQLite state journal (use :meth:`open`).

    Parameters
    ----------
    conn : sqlite3.Connection
    path : pathlib.Path
    """

    def __init__(self, conn: sqlite3.Connection, path: pathlib.Path):
        self._conn = conn
        self.path = path
        self._lock = threading.Lock()
        #: Wall seconds spent in writes (commit included) and their count, for the bench.
        self.write_s = 0.0
        self.writes = 0

    # -- life cycle --------------------------------------------------------------------------
    @classmethod
    def open(cls, path: pathlib.Path, *, synchronous: str = "FULL") -> Journal:
        """Open (or create) the journal at ``path``.

        Raises
        ------
        JournalError
            The folder is missing or read-only, the file is not a journal, or its schema is newer/older.
        """
        path = pathlib.Path(path)
        if synchronous not in ("NORMAL", "FULL"):
            raise ValueError(f"synchronous must be NORMAL or FULL, got {synchronous!r}")
        try:
            conn = sqlite3.connect(str(path), timeout=10.0, isolation_level=None, check_same_thread=False)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute(f"PRAGMA synchronous={synchronous}")
            conn.executescript(_SCHEMA)
            row = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if row is None:
                conn.execute("INSERT INTO meta VALUES ('schema_version', ?), ('created_at', ?)",
                             (str(SCHEMA_VERSION), repr(time.time())))
            elif int(row[0]) != SCHEMA_VERSION:
                conn.close()
                raise JournalError(f"{path}: state journal schema {row[0]}, this gcs reads {SCHEMA_VERSION}; "
                                   f"move the file away to start afresh")
        except sqlite3.Error as exc:
            raise JournalError(f"cannot open the state journal {path}: {exc} "
                               f"(is {path.parent} writable?)") from exc
        return cls(conn, path)

    def close(self) -> None:
        """Checkpoint and close (safe to call twice)."""
        with self._lock:
            if self._conn is None:
                return
            try:
                self._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            except sqlite3.Error:
                pass
            self._conn.close()
            self._conn = None  # type: ignore[assignment]

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._conn is None

    def _write(self, sql_args: Iterable[tuple[str, tuple[Any, ...]]], *, expect_change: bool = False) -> None:
        """Run statements in one transaction (``expect_change``: the last must change a row, else
        :class:`DuplicateFrame`)."""
        t0 = time.perf_counter()
        with self._lock:
            if self._conn is None:
                raise JournalError(f"{self.path}: journal is closed")
            try:
                self._conn.execute("BEGIN IMMEDIATE")
                try:
                    for sql, args in sql_args:
                        cur = self._conn.execute(sql, args)
                    if expect_change and cur.rowcount == 0:
                        raise sqlite3.IntegrityError("frame recorded already (UNIQUE frames.name)")
                except BaseException:
                    self._conn.execute("ROLLBACK")
                    raise
                self._conn.execute("COMMIT")
            except sqlite3.IntegrityError as exc:
                raise DuplicateFrame(f"{self.path}: {exc}") from exc
            except sqlite3.Error as exc:
                raise JournalError(f"{self.path}: write failed: {exc}") from exc
            finally:
                self.write_s += time.perf_counter() - t0
                self.writes += 1

    def _read(self, sql: str, args: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            if self._conn is None:
                raise JournalError(f"{self.path}: journal is closed")
            return self._conn.execute(sql, args).fetchall()

    # -- writers -----------------------------------------------------------------------------
    def record_phase(self, **values: Any) -> None:
        """Set phase keys (JSON values; None deletes the key)."""
        now = time.time()
        self._write([("DELETE FROM phase WHERE key=?", (k,)) if v is None else
                     ("INSERT OR REPLACE INTO phase VALUES (?, ?, ?)", (k, json.dumps(v), now))
                     for k, v in values.items()])

    def record_mission(self, name: str, items: Sequence[Any], *, vehicle_type: int | None = None,
                       survey: Mapping[str, Any] | None = None, uploaded: bool = False) -> None:
        """The mission ``name`` as (to be) uploaded; ``uploaded`` once the vehicle verified it (which
        also ends the pending upload of ``name``, in the same transaction)."""
        sql = [("INSERT OR REPLACE INTO missions VALUES (?, ?, ?, ?, ?, ?)",
                (name, items_to_json(items), vehicle_type,
                 None if survey is None else json.dumps(survey), int(uploaded), time.time()))]
        if uploaded:
            sql.append(("DELETE FROM pending_missions WHERE name=?", (name,)))
        self._write(sql)

    def record_pending(self, name: str, items: Sequence[Any], *, vehicle_type: int | None = None,
                       survey: Mapping[str, Any] | None = None) -> None:
        """An upload of ``items`` as mission ``name`` is about to start (ended by ``record_mission(...,
        uploaded=True)``)."""
        self._write([("INSERT OR REPLACE INTO pending_missions VALUES (?, ?, ?, ?, ?)",
                      (name, items_to_json(items), vehicle_type,
                       None if survey is None else json.dumps(survey), time.time()))])

    def record_frame(self, name: str, status: str, reason: str | None = None, *,
                     placement: Mapping[str, Any] | None = None, links: bytes | None = None) -> None:
        """One processed image.

        Raises
        ------
        DuplicateFrame
            ``name`` is recorded already (the daemon would have processed an image twice).
        """
        now = time.time()
        pl = None if placement is None else json.dumps(placement)
        # a rejected file is retried when it changes or its CAMERA_FEEDBACK arrives: its row may be replaced
        self._write([(_INSERT_FRAME, (name, status, reason, pl, links, now, now))], expect_change=True)

    def update_placements(self, rows: Iterable[tuple[str, str, Mapping[str, Any], bytes | None]]) -> None:
        """Replace the status, the placement's ``result`` and the links of recorded frames
        ``(name, status, result, links)`` (after a global adjustment moved them), in one transaction."""
        now = time.time()
        self._write([(_UPDATE_PLACEMENT, (status, json.dumps(result), links, now, name))
                     for name, status, result, links in rows])

    def record_note(self, text: str) -> None:
        """One event of the store."""
        self._write([("INSERT INTO notes (t, text) VALUES (?, ?)", (time.time(), text))])

    # -- readers -----------------------------------------------------------------------------
    def phase(self) -> dict[str, Any]:
        """Every phase key with its value."""
        return {k: json.loads(v) for k, v in self._read("SELECT key, value FROM phase")}

    def missions(self) -> dict[str, MissionRow]:
        """Every recorded mission by name."""
        out = {}
        for name, items, vt, survey, up in self._read(
                "SELECT name, items, vehicle_type, survey, uploaded FROM missions"):
            out[name] = MissionRow(name, items_from_json(items), vt, None if survey is None else json.loads(survey),
                                   bool(up))
        return out

    def pending_missions(self) -> dict[str, MissionRow]:
        """Uploads that were under way when the journal was last written (``uploaded`` False)."""
        out = {}
        for name, items, vt, survey in self._read("SELECT name, items, vehicle_type, survey FROM pending_missions"):
            out[name] = MissionRow(name, items_from_json(items), vt, None if survey is None else json.loads(survey),
                                   False)
        return out

    def frames(self) -> list[FrameRow]:
        """Every recorded image, in processing order."""
        return [FrameRow(i, n, s, r, None if p is None else json.loads(p), b) for i, n, s, r, p, b in self._read(
            "SELECT id, name, status, reason, placement, links FROM frames ORDER BY id")]

    def frame_names(self) -> set[str]:
        """Names of every recorded image."""
        return {n for (n,) in self._read("SELECT name FROM frames")}

    def notes(self, limit: int = 50) -> list[str]:
        """The last ``limit`` events, oldest first."""
        rows = self._read("SELECT text FROM notes ORDER BY id DESC LIMIT ?", (int(limit),))
        return [t for (t,) in reversed(rows)]

    def integrity(self) -> str:
        """``PRAGMA integrity_check`` ("ok" for a sound file)."""
        return str(self._read("PRAGMA integrity_check")[0][0])
