"""A crash between the end of a mission upload and its journal row: the restart must see that the
vehicle holds the mission being uploaded (journaled as pending before the transfer) and take it as
uploaded, rather than call it a difference and upload the older one again."""

from __future__ import annotations

import asyncio

import pytest

from autopilot_bridge import connect
from gcs.daemon.types import route_mission_items
from gcs.journal import Journal
from tests.reliability.harness import GcsRun, gcs_args, journal_notes, make_world, vehicles

pytest.importorskip("sitl.world.world")

ROVER_TYPE = 10


def _route(meta: dict, east_m: float) -> tuple:
    """A rover route from the start, ``east_m`` metres east and back north (1 deg lat ~ 111 km)."""
    s, alt = meta["rover_start"], meta["ground_alt_m"]
    lon, lat = s["lon_deg"], s["lat_deg"]
    d = east_m / 91000.0
    return route_mission_items([(lon, lat), (lon + d, lat), (lon + d, lat + 0.0002), (lon, lat + 0.0002)],
                               home_lonlat=(lon, lat), home_alt_msl_m=alt)


async def _upload(url: str, items) -> None:
    link = await connect(url, connect_timeout_s=10.0)
    try:
        v = await link.wait_vehicle(timeout=15)
        await v.upload_mission(list(items))
    finally:
        await link.aclose()


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_restart_takes_the_upload_cut_short_by_a_crash_as_uploaded(tmp_path) -> None:
    world, meta = make_world(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    old, new = _route(meta, 40.0), _route(meta, 70.0)[:-1]  # different coordinates and length
    j = Journal.open(out / "state.sqlite")
    j.record_mission("rover_route", old, vehicle_type=ROVER_TYPE, uploaded=True)
    j.record_pending("rover_route", new, vehicle_type=ROVER_TYPE)  # the crash came before the row below
    j.close()
    with vehicles(tmp_path, world, meta) as v:
        asyncio.run(_upload(v.rover.url, new))  # ... but after the vehicle had the new mission
        run = GcsRun(gcs_args(world, v, out, extra=["--no-drive", "--max-flight-replans", "0"]),
                     log=tmp_path / "gcs.log")
        run.wait_url()
        st = run.wait(lambda st: any("rover mission verified" in str(n) for n in st["notes"]), 60,
                      "the rover's mission to be verified")
        assert run.stop() == 0, run.tail()
    notes = journal_notes(out)
    assert any(f"rover mission verified (connected): {len(new) - 1} items, the upload under way at the stop "
               f"had completed" in n for n in notes), st["notes"]
    assert not any("differs" in n for n in notes), notes
    j = Journal.open(out / "state.sqlite")
    try:
        row = j.missions()["rover_route"]
        assert row.uploaded and len(row.items) == len(new)
        assert [(i.x, i.y) for i in row.items] == [(i.x, i.y) for i in new]
        assert "rover_route" not in j.pending_missions()
    finally:
        j.close()


def test_journal_keeps_a_pending_upload_until_it_is_recorded_as_uploaded(tmp_path) -> None:
    a, b = _route({"rover_start": {"lon_deg": 149.16, "lat_deg": -35.36}, "ground_alt_m": 584.0}, 30.0), \
        _route({"rover_start": {"lon_deg": 149.16, "lat_deg": -35.36}, "ground_alt_m": 584.0}, 60.0)
    j = Journal.open(tmp_path / "state.sqlite")
    j.record_mission("rover_route", a, vehicle_type=ROVER_TYPE, uploaded=True)
    j.record_pending("rover_route", b, vehicle_type=ROVER_TYPE, survey={"k": 1})
    j.close()
    j = Journal.open(tmp_path / "state.sqlite")
    p = j.pending_missions()["rover_route"]
    assert not p.uploaded and p.survey == {"k": 1} and [i.x for i in p.items] == [i.x for i in b]
    assert [i.x for i in j.missions()["rover_route"].items] == [i.x for i in a]
    j.record_mission("rover_route", b, vehicle_type=ROVER_TYPE, uploaded=True)
    assert j.pending_missions() == {}
    assert [i.y for i in j.missions()["rover_route"].items] == [i.y for i in b]
    j.close()
