"""The daemon's parts alone, each with fakes of its collaborators (no link, no simulator, no daemon)."""

from __future__ import annotations

import asyncio
import json
import math
import types

import numpy as np
import pytest

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem
from gcs.daemon.context import Context
from gcs.daemon.imagery import ImageryPipeline
from gcs.daemon.route import RoverRouter
from gcs.daemon.survey import SurveyCoordinator
from gcs.daemon.types import (
    VEHICLE_TYPE_QUAD,
    VEHICLE_TYPE_ROVER,
    FrameOutcome,
    RoadSnapshot,
    RoutePlan,
    SurveyJob,
)
from gcs.daemon.vehicles import AgentHooks, VehicleAgent
from gcs.journal import MissionRow
from gcs.settings import Settings
from gcs.store import StateStore, VehicleStatus

START, GOAL = (149.1600, -35.3600), (149.1620, -35.3610)
ROUTE = (START, (149.1610, -35.3600), GOAL)


class FakeVehicle:
    """An ``autopilot_bridge`` vehicle as far as the parts use it: state, modes, missions."""

    def __init__(self, *, mode: str = "HOLD", armed: bool = False, mission=()):
        self.state = types.SimpleNamespace(mode=mode, armed=armed, lon_deg=math.nan, lat_deg=math.nan,
                                           groundspeed_m_s=0.0)
        self.mission = list(mission)
        self.calls: list[tuple] = []

    async def set_mode(self, mode, **kw):
        self.calls.append(("mode", mode))
        self.state.mode = mode

    async def set_current(self, seq):
        self.calls.append(("current", seq))

    async def arm_when_ready(self, **kw):
        self.calls.append(("arm", kw.get("mode")))
        self.state.armed = True

    async def command_long(self, command, *params):
        self.calls.append(("command", command))

    async def upload_mission(self, items, on_wait=None):
        self.calls.append(("upload", len(items)))
        self.mission = list(items)

    async def download_mission(self):
        self.calls.append(("download",))
        return list(self.mission)


class FakeAgent:
    """A vehicle agent: a vehicle, its status, and the uploads it was asked for."""

    def __init__(self, vehicle=None, status: VehicleStatus | None = None):
        self.vehicle = vehicle
        self._status = status
        self.uploads: list[tuple] = []

    def status(self):
        return self._status

    async def wait_vehicle(self):
        return self.vehicle

    async def wait_position(self, timeout_s: float = 10.0):
        return self._status

    async def upload_mission(self, vehicle, items, *, vehicle_type, survey=None):
        self.uploads.append((vehicle, tuple(items), vehicle_type, survey))
        await vehicle.upload_mission(list(items))


class FakeReplanner:
    def __init__(self, finished: bool = True):
        self.done = finished
        self.asked: list[tuple] = []

    def finished(self):
        return self.done

    def request_flight_replan(self, start, snapshot, **kw):
        self.asked.append((start, snapshot))


class FakeRouteStages:
    def __init__(self, plan: RoutePlan):
        self.plan = plan
        self.asked: list[tuple] = []

    def plan_route(self, snapshot, start, goal):
        self.asked.append((snapshot, start, goal))
        return self.plan


def _ctx(tmp_path, **kw) -> Context:
    return Context(Settings(out_dir=tmp_path, rover_goal_lonlat=GOAL, rover_start_lonlat=START, **kw), StateStore())


def _snap(frames: int = 5) -> RoadSnapshot:
    return RoadSnapshot(np.ones((4, 4), bool), None, frames)


def _router(tmp_path, plan: RoutePlan, vehicle=None, finished=True, **kw):
    ctx = _ctx(tmp_path, **kw)
    rover = FakeAgent(vehicle, VehicleStatus(name="rover", lon_deg=START[0], lat_deg=START[1], alt_msl_m=584.0))
    replanner = FakeReplanner(finished)
    router = RoverRouter(ctx, FakeRouteStages(plan), rover, replanner=replanner, images_pending=lambda: 0)
    return ctx, router, rover, replanner


# -- the router ----------------------------------------------------------------------------------

