"""Pydantic response models: the HTTP edge only (the store holds frozen dataclasses)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from gcs.store import ARTIFACTS, GcsState, PipelineStatus, TaskStatus, VehicleStatus

__all__ = [
    "AcceptedModel",
    "StretchVerdict",
    "ErrorModel",
    "LinkModel",
    "MissionProgressModel",
    "MissionSummaryModel",
    "PipelineModel",
    "PositionModel",
    "StatusModel",
    "TaskModel",
    "VehicleModel",
    "error_responses",
    "mission_summaries",
    "pipeline_model",
    "status_model",
    "task_model",
    "vehicle_model",
]


class LinkModel(BaseModel):
    """Link health of one vehicle."""

    connected: bool
    last_heartbeat_age_s: float | None = None
    link_loss_pct: float | None = None
    url: str | None = None


class PositionModel(BaseModel):
    """Last known position (WGS84)."""

    lat_deg: float
    lon_deg: float
    alt_msl_m: float | None = None
    alt_rel_m: float | None = None
    yaw_deg: float | None = None
    groundspeed_m_s: float | None = None


class MissionProgressModel(BaseModel):
    """MISSION_CURRENT progress."""

    seq: int | None = None
    total: int | None = None
    progress_pct: float | None = None


class VehicleModel(BaseModel):
    """One vehicle as GET /vehicles and /status report it."""

    name: str
    kind: str
    sysid: int | None = None
    link: LinkModel
    mode: str | None = None
    armed: bool
    position: PositionModel | None = None
    gps_fix_type: int | None = None
    satellites: int | None = None
    battery_pct: float | None = None
    mission: MissionProgressModel
    error: str | None = None


class PipelineModel(BaseModel):
    """Survey -> mosaic -> roads -> route progress."""

    survey_status: str
    images_ingested: int
    camera_feedback: int
    images_rejected: int
    images_rejected_by_reason: dict[str, int]
    frames_registered: int
    frames_geotag: int
    road_km: float
    route_status: str
    route_length_m: float | None = None
    route_reason: str | None = None
    replans: int
    last_error: str | None = None
    stretches: dict[str, int] = Field(default_factory=dict,
                                      description="prior road stretches per state: passable, blocked, unknown, unseen")
    stretch_km: dict[str, float] = Field(default_factory=dict, description="km of prior road per state")
    images_pending: int = Field(0, description="images the camera wrote that are not processed yet")
    skipped_redundant: int = Field(0, description="images not placed: placed frames already covered them (load shed)")
    roads_skipped_redundant: int = Field(0, description="images placed without road detection: the road map had "
                                         "their ground often enough and no stretch under them wanted views (load shed)")
    map_frames: int = Field(0, description="frames in the latest road map")
    route_frames: int = Field(0, description="frames in the road map the current route was planned on")
    image_latency_p50_s: float | None = Field(None, description="file arrival to its frame in the road map, median")
    image_latency_p95_s: float | None = Field(None, description="... and 95th percentile, over every image so far")


class TaskModel(BaseModel):
    """What one vehicle of the fleet is doing: a copter's survey, a rover's route."""

    name: str
    kind: str = Field(description="survey (a copter) or route (a rover)")
    status: str
    reason: str | None = None
    length_m: float | None = None
    mission: str | None = Field(None, description="its mission's name (/mission/NAME.waypoints, .plan)")
    goal: PositionModel | None = Field(None, description="a rover's goal")


class MissionSummaryModel(BaseModel):
    """A mission the GCS can export."""

    name: str
    items: int = Field(description="mission items including home at seq 0")
    fence_items: int
    rally_items: int
    waypoints_url: str
    plan_url: str


class StatusModel(BaseModel):
    """GET /status and each /events message."""

    version: int
    updated_at: float
    vehicles: dict[str, VehicleModel]
    pipeline: PipelineModel
    missions: list[MissionSummaryModel]
    artifacts: dict[str, str] = Field(description="artifact name -> URL, for outputs already written")
    notes: list[str]
    tasks: dict[str, TaskModel] = Field(default_factory=dict,
                                        description="per vehicle of the fleet: its survey or its route")


class ErrorModel(BaseModel):
    """Body of every 4xx/5xx answer."""

    status: int
    error: str = Field(description="not_found | conflict | invalid_request | unavailable | ...")
    detail: str
    path: str


_ERROR_MEANING = {
    401: "missing or wrong API token", 404: "no such resource", 409: "known but not produced yet",
    422: "invalid request (the detail names the parameter)", 500: "export failed",
    503: "the daemon has stopped or the service is not attached",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries: each code answered with an :class:`ErrorModel` body."""
    return {code: {"model": ErrorModel, "description": _ERROR_MEANING[code]} for code in codes}


