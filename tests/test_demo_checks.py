"""``gcs demo``'s verdict: leaving the road fails a run as crossing a blockage does; time to goal vs the oracle."""

from __future__ import annotations

import asyncio
import json
import math
import types

import cv2
import numpy as np
import pytest

from gcs.commands.demo_checks import EXIT_FAILED, EXIT_OK, exit_code, failures, road_fields
from gcs.commands.demo_track import RoverObserver, time_figures
from gcs.geo.georef import GeoReference

GSD = 0.5
EPSG = 32755  # UTM 55S, around the default world
E0, N0 = 690_000.0, 6_085_000.0


@pytest.fixture()
def world(tmp_path):
    """A 200 x 100 m world with one 6 m wide east-west road through its middle."""
    truth = np.zeros((200, 400), np.uint8)
    truth[94:106, :] = 255
    cv2.imwrite(str(tmp_path / "roads_truth.png"), truth)
    georef = GeoReference.from_origin(epsg=EPSG, east_m=E0, north_m=N0, gsd_m=GSD)
    (tmp_path / "world.json").write_text(json.dumps({"epsg": EPSG, "gsd_m": GSD,
                                                     "ortho_px_to_crs": georef.matrix.tolist()}))
    return tmp_path, georef


def _lonlat(georef, px) -> list[tuple[float, float]]:
    px = np.asarray(px, float)
    lon, lat = georef.pixel_to_lonlat(px[:, 0], px[:, 1])
    return list(zip(lon.tolist(), lat.tolist()))


def test_a_track_that_cuts_through_a_yard_fails_the_run(world) -> None:
    wdir, georef = world
    # 100 m along the road, a 30 m detour 10 m north of its edge (20 px), back on the road
    track = _lonlat(georef, [[0, 100], [200, 100], [210, 74], [250, 74], [260, 100], [399, 100]])
    f = road_fields(wdir, track)
    assert f["left_road"] is True
    assert f["track_max_excursion_m"] == pytest.approx(10.0, abs=GSD)
    assert f["track_off_road_share"] > 0.1
    lon, lat = f["track_max_excursion_lonlat"]
    col, row = georef.lonlat_to_pixel(lon, lat)
    assert 210 - 1 <= col <= 250 + 1 and row == pytest.approx(74, abs=0.5)
    reasons = failures(True, [], f["left_road"])
    assert reasons == ["the rover left the road"]
    assert exit_code(reasons) == EXIT_FAILED


def test_a_track_on_the_road_passes(world) -> None:
    wdir, georef = world
    track = _lonlat(georef, [[0, 95], [150, 105], [399, 100]])      # edge to edge, inside the 6 m
    f = road_fields(wdir, track)
    assert f["left_road"] is False and f["track_off_road_share"] == 0.0 and f["track_max_excursion_m"] == 0.0
    assert exit_code(failures(True, [], f["left_road"])) == EXIT_OK


def test_every_failure_is_named_and_a_check_that_did_not_run_fails_nothing() -> None:
    assert failures(False, [{"id": 1, "kind": "debris"}], True) == [
        "the rover did not reach the goal", "the rover drove through 1 blockage(s)", "the rover left the road"]
    assert failures(True, None, None) == []
    assert exit_code([]) == EXIT_OK


def test_time_to_goal_is_on_the_rover_clock_from_the_mission_start() -> None:
    goal = (149.0, -35.0)
    far = (149.01, -35.0)
    samples = [(5.0, *far), (20.0, *far), (300.0, 149.00004, -35.0), (301.0, *goal)]   # 3.6 m from goal at 300 s
    got = time_figures(samples, 20.0, goal, 6.0, 2.0, 500.0)
    assert got == {"time_to_goal_s": 280.0, "oracle_time_s": 250.0, "time_ratio": pytest.approx(1.12)}
    assert time_figures(samples[:2], 20.0, goal, 6.0, 2.0, 500.0)["time_to_goal_s"] is None
    assert time_figures(samples, None, goal, 6.0, None, 500.0) == {
        "time_to_goal_s": None, "oracle_time_s": None, "time_ratio": None}


def test_the_observer_keeps_the_rover_clock_and_positions() -> None:
    def gpi(t_ms, lat, lon):
        return types.SimpleNamespace(time_boot_ms=t_ms, lat=lat, lon=lon)

    msgs = [gpi(1000, 0, 0), gpi(1200, -350000000, 1490000000), gpi(1200, -350000000, 1490000000),
            gpi(1400, -350000010, 1490000000), gpi(200, -350000020, 1490000000)]   # no fix, dup, reboot

    class FakeRover:
        async def messages(self, *types_, maxsize=0):
            for m in msgs:
                yield m

    ob = RoverObserver("tcp:unused:1")
    asyncio.run(ob._record(FakeRover()))
    assert [round(t, 3) for t, _, _ in ob.samples] == [1.2, 1.4, 1.401]
    assert ob.samples[0][1:] == (149.0, -35.0)
    assert ob.ok and ob.clock_s == pytest.approx(1.401)


def test_fleet_closest_approach_sets_vehicles_side_by_side_by_arrival_time_and_altitude_band():
    from gcs.commands.demo_fleet import closest_approach, fleet_failures
    from gcs.commands.demo_track import RoverObserver

    a, b = RoverObserver("tcp:x:1"), RoverObserver("tcp:x:2")
    # a drives north along lon 149.0, b stands 0.0002 deg (22.2 m) east of a's second position
    for i, t in enumerate((10.0, 10.2, 10.4)):
        a.samples.append((t, 149.0, -35.0 + 0.0001 * i))
        a.arrived_s.append(100.0 + 0.2 * i)
        a.alt_rel_m.append(60.0)
    for i in range(3):
        b.samples.append((5.0 + i, 149.0 + 0.000_27, -35.0 + 0.0001))  # 0.00027 deg of lon at -35 deg ~ 24.6 m
        b.arrived_s.append(100.05 + 0.2 * i)
        b.alt_rel_m.append(70.0)
    d = closest_approach(a, b)
    assert d == pytest.approx(0.000_27 * 111_320 * math.cos(math.radians(35.0)), rel=0.01)
    assert closest_approach(a, b, band_m=5.0) is None  # 10 m apart in height: never in one band
    b.arrived_s[:] = [200.0, 200.2, 200.4]  # never at the same time
    assert closest_approach(a, b) is None
    rovers = [{"name": "rover", "failures": []}, {"name": "rover2", "failures": ["the rover did not reach the goal"]}]
    why = fleet_failures(rovers, {"min_rover_separation_m": 2.0, "min_copter_separation_same_band_m": 45.0})
    assert why == ["rover2: the rover did not reach the goal", "two rovers came 2.0 m from each other (< 3 m)"]