async def test_the_router_pushes_a_route_through_the_rovers_agent_and_starts_it(tmp_path) -> None:
    plan = RoutePlan("exact", ROUTE, length_m=180.0, planner="network")
    vehicle = FakeVehicle()
    ctx, router, rover, replanner = _router(tmp_path, plan, vehicle)
    router.set_snapshot(_snap())
    assert ctx.store.snapshot.pipeline.map_frames == 5
    await router.plan_and_push()
    p = ctx.store.snapshot.pipeline
    assert p.route_status == "driving" and p.route_length_m == 180.0 and router.last_status == "exact"
    (_, items, vtype, _), = rover.uploads
    assert vtype == VEHICLE_TYPE_ROVER and len(items) == 3  # home + the two vertices after the rover's own
    assert (items[0].y, items[0].x, items[0].z) == (START[0], START[1], 584.0)  # home: the rover, its altitude
    assert [(it.y, it.x) for it in items[1:]] == list(ROUTE[1:])
    assert router.uploaded_route == items
    assert vehicle.calls[-3:] == [("current", 1), ("mode", "AUTO"), ("arm", "AUTO")]
    history = [json.loads(line) for line in (tmp_path / "route_history.jsonl").read_text().splitlines()]
    assert [h["items_lonlat"] for h in history] == [[list(ll) for ll in ROUTE[1:]]]
    assert (tmp_path / "rover_route.waypoints").is_file() and "route.geojson" in ctx.store.snapshot.artifacts
    assert replanner.asked == []  # an exact route: nothing more to map
    await router.plan_and_push()  # the same route again: not uploaded twice
    assert len(rover.uploads) == 1


async def test_the_router_asks_for_a_flight_only_once_the_survey_is_over(tmp_path) -> None:
    plan = RoutePlan("unreachable", reason="no road path")
    ctx, router, rover, replanner = _router(tmp_path, plan, FakeVehicle(), finished=False)
    snap = _snap()
    router.set_snapshot(snap)
    await router.plan_and_push()
    assert ctx.store.snapshot.pipeline.route_status == "unreachable" and replanner.asked == []
    replanner.done = True
    await router.plan_and_push()
    assert replanner.asked == [(START, snap)] and rover.uploads == []


async def test_a_refused_route_is_not_pushed_and_holds_a_driving_rover(tmp_path) -> None:
    vehicle = FakeVehicle()
    ctx, router, rover, _ = _router(tmp_path, RoutePlan("exact", ROUTE, length_m=180.0), vehicle)
    router.set_snapshot(_snap())
    await router.plan_and_push()
    assert ctx.store.snapshot.pipeline.route_status == "driving" and vehicle.state.mode == "AUTO"
    router.stages.plan = RoutePlan("exact", ROUTE, length_m=180.0, refused="rrt route refused: off the road")
    await router.plan_and_push()
    p = ctx.store.snapshot.pipeline
    assert (p.route_status, p.route_reason) == ("refused", "rrt route refused: off the road")
    assert vehicle.state.mode == "HOLD" and router.uploaded_route is None and len(rover.uploads) == 1
    assert router.last_status == "refused"


async def test_a_rebooted_rover_drives_its_route_again_and_a_finished_survey_maps_further(tmp_path) -> None:
    ctx, router, rover, replanner = _router(tmp_path, RoutePlan("approximate", ROUTE, length_m=90.0), FakeVehicle())
    router.set_snapshot(_snap())
    await router.plan_and_push()
    vehicle = FakeVehicle()  # the rover after its reboot: disarmed, in HOLD
    await router.rebooted(vehicle)
    assert vehicle.calls == [("current", 1), ("mode", "AUTO"), ("arm", "AUTO")]
    assert ctx.store.snapshot.pipeline.route_status == "driving"
    router.survey_flight_done()  # driving an approximate route when the flight ends: map further
    assert replanner.asked[-1][0] == START
    router.restore(None, None)
    vehicle.calls.clear()
    await router.rebooted(vehicle)  # no route sent: nothing to drive
    assert vehicle.calls == []


# -- a vehicle agent -----------------------------------------------------------------------------

def _items(n: int, lat0: float = -35.36) -> tuple[MissionItem, ...]:
    home = MissionItem(seq=0, command=int(MavCmd.NAV_WAYPOINT), frame=int(MavFrame.GLOBAL), x=lat0, y=149.16)
    return (home, *(MissionItem(seq=i, command=int(MavCmd.NAV_WAYPOINT), x=lat0 + 1e-4 * i, y=149.16, z=10.0)
                    for i in range(1, n + 1)))


