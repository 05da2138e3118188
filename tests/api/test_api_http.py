"""The status API over real HTTP against uvicorn on 127.0.0.1."""

from __future__ import annotations

import io
import json
import math

import numpy as np
from PIL import Image
from pymavlink import mavwp

from autopilot_bridge.missionfile import MissionFile, parse_plan, parse_waypoints
from autopilot_bridge.types import MissionItem
from gcs.store import VehicleStatus

HOME = MissionItem(seq=0, command=16, frame=0, current=1, x=-35.363261, y=149.16523, z=584.0)
SURVEY_BODY = (
    MissionItem(seq=1, command=22, frame=3, x=-35.363261, y=149.16523, z=60.0),
    MissionItem(seq=2, command=16, frame=3, x=-35.3620, y=149.1650, z=60.0),
    MissionItem(seq=3, command=206, frame=2, param1=25.0, param3=1.0),
    MissionItem(seq=4, command=16, frame=3, x=-35.3610, y=149.1650, z=60.0),
    MissionItem(seq=5, command=16, frame=3, x=-35.3610, y=149.1660, z=60.0),
    MissionItem(seq=6, command=206, frame=2, param1=0.0, param3=1.0),
    MissionItem(seq=7, command=20, frame=2),
)
SURVEY = MissionFile(items=(HOME,) + SURVEY_BODY, vehicle_type=2)
SURVEY_PARAMS = {"polygon_lonlat": [(149.1649, -35.3621), (149.1661, -35.3621), (149.1661, -35.3609)],
                 "angle_deg": 0.0, "alt_m": 60.0, "trigger_distance_m": 25.0, "lane_spacing_m": 40.0}


