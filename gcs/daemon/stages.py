"""The default domain steps of the daemon, built from gcs.survey, gcs.imagery, gcs.roads and gcs.routing."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import pathlib
from typing import Any

import numpy as np

from gcs.daemon.restore import FrameRestore
from gcs.daemon.types import FrameOutcome, RoadSnapshot, SurveyJob
from gcs.fleet import image_sources
from gcs.settings import Settings

__all__ = ["DefaultStages"]

logger = logging.getLogger(__name__)

#: While the mission goes on the output mosaic is rendered within this many pixels (about 4000x3000).
LIVE_OUTPUT_PX = 12e6

#: Pitch (deg) of a survey copter where a leg starts or ends: a body-fixed camera's frame then lands
#: alt * tan(pitch) off the aircraft (sitl and ArduPilot copters pitch 10-18 deg at 8 m/s legs).
REVISIT_PITCH_DEG = 10.0


def _stretch_centres(pipe, georef, code: int) -> tuple[tuple[float, float], ...]:
    """Centres (lon, lat) of the (first-layer) prior stretches with verdict ``code`` (0 unknown:
    to look at again; -1 blocked: for the flight replan to go round)."""
    pm = getattr(pipe.road_mapper, "passability", None)
    if pm is None or pm.model is None:
        return ()
    _, lonlat = _first_layer_centres(pipe, georef, pm.reported_codes() == code)
    return lonlat


def _first_layer_centres(pipe, georef, keep=None) -> tuple[list[int], tuple[tuple[float, float], ...]]:
    """Ids and centres (lon, lat) of the first-layer prior stretches (``keep``: a mask over them)."""
    pm = pipe.road_mapper.passability
    first = [s for s in pm.stretches if s.layer == 0]
    if keep is not None:
        first = [s for s, k in zip(first, keep) if k]
    if not first:
        return [], ()
    g2m = pipe.global_to_mosaic()
    x0, y0 = -g2m[0, 2], -g2m[1, 2]
    pts = np.array([s.centre_px for s in first]).reshape(-1, 2)
    lon, lat = georef.pixel_to_lonlat(pts[:, 0] - x0, pts[:, 1] - y0)
    return [s.id for s in first], tuple((float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat)))


class _LockedPipe:
    """A MosaicPipeline whose ``process`` holds a lock, so outputs can be written from another thread."""

    def __init__(self, pipe: Any, lock: Any):
        self._pipe = pipe
        self._lock = lock

    def process(self, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return self._pipe.process(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pipe, name)


class DefaultStages:
    """The real pipeline: ``gcs.survey`` planner, ``gcs.imagery`` mosaic, ``gcs.roads`` map, grid A* routing.

    Parameters
    ----------
    settings : Settings
    """

    def __init__(self, settings: Settings):
        self.settings = settings
        self._network = None
        self._graph = None  # (passability map, its RoadGraph in global px)
        self._pipe = None
        #: Images folder per frame-name prefix ("" for the first copter, "copter2/" ...).
        self._images_dirs: dict[str, pathlib.Path] = image_sources(settings)
        self._feedback: dict[str, Any] = {}  # a CAMERA_FEEDBACK book per copter (its own img_idx)
        self._watchers: dict[str, Any] = {}
        import threading

        self._lock = threading.Lock()  # frame placement (worker thread) vs outputs (another worker thread)
        self._pool = None  # the planning worker process (plan_route)
        self._pool_lock = threading.Lock()
        self._pool_failures = 0
        #: The journal's side of the frames (records, placements, restore on resume).
        self.frames = FrameRestore(self._pipeline, self._lock)
        self.frame_record, self.placements = self.frames.frame_record, self.frames.placements
        #: Why road detection is off (None when it works); the daemon publishes it.
        self.road_error: str | None = None
        #: Ground altitude AMSL (the copter's home) for frames without a height above take-off;
        #: set by the daemon before the first image, else the imagery estimates it.
        self.ground_msl_m: float | None = None

    # -- camera feedback -------------------------------------------------------------------------
    def _feedback_book(self, source: str = ""):
        if source not in self._feedback:
            import threading

            from gcs.imagery.ingest import FeedbackBook

            class _LockedFeedbackBook(FeedbackBook):
                """Filled from the event loop, read from the image worker thread."""

                def __init__(self) -> None:
                    super().__init__()
                    self._lock = threading.Lock()

                def add(self, ev) -> None:
                    with self._lock:
                        super().add(ev)

                def match(self, name, tag=None):
                    with self._lock:
                        return super().match(name, tag)

            self._feedback[source] = _LockedFeedbackBook()
        return self._feedback[source]

    def add_camera_feedback(self, msg: Any, source: str = "") -> None:
        """Record a CAMERA_FEEDBACK (pymavlink message: lat/lng degE7) for geotagging the images of
        copter ``source`` (its frame-name prefix, see :meth:`watch_images`)."""
        from gcs.imagery.pipeline import CameraFeedback

        self._feedback_book(source).add(CameraFeedback(
            img_idx=int(msg.img_idx), time_usec=int(msg.time_usec), lat_deg=msg.lat * 1e-7, lon_deg=msg.lng * 1e-7,
            alt_msl_m=float(msg.alt_msl), alt_rel_m=float(msg.alt_rel), roll_deg=float(msg.roll),
            pitch_deg=float(msg.pitch), yaw_deg=float(msg.yaw)))

    # -- survey ----------------------------------------------------------------------------------
    def _road_network(self):
        if self._network is None:
            from gcs.survey.roadnet import load_road_network

            if self.settings.prior_roads is None:
                raise ValueError("no prior road network: set 'prior_roads' to plan the survey")
            self._network = load_road_network(self.settings.prior_roads)
        return self._network

    def _geometry(self, alt_m: float | None = None):
        from gcs.survey.camera import camera_by_name, survey_geometry

        s = self.settings
        return survey_geometry(camera_by_name(s.camera), alt_m=s.survey_alt_m if alt_m is None else alt_m,
                               overlap=s.overlap, sidelap=s.sidelap, speed_m_s=s.survey_speed_m_s)

    def plan_survey(self, start_lonlat, goal_lonlat, *, home_lonlat, home_alt_msl_m, mapped_lonlat=(),
                    revisit_lonlat=(), blocked_lonlat=(), alt_m=None):
        """Plan with :func:`gcs.survey.planner.plan_survey` (first flight) or
        :func:`gcs.survey.replan.replan_survey` (from the rover, without the mapped area); ``alt_m``:
        the copter's own survey height (a fleet's copters fly one altitude band each), with the
        trigger distance and cover of that height."""
        net = self._road_network()
        geometry = self._geometry(alt_m)
        if mapped_lonlat:
            import dataclasses
            import math

            import shapely

            from gcs.survey.replan import ReplanParams, replan_survey

            # a replan looks at given stretches again: frames from a camera without a gimbal land up to
            # alt * tan(pitch) off the aircraft where it speeds up or slows down (the ends of short legs)
            geometry = dataclasses.replace(geometry, look_margin_m=geometry.alt_m * math.tan(math.radians(
                REVISIT_PITCH_DEG)))

            # blocked stretch centres lie on their road: 3 m takes that road's edge out, not a crossing one
            plan = replan_survey(net, current_lonlat=tuple(start_lonlat), goal_lonlat=tuple(goal_lonlat),
                                 geometry=geometry, mapped_lonlat=shapely.Polygon(list(mapped_lonlat)),
                                 revisit_lonlat=tuple(revisit_lonlat),
                                 blocked_lonlat=[shapely.Point(p) for p in blocked_lonlat],
                                 replan=ReplanParams(blocked_radius_m=3.0))
        else:
            from gcs.survey.planner import plan_survey

            plan = plan_survey(net, net.to_xy(*start_lonlat), net.to_xy(*goal_lonlat), geometry)
        if plan.waypoints_xy_m.size == 0:  # every road point near the corridor is mapped already
            return SurveyJob(items=(), survey=None, summary=plan.summary())
        items = plan.mission_items(home_lonlat=tuple(home_lonlat), home_alt_msl_m=home_alt_msl_m)
        return SurveyJob(items=tuple(items), survey=plan.survey_dict(), summary=plan.summary())

    def plan_fleet_survey(self, pairs, copters):
        """The first survey split between several copters (:func:`gcs.survey.fleet.split_survey`).

        ``pairs``: every rover's ``(start, goal)`` (lon, lat); ``copters``: each copter's ``(home lonlat,
        home AMSL m, survey height m)``. One :class:`SurveyJob` per copter, in order (without items when
        there is nothing for it): each flown from its own home, at its own height, with the trigger
        distance and cover of that height."""
        import numpy as np

        from gcs.survey.fleet import Aircraft, split_survey

        s = self.settings
        net = self._road_network()
        fleet = [Aircraft(name=f"copter{i + 1}", home_lonlat=tuple(home), alt_m=float(alt),
                          speed_m_s=s.survey_speed_m_s, geometry=self._geometry(alt))
                 for i, (home, _, alt) in enumerate(copters)]
        starts = np.array([net.to_xy(*start) for start, _ in pairs], float)
        goals = np.array([net.to_xy(*goal) for _, goal in pairs], float)
        plans = split_survey(net, starts if len(pairs) > 1 else starts[0], goals if len(pairs) > 1 else goals[0],
                             fleet)
        jobs = []
        for plan, (home, home_alt, _) in zip(plans, copters):
            if plan.waypoints_xy_m.size == 0:
                jobs.append(SurveyJob(items=(), survey=None, summary=plan.summary()))
                continue
            items = plan.mission_items(home_lonlat=tuple(home), home_alt_msl_m=home_alt)
            jobs.append(SurveyJob(items=tuple(items), survey=plan.survey_dict(), summary=plan.summary()))
        return jobs

    # -- imagery ---------------------------------------------------------------------------------
    def _pipeline(self):
        if self._pipe is None:
            from gcs.imagery.pipeline import MosaicPipeline, PipelineParams
            from gcs.roads.roadmap import RoadMapper

            s = self.settings
            seeds = [s.rover_start_lonlat] if s.rover_start_lonlat else []
            try:
                mapper = RoadMapper(rng=s.seed)
            except Exception as exc:
                logger.exception("road mapper unavailable; mosaicking without road detection")
                self.road_error = f"road mapper unavailable: {type(exc).__name__}: {exc}"
                mapper = None
            prior = []
            if s.prior_roads is not None:
                from gcs.roads.prior import load_prior_lines

                try:
                    prior = load_prior_lines(s.prior_roads)
                except (OSError, ValueError) as exc:
                    logger.warning("prior roads not used by the road detector: %s", exc)
            params = PipelineParams() if s.max_side_px is None else PipelineParams(max_side_px=s.max_side_px)
            if self.ground_msl_m is not None:  # height above ground for cameras that only give AMSL
                params = dataclasses.replace(params, mosaic=dataclasses.replace(params.mosaic,
                                                                                ground_msl_m=self.ground_msl_m))
            if s.adjust_workers > 0:  # the global adjustment's solves in a worker process
                adjust = dataclasses.replace(params.mosaic.adjust, background_process=True)
                params = dataclasses.replace(params, mosaic=dataclasses.replace(params.mosaic, adjust=adjust))
            self._pipe = MosaicPipeline(params, road_mapper=mapper,
                                        seeds_lonlat=seeds, prior_lines_lonlat=prior)
        return self._pipe

    async def watch_images(self, folder: pathlib.Path, stop: asyncio.Event, source: str = ""):
        """Yield a :class:`FrameOutcome` per new file (via :class:`gcs.imagery.ingest.FolderWatcher`).

        ``source``: the frame-name prefix of this folder's copter ("" for the first, "copter2/" ...):
        several folders feed the one mosaic and road map, each with its camera's feedback."""
        from gcs.imagery.ingest import Duplicate, FolderWatcher, WatchParams
        from gcs.imagery.pipeline import Rejected

        self._images_dirs[source] = folder
        if source not in self._watchers:  # kept across restarts of the imagery task: no file is placed twice
            quarantine = self.settings.out_dir / "quarantine" / source
            self._watchers[source] = FolderWatcher(folder, _LockedPipe(self._pipeline(), self._lock),
                                                   feedback=self._feedback_book(source),
                                                   quarantine_dir=quarantine,
                                                   params=WatchParams(poll_s=self.settings.poll_interval_s),
                                                   done=self.frames.done_names, name_prefix=source)
        async for outcome in self._watchers[source].events(stop):
            if isinstance(outcome, Duplicate):
                yield FrameOutcome(outcome.file, "duplicate", outcome.reason)
            elif isinstance(outcome, Rejected):
                yield FrameOutcome(outcome.file, "rejected", f"{outcome.field}: {outcome.reason}")
            else:  # the record reads the pipeline under the frames' lock: never on the event loop
                record = await asyncio.to_thread(self.frame_record, outcome)
                yield FrameOutcome(outcome.file, outcome.result.status, outcome.result.error, record=record,
                                   roads_skipped=getattr(outcome, "roads_skipped", False))

    def restore_frames(self, rows, folder):
        """Put the journal's frames back (:meth:`FrameRestore.restore_frames`), from ``folder`` (one
        folder, or one per frame-name prefix), which the outputs then read the frames from too (they
        may be written before the folder watchers start)."""
        if isinstance(folder, pathlib.Path):
            self._images_dirs.setdefault("", folder)
        else:
            for prefix, path in folder.items():
                self._images_dirs.setdefault(prefix, path)
        return self.frames.restore_frames(rows, folder)

    def image_latencies_s(self) -> list[float]:
        """Seconds from each image file's arrival to its outcome (placed in the road map, skipped or
        rejected), over every copter's folder."""
        return [s for w in list(self._watchers.values()) for _, s in list(w.latencies_s)]

    def _load(self, name: str):
        import cv2

        from gcs.daemon.restore import image_path

        path = pathlib.Path(name)
        if not path.is_absolute() and self._images_dirs:
            path = image_path(self._images_dirs, name)
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot decode {path}")
        return img

    def write_outputs(self, out_dir, *, max_px: float | None = None):
        """:func:`gcs.imagery.outputs.write_mosaic_outputs` plus a road snapshot for routing; with
        ``max_px`` the mosaic is rendered at the scale that keeps it within that many pixels."""
        from gcs.imagery.outputs import write_mosaic_outputs

        files, road_km, parts = self._write_outputs(out_dir, write_mosaic_outputs, max_px)
        return files, road_km, None if parts is None else self._snapshot_from(parts)

    def write_live_outputs(self, out_dir):
        """:meth:`write_outputs` while the mission goes on: the mosaic within ``LIVE_OUTPUT_PX``
        pixels (the files of a 1.4 km map at full resolution took over a minute, holding every
        frame back; the last write, at the stop, is at full resolution)."""
        return self.write_outputs(out_dir, max_px=LIVE_OUTPUT_PX)

    def _write_outputs(self, out_dir, write_mosaic_outputs, max_px=None):
        """The files, with the frames' lock held only while the pipeline is read (not for the re-render)."""
        pipe = self._pipeline()
        scale = 1.0
        with self._lock:
            if max_px is not None and pipe.placed:
                _, (w, h) = pipe.extent_px()
                scale = min(1.0, math.sqrt(max_px / max(float(w) * float(h), 1.0)))
        summary = write_mosaic_outputs(out_dir, pipe, self._load, scale=scale, lock=self._lock)
        files = {name: out_dir / name for name in ("mosaic.png", "roads.png", "roads.geojson")
                 if (out_dir / name).is_file()}
        roads = summary.get("roads") or {}
        road_km = float(roads.get("centreline_km") or 0.0)
        if "roads" not in summary:
            return files, road_km, None
        with self._lock:
            return files, road_km, self._snapshot_parts()

    def set_stretch_state(self, stretch_id: int, state: str | None) -> None:
        """An operator's verdict on a prior road stretch (``None``: back to the evidence).

        Raises
        ------
        LookupError
            No road map yet, or no such stretch.
        ValueError
            Unknown state.
        """
        with self._lock:
            pm = getattr(self._pipe.road_mapper, "passability", None) if self._pipe is not None else None
            if pm is None:
                raise LookupError("no road map with the prior network yet")
            pm.set_override(int(stretch_id), state)

    def deciding_stretches(self, start_lonlat, goal_lonlat, blocked_lonlat, doubt_lonlat):
        """The doubtful stretches an operator's verdict would open the rover's way on, and that way's
        length (:func:`gcs.survey.replan.deciding_stretches`, going round the blocked ones as the
        replans do, within the area of operations), with each one's stretch id for ``POST /stretches/{id}`` (None where no stretch
        of the map lies within 2 m of it)."""
        from gcs.survey.replan import ReplanParams, deciding_stretches

        found = deciding_stretches(self._road_network(), current_lonlat=tuple(start_lonlat),
                                   goal_lonlat=tuple(goal_lonlat), blocked_lonlat=tuple(blocked_lonlat),
                                   doubt_lonlat=tuple(doubt_lonlat), area_lonlat=self.settings.operating_area_lonlat,
                                   replan=ReplanParams(blocked_radius_m=3.0))
        return found, self._stretch_ids_at(found.lonlat)

    def _stretch_ids_at(self, lonlat, tol_m: float = 2.0) -> tuple[int | None, ...]:
        if not lonlat:
            return ()
        with self._lock:
            pipe = self._pipe
            if pipe is None or getattr(pipe.road_mapper, "passability", None) is None or not pipe.placed:
                return (None,) * len(lonlat)
            ids, centres = _first_layer_centres(pipe, pipe.fit_georef().georef)
        if not ids:
            return (None,) * len(lonlat)
        from gcs.geo.crs import LocalFrame

        frame = LocalFrame.around(*lonlat[0])
        c = np.column_stack(frame.to_xy(*np.asarray(centres, float).T))
        q = np.column_stack(frame.to_xy(*np.asarray(lonlat, float).reshape(-1, 2).T))
        d = np.hypot(c[None, :, 0] - q[:, None, 0], c[None, :, 1] - q[:, None, 1])
        k = d.argmin(1)
        return tuple(int(ids[j]) if d[i, j] <= tol_m else None for i, j in enumerate(k))

    def road_snapshot(self) -> RoadSnapshot | None:
        """The road map for routing now, without writing any file (cheap next to :meth:`write_outputs`).
        The map's state is copied under the frames' lock; the routing layers are drawn outside it
        (seconds on a big map, during which frames go on being placed)."""
        with self._lock:
            parts = self._snapshot_parts()
        return None if parts is None else self._snapshot_from(parts)

    def _snapshot_parts(self) -> tuple | None:
        """Everything a snapshot is made of, as the map is now (the caller holds the frames' lock)."""
        pipe = self._pipeline()
        if pipe.road_mapper is None or not pipe.placed:
            return None
        georef = pipe.fit_georef().georef
        g2m = pipe.global_to_mosaic()
        _, (w, h) = pipe.extent_px()
        canvas = (-g2m[0, 2], -g2m[1, 2], w, h)
        inputs = pipe.road_mapper.routable_inputs(canvas)
        lon, lat = georef.pixel_to_lonlat(np.array([0, w - 1, w - 1, 0]), np.array([0, 0, h - 1, h - 1]))
        outline = tuple((float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat)))
        pm = getattr(pipe.road_mapper, "passability", None)
        counted = pm is not None and pm.model is not None
        fields = dict(stretches=pm.counts() if counted else {}, stretch_km=pm.km() if counted else {},
                      unknown_lonlat=_stretch_centres(pipe, georef, 0),
                      blocked_lonlat=_stretch_centres(pipe, georef, -1))
        return inputs, georef, len(pipe.placed), outline, fields, (pm, canvas) if counted else None

    def _snapshot_from(self, parts: tuple) -> RoadSnapshot:
        """The snapshot from :meth:`_snapshot_parts` (no lock needed: the prior network's graph is built
        from its fixed lines, once, here; a first build on a 1400x1000 m map takes seconds)."""
        from gcs.roads.roadmap import routable_layers

        inputs, georef, frames, outline, fields, graph_of = parts
        road, known = (np.asarray(a, bool) for a in routable_layers(inputs))
        network = self._road_graph(*graph_of) if graph_of is not None else None
        return RoadSnapshot(road, georef, frames, outline, known, network=network, **fields)

    def _road_graph(self, pm, canvas):
        """The prior network as a routing graph (:class:`gcs.routing.network.RoadGraph`) in the
        snapshot's raster pixels; built once per passability map, then only shifted."""
        from gcs.routing.network import RoadGraph

        if self._graph is None or self._graph[0] is not pm:
            self._graph = (pm, RoadGraph.build(pm.lines))
        return self._graph[1].shifted(-canvas[0], -canvas[1])

    # -- routing ---------------------------------------------------------------------------------
    def plan_route(self, snapshot, start_lonlat, goal_lonlat):
        """The rover route on the snapshot (:func:`gcs.daemon.route_plan.plan_rover_route`): on the
        prior network first, the raster for new tracks, as items checked against the map.

        Planned in a worker process (``plan_workers``): planning is whole-raster work in Python, and in
        the daemon's own threads it would hold the frames and the event loop back (one interpreter
        lock); a broken worker is replaced once, then planning stays here."""
        from gcs.daemon.route_plan import plan_rover_route

        return self._in_worker(plan_rover_route, snapshot, start_lonlat, goal_lonlat, self.settings)

    def resume_item(self, snapshot, rover_lonlat, items_lonlat):
        """The item a stopped rover drives to first (:func:`gcs.daemon.route_plan.resume_item`), in the
        planning worker (see :meth:`plan_route`)."""
        from gcs.daemon.route_plan import resume_item

        return self._in_worker(resume_item, snapshot, rover_lonlat, items_lonlat, self.settings)

    def _in_worker(self, fn, *args):
        import concurrent.futures

        if self.settings.plan_workers > 0 and self._pool_failures < 2:
            try:
                return self._plan_pool().submit(fn, *args).result()
            except concurrent.futures.process.BrokenProcessPool as exc:
                logger.warning("planning worker died (%s): %s", exc, "replaced" if self._pool_failures == 0
                               else "planning in the daemon from now on")
                self._pool_failures += 1
                self._close_plan_pool()
        return fn(*args)

    def _plan_pool(self):
        import concurrent.futures
        import multiprocessing

        with self._pool_lock:
            if self._pool is None:
                self._pool = concurrent.futures.ProcessPoolExecutor(
                    max_workers=self.settings.plan_workers, mp_context=multiprocessing.get_context("spawn"))
            return self._pool

    def close(self) -> None:
        """Stop the planning worker and the adjustment's worker (the daemon does at its end)."""
        self._close_plan_pool()
        if self._pipe is not None:
            self._pipe.mosaicker.close()

    def _close_plan_pool(self) -> None:
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
