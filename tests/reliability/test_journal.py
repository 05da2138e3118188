"""The state journal on its own: round trip, duplicates, schema, a kill -9 in the middle of writes,
and ``gcs run`` on a read-only output folder (a clear error, the journal untouched)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from autopilot_bridge.types import MissionItem
from gcs.journal import SCHEMA_VERSION, DuplicateFrame, Journal, JournalError
from tests.helpers.fsfaults import read_only_dir
from tests.helpers.sitl_proc import REPO


def _items() -> list[MissionItem]:
    return [MissionItem(seq=0, command=16, frame=0, current=1, x=-35.36, y=149.16, z=584.0),
            MissionItem(seq=1, command=22, z=60.0),
            MissionItem(seq=2, command=16, x=-35.3612345, y=149.1654321, z=60.0)]


def test_round_trip_of_phase_missions_frames_and_notes(tmp_path) -> None:
    j = Journal.open(tmp_path / "state.sqlite")
    j.record_phase(survey_status="flying", route_length_m=12.5)
    j.record_phase(route_length_m=None)  # None deletes the key
    j.record_mission("survey", _items(), vehicle_type=2, survey={"a": 1}, uploaded=True)
    j.record_frame("a.jpg", "registered", placement={"result": {"H": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
                   links=b"\x00\x01")
    j.record_frame("b.jpg", "rejected", "jpeg: truncated")
    j.record_note("hello")
    j.close()
    j = Journal.open(tmp_path / "state.sqlite")
    assert j.phase() == {"survey_status": "flying"}
    m = j.missions()["survey"]
    assert m.uploaded and m.vehicle_type == 2 and m.survey == {"a": 1}
    assert [(i.seq, i.command, i.x, i.y, i.z) for i in m.items] == [(i.seq, i.command, i.x, i.y, i.z) for i in _items()]
    rows = j.frames()
    assert [(r.name, r.status, r.reason) for r in rows] == [("a.jpg", "registered", None),
                                                           ("b.jpg", "rejected", "jpeg: truncated")]
    assert rows[0].links == b"\x00\x01" and rows[0].placement["result"]["H"][2] == [0, 0, 1]
    j.update_placements([("a.jpg", "geotag", {"H": [[2, 0, 0], [0, 2, 0], [0, 0, 1]]}, None)])
    assert j.frames()[0].status == "geotag" and j.frames()[0].placement["result"]["H"][0][0] == 2
    assert j.notes() == ["hello"]
    assert j.integrity() == "ok"
    j.close()


def test_a_frame_is_recorded_once_but_a_rejected_one_may_be_placed_later(tmp_path) -> None:
    j = Journal.open(tmp_path / "state.sqlite")
    j.record_frame("a.jpg", "registered", placement={})
    with pytest.raises(DuplicateFrame, match="recorded already"):
        j.record_frame("a.jpg", "geotag", placement={})
    j.record_frame("b.jpg", "rejected", "GPSLatitude/GPSLongitude: no GPS position")
    j.record_frame("b.jpg", "registered", placement={"x": 1})  # its CAMERA_FEEDBACK came: placed
    assert [(r.name, r.status) for r in j.frames()] == [("a.jpg", "registered"), ("b.jpg", "registered")]
    j.close()


def test_another_schema_version_is_refused_with_the_file_named(tmp_path) -> None:
    path = tmp_path / "state.sqlite"
    Journal.open(path).close()
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION + 1),))
    con.commit()
    con.close()
    with pytest.raises(JournalError, match=r"state\.sqlite: state journal schema"):
        Journal.open(path)


_WRITER = """
import os, sys, time
from gcs.journal import Journal
j = Journal.open(sys.argv[1])
i = 0
parent = os.getppid()
print("ready", flush=True)
while i < 50000 and (i % 100 or os.getppid() == parent):  # bounded, and ends with an interrupted test
    j.record_frame(f"IMG_{i:05d}.jpg", "registered", placement={"result": {"i": i, "pad": "x" * 2000}},
                   links=bytes(range(256)) * 20)
    j.record_phase(last=i)
    i += 1
"""


@pytest.mark.slow
def test_kill9_in_the_middle_of_writes_leaves_a_sound_journal_with_every_committed_frame(tmp_path) -> None:
    path = tmp_path / "state.sqlite"
    for attempt in range(3):  # kill at three different moments of the write loop
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], cwd=REPO, stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == "ready"
            time.sleep(0.3 + 0.37 * attempt)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:  # never leave the writer running (an interrupted run once filled 65 GB)
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        j = Journal.open(path)
        assert j.integrity() == "ok"
        rows = j.frames()
        assert rows, "nothing committed"
        # rows are whole (their JSON parses, links complete) and the phase is at most one step behind
        assert all(len(r.links) == 256 * 20 and r.placement["result"]["pad"] == "x" * 2000 for r in rows)
        last = j.phase()["last"]
        assert last in (rows[-1].placement["result"]["i"], rows[-1].placement["result"]["i"] - 1)
        j.close()
        path.rename(tmp_path / f"done{attempt}.sqlite")


@pytest.mark.slow
def test_gcs_run_on_a_read_only_out_folder_fails_clearly_and_keeps_the_journal(tmp_path) -> None:
    src = tmp_path / "state.sqlite"
    j = Journal.open(src)
    j.record_phase(survey_status="flying")
    j.close()
    data = src.read_bytes()
    with read_only_dir(tmp_path, {"state.sqlite": data}) as ro:
        if ro is None:
            pytest.skip("cannot make a read-only folder here (needs chmod as a user or mount as root)")
        r = subprocess.run([sys.executable, "-m", "gcs", "run", "--out", str(ro), "--api-port", "0",
                            "--copter", "tcp:127.0.0.1:9", "--goal", "-35.36,149.16"],
                           check=False, cwd=REPO, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "state.sqlite" in r.stderr and "writable" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr, r.stderr
        assert (ro / "state.sqlite").read_bytes() == data
