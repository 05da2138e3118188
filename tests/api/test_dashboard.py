"""The operator dashboard over real HTTP (uvicorn) and in a real headless Chromium.

The overlay pixels are checked against an independent projection (pyproj to UTM and the
north-up affine inverted by hand), not against :class:`GeoReference` itself.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re
import shutil

import numpy as np
import pytest
from PIL import Image
from pyproj import Transformer

from autopilot_bridge.missionfile import MissionFile
from autopilot_bridge.types import MissionItem
from gcs.geo.georef import GeoReference
from gcs.store import VehicleStatus
from tests.helpers.chromium import CHROMIUM, Chromium

EPSG = 32755  # UTM 55S (Canberra)
E0_M, N0_M, GSD_M = 692_000.0, 6_085_000.0, 0.5  # top-left pixel centre, metres per pixel
W_PX, H_PX = 640, 480
TO_UTM = Transformer.from_crs("EPSG:4326", f"EPSG:{EPSG}", always_xy=True)
TO_LONLAT = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)


def _lonlat_of_px(col: float, row: float) -> tuple[float, float]:
    lon, lat = TO_LONLAT.transform(E0_M + GSD_M * col, N0_M - GSD_M * row)
    return float(lon), float(lat)


def _px_of_lonlat(lon: float, lat: float) -> tuple[float, float]:
    e, n = TO_UTM.transform(lon, lat)
    return (e - E0_M) / GSD_M, (N0_M - n) / GSD_M


ROUTE_PX = [(60.0, 400.0), (60.0, 240.0), (320.0, 240.0), (560.0, 240.0), (560.0, 80.0)]
GOAL_PX = (580.0, 60.0)
ROVER_PX = (60.0, 380.0)
COPTER_PX = (400.0, 150.0)


def _write_outputs(out: pathlib.Path, *, seed: int = 0) -> None:
    """A textured mosaic with three roads, their 0/255 mask and the georef.json beside it."""
    rng = np.random.default_rng(seed)
    base = np.array([88, 112, 70], np.float32) + rng.normal(0, 14, (H_PX, W_PX, 1))
    img = np.clip(base + rng.normal(0, 6, (H_PX, W_PX, 3)), 0, 255).astype(np.uint8)
    road = np.zeros((H_PX, W_PX), bool)
    road[232:249, 40:600] = True  # east-west road
    road[60:440, 52:69] = True  # west north-south road
    road[60:249, 552:569] = True  # east spur
    img[road] = (150, 146, 138)
    Image.fromarray(img).save(out / "mosaic.png")
    Image.fromarray(road.astype(np.uint8) * 255).save(out / "roads.png")
    georef = GeoReference.from_origin(epsg=EPSG, east_m=E0_M, north_m=N0_M, gsd_m=GSD_M, width=W_PX, height=H_PX)
    (out / "georef.json").write_text(georef.dumps())


def _route_geojson() -> dict:
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "route", "status": "approximate", "length_m": 371.0},
         "geometry": {"type": "LineString", "coordinates": [list(_lonlat_of_px(*p)) for p in ROUTE_PX]}},
        {"type": "Feature", "properties": {"kind": "goal", "status": "approximate", "reason": "map ends"},
         "geometry": {"type": "Point", "coordinates": list(_lonlat_of_px(*GOAL_PX))}},
    ]}


BLOCKED_PX = [(300.0, 240.0), (340.0, 240.0)]  # a blocked stretch on the east-west road
UNKNOWN_PX = [(560.0, 160.0), (560.0, 120.0)]  # an unknown one on the east spur


def _roads_geojson() -> dict:
    def stretch(pts, state, i):
        return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [list(_lonlat_of_px(*p)) for p in pts]},
                "properties": {"kind": "stretch", "stretch": i, "state": state, "confidence": 0.9, "frames": 4}}
    return {"type": "FeatureCollection", "features": [
        stretch([(60.0, 240.0), (290.0, 240.0)], "passable", 0), stretch(BLOCKED_PX, "blocked", 1),
        stretch(UNKNOWN_PX, "unknown", 2)]}


def _fill(store, out: pathlib.Path) -> None:
    """The store as the daemon fills it mid-mission."""
    rlon, rlat = _lonlat_of_px(*ROVER_PX)
    clon, clat = _lonlat_of_px(*COPTER_PX)
    store.set_vehicle(VehicleStatus(name="copter", kind="copter", sysid=1, connected=True, mode="AUTO", armed=True,
                                    lat_deg=clat, lon_deg=clon, alt_rel_m=60.0, yaw_deg=90.0, groundspeed_m_s=8.2,
                                    gps_fix_type=3, satellites=14, battery_pct=71.0, mission_seq=9,
                                    mission_total=21, last_heartbeat_age_s=0.3, link_loss_pct=1.5))
    store.set_vehicle(VehicleStatus(name="rover", kind="rover", sysid=2, connected=True, mode="HOLD",
                                    lat_deg=rlat, lon_deg=rlon, yaw_deg=0.0, groundspeed_m_s=0.0, gps_fix_type=3,
                                    satellites=11, battery_pct=93.0, last_heartbeat_age_s=0.8, link_loss_pct=0.0))
    store.update_pipeline(survey_status="flying", images_ingested=42, camera_feedback=44, frames_registered=37,
                          frames_geotag=3, road_km=1.87, route_status="approximate", route_length_m=371.0,
                          route_reason="the road map ends 95 m before the goal", replans=2,
                          last_error="mosaic: frame IMG_0031.JPG: too few ORB matches (11)")
    store.count_rejected("no GPS EXIF", 1)
    store.count_rejected("blurred", 1)
    home = MissionItem(seq=0, command=16, frame=0, current=1, x=_lonlat_of_px(*ROVER_PX)[1],
                       y=_lonlat_of_px(*ROVER_PX)[0], z=584.0)
    wps = tuple(MissionItem(seq=i + 1, command=16, frame=3, x=lat, y=lon, z=0.0)
                for i, (lon, lat) in enumerate(_lonlat_of_px(*p) for p in ROUTE_PX[1:]))
    store.set_mission("rover_route", MissionFile(items=(home,) + wps, vehicle_type=10))
    (out / "route.geojson").write_text(json.dumps(_route_geojson()))
    (out / "roads.geojson").write_text(json.dumps(_roads_geojson()))
    store.update_pipeline(stretches={"passable": 30, "blocked": 1, "unknown": 4, "unseen": 2},
                          stretch_km={"passable": 0.24, "blocked": 0.008, "unknown": 0.032}, images_pending=3)
    for name in ("mosaic.png", "roads.png", "route.geojson", "roads.geojson"):
        store.set_artifact(name, out / name)
    store.note("survey uploaded: 21 items")
    store.note("route approximate: the road map ends 95 m before the goal")


@pytest.fixture
def filled(make_api, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _write_outputs(out)
    api = make_api()
    _fill(api.store, out)
    return api, out


def test_overlay_gives_route_goal_and_vehicles_in_mosaic_pixels(filled):
    api, _ = filled
    doc = api.client.get("/overlay.json").json()
    assert doc["georef"]["epsg"] == EPSG and doc["reason"] is None
    assert (doc["width"], doc["height"]) == (W_PX, H_PX) and doc["gsd_m"] == pytest.approx(GSD_M)
    rover, copter = doc["vehicles"]["rover"], doc["vehicles"]["copter"]
    assert (rover["x_px"], rover["y_px"]) == pytest.approx(_px_of_lonlat(*_lonlat_of_px(*ROVER_PX)), abs=0.02)
    assert (rover["x_px"], rover["y_px"]) == pytest.approx(ROVER_PX, abs=0.02)
    assert (copter["x_px"], copter["y_px"], copter["yaw_deg"]) == pytest.approx((*COPTER_PX, 90.0), abs=0.02)
    assert rover["on_map"] and copter["on_map"] and rover["kind"] == "rover"
    (line,) = doc["route"]["lines_px"]
    assert np.allclose(line, ROUTE_PX, atol=0.02)
    assert doc["route"]["goal_px"] == pytest.approx(GOAL_PX, abs=0.02)
    assert doc["route"]["status"] == "approximate" and doc["route"]["length_m"] == 371.0


def test_overlay_gives_known_road_stretches_by_state(filled):
    api, _ = filled
    st = api.client.get("/overlay.json").json()["stretches"]
    assert [len(st[k]) for k in ("passable", "blocked", "unknown")] == [1, 1, 1]
    assert np.allclose(st["blocked"][0], BLOCKED_PX, atol=0.02) and np.allclose(st["unknown"][0], UNKNOWN_PX, atol=0.02)
    p = api.client.get("/status").json()["pipeline"]
    assert p["stretches"]["blocked"] == 1 and p["stretch_km"]["passable"] == 0.24 and p["images_pending"] == 3


def test_overlay_marks_off_map_and_skips_unpositioned_vehicles(filled):
    api, _ = filled
    lon, lat = _lonlat_of_px(W_PX + 500.0, -40.0)
    api.store.set_vehicle(VehicleStatus(name="copter", kind="copter", lat_deg=lat, lon_deg=lon))
    api.store.set_vehicle(VehicleStatus(name="rover", kind="rover", lat_deg=0.0, lon_deg=0.0))  # no GPS fix
    doc = api.client.get("/overlay.json").json()
    assert doc["vehicles"]["copter"]["on_map"] is False
    assert doc["vehicles"]["copter"]["x_px"] == pytest.approx(W_PX + 500.0, abs=0.02)
    assert "rover" not in doc["vehicles"]


def test_artifact_stamps_change_when_the_mosaic_is_replaced(filled):
    api, out = filled
    before = api.client.get("/overlay.json").json()["stamps"]
    assert set(before) == {"mosaic.png", "roads.png", "route.geojson", "roads.geojson"} and all(before.values())
    tmp = out / ".mosaic.png.tmp"
    Image.new("RGB", (W_PX, H_PX + 10), (10, 20, 30)).save(tmp, format="PNG")
    os.utime(tmp, ns=(1, 10**18))
    tmp.replace(out / "mosaic.png")
    after = api.client.get("/overlay.json").json()["stamps"]
    assert after["mosaic.png"] != before["mosaic.png"]
    assert after["roads.png"] == before["roads.png"]
    api.store.set_artifact("roads.png", b"\x89PNG not really")
    assert api.client.get("/overlay.json").json()["stamps"]["roads.png"].startswith("b15-")


def test_georef_endpoint_before_and_after_the_mosaic(api, tmp_path):
    r = api.client.get("/georef.json")
    assert r.status_code == 409 and "mosaic.png has not been produced yet" in r.json()["detail"]
    doc = api.client.get("/overlay.json").json()
    assert doc["georef"] is None and "mosaic.png" in doc["reason"] and doc["stamps"] == {}
    (tmp_path / "mosaic.png").write_bytes(b"")
    api.store.set_artifact("mosaic.png", tmp_path / "mosaic.png")
    r = api.client.get("/georef.json")
    assert r.status_code == 409 and "no georef.json beside mosaic.png" in r.json()["detail"]
    (tmp_path / "georef.json").write_text('{"epsg": 32755}')
    r = api.client.get("/georef.json")
    assert r.status_code == 500 and "georef.json" in r.json()["detail"] and "px_to_crs" in r.json()["detail"]
    _write_outputs(tmp_path)
    body = api.client.get("/georef.json").json()
    assert body == json.loads((tmp_path / "georef.json").read_text())
    assert body["px_to_crs"][0] == [GSD_M, 0.0, E0_M]


def test_dashboard_page_is_served_and_self_contained(api):
    for path, headers in (("/dashboard", {}), ("/", {"Accept": "text/html,application/xhtml+xml"})):
        r = api.client.get(path, headers=headers)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert "<canvas id=\"map\"" in r.text and "new EventSource(\"/events\")" in r.text
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", r.text), "external resource in the page"
        assert "@import" not in r.text and "url(" not in r.text
    r = api.client.get("/")  # API clients still get the JSON index
    assert r.headers["content-type"].startswith("application/json")
    assert {"/dashboard", "/overlay.json", "/georef.json"} <= set(r.json()["endpoints"])


READY = ("document.body.dataset.overlay === 'georef' && document.body.dataset.mapVehicles === 'copter,rover'"
         " && !!document.body.dataset.mosaicStamp && !!document.body.dataset.roadsStamp")


def _section(dom: str, attr: str) -> str:
    """The HTML of one vehicle card (up to the next card or the end of the panel)."""
    return re.search(attr + r".*?(?=data-vehicle=|</section>)", dom, re.DOTALL).group(0)


@pytest.mark.slow
@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                    reason=f"{CHROMIUM} is absent: install Debian's chromium (apt-get install chromium)")
@pytest.mark.timeout(60)
def test_browser_renders_the_store_and_follows_events(filled, tmp_path):
    api, out = filled
    with Chromium(tmp_path / "profile", width=1280, height=900) as browser:
        browser.navigate(api.url + "/dashboard")
        browser.wait_for(READY)
        dom = browser.dom()
        assert f'data-version="{api.store.snapshot.version}"' in dom
        rover, copter = _section(dom, 'data-vehicle="rover"'), _section(dom, 'data-vehicle="copter"')
        assert 'data-field="mode">HOLD<' in rover and "disarmed" in rover and "link OK" in rover
        assert 'data-field="mode">AUTO<' in copter and "ARMED" in copter and "item 9 of 21 (43 %)" in copter
        assert re.search(r'id="route-status"[^>]*>approximate<', dom) and 'id="road-km">1.87<' in dom
        assert "the road map ends 95 m before the goal" in dom and "too few ORB matches" in dom
        assert "1 × blurred" in dom and "1 × no GPS EXIF" in dom
        assert 'href="/mission/rover_route.waypoints"' in dom and 'href="/mission/rover_route.plan"' in dom
        assert "route approximate: the road map ends" in dom
        assert "30 passable (0.24 km) · 1 blocked · 4 unknown · 3 images pending" in dom
        shot = browser.screenshot(tmp_path / "dashboard.png")
        _assert_map_drawn(shot)
        if os.environ.get("GCS_DASHBOARD_SHOT"):
            shutil.copy(shot, os.environ["GCS_DASHBOARD_SHOT"])

        # live: the page follows /events and reloads the mosaic when it is replaced
        stamp = browser.evaluate("document.body.dataset.mosaicStamp")
        api.store.set_vehicle(dataclasses.replace(api.store.snapshot.vehicles["rover"], mode="AUTO", armed=True))
        # the copter on the last of its 21 items after home (MISSION_CURRENT seq == total)
        api.store.set_vehicle(dataclasses.replace(api.store.snapshot.vehicles["copter"], mission_seq=21))
        api.store.update_pipeline(route_status="uploaded", route_reason=None)
        _write_outputs(out, seed=1)
        os.utime(out / "mosaic.png", ns=(1, 2 * 10**18))
        api.store.set_artifact("mosaic.png", out / "mosaic.png")
        api.store.note("rover route uploaded: 5 items")
        version = api.store.snapshot.version
        browser.wait_for(f"document.body.dataset.version === '{version}'")
        browser.wait_for(f"document.body.dataset.mosaicStamp && document.body.dataset.mosaicStamp !== '{stamp}'")
        dom = browser.dom()
        assert 'data-field="mode">AUTO<' in _section(dom, 'data-vehicle="rover"')
        assert "ARMED" in _section(dom, 'data-vehicle="rover"')
        assert "item 21 of 21 (100 %)" in _section(dom, 'data-vehicle="copter"')
        assert re.search(r'id="route-status"[^>]*>uploaded<', dom) and "rover route uploaded: 5 items" in dom
        assert browser.evaluate("document.getElementById('live-text').textContent") == "live"


def _assert_map_drawn(shot: pathlib.Path) -> None:
    """The screenshot shows mosaic texture, amber roads and the blue route on the map canvas."""
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (900, 1280)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    route_blue = (abs(r - 0x1E) < 30) & (abs(g - 0x6B) < 30) & (b > 200)
    road_amber = (r > 180) & (g > 120) & (g < 190) & (b < 90)
    mosaic_green = (g > r + 10) & (g > b + 20) & (g < 170)
    blocked_red = (r > 180) & (abs(g - 0x34) < 40) & (abs(b - 0x2C) < 40)
    map_part = np.s_[60:, 420:]
    assert blocked_red[map_part].sum() > 40, "blocked stretch not drawn"
    assert route_blue[map_part].sum() > 500, "route not drawn"
    assert road_amber[map_part].sum() > 2000, "roads overlay not drawn"
    assert mosaic_green[map_part].sum() > 50_000, "mosaic not drawn"


ROUTE2_PX = [(560.0, 90.0), (560.0, 240.0), (320.0, 240.0), (70.0, 240.0)]  # rover2: east spur to the west road


def _add_second_rover(store, out: pathlib.Path) -> None:
    """A fleet's second rover, driving its own route (``route_rover2.geojson``) to its own goal."""
    lon, lat = _lonlat_of_px(*ROUTE2_PX[0])
    store.set_vehicle(VehicleStatus(name="rover2", kind="rover", sysid=3, connected=True, mode="AUTO", armed=True,
                                    lat_deg=lat, lon_deg=lon, gps_fix_type=3, last_heartbeat_age_s=0.2))
    store.update_task("rover2", "route", status="driving", length_m=740.0, mission="rover_route_rover2",
                      goal_lonlat=_lonlat_of_px(*ROUTE2_PX[-1]))
    store.update_task("rover", "route", status="approximate", reason="the road map ends 95 m before the goal",
                      mission="rover_route")
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "route", "status": "exact", "length_m": 740.0},
         "geometry": {"type": "LineString", "coordinates": [list(_lonlat_of_px(*p)) for p in ROUTE2_PX]}},
        {"type": "Feature", "properties": {"kind": "goal", "status": "exact"},
         "geometry": {"type": "Point", "coordinates": list(_lonlat_of_px(*ROUTE2_PX[-1]))}}]}
    (out / "route_rover2.geojson").write_text(json.dumps(doc))
    store.set_artifact("route_rover2.geojson", out / "route_rover2.geojson")