#: An operator's verdict on a road stretch ("auto": back to the evidence).
StretchVerdict = Literal["passable", "blocked", "unknown", "auto"]


class AcceptedModel(BaseModel):
    """Body of a 202 answer to an action."""

    accepted: bool = True
    detail: str


def vehicle_model(v: VehicleStatus) -> VehicleModel:
    """Convert a store :class:`VehicleStatus`."""
    position = None
    if v.lat_deg is not None and v.lon_deg is not None:
        position = PositionModel(lat_deg=v.lat_deg, lon_deg=v.lon_deg, alt_msl_m=v.alt_msl_m, alt_rel_m=v.alt_rel_m,
                                 yaw_deg=v.yaw_deg, groundspeed_m_s=v.groundspeed_m_s)
    return VehicleModel(
        name=v.name,
        kind=v.kind,
        sysid=v.sysid,
        link=LinkModel(connected=v.connected, last_heartbeat_age_s=v.last_heartbeat_age_s,
                       link_loss_pct=v.link_loss_pct, url=v.url),
        mode=v.mode,
        armed=v.armed,
        position=position,
        gps_fix_type=v.gps_fix_type,
        satellites=v.satellites,
        battery_pct=v.battery_pct,
        mission=MissionProgressModel(seq=v.mission_seq, total=v.mission_total, progress_pct=v.mission_progress_pct),
        error=v.error,
    )


def pipeline_model(p: PipelineStatus) -> PipelineModel:
    """Convert a store :class:`PipelineStatus`."""
    return PipelineModel(
        survey_status=p.survey_status,
        images_ingested=p.images_ingested,
        camera_feedback=p.camera_feedback,
        images_rejected=p.images_rejected_total,
        images_rejected_by_reason=dict(p.images_rejected),
        frames_registered=p.frames_registered,
        frames_geotag=p.frames_geotag,
        road_km=p.road_km,
        route_status=p.route_status,
        route_length_m=p.route_length_m,
        route_reason=p.route_reason,
        replans=p.replans,
        last_error=p.last_error,
        stretches=dict(p.stretches),
        stretch_km=dict(p.stretch_km),
        images_pending=p.images_pending,
        skipped_redundant=p.skipped_redundant,
        roads_skipped_redundant=p.roads_skipped_redundant,
        map_frames=p.map_frames,
        route_frames=p.route_frames,
        image_latency_p50_s=p.image_latency_p50_s,
        image_latency_p95_s=p.image_latency_p95_s,
    )


def mission_summaries(state: GcsState) -> list[MissionSummaryModel]:
    """The missions held in a snapshot, with their export URLs."""
    return [
        MissionSummaryModel(name=name, items=len(mf.items), fence_items=len(mf.fence), rally_items=len(mf.rally),
                            waypoints_url=f"/mission/{name}.waypoints", plan_url=f"/mission/{name}.plan")
        for name, mf in sorted(state.missions.items())
    ]


def status_model(state: GcsState) -> StatusModel:
    """Convert a whole snapshot."""
    return StatusModel(
        version=state.version,
        updated_at=state.updated_at,
        vehicles={name: vehicle_model(v) for name, v in sorted(state.vehicles.items())},
        pipeline=pipeline_model(state.pipeline),
        missions=mission_summaries(state),
        artifacts={name: f"/{name}" for name in ARTIFACTS if name in state.artifacts},
        notes=list(state.notes),
        tasks={name: task_model(tk) for name, tk in sorted(state.tasks.items())},
    )


def task_model(t: TaskStatus) -> TaskModel:
    """Convert a store :class:`TaskStatus`."""
    goal = None if t.goal_lonlat is None else PositionModel(lat_deg=t.goal_lonlat[1], lon_deg=t.goal_lonlat[0])
    return TaskModel(name=t.name, kind=t.kind, status=t.status, reason=t.reason, length_m=t.length_m,
                     mission=t.mission, goal=goal)
