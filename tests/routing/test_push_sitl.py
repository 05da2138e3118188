"""Routes pushed to ``python -m sitl rover`` over real TCP, and driven to the goal."""

from __future__ import annotations

import asyncio
import itertools
import math

import numpy as np
import pytest

from autopilot_bridge import connect
from gcs.geo.crs import LocalFrame, utm_epsg_for
from gcs.geo.georef import GeoReference
from gcs.routing.frontier import Replanner, RouteParams, plan_route
from gcs.routing.maps import pick_endpoints, street_grid
from gcs.routing.push import PushParams, RoutePusher, distance_m, path_to_lonlat
from gcs.routing.result import PlanStatus
from gcs.routing.smooth import thin
from tests.helpers.sitl_proc import start_sitl

HOME = (149.165230, -35.363261)  # (lon, lat)
GSD_M = 0.5
SPEEDUP = 10


def _georef_with_pixel_at_home(px: tuple[int, int]) -> GeoReference:
    epsg = utm_epsg_for(*HOME)
    e, n = LocalFrame(epsg).to_xy(*HOME)
    return GeoReference.from_origin(epsg=epsg, east_m=float(e) - px[0] * GSD_M,
                                    north_m=float(n) + px[1] * GSD_M, gsd_m=GSD_M, width=300, height=300)


def _seg_dist(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0, 1)
    return float(np.hypot(*(a + t * ab - p)))


def _dist_to_path_px(p, path) -> float:
    path = np.asarray(path, float)
    return min(_seg_dist(np.asarray(p), a, b) for a, b in itertools.pairwise(path))


async def _rover(url: str):
    link = await connect(url)
    v = await link.wait_vehicle(timeout=15)
    await v.request_telemetry(10.0)
    await v.set_param("WP_SPEED", 3.0)
    for _ in range(100):
        if math.isfinite(v.state.lat_deg):
            break
        await asyncio.sleep(0.05)
    return link, v


async def _track(v, georef, samples, stop: asyncio.Event):
    while not stop.is_set():
        st = v.state
        if math.isfinite(st.lat_deg):
            x, y = georef.lonlat_to_pixel(st.lon_deg, st.lat_deg)
            samples.append((float(x), float(y), st.groundspeed_m_s, st.mode))
        await asyncio.sleep(0.05)


@pytest.fixture(scope="module")
def town():
    m = street_grid(300, rng=21, spacing_px=(50.0, 90.0), width_px=(10, 14), max_angle_deg=10.0)
    s, g = pick_endpoints(m, rng=3, min_dist_frac=0.6, clearance_width_px=6)
    return m, s, g


@pytest.mark.slow
@pytest.mark.timeout(120)
async def test_route_pushed_to_sitl_rover_is_driven_to_the_goal(town):
    m, s, g = town
    georef = _georef_with_pixel_at_home(s)
    res = plan_route(m, s, g, params=RouteParams(vehicle_width_px=4), rng=0)
    assert res.status is PlanStatus.EXACT
    path = thin(m, res.array)
    wps = path_to_lonlat(path, georef)
    goal_ll = wps[-1]
    home = f"{HOME[1]:.7f},{HOME[0]:.7f},584,0"
    with start_sitl("rover", speedup=SPEEDUP, extra=["--gps-warmup", "0", f"--home={home}"]) as sim:
        link, v = await _rover(sim.url)
        async with link:
            pusher = RoutePusher(v, params=PushParams(force_arm=True))
            await pusher.start(wps)
            got = await v.download_mission()
            assert len(got) == len(wps) + 1
            assert all(abs(i.x - lat) < 2e-7 and abs(i.y - lon) < 2e-7 for i, (lon, lat) in zip(got[1:], wps))
            samples: list = []
            stop = asyncio.Event()
            tracker = asyncio.create_task(_track(v, georef, samples, stop))
            try:
                d = await pusher.wait_reached(goal_ll, radius_m=3.0, timeout_s=60)
            finally:
                stop.set()
                await tracker
    assert d <= 3.0
    # the rover followed the route: every sample within 3 m (6 px) of the planned polyline
    worst = max(_dist_to_path_px((x, y), path) for x, y, _, _ in samples)
    assert worst <= 6.0, worst