def test_overlay_and_status_give_every_rover_of_a_fleet_its_route_and_task(filled):
    api, out = filled
    _add_second_rover(api.store, out)
    doc = api.client.get("/overlay.json").json()
    (line,) = doc["routes"]["rover2"]["lines_px"]
    assert np.allclose(line, ROUTE2_PX, atol=0.02) and doc["routes"]["rover2"]["goal_px"] == pytest.approx(ROUTE2_PX[-1], abs=0.02)
    assert doc["vehicles"]["rover2"]["on_map"] and set(doc["routes"]) == {"rover2"}
    tasks = api.client.get("/status").json()["tasks"]
    assert tasks["rover2"] == {"name": "rover2", "kind": "route", "status": "driving", "reason": None, "length_m": 740.0,
                               "mission": "rover_route_rover2",
                               "goal": pytest.approx({"lat_deg": _lonlat_of_px(*ROUTE2_PX[-1])[1],
                                                      "lon_deg": _lonlat_of_px(*ROUTE2_PX[-1])[0],
                                                      "alt_msl_m": None, "alt_rel_m": None, "yaw_deg": None,
                                                      "groundspeed_m_s": None})}


@pytest.mark.slow
@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                    reason=f"{CHROMIUM} is absent: install Debian's chromium (apt-get install chromium)")
@pytest.mark.timeout(60)
def test_browser_shows_every_vehicle_of_a_fleet_with_its_task_and_route(filled, tmp_path):
    api, out = filled
    _add_second_rover(api.store, out)
    ready = READY.replace("'copter,rover'", "'copter,rover,rover2'")
    with Chromium(tmp_path / "profile", width=1280, height=900) as browser:
        browser.navigate(api.url + "/dashboard")
        browser.wait_for(ready)
        dom = browser.dom()
        rover2 = _section(dom, 'data-vehicle="rover2"')
        assert 'data-field="task-status">driving<' in rover2 and "0.74 km" in rover2
        assert 'data-field="task-status">approximate<' in _section(dom, 'data-vehicle="rover"')
        img = np.asarray(Image.open(browser.screenshot(tmp_path / "fleet.png")).convert("RGB")).astype(int)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        cyan = (r < 60) & (abs(g - 0xA3) < 35) & (abs(b - 0xC4) < 35)  # the second rover's route
        assert cyan[60:, 420:].sum() > 300, "the second rover's route is not drawn"
