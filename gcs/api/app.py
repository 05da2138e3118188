"""The GCS status API: a FastAPI app reading a :class:`~gcs.store.StateStore`.

Endpoints
---------
``GET /``                              the operator dashboard for browsers, else the index of endpoints
``GET /dashboard``                     the operator dashboard (one self-contained HTML page)
``GET /status``                        vehicles, pipeline, missions, artifacts, notes
``GET /vehicles``, ``/vehicles/{name}`` link health, mode, armed, position, mission progress
``GET /missions``                      the missions held (with export URLs)
``GET /mission/{name}.waypoints``      Mission Planner export (QGC WPL 110)
``GET /mission/{name}.plan``           QGroundControl export
``GET /mosaic.png``, ``/roads.png``, ``/roads.geojson``, ``/route.geojson``  outputs, once written
``GET /georef.json``                   GeoReference of mosaic.png pixels (homography px -> UTM)
``GET /overlay.json``                  route, goal, vehicles in mosaic pixels; artifact change stamps
``GET /events``                        Server-Sent Events: one ``status`` event per store version
``POST /route/replan``                 ask the daemon to replan the rover route (needs services)
``POST /stretches/{id}?state=``        the operator's verdict on a prior road stretch (passable|blocked|unknown|auto)

Every state-changing request needs ``Authorization: Bearer <token>`` (:mod:`gcs.api.auth`);
CORS is closed unless origins are listed. Every operation declares its error answers.

Errors are mapped in one table (:data:`ERROR_TABLE`): 404 unknown resource,
409 known but not produced yet, 422 invalid request, 503 daemon / service
unavailable; every error body is an :class:`~gcs.api.models.ErrorModel`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import pathlib
from collections.abc import AsyncIterator
from typing import Any, Protocol, runtime_checkable

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from autopilot_bridge.missionfile import MissionFileError, format_plan, format_waypoints
from gcs.api import auth, dashboard, models
from gcs.store import ARTIFACTS, MISSIONS, GcsState, StateStore, StoreClosed

__all__ = [
    "ERROR_TABLE",
    "ApiError",
    "GcsServices",
    "InvalidRequest",
    "NotFound",
    "NotReady",
    "Unavailable",
    "create_app",
]

logger = logging.getLogger(__name__)

MISSION_FORMATS = {".waypoints": "text/plain; charset=utf-8", ".plan": "application/json"}


class ApiError(Exception):
    """An error the API answers with a status code and a clear message."""

    def __init__(self, detail: str):
        super().__init__(detail)
        self.detail = detail


class NotFound(ApiError):
    """No such resource (unknown mission, vehicle or path)."""


class NotReady(ApiError):
    """The resource is known but not produced yet (e.g. the route is still planning)."""


class InvalidRequest(ApiError):
    """The request is malformed (bad extension, bad parameter)."""


class Unavailable(ApiError):
    """The daemon or a service the request needs is not running."""


#: exception type -> (HTTP status, error kind). Checked in order; the first isinstance match wins.
ERROR_TABLE: tuple[tuple[type[BaseException], int, str], ...] = (
    (NotFound, 404, "not_found"),
    (NotReady, 409, "conflict"),
    (InvalidRequest, 422, "invalid_request"),
    (RequestValidationError, 422, "invalid_request"),
    (Unavailable, 503, "unavailable"),
    (StoreClosed, 503, "unavailable"),
    (MissionFileError, 500, "export_failed"),
)


@runtime_checkable
class GcsServices(Protocol):
    """What the daemon offers the API for actions (all optional)."""

    async def request_replan(self, reason: str) -> None:  # pragma: no cover - protocol
        """Ask for the rover route to be replanned."""


def _error_response(request: Request, status: int, kind: str, detail: str) -> JSONResponse:
    body = models.ErrorModel(status=status, error=kind, detail=detail, path=request.url.path)
    return JSONResponse(body.model_dump(), status_code=status)


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err.get("loc", ()))
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def _install_error_handlers(app: FastAPI) -> None:
    async def handle(request: Request, exc: Exception) -> JSONResponse:
        for kind_type, status, kind in ERROR_TABLE:
            if isinstance(exc, kind_type):
                if isinstance(exc, RequestValidationError):
                    detail = _validation_detail(exc)
                else:
                    detail = getattr(exc, "detail", None) or str(exc)
                if status >= 500:
                    logger.warning("%s %s -> %d: %s", request.method, request.url.path, status, detail)
                return _error_response(request, status, kind, detail)
        logger.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return _error_response(request, 500, "internal_error", f"{type(exc).__name__}: {exc}")

    async def handle_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        kinds = {404: "not_found", 405: "method_not_allowed"}
        detail = exc.detail
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no endpoint {request.url.path}; see GET / for the list"
        return _error_response(request, exc.status_code, kinds.get(exc.status_code, "http_error"), str(detail))

    for kind_type, _, _ in ERROR_TABLE:
        app.add_exception_handler(kind_type, handle)
    app.add_exception_handler(StarletteHTTPException, handle_http)
    app.add_exception_handler(Exception, handle)


def _live_state(store: StateStore) -> GcsState:
    if store.closed:
        raise Unavailable("the GCS daemon has stopped; status is no longer updated")
    return store.snapshot


def create_app(store: StateStore, services: Any | None = None, *, api_token: str | None = None,
               cors_origins: tuple[str, ...] = ()) -> FastAPI:
    """Build the API app over a state store.

    Parameters
    ----------
    store : StateStore
        The daemon's store; the app only reads it.
    services : object, optional
        Daemon actions (see :class:`GcsServices`); action endpoints answer 503
        without them.
    api_token : str, optional
        Bearer token every state-changing request must carry; ``None`` refuses them all.
    cors_origins : tuple of str
        Origins allowed to call the API from a browser page (none by default).

    Returns
    -------
    fastapi.FastAPI
    """
    app = FastAPI(
        title="Disaster GCS",
        summary="Status of the UAV road survey and the rover route; mission exports for Mission Planner and QGC.",
        version="0.1.0",
    )
    app.state.store = store
    app.state.services = services
    _install_error_handlers(app)
    _add_status_routes(app, store)
    _add_mission_routes(app, store)
    _add_artifact_routes(app, store)
    _add_event_routes(app, store)
    _add_dashboard_routes(app, store)
    _add_action_routes(app, services)
    auth.install_security(app, token=api_token, cors_origins=cors_origins)
    return app


def _add_status_routes(app: FastAPI, store: StateStore) -> None:
    @app.get("/", summary="Index of endpoints (JSON), or the dashboard for a browser (Accept: text/html)",
             responses={200: {"content": {"application/json": {}, "text/html": {}}}})
    async def index(request: Request) -> Response:
        if "text/html" in request.headers.get("accept", ""):
            return HTMLResponse(dashboard.dashboard_html(), headers={"Cache-Control": "no-cache"})
        return JSONResponse({
            "endpoints": ["/dashboard", "/status", "/vehicles", "/vehicles/{name}", "/missions",
                          "/mission/{name}.waypoints", "/mission/{name}.plan", *[f"/{a}" for a in ARTIFACTS],
                          "/georef.json", "/overlay.json", "/events", "POST /route/replan",
                          "POST /stretches/{id}"],
        })

    @app.get("/status", response_model=models.StatusModel, summary="Everything the GCS publishes",
             responses=models.error_responses(503))
    async def status() -> models.StatusModel:
        return models.status_model(_live_state(store))

    @app.get("/vehicles", response_model=list[models.VehicleModel], summary="Vehicles and their link health",
             responses=models.error_responses(503))
    async def vehicles() -> list[models.VehicleModel]:
        state = _live_state(store)
        return [models.vehicle_model(v) for _, v in sorted(state.vehicles.items())]

    @app.get("/vehicles/{name}", response_model=models.VehicleModel, summary="One vehicle",
             responses=models.error_responses(404, 503))
    async def vehicle(name: str) -> models.VehicleModel:
        state = _live_state(store)
        if name not in state.vehicles:
            known = ", ".join(sorted(state.vehicles)) or "none yet"
            raise NotFound(f"no vehicle named {name!r} (known: {known})")
        return models.vehicle_model(state.vehicles[name])


def _add_mission_routes(app: FastAPI, store: StateStore) -> None:
    @app.get("/missions", response_model=list[models.MissionSummaryModel], summary="Missions held",
             responses=models.error_responses(503))
    async def missions() -> list[models.MissionSummaryModel]:
        return models.mission_summaries(_live_state(store))

    @app.get(
        "/mission/{filename}",
        summary="Export a mission: NAME.waypoints (Mission Planner) or NAME.plan (QGroundControl)",
        responses={200: {"content": {"text/plain": {}, "application/json": {}}},
                   **models.error_responses(404, 409, 422, 500, 503)},
    )
    async def mission_file(filename: str) -> Response:
        name, ext = _split_mission_filename(filename)
        state = _live_state(store)
        mf = state.missions.get(name)
        if mf is None:
            if name in MISSIONS:
                raise NotReady(f"mission {name!r} is not planned yet ({_mission_status(state, name)})")
            known = ", ".join(sorted(set(MISSIONS) | set(state.missions)))
            raise NotFound(f"no mission named {name!r} (known: {known})")
        opts = state.mission_options.get(name, {})
        if ext == ".waypoints":
            text = format_waypoints(mf)
        else:
            text = format_plan(mf, survey=opts.get("survey"), vehicle_type=opts.get("vehicle_type"))
        headers = {"Content-Disposition": f'attachment; filename="{name}{ext}"', "X-State-Version": str(state.version)}
        return Response(text, media_type=MISSION_FORMATS[ext], headers=headers)


def _split_mission_filename(filename: str) -> tuple[str, str]:
    path = pathlib.PurePosixPath(filename)
    ext = path.suffix.lower()
    if ext not in MISSION_FORMATS or not path.stem:
        raise InvalidRequest(
            f"mission file {filename!r}: expected NAME.waypoints (Mission Planner) or NAME.plan (QGroundControl)"
        )
    return path.stem, ext


def _mission_status(state: GcsState, name: str) -> str:
    if name == "rover_route":
        p = state.pipeline
        return f"route status: {p.route_status}" + (f", {p.route_reason}" if p.route_reason else "")
    return f"survey status: {state.pipeline.survey_status}"


def _add_artifact_routes(app: FastAPI, store: StateStore) -> None:
    def make(name: str, media_type: str):
        async def artifact() -> Response:
            state = _live_state(store)
            value = state.artifacts.get(name)
            if value is None:
                raise NotReady(f"{name} has not been produced yet ({_artifact_status(state, name)})")
            if isinstance(value, bytes):
                return Response(value, media_type=media_type)
            if not pathlib.Path(value).is_file():
                raise NotReady(f"{name} is published at {value} but the file is not there (yet)")
            return FileResponse(value, media_type=media_type, headers={"Cache-Control": "no-cache"})

        artifact.__name__ = "artifact_" + name.replace(".", "_")
        return artifact

    for name, media_type in ARTIFACTS.items():
        app.get(f"/{name}", summary=f"The current {name}", response_class=Response,
                responses={200: {"content": {media_type: {}}}, **models.error_responses(409, 503)},
                )(make(name, media_type))


def _artifact_status(state: GcsState, name: str) -> str:
    p = state.pipeline
    if name.startswith("route"):
        return f"route status: {p.route_status}"
    return f"{p.images_ingested} images ingested, {p.frames_registered + p.frames_geotag} frames placed"


def _add_event_routes(app: FastAPI, store: StateStore) -> None:
    @app.get(
        "/events",
        summary="Server-Sent Events: a `status` event (StatusModel JSON) per store version",
        response_class=StreamingResponse,
        responses={200: {"content": {"text/event-stream": {}}}, **models.error_responses(422, 503)},
    )
    async def events(request: Request, since: int = -1,
                     keepalive_s: float = Query(15.0, ge=0.05, le=3600.0)) -> StreamingResponse:
        _live_state(store)
        last_id = request.headers.get("last-event-id")
        if last_id is not None:
            try:
                since = int(last_id)
            except ValueError:
                raise InvalidRequest(f"Last-Event-ID header must be a version number, got {last_id!r}") from None
        if since > store.snapshot.version:  # an id from before a daemon restart: start over
            since = -1
        stream = _sse_stream(store, request, since=since, keepalive_s=keepalive_s)
        return StreamingResponse(stream, media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


async def _sse_stream(store: StateStore, request: Request, *, since: int, keepalive_s: float) -> AsyncIterator[str]:
    agen = store.subscribe(since_version=since)
    nxt: asyncio.Future | None = None
    try:
        yield "retry: 2000\n\n"
        while True:
            nxt = asyncio.ensure_future(agen.__anext__())
            while not nxt.done():
                done, _ = await asyncio.wait({nxt}, timeout=keepalive_s)
                if not done:
                    if await request.is_disconnected():
                        return
                    yield ": keepalive\n\n"
            try:
                state = nxt.result()
            except StopAsyncIteration:
                yield "event: closed\ndata: {}\n\n"
                return
            nxt = None
            data = models.status_model(state).model_dump_json()
            yield f"id: {state.version}\nevent: status\ndata: {data}\n\n"
    finally:
        if nxt is not None and not nxt.done():
            nxt.cancel()
            with contextlib.suppress(asyncio.CancelledError, StopAsyncIteration):
                await nxt
        with contextlib.suppress(RuntimeError):
            await agen.aclose()


def _add_dashboard_routes(app: FastAPI, store: StateStore) -> None:
    @app.get("/dashboard", response_class=HTMLResponse, summary="The operator dashboard (self-contained HTML)")
    async def dashboard_page() -> HTMLResponse:
        return HTMLResponse(dashboard.dashboard_html(), headers={"Cache-Control": "no-cache"})

    @app.get("/georef.json", summary="GeoReference of mosaic.png pixels (homography px -> projected CRS)",
             responses=models.error_responses(409, 503))
    async def georef_json() -> JSONResponse:
        state = _live_state(store)
        try:
            georef = await asyncio.to_thread(dashboard.load_georef, state)
        except dashboard.GeorefMissing as exc:
            raise NotReady(str(exc)) from None
        return JSONResponse(georef.to_dict(), headers={"Cache-Control": "no-cache"})

    @app.get("/overlay.json", summary="Route, goal and vehicle positions in mosaic pixels; artifact stamps",
             responses=models.error_responses(503))
    async def overlay_json() -> JSONResponse:
        doc = await dashboard.overlay_document_async(_live_state(store))
        return JSONResponse(doc, headers={"Cache-Control": "no-cache"})


def _add_action_routes(app: FastAPI, services: Any | None) -> None:
    @app.post("/stretches/{stretch_id}", status_code=202, response_model=models.AcceptedModel,
              summary="The operator's verdict on a prior road stretch (needs the API token)",
              responses=models.error_responses(401, 404, 422, 503))
    async def set_stretch(stretch_id: int, state: models.StretchVerdict) -> models.AcceptedModel:
        fn = getattr(services, "set_stretch_state", None)
        if fn is None:
            raise Unavailable("stretch verdicts are not available: no GCS daemon is attached to this API")
        try:
            await fn(stretch_id, None if state == "auto" else state)
        except LookupError as exc:
            raise NotFound(str(exc).strip("'\"")) from None
        return models.AcceptedModel(detail=f"road stretch {stretch_id}: {state}")

    @app.post("/route/replan", status_code=202, response_model=models.AcceptedModel,
              summary="Ask the daemon to replan the rover route now (needs the API token)",
              responses=models.error_responses(401, 422, 503))
    async def replan(reason: str = "requested over the API") -> models.AcceptedModel:
        fn = getattr(services, "request_replan", None)
        if fn is None:
            raise Unavailable("route replanning is not available: no GCS daemon is attached to this API")
        await fn(reason)
        return models.AcceptedModel(detail=f"replan requested: {reason}")