def _error(r, status: int, kind: str, *words: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert body["status"] == status and body["error"] == kind
    for w in words:
        assert w in body["detail"], body
    return body


def test_status_and_vehicles_reflect_the_store(api):
    r = api.client.get("/status")
    assert r.status_code == 200
    assert r.json()["version"] == 0 and r.json()["vehicles"] == {}
    api.store.set_vehicle(VehicleStatus(name="copter", kind="copter", sysid=1, connected=True, mode="AUTO",
                                        armed=True, lat_deg=-35.36, lon_deg=149.16, alt_rel_m=60.0,
                                        mission_seq=4, mission_total=10, last_heartbeat_age_s=0.4,
                                        link_loss_pct=12.5))
    api.store.set_vehicle(VehicleStatus(name="rover", kind="rover", sysid=2))
    api.store.update_pipeline(images_ingested=7, frames_registered=5, frames_geotag=1, road_km=1.25,
                              route_status="planning")
    api.store.count_rejected("no GPS EXIF", 2)
    api.store.count_rejected("blurred")
    body = api.client.get("/status").json()
    assert body["version"] == 5
    copter = body["vehicles"]["copter"]
    assert copter["mode"] == "AUTO" and copter["armed"] is True
    assert copter["link"] == {"connected": True, "last_heartbeat_age_s": 0.4, "link_loss_pct": 12.5, "url": None}
    assert copter["position"]["lat_deg"] == -35.36 and copter["position"]["alt_rel_m"] == 60.0
    assert copter["mission"] == {"seq": 4, "total": 10, "progress_pct": 40.0}
    assert body["vehicles"]["rover"]["position"] is None and body["vehicles"]["rover"]["link"]["connected"] is False
    p = body["pipeline"]
    assert (p["images_ingested"], p["images_rejected"], p["frames_registered"], p["frames_geotag"]) == (7, 3, 5, 1)
    assert p["images_rejected_by_reason"] == {"no GPS EXIF": 2, "blurred": 1}
    assert p["road_km"] == 1.25 and p["route_status"] == "planning"
    names = [v["name"] for v in api.client.get("/vehicles").json()]
    assert names == ["copter", "rover"]
    assert api.client.get("/vehicles/rover").json()["sysid"] == 2
    _error(api.client.get("/vehicles/plane"), 404, "not_found", "'plane'", "copter, rover")


def test_mission_exports_load_in_our_reader_and_pymavlink(api, tmp_path):
    api.store.set_mission("survey", SURVEY, survey=SURVEY_PARAMS)
    listing = api.client.get("/missions").json()
    assert listing == [{"name": "survey", "items": 8, "fence_items": 0, "rally_items": 0,
                        "waypoints_url": "/mission/survey.waypoints", "plan_url": "/mission/survey.plan"}]
    r = api.client.get("/mission/survey.waypoints")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    assert 'filename="survey.waypoints"' in r.headers["content-disposition"]
    assert r.content.startswith(b"QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3632610\t149.1652300\t584.000000\t1\n")
    got = parse_waypoints(r.text)
    path = tmp_path / "survey.waypoints"
    path.write_bytes(r.content)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(SURVEY.items)
    for it in SURVEY.items[1:]:
        w = loader.wp(it.seq)
        assert (w.command, w.frame, w.param1, w.param3) == (it.command, it.frame, it.param1, it.param3)
        assert math.isclose(w.x, it.x, abs_tol=1e-8) and math.isclose(w.y, it.y, abs_tol=1e-8) and w.z == it.z
        assert got.items[it.seq].command == it.command

    r = api.client.get("/mission/survey.plan")
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    plan = r.json()
    assert plan["fileType"] == "Plan" and plan["mission"]["vehicleType"] == 2
    kinds = [(i["type"], i.get("complexItemType")) for i in plan["mission"]["items"]]
    assert kinds == [("SimpleItem", None), ("SimpleItem", None), ("ComplexItem", "survey"), ("SimpleItem", None)]
    flat = parse_plan(r.text)
    assert [(it.seq, it.command) for it in flat.items] == [(it.seq, it.command) for it in SURVEY.items]


def test_mission_errors(api):
    _error(api.client.get("/mission/rover_route.waypoints"), 409, "conflict", "rover_route", "not planned yet")
    api.store.update_pipeline(route_status="unreachable", route_reason="goal cut off by debris")
    _error(api.client.get("/mission/rover_route.plan"), 409, "conflict", "unreachable", "debris")
    _error(api.client.get("/mission/boat.plan"), 404, "not_found", "'boat'", "survey")
    _error(api.client.get("/mission/survey.kml"), 422, "invalid_request", ".waypoints", ".plan")
    _error(api.client.get("/mission/survey"), 422, "invalid_request", "'survey'")


def _png_bytes() -> bytes:
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[5:15, 10:20] = (255, 128, 0)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


def test_artifacts_served_once_written(api, tmp_path):
    _error(api.client.get("/mosaic.png"), 409, "conflict", "mosaic.png", "not been produced")
    png = tmp_path / "mosaic.png"
    png.write_bytes(_png_bytes())
    api.store.set_artifact("mosaic.png", png)
    geo = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": [[149.16, -35.36], [149.17, -35.37]]}}]}
    api.store.set_artifact("route.geojson", json.dumps(geo).encode())
    r = api.client.get("/mosaic.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(r.content))), np.asarray(Image.open(png)))
    r = api.client.get("/route.geojson")
    assert r.headers["content-type"] == "application/geo+json" and r.json() == geo
    assert api.client.get("/status").json()["artifacts"] == {"mosaic.png": "/mosaic.png", "route.geojson": "/route.geojson"}
    api.store.set_artifact("roads.png", tmp_path / "gone.png")
    _error(api.client.get("/roads.png"), 409, "conflict", "gone.png")


def test_bad_requests_get_clear_errors(api):
    _error(api.client.get("/events", params={"since": "abc"}), 422, "invalid_request", "since")
    _error(api.client.get("/events", params={"keepalive_s": "0"}), 422, "invalid_request", "keepalive_s")
    _error(api.client.get("/events", headers={"Last-Event-ID": "x1"}), 422, "invalid_request", "Last-Event-ID")
    _error(api.client.get("/no/such/thing"), 404, "not_found", "/no/such/thing")
    r = api.client.post("/status", headers=api.auth)
    assert r.status_code == 405 and r.json()["error"] == "method_not_allowed"


class _Services:
    def __init__(self):
        self.replans: list[str] = []

    async def request_replan(self, reason: str) -> None:
        self.replans.append(reason)


def test_actions_need_services_and_closed_store_is_503(make_api):
    plain = make_api()
    _error(plain.client.post("/route/replan", headers=plain.auth), 503, "unavailable", "no GCS daemon")
    services = _Services()
    live = make_api(services=services)
    r = live.client.post("/route/replan", params={"reason": "operator"}, headers=live.auth)
    assert r.status_code == 202 and r.json() == {"accepted": True, "detail": "replan requested: operator"}
    assert services.replans == ["operator"]
    live.store.close()
    _error(live.client.get("/status"), 503, "unavailable", "stopped")
    _error(live.client.get("/mission/survey.plan"), 503, "unavailable")


class _StretchServices:
    """A daemon's stretch verdicts over a real PassabilityMap (a 40 m prior road)."""

    def __init__(self):
        import numpy as np

        from gcs.roads.passability import PassabilityMap

        self.pm = PassabilityMap([(np.array([[0.0, 0.0], [400.0, 0.0]]), 6.0)], 0.1, model=False)

    async def set_stretch_state(self, stretch_id: int, state: str | None) -> None:
        self.pm.set_override(stretch_id, state)


def test_operator_sets_a_stretch_verdict(make_api):
    services = _StretchServices()
    api = make_api(services=services)
    _error(api.client.post("/stretches/2", params={"state": "blocked"}), 401, "unauthorized")
    r = api.client.post("/stretches/2", params={"state": "blocked"}, headers=api.auth)
    assert r.status_code == 202 and r.json()["detail"] == "road stretch 2: blocked"
    assert [s.state for s in services.pm.states()] == ["unknown", "unknown", "blocked", "unknown", "unknown"]
    r = api.client.post("/stretches/2", params={"state": "auto"}, headers=api.auth)
    assert r.status_code == 202 and services.pm.states()[2].state == "unknown" and not services.pm.overrides
    _error(api.client.post("/stretches/99", params={"state": "passable"}, headers=api.auth), 404, "not_found",
           "no road stretch 99")
    _error(api.client.post("/stretches/1", params={"state": "open"}, headers=api.auth), 422, "invalid_request")
    plain = make_api()
    _error(plain.client.post("/stretches/1", params={"state": "passable"}, headers=plain.auth), 503, "unavailable")


def _read_events(lines, n: int) -> list[dict]:
    events, current = [], {}
    for line in lines:
        if line == "":
            if current:
                events.append(current)
                current = {}
                if len(events) == n:
                    return events
            continue
        if line.startswith(":"):
            continue
        key, _, value = line.partition(":")
        current[key] = value.lstrip(" ")
    return events


def test_events_stream_store_updates(api):
    api.store.note("started")
    with api.client.stream("GET", "/events") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        lines = r.iter_lines()
        first = _read_events(lines, 2)
        assert first[0] == {"retry": "2000"}
        assert first[1]["event"] == "status" and first[1]["id"] == "1"
        assert json.loads(first[1]["data"])["notes"] == ["started"]
        api.store.update_pipeline(route_status="ok", route_length_m=812.5)
        nxt = _read_events(lines, 1)[0]
        data = json.loads(nxt["data"])
        assert nxt["id"] == "2" and data["version"] == 2
        assert data["pipeline"]["route_status"] == "ok" and data["pipeline"]["route_length_m"] == 812.5
    # resuming from a known version skips what was already seen
    api.store.note("third")
    with api.client.stream("GET", "/events", headers={"Last-Event-ID": "2"}) as r:
        lines = r.iter_lines()
        ev = _read_events(lines, 2)[1]
        assert ev["id"] == "3" and json.loads(ev["data"])["notes"] == ["started", "third"]
    # an id newer than the store (the daemon restarted) starts over with the current state
    with api.client.stream("GET", "/events", headers={"Last-Event-ID": "999"}) as r:
        lines = r.iter_lines()
        assert _read_events(lines, 2)[1]["id"] == "3"
        api.store.close()
        assert _read_events(lines, 1)[0]["event"] == "closed"


def test_keepalive_comments_while_idle(api):
    with api.client.stream("GET", "/events", params={"keepalive_s": "0.05"}) as r:
        lines = r.iter_lines()
        seen = [next(lines) for _ in range(8)]
    assert ": keepalive" in seen