class FakeLog:
    def __init__(self):
        self.records: list[tuple] = []

    async def record_pending(self, name, items, *, vehicle_type, survey):
        self.records.append(("pending", name, len(items)))

    async def record_mission(self, name, items, *, vehicle_type, survey):
        self.records.append(("uploaded", name, len(items)))


async def test_an_agent_journals_its_uploads_and_skips_one_the_vehicle_holds(tmp_path) -> None:
    log = FakeLog()
    agent = VehicleAgent(_ctx(tmp_path), "rover", None, mission="rover_route", mission_log=log)
    vehicle, items = FakeVehicle(), _items(3)
    await agent.upload_mission(vehicle, items, vehicle_type=VEHICLE_TYPE_ROVER)
    assert log.records == [("pending", "rover_route", 4), ("uploaded", "rover_route", 4)]
    assert vehicle.mission == list(items)
    await agent.upload_mission(vehicle, items, vehicle_type=VEHICLE_TYPE_ROVER)  # held already (verified)
    assert [c[0] for c in vehicle.calls] == ["upload", "download"] and len(log.records) == 2
    assert "rover_route: the rover holds this mission already" in agent.ctx.store.snapshot.notes[-1]


async def test_an_agent_restores_a_mission_replaced_on_its_vehicle_and_says_so(tmp_path) -> None:
    restored: list[str] = []
    ctx = _ctx(tmp_path)
    agent = VehicleAgent(ctx, "rover", None, mission="rover_route",
                         hooks=AgentHooks(mission_restored=restored.append))
    ours = _items(3)
    agent.restore(MissionRow("rover_route", ours, VEHICLE_TYPE_ROVER, None, True), None, resume_seq=2)
    vehicle = FakeVehicle(mission=_items(5, lat0=-35.37))  # another GCS uploaded its own
    await agent.verify_mission(vehicle, "connected")
    assert vehicle.mission == list(ours) and ("current", 2) in vehicle.calls
    assert restored == ["connected"] and ctx.fault_counts["missions_restored"] == 1
    await agent.verify_mission(vehicle, "link regained")  # held now: verified, nothing uploaded
    assert ctx.fault_counts["missions_verified"] == 1 and restored == ["connected"]
    assert [c[0] for c in vehicle.calls].count("upload") == 1
    vehicle.mission = list(_items(1))  # lost in a reboot: restored, but the reboot hook tells the rest
    await agent.verify_mission(vehicle, "after a reboot")
    assert vehicle.mission == list(ours) and ctx.fault_counts["missions_restored"] == 2 and restored == ["connected"]


async def test_an_agent_adopts_the_upload_a_crash_cut_short_of_its_journal(tmp_path) -> None:
    adopted: list = []
    log = FakeLog()
    ctx = _ctx(tmp_path)
    agent = VehicleAgent(ctx, "rover", None, mission="rover_route", mission_log=log,
                         hooks=AgentHooks(mission_adopted=adopted.append))
    new = _items(4)
    agent.restore(MissionRow("rover_route", _items(2), VEHICLE_TYPE_ROVER, None, True),
                  MissionRow("rover_route", new, VEHICLE_TYPE_ROVER, None, False))
    await agent.verify_mission(FakeVehicle(mission=new), "connected")
    assert adopted == [new] and log.records == [("uploaded", "rover_route", 5)]
    assert "rover_route" in ctx.store.snapshot.missions


# -- the survey coordinator ----------------------------------------------------------------------

SURVEY = {"polygon_lonlat": [(149.159, -35.359), (149.163, -35.359), (149.163, -35.362), (149.159, -35.362)]}


class FakeSurveyStages:
    ground_msl_m = None

    def __init__(self):
        self.asked: list[dict] = []

    def plan_survey(self, start, goal, **kw):
        self.asked.append(dict(kw, start=start, goal=goal))
        return SurveyJob(items=_items(6), survey=SURVEY, summary={"connected": True})