@pytest.mark.slow
@pytest.mark.timeout(150)
async def test_partial_map_route_updated_while_driving_reaches_goal(town):
    m, s, g = town
    georef = _georef_with_pixel_at_home(s)
    # the map is revealed in three stages, in bands from the start towards the goal
    axis = np.asarray(g, float) - np.asarray(s, float)
    axis /= np.hypot(*axis)
    yy, xx = np.mgrid[0:300, 0:300]
    along = (xx - s[0]) * axis[0] + (yy - s[1]) * axis[1]
    total = float(np.dot(np.asarray(g) - np.asarray(s), axis))
    stages = [along < 0.4 * total, along < 0.75 * total, np.ones_like(along, bool)]
    rp = Replanner(g, params=RouteParams(vehicle_width_px=4), rng=0)
    home = f"{HOME[1]:.7f},{HOME[0]:.7f},584,0"
    with start_sitl("rover", speedup=SPEEDUP, extra=["--gps-warmup", "0", f"--home={home}"]) as sim:
        link, v = await _rover(sim.url)
        async with link:
            pusher = RoutePusher(v, params=PushParams(force_arm=True))
            res, changed = rp.update(m & stages[0], s, known=stages[0])
            assert changed and res.status is PlanStatus.APPROXIMATE
            await pusher.start(path_to_lonlat(thin(m, res.array), georef))
            samples: list = []
            stop = asyncio.Event()
            tracker = asyncio.create_task(_track(v, georef, samples, stop))
            speeds_at_update = []
            try:
                for stage in stages[1:]:
                    # the map grows once the rover has covered a third of the way to the
                    # intermediate goal (replanning in a worker thread, as the daemon does)
                    target = np.asarray(res.goal)
                    start_d = _dist(v, georef, target)
                    while _dist(v, georef, target) > 0.67 * start_d:
                        await asyncio.sleep(0.05)
                    pos = georef.lonlat_to_pixel(v.state.lon_deg, v.state.lat_deg)
                    res, changed = await asyncio.to_thread(
                        rp.update, m & stage, (float(pos[0]), float(pos[1])), known=stage)
                    assert res.ok
                    if changed:
                        speeds_at_update.append(v.state.groundspeed_m_s)
                        await pusher.update(path_to_lonlat(thin(m, res.array), georef))
                assert res.status is PlanStatus.EXACT
                d = await pusher.wait_reached(path_to_lonlat([res.goal], georef)[0], radius_m=3.0, timeout_s=90)
            finally:
                stop.set()
                await tracker
    assert len(pusher.uploads) >= 3  # the first route and at least two updates
    assert not any(u["restart"] for u in pusher.uploads[1:])  # never had to stop and restart
    assert min(speeds_at_update) > 1.0
    assert d <= 3.0
    # after the first motion the rover never came to a stop before the goal
    moving = [sp for _, _, sp, _ in samples]
    first = next(i for i, sp in enumerate(moving) if sp > 1.0)
    near_goal = [i for i, (x, y, _, _) in enumerate(samples) if math.dist((x, y), g) < 12]
    end = near_goal[0] if near_goal else len(moving)
    assert min(moving[first:end]) > 0.3


def _dist(v, georef, target_px) -> float:
    x, y = georef.lonlat_to_pixel(v.state.lon_deg, v.state.lat_deg)
    return float(np.hypot(x - target_px[0], y - target_px[1]))


@pytest.mark.slow
@pytest.mark.timeout(60)
async def test_guided_goto_option(town):
    m, s, g = town
    georef = _georef_with_pixel_at_home(s)
    res = plan_route(m, s, g, params=RouteParams(vehicle_width_px=4), rng=0)
    target = path_to_lonlat(res.array[1:2], georef)[0]  # first vertex after the start: in sight
    home = f"{HOME[1]:.7f},{HOME[0]:.7f},584,0"
    with start_sitl("rover", speedup=SPEEDUP, extra=["--gps-warmup", "0", f"--home={home}"]) as sim:
        link, v = await _rover(sim.url)
        async with link:
            pusher = RoutePusher(v, params=PushParams(force_arm=True))
            await pusher.goto(target)
            d = await pusher.wait_reached(target, radius_m=3.0, timeout_s=40)
            assert v.state.mode == "GUIDED"
    assert d <= 3.0 and distance_m(HOME, target) > 5.0
