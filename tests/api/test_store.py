"""StateStore: immutable versioned snapshots, thread-safe writers, async subscribers."""

from __future__ import annotations

import asyncio
import dataclasses
import threading

import pytest

from gcs.store import GcsState, PipelineStatus, StateStore, StoreClosed, VehicleStatus


def test_snapshots_are_immutable_and_versioned():
    ticks = iter(range(100, 200))
    store = StateStore(clock=lambda: float(next(ticks)))
    s0 = store.snapshot
    s1 = store.update_pipeline(images_ingested=2)
    s2 = store.count_rejected("no GPS EXIF")
    assert (s0.version, s1.version, s2.version) == (0, 1, 2)
    assert (s1.updated_at, s2.updated_at) == (100.0, 101.0)
    assert s0.pipeline.images_ingested == 0 and s1.pipeline.images_ingested == 2
    assert dict(s1.pipeline.images_rejected) == {} and dict(s2.pipeline.images_rejected) == {"no GPS EXIF": 1}
    with pytest.raises(dataclasses.FrozenInstanceError):
        s2.version = 9
    with pytest.raises(TypeError):
        s2.pipeline.images_rejected["x"] = 1
    with pytest.raises(TypeError):
        s2.vehicles["copter"] = VehicleStatus(name="copter")
    with pytest.raises(TypeError):
        store.update(lambda s: "not a state")
    assert store.snapshot is s2


def test_vehicle_from_bridge_state_and_progress():
    @dataclasses.dataclass
    class FakeState:  # the attribute names of autopilot_bridge's VehicleState
        lat_deg: float = -35.0
        lon_deg: float = 149.0
        alt_msl_m: float = 600.0
        alt_rel_m: float = 16.0
        yaw_deg: float = 90.0
        groundspeed_m_s: float = 4.0
        mode: str = "AUTO"
        armed: bool = True
        gps_fix_type: int = 3
        satellites: int = 10
        battery_pct: float = 87.0
        mission_seq: int = 6
        mission_total: int = 6
        last_heartbeat_age_s: float = 7.5
        link_loss_pct: float = 0.0

    v = VehicleStatus.from_state("rover", FakeState(), kind="rover", sysid=2)
    assert (v.mode, v.armed, v.lat_deg, v.satellites) == ("AUTO", True, -35.0, 10)
    assert v.connected is False  # heartbeat 7.5 s old
    assert v.mission_progress_pct == 100.0  # on the last item: MISSION_CURRENT.total excludes home
    assert VehicleStatus(name="x", mission_seq=1, mission_total=5).mission_progress_pct == 20.0
    assert VehicleStatus(name="x", mission_seq=0, mission_total=5).mission_progress_pct == 0.0
    assert VehicleStatus(name="x", mission_seq=9, mission_total=5).mission_progress_pct == 100.0  # clamped
    assert VehicleStatus(name="x", mission_seq=1, mission_total=1).mission_progress_pct == 100.0
    assert VehicleStatus(name="x").mission_progress_pct is None


def test_concurrent_writers_lose_no_update():
    store = StateStore()

    def work() -> None:
        for _ in range(200):
            store.update(lambda s: dataclasses.replace(
                s, pipeline=dataclasses.replace(s.pipeline, images_ingested=s.pipeline.images_ingested + 1)))

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert store.snapshot.pipeline.images_ingested == 800
    assert store.snapshot.version == 800


async def test_subscribe_yields_current_then_latest_and_ends_on_close():
    store = StateStore()
    store.note("a")
    seen: list[GcsState] = []

    async def reader() -> None:
        async for state in store.subscribe():
            seen.append(state)
            await asyncio.sleep(0.05)  # a slow reader

    task = asyncio.create_task(reader())
    await asyncio.sleep(0.01)
    for i in range(5):  # published while the reader sleeps: only the latest is delivered
        store.update_pipeline(images_ingested=i + 1)
    await asyncio.sleep(0.1)
    # an update from another thread wakes this loop's subscriber
    threading.Thread(target=store.update_pipeline, kwargs={"road_km": 2.5}).start()
    await asyncio.sleep(0.1)
    store.close()
    await asyncio.wait_for(task, 2.0)
    versions = [s.version for s in seen]
    assert versions == [1, 6, 7]
    assert seen[1].pipeline.images_ingested == 5 and seen[2].pipeline.road_km == 2.5
    with pytest.raises(StoreClosed):
        store.note("late")


async def test_wait_for_predicate_and_timeout():
    store = StateStore()

    async def later() -> None:
        await asyncio.sleep(0.02)
        store.update_pipeline(route_status="planning")
        await asyncio.sleep(0.02)
        store.update_pipeline(route_status="ok")

    task = asyncio.create_task(later())
    state = await store.wait_for(lambda s: s.pipeline.route_status == "ok", timeout=2.0)
    assert state.version == 2
    await task
    with pytest.raises(TimeoutError):
        await store.wait_for(lambda s: s.pipeline.replans > 0, timeout=0.05)
    assert isinstance(store.snapshot.pipeline, PipelineStatus)