async def test_the_survey_flies_from_the_copters_home_and_tells_when_the_flight_is_done(tmp_path) -> None:
    ctx = _ctx(tmp_path, copter_url="tcp:127.0.0.1:1")
    home = (149.1590, -35.3590)
    copter = FakeAgent(FakeVehicle(mode="STABILIZE"), VehicleStatus(name="copter", lon_deg=home[0],
                                                                   lat_deg=home[1], alt_msl_m=584.0))
    done: list[bool] = []
    stages = FakeSurveyStages()
    survey = SurveyCoordinator(ctx, stages, copter, rover_lonlat=lambda: START,
                               on_flight_done=lambda: done.append(True))
    await survey.fly(None, ())
    (ask,) = stages.asked
    assert (ask["start"], ask["goal"], ask["home_lonlat"], ask["home_alt_msl_m"]) == (START, GOAL, home, 584.0)
    assert stages.ground_msl_m == 584.0
    (_, items, vtype, plan_survey), = copter.uploads
    assert vtype == VEHICLE_TYPE_QUAD and len(items) == 7 and plan_survey == SURVEY
    assert (tmp_path / "survey.plan").is_file() and ctx.store.snapshot.pipeline.survey_status == "flying"
    assert [c for c in copter.vehicle.calls if c[0] != "upload"] == [
        ("mode", "GUIDED"), ("arm", "GUIDED"), ("mode", "AUTO"), ("command", 300)]
    survey.copter_status(VehicleStatus(name="copter", armed=True, alt_rel_m=60.0, mission_seq=3, mission_total=7))
    assert done == [] and ctx.store.snapshot.pipeline.survey_status == "flying"
    survey.copter_status(VehicleStatus(name="copter", armed=True, alt_rel_m=60.0, mission_seq=6, mission_total=7))
    assert done == [True] and ctx.store.snapshot.pipeline.survey_status == "done" and survey.finished()


# -- the imagery pipeline ------------------------------------------------------------------------

class FakeImageryStages:
    def __init__(self, outcomes):
        self.outcomes = outcomes

    async def watch_images(self, folder, stop):
        for o in self.outcomes:
            yield o

    def write_outputs(self, out_dir):
        (out_dir / "mosaic.png").write_bytes(b"png")
        return {"mosaic.png": out_dir / "mosaic.png"}, 1.5, RoadSnapshot(np.ones((2, 2), bool), None, 2,
                                                                          stretches={"passable": 3})

    def placements(self):
        return [("a.jpg", "registered", {}, None)]


class FakeFrameJournal:
    def __init__(self):
        self.frames: list[str] = []
        self.placements: list = []

    async def record_frame(self, outcome):
        self.frames.append(outcome.name)

    async def record_placements(self, placements):
        self.placements.append(placements())


@pytest.mark.timeout(20)
async def test_the_imagery_counts_journals_and_hands_on_its_snapshots(tmp_path) -> None:
    ctx = Context(Settings(out_dir=tmp_path / "out", images_dir=tmp_path / "images", outputs_every_frames=2,
                           outputs_min_interval_s=0.05), StateStore())
    ctx.settings.out_dir.mkdir()
    outcomes = [FrameOutcome("a.jpg", "registered"), FrameOutcome("b.jpg", "rejected", "jpeg: truncated"),
                FrameOutcome("a.jpg", "duplicate", "a second file under a placed name"),
                FrameOutcome("c.jpg", "geotag")]
    journal, snaps = FakeFrameJournal(), []
    imagery = ImageryPipeline(ctx, FakeImageryStages(outcomes), journal=journal, on_snapshot=snaps.append)
    await imagery.run_watch()
    p = ctx.store.snapshot.pipeline
    assert journal.frames == ["a.jpg", "b.jpg", "c.jpg"]  # the duplicate is told, not journaled
    assert (p.images_ingested, p.frames_registered, p.frames_geotag, p.images_rejected_total) == (2, 1, 1, 1)
    outputs = asyncio.create_task(imagery.run_outputs())  # two placed frames: outputs due
    for _ in range(200):
        if snaps:
            break
        await asyncio.sleep(0.01)
    ctx.stop.set()
    await asyncio.wait_for(outputs, 5)
    assert len(snaps) == 1 and snaps[0].frames == 2 and ctx.store.snapshot.pipeline.road_km == 1.5
    assert journal.placements == [[("a.jpg", "registered", {}, None)]]
    assert ctx.store.snapshot.pipeline.stretches == {"passable": 3} and "mosaic.png" in ctx.store.snapshot.artifacts


class FakeFleetImageryStages(FakeImageryStages):
    """Two copters' folders: each yields its own frames, named by its prefix; latencies kept per image."""

    def __init__(self):
        super().__init__([])
        self.watched: list = []

    async def watch_images(self, folder, stop, source=""):
        self.watched.append((folder.name, source))
        for i in range(2):
            yield FrameOutcome(f"{source}IMG_{i:05d}.jpg", "registered")

    def image_latencies_s(self):
        return [0.1 * k for k in range(1, 11)]  # 0.1 .. 1.0 s


async def test_the_imagery_watches_every_copters_folder_into_one_map_and_publishes_its_latency(tmp_path) -> None:
    s = Settings(out_dir=tmp_path / "out", images_dir=tmp_path / "img",
                 copters=[{"link": "tcp:127.0.0.1:1"}, {"link": "tcp:127.0.0.1:2", "images_dir": str(tmp_path / "b")}])
    ctx = Context(s, StateStore())
    stages = FakeFleetImageryStages()
    imagery = ImageryPipeline(ctx, stages)
    # the first copter's folder has no prefix (as with one copter), the second's names are copter2/...
    assert imagery.folders == {"": tmp_path / "img" / "copter", "copter2/": tmp_path / "b"}
    for source in imagery.folders:
        await imagery.run_watch(source)
    assert stages.watched == [("copter", ""), ("b", "copter2/")]
    assert ctx.store.snapshot.pipeline.images_ingested == 4 and ctx.store.snapshot.pipeline.frames_registered == 4
    imagery.publish_latency()
    p = ctx.store.snapshot.pipeline
    # linear-interpolated percentiles of 0.1..1.0: the 50th between 0.5 and 0.6, the 95th between 0.9 and 1.0
    assert (p.image_latency_p50_s, p.image_latency_p95_s) == (0.55, 0.955)


# -- the structure -------------------------------------------------------------------------------

def test_the_parts_import_no_part_above_them() -> None:
    """Only the composition root imports the parts; a part imports lower modules (and no
    ``if TYPE_CHECKING:`` import of another part)."""
    import ast
    import pathlib

    import gcs.daemon

    folder = pathlib.Path(gcs.daemon.__file__).parent
    may_import = {"context": set(), "types": set(), "resume": {"context"}, "imagery": {"context", "types"},
                  "survey": {"context", "types"},
                  "route": {"context", "types", "route_plan", "make_way", "router_parts"},
                  "make_way": set(), "router_parts": {"types"}, "vehicles": {"context", "types", "resume"}}
    for part, allowed in may_import.items():
        tree = ast.parse((folder / f"{part}.py").read_text())
        imported = {n.module.split(".")[2] for n in ast.walk(tree)
                    if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("gcs.daemon.")}
        assert imported <= allowed, (part, imported - allowed)


def test_a_road_snapshot_travels_to_the_planning_worker_packed_and_comes_back_the_same() -> None:
    """RoadSnapshot pickles with its rasters 8 pixels a byte (the planning worker gets one per route):
    the copy has the same rasters, bit for bit, shapes that are not multiples of 8 included, and the
    other fields; the pickle is a fraction of the bool rasters' size."""
    import pickle

    from gcs.daemon.types import RoadSnapshot

    rng = np.random.default_rng(3)
    road = rng.random((997, 1301)) < 0.3
    known = rng.random((997, 1301)) < 0.7
    snap = RoadSnapshot(road, None, 17, ((149.0, -35.0), (149.1, -35.0)), known, stretches={"passable": 4},
                        unknown_lonlat=((149.05, -35.05),))
    blob = pickle.dumps(snap)
    back = pickle.loads(blob)
    assert back.road.dtype == bool and np.array_equal(back.road, road) and np.array_equal(back.known, known)
    assert (back.frames, back.mapped_lonlat, back.stretches, back.unknown_lonlat) == (
        17, snap.mapped_lonlat, {"passable": 4}, ((149.05, -35.05),))
    assert not back.road.flags.writeable
    assert len(blob) < (road.nbytes + known.nbytes) / 6
    alone = pickle.loads(pickle.dumps(RoadSnapshot(road[:5, :3], None, 1)))
    assert alone.known is None and np.array_equal(alone.road, road[:5, :3])
